//! Synthetic scenes built in code, for benchmarks that must compare across machines without
//! a file, and for tests: a closed room (inward-facing box) holding a grid of UV spheres.

use crate::scene::{LoadStats, Material, Scene};
use glam::{Vec2, Vec3, Vec4};

/// Append one triangle with flat normal (unit, from the winding).
fn push_tri(s: &mut Scene, a: Vec3, b: Vec3, c: Vec3, n: [Vec3; 3], mat: u32) {
    s.positions.extend([a, b, c]);
    s.normals.extend(n);
    s.uv_base.extend([Vec2::ZERO; 3]);
    s.uv_emissive.extend([Vec2::ZERO; 3]);
    s.colors.extend([Vec4::ONE; 3]);
    s.material_ids.push(mat);
}

/// A closed room `size` wide with `spheres_per_side`^2 spheres of `segments` x `rings`
/// quads each on its floor. Triangles = 12 + spheres * segments * (2 * rings - 2).
pub fn room_with_spheres(size: f32, spheres_per_side: u32, segments: u32, rings: u32) -> Scene {
    let mut s = Scene {
        materials: vec![
            Material {
                name: "walls".into(),
                base_color: Vec4::new(0.7, 0.7, 0.7, 1.0),
                ..Default::default()
            },
            Material {
                name: "spheres".into(),
                base_color: Vec4::new(0.5, 0.6, 0.8, 1.0),
                ..Default::default()
            },
        ],
        ..Default::default()
    };
    let h = size * 0.5;
    // Room: corners of [-h, h] x [0, size] x [-h, h]; each face wound to face inward.
    let c = |x: f32, y: f32, z: f32| Vec3::new(x * h, y * size, z * h);
    let quads = [
        (
            [
                c(-1., 0., -1.),
                c(-1., 0., 1.),
                c(1., 0., 1.),
                c(1., 0., -1.),
            ],
            Vec3::Y,
        ), // floor
        (
            [
                c(-1., 1., -1.),
                c(1., 1., -1.),
                c(1., 1., 1.),
                c(-1., 1., 1.),
            ],
            -Vec3::Y,
        ), // ceiling
        (
            [
                c(-1., 0., -1.),
                c(1., 0., -1.),
                c(1., 1., -1.),
                c(-1., 1., -1.),
            ],
            Vec3::Z,
        ), // back
        (
            [c(-1., 0., 1.), c(-1., 1., 1.), c(1., 1., 1.), c(1., 0., 1.)],
            -Vec3::Z,
        ), // front
        (
            [
                c(-1., 0., -1.),
                c(-1., 1., -1.),
                c(-1., 1., 1.),
                c(-1., 0., 1.),
            ],
            Vec3::X,
        ), // left
        (
            [c(1., 0., -1.), c(1., 0., 1.), c(1., 1., 1.), c(1., 1., -1.)],
            -Vec3::X,
        ), // right
    ];
    for (q, n) in quads {
        push_tri(&mut s, q[0], q[1], q[2], [n; 3], 0);
        push_tri(&mut s, q[0], q[2], q[3], [n; 3], 0);
    }
    let k = spheres_per_side.max(1);
    let cell = size / k as f32;
    let r = cell * 0.35;
    let point = |centre: Vec3, i: u32, j: u32| {
        let theta = std::f32::consts::PI * j as f32 / rings as f32;
        let phi = std::f32::consts::TAU * i as f32 / segments as f32;
        let n = Vec3::new(
            theta.sin() * phi.cos(),
            theta.cos(),
            theta.sin() * phi.sin(),
        );
        (centre + n * r, n)
    };
    for a in 0..k {
        for b in 0..k {
            let centre = Vec3::new(
                -h + cell * (a as f32 + 0.5),
                r * 1.2 + (a + b) as f32 % 3.0 * r * 0.5,
                -h + cell * (b as f32 + 0.5),
            );
            for j in 0..rings {
                for i in 0..segments {
                    let (p00, n00) = point(centre, i, j);
                    let (p10, n10) = point(centre, i + 1, j);
                    let (p01, n01) = point(centre, i, j + 1);
                    let (p11, n11) = point(centre, i + 1, j + 1);
                    // Outward CCW: (i, j) -> (i, j+1) -> (i+1, j+1) with phi growing towards +z.
                    if j != 0 {
                        push_tri(&mut s, p00, p10, p11, [n00, n10, n11], 1);
                    }
                    if j != rings - 1 {
                        push_tri(&mut s, p00, p11, p01, [n00, n11, n01], 1);
                    }
                }
            }
        }
    }
    // A camera inside the room, near the front wall and above the spheres, looking at the
    // back corner, so camera rays see the room as a user's would.
    let eye = Vec3::new(-0.8 * h, 0.6 * size, 0.9 * h);
    let target = Vec3::new(0.3 * h, 0.1 * size, -0.6 * h);
    s.cameras.push(crate::scene::Camera {
        name: "inside".into(),
        projection: crate::scene::Projection::Perspective {
            yfov: 1.0,
            aspect_ratio: None,
            znear: 0.01,
            zfar: None,
        },
        world_from_camera: glam::Mat4::look_at_rh(eye, target, Vec3::Y).inverse(),
    });
    let t = s.positions.len() as u64 / 3;
    s.stats = LoadStats {
        triangles_drawn: t,
        ..Default::default()
    };
    s.source = "synthetic room".into();
    s
}

/// The fixed benchmark scene: about 1M triangles (12 + 100 spheres of 64 x 79 quads).
pub fn benchmark_room() -> Scene {
    room_with_spheres(20.0, 10, 64, 79)
}

/// The benchmark room with about `triangles` triangles (100 spheres, finer or coarser).
pub fn benchmark_room_of(triangles: u64) -> Scene {
    if (990_000..=1_010_000).contains(&triangles) {
        return benchmark_room();
    }
    let per_sphere = (triangles.saturating_sub(12) / 100).max(8) as f64;
    // segments * (2 rings - 2) triangles per sphere, with segments ~ 0.8 rings.
    let rings = ((per_sphere / 1.6).sqrt().round() as u32).max(3);
    let segments = ((per_sphere / (2.0 * rings as f64 - 2.0)).round() as u32).max(3);
    room_with_spheres(20.0, 10, segments, rings)
}
