//! `gpurad animate` and `--save-transfer` / `--load-transfer` as a user meets them: real
//! invocations of the built binary, compared with plain renders of the same lights.

mod common;

use common::cli::{gpurad, run, scene};

use std::path::{Path, PathBuf};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gpurad-animate-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn exr(path: &Path) -> Vec<f32> {
    image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb32f()
        .into_raw()
}

/// The Cornell box with the ceiling light's emissive strength set to `strength` (15 in the
/// file): the same geometry and albedo, other emission.
fn cornell_with_light(dir: &Path, strength: f64) -> PathBuf {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(scene("cornell_box.gltf")).unwrap()).unwrap();
    let light = v["materials"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .find(|m| m["name"] == "light")
        .unwrap();
    light["extensions"]["KHR_materials_emissive_strength"]["emissiveStrength"] = strength.into();
    let p = dir.join(format!("box_{strength}.gltf"));
    std::fs::write(&p, v.to_string()).unwrap();
    p
}

const SMALL: [&str; 8] = [
    "--width",
    "40",
    "--centroids",
    "400",
    "--seed",
    "7",
    "--tolerance",
    "1e-6",
];

fn max_rel(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    let peak = b.iter().fold(0.0f32, |m, &x| m.max(x));
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
        / peak
}

/// Animate the Cornell box's light from full strength to a quarter with `method`; the
/// frames and the stats.
fn dimmed_frames(d: &Path, method: &str) -> (Vec<PathBuf>, serde_json::Value) {
    let pattern = d.join(format!("{method}_%03d.exr"));
    let stats = d.join(format!("{method}.json"));
    let (code, _, err) = run(gpurad()
        .args(["animate", &scene("cornell_box.gltf"), "--out"])
        .arg(&pattern)
        .args([
            "--frames",
            "4",
            "--dim",
            "light:1:0.25",
            "--relight",
            method,
        ])
        .arg("--stats")
        .arg(&stats)
        .args(SMALL));
    assert_eq!(code, 0, "{err}");
    let frames: Vec<PathBuf> = (0..4)
        .map(|k| d.join(format!("{method}_{k:03}.exr")))
        .collect();
    for f in &frames {
        assert!(f.is_file(), "{} missing: {err}", f.display());
    }
    let v = serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    (frames, v)
}

#[test]
fn animate_frames_equal_renders_of_the_same_lights() {
    let d = dir("frames");
    let (iterated, vi) = dimmed_frames(&d, "iterate");
    let (superposed, vs) = dimmed_frames(&d, "superpose");
    // Frame 0 of the iteration is the render of the scene as it is: the same solve, the
    // same pixels.
    let plain = d.join("plain.exr");
    let (code, _, err) = run(gpurad()
        .arg(scene("cornell_box.gltf"))
        .arg("--out")
        .arg(&plain)
        .args(SMALL));
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        exr(&iterated[0]),
        exr(&plain),
        "frame 0 differs from a plain render"
    );
    // The last frame: the light at a quarter (15 x 0.25 = 3.75), against a full solve of a
    // file with that strength. Every iteration stops within 4 x the tolerance of its fixed
    // point (src/solve/jacobi.rs), and the pixels are linear in lambda.
    let quarter = cornell_with_light(&d, 3.75);
    let full = d.join("quarter.exr");
    let (code, _, err) = run(gpurad().arg(&quarter).arg("--out").arg(&full).args(SMALL));
    assert_eq!(code, 0, "{err}");
    for (name, frames) in [("iterate", &iterated), ("superpose", &superposed)] {
        let diff = max_rel(&exr(&frames[3]), &exr(&full));
        assert!(
            diff < 1e-4,
            "{name}: the last frame differs from a full solve by {diff:.2e}"
        );
    }
    // Superposition and iteration give the same frames; frame 0 the plain render.
    for k in 0..4 {
        let diff = max_rel(&exr(&superposed[k]), &exr(&iterated[k]));
        assert!(diff < 1e-4, "frame {k}: superposed vs iterated {diff:.2e}");
    }
    // The frames darken in order.
    let mean = |f: &Path| exr(f).iter().map(|&x| x as f64).sum::<f64>();
    let means: Vec<f64> = superposed.iter().map(|f| mean(f)).collect();
    assert!(
        means.windows(2).all(|w| w[1] < w[0]),
        "frames do not darken: {means:?}"
    );
    // Stats: one record per frame, times for the relit ones, the method.
    for (v, method, groups) in [(&vi, "iterate", 0), (&vs, "superpose", 2)] {
        assert_eq!(v["method"], method);
        assert_eq!(v["light_groups"], groups);
        assert_eq!(v["frames"].as_array().map(|a| a.len()), Some(4));
        assert_eq!(v["primary_hits_kept"], true);
        assert!(v["mean_relight_ms"].as_f64().unwrap() > 0.0);
        assert!(v["solve_ms"].as_f64().unwrap() > 0.0);
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_sun_sweeps_the_sphere_disk_scene() {
    let d = dir("sun");
    let pattern = d.join("sun_%d.png");
    let (code, _, err) = run(gpurad()
        .args(["animate", &scene("sphere_disk.gltf"), "--out"])
        .arg(&pattern)
        .args([
            "--frames",
            "3",
            "--sun-from",
            "0,90",
            "--sun-to",
            "90,20",
            "--exposure",
            "1",
            "--width",
            "48",
            "--centroids",
            "300",
        ]));
    assert_eq!(code, 0, "{err}");
    let imgs: Vec<Vec<u8>> = (0..3)
        .map(|k| {
            image::open(d.join(format!("sun_{k}.png")))
                .unwrap()
                .to_rgb8()
                .into_raw()
        })
        .collect();
    assert_ne!(imgs[0], imgs[1]);
    assert_ne!(imgs[1], imgs[2]);
    // A low sun lights the disk less than one overhead.
    let sum = |v: &[u8]| v.iter().map(|&x| x as u64).sum::<u64>();
    assert!(sum(&imgs[2]) < sum(&imgs[0]), "the low sun is not darker");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn animate_refuses_bad_input_without_writing_frames() {
    let d = dir("bad");
    let cornell = scene("cornell_box.gltf");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec![d.join("nofield.png").display().to_string()], "%d"),
        (vec![d.join("two_%d_%d.png").display().to_string()], "%d"),
        (
            vec![d.join("f_%d.jpg").display().to_string()],
            ".png or .exr",
        ),
        (
            vec![
                d.join("f_%d.png").display().to_string(),
                "--dim".into(),
                "nosuch:1:0".into(),
            ],
            "no material or light of that name (it has: white, red, green, light",
        ),
        (
            vec![
                d.join("f_%d.png").display().to_string(),
                "--dim".into(),
                "light:1".into(),
            ],
            "NAME:FROM:TO",
        ),
        (
            vec![
                d.join("f_%d.png").display().to_string(),
                "--sun-from".into(),
                "0,95".into(),
                "--sun-to".into(),
                "0,10".into(),
            ],
            "elevation -90 to 90",
        ),
        (
            vec![
                d.join("f_%d.png").display().to_string(),
                "--sun-from".into(),
                "0,45".into(),
            ],
            "--sun-to",
        ),
        (
            vec![
                d.join("f_%d.png").display().to_string(),
                "--camera".into(),
                "all".into(),
            ],
            "--camera all",
        ),
        (
            vec![
                d.join("f_%d.png").display().to_string(),
                "--frames".into(),
                "0".into(),
            ],
            "--frames",
        ),
        (
            vec![
                d.join("f_%d.png").display().to_string(),
                "--sun-from".into(),
                "0,45".into(),
                "--sun-to".into(),
                "90,45".into(),
                "--relight".into(),
                "superpose".into(),
            ],
            "--relight superpose: a moving sun",
        ),
        (
            vec![
                d.join("f_%d.png").display().to_string(),
                "--dim".into(),
                "light:1:0".into(),
                "--dim".into(),
                "light:0:1".into(),
            ],
            "--dim light: given twice",
        ),
    ];
    for (args, expect) in cases {
        let (code, _, err) = run(gpurad()
            .args(["animate", &cornell, "--out"])
            .args(&args)
            .args(["--width", "16", "--centroids", "100"]));
        assert_ne!(code, 0, "{args:?} was accepted");
        assert!(err.contains(expect), "{args:?}: {err}");
        let left: Vec<_> = std::fs::read_dir(&d).unwrap().collect();
        assert!(left.is_empty(), "{args:?} left files: {left:?}");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_saved_transfer_relights_a_scene_with_other_emission() {
    let d = dir("transfer");
    let file = d.join("box.gprt");
    let first = d.join("first.exr");
    let (code, _, err) = run(gpurad()
        .arg(scene("cornell_box.gltf"))
        .arg("--out")
        .arg(&first)
        .arg("--save-transfer")
        .arg(&file)
        .args(SMALL));
    assert_eq!(code, 0, "{err}");
    assert!(file.is_file());
    // A third of the light, from the file: element options not given are the file's.
    let third = cornell_with_light(&d, 5.0);
    let loaded = d.join("loaded.exr");
    let (code, _, err) = run(gpurad()
        .arg(&third)
        .arg("--out")
        .arg(&loaded)
        .arg("--load-transfer")
        .arg(&file)
        .args(["--width", "40", "--tolerance", "1e-6"]));
    assert_eq!(code, 0, "{err}");
    let full = d.join("full.exr");
    let (code, _, err) = run(gpurad().arg(&third).arg("--out").arg(&full).args(SMALL));
    assert_eq!(code, 0, "{err}");
    let diff = max_rel(&exr(&loaded), &exr(&full));
    assert!(diff < 1e-4, "loaded transfer vs full solve: {diff:.2e}");
    // Refusals, with no image written: other options given, another scene, a damaged file.
    let out = d.join("refused.png");
    let (code, _, err) = run(gpurad()
        .arg(&third)
        .arg("--out")
        .arg(&out)
        .arg("--load-transfer")
        .arg(&file)
        .args(["--width", "16", "--centroids", "500", "--neighbors", "8"]));
    assert_eq!(code, 1);
    assert!(
        err.contains("--centroids 400 in the file, --centroids 500 asked")
            && err.contains("--neighbors 10 in the file, --neighbors 8 asked"),
        "{err}"
    );
    let (code, _, err) = run(gpurad()
        .arg(scene("sphere_disk.gltf"))
        .arg("--out")
        .arg(&out)
        .arg("--load-transfer")
        .arg(&file)
        .args(["--width", "16"]));
    assert_eq!(code, 1);
    assert!(
        err.contains("made for another scene") && err.contains("the geometry"),
        "{err}"
    );
    let bytes = std::fs::read(&file).unwrap();
    let cut = d.join("cut.gprt");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let (code, _, err) = run(gpurad()
        .arg(&third)
        .arg("--out")
        .arg(&out)
        .arg("--load-transfer")
        .arg(&cut)
        .args(["--width", "16"]));
    assert_eq!(code, 1);
    assert!(err.contains("cut.gprt: truncated"), "{err}");
    assert!(!out.exists(), "a refused run wrote {}", out.display());
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn an_environment_stays_in_every_frame_whichever_way_frames_are_relit() {
    // The sphere-disk scene's sun dims to a quarter under a sky map (uniform texels, so its
    // draws and weights run too): superposition keeps the sky in the undimmed light group
    // alone, iteration relights with it every frame; both give the same frames, and the
    // sky is seen in each of them at its own radiance (0.25, 0.375, 0.5: exact in RGBE).
    let d = dir("environment");
    let sky = d.join("sky.hdr");
    image::DynamicImage::ImageRgb32F(image::Rgb32FImage::from_pixel(
        32,
        16,
        image::Rgb([0.25, 0.375, 0.5]),
    ))
    .save(&sky)
    .unwrap();
    let frames = |method: &str| -> Vec<Vec<f32>> {
        let pattern = d.join(format!("{method}_%03d.exr"));
        let (code, _, err) = run(gpurad()
            .args(["animate", &scene("sphere_disk.gltf"), "--out"])
            .arg(&pattern)
            .args(["--frames", "3", "--dim", "sun:1:0.25", "--relight", method])
            .arg("--environment")
            .arg(&sky)
            .args(SMALL));
        assert_eq!(code, 0, "{err}");
        (0..3)
            .map(|k| exr(&d.join(format!("{method}_{k:03}.exr"))))
            .collect()
    };
    let iterated = frames("iterate");
    let superposed = frames("superpose");
    for k in 0..3 {
        let diff = max_rel(&superposed[k], &iterated[k]);
        assert!(diff < 1e-4, "frame {k}: superposed vs iterated {diff:.2e}");
        // The image's top-left pixel sees the sky (the camera looks down at the disk from
        // above its rim).
        let corner = &superposed[k][..3];
        for (c, want) in corner.iter().zip([0.25f32, 0.375, 0.5]) {
            assert!((c - want).abs() < 1e-3, "frame {k}: corner {corner:?}");
        }
    }
    std::fs::remove_dir_all(&d).unwrap();
}
