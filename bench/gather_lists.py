#!/usr/bin/env python3
"""Full against sampled gather lists (`--gather-lists`) over several scenes: the error of each
against a converged render of the same scene, and the time of the stages the choice moves
(BENCHMARKS.md, "Full or sampled gather lists").

Usage: gather_lists.py [--gpurad target/release/gpurad] [--corpus ../shared/corpus/gltf]
       [--json FILE] [--width 256] [--spp 16] [--seeds 1,2]

Per scene, a reference: 12,000 elements, 128 gather rays, full lists, the same pixels
(`--seed` 99), in the same `--direct` mode. Then at 2,000 and 6,000 elements and the default 64 rays, each list mode at
each seed. The error is examples/exr_diff.rs's RMSE over the reference's mean (the whole
image); the pixel samples' own noise is in both modes alike (the same --spp and seed). The
times are the --stats stages "transfer (gather)" and "jacobi" and the sum of every stage.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def scenes(corpus: Path) -> list[tuple[str, str, list[str]]]:
    s = [
        ("cornell_box", str(ROOT / "scenes/cornell_box.gltf"), []),
        ("textured_room", str(ROOT / "scenes/textured_room.gltf"), []),
        ("sphere_disk", str(ROOT / "scenes/sphere_disk.gltf"), []),
    ]
    for name, sky in [("CornellBox-Original", False), ("GlamVelvetSofa", True),
                      ("DamagedHelmet", True)]:
        files = [f for g in ["glTF-Binary/*.glb", "glTF/*.gltf", "*.glb", "*.gltf"]
                 for f in sorted((corpus / name).glob(g))]
        if files:
            s.append((name, str(files[0]), ["--environment", "1,1,1"] if sky else []))
        else:
            print(f"{name}: not in {corpus}, left out", file=sys.stderr)
    return s


def render(exe: str, scene: str, extra: list[str], out: Path, width: int, spp: int,
           n: int, rays: int, lists: str, seed: int, direct: str) -> dict:
    stats = out.with_suffix(".json")
    cmd = [exe, scene, "--out", str(out), "--width", str(width), "--spp", str(spp),
           "--centroids", str(n), "--rays", str(rays), "--gather-lists", lists,
           "--seed", str(seed), "--direct", direct, "--quiet", "--stats", str(stats), *extra]
    subprocess.run(cmd, check=True)
    v = json.loads(stats.read_text())
    st = {s["stage"]: s["wall_ms"] for s in v["stages"]}
    return {
        "transfer_ms": sum(ms for k, ms in st.items() if k.startswith("transfer")),
        "jacobi_ms": st.get("jacobi", 0.0),
        "total_ms": sum(st.values()),
        "nonzeros": v.get("nonzeros"),
        "iterations": v.get("iterations"),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--gpurad", default=str(ROOT / "target/release/gpurad"))
    ap.add_argument("--diff", default=str(ROOT / "target/release/examples/exr_diff"))
    ap.add_argument("--corpus", default=str(ROOT.parent / "shared/corpus/gltf"))
    ap.add_argument("--json")
    ap.add_argument("--width", type=int, default=256)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--elements", default="2000,6000")
    ap.add_argument("--direct", default="pixel", choices=["pixel", "basis"],
                    help="basis: the solve's radiance alone, without the pixels' own noise")
    a = ap.parse_args()
    seeds = [int(x) for x in a.seeds.split(",")]
    counts = [int(x) for x in a.elements.split(",")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        for name, path, extra in scenes(Path(a.corpus)):
            ref = t / f"{name}_ref.exr"
            render(a.gpurad, path, extra, ref, a.width, a.spp, 12000, 128, "full", 99, a.direct)
            for n in counts:
                for lists in ["full", "sampled"]:
                    for seed in seeds:
                        out = t / f"{name}_{n}_{lists}_{seed}.exr"
                        r = render(a.gpurad, path, extra, out, a.width, a.spp, n, 64,
                                   lists, seed, a.direct)
                        d = json.loads(subprocess.run([a.diff, str(out), str(ref)],
                                                      check=True, capture_output=True,
                                                      text=True).stdout)
                        r.update(scene=name, n=n, lists=lists, seed=seed,
                                 rmse_rel_mean=d["rmse_rel_mean"])
                        rows.append(r)
                        print(json.dumps(r), flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    print("\n| scene | n | lists | error (mean of seeds) | transfer ms | Jacobi ms | total ms | nonzeros |")
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    keys = sorted({(r["scene"], r["n"], r["lists"]) for r in rows},
                  key=lambda k: ([s[0] for s in scenes(Path(a.corpus))].index(k[0]), k[1], k[2]))
    for k in keys:
        rs = [r for r in rows if (r["scene"], r["n"], r["lists"]) == k]
        m = lambda f: sum(r[f] for r in rs) / len(rs)  # noqa: E731
        print(f"| {k[0]} | {k[1]} | {k[2]} | {m('rmse_rel_mean'):.4f} | {m('transfer_ms'):.0f} "
              f"| {m('jacobi_ms'):.0f} | {m('total_ms'):.0f} | {rs[0]['nonzeros']} |")


if __name__ == "__main__":
    main()
