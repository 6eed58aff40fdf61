// The Jacobi iteration's stopping rule on the GPU (src/solve/jacobi.rs `Jacobi::solve_from`),
// dispatched after every step so the host never waits between iterations: reduce the step's
// per-workgroup changes (wgsl/shared/changes.wgsl), count the iteration, and once the
// largest relative change is below the tolerance, or a value was not finite, mark the
// iteration stopped and zero the indirect dispatch sizes of every band's step. The steps the
// host recorded past that point then run no workgroups, and this gate leaves the state as
// it is. A separate file because the dispatch-size buffer must not be bound to the kernels
// it sizes.

#include "shared/changes.wgsl"

// Keep in sync with src/solve/jacobi.rs `GateParams`.
struct GateParams {
    // Entries of `changes` (workgroups of one step over all bands).
    entries: u32,
    // Bands (or chunks) of the transfer: one dispatch size each in `args`.
    bands: u32,
    tolerance: f32,
    pad: u32,
}

// Keep in sync with src/solve/jacobi.rs `JacobiState`.
struct JacobiState {
    // Steps run (the one this gate follows included).
    iterations: u32,
    // 0 running, 1 converged, 2 a value was not finite.
    stop: u32,
    // Largest relative and absolute change of the last step run.
    relative_change: f32,
    residual: f32,
}

@group(0) @binding(0) var<uniform> params: GateParams;
@group(0) @binding(1) var<storage, read> changes: array<vec2<f32>>;
@group(0) @binding(2) var<storage, read_write> state: JacobiState;
// Per band: the indirect dispatch size (x, y, z) of its step and a pad word.
@group(0) @binding(3) var<storage, read_write> args: array<vec4<u32>>;

@compute @workgroup_size(64)
fn gate_main(@builtin(local_invocation_index) lid: u32) {
    var largest = vec2<f32>(0.0);
    for (var i = lid; i < params.entries; i = i + 64u) {
        largest = max(largest, changes[i]);
    }
    let change = workgroup_max_change(lid, largest);
    if lid != 0u || state.stop != 0u {
        return;
    }
    state.iterations = state.iterations + 1u;
    state.relative_change = change.x;
    state.residual = change.y;
    if change.x >= NON_FINITE_CHANGE {
        state.stop = 2u;
    } else if change.x < params.tolerance {
        state.stop = 1u;
    }
    if state.stop != 0u {
        for (var b = 0u; b < params.bands; b = b + 1u) {
            args[b] = vec4<u32>(0u, 1u, 1u, 0u);
        }
    }
}
