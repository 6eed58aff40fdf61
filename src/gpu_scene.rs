//! The scene's geometry on the GPU, in the flat layouts the stages read: 9 floats per
//! triangle for corner positions and for corner normals, one material index per triangle.

use crate::Result;
use crate::gpu::Gpu;
use crate::scene::{AlphaMode, Scene, UvSet};
use bytemuck::Zeroable;

pub struct GpuScene {
    pub num_tris: u32,
    /// v0.xyz v1.xyz v2.xyz per triangle (scene order).
    pub positions: wgpu::Buffer,
    /// n0.xyz n1.xyz n2.xyz per triangle.
    pub normals: wgpu::Buffer,
    pub material_ids: wgpu::Buffer,
    /// The light from outside the scene (`Scene::environment`), as
    /// wgsl/shared/environment.wgsl reads it.
    pub environment: GpuEnvironment,
}

/// Keep in sync with wgsl/shared/environment.wgsl `EnvironmentParams` (48 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct EnvironmentParams {
    pub scale: [f32; 3],
    /// 0: none, 1: uniform radiance `scale`, 2: the map times `scale`.
    pub kind: u32,
    pub width: u32,
    pub height: u32,
    pub rot_cos: f32,
    pub rot_sin: f32,
    /// Directions drawn per element by the map's texel weights (src/solve/environment.rs);
    /// 0 until `cdf` holds them, and for a uniform environment.
    pub samples: u32,
    pub pad: [u32; 3],
}
const _: () = assert!(std::mem::size_of::<EnvironmentParams>() == 48);

/// The environment on the GPU: its parameters (a uniform, rewritten when the lighting
/// changes), its map's texels (RGB as vec4, one placeholder texel without a map) and their
/// cumulative weights for drawing directions (src/solve/environment.rs fills them).
pub struct GpuEnvironment {
    pub params: wgpu::Buffer,
    pub texels: wgpu::Buffer,
    /// W x H cumulative texel weights once `cdf_ready`; one placeholder entry before.
    pub cdf: wgpu::Buffer,
    /// Whether `cdf` holds the weights of the uploaded texels at the current scale.
    pub cdf_ready: bool,
    /// What `params` holds now.
    pub current: EnvironmentParams,
    /// The environment whose map `texels` holds (None: the placeholder), shared with the
    /// scene rather than copied, and the map's size as uploaded. It outlives a lighting
    /// without the environment (a light group), so the next one with it uploads nothing.
    map: Option<std::sync::Arc<crate::scene::Environment>>,
    size: (u32, u32),
    /// The environment `current` was made from (None: the scene has none now).
    lit_by: Option<std::sync::Arc<crate::scene::Environment>>,
}

impl GpuEnvironment {
    fn params_of(env: Option<&crate::scene::Environment>, size: (u32, u32)) -> EnvironmentParams {
        let Some(e) = env else {
            return EnvironmentParams::zeroed();
        };
        let (s, c) = e.rotation_deg.to_radians().sin_cos();
        EnvironmentParams {
            scale: e.scale.to_array(),
            kind: if e.map.is_some() { 2 } else { 1 },
            width: size.0,
            height: size.1,
            rot_cos: c,
            rot_sin: s,
            samples: 0,
            pad: [0; 3],
        }
    }

    /// The texels of `map` within the adapter's binding limit (16 bytes each; halved until
    /// they fit, said in the log), or one placeholder texel, and their size.
    fn upload_texels(
        gpu: &Gpu,
        map: Option<&crate::scene::EnvironmentMap>,
    ) -> Result<(wgpu::Buffer, (u32, u32))> {
        let Some(m) = map else {
            return Ok((
                gpu.storage_init("environment texels", &[[0.0f32; 4]])?,
                (1, 1),
            ));
        };
        let f = m.fitted(gpu.max_binding_bytes() / 16);
        if f.width != m.width {
            log::info!(
                "environment map {} x {} halved to {} x {} for the adapter's {} MiB binding limit",
                m.width,
                m.height,
                f.width,
                f.height,
                gpu.max_binding_bytes() >> 20
            );
        }
        let t: Vec<[f32; 4]> = f.texels.iter().map(|t| [t[0], t[1], t[2], 0.0]).collect();
        Ok((
            gpu.storage_init("environment texels", &t)?,
            (f.width, f.height),
        ))
    }

    pub fn upload(
        gpu: &Gpu,
        env: Option<&std::sync::Arc<crate::scene::Environment>>,
    ) -> Result<GpuEnvironment> {
        let (texels, size) = Self::upload_texels(gpu, env.and_then(|e| e.map.as_ref()))?;
        let map = env.filter(|e| e.map.is_some()).cloned();
        let current = Self::params_of(env.map(|e| &**e), size);
        Ok(GpuEnvironment {
            params: gpu.uniform("environment params", &current),
            texels,
            cdf: gpu.storage("environment cdf", 4)?,
            cdf_ready: false,
            current,
            map,
            size,
            lit_by: env.cloned(),
        })
    }

    /// Light the scene with `env` from the next submission on: the parameters rewritten,
    /// the texels uploaded again only for another map. No directions are drawn from the
    /// map (`samples` 0) until src/solve/environment.rs has made its weights for this map
    /// and scale (`cdf_ready`) and calls [`GpuEnvironment::draw`].
    pub fn set(
        &mut self,
        gpu: &Gpu,
        env: Option<&std::sync::Arc<crate::scene::Environment>>,
    ) -> Result<()> {
        if let Some(e) = env.filter(|e| e.map.is_some())
            && !self
                .map
                .as_ref()
                .is_some_and(|held| std::sync::Arc::ptr_eq(held, e) || held.map == e.map)
        {
            (self.texels, self.size) = Self::upload_texels(gpu, e.map.as_ref())?;
            self.map = Some(e.clone());
            self.cdf_ready = false;
        }
        let next = Self::params_of(env.map(|e| &**e), self.size);
        if next.scale != self.current.scale {
            // The weights are the luminance of texel x scale.
            self.cdf_ready = false;
        }
        self.current = next;
        self.lit_by = env.cloned();
        self.write(gpu);
        Ok(())
    }

    /// Draw `samples` directions per element by the map's weights, now in `cdf`.
    pub fn draw(&mut self, gpu: &Gpu, samples: u32) {
        self.current.samples = samples;
        self.write(gpu);
    }

    fn write(&self, gpu: &Gpu) {
        gpu.queue
            .write_buffer(&self.params, 0, bytemuck::bytes_of(&self.current));
    }

    /// The map's texel count as uploaded (width x height), 0 without a map.
    pub fn texel_count(&self) -> u32 {
        if self.current.kind == 2 {
            self.size.0 * self.size.1
        } else {
            0
        }
    }

    /// Whether the render draws the environment where camera rays leave the scene: one is
    /// set, and shown.
    pub fn visible(&self) -> bool {
        self.lit_by.as_ref().is_some_and(|e| e.visible)
    }

    /// Directions to draw from the map per element once `cdf` is ready
    /// (`Environment::draws`; 0 without an environment).
    pub fn draws(&self) -> u32 {
        self.lit_by.as_ref().map_or(0, |e| e.draws)
    }

    /// The bindings a stage that includes wgsl/shared/environment.wgsl names.
    pub fn bindings(&self) -> [(&'static str, wgpu::BindingResource<'_>); 2] {
        [
            ("environment", self.params.as_entire_binding()),
            ("environment_texels", self.texels.as_entire_binding()),
        ]
    }
}

/// Corner vectors as a flat f32 array (3 per corner).
pub fn flatten(v: &[glam::Vec3]) -> Vec<f32> {
    v.iter().flat_map(|p| p.to_array()).collect()
}

impl GpuScene {
    pub fn upload(gpu: &Gpu, scene: &Scene) -> Result<GpuScene> {
        Self::upload_lit(
            gpu,
            &flatten(&scene.positions),
            &flatten(&scene.normals),
            &scene.material_ids,
            scene.environment.as_ref(),
        )
    }

    /// From flat arrays (tests and synthetic scenes): 9 floats per triangle each.
    pub fn upload_raw(
        gpu: &Gpu,
        positions: &[f32],
        normals: &[f32],
        material_ids: &[u32],
    ) -> Result<GpuScene> {
        Self::upload_lit(gpu, positions, normals, material_ids, None)
    }

    fn upload_lit(
        gpu: &Gpu,
        positions: &[f32],
        normals: &[f32],
        material_ids: &[u32],
        environment: Option<&std::sync::Arc<crate::scene::Environment>>,
    ) -> Result<GpuScene> {
        Ok(GpuScene {
            num_tris: (positions.len() / 9) as u32,
            positions: gpu.storage_init("scene positions", positions)?,
            normals: gpu.storage_init("scene normals", normals)?,
            material_ids: gpu.storage_init("scene material ids", material_ids)?,
            environment: GpuEnvironment::upload(gpu, environment)?,
        })
    }
}

/// Keep in sync with wgsl/shared/material.wgsl `GpuMaterial` (160 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct GpuMaterial {
    pub base_color: [f32; 4],
    pub emissive: [f32; 3],
    pub flags: u32,
    pub base_texture: u32,
    pub emissive_texture: u32,
    /// The MASK material's alphaCutoff (read where `flags` has MATERIAL_ALPHA_MASK).
    pub alpha_cutoff: f32,
    /// transmissionFactor (read where `flags` has MATERIAL_TRANSMISSION).
    pub transmission: f32,
    pub base_xf: [[f32; 4]; 2],
    pub emissive_xf: [[f32; 4]; 2],
    pub transmission_texture: u32,
    /// The corner attribute the transmission texture's UV starts at: 0 the base set, 2 the
    /// emissive set (wgsl/shared/material.wgsl `corner_attr`).
    pub transmission_uv: u32,
    pub pad: [u32; 2],
    pub transmission_xf: [[f32; 4]; 2],
}
const _: () = assert!(std::mem::size_of::<GpuMaterial>() == 160);

/// Keep in sync with wgsl/shared/material.wgsl `GpuTexture`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct GpuTexture {
    pub offset: u32,
    pub width: u32,
    pub height: u32,
    /// Bits 0-1 wrap_s, 2-3 wrap_t (0 repeat, 1 mirrored, 2 clamp), bit 4 nearest.
    pub mode: u32,
}
const _: () = assert!(std::mem::size_of::<GpuTexture>() == 16);

pub const NO_TEXTURE: u32 = u32::MAX;

/// What a scene's materials read beyond their factors: textures, vertex colours. The stages
/// that evaluate materials per ray or sample are compiled per scene with the code for what
/// it lacks left out (wgsl/shared/material.wgsl's pipeline constants `TEXTURES` and
/// `VERTEX_COLORS`; [`crate::gpu::kernel::MaterialKernel`], [`crate::trace::Traversal`]):
/// on lavapipe a SIMD group pays for a texture fetch's loads, or the corner colours', even
/// where none of its lanes takes that branch (BENCHMARKS.md "Materials without textures
/// compiled without them"). The variant without a feature computes what the full one does
/// for a scene without it, but for rounding: the full one interpolates white corner colours
/// with barycentrics whose sum may miss 1 by an ulp (tests/material_variants.rs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct MaterialFeatures {
    /// Some material samples a texture (base colour, emissive or transmission).
    pub textures: bool,
    /// Some corner's vertex colour is not white (1, 1, 1, 1).
    pub vertex_colors: bool,
}

impl MaterialFeatures {
    /// Factors alone: the variant a stage compiles up front (src/gpu/mod.rs
    /// `Gpu::compiling_for` picks another).
    pub const NONE: MaterialFeatures = MaterialFeatures {
        textures: false,
        vertex_colors: false,
    };
    /// Every path: what a stage compiled without the constants runs.
    pub const ALL: MaterialFeatures = MaterialFeatures {
        textures: true,
        vertex_colors: true,
    };
    /// How many variants there are ([`MaterialFeatures::index`] is below it).
    pub const COUNT: usize = 4;

    /// The features `scene`'s materials and corners use: a texture slot that `gpu_materials`
    /// fills, a corner colour that `corner_attributes` writes other than white (keep in sync
    /// with both; a unit test below checks them against each other).
    pub fn of(scene: &Scene) -> MaterialFeatures {
        MaterialFeatures {
            textures: Self::samples_textures(&scene.materials),
            vertex_colors: scene.colors.iter().any(|c| *c != glam::Vec4::ONE),
        }
    }

    /// Whether some of `materials` samples a texture: [`MaterialFeatures::of`]'s `textures`,
    /// without the pass over the corners.
    pub fn samples_textures(materials: &[crate::scene::Material]) -> bool {
        materials.iter().any(|m| {
            m.base_color_texture.is_some()
                || m.emissive_texture.is_some()
                || m.transmission.as_ref().is_some_and(|t| t.texture.is_some())
        })
    }

    pub fn index(self) -> usize {
        self.textures as usize + 2 * self.vertex_colors as usize
    }

    /// The pipeline constants of this variant (`Stage::variant`).
    pub fn consts(self) -> [(&'static str, &'static str); 2] {
        use crate::gpu::kernel::flag;
        [
            ("TEXTURES", flag(self.textures)),
            ("VERTEX_COLORS", flag(self.vertex_colors)),
        ]
    }
}
pub const MATERIAL_DOUBLE_SIDED: u32 = 1;
/// alphaMode MASK: cut out where alpha < alpha_cutoff (wgsl/shared/material.wgsl
/// `alpha_coverage`).
pub const MATERIAL_ALPHA_MASK: u32 = 2;
/// alphaMode BLEND: alpha is the surface's coverage (wgsl/shared/material.wgsl
/// `alpha_coverage`).
pub const MATERIAL_ALPHA_BLEND: u32 = 4;
/// KHR_materials_transmission: 1 - transmission multiplies the coverage
/// (wgsl/shared/material.wgsl `alpha_coverage`).
pub const MATERIAL_TRANSMISSION: u32 = 8;

fn wrap_bits(w: crate::scene::Wrap) -> u32 {
    match w {
        crate::scene::Wrap::Repeat => 0,
        crate::scene::Wrap::MirroredRepeat => 1,
        crate::scene::Wrap::ClampToEdge => 2,
    }
}

fn xf(t: &Option<crate::scene::TextureRef>) -> (u32, [[f32; 4]; 2]) {
    match t {
        Some(r) => (
            r.texture,
            [
                [r.transform[0][0], r.transform[0][1], r.transform[0][2], 0.0],
                [r.transform[1][0], r.transform[1][1], r.transform[1][2], 0.0],
            ],
        ),
        None => (NO_TEXTURE, [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]),
    }
}

/// The GPU form of a scene's materials.
pub fn gpu_materials(scene: &Scene) -> Vec<GpuMaterial> {
    scene
        .materials
        .iter()
        .map(|m| {
            let (bt, bx) = xf(&m.base_color_texture);
            let (et, ex) = xf(&m.emissive_texture);
            let t = m.transmission.as_ref();
            let (tt, tx) = xf(&t.and_then(|t| t.texture.clone()));
            GpuMaterial {
                base_color: m.base_color.to_array(),
                emissive: m.emissive.to_array(),
                flags: if m.double_sided {
                    MATERIAL_DOUBLE_SIDED
                } else {
                    0
                } | match m.alpha_mode {
                    AlphaMode::Opaque => 0,
                    AlphaMode::Mask { .. } => MATERIAL_ALPHA_MASK,
                    AlphaMode::Blend => MATERIAL_ALPHA_BLEND,
                } | if t.is_some() {
                    MATERIAL_TRANSMISSION
                } else {
                    0
                },
                base_texture: bt,
                emissive_texture: et,
                alpha_cutoff: match m.alpha_mode {
                    AlphaMode::Mask { cutoff } => cutoff,
                    _ => 0.0,
                },
                transmission: t.map_or(0.0, |t| t.factor),
                base_xf: bx,
                emissive_xf: ex,
                transmission_texture: tt,
                transmission_uv: match t.map(|t| t.uv) {
                    Some(UvSet::Emissive) => 2,
                    _ => 0,
                },
                pad: [0; 2],
                transmission_xf: tx,
            }
        })
        .collect()
}

/// The texture table and the texels in one array, as wgsl/shared/material.wgsl reads them:
/// a `GpuTexture` (4 u32) per texture, then each texture's texels (one packed RGBA8 u32 per
/// texel, little-endian as `unpack4x8unorm` reads it), its `offset` counted from the start.
pub fn gpu_textures(scene: &Scene) -> Vec<u32> {
    let mut table = Vec::with_capacity(scene.textures.len());
    let mut texels: Vec<u32> = Vec::new();
    let table_words = 4 * scene.textures.len() as u32;
    for t in &scene.textures {
        table.push(GpuTexture {
            offset: table_words + texels.len() as u32,
            width: t.width,
            height: t.height,
            mode: wrap_bits(t.wrap_s) | (wrap_bits(t.wrap_t) << 2) | if t.nearest { 16 } else { 0 },
        });
        texels.extend(
            t.rgba8
                .chunks_exact(4)
                .map(|p| u32::from_le_bytes([p[0], p[1], p[2], p[3]])),
        );
    }
    let mut out: Vec<u32> = bytemuck::cast_slice(&table).to_vec();
    out.extend(texels);
    out
}

/// Per-corner attributes: uv_base (2), uv_emissive (2), colour (4); 24 floats a triangle.
pub fn corner_attributes(scene: &Scene) -> Vec<f32> {
    let n = scene.positions.len();
    let mut out = Vec::with_capacity(n * 8);
    for i in 0..n {
        let ub = scene.uv_base.get(i).copied().unwrap_or_default();
        let ue = scene.uv_emissive.get(i).copied().unwrap_or_default();
        let c = scene.colors.get(i).copied().unwrap_or(glam::Vec4::ONE);
        out.extend([ub.x, ub.y, ue.x, ue.y, c.x, c.y, c.z, c.w]);
    }
    out
}

/// What material evaluation on the GPU reads (wgsl/shared/material.wgsl).
pub struct GpuMaterials {
    pub materials: wgpu::Buffer,
    /// One u32 per material, bit 0 double-sided, bit 1 alpha mask, bit 2 alpha blend, bit 3
    /// transmission: what the stages that only
    /// orient faces read (wgsl/gather.wgsl, wgsl/render_basis.wgsl) instead of the whole
    /// material.
    pub flags: wgpu::Buffer,
    /// Whether any material is alphaMode MASK or BLEND or transmits: traversals test their
    /// hits' coverage only then.
    pub alpha_test: bool,
    /// The per-corner attributes in two bindings (wgsl/shared/material.wgsl
    /// `corner_attr`): whole triangles within the first, the rest in the second (a
    /// placeholder when all fit); bind them with [`GpuMaterials::bindings`].
    pub corner_attrs: [wgpu::Buffer; 2],
    /// The texture table, then the texels (`gpu_textures`).
    pub texels: wgpu::Buffer,
    /// What the materials read beyond their factors: the variant of the stages that
    /// evaluate them.
    pub features: MaterialFeatures,
}

impl GpuMaterials {
    /// The bindings of every stage that evaluates materials (wgsl/shared/material.wgsl),
    /// in the order each declares them: the materials, the corner attributes' two
    /// bindings, and the texture table with the texels.
    pub fn bindings(&self) -> [(&'static str, wgpu::BindingResource<'_>); 4] {
        [
            ("materials", self.materials.as_entire_binding()),
            ("corner_attrs0", self.corner_attrs[0].as_entire_binding()),
            ("corner_attrs1", self.corner_attrs[1].as_entire_binding()),
            ("texels", self.texels.as_entire_binding()),
        ]
    }

    /// What wgsl/shared/traverse.wgsl's alpha test reads, in its binding order
    /// (`crate::bvh::SURFACE_BINDINGS`): `scene`'s material ids, then the materials.
    pub fn surface_buffers(&self, scene: &GpuScene) -> [wgpu::Buffer; 5] {
        [
            scene.material_ids.clone(),
            self.materials.clone(),
            self.corner_attrs[0].clone(),
            self.corner_attrs[1].clone(),
            self.texels.clone(),
        ]
    }

    /// Write `scene`'s material factors into the material buffer, which keeps its size:
    /// relighting changes emission strengths, not the materials, textures or triangles.
    pub fn rewrite(&self, gpu: &Gpu, scene: &Scene) -> Result<()> {
        let mats = gpu_materials(scene);
        let bytes: &[u8] = bytemuck::cast_slice(&mats);
        if mats.is_empty() || bytes.len() as u64 != self.materials.size() {
            return Err(crate::Error::scene(
                &scene.source,
                format!(
                    "relighting needs the same materials as the solve: {} here, {} solved",
                    mats.len(),
                    self.materials.size() / std::mem::size_of::<GpuMaterial>() as u64
                ),
            ));
        }
        // The stages run the variant of the solved materials: a texture now where there was
        // none would be compiled out (and its texels were never uploaded). Only the
        // materials: relighting rewrites them frame after frame, not the corners.
        if MaterialFeatures::samples_textures(&scene.materials) && !self.features.textures {
            return Err(crate::Error::scene(
                &scene.source,
                "relighting needs the same materials as the solve: these sample a texture, the solved ones none",
            ));
        }
        gpu.queue.write_buffer(&self.materials, 0, bytes);
        Ok(())
    }

    pub fn upload(gpu: &Gpu, scene: &Scene) -> Result<GpuMaterials> {
        let texels = gpu_textures(scene);
        let mut mats = gpu_materials(scene);
        if mats.is_empty() {
            // Always one entry so the binding is valid (no triangle refers to it).
            mats.push(
                gpu_materials(&Scene {
                    materials: vec![Default::default()],
                    ..Default::default()
                })[0],
            );
        }
        let flags: Vec<u32> = mats.iter().map(|m| m.flags).collect();
        let attrs = corner_attributes(scene);
        // Whole triangles (96 bytes) in the first binding, the rest in the second.
        let split = ((gpu.max_binding_bytes() / 96) as usize * 24).min(attrs.len());
        let (first, rest) = attrs.split_at(split);
        Ok(GpuMaterials {
            materials: gpu.storage_init("materials", &mats)?,
            flags: gpu.storage_init("material flags", &flags)?,
            corner_attrs: [
                gpu.storage_init("corner attributes", first)?,
                if rest.is_empty() {
                    gpu.storage("corner attributes (rest, none)", 16)?
                } else {
                    gpu.storage_init("corner attributes (rest)", rest)?
                },
            ],
            texels: gpu.storage_init("texture table and texels", &texels)?,
            alpha_test: scene.materials.iter().any(|m| m.partly_covers()),
            features: MaterialFeatures::of(scene),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::TextureRef;

    /// The features as the uploaded arrays hold them, read from those alone.
    fn from_uploads(scene: &Scene) -> MaterialFeatures {
        MaterialFeatures {
            textures: gpu_materials(scene).iter().any(|m| {
                [m.base_texture, m.emissive_texture, m.transmission_texture]
                    .iter()
                    .any(|&t| t != NO_TEXTURE)
            }),
            vertex_colors: corner_attributes(scene)
                .chunks_exact(8)
                .any(|c| c[4..8] != [1.0; 4]),
        }
    }

    #[test]
    fn features_agree_with_what_is_uploaded() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
        for name in ["cornell_box.gltf", "textured_room.gltf", "sphere_disk.gltf"] {
            let mut scene = crate::scene::load(&dir.join(name), &Default::default()).unwrap();
            assert_eq!(MaterialFeatures::of(&scene), from_uploads(&scene), "{name}");
            // One corner coloured, then an emissive texture on the first material.
            scene.colors.resize(scene.positions.len(), glam::Vec4::ONE);
            scene.colors[0].y = 0.5;
            let f = MaterialFeatures::of(&scene);
            assert!(
                f.vertex_colors && f == from_uploads(&scene),
                "{name}: {f:?}"
            );
            scene.materials[0].emissive_texture = Some(TextureRef {
                texture: 0,
                transform: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            });
            assert_eq!(
                MaterialFeatures::of(&scene),
                MaterialFeatures::ALL,
                "{name}"
            );
            assert_eq!(from_uploads(&scene), MaterialFeatures::ALL, "{name}");
        }
    }
}
