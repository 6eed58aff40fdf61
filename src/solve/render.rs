//! The final render in `pixel` or `basis` mode (method.md M7): camera rays (wgsl/ray_gen.wgsl, jittered
//! per sample), closest hits and surfaces (wgsl/trace_closest.wgsl, wgsl/hit_surface.wgsl)
//! through the scene's BVH, then wgsl/render_basis.wgsl through the BVH over supports (or,
//! for a pixel-mode sample outside the shaded subset in a scene without punctual lights,
//! wgsl/emission_sample.wgsl after the closest hits: the emitted radiance alone, with camera
//! rays traced only in the screen tiles where an emitter can be seen,
//! src/solve/emitter_tiles.rs).
//! The image holds linear radiance L = B / pi per pixel.

use super::bases::Basis;
use super::centroids::Sites;
pub use super::nee::EmitterCdf;
use super::radii::Radii;
use crate::Result;
use crate::bvh::Bvh;
use crate::gpu::Gpu;
use crate::gpu::kernel::MaterialKernel;
use crate::gpu_scene::GpuScene;
use crate::trace::{CameraTiles, Pinhole, RayCaster, RayGen, SpanRays, Walk};
use bytemuck::{Pod, Zeroable};

/// Keep in sync with wgsl/element_values.wgsl `ValueParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct ValueParams {
    count: u32,
    nee: u32,
    environment: u32,
    pad1: u32,
}
const _: () = assert!(std::mem::size_of::<ValueParams>() == 16);

/// Keep in sync with wgsl/emission_sample.wgsl `EmissionSampleParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct EmissionSampleParams {
    pixels: u32,
    first: u32,
    weight: f32,
    in_span: u32,
    /// With `in_span`: the piece's first index of the span.
    span_first: u32,
    /// With `in_span`: the tiles' side and count across, and the image's size.
    tile: u32,
    tiles_x: u32,
    width: u32,
    height: u32,
    /// `emission_batch_main`: consecutive samples a pixel (1 otherwise).
    span_samples: u32,
    pad: [u32; 2],
}
const _: () = assert!(std::mem::size_of::<EmissionSampleParams>() == 48);

/// Keep in sync with wgsl/background.wgsl `BackgroundParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct BackgroundParams {
    pixels: u32,
    weight: f32,
    pad: [u32; 2],
}
const _: () = assert!(std::mem::size_of::<BackgroundParams>() == 16);

/// Keep in sync with wgsl/render_basis.wgsl `RenderParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct RenderParams {
    pixels: u32,
    num_elements: u32,
    basis: u32,
    first: u32,
    weight: f32,
    pixel_mode: u32,
    /// 1: next-event estimation is on: the basis's indirect term leaves the emitters'
    /// once-scattered light out, and the shaded samples (`indirect_scale` > 0) add
    /// `pixel_emitted` instead, with the same weight.
    nee: u32,
    /// This sample's weight of the basis's indirect term relative to `weight` (pixel mode:
    /// [`indirect_scale`]), 0 to skip it; 1 in basis mode.
    indirect_scale: f32,
    /// 1: the scene has punctual lights, whose direct light `pixel_direct` holds.
    punctual: u32,
    /// The first pixel of this dispatch: the pass runs over ranges of at most
    /// `gpu.caps.pixels` pixels, a submission each (src/gpu/submit.rs).
    first_pixel: u32,
    /// 1: a shaded sample near its pixel centre's hit takes the basis value there
    /// (`cache`, [`Renderer::set_basis_reuse`]).
    reuse: u32,
    /// The transport kernel's factor (method.md M1: 1 physical, 0.5 the paper's) on
    /// `pixel_emitted`: light from emissive surfaces and the environment is transport, which
    /// the basis's k c rho (H + S) scales the same way; the punctual lights' direct term
    /// is not (M1).
    emitted_scale: f32,
}
const _: () = assert!(std::mem::size_of::<RenderParams>() == 48);

/// Pixel mode shades at least this many of a pixel's camera samples when it has more, unless
/// [`Renderer::set_shaded_samples`] says otherwise (exactly this many at 32, 64, 128 or 256
/// spp; how many otherwise depends on how spp factors, see [`indirect_subset`], up to all of
/// them for a prime spp): the basis's indirect light (smooth over a pixel) and the
/// next-event estimate of the emitters' light are evaluated there, weighted to stay unbiased,
/// while every sample traces its camera ray and takes the emitted radiance and the punctual
/// lights' direct light (sharp shadows and the light's edge, which only more camera samples
/// resolve).
/// On lavapipe the basis evaluation (then a walk over the supports' tree) and four shadow
/// rays cost about 5x the rest of a sample (BENCHMARKS.md, "The shaded subset").
pub const INDIRECT_SAMPLES: u32 = 16;

/// Which samples evaluate the indirect term: sample k sits in cell (i, j) = (k % a, k / a)
/// of the a x b grid of `sample_grid`. For `step` a divisor of a it is shaded when
/// (i + j) % step == offset, a diagonal pattern that takes a / step cells of every row and
/// about b / step of every column. Fewer samples than the b rows hold take a step of a x r
/// (r a divisor of b): every r-th row, j % r == offset / a, the j'-th of those c = b / r
/// rows at column (offset % a + j' a / c) % a, so one cell in each of c rows, their columns
/// spread over the width (distinct where c <= a). `step` is the largest such that still
/// leaves at least `want` samples (1 when spp is smaller: every sample), and `offset` is
/// drawn from the seed in 0 .. step, so each cell is in the subset with probability 1 / step
/// and the image stays unbiased over seeds with the subset's terms weighted by step. Returns
/// (step, offset).
pub fn indirect_subset(spp: u32, seed: u32, want: u32) -> (u32, u32) {
    let spp = spp.max(1);
    let want = want.max(1);
    let (a, b) = crate::trace::sample_grid(spp);
    let steps = (1..=a)
        .filter(|d| a.is_multiple_of(*d))
        .chain((2..=b).filter(|r| b.is_multiple_of(*r)).map(|r| a * r));
    let step = steps.filter(|d| spp / d >= want).max().unwrap_or(1);
    (step, (seed.wrapping_mul(0x9e37_79b9) >> 16) % step)
}

/// Sample k's weight of the indirect term relative to its own (`step` or 0).
pub fn indirect_scale(k: u32, spp: u32, (step, offset): (u32, u32)) -> f32 {
    let (a, b) = crate::trace::sample_grid(spp);
    let (i, j) = (k % a, k / a);
    let taken = match step <= a {
        true => (i + j) % step == offset,
        false => {
            // Rows j % r == offset / a, c = b / r of them; the j'-th takes the column
            // offset % a shifted by j' a / c, spread over the whole width (a diagonal
            // through consecutive columns would leave half a pixel out at c = a / 2).
            let r = step / a;
            let c = b / r;
            j % r == offset / a && i == (offset % a + (j / r) * a / c) % a
        }
    };
    if taken { step as f32 } else { 0.0 }
}

/// How direct light reaches the image (method.md M7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum DirectMode {
    /// Direct light and materials per pixel, indirect light from the basis.
    Pixel,
    /// The paper's: everything from the basis, B = sum_k lambda_k phi_k.
    Basis,
}

/// A rendered image: linear radiance per pixel, row-major from the top-left.
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub radiance: Vec<[f32; 3]>,
    /// Pixels with at least one sample in a coverage gap (no element covers the point).
    pub gap_pixels: u64,
    /// Per pixel, the fraction of samples that were coverage gaps.
    pub gap_fraction: Vec<f32>,
}

/// The camera's primary rays, hits and hit surfaces of every pixel sample of one view
/// ([`Renderer::primary`]): they depend on the camera and geometry only, so frames under
/// other lights reuse them.
pub struct PrimaryHits {
    pub width: u32,
    pub height: u32,
    /// Per sample: rays, hits, surfaces.
    pub samples: Vec<[wgpu::Buffer; 3]>,
}

pub struct Renderer {
    raygen: RayGen,
    caster: RayCaster,
    shade: (
        std::sync::Arc<crate::gpu::kernel::Stage>,
        crate::gpu::kernel::Kernel,
    ),
    /// wgsl/render_basis.wgsl `cache_main`: the basis once per pixel at its centre's hit.
    centre_basis: (
        std::sync::Arc<crate::gpu::kernel::Stage>,
        crate::gpu::kernel::Kernel,
    ),
    /// wgsl/hit_sites.wgsl, per the scene's material features.
    hit_sites: MaterialKernel,
    emission: super::emission::EmissionStage,
    emitters: super::nee::EmitterSampler,
    /// wgsl/emission_sample.wgsl: a sample that takes only the emitted radiance.
    emission_sample: MaterialKernel,
    /// wgsl/emission_sample.wgsl `emission_batch_main`: consecutive such samples over the
    /// emitters' span in one pass (bound as `emission_sample`: the same stage).
    emission_batch: MaterialKernel,
    emitter_tiles: super::emitter_tiles::EmitterTiles,
    /// wgsl/background.wgsl: the environment where camera rays leave the scene.
    background: (
        std::sync::Arc<crate::gpu::kernel::Stage>,
        crate::gpu::kernel::Kernel,
    ),
    /// wgsl/element_values.wgsl: what each element carries into a pixel-mode render.
    values: (
        std::sync::Arc<crate::gpu::kernel::Stage>,
        crate::gpu::kernel::Kernel,
    ),
    /// Whether the emission-only samples skip the camera rays that cannot reach an emitter
    /// (src/solve/emitter_tiles.rs; on unless a test or an A/B measurement turns it off).
    skip_dark_rays: bool,
    /// Whether shaded samples near their pixel centre's hit take the basis value there
    /// instead of evaluating the basis anew each (on unless `--basis-reuse off`).
    basis_reuse: bool,
    /// How many of a pixel's samples at least are shaded past that many spp
    /// ([`indirect_subset`]; [`INDIRECT_SAMPLES`] unless `--shaded-samples`).
    shaded_samples: u32,
}

/// Next-event estimation of the emitters' direct light in pixel mode (src/solve/nee.rs).
pub struct Nee<'a> {
    pub emitters: &'a super::nee::EmitterCdf,
    /// k c rho H as coefficients: the basis's own estimate of that light.
    pub emitted_once: &'a wgpu::Buffer,
    /// Shadow rays per pixel sample.
    pub samples: u32,
}

/// The environment's direct light estimated per pixel (src/solve/environment.rs), as
/// next-event estimation estimates the emitters': sharp shadows instead of the basis's.
pub struct EnvironmentPixels<'a> {
    pub sampler: &'a super::environment::EnvironmentSampler,
    /// k c rho S as coefficients: the basis's own estimate of that light.
    pub environment_once: &'a wgpu::Buffer,
    /// Cosine rays per shaded sample, and as many draws from a map.
    pub rays: u32,
}

/// What the render needs from the solve.
pub struct Solved<'a> {
    pub sites: &'a Sites,
    pub radii: &'a Radii,
    pub lambda: &'a wgpu::Buffer,
    /// The grid over the supports (src/solve/support_grid.rs).
    pub support_grid: &'a super::support_grid::SupportGrid,
    pub basis: Basis,
    /// epsilon per element (pixel mode subtracts it from lambda).
    pub epsilon: &'a wgpu::Buffer,
    pub mode: DirectMode,
    pub materials: &'a crate::gpu_scene::GpuMaterials,
    pub lights: &'a [super::emission::GpuLight],
    /// Pixel mode only; None: the emitters' direct light comes through the basis.
    pub nee: Option<Nee<'a>>,
    /// Pixel mode only; None: the environment's direct light comes through the basis.
    pub environment: Option<EnvironmentPixels<'a>>,
    /// The transport kernel the solve used (the per-pixel estimates of emitted and
    /// environment light take its factor).
    pub kernel: super::jacobi::TransportKernel,
}

impl Renderer {
    pub fn new(gpu: &Gpu) -> Result<Renderer> {
        let render_basis = crate::gpu::kernel::Stage::new(gpu, "render_basis.wgsl")?;
        Ok(Renderer {
            raygen: RayGen::new(gpu)?,
            caster: RayCaster::new(gpu)?,
            shade: (
                render_basis.clone(),
                render_basis.kernel(gpu, "render_main"),
            ),
            centre_basis: (render_basis.clone(), render_basis.kernel(gpu, "cache_main")),
            hit_sites: MaterialKernel::new(gpu, "hit_sites.wgsl", "hit_sites_main")?,
            emission: super::emission::EmissionStage::new(gpu)?,
            emitters: super::nee::EmitterSampler::new(gpu)?,
            emission_batch: MaterialKernel::new(
                gpu,
                "emission_sample.wgsl",
                "emission_batch_main",
            )?,
            emission_sample: MaterialKernel::new(
                gpu,
                "emission_sample.wgsl",
                "emission_sample_main",
            )?,
            emitter_tiles: super::emitter_tiles::EmitterTiles::new(gpu)?,
            background: {
                let s = crate::gpu::kernel::Stage::new(gpu, "background.wgsl")?;
                (s.clone(), s.kernel(gpu, "background_main"))
            },
            values: {
                let s = crate::gpu::kernel::Stage::new(gpu, "element_values.wgsl")?;
                (s.clone(), s.kernel(gpu, "values_main"))
            },
            skip_dark_rays: true,
            basis_reuse: true,
            shaded_samples: INDIRECT_SAMPLES,
        })
    }

    /// Whether a shaded sample close to its pixel centre's hit, on the same surface, takes
    /// the basis value evaluated there once per pixel (wgsl/render_basis.wgsl `reuses`), or
    /// every shaded sample evaluates the basis anew. On by default; the image differs by the
    /// basis's change across a fraction of a pixel (BENCHMARKS.md "The basis once per
    /// pixel").
    pub fn set_basis_reuse(&mut self, on: bool) {
        self.basis_reuse = on;
    }

    /// See [`Renderer::set_basis_reuse`].
    pub fn basis_reuse(&self) -> bool {
        self.basis_reuse
    }

    /// How many of a pixel's samples at least evaluate the basis and the next-event
    /// estimate where it has more ([`indirect_subset`]); 0 counts as 1.
    pub fn set_shaded_samples(&mut self, want: u32) {
        self.shaded_samples = want.max(1);
    }

    /// How many of a pixel's `spp` samples a render in `mode` with `seed` shades: the
    /// subset of [`indirect_subset`] in pixel mode, every sample in basis mode.
    pub fn shaded_count(&self, spp: u32, seed: u32, mode: DirectMode) -> u32 {
        let spp = spp.max(1);
        match mode {
            DirectMode::Pixel => spp / indirect_subset(spp, seed, self.shaded_samples).0,
            DirectMode::Basis => spp,
        }
    }

    /// Whether the samples that take only emitted radiance trace their camera rays only
    /// where an emitter can be seen (the default) or everywhere. The image is the same
    /// either way; off is for tests and measurements.
    pub fn set_skip_dark_rays(&mut self, on: bool) {
        self.skip_dark_rays = on;
    }

    /// The emitters' cumulative power, for next-event estimation.
    pub fn emitter_cdf(
        &self,
        gpu: &Gpu,
        gs: &GpuScene,
        mats: &crate::gpu_scene::GpuMaterials,
    ) -> Result<EmitterCdf> {
        self.emitters.cdf(gpu, gs, mats)
    }

    /// Trace and keep the camera's primary hits of every pixel sample (`spp` jittered
    /// samples from `seed`, as [`Renderer::render`] would trace them), so renders of the same
    /// view under other lights (relighting, `gpurad animate`) skip them.
    #[allow(clippy::too_many_arguments, reason = "the view's inputs, named apart")]
    pub fn primary(
        &self,
        gpu: &Gpu,
        gs: &GpuScene,
        bvh: &Bvh,
        cam: &Pinhole,
        width: u32,
        height: u32,
        spp: u32,
        seed: u32,
    ) -> Result<PrimaryHits> {
        let pixels = width as u64 * height as u64;
        let spp = spp.max(1);
        let mut samples = Vec::new();
        for k in 0..spp {
            let rays = gpu.storage_unbound("camera rays (kept)", pixels * 32)?;
            let hits = gpu.storage_unbound("camera hits (kept)", pixels * 16)?;
            let surfaces = gpu.storage_unbound("camera surfaces (kept)", pixels * 16)?;
            let mut enc = gpu.encoder("kept camera sample");
            let sample = if spp == 1 { None } else { Some((seed, k, spp)) };
            self.raygen
                .encode_camera_sample(gpu, &mut enc, gs, &rays, width, height, cam, sample, None)?;
            // Neighbouring pixels' rays: four a walk.
            self.caster.encode_closest_in(
                gpu,
                &mut enc,
                bvh,
                (&rays, &hits),
                (0, pixels),
                Walk::Four,
                None,
            )?;
            self.caster
                .encode_surface(gpu, &mut enc, gs, &hits, &surfaces, pixels)?;
            gpu.submit(enc);
            samples.push([rays, hits, surfaces]);
        }
        Ok(PrimaryHits {
            width,
            height,
            samples,
        })
    }

    /// Record and submit wgsl/element_values.wgsl: per element, the indirect irradiance
    /// h_k its basis function carries into a pixel-mode image (less the basis's estimate of
    /// the emitters' direct light where `solved.nee` samples it per pixel).
    fn element_values(&self, gpu: &Gpu, solved: &Solved<'_>) -> Result<wgpu::Buffer> {
        let n = solved.sites.count;
        let values = gpu.storage("element values", n.max(1) as u64 * 16)?;
        let params = gpu.uniform(
            "element value params",
            &ValueParams {
                count: n,
                nee: solved.nee.is_some() as u32,
                environment: solved.environment.is_some() as u32,
                pad1: 0,
            },
        );
        let placeholder = gpu.storage("no emitter light", 16)?;
        let once = solved.nee.as_ref().map_or(&placeholder, |x| x.emitted_once);
        let env_once = solved
            .environment
            .as_ref()
            .map_or(&placeholder, |x| x.environment_once);
        let bg = self.values.0.bind(
            gpu,
            &[
                ("params", params.as_entire_binding()),
                ("elements", solved.sites.buffer.as_entire_binding()),
                ("lambda", solved.lambda.as_entire_binding()),
                ("epsilon", solved.epsilon.as_entire_binding()),
                ("emitted_once", once.as_entire_binding()),
                ("environment_once", env_once.as_entire_binding()),
                ("values", values.as_entire_binding()),
            ],
        )?;
        let mut enc = gpu.encoder("element values");
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            self.values.1.dispatch(
                &mut pass,
                &bg,
                n.div_ceil(64),
                gpu.limits.max_compute_workgroups_per_dimension,
            );
        }
        gpu.submit(enc);
        Ok(values)
    }

    /// The bytes [`Renderer::primary`] keeps per pixel sample (ray, hit, surface).
    pub const PRIMARY_BYTES_PER_SAMPLE: u64 = 64;

    #[allow(
        clippy::too_many_arguments,
        reason = "the render's inputs, named apart"
    )]
    pub fn render(
        &self,
        gpu: &Gpu,
        gs: &GpuScene,
        bvh: &Bvh,
        solved: &Solved<'_>,
        cam: &Pinhole,
        width: u32,
        height: u32,
        spp: u32,
        seed: u32,
        primary: Option<&PrimaryHits>,
    ) -> Result<Image> {
        let pixels = width as u64 * height as u64;
        let spp = spp.max(1);
        if let Some(p) = primary
            && (p.width, p.height, p.samples.len() as u32) != (width, height, spp)
        {
            return Err(crate::Error::Usage(format!(
                "kept primary hits of {}x{} x {} samples do not fit a {width}x{height} x {spp} render",
                p.width,
                p.height,
                p.samples.len()
            )));
        }
        let pixel = solved.mode == DirectMode::Pixel;
        let subset = indirect_subset(spp, seed, self.shaded_samples);
        // Where the emission-only samples (below) can find an emitter at all: their camera
        // rays elsewhere are not traced. Only for rays traced here (kept hits are traced
        // already) and when some sample is outside the shaded subset.
        let emission_only = pixel && solved.lights.is_empty() && subset.0 > 1;
        // A visible environment is seen wherever a camera ray leaves the scene, so then
        // every sample's rays are traced everywhere.
        let background = gs.environment.visible();
        let use_tiles = primary.is_none() && emission_only && self.skip_dark_rays && !background;
        // Without kept hits, one set of buffers that every sample traces anew: rays and hits
        // for every pixel, and with the emitters' tiles for every index of their span, which
        // counts whole tiles (past the image's edge too).
        let traced_rays = match use_tiles {
            true => pixels.max(super::emitter_tiles::span_capacity(width, height)),
            false => pixels,
        };
        let traced = match primary {
            Some(_) => None,
            None => Some([
                gpu.storage_unbound("camera rays", traced_rays * 32)?,
                gpu.storage_unbound("camera hits", traced_rays * 16)?,
                gpu.storage_unbound("camera surfaces", pixels * 16)?,
            ]),
        };
        let image = gpu.storage("image", pixels * 16)?;
        let pixel_sites = gpu.storage("pixel sites", if pixel { pixels * 80 } else { 80 })?;
        let pixel_site_set = super::centroids::Sites {
            count: pixels as u32,
            buffer: pixel_sites,
        };
        let shade_kernel = &self.shade;
        let features = solved.materials.features;
        let hit_sites = self.hit_sites.get(gpu, features)?;
        let emission_sample = self.emission_sample.get(gpu, features)?;
        let emission_batch = self.emission_batch.get(gpu, features)?;
        // One bind group serves both: one file and variant, one stage in the compile cache.
        debug_assert!(std::sync::Arc::ptr_eq(
            &emission_sample.stage,
            &emission_batch.stage
        ));
        let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
        let nee = solved.nee.as_ref().filter(|_| pixel);
        let sky = solved.environment.as_ref().filter(|_| pixel);
        // The environment's per-pixel light where no next-event buffer carries it: written
        // by each shaded sample in turn.
        let sky_only = match (sky, nee) {
            (Some(_), None) => Some(gpu.storage("pixel environment light", pixels * 16)?),
            _ => None,
        };
        let emitter_tiles = match use_tiles {
            true => {
                Some(
                    self.emitter_tiles
                        .tiles(gpu, gs, solved.materials, cam, (width, height))?,
                )
            }
            false => None,
        };
        // What each element carries into the image: lambda (basis mode) or its indirect
        // irradiance h_k, made once here (pixel mode).
        let values = match pixel {
            true => Some(self.element_values(gpu, solved)?),
            false => None,
        };
        let values = values.as_ref().unwrap_or(solved.lambda);
        // The indirect term's and the next-event estimate's weight at sample k (pixel mode:
        // the shaded subset's step, or 0 outside it).
        let shade_of = |k: u32| {
            if pixel {
                indirect_scale(k, spp, subset)
            } else {
                1.0
            }
        };
        // The next-event rays of a pixel's shaded samples are one stratified pattern: each
        // shaded sample takes its slot of it, in order.
        let shaded = self.shaded_count(spp, seed, solved.mode);
        debug_assert_eq!(
            shaded,
            (0..spp).filter(|&k| shade_of(k) > 0.0).count() as u32
        );
        // The basis once per pixel where more than one sample would evaluate it.
        let reuse = self.basis_reuse && shaded > 1;
        let cache = gpu.storage(
            "basis at pixel centres",
            if reuse { pixels * 96 } else { 96 },
        )?;
        let mut slot = 0u32;
        // Bound as the emission sample's span where it has none (never read then).
        let no_span = gpu.storage("no emitter span", 16)?;
        // Camera rays of one sample (None: through the pixel centres) into `buffers`, and the
        // hits of pixels `first .. first + len` (and their surfaces); the rays of every pixel
        // with the first range.
        let trace_into = |enc: &mut wgpu::CommandEncoder,
                          [rays, hits, surfaces]: [&wgpu::Buffer; 3],
                          sample: Option<(u32, u32, u32)>,
                          surface: bool,
                          tiles: Option<&CameraTiles>,
                          (first, len): (u32, u32)|
         -> Result<()> {
            if first == 0 {
                self.raygen
                    .encode_camera_sample(gpu, enc, gs, rays, width, height, cam, sample, tiles)?;
            }
            let range = (first as u64, len as u64);
            // Neighbouring pixels' rays: four a walk.
            self.caster
                .encode_closest_in(gpu, enc, bvh, (rays, hits), range, Walk::Four, None)?;
            if surface {
                self.caster
                    .encode_surface_range(gpu, enc, gs, hits, surfaces, range)?;
            }
            Ok(())
        };
        // The per-pixel passes in ranges of at most `gpu.caps.pixels`, a submission each
        // (src/gpu/submit.rs).
        let pieces = || gpu.caps.pixel_ranges(pixels as u32);
        // The render's pass over the support grid (`kernel` of `stage`: the samples, or the
        // pixel centres) for pixels `first_pixel ..` of `here`, rays, hits and surfaces bound.
        let shade_pass = |label: &str,
                          (stage, kernel): &(
            std::sync::Arc<crate::gpu::kernel::Stage>,
            crate::gpu::kernel::Kernel,
        ),
                          params: &RenderParams,
                          [rays, hits, surfaces]: [&wgpu::Buffer; 3],
                          [direct_buf, emitted_buf]: [&wgpu::Buffer; 2],
                          here: u32|
         -> Result<()> {
            let params = gpu.uniform("render params", params);
            let [a, b, c] = solved.support_grid.bindings();
            let bg = stage.bind(
                gpu,
                &[
                    a,
                    b,
                    c,
                    ("params", params.as_entire_binding()),
                    ("rays", rays.as_entire_binding()),
                    ("hits", hits.as_entire_binding()),
                    ("surfaces", surfaces.as_entire_binding()),
                    ("material_flags", solved.materials.flags.as_entire_binding()),
                    ("elements", solved.sites.buffer.as_entire_binding()),
                    ("radii", solved.radii.buffer.as_entire_binding()),
                    ("values", values.as_entire_binding()),
                    ("pixel_sites", pixel_site_set.buffer.as_entire_binding()),
                    ("pixel_direct", direct_buf.as_entire_binding()),
                    ("pixel_emitted", emitted_buf.as_entire_binding()),
                    ("image", image.as_entire_binding()),
                    ("cache", cache.as_entire_binding()),
                ],
            )?;
            let mut enc = gpu.encoder(label);
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                kernel.dispatch(&mut pass, &bg, here.div_ceil(64), max_dim);
            }
            gpu.submit(enc);
            Ok(())
        };
        // `first_sample`: this pass writes the image rather than adding to it.
        let params_for = |first_sample: bool,
                          first_pixel: u32,
                          indirect_scale: f32,
                          punctual: bool| RenderParams {
            pixels: pixels as u32,
            num_elements: solved.sites.count,
            basis: solved.basis as u32,
            first: first_sample as u32,
            weight: 1.0 / spp as f32,
            pixel_mode: pixel as u32,
            nee: (nee.is_some() || sky.is_some()) as u32,
            indirect_scale,
            punctual: punctual as u32,
            first_pixel,
            reuse: reuse as u32,
            emitted_scale: solved.kernel.scale(),
        };
        // Bound where a pass has no pixel light of that kind (never read then): one for the
        // whole render.
        let unbound = gpu.storage("no pixel light", 16)?;
        // The basis at the pixel centres' hits, once, for the shaded samples to reuse
        // (wgsl/render_basis.wgsl `cache_main`): in the sample buffers, which sample 0
        // overwrites, or in buffers of its own when the samples' hits are kept.
        if reuse {
            let own;
            let centre: [&wgpu::Buffer; 3] = match &traced {
                Some([r, h, s]) => [r, h, s],
                None => {
                    own = [
                        gpu.storage_unbound("centre rays", pixels * 32)?,
                        gpu.storage_unbound("centre hits", pixels * 16)?,
                        gpu.storage_unbound("centre surfaces", pixels * 16)?,
                    ];
                    [&own[0], &own[1], &own[2]]
                }
            };
            let centre_kernel = &self.centre_basis;
            for (first, len) in pieces() {
                let mut enc = gpu.encoder("centre rays");
                trace_into(&mut enc, centre, None, true, None, (first, len))?;
                gpu.submit(enc);
                shade_pass(
                    "centre basis",
                    centre_kernel,
                    // The centre pass writes the cache, not the image.
                    &params_for(false, first, 1.0, false),
                    centre,
                    [&unbound, &unbound],
                    len,
                )?;
            }
        }
        // The environment behind the scene for one sample whose rays and hits are all in
        // `rays` and `hits`, after the sample's own pass.
        let show_background = |rays: &wgpu::Buffer, hits: &wgpu::Buffer| -> Result<()> {
            if !background {
                return Ok(());
            }
            for (first, len) in pieces() {
                let (f, n) = (first as u64, len as u64);
                let params = gpu.uniform(
                    "background params",
                    &BackgroundParams {
                        pixels: len,
                        weight: 1.0 / spp as f32,
                        pad: [0; 2],
                    },
                );
                let [env0, env1] = gs.environment.bindings();
                let bg = self.background.0.bind(
                    gpu,
                    &[
                        ("params", params.as_entire_binding()),
                        ("rays", crate::trace::range(rays, f, n, 32)),
                        ("hits", crate::trace::range(hits, f, n, 16)),
                        ("image", crate::trace::range(&image, f, n, 16)),
                        env0,
                        env1,
                    ],
                )?;
                let mut enc = gpu.encoder("background");
                {
                    let mut pass = enc.begin_compute_pass(&Default::default());
                    self.background
                        .1
                        .dispatch(&mut pass, &bg, len.div_ceil(64), max_dim);
                }
                gpu.submit(enc);
            }
            Ok(())
        };
        // The span's length, once (a readback of its header), to put consecutive
        // emission-only samples into one submission (`Gpu::make_room` keeps it within the
        // cap), and that submission, open.
        let span_pixels = match &emitter_tiles {
            Some(t) => t.span_pixels(gpu)?,
            None => 0,
        };
        let mut batch: Option<crate::gpu::submit::Encoder> = None;
        // Submit what the open submission holds, before any other submission of the render.
        let flush = |batch: &mut Option<crate::gpu::submit::Encoder>| {
            if let Some(enc) = batch.take() {
                gpu.submit(enc);
            }
        };
        // Samples below this were taken by a run of emission-only samples in one pass.
        let mut skip_to = 0u32;
        for k in 0..spp {
            if k < skip_to {
                continue;
            }
            let [rays, hits, surfaces] = match (&traced, primary) {
                (Some(t), _) => t,
                (None, Some(p)) => &p.samples[k as usize],
                (None, None) => unreachable!("traced exists without kept hits"),
            };
            // This sample's camera rays (every pixel's, with the first range) and the hits
            // of pixels `first .. first + len` (and their surfaces), unless kept.
            let trace = |enc: &mut wgpu::CommandEncoder,
                         surface: bool,
                         tiles: Option<&CameraTiles>,
                         range: (u32, u32)|
             -> Result<()> {
                if traced.is_some() {
                    let sample = if spp == 1 { None } else { Some((seed, k, spp)) };
                    trace_into(enc, [rays, hits, surfaces], sample, surface, tiles, range)?;
                }
                Ok(())
            };
            let shade_scale = shade_of(k);
            let shade_slot = slot;
            if shade_scale > 0.0 {
                slot += 1;
            }
            // A sample outside the shaded subset, in a scene without punctual lights, takes
            // only the emitted radiance at its hit: one pass after the closest hits.
            if shade_scale == 0.0 && solved.lights.is_empty() {
                // Past the first sample (which writes every pixel), the sample runs over the
                // emitters' tile rows alone: every other pixel would add 0.
                let span = emitter_tiles.as_ref().filter(|_| k > 0);
                // Pixels `f .. f + n` (rays, hits and image bound as that range, so the
                // shader's pixel count is the range's); in the span, piece `f .. f + n` of
                // its pixels, rays and hits bound as that range and the image whole.
                // With `per` > 1, rays and hits `f .. f + n` are `per` samples of each of
                // the span's n / per pixels (emission_batch_main).
                let bind = |(f, n): (u64, u64), span_buf: &wgpu::Buffer, per: u32| {
                    let params = gpu.uniform(
                        "emission sample params",
                        &EmissionSampleParams {
                            pixels: (n / per as u64) as u32,
                            first: (k == 0) as u32,
                            weight: 1.0 / spp as f32,
                            in_span: span.is_some() as u32,
                            span_first: if span.is_some() { f as u32 } else { 0 },
                            tile: span.map_or(0, |t| t.tile),
                            tiles_x: span.map_or(0, |t| t.tiles_x),
                            width,
                            height,
                            span_samples: per,
                            pad: [0; 2],
                        },
                    );
                    let [mat0, mat1, mat2, mat3] = solved.materials.bindings();
                    emission_sample.stage.bind(
                        gpu,
                        &[
                            ("params", params.as_entire_binding()),
                            ("material_ids", gs.material_ids.as_entire_binding()),
                            mat0,
                            mat1,
                            mat2,
                            mat3,
                            ("normals", gs.normals.as_entire_binding()),
                            ("rays", crate::trace::range(rays, f, n, 32)),
                            ("hits", crate::trace::range(hits, f, n, 16)),
                            (
                                "image",
                                match span {
                                    Some(_) => image.as_entire_binding(),
                                    None => crate::trace::range(&image, f, n, 16),
                                },
                            ),
                            ("span", span_buf.as_entire_binding()),
                        ],
                    )
                };
                // The run of emission-only samples from k that one pass over the span can
                // take: as many as the traced buffers and the submission cap hold a span of
                // (at most 64 a pass), 1 where even two do not fit.
                let run = match span {
                    Some(_) if span_pixels > 0 => {
                        let room = traced_rays.min(gpu.caps.pixels as u64) / span_pixels as u64;
                        (k..spp)
                            .take(room.min(64) as usize)
                            .take_while(|&q| shade_of(q) == 0.0)
                            .count() as u32
                    }
                    _ => 1,
                };
                // This sample's (and a run's) camera rays over the span.
                let span_rays = |enc: &mut wgpu::CommandEncoder, which: SpanRays<'_>| {
                    let sample = Some((seed, k, spp));
                    self.raygen.encode_camera_span(
                        gpu,
                        enc,
                        gs,
                        rays,
                        (width, height),
                        cam,
                        sample,
                        which,
                    )
                };
                match span {
                    Some(t) if run > 1 => {
                        // Samples k .. k + run at once: their camera rays (a pixel's run
                        // consecutive), closest hits (four of a pixel's a walk) and one pass
                        // adding them in sample order (the same image as one at a time).
                        let count = span_pixels as u64 * run as u64;
                        let bg = bind((0, count), &t.span, run)?;
                        let enc = batch.get_or_insert_with(|| gpu.encoder("emission sample"));
                        gpu.make_room(enc, count, gpu.caps.pixels as u64);
                        let which = SpanRays::Samples {
                            tiles: t,
                            span: span_pixels,
                            per: run,
                        };
                        span_rays(enc, which)?;
                        self.caster.encode_closest_in(
                            gpu,
                            enc,
                            bvh,
                            (rays, hits),
                            (0, count),
                            Walk::Four,
                            None,
                        )?;
                        {
                            let mut pass = enc.begin_compute_pass(&Default::default());
                            emission_batch.dispatch(
                                &mut pass,
                                &bg,
                                span_pixels.div_ceil(64),
                                max_dim,
                            );
                        }
                        skip_to = k + run;
                    }
                    Some(t) => {
                        // The span's pieces, each an indirect dispatch of the piece's size
                        // (0 workgroups past the span's end, so those are not recorded),
                        // and consecutive samples in one submission while their pixels
                        // stay within the cap: no submission grows with the span
                        // (src/gpu/submit.rs), and a small span is not a submission a
                        // sample (BENCHMARKS.md "Fewer shaded samples").
                        for (piece, &(first, len)) in t.pieces.iter().enumerate() {
                            if first >= span_pixels {
                                break;
                            }
                            let bg = bind((first as u64, len as u64), &t.span, 1)?;
                            let enc = batch.get_or_insert_with(|| gpu.encoder("emission sample"));
                            let here = len.min(span_pixels - first) as u64;
                            gpu.make_room(enc, here, gpu.caps.pixels as u64);
                            span_rays(enc, SpanRays::Piece(t, piece))?;
                            self.caster.encode_closest_span(
                                gpu,
                                enc,
                                bvh,
                                (rays, hits),
                                (t, piece),
                            )?;
                            {
                                let mut pass = enc.begin_compute_pass(&Default::default());
                                emission_sample.dispatch_indirect(
                                    &mut pass,
                                    &bg,
                                    &t.span_groups,
                                    12 * piece as u64,
                                );
                            }
                        }
                    }
                    None => {
                        flush(&mut batch);
                        for (first, len) in pieces() {
                            let bg = bind((first as u64, len as u64), &no_span, 1)?;
                            let mut enc = gpu.encoder("emission sample");
                            trace(&mut enc, false, emitter_tiles.as_ref(), (first, len))?;
                            {
                                let mut pass = enc.begin_compute_pass(&Default::default());
                                emission_sample.dispatch(&mut pass, &bg, len.div_ceil(64), max_dim);
                            }
                            gpu.submit(enc);
                        }
                    }
                }
                show_background(rays, hits)?;
                continue;
            }
            // What the emission-only samples before this one recorded goes first.
            flush(&mut batch);
            // Pixel mode: the hits' sites and their direct light first (the scene's tree).
            let direct = if pixel {
                for (first, len) in pieces() {
                    // wgsl/hit_sites.wgsl works per index, so it takes the range as bindings.
                    let (f, n) = (first as u64, len as u64);
                    let [mat0, mat1, mat2, mat3] = solved.materials.bindings();
                    let hit_bg = hit_sites.stage.bind(
                        gpu,
                        &[
                            ("material_ids", gs.material_ids.as_entire_binding()),
                            mat0,
                            mat1,
                            mat2,
                            mat3,
                            ("positions", gs.positions.as_entire_binding()),
                            ("rays", crate::trace::range(rays, f, n, 32)),
                            ("hits", crate::trace::range(hits, f, n, 16)),
                            ("surfaces", crate::trace::range(surfaces, f, n, 16)),
                            (
                                "pixel_sites",
                                crate::trace::range(&pixel_site_set.buffer, f, n, 80),
                            ),
                        ],
                    )?;
                    let mut enc = gpu.encoder("primary sites");
                    trace(&mut enc, true, None, (first, len))?;
                    {
                        let mut pass = enc.begin_compute_pass(&Default::default());
                        hit_sites.dispatch(&mut pass, &hit_bg, len.div_ceil(64), max_dim);
                    }
                    gpu.submit(enc);
                }
                if solved.lights.is_empty() {
                    None
                } else {
                    Some(
                        self.emission
                            .compute(gpu, bvh, gs, solved.lights, &pixel_site_set)?,
                    )
                }
            } else {
                None
            };
            let direct_buf = direct.as_ref().map_or(&unbound, |d| &d.direct_irradiance);
            // The emitters' direct light at the same pixel sites: this shaded sample's share of
            // the pixel's stratified pattern of shadow rays.
            let emitted = match nee.filter(|_| shade_scale > 0.0) {
                Some(x) => Some(self.emitters.irradiance(
                    gpu,
                    bvh,
                    gs,
                    solved.materials,
                    x.emitters,
                    &pixel_site_set,
                    x.samples,
                    seed.wrapping_mul(0x9e37_79b9),
                    (shade_slot, shaded),
                )?),
                None => None,
            };
            // Pixel mode traced this sample's camera rays above, for the pixel sites.
            if !pixel {
                for piece in pieces() {
                    let mut enc = gpu.encoder("camera rays");
                    trace(&mut enc, true, None, piece)?;
                    gpu.submit(enc);
                }
            }
            // The environment's direct light at the same pixel sites, added to the emitters'
            // (or on its own): the same buffer carries both into the render.
            let emitted = match sky.filter(|_| shade_scale > 0.0) {
                Some(x) => {
                    let (buf, accumulate) = match (emitted, &sky_only) {
                        (Some(b), _) => (b, true),
                        (None, Some(b)) => (b.clone(), false),
                        (None, None) => unreachable!("sky_only exists where nee does not"),
                    };
                    x.sampler.irradiance(
                        gpu,
                        bvh,
                        gs,
                        &pixel_site_set,
                        x.rays,
                        seed.wrapping_mul(0x85eb_ca6b) ^ shade_slot.wrapping_mul(0x2545_f491),
                        (&buf, accumulate),
                    )?;
                    Some(buf)
                }
                None => emitted,
            };
            let emitted_buf = emitted.as_ref().unwrap_or(&unbound);
            for (first_pixel, here) in pieces() {
                shade_pass(
                    "render",
                    shade_kernel,
                    &params_for(k == 0, first_pixel, shade_scale, direct.is_some()),
                    [rays, hits, surfaces],
                    [direct_buf, emitted_buf],
                    here,
                )?;
            }
            show_background(rays, hits)?;
        }
        flush(&mut batch);
        let px: Vec<[f32; 4]> = gpu.read(&image, pixels as usize)?;
        Ok(Image {
            width,
            height,
            gap_pixels: px.iter().filter(|p| p[3] > 0.0).count() as u64,
            gap_fraction: px.iter().map(|p| p[3]).collect(),
            radiance: px.iter().map(|p| [p[0], p[1], p[2]]).collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_indirect_subset_takes_each_sample_once_over_the_offsets() {
        for want in [1, 4, 8, 16, 40] {
            for spp in 1..=300u32 {
                let (step, _) = indirect_subset(spp, 0, want);
                let shaded = (spp / step).max(1);
                assert!(step == 1 || shaded >= want, "spp {spp}: step {step}");
                let mut times = vec![0u32; spp as usize];
                for offset in 0..step {
                    let taken: Vec<u32> = (0..spp)
                        .filter(|&k| indirect_scale(k, spp, (step, offset)) > 0.0)
                        .collect();
                    assert_eq!(taken.len() as u32, shaded, "spp {spp}, offset {offset}");
                    // Past one sample a row: distinct columns where they fit, none two
                    // columns further apart than the width over the subset's size rounds up
                    // to (a diagonal through consecutive columns would leave half the pixel
                    // out).
                    let (a, _) = crate::trace::sample_grid(spp);
                    let mut columns: Vec<u32> = taken.iter().map(|k| k % a).collect();
                    columns.sort_unstable();
                    columns.dedup();
                    if step >= a && shaded <= a {
                        assert_eq!(columns.len() as u32, shaded, "spp {spp}, step {step}");
                        let gap = a.div_ceil(shaded);
                        let widest = columns
                            .windows(2)
                            .map(|w| w[1] - w[0])
                            .chain([a + columns[0] - columns[columns.len() - 1]])
                            .max()
                            .unwrap_or(a);
                        assert!(widest <= gap, "spp {spp}, step {step}: {columns:?}");
                    }
                    for k in taken {
                        times[k as usize] += 1;
                        assert_eq!(indirect_scale(k, spp, (step, offset)), step as f32);
                    }
                }
                assert!(
                    times.iter().all(|&t| t == 1),
                    "spp {spp}, want {want}: {times:?}"
                );
            }
        }
        let want = INDIRECT_SAMPLES;
        // 64 samples on 8 x 8: 16 of them, two in every row and column of the grid.
        assert_eq!(indirect_subset(64, 5, want).0, 4);
        assert_eq!(indirect_subset(16, 5, want), (1, 0));
        // 256 on 16 x 16, 8 wanted: every other row's diagonal cell.
        assert_eq!(indirect_subset(256, 5, 8).0, 32);
        // The subset sizes the --spp help and README quote.
        for (spp, shaded) in [
            (32, 16),
            (64, 16),
            (128, 16),
            (256, 16),
            (100, 20),
            (1000, 20),
        ] {
            assert_eq!(spp / indirect_subset(spp, 0, want).0, shaded, "spp {spp}");
        }
        for spp in [17, 31, 1021] {
            assert_eq!(
                indirect_subset(spp, 0, want).0,
                1,
                "spp {spp}: every sample shaded"
            );
        }
    }
}
