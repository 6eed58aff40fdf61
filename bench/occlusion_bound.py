#!/usr/bin/env python3
"""phi_L's occlusion bound (--radius-occlusion K) on CornellBox-Original: each K rendered at
seeds 1-3; the image means, their spread from seed to seed (the RMSE between two seeds over
the mean), and, with --ref, each render's mean ratio and RMSE against a path-traced
reference over the rows below the ceiling (rows >= 40 of 256: the light's edge and the
slit's glow around it are left out), as BENCHMARKS.md "Supports bounded by occlusion" gives
them. Runs with the Mitsuba venv's python (numpy, mi.Bitmap: bench/mitsuba/README.md).

    P=/work/mitsuba-venv/bin/python
    $P bench/occlusion_bound.py --write-scene /tmp/cbo_cam.gltf     # the file with a camera
    $P bench/mitsuba/render.py /tmp/cbo_cam.gltf --out /tmp/cbo_ref.exr --spp 8192 \\
        --width 256 --height 256 --seed 7
    $P bench/occlusion_bound.py --ref /tmp/cbo_ref.exr [--k 0,1,2,4] [--gpurad target/release/gpurad]

With --single-sided-light (here and in --write-scene) the light emits down only: what it
sends up into the 1 cm slit above it, and the slit back into the room, is gone from both
renderers (BENCHMARKS.md, "What CornellBox-Original's slit adds"):

    $P bench/occlusion_bound.py --single-sided-light --write-scene /tmp/cbo_ss.gltf
    $P bench/mitsuba/render.py /tmp/cbo_ss.gltf --out /tmp/cbo_ss_ref.exr --spp 8192 \\
        --width 256 --height 256 --seed 7
    $P bench/occlusion_bound.py --single-sided-light --ref /tmp/cbo_ss_ref.exr --k 2

--split-ceiling cuts CornellBox-Original's ceiling over the light out as a material (so a
basis group) of its own, the same surface otherwise; --extra passes more arguments to
gpurad (`--extra "--rays 512"`).

The corpus file has no camera; the written copy adds one at (0, 1, 3.4) looking along -Z,
yfov 0.69, square, so that the ceiling and the light are in view for both renderers.
With --bevy, the same for Bevy_CornellBox (its light also a double-sided quad just under
the ceiling): a .gltf with the GLB's buffer as a data: URI (Mitsuba's converter reads no
.glb) and a camera at (-278, 274.4, 800) looking along -Z into the open front, yfov 0.69.

    $P bench/occlusion_bound.py --scenes

renders nine scenes (scenes/ and the corpus, a uniform sky for the models without light)
with K = 0 and K = 2 at their defaults otherwise and prints, per scene, the elements bounded,
the coverage-gap pixels of both, the mean of K = 2 over K = 0 and their RMS difference over
the mean.
"""

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
CORPUS = HERE.parent / "../shared/corpus/gltf/CornellBox-Original/CornellBox-Original.gltf"
BEVY = HERE.parent / "../shared/corpus/gltf/Bevy_CornellBox/CornellBox.glb"


def read_glb(path: Path) -> dict:
    """A GLB's JSON with its BIN chunk as buffers[0]'s data: URI."""
    import base64
    import struct

    data = path.read_bytes()
    magic, _, length = struct.unpack_from("<III", data, 0)
    assert magic == 0x46546C67 and length == len(data), f"{path}: not a GLB"
    chunks, at = {}, 12
    while at < length:
        size, kind = struct.unpack_from("<II", data, at)
        chunks[kind] = data[at + 8:at + 8 + size]
        at += 8 + size
    g = json.loads(chunks[0x4E4F534A])
    g["buffers"][0]["uri"] = ("data:application/octet-stream;base64,"
                              + base64.b64encode(chunks[0x004E4942]).decode())
    return g


def split_gap_ceiling(g: dict) -> None:
    """CornellBox-Original's ceiling quad cut into the rectangle over the light quad and the
    four around it, both read off the file (the `ceiling` material's primitive and the
    emissive one, by their POSITION accessors' bounds, which glTF requires); the rectangle
    gets a copy of the ceiling's material of its own (`ceilingGap`), so its basis group is
    its own. The same surface, normal and albedo: a reference of the unsplit file serves."""
    import base64
    import copy
    import struct

    mesh = g["meshes"][0]

    def only(pred, what):
        found = [p for p in mesh["primitives"] if pred(g["materials"][p["material"]])]
        assert len(found) == 1, f"not CornellBox-Original: {len(found)} {what} primitives"
        return found[0]

    ceiling = only(lambda m: m.get("name") == "ceiling", "ceiling")
    light = only(lambda m: any(m.get("emissiveFactor", [0, 0, 0])), "emissive")
    cmin, cmax = (g["accessors"][ceiling["attributes"]["POSITION"]][k] for k in ("min", "max"))
    lmin, lmax = (g["accessors"][light["attributes"]["POSITION"]][k] for k in ("min", "max"))
    assert cmin[2] == cmax[2] and lmin[2] == lmax[2], "ceiling or light not flat in z"
    assert cmin[0] < lmin[0] < lmax[0] < cmax[0] and cmin[1] < lmin[1] < lmax[1] < cmax[1], \
        "the light does not lie within the ceiling's extent"
    x0, y0, z = cmin
    x1, y1 = cmax[0], cmax[1]
    lx0, ly0, lx1, ly1 = lmin[0], lmin[1], lmax[0], lmax[1]
    # The ceiling's normal (its first vertex's; the quad is flat), and a winding to match.
    na = g["accessors"][ceiling["attributes"]["NORMAL"]]
    view = g["bufferViews"][na["bufferView"]]
    blob = base64.b64decode(g["buffers"][view["buffer"]]["uri"].split(",", 1)[1])
    normal = struct.unpack_from("<3f", blob, view.get("byteOffset", 0) + na.get("byteOffset", 0))

    def rect(xa, xb, ya, yb):  # counter-clockwise seen from +z, clockwise for a -z normal
        corners = [(xa, yb, z), (xa, ya, z), (xb, ya, z), (xb, yb, z)]
        return corners if normal[2] > 0 else corners[::-1]

    gap_material = len(g["materials"])
    parts = [([rect(x0, x1, ly1, y1), rect(x0, x1, y0, ly0), rect(x0, lx0, ly0, ly1),
               rect(lx1, x1, ly0, ly1)], ceiling["material"]),
             ([rect(lx0, lx1, ly0, ly1)], gap_material)]
    data = bytearray()
    prims = []
    for rects, material in parts:
        pos = [v for r in rects for v in r]
        idx = [4 * i + k for i in range(len(rects)) for k in (0, 1, 2, 0, 2, 3)]
        ids = []
        for kind, payload in (("pos", b"".join(struct.pack("<3f", *v) for v in pos)),
                              ("nrm", struct.pack("<3f", *normal) * len(pos)),
                              ("idx", b"".join(struct.pack("<I", i) for i in idx))):
            g["bufferViews"].append({"buffer": len(g["buffers"]), "byteOffset": len(data),
                                     "byteLength": len(payload),
                                     "target": 34963 if kind == "idx" else 34962})
            data += payload
            a = {"bufferView": len(g["bufferViews"]) - 1,
                 "componentType": 5125 if kind == "idx" else 5126,
                 "count": len(idx) if kind == "idx" else len(pos),
                 "type": "SCALAR" if kind == "idx" else "VEC3"}
            if kind == "pos":
                a["min"] = [min(v[i] for v in pos) for i in range(3)]
                a["max"] = [max(v[i] for v in pos) for i in range(3)]
            g["accessors"].append(a)
            ids.append(len(g["accessors"]) - 1)
        prims.append({"attributes": {"POSITION": ids[0], "NORMAL": ids[1]}, "indices": ids[2],
                      "material": material})
    mesh["primitives"] = [p for p in mesh["primitives"] if p is not ceiling] + prims
    gap = copy.deepcopy(g["materials"][ceiling["material"]])
    gap["name"] = "ceilingGap"
    g["materials"].append(gap)
    g["buffers"].append({"byteLength": len(data), "uri": "data:application/octet-stream;base64,"
                         + base64.b64encode(bytes(data)).decode()})


def write_scene(out: Path, bevy: bool = False, single_sided_light: bool = False,
                split_ceiling: bool = False) -> None:
    g = read_glb(BEVY) if bevy else json.loads(CORPUS.read_text())
    if split_ceiling:
        split_gap_ceiling(g)
    if single_sided_light:
        # The emitters emit from their front faces alone (down, into the room): what the
        # light adds through the slit above it is then gone from both renderers.
        for m in g["materials"]:
            if any(m.get("emissiveFactor", [0, 0, 0])):
                m["doubleSided"] = False
    g["cameras"] = [{"type": "perspective",
                     "perspective": {"yfov": 0.69, "aspectRatio": 1.0,
                                     "znear": 1.0 if bevy else 0.01}}]
    eye = [-278.0, 274.4, 800.0] if bevy else [0, 1, 3.4]
    g["nodes"].append({"name": "camera", "camera": 0, "translation": eye})
    g["scenes"][g.get("scene", 0)]["nodes"].append(len(g["nodes"]) - 1)
    out.write_text(json.dumps(g))


SCENES = [
    ("scenes/cornell_box.gltf", False),
    ("scenes/textured_room.gltf", False),
    ("scenes/sphere_disk.gltf", False),
    ("../shared/corpus/gltf/DamagedHelmet/glTF-Binary/DamagedHelmet.glb", True),
    ("../shared/corpus/gltf/GlamVelvetSofa/glTF-Binary/GlamVelvetSofa.glb", True),
    ("../shared/corpus/gltf/Bevy_IrradianceVolumeExample/IrradianceVolumeExample.glb", True),
    ("../shared/corpus/gltf/LightsPunctualLamp/glTF/LightsPunctualLamp.gltf", True),
    ("../shared/corpus/gltf/Bevy_CornellBox/CornellBox.glb", False),
    ("../shared/corpus/gltf/CornellBox-Original/CornellBox-Original.gltf", False),
]


def compare_scenes(gpurad: str, read_exr, np) -> None:
    print("| scene | elements bounded | gap pixels K = 0, 2 | mean, K = 2 over K = 0 | RMS difference / mean |")
    print("|---|---:|---:|---:|---:|")
    with tempfile.TemporaryDirectory() as tmp:
        for rel, sky in SCENES:
            runs = []
            for k in (0, 2):
                out, stats = Path(tmp) / f"{k}.exr", Path(tmp) / f"{k}.json"
                cmd = [gpurad, str(HERE.parent / rel), "--out", str(out), "--width", "256",
                       "--radius-occlusion", str(k), "--quiet", "--stats", str(stats)]
                subprocess.run(cmd + (["--environment", "1,1,1"] if sky else []), check=True)
                runs.append((read_exr(out)[..., :3].astype(np.float64),
                             json.loads(stats.read_text())))
            (a, sa), (b, sb) = runs
            bounded = (sb.get("occlusion") or {}).get("bounded_elements", 0)
            rms = np.sqrt(((a - b) ** 2).mean()) / a.mean()
            print(f"| {Path(rel).name}{' (sky)' if sky else ''} | {bounded} | "
                  f"{sa['coverage_gap_pixels']}, {sb['coverage_gap_pixels']} | "
                  f"{b.mean() / a.mean():.3f} | {rms:.3f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gpurad", default=str(HERE.parent / "target/release/gpurad"))
    ap.add_argument("--k", default="0,1,2,4")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--ref", help="a path-traced EXR of the written scene at 256 x 256")
    ap.add_argument("--write-scene", help="write the corpus file with a camera here and stop")
    ap.add_argument("--bevy", action="store_true",
                    help="Bevy_CornellBox instead of CornellBox-Original")
    ap.add_argument("--rows-from", type=int, default=40,
                    help="compare with --ref from this row down (default %(default)s)")
    ap.add_argument("--scenes", action="store_true", help="K = 0 against K = 2 on nine scenes")
    ap.add_argument("--split-ceiling", action="store_true",
                    help="CornellBox-Original's ceiling over the light a material (basis group) "
                         "of its own")
    ap.add_argument("--extra", default="", help="more gpurad arguments, space-separated")
    ap.add_argument("--single-sided-light", action="store_true",
                    help="the written scene's emissive materials single-sided (the light emits "
                         "down only, none into the slit above it)")
    a = ap.parse_args()
    if a.write_scene:
        write_scene(Path(a.write_scene), a.bevy, a.single_sided_light, a.split_ceiling)
        return
    sys.path.insert(0, str(HERE / "mitsuba"))
    import numpy as np
    from common import read_exr

    if a.scenes:
        compare_scenes(a.gpurad, read_exr, np)
        return

    ref = read_exr(a.ref)[..., :3].astype(np.float64) if a.ref else None
    seeds = [int(s) for s in a.seeds.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        scene = Path(tmp) / "cbo_cam.gltf"
        write_scene(scene, a.bevy, a.single_sided_light, a.split_ceiling)
        r0 = a.rows_from
        print(f"| K | seed | elements bounded | image mean | mean / ref (rows >= {r0}) | RMSE / ref mean (rows >= {r0}) |")
        print("|---|---|---:|---:|---:|---:|")
        for k in [float(x) for x in a.k.split(",")]:
            images = []
            for seed in seeds:
                out = Path(tmp) / f"k{k}_{seed}.exr"
                stats = Path(tmp) / "stats.json"
                subprocess.run([a.gpurad, str(scene), "--out", str(out), "--width", "256",
                                "--seed", str(seed), "--radius-occlusion", str(k), "--quiet",
                                "--stats", str(stats), *a.extra.split()], check=True)
                occ = json.loads(stats.read_text()).get("occlusion") or {}
                img = read_exr(out)[..., :3].astype(np.float64)
                images.append(img)
                row = f"| {k:g} | {seed} | {occ.get('bounded_elements', 0)} | {img.mean():.5f} |"
                if ref is not None:
                    a_, r_ = img[r0:], ref[r0:]
                    rmse = np.sqrt(((a_ - r_) ** 2).mean()) / r_.mean()
                    row += f" {a_.mean() / r_.mean():.3f} | {rmse:.3f} |"
                else:
                    row += " | |"
                print(row)
            pairs = [np.sqrt(((x - y) ** 2).mean()) / y.mean()
                     for x, y in itertools.combinations(images, 2)]
            means = [x.mean() for x in images]
            print(f"| {k:g} | seed to seed | | largest / smallest {max(means) / min(means):.3f} | "
                  f"| RMSE between seeds / mean {min(pairs):.3f}-{max(pairs):.3f} |")


if __name__ == "__main__":
    main()
