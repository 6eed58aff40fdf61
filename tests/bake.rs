//! `gpurad bake`: the GLB parses with the `gltf` crate, stays within the vertex budget, holds
//! finite in-range colours that are the documented function of the radiance, passes the
//! Khronos validator (tools/gltf-validator, when installed), and holds the right radiance:
//! the Cornell light its emission plus at most what it can reflect, the white furnace
//! E / (1 - rho) / pi = 2 inside and its bare emission 1 outside (double-sided).

mod common;

use common::cli::{gpurad, run, scene};

use gpurad::bake::{BakeDirect, BakeOptions};
use gpurad::scene::Material;
use gpurad::solve::pipeline::{Sampling, SolveOptions};
use gpurad::solve::render::DirectMode;
use std::path::{Path, PathBuf};
use std::process::Command;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gpurad-bake-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// One primitive as read back: its material's name and attributes.
struct Prim {
    material: String,
    positions: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    colors: Vec<[f32; 3]>,
    radiance: Vec<[f32; 3]>,
    indices: Vec<u32>,
}

/// Parse a baked GLB with the `gltf` crate: its primitives and `asset.extras.gpurad`.
fn read(bytes: &[u8]) -> (Vec<Prim>, serde_json::Value) {
    let g = gltf::Gltf::from_slice(bytes).expect("the bake parses as glTF");
    let blob = g.blob.as_deref().expect("a GLB binary chunk");
    let extras: serde_json::Value = g
        .document
        .as_json()
        .asset
        .extras
        .as_ref()
        .map(|r| serde_json::from_str(r.get()).unwrap())
        .expect("asset.extras");
    let mut prims = Vec::new();
    for mesh in g.meshes() {
        for p in mesh.primitives() {
            let r = p.reader(|_| Some(blob));
            let radiance = p
                .attributes()
                .find(|(s, _)| s.to_string() == "_RADIANCE")
                .map(|(_, a)| {
                    gltf::accessor::Iter::<[f32; 3]>::new(a, |_| Some(blob))
                        .expect("_RADIANCE reads")
                        .collect()
                })
                .expect("a _RADIANCE attribute");
            prims.push(Prim {
                material: p.material().name().unwrap_or_default().to_string(),
                positions: r.read_positions().expect("POSITION").collect(),
                normals: r.read_normals().expect("NORMAL").collect(),
                colors: r.read_colors(0).expect("COLOR_0").into_rgb_f32().collect(),
                radiance,
                indices: r.read_indices().expect("indices").into_u32().collect(),
            });
        }
    }
    // Every material unlit (the JSON chunk, read directly).
    let len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    let doc: serde_json::Value = serde_json::from_slice(&bytes[20..20 + len]).unwrap();
    assert!(
        doc["extensionsUsed"]
            .as_array()
            .is_some_and(|a| a.iter().any(|e| e == "KHR_materials_unlit")),
        "{doc}"
    );
    for m in doc["materials"].as_array().unwrap() {
        assert!(m["extensions"]["KHR_materials_unlit"].is_object(), "{m}");
    }
    (prims, extras["gpurad"].clone())
}

/// The invariants every bake keeps: attributes of one length, indices in range, unit
/// normals, finite colours in [0, 1] equal to filmic(exposure x radiance).
fn check_invariants(prims: &[Prim], extras: &serde_json::Value) -> u64 {
    let exposure = extras["exposure"].as_f64().expect("exposure") as f32;
    assert!(exposure.is_finite() && exposure > 0.0);
    let mut vertices = 0;
    for p in prims {
        let n = p.positions.len();
        assert!(n > 0 && p.normals.len() == n && p.colors.len() == n && p.radiance.len() == n);
        assert!(p.indices.len().is_multiple_of(3) && p.indices.iter().all(|&i| (i as usize) < n));
        for k in 0..n {
            let len = p.normals[k].iter().map(|x| x * x).sum::<f32>().sqrt();
            assert!((len - 1.0).abs() < 1e-4, "normal length {len}");
            for c in 0..3 {
                let (col, rad) = (p.colors[k][c], p.radiance[k][c]);
                assert!(
                    col.is_finite() && (0.0..=1.0).contains(&col),
                    "COLOR_0 {col}"
                );
                assert!(rad.is_finite() && rad >= 0.0, "_RADIANCE {rad}");
                let want = gpurad::output::filmic(rad * exposure);
                assert!((col - want).abs() < 1e-5, "COLOR_0 {col}, filmic {want}");
            }
        }
        vertices += n as u64;
    }
    vertices
}

/// Run the Khronos validator on `file` when tools/gltf-validator is installed (`npm ci`
/// there; .ci/run does it), strict: any error or warning fails.
fn khronos_validate(file: &Path) {
    let tool = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/gltf-validator");
    if !tool.join("node_modules/gltf-validator").is_dir() {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must run the Khronos validator: npm ci in tools/gltf-validator (.ci/run does)"
        );
        eprintln!(
            "tools/gltf-validator/node_modules is missing (npm ci there): the Khronos validator did not run"
        );
        return;
    }
    let out = Command::new("node")
        .arg(tool.join("validate.js"))
        .arg("--strict")
        .arg(file)
        .output()
        .expect("run node");
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    eprintln!("{text}");
    assert!(
        out.status.success(),
        "the Khronos validator refused {file:?}: {text}"
    );
}

#[test]
fn cornell_bake_is_valid_gltf_within_budget_and_its_light_keeps_its_emission() {
    let dir = temp_dir("cornell");
    let out = dir.join("cornell.glb");
    let args = |out: &Path, budget: &str| {
        let mut c = gpurad();
        c.args(["bake", &scene("cornell_box.gltf"), "--out"])
            .arg(out)
            .args(["--centroids", "300", "--max-vertices", budget]);
        c
    };
    let (code, _, err) = run(&mut args(&out, "3000"));
    assert_eq!(code, 0, "{err}");
    let bytes = std::fs::read(&out).unwrap();
    let (prims, extras) = read(&bytes);
    let vertices = check_invariants(&prims, &extras);
    assert!(vertices <= 3000, "{vertices} vertices");
    // Subdivided: the scene itself has 64 vertices.
    assert!(vertices > 500, "{vertices} vertices");
    assert_eq!(prims.len(), 4, "one primitive per material");
    // The light (emission 15, albedo 0.78, facing down, seeing no other emitter) shows
    // its emission plus what it reflects, at most 0.78 x the brightest other surface.
    let light = prims.iter().find(|p| p.material == "light").unwrap();
    let brightest = prims
        .iter()
        .filter(|p| p.material != "light")
        .flat_map(|p| p.radiance.iter().flatten())
        .fold(0.0f32, |a, &b| a.max(b));
    for r in light.radiance.iter().flatten() {
        assert!(
            *r >= 15.0 * 0.999 && *r <= 15.0 + 0.78 * brightest + 1e-3,
            "light radiance {r}, brightest other surface {brightest}"
        );
    }
    // The red wall is red, the green wall green.
    let mean = |name: &str| {
        let p = prims.iter().find(|p| p.material == name).unwrap();
        let n = p.radiance.len() as f32;
        [0, 1, 2].map(|c| p.radiance.iter().map(|r| r[c]).sum::<f32>() / n)
    };
    let (red, green) = (mean("red"), mean("green"));
    assert!(
        red[0] > 3.0 * red[1] && green[1] > 2.0 * green[0],
        "{red:?} {green:?}"
    );
    khronos_validate(&out);

    // The same bake again, saving its transfer: the same bytes; and from the saved
    // transfer (the render's --save-transfer / --load-transfer): the same bytes again.
    let transfer = dir.join("cornell.transfer");
    for (name, flag) in [
        ("again.glb", "--save-transfer"),
        ("loaded.glb", "--load-transfer"),
    ] {
        let file = dir.join(name);
        let mut c = if flag == "--save-transfer" {
            args(&file, "3000")
        } else {
            let mut c = gpurad();
            c.args(["bake", &scene("cornell_box.gltf"), "--out"])
                .arg(&file)
                .args(["--max-vertices", "3000"]);
            c
        };
        let (code, _, err) = run(c.arg(flag).arg(&transfer));
        assert_eq!(code, 0, "{flag}: {err}");
        assert!(
            std::fs::read(&file).unwrap() == bytes,
            "{flag}: the bakes differ"
        );
    }

    // A small budget stops the subdivision, says so, and is kept.
    let small = dir.join("small.glb");
    let (code, _, err) = run(&mut args(&small, "400"));
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("--max-vertices 400 stopped the subdivision"),
        "{err}"
    );
    let (prims, extras) = read(&std::fs::read(&small).unwrap());
    let v = check_invariants(&prims, &extras);
    assert!(v <= 400 && v > 64, "{v} vertices");
    khronos_validate(&small);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_input_is_refused_clearly_without_output() {
    let dir = temp_dir("bad");
    let out = dir.join("x.glb");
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
                dir.join("x.gltf").display().to_string(),
            ],
            ".glb",
        ),
        (
            vec![
                scene("cornell_box.gltf"),
                "--out".into(),
                dir.join("missing/x.glb").display().to_string(),
            ],
            "does not exist",
        ),
        (
            vec![
                scene("cornell_box.gltf"),
                "--out".into(),
                out.display().to_string(),
                "--max-vertices".into(),
                "50".into(),
            ],
            "--max-vertices 50",
        ),
    ];
    for (args, needle) in cases {
        let (code, _, err) = run(gpurad().arg("bake").args(&args));
        assert_eq!(code, 1, "{args:?}: {err}");
        assert!(
            err.contains(needle) && err.trim().lines().count() == 1,
            "{args:?}: {err}"
        );
    }
    // A file that is not glTF.
    let junk = dir.join("junk.gltf");
    std::fs::write(&junk, b"{ not json").unwrap();
    let (code, _, err) = run(gpurad().arg("bake").arg(&junk).arg("--out").arg(&out));
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("junk.gltf"), "{err}");
    // Nothing was written, not even a temporary file.
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .filter(|n| n != "junk.gltf")
        .collect();
    assert!(left.is_empty(), "{left:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The closed furnace box of tests/furnace.rs (albedo 0.5, emission 1).
fn furnace(double_sided: bool) -> gpurad::scene::Scene {
    let mut room = gpurad::synth::room_with_spheres(4.0, 1, 3, 3);
    for v in [&mut room.positions, &mut room.normals] {
        v.truncate(36);
    }
    room.uv_base.truncate(36);
    room.uv_emissive.truncate(36);
    room.colors.truncate(36);
    room.material_ids = vec![0; 12];
    room.materials = vec![Material {
        name: "furnace".into(),
        base_color: glam::Vec4::new(0.5, 0.5, 0.5, 1.0),
        emissive: glam::Vec3::ONE,
        double_sided,
        ..Default::default()
    }];
    room.cameras.clear();
    room
}

fn furnace_solve(centroids: u32) -> SolveOptions {
    SolveOptions {
        sampling: Sampling::Count(centroids),
        rays: 32,
        tolerance: 1e-6,
        max_iterations: 500,
        iteration: gpurad::solve::jacobi::Iteration::DEFAULT,
        seed: 1,
        width: 1,
        height: 1,
        direct: DirectMode::Basis,
        nee: 0,
        ..common::small_solve()
    }
}

/// Bake, check the invariants, and give each primitive's (material, mean, worst relative
/// distance from `want`) of the red channel.
fn furnace_bake(double_sided: bool, direct: BakeDirect, want: &[f64]) -> Vec<(String, f64, f64)> {
    let o = BakeOptions {
        max_vertices: 4000,
        direct,
        ..Default::default()
    };
    let baked = gpurad::bake::bake(
        common::gpu(),
        &furnace(double_sided),
        &furnace_solve(1000),
        &o,
        &|_| {},
    )
    .unwrap();
    let (prims, extras) = read(&baked.glb);
    let v = check_invariants(&prims, &extras);
    assert_eq!(v, baked.report.vertices);
    assert!(v <= 4000);
    assert_eq!(prims.len(), want.len());
    prims
        .iter()
        .zip(want)
        .map(|(p, &want)| {
            let vals: Vec<f64> = p.radiance.iter().map(|r| r[0] as f64).collect();
            let mean = vals.iter().sum::<f64>() / vals.len() as f64 / want;
            let worst = vals
                .iter()
                .map(|x| (x / want - 1.0).abs())
                .fold(0.0, f64::max);
            eprintln!(
                "furnace bake, double-sided {double_sided}, {direct:?}, {}: {} vertices, mean / {want} = {mean:.4}, worst {worst:.4}, {} gap vertices",
                p.material,
                vals.len(),
                baked.report.gap_vertices
            );
            (p.material.clone(), mean, worst)
        })
        .collect()
}

#[test]
fn furnace_bakes_to_two_at_every_vertex() {
    // E / (1 - rho) / pi = 2 at every vertex, both ways of baking the direct light; the
    // worst vertices sit in the box's corners (measured 0.977 x 2).
    for direct in [BakeDirect::Vertex, BakeDirect::Basis] {
        for (_, mean, worst) in furnace_bake(false, direct, &[2.0]) {
            assert!((mean - 1.0).abs() < 0.01, "mean {mean}");
            assert!(worst < 0.04, "worst {worst}");
        }
    }
}

#[test]
fn double_sided_furnace_bakes_its_outside_apart() {
    // The back faces (outside the box, where nothing is seen) show their bare emission 1;
    // the inside 2, less exactly: each face's radii also count the other face's centroids
    // (Euclidean alpha-dot), so near the edges a face has few elements of its own (measured
    // mean 0.975, worst vertex 0.76 at an edge).
    let r = furnace_bake(true, BakeDirect::Vertex, &[2.0, 1.0]);
    assert!(r[1].0.ends_with("(back)"), "{:?}", r[1].0);
    assert!(
        (r[1].1 - 1.0).abs() < 1e-3 && r[1].2 < 1e-3,
        "outside {:?}",
        r[1]
    );
    assert!((r[0].1 - 1.0).abs() < 0.03, "inside {:?}", r[0]);
}

/// The furnace box turned inside out (faces outward), without emission, under a uniform
/// sky: a convex solid sees the sky over each hemisphere and nothing else, so every
/// vertex's radiance is rho L (tests/environment.rs checks the same for the render).
#[test]
fn a_convex_solid_under_a_sky_bakes_to_rho_l_at_every_vertex() {
    let mut cube = furnace(false);
    for t in 0..12 {
        cube.positions.swap(3 * t + 1, 3 * t + 2);
        cube.normals.swap(3 * t + 1, 3 * t + 2);
    }
    for n in &mut cube.normals {
        *n = -*n;
    }
    cube.materials[0].emissive = glam::Vec3::ZERO;
    let sky = glam::Vec3::new(1.0, 2.0, 0.5);
    cube.environment = Some(std::sync::Arc::new(
        gpurad::scene::Environment::uniform(sky).unwrap(),
    ));
    for direct in [BakeDirect::Vertex, BakeDirect::Basis] {
        let o = BakeOptions {
            max_vertices: 4000,
            direct,
            ..Default::default()
        };
        let baked =
            gpurad::bake::bake(common::gpu(), &cube, &furnace_solve(600), &o, &|_| {}).unwrap();
        let (prims, extras) = read(&baked.glb);
        check_invariants(&prims, &extras);
        let want = 0.5 * sky;
        let mut worst = 0.0f64;
        for p in &prims {
            for r in &p.radiance {
                for c in 0..3 {
                    worst = worst.max((r[c] as f64 / want[c] as f64 - 1.0).abs());
                }
            }
        }
        eprintln!(
            "convex cube under a sky, {direct:?}: {} vertices, worst {worst:.2e}, {} gap vertices",
            baked.report.vertices, baked.report.gap_vertices
        );
        assert!(worst < 1e-4, "{direct:?}: worst vertex {worst} from rho L");
    }
}
