//! Shared test support: the lavapipe (or other Vulkan) device, and the CPU references the GPU
//! stages are compared with. Each reference is the obvious algorithm, in f64 where it
//! matters, so a disagreement points at the GPU side.

#![allow(dead_code, reason = "each test binary uses a different subset")]

pub mod cli;

use gpurad::bvh::{Aabb, BvhHost, BvhNode, INVALID, LEAF_BIT, TriAccel, union};
use gpurad::gpu::{BackendChoice, Gpu};
use std::sync::OnceLock;

/// The scene BVH of an uploaded scene, as the solve builds it (the default preset).
pub fn scene_bvh(gs: &gpurad::gpu_scene::GpuScene) -> gpurad::bvh::Bvh {
    gpurad::bvh::BvhBuilder::new(gpu())
        .unwrap()
        .build(
            gpu(),
            &gs.positions,
            gs.num_tris,
            &gpurad::bvh::BuildOptions::default_preset(),
        )
        .unwrap()
}

/// `scene` on the GPU: its triangles, its materials and its tree, built as the solve builds
/// it (`BvhBuilder::build_scene`: the default preset, materials attached for the alpha test).
pub fn uploaded(
    scene: &gpurad::scene::Scene,
) -> (
    gpurad::gpu_scene::GpuScene,
    gpurad::gpu_scene::GpuMaterials,
    gpurad::bvh::Bvh,
) {
    let g = gpu();
    let gs = gpurad::gpu_scene::GpuScene::upload(g, scene).unwrap();
    let mats = gpurad::gpu_scene::GpuMaterials::upload(g, scene).unwrap();
    let bvh = gpurad::bvh::BvhBuilder::new(g)
        .unwrap()
        .build_scene(g, &gs, &mats)
        .unwrap();
    (gs, mats, bvh)
}

/// `n` sites of an uploaded scene (seed `site_seed`) and the next-event estimate of the
/// emitters' direct irradiance there for each `(rays, slots)` of `calls`: the mean of
/// `slots` calls of `rays` shadow rays each, the slots of one stratified pattern.
pub fn nee_at_sites(
    (gs, mats, bvh): (
        &gpurad::gpu_scene::GpuScene,
        &gpurad::gpu_scene::GpuMaterials,
        &gpurad::bvh::Bvh,
    ),
    n: u32,
    site_seed: u32,
    calls: &[(u32, u32)],
) -> (Vec<gpurad::solve::centroids::Site>, Vec<Vec<[f32; 4]>>) {
    let g = gpu();
    let (sites, _) = gpurad::solve::centroids::CentroidSampler::new(g)
        .unwrap()
        .sample(g, gs, mats, n, site_seed)
        .unwrap();
    let nee = gpurad::solve::nee::EmitterSampler::new(g).unwrap();
    let cdf = nee.cdf(g, gs, mats).unwrap();
    let estimates = calls
        .iter()
        .map(|&(rays, slots)| {
            let mut mean = vec![[0.0f32; 4]; n as usize];
            for slot in 0..slots {
                let part: Vec<[f32; 4]> = g
                    .read(
                        &nee.irradiance(g, bvh, gs, mats, &cdf, &sites, rays, 3, (slot, slots))
                            .unwrap(),
                        n as usize,
                    )
                    .unwrap();
                for (m, p) in mean.iter_mut().zip(&part) {
                    for c in 0..4 {
                        m[c] += p[c] / slots as f32;
                    }
                }
            }
            mean
        })
        .collect();
    (g.read(&sites.buffer, n as usize).unwrap(), estimates)
}

/// One device per test binary (pipeline compilation on lavapipe is slow enough to share).
pub fn gpu() -> &'static Gpu {
    static GPU: OnceLock<Gpu> = OnceLock::new();
    GPU.get_or_init(|| {
        Gpu::open(
            std::env::var("GPURAD_TEST_ADAPTER").ok().as_deref(),
            test_backends(),
        )
        .expect("tests need a Vulkan adapter: apt-get install mesa-vulkan-drivers (lavapipe)")
    })
}

/// The backends the tests enumerate: Vulkan, or every backend with `GPURAD_TEST_BACKEND=all`
/// (so `GPURAD_TEST_BACKEND=all GPURAD_TEST_ADAPTER=1` runs a test binary on the GL adapter:
/// RELIABILITY.md "Across adapters").
pub fn test_backends() -> BackendChoice {
    match std::env::var("GPURAD_TEST_BACKEND").as_deref() {
        Ok("all") => BackendChoice::All,
        Ok("vulkan") | Err(_) => BackendChoice::Vulkan,
        Ok(other) => panic!("GPURAD_TEST_BACKEND={other}: expected vulkan or all"),
    }
}

/// Small deterministic RNG (SplitMix64) so tests need no crate and repeat exactly.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e3779b97f4a7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
        z ^ (z >> 31)
    }
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn f32(&mut self) -> f32 {
        self.f64() as f32
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.f64()
    }
    /// Uniform direction on the sphere.
    pub fn dir(&mut self) -> [f64; 3] {
        let z = self.range(-1.0, 1.0);
        let phi = self.range(0.0, std::f64::consts::TAU);
        let r = (1.0 - z * z).sqrt();
        [r * phi.cos(), r * phi.sin(), z]
    }
}

pub fn tri_corners(positions: &[f32], i: usize) -> [[f64; 3]; 3] {
    let p = &positions[i * 9..i * 9 + 9];
    [0, 1, 2].map(|c| [p[c * 3] as f64, p[c * 3 + 1] as f64, p[c * 3 + 2] as f64])
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// A brute-force hit: the closest triangle, its distance and barycentrics, and how close
/// the hit lies to the triangle's edges (min barycentric, scaled to the ray's direction):
/// hits within a few ULPs of an edge may legitimately go to the neighbour.
#[derive(Debug, Clone, Copy)]
pub struct RefHit {
    pub t: f64,
    pub tri: usize,
    pub u: f64,
    pub v: f64,
    pub edge_margin: f64,
}

/// Moller-Trumbore in f64 against one triangle; (t, u, v) for tmin < t < tmax.
pub fn intersect(
    o: [f64; 3],
    d: [f64; 3],
    c: [[f64; 3]; 3],
    tmin: f64,
    tmax: f64,
) -> Option<(f64, f64, f64)> {
    let e1 = sub(c[1], c[0]);
    let e2 = sub(c[2], c[0]);
    let p = cross(d, e2);
    let det = dot(e1, p);
    if det == 0.0 {
        return None;
    }
    let s = sub(o, c[0]);
    let u = dot(s, p) / det;
    let q = cross(s, e1);
    let v = dot(d, q) / det;
    let t = dot(e2, q) / det;
    (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > tmin && t < tmax).then_some((t, u, v))
}

/// Closest hit over every triangle (the reference for trace_closest).
pub fn brute_closest(
    positions: &[f32],
    o: [f64; 3],
    d: [f64; 3],
    tmin: f64,
    tmax: f64,
) -> Option<RefHit> {
    let n = positions.len() / 9;
    let mut best: Option<RefHit> = None;
    for i in 0..n {
        if let Some((t, u, v)) = intersect(
            o,
            d,
            tri_corners(positions, i),
            tmin,
            best.map_or(tmax, |b| b.t),
        ) {
            best = Some(RefHit {
                t,
                tri: i,
                u,
                v,
                edge_margin: u.min(v).min(1.0 - u - v),
            });
        }
    }
    best
}

/// Every hit within `tol` (relative) of the closest distance, and the smallest edge margin
/// over the triangles the ray passes near: used to decide whether a disagreement is a tie.
pub fn near_ties(positions: &[f32], o: [f64; 3], d: [f64; 3], t: f64, tol: f64) -> Vec<usize> {
    let n = positions.len() / 9;
    (0..n)
        .filter(|&i| {
            intersect(o, d, tri_corners(positions, i), 0.0, f64::INFINITY)
                .is_some_and(|(ti, _, _)| (ti - t).abs() <= tol * t.abs().max(1e-30))
        })
        .collect()
}

/// Whether the ray passes within `eps` (barycentric) of any triangle's edge at a distance
/// below tmax: such rays may hit or miss in f32.
pub fn grazes_an_edge(positions: &[f32], o: [f64; 3], d: [f64; 3], tmax: f64, eps: f64) -> bool {
    let n = positions.len() / 9;
    (0..n).any(|i| {
        let c = tri_corners(positions, i);
        let e1 = sub(c[1], c[0]);
        let e2 = sub(c[2], c[0]);
        let p = cross(d, e2);
        let det = dot(e1, p);
        if det.abs() < 1e-300 {
            return false;
        }
        let s = sub(o, c[0]);
        let u = dot(s, p) / det;
        let q = cross(s, e1);
        let v = dot(d, q) / det;
        let t = dot(e2, q) / det;
        let w = 1.0 - u - v;
        t > -eps
            && t < tmax * (1.0 + eps)
            && u > -eps
            && v > -eps
            && w > -eps
            && (u.abs() < eps || v.abs() < eps || w.abs() < eps)
    })
}

/// Reference CPU BVH: top-down binned SAH (16 bins over centroids, the best axis), split to
/// one triangle per leaf like the GPU builders, in the same node layout so
/// `BvhHost::sah_cost` scores all trees the same way.
pub fn binned_sah_build(positions: &[f32]) -> BvhHost {
    let n = positions.len() / 9;
    let boxes: Vec<Aabb> = (0..n)
        .map(|i| {
            let c = tri_corners(positions, i);
            let lo = [0, 1, 2].map(|k| c.iter().map(|p| p[k] as f32).fold(f32::INFINITY, f32::min));
            let hi = [0, 1, 2].map(|k| {
                c.iter()
                    .map(|p| p[k] as f32)
                    .fold(f32::NEG_INFINITY, f32::max)
            });
            (lo, hi)
        })
        .collect();
    let mut b = BinnedSah {
        cent: boxes
            .iter()
            .map(|(l, h)| [0, 1, 2].map(|k| 0.5 * (l[k] + h[k])))
            .collect(),
        boxes,
        order: (0..n).collect(),
        nodes: Vec::new(),
        leaf_order: Vec::new(),
    };
    match n {
        0 => {
            return BvhHost {
                nodes: vec![BvhNode::EMPTY],
                tris: vec![],
            };
        }
        1 => {
            let bx = b.boxes[0];
            b.nodes.push(BvhNode {
                lmin: bx.0,
                lmax: bx.1,
                left: LEAF_BIT,
                right: INVALID,
                ..BvhNode::EMPTY
            });
            b.leaf_order.push(0);
        }
        _ => {
            b.build(0, n);
        }
    }
    let tris = b
        .leaf_order
        .iter()
        .map(|&i| {
            let p = &positions[i * 9..i * 9 + 9];
            TriAccel {
                v0: [p[0], p[1], p[2]],
                id: i as u32,
                e1: [p[3] - p[0], p[4] - p[1], p[5] - p[2]],
                pad0: 0,
                e2: [p[6] - p[0], p[7] - p[1], p[8] - p[2]],
                pad1: 0,
            }
        })
        .collect();
    BvhHost {
        nodes: b.nodes,
        tris,
    }
}

const EMPTY_BOX: Aabb = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
const BINS: usize = 16;

fn box_area(b: Aabb) -> f64 {
    let d = [0, 1, 2].map(|k| (b.1[k] - b.0[k]).max(0.0) as f64);
    2.0 * (d[0] * d[1] + d[1] * d[2] + d[2] * d[0])
}

struct BinnedSah {
    boxes: Vec<Aabb>,
    cent: Vec<[f32; 3]>,
    order: Vec<usize>,
    nodes: Vec<BvhNode>,
    leaf_order: Vec<usize>,
}

impl BinnedSah {
    fn bin(&self, i: usize, axis: usize, cb: Aabb) -> usize {
        let ext = cb.1[axis] - cb.0[axis];
        (((self.cent[i][axis] - cb.0[axis]) / ext * BINS as f32) as usize).min(BINS - 1)
    }

    /// The subtree over order[lo..hi]: its child reference and box.
    fn build(&mut self, lo: usize, hi: usize) -> (u32, Aabb) {
        if hi - lo == 1 {
            let j = self.leaf_order.len() as u32;
            self.leaf_order.push(self.order[lo]);
            return (LEAF_BIT | j, self.boxes[self.order[lo]]);
        }
        let me = self.nodes.len();
        self.nodes.push(BvhNode::EMPTY);
        let cb = self.order[lo..hi]
            .iter()
            .fold(EMPTY_BOX, |a, &i| union(a, (self.cent[i], self.cent[i])));
        let mut best = (f64::INFINITY, 0usize, 0usize);
        for axis in 0..3 {
            if cb.1[axis] - cb.0[axis] <= 0.0 {
                continue;
            }
            let mut bins = [(EMPTY_BOX, 0usize); BINS];
            for &i in &self.order[lo..hi] {
                let b = &mut bins[self.bin(i, axis, cb)];
                *b = (union(b.0, self.boxes[i]), b.1 + 1);
            }
            for s in 1..BINS {
                let merge = |r: &[(Aabb, usize)]| {
                    r.iter()
                        .fold((EMPTY_BOX, 0), |a, b| (union(a.0, b.0), a.1 + b.1))
                };
                let (l, r) = (merge(&bins[..s]), merge(&bins[s..]));
                if l.1 == 0 || r.1 == 0 {
                    continue;
                }
                let c = box_area(l.0) * l.1 as f64 + box_area(r.0) * r.1 as f64;
                if c < best.0 {
                    best = (c, axis, s);
                }
            }
        }
        let mid = if best.0.is_finite() {
            let (axis, s) = (best.1, best.2);
            let mut m = lo;
            for k in lo..hi {
                if self.bin(self.order[k], axis, cb) < s {
                    self.order.swap(k, m);
                    m += 1;
                }
            }
            m
        } else {
            (lo + hi) / 2 // all centroids equal: split in the middle
        };
        let (l, lb) = self.build(lo, mid);
        let (r, rb) = self.build(mid, hi);
        self.nodes[me] = BvhNode {
            lmin: lb.0,
            left: l,
            lmax: lb.1,
            right: r,
            rmin: rb.0,
            pad0: 0,
            rmax: rb.1,
            pad1: 0,
        };
        (me as u32, union(lb, rb))
    }
}

/// A triangle soup of `n` random small triangles in a cube of side `scale` at `offset`.
pub fn random_soup(n: usize, scale: f64, offset: f64, seed: u64) -> Vec<f32> {
    let mut r = Rng(seed);
    let mut out = Vec::with_capacity(n * 9);
    for _ in 0..n {
        let c = [0, 1, 2].map(|_| offset + r.range(0.0, scale));
        for _ in 0..3 {
            for ck in c {
                out.push((ck + r.range(-0.05, 0.05) * scale) as f32);
            }
        }
    }
    out
}

/// CPU twin of `trace_closest` in wgsl/shared/traverse.wgsl over a downloaded tree: the
/// same ordered traversal, in f64, counting node visits and triangle tests (for benchmarks
/// of traversal cost; the GPU kernel is compared against `brute_closest`).
pub fn traverse_counting(
    host: &BvhHost,
    o: [f64; 3],
    d: [f64; 3],
) -> (Option<(f64, u32)>, u32, u32) {
    if host.tris.is_empty() {
        return (None, 0, 0);
    }
    let inv = d.map(|x| {
        1.0 / if x.abs() < 1e-30 {
            1e-30f64.copysign(x)
        } else {
            x
        }
    });
    let entry = |lo: [f32; 3], hi: [f32; 3], tmax: f64| -> f64 {
        let mut tn = 0.0f64;
        let mut tf = tmax;
        for k in 0..3 {
            let a = (lo[k] as f64 - o[k]) * inv[k];
            let b = (hi[k] as f64 - o[k]) * inv[k];
            tn = tn.max(a.min(b));
            tf = tf.min(a.max(b));
        }
        if tn <= tf * 1.0000004 {
            tn
        } else {
            f64::INFINITY
        }
    };
    let mut best: Option<(f64, u32)> = None;
    let (mut visits, mut tests) = (0u32, 0u32);
    let mut stack = vec![0u32];
    while let Some(n) = stack.pop() {
        visits += 1;
        let node = host.nodes[n as usize];
        let tmax = best.map_or(f64::INFINITY, |b| b.0);
        let mut next = Vec::new();
        for (c, lo, hi) in node.children() {
            let t = entry(lo, hi, best.map_or(tmax, |b| b.0));
            if t.is_infinite() {
                continue;
            }
            if c & LEAF_BIT != 0 {
                tests += 1;
                let tri = host.tris[(c & !LEAF_BIT) as usize];
                let v0 = tri.v0.map(|x| x as f64);
                let c3 = [
                    v0,
                    [0, 1, 2].map(|k| v0[k] + tri.e1[k] as f64),
                    [0, 1, 2].map(|k| v0[k] + tri.e2[k] as f64),
                ];
                if let Some((t, _, _)) =
                    intersect(o, d, c3, 0.0, best.map_or(f64::INFINITY, |b| b.0))
                {
                    best = Some((t, tri.id));
                }
            } else {
                next.push((t, c));
            }
        }
        next.sort_by(|a, b| b.0.total_cmp(&a.0)); // far first on the stack, near popped next
        stack.extend(next.into_iter().map(|(_, c)| c));
    }
    (best, visits, tests)
}

/// The synthetic room with spheres (`gpurad::synth::room_with_spheres(10, 2, 12, 7)`), with
/// every fifth triangle in a double-sided material (sites on both faces): walls meeting at
/// corners and surfaces facing both ways, for the radii and the gap fill.
pub fn two_sided_room() -> gpurad::scene::Scene {
    let mut room = gpurad::synth::room_with_spheres(10.0, 2, 12, 7);
    room.materials.push(gpurad::scene::Material {
        name: "two-sided".into(),
        double_sided: true,
        ..Default::default()
    });
    for (i, m) in room.material_ids.iter_mut().enumerate() {
        if i % 5 == 0 {
            *m = 2;
        }
    }
    room
}

/// A scene of `scenes/`.
pub fn scene_file(name: &str) -> gpurad::scene::Scene {
    gpurad::scene::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenes")
            .join(name),
        &Default::default(),
    )
    .unwrap()
}

/// A solved scene's lambda, `[f32; 4]` per element.
pub fn lambda(s: &gpurad::solve::pipeline::SolvedScene) -> Vec<[f32; 4]> {
    gpu().read(&s.lambda, s.sites.count as usize).unwrap()
}

/// The largest channel difference of `a` from `b`, relative to `b`'s peak (which must not
/// be 0: a solution of 0 would hide every difference).
pub fn max_rel_diff(a: &[[f32; 4]], b: &[[f32; 4]]) -> f64 {
    let peak = b
        .iter()
        .flat_map(|v| v[..3].iter())
        .fold(0.0f64, |m, &x| m.max(x.abs() as f64));
    assert!(
        peak > 0.0,
        "the reference solution is 0: no centroid on the light"
    );
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| (0..3).map(move |c| (x[c] as f64 - y[c] as f64).abs()))
        .fold(0.0, f64::max)
        / peak
}

/// A small solve and render for tests: 600 elements, the gather with 16 rays an element and
/// full lists, phi_L with the physical kernel and the solve's default radii (the occlusion
/// bound and the gap fill included) and groups, a tolerance of 1e-4 in at most 200 iterations, seed 3, a 32 x 32
/// image at 1 spp in pixel mode with one NEE ray. Each test states what it changes (`SolveOptions { rays: 32,
/// ..common::small_solve() }`).
pub fn small_solve() -> gpurad::solve::pipeline::SolveOptions {
    gpurad::solve::pipeline::SolveOptions {
        sampling: gpurad::solve::pipeline::Sampling::Count(600),
        transfer: Some(gpurad::solve::pipeline::TransferKind::Gather),
        rays: 16,
        gather_lists: Default::default(),
        neighbors: 10,
        radius_neighbors: gpurad::solve::radii::NeighborSet::DEFAULT,
        gap_probes: gpurad::solve::coverage::DEFAULT_PROBES,
        radius_occlusion: gpurad::solve::occlusion::DEFAULT_REACH,
        basis_groups: gpurad::solve::bases::BasisGroups::DEFAULT,
        basis: gpurad::solve::bases::Basis::Lehtinen,
        weights: gpurad::solve::integrals::PairwiseWeights::Integral,
        kernel: gpurad::solve::jacobi::TransportKernel::Physical,
        tolerance: 1e-4,
        max_iterations: 200,
        iteration: gpurad::solve::jacobi::Iteration::DEFAULT,
        seed: 3,
        width: 32,
        height: 32,
        spp: 1,
        direct: gpurad::solve::render::DirectMode::Pixel,
        nee: 1,
    }
}

/// The direction (not normalised) of the ray through the centre of pixel `i` (row-major) of
/// a `width` x `height` image from `cam`, as wgsl/ray_gen.wgsl spans the image plane.
pub fn pixel_centre_dir(
    cam: &gpurad::trace::Pinhole,
    width: u32,
    height: u32,
    i: usize,
) -> glam::DVec3 {
    let (f, r, u) = cam.image_plane(width, height);
    let (x, y) = ((i as u32 % width) as f32, (i as u32 / width) as f32);
    let sx = 2.0 * (x + 0.5) / width as f32 - 1.0;
    let sy = 1.0 - 2.0 * (y + 0.5) / height as f32;
    (f + r * sx + u * sy).as_dvec3()
}

/// `n` sites of `scene` sampled with `seed` (`uploaded`'s tree, as the solve builds it) and
/// the emission stage at them: (sites, epsilon, direct irradiance from the punctual lights).
pub fn emission_at_sites(
    scene: &gpurad::scene::Scene,
    n: u32,
    seed: u32,
) -> (
    Vec<gpurad::solve::centroids::Site>,
    Vec<[f32; 4]>,
    Vec<[f32; 4]>,
) {
    use gpurad::solve::centroids::CentroidSampler;
    use gpurad::solve::emission::{EmissionStage, gpu_lights};
    let g = gpu();
    let (gs, mats, bvh) = uploaded(scene);
    let (sites, _) = CentroidSampler::new(g)
        .unwrap()
        .sample(g, &gs, &mats, n, seed)
        .unwrap();
    let ev = EmissionStage::new(g)
        .unwrap()
        .compute(g, &bvh, &gs, &gpu_lights(scene), &sites)
        .unwrap();
    (
        g.read(&sites.buffer, n as usize).unwrap(),
        g.read(&ev.epsilon, n as usize).unwrap(),
        g.read(&ev.direct_irradiance, n as usize).unwrap(),
    )
}

/// Append `count` small quads (edge `edge`, facing down, material 0) scattered over
/// |x|, |z| < `half` at heights `y0 .. y0 + depth`: a canopy a shadow ray walks many nodes of
/// the tree through (tests of llvmpipe's loop limit, src/gpu/mod.rs `Gpu::loop_limit`).
pub fn add_canopy(
    s: &mut gpurad::scene::Scene,
    count: u32,
    half: f32,
    (y0, depth): (f32, f32),
    edge: f32,
) {
    use glam::{Vec2, Vec3, Vec4};
    let mut state = 0x2545_f491u32;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 17;
        state ^= state << 5;
        state as f32 / u32::MAX as f32
    };
    for _ in 0..count {
        let c = Vec3::new(
            (next() * 2.0 - 1.0) * half,
            y0 + next() * depth,
            (next() * 2.0 - 1.0) * half,
        );
        let (a, b) = (Vec3::new(edge, 0.0, 0.0), Vec3::new(0.0, 0.0, edge));
        // Wound to face -Y: a x (a + b) = a x b points down.
        for t in [[c, c + a, c + a + b], [c, c + a + b, c + b]] {
            s.positions.extend(t);
            s.normals.extend([-Vec3::Y; 3]);
            s.uv_base.extend([Vec2::ZERO; 3]);
            s.uv_emissive.extend([Vec2::ZERO; 3]);
            s.colors.extend([Vec4::ONE; 3]);
            s.material_ids.push(0);
        }
    }
}

/// (RMS difference / mean, largest difference / peak, pixels that differ) of two images.
pub fn image_difference(
    a: &gpurad::solve::render::Image,
    b: &gpurad::solve::render::Image,
) -> (f64, f64, usize) {
    let (mut sq, mut sum, mut peak, mut largest, mut differ) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0);
    for (p, q) in a.radiance.iter().zip(&b.radiance) {
        let mut this = 0.0f64;
        for c in 0..3 {
            let d = (p[c] as f64 - q[c] as f64).abs();
            sq += d * d;
            sum += p[c] as f64;
            peak = peak.max(p[c] as f64);
            this = this.max(d);
        }
        largest = largest.max(this);
        differ += (this > 0.0) as usize;
    }
    let count = a.radiance.len() as f64 * 3.0;
    assert!(sum > 0.0, "a black image hides every difference");
    ((sq / count).sqrt() / (sum / count), largest / peak, differ)
}
