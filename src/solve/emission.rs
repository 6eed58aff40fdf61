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
    /// The first site of this dispatch: ranges of at most `gpu.caps.shadow_rays` rays (a
    /// site casts one per light), a submission each (src/gpu/submit.rs).
    first: u32,
    /// The dispatch's lights: `light_from .. light_to`, [`super::nee::NEE_RAYS_PER_DISPATCH`]
    /// at most (llvmpipe's loop limit: a shadow ray a light).
    light_from: u32,
    light_to: u32,
    pad: [u32; 3],
}
const _: () = assert!(std::mem::size_of::<EmissionParams>() == 32);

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
            kernel: Traversal::tracing(gpu, "emission.wgsl", "emission_main")?,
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
        let (stage, kernel) = self.kernel.for_tree(gpu, bvh)?;
        // The lights in ranges of at most NEE_RAYS_PER_DISPATCH, each a pass over the sites
        // (the first writes, the others add; one range, as before, for up to 16 lights).
        let num_lights = lights.len() as u32;
        let per = super::nee::NEE_RAYS_PER_DISPATCH;
        let cap = gpu.caps.shadow_rays / num_lights.clamp(1, per) as u64;
        // (One range of none where there are no lights: it writes the emission.)
        for (light_from, here) in
            crate::gpu::submit::ranges_aligned(num_lights.max(1), per as u64, 1)
        {
            let light_to = (light_from + here).min(num_lights);
            for (first, here) in crate::gpu::submit::ranges(n, cap) {
                let params = gpu.uniform(
                    "emission params",
                    &EmissionParams {
                        count: n,
                        num_lights,
                        first,
                        light_from,
                        light_to,
                        pad: [0; 3],
                    },
                );
                let bg = stage.bind(
                    gpu,
                    &[
                        &bvh.trace_bindings()[..],
                        &[
                            ("params", params.as_entire_binding()),
                            ("positions", scene.positions.as_entire_binding()),
                            ("sites", sites.buffer.as_entire_binding()),
                            ("lights", light_buf.as_entire_binding()),
                            ("epsilon", epsilon.as_entire_binding()),
                            ("direct_irradiance", direct.as_entire_binding()),
                            ("emitted", emitted.as_entire_binding()),
                        ],
                    ]
                    .concat(),
                )?;
                let mut enc = gpu.encoder("emission");
                {
                    let mut pass = enc.begin_compute_pass(&Default::default());
                    kernel.dispatch(
                        &mut pass,
                        &bg,
                        here.div_ceil(64),
                        gpu.limits.max_compute_workgroups_per_dimension,
                    );
                }
                gpu.submit(enc);
            }
        }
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
        // Once per element (relighting): every material path compiled in (MaterialFeatures::ALL), no
        // variant per scene.
        let stage = crate::gpu::kernel::Stage::for_materials(
            gpu,
            "site_emission.wgsl",
            crate::gpu_scene::MaterialFeatures::ALL,
        )?;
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
        let [mat0, mat1, mat2, mat3] = mats.bindings();
        let bg = self.stage.bind(
            gpu,
            &[
                ("material_ids", scene.material_ids.as_entire_binding()),
                mat0,
                mat1,
                mat2,
                mat3,
                ("sites", sites.buffer.as_entire_binding()),
            ],
        )?;
        self.kernel.submit(gpu, &bg, sites.count.div_ceil(64));
        Ok(())
    }
}

/// Keep in sync with wgsl/combine_light.wgsl `CombineParams` (32 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct CombineParams {
    count: u32,
    a_scale: f32,
    e_scale: f32,
    h_scale: f32,
    s_scale: f32,
    pad: [u32; 3],
}
const _: () = assert!(std::mem::size_of::<CombineParams>() == 32);

/// The factors of one [`CombineLight::combine`]:
/// out = a a_in + e c E + h c rho H + s c rho S.
#[derive(Debug, Clone, Copy)]
pub struct Combination {
    pub a: f32,
    pub e: f32,
    pub h: f32,
    pub s: f32,
}

/// wgsl/combine_light.wgsl: the element-wise sums that turn the gather solve's light
/// vectors into one another (the reflected light's right-hand side, its warm start, lambda
/// and the emitters' direct light; src/solve/pipeline.rs `Solver::light`).
pub struct CombineLight {
    stage: std::sync::Arc<crate::gpu::kernel::Stage>,
    kernel: crate::gpu::kernel::Kernel,
}

/// The inputs every combination reads: sites (albedo), the row scale c, the sites'
/// emission E, the gathered emission H and the gathered environment light S, each per
/// element.
pub struct LightVectors<'a> {
    pub sites: &'a Sites,
    pub row_scale: &'a wgpu::Buffer,
    pub emitted: &'a wgpu::Buffer,
    pub gathered: &'a wgpu::Buffer,
    pub environment: &'a wgpu::Buffer,
}

impl CombineLight {
    pub fn new(gpu: &Gpu) -> Result<CombineLight> {
        let stage = crate::gpu::kernel::Stage::new(gpu, "combine_light.wgsl")?;
        Ok(CombineLight {
            kernel: stage.kernel(gpu, "combine_main"),
            stage,
        })
    }

    /// Record and submit `f.a a + f.e c E + f.h c rho H + f.s c rho S` into a new buffer
    /// named `label`.
    pub fn combine(
        &self,
        gpu: &Gpu,
        v: &LightVectors<'_>,
        a: &wgpu::Buffer,
        f: Combination,
        label: &str,
    ) -> Result<wgpu::Buffer> {
        let n = v.sites.count;
        let out = gpu.storage(label, n as u64 * 16)?;
        let params = gpu.uniform(
            "combine params",
            &CombineParams {
                count: n,
                a_scale: f.a,
                e_scale: f.e,
                h_scale: f.h,
                s_scale: f.s,
                pad: [0; 3],
            },
        );
        let bg = self.stage.bind(
            gpu,
            &[
                ("params", params.as_entire_binding()),
                ("sites", v.sites.buffer.as_entire_binding()),
                ("row_scale", v.row_scale.as_entire_binding()),
                ("a", a.as_entire_binding()),
                ("emitted", v.emitted.as_entire_binding()),
                ("gathered", v.gathered.as_entire_binding()),
                ("environment_light", v.environment.as_entire_binding()),
                ("combined", out.as_entire_binding()),
            ],
        )?;
        self.kernel.submit(gpu, &bg, n.div_ceil(64));
        Ok(out)
    }
}
