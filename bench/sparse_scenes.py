#!/usr/bin/env python3
"""The support grid on scenes whose bounds are mostly empty: scenes/cornell_box.gltf with a
small copy of its floor quad (0.56 a side) placed far away, rendered by each gpurad binary
given, alternating, with the grid's header and the stage times from --stats. Stdlib only.

    python3 bench/sparse_scenes.py --gpurad A [--gpurad B ...] [--repeats 2]
        [--centroids 10000] [--rays 32]

Scenes (written to a temporary folder): "box" (the Cornell box alone), "far along z" (the
quad 2,000 away along -z: the bounds a thin line) and "far diagonal" (1,000 away on every
axis: the bounds a cube, almost all empty). 256 x 256, 1 spp.
"""

import argparse
import json
import subprocess
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENES = {
    "box": None,
    "far along z": [0.0, 2.0, -2000.0],
    "far diagonal": [1000.0, 1000.0, -1000.0],
}


def write_scene(folder: Path, name: str, offset) -> Path:
    d = json.loads((ROOT / "scenes/cornell_box.gltf").read_text())
    if offset is not None:
        d["nodes"].append({"name": "far quad", "mesh": d["nodes"][0]["mesh"],
                           "translation": offset, "scale": [0.1, 0.1, 0.1]})
        d["scenes"][0]["nodes"].append(len(d["nodes"]) - 1)
    path = folder / (name.replace(" ", "_") + ".gltf")
    path.write_text(json.dumps(d))
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gpurad", action="append", required=True)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--centroids", default="10000")
    ap.add_argument("--rays", default="32")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        print("| scene | binary | run | grid | largest bucket | wide | support grid ms | gap fill ms | transfer ms | render ms | all stages ms |")
        print("|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|")
        for name, offset in SCENES.items():
            scene = write_scene(tmp, name, offset)
            for run in range(a.repeats):
                for exe in a.gpurad:
                    stats = tmp / "s.json"
                    subprocess.run([exe, "-q", str(scene), "--out", str(tmp / "o.png"),
                                    "--width", "256", "--height", "256", "--spp", "1",
                                    "--centroids", a.centroids, "--rays", a.rays,
                                    "--stats", str(stats)], check=True)
                    st = json.loads(stats.read_text())
                    ms = {s["stage"]: s["wall_ms"] for s in st["stages"]}
                    g = st["support_grid"]
                    grid = "x".join(str(x) for x in g["dims"]) + f" of {g['cell']:.3f}"
                    if g.get("hashed"):
                        grid += f", {g['buckets']} buckets by hash"
                    print(f"| {name} | {exe} | {run + 1} | {grid} | {g['largest_cell']} | "
                          f"{g.get('wide', '-')} | {ms.get('support grid', 0):.0f} | "
                          f"{ms.get('gap fill', 0):.0f} | {ms.get('transfer (gather)', 0):.0f} | "
                          f"{ms.get('render', 0):.0f} | {sum(ms.values()):.0f} |", flush=True)


if __name__ == "__main__":
    main()
