#!/usr/bin/env python3
"""Compare an image against a reference: relative RMSE and per-channel means.

Usage:
    compare.py A.exr REF.exr [--json FILE] [--png-a A.png --png-ref REF.png --exposure E]
               [--write-mean OUT.exr]

Metric (the one time_to_rmse.py and the README use):
    relative RMSE = sqrt( mean over all pixels and all 3 channels of (a - ref)^2 ) / mean(ref)
where mean(ref) is the mean over all pixels and channels of the reference. For information
it also prints the per-pixel relative variant
    sqrt( mean over pixels and channels of (a - ref)^2 / (ref^2 + (0.01 mean(ref))^2) ).
With --exclude-above V it also prints the relative RMSE over the pixels whose reference is
<= V in every channel (normalised by the mean of those reference pixels): V = 1 leaves out
the Cornell box's directly visible light (radiance 15) and its partly covered edge pixels.
Both images must have the same width and height (no resampling is done; a mismatch is an
error, exit status 2). Also prints the mean of each channel of both images, their ratio,
and which half (left/right) is redder, so a pi factor, an exposure or a mirrored camera
shows at a glance.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402


def describe(name: str, img: np.ndarray) -> dict:
    m = img.reshape(-1, 3).mean(axis=0)
    w = img.shape[1]
    left = img[:, : w // 2].reshape(-1, 3).mean(axis=0)
    right = img[:, w - w // 2:].reshape(-1, 3).mean(axis=0)
    return {"name": name, "mean_rgb": m.tolist(), "mean": float(m.mean()),
            "left_mean_rgb": left.tolist(), "right_mean_rgb": right.tolist(),
            "nonfinite": int((~np.isfinite(img)).sum())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("a")
    ap.add_argument("ref")
    ap.add_argument("--json", default=None)
    ap.add_argument("--png-a", default=None)
    ap.add_argument("--png-ref", default=None)
    ap.add_argument("--exposure", type=float, default=1.0)
    ap.add_argument("--exclude-above", type=float, default=None, metavar="V",
                    help="also print the relative RMSE over the pixels whose reference is "
                         "<= V in every channel (normalised by their own mean)")
    ap.add_argument("--write-mean", default=None, metavar="OUT.exr",
                    help="also write (A + REF) / 2: two independent equal-spp renders "
                         "averaged into one reference whose error is about their mutual "
                         "relative RMSE / 2")
    args = ap.parse_args(argv)

    a = common.read_exr(args.a)
    ref = common.read_exr(args.ref)
    if a.shape != ref.shape:
        print(f"error: size mismatch: {args.a} is {a.shape[1]}x{a.shape[0]}, {args.ref} is "
              f"{ref.shape[1]}x{ref.shape[0]} (width x height); no comparison made",
              file=sys.stderr)
        return 2
    da, dr_ = describe(args.a, a), describe(args.ref, ref)
    for d in (da, dr_):
        if d["nonfinite"]:
            print(f"warning: {d['name']} has {d['nonfinite']} non-finite values (set to 0)")
    a = np.nan_to_num(a, nan=0.0, posinf=0.0, neginf=0.0)
    ref = np.nan_to_num(ref, nan=0.0, posinf=0.0, neginf=0.0)
    rel = common.rel_rmse(a, ref)
    relpp = common.rel_rmse_per_pixel(a, ref)
    ratio = (np.asarray(da["mean_rgb"]) / np.maximum(np.asarray(dr_["mean_rgb"]), 1e-30))
    print(f"size: {a.shape[1]} x {a.shape[0]}")
    for d in (da, dr_):
        m, lm, rm = d["mean_rgb"], d["left_mean_rgb"], d["right_mean_rgb"]
        side = "left" if lm[0] - lm[1] > rm[0] - rm[1] else "right"
        print(f"{d['name']}: mean RGB {m[0]:.6f} {m[1]:.6f} {m[2]:.6f} (all {d['mean']:.6f}); "
              f"redder half (R-G): {side}")
    print(f"mean ratio a/ref per channel: {ratio[0]:.4f} {ratio[1]:.4f} {ratio[2]:.4f}")
    print(f"relative RMSE (sqrt(mean((a-ref)^2)) / mean(ref)): {rel:.6f} ({100 * rel:.3f} %)")
    print(f"per-pixel relative RMSE (info): {relpp:.6f}")
    masked = None
    if args.exclude_above is not None:
        keep = common.included(ref, args.exclude_above)
        masked = common.rel_rmse_masked(a, ref, keep)
        print(f"relative RMSE excluding the {int((~keep).sum())} pixels whose reference "
              f"exceeds {args.exclude_above}: {masked:.6f} ({100 * masked:.3f} %)")
    # A mirrored image would match the mirrored reference better.
    rel_mirror = common.rel_rmse(a[:, ::-1], ref)
    if rel_mirror < rel:
        print(f"WARNING: a mirrored left-right matches better (relative RMSE {rel_mirror:.6f})")
    if args.write_mean:
        common.write_exr(args.write_mean, 0.5 * (a + ref))
        print(f"wrote the mean of both images to {args.write_mean}")
    if args.png_a:
        common.write_png(args.png_a, a, args.exposure)
    if args.png_ref:
        common.write_png(args.png_ref, ref, args.exposure)
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"a": da, "ref": dr_, "rel_rmse": rel, "rel_rmse_per_pixel": relpp,
             "rel_rmse_mirrored": rel_mirror,
             "exclude_above": args.exclude_above, "rel_rmse_excluding": masked, "mean_ratio": ratio.tolist()}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
