//! The command line as a user meets it: real invocations of the built binary.

mod common;

use common::cli::{gpurad, read_json, run, scene, scratch_dir};

#[test]
fn info_json_has_the_documented_keys() {
    let (code, out, err) = run(gpurad().args(["info", "--json", &scene("cornell_box.gltf")]));
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    for key in [
        "triangles",
        "degenerate",
        "materials",
        "textures",
        "lights",
        "cameras",
        "bounds",
        "unsupported",
    ] {
        assert!(v.get(key).is_some(), "missing {key} in {out}");
    }
    assert_eq!(v["triangles"], 32);
    assert_eq!(v["cameras"], 1);
    assert_eq!(v["bounds"]["min"].as_array().map(|a| a.len()), Some(3));
}

#[test]
fn bad_scene_paths_and_flags_are_refused_clearly() {
    let (code, _, err) = run(gpurad().args(["info", "/nonexistent/scene.gltf"]));
    assert_eq!(code, 1);
    assert!(
        err.contains("/nonexistent/scene.gltf") && err.lines().count() == 1,
        "{err}"
    );
    let (code, _, err) = run(gpurad().args(["info", "--scene", "7", &scene("cornell_box.gltf")]));
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("scene"), "{err}");
    let (code, _, err) = run(gpurad().args(["bench", "rays", "--rays", "0"]));
    assert_ne!(code, 0);
    assert!(err.contains("--rays"), "{err}");
    let (code, _, err) = run(gpurad().args([
        "--adapter",
        "no-such-adapter",
        "bench",
        "rays",
        &scene("cornell_box.gltf"),
    ]));
    assert_eq!(code, 1);
    assert!(
        err.contains("no-such-adapter") && err.contains("have"),
        "{err}"
    );
}

#[test]
fn no_vulkan_driver_says_how_to_get_one() {
    // An ICD list naming nothing: the Vulkan loader finds no driver.
    let (code, _, err) = run(gpurad()
        .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
        .env("VK_DRIVER_FILES", "/nonexistent/icd.json")
        .args(["bench", "rays", &scene("cornell_box.gltf")]));
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("apt-get install mesa-vulkan-drivers"), "{err}");
}

#[test]
fn adapters_lists_lavapipe_with_its_limits() {
    let (code, out, err) = run(gpurad().args(["adapters", "--json"]));
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    let list = v.as_array().expect("a list");
    assert!(!list.is_empty());
    for a in list {
        for key in [
            "index",
            "name",
            "backend",
            "device_type",
            "driver",
            "max_storage_buffer_binding_size",
            "max_buffer_size",
            "max_compute_workgroups_per_dimension",
        ] {
            assert!(a.get(key).is_some(), "missing {key}");
        }
        assert_eq!(a["backend"], "Vulkan", "only Vulkan unless --backend all");
    }
}

#[test]
fn bench_all_quick_writes_json_and_markdown() {
    let dir = scratch_dir("cli-all");
    let json = dir.join("all.json");
    let md = dir.join("all.md");
    let (code, out, err) = run(gpurad().args([
        "bench",
        "all",
        "--quick",
        "--repeats",
        "1",
        "--json",
        json.to_str().unwrap(),
        "--markdown",
        md.to_str().unwrap(),
    ]));
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("| cornell_box.gltf | 32 |"), "{out}");
    assert_eq!(std::fs::read_to_string(&md).unwrap(), out);
    let v = read_json(&json);
    let a = &v["adapters"][0];
    assert!(a["error"].is_null(), "{a}");
    let r = &a["scenes"][0]["gpurad"];
    assert_eq!(r["triangles"], 32);
    assert!(r["incoherent_mrays_per_s"].as_f64().unwrap() > 0.0);
    let s = &a["solve"][0];
    assert_eq!(s["centroids"], 300);
    for key in [
        "total_ms",
        "transfer_mrays_per_s",
        "jacobi_iterations_per_s",
        "jacobi_gb_per_s",
        "render_mpixels_per_s",
    ] {
        assert!(s[key]["median"].as_f64().unwrap() > 0.0, "{key}: {s}");
    }
    // Peers appear only in builds with their features; where they do, every closest hit
    // of the 32-triangle box agrees but for rays through an edge.
    for p in a["scenes"][0]["peers"].as_array().unwrap() {
        let g = &p["incoherent_agreement"];
        assert!(
            g["agree"].as_u64().unwrap() + 16 >= g["rays"].as_u64().unwrap(),
            "{p}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bench_rays_writes_json_with_the_documented_keys() {
    let dir = scratch_dir("cli");
    let json = dir.join("bench.json");
    let (code, out, err) = run(gpurad().args([
        "bench",
        "rays",
        &scene("cornell_box.gltf"),
        "--rays",
        "4096",
        "--repeats",
        "1",
        "--json",
        json.to_str().unwrap(),
    ]));
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("Mrays/s"), "{out}");
    let v = read_json(&json);
    for key in [
        "adapter",
        "triangles",
        "build_ms",
        "sah_cost",
        "rays",
        "incoherent_mrays_per_s",
        "camera_mrays_per_s",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["triangles"], 32);
    assert!(v["incoherent_mrays_per_s"].as_f64().unwrap() > 0.0);
    // The box has an open front: some incoherent rays leave it, most hit.
    let hit = v["incoherent_hit_fraction"].as_f64().unwrap();
    assert!(hit > 0.5 && hit < 1.0, "hit fraction {hit}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn render_writes_a_png_of_the_asked_size_and_stats() {
    let dir = scratch_dir("render");
    let png = dir.join("cornell.png");
    let stats = dir.join("stats.json");
    let (code, _, err) = run(gpurad().args([
        &scene("cornell_box.gltf"),
        "--out",
        png.to_str().unwrap(),
        "--width",
        "64",
        "--height",
        "48",
        "--centroids",
        "300",
        "--stats",
        stats.to_str().unwrap(),
    ]));
    assert_eq!(code, 0, "{err}");
    let img = image::open(&png).expect("a PNG");
    assert_eq!((img.width(), img.height()), (64, 48));
    let v = read_json(&stats);
    for key in [
        "triangles",
        "centroids",
        "visibility_rays",
        "nonzeros",
        "iterations",
        "residual",
        "coverage_gap_pixels",
        "adapter",
        "stages",
        "shaded_samples",
    ] {
        assert!(v.get(key).is_some(), "stats lack {key}");
    }
    // One sample a pixel: it is the shaded one.
    assert_eq!(v["shaded_samples"], 1);
    // Every stage's wall and GPU time (lavapipe has timestamps inside command encoders): the
    // device's time on a stage's submissions lies within the stage's wall time, and the
    // stages that dispatch work take some.
    let stages = v["stages"].as_array().unwrap();
    assert!(stages.len() >= 8, "{stages:?}");
    for s in stages {
        let (wall, on_gpu) = (s["wall_ms"].as_f64().unwrap(), s["gpu_ms"].as_f64());
        let on_gpu = on_gpu.unwrap_or_else(|| panic!("no GPU time: {s}"));
        assert!(on_gpu >= 0.0 && on_gpu <= wall * 1.01 + 0.5, "{s}");
        let name = s["stage"].as_str().unwrap();
        if [
            "scene BVH",
            "centroids",
            "radii",
            "transfer (gather)",
            "jacobi",
            "render",
        ]
        .contains(&name)
        {
            assert!(on_gpu > 0.0, "{s}");
        }
    }
    // Not black: the light and the walls it lights are in view.
    let lit = img
        .to_rgb8()
        .pixels()
        .filter(|p| p.0.iter().any(|&c| c > 40))
        .count();
    assert!(lit > 64 * 48 / 2, "only {lit} lit pixels");
    // EXR holds linear radiance.
    let exr = dir.join("cornell.exr");
    let (code, _, err) = run(gpurad().args([
        &scene("cornell_box.gltf"),
        "--out",
        exr.to_str().unwrap(),
        "--width",
        "32",
        "--centroids",
        "200",
    ]));
    assert_eq!(code, 0, "{err}");
    let img = image::open(&exr).expect("an EXR").to_rgb32f();
    assert_eq!((img.width(), img.height()), (32, 32));
    assert!(
        img.pixels()
            .all(|p| p.0.iter().all(|c| c.is_finite() && *c >= 0.0))
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn an_environment_map_file_is_read_shown_behind_the_scene_and_named_in_the_stats() {
    // A uniform HDR map (every texel (0.25, 0.5, 1)) at strength 2 behind the sphere-disk
    // scene: the sky in the image's top corner is (0.5, 1, 2), the stats name the map, and
    // with --environment-visible off that corner is black.
    let dir = scratch_dir("environment");
    let hdr = dir.join("sky.hdr");
    image::DynamicImage::ImageRgb32F(image::Rgb32FImage::from_pixel(
        32,
        16,
        image::Rgb([0.25, 0.5, 1.0]),
    ))
    .save(&hdr)
    .unwrap();
    let render = |out: &std::path::Path, visible: &str| {
        let stats = dir.join("stats.json");
        let (code, _, err) = run(gpurad().args([
            &scene("sphere_disk.gltf"),
            "--out",
            out.to_str().unwrap(),
            "--width",
            "32",
            "--centroids",
            "300",
            "--environment",
            hdr.to_str().unwrap(),
            "--environment-strength",
            "2",
            "--environment-visible",
            visible,
            "--stats",
            stats.to_str().unwrap(),
        ]));
        assert_eq!(code, 0, "{err}");
        let v = read_json(&stats);
        let env = v["environment"].as_str().unwrap_or_default().to_string();
        assert!(env.contains("sky.hdr") && env.contains("32 x 16"), "{env}");
        image::open(out).expect("an EXR").to_rgb32f()
    };
    let shown = render(&dir.join("shown.exr"), "on");
    let corner = shown.get_pixel(0, 0).0;
    for (c, want) in corner.iter().zip([0.5f32, 1.0, 2.0]) {
        assert!((c - want).abs() < 1e-3 * want, "corner {corner:?}");
    }
    let hidden = render(&dir.join("hidden.exr"), "off");
    assert_eq!(hidden.get_pixel(0, 0).0, [0.0; 3]);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_black_environment_is_dropped_with_a_warning() {
    // `--environment 0,0,0` (or strength 0) sends no light: gpurad says so and renders as
    // without one (no environment rays), so the EXR equals the plain render bit for bit.
    let dir = scratch_dir("black_environment");
    let render = |name: &str, extra: &[&str]| {
        let out = dir.join(name);
        let stats = dir.join("stats.json");
        let mut args = vec![
            scene("sphere_disk.gltf"),
            "--out".into(),
            out.to_str().unwrap().into(),
            "--width".into(),
            "32".into(),
            "--centroids".into(),
            "300".into(),
            "--stats".into(),
            stats.to_str().unwrap().into(),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        let (code, _, err) = run(gpurad().args(&args));
        assert_eq!(code, 0, "{err}");
        let v = read_json(&stats);
        assert!(v["environment"].is_null(), "{}", v["environment"]);
        (std::fs::read(&out).unwrap(), err)
    };
    let (plain, _) = render("plain.exr", &[]);
    for extra in [
        &["--environment", "0,0,0"][..],
        &["--environment", "1,1,1", "--environment-strength", "0"][..],
    ] {
        let (black, err) = render("black.exr", extra);
        assert!(
            err.contains("sends no light") && err.contains("without an environment"),
            "{extra:?}: {err}"
        );
        assert!(
            black == plain,
            "{extra:?}: the image differs from the plain render"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn sampled_gather_lists_keep_one_entry_per_ray() {
    let dir = scratch_dir("sampled");
    let png = dir.join("cornell.png");
    let stats = dir.join("stats.json");
    let (code, _, err) = run(gpurad().args([
        &scene("cornell_box.gltf"),
        "--out",
        png.to_str().unwrap(),
        "--width",
        "32",
        "--centroids",
        "300",
        "--rays",
        "8",
        "--gather-lists",
        "sampled",
        "--stats",
        stats.to_str().unwrap(),
    ]));
    assert_eq!(code, 0, "{err}");
    assert!(png.exists());
    let v = read_json(&stats);
    assert_eq!(v["gather_lists"], "Sampled");
    let nz = v["nonzeros"].as_u64().unwrap();
    assert!(nz > 0 && nz <= 300 * 8, "{nz} entries for 2,400 rays");
    let (code, _, err) = run(gpurad().args([
        &scene("cornell_box.gltf"),
        "--out",
        png.to_str().unwrap(),
        "--gather-lists",
        "some",
    ]));
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--gather-lists"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn render_refuses_bad_input_without_leaving_a_file() {
    let dir = scratch_dir("bad");
    let out = dir.join("x.png");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![
                "/nonexistent/scene.gltf".into(),
                "--out".into(),
                out.display().to_string(),
            ],
            "/nonexistent/scene.gltf",
        ),
        (
            vec![
                scene("cornell_box.gltf"),
                "--out".into(),
                "/nonexistent-dir/x.png".into(),
            ],
            "does not exist",
        ),
        (
            vec![
                scene("cornell_box.gltf"),
                "--out".into(),
                dir.join("x.jpg").display().to_string(),
            ],
            ".png or .exr",
        ),
        (
            vec![
                scene("cornell_box.gltf"),
                "--out".into(),
                out.display().to_string(),
                "--centroids".into(),
                "0".into(),
            ],
            "--centroids",
        ),
        (
            vec![
                scene("cornell_box.gltf"),
                "--out".into(),
                out.display().to_string(),
                "--tolerance".into(),
                "0".into(),
            ],
            "--tolerance",
        ),
        (
            vec![
                scene("cornell_box.gltf"),
                "--out".into(),
                out.display().to_string(),
                "--gap-probes".into(),
                "257".into(),
            ],
            "--gap-probes",
        ),
        (
            vec![
                scene("cornell_box.gltf"),
                "--out".into(),
                out.display().to_string(),
                "--width".into(),
                "1000000".into(),
            ],
            "--width",
        ),
        (
            vec![
                scene("cornell_box.gltf"),
                "--out".into(),
                out.display().to_string(),
                "--camera".into(),
                "5".into(),
            ],
            "--camera 5",
        ),
        (
            vec![
                scene("cornell_box.gltf"),
                "--out".into(),
                scene("cornell_box.gltf"),
            ],
            ".png or .exr",
        ),
        (vec![scene("cornell_box.gltf")], "--out"),
    ];
    // The environment's values and files, each named in its message.
    let env = |more: &[&str]| {
        let mut v = vec![
            scene("cornell_box.gltf"),
            "--out".into(),
            out.display().to_string(),
        ];
        v.extend(more.iter().map(|s| s.to_string()));
        v
    };
    let cases = cases.into_iter().chain([
        (
            env(&["--environment", "/nonexistent/sky.hdr"]),
            "--environment /nonexistent/sky.hdr",
        ),
        (env(&["--environment", "1,2"]), "2 numbers"),
        (env(&["--environment", "sky.jpg"]), "must be .hdr"),
        (env(&["--environment-strength", "2"]), "--environment"),
        (
            env(&["--environment", "1", "--environment-strength", "-1"]),
            "--environment-strength",
        ),
        (
            env(&["--environment", "1", "--environment-rotation", "nan"]),
            "--environment-rotation",
        ),
        // A negative number is the flag's value, refused with the flag and its range (clap
        // took it for an unknown argument and named neither).
        (
            env(&["--radius-occlusion", "-1"]),
            "'--radius-occlusion <RADIUS_OCCLUSION>': -1 is outside [0, 100]",
        ),
        (
            env(&["--width", "-5"]),
            "'--width <WIDTH>': -5 is not in 1..=8192",
        ),
        (
            env(&["--tolerance", "-1"]),
            "'--tolerance <TOLERANCE>': -1 is outside (0, 1)",
        ),
        (
            env(&["--exposure", "-2"]),
            "'--exposure <EXPOSURE>': -2 is outside (0, 1e6]",
        ),
        (
            env(&["--shaded-samples", "0"]),
            "'--shaded-samples <N>': 0 is not in 1..=1024",
        ),
    ]);
    for (args, needle) in cases {
        let (code, _, err) = run(gpurad().args(&args));
        assert_ne!(code, 0, "{args:?} succeeded");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} left {}", out.display());
    }
    let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_warm_up_leaves_the_image_as_it_was() {
    // --warm-up solves and renders a small job first and drops it: the image is the same
    // bit for bit, and the solve's counts too.
    let dir = scratch_dir("warm_up");
    let mut outputs = Vec::new();
    for (name, warm) in [("cold", false), ("warm", true)] {
        let exr = dir.join(format!("{name}.exr"));
        let stats = dir.join(format!("{name}.json"));
        let mut args = vec![
            scene("cornell_box.gltf"),
            "--out".into(),
            exr.display().to_string(),
            "--width".into(),
            "32".into(),
            "--centroids".into(),
            "200".into(),
            "--spp".into(),
            "64".into(),
            "--shaded-samples".into(),
            "4".into(),
            "--stats".into(),
            stats.display().to_string(),
        ];
        if warm {
            args.push("--warm-up".into());
        }
        let (code, _, err) = run(gpurad().args(&args));
        assert_eq!(code, 0, "{name}: {err}");
        let v = read_json(&stats);
        outputs.push((
            std::fs::read(&exr).unwrap(),
            v["nonzeros"].clone(),
            v["iterations"].clone(),
            v["shaded_samples"].clone(),
        ));
    }
    assert!(outputs[0] == outputs[1], "the warm-up changed the run");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn camera_all_renders_every_camera_from_one_solve() {
    // The corpus's Cameras sample has a perspective and an orthographic camera (and no
    // light: the images are black, which is not what is checked here).
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/corpus/gltf/Cameras/glTF-Embedded/Cameras.gltf");
    if !src.exists() {
        eprintln!("skipped: {} is not here", src.display());
        return;
    }
    let dir = scratch_dir("cameras");
    let out = dir.join("view.png");
    let (code, _, err) = run(gpurad().args([
        src.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--camera",
        "all",
        "--centroids",
        "50",
        "--width",
        "40",
    ]));
    assert_eq!(code, 0, "{err}");
    for k in 0..2 {
        let f = dir.join(format!("view_cam{k}.png"));
        let img = image::open(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert_eq!(img.width(), 40);
    }
    assert!(
        !out.exists(),
        "with --camera all the plain name is not written"
    );
    let (code, _, err) = run(gpurad().args([
        src.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--camera",
        "sideways",
    ]));
    assert_ne!(code, 0);
    assert!(err.contains("sideways"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bench_scaling_writes_tables_plots_and_slopes() {
    let dir = scratch_dir("cli-scaling");
    let (code, out, err) = run(gpurad().args([
        "bench",
        "scaling",
        "--out",
        dir.to_str().unwrap(),
        "--elements",
        "200,400,30000000",
        "--triangles",
        "1000,4000",
        "--triangle-sweep-elements",
        "200",
        "--size",
        "32",
        "--rays",
        "4",
    ]));
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        std::fs::read_to_string(dir.join("scaling.md")).unwrap(),
        out
    );
    let v = read_json(&dir.join("scaling.json"));
    let sweeps = v["sweeps"].as_array().unwrap();
    assert_eq!(sweeps.len(), 2);
    let e = sweeps[0]["points"].as_array().unwrap();
    assert_eq!(e.len(), 3);
    for (p, n) in e.iter().zip([200, 400]) {
        assert!(p["refused"].is_null(), "{p}");
        assert_eq!(p["elements"], n);
        assert_eq!(p["x"], n);
        assert!(
            p["transfer_bytes_per_element"].as_f64().unwrap() > 0.0,
            "{p}"
        );
    }
    // Beyond the adapter: refused by the memory preflight, recorded, not fitted.
    let refused = e[2]["refused"].as_str().expect("30M elements refused");
    assert!(refused.contains("MiB"), "{refused}");
    let slopes = sweeps[0]["slopes"].as_array().unwrap();
    let gather = slopes
        .iter()
        .find(|s| s["stage"] == "transfer (gather)")
        .expect("the transfer's slope");
    assert_eq!(gather["points"], 2);
    assert!(gather["slope"].as_f64().unwrap().is_finite());
    let t = sweeps[1]["points"].as_array().unwrap();
    let tris: Vec<u64> = t.iter().map(|p| p["triangles"].as_u64().unwrap()).collect();
    assert!(tris[0] < tris[1] && tris[0] >= 1000, "{tris:?}");
    assert!(t.iter().all(|p| p["elements"] == 200));
    for f in ["scaling_elements.png", "scaling_triangles.png"] {
        let png = std::fs::read(dir.join(f)).unwrap();
        assert!(png.starts_with(b"\x89PNG"), "{f}");
    }
    assert!(dir.join("scaling_triangles.svg").exists());
    // The fill runs by default and is a stage of its own; --gap-probes 0 times the solve
    // without it.
    let stages = |p: &serde_json::Value| -> Vec<String> {
        p["stages_ms"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s[0].as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(v["gap_probes"], 16);
    assert!(
        stages(&e[0]).iter().any(|s| s == "gap fill"),
        "{:?}",
        stages(&e[0])
    );
    let (code, _, err) = run(gpurad().args([
        "bench",
        "scaling",
        "--out",
        dir.to_str().unwrap(),
        "--elements",
        "200",
        "--triangles",
        "none",
        "--size",
        "16",
        "--rays",
        "4",
        "--gap-probes",
        "0",
    ]));
    assert_eq!(code, 0, "{err}");
    let v = read_json(&dir.join("scaling.json"));
    assert_eq!(v["gap_probes"], 0);
    let p0 = &v["sweeps"][0]["points"][0];
    assert!(
        !stages(p0).iter().any(|s| s == "gap fill"),
        "{:?}",
        stages(p0)
    );
    assert!(stages(p0).iter().any(|s| s == "radii"), "{:?}", stages(p0));
    // A count out of range names the flag.
    let (code, _, err) = run(gpurad().args(["bench", "scaling", "--elements", "5"]));
    assert_ne!(code, 0);
    assert!(err.contains("--elements") && err.contains("11 to"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
