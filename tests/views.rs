//! The render command's debug views (`--view`, src/views.rs) on scenes/cornell_box.gltf at
//! tiny sizes: each writes images of the asked size; the centroid dots are the centroids a
//! CPU twin (its own projection, brute-force visibility in f64) finds in the image and
//! unoccluded; the site distance is 0 at the site, grows away from it and is never below
//! the Euclidean one; element K's single bounce leaves K's own wall dark; a K outside the
//! solve is refused by name and range with no file written.

mod common;

use common::cli::{gpurad, run};

use glam::DVec3;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const CENTROIDS: &str = "80";
const SIZE: u32 = 40;

fn scene_path() -> String {
    format!("{}/scenes/cornell_box.gltf", env!("CARGO_MANIFEST_DIR"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gpurad-views-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `gpurad cornell_box.gltf --out OUT --view VIEW..` at the tests' size and centroids.
fn view(out: &Path, words: &[&str], extra: &[&str]) -> (i32, String, String) {
    let size = SIZE.to_string();
    let mut cmd = gpurad();
    cmd.args([
        &scene_path(),
        "--out",
        out.to_str().unwrap(),
        "--centroids",
        CENTROIDS,
        "--width",
        &size,
        "--height",
        &size,
        "--view",
    ]);
    cmd.args(words).args(extra);
    run(&mut cmd)
}

fn png(path: &Path) -> image::RgbImage {
    image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8()
}

fn exr(path: &Path) -> image::Rgb32FImage {
    image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb32f()
}

struct Centroid {
    p: DVec3,
    n: DVec3,
    pixel: Option<(u32, u32)>,
    seen: bool,
}

struct CentroidRun {
    dir: PathBuf,
    image: image::RgbImage,
    centroids: Vec<Centroid>,
}

/// The one centroids run, shared: its CSV names the sites the other tests pick from (the
/// same --centroids and seed give the same sites in every run).
fn centroid_run() -> &'static CentroidRun {
    static RUN: OnceLock<CentroidRun> = OnceLock::new();
    RUN.get_or_init(|| {
        let dir = tmp("centroids");
        let out = dir.join("c.png");
        let (code, _, err) = view(&out, &["centroids"], &[]);
        assert_eq!(code, 0, "{err}");
        assert!(err.contains("--view centroids: 80 centroids"), "{err}");
        let csv = std::fs::read_to_string(dir.join("c_centroids.csv")).expect("c_centroids.csv");
        let mut lines = csv.lines();
        assert_eq!(lines.next(), Some("index,x,y,z,nx,ny,nz,px,py,seen"));
        let centroids = lines
            .enumerate()
            .map(|(i, l)| {
                let f: Vec<&str> = l.split(',').collect();
                assert_eq!(f.len(), 10, "{l}");
                assert_eq!(f[0], i.to_string());
                let v = |k: usize| f[k].parse::<f64>().unwrap();
                Centroid {
                    p: DVec3::new(v(1), v(2), v(3)),
                    n: DVec3::new(v(4), v(5), v(6)),
                    pixel: (!f[7].is_empty())
                        .then(|| (f[7].parse().unwrap(), f[8].parse().unwrap())),
                    seen: f[9] == "1",
                }
            })
            .collect();
        CentroidRun {
            image: png(&out),
            centroids,
            dir,
        }
    })
}

/// Moller-Trumbore in f64: the distance along `d` from `o` to the triangle, if hit.
fn intersect(o: DVec3, d: DVec3, t: [DVec3; 3]) -> Option<f64> {
    let (e1, e2) = (t[1] - t[0], t[2] - t[0]);
    let p = d.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-14 {
        return None;
    }
    let s = o - t[0];
    let u = s.dot(p) / det;
    let q = s.cross(e1);
    let v = d.dot(q) / det;
    let h = e2.dot(q) / det;
    (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && h > 0.0).then_some(h)
}

#[test]
fn centroid_dots_are_the_centroids_a_cpu_twin_sees() {
    let r = centroid_run();
    assert_eq!(r.image.dimensions(), (SIZE, SIZE));
    assert_eq!(r.centroids.len(), 80);
    let scene = gpurad::scene::load(Path::new(&scene_path()), &Default::default()).unwrap();
    let cam = &scene.cameras[0];
    let m = cam.world_from_camera.as_dmat4();
    let eye = m.w_axis.truncate();
    let fwd = -m.z_axis.truncate().normalize();
    let up0 = m.y_axis.truncate().normalize();
    let gpurad::scene::Projection::Perspective { yfov, .. } = cam.projection else {
        panic!("the Cornell camera is perspective");
    };
    let right = fwd.cross(up0).normalize();
    let up = right.cross(fwd);
    let th = (yfov as f64 * 0.5).tan();
    let tris: Vec<[DVec3; 3]> = scene
        .positions
        .chunks(3)
        .map(|c| [c[0].as_dvec3(), c[1].as_dvec3(), c[2].as_dvec3()])
        .collect();
    let (mut expected, mut borderline) = (BTreeSet::new(), 0);
    for c in &r.centroids {
        let v = c.p - eye;
        let z = v.dot(fwd);
        let x = v.dot(right) / (z * th);
        let y = v.dot(up) / (z * th);
        let fx = (x + 1.0) * 0.5 * SIZE as f64;
        let fy = (1.0 - y) * 0.5 * SIZE as f64;
        let inside = z > 0.0 && fx >= 0.0 && fy >= 0.0 && fx < SIZE as f64 && fy < SIZE as f64;
        // f32 on the GPU may round a point within 1e-3 of a pixel edge to the other side.
        let on_edge = [fx, fy].iter().any(|f| (f - f.round()).abs() < 1e-3);
        let pixel = inside.then(|| (fx.floor() as u32, fy.floor() as u32));
        if on_edge {
            borderline += 1;
        } else {
            assert_eq!(pixel, c.pixel, "projection of {}", c.p);
        }
        let Some(pixel) = c.pixel else {
            continue;
        };
        // The GPU's rule: seen when no surface is hit before the site (within 1e-3 of its
        // distance) and the site faces the camera.
        let dist = v.length();
        let dir = v / dist;
        let tol = 1e-3 * dist.max(1.0);
        let hits: Vec<f64> = tris
            .iter()
            .filter_map(|&t| intersect(eye, dir, t))
            .collect();
        let clear = hits.iter().all(|&t| t >= dist - tol);
        let facing = c.n.dot(dir) < 0.0;
        // A hit near the rule's threshold, or a face seen almost edge-on, could go either
        // way in f32.
        if hits.iter().any(|&t| (t - (dist - tol)).abs() < 0.5 * tol) || c.n.dot(dir).abs() < 1e-4 {
            borderline += 1;
            continue;
        }
        assert_eq!(
            c.seen,
            clear && facing,
            "centroid at {} (hits {hits:?}, distance {dist})",
            c.p
        );
        if clear && facing {
            expected.insert(pixel);
        }
    }
    assert_eq!(
        borderline, 0,
        "borderline centroids: the check would be weaker"
    );
    let marked: BTreeSet<(u32, u32)> = r
        .image
        .enumerate_pixels()
        .filter(|(_, _, p)| p.0 == gpurad::views::SEEN)
        .map(|(x, y, _)| (x, y))
        .collect();
    eprintln!(
        "{} of 80 centroids seen in the image, {} dots",
        r.centroids
            .iter()
            .filter(|c| c.seen && c.pixel.is_some())
            .count(),
        marked.len()
    );
    assert!(expected.len() >= 10, "{expected:?}");
    assert_eq!(marked, expected);
}

#[test]
fn site_distance_is_zero_at_the_site_grows_and_bounds_the_euclidean() {
    let dir = tmp("distance");
    let out = dir.join("d.exr");
    let (code, _, err) = view(&out, &["site-distance"], &[]);
    assert_eq!(code, 0, "{err}");
    let site = exr(&out);
    let euclid = exr(&dir.join("d_euclidean.exr"));
    assert_eq!(site.dimensions(), (SIZE, SIZE));
    assert_eq!(euclid.dimensions(), (SIZE, SIZE));
    let at = |img: &image::Rgb32FImage, x: i64, y: i64| -> Option<f32> {
        (x >= 0 && y >= 0 && x < SIZE as i64 && y < SIZE as i64)
            .then(|| img.get_pixel(x as u32, y as u32).0[0])
    };
    let (mut infinite, mut surface) = (0, 0);
    let mut best = (f32::INFINITY, 0i64, 0i64);
    for y in 0..SIZE as i64 {
        for x in 0..SIZE as i64 {
            let (s, e) = (at(&site, x, y).unwrap(), at(&euclid, x, y).unwrap());
            assert_eq!(s.is_nan(), e.is_nan(), "({x}, {y}): {s} {e}");
            if e.is_nan() {
                continue;
            }
            surface += 1;
            assert!(e.is_finite() && e >= 0.0, "({x}, {y}): {e}");
            assert!(
                s >= e * (1.0 - 1e-5),
                "({x}, {y}): site {s} < Euclidean {e}"
            );
            infinite += s.is_infinite() as u32;
            if e < best.0 {
                best = (e, x, y);
            }
        }
    }
    assert!(surface > (SIZE * SIZE / 2) as i32, "{surface}");
    // The walls at right angles to the site's are infinitely far in site distance.
    assert!(infinite > 0);
    // 0 at the site: the nearest pixel is within a pixel's footprint (about 0.2 here) and
    // on the site's plane, where the two distances agree.
    let (e0, x0, y0) = best;
    let s0 = at(&site, x0, y0).unwrap();
    eprintln!("nearest pixel ({x0}, {y0}): Euclidean {e0}, site {s0}");
    assert!(e0 < 0.3, "{e0}");
    assert!((s0 - e0).abs() <= 1e-4 * e0.max(1.0), "{s0} {e0}");
    // The default site is the one nearest the surface at the image centre in site
    // distance: at a finite site distance from it.
    let c = SIZE as i64 / 2;
    assert!(
        at(&site, c, c).unwrap().is_finite(),
        "{:?}",
        at(&site, c, c)
    );
    // It grows: along the row and the column through that pixel, on the site's plane (the
    // two distances equal), each step away is farther.
    let mut steps = 0;
    for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
        let mut last = s0;
        for k in 2..12 {
            let (x, y) = (x0 + dx * k, y0 + dy * k);
            let (Some(s), Some(e)) = (at(&site, x, y), at(&euclid, x, y)) else {
                break;
            };
            if !s.is_finite() || (s - e).abs() > 1e-4 * e.max(1.0) {
                break;
            }
            assert!(s > last, "({x}, {y}): {s} after {last}");
            last = s;
            steps += 1;
        }
    }
    assert!(steps >= 6, "only {steps} steps on the site's plane");
}

#[test]
fn site_distance_png_and_element_view_write_the_asked_size() {
    let r = centroid_run();
    // A seen centroid on an axis-aligned wall, well inside the image.
    let (k, c) = r
        .centroids
        .iter()
        .enumerate()
        .find(|(_, c)| {
            c.seen
                && c.n.abs().max_element() > 0.999
                && c.pixel
                    .is_some_and(|(x, y)| (4..SIZE - 4).contains(&x) && (4..SIZE - 4).contains(&y))
        })
        .expect("a seen centroid on a wall");
    let (px, py) = c.pixel.unwrap();
    let k = k.to_string();
    let out = r.dir.join("s.png");
    let (code, _, err) = view(&out, &["site-distance", &k], &[]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains(&format!("site {k} of 80")), "{err}");
    assert!(err.contains(&format!("pixel ({px}, {py})")), "{err}");
    for f in [out.clone(), r.dir.join("s_euclidean.png")] {
        let img = png(&f);
        assert_eq!(img.dimensions(), (SIZE, SIZE), "{}", f.display());
        // The X on the site.
        assert_eq!(
            img.get_pixel(px, py).0,
            gpurad::views::MARK,
            "{}",
            f.display()
        );
    }
    let out = r.dir.join("e.exr");
    let (code, _, err) = view(&out, &["element", &k], &[]);
    assert_eq!(code, 0, "{err}");
    let img = exr(&out);
    assert_eq!(img.dimensions(), (SIZE, SIZE));
    let lum = |p: &image::Rgb<f32>| p.0.iter().sum::<f32>();
    let peak = img.pixels().map(lum).fold(0.0f32, f32::max);
    assert!(peak.is_finite() && peak > 0.0, "{peak}");
    assert!(
        img.pixels()
            .all(|p| p.0.iter().all(|v| v.is_finite() && *v >= -1e-6))
    );
    // Element K lights what faces it, not its own wall: at K's pixel the single bounce is
    // dark (the pairwise R_ik of coplanar i, k has cos_i = 0).
    let own = lum(img.get_pixel(px, py));
    eprintln!("element {k}: peak {peak}, at its own pixel {own}");
    assert!(own < 1e-3 * peak, "{own} vs peak {peak}");
    let out = r.dir.join("e.png");
    let (code, _, err) = view(&out, &["element", &k], &[]);
    assert_eq!(code, 0, "{err}");
    let img = png(&out);
    assert_eq!(img.dimensions(), (SIZE, SIZE));
    assert_eq!(img.get_pixel(px, py).0, gpurad::views::MARK);
}

#[test]
fn indices_outside_the_solve_are_refused_by_name_and_range() {
    let dir = tmp("refused");
    // Refused before the solve: --centroids 80 places exactly 80.
    for words in [&["element", "80"][..], &["site-distance", "500"][..]] {
        let out = dir.join("x.png");
        let (code, _, err) = view(&out, words, &[]);
        assert_eq!(code, 1, "{err}");
        assert!(
            err.contains(&format!("--view {}", words.join(" "))) && err.contains("0..=79"),
            "{err}"
        );
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(!out.exists());
    }
    // Other refusals: a missing K, a word that is no view, markers in an EXR.
    let out = dir.join("x.png");
    let (code, _, err) = view(&out, &["element"], &[]);
    assert_ne!(code, 0);
    assert!(err.contains("--view element") && err.contains("K"), "{err}");
    let (code, _, err) = view(&out, &["wireframe"], &[]);
    assert_ne!(code, 0);
    assert!(
        err.contains("centroids, site-distance [K] or element K"),
        "{err}"
    );
    let (code, _, err) = view(&dir.join("x.exr"), &["centroids"], &[]);
    assert_ne!(code, 0);
    assert!(err.contains(".png"), "{err}");
    // Dart throwing: the count is known after the solve only, and checked then.
    let size = SIZE.to_string();
    let (code, _, err) = run(gpurad().args([
        &scene_path(),
        "--out",
        out.to_str().unwrap(),
        "--min-separation",
        "1.5",
        "--width",
        &size,
        "--height",
        &size,
        "--view",
        "element",
        "5000",
    ]));
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("--view element 5000") && err.contains("K must be in 0..="),
        "{err}"
    );
    assert!(!out.exists());
    let names: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
    assert!(names.is_empty(), "files left: {names:?}");
}
