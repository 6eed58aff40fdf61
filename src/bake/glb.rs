//! A binary glTF 2.0 file (GLB) written from scratch: a JSON chunk (serde_json) and one
//! binary chunk. One node holds one mesh with a primitive per material and face; every
//! attribute and index list has its own buffer view, 4-byte aligned.

use crate::scene::{Camera, Projection};
use crate::{Error, Result};
use serde_json::{Value, json};

/// One mesh primitive: an indexed triangle list.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Primitive {
    pub positions: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
    /// COLOR_0: linear display colour in [0, 1].
    pub colors: Vec<[f32; 3]>,
    /// `_RADIANCE`: linear outgoing radiance.
    pub radiance: Vec<[f32; 3]>,
    pub indices: Vec<u32>,
    /// Index into the materials.
    pub material: usize,
}

/// An unlit material (KHR_materials_unlit) that shows COLOR_0.
#[derive(Debug, Clone, PartialEq)]
pub struct UnlitMaterial {
    pub name: String,
}

const GLTF_FLOAT: u32 = 5126;
const GLTF_UNSIGNED_INT: u32 = 5125;
const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;

struct Writer {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Writer {
    /// Append `bytes` as a buffer view and an accessor over it; returns the accessor index.
    fn accessor(
        &mut self,
        bytes: &[u8],
        target: u32,
        component: u32,
        kind: &str,
        count: usize,
        bounds: Option<(Value, Value)>,
    ) -> usize {
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        self.views.push(json!({
            "buffer": 0,
            "byteOffset": offset,
            "byteLength": bytes.len(),
            "target": target,
        }));
        let mut a = json!({
            "bufferView": self.views.len() - 1,
            "componentType": component,
            "count": count,
            "type": kind,
        });
        if let Some((min, max)) = bounds {
            a["min"] = min;
            a["max"] = max;
        }
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    fn vec3(&mut self, v: &[[f32; 3]], bounds: bool) -> usize {
        let b = bounds.then(|| {
            let mut lo = [f32::INFINITY; 3];
            let mut hi = [f32::NEG_INFINITY; 3];
            for p in v {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
            (json!(lo), json!(hi))
        });
        self.accessor(
            bytemuck::cast_slice(v),
            ARRAY_BUFFER,
            GLTF_FLOAT,
            "VEC3",
            v.len(),
            b,
        )
    }
}

fn camera_json(c: &Camera) -> Value {
    let mut v = match c.projection {
        Projection::Perspective {
            yfov,
            aspect_ratio,
            znear,
            zfar,
        } => {
            let mut p = json!({ "yfov": yfov, "znear": znear });
            if let Some(a) = aspect_ratio.filter(|a| a.is_finite() && *a > 0.0) {
                p["aspectRatio"] = json!(a);
            }
            if let Some(f) = zfar.filter(|f| f.is_finite() && *f > znear) {
                p["zfar"] = json!(f);
            }
            json!({ "type": "perspective", "perspective": p })
        }
        Projection::Orthographic {
            xmag,
            ymag,
            znear,
            zfar,
        } => json!({
            "type": "orthographic",
            "orthographic": { "xmag": xmag, "ymag": ymag, "znear": znear, "zfar": zfar },
        }),
    };
    if !c.name.is_empty() {
        v["name"] = json!(c.name);
    }
    v
}

/// The GLB bytes: `primitives` in one mesh on one node at the origin, `cameras` on nodes
/// of their own (their world transforms as rotation and translation), `extras` under
/// `asset.extras`.
pub fn encode(
    primitives: &[Primitive],
    materials: &[UnlitMaterial],
    cameras: &[Camera],
    extras: Value,
) -> Result<Vec<u8>> {
    let mut w = Writer {
        bin: Vec::new(),
        views: Vec::new(),
        accessors: Vec::new(),
    };
    let mut prims = Vec::new();
    for p in primitives {
        let n = p.positions.len();
        if p.normals.len() != n || p.colors.len() != n || p.radiance.len() != n {
            return Err(Error::Gpu(
                "bake: a primitive's attributes differ in length".into(),
            ));
        }
        let pos = w.vec3(&p.positions, true);
        let nrm = w.vec3(&p.normals, false);
        let col = w.vec3(&p.colors, false);
        let rad = w.vec3(&p.radiance, false);
        let idx = w.accessor(
            bytemuck::cast_slice(&p.indices),
            ELEMENT_ARRAY_BUFFER,
            GLTF_UNSIGNED_INT,
            "SCALAR",
            p.indices.len(),
            None,
        );
        prims.push(json!({
            "attributes": { "POSITION": pos, "NORMAL": nrm, "COLOR_0": col, "_RADIANCE": rad },
            "indices": idx,
            "material": p.material,
            "mode": 4,
        }));
    }
    let mats: Vec<Value> = materials
        .iter()
        .map(|m| {
            json!({
                "name": m.name,
                "pbrMetallicRoughness": {
                    "baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                    "metallicFactor": 0.0,
                    "roughnessFactor": 1.0,
                },
                "extensions": { "KHR_materials_unlit": {} },
            })
        })
        .collect();
    let mut nodes = vec![json!({ "name": "baked", "mesh": 0 })];
    let mut cams = Vec::new();
    for c in cameras {
        let (_, r, t) = c.world_from_camera.to_scale_rotation_translation();
        let r = r.normalize();
        if !r.is_finite() || !t.is_finite() {
            log::warn!(
                "camera {:?} has no valid transform: left out of the bake",
                c.name
            );
            continue;
        }
        cams.push(camera_json(c));
        let mut node = json!({
            "camera": cams.len() - 1,
            "rotation": r.to_array(),
            "translation": t.to_array(),
        });
        if !c.name.is_empty() {
            node["name"] = json!(c.name);
        }
        nodes.push(node);
    }
    let mut doc = json!({
        "asset": { "version": "2.0", "generator": "gpurad bake", "extras": extras },
        "extensionsUsed": ["KHR_materials_unlit"],
        "scene": 0,
        "scenes": [{ "nodes": (0..nodes.len()).collect::<Vec<_>>() }],
        "nodes": nodes,
        "meshes": [{ "name": "baked", "primitives": prims }],
        "materials": mats,
        "accessors": w.accessors,
        "bufferViews": w.views,
        "buffers": [{ "byteLength": w.bin.len() }],
    });
    if !cams.is_empty() {
        doc["cameras"] = json!(cams);
    }
    let mut text = serde_json::to_vec(&doc)
        .map_err(|e| Error::Gpu(format!("bake: JSON encoding failed: {e}")))?;
    while !text.len().is_multiple_of(4) {
        text.push(b' ');
    }
    let total = 12 + 8 + text.len() as u64 + 8 + w.bin.len() as u64;
    if total > u32::MAX as u64 {
        return Err(Error::Limits(format!(
            "bake: the GLB would be {total} bytes, over the format's 4 GiB (lower --max-vertices)"
        )));
    }
    let mut out = Vec::with_capacity(total as usize);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(text.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&text);
    out.extend_from_slice(&(w.bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&w.bin);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_triangle_reads_back_with_the_gltf_crate() {
        let p = Primitive {
            positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            normals: vec![[0.0, 0.0, 1.0]; 3],
            colors: vec![[0.5, 0.25, 1.0]; 3],
            radiance: vec![[2.0, 1.0, 4.0]; 3],
            indices: vec![0, 1, 2],
            material: 0,
        };
        let bytes = encode(&[p], &[UnlitMaterial { name: "m".into() }], &[], json!({})).unwrap();
        assert!(bytes.len().is_multiple_of(4));
        let g = gltf::Gltf::from_slice(&bytes).unwrap();
        let blob = g.blob.as_deref().unwrap();
        let mesh = g.meshes().next().unwrap();
        let prim = mesh.primitives().next().unwrap();
        let r = prim.reader(|_| Some(blob));
        let pos: Vec<[f32; 3]> = r.read_positions().unwrap().collect();
        assert_eq!(pos[1], [1.0, 0.0, 0.0]);
        let col: Vec<[f32; 4]> = r.read_colors(0).unwrap().into_rgba_f32().collect();
        assert_eq!(col[2], [0.5, 0.25, 1.0, 1.0]);
        let idx: Vec<u32> = r.read_indices().unwrap().into_u32().collect();
        assert_eq!(idx, [0, 1, 2]);
        assert!(prim.attributes().any(|(s, _)| s.to_string() == "_RADIANCE"));
    }
}
