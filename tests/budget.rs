//! The memory preflight (src/solve/budget.rs), out-of-memory and device loss
//! (src/gpu/mod.rs, src/gpu/buffers.rs): refusals before anything big is allocated, the
//! estimate against what wgpu's allocator really holds, and clear errors with no hang when
//! the device goes away mid-run.

mod common;

use gpurad::gpu::Gpu;
use gpurad::scene::Scene;
use gpurad::solve::budget::{Work, estimate};
use gpurad::solve::pipeline::{STAGES, Sampling, SolveOptions, Solver, TransferKind};
use gpurad::trace::Pinhole;
use std::process::Command;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Tests that measure the allocator run one at a time (they each open their own device,
/// but the machine's memory and cores are shared).
static SERIAL: Mutex<()> = Mutex::new(());

fn open() -> Gpu {
    Gpu::open(
        std::env::var("GPURAD_TEST_ADAPTER").ok().as_deref(),
        common::test_backends(),
    )
    .expect("tests need a Vulkan adapter: apt-get install mesa-vulkan-drivers (lavapipe)")
}

/// The Vulkan-only checks (its memory heaps, wgpu's allocator report) on another backend
/// (`GPURAD_TEST_BACKEND=all`): say so and skip.
fn vulkan_only(gpu: &Gpu, test: &str) -> bool {
    let other = gpu.info.backend != wgpu::Backend::Vulkan;
    if other {
        eprintln!(
            "{test}: SKIPPED on {:?} (a Vulkan-only check)",
            gpu.info.backend
        );
    }
    other
}

fn scene_path(name: &str) -> String {
    format!("{}/scenes/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn cornell() -> Scene {
    gpurad::scene::load(
        std::path::Path::new(&scene_path("cornell_box.gltf")),
        &Default::default(),
    )
    .unwrap()
}

fn options(n: u32, transfer: TransferKind) -> SolveOptions {
    SolveOptions {
        sampling: Sampling::Count(n),
        transfer: Some(transfer),
        rays: 32,
        max_iterations: 500,
        iteration: gpurad::solve::jacobi::Iteration::DEFAULT,
        seed: 7,
        width: 96,
        height: 72,
        ..common::small_solve()
    }
}

/// Run `f` on a thread and fail the test if it has not returned within `limit` (a hang).
fn within<T: Send + 'static>(limit: Duration, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    match rx.recv_timeout(limit) {
        Ok(v) => v,
        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
            panic!("no answer within {limit:?}: a hang")
        }
        Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => panic!("the run panicked"),
    }
}

fn gpurad(args: &[&str], env: &[(&str, &str)]) -> (i32, String, Duration) {
    let clock = Instant::now();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_gpurad"));
    cmd.args(args);
    for (k, v) in env {
        cmd.env(k, v);
    }
    let out = cmd.output().expect("run gpurad");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        clock.elapsed(),
    )
}

#[test]
fn a_huge_pairwise_run_is_refused_before_it_starts() {
    let dir = std::env::temp_dir().join(format!("gpurad-budget-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("huge.png");
    let out_s = out.to_str().unwrap();
    // 200,000 elements: a dense transfer of 149 GiB, more than this machine (or any GPU) has.
    let (code, err, took) = gpurad(
        &[
            &scene_path("cornell_box.gltf"),
            "--out",
            out_s,
            "--centroids",
            "200000",
            "--transfer",
            "pairwise",
            "-q",
        ],
        &[],
    );
    assert_eq!(code, 1, "{err}");
    let line = err.trim();
    assert_eq!(line.lines().count(), 1, "one line: {err}");
    assert!(
        line.contains("needs") && line.contains("MiB at its peak ("),
        "{line}"
    );
    assert!(line.contains("the adapter allows"), "{line}");
    assert!(
        line.contains("the dense transfer of 200000 elements: 149.0 GiB; use --transfer gather"),
        "{line}"
    );
    assert!(!out.exists(), "no output file");
    // Before the scene BVH: the time is the start-up (adapter, shaders), not a solve.
    assert!(took < Duration::from_secs(120), "{took:?}");
    eprintln!("refused in {took:?}: {line}");

    // A smaller run against a stated limit (the environment override): gather's sparse
    // entries dominate, and the advice names --rays.
    let (code, err, _) = gpurad(
        &[
            &scene_path("cornell_box.gltf"),
            "--out",
            out_s,
            "--centroids",
            "100000",
            "--transfer",
            "gather",
            "--rays",
            "256",
            "-q",
        ],
        &[("GPURAD_DEVICE_MEMORY_MIB", "4096")],
    );
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("the adapter allows 4096.0 MiB (GPURAD_DEVICE_MEMORY_MIB)")
            && err.contains("the gather transfer of 100000 elements x 256 rays")
            && err.contains("use fewer --rays"),
        "{err}"
    );
    assert!(!out.exists());
    // --min-separation: refused from the expected count before the sampling.
    let (code, err, _) = gpurad(
        &[
            &scene_path("cornell_box.gltf"),
            "--out",
            out_s,
            "--min-separation",
            "0.004",
            "--transfer",
            "pairwise",
            "-q",
        ],
        &[("GPURAD_DEVICE_MEMORY_MIB", "4096")],
    );
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("elements expected") && err.contains("use --transfer gather"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Bytes wgpu's allocator holds now (after letting it free what was dropped).
fn allocated(gpu: &Gpu) -> u64 {
    gpu.wait().unwrap();
    gpu.device
        .generate_allocator_report()
        .expect("the Vulkan backend reports its allocations")
        .total_allocated_bytes
}

/// The bytes of live allocations whose label contains `label`.
fn allocated_as(gpu: &Gpu, label: &str) -> u64 {
    gpu.device
        .generate_allocator_report()
        .unwrap()
        .allocations
        .iter()
        .filter(|a| a.name.contains(label))
        .map(|a| a.size)
        .sum()
}

/// The estimate against the allocator: what the solved scene keeps, and the peak of the
/// whole run (sampled every millisecond on another thread), for both estimators.
#[test]
fn the_estimate_matches_what_the_allocator_holds() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = cornell();
    let cam = Pinhole::from_camera(&scene.cameras[0]);
    use gpurad::solve::bases::Basis;
    for (n, transfer, basis) in [
        (1500, TransferKind::Pairwise, Basis::Lehtinen),
        (1500, TransferKind::Gather, Basis::Lehtinen),
        // phi_S's dense rows (src/solve/transfer.rs `dense_chunk`).
        (800, TransferKind::Gather, Basis::Shepard),
    ] {
        let gpu = open();
        if vulkan_only(&gpu, "the_estimate_matches_what_the_allocator_holds") {
            return;
        }
        let solver = Solver::new(&gpu).unwrap();
        let o = SolveOptions {
            basis,
            ..options(n, transfer)
        };
        let est = estimate(&Work::of(&gpu, &scene, &o));
        let base = allocated(&gpu);
        // The peak, sampled while the run goes on.
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let sampler = {
            let (device, stop) = (gpu.device.clone(), stop.clone());
            std::thread::spawn(move || {
                let mut peak = 0u64;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    if let Some(r) = device.generate_allocator_report() {
                        peak = peak.max(r.total_allocated_bytes);
                    }
                    std::thread::sleep(Duration::from_millis(1));
                }
                peak
            })
        };
        let solved = solver.solve(&gpu, &scene, &o, &|_| {}).unwrap();
        let held = allocated(&gpu) - base;
        let dense = allocated_as(&gpu, "pairwise transfer band");
        let sparse = allocated_as(&gpu, "gather rows")
            + allocated_as(&gpu, "gather row spans")
            + allocated_as(&gpu, "basis counts");
        let (_image, _) = solver.render(&gpu, &solved, &cam, &o, &|_| {}).unwrap();
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let peak = sampler.join().unwrap().saturating_sub(base);
        let kept_est = est.kept_total();
        let (peak_est, at) = est.peak();
        let tr = &est
            .stages
            .iter()
            .find(|s| s.name == "transfer")
            .unwrap()
            .kept[0];
        eprintln!(
            "{transfer:?} {basis:?} n={n}: kept {held} B (estimate {kept_est}), peak {peak} B (estimate {peak_est} in {}), transfer {} B (estimate {} B)",
            est.stages[at].name,
            dense + sparse,
            tr.bytes
        );
        // The matrix: dense, exactly what the estimate says (allocations round up a
        // little); gather, packed, exactly its entries, counts and spans, and at most the
        // estimate's bound (every list full).
        let tr_held = (dense + sparse) as f64;
        let m = o.rays as u64;
        let exact = match transfer {
            TransferKind::Pairwise => tr.bytes as f64,
            TransferKind::Gather => {
                (solved.stats.nonzeros * 8 + n as u64 * m * 4 + n as u64 * 8) as f64
            }
        };
        assert!(
            tr_held >= exact && tr_held <= exact * 1.02 + 3.0 * 4096.0,
            "transfer: {tr_held} allocated, {exact} expected"
        );
        assert!(
            exact <= tr.bytes as f64,
            "{exact} above the bound {}",
            tr.bytes
        );
        // What the bound leaves unused, out of the comparisons below.
        let slack = tr.bytes.saturating_sub(exact as u64);
        let transfer_at = est
            .stages
            .iter()
            .position(|s| s.name == "transfer")
            .unwrap();
        // What the solve keeps: within 2 % (allocations round up; uniforms are not counted).
        let ratio = held as f64 / (kept_est - slack) as f64;
        assert!(
            (0.98..=1.02).contains(&ratio),
            "kept {held} vs {kept_est} - {slack}"
        );
        // The peak: never above the estimate (it is a bound), and not far below it.
        let peak_expect = if at >= transfer_at {
            peak_est - slack
        } else {
            peak_est
        };
        assert!(
            peak as f64 <= peak_est as f64 * 1.02,
            "measured peak {peak} above the estimate {peak_est}"
        );
        assert!(
            peak as f64 >= peak_expect as f64 * 0.8,
            "measured peak {peak} far below the estimate {peak_est} - {slack}"
        );
    }
}

/// Out of memory during a run: the CLI under address-space limits (`ulimit -v`, so
/// lavapipe's allocations fail where a GPU's heap would run out) around what a gather solve
/// needs. Each run must end within its bound: exit 0, or exit 1 with one gpurad line naming
/// the allocation and "out of memory" (or the device creation refused for lack of memory).
/// The driver itself (LLVM's JIT) sometimes crashes when its own mmap fails under such a
/// limit (SIGSEGV): counted and printed, not gpurad's to catch.
#[test]
fn out_of_memory_during_a_run_is_a_clear_error() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let bin = env!("CARGO_BIN_EXE_gpurad");
    let out = std::env::temp_dir().join(format!("gpurad-oom-{}.png", std::process::id()));
    let (mut clean, mut ok, mut crashed) = (0, 0, 0);
    for limit_mb in [900u64, 1000, 1100, 1200] {
        let script = format!(
            "ulimit -v {}; exec timeout 240 {bin} {} --out {} --centroids 3000 --transfer gather \
             --rays 256 --width 64 --height 48 -q",
            limit_mb * 1000,
            scene_path("cornell_box.gltf"),
            out.display()
        );
        let clock = Instant::now();
        let o = Command::new("bash").args(["-c", &script]).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        let ours: Vec<&str> = err.lines().filter(|l| l.starts_with("gpurad: ")).collect();
        let code = o.status.code();
        eprintln!(
            "ulimit -v {limit_mb} MB: exit {code:?} in {:?}: {}",
            clock.elapsed(),
            ours.join(" | ")
        );
        assert_ne!(code, Some(124), "a hang under {limit_mb} MB");
        match code {
            Some(0) => ok += 1,
            Some(1) => {
                assert_eq!(ours.len(), 1, "one line of gpurad's: {err}");
                let m = ours[0];
                assert!(
                    m.contains("out of memory") || m.contains("Not enough memory"),
                    "{m}"
                );
                assert!(!out.exists() || ok > 0, "no partial output");
                clean += 1;
            }
            _ => crashed += 1,
        }
    }
    let _ = std::fs::remove_file(&out);
    eprintln!("out of memory: {clean} clear errors, {ok} runs that fit, {crashed} driver crashes");
    if clean == 0 {
        eprintln!("SKIPPED: no limit made an allocation fail on this adapter");
    }
}

/// Device loss after each stage of a solve (the device destroyed from the progress
/// callback): an `Err` naming the stage and the loss, within a bound, never a panic.
#[test]
fn device_loss_after_each_stage_is_a_clear_error_without_a_hang() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = std::sync::Arc::new(cornell());
    for stage in STAGES {
        let scene = scene.clone();
        let r = within(Duration::from_secs(300), move || {
            let gpu = open();
            let solver = Solver::new(&gpu).unwrap();
            let cam = Pinhole::from_camera(&scene.cameras[0]);
            let o = options(300, TransferKind::Pairwise);
            let device = gpu.device.clone();
            let lose = move |s: &str| {
                if s.starts_with(stage) {
                    device.destroy();
                }
            };
            let clock = Instant::now();
            let r = solver.run(&gpu, &scene, &cam, &o, &lose).map(|_| ());
            (r.map_err(|e| e.to_string()), clock.elapsed())
        });
        let (r, took) = r;
        eprintln!("destroyed after {stage}: {r:?} in {took:?}");
        match (stage, r) {
            // After the render the run has nothing left to do.
            ("render", Ok(())) => {}
            (_, Ok(())) => panic!("destroyed after {stage}, yet the run succeeded"),
            (_, Err(m)) => {
                assert!(m.contains("the device was destroyed"), "{stage}: {m}");
                assert!(
                    m.contains(&format!("after the stage {stage}")),
                    "{stage}: {m}"
                );
                assert!(m.starts_with("GPU device: "), "{stage}: {m}");
                assert_eq!(m.lines().count(), 1, "{m}");
            }
        }
    }
}

/// Device loss from another thread while the solve is waiting on the device: the wait
/// ends with the loss instead of blocking.
#[test]
fn device_loss_while_waiting_ends_the_wait() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = cornell();
    let gpu = open();
    let solver = Solver::new(&gpu).unwrap();
    let o = options(3000, TransferKind::Pairwise);
    let device = gpu.device.clone();
    let killer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(1500));
        device.destroy();
    });
    let r = within(Duration::from_secs(300), move || {
        solver
            .solve(&gpu, &scene, &o, &|_| {})
            .map(|_| ())
            .map_err(|e| e.to_string())
    });
    killer.join().unwrap();
    eprintln!("destroyed at 1.5 s: {r:?}");
    let m = r.expect_err("the device was destroyed during the solve");
    assert!(m.contains("the device was destroyed"), "{m}");
}

/// The Vulkan heap query through `as_hal` works on this adapter (lavapipe reports one
/// device-local heap, 2 GiB in Mesa 22/23, that it does not enforce), and the figure the
/// preflight uses for a CPU adapter is the system's available memory.
#[test]
fn the_adapter_memory_is_read() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let gpu = open();
    if vulkan_only(&gpu, "the_adapter_memory_is_read") {
        return;
    }
    let heaps = gpurad::gpu::memory::vulkan_device_local_bytes(&gpu);
    let mem = gpurad::gpu::memory::device_memory(&gpu);
    eprintln!(
        "{}: device-local heaps {heaps:?} B; the preflight uses {:?} B ({})",
        gpu.info.name, mem.bytes, mem.source
    );
    assert!(heaps.is_some_and(|b| b > 0), "{heaps:?}");
    if gpu.info.device_type == wgpu::DeviceType::Cpu {
        assert!(mem.source.contains("MemAvailable"), "{}", mem.source);
        assert!(mem.bytes.is_some_and(|b| b > 0));
    } else {
        assert_eq!(mem.bytes, heaps);
    }
}

/// A CPU adapter's reported heap is not its limit: lavapipe holds more buffers than its
/// 2 GiB heap (memory is only touched where written), which is why the preflight uses the
/// system's available memory for it.
#[test]
fn a_cpu_adapter_holds_more_than_its_reported_heap() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let gpu = open();
    let Some(heap) = gpurad::gpu::memory::vulkan_device_local_bytes(&gpu) else {
        return;
    };
    if gpu.info.device_type != wgpu::DeviceType::Cpu
        || gpurad::gpu::memory::mem_available().is_none_or(|m| m < 2 * heap)
    {
        eprintln!("SKIPPED: not a CPU adapter, or too little memory free");
        return;
    }
    let each = (gpu.limits.max_buffer_size / 2).min(1 << 30) & !3;
    let count = heap / each + 1;
    let buffers: Vec<wgpu::Buffer> = (0..count)
        .map(|i| {
            gpu.storage_unbound(&format!("heap test {i}"), each)
                .unwrap()
        })
        .collect();
    for (i, b) in buffers.iter().enumerate() {
        gpu.queue
            .write_buffer(b, each - 4, &(i as u32 + 7).to_le_bytes());
    }
    for (i, b) in buffers.iter().enumerate() {
        let v = gpu.read_bytes(b, each - 4, 4).unwrap();
        assert_eq!(u32::from_le_bytes([v[0], v[1], v[2], v[3]]), i as u32 + 7);
    }
    eprintln!(
        "{} buffers of {} MiB held and read back beside a {} MiB heap",
        count,
        each >> 20,
        heap >> 20
    );
}

#[test]
fn phi_s_past_the_loop_limit_is_refused_before_it_starts() {
    // phi_S visits every element up to three times a point (wgsl/basis_eval.wgsl), so on
    // an adapter that ends loops (lavapipe: 65,535 iterations) a large phi_S solve would
    // come out wrong, not just slow: refused before anything is allocated, with the limit.
    let gpu = open();
    let scene = cornell();
    let o = |n| SolveOptions {
        basis: gpurad::solve::bases::Basis::Shepard,
        ..options(n, TransferKind::Gather)
    };
    let Some(limit) = gpu.loop_limit() else {
        eprintln!("{}: no loop limit known; nothing to refuse", gpu.info.name);
        return;
    };
    let most = ((limit - 64) / 3) as u32;
    let e = gpurad::solve::budget::preflight(&gpu, &scene, &o(most + 1))
        .expect_err("one element past the limit is refused");
    let m = e.to_string();
    assert!(
        m.contains(&format!("{} elements", most + 1))
            && m.contains(&format!("at most {most} elements"))
            && m.contains(&format!("after {limit} iterations")),
        "{m}"
    );
    // At the cap the loop check lets it through (the memory preflight may still refuse).
    if let Err(e) = gpurad::solve::budget::preflight(&gpu, &scene, &o(most)) {
        assert!(!e.to_string().contains("shader loop"), "{e}");
    }
}
