//! The environment (`--environment`, src/scene/environment.rs): light from outside the
//! scene, gathered where the gather rays miss (wgsl/gather_emission.wgsl) and drawn where
//! camera rays miss (wgsl/background.wgsl), both through wgsl/shared/environment.wgsl.
//! Analytic checks: a convex solid under a uniform sky sees the whole sky from every point
//! (B = rho pi L); an up-facing floor sees the upper half of a map alone; a closed room sees
//! none of it; and the background is the map as a CPU twin of the lookup reads it.

mod common;

use common::gpu;
use glam::{DVec3, Vec2, Vec3, Vec4};
use gpurad::scene::{Environment, EnvironmentMap, Material, Scene};
use gpurad::solve::bases::Basis;
use gpurad::solve::pipeline::{SolveOptions, TransferKind, solve_and_render};
use gpurad::solve::render::{DirectMode, Image};
use gpurad::trace::Pinhole;
use std::sync::Arc;

/// Append quad a b c d (counter-clockwise seen from the front) with normal n.
fn quad(s: &mut Scene, [a, b, c, d]: [Vec3; 4], n: Vec3, material: u32) {
    for t in [[a, b, c], [a, c, d]] {
        s.positions.extend(t);
        s.normals.extend([n; 3]);
        s.uv_base.extend([Vec2::ZERO; 3]);
        s.uv_emissive.extend([Vec2::ZERO; 3]);
        s.colors.extend([Vec4::ONE; 3]);
        s.material_ids.push(material);
    }
}

fn material(rho: Vec3) -> Material {
    Material {
        base_color: rho.extend(1.0),
        ..Default::default()
    }
}

/// The unit cube [-1, 1]^3, faces outward, single-sided, albedo `rho`.
fn cube(rho: Vec3) -> Scene {
    let mut s = Scene {
        materials: vec![material(rho)],
        ..Default::default()
    };
    for axis in 0..3 {
        for sign in [-1.0f32, 1.0] {
            let n = Vec3::from_array(std::array::from_fn(|i| if i == axis { sign } else { 0.0 }));
            // Two tangents with t1 x t2 = n.
            let t1 = Vec3::from_array(std::array::from_fn(|i| {
                if i == (axis + 1) % 3 { 1.0 } else { 0.0 }
            }));
            let t2 = n.cross(t1);
            let q = [n - t1 - t2, n + t1 - t2, n + t1 + t2, n - t1 + t2];
            quad(&mut s, q, n, 0);
        }
    }
    s
}

fn camera(eye: Vec3, at: Vec3) -> Pinhole {
    Pinhole {
        eye,
        forward: (at - eye).normalize(),
        up: Vec3::Y,
        yfov: 0.9,
        ortho: None,
    }
}

fn options(basis: Basis, transfer: TransferKind, direct: DirectMode) -> SolveOptions {
    SolveOptions {
        basis,
        transfer: Some(transfer),
        direct,
        width: 40,
        height: 40,
        ..common::small_solve()
    }
}

fn with_environment(mut s: Scene, env: Environment) -> Scene {
    s.environment = Some(Arc::new(env));
    s
}

/// Where the ray from `o` along `d` enters the box [lo, hi], if it does.
fn box_hit(o: DVec3, d: DVec3, lo: DVec3, hi: DVec3) -> Option<f64> {
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for i in 0..3 {
        let (a, b) = ((lo[i] - o[i]) / d[i], (hi[i] - o[i]) / d[i]);
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    (t0 <= t1).then_some(t0)
}

/// Pixels (index, hit) whose centre ray clearly hits (a box 1e-3 smaller) or clearly
/// misses (1e-3 larger) the box [lo, hi]; the ones grazing its edges are left out.
fn classify(cam: &Pinhole, img: &Image, lo: DVec3, hi: DVec3) -> Vec<(usize, bool)> {
    let e = DVec3::splat(1e-3);
    (0..img.radiance.len())
        .filter_map(|i| {
            let d = common::pixel_centre_dir(cam, img.width, img.height, i);
            let o = cam.eye.as_dvec3();
            match (box_hit(o, d, lo + e, hi - e), box_hit(o, d, lo - e, hi + e)) {
                (Some(_), _) => Some((i, true)),
                (None, None) => Some((i, false)),
                _ => None,
            }
        })
        .collect()
}

fn rel(a: [f32; 3], b: Vec3) -> f64 {
    (0..3)
        .map(|c| ((a[c] - b[c]) as f64).abs() / (b[c] as f64).max(1e-6))
        .fold(0.0, f64::max)
}

#[test]
fn a_convex_solid_under_a_uniform_sky_has_b_equal_to_rho_pi_l() {
    // Every point of a convex solid sees the whole sky over its hemisphere and nothing else:
    // E = pi L, B = rho pi L, radiance rho L, with no interreflection. The gather rays all
    // miss, so each element gathers S = pi L exactly and R is empty; the background is L.
    // The seed paper's kernel rho / (2 pi) halves the reflected light: rho L / 2.
    let rho = Vec3::new(0.6, 0.4, 0.2);
    let sky = Vec3::new(1.0, 2.0, 0.5);
    let scene = with_environment(cube(rho), Environment::uniform(sky).unwrap());
    let cam = camera(Vec3::new(3.0, 2.5, 4.0), Vec3::ZERO);
    use Basis::{Gaussian, Lehtinen, Shepard};
    use TransferKind::{Gather, Pairwise};
    use gpurad::solve::jacobi::TransportKernel::{Paper, Physical};
    let (pixel, in_basis) = (DirectMode::Pixel, DirectMode::Basis);
    for (basis, transfer, direct, kernel) in [
        (Lehtinen, Gather, pixel, Physical),
        (Lehtinen, Gather, in_basis, Physical),
        (Lehtinen, Pairwise, pixel, Physical),
        (Shepard, Gather, in_basis, Physical),
        (Gaussian, Gather, pixel, Physical),
        (Lehtinen, Gather, in_basis, Paper),
        (Lehtinen, Gather, pixel, Paper),
    ] {
        let o = SolveOptions {
            kernel,
            ..options(basis, transfer, direct)
        };
        let k = kernel.scale();
        let (img, stats) = solve_and_render(gpu(), &scene, &cam, &o).unwrap();
        let px = classify(&cam, &img, DVec3::splat(-1.0), DVec3::splat(1.0));
        let (mut solid, mut background, mut worst) = (0, 0, 0.0f64);
        for (i, hit) in px {
            if img.gap_fraction[i] > 0.0 {
                continue;
            }
            let expect = if hit { k * rho * sky } else { sky };
            worst = worst.max(rel(img.radiance[i], expect));
            if hit {
                solid += 1;
            } else {
                background += 1;
            }
        }
        eprintln!(
            "{basis:?} {transfer:?} {direct:?} {kernel:?}: {solid} solid and {background} sky pixels, worst {worst:.2e}, {} gap pixels",
            stats.coverage_gap_pixels
        );
        assert!(solid > 300 && background > 300, "{solid} / {background}");
        assert!(
            worst < 1e-4,
            "{basis:?} {transfer:?} {direct:?} {kernel:?}: worst {worst}"
        );
        assert!(
            stats.coverage_gap_pixels < 40,
            "{}",
            stats.coverage_gap_pixels
        );
    }
}

/// A `width` x `height` map whose upper rows, down to 60% of the height (36 degrees below
/// the horizon), hold `above` and the rest `below`.
fn split_map(width: u32, height: u32, above: [f32; 3], below: [f32; 3]) -> EnvironmentMap {
    let split = height * 6 / 10;
    EnvironmentMap {
        width,
        height,
        texels: (0..width * height)
            .map(|i| if i / width < split { above } else { below })
            .collect(),
    }
}

fn map_environment(map: EnvironmentMap, scale: Vec3, rotation_deg: f32, draws: u32) -> Environment {
    Environment {
        scale,
        map: Some(map),
        rotation_deg,
        visible: true,
        draws,
        source: "test map".into(),
    }
}

/// Half the floor's width.
const FLOOR: f32 = 3.0;

/// A floor quad [-FLOOR, FLOOR]^2 at y = 0, facing +Y, single-sided, albedo `rho`.
fn floor(rho: Vec3) -> Scene {
    let mut scene = Scene {
        materials: vec![material(rho)],
        ..Default::default()
    };
    let h = FLOOR;
    quad(
        &mut scene,
        [
            Vec3::new(-h, 0.0, h),
            Vec3::new(h, 0.0, h),
            Vec3::new(h, 0.0, -h),
            Vec3::new(-h, 0.0, -h),
        ],
        Vec3::Y,
        0,
    );
    scene
}

fn floor_camera() -> Pinhole {
    camera(Vec3::new(0.0, 4.0, 2.0), Vec3::new(0.0, 0.0, -0.3))
}

/// The pixels that clearly see the floor and no coverage gap.
fn floor_pixels(cam: &Pinhole, img: &Image) -> Vec<usize> {
    let h = FLOOR as f64;
    classify(cam, img, DVec3::new(-h, -1.0, -h), DVec3::new(h, 0.0, h))
        .into_iter()
        .filter(|(i, hit)| *hit && img.gap_fraction[*i] == 0.0)
        .map(|(i, _)| i)
        .collect()
}

#[test]
fn an_up_facing_floor_sees_the_upper_half_of_the_map_alone() {
    // The floor (single-sided, facing +Y) sees the directions above the horizon: all of the
    // map's top rows (radiance A), none of the bottom ones (100 A), so B = rho pi A and the
    // radiance is rho A at every floor pixel. A map read upside down would light it with
    // about 100 A, one read sideways with a mix.
    let rho = Vec3::splat(0.5);
    let a = [0.2f32, 0.3, 0.4];
    // The gather rays alone (no draws from the map): each element's estimate is exact.
    let env = map_environment(
        split_map(64, 32, a, [20.0, 30.0, 40.0]),
        Vec3::splat(2.0),
        25.0,
        0,
    );
    let scene = with_environment(floor(rho), env);
    let cam = floor_camera();
    let expect = rho * Vec3::from_array(a) * 2.0;
    for direct in [DirectMode::Pixel, DirectMode::Basis] {
        let o = options(Basis::Lehtinen, TransferKind::Gather, direct);
        let (img, _) = solve_and_render(gpu(), &scene, &cam, &o).unwrap();
        let floor = floor_pixels(&cam, &img);
        let worst = floor
            .iter()
            .map(|&i| rel(img.radiance[i], expect))
            .fold(0.0, f64::max);
        eprintln!(
            "{direct:?}: {} floor pixels, worst {worst:.2e}",
            floor.len()
        );
        assert!(floor.len() > 800, "{}", floor.len());
        assert!(worst < 1e-4, "{direct:?}: worst {worst}");
    }
    // With draws from the map as well (the default), by its brightness, in the elements
    // (seen through the basis, --nee 0): most go to the bright lower part, below the
    // floor's horizon, and count nothing; the estimate stays unbiased, no longer exact.
    let env = map_environment(
        split_map(64, 32, a, [20.0, 30.0, 40.0]),
        Vec3::splat(2.0),
        25.0,
        gpurad::scene::environment::DEFAULT_DRAWS,
    );
    let (mean, p10, p90, _) =
        floor_spread(&with_environment(floor(rho), env), expect.x as f64, 0, 1);
    eprintln!("with draws: mean {mean:.4}, 10th-90th percentile {p10:.4}-{p90:.4}");
    assert!(
        (mean - 1.0).abs() < 0.01 && p10 > 0.95 && p90 < 1.05,
        "{mean} {p10}-{p90}"
    );
}

/// wgsl/shared/environment.wgsl `environment_radiance`, twin in f64 of the map's lookup.
fn radiance_twin(env: &Environment, d: DVec3) -> DVec3 {
    let m = env.map.as_ref().unwrap();
    let d = d.normalize();
    let (s, c) = (env.rotation_deg as f64).to_radians().sin_cos();
    let (x, z) = (c * d.x - s * d.z, s * d.x + c * d.z);
    let u = 0.5 + x.atan2(-z) / (2.0 * std::f64::consts::PI);
    let v = d.y.clamp(-1.0, 1.0).acos() / std::f64::consts::PI;
    let (w, h) = (m.width as i64, m.height as i64);
    let texel = |x: i64, y: i64| {
        let t = m.texels[(y.clamp(0, h - 1) * w + x.rem_euclid(w)) as usize];
        DVec3::new(t[0] as f64, t[1] as f64, t[2] as f64)
    };
    let (fx, fy) = (u * w as f64 - 0.5, v * h as f64 - 0.5);
    let (x0, y0) = (fx.floor(), fy.floor());
    let (tx, ty) = (fx - x0, fy - y0);
    let (ix, iy) = (x0 as i64, y0 as i64);
    let top = texel(ix, iy).lerp(texel(ix + 1, iy), tx);
    let bottom = texel(ix, iy + 1).lerp(texel(ix + 1, iy + 1), tx);
    env.scale.as_dvec3() * top.lerp(bottom, ty)
}

#[test]
fn the_background_is_the_map_as_its_cpu_twin_reads_it() {
    // A map of distinct smooth values (each texel its own colour), turned 40 degrees, seen
    // by a camera looking up and sideways past a small cube: every clear background pixel
    // equals the twin's bilinear lookup along its centre ray.
    let (w, hgt) = (24u32, 12u32);
    let texels = (0..w * hgt)
        .map(|i| {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            [1.0 + x, 1.0 + y, 1.0 + (x * 7.0 + y * 3.0) % 5.0]
        })
        .collect();
    let env = map_environment(
        EnvironmentMap {
            width: w,
            height: hgt,
            texels,
        },
        Vec3::new(0.5, 1.0, 2.0),
        40.0,
        gpurad::scene::environment::DEFAULT_DRAWS,
    );
    let scene = with_environment(cube(Vec3::splat(0.5)), env.clone());
    for (eye, at) in [
        (Vec3::new(0.0, 0.0, 5.0), Vec3::new(0.3, 1.5, 0.0)),
        (Vec3::new(4.0, -2.0, 0.0), Vec3::new(-1.0, 2.5, 3.0)),
    ] {
        let cam = camera(eye, at);
        let o = options(Basis::Lehtinen, TransferKind::Gather, DirectMode::Pixel);
        let (img, _) = solve_and_render(gpu(), &scene, &cam, &o).unwrap();
        let px = classify(&cam, &img, DVec3::splat(-1.0), DVec3::splat(1.0));
        let (mut n, mut worst) = (0, 0.0f64);
        for (i, hit) in px {
            if hit {
                continue;
            }
            let d = common::pixel_centre_dir(&cam, img.width, img.height, i);
            let want = radiance_twin(&env, d).as_vec3();
            worst = worst.max(rel(img.radiance[i], want));
            n += 1;
        }
        eprintln!("camera at {eye}: {n} background pixels, worst {worst:.2e}");
        assert!(n > 1000, "{n}");
        // lavapipe's f32 acos is off by up to about 1.3e-4 rad (measured: the green channel,
        // 1 per texel row, was 5e-4 of a row off, the blue one, up to 7 per texel, 2e-3
        // relative); Vulkan allows more. A wrong mapping is off by whole texels (> 10%).
        assert!(worst < 4e-3, "worst {worst}");
    }
}

#[test]
fn a_closed_room_is_untouched_by_the_environment() {
    // No ray leaves a closed room: with the environment the solve gathers S = 0 and the
    // render draws no background, so the image is the same bit for bit. The spheres' smooth
    // normals make some gather rays point below their triangle: those are not cast
    // (wgsl/gather.wgsl) and must not count as seeing the sky (they once did: 49 of 600
    // elements lit through the floor).
    let mut room = gpurad::synth::room_with_spheres(4.0, 2, 6, 4);
    room.materials[0].emissive = Vec3::splat(0.5);
    let cam = camera(Vec3::new(0.5, 2.0, 1.5), Vec3::new(-1.0, 0.8, -2.0));
    let o = SolveOptions {
        spp: 4,
        ..options(Basis::Lehtinen, TransferKind::Gather, DirectMode::Pixel)
    };
    let (plain, _) = solve_and_render(gpu(), &room, &cam, &o).unwrap();
    assert!(plain.radiance.iter().any(|p| p[0] > 0.0));
    // A uniform sky, and a map with a sun whose draws are shadow rays the walls all stop.
    let sun = map_environment(
        sun_map(64, 32, 1.0, 1000.0, (20, 8), 2),
        Vec3::ONE,
        0.0,
        gpurad::scene::environment::DEFAULT_DRAWS,
    );
    for env in [Environment::uniform(Vec3::splat(10.0)).unwrap(), sun] {
        let lit = with_environment(room.clone(), env);
        let (with_sky, _) = solve_and_render(gpu(), &lit, &cam, &o).unwrap();
        assert_eq!(plain.radiance, with_sky.radiance);
    }
}

#[test]
fn a_hidden_environment_lights_the_scene_and_leaves_the_background_black() {
    // --environment-visible off: the solid is lit as before, the sky pixels are 0.
    let rho = Vec3::splat(0.5);
    let mut env = Environment::uniform(Vec3::ONE).unwrap();
    env.visible = false;
    let scene = with_environment(cube(rho), env);
    let cam = camera(Vec3::new(3.0, 2.5, 4.0), Vec3::ZERO);
    let o = options(Basis::Lehtinen, TransferKind::Gather, DirectMode::Pixel);
    let (img, _) = solve_and_render(gpu(), &scene, &cam, &o).unwrap();
    let px = classify(&cam, &img, DVec3::splat(-1.0), DVec3::splat(1.0));
    for (i, hit) in px {
        if img.gap_fraction[i] > 0.0 {
            continue;
        }
        if hit {
            assert!(rel(img.radiance[i], rho) < 1e-4, "{:?}", img.radiance[i]);
        } else {
            assert_eq!(img.radiance[i], [0.0; 3]);
        }
    }
}

/// A `w` x `h` map of radiance `sky` with a `size` x `size` block of texels of radiance
/// `sun` from texel (`col`, `row`).
fn sun_map(
    w: u32,
    h: u32,
    sky: f32,
    sun: f32,
    (col, row): (u32, u32),
    size: u32,
) -> EnvironmentMap {
    EnvironmentMap {
        width: w,
        height: h,
        texels: (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let inside = (col..col + size).contains(&x) && (row..row + size).contains(&y);
                [if inside { sun } else { sky }; 3]
            })
            .collect(),
    }
}

/// The irradiance on an up-facing plane under `sun_map`'s map, the sun above the horizon:
/// pi sky + (sun - sky) x the integral of cos over the block, dphi (sin^2 t1 - sin^2 t0) / 2
/// per texel row (theta from the zenith; the light reads each texel's radiance over the
/// whole texel, wgsl/shared/environment.wgsl `environment_texel_radiance`).
fn sun_map_irradiance(w: u32, h: u32, sky: f64, sun: f64, row: u32, size: u32) -> f64 {
    let pi = std::f64::consts::PI;
    let dphi = 2.0 * pi / w as f64;
    let block: f64 = (row..row + size)
        .map(|y| {
            let (t0, t1) = (y as f64 * pi / h as f64, (y + 1) as f64 * pi / h as f64);
            size as f64 * dphi * (t1.sin().powi(2) - t0.sin().powi(2)) / 2.0
        })
        .sum();
    pi * sky + (sun - sky) * block
}

/// (mean, 10th and 90th percentile) of the floor pixels' red radiance over `expect`, in
/// pixel mode with `nee` rays per sample for the environment's direct light (0: from the
/// basis) and `spp` samples.
fn floor_spread(scene: &Scene, expect: f64, nee: u32, spp: u32) -> (f64, f64, f64, usize) {
    let cam = floor_camera();
    let o = SolveOptions {
        nee,
        spp,
        ..options(Basis::Lehtinen, TransferKind::Gather, DirectMode::Pixel)
    };
    let (img, _) = solve_and_render(gpu(), scene, &cam, &o).unwrap();
    let mut r: Vec<f64> = floor_pixels(&cam, &img)
        .into_iter()
        .map(|i| img.radiance[i][0] as f64 / expect)
        .collect();
    r.sort_by(f64::total_cmp);
    let mean = r.iter().sum::<f64>() / r.len() as f64;
    (mean, r[r.len() / 10], r[r.len() * 9 / 10], r.len())
}

#[test]
fn a_small_bright_sun_in_the_map_is_found_by_the_draws_from_it() {
    // A sky of radiance 0.05 and a sun of 2,000 over 2 x 2 texels of a 256 x 128 map
    // (1.4 degrees across, 46 degrees from the zenith): on the floor the sun gives 94% of
    // the irradiance. 16 gather rays per element find it with probability about 1e-4
    // each, so without draws almost every element misses it and a few take it all; with
    // draws from the map (multiple importance sampling) every element sees it.
    let (w, h, row, size) = (256u32, 128u32, 32u32, 2u32);
    let (sky, sun) = (0.05f32, 2000.0f32);
    let rho = 0.5;
    let expect =
        rho * sun_map_irradiance(w, h, sky as f64, sun as f64, row, size) / std::f64::consts::PI;
    let lit = |draws: u32| {
        let env = map_environment(
            sun_map(w, h, sky, sun, (100, row), size),
            Vec3::ONE,
            0.0,
            draws,
        );
        with_environment(floor(Vec3::splat(rho as f32)), env)
    };
    // The elements' light, seen through the basis (--nee 0).
    let (mean, p10, p90, n) = floor_spread(&lit(32), expect, 0, 1);
    let (mean0, p10_0, p90_0, _) = floor_spread(&lit(0), expect, 0, 1);
    eprintln!(
        "sun in the map, {n} floor pixels / expected {expect:.4}, through the basis: with 32 \
         draws mean {mean:.4}, 10th-90th percentile {p10:.3}-{p90:.3}; gather rays alone \
         mean {mean0:.4}, {p10_0:.3}-{p90_0:.3}"
    );
    assert!((mean - 1.0).abs() < 0.02, "mean {mean}");
    // Measured 0.989-1.009 (16 gather rays and 32 draws per element).
    assert!(p10 > 0.95 && p90 < 1.05, "spread {p10}-{p90}");
    // Without the draws the 10th percentile has no sun (the sky's 6% alone).
    assert!(p10_0 < 0.2, "gather rays alone: 10th percentile {p10_0}");
    // Per pixel (--nee 8: 8 cosine rays and 8 draws a sample, 4 samples), the basis's
    // estimate taken out: unbiased too. 85% of the draws' weight is the sun's, so a pixel's
    // 32 draws find it about 27 times.
    let (mean, p10, p90, _) = floor_spread(&lit(32), expect, 8, 4);
    eprintln!("per pixel: mean {mean:.4}, 10th-90th percentile {p10:.3}-{p90:.3}");
    assert!((mean - 1.0).abs() < 0.02, "per pixel: mean {mean}");
    // Measured 0.962-1.030.
    assert!(p10 > 0.9 && p90 < 1.1, "per pixel: spread {p10}-{p90}");
}

#[test]
fn a_sun_in_the_map_casts_sharp_shadows_per_pixel() {
    // The same sun over the floor, the map turned 50 degrees, a box floating above it. Per
    // pixel (--nee 8) a floor point whose line to the sun the box clearly blocks gets the
    // sky alone (under 6% of the open floor, less where the box hides sky too), and one
    // clearly in the open gets the whole; through the basis (--nee 0) the shadow is the
    // elements' blur. A turn the wrong way would put the shadow elsewhere.
    let (w, h, row, size) = (256u32, 128u32, 32u32, 2u32);
    let turn = 50.0f32;
    let env = map_environment(
        sun_map(w, h, 0.05, 2000.0, (100, row), size),
        Vec3::ONE,
        turn,
        gpurad::scene::environment::DEFAULT_DRAWS,
    );
    let mut scene = floor(Vec3::splat(0.5));
    let boxed = cube(Vec3::splat(0.5));
    let lift = Vec3::new(0.0, 1.3, 0.0);
    let k = scene.material_ids.len();
    scene
        .positions
        .extend(boxed.positions.iter().map(|p| *p * 0.5 + lift));
    scene.normals.extend(&boxed.normals);
    scene.uv_base.extend(&boxed.uv_base);
    scene.uv_emissive.extend(&boxed.uv_emissive);
    scene.colors.extend(&boxed.colors);
    scene
        .material_ids
        .extend(boxed.material_ids.iter().map(|_| 0));
    assert!(scene.material_ids.len() == k + 12);
    let scene = with_environment(scene, env);
    // The sun block's centre direction (its texels 100-101 x 32-33) in the map, turned
    // counter-clockwise about +Y as seen from above: (x, z) -> (c x + s z, -s x + c z).
    let pi = std::f64::consts::PI;
    let (a, theta) = ((101.0 / w as f64 - 0.5) * 2.0 * pi, 33.0 / h as f64 * pi);
    let m = DVec3::new(a.sin() * theta.sin(), theta.cos(), -a.cos() * theta.sin());
    let (s, c) = (turn as f64).to_radians().sin_cos();
    let sun = DVec3::new(c * m.x + s * m.z, m.y, -s * m.x + c * m.z);
    let cam = floor_camera();
    let (lo, hi) = (DVec3::new(-0.5, 0.8, -0.5), DVec3::new(0.5, 1.8, 0.5));
    let open = rho_sun_sky(w, h, row, size);
    for (nee, spp) in [(8, 4), (0, 4)] {
        let o = SolveOptions {
            nee,
            spp,
            width: 64,
            height: 64,
            ..options(Basis::Lehtinen, TransferKind::Gather, DirectMode::Pixel)
        };
        let (img, _) = solve_and_render(gpu(), &scene, &cam, &o).unwrap();
        let (mut shade, mut lit) = (Vec::new(), Vec::new());
        for i in 0..img.radiance.len() {
            let d = common::pixel_centre_dir(&cam, img.width, img.height, i);
            let o = cam.eye.as_dvec3();
            // Clear of the box in the image too (a pixel's samples are jittered across it).
            let g = DVec3::splat(0.1);
            if d.y >= 0.0 || box_hit(o, d, lo - g, hi + g).is_some() {
                continue;
            }
            let p = o + d * (-o.y / d.y);
            if p.x.abs() > 2.9 || p.z.abs() > 2.9 {
                continue;
            }
            // The sun is 1.4 degrees across: a margin for its penumbra and the pixel.
            let m = DVec3::splat(0.15);
            let v = img.radiance[i][0] as f64 / open;
            match (
                box_hit(p, sun, lo + m, hi - m),
                box_hit(p, sun, lo - m, hi + m),
            ) {
                (Some(_), _) => shade.push(v),
                (None, None) => lit.push(v),
                _ => {}
            }
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let worst_shade = shade.iter().cloned().fold(0.0, f64::max);
        let worst_lit = lit.iter().cloned().fold(f64::INFINITY, f64::min);
        eprintln!(
            "--nee {nee}: {} shadowed pixels, mean {:.3}, brightest {worst_shade:.3}; {} open, \
             mean {:.3}, darkest {worst_lit:.3} (of the open floor's radiance)",
            shade.len(),
            mean(&shade),
            lit.len(),
            mean(&lit)
        );
        assert!(
            shade.len() > 40 && lit.len() > 1000,
            "{} {}",
            shade.len(),
            lit.len()
        );
        if nee > 0 {
            assert!(worst_shade < 0.1, "a shadowed pixel at {worst_shade}");
            assert!(worst_lit > 0.8, "an open pixel at {worst_lit}");
        } else {
            // The basis blurs the shadow over its elements (600 on the floor and box).
            assert!(
                worst_shade > 0.1,
                "the basis's shadow is sharp: {worst_shade}"
            );
        }
    }
}

/// The open floor's radiance (albedo 0.5) under `sun_map`'s sky of 0.05 and sun of 2,000.
fn rho_sun_sky(w: u32, h: u32, row: u32, size: u32) -> f64 {
    0.5 * sun_map_irradiance(w, h, 0.05, 2000.0, row, size) / std::f64::consts::PI
}

#[test]
fn many_draws_a_site_through_a_deep_tree_keep_their_light() {
    // The sun map over the floor, under a canopy of 100,000 small triangles (they stop
    // about 60 % of the light): a shadow ray to the sky walks many nodes of the tree. 1,024
    // draws per element in one invocation take more loop iterations than llvmpipe runs
    // (65,535, then every loop ends and the draws after the cut add nothing: 0.080 against
    // 0.163 with 32 draws, measured before src/solve/environment.rs ran a site's rays as
    // dispatches of 16). --nee 256 (256 cosine rays and 256 draws a pixel sample) is
    // checked the same way. Each estimate is unbiased, so many rays must give the mean of
    // few.
    let (w, h, row, size) = (256u32, 128u32, 32u32, 2u32);
    let lit = |draws: u32| {
        let env = map_environment(
            sun_map(w, h, 0.05, 2000.0, (100, row), size),
            Vec3::ONE,
            0.0,
            draws,
        );
        let mut s = floor(Vec3::splat(0.5));
        common::add_canopy(&mut s, 100_000, FLOOR * 1.5, (1.0, 2.0), 0.02);
        with_environment(s, env)
    };
    let expect = 1.0;
    let (few, _, _, n) = floor_spread(&lit(32), expect, 0, 1);
    let (many, _, _, _) = floor_spread(&lit(1024), expect, 0, 1);
    let (few_px, _, _, _) = floor_spread(&lit(32), expect, 8, 4);
    let (many_px, _, _, _) = floor_spread(&lit(32), expect, 256, 1);
    eprintln!(
        "under the canopy, {n} floor pixels: through the basis 32 draws {few:.4}, 1,024 draws \
         {many:.4}; per pixel --nee 8 {few_px:.4}, --nee 256 {many_px:.4}"
    );
    assert!(
        (many / few - 1.0).abs() < 0.02,
        "1,024 draws: {many} against {few}"
    );
    assert!(
        (many_px / few_px - 1.0).abs() < 0.02,
        "--nee 256: {many_px} against {few_px}"
    );
}
