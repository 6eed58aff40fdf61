#!/usr/bin/env python3
"""A/B of two gpurad binaries on one `gpurad bench solve` configuration.

Runs each binary REPEATS times, alternating A, B, A, B, ... so that both see the same
machine load, and prints the median wall time of every solve stage for each. On a shared
machine only such ratios within one run mean anything (BENCHMARKS.md).

    cargo build --release && cp target/release/gpurad /tmp/gpurad-b
    git stash   # or check out the commit before the change
    cargo build --release && cp target/release/gpurad /tmp/gpurad-a
    bench/ab_solve.py /tmp/gpurad-a /tmp/gpurad-b -- scenes/cornell_box.gltf \
        --centroids 20000 --transfer gather --rays 32
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("a", help="binary A")
    ap.add_argument("b", help="binary B")
    ap.add_argument("--repeats", type=int, default=4, help="runs of each binary (default 4)")
    ap.add_argument("args", nargs=argparse.REMAINDER, help="-- then the arguments of `bench solve`")
    o = ap.parse_args()
    args = o.args[1:] if o.args[:1] == ["--"] else o.args
    stages = {"A": {}, "B": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(o.repeats):
            for name, binary in (("A", o.a), ("B", o.b)):
                out = os.path.join(tmp, f"{name}.json")
                r = subprocess.run([binary, "bench", "solve", *args, "--json", out],
                                   capture_output=True, text=True)
                if r.returncode != 0:
                    sys.exit(f"{binary} failed:\n{r.stderr}")
                run = json.load(open(out))[-1]
                for st in run["stats"]["stages"]:
                    stages[name].setdefault(st["stage"], []).append(st["wall_ms"])
                stages[name].setdefault("total", []).append(run["total_ms"])
    names = list(stages["A"])
    print(f"median of {o.repeats} alternating runs (ms); B/A < 1: B is faster")
    print(f"| stage | A | B | B/A |\n|---|---:|---:|---:|")
    for s in names:
        a = statistics.median(stages["A"][s])
        b = statistics.median(stages["B"].get(s, [float("nan")]))
        ratio = b / a if a > 0 else float("nan")
        print(f"| {s} | {a:.0f} | {b:.0f} | {ratio:.2f} |")


if __name__ == "__main__":
    main()
