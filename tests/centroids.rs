//! Centroid sampling (method.md M3) on lavapipe: area-uniform over faces (a chi-square test
//! on per-face counts), both faces of double-sided materials, sites on their triangles,
//! material values against a CPU twin of the texture lookup, and determinism per seed.

mod common;

use common::gpu;
use glam::{Vec2, Vec3, Vec4};
use gpurad::gpu_scene::{GpuMaterials, GpuScene};
use gpurad::scene::{Material, Scene, Wrap};
use gpurad::solve::centroids::{CentroidSampler, Site};

fn sample(scene: &Scene, count: u32, seed: u32) -> (Vec<Site>, Vec<f32>) {
    let g = gpu();
    let gs = GpuScene::upload(g, scene).unwrap();
    let mats = GpuMaterials::upload(g, scene).unwrap();
    let (sites, cdf) = CentroidSampler::new(g)
        .unwrap()
        .sample(g, &gs, &mats, count, seed)
        .unwrap();
    (
        g.read(&sites.buffer, count as usize).unwrap(),
        g.read(&cdf, gs.num_tris as usize).unwrap(),
    )
}

fn area(s: &Scene, t: usize) -> f64 {
    let p = |i: usize| s.positions[3 * t + i].as_dvec3();
    0.5 * (p(1) - p(0)).cross(p(2) - p(0)).length()
}

/// The upper 1e-4 tail of chi-square with k degrees of freedom (Wilson-Hilferty).
fn chi2_critical(k: f64) -> f64 {
    let z = 3.719; // standard normal quantile for 1e-4
    k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3)
}

/// Triangles of very different areas, some double-sided.
fn mixed_scene() -> Scene {
    let mut s = gpurad::synth::room_with_spheres(10.0, 2, 8, 5);
    s.materials.push(Material {
        name: "two-sided".into(),
        double_sided: true,
        ..Default::default()
    });
    let n = s.material_ids.len();
    for (i, m) in s.material_ids.iter_mut().enumerate() {
        if i % 7 == 3 || i < 4 {
            *m = 2;
        }
    }
    assert!(n > 100);
    s
}

#[test]
fn sites_are_area_uniform_over_faces() {
    let s = mixed_scene();
    let n_sites = 200_000u32;
    let (sites, cdf) = sample(&s, n_sites, 7);
    let tris = s.triangle_count();
    // Face list: (triangle, face); double-sided triangles have two faces of the same area.
    let ds = |t: usize| s.materials[s.material_ids[t] as usize].double_sided;
    let mut cpu_cdf = Vec::with_capacity(tris);
    let mut acc = 0.0f64;
    for t in 0..tris {
        acc += area(&s, t) * if ds(t) { 2.0 } else { 1.0 };
        cpu_cdf.push(acc);
    }
    for (t, (&g, &c)) in cdf.iter().zip(&cpu_cdf).enumerate() {
        assert!((g as f64 - c).abs() <= 1e-5 * acc, "cdf[{t}] {g} vs {c}");
    }
    let mut counts = vec![[0u32; 2]; tris];
    for site in &sites {
        let t = site.tri as usize;
        assert!(
            t < tris && (site.face == 0 || ds(t)),
            "site on face {} of triangle {t}",
            site.face
        );
        counts[t][site.face as usize] += 1;
    }
    let mut chi2 = 0.0;
    let mut faces = 0;
    for (t, c) in counts.iter().enumerate() {
        let expected = n_sites as f64 * area(&s, t) / acc;
        for &observed in &c[..if ds(t) { 2 } else { 1 }] {
            if expected > 0.0 {
                chi2 += (observed as f64 - expected).powi(2) / expected;
                faces += 1;
            }
        }
    }
    let crit = chi2_critical((faces - 1) as f64);
    eprintln!("chi-square {chi2:.1} over {faces} faces (critical at p = 1e-4: {crit:.1})");
    assert!(
        chi2 < crit,
        "per-face counts are not area-uniform: chi2 {chi2} >= {crit}"
    );
}

#[test]
fn sites_lie_on_their_triangle_with_the_face_normal() {
    let s = mixed_scene();
    let (sites, _) = sample(&s, 20_000, 3);
    for site in &sites {
        let t = site.tri as usize;
        let [u, v] = site.bary;
        assert!(u >= 0.0 && v >= 0.0 && u + v <= 1.0 + 1e-6);
        let p = s.positions[3 * t] * (1.0 - u - v)
            + s.positions[3 * t + 1] * u
            + s.positions[3 * t + 2] * v;
        assert!((Vec3::from(site.position) - p).length() <= 1e-5 * (1.0 + p.length()));
        let n = Vec3::from(site.normal);
        assert!((n.length() - 1.0).abs() < 1e-4);
        let ng = (s.positions[3 * t + 1] - s.positions[3 * t])
            .cross(s.positions[3 * t + 2] - s.positions[3 * t]);
        let side = if site.face == 1 { -1.0 } else { 1.0 };
        assert!(
            n.dot(ng) * side > 0.0,
            "site normal on the wrong side of triangle {t}"
        );
    }
    let back = sites.iter().filter(|s| s.face == 1).count();
    assert!(back > 0, "double-sided triangles got no back-face sites");
}

#[test]
fn the_same_seed_gives_the_same_sites() {
    let s = mixed_scene();
    let (a, _) = sample(&s, 5000, 11);
    let (b, _) = sample(&s, 5000, 11);
    let (c, _) = sample(&s, 5000, 12);
    assert_eq!(a, b);
    assert_ne!(a, c);
}

/// CPU twin of wgsl/shared/material.wgsl's texture lookup (bilinear on decoded sRGB).
fn cpu_sample(t: &gpurad::scene::Texture, uv: Vec2) -> Vec4 {
    let srgb = |c: u8| {
        let c = c as f64 / 255.0;
        if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    };
    let wrap = |i: i64, n: i64, w: Wrap| -> i64 {
        match w {
            Wrap::ClampToEdge => i.clamp(0, n - 1),
            Wrap::Repeat => i.rem_euclid(n),
            Wrap::MirroredRepeat => {
                let m = i.rem_euclid(2 * n);
                if m >= n { 2 * n - 1 - m } else { m }
            }
        }
    };
    let texel = |x: i64, y: i64| {
        let xx = wrap(x, t.width as i64, t.wrap_s) as usize;
        let yy = wrap(y, t.height as i64, t.wrap_t) as usize;
        let o = (yy * t.width as usize + xx) * 4;
        let p = &t.rgba8[o..o + 4];
        [srgb(p[0]), srgb(p[1]), srgb(p[2]), p[3] as f64 / 255.0]
    };
    let p = [
        uv.x as f64 * t.width as f64 - 0.5,
        uv.y as f64 * t.height as f64 - 0.5,
    ];
    let (fx, fy) = (p[0].floor(), p[1].floor());
    let (ax, ay) = (p[0] - fx, p[1] - fy);
    let (x, y) = (fx as i64, fy as i64);
    let out: [f64; 4] = std::array::from_fn(|k| {
        let top = texel(x, y)[k] * (1.0 - ax) + texel(x + 1, y)[k] * ax;
        let bottom = texel(x, y + 1)[k] * (1.0 - ax) + texel(x + 1, y + 1)[k] * ax;
        top * (1.0 - ay) + bottom * ay
    });
    Vec4::new(out[0] as f32, out[1] as f32, out[2] as f32, out[3] as f32)
}

#[test]
fn albedo_and_emission_at_sites_match_the_material() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    for file in ["scenes/textured_room.gltf", "scenes/cornell_box.gltf"] {
        let s = gpurad::scene::load(&root.join(file), &Default::default()).unwrap();
        let (sites, _) = sample(&s, 4000, 5);
        let mut textured = 0;
        for site in &sites {
            let t = site.tri as usize;
            let [u, v] = site.bary;
            let w = [1.0 - u - v, u, v];
            let m = &s.materials[s.material_ids[t] as usize];
            let lerp2 = |a: &[Vec2]| a[3 * t] * w[0] + a[3 * t + 1] * w[1] + a[3 * t + 2] * w[2];
            let color =
                s.colors[3 * t] * w[0] + s.colors[3 * t + 1] * w[1] + s.colors[3 * t + 2] * w[2];
            let mut albedo = m.base_color * color;
            if let Some(r) = &m.base_color_texture {
                let uv = lerp2(&s.uv_base);
                let x = r.transform;
                let uv = Vec2::new(
                    x[0][0] * uv.x + x[0][1] * uv.y + x[0][2],
                    x[1][0] * uv.x + x[1][1] * uv.y + x[1][2],
                );
                albedo *= cpu_sample(&s.textures[r.texture as usize], uv);
                textured += 1;
            }
            let got = Vec3::from(site.albedo);
            assert!(
                (got - albedo.truncate()).abs().max_element() < 2e-3,
                "{file}: albedo {got} vs {albedo}"
            );
            let e = Vec3::from(site.emission);
            assert!(
                (e - m.emissive).abs().max_element() < 1e-4 * (1.0 + m.emissive.length()),
                "{file}: emission {e} vs {}",
                m.emissive
            );
        }
        if file.contains("textured") {
            assert!(textured > 1000, "too few textured sites ({textured})");
        } else {
            let lit = sites.iter().filter(|s| s.emission[0] > 1.0).count();
            assert!(lit > 0, "no site on the Cornell box's light");
        }
    }
}

/// Corner attributes past one storage binding go to a second (wgsl/shared/material.wgsl
/// `corner_attr`): with the binding limit below their size, the sites' materials are the
/// same, bit for bit, as with them in one binding.
#[test]
fn corner_attributes_split_over_two_bindings_read_the_same() {
    let mut scene = gpurad::synth::room_with_spheres(10.0, 2, 12, 7);
    // Vertex colours that differ per corner, so the albedo depends on every attribute.
    for (i, c) in scene.colors.iter_mut().enumerate() {
        let h = (i as u32).wrapping_mul(2_654_435_761);
        *c = Vec4::new(
            (h & 255) as f32 / 255.0,
            ((h >> 8) & 255) as f32 / 255.0,
            ((h >> 16) & 255) as f32 / 255.0,
            1.0,
        );
    }
    let g = gpu();
    let corner_bytes = scene.triangle_count() as u64 * 96;
    let capped = g.with_binding_limit(corner_bytes * 2 / 3);
    let run = |g: &gpurad::gpu::Gpu| {
        let gs = GpuScene::upload(g, &scene).unwrap();
        let mats = GpuMaterials::upload(g, &scene).unwrap();
        let split = mats.corner_attrs[1].size() > 16;
        let (sites, _) = CentroidSampler::new(g)
            .unwrap()
            .sample(g, &gs, &mats, 300, 4)
            .unwrap();
        let s: Vec<Site> = g.read(&sites.buffer, 300).unwrap();
        (s, split)
    };
    let (whole, split_whole) = run(g);
    let (parts, split_parts) = run(&capped);
    assert!(!split_whole && split_parts, "the cap splits the attributes");
    assert!(
        whole.iter().any(|s| s.albedo != whole[0].albedo),
        "the colours vary"
    );
    assert!(
        bytemuck::cast_slice::<Site, u8>(&whole) == bytemuck::cast_slice::<Site, u8>(&parts),
        "the split attributes read differently"
    );
}
