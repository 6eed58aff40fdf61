//! The scene as gpurad sees it: world-space triangles with per-corner attributes, materials,
//! decoded textures, punctual lights and cameras, flattened from a glTF 2.0 file.
//!
//! `load` (in `gltf_load.rs`) owns everything about the file format; the rest of gpurad only
//! sees the types in this module. Everything here is CPU data: the GPU stages upload it.

mod accessor;
pub mod environment;
mod gltf_load;
mod info;
mod texture;

pub use environment::{Environment, EnvironmentMap};
pub use gltf_load::{LoadOptions, load, load_from_bytes};
pub use info::SceneInfo;

use glam::{Mat4, Vec2, Vec3, Vec4};
use std::path::PathBuf;

/// Highest albedo (base colour factor component) the loader passes on. Radiosity needs every
/// albedo below 1: at 1 a closed scene reflects all light forever and the Jacobi iteration
/// diverges instead of converging, so a factor at or above this (the glTF default of 1
/// included) is capped here, with a warning naming the material when the file states it.
pub const MAX_ALBEDO: f32 = 0.99;

/// A loaded, flattened scene. All triangle arrays are per corner (3 entries per triangle),
/// in world space, with winding already made counter-clockwise as seen from the front face
/// (so negative-scale instances keep outward normals).
#[derive(Debug, Clone, Default)]
pub struct Scene {
    /// The file this scene came from.
    pub source: PathBuf,
    /// World-space corner positions, 3 per triangle. Degenerate (zero-area) triangles are
    /// already dropped and counted in `stats.degenerate`.
    pub positions: Vec<Vec3>,
    /// World-space unit shading normals, 3 per triangle (flat normals where the file has none).
    pub normals: Vec<Vec3>,
    /// Texture coordinates for the base-colour texture, 3 per triangle (the set the material
    /// names; zero where the primitive has none).
    pub uv_base: Vec<Vec2>,
    /// Texture coordinates for the emissive texture, 3 per triangle.
    pub uv_emissive: Vec<Vec2>,
    /// Linear vertex colour COLOR_0 (RGBA), 3 per triangle; (1,1,1,1) where absent.
    pub colors: Vec<Vec4>,
    /// Material index per triangle, into `materials`.
    pub material_ids: Vec<u32>,
    /// Materials; the glTF default material is appended when a primitive has none.
    pub materials: Vec<Material>,
    /// Decoded textures (RGBA8, sRGB-encoded as glTF stores colour textures).
    pub textures: Vec<Texture>,
    pub lights: Vec<Light>,
    pub cameras: Vec<Camera>,
    pub stats: LoadStats,
    /// Light from outside the scene (`--environment`; glTF has none, so the loader leaves
    /// it None). Shared, since relighting clones the scene per light group.
    pub environment: Option<std::sync::Arc<Environment>>,
}

impl Scene {
    pub fn triangle_count(&self) -> usize {
        self.positions.len() / 3
    }

    /// Axis-aligned bounds of all triangle corners: (min, max). Both are zero for an empty scene.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        if self.positions.is_empty() {
            return (Vec3::ZERO, Vec3::ZERO);
        }
        self.positions
            .iter()
            .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(*p), hi.max(*p))
            })
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Material {
    pub name: String,
    /// Linear baseColorFactor (RGBA): RGB in [0, MAX_ALBEDO], alpha in [0, 1].
    pub base_color: Vec4,
    pub base_color_texture: Option<TextureRef>,
    /// Linear emitted radiance factor: emissiveFactor x KHR_materials_emissive_strength,
    /// finite and not negative.
    pub emissive: Vec3,
    pub emissive_texture: Option<TextureRef>,
    pub double_sided: bool,
    /// glTF `alphaMode`: how the alpha (baseColorFactor x base-colour texture x vertex
    /// colour) shapes the surface for rays, sites and light samples
    /// (wgsl/shared/material.wgsl `alpha_coverage`).
    pub alpha_mode: AlphaMode,
    /// KHR_materials_transmission, thin-walled (None: no transmission).
    pub transmission: Option<Transmission>,
}

/// KHR_materials_transmission as gpurad draws it: the transmitted share of light passes the
/// surface straight through (thin-walled: no refraction, as without KHR_materials_volume),
/// untinted, and the rest meets the surface and reflects diffusely. So the share is one
/// minus the surface's coverage, as alpha under BLEND (`AlphaMode::Blend`), and both
/// multiply: a ray meets a point with probability alpha x (1 - transmission). What the
/// extension's specular transmission tints by the base colour passes here white.
#[derive(Debug, Clone, PartialEq)]
pub struct Transmission {
    /// transmissionFactor, in [0, 1].
    pub factor: f32,
    /// transmissionTexture (its R channel, linear, multiplies the factor).
    pub texture: Option<TextureRef>,
    /// Which of the scene's two UV sets the texture reads.
    pub uv: UvSet,
}

/// The scene's per-corner UV sets (`Scene::uv_base`, `Scene::uv_emissive`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum UvSet {
    #[default]
    Base,
    Emissive,
}

impl Material {
    /// Whether some point of the surface may be passed by a ray (alpha MASK or BLEND, or
    /// transmission): only then do traversals read materials.
    pub fn partly_covers(&self) -> bool {
        self.alpha_mode.tests_alpha() || self.transmission.is_some()
    }
}

/// glTF 2.0 `alphaMode` (3.9.4 "Alpha Coverage"), as gpurad's rays see it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum AlphaMode {
    /// Alpha is ignored: the surface is everywhere.
    #[default]
    Opaque,
    /// The surface is there only where alpha is at least `cutoff` (glTF's alphaCutoff,
    /// finite and not negative); rays, sites and light samples pass through the rest.
    Mask { cutoff: f32 },
    /// Alpha is the surface's coverage: each ray meets a point with probability alpha and
    /// passes it otherwise (stochastic transparency, Enderton et al., "Stochastic
    /// Transparency", I3D 2010), which averages to glTF's "over" blending of the surface
    /// on what lies behind it. Light falling on it is reflected with that probability and
    /// passes straight through otherwise (no refraction, no tint); sites sample every
    /// point of alpha > 0.
    Blend,
}

impl AlphaMode {
    /// Whether alpha shapes the surface (MASK or BLEND): only then do traversals read it.
    pub fn tests_alpha(self) -> bool {
        self != AlphaMode::Opaque
    }
}

impl Default for Material {
    /// The glTF 2.0 default material: white, not emissive, single-sided; "white" is an albedo
    /// of MAX_ALBEDO, not 1, for the reason given there.
    fn default() -> Self {
        Material {
            name: "default".into(),
            base_color: Vec4::new(MAX_ALBEDO, MAX_ALBEDO, MAX_ALBEDO, 1.0),
            base_color_texture: None,
            emissive: Vec3::ZERO,
            emissive_texture: None,
            double_sided: false,
            alpha_mode: AlphaMode::Opaque,
            transmission: None,
        }
    }
}

/// A material's use of a texture.
#[derive(Debug, Clone, PartialEq)]
pub struct TextureRef {
    /// Index into `Scene::textures`.
    pub texture: u32,
    /// KHR_texture_transform as a 2D affine map applied to the UV: uv' = m * (u, v, 1).
    /// Rows: [a, b, c], [d, e, f]. Identity when the extension is absent.
    pub transform: [[f32; 3]; 2],
}

/// glTF sampler wrap mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Wrap {
    #[default]
    Repeat,
    MirroredRepeat,
    ClampToEdge,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Texture {
    pub name: String,
    pub width: u32,
    pub height: u32,
    /// RGBA8 texels, row-major from the top-left, as stored (sRGB-encoded colour).
    pub rgba8: Vec<u8>,
    pub wrap_s: Wrap,
    pub wrap_t: Wrap,
    /// Nearest filtering requested by the sampler's magFilter (else bilinear).
    pub nearest: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LightKind {
    Directional,
    Point,
    Spot {
        inner_cone_angle: f32,
        outer_cone_angle: f32,
    },
}

/// A KHR_lights_punctual light placed in the world.
#[derive(Debug, Clone, PartialEq)]
pub struct Light {
    pub name: String,
    pub kind: LightKind,
    /// Linear colour.
    pub color: Vec3,
    /// Directional: illuminance (lux); point and spot: intensity (candela). See method.md M1.
    pub intensity: f32,
    /// None = infinite.
    pub range: Option<f32>,
    /// World position (unused for directional lights).
    pub position: Vec3,
    /// World-space unit direction the light points along (the node's -Z axis).
    pub direction: Vec3,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Projection {
    Perspective {
        yfov: f32,
        aspect_ratio: Option<f32>,
        znear: f32,
        zfar: Option<f32>,
    },
    Orthographic {
        xmag: f32,
        ymag: f32,
        znear: f32,
        zfar: f32,
    },
}

/// A glTF camera placed in the world. The camera looks along its local -Z with +Y up.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub name: String,
    pub projection: Projection,
    /// World-from-camera transform (the node's global matrix, scale removed).
    pub world_from_camera: Mat4,
}

/// Something in the file gpurad skipped, and why.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Unsupported {
    pub what: String,
    pub why: String,
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct LoadStats {
    /// Triangles drawn by the chosen scene before degenerate ones are dropped: every node
    /// instance and every EXT_mesh_gpu_instancing copy counted, strips and fans as n-2.
    pub triangles_drawn: u64,
    /// Zero-area triangles dropped.
    pub degenerate: u64,
    /// The scene index that was loaded.
    pub scene_index: usize,
    pub unsupported: Vec<Unsupported>,
}
