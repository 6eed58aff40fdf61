//! Coverage-gap fill for phi_L (`--gap-probes`, beyond method.md M3): the nominal radius
//! alpha-dot (the m-th nearest facing centroid) leaves points that no element covers
//! wherever the random sampling left a patch of surface farther from every facing
//! centroid than that centroid's own m-th neighbour. phi_L is undefined there (M4), the
//! render shows magenta, and a gather ray that lands there carries no light.
//!
//! The fill samples probes area-uniform like the centroids, takes the barycentre of each
//! face too small to expect one of them (a small feature, a chair's foot, gets few
//! area-uniform probes or none) and points along the edges of each face of an element's
//! area or more (where a room's walls meet, supports end short of slivers narrower than
//! the probes' spacing), finds the uncovered ones, and grows the radius of each one's
//! nearest facing centroid to [`REACH`] times its distance (wgsl/fill_gaps.wgsl). Covered
//! points stay covered (radii only grow), so one pass leaves no probe uncovered except those
//! beyond [`MAX_GROWTH`] times a radius. Everything after the radii (the support grid, the
//! integrals, R, the render) sees the grown radii: one basis everywhere.
//!
//! | pass | reads | writes |
//! |---|---|---|
//! | centroids.wgsl `sample_main` (geometry only), then `triangle_probes_main` | the centroids' area cdf, the scene | probes |
//! | centroids.wgsl `large_faces_main`, then (their count read back) `edge_probes_main` | the cdf; the list, the scene | the large faces' list; probes |
//! | fill_gaps.wgsl `largest_radius_main` (once) | caps (`Radii::caps`, or radii) | tally (the largest cap) |
//! | coverage_check.wgsl `check_main` | support grid, probes, sites, radii | covered |
//! | fill_gaps.wgsl `fill_main` | site tree, probes, covered, sites, radii, caps | grown, touched, tally |
//! | copy | grown | radii |

use super::centroids::{CentroidSampler, EDGE_POINTS, Sites, TRIANGLE_PROBES};
use super::radii::Radii;
use super::support_grid::SupportGrid;
use crate::Result;
use crate::bvh::Bvh;
use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage};
use crate::gpu_scene::{GpuMaterials, GpuScene};
use crate::trace::Traversal;
use bytemuck::{Pod, Zeroable};

/// Probes per element by default (`--gap-probes`): their spacing is then about a quarter of
/// the centroids' (measured in BENCHMARKS.md, "Filling coverage gaps").
pub const DEFAULT_PROBES: u32 = 16;
/// The grown radius over the distance to the probe: the probe lies inside with K(0.8) =
/// 0.10 of a full weight, and so do the uncovered points around it up to 0.25 of the
/// distance, more than the probes' spacing (the distance is at least the nominal radius,
/// about 1.8 centroid spacings for m = 10).
pub const REACH: f32 = 1.25;
/// A radius grows to at most this many times its nominal value: a gap farther from every
/// facing centroid stays a gap, counted, rather than one element reaching across the
/// scene. The small features of real meshes need up to 8 (GlamVelvetSofa's feet, whose
/// normals few centroids share: at 4, 73 of its 65,568 probes were left and 5 pixels of
/// a 400-pixel render; at 8, none; measured with four fixed points per small face, before
/// one was kept, hence that probe count).
pub const MAX_GROWTH: f32 = 8.0;
/// Probes per batch (80 bytes each, and a flag): within one binding everywhere.
pub const BATCH: u32 = 1 << 18;
/// Keeps the probes' stream apart from the centroids' (the same sampler, another seed).
const PROBE_SEED_SALT: u32 = 0x6761_7073;

/// Keep in sync with wgsl/fill_gaps.wgsl `FillParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct FillParams {
    num_probes: u32,
    num_sites: u32,
    reach: f32,
    max_growth: f32,
}
const _: () = assert!(std::mem::size_of::<FillParams>() == 16);

/// What a fill did (in `--stats` as `gap_fill`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct FillStats {
    /// Probes checked: the area-uniform ones, then [`TRIANGLE_PROBES`] slots per triangle
    /// (the small faces' barycentres) and 3 [`edge_points`](super::centroids::edge_points)
    /// per large face (points along its edges); the other slots, a large face, the back of
    /// a single-sided triangle, a point cut out, the edges' slots past their points, are no
    /// surface and never a gap.
    pub probes: u32,
    /// Probes no element covered at the nominal radii.
    pub gap_probes: u32,
    /// Elements whose radius grew.
    pub grown_elements: u32,
    /// Gap probes left uncovered: no facing centroid, or one beyond [`MAX_GROWTH`].
    pub gap_probes_left: u32,
}

pub struct GapFiller {
    largest: Traversal,
    check: (std::sync::Arc<Stage>, Kernel),
    fill: Traversal,
}

/// A fill in progress: the grown radii and the counts, over any number of probe batches.
struct Growth {
    /// Per probe of a batch, whether an element covers it (reused by every batch).
    covered: wgpu::Buffer,
    grown: wgpu::Buffer,
    touched: wgpu::Buffer,
    tally: wgpu::Buffer,
    probes: u32,
}

impl GapFiller {
    pub fn new(gpu: &Gpu) -> Result<GapFiller> {
        Ok(GapFiller {
            largest: Traversal::new(gpu, "fill_gaps.wgsl", "largest_radius_main")?,
            check: {
                let s = Stage::new(gpu, "coverage_check.wgsl")?;
                (s.clone(), s.kernel(gpu, "check_main"))
            },
            fill: Traversal::new(gpu, "fill_gaps.wgsl", "fill_main")?,
        })
    }

    /// Grow `radii` (phi_L's alpha-dot) so that every one of `per_element x n` probes,
    /// sampled area-uniform from `seed`, the barycentres of the faces that expect fewer
    /// than one of them and points along the edges of those that expect `per_element` or
    /// more, is covered (none when `per_element` is 0). `cdf`: the centroids' cumulative
    /// area where the caller has it (made again otherwise). `grid` is the grid over the
    /// nominal supports; the caller makes it again when [`FillStats::grown_elements`] is not
    /// 0.
    #[allow(clippy::too_many_arguments, reason = "the stage's inputs, named apart")]
    pub fn fill(
        &self,
        gpu: &Gpu,
        (sampler, cdf): (&CentroidSampler, Option<&wgpu::Buffer>),
        scene: &GpuScene,
        mats: &GpuMaterials,
        sites: &Sites,
        radii: &Radii,
        grid: &SupportGrid,
        (per_element, seed): (u32, u32),
    ) -> Result<FillStats> {
        let probes = sites.count.saturating_mul(per_element);
        if probes == 0 {
            return Ok(FillStats::default());
        }
        let cdf = match cdf {
            Some(c) => c.clone(),
            None => sampler.cumulative_area(gpu, scene, mats)?,
        };
        let fixed = scene.num_tris.saturating_mul(TRIANGLE_PROBES);
        // One buffer for every batch's probes: the queue runs the batches in order, and a
        // buffer per batch could all be alive at once (none is waited for).
        // The edges' slots: at most the area probes' count, or the fewest points an edge
        // gets on each of at most n faces.
        let edge_slots = sites.count.saturating_mul(3 * EDGE_POINTS.0);
        let batch_probes = probes.max(fixed).max(edge_slots).min(BATCH);
        let out = gpu.storage("gap fill probes", batch_probes as u64 * 80)?;
        let covered = gpu.storage("gap fill: covered probes", batch_probes as u64 * 4)?;
        let mut growth = Growth::new(gpu, sites, radii, covered)?;
        self.largest_radius(gpu, (sites, radii), &out, &growth)?;
        let mut batch = 0u32;
        while growth.probes < probes {
            let here = (probes - growth.probes).min(BATCH);
            // Each batch draws from its own seed: the sampler numbers its points from 0.
            let batch_seed = (seed ^ PROBE_SEED_SALT).wrapping_add(batch.wrapping_mul(0x9e37_79b9));
            let points = sampler.probes_into(gpu, (scene, mats, &cdf), (here, batch_seed), &out)?;
            self.grow(gpu, (sites, radii, grid), &points, &mut growth)?;
            batch += 1;
        }
        // Then the small faces' barycentres: small features that the area-uniform probes
        // miss (BATCH is a multiple of TRIANGLE_PROBES, so batches start at a triangle).
        for (first, here) in crate::gpu::submit::ranges(fixed, BATCH as u64) {
            let points = sampler.triangle_probes_into(
                gpu,
                (scene, mats, &cdf),
                (first / TRIANGLE_PROBES, here, probes),
                &out,
            )?;
            self.grow(gpu, (sites, radii, grid), &points, &mut growth)?;
        }
        // And points along the edges of the faces of an element's area or more, where
        // slivers between boundaries are: at most n faces expect per_element probes or more
        // (their expectations sum to n x per_element), listed first. Their count is read
        // back to size the edges' batches: a fine mesh lists none, and a dispatch over the
        // n faces that could be would be EDGE_SLOTS n mostly empty slots (a wait for the
        // batches before it, which the fill's counts wait for at its end anyway).
        let capacity = sites.count;
        let list = gpu.storage_init("gap fill: large faces", &vec![0u32; capacity as usize + 1])?;
        sampler.large_faces_into(
            gpu,
            (scene, mats, &cdf),
            (probes, per_element, capacity),
            &list,
        )?;
        let listed = gpu.read::<u32>(&list, 1)?[0].min(capacity);
        let edge_points = super::centroids::edge_points(probes, listed);
        let per_face = 3 * edge_points;
        let chunk = BATCH - BATCH % per_face;
        for (first, here) in crate::gpu::submit::ranges(listed * per_face, chunk as u64) {
            let points = sampler.edge_probes_into(
                gpu,
                (scene, mats, &cdf, &list),
                (first / per_face, here, capacity),
                (probes, edge_points),
                &out,
            )?;
            self.grow(gpu, (sites, radii, grid), &points, &mut growth)?;
        }
        growth.finish(gpu, radii)
    }

    /// [`fill`](Self::fill) at the given probes (the Site layout: position and normal).
    pub fn fill_at(
        &self,
        gpu: &Gpu,
        (sites, radii, grid): (&Sites, &Radii, &SupportGrid),
        probes: &Sites,
    ) -> Result<FillStats> {
        let covered = gpu.storage(
            "gap fill: covered probes",
            probes.count.min(BATCH) as u64 * 4,
        )?;
        let mut growth = Growth::new(gpu, sites, radii, covered)?;
        self.largest_radius(gpu, (sites, radii), &probes.buffer, &growth)?;
        for (first, here) in crate::gpu::submit::ranges(probes.count, BATCH as u64) {
            // A batch as a buffer of its own: the passes bind their inputs whole.
            let part = gpu.storage("gap fill probes", here as u64 * 80)?;
            let mut enc = gpu.encoder("gap fill: probe batch");
            enc.copy_buffer_to_buffer(
                &probes.buffer,
                first as u64 * 80,
                &part,
                0,
                here as u64 * 80,
            );
            gpu.submit(enc);
            let part = Sites {
                count: here,
                buffer: part,
            };
            self.grow(gpu, (sites, radii, grid), &part, &mut growth)?;
        }
        growth.finish(gpu, radii)
    }

    /// The largest nominal alpha-dot into `growth.tally[3]`, the bound of the fill's walks.
    /// `probes`: any buffer for the pass's unused probe bindings (none is read).
    fn largest_radius(
        &self,
        gpu: &Gpu,
        (sites, radii): (&Sites, &Radii),
        probes: &wgpu::Buffer,
        growth: &Growth,
    ) -> Result<()> {
        let params = fill_params(gpu, 0, sites.count);
        let mut enc = gpu.encoder("gap fill: largest radius");
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            let tree = &radii.site_tree;
            let inputs = (&params, probes, sites, radii);
            dispatch(
                gpu,
                &mut pass,
                (&self.largest, tree),
                inputs,
                growth,
                sites.count,
            )?;
        }
        gpu.submit(enc);
        Ok(())
    }

    /// One batch: the probes' coverage at the nominal radii, then the growth.
    fn grow(
        &self,
        gpu: &Gpu,
        (sites, radii, grid): (&Sites, &Radii, &SupportGrid),
        probes: &Sites,
        growth: &mut Growth,
    ) -> Result<()> {
        let here = probes.count;
        let params = fill_params(gpu, here, sites.count);
        let mut enc = gpu.encoder("gap fill");
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            // Whether the supports cover each probe, then the nearest facing site of each
            // probe they do not.
            let (stage, kernel) = &self.check;
            let [a, b, c] = grid.bindings();
            let bg = stage.bind(
                gpu,
                &[
                    a,
                    b,
                    c,
                    ("params", params.as_entire_binding()),
                    ("probes", probes.buffer.as_entire_binding()),
                    ("covered", growth.covered.as_entire_binding()),
                    ("sites", sites.buffer.as_entire_binding()),
                    ("radii", radii.buffer.as_entire_binding()),
                ],
            )?;
            kernel.dispatch(
                &mut pass,
                &bg,
                here.div_ceil(64),
                gpu.limits.max_compute_workgroups_per_dimension,
            );
            let inputs = (&params, &probes.buffer, sites, radii);
            dispatch(
                gpu,
                &mut pass,
                (&self.fill, &radii.site_tree),
                inputs,
                growth,
                here,
            )?;
        }
        gpu.submit(enc);
        growth.probes += here;
        Ok(())
    }
}

fn fill_params(gpu: &Gpu, num_probes: u32, num_sites: u32) -> wgpu::Buffer {
    gpu.uniform(
        "gap fill params",
        &FillParams {
            num_probes,
            num_sites,
            reach: REACH,
            max_growth: MAX_GROWTH,
        },
    )
}

/// One pass of wgsl/fill_gaps.wgsl over `count` invocations: every entry point binds the
/// same list (the module's one layout), `tree` at bindings 0-4.
fn dispatch(
    gpu: &Gpu,
    pass: &mut wgpu::ComputePass<'_>,
    (walk, tree): (&Traversal, &Bvh),
    (params, probes, sites, radii): (&wgpu::Buffer, &wgpu::Buffer, &Sites, &Radii),
    growth: &Growth,
    count: u32,
) -> Result<()> {
    let (stage, kernel) = walk.for_tree(gpu, tree)?;
    let [a, b, c, d, e] = tree.bindings();
    let bg = stage.bind(
        gpu,
        &[
            a,
            b,
            c,
            d,
            e,
            ("params", params.as_entire_binding()),
            ("probes", probes.as_entire_binding()),
            ("covered", growth.covered.as_entire_binding()),
            ("sites", sites.buffer.as_entire_binding()),
            ("radii", radii.buffer.as_entire_binding()),
            ("grown", growth.grown.as_entire_binding()),
            ("touched", growth.touched.as_entire_binding()),
            ("tally", growth.tally.as_entire_binding()),
            (
                "caps",
                radii
                    .caps
                    .as_ref()
                    .unwrap_or(&radii.buffer)
                    .as_entire_binding(),
            ),
        ],
    )?;
    kernel.dispatch(
        pass,
        &bg,
        count.div_ceil(64),
        gpu.limits.max_compute_workgroups_per_dimension,
    );
    Ok(())
}

impl Growth {
    /// The grown radii start as a copy of the nominal ones.
    fn new(gpu: &Gpu, sites: &Sites, radii: &Radii, covered: wgpu::Buffer) -> Result<Growth> {
        let n = sites.count;
        let grown = gpu.storage("grown radii", n as u64 * 8)?;
        let mut enc = gpu.encoder("gap fill: copy radii");
        enc.copy_buffer_to_buffer(&radii.buffer, 0, &grown, 0, n as u64 * 8);
        gpu.submit(enc);
        Ok(Growth {
            covered,
            grown,
            touched: gpu.storage_init("grown elements", &vec![0u32; n.max(1) as usize])?,
            tally: gpu.storage_init("gap fill tally", &[0u32; 4])?,
            probes: 0,
        })
    }

    /// The grown radii into `radii` (when any grew), and the counts.
    fn finish(self, gpu: &Gpu, radii: &Radii) -> Result<FillStats> {
        let t: Vec<u32> = gpu.read(&self.tally, 3)?;
        if t[1] > 0 {
            let mut enc = gpu.encoder("gap fill: grown radii");
            enc.copy_buffer_to_buffer(&self.grown, 0, &radii.buffer, 0, self.grown.size());
            gpu.submit(enc);
        }
        Ok(FillStats {
            probes: self.probes,
            gap_probes: t[0],
            grown_elements: t[1],
            gap_probes_left: t[2],
        })
    }
}
