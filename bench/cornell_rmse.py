#!/usr/bin/env python3
"""gpurad on the Cornell box against a converged path-traced reference: time and relative
RMSE per setting (BENCHMARKS.md, "Cornell box against a path tracer").

Usage: cornell_rmse.py --ref REF.exr [--gpurad target/release/gpurad] [--json FILE]
       [--settings "n,spp,nee,transfer;..."]

Each setting runs `gpurad scenes/cornell_box.gltf --out X.exr --width 256 --height 256
--centroids n --spp spp --nee nee [--transfer t] --stats S.json`. The time reported is the
run's wall time (process start to exit: adapter, pipeline compilation, solve, render,
write) and, separately, the sum of the solve and render stages from --stats. The error is
bench/mitsuba/compare.py's metric: sqrt(mean over pixels and channels of (a - ref)^2) /
mean(ref); also reported without the light's own pixels (reference luminance above 3x the
image mean), where the metric is dominated by the light's anti-aliased edge.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "mitsuba"))
import common  # noqa: E402  (bench/mitsuba/common.py: EXR reading)

ROOT = HERE.parent
DEFAULT = "1000,4,0,;1000,16,0,;1000,16,4,;1000,64,4,;3000,16,4,;3000,64,4,;3000,256,4,"


def metric(a: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    m = ref.mean()
    d = ((a - ref) ** 2).mean(axis=2)
    mask = ref.mean(axis=2) < 3 * m
    return float(np.sqrt(d.mean()) / m), float(np.sqrt(d[mask].mean()) / m)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ref", required=True)
    ap.add_argument("--gpurad", default=str(ROOT / "target/release/gpurad"))
    ap.add_argument("--json", default=None)
    ap.add_argument("--settings", default=DEFAULT)
    args = ap.parse_args()
    ref = common.read_exr(args.ref)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for s in args.settings.split(";"):
            n, spp, nee, transfer = (s.split(",") + [""])[:4]
            out, stats = Path(tmp) / "x.exr", Path(tmp) / "s.json"
            cmd = [args.gpurad, "-q", str(ROOT / "scenes/cornell_box.gltf"), "--out", str(out),
                   "--width", "256", "--height", "256", "--centroids", n, "--spp", spp,
                   "--nee", nee, "--stats", str(stats)]
            if transfer:
                cmd += ["--transfer", transfer]
            t = time.perf_counter()
            subprocess.run(cmd, check=True)
            wall = time.perf_counter() - t
            st = json.loads(stats.read_text())
            stages = {x["stage"]: x["wall_ms"] for x in st["stages"]}
            rmse, rmse_no_light = metric(common.read_exr(str(out)), ref)
            row = {"centroids": int(n), "spp": int(spp), "nee": int(nee),
                   "transfer": st["transfer"], "wall_s": wall,
                   "stages_s": sum(stages.values()) / 1e3,
                   "render_s": stages.get("render", 0.0) / 1e3,
                   "rel_rmse": rmse, "rel_rmse_without_light": rmse_no_light}
            rows.append(row)
            print(f"n {n:>6} spp {spp:>4} nee {nee:>2} {st['transfer']:<8} wall {wall:7.2f} s "
                  f"(stages {row['stages_s']:6.2f} s, render {row['render_s']:6.2f} s)  "
                  f"rel RMSE {rmse:.4f}, without the light {rmse_no_light:.4f}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
