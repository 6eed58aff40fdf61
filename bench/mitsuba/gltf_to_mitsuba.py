#!/usr/bin/env python3
"""Convert a glTF 2.0 scene (as gpurad's scenes/generate.py writes them) into a Mitsuba 3
scene dict, with numpy only (no glTF library).

Usage as a library (render.py, time_to_rmse.py):
    import gltf_to_mitsuba as g2m
    mi = g2m.import_mitsuba()                 # sets the llvm_ad_rgb variant
    conv = g2m.convert("scene.gltf", width=256, height=256)
    scene = mi.load_dict(conv.scene_dict(spp=64, seed=0))

Usage on its own (prints what was converted and every convention applied):
    python3 gltf_to_mitsuba.py SCENE.gltf [--width W --height H --camera N]

What is converted, and how (see README.md, "Conventions"):
- Node hierarchy from the default scene's root nodes, local transform = `matrix` (column
  major) or T * R * S. Node transforms with a negative determinant reverse the winding
  (glTF 2.0 spec, 3.7.4), so the front face stays the one the normals point to.
- Triangle primitives (mode 4) with POSITION, NORMAL (optional; Mitsuba then uses face
  normals) and indices (optional). Other modes are skipped with a warning.
- Materials: Mitsuba `diffuse` with reflectance = baseColorFactor RGB. Textured materials
  (baseColorTexture / emissiveTexture) are refused: textures are out of scope.
  Mitsuba 3's `diffuse` is ONE-sided (it is black seen from the back; checked by rendering),
  which is what gpurad does for a single-sided material (the back of a single-sided
  surface is black and occludes). A doubleSided material is wrapped in `twosided`.
- Emission: emissiveFactor x KHR_materials_emissive_strength is emitted RADIANCE L_e
  (gpurad method.md section 1: E = pi L_e), i.e. Mitsuba `area` emitter radiance = L_e.
  Mitsuba's area emitter emits on the front face only (like gpurad's single-sided emitter).
  For a doubleSided emissive material a second, flipped copy of the mesh (reversed winding,
  negated normals) is added with its own area emitter, displaced by a tiny distance
  (1e-5 x scene diagonal) towards the back so the two copies are never coincident (a ray
  hits the copy facing it first). Both copies carry a one-sided diffuse BSDF: together they
  reflect and emit on both faces.
- KHR_lights_punctual: directional -> `directional` with irradiance = intensity x color,
  point -> `point` with intensity = intensity x color (W/sr treated as the unit of cd),
  spot -> `spot` with intensity = intensity x color, cutoff_angle = outerConeAngle,
  beam_width = innerConeAngle (degrees). Light direction = the node's local -Z.
  Caveats, warned about when they occur: Mitsuba has no `range` (ignored), and Mitsuba's
  spot falloff is linear in angle between beam_width and cutoff_angle, whereas gpurad
  (and the glTF recommendation) uses t^2 with t linear in cos(angle).
- Camera: the scene's first camera node in traversal order (or --camera N: the Nth camera
  node), perspective with Mitsuba fov = yfov in degrees, fov_axis 'y', aspect from the
  requested image size (as gpurad). glTF cameras look along -Z with +X right and +Y up;
  Mitsuba's perspective sensor looks along local +Z with local +X to the LEFT of the image,
  so to_world = (glTF camera world matrix, scale removed) x diag(-1, 1, -1): X and Z
  flipped (a 180 degree turn about the local Y axis, no mirroring). No near/far clipping
  (gpurad has none): near_clip is tiny and far_clip far beyond the scene.
- Integrator: `path` with max_depth -1 (unbounded; gpurad solves all bounces) and Russian
  roulette from depth 5 (Mitsuba's default rr_depth), so the estimate is unbiased.
- Film: `hdrfilm`, pixel_format rgb, float32, box reconstruction filter (gpurad averages
  jittered samples uniformly in the pixel). Sampler: `independent` unless told otherwise.
"""

from __future__ import annotations

import argparse
import base64
import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

LLVM19_CANDIDATES = (
    "/usr/lib/x86_64-linux-gnu/libLLVM-19.so",
    "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1",
    "/usr/lib/x86_64-linux-gnu/libLLVM-19.so.1",
)


def import_mitsuba(variant: str = "llvm_ad_rgb"):
    """Import Mitsuba with the LLVM variant. Dr.Jit needs libLLVM 19 (Debian's libllvm19);
    point DRJIT_LIBLLVM_PATH at it unless the caller already set it (libLLVM 14/15, also
    installed here, abort on `fminimum`)."""
    if "DRJIT_LIBLLVM_PATH" not in os.environ:
        for c in LLVM19_CANDIDATES:
            if os.path.exists(c):
                os.environ["DRJIT_LIBLLVM_PATH"] = c
                break
    import mitsuba as mi

    mi.set_variant(variant)
    return mi


class GltfError(Exception):
    pass


COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32,
          5126: np.float32}


# ----------------------------------------------------------------------------- math

def quat_to_mat3(q) -> np.ndarray:
    x, y, z, w = (float(c) for c in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n == 0.0:
        return np.eye(3)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def node_local_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.array(node["matrix"], dtype=np.float64).reshape(4, 4).T  # column major
    m = np.eye(4)
    t = node.get("translation", [0.0, 0.0, 0.0])
    r = node.get("rotation", [0.0, 0.0, 0.0, 1.0])
    s = node.get("scale", [1.0, 1.0, 1.0])
    m[:3, :3] = quat_to_mat3(r) @ np.diag(np.asarray(s, dtype=np.float64))
    m[:3, 3] = t
    return m


def normalize_rows(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.where(n > 0.0, n, 1.0)


# ----------------------------------------------------------------------------- glTF reading

class Gltf:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        if self.path.suffix.lower() == ".glb":
            raise GltfError(f"{path}: binary .glb is not supported (use .gltf with data URIs)")
        with open(self.path, "r", encoding="utf-8") as f:
            self.doc = json.load(f)
        self._buffers: dict[int, bytes] = {}

    def buffer(self, i: int) -> bytes:
        if i not in self._buffers:
            b = self.doc["buffers"][i]
            uri = b.get("uri")
            if uri is None:
                raise GltfError(f"buffers[{i}] has no uri (GLB BIN chunk not supported)")
            if uri.startswith("data:"):
                head, _, data = uri.partition(",")
                if not head.endswith(";base64"):
                    raise GltfError(f"buffers[{i}]: only base64 data URIs are supported")
                raw = base64.b64decode(data)
            else:
                raw = (self.path.parent / uri).read_bytes()
            if len(raw) < b["byteLength"]:
                raise GltfError(f"buffers[{i}]: {len(raw)} bytes, byteLength {b['byteLength']}")
            self._buffers[i] = raw
        return self._buffers[i]

    def accessor(self, i: int) -> np.ndarray:
        """Accessor i as an array of shape (count, components) (float64 or int64)."""
        a = self.doc["accessors"][i]
        if "sparse" in a:
            raise GltfError(f"accessors[{i}]: sparse accessors are not supported")
        ncomp = COMPONENTS[a["type"]]
        dtype = np.dtype(DTYPES[a["componentType"]]).newbyteorder("<")
        count = a["count"]
        if "bufferView" not in a:
            out = np.zeros((count, ncomp), dtype=dtype)
        else:
            bv = self.doc["bufferViews"][a["bufferView"]]
            buf = self.buffer(bv["buffer"])
            start = bv.get("byteOffset", 0) + a.get("byteOffset", 0)
            elem = dtype.itemsize * ncomp
            stride = bv.get("byteStride", elem)
            if count == 0:
                out = np.zeros((0, ncomp), dtype=dtype)
            else:
                need = start + stride * (count - 1) + elem
                if need > bv.get("byteOffset", 0) + bv["byteLength"] or need > len(buf):
                    raise GltfError(f"accessors[{i}] runs past its buffer view")
                rows = np.frombuffer(buf, dtype=np.uint8, count=stride * (count - 1) + elem,
                                     offset=start)
                if stride == elem:
                    out = rows.view(dtype).reshape(count, ncomp)
                else:
                    idx = (np.arange(count)[:, None] * stride + np.arange(elem)[None, :])
                    out = rows[idx].copy().view(dtype).reshape(count, ncomp)
        if a.get("normalized", False) and dtype.kind in "iu":
            info = np.iinfo(dtype)
            return np.maximum(out.astype(np.float64) / info.max, -1.0)
        return out.astype(np.float64 if dtype.kind == "f" else np.int64)


# ----------------------------------------------------------------------------- conversion

@dataclass
class MeshPart:
    name: str
    positions: np.ndarray      # (n, 3) float64, world space
    normals: np.ndarray | None  # (n, 3) unit, world space, or None (face normals)
    faces: np.ndarray          # (m, 3) int, counter-clockwise seen from the front
    material: int | None


@dataclass
class Conversion:
    source: Path
    width: int
    height: int
    parts: list[MeshPart]
    materials: list[dict]
    lights: list[dict]           # Mitsuba emitter dicts (punctual)
    sensor: dict                  # Mitsuba sensor dict less film/sampler
    camera_desc: str
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    integrator: dict = field(default_factory=lambda: {
        "type": "path", "max_depth": -1, "rr_depth": 5, "hide_emitters": False})

    def scene_dict(self, spp: int, seed: int = 0, sampler: str = "independent") -> dict:
        """A dict for mi.load_dict. Builds fresh Mitsuba mesh objects each call."""
        import mitsuba as mi

        bsdfs = [material_bsdf(m) for m in self.materials]
        default_bsdf = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [1.0, 1.0, 1.0]}}
        d: dict = {"type": "scene", "integrator": dict(self.integrator)}
        sensor = dict(self.sensor)
        sensor["film"] = {
            "type": "hdrfilm", "width": self.width, "height": self.height,
            "pixel_format": "rgb", "component_format": "float32",
            "rfilter": {"type": "box"},
        }
        sensor["sampler"] = {"type": sampler, "sample_count": int(spp), "seed": int(seed)}
        d["sensor"] = sensor
        diag = self.scene_diagonal()
        k = 0
        for part in self.parts:
            mat = self.materials[part.material] if part.material is not None else None
            bsdf = bsdfs[part.material] if part.material is not None else default_bsdf
            radiance = mat["emission"] if mat is not None else None
            emissive = radiance is not None and max(radiance) > 0.0
            double = mat is not None and mat["double_sided"]
            if emissive and double:
                # Front copy and a flipped copy just behind it, each one-sided + emitter.
                one_sided = material_bsdf(dict(mat, double_sided=False))
                d[f"shape_{k:04d}"] = make_mesh(mi, part.name, part.positions, part.normals,
                                                part.faces, one_sided, radiance)
                k += 1
                nrm = part.normals if part.normals is not None else vertex_normals(
                    part.positions, part.faces)
                back_pos = part.positions - nrm * (1e-5 * diag)
                back_nrm = -part.normals if part.normals is not None else None
                d[f"shape_{k:04d}"] = make_mesh(mi, part.name + "__back", back_pos, back_nrm,
                                                part.faces[:, ::-1], one_sided, radiance)
                k += 1
            else:
                d[f"shape_{k:04d}"] = make_mesh(mi, part.name, part.positions, part.normals,
                                                part.faces, bsdf,
                                                radiance if emissive else None)
                k += 1
        for i, light in enumerate(self.lights):
            d[f"light_{i:03d}"] = light
        return d

    def scene_diagonal(self) -> float:
        if not self.parts:
            return 1.0
        p = np.concatenate([q.positions for q in self.parts])
        return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0))) or 1.0

    def summary(self) -> str:
        tris = sum(len(p.faces) for p in self.parts)
        lines = [f"{self.source}: {len(self.parts)} triangle primitives, {tris} triangles, "
                 f"{len(self.materials)} materials, {len(self.lights)} punctual lights",
                 f"camera: {self.camera_desc}", f"image: {self.width} x {self.height}",
                 f"integrator: {self.integrator}"]
        lines += ["note: " + n for n in self.notes]
        lines += ["WARNING: " + w for w in self.warnings]
        return "\n".join(lines)


def rgb(v) -> dict:
    return {"type": "rgb", "value": [float(c) for c in v]}


def material_bsdf(mat: dict) -> dict:
    b = {"type": "diffuse", "reflectance": rgb(mat["albedo"])}
    if mat["double_sided"]:
        return {"type": "twosided", "material": b}
    return b


def vertex_normals(pos: np.ndarray, faces: np.ndarray) -> np.ndarray:
    fn = np.cross(pos[faces[:, 1]] - pos[faces[:, 0]], pos[faces[:, 2]] - pos[faces[:, 0]])
    vn = np.zeros_like(pos)
    for c in range(3):
        np.add.at(vn, faces[:, c], fn)
    return normalize_rows(vn)


def make_mesh(mi, name, positions, normals, faces, bsdf: dict, radiance):
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    if radiance is not None:
        props["emitter"] = mi.load_dict({"type": "area", "radiance": rgb(radiance)})
    mesh = mi.Mesh(name, len(positions), len(faces), props=props,
                   has_vertex_normals=normals is not None)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(np.ascontiguousarray(positions, np.float32).ravel())
    params["faces"] = mi.UInt32(np.ascontiguousarray(faces, np.uint32).ravel())
    if normals is not None:
        params["vertex_normals"] = mi.Float(np.ascontiguousarray(normals, np.float32).ravel())
    params.update()
    return mesh


def look_at_dir(mi, origin, direction):
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    up = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    o = np.asarray(origin, dtype=np.float64)
    return mi.ScalarTransform4f().look_at(origin=o.tolist(), target=(o + d).tolist(),
                                          up=up.tolist())


def convert(path: str | Path, width: int, height: int, camera: int = 0,
            allow_no_camera: bool = False) -> Conversion:
    import mitsuba as mi

    g = Gltf(path)
    doc = g.doc
    notes: list[str] = []
    warnings: list[str] = []

    # Materials.
    materials = []
    for i, m in enumerate(doc.get("materials", [])):
        pbr = m.get("pbrMetallicRoughness", {})
        name = m.get("name", f"materials[{i}]")
        for key, where in (("baseColorTexture", pbr), ("emissiveTexture", m)):
            if key in where:
                raise GltfError(
                    f"material {i} ({name!r}) uses {key}: textured materials are out of "
                    f"scope for this Mitsuba reference (only baseColorFactor / emissiveFactor "
                    f"are converted). Refusing rather than rendering a different scene.")
        base = pbr.get("baseColorFactor", [1.0, 1.0, 1.0, 1.0])[:3]
        if pbr.get("metallicFactor", 1.0) != 0.0 or pbr.get("roughnessFactor", 1.0) != 1.0:
            warnings.append(f"material {name!r}: metallic/roughness ignored, rendered diffuse")
        if max(base) >= 1.0:
            warnings.append(f"material {name!r}: albedo {base} >= 1 (gpurad clamps below 1; "
                            f"rendered as given here)")
        emis = np.asarray(m.get("emissiveFactor", [0.0, 0.0, 0.0]), dtype=np.float64)
        strength = m.get("extensions", {}).get("KHR_materials_emissive_strength", {}).get(
            "emissiveStrength", 1.0)
        emis = emis * float(strength)
        materials.append({"name": name, "albedo": [float(c) for c in base],
                          "emission": [float(c) for c in emis] if emis.max() > 0 else None,
                          "double_sided": bool(m.get("doubleSided", False))})
        if emis.max() > 0:
            sided = ("double-sided: emitter on both faces (flipped copy added)"
                     if m.get("doubleSided", False) else "single-sided: front face only")
            notes.append(f"material {name!r}: area emitter radiance L_e = {[float(c) for c in emis]} "
                         f"({sided})")
        elif m.get("doubleSided", False):
            notes.append(f"material {name!r}: double-sided -> twosided(diffuse)")

    # Node traversal.
    scenes = doc.get("scenes", [])
    if scenes:
        roots = scenes[doc.get("scene", 0)].get("nodes", [])
    else:
        children = {c for n in doc.get("nodes", []) for c in n.get("children", [])}
        roots = [i for i in range(len(doc.get("nodes", []))) if i not in children]
    world_of: list[tuple[int, np.ndarray]] = []
    stack = [(r, np.eye(4)) for r in reversed(roots)]
    seen = set()
    while stack:
        ni, parent = stack.pop()
        if ni in seen:
            raise GltfError(f"nodes[{ni}] appears twice in the hierarchy")
        seen.add(ni)
        node = doc["nodes"][ni]
        world = parent @ node_local_matrix(node)
        world_of.append((ni, world))
        for c in reversed(node.get("children", [])):
            stack.append((c, world))

    parts: list[MeshPart] = []
    lights: list[dict] = []
    cameras: list[tuple[int, np.ndarray]] = []
    gl_lights = doc.get("extensions", {}).get("KHR_lights_punctual", {}).get("lights", [])
    for ni, world in world_of:
        node = doc["nodes"][ni]
        nname = node.get("name", f"nodes[{ni}]")
        if "camera" in node:
            cameras.append((ni, world))
        if "mesh" in node:
            lin = world[:3, :3]
            det = np.linalg.det(lin)
            normal_m = np.linalg.inv(lin).T
            for pi_, prim in enumerate(doc["meshes"][node["mesh"]]["primitives"]):
                mode = prim.get("mode", 4)
                if mode != 4:
                    warnings.append(f"{nname} primitive {pi_}: mode {mode} is not TRIANGLES; "
                                    f"skipped")
                    continue
                attrs = prim["attributes"]
                pos = g.accessor(attrs["POSITION"])[:, :3]
                pos_w = pos @ lin.T + world[:3, 3]
                nrm_w = None
                if "NORMAL" in attrs:
                    nrm_w = normalize_rows(g.accessor(attrs["NORMAL"])[:, :3] @ normal_m.T)
                if "indices" in prim:
                    idx = g.accessor(prim["indices"])[:, 0]
                else:
                    idx = np.arange(len(pos))
                if len(idx) % 3:
                    raise GltfError(f"{nname} primitive {pi_}: index count not a multiple of 3")
                faces = idx.reshape(-1, 3)
                if det < 0.0:
                    faces = faces[:, ::-1]
                mat = prim.get("material")
                if mat is None:
                    warnings.append(f"{nname} primitive {pi_}: no material, glTF default "
                                    f"(white 1.0, single-sided)")
                parts.append(MeshPart(f"{nname}_{pi_}", pos_w, nrm_w, faces, mat))
        li = node.get("extensions", {}).get("KHR_lights_punctual", {}).get("light")
        if li is not None:
            L = gl_lights[li]
            color = np.asarray(L.get("color", [1.0, 1.0, 1.0]), dtype=np.float64)
            value = color * float(L.get("intensity", 1.0))
            origin = world[:3, 3]
            direction = world[:3, :3] @ np.array([0.0, 0.0, -1.0])
            kind = L["type"]
            lname = L.get("name", f"lights[{li}]")
            if "range" in L and kind != "directional":
                warnings.append(f"light {lname!r}: range {L['range']} ignored (Mitsuba has none)")
            if kind == "directional":
                lights.append({"type": "directional", "irradiance": rgb(value),
                               "direction": (direction / np.linalg.norm(direction)).tolist()})
                notes.append(f"light {lname!r}: directional, irradiance {value.tolist()}, "
                             f"direction {np.round(direction / np.linalg.norm(direction), 6).tolist()}")
            elif kind == "point":
                lights.append({"type": "point", "intensity": rgb(value),
                               "position": origin.tolist()})
                notes.append(f"light {lname!r}: point, intensity {value.tolist()} at "
                             f"{origin.tolist()}")
            elif kind == "spot":
                spot = L.get("spot", {})
                inner = float(spot.get("innerConeAngle", 0.0))
                outer = float(spot.get("outerConeAngle", math.pi / 4))
                lights.append({"type": "spot", "intensity": rgb(value),
                               "cutoff_angle": math.degrees(outer),
                               "beam_width": math.degrees(inner),
                               "to_world": look_at_dir(mi, origin, direction)})
                warnings.append(f"light {lname!r}: spot falloff differs: Mitsuba is linear in "
                                f"angle between beam_width and cutoff, gpurad uses t^2 with t "
                                f"linear in cos(angle)")
            else:
                warnings.append(f"light {lname!r}: type {kind!r} unsupported; skipped")

    # Camera.
    if not cameras:
        if not allow_no_camera:
            raise GltfError(f"{path}: no camera node")
        sensor = {"type": "perspective", "fov": 45.0, "fov_axis": "y"}
        camera_desc = "none in file (Mitsuba default)"
    else:
        if camera >= len(cameras):
            raise GltfError(f"--camera {camera}: the scene has {len(cameras)} camera node(s)")
        ni, world = cameras[camera]
        cam = doc["cameras"][doc["nodes"][ni]["camera"]]
        if cam.get("type") != "perspective":
            raise GltfError(f"camera {camera} is {cam.get('type')!r}: only perspective is "
                            f"supported")
        yfov = float(cam["perspective"]["yfov"])
        rot = world[:3, :3] / np.linalg.norm(world[:3, :3], axis=0, keepdims=True)
        m = np.eye(4)
        m[:3, :3] = rot @ np.diag([-1.0, 1.0, -1.0])   # glTF -> Mitsuba: flip X and Z
        m[:3, 3] = world[:3, 3]
        diag = 1.0
        if parts:
            p = np.concatenate([q.positions for q in parts])
            far = float(np.linalg.norm(p - world[:3, 3], axis=1).max())
            diag = max(far, 1e-6)
        sensor = {"type": "perspective", "fov": math.degrees(yfov), "fov_axis": "y",
                  "near_clip": 1e-6 * diag, "far_clip": 10.0 * diag,
                  "to_world": mi.ScalarTransform4f(m.tolist())}
        fwd = -rot[:, 2]
        camera_desc = (f"camera node {ni} ({doc['nodes'][ni].get('name', '')!r}), eye "
                       f"{np.round(world[:3, 3], 6).tolist()}, forward "
                       f"{np.round(fwd, 6).tolist()}, yfov {yfov:.6f} rad "
                       f"({math.degrees(yfov):.4f} deg, fov_axis y), aspect {width}/{height}"
                       f" (file says {cam['perspective'].get('aspectRatio')}); to_world = "
                       f"glTF world x diag(-1,1,-1)")
    if not lights and not any(m["emission"] for m in materials):
        warnings.append("no light source: the image will be black")
    return Conversion(Path(path), width, height, parts, materials, lights, sensor,
                      camera_desc, notes, warnings)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scene")
    ap.add_argument("--width", type=int, default=256)
    ap.add_argument("--height", type=int, default=256)
    ap.add_argument("--camera", type=int, default=0)
    args = ap.parse_args(argv)
    mi = import_mitsuba()
    try:
        conv = convert(args.scene, args.width, args.height, args.camera)
    except GltfError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(conv.summary())
    mi.load_dict(conv.scene_dict(spp=1))
    print("mi.load_dict: OK")
    return 0


if __name__ == "__main__":
    sys.exit(main())
