// The iteration's stopping rule and its acceleration on the GPU (src/solve/jacobi.rs
// `Jacobi::solve_from`), dispatched after every step so the host never waits between
// iterations: reduce the step's per-workgroup reports (wgsl/shared/changes.wgsl), count the
// iteration, and once the largest relative change is below the tolerance, or a value was
// not finite, mark the iteration stopped and zero the indirect dispatch sizes of every
// band's step. The steps the host recorded past that point then run no workgroups, and this
// gate leaves the state as it is. A separate file because the dispatch-size buffer must not
// be bound to the kernels it sizes.
//
// The acceleration (`accelerate` 1; src/solve/jacobi.rs `Iteration::Chebyshev`):
// Chebyshev's semi-iterative method for eigenvalues in [-sigma, sigma] (Golub and Varga
// 1961), with the adaptive choice of sigma of Hageman and Young (Applied Iterative Methods,
// 1981, chapter 5): after ESTIMATE_STEPS plain steps a run of accelerated steps,
//   omega_2 = 2 / (2 - sigma^2),  omega_{j+1} = 1 / (1 - sigma^2 omega_j / 4),
// the last two plain iterates standing for the run's first two. A run takes the error of
// every eigenvalue in the interval down by 1 / T_s(1 / sigma) in s steps, about
// (sigma / (1 + sqrt(1 - sigma^2)))^s, where plain steps take it down by rho(R)^s; a real
// eigenvalue mu past sigma (but below 1) decays by T_s(mu / sigma) / T_s(1 / sigma), more
// slowly, never diverging. So:
// - sigma starts at the plain steps' rate of fall of the largest relative residual (their
//   relative change) over their last two steps: a power iteration, which tends to rho(R)
//   from below; over two steps, since two surfaces facing each other give R eigenvalues
//   +-mu and their changes alternate (sphere_disk's fell by 0.016 and 0.89 in turn). At
//   most the largest row sum of |R| from the first step (R >= 0, so that bounds rho(R))
//   and SIGMA_MAX;
// - a run whose relative residual falls more slowly than (1 / T_s(1 / sigma))^ADAPT_DAMPING
//   solves T_s(mu / sigma) = its observed ratio for mu, and where that raises sigma, one
//   plain step starts a new run with it (at most up to the bound);
// - the interval holds R's eigenvalues where they are real, as for exact form factors (a
//   matrix similar to a symmetric one); complex ones outside the ellipse with foci
//   +-sigma through 1 make the accelerated steps grow. A relative residual past GUARD
//   times the smallest of the run ends the acceleration, and the plain steps that follow
//   converge from wherever it stood (a spectral radius below 1 is all they need).
// BENCHMARKS.md "Chebyshev's acceleration" has the steps it saves, and what a spectrum off
// the real axis costs.

#include "shared/changes.wgsl"

// Keep in sync with src/solve/jacobi.rs `GateParams`.
struct GateParams {
    // Entries of `changes` (workgroups of one step over all bands).
    entries: u32,
    // Bands (or chunks) of the transfer: one dispatch size each in `args`.
    bands: u32,
    tolerance: f32,
    // 1: Chebyshev's acceleration where the bound allows it; 0: plain steps throughout.
    accelerate: u32,
}

// Plain steps before the first run, whose residuals' rate of fall starts sigma (the Cornell
// box at 1,200 elements, whose plain steps fall by about 0.58: 0.585 over steps 4 to 6,
// where the largest absolute residual's ratio after step 4 gave 0.47).
const ESTIMATE_STEPS: u32 = 6u;
// sigma is at most this: omega tends to 2 / (1 + sqrt(1 - sigma^2)), and a sigma near 1
// gains little while amplifying rounding.
const SIGMA_MAX: f32 = 0.999;
// A run adapts sigma from its third step on, while T_s(1 / sigma) is below e^40 (past it
// no residual above ADAPT_FLOOR is left to observe) and its relative residual is above
// ADAPT_FLOOR (f32 sums leave relative residuals of 1e-7 or so that no longer shrink).
const ADAPT_MIN_STEPS: u32 = 3u;
const ADAPT_FLOOR: f32 = 1e-5;
// Hageman and Young's damping: a run is slow where its residuals' ratio exceeds the
// predicted one to this power.
const ADAPT_DAMPING: f32 = 0.75;
// The guard: growth by 8 over the run's smallest relative residual is divergence, not the
// wandering of a run's residuals. A model of this gate (BENCHMARKS.md) found no real
// spectrum whose residuals rose past 2, but watching changes instead a sound run at albedo
// 0.95 did; 8 keeps a margin, at a cost on a cyclic spectrum (95 steps at 2, 110 at 8).
const GUARD: f32 = 8.0;

@group(0) @binding(0) var<uniform> params: GateParams;
@group(0) @binding(1) var<storage, read> changes: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> state: JacobiState;
// Per band: the indirect dispatch size (x, y, z) of its step and a pad word.
@group(0) @binding(3) var<storage, read_write> args: array<vec4<u32>>;

// A run from this step on with `sigma` (none where sigma is not in (0, SIGMA_MAX]): the
// next step takes omega_2.
fn start_run(sigma: f32, change: f32) {
    if sigma > 0.0 && sigma <= SIGMA_MAX {
        state.sigma = sigma;
        state.omega = 2.0 / (2.0 - sigma * sigma);
        state.run_start = state.iterations;
        state.run_change = change;
        state.best_change = change;
    } else {
        state.sigma = 0.0;
        state.omega = 0.0;
    }
}

// After an accelerated step with relative residual `change`: the guard, sigma's
// adaptation, or the next weight.
fn accelerated_step(change: f32) {
    if change > GUARD * state.best_change {
        state.omega = 0.0;
        state.flags = state.flags | FELL_BACK;
        return;
    }
    state.best_change = min(state.best_change, change);
    let sigma = state.sigma;
    let s = state.iterations - state.run_start;
    let z = f32(s) * acosh(1.0 / sigma);
    if s >= ADAPT_MIN_STEPS && z < 40.0 && change > ADAPT_FLOOR {
        let ts = cosh(z);
        let q = change / state.run_change;
        if q * ts > 1.0 && q > pow(ts, -ADAPT_DAMPING) {
            let mu = sigma * cosh(acosh(q * ts) / f32(s));
            let raised = min(state.bound, mu);
            if raised > 1.001 * sigma {
                // One plain step, then a run with the raised sigma.
                state.sigma = raised;
                state.omega = 0.0;
                state.flags = state.flags | RESTART;
                state.restarts = state.restarts + 1u;
                return;
            }
        }
    }
    state.omega = 1.0 / (1.0 - 0.25 * sigma * sigma * state.omega);
}

@compute @workgroup_size(64)
fn gate_main(@builtin(local_invocation_index) lid: u32) {
    var largest = vec4<f32>(0.0);
    for (var i = lid; i < params.entries; i = i + 64u) {
        largest = max(largest, changes[i]);
    }
    let change = workgroup_max_change(lid, largest);
    if lid != 0u || state.stop != 0u {
        return;
    }
    if state.iterations + 2u == ESTIMATE_STEPS {
        state.early_change = state.run_change;
    }
    // Until the first run starts, run_change holds the last step's relative residual.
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
        return;
    }
    if params.accelerate == 0u || (state.flags & FELL_BACK) != 0u {
        return;
    }
    let k = state.iterations;
    if k < ESTIMATE_STEPS {
        state.run_change = change.w;
    }
    if k == 1u {
        state.bound = min(change.z, SIGMA_MAX);
    } else if k == ESTIMATE_STEPS {
        var sigma = state.bound;
        if state.early_change > 0.0 {
            sigma = min(sigma, sqrt(change.w / state.early_change));
        }
        start_run(sigma, change.w);
    } else if (state.flags & RESTART) != 0u {
        state.flags = state.flags & ~RESTART;
        start_run(state.sigma, change.w);
    } else if state.omega > 0.0 {
        accelerated_step(change.w);
    }
}
