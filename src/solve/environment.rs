//! The environment's light drawn from its map: the second technique of S's estimate
//! (wgsl/environment_sample.wgsl, multiple importance sampling with the gather rays of
//! wgsl/gather_emission.wgsl), and the map's cumulative texel weights it draws by
//! (wgsl/environment_weights.wgsl, wgsl/scan_f32.wgsl). A uniform environment needs none:
//! the gather rays' cosine density is then already the best there is.
//!
//! | stage | reads | writes |
//! |---|---|---|
//! | environment_weights.wgsl | environment, texels | cdf (weights) |
//! | scan_f32.wgsl | cdf | cdf (cumulative) |
//! | environment_sample.wgsl | scene tree, positions, sites, environment, texels, cdf | S (added) |

use super::centroids::{ScanF32, Sites};
use crate::Result;
use crate::bvh::Bvh;
use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage};
use crate::gpu_scene::{GpuEnvironment, GpuScene};
use crate::trace::Traversal;
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// Apart from the gather rays' stream of the same seed.
const DRAW_SEED_SALT: u32 = 0x5ca1_ab1e;

/// Keep in sync with wgsl/environment_sample.wgsl `SampleParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct SampleParams {
    count: u32,
    first: u32,
    rays_per_receiver: u32,
    seed: u32,
    cosine: u32,
    draws: u32,
    accumulate: u32,
    pad0: u32,
    cosine_from: u32,
    cosine_to: u32,
    draws_from: u32,
    draws_to: u32,
}
const _: () = assert!(std::mem::size_of::<SampleParams>() == 48);

/// How one pass of wgsl/environment_sample.wgsl estimates the environment's light at its
/// sites: `cosine` rays cast here, `draws` from the map, and `m`, the cosine rays of the
/// whole estimate (the gather rays for elements, `cosine` for pixels) in the weights.
#[derive(Debug, Clone, Copy)]
struct Techniques {
    m: u32,
    cosine: u32,
    draws: u32,
    accumulate: bool,
}

pub struct EnvironmentSampler {
    weights: (Arc<Stage>, Kernel),
    scan: ScanF32,
    sample: Traversal,
}

impl EnvironmentSampler {
    pub fn new(gpu: &Gpu) -> Result<EnvironmentSampler> {
        let weights = Stage::new(gpu, "environment_weights.wgsl")?;
        Ok(EnvironmentSampler {
            weights: (weights.clone(), weights.kernel(gpu, "weights_main")),
            scan: ScanF32::new(gpu)?,
            sample: Traversal::tracing(gpu, "environment_sample.wgsl", "sample_main")?,
        })
    }

    /// Make `env` ready to be drawn from: for a map, its cumulative texel weights (once per
    /// map and scale) and its draws per element (`Environment::draws`); nothing otherwise.
    pub fn prepare(&self, gpu: &Gpu, env: &mut GpuEnvironment) -> Result<()> {
        let count = env.texel_count();
        if count == 0 || env.draws() == 0 {
            return Ok(());
        }
        if !env.cdf_ready {
            let cdf = gpu.storage("environment cdf", count as u64 * 4)?;
            let bg = self.weights.0.bind(
                gpu,
                &[
                    ("environment", env.params.as_entire_binding()),
                    ("environment_texels", env.texels.as_entire_binding()),
                    ("cdf", cdf.as_entire_binding()),
                ],
            )?;
            let mut enc = gpu.encoder("environment weights");
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                self.weights.1.dispatch(
                    &mut pass,
                    &bg,
                    count.div_ceil(256),
                    gpu.limits.max_compute_workgroups_per_dimension,
                );
                self.scan.encode(gpu, &mut pass, &cdf, count)?;
            }
            gpu.submit(enc);
            env.cdf = cdf;
            env.cdf_ready = true;
        }
        env.draw(gpu, env.draws());
        Ok(())
    }

    /// Record and submit the draws' share of S for every element, added to `out` (which the
    /// gather rays' share, `m` rays per element from `seed`, fills first).
    #[allow(clippy::too_many_arguments, reason = "the draws' inputs, named apart")]
    pub fn add(
        &self,
        gpu: &Gpu,
        bvh: &Bvh,
        scene: &GpuScene,
        sites: &Sites,
        m: u32,
        seed: u32,
        out: &wgpu::Buffer,
    ) -> Result<()> {
        let draws = scene.environment.current.samples;
        if draws == 0 {
            return Ok(());
        }
        let t = Techniques {
            m,
            cosine: 0,
            draws,
            accumulate: true,
        };
        self.encode(gpu, bvh, scene, sites, t, seed, out)
    }

    /// Record and submit the environment's direct irradiance at every one of `sites` (a
    /// render's pixel sites): `rays` cosine rays and, with a map drawn from, `rays` draws,
    /// each a shadow ray, weighted by the balance heuristic; added to `out` or written
    /// over it.
    #[allow(
        clippy::too_many_arguments,
        reason = "the estimate's inputs, named apart"
    )]
    pub fn irradiance(
        &self,
        gpu: &Gpu,
        bvh: &Bvh,
        scene: &GpuScene,
        sites: &Sites,
        rays: u32,
        seed: u32,
        (out, accumulate): (&wgpu::Buffer, bool),
    ) -> Result<()> {
        let draws = if scene.environment.current.samples > 0 {
            rays
        } else {
            0
        };
        let t = Techniques {
            m: rays,
            cosine: rays,
            draws,
            accumulate,
        };
        self.encode(gpu, bvh, scene, sites, t, seed, out)
    }

    #[allow(clippy::too_many_arguments, reason = "the pass's inputs, named apart")]
    fn encode(
        &self,
        gpu: &Gpu,
        bvh: &Bvh,
        scene: &GpuScene,
        sites: &Sites,
        t: Techniques,
        seed: u32,
        out: &wgpu::Buffer,
    ) -> Result<()> {
        let env = &scene.environment;
        let n = sites.count;
        let (stage, kernel) = self.sample.for_tree(gpu, bvh)?;
        // A site's C + K rays in pieces of at most NEE_RAYS_PER_DISPATCH, the cosine rays
        // first: each piece a dispatch over the sites, adding to what the pieces before it
        // wrote (the loop limit of llvmpipe, src/solve/nee.rs). One piece where they fit,
        // as before.
        let total = t.cosine + t.draws;
        let per = super::nee::NEE_RAYS_PER_DISPATCH;
        let pieces =
            crate::gpu::submit::ranges_aligned(total.max(1), per as u64, 1).map(|(from, here)| {
                let to = (from + here).min(total);
                (
                    (from.min(t.cosine), to.min(t.cosine)),
                    (from.max(t.cosine) - t.cosine, to.max(t.cosine) - t.cosine),
                    t.accumulate || from > 0,
                )
            });
        let cap = gpu.caps.shadow_rays / per.min(total).max(1) as u64;
        for ((cosine_from, cosine_to), (draws_from, draws_to), accumulate) in pieces {
            for (first, here) in crate::gpu::submit::ranges(n, cap) {
                let params = gpu.uniform(
                    "environment draw params",
                    &SampleParams {
                        count: n,
                        first,
                        rays_per_receiver: t.m,
                        seed: seed ^ DRAW_SEED_SALT,
                        cosine: t.cosine,
                        draws: t.draws,
                        accumulate: accumulate as u32,
                        pad0: 0,
                        cosine_from,
                        cosine_to,
                        draws_from,
                        draws_to,
                    },
                );
                let [env0, env1] = env.bindings();
                let bg = stage.bind(
                    gpu,
                    &[
                        &bvh.trace_bindings()[..],
                        &[
                            ("params", params.as_entire_binding()),
                            ("positions", scene.positions.as_entire_binding()),
                            ("sites", sites.buffer.as_entire_binding()),
                            env0,
                            env1,
                            ("cdf", env.cdf.as_entire_binding()),
                            ("environment_light", out.as_entire_binding()),
                        ],
                    ]
                    .concat(),
                )?;
                let mut enc = gpu.encoder("environment draws");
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
        Ok(())
    }
}
