//! The bases (method.md M4) evaluated on lavapipe at arbitrary surface points through the
//! BVH over supports (M6), against the direct formulas in f64 over every element; phi_L
//! and phi_S are partitions of unity, phi_S interpolates at its centroids.

mod common;

use common::gpu;
use gpurad::bvh::BvhBuilder;
use gpurad::gpu_scene::{GpuMaterials, GpuScene};
use gpurad::scene::Scene;
use gpurad::solve::bases::BasisGroups;
use gpurad::solve::bases::{Basis, BasisEvaluator};
use gpurad::solve::centroids::{CentroidSampler, Site, Sites};
use gpurad::solve::radii::{NeighborSet, Radii, RadiusFinder};

struct Fixture {
    sites: Sites,
    radii: Radii,
    host_sites: Vec<Site>,
    host_radii: Vec<[f32; 2]>,
    queries: Sites,
    host_queries: Vec<Site>,
    diag: f32,
}

fn fixture(scene: &Scene, n: u32, nq: u32, queries_are_sites: bool) -> Fixture {
    let g = gpu();
    let gs = GpuScene::upload(g, scene).unwrap();
    let mats = GpuMaterials::upload(g, scene).unwrap();
    let sampler = CentroidSampler::new(g).unwrap();
    let (sites, _) = sampler.sample(g, &gs, &mats, n, 31).unwrap();
    let builder = BvhBuilder::new(g).unwrap();
    let radii = RadiusFinder::new(g)
        .unwrap()
        .compute(g, &builder, &sites, (10, NeighborSet::DEFAULT))
        .unwrap();
    let (queries, _) = if queries_are_sites {
        sampler.sample(g, &gs, &mats, n, 31).unwrap()
    } else {
        sampler.sample(g, &gs, &mats, nq, 77).unwrap()
    };
    let (lo, hi) = scene.bounds();
    Fixture {
        host_sites: g.read(&sites.buffer, n as usize).unwrap(),
        host_radii: g.read(&radii.buffer, n as usize).unwrap(),
        host_queries: g.read(&queries.buffer, queries.count as usize).unwrap(),
        sites,
        radii,
        queries,
        diag: (hi - lo).length(),
    }
}

/// The direct formula: phi_k(q) for every element, in f64 (method.md M4).
fn reference(basis: Basis, f: &Fixture, q: &Site) -> Vec<f64> {
    let p = glam::Vec3::from(q.position).as_dvec3();
    let n = glam::Vec3::from(q.normal).as_dvec3();
    let mut w: Vec<f64> = f
        .host_sites
        .iter()
        .zip(&f.host_radii)
        .map(|(s, r)| {
            let pk = glam::Vec3::from(s.position).as_dvec3();
            let nk = glam::Vec3::from(s.normal).as_dvec3();
            let d = (p - pk).length();
            let c = n.dot(nk);
            let sd = if c > 0.0 { d / c } else { f64::INFINITY };
            match basis {
                Basis::Lehtinen => {
                    let r = d / r[1] as f64;
                    if r < 1.0 {
                        (2.0 * r * r * r - 3.0 * r * r + 1.0) * c.max(0.0)
                    } else {
                        0.0
                    }
                }
                Basis::Gaussian => {
                    let r = sd / r[0] as f64;
                    if r <= 4.0 { (-0.5 * r * r).exp() } else { 0.0 }
                }
                Basis::Shepard => {
                    if sd == 0.0 {
                        f64::INFINITY
                    } else if sd.is_finite() {
                        1.0 / (sd * sd)
                    } else {
                        0.0
                    }
                }
            }
        })
        .collect();
    // Basis groups (wgsl/shared/basis.wgsl `same_group`): the query's own group's elements
    // where any covers it, else all the others.
    let own: Vec<bool> = f
        .host_sites
        .iter()
        .map(|s| q.group == s.group || q.group == 0 || s.group == 0)
        .collect();
    if w.iter().zip(&own).any(|(&x, &o)| o && x > 0.0) {
        w.iter_mut().zip(&own).for_each(|(x, &o)| {
            if !o {
                *x = 0.0
            }
        });
    }
    if let Some(k) = w.iter().position(|x| x.is_infinite()) {
        return (0..w.len())
            .map(|j| if j == k { 1.0 } else { 0.0 })
            .collect();
    }
    if basis != Basis::Gaussian {
        let s: f64 = w.iter().sum();
        if s > 0.0 {
            w.iter_mut().for_each(|x| *x /= s);
        }
    }
    w
}

/// GPU values per query as (element, phi), and the counts.
fn evaluate(basis: Basis, f: &Fixture, capacity: u32) -> (Vec<Vec<(usize, f64)>>, Vec<u32>) {
    let g = gpu();
    let ev = BasisEvaluator::new(g).unwrap();
    let grid = ev
        .support_grid(g, &f.sites, &f.radii, basis, f.diag)
        .unwrap();
    let v = ev
        .evaluate(
            g,
            basis,
            &grid,
            &f.sites,
            &f.radii,
            &f.queries.buffer,
            f.queries.count,
            capacity,
        )
        .unwrap();
    let nq = f.queries.count as usize;
    let entries: Vec<[u32; 2]> = g.read(&v.entries, nq * capacity as usize).unwrap();
    let counts: Vec<u32> = g.read(&v.counts, nq).unwrap();
    let lists = (0..nq)
        .map(|q| {
            let c = counts[q].min(capacity) as usize;
            entries[q * capacity as usize..q * capacity as usize + c]
                .iter()
                .map(|e| (e[0] as usize, f32::from_bits(e[1]) as f64))
                .collect()
        })
        .collect();
    (lists, counts)
}

fn compare(name: &str, basis: Basis, f: &Fixture, capacity: u32) -> (usize, Vec<f64>) {
    let (lists, counts) = evaluate(basis, f, capacity);
    let mut gaps = 0;
    let mut sums = Vec::new();
    for (qi, q) in f.host_queries.iter().enumerate() {
        assert!(
            counts[qi] <= capacity,
            "{name} query {qi}: {} elements, capacity {capacity}",
            counts[qi]
        );
        let r = reference(basis, f, q);
        let mut got = vec![0.0f64; r.len()];
        for &(k, phi) in &lists[qi] {
            got[k] = phi;
        }
        for (k, (&a, &b)) in got.iter().zip(&r).enumerate() {
            assert!(
                (a - b).abs() <= 1e-4 * (1.0 + b.abs()),
                "{name} query {qi} element {k}: GPU {a} vs formula {b}"
            );
        }
        if counts[qi] == 0 {
            gaps += 1;
        } else {
            sums.push(got.iter().sum());
        }
    }
    (gaps, sums)
}

fn room() -> Scene {
    gpurad::synth::room_with_spheres(10.0, 2, 12, 7)
}

#[test]
fn lehtinen_matches_the_formula_and_is_a_partition_of_unity() {
    let f = fixture(&room(), 2000, 1500, false);
    let (gaps, sums) = compare("phi_L", Basis::Lehtinen, &f, 64);
    for s in &sums {
        assert!((s - 1.0).abs() < 1e-5, "phi_L sums to {s}");
    }
    eprintln!(
        "phi_L: {} queries, {gaps} coverage gaps",
        f.host_queries.len()
    );
    assert!(
        gaps * 20 < f.host_queries.len(),
        "too many coverage gaps: {gaps}"
    );
}

#[test]
fn gaussian_matches_the_formula() {
    let f = fixture(&room(), 1200, 600, false);
    let (gaps, _) = compare("phi_G", Basis::Gaussian, &f, 1200);
    assert!(gaps < 10, "phi_G: {gaps} gaps");
}

#[test]
fn shepard_is_a_partition_of_unity_and_interpolates() {
    let f = fixture(&room(), 600, 400, false);
    let (gaps, sums) = compare("phi_S", Basis::Shepard, &f, 600);
    assert_eq!(gaps, 0, "phi_S is global");
    for s in &sums {
        assert!((s - 1.0).abs() < 1e-5, "phi_S sums to {s}");
    }
    // At its own centroids phi_S is 1 for that element and 0 for every other.
    let at_sites = fixture(&room(), 300, 0, true);
    let (lists, _) = evaluate(Basis::Shepard, &at_sites, 300);
    for (i, l) in lists.iter().enumerate() {
        for &(k, phi) in l {
            assert_eq!(
                phi,
                if k == i { 1.0 } else { 0.0 },
                "phi_S at centroid {i}, element {k}"
            );
        }
    }
}

/// A floor of material 0 and, 1 cm above it and facing the same way, a rug of material 1
/// (a light quad under a ceiling is the same case upside down).
fn rug_on_a_floor() -> Scene {
    let quad = |h: f32, y: f32| {
        [
            glam::Vec3::new(-h, y, -h),
            glam::Vec3::new(-h, y, h),
            glam::Vec3::new(h, y, h),
            glam::Vec3::new(-h, y, -h),
            glam::Vec3::new(h, y, h),
            glam::Vec3::new(h, y, -h),
        ]
    };
    let positions: Vec<glam::Vec3> = quad(2.0, 0.0).into_iter().chain(quad(1.0, 0.01)).collect();
    let material = |name: &str| gpurad::scene::Material {
        name: name.into(),
        ..Default::default()
    };
    facing_up(
        positions,
        vec![0, 0, 1, 1],
        vec![material("floor"), material("rug")],
    )
}

/// Triangles (three corners each) whose shading normals all face +Y.
fn facing_up(
    positions: Vec<glam::Vec3>,
    material_ids: Vec<u32>,
    materials: Vec<gpurad::scene::Material>,
) -> Scene {
    let corners = positions.len();
    Scene {
        normals: vec![glam::Vec3::Y; corners],
        uv_base: vec![glam::Vec2::ZERO; corners],
        uv_emissive: vec![glam::Vec2::ZERO; corners],
        colors: vec![glam::Vec4::ONE; corners],
        positions,
        material_ids,
        materials,
        ..Default::default()
    }
}

#[test]
fn basis_groups_keep_a_layer_to_its_own_elements() {
    let g = gpu();
    let mut f = fixture(&rug_on_a_floor(), 600, 2000, false);
    // Sites and queries carry their material's group (index + 1).
    for s in f.host_sites.iter().chain(&f.host_queries) {
        let want = if s.position[1] > 0.005 { 2 } else { 1 };
        assert_eq!(s.group, want, "a site at {:?}", s.position);
    }
    let group_of = |f: &Fixture, k: usize| f.host_sites[k].group;
    // Grouped: the GPU against the formula with groups, and every rug query the rug's own
    // elements cover takes no floor element (the floor's supports reach across the 1 cm).
    let (gaps, sums) = compare("phi_L grouped", Basis::Lehtinen, &f, 64);
    for s in &sums {
        assert!((s - 1.0).abs() < 1e-5, "phi_L sums to {s}");
    }
    let (lists, _) = evaluate(Basis::Lehtinen, &f, 64);
    let mut rug_queries = 0;
    for (q, l) in f.host_queries.iter().zip(&lists) {
        if q.group == 2 && l.iter().any(|&(k, _)| group_of(&f, k) == 2) {
            rug_queries += 1;
            assert!(
                l.iter().all(|&(k, _)| group_of(&f, k) == 2),
                "a floor element on the rug"
            );
        }
    }
    eprintln!("grouped: {rug_queries} rug queries kept to the rug, {gaps} gaps");
    assert!(rug_queries > 100, "{rug_queries} rug queries");
    // Ungrouped (`--basis-groups none`): the same queries mix the floor's elements in, so
    // the groups above did change the basis; the formula still holds.
    CentroidSampler::new(g)
        .unwrap()
        .ungroup(g, &f.sites)
        .unwrap();
    f.host_sites = g.read(&f.sites.buffer, f.sites.count as usize).unwrap();
    assert!(f.host_sites.iter().all(|s| s.group == 0));
    compare("phi_L ungrouped", Basis::Lehtinen, &f, 64);
    let (lists, _) = evaluate(Basis::Lehtinen, &f, 64);
    let mixed = f
        .host_queries
        .iter()
        .zip(&lists)
        .filter(|(q, l)| {
            q.position[1] > 0.005 && l.iter().any(|&(k, _)| f.host_sites[k].position[1] < 0.005)
        })
        .count();
    eprintln!("ungrouped: {mixed} rug queries mix in floor elements");
    assert!(mixed > 100, "{mixed}");
}

/// The rug emits (radiance 1, albedo 0) and faces up; the floor (albedo 0.5) faces up too,
/// under an open sky, so nothing lights it: in basis mode the rug's elements hold E and the
/// floor's 0, and the image must show the rug at radiance 1 wherever its own elements cover
/// it (wgsl/render_basis.wgsl). Ungrouped, the floor's dark elements reach across the 1 cm
/// and darken it.
#[test]
fn basis_groups_keep_an_emitting_rug_at_its_own_radiance_in_the_image() {
    use gpurad::scene::{Camera, Projection};

    use gpurad::solve::pipeline::{Sampling, SolveOptions, solve_and_render};
    use gpurad::solve::render::DirectMode;
    let mut scene = rug_on_a_floor();
    scene.materials[0].base_color = glam::Vec4::new(0.5, 0.5, 0.5, 1.0);
    scene.materials[1].base_color = glam::Vec4::new(0.0, 0.0, 0.0, 1.0);
    scene.materials[1].emissive = glam::Vec3::ONE;
    scene.cameras = vec![Camera {
        name: "above".into(),
        projection: Projection::Perspective {
            yfov: 0.8,
            aspect_ratio: Some(1.0),
            znear: 0.01,
            zfar: None,
        },
        world_from_camera: glam::Mat4::look_at_rh(
            glam::Vec3::new(0.0, 6.0, 0.0),
            glam::Vec3::ZERO,
            glam::Vec3::Z,
        )
        .inverse(),
    }];
    let cam = gpurad::trace::Pinhole::from_camera(&scene.cameras[0]);
    let size = 40u32;
    // The middle of the image: the rug (half the floor's width, seen from above).
    let middle = |img: &gpurad::solve::render::Image| -> Vec<f32> {
        (0..size * size)
            .filter(|i| {
                let (x, y) = (i % size, i / size);
                (14..26).contains(&x) && (14..26).contains(&y)
            })
            .map(|i| img.radiance[i as usize][0])
            .collect()
    };
    let run = |groups: BasisGroups| {
        let o = SolveOptions {
            sampling: Sampling::Count(1500),
            basis_groups: groups,
            // The groups alone, at the nominal radii: the occlusion bound also keeps the
            // floor's elements under the rug (whose rays meet the rug's underside at once)
            // from reaching up into it, and with it the ungrouped rug averages 0.948.
            radius_occlusion: 0.0,
            tolerance: 1e-6,
            max_iterations: 100,
            iteration: gpurad::solve::jacobi::Iteration::DEFAULT,
            seed: 1,
            width: size,
            height: size,
            direct: DirectMode::Basis,
            nee: 0,
            ..common::small_solve()
        };
        let (img, _) = solve_and_render(gpu(), &scene, &cam, &o).unwrap();
        middle(&img)
    };
    let grouped = run(BasisGroups::Material);
    let worst = grouped
        .iter()
        .map(|v| (v - 1.0).abs())
        .fold(0.0f32, f32::max);
    eprintln!(
        "grouped: the rug's {} middle pixels within {worst:.2e} of 1",
        grouped.len()
    );
    assert!(worst < 1e-4, "a rug pixel {worst} from radiance 1");
    let ungrouped = run(BasisGroups::None);
    let mean = ungrouped.iter().sum::<f32>() / ungrouped.len() as f32;
    eprintln!("ungrouped: the rug's middle pixels average {mean:.3}");
    assert!(mean < 0.8, "ungrouped rug at {mean}");
}

/// The support grid's buckets (src/solve/support_grid.rs), each list against its CPU twin:
/// in element order, every element whose support ball meets one of the bucket's cells and
/// none whose box misses all of them (as integers; the cells within rounding of a ball's
/// edge may go either way), the elements whose box spans more than 1024 cells in the wide
/// list and nowhere else; the header against its definition (the boxes' lower corner, the
/// mean support radius, at least `wider_than` times it as the edge, dense where the cells
/// fit the cap). Returns the header and the wide list's length.
fn check_grid(
    g: &gpurad::gpu::Gpu,
    basis: Basis,
    f: &Fixture,
    wider_than: f32,
) -> (gpurad::solve::support_grid::GridInfo, u32) {
    use gpurad::solve::support_grid::max_cells;
    let ev = BasisEvaluator::new(g).unwrap();
    let grid = ev
        .support_grid(g, &f.sites, &f.radii, basis, f.diag)
        .unwrap();
    let info = grid.info;
    let (cells, items) = grid.download(g).unwrap();
    let n = f.host_sites.len();
    let radius = |r: &[f32; 2]| match basis {
        Basis::Lehtinen => r[1].min(f.diag),
        _ => (4.0 * r[0].min(f.diag)).min(f.diag),
    };
    let boxes: Vec<([f32; 3], [f32; 3])> = f
        .host_sites
        .iter()
        .zip(&f.host_radii)
        .map(|(s, r)| {
            let c = s.position;
            let r = radius(r);
            (
                [c[0] - r, c[1] - r, c[2] - r],
                [c[0] + r, c[1] + r, c[2] + r],
            )
        })
        .collect();
    let lo = (0..3).map(|a| boxes.iter().map(|b| b.0[a]).fold(f32::MAX, f32::min));
    assert_eq!(lo.collect::<Vec<_>>(), info.origin.to_vec(), "origin");
    // The mean over the radii within 4 times the plain mean (wgsl/support_grid.wgsl TRIM).
    let radii: Vec<f64> = boxes
        .iter()
        .map(|b| 0.5 * (b.1[0] - b.0[0]) as f64)
        .collect();
    let plain = radii.iter().sum::<f64>() / n as f64;
    let kept: Vec<f64> = radii
        .iter()
        .copied()
        .filter(|&r| r <= 4.0 * plain)
        .collect();
    let mean = kept.iter().sum::<f64>() / kept.len() as f64;
    assert!(
        (info.mean_radius as f64 - mean).abs() <= 1e-5 * mean,
        "mean radius {} against {mean}",
        info.mean_radius
    );
    assert!(
        info.cell >= info.mean_radius * wider_than,
        "cell {} ",
        info.cell
    );
    let ncells = info.dims.iter().map(|&d| d as u64).product::<u64>();
    let cap = max_cells(n as u32) as u64;
    if ncells <= cap {
        assert_eq!((info.hashed, info.buckets as u64), (0, ncells), "dense");
    } else {
        assert_eq!((info.hashed, info.buckets as u64), (1, cap), "hashed");
    }
    // The cell of a point, as wgsl/shared/grid_types.wgsl `grid_cell_of` computes it.
    let cell_of = |p: [f32; 3]| -> [u32; 3] {
        std::array::from_fn(|a| {
            let g = ((p[a] - info.origin[a]) * info.inv_cell).floor() as i32;
            g.clamp(0, info.dims[a] as i32 - 1) as u32
        })
    };
    // The twin, in f64: `may` lists each element in the bucket of every cell its box
    // overlaps, `must` of every cell its ball meets by more than 1e-3 of the edge (the
    // shader grows each cell by a margin over rounding, so the cells between the two may go
    // either way); the wide ones only in the wide list, bucket `buckets`.
    let nb = info.buckets as usize + 1;
    let mut may: Vec<Vec<u32>> = vec![Vec::new(); nb];
    let mut must: Vec<Vec<u32>> = vec![Vec::new(); nb];
    let edge = info.cell as f64;
    for (k, b) in boxes.iter().enumerate() {
        let (a, z) = (cell_of(b.0), cell_of(b.1));
        let span: u64 = (0..3).map(|i| (z[i] - a[i] + 1) as u64).product();
        if span > 1024 {
            may[nb - 1].push(k as u32);
            must[nb - 1].push(k as u32);
            continue;
        }
        let centre: [f64; 3] = std::array::from_fn(|i| 0.5 * (b.0[i] as f64 + b.1[i] as f64));
        let radius = 0.5 * (b.1[0] as f64 - b.0[0] as f64);
        for cz in a[2]..=z[2] {
            for cy in a[1]..=z[1] {
                for cx in a[0]..=z[0] {
                    let c = grid_bucket([cx, cy, cz], &info) as usize;
                    may[c].push(k as u32);
                    let d2: f64 = [cx, cy, cz]
                        .iter()
                        .enumerate()
                        .map(|(i, &ci)| {
                            let lo = info.origin[i] as f64 + ci as f64 * edge + 1e-3 * edge;
                            let hi = lo + edge - 2e-3 * edge;
                            (lo - centre[i]).max(centre[i] - hi).max(0.0).powi(2)
                        })
                        .sum();
                    if d2 < radius * radius {
                        must[c].push(k as u32);
                    }
                }
            }
        }
    }
    let mut total = 0u64;
    let mut seen = vec![false; items.len()];
    for c in 0..nb {
        let [start, count] = cells[c];
        let span = &items[start as usize..(start + count) as usize];
        total += count as u64;
        assert!(
            span.windows(2).all(|w| w[0] <= w[1]),
            "bucket {c}'s items out of order"
        );
        // How often the twin lists each element here, at most and at least.
        let times = |list: &[u32], k: u32| list.iter().filter(|&&x| x == k).count();
        for &k in span {
            assert!(
                times(span, k) <= times(&may[c], k),
                "bucket {c} lists element {k} more often than its box's cells there"
            );
        }
        for &k in &must[c] {
            assert!(
                times(span, k) >= times(&must[c], k),
                "bucket {c} lists element {k} less often than its ball's cells there"
            );
        }
        for s in &mut seen[start as usize..(start + count) as usize] {
            assert!(!*s, "bucket {c}'s span overlaps another");
            *s = true;
        }
    }
    assert_eq!(cells[nb - 1][1], grid.wide, "the wide list's length");
    assert_eq!(total, grid.items, "items in all");
    let (boxed, balled) = (
        may.iter().map(Vec::len).sum::<usize>(),
        must.iter().map(Vec::len).sum::<usize>(),
    );
    assert!(balled as u64 <= total && total <= boxed as u64);
    eprintln!("{basis:?}: items {balled} (balls) <= {total} <= {boxed} (boxes)");
    eprintln!(
        "{basis:?}: {:?} cells of {:.4} (mean radius {:.4}) in {} buckets (hashed {}), {} items for {n} elements, {} wide",
        info.dims, info.cell, info.mean_radius, info.buckets, info.hashed, grid.items, grid.wide
    );
    (info, grid.wide)
}

/// The bucket of cell c, as wgsl/shared/grid_types.wgsl `grid_bucket` computes it.
fn grid_bucket(c: [u32; 3], info: &gpurad::solve::support_grid::GridInfo) -> u32 {
    if info.hashed == 0 {
        return (c[2] * info.dims[1] + c[1]) * info.dims[0] + c[0];
    }
    let mut h =
        c[0].wrapping_mul(73856093) ^ c[1].wrapping_mul(19349663) ^ c[2].wrapping_mul(83492791);
    h = (h ^ (h >> 16)).wrapping_mul(0x7feb352d);
    h = (h ^ (h >> 15)).wrapping_mul(0x846ca68b);
    h ^= h >> 16;
    h % info.buckets
}

#[test]
fn support_grid_lists_every_support_that_meets_a_cell_in_element_order() {
    let g = gpu();
    let f = fixture(&room(), 2000, 0, false);
    assert_eq!(check_grid(g, Basis::Lehtinen, &f, 1.0).0.hashed, 0);
    check_grid(g, Basis::Gaussian, &f, 1.0);
    // A binding too small for the items at the default edge (21.5 an element, 172 kB) but
    // not for the cells (97 kB): the edge doubles until the items fit (about 7 an element
    // at twice the mean radius).
    let tight = g.with_binding_limit(160_000);
    check_grid(&tight, Basis::Lehtinen, &f, 2.0);
    // Two unit quads 100 apart along the diagonal: at the mean radius the bounds need about
    // 10^10 cells, past the cap of 4 n + 4096, so the cells share the cap's buckets by a
    // hash and keep the mean radius as their edge (before the hash they widened to 55 times
    // it, and each quad's elements crowded a few cells).
    let f = fixture(&two_far_quads(0.0), 2000, 0, false);
    let (info, wide) = check_grid(g, Basis::Lehtinen, &f, 1.0);
    assert_eq!((info.hashed, info.cell, wide), (1, info.mean_radius, 0));
    check_grid(g, Basis::Gaussian, &f, 1.0);
    // The far quad shrunk to 0.05 a side: its few elements' tenth neighbours lie on the
    // other quad, 100 away, so their supports span millions of cells: they go to the wide
    // list.
    let f = fixture(&two_far_quads(0.95), 2000, 0, false);
    let (info, wide) = check_grid(g, Basis::Lehtinen, &f, 1.0);
    assert_eq!(info.hashed, 1);
    assert!(wide > 0, "no wide element");
}

/// The basis through a hashed grid with a wide list (two quads 100 apart, the far one small:
/// src/solve/support_grid.rs) against the formula: the buckets' other cells' elements weigh
/// 0, an element listed twice in a bucket counts once, and the wide elements are found.
#[test]
fn the_basis_matches_the_formula_through_hashed_buckets_and_the_wide_list() {
    let g = gpu();
    let f = fixture(&two_far_quads(0.95), 2000, 1500, false);
    let ev = BasisEvaluator::new(g).unwrap();
    let grid = ev
        .support_grid(g, &f.sites, &f.radii, Basis::Lehtinen, f.diag)
        .unwrap();
    let (cells, items) = grid.download(g).unwrap();
    // Repeats within a bucket's span (not across two spans that happen to meet).
    let repeats: usize = cells
        .iter()
        .map(|&[start, count]| {
            let span = &items[start as usize..(start + count) as usize];
            span.windows(2).filter(|w| w[0] == w[1]).count()
        })
        .sum();
    eprintln!(
        "hashed {}, {} wide, {repeats} elements listed twice in a row",
        grid.info.hashed, grid.wide
    );
    assert!(grid.info.hashed == 1 && grid.wide > 0 && repeats > 0);
    // The walk gives the bucket's elements, then the wide list's, each in element order and
    // each once (one basis group here, so each query's list is in the walk's order).
    let [start, count] = cells[cells.len() - 1];
    let wide: Vec<u32> = items[start as usize..(start + count) as usize].to_vec();
    let (lists, _) = evaluate(Basis::Lehtinen, &f, 64);
    let mut with_wide = 0;
    for (q, l) in lists.iter().enumerate() {
        let is_wide = |k: usize| wide.binary_search(&(k as u32)).is_ok();
        let split = l.iter().position(|&(k, _)| is_wide(k)).unwrap_or(l.len());
        let (own, far) = l.split_at(split);
        with_wide += (!far.is_empty()) as usize;
        assert!(
            own.windows(2).all(|w| w[0].0 < w[1].0)
                && far.windows(2).all(|w| w[0].0 < w[1].0)
                && far.iter().all(|&(k, _)| is_wide(k)),
            "query {q}: {l:?} is not the bucket's elements then the wide ones, in order"
        );
    }
    eprintln!("{with_wide} queries found wide elements");
    assert!(with_wide > 0, "no query found a wide element");
    let (gaps, sums) = compare("phi_L", Basis::Lehtinen, &f, 64);
    for s in &sums {
        assert!((s - 1.0).abs() < 1e-5, "phi_L sums to {s}");
    }
    assert!(gaps * 20 < f.host_queries.len(), "{gaps} coverage gaps");
    compare("phi_G", Basis::Gaussian, &f, 1200);
}

/// A unit quad at the origin and another 100 away along (1, 1, 1), both facing +Y, the far
/// one shrunk by `shrink` (its side 1 - shrink).
fn two_far_quads(shrink: f32) -> Scene {
    let quad = |o: glam::Vec3, side: f32| {
        [
            (0.0, 0.0),
            (0.0, 1.0),
            (1.0, 1.0),
            (0.0, 0.0),
            (1.0, 1.0),
            (1.0, 0.0),
        ]
        .map(|(x, z)| o + side * glam::Vec3::new(x, 0.0, z))
    };
    let positions: Vec<glam::Vec3> = quad(glam::Vec3::ZERO, 1.0)
        .into_iter()
        .chain(quad(glam::Vec3::splat(100.0 / 3f32.sqrt()), 1.0 - shrink))
        .collect();
    facing_up(
        positions,
        vec![0; 4],
        vec![gpurad::scene::Material::default()],
    )
}
