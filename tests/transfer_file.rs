//! Saved transfers (src/solve/transfer_file.rs): a loaded transfer gives the solve it was
//! saved from, relights a scene whose emission differs, and every damaged file or other
//! scene is refused with what is wrong.

mod common;

use common::{gpu, lambda, max_rel_diff};
use gpurad::scene::Scene;
use gpurad::solve::bases::Basis;
use gpurad::solve::pipeline::{Sampling, SolveOptions, Solver, TransferKind};
use gpurad::solve::transfer::GatherLists;
use gpurad::solve::transfer_file::{self, TransferKey};
use std::path::{Path, PathBuf};

const TOLERANCE: f32 = 1e-6;

fn options(transfer: TransferKind, basis: Basis) -> SolveOptions {
    SolveOptions {
        sampling: Sampling::Count(400),
        transfer: Some(transfer),
        basis,
        tolerance: TOLERANCE,
        max_iterations: 2000,
        iteration: gpurad::solve::jacobi::Iteration::DEFAULT,
        seed: 7,
        ..common::small_solve()
    }
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gpurad-transfer-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Save a solve of the Cornell box, load it for the box with its light at a third of its
/// strength, and compare with a full solve of that box.
fn round_trip(transfer: TransferKind, basis: Basis) {
    round_trip_with(options(transfer, basis));
}

fn round_trip_with(o: SolveOptions) {
    let (transfer, basis) = (o.transfer.unwrap(), o.basis);
    let g = gpu();
    let solver = Solver::new(g).unwrap();
    let scene = common::scene_file("cornell_box.gltf");
    let solved = solver.solve(g, &scene, &o, &|_| {}).unwrap();
    let d = dir(&format!("{transfer:?}-{basis:?}-{:?}", o.gather_lists));
    let file = d.join("box.gprt");
    let key = TransferKey::of(&o, transfer);
    let bytes = transfer_file::save(g, &file, &solved, &scene, &key).unwrap();
    assert_eq!(bytes, std::fs::metadata(&file).unwrap().len());
    let loaded = transfer_file::read(&file).unwrap();
    assert_eq!(loaded.key, key);
    // The same scene: the same solution.
    let again = solver
        .solve_loaded(g, &scene, &loaded, &o, &|_| {})
        .unwrap();
    let same = max_rel_diff(&lambda(&again), &lambda(&solved));
    assert!(
        same <= 1e-6,
        "{transfer:?} {basis:?}: a loaded transfer solves to {same:.2e} of the peak from the saved one"
    );
    // Other emission: the solution of a full solve of that scene.
    let mut dim = scene.clone();
    for m in &mut dim.materials {
        m.emissive /= 3.0;
    }
    let relit = solver.solve_loaded(g, &dim, &loaded, &o, &|_| {}).unwrap();
    let full = solver.solve(g, &dim, &o, &|_| {}).unwrap();
    let diff = max_rel_diff(&lambda(&relit), &lambda(&full));
    // Both within 4 x tolerance of the fixed point (albedo at most 0.8): src/../relight.rs.
    assert!(
        diff <= 10.0 * TOLERANCE as f64,
        "{transfer:?} {basis:?}: loaded-and-relit differs from a full solve by {diff:.2e}"
    );
    let moved = max_rel_diff(&lambda(&relit), &lambda(&solved));
    assert!(
        moved > 0.5,
        "the dimmer light barely changed lambda: {moved:.2e}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn pairwise_transfer_round_trips() {
    round_trip(TransferKind::Pairwise, Basis::Lehtinen);
}

#[test]
fn gather_transfer_round_trips() {
    round_trip(TransferKind::Gather, Basis::Lehtinen);
}

#[test]
fn shepard_gather_transfer_round_trips() {
    // phi_S's dense rows (n entries each, src/solve/transfer.rs `dense_main`).
    round_trip(TransferKind::Gather, Basis::Shepard);
}

#[test]
fn shepard_rows_of_receivers_whose_rays_all_miss_load() {
    // On the open sphere-disk scene most of the disk's rays go to the sky: a dense row
    // holds n entries where its rays' lists hold none, which the file check allows for
    // phi_S (it refused such files as corrupted when the rows first became dense).
    let g = gpu();
    let scene = common::scene_file("sphere_disk.gltf");
    let o = options(TransferKind::Gather, Basis::Shepard);
    let solved = Solver::new(g)
        .unwrap()
        .solve(g, &scene, &o, &|_| {})
        .unwrap();
    let file = dir("shepard-misses").join("sd.gprt");
    transfer_file::save(
        g,
        &file,
        &solved,
        &scene,
        &TransferKey::of(&o, TransferKind::Gather),
    )
    .unwrap();
    let loaded = transfer_file::read(&file).unwrap();
    let again = Solver::new(g)
        .unwrap()
        .solve_loaded(g, &scene, &loaded, &o, &|_| {})
        .unwrap();
    let same = max_rel_diff(&lambda(&again), &lambda(&solved));
    assert!(same <= 1e-6, "{same:.2e}");
    // Under a 2 MiB binding: chunks of the file's n-entry rows, where sizing them as lists
    // of M x n per row refused the file.
    let small = g.with_binding_limit(2 << 20);
    let again = Solver::new(&small)
        .unwrap()
        .solve_loaded(&small, &scene, &loaded, &o, &|_| {})
        .unwrap();
    let same = max_rel_diff(&lambda(&again), &lambda(&solved));
    assert!(same <= 1e-6, "under a small binding: {same:.2e}");
}

#[test]
fn gather_transfer_with_sampled_lists_round_trips() {
    // One entry per ray: the file keeps them, and says so (a load asking for full lists
    // is refused with the difference).
    let o = SolveOptions {
        gather_lists: GatherLists::Sampled,
        ..options(TransferKind::Gather, Basis::Lehtinen)
    };
    round_trip_with(o.clone());
    let g = gpu();
    let scene = common::scene_file("cornell_box.gltf");
    let solved = Solver::new(g)
        .unwrap()
        .solve(g, &scene, &o, &|_| {})
        .unwrap();
    let d = dir("sampled-key");
    let file = d.join("box.gprt");
    let key = TransferKey::of(&o, TransferKind::Gather);
    transfer_file::save(g, &file, &solved, &scene, &key).unwrap();
    let loaded = transfer_file::read(&file).unwrap();
    // Each element option that differs is refused by name.
    let refused = |asked: TransferKey, says: &str| {
        let m = loaded.check_key(&asked).unwrap_err().to_string();
        assert!(m.contains(says), "{m}");
    };
    refused(
        TransferKey {
            lists: GatherLists::Full,
            ..key.clone()
        },
        "--gather-lists sampled in the file, --gather-lists full asked",
    );
    // The gap fill's probes are part of the elements too: radii grown over 16 probes per
    // element are not the nominal ones asked for.
    assert_eq!(key.gap_probes, gpurad::solve::coverage::DEFAULT_PROBES);
    refused(
        TransferKey {
            gap_probes: 0,
            ..key.clone()
        },
        "--gap-probes 16 in the file, --gap-probes 0 asked",
    );
    // So is the occlusion bound on the radii.
    assert_eq!(
        key.radius_occlusion,
        gpurad::solve::occlusion::DEFAULT_REACH
    );
    refused(
        TransferKey {
            radius_occlusion: 0.0,
            ..key.clone()
        },
        "--radius-occlusion 2 in the file, --radius-occlusion 0 asked",
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn gaussian_transfer_round_trips_with_its_integrals() {
    round_trip(TransferKind::Pairwise, Basis::Gaussian);
}

fn saved(name: &str, transfer: TransferKind) -> (PathBuf, PathBuf, Scene) {
    let g = gpu();
    let solver = Solver::new(g).unwrap();
    let o = options(transfer, Basis::Lehtinen);
    let scene = common::scene_file("cornell_box.gltf");
    let solved = solver.solve(g, &scene, &o, &|_| {}).unwrap();
    let d = dir(name);
    let file = d.join("box.gprt");
    transfer_file::save(g, &file, &solved, &scene, &TransferKey::of(&o, transfer)).unwrap();
    (d, file, scene)
}

fn refusal(path: &Path) -> String {
    match transfer_file::read(path) {
        Ok(_) => panic!("{} was read", path.display()),
        Err(e) => {
            let m = e.to_string();
            assert!(
                m.starts_with(&path.display().to_string()) && !m.contains('\n'),
                "the message names the file on one line: {m}"
            );
            m
        }
    }
}

#[test]
fn damaged_files_are_refused_with_what_is_wrong() {
    for transfer in [TransferKind::Pairwise, TransferKind::Gather] {
        let (d, file, _) = saved(&format!("damaged-{transfer:?}"), transfer);
        let good = std::fs::read(&file).unwrap();
        let bad = d.join("bad.gprt");
        // Truncated anywhere: at each of 40 cuts, including inside the first 16 bytes.
        for k in 0..40u64 {
            let cut = (good.len() as u64 * k / 40) as usize;
            std::fs::write(&bad, &good[..cut]).unwrap();
            let m = refusal(&bad);
            assert!(
                m.contains("truncated") || (cut >= 8 && m.contains("corrupted")),
                "cut at {cut}: {m}"
            );
        }
        // One byte changed anywhere: 64 seeded positions.
        let mut rng = common::Rng(11);
        for _ in 0..64 {
            let mut b = good.clone();
            let at = (rng.next_u64() % b.len() as u64) as usize;
            b[at] ^= 1 << (rng.next_u64() % 8);
            std::fs::write(&bad, &b).unwrap();
            let m = refusal(&bad);
            assert!(
                m.contains("corrupted")
                    || m.contains("magic")
                    || m.contains("version")
                    || m.contains("truncated"),
                "byte {at}: {m}"
            );
        }
        // A longer file, another version, a huge header length, not a transfer at all.
        let mut longer = good.clone();
        longer.extend([0u8; 8]);
        std::fs::write(&bad, &longer).unwrap();
        assert!(refusal(&bad).contains("corrupted"));
        let mut other = good.clone();
        let version = transfer_file::VERSION + 1;
        other[8..12].copy_from_slice(&version.to_le_bytes());
        std::fs::write(&bad, &other).unwrap();
        assert!(refusal(&bad).contains(&format!("version {version}")));
        let mut huge = good.clone();
        huge[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        std::fs::write(&bad, &huge).unwrap();
        assert!(refusal(&bad).contains("header of"));
        std::fs::write(&bad, b"glTF and some more bytes than sixteen").unwrap();
        assert!(refusal(&bad).contains("magic"));
        assert!(refusal(&d.join("missing.gprt")).contains("cannot read"));
        std::fs::remove_dir_all(&d).unwrap();
    }
}

#[test]
fn another_scene_or_other_options_are_refused_and_emission_is_not_compared() {
    let (d, file, scene) = saved("scene", TransferKind::Pairwise);
    let loaded = transfer_file::read(&file).unwrap();
    // Emission strengths and punctual lights may differ.
    let mut lit = scene.clone();
    for m in &mut lit.materials {
        m.emissive *= 4.0;
    }
    lit.lights.clear();
    loaded.check_scene(&lit).unwrap();
    // Geometry: a moved corner.
    let mut moved = scene.clone();
    moved.positions[0].x += 0.01;
    let m = loaded.check_scene(&moved).unwrap_err().to_string();
    assert!(
        m.contains("the geometry") && m.contains("same 32 triangles"),
        "{m}"
    );
    let mut fewer = scene.clone();
    fewer.positions.truncate(fewer.positions.len() - 3);
    fewer.normals.truncate(fewer.normals.len() - 3);
    fewer.material_ids.pop();
    let m = loaded.check_scene(&fewer).unwrap_err().to_string();
    assert!(
        m.contains("32 triangles in the file, 31 in the scene"),
        "{m}"
    );
    // Albedo.
    let mut grey = scene.clone();
    grey.materials[0].base_color.x *= 0.5;
    let m = loaded.check_scene(&grey).unwrap_err().to_string();
    assert!(m.contains("albedo"), "{m}");
    // Options.
    let mut asked = loaded.key.clone();
    loaded.check_key(&asked).unwrap();
    asked.neighbors = 12;
    asked.sampling = Sampling::Count(500);
    let m = loaded.check_key(&asked).unwrap_err().to_string();
    assert!(
        m.contains("--neighbors 10 in the file, --neighbors 12 asked")
            && m.contains("--centroids 400 in the file, --centroids 500 asked"),
        "{m}"
    );
    // Gather rays do not matter to a pairwise transfer.
    let mut rays = loaded.key.clone();
    rays.rays = 99;
    loaded.check_key(&rays).unwrap();
    std::fs::remove_dir_all(&d).unwrap();
}

/// A transfer saved without an environment, loaded under a uniform sky: the sky's light
/// (S, traced at the load; wgsl/gather_emission.wgsl) comes in through the box's open front,
/// and the loaded solve equals a full solve under that sky.
#[test]
fn a_loaded_transfer_is_lit_by_an_environment() {
    let g = gpu();
    let solver = Solver::new(g).unwrap();
    let o = options(TransferKind::Gather, Basis::Lehtinen);
    let scene = common::scene_file("cornell_box.gltf");
    let solved = solver.solve(g, &scene, &o, &|_| {}).unwrap();
    let d = dir("environment");
    let file = d.join("box.gprt");
    transfer_file::save(
        g,
        &file,
        &solved,
        &scene,
        &TransferKey::of(&o, TransferKind::Gather),
    )
    .unwrap();
    let loaded = transfer_file::read(&file).unwrap();
    let mut sky = scene.clone();
    sky.environment = Some(std::sync::Arc::new(
        gpurad::scene::Environment::uniform(glam::Vec3::new(2.0, 3.0, 4.0)).unwrap(),
    ));
    let lit = solver.solve_loaded(g, &sky, &loaded, &o, &|_| {}).unwrap();
    let full = solver.solve(g, &sky, &o, &|_| {}).unwrap();
    let diff = max_rel_diff(&lambda(&lit), &lambda(&full));
    let moved = max_rel_diff(&lambda(&lit), &lambda(&solved));
    eprintln!("under a sky: loaded against full {diff:.2e}, against no sky {moved:.2e}");
    // The same rays trace S in both (measured: 0, bit for bit on lavapipe).
    assert!(
        diff <= 1e-6,
        "a loaded transfer under a sky differs from a full solve by {diff:.2e}"
    );
    assert!(moved > 0.05, "the sky barely changed lambda: {moved:.2e}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn row_lengths_that_disagree_with_the_rows_are_refused() {
    // A file whose checksum holds but whose row lengths lie: their sum is not the header's
    // entry count, or a row claims more entries than its rays' lists kept (a merged row
    // holds at most those, wgsl/compact_rows.wgsl `merge_main`).
    let (d, file, _) = saved("row-lengths", TransferKind::Gather);
    let good = std::fs::read(&file).unwrap();
    let hlen = u32::from_le_bytes(good[12..16].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&good[16..16 + hlen]).unwrap();
    let mut at = 16 + hlen;
    for s in header["sections"].as_array().unwrap() {
        if s["name"] == "row_lengths" {
            break;
        }
        at += s["bytes"].as_u64().unwrap() as usize;
    }
    let n = header["elements"].as_u64().unwrap() as usize;
    let length = |b: &[u8], i: usize| u32::from_le_bytes(b[at + 4 * i..][..4].try_into().unwrap());
    let with_lengths = |change: &dyn Fn(&mut Vec<u8>)| {
        let mut b = good.clone();
        change(&mut b);
        // The checksum of the changed contents, so only the lengths are wrong.
        let body = b.len() - 8;
        let mut h = transfer_file::Fnv64::default();
        h.update(&b[..body]);
        b[body..].copy_from_slice(&h.value().to_le_bytes());
        let bad = d.join("bad.gprt");
        std::fs::write(&bad, &b).unwrap();
        refusal(&bad)
    };
    let set =
        |b: &mut Vec<u8>, i: usize, v: u32| b[at + 4 * i..][..4].copy_from_slice(&v.to_le_bytes());
    // One more entry in row 0 than the file holds.
    let m = with_lengths(&|b| set(b, 0, length(&good, 0) + 1));
    assert!(m.contains("the rows hold"), "{m}");
    // The sum kept, but row 0 claims every entry of the file, more than its lists kept.
    let total: u32 = (0..n).map(|i| length(&good, i)).sum();
    assert!(total > length(&good, 0), "the other rows hold entries");
    let m = with_lengths(&|b| {
        set(b, 0, total);
        for i in 1..n {
            set(b, i, 0);
        }
    });
    assert!(m.contains("more entries than its rays' lists"), "{m}");
    std::fs::remove_dir_all(&d).unwrap();
}
