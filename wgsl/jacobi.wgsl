// Jacobi / Neumann iteration of lambda = epsilon + R lambda (method.md M5;
// src/solve/jacobi.rs) with the pairwise estimator's dense scalar matrix:
//   lambda'_i = epsilon_i + k c_i rho_i sum_j G_ij lambda_j,
// k = 1 for the physical kernel, 1/2 for the paper's (M1), c_i the row scale that turns a
// value at centroid i into a coefficient (1 but for phi_G; epsilon comes already scaled:
// src/solve/integrals.rs). Eight invocations per row of the band bound as `g`, eight rows
// per workgroup; each workgroup also writes the largest relative change, residual and row
// sum of |R| of its rows (wgsl/shared/changes.wgsl), which wgsl/jacobi_gate.wgsl reduces to
// decide convergence and the Chebyshev acceleration's bound. After its plain steps the gate
// may give the steps a weight omega: lambda_{k+1} = lambda_{k-1} + omega (epsilon +
// R lambda_k - lambda_{k-1}) (wgsl/shared/changes.wgsl `accelerated`), lambda_{k-1} read
// from the slot the step writes.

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
// lambda_{k-1} in, lambda_{k+1} out (each row reads its own entry before writing it).
@group(0) @binding(6) var<storage, read_write> lambda_out: array<vec4<f32>>;
// Per workgroup of this band (wgsl/shared/changes.wgsl `step_change`).
@group(0) @binding(7) var<storage, read_write> changes: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read> state: JacobiState;

// Eight invocations share a row: lane k sums columns k, k + 8, ... so the eight read
// adjacent entries of the row (one vector load on a CPU adapter's 8-wide SIMD, one 32-byte
// segment on a GPU) and each streams its row in order; a workgroup holds 8 rows.
const LANES: u32 = 8u;
const ROWS_PER_GROUP: u32 = 8u;
// Each lane's part of the row: R lambda (xyz) and the sum of |G| (w).
var<workgroup> partial: array<vec4<f32>, 64>;

@compute @workgroup_size(64)
fn jacobi_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let wg = linear_workgroup(wid, nwg);
    let lane = lid % LANES;
    let r = wg * ROWS_PER_GROUP + lid / LANES;
    let n = params.count;
    var acc = vec3<f32>(0.0);
    var size = 0.0;
    if r < params.rows {
        let base = r * n;
        for (var j = lane; j < n; j = j + LANES) {
            let gij = g[base + j];
            acc = acc + gij * lambda_in[j].xyz;
            size = size + abs(gij);
        }
    }
    partial[lid] = vec4<f32>(acc, size);
    workgroupBarrier();
    var change = vec4<f32>(0.0);
    let omega = state.omega;
    if lane == 0u && r < params.rows {
        var sum = vec4<f32>(0.0);
        for (var k = 0u; k < LANES; k = k + 1u) {
            sum = sum + partial[lid + k];
        }
        let i = params.first_row + r;
        let albedo = sites[i].albedo;
        let scale = params.kernel_scale * row_scale[i];
        let jac = epsilon[i].xyz + scale * albedo * sum.xyz;
        let next = accelerated(jac, lambda_out[i].xyz, omega);
        let bound = abs(scale) * max(albedo.x, max(albedo.y, albedo.z)) * sum.w;
        change = step_change(next, jac, lambda_in[i].xyz, bound);
        lambda_out[i] = vec4<f32>(next, 0.0);
    }
    let largest = workgroup_max_change(lid, change);
    // Bands start at multiples of 64 rows, so their workgroups index `changes` apart.
    if lid == 0u && wg * ROWS_PER_GROUP < params.rows {
        changes[params.first_row / ROWS_PER_GROUP + wg] = largest;
    }
}
