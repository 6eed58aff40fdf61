// Basis evaluation at arbitrary surface points (method.md M4, M6; src/solve/bases.rs): for
// each query point, every element k with phi_k > 0 and its value, for phi_L (normalised:
// partition of unity), phi_G (not normalised) or phi_S (global, normalised, interpolating).
// phi_L and phi_G find their elements through the BVH over supports (bindings 0-4); phi_S
// visits every element. Up to `capacity` entries per query are stored; the count says how
// many there were (more than the capacity: the list is cut, the normalisation is not).

#include "shared/dispatch.wgsl"
#include "shared/traverse.wgsl"
#include "shared/site.wgsl"
#include "shared/basis.wgsl"

// Keep in sync with src/solve/bases.rs `EvalParams`.
struct EvalParams {
    num_queries: u32,
    num_elements: u32,
    basis: u32,
    capacity: u32,
}

@group(0) @binding(5) var<uniform> params: EvalParams;
@group(0) @binding(6) var<storage, read> elements: array<Site>;
@group(0) @binding(7) var<storage, read> radii: array<vec2<f32>>;
// Query points: position and shading normal (the Site layout; other fields unused).
@group(0) @binding(8) var<storage, read> queries: array<Site>;
// capacity entries per query: (element, bitcast<u32>(phi)).
@group(0) @binding(9) var<storage, read_write> entries: array<vec2<u32>>;
// Elements with phi > 0 at each query (0: a coverage gap).
@group(0) @binding(10) var<storage, read_write> counts: array<u32>;

fn point_in_box(p: vec3<f32>, lo: vec3<f32>, hi: vec3<f32>) -> bool {
    return all(p >= lo) && all(p <= hi);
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
    let base = q * params.capacity;
    var count = 0u;
    var sum = 0.0;
    var exact = INVALID; // Shepard: the query is a centroid
    if all(n == vec3<f32>(0.0)) {
        // No surface (a gather ray's miss or the back of a single-sided face): every basis
        // is 0 there (raw_weight needs a facing normal), so the walk would find nothing.
    } else if params.basis == BASIS_SHEPARD {
        for (var k = 0u; k < params.num_elements; k = k + 1u) {
            let e = elements[k];
            let w = raw_weight(BASIS_SHEPARD, p, n, e.position, e.normal, 0.0, 0.0);
            if w >= INF_DISTANCE {
                exact = k;
            }
            if w > 0.0 {
                if count < params.capacity {
                    entries[base + count] = vec2<u32>(k, bitcast<u32>(w));
                }
                count = count + 1u;
                sum = sum + w;
            }
        }
    } else if bvh_info.num_tris > 0u {
        var sp = 0u;
        var node = 0u;
        loop {
            let nd = load_node(node);
            var next = array<u32, 2>(INVALID, INVALID);
            let kids = array<u32, 2>(nd.left, nd.right);
            let lo = array<vec3<f32>, 2>(nd.lmin, nd.rmin);
            let hi = array<vec3<f32>, 2>(nd.lmax, nd.rmax);
            for (var c = 0u; c < 2u; c = c + 1u) {
                if kids[c] == INVALID || !point_in_box(p, lo[c], hi[c]) {
                    continue;
                }
                if (kids[c] & LEAF_BIT) == 0u {
                    next[c] = kids[c];
                    continue;
                }
                let k = load_tri(kids[c] & ~LEAF_BIT).id;
                // Field by field: a whole Site would be 20 scalar loads on a CPU adapter.
                let r = radii[k];
                let w = raw_weight(params.basis, p, n, elements[k].position, elements[k].normal, r.x, r.y);
                if w > 0.0 {
                    if count < params.capacity {
                        entries[base + count] = vec2<u32>(k, bitcast<u32>(w));
                    }
                    count = count + 1u;
                    sum = sum + w;
                }
            }
            if !advance(next[0], next[1], &walk_stack, &sp, &node) {
                break;
            }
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
