//! The coverage-gap fill (src/solve/coverage.rs, wgsl/fill_gaps.wgsl) on lavapipe against a
//! brute-force twin in f64: which probes no element covers at the nominal radii, the
//! nearest facing centroid of each, and the grown radius of every element; then that the
//! grown basis covers the probes, that the fill gives the same radii twice, that the caps
//! bound a growth, that the fixed probes (small faces' barycentres, large faces' edges)
//! lie where they should, that a fill over several batches keeps each batch's growth, and
//! that a render's coverage gaps close.

mod common;

use common::gpu;
use gpurad::bvh::BvhBuilder;
use gpurad::gpu_scene::{GpuMaterials, GpuScene};
use gpurad::solve::bases::{Basis, BasisEvaluator};
use gpurad::solve::centroids::{CentroidSampler, Site};
use gpurad::solve::coverage::{FillStats, GapFiller, MAX_GROWTH, REACH};
use gpurad::solve::pipeline::{Sampling, SolveOptions, Solver};
use gpurad::solve::radii::{NeighborSet, RadiusFinder};
use gpurad::solve::support_grid::SupportGrid;

fn dot(a: [f32; 3], b: [f32; 3]) -> f64 {
    (0..3).map(|k| a[k] as f64 * b[k] as f64).sum()
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f64 {
    (0..3)
        .map(|k| (a[k] as f64 - b[k] as f64).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// What the twin expects of one probe.
enum Expect {
    Covered,
    /// A gap whose nearest facing site grows to this radius.
    Grows(usize, f64),
    /// A gap left as it is (no facing site, or one beyond MAX_GROWTH).
    Left,
    /// Within rounding of a support's edge, or of a tie between two nearest sites: f32 may
    /// decide either way.
    Unsure,
}

/// `caps`: the radii whose MAX_GROWTH multiple bounds a growth (`Radii::caps`, or `radii`).
fn expect(p: &Site, sites: &[Site], radii: &[[f32; 2]], caps: &[[f32; 2]]) -> Expect {
    let mut unsure = false;
    for (s, r) in sites.iter().zip(radii) {
        if dot(p.normal, s.normal) <= 0.0 {
            continue;
        }
        let x = dist(p.position, s.position) / r[1] as f64;
        if x < 1.0 - 1e-4 {
            return Expect::Covered;
        }
        unsure |= x < 1.0 + 1e-4;
    }
    if unsure {
        return Expect::Unsure;
    }
    let mut near: Vec<(f64, usize)> = sites
        .iter()
        .enumerate()
        .filter(|(_, s)| dot(p.normal, s.normal) > 0.0)
        .map(|(k, s)| (dist(p.position, s.position), k))
        .collect();
    near.sort_by(|a, b| a.0.total_cmp(&b.0));
    let Some(&(d, k)) = near.first() else {
        return Expect::Left;
    };
    if near.get(1).is_some_and(|&(d2, _)| d2 - d <= 1e-6 * d2) {
        return Expect::Unsure;
    }
    let need = d * REACH as f64;
    let cap = caps[k][1] as f64 * MAX_GROWTH as f64;
    if (need - cap).abs() <= 1e-5 * cap {
        Expect::Unsure
    } else if need > cap {
        Expect::Left
    } else {
        Expect::Grows(k, need)
    }
}

/// A room of sites with small supports (m = 3: the random sampling leaves many gaps) and
/// area-uniform probes, on the GPU and read back.
struct Fixture {
    evaluator: BasisEvaluator,
    filler: GapFiller,
    sites: gpurad::solve::centroids::Sites,
    radii: gpurad::solve::radii::Radii,
    probes: gpurad::solve::centroids::Sites,
    host_sites: Vec<Site>,
    host_probes: Vec<Site>,
    nominal: Vec<[f32; 2]>,
    diag: f32,
}

const N: u32 = 500;
const PROBES: u32 = 20_000;

fn fixture() -> Fixture {
    let g = gpu();
    let scene = common::two_sided_room();
    let gs = GpuScene::upload(g, &scene).unwrap();
    let mats = GpuMaterials::upload(g, &scene).unwrap();
    let sampler = CentroidSampler::new(g).unwrap();
    let builder = BvhBuilder::new(g).unwrap();
    let (mut sites, _) = sampler.sample(g, &gs, &mats, N, 9).unwrap();
    let radii = RadiusFinder::new(g)
        .unwrap()
        .compute_ordered(g, &builder, &mut sites, (3, NeighborSet::Facing))
        .unwrap();
    let (lo, hi) = scene.bounds();
    let (probes, _) = sampler.sample(g, &gs, &mats, PROBES, 77).unwrap();
    Fixture {
        host_sites: g.read(&sites.buffer, N as usize).unwrap(),
        host_probes: g.read(&probes.buffer, PROBES as usize).unwrap(),
        nominal: g.read(&radii.buffer, N as usize).unwrap(),
        evaluator: BasisEvaluator::new(g).unwrap(),
        filler: GapFiller::new(g).unwrap(),
        diag: (hi - lo).length(),
        sites,
        radii,
        probes,
    }
}

impl Fixture {
    /// The radii set to `start` (caps: `caps`, or none), their support grid, and one fill at
    /// the probes: its counts and the grown radii.
    fn fill(
        &mut self,
        start: &[[f32; 2]],
        caps: Option<&[[f32; 2]]>,
    ) -> (FillStats, Vec<[f32; 2]>) {
        let g = gpu();
        g.queue
            .write_buffer(&self.radii.buffer, 0, bytemuck::cast_slice(start));
        self.radii.caps = caps.map(|c| g.storage_init("caps", c).unwrap());
        let grid = self.grid();
        let stats = self
            .filler
            .fill_at(g, (&self.sites, &self.radii, &grid), &self.probes)
            .unwrap();
        (stats, g.read(&self.radii.buffer, N as usize).unwrap())
    }

    fn grid(&self) -> SupportGrid {
        self.evaluator
            .support_grid(gpu(), &self.sites, &self.radii, Basis::Lehtinen, self.diag)
            .unwrap()
    }

    /// The fill from `start` against the twin: its counts within the probes the twin is
    /// unsure of, and every grown radius the unsure probes cannot touch to 1e-5. Returns
    /// the twin's gap probes and those it leaves.
    fn check(
        &self,
        (stats, grown): &(FillStats, Vec<[f32; 2]>),
        start: &[[f32; 2]],
        caps: &[[f32; 2]],
    ) -> (u32, u32) {
        let (sites, n) = (&self.host_sites, N as usize);
        let mut want: Vec<f64> = start.iter().map(|r| r[1] as f64).collect();
        let (mut gaps, mut left, mut unsure) = (0u32, 0u32, 0u32);
        let mut doubtful = vec![false; n];
        for p in &self.host_probes {
            match expect(p, sites, start, caps) {
                Expect::Covered => {}
                Expect::Grows(k, need) => {
                    gaps += 1;
                    want[k] = want[k].max(need);
                }
                Expect::Left => {
                    gaps += 1;
                    left += 1;
                }
                Expect::Unsure => {
                    unsure += 1;
                    // The probe may grow its nearest facing site or one tied with it:
                    // those are not compared.
                    let facing = || {
                        sites
                            .iter()
                            .enumerate()
                            .filter(|(_, s)| dot(p.normal, s.normal) > 0.0)
                    };
                    let d = facing()
                        .map(|(_, s)| dist(p.position, s.position))
                        .fold(f64::INFINITY, f64::min);
                    for (k, s) in facing() {
                        if dist(p.position, s.position) <= d * (1.0 + 1e-5) {
                            doubtful[k] = true;
                        }
                    }
                }
            }
        }
        eprintln!(
            "{n} sites, {PROBES} probes: GPU {stats:?}; twin {gaps} gaps, {left} left, \
             {unsure} unsure"
        );
        assert_eq!(stats.probes, PROBES);
        assert!(
            stats.gap_probes >= gaps && stats.gap_probes <= gaps + unsure,
            "gap probes: GPU {}, twin {gaps} (+ {unsure} unsure)",
            stats.gap_probes
        );
        assert!(
            stats.gap_probes_left >= left && stats.gap_probes_left <= left + unsure,
            "left: GPU {}, twin {left} (+ {unsure} unsure)",
            stats.gap_probes_left
        );
        let mut compared = 0;
        let mut grew = 0u32;
        for k in 0..n {
            assert_eq!(grown[k][0], start[k][0], "site {k}: alpha must not change");
            grew += (grown[k][1] > start[k][1]) as u32;
            if doubtful[k] {
                continue;
            }
            compared += 1;
            let got = grown[k][1] as f64;
            assert!(
                (got - want[k]).abs() <= 1e-5 * want[k],
                "site {k}: alpha-dot {got}, twin {} (from {})",
                want[k],
                start[k][1]
            );
        }
        assert_eq!(
            grew, stats.grown_elements,
            "grown elements counted once each"
        );
        assert!(compared > n * 9 / 10, "compared {compared} of {n}");
        (gaps, left)
    }
}

#[test]
fn fill_matches_a_brute_force_twin_and_covers_its_probes() {
    let g = gpu();
    let mut f = fixture();
    let nominal = f.nominal.clone();
    let filled = f.fill(&nominal, None);
    let (gaps, _) = f.check(&filled, &nominal, &nominal);
    assert!(gaps >= 100, "the scene should have gaps to fill: {gaps}");
    let (stats, grown) = filled;

    // The grown basis covers every probe but those left: a second fill finds no others.
    let grid = f.grid();
    let again = f
        .filler
        .fill_at(g, (&f.sites, &f.radii, &grid), &f.probes)
        .unwrap();
    eprintln!("after the fill: {again:?}");
    assert!(
        again.gap_probes <= stats.gap_probes_left,
        "{} probes uncovered after the fill, {} were left",
        again.gap_probes,
        stats.gap_probes_left
    );

    // The same radii from the nominal ones again, bit for bit (the growth is a maximum).
    let twice = f.fill(&nominal, None);
    assert_eq!(twice.0, stats);
    assert!(twice.1 == grown, "the fill is not deterministic");

    // The fill's walks start bounded by the largest nominal radius times MAX_GROWTH / REACH
    // (no site farther can take a probe). Two probes at the edge of that bound, straight
    // out along the normal of the site with the largest radius, at 0.99 and 1.01 of it:
    // that site is the nearest facing one of both and no support reaches them. The first
    // grows it to 0.99 x MAX_GROWTH times its radius, the second is left. This catches a
    // bound that is too tight (one 2.5 % short fails it); no bound at all gives the same
    // answers, only longer walks, which no count here sees.
    g.queue
        .write_buffer(&f.radii.buffer, 0, bytemuck::cast_slice(&nominal));
    let grid = f.grid();
    let (big, _) = nominal
        .iter()
        .enumerate()
        .max_by(|a, b| a.1[1].total_cmp(&b.1[1]))
        .unwrap();
    let bound = nominal[big][1] * MAX_GROWTH / REACH;
    let edge: Vec<Site> = [0.99f32, 1.01]
        .iter()
        .map(|t| {
            let s = f.host_sites[big];
            Site {
                position: std::array::from_fn(|k| s.position[k] + s.normal[k] * t * bound),
                ..s
            }
        })
        .collect();
    let twin: Vec<Expect> = edge
        .iter()
        .map(|p| expect(p, &f.host_sites, &nominal, &nominal))
        .collect();
    let Expect::Grows(k, need) = twin[0] else {
        panic!("the probe inside the bound is not a gap that site {big} takes");
    };
    assert_eq!(k, big);
    assert!(
        matches!(twin[1], Expect::Left),
        "the probe past the bound is not left"
    );
    let edge_probes = gpurad::solve::centroids::Sites {
        count: 2,
        buffer: g.storage_init("edge probes", &edge).unwrap(),
    };
    let at_edge = f
        .filler
        .fill_at(g, (&f.sites, &f.radii, &grid), &edge_probes)
        .unwrap();
    let grown_edge: Vec<[f32; 2]> = g.read(&f.radii.buffer, N as usize).unwrap();
    eprintln!("at the bound's edge: {at_edge:?}");
    assert_eq!(
        (
            at_edge.gap_probes,
            at_edge.grown_elements,
            at_edge.gap_probes_left
        ),
        (2, 1, 1)
    );
    let got = grown_edge[big][1] as f64;
    assert!(
        (got - need).abs() <= 1e-5 * need,
        "site {big}: alpha-dot {got}, twin {need}"
    );
}

/// The caps (`Radii::caps`): where the occlusion bound (src/solve/occlusion.rs) shrank a
/// radius, the fill may grow it back to MAX_GROWTH times the radius from before the bound,
/// not only times the bounded one. Every radius cut to 1/8 (the bound's floor), with the nominal radii as the
/// caps, the fill matches the twin that reads the caps; without them it matches the twin
/// that caps at the cut radii, and leaves more probes uncovered.
#[test]
fn caps_let_a_bounded_radius_grow_back() {
    let mut f = fixture();
    let nominal = f.nominal.clone();
    let cut: Vec<[f32; 2]> = nominal.iter().map(|r| [r[0], r[1] / 8.0]).collect();
    let with_caps = f.fill(&cut, Some(&nominal));
    let (gaps, left_with) = f.check(&with_caps, &cut, &nominal);
    let without = f.fill(&cut, None);
    let (_, left_without) = f.check(&without, &cut, &cut);
    eprintln!(
        "{gaps} gaps at 1/8 of the radii: {left_with} left with the caps, {left_without} without"
    );
    assert!(gaps > 1000, "the cut radii should leave many gaps: {gaps}");
    assert!(
        left_without > left_with + 100,
        "the caps should let more probes be covered: {left_with} left with, {left_without} without"
    );
}

/// The two-sided room on the GPU with the centroids' cumulative face area: the fixed
/// probes' tests' inputs.
struct Faces {
    scene: gpurad::scene::Scene,
    gs: GpuScene,
    mats: GpuMaterials,
    sampler: CentroidSampler,
    cdf: wgpu::Buffer,
}

fn faces() -> Faces {
    let g = gpu();
    let scene = common::two_sided_room();
    let gs = GpuScene::upload(g, &scene).unwrap();
    let mats = GpuMaterials::upload(g, &scene).unwrap();
    let sampler = CentroidSampler::new(g).unwrap();
    let cdf = sampler.cumulative_area(g, &gs, &mats).unwrap();
    Faces {
        scene,
        gs,
        mats,
        sampler,
        cdf,
    }
}

/// Per triangle, whether it is double-sided and its area; and the sampled area in all
/// (double-sided triangles twice), as wgsl/centroids.wgsl `areas_main` counts it.
fn face_areas(
    scene: &gpurad::scene::Scene,
) -> (impl Fn(usize) -> bool + '_, impl Fn(usize) -> f64 + '_, f64) {
    let two_sided = |tri: usize| scene.materials[scene.material_ids[tri] as usize].double_sided;
    let area = |tri: usize| {
        let c = &scene.positions[3 * tri..3 * tri + 3];
        0.5 * (c[1] - c[0]).cross(c[2] - c[0]).length() as f64
    };
    let total: f64 = (0..scene.triangle_count())
        .map(|k| area(k) * if two_sided(k) { 2.0 } else { 1.0 })
        .sum();
    (two_sided, area, total)
}

/// That probe `p` (`what`) is the point of triangle `tri`'s face (`back`) at barycentrics
/// `w`, with the interpolated normal (flipped on the back), against the scene's own corners
/// and normals.
fn assert_probe_at(
    scene: &gpurad::scene::Scene,
    p: &Site,
    (tri, back): (usize, bool),
    w: glam::Vec3,
    what: &str,
) {
    let c = &scene.positions[3 * tri..3 * tri + 3];
    let m = &scene.normals[3 * tri..3 * tri + 3];
    let pos = c[0] * w.x + c[1] * w.y + c[2] * w.z;
    let mut n = (m[0] * w.x + m[1] * w.y + m[2] * w.z).normalize();
    if back {
        n = -n;
    }
    assert_eq!((p.tri as usize, p.face), (tri, back as u32), "{what}");
    assert!(
        (glam::Vec3::from(p.position) - pos).length() <= 1e-5 * (1.0 + pos.length()),
        "{what}: {:?} vs {pos}",
        p.position
    );
    assert!(
        (glam::Vec3::from(p.normal) - n).length() <= 1e-5,
        "{what}: normal {:?} vs {n}",
        p.normal
    );
}

/// The gap fill's probes of small faces (wgsl/centroids.wgsl `triangle_probes_main`): the
/// barycentre of each face that expects fewer than one of the area-uniform probes; a larger
/// face, the back of a single-sided triangle, and triangles past the last, with a zero
/// normal. Against the scene's own corners, normals and areas, from a triangle past the
/// first.
#[test]
fn triangle_probes_mark_the_small_faces() {
    let g = gpu();
    let Faces {
        scene,
        gs,
        mats,
        sampler,
        cdf,
    } = faces();
    let t = scene.triangle_count() as u32;
    let per = gpurad::solve::centroids::TRIANGLE_PROBES;
    let out = g.storage("probes", (t * per + 64) as u64 * 80).unwrap();
    let first = 7u32;
    // Past the last triangle by 3: those slots are no surface.
    let count = (t - first + 3) * per;
    // The walls' faces expect many, the spheres' faces about one (measured: 230 of the
    // 697 faces below one).
    let area_probes = 8 * t;
    let probes = sampler
        .triangle_probes_into(g, (&gs, &mats, &cdf), (first, count, area_probes), &out)
        .unwrap();
    let got: Vec<Site> = g.read(&probes.buffer, count as usize).unwrap();
    let (two_sided, area, total) = face_areas(&scene);
    let (mut small, mut large, mut none, mut borderline) = (0, 0, 0, 0);
    for (i, p) in got.iter().enumerate() {
        let tri = first as usize + i / per as usize;
        let back = i % 2 == 1;
        if tri >= scene.triangle_count() || (back && !two_sided(tri)) {
            assert_eq!(p.normal, [0.0; 3], "probe {i}: no surface");
            none += 1;
            continue;
        }
        let expected = area_probes as f64 * area(tri) / total;
        if (expected - 1.0).abs() < 1e-4 {
            borderline += 1;
            continue;
        }
        if expected >= 1.0 {
            assert_eq!(
                p.normal, [0.0; 3],
                "probe {i}: a large face ({expected:.2} probes)"
            );
            large += 1;
            continue;
        }
        let third = glam::Vec3::splat(1.0 / 3.0);
        assert_probe_at(&scene, p, (tri, back), third, &format!("probe {i}"));
        small += 1;
    }
    eprintln!(
        "{count} triangle probes: {small} small faces, {large} large, {none} no surface, \
         {borderline} borderline"
    );
    assert!(
        small > 100 && large > 100 && none > 3 * per as usize,
        "every kind: {small}, {large}, {none}"
    );
}

/// The gap fill's edge probes (wgsl/centroids.wgsl `large_faces_main`,
/// `edge_probes_main`): the list holds exactly the faces that expect at least
/// `edges_from` of the area-uniform probes (as a set: the atomics order it), and each
/// entry's edges get a point every mean probe spacing from their first corner on, a hair
/// inside, with the face's normal, up to the cap; the slots past an edge's points and past
/// the list, a zero normal. Against the scene's own corners, normals and areas.
#[test]
fn edge_probes_list_the_large_faces_and_walk_their_edges() {
    let g = gpu();
    let Faces {
        scene,
        gs,
        mats,
        sampler,
        cdf,
    } = faces();
    let t = scene.triangle_count();
    let (two_sided, area, total) = face_areas(&scene);
    // 8 probes per triangle in all, edges from 4 on: the walls' faces (measured: 15).
    let (area_probes, edges_from) = (8 * t as u32, 4);
    let expected = |tri: usize| area_probes as f64 * area(tri) / total;
    let (mut want, mut borderline) = (Vec::new(), Vec::new());
    for tri in 0..t {
        for face in 0..if two_sided(tri) { 2 } else { 1 } {
            let e = expected(tri);
            if (e - edges_from as f64).abs() < 1e-4 * e {
                borderline.push(2 * tri as u32 + face);
            } else if e >= edges_from as f64 {
                want.push(2 * tri as u32 + face);
            }
        }
    }
    assert!(want.len() >= 4, "the walls are large: {want:?}");
    // Room for all, and one more entry than listed to see the slots past the list.
    let capacity = (want.len() + borderline.len() + 1) as u32;
    let list = g
        .storage_init("large faces", &vec![0u32; capacity as usize + 1])
        .unwrap();
    sampler
        .large_faces_into(
            g,
            (&gs, &mats, &cdf),
            (area_probes, edges_from, capacity),
            &list,
        )
        .unwrap();
    let words: Vec<u32> = g.read(&list, capacity as usize + 1).unwrap();
    let count = words[0] as usize;
    let mut listed: Vec<u32> = words[1..1 + count].to_vec();
    listed.retain(|f| !borderline.contains(f));
    listed.sort_unstable();
    assert_eq!(listed, want, "the large faces (borderline: {borderline:?})");

    // Edges get a point every mean probe spacing, at most `per_edge`: 24 here, so that the
    // walls' diagonals stop at the cap and their sides do not (measured: 15 of 45).
    let per_edge = 24u32;
    let slots = 3 * per_edge * capacity;
    let out = g.storage("probes", slots as u64 * 80).unwrap();
    let probes = sampler
        .edge_probes_into(
            g,
            (&gs, &mats, &cdf, &list),
            (0, slots, capacity),
            (area_probes, per_edge),
            &out,
        )
        .unwrap();
    let got: Vec<Site> = g.read(&probes.buffer, slots as usize).unwrap();
    let spacing = (total / area_probes as f64).sqrt();
    let inset = 1e-3f32;
    let (mut points, mut capped, mut unsure) = (0, 0, 0);
    for (i, p) in got.iter().enumerate() {
        let entry = i / (3 * per_edge as usize);
        if entry >= count {
            assert_eq!(p.normal, [0.0; 3], "slot {i}: past the list");
            continue;
        }
        let face = words[1 + entry] as usize;
        let (tri, back) = (face / 2, face % 2 == 1);
        let (edge, m) = ((i / per_edge as usize) % 3, i % per_edge as usize);
        let c = &scene.positions[3 * tri..3 * tri + 3];
        let ratio = (c[(edge + 1) % 3] - c[edge]).length() as f64 / spacing;
        if (ratio - ratio.round()).abs() < 1e-4 {
            unsure += 1;
            continue;
        }
        let k = (ratio.ceil() as usize).clamp(1, per_edge as usize);
        capped += (m == 0 && ratio.ceil() as usize > k) as usize;
        if m >= k {
            assert_eq!(
                p.normal, [0.0; 3],
                "slot {i}: past edge {edge}'s {k} points"
            );
            continue;
        }
        let f = m as f32 / k as f32;
        let mut w = glam::Vec3::splat(inset);
        w[edge] = (1.0 - 2.0 * inset) * (1.0 - f) + inset;
        w[(edge + 1) % 3] = (1.0 - 2.0 * inset) * f + inset;
        assert_probe_at(&scene, p, (tri, back), w, &format!("slot {i}"));
        points += 1;
    }
    eprintln!("{points} edge points, {capped} edges at the cap, {unsure} unsure");
    assert!(
        points > 3 * count && capped > 0 && capped < 3 * count,
        "some edges capped, some not: {points} points, {capped} capped of {}",
        3 * count
    );
    eprintln!(
        "{count} large faces listed, {} borderline",
        borderline.len()
    );
}

/// A fill over more area-uniform probes than one batch holds (`BATCH`), then the small
/// faces' and the edges' batches: every batch's growth is kept, so a second fill at the
/// same probes finds no gap but those the first left, and the probes are counted exactly.
#[test]
fn a_fill_over_several_batches_keeps_every_batchs_growth() {
    let g = gpu();
    let scene = common::two_sided_room();
    let gs = GpuScene::upload(g, &scene).unwrap();
    let mats = GpuMaterials::upload(g, &scene).unwrap();
    let sampler = CentroidSampler::new(g).unwrap();
    let builder = BvhBuilder::new(g).unwrap();
    let evaluator = BasisEvaluator::new(g).unwrap();
    let filler = GapFiller::new(g).unwrap();
    let per = 16u32;
    // 8,000 area-uniform probes past the first batch.
    let n = gpurad::solve::coverage::BATCH / per + 500;
    let (mut sites, cdf) = sampler.sample(g, &gs, &mats, n, 3).unwrap();
    let radii = RadiusFinder::new(g)
        .unwrap()
        .compute_ordered(g, &builder, &mut sites, (3, NeighborSet::Facing))
        .unwrap();
    let (lo, hi) = scene.bounds();
    let diag = (hi - lo).length();
    let grid = |r: &gpurad::solve::radii::Radii| {
        evaluator
            .support_grid(g, &sites, r, Basis::Lehtinen, diag)
            .unwrap()
    };
    let fill = |r: &gpurad::solve::radii::Radii| {
        filler
            .fill(
                g,
                (&sampler, Some(&cdf)),
                &gs,
                &mats,
                &sites,
                r,
                &grid(r),
                (per, 11),
            )
            .unwrap()
    };
    let first = fill(&radii);
    let t = scene.triangle_count() as u32;
    eprintln!("{n} sites, {per} probes each: {first:?}");
    // The large faces (those expecting per probes or more), each 3 edge_points slots.
    let (two_sided, area, total) = face_areas(&scene);
    let large: u32 = (0..t as usize)
        .filter(|&k| (n * per) as f64 * area(k) / total >= per as f64)
        .map(|k| if two_sided(k) { 2 } else { 1 })
        .sum();
    let edges = 3 * gpurad::solve::centroids::edge_points(n * per, large) * large;
    assert_eq!(
        first.probes,
        n * per + gpurad::solve::centroids::TRIANGLE_PROBES * t + edges,
        "every probe of every batch checked once ({large} large faces)"
    );
    assert!(
        first.gap_probes > 1000 && first.grown_elements > 500,
        "m = 3 should leave many gaps: {first:?}"
    );
    let again = fill(&radii);
    eprintln!("again: {again:?}");
    assert!(
        again.gap_probes <= first.gap_probes_left,
        "{} probes uncovered after the fill, {} were left",
        again.gap_probes,
        first.gap_probes_left
    );
}

/// A solve's render: the gaps that small supports leave in the image close with the fill.
#[test]
fn the_fill_closes_a_renders_coverage_gaps() {
    let g = gpu();
    let scene = common::two_sided_room();
    let solver = Solver::new(g).unwrap();
    // Inside the room, looking at the far wall, the spheres and the floor.
    let cam = gpurad::trace::Pinhole {
        eye: glam::Vec3::new(0.0, 6.0, 4.8),
        forward: glam::Vec3::new(0.0, -0.35, -1.0).normalize(),
        up: glam::Vec3::Y,
        yfov: 1.4,
        ortho: None,
    };
    let mut gaps = Vec::new();
    for probes in [0, gpurad::solve::coverage::DEFAULT_PROBES] {
        let o = SolveOptions {
            sampling: Sampling::Count(800),
            neighbors: 3,
            gap_probes: probes,
            width: 96,
            height: 96,
            spp: 2,
            ..common::small_solve()
        };
        let (image, stats) = solver.run(g, &scene, &cam, &o, &|_| {}).unwrap();
        eprintln!(
            "--gap-probes {probes}: {} coverage-gap pixels, fill {:?}",
            image.gap_pixels, stats.gap_fill
        );
        assert_eq!(stats.gap_fill.is_some(), probes > 0);
        gaps.push(image.gap_pixels);
    }
    assert!(
        gaps[0] >= 50,
        "the nominal radii should leave gaps: {gaps:?}"
    );
    assert!(
        gaps[1] * 20 <= gaps[0],
        "the fill closes most gaps: {gaps:?}"
    );
}
