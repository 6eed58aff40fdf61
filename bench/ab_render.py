#!/usr/bin/env python3
"""A/B of two gpurad binaries on one render command (bench/ab_solve.py does `bench solve`).

Runs A, B, A, B, ... REPEATS times each with the same arguments plus --out and --stats, and
prints for the render stage and for all stages together each binary's median (min..max)
wall time from --stats and the median (min..max) over the pairs of B's time over A's: on a
shared machine only such paired ratios within one run mean anything (BENCHMARKS.md).

    bench/ab_render.py --repeats 6 /tmp/gpurad-a target/release/gpurad -- \\
        scenes/cornell_box.gltf --width 256 --height 256 --centroids 1200 --rays 128 \\
        --spp 256 --nee 4 --shaded-samples 4
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("a", help="binary A")
    ap.add_argument("b", help="binary B")
    ap.add_argument("--repeats", type=int, default=6, help="runs of each binary (default 6)")
    ap.add_argument("args", nargs=argparse.REMAINDER, help="-- then the render's arguments")
    o = ap.parse_args()
    args = o.args[1:] if o.args[:1] == ["--"] else o.args
    runs = {"A": [], "B": []}
    with tempfile.TemporaryDirectory() as tmp:
        out, stats = os.path.join(tmp, "out.exr"), os.path.join(tmp, "stats.json")
        for _ in range(o.repeats):
            for name, exe in (("A", o.a), ("B", o.b)):
                r = subprocess.run([exe, "-q", *args, "--out", out, "--stats", stats],
                                   capture_output=True, text=True)
                if r.returncode != 0:
                    sys.exit(f"{exe} failed:\n{r.stderr}")
                st = json.load(open(stats))
                times = {s["stage"]: s["wall_ms"] for s in st["stages"]}
                times["all stages"] = sum(s["wall_ms"] for s in st["stages"])
                runs[name].append(times)
    for key in ("render", "all stages"):
        a = [t[key] for t in runs["A"]]
        b = [t[key] for t in runs["B"]]
        ratios = sorted(y / x for x, y in zip(a, b))
        print(f"{key}: A {statistics.median(a):.0f} ms ({min(a):.0f}..{max(a):.0f}), "
              f"B {statistics.median(b):.0f} ms ({min(b):.0f}..{max(b):.0f}), "
              f"B / A {statistics.median(ratios):.3f} ({ratios[0]:.3f}..{ratios[-1]:.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
