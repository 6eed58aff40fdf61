//! Nominal radii (method.md M3) on lavapipe against a brute-force k-nearest search in f64:
//! the m-th nearest distance in site distance and in Euclidean distance (over every other
//! centroid, or over those facing within 90 degrees: `NeighborSet`), and exactly m other
//! centroids strictly inside each radius.

mod common;

use common::gpu;
use gpurad::bvh::BvhBuilder;
use gpurad::gpu_scene::{GpuMaterials, GpuScene};
use gpurad::solve::centroids::{CentroidSampler, Site};
use gpurad::solve::radii::{NeighborSet, RadiusFinder};

fn site_distance2(a: &Site, b: &Site) -> f64 {
    let e: f64 = (0..3)
        .map(|k| (a.position[k] as f64 - b.position[k] as f64).powi(2))
        .sum();
    let c: f64 = (0..3)
        .map(|k| a.normal[k] as f64 * b.normal[k] as f64)
        .sum();
    if c > 0.0 { e / (c * c) } else { f64::INFINITY }
}

fn facing(a: &Site, b: &Site) -> bool {
    (0..3)
        .map(|k| a.normal[k] as f64 * b.normal[k] as f64)
        .sum::<f64>()
        > 0.0
}

fn euclid2(a: &Site, b: &Site) -> f64 {
    (0..3)
        .map(|k| (a.position[k] as f64 - b.position[k] as f64).powi(2))
        .sum()
}

/// Squared (site distances, Euclidean distances) from site `i` to every other site, the
/// Euclidean ones over the sites `set` counts (brute force, f64; unsorted).
fn distances(host: &[Site], i: usize, set: NeighborSet) -> (Vec<f64>, Vec<f64>) {
    let s = &host[i];
    let others = host
        .iter()
        .enumerate()
        .filter(|&(j, _)| j != i)
        .map(|(_, o)| o);
    let sd = others.clone().map(|o| site_distance2(s, o)).collect();
    let eu = others
        .filter(|o| set == NeighborSet::All || facing(s, o))
        .map(|o| euclid2(s, o))
        .collect();
    (sd, eu)
}

/// `ordered`: through `compute_ordered` (the solve's, whose walk starts from the sites
/// next in Morton order), else `compute` on the sites in the sampler's order.
/// Both neighbour sets; returns how many sites' alpha-dot the facing set makes larger.
fn check(name: &str, scene: &gpurad::scene::Scene, n: u32, m: u32, ordered: bool) -> usize {
    let all = check_set(name, scene, n, (m, NeighborSet::All), ordered);
    let facing = check_set(name, scene, n, (m, NeighborSet::Facing), ordered);
    let grown = facing.iter().zip(&all).filter(|(f, a)| f[1] > a[1]).count();
    eprintln!("{name}: the facing set grows alpha-dot at {grown} of {n} sites");
    grown
}

fn check_set(
    name: &str,
    scene: &gpurad::scene::Scene,
    n: u32,
    (m, set): (u32, NeighborSet),
    ordered: bool,
) -> Vec<[f32; 2]> {
    let g = gpu();
    let gs = GpuScene::upload(g, scene).unwrap();
    let mats = GpuMaterials::upload(g, scene).unwrap();
    let (mut sites, _) = CentroidSampler::new(g)
        .unwrap()
        .sample(g, &gs, &mats, n, 9)
        .unwrap();
    let builder = BvhBuilder::new(g).unwrap();
    let finder = RadiusFinder::new(g).unwrap();
    let radii = if ordered {
        finder.compute_ordered(g, &builder, &mut sites, (m, set))
    } else {
        finder.compute(g, &builder, &sites, (m, set))
    }
    .unwrap();
    let host: Vec<Site> = g.read(&sites.buffer, n as usize).unwrap();
    let got: Vec<[f32; 2]> = g.read(&radii.buffer, n as usize).unwrap();
    let (mut ties, mut shorter) = (0, 0);
    for (i, &[ga, gd]) in got.iter().enumerate() {
        let (mut sd, mut eu) = distances(&host, i, set);
        sd.sort_by(f64::total_cmp);
        eu.sort_by(f64::total_cmp);
        eu.resize(eu.len().max(m as usize + 1), f64::INFINITY);
        let (alpha, alpha_dot) = (sd[m as usize - 1].sqrt(), eu[m as usize - 1].sqrt());
        if alpha_dot.is_infinite() {
            assert_eq!(gd, f32::MAX, "{name} site {i}: alpha-dot {gd} vs none");
            shorter += 1;
            continue;
        }
        assert!(
            (gd as f64 - alpha_dot).abs() <= 1e-5 * alpha_dot.max(1e-6),
            "{name} site {i}: alpha-dot {gd} vs {alpha_dot}"
        );
        if alpha.is_infinite() {
            assert_eq!(ga, f32::MAX, "{name} site {i}: alpha {ga} vs none");
        } else {
            assert!(
                (ga as f64 - alpha).abs() <= 1e-5 * alpha.max(1e-6),
                "{name} site {i}: alpha {ga} vs {alpha}"
            );
        }
        // Exactly m other centroids strictly inside alpha-dot (the m-th lies on it), unless
        // the m-th distance nearly ties with the one before or after it (within the
        // margin of the count, 1e-6 of the distance, so 2e-6 of its square, doubled).
        let inside = eu
            .iter()
            .filter(|&&d| d.sqrt() < gd as f64 * (1.0 - 1e-6))
            .count();
        let mi = m as usize;
        let near = |a: f64, b: f64| b - a <= 4e-6 * b;
        if !near(eu[mi - 1], eu[mi]) && (mi < 2 || !near(eu[mi - 2], eu[mi - 1])) {
            assert_eq!(
                inside,
                m as usize - 1,
                "{name} site {i}: {inside} strictly inside, the m-th on the radius"
            );
        } else {
            ties += 1;
        }
    }
    eprintln!(
        "{name}: {n} sites, m = {m}, {set:?}, ordered {ordered}: radii match brute force \
         ({ties} ties, {shorter} with fewer than m neighbours)"
    );
    got
}

#[test]
fn radii_match_brute_force_k_nearest() {
    let room = common::two_sided_room();
    // Where faces meet (the room's corners, its double-sided walls) the facing set
    // leaves out neighbours that phi_L gives no weight, and alpha-dot grows.
    assert!(check("room", &room, 3000, 10, false) > 0);
    assert!(check("room", &room, 3000, 10, true) > 0);
    check("room m=1", &room, 500, 1, true);
    check("room m=32", &room, 800, 32, false);
    check("room m=32", &room, 800, 32, true);
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let sd =
        gpurad::scene::load(&root.join("scenes/sphere_disk.gltf"), &Default::default()).unwrap();
    // The validation scene has no such neighbours: its radii are the same either way.
    assert_eq!(check("sphere_disk", &sd, 2000, 10, true), 0);
}

#[test]
fn neighbours_out_of_range_are_refused() {
    let g = gpu();
    let scene = gpurad::synth::room_with_spheres(10.0, 1, 6, 4);
    let gs = GpuScene::upload(g, &scene).unwrap();
    let mats = GpuMaterials::upload(g, &scene).unwrap();
    let (sites, _) = CentroidSampler::new(g)
        .unwrap()
        .sample(g, &gs, &mats, 20, 1)
        .unwrap();
    let builder = BvhBuilder::new(g).unwrap();
    let finder = RadiusFinder::new(g).unwrap();
    for m in [0, 20, 33] {
        let e = finder
            .compute(g, &builder, &sites, (m, NeighborSet::DEFAULT))
            .err()
            .expect("refused")
            .to_string();
        assert!(e.contains("--neighbors"), "{e}");
    }
}

/// `compute_ordered` (the solve's): the same sites, in the site tree's leaf order, with the
/// tree relabelled to match; consecutive sites are then near each other, and the radii are
/// still exact.
#[test]
fn ordered_sites_are_a_spatially_coherent_permutation() {
    let g = gpu();
    let scene = gpurad::synth::room_with_spheres(10.0, 2, 12, 7);
    let n = 3000u32;
    let gs = GpuScene::upload(g, &scene).unwrap();
    let mats = GpuMaterials::upload(g, &scene).unwrap();
    let (mut sites, _) = CentroidSampler::new(g)
        .unwrap()
        .sample(g, &gs, &mats, n, 9)
        .unwrap();
    let before: Vec<Site> = g.read(&sites.buffer, n as usize).unwrap();
    let builder = BvhBuilder::new(g).unwrap();
    let radii = RadiusFinder::new(g)
        .unwrap()
        .compute_ordered(g, &builder, &mut sites, (10, NeighborSet::All))
        .unwrap();
    let after: Vec<Site> = g.read(&sites.buffer, n as usize).unwrap();
    // A permutation: the same sites, bit for bit.
    let key = |s: &Site| bytemuck::bytes_of(s).to_vec();
    let mut a: Vec<Vec<u8>> = before.iter().map(key).collect();
    let mut b: Vec<Vec<u8>> = after.iter().map(key).collect();
    a.sort();
    b.sort();
    assert!(
        a == b,
        "the ordered sites are not a permutation of the sampled ones"
    );
    // The tree names each leaf's own slot, and is still a valid tree over the moved sites.
    let tree = radii.site_tree.download(g).unwrap();
    for (k, t) in tree.tris.iter().enumerate() {
        assert_eq!(t.id as usize, k, "leaf {k} names site {}", t.id);
    }
    let points: Vec<f32> = after
        .iter()
        .flat_map(|s| [s.position; 3].into_iter().flatten())
        .collect();
    tree.validate(&points).expect("the relabelled site tree");
    // Coherent: consecutive sites lie much closer together than in sampling order.
    let step = |v: &[Site]| {
        v.windows(2)
            .map(|w| euclid2(&w[0], &w[1]).sqrt())
            .sum::<f64>()
            / (v.len() - 1) as f64
    };
    let (s0, s1) = (step(&before), step(&after));
    eprintln!("mean step between consecutive sites: {s0:.3} sampled, {s1:.3} ordered");
    assert!(s1 < 0.2 * s0, "ordered step {s1} against {s0} unordered");
    // The radii belong to the new slots (compared with brute force over the moved sites).
    let got: Vec<[f32; 2]> = g.read(&radii.buffer, n as usize).unwrap();
    for (i, s) in after.iter().enumerate().step_by(97) {
        let mut eu: Vec<f64> = after
            .iter()
            .enumerate()
            .filter(|&(j, _)| j != i)
            .map(|(_, o)| euclid2(s, o))
            .collect();
        eu.sort_by(f64::total_cmp);
        let want = eu[9].sqrt();
        assert!(
            (got[i][1] as f64 - want).abs() <= 1e-5 * want,
            "site {i}: alpha-dot {} vs {want}",
            got[i][1]
        );
    }
}

/// The Cornell box at 20,000 sites, seed 2: sites on the tall block's top and its edges
/// start with a window of perpendicular sites, so their walks run unbounded until they meet
/// m facing ones. On lavapipe such walks once ran into its limit of 65,535 loop iterations
/// per invocation and stopped short silently (alpha-dot up to 8x too large, or none at all
/// with the facing set); every site is checked here against brute force, and none may be
/// reported cut.
#[test]
fn radii_are_exact_where_the_walks_are_long() {
    let g = gpu();
    let scene = gpurad::scene::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell_box.gltf"),
        &Default::default(),
    )
    .unwrap();
    let gs = GpuScene::upload(g, &scene).unwrap();
    let mats = GpuMaterials::upload(g, &scene).unwrap();
    let builder = BvhBuilder::new(g).unwrap();
    let finder = RadiusFinder::new(g).unwrap();
    let n = 20000usize;
    for set in [NeighborSet::All, NeighborSet::Facing] {
        let (mut sites, _) = CentroidSampler::new(g)
            .unwrap()
            .sample(g, &gs, &mats, n as u32, 2)
            .unwrap();
        let radii = finder
            .compute_ordered(g, &builder, &mut sites, (10, set))
            .unwrap();
        assert_eq!(radii.cut_searches(g).unwrap(), 0, "{set:?}: cut searches");
        let got: Vec<[f32; 2]> = g.read(&radii.buffer, n).unwrap();
        let s: Vec<Site> = g.read(&sites.buffer, n).unwrap();
        let mut wrong = Vec::new();
        for (i, &r) in got.iter().enumerate() {
            let (mut sd, mut eu) = distances(&s, i, set);
            eu.select_nth_unstable_by(9, f64::total_cmp);
            sd.select_nth_unstable_by(9, f64::total_cmp);
            let (alpha, alpha_dot) = (sd[9].sqrt(), eu[9].sqrt());
            let close = |a: f32, b: f64| (a as f64 - b).abs() <= 1e-5 * b.max(1e-6);
            if !close(r[1], alpha_dot) || !close(r[0], alpha) {
                wrong.push((i, r, alpha, alpha_dot));
            }
        }
        assert!(
            wrong.is_empty(),
            "{set:?}: {} sites differ from brute force, e.g. {:?}",
            wrong.len(),
            &wrong[..wrong.len().min(4)]
        );
    }
}
