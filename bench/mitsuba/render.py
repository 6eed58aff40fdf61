#!/usr/bin/env python3
"""Render a glTF scene with Mitsuba 3 (llvm_ad_rgb, `path` integrator) to a linear EXR.

Usage:
    render.py SCENE.gltf --out X.exr --spp N --width W --height H [--seed S]
              [--camera N] [--png X.png] [--exposure E] [--pass-spp P] [--json FILE]

The EXR holds linear radiance L (RGB float32, box-filtered pixels), the same quantity as
gpurad's EXR output (L = B / pi). Timing: the scene is loaded, then rendered once at 1 spp
as a warm-up (JIT compilation; reported as jit_warmup_s, not timed as render), then the
N-spp render is timed alone (render_s: all passes, from launch to pixels in host memory).
Spp above 2^24 / (W x H) is rendered as several equal passes with seeds derived from S.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402
import gltf_to_mitsuba as g2m  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scene")
    ap.add_argument("--out", required=True, help="output EXR")
    ap.add_argument("--spp", type=int, required=True)
    ap.add_argument("--width", type=int, required=True)
    ap.add_argument("--height", type=int, required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--camera", type=int, default=0, help="index among the camera nodes")
    ap.add_argument("--pass-spp", type=int, default=None,
                    help="spp per render call (default: 2^24 paths per call)")
    ap.add_argument("--sampler", default="independent",
                    help="Mitsuba sampler plugin (independent, multijitter, stratified, ...)")
    ap.add_argument("--png", default=None, help="also write a clamped sRGB preview PNG")
    ap.add_argument("--exposure", type=float, default=1.0, help="PNG preview exposure")
    ap.add_argument("--json", default=None, help="write the timings as JSON")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)

    try:
        r = common.Renderer(args.scene, args.width, args.height, args.camera, args.sampler)
    except g2m.GltfError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(r.conv.summary())
    mi = r.mi
    jit = r.warm_up()
    plan = common.pass_plan(args.spp, args.width, args.height, args.pass_spp)
    print(f"scene load {r.load_s:.3f} s; JIT warm-up (1 spp render) {jit:.3f} s; "
          f"rendering {args.spp} spp as {len(plan)} pass(es) of {plan[0]} spp, seed {args.seed}",
          flush=True)

    t_prog = [time.perf_counter()]

    def progress(i, n, spp, t):
        if n > 1 and (time.perf_counter() - t_prog[0] > 30 or i == n - 1):
            t_prog[0] = time.perf_counter()
            print(f"  pass {i + 1}/{n}: {spp} spp in {t:.2f} s", flush=True)

    img, secs, times = r.render(args.spp, args.seed, args.pass_spp, progress)
    common.write_exr(args.out, img)
    if args.png:
        common.write_png(args.png, img, args.exposure)
    means = img.reshape(-1, 3).mean(axis=0)
    paths = r.last_spp * args.width * args.height
    used = "" if r.last_spp == args.spp else f" (sampler used {r.last_spp})"
    print(f"render: {secs:.3f} s for {args.spp} spp{used} at {args.width}x{args.height} "
          f"({paths / secs / 1e6:.2f} M camera paths/s); mean radiance RGB "
          f"{means[0]:.6f} {means[1]:.6f} {means[2]:.6f}; wrote {args.out}")
    if args.json:
        rec = {"scene": str(args.scene), "out": str(args.out), "spp": args.spp,
               "width": args.width, "height": args.height, "seed": args.seed,
               "spp_used": r.last_spp, "sampler": args.sampler, "passes": plan, "pass_seconds": times,
               "render_s": secs, "jit_warmup_s": jit, "load_s": r.load_s,
               "mean_rgb": means.tolist(), "mitsuba": mi.__version__,
               "variant": mi.variant()}
        Path(args.json).write_text(json.dumps(rec, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
