//! The loader against the shared glTF corpus (../shared/corpus/gltf from the crate root):
//!
//! 1. every file in INDEX.md's "## Files" table either loads with exactly the triangle count
//!    the index gives, or is refused for the reason the index predicts (a REQUIRED extension
//!    gpurad lacks, or an asset.minVersion above 2.0), with a message naming it;
//! 2. every file of the Khronos glTF-Validator test suite loads or is refused without panicking
//!    or hanging; refusals of invalid files name the part of the file at fault; valid files
//!    load unless they require an extension gpurad lacks.
//!
//! Without the corpus the tests print a SKIPPED line and pass.

use gpurad::scene::{LoadOptions, load};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Required extensions gpurad implements (mirrors the loader's list on purpose: a change there
/// should be a deliberate change here too).
const SUPPORTED: &[&str] = &[
    "KHR_lights_punctual",
    "KHR_materials_emissive_strength",
    "KHR_texture_transform",
    "KHR_mesh_quantization",
    "EXT_mesh_gpu_instancing",
];

const PER_FILE_LIMIT: Duration = Duration::from_secs(10);

fn corpus_dir() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/corpus/gltf");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("SKIPPED: corpus not found at {}", dir.display());
        None
    }
}

/// What loading one file gave.
enum Outcome {
    Loaded {
        triangles: u64,
        lights: usize,
        cameras: usize,
    },
    Refused(String),
    Panicked(String),
    TimedOut,
}

/// Loads `path` on its own thread, inside catch_unwind, giving up after PER_FILE_LIMIT.
fn try_load(path: &Path) -> (Outcome, Duration) {
    let (tx, rx) = mpsc::channel();
    let p = path.to_path_buf();
    let start = Instant::now();
    std::thread::spawn(move || {
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            load(&p, &LoadOptions::default())
        }));
        let outcome = match r {
            Ok(Ok(scene)) => Outcome::Loaded {
                triangles: scene.stats.triangles_drawn,
                lights: scene.lights.len(),
                cameras: scene.cameras.len(),
            },
            Ok(Err(gpurad::Error::Scene { message, .. })) => Outcome::Refused(message),
            Ok(Err(other)) => Outcome::Refused(format!("(not a Scene error) {other}")),
            Err(payload) => Outcome::Panicked(
                payload
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "non-string panic".into()),
            ),
        };
        let _ = tx.send(outcome);
    });
    let outcome = match rx.recv_timeout(PER_FILE_LIMIT) {
        Ok(o) => o,
        Err(mpsc::RecvTimeoutError::Timeout) => Outcome::TimedOut,
        Err(mpsc::RecvTimeoutError::Disconnected) => Outcome::Panicked("thread died".into()),
    };
    (outcome, start.elapsed())
}

struct Row {
    file: String,
    triangles: u64,
    lights: usize,
    cameras: usize,
    features: String,
}

/// The rows of INDEX.md's "## Files" table.
fn parse_index(text: &str) -> Vec<Row> {
    let mut rows = Vec::new();
    let mut in_files = false;
    for line in text.lines() {
        if line.starts_with("## ") {
            in_files = line.trim() == "## Files";
            continue;
        }
        if !in_files || !line.starts_with("| ") {
            continue;
        }
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        // | name | file | triangles | materials | textures | lights | cameras | features | size | validator |
        if cells.len() < 11 || !cells[2].starts_with('`') {
            continue; // header or separator row
        }
        let tri_text = cells[3].split(" (").next().unwrap_or("").replace(',', "");
        let triangles = tri_text
            .parse()
            .unwrap_or_else(|_| panic!("bad triangles cell {:?}", cells[3]));
        rows.push(Row {
            file: cells[2].trim_matches('`').to_string(),
            triangles,
            lights: cells[6].parse().unwrap_or(0),
            cameras: cells[7].parse().unwrap_or(0),
            features: cells[8].to_string(),
        });
    }
    rows
}

/// The word a refusal must contain if the index says gpurad must refuse this file.
fn expected_refusal(features: &str) -> Option<String> {
    for item in features.split("; ") {
        let item = item.trim_matches('*').trim();
        if let Some((name, _)) = item.split_once(" (REQUIRED")
            && !SUPPORTED.contains(&name.trim())
        {
            return Some(name.trim().to_string());
        }
        if let Some(v) = item.strip_prefix("minVersion=") {
            let (major, minor) = v.split_once('.').unwrap_or((v, "0"));
            let newer = (
                major.parse::<u32>().unwrap_or(0),
                minor.parse::<u32>().unwrap_or(0),
            ) > (2, 0);
            if newer {
                return Some("minVersion".into());
            }
        }
    }
    None
}

#[test]
fn index_files_load_with_expected_triangle_counts() {
    let Some(dir) = corpus_dir() else { return };
    let index = std::fs::read_to_string(dir.join("INDEX.md")).expect("INDEX.md");
    let rows = parse_index(&index);
    assert!(!rows.is_empty(), "no rows parsed from INDEX.md");

    let (mut loaded, mut refused, mut failures) = (0, 0, Vec::new());
    println!("{:<72} {:>9} {:>9}  result", "file", "expected", "got");
    for row in &rows {
        let (outcome, took) = try_load(&dir.join(&row.file));
        let expect = expected_refusal(&row.features);
        let (got, verdict) = match (&outcome, &expect) {
            // Every corpus light and camera hangs off a node of the default scene, so the
            // placed counts must equal the index's lights[] / cameras[] counts.
            (
                Outcome::Loaded {
                    triangles,
                    lights,
                    cameras,
                },
                None,
            ) if *triangles == row.triangles
                && (*lights, *cameras) != (row.lights, row.cameras) =>
            {
                failures.push(format!(
                    "{}: {lights} lights / {cameras} cameras placed, index has {} / {}",
                    row.file, row.lights, row.cameras
                ));
                (triangles.to_string(), "LIGHT/CAMERA MISMATCH".into())
            }
            (Outcome::Loaded { triangles, .. }, None) if *triangles == row.triangles => {
                loaded += 1;
                (triangles.to_string(), "ok".to_string())
            }
            (Outcome::Loaded { triangles, .. }, None) => {
                failures.push(format!(
                    "{}: {triangles} triangles, index says {}",
                    row.file, row.triangles
                ));
                (triangles.to_string(), "MISMATCH".into())
            }
            (Outcome::Loaded { triangles, .. }, Some(why)) => {
                failures.push(format!("{}: loaded, but must be refused ({why})", row.file));
                (
                    triangles.to_string(),
                    format!("LOADED, must refuse ({why})"),
                )
            }
            (Outcome::Refused(msg), Some(why)) if msg.contains(why.as_str()) => {
                refused += 1;
                ("-".into(), format!("refused as expected: {msg}"))
            }
            (Outcome::Refused(msg), Some(why)) => {
                failures.push(format!("{}: refused without naming {why}: {msg}", row.file));
                ("-".into(), format!("REFUSED, not naming {why}: {msg}"))
            }
            (Outcome::Refused(msg), None) => {
                failures.push(format!(
                    "{}: refusal not explained by the index: {msg}",
                    row.file
                ));
                ("-".into(), format!("UNEXPLAINED REFUSAL: {msg}"))
            }
            (Outcome::Panicked(msg), _) => {
                failures.push(format!("{}: PANIC {msg}", row.file));
                ("-".into(), format!("PANIC: {msg}"))
            }
            (Outcome::TimedOut, _) => {
                failures.push(format!("{}: took over {PER_FILE_LIMIT:?}", row.file));
                ("-".into(), "TIMEOUT".into())
            }
        };
        println!(
            "{:<72} {:>9} {:>9}  {verdict} ({:.0} ms)",
            row.file,
            row.triangles,
            got,
            took.as_secs_f64() * 1e3
        );
    }
    println!(
        "\nINDEX.md files: {} — loaded {loaded}, refused as expected {refused}, failures {}",
        rows.len(),
        failures.len()
    );
    assert!(
        failures.is_empty(),
        "{} corpus files failed:\n{}",
        failures.len(),
        failures.join("\n")
    );

    // The Draco variants specifically must be refused by name.
    let draco: Vec<&Row> = rows
        .iter()
        .filter(|r| r.file.contains("glTF-Draco"))
        .collect();
    assert!(!draco.is_empty());
    for r in draco {
        match try_load(&dir.join(&r.file)).0 {
            Outcome::Refused(m) => {
                assert!(m.contains("KHR_draco_mesh_compression"), "{}: {m}", r.file)
            }
            _ => panic!("{} must be refused", r.file),
        }
    }
}

fn collect_models(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            collect_models(&p, out);
        } else if p.extension().is_some_and(|x| x == "gltf" || x == "glb") {
            out.push(p);
        }
    }
}

/// Does a refusal message point at a part of the file (a JSON path or a known property)?
fn names_file_part(msg: &str) -> bool {
    const TOKENS: &[&str] = &[
        "glb",
        "json",
        "asset",
        "extension",
        "buffer",
        "image",
        "uri",
        "node",
        "scene",
        "accessor",
        "mesh",
        "material",
        "texture",
        "sampler",
        "camera",
        "light",
        "skin",
        "animation",
        "primitive",
        "bytelength",
        "version",
    ];
    let lower = msg.to_ascii_lowercase();
    msg.contains('[') || TOKENS.iter().any(|t| lower.contains(t))
}

#[test]
fn validator_suite_never_panics_and_refuses_clearly() {
    let Some(dir) = corpus_dir() else { return };
    let suite = dir.join("glTF-Validator-tests");
    if !suite.is_dir() {
        eprintln!("SKIPPED: validator suite not found at {}", suite.display());
        return;
    }
    let mut files = Vec::new();
    collect_models(&suite, &mut files);
    files.sort();
    assert!(!files.is_empty());

    let mut failures = Vec::new();
    let mut accepted_invalid = Vec::new();
    let (mut valid_loaded, mut valid_refused_ext, mut invalid_refused) = (0, 0, 0);
    for path in &files {
        let rel = path
            .strip_prefix(&suite)
            .unwrap_or(path)
            .display()
            .to_string();
        let report_path = PathBuf::from(format!("{}.report.json", path.display()));
        let report: serde_json::Value = std::fs::read(&report_path)
            .ok()
            .and_then(|b| serde_json::from_slice(&b).ok())
            .unwrap_or_else(|| panic!("no readable report {}", report_path.display()));
        let errors = report["issues"]["numErrors"].as_u64().unwrap_or(0);
        let codes: Vec<String> = report["issues"]["messages"]
            .as_array()
            .map(|m| {
                let mut c: Vec<String> = m
                    .iter()
                    .filter(|x| x["severity"].as_u64() == Some(0))
                    .filter_map(|x| x["code"].as_str().map(String::from))
                    .collect();
                c.sort();
                c.dedup();
                c
            })
            .unwrap_or_default();

        let (outcome, _) = try_load(path);
        match outcome {
            Outcome::Panicked(m) => failures.push(format!("{rel}: PANIC {m}")),
            Outcome::TimedOut => failures.push(format!("{rel}: took over {PER_FILE_LIMIT:?}")),
            Outcome::Loaded { .. } if errors == 0 => valid_loaded += 1,
            Outcome::Loaded { triangles, .. } => {
                accepted_invalid.push(format!("{rel} ({triangles} tris): {}", codes.join(", ")))
            }
            Outcome::Refused(m) if errors > 0 => {
                if m.trim().is_empty() || !names_file_part(&m) {
                    failures.push(format!("{rel}: refusal does not name the file part: {m:?}"));
                } else {
                    invalid_refused += 1;
                    println!("refused  {rel}: {m}   [validator: {}]", codes.join(", "));
                }
            }
            Outcome::Refused(m) => {
                // A valid file may only be refused for a required extension it really lists,
                // for an asset.minVersion above the 2.0 gpurad implements (valid glTF that a
                // 2.0 loader must reject), or for buffer data the file does not contain.
                let raw = std::fs::read(path).unwrap_or_default();
                let lists = |key: &[u8]| raw.windows(key.len()).any(|w| w == key);
                let required_ext =
                    m.contains("which gpurad does not implement") && lists(b"extensionsRequired");
                let min_version = m.contains("asset.minVersion") && lists(b"minVersion");
                // A .gltf buffer without uri leaves its data to "other means" the application
                // provides; gpurad has none, so a scene drawing from it cannot be loaded.
                let no_data = m.contains("has no uri");
                if required_ext || min_version || no_data {
                    valid_refused_ext += 1;
                    println!("refused  {rel} (valid, but needs more than gpurad implements): {m}");
                } else {
                    failures.push(format!("{rel}: valid file refused: {m}"));
                }
            }
        }
    }

    println!(
        "\nvalid files that gpurad nonetheless accepts are fine; invalid files it accepted anyway:"
    );
    for a in &accepted_invalid {
        println!("  accepted {a}");
    }
    println!(
        "\nvalidator suite: {} files — valid loaded {valid_loaded}, valid refused (required extension, minVersion, or buffer data not in the file) {valid_refused_ext}, \
         invalid refused {invalid_refused}, invalid accepted anyway {}, failures {}",
        files.len(),
        accepted_invalid.len(),
        failures.len()
    );
    assert!(
        failures.is_empty(),
        "{} validator-suite files failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// Most validator-suite files have meshes but no scene, so the plain load never decodes their
/// (deliberately broken) accessors and images. Here every mesh of every .gltf is put into a
/// new default scene (URIs made absolute, so the copy in a temp folder finds the originals),
/// which drives the accessor, index and image code over all of that data: no panics, no hangs,
/// and refusals must still name the part of the file at fault.
#[test]
fn validator_suite_meshes_forced_into_a_scene() {
    let Some(dir) = corpus_dir() else { return };
    let suite = dir.join("glTF-Validator-tests");
    let mut files = Vec::new();
    collect_models(&suite, &mut files);
    files.retain(|p| p.extension().is_some_and(|x| x == "gltf"));
    files.sort();
    let tmp = std::env::temp_dir().join(format!("gpurad-forced-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let opts = LoadOptions {
        allow_outside_paths: true,
        ..Default::default()
    };

    let (mut tried, mut loaded, mut refused, mut failures) = (0, 0, 0, Vec::new());
    for (k, path) in files.iter().enumerate() {
        let Ok(mut doc) =
            serde_json::from_slice::<serde_json::Value>(&std::fs::read(path).unwrap())
        else {
            continue;
        };
        let Some(meshes) = doc.get("meshes").and_then(|m| m.as_array()).map(Vec::len) else {
            continue;
        };
        let Some(root) = doc.as_object_mut() else {
            continue;
        };
        if meshes == 0 {
            continue;
        }
        // New parentless nodes, one per mesh, in a new scene made the default.
        let nodes = root.entry("nodes").or_insert_with(|| serde_json::json!([]));
        let Some(nodes) = nodes.as_array_mut() else {
            continue;
        };
        let first = nodes.len();
        nodes.extend((0..meshes).map(|m| serde_json::json!({"mesh": m})));
        let scenes = root
            .entry("scenes")
            .or_insert_with(|| serde_json::json!([]));
        let Some(scenes) = scenes.as_array_mut() else {
            continue;
        };
        scenes.push(serde_json::json!({"nodes": (first..first + meshes).collect::<Vec<_>>()}));
        let scene_index = scenes.len() - 1;
        root.insert("scene".into(), serde_json::json!(scene_index));
        let folder = path.parent().unwrap();
        for key in ["buffers", "images"] {
            for item in root
                .get_mut(key)
                .and_then(|v| v.as_array_mut())
                .into_iter()
                .flatten()
            {
                if let Some(uri) = item.get("uri").and_then(|u| u.as_str())
                    && !uri.contains(':')
                {
                    let abs = format!("{}/{uri}", folder.display());
                    item["uri"] = serde_json::json!(abs);
                }
            }
        }
        let copy = tmp.join(format!("{k}.gltf"));
        std::fs::write(&copy, serde_json::to_vec(&doc).unwrap()).unwrap();
        tried += 1;
        let rel = path
            .strip_prefix(&suite)
            .unwrap_or(path)
            .display()
            .to_string();
        let (tx, rx) = mpsc::channel();
        let (c, o) = (copy.clone(), opts.clone());
        std::thread::spawn(move || {
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| load(&c, &o)));
            let _ = tx.send(r.map_err(|_| ()));
        });
        match rx.recv_timeout(PER_FILE_LIMIT) {
            Ok(Ok(Ok(_))) => loaded += 1,
            Ok(Ok(Err(gpurad::Error::Scene { message, .. }))) => {
                if names_file_part(&message) {
                    refused += 1;
                    println!("forced   {rel}: {message}");
                } else {
                    failures.push(format!(
                        "{rel}: refusal does not name the file part: {message:?}"
                    ));
                }
            }
            Ok(Ok(Err(other))) => failures.push(format!("{rel}: wrong error kind {other}")),
            Ok(Err(())) | Err(mpsc::RecvTimeoutError::Disconnected) => {
                failures.push(format!("{rel}: PANIC"))
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {
                failures.push(format!("{rel}: took over {PER_FILE_LIMIT:?}"))
            }
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
    println!(
        "\nforced scenes: {tried} files with meshes — loaded {loaded}, refused {refused}, failures {}",
        failures.len()
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Deterministic byte-level corruption of small GLB files from the corpus (truncations, random
/// bytes, inflated numbers in the JSON): whatever comes out, the loader must not panic.
#[test]
fn corrupted_glb_files_never_panic() {
    let Some(dir) = corpus_dir() else { return };
    let sources = [
        "Box/glTF-Binary/Box.glb",
        "BoxInterleaved/glTF-Binary/BoxInterleaved.glb",
        "BoxTextured/glTF-Binary/BoxTextured.glb",
        "SimpleInstancing/glTF-Binary/SimpleInstancing.glb",
        "Bevy_CornellBox/CornellBox.glb",
    ];
    let tmp = std::env::temp_dir().join(format!("gpurad-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    // xorshift64*: reproducible without a dependency.
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        state.wrapping_mul(0x2545_F491_4F6C_DD1D)
    };
    let (mut cases, mut ok, mut failures) = (0, 0, Vec::new());
    for src in sources {
        let Ok(original) = std::fs::read(dir.join(src)) else {
            continue;
        };
        let digits: Vec<usize> = original
            .iter()
            .enumerate()
            .take(original.len().min(4096))
            .filter(|(_, b)| b.is_ascii_digit())
            .map(|(i, _)| i)
            .collect();
        for case in 0..150 {
            let mut bytes = original.clone();
            match case % 3 {
                0 => bytes.truncate((next() as usize) % bytes.len().max(1)),
                1 => {
                    for _ in 0..1 + next() % 4 {
                        let i = (next() as usize) % bytes.len().max(1);
                        bytes[i] = next() as u8;
                    }
                }
                _ if !digits.is_empty() => {
                    let i = digits[(next() as usize) % digits.len()];
                    bytes[i] = b'9';
                }
                _ => {}
            }
            let path = tmp.join(format!("case{cases}.glb"));
            std::fs::write(&path, &bytes).unwrap();
            cases += 1;
            let (outcome, _) = try_load(&path);
            match outcome {
                Outcome::Loaded { .. } => ok += 1,
                Outcome::Refused(m) if !m.is_empty() => {}
                Outcome::Refused(_) => failures.push(format!("{src} case {case}: empty message")),
                Outcome::Panicked(m) => failures.push(format!("{src} case {case}: PANIC {m}")),
                Outcome::TimedOut => failures.push(format!("{src} case {case}: timeout")),
            }
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
    println!(
        "corrupted GLBs: {cases} cases, {ok} still loaded, {} failures",
        failures.len()
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Across the whole corpus, each kept triangle's counter-clockwise geometric normal must
/// agree with its shading normals: this is what the winding flip under mirroring transforms
/// (NegativeScaleTest, Bevy_IrradianceVolumeExample) and the strip/fan conversion guarantee.
#[test]
fn winding_agrees_with_shading_normals() {
    let Some(dir) = corpus_dir() else { return };
    let rows = parse_index(&std::fs::read_to_string(dir.join("INDEX.md")).expect("INDEX.md"));
    let mut bad = Vec::new();
    for r in rows {
        let Ok(s) = load(&dir.join(&r.file), &LoadOptions::default()) else {
            continue;
        };
        let n = s.triangle_count();
        let agree = (0..n)
            .filter(|&t| {
                let p = &s.positions[t * 3..t * 3 + 3];
                let g = (p[1] - p[0]).cross(p[2] - p[0]);
                let sh = s.normals[t * 3] + s.normals[t * 3 + 1] + s.normals[t * 3 + 2];
                g.dot(sh) > 0.0
            })
            .count();
        // Kept triangles + dropped degenerate ones = triangles drawn, always.
        if n as u64 + s.stats.degenerate != s.stats.triangles_drawn {
            bad.push(format!(
                "{}: {n} kept + {} degenerate != {} drawn",
                r.file, s.stats.degenerate, s.stats.triangles_drawn
            ));
        }
        if n > 0 && (agree as f64) < 0.999 * n as f64 {
            bad.push(format!(
                "{}: only {agree} of {n} triangles agree with their normals",
                r.file
            ));
        }
        if s.normals.len() != s.positions.len()
            || s.uv_base.len() != s.positions.len()
            || s.colors.len() != s.positions.len()
            || s.material_ids.len() != n
        {
            bad.push(format!("{}: per-corner arrays differ in length", r.file));
        }
        if s.material_ids
            .iter()
            .any(|&m| m as usize >= s.materials.len())
        {
            bad.push(format!("{}: material id out of range", r.file));
        }
    }
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

/// The KHR_mesh_quantization Duck (integer positions and UVs, dequantized by the node matrix
/// and KHR_texture_transform) must match the float Duck.
#[test]
fn quantized_duck_matches_float_duck() {
    let Some(dir) = corpus_dir() else { return };
    let plain = load(&dir.join("Duck/glTF/Duck.gltf"), &LoadOptions::default()).expect("Duck");
    let quant = load(
        &dir.join("Duck/glTF-Quantized/Duck.gltf"),
        &LoadOptions::default(),
    )
    .expect("quantized Duck");
    let ((a0, a1), (b0, b1)) = (plain.bounds(), quant.bounds());
    let extent = (a1 - a0).max_element();
    assert!(
        a0.abs_diff_eq(b0, 0.005 * extent) && a1.abs_diff_eq(b1, 0.005 * extent),
        "{a0} {a1} vs {b0} {b1}"
    );
    // UV ranges agree once the texture transform is applied.
    let uv_bounds = |s: &gpurad::scene::Scene| {
        let m = s.materials[0]
            .base_color_texture
            .as_ref()
            .expect("duck texture")
            .transform;
        s.uv_base.iter().fold(
            (glam::Vec2::INFINITY, glam::Vec2::NEG_INFINITY),
            |(lo, hi), uv| {
                let t = glam::Vec2::new(
                    m[0][0] * uv.x + m[0][1] * uv.y + m[0][2],
                    m[1][0] * uv.x + m[1][1] * uv.y + m[1][2],
                );
                (lo.min(t), hi.max(t))
            },
        )
    };
    let ((p0, p1), (q0, q1)) = (uv_bounds(&plain), uv_bounds(&quant));
    assert!(
        p0.abs_diff_eq(q0, 0.01) && p1.abs_diff_eq(q1, 0.01),
        "{p0} {p1} vs {q0} {q1}"
    );
    assert_eq!(plain.triangle_count(), quant.triangle_count());
}

/// Eyeball check of the human summary on a few scenes with lights, cameras and emitters.
#[test]
fn scene_info_summaries() {
    let Some(dir) = corpus_dir() else { return };
    for (file, lights, cameras) in [
        ("LightsPunctualLamp/glTF/LightsPunctualLamp.gltf", 5, 0),
        ("Cameras/glTF/Cameras.gltf", 0, 2),
        ("Bevy_CornellBox/CornellBox.glb", 0, 0),
    ] {
        let s = load(&dir.join(file), &LoadOptions::default()).expect(file);
        let info = gpurad::scene::SceneInfo::from_scene(&s);
        println!("{info}\n");
        assert_eq!((info.lights, info.cameras), (lights, cameras), "{file}");
        assert_eq!(
            info.triangles_kept + info.degenerate,
            info.triangles,
            "{file}"
        );
        assert!(serde_json::to_string(&info).is_ok());
    }
    // The Bevy Cornell box ceiling light: emissive factor x KHR_materials_emissive_strength 100.
    let s = load(
        &dir.join("Bevy_CornellBox/CornellBox.glb"),
        &LoadOptions::default(),
    )
    .unwrap();
    assert!(
        s.materials.iter().any(|m| m.emissive.max_element() >= 50.0),
        "{:?}",
        s.materials
    );
    let cams = load(
        &dir.join("Cameras/glTF/Cameras.gltf"),
        &LoadOptions::default(),
    )
    .unwrap();
    let kinds: Vec<bool> = cams
        .cameras
        .iter()
        .map(|c| matches!(c.projection, gpurad::scene::Projection::Perspective { .. }))
        .collect();
    assert!(kinds.contains(&true) && kinds.contains(&false));
}
