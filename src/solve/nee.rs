//! Next-event estimation of the direct light from emissive surfaces at camera hits
//! (method.md M7, pixel mode): wgsl/emitter_power.wgsl, wgsl/scan_f32.wgsl, wgsl/nee.wgsl.
//!
//! | pass | reads | writes |
//! |---|---|---|
//! | emitter_power.wgsl `power_main` | positions, materials | cdf (power per triangle), the emitting triangles' list (count, textured flag, up to 64) |
//! | emitter_power.wgsl `list_sort_main` | the list | the list in triangle order |
//! | scan_f32.wgsl | cdf | cdf (cumulative power) |
//! | nee.wgsl `nee_main` | scene BVH, materials, cdf, pixel sites, the list | direct irradiance per pixel (with the list's closed-form unshadowed irradiance as a control variate where it applies) |
//!
//! Without it, the emitters' direct light reaches a pixel through the basis (their emission
//! is in epsilon, its transport in R): smooth, but only as sharp as the elements. With it,
//! the render adds the sampled direct irradiance and subtracts the basis's own estimate of
//! it (k c rho H, the emission the elements' cosine rays found: src/solve/pipeline.rs
//! `Solver::light`), so that light is counted once.

use super::centroids::{ScanF32, Sites};
use crate::Result;
use crate::bvh::Bvh;
use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage};
use crate::gpu_scene::{GpuMaterials, GpuScene};
use crate::trace::Traversal;
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// Keep in sync with wgsl/nee.wgsl `NeeParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct NeeParams {
    count: u32,
    num_tris: u32,
    samples: u32,
    seed: u32,
    slot: u32,
    slots: u32,
    grid_a: u32,
    grid_b: u32,
    /// The first point of this dispatch (a range of the points, src/gpu/submit.rs).
    first: u32,
    /// This dispatch's rays of each point: `ray_first .. ray_first + ray_count` of
    /// `samples` ([`NEE_RAYS_PER_DISPATCH`] at most).
    ray_first: u32,
    ray_count: u32,
    pad: u32,
}
const _: () = assert!(std::mem::size_of::<NeeParams>() == 48);

/// The most shadow rays of one point in one dispatch. llvmpipe stops all of an invocation's
/// loops once they have run 65,535 iterations together, silently (RELIABILITY.md
/// "lavapipe's loop limit"); at 16 rays an invocation, a ray's traversal and emitter search
/// may take 4,000 steps before the cut, where a call of 256 rays allowed about 250. A call of
/// more rays runs as several dispatches, each adding its rays' share to the estimate.
pub const NEE_RAYS_PER_DISPATCH: u32 = 16;

/// The bytes of the emitting triangles' list (wgsl/emitter_power.wgsl `EmitterListBuild`:
/// count, flags, two pads, 64 triangle indices).
const EMITTER_LIST_BYTES: u64 = 16 + 64 * 4;

pub struct EmitterSampler {
    power: (Arc<Stage>, Kernel),
    /// wgsl/emitter_power.wgsl `list_sort_main`.
    list_sort: Kernel,
    scan: ScanF32,
    nee: Traversal,
}

/// The emitters' cumulative power per triangle: what [`EmitterSampler::irradiance`] samples;
/// and the emitting triangles in order where there are at most 64 (the analytic
/// unshadowed irradiance of wgsl/nee.wgsl's control variate).
#[derive(Clone)]
pub struct EmitterCdf {
    pub cdf: wgpu::Buffer,
    pub num_tris: u32,
    pub list: wgpu::Buffer,
}

impl EmitterSampler {
    pub fn new(gpu: &Gpu) -> Result<EmitterSampler> {
        // Once per triangle: every material path compiled in (MaterialFeatures::ALL), no
        // variant per scene.
        let s = Stage::for_materials(
            gpu,
            "emitter_power.wgsl",
            crate::gpu_scene::MaterialFeatures::ALL,
        )?;
        Ok(EmitterSampler {
            power: (s.clone(), s.kernel(gpu, "power_main")),
            list_sort: s.kernel(gpu, "list_sort_main"),
            scan: ScanF32::new(gpu)?,
            nee: Traversal::shading(gpu, "nee.wgsl", "nee_main")?,
        })
    }

    /// Record and submit the cumulative emitter power of `scene`.
    pub fn cdf(&self, gpu: &Gpu, scene: &GpuScene, mats: &GpuMaterials) -> Result<EmitterCdf> {
        let n = scene.num_tris;
        let cdf = gpu.storage("emitter power", n.max(1) as u64 * 4)?;
        let list = gpu.storage("emitter list", EMITTER_LIST_BYTES)?;
        let [mat0, mat1, mat2, mat3] = mats.bindings();
        let bg = self.power.0.bind(
            gpu,
            &[
                ("positions", scene.positions.as_entire_binding()),
                ("material_ids", scene.material_ids.as_entire_binding()),
                mat0,
                mat1,
                mat2,
                mat3,
                ("cdf", cdf.as_entire_binding()),
                ("list", list.as_entire_binding()),
            ],
        )?;
        let mut enc = gpu.encoder("emitter power");
        enc.clear_buffer(&list, 0, None);
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
            self.power
                .1
                .dispatch(&mut pass, &bg, n.div_ceil(256), max_dim);
            self.list_sort.dispatch(&mut pass, &bg, 1, max_dim);
            self.scan.encode(gpu, &mut pass, &cdf, n)?;
        }
        gpu.submit(enc);
        Ok(EmitterCdf {
            cdf,
            num_tris: n,
            list,
        })
    }

    /// Record and submit the emitters' direct irradiance at `points` (pixel sites), with
    /// `samples` shadow rays each; `[f32; 4]` per point. `(slot, slots)`: this is the
    /// slot-th of the `slots` calls that shade a pixel (its shaded samples), whose rays are
    /// one stratified pattern drawn from `seed` (the same seed for all of them).
    #[allow(clippy::too_many_arguments, reason = "the stage's inputs, named apart")]
    pub fn irradiance(
        &self,
        gpu: &Gpu,
        bvh: &Bvh,
        scene: &GpuScene,
        mats: &GpuMaterials,
        emitters: &EmitterCdf,
        points: &Sites,
        samples: u32,
        seed: u32,
        (slot, slots): (u32, u32),
    ) -> Result<wgpu::Buffer> {
        let out = gpu.storage("emitter irradiance", points.count.max(1) as u64 * 16)?;
        let (grid_a, grid_b) = crate::trace::sample_grid(slots.max(1) * samples.max(1));
        // The variant for this call's materials, which it binds (below) in the tree's stead.
        let (stage, kernel) = self.nee.for_tree_with(gpu, bvh, mats.features)?;
        // A submission per range of points and piece of their rays, at most
        // `gpu.caps.shadow_rays` rays each (src/gpu/submit.rs); every point's rays are its
        // own, so the ranges change nothing but the submissions. The pieces run in order:
        // the first writes each point's estimate, the others add to it.
        let samples_run = samples.max(1);
        let piece = samples_run.min(NEE_RAYS_PER_DISPATCH);
        let cap = gpu.caps.shadow_rays / piece as u64;
        let pieces: Vec<(u32, u32)> =
            crate::gpu::submit::ranges_aligned(samples_run, piece as u64, 1).collect();
        for (first, here) in crate::gpu::submit::ranges(points.count, cap) {
            for &(ray_first, ray_count) in &pieces {
                let params = gpu.uniform(
                    "nee params",
                    &NeeParams {
                        count: points.count,
                        num_tris: emitters.num_tris,
                        samples,
                        seed,
                        slot,
                        slots,
                        grid_a,
                        grid_b,
                        first,
                        ray_first,
                        ray_count,
                        pad: 0,
                    },
                );
                // This call's materials (the emitters' emission is evaluated from them),
                // whatever the tree has attached.
                let surface = mats.surface_buffers(scene);
                let bg = stage.bind(
                    gpu,
                    &[
                        &bvh.trace_bindings_with(&surface)[..],
                        &[
                            ("params", params.as_entire_binding()),
                            ("positions", scene.positions.as_entire_binding()),
                            ("cdf", emitters.cdf.as_entire_binding()),
                            ("pixel_sites", points.buffer.as_entire_binding()),
                            ("irradiance", out.as_entire_binding()),
                            ("emitter_list", emitters.list.as_entire_binding()),
                        ],
                    ]
                    .concat(),
                )?;
                kernel.submit(gpu, &bg, here.div_ceil(64));
            }
        }
        Ok(out)
    }
}
