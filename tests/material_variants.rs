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

/// A file of the shared corpus, if the corpus is there.
fn corpus(rel: &str) -> Option<Scene> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/corpus/gltf");
    if !dir.is_dir() {
        eprintln!("no corpus at {}: {rel} left out", dir.display());
        return None;
    }
    Some(gpurad::scene::load(&dir.join(rel), &Default::default()).unwrap())
}

/// Next-event rays, and emission-only samples (one shaded sample of four), so that the
/// stages with a variant that an opaque scene runs all run: the centroids and the gap
/// fill's probes, the gather's emission, the camera hits' sites, the shadow rays' emitters,
/// the emission-only samples. (The alpha test's variants run in tests/alpha_mask.rs, for
/// the features of its scenes.)
fn options() -> SolveOptions {
    SolveOptions {
        width: 48,
        height: 48,
        spp: 4,
        nee: 2,
        ..common::small_solve()
    }
}

/// Solve and render `scene` with the scene's variants, or with every path compiled in: the
/// image, lambda and the variant the stages ran.
fn render(scene: &Scene, every_path: bool) -> (Image, Vec<[f32; 4]>, MaterialFeatures) {
    let g = gpu();
    let mut solver = Solver::for_scene(g, scene).unwrap();
    solver.set_shaded_samples(1);
    solver.set_every_material_path(every_path);
    let cam = Pinhole::from_camera(&scene.cameras[0]);
    let o = options();
    let solved = solver.solve(g, scene, &o, &|_| {}).unwrap();
    let (image, stats) = solver.render(g, &solved, &cam, &o, &|_| {}).unwrap();
    (image, common::lambda(&solved), stats.material_features)
}

/// (RMS difference / mean, largest difference / peak) of two images.
fn compare(a: &Image, b: &Image) -> (f64, f64) {
    let (rms, largest, _) = common::image_difference(a, b);
    (rms, largest)
}

#[test]
fn the_features_are_those_the_scene_uses() {
    let cases = [
        (Some(common::scene_file("cornell_box.gltf")), false, false),
        (Some(common::scene_file("sphere_disk.gltf")), false, false),
        (Some(common::scene_file("textured_room.gltf")), true, false),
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
        let Some(scene) = scene else { continue };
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
        let features = MaterialFeatures::of(&scene);
        assert!(!features.vertex_colors);
        let (variant, lambda_v, ran_v) = render(&scene, false);
        let (every, lambda_e, ran_e) = render(&scene, true);
        // Two variants ran: the scene's, and the one with every path.
        assert_eq!((ran_v, ran_e), (features, MaterialFeatures::ALL), "{name}");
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
    let (a, _, _) = render(&plain, false);
    let (b, _, ran) = render(&coloured, false);
    assert!(ran.vertex_colors && !ran.textures);
    let (every, _, _) = render(&coloured, true);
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
    // The scene's variant (the colours, no textures) and the every-path one (textures
    // compiled in too, which the scene has none of) render alike.
    let (rms, largest) = compare(&b, &every);
    assert!(
        rms <= 1e-6 && largest <= 1e-6,
        "{rms:e} RMS, {largest:e} largest"
    );
}
