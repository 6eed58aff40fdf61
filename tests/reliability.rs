//! Reliability of whole runs (issue: reliability and hostile input): the same answer twice,
//! two processes on one adapter, and output that survives a kill at any moment.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

fn gpurad() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_gpurad"));
    c.arg("-q");
    c
}

fn scene(name: &str) -> String {
    format!("{}/scenes/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gpurad-reliability-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small render of the textured room (point and spot light, textures) to `out`.
fn render_args(out: &Path) -> Vec<String> {
    [
        scene("textured_room.gltf"),
        "--out".into(),
        out.display().to_string(),
        "--centroids".into(),
        "300".into(),
        "--width".into(),
        "48".into(),
        "--height".into(),
        "36".into(),
    ]
    .into()
}

#[test]
fn the_same_run_twice_gives_a_bit_identical_exr() {
    // Every stage is deterministic: seeded sampling, integer atomics only, a BVH build and
    // iteration that do not depend on thread timing.
    // The sampled gather lists too: the pick is drawn from each ray's own random stream.
    let d = scratch("twice");
    for extra in [&[][..], &["--gather-lists", "sampled"][..]] {
        let (a, b) = (d.join("a.exr"), d.join("b.exr"));
        for out in [&a, &b] {
            let st = gpurad()
                .args(render_args(out))
                .args(extra)
                .status()
                .unwrap();
            assert!(st.success());
        }
        let (x, y) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        assert!(x.len() > 1000);
        assert!(x == y, "two runs of the same input differ ({extra:?})");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn two_processes_on_one_adapter_both_succeed() {
    let d = scratch("two");
    let (a, b) = (d.join("a.exr"), d.join("b.exr"));
    let spawn = |out: &Path| {
        gpurad()
            .args(render_args(out))
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (pa, pb) = (spawn(&a), spawn(&b));
    let (oa, ob) = (
        pa.wait_with_output().unwrap(),
        pb.wait_with_output().unwrap(),
    );
    assert!(
        oa.status.success(),
        "{}",
        String::from_utf8_lossy(&oa.stderr)
    );
    assert!(
        ob.status.success(),
        "{}",
        String::from_utf8_lossy(&ob.stderr)
    );
    assert!(std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_run_killed_at_any_moment_leaves_the_old_output_or_a_complete_new_one() {
    // The output already exists; runs are killed after growing delays, through the solve
    // and the write. After each, the file must be the old one or a complete PNG of the
    // asked size: never missing, never partial.
    let d = scratch("kill");
    let out = d.join("out.png");
    let old = b"not an image: the previous output".to_vec();
    // How long a whole run takes here, to spread the kills over it.
    std::fs::write(&out, &old).unwrap();
    let t = Instant::now();
    assert!(gpurad().args(render_args(&out)).status().unwrap().success());
    let full = t.elapsed();
    let new = std::fs::read(&out).unwrap();
    assert!(image::load_from_memory(&new).is_ok());
    let (mut kept_old, mut replaced) = (0, 0);
    for k in 0..7u32 {
        std::fs::write(&out, &old).unwrap();
        let mut child = gpurad()
            .args(render_args(&out))
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(full.mul_f64(k as f64 / 6.0));
        let _ = child.kill();
        let _ = child.wait();
        let now = std::fs::read(&out).expect("the output must still exist");
        if now == old {
            kept_old += 1;
        } else {
            let img = image::load_from_memory(&now).expect("a complete image");
            assert_eq!((img.width(), img.height()), (48, 36));
            replaced += 1;
        }
    }
    eprintln!(
        "killed runs: {kept_old} left the old file, {replaced} a complete new one (a run takes {full:?})"
    );
    assert!(kept_old > 0, "some kills must land before the write");
    let _ = std::fs::remove_dir_all(&d);
}

/// Linear radiance of an EXR gpurad wrote.
fn read_exr(path: &Path) -> Vec<f32> {
    image::open(path).unwrap().to_rgb32f().into_raw()
}

/// The same render on every other adapter wgpu offers (`--backend all`: here llvmpipe
/// through GL beside lavapipe through Vulkan, two shader compilers of the same rasterizer;
/// on a GPU machine, the GPU beside lavapipe) against the Vulkan default. Differences come
/// from floating-point rounding (each compiler contracts and orders operations its own way),
/// which moves the odd gather ray across a support's edge and so the solve a little: the
/// stated tolerance (RELIABILITY.md "Across adapters") is 5e-5 of the peak at any pixel and
/// 5e-6 of it in RMS, 4x and 6x what llvmpipe's two paths differ by, and tight enough to
/// catch the radii that GL once got wrong (1.1e-4 and 6.3e-6 then). Skipped, with a line
/// that says so, where there is no other adapter.
#[test]
fn another_adapter_gives_the_same_image_within_the_tolerance() {
    let listed = Command::new(env!("CARGO_BIN_EXE_gpurad"))
        .args(["adapters", "--backend", "all", "--json"])
        .output()
        .unwrap();
    assert!(listed.status.success());
    let adapters: Vec<serde_json::Value> = serde_json::from_slice(&listed.stdout).unwrap();
    let others: Vec<(u64, String)> = adapters
        .iter()
        .filter(|a| a["backend"] != "Vulkan")
        .map(|a| {
            let name = format!(
                "{} ({})",
                a["name"].as_str().unwrap(),
                a["backend"].as_str().unwrap()
            );
            (a["index"].as_u64().unwrap(), name)
        })
        .collect();
    if others.is_empty() {
        eprintln!("SKIPPED: no adapter beside the Vulkan ones (`gpurad adapters --backend all`)");
        return;
    }
    let d = scratch("adapters");
    for scene_name in ["cornell_box.gltf", "textured_room.gltf"] {
        let args = |out: &Path| -> Vec<String> {
            [
                scene(scene_name),
                "--out".into(),
                out.display().to_string(),
                "--centroids".into(),
                "500".into(),
                "--width".into(),
                "64".into(),
                "--height".into(),
                "64".into(),
                "--spp".into(),
                "4".into(),
            ]
            .into()
        };
        let reference = d.join("vulkan.exr");
        assert!(gpurad().args(args(&reference)).status().unwrap().success());
        let want = read_exr(&reference);
        let peak = want.iter().fold(0.0f32, |a, &b| a.max(b)) as f64;
        assert!(peak > 0.0);
        for (index, name) in &others {
            let out = d.join(format!("adapter{index}.exr"));
            let run = gpurad()
                .args(args(&out))
                .args(["--backend", "all", "--adapter", &index.to_string()])
                .output()
                .unwrap();
            assert!(
                run.status.success(),
                "{scene_name} on {name}: {}",
                String::from_utf8_lossy(&run.stderr)
            );
            let got = read_exr(&out);
            assert_eq!(got.len(), want.len());
            let diffs: Vec<f64> = want
                .iter()
                .zip(&got)
                .map(|(a, b)| (*a as f64 - *b as f64).abs())
                .collect();
            let max = diffs.iter().fold(0.0f64, |a, &b| a.max(b)) / peak;
            let rms = (diffs.iter().map(|d| d * d).sum::<f64>() / diffs.len() as f64).sqrt() / peak;
            eprintln!(
                "{scene_name} on {name} against Vulkan: largest difference {max:.2e} of the peak, \
                 RMS {rms:.2e}"
            );
            assert!(
                max <= 5e-5 && rms <= 5e-6,
                "{scene_name} on {name}: {max:.2e}, {rms:.2e}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&d);
}
