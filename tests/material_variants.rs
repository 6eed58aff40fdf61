//! The stages' material variants (wgsl/shared/material.wgsl's constants `TEXTURES` and
//! `VERTEX_COLORS`, src/gpu_scene.rs `MaterialFeatures`): a scene is marked with the features
//! it uses, no fewer; the variant compiled without the features a scene lacks renders what
//! the every-path variant renders, within rounding; and vertex colours given to a scene are
//! seen through its variant.

mod common;

use common::gpu;
use gpurad::gpu_scene::MaterialFeatures;
use gpurad::scene::Scene;
use gpurad::solve::pipeline::{SolveOptions, Solver};
use gpurad::solve::render::Image;
use gpurad::trace::Pinhole;
use std::path::Path;

fn corpus(rel: &str) -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/corpus/gltf")
        .join(rel);
    gpurad::scene::load(&path, &Default::default()).unwrap()
}

/// Next-event rays, and emission-only samples (one shaded sample of four), so that every
/// stage with a variant runs: the gather's emission, the camera hits' sites, the shadow
/// rays' emitters, the emission-only samples.
fn options() -> SolveOptions {
    SolveOptions {
        width: 48,
        height: 48,
        spp: 4,
        nee: 2,
        ..common::small_solve()
    }
}

/// Solve and render `scene` with the scene's variants, or with every path compiled in.
fn render(scene: &Scene, every_path: bool) -> (Image, Vec<[f32; 4]>) {
    let g = gpu();
    let mut solver = Solver::for_scene(g, scene).unwrap();
    solver.set_shaded_samples(1);
    solver.set_every_material_path(every_path);
    let cam = Pinhole::from_camera(&scene.cameras[0]);
    let o = options();
    let solved = solver.solve(g, scene, &o, &|_| {}).unwrap();
    let (image, _) = solver.render(g, &solved, &cam, &o, &|_| {}).unwrap();
    (image, common::lambda(&solved))
}

/// (RMS difference / mean, largest difference / peak) of two images.
fn compare(a: &Image, b: &Image) -> (f64, f64) {
    let (mut sq, mut sum, mut peak, mut largest) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for (p, q) in a.radiance.iter().zip(&b.radiance) {
        for c in 0..3 {
            let d = (p[c] as f64 - q[c] as f64).abs();
            sq += d * d;
            sum += p[c] as f64;
            peak = peak.max(p[c] as f64);
            largest = largest.max(d);
        }
    }
    let count = a.radiance.len() as f64 * 3.0;
    assert!(sum > 0.0, "a black image hides every difference");
    ((sq / count).sqrt() / (sum / count), largest / peak)
}

#[test]
fn the_features_are_those_the_scene_uses() {
    let cases = [
        (common::scene_file("cornell_box.gltf"), false, false),
        (common::scene_file("sphere_disk.gltf"), false, false),
        (common::scene_file("textured_room.gltf"), true, false),
        (
            corpus("BoxVertexColors/glTF/BoxVertexColors.gltf"),
            false,
            true,
        ),
        (
            corpus("VertexColorTest/glTF/VertexColorTest.gltf"),
            true,
            true,
        ),
        (corpus("BoxTextured/glTF/BoxTextured.gltf"), true, false),
    ];
    for (scene, textures, vertex_colors) in cases {
        assert_eq!(
            MaterialFeatures::of(&scene),
            MaterialFeatures {
                textures,
                vertex_colors
            },
            "{}",
            scene.source.display()
        );
    }
}

#[test]
fn the_variant_without_a_scenes_missing_features_renders_as_every_path_does() {
    // Measured: lambda 7.2e-8 of its peak apart for the Cornell box (no feature) and 9.6e-9
    // for textured_room (textures, no vertex colours); the images 1.4e-8 RMS of the mean and
    // 2.0e-9 of the peak, and 2.8e-8 and 9.7e-8: the every-path variant multiplies the
    // sites' and the hits' albedo by interpolated white corners, 1 within an ulp. The bound
    // 1e-6 is ten times the largest.
    for name in ["cornell_box.gltf", "textured_room.gltf"] {
        let scene = common::scene_file(name);
        assert!(!MaterialFeatures::of(&scene).vertex_colors);
        let (variant, lambda_v) = render(&scene, false);
        let (every, lambda_e) = render(&scene, true);
        let (rms, largest) = compare(&variant, &every);
        let lambda = common::max_rel_diff(&lambda_v, &lambda_e);
        eprintln!(
            "{name}: image {rms:.2e} RMS / mean, {largest:.2e} largest / peak; lambda {lambda:.2e}"
        );
        assert!(
            lambda <= 1e-6,
            "{name}: lambda differs by {lambda:e} of its peak"
        );
        assert!(
            rms <= 1e-6 && largest <= 1e-6,
            "{name}: {rms:e} RMS, {largest:e} largest"
        );
    }
}

#[test]
fn vertex_colours_given_to_a_scene_are_seen_through_its_variant() {
    let plain = common::scene_file("cornell_box.gltf");
    let mut coloured = plain.clone();
    // Every corner green: the variant has vertex colours and no textures.
    coloured.colors = vec![glam::Vec4::new(0.2, 0.9, 0.2, 1.0); coloured.positions.len()];
    assert_eq!(
        MaterialFeatures::of(&coloured),
        MaterialFeatures {
            textures: false,
            vertex_colors: true
        }
    );
    let (a, _) = render(&plain, false);
    let (b, _) = render(&coloured, false);
    let (every, _) = render(&coloured, true);
    // Green walls: the image's red and blue fall against its green.
    let ratio = |img: &Image| {
        let (r, g) = img.radiance.iter().fold((0.0f64, 0.0f64), |(r, g), p| {
            (r + p[0] as f64, g + p[1] as f64)
        });
        r / g
    };
    assert!(
        ratio(&b) < 0.7 * ratio(&a),
        "red / green {} with green corners against {} without",
        ratio(&b),
        ratio(&a)
    );
    // The scene's variant and the every-path one compute the colours alike (textures
    // aside, which it has none of).
    let (rms, largest) = compare(&b, &every);
    assert!(
        rms <= 1e-6 && largest <= 1e-6,
        "{rms:e} RMS, {largest:e} largest"
    );
}
