//! The emission vector (method.md M5): wgsl/emission.wgsl. epsilon_i = pi L_e(p_i) +
//! rho_i * sum over punctual lights of irradiance * visibility, one shadow ray per light.

use super::centroids::Sites;
use crate::Result;
use crate::bvh::Bvh;
use crate::gpu::Gpu;
use crate::gpu_scene::GpuScene;
use crate::scene::{LightKind, Scene};
use crate::trace::Traversal;
use bytemuck::{Pod, Zeroable};

/// Keep in sync with wgsl/shared/lights.wgsl `GpuLight` (64 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct GpuLight {
    pub position: [f32; 3],
    pub kind: u32,
    pub direction: [f32; 3],
    pub range: f32,
    pub intensity: [f32; 3],
    pub cos_inner: f32,
    pub cos_outer: f32,
    pub pad: [u32; 3],
}
const _: () = assert!(std::mem::size_of::<GpuLight>() == 64);

/// The scene's punctual lights in GPU form.
pub fn gpu_lights(scene: &Scene) -> Vec<GpuLight> {
    scene
        .lights
        .iter()
        .map(|l| {
            let (kind, ci, co) = match l.kind {
                LightKind::Directional => (0, 1.0, 1.0),
                LightKind::Point => (1, 1.0, 1.0),
                LightKind::Spot {
                    inner_cone_angle,
                    outer_cone_angle,
                } => (2, inner_cone_angle.cos(), outer_cone_angle.cos()),
            };
            GpuLight {
                position: l.position.to_array(),
                kind,
                direction: l.direction.normalize_or_zero().to_array(),
                range: l.range.unwrap_or(0.0),
                intensity: (l.color * l.intensity).to_array(),
                cos_inner: ci,
                cos_outer: co,
                pad: [0; 3],
            }
        })
        .collect()
}

/// Keep in sync with wgsl/emission.wgsl `EmissionParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct EmissionParams {
    count: u32,
    num_lights: u32,
    pad: [u32; 2],
}

/// epsilon, the direct irradiance and the emission alone (pi L_e) per site, each
/// `[f32; 4]` (rgb, 0).
pub struct EmissionVector {
    pub epsilon: wgpu::Buffer,
    pub direct_irradiance: wgpu::Buffer,
    pub emitted: wgpu::Buffer,
}

pub struct EmissionStage {
    kernel: Traversal,
}

impl EmissionStage {
    pub fn new(gpu: &Gpu) -> Result<EmissionStage> {
        Ok(EmissionStage {
            kernel: Traversal::new(gpu, "emission.wgsl", "emission_main")?,
        })
    }

    /// Record and submit the emission vector of `sites` lit by `lights`, with shadow rays
    /// through `bvh` (the scene's tree over `scene`).
    pub fn compute(
        &self,
        gpu: &Gpu,
        bvh: &Bvh,
        scene: &GpuScene,
        lights: &[GpuLight],
        sites: &Sites,
    ) -> Result<EmissionVector> {
        let n = sites.count;
        let epsilon = gpu.storage("epsilon", n as u64 * 16)?;
        let direct = gpu.storage("direct irradiance", n as u64 * 16)?;
        let emitted = gpu.storage("emitted", n as u64 * 16)?;
        let light_buf = if lights.is_empty() {
            gpu.storage("lights", 64)?
        } else {
            gpu.storage_init("lights", lights)?
        };
        let params = gpu.uniform(
            "emission params",
            &EmissionParams {
                count: n,
                num_lights: lights.len() as u32,
                pad: [0; 2],
            },
        );
        let (stage, kernel) = self.kernel.for_tree(bvh);
        let [a, b, c, d, e] = bvh.bindings();
        let bg = stage.bind(
            gpu,
            &[
                a,
                b,
                c,
                d,
                e,
                ("params", params.as_entire_binding()),
                ("positions", scene.positions.as_entire_binding()),
                ("sites", sites.buffer.as_entire_binding()),
                ("lights", light_buf.as_entire_binding()),
                ("epsilon", epsilon.as_entire_binding()),
                ("direct_irradiance", direct.as_entire_binding()),
                ("emitted", emitted.as_entire_binding()),
            ],
        )?;
        let mut enc = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("emission"),
            });
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            kernel.dispatch(
                &mut pass,
                &bg,
                n.div_ceil(64),
                gpu.limits.max_compute_workgroups_per_dimension,
            );
        }
        gpu.queue.submit([enc.finish()]);
        Ok(EmissionVector {
            epsilon,
            direct_irradiance: direct,
            emitted,
        })
    }
}

/// The sites' emission anew from the materials (wgsl/site_emission.wgsl), after
/// [`crate::gpu_scene::GpuMaterials::rewrite`] changed emission strengths.
pub struct SiteEmission {
    stage: std::sync::Arc<crate::gpu::kernel::Stage>,
    kernel: crate::gpu::kernel::Kernel,
}

impl SiteEmission {
    pub fn new(gpu: &Gpu) -> Result<SiteEmission> {
        let stage = crate::gpu::kernel::Stage::new(gpu, "site_emission.wgsl")?;
        Ok(SiteEmission {
            kernel: stage.kernel(gpu, "site_emission_main"),
            stage,
        })
    }

    /// Record and submit the rewrite of every site's `emission`.
    pub fn refresh(
        &self,
        gpu: &Gpu,
        scene: &GpuScene,
        mats: &crate::gpu_scene::GpuMaterials,
        sites: &Sites,
    ) -> Result<()> {
        let bg = self.stage.bind(
            gpu,
            &[
                ("material_ids", scene.material_ids.as_entire_binding()),
                ("materials", mats.materials.as_entire_binding()),
                ("corner_attrs", mats.corner_attrs.as_entire_binding()),
                ("textures", mats.textures.as_entire_binding()),
                ("texels", mats.texels.as_entire_binding()),
                ("sites", sites.buffer.as_entire_binding()),
            ],
        )?;
        self.kernel.submit(gpu, &bg, sites.count.div_ceil(64));
        Ok(())
    }
}
