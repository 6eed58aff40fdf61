//! `gpurad validate` end to end at the CI size (`--quick`): every file written, the JSON's
//! keys, and the accuracy of Lehtinen's basis phi_L at the seed paper's density against the
//! independent reference (paper section VIII-B), both as the basis represents the radiosity
//! (`--direct basis`, the paper's) and as the render's default `--direct pixel` shows it
//! (method.md M7). One run of the binary serves every check; bad inputs are refused with one
//! clear line and exit 1.

mod common;

use common::cli::{gpurad, run};

use serde_json::Value;
use std::path::PathBuf;
use std::sync::OnceLock;

fn tmp(name: &str) -> PathBuf {
    sweep_stale_runs();
    let d = std::env::temp_dir().join(format!("gpurad-validate-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The quick run's folder is shared by this file's tests, so no test can remove it when
/// done: instead each run removes the folders of earlier runs whose process has ended
/// (where /proc tells which are alive; elsewhere the folders stay).
fn sweep_stale_runs() {
    if !std::path::Path::new("/proc/self").exists() {
        return;
    }
    let Ok(entries) = std::fs::read_dir(std::env::temp_dir()) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(rest) = name.strip_prefix("gpurad-validate-") else {
            continue;
        };
        let Some(pid) = rest.split('-').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        if pid != std::process::id() && !std::path::Path::new(&format!("/proc/{pid}")).exists() {
            let path = e.path();
            let _ = if path.is_dir() {
                std::fs::remove_dir_all(&path)
            } else {
                std::fs::remove_file(&path)
            };
        }
    }
}

struct Quick {
    dir: PathBuf,
    json: Value,
    stdout: String,
}

/// The one quick run (about 30 s on lavapipe), shared by the tests of this file.
fn quick() -> &'static Quick {
    static RUN: OnceLock<Quick> = OnceLock::new();
    RUN.get_or_init(|| {
        let dir = tmp("quick");
        let extra = dir.with_extension("json");
        let (code, stdout, err) = run(gpurad().args([
            "validate",
            "--quick",
            "--out",
            dir.to_str().unwrap(),
            "--json",
            extra.to_str().unwrap(),
        ]));
        assert_eq!(code, 0, "gpurad validate --quick failed:\n{err}");
        let text = std::fs::read_to_string(&extra).expect("--json FILE written");
        let inner = std::fs::read_to_string(dir.join("validation.json")).expect("validation.json");
        assert_eq!(text, inner, "--json and DIR/validation.json differ");
        let _ = std::fs::remove_file(&extra);
        Quick {
            json: serde_json::from_str(&text).expect("valid JSON"),
            dir,
            stdout,
        }
    })
}

fn num(v: &Value, key: &str) -> f64 {
    v.get(key)
        .and_then(Value::as_f64)
        .unwrap_or_else(|| panic!("no number {key} in {v}"))
}

fn array_len(v: &Value, key: &str) -> usize {
    v.get(key)
        .and_then(Value::as_array)
        .unwrap_or_else(|| panic!("no array {key}"))
        .len()
}

#[test]
fn quick_run_writes_every_file_and_the_json_keys() {
    let q = quick();
    let j = &q.json;
    // Every file the JSON lists exists and is not empty; and the ones the issue names.
    let files = j["files"].as_array().expect("files");
    for f in files {
        let p = q.dir.join(f.as_str().expect("file name"));
        let len = std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0);
        assert!(len > 0, "{} missing or empty", p.display());
    }
    let mut expected: Vec<String> = [
        "reference_sphere.csv",
        "reference_disk.csv",
        "reference.png",
        "reference.svg",
        "convergence.csv",
        "convergence.png",
        "convergence.svg",
        "convergence_pixel.png",
        "convergence_pixel.svg",
        "table.md",
        "validation.json",
        "direct.png",
        "debug_centroids.png",
        "debug_centroids.svg",
        "debug_centroids_view.png",
        "debug_site_distance.png",
        "debug_single_bounce.png",
    ]
    .map(String::from)
    .to_vec();
    for b in ["lehtinen", "gaussian", "shepard"] {
        expected.push(format!("solution_{b}.png"));
        expected.push(format!("{b}_convergence_curves_pixel.png"));
        for e in ["pairwise-integral", "pairwise-radius", "gather"] {
            for ext in ["png", "svg"] {
                expected.push(format!("{b}_{e}.{ext}"));
            }
            for part in ["sphere", "disk"] {
                expected.push(format!("{b}_{e}_{part}.csv"));
            }
        }
    }
    for f in &expected {
        assert!(q.dir.join(f).is_file(), "{f} not written");
        assert!(files.iter().any(|x| x == f.as_str()), "{f} not listed");
    }
    // PNGs are PNGs.
    let png = std::fs::read(q.dir.join("reference.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    // The reference arrays, of matching lengths.
    let re = &j["reference"];
    let nz = array_len(re, "zeta_deg");
    let nu = array_len(re, "u");
    assert!(nz > 10 && nu > 10);
    assert_eq!(array_len(re, "B"), nz);
    assert_eq!(array_len(re, "D"), nu);
    // B(90 degrees) is the direct light alone: beta mu = 0.81.
    let b = re["B"].as_array().unwrap();
    assert!(
        (b[nz - 1].as_f64().unwrap() - 0.81).abs() < 1e-6,
        "{}",
        b[nz - 1]
    );
    for basis in ["lehtinen", "gaussian", "shepard"] {
        let v = &j["bases"][basis];
        for key in [
            "rmse_sphere",
            "rmse_disk",
            "max_err_sphere",
            "max_err_disk",
            "n_centroids",
        ] {
            let x = num(v, key);
            assert!(x.is_finite() && x >= 0.0, "{basis} {key} = {x}");
        }
        let c = &v["curves"];
        assert_eq!(array_len(c, "meridian_B"), nz, "{basis}");
        assert_eq!(array_len(c, "average_B"), nz, "{basis}");
        assert_eq!(array_len(c, "ray_D"), nu, "{basis}");
        assert_eq!(array_len(c, "average_D"), nu, "{basis}");
        for e in ["pairwise-integral", "pairwise-radius", "gather"] {
            assert!(
                num(&v["estimators"][e], "rmse_sphere").is_finite(),
                "{basis} {e}"
            );
            // The pixel mode's key, next to the basis mode's unchanged ones.
            let p = &v["estimators"][e]["direct_pixel"];
            assert!(num(p, "rel_rmse_sphere").is_finite(), "{basis} {e}: {p}");
            assert!(num(p, "rel_rmse_disk").is_finite(), "{basis} {e}: {p}");
            assert_eq!(array_len(&p["curves"], "average_B"), nz, "{basis} {e}");
            assert_eq!(array_len(&p["curves"], "average_D"), nu, "{basis} {e}");
        }
    }
    // The run CSVs carry the pixel mode's curves after the basis mode's columns.
    let csv = std::fs::read_to_string(q.dir.join("lehtinen_gather_disk.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(
        header.starts_with("u,reference_D,ray_D,average_D,")
            && header.contains(",pixel_average_D,"),
        "{header}"
    );
    let conv = std::fs::read_to_string(q.dir.join("convergence.csv")).unwrap();
    assert!(
        conv.lines()
            .next()
            .unwrap()
            .contains(",pixel_rel_rmse_sphere,")
    );
    assert!(q.stdout.contains("--direct pixel"), "{}", q.stdout);
    // The table went to stdout and table.md.
    assert!(
        q.stdout.contains("| phi_L | pairwise-integral |"),
        "{}",
        q.stdout
    );
    let md = std::fs::read_to_string(q.dir.join("table.md")).unwrap();
    assert!(md.contains("| phi_S | gather |"));
    // The convergence study has at least two densities per basis.
    let conv = j["convergence"].as_array().unwrap();
    for basis in ["lehtinen", "gaussian", "shepard"] {
        let mut ns: Vec<u64> = conv
            .iter()
            .filter(|r| r["basis"] == basis && r["estimator"] == "pairwise-integral")
            .map(|r| r["n_centroids"].as_u64().unwrap())
            .collect();
        ns.dedup();
        assert!(ns.len() >= 2, "{basis}: {ns:?}");
    }
}

/// phi_L at the paper's density (minimum separation 3, m = 10, --direct basis) against the
/// reference. Measured on lavapipe (quick probe grid, seed 1): relative RMSE of the parallel
/// averages 0.096 (pairwise-integral), 0.090 (pairwise-radius), 0.095 (gather); of the
/// circle averages 0.134, 0.135, 0.133, almost all of it in the smeared shadow edge at
/// u = r (away from it: 0.0002 to 0.001). The bounds are those plus a margin of about 25 %
/// (and 10x away from the edge).
#[test]
fn lehtinen_basis_agrees_with_the_reference_at_the_paper_density() {
    let v = &quick().json["bases"]["lehtinen"];
    let n = num(v, "n_centroids");
    assert!((300.0..=420.0).contains(&n), "n = {n}");
    for e in ["pairwise-integral", "pairwise-radius", "gather"] {
        let r = &v["estimators"][e];
        let (s, d) = (num(r, "rel_rmse_sphere"), num(r, "rel_rmse_disk"));
        let off = num(&r["average"], "rel_rmse_disk_off_edge");
        eprintln!("phi_L {e}: relative RMSE sphere {s:.4}, disk {d:.4}, disk off edge {off:.5}");
        assert!(s < 0.12, "{e}: sphere relative RMSE {s}");
        assert!(d < 0.17, "{e}: disk relative RMSE {d}");
        assert!(
            off < 0.01,
            "{e}: disk relative RMSE off the shadow edge {off}"
        );
        assert_eq!(
            num(r, "gaps_sphere") + num(r, "gaps_disk"),
            0.0,
            "{e}: coverage gaps"
        );
        // A partition of unity at every probe.
        assert!((num(r, "phi_sum_min") - 1.0).abs() < 1e-4);
        assert!((num(r, "phi_sum_max") - 1.0).abs() < 1e-4);
    }
}

/// The error floors of every run (src/validate/floors.rs), from the quick run: the basis
/// matrix read back to the host gives the GPU's own fold of the solve's lambda (within 1e-4;
/// measured 1e-7 to 8e-6 here, 1.2e-5 in the full run); the least-squares fit, started from the solve's lambda, never
/// ends above it at the probes (its objective); and phi_L at the paper's density is where its interpolant is
/// (the reference's values at the centroids: measured sphere 0.093 against the solve's
/// 0.086-0.096, disk 0.134 against 0.134-0.135), so the collocation solve adds almost
/// nothing to the basis's own error, while the fit comes to 0.022 / 0.063: the bounds
/// below are those with a margin of about 25 %.
#[test]
fn the_floors_bound_the_solve_and_phi_l_solves_to_its_interpolant() {
    let j = &quick().json;
    let runs = j["convergence"].as_array().expect("convergence runs");
    assert!(!runs.is_empty());
    for (r, mode) in runs.iter().flat_map(|r| [(r, "basis"), (r, "pixel")]) {
        let name = format!(
            "{} {} n {} {mode}",
            r["basis"], r["estimator"], r["n_centroids"]
        );
        let check = num(&r["floors"], "matrix_check");
        assert!(
            check < 1e-5,
            "{name}: host Phi lambda against the GPU fold: {check}"
        );
        let f = &r["floors"][mode];
        let fit = &f["fit"];
        if fit.is_null() {
            // Not made (the matrix too large): the reason is given instead.
            assert!(f["best_fit_skipped"].is_string(), "{name}: {f}");
            continue;
        }
        assert!(
            num(fit, "residual_end") <= num(fit, "residual_start"),
            "{name}: {fit}"
        );
        // The fit's objective is the sum of both surfaces' squared per-probe RMSEs / peak.
        let p = &f["probe_rmse"];
        let sq = |key: &str| {
            (0..2)
                .map(|k| p[key][k].as_f64().unwrap().powi(2))
                .sum::<f64>()
        };
        let (solve, best) = (sq("solve"), sq("best_fit"));
        assert!(
            best <= solve * (1.0 + 1e-9),
            "{name}: fit {best} above the solve {solve}"
        );
    }
    let v = &j["bases"]["lehtinen"];
    for e in ["pairwise-integral", "pairwise-radius", "gather"] {
        let r = &v["estimators"][e];
        let (s, d) = (num(r, "rel_rmse_sphere"), num(r, "rel_rmse_disk"));
        let i = &r["floors"]["basis"]["interpolant"];
        let (is, id) = (num(i, "rel_rmse_sphere"), num(i, "rel_rmse_disk"));
        let b = &r["floors"]["basis"]["best_fit"];
        let (bs, bd) = (num(b, "rel_rmse_sphere"), num(b, "rel_rmse_disk"));
        eprintln!(
            "phi_L {e}: solve {s:.4} / {d:.4}, interpolant {is:.4} / {id:.4}, best fit {bs:.4} / {bd:.4}"
        );
        assert!(
            (s - is).abs() < 0.025,
            "{e}: sphere, solve {s} against interpolant {is}"
        );
        assert!(
            (d - id).abs() < 0.01,
            "{e}: disk, solve {d} against interpolant {id}"
        );
        assert!(bs < 0.028 && bd < 0.08, "{e}: best fit {bs} / {bd}");
        assert!(
            bs < 0.5 * s && bd < 0.6 * d,
            "{e}: best fit {bs} / {bd} against {s} / {d}"
        );
    }
    // The pixel mode (the basis holds the indirect light only, which is smooth): at the
    // paper's density, coefficients that interpolate the reference's values at the
    // centroids come within 0.0043 on the sphere (the blending interpolant 0.061), and the
    // pairwise-integral solve's own values, de-blended, within 0.0097 (the solve 0.066).
    let p = &v["estimators"]["pairwise-integral"];
    let f = &p["floors"]["pixel"];
    let (s, i, g, d) = (
        num(&p["direct_pixel"], "rel_rmse_sphere"),
        num(&f["interpolant"], "rel_rmse_sphere"),
        num(&f["interpolating"], "rel_rmse_sphere"),
        num(&f["deblended"], "rel_rmse_sphere"),
    );
    eprintln!(
        "phi_L pixel mode, sphere: solve {s:.4}, interpolant {i:.4}, interpolating {g:.4}, de-blended {d:.4}"
    );
    assert!(g < 0.006 && d < 0.013, "interpolating {g}, de-blended {d}");
    assert!(
        d < 0.25 * s && g < 0.1 * i,
        "interpolating {g} against {i}, de-blended {d} against {s}"
    );
}

/// phi_L at the paper's density as the render's default `--direct pixel` shows it: the
/// direct light evaluated at each probe (its own shadow ray), the indirect part from the
/// basis. Measured on lavapipe (quick probe grid, seed 1): relative RMSE of the parallel
/// averages 0.066 (pairwise-integral), 0.050 (pairwise-radius), 0.062 (gather), all of it
/// the basis's indirect light on the sphere's underside (21 centroids); of the circle
/// averages 0.0009, 0.0011, 0.0025 (the shadow edge is now sharp). The bounds are those plus
/// a margin of about 30 % on the sphere and 60 % on the disk (the gather rays' noise).
#[test]
fn lehtinen_pixel_mode_agrees_with_the_reference_at_the_paper_density() {
    let v = &quick().json["bases"]["lehtinen"];
    for e in ["pairwise-integral", "pairwise-radius", "gather"] {
        let p = &v["estimators"][e]["direct_pixel"];
        let (s, d) = (num(p, "rel_rmse_sphere"), num(p, "rel_rmse_disk"));
        eprintln!("phi_L {e} --direct pixel: relative RMSE sphere {s:.4}, disk {d:.4}");
        assert!(s < 0.085, "{e}: pixel-mode sphere relative RMSE {s}");
        assert!(d < 0.004, "{e}: pixel-mode disk relative RMSE {d}");
        assert_eq!(
            num(p, "gaps_sphere") + num(p, "gaps_disk"),
            0.0,
            "{e}: the render found coverage gaps at the probes"
        );
        // The render's own basis evaluation (wgsl/render_basis.wgsl) is the function the
        // basis mode scores (wgsl/probe.wgsl): measured 2.6e-7.
        let diff = num(p, "render_basis_max_diff");
        assert!(diff < 1e-4, "{e}: render vs probe fold differ by {diff}");
    }
}

/// The pixel mode's direct part is the scene's closed form (method.md M5, paper section
/// VIII): B* = beta mu max(0, sin zeta) at every sphere probe, probe by probe, and D* =
/// beta mu outside the shadow, 0 inside, at every disk probe more than 0.01 from the shadow's
/// edge u = r. The tolerance on the sphere, 1e-3, allows the shading normals' tilt from the
/// analytic normal (largest 0.011 degrees in the quick run: beta mu sin(0.011 deg) =
/// 1.6e-4) with margin; measured 1.3e-4 on the sphere and 5e-8 on the disk.
#[test]
fn pixel_mode_direct_part_is_the_closed_form() {
    let j = &quick().json;
    let tilt = num(&j["probes"], "max_normal_angle_deg");
    assert!(tilt < 0.05, "shading normals tilt {tilt} degrees");
    for basis in ["lehtinen", "gaussian", "shepard"] {
        for e in ["pairwise-integral", "pairwise-radius", "gather"] {
            let c = &j["bases"][basis]["estimators"][e]["direct_pixel"]["direct_check"];
            let (s, d) = (num(c, "max_err_sphere"), num(c, "max_err_disk"));
            assert!(
                s < 1e-3,
                "{basis} {e}: direct part on the sphere off by {s} ({c})"
            );
            assert!(
                d < 1e-5,
                "{basis} {e}: direct part on the disk off by {d} ({c})"
            );
            assert!(num(c, "edge_band") <= 0.01, "{c}");
        }
    }
}

#[test]
fn probes_lie_on_the_tessellated_surfaces() {
    let p = &quick().json["probes"];
    // The sphere's facets sink at most 0.005 below the analytic sphere (96 x 48 UV sphere).
    assert!(num(p, "max_offset_sphere") < 6e-3, "{p}");
    assert!(num(p, "max_offset_disk") < 1e-5, "{p}");
    assert_eq!(num(p, "off_mesh"), 0.0, "{p}");
    let c = &quick().json["scene_check"];
    assert!((num(c, "sphere_radius") - 5.0).abs() < 1e-5);
    assert!((num(c, "height") - 20.0).abs() < 1e-5);
    assert!((num(c, "disk_radius") - 40.0).abs() < 1e-4);
}

#[test]
fn a_scene_that_is_not_the_sphere_disk_is_refused() {
    let dir = tmp("wrong-scene");
    let cornell = format!("{}/scenes/cornell_box.gltf", env!("CARGO_MANIFEST_DIR"));
    let (code, _, err) = run(gpurad().args([
        "validate",
        "--quick",
        "--scene",
        &cornell,
        "--out",
        dir.to_str().unwrap(),
    ]));
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("not the sphere-disk validation scene"),
        "{err}"
    );
    assert!(!dir.join("validation.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
    let (code, _, err) = run(gpurad().args(["validate", "--kernel", "bogus"]));
    assert_ne!(code, 0);
    assert!(err.contains("--kernel"), "{err}");
    let (code, _, err) =
        run(gpurad().args(["validate", "--quick", "--out", "/proc/no-such-dir/x"]));
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("/proc/no-such-dir/x"), "{err}");
}

#[test]
fn a_chosen_basis_estimator_and_density_run_alone() {
    // `--bases`, `--estimators`, `--separations`: one cell of the study rerun on its own
    // (how the phi_S gather anomaly of VALIDATION.md was looked into), and nothing else.
    let dir = tmp("chosen");
    let (code, _, err) = run(gpurad().args([
        "validate",
        "--quick",
        "--bases",
        "lehtinen",
        "--estimators",
        "gather",
        "--separations",
        "6",
        "--out",
        dir.to_str().unwrap(),
    ]));
    assert_eq!(code, 0, "{err}");
    let j = common::cli::read_json(&dir.join("validation.json"));
    let bases: Vec<&String> = j["bases"].as_object().unwrap().keys().collect();
    assert_eq!(bases, ["lehtinen"]);
    let runs: Vec<(String, String, f64)> = j["convergence"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["basis"].as_str().unwrap().to_string(),
                r["estimator"].as_str().unwrap().to_string(),
                r["separation"].as_f64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        runs,
        [
            ("lehtinen".into(), "gather".into(), 3.0),
            ("lehtinen".into(), "gather".into(), 6.0)
        ]
    );
    let _ = std::fs::remove_dir_all(&dir);
    for (flag, value, says) in [
        ("--separations", "0.1", "outside [0.25, 40]"),
        ("--bases", "phi_x", "possible values"),
        ("--estimators", "pairwise", "possible values"),
    ] {
        let (code, _, err) = run(gpurad().args(["validate", "--quick", flag, value]));
        assert_eq!(code, 2, "{flag} {value}: {err}");
        assert!(err.contains(flag) && err.contains(says), "{err}");
    }
}
