// Jacobi / Neumann iteration with the gather estimator's sparse rows (method.md M5;
// src/solve/jacobi.rs): row i is one span of (element, phi) entries, its M rays' basis
// lists (wgsl/basis_eval.wgsl's output packed by wgsl/compact_rows.wgsl, their repeated
// elements mostly merged by its merge_main and repacked by wgsl/repack_rows.wgsl), so
//   lambda'_i = epsilon_i + k c_i rho_i (1 / M) sum over the span of phi lambda_element
// (c_i as in wgsl/jacobi.wgsl).
// Repeats the merge let through simply add. Changes per workgroup, and the Chebyshev
// acceleration (wgsl/shared/changes.wgsl `accelerated`), as in wgsl/jacobi.wgsl.

#include "shared/dispatch.wgsl"
#include "shared/site.wgsl"
#include "shared/changes.wgsl"

// Keep in sync with src/solve/jacobi.rs `SparseParams`.
// One chunk of rows, first_row .. first_row + rows (src/solve/transfer.rs `SparseChunk`).
struct SparseParams {
    count: u32,
    rays_per_receiver: u32,
    first_row: u32,
    rows: u32,
    kernel_scale: f32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<uniform> params: SparseParams;
@group(0) @binding(1) var<storage, read> sites: array<Site>;
@group(0) @binding(2) var<storage, read> entries: array<vec2<u32>>;
// (start, length) of each row's entries.
@group(0) @binding(3) var<storage, read> spans: array<vec2<u32>>;
@group(0) @binding(4) var<storage, read> epsilon: array<vec4<f32>>;
// c_i for row i (src/solve/jacobi.rs `Rhs`): 1 except for phi_G.
@group(0) @binding(5) var<storage, read> row_scale: array<f32>;
@group(0) @binding(6) var<storage, read> lambda_in: array<vec4<f32>>;
// lambda_{k-1} in, lambda_{k+1} out (each row reads its own entry before writing it).
@group(0) @binding(7) var<storage, read_write> lambda_out: array<vec4<f32>>;
// Per workgroup of this chunk (wgsl/shared/changes.wgsl `step_change`).
@group(0) @binding(8) var<storage, read_write> changes: array<vec4<f32>>;
@group(0) @binding(9) var<storage, read> state: JacobiState;

@compute @workgroup_size(64)
fn jacobi_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let wg = linear_workgroup(wid, nwg);
    let r = wg * 64u + lid;
    var change = vec4<f32>(0.0);
    let omega = state.omega;
    if r < params.rows {
        let i = params.first_row + r;
        var acc = vec3<f32>(0.0);
        // sum |phi|: the row's sum of |R| over its max-albedo channel, for the bound.
        var size = 0.0;
        let span = spans[r];
        for (var e = span.x; e < span.x + span.y; e = e + 1u) {
            let en = entries[e];
            let phi = bitcast<f32>(en.y);
            acc = acc + phi * lambda_in[en.x].xyz;
            size = size + abs(phi);
        }
        let m = f32(params.rays_per_receiver);
        let albedo = sites[i].albedo;
        let scale = params.kernel_scale * row_scale[i];
        let jac = epsilon[i].xyz + scale * albedo * acc / m;
        let old = lambda_in[i].xyz;
        let next = accelerated(jac, lambda_out[i].xyz, omega);
        let bound = abs(scale) * max(albedo.x, max(albedo.y, albedo.z)) * size / m;
        change = step_change(next, jac, old, bound);
        lambda_out[i] = vec4<f32>(next, 0.0);
    }
    let largest = workgroup_max_change(lid, change);
    // Chunks start at multiples of 64 rows, so their workgroups index `changes` apart.
    if lid == 0u && wg * 64u < params.rows {
        changes[params.first_row / 64u + wg] = largest;
    }
}
