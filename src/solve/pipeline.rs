//! The whole solve for one scene and camera, stage after stage on the GPU, with per-stage
//! wall times and counts (`--stats`). Stages: scene BVH, centroids (M3), radii (M3),
//! support grid (M6), element integrals, transfer (M5), then the light-dependent ones:
//! emission vector (M5) and Jacobi (M5); and the render (M7). The solved scene keeps R, so
//! [`Solver::relight`] runs only the light-dependent stages for new lights.

use super::bases::{Basis, BasisEvaluator, BasisGroups};
use super::centroids::CentroidSampler;
use super::coverage::GapFiller;
use super::emission::{
    Combination, CombineLight, EmissionStage, LightVectors, SiteEmission, gpu_lights,
};
use super::integrals::{
    ElementIntegrals, Elements, Integrals, PairwiseWeights, SAMPLES_PER_ELEMENT,
};
use super::jacobi::{Jacobi, Transfer, TransportKernel};
use super::poisson::PoissonSampler;
use super::radii::{NeighborSet, RadiusFinder};
use super::render::{DirectMode, Image, Renderer, Solved};
use super::transfer::{DenseTransfer, GatherTransfer, PairwiseTransfer, SparseTransfer};
use crate::bvh::BvhBuilder;
use crate::gpu::Gpu;
use crate::gpu_scene::{GpuMaterials, GpuScene};
use crate::scene::Scene;
use crate::trace::Pinhole;
use crate::{Error, Result};
use serde::Serialize;
use std::time::Instant;

/// Which estimator builds R (method.md M5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
pub enum TransferKind {
    /// The paper's point-source estimator: dense, n^2 visibility rays.
    Pairwise,
    /// M cosine-weighted rays per element, the basis at each hit: sparse.
    Gather,
}

impl TransferKind {
    /// The default at every n: gather. Measured on the Cornell box against a path-traced
    /// reference at 16 spp (BENCHMARKS.md, "Emitters in the gather estimator"): gather at
    /// 1,000 elements 9.1% in a 0.65 s solve against pairwise's 10.0% in 2.1 s, gather at
    /// 8,000 6.3% in 3.2 s against pairwise at 3,000 6.5% in 12.4 s; and the white furnace
    /// within 0.3% in every pixel against 7%. The pairwise estimator, the paper's, stays
    /// for `--transfer pairwise` and `gpurad validate`.
    pub const DEFAULT: TransferKind = TransferKind::Gather;
}

/// How the centroids are placed (method.md M3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub enum Sampling {
    /// This many, area-uniform.
    Count(u32),
    /// As many as dart throwing fits with this minimum separation.
    MinSeparation(f32),
}

#[derive(Debug, Clone)]
pub struct SolveOptions {
    pub sampling: Sampling,
    /// None: the default (`TransferKind::DEFAULT`).
    pub transfer: Option<TransferKind>,
    /// Gather rays per element.
    pub rays: u32,
    /// What the gather estimator keeps of the basis list at each ray's hit.
    pub gather_lists: super::transfer::GatherLists,
    pub neighbors: u32,
    /// Which sites alpha-dot counts (phi_L's radius).
    pub radius_neighbors: NeighborSet,
    /// phi_L: probes per element whose coverage gaps grow radii (0: the nominal radii;
    /// src/solve/coverage.rs).
    pub gap_probes: u32,
    /// phi_L: K of the occlusion bound, alpha-dot <= K x the harmonic mean distance its
    /// centroid's rays travel (0: none; src/solve/occlusion.rs).
    pub radius_occlusion: f32,
    pub basis: Basis,
    /// Whether the basis draws on a point's own material first.
    pub basis_groups: BasisGroups,
    /// The pairwise estimator's point-source intensities.
    pub weights: PairwiseWeights,
    pub kernel: TransportKernel,
    pub tolerance: f32,
    pub max_iterations: u32,
    /// How the iteration steps (Chebyshev's acceleration or plain Jacobi steps).
    pub iteration: super::jacobi::Iteration,
    pub seed: u32,
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    pub direct: DirectMode,
    /// Pixel mode: shadow rays per pixel sample to the emissive surfaces (next-event
    /// estimation); 0 lets their direct light come through the basis.
    pub nee: u32,
}

#[derive(Debug, Clone, Serialize)]
pub struct StageTime {
    pub stage: String,
    /// From the end of the stage before (or the solve's start) to the end of this one,
    /// waiting for its GPU work.
    pub wall_ms: f64,
    /// The device's time on the stage's submissions, by timestamps (src/gpu/submit.rs
    /// `Gpu::stage_gpu_ms`): null where the adapter has none inside command encoders or
    /// the stage clock is off (`Gpu::time_stages`, which the command line turns on).
    pub gpu_ms: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct SolveStats {
    pub adapter: String,
    pub triangles: u32,
    pub centroids: u32,
    pub neighbors: u32,
    pub radius_neighbors: NeighborSet,
    /// What the coverage-gap fill did (None: not run, or the elements were loaded).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gap_fill: Option<super::coverage::FillStats>,
    /// What the occlusion bound of phi_L's radii did (None: not run, or loaded elements).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub occlusion: Option<super::occlusion::OcclusionStats>,
    pub basis: Basis,
    pub basis_groups: BasisGroups,
    pub transfer: TransferKind,
    /// The gather estimator's lists per ray (None for pairwise).
    pub gather_lists: Option<super::transfer::GatherLists>,
    pub kernel: TransportKernel,
    pub visibility_rays: u64,
    pub nonzeros: u64,
    /// How the iteration stepped (`--iteration`).
    pub iteration: super::jacobi::Iteration,
    /// The Chebyshev acceleration's last estimate sigma of R's spectral radius (0: plain
    /// steps throughout), how many times it raised sigma, and whether its guard ended it.
    pub sigma: f32,
    pub sigma_raises: u32,
    pub accelerated_fell_back: bool,
    pub iterations: u32,
    pub relative_change: f32,
    pub residual: f32,
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    pub direct: DirectMode,
    /// The environment that lit the solve (`Environment::describe`), if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub environment: Option<String>,
    pub coverage_gap_pixels: u64,
    /// Whether shaded samples took their pixel centre's basis value where they could
    /// (`--basis-reuse`, [`Solver::set_basis_reuse`]); false before a render.
    pub basis_reuse: bool,
    /// How many of a pixel's samples evaluated the basis (and the next-event estimate):
    /// all in basis mode and at 16 spp or fewer, else the subset of `--shaded-samples`
    /// (src/solve/render.rs `indirect_subset`); 0 before a render.
    pub shaded_samples: u32,
    /// GPU memory of the stored transfer R as allocated (dense bands, or the gather rows'
    /// entry slots of `capacity` each and their counts), in bytes.
    pub transfer_bytes: u64,
    /// GPU memory of the scene's BVH (nodes and leaf triangles), in bytes.
    pub bvh_bytes: u64,
    /// The material variant the stages ran (src/gpu_scene.rs `MaterialFeatures`: whether
    /// the code for textures and for vertex colours was compiled in).
    pub material_features: crate::gpu_scene::MaterialFeatures,
    /// The grid over the supports that the basis evaluation reads (src/solve/support_grid.rs).
    pub support_grid: super::support_grid::GridStats,
    pub stages: Vec<StageTime>,
    /// Per-label submission times, with `--time-submissions` (src/gpu/submit.rs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub submissions: Option<Vec<crate::gpu::submit::SubmissionStat>>,
}

/// Every stage's compiled pipelines, made once: a run reuses them, so repeated solves
/// (benchmarks, relighting) do not recompile shaders.
pub struct Solver {
    builder: BvhBuilder,
    sampler: CentroidSampler,
    poisson: PoissonSampler,
    radii: RadiusFinder,
    gap_filler: GapFiller,
    occlusion: super::occlusion::OcclusionBound,
    emission: EmissionStage,
    site_emission: SiteEmission,
    combine: CombineLight,
    evaluator: BasisEvaluator,
    pairwise: PairwiseTransfer,
    gather: GatherTransfer,
    integrals: ElementIntegrals,
    jacobi: Jacobi,
    renderer: Renderer,
    /// Run the stages' every-path material variant whatever the scene uses
    /// ([`Solver::set_every_material_path`]).
    every_material_path: bool,
}

impl Solver {
    /// [`Solver::new`] with the stages that evaluate materials compiled up front for
    /// `scene`'s (`MaterialFeatures::of`), so that its stages' times hold no compilation.
    pub fn for_scene(gpu: &Gpu, scene: &crate::scene::Scene) -> Result<Solver> {
        Solver::new(&gpu.compiling_for(crate::gpu_scene::MaterialFeatures::of(scene)))
    }

    pub fn new(gpu: &Gpu) -> Result<Solver> {
        // Compiling the pipelines is most of what a run does before its first stage on a CPU
        // adapter (BENCHMARKS.md, "Start-up"), and the stages are independent: each on a
        // thread of its own, which the cores share out (what two of them both use, the ray
        // caster, the device's compile cache serves to the second).
        std::thread::scope(|s| {
            let builder = s.spawn(|| BvhBuilder::new(gpu));
            let sampler = s.spawn(|| CentroidSampler::new(gpu));
            let poisson = s.spawn(|| PoissonSampler::new(gpu));
            let radii = s.spawn(|| RadiusFinder::new(gpu));
            let gap_filler = s.spawn(|| GapFiller::new(gpu));
            let occlusion = s.spawn(|| super::occlusion::OcclusionBound::new(gpu));
            let emission = s.spawn(|| EmissionStage::new(gpu));
            let site_emission = s.spawn(|| SiteEmission::new(gpu));
            let combine = s.spawn(|| CombineLight::new(gpu));
            let evaluator = s.spawn(|| BasisEvaluator::new(gpu));
            let pairwise = s.spawn(|| PairwiseTransfer::new(gpu));
            let gather = s.spawn(|| GatherTransfer::new(gpu));
            let integrals = s.spawn(|| ElementIntegrals::new(gpu));
            let jacobi = s.spawn(|| Jacobi::new(gpu));
            let renderer = s.spawn(|| Renderer::new(gpu));
            Ok(Solver {
                builder: joined(builder)?,
                sampler: joined(sampler)?,
                poisson: joined(poisson)?,
                radii: joined(radii)?,
                gap_filler: joined(gap_filler)?,
                occlusion: joined(occlusion)?,
                emission: joined(emission)?,
                site_emission: joined(site_emission)?,
                combine: joined(combine)?,
                evaluator: joined(evaluator)?,
                pairwise: joined(pairwise)?,
                gather: joined(gather)?,
                integrals: joined(integrals)?,
                jacobi: joined(jacobi)?,
                renderer: joined(renderer)?,
                every_material_path: false,
            })
        })
    }
}

/// What a thread that compiled a stage's pipelines returned.
fn joined<T>(h: std::thread::ScopedJoinHandle<'_, Result<T>>) -> Result<T> {
    h.join()
        .map_err(|_| Error::Gpu("compiling the pipelines panicked".into()))?
}

/// Per-stage wall times: each `lap` waits for the stage's GPU work, logs and records its
/// time and tells the progress callback.
struct Laps<'a> {
    stages: Vec<StageTime>,
    clock: Instant,
    progress: &'a dyn Fn(&str),
    /// Log at debug level (relighting, frame after frame) rather than info.
    quiet: bool,
}

impl<'a> Laps<'a> {
    fn new(progress: &'a dyn Fn(&str), quiet: bool) -> Laps<'a> {
        Laps {
            stages: Vec::new(),
            clock: Instant::now(),
            progress,
            quiet,
        }
    }

    fn lap(&mut self, name: &str, gpu: &Gpu) -> Result<()> {
        gpu.finished(name)?;
        let ms = self.clock.elapsed().as_secs_f64() * 1e3;
        let stage = StageTime::ended(gpu, name, ms, self.quiet)?;
        (self.progress)(name);
        self.stages.push(stage);
        self.clock = Instant::now();
        Ok(())
    }
}

impl StageTime {
    /// Stage `name`, whose work has completed after `wall_ms`: its GPU time read from the
    /// stage clock (after the wall clock, so the readback is in no stage's time), both
    /// logged (at debug level when `quiet`).
    fn ended(gpu: &Gpu, name: &str, wall_ms: f64, quiet: bool) -> Result<StageTime> {
        let gpu_ms = gpu.stage_gpu_ms()?;
        let on_gpu = gpu_ms.map_or(String::new(), |g| format!(" (GPU {g:.1} ms)"));
        if quiet {
            log::debug!("{name}: {wall_ms:.1} ms{on_gpu}");
        } else {
            log::info!("{name}: {wall_ms:.1} ms{on_gpu}");
        }
        Ok(StageTime {
            stage: name.to_string(),
            wall_ms,
            gpu_ms,
        })
    }
}

/// The stages `solve_and_render` reports to its progress callback, in order.
pub const STAGES: [&str; 11] = [
    "scene BVH",
    "centroids",
    "radii",
    "occlusion bound",
    "support grid",
    "gap fill",
    "element integrals",
    "transfer",
    "emission",
    "jacobi",
    "render",
];

/// Solve and render `scene` as seen by `cam`.
pub fn solve_and_render(
    gpu: &Gpu,
    scene: &Scene,
    cam: &Pinhole,
    o: &SolveOptions,
) -> Result<(Image, SolveStats)> {
    Solver::for_scene(gpu, scene)?.run(gpu, scene, cam, o, &|_| {})
}

/// [`solve_and_render`], calling `progress(stage)` as each stage of [`STAGES`] finishes.
pub fn solve_and_render_with_progress(
    gpu: &Gpu,
    scene: &Scene,
    cam: &Pinhole,
    o: &SolveOptions,
    progress: &dyn Fn(&str),
) -> Result<(Image, SolveStats)> {
    Solver::for_scene(gpu, scene)?.run(gpu, scene, cam, o, progress)
}

/// A solved scene, on the GPU: everything the render (and probes of the solution such as
/// `gpurad validate`) needs, owned, so one solve serves many views.
pub struct SolvedScene {
    pub scene: GpuScene,
    pub materials: GpuMaterials,
    pub bvh: crate::bvh::Bvh,
    pub sites: super::centroids::Sites,
    pub radii: super::radii::Radii,
    pub support_grid: super::support_grid::SupportGrid,
    pub basis: Basis,
    pub neighbors: u32,
    pub lights: Vec<super::emission::GpuLight>,
    /// epsilon as basis coefficients, and the row scale (src/solve/jacobi.rs `Rhs`).
    pub rhs: super::jacobi::Rhs,
    /// lambda per element, `[f32; 4]`.
    pub lambda: wgpu::Buffer,
    /// The solve's statistics; the render fields are filled by [`Solver::render`].
    pub stats: SolveStats,
    /// The scene's diagonal (caps radii).
    pub diagonal: f32,
    /// Scenes with emissive surfaces: their power distribution and k c rho H (the basis's
    /// estimate of their direct light), for next-event estimation in the render.
    pub emitters: Option<(super::render::EmitterCdf, wgpu::Buffer)>,
    /// Scenes with an environment: k c rho S, the basis's estimate of its direct light,
    /// which the render's per-pixel estimate replaces (pixel mode with --nee).
    pub environment_once: Option<wgpu::Buffer>,
    /// R, kept: it depends on the geometry, the albedo and the elements, not on the lights
    /// (seed, section VII), so [`Solver::relight`] reuses it.
    pub transfer: StoredTransfer,
    /// The element integrals, where the solve made them (phi_G's row scale, the pairwise
    /// point sources).
    pub integrals: Option<Integrals>,
    /// H and S of the last lighting with emitters or an environment, kept for the next:
    /// they depend on the emitters' strengths and the environment, not on the punctual
    /// lights, so a sun sweep traces their rays once.
    pub gathered: Option<GatheredEmission>,
}

/// H and S (`GatherTransfer::emission`) with what they were traced for: the materials'
/// emission, the environment, the rays per element and their seed.
pub struct GatheredEmission {
    pub emissive: Vec<[f32; 3]>,
    pub environment: Option<std::sync::Arc<crate::scene::Environment>>,
    pub rays: u32,
    pub seed: u32,
    /// H and S themselves.
    pub light: super::transfer::GatheredLight,
}

impl GatheredEmission {
    /// Whether these were traced for `scene`'s emission and environment with these rays.
    fn fits(&self, scene: &Scene, rays: u32, seed: u32) -> bool {
        let environment = match (&self.environment, &scene.environment) {
            (None, None) => true,
            (Some(a), Some(b)) => std::sync::Arc::ptr_eq(a, b) || a.lights_as(b),
            _ => false,
        };
        self.emissive == emissive_key(scene)
            && environment
            && self.rays == rays
            && self.seed == seed
    }
}

/// What H depends on of a scene's materials: their emission (E = pi L_e).
fn emissive_key(scene: &Scene) -> Vec<[f32; 3]> {
    scene
        .materials
        .iter()
        .map(|m| m.emissive.to_array())
        .collect()
}

/// What the geometry stages made, a solve's or a saved transfer's, before any light.
struct Unlit {
    scene: GpuScene,
    materials: GpuMaterials,
    bvh: crate::bvh::Bvh,
    sites: super::centroids::Sites,
    radii: super::radii::Radii,
    support_grid: super::support_grid::SupportGrid,
    basis: Basis,
    neighbors: u32,
    /// The radius and basis choices the elements were made with (a loaded transfer's own).
    radius_neighbors: NeighborSet,
    /// What the gap fill did (None for loaded elements, whose radii are the file's).
    gap_fill: Option<super::coverage::FillStats>,
    /// What the occlusion bound did (None for loaded elements too).
    occlusion: Option<super::occlusion::OcclusionStats>,
    basis_groups: BasisGroups,
    diagonal: f32,
    transfer: StoredTransfer,
    integrals: Option<Integrals>,
    visibility_rays: u64,
    nonzeros: u64,
}

/// The transfer matrix of either estimator, owned.
pub enum StoredTransfer {
    Dense(DenseTransfer),
    Sparse(SparseTransfer),
}

impl StoredTransfer {
    pub fn view(&self) -> Transfer<'_> {
        match self {
            StoredTransfer::Dense(d) => Transfer::Dense(d),
            StoredTransfer::Sparse(s) => Transfer::Sparse(s),
        }
    }

    pub fn kind(&self) -> TransferKind {
        match self {
            StoredTransfer::Dense(_) => TransferKind::Pairwise,
            StoredTransfer::Sparse(_) => TransferKind::Gather,
        }
    }

    /// The GPU buffers that hold R, in bytes as allocated.
    pub fn bytes(&self) -> u64 {
        match self {
            StoredTransfer::Dense(d) => d.bands.iter().map(|b| b.buffer.size()).sum(),
            StoredTransfer::Sparse(s) => s
                .chunks
                .iter()
                .map(|c| c.entries.size() + c.counts.size() + c.spans.size())
                .sum(),
        }
    }
}

/// What one relighting did: the iteration's outcome and the wall time of each step.
#[derive(Debug, Clone, Serialize)]
pub struct RelightStats {
    pub iterations: u32,
    pub relative_change: f32,
    pub residual: f32,
    /// Rays this lighting traced for the emitters' light H (0: none, or the last H kept).
    pub emission_rays: u64,
    pub stages: Vec<StageTime>,
}

impl Solver {
    /// Solve and render with this solver's pipelines, calling `progress(stage)` as each
    /// stage of [`STAGES`] finishes.
    pub fn run(
        &self,
        gpu: &Gpu,
        scene: &Scene,
        cam: &Pinhole,
        o: &SolveOptions,
        progress: &dyn Fn(&str),
    ) -> Result<(Image, SolveStats)> {
        let solved = self.solve(gpu, scene, o, progress)?;
        self.render(gpu, &solved, cam, o, progress)
    }

    /// Render a solved scene as seen by `cam`, with the image options of `o` (width,
    /// height, spp, direct mode, seed); returns the image and the solve's statistics with
    /// the render's added.
    pub fn render(
        &self,
        gpu: &Gpu,
        solved: &SolvedScene,
        cam: &Pinhole,
        o: &SolveOptions,
        progress: &dyn Fn(&str),
    ) -> Result<(Image, SolveStats)> {
        self.render_with(gpu, solved, cam, o, None, progress)
    }

    /// The camera's primary hits of every pixel sample of the view `o` describes
    /// (width, height, spp, seed), kept for [`Solver::render_with`]: None when they would
    /// take more than `budget` bytes.
    pub fn primary(
        &self,
        gpu: &Gpu,
        solved: &SolvedScene,
        cam: &Pinhole,
        o: &SolveOptions,
        budget: u64,
    ) -> Result<Option<super::render::PrimaryHits>> {
        let bytes = o.width as u64
            * o.height as u64
            * o.spp.max(1) as u64
            * super::render::Renderer::PRIMARY_BYTES_PER_SAMPLE;
        if bytes > budget || !super::budget::room_for_primary(gpu, o) {
            return Ok(None);
        }
        let p = self.renderer.primary(
            gpu,
            &solved.scene,
            &solved.bvh,
            cam,
            o.width,
            o.height,
            o.spp,
            o.seed,
        )?;
        gpu.wait()?;
        Ok(Some(p))
    }

    /// [`Renderer::set_skip_dark_rays`](super::render::Renderer::set_skip_dark_rays): whether
    /// renders trace the emission-only samples' camera rays only where an emitter can be seen
    /// (the default). The same image either way.
    pub fn set_skip_dark_rays(&mut self, on: bool) {
        self.renderer.set_skip_dark_rays(on);
    }

    /// [`Renderer::set_basis_reuse`](super::render::Renderer::set_basis_reuse): whether
    /// shaded samples near their pixel centre's hit take the basis value there (the
    /// default) or each evaluate it anew (`--basis-reuse off`).
    pub fn set_basis_reuse(&mut self, on: bool) {
        self.renderer.set_basis_reuse(on);
    }

    /// Whether the stages that evaluate materials run with every path compiled in (textures
    /// and vertex colours), whatever the scene uses; by default each runs the variant for
    /// the scene's `MaterialFeatures` (wgsl/shared/material.wgsl). For tests that compare
    /// the two.
    pub fn set_every_material_path(&mut self, on: bool) {
        self.every_material_path = on;
    }

    /// `scene`'s materials on the GPU, marked with the variant the stages run for them.
    fn upload_materials(&self, gpu: &Gpu, scene: &Scene) -> Result<GpuMaterials> {
        let mut mats = GpuMaterials::upload(gpu, scene)?;
        if self.every_material_path {
            mats.features = crate::gpu_scene::MaterialFeatures::ALL;
        }
        Ok(mats)
    }

    /// [`Renderer::set_shaded_samples`](super::render::Renderer::set_shaded_samples): how
    /// many of a pixel's samples at least are shaded (`--shaded-samples`).
    pub fn set_shaded_samples(&mut self, want: u32) {
        self.renderer.set_shaded_samples(want);
    }

    /// The emitters' power distribution for the materials now in `solved`, what
    /// next-event estimation samples.
    pub fn emitter_cdf(
        &self,
        gpu: &Gpu,
        solved: &SolvedScene,
    ) -> Result<super::render::EmitterCdf> {
        self.renderer
            .emitter_cdf(gpu, &solved.scene, &solved.materials)
    }

    /// [`Solver::render`] with the primary hits kept by [`Solver::primary`] (same view),
    /// or traced anew where `primary` is None.
    pub fn render_with(
        &self,
        gpu: &Gpu,
        solved: &SolvedScene,
        cam: &Pinhole,
        o: &SolveOptions,
        primary: Option<&super::render::PrimaryHits>,
        progress: &dyn Fn(&str),
    ) -> Result<(Image, SolveStats)> {
        let clock = Instant::now();
        let image = self.renderer.render(
            gpu,
            &solved.scene,
            &solved.bvh,
            &Solved {
                sites: &solved.sites,
                radii: &solved.radii,
                lambda: &solved.lambda,
                support_grid: &solved.support_grid,
                basis: solved.basis,
                epsilon: &solved.rhs.epsilon,
                mode: o.direct,
                materials: &solved.materials,
                lights: &solved.lights,
                nee: match (&solved.emitters, o.nee) {
                    (Some((cdf, once)), samples) if samples > 0 => Some(super::render::Nee {
                        emitters: cdf,
                        emitted_once: once,
                        samples,
                    }),
                    _ => None,
                },
                kernel: solved.stats.kernel,
                environment: match (&solved.environment_once, o.nee) {
                    (Some(once), rays) if rays > 0 => Some(super::render::EnvironmentPixels {
                        sampler: &self.gather.environment,
                        environment_once: once,
                        rays,
                    }),
                    _ => None,
                },
            },
            cam,
            o.width,
            o.height,
            o.spp,
            o.seed,
            primary,
        )?;
        gpu.wait()?;
        let ms = clock.elapsed().as_secs_f64() * 1e3;
        let stage = StageTime::ended(gpu, "render", ms, false)?;
        progress("render");
        let mut stats = solved.stats.clone();
        stats.stages.push(stage);
        stats.width = o.width;
        stats.height = o.height;
        stats.spp = o.spp;
        stats.direct = o.direct;
        stats.coverage_gap_pixels = image.gap_pixels;
        stats.basis_reuse = self.renderer.basis_reuse();
        stats.shaded_samples = self.renderer.shaded_count(o.spp, o.seed, o.direct);
        stats.submissions = gpu.submission_times();
        Ok((image, stats))
    }

    /// Every stage up to the solution (lambda), calling `progress(stage)` as each stage of
    /// [`STAGES`] but the render finishes.
    pub fn solve(
        &self,
        gpu: &Gpu,
        scene: &Scene,
        o: &SolveOptions,
        progress: &dyn Fn(&str),
    ) -> Result<SolvedScene> {
        if scene.triangle_count() == 0 {
            return Err(Error::scene(
                &scene.source,
                "the scene has no triangles to light",
            ));
        }
        if scene.lights.is_empty()
            && scene.environment.is_none()
            && scene
                .materials
                .iter()
                .all(|m| m.emissive == glam::Vec3::ZERO)
        {
            log::warn!(
                "{}: no light source (no emissive material, no KHR_lights_punctual light, no --environment): the image will be black",
                scene.source.display()
            );
        }
        super::budget::preflight(gpu, scene, o)?;
        let mut laps = Laps::new(progress, false);
        let mut gs = GpuScene::upload(gpu, scene)?;
        self.gather.environment.prepare(gpu, &mut gs.environment)?;
        let mats = self.upload_materials(gpu, scene)?;
        let builder = &self.builder;
        let bvh = builder.build_scene(gpu, &gs, &mats)?;
        laps.lap("scene BVH", gpu)?;
        let sampler = &self.sampler;
        // The cumulative area of the centroids' sampling, for the gap fill's probes.
        let (mut sites, area_cdf) = match o.sampling {
            Sampling::Count(n) => {
                let (s, cdf) = sampler.sample(gpu, &gs, &mats, n, o.seed)?;
                (s, Some(cdf))
            }
            Sampling::MinSeparation(d) => {
                let (s, thrown) = self
                    .poisson
                    .sample(gpu, sampler, builder, &gs, &mats, d, o.seed)?;
                log::info!(
                    "--min-separation {d}: {} centroids from {thrown} candidates",
                    s.count
                );
                (s, None)
            }
        };
        // Held until the fill only where it runs (the memory preflight counts it there).
        let fill = o.gap_probes > 0 && o.basis == Basis::Lehtinen;
        let area_cdf = area_cdf.filter(|_| fill);
        if o.basis_groups == BasisGroups::None {
            sampler.ungroup(gpu, &sites)?;
        }
        laps.lap("centroids", gpu)?;
        super::budget::preflight_elements(gpu, scene, o, sites.count)?;
        let mut radii = self.radii.compute_ordered(
            gpu,
            builder,
            &mut sites,
            (o.neighbors, o.radius_neighbors),
        )?;
        laps.lap("radii", gpu)?;
        let cut = radii.cut_searches(gpu)?;
        if cut > 0 {
            // Counted on CPU adapters only: llvmpipe (lavapipe) stops an invocation's loops
            // after 65,535 iterations in all; other CPU drivers may have such a limit too.
            log::warn!(
                "radii: the CPU adapter's loop limit ({}; lavapipe's is 65,535 iterations per \
                 invocation) cut {cut} of {} nearest-neighbour searches short; those elements' \
                 radii are too large",
                gpu.info.name,
                sites.count
            );
        }
        // Before the support grid and the fill: both start from the bounded radii, and the
        // fill caps a growth by the radii from before the bound (`Radii::caps`).
        let occlusion = if o.basis == Basis::Lehtinen && o.radius_occlusion > 0.0 {
            let s = self.occlusion.bound(
                gpu,
                &self.gather,
                (&bvh, &gs, &mats),
                &sites,
                &mut radii,
                o.radius_occlusion,
                o.seed,
            )?;
            log::info!(
                "occlusion bound: {} of {} elements' radii bounded by {} x the harmonic mean distance of their rays",
                s.bounded_elements,
                sites.count,
                s.reach
            );
            laps.lap("occlusion bound", gpu)?;
            Some(s)
        } else {
            None
        };
        let (lo, hi) = scene.bounds();
        let diag = (hi - lo).length().max(1e-6);
        let evaluator = &self.evaluator;
        let mut support_grid = evaluator.support_grid(gpu, &sites, &radii, o.basis, diag)?;
        laps.lap("support grid", gpu)?;
        // The fill grows phi_L's radii only: phi_S is global, and phi_G is not normalised,
        // so a wider Gaussian would change its values, not only its reach.
        let gap_fill = if fill {
            let f = self.gap_filler.fill(
                gpu,
                (sampler, area_cdf.as_ref()),
                &gs,
                &mats,
                &sites,
                &radii,
                &support_grid,
                (o.gap_probes, o.seed),
            )?;
            log::info!(
                "gap fill: {} of {} probes uncovered at the nominal radii; {} elements grown; {} left",
                f.gap_probes,
                f.probes,
                f.grown_elements,
                f.gap_probes_left
            );
            if f.grown_elements > 0 {
                support_grid = evaluator.support_grid(gpu, &sites, &radii, o.basis, diag)?;
            }
            laps.lap("gap fill", gpu)?;
            Some(f)
        } else {
            None
        };
        // Only the fill's probes read it: not held through the transfer (the memory
        // preflight counts it in the gap fill's stage alone).
        drop(area_cdf);
        // Only the fill reads the radii from before the occlusion bound.
        radii.caps = None;
        let elements = Elements {
            sites: &sites,
            radii: &radii,
            basis: o.basis,
            support_grid: &support_grid,
            neighbors: o.neighbors,
            max_radius: diag,
        };
        let n = sites.count as u64;
        let transfer_kind = o.transfer.unwrap_or_else(|| {
            let t = TransferKind::DEFAULT;
            log::info!("--transfer {t:?} (the default)");
            t
        });
        // The integrals of the elements: the pairwise estimator's point sources, and phi_G's
        // values-to-coefficients factor.
        let integrals = if (transfer_kind == TransferKind::Pairwise
            && o.weights == PairwiseWeights::Integral)
            || o.basis == Basis::Gaussian
        {
            let i = self.integrals.integrate(
                gpu,
                sampler,
                evaluator,
                &gs,
                &mats,
                &elements,
                SAMPLES_PER_ELEMENT,
                o.seed,
            )?;
            laps.lap("element integrals", gpu)?;
            Some(i)
        } else {
            None
        };
        let (transfer, visibility_rays, nonzeros) = match transfer_kind {
            TransferKind::Pairwise => {
                let weights = match (&integrals, o.weights) {
                    (Some(i), PairwiseWeights::Integral) => i.weights.clone(),
                    _ => self.integrals.radius_weights(gpu, &elements)?,
                };
                // phi_L with the integral weights: the near pairs by quadrature over the
                // support (src/solve/transfer.rs `NearField`); --weights radius stays the
                // paper's estimator as it is.
                let near = (o.basis == Basis::Lehtinen && o.weights == PairwiseWeights::Integral)
                    .then(|| {
                        super::transfer::NearField::sample(
                            gpu,
                            sampler,
                            evaluator,
                            &gs,
                            &mats,
                            &elements,
                            super::transfer::NEAR_SAMPLES_PER_ELEMENT,
                            super::transfer::NEAR_REACH,
                            o.seed,
                        )
                    })
                    .transpose()?;
                let t =
                    self.pairwise
                        .build_with(gpu, &bvh, &gs, &sites, &weights, near.as_ref())?;
                laps.lap("transfer (pairwise)", gpu)?;
                (StoredTransfer::Dense(t), n * n.saturating_sub(1), n * n)
            }
            TransferKind::Gather => {
                let t = self.gather.build(
                    gpu,
                    &bvh,
                    &gs,
                    &mats,
                    &elements,
                    (o.rays, o.gather_lists),
                    o.seed,
                )?;
                laps.lap("transfer (gather)", gpu)?;
                let nz = t.nonzeros;
                (StoredTransfer::Sparse(t), n * o.rays as u64, nz)
            }
        };
        self.finish(
            gpu,
            Unlit {
                scene: gs,
                materials: mats,
                bvh,
                sites,
                radii,
                support_grid,
                basis: o.basis,
                neighbors: o.neighbors,
                radius_neighbors: o.radius_neighbors,
                gap_fill,
                occlusion,
                basis_groups: o.basis_groups,
                diagonal: diag,
                transfer,
                integrals,
                visibility_rays,
                nonzeros,
            },
            laps,
            scene,
            o,
            false,
            progress,
        )
    }

    /// A solved scene from a saved transfer (src/solve/transfer_file.rs) instead of the
    /// geometry stages: the scene's BVH is built (it is not saved), the sites, radii,
    /// integrals and R are uploaded, the support grid is made again from them, and the
    /// light-dependent stages run for `scene`'s lights. `loaded` must have passed
    /// `check_scene(scene)`; `o`'s element options are taken from the file.
    pub fn solve_loaded(
        &self,
        gpu: &Gpu,
        scene: &Scene,
        loaded: &super::transfer_file::LoadedTransfer,
        o: &SolveOptions,
        progress: &dyn Fn(&str),
    ) -> Result<SolvedScene> {
        use super::transfer::{Band, SparseChunk, band_rows};
        loaded.check_scene(scene)?;
        super::budget::preflight_loaded(gpu, scene, loaded, o)?;
        let key = &loaded.key;
        let mut laps = Laps::new(progress, false);
        let mut gs = GpuScene::upload(gpu, scene)?;
        self.gather.environment.prepare(gpu, &mut gs.environment)?;
        let mats = self.upload_materials(gpu, scene)?;
        let bvh = self.builder.build_scene(gpu, &gs, &mats)?;
        laps.lap("scene BVH", gpu)?;
        let n = loaded.sites.len() as u32;
        let sites = super::centroids::Sites {
            count: n,
            buffer: gpu.storage_init("sites", &loaded.sites)?,
        };
        // The site tree comes with the radii; the saved radii then replace the computed
        // ones (equal on the adapter that saved them), so the basis is the one R was
        // made with.
        let radii = self.radii.compute(
            gpu,
            &self.builder,
            &sites,
            (key.neighbors, key.radius_neighbors),
        )?;
        gpu.queue
            .write_buffer(&radii.buffer, 0, bytemuck::cast_slice(&loaded.radii));
        laps.lap("radii", gpu)?;
        let (lo, hi) = scene.bounds();
        let diag = (hi - lo).length().max(1e-6);
        let support_grid = self
            .evaluator
            .support_grid(gpu, &sites, &radii, key.basis, diag)?;
        laps.lap("support grid", gpu)?;
        let integrals = match &loaded.integrals {
            Some((w, r)) => Some(Integrals {
                weights: gpu.storage_init("element weights", w)?,
                row_scale: gpu.storage_init("row scale", r)?,
            }),
            None => None,
        };
        let nn = n as u64;
        let (transfer, nonzeros) = match &loaded.matrix {
            super::transfer_file::SavedMatrix::Dense(g) => {
                let per_band = band_rows(gpu, n)?;
                let mut bands = Vec::new();
                let mut first = 0u32;
                while first < n {
                    let rows = per_band.min(n - first);
                    let at = first as usize * n as usize;
                    bands.push(Band::upload_rows(
                        gpu,
                        first,
                        n,
                        &g[at..at + rows as usize * n as usize],
                    )?);
                    first += rows;
                }
                (
                    StoredTransfer::Dense(super::transfer::DenseTransfer { count: n, bands }),
                    nn * nn,
                )
            }
            super::transfer_file::SavedMatrix::Sparse {
                rays_per_receiver,
                capacity,
                counts,
                row_lengths,
                entries,
                nonzeros,
                overflows,
            } => {
                let (m, cap) = (*rays_per_receiver, *capacity);
                // The iteration loops over a row's entries (wgsl/jacobi_sparse.wgsl): on an
                // adapter that ends loops, a longer row would be cut short, silently.
                let longest = row_lengths.iter().copied().max().unwrap_or(0) as u64;
                gpu.check_loops(
                    longest + 64,
                    || format!("{}: a row of {longest} entries", loaded.path.display()),
                    |_| String::new(),
                )?;
                // Chunks of whole groups of 64 rows (the iteration's workgroups) while their
                // entries and counts fit one binding: the file's rows are as long as they
                // are (merged lists, or phi_S's dense rows of n).
                let binding = gpu.max_binding_bytes();
                let mut starts = vec![0u64; n as usize + 1];
                for (i, &l) in row_lengths.iter().enumerate() {
                    starts[i + 1] = starts[i] + l as u64;
                }
                let fits = |from: u32, to: u32| {
                    (starts[to as usize] - starts[from as usize]) * 8 <= binding
                        && (to - from) as u64 * m as u64 * 4 <= binding
                };
                let mut chunks = Vec::new();
                let (mut first, mut at) = (0u32, 0usize);
                while first < n {
                    let mut end = first;
                    while end < n && fits(first, (end + 64).min(n)) {
                        end = (end + 64).min(n);
                    }
                    if end == first {
                        return Err(Error::Limits(format!(
                            "{}: the 64 rows from row {first} hold {} entries and {} ray \
                             counts, more than the adapter's {:.1} MiB binding",
                            loaded.path.display(),
                            starts[(first + 64).min(n) as usize] - starts[first as usize],
                            (first + 64).min(n).saturating_sub(first) as u64 * m as u64,
                            binding as f64 / 1048576.0
                        )));
                    }
                    let rows = end - first;
                    let slots = rows as usize * m as usize;
                    // The file's rows one after another, each its own length.
                    let c = &counts[first as usize * m as usize..][..slots];
                    let spans: Vec<[u32; 2]> = row_lengths[first as usize..][..rows as usize]
                        .iter()
                        .scan(0u32, |start, &len| {
                            let span = [*start, len];
                            *start += len;
                            Some(span)
                        })
                        .collect();
                    let kept: usize = spans.last().map_or(0, |s| (s[0] + s[1]) as usize);
                    let rows_entries = &entries[at..at + kept];
                    at += kept;
                    chunks.push(SparseChunk {
                        first_row: first,
                        rows,
                        capacity: cap,
                        counts: gpu.storage_init("basis counts", c)?,
                        entries: gpu.storage_init(
                            "gather rows",
                            if kept == 0 {
                                &[[0u32; 2]]
                            } else {
                                rows_entries
                            },
                        )?,
                        spans: gpu.storage_init("gather row spans", &spans)?,
                        nonzeros: kept as u64,
                    });
                    first += rows;
                }
                (
                    StoredTransfer::Sparse(SparseTransfer {
                        count: n,
                        rays_per_receiver: m,
                        seed: key.seed,
                        chunks,
                        overflows: *overflows,
                        nonzeros: *nonzeros,
                        emission: None,
                    }),
                    *nonzeros,
                )
            }
        };
        laps.lap("transfer (loaded)", gpu)?;
        // The saved sites carry the emission of the scene that was solved: `finish`
        // evaluates this scene's.
        self.finish(
            gpu,
            Unlit {
                scene: gs,
                materials: mats,
                bvh,
                sites,
                radii,
                support_grid,
                basis: key.basis,
                neighbors: key.neighbors,
                radius_neighbors: key.radius_neighbors,
                gap_fill: None,
                occlusion: None,
                basis_groups: key.basis_groups,
                diagonal: diag,
                transfer,
                integrals,
                visibility_rays: 0,
                nonzeros,
            },
            laps,
            scene,
            o,
            true,
            progress,
        )
    }

    /// Light a solved scene anew: `scene` has the solve's geometry and materials, with its
    /// own punctual lights and emission strengths (KHR_lights_punctual, emissive factors).
    /// R is reused; the emission vector, the iteration (from the last solution) and the
    /// emitters' next-event data are recomputed. A render of the result equals a full
    /// solve with these lights to within the Jacobi tolerance.
    pub fn relight(
        &self,
        gpu: &Gpu,
        solved: &mut SolvedScene,
        scene: &Scene,
        o: &SolveOptions,
    ) -> Result<RelightStats> {
        if scene.triangle_count() as u32 != solved.scene.num_tris {
            return Err(Error::scene(
                &scene.source,
                format!(
                    "relighting needs the solve's geometry: {} triangles here, {} solved",
                    scene.triangle_count(),
                    solved.scene.num_tris
                ),
            ));
        }
        solved.materials.rewrite(gpu, scene)?;
        self.site_emission
            .refresh(gpu, &solved.scene, &solved.materials, &solved.sites)?;
        self.light(gpu, solved, scene, o, true, &|_| {})
    }

    /// A solved scene from what the geometry stages made, lit by `scene`'s lights:
    /// `refresh_emission` re-evaluates the sites' emission from the materials (sites that
    /// came from a file).
    #[allow(
        clippy::too_many_arguments,
        reason = "the solve's parts and the light's inputs, named apart"
    )]
    fn finish(
        &self,
        gpu: &Gpu,
        u: Unlit,
        laps: Laps<'_>,
        scene: &Scene,
        o: &SolveOptions,
        refresh_emission: bool,
        progress: &dyn Fn(&str),
    ) -> Result<SolvedScene> {
        let n = u.sites.count as u64;
        let stats = SolveStats {
            adapter: gpu.info.name.clone(),
            triangles: u.scene.num_tris,
            centroids: u.sites.count,
            neighbors: u.neighbors,
            radius_neighbors: u.radius_neighbors,
            gap_fill: u.gap_fill,
            occlusion: u.occlusion,
            basis: u.basis,
            basis_groups: u.basis_groups,
            transfer: u.transfer.kind(),
            gather_lists: (u.transfer.kind() == TransferKind::Gather).then_some(o.gather_lists),
            kernel: o.kernel,
            visibility_rays: u.visibility_rays,
            nonzeros: u.nonzeros,
            iteration: o.iteration,
            sigma: 0.0,
            sigma_raises: 0,
            accelerated_fell_back: false,
            iterations: 0,
            relative_change: 0.0,
            residual: 0.0,
            width: 0,
            height: 0,
            spp: 0,
            direct: o.direct,
            environment: scene.environment.as_ref().map(|e| e.describe()),
            coverage_gap_pixels: 0,
            basis_reuse: false,
            shaded_samples: 0,
            transfer_bytes: u.transfer.bytes(),
            bvh_bytes: u.bvh.bytes(),
            material_features: u.materials.features,
            support_grid: u.support_grid.stats(),
            stages: laps.stages,
            submissions: gpu.submission_times(),
        };
        let mut solved = SolvedScene {
            // Until `light` below: no light, lambda = epsilon = 0.
            rhs: super::jacobi::Rhs {
                epsilon: gpu.storage("epsilon", n * 16)?,
                row_scale: gpu.storage("row scale", n * 4)?,
            },
            lambda: gpu.storage("lambda", n * 16)?,
            scene: u.scene,
            materials: u.materials,
            bvh: u.bvh,
            sites: u.sites,
            radii: u.radii,
            support_grid: u.support_grid,
            basis: u.basis,
            neighbors: u.neighbors,
            lights: Vec::new(),
            stats,
            diagonal: u.diagonal,
            emitters: None,
            environment_once: None,
            transfer: u.transfer,
            integrals: u.integrals,
            gathered: None,
        };
        // The gather build's H is for the materials it saw: `scene`'s, which this first
        // lighting has (a loaded transfer has none).
        if let StoredTransfer::Sparse(t) = &mut solved.transfer
            && let Some(h) = t.emission.take()
        {
            solved.gathered = Some(GatheredEmission {
                emissive: emissive_key(scene),
                environment: scene.environment.clone(),
                rays: t.rays_per_receiver,
                seed: t.seed,
                light: h,
            });
        }
        if refresh_emission {
            self.site_emission
                .refresh(gpu, &solved.scene, &solved.materials, &solved.sites)?;
        }
        let lit = self.light(gpu, &mut solved, scene, o, false, progress)?;
        solved.stats.stages.extend(lit.stages);
        Ok(solved)
    }

    /// The light-dependent stages: the emission vector (M5) from `scene`'s lights and the
    /// sites' emission, the right-hand side, the Jacobi iteration (from the current lambda
    /// when `warm`; with the gather estimator and emitters, of the reflected light, lit by
    /// the emission the gather rays find) and, for emissive scenes, the emitters' power and
    /// their once-scattered light in the basis.
    fn light(
        &self,
        gpu: &Gpu,
        s: &mut SolvedScene,
        scene: &Scene,
        o: &SolveOptions,
        warm: bool,
        progress: &dyn Fn(&str),
    ) -> Result<RelightStats> {
        let mut laps = Laps::new(progress, warm);
        let n = s.sites.count;
        let lights = gpu_lights(scene);
        let emission = self
            .emission
            .compute(gpu, &s.bvh, &s.scene, &lights, &s.sites)?;
        let rhs = self
            .integrals
            .rhs(gpu, s.basis, s.integrals.as_ref(), &emission, n)?;
        let emissive = scene
            .materials
            .iter()
            .any(|m| m.emissive != glam::Vec3::ZERO);
        // The environment (src/scene/environment.rs) is seen where the same rays miss: S.
        s.scene.environment.set(gpu, scene.environment.as_ref())?;
        self.gather
            .environment
            .prepare(gpu, &mut s.scene.environment)?;
        let environment = scene.environment.is_some();
        // Emitters light the elements with the emission cosine rays find where they land
        // (H, wgsl/gather_emission.wgsl: the gather estimator's own rays, or M rays per
        // element for the pairwise one), and the iteration carries the reflected light alone:
        // u = epsilon - c E + k c rho (H + S) + R u, lambda = u + c E. Through the basis instead
        // (lambda = epsilon + R lambda), an emitter's light is what the elements on it
        // represent there, which mixes in every surface within their support: the
        // Cornell box's light, 1 cm under the ceiling, shares its elements with the ceiling
        // hidden behind it, and the box came out 0.57 x the path tracer at 8,000 elements.
        // The rays that find H: the gather estimator's own (its seed), or for the pairwise
        // one, which has no rays of its own, M cosine rays per element (--rays). Its point
        // sources would carry the emitters' light only through the elements on them, as
        // lumped points (the Cornell box at 1,000 elements 1.10 x the path tracer, the
        // furnace's worst pixel 14% off; with H, 0.97 x and 7%).
        let (rays, seed) = match &s.transfer {
            StoredTransfer::Sparse(t) => (t.rays_per_receiver, t.seed),
            StoredTransfer::Dense(_) => (o.rays.max(1), o.seed),
        };
        let mut emission_rays = 0u64;
        if (emissive || environment)
            && !s
                .gathered
                .as_ref()
                .is_some_and(|g| g.fits(scene, rays, seed))
        {
            let h =
                self.gather
                    .emission(gpu, &s.bvh, &s.scene, &s.materials, &s.sites, rays, seed)?;
            emission_rays = n as u64 * rays as u64;
            s.gathered = Some(GatheredEmission {
                emissive: emissive_key(scene),
                environment: scene.environment.clone(),
                rays,
                seed,
                light: h,
            });
        }
        let gathered = s
            .gathered
            .as_ref()
            .filter(|_| emissive || environment)
            .map(|g| &g.light);
        let k = o.kernel.scale();
        let vectors = gathered.map(|h| LightVectors {
            sites: &s.sites,
            row_scale: &rhs.row_scale,
            emitted: &emission.emitted,
            gathered: &h.emitted,
            environment: &h.environment,
        });
        let combine = |v: &LightVectors<'_>, a: &wgpu::Buffer, (fa, fe, fh, fs), label: &str| {
            self.combine.combine(
                gpu,
                v,
                a,
                Combination {
                    a: fa,
                    e: fe,
                    h: fh,
                    s: fs,
                },
                label,
            )
        };
        let (reflected_rhs, reflected_start) = match &vectors {
            Some(v) => (
                Some(super::jacobi::Rhs {
                    epsilon: combine(v, &rhs.epsilon, (1.0, -1.0, k, k), "reflected light source")?,
                    row_scale: rhs.row_scale.clone(),
                }),
                warm.then(|| combine(v, &s.lambda, (1.0, -1.0, 0.0, 0.0), "reflected light start"))
                    .transpose()?,
            ),
            None => (None, None),
        };
        laps.lap("emission", gpu)?;
        let transfer = s.transfer.view();
        let iter_clock = Instant::now();
        let sol = self.jacobi.solve_from(
            gpu,
            &s.sites,
            transfer,
            reflected_rhs.as_ref().unwrap_or(&rhs),
            o.kernel,
            super::jacobi::Stopping {
                tolerance: o.tolerance,
                max_iterations: o.max_iterations,
                iteration: o.iteration,
            },
            match &vectors {
                Some(_) => reflected_start.as_ref(),
                None => warm.then_some(&s.lambda),
            },
        )?;
        if sol.relative_change >= o.tolerance {
            log::warn!(
                "the iteration stopped at --max-iterations {} with relative change {:.2e} (tolerance {:.2e})",
                o.max_iterations,
                sol.relative_change,
                o.tolerance
            );
        }
        let lambda = match &vectors {
            Some(v) => combine(v, &sol.lambda, (1.0, 1.0, 0.0, 0.0), "lambda")?,
            None => sol.lambda,
        };
        gpu.wait()?;
        log::debug!(
            "jacobi iteration: {:.1} ms, {} iterations ({:?}, sigma {:.4}, raised {} times{})",
            iter_clock.elapsed().as_secs_f64() * 1e3,
            sol.iterations,
            o.iteration,
            sol.sigma,
            sol.restarts,
            if sol.fell_back {
                ", the guard ended the acceleration"
            } else {
                ""
            }
        );
        if sol.fell_back {
            log::info!(
                "the iteration's Chebyshev acceleration grew a relative residual past 8 times its smallest and stepped plainly from there (R's spectrum off the real axis)"
            );
        }
        // The emitters' once-scattered light in the basis, k c rho H, which next-event
        // estimation replaces per pixel; the environment's, k c rho S, below, which the
        // render's per-pixel estimate of it replaces likewise.
        // (Every emissive scene has H, above.)
        let emitters = match &vectors {
            Some(v) if emissive => Some((
                self.renderer.emitter_cdf(gpu, &s.scene, &s.materials)?,
                combine(v, v.gathered, (0.0, 0.0, k, 0.0), "emitters' direct light")?,
            )),
            _ => None,
        };
        let environment_once = match &vectors {
            Some(v) if environment => Some(combine(
                v,
                v.gathered,
                (0.0, 0.0, 0.0, k),
                "environment's direct light",
            )?),
            _ => None,
        };
        laps.lap("jacobi", gpu)?;
        s.lights = lights;
        s.environment_once = environment_once;
        s.rhs = rhs;
        s.lambda = lambda;
        s.emitters = emitters;
        s.stats.kernel = o.kernel;
        // The lighting may differ from the solve's (a relit scene): the stats name this one's.
        s.stats.environment = scene.environment.as_ref().map(|e| e.describe());
        s.stats.iteration = o.iteration;
        s.stats.sigma = sol.sigma;
        s.stats.sigma_raises = sol.restarts;
        s.stats.accelerated_fell_back = sol.fell_back;
        s.stats.iterations = sol.iterations;
        s.stats.relative_change = sol.relative_change;
        s.stats.residual = sol.residual;
        Ok(RelightStats {
            iterations: sol.iterations,
            relative_change: sol.relative_change,
            residual: sol.residual,
            emission_rays,
            stages: laps.stages,
        })
    }
}
