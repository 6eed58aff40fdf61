#!/usr/bin/env python3
"""How long Mitsuba's path tracer needs to reach a relative RMSE against a reference.

Usage:
    time_to_rmse.py SCENE.gltf --ref REF.exr [--target 0.03] [--width 256 --height 256]
                    [--start-spp 4] [--max-spp 65536] [--seed-base 1000]
                    [--sampler independent] [--repeats 1] [--json FILE]

Renders at spp 4, 8, 16, ... (doubling), each an independent render from scratch with its
own seed (seed-base + k: distinct from the seeds the reference was made with, 1 and 2 in
the README), and stops at the first spp whose relative RMSE against REF is below the target
(or at --max-spp). Relative RMSE = sqrt(mean over pixels and channels of (a - ref)^2) /
mean(ref), as compare.py. Seconds = wall time of the render alone: the scene is loaded and
JIT-compiled by one warm-up render first (reported separately), and each row's time runs
from the first render call to its pixels in host memory. With --repeats R each spp is
rendered R times (different seeds); the table then shows the median time and the mean RMSE.
With --exclude-above V the metric is taken over the pixels whose reference is <= V in every
channel only (see compare.py); the full-image value is printed beside it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402
import gltf_to_mitsuba as g2m  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scene")
    ap.add_argument("--ref", required=True)
    ap.add_argument("--target", type=float, default=0.03)
    ap.add_argument("--width", type=int, default=256)
    ap.add_argument("--height", type=int, default=256)
    ap.add_argument("--camera", type=int, default=0)
    ap.add_argument("--start-spp", type=int, default=4)
    ap.add_argument("--max-spp", type=int, default=65536)
    ap.add_argument("--seed-base", type=int, default=1000)
    ap.add_argument("--sampler", default="independent")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--exclude-above", type=float, default=None, metavar="V",
                    help="use the relative RMSE over the pixels whose reference is <= V in "
                         "every channel as the metric (stop criterion and 'rel RMSE' column); "
                         "the full-image value is then printed as 'full'")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    ref = common.read_exr(args.ref)
    if ref.shape[:2] != (args.height, args.width):
        print(f"error: size mismatch: {args.ref} is {ref.shape[1]}x{ref.shape[0]}, requested "
              f"{args.width}x{args.height}", file=sys.stderr)
        return 2
    try:
        r = common.Renderer(args.scene, args.width, args.height, args.camera, args.sampler)
    except g2m.GltfError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    keep = common.included(ref, args.exclude_above)
    jit = r.warm_up()
    mi = r.mi
    print(f"{args.scene} {args.width}x{args.height}, sampler {args.sampler}, reference "
          f"{args.ref} (mean {ref.mean():.6f}); target relative RMSE {args.target}")
    print(f"scene load {r.load_s:.3f} s, JIT warm-up {jit:.3f} s (not in the times below)")
    if args.exclude_above is not None:
        print(f"metric over the {int(keep.sum())} pixels whose reference is <= "
              f"{args.exclude_above} ({int((~keep).sum())} left out)")
    print(f"{'spp':>7} {'used':>7} {'seconds':>9} {'rel RMSE':>9} {'per-px rel':>10}"
          + (f" {'full':>9}" if args.exclude_above is not None else ""))
    rows = []
    hit = None
    spp = args.start_spp
    k = 0
    while spp <= args.max_spp:
        times, errs, errs_pp, errs_full = [], [], [], []
        used = spp
        for _ in range(args.repeats):
            img, secs, _ = r.render(spp, args.seed_base + k)
            k += 1
            used = r.last_spp
            times.append(secs)
            errs_full.append(common.rel_rmse(img, ref))
            errs.append(common.rel_rmse_masked(img, ref, keep))
            errs_pp.append(common.rel_rmse_per_pixel(img[keep], ref[keep]))
        row = {"spp": spp, "spp_used": used, "seconds": statistics.median(times),
               "seconds_all": times, "rel_rmse": float(np.mean(errs)), "rel_rmse_all": errs,
               "rel_rmse_per_pixel": float(np.mean(errs_pp)),
               "rel_rmse_full": float(np.mean(errs_full))}
        rows.append(row)
        print(f"{spp:7d} {used:7d} {row['seconds']:9.3f} {row['rel_rmse']:9.5f} "
              f"{row['rel_rmse_per_pixel']:10.5f}"
              + (f" {row['rel_rmse_full']:9.5f}" if args.exclude_above is not None else ""),
              flush=True)
        if row["rel_rmse"] < args.target:
            hit = row
            break
        spp *= 2
    if hit:
        print(f"first below {args.target}: {hit['spp']} spp (used {hit['spp_used']}), "
              f"{hit['seconds']:.3f} s, relative RMSE {hit['rel_rmse']:.5f}")
    else:
        print(f"target {args.target} not reached up to {args.max_spp} spp")
    if args.json:
        rec = {"scene": str(args.scene), "ref": str(args.ref), "target": args.target,
               "width": args.width, "height": args.height, "sampler": args.sampler,
               "seed_base": args.seed_base, "exclude_above": args.exclude_above,
               "pixels_left_out": int((~keep).sum()), "repeats": args.repeats, "jit_warmup_s": jit,
               "load_s": r.load_s, "rows": rows, "first_below_target": hit,
               "mitsuba": mi.__version__, "variant": mi.variant(),
               "metric": "sqrt(mean over pixels and channels of (a-ref)^2) / mean(ref)"}
        Path(args.json).write_text(json.dumps(rec, indent=1) + "\n")
    return 0 if hit else 1


if __name__ == "__main__":
    sys.exit(main())
