//! `gpurad bench rays`: BVH build time, SAH cost and closest-hit throughput for incoherent
//! (transfer-matrix-like) and camera rays on one adapter. Times are wall-clock around
//! submit + wait, after a warm-up run that compiles every pipeline; each figure is the
//! median of `repeats` runs, reported with the min and max.

use crate::Result;
use crate::bvh::{BuildOptions, BvhBuilder};
use crate::gpu::Gpu;
use crate::gpu::timer::GpuTimer;
use crate::gpu_scene::{GpuScene, flatten};
use crate::scene::Scene;
use crate::trace::{Pinhole, RayCaster, RayGen};
use serde::Serialize;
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
    pub build_ms_per_mtri: f64,
    /// GPU time of each build pass (timestamp queries; empty where unsupported).
    pub build_passes_ms: Vec<(String, f64)>,
    pub sah_cost: f64,
    pub bvh_depth: u32,
    pub bvh_bytes: u64,
    pub rays: u32,
    pub incoherent_mrays_per_s: f64,
    pub incoherent_spread: Spread,
    pub incoherent_hit_fraction: f64,
    pub camera_mrays_per_s: f64,
    pub camera_spread: Spread,
    pub repeats: u32,
}

fn timed(gpu: &Gpu, f: impl FnOnce() -> Result<()>) -> Result<f64> {
    gpu.wait()?;
    let t = Instant::now();
    f()?;
    gpu.wait()?;
    Ok(t.elapsed().as_secs_f64())
}

pub fn bench_rays(gpu: &Gpu, scene: &Scene, rays: u32, repeats: u32) -> Result<RayBench> {
    let repeats = repeats.max(1);
    let gs = GpuScene::upload(gpu, scene)?;
    let builder = BvhBuilder::new(gpu)?;
    let opts = BuildOptions::default_preset();
    // Warm-up: the first dispatch of each pipeline compiles it (lavapipe: up to a second).
    let mut bvh = builder.build(gpu, &gs.positions, gs.num_tris, &opts)?;
    gpu.wait()?;
    let mut build_s = Vec::new();
    for _ in 0..repeats {
        build_s.push(timed(gpu, || {
            bvh = builder.build(gpu, &gs.positions, gs.num_tris, &opts)?;
            Ok(())
        })?);
    }
    let mut timer = GpuTimer::new(gpu, 64);
    bvh = builder.build_timed(gpu, &gs.positions, gs.num_tris, &opts, Some(&mut timer))?;
    gpu.wait()?;
    let build_passes_ms = timer.read(gpu)?;
    let host = bvh.download(gpu)?;
    let stats = host
        .validate(&flatten(&scene.positions))
        .map_err(|e| crate::Error::Gpu(format!("BVH failed validation: {e}")))?;
    let sah = host.sah_cost();
    drop(host);

    let caster = RayCaster::new(gpu)?;
    let raygen = RayGen::new(gpu)?;
    let ray_buf = gpu.storage_unbound("bench rays", rays as u64 * 32)?;
    let hit_buf = gpu.storage_unbound("bench hits", rays as u64 * 16)?;
    let run = || -> Result<f64> {
        timed(gpu, || {
            let mut enc = gpu.device.create_command_encoder(&Default::default());
            caster.encode_closest(gpu, &mut enc, &bvh, &ray_buf, &hit_buf, rays as u64)?;
            gpu.queue.submit([enc.finish()]);
            Ok(())
        })
    };

    let mut enc = gpu.device.create_command_encoder(&Default::default());
    raygen.encode_incoherent(gpu, &mut enc, &gs, &ray_buf, rays, 0x5eed)?;
    gpu.queue.submit([enc.finish()]);
    run()?;
    let inc: Vec<f64> = (0..repeats).map(|_| run()).collect::<Result<_>>()?;
    let hits: Vec<crate::trace::Hit> = gpu.read(&hit_buf, rays as usize)?;
    let hit_fraction =
        hits.iter().filter(|h| h.tri != crate::trace::MISS).count() as f64 / rays.max(1) as f64;

    // The scene's first camera, else one framing the bounds from outside.
    let (lo, hi) = scene.bounds();
    let cam = scene
        .cameras
        .first()
        .map_or_else(|| Pinhole::framing(lo, hi, 0.8), Pinhole::from_camera);
    let width = 1024.min(rays.max(1));
    let height = (rays / width).max(1);
    let cam_rays = width * height;
    let mut enc = gpu.device.create_command_encoder(&Default::default());
    raygen.encode_camera(gpu, &mut enc, &gs, &ray_buf, width, height, &cam)?;
    gpu.queue.submit([enc.finish()]);
    let cam_t: Vec<f64> = (0..repeats).map(|_| run()).collect::<Result<_>>()?;

    let mrays = |n: u32, s: &[f64]| Spread::of(s.iter().map(|t| n as f64 / t / 1e6).collect());
    let build = Spread::of(build_s.iter().map(|s| s * 1e3).collect());
    let inc_spread = mrays(rays, &inc);
    let cam_spread = mrays(cam_rays, &cam_t);
    Ok(RayBench {
        adapter: gpu.info.name.clone(),
        backend: format!("{:?}", gpu.info.backend),
        device_type: format!("{:?}", gpu.info.device_type),
        driver: format!("{} {}", gpu.info.driver, gpu.info.driver_info),
        scene: scene.source.display().to_string(),
        triangles: gs.num_tris,
        build_ms: build.median,
        build_ms_per_mtri: build.median / (gs.num_tris.max(1) as f64 / 1e6),
        build_ms_spread: build,
        build_passes_ms,
        sah_cost: sah,
        bvh_depth: stats.depth,
        bvh_bytes: bvh.bytes(),
        rays,
        incoherent_mrays_per_s: inc_spread.median,
        incoherent_spread: inc_spread,
        incoherent_hit_fraction: hit_fraction,
        camera_mrays_per_s: cam_spread.median,
        camera_spread: cam_spread,
        repeats,
    })
}
