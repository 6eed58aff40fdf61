//! The screen tiles where a camera ray can see an emitter (wgsl/emitter_tiles.wgsl,
//! src/solve/emitter_tiles.rs): the GPU's counts equal the CPU twin's exactly, and a render
//! that skips the emission-only samples' rays outside them is the same image, bit for bit.

mod common;

use common::gpu;
use glam::Vec3;
use gpurad::gpu_scene::{GpuMaterials, GpuScene};
use gpurad::scene::Scene;
use gpurad::solve::emitter_tiles::{EmitterTiles, tiles_reference};
use gpurad::solve::pipeline::{SolveOptions, Solver};
use gpurad::trace::Pinhole;

fn cornell() -> Scene {
    common::scene_file("cornell_box.gltf")
}

/// The views the tests look through: the box's own camera; inside the box, below the light
/// and looking up past it (the light's corners all in front); at the light's height, looking
/// along the ceiling (the light's corners on both sides of the camera plane: every tile);
/// looking down at the floor (the light wholly behind: no tile); orthographic from below.
fn views(scene: &Scene) -> Vec<(&'static str, Pinhole)> {
    let own = Pinhole::from_camera(&scene.cameras[0]);
    let look = |eye: Vec3, at: Vec3, up: Vec3, yfov: f32, ortho| Pinhole {
        eye,
        forward: (at - eye).normalize(),
        up,
        yfov,
        ortho,
    };
    vec![
        ("the scene's camera", own),
        (
            "below the light, looking up",
            look(
                Vec3::new(0.3, 2.0, 0.5),
                Vec3::new(-0.4, 5.48, 0.1),
                Vec3::Z,
                0.9,
                None,
            ),
        ),
        (
            "at the light's height",
            look(
                Vec3::new(0.0, 5.47, 0.0),
                Vec3::new(0.0, 5.47, -2.0),
                Vec3::Y,
                1.2,
                None,
            ),
        ),
        (
            "looking down",
            look(
                Vec3::new(0.0, 4.0, 0.0),
                Vec3::new(0.2, 0.0, 0.1),
                Vec3::Z,
                0.8,
                None,
            ),
        ),
        (
            "orthographic, from below",
            look(
                Vec3::new(0.0, 0.5, 0.0),
                Vec3::new(0.0, 5.0, 0.0),
                Vec3::Z,
                0.0,
                Some((1.5, 1.5)),
            ),
        ),
    ]
}

#[test]
fn the_gpu_tiles_equal_the_cpu_twin() {
    let g = gpu();
    let scene = cornell();
    let gs = GpuScene::upload(g, &scene).unwrap();
    let mats = GpuMaterials::upload(g, &scene).unwrap();
    let stage = EmitterTiles::new(g).unwrap();
    let positions: Vec<f32> = scene.positions.iter().flat_map(|p| p.to_array()).collect();
    let emissive: Vec<bool> = scene
        .material_ids
        .iter()
        .map(|&m| scene.materials[m as usize].emissive.max_element() > 0.0)
        .collect();
    assert_eq!(
        emissive.iter().filter(|&&e| e).count(),
        2,
        "the light's two triangles"
    );
    let mut seen = [false; 3];
    for (name, cam) in views(&scene) {
        for size in [(64, 64), (100, 37), (1000, 600)] {
            let t = stage.tiles(g, &gs, &mats, &cam, size).unwrap();
            let all: Vec<i32> = g
                .read(&t.buffer, (t.stride * (t.tiles_y + 1)) as usize)
                .unwrap();
            let got: Vec<i32> = (0..t.tiles_y)
                .flat_map(|y| all[(y * t.stride) as usize..][..t.tiles_x as usize].to_vec())
                .collect();
            let (tile, want) = tiles_reference(&positions, &emissive, &cam, size);
            assert_eq!(tile, t.tile, "{name} {size:?}");
            assert_eq!(got, want, "{name} {size:?}: tile counts");
            // The span: the covered tiles listed (as a set: the atomics order them), their
            // pixels counted by whole tiles, and its dispatch size per piece.
            let covered_tiles: Vec<u32> = (0..want.len() as u32)
                .filter(|&k| want[k as usize] > 0)
                .collect();
            let span: Vec<u32> = g.read(&t.span, 2 + covered_tiles.len()).unwrap();
            let count = covered_tiles.len() as u32 * tile * tile;
            assert_eq!(
                &span[..2],
                &[covered_tiles.len() as u32, count],
                "{name} {size:?}: span"
            );
            let mut listed = span[2..].to_vec();
            listed.sort_unstable();
            assert_eq!(listed, covered_tiles, "{name} {size:?}: the listed tiles");
            // Per piece of the span (pixel ranges over every tile's pixels), the dispatch
            // size over the span's indices in it: none for the pieces past its end.
            let capacity = gpurad::solve::emitter_tiles::span_capacity(size.0, size.1);
            assert_eq!(capacity, (t.tiles_x * t.tiles_y * tile * tile) as u64);
            let pieces: Vec<(u32, u32)> = g.caps.pixel_ranges(capacity as u32).collect();
            assert_eq!(t.pieces, pieces, "{name} {size:?}: pieces");
            // One pixel an invocation, then (after every piece's) four: 64 and 256 a
            // workgroup.
            let groups: Vec<u32> = g.read(&t.span_groups, 6 * pieces.len()).unwrap();
            for (half, per) in [(0, 64), (1, 256)] {
                for (k, &(first, len)) in pieces.iter().enumerate() {
                    let here = count.saturating_sub(first).min(len);
                    let folded = gpurad::gpu::kernel::indirect_size(
                        here.div_ceil(per),
                        g.limits.max_compute_workgroups_per_dimension,
                    );
                    let want_groups = if here == 0 { [0, 1, 1] } else { folded };
                    let at = 3 * (k + half * pieces.len());
                    assert_eq!(
                        groups[at..at + 3],
                        want_groups,
                        "{name} {size:?}: span groups of piece {k}, {per} a workgroup"
                    );
                }
            }
            let covered = want.iter().filter(|&&c| c > 0).count();
            seen[match covered {
                0 => 0,
                c if c == want.len() => 2,
                _ => 1,
            }] = true;
        }
    }
    // The views reach every case: no tile, some tiles, every tile.
    assert_eq!(seen, [true; 3], "no tile / some / every tile");
}

#[test]
fn the_tiles_hold_every_pixel_whose_rays_hit_an_emitter() {
    // Brute force over the pixels of the scene's camera: a ray through each corner and the
    // centre of every pixel that hits the light (the light's quad, by its plane) lies in a
    // covered tile, and the covered tiles are few (the test can fail both ways).
    let g = gpu();
    let scene = cornell();
    let gs = GpuScene::upload(g, &scene).unwrap();
    let mats = GpuMaterials::upload(g, &scene).unwrap();
    let cam = Pinhole::from_camera(&scene.cameras[0]);
    let (w, h) = (200u32, 200u32);
    let t = EmitterTiles::new(g)
        .unwrap()
        .tiles(g, &gs, &mats, &cam, (w, h))
        .unwrap();
    let all: Vec<i32> = g
        .read(&t.buffer, (t.stride * (t.tiles_y + 1)) as usize)
        .unwrap();
    let light: Vec<[f64; 3]> = scene
        .material_ids
        .iter()
        .enumerate()
        .filter(|(_, m)| scene.materials[**m as usize].emissive.max_element() > 0.0)
        .flat_map(|(i, _)| (0..3).map(move |j| i * 3 + j))
        .map(|v| scene.positions[v].as_dvec3().to_array())
        .collect();
    let (f, r, u) = cam.image_plane(w, h);
    let mut lit = 0;
    for py in 0..h {
        for px in 0..w {
            let hits = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (0.5, 0.5)]
                .iter()
                .any(|&(jx, jy)| {
                    let x = (px as f32 + jx) / w as f32 * 2.0 - 1.0;
                    let y = 1.0 - (py as f32 + jy) / h as f32 * 2.0;
                    let d = (f + x * r + y * u).normalize().as_dvec3().to_array();
                    let o = cam.eye.as_dvec3().to_array();
                    light.chunks(3).any(|tri| {
                        common::intersect(o, d, [tri[0], tri[1], tri[2]], 0.0, f64::MAX).is_some()
                    })
                });
            if hits {
                lit += 1;
                let c = all[((py / t.tile) * t.stride + px / t.tile) as usize];
                assert!(
                    c > 0,
                    "pixel ({px}, {py}) sees the light but its tile is empty"
                );
            }
        }
    }
    assert!(lit > 100, "the light covers {lit} pixels");
    let covered = (0..t.tiles_y)
        .flat_map(|y| (0..t.tiles_x).map(move |x| (x, y)))
        .filter(|&(x, y)| all[(y * t.stride + x) as usize] > 0)
        .count() as u32;
    let tiles = t.tiles_x * t.tiles_y;
    assert!(
        covered * 10 < tiles,
        "{covered} of {tiles} tiles covered: the light is a small part of the view"
    );
}

fn options(spp: u32) -> SolveOptions {
    SolveOptions {
        width: 40,
        height: 32,
        spp,
        ..common::small_solve()
    }
}

#[test]
fn skipping_the_dark_rays_gives_the_same_image_bit_for_bit() {
    let g = gpu();
    let scene = cornell();
    let mut solver = Solver::new(g).unwrap();
    // 32 samples: 16 shaded, 16 that take only the emitted radiance (in runs of one or two
    // between the shaded ones); 64 with 4 shaded: runs of up to 15, each one pass over the
    // span with the dark rays skipped (src/solve/render.rs), one sample at a time over the
    // whole image without.
    for (spp, shaded) in [(32, 16), (64, 4)] {
        solver.set_shaded_samples(shaded);
        let o = options(spp);
        let solved = solver.solve(g, &scene, &o, &|_| {}).unwrap();
        for (name, cam) in views(&scene) {
            solver.set_skip_dark_rays(true);
            let (a, _) = solver.render(g, &solved, &cam, &o, &|_| {}).unwrap();
            solver.set_skip_dark_rays(false);
            let (b, _) = solver.render(g, &solved, &cam, &o, &|_| {}).unwrap();
            let bits = |i: &gpurad::solve::render::Image| -> Vec<u32> {
                i.radiance.iter().flatten().map(|x| x.to_bits()).collect()
            };
            assert_eq!(bits(&a), bits(&b), "{name}, {spp} spp: the images differ");
            assert_eq!(a.gap_pixels, b.gap_pixels, "{name}, {spp} spp");
        }
    }
}
