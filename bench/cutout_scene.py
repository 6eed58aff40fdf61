#!/usr/bin/env python3
"""Write a small alphaMode MASK scene, its BLEND and opaque twins (BENCHMARKS.md, "Alpha
cut-outs").

A 6 x 6 grey floor, above it a 2 x 2 double-sided quad whose base-colour texture is an 8 x 8
checker of alpha 1 and clear cells (nearest, clamped; the scene of tests/alpha_mask.rs), a
point light above and a camera looking down at it. `cutout.gltf` masks the quad (default
cutoff 0.5; clear cells alpha 0), so half its cells are holes; `cutout_blend.gltf` blends it
(clear cells alpha 64/255, a quarter coverage); `cutout_opaque.gltf` is the masked file's
texture drawn opaque.

    python3 bench/cutout_scene.py /tmp/cutout
    target/release/gpurad /tmp/cutout/cutout.gltf --out cutout.png

Python 3 standard library only; the same bytes every run.
"""

import base64
import json
import struct
import sys
import zlib
from pathlib import Path


def png_rgba(w, h, pixel):
    raw = b"".join(
        b"\x00" + bytes(c for x in range(w) for c in pixel(x, y)) for y in range(h)
    )

    def chunk(tag, data):
        return (struct.pack(">I", len(data)) + tag + data
                + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF))

    return (b"\x89PNG\r\n\x1a\n"
            + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


def quad(y, h):
    """Four corners (counter-clockwise seen from +y), normals +y, uv over the quad."""
    corners = [(-h, y, -h), (-h, y, h), (h, y, h), (h, y, -h)]
    uv = [((x + h) / (2 * h), (z + h) / (2 * h)) for x, _, z in corners]
    return corners, uv


def scene(mode: str) -> dict:
    clear = 64 if mode == "BLEND" else 0
    checker = png_rgba(8, 8, lambda x, y: (200, 60, 60, 255 if (x + y) % 2 == 0 else clear))
    floor, floor_uv = quad(0.0, 3.0)
    top, top_uv = quad(1.5, 1.0)
    blob = b""
    views = []
    for data in (floor, top):
        views.append((len(blob), "<3f", data))
        blob += b"".join(struct.pack("<3f", *v) for v in data)
    normals = [(0.0, 1.0, 0.0)] * 4
    n_off = len(blob)
    blob += b"".join(struct.pack("<3f", *n) for n in normals)
    uv_offs = []
    for uv in (floor_uv, top_uv):
        uv_offs.append(len(blob))
        blob += b"".join(struct.pack("<2f", *t) for t in uv)
    i_off = len(blob)
    blob += struct.pack("<6H", 0, 1, 2, 0, 2, 3) + b"\x00\x00"
    accessors = []

    def acc(offset, count, kind, comp=5126, **extra):
        accessors.append({"bufferView": 0, "byteOffset": offset, "componentType": comp,
                          "count": count, "type": kind, **extra})
        return len(accessors) - 1

    prims = []
    for k, (off, _, data) in enumerate(views):
        pos = acc(off, 4, "VEC3", min=[min(v[i] for v in data) for i in range(3)],
                  max=[max(v[i] for v in data) for i in range(3)])
        prims.append({"attributes": {"POSITION": pos, "NORMAL": acc(n_off, 4, "VEC3"),
                                     "TEXCOORD_0": acc(uv_offs[k], 4, "VEC2")},
                      "indices": acc(i_off, 6, "SCALAR", comp=5123), "material": k})
    checker_material = {"name": "checker",
                        "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.8, 0.8, 1.0],
                                                 "baseColorTexture": {"index": 0},
                                                 "metallicFactor": 0.0},
                        "doubleSided": True}
    if mode != "OPAQUE":
        checker_material["alphaMode"] = mode
    return {
        "asset": {"version": "2.0", "generator": "gpurad bench/cutout_scene.py"},
        "scene": 0,
        "scenes": [{"nodes": [0, 1, 2, 3]}],
        "extensionsUsed": ["KHR_lights_punctual"],
        "extensions": {"KHR_lights_punctual": {
            "lights": [{"type": "point", "intensity": 40.0, "color": [1.0, 1.0, 1.0]}]}},
        "nodes": [{"mesh": 0}, {"mesh": 1},
                  {"extensions": {"KHR_lights_punctual": {"light": 0}},
                   "translation": [0.0, 3.5, 0.0]},
                  {"camera": 0, "translation": [0.0, 5.0, 5.5],
                   "rotation": [-0.3826834, 0.0, 0.0, 0.9238795]}],
        "cameras": [{"type": "perspective",
                     "perspective": {"yfov": 0.9, "aspectRatio": 1.0, "znear": 0.1}}],
        "buffers": [{"byteLength": len(blob),
                     "uri": "data:application/octet-stream;base64,"
                            + base64.b64encode(blob).decode()}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(blob)}],
        "accessors": accessors,
        "meshes": [{"primitives": [prims[0]]}, {"primitives": [prims[1]]}],
        "materials": [{"name": "floor", "pbrMetallicRoughness": {
                          "baseColorFactor": [0.8, 0.8, 0.8, 1.0], "metallicFactor": 0.0}},
                      checker_material],
        "textures": [{"source": 0, "sampler": 0}],
        "samplers": [{"magFilter": 9728, "minFilter": 9728, "wrapS": 33071, "wrapT": 33071}],
        "images": [{"uri": "data:image/png;base64," + base64.b64encode(checker).decode()}],
    }


def main() -> None:
    if len(sys.argv) != 2:
        sys.exit("usage: cutout_scene.py OUT_DIR")
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    for name, mode in (("cutout.gltf", "MASK"), ("cutout_blend.gltf", "BLEND"),
                       ("cutout_opaque.gltf", "OPAQUE")):
        (out / name).write_text(json.dumps(scene(mode), indent=1) + "\n")
        print(out / name)


if __name__ == "__main__":
    main()
