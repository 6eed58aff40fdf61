// Nominal radii (method.md M3; src/solve/radii.rs): for each site, the distance to its m-th
// nearest other site, both in the normal-sensitive site distance of M2
// (|p - q| / max(0, n_p . n_q): alpha, for phi_S and phi_G) and in Euclidean distance
// (alpha-dot, for phi_L), by two walks of the BVH over the sites. The first finds the m
// nearest in Euclidean distance. The second finds the m nearest in site distance, skipping
// every box farther than an upper bound on the m-th site distance: the site distances of
// the m Euclidean neighbours when they all face the same way (else no bound until the list
// fills), then the list's own m-th entry. Exact, because the site distance is never below
// the Euclidean one; and fast, because without the first walk's bound the second would
// search unpruned until it had met m same-facing sites (measured: 8x the node visits).

#include "shared/dispatch.wgsl"
#include "shared/traverse.wgsl"
#include "shared/site.wgsl"

const MAX_NEIGHBORS: u32 = 32u; // keep in sync with src/solve/radii.rs

// Keep in sync with src/solve/radii.rs `RadiiParams`.
struct RadiiParams {
    count: u32,
    neighbors: u32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(5) var<uniform> params: RadiiParams;
@group(0) @binding(6) var<storage, read> sites: array<Site>;
// (alpha, alpha-dot) per site; F32_MAX where fewer than m sites are within a finite site
// distance (normals all 90 degrees or more away).
@group(0) @binding(7) var<storage, read_write> radii: array<vec2<f32>>;

// Squared distance from p to the box (0 inside).
fn box_dist2(bmin: vec3<f32>, bmax: vec3<f32>, p: vec3<f32>) -> f32 {
    let d = max(max(bmin - p, p - bmax), vec3<f32>(0.0));
    return dot(d, d);
}

// Insert (v, id) into the ascending list a[0..m] (with ids) if it beats a[m-1].
fn insert_id(a: ptr<function, array<f32, MAX_NEIGHBORS>>, ids: ptr<function, array<u32, MAX_NEIGHBORS>>,
             m: u32, v: f32, id: u32) {
    if v >= (*a)[m - 1u] {
        return;
    }
    var k = m - 1u;
    while k > 0u && (*a)[k - 1u] > v {
        (*a)[k] = (*a)[k - 1u];
        (*ids)[k] = (*ids)[k - 1u];
        k = k - 1u;
    }
    (*a)[k] = v;
    (*ids)[k] = id;
}

// Insert v into the ascending list a[0..m] if it beats a[m-1].
fn insert(a: ptr<function, array<f32, MAX_NEIGHBORS>>, m: u32, v: f32) {
    if v >= (*a)[m - 1u] {
        return;
    }
    var k = m - 1u;
    while k > 0u && (*a)[k - 1u] > v {
        (*a)[k] = (*a)[k - 1u];
        k = k - 1u;
    }
    (*a)[k] = v;
}

@compute @workgroup_size(64)
fn radii_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 64u + lid;
    if i >= params.count {
        return;
    }
    let m = clamp(params.neighbors, 1u, MAX_NEIGHBORS);
    let me = sites[i];
    var eu: array<f32, MAX_NEIGHBORS>; // squared Euclidean distances, ascending
    var sd: array<f32, MAX_NEIGHBORS>; // squared site distances, ascending
    for (var k = 0u; k < MAX_NEIGHBORS; k = k + 1u) {
        eu[k] = F32_MAX;
        sd[k] = F32_MAX;
    }
    var eu_id: array<u32, MAX_NEIGHBORS>;
    var stack: array<u32, STACK_SIZE>;
    var sd_bound = F32_MAX;
    for (var walk = 0u; walk < 2u; walk = walk + 1u) {
        var sp = 0u;
        var node = 0u;
        loop {
            let nd = load_node(node);
            let bound = select(min(sd_bound, sd[m - 1u]), eu[m - 1u], walk == 0u);
            var next = array<u32, 2>(INVALID, INVALID);
            var dist = array<f32, 2>(F32_MAX, F32_MAX);
            let kids = array<u32, 2>(nd.left, nd.right);
            let lo = array<vec3<f32>, 2>(nd.lmin, nd.rmin);
            let hi = array<vec3<f32>, 2>(nd.lmax, nd.rmax);
            for (var c = 0u; c < 2u; c = c + 1u) {
                let child = kids[c];
                if child == INVALID {
                    continue;
                }
                let d2 = box_dist2(lo[c], hi[c], me.position);
                if d2 > bound {
                    continue;
                }
                if (child & LEAF_BIT) != 0u {
                    let j = load_tri(child & ~LEAF_BIT).id;
                    if j != i {
                        let o = sites[j];
                        let e = me.position - o.position;
                        let e2 = dot(e, e);
                        if walk == 0u {
                            insert_id(&eu, &eu_id, m, e2, j);
                        } else {
                            let cosn = dot(me.normal, o.normal);
                            if cosn > 0.0 {
                                insert(&sd, m, e2 / (cosn * cosn));
                            }
                        }
                    }
                } else {
                    next[c] = child;
                    dist[c] = d2;
                }
            }
            let near_first = dist[0] <= dist[1];
            if !advance(select(next[1], next[0], near_first), select(next[0], next[1], near_first),
                        &stack, &sp, &node) {
                break;
            }
        }
        if walk == 0u && eu[m - 1u] < F32_MAX {
            // The m Euclidean neighbours are m sites at known site distances: if all face
            // the same way, the m-th site distance is at most their largest.
            var b = 0.0;
            for (var k = 0u; k < m; k = k + 1u) {
                let c = dot(me.normal, sites[eu_id[k]].normal);
                b = select(F32_MAX, max(b, eu[k] / (c * c)), c > 0.0 && b < F32_MAX);
            }
            sd_bound = b;
        }
    }
    let alpha = select(F32_MAX, sqrt(sd[m - 1u]), sd[m - 1u] < F32_MAX);
    let alpha_dot = select(F32_MAX, sqrt(eu[m - 1u]), eu[m - 1u] < F32_MAX);
    radii[i] = vec2<f32>(alpha, alpha_dot);
}
