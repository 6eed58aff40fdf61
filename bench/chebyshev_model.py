"""A NumPy model of wgsl/jacobi_gate.wgsl's accelerated iteration, on small matrices whose
spectra are known: how many steps the plain Jacobi steps and the Chebyshev acceleration
take to a relative change under the tolerance, and whether the guard ends the acceleration.

    chebyshev_model.py [--guard G] [--watch residuals|changes] [--tolerance T]

The cases (seeded): three elements lighting each other in a cycle (R = s P, eigenvalues
s e^(2 pi i k / 3), off the real axis), two facing plates (eigenvalues +-0.9), and random
form-factor matrices, dense (symmetric weights, rows normalised) and local (1 / d^2 between
random points), at albedo 0.6, 0.8 and 0.95, uniform or varying per element. `--watch
changes` lets the estimate, the adaptation and the guard watch the relative change in place
of the relative residual (what the first version did; BENCHMARKS.md "Chebyshev's
acceleration" has what that cost). The constants are the gate's; keep them in sync.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

ESTIMATE_STEPS = 6
SIGMA_MAX = 0.999
ADAPT_MIN_STEPS = 3
ADAPT_FLOOR = 1e-5
ADAPT_DAMPING = 0.75


def iterate(r, eps, accelerate, tol, guard, watch, max_steps=5000):
    """Steps to the stop, and the gate's state at the end."""
    x = eps.copy()
    prev = np.zeros_like(x)
    bound = min(np.abs(r).sum(axis=1).max(), SIGMA_MAX)
    st = dict(sigma=0.0, omega=0.0, best=0.0, start=0, start_w=0.0, early=0.0, last_w=0.0,
              raises=0, fell_back=False, restart=False)
    for k in range(1, max_steps + 1):
        jac = eps + r @ x
        nxt = prev + st["omega"] * (jac - prev) if st["omega"] > 0 else jac
        change = (np.abs(nxt - x) / np.maximum(np.abs(nxt), 1e-30)).max()
        resid = (np.abs(jac - x) / np.maximum(np.abs(jac), 1e-30)).max()
        w = resid if watch == "residuals" else change
        prev, x = x, nxt
        if change < tol:
            return k, st
        if not accelerate or st["fell_back"]:
            continue
        if k == ESTIMATE_STEPS - 1:
            st["early"] = st["last_w"]
        if k < ESTIMATE_STEPS:
            st["last_w"] = w

        def start(sigma):
            if 0 < sigma <= SIGMA_MAX:
                st.update(sigma=sigma, omega=2 / (2 - sigma * sigma), start=k, start_w=w, best=w)
            else:
                st.update(sigma=0.0, omega=0.0)

        if k == ESTIMATE_STEPS:
            sigma = bound
            if st["early"] > 0:
                sigma = min(sigma, math.sqrt(w / st["early"]))
            start(sigma)
        elif st["restart"]:
            st["restart"] = False
            start(st["sigma"])
        elif st["omega"] > 0:
            if w > guard * st["best"]:
                st.update(omega=0.0, fell_back=True)
                continue
            st["best"] = min(st["best"], w)
            s, sigma = k - st["start"], st["sigma"]
            z = s * math.acosh(1 / sigma)
            if s >= ADAPT_MIN_STEPS and z < 40 and w > ADAPT_FLOOR:
                ts = math.cosh(z)
                q = w / st["start_w"]
                if q * ts > 1 and q > ts ** -ADAPT_DAMPING:
                    raised = min(bound, sigma * math.cosh(math.acosh(q * ts) / s))
                    if raised > 1.001 * sigma:
                        st.update(sigma=raised, omega=0.0, restart=True)
                        st["raises"] += 1
                        continue
            st["omega"] = 1 / (1 - 0.25 * sigma * sigma * st["omega"])
    return max_steps, st


def cases():
    rng = np.random.default_rng(1)
    cycle = np.roll(np.eye(3), 1, axis=1)
    for s in (0.9, 0.99):
        yield f"cycle {s}", s * cycle, np.array([[1.0], [0.0], [0.0]])
    yield "facing plates 0.9", np.array([[0.0, 0.9], [0.9, 0.0]]), np.array([[1.0], [0.0]])
    n = 300
    w = rng.random((n, n))
    w = w + w.T
    np.fill_diagonal(w, 0)
    dense = w / w.sum(axis=1, keepdims=True)
    p = rng.random((n, 3))
    d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(n)
    w = 1 / d**2
    np.fill_diagonal(w, 0)
    local = w / w.sum(axis=1, keepdims=True) * 0.97
    for albedo in (0.6, 0.8, 0.95):
        e = (rng.random(n) * (rng.random(n) < 0.05))[:, None]
        yield f"dense {albedo}", albedo * dense, e
        yield f"local {albedo}", albedo * local, e
        varying = rng.uniform(0.3, albedo, n)
        yield f"local, albedo 0.3-{albedo}", varying[:, None] * local, e


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--guard", type=float, default=8.0)
    ap.add_argument("--watch", choices=["residuals", "changes"], default="residuals")
    ap.add_argument("--tolerance", type=float, default=1e-4)
    a = ap.parse_args()
    print("| case | spectral radius | Jacobi steps | Chebyshev steps | sigma | raises "
          "| guard ended it |")
    print("|---|---:|---:|---:|---:|---:|---|")
    for name, r, e in cases():
        rho = max(abs(np.linalg.eigvals(r)))
        plain, _ = iterate(r, e, False, a.tolerance, a.guard, a.watch)
        fast, st = iterate(r, e, True, a.tolerance, a.guard, a.watch)
        print(f"| {name} | {rho:.3f} | {plain} | {fast} | {st['sigma']:.3f} | {st['raises']} | "
              f"{'yes' if st['fell_back'] else 'no'} |")


if __name__ == "__main__":
    main()
