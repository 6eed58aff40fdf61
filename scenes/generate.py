#!/usr/bin/env python3
"""Generate gpurad's test scenes as self-contained glTF 2.0 files (stdlib only).

Usage: python3 scenes/generate.py   (writes next to this script, same bytes every run)

Scenes:
  cornell_box.gltf    the Cornell box (Cornell University data, mm / 100: a ~5.5 m box)
  sphere_disk.gltf    the seed paper's validation scene: sphere r=5 at h=20 above a disk R=40
  textured_room.gltf  a closed 4 x 4 x 2.8 m room with PNG textures, spot + point lights

Conventions: glTF units (metres), +Y up, right-handed; every triangle is counter-clockwise
seen from its front (the side its vertex normals point to); materials are single-sided
diffuse (metallicFactor 0, roughnessFactor 1). All binary data is embedded as base64
data: URIs, so each scene is a single file.
"""

from __future__ import annotations

import base64
import json
import math
import struct
import zlib
from pathlib import Path

OUT_DIR = Path(__file__).resolve().parent
GENERATOR = "gpurad scenes/generate.py"

ARRAY_BUFFER = 34962
ELEMENT_ARRAY_BUFFER = 34963
FLOAT = 5126
UNSIGNED_SHORT = 5123
UNSIGNED_INT = 5125
REPEAT = 10497
LINEAR = 9729
LINEAR_MIPMAP_LINEAR = 9987

# Quaternion [x, y, z, w] turning local -Z to world -Y (rotation about X by -90 degrees).
S = math.sqrt(0.5)
POINT_DOWN = [-S, 0.0, 0.0, S]


# ----------------------------------------------------------------------------- vector math

def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def scale(a, s):
    return (a[0] * s, a[1] * s, a[2] * s)


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def normalize(a):
    n = math.sqrt(dot(a, a))
    return (a[0] / n, a[1] / n, a[2] / n)


def quat_rotate(q, v):
    """Rotate vector v by unit quaternion q = [x, y, z, w]."""
    u = (q[0], q[1], q[2])
    w = q[3]
    t = scale(cross(u, v), 2.0)
    return add(add(v, scale(t, w)), cross(u, t))


def look_at_quat(eye, target, up=(0.0, 1.0, 0.0)):
    """Rotation [x, y, z, w] of a glTF camera at `eye` (looking along local -Z, +Y up)
    so that it looks at `target`."""
    f = normalize(sub(target, eye))
    zc = scale(f, -1.0)  # camera +Z points backwards
    xc = normalize(cross(up, zc))
    yc = cross(zc, xc)
    # Rotation matrix with columns xc, yc, zc -> quaternion.
    m00, m01, m02 = xc[0], yc[0], zc[0]
    m10, m11, m12 = xc[1], yc[1], zc[1]
    m20, m21, m22 = xc[2], yc[2], zc[2]
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = [(m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s]
    elif m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2.0
        q = [0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s]
    elif m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2.0
        q = [(m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s]
    else:
        s = math.sqrt(1.0 + m22 - m00 - m11) * 2.0
        q = [(m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s]
    n = math.sqrt(sum(c * c for c in q))
    q = [c / n for c in q]
    # Self-check: local -Z must map onto the viewing direction.
    d = quat_rotate(q, (0.0, 0.0, -1.0))
    assert dot(d, f) > 1.0 - 1e-9, (d, f)
    return q


def f32(x: float) -> float:
    """The double that a float32 holding x reads back as (for exact accessor min/max)."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


# ----------------------------------------------------------------------------- geometry

class MeshData:
    """Triangles with per-vertex position, unit normal and optional UV."""

    def __init__(self, textured: bool = False):
        self.textured = textured
        self.positions: list[tuple] = []
        self.normals: list[tuple] = []
        self.uvs: list[tuple] = []
        self.indices: list[int] = []

    def vertex(self, p, n, uv=None) -> int:
        self.positions.append(tuple(float(c) for c in p))
        self.normals.append(normalize(n))
        if self.textured:
            assert uv is not None
            self.uvs.append((float(uv[0]), float(uv[1])))
        return len(self.positions) - 1

    def triangle(self, a: int, b: int, c: int) -> None:
        """Add a triangle whose corners are CCW seen from the vertex normals' side."""
        pa, pb, pc = self.positions[a], self.positions[b], self.positions[c]
        g = cross(sub(pb, pa), sub(pc, pa))
        assert dot(g, g) > 0.0, "degenerate triangle"
        n = add(add(self.normals[a], self.normals[b]), self.normals[c])
        assert dot(g, n) > 0.0, "triangle winding disagrees with its normals"
        self.indices += [a, b, c]

    def quad(self, corners, normal, uvs=None) -> None:
        """A flat quad as two triangles. `corners` go round the quad in either direction;
        they are reordered to be counter-clockwise seen from the side `normal` points to."""
        corners = [tuple(map(float, c)) for c in corners]
        uvs = list(uvs) if uvs is not None else [None] * 4
        g = cross(sub(corners[1], corners[0]), sub(corners[2], corners[0]))
        if dot(g, normal) < 0.0:
            corners.reverse()
            uvs.reverse()
        idx = [self.vertex(p, normal, uv) for p, uv in zip(corners, uvs)]
        self.triangle(idx[0], idx[1], idx[2])
        self.triangle(idx[0], idx[2], idx[3])

    @property
    def triangle_count(self) -> int:
        return len(self.indices) // 3


def axis_quad(axis: int, value: float, lo: tuple, hi: tuple, normal, uv_of=None):
    """Corners of an axis-aligned rectangle in the plane coordinate[axis] = value, spanning
    the other two axes from lo to hi (2-tuples, in axis order), with optional UVs."""
    others = [i for i in range(3) if i != axis]
    corners = []
    for a, b in ((lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1])):
        p = [0.0, 0.0, 0.0]
        p[axis] = value
        p[others[0]] = a
        p[others[1]] = b
        corners.append(tuple(p))
    uvs = [uv_of(p) for p in corners] if uv_of else None
    return corners, normal, uvs


def prism(mesh: MeshData, top: list, height_bottom: float, bottom_face: bool = False,
          uv_faces: bool = False) -> None:
    """A vertical prism over the convex polygon `top` (points at equal y): top face, side
    faces (outward normals), optionally the bottom face. With uv_faces, each face maps its
    own rectangle to UV [0,1]^2 (v = 0 at the face's top edge)."""
    y_top = top[0][1]
    centre = scale(tuple(map(sum, zip(*top))), 1.0 / len(top))
    full = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    mesh.quad(top, (0.0, 1.0, 0.0), full if uv_faces else None)
    if bottom_face:
        bottom = [(p[0], height_bottom, p[2]) for p in top]
        mesh.quad(bottom, (0.0, -1.0, 0.0), full if uv_faces else None)
    k = len(top)
    for i in range(k):
        a, b = top[i], top[(i + 1) % k]
        edge = sub(b, a)
        n = normalize((edge[2], 0.0, -edge[0]))
        mid = scale(add(a, b), 0.5)
        if dot(n, sub(mid, centre)) < 0.0:
            n = scale(n, -1.0)
        a0 = (a[0], height_bottom, a[2])
        b0 = (b[0], height_bottom, b[2])
        corners = [a0, b0, b, a]
        uvs = [(0.0, 1.0), (1.0, 1.0), (1.0, 0.0), (0.0, 0.0)] if uv_faces else None
        assert abs(y_top - b[1]) < 1e-12
        mesh.quad(corners, n, uvs)


# ----------------------------------------------------------------------------- glTF writer

class Gltf:
    def __init__(self):
        self.bin = bytearray()
        self.doc: dict = {
            "asset": {"version": "2.0", "generator": GENERATOR},
            "scene": 0,
            "scenes": [],
            "nodes": [],
            "meshes": [],
            "materials": [],
            "accessors": [],
            "bufferViews": [],
            "buffers": [],
        }
        self.extensions_used: set[str] = set()

    def _add(self, key: str, obj: dict) -> int:
        lst = self.doc.setdefault(key, [])
        lst.append(obj)
        return len(lst) - 1

    def _view(self, data: bytes, target: int | None) -> int:
        while len(self.bin) % 4:
            self.bin.append(0)
        view = {"buffer": 0, "byteOffset": len(self.bin), "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.bin += data
        return self._add("bufferViews", view)

    def _float_accessor(self, rows: list[tuple], type_: str, with_bounds: bool) -> int:
        width = len(rows[0])
        flat = [c for r in rows for c in r]
        data = struct.pack("<%df" % len(flat), *flat)
        acc = {"bufferView": self._view(data, ARRAY_BUFFER), "componentType": FLOAT,
               "count": len(rows), "type": type_}
        if with_bounds:
            acc["min"] = [min(f32(r[i]) for r in rows) for i in range(width)]
            acc["max"] = [max(f32(r[i]) for r in rows) for i in range(width)]
        return self._add("accessors", acc)

    def _index_accessor(self, indices: list[int], vertex_count: int) -> int:
        if vertex_count < 65536:
            data, ctype = struct.pack("<%dH" % len(indices), *indices), UNSIGNED_SHORT
        else:
            data, ctype = struct.pack("<%dI" % len(indices), *indices), UNSIGNED_INT
        return self._add("accessors", {
            "bufferView": self._view(data, ELEMENT_ARRAY_BUFFER), "componentType": ctype,
            "count": len(indices), "type": "SCALAR"})

    def primitive(self, mesh: MeshData, material: int) -> dict:
        attrs = {
            "POSITION": self._float_accessor(mesh.positions, "VEC3", True),
            "NORMAL": self._float_accessor(mesh.normals, "VEC3", False),
        }
        if mesh.textured:
            attrs["TEXCOORD_0"] = self._float_accessor(mesh.uvs, "VEC2", False)
        return {"attributes": attrs,
                "indices": self._index_accessor(mesh.indices, len(mesh.positions)),
                "material": material, "mode": 4}

    def mesh(self, name: str, parts: list[tuple[MeshData, int]]) -> int:
        return self._add("meshes", {
            "name": name, "primitives": [self.primitive(m, mat) for m, mat in parts]})

    def material(self, name: str, base_color, *, texture: int | None = None,
                 texture_scale=None, emissive=None, emissive_strength=None) -> int:
        pbr = {"baseColorFactor": [float(c) for c in base_color] + [1.0]}
        if texture is not None:
            info = {"index": texture, "texCoord": 0}
            if texture_scale is not None:
                info["extensions"] = {"KHR_texture_transform": {
                    "offset": [0.0, 0.0], "scale": [float(s) for s in texture_scale]}}
                self.extensions_used.add("KHR_texture_transform")
            pbr["baseColorTexture"] = info
        pbr["metallicFactor"] = 0.0
        pbr["roughnessFactor"] = 1.0
        mat = {"name": name, "pbrMetallicRoughness": pbr}
        if emissive is not None:
            mat["emissiveFactor"] = [float(c) for c in emissive]
        if emissive_strength is not None:
            mat["extensions"] = {"KHR_materials_emissive_strength": {
                "emissiveStrength": float(emissive_strength)}}
            self.extensions_used.add("KHR_materials_emissive_strength")
        mat["doubleSided"] = False
        return self._add("materials", mat)

    def png_texture(self, name: str, png: bytes, sampler: int) -> int:
        img = self._add("images", {
            "name": name, "mimeType": "image/png",
            "uri": "data:image/png;base64," + base64.b64encode(png).decode("ascii")})
        return self._add("textures", {"name": name, "sampler": sampler, "source": img})

    def repeat_sampler(self) -> int:
        return self._add("samplers", {"magFilter": LINEAR, "minFilter": LINEAR_MIPMAP_LINEAR,
                                      "wrapS": REPEAT, "wrapT": REPEAT})

    def camera(self, name: str, yfov: float, aspect: float, znear: float, zfar: float) -> int:
        return self._add("cameras", {"name": name, "type": "perspective", "perspective": {
            "aspectRatio": aspect, "yfov": yfov, "znear": znear, "zfar": zfar}})

    def light(self, light: dict) -> int:
        self.extensions_used.add("KHR_lights_punctual")
        ext = self.doc.setdefault("extensions", {}).setdefault(
            "KHR_lights_punctual", {"lights": []})
        ext["lights"].append(light)
        return len(ext["lights"]) - 1

    def node(self, name: str, *, mesh=None, camera=None, light=None, translation=None,
             rotation=None) -> int:
        n: dict = {"name": name}
        if mesh is not None:
            n["mesh"] = mesh
        if camera is not None:
            n["camera"] = camera
        if translation is not None:
            n["translation"] = [float(c) for c in translation]
        if rotation is not None:
            n["rotation"] = [float(c) for c in rotation]
        if light is not None:
            n["extensions"] = {"KHR_lights_punctual": {"light": light}}
        return self._add("nodes", n)

    def write(self, filename: str, scene_name: str) -> Path:
        doc = self.doc
        doc["scenes"] = [{"name": scene_name, "nodes": list(range(len(doc["nodes"])))}]
        while len(self.bin) % 4:
            self.bin.append(0)
        doc["buffers"] = [{
            "byteLength": len(self.bin),
            "uri": "data:application/octet-stream;base64,"
                   + base64.b64encode(bytes(self.bin)).decode("ascii")}]
        if self.extensions_used:
            doc["extensionsUsed"] = sorted(self.extensions_used)
        # Fixed key order; the (large) buffer data URI comes last.
        order = ["asset", "extensionsUsed", "extensions", "scene", "scenes", "nodes",
                 "cameras", "meshes", "materials", "textures", "images", "samplers",
                 "accessors", "bufferViews", "buffers"]
        out = {k: doc[k] for k in order if k in doc}
        path = OUT_DIR / filename
        path.write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
        return path


# ----------------------------------------------------------------------------- PNG writer

def png_rgb(width: int, height: int, pixel) -> bytes:
    """An 8-bit RGB PNG; pixel(x, y) -> (r, g, b) with y = 0 the top row."""
    raw = bytearray()
    for y in range(height):
        raw.append(0)  # filter type: none
        for x in range(width):
            raw += bytes(pixel(x, y))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + tag + data
                + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
            + chunk(b"IDAT", zlib.compress(bytes(raw), 9)) + chunk(b"IEND", b""))


def checker_png() -> bytes:
    """64x64, 8x8 cells of 8 px: light / dark grey."""
    return png_rgb(64, 64, lambda x, y: (200, 200, 200) if ((x // 8) + (y // 8)) % 2 == 0
                   else (60, 60, 60))


def stripes_png() -> bytes:
    """64x64, 4 vertical stripes of 16 px: cream / terracotta."""
    return png_rgb(64, 64, lambda x, y: (220, 210, 180) if (x // 16) % 2 == 0
                   else (170, 80, 50))


def crate_png() -> bytes:
    """64x64 crate face: a dark border and diagonal cross on a blue-ish fill."""
    def px(x, y):
        if x < 4 or x >= 60 or y < 4 or y >= 60 or abs(x - y) < 3 or abs(x + y - 63) < 3:
            return (40, 50, 90)
        return (90, 140, 200)
    return png_rgb(64, 64, px)


# ----------------------------------------------------------------------------- scenes

def cornell_box() -> tuple[Path, int]:
    """The Cornell box from the Cornell University data (mm), mapped to glTF by
    x' = (278 - x) / 100, y' = y / 100, z' = (279.6 - z) / 100: a rotation by 180 degrees
    about Y (so the original camera, at z = -800 looking along +z, looks along glTF -Z) and
    a scale of 1/100, giving a 5.56 x 5.488 x 5.592 box centred on x = z = 0, floor at y = 0.
    The walls are the idealised axis-aligned rectangles; the blocks use the original data."""
    g = Gltf()

    def T(x, y, z):
        return ((278.0 - x) / 100.0, y / 100.0, (279.6 - z) / 100.0)

    W, H, D = 2.78, 5.488, 2.796
    white = g.material("white", (0.73, 0.73, 0.73))
    red = g.material("red", (0.63, 0.065, 0.05))
    green = g.material("green", (0.14, 0.45, 0.091))
    light_mat = g.material("light", (0.78, 0.78, 0.78), emissive=(1.0, 1.0, 1.0),
                           emissive_strength=15.0)

    tris = 0

    def surface(name, material, quads):
        nonlocal tris
        m = MeshData()
        for corners, normal, _uvs in quads:
            m.quad(corners, normal)
        tris += m.triangle_count
        g.node(name, mesh=g.mesh(name, [(m, material)]))

    # Room: every surface faces into the box. axis_quad(axis, value, lo, hi, normal)
    surface("floor", white, [axis_quad(1, 0.0, (-W, -D), (W, D), (0.0, 1.0, 0.0))])
    surface("ceiling", white, [axis_quad(1, H, (-W, -D), (W, D), (0.0, -1.0, 0.0))])
    surface("back_wall", white, [axis_quad(2, -D, (-W, 0.0), (W, H), (0.0, 0.0, 1.0))])
    surface("left_wall_red", red, [axis_quad(0, -W, (0.0, -D), (H, D), (1.0, 0.0, 0.0))])
    surface("right_wall_green", green, [axis_quad(0, W, (0.0, -D), (H, D), (-1.0, 0.0, 0.0))])

    # Blocks (original data: top faces; sides drop to the floor; no bottom faces).
    short_top = [T(130.0, 165.0, 65.0), T(82.0, 165.0, 225.0), T(240.0, 165.0, 272.0),
                 T(290.0, 165.0, 114.0)]
    tall_top = [T(423.0, 330.0, 247.0), T(265.0, 330.0, 296.0), T(314.0, 330.0, 456.0),
                T(472.0, 330.0, 406.0)]
    for name, top in (("short_block", short_top), ("tall_block", tall_top)):
        m = MeshData()
        prism(m, top, 0.0)
        tris += m.triangle_count
        g.node(name, mesh=g.mesh(name, [(m, white)]))

    # Ceiling light: original 343..213 x 227..332 mm, 1 cm below the ceiling, facing down.
    (lx0, _, lz0), (lx1, _, lz1) = T(343.0, 0.0, 332.0), T(213.0, 0.0, 227.0)
    m = MeshData()
    m.quad(*axis_quad(1, H - 0.01, (lx0, lz0), (lx1, lz1), (0.0, -1.0, 0.0))[:2])
    tris += m.triangle_count
    g.node("ceiling_light", mesh=g.mesh("ceiling_light", [(m, light_mat)]))

    # Original camera: (278, 273, -800) mm looking along +z; film 25 mm, focal 35 mm.
    yfov = 2.0 * math.atan(12.5 / 35.0)  # 0.6859 rad = 39.3 degrees
    cam = g.camera("cornell_camera", yfov, 1.0, 0.1, 100.0)
    g.node("camera", camera=cam, translation=T(278.0, 273.0, -800.0))
    return g.write("cornell_box.gltf", "cornell_box"), tris


def sphere_disk(r=5.0, h=20.0, big_r=40.0, segments=96, rings=48, disk_rings=64,
                disk_segments=128) -> tuple[Path, int]:
    """Sphere radius r centred at height h above a one-sided disk of radius big_r (y = 0,
    normal +Y); one directional light of 0.9 lux pointing straight down."""
    g = Gltf()
    grey = g.material("grey_0.9", (0.9, 0.9, 0.9))

    # UV sphere: a pole vertex at each end, rings - 1 latitude rings in between.
    s = MeshData()
    c = (0.0, h, 0.0)

    def sph(theta, phi):
        n = (math.sin(theta) * math.cos(phi), math.cos(theta), math.sin(theta) * math.sin(phi))
        return add(c, scale(n, r)), n

    top = s.vertex(*sph(0.0, 0.0))
    ring_idx = []
    for i in range(1, rings):
        theta = math.pi * i / rings
        ring_idx.append([s.vertex(*sph(theta, 2.0 * math.pi * j / segments))
                         for j in range(segments)])
    bottom = s.vertex(*sph(math.pi, 0.0))
    # phi turns from +X towards +Z, which is clockwise seen from above (+Y), so a triangle
    # that is CCW seen from outside lists the j+1 corner before the j corner on the upper
    # ring (MeshData.triangle asserts every winding against the normals).
    for j in range(segments):
        j1 = (j + 1) % segments
        s.triangle(top, ring_idx[0][j1], ring_idx[0][j])
        s.triangle(bottom, ring_idx[-1][j], ring_idx[-1][j1])
    for i in range(len(ring_idx) - 1):
        a_row, b_row = ring_idx[i], ring_idx[i + 1]
        for j in range(segments):
            j1 = (j + 1) % segments
            s.triangle(a_row[j], a_row[j1], b_row[j1])
            s.triangle(a_row[j], b_row[j1], b_row[j])

    # Disk: centre vertex, disk_rings concentric rings of disk_segments vertices.
    d = MeshData()
    up = (0.0, 1.0, 0.0)
    centre = d.vertex((0.0, 0.0, 0.0), up)
    rows = []
    for k in range(1, disk_rings + 1):
        rad = big_r * k / disk_rings
        rows.append([d.vertex((rad * math.cos(2.0 * math.pi * j / disk_segments), 0.0,
                               rad * math.sin(2.0 * math.pi * j / disk_segments)), up)
                     for j in range(disk_segments)])
    for j in range(disk_segments):
        j1 = (j + 1) % disk_segments
        d.triangle(centre, rows[0][j1], rows[0][j])
    for k in range(disk_rings - 1):
        a_row, b_row = rows[k], rows[k + 1]
        for j in range(disk_segments):
            j1 = (j + 1) % disk_segments
            d.triangle(a_row[j], a_row[j1], b_row[j1])
            d.triangle(a_row[j], b_row[j1], b_row[j])

    g.node("disk", mesh=g.mesh("disk", [(d, grey)]))
    g.node("sphere", mesh=g.mesh("sphere", [(s, grey)]))

    assert max(abs(a - b) for a, b in zip(quat_rotate(POINT_DOWN, (0.0, 0.0, -1.0)),
                                          (0.0, -1.0, 0.0))) < 1e-12
    sun = g.light({"name": "sun", "type": "directional", "color": [1.0, 1.0, 1.0],
                   "intensity": 0.9})
    g.node("sun", light=sun, rotation=POINT_DOWN)

    eye, target = (0.0, 45.0, 90.0), (0.0, 8.0, 0.0)
    cam = g.camera("oblique_camera", 0.75, 4.0 / 3.0, 0.5, 500.0)
    g.node("camera", camera=cam, translation=eye, rotation=look_at_quat(eye, target))
    return g.write("sphere_disk.gltf", "sphere_disk"), s.triangle_count + d.triangle_count


def textured_room(half=2.0, height=2.8) -> tuple[Path, int]:
    """A closed 4 x 4 x 2.8 m room (inward faces): checkerboard floor (KHR_texture_transform
    scale 4), striped walls, plain ceiling, a textured 0.8 m cube rotated 30 degrees on the
    floor, a 200 cd spot light and a 50 cd point light under the ceiling."""
    g = Gltf()
    sampler = g.repeat_sampler()
    checker = g.png_texture("checker", checker_png(), sampler)
    stripes = g.png_texture("stripes", stripes_png(), sampler)
    crate = g.png_texture("crate", crate_png(), sampler)
    floor_mat = g.material("floor_checker", (1.0, 1.0, 1.0), texture=checker,
                           texture_scale=(4.0, 4.0))
    wall_mat = g.material("wall_stripes", (1.0, 1.0, 1.0), texture=stripes)
    ceiling_mat = g.material("ceiling_plain", (0.8, 0.8, 0.8))
    cube_mat = g.material("cube_crate", (1.0, 1.0, 1.0), texture=crate)

    A, H = half, height
    tris = 0

    # Floor: UV (0..1) over the whole floor; the texture transform repeats it 4 x 4.
    floor = MeshData(textured=True)
    floor.quad(*axis_quad(1, 0.0, (-A, -A), (A, A), (0.0, 1.0, 0.0),
                          lambda p: ((p[0] + A) / (2 * A), (p[2] + A) / (2 * A))))
    # Walls: u = metres along the wall (one texture repeat per metre), v = 0 at the top.
    walls = MeshData(textured=True)

    def v_of(y):
        return (H - y) / H

    walls.quad(*axis_quad(2, -A, (-A, 0.0), (A, H), (0.0, 0.0, 1.0),
                          lambda p: (p[0] + A, v_of(p[1]))))       # back (z = -A)
    walls.quad(*axis_quad(2, A, (-A, 0.0), (A, H), (0.0, 0.0, -1.0),
                          lambda p: (A - p[0], v_of(p[1]))))       # front (z = +A)
    walls.quad(*axis_quad(0, -A, (0.0, -A), (H, A), (1.0, 0.0, 0.0),
                          lambda p: (A - p[2], v_of(p[1]))))       # left (x = -A)
    walls.quad(*axis_quad(0, A, (0.0, -A), (H, A), (-1.0, 0.0, 0.0),
                          lambda p: (p[2] + A, v_of(p[1]))))       # right (x = +A)
    ceiling = MeshData()
    ceiling.quad(*axis_quad(1, H, (-A, -A), (A, A), (0.0, -1.0, 0.0))[:2])
    room = g.mesh("room", [(floor, floor_mat), (walls, wall_mat), (ceiling, ceiling_mat)])
    g.node("room", mesh=room)
    tris += floor.triangle_count + walls.triangle_count + ceiling.triangle_count

    # Cube of side 0.8 centred on its node; bottom face omitted (it rests on the floor).
    e = 0.4
    cube = MeshData(textured=True)
    prism(cube, [(-e, e, -e), (e, e, -e), (e, e, e), (-e, e, e)], -e, uv_faces=True)
    yaw = math.radians(30.0)
    g.node("cube", mesh=g.mesh("cube", [(cube, cube_mat)]), translation=(0.7, e, -0.6),
           rotation=(0.0, math.sin(yaw / 2.0), 0.0, math.cos(yaw / 2.0)))
    tris += cube.triangle_count

    spot = g.light({"name": "spot", "type": "spot", "color": [1.0, 0.95, 0.85],
                    "intensity": 200.0,
                    "spot": {"innerConeAngle": 0.35, "outerConeAngle": 0.7}})
    g.node("spot_light", light=spot, translation=(0.4, H - 0.05, -0.3), rotation=POINT_DOWN)
    point = g.light({"name": "point", "type": "point", "color": [1.0, 1.0, 1.0],
                     "intensity": 50.0})
    g.node("point_light", light=point, translation=(-1.0, H - 0.3, 1.0))

    eye, target = (1.7, 1.6, 1.8), (-0.2, 0.5, -1.0)
    cam = g.camera("room_camera", 1.0, 4.0 / 3.0, 0.05, 50.0)
    g.node("camera", camera=cam, translation=eye, rotation=look_at_quat(eye, target))
    return g.write("textured_room.gltf", "textured_room"), tris


def main() -> None:
    for fn in (cornell_box, sphere_disk, textured_room):
        path, tris = fn()
        print(f"{path.name}: {tris} triangles, {path.stat().st_size} bytes")


if __name__ == "__main__":
    main()
