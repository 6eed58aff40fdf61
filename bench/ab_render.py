#!/usr/bin/env python3
"""A/B of gpurad binaries on one render setting: per-stage wall times, R's entries and
bytes, and the image's relative RMSE against a reference EXR (bench/mitsuba/common.py's
metric, so it runs in the Mitsuba venv, whose Bitmap reads the EXR).

Each seed runs every binary in turn (A, B, A, B, ...), so both see the same machine load;
with two or more binaries the last lines give each one's paired ratios over the first's
(a seed may repeat, `--seeds 1,1,1`, to time one image several times).

    /work/mitsuba-venv/bin/python bench/ab_render.py --ref REF.exr --seeds 1,2,3 \\
        /tmp/gpurad-a /tmp/gpurad-b -- scenes/cornell_box.gltf --width 256 --height 256 \\
        --centroids 2000 --rays 160 --spp 256 --nee 2
"""

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "mitsuba"))
import common  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ref", required=True, help="reference image (EXR)")
    ap.add_argument("--seeds", default="1,2,3", help="comma-separated --seed values")
    ap.add_argument("binaries", nargs="+", help="gpurad binaries, then -- and the render's arguments")
    argv = sys.argv[1:]
    if "--" not in argv:
        sys.exit("give the render's arguments after --")
    at = argv.index("--")
    o = ap.parse_args(argv[:at])
    binaries, args = o.binaries, argv[at + 1:]
    ref = common.read_exr(o.ref)
    rows = {b: [] for b in binaries}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in o.seeds.split(","):
            for k, b in enumerate(binaries):
                out, stats = f"{tmp}/{k}.exr", f"{tmp}/{k}.json"
                r = subprocess.run([b, *args, "--out", out, "--seed", seed, "--stats", stats, "-q"],
                                   capture_output=True, text=True)
                if r.returncode != 0:
                    sys.exit(f"{b} failed:\n{r.stderr}")
                st = json.load(open(stats))
                t = {x["stage"]: x["wall_ms"] for x in st["stages"]}
                err = common.rel_rmse(common.read_exr(out), ref)
                rows[b].append((err, t, st.get("nonzeros"), st.get("transfer_bytes")))
                print(f"{b} seed {seed}: error {err:.5f}, total {sum(t.values()):.0f} ms, "
                      f"jacobi {t.get('jacobi', 0):.0f} ms, nonzeros {st.get('nonzeros')}", flush=True)
    for b in binaries:
        rs = rows[b]
        stages = rs[0][1].keys()
        med = {s: statistics.median(r[1][s] for r in rs) for s in stages}
        print(f"\n{b}: mean error {statistics.mean(r[0] for r in rs):.5f}, "
              f"nonzeros {rs[0][2]}, R bytes {rs[0][3]}")
        for s in stages:
            print(f"  {s:24s} {med[s]:9.1f} ms (median)")
        print(f"  {'total':24s} {statistics.median(sum(r[1].values()) for r in rs):9.1f} ms (median)")
    # Paired ratios: each binary's run over the first binary's run of the same seed, just
    # before it (the two shared the machine's load): where they straddle 1, the runs do not
    # tell them apart.
    first = rows[binaries[0]]
    for b in binaries[1:]:
        print(f"\n{b} / {binaries[0]}, paired by seed, median (min..max):")
        for s in list(first[0][1].keys()) + ["total"]:
            def ms(r):
                return sum(r[1].values()) if s == "total" else r[1].get(s, float("nan"))
            pairs = sorted(ms(y) / ms(x) for x, y in zip(first, rows[b]) if ms(x) > 0)
            if pairs:
                print(f"  {s:24s} {statistics.median(pairs):.3f} ({pairs[0]:.3f}..{pairs[-1]:.3f})")


if __name__ == "__main__":
    main()
