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
    print(f"median of {o.repeats} alternating runs (ms); B/A < 1: B is faster. The pairs: B's "
          "run over the A run just before it (the two shared the machine's load), median "
          "(min..max): where they straddle 1, the runs do not tell A from B")
    print("| stage | A | B | B/A | pairs B/A |\n|---|---:|---:|---:|---|")
    for s in names:
        a_runs, b_runs = stages["A"][s], stages["B"].get(s, [])
        a = statistics.median(a_runs)
        b = statistics.median(b_runs) if b_runs else float("nan")
        ratio = b / a if a > 0 else float("nan")
        pairs = sorted(y / x for x, y in zip(a_runs, b_runs) if x > 0)
        spread = (f"{statistics.median(pairs):.2f} ({pairs[0]:.2f}..{pairs[-1]:.2f})"
                  if pairs else "")
        print(f"| {s} | {a:.0f} | {b:.0f} | {ratio:.2f} | {spread} |")

if __name__ == "__main__":
    main()
