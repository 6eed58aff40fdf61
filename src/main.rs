//! The gpurad command line. Errors go to stderr as one line and a non-zero exit.

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use gpurad::gpu::{self, BackendChoice, Gpu};
use gpurad::scene::{self, LoadOptions, SceneInfo};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "gpurad",
    version,
    about = "Meshless finite-element radiosity on the GPU",
    long_about = "Meshless finite-element radiosity on the GPU.\n\n\
                  `gpurad SCENE --out IMAGE` solves the scene's diffuse global illumination \
                  and renders it (.png tonemapped, .exr linear radiance); the subcommands \
                  inspect scenes and adapters and run benchmarks.",
    subcommand_negates_reqs = true
)]
struct Cli {
    #[command(flatten)]
    global: Global,
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    render: RenderArgs,
}

#[derive(Args)]
struct RenderArgs {
    /// glTF 2.0 scene (.gltf or .glb) to solve and render.
    #[arg(value_name = "SCENE", required = true)]
    path: Option<PathBuf>,
    /// Output image: .png (exposure, filmic tonemap, sRGB) or .exr (linear radiance B/pi).
    #[arg(long, value_name = "FILE", required = true)]
    out: Option<PathBuf>,
    #[command(flatten)]
    load: LoadArgs,
    #[command(flatten)]
    solve: SolveArgs,
    /// Image width in pixels.
    #[arg(long, default_value_t = 800, value_parser = clap::value_parser!(u32).range(1..=8192))]
    width: u32,
    /// Image height in pixels (default: from the camera's aspect ratio, else 3:4 of the width).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=8192))]
    height: Option<u32>,
    /// Direct light: per pixel (sharp shadows of punctual lights, full texture detail,
    /// indirect light from the basis) or, as the seed paper, everything from the basis.
    #[arg(long, value_enum, default_value_t = DirectArg::Pixel)]
    direct: DirectArg,
    /// Pixel mode: shadow rays per shaded sample to the emissive surfaces (next-event
    /// estimation of their direct light) and, with --environment, N cosine shadow rays and
    /// (with a map whose --environment-draws is not 0) N directions drawn from it to the
    /// environment (sharp shadows of its sun); 0 takes both from the basis instead. Past 16
    /// spp only a subset of a pixel's samples is shaded (see --spp, --shaded-samples): 16 N
    /// shadow rays a pixel to the emitters at 32, 64, 128 or 256 spp, and 16 N or 32 N to the
    /// environment, with the default 16 shaded samples.
    /// A pixel's shadow rays to the emitters are stratified together over them (one
    /// correlated multi-jittered pattern).
    #[arg(long, value_name = "N", default_value_t = 4, value_parser = clap::value_parser!(u32).range(0..=256))]
    nee: u32,
    /// Samples per pixel, correlated multi-jittered. In pixel mode, past 16 the basis's
    /// indirect term and the emitters' next-event estimate are evaluated at a stratified
    /// subset of them (weighted to stay unbiased), the emitted radiance, materials and
    /// punctual lights' direct light at every one. The subset holds at least
    /// --shaded-samples (16) samples: 16 at 32, 64, 128 or 256 spp, 20 at 100 or 1000, and
    /// all of them when the samples' grid has no divisor that leaves 16 (17 to 31, or a
    /// prime spp).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1024))]
    spp: u32,
    /// Where the shaded samples take the basis's value: `on` evaluates it once per pixel at
    /// the hit of the ray through the pixel centre, and a shaded sample on the same surface
    /// within 0.15 of the smallest support there takes that value, corrected by its
    /// gradient; the others (across an edge) evaluate the basis themselves. `off`: every
    /// shaded sample does. Only with more than one shaded sample a pixel.
    #[arg(long, value_enum, default_value_t = OnOff::On)]
    basis_reuse: OnOff,
    /// Pixel mode past this many spp: how many of a pixel's samples at least evaluate the
    /// basis's indirect term and the next-event estimate (see --spp); the rest take the
    /// emitted radiance and, with punctual lights, the materials and those lights' direct
    /// light. Fewer are faster (the shadow rays and the basis walk are most of a shaded
    /// sample's cost) and resolve that light across texture and geometry edges less well
    /// (BENCHMARKS.md "Fewer shaded samples").
    #[arg(long, value_name = "N", default_value_t = gpurad::solve::render::INDIRECT_SAMPLES, value_parser = clap::value_parser!(u32).range(1..=1024))]
    shaded_samples: u32,
    /// Before the solve, solve and render a small version of the job (100 elements, at most
    /// 16 rays, 16 x 16 pixels, the other options as given) and drop it, so that the stage
    /// times in the log and in --stats do not hold each pipeline's first dispatch (lavapipe
    /// compiles its machine code then): the counterpart of the path tracer's warm-up render
    /// in BENCHMARKS.md's comparisons. The compilation is paid either way, outside the
    /// stages with this flag; the process takes longer by the small job's own work.
    #[arg(long)]
    warm_up: bool,
    /// Camera of the scene to render (default: the first; a scene without one gets an
    /// automatic camera that frames its bounds).
    /// `all` renders every camera of the scene from one solve, to FILE with `_cam<N>`
    /// before its extension.
    #[arg(long, value_name = "N|all", value_parser = parse_camera)]
    camera: Option<CameraArg>,
    /// Exposure multiplier for PNG output (default: automatic, log-average luminance to 0.18).
    #[arg(long, value_parser = parse_exposure)]
    exposure: Option<f32>,
    /// Write per-stage times and counts as JSON.
    #[arg(long, value_name = "FILE")]
    stats: Option<PathBuf>,
    /// A debug view instead of the image (the seed paper's figures 3, 5, 7; README.md):
    /// `centroids` (the render with a dot at each centroid the camera sees; also
    /// <stem>_centroids.csv; PNG only), `site-distance [K]` (the site distance from site K,
    /// default the site nearest the surface at the image centre; the Euclidean distance in
    /// <stem>_euclidean.<ext>), `element K` (the single bounce R e_K from element K alone,
    /// in the basis).
    #[arg(long, value_names = ["VIEW", "K"], num_args = 1..=2)]
    view: Option<Vec<String>>,
}

/// The solve's options, shared by the render and `gpurad bake`.
#[derive(Args)]
struct SolveArgs {
    /// Number of centroids (basis elements), sampled area-uniformly. The pairwise transfer
    /// estimator stores n^2 entries and casts n^2 visibility rays; the gather estimator
    /// stores about --rays x 15 entries per element, in chunks within the binding limit.
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u32).range(2..=4_000_000))]
    centroids: u32,
    /// Place centroids by dart throwing with this minimum separation (scene units) instead
    /// of --centroids (the seed paper's validation uses 3).
    #[arg(long, value_name = "D", value_parser = parse_separation, conflicts_with = "centroids")]
    min_separation: Option<f32>,
    /// Transfer estimator: pairwise (the paper's, dense, n^2 visibility rays) or gather
    /// (--rays cosine rays per element, sparse). Default: gather (measured faster for the
    /// same error on the Cornell box, BENCHMARKS.md).
    #[arg(long, value_enum)]
    transfer: Option<TransferArg>,
    /// Point-source intensity of an element in the pairwise estimator: the integral of its
    /// basis function over the surface (Monte Carlo, 32 points per element), or the seed
    /// paper's estimate from its radius (pi alpha^2 / m; 2 pi alpha^2 for the Gaussian).
    #[arg(long, value_enum, default_value_t = WeightsArg::Integral)]
    weights: WeightsArg,
    /// Gather rays per element (--transfer gather).
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u32).range(1..=4096))]
    rays: u32,
    /// What the gather estimator keeps at each ray's hit: every element whose basis
    /// function covers it, with its value (full), or one of them drawn with probability
    /// equal to its value (sampled: unbiased, R about 9x smaller and the iteration 6-8x
    /// faster than with the full lists before their rows were merged, a little noisier).
    #[arg(long, value_enum, default_value_t = GatherListsArg::Full)]
    gather_lists: GatherListsArg,
    /// m: the radius of an element reaches its m-th nearest other centroid.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=32))]
    neighbors: u32,
    /// Which centroids phi_L's radius counts among the m nearest: those whose normals face
    /// within 90 degrees of the element's, as the site distance of phi_S and phi_G does
    /// (facing: no support shrinks for a perpendicular face that phi_L gives no weight,
    /// which removes most coverage gaps at a box's edges), or all of them (all: the seed
    /// paper's and `gpurad validate`'s).
    #[arg(long, value_enum, default_value_t = NeighborSetArg::DEFAULT)]
    radius_neighbors: NeighborSetArg,
    /// phi_L: probes per element, sampled over the surface like the centroids; wherever no
    /// element covers one, the nearest facing centroid's radius grows to cover it (no
    /// coverage gaps at the probes: gaps render magenta and lose the light of gather rays
    /// that land there). 0 keeps the nominal radii (the seed paper's basis and `gpurad
    /// validate`'s). The pairwise estimator's `--weights radius` (pi alpha^2 / m) reads a
    /// grown radius as it is; its default integral weights measure the grown support.
    #[arg(long, default_value_t = gpurad::solve::coverage::DEFAULT_PROBES,
          value_parser = clap::value_parser!(u32).range(0..=256))]
    gap_probes: u32,
    /// phi_L: bound each element's radius by K times the harmonic mean distance that 16
    /// cosine rays from its centroid travel before they hit something (the irradiance
    /// cache's validity radius), so that an element in a narrow gap (the ceiling above a
    /// light hung just under it, a wall behind a picture) keeps the gap's light, or its
    /// shadow, off the open surface beside it. Runs before the gap fill. 0 keeps the nominal
    /// radii (the seed paper's basis and `gpurad validate`'s).
    #[arg(long, default_value_t = gpurad::solve::occlusion::DEFAULT_REACH,
          value_parser = parse_reach)]
    radius_occlusion: f32,
    /// Basis: Lehtinen's (partition of unity), a Gaussian radial basis, or Shepard's.
    #[arg(long, value_enum, default_value_t = BasisArg::Lehtinen)]
    basis: BasisArg,
    /// Basis groups: at a point, the elements of its own material where any covers it, else
    /// all of them (material: a light quad under a ceiling or a rug on a floor keeps its own
    /// light instead of mixing with the surface its supports reach), or every element
    /// everywhere (none: the seed paper's basis and `gpurad validate`'s).
    #[arg(long, value_enum, default_value_t = BasisGroupsArg::DEFAULT)]
    basis_groups: BasisGroupsArg,
    /// Transport kernel: physical (rho/pi) or the seed paper's (rho/(2 pi)).
    #[arg(long, value_enum, default_value_t = KernelArg::Physical)]
    kernel: KernelArg,
    /// Stop iterating when the largest relative change falls below this.
    #[arg(long, default_value_t = 1e-4, value_parser = parse_tolerance)]
    tolerance: f32,
    /// Stop iterating after this many iterations at most.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    max_iterations: u32,
    /// How the iteration steps: Chebyshev's acceleration of the Jacobi steps (after six
    /// plain steps, whose residuals estimate R's spectral radius, at most the largest row
    /// sum of |R|; the estimate raised where the steps converge more slowly than it predicts,
    /// and plain steps again where a relative residual grows 8-fold) or the plain Jacobi /
    /// Neumann steps. The same fixed point and stopping rule either way.
    #[arg(long, value_enum, default_value_t = IterationArg::Chebyshev)]
    iteration: IterationArg,
    /// Seed of the centroid sampling and pixel jitter.
    #[arg(long, default_value_t = 1)]
    seed: u32,
    /// Write the elements and the transfer matrix R to FILE after the solve, for
    /// --load-transfer (R depends on the geometry, albedo and these options, not on the
    /// lights or emission).
    #[arg(long, value_name = "FILE")]
    save_transfer: Option<PathBuf>,
    /// Reuse a transfer saved by --save-transfer for this scene: only the emission vector,
    /// the iteration and the render run. The scene's geometry and albedo must match the
    /// file's (its lights and emission strengths may differ); element options not given
    /// are the file's, and given ones must equal them.
    #[arg(long, value_name = "FILE")]
    load_transfer: Option<PathBuf>,
    /// Light from outside the scene, for files that bring none of their own: `R,G,B` (or
    /// one grey value) of linear radiance arriving from every direction, or an
    /// equirectangular (latitude-longitude) Radiance .hdr or OpenEXR .exr image, its top
    /// row straight up (+Y), its centre column looking along -Z. It lights every surface
    /// from the part of the sky it sees (through the gather rays that leave the scene) and
    /// everything that light reaches, and is drawn behind the scene. One that sends no
    /// light (black, or strength 0) is dropped with a warning: no rays are cast for it.
    #[arg(long, value_name = "R,G,B|FILE")]
    environment: Option<String>,
    /// Multiplies the environment's radiance.
    #[arg(long, value_name = "S", default_value_t = 1.0, requires = "environment", allow_hyphen_values = true, value_parser = parse_strength)]
    environment_strength: f32,
    /// Turns the environment about +Y by this many degrees (counter-clockwise seen from
    /// above).
    #[arg(long, value_name = "DEG", default_value_t = 0.0, requires = "environment", allow_hyphen_values = true, value_parser = parse_rotation)]
    environment_rotation: f32,
    /// Whether the render shows the environment where camera rays leave the scene (off:
    /// black there; it lights the scene either way).
    #[arg(long, value_enum, default_value_t = OnOff::On, requires = "environment")]
    environment_visible: OnOff,
    /// With an environment map: directions drawn per element by the map's brightness
    /// (shadow rays, combined with the gather rays by multiple importance sampling), so a
    /// small bright sun in the map is found; 0 leaves the map to the cosine rays alone, in
    /// the elements and in the render's per-pixel estimate (--nee) too.
    #[arg(long, value_name = "N", default_value_t = gpurad::scene::environment::DEFAULT_DRAWS, requires = "environment", value_parser = clap::value_parser!(u32).range(0..=1024))]
    environment_draws: u32,
    /// The element options given on the command line (filled after parsing).
    #[arg(skip)]
    given: Vec<String>,
}

/// A finite number for which `ok` holds, or "VALUE `complaint`" (the float flags' parsers).
fn finite_where(s: &str, ok: fn(f32) -> bool, complaint: &str) -> Result<f32, String> {
    let v: f32 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if v.is_finite() && ok(v) {
        Ok(v)
    } else {
        Err(format!("{v} {complaint}"))
    }
}

fn parse_rotation(s: &str) -> Result<f32, String> {
    finite_where(
        s,
        |v| (-3600.0..=3600.0).contains(&v),
        "is outside [-3600, 3600] degrees",
    )
}

/// `--radius-occlusion`: 0 (off) or a K in (0, 100].
fn parse_reach(s: &str) -> Result<f32, String> {
    finite_where(
        s,
        |v| (0.0..=100.0).contains(&v),
        "is outside [0, 100] (0: off)",
    )
}

/// The options R depends on, by clap id: with --load-transfer the file supplies those not
/// given.
const ELEMENT_FLAGS: [&str; 13] = [
    "centroids",
    "min_separation",
    "seed",
    "neighbors",
    "radius_neighbors",
    "gap_probes",
    "radius_occlusion",
    "basis_groups",
    "basis",
    "transfer",
    "weights",
    "rays",
    "gather_lists",
];

impl SolveArgs {
    /// Set `--environment` (with its strength, rotation and visibility) on a loaded scene.
    fn light_scene(&self, scene: &mut gpurad::scene::Scene) -> Result<()> {
        let Some(value) = &self.environment else {
            return Ok(());
        };
        let mut env =
            gpurad::scene::Environment::parse(value)?.with_strength(self.environment_strength)?;
        env.rotation_deg = self.environment_rotation;
        env.visible = self.environment_visible == OnOff::On;
        env.draws = self.environment_draws;
        log::info!("environment: {}", env.describe());
        if env.is_black() {
            // Its rays would all gather zero, and its background is the same black as none.
            log::warn!(
                "--environment {value}: it sends no light (black, or strength 0); rendered as without an environment"
            );
            return Ok(());
        }
        scene.environment = Some(std::sync::Arc::new(env));
        Ok(())
    }

    /// The solve's options. The image fields (width, height, spp, direct, nee) are
    /// placeholders: the render sets them (`SolveOptions { width, .., ..args.options() }`);
    /// the solve itself does not read them.
    fn options(&self) -> gpurad::solve::pipeline::SolveOptions {
        use gpurad::solve::integrals::PairwiseWeights;
        use gpurad::solve::pipeline::{Sampling, SolveOptions};
        SolveOptions {
            sampling: match self.min_separation {
                Some(d) => Sampling::MinSeparation(d),
                None => Sampling::Count(self.centroids),
            },
            transfer: self.transfer.map(Into::into),
            rays: self.rays,
            gather_lists: self.gather_lists.into(),
            neighbors: self.neighbors,
            radius_neighbors: self.radius_neighbors.into(),
            gap_probes: self.gap_probes,
            radius_occlusion: self.radius_occlusion,
            basis_groups: self.basis_groups.into(),
            basis: self.basis.into(),
            weights: match self.weights {
                WeightsArg::Integral => PairwiseWeights::Integral,
                WeightsArg::Radius => PairwiseWeights::Radius,
            },
            kernel: match self.kernel {
                KernelArg::Physical => gpurad::solve::jacobi::TransportKernel::Physical,
                KernelArg::Paper => gpurad::solve::jacobi::TransportKernel::Paper,
            },
            tolerance: self.tolerance,
            max_iterations: self.max_iterations,
            iteration: self.iteration.into(),
            seed: self.seed,
            width: 1,
            height: 1,
            spp: 1,
            direct: gpurad::solve::render::DirectMode::Basis,
            nee: 0,
        }
    }
}

#[derive(Clone, Copy, Debug)]
enum CameraArg {
    Index(usize),
    All,
}

fn parse_camera(s: &str) -> Result<CameraArg, String> {
    if s == "all" {
        return Ok(CameraArg::All);
    }
    s.parse()
        .map(CameraArg::Index)
        .map_err(|_| format!("{s:?} is neither a camera index nor `all`"))
}

fn parse_tolerance(s: &str) -> Result<f32, String> {
    finite_where(s, |v| v > 0.0 && v < 1.0, "is outside (0, 1)")
}

fn parse_separation(s: &str) -> Result<f32, String> {
    finite_where(s, |v| v > 0.0, "is not a positive distance")
}

fn parse_exposure(s: &str) -> Result<f32, String> {
    finite_where(s, |v| v > 0.0 && v <= 1e6, "is outside (0, 1e6]")
}

#[derive(Clone, Copy, ValueEnum)]
enum BasisArg {
    Lehtinen,
    Gaussian,
    Shepard,
}

impl From<BasisArg> for gpurad::solve::bases::Basis {
    fn from(b: BasisArg) -> Self {
        match b {
            BasisArg::Lehtinen => gpurad::solve::bases::Basis::Lehtinen,
            BasisArg::Gaussian => gpurad::solve::bases::Basis::Gaussian,
            BasisArg::Shepard => gpurad::solve::bases::Basis::Shepard,
        }
    }
}

/// A transfer estimator of `gpurad validate` (src/validate/run.rs `Estimator`).
#[derive(Clone, Copy, ValueEnum)]
enum EstimatorArg {
    /// Pairwise, point sources weighted by the integral of phi_j.
    PairwiseIntegral,
    /// Pairwise with the paper's weights from the radius.
    PairwiseRadius,
    /// Gather: cosine rays per element, the basis at each hit.
    Gather,
}

impl From<EstimatorArg> for gpurad::validate::Estimator {
    fn from(e: EstimatorArg) -> Self {
        match e {
            EstimatorArg::PairwiseIntegral => gpurad::validate::Estimator::PairwiseIntegral,
            EstimatorArg::PairwiseRadius => gpurad::validate::Estimator::PairwiseRadius,
            EstimatorArg::Gather => gpurad::validate::Estimator::Gather,
        }
    }
}

/// A convergence density of `gpurad validate`: a minimum separation in [0.25, 40] (the
/// scene is 80 across; 0.25 makes about 85,000 elements).
fn parse_validate_separation(s: &str) -> Result<f32, String> {
    finite_where(s, |v| (0.25..=40.0).contains(&v), "is outside [0.25, 40]")
}

#[derive(Clone, Copy, ValueEnum)]
enum WeightsArg {
    Integral,
    Radius,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum OnOff {
    On,
    Off,
}

#[derive(Clone, Copy, ValueEnum)]
enum DirectArg {
    Pixel,
    Basis,
}

#[derive(Clone, Copy, ValueEnum)]
enum TransferArg {
    Pairwise,
    Gather,
}

impl From<TransferArg> for gpurad::solve::pipeline::TransferKind {
    fn from(t: TransferArg) -> gpurad::solve::pipeline::TransferKind {
        use gpurad::solve::pipeline::TransferKind;
        match t {
            TransferArg::Pairwise => TransferKind::Pairwise,
            TransferArg::Gather => TransferKind::Gather,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum GatherListsArg {
    Full,
    Sampled,
}

impl From<GatherListsArg> for gpurad::solve::transfer::GatherLists {
    fn from(l: GatherListsArg) -> gpurad::solve::transfer::GatherLists {
        use gpurad::solve::transfer::GatherLists;
        match l {
            GatherListsArg::Full => GatherLists::Full,
            GatherListsArg::Sampled => GatherLists::Sampled,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum BasisGroupsArg {
    Material,
    None,
}

impl BasisGroupsArg {
    /// The library's default, so the flag and the library cannot disagree.
    const DEFAULT: BasisGroupsArg = match gpurad::solve::bases::BasisGroups::DEFAULT {
        gpurad::solve::bases::BasisGroups::Material => BasisGroupsArg::Material,
        gpurad::solve::bases::BasisGroups::None => BasisGroupsArg::None,
    };
}

impl From<BasisGroupsArg> for gpurad::solve::bases::BasisGroups {
    fn from(g: BasisGroupsArg) -> gpurad::solve::bases::BasisGroups {
        use gpurad::solve::bases::BasisGroups;
        match g {
            BasisGroupsArg::Material => BasisGroups::Material,
            BasisGroupsArg::None => BasisGroups::None,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum NeighborSetArg {
    Facing,
    All,
}

impl NeighborSetArg {
    /// The library's default, so the flag and the library cannot disagree.
    const DEFAULT: NeighborSetArg = match gpurad::solve::radii::NeighborSet::DEFAULT {
        gpurad::solve::radii::NeighborSet::Facing => NeighborSetArg::Facing,
        gpurad::solve::radii::NeighborSet::All => NeighborSetArg::All,
    };
}

impl From<NeighborSetArg> for gpurad::solve::radii::NeighborSet {
    fn from(s: NeighborSetArg) -> gpurad::solve::radii::NeighborSet {
        use gpurad::solve::radii::NeighborSet;
        match s {
            NeighborSetArg::Facing => NeighborSet::Facing,
            NeighborSetArg::All => NeighborSet::All,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum IterationArg {
    Chebyshev,
    Jacobi,
}

impl From<IterationArg> for gpurad::solve::jacobi::Iteration {
    fn from(a: IterationArg) -> Self {
        match a {
            IterationArg::Chebyshev => gpurad::solve::jacobi::Iteration::Chebyshev,
            IterationArg::Jacobi => gpurad::solve::jacobi::Iteration::Jacobi,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum KernelArg {
    Physical,
    Paper,
}

#[derive(Args)]
struct Global {
    /// Adapter to run on: an index from `gpurad adapters` or part of its name
    /// (default: a discrete GPU, else integrated, else a CPU adapter such as lavapipe).
    #[arg(long, global = true, value_name = "INDEX|NAME")]
    adapter: Option<String>,
    /// Graphics backends to look for adapters on.
    #[arg(long, global = true, value_enum, default_value_t = Backend::Vulkan)]
    backend: Backend,
    /// More log output (-v info, -vv debug).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    /// Only errors.
    #[arg(short, long, global = true)]
    quiet: bool,
    /// Wait for every GPU submission and time it (slower: host and device take turns),
    /// to find submissions long enough for a display GPU's watchdog to reset the device.
    /// A render prints the longest per label at the end; `--stats` files hold them as
    /// `submissions`.
    #[arg(long, global = true)]
    time_submissions: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum Backend {
    /// Vulkan only (gpurad's target).
    Vulkan,
    /// Every backend wgpu offers (GL, ...), for comparison.
    All,
}

impl From<Backend> for BackendChoice {
    fn from(b: Backend) -> Self {
        match b {
            Backend::Vulkan => BackendChoice::Vulkan,
            Backend::All => BackendChoice::All,
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// List every adapter wgpu sees, with the limits that matter to gpurad.
    Adapters {
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Print what gpurad loads from a glTF 2.0 file.
    Info {
        #[arg(value_name = "SCENE")]
        path: PathBuf,
        #[command(flatten)]
        load: LoadArgs,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Benchmarks (not timed tests).
    #[command(subcommand)]
    Bench(Bench),
    /// The seed paper's validation (section VIII): every basis and transfer estimator on
    /// scenes/sphere_disk.gltf against the independent reference solution, with a
    /// convergence study; writes CSV, plots, images, a table and JSON (see VALIDATION.md).
    Validate(ValidateArgs),
    /// Solve the scene and bake the radiosity into per-vertex colour: a GLB (binary glTF)
    /// in world space with COLOR_0 (the display colour, shown by an unlit material) and
    /// _RADIANCE (linear radiance B/pi); see README.md, "Bake".
    Bake(BakeArgs),
    /// Solve once, then render frames under changing light: a sun sweeping an arc
    /// (--sun-from, --sun-to) and emission or light strengths scaled over time (--dim).
    /// Frames reuse the transfer R and the camera's primary hits; when only strengths
    /// change, each light group is rendered once and a frame is their weighted sum
    /// (--relight), else the emission vector, the iteration (from the last frame's
    /// solution) and the render run per frame.
    /// --out is a pattern with %d or %04d for the frame number (frames/frame_%04d.png).
    Animate(AnimateArgs),
}

#[derive(Args)]
struct AnimateArgs {
    #[command(flatten)]
    render: RenderArgs,
    /// Number of frames; frame k is at time t = k / (frames - 1) of the changes.
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    frames: u32,
    /// The sun at the first frame, azimuth and elevation in degrees: azimuth from +Z
    /// towards +X about the +Y (up) axis, elevation above the XZ plane. The scene's first
    /// directional light is swept, or a sun of --sun-intensity is added.
    #[arg(long, value_name = "AZ,EL", value_parser = parse_az_el, requires = "sun_to")]
    sun_from: Option<(f32, f32)>,
    /// The sun at the last frame (azimuth and elevation are interpolated linearly).
    #[arg(long, value_name = "AZ,EL", value_parser = parse_az_el, requires = "sun_from")]
    sun_to: Option<(f32, f32)>,
    /// Illuminance of the added sun in lux (glTF's directional-light unit), where the
    /// scene has no directional light.
    #[arg(long, value_name = "LUX", default_value_t = 10.0, value_parser = parse_strength)]
    sun_intensity: f32,
    /// Scale the emission of the material, or the intensity of the light, called NAME
    /// from FROM at the first frame to TO at the last (linearly); repeatable.
    #[arg(long, value_name = "NAME:FROM:TO", value_parser = parse_dim)]
    dim: Vec<Dim>,
    /// How frames are relit: superpose (only strengths change: each light group is
    /// rendered once and a frame is their weighted sum, exact by linearity), iterate (the
    /// emission vector, the iteration and the render per frame), or auto (superpose
    /// unless the sun moves).
    #[arg(long, value_enum, default_value_t = RelightArg::Auto)]
    relight: RelightArg,
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum RelightArg {
    Auto,
    Superpose,
    Iterate,
}

#[derive(Clone, Debug)]
struct Dim {
    name: String,
    from: f32,
    to: f32,
}

fn parse_strength(s: &str) -> Result<f32, String> {
    match s.parse::<f32>() {
        Ok(v) if (0.0..=1e9).contains(&v) => Ok(v),
        _ => Err(format!("{s}: must be a number from 0 to 1e9")),
    }
}

fn parse_az_el(s: &str) -> Result<(f32, f32), String> {
    let bad =
        || format!("{s}: must be AZ,EL in degrees (azimuth any finite angle, elevation -90 to 90)");
    let (a, e) = s.split_once(',').ok_or_else(bad)?;
    let az: f32 = a.trim().parse().map_err(|_| bad())?;
    let el: f32 = e.trim().parse().map_err(|_| bad())?;
    if !az.is_finite() || !(-90.0..=90.0).contains(&el) {
        return Err(bad());
    }
    Ok((az, el))
}

fn parse_dim(s: &str) -> Result<Dim, String> {
    let bad = || format!("{s}: must be NAME:FROM:TO with FROM and TO from 0 to 1e6");
    let mut parts = s.rsplitn(3, ':');
    let to = parts.next().ok_or_else(bad)?;
    let from = parts.next().ok_or_else(bad)?;
    let name = parts.next().ok_or_else(bad)?;
    let num = |x: &str| match x.trim().parse::<f32>() {
        Ok(v) if v.is_finite() && (0.0..=1e6).contains(&v) => Ok(v),
        _ => Err(bad()),
    };
    if name.is_empty() {
        return Err(bad());
    }
    Ok(Dim {
        name: name.to_string(),
        from: num(from)?,
        to: num(to)?,
    })
}

#[derive(Args)]
struct BakeArgs {
    /// glTF 2.0 scene (.gltf or .glb) to solve and bake.
    #[arg(value_name = "SCENE")]
    path: PathBuf,
    /// The baked file (.glb).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    #[command(flatten)]
    load: LoadArgs,
    #[command(flatten)]
    solve: SolveArgs,
    /// Vertices of the baked file at most (double-sided faces count twice); subdivision
    /// stops there, with a warning.
    #[arg(long, value_name = "N", default_value_t = 2_000_000,
          value_parser = clap::value_parser!(u64).range(3..=100_000_000))]
    max_vertices: u64,
    /// Subdivide triangles until no edge is longer than this many local element radii.
    #[arg(long, value_name = "R", default_value_t = 0.5, value_parser = parse_separation)]
    max_edge: f32,
    /// Direct light: at each vertex (emission and punctual lights' shadows there, indirect
    /// light from the basis) or, as the seed paper, everything from the basis.
    #[arg(long, value_enum, default_value_t = BakeDirectArg::Vertex)]
    direct: BakeDirectArg,
    /// Exposure of COLOR_0 (default: automatic, log-average luminance to 0.18).
    #[arg(long, value_parser = parse_exposure)]
    exposure: Option<f32>,
}

#[derive(Clone, Copy, ValueEnum)]
enum BakeDirectArg {
    Vertex,
    Basis,
}

fn bake(g: &Global, a: &BakeArgs) -> Result<()> {
    use gpurad::bake::{BakeDirect, BakeOptions};
    gpurad::bake::check_output(&a.path, &a.out)?;
    let mut scene = scene::load(&a.path, &a.load.options())?;
    a.solve.light_scene(&mut scene)?;
    let o = BakeOptions {
        max_vertices: a.max_vertices,
        max_edge: a.max_edge,
        exposure: a.exposure,
        direct: match a.direct {
            BakeDirectArg::Vertex => BakeDirect::Vertex,
            BakeDirectArg::Basis => BakeDirect::Basis,
        },
    };
    gpurad::bake::check_scene(&scene, &o)?;
    let gpu = open_gpu(g)?;
    let solver = gpurad::solve::pipeline::Solver::for_scene(&gpu, &scene)?;
    let (solved, _) = solve_or_load(&gpu, &solver, &scene, &a.solve, a.solve.options(), &|_| {})?;
    let baked = gpurad::bake::bake_solved(&gpu, &scene, &solved, &o, &|_| {})?;
    gpurad::output::write_atomic(&a.out, &baked.glb)?;
    let r = &baked.report;
    if !g.quiet {
        eprintln!(
            "gpurad: {}: {} vertices, {} triangles, {} primitives ({} subdivision levels), \
             {} centroids, exposure {:.3}",
            a.out.display(),
            r.vertices,
            r.triangles,
            r.primitives,
            r.subdivision.levels,
            r.solve.centroids,
            r.exposure
        );
    }
    Ok(())
}

#[derive(Args)]
struct ValidateArgs {
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR", default_value = "validation")]
    out: PathBuf,
    /// Also write the results as JSON here (always written as DIR/validation.json).
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// A small run (CI): coarse probes, two densities, tiny images.
    #[arg(long)]
    quick: bool,
    /// The sphere-disk scene (default: scenes/sphere_disk.gltf of this source tree).
    #[arg(long, value_name = "FILE")]
    scene: Option<PathBuf>,
    /// Transport kernel of the solves and the reference: physical (rho/pi) or the paper's.
    #[arg(long, value_enum, default_value_t = KernelArg::Physical)]
    kernel: KernelArg,
    /// Seed of the centroid sampling (and gather rays).
    #[arg(long, default_value_t = 1)]
    seed: u32,
    /// Minimum separations of the convergence study, comma-separated (default: 6,3,1.5,0.75,
    /// or 6,3 with --quick); the table's runs at the paper's 3 always run.
    #[arg(long, value_name = "D,...", value_delimiter = ',', value_parser = parse_validate_separation)]
    separations: Option<Vec<f32>>,
    /// Only these bases, comma-separated (default: all three).
    #[arg(long, value_name = "BASIS,...", value_delimiter = ',', value_enum)]
    bases: Option<Vec<BasisArg>>,
    /// Only these transfer estimators, comma-separated, in the table and the convergence
    /// study (default: all three; the convergence study of --quick: pairwise-integral).
    #[arg(long, value_name = "ESTIMATOR,...", value_delimiter = ',', value_enum)]
    estimators: Option<Vec<EstimatorArg>>,
}

/// The solve settings of `bench solve` and `bench scaling`.
#[derive(Args, Clone, Copy)]
struct BenchRunArgs {
    /// Transfer estimator (default: the solve's default).
    #[arg(long, value_enum)]
    transfer: Option<TransferArg>,
    /// Gather rays per element.
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u32).range(1..=4096))]
    rays: u32,
    /// What the gather estimator keeps per ray (as the render's --gather-lists).
    #[arg(long, value_enum, default_value_t = GatherListsArg::Full)]
    gather_lists: GatherListsArg,
    /// Image size (square).
    #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u32).range(1..=4096))]
    size: u32,
    /// phi_L's coverage-gap probes per element (as the render's --gap-probes; 0: the
    /// nominal radii, no fill stage).
    #[arg(long, default_value_t = gpurad::solve::coverage::DEFAULT_PROBES,
          value_parser = clap::value_parser!(u32).range(0..=256))]
    gap_probes: u32,
    /// phi_L's occlusion bound K (as the render's --radius-occlusion; 0: the nominal radii,
    /// no bound stage).
    #[arg(long, default_value_t = gpurad::solve::occlusion::DEFAULT_REACH,
          value_parser = parse_reach)]
    radius_occlusion: f32,
    /// How the iteration steps (as the render's --iteration).
    #[arg(long, value_enum, default_value_t = IterationArg::Chebyshev)]
    iteration: IterationArg,
}

#[derive(Args, Clone)]
struct LoadArgs {
    /// Scene of the file to load (default: the file's default scene, else scene 0).
    #[arg(long, value_name = "N")]
    scene: Option<usize>,
    /// Let external URIs point outside the scene file's folder.
    #[arg(long)]
    allow_outside_paths: bool,
}

impl LoadArgs {
    fn options(&self) -> LoadOptions {
        LoadOptions {
            scene: self.scene,
            allow_outside_paths: self.allow_outside_paths,
        }
    }
}

#[derive(Subcommand)]
enum Bench {
    /// The whole solve and render: per-stage wall times for several centroid counts, after
    /// a warm-up run that compiles every pipeline.
    Solve {
        /// Scene file (default: scenes/cornell_box.gltf).
        #[arg(value_name = "SCENE")]
        path: Option<PathBuf>,
        #[command(flatten)]
        load: LoadArgs,
        /// Centroid counts to run (comma-separated).
        #[arg(long, value_delimiter = ',', default_values_t = [1000u32, 10000])]
        centroids: Vec<u32>,
        #[command(flatten)]
        run: BenchRunArgs,
        /// Also write the results as JSON.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
    },
    /// BVH build time, SAH cost and closest-hit throughput (incoherent and camera rays).
    Rays {
        /// Scene file (default: a fixed synthetic room of about 1M triangles).
        #[arg(value_name = "SCENE")]
        path: Option<PathBuf>,
        #[command(flatten)]
        load: LoadArgs,
        /// Size of the synthetic room when no SCENE is given (triangles, approximately).
        #[arg(long, default_value_t = 1_000_000, value_name = "TRIANGLES",
              value_parser = clap::value_parser!(u64).range(1_000..=30_000_000))]
        synthetic: u64,
        /// Rays per batch.
        #[arg(long, default_value_t = 1 << 20, value_parser = clap::value_parser!(u32).range(1..=(1 << 26)))]
        rays: u32,
        /// Timed repetitions per figure (the median is reported).
        #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=1000))]
        repeats: u32,
        /// Run on every adapter instead of the chosen one (`--adapter all`).
        #[arg(long)]
        all_adapters: bool,
        /// Also write the results as JSON.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
    },
    /// The fixed, seeded suite on the chosen adapter (`--adapter all`: every adapter): BVH
    /// build, incoherent and camera rays on four scenes, and the Cornell box solve
    /// (transfer, Jacobi, render, end to end), with the peer ray tracers of this build
    /// (`--features embree,obvhs`) tracing the same rays, their hits checked against
    /// gpurad's. Prints Markdown tables.
    All {
        /// A small suite (the Cornell box, 65,536 rays, 300 centroids, 2 repeats) for
        /// checking the command, not for figures.
        #[arg(long)]
        quick: bool,
        /// Timed repetitions per figure (default: 5, or 2 with --quick).
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1000))]
        repeats: Option<u32>,
        /// Rays per batch (default: 1,048,576, or 65,536 with --quick).
        #[arg(long, value_parser = clap::value_parser!(u32).range(1024..=(1 << 26)))]
        rays: Option<u32>,
        /// Also write the results as JSON.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// Also write the tables as Markdown.
        #[arg(long, value_name = "FILE")]
        markdown: Option<PathBuf>,
    },
    /// How each stage grows: wall time per stage against the number of elements (on the
    /// Cornell box) and against the number of triangles (the synthetic room at a fixed
    /// element count), with each stage's fitted log-log slope, and the bytes of R per
    /// element. Writes scaling.md, scaling.json and a log-log plot per sweep (PNG, SVG).
    Scaling {
        /// Folder for scaling.md, scaling.json, scaling_elements.* and scaling_triangles.*.
        #[arg(long, value_name = "DIR", default_value = "scaling")]
        out: PathBuf,
        /// Element counts of the elements sweep (comma-separated; `none` to skip it).
        #[arg(long, value_delimiter = ',', value_parser = count_or_none::<u32>, default_values = ["1000", "3000", "10000", "30000", "100000"])]
        elements: Vec<Option<u32>>,
        /// Triangle counts (approximate) of the triangles sweep (comma-separated; `none`
        /// to skip it).
        #[arg(long, value_delimiter = ',', value_parser = count_or_none::<u64>, default_values = ["1000", "10000", "100000", "1000000", "2300000"])]
        triangles: Vec<Option<u64>>,
        /// Elements of every point of the triangles sweep.
        #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u32).range(11..=10_000_000))]
        triangle_sweep_elements: u32,
        #[command(flatten)]
        run: BenchRunArgs,
        /// Solves per point (the median is reported).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100))]
        repeats: u32,
    },
}

/// A sweep's count (at least 11: a solve needs more elements than its 10 neighbours; at
/// most 30,000,000), or `none` for an empty sweep.
fn count_or_none<T: TryFrom<u64>>(s: &str) -> Result<Option<T>, String> {
    if s == "none" {
        return Ok(None);
    }
    let v: u64 = s
        .parse()
        .map_err(|_| format!("`{s}` is not a count (or `none`)"))?;
    if !(11..=30_000_000).contains(&v) {
        return Err(format!("{v}: must be 11 to 30,000,000"));
    }
    T::try_from(v)
        .map(Some)
        .map_err(|_| format!("{v}: too large"))
}

/// The command line, where a value that looks like a negative number is a value: so
/// `--radius-occlusion -1` gets the flag's range message rather than "unexpected argument
/// '-1'", which named neither the flag nor the range.
fn cli_command() -> clap::Command {
    fn negative_values(cmd: clap::Command) -> clap::Command {
        cmd.mut_args(|a| {
            if a.get_action().takes_values() {
                a.allow_negative_numbers(true)
            } else {
                a
            }
        })
        .mut_subcommands(negative_values)
    }
    negative_values(<Cli as clap::CommandFactory>::command())
}

fn main() {
    // Mesa's implicit device-select layer only reorders adapters for a display, which gpurad
    // does not use (it picks its own adapter), and without a display session it prints
    // "XDG_RUNTIME_DIR is invalid" twice on every run. A user's own setting wins.
    if std::env::var_os("NODEVICE_SELECT").is_none() {
        // SAFETY: first statement of main, before any thread exists.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
    let matches = cli_command().get_matches();
    let mut cli = match <Cli as clap::FromArgMatches>::from_arg_matches(&matches) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    // Which element options were given on the command line (a loaded transfer supplies
    // the others).
    let given = |m: &clap::ArgMatches| -> Vec<String> {
        ELEMENT_FLAGS
            .iter()
            .filter(|id| {
                m.try_get_raw(id).is_ok_and(|v| v.is_some())
                    && m.value_source(id) == Some(clap::parser::ValueSource::CommandLine)
            })
            .map(|id| id.to_string())
            .collect()
    };
    cli.render.solve.given = given(&matches);
    if let (Some(Command::Animate(a)), Some(("animate", sub))) =
        (&mut cli.command, matches.subcommand())
    {
        a.render.solve.given = given(sub);
    }
    if let (Some(Command::Bake(a)), Some(("bake", sub))) = (&mut cli.command, matches.subcommand())
    {
        a.solve.given = given(sub);
    }
    let level = if cli.global.quiet {
        log::LevelFilter::Error
    } else {
        match cli.global.verbose {
            0 => log::LevelFilter::Warn,
            1 => log::LevelFilter::Info,
            _ => log::LevelFilter::Debug,
        }
    };
    env_logger::Builder::new()
        .filter_level(log::LevelFilter::Warn)
        .filter_module("gpurad", level)
        .format_timestamp(None)
        .parse_env("GPURAD_LOG")
        .init();
    if let Err(e) = run(cli) {
        eprintln!("gpurad: error: {e:#}");
        std::process::exit(1);
    }
}

/// `--warm-up`: a small solve and render of the same scene and options, dropped, so that
/// every pipeline the run dispatches has had its first dispatch (where lavapipe compiles
/// it) before the stages are timed; the submissions it made are not kept in the log.
fn warm_up(
    g: &Global,
    gpu: &Gpu,
    solver: &gpurad::solve::pipeline::Solver,
    scene: &gpurad::scene::Scene,
    cam: &gpurad::trace::Pinhole,
    opts: &gpurad::solve::pipeline::SolveOptions,
) -> Result<()> {
    let clock = std::time::Instant::now();
    let small = gpurad::solve::pipeline::SolveOptions {
        sampling: gpurad::solve::pipeline::Sampling::Count(100),
        rays: opts.rays.min(16),
        width: 16,
        height: 16,
        ..opts.clone()
    };
    solver
        .run(gpu, scene, cam, &small, &|_| {})
        .map_err(|e| anyhow::anyhow!("--warm-up: {e}"))?;
    if g.time_submissions {
        gpu.time_submissions();
    }
    log::info!(
        "warm-up: {:.0} ms (100 elements, 16 x 16 pixels)",
        clock.elapsed().as_secs_f64() * 1e3
    );
    Ok(())
}

fn open_gpu(g: &Global) -> Result<Gpu> {
    let gpu = open_gpu_untimed(g)?;
    // Each stage's GPU time, for the log and --stats.
    gpu.time_stages();
    Ok(gpu)
}

/// [`open_gpu`] without the stage clock, whose readback at each stage's end would be in a
/// benchmark's end-to-end times.
fn open_gpu_untimed(g: &Global) -> Result<Gpu> {
    let gpu = Gpu::open(g.adapter.as_deref(), g.backend.into())?;
    if g.time_submissions {
        gpu.time_submissions();
    }
    if !g.quiet {
        eprintln!(
            "gpurad: adapter {} ({:?}, {:?})",
            gpu.info.name, gpu.info.backend, gpu.info.device_type
        );
    }
    Ok(gpu)
}

fn run(cli: Cli) -> Result<()> {
    let Some(command) = cli.command else {
        return render(&cli.global, &cli.render);
    };
    match command {
        Command::Adapters { json } => {
            let adapters = gpu::enumerate_adapters(cli.global.backend.into());
            let list: Vec<_> = adapters
                .iter()
                .enumerate()
                .map(|(i, a)| gpu::summarize(i, a))
                .collect();
            if json {
                println!("{}", serde_json::to_string_pretty(&list)?);
            } else if list.is_empty() {
                bail!(gpurad::Error::Adapter(
                    "no adapter found; on Debian `apt-get install mesa-vulkan-drivers` gives \
                     lavapipe, a CPU Vulkan device"
                        .into()
                ));
            } else {
                println!(
                    "{:>3}  {:<36} {:<8} {:<14} {:<22} {:>12} {:>12} {:>9} {:>4}",
                    "idx",
                    "name",
                    "backend",
                    "type",
                    "driver",
                    "max binding",
                    "max buffer",
                    "max wg/dim",
                    "ts"
                );
                for a in &list {
                    println!(
                        "{:>3}  {:<36} {:<8} {:<14} {:<22} {:>8} MiB {:>8} MiB {:>9} {:>4}",
                        a.index,
                        a.name,
                        a.backend,
                        a.device_type,
                        format!("{} {}", a.driver, a.driver_info),
                        a.max_storage_buffer_binding_size >> 20,
                        a.max_buffer_size >> 20,
                        a.max_compute_workgroups_per_dimension,
                        if a.timestamp_query { "yes" } else { "no" }
                    );
                }
            }
            if list.is_empty() {
                bail!("no adapter found");
            }
        }
        Command::Validate(a) => validate(&cli.global, &a)?,
        Command::Bake(a) => bake(&cli.global, &a)?,
        Command::Animate(a) => animate(&cli.global, &a)?,
        Command::Info { path, load, json } => {
            let scene = scene::load(&path, &load.options())?;
            let info = SceneInfo::from_scene(&scene);
            if json {
                println!("{}", serde_json::to_string_pretty(&info)?);
            } else {
                println!("{info}");
            }
        }
        Command::Bench(Bench::Solve {
            path,
            load,
            centroids,
            run,
            json,
        }) => {
            bench_solve(&cli.global, path, &load, &centroids, run, json)?;
        }
        Command::Bench(Bench::Rays {
            path,
            load,
            synthetic,
            rays,
            repeats,
            all_adapters,
            json,
        }) => {
            let scene = match &path {
                Some(p) => scene::load(p, &load.options())?,
                None => {
                    let s = gpurad::synth::benchmark_room_of(synthetic);
                    eprintln!(
                        "gpurad: no scene given: using the synthetic benchmark room ({} triangles)",
                        s.triangle_count()
                    );
                    s
                }
            };
            let gpus = bench_gpus(&cli.global, all_adapters)?;
            let mut results = Vec::new();
            for gpu in &gpus {
                let r = gpurad::bench::bench_rays(gpu, &scene, rays, repeats)
                    .with_context(|| format!("benchmark on {}", gpu.info.name))?;
                if let Some(times) = gpu.submission_times() {
                    report_submission_times(&times);
                }
                println!(
                    "{} ({}): {} triangles, build {:.2} ms ({:.1} ms/Mtri, {:.2}..{:.2}), SAH {:.1}, depth {}\n  \
                     incoherent {:.2} Mrays/s ({:.2}..{:.2}, {:.0}% hit), camera {:.2} Mrays/s ({:.2}..{:.2}), \
                     transfer {:.2} Mrays/s ({:.2}..{:.2}, {:.0}% hit, {} rays, {} a receiver), {} rays, median of {}",
                    r.adapter,
                    r.backend,
                    r.triangles,
                    r.build_ms,
                    r.build_ms_per_mtri,
                    r.build_ms_spread.min,
                    r.build_ms_spread.max,
                    r.sah_cost,
                    r.bvh_depth,
                    r.incoherent_mrays_per_s,
                    r.incoherent_spread.min,
                    r.incoherent_spread.max,
                    r.incoherent_hit_fraction * 100.0,
                    r.camera_mrays_per_s,
                    r.camera_spread.min,
                    r.camera_spread.max,
                    r.transfer_mrays_per_s,
                    r.transfer_spread.min,
                    r.transfer_spread.max,
                    r.transfer_hit_fraction * 100.0,
                    r.transfer_rays,
                    r.transfer_rays_per_receiver,
                    r.rays,
                    r.repeats
                );
                if !r.build_passes_ms.is_empty() {
                    let parts: Vec<String> = r
                        .build_passes_ms
                        .iter()
                        .map(|(n, ms)| format!("{n} {ms:.2}"))
                        .collect();
                    println!("  build passes (GPU ms): {}", parts.join(", "));
                }
                results.push(r);
            }
            if let Some(p) = json {
                let text = if results.len() == 1 {
                    serde_json::to_string_pretty(&results[0])?
                } else {
                    serde_json::to_string_pretty(&results)?
                };
                gpurad::output::write_atomic(&p, text.as_bytes())?;
            }
        }
        Command::Bench(Bench::All {
            quick,
            repeats,
            rays,
            json,
            markdown,
        }) => {
            let mut suite = gpurad::bench::Suite::new(
                &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenes"),
                quick,
            )?;
            if let Some(r) = repeats {
                suite.repeats = r;
            }
            if let Some(r) = rays {
                suite.rays = r;
            }
            let gpus = bench_gpus(&cli.global, false)?;
            let quiet = cli.global.quiet;
            let all = gpurad::bench::bench_all(&gpus, suite, &|line| {
                if !quiet {
                    eprintln!("gpurad: {line}");
                }
            })?;
            let md = all.markdown();
            print!("{md}");
            if let Some(p) = json {
                gpurad::output::write_atomic(&p, serde_json::to_string_pretty(&all)?.as_bytes())?;
            }
            if let Some(p) = markdown {
                gpurad::output::write_atomic(&p, md.as_bytes())?;
            }
            if let Some(a) = all.adapters.iter().find(|a| a.error.is_some()) {
                bail!(
                    "bench all: {}: {}",
                    a.adapter,
                    a.error.as_deref().unwrap_or_default()
                );
            }
        }
        Command::Bench(Bench::Scaling {
            out,
            elements,
            triangles,
            triangle_sweep_elements,
            run,
            repeats,
        }) => {
            let o = gpurad::scaling::ScalingOptions {
                elements: elements.into_iter().flatten().collect(),
                triangles: triangles.into_iter().flatten().collect(),
                triangle_sweep_elements,
                transfer: run.transfer.map(Into::into),
                rays: run.rays,
                gather_lists: run.gather_lists.into(),
                gap_probes: run.gap_probes,
                radius_occlusion: run.radius_occlusion,
                iteration: run.iteration.into(),
                size: run.size,
                repeats,
            };
            std::fs::create_dir_all(&out)
                .with_context(|| format!("{}: cannot create the folder", out.display()))?;
            let cornell = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell_box.gltf");
            let scene = scene::load(&cornell, &Default::default())?;
            let gpu = open_gpu_untimed(&cli.global)?;
            let quiet = cli.global.quiet;
            let s = gpurad::scaling::run(&gpu, &scene, &o, &|line| {
                if !quiet {
                    eprintln!("gpurad: {line}");
                }
            })?;
            let md = s.markdown();
            print!("{md}");
            gpurad::output::write_atomic(&out.join("scaling.md"), md.as_bytes())?;
            gpurad::output::write_atomic(
                &out.join("scaling.json"),
                serde_json::to_string_pretty(&s)?.as_bytes(),
            )?;
            for f in s.plot(&out, "scaling")? {
                if !quiet {
                    eprintln!("gpurad: wrote {}", f.display());
                }
            }
        }
    }
    Ok(())
}

/// The adapters a benchmark runs on: every one with `all` or `--adapter all`, else the
/// chosen one.
fn bench_gpus(g: &Global, all: bool) -> Result<Vec<Gpu>> {
    if all || g.adapter.as_deref() == Some("all") {
        let adapters = gpu::enumerate_adapters(g.backend.into());
        if adapters.is_empty() {
            bail!(gpurad::Error::Adapter(
                "no adapter found; on Debian `apt-get install mesa-vulkan-drivers`".into()
            ));
        }
        let gpus: Vec<Gpu> = adapters
            .iter()
            .map(Gpu::from_adapter)
            .collect::<Result<_, _>>()?;
        if g.time_submissions {
            gpus.iter().for_each(Gpu::time_submissions);
        }
        Ok(gpus)
    } else {
        Ok(vec![open_gpu_untimed(g)?])
    }
}

fn validate(g: &Global, a: &ValidateArgs) -> Result<()> {
    use gpurad::solve::jacobi::TransportKernel;
    let scene = a.scene.clone().unwrap_or_else(|| {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenes/sphere_disk.gltf")
    });
    let mut o = gpurad::validate::ValidateOptions::new(scene, a.out.clone(), a.quick);
    o.json = a.json.clone();
    o.seed = a.seed;
    o.kernel = match a.kernel {
        KernelArg::Physical => TransportKernel::Physical,
        KernelArg::Paper => TransportKernel::Paper,
    };
    if let Some(seps) = &a.separations {
        o.separations = seps.clone();
    }
    // In the order given, each once.
    fn once<T: PartialEq>(items: impl Iterator<Item = T>) -> Vec<T> {
        let mut out = Vec::new();
        for x in items {
            if !out.contains(&x) {
                out.push(x);
            }
        }
        out
    }
    if let Some(b) = &a.bases {
        o.bases = once(b.iter().map(|&b| b.into()));
    }
    if let Some(e) = &a.estimators {
        // Asked for: in the convergence study too (the quick run's has pairwise-integral).
        o.estimators = once(e.iter().map(|&e| e.into()));
        o.convergence_estimators = o.estimators.clone();
    }
    o.command = std::env::args().collect::<Vec<_>>().join(" ");
    let gpu = open_gpu(g)?;
    let report = gpurad::validate::validate(&gpu, &o)?;
    println!("{}", report.table);
    if !g.quiet {
        eprintln!(
            "gpurad: {} files in {}",
            report.files.len(),
            a.out.display()
        );
    }
    Ok(())
}

/// Check an image output path before any work: .png or .exr (returns true for EXR), an
/// existing folder, not the input scene.
fn check_image_out(path: &std::path::Path, out: &std::path::Path) -> Result<bool> {
    let ext = out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let exr = match ext.as_deref() {
        Some("png") => false,
        Some("exr") => true,
        _ => bail!(
            "--out {}: the file name must end in .png or .exr",
            out.display()
        ),
    };
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty())
        && !dir.is_dir()
    {
        bail!(
            "--out {}: folder {} does not exist",
            out.display(),
            dir.display()
        );
    }
    if let (Ok(a), Ok(b)) = (std::fs::canonicalize(path), std::fs::canonicalize(out))
        && a == b
    {
        bail!(
            "--out {}: that is the input scene; gpurad never overwrites its input",
            out.display()
        );
    }
    Ok(exr)
}

/// The views to render: (camera, image height, output file). `--camera N`, `--camera all`
/// (a file per camera, `_cam<N>` before the extension), else the first camera or an
/// automatic one framing the scene.
fn camera_views(
    a: &RenderArgs,
    scene: &gpurad::scene::Scene,
    path: &std::path::Path,
    out: &std::path::Path,
    exr: bool,
) -> Result<Vec<(gpurad::trace::Pinhole, u32, PathBuf)>> {
    // The views: (camera, height, output file).
    let aspect_of = |c: &gpurad::scene::Camera| -> f32 {
        match c.projection {
            gpurad::scene::Projection::Perspective { aspect_ratio, .. } => aspect_ratio,
            gpurad::scene::Projection::Orthographic { xmag, ymag, .. } => Some(xmag / ymag),
        }
        .filter(|r| r.is_finite() && *r > 0.0)
        .unwrap_or(4.0 / 3.0)
    };
    let height_for = |aspect: f32| {
        a.height
            .unwrap_or(((a.width as f32 / aspect).round() as u32).clamp(1, 8192))
    };
    let indexed = |i: usize| -> Result<&gpurad::scene::Camera> {
        scene.cameras.get(i).ok_or_else(|| {
            anyhow::anyhow!(
                "--camera {i}: {} has {} camera(s)",
                path.display(),
                scene.cameras.len()
            )
        })
    };
    let mut views = Vec::new();
    match a.camera {
        Some(CameraArg::Index(i)) => {
            let c = indexed(i)?;
            views.push((
                gpurad::trace::Pinhole::from_camera(c),
                height_for(aspect_of(c)),
                out.to_path_buf(),
            ));
        }
        Some(CameraArg::All) if scene.cameras.len() > 1 => {
            let stem = out
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let ext = if exr { "exr" } else { "png" };
            for (i, c) in scene.cameras.iter().enumerate() {
                let file = out.with_file_name(format!("{stem}_cam{i}.{ext}"));
                views.push((
                    gpurad::trace::Pinhole::from_camera(c),
                    height_for(aspect_of(c)),
                    file,
                ));
            }
        }
        _ => match scene.cameras.first() {
            Some(c) => views.push((
                gpurad::trace::Pinhole::from_camera(c),
                height_for(aspect_of(c)),
                out.to_path_buf(),
            )),
            None => {
                log::warn!(
                    "{} has no camera: using an automatic camera that frames its bounds",
                    path.display()
                );
                let (lo, hi) = scene.bounds();
                views.push((
                    gpurad::trace::Pinhole::framing(lo, hi, 0.8),
                    height_for(4.0 / 3.0),
                    out.to_path_buf(),
                ));
            }
        },
    }
    Ok(views)
}

fn render(g: &Global, a: &RenderArgs) -> Result<()> {
    use gpurad::solve::pipeline::{STAGES, SolveOptions};
    let (Some(path), Some(out)) = (&a.path, &a.out) else {
        bail!("give a scene and --out FILE (see gpurad --help)");
    };
    let exr = check_image_out(path, out)?;
    let mut scene = scene::load(path, &a.load.options())?;
    a.solve.light_scene(&mut scene)?;
    let views = camera_views(a, &scene, path, out, exr)?;
    let height = views[0].1;
    let debug_view = match &a.view {
        Some(words) => Some(gpurad::views::View::parse(words)?),
        None => None,
    };
    if let Some(v) = debug_view {
        // A loaded transfer brings its own centroid count: K is checked after the solve.
        let sampling = match a.solve.load_transfer {
            None => a.solve.options().sampling,
            Some(_) => gpurad::solve::pipeline::Sampling::MinSeparation(1.0),
        };
        v.check(out, sampling)?;
    }
    let gpu = open_gpu(g)?;
    let opts = SolveOptions {
        width: a.width,
        height,
        spp: a.spp,
        direct: match a.direct {
            DirectArg::Pixel => gpurad::solve::render::DirectMode::Pixel,
            DirectArg::Basis => gpurad::solve::render::DirectMode::Basis,
        },
        nee: a.nee,
        ..a.solve.options()
    };
    // One bar over the solve's stages, on a terminal only (and not with --quiet).
    use std::io::IsTerminal;
    let bar = if !g.quiet && std::io::stderr().is_terminal() {
        let b = indicatif::ProgressBar::new(STAGES.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template("{elapsed:>4} [{bar:30}] {pos}/{len} {msg}")
                .map_err(|e| anyhow::anyhow!("progress bar: {e}"))?
                .progress_chars("=> "),
        );
        b.set_message(STAGES[0]);
        Some(b)
    } else {
        None
    };
    let progress = |done: &str| {
        if let Some(b) = &bar {
            // The stage's place rather than a count, so that the stages a run skips (the
            // occlusion bound, the gap fill, the element integrals) are passed over and
            // the render fills the bar.
            if let Some(i) = STAGES.iter().position(|s| done.starts_with(s)) {
                b.set_position(i as u64 + 1);
                b.set_message(STAGES.get(i + 1).copied().unwrap_or("done"));
            }
        }
    };
    let mut solver = gpurad::solve::pipeline::Solver::for_scene(&gpu, &scene)?;
    solver.set_basis_reuse(a.basis_reuse == OnOff::On);
    solver.set_shaded_samples(a.shaded_samples);
    if a.warm_up {
        warm_up(g, &gpu, &solver, &scene, &views[0].0, &opts)?;
    }
    let result = solve_or_load(&gpu, &solver, &scene, &a.solve, opts, &progress);
    let (solved, opts) = match result {
        Ok(s) => s,
        Err(e) => {
            if let Some(b) = &bar {
                b.finish_and_clear();
            }
            return Err(e);
        }
    };
    if let Some(view) = debug_view {
        let mut solved = solved;
        let debug = gpurad::views::Views::new(&gpu)?;
        for (cam, height, file) in &views {
            let view_opts = SolveOptions {
                height: *height,
                ..opts.clone()
            };
            let written = debug.write(
                &gpu,
                &solver,
                &mut solved,
                view,
                cam,
                &view_opts,
                file,
                a.exposure,
            );
            if let Some(b) = bar.as_ref().filter(|_| written.is_err()) {
                b.finish_and_clear();
            }
            let report = written?;
            if !g.quiet {
                eprintln!("gpurad: {}", report.summary);
            }
        }
        if let Some(b) = &bar {
            b.finish_and_clear();
        }
        if let Some(p) = &a.stats {
            let text = serde_json::to_string_pretty(&solved.stats)?;
            gpurad::output::write_atomic(p, text.as_bytes())?;
        }
        return Ok(());
    }
    let mut last_stats = None;
    for (k, (cam, height, file)) in views.iter().enumerate() {
        let view_opts = SolveOptions {
            height: *height,
            ..opts.clone()
        };
        let t = std::time::Instant::now();
        let rendered = solver.render(&gpu, &solved, cam, &view_opts, &progress);
        if rendered.is_err()
            && let Some(b) = &bar
        {
            b.finish_and_clear();
        }
        let (image, stats) = rendered?;
        if views.len() > 1 {
            log::info!(
                "camera {k}: {}x{} in {:.0} ms (the solve took {:.0} ms, once)",
                image.width,
                image.height,
                t.elapsed().as_secs_f64() * 1e3,
                solved.stats.stages.iter().map(|s| s.wall_ms).sum::<f64>()
            );
        }
        if exr {
            gpurad::output::write_exr(file, image.width, image.height, &image.radiance)?;
        } else {
            let exposure = a
                .exposure
                .unwrap_or_else(|| gpurad::output::auto_exposure(&image.radiance));
            gpurad::output::write_png(
                file,
                image.width,
                image.height,
                &image.radiance,
                exposure,
                &image.gap_fraction,
            )?;
        }
        last_stats = Some(stats);
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let Some(stats) = last_stats else {
        bail!("no view to render");
    };
    if !g.quiet {
        eprintln!(
            "gpurad: {} triangles, {} centroids, {} iterations (relative change {:.1e}), {} coverage-gap pixels",
            stats.triangles,
            stats.centroids,
            stats.iterations,
            stats.relative_change,
            stats.coverage_gap_pixels
        );
    }
    if !g.quiet
        && let Some(times) = &stats.submissions
    {
        report_submission_times(times);
    }
    if let Some(p) = &a.stats {
        gpurad::output::write_atomic(p, serde_json::to_string_pretty(&stats)?.as_bytes())?;
    }
    Ok(())
}

/// `--time-submissions`: the labels with the longest submissions, on stderr.
fn report_submission_times(times: &[gpurad::gpu::submit::SubmissionStat]) {
    let count: u32 = times.iter().map(|s| s.count).sum();
    eprintln!("gpurad: {count} submissions timed; the longest by label (--stats has them all):");
    for s in times.iter().take(8) {
        eprintln!(
            "  {:>9.1} ms  {} (x{}, {:.1} ms in all)",
            s.max_ms, s.label, s.count, s.total_ms
        );
    }
}

/// `pattern` with its frame-number field (`%d`, or `%0Nd` zero-padded to N digits)
/// replaced by `frame`; None when it has no such field or more than one.
fn frame_path(pattern: &std::path::Path, frame: u32) -> Option<PathBuf> {
    let text = pattern.to_str()?;
    let at = text.find('%')?;
    let rest = &text[at + 1..];
    let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
    if !rest[digits.len()..].starts_with('d') || rest[digits.len() + 1..].contains('%') {
        return None;
    }
    let width: usize = if digits.is_empty() {
        0
    } else if digits.starts_with('0') && digits.len() > 1 && digits.len() <= 2 {
        digits[1..].parse().ok()?
    } else {
        return None;
    };
    Some(PathBuf::from(format!(
        "{}{frame:0width$}{}",
        &text[..at],
        &rest[digits.len() + 1..]
    )))
}

fn animate(g: &Global, a: &AnimateArgs) -> Result<()> {
    use gpurad::scene::{Light, LightKind};
    use gpurad::solve::pipeline::SolveOptions;
    let r = &a.render;
    let (Some(path), Some(pattern)) = (&r.path, &r.out) else {
        bail!("give a scene and --out PATTERN (see gpurad animate --help)");
    };
    let Some(first) = frame_path(pattern, 0) else {
        bail!(
            "--out {}: must hold one frame number field, %d or %0Nd (frames/frame_%04d.png)",
            pattern.display()
        );
    };
    let exr = check_image_out(path, &first)?;
    if matches!(r.camera, Some(CameraArg::All)) {
        bail!("--camera all: animate renders one camera; give --camera N");
    }
    if r.view.is_some() {
        bail!("--view: debug views are for single renders, not animate");
    }
    let mut scene = scene::load(path, &r.load.options())?;
    r.solve.light_scene(&mut scene)?;
    // The lights of frame t: a sun on its arc, emission and intensities scaled.
    let sun = match (a.sun_from, a.sun_to) {
        (Some(from), Some(to)) => {
            let k = match scene
                .lights
                .iter()
                .position(|l| l.kind == LightKind::Directional)
            {
                Some(k) => k,
                None => {
                    log::info!(
                        "{} has no directional light: adding a sun of {} lux",
                        path.display(),
                        a.sun_intensity
                    );
                    scene.lights.push(Light {
                        name: "sun".into(),
                        kind: LightKind::Directional,
                        color: glam::Vec3::ONE,
                        intensity: a.sun_intensity,
                        range: None,
                        position: glam::Vec3::ZERO,
                        direction: glam::Vec3::NEG_Y,
                    });
                    scene.lights.len() - 1
                }
            };
            Some((k, from, to))
        }
        _ => None,
    };
    let mut dims = Vec::new();
    for (k, d) in a.dim.iter().enumerate() {
        if a.dim[..k].iter().any(|e| e.name == d.name) {
            bail!("--dim {}: given twice; give each name once", d.name);
        }
        let mats: Vec<usize> = (0..scene.materials.len())
            .filter(|&i| scene.materials[i].name == d.name)
            .collect();
        let lights: Vec<usize> = (0..scene.lights.len())
            .filter(|&i| scene.lights[i].name == d.name)
            .collect();
        if mats.is_empty() && lights.is_empty() {
            let names: Vec<&str> = scene
                .materials
                .iter()
                .map(|m| m.name.as_str())
                .chain(scene.lights.iter().map(|l| l.name.as_str()))
                .collect();
            bail!(
                "--dim {}: {} has no material or light of that name (it has: {})",
                d.name,
                path.display(),
                names.join(", ")
            );
        }
        if mats
            .iter()
            .all(|&i| scene.materials[i].emissive == glam::Vec3::ZERO)
            && lights.is_empty()
        {
            log::warn!(
                "--dim {}: the material emits nothing, so dimming it changes nothing",
                d.name
            );
        }
        dims.push((d, mats, lights));
    }
    let base_emission: Vec<glam::Vec3> = scene.materials.iter().map(|m| m.emissive).collect();
    let base_intensity: Vec<f32> = scene.lights.iter().map(|l| l.intensity).collect();
    let frames = a.frames;
    let light_at = |scene: &mut gpurad::scene::Scene, frame: u32| {
        let t = if frames > 1 {
            frame as f32 / (frames - 1) as f32
        } else {
            0.0
        };
        for (i, m) in scene.materials.iter_mut().enumerate() {
            m.emissive = base_emission[i];
        }
        for (i, l) in scene.lights.iter_mut().enumerate() {
            l.intensity = base_intensity[i];
        }
        for (d, mats, lights) in &dims {
            let f = d.from + (d.to - d.from) * t;
            for &i in mats {
                scene.materials[i].emissive = base_emission[i] * f;
            }
            for &i in lights {
                scene.lights[i].intensity = base_intensity[i] * f;
            }
        }
        if let Some((k, from, to)) = sun {
            let az = (from.0 + (to.0 - from.0) * t).to_radians();
            let el = (from.1 + (to.1 - from.1) * t).to_radians();
            let towards_sun = glam::Vec3::new(el.cos() * az.sin(), el.sin(), el.cos() * az.cos());
            scene.lights[k].direction = -towards_sun;
        }
    };
    light_at(&mut scene, 0);
    let (cam, height, _) = camera_views(r, &scene, path, &first, exr)?.remove(0);
    let gpu = open_gpu(g)?;
    let opts = SolveOptions {
        width: r.width,
        height,
        spp: r.spp,
        direct: match r.direct {
            DirectArg::Pixel => gpurad::solve::render::DirectMode::Pixel,
            DirectArg::Basis => gpurad::solve::render::DirectMode::Basis,
        },
        nee: r.nee,
        ..r.solve.options()
    };
    let mut solver = gpurad::solve::pipeline::Solver::for_scene(&gpu, &scene)?;
    solver.set_basis_reuse(r.basis_reuse == OnOff::On);
    solver.set_shaded_samples(r.shaded_samples);
    if r.warm_up {
        warm_up(g, &gpu, &solver, &scene, &cam, &opts)?;
    }
    let clock = std::time::Instant::now();
    let (mut solved, opts) = solve_or_load(&gpu, &solver, &scene, &r.solve, opts, &|_| {})?;
    let solve_ms = clock.elapsed().as_secs_f64() * 1e3;
    // The camera's primary hits, once, where they fit a quarter of the largest buffer.
    let budget = gpu.limits.max_buffer_size / 4;
    let primary = solver.primary(&gpu, &solved, &cam, &opts, budget)?;
    if primary.is_none() {
        log::info!(
            "the primary hits of {}x{} x {} spp exceed {} MiB: traced per frame",
            opts.width,
            opts.height,
            opts.spp,
            budget >> 20
        );
    }
    let superpose = match (a.relight, sun.is_some()) {
        (RelightArg::Superpose, true) => bail!(
            "--relight superpose: a moving sun changes more than light strengths; use --relight iterate"
        ),
        (RelightArg::Iterate, _) | (RelightArg::Auto, true) => false,
        (RelightArg::Superpose, false) | (RelightArg::Auto, false) => true,
    };
    // Superposition: the light groups (everything not dimmed, then each --dim target) at
    // strength 1, one render each; a frame is their sum weighted by the strengths.
    let precompute = std::time::Instant::now();
    let groups = if superpose {
        let mut whole = scene.clone();
        for (i, m) in whole.materials.iter_mut().enumerate() {
            m.emissive = base_emission[i];
        }
        for (i, l) in whole.lights.iter_mut().enumerate() {
            l.intensity = base_intensity[i];
        }
        // The environment is never dimmed: it belongs to the first group alone.
        let only = |keep: &dyn Fn(bool, usize) -> bool, environment: bool| {
            let mut s = whole.clone();
            if !environment {
                s.environment = None;
            }
            for (i, m) in s.materials.iter_mut().enumerate() {
                if !keep(true, i) {
                    m.emissive = glam::Vec3::ZERO;
                }
            }
            for (i, l) in s.lights.iter_mut().enumerate() {
                if !keep(false, i) {
                    l.intensity = 0.0;
                }
            }
            s
        };
        let dimmed = |material: bool, i: usize| {
            dims.iter().any(|(_, m, l)| {
                if material {
                    m.contains(&i)
                } else {
                    l.contains(&i)
                }
            })
        };
        let mut scenes = vec![only(&|m, i| !dimmed(m, i), true)];
        for (_, mats, lights) in &dims {
            scenes.push(only(
                &|m, i| {
                    if m {
                        mats.contains(&i)
                    } else {
                        lights.contains(&i)
                    }
                },
                false,
            ));
        }
        log::info!(
            "relighting by superposition of {} light group(s)",
            scenes.len()
        );
        Some(gpurad::solve::superpose::Superposition::new(
            &gpu,
            &solver,
            &mut solved,
            &whole,
            &scenes,
            &cam,
            &opts,
            primary.as_ref(),
        )?)
    } else {
        None
    };
    let precompute_ms = if superpose {
        precompute.elapsed().as_secs_f64() * 1e3
    } else {
        0.0
    };
    let strengths = |frame: u32| -> Vec<f32> {
        let t = if frames > 1 {
            frame as f32 / (frames - 1) as f32
        } else {
            0.0
        };
        std::iter::once(1.0)
            .chain(dims.iter().map(|(d, _, _)| d.from + (d.to - d.from) * t))
            .collect()
    };
    use std::io::IsTerminal;
    let bar = if !g.quiet && std::io::stderr().is_terminal() {
        let b = indicatif::ProgressBar::new(frames as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed:>4} [{bar:30}] frame {pos}/{len} {msg}",
            )
            .map_err(|e| anyhow::anyhow!("progress bar: {e}"))?
            .progress_chars("=> "),
        );
        Some(b)
    } else {
        None
    };
    #[derive(serde::Serialize)]
    struct Frame {
        frame: u32,
        file: PathBuf,
        relight_ms: f64,
        render_ms: f64,
        /// Encoding and writing the file.
        write_ms: f64,
        iterations: u32,
        relative_change: f32,
    }
    let mut records = Vec::new();
    let mut exposure = r.exposure;
    let result = (|| -> Result<()> {
        for frame in 0..frames {
            let t0 = std::time::Instant::now();
            let mut iterations = solved.stats.iterations;
            let mut change = solved.stats.relative_change;
            let (image, relight_ms, render_ms) = match &groups {
                // One weighted sum of the group images: the whole frame.
                Some(sup) => {
                    let image = sup.frame(&gpu, &strengths(frame))?;
                    (iterations, change) = (0, 0.0);
                    (image, t0.elapsed().as_secs_f64() * 1e3, 0.0)
                }
                None => {
                    if frame > 0 {
                        light_at(&mut scene, frame);
                        let st = solver.relight(&gpu, &mut solved, &scene, &opts)?;
                        (iterations, change) = (st.iterations, st.relative_change);
                    }
                    let relight_ms = if frame > 0 {
                        t0.elapsed().as_secs_f64() * 1e3
                    } else {
                        0.0
                    };
                    let t1 = std::time::Instant::now();
                    let (image, _) = solver.render_with(
                        &gpu,
                        &solved,
                        &cam,
                        &opts,
                        primary.as_ref(),
                        &|_| {},
                    )?;
                    (image, relight_ms, t1.elapsed().as_secs_f64() * 1e3)
                }
            };
            let file = frame_path(pattern, frame).expect("checked above");
            let t2 = std::time::Instant::now();
            if exr {
                gpurad::output::write_exr(&file, image.width, image.height, &image.radiance)?;
            } else {
                // One exposure for every frame (the first frame's, unless given), so the
                // frames show the change of light, not an exposure that follows it.
                let e =
                    *exposure.get_or_insert_with(|| gpurad::output::auto_exposure(&image.radiance));
                gpurad::output::write_png(
                    &file,
                    image.width,
                    image.height,
                    &image.radiance,
                    e,
                    &image.gap_fraction,
                )?;
            }
            log::info!(
                "frame {frame}: relight {relight_ms:.1} ms ({iterations} iterations), render {render_ms:.1} ms"
            );
            let write_ms = t2.elapsed().as_secs_f64() * 1e3;
            records.push(Frame {
                frame,
                file,
                relight_ms,
                render_ms,
                write_ms,
                iterations,
                relative_change: change,
            });
            if let Some(b) = &bar {
                b.inc(1);
            }
        }
        Ok(())
    })();
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    result?;
    let relit: Vec<&Frame> = records.iter().skip(1).collect();
    let mean = |f: &dyn Fn(&Frame) -> f64| {
        if relit.is_empty() {
            0.0
        } else {
            relit.iter().map(|r| f(r)).sum::<f64>() / relit.len() as f64
        }
    };
    let (relight_ms, render_ms, write_ms) = (
        mean(&|r| r.relight_ms),
        mean(&|r| r.render_ms),
        mean(&|r| r.write_ms),
    );
    if !g.quiet {
        eprintln!(
            "gpurad: {frames} frames of {}x{}: solve {solve_ms:.0} ms once{}; per relit frame {:.1} ms ({relight_ms:.1} relight + {render_ms:.1} render, {:.1} fps; {write_ms:.1} ms more to write it)",
            opts.width,
            opts.height,
            if superpose {
                format!(
                    ", {} light groups rendered in {precompute_ms:.0} ms",
                    groups.as_ref().map_or(0, |s| s.groups)
                )
            } else {
                String::new()
            },
            relight_ms + render_ms,
            if relight_ms + render_ms > 0.0 {
                1e3 / (relight_ms + render_ms)
            } else {
                0.0
            }
        );
    }
    if let Some(p) = &r.stats {
        #[derive(serde::Serialize)]
        struct AnimateStats<'a> {
            method: &'static str,
            light_groups: u32,
            precompute_ms: f64,
            solve_ms: f64,
            solve: &'a gpurad::solve::pipeline::SolveStats,
            primary_hits_kept: bool,
            mean_relight_ms: f64,
            mean_render_ms: f64,
            mean_write_ms: f64,
            frames: &'a [Frame],
        }
        let st = AnimateStats {
            method: if superpose { "superpose" } else { "iterate" },
            light_groups: groups.as_ref().map_or(0, |s| s.groups),
            precompute_ms,
            solve_ms,
            solve: &solved.stats,
            primary_hits_kept: primary.is_some(),
            mean_relight_ms: relight_ms,
            mean_render_ms: render_ms,
            mean_write_ms: write_ms,
            frames: &records,
        };
        gpurad::output::write_atomic(p, serde_json::to_string_pretty(&st)?.as_bytes())?;
    }
    Ok(())
}

/// Solve `scene` with `opts`, or load the transfer that `--load-transfer` names and run
/// only the light-dependent stages; then save the transfer where `--save-transfer` asks.
/// Returns the solved scene and the options it was solved with (a loaded file's element
/// options replace those not given).
fn solve_or_load(
    gpu: &Gpu,
    solver: &gpurad::solve::pipeline::Solver,
    scene: &gpurad::scene::Scene,
    args: &SolveArgs,
    opts: gpurad::solve::pipeline::SolveOptions,
    progress: &dyn Fn(&str),
) -> Result<(
    gpurad::solve::pipeline::SolvedScene,
    gpurad::solve::pipeline::SolveOptions,
)> {
    use gpurad::solve::pipeline::SolveOptions;
    use gpurad::solve::transfer_file::{self, TransferKey};
    if let Some(file) = &args.save_transfer
        && let (Ok(a), Ok(b)) = (
            std::fs::canonicalize(&scene.source),
            std::fs::canonicalize(file),
        )
        && a == b
    {
        bail!(
            "--save-transfer {}: that is the input scene; gpurad never overwrites its input",
            file.display()
        );
    }
    let (solved, opts) = match &args.load_transfer {
        Some(file) => {
            let loaded = transfer_file::read(file)?;
            loaded.check_scene(scene)?;
            let f = loaded.key.clone();
            let given = |id: &str| args.given.iter().any(|g| g == id);
            // The file's options, with those given on the command line in their place.
            let mine = TransferKey::of(&opts, opts.transfer.unwrap_or(f.transfer));
            let asked = TransferKey {
                sampling: if given("centroids") || given("min_separation") {
                    mine.sampling
                } else {
                    f.sampling
                },
                seed: if given("seed") { mine.seed } else { f.seed },
                neighbors: if given("neighbors") {
                    mine.neighbors
                } else {
                    f.neighbors
                },
                radius_neighbors: if given("radius_neighbors") {
                    mine.radius_neighbors
                } else {
                    f.radius_neighbors
                },
                gap_probes: if given("gap_probes") {
                    mine.gap_probes
                } else {
                    f.gap_probes
                },
                radius_occlusion: if given("radius_occlusion") {
                    mine.radius_occlusion
                } else {
                    f.radius_occlusion
                },
                basis: if given("basis") { mine.basis } else { f.basis },
                basis_groups: if given("basis_groups") {
                    mine.basis_groups
                } else {
                    f.basis_groups
                },
                transfer: mine.transfer,
                weights: if given("weights") {
                    mine.weights
                } else {
                    f.weights
                },
                rays: if given("rays") { mine.rays } else { f.rays },
                lists: if given("gather_lists") {
                    mine.lists
                } else {
                    f.lists
                },
            };
            loaded.check_key(&asked)?;
            log::info!(
                "--load-transfer {}: {} elements, {:?} transfer",
                file.display(),
                loaded.sites.len(),
                f.transfer
            );
            let opts = SolveOptions {
                sampling: f.sampling,
                transfer: Some(f.transfer),
                rays: f.rays,
                gather_lists: f.lists,
                neighbors: f.neighbors,
                radius_neighbors: f.radius_neighbors,
                gap_probes: f.gap_probes,
                radius_occlusion: f.radius_occlusion,
                basis: f.basis,
                basis_groups: f.basis_groups,
                weights: f.weights,
                seed: f.seed,
                ..opts
            };
            let solved = solver.solve_loaded(gpu, scene, &loaded, &opts, progress)?;
            (solved, opts)
        }
        None => (solver.solve(gpu, scene, &opts, progress)?, opts),
    };
    if let Some(file) = &args.save_transfer {
        let key = TransferKey::of(&opts, solved.transfer.kind());
        let bytes = transfer_file::save(gpu, file, &solved, scene, &key)?;
        log::info!(
            "--save-transfer {}: {:.1} MiB",
            file.display(),
            bytes as f64 / 1048576.0
        );
    }
    Ok((solved, opts))
}

fn bench_solve(
    g: &Global,
    path: Option<PathBuf>,
    load: &LoadArgs,
    counts: &[u32],
    run: BenchRunArgs,
    json: Option<PathBuf>,
) -> Result<()> {
    let BenchRunArgs {
        transfer,
        rays,
        gather_lists,
        size,
        gap_probes,
        radius_occlusion,
        iteration,
    } = run;
    use gpurad::solve::pipeline::{Solver, TransferKind};
    let path = path.unwrap_or_else(|| {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell_box.gltf")
    });
    let scene = scene::load(&path, &load.options())?;
    let cam = gpurad::bench::bench_camera(&scene);
    let gpu = open_gpu_untimed(g)?;
    let solver = Solver::new(&gpu.compiling_every_variant())?;
    let transfer: Option<TransferKind> = transfer.map(Into::into);
    let lists = gather_lists.into();
    let opts = |n: u32| gpurad::solve::pipeline::SolveOptions {
        gap_probes,
        radius_occlusion,
        iteration: iteration.into(),
        ..gpurad::bench::solve_options(n, transfer, (rays, lists), size)
    };
    gpurad::bench::solve_warm_up(&gpu, &solver, &scene, rays, size)?;
    let mut results = Vec::new();
    for &n in counts {
        let t = std::time::Instant::now();
        match solver.run(&gpu, &scene, &cam, &opts(n), &|_| {}) {
            Ok((_, stats)) => {
                let total = t.elapsed().as_secs_f64() * 1e3;
                let parts: Vec<String> = stats
                    .stages
                    .iter()
                    .map(|s| format!("{} {:.0}", s.stage, s.wall_ms))
                    .collect();
                println!(
                    "{} ({:?}): n = {n}, {:?}, {} rays, {} nonzeros, {} iterations: total {total:.0} ms ({})",
                    gpu.info.name,
                    gpu.info.backend,
                    stats.transfer,
                    stats.visibility_rays,
                    stats.nonzeros,
                    stats.iterations,
                    parts.join(", ")
                );
                results.push(serde_json::json!({ "n": n, "total_ms": total, "stats": stats }));
            }
            Err(e) => {
                println!("{}: n = {n}: {e}", gpu.info.name);
                results.push(serde_json::json!({ "n": n, "error": e.to_string() }));
            }
        }
    }
    if let Some(p) = json {
        gpurad::output::write_atomic(&p, serde_json::to_string_pretty(&results)?.as_bytes())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_command_line_definition_is_consistent() {
        super::cli_command().debug_assert();
    }
}
