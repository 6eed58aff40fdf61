//! The occlusion bound on phi_L's radii (`--radius-occlusion`, src/solve/occlusion.rs,
//! wgsl/occlusion_radius.wgsl): alpha-dot <= K x the harmonic mean distance of 16 cosine
//! rays from the centroid.

mod common;

use gpurad::solve::centroids::Site;
use gpurad::solve::pipeline::{SolveOptions, Solver};
use std::path::Path;

/// A 4 x 4 floor facing up and a 2 x 2 lid facing down, `h` above its centre: a slab gap
/// of height h under the lid, open sky elsewhere.
fn lidded_floor(h: f32) -> gpurad::scene::Scene {
    use glam::Vec3;
    let mut scene = common::scene_file("cornell_box.gltf");
    let v = |x: f32, y: f32, z: f32| Vec3::new(x, y, z);
    scene.positions = vec![
        v(-2.0, 0.0, -2.0),
        v(-2.0, 0.0, 2.0),
        v(2.0, 0.0, 2.0),
        v(-2.0, 0.0, -2.0),
        v(2.0, 0.0, 2.0),
        v(2.0, 0.0, -2.0),
        // The lid, wound to face down.
        v(-1.0, h, -1.0),
        v(1.0, h, 1.0),
        v(-1.0, h, 1.0),
        v(-1.0, h, -1.0),
        v(1.0, h, -1.0),
        v(1.0, h, 1.0),
    ];
    scene.normals = [Vec3::Y; 6].into_iter().chain([Vec3::NEG_Y; 6]).collect();
    scene.uv_base = vec![glam::Vec2::ZERO; 12];
    scene.uv_emissive = vec![glam::Vec2::ZERO; 12];
    scene.colors = vec![glam::Vec4::ONE; 12];
    scene.material_ids = vec![0, 0, 1, 1];
    scene.textures.clear();
    scene.materials = vec![
        gpurad::scene::Material {
            name: "floor".into(),
            emissive: Vec3::splat(0.5),
            ..Default::default()
        },
        gpurad::scene::Material {
            name: "lid".into(),
            ..Default::default()
        },
    ];
    scene.lights.clear();
    scene
}

/// The sites and (alpha, alpha-dot) of a solve of `scene` with the bound's K.
fn elements(solver: &Solver, scene: &gpurad::scene::Scene, k: f32) -> (Vec<Site>, Vec<[f32; 2]>) {
    let g = common::gpu();
    let o = SolveOptions {
        radius_occlusion: k,
        // The fill would grow radii where the bound left gaps: this test is of the bound.
        gap_probes: 0,
        ..common::small_solve()
    };
    let solved = solver.solve(g, scene, &o, &|_| {}).unwrap();
    let n = solved.sites.count as usize;
    let sites: Vec<Site> = g.read(&solved.sites.buffer, n).unwrap();
    let radii: Vec<[f32; 2]> = g.read(&solved.radii.buffer, n).unwrap();
    let bounded = solved.stats.occlusion.map(|s| s.bounded_elements);
    assert_eq!(
        bounded.is_some(),
        k > 0.0,
        "the bound runs exactly when K > 0"
    );
    (sites, radii)
}

#[test]
fn radii_in_a_narrow_gap_are_bounded_by_the_distance_their_rays_travel() {
    // Between two parallel planes h apart a cosine ray travels h / cos theta, so the
    // harmonic mean distance is h / E[cos theta] = 1.5 h and K = 2 bounds alpha-dot at 3 h
    // (the 16 rays are stratified over the projected hemisphere: their mean of cos theta is
    // 2/3 within a few per cent). Sites of the open floor, whose rays leave the scene or
    // meet the lid's back far away, keep their nominal radii bit for bit.
    let g = common::gpu();
    let solver = Solver::new(g).unwrap();
    let h = 0.02f32;
    let scene = lidded_floor(h);
    let (sites, nominal) = elements(&solver, &scene, 0.0);
    let (again, bounded) = elements(&solver, &scene, 2.0);
    assert_eq!(sites.len(), again.len());
    let (mut inside, mut open) = (0, 0);
    let mut worst = 0.0f32;
    for ((s, a), (b, t)) in sites.iter().zip(&nominal).zip(again.iter().zip(&bounded)) {
        assert_eq!(s.position, b.position, "the same sites in the same order");
        assert_eq!(a[0], t[0], "alpha (the site distance) is left as it is");
        let p = glam::Vec3::from(s.position);
        let under = p.x.abs().max(p.z.abs());
        if under < 0.8 {
            // In the gap, on the floor or the lid: at least 0.2 = 10 h from the lid's edge.
            let expected = 3.0 * h;
            assert!(
                expected < a[1] && expected > a[1] / 8.0,
                "the nominal {} must leave the bound active and above its floor",
                a[1]
            );
            let rel = (t[1] - expected).abs() / expected;
            worst = worst.max(rel);
            assert!(
                rel < 0.1,
                "site at {p:?}: alpha-dot {} against 3 h = {expected}",
                t[1]
            );
            inside += 1;
        } else if under > 1.5 && p.y == 0.0 {
            assert_eq!(a[1], t[1], "open floor at {p:?}: the nominal radius");
            open += 1;
        }
    }
    println!("{inside} sites in the gap within {worst:.3} of 3 h, {open} open sites unchanged");
    assert!(
        inside > 20 && open > 100,
        "{inside} gap sites, {open} open sites"
    );
}

#[test]
fn a_double_sided_light_under_the_ceiling_lights_the_room_alike_whatever_the_seed() {
    // CornellBox-Original (corpus): its light quad hangs 1 cm under the ceiling and both of
    // its faces emit, so the gap between them traps light. Without the bound, the ceiling
    // elements centred in the gap spread that light over the open ceiling beside it, and
    // the image's mean brightness depends on how many the seed puts there.
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/corpus/gltf/CornellBox-Original/CornellBox-Original.gltf");
    let scene = gpurad::scene::load(&path, &Default::default()).unwrap();
    let g = common::gpu();
    let solver = Solver::new(g).unwrap();
    let (lo, hi) = scene.bounds();
    let cam = gpurad::trace::Pinhole::framing(lo, hi, 0.8);
    let mean = |k: f32, seed: u32| -> f64 {
        let o = SolveOptions {
            sampling: gpurad::solve::pipeline::Sampling::Count(2000),
            // The render's defaults: the test is of the elements, not of the rays' noise.
            rays: 64,
            nee: 4,
            radius_occlusion: k,
            seed,
            width: 64,
            height: 64,
            spp: 16,
            ..common::small_solve()
        };
        let (image, _) = solver.run(g, &scene, &cam, &o, &|_| {}).unwrap();
        let px = &image.radiance;
        px.iter().map(|p| (p[0] + p[1] + p[2]) as f64).sum::<f64>() / px.len() as f64
    };
    let spread = |k: f32| {
        let m: Vec<f64> = (1..=3).map(|s| mean(k, s)).collect();
        let (lo, hi) = m
            .iter()
            .fold((f64::MAX, 0.0f64), |(l, h), &x| (l.min(x), h.max(x)));
        println!(
            "K = {k}: image means {m:?}, largest over smallest {:.3}",
            hi / lo
        );
        hi / lo
    };
    let bounded = spread(gpurad::solve::occlusion::DEFAULT_REACH);
    let nominal = spread(0.0);
    // Measured: 1.061 with the bound, 1.653 without (seeds 1-3). The rest is the elements'
    // own noise from seed to seed at 2,000 of them: with the light made single-sided, so
    // that no gap traps light, the same seeds' 256-pixel renders at the defaults gave
    // 1.04 before the bound existed.
    assert!(
        bounded < 1.10,
        "with the bound the means differ by {bounded}"
    );
    assert!(
        nominal > 1.3,
        "without it they differ by {nominal} only: the test shows nothing"
    );
}
