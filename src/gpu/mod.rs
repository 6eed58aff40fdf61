//! The GPU side of gpurad: adapter choice, the device context every stage is handed, shader
//! composition and validation, and the small kernel/buffer helpers the stages share.
//!
//! Stages never create their own device: they take a [`Gpu`] (device + queue + the limits that
//! were granted), so tests hand in the lavapipe device exactly as the CLI hands in the chosen
//! adapter (the shape of the wgpu examples).

pub mod buffers;
pub mod kernel;
pub mod memory;
pub mod shaders;
pub mod submit;
pub mod timer;

use crate::{Error, Result};
use serde::Serialize;

/// Loop iterations llvmpipe lets an invocation run ([`Gpu::loop_limit`]).
pub const LLVMPIPE_LOOP_LIMIT: u64 = 65_535;

/// A device and queue with the facts about the adapter that stages need.
#[derive(Clone)]
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    /// The limits granted to `device` (the adapter's own, so big scenes fit where they can).
    pub limits: wgpu::Limits,
    /// Whether timestamp queries were granted (GPU timings in stats and benches).
    pub timestamps: bool,
    /// The first validation or out-of-memory error wgpu reported outside an error scope;
    /// [`Gpu::wait`] turns it into an `Err`, so no failed dispatch passes silently.
    errors: std::sync::Arc<std::sync::Mutex<Option<String>>>,
    /// Set once the device is lost (driver reset, `Device::destroy`): every later
    /// [`Gpu::wait`] fails with it, since a lost device silently drops the work it is given.
    lost: std::sync::Arc<std::sync::Mutex<Option<String>>>,
    /// The last stage [`Gpu::finished`] saw complete, for messages about a loss.
    stage: std::sync::Arc<std::sync::Mutex<Option<String>>>,
    /// Submission times, when measured (src/gpu/submit.rs).
    submissions: submit::SubmissionLog,
    /// How much work a stage puts in one submission (src/gpu/submit.rs).
    pub caps: submit::SubmissionCaps,
    /// Every stage and kernel compiled on this device (src/gpu/kernel.rs): a second request
    /// for the same file, constants and entry point (two owners of a ray caster, say) is
    /// served from here instead of compiling again.
    pub(crate) compiled: kernel::Compiled,
    /// Stages made on this handle compile every tree variant at once (`src/trace.rs`
    /// `Traversal`: split binding, alpha test; the material variant of `eager_materials`
    /// alone), not on first use: for benchmarks, whose timed runs must not compile.
    pub(crate) every_variant: bool,
    /// The material variant (wgsl/shared/material.wgsl) that stages made on this handle
    /// compile up front; others compile when a scene first asks ([`Gpu::compiling_for`]).
    pub(crate) eager_materials: crate::gpu_scene::MaterialFeatures,
    /// The GPU time of each submission, by timestamps at the start and end of its command
    /// buffer, while [`Gpu::time_stages`] is on (src/gpu/submit.rs).
    pub(crate) stage_clock: submit::StageClockSlot,
}

/// What `gpurad adapters` prints about one adapter.
#[derive(Debug, Clone, Serialize)]
pub struct AdapterSummary {
    pub index: usize,
    pub name: String,
    pub backend: String,
    pub device_type: String,
    pub driver: String,
    pub driver_info: String,
    pub max_storage_buffer_binding_size: u64,
    pub max_buffer_size: u64,
    pub max_compute_workgroups_per_dimension: u32,
    pub max_compute_invocations_per_workgroup: u32,
    pub timestamp_query: bool,
}

/// Which backends to enumerate. gpurad targets Vulkan; GL (llvmpipe through EGL) only when
/// asked, because it is slower and lacks features the stages rely on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BackendChoice {
    #[default]
    Vulkan,
    All,
}

impl BackendChoice {
    fn backends(self) -> wgpu::Backends {
        match self {
            BackendChoice::Vulkan => wgpu::Backends::VULKAN,
            BackendChoice::All => wgpu::Backends::all(),
        }
    }
}

fn instance(backends: BackendChoice) -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    desc.backends = backends.backends();
    wgpu::Instance::new(desc)
}

/// Every adapter wgpu sees for the chosen backends, in wgpu's order (the order `--adapter
/// INDEX` refers to).
pub fn enumerate_adapters(backends: BackendChoice) -> Vec<wgpu::Adapter> {
    pollster::block_on(instance(backends).enumerate_adapters(backends.backends()))
}

pub fn summarize(index: usize, adapter: &wgpu::Adapter) -> AdapterSummary {
    let info = adapter.get_info();
    let limits = adapter.limits();
    AdapterSummary {
        index,
        name: info.name.clone(),
        backend: format!("{:?}", info.backend),
        device_type: format!("{:?}", info.device_type),
        driver: info.driver.clone(),
        driver_info: info.driver_info.clone(),
        max_storage_buffer_binding_size: limits.max_storage_buffer_binding_size,
        max_buffer_size: limits.max_buffer_size,
        max_compute_workgroups_per_dimension: limits.max_compute_workgroups_per_dimension,
        max_compute_invocations_per_workgroup: limits.max_compute_invocations_per_workgroup,
        timestamp_query: adapter.features().contains(wgpu::Features::TIMESTAMP_QUERY),
    }
}

const NO_ADAPTER_HELP: &str = "no Vulkan adapter found. gpurad needs a Vulkan driver: on Debian \
     `apt-get install mesa-vulkan-drivers` gives lavapipe, a CPU Vulkan device that works \
     everywhere (or install your GPU's Vulkan driver)";

/// Preference when no adapter is named: discrete, then integrated, then virtual, then CPU.
fn type_rank(t: wgpu::DeviceType) -> u32 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    }
}

/// Resolve `--adapter`: an index into [`enumerate_adapters`], or a case-insensitive
/// substring of the adapter's name; `None` picks by device type (see [`type_rank`]).
pub fn select_adapter(
    adapters: &[wgpu::Adapter],
    wanted: Option<&str>,
) -> Result<(usize, wgpu::Adapter)> {
    if adapters.is_empty() {
        return Err(Error::Adapter(NO_ADAPTER_HELP.into()));
    }
    let names: Vec<String> = adapters
        .iter()
        .enumerate()
        .map(|(i, a)| format!("{i}: {}", a.get_info().name))
        .collect();
    match wanted {
        None => {
            let (i, a) = adapters
                .iter()
                .enumerate()
                .min_by_key(|(i, a)| (type_rank(a.get_info().device_type), *i))
                .expect("adapters is not empty");
            Ok((i, a.clone()))
        }
        Some(s) => {
            if let Ok(i) = s.parse::<usize>() {
                return adapters.get(i).map(|a| (i, a.clone())).ok_or_else(|| {
                    Error::Adapter(format!(
                        "--adapter {i}: no adapter with that index (have {})",
                        names.join(", ")
                    ))
                });
            }
            let needle = s.to_lowercase();
            adapters
                .iter()
                .enumerate()
                .find(|(_, a)| a.get_info().name.to_lowercase().contains(&needle))
                .map(|(i, a)| (i, a.clone()))
                .ok_or_else(|| {
                    Error::Adapter(format!(
                        "--adapter {s:?}: no adapter name contains it (have {})",
                        names.join(", ")
                    ))
                })
        }
    }
}

impl Gpu {
    /// Open a device on `adapter` with the adapter's own limits (so scenes larger than the
    /// WebGPU defaults fit) and timestamp queries where offered.
    pub fn from_adapter(adapter: &wgpu::Adapter) -> Result<Gpu> {
        let info = adapter.get_info();
        let limits = adapter.limits();
        let timestamps = adapter.features().contains(wgpu::Features::TIMESTAMP_QUERY);
        // Timestamps between passes too, for the stages' GPU times (`Gpu::time_stages`).
        let inside =
            wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS;
        let required_features = if adapter.features().contains(inside) {
            inside
        } else if timestamps {
            wgpu::Features::TIMESTAMP_QUERY
        } else {
            wgpu::Features::empty()
        };
        let desc = wgpu::DeviceDescriptor {
            label: Some("gpurad device"),
            required_features,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc))
            .map_err(|e| Error::Device(format!("{} ({:?}): {e}", info.name, info.backend)))?;
        // Uncaptured errors would otherwise panic inside wgpu. Keep the first, report it at
        // the next wait.
        let errors = std::sync::Arc::new(std::sync::Mutex::new(None::<String>));
        let sink = errors.clone();
        device.on_uncaptured_error(std::sync::Arc::new(move |e: wgpu::Error| {
            log::error!("wgpu: {e}");
            if let Ok(mut slot) = sink.lock()
                && slot.is_none()
            {
                *slot = Some(match &e {
                    wgpu::Error::OutOfMemory { source } => {
                        format!("the device ran out of memory ({source})")
                    }
                    e => e.to_string(),
                });
            }
        }));
        let lost = std::sync::Arc::new(std::sync::Mutex::new(None::<String>));
        let lost_sink = lost.clone();
        device.set_device_lost_callback(move |reason, message| {
            log::error!("wgpu: device lost ({reason:?}): {message}");
            if let Ok(mut slot) = lost_sink.lock()
                && slot.is_none()
            {
                let why = if message.is_empty() {
                    String::new()
                } else {
                    format!(" ({message})")
                };
                *slot = Some(match reason {
                    wgpu::DeviceLostReason::Destroyed => format!("the device was destroyed{why}"),
                    _ => format!("the device was lost{why}; the driver may have reset it"),
                });
            }
        });
        Ok(Gpu {
            device,
            queue,
            info,
            limits,
            timestamps,
            errors,
            lost,
            stage: Default::default(),
            submissions: Default::default(),
            caps: Default::default(),
            compiled: Default::default(),
            every_variant: false,
            eager_materials: crate::gpu_scene::MaterialFeatures::NONE,
            stage_clock: Default::default(),
        })
    }

    /// The adapter gpurad would pick with `--adapter wanted` (None = by device type).
    pub fn open(wanted: Option<&str>, backends: BackendChoice) -> Result<Gpu> {
        let adapters = enumerate_adapters(backends);
        let (i, adapter) = select_adapter(&adapters, wanted)?;
        let gpu = Gpu::from_adapter(&adapter)?;
        log::info!(
            "adapter {i}: {} ({:?}, {:?}, driver {})",
            gpu.info.name,
            gpu.info.backend,
            gpu.info.device_type,
            gpu.info.driver
        );
        Ok(gpu)
    }

    /// The same device and queue with a smaller storage-binding limit, so tests can drive
    /// the splitting of large work (bands, chunks, batches) with small inputs.
    pub fn with_binding_limit(&self, bytes: u64) -> Gpu {
        let mut limits = self.limits.clone();
        limits.max_storage_buffer_binding_size = limits.max_storage_buffer_binding_size.min(bytes);
        Gpu {
            limits,
            ..self.clone()
        }
    }

    /// The same device and queue, where stages made with it compile each of their tree
    /// variants now rather than when a tree first asks for it (benchmarks: the warm-up then
    /// compiles what the timed runs use, the split-binding variants of large scenes too).
    /// Of the material variants only `eager_materials`' ([`Gpu::compiling_for`]); a
    /// benchmark's warm-up run of its scene compiles the scene's.
    pub fn compiling_every_variant(&self) -> Gpu {
        Gpu {
            every_variant: true,
            ..self.clone()
        }
    }

    /// The same device and queue, where stages that evaluate materials compile the variant
    /// for `features` up front (the scene's, known before the solver is made), so that the
    /// stages' times hold no compilation for it (as `every_variant`'s for benchmarks).
    pub fn compiling_for(&self, features: crate::gpu_scene::MaterialFeatures) -> Gpu {
        Gpu {
            eager_materials: features,
            ..self.clone()
        }
    }

    /// The same device and queue with other [`submit::SubmissionCaps`] (tests of the
    /// splitting).
    pub fn with_submission_caps(&self, caps: submit::SubmissionCaps) -> Gpu {
        Gpu {
            caps,
            ..self.clone()
        }
    }

    /// Loop iterations one invocation may run, all its loops together, before the driver
    /// ends them, where a limit is known. llvmpipe (lavapipe) keeps one counter per shader,
    /// decremented at every loop's back-edge and shared by all of its loops, and once it
    /// reaches 0 every loop exits, silently (Mesa's gallivm, `LP_MAX_TGSI_LOOP_ITERATIONS`
    /// = 65,535). It counts the loops of a SIMD group of invocations, which run while any
    /// lane is active, so a group takes the longest of its lanes' trips at each loop.
    /// tests/solve.rs `the_adapter_loop_limit_is_as_gpu_loop_limit_says` measures it.
    /// Stages whose loops grow with the input check against it ([`Gpu::check_loops`]) and
    /// stop with an error rather than return cut-short results. None: no limit known (a GPU's watchdog bounds the time
    /// instead: src/gpu/submit.rs).
    pub fn loop_limit(&self) -> Option<u64> {
        let llvmpipe = [&self.info.driver, &self.info.name]
            .iter()
            .any(|s| s.to_ascii_lowercase().contains("llvmpipe"));
        llvmpipe.then_some(LLVMPIPE_LOOP_LIMIT)
    }

    /// `Err(Limits)` where a stage's invocations would run `needed` loop iterations, past
    /// [`Gpu::loop_limit`]: "`what`, and ADAPTER ends every shader loop after LIMIT
    /// iterations`advice(limit)`" (the advice says what to change, from the limit). The one
    /// refusal of the stages that check their loops instead of having them cut.
    pub fn check_loops(
        &self,
        needed: u64,
        what: impl FnOnce() -> String,
        advice: impl FnOnce(u64) -> String,
    ) -> Result<()> {
        match self.loop_limit() {
            Some(limit) if needed > limit => Err(Error::Limits(format!(
                "{}, and {} ends every shader loop after {limit} iterations{}",
                what(),
                self.info.name,
                advice(limit)
            ))),
            _ => Ok(()),
        }
    }

    /// Largest storage binding, in bytes, this device allows (capped to what one u32 binding
    /// size can name).
    pub fn max_binding_bytes(&self) -> u64 {
        self.limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size)
    }

    /// Block until all submitted work is done; fails if wgpu reported an error since the
    /// last wait (a rejected dispatch, device loss, out of memory).
    ///
    /// The wait is a loop of bounded polls (one second each) that checks for device loss
    /// between them, so a device lost while work is queued ends the wait with an error
    /// instead of blocking; a poll that panics inside wgpu (it does on a lost device's
    /// fence) becomes an error too.
    pub fn wait(&self) -> Result<()> {
        self.wait_for(None)
    }

    /// [`Gpu::wait`] for the submission `index` and the work before it only (`None`: all
    /// submitted work), so work queued after it keeps the device busy meanwhile.
    pub fn wait_for(&self, index: Option<wgpu::SubmissionIndex>) -> Result<()> {
        let mut index = index;
        loop {
            self.check_lost()?;
            let polled = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                self.device.poll(wgpu::PollType::Wait {
                    submission_index: index.clone(),
                    timeout: Some(std::time::Duration::from_secs(1)),
                })
            }));
            match polled {
                Ok(Ok(_)) => break,
                Ok(Err(wgpu::PollError::Timeout)) => continue,
                // A submission that failed (on a lost device) has no index to wait for:
                // wait for all the work instead, which reports the loss as `wait` does.
                Ok(Err(wgpu::PollError::WrongSubmissionIndex(..))) if index.is_some() => {
                    index = None;
                    continue;
                }
                Ok(Err(e)) => return Err(Error::Gpu(format!("waiting for the device: {e}"))),
                Err(panic) => {
                    let what = panic
                        .downcast_ref::<String>()
                        .map(String::as_str)
                        .or_else(|| panic.downcast_ref::<&str>().copied())
                        .unwrap_or("wgpu panicked");
                    let line = what.lines().find(|l| !l.trim().is_empty()).unwrap_or(what);
                    return Err(Error::Device(format!(
                        "lost while waiting for it ({})",
                        line.trim()
                    )));
                }
            }
        }
        self.check_lost()?;
        if let Some(e) = self.errors.lock().ok().and_then(|mut s| s.take()) {
            return Err(Error::Gpu(e));
        }
        Ok(())
    }

    /// Err once the device is lost (see [`Gpu::wait`]), naming the last stage that
    /// finished before it.
    pub fn check_lost(&self) -> Result<()> {
        match self.lost.lock().ok().and_then(|s| s.clone()) {
            Some(m) => Err(Error::Device(
                match self.stage.lock().ok().and_then(|s| s.clone()) {
                    Some(stage) => format!("{m}, after the stage {stage}"),
                    None => m,
                },
            )),
            None => Ok(()),
        }
    }

    /// The end of a stage of a run: [`Gpu::wait`], its error said with the stage's name,
    /// and the stage remembered for messages about a later loss.
    pub fn finished(&self, stage: &str) -> Result<()> {
        self.wait().map_err(|e| e.in_stage(stage))?;
        if let Ok(mut s) = self.stage.lock() {
            *s = Some(stage.to_string());
        }
        Ok(())
    }
}
