//! Loader behaviour on small glTF files written by the tests themselves (into a fresh folder
//! under the system temp dir): containers, URI rules, transforms, winding, instancing,
//! primitive modes, texture transforms and extension handling.

use base64::Engine as _;
use glam::{Mat4, Quat, Vec2, Vec3};
use gpurad::scene::{AlphaMode, LoadOptions, Scene, SceneInfo, UvSet, load};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// A fresh, empty folder for one test.
fn tmpdir(name: &str) -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let d = std::env::temp_dir().join(format!(
        "gpurad-loader-{}-{}-{name}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Builds the binary buffer, buffer views and accessors of a test file.
#[derive(Default)]
struct Builder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    fn view(&mut self, bytes: &[u8]) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        self.views
            .push(json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()}));
        self.bin.extend_from_slice(bytes);
        self.views.len() - 1
    }

    fn floats(&mut self, data: &[f32], ty: &str) -> usize {
        let n = match ty {
            "SCALAR" => 1,
            "VEC2" => 2,
            "VEC3" => 3,
            _ => 4,
        };
        let bytes: Vec<u8> = data.iter().flat_map(|f| f.to_le_bytes()).collect();
        let view = self.view(&bytes);
        let mut acc =
            json!({"bufferView": view, "componentType": 5126, "count": data.len() / n, "type": ty});
        if ty == "VEC3" {
            // POSITION accessors need bounds; giving them to every VEC3 is harmless.
            let (mut lo, mut hi) = ([f32::MAX; 3], [f32::MIN; 3]);
            for v in data.chunks(3) {
                for k in 0..3 {
                    lo[k] = lo[k].min(v[k]);
                    hi[k] = hi[k].max(v[k]);
                }
            }
            acc["min"] = json!(lo);
            acc["max"] = json!(hi);
        }
        self.accessors.push(acc);
        self.accessors.len() - 1
    }

    fn indices(&mut self, data: &[u16]) -> usize {
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        let view = self.view(&bytes);
        self.accessors.push(json!({"bufferView": view, "componentType": 5123, "count": data.len(), "type": "SCALAR"}));
        self.accessors.len() - 1
    }

    /// The glTF document: `extra` merged over the generated top-level properties.
    fn document(&self, uri: Option<&str>, extra: Value) -> Value {
        let mut buffer = json!({"byteLength": self.bin.len()});
        if let Some(u) = uri {
            buffer["uri"] = json!(u);
        }
        let mut root = json!({
            "asset": {"version": "2.0"},
            "buffers": [buffer],
            "bufferViews": self.views,
            "accessors": self.accessors,
        });
        if let (Some(r), Value::Object(e)) = (root.as_object_mut(), extra) {
            r.extend(e);
        }
        root
    }

    fn data_uri(&self) -> String {
        format!(
            "data:application/octet-stream;base64,{}",
            base64::engine::general_purpose::STANDARD.encode(&self.bin)
        )
    }
}

/// The unit right triangle in the XY plane, facing +Z, with +Z normals and UVs.
fn triangle(b: &mut Builder) -> Value {
    let pos = b.floats(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0], "VEC3");
    let nrm = b.floats(&[0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0], "VEC3");
    let uv = b.floats(&[0.0, 0.0, 1.0, 0.0, 0.0, 1.0], "VEC2");
    let idx = b.indices(&[0, 1, 2]);
    json!({"attributes": {"POSITION": pos, "NORMAL": nrm, "TEXCOORD_0": uv}, "indices": idx})
}

fn one_mesh_scene(prim: Value, node: Value) -> Value {
    json!({
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [node],
        "meshes": [{"primitives": [prim]}],
    })
}

/// Writes `name` (.gltf JSON) into `dir` and returns its path.
fn write_gltf(dir: &Path, name: &str, doc: &Value) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, serde_json::to_vec_pretty(doc).unwrap()).unwrap();
    p
}

fn glb_bytes(doc: &Value, bin: &[u8]) -> Vec<u8> {
    let mut json = serde_json::to_vec(doc).unwrap();
    while !json.len().is_multiple_of(4) {
        json.push(b' ');
    }
    let mut bin = bin.to_vec();
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let mut out = b"glTF".to_vec();
    out.extend(2u32.to_le_bytes());
    out.extend((total as u32).to_le_bytes());
    out.extend((json.len() as u32).to_le_bytes());
    out.extend(b"JSON");
    out.extend(json);
    out.extend((bin.len() as u32).to_le_bytes());
    out.extend(b"BIN\0");
    out.extend(bin);
    out
}

/// What the loader skipped (`Unsupported::what`), in its order.
fn skipped(s: &Scene) -> Vec<&str> {
    s.stats
        .unsupported
        .iter()
        .map(|u| u.what.as_str())
        .collect()
}

fn load_ok(path: &Path) -> Scene {
    load(path, &LoadOptions::default()).unwrap_or_else(|e| panic!("{e}"))
}

fn load_err(path: &Path, opts: &LoadOptions) -> String {
    match load(path, opts) {
        Ok(s) => {
            panic!(
                "{} should be refused, loaded {} triangles",
                path.display(),
                s.triangle_count()
            )
        }
        Err(gpurad::Error::Scene { message, .. }) => message,
        Err(other) => panic!("wrong error kind: {other}"),
    }
}

fn geometric_normal(s: &Scene, t: usize) -> Vec3 {
    let p = &s.positions[t * 3..t * 3 + 3];
    (p[1] - p[0]).cross(p[2] - p[0]).normalize()
}

/// A triangle file with an external buffer, returned with its folder.
fn external_triangle(name: &str, uri: &str) -> (PathBuf, PathBuf) {
    let dir = tmpdir(name);
    let mut b = Builder::default();
    let prim = triangle(&mut b);
    std::fs::write(dir.join("tri.bin"), &b.bin).unwrap();
    let doc = b.document(Some(uri), one_mesh_scene(prim, json!({"mesh": 0})));
    let path = write_gltf(&dir, "tri.gltf", &doc);
    (dir, path)
}

#[test]
fn external_bin() {
    let (_dir, path) = external_triangle("external", "tri.bin");
    let s = load_ok(&path);
    assert_eq!(s.triangle_count(), 1);
    assert_eq!(s.stats.triangles_drawn, 1);
    assert_eq!(s.positions, vec![Vec3::ZERO, Vec3::X, Vec3::Y]);
    assert_eq!(s.normals, vec![Vec3::Z; 3]);
    assert_eq!(s.uv_base, vec![Vec2::ZERO, Vec2::X, Vec2::Y]);
    // No material in the file: the glTF default material, appended once.
    assert_eq!(s.materials.len(), 1);
    assert_eq!(s.materials[0], gpurad::scene::Material::default());
    assert_eq!(s.material_ids, vec![0]);
    let info = SceneInfo::from_scene(&s);
    assert_eq!(
        (info.triangles, info.triangles_kept, info.materials),
        (1, 1, 1)
    );
}

#[test]
fn percent_encoded_uri_with_spaces() {
    let dir = tmpdir("spaces");
    let mut b = Builder::default();
    let prim = triangle(&mut b);
    std::fs::write(dir.join("my tri.bin"), &b.bin).unwrap();
    let doc = b.document(
        Some("my%20tri.bin"),
        one_mesh_scene(prim, json!({"mesh": 0})),
    );
    assert_eq!(
        load_ok(&write_gltf(&dir, "t.gltf", &doc)).triangle_count(),
        1
    );
}

#[test]
fn data_uri_buffer() {
    let dir = tmpdir("datauri");
    let mut b = Builder::default();
    let prim = triangle(&mut b);
    let doc = b.document(
        Some(&b.data_uri()),
        one_mesh_scene(prim, json!({"mesh": 0})),
    );
    let s = load_ok(&write_gltf(&dir, "t.gltf", &doc));
    assert_eq!(s.positions, vec![Vec3::ZERO, Vec3::X, Vec3::Y]);
}

#[test]
fn glb_container() {
    let dir = tmpdir("glb");
    let mut b = Builder::default();
    let prim = triangle(&mut b);
    let doc = b.document(
        None,
        one_mesh_scene(prim, json!({"mesh": 0, "translation": [0.0, 0.0, 5.0]})),
    );
    let path = dir.join("t.glb");
    std::fs::write(&path, glb_bytes(&doc, &b.bin)).unwrap();
    let s = load_ok(&path);
    assert_eq!(s.positions[1], Vec3::new(1.0, 0.0, 5.0));

    // A .glb that is not one, and a GLB whose buffer claims more than the BIN chunk holds.
    std::fs::write(dir.join("fake.glb"), b"{}").unwrap();
    assert!(load_err(&dir.join("fake.glb"), &LoadOptions::default()).contains("GLB"));
    let mut big = doc.clone();
    big["buffers"][0]["byteLength"] = json!(1_000_000);
    std::fs::write(dir.join("big.glb"), glb_bytes(&big, &b.bin)).unwrap();
    let e = load_err(&dir.join("big.glb"), &LoadOptions::default());
    assert!(e.contains("buffers[0]") && e.contains("BIN"), "{e}");
}

#[test]
fn dotdot_uri_refused() {
    let (dir, _) = external_triangle("dotdot", "tri.bin");
    let sub = dir.join("sub");
    std::fs::create_dir_all(&sub).unwrap();
    let doc: Value = serde_json::from_slice(&std::fs::read(dir.join("tri.gltf")).unwrap()).unwrap();
    let mut doc = doc;
    doc["buffers"][0]["uri"] = json!("../tri.bin");
    let path = write_gltf(&sub, "t.gltf", &doc);
    let e = load_err(&path, &LoadOptions::default());
    assert!(e.contains("buffers[0].uri") && e.contains("leaves"), "{e}");
    // Allowed when asked.
    let opts = LoadOptions {
        allow_outside_paths: true,
        ..Default::default()
    };
    assert_eq!(load(&path, &opts).unwrap().triangle_count(), 1);
}

#[test]
fn absolute_uri_refused() {
    let (dir, _) = external_triangle("absolute", "tri.bin");
    let abs = dir.join("tri.bin").to_string_lossy().replace('\\', "/");
    let (_d2, path) = external_triangle("absolute2", &abs);
    let e = load_err(&path, &LoadOptions::default());
    assert!(e.contains("absolute"), "{e}");
    let opts = LoadOptions {
        allow_outside_paths: true,
        ..Default::default()
    };
    assert_eq!(load(&path, &opts).unwrap().triangle_count(), 1);
}

#[test]
fn http_uri_refused() {
    let (_dir, path) = external_triangle("http", "http://example.com/tri.bin");
    let e = load_err(&path, &LoadOptions::default());
    assert!(e.contains("http:") && e.contains("buffers[0].uri"), "{e}");
    let opts = LoadOptions {
        allow_outside_paths: true,
        ..Default::default()
    };
    assert!(load_err(&path, &opts).contains("http:"));
}

#[test]
fn missing_files() {
    let dir = tmpdir("missing");
    let e = load_err(&dir.join("nope.gltf"), &LoadOptions::default());
    assert!(e.contains("cannot read"), "{e}");
    let (dir, path) = external_triangle("missing-bin", "tri.bin");
    std::fs::remove_file(dir.join("tri.bin")).unwrap();
    let e = load_err(&path, &LoadOptions::default());
    assert!(e.contains("buffers[0]") && e.contains("tri.bin"), "{e}");
    // Whole error line names the glTF file.
    let full = load(&path, &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(full.contains("tri.gltf") && !full.contains('\n'), "{full}");
}

#[test]
fn buffer_longer_than_its_file_refused() {
    let (_dir, path) = external_triangle("short-bin", "tri.bin");
    let mut doc: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    doc["buffers"][0]["byteLength"] = json!(1u64 << 40);
    std::fs::write(&path, serde_json::to_vec(&doc).unwrap()).unwrap();
    let e = load_err(&path, &LoadOptions::default());
    assert!(e.contains("buffers[0]") && e.contains("byteLength"), "{e}");
}

#[test]
fn trs_and_matrix_agree() {
    let t = Vec3::new(1.0, 2.0, 3.0);
    let r = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2);
    let s = Vec3::new(2.0, 3.0, 4.0);
    let m = Mat4::from_scale_rotation_translation(s, r, t);
    let dir = tmpdir("trs");
    let mut b = Builder::default();
    let prim = triangle(&mut b);
    let scenes = json!({
        "scenes": [{"nodes": [0, 1]}],
        "nodes": [
            {"mesh": 0, "translation": t.to_array(), "rotation": r.to_array(), "scale": s.to_array()},
            {"mesh": 0, "matrix": m.to_cols_array()},
        ],
        "meshes": [{"primitives": [prim]}],
    });
    let doc = b.document(Some(&b.data_uri()), scenes);
    let sc = load_ok(&write_gltf(&dir, "t.gltf", &doc));
    assert_eq!(sc.triangle_count(), 2);
    for k in 0..3 {
        assert!(sc.positions[k].abs_diff_eq(sc.positions[3 + k], 1e-5));
        assert!(
            sc.positions[k]
                .abs_diff_eq(m.transform_point3([Vec3::ZERO, Vec3::X, Vec3::Y][k]), 1e-5)
        );
    }
    // (1,0,0) scaled by 2 then rotated 90 degrees about Z lands on (0,2,0), then offset by t.
    assert!(
        sc.positions[1].abs_diff_eq(Vec3::new(1.0, 4.0, 3.0), 1e-5),
        "{}",
        sc.positions[1]
    );
}

#[test]
fn child_transforms_compose() {
    let dir = tmpdir("hierarchy");
    let mut b = Builder::default();
    let prim = triangle(&mut b);
    let scenes = json!({
        "scenes": [{"nodes": [0]}],
        "nodes": [
            {"children": [1], "translation": [10.0, 0.0, 0.0]},
            {"mesh": 0, "scale": [2.0, 2.0, 2.0]},
        ],
        "meshes": [{"primitives": [prim]}],
    });
    let doc = b.document(Some(&b.data_uri()), scenes);
    let sc = load_ok(&write_gltf(&dir, "t.gltf", &doc));
    assert_eq!(
        sc.positions,
        vec![
            Vec3::new(10.0, 0.0, 0.0),
            Vec3::new(12.0, 0.0, 0.0),
            Vec3::new(10.0, 2.0, 0.0)
        ]
    );
}

#[test]
fn negative_scale_flips_winding() {
    let dir = tmpdir("negscale");
    let mut b = Builder::default();
    let prim = triangle(&mut b);
    for scale in [[-1.0, 1.0, 1.0], [1.0, 1.0, -1.0], [-20.2, -20.2, -20.2]] {
        let doc = b.document(
            Some(&b.data_uri()),
            one_mesh_scene(prim.clone(), json!({"mesh": 0, "scale": scale})),
        );
        let s = load_ok(&write_gltf(&dir, "t.gltf", &doc));
        let g = geometric_normal(&s, 0);
        for n in &s.normals {
            assert!(
                g.dot(*n) > 0.999,
                "scale {scale:?}: geometric {g} vs shading {n}"
            );
        }
        // The mirrored +Z normal: -Z for a Z flip or full negation, +Z for an X flip.
        let want = if scale[2] < 0.0 { -Vec3::Z } else { Vec3::Z };
        assert!(g.abs_diff_eq(want, 1e-5), "scale {scale:?}: {g}");
    }
}

#[test]
fn missing_normals_become_flat_and_degenerates_drop() {
    let dir = tmpdir("flat");
    let mut b = Builder::default();
    let pos = b.floats(
        &[0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 2.0, 0.0, 0.0],
        "VEC3",
    );
    let idx = b.indices(&[0, 1, 2, 0, 2, 3]); // second triangle is collinear
    let prim = json!({"attributes": {"POSITION": pos}, "indices": idx});
    let doc = b.document(
        Some(&b.data_uri()),
        one_mesh_scene(prim, json!({"mesh": 0})),
    );
    let s = load_ok(&write_gltf(&dir, "t.gltf", &doc));
    assert_eq!(
        (
            s.stats.triangles_drawn,
            s.stats.degenerate,
            s.triangle_count() as u64
        ),
        (2, 1, 1)
    );
    assert_eq!(s.normals, vec![-Vec3::Z; 3]);
}

#[test]
fn index_out_of_range_names_accessor() {
    let dir = tmpdir("oob");
    let mut b = Builder::default();
    let pos = b.floats(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0], "VEC3");
    let idx = b.indices(&[0, 1, 7]);
    let prim = json!({"attributes": {"POSITION": pos}, "indices": idx});
    let doc = b.document(
        Some(&b.data_uri()),
        one_mesh_scene(prim, json!({"mesh": 0})),
    );
    let e = load_err(&write_gltf(&dir, "t.gltf", &doc), &LoadOptions::default());
    assert!(
        e.contains(&format!("accessors[{idx}]")) && e.contains("index 7"),
        "{e}"
    );
}

#[test]
fn non_finite_position_names_accessor() {
    let dir = tmpdir("nan");
    let mut b = Builder::default();
    let pos = b.floats(&[0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, 0.0, 1.0, 0.0], "VEC3");
    b.accessors[pos]["min"] = json!([0.0, 0.0, 0.0]);
    b.accessors[pos]["max"] = json!([1.0, 1.0, 0.0]);
    let prim = json!({"attributes": {"POSITION": pos}});
    let doc = b.document(
        Some(&b.data_uri()),
        one_mesh_scene(prim, json!({"mesh": 0})),
    );
    let e = load_err(&write_gltf(&dir, "t.gltf", &doc), &LoadOptions::default());
    assert!(
        e.contains(&format!("accessors[{pos}]")) && e.contains("not finite"),
        "{e}"
    );
}

#[test]
fn instancing_count() {
    let dir = tmpdir("instancing");
    let mut b = Builder::default();
    let prim = triangle(&mut b);
    let offsets: Vec<f32> = (0..5).flat_map(|i| [i as f32 * 10.0, 0.0, 0.0]).collect();
    let tr = b.floats(&offsets, "VEC3");
    let node = json!({"mesh": 0, "translation": [0.0, 1.0, 0.0],
        "extensions": {"EXT_mesh_gpu_instancing": {"attributes": {"TRANSLATION": tr}}}});
    let mut extra = one_mesh_scene(prim, node);
    extra["extensionsUsed"] = json!(["EXT_mesh_gpu_instancing"]);
    extra["extensionsRequired"] = json!(["EXT_mesh_gpu_instancing"]);
    let doc = b.document(Some(&b.data_uri()), extra);
    let s = load_ok(&write_gltf(&dir, "t.gltf", &doc));
    assert_eq!(s.stats.triangles_drawn, 5);
    assert_eq!(s.triangle_count(), 5);
    // Each copy is node_world * instance: the node's +1 Y plus the instance's X offset.
    for i in 0..5 {
        assert_eq!(s.positions[i * 3], Vec3::new(i as f32 * 10.0, 1.0, 0.0));
    }
    assert!(s.stats.unsupported.is_empty(), "{:?}", s.stats.unsupported);
}

#[test]
fn strips_fans_and_skipped_modes() {
    let dir = tmpdir("modes");
    let mut b = Builder::default();
    // A planar zig-zag of 5 vertices: 3 strip triangles, 3 fan triangles.
    let pos = b.floats(
        &[
            0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 2.0, 0.0,
        ],
        "VEC3",
    );
    let fan = b.floats(
        &[
            0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0, -1.0, 1.0, 0.0,
        ],
        "VEC3",
    );
    let scenes = json!({
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [
            {"attributes": {"POSITION": pos}, "mode": 5},
            {"attributes": {"POSITION": fan}, "mode": 6},
            {"attributes": {"POSITION": pos}, "mode": 1},
            {"attributes": {"POSITION": pos}, "mode": 0},
        ]}],
    });
    let doc = b.document(Some(&b.data_uri()), scenes);
    let s = load_ok(&write_gltf(&dir, "t.gltf", &doc));
    assert_eq!(s.stats.triangles_drawn, 6);
    assert_eq!(s.triangle_count(), 6);
    // Strip and fan triangles all keep the counter-clockwise (+Z facing) winding.
    for t in 0..6 {
        assert!(
            geometric_normal(&s, t).abs_diff_eq(Vec3::Z, 1e-6),
            "triangle {t}"
        );
    }
    let skipped: Vec<_> = s
        .stats
        .unsupported
        .iter()
        .filter(|u| u.what.contains("primitives of mode"))
        .collect();
    assert_eq!(skipped.len(), 1, "{:?}", s.stats.unsupported);
    assert!(
        skipped[0].what.starts_with("2 primitives") && skipped[0].what.contains("LINES"),
        "{:?}",
        skipped[0]
    );
}

fn png_data_uri(w: u32, h: u32) -> String {
    let img = image::RgbaImage::from_pixel(w, h, image::Rgba([200, 100, 50, 255]));
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    format!(
        "data:image/png;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(&png)
    )
}

#[test]
fn texture_transform_matrix_and_texcoord_override() {
    let dir = tmpdir("texxform");
    let mut b = Builder::default();
    let mut prim = triangle(&mut b);
    let uv1 = b.floats(&[0.5, 0.5, 0.75, 0.5, 0.5, 0.75], "VEC2");
    prim["attributes"]["TEXCOORD_1"] = json!(uv1);
    prim["material"] = json!(0);
    let (offset, rotation, scale) = ([0.25f32, -0.5f32], 0.3f32, [2.0f32, 0.5f32]);
    let mut extra = one_mesh_scene(prim, json!({"mesh": 0}));
    extra["extensionsUsed"] = json!(["KHR_texture_transform", "KHR_materials_emissive_strength"]);
    extra["images"] = json!([{"uri": png_data_uri(4, 2)}]);
    extra["samplers"] = json!([{"magFilter": 9728, "wrapS": 33071, "wrapT": 33648}]);
    extra["textures"] = json!([{"source": 0, "sampler": 0}]);
    extra["materials"] = json!([{
        "pbrMetallicRoughness": {
            "baseColorFactor": [0.5, 0.5, 0.5, 1.0],
            "baseColorTexture": {"index": 0, "texCoord": 0, "extensions": {"KHR_texture_transform": {
                "offset": offset, "rotation": rotation, "scale": scale, "texCoord": 1}}}
        },
        "emissiveFactor": [1.0, 0.5, 0.0],
        "emissiveTexture": {"index": 0},
        "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": 4.0}},
        "doubleSided": true
    }]);
    let doc = b.document(Some(&b.data_uri()), extra);
    let s = load_ok(&write_gltf(&dir, "t.gltf", &doc));
    let m = &s.materials[0];
    assert!(m.double_sided);
    assert_eq!(m.emissive, Vec3::new(4.0, 2.0, 0.0));
    let tr = m
        .base_color_texture
        .as_ref()
        .expect("base colour texture")
        .transform;
    let (sn, cs) = rotation.sin_cos();
    let want = [
        [cs * scale[0], sn * scale[1], offset[0]],
        [-sn * scale[0], cs * scale[1], offset[1]],
    ];
    for r in 0..2 {
        for c in 0..3 {
            assert!((tr[r][c] - want[r][c]).abs() < 1e-6, "{tr:?} vs {want:?}");
        }
    }
    // The emissive texture has no transform and reads TEXCOORD_0; base colour reads TEXCOORD_1.
    let em = m.emissive_texture.as_ref().expect("emissive texture");
    assert_eq!(em.transform, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
    assert_eq!(
        em.texture,
        m.base_color_texture.as_ref().unwrap().texture,
        "one texture, decoded once"
    );
    assert_eq!(
        s.uv_base,
        vec![
            Vec2::new(0.5, 0.5),
            Vec2::new(0.75, 0.5),
            Vec2::new(0.5, 0.75)
        ]
    );
    assert_eq!(s.uv_emissive, vec![Vec2::ZERO, Vec2::X, Vec2::Y]);
    let t = &s.textures[0];
    assert_eq!((t.width, t.height, t.rgba8.len()), (4, 2, 32));
    assert_eq!(&t.rgba8[..4], &[200, 100, 50, 255]);
    assert_eq!(
        (t.wrap_s, t.wrap_t, t.nearest),
        (
            gpurad::scene::Wrap::ClampToEdge,
            gpurad::scene::Wrap::MirroredRepeat,
            true
        )
    );
}

#[test]
fn unsupported_image_format_keeps_factor() {
    let dir = tmpdir("webp");
    let mut b = Builder::default();
    let mut prim = triangle(&mut b);
    prim["material"] = json!(0);
    let mut extra = one_mesh_scene(prim, json!({"mesh": 0}));
    let webp = base64::engine::general_purpose::STANDARD.encode(b"RIFF\x10\0\0\0WEBPVP8 \0\0\0\0");
    extra["images"] = json!([{"uri": format!("data:image/webp;base64,{webp}")}]);
    extra["textures"] = json!([{"source": 0}]);
    extra["materials"] = json!([{"pbrMetallicRoughness": {"baseColorFactor": [1.0, 0.0, 0.0, 1.0], "baseColorTexture": {"index": 0}}}]);
    let doc = b.document(Some(&b.data_uri()), extra);
    let s = load_ok(&write_gltf(&dir, "t.gltf", &doc));
    assert!(s.materials[0].base_color_texture.is_none());
    assert!(s.textures.is_empty());
    assert!(
        s.stats
            .unsupported
            .iter()
            .any(|u| u.what.contains("textures[0]")),
        "{:?}",
        s.stats.unsupported
    );
}

#[test]
fn image_size_bomb_refused() {
    // A PNG header claiming 100000 x 100000 pixels (CRC not needed: the size check comes first
    // or the decoder refuses the header; either way the file is refused, not decoded).
    let dir = tmpdir("bomb");
    let mut b = Builder::default();
    let mut prim = triangle(&mut b);
    prim["material"] = json!(0);
    let mut extra = one_mesh_scene(prim, json!({"mesh": 0}));
    let mut png = b"\x89PNG\r\n\x1a\n\0\0\0\x0dIHDR".to_vec();
    png.extend(100_000u32.to_be_bytes());
    png.extend(100_000u32.to_be_bytes());
    png.extend([8, 6, 0, 0, 0, 0, 0, 0, 0]);
    extra["images"] = json!([{"uri": format!("data:image/png;base64,{}", base64::engine::general_purpose::STANDARD.encode(&png))}]);
    extra["textures"] = json!([{"source": 0}]);
    extra["materials"] = json!([{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]);
    let doc = b.document(Some(&b.data_uri()), extra);
    let e = load_err(&write_gltf(&dir, "t.gltf", &doc), &LoadOptions::default());
    assert!(e.contains("images[0]"), "{e}");
}

#[test]
fn required_draco_refused() {
    let dir = tmpdir("draco");
    let mut b = Builder::default();
    let prim = triangle(&mut b);
    let mut extra = one_mesh_scene(prim, json!({"mesh": 0}));
    extra["extensionsUsed"] = json!(["KHR_draco_mesh_compression"]);
    extra["extensionsRequired"] = json!(["KHR_draco_mesh_compression"]);
    let doc = b.document(Some(&b.data_uri()), extra);
    let e = load_err(&write_gltf(&dir, "t.gltf", &doc), &LoadOptions::default());
    assert_eq!(
        e,
        "requires extension KHR_draco_mesh_compression, which gpurad does not implement"
    );
}

/// A document with one triangle per entry of `materials` (each drawing its own; the corners
/// carry TEXCOORD_0 to TEXCOORD_2, each a different set) and `more`'s top-level fields.
fn triangle_per_material(materials: Value, more: Value) -> Value {
    let mut b = Builder::default();
    let mut prims = Vec::new();
    for m in 0..materials.as_array().unwrap().len() {
        let mut prim = triangle(&mut b);
        let uv1 = b.floats(&[0.5, 0.5, 0.75, 0.5, 0.5, 0.75], "VEC2");
        let uv2 = b.floats(&[0.1, 0.1, 0.2, 0.1, 0.1, 0.2], "VEC2");
        prim["attributes"]["TEXCOORD_1"] = json!(uv1);
        prim["attributes"]["TEXCOORD_2"] = json!(uv2);
        prim["material"] = json!(m);
        prims.push(prim);
    }
    let mut extra = one_mesh_scene(json!(null), json!({"mesh": 0}));
    extra["meshes"] = json!([{ "primitives": prims }]);
    extra["materials"] = materials;
    for (k, v) in more.as_object().unwrap() {
        extra[k] = v.clone();
    }
    b.document(Some(&b.data_uri()), extra)
}

#[test]
fn alpha_modes_load_mask_with_its_cutoff_and_blend() {
    // MASK is drawn with cut-outs, BLEND as stochastic transparency (tests/alpha_mask.rs):
    // MASK's cutoff loads, 0.5 by default; neither is listed as unsupported. A negative
    // cutoff is refused by name.
    let dir = tmpdir("alpha");
    let doc = |materials: Value| triangle_per_material(materials, json!({}));
    let s = load_ok(&write_gltf(
        &dir,
        "t.gltf",
        &doc(json!([
            {"name": "cutout", "alphaMode": "MASK", "alphaCutoff": 0.3},
            {"name": "glass", "alphaMode": "BLEND"},
            {"name": "plain", "alphaMode": "OPAQUE"},
            {"name": "leaf", "alphaMode": "MASK"},
        ])),
    ));
    assert_eq!(s.triangle_count(), 4);
    let modes: Vec<AlphaMode> = s.materials.iter().map(|m| m.alpha_mode).collect();
    assert_eq!(
        modes,
        vec![
            AlphaMode::Mask { cutoff: 0.3 },
            AlphaMode::Blend,
            AlphaMode::Opaque,
            AlphaMode::Mask { cutoff: 0.5 }
        ]
    );
    assert!(skipped(&s).is_empty(), "{:?}", skipped(&s));
    let e = load_err(
        &write_gltf(
            &dir,
            "bad.gltf",
            &doc(json!([{"name": "odd", "alphaMode": "MASK", "alphaCutoff": -1.0}])),
        ),
        &LoadOptions::default(),
    );
    assert!(
        e.contains("materials[0] \"odd\": alphaCutoff -1 is not a finite number >= 0"),
        "{e}"
    );
}

#[test]
fn transmission_loads_its_factor_and_texture_on_a_uv_set_the_scene_keeps() {
    // KHR_materials_transmission (thin-walled, straight through: tests/alpha_mask.rs): the
    // factor, clamped to [0, 1]; the texture on the set it names, which becomes the base set
    // where no base-colour texture uses one, or else the emissive set; on a third set, the
    // factor alone with an Unsupported entry. A factor of 0 (the default) is no transmission,
    // and a non-finite one is refused by name.
    let dir = tmpdir("transmission");
    let doc = |materials: Value| {
        triangle_per_material(
            materials,
            json!({
                "extensionsUsed": ["KHR_materials_transmission"],
                "extensionsRequired": ["KHR_materials_transmission"],
                "images": [{"uri": png_data_uri(2, 2)}],
                "textures": [{"source": 0}],
            }),
        )
    };
    let ext = |v: Value| json!({"KHR_materials_transmission": v});
    let s = load_ok(&write_gltf(
        &dir,
        "t.gltf",
        &doc(json!([
            {"name": "glass", "extensions": ext(json!({"transmissionFactor": 0.8}))},
            {"name": "frosted", "extensions": ext(json!({"transmissionFactor": 1.0,
                "transmissionTexture": {"index": 0, "texCoord": 1}}))},
            {"name": "beside", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}},
             "extensions": ext(json!({"transmissionFactor": 0.5,
                "transmissionTexture": {"index": 0, "texCoord": 1}}))},
            {"name": "third", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}},
             "emissiveFactor": [1.0, 1.0, 1.0],
             "emissiveTexture": {"index": 0, "texCoord": 1},
             "extensions": ext(json!({"transmissionFactor": 0.5,
                "transmissionTexture": {"index": 0, "texCoord": 2}}))},
            {"name": "none", "extensions": ext(json!({}))},
            {"name": "over", "extensions": ext(json!({"transmissionFactor": 1.5}))},
        ])),
    ));
    let t: Vec<Option<(f32, bool, UvSet)>> = s
        .materials
        .iter()
        .map(|m| {
            m.transmission
                .as_ref()
                .map(|t| (t.factor, t.texture.is_some(), t.uv))
        })
        .collect();
    assert_eq!(
        t,
        vec![
            Some((0.8, false, UvSet::Base)),
            Some((1.0, true, UvSet::Base)),
            Some((0.5, true, UvSet::Emissive)),
            Some((0.5, false, UvSet::Base)),
            None,
            Some((1.0, false, UvSet::Base)),
        ]
    );
    // Triangle 1's base set is its TEXCOORD_1 (no base-colour texture); triangle 2's emissive
    // set is (its base-colour texture reads TEXCOORD_0).
    let uv1 = [
        Vec2::new(0.5, 0.5),
        Vec2::new(0.75, 0.5),
        Vec2::new(0.5, 0.75),
    ];
    assert_eq!(&s.uv_base[3..6], &uv1);
    assert_eq!(&s.uv_base[6..9], &[Vec2::ZERO, Vec2::X, Vec2::Y]);
    assert_eq!(&s.uv_emissive[6..9], &uv1);
    assert_eq!(
        skipped(&s),
        vec!["materials[3] \"third\": KHR_materials_transmission.transmissionTexture"]
    );
    let e = load_err(
        &write_gltf(
            &dir,
            "bad.gltf",
            &doc(json!([{"name": "odd", "extensions": ext(json!({"transmissionFactor": "x"}))}])),
        ),
        &LoadOptions::default(),
    );
    assert!(
        e.contains("materials[0] \"odd\": KHR_materials_transmission: transmissionFactor \"x\" is not a finite number"),
        "{e}"
    );
}

#[test]
fn hostile_transmission_extensions_load_or_are_refused_in_one_line() {
    // Every pairing of odd values for transmissionFactor and transmissionTexture (wrong
    // types, out of range, missing or huge indices and sets, non-finite transforms), and
    // extensions that are no object at all: the loader never panics, refuses with one
    // line naming the material, or loads a transmission the rest of gpurad can use (a
    // factor in (0, 1], a texture that exists, finite transforms).
    let dir = tmpdir("transmission_hostile");
    let factors = [
        json!(null),
        json!(true),
        json!(-1.0),
        json!(0.0),
        json!(0.5),
        json!(1.0),
        json!(7.0),
        json!(1e300),
        json!("0.5"),
        json!([0.5]),
        json!({}),
    ];
    let textures = [
        None,
        Some(json!(null)),
        Some(json!(3)),
        Some(json!({})),
        Some(json!({"index": 0})),
        Some(json!({"index": 1})),
        Some(json!({"index": -1})),
        Some(json!({"index": 0, "texCoord": 4294967295u64})),
        Some(json!({"index": 0, "texCoord": -2})),
        Some(json!({"index": 0, "texCoord": 2})),
        Some(
            json!({"index": 0, "extensions": {"KHR_texture_transform": {"scale": [1e38, 1e38], "offset": [1e38, -1e38]}}}),
        ),
        Some(json!({"index": 0, "extensions": {"KHR_texture_transform": "odd"}})),
    ];
    let mut exts: Vec<Value> = vec![json!("glass"), json!([1, 2]), json!(null), json!(0)];
    for f in &factors {
        for t in &textures {
            let mut e = json!({"transmissionFactor": f});
            if let Some(t) = t {
                e["transmissionTexture"] = t.clone();
            }
            exts.push(e);
        }
    }
    let (mut loaded, mut refused, mut with_transmission) = (0, 0, 0);
    for (k, e) in exts.iter().enumerate() {
        let doc = triangle_per_material(
            json!([{"name": "glass", "extensions": {"KHR_materials_transmission": e}}]),
            json!({
                "extensionsUsed": ["KHR_materials_transmission", "KHR_texture_transform"],
                "images": [{"uri": png_data_uri(2, 2)}],
                "textures": [{"source": 0}],
            }),
        );
        let path = write_gltf(&dir, &format!("t{k}.gltf"), &doc);
        let r = std::panic::catch_unwind(|| load(&path, &LoadOptions::default()));
        match r {
            Err(_) => panic!("the loader panicked on {e}"),
            Ok(Ok(s)) => {
                loaded += 1;
                if let Some(t) = &s.materials[0].transmission {
                    with_transmission += 1;
                    assert!(t.factor > 0.0 && t.factor <= 1.0, "{e}: {t:?}");
                    if let Some(r) = &t.texture {
                        assert!((r.texture as usize) < s.textures.len(), "{e}: {t:?}");
                        assert!(
                            r.transform.iter().flatten().all(|x| x.is_finite()),
                            "{e}: {t:?}"
                        );
                    }
                }
            }
            Ok(Err(err)) => {
                refused += 1;
                let msg = err.to_string();
                assert!(!msg.contains('\n') && msg.len() <= 500, "{e}: {msg}");
                assert!(
                    msg.contains("materials[0] \"glass\": KHR_materials_transmission: "),
                    "{e}: {msg}"
                );
            }
        }
    }
    println!(
        "{} extensions: {loaded} loaded ({with_transmission} transmitting), {refused} refused",
        exts.len()
    );
    assert!(with_transmission > 10 && refused > 10);
}

#[test]
fn unknown_optional_extension_loads() {
    let dir = tmpdir("optional");
    let mut b = Builder::default();
    let mut prim = triangle(&mut b);
    prim["extensions"] = json!({"EXT_totally_unknown": {"x": 1}});
    let mut extra = one_mesh_scene(prim, json!({"mesh": 0}));
    extra["extensionsUsed"] = json!(["EXT_totally_unknown", "KHR_materials_sheen"]);
    let doc = b.document(Some(&b.data_uri()), extra);
    let s = load_ok(&write_gltf(&dir, "t.gltf", &doc));
    assert_eq!(s.triangle_count(), 1);
    assert_eq!(
        skipped(&s),
        vec!["EXT_totally_unknown", "KHR_materials_sheen"]
    );
}

#[test]
fn scene_selection() {
    let dir = tmpdir("scenes");
    let mut b = Builder::default();
    let prim = triangle(&mut b);
    let scenes = json!({
        "scene": 1,
        "scenes": [{"nodes": [0]}, {"nodes": [1, 2]}],
        "nodes": [{"mesh": 0}, {"mesh": 0}, {"mesh": 0, "translation": [0.0, 0.0, 1.0]}],
        "meshes": [{"primitives": [prim]}],
    });
    let doc = b.document(Some(&b.data_uri()), scenes);
    let path = write_gltf(&dir, "t.gltf", &doc);
    let s = load_ok(&path);
    assert_eq!((s.stats.scene_index, s.stats.triangles_drawn), (1, 2));
    let s0 = load(
        &path,
        &LoadOptions {
            scene: Some(0),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!((s0.stats.scene_index, s0.stats.triangles_drawn), (0, 1));
    let e = load_err(
        &path,
        &LoadOptions {
            scene: Some(5),
            ..Default::default()
        },
    );
    assert!(e.contains("scene 5"), "{e}");

    // No scenes at all: an empty scene, not an error.
    let mut none = doc.clone();
    for k in ["scene", "scenes", "nodes"] {
        none.as_object_mut().unwrap().remove(k);
    }
    let s = load_ok(&write_gltf(&dir, "none.gltf", &none));
    assert_eq!(s.triangle_count(), 0);
}

#[test]
fn node_cycles_and_depth_refused() {
    let dir = tmpdir("cycles");
    let b = Builder::default();
    let cyc = b.document(None, json!({"scenes": [{"nodes": [0]}], "nodes": [{"children": [1]}, {"children": [2]}, {"children": [1]}]}));
    let e = load_err(
        &write_gltf(&dir, "cycle.gltf", &cyc),
        &LoadOptions::default(),
    );
    assert!(e.contains("nodes["), "{e}");
    let mut nodes: Vec<Value> = (1..=1100).map(|i| json!({"children": [i]})).collect();
    nodes.push(json!({}));
    let deep = b.document(None, json!({"scenes": [{"nodes": [0]}], "nodes": nodes}));
    let e = load_err(
        &write_gltf(&dir, "deep.gltf", &deep),
        &LoadOptions::default(),
    );
    assert!(e.contains("1024"), "{e}");
}

#[test]
fn lights_and_cameras() {
    let dir = tmpdir("lights");
    let b = Builder::default();
    let rot = Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2); // -Z turned to -Y
    let doc = b.document(None, json!({
        "extensionsUsed": ["KHR_lights_punctual"],
        "extensions": {"KHR_lights_punctual": {"lights": [
            {"type": "spot", "color": [1.0, 0.5, 0.25], "intensity": 40.0, "range": 10.0,
             "spot": {"innerConeAngle": 0.1, "outerConeAngle": 0.5}, "name": "lamp"},
            {"type": "directional", "intensity": 3.0}
        ]}},
        "cameras": [
            {"type": "perspective", "perspective": {"yfov": 0.8, "znear": 0.1, "aspectRatio": 1.5}},
            {"type": "orthographic", "orthographic": {"xmag": 2.0, "ymag": 1.0, "znear": 0.0, "zfar": 5.0}}
        ],
        "scenes": [{"nodes": [0, 1]}],
        "nodes": [
            {"translation": [1.0, 2.0, 3.0], "rotation": rot.to_array(),
             "extensions": {"KHR_lights_punctual": {"light": 0}}, "camera": 0},
            {"scale": [5.0, 5.0, 5.0], "camera": 1, "extensions": {"KHR_lights_punctual": {"light": 1}}}
        ]
    }));
    let s = load_ok(&write_gltf(&dir, "t.gltf", &doc));
    assert_eq!(s.lights.len(), 2);
    let l = &s.lights[0];
    assert_eq!(l.name, "lamp");
    assert_eq!(
        l.kind,
        gpurad::scene::LightKind::Spot {
            inner_cone_angle: 0.1,
            outer_cone_angle: 0.5
        }
    );
    assert_eq!(
        (l.intensity, l.range, l.color),
        (40.0, Some(10.0), Vec3::new(1.0, 0.5, 0.25))
    );
    assert!(l.position.abs_diff_eq(Vec3::new(1.0, 2.0, 3.0), 1e-6));
    assert!(l.direction.abs_diff_eq(-Vec3::Y, 1e-6), "{}", l.direction);
    assert!(s.lights[1].direction.abs_diff_eq(-Vec3::Z, 1e-6));
    assert_eq!(s.cameras.len(), 2);
    assert!(matches!(
        s.cameras[0].projection,
        gpurad::scene::Projection::Perspective {
            yfov: 0.8,
            aspect_ratio: Some(1.5),
            zfar: None,
            ..
        }
    ));
    // Scale removed: the orthographic camera's frame is the identity rotation.
    assert!(
        s.cameras[1]
            .world_from_camera
            .abs_diff_eq(Mat4::IDENTITY, 1e-6)
    );
    let info = SceneInfo::from_scene(&s);
    assert_eq!(info.light_list[0].kind, "spot");
    assert_eq!(info.camera_list[1].kind, "orthographic");
    assert!(info.to_string().contains("lamp"));
}
