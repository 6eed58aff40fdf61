// Per-element sums of basis values (method.md M5; src/solve/integrals.rs), from the
// (element, phi) lists that wgsl/basis_eval.wgsl writes for a batch of query points:
//   accumulate_main: every stored entry adds phi to its element's sum, and phi / (the sum
//                    of phi at that point) to its share: for a partition of unity the two
//                    are equal; for phi_G the share is the element's part of the area. The
//                    sums are 64-bit fixed point (two u32 words, carry by wrap detection),
//                    so the result is exact and independent of the order the threads add
//                    in: no float atomics, the same answer on every run.
//   weights_main:    w_k = (sum_k / queries) * total sampled area: the Monte Carlo integral
//                    of phi_k over the surface from area-uniform query points (the
//                    pairwise estimator's point-source intensity, paper section VII).
//   radius_main:     the paper's estimate instead: pi alpha^2 / m for the partitions of
//                    unity, 2 pi alpha^2 for phi_G (paper section VII, method.md M5).
//   row_scale_main:  share_k / sum_k: turns a value at centroid k into a coefficient for an
//                    unnormalised basis (phi_G): element k then carries the power of the
//                    value over its share of the area (src/solve/integrals.rs).

#include "shared/dispatch.wgsl"
#include "shared/basis.wgsl"

// Keep in sync with src/solve/integrals.rs `SumParams`.
struct SumParams {
    num_queries: u32,
    capacity: u32,
    num_elements: u32,
    num_tris: u32,
    // All query points of the integral (over every batch).
    total_queries: f32,
    basis: u32,
    neighbors: u32,
    max_radius: f32,
}

@group(0) @binding(0) var<uniform> params: SumParams;
@group(0) @binding(1) var<storage, read> entries: array<vec2<u32>>;
@group(0) @binding(2) var<storage, read> counts: array<u32>;
// (low, high) words of each element's fixed-point sum of phi, then of its share.
@group(0) @binding(3) var<storage, read_write> sums: array<atomic<u32>>;
// Cumulative face area (wgsl/centroids.wgsl): the last entry is the sampled total.
@group(0) @binding(4) var<storage, read> cdf: array<f32>;
// (alpha, alpha-dot) per element (wgsl/radii.wgsl).
@group(0) @binding(5) var<storage, read> radii: array<vec2<f32>>;
// One value per element (weights) or per query (row sums).
@group(0) @binding(6) var<storage, read_write> out: array<f32>;

// Fixed-point scale: phi <= 1 is kept to 2^-20.
const FIXED_ONE: f32 = 1048576.0;
const PI: f32 = 3.141592653589793;

fn add_fixed(word: u32, value: f32) {
    let v = u32(round(clamp(value, 0.0, 1.0) * FIXED_ONE));
    let old = atomicAdd(&sums[word], v);
    if old + v < old {
        atomicAdd(&sums[word + 1u], 1u);
    }
}

fn load_fixed(word: u32) -> f32 {
    let lo = atomicLoad(&sums[word]);
    let hi = atomicLoad(&sums[word + 1u]);
    return (f32(hi) * 4294967296.0 + f32(lo)) / FIXED_ONE;
}

@compute @workgroup_size(64)
fn accumulate_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let q = linear_workgroup(wid, nwg) * 64u + lid;
    if q >= params.num_queries {
        return;
    }
    let c = min(counts[q], params.capacity);
    var total = 0.0;
    for (var e = 0u; e < c; e = e + 1u) {
        total = total + bitcast<f32>(entries[q * params.capacity + e].y);
    }
    for (var e = 0u; e < c; e = e + 1u) {
        let en = entries[q * params.capacity + e];
        let phi = bitcast<f32>(en.y);
        add_fixed(4u * en.x, phi);
        add_fixed(4u * en.x + 2u, phi / total);
    }
}

@compute @workgroup_size(64)
fn weights_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let k = linear_workgroup(wid, nwg) * 64u + lid;
    if k >= params.num_elements {
        return;
    }
    out[k] = load_fixed(4u * k) / params.total_queries * cdf[params.num_tris - 1u];
}

@compute @workgroup_size(64)
fn radius_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let k = linear_workgroup(wid, nwg) * 64u + lid;
    if k >= params.num_elements {
        return;
    }
    let r = min(radii[k], vec2<f32>(params.max_radius));
    var w = 2.0 * PI * r.x * r.x;
    if params.basis == BASIS_LEHTINEN {
        w = PI * r.y * r.y / f32(params.neighbors);
    } else if params.basis == BASIS_SHEPARD {
        w = PI * r.x * r.x / f32(params.neighbors);
    }
    out[k] = w;
}

@compute @workgroup_size(64)
fn row_scale_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let k = linear_workgroup(wid, nwg) * 64u + lid;
    if k >= params.num_elements {
        return;
    }
    let raw = load_fixed(4u * k);
    // An element no point landed in keeps its value as its coefficient.
    out[k] = select(1.0, load_fixed(4u * k + 2u) / raw, raw > 0.0);
}
