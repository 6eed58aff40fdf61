// What a step of the iteration reports per workgroup (wgsl/jacobi.wgsl and
// wgsl/jacobi_sparse.wgsl), for wgsl/jacobi_gate.wgsl: the largest relative change of an
// element, the largest residual |epsilon + R lambda - lambda|, the largest row sum of |R|
// (the bound on R's spectral radius that the Chebyshev acceleration takes: src/solve/
// jacobi.rs `Iteration`) and the largest relative residual, reduced by a tree in shared
// memory over the 64 invocations. Call `workgroup_max_change` from uniform control flow.

var<workgroup> wg_change: array<vec4<f32>, 64>;

// The change that marks a non-finite result (the iteration diverged). WGSL lets an
// implementation assume that floats are finite, so a NaN could vanish in a max; the flag is
// a finite value above any real change (those are capped at 1e30 below).
const NON_FINITE_CHANGE: f32 = 3.0e38;

// Whether any channel is infinite or NaN, read from the bits (an exponent of all ones),
// which no floating-point assumption can fold away.
fn any_non_finite(v: vec3<f32>) -> bool {
    let exponent = bitcast<vec3<u32>>(v) & vec3<u32>(0x7f800000u);
    return any(exponent == vec3<u32>(0x7f800000u));
}

// One row's report over the channels: (max relative change of `next` against `old`, max
// |jac - old|, the row's sum of |R|, max |jac - old| / |jac|), `jac` = epsilon + R old (the
// plain step) and `next` the new value (`jac` itself unless accelerated, and then the first
// and last are the same). The last, the relative residual, is what the acceleration
// watches: an accelerated step moves lambda by omega times more than the plain step would,
// so its change does not follow Chebyshev's polynomial, its residual does. All but the
// bound NON_FINITE_CHANGE when `next` is not finite.
fn step_change(next: vec3<f32>, jac: vec3<f32>, old: vec3<f32>, row_bound: f32) -> vec4<f32> {
    if any_non_finite(next) {
        return vec4<f32>(NON_FINITE_CHANGE, NON_FINITE_CHANGE, 0.0, NON_FINITE_CHANGE);
    }
    let diff = abs(next - old);
    let rel = diff / max(abs(next), vec3<f32>(1e-30));
    let res = abs(jac - old);
    let rel_res = res / max(abs(jac), vec3<f32>(1e-30));
    let c = vec3<f32>(max(rel.x, max(rel.y, rel.z)), max(res.x, max(res.y, res.z)),
                      max(rel_res.x, max(rel_res.y, rel_res.z)));
    let capped = min(c, vec3<f32>(1e30));
    return vec4<f32>(capped.xy, min(row_bound, 1e30), capped.z);
}

fn workgroup_max_change(lid: u32, change: vec4<f32>) -> vec4<f32> {
    wg_change[lid] = change;
    workgroupBarrier();
    for (var s = 32u; s > 0u; s = s >> 1u) {
        if lid < s {
            wg_change[lid] = max(wg_change[lid], wg_change[lid + s]);
        }
        workgroupBarrier();
    }
    return wg_change[0];
}

// Keep in sync with src/solve/jacobi.rs `JacobiState`: the iteration's state, which
// wgsl/jacobi_gate.wgsl writes after every step and the steps read (`omega`).
struct JacobiState {
    // Steps run (the one the last gate followed included).
    iterations: u32,
    // 0 running, 1 converged, 2 a value was not finite.
    stop: u32,
    // Largest relative change and residual of the last step run.
    relative_change: f32,
    residual: f32,
    // The Chebyshev acceleration (wgsl/jacobi_gate.wgsl): the run's sigma, and the next
    // step's weight omega (0: a plain step).
    sigma: f32,
    omega: f32,
    // The smallest relative residual of the run (the guard's), the step it started at and
    // its relative residual then.
    best_change: f32,
    run_start: u32,
    run_change: f32,
    // The largest row sum of |R| (from the first step), capped at SIGMA_MAX.
    bound: f32,
    // Runs restarted with a raised sigma.
    restarts: u32,
    // FELL_BACK | RESTART.
    flags: u32,
    // The relative residual two steps before the first run (its sigma's estimate).
    early_change: f32,
}

// The guard ended the acceleration: the steps since are plain.
const FELL_BACK: u32 = 1u;
// The step just run is plain, and a run with the raised sigma starts after it.
const RESTART: u32 = 2u;

// The step's new value from the plain step `jac` = epsilon + R lambda_k and lambda_{k-1}
// (`prev`): Chebyshev's semi-iterative method (Golub and Varga 1961),
//   lambda_{k+1} = lambda_{k-1} + omega_{k+1} (jac - lambda_{k-1}),
// or `jac` itself where omega is 0 (the first step, the plain iteration, or after the
// guard), bit for bit the plain Jacobi step.
fn accelerated(jac: vec3<f32>, prev: vec3<f32>, omega: f32) -> vec3<f32> {
    if omega > 0.0 {
        return prev + omega * (jac - prev);
    }
    return jac;
}
