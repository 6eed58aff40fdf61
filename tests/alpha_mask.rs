//! glTF alphaMode MASK on lavapipe (wgsl/shared/traverse.wgsl `cut_out`): rays pass through
//! the cut-out texels of a masked quad and stop at the rest (closest and any hit, against a
//! CPU twin of its checker texture), sites avoid the cut-outs (wgsl/centroids.wgsl), and
//! next-event estimation takes no light from the cut-out part of a masked emitter
//! (wgsl/nee.wgsl). Each test also runs the same scene unmasked, where the answer differs,
//! so a mask that is ignored fails it.

mod common;

use common::{Rng, gpu};
use glam::{DVec3, Vec2, Vec3, Vec4};
use gpurad::scene::{Material, Scene, Texture, TextureRef, Wrap};
use gpurad::solve::centroids::{CentroidSampler, Site};
use gpurad::trace::{MISS, Ray, RayCaster};

/// Checker cells along each side of the masked quad's texture.
const CELLS: usize = 8;
/// The masked quad's height above the floor, and its half size.
const QUAD_Y: f32 = 1.5;
const HALF: f32 = 1.0;

/// A 6 x 6 floor at y = 0 (triangles 0, 1) and above it a 2 x 2 double-sided quad at
/// y = QUAD_Y (triangles 2, 3) whose base-colour texture is an 8 x 8 checker of alpha 1 and
/// 0 (nearest, clamped; u along x, v along z), with alphaMode MASK at the default cutoff
/// when `masked`, and emitting `emission`.
fn checker_scene(masked: bool, emission: Vec3) -> Scene {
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
    s.uv_emissive = vec![Vec2::ZERO; 12];
    s.colors = vec![Vec4::ONE; 12];
    s.material_ids = vec![0, 0, 1, 1];
    let mut rgba8 = Vec::new();
    for y in 0..CELLS {
        for x in 0..CELLS {
            rgba8.extend([200, 60, 60, if (x + y) % 2 == 0 { 255 } else { 0 }]);
        }
    }
    s.textures = vec![Texture {
        name: "checker".into(),
        width: CELLS as u32,
        height: CELLS as u32,
        rgba8,
        wrap_s: Wrap::ClampToEdge,
        wrap_t: Wrap::ClampToEdge,
        nearest: true,
    }];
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
            alpha_cutoff: masked.then_some(0.5),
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

#[test]
fn rays_pass_through_cut_outs_and_stop_at_the_rest() {
    let g = gpu();
    let caster = RayCaster::new(g).unwrap();
    let mut rng = Rng(11);
    // Oblique rays from above the quad to the floor; where each crosses the quad's plane
    // decides what it must hit.
    let mut rays = Vec::new();
    let mut crossing = Vec::new();
    while rays.len() < 4000 {
        let o = DVec3::new(rng.range(-2.0, 2.0), 3.0, rng.range(-2.0, 2.0));
        let t = DVec3::new(rng.range(-2.5, 2.5), 0.0, rng.range(-2.5, 2.5));
        let d = (t - o).normalize();
        let at = o + d * ((QUAD_Y as f64 - o.y) / d.y);
        let Some(stay) = stays(at.x, at.z).or_else(|| {
            (at.x.abs() > HALF as f64 + 1e-3 || at.z.abs() > HALF as f64 + 1e-3).then_some(false)
        }) else {
            continue;
        };
        let on_quad = at.x.abs() < HALF as f64 && at.z.abs() < HALF as f64;
        rays.push(Ray {
            origin: o.as_vec3().to_array(),
            tmin: 0.0,
            dir: d.as_vec3().to_array(),
            tmax: 100.0,
        });
        crossing.push((on_quad, stay, (QUAD_Y as f64 - o.y) / d.y));
    }
    for masked in [true, false] {
        let (_, _, bvh) = common::uploaded(&checker_scene(masked, Vec3::ZERO));
        let hits = caster.closest(g, &bvh, &rays).unwrap();
        // Shadow rays that end halfway between the quad and the floor.
        let short: Vec<Ray> = rays
            .iter()
            .zip(&crossing)
            .map(|(r, c)| Ray {
                tmax: (c.2 * 1.2) as f32,
                ..*r
            })
            .collect();
        let blocked = caster.any(g, &bvh, &short).unwrap();
        let (mut through, mut stopped) = (0, 0);
        for (i, (h, &(on_quad, stay, _))) in hits.iter().zip(&crossing).enumerate() {
            let expect_quad = on_quad && (stay || !masked);
            assert_ne!(h.tri, MISS, "ray {i} missed the floor");
            assert_eq!(
                h.tri >= 2,
                expect_quad,
                "ray {i} (masked {masked}): hit triangle {} where the quad {}",
                h.tri,
                if expect_quad {
                    "stays"
                } else {
                    "is cut out or absent"
                }
            );
            assert_eq!(blocked[i], expect_quad, "shadow ray {i} (masked {masked})");
            if on_quad {
                if expect_quad {
                    stopped += 1;
                } else {
                    through += 1;
                }
            }
        }
        println!("masked {masked}: {stopped} rays stopped at the quad, {through} went through");
        if masked {
            assert!(stopped > 300 && through > 300, "{stopped} / {through}");
        } else {
            assert_eq!(through, 0);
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
    let (sites, cdf) = sample_sites(&checker_scene(true, Vec3::ZERO), n);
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
    // Unmasked, the quad takes its whole area and sites fall on every texel.
    let (sites, cdf) = sample_sites(&checker_scene(false, Vec3::ZERO), n);
    assert!(((cdf[3] - cdf[1]) as f64 - quad_area).abs() < 1e-4);
    let on_cut_out = sites
        .iter()
        .filter(|s| s.tri >= 2 && stays(s.position[0] as f64, s.position[2] as f64) == Some(false))
        .count();
    assert!(
        on_cut_out > 500,
        "{on_cut_out} unmasked sites on the checker's clear texels"
    );
}

/// The irradiance at x (normal +y) from the quad's underside emitting `l`, over the texels
/// that stay (all of them when not `masked`): a 16 x 16 midpoint rule per texel.
fn quad_irradiance(x: DVec3, l: f64, masked: bool) -> f64 {
    let k = 16;
    let side = 2.0 * HALF as f64 / CELLS as f64;
    let h = side / k as f64;
    let mut e = 0.0;
    for cy in 0..CELLS {
        for cx in 0..CELLS {
            if masked && (cx + cy) % 2 == 1 {
                continue;
            }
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
                    e += l * c * c / d2 * h * h;
                }
            }
        }
    }
    e
}

#[test]
fn next_event_estimation_takes_no_light_from_cut_outs() {
    // The checker quad emits L = 2 from both faces; the floor sites' next-event estimate
    // (4,096 shadow rays each, 16 calls of 256) must match the light of its staying texels
    // alone: half the quad's. wgsl/emitter_power.wgsl gives a masked emitter no closed form,
    // which would count the whole triangle; ignoring the mask would double the light.
    for masked in [true, false] {
        let scene = checker_scene(masked, Vec3::splat(2.0));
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
            expected += quad_irradiance(x, 2.0, masked);
            count += 1;
        }
        println!(
            "masked {masked}: {count} floor sites, summed estimate / expected {:.4}",
            got / expected
        );
        assert!(count > 50, "{count} floor sites under the quad");
        assert!(
            (got / expected - 1.0).abs() < 0.02,
            "masked {masked}: {got} against {expected}"
        );
    }
}
