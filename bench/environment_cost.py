#!/usr/bin/env python3
"""What --environment costs: one scene rendered with no environment, a uniform one, a map
with a sun (bench/sky_hdr.py) at the defaults, with --nee 0, and with no draws either,
alternating the settings over --repeats rounds; per setting the process's wall time and
the stages that change (from --stats). Stdlib only.

    python3 bench/environment_cost.py [--gpurad target/release/gpurad]
        [--scene scenes/sphere_disk.gltf] [--sky sky.hdr] [--repeats 2] [-- more options]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gpurad", default="target/release/gpurad")
    ap.add_argument("--scene", default="scenes/sphere_disk.gltf")
    ap.add_argument("--sky", help="an equirectangular map (default: bench/sky_hdr.py's, 1024 wide)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("more", nargs="*", help="options for every render (after --)")
    a = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="gpurad-envcost-")
    sky = a.sky
    if sky is None:
        sky = os.path.join(tmp, "sky.hdr")
        here = os.path.dirname(os.path.abspath(__file__))
        subprocess.run([sys.executable, os.path.join(here, "sky_hdr.py"), sky, "--width", "1024"], check=True)
    settings = {
        "none": [],
        "uniform": ["--environment", "0.2,0.3,0.5"],
        "map": ["--environment", sky],
        "map, --nee 0": ["--environment", sky, "--nee", "0"],
        "map, no draws, --nee 0": ["--environment", sky, "--environment-draws", "0", "--nee", "0"],
    }
    base = a.more or ["--width", "400", "--spp", "16"]
    out, stats = os.path.join(tmp, "o.exr"), os.path.join(tmp, "s.json")
    rows = {k: [] for k in settings}
    for _ in range(a.repeats):
        for k, extra in settings.items():
            t = time.time()
            subprocess.run([a.gpurad, a.scene, "--out", out, "--stats", stats, "-q", *base, *extra], check=True)
            wall = time.time() - t
            st = {s["stage"]: s["wall_ms"] for s in json.load(open(stats))["stages"]}
            transfer = st.get("transfer (gather)", st.get("transfer (pairwise)", 0.0))
            rows[k].append((wall, transfer, st.get("render", 0.0)))
    print("| setting | process s | transfer ms | render ms |")
    print("|---|---|---|---|")
    for k, v in rows.items():
        cell = lambda i, f: ", ".join(f.format(r[i]) for r in v)
        print(f"| {k} | {cell(0, '{:.2f}')} | {cell(1, '{:.0f}')} | {cell(2, '{:.0f}')} |")


if __name__ == "__main__":
    main()
