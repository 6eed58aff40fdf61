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
    about = "Meshless finite-element radiosity on the GPU"
)]
struct Cli {
    #[command(flatten)]
    global: Global,
    #[command(subcommand)]
    command: Command,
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
    match cli.command {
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
        Command::Info { path, load, json } => {
            let scene = scene::load(&path, &load.options())?;
            let info = SceneInfo::from_scene(&scene);
            if json {
                println!("{}", serde_json::to_string_pretty(&info)?);
            } else {
                println!("{info}");
            }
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

#[cfg(test)]
mod tests {
    #[test]
    fn the_command_line_definition_is_consistent() {
        use clap::CommandFactory;
        super::Cli::command().debug_assert();
    }
}
