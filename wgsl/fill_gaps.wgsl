// Coverage-gap fill for phi_L (src/solve/coverage.rs): where no element covers a probe (a
// point sampled area-uniform like the centroids), the nearest centroid whose normal faces
// within 90 degrees of the probe's grows its Euclidean radius alpha-dot to `reach` times
// the distance, so that psi_L of method.md M4 is positive there and phi_L is defined. The nominal radius of M3 leaves such holes
// wherever the random sampling left a patch farther than every facing neighbour's m-th
// neighbour (BENCHMARKS.md, "Coverage at edges" and "Filling coverage gaps").
//
//   first, wgsl/coverage_check.wgsl: whether any element covers each probe (`covered`);
//   largest_radius_main: the largest cap (tally[3]; `caps` below), once per fill: it bounds
//               fill_main's walks;
//   fill_main:  bindings 0-4 hold the tree over the sites (leaf ids: site indices); for
//               each uncovered probe, the nearest facing site, whose radius grows.
// Deterministic: each probe's choice reads the nominal radii only, and the grown radii are
// a maximum (atomicMax of non-negative f32 bits, which order as u32), whatever order the
// invocations run in.

#include "shared/dispatch.wgsl"
#include "shared/bvh_walk.wgsl"
#include "shared/site.wgsl"
#include "shared/basis.wgsl"
#include "shared/boxes.wgsl"

#include "shared/fill_params.wgsl"

@group(0) @binding(5) var<uniform> params: FillParams;
// The probes: position and shading normal (the Site layout).
@group(0) @binding(6) var<storage, read> probes: array<Site>;
// Per probe: 1 where an element covers it, 0 (a gap) where none does (check_main).
@group(0) @binding(7) var<storage, read_write> covered: array<u32>;
@group(0) @binding(8) var<storage, read> sites: array<Site>;
// The nominal (alpha, alpha-dot) per site (wgsl/radii.wgsl).
@group(0) @binding(9) var<storage, read> radii: array<vec2<f32>>;
// The grown radii: a copy of `radii` as u32 words, alpha-dot of site k at 2k + 1.
@group(0) @binding(10) var<storage, read_write> grown: array<atomic<u32>>;
// Per site: 1 once it has grown (counts each grown element once).
@group(0) @binding(11) var<storage, read_write> touched: array<atomic<u32>>;
// Gap probes, elements grown, gap probes left (no facing site, or one too far), and the
// largest nominal alpha-dot as f32 bits (largest_radius_main).
@group(0) @binding(12) var<storage, read_write> tally: array<atomic<u32>, 4>;
// (alpha, alpha-dot) whose alpha-dot times max_growth caps a growth: the radii before the
// occlusion bound shrank them (src/solve/occlusion.rs), or `radii` where it did not run.
@group(0) @binding(13) var<storage, read> caps: array<vec2<f32>>;

// One child of the walk's node: a leaf's site becomes the best if it faces the probe and is
// nearer (ties to the lower index, so the answer does not depend on the walk's order); an
// internal child within the bound returns its squared distance to descend, else F32_MAX.
fn nearest_child(child: u32, lo: vec3<f32>, hi: vec3<f32>, p: vec3<f32>, normal: vec3<f32>,
                 best: ptr<function, f32>, best_k: ptr<function, u32>) -> f32 {
    if child == INVALID {
        return F32_MAX;
    }
    let d2 = box_dist2(lo, hi, p);
    if d2 > *best {
        return F32_MAX;
    }
    if (child & LEAF_BIT) == 0u {
        return d2;
    }
    let j = load_tri(child & ~LEAF_BIT).id;
    if dot(normal, sites[j].normal) > 0.0 {
        let e = p - sites[j].position;
        let e2 = dot(e, e);
        if e2 < *best || (e2 == *best && j < *best_k) {
            *best = e2;
            *best_k = j;
        }
    }
    return F32_MAX;
}

// Radii are not negative, so their f32 bits order as u32 and atomicMax takes the largest.
// A site with fewer than m facing neighbours has alpha-dot F32_MAX (wgsl/radii.wgsl): it
// covers every point it faces, so it never takes a probe, and it would lift the bound to
// infinity; it is left out.
@compute @workgroup_size(64)
fn largest_radius_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let k = linear_workgroup(wid, nwg) * 64u + lid;
    if k < params.num_sites && caps[k].y < F32_MAX {
        atomicMax(&tally[3], bitcast<u32>(caps[k].y));
    }
}

@compute @workgroup_size(64)
fn fill_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let q = linear_workgroup(wid, nwg) * 64u + lid;
    if q >= params.num_probes || covered[q] != 0u {
        return;
    }
    atomicAdd(&tally[0], 1u);
    let p = probes[q].position;
    let normal = probes[q].normal;
    // No site farther than the largest nominal radius times max_growth / reach can take the
    // probe (its radius would have to grow past max_growth times its own), so the walk
    // starts with that bound (a hair over, for the rounding of need below): a probe that
    // no site near it faces ends its walk there, as one with no facing site at all (left),
    // instead of walking the whole tree. One loop iteration per node, as wgsl/radii.wgsl:
    // lavapipe ends a loop past 65,535 iterations, which the bound keeps walks far from.
    let reach_max = bitcast<f32>(atomicLoad(&tally[3])) * params.max_growth / params.reach;
    var best = min(reach_max * reach_max * 1.0001, F32_MAX);
    var best_k = INVALID;
    var sp = 0u;
    var node = 0u;
    if bvh_info.num_tris > 0u {
        loop {
            let nd = load_node(node);
            let d0 = nearest_child(nd.left, nd.lmin, nd.lmax, p, normal, &best, &best_k);
            let d1 = nearest_child(nd.right, nd.rmin, nd.rmax, p, normal, &best, &best_k);
            let next0 = select(INVALID, nd.left, d0 < F32_MAX);
            let next1 = select(INVALID, nd.right, d1 < F32_MAX);
            let near_first = d0 <= d1;
            if !advance(select(next1, next0, near_first), select(next0, next1, near_first),
                        &walk_stack, &sp, &node) {
                break;
            }
        }
    }
    if best_k == INVALID {
        atomicAdd(&tally[2], 1u);
        return;
    }
    let need = sqrt(best) * params.reach;
    if need > caps[best_k].y * params.max_growth {
        atomicAdd(&tally[2], 1u);
        return;
    }
    atomicMax(&grown[2u * best_k + 1u], bitcast<u32>(need));
    if atomicExchange(&touched[best_k], 1u) == 0u {
        atomicAdd(&tally[1], 1u);
    }
}
