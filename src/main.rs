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
    /// (--rays cosine rays per element, sparse). Default: pairwise up to 3000 centroids.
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
    /// m: the radius of an element reaches its m-th nearest other centroid.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=32))]
    neighbors: u32,
    /// Basis: Lehtinen's (partition of unity), a Gaussian radial basis, or Shepard's.
    #[arg(long, value_enum, default_value_t = BasisArg::Lehtinen)]
    basis: BasisArg,
    /// Transport kernel: physical (rho/pi) or the seed paper's (rho/(2 pi)).
    #[arg(long, value_enum, default_value_t = KernelArg::Physical)]
    kernel: KernelArg,
    /// Stop iterating when the largest relative change falls below this.
    #[arg(long, default_value_t = 1e-4, value_parser = parse_tolerance)]
    tolerance: f32,
    /// Stop iterating after this many iterations at most.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    max_iterations: u32,
    /// Seed of the centroid sampling and pixel jitter.
    #[arg(long, default_value_t = 1)]
    seed: u32,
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
    /// Pixel mode: shadow rays per pixel sample to the emissive surfaces (next-event
    /// estimation of their direct light); 0 takes it from the basis instead.
    #[arg(long, value_name = "N", default_value_t = 4, value_parser = clap::value_parser!(u32).range(0..=256))]
    nee: u32,
    /// Jittered samples per pixel.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1024))]
    spp: u32,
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
    let v: f32 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if v.is_finite() && v > 0.0 && v < 1.0 {
        Ok(v)
    } else {
        Err(format!("{v} is outside (0, 1)"))
    }
}

fn parse_separation(s: &str) -> Result<f32, String> {
    let v: f32 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(format!("{v} is not a positive distance"))
    }
}

fn parse_exposure(s: &str) -> Result<f32, String> {
    let v: f32 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if v.is_finite() && v > 0.0 && v <= 1e6 {
        Ok(v)
    } else {
        Err(format!("{v} is outside (0, 1e6]"))
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum BasisArg {
    Lehtinen,
    Gaussian,
    Shepard,
}

#[derive(Clone, Copy, ValueEnum)]
enum WeightsArg {
    Integral,
    Radius,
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
        /// Transfer estimator (default: the solve's default for each count).
        #[arg(long, value_enum)]
        transfer: Option<TransferArg>,
        /// Gather rays per element.
        #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u32).range(1..=4096))]
        rays: u32,
        /// Image size (square).
        #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u32).range(1..=4096))]
        size: u32,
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
}

fn main() {
    // Mesa's implicit device-select layer only reorders adapters for a display, which gpurad
    // does not use (it picks its own adapter), and without a display session it prints
    // "XDG_RUNTIME_DIR is invalid" twice on every run. A user's own setting wins.
    if std::env::var_os("NODEVICE_SELECT").is_none() {
        // SAFETY: first statement of main, before any thread exists.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
    let cli = Cli::parse();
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

fn open_gpu(g: &Global) -> Result<Gpu> {
    let gpu = Gpu::open(g.adapter.as_deref(), g.backend.into())?;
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
            transfer,
            rays,
            size,
            json,
        }) => {
            bench_solve(
                &cli.global,
                path,
                &load,
                &centroids,
                transfer,
                rays,
                size,
                json,
            )?;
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
            let gpus: Vec<Gpu> = if all_adapters || cli.global.adapter.as_deref() == Some("all") {
                let adapters = gpu::enumerate_adapters(cli.global.backend.into());
                if adapters.is_empty() {
                    bail!(gpurad::Error::Adapter(
                        "no adapter found; on Debian `apt-get install mesa-vulkan-drivers`".into()
                    ));
                }
                adapters
                    .iter()
                    .map(Gpu::from_adapter)
                    .collect::<Result<_, _>>()?
            } else {
                vec![open_gpu(&cli.global)?]
            };
            let mut results = Vec::new();
            for gpu in &gpus {
                let r = gpurad::bench::bench_rays(gpu, &scene, rays, repeats)
                    .with_context(|| format!("benchmark on {}", gpu.info.name))?;
                println!(
                    "{} ({}): {} triangles, build {:.2} ms ({:.1} ms/Mtri, {:.2}..{:.2}), SAH {:.1}, depth {}\n  \
                     incoherent {:.2} Mrays/s ({:.2}..{:.2}, {:.0}% hit), camera {:.2} Mrays/s ({:.2}..{:.2}), {} rays, median of {}",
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
    }
    Ok(())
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

fn render(g: &Global, a: &RenderArgs) -> Result<()> {
    use gpurad::solve::bases::Basis;
    use gpurad::solve::jacobi::TransportKernel;
    use gpurad::solve::pipeline::{STAGES, SolveOptions};
    let (Some(path), Some(out)) = (&a.path, &a.out) else {
        bail!("give a scene and --out FILE (see gpurad --help)");
    };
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
    let scene = scene::load(path, &a.load.options())?;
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
                out.clone(),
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
                out.clone(),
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
                    out.clone(),
                ));
            }
        },
    }
    let height = views[0].1;
    let gpu = open_gpu(g)?;
    use gpurad::solve::integrals::PairwiseWeights;
    use gpurad::solve::pipeline::{Sampling, TransferKind};
    let transfer = a.transfer.map(|t| match t {
        TransferArg::Pairwise => TransferKind::Pairwise,
        TransferArg::Gather => TransferKind::Gather,
    });
    let opts = SolveOptions {
        sampling: match a.min_separation {
            Some(d) => Sampling::MinSeparation(d),
            None => Sampling::Count(a.centroids),
        },
        transfer,
        rays: a.rays,
        neighbors: a.neighbors,
        basis: match a.basis {
            BasisArg::Lehtinen => Basis::Lehtinen,
            BasisArg::Gaussian => Basis::Gaussian,
            BasisArg::Shepard => Basis::Shepard,
        },
        weights: match a.weights {
            WeightsArg::Integral => PairwiseWeights::Integral,
            WeightsArg::Radius => PairwiseWeights::Radius,
        },
        kernel: match a.kernel {
            KernelArg::Physical => TransportKernel::Physical,
            KernelArg::Paper => TransportKernel::Paper,
        },
        tolerance: a.tolerance,
        max_iterations: a.max_iterations,
        seed: a.seed,
        width: a.width,
        height,
        spp: a.spp,
        direct: match a.direct {
            DirectArg::Pixel => gpurad::solve::render::DirectMode::Pixel,
            DirectArg::Basis => gpurad::solve::render::DirectMode::Basis,
        },
        nee: a.nee,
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
            b.inc(1);
            let next = STAGES
                .iter()
                .position(|s| done.starts_with(s))
                .and_then(|i| STAGES.get(i + 1));
            b.set_message(next.copied().unwrap_or("done"));
        }
    };
    let solver = gpurad::solve::pipeline::Solver::new(&gpu)?;
    let result = solver.solve(&gpu, &scene, &opts, &progress);
    let solved = match result {
        Ok(s) => s,
        Err(e) => {
            if let Some(b) = &bar {
                b.finish_and_clear();
            }
            return Err(e.into());
        }
    };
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
    if let Some(p) = &a.stats {
        gpurad::output::write_atomic(p, serde_json::to_string_pretty(&stats)?.as_bytes())?;
    }
    Ok(())
}

#[allow(
    clippy::too_many_arguments,
    reason = "the benchmark's flags, named apart"
)]
fn bench_solve(
    g: &Global,
    path: Option<PathBuf>,
    load: &LoadArgs,
    counts: &[u32],
    transfer: Option<TransferArg>,
    rays: u32,
    size: u32,
    json: Option<PathBuf>,
) -> Result<()> {
    use gpurad::solve::pipeline::{Sampling, SolveOptions, Solver, TransferKind};
    let path = path.unwrap_or_else(|| {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell_box.gltf")
    });
    let scene = scene::load(&path, &load.options())?;
    let cam = match scene.cameras.first() {
        Some(c) => gpurad::trace::Pinhole::from_camera(c),
        None => {
            let (lo, hi) = scene.bounds();
            gpurad::trace::Pinhole::framing(lo, hi, 0.8)
        }
    };
    let gpu = open_gpu(g)?;
    let solver = Solver::new(&gpu)?;
    let opts = |n: u32| SolveOptions {
        sampling: Sampling::Count(n),
        transfer: transfer.map(|t| match t {
            TransferArg::Pairwise => TransferKind::Pairwise,
            TransferArg::Gather => TransferKind::Gather,
        }),
        rays,
        neighbors: 10,
        basis: gpurad::solve::bases::Basis::Lehtinen,
        weights: gpurad::solve::integrals::PairwiseWeights::Integral,
        kernel: gpurad::solve::jacobi::TransportKernel::Physical,
        tolerance: 1e-4,
        max_iterations: 1000,
        seed: 1,
        width: size,
        height: size,
        spp: 1,
        direct: gpurad::solve::render::DirectMode::Pixel,
        nee: 4,
    };
    // Warm-up: compiles every pipeline of both estimators.
    for t in [TransferArg::Pairwise, TransferArg::Gather] {
        let mut o = opts(300);
        o.transfer = Some(match t {
            TransferArg::Pairwise => TransferKind::Pairwise,
            TransferArg::Gather => TransferKind::Gather,
        });
        solver.run(&gpu, &scene, &cam, &o, &|_| {})?;
    }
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
        use clap::CommandFactory;
        super::Cli::command().debug_assert();
    }
}
