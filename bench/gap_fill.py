#!/usr/bin/env python3
"""Coverage-gap pixels and the fill's cost against --gap-probes: each scene and seed
rendered with every probe count given, the coverage-gap pixels, the fill's counts (elements
grown, gap probes left) and its stage time beside the gather transfer's, from --stats.
Stdlib only.

    python3 bench/gap_fill.py [--gpurad target/release/gpurad] [--probes 0,8,16,32]
        [--width 400] [--spp 4] [--corpus ../shared/corpus/gltf] [--extra "OPTIONS"]

The Cornell box (scenes/) at 2,000, 8,000 and 20,000 centroids, seeds 1 to 4; three corpus
models under a uniform sky (--environment 1,1,1), 2,000 centroids, seeds 1 to 3.
"""

import argparse
import glob
import json
import os
import shlex
import subprocess
import tempfile


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gpurad", default="target/release/gpurad")
    ap.add_argument("--probes", default="0,8,16,32")
    ap.add_argument("--width", default="400")
    ap.add_argument("--spp", default="4")
    ap.add_argument("--corpus", default="../shared/corpus/gltf")
    ap.add_argument("--extra", default="",
                    help='more gpurad options for every render, e.g. "--radius-occlusion 0"')
    a = ap.parse_args()
    probes = [int(p) for p in a.probes.split(",")]
    runs = [("cornell_box", "scenes/cornell_box.gltf", n, s, [])
            for n in (2000, 8000, 20000) for s in (1, 2, 3, 4)]
    for name in ("DamagedHelmet", "GlamVelvetSofa", "AlphaBlendModeTest"):
        found = sorted(glob.glob(os.path.join(a.corpus, name, "glTF-Binary", "*.glb")))
        if not found:
            print(f"({name}: not found under {a.corpus}, left out)")
            continue
        runs += [(name, found[0], 2000, s, ["--environment", "1,1,1"]) for s in (1, 2, 3)]
    tmp = tempfile.mkdtemp(prefix="gpurad-gapfill-")
    out, stats = os.path.join(tmp, "o.png"), os.path.join(tmp, "s.json")
    print("| scene | n | seed | " + " | ".join(f"gap px, {p} probes" for p in probes)
          + " | grown elements | probes left | fill ms / gather ms |")
    print("|---|---:|---:|" + "---:|" * len(probes) + "---|---|---|")
    for name, path, n, seed, extra in runs:
        gaps, grown, left, cost = [], [], [], []
        for p in probes:
            subprocess.run([a.gpurad, path, "--out", out, "--stats", stats, "-q",
                            "--width", a.width, "--spp", a.spp, "--centroids", str(n),
                            "--seed", str(seed), "--gap-probes", str(p), *extra,
                            *shlex.split(a.extra)], check=True)
            st = json.load(open(stats))
            gaps.append(str(st["coverage_gap_pixels"]))
            times = {s["stage"]: s["wall_ms"] for s in st["stages"]}
            if "gap_fill" in st:
                f = st["gap_fill"]
                grown.append(f"{f['grown_elements']}")
                left.append(f"{f['gap_probes_left']}")
                cost.append(f"{times['gap fill']:.0f}/{times['transfer (gather)']:.0f}")
        print(f"| {name} | {n} | {seed} | " + " | ".join(gaps) + f" | {', '.join(grown)} | "
              + f"{', '.join(left)} | " + ", ".join(cost) + " |", flush=True)


if __name__ == "__main__":
    main()
