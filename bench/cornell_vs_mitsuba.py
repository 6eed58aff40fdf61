#!/usr/bin/env python3
"""gpurad and Mitsuba 3 on the Cornell box in one run: time against relative RMSE to a
converged reference, both renderers measured on the same machine at the same moment
(BENCHMARKS.md, "The Cornell box against a path tracer").

Usage (with the Mitsuba venv of bench/mitsuba/README.md):
    cornell_vs_mitsuba.py --ref REF.exr [--gpurad target/release/gpurad] [--repeats 2]
        [--mitsuba-spp 16,32,64,128,256] [--sampler multijitter]
        [--gpurad-settings "n,spp,rays,extra;..."] [--json FILE]

The rows run interleaved (Mitsuba row i, gpurad row i, Mitsuba row i+1, ...) and each
setting --repeats times, so both renderers see the same load; the table gives the median
time and the mean error of the repeats.

Times: Mitsuba's is the render call alone, after one warm-up render that JIT-compiles its
kernels (reported apart), as bench/mitsuba/time_to_rmse.py. gpurad's "stages" is the sum
of its solve and render stages from --stats, after adapter start, pipeline creation and
(since 2026-12-25) `--warm-up`, a small solve and render first that gives every pipeline its
first dispatch, where lavapipe compiles its machine code: the counterpart of Mitsuba's
warm-up (`--no-warm-up` leaves it out, as the runs before that date did); "process" is the
whole process (adapter, pipelines, warm-up, solve, render, EXR write).

Two errors, each sqrt(mean over pixels and channels of (a - ref)^2) / mean(ref) over its
pixels: "whole" over every pixel; "diffuse" without the light and its partly covered edge
pixels (reference luminance above 3x the image mean: 398 + edge pixels at 256 x 256),
where the whole-image figure is dominated by the light's anti-aliasing for both renderers.
The last lines give, per renderer and error, the fastest row at or below --target.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE / "mitsuba"))
import common  # noqa: E402  (bench/mitsuba/common.py)

SCENE = ROOT / "scenes/cornell_box.gltf"
DEFAULT_GPURAD = "3000,4,64,;3000,16,64,;8000,16,64,;8000,64,64,;8000,16,256,"


def errors(a: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """(whole, diffuse): common.rel_rmse, and common.rel_rmse_masked over the pixels whose
    reference luminance is below 3x the image mean. bench/cornell_rmse.py's "without the
    light" keeps the same pixels but divides by the whole image's mean instead."""
    diffuse = ref.mean(axis=2) < 3 * ref.mean()
    return common.rel_rmse(a, ref), common.rel_rmse_masked(a, ref, diffuse)


def run_gpurad(exe: str, n: str, spp: str, rays: str, extra: str, seed: int, tmp: Path,
               warm_up: bool = True) -> dict:
    out, stats = tmp / "g.exr", tmp / "g.json"
    cmd = [exe, "-q", str(SCENE), "--out", str(out), "--width", "256", "--height", "256",
           "--centroids", n, "--spp", spp, "--rays", rays, "--seed", str(seed),
           "--stats", str(stats)] + (["--warm-up"] if warm_up else []) + extra.split()
    t = time.perf_counter()
    subprocess.run(cmd, check=True)
    wall = time.perf_counter() - t
    st = json.loads(stats.read_text())
    stage_s = sum(x["wall_ms"] for x in st["stages"]) / 1e3
    return {"process_s": wall, "stages_s": stage_s, "img": common.read_exr(str(out))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ref", required=True)
    ap.add_argument("--gpurad", default=str(ROOT / "target/release/gpurad"))
    ap.add_argument("--gpurad-settings", default=DEFAULT_GPURAD,
                    help="';'-separated 'centroids,spp,rays,extra flags' (default %(default)s)")
    ap.add_argument("--mitsuba-spp", default="16,32,64,128,256")
    ap.add_argument("--sampler", default="multijitter")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--target", type=float, default=0.03)
    ap.add_argument("--json", default=None)
    ap.add_argument("--no-warm-up", action="store_true",
                    help="run gpurad without --warm-up (its stage times then hold each "
                         "pipeline's first dispatch)")
    args = ap.parse_args()
    ref = common.read_exr(args.ref)
    mts = common.Renderer(SCENE, 256, 256, 0, args.sampler)
    jit = mts.warm_up()
    print(f"Mitsuba {mts.mi.__version__} {mts.mi.variant()}, sampler {args.sampler}: scene "
          f"load {mts.load_s:.2f} s, JIT warm-up {jit:.2f} s (not in the times)", flush=True)
    m_rows = [int(s) for s in args.mitsuba_spp.split(",")]
    g_rows = [(s.split(",") + [""] * 4)[:4] for s in args.gpurad_settings.split(";")]
    results = {"mitsuba": [], "gpurad": []}
    seed = 1000
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        for i in range(max(len(m_rows), len(g_rows))):
            if i < len(m_rows):
                spp = m_rows[i]
                ts, es = [], []
                for _ in range(args.repeats):
                    img, secs, _ = mts.render(spp, seed)
                    seed += 1
                    ts.append(secs)
                    es.append(errors(img, ref))
                row = {"spp": spp, "spp_used": mts.last_spp, "seconds": statistics.median(ts),
                       "seconds_all": ts, "whole": float(np.mean([e[0] for e in es])),
                       "diffuse": float(np.mean([e[1] for e in es]))}
                results["mitsuba"].append(row)
                print(f"mitsuba {spp:>4} spp (used {row['spp_used']:>4})  "
                      f"{row['seconds']:7.2f} s   whole {row['whole']:.4f}  "
                      f"diffuse {row['diffuse']:.4f}", flush=True)
            if i < len(g_rows):
                n, spp, rays, extra = g_rows[i]
                runs = []
                for r in range(args.repeats):
                    runs.append(run_gpurad(args.gpurad, n, spp, rays, extra, r + 1, tmp,
                                           not args.no_warm_up))
                es = [errors(x["img"], ref) for x in runs]
                row = {"centroids": int(n), "spp": int(spp), "rays": int(rays), "extra": extra,
                       "stages_s": statistics.median(x["stages_s"] for x in runs),
                       "process_s": statistics.median(x["process_s"] for x in runs),
                       "seeds": list(range(1, args.repeats + 1)),
                       "whole": float(np.mean([e[0] for e in es])),
                       "diffuse": float(np.mean([e[1] for e in es]))}
                results["gpurad"].append(row)
                print(f"gpurad {n:>6} el, {spp:>3} spp, {rays:>3} rays {extra:<12} "
                      f"{row['stages_s']:7.2f} s (process {row['process_s']:6.2f} s)   "
                      f"whole {row['whole']:.4f}  diffuse {row['diffuse']:.4f}", flush=True)
    for who, key in (("mitsuba", "seconds"), ("gpurad", "stages_s")):
        for metric in ("whole", "diffuse"):
            ok = [r for r in results[who] if r[metric] <= args.target]
            if ok:
                best = min(ok, key=lambda r: r[key])
                print(f"{who}, {metric}: fastest at or below {args.target}: {best[key]:.2f} s "
                      f"({metric} {best[metric]:.4f})")
            else:
                print(f"{who}, {metric}: no row at or below {args.target}")
    if args.json:
        results.update({"ref": args.ref, "sampler": args.sampler, "repeats": args.repeats,
                        "gpurad_warm_up": not args.no_warm_up,
                        "jit_warmup_s": jit, "mitsuba_version": mts.mi.__version__,
                        "target": args.target})
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
