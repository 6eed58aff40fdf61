// Nominal radii (method.md M3; src/solve/radii.rs): for each site, the distance to its m-th
// nearest other site, both in the normal-sensitive site distance of M2
// (|p - q| / max(0, n_p . n_q): alpha, for phi_S and phi_G) and in Euclidean distance
// (alpha-dot, for phi_L), in one walk of the BVH over the sites that keeps both lists.
// alpha-dot counts every other site, or with `facing` only those alpha counts (normals
// within 90 degrees).
//
// The lists start from the sites within WINDOW places of this one in the buffer's order,
// and the walk skips those. In the solve the sites are in the site tree's Morton order
// (wgsl/order_sites.wgsl), so the window's sites are near and the walk starts with a tight
// bound: it skips every box farther than the larger of the two lists' m-th entries, which
// is exact because the site distance is never below the Euclidean one. In any other order
// the answer is the same (every other site is still met once), only found more slowly.
// Measured on lavapipe, 30,000 sites of the Cornell box: the stage took 2.3 s with two
// walks (Euclidean, then site distance) and no window, 0.5 s like this (of which about
// 0.25 s builds the site tree).

#include "shared/dispatch.wgsl"
#include "shared/bvh_walk.wgsl"
#include "shared/site.wgsl"
#include "shared/boxes.wgsl"

const MAX_NEIGHBORS: u32 = 32u; // keep in sync with src/solve/radii.rs
const WINDOW: u32 = 64u;

// Keep in sync with src/solve/radii.rs `RadiiParams`.
struct RadiiParams {
    count: u32,
    neighbors: u32,
    // 1: alpha-dot counts only the sites facing within 90 degrees, as alpha does
    // (src/solve/radii.rs `NeighborSet`); 0: every other site (method.md M3's wording).
    facing: u32,
    // The first site of this dispatch (src/solve/radii.rs splits the sites into ranges).
    first: u32,
}

@group(0) @binding(5) var<uniform> params: RadiiParams;
@group(0) @binding(6) var<storage, read> sites: array<Site>;
// (alpha, alpha-dot) per site; F32_MAX where fewer than m sites are within a finite site
// distance (normals all 90 degrees or more away).
@group(0) @binding(7) var<storage, read_write> radii: array<vec2<f32>>;
// Walks lavapipe's loop limit cut short (see the walk below): 0 on any other adapter.
@group(0) @binding(8) var<storage, read_write> cut: atomic<u32>;

// Insert v into the ascending list a[0..m] if it beats a[m-1]: a compare-and-swap down the
// whole list, m steps with no early exit. A loop that shifts the larger entries up and
// breaks at v's place (an insertion sort's step) gave wrong lists on llvmpipe through GL
// (Mesa 22.3.6; tests/radii.rs with GPURAD_TEST_BACKEND=all GPURAD_TEST_ADAPTER=1) and
// right ones through Vulkan; this form is right on both.
fn insert(a: ptr<function, array<f32, MAX_NEIGHBORS>>, m: u32, v_in: f32) {
    if v_in >= (*a)[m - 1u] {
        return;
    }
    var v = v_in;
    for (var k = 0u; k < m; k = k + 1u) {
        let x = (*a)[k];
        if v < x {
            (*a)[k] = v;
            v = x;
        }
    }
}

// Site j into both lists of squared distances: Euclidean and site distance. Field by
// field: a whole Site would be 20 scalar loads on a CPU adapter.
fn consider(eu: ptr<function, array<f32, MAX_NEIGHBORS>>, sd: ptr<function, array<f32, MAX_NEIGHBORS>>,
            m: u32, p: vec3<f32>, normal: vec3<f32>, j: u32) {
    let e = p - sites[j].position;
    let e2 = dot(e, e);
    let cosn = dot(normal, sites[j].normal);
    if cosn > 0.0 || params.facing == 0u {
        insert(eu, m, e2);
    }
    if cosn > 0.0 {
        insert(sd, m, e2 / (cosn * cosn));
    }
}

// One child of the walk's node: a leaf's site goes into the lists (the window's are there
// already); an internal child within the bound returns its squared distance to descend,
// anything else F32_MAX.
fn radii_child(child: u32, lo: vec3<f32>, hi: vec3<f32>, p: vec3<f32>, normal: vec3<f32>, m: u32,
               bound: f32, window_lo: u32, window_hi: u32,
               eu: ptr<function, array<f32, MAX_NEIGHBORS>>,
               sd: ptr<function, array<f32, MAX_NEIGHBORS>>) -> f32 {
    if child == INVALID {
        return F32_MAX;
    }
    let d2 = box_dist2(lo, hi, p);
    if d2 > bound {
        return F32_MAX;
    }
    if (child & LEAF_BIT) == 0u {
        return d2;
    }
    let j = load_tri(child & ~LEAF_BIT).id;
    if j < window_lo || j >= window_hi {
        consider(eu, sd, m, p, normal, j);
    }
    return F32_MAX;
}

@compute @workgroup_size(64)
fn radii_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = params.first + linear_workgroup(wid, nwg) * 64u + lid;
    if i >= params.count {
        return;
    }
    let m = clamp(params.neighbors, 1u, MAX_NEIGHBORS);
    let p = sites[i].position;
    let normal = sites[i].normal;
    var eu: array<f32, MAX_NEIGHBORS>; // squared Euclidean distances, ascending
    var sd: array<f32, MAX_NEIGHBORS>; // squared site distances, ascending
    for (var k = 0u; k < MAX_NEIGHBORS; k = k + 1u) {
        eu[k] = F32_MAX;
        sd[k] = F32_MAX;
    }
    let window_lo = i - min(i, WINDOW);
    let window_hi = min(params.count, i + WINDOW + 1u);
    for (var j = window_lo; j < window_hi; j = j + 1u) {
        if j != i {
            consider(&eu, &sd, m, p, normal, j);
        }
    }
    // lavapipe ends every loop of an invocation once all of them together have run 65,535
    // iterations (llvmpipe's LP_MAX_TGSI_LOOP_ITERATIONS, shared by the invocation's loops),
    // silently: a walk cut there misses sites. So the walk is one loop iteration per node
    // (the two children without a loop; `insert` loops only to shift a site in). Measured
    // with pruning switched off (a scratch change, Cornell box): walks of the whole tree
    // finished at 10,000 sites and were cut at 14,000, against about 6,400 nodes before.
    // Real walks tighten their bound as the lists fill; `finished` says whether the walk
    // ended by itself, and a cut one is counted in `cut` for the host (tests/radii.rs
    // `radii_are_exact_where_the_walks_are_long` requires none).
    var sp = 0u;
    var node = 0u;
    var finished = false;
    loop {
        let nd = load_node(node);
        let bound = max(eu[m - 1u], sd[m - 1u]);
        let d0 = radii_child(nd.left, nd.lmin, nd.lmax, p, normal, m, bound,
                             window_lo, window_hi, &eu, &sd);
        let d1 = radii_child(nd.right, nd.rmin, nd.rmax, p, normal, m, bound,
                             window_lo, window_hi, &eu, &sd);
        let next0 = select(INVALID, nd.left, d0 < F32_MAX);
        let next1 = select(INVALID, nd.right, d1 < F32_MAX);
        let near_first = d0 <= d1;
        if !advance(select(next1, next0, near_first), select(next0, next1, near_first),
                    &walk_stack, &sp, &node) {
            finished = true;
            break;
        }
    }
    if !finished {
        atomicAdd(&cut, 1u);
    }
    let alpha = select(F32_MAX, sqrt(sd[m - 1u]), sd[m - 1u] < F32_MAX);
    let alpha_dot = select(F32_MAX, sqrt(eu[m - 1u]), eu[m - 1u] < F32_MAX);
    radii[i] = vec2<f32>(alpha, alpha_dot);
}
