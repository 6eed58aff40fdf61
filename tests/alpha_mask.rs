//! glTF alphaMode MASK and BLEND, and KHR_materials_transmission, on lavapipe
//! (wgsl/shared/traverse.wgsl `cut_out`, wgsl/shared/material.wgsl `alpha_coverage`): rays
//! pass through the cut-out texels of a masked quad and stop at the rest, and pass a blended
//! or transmitting quad's translucent texels by chance (closest and any hit, against a CPU
//! twin of its checker texture and of the rays' draws); shadow rays carry the share that
//! passes; sites avoid the cut-outs (wgsl/centroids.wgsl); next-event estimation takes no
//! light from the cut-out part of a masked emitter and its coverage's share from a blended
//! one (wgsl/nee.wgsl); a blended pane renders as glTF's "over" blend and passes its
//! coverage's share of light to both transfer estimators. Transmission is set up to give the
//! blend's coverage through a texture on the other UV set, so it meets the same numbers.
//! Each test also runs the same scene opaque, where the answer differs, so alpha or
//! transmission that is ignored fails it.

mod common;

use common::{Rng, gpu};
use glam::{DVec3, Vec2, Vec3, Vec4};
use gpurad::scene::{AlphaMode, Material, Scene, Texture, TextureRef, Transmission, UvSet, Wrap};
use gpurad::solve::centroids::{CentroidSampler, Site};
use gpurad::trace::{MISS, Ray, RayCaster};

/// Checker cells along each side of the masked quad's texture.
const CELLS: usize = 8;
/// The masked quad's height above the floor, and its half size.
const QUAD_Y: f32 = 1.5;
const HALF: f32 = 1.0;

/// How the checker quad's alpha is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    Opaque,
    /// alphaMode MASK at the default cutoff: the clear texels (alpha 0) are cut out.
    Mask,
    /// alphaMode BLEND: the clear texels have alpha BLEND_ALPHA / 255.
    Blend,
    /// Opaque, with KHR_materials_transmission: a transmission texture (on the emissive UV
    /// set, mirrored) of 0 at the checker's alpha-1 texels and 1 - BLEND_ALPHA / 255 at its
    /// clear ones, so the coverage is the blend's and every expectation is the same.
    Transmission,
}

/// The clear texels' alpha under BLEND (0 otherwise), and the coverage it decodes to on the
/// GPU (unpack4x8unorm).
const BLEND_ALPHA: u8 = 64;
const BLEND_COVERAGE: f32 = BLEND_ALPHA as f32 / 255.0;

/// A 6 x 6 floor at y = 0 (triangles 0, 1) and above it a 2 x 2 double-sided quad at
/// y = QUAD_Y (triangles 2, 3) whose base-colour texture is an 8 x 8 checker of alpha 1 and
/// clear texels (nearest, clamped; u along x, v along z), drawn as `mode` says, and
/// emitting `emission`.
fn checker_scene(mode: Mode, emission: Vec3) -> Scene {
    let quad = |y: f32, h: f32| {
        let c = [
            Vec3::new(-h, y, -h),
            Vec3::new(-h, y, h),
            Vec3::new(h, y, h),
            Vec3::new(h, y, -h),
        ];
        [c[0], c[1], c[2], c[0], c[2], c[3]]
    };
    let mut s = Scene::default();
    s.positions = quad(0.0, 3.0)
        .into_iter()
        .chain(quad(QUAD_Y, HALF))
        .collect();
    s.normals = vec![Vec3::Y; 12];
    s.uv_base = s
        .positions
        .iter()
        .map(|p| Vec2::new((p.x + HALF) / (2.0 * HALF), (p.z + HALF) / (2.0 * HALF)))
        .collect();
    // The emissive set mirrored in u, so a transmission texture read through the base set
    // would show its pattern inverted (8 cells: mirroring flips the checker's parity).
    s.uv_emissive = s
        .uv_base
        .iter()
        .map(|t| Vec2::new(1.0 - t.x, t.y))
        .collect();
    s.colors = vec![Vec4::ONE; 12];
    s.material_ids = vec![0, 0, 1, 1];
    let mut rgba8 = Vec::new();
    for y in 0..CELLS {
        for x in 0..CELLS {
            let clear = if mode == Mode::Blend { BLEND_ALPHA } else { 0 };
            rgba8.extend([200, 60, 60, if (x + y) % 2 == 0 { 255 } else { clear }]);
        }
    }
    let checker = |name: &str, rgba8| Texture {
        name: name.into(),
        width: CELLS as u32,
        height: CELLS as u32,
        rgba8,
        wrap_s: Wrap::ClampToEdge,
        wrap_t: Wrap::ClampToEdge,
        nearest: true,
    };
    let mut transmitted = Vec::new();
    for y in 0..CELLS {
        for x in 0..CELLS {
            let t = if (CELLS - 1 - x + y).is_multiple_of(2) {
                0
            } else {
                255 - BLEND_ALPHA
            };
            transmitted.extend([t, 0, 0, 255]);
        }
    }
    s.textures = vec![
        checker("checker", rgba8),
        checker("transmission", transmitted),
    ];
    s.materials = vec![
        Material::default(),
        Material {
            name: "checker".into(),
            base_color: Vec4::new(0.8, 0.8, 0.8, 1.0),
            base_color_texture: Some(TextureRef {
                texture: 0,
                transform: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            }),
            emissive: emission,
            double_sided: true,
            alpha_mode: match mode {
                Mode::Opaque => AlphaMode::Opaque,
                Mode::Mask => AlphaMode::Mask { cutoff: 0.5 },
                Mode::Blend => AlphaMode::Blend,
                Mode::Transmission => AlphaMode::Opaque,
            },
            transmission: (mode == Mode::Transmission).then_some(Transmission {
                factor: 1.0,
                texture: Some(TextureRef {
                    texture: 1,
                    transform: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
                }),
                uv: UvSet::Emissive,
            }),
            ..Default::default()
        },
    ];
    s
}

/// The CPU twin of the checker: whether the quad's point above (x, z) stays (alpha 1);
/// None off the quad or within 1e-3 of a cell's edge, where f32 rounding may go either way.
fn stays(x: f64, z: f64) -> Option<bool> {
    let cell = |c: f64| {
        let f = (c + HALF as f64) / (2.0 * HALF as f64) * CELLS as f64;
        let near_edge = (f - f.round()).abs() < 1e-3 * CELLS as f64;
        (f >= 0.0 && f < CELLS as f64 && !near_edge).then_some(f.floor() as usize)
    };
    Some((cell(x)? + cell(z)?) % 2 == 0)
}

/// The CPU twin of wgsl/shared/rng.wgsl `pcg_hash`.
fn pcg_hash(x: u32) -> u32 {
    let state = x.wrapping_mul(747796405).wrapping_add(2891336453);
    let word = ((state >> ((state >> 28) + 4)) ^ state).wrapping_mul(277803737);
    (word >> 22) ^ word
}

/// The CPU twin of wgsl/shared/traverse.wgsl `blend_draw`: the draw that decides whether
/// `ray` meets a blended point of triangle `tri` (it does where the draw is below the
/// point's coverage).
fn blend_draw(ray: &Ray, tri: u32) -> f32 {
    let mut h = pcg_hash(tri ^ 0xb1e4d5);
    for x in ray.origin.iter().chain(&ray.dir) {
        h = pcg_hash(h ^ x.to_bits());
    }
    (h >> 8) as f32 * (1.0 / 16777216.0)
}

/// The quad's triangle under (x, z): 2 (corners (-h, -h), (-h, h), (h, h)) where z > x, 3
/// where z < x; None within 1e-3 of the diagonal.
fn quad_triangle(x: f64, z: f64) -> Option<u32> {
    ((z - x).abs() > 1e-3).then_some(if z > x { 2 } else { 3 })
}

#[test]
fn rays_pass_through_cut_outs_and_blends_and_stop_at_the_rest() {
    let g = gpu();
    let caster = RayCaster::new(g).unwrap();
    let mut rng = Rng(11);
    // Oblique rays from above the quad to the floor; where each crosses the quad's plane
    // decides what it must hit: (on the quad, on a texel of alpha 1, the quad's triangle
    // there, t at the plane).
    let mut rays = Vec::new();
    let mut crossing = Vec::new();
    while rays.len() < 4000 {
        let o = DVec3::new(rng.range(-2.0, 2.0), 3.0, rng.range(-2.0, 2.0));
        let t = DVec3::new(rng.range(-2.5, 2.5), 0.0, rng.range(-2.5, 2.5));
        let d = (t - o).normalize();
        let at = o + d * ((QUAD_Y as f64 - o.y) / d.y);
        let off = at.x.abs() > HALF as f64 + 1e-3 || at.z.abs() > HALF as f64 + 1e-3;
        let (Some(stay), Some(tri)) = (
            stays(at.x, at.z).or_else(|| off.then_some(false)),
            quad_triangle(at.x, at.z).or_else(|| off.then_some(2)),
        ) else {
            continue;
        };
        let on_quad = at.x.abs() < HALF as f64 && at.z.abs() < HALF as f64;
        let ray = Ray {
            origin: o.as_vec3().to_array(),
            tmin: 0.0,
            dir: d.as_vec3().to_array(),
            tmax: 100.0,
        };
        // Draws within rounding of the coverage may go either way.
        if (blend_draw(&ray, tri) - BLEND_COVERAGE).abs() < 1e-5 {
            continue;
        }
        rays.push(ray);
        crossing.push((on_quad, stay, tri, (QUAD_Y as f64 - o.y) / d.y));
    }
    for mode in [Mode::Mask, Mode::Blend, Mode::Transmission, Mode::Opaque] {
        let (_, _, bvh) = common::uploaded(&checker_scene(mode, Vec3::ZERO));
        let hits = caster.closest(g, &bvh, &rays).unwrap();
        // A tree that tests alpha is walked one ray an invocation even where four a walk is
        // asked for (src/trace.rs `Walk::for_tree`): the same hits as the single-ray walk.
        let four = gpurad::trace::Walk::Four;
        let want = if mode == Mode::Opaque {
            four
        } else {
            gpurad::trace::Walk::One
        };
        assert_eq!(four.for_tree(&bvh), want, "{mode:?}: the walk");
        if mode != Mode::Opaque {
            assert_eq!(
                caster.closest_by(g, &bvh, &rays, four).unwrap(),
                hits,
                "{mode:?}"
            );
        }
        // Shadow rays that end halfway between the quad and the floor: the same origins and
        // directions, so the same draws.
        let short: Vec<Ray> = rays
            .iter()
            .zip(&crossing)
            .map(|(r, c)| Ray {
                tmax: (c.3 * 1.2) as f32,
                ..*r
            })
            .collect();
        let blocked = caster.any(g, &bvh, &short).unwrap();
        let (mut through, mut stopped) = ([0u32; 2], [0u32; 2]);
        for (i, (h, &(on_quad, stay, tri, _))) in hits.iter().zip(&crossing).enumerate() {
            let meets = match mode {
                Mode::Opaque => true,
                Mode::Mask => stay,
                Mode::Blend | Mode::Transmission => {
                    stay || blend_draw(&rays[i], tri) < BLEND_COVERAGE
                }
            };
            let expect_quad = on_quad && meets;
            assert_ne!(h.tri, MISS, "ray {i} missed the floor");
            assert_eq!(
                h.tri >= 2,
                expect_quad,
                "ray {i} ({mode:?}): hit triangle {} where the quad {}",
                h.tri,
                if expect_quad {
                    "is met"
                } else {
                    "is passed or absent"
                }
            );
            assert_eq!(blocked[i], expect_quad, "shadow ray {i} ({mode:?})");
            if on_quad {
                let k = stay as usize;
                if expect_quad {
                    stopped[k] += 1;
                } else {
                    through[k] += 1;
                }
            }
        }
        println!(
            "{mode:?}: at texels of alpha 1, {} rays stopped and {} went through; at clear \
             texels {} stopped and {} went through",
            stopped[1], through[1], stopped[0], through[0]
        );
        assert!(stopped[1] > 300 && stopped[0] + through[0] > 300);
        match mode {
            Mode::Opaque => assert_eq!(through, [0, 0]),
            Mode::Mask => assert_eq!((through[1], stopped[0]), (0, 0)),
            Mode::Blend | Mode::Transmission => {
                // The draws are uniform: the share stopped at clear texels is their coverage,
                // within 5 standard deviations of the binomial.
                let n = (stopped[0] + through[0]) as f64;
                let p = BLEND_COVERAGE as f64;
                let sigma = (n * p * (1.0 - p)).sqrt();
                assert_eq!(through[1], 0);
                assert!(
                    (stopped[0] as f64 - n * p).abs() < 5.0 * sigma,
                    "{} of {n} rays met clear texels of coverage {p}",
                    stopped[0]
                );
            }
        }
    }
}

fn sample_sites(scene: &Scene, n: u32) -> (Vec<Site>, Vec<f32>) {
    let g = gpu();
    let (gs, mats, _) = common::uploaded(scene);
    let (sites, cdf) = CentroidSampler::new(g)
        .unwrap()
        .sample(g, &gs, &mats, n, 5)
        .unwrap();
    (
        g.read(&sites.buffer, n as usize).unwrap(),
        g.read(&cdf, gs.num_tris as usize).unwrap(),
    )
}

#[test]
fn sites_avoid_cut_outs() {
    let n = 20_000u32;
    let (sites, cdf) = sample_sites(&checker_scene(Mode::Mask, Vec3::ZERO), n);
    // A masked triangle weighs its area (x2: double-sided) by the share of 64 probes that
    // stay: about half on the checker.
    let quad_area = 2.0 * (HALF as f64 * 2.0).powi(2);
    let quad_weight = (cdf[3] - cdf[1]) as f64;
    let share = quad_weight / quad_area;
    assert!(
        (0.35..=0.65).contains(&share),
        "the masked quad weighs {quad_weight} of its {quad_area} (two faces)"
    );
    let mut on_quad = 0u32;
    for (i, s) in sites.iter().enumerate() {
        if s.tri >= 2 {
            on_quad += 1;
            let (x, z) = (s.position[0] as f64, s.position[2] as f64);
            assert_ne!(
                stays(x, z),
                Some(false),
                "site {i} at ({x}, {z}) lies on a cut-out texel"
            );
        }
    }
    // Binomial with the weights' share; 5 standard deviations.
    let p = quad_weight / cdf[3] as f64;
    let expected = n as f64 * p;
    let sigma = (n as f64 * p * (1.0 - p)).sqrt();
    println!(
        "{on_quad} of {n} sites on the masked quad (expected {expected:.0} +- {sigma:.0}; \
         the quad's probes keep {share:.3} of it)"
    );
    assert!((on_quad as f64 - expected).abs() < 5.0 * sigma);
    // Opaque, and blended (the clear texels' alpha is above 0, so rays meet them), the quad
    // takes its whole area and sites fall on every texel.
    for mode in [Mode::Opaque, Mode::Blend, Mode::Transmission] {
        let (sites, cdf) = sample_sites(&checker_scene(mode, Vec3::ZERO), n);
        assert!(
            ((cdf[3] - cdf[1]) as f64 - quad_area).abs() < 1e-4,
            "{mode:?}"
        );
        let on_clear = sites
            .iter()
            .filter(|s| {
                s.tri >= 2 && stays(s.position[0] as f64, s.position[2] as f64) == Some(false)
            })
            .count();
        assert!(
            on_clear > 500,
            "{on_clear} sites on the checker's clear texels ({mode:?})"
        );
    }
}

#[test]
fn uniform_coverage_weighs_a_triangle_whole_or_not_at_all() {
    // Coverage from the factors alone (no texture reads it) is the same at every point: a
    // quad of some coverage weighs its whole area, one of none (transmission 1, or BLEND
    // with alpha 0) weighs nothing and gets no sites, as no ray can meet it.
    let quad_area = 2.0 * (HALF as f64 * 2.0).powi(2);
    for (mode, alpha, whole) in [
        (Mode::Blend, 0.25, true),
        (Mode::Transmission, 0.25, true),
        (Mode::Blend, 0.0, false),
        (Mode::Transmission, 0.0, false),
    ] {
        let scene = pane_scene(mode, alpha, (0.5, Vec3::ZERO), Vec3::ZERO);
        let (sites, cdf) = sample_sites(&scene, 4000);
        let weight = (cdf[3] - cdf[1]) as f64;
        let on_quad = sites.iter().filter(|s| s.tri >= 2).count();
        println!("{mode:?}, coverage {alpha}: the quad weighs {weight}, {on_quad} sites on it");
        if whole {
            assert!(
                (weight - quad_area).abs() < 1e-4,
                "{mode:?} {alpha}: {weight}"
            );
            assert!(on_quad > 300, "{mode:?} {alpha}: {on_quad}");
        } else {
            assert_eq!((weight, on_quad), (0.0, 0), "{mode:?} {alpha}");
        }
    }
}

#[test]
fn thin_opaque_lines_of_a_masked_triangle_get_sites() {
    // One opaque texel column of 256 (a frame's line): 1/256 of the quad's two triangles,
    // which the 64 coarse probes of wgsl/centroids.wgsl can miss (checked without the fine
    // probes: triangle 2 weighed 0 and got no sites, so rays that hit its part of the line
    // would find no element there).
    // The fine probes find it: both triangles weigh about their line's share, and the
    // quad's sites all lie on the line.
    const COLUMN: usize = 100;
    const WIDTH: usize = 256;
    let mut scene = checker_scene(Mode::Mask, Vec3::ZERO);
    let mut rgba8 = Vec::new();
    for _ in 0..4 {
        for x in 0..WIDTH {
            rgba8.extend([20, 20, 20, if x == COLUMN { 255 } else { 0 }]);
        }
    }
    scene.textures[0] = Texture {
        name: "line".into(),
        width: WIDTH as u32,
        height: 4,
        rgba8,
        wrap_s: Wrap::ClampToEdge,
        wrap_t: Wrap::ClampToEdge,
        nearest: true,
    };
    let n = 20_000u32;
    let (sites, cdf) = sample_sites(&scene, n);
    let x0 = -(HALF as f64) + 2.0 * HALF as f64 * COLUMN as f64 / WIDTH as f64;
    let x1 = x0 + 2.0 * HALF as f64 / WIDTH as f64;
    // The line's area on each triangle, both faces: its width times its length on either
    // side of the diagonal x = z (triangle 2 where z > x).
    let mid = 0.5 * (x0 + x1);
    for (t, length) in [(2, HALF as f64 - mid), (3, mid + HALF as f64)] {
        let line = 2.0 * (x1 - x0) * length;
        let weight = (cdf[t] - cdf[t - 1]) as f64;
        println!("triangle {t} weighs {weight:.4} (its line {line:.4})");
        // The fine probes' estimate: 1024 points, a few of them on the line.
        assert!(
            weight > 0.5 * line && weight < 2.0 * line,
            "triangle {t} weighs {weight}, its line {line}"
        );
    }
    let on_quad: Vec<&Site> = sites.iter().filter(|s| s.tri >= 2).collect();
    println!(
        "{} of {n} sites on the quad's line, x in [{x0}, {x1}]",
        on_quad.len()
    );
    assert!(!on_quad.is_empty());
    for s in on_quad {
        let x = s.position[0] as f64;
        assert!(
            x > x0 - 1e-3 && x < x1 + 1e-3,
            "a site at x = {x} lies off the line"
        );
    }
}

#[test]
fn shadow_rays_pass_the_share_that_alpha_leaves() {
    // A point light above the checker quad: each floor site's direct irradiance
    // (wgsl/emission.wgsl, one shadow ray) is I cos / d^2 times what passes where its ray
    // crosses the quad's plane (wgsl/shared/traverse.wgsl `transmittance`): 0 at a texel of
    // alpha 1, 1 at a cut-out one, 1 - 64/255 at a blended one (the expectation of the
    // rays' draws, exactly, with no noise), 1 off the quad.
    use gpurad::scene::{Light, LightKind};
    let light = Vec3::new(0.3, 3.0, 0.2);
    for mode in [Mode::Blend, Mode::Transmission, Mode::Mask, Mode::Opaque] {
        let mut scene = checker_scene(mode, Vec3::ZERO);
        scene.lights = vec![Light {
            name: "bulb".into(),
            kind: LightKind::Point,
            color: Vec3::ONE,
            intensity: 10.0,
            range: None,
            position: light,
            direction: -Vec3::Y,
        }];
        let (host, _, direct) = common::emission_at_sites(&scene, 3000, 13);
        let (mut checked, mut partial) = (0, 0);
        for (s, d) in host.iter().zip(&direct) {
            if s.tri >= 2 {
                continue;
            }
            let p = Vec3::from(s.position).as_dvec3();
            let l = light.as_dvec3();
            let at = p + (l - p) * ((QUAD_Y as f64 - p.y) / (l.y - p.y));
            let on_quad = at.x.abs() < HALF as f64 && at.z.abs() < HALF as f64;
            let off = at.x.abs() > HALF as f64 + 1e-3 || at.z.abs() > HALF as f64 + 1e-3;
            let Some(stay) = stays(at.x, at.z).or_else(|| off.then_some(false)) else {
                continue;
            };
            let passed = match (on_quad, stay, mode) {
                (false, _, _) => 1.0,
                (true, true, _) | (true, false, Mode::Opaque) => 0.0,
                (true, false, Mode::Mask) => 1.0,
                (true, false, Mode::Blend | Mode::Transmission) => 1.0 - BLEND_COVERAGE as f64,
            };
            let d2 = (l - p).length_squared();
            let expected = 10.0 * (l.y - p.y) / d2.sqrt() / d2 * passed;
            assert!(
                (d[0] as f64 - expected).abs() <= 1e-4 * (1.0 + expected),
                "{mode:?}: site at {p:?} has {} of direct light, {expected} expected",
                d[0]
            );
            checked += 1;
            partial += (passed > 0.0 && passed < 1.0) as usize;
        }
        println!("{mode:?}: {checked} floor sites, {partial} in a partial shadow");
        assert!(checked > 1000);
        assert_eq!(
            partial > 100,
            matches!(mode, Mode::Blend | Mode::Transmission),
            "{mode:?}: {partial} partial"
        );
    }
}

/// The irradiance at x (normal +y) from the quad's underside emitting `l`, its clear texels'
/// light weighted by `clear` (their coverage: 0 cut out, 1 opaque): a 16 x 16 midpoint rule
/// per texel.
fn quad_irradiance(x: DVec3, l: f64, clear: f64) -> f64 {
    let k = 16;
    let side = 2.0 * HALF as f64 / CELLS as f64;
    let h = side / k as f64;
    let mut e = 0.0;
    for cy in 0..CELLS {
        for cx in 0..CELLS {
            let weight = if (cx + cy) % 2 == 1 { clear } else { 1.0 };
            for j in 0..k {
                for i in 0..k {
                    let y = DVec3::new(
                        -(HALF as f64) + (cx as f64) * side + (i as f64 + 0.5) * h,
                        QUAD_Y as f64,
                        -(HALF as f64) + (cy as f64) * side + (j as f64 + 0.5) * h,
                    );
                    let d = y - x;
                    let d2 = d.length_squared();
                    let c = d.y / d2.sqrt(); // cos at x (normal +y) = cos at y (normal -y)
                    e += weight * l * c * c / d2 * h * h;
                }
            }
        }
    }
    e
}

#[test]
fn next_event_estimation_takes_no_light_from_cut_outs_and_its_share_from_blends() {
    // The checker quad emits L = 2 from both faces; the floor sites' next-event estimate
    // (4,096 shadow rays each, 16 calls of 256) must match the light of its texels weighted
    // by their coverage: masked, the staying texels' alone (half the quad's); blended, the
    // clear texels' at 64/255. wgsl/emitter_power.wgsl gives such an emitter no closed form,
    // which would count the whole triangle; ignoring alpha would give the whole quad's.
    for (mode, clear) in [
        (Mode::Mask, 0.0),
        (Mode::Blend, BLEND_COVERAGE as f64),
        (Mode::Transmission, BLEND_COVERAGE as f64),
        (Mode::Opaque, 1.0),
    ] {
        let scene = checker_scene(mode, Vec3::splat(2.0));
        let (gs, mats, bvh) = common::uploaded(&scene);
        let (host, mean) = common::nee_at_sites((&gs, &mats, &bvh), 300, 9, &[(256, 16)]);
        let (mut got, mut expected, mut count) = (0.0, 0.0, 0);
        for (s, e) in host.iter().zip(&mean[0]) {
            // Floor sites in the quad's light (well inside, so the sum is of many sites).
            let x = Vec3::from(s.position).as_dvec3();
            if s.tri >= 2 || x.x.abs() > 2.0 || x.z.abs() > 2.0 {
                continue;
            }
            got += e[0] as f64;
            expected += quad_irradiance(x, 2.0, clear);
            count += 1;
        }
        println!(
            "{mode:?}: {count} floor sites, summed estimate / expected {:.4}",
            got / expected
        );
        assert!(count > 50, "{count} floor sites under the quad");
        assert!(
            (got / expected - 1.0).abs() < 0.02,
            "{mode:?}: {got} against {expected}"
        );
    }
}

/// The checker scene with plain materials: the floor of albedo `floor_albedo` emitting
/// `floor_emission`, the quad black (albedo 0), of uniform alpha `alpha` drawn as `mode`,
/// emitting `quad_emission` from both faces.
fn pane_scene(mode: Mode, alpha: f32, floor: (f32, Vec3), quad_emission: Vec3) -> Scene {
    let mut s = checker_scene(mode, Vec3::ZERO);
    s.materials[0] = Material {
        name: "floor".into(),
        base_color: Vec3::splat(floor.0).extend(1.0),
        emissive: floor.1,
        ..Default::default()
    };
    s.materials[1].base_color = Vec4::new(0.0, 0.0, 0.0, alpha);
    s.materials[1].base_color_texture = None;
    s.materials[1].emissive = quad_emission;
    if mode == Mode::Transmission {
        // The same coverage through transmission alone.
        s.materials[1].base_color.w = 1.0;
        s.materials[1].transmission = Some(Transmission {
            factor: 1.0 - alpha,
            texture: None,
            uv: UvSet::Base,
        });
    }
    s
}

#[test]
fn a_blended_pane_renders_as_the_over_blend_of_its_emission_on_the_floor() {
    // Looking straight down through a black pane of alpha 0.25 emitting red (L = 1) onto a
    // black floor emitting green (L = 1): glTF's "over" blend is 0.25 red + 0.75 green in
    // every pixel seen through the pane. Each of a pixel's 64 jittered camera rays meets the
    // pane by its own draw, so the pixels' mean is that blend; opaque, the pane is all red.
    use gpurad::solve::pipeline::{SolveOptions, Solver};
    let g = gpu();
    let options = SolveOptions {
        width: 32,
        height: 32,
        spp: 64,
        ..common::small_solve()
    };
    let eye = Vec3::new(0.0, 5.0, 0.0);
    let cam = gpurad::trace::Pinhole {
        eye,
        forward: -Vec3::Y,
        up: Vec3::Z,
        yfov: 2.0 * (2.0f32 / 5.0).atan(),
        ortho: None,
    };
    let solver = Solver::new(g).unwrap();
    for (mode, red) in [
        (Mode::Blend, 0.25),
        (Mode::Transmission, 0.25),
        (Mode::Opaque, 1.0),
    ] {
        let scene = pane_scene(mode, 0.25, (0.0, Vec3::Y), Vec3::X);
        let solved = solver.solve(g, &scene, &options, &|_| {}).unwrap();
        let (image, _) = solver.render(g, &solved, &cam, &options, &|_| {}).unwrap();
        let (mut sum, mut count) = (DVec3::ZERO, 0);
        for (i, px) in image.radiance.iter().enumerate() {
            let d = common::pixel_centre_dir(&cam, options.width, options.height, i);
            let at = eye.as_dvec3() + d * ((QUAD_Y - eye.y) as f64 / d.y);
            // Pixels whose whole footprint crosses the pane.
            if at.x.abs() > 0.85 || at.z.abs() > 0.85 {
                continue;
            }
            sum += DVec3::new(px[0] as f64, px[1] as f64, px[2] as f64);
            count += 1;
        }
        let mean = sum / count as f64;
        println!("{mode:?}: {count} pixels through the pane, mean radiance {mean:.4}");
        assert!(count > 300, "{count} pixels through the pane");
        // 64 x 300 or more draws: one standard deviation of the share is below 0.0032.
        assert!(
            (mean.x - red).abs() < 0.02 && (mean.y - (1.0 - red)).abs() < 0.02,
            "{mode:?}: mean radiance {mean} through the pane, {red} red expected"
        );
        assert!(mean.z.abs() < 1e-6, "{mean}");
    }
}

#[test]
fn both_estimators_pass_a_blended_reflector_share_of_light() {
    // A grey pane (albedo 0.8) of alpha 0.25 above a floor of albedo 0.5 emitting L = 1: the
    // pane's underside reflects the floor's light back, and the floor receives a quarter of
    // what the pane would give opaque. That reflected light goes through the transfer
    // matrix (the emitters' direct light does not: it is gathered by rays at the sites), so
    // the two estimators must agree on it: the gather's rays meet the pane by their draws,
    // the pairwise estimator's point sources on it stand for their coverage's share
    // (wgsl/transfer_pairwise.wgsl, wgsl/transfer_near.wgsl). Without that share the
    // pairwise estimator gave the floor 4.1 times the gather's light (checked); opaque, they
    // agree, and the pane returns about four times as much.
    use gpurad::solve::pipeline::{Solver, TransferKind};
    let g = gpu();
    let solver = Solver::new(g).unwrap();
    let mut floor_light = Vec::new();
    for mode in [Mode::Blend, Mode::Transmission, Mode::Opaque] {
        let mut scene = pane_scene(mode, 0.25, (0.5, Vec3::ONE), Vec3::ZERO);
        scene.materials[1].base_color = Vec4::new(0.8, 0.8, 0.8, 0.25);
        let mut by_estimator = Vec::new();
        for transfer in [TransferKind::Pairwise, TransferKind::Gather] {
            let options = gpurad::solve::pipeline::SolveOptions {
                transfer: Some(transfer),
                rays: 64,
                ..common::small_solve()
            };
            let solved = solver.solve(g, &scene, &options, &|_| {}).unwrap();
            let n = solved.sites.count as usize;
            let lambda = common::lambda(&solved);
            let epsilon: Vec<[f32; 4]> = g.read(&solved.rhs.epsilon, n).unwrap();
            let sites: Vec<Site> = g.read(&solved.sites.buffer, n).unwrap();
            // The floor's reflected light under the pane, summed over its sites there.
            let reflected: f64 = sites
                .iter()
                .zip(lambda.iter().zip(&epsilon))
                .filter(|(s, _)| {
                    s.tri < 2 && s.position[0].abs() < 1.0 && s.position[2].abs() < 1.0
                })
                .map(|(_, (l, e))| (l[0] - e[0]) as f64)
                .sum();
            println!(
                "{mode:?}, {transfer:?}: the floor's reflected light under the pane {reflected:.3}"
            );
            by_estimator.push(reflected);
        }
        let ratio = by_estimator[0] / by_estimator[1];
        assert!(by_estimator[1] > 0.0);
        assert!(
            (ratio - 1.0).abs() < 0.1,
            "{mode:?}: pairwise / gather {ratio:.3}"
        );
        floor_light.push(by_estimator[1]);
    }
    // The floor's reflected light includes its own, which the pane does not change (its
    // sites under the pane see the rest of the floor at grazing angles only).
    for (k, what) in [(0, "blended"), (1, "transmitting")] {
        let share = floor_light[k] / floor_light[2];
        println!("{what} / opaque pane: {share:.3}");
        assert!((0.2..0.4).contains(&share), "{what} / opaque {share:.3}");
    }
}
