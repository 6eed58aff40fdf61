//! The whole solve for one scene and camera, stage after stage on the GPU, with per-stage
//! wall times and counts (`--stats`). Stages: scene BVH, centroids (M3), radii (M3),
//! emission vector (M5), support tree (M6), transfer (M5, pairwise), Jacobi (M5), render
//! (M7, basis mode).

use super::bases::{Basis, BasisEvaluator};
use super::centroids::CentroidSampler;
use super::emission::{EmissionStage, gpu_lights};
use super::integrals::{ElementIntegrals, Elements, PairwiseWeights, SAMPLES_PER_ELEMENT};
use super::jacobi::{Jacobi, Transfer, TransportKernel};
use super::poisson::PoissonSampler;
use super::radii::RadiusFinder;
use super::render::{DirectMode, Image, Renderer, Solved};
use super::transfer::{GatherTransfer, PairwiseTransfer};
use crate::bvh::{BuildOptions, BvhBuilder};
use crate::gpu::Gpu;
use crate::gpu_scene::{GpuMaterials, GpuScene};
use crate::scene::Scene;
use crate::trace::Pinhole;
use crate::{Error, Result};
use serde::Serialize;
use std::time::Instant;

/// Which estimator builds R (method.md M5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum TransferKind {
    /// The paper's point-source estimator: dense, n^2 visibility rays.
    Pairwise,
    /// M cosine-weighted rays per element, the basis at each hit: sparse.
    Gather,
}

impl TransferKind {
    /// The default for n centroids: pairwise while its n^2 matrix is small, else gather.
    pub fn default_for(n: u32) -> TransferKind {
        if n <= 3000 {
            TransferKind::Pairwise
        } else {
            TransferKind::Gather
        }
    }
}

/// How the centroids are placed (method.md M3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sampling {
    /// This many, area-uniform.
    Count(u32),
    /// As many as dart throwing fits with this minimum separation.
    MinSeparation(f32),
}

#[derive(Debug, Clone)]
pub struct SolveOptions {
    pub sampling: Sampling,
    /// None: the default for the number of centroids (`TransferKind::default_for`).
    pub transfer: Option<TransferKind>,
    /// Gather rays per element.
    pub rays: u32,
    pub neighbors: u32,
    pub basis: Basis,
    /// The pairwise estimator's point-source intensities.
    pub weights: PairwiseWeights,
    pub kernel: TransportKernel,
    pub tolerance: f32,
    pub max_iterations: u32,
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
    pub wall_ms: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct SolveStats {
    pub adapter: String,
    pub triangles: u32,
    pub centroids: u32,
    pub neighbors: u32,
    pub basis: Basis,
    pub transfer: TransferKind,
    pub kernel: TransportKernel,
    pub visibility_rays: u64,
    pub nonzeros: u64,
    pub iterations: u32,
    pub relative_change: f32,
    pub residual: f32,
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    pub direct: DirectMode,
    pub coverage_gap_pixels: u64,
    pub stages: Vec<StageTime>,
}

/// Every stage's compiled pipelines, made once: a run reuses them, so repeated solves
/// (benchmarks, relighting) do not recompile shaders.
pub struct Solver {
    builder: BvhBuilder,
    sampler: CentroidSampler,
    poisson: PoissonSampler,
    radii: RadiusFinder,
    emission: EmissionStage,
    evaluator: BasisEvaluator,
    pairwise: PairwiseTransfer,
    gather: GatherTransfer,
    integrals: ElementIntegrals,
    jacobi: Jacobi,
    renderer: Renderer,
}

impl Solver {
    pub fn new(gpu: &Gpu) -> Result<Solver> {
        Ok(Solver {
            builder: BvhBuilder::new(gpu)?,
            sampler: CentroidSampler::new(gpu)?,
            poisson: PoissonSampler::new(gpu)?,
            radii: RadiusFinder::new(gpu)?,
            emission: EmissionStage::new(gpu)?,
            evaluator: BasisEvaluator::new(gpu)?,
            pairwise: PairwiseTransfer::new(gpu)?,
            gather: GatherTransfer::new(gpu)?,
            integrals: ElementIntegrals::new(gpu)?,
            jacobi: Jacobi::new(gpu)?,
            renderer: Renderer::new(gpu)?,
        })
    }
}

/// The stages `solve_and_render` reports to its progress callback, in order.
pub const STAGES: [&str; 9] = [
    "scene BVH",
    "centroids",
    "radii",
    "emission",
    "support tree",
    "element integrals",
    "transfer",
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
    Solver::new(gpu)?.run(gpu, scene, cam, o, &|_| {})
}

/// [`solve_and_render`], calling `progress(stage)` as each stage of [`STAGES`] finishes.
pub fn solve_and_render_with_progress(
    gpu: &Gpu,
    scene: &Scene,
    cam: &Pinhole,
    o: &SolveOptions,
    progress: &dyn Fn(&str),
) -> Result<(Image, SolveStats)> {
    Solver::new(gpu)?.run(gpu, scene, cam, o, progress)
}

/// A solved scene, on the GPU: everything the render (and probes of the solution such as
/// `gpurad validate`) needs, owned, so one solve serves many views.
pub struct SolvedScene {
    pub scene: GpuScene,
    pub materials: GpuMaterials,
    pub bvh: crate::bvh::Bvh,
    pub sites: super::centroids::Sites,
    pub radii: super::radii::Radii,
    pub support_tree: crate::bvh::Bvh,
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
    /// Scenes with emissive surfaces: their power distribution and R epsilon_E (the
    /// basis's estimate of their direct light), for next-event estimation in the render.
    pub emitters: Option<(super::render::EmitterCdf, wgpu::Buffer)>,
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
        let clock = Instant::now();
        let image = self.renderer.render(
            gpu,
            &solved.scene,
            &solved.bvh,
            &Solved {
                sites: &solved.sites,
                radii: &solved.radii,
                lambda: &solved.lambda,
                support_tree: &solved.support_tree,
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
            },
            cam,
            o.width,
            o.height,
            o.spp,
            o.seed,
        )?;
        gpu.wait()?;
        let ms = clock.elapsed().as_secs_f64() * 1e3;
        log::info!("render: {ms:.1} ms");
        progress("render");
        let mut stats = solved.stats.clone();
        stats.stages.push(StageTime {
            stage: "render".into(),
            wall_ms: ms,
        });
        stats.width = o.width;
        stats.height = o.height;
        stats.spp = o.spp;
        stats.direct = o.direct;
        stats.coverage_gap_pixels = image.gap_pixels;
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
            && scene
                .materials
                .iter()
                .all(|m| m.emissive == glam::Vec3::ZERO)
        {
            log::warn!(
                "{}: no light source (no emissive material, no KHR_lights_punctual light): the image will be black",
                scene.source.display()
            );
        }
        let mut stages = Vec::new();
        let mut clock = Instant::now();
        let mut lap = |name: &str, gpu: &Gpu| -> Result<()> {
            gpu.wait()?;
            let ms = clock.elapsed().as_secs_f64() * 1e3;
            log::info!("{name}: {ms:.1} ms");
            progress(name);
            stages.push(StageTime {
                stage: name.to_string(),
                wall_ms: ms,
            });
            clock = Instant::now();
            Ok(())
        };
        let gs = GpuScene::upload(gpu, scene)?;
        let mats = GpuMaterials::upload(gpu, scene)?;
        let builder = &self.builder;
        let bvh = builder.build(
            gpu,
            &gs.positions,
            gs.num_tris,
            &BuildOptions::default_preset(),
        )?;
        lap("scene BVH", gpu)?;
        let sampler = &self.sampler;
        let sites = match o.sampling {
            Sampling::Count(n) => sampler.sample(gpu, &gs, &mats, n, o.seed)?.0,
            Sampling::MinSeparation(d) => {
                let (s, thrown) = self
                    .poisson
                    .sample(gpu, sampler, builder, &gs, &mats, d, o.seed)?;
                log::info!(
                    "--min-separation {d}: {} centroids from {thrown} candidates",
                    s.count
                );
                s
            }
        };
        lap("centroids", gpu)?;
        let radii = self.radii.compute(gpu, builder, &sites, o.neighbors)?;
        lap("radii", gpu)?;
        let lights = gpu_lights(scene);
        let emission = self.emission.compute(gpu, &bvh, &gs, &lights, &sites)?;
        lap("emission", gpu)?;
        let (lo, hi) = scene.bounds();
        let diag = (hi - lo).length().max(1e-6);
        let evaluator = &self.evaluator;
        let support_tree = evaluator.support_tree(gpu, builder, &sites, &radii, o.basis, diag)?;
        lap("support tree", gpu)?;
        let elements = Elements {
            sites: &sites,
            radii: &radii,
            basis: o.basis,
            support_tree: &support_tree,
            neighbors: o.neighbors,
            max_radius: diag,
        };
        let n = sites.count as u64;
        let transfer_kind = o.transfer.unwrap_or_else(|| {
            let t = TransferKind::default_for(sites.count);
            log::info!(
                "--transfer {t:?} (the default for {} centroids)",
                sites.count
            );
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
            lap("element integrals", gpu)?;
            Some(i)
        } else {
            None
        };
        let (dense, sparse, visibility_rays, nonzeros);
        match transfer_kind {
            TransferKind::Pairwise => {
                let weights = match (&integrals, o.weights) {
                    (Some(i), PairwiseWeights::Integral) => i.weights.clone(),
                    _ => self.integrals.radius_weights(gpu, &elements)?,
                };
                let t = self.pairwise.build(gpu, &bvh, &gs, &sites, &weights)?;
                (visibility_rays, nonzeros) = (n * n.saturating_sub(1), n * n);
                (dense, sparse) = (Some(t), None);
                lap("transfer (pairwise)", gpu)?;
            }
            TransferKind::Gather => {
                let t =
                    self.gather
                        .build(gpu, &bvh, &gs, &mats.flags, &elements, o.rays, o.seed)?;
                (visibility_rays, nonzeros) = (n * o.rays as u64, t.nonzeros);
                (dense, sparse) = (None, Some(t));
                lap("transfer (gather)", gpu)?;
            }
        }
        let rhs = self
            .integrals
            .rhs(gpu, o.basis, integrals.as_ref(), &emission, sites.count)?;
        let transfer = match (&dense, &sparse) {
            (Some(d), _) => Transfer::Dense(d),
            (_, Some(s)) => Transfer::Sparse(s),
            _ => unreachable!("one estimator ran"),
        };
        let sol = self.jacobi.solve(
            gpu,
            &sites,
            transfer,
            &rhs,
            o.kernel,
            o.tolerance,
            o.max_iterations,
        )?;
        lap("jacobi", gpu)?;
        if sol.relative_change >= o.tolerance {
            log::warn!(
                "the iteration stopped at --max-iterations {} with relative change {:.2e} (tolerance {:.2e})",
                o.max_iterations,
                sol.relative_change,
                o.tolerance
            );
        }
        // The emitters' once-scattered light in the basis (R epsilon_E), while R exists.
        let emitters = if scene
            .materials
            .iter()
            .any(|m| m.emissive != glam::Vec3::ZERO)
        {
            let cdf = self.renderer.emitter_cdf(gpu, &gs, &mats)?;
            let eps_e = match &integrals {
                Some(i) if o.basis == Basis::Gaussian => {
                    self.integrals
                        .scale_vec4(gpu, &i.row_scale, &emission.emitted, sites.count)?
                }
                _ => emission.emitted.clone(),
            };
            let once =
                self.jacobi
                    .apply(gpu, &sites, transfer, &rhs.row_scale, o.kernel, &eps_e)?;
            Some((cdf, once))
        } else {
            None
        };
        let stats = SolveStats {
            adapter: gpu.info.name.clone(),
            triangles: gs.num_tris,
            centroids: sites.count,
            neighbors: o.neighbors,
            basis: o.basis,
            transfer: transfer_kind,
            kernel: o.kernel,
            visibility_rays,
            nonzeros,
            iterations: sol.iterations,
            relative_change: sol.relative_change,
            residual: sol.residual,
            width: 0,
            height: 0,
            spp: 0,
            direct: o.direct,
            coverage_gap_pixels: 0,
            stages,
        };
        drop(dense);
        drop(sparse);
        Ok(SolvedScene {
            scene: gs,
            materials: mats,
            bvh,
            sites,
            radii,
            support_tree,
            basis: o.basis,
            neighbors: o.neighbors,
            lights,
            rhs,
            lambda: sol.lambda,
            stats,
            diagonal: diag,
            emitters,
        })
    }
}
