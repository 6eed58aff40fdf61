// Basis evaluation at arbitrary surface points (method.md M4, M6; src/solve/bases.rs): for
// each query point, every element k with phi_k > 0 and its value, for phi_L (normalised:
// partition of unity), phi_G (not normalised) or phi_S (global, normalised, interpolating).
// phi_L and phi_G find their elements through the grid over supports (bindings 0-2,
// wgsl/shared/support_grid.wgsl); phi_S visits every element. Up to `capacity` entries per
// query are stored; the count says how many there were (more than the capacity: the list is
// cut, the normalisation is not).
// With basis groups (Site.group), the elements of the query's own group where any of them
// covers it, else all the others (wgsl/shared/basis.wgsl `same_group`).

#include "shared/dispatch.wgsl"
#include "shared/bvh_types.wgsl"
#include "shared/support_grid.wgsl"
#include "shared/site.wgsl"
#include "shared/basis.wgsl"

// Keep in sync with src/solve/bases.rs `EvalParams`.
struct EvalParams {
    num_queries: u32,
    num_elements: u32,
    basis: u32,
    capacity: u32,
}

@group(0) @binding(3) var<uniform> params: EvalParams;
@group(0) @binding(4) var<storage, read> elements: array<Site>;
@group(0) @binding(5) var<storage, read> radii: array<vec2<f32>>;
// Query points: position and shading normal (the Site layout; other fields unused).
@group(0) @binding(6) var<storage, read> queries: array<Site>;
// capacity entries per query: (element, bitcast<u32>(phi)).
@group(0) @binding(7) var<storage, read_write> entries: array<vec2<u32>>;
// Elements with phi > 0 at each query (0: a coverage gap).
@group(0) @binding(8) var<storage, read_write> counts: array<u32>;

// What one query has found so far, in two lists (wgsl/shared/basis.wgsl `same_group`): the
// elements of its own group from the front of its slots, the others from the back while
// none of its own has turned up (once one has, the others are not needed, and its own may
// overwrite them).
struct Found {
    own: u32,
    other: u32,
    own_sum: f32,
    other_sum: f32,
    // Shepard: the element whose centroid the query is, in either list.
    own_exact: u32,
    other_exact: u32,
}

// One store whichever list the element goes to: llvmpipe runs a SIMD group through both
// sides of a branch and its stores lane by lane (BENCHMARKS.md "What a branch saves on
// lavapipe"), so a store on each side was two per candidate.
fn take(f: ptr<function, Found>, base: u32, k: u32, w: f32, own: bool) {
    if w <= 0.0 {
        return;
    }
    let cap = params.capacity;
    var slot = INVALID;
    if own {
        if (*f).own < cap {
            slot = base + (*f).own;
        }
        (*f).own = (*f).own + 1u;
        (*f).own_sum = (*f).own_sum + w;
        if w >= INF_DISTANCE {
            (*f).own_exact = k;
        }
    } else {
        if (*f).own == 0u && (*f).other < cap {
            slot = base + cap - 1u - (*f).other;
        }
        (*f).other = (*f).other + 1u;
        (*f).other_sum = (*f).other_sum + w;
        if w >= INF_DISTANCE {
            (*f).other_exact = k;
        }
    }
    if slot != INVALID {
        entries[slot] = vec2<u32>(k, bitcast<u32>(w));
    }
}

@compute @workgroup_size(64)
fn eval_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let q = linear_workgroup(wid, nwg) * 64u + lid;
    if q >= params.num_queries {
        return;
    }
    let p = queries[q].position;
    let n = queries[q].normal;
    let group = queries[q].group;
    let base = q * params.capacity;
    var f = Found(0u, 0u, 0.0, 0.0, INVALID, INVALID);
    if all(n == vec3<f32>(0.0)) {
        // No surface (a gather ray's miss or the back of a single-sided face): every basis
        // is 0 there (raw_weight needs a facing normal), so no element need be looked at.
    } else if params.basis == BASIS_SHEPARD {
        for (var k = 0u; k < params.num_elements; k = k + 1u) {
            let e = elements[k];
            let w = raw_weight(BASIS_SHEPARD, p, n, e.position, e.normal, 0.0, 0.0);
            take(&f, base, k, w, same_group(group, e.group));
        }
    } else {
        // Every element the point's cell lists, in element order; those whose support does
        // not reach the point weigh 0 (K(r) = 0 for r >= 1, G cut at r = 4), as the
        // support boxes hold the supports.
        // (The point's bucket, then the wide list: wgsl/shared/support_grid.wgsl.)
        var walk = grid_walk(p);
        for (var k = grid_next(&walk); k != GRID_NONE; k = grid_next(&walk)) {
            // Field by field: a whole Site would be 20 scalar loads on a CPU adapter.
            let r = radii[k];
            let w = raw_weight(params.basis, p, n, elements[k].position, elements[k].normal, r.x, r.y);
            take(&f, base, k, w, same_group(group, elements[k].group));
        }
    }
    // The own group's elements where any covers the point, else the others (moved from the
    // back of the slots to the front, in order: each source slot lies at or after its
    // destination, so none is overwritten before it is read).
    var count = f.own;
    var sum = f.own_sum;
    var exact = f.own_exact;
    if f.own == 0u {
        count = f.other;
        sum = f.other_sum;
        exact = f.other_exact;
        let stored = min(count, params.capacity);
        let first = params.capacity - stored;
        for (var j = 0u; j < stored; j = j + 1u) {
            entries[base + j] = entries[base + first + j];
        }
    }
    counts[q] = count;
    let stored = min(count, params.capacity);
    for (var j = 0u; j < stored; j = j + 1u) {
        let e = entries[base + j];
        var phi = bitcast<f32>(e.y);
        if exact != INVALID {
            phi = select(0.0, 1.0, e.x == exact); // Shepard interpolates at its centroids
        } else if params.basis != BASIS_GAUSSIAN {
            phi = phi / sum; // phi_L and phi_S: partition of unity
        }
        entries[base + j] = vec2<u32>(e.x, bitcast<u32>(phi));
    }
}

// phi_S with every element in its own slot (slot k = element k; phi 0 where it does not
// count), for the gather estimator's dense rows (wgsl/compact_rows.wgsl `dense_main`,
// src/solve/transfer.rs): a global basis has about every element at every hit, so a
// receiver's row is dense, and summing its M rays' phi per element needs them at fixed
// places. `capacity` = the number of elements. The same weights, choice of group, exact
// hits and sums in the same order as eval_main, so phi is the same bit for bit. Count: the
// elements where phi > 0, as eval_main's (0: no element counts there).
@compute @workgroup_size(64)
fn shepard_dense_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let q = linear_workgroup(wid, nwg) * 64u + lid;
    if q >= params.num_queries {
        return;
    }
    let p = queries[q].position;
    let n = queries[q].normal;
    let group = queries[q].group;
    let base = q * params.capacity;
    let ne = min(params.num_elements, params.capacity);
    if all(n == vec3<f32>(0.0)) {
        // No surface: no slot is read (dense_main skips a ray whose count is 0).
        counts[q] = 0u;
        return;
    }
    var own = 0u;
    var other = 0u;
    var own_sum = 0.0;
    var other_sum = 0.0;
    var own_exact = INVALID;
    var other_exact = INVALID;
    // Raw weights first (slot k keeps w_k until the second loop normalises it).
    for (var k = 0u; k < ne; k = k + 1u) {
        let e = elements[k];
        let w = raw_weight(BASIS_SHEPARD, p, n, e.position, e.normal, 0.0, 0.0);
        entries[base + k] = vec2<u32>(k, bitcast<u32>(w));
        if w <= 0.0 {
            continue;
        }
        if same_group(group, e.group) {
            own = own + 1u;
            own_sum = own_sum + w;
            if w >= INF_DISTANCE {
                own_exact = k;
            }
        } else {
            other = other + 1u;
            other_sum = other_sum + w;
            if w >= INF_DISTANCE {
                other_exact = k;
            }
        }
    }
    // The own group's elements where any covers the point, else the others.
    let use_own = own > 0u;
    let sum = select(other_sum, own_sum, use_own);
    let exact = select(other_exact, own_exact, use_own);
    for (var k = 0u; k < ne; k = k + 1u) {
        let w = bitcast<f32>(entries[base + k].y);
        var phi = 0.0;
        if w > 0.0 && (!use_own || same_group(group, elements[k].group)) {
            if exact != INVALID {
                phi = select(0.0, 1.0, k == exact); // Shepard interpolates at its centroids
            } else {
                phi = w / sum;
            }
        }
        entries[base + k] = vec2<u32>(k, bitcast<u32>(phi));
    }
    counts[q] = select(other, own, use_own);
}
