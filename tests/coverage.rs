//! The coverage-gap fill (src/solve/coverage.rs, wgsl/fill_gaps.wgsl) on lavapipe against a
//! brute-force twin in f64: which probes no element covers at the nominal radii, the
//! nearest facing centroid of each, and the grown radius of every element; then that the
//! grown basis covers the probes, that the fill gives the same radii twice, and that a
//! render's coverage gaps close.

mod common;

use common::gpu;
use gpurad::bvh::BvhBuilder;
use gpurad::gpu_scene::{GpuMaterials, GpuScene};
use gpurad::solve::bases::{Basis, BasisEvaluator};
use gpurad::solve::centroids::{CentroidSampler, Site};
use gpurad::solve::coverage::{GapFiller, MAX_GROWTH, REACH};
use gpurad::solve::pipeline::{Sampling, SolveOptions, Solver};
use gpurad::solve::radii::{NeighborSet, RadiusFinder};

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

fn expect(p: &Site, sites: &[Site], radii: &[[f32; 2]]) -> Expect {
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
    let cap = radii[k][1] as f64 * MAX_GROWTH as f64;
    if (need - cap).abs() <= 1e-5 * cap {
        Expect::Unsure
    } else if need > cap {
        Expect::Left
    } else {
        Expect::Grows(k, need)
    }
}

#[test]
fn fill_matches_a_brute_force_twin_and_covers_its_probes() {
    let g = gpu();
    let scene = common::two_sided_room();
    let gs = GpuScene::upload(g, &scene).unwrap();
    let mats = GpuMaterials::upload(g, &scene).unwrap();
    let sampler = CentroidSampler::new(g).unwrap();
    let builder = BvhBuilder::new(g).unwrap();
    let evaluator = BasisEvaluator::new(g).unwrap();
    let filler = GapFiller::new(g).unwrap();
    // m = 3: small supports, so the random sampling leaves many gaps to fill.
    let (n, m, np) = (500u32, 3u32, 20_000u32);
    let (mut sites, _) = sampler.sample(g, &gs, &mats, n, 9).unwrap();
    let radii = RadiusFinder::new(g)
        .unwrap()
        .compute_ordered(g, &builder, &mut sites, (m, NeighborSet::Facing))
        .unwrap();
    let (lo, hi) = scene.bounds();
    let diag = (hi - lo).length();
    let tree = evaluator
        .support_tree(g, &builder, &sites, &radii, Basis::Lehtinen, diag)
        .unwrap();
    let (probes, _) = sampler.sample(g, &gs, &mats, np, 77).unwrap();
    let host_sites: Vec<Site> = g.read(&sites.buffer, n as usize).unwrap();
    let host_probes: Vec<Site> = g.read(&probes.buffer, np as usize).unwrap();
    let nominal: Vec<[f32; 2]> = g.read(&radii.buffer, n as usize).unwrap();

    let stats = filler.fill_at(g, (&sites, &radii, &tree), &probes).unwrap();
    let grown: Vec<[f32; 2]> = g.read(&radii.buffer, n as usize).unwrap();

    // The twin.
    let mut want: Vec<f64> = nominal.iter().map(|r| r[1] as f64).collect();
    let (mut gaps, mut left, mut unsure) = (0u32, 0u32, 0u32);
    let mut doubtful = vec![false; n as usize];
    for p in &host_probes {
        match expect(p, &host_sites, &nominal) {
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
                // Any site this probe might grow is not compared.
                for (k, s) in host_sites.iter().enumerate() {
                    if dot(p.normal, s.normal) > 0.0
                        && dist(p.position, s.position) * REACH as f64 > nominal[k][1] as f64
                    {
                        doubtful[k] = true;
                    }
                }
            }
        }
    }
    eprintln!(
        "{n} sites, m = {m}, {np} probes: GPU {stats:?}; twin {gaps} gaps, {left} left, \
         {unsure} unsure"
    );
    assert_eq!(stats.probes, np);
    assert!(gaps >= 100, "the scene should have gaps to fill: {gaps}");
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
    for k in 0..n as usize {
        assert_eq!(
            grown[k][0], nominal[k][0],
            "site {k}: alpha must not change"
        );
        grew += (grown[k][1] > nominal[k][1]) as u32;
        if doubtful[k] {
            continue;
        }
        compared += 1;
        let got = grown[k][1] as f64;
        assert!(
            (got - want[k]).abs() <= 1e-5 * want[k],
            "site {k}: alpha-dot {got}, twin {} (nominal {})",
            want[k],
            nominal[k][1]
        );
    }
    assert_eq!(
        grew, stats.grown_elements,
        "grown elements counted once each"
    );
    assert!(compared > n as usize * 9 / 10, "compared {compared} of {n}");

    // The grown basis covers every probe but those left: a second fill finds no others.
    let tree = evaluator
        .support_tree(g, &builder, &sites, &radii, Basis::Lehtinen, diag)
        .unwrap();
    let again = filler.fill_at(g, (&sites, &radii, &tree), &probes).unwrap();
    eprintln!("after the fill: {again:?}");
    assert!(
        again.gap_probes <= stats.gap_probes_left,
        "{} probes uncovered after the fill, {} were left",
        again.gap_probes,
        stats.gap_probes_left
    );

    // The same radii from the nominal ones again, bit for bit (the growth is a maximum).
    g.queue
        .write_buffer(&radii.buffer, 0, bytemuck::cast_slice(&nominal));
    let tree = evaluator
        .support_tree(g, &builder, &sites, &radii, Basis::Lehtinen, diag)
        .unwrap();
    let twice = filler.fill_at(g, (&sites, &radii, &tree), &probes).unwrap();
    let grown_twice: Vec<[f32; 2]> = g.read(&radii.buffer, n as usize).unwrap();
    assert_eq!(twice, stats);
    assert!(grown_twice == grown, "the fill is not deterministic");

    // The fill's walks start bounded by the largest nominal radius times MAX_GROWTH / REACH
    // (no site farther can take a probe). Two probes at the edge of that bound, straight
    // out along the normal of the site with the largest radius, at 0.99 and 1.01 of it:
    // that site is the nearest facing one of both and no support reaches them. The first
    // grows it to 0.99 x MAX_GROWTH times its radius, the second is left. This catches a
    // bound that is too tight (one 2.5 % short fails it); no bound at all gives the same
    // answers, only longer walks, which no count here sees.
    g.queue
        .write_buffer(&radii.buffer, 0, bytemuck::cast_slice(&nominal));
    let tree = evaluator
        .support_tree(g, &builder, &sites, &radii, Basis::Lehtinen, diag)
        .unwrap();
    let (big, _) = nominal
        .iter()
        .enumerate()
        .max_by(|a, b| a.1[1].total_cmp(&b.1[1]))
        .unwrap();
    let bound = nominal[big][1] * MAX_GROWTH / REACH;
    let edge: Vec<Site> = [0.99f32, 1.01]
        .iter()
        .map(|f| {
            let s = host_sites[big];
            Site {
                position: std::array::from_fn(|k| s.position[k] + s.normal[k] * f * bound),
                ..s
            }
        })
        .collect();
    let twin: Vec<Expect> = edge
        .iter()
        .map(|p| expect(p, &host_sites, &nominal))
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
    let at_edge = filler
        .fill_at(g, (&sites, &radii, &tree), &edge_probes)
        .unwrap();
    let grown_edge: Vec<[f32; 2]> = g.read(&radii.buffer, n as usize).unwrap();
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

/// The gap fill's probes of small faces (wgsl/centroids.wgsl `triangle_probes_main`): the
/// barycentre of each face that expects fewer than one of the area-uniform probes; a larger
/// face, the back of a single-sided triangle, and triangles past the last, with a zero
/// normal. Against the scene's own corners, normals and areas, from a triangle past the
/// first.
#[test]
fn triangle_probes_mark_the_small_faces() {
    let g = gpu();
    let scene = common::two_sided_room();
    let gs = GpuScene::upload(g, &scene).unwrap();
    let mats = GpuMaterials::upload(g, &scene).unwrap();
    let sampler = CentroidSampler::new(g).unwrap();
    let cdf = sampler.cumulative_area(g, &gs, &mats).unwrap();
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
    let two_sided = |tri: usize| scene.materials[scene.material_ids[tri] as usize].double_sided;
    let area = |tri: usize| {
        let c = &scene.positions[3 * tri..3 * tri + 3];
        0.5 * (c[1] - c[0]).cross(c[2] - c[0]).length() as f64
    };
    let total: f64 = (0..scene.triangle_count())
        .map(|k| area(k) * if two_sided(k) { 2.0 } else { 1.0 })
        .sum();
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
        let c = &scene.positions[3 * tri..3 * tri + 3];
        let m = &scene.normals[3 * tri..3 * tri + 3];
        let pos = (c[0] + c[1] + c[2]) / 3.0;
        let mut n = (m[0] + m[1] + m[2]).normalize();
        if back {
            n = -n;
        }
        assert_eq!(p.tri as usize, tri, "probe {i}");
        assert_eq!(p.face, back as u32, "probe {i}");
        assert!(
            (glam::Vec3::from(p.position) - pos).length() <= 1e-5 * (1.0 + pos.length()),
            "probe {i}: {:?} vs {pos}",
            p.position
        );
        assert!(
            (glam::Vec3::from(p.normal) - n).length() <= 1e-5,
            "probe {i}: normal {:?} vs {n}",
            p.normal
        );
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
