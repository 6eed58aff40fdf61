//! A serialisable summary of a loaded scene (for `gpurad info`, logs and tests).

use super::{LightKind, Projection, Scene, Unsupported};
use std::fmt;

#[derive(Debug, Clone, serde::Serialize)]
pub struct SceneInfo {
    /// The file the scene came from.
    pub file: String,
    pub scene_index: usize,
    /// Triangles drawn by the scene before degenerate ones were dropped (`stats.triangles_drawn`).
    pub triangles: u64,
    /// Zero-area triangles dropped.
    pub degenerate: u64,
    /// Triangles in the scene after dropping degenerate ones.
    pub triangles_kept: u64,
    pub materials: usize,
    pub emissive_materials: usize,
    pub double_sided_materials: usize,
    pub textures: usize,
    pub lights: usize,
    pub cameras: usize,
    pub bounds: Bounds,
    /// What the loader skipped, and why.
    pub unsupported: Vec<Unsupported>,
    pub light_list: Vec<LightInfo>,
    pub camera_list: Vec<CameraInfo>,
}

/// Axis-aligned world bounds of all triangle corners (zero for an empty scene).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Bounds {
    pub min: [f32; 3],
    pub max: [f32; 3],
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LightInfo {
    pub name: String,
    /// "directional", "point" or "spot".
    pub kind: String,
    pub intensity: f32,
    /// Linear RGB.
    pub color: [f32; 3],
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CameraInfo {
    pub name: String,
    /// "perspective" or "orthographic".
    #[serde(rename = "type")]
    pub kind: String,
}

impl SceneInfo {
    pub fn from_scene(scene: &Scene) -> SceneInfo {
        let (min, max) = scene.bounds();
        SceneInfo {
            file: scene.source.display().to_string(),
            scene_index: scene.stats.scene_index,
            triangles: scene.stats.triangles_drawn,
            degenerate: scene.stats.degenerate,
            triangles_kept: scene.triangle_count() as u64,
            materials: scene.materials.len(),
            // Emission is factor x texture, so a zero factor emits nothing whatever the texture.
            emissive_materials: scene
                .materials
                .iter()
                .filter(|m| m.emissive.max_element() > 0.0)
                .count(),
            double_sided_materials: scene.materials.iter().filter(|m| m.double_sided).count(),
            textures: scene.textures.len(),
            lights: scene.lights.len(),
            cameras: scene.cameras.len(),
            bounds: Bounds {
                min: min.to_array(),
                max: max.to_array(),
            },
            unsupported: scene.stats.unsupported.clone(),
            light_list: scene
                .lights
                .iter()
                .map(|l| LightInfo {
                    name: l.name.clone(),
                    kind: match l.kind {
                        LightKind::Directional => "directional",
                        LightKind::Point => "point",
                        LightKind::Spot { .. } => "spot",
                    }
                    .to_string(),
                    intensity: l.intensity,
                    color: l.color.to_array(),
                })
                .collect(),
            camera_list: scene
                .cameras
                .iter()
                .map(|c| CameraInfo {
                    name: c.name.clone(),
                    kind: match c.projection {
                        Projection::Perspective { .. } => "perspective",
                        Projection::Orthographic { .. } => "orthographic",
                    }
                    .to_string(),
                })
                .collect(),
        }
    }
}

impl fmt::Display for SceneInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "file:       {}", self.file)?;
        writeln!(f, "scene:      {}", self.scene_index)?;
        writeln!(
            f,
            "triangles:  {} drawn, {} kept, {} degenerate dropped",
            self.triangles, self.triangles_kept, self.degenerate
        )?;
        writeln!(
            f,
            "materials:  {} ({} emissive, {} double-sided)",
            self.materials, self.emissive_materials, self.double_sided_materials
        )?;
        writeln!(f, "textures:   {}", self.textures)?;
        let [x0, y0, z0] = self.bounds.min;
        let [x1, y1, z1] = self.bounds.max;
        writeln!(f, "bounds:     [{x0}, {y0}, {z0}] .. [{x1}, {y1}, {z1}]")?;
        writeln!(f, "lights:     {}", self.lights)?;
        for l in &self.light_list {
            let [r, g, b] = l.color;
            writeln!(
                f,
                "  - {} ({}), intensity {}, colour ({r}, {g}, {b})",
                l.name, l.kind, l.intensity
            )?;
        }
        writeln!(f, "cameras:    {}", self.cameras)?;
        for c in &self.camera_list {
            writeln!(f, "  - {} ({})", c.name, c.kind)?;
        }
        if self.unsupported.is_empty() {
            write!(f, "skipped:    nothing")
        } else {
            write!(f, "skipped:    {}", self.unsupported.len())?;
            for u in &self.unsupported {
                write!(f, "\n  - {}: {}", u.what, u.why)?;
            }
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Camera, Light, Material};
    use glam::{Mat4, Vec3};

    #[test]
    fn summary_counts_and_display() {
        let mut s = Scene {
            positions: vec![Vec3::ZERO, Vec3::X, Vec3::new(0.0, 2.0, -1.0)],
            materials: vec![
                Material {
                    emissive: Vec3::ONE,
                    double_sided: true,
                    ..Material::default()
                },
                Material::default(),
            ],
            ..Scene::default()
        };
        s.lights.push(Light {
            name: "sun".into(),
            kind: LightKind::Directional,
            color: Vec3::ONE,
            intensity: 3.0,
            range: None,
            position: Vec3::ZERO,
            direction: Vec3::NEG_Z,
        });
        s.cameras.push(Camera {
            name: "cam".into(),
            projection: Projection::Orthographic {
                xmag: 1.0,
                ymag: 1.0,
                znear: 0.1,
                zfar: 10.0,
            },
            world_from_camera: Mat4::IDENTITY,
        });
        s.stats.triangles_drawn = 2;
        s.stats.degenerate = 1;
        s.stats.unsupported.push(Unsupported {
            what: "KHR_materials_sheen".into(),
            why: "ignored".into(),
        });
        let info = SceneInfo::from_scene(&s);
        assert_eq!(
            (info.triangles, info.triangles_kept, info.degenerate),
            (2, 1, 1)
        );
        assert_eq!(
            (info.emissive_materials, info.double_sided_materials),
            (1, 1)
        );
        assert_eq!(
            info.bounds,
            Bounds {
                min: [0.0, 0.0, -1.0],
                max: [1.0, 2.0, 0.0]
            }
        );
        let text = info.to_string();
        assert!(
            text.contains("sun (directional)") && text.contains("cam (orthographic)"),
            "{text}"
        );
        assert!(text.contains("KHR_materials_sheen"), "{text}");
        let json = serde_json::to_value(&info).unwrap();
        assert_eq!(json["camera_list"][0]["type"], "orthographic");
        assert_eq!(json["light_list"][0]["kind"], "directional");
    }
}
