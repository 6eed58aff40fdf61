//! The peer ray tracers of `gpurad bench all` (src/peer/, `--features embree` and/or
//! `obvhs`) against the f64 brute-force reference and gpurad's GPU closest hits, on the
//! same GPU-generated rays the benchmark traces. Without either feature this binary is
//! empty.
//!
//! `cargo test --features embree,obvhs --test peer`

#![cfg(any(feature = "embree", feature = "obvhs"))]

mod common;

use common::{brute_closest, gpu};
use gpurad::gpu_scene::{GpuScene, flatten};
use gpurad::peer::{Agreement, compare};
use gpurad::trace::{Hit, MISS, Ray, RayCaster, RayGen};

/// The synthetic room at about 5,000 triangles (closed, so nearly every incoherent ray
/// hits; spheres on the floor give shared edges and grazing rays), and 4,096 rays from it.
fn room_and_rays() -> (Vec<f32>, Vec<Ray>, Vec<Hit>) {
    let g = gpu();
    let scene = gpurad::synth::benchmark_room_of(5_000);
    let gs = GpuScene::upload(g, &scene).unwrap();
    let n = 4096u32;
    let rays_buf = g.storage("peer test rays", n as u64 * 32).unwrap();
    let raygen = RayGen::new(g).unwrap();
    let mut enc = g.device.create_command_encoder(&Default::default());
    raygen
        .encode_incoherent(g, &mut enc, &gs, &rays_buf, n, 0x5eed)
        .unwrap();
    g.queue.submit([enc.finish()]);
    let rays: Vec<Ray> = g.read(&rays_buf, n as usize).unwrap();
    let bvh = common::scene_bvh(&gs);
    let hits = RayCaster::new(g).unwrap().closest(g, &bvh, &rays).unwrap();
    (flatten(&scene.positions), rays, hits)
}

fn reference(positions: &[f32], rays: &[Ray]) -> Vec<Hit> {
    rays.iter()
        .map(|r| {
            let f = |v: [f32; 3]| v.map(|x| x as f64);
            match brute_closest(
                positions,
                f(r.origin),
                f(r.dir),
                r.tmin as f64,
                r.tmax as f64,
            ) {
                Some(h) => Hit {
                    t: h.t as f32,
                    tri: h.tri as u32,
                    u: h.u as f32,
                    v: h.v as f32,
                },
                None => Hit {
                    t: 0.0,
                    tri: MISS,
                    u: 0.0,
                    v: 0.0,
                },
            }
        })
        .collect()
}

fn check(name: &str, vs: &str, g: &Agreement) {
    eprintln!("{name} vs {vs}: {g:?}");
    // Disagreements can only be rays through a shared edge or vertex that one tracer's
    // f32 arithmetic lets pass between the triangles (neither gpurad's nor the peers'
    // test is exactly watertight): a handful in 4,096.
    assert!(
        g.agree + 4 >= g.rays,
        "{name} vs {vs}: {} of {} closest hits agree",
        g.agree,
        g.rays
    );
    assert!(
        g.same_triangle + g.both_miss + 8 >= g.rays,
        "{name} vs {vs}: too many ties on other triangles: {g:?}"
    );
}

#[test]
fn peers_agree_with_the_brute_force_reference_and_the_gpu() {
    let (positions, rays, gpu_hits) = room_and_rays();
    let reference = reference(&positions, &rays);
    let (lo, hi) = gpurad::synth::benchmark_room_of(5_000).bounds();
    let abs = gpurad::bench::AGREE_ABS_TOL * (hi - lo).length();
    let rel = gpurad::bench::AGREE_REL_TOL;
    check(
        "gpurad",
        "brute force",
        &compare(&gpu_hits, &reference, rel, abs),
    );
    let mut peers = gpurad::peer::available().unwrap();
    assert!(!peers.is_empty(), "a peer feature is enabled");
    for p in &mut peers {
        p.build(&positions).unwrap();
        let mut hits = vec![
            Hit {
                t: -1.0,
                tri: 7,
                u: 0.0,
                v: 0.0
            };
            rays.len()
        ];
        p.closest(&rays, &mut hits);
        check(
            &p.name(),
            "brute force",
            &compare(&reference, &hits, rel, abs),
        );
        check(&p.name(), "gpurad", &compare(&gpu_hits, &hits, rel, abs));
        // A rebuild over other triangles replaces the scene: a soup far from every ray
        // origin, so the rays that pointed at it before now miss or hit it anew.
        let moved: Vec<f32> = positions.iter().map(|x| x + 1e4).collect();
        p.build(&moved).unwrap();
        p.closest(&rays, &mut hits);
        assert!(
            hits.iter().filter(|h| h.tri == MISS).count() > rays.len() / 2,
            "{}: the rebuilt scene is the new one",
            p.name()
        );
    }
}
