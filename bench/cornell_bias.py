#!/usr/bin/env python3
"""The Cornell box's error split into bias and seed-to-seed spread (BENCHMARKS.md, "The
Cornell box's error: bias and spread").

Usage: cornell_bias.py --ref REF.exr [--gpurad target/release/gpurad] [--seeds 1,...,8]
       [--bias-png FILE] -- [gpurad render flags]

Renders scenes/cornell_box.gltf at 256 x 256 once per seed with the given flags (default:
the README's headline setting) and reports, with bench/mitsuba/common.py's metric
(sqrt(mean over pixels and channels of (a - ref)^2) / mean(ref)):
- each seed's error and the error of the seeds' mean image;
- the split of the mean squared error into bias^2 + spread^2, from E|a - ref|^2 = b^2 + s^2
  and |mean - ref|^2 = b^2 + s^2 / K over K seeds (the spread is what changes with the
  seed: centroid placement, gather rays, pixel jitter and shadow rays);
- where the bias is: the share of its squared error in the worst 1 %, 5 % and 20 % of pixels,
  and its RMS per 64 x 64 block;
- optionally a PNG of |mean - ref| x 10 / mean(ref).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "mitsuba"))
import common  # noqa: E402  (bench/mitsuba/common.py: EXR reading and writing)

ROOT = HERE.parent
HEADLINE = ["--centroids", "2000", "--rays", "160", "--spp", "256", "--nee", "4",
            "--shaded-samples", "4"]


def main() -> int:
    argv = sys.argv[1:]
    extra = HEADLINE
    if "--" in argv:
        k = argv.index("--")
        argv, extra = argv[:k], argv[k + 1:]
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ref", required=True)
    ap.add_argument("--gpurad", default=str(ROOT / "target/release/gpurad"))
    ap.add_argument("--seeds", default="1,2,3,4,5,6,7,8")
    ap.add_argument("--bias-png", default=None)
    args = ap.parse_args(argv)
    ref = common.read_exr(args.ref)
    mean_ref = ref.mean()
    seeds = [int(s) for s in args.seeds.split(",")]
    images = []
    with tempfile.TemporaryDirectory() as tmp:
        for s in seeds:
            out = Path(tmp) / f"s{s}.exr"
            cmd = [args.gpurad, "-q", str(ROOT / "scenes/cornell_box.gltf"), "--out", str(out),
                   "--width", "256", "--height", "256", "--seed", str(s)] + extra
            subprocess.run(cmd, check=True)
            images.append(common.read_exr(out))
    each = [common.rel_rmse(a, ref) for a in images]
    k = len(images)
    mean = np.mean(images, axis=0)
    e_mean = common.rel_rmse(mean, ref)
    e2 = float(np.mean([e * e for e in each]))
    print(f"flags: {' '.join(extra)}")
    print("each seed: " + ", ".join(f"{100 * e:.3f} %" for e in each))
    print(f"mean of the {k} images: {100 * e_mean:.3f} %")
    if k > 1:
        # e2 = b^2 + s^2, e_mean^2 = b^2 + s^2 / k.
        s2 = max(0.0, (e2 - e_mean * e_mean) * k / (k - 1))
        b2 = max(0.0, e2 - s2)
        print(f"bias {100 * np.sqrt(b2):.2f} %, seed-to-seed spread {100 * np.sqrt(s2):.2f} % "
              f"(of the mean squared error {100 * b2 / e2:.0f} % and {100 * s2 / e2:.0f} %)")
    se = ((mean - ref) ** 2).mean(axis=2)
    flat = np.sort(se.ravel())[::-1]
    total = flat.sum()
    shares = [flat[: max(1, int(f * flat.size))].sum() / total for f in (0.01, 0.05, 0.20)]
    print("the mean image's squared error in the worst 1 / 5 / 20 % of pixels: "
          + " / ".join(f"{100 * x:.0f} %" for x in shares))
    print("its RMS / mean(ref) per 64 x 64 block, %:")
    h, w = se.shape
    for i in range(0, h, 64):
        print("  " + " ".join(f"{100 * np.sqrt(se[i:i + 64, j:j + 64].mean()) / mean_ref:5.2f}"
                              for j in range(0, w, 64)))
    if args.bias_png:
        img = np.abs(mean - ref).mean(axis=2, keepdims=True) * 10 / mean_ref
        common.write_png(args.bias_png, np.repeat(img, 3, axis=2))
        print(f"wrote {args.bias_png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
