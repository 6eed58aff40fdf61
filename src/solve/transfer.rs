//! The transfer matrix (method.md M5). The pairwise estimator (wgsl/transfer_pairwise.wgsl)
//! is built here: a dense scalar matrix G (R = rho_i G_ij), stored as bands of rows, each
//! band one buffer within the storage-binding limit; for phi_L its near pairs are summed
//! by quadrature over the support instead ([`NearField`], wgsl/transfer_near.wgsl). The
//! gather estimator (wgsl/gather.wgsl and the ray, surface and basis stages) stores sparse
//! rows, in chunks of rows that each fit one binding.

use super::bases::Basis;
use super::centroids::Sites;
use crate::bvh::Bvh;
use crate::gpu::Gpu;
use crate::gpu_scene::GpuScene;
use crate::trace::Traversal;
use crate::{Error, Result};
use bytemuck::{Pod, Zeroable};

/// Keep in sync with wgsl/transfer_pairwise.wgsl `PairwiseParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct PairwiseParams {
    count: u32,
    first_row: u32,
    rows: u32,
    /// The near field's reach (0: none), see [`NearField`].
    reach: f32,
}

/// Keep in sync with wgsl/transfer_near.wgsl `NearParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct NearParams {
    count: u32,
    first_row: u32,
    rows: u32,
    end_point: u32,
    capacity: u32,
    point_area: f32,
    reach: f32,
    first_point: u32,
}

/// Visibility rays a row of the near field traces per dispatch, about.
const NEAR_RAYS_PER_DISPATCH: f32 = 180.0;

/// Points per dispatch of the near field for n elements of m neighbours and a reach of
/// `reach` alpha-dot: a row's reach covers about reach^2 m of the n element shares, so a
/// range of 180 n / (reach^2 m) points (2n at m = 10 and reach 3) holds about 180 in reach,
/// a visibility ray each, whatever n and m. wgsl/transfer_near.wgsl says why the ranges are
/// bounded: an invocation loops over its range and traces each ray in it, and llvmpipe ends
/// every loop of an invocation after 65,535 iterations (`Gpu::loop_limit`); at m = 32 the
/// ranges of 2n points were cut short on the Cornell box at 2,000 elements (pixels down to
/// 0.70 of their light).
fn near_points_per_dispatch(n: u32, neighbors: u32, reach: f32) -> u32 {
    let share = (reach * reach).max(1.0) * neighbors.max(1) as f32;
    ((NEAR_RAYS_PER_DISPATCH * n as f32 / share) as u32).clamp(64, 4096)
}

/// The pairwise estimator's near field: the pairs (i, j) with j's support within
/// `reach` alpha-dot_i of p_i are summed by quadrature over area-uniform points with the
/// basis at them, instead of as a point source (wgsl/transfer_near.wgsl says why: the
/// point source under-counts close, non-facing pairs along edges, method.md M5). Only for
/// phi_L, whose supports are balls of radius alpha-dot.
pub struct NearField<'a> {
    pub radii: &'a super::radii::Radii,
    /// The quadrature points (the `Sites` layout) and the basis at them.
    pub points: Sites,
    pub values: super::bases::BasisValues,
    /// The sampled surface area over the number of points.
    pub point_area: f32,
    pub reach: f32,
    /// m, the neighbours a radius reaches (the share of points in a row's reach).
    pub neighbors: u32,
}

/// Area-uniform quadrature points per element for the near field. The near field of a row
/// spans about reach^2 m element shares (the ball of reach alpha-dot_i on a plane), so
/// reach^2 m x this many points and visibility rays a row.
pub const NEAR_SAMPLES_PER_ELEMENT: u32 = 8;

/// Near pairs: d_ij + alpha-dot_j <= NEAR_REACH alpha-dot_i.
pub const NEAR_REACH: f32 = 3.0;

impl<'a> NearField<'a> {
    /// `per_element` x n area-uniform points from `seed` and phi_L at them.
    #[allow(clippy::too_many_arguments, reason = "the stage's inputs, named apart")]
    pub fn sample(
        gpu: &Gpu,
        sampler: &super::centroids::CentroidSampler,
        evaluator: &super::bases::BasisEvaluator,
        scene: &GpuScene,
        mats: &crate::gpu_scene::GpuMaterials,
        e: &super::bases::Elements<'a>,
        per_element: u32,
        reach: f32,
        seed: u32,
    ) -> Result<NearField<'a>> {
        let n = e.sites.count;
        let num = n
            .checked_mul(per_element.max(1))
            .ok_or_else(|| Error::Limits(format!("near field: {n} x {per_element} points")))?;
        let capacity = e.basis.capacity(e.neighbors, n);
        let cdf = sampler.cumulative_area(gpu, scene, mats)?;
        let area = super::centroids::CentroidSampler::total_area(gpu, scene, &cdf)?;
        let points = sampler.sample_with(gpu, scene, mats, &cdf, num, seed ^ 0x6e65_6172)?;
        let values = evaluator.evaluate(
            gpu,
            e.basis,
            e.support_grid,
            e.sites,
            e.radii,
            &points.buffer,
            num,
            capacity,
        )?;
        Ok(NearField {
            radii: e.radii,
            points,
            values,
            point_area: area / num as f32,
            reach,
            neighbors: e.neighbors,
        })
    }
}

/// Rows `first_row .. first_row + rows` of the dense matrix, row-major.
pub struct Band {
    pub first_row: u32,
    pub rows: u32,
    pub buffer: wgpu::Buffer,
}

impl Band {
    /// The band's rows (`rows x n`, row-major).
    pub fn download_rows(&self, gpu: &Gpu, n: u32) -> Result<Vec<f32>> {
        gpu.read(&self.buffer, self.rows as usize * n as usize)
    }

    /// A band of rows of n elements from row-major values (`rows x n`).
    pub fn upload_rows(gpu: &Gpu, first_row: u32, n: u32, values: &[f32]) -> Result<Band> {
        Ok(Band {
            first_row,
            rows: (values.len() / (n as usize).max(1)) as u32,
            buffer: gpu.storage_init("pairwise transfer band", values)?,
        })
    }
}

/// The pairwise estimator's matrix G, as bands of rows.
pub struct DenseTransfer {
    pub count: u32,
    pub bands: Vec<Band>,
}

impl DenseTransfer {
    /// The whole matrix, row-major (tests, saved transfers).
    pub fn download(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        let mut out = Vec::with_capacity(self.count as usize * self.count as usize);
        for b in &self.bands {
            out.extend(b.download_rows(gpu, self.count)?);
        }
        Ok(out)
    }
}

/// Rows per band of the dense matrix of `n` elements: what one binding holds, in multiples
/// of 64 (the iteration's workgroup), and few enough that one dispatch stays short.
pub fn band_rows(gpu: &Gpu, n: u32) -> Result<u32> {
    let row_bytes = n as u64 * 4;
    let fit = (gpu.max_binding_bytes() / row_bytes.max(1)) / 64 * 64;
    if fit == 0 {
        return Err(Error::Limits(format!(
            "pairwise transfer: a band of 64 rows of {n} elements needs {:.1} MiB, the adapter allows {:.1} MiB per binding; use --transfer gather",
            (64 * row_bytes) as f64 / 1048576.0,
            gpu.max_binding_bytes() as f64 / 1048576.0
        )));
    }
    Ok(fit
        .min((1u64 << 22) / n.max(1) as u64 / 64 * 64)
        .max(64)
        .min(n.next_multiple_of(64) as u64) as u32)
}

/// Rows per chunk of the gather estimator's matrix: the entries of one chunk (`m` rays of
/// `capacity` entries a row) fit one binding, in multiples of 64 rows (the iteration's
/// workgroup, so chunks index its change buffer apart).
pub fn chunk_rows(gpu: &Gpu, n: u32, m: u32, capacity: u32, basis: Basis) -> Result<u32> {
    let row_bytes = m as u64 * capacity as u64 * 8;
    let Some(rows) = gather_chunk_rows(
        gpu.max_binding_bytes(),
        gpu.caps.gather_rays,
        n,
        m,
        capacity,
    ) else {
        return Err(Error::Limits(format!(
            "gather transfer: 64 rows of {m} rays x {capacity} entries need {:.1} MiB, \
             the adapter allows {:.1} MiB per binding; use fewer --rays{}",
            (64 * row_bytes) as f64 / 1048576.0,
            gpu.max_binding_bytes() as f64 / 1048576.0,
            if basis == Basis::Shepard {
                " or --centroids (phi_S's lists hold every element per ray)"
            } else {
                ""
            }
        )));
    };
    Ok(rows)
}

/// [`chunk_rows`] from the numbers alone: the rows whose entries fit `max_binding`, and at
/// most `max_rays` rays (a watchdog-sized submission, src/gpu/submit.rs), in multiples of
/// 64 rows; None when 64 rows do not fit one binding. src/solve/budget.rs sizes its chunk
/// with this too (with no ray cap, so its figure bounds every cap).
pub fn gather_chunk_rows(
    max_binding: u64,
    max_rays: u64,
    n: u32,
    m: u32,
    capacity: u32,
) -> Option<u32> {
    let m = m.max(1) as u64;
    let fit = max_binding / (m * capacity.max(1) as u64 * 8) / 64 * 64;
    if fit == 0 {
        return None;
    }
    let by_rays = (max_rays / m / 64 * 64).max(64);
    Some(fit.min(by_rays).min(n.next_multiple_of(64) as u64) as u32)
}

/// phi_S's dense rows (`GatherTransfer::build`): (receivers per chunk of R, a multiple of
/// 64 whose n entries a row fit one binding; receivers per batch of rays, whose M x n slots
/// fit one binding and whose rays stay within the submission cap).
pub fn dense_chunk_rows(gpu: &Gpu, n: u32, m: u32) -> Result<(u32, u32)> {
    let binding = gpu.max_binding_bytes();
    dense_rows(binding, gpu.caps.gather_rays, n, m).ok_or_else(|| {
        // Whichever does not fit: 64 rows of n entries, or one receiver's M x n slots.
        let (what, bytes) = if 64 * n as u64 * 8 > binding {
            (format!("64 rows of {n} entries"), 64 * n as u64 * 8)
        } else {
            (
                format!("one receiver's {m} rays x {n} elements"),
                n as u64 * m as u64 * 8,
            )
        };
        Error::Limits(format!(
            "gather transfer (phi_S): {what} need {:.1} MiB, the adapter allows {:.1} MiB per \
             binding; use fewer --rays or --centroids",
            bytes as f64 / 1048576.0,
            binding as f64 / 1048576.0
        ))
    })
}

/// [`dense_chunk_rows`] from the numbers alone (src/solve/budget.rs sizes phi_S's batch
/// with it); None where one receiver's slots do not fit `max_binding`.
pub fn dense_rows(max_binding: u64, max_rays: u64, n: u32, m: u32) -> Option<(u32, u32)> {
    let (row, m) = (n.max(1) as u64 * 8, m.max(1) as u64);
    let chunk = (max_binding / row / 64 * 64).min(n.next_multiple_of(64) as u64);
    let batch = (max_binding / (row * m))
        .min((max_rays / m).max(1))
        .min(chunk);
    (chunk > 0 && batch > 0).then_some((chunk as u32, batch as u32))
}

/// Loop iterations one SIMD group of wgsl/compact_rows.wgsl `compact_main` runs for the
/// rows of `counts` (M rays a row, lists of `capacity` at most), a bound on `merge_main`'s
/// and wgsl/jacobi_sparse.wgsl's too (each row's entries once, and merge_main's table
/// twice): the rays' loop twice, the workgroup's placement (64), and at each ray the
/// longest kept list among the workgroup's 64 rows (its lanes run the inner loop together),
/// once per entry for full lists and twice for sampled ones (the weight's sum and the pick).
pub fn compact_loop_iterations(
    counts: &[u32],
    (m, capacity): (u32, u32),
    lists: GatherLists,
) -> u64 {
    let m = m.max(1) as usize;
    let per_entry = match lists {
        GatherLists::Full => 1,
        GatherLists::Sampled => 2,
    };
    counts
        .chunks(64 * m)
        .map(|group| {
            let longest: u64 = (0..m)
                .map(|ray| {
                    group
                        .chunks(m)
                        .map(|row| row.get(ray).map_or(0, |&c| c.min(capacity)) as u64)
                        .max()
                        .unwrap_or(0)
                })
                .sum();
            (2 * m as u64 + 64).max(128) + per_entry * longest
        })
        .max()
        .unwrap_or(0)
}

/// Stop where the rows of `counts` need more loop iterations than the adapter runs
/// ([`Gpu::loop_limit`]): their copies would end early and R would lose light, silently.
fn compact_loop_check(
    gpu: &Gpu,
    counts: &[u32],
    (m, capacity): (u32, u32),
    lists: GatherLists,
) -> Result<()> {
    if gpu.loop_limit().is_none() {
        return Ok(());
    }
    let needed = compact_loop_iterations(counts, (m, capacity), lists);
    gpu.check_loops(
        needed,
        || format!("gather transfer: packing a row of {m} rays' basis lists takes {needed} loop iterations"),
        |_| "; use fewer --rays".into(),
    )
}

pub struct PairwiseTransfer {
    kernel: Traversal,
    near: Traversal,
}

impl PairwiseTransfer {
    pub fn new(gpu: &Gpu) -> Result<PairwiseTransfer> {
        Ok(PairwiseTransfer {
            kernel: Traversal::tracing(gpu, "transfer_pairwise.wgsl", "pairwise_main")?,
            near: Traversal::tracing(gpu, "transfer_near.wgsl", "near_main")?,
        })
    }

    /// G with every pair a point source (the paper's estimator as it stands).
    pub fn build(
        &self,
        gpu: &Gpu,
        bvh: &Bvh,
        scene: &GpuScene,
        sites: &Sites,
        weights: &wgpu::Buffer,
    ) -> Result<DenseTransfer> {
        self.build_with(gpu, bvh, scene, sites, weights, None)
    }

    /// Record and submit G for every pair of `sites` (n^2 visibility rays through `bvh`),
    /// element j a point source of intensity `weights[j]` (src/solve/integrals.rs), and
    /// with `near` its near pairs by quadrature over j's support instead.
    pub fn build_with(
        &self,
        gpu: &Gpu,
        bvh: &Bvh,
        scene: &GpuScene,
        sites: &Sites,
        weights: &wgpu::Buffer,
        near: Option<&NearField<'_>>,
    ) -> Result<DenseTransfer> {
        let n = sites.count;
        let row_bytes = n as u64 * 4;
        let per_band = band_rows(gpu, n)?;
        let (stage, kernel) = self.kernel.for_tree(gpu, bvh)?;
        let (near_stage, near_kernel) = self.near.for_tree(gpu, bvh)?;
        let no_radii;
        let radii = match near {
            Some(f) => &f.radii.buffer,
            None => {
                no_radii = gpu.storage("no radii", 16)?;
                &no_radii
            }
        };
        let reach = near.map_or(0.0, |f| f.reach);
        let mut bands = Vec::new();
        let mut first = 0u32;
        while first < n {
            let rows = per_band.min(n - first);
            let buffer = gpu.storage("pairwise transfer band", rows as u64 * row_bytes)?;
            let params = gpu.uniform(
                "pairwise params",
                &PairwiseParams {
                    count: n,
                    first_row: first,
                    rows,
                    reach,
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
                        ("weights", weights.as_entire_binding()),
                        ("g", buffer.as_entire_binding()),
                        ("radii", radii.as_entire_binding()),
                    ],
                ]
                .concat(),
            )?;
            let mut near_bgs = Vec::new();
            if let Some(f) = near {
                let step = near_points_per_dispatch(n, f.neighbors, f.reach);
                let mut first_point = 0u32;
                while first_point < f.points.count {
                    let params = gpu.uniform(
                        "near-field params",
                        &NearParams {
                            count: n,
                            first_row: first,
                            rows,
                            end_point: (first_point + step).min(f.points.count),
                            capacity: f.values.capacity,
                            point_area: f.point_area,
                            reach: f.reach,
                            first_point,
                        },
                    );
                    near_bgs.push(
                        near_stage.bind(
                            gpu,
                            &[
                                &bvh.trace_bindings()[..],
                                &[
                                    ("params", params.as_entire_binding()),
                                    ("positions", scene.positions.as_entire_binding()),
                                    ("sites", sites.buffer.as_entire_binding()),
                                    ("radii", f.radii.buffer.as_entire_binding()),
                                    ("points", f.points.buffer.as_entire_binding()),
                                    ("entries", f.values.entries.as_entire_binding()),
                                    ("counts", f.values.counts.as_entire_binding()),
                                    ("g", buffer.as_entire_binding()),
                                ],
                            ]
                            .concat(),
                        )?,
                    );
                    first_point += step;
                }
            }
            let mut enc = gpu.encoder("pairwise transfer");
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                let groups = (rows as u64 * n as u64).div_ceil(64) as u32;
                kernel.dispatch(
                    &mut pass,
                    &bg,
                    groups,
                    gpu.limits.max_compute_workgroups_per_dimension,
                );
            }
            for near_bg in &near_bgs {
                // After the point sources (they zero the near pairs these passes add to),
                // the point ranges in order (deterministic sums).
                let mut pass = enc.begin_compute_pass(&Default::default());
                near_kernel.dispatch(
                    &mut pass,
                    near_bg,
                    rows.div_ceil(64),
                    gpu.limits.max_compute_workgroups_per_dimension,
                );
            }
            gpu.submit(enc);
            bands.push(Band {
                first_row: first,
                rows,
                buffer,
            });
            first += rows;
        }
        Ok(DenseTransfer { count: n, bands })
    }
}

/// Receivers per chunk of [`GatherTransfer::emission`] for M rays each among n: a ray
/// buffer (32 bytes a slot) within one binding, and at most 2^20 rays per submission
/// (src/solve/budget.rs counts the same chunk).
pub fn emission_chunk_rows(max_binding: u64, m: u32, n: u32) -> u32 {
    let m = m.max(1);
    let by_binding = (max_binding / (32 * m as u64)).min(u32::MAX as u64) as u32;
    by_binding.min((1u32 << 20) / m).max(1).min(n.max(1))
}

/// Mixed into the gather rays' seed ("gath"), as the near field's points mix in "near".
const GATHER_SEED_SALT: u32 = 0x6761_7468;

/// Keep in sync with wgsl/shared/gather_params.wgsl `GatherParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct GatherParams {
    receivers: u32,
    rays_per_receiver: u32,
    seed: u32,
    first_receiver: u32,
}

/// Rows `first_row .. first_row + rows` of the gather estimator's matrix, packed
/// (wgsl/compact_rows.wgsl): local row i is `entries[spans[i].0 ..][.. spans[i].1]`, the
/// (element, phi) lists of the basis at its M rays' hits, their repeated elements mostly
/// merged (`merge_main`, then moved to a buffer of their own size by wgsl/repack_rows.wgsl;
/// without it, the lists one after another in ray order). phi_S's full lists are summed
/// into dense rows instead: n entries a row, element k at k (`dense_main`).
pub struct SparseChunk {
    pub first_row: u32,
    pub rows: u32,
    /// Entries kept per ray at most: the lists' `Basis::capacity`, or 1 for
    /// [`GatherLists::Sampled`] (whose entry weighs the whole list).
    pub capacity: u32,
    /// Elements at each ray's hit, slot q = i * M + r (`u32`; more than `capacity`: the list
    /// was cut to `capacity`). For the statistics and saved transfers.
    pub counts: wgpu::Buffer,
    /// The rows' entries, `[u32; 2]` (element, bitcast phi) each.
    pub entries: wgpu::Buffer,
    /// (start, length) in `entries` per row, `[u32; 2]`.
    pub spans: wgpu::Buffer,
    /// Entries in the chunk's rows (the sum of the span lengths).
    pub nonzeros: u64,
}

/// What the gather estimator keeps of the basis list at each ray's hit
/// (`--gather-lists`; wgsl/compact_rows.wgsl).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum GatherLists {
    /// Every element with phi > 0 there, with its phi (about 8 entries for phi_L, m = 10).
    #[default]
    Full,
    /// One element, drawn with probability phi, with weight sum phi: unbiased, R and the
    /// Jacobi's reads about 9x smaller than the full lists before their rows were merged, a
    /// little more noise (BENCHMARKS.md).
    Sampled,
}

impl GatherLists {
    /// Entries a ray keeps at most, of `capacity` in its list.
    pub fn kept_per_ray(self, capacity: u32) -> u32 {
        match self {
            GatherLists::Full => capacity,
            GatherLists::Sampled => capacity.min(1),
        }
    }
}

/// Keep in sync with wgsl/compact_rows.wgsl `CompactParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct CompactParams {
    rows: u32,
    rays_per_receiver: u32,
    capacity: u32,
    sampled: u32,
    first_slot: u32,
    seed: u32,
    /// `dense_main`: the batch's first row in its chunk.
    row_offset: u32,
    pad: u32,
}
const _: () = assert!(std::mem::size_of::<CompactParams>() == 32);

/// Keep in sync with wgsl/repack_rows.wgsl `RepackParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct RepackParams {
    rows: u32,
    pad: [u32; 3],
}
const _: () = assert!(std::mem::size_of::<RepackParams>() == 16);

/// The gather estimator's rows, in chunks that each fit one storage binding.
pub struct SparseTransfer {
    pub count: u32,
    pub rays_per_receiver: u32,
    /// The rays' seed: [`GatherTransfer::emission`] traces the same rays again.
    pub seed: u32,
    /// H and S for the materials and environment the matrix was built with
    /// (`GatherTransfer::build` finds them on the way); the solve moves them to
    /// `SolvedScene::gathered`.
    pub emission: Option<GatheredLight>,
    pub chunks: Vec<SparseChunk>,
    /// Ray slots whose hit was covered by more elements than `capacity` (the rest dropped).
    pub overflows: u64,
    /// Stored (element, phi) entries over all rows.
    pub nonzeros: u64,
}

/// What the gather rays find where they land (wgsl/gather_emission.wgsl), `[f32; 4]` per
/// element: the emitters' light H (E = pi L_e at the hits) and the environment's S (pi
/// L_env where they miss), each (1 / M) sum over the element's rays.
pub struct GatheredLight {
    pub emitted: wgpu::Buffer,
    pub environment: wgpu::Buffer,
}

impl GatheredLight {
    fn new(gpu: &Gpu, n: u32) -> Result<GatheredLight> {
        Ok(GatheredLight {
            emitted: gpu.storage("gathered emission", n as u64 * 16)?,
            environment: gpu.storage("gathered environment light", n as u64 * 16)?,
        })
    }
}

/// The gather estimator (method.md M5): wgsl/gather.wgsl, trace, surfaces, basis; and the
/// emission its rays find (wgsl/gather_emission.wgsl).
pub struct GatherTransfer {
    stage: std::sync::Arc<crate::gpu::kernel::Stage>,
    rays: crate::gpu::kernel::Kernel,
    queries: crate::gpu::kernel::Kernel,
    /// wgsl/gather_emission.wgsl, per the scene's material features.
    emission: crate::gpu::kernel::MaterialKernel,
    compact_stage: std::sync::Arc<crate::gpu::kernel::Stage>,
    compact: crate::gpu::kernel::Kernel,
    merge: crate::gpu::kernel::Kernel,
    repack: (
        std::sync::Arc<crate::gpu::kernel::Stage>,
        crate::gpu::kernel::Kernel,
    ),
    /// Whether a row's repeated elements are merged (wgsl/compact_rows.wgsl `merge_main`);
    /// off only where a test reads the rows ray by ray.
    merge_rows: bool,
    caster: crate::trace::RayCaster,
    evaluator: super::bases::BasisEvaluator,
    /// The environment map's draws, S's second technique (src/solve/environment.rs).
    pub environment: super::environment::EnvironmentSampler,
}

/// The buffers of one chunk of gather rays (`rows` receivers x M rays), made once per
/// build and filled again by every chunk. The queue runs the chunks in order, so a chunk
/// needs no wait for the one before it, and one chunk's worth is alive however many
/// chunks there are (the memory preflight's "a chunk of gather rays").
struct GatherScratch {
    rays: wgpu::Buffer,
    hits: wgpu::Buffer,
    surfaces: wgpu::Buffer,
    /// The hits as basis queries (the Site layout), or a placeholder where nothing
    /// evaluates the basis (`GatherTransfer::emission`).
    queries: wgpu::Buffer,
}

impl GatherScratch {
    fn new(gpu: &Gpu, rows: u32, m: u32, queries: bool) -> Result<GatherScratch> {
        let slots = rows as u64 * m as u64;
        Ok(GatherScratch {
            rays: gpu.storage("gather rays", slots * 32)?,
            hits: gpu.storage("gather hits", slots * 16)?,
            surfaces: gpu.storage("gather surfaces", slots * 16)?,
            queries: gpu.storage("gather queries", if queries { slots * 80 } else { 80 })?,
        })
    }
}

/// One chunk of receivers' gather rays, traced: the buffers wgsl/gather.wgsl and the
/// caster filled (slot q = local receiver * M + ray).
pub(crate) struct TracedChunk {
    params: wgpu::Buffer,
    rays: wgpu::Buffer,
    pub(crate) hits: wgpu::Buffer,
    surfaces: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    slots: u64,
}

impl GatherTransfer {
    pub fn new(gpu: &Gpu) -> Result<GatherTransfer> {
        let stage = crate::gpu::kernel::Stage::new(gpu, "gather.wgsl")?;
        let compact_stage = crate::gpu::kernel::Stage::new(gpu, "compact_rows.wgsl")?;
        Ok(GatherTransfer {
            compact: compact_stage.kernel(gpu, "compact_main"),
            merge: compact_stage.kernel(gpu, "merge_main"),
            merge_rows: true,
            repack: {
                let stage = crate::gpu::kernel::Stage::new(gpu, "repack_rows.wgsl")?;
                let kernel = stage.kernel(gpu, "repack_main");
                (stage, kernel)
            },
            compact_stage,
            rays: stage.kernel(gpu, "rays_main"),
            queries: stage.kernel(gpu, "queries_main"),
            stage,
            emission: crate::gpu::kernel::MaterialKernel::new(
                gpu,
                "gather_emission.wgsl",
                "gather_emission_main",
            )?,
            caster: crate::trace::RayCaster::new(gpu)?,
            evaluator: super::bases::BasisEvaluator::new(gpu)?,
            environment: super::environment::EnvironmentSampler::new(gpu)?,
        })
    }

    /// This estimator with its rows' repeated elements merged or not (on by default): the
    /// unmerged rows keep each ray's basis list in turn, which tests read ray by ray. Merged,
    /// phi_S's full lists become dense rows (`dense_main`).
    pub fn with_merged_rows(mut self, merge: bool) -> GatherTransfer {
        self.merge_rows = merge;
        self
    }

    /// Record wgsl/gather.wgsl `rays_main` for receivers `first .. first + rows` into
    /// `scratch.rays`: their params and the bind group `queries_main` takes too.
    fn encode_rays(
        &self,
        gpu: &Gpu,
        enc: &mut wgpu::CommandEncoder,
        (scene, material_flags, sites): (&GpuScene, &wgpu::Buffer, &Sites),
        scratch: &GatherScratch,
        (m, seed): (u32, u32),
        (first, rows): (u32, u32),
    ) -> Result<(wgpu::Buffer, wgpu::BindGroup)> {
        let params = gpu.uniform(
            "gather params",
            &GatherParams {
                receivers: rows,
                rays_per_receiver: m,
                // Apart from the centroids' stream of `seed`: ray slot g would otherwise
                // draw the numbers that placed centroid g, tying a ray's direction to where
                // another element lies.
                seed: seed ^ GATHER_SEED_SALT,
                first_receiver: first,
            },
        );
        let bind_group = self.stage.bind(
            gpu,
            &[
                ("params", params.as_entire_binding()),
                ("positions", scene.positions.as_entire_binding()),
                ("sites", sites.buffer.as_entire_binding()),
                ("material_flags", material_flags.as_entire_binding()),
                ("rays", scratch.rays.as_entire_binding()),
                ("hits", scratch.hits.as_entire_binding()),
                ("surfaces", scratch.surfaces.as_entire_binding()),
                ("queries", scratch.queries.as_entire_binding()),
            ],
        )?;
        let slots = rows as u64 * m as u64;
        let mut pass = enc.begin_compute_pass(&Default::default());
        self.rays.dispatch(
            &mut pass,
            &bind_group,
            slots.div_ceil(64) as u32,
            gpu.limits.max_compute_workgroups_per_dimension,
        );
        drop(pass);
        Ok((params, bind_group))
    }

    /// Record the rays of receivers `first .. first + rows` (M each, from `seed`: the same
    /// rays however the rows are chunked), their closest hits and, with `with_surfaces`,
    /// the surfaces there (the chunk's `surfaces` hold stale values otherwise).
    #[allow(clippy::too_many_arguments, reason = "the rays' inputs, named apart")]
    fn trace_chunk(
        &self,
        gpu: &Gpu,
        enc: &mut wgpu::CommandEncoder,
        bvh: &Bvh,
        scene: &GpuScene,
        material_flags: &wgpu::Buffer,
        sites: &Sites,
        scratch: &GatherScratch,
        (m, seed): (u32, u32),
        (first, rows): (u32, u32),
        with_surfaces: bool,
    ) -> Result<TracedChunk> {
        let slots = rows as u64 * m as u64;
        let (rays, hits, surfaces) = (
            scratch.rays.clone(),
            scratch.hits.clone(),
            scratch.surfaces.clone(),
        );
        let (params, bind_group) = self.encode_rays(
            gpu,
            enc,
            (scene, material_flags, sites),
            scratch,
            (m, seed),
            (first, rows),
        )?;
        // A receiver's rays share their origin and neighbouring strata: four a walk.
        self.caster.encode_closest_in(
            gpu,
            enc,
            bvh,
            (&rays, &hits),
            (0, slots),
            crate::trace::Walk::Four,
            None,
        )?;
        if with_surfaces {
            self.caster
                .encode_surface(gpu, enc, scene, &hits, &surfaces, slots)?;
        }
        Ok(TracedChunk {
            params,
            rays,
            hits,
            surfaces,
            bind_group,
            slots,
        })
    }

    /// The gather rays of every receiver of `sites`, `m` each from `seed`, as `build` casts
    /// them (ray r of receiver i at i * m + r; 32 bytes a ray), recorded but not traced:
    /// `gpurad bench` traces them beside the peers. One chunk, so `sites.count * m` rays
    /// must fit one binding.
    pub fn transfer_rays(
        &self,
        gpu: &Gpu,
        scene: &GpuScene,
        material_flags: &wgpu::Buffer,
        sites: &Sites,
        (m, seed): (u32, u32),
    ) -> Result<wgpu::Buffer> {
        let rows = sites.count;
        // rays_main writes the rays alone: the other buffers of its bindings as placeholders.
        let scratch = GatherScratch {
            rays: gpu.storage("transfer rays", rows as u64 * m as u64 * 32)?,
            hits: gpu.storage("transfer rays: hits (unused)", 16)?,
            surfaces: gpu.storage("transfer rays: surfaces (unused)", 16)?,
            queries: gpu.storage("transfer rays: queries (unused)", 80)?,
        };
        let mut enc = gpu.encoder("transfer rays");
        self.encode_rays(
            gpu,
            &mut enc,
            (scene, material_flags, sites),
            &scratch,
            (m, seed),
            (0, rows),
        )?;
        gpu.submit(enc);
        Ok(scratch.rays)
    }

    /// Record wgsl/gather_emission.wgsl for a traced chunk of `rows` receivers: their
    /// rows of H and S in `gathered`, with `scene`'s environment.
    #[allow(
        clippy::too_many_arguments,
        reason = "the chunk's buffers and the materials, named apart"
    )]
    fn encode_emission(
        &self,
        gpu: &Gpu,
        enc: &mut wgpu::CommandEncoder,
        scene: &GpuScene,
        mats: &crate::gpu_scene::GpuMaterials,
        t: &TracedChunk,
        (sites, rows): (&Sites, u32),
        gathered: &GatheredLight,
    ) -> Result<()> {
        let [mat0, mat1, mat2, mat3] = mats.bindings();
        let [env0, env1] = scene.environment.bindings();
        let emission = self.emission.get(gpu, mats.features)?;
        let bg = emission.stage.bind(
            gpu,
            &[
                ("params", t.params.as_entire_binding()),
                ("material_ids", scene.material_ids.as_entire_binding()),
                mat0,
                mat1,
                mat2,
                mat3,
                ("rays", t.rays.as_entire_binding()),
                ("hits", t.hits.as_entire_binding()),
                ("surfaces", t.surfaces.as_entire_binding()),
                ("gathered", gathered.emitted.as_entire_binding()),
                env0,
                env1,
                (
                    "environment_light",
                    gathered.environment.as_entire_binding(),
                ),
                ("sites", sites.buffer.as_entire_binding()),
                ("cdf", scene.environment.cdf.as_entire_binding()),
            ],
        )?;
        let mut pass = enc.begin_compute_pass(&Default::default());
        emission.dispatch(
            &mut pass,
            &bg,
            rows.div_ceil(64),
            gpu.limits.max_compute_workgroups_per_dimension,
        );
        Ok(())
    }

    /// H_i and S_i per element: the emission the gather rays of `build` with this
    /// `rays_per_receiver` and `seed` find where they land, evaluated from `mats`, and the
    /// environment's light where they miss (wgsl/gather_emission.wgsl). The rays are traced again rather than kept, so that
    /// relighting with other emission strengths, or a saved transfer, gets H for its own
    /// materials without storing the hits.
    #[allow(
        clippy::too_many_arguments,
        reason = "the estimator's inputs, named apart"
    )]
    pub fn emission(
        &self,
        gpu: &Gpu,
        bvh: &Bvh,
        scene: &GpuScene,
        mats: &crate::gpu_scene::GpuMaterials,
        sites: &Sites,
        rays_per_receiver: u32,
        seed: u32,
    ) -> Result<GatheredLight> {
        let m = rays_per_receiver.max(1);
        let gathered = GatheredLight::new(gpu, sites.count)?;
        self.trace_sites(
            gpu,
            (bvh, scene, &mats.flags),
            sites,
            (m, seed),
            true,
            "gathered emission",
            |enc, t, (_, rows)| {
                self.encode_emission(gpu, enc, scene, mats, t, (sites, rows), &gathered)
            },
        )?;
        self.environment
            .add(gpu, bvh, scene, sites, m, seed, &gathered.environment)?;
        Ok(gathered)
    }

    /// Trace the gather rays of every site (`m` each from `seed`, as [`GatherTransfer::build`]
    /// makes them) in chunks of [`emission_chunk_rows`], and let `each` record what reads a
    /// chunk's hits (receivers `first .. first + rows`) into the chunk's submission; the
    /// surfaces at the hits too where `with_surfaces` (the occlusion bound reads the
    /// distances alone).
    #[allow(clippy::type_complexity, reason = "the scene's buffers, named apart")]
    #[allow(clippy::too_many_arguments, reason = "the rays' inputs, named apart")]
    pub(crate) fn trace_sites(
        &self,
        gpu: &Gpu,
        (bvh, scene, material_flags): (&Bvh, &GpuScene, &wgpu::Buffer),
        sites: &Sites,
        (m, seed): (u32, u32),
        with_surfaces: bool,
        label: &str,
        mut each: impl FnMut(&mut wgpu::CommandEncoder, &TracedChunk, (u32, u32)) -> Result<()>,
    ) -> Result<()> {
        let n = sites.count;
        let per_chunk = emission_chunk_rows(gpu.max_binding_bytes(), m, n);
        let scratch = GatherScratch::new(gpu, per_chunk, m, false)?;
        let mut first = 0u32;
        while first < n {
            let rows = per_chunk.min(n - first);
            let mut enc = gpu.encoder(label);
            let t = self.trace_chunk(
                gpu,
                &mut enc,
                bvh,
                scene,
                material_flags,
                sites,
                &scratch,
                (m, seed),
                (first, rows),
                with_surfaces,
            )?;
            each(&mut enc, &t, (first, rows))?;
            gpu.submit(enc);
            first += rows;
        }
        Ok(())
    }

    /// wgsl/compact_rows.wgsl's bind group (every entry point's) for `params`, over the
    /// basis `values` at a batch of rays' hits and the rows they fill.
    fn compact_bind(
        &self,
        gpu: &Gpu,
        params: &CompactParams,
        values: &super::bases::BasisValues,
        (packed, spans, placed): (&wgpu::Buffer, &wgpu::Buffer, &wgpu::Buffer),
    ) -> Result<wgpu::BindGroup> {
        let params = gpu.uniform("compact params", params);
        self.compact_stage.bind(
            gpu,
            &[
                ("params", params.as_entire_binding()),
                ("counts", values.counts.as_entire_binding()),
                ("padded", values.entries.as_entire_binding()),
                ("packed", packed.as_entire_binding()),
                ("spans", spans.as_entire_binding()),
                ("placed", placed.as_entire_binding()),
            ],
        )
    }

    /// Pack one chunk's padded basis lists into its rows' spans (wgsl/compact_rows.wgsl),
    /// all or one sampled per ray as `lists` says, in room for `kept` entries (the
    /// chunk's `nonzeros` until `build` counts the merged rows), and merge each row's
    /// repeated elements where `merge_rows`.
    fn compact(
        &self,
        gpu: &Gpu,
        values: super::bases::BasisValues,
        (first, rows): (u32, u32),
        (m, seed): (u32, u32),
        lists: GatherLists,
        kept: u64,
    ) -> Result<SparseChunk> {
        let entries = gpu.storage("gather rows", kept.max(1) * 8)?;
        let spans = gpu.storage("gather row spans", rows as u64 * 8)?;
        let placed = gpu.storage_init("gather rows placed", &[0u32])?;
        let bg = self.compact_bind(
            gpu,
            &CompactParams {
                rows,
                rays_per_receiver: m,
                capacity: values.capacity,
                sampled: (lists == GatherLists::Sampled) as u32,
                first_slot: first * m,
                // The pick draws from the rays' own streams (number 2 of each).
                seed: seed ^ GATHER_SEED_SALT,
                row_offset: 0,
                pad: 0,
            },
            &values,
            (&entries, &spans, &placed),
        )?;
        let mut enc = gpu.encoder("compact rows");
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            self.compact.dispatch(
                &mut pass,
                &bg,
                rows.div_ceil(64),
                gpu.limits.max_compute_workgroups_per_dimension,
            );
            if self.merge_rows {
                self.merge.dispatch(
                    &mut pass,
                    &bg,
                    rows.div_ceil(64),
                    gpu.limits.max_compute_workgroups_per_dimension,
                );
            }
        }
        gpu.submit(enc);
        Ok(SparseChunk {
            first_row: first,
            rows,
            capacity: lists.kept_per_ray(values.capacity),
            counts: values.counts,
            entries,
            spans,
            nonzeros: kept,
        })
    }

    /// Record and submit the gather rays of receivers `first .. first + rows` (M each), their
    /// hits as basis queries in `scratch.queries`, and the emission they find into
    /// `gathered`.
    #[allow(clippy::too_many_arguments, reason = "the rays' inputs, named apart")]
    fn trace_queries(
        &self,
        gpu: &Gpu,
        (bvh, scene, mats): (&Bvh, &GpuScene, &crate::gpu_scene::GpuMaterials),
        sites: &Sites,
        scratch: &GatherScratch,
        (m, seed): (u32, u32),
        (first, rows): (u32, u32),
        gathered: &GatheredLight,
    ) -> Result<()> {
        let mut enc = gpu.encoder("gather");
        let t = self.trace_chunk(
            gpu,
            &mut enc,
            bvh,
            scene,
            &mats.flags,
            sites,
            scratch,
            (m, seed),
            (first, rows),
            true,
        )?;
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            self.queries.dispatch(
                &mut pass,
                &t.bind_group,
                (t.slots as u32).div_ceil(64),
                gpu.limits.max_compute_workgroups_per_dimension,
            );
        }
        self.encode_emission(gpu, &mut enc, scene, mats, &t, (sites, rows), gathered)?;
        gpu.submit(enc);
        Ok(())
    }

    /// phi_S's dense rows of receivers `first .. first + rows`: n entries a row, element k at
    /// k, nothing to merge or repack. Their rays run in batches of `batch` receivers, each
    /// traced, evaluated into `padded` (wgsl/basis_eval.wgsl `shepard_dense_main`, every
    /// element in its slot) and summed into its rows (wgsl/compact_rows.wgsl `dense_main`),
    /// so the rows (n entries) need not fit one binding with their rays' slots (M n each).
    #[allow(clippy::too_many_arguments, reason = "the chunk's inputs, named apart")]
    fn dense_chunk(
        &self,
        gpu: &Gpu,
        tree: (&Bvh, &GpuScene, &crate::gpu_scene::GpuMaterials),
        e: &super::bases::Elements<'_>,
        (scratch, padded, gathered): (&GatherScratch, &wgpu::Buffer, &GatheredLight),
        (first, rows, batch): (u32, u32, u32),
        (m, seed): (u32, u32),
    ) -> Result<SparseChunk> {
        let n = e.sites.count;
        let nonzeros = rows as u64 * n as u64;
        let entries = gpu.storage("gather rows", nonzeros.max(1) * 8)?;
        let spans = gpu.storage("gather row spans", rows as u64 * 8)?;
        let counts = gpu.storage("basis counts", rows as u64 * m as u64 * 4)?;
        let placed = gpu.storage_init("gather rows placed", &[0u32])?;
        let dense = self.compact_stage.kernel(gpu, "dense_main");
        for off in (0..rows).step_by(batch.max(1) as usize) {
            let b = batch.min(rows - off);
            let slots = b as u64 * m as u64;
            self.trace_queries(
                gpu,
                tree,
                e.sites,
                scratch,
                (m, seed),
                (first + off, b),
                gathered,
            )?;
            let values = self.evaluator.evaluate_shepard_dense_into(
                gpu,
                e.support_grid,
                e.sites,
                e.radii,
                (&scratch.queries, slots as u32),
                padded,
            )?;
            let bg = self.compact_bind(
                gpu,
                &CompactParams {
                    rows: b,
                    rays_per_receiver: m,
                    capacity: n,
                    sampled: 0,
                    first_slot: (first + off) * m,
                    seed: 0,
                    row_offset: off,
                    pad: 0,
                },
                &values,
                (&entries, &spans, &placed),
            )?;
            let mut enc = gpu.encoder("dense rows");
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                dense.dispatch(
                    &mut pass,
                    &bg,
                    (b as u64 * n as u64).div_ceil(64) as u32,
                    gpu.limits.max_compute_workgroups_per_dimension,
                );
            }
            // The batch's counts into the chunk's (statistics and saved transfers).
            enc.copy_buffer_to_buffer(
                &values.counts,
                0,
                &counts,
                off as u64 * m as u64 * 4,
                slots * 4,
            );
            gpu.submit(enc);
        }
        Ok(SparseChunk {
            first_row: first,
            rows,
            capacity: n,
            counts,
            entries,
            spans,
            nonzeros,
        })
    }

    /// Move `c`'s merged rows into a buffer of their own size (wgsl/repack_rows.wgsl), so R
    /// keeps `c.nonzeros` entries rather than the room of the unmerged lists.
    fn repack_chunk(&self, gpu: &Gpu, c: &mut SparseChunk) -> Result<()> {
        let repacked = gpu.storage("gather rows", c.nonzeros.max(1) * 8)?;
        let placed = gpu.storage_init("gather rows repacked", &[0u32])?;
        let params = gpu.uniform(
            "repack params",
            &RepackParams {
                rows: c.rows,
                pad: [0; 3],
            },
        );
        let bg = self.repack.0.bind(
            gpu,
            &[
                ("params", params.as_entire_binding()),
                ("packed", c.entries.as_entire_binding()),
                ("spans", c.spans.as_entire_binding()),
                ("repacked", repacked.as_entire_binding()),
                ("placed", placed.as_entire_binding()),
            ],
        )?;
        let mut enc = gpu.encoder("repack rows");
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            self.repack.1.dispatch(
                &mut pass,
                &bg,
                c.rows.div_ceil(64),
                gpu.limits.max_compute_workgroups_per_dimension,
            );
        }
        gpu.submit(enc);
        c.entries = repacked;
        Ok(())
    }

    /// Record and submit M gather rays per receiver and the basis at their hits, and the
    /// emission they find (H for `mats`, as [`GatherTransfer::emission`] would trace it).
    #[allow(
        clippy::too_many_arguments,
        reason = "the estimator's inputs, named apart"
    )]
    pub fn build(
        &self,
        gpu: &Gpu,
        bvh: &Bvh,
        scene: &GpuScene,
        mats: &crate::gpu_scene::GpuMaterials,
        e: &super::bases::Elements<'_>,
        (rays_per_receiver, lists): (u32, GatherLists),
        seed: u32,
    ) -> Result<SparseTransfer> {
        let (sites, basis) = (e.sites, e.basis);
        let n = sites.count;
        let m = rays_per_receiver.max(1);
        let capacity = basis.capacity(e.neighbors, n);
        // phi_S is global: about every element is at every hit, so its rows are dense, n
        // entries each, summed per element over the rows' rays (wgsl/compact_rows.wgsl
        // `dense_main`) rather than M lists of n packed one after another.
        // (Unmerged rows keep the lists, which tests read ray by ray.)
        let dense = basis == Basis::Shepard && lists == GatherLists::Full && self.merge_rows;
        super::bases::loop_check(gpu, basis, n)?;
        // Receivers per chunk of R, and per batch of rays traced and evaluated at once.
        let (per_chunk, batch) = if dense {
            dense_chunk_rows(gpu, n, m)?
        } else {
            let c = chunk_rows(gpu, n, m, capacity, basis)?;
            (c, c)
        };
        let mut chunks = Vec::new();
        let (mut overflows, mut nonzeros) = (0u64, 0u64);
        let gathered = GatheredLight::new(gpu, n)?;
        let scratch = GatherScratch::new(gpu, batch.min(n), m, true)?;
        // `capacity` slots per ray, filled by every batch's basis evaluation in turn.
        let padded = gpu.storage(
            "basis entries",
            batch.min(n) as u64 * m as u64 * capacity as u64 * 8,
        )?;
        let per_ray = lists.kept_per_ray(capacity);
        // (lists cut at `capacity`, entries kept) of a chunk's counts.
        let tally = |counts: &[u32]| {
            (
                counts.iter().filter(|&&c| c > capacity).count() as u64,
                counts.iter().map(|&c| c.min(per_ray) as u64).sum::<u64>(),
            )
        };
        let mut first = 0u32;
        while first < n {
            let rows = per_chunk.min(n - first);
            let slots = rows as u64 * m as u64;
            if dense {
                chunks.push(self.dense_chunk(
                    gpu,
                    (bvh, scene, mats),
                    e,
                    (&scratch, &padded, &gathered),
                    (first, rows, batch),
                    (m, seed),
                )?);
                nonzeros += rows as u64 * n as u64;
                first += rows;
                continue;
            }
            self.trace_queries(
                gpu,
                (bvh, scene, mats),
                sites,
                &scratch,
                (m, seed),
                (first, rows),
                &gathered,
            )?;
            let values = self.evaluator.evaluate_into(
                gpu,
                basis,
                e.support_grid,
                sites,
                e.radii,
                (&scratch.queries, slots as u32),
                capacity,
                &padded,
            )?;
            let room = match lists {
                // The counts size the packed rows: a readback per chunk (one u32 per ray).
                GatherLists::Full => {
                    let counts: Vec<u32> = gpu.read(&values.counts, slots as usize)?;
                    compact_loop_check(gpu, &counts, (m, capacity), lists)?;
                    let (cut, kept) = tally(&counts);
                    overflows += cut;
                    nonzeros += kept;
                    kept
                }
                // At most one entry per ray: sized before the chunk runs, and recorded
                // without waiting for it.
                GatherLists::Sampled => slots,
            };
            chunks.push(self.compact(gpu, values, (first, rows), (m, seed), lists, room)?);
            first += rows;
        }
        if lists == GatherLists::Sampled {
            // The statistics, once every chunk is recorded: lists cut; and whether the
            // picks ran to the end of their lists (sized only now, not to wait before).
            for c in &chunks {
                let counts: Vec<u32> = gpu.read(&c.counts, c.rows as usize * m as usize)?;
                compact_loop_check(gpu, &counts, (m, capacity), lists)?;
                overflows += tally(&counts).0;
            }
        }
        drop(padded);
        if !dense && (self.merge_rows || lists == GatherLists::Sampled) {
            // The entries the rows hold once merged (the spans' lengths): the statistics,
            // and the size of the buffer the merged rows move to (a readback per chunk).
            nonzeros = 0;
            for c in &mut chunks {
                let spans: Vec<[u32; 2]> = gpu.read(&c.spans, c.rows as usize)?;
                c.nonzeros = spans.iter().map(|s| s[1] as u64).sum();
                nonzeros += c.nonzeros;
                if self.merge_rows {
                    self.repack_chunk(gpu, c)?;
                }
            }
        }
        self.environment
            .add(gpu, bvh, scene, sites, m, seed, &gathered.environment)?;
        if overflows > 0 {
            log::warn!(
                "gather transfer: {overflows} of {} ray hits were covered by more than {capacity} elements; the rest were dropped",
                n as u64 * m as u64
            );
        }
        Ok(SparseTransfer {
            count: n,
            rays_per_receiver: m,
            seed,
            chunks,
            overflows,
            nonzeros,
            emission: Some(gathered),
        })
    }
}
