//! Benchmarks. `gpurad bench rays`: BVH build time, SAH cost and closest-hit throughput for
//! incoherent (transfer-matrix-like) and camera rays on one adapter. `gpurad bench solve`:
//! the solve's stages for several centroid counts. `gpurad bench all`: a fixed, seeded
//! suite of both on every chosen adapter, with the peer ray tracers compiled in
//! (src/peer/) tracing the same rays in the same run, their hits checked against gpurad's.
//!
//! Times are wall-clock around submit + wait, after a warm-up run that compiles every
//! pipeline, and, where the adapter offers timestamp queries, also GPU time (first pass
//! begin to last pass end); each figure is the median of `repeats` runs, reported with the
//! min and max.

use crate::Result;
use crate::bvh::{BuildOptions, BvhBuilder};
use crate::gpu::Gpu;
use crate::gpu::timer::GpuTimer;
use crate::gpu_scene::{GpuScene, flatten};
use crate::peer::{Agreement, RayPeer};
use crate::scene::Scene;
use crate::solve::pipeline::{SolveOptions, SolveStats, Solver, TransferKind};
use crate::solve::transfer::GatherLists;
use crate::trace::{Hit, Pinhole, Ray, RayCaster, RayGen, Walk};
use bytemuck::Zeroable;
use serde::Serialize;
use std::fmt::Write as _;
use std::time::Instant;

#[derive(Debug, Clone, Serialize)]
pub struct Spread {
    pub median: f64,
    pub min: f64,
    pub max: f64,
}

impl Spread {
    fn of(mut v: Vec<f64>) -> Spread {
        v.sort_by(f64::total_cmp);
        Spread {
            median: v[v.len() / 2],
            min: v[0],
            max: v[v.len() - 1],
        }
    }

    /// `median (min..max)` with `digits` decimals.
    fn show(&self, digits: usize) -> String {
        format!(
            "{:.d$} ({:.d$}..{:.d$})",
            self.median,
            self.min,
            self.max,
            d = digits
        )
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct RayBench {
    pub adapter: String,
    pub backend: String,
    pub device_type: String,
    pub driver: String,
    pub scene: String,
    pub triangles: u32,
    pub build_ms: f64,
    pub build_ms_spread: Spread,
    /// The same builds timed by GPU timestamps (None where the adapter has none).
    pub build_gpu_ms: Option<Spread>,
    pub build_ms_per_mtri: f64,
    /// GPU time of each build pass (timestamp queries; empty where unsupported).
    pub build_passes_ms: Vec<(String, f64)>,
    pub sah_cost: f64,
    pub bvh_depth: u32,
    pub bvh_bytes: u64,
    pub rays: u32,
    pub incoherent_mrays_per_s: f64,
    pub incoherent_spread: Spread,
    /// By GPU timestamps of the same runs (None where the adapter has none).
    pub incoherent_gpu_mrays_per_s: Option<Spread>,
    pub incoherent_hit_fraction: f64,
    /// Camera rays per batch: one per pixel of a 1024-wide image, `rays / 1024` rows.
    pub camera_rays: u32,
    pub camera_mrays_per_s: f64,
    pub camera_spread: Spread,
    pub camera_gpu_mrays_per_s: Option<Spread>,
    /// The gather estimator's rays (src/solve/transfer.rs `GatherTransfer::transfer_rays`):
    /// `transfer_rays_per_receiver` cosine rays from each of `rays / that` area-uniform
    /// sites (seed 1), as a transfer construction casts them, traced alone.
    pub transfer_rays: u32,
    pub transfer_rays_per_receiver: u32,
    pub transfer_mrays_per_s: f64,
    pub transfer_spread: Spread,
    pub transfer_gpu_mrays_per_s: Option<Spread>,
    pub transfer_hit_fraction: f64,
    pub repeats: u32,
}

fn timed(gpu: &Gpu, f: impl FnOnce() -> Result<()>) -> Result<f64> {
    gpu.wait()?;
    let t = Instant::now();
    f()?;
    gpu.wait()?;
    Ok(t.elapsed().as_secs_f64())
}

/// Passes one timed run may record (a PLOC build has a few per iteration).
const TIMER_PASSES: u32 = 1024;

/// `repeats` runs of `f`, each timed by [`timed`] and, where the adapter has timestamps,
/// by a fresh [`GpuTimer`] over the passes `f` records (read after the wall clock stops),
/// with `between` called after each (the peers' turn, so gpurad and each peer alternate
/// and meet the same load on a shared machine): seconds per run, wall and GPU.
fn repeat(
    gpu: &Gpu,
    repeats: u32,
    mut f: impl FnMut(Option<&mut GpuTimer>) -> Result<()>,
    mut between: impl FnMut() -> Result<()>,
) -> Result<(Vec<f64>, Option<Vec<f64>>)> {
    let mut wall = Vec::new();
    let mut on_gpu = Vec::new();
    for _ in 0..repeats.max(1) {
        let mut timer = gpu.timestamps.then(|| GpuTimer::new(gpu, TIMER_PASSES));
        wall.push(timed(gpu, || f(timer.as_mut()))?);
        if let Some(t) = &timer
            && let Some(ms) = t.span_ms(gpu)?
        {
            on_gpu.push(ms / 1e3);
        }
        between()?;
    }
    let complete = on_gpu.len() == wall.len();
    Ok((wall, complete.then_some(on_gpu)))
}

/// Millions of `n` per second for each of `seconds`.
fn mega_per_s(n: u64, seconds: &[f64]) -> Spread {
    Spread::of(seconds.iter().map(|t| n as f64 / t / 1e6).collect())
}

fn ms(seconds: &[f64]) -> Spread {
    Spread::of(seconds.iter().map(|s| s * 1e3).collect())
}

/// `b[i] / a[i]` for each pair of runs.
fn paired(a: &[f64], b: &[f64]) -> Spread {
    Spread::of(a.iter().zip(b).map(|(a, b)| b / a).collect())
}

/// The camera of the ray and solve benchmarks: the scene's first, else one framing its
/// bounds from outside.
pub fn bench_camera(scene: &Scene) -> Pinhole {
    let (lo, hi) = scene.bounds();
    scene
        .cameras
        .first()
        .map_or_else(|| Pinhole::framing(lo, hi, 0.8), Pinhole::from_camera)
}

/// Gather rays per receiver of the benchmarks' transfer rays and solves.
pub const BENCH_GATHER_RAYS: u32 = 32;

pub fn bench_rays(gpu: &Gpu, scene: &Scene, rays: u32, repeats: u32) -> Result<RayBench> {
    Ok(bench_rays_with_peers(gpu, scene, (rays, BENCH_GATHER_RAYS), repeats, &mut [])?.0)
}

/// One peer on one scene: its build and trace rates, how its closest hits agree with
/// gpurad's, and gpurad's rate over the peer's (above 1 gpurad is faster). gpurad's and
/// the peer's timed runs alternate (gpurad, every peer, gpurad, ...); each ratio is the
/// median (min..max) over those pairs of runs, so a change of load between runs on a
/// shared machine moves both sides of a pair alike.
#[derive(Debug, Clone, Serialize)]
pub struct PeerBench {
    pub peer: String,
    pub build_ms: Spread,
    pub incoherent_mrays_per_s: Spread,
    pub camera_mrays_per_s: Spread,
    /// The peer on gpurad's transfer rays.
    pub transfer_mrays_per_s: Spread,
    /// gpurad's hits first, the peer's second.
    pub incoherent_agreement: Agreement,
    pub camera_agreement: Agreement,
    pub transfer_agreement: Agreement,
    pub incoherent_ratio: Spread,
    pub camera_ratio: Spread,
    /// gpurad's rate on its transfer rays over the peer's on the same rays.
    pub transfer_ratio: Spread,
    /// gpurad's rate on its transfer rays over the peer's on the incoherent rays (the
    /// performance issue's target: at least 1), pair by pair of runs.
    pub transfer_over_incoherent_ratio: Spread,
    /// gpurad's build rate over the peer's (the peer's build time over gpurad's).
    pub build_ratio: Spread,
}

/// Distances agree within this fraction of t (the GPU's and the peer's f32 intersection
/// arithmetic differ in order of operations) ...
pub const AGREE_REL_TOL: f32 = 1e-4;
/// ... plus this fraction of the scene's diagonal (hits near t = 0).
pub const AGREE_ABS_TOL: f32 = 1e-6;

/// The three batches of rays each scene traces.
#[derive(Clone, Copy)]
enum Batch {
    Incoherent,
    Camera,
    Transfer,
}

/// A peer's timings as they accumulate between gpurad's runs, per batch.
#[derive(Default)]
struct PeerRuns {
    build_s: Vec<f64>,
    trace_s: [Vec<f64>; 3],
    agreement: [Agreement; 3],
}

/// Time `peer.closest` on `rays` once, into `hits`.
fn time_peer(peer: &dyn RayPeer, rays: &[Ray], hits: &mut [Hit]) -> f64 {
    let t = Instant::now();
    peer.closest(rays, hits);
    t.elapsed().as_secs_f64()
}

/// [`bench_rays`], with each of `peers` (src/peer/) building over the same world-space
/// triangles and tracing exactly the rays gpurad traced (read back from the GPU), its
/// timed runs alternating with gpurad's, its closest hits compared with gpurad's. Three
/// batches of `rays`: incoherent, camera, and transfer rays of `gather_rays` a receiver.
pub fn bench_rays_with_peers(
    gpu: &Gpu,
    scene: &Scene,
    (rays, gather_rays): (u32, u32),
    repeats: u32,
    peers: &mut [Box<dyn RayPeer>],
) -> Result<(RayBench, Vec<PeerBench>)> {
    let repeats = repeats.max(1);
    let positions = flatten(&scene.positions);
    let gs = GpuScene::upload(gpu, scene)?;
    let builder = BvhBuilder::new(gpu)?;
    let opts = BuildOptions::default_preset();
    let mut runs: Vec<PeerRuns> = peers.iter().map(|_| PeerRuns::default()).collect();
    // Warm-up: the first dispatch of each pipeline compiles it (lavapipe: up to a second).
    let mut bvh = builder.build(gpu, &gs.positions, gs.num_tris, &opts)?;
    gpu.wait()?;
    let (build_s, build_gpu_s) = repeat(
        gpu,
        repeats,
        |t| {
            bvh = builder.build_timed(gpu, &gs.positions, gs.num_tris, &opts, t)?;
            Ok(())
        },
        || {
            for (p, r) in peers.iter_mut().zip(&mut runs) {
                let t = Instant::now();
                p.build(&positions)?;
                r.build_s.push(t.elapsed().as_secs_f64());
            }
            Ok(())
        },
    )?;
    let mut timer = GpuTimer::new(gpu, TIMER_PASSES);
    bvh = builder.build_timed(gpu, &gs.positions, gs.num_tris, &opts, Some(&mut timer))?;
    gpu.wait()?;
    let build_passes_ms = timer.read(gpu)?;
    let host = bvh.download(gpu)?;
    let stats = host
        .validate(&positions)
        .map_err(|e| crate::Error::Gpu(format!("BVH failed validation: {e}")))?;
    let sah = host.sah_cost();
    drop(host);

    let caster = RayCaster::new(gpu)?;
    let raygen = RayGen::new(gpu)?;
    let ray_buf = gpu.storage_unbound("bench rays", rays as u64 * 32)?;
    let hit_buf = gpu.storage_unbound("bench hits", rays as u64 * 16)?;
    // Each batch walked as gpurad walks such rays: incoherent rays one an invocation,
    // camera and transfer rays four a walk (src/trace.rs `Walk`).
    let trace = |count: u32, kind: Batch, t: Option<&mut GpuTimer>| -> Result<()> {
        let mut enc = gpu.encoder("bench trace");
        let range = (0, count as u64);
        let walk = match kind {
            Batch::Incoherent => Walk::One,
            Batch::Camera | Batch::Transfer => Walk::Four,
        };
        caster.encode_closest_in(gpu, &mut enc, &bvh, (&ray_buf, &hit_buf), range, walk, t)?;
        gpu.submit(enc);
        Ok(())
    };
    let (lo, hi) = scene.bounds();
    let abs_tol = AGREE_ABS_TOL * (hi - lo).length();
    // One batch: gpurad's warm-up trace, its rays and hits read back when there are peers
    // (each peer's warm-up trace is compared with them), then the alternating timed runs.
    let batch = |count: u32,
                 peers: &[Box<dyn RayPeer>],
                 runs: &mut [PeerRuns],
                 kind: Batch|
     -> Result<(Vec<f64>, Option<Vec<f64>>, f64)> {
        trace(count, kind, None)?;
        gpu.wait()?;
        let ours: Vec<Hit> = gpu.read(&hit_buf, count as usize)?;
        let hit_fraction = ours.iter().filter(|h| h.tri != crate::trace::MISS).count() as f64
            / count.max(1) as f64;
        let batch: Vec<Ray> = if peers.is_empty() {
            Vec::new()
        } else {
            gpu.read(&ray_buf, count as usize)?
        };
        let mut hits = vec![Hit::zeroed(); batch.len()];
        for (p, r) in peers.iter().zip(runs.iter_mut()) {
            p.closest(&batch, &mut hits);
            r.agreement[kind as usize] = crate::peer::compare(&ours, &hits, AGREE_REL_TOL, abs_tol);
        }
        drop(ours);
        let (wall, on_gpu) = repeat(
            gpu,
            repeats,
            |t| trace(count, kind, t),
            || {
                for (p, r) in peers.iter().zip(runs.iter_mut()) {
                    r.trace_s[kind as usize].push(time_peer(p.as_ref(), &batch, &mut hits));
                }
                Ok(())
            },
        )?;
        Ok((wall, on_gpu, hit_fraction))
    };

    let mut enc = gpu.encoder("bench incoherent rays");
    raygen.encode_incoherent(gpu, &mut enc, &gs, &ray_buf, rays, 0x5eed)?;
    gpu.submit(enc);
    let (inc, inc_gpu, hit_fraction) = batch(rays, peers, &mut runs, Batch::Incoherent)?;

    let cam = bench_camera(scene);
    let width = 1024.min(rays.max(1));
    let height = (rays / width).max(1);
    let cam_rays = width * height;
    let mut enc = gpu.encoder("bench camera rays");
    raygen.encode_camera(gpu, &mut enc, &gs, &ray_buf, width, height, &cam)?;
    gpu.submit(enc);
    let (cam_t, cam_gpu, _) = batch(cam_rays, peers, &mut runs, Batch::Camera)?;

    // The transfer rays: `gather_rays` from each of rays / gather_rays sites, within one
    // binding (`GatherTransfer::transfer_rays` makes them in one pass).
    let m = gather_rays.clamp(1, rays.max(1));
    let fit = (gpu.max_binding_bytes() / 32 / m as u64).max(1) as u32;
    let receivers = (rays / m).clamp(1, fit);
    let transfer_count = receivers * m;
    {
        let mats = crate::gpu_scene::GpuMaterials::upload(gpu, scene)?;
        let (sites, _) = crate::solve::centroids::CentroidSampler::new(gpu)?
            .sample(gpu, &gs, &mats, receivers, 1)?;
        let made = crate::solve::transfer::GatherTransfer::new(gpu)?.transfer_rays(
            gpu,
            &gs,
            &mats.flags,
            &sites,
            (m, 1),
        )?;
        let mut enc = gpu.encoder("bench transfer rays");
        enc.copy_buffer_to_buffer(&made, 0, &ray_buf, 0, transfer_count as u64 * 32);
        gpu.submit(enc);
    }
    let (tr_t, tr_gpu, tr_hit_fraction) = batch(transfer_count, peers, &mut runs, Batch::Transfer)?;

    let build = ms(&build_s);
    let inc_spread = mega_per_s(rays as u64, &inc);
    let cam_spread = mega_per_s(cam_rays as u64, &cam_t);
    let bench = RayBench {
        adapter: gpu.info.name.clone(),
        backend: format!("{:?}", gpu.info.backend),
        device_type: format!("{:?}", gpu.info.device_type),
        driver: format!("{} {}", gpu.info.driver, gpu.info.driver_info),
        scene: scene.source.display().to_string(),
        triangles: gs.num_tris,
        build_ms: build.median,
        build_ms_per_mtri: build.median / (gs.num_tris.max(1) as f64 / 1e6),
        build_ms_spread: build,
        build_gpu_ms: build_gpu_s.as_deref().map(ms),
        build_passes_ms,
        sah_cost: sah,
        bvh_depth: stats.depth,
        bvh_bytes: bvh.bytes(),
        rays,
        incoherent_mrays_per_s: inc_spread.median,
        incoherent_spread: inc_spread,
        incoherent_gpu_mrays_per_s: inc_gpu.as_deref().map(|s| mega_per_s(rays as u64, s)),
        incoherent_hit_fraction: hit_fraction,
        camera_rays: cam_rays,
        camera_mrays_per_s: cam_spread.median,
        camera_spread: cam_spread,
        camera_gpu_mrays_per_s: cam_gpu.as_deref().map(|s| mega_per_s(cam_rays as u64, s)),
        transfer_rays: transfer_count,
        transfer_rays_per_receiver: m,
        transfer_mrays_per_s: mega_per_s(transfer_count as u64, &tr_t).median,
        transfer_spread: mega_per_s(transfer_count as u64, &tr_t),
        transfer_gpu_mrays_per_s: tr_gpu
            .as_deref()
            .map(|s| mega_per_s(transfer_count as u64, s)),
        transfer_hit_fraction: tr_hit_fraction,
        repeats,
    };
    let peer_benches = peers
        .iter()
        .zip(runs)
        .map(|(p, r)| {
            let [inc_s, cam_s, tr_s] = &r.trace_s;
            let [inc_a, cam_a, tr_a] = r.agreement.clone();
            PeerBench {
                peer: p.name(),
                build_ms: ms(&r.build_s),
                incoherent_mrays_per_s: mega_per_s(rays as u64, inc_s),
                camera_mrays_per_s: mega_per_s(cam_rays as u64, cam_s),
                transfer_mrays_per_s: mega_per_s(transfer_count as u64, tr_s),
                incoherent_ratio: paired(&inc, inc_s),
                camera_ratio: paired(&cam_t, cam_s),
                transfer_ratio: paired(&tr_t, tr_s),
                // Rates, not times: the batches differ in size.
                transfer_over_incoherent_ratio: Spread::of(
                    tr_t.iter()
                        .zip(inc_s)
                        .map(|(t, i)| (transfer_count as f64 / t) / (rays as f64 / i))
                        .collect(),
                ),
                build_ratio: paired(&build_s, &r.build_s),
                incoherent_agreement: inc_a,
                camera_agreement: cam_a,
                transfer_agreement: tr_a,
            }
        })
        .collect();
    Ok((bench, peer_benches))
}

/// The solve options of `gpurad bench solve` and `bench all` for `n` centroids: phi_L,
/// m = 10, tolerance 1e-4, seed 1, `size` x `size` at one sample per pixel, pixel mode
/// with next-event estimation (4 shadow rays), the estimator `transfer` (None: the
/// solve's default for n) with `rays` gather rays per element, keeping `lists` of each.
pub fn solve_options(
    n: u32,
    transfer: Option<TransferKind>,
    (rays, lists): (u32, GatherLists),
    size: u32,
) -> SolveOptions {
    use crate::solve::pipeline::Sampling;
    SolveOptions {
        sampling: Sampling::Count(n),
        transfer,
        rays,
        gather_lists: lists,
        neighbors: 10,
        radius_neighbors: crate::solve::radii::NeighborSet::DEFAULT,
        gap_probes: crate::solve::coverage::DEFAULT_PROBES,
        radius_occlusion: crate::solve::occlusion::DEFAULT_REACH,
        basis_groups: crate::solve::bases::BasisGroups::DEFAULT,
        basis: crate::solve::bases::Basis::Lehtinen,
        weights: crate::solve::integrals::PairwiseWeights::Integral,
        kernel: crate::solve::jacobi::TransportKernel::Physical,
        tolerance: 1e-4,
        max_iterations: 1000,
        iteration: crate::solve::jacobi::Iteration::DEFAULT,
        seed: 1,
        width: size,
        height: size,
        spp: 1,
        direct: crate::solve::render::DirectMode::Pixel,
        nee: 4,
    }
}

/// Compile every pipeline of both estimators by one small solve each (the first dispatch
/// of a pipeline compiles it; lavapipe takes up to a second per pipeline).
pub fn solve_warm_up(
    gpu: &Gpu,
    solver: &Solver,
    scene: &Scene,
    rays: u32,
    size: u32,
) -> Result<()> {
    let cam = bench_camera(scene);
    for t in [TransferKind::Pairwise, TransferKind::Gather] {
        solver.run(
            gpu,
            scene,
            &cam,
            &solve_options(300, Some(t), (rays, GatherLists::Full), size),
            &|_| {},
        )?;
    }
    Ok(())
}

/// One solve configuration run `repeats` times: end to end (solve and render), and the
/// rates of the transfer, Jacobi and render stages, from the solve's own per-stage wall
/// times (`SolveStats::stages`: each stage waits for its GPU work).
#[derive(Debug, Clone, Serialize)]
pub struct SolveBench {
    pub scene: String,
    pub centroids: u32,
    pub transfer: TransferKind,
    pub visibility_rays: u64,
    pub nonzeros: u64,
    pub iterations: u32,
    pub pixels: u64,
    pub total_ms: Spread,
    pub transfer_ms: Spread,
    pub transfer_mrays_per_s: Spread,
    pub transfer_mnonzeros_per_s: Spread,
    pub jacobi_ms: Spread,
    pub jacobi_iterations_per_s: Spread,
    /// Bytes one iteration must read at least: the matrix once (4 bytes per dense entry,
    /// 8 per sparse (element, phi) entry) and the per-element vectors once (site 80,
    /// epsilon 16, row scale 4, lambda in and out 16 each).
    pub jacobi_bytes_per_iteration: u64,
    pub jacobi_gb_per_s: Spread,
    pub render_ms: Spread,
    pub render_mpixels_per_s: Spread,
    /// Median wall time of every stage, in the solve's order.
    pub stages_ms: Vec<(String, f64)>,
    /// GPU bytes of the stored R and of the scene's BVH (`SolveStats`).
    pub transfer_bytes: u64,
    pub bvh_bytes: u64,
    pub repeats: u32,
}

/// The wall time of the stage whose name starts with `prefix` (ms, 0 when absent).
fn stage_ms(stats: &SolveStats, prefix: &str) -> f64 {
    stats
        .stages
        .iter()
        .filter(|s| s.stage.starts_with(prefix))
        .map(|s| s.wall_ms)
        .sum()
}

/// Run the solve of `opts` on `scene` `repeats` times (after [`solve_warm_up`]).
pub fn bench_solve_runs(
    gpu: &Gpu,
    solver: &Solver,
    scene: &Scene,
    opts: &SolveOptions,
    repeats: u32,
) -> Result<SolveBench> {
    let cam = bench_camera(scene);
    let mut runs = Vec::new();
    for _ in 0..repeats.max(1) {
        let t = Instant::now();
        let (_, stats) = solver.run(gpu, scene, &cam, opts, &|_| {})?;
        runs.push((t.elapsed().as_secs_f64() * 1e3, stats));
    }
    let last = &runs[runs.len() - 1].1;
    let per = |f: &dyn Fn(f64, &SolveStats) -> f64| {
        Spread::of(runs.iter().map(|(total, s)| f(*total, s)).collect())
    };
    let entry_bytes = match last.transfer {
        TransferKind::Pairwise => 4,
        TransferKind::Gather => 8,
    };
    let bytes = last.nonzeros * entry_bytes + last.centroids as u64 * (80 + 16 + 4 + 16 + 16);
    let pixels = last.width as u64 * last.height as u64 * last.spp.max(1) as u64;
    let stages_ms = last
        .stages
        .iter()
        .map(|st| {
            let name = st.stage.clone();
            let median = per(&|_, s| {
                s.stages
                    .iter()
                    .find(|x| x.stage == name)
                    .map_or(0.0, |x| x.wall_ms)
            })
            .median;
            (name, median)
        })
        .collect();
    Ok(SolveBench {
        scene: scene.source.display().to_string(),
        centroids: last.centroids,
        transfer: last.transfer,
        visibility_rays: last.visibility_rays,
        nonzeros: last.nonzeros,
        iterations: last.iterations,
        pixels,
        total_ms: per(&|t, _| t),
        transfer_ms: per(&|_, s| stage_ms(s, "transfer")),
        transfer_mrays_per_s: per(&|_, s| s.visibility_rays as f64 / stage_ms(s, "transfer") / 1e3),
        transfer_mnonzeros_per_s: per(&|_, s| s.nonzeros as f64 / stage_ms(s, "transfer") / 1e3),
        jacobi_ms: per(&|_, s| stage_ms(s, "jacobi")),
        jacobi_iterations_per_s: per(&|_, s| s.iterations as f64 / stage_ms(s, "jacobi") * 1e3),
        jacobi_bytes_per_iteration: bytes,
        jacobi_gb_per_s: per(&|_, s| {
            s.iterations as f64 * bytes as f64 / stage_ms(s, "jacobi") / 1e6
        }),
        render_ms: per(&|_, s| stage_ms(s, "render")),
        render_mpixels_per_s: per(&|_, s| pixels as f64 / stage_ms(s, "render") / 1e3),
        stages_ms,
        transfer_bytes: last.transfer_bytes,
        bvh_bytes: last.bvh_bytes,
        repeats: repeats.max(1),
    })
}

/// The fixed suite of `gpurad bench all`. Everything is seeded (ray generation 0x5eed,
/// the solve's seed 1), so two runs trace and solve the same work.
#[derive(Debug, Clone, Serialize)]
pub struct Suite {
    /// Scenes for the BVH and ray figures, by name.
    #[serde(skip)]
    pub ray_scenes: Vec<(String, Scene)>,
    pub ray_scene_names: Vec<String>,
    pub rays: u32,
    /// The solve's scene and centroid counts (each with the solve's default estimator).
    #[serde(skip)]
    pub solve_scene: (String, Scene),
    pub solve_scene_name: String,
    pub solve_centroids: Vec<u32>,
    pub gather_rays: u32,
    pub image_size: u32,
    pub repeats: u32,
}

impl Suite {
    /// The full suite: the synthetic rooms of 200k and 1M triangles, the Cornell box and
    /// the sphere-disk scene; 1M rays per batch; the Cornell box solved with 1,000
    /// (pairwise) and 10,000 (gather, 32 rays) centroids at 256 x 256; 5 repeats. `quick`:
    /// the Cornell box only, 65,536 rays, 300 centroids at 64 x 64, 2 repeats (tests).
    pub fn new(scenes_dir: &std::path::Path, quick: bool) -> Result<Suite> {
        let load = |name: &str| -> Result<(String, Scene)> {
            let s = crate::scene::load(&scenes_dir.join(name), &Default::default())?;
            Ok((name.to_string(), s))
        };
        let cornell = load("cornell_box.gltf")?;
        let ray_scenes = if quick {
            vec![cornell.clone()]
        } else {
            vec![
                (
                    "synthetic room (200k)".to_string(),
                    crate::synth::benchmark_room_of(200_000),
                ),
                (
                    "synthetic room (1M)".to_string(),
                    crate::synth::benchmark_room(),
                ),
                cornell.clone(),
                load("sphere_disk.gltf")?,
            ]
        };
        Ok(Suite {
            ray_scene_names: ray_scenes.iter().map(|(n, _)| n.clone()).collect(),
            ray_scenes,
            rays: if quick { 1 << 16 } else { 1 << 20 },
            solve_scene_name: cornell.0.clone(),
            solve_scene: cornell,
            solve_centroids: if quick { vec![300] } else { vec![1000, 10000] },
            gather_rays: BENCH_GATHER_RAYS,
            image_size: if quick { 64 } else { 256 },
            repeats: if quick { 2 } else { 5 },
        })
    }
}

/// One ray scene on one adapter: gpurad's figures and every peer's.
#[derive(Debug, Clone, Serialize)]
pub struct SceneBench {
    pub scene: String,
    pub gpurad: RayBench,
    pub peers: Vec<PeerBench>,
}

/// One adapter's results (or the error that stopped it).
#[derive(Debug, Clone, Serialize)]
pub struct AdapterBench {
    pub adapter: String,
    pub backend: String,
    pub device_type: String,
    pub driver: String,
    /// "gpu timestamps and wall" or "wall" (the adapter has no timestamp queries).
    pub timing: String,
    pub scenes: Vec<SceneBench>,
    pub solve: Vec<SolveBench>,
    pub error: Option<String>,
}

#[derive(Debug, Clone, Serialize)]
pub struct BenchAll {
    pub suite: Suite,
    pub peers: Vec<String>,
    pub threads: usize,
    /// /proc/loadavg before and after the run (Linux; None elsewhere): how loaded the
    /// machine was, since CPU adapters and CPU peers share its cores with everything else.
    pub load_before: Option<String>,
    pub load_after: Option<String>,
    pub adapters: Vec<AdapterBench>,
}

/// Run `suite` on each of `gpus` with every peer of this build (src/peer/), calling
/// `progress` with a line as each part finishes. An adapter that fails is recorded with
/// its error and the others still run.
pub fn bench_all(gpus: &[Gpu], suite: Suite, progress: &dyn Fn(&str)) -> Result<BenchAll> {
    let load_before = load_average();
    let mut peers = crate::peer::available()?;
    let mut adapters = Vec::new();
    for gpu in gpus {
        let mut a = AdapterBench {
            adapter: gpu.info.name.clone(),
            backend: format!("{:?}", gpu.info.backend),
            device_type: format!("{:?}", gpu.info.device_type),
            driver: format!("{} {}", gpu.info.driver, gpu.info.driver_info),
            timing: if gpu.timestamps {
                "gpu timestamps and wall".into()
            } else {
                "wall".into()
            },
            scenes: Vec::new(),
            solve: Vec::new(),
            error: None,
        };
        if let Err(e) = bench_adapter(gpu, &suite, &mut peers, &mut a, progress) {
            progress(&format!("{}: {e}", gpu.info.name));
            a.error = Some(e.to_string());
        }
        adapters.push(a);
    }
    Ok(BenchAll {
        peers: peers.iter().map(|p| p.name()).collect(),
        threads: crate::peer::threads(),
        suite,
        adapters,
        load_before,
        load_after: load_average(),
    })
}

/// The first three fields of /proc/loadavg (1, 5 and 15 minute averages).
fn load_average() -> Option<String> {
    let s = std::fs::read_to_string("/proc/loadavg").ok()?;
    Some(s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
}

fn bench_adapter(
    gpu: &Gpu,
    suite: &Suite,
    peers: &mut [Box<dyn RayPeer>],
    out: &mut AdapterBench,
    progress: &dyn Fn(&str),
) -> Result<()> {
    for (name, scene) in &suite.ray_scenes {
        let (r, pb) = bench_rays_with_peers(
            gpu,
            scene,
            (suite.rays, suite.gather_rays),
            suite.repeats,
            peers,
        )?;
        progress(&format!(
            "{}: {name}: build {:.0} ms, incoherent {:.2} Mrays/s, camera {:.2} Mrays/s, transfer {:.2} Mrays/s",
            gpu.info.name,
            r.build_ms,
            r.incoherent_mrays_per_s,
            r.camera_mrays_per_s,
            r.transfer_mrays_per_s
        ));
        for x in &pb {
            progress(&format!(
                "  {}: incoherent {:.2} Mrays/s ({:.4}% agree, gpurad/peer {:.3}), camera {:.2} ({:.4}%, {:.3}), transfer {:.2} ({:.4}%, {:.3}; gpurad transfer / peer incoherent {:.3})",
                x.peer,
                x.incoherent_mrays_per_s.median,
                x.incoherent_agreement.fraction() * 100.0,
                x.incoherent_ratio.median,
                x.camera_mrays_per_s.median,
                x.camera_agreement.fraction() * 100.0,
                x.camera_ratio.median,
                x.transfer_mrays_per_s.median,
                x.transfer_agreement.fraction() * 100.0,
                x.transfer_ratio.median,
                x.transfer_over_incoherent_ratio.median
            ));
        }
        out.scenes.push(SceneBench {
            scene: name.clone(),
            gpurad: r,
            peers: pb,
        });
    }
    let solver = Solver::new(&gpu.compiling_every_variant())?;
    let scene = &suite.solve_scene.1;
    solve_warm_up(gpu, &solver, scene, suite.gather_rays, suite.image_size)?;
    for &n in &suite.solve_centroids {
        let opts = solve_options(
            n,
            None,
            (suite.gather_rays, GatherLists::Full),
            suite.image_size,
        );
        let s = bench_solve_runs(gpu, &solver, scene, &opts, suite.repeats)?;
        progress(&format!(
            "{}: solve n = {n} ({:?}): {:.0} ms",
            gpu.info.name, s.transfer, s.total_ms.median
        ));
        out.solve.push(s);
    }
    Ok(())
}

impl BenchAll {
    /// The results as Markdown tables (what `--markdown` writes and the command prints).
    pub fn markdown(&self) -> String {
        let mut m = String::new();
        let s = &self.suite;
        let _ = writeln!(
            m,
            "Suite: {} rays per batch (incoherent: seed 0x5eed; camera: 1024 wide), solve of {} with {:?} centroids at {} x {}, median (min..max) of {} runs; peers: {}; {} CPU threads.\n",
            s.rays,
            s.solve_scene_name,
            s.solve_centroids,
            s.image_size,
            s.image_size,
            s.repeats,
            if self.peers.is_empty() {
                "none (build with --features embree,obvhs)".to_string()
            } else {
                self.peers.join(", ")
            },
            self.threads
        );
        if let (Some(a), Some(b)) = (&self.load_before, &self.load_after) {
            let _ = writeln!(m, "Load average (1, 5, 15 min): {a} before, {b} after.\n");
        }
        for a in &self.adapters {
            let _ = writeln!(
                m,
                "### {} ({}, {}; {})\n\nTiming: {}.\n",
                a.adapter, a.backend, a.device_type, a.driver, a.timing
            );
            if let Some(e) = &a.error {
                let _ = writeln!(m, "Stopped: {e}\n");
            }
            if !a.scenes.is_empty() {
                m.push_str("| scene | triangles | build ms | ms/Mtri | GPU build ms | SAH | incoherent Mrays/s | GPU | hit | camera Mrays/s | GPU | transfer Mrays/s | GPU | hit |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
                let opt = |x: &Option<Spread>, d: usize| {
                    x.as_ref()
                        .map_or("-".to_string(), |x| format!("{:.d$}", x.median, d = d))
                };
                for sc in &a.scenes {
                    let r = &sc.gpurad;
                    let _ = writeln!(
                        m,
                        "| {} | {} | {} | {:.0} | {} | {:.1} | {} | {} | {:.0}% | {} | {} | {} | {} | {:.0}% |",
                        sc.scene,
                        r.triangles,
                        r.build_ms_spread.show(1),
                        r.build_ms_per_mtri,
                        opt(&r.build_gpu_ms, 1),
                        r.sah_cost,
                        r.incoherent_spread.show(2),
                        opt(&r.incoherent_gpu_mrays_per_s, 2),
                        r.incoherent_hit_fraction * 100.0,
                        r.camera_spread.show(2),
                        opt(&r.camera_gpu_mrays_per_s, 2),
                        r.transfer_spread.show(2),
                        opt(&r.transfer_gpu_mrays_per_s, 2),
                        r.transfer_hit_fraction * 100.0,
                    );
                }
                m.push('\n');
            }
            if a.scenes.iter().any(|s| !s.peers.is_empty()) {
                m.push_str("| scene | peer | build ms | incoherent Mrays/s | agree | gpurad / peer | camera Mrays/s | agree | gpurad / peer | transfer Mrays/s | agree | gpurad / peer | gpurad transfer / peer incoherent | build: peer ms / gpurad ms |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
                for sc in &a.scenes {
                    for p in &sc.peers {
                        let _ = writeln!(
                            m,
                            "| {} | {} | {} | {} | {:.3}% | {} | {} | {:.3}% | {} | {} | {:.3}% | {} | {} | {} |",
                            sc.scene,
                            p.peer,
                            p.build_ms.show(1),
                            p.incoherent_mrays_per_s.show(2),
                            p.incoherent_agreement.fraction() * 100.0,
                            p.incoherent_ratio.show(3),
                            p.camera_mrays_per_s.show(2),
                            p.camera_agreement.fraction() * 100.0,
                            p.camera_ratio.show(3),
                            p.transfer_mrays_per_s.show(2),
                            p.transfer_agreement.fraction() * 100.0,
                            p.transfer_ratio.show(3),
                            p.transfer_over_incoherent_ratio.show(3),
                            p.build_ratio.show(3),
                        );
                    }
                }
                m.push('\n');
            }
            if !a.solve.is_empty() {
                m.push_str("| n | estimator | total ms | transfer ms | Mrays/s | Mnonzeros/s | Jacobi iterations | iterations/s | GB/s | render Mpixels/s |\n|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|\n");
                for v in &a.solve {
                    let _ = writeln!(
                        m,
                        "| {} | {:?} | {} | {:.0} | {:.2} | {:.2} | {} | {:.1} | {:.2} | {:.2} |",
                        v.centroids,
                        v.transfer,
                        v.total_ms.show(0),
                        v.transfer_ms.median,
                        v.transfer_mrays_per_s.median,
                        v.transfer_mnonzeros_per_s.median,
                        v.iterations,
                        v.jacobi_iterations_per_s.median,
                        v.jacobi_gb_per_s.median,
                        v.render_mpixels_per_s.median,
                    );
                }
                m.push('\n');
            }
        }
        m
    }
}
