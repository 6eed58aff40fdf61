// Jacobi / Neumann iteration of lambda = epsilon + R lambda (method.md M5;
// src/solve/jacobi.rs) with the pairwise estimator's dense scalar matrix:
//   lambda'_i = epsilon_i + k c_i rho_i sum_j G_ij lambda_j,
// k = 1 for the physical kernel, 1/2 for the paper's (M1), c_i the row scale that turns a
// value at centroid i into a coefficient (1 but for phi_G; epsilon comes already scaled:
// src/solve/integrals.rs). One thread per row of the band
// bound as `g`; each workgroup also writes the largest relative and absolute change of its
// rows, which the host reads to decide convergence.

#include "shared/dispatch.wgsl"
#include "shared/site.wgsl"
#include "shared/changes.wgsl"

// Keep in sync with src/solve/jacobi.rs `JacobiParams`.
struct JacobiParams {
    count: u32,
    first_row: u32,
    rows: u32,
    kernel_scale: f32,
}

@group(0) @binding(0) var<uniform> params: JacobiParams;
@group(0) @binding(1) var<storage, read> sites: array<Site>;
@group(0) @binding(2) var<storage, read> g: array<f32>;
@group(0) @binding(3) var<storage, read> epsilon: array<vec4<f32>>;
// c_i for row i (src/solve/jacobi.rs `Rhs`): 1 except for phi_G.
@group(0) @binding(4) var<storage, read> row_scale: array<f32>;
@group(0) @binding(5) var<storage, read> lambda_in: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> lambda_out: array<vec4<f32>>;
// Per workgroup of this band: (max relative change, max absolute change).
@group(0) @binding(7) var<storage, read_write> changes: array<vec2<f32>>;

@compute @workgroup_size(64)
fn jacobi_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let wg = linear_workgroup(wid, nwg);
    let r = wg * 64u + lid;
    var change = vec2<f32>(0.0);
    if r < params.rows {
        let i = params.first_row + r;
        let n = params.count;
        var acc = vec3<f32>(0.0);
        for (var j = 0u; j < n; j = j + 1u) {
            acc = acc + g[r * n + j] * lambda_in[j].xyz;
        }
        let next = epsilon[i].xyz + params.kernel_scale * row_scale[i] * sites[i].albedo * acc;
        change = channel_change(next, lambda_in[i].xyz);
        lambda_out[i] = vec4<f32>(next, 0.0);
    }
    let largest = workgroup_max_change(lid, change);
    // Bands start at multiples of 64 rows, so their workgroups index `changes` apart.
    if lid == 0u && wg * 64u < params.rows {
        changes[params.first_row / 64u + wg] = largest;
    }
}
