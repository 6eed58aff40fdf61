//! phi_L's support bounded by what its centroid sees (`--radius-occlusion K`, beyond
//! method.md M3): alpha-dot_i becomes min(alpha-dot_i, K H_i), H_i the harmonic mean of the
//! distances [`OCCLUSION_RAYS`] cosine rays from centroid i travel before they hit
//! something (the irradiance cache's validity radius, Ward et al. 1988; wgsl/occlusion_radius.wgsl
//! says why). The nominal radius (the m-th nearest centroid) is blind to occluders: an
//! element centred in a 1 cm gap (the ceiling above CornellBox-Original's light quad, both
//! of whose faces emit) spread the gap's trapped light over the open ceiling beside it, and
//! the image's mean moved by 1.47x over seeds 1-3 (1.03x with the bound; BENCHMARKS.md,
//! "Supports bounded by occlusion").
//!
//! Runs before the support grid and the gap fill, so both see the bounded radii as the
//! nominal ones. The fill may grow a bounded radius again where its shrinking left a probe
//! uncovered, up to its cap of 8 times the radius before the bound (`Radii::caps`): with a
//! cap over the bounded value instead, the bound raised the coverage-gap pixels of
//! bench/gap_fill.py's 21 renders from 11 to 47, 9-13 probes left on DamagedHelmet and
//! GlamVelvetSofa whose nearest facing centroid had been bounded.
//!
//! | pass | reads | writes |
//! |---|---|---|
//! | gather.wgsl `rays_main`, trace ([`GatherTransfer::trace_sites`], no surfaces) | sites, the scene | rays, hits |
//! | occlusion_radius.wgsl `bound_main` | hits | radii (alpha-dot), bounded |

use super::centroids::Sites;
use super::radii::Radii;
use super::transfer::GatherTransfer;
use crate::Result;
use crate::bvh::Bvh;
use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage};
use crate::gpu_scene::{GpuMaterials, GpuScene};
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// Rays per centroid: stratified over the projected hemisphere (as the gather rays), so the
/// mean of 1 / t over 16 of them is steady where the geometry is a plane or a corner.
pub const OCCLUSION_RAYS: u32 = 16;
/// K by default: a support reaches at most twice the harmonic-mean distance. Between two
/// parallel planes a gap h apart, H = 1.5 h, so an element in the gap reaches 3 h; beside a
/// perpendicular wall at distance d, H is about 4.7 d, so only centroids closer than about
/// a tenth of their radius to an inside edge are bounded. Measured in BENCHMARKS.md,
/// "Supports bounded by occlusion".
pub const DEFAULT_REACH: f32 = 2.0;
/// Keeps the rays' stream apart from the gather rays' (which use the same generator).
const OCCLUSION_SEED_SALT: u32 = 0x6f63_636c;

/// Keep in sync with wgsl/occlusion_radius.wgsl `OcclusionParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct OcclusionParams {
    first_site: u32,
    sites: u32,
    rays_per_site: u32,
    reach: f32,
}
const _: () = assert!(std::mem::size_of::<OcclusionParams>() == 16);

/// What the bound did.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct OcclusionStats {
    /// K.
    pub reach: f32,
    /// Rays cast (n x [`OCCLUSION_RAYS`]).
    pub rays: u64,
    /// Elements whose alpha-dot the bound shrank.
    pub bounded_elements: u32,
}

pub struct OcclusionBound {
    stage: Arc<Stage>,
    bound: Kernel,
}

impl OcclusionBound {
    pub fn new(gpu: &Gpu) -> Result<OcclusionBound> {
        let stage = Stage::new(gpu, "occlusion_radius.wgsl")?;
        Ok(OcclusionBound {
            bound: stage.kernel(gpu, "bound_main"),
            stage,
        })
    }

    /// Bound every site's alpha-dot in `radii` by `reach` times the harmonic mean distance
    /// of its [`OCCLUSION_RAYS`] rays, drawn from `seed`.
    #[allow(clippy::too_many_arguments, reason = "the stage's inputs, named apart")]
    pub fn bound(
        &self,
        gpu: &Gpu,
        gather: &GatherTransfer,
        (bvh, scene, mats): (&Bvh, &GpuScene, &GpuMaterials),
        sites: &Sites,
        radii: &mut Radii,
        reach: f32,
        seed: u32,
    ) -> Result<OcclusionStats> {
        let bounded = gpu.storage_init("occlusion: bounded radii", &[0u32])?;
        // The radii as they were: the gap fill's caps (src/solve/coverage.rs).
        let caps = gpu.storage("radii before the occlusion bound", radii.buffer.size())?;
        let mut enc = gpu.encoder("occlusion: keep the radii");
        enc.copy_buffer_to_buffer(&radii.buffer, 0, &caps, 0, radii.buffer.size());
        gpu.submit(enc);
        radii.caps = Some(caps);
        let m = OCCLUSION_RAYS;
        let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
        gather.trace_sites(
            gpu,
            (bvh, scene, &mats.flags),
            sites,
            (m, seed ^ OCCLUSION_SEED_SALT),
            false,
            "occlusion radius",
            |enc, chunk, (first, rows)| {
                let params = gpu.uniform(
                    "occlusion params",
                    &OcclusionParams {
                        first_site: first,
                        sites: rows,
                        rays_per_site: m,
                        reach,
                    },
                );
                let bg = self.stage.bind(
                    gpu,
                    &[
                        ("params", params.as_entire_binding()),
                        ("hits", chunk.hits.as_entire_binding()),
                        ("radii", radii.buffer.as_entire_binding()),
                        ("bounded", bounded.as_entire_binding()),
                    ],
                )?;
                let mut pass = enc.begin_compute_pass(&Default::default());
                self.bound
                    .dispatch(&mut pass, &bg, rows.div_ceil(64), max_dim);
                Ok(())
            },
        )?;
        Ok(OcclusionStats {
            reach,
            rays: sites.count as u64 * m as u64,
            bounded_elements: gpu.read::<u32>(&bounded, 1)?[0],
        })
    }
}
