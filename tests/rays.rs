//! Ray queries on lavapipe against a CPU brute force (every triangle tested in f64): same
//! hit or miss, the same triangle except exact ties, distance relative error <= 1e-5; any-hit
//! and surface attributes likewise; batches past one binding and past 65,535 workgroups.

mod common;

use common::{Rng, brute_closest, gpu, grazes_an_edge, near_ties, random_soup};
use gpurad::gpu_scene::{GpuScene, flatten};
use gpurad::synth::room_with_spheres;
use gpurad::trace::{Hit, MISS, Pinhole, Ray, RayCaster, RayGen};

struct Setup {
    positions: Vec<f32>,
    normals: Vec<f32>,
    materials: Vec<u32>,
}

impl Setup {
    /// The geometry on the GPU and its BVH (the default builder).
    fn upload(&self) -> (GpuScene, gpurad::bvh::Bvh) {
        let g = gpu();
        let gs = GpuScene::upload_raw(g, &self.positions, &self.normals, &self.materials).unwrap();
        let bvh = common::scene_bvh(&gs);
        (gs, bvh)
    }

    fn from_scene(s: &gpurad::scene::Scene) -> Setup {
        Setup {
            positions: flatten(&s.positions),
            normals: flatten(&s.normals),
            materials: s.material_ids.clone(),
        }
    }
    fn n(&self) -> usize {
        self.positions.len() / 9
    }
    fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for (i, v) in self.positions.iter().enumerate() {
            lo[i % 3] = lo[i % 3].min(*v as f64);
            hi[i % 3] = hi[i % 3].max(*v as f64);
        }
        (lo, hi)
    }
}

/// Random rays: origins in the bounds (grown by 20%), uniform directions; a few with
/// finite tmax and tmin.
fn random_rays(s: &Setup, count: usize, seed: u64) -> Vec<Ray> {
    let (lo, hi) = s.bounds();
    let mut r = Rng(seed);
    (0..count)
        .map(|i| {
            let o = [0, 1, 2].map(|k| {
                let pad = 0.2 * (hi[k] - lo[k]).max(1e-3);
                r.range(lo[k] - pad, hi[k] + pad) as f32
            });
            let d = r.dir().map(|x| x as f32);
            let diag = ((0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f64>()).sqrt() as f32;
            let (tmin, tmax) = if i % 5 == 0 {
                (0.01 * diag, 0.5 * diag)
            } else {
                (0.0, f32::MAX)
            };
            Ray {
                origin: o,
                tmin,
                dir: d,
                tmax,
            }
        })
        .collect()
}

/// Compare GPU closest hits with the brute force; returns (hits, compared, ties) counts.
fn compare_closest(name: &str, s: &Setup, rays: &[Ray], hits: &[Hit]) -> (usize, usize) {
    let mut hit_count = 0;
    let mut ties = 0;
    for (i, (ray, h)) in rays.iter().zip(hits).enumerate() {
        let o = ray.origin.map(|x| x as f64);
        let d = ray.dir.map(|x| x as f64);
        let reference = brute_closest(&s.positions, o, d, ray.tmin as f64, ray.tmax as f64);
        match (reference, h.tri != MISS) {
            (None, false) => {}
            (Some(r), true) => {
                hit_count += 1;
                let rel = (h.t as f64 - r.t).abs() / r.t.max(1e-30);
                if h.tri as usize != r.tri {
                    // Allowed only for an exact tie: both triangles at the same distance
                    // (a shared edge or vertex, or coincident surfaces).
                    let tied = near_ties(&s.positions, o, d, r.t, 1e-5);
                    assert!(
                        tied.contains(&(h.tri as usize)) && rel <= 1e-5,
                        "{name} ray {i}: GPU hit triangle {} at {}, reference {} at {} (ties {tied:?})",
                        h.tri,
                        h.t,
                        r.tri,
                        r.t
                    );
                    ties += 1;
                } else {
                    assert!(
                        rel <= 1e-5,
                        "{name} ray {i}: t {} vs {} (rel {rel:e})",
                        h.t,
                        r.t
                    );
                    assert!(
                        (h.u as f64 - r.u).abs() < 1e-3 && (h.v as f64 - r.v).abs() < 1e-3,
                        "{name} ray {i}: barycentrics ({}, {}) vs ({}, {})",
                        h.u,
                        h.v,
                        r.u,
                        r.v
                    );
                }
            }
            (r, _) => {
                // Only a ray grazing an edge (within f32 rounding) may disagree on hit/miss.
                let graze = grazes_an_edge(&s.positions, o, d, ray.tmax as f64, 1e-5);
                assert!(graze, "{name} ray {i}: GPU {:?}, reference {:?}", h, r);
                ties += 1;
            }
        }
    }
    eprintln!(
        "{name}: {} rays, {hit_count} hits agree, {ties} edge ties",
        rays.len()
    );
    assert!(ties * 100 <= rays.len(), "{name}: too many ties ({ties})");
    (hit_count, ties)
}

fn check_scene(name: &str, s: &Setup, count: usize) {
    let g = gpu();
    let (gs, bvh) = s.upload();
    let caster = RayCaster::new(g).unwrap();
    let rays = random_rays(s, count, 0xC0FFEE ^ s.n() as u64);
    let (hits, surfaces) = caster.closest_with_surface(g, &bvh, &gs, &rays).unwrap();
    let (nhit, _) = compare_closest(name, s, &rays, &hits);
    assert!(
        nhit > 0 || s.n() == 0,
        "{name}: no ray hit anything; the test is not testing"
    );
    // Four rays a walk (wgsl/shared/traverse4.wgsl), over a batch whose last packet is
    // short (3 rays): the same brute force, and the single-ray walk's hits but at ties.
    let part = &rays[..rays.len() - rays.len().min(1)];
    let packed = caster
        .closest_by(g, &bvh, part, gpurad::trace::Walk::Four)
        .unwrap();
    compare_closest(&format!("{name}, four a walk"), s, part, &packed);
    // A hit may differ only by rounding (the GL path rounds the hand-vectorised arithmetic
    // otherwise: t, u and v in their last bits) or at a tie (another triangle at the same t).
    let mut differ = 0;
    for (i, (a, b)) in packed.iter().zip(&hits).enumerate() {
        if a != b {
            differ += 1;
            let rel = (a.t as f64 - b.t as f64).abs() / (b.t as f64).abs().max(1e-30);
            let same_point =
                a.tri == b.tri && (a.u - b.u).abs() <= 1e-5 && (a.v - b.v).abs() <= 1e-5;
            assert!(
                a.tri != MISS && b.tri != MISS && rel <= 1e-5 && (same_point || a.tri != b.tri),
                "{name} ray {i}: four a walk {a:?}, one a walk {b:?}"
            );
        }
    }
    eprintln!(
        "{name}: {differ} of {} hits differ from the single-ray walk's",
        part.len()
    );

    // Surface attributes: interpolated normal and material, computed directly.
    for (h, sf) in hits.iter().zip(&surfaces) {
        if h.tri == MISS {
            assert_eq!(sf.material, u32::MAX);
            continue;
        }
        let t = h.tri as usize;
        assert_eq!(sf.material, s.materials[t]);
        let w = [1.0 - h.u - h.v, h.u, h.v];
        let n: [f32; 3] =
            std::array::from_fn(|k| (0..3).map(|c| w[c] * s.normals[t * 9 + c * 3 + k]).sum());
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if len > 1e-6 {
            for k in 0..3 {
                assert!(
                    (sf.normal[k] - n[k] / len).abs() < 1e-4,
                    "normal {:?} vs {:?}",
                    sf.normal,
                    n
                );
            }
        }
    }

    // Any-hit: occluded iff the brute force finds a hit in (tmin, tmax), one ray an
    // invocation and four a walk (wgsl/shared/traverse4.wgsl `occluded4_opaque`, the walk of
    // the next-event estimation's shadow rays), the latter over the batch with a short
    // last packet.
    let occluded = caster.any(g, &bvh, &rays).unwrap();
    let occluded4 = caster
        .any_by(g, &bvh, part, gpurad::trace::Walk::Four)
        .unwrap();
    assert_eq!(occluded4.len(), part.len());
    let mut occ_count = [0usize; 2];
    for (walk, flags) in [("one a walk", &occluded), ("four a walk", &occluded4)] {
        for (i, (ray, &occ)) in rays.iter().zip(flags.iter()).enumerate() {
            let o = ray.origin.map(|x| x as f64);
            let d = ray.dir.map(|x| x as f64);
            let reference =
                brute_closest(&s.positions, o, d, ray.tmin as f64, ray.tmax as f64).is_some();
            occ_count[reference as usize] += 1;
            if reference != occ {
                assert!(
                    grazes_an_edge(&s.positions, o, d, ray.tmax as f64, 1e-5),
                    "{name} ray {i}, {walk}: any-hit {occ}, reference {reference}"
                );
            }
        }
    }
    // Both answers must occur, or the comparison proves nothing.
    assert!(
        s.n() == 0 || occ_count.iter().all(|&c| c > 0),
        "{name}: occluded / free rays {occ_count:?}"
    );
}

#[test]
fn closest_and_any_hit_match_brute_force_in_a_room() {
    let room = room_with_spheres(10.0, 3, 16, 9);
    check_scene("room", &Setup::from_scene(&room), 3000);
}

#[test]
fn closest_and_any_hit_match_brute_force_in_a_triangle_soup() {
    let positions = random_soup(800, 10.0, -5.0, 99);
    let n = positions.len() / 9;
    let s = Setup {
        normals: positions.clone(),
        materials: (0..n as u32).map(|i| i % 7).collect(),
        positions,
    };
    check_scene("soup", &s, 3000);
}

#[test]
fn closest_hit_matches_brute_force_on_scene_files() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let corpus = root.join("../shared/corpus/gltf");
    let mut files = vec![
        root.join("scenes/cornell_box.gltf"),
        root.join("scenes/textured_room.gltf"),
    ];
    if corpus.is_dir() {
        files.push(corpus.join("Duck/glTF/Duck.gltf"));
        files.push(corpus.join("CornellBox-Original/glTF/CornellBox-Original.gltf"));
    } else {
        eprintln!("SKIPPED corpus files: {} not found", corpus.display());
    }
    for f in files {
        if !f.exists() {
            eprintln!("SKIPPED {}: not found", f.display());
            continue;
        }
        let scene = gpurad::scene::load(&f, &Default::default()).unwrap_or_else(|e| panic!("{e}"));
        check_scene(
            &f.file_name().unwrap().to_string_lossy(),
            &Setup::from_scene(&scene),
            1500,
        );
    }
}

#[test]
fn generated_surface_rays_do_not_hit_their_own_surface() {
    // Rays leave sphere surfaces outward (cosine-weighted about the normal): a sphere is
    // convex, so a hit on the ray's own sphere can only be self-intersection.
    let g = gpu();
    let room = room_with_spheres(10.0, 2, 32, 17);
    let s = Setup::from_scene(&room);
    let (gs, bvh) = s.upload();
    let count = 20_000u32;
    let rb = g.storage("rays", count as u64 * 32).unwrap();
    let hb = g.storage("hits", count as u64 * 16).unwrap();
    let mut enc = g.device.create_command_encoder(&Default::default());
    RayGen::new(g)
        .unwrap()
        .encode_incoherent(g, &mut enc, &gs, &rb, count, 42)
        .unwrap();
    RayCaster::new(g)
        .unwrap()
        .encode_closest(g, &mut enc, &bvh, &rb, &hb, count as u64)
        .unwrap();
    g.queue.submit([enc.finish()]);
    let rays: Vec<Ray> = g.read(&rb, count as usize).unwrap();
    let hits: Vec<Hit> = g.read(&hb, count as usize).unwrap();
    let per_sphere = (s.n() - 12) / 4;
    let sphere_of = |t: u32| {
        if t < 12 {
            usize::MAX
        } else {
            (t as usize - 12) / per_sphere
        }
    };
    let mut from_spheres = 0;
    for (ray, h) in rays.iter().zip(&hits) {
        assert_ne!(
            h.tri, MISS,
            "a closed room: every ray hits something ({ray:?})"
        );
        // Which sphere the origin lies on: the nearest centre.
        let o = ray.origin;
        let on_sphere = (12..s.n()).find(|&t| {
            let c = common::tri_corners(&s.positions, t);
            (0..3).all(|k| {
                let lo = c.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min) - 1e-4;
                let hi = c.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max) + 1e-4;
                (o[k] as f64) >= lo && (o[k] as f64) <= hi
            })
        });
        if let Some(t) = on_sphere {
            from_spheres += 1;
            assert_ne!(
                sphere_of(h.tri),
                sphere_of(t as u32),
                "ray from sphere triangle {t} hit its own sphere at t = {}",
                h.t
            );
        }
        assert!(
            h.t > 1e-4,
            "hit at t = {} from {ray:?}: self-intersection",
            h.t
        );
    }
    assert!(
        from_spheres > 1000,
        "too few rays from spheres ({from_spheres}) for the test to mean much"
    );
}

#[test]
fn batches_past_one_binding_and_the_workgroup_limit_are_split_not_truncated() {
    // 4.2M rays: 134 MB of rays (over lavapipe's 128 MiB binding) and 65,600 workgroups of
    // 64 (over 65,535 per dimension), in a scene small enough to check every 997th ray.
    let g = gpu();
    let room = room_with_spheres(10.0, 1, 8, 5);
    let s = Setup::from_scene(&room);
    let (gs, bvh) = s.upload();
    let (width, height) = (2050u32, 2048u32);
    let count = (width * height) as u64;
    assert!(
        count * 32 > g.max_binding_bytes(),
        "test must exceed one binding"
    );
    let rb = g.storage_unbound("rays", count * 32).unwrap();
    let hb = g.storage_unbound("hits", count * 16).unwrap();
    let (lo, hi) = room.bounds();
    let cam = Pinhole::framing(lo, hi, 0.9);
    let mut enc = g.device.create_command_encoder(&Default::default());
    let raygen = RayGen::new(g).unwrap();
    raygen
        .encode_camera(g, &mut enc, &gs, &rb, width, height, &cam)
        .unwrap();
    RayCaster::new(g)
        .unwrap()
        .encode_closest(g, &mut enc, &bvh, &rb, &hb, count)
        .unwrap();
    g.queue.submit([enc.finish()]);
    let rays: Vec<Ray> = g.read(&rb, count as usize).unwrap();
    let hits: Vec<Hit> = g.read(&hb, count as usize).unwrap();
    let sample: Vec<usize> = (0..count as usize)
        .step_by(997)
        .chain([count as usize - 1])
        .collect();
    let rs: Vec<Ray> = sample.iter().map(|&i| rays[i]).collect();
    let hs: Vec<Hit> = sample.iter().map(|&i| hits[i]).collect();
    assert!(
        rs.iter().all(|r| r.dir != [0.0; 3]),
        "every ray was generated"
    );
    compare_closest("4.2M camera rays", &s, &rs, &hs);
}

/// The camera samples' sub-pixel positions (wgsl/ray_gen.wgsl, `cmj` in
/// wgsl/shared/rng.wgsl): the spp samples of each pixel lie one in each cell of the a x b
/// grid of `sample_grid` (a b = spp), sample k in cell (k % a, k / a), and, in x and in y
/// alone, one in each of spp strata. Read back from an orthographic camera, where a ray's
/// origin is its position on the image plane.
#[test]
fn camera_samples_are_multi_jittered_within_each_pixel() {
    let g = gpu();
    let tri = [0.0f32, 0.0, -1.0, 1.0, 0.0, -1.0, 0.0, 1.0, -1.0];
    let gs = GpuScene::upload_raw(g, &tri, &[0.0; 9], &[0]).unwrap();
    let raygen = RayGen::new(g).unwrap();
    // Plane coordinates 2 x = px + jx - 2 and 2 y = 2 - py - jy: exact in binary.
    let cam = Pinhole {
        eye: glam::Vec3::ZERO,
        forward: -glam::Vec3::Z,
        up: glam::Vec3::Y,
        yfov: 0.0,
        ortho: Some((2.0, 2.0)),
    };
    let (w, h) = (4u32, 4u32);
    for spp in [16u32, 12, 18, 7, 64] {
        let (a, b) = gpurad::trace::sample_grid(spp);
        assert_eq!(a * b, spp);
        let mut per_pixel = vec![Vec::new(); (w * h) as usize];
        for k in 0..spp {
            let rays_buf = g.storage("test camera rays", (w * h) as u64 * 32).unwrap();
            let mut enc = g.device.create_command_encoder(&Default::default());
            raygen
                .encode_camera_sample(
                    g,
                    &mut enc,
                    &gs,
                    &rays_buf,
                    w,
                    h,
                    &cam,
                    Some((9, k, spp)),
                    None,
                )
                .unwrap();
            g.queue.submit([enc.finish()]);
            let rays: Vec<Ray> = g.read(&rays_buf, (w * h) as usize).unwrap();
            for (i, r) in rays.iter().enumerate() {
                let (px, py) = ((i as u32 % w) as f32, (i as u32 / w) as f32);
                let jx = r.origin[0] + 2.0 - px;
                let jy = 2.0 - r.origin[1] - py;
                assert!(
                    (0.0..1.0).contains(&jx) && (0.0..1.0).contains(&jy),
                    "spp {spp}, sample {k}: ({jx}, {jy}) outside pixel {i}"
                );
                per_pixel[i].push((jx, jy));
            }
        }
        for (i, s) in per_pixel.iter().enumerate() {
            let cmj = &s[..];
            for (k, &(x, y)) in cmj.iter().enumerate() {
                let k = k as u32;
                assert_eq!(
                    ((x * a as f32) as u32, (y * b as f32) as u32),
                    (k % a, k / a),
                    "spp {spp}, pixel {i}: sample {k}'s cell"
                );
            }
            let distinct = |f: &dyn Fn(f32, f32) -> u32| {
                let mut v: Vec<u32> = cmj.iter().map(|&(x, y)| f(x, y)).collect();
                v.sort();
                v.dedup();
                v.len() as u32
            };
            let (fa, fb, fn_) = (a as f32, b as f32, (a * b) as f32);
            assert_eq!(
                distinct(&|x, y| (x * fa) as u32 + a * (y * fb) as u32),
                a * b,
                "spp {spp}, pixel {i}: an {a} x {b} cell holds two samples: {cmj:?}"
            );
            assert_eq!(
                distinct(&|x, _| (x * fn_) as u32),
                a * b,
                "spp {spp}, pixel {i}: x strata"
            );
            assert_eq!(
                distinct(&|_, y| (y * fn_) as u32),
                a * b,
                "spp {spp}, pixel {i}: y strata"
            );
        }
        // Pixels draw patterns of their own.
        assert_ne!(per_pixel[0], per_pixel[1], "spp {spp}");
    }
}
