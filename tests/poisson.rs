//! Minimum-separation centroids (method.md M3) on lavapipe: the parallel rounds keep exactly
//! the candidates that sequential dart throwing in index order keeps (a CPU twin), and no
//! two kept sites on the same side of a surface are closer than the separation.

mod common;

use common::gpu;
use gpurad::bvh::BvhBuilder;
use gpurad::gpu_scene::{GpuMaterials, GpuScene};
use gpurad::solve::centroids::{CentroidSampler, Site};
use gpurad::solve::poisson::PoissonSampler;

fn conflict(a: &Site, b: &Site, d: f32) -> bool {
    let e: f32 = (0..3)
        .map(|k| (a.position[k] - b.position[k]).powi(2))
        .sum();
    let c: f32 = (0..3).map(|k| a.normal[k] * b.normal[k]).sum();
    e < d * d && c > 0.0
}

#[test]
fn parallel_dart_throwing_equals_the_sequential_one() {
    let g = gpu();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    for (file, d) in [
        ("scenes/sphere_disk.gltf", 3.0f32),
        ("scenes/cornell_box.gltf", 0.3),
    ] {
        let scene = gpurad::scene::load(&root.join(file), &Default::default()).unwrap();
        let gs = GpuScene::upload(g, &scene).unwrap();
        let mats = GpuMaterials::upload(g, &scene).unwrap();
        let sampler = CentroidSampler::new(g).unwrap();
        let builder = BvhBuilder::new(g).unwrap();
        let (sites, k) = PoissonSampler::new(g)
            .unwrap()
            .sample(g, &sampler, &builder, &gs, &mats, d, 4)
            .unwrap();
        let got: Vec<Site> = g.read(&sites.buffer, sites.count as usize).unwrap();
        let (cands, _) = sampler.sample(g, &gs, &mats, k, 4).unwrap();
        let cands: Vec<Site> = g.read(&cands.buffer, k as usize).unwrap();
        let mut kept: Vec<Site> = Vec::new();
        for c in &cands {
            if !kept.iter().any(|s| conflict(c, s, d)) {
                kept.push(*c);
            }
        }
        eprintln!("{file}: separation {d}: {k} candidates, {} kept", got.len());
        assert_eq!(
            got.len(),
            kept.len(),
            "{file}: kept count differs from sequential dart throwing"
        );
        assert_eq!(
            got, kept,
            "{file}: kept sites differ from sequential dart throwing"
        );
        for (i, a) in got.iter().enumerate() {
            for b in &got[i + 1..] {
                assert!(!conflict(a, b, d), "{file}: two sites closer than {d}");
            }
        }
    }
}

#[test]
fn impossible_separations_are_refused() {
    let g = gpu();
    let scene = gpurad::synth::room_with_spheres(4.0, 1, 4, 3);
    let gs = GpuScene::upload(g, &scene).unwrap();
    let mats = GpuMaterials::upload(g, &scene).unwrap();
    let sampler = CentroidSampler::new(g).unwrap();
    let builder = BvhBuilder::new(g).unwrap();
    let p = PoissonSampler::new(g).unwrap();
    for d in [0.0f32, -1.0, f32::NAN, 1e-5] {
        let e = p
            .sample(g, &sampler, &builder, &gs, &mats, d, 1)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("--min-separation"), "separation {d}: {e:?}");
    }
}
