//! Minimum-separation centroids (method.md M3; the seed paper's validation uses a minimum
//! separation of 3): dart throwing over a pool of area-uniform candidates, decided in
//! parallel rounds that give exactly the sequential result (wgsl/poisson.wgsl), then the
//! kept candidates compacted in order (wgsl/compact_sites.wgsl with wgsl/scan_f32.wgsl).

use super::centroids::{CentroidSampler, ScanF32, Sites};
use crate::bvh::{BuildOptions, BvhBuilder};
use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage};
use crate::gpu_scene::{GpuMaterials, GpuScene};
use crate::trace::Traversal;
use crate::{Error, Result};
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// Keep in sync with wgsl/poisson.wgsl `PoissonParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct PoissonParams {
    count: u32,
    pad0: u32,
    separation: f32,
    pad1: u32,
}

/// Candidates per disk of radius separation/2 that fits in the surface: enough that the
/// pool is close to saturated (each candidate still has to find room).
const CANDIDATES_PER_DISK: f64 = 12.0;
/// The pool's cap: the compaction's f32 prefix sum counts exactly below 2^24.
const MAX_CANDIDATES: u64 = 1 << 23;
/// Rounds per submission between checks of the undecided count.
const ROUNDS_PER_CHECK: u32 = 8;

pub struct PoissonSampler {
    points: super::radii::SitePoints,
    round: Traversal,
    compact: (Arc<Stage>, Kernel, Kernel),
    scan: ScanF32,
}

impl PoissonSampler {
    pub fn new(gpu: &Gpu) -> Result<PoissonSampler> {
        let c = Stage::new(gpu, "compact_sites.wgsl")?;
        Ok(PoissonSampler {
            points: super::radii::SitePoints::new(gpu)?,
            round: Traversal::new(gpu, "poisson.wgsl", "round_main")?,
            compact: (
                c.clone(),
                c.kernel(gpu, "flags_main"),
                c.kernel(gpu, "compact_main"),
            ),
            scan: ScanF32::new(gpu)?,
        })
    }

    /// Sites no closer than `separation` (Euclidean, between sites on the same side of a
    /// surface) from `seed`. Returns the sites and the number of candidates thrown.
    #[allow(
        clippy::too_many_arguments,
        reason = "the sampler's inputs, named apart"
    )]
    pub fn sample(
        &self,
        gpu: &Gpu,
        sampler: &CentroidSampler,
        builder: &BvhBuilder,
        scene: &GpuScene,
        mats: &GpuMaterials,
        separation: f32,
        seed: u32,
    ) -> Result<(Sites, u32)> {
        if !(separation.is_finite() && separation > 0.0) {
            return Err(Error::Limits(format!(
                "--min-separation {separation}: must be a positive distance"
            )));
        }
        // The total face area sizes the pool (one readback of one number).
        let cdf = sampler.cumulative_area(gpu, scene, mats)?;
        let area = CentroidSampler::total_area(gpu, scene, &cdf)? as f64;
        let disk = std::f64::consts::PI * (separation as f64 * 0.5).powi(2);
        let wanted = (CANDIDATES_PER_DISK * area / disk).ceil().max(2.0) as u64;
        if wanted > MAX_CANDIDATES {
            return Err(Error::Limits(format!(
                "--min-separation {separation}: a surface of area {area:.1} needs {wanted} candidates, \
                 more than {MAX_CANDIDATES}; use a larger separation or --centroids"
            )));
        }
        let k = wanted as u32;
        let candidates = sampler.sample_with(gpu, scene, mats, &cdf, k, seed)?;
        // The candidates' tree: points as degenerate triangles, as for the radii.
        let points = gpu.storage("candidate points", k as u64 * 36)?;
        self.points.write(gpu, &candidates, &points)?;
        let tree = builder.build(gpu, &points, k, &BuildOptions::default_preset())?;

        let states = [
            gpu.storage("dart states a", k as u64 * 4)?,
            gpu.storage("dart states b", k as u64 * 4)?,
        ];
        let undecided = gpu.storage("undecided count", 4)?;
        let params = gpu.uniform(
            "poisson params",
            &PoissonParams {
                count: k,
                pad0: 0,
                separation,
                pad1: 0,
            },
        );
        let (stage, kernel) = self.round.for_tree(gpu, &tree)?;
        let mut groups = Vec::new();
        for from in 0..2 {
            let [a, b, c, d, e] = tree.bindings();
            groups.push(stage.bind(
                gpu,
                &[
                    a,
                    b,
                    c,
                    d,
                    e,
                    ("params", params.as_entire_binding()),
                    ("candidates", candidates.buffer.as_entire_binding()),
                    ("state_in", states[from].as_entire_binding()),
                    ("state_out", states[1 - from].as_entire_binding()),
                    ("undecided", undecided.as_entire_binding()),
                ],
            )?);
        }
        let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
        let mut from = 0usize;
        let mut rounds = 0u32;
        loop {
            let mut enc = gpu.encoder("dart throwing");
            for _ in 0..ROUNDS_PER_CHECK {
                enc.clear_buffer(&undecided, 0, None);
                let mut pass = enc.begin_compute_pass(&Default::default());
                kernel.dispatch(&mut pass, &groups[from], k.div_ceil(64), max_dim);
                drop(pass);
                from = 1 - from;
            }
            gpu.submit(enc);
            rounds += ROUNDS_PER_CHECK;
            let left: Vec<u32> = gpu.read(&undecided, 1)?;
            if left[0] == 0 {
                break;
            }
            if rounds > 100_000 {
                return Err(Error::Gpu(format!(
                    "dart throwing: {} candidates still undecided after {rounds} rounds",
                    left[0]
                )));
            }
        }
        log::info!("dart throwing: {k} candidates decided in {rounds} rounds");
        // Compact the kept candidates, in candidate order.
        let flags = gpu.storage("kept flags", k as u64 * 4)?;
        let offsets = gpu.storage("kept offsets", k as u64 * 4)?;
        let sites_max = gpu.storage("poisson sites", k as u64 * 80)?;
        let bg = self.compact.0.bind(
            gpu,
            &[
                ("candidates", candidates.buffer.as_entire_binding()),
                ("state", states[from].as_entire_binding()),
                ("flags", flags.as_entire_binding()),
                ("offsets", offsets.as_entire_binding()),
                ("sites", sites_max.as_entire_binding()),
            ],
        )?;
        let mut enc = gpu.encoder("compact sites");
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            self.compact
                .1
                .dispatch(&mut pass, &bg, k.div_ceil(256), max_dim);
        }
        enc.copy_buffer_to_buffer(&flags, 0, &offsets, 0, k as u64 * 4);
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            self.scan.encode(gpu, &mut pass, &offsets, k)?;
        }
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            self.compact
                .2
                .dispatch(&mut pass, &bg, k.div_ceil(256), max_dim);
        }
        gpu.submit(enc);
        let last = gpu.read_bytes(&offsets, (k as u64 - 1) * 4, 4)?;
        let kept = f32::from_le_bytes([last[0], last[1], last[2], last[3]]) as u32;
        if kept < 2 {
            return Err(Error::Limits(format!(
                "--min-separation {separation}: only {kept} centroid(s) fit; use a smaller separation"
            )));
        }
        // Copy to a buffer of exactly `kept` sites (later stages size by arrayLength).
        let sites = gpu.storage("sites", kept as u64 * 80)?;
        let mut enc = gpu.encoder("poisson sites copy");
        enc.copy_buffer_to_buffer(&sites_max, 0, &sites, 0, kept as u64 * 80);
        gpu.submit(enc);
        Ok((
            Sites {
                count: kept,
                buffer: sites,
            },
            k,
        ))
    }
}
