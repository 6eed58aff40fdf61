//! The emission vector (method.md M5) on lavapipe: the sphere-disk scene's direct term
//! beta mu max(0, sin zeta) on the sphere and beta mu / 0 on the disk outside / inside the
//! sphere's shadow (method.md M8), emitters' pi L_e, and point and spot lights against a
//! CPU twin with brute-force shadow rays.

mod common;

use common::{brute_closest, gpu};
use gpurad::gpu_scene::flatten;
use gpurad::scene::{LightKind, Scene};
use gpurad::solve::centroids::{CentroidSampler, Site};

fn run(scene: &Scene, n: u32) -> (Vec<Site>, Vec<[f32; 4]>, Vec<[f32; 4]>) {
    common::emission_at_sites(scene, n, 21)
}

fn load(name: &str) -> Scene {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    gpurad::scene::load(&root.join("scenes").join(name), &Default::default()).unwrap()
}

#[test]
fn sphere_disk_direct_term_is_beta_mu_sin_zeta() {
    let (sites, eps, _) = run(&load("sphere_disk.gltf"), 6000);
    let bm = 0.9 * 0.9;
    let (mut on_sphere, mut lit_disk, mut shadow_disk) = (0, 0, 0);
    let mut worst = 0.0f64;
    for (s, e) in sites.iter().zip(&eps) {
        let p = s.position.map(|x| x as f64);
        let r = (p[0] * p[0] + (p[1] - 20.0).powi(2) + p[2] * p[2]).sqrt();
        let expected = if (r - 5.0).abs() < 0.05 {
            on_sphere += 1;
            // Latitude from the position on the sphere (zeta = 90 deg at the top).
            bm * ((p[1] - 20.0) / r).max(0.0)
        } else {
            assert!(
                p[1].abs() < 1e-4,
                "site neither on the sphere nor the disk: {p:?}"
            );
            let u = (p[0] * p[0] + p[2] * p[2]).sqrt();
            if (u - 5.0).abs() < 0.15 {
                continue; // the shadow edge of the tessellated sphere
            }
            if u > 5.0 {
                lit_disk += 1;
                bm
            } else {
                shadow_disk += 1;
                0.0
            }
        };
        for (k, &ek) in e.iter().take(3).enumerate() {
            let err = (ek as f64 - expected).abs();
            worst = worst.max(err);
            assert!(
                err < 0.01,
                "site {p:?} channel {k}: epsilon {ek} vs beta mu sin zeta = {expected}"
            );
        }
    }
    eprintln!(
        "sphere {on_sphere}, lit disk {lit_disk}, shadowed disk {shadow_disk} sites; worst |error| {worst:.2e}"
    );
    assert!(on_sphere > 50 && lit_disk > 1000 && shadow_disk > 10);
}

#[test]
fn emitters_give_pi_times_their_radiance() {
    let scene = load("cornell_box.gltf");
    let (sites, eps, direct) = run(&scene, 4000);
    let mut emitters = 0;
    for ((s, e), d) in sites.iter().zip(&eps).zip(&direct) {
        assert_eq!(d[..3], [0.0; 3], "no punctual lights in the Cornell box");
        let m = &scene.materials[scene.material_ids[s.tri as usize] as usize];
        let expected = m.emissive * std::f32::consts::PI;
        for k in 0..3 {
            assert!(
                (e[k] - expected[k]).abs() <= 1e-4 * (1.0 + expected[k]),
                "epsilon {e:?} vs {expected}"
            );
        }
        emitters += (m.emissive.x > 0.0) as usize;
    }
    assert!(emitters > 0);
}

#[test]
fn point_and_spot_lights_match_a_cpu_twin_with_brute_force_shadows() {
    let scene = load("textured_room.gltf");
    assert!(
        scene
            .lights
            .iter()
            .any(|l| matches!(l.kind, LightKind::Spot { .. }))
    );
    assert!(scene.lights.iter().any(|l| l.kind == LightKind::Point));
    let (sites, _, direct) = run(&scene, 1500);
    let positions = flatten(&scene.positions);
    let mut lit = 0;
    for (s, d) in sites.iter().zip(&direct) {
        let p = glam::Vec3::from(s.position).as_dvec3();
        let n = glam::Vec3::from(s.normal).as_dvec3();
        let t = s.tri as usize;
        let mut ng = (scene.positions[3 * t + 1] - scene.positions[3 * t])
            .cross(scene.positions[3 * t + 2] - scene.positions[3 * t])
            .normalize()
            .as_dvec3();
        if s.face == 1 {
            ng = -ng;
        }
        let mut expected = glam::DVec3::ZERO;
        for l in &scene.lights {
            let v = l.position.as_dvec3() - p;
            let dist = v.length();
            let dir = v / dist;
            let cosine = n.dot(dir);
            if cosine <= 0.0 || ng.dot(dir) <= 0.0 {
                continue;
            }
            let mut e = (l.color * l.intensity).as_dvec3() / (dist * dist);
            if let Some(range) = l.range {
                let w = (1.0 - (dist / range as f64).powi(4)).clamp(0.0, 1.0);
                e *= w * w;
            }
            if let LightKind::Spot {
                inner_cone_angle,
                outer_cone_angle,
            } = l.kind
            {
                let cd = l.direction.as_dvec3().normalize().dot(-dir);
                let (ci, co) = (
                    (inner_cone_angle as f64).cos(),
                    (outer_cone_angle as f64).cos(),
                );
                let x = ((cd - co) / (ci - co).max(1e-4)).clamp(0.0, 1.0);
                e *= x * x;
            }
            // Visibility: brute force from just off the face to just short of the light.
            let o = p + ng * 1e-4;
            if brute_closest(
                &positions,
                o.to_array(),
                dir.to_array(),
                0.0,
                dist * (1.0 - 1e-4),
            )
            .is_none()
            {
                expected += e * cosine;
            }
        }
        let got = glam::Vec3::new(d[0], d[1], d[2]).as_dvec3();
        let err = (got - expected).abs().max_element();
        assert!(
            err <= 1e-3 * (1.0 + expected.max_element()),
            "site {p:?}: direct irradiance {got} vs {expected}"
        );
        lit += (expected.max_element() > 0.0) as usize;
    }
    assert!(lit > 100, "too few lit sites ({lit})");
}

#[test]
fn next_event_estimation_matches_a_quadrature_of_the_emitters() {
    // The Cornell box's ceiling light seen from sites all over the box (the blocks shadow
    // part of it): the GPU's stratified shadow-ray estimate of the direct irradiance
    // against a CPU midpoint quadrature over every emissive triangle (an area-preserving
    // grid of 48 x 48 cells each) with brute-force visibility.
    let scene = load("cornell_box.gltf");
    let g = gpu();
    let (gs, mats, bvh) = common::uploaded(&scene);
    let n = 160u32;
    let (sites, _) = CentroidSampler::new(g)
        .unwrap()
        .sample(g, &gs, &mats, n, 5)
        .unwrap();
    let nee = gpurad::solve::nee::EmitterSampler::new(g).unwrap();
    let cdf = nee.cdf(g, &gs, &mats).unwrap();
    let samples = 2048u32;
    let got: Vec<[f32; 4]> = g
        .read(
            &nee.irradiance(g, &bvh, &gs, &mats, &cdf, &sites, samples, 7, (0, 1))
                .unwrap(),
            n as usize,
        )
        .unwrap();
    // A pixel's shaded samples share one pattern: 16 calls of 128 rays, slots 0 to 15, draw
    // exactly the 2,048 points of the one call above, so their mean is its estimate up to
    // the order of the float sums.
    let mut split = vec![[0.0f64; 3]; n as usize];
    for slot in 0..16 {
        let part: Vec<[f32; 4]> = g
            .read(
                &nee.irradiance(g, &bvh, &gs, &mats, &cdf, &sites, 128, 7, (slot, 16))
                    .unwrap(),
                n as usize,
            )
            .unwrap();
        for (acc, p) in split.iter_mut().zip(&part) {
            for c in 0..3 {
                acc[c] += p[c] as f64 / 16.0;
            }
        }
    }
    let peak = got
        .iter()
        .map(|e| e[0].max(e[1]).max(e[2]))
        .fold(0.0f32, f32::max) as f64;
    for (a, b) in split.iter().zip(&got) {
        for c in 0..3 {
            assert!(
                (a[c] - b[c] as f64).abs() <= 1e-5 * peak,
                "16 slots of 128 rays give {a:?}, one call of 2048 {b:?}"
            );
        }
    }
    let host: Vec<Site> = g.read(&sites.buffer, n as usize).unwrap();
    let positions = flatten(&scene.positions);
    let tri =
        |t: usize| -> [glam::DVec3; 3] { [0, 1, 2].map(|k| scene.positions[3 * t + k].as_dvec3()) };
    let emitters: Vec<usize> = (0..scene.triangle_count())
        .filter(|&t| scene.materials[scene.material_ids[t] as usize].emissive != glam::Vec3::ZERO)
        .collect();
    assert!(!emitters.is_empty());
    let k = 10;
    let (mut sum_gpu, mut sum_cpu, mut errs) = (0.0f64, 0.0f64, Vec::new());
    for (s, e) in host.iter().zip(&got) {
        let x = glam::Vec3::from(s.position).as_dvec3();
        let nx = glam::Vec3::from(s.normal).as_dvec3();
        let o = x + nx * 1e-4;
        let mut reference = 0.0f64;
        for &t in &emitters {
            let v = tri(t);
            let ng = (v[1] - v[0]).cross(v[2] - v[0]);
            let ny = ng.normalize();
            let le = scene.materials[scene.material_ids[t] as usize].emissive.x as f64;
            for (y, da) in midpoint_grid(v, k) {
                let d = y - x;
                let d2 = d.length_squared();
                let dir = d / d2.sqrt();
                let (cx, cy) = (nx.dot(dir), -ny.dot(dir));
                if cx <= 0.0 || cy <= 0.0 {
                    continue;
                }
                let to = y + ny * 1e-4;
                let span = to - o;
                let blocked = brute_closest(
                    &positions,
                    o.to_array(),
                    span.normalize().to_array(),
                    0.0,
                    span.length() * (1.0 - 1e-6),
                )
                .is_some();
                if !blocked {
                    reference += le * cx * cy / d2 * da;
                }
            }
        }
        let est = e[0] as f64;
        sum_gpu += est;
        sum_cpu += reference;
        if reference > 0.05 {
            errs.push((est / reference - 1.0).abs());
        }
    }
    errs.sort_by(f64::total_cmp);
    let median = errs[errs.len() / 2];
    eprintln!(
        "next-event estimation, {n} sites x {samples} rays: total {sum_gpu:.3} vs quadrature {sum_cpu:.3}, median relative error {median:.4} over {} lit sites",
        errs.len()
    );
    assert!(errs.len() > n as usize / 3, "most sites see the light");
    assert!(
        (sum_gpu / sum_cpu - 1.0).abs() < 0.02,
        "{sum_gpu} vs {sum_cpu}"
    );
    assert!(median < 0.03, "median relative error {median}");
}

/// Form factor from a point to a parallel rectangle [0, a] x [0, b] at height c above a
/// corner (the closed form in Howell's catalogue of configuration factors), extended by the signed sum of
/// four such rectangles to a point at (x, z) under a rectangle [x0, x1] x [z0, z1].
fn parallel_rectangle_form_factor(
    x: f64,
    z: f64,
    (x0, x1, z0, z1): (f64, f64, f64, f64),
    c: f64,
) -> f64 {
    let corner = |a: f64, b: f64| -> f64 {
        // Signed: the sub-rectangle from the point's foot to (a, b).
        let (sa, sb) = (a.signum(), b.signum());
        let (x, y) = (a.abs() / c, b.abs() / c);
        let (px, py) = ((1.0 + x * x).sqrt(), (1.0 + y * y).sqrt());
        sa * sb * (x / px * (y / px).atan() + y / py * (x / py).atan())
            / (2.0 * std::f64::consts::PI)
    };
    corner(x1 - x, z1 - z) - corner(x0 - x, z1 - z) - corner(x1 - x, z0 - z)
        + corner(x0 - x, z0 - z)
}

#[test]
fn gathered_emission_is_the_form_factor_to_the_emitter() {
    // A floor square facing up and an emissive square of radiance L facing down above it
    // (nothing else: rays that miss gather nothing). The emission a floor element's gather
    // rays find is H = pi L F, F the form factor from its site to the emitter, in the
    // mean over M cosine-weighted rays: within the Monte Carlo error of each site.
    use glam::{Vec2, Vec3, Vec4};
    let quad = |y: f32, lo: f32, hi: f32, up: bool| -> Vec<Vec3> {
        let (a, b, c, d) = (
            Vec3::new(lo, y, lo),
            Vec3::new(hi, y, lo),
            Vec3::new(hi, y, hi),
            Vec3::new(lo, y, hi),
        );
        // Counter-clockwise seen from the side the normal points to.
        if up {
            vec![a, d, c, a, c, b]
        } else {
            vec![a, b, c, a, c, d]
        }
    };
    let (c, lum) = (1.5f64, 2.0f32);
    let mut positions = quad(0.0, -2.0, 2.0, true);
    positions.extend(quad(c as f32, -1.0, 1.0, false));
    let normals: Vec<Vec3> = (0..12)
        .map(|i| if i < 6 { Vec3::Y } else { -Vec3::Y })
        .collect();
    let scene = Scene {
        source: "two squares".into(),
        uv_base: vec![Vec2::ZERO; 12],
        uv_emissive: vec![Vec2::ZERO; 12],
        colors: vec![Vec4::ONE; 12],
        normals,
        positions,
        material_ids: vec![0, 0, 1, 1],
        materials: vec![
            gpurad::scene::Material::default(),
            gpurad::scene::Material {
                name: "light".into(),
                emissive: Vec3::splat(lum),
                ..Default::default()
            },
        ],
        ..Default::default()
    };
    let g = gpu();
    let (gs, mats, bvh) = common::uploaded(&scene);
    let n = 400;
    let (sites, _) = CentroidSampler::new(g)
        .unwrap()
        .sample(g, &gs, &mats, n, 3)
        .unwrap();
    let m = 1024;
    let h = gpurad::solve::transfer::GatherTransfer::new(g)
        .unwrap()
        .emission(g, &bvh, &gs, &mats, &sites, m, 9)
        .unwrap();
    let h: Vec<[f32; 4]> = g.read(&h.emitted, n as usize).unwrap();
    let sites: Vec<Site> = g.read(&sites.buffer, n as usize).unwrap();
    let (mut floor, mut worst_sigma, mut bias, mut sigma2) = (0, 0.0f64, 0.0f64, 0.0f64);
    for (s, h) in sites.iter().zip(&h) {
        if s.normal[1] < 0.0 {
            // On the emitter, facing down into nothing.
            assert_eq!(h[..3], [0.0; 3], "an emitter site gathered light");
            continue;
        }
        floor += 1;
        let f = parallel_rectangle_form_factor(
            s.position[0] as f64,
            s.position[2] as f64,
            (-1.0, 1.0, -1.0, 1.0),
            c,
        );
        let expected = std::f64::consts::PI * lum as f64 * f;
        // The mean of M Bernoulli(F) hits, times pi L.
        let sigma = std::f64::consts::PI * lum as f64 * (f * (1.0 - f) / m as f64).sqrt();
        for &hk in &h[..3] {
            worst_sigma = worst_sigma.max((hk as f64 - expected).abs() / sigma);
        }
        bias += h[0] as f64 - expected;
        sigma2 += sigma * sigma;
    }
    let bias_sigmas = bias / sigma2.sqrt();
    eprintln!(
        "gathered emission on {floor} floor sites: worst {worst_sigma:.2} sigma, summed error {bias_sigmas:.2} sigma"
    );
    assert!(floor > 300, "{floor} floor sites");
    assert!(worst_sigma < 5.0, "a site is {worst_sigma} sigma off");
    assert!(bias_sigmas.abs() < 4.0, "biased: {bias_sigmas} sigma");
}

/// CPU twin of wgsl/nee.wgsl `projected_solid_angle`, in f64: the triangle `v` clipped to the
/// half-space above x's tangent plane, then Lambert's polygon formula.
fn projected_solid_angle(x: glam::DVec3, n: glam::DVec3, v: [glam::DVec3; 3]) -> f64 {
    let mut p = Vec::new();
    for i in 0..3 {
        let (a, b) = (v[i] - x, v[(i + 1) % 3] - x);
        let (da, db) = (a.dot(n), b.dot(n));
        if da > 0.0 {
            p.push(a);
        }
        if (da > 0.0) != (db > 0.0) {
            p.push(a + (b - a) * (da / (da - db)));
        }
    }
    if p.len() < 3 {
        return 0.0;
    }
    let mut sum = 0.0;
    for i in 0..p.len() {
        let (a, b) = (p[i].normalize(), p[(i + 1) % p.len()].normalize());
        let c = a.cross(b);
        let s = c.length();
        if s > 0.0 {
            sum += s.atan2(a.dot(b)) * c.dot(n) / s;
        }
    }
    0.5 * sum.abs()
}

/// The midpoints of a k x k area-preserving grid of triangle `v` (r1 = sqrt of the first
/// coordinate), each with its cell's area: the midpoint rule over the triangle.
fn midpoint_grid(v: [glam::DVec3; 3], k: usize) -> impl Iterator<Item = (glam::DVec3, f64)> {
    let [a, b, c] = v;
    let cell = 0.5 * (b - a).cross(c - a).length() / (k * k) as f64;
    (0..k * k).map(move |ij| {
        let (i, j) = (ij / k, ij % k);
        let r1 = ((i as f64 + 0.5) / k as f64).sqrt();
        let r2 = (j as f64 + 0.5) / k as f64;
        (a * (1.0 - r1) + b * (r1 * (1.0 - r2)) + c * (r1 * r2), cell)
    })
}

/// The same integral by brute force: the midpoint rule (`midpoint_grid`) of
/// max(0, n . w) |cos_y| / d^2 dA.
fn projected_solid_angle_quadrature(
    x: glam::DVec3,
    n: glam::DVec3,
    v: [glam::DVec3; 3],
    k: usize,
) -> f64 {
    let ny = (v[1] - v[0]).cross(v[2] - v[0]).normalize();
    midpoint_grid(v, k)
        .map(|(y, da)| {
            let d = y - x;
            let d2 = d.length_squared();
            let w = d / d2.sqrt();
            n.dot(w).max(0.0) * ny.dot(w).abs() / d2 * da
        })
        .sum()
}

/// A floor and a double-sided emissive triangle standing through it (its lower part under
/// the floor, below every floor site's horizon), nothing else; radiance (2, 1, 0.5), times
/// an emissive texture of sRGB 128 grey with `textured`.
fn standing_emitter(textured: bool) -> (Scene, [glam::Vec3; 3]) {
    use glam::Vec3;
    let mut scene = load("cornell_box.gltf");
    let floor = [
        Vec3::new(-10.0, 0.0, -10.0),
        Vec3::new(-10.0, 0.0, 10.0),
        Vec3::new(10.0, 0.0, 10.0),
        Vec3::new(-10.0, 0.0, -10.0),
        Vec3::new(10.0, 0.0, 10.0),
        Vec3::new(10.0, 0.0, -10.0),
    ];
    let light = [
        Vec3::new(-2.0, -1.0, 0.5),
        Vec3::new(2.5, -1.0, -0.5),
        Vec3::new(0.3, 3.0, 0.2),
    ];
    scene.positions = floor.iter().chain(&light).copied().collect();
    scene.normals = vec![Vec3::Y; 6];
    let ln = (light[1] - light[0]).cross(light[2] - light[0]).normalize();
    scene.normals.extend([ln; 3]);
    scene.uv_base = vec![glam::Vec2::ZERO; 9];
    scene.uv_emissive = vec![glam::Vec2::splat(0.5); 9];
    scene.colors = vec![glam::Vec4::ONE; 9];
    scene.material_ids = vec![0, 0, 1];
    scene.textures = vec![gpurad::scene::Texture {
        name: "grey".into(),
        width: 1,
        height: 1,
        rgba8: vec![128, 128, 128, 255],
        wrap_s: Default::default(),
        wrap_t: Default::default(),
        nearest: true,
    }];
    scene.materials = vec![
        gpurad::scene::Material::default(),
        gpurad::scene::Material {
            emissive: Vec3::new(2.0, 1.0, 0.5),
            emissive_texture: textured.then_some(gpurad::scene::TextureRef {
                texture: 0,
                transform: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            }),
            double_sided: true,
            ..Default::default()
        },
    ];
    scene.lights.clear();
    (scene, light)
}

/// The standing emitter's sites (400, on the floor and the emitter) and the next-event
/// estimate there for each `(rays, slots)`: the mean of `slots` calls of `rays` shadow rays
/// each, the slots of one stratified pattern.
fn standing_emitter_nee(scene: &Scene, calls: &[(u32, u32)]) -> (Vec<Site>, Vec<Vec<[f32; 4]>>) {
    let (gs, mats, bvh) = common::uploaded(scene);
    common::nee_at_sites((&gs, &mats, &bvh), 400, 9, calls)
}

#[test]
fn next_event_estimation_is_exact_where_nothing_shadows_the_emitter() {
    // Every shadow ray that can reach the standing emitter does, so the control variate's
    // estimate (wgsl/nee.wgsl) is the closed-form unshadowed irradiance whatever the rays,
    // even with one a site, while the plain estimate with one ray is off by tens of per
    // cent (it fails this test: checked by turning the control variate off).
    use glam::DVec3;
    let (scene, light) = standing_emitter(false);
    let (host, estimates) = standing_emitter_nee(&scene, &[(1, 1), (4, 1)]);
    let v = light.map(|p| p.as_dvec3());
    let (mut checked, mut clipped, mut worst_formula, mut worst_gpu) = (0, 0, 0.0f64, 0.0f64);
    let (mut on_emitter, mut worst_self) = (0, 0.0f32);
    for (&rays, got) in [1u32, 4].iter().zip(&estimates) {
        for (s, e) in host.iter().zip(got) {
            if s.tri == 2 {
                // On the emitter itself (both faces: it is double-sided), which sees none of
                // its own light. The closed form once gave these pi x its radiance wherever
                // rounding put the site a hair off the plane (CornellBox-Original's light
                // rendered at 2 L_e).
                let worst = e[0].abs().max(e[1].abs()).max(e[2].abs());
                worst_self = worst_self.max(worst);
                assert!(worst <= 1e-3, "{rays} rays, a site on the emitter: {e:?}");
                on_emitter += 1;
                continue;
            }
            let x = glam::Vec3::from(s.position).as_dvec3();
            let nx = glam::Vec3::from(s.normal).as_dvec3();
            let psa = projected_solid_angle(x, nx, v);
            let expected = DVec3::new(2.0, 1.0, 0.5) * psa;
            let got = DVec3::new(e[0] as f64, e[1] as f64, e[2] as f64);
            // f32 against f64: the formula's edge terms cancel for a far, small emitter.
            let err = (got - expected).abs().max_element() / expected.max_element();
            worst_gpu = worst_gpu.max(err);
            assert!(
                err <= 2e-3,
                "{rays} rays at {x:?}: {got} against {expected}"
            );
            if rays == 1 {
                checked += 1;
                clipped += v.iter().any(|c| (*c - x).dot(nx) <= 0.0) as usize;
                // The formula against brute force, at a tenth of the sites.
                if checked % 10 == 0 {
                    let q = projected_solid_angle_quadrature(x, nx, v, 400);
                    worst_formula = worst_formula.max((psa - q).abs() / q.max(1e-9));
                }
            }
        }
    }
    println!(
        "{checked} floor sites, {clipped} with the emitter clipped by their horizon; GPU against \
         the f64 closed form {worst_gpu:.2e} at worst, the closed form against quadrature \
         {worst_formula:.2e}"
    );
    println!("{on_emitter} estimates on the emitter, {worst_self:.2e} at most");
    assert!(
        checked > 300 && clipped == checked,
        "{checked} sites, {clipped} clipped"
    );
    assert!(on_emitter > 20, "{on_emitter} estimates on the emitter");
    assert!(
        worst_formula < 2e-3,
        "closed form against quadrature: {worst_formula:e}"
    );
}

#[test]
fn next_event_estimation_with_a_textured_emitter_samples_without_the_closed_form() {
    // The closed form takes an emitter's radiance as its material's factor: with an emissive
    // texture the estimate must not use it (wgsl/emitter_power.wgsl flags the texture). The
    // texture here is sRGB 128 grey, 0.2159 of the factor: the closed form used by mistake
    // would give 4.6x the light, as exactly as in the test above. 4,096 rays a site, in 16
    // calls of 256.
    let (scene, light) = standing_emitter(true);
    let (host, estimates) = standing_emitter_nee(&scene, &[(256, 16)]);
    let v = light.map(|p| p.as_dvec3());
    let grey = ((128.0 / 255.0 + 0.055) / 1.055f64).powf(2.4);
    let (mut sum_got, mut sum_expected, mut worst) = (0.0f64, 0.0f64, 0.0f64);
    for (s, e) in host.iter().zip(&estimates[0]) {
        if s.tri == 2 {
            continue;
        }
        let x = glam::Vec3::from(s.position).as_dvec3();
        let nx = glam::Vec3::from(s.normal).as_dvec3();
        let expected = 2.0 * grey * projected_solid_angle(x, nx, v);
        sum_got += e[0] as f64;
        sum_expected += expected;
        worst = worst.max((e[0] as f64 - expected).abs() / expected);
    }
    println!(
        "textured emitter: summed estimate / closed form {:.4}, worst site {worst:.2e}",
        sum_got / sum_expected
    );
    assert!(
        (sum_got / sum_expected - 1.0).abs() < 0.01,
        "{sum_got} against {sum_expected}"
    );
    assert!(worst < 0.05, "a site {worst:e} off");
}

#[test]
fn next_event_estimation_past_the_listed_emitters_samples_without_the_closed_form() {
    // The standing emitter cut into 100 triangles, more than the 64 the closed form lists
    // (wgsl/emitter_power.wgsl): the estimate is the plain one, whose mean over 4,096 rays
    // matches the closed form of all 100; the control variate with the first 64 alone would
    // leave out the other 36 triangles' light in this unshadowed scene. The 4,096 rays run as
    // 16 calls of 256 and as one call: in one invocation they would pass lavapipe's loop
    // limit (65,535 iterations; it gave 0.82 of the light before src/solve/nee.rs split a
    // call's rays into dispatches of NEE_RAYS_PER_DISPATCH).
    let (mut scene, light) = standing_emitter(false);
    let [a, b, c] = light;
    let k = 10;
    let at =
        |i: usize, j: usize| a + (b - a) * (i as f32 / k as f32) + (c - a) * (j as f32 / k as f32);
    let mut parts = Vec::new();
    for i in 0..k {
        for j in 0..k - i {
            parts.push([at(i, j), at(i + 1, j), at(i, j + 1)]);
            if j + 1 < k - i {
                parts.push([at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
    }
    assert_eq!(parts.len(), k * k);
    scene.positions.truncate(6);
    scene.normals.truncate(6);
    let ln = (b - a).cross(c - a).normalize();
    for p in &parts {
        scene.positions.extend(p);
        scene.normals.extend([ln; 3]);
    }
    let tris = scene.positions.len() / 3;
    scene.uv_base = vec![glam::Vec2::ZERO; 3 * tris];
    scene.uv_emissive = vec![glam::Vec2::splat(0.5); 3 * tris];
    scene.colors = vec![glam::Vec4::ONE; 3 * tris];
    scene.material_ids = (0..tris).map(|t| (t >= 2) as u32).collect();
    let calls = [(256, 16), (4096, 1)];
    let (host, estimates) = standing_emitter_nee(&scene, &calls);
    let v = light.map(|p| p.as_dvec3());
    for ((rays, slots), estimate) in calls.iter().zip(&estimates) {
        let (mut sum_got, mut sum_expected) = (0.0f64, 0.0f64);
        for (s, e) in host.iter().zip(estimate) {
            if s.tri >= 2 {
                continue;
            }
            let x = glam::Vec3::from(s.position).as_dvec3();
            let nx = glam::Vec3::from(s.normal).as_dvec3();
            sum_got += e[0] as f64;
            sum_expected += 2.0 * projected_solid_angle(x, nx, v);
        }
        println!(
            "100 emitting triangles, {slots} calls of {rays} rays: summed estimate / closed \
             form {:.4}",
            sum_got / sum_expected
        );
        assert!(
            (sum_got / sum_expected - 1.0).abs() < 0.01,
            "{slots} x {rays} rays: {sum_got} against {sum_expected}"
        );
    }
}

#[test]
fn pixel_sites_seen_from_afar_keep_their_direct_light() {
    // The standing emitter's floor seen from about 1,800 units away through a narrow view:
    // origin + t dir would carry an ULP of the camera's distance (about 1e-4), far more than
    // the few ULPs offset_ray_origin moves a point near the world's origin off its surface,
    // and every shadow ray would start under the floor and hit it. wgsl/hit_sites.wgsl takes
    // the point from its barycentrics, so each floor pixel keeps its direct light: with
    // nothing shadowing the emitter, the next-event estimate is the closed form E_u
    // (`next_event_estimation_is_exact_where_nothing_shadows_the_emitter`), and a pixel is at
    // least albedo E_u / pi (the basis's indirect light adds to it). With origin + t dir,
    // 212 of the 2,304 floor pixels had lost it, down to 0 (checked). The Cornell box's
    // default render showed the same as five dark dots on the tall block.
    use gpurad::solve::pipeline::{Sampling, SolveOptions, Solver};

    let g = gpu();
    let (scene, light) = standing_emitter(false);
    let options = SolveOptions {
        sampling: Sampling::Count(400),
        seed: 5,
        width: 48,
        height: 48,
        ..common::small_solve()
    };
    let target = glam::Vec3::new(0.4, 0.0, 2.5);
    let eye = glam::Vec3::new(900.0, 1200.0, 1000.0);
    let cam = gpurad::trace::Pinhole {
        eye,
        forward: (target - eye).normalize(),
        up: glam::Vec3::Y,
        yfov: 2.0 * (2.0f32 / (target - eye).length()).atan(),
        ortho: None,
    };
    let solver = Solver::new(g).unwrap();
    let solved = solver.solve(g, &scene, &options, &|_| {}).unwrap();
    let (image, _) = solver.render(g, &solved, &cam, &options, &|_| {}).unwrap();
    let albedo = scene.materials[0].base_color.truncate().as_dvec3();
    let v = light.map(|p| p.as_dvec3());
    let (mut floor, mut dark, mut lowest) = (0, 0, f64::INFINITY);
    for (i, px) in image.radiance.iter().enumerate() {
        let d = common::pixel_centre_dir(&cam, options.width, options.height, i);
        let p = eye.as_dvec3() - d * (eye.y as f64 / d.y);
        // Away from the emitter's foot, where E_u changes within a pixel's jitter.
        if p.x.abs() > 10.0
            || p.z.abs() > 10.0
            || (p - v[0]).length().min((p - v[1]).length()) < 0.3
        {
            continue;
        }
        let expected =
            albedo * glam::DVec3::new(2.0, 1.0, 0.5) * projected_solid_angle(p, glam::DVec3::Y, v)
                / std::f64::consts::PI;
        let ratio = px[0] as f64 / expected.x;
        floor += 1;
        lowest = lowest.min(ratio);
        dark += (ratio < 0.9) as usize;
    }
    println!(
        "{floor} floor pixels, {dark} below 0.9 of albedo E_u / pi, the lowest at {lowest:.3}"
    );
    assert!(floor > 1500, "{floor} floor pixels");
    assert_eq!(
        dark, 0,
        "{dark} of {floor} floor pixels lost their direct light"
    );
}

#[test]
fn a_thousand_point_lights_through_a_deep_tree_keep_their_light() {
    // 1,024 point lights over a floor under a canopy of 100,000 small quads: a site's
    // shadow rays, one a light, walk many nodes of the tree each. In one invocation they
    // passed llvmpipe's loop limit (65,535 iterations of all its loops) and the lights after
    // the cut added nothing; the lights now run in ranges of 16 a dispatch
    // (src/solve/emission.rs). The direct light of all of them must be the sum of eight
    // runs of 128.
    let mut scene = Scene {
        materials: vec![gpurad::scene::Material {
            base_color: glam::Vec4::new(0.5, 0.5, 0.5, 1.0),
            ..Default::default()
        }],
        ..Default::default()
    };
    let h = 3.0f32;
    // The floor: |x|, |z| < h at y = 0, facing up.
    let (a, b, c, d) = (
        glam::Vec3::new(-h, 0.0, h),
        glam::Vec3::new(h, 0.0, h),
        glam::Vec3::new(h, 0.0, -h),
        glam::Vec3::new(-h, 0.0, -h),
    );
    for t in [[a, b, c], [a, c, d]] {
        scene.positions.extend(t);
        scene.normals.extend([glam::Vec3::Y; 3]);
        scene.uv_base.extend([glam::Vec2::ZERO; 3]);
        scene.uv_emissive.extend([glam::Vec2::ZERO; 3]);
        scene.colors.extend([glam::Vec4::ONE; 3]);
        scene.material_ids.push(0);
    }
    common::add_canopy(&mut scene, 100_000, 1.5 * h, (1.0, 2.0), 0.02);
    let mut state = 0x9e37_79b9u32;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 17;
        state ^= state << 5;
        state as f32 / u32::MAX as f32
    };
    let lights: Vec<gpurad::scene::Light> = (0..1024)
        .map(|k| gpurad::scene::Light {
            name: format!("light {k}"),
            kind: LightKind::Point,
            color: glam::Vec3::ONE,
            intensity: 1.0,
            range: None,
            position: glam::Vec3::new(
                (next() * 2.0 - 1.0) * h,
                4.0 + next(),
                (next() * 2.0 - 1.0) * h,
            ),
            direction: -glam::Vec3::Y,
        })
        .collect();
    let direct_of = |ls: &[gpurad::scene::Light]| {
        let s = Scene {
            lights: ls.to_vec(),
            ..scene.clone()
        };
        run(&s, 2000).2
    };
    let all = direct_of(&lights);
    let mut parts = vec![[0.0f64; 3]; all.len()];
    for group in lights.chunks(128) {
        for (p, d) in parts.iter_mut().zip(direct_of(group)) {
            for c in 0..3 {
                p[c] += d[c] as f64;
            }
        }
    }
    let (mut worst, mut lit) = (0.0f64, 0);
    for (a, p) in all.iter().zip(&parts) {
        if p[0] > 0.0 {
            lit += 1;
            worst = worst.max((a[0] as f64 / p[0] - 1.0).abs());
        }
    }
    let mean = |v: &mut dyn Iterator<Item = f64>| {
        let (s, k) = v.fold((0.0, 0), |(s, k), x| (s + x, k + 1));
        s / k as f64
    };
    let (ma, mp) = (
        mean(&mut all.iter().map(|a| a[0] as f64)),
        mean(&mut parts.iter().map(|p| p[0])),
    );
    eprintln!(
        "1,024 lights: {lit} lit sites, mean {ma:.5} against the groups' {mp:.5}, worst site off by {worst:.2e}"
    );
    assert!(lit > 500, "{lit} lit sites");
    assert!(worst < 1e-4, "a site's direct light off by {worst}");
}
