//! The pairwise transfer matrix and the Jacobi iteration (method.md M5) on lavapipe: G
//! against its formula with brute-force visibility, the iteration against a dense LU solve
//! of the same system, and a closed white furnace box.

mod common;

use common::{brute_closest, gpu};
use gpurad::bvh::{BuildOptions, Bvh, BvhBuilder};
use gpurad::gpu_scene::{GpuMaterials, GpuScene, flatten};
use gpurad::scene::{Material, Scene};
use gpurad::solve::bases::{Basis, BasisEvaluator};
use gpurad::solve::centroids::{CentroidSampler, Site, Sites};
use gpurad::solve::emission::{EmissionStage, EmissionVector, gpu_lights};
use gpurad::solve::integrals::{ElementIntegrals, Elements, PairwiseWeights, SAMPLES_PER_ELEMENT};
use gpurad::solve::jacobi::{Iteration, Jacobi, Rhs, Stopping, Transfer, TransportKernel};
use gpurad::solve::radii::{NeighborSet, Radii, RadiusFinder};
use gpurad::solve::transfer::{
    Band, DenseTransfer, GatherLists, NEAR_REACH, NEAR_SAMPLES_PER_ELEMENT, NearField,
    PairwiseTransfer, SparseTransfer,
};

struct Run {
    sites: Sites,
    radii: Radii,
    host_sites: Vec<Site>,
    host_radii: Vec<[f32; 2]>,
    host_weights: Vec<f32>,
    emission: EmissionVector,
    transfer: DenseTransfer,
    bvh: Bvh,
    /// With a near field: its points, their basis entries and counts, the entries' capacity
    /// and the area a point stands for.
    near: Option<NearHost>,
}

struct NearHost {
    points: Vec<Site>,
    entries: Vec<[u32; 2]>,
    counts: Vec<u32>,
    capacity: u32,
    point_area: f32,
    reach: f32,
}

const M: u32 = 10;

fn run(scene: &Scene, n: u32, basis: Basis) -> Run {
    // As the solve does (src/solve/pipeline.rs): phi_L's near pairs by quadrature.
    let near = (basis == Basis::Lehtinen).then_some((NEAR_SAMPLES_PER_ELEMENT, NEAR_REACH));
    run_with(scene, n, basis, PairwiseWeights::Integral, near)
}

/// The pairwise matrix of `n` elements; with `near` = (points per element, reach) its near
/// pairs by quadrature (src/solve/transfer.rs `NearField`).
fn run_with(
    scene: &Scene,
    n: u32,
    basis: Basis,
    method: PairwiseWeights,
    near: Option<(u32, f32)>,
) -> Run {
    run_with_neighbors(scene, n, basis, method, near, M)
}

/// [`run_with`] with radii that reach the `m`-th neighbour.
fn run_with_neighbors(
    scene: &Scene,
    n: u32,
    basis: Basis,
    method: PairwiseWeights,
    near: Option<(u32, f32)>,
    m: u32,
) -> Run {
    let g = gpu();
    let gs = GpuScene::upload(g, scene).unwrap();
    let mats = GpuMaterials::upload(g, scene).unwrap();
    let builder = BvhBuilder::new(g).unwrap();
    let bvh = builder
        .build(
            g,
            &gs.positions,
            gs.num_tris,
            &BuildOptions::default_preset(),
        )
        .unwrap();
    let sampler = CentroidSampler::new(g).unwrap();
    let (sites, _) = sampler.sample(g, &gs, &mats, n, 3).unwrap();
    let radii = RadiusFinder::new(g)
        .unwrap()
        .compute(g, &builder, &sites, (m, NeighborSet::DEFAULT))
        .unwrap();
    let emission = EmissionStage::new(g)
        .unwrap()
        .compute(g, &bvh, &gs, &gpu_lights(scene), &sites)
        .unwrap();
    let (lo, hi) = scene.bounds();
    let ev = BasisEvaluator::new(g).unwrap();
    let diag = (hi - lo).length();
    let grid = ev.support_grid(g, &sites, &radii, basis, diag).unwrap();
    let elements = Elements {
        sites: &sites,
        radii: &radii,
        basis,
        support_grid: &grid,
        neighbors: m,
        max_radius: diag,
    };
    let integrals = ElementIntegrals::new(g).unwrap();
    let weights = match method {
        PairwiseWeights::Integral => {
            integrals
                .integrate(
                    g,
                    &sampler,
                    &ev,
                    &gs,
                    &mats,
                    &elements,
                    SAMPLES_PER_ELEMENT,
                    9,
                )
                .unwrap()
                .weights
        }
        PairwiseWeights::Radius => integrals.radius_weights(g, &elements).unwrap(),
    };
    let near = near.map(|(k, reach)| {
        NearField::sample(g, &sampler, &ev, &gs, &mats, &elements, k, reach, 5).unwrap()
    });
    let transfer = PairwiseTransfer::new(g)
        .unwrap()
        .build_with(g, &bvh, &gs, &sites, &weights, near.as_ref())
        .unwrap();
    let near = near.map(|f| {
        let m = f.points.count as usize;
        NearHost {
            points: g.read(&f.points.buffer, m).unwrap(),
            entries: g
                .read(&f.values.entries, m * f.values.capacity as usize)
                .unwrap(),
            counts: g.read(&f.values.counts, m).unwrap(),
            capacity: f.values.capacity,
            point_area: f.point_area,
            reach: f.reach,
        }
    });
    Run {
        near,
        host_sites: g.read(&sites.buffer, n as usize).unwrap(),
        host_radii: g.read(&radii.buffer, n as usize).unwrap(),
        host_weights: g.read(&weights, n as usize).unwrap(),
        sites,
        radii,
        emission,
        transfer,
        bvh,
    }
}

fn face_normal(scene: &Scene, s: &Site) -> glam::DVec3 {
    let t = s.tri as usize;
    let p = |k: usize| scene.positions[3 * t + k].as_dvec3();
    let n = (p(1) - p(0)).cross(p(2) - p(0)).normalize();
    if s.face == 1 { -n } else { n }
}

#[test]
fn pairwise_matrix_matches_its_formula_with_brute_force_visibility() {
    let scene = common::scene_file("cornell_box.gltf");
    let n = 300u32;
    let r = run_with(&scene, n, Basis::Lehtinen, PairwiseWeights::Radius, None);
    let g = r.transfer.download(gpu()).unwrap();
    let positions = flatten(&scene.positions);
    let mut visible = 0;
    let mut disagree = 0;
    for i in 0..n as usize {
        for j in 0..n as usize {
            let got = g[i * n as usize + j] as f64;
            let (si, sj) = (&r.host_sites[i], &r.host_sites[j]);
            let pi = glam::Vec3::from(si.position).as_dvec3();
            let pj = glam::Vec3::from(sj.position).as_dvec3();
            let v = pj - pi;
            let d = v.length();
            let dir = v / d;
            let ci = glam::Vec3::from(si.normal).as_dvec3().dot(dir);
            let cj = -glam::Vec3::from(sj.normal).as_dvec3().dot(dir);
            let (ni, nj) = (face_normal(&scene, si), face_normal(&scene, sj));
            let faces = i != j && ci > 0.0 && cj > 0.0 && ni.dot(dir) > 0.0 && nj.dot(dir) < 0.0;
            let w = std::f64::consts::PI * (r.host_radii[j][1] as f64).powi(2) / M as f64;
            let formula = w * ci * cj / (std::f64::consts::PI * d * d + w);
            let o = pi + ni * 1e-4;
            let t = pj + nj * 1e-4;
            let seen = faces
                && brute_closest(
                    &positions,
                    o.to_array(),
                    (t - o).normalize().to_array(),
                    0.0,
                    (t - o).length() * (1.0 - 1e-6),
                )
                .is_none();
            let expected = if seen { formula } else { 0.0 };
            if seen {
                visible += 1;
            }
            if (got - expected).abs() > 1e-4 * (1.0 + expected) {
                disagree += 1;
                assert!(
                    got == 0.0 || expected == 0.0,
                    "G[{i}][{j}] = {got}, formula {expected}"
                );
            }
        }
    }
    eprintln!(
        "pairwise G: {} pairs, {visible} visible, {disagree} visibility disagreements",
        n * n
    );
    // Only rays grazing a block's edge may disagree on visibility between f32 and f64.
    assert!(
        disagree * 1000 < (n * n) as usize,
        "{disagree} disagreements"
    );
    assert!(visible > (n * n / 4) as usize);
}

/// Dense LU solve (partial pivoting, f64) of (I - k diag(rho) G) lambda = epsilon per channel.
fn lu_solve(g: &[f32], rho: &[[f32; 3]], eps: &[[f32; 4]], k: f64) -> Vec<[f64; 3]> {
    let n = rho.len();
    let mut out = vec![[0.0; 3]; n];
    for c in 0..3 {
        let mut a = vec![0.0f64; n * n];
        let mut b: Vec<f64> = eps.iter().map(|e| e[c] as f64).collect();
        for i in 0..n {
            for j in 0..n {
                a[i * n + j] =
                    if i == j { 1.0 } else { 0.0 } - k * rho[i][c] as f64 * g[i * n + j] as f64;
            }
        }
        for col in 0..n {
            let p = (col..n)
                .max_by(|&x, &y| a[x * n + col].abs().total_cmp(&a[y * n + col].abs()))
                .unwrap();
            if p != col {
                for j in 0..n {
                    a.swap(col * n + j, p * n + j);
                }
                b.swap(col, p);
            }
            for row in col + 1..n {
                let f = a[row * n + col] / a[col * n + col];
                for j in col..n {
                    a[row * n + j] -= f * a[col * n + j];
                }
                b[row] -= f * b[col];
            }
        }
        for row in (0..n).rev() {
            let s: f64 = (row + 1..n).map(|j| a[row * n + j] * b[j]).sum();
            b[row] = (b[row] - s) / a[row * n + row];
        }
        for i in 0..n {
            out[i][c] = b[i];
        }
    }
    out
}

#[test]
fn jacobi_equals_a_dense_lu_solve() {
    // A closed room lit by a point and a spot light: every site has a direct term or
    // gets light by interreflection.
    let scene = common::scene_file("textured_room.gltf");
    let gp = gpu();
    // phi_G is left out: with the paper's weights (2 pi alpha^2 for overlapping, unnormalised
    // elements) its row sums exceed 1 in a closed room and the iteration diverges (below).
    for (basis, kernel) in [
        (Basis::Lehtinen, TransportKernel::Physical),
        (Basis::Shepard, TransportKernel::Paper),
    ] {
        let r = run(&scene, 400, basis);
        let rhs = Rhs::unscaled(gp, &r.emission, r.sites.count).unwrap();
        let eps: Vec<[f32; 4]> = gp.read(&r.emission.epsilon, 400).unwrap();
        let g = r.transfer.download(gp).unwrap();
        let rho: Vec<[f32; 3]> = r.host_sites.iter().map(|s| s.albedo).collect();
        let exact = lu_solve(&g, &rho, &eps, kernel.scale() as f64);
        let peak = exact.iter().flatten().fold(0.0f64, |a, &b| a.max(b.abs()));
        // The acceleration's bound: the largest row sum of |R| over the max-albedo channel
        // (CPU twin: the downloaded G, rho and the kernel's k).
        let n = r.sites.count as usize;
        let bound = (0..n)
            .map(|i| {
                let row: f64 = g[i * n..(i + 1) * n].iter().map(|v| v.abs() as f64).sum();
                kernel.scale() as f64 * rho[i].iter().fold(0.0f32, |a, &b| a.max(b)) as f64 * row
            })
            .fold(0.0, f64::max)
            .min(0.999);
        for iteration in [Iteration::Jacobi, Iteration::Chebyshev] {
            let stop = Stopping {
                tolerance: 1e-7,
                max_iterations: 1000,
                iteration,
            };
            let sol = solve_dense((&r.sites, &r.transfer, &rhs), kernel, stop);
            let worst = peak * from_lu(&sol, &exact);
            eprintln!(
                "{basis:?}/{kernel:?}/{iteration:?}: {} iterations, residual {:.2e}, sigma {:.4} (bound {:.4}), worst |Jacobi - LU| {worst:.2e} of peak {peak:.3}",
                sol.iterations, sol.residual, sol.sigma, sol.bound
            );
            assert!(peak > 0.1, "the test scene must be lit (peak {peak})");
            assert!(sol.iterations > 4, "interreflection must take iterations");
            assert!(
                worst <= 1e-4 * peak,
                "{iteration:?} differs from LU by {worst}"
            );
            assert!(sol.relative_change < 1e-7 || sol.iterations == 1000);
            match iteration {
                Iteration::Jacobi => {
                    assert_eq!((sol.bound, sol.sigma, sol.restarts), (0.0, 0.0, 0))
                }
                Iteration::Chebyshev => {
                    assert!(
                        (sol.bound as f64 - bound).abs() <= 1e-5 * bound,
                        "the gate's bound {} against the host's {bound}",
                        sol.bound
                    );
                    assert!(
                        sol.sigma > 0.0 && sol.sigma <= sol.bound,
                        "sigma {}",
                        sol.sigma
                    );
                    assert!(!sol.fell_back);
                }
            }
        }
        let _ = &r.radii;
    }
}

/// The pairwise transfer of a closed box of albedo `rho` lit by its own emission.
fn bright_furnace(rho: f32) -> Run {
    let mut room = furnace_box();
    room.materials[0].base_color = glam::Vec4::new(rho, rho, rho, 1.0);
    run(&room, 400, Basis::Lehtinen)
}

/// The iteration over a dense transfer, to `stop`.
fn solve_dense(
    (sites, transfer, rhs): (&Sites, &DenseTransfer, &Rhs),
    kernel: TransportKernel,
    stop: Stopping,
) -> gpurad::solve::jacobi::Solution {
    let gp = gpu();
    Jacobi::new(gp)
        .unwrap()
        .solve_from(
            gp,
            sites,
            Transfer::Dense(transfer),
            rhs,
            kernel,
            stop,
            None,
        )
        .unwrap()
}

/// The largest |lambda - exact| over elements and channels, over the exact solution's peak.
fn from_lu(sol: &gpurad::solve::jacobi::Solution, exact: &[[f64; 3]]) -> f64 {
    let lambda: Vec<[f32; 4]> = gpu().read(&sol.lambda, exact.len()).unwrap();
    let peak = exact.iter().flatten().fold(0.0f64, |a, &b| a.max(b.abs()));
    lambda
        .iter()
        .zip(exact)
        .flat_map(|(l, e)| (0..3).map(move |c| (l[c] as f64 - e[c]).abs()))
        .fold(0.0, f64::max)
        / peak
}

/// Plain or accelerated steps to `tolerance`, at most 2,000.
fn stopping(iteration: Iteration, tolerance: f32) -> Stopping {
    Stopping {
        tolerance,
        max_iterations: 2000,
        iteration,
    }
}

#[test]
fn chebyshev_reaches_the_same_solution_in_fewer_steps() {
    // A closed box of albedo 0.9: R's spectral radius near 0.9, where plain steps shrink
    // the error by 0.9 a step and Chebyshev's by about 0.63.
    let r = bright_furnace(0.9);
    let gp = gpu();
    let g = r.transfer.download(gp).unwrap();
    let eps: Vec<[f32; 4]> = gp.read(&r.emission.epsilon, 400).unwrap();
    let rho: Vec<[f32; 3]> = r.host_sites.iter().map(|s| s.albedo).collect();
    let exact = lu_solve(&g, &rho, &eps, 1.0);
    let rhs = Rhs::unscaled(gp, &r.emission, r.sites.count).unwrap();
    let physical = TransportKernel::Physical;
    let system = (&r.sites, &r.transfer, &rhs);
    let plain = solve_dense(system, physical, stopping(Iteration::Jacobi, 1e-6));
    let fast = solve_dense(system, physical, stopping(Iteration::Chebyshev, 1e-6));
    let (ep, ef) = (from_lu(&plain, &exact), from_lu(&fast, &exact));
    eprintln!(
        "albedo 0.9: Jacobi {} steps ({ep:.2e} of the peak from LU), Chebyshev {} steps ({ef:.2e}), sigma {:.4}, bound {:.4}, raised {} times",
        plain.iterations, fast.iterations, fast.sigma, fast.bound, fast.restarts
    );
    assert!(plain.relative_change < 1e-6 && fast.relative_change < 1e-6);
    assert!(
        !fast.fell_back,
        "the guard must not end a real spectrum's acceleration"
    );
    assert!(ef <= 2e-5 && ep <= 1e-4, "errors {ef:.2e} / {ep:.2e}");
    assert!(
        fast.iterations * 2 <= plain.iterations,
        "{} accelerated steps against {} plain ones",
        fast.iterations,
        plain.iterations
    );
}

#[test]
fn a_spectrum_off_the_real_axis_ends_the_acceleration_and_still_converges() {
    // Three elements that each light only the next (R = 0.9 x a cyclic permutation): R's
    // eigenvalues are 0.9 e^(2 pi i k / 3), two of them far outside the ellipse that
    // Chebyshev's steps for [-sigma, sigma] shrink, so those steps grow; the guard must end
    // them and the plain steps must reach the fixed point (LU).
    let gp = gpu();
    let n = 3u32;
    let site = Site {
        position: [0.0; 3],
        tri: 0,
        normal: [0.0, 0.0, 1.0],
        face: 0,
        albedo: [0.9; 3],
        group: 0,
        emission: [0.0; 3],
        pad1: 0,
        bary: [0.0; 2],
        pad2: [0; 2],
    };
    let host_sites = vec![site; 3];
    let sites = Sites {
        count: n,
        buffer: gp.storage_init("cyclic sites", &host_sites).unwrap(),
    };
    // Row i sees element i + 1 (mod 3) only.
    let mut g = vec![0.0f32; 9];
    for i in 0..3 {
        g[i * 3 + (i + 1) % 3] = 1.0;
    }
    let transfer = DenseTransfer {
        count: n,
        bands: vec![Band::upload_rows(gp, 0, n, &g).unwrap()],
    };
    let eps = vec![[1.0f32, 0.5, 0.25, 0.0], [0.0; 4], [0.0; 4]];
    let rhs = Rhs {
        epsilon: gp.storage_init("cyclic epsilon", &eps).unwrap(),
        row_scale: gp.storage_init("cyclic row scale", &[1.0f32; 3]).unwrap(),
    };
    let exact = lu_solve(&g, &[[0.9; 3]; 3], &eps, 1.0);
    for iteration in [Iteration::Jacobi, Iteration::Chebyshev] {
        let sol = solve_dense(
            (&sites, &transfer, &rhs),
            TransportKernel::Physical,
            stopping(iteration, 1e-6),
        );
        let worst = from_lu(&sol, &exact);
        eprintln!(
            "{iteration:?}: {} steps, {worst:.2e} of the peak from LU, sigma {:.4}, fell back {}",
            sol.iterations, sol.sigma, sol.fell_back
        );
        assert!(sol.relative_change < 1e-6, "{iteration:?} did not converge");
        assert!(
            worst <= 1e-4,
            "{iteration:?}: {worst:.2e} of the peak from LU"
        );
        assert_eq!(sol.fell_back, iteration == Iteration::Chebyshev);
    }
}

#[test]
fn the_gpu_stops_the_iteration_at_the_first_step_under_the_tolerance() {
    // wgsl/jacobi_gate.wgsl decides on the device where the iteration stops; the host
    // records batches past it, whose steps must run empty.
    let scene = common::scene_file("textured_room.gltf");
    let gp = gpu();
    let r = run(&scene, 400, Basis::Lehtinen);
    let jacobi = Jacobi::new(gp).unwrap();
    let rhs = Rhs::unscaled(gp, &r.emission, r.sites.count).unwrap();
    let tolerance = 1e-5;
    let solve = |max_iterations: u32| {
        jacobi
            .solve(
                gp,
                &r.sites,
                Transfer::Dense(&r.transfer),
                &rhs,
                TransportKernel::Physical,
                tolerance,
                max_iterations,
            )
            .unwrap()
    };
    let read = |b: &wgpu::Buffer| gp.read::<[f32; 4]>(b, 400).unwrap();
    let sol = solve(1000);
    let k = sol.iterations;
    eprintln!(
        "stopped after {k} iterations, change {:.3e}",
        sol.relative_change
    );
    assert!(k > 4 && k < 1000, "{k} iterations");
    assert!(sol.relative_change < tolerance);
    // One step fewer: not converged yet, so the stop is the first step under the tolerance.
    let before = solve(k - 1);
    assert_eq!(before.iterations, k - 1);
    assert!(
        before.relative_change >= tolerance,
        "step {} already changed by only {:.3e}",
        k - 1,
        before.relative_change
    );
    // Capped at the stop: the same lambda to the bit, so the steps recorded after the stop
    // (up to 1000) changed nothing.
    let capped = solve(k);
    assert_eq!(capped.iterations, k);
    let (last, at_stop) = (read(&capped.lambda), read(&sol.lambda));
    assert!(
        last.iter()
            .flatten()
            .map(|v| v.to_bits())
            .eq(at_stop.iter().flatten().map(|v| v.to_bits())),
        "lambda moved after the stop"
    );
    // The gate's change is the largest relative change of the last step (CPU twin).
    let old = read(&before.lambda);
    let rel = last
        .iter()
        .zip(&old)
        .flat_map(|(n, o)| (0..3).map(move |c| (n[c] - o[c]).abs() / n[c].abs().max(1e-30)))
        .fold(0.0f32, f32::max);
    assert!(
        (rel - sol.relative_change).abs() <= 1e-3 * rel,
        "gate {:.6e}, host {rel:.6e}",
        sol.relative_change
    );
}

#[test]
fn a_diverging_iteration_is_an_error_not_an_image_of_nan() {
    // An albedo above 1 (a Scene built in memory: the loader clamps albedo below 1) makes
    // every row of R sum past 1 in a closed box, so the Neumann series diverges.
    let mut room = furnace_box();
    room.materials[0].base_color = glam::Vec4::new(1.5, 1.5, 1.5, 1.0);
    let gp = gpu();
    let r = run(&room, 400, Basis::Lehtinen);
    let e = Jacobi::new(gp)
        .unwrap()
        .solve(
            gp,
            &r.sites,
            Transfer::Dense(&r.transfer),
            &Rhs::unscaled(gp, &r.emission, r.sites.count).unwrap(),
            TransportKernel::Physical,
            1e-7,
            100_000,
        )
        .err()
        .expect("diverges");
    assert!(e.to_string().contains("diverged"), "{e}");
}

#[test]
fn gaussian_furnace_converges_with_coefficients_from_basis_sums() {
    // phi_G is not a partition of unity (10-20 elements overlap at a point with m = 10), so
    // the system is solved for coefficients: row i of R and epsilon_i times a_i / w_i, the
    // element's area share over its integral (src/solve/integrals.rs). In the closed
    // furnace box the represented radiosity sum_k lambda_k phi_k(p_i) must then be
    // E / (1 - rho).
    let room = furnace_box();
    let gp = gpu();
    let g = gpu();
    let n = 800u32;
    let r = run(&room, n, Basis::Gaussian);
    let gs = GpuScene::upload(g, &room).unwrap();
    let mats = GpuMaterials::upload(g, &room).unwrap();
    let ev = BasisEvaluator::new(g).unwrap();
    let (lo, hi) = room.bounds();
    let diag = (hi - lo).length();
    let grid = ev
        .support_grid(g, &r.sites, &r.radii, Basis::Gaussian, diag)
        .unwrap();
    let elements = Elements {
        sites: &r.sites,
        radii: &r.radii,
        basis: Basis::Gaussian,
        support_grid: &grid,
        neighbors: M,
        max_radius: diag,
    };
    let stage = ElementIntegrals::new(g).unwrap();
    let sampler = CentroidSampler::new(g).unwrap();
    let integrals = stage
        .integrate(
            g,
            &sampler,
            &ev,
            &gs,
            &mats,
            &elements,
            SAMPLES_PER_ELEMENT,
            9,
        )
        .unwrap();
    let rhs = stage
        .rhs(g, Basis::Gaussian, Some(&integrals), &r.emission, n)
        .unwrap();
    let scale: Vec<f32> = g.read(&rhs.row_scale, n as usize).unwrap();
    let overlap = scale.iter().map(|&x| 1.0 / x as f64).sum::<f64>() / n as f64;
    eprintln!("phi_G: integral over area share, mean {overlap:.2}");
    assert!(overlap > 5.0, "phi_G elements overlap: {overlap}");
    for (transfer, name) in [
        (Transfer::Dense(&r.transfer), "pairwise"),
        (
            Transfer::Sparse(&gather(&room, &r, Basis::Gaussian, 32)),
            "gather",
        ),
    ] {
        let sol = Jacobi::new(gp)
            .unwrap()
            .solve(
                gp,
                &r.sites,
                transfer,
                &rhs,
                TransportKernel::Physical,
                1e-6,
                500,
            )
            .unwrap();
        // The radiosity at each centroid from the coefficients: sum_k lambda_k phi_k(p_i).
        let lambda: Vec<[f32; 4]> = gp.read(&sol.lambda, n as usize).unwrap();
        let values = ev
            .evaluate(
                g,
                Basis::Gaussian,
                &grid,
                &r.sites,
                &r.radii,
                &r.sites.buffer,
                n,
                Basis::Gaussian.capacity(M, n),
            )
            .unwrap();
        let counts: Vec<u32> = g.read(&values.counts, n as usize).unwrap();
        let cap = values.capacity as usize;
        assert!(
            counts.iter().all(|&c| c as usize <= cap),
            "phi_G's capacity {cap} cut a list (max {:?})",
            counts.iter().max()
        );
        let entries: Vec<[u32; 2]> = g.read(&values.entries, n as usize * cap).unwrap();
        let b = 2.0 * std::f64::consts::PI;
        let rel: Vec<f64> = (0..n as usize)
            .map(|i| {
                let c = (counts[i] as usize).min(cap);
                let f: f64 = entries[i * cap..i * cap + c]
                    .iter()
                    .map(|e| f32::from_bits(e[1]) as f64 * lambda[e[0] as usize][0] as f64)
                    .sum();
                f / b
            })
            .collect();
        let mean = rel.iter().sum::<f64>() / n as f64;
        let worst = rel.iter().map(|v| (v - 1.0).abs()).fold(0.0, f64::max);
        let v_mean = lambda
            .iter()
            .zip(&scale)
            .map(|(l, &c)| l[0] as f64 / c as f64 / b)
            .sum::<f64>()
            / n as f64;
        eprintln!("phi_G furnace, {name}: values at the centroids (lambda / c) mean {v_mean:.4}");
        eprintln!(
            "phi_G furnace, {name}: mean {mean:.4}, worst centroid {worst:.3}, {} iterations",
            sol.iterations
        );
        assert!(sol.relative_change < 1e-6, "{name}: did not converge");
        // Measured (n = 800): gather values 1.003, represented 1.035; pairwise values
        // 0.819, represented 0.845. The lumping reproduces a constant only where
        // neighbouring elements are alike (the represented constant at the centroids is
        // about 1.03 here); the pairwise estimator adds its near-field deficit, larger for
        // phi_G's wide, overlapping supports than for phi_L.
        let (lo, hi) = if name == "gather" {
            (0.97, 1.12)
        } else {
            (0.8, 1.0)
        };
        assert!(mean > lo && mean < hi, "{name}: mean {mean}");
    }
}

#[test]
fn closed_white_furnace_box_reaches_e_over_one_minus_rho() {
    // A closed box, albedo 0.5, every surface emitting radiance 1: B = pi / (1 - 0.5).
    let mut room = gpurad::synth::room_with_spheres(4.0, 1, 3, 3);
    room.positions.truncate(36);
    room.normals.truncate(36);
    room.uv_base.truncate(36);
    room.uv_emissive.truncate(36);
    room.colors.truncate(36);
    room.material_ids = vec![0; 12];
    room.materials = vec![Material {
        base_color: glam::Vec4::new(0.5, 0.5, 0.5, 1.0),
        emissive: glam::Vec3::ONE,
        ..Default::default()
    }];
    let gp = gpu();
    let r = run(&room, 1500, Basis::Lehtinen);
    let sol = Jacobi::new(gp)
        .unwrap()
        .solve(
            gp,
            &r.sites,
            Transfer::Dense(&r.transfer),
            &Rhs::unscaled(gp, &r.emission, r.sites.count).unwrap(),
            TransportKernel::Physical,
            1e-6,
            500,
        )
        .unwrap();
    let lambda: Vec<[f32; 4]> = gp.read(&sol.lambda, 1500).unwrap();
    let b = 2.0 * std::f64::consts::PI;
    let wsum: f64 = r.host_weights.iter().map(|&w| w as f64).sum();
    eprintln!(
        "sum of element weights {wsum:.2}, surface area {:.2}",
        6.0 * 16.0
    );
    let mean = lambda.iter().map(|l| l[0] as f64).sum::<f64>() / lambda.len() as f64;
    let worst = lambda
        .iter()
        .map(|l| (l[0] as f64 / b - 1.0).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "white furnace: mean lambda / (E / (1 - rho)) = {:.4}, worst element {worst:.3}, {} iterations",
        mean / b,
        sol.iterations
    );
    // The pairwise point-source estimator under-counts transfer for close, non-facing
    // pairs (with point sources alone, elements along the box's edges came out 35% low and
    // the mean 0.933 at n = 1500, m = 10). With the integral weights and the near
    // pairs by quadrature over the support (`run`, as the solve does), measured: mean
    // 0.983, worst element 0.296 off (the near field's noise at the edges).
    assert!(mean / b > 0.97 && mean / b < 1.01, "mean {mean} vs {b}");
    assert!(
        wsum / 96.0 > 0.95 && wsum / 96.0 < 1.05,
        "element weights {wsum} vs area 96"
    );
}

/// The iteration on `r`'s emission as it is, physical kernel, to a relative change of
/// 1e-6: its iterations and lambda.
fn iterate(
    g: &gpurad::gpu::Gpu,
    jac: &Jacobi,
    r: &Run,
    t: Transfer<'_>,
    max_iterations: u32,
) -> (u32, Vec<[f32; 4]>) {
    let rhs = Rhs::unscaled(g, &r.emission, r.sites.count).unwrap();
    let sol = jac
        .solve(
            g,
            &r.sites,
            t,
            &rhs,
            TransportKernel::Physical,
            1e-6,
            max_iterations,
        )
        .unwrap();
    (
        sol.iterations,
        g.read(&sol.lambda, r.sites.count as usize).unwrap(),
    )
}

fn gather(scene: &Scene, r: &Run, basis: Basis, rays: u32) -> SparseTransfer {
    gather_on(gpu(), scene, r, basis, (rays, GatherLists::Full))
}

fn gather_on(
    g: &gpurad::gpu::Gpu,
    scene: &Scene,
    r: &Run,
    basis: Basis,
    rays: (u32, GatherLists),
) -> SparseTransfer {
    gather_merged_on(g, scene, r, basis, rays, true)
}

/// [`gather_on`] with the rows' repeated elements merged or not (unmerged rows hold each
/// ray's list in turn).
fn gather_merged_on(
    g: &gpurad::gpu::Gpu,
    scene: &Scene,
    r: &Run,
    basis: Basis,
    rays: (u32, GatherLists),
    merge: bool,
) -> SparseTransfer {
    try_gather(g, scene, r, basis, rays, merge).unwrap()
}

fn try_gather(
    g: &gpurad::gpu::Gpu,
    scene: &Scene,
    r: &Run,
    basis: Basis,
    rays: (u32, GatherLists),
    merge: bool,
) -> gpurad::error::Result<SparseTransfer> {
    let gs = GpuScene::upload(g, scene).unwrap();
    let ev = gpurad::solve::bases::BasisEvaluator::new(g).unwrap();
    let (lo, hi) = scene.bounds();
    let grid = ev
        .support_grid(g, &r.sites, &r.radii, basis, (hi - lo).length())
        .unwrap();
    let mats = GpuMaterials::upload(g, scene).unwrap();
    let elements = Elements {
        sites: &r.sites,
        radii: &r.radii,
        basis,
        support_grid: &grid,
        neighbors: M,
        max_radius: (hi - lo).length(),
    };
    gpurad::solve::transfer::GatherTransfer::new(g)
        .unwrap()
        .with_merged_rows(merge)
        .build(g, &r.bvh, &gs, &mats, &elements, rays, 5)
}

fn furnace_box() -> Scene {
    let mut room = gpurad::synth::room_with_spheres(4.0, 1, 3, 3);
    room.positions.truncate(36);
    room.normals.truncate(36);
    room.uv_base.truncate(36);
    room.uv_emissive.truncate(36);
    room.colors.truncate(36);
    room.material_ids = vec![0; 12];
    room.materials = vec![Material {
        base_color: glam::Vec4::new(0.5, 0.5, 0.5, 1.0),
        emissive: glam::Vec3::ONE,
        ..Default::default()
    }];
    room
}

#[test]
fn gather_white_furnace_is_exact_for_partitions_of_unity() {
    // In a closed box every gather ray hits, and phi_L and phi_S sum to 1 wherever an
    // element covers the hit, so every row of R sums to rho: lambda = E / (1 - rho) to the
    // iteration's tolerance, except for rays landing in a coverage gap of phi_L (a point
    // near an edge that no element's support reaches), each of which costs its receiver
    // 1/M of the indirect light.
    let room = furnace_box();
    let gp = gpu();
    // phi_S is global: every hit stores every element, so it gets fewer centroids. The
    // sampled lists keep one element per ray with the weight of the whole list (1 here),
    // so they are exact in the furnace too.
    for (basis, n, lists) in [
        (Basis::Lehtinen, 800u32, GatherLists::Full),
        (Basis::Shepard, 200, GatherLists::Full),
        (Basis::Lehtinen, 800, GatherLists::Sampled),
    ] {
        let r = run(&room, n, basis);
        let t = gather_on(gp, &room, &r, basis, (32, lists));
        assert_eq!(t.overflows, 0);
        let sol = Jacobi::new(gp)
            .unwrap()
            .solve(
                gp,
                &r.sites,
                Transfer::Sparse(&t),
                &Rhs::unscaled(gp, &r.emission, r.sites.count).unwrap(),
                TransportKernel::Physical,
                1e-6,
                500,
            )
            .unwrap();
        let lambda: Vec<[f32; 4]> = gp.read(&sol.lambda, n as usize).unwrap();
        let b = 2.0 * std::f64::consts::PI;
        assert_eq!(t.chunks.len(), 1);
        let counts: Vec<u32> = gp.read(&t.chunks[0].counts, n as usize * 32).unwrap();
        let gaps = counts.iter().filter(|&&c| c == 0).count();
        if lists == GatherLists::Sampled {
            // One entry per covered ray, fewer where a row's picks repeat an element.
            assert!(
                t.nonzeros <= (counts.len() - gaps) as u64,
                "at most one entry per covered ray"
            );
        }
        let worst = lambda
            .iter()
            .map(|l| (l[0] as f64 / b - 1.0).abs())
            .fold(0.0, f64::max);
        let mean = lambda.iter().map(|l| l[0] as f64 / b).sum::<f64>() / n as f64;
        eprintln!(
            "gather furnace {basis:?} {lists:?}: mean {mean:.5}, worst element off by {worst:.2e}, {gaps} of {} rays in coverage gaps, {} iterations",
            counts.len(),
            sol.iterations
        );
        // Each gap ray removes at most (1/M) x (1 - rho) of a receiver's lambda relative
        // to E/(1-rho); allow the gaps the run had, and nothing else.
        let per_ray = 1.0 / 32.0;
        assert!(
            worst <= per_ray * 2.0 + 1e-4,
            "{basis:?}: worst element {worst}"
        );
        assert!(
            (mean - 1.0).abs() <= gaps as f64 / counts.len() as f64 + 1e-4,
            "{basis:?}: mean {mean} with {gaps} gaps"
        );
        if basis == Basis::Shepard {
            assert_eq!(gaps, 0, "phi_S is global");
        }
    }
}

#[test]
fn the_two_estimators_agree_within_their_error() {
    // The sphere-disk scene (open: no estimator sees a closed surface) lit by the sun:
    // the gather estimator with many rays against the pairwise one, element by element.
    let scene = common::scene_file("sphere_disk.gltf");
    let gp = gpu();
    let r = run(&scene, 1500, Basis::Lehtinen);
    let t = gather(&scene, &r, Basis::Lehtinen, 128);
    let ts = gather_on(gp, &scene, &r, Basis::Lehtinen, (128, GatherLists::Sampled));
    let jac = Jacobi::new(gp).unwrap();
    let (_, la) = iterate(gp, &jac, &r, Transfer::Dense(&r.transfer), 500);
    let (_, lb) = iterate(gp, &jac, &r, Transfer::Sparse(&t), 500);
    let (_, lc) = iterate(gp, &jac, &r, Transfer::Sparse(&ts), 500);
    let eps: Vec<[f32; 4]> = gp.read(&r.emission.epsilon, 1500).unwrap();
    // Compare the indirect parts (lambda - epsilon), where the estimators differ.
    let ind = |l: &[[f32; 4]]| -> f64 {
        l.iter()
            .zip(&eps)
            .map(|(x, e)| (x[0] - e[0]) as f64)
            .sum::<f64>()
    };
    let (ia, ib, ic) = (ind(&la), ind(&lb), ind(&lc));
    eprintln!(
        "indirect light, summed over elements: pairwise {ia:.2}, gather {ib:.2} (ratio {:.3}), gather with sampled lists {ic:.2} (ratio {:.3}, {} of {} entries)",
        ib / ia,
        ic / ia,
        ts.nonzeros,
        t.nonzeros
    );
    assert!(ia > 0.0 && ib > 0.0);
    assert!(
        (ib / ia - 1.0).abs() < 0.1,
        "estimators disagree: {ia} vs {ib}"
    );
    assert!(
        (ic / ia - 1.0).abs() < 0.1,
        "sampled lists disagree: {ia} vs {ic}"
    );
}

#[test]
fn gather_rows_split_into_chunks_give_the_same_solution() {
    // A binding limit of 64 rows' entries forces the gather matrix into chunks of 64 rows;
    // the rays follow their global slot, so the chunked matrix and its iteration must equal
    // the single-chunk result exactly.
    let scene = common::scene_file("textured_room.gltf");
    let gp = gpu();
    let n = 300u32;
    let rays = 8u32;
    let r = run(&scene, n, Basis::Lehtinen);
    let row_bytes = rays as u64 * Basis::Lehtinen.capacity(M, n) as u64 * 8;
    let small = gp.with_binding_limit(64 * row_bytes);
    for lists in [GatherLists::Full, GatherLists::Sampled] {
        let whole = gather_on(gp, &scene, &r, Basis::Lehtinen, (rays, lists));
        let split = gather_on(&small, &scene, &r, Basis::Lehtinen, (rays, lists));
        assert_eq!(whole.chunks.len(), 1);
        assert_eq!(split.chunks.len(), n.div_ceil(64) as usize);
        assert_eq!(whole.nonzeros, split.nonzeros);
        let jac = Jacobi::new(gp).unwrap();
        let (ia, a) = iterate(gp, &jac, &r, Transfer::Sparse(&whole), 200);
        let (ib, b) = iterate(gp, &jac, &r, Transfer::Sparse(&split), 200);
        assert_eq!(ia, ib);
        assert!(a.iter().any(|l| l[0] > 0.0));
        assert_eq!(a, b, "chunked gather differs ({lists:?})");
    }
}

/// One chunk's rows as the host sees them: per ray slot its count, and per row its
/// entries in order.
fn host_rows(g: &gpurad::gpu::Gpu, t: &SparseTransfer) -> (Vec<u32>, Vec<Vec<[u32; 2]>>) {
    assert_eq!(t.chunks.len(), 1);
    let c = &t.chunks[0];
    let m = t.rays_per_receiver as usize;
    let counts: Vec<u32> = g.read(&c.counts, c.rows as usize * m).unwrap();
    let spans: Vec<[u32; 2]> = g.read(&c.spans, c.rows as usize).unwrap();
    // The rows lie one after another in `nonzeros` entries, merged (and repacked) or not.
    let entries: Vec<[u32; 2]> = g.read(&c.entries, c.nonzeros as usize).unwrap();
    assert_eq!(
        spans.iter().map(|s| s[1] as u64).sum::<u64>(),
        c.nonzeros,
        "nonzeros count the spans"
    );
    let rows = spans
        .iter()
        .map(|s| entries[s[0] as usize..(s[0] + s[1]) as usize].to_vec())
        .collect();
    (counts, rows)
}

#[test]
fn sampled_lists_pick_one_element_per_ray_with_probability_phi() {
    // The same rays (same seed) with full and with sampled lists: per ray, the sampled
    // entry must be an element of the full list, weighted by the list's phi sum; and over
    // all rays the picks must follow phi: the mean of phi_pick / w equals the mean of its
    // expectation sum_k (phi_k / w)^2 within a few standard errors.
    let scene = common::scene_file("cornell_box.gltf");
    let gp = gpu();
    let (n, m) = (600u32, 16u32);
    let r = run(&scene, n, Basis::Lehtinen);
    // Unmerged rows: each ray's list (or pick) in turn.
    let full = gather_merged_on(
        gp,
        &scene,
        &r,
        Basis::Lehtinen,
        (m, GatherLists::Full),
        false,
    );
    let sampled = gather_merged_on(
        gp,
        &scene,
        &r,
        Basis::Lehtinen,
        (m, GatherLists::Sampled),
        false,
    );
    let (counts, full_rows) = host_rows(gp, &full);
    let (counts_s, sampled_rows) = host_rows(gp, &sampled);
    assert_eq!(counts, counts_s, "the same rays and hits");
    assert_eq!(sampled.chunks[0].capacity, 1);
    let (mut got, mut expected, mut var, mut rays) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    for (row, (fr, sr)) in full_rows.iter().zip(&sampled_rows).enumerate() {
        let mut at = 0usize;
        let mut picks = sr.iter();
        for ray in 0..m as usize {
            let c = (counts[row * m as usize + ray] as usize).min(full.chunks[0].capacity as usize);
            let list = &fr[at..at + c];
            at += c;
            if c == 0 {
                continue;
            }
            let pick = picks.next().expect("one entry per covered ray");
            let phi: Vec<f64> = list.iter().map(|e| f32::from_bits(e[1]) as f64).collect();
            let w: f64 = phi.iter().sum();
            let wp = f32::from_bits(pick[1]) as f64;
            assert!(
                (wp - w).abs() <= 1e-6 * w.max(1.0),
                "weight {wp} vs list sum {w}"
            );
            let k = list
                .iter()
                .position(|e| e[0] == pick[0])
                .expect("the pick is an element of the ray's list");
            let p: Vec<f64> = phi.iter().map(|x| x / w).collect();
            let mean: f64 = p.iter().map(|x| x * x).sum();
            let second: f64 = p.iter().map(|x| x * x * x).sum();
            got += p[k];
            expected += mean;
            var += second - mean * mean;
            rays += 1;
        }
        assert!(
            picks.next().is_none(),
            "row {row}: more entries than covered rays"
        );
        assert_eq!(at, fr.len());
    }
    let sigma = var.sqrt();
    eprintln!(
        "{rays} sampled rays: sum of p_pick {got:.1}, expected {expected:.1} +- {sigma:.1}; {} entries against {}",
        sampled.nonzeros, full.nonzeros
    );
    assert!(rays > (n * m) as usize / 2);
    assert!(
        (got - expected).abs() < 4.0 * sigma,
        "{got} vs {expected} +- {sigma}"
    );
    assert!(sampled.nonzeros * 4 < full.nonzeros);
}

#[test]
fn pairwise_bands_split_by_the_binding_limit_give_the_same_solution() {
    // A binding limit of 64 rows forces the dense matrix into bands of 64 rows: the matrix
    // (point sources and near field) and the iteration (8 invocations a row, change entries per 8 rows) must equal the
    // single-band result exactly.
    let scene = common::scene_file("textured_room.gltf");
    let gp = gpu();
    let n = 300u32;
    let r = run(&scene, n, Basis::Lehtinen);
    let small = gp.with_binding_limit(64 * n as u64 * 4);
    let gs = GpuScene::upload(&small, &scene).unwrap();
    let weights = small.storage_init("weights", &r.host_weights).unwrap();
    // The same near field (its points and basis entries uploaded again, outside the small
    // limit: only the matrix's bands are under test).
    let h = r.near.as_ref().unwrap();
    let near = NearField {
        radii: &r.radii,
        points: Sites {
            count: h.points.len() as u32,
            buffer: gp.storage_init("near points", &h.points).unwrap(),
        },
        values: gpurad::solve::bases::BasisValues {
            capacity: h.capacity,
            entries: gp.storage_init("near entries", &h.entries).unwrap(),
            counts: gp.storage_init("near counts", &h.counts).unwrap(),
        },
        point_area: h.point_area,
        reach: h.reach,
        neighbors: M,
    };
    let split = PairwiseTransfer::new(&small)
        .unwrap()
        .build_with(&small, &r.bvh, &gs, &r.sites, &weights, Some(&near))
        .unwrap();
    assert_eq!(r.transfer.bands.len(), 1);
    assert_eq!(split.bands.len(), n.div_ceil(64) as usize);
    assert_eq!(
        r.transfer.download(gp).unwrap(),
        split.download(&small).unwrap()
    );
    let jac = Jacobi::new(gp).unwrap();
    let solve = |t: &DenseTransfer| iterate(gp, &jac, &r, Transfer::Dense(t), 200);
    let (ia, a) = solve(&r.transfer);
    let (ib, b) = solve(&split);
    assert_eq!(ia, ib);
    assert!(a.iter().any(|l| l[0] > 0.0));
    assert_eq!(a, b, "banded pairwise differs");
}

#[test]
fn pairwise_near_field_matches_its_quadrature_with_brute_force_visibility() {
    // The near field (wgsl/transfer_near.wgsl) against its formula in f64 on the CPU, over
    // the same quadrature points and basis entries, with brute-force visibility: for rows i
    // and their near pairs j (d_ij + alpha-dot_j <= reach alpha-dot_i)
    //   G_ij = sum_q a phi_j(y_q) cos_i cos_q V(p_i, y_q) / (pi d_iq^2 + a),
    // and the far pairs the point source of the formula test above.
    let scene = common::scene_file("cornell_box.gltf");
    let n = 300u32;
    let r = run_with(
        &scene,
        n,
        Basis::Lehtinen,
        PairwiseWeights::Integral,
        // 9,600 points, 32 a share (four times the solve's): ranges of 600 points, 16
        // dispatches of the near pass (src/solve/transfer.rs `near_points_per_dispatch`).
        Some((32, 3.0)),
    );
    let (checked, disagree) = near_field_against_quadrature(&scene, &r, 7);
    // Measured (2026-12-25): 4,380 near pairs, 0 disagreements, worst difference 7.3e-8.
    assert!(checked > 300);
    assert!(disagree * 100 <= checked, "{disagree} of {checked}");
}

#[test]
fn the_near_field_of_many_neighbours_matches_its_quadrature() {
    // --neighbors 32: a row's reach holds about 3^2 x 32 element shares, three times m = 10's,
    // and the ranges of 2n points a dispatch made an invocation trace about 580 rays; on the
    // Cornell box at 2,000 elements that passed llvmpipe's loop limit and rows lost the
    // terms of their later points (pixels down to 0.70 of their light). The ranges now
    // shrink with m (src/solve/transfer.rs `near_points_per_dispatch`).
    let scene = common::scene_file("cornell_box.gltf");
    let r = run_with_neighbors(
        &scene,
        2000,
        Basis::Lehtinen,
        PairwiseWeights::Integral,
        Some((NEAR_SAMPLES_PER_ELEMENT, NEAR_REACH)),
        32,
    );
    let (checked, disagree) = near_field_against_quadrature(&scene, &r, 41);
    // Measured: 14,276 near pairs, 0 disagreements, worst difference 5.2e-7 (with the
    // ranges of 2n points, rows off by more than a point's term: the test fails).
    assert!(checked > 1000);
    assert!(disagree * 100 <= checked, "{disagree} of {checked}");
}

/// The near field of every `step`-th row of `r` against its formula in f64 with brute-force
/// visibility (see the test above): (near pairs checked, pairs off by more than 1e-4).
fn near_field_against_quadrature(scene: &Scene, r: &Run, step: usize) -> (usize, usize) {
    let n = r.host_sites.len() as u32;
    let h = r.near.as_ref().unwrap();
    let g = r.transfer.download(gpu()).unwrap();
    let positions = flatten(&scene.positions);
    let pos = |s: &Site| glam::Vec3::from(s.position).as_dvec3();
    let nrm = |s: &Site| glam::Vec3::from(s.normal).as_dvec3();
    let a = h.point_area as f64;
    let (mut checked, mut near_pairs, mut worst) = (0, 0, 0.0f64);
    let mut disagree = 0;
    for i in (0..n as usize).step_by(step) {
        let si = &r.host_sites[i];
        let (pi, ni, gi) = (pos(si), nrm(si), face_normal(scene, si));
        let reach = h.reach as f64 * r.host_radii[i][1] as f64;
        let near =
            |j: usize| (pos(&r.host_sites[j]) - pi).length() + r.host_radii[j][1] as f64 <= reach;
        let mut expect = vec![0.0f64; n as usize];
        for (q, sq) in h.points.iter().enumerate() {
            let v = pos(sq) - pi;
            let d2 = v.length_squared();
            if d2 > reach * reach || d2 == 0.0 {
                continue;
            }
            let dir = v / d2.sqrt();
            let (ci, cq) = (ni.dot(dir), -nrm(sq).dot(dir));
            let gq = face_normal(scene, sq);
            if ci <= 0.0 || cq <= 0.0 || gi.dot(dir) <= 0.0 || gq.dot(dir) >= 0.0 {
                continue;
            }
            let o = pi + gi * 1e-4;
            let t = pos(sq) + gq * 1e-4;
            if brute_closest(
                &positions,
                o.to_array(),
                (t - o).normalize().to_array(),
                0.0,
                (t - o).length() * (1.0 - 1e-6),
            )
            .is_some()
            {
                continue;
            }
            let k = a * ci * cq / (std::f64::consts::PI * d2 + a);
            let c = h.counts[q].min(h.capacity) as usize;
            for e in &h.entries[q * h.capacity as usize..][..c] {
                let j = e[0] as usize;
                if near(j) {
                    expect[j] += f32::from_bits(e[1]) as f64 * k;
                }
            }
        }
        for j in 0..n as usize {
            if !near(j) {
                continue;
            }
            near_pairs += 1;
            let got = g[i * n as usize + j] as f64;
            let err = (got - expect[j]).abs();
            // A point's visibility may differ between f32 and f64 where its ray grazes an
            // edge: then the entry differs by at most one point's term.
            if err > 1e-4 * (1.0 + expect[j]) {
                disagree += 1;
                assert!(
                    err <= a + 1e-4,
                    "G[{i}][{j}] = {got}, quadrature {}",
                    expect[j]
                );
            }
            worst = worst.max(err);
            checked += 1;
        }
    }
    eprintln!(
        "near field: {checked} near pairs checked ({near_pairs}), {disagree} disagreements, worst |diff| {worst:.2e}"
    );
    (checked, disagree)
}

#[test]
fn merged_rows_hold_the_sums_of_the_unmerged_rows() {
    // The same rays (same seed) with and without merging (wgsl/compact_rows.wgsl
    // `merge_main`): per row, the merged entries' phi summed per element must equal the
    // unmerged row's sums (the CPU twin of the merge), within f32 rounding, and the rows
    // must have shrunk. Both list modes; on the Cornell box at 600 elements, 32 rays.
    let scene = common::scene_file("cornell_box.gltf");
    let gp = gpu();
    let (n, m) = (600u32, 32u32);
    let r = run(&scene, n, Basis::Lehtinen);
    for lists in [GatherLists::Full, GatherLists::Sampled] {
        let plain = gather_merged_on(gp, &scene, &r, Basis::Lehtinen, (m, lists), false);
        let merged = gather_merged_on(gp, &scene, &r, Basis::Lehtinen, (m, lists), true);
        let (counts, plain_rows) = host_rows(gp, &plain);
        let (counts_m, merged_rows) = host_rows(gp, &merged);
        assert_eq!(counts, counts_m, "the same rays and hits");
        let sums = |row: &[[u32; 2]]| {
            let mut s = std::collections::BTreeMap::<u32, f64>::new();
            for e in row {
                *s.entry(e[0]).or_default() += f32::from_bits(e[1]) as f64;
            }
            s
        };
        let mut repeats = 0usize;
        for (i, (p, q)) in plain_rows.iter().zip(&merged_rows).enumerate() {
            assert!(
                q.len() <= p.len(),
                "row {i} grew: {} > {}",
                q.len(),
                p.len()
            );
            let (sp, sq) = (sums(p), sums(q));
            assert_eq!(
                sp.keys().collect::<Vec<_>>(),
                sq.keys().collect::<Vec<_>>(),
                "row {i}: the same elements"
            );
            for (k, a) in &sp {
                let b = sq[k];
                assert!(
                    (a - b).abs() <= 1e-5 * a.abs().max(1.0),
                    "row {i} element {k}: unmerged sum {a}, merged {b}"
                );
            }
            // Repeats the direct-mapped table let through (an element evicted and met again).
            repeats += q.len() - sq.len();
        }
        eprintln!(
            "{lists:?}: {} entries merged into {} ({repeats} repeats left)",
            plain.nonzeros, merged.nonzeros
        );
        assert_eq!(
            plain.nonzeros,
            plain_rows.iter().map(|r| r.len() as u64).sum::<u64>()
        );
        assert!(
            merged.nonzeros * 10 < plain.nonzeros * 9,
            "{lists:?}: merging took fewer than a tenth of the entries away"
        );
    }
}

/// Iterations of `loops` loops of `trips` each, one after another in one invocation, as the
/// adapter runs them (each loop counts its own; llvmpipe shares one budget among them).
fn loop_trips(g: &gpurad::gpu::Gpu, loops: u32, trips: u32) -> Vec<u32> {
    let src = r#"
@group(0) @binding(0) var<storage, read_write> out: array<u32>;
@compute @workgroup_size(1)
fn main() {
    let loops = out[0];
    let trips = out[1];
    for (var l = 0u; l < loops; l = l + 1u) {
        var done = 0u;
        for (var i = 0u; i < trips; i = i + 1u) {
            done = done + 1u;
        }
        out[2u + l] = done;
    }
}
"#;
    let module = g.device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("loop trips"),
        source: wgpu::ShaderSource::Wgsl(src.into()),
    });
    let pipeline = g
        .device
        .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("loop trips"),
            layout: None,
            module: &module,
            entry_point: Some("main"),
            compilation_options: Default::default(),
            cache: None,
        });
    let mut init = vec![0u32; 2 + loops as usize];
    init[0] = loops;
    init[1] = trips;
    let buf = g.storage_init("loop trips", &init).unwrap();
    let bg = g.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("loop trips"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: buf.as_entire_binding(),
        }],
    });
    let mut enc = g.encoder("loop trips");
    {
        let mut pass = enc.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bg, &[]);
        pass.dispatch_workgroups(1, 1, 1);
    }
    g.submit(enc);
    g.read::<u32>(&buf, 2 + loops as usize).unwrap()[2..].to_vec()
}

#[test]
fn the_adapter_loop_limit_is_as_gpu_loop_limit_says() {
    // gpurad's stages whose loops grow with the input check them against
    // `Gpu::loop_limit` (llvmpipe: 65,535 iterations of all of an invocation's loops
    // together, then every loop exits silently). Measured here, so a Mesa that changes it
    // fails this test rather than gpurad's results.
    let g = gpu();
    let one = loop_trips(g, 1, 100_000)[0] as u64;
    let two = loop_trips(g, 2, 40_000);
    eprintln!(
        "{}: one loop of 100,000 ran {one}; two of 40,000 ran {} and {}",
        g.info.name, two[0], two[1]
    );
    match g.loop_limit() {
        Some(limit) => {
            // A back-edge or two either side of the limit (the loop's own exit test).
            assert!(one.abs_diff(limit) <= 2, "one loop: {one} against {limit}");
            assert_eq!(two[0], 40_000);
            // The second loop gets what the first left: one budget for the invocation.
            let total = two[0] as u64 + two[1] as u64;
            assert!(
                total.abs_diff(limit) <= 4,
                "two loops: {total} against {limit}"
            );
        }
        None => {
            assert_eq!(one, 100_000);
            assert_eq!(two, vec![40_000, 40_000]);
        }
    }
}

#[test]
fn phi_s_gather_rows_are_dense_and_keep_every_ray() {
    // phi_S is global: a gather ray's hit on the validation's disk lists about 1,434 of
    // 1,470 elements, so a receiver's 80 rays carry about 115,000 entries. Copied as lists
    // (wgsl/compact_rows.wgsl compact_main) they passed lavapipe's loop limit, the copies
    // ended early, and the sphere's underside lost up to half its light (VALIDATION.md).
    // The rows are now summed per element (dense_main: M iterations an invocation).
    let scene = common::scene_file("sphere_disk.gltf");
    let g = gpu();
    let n = 1470u32;
    let r = run(&scene, n, Basis::Shepard);
    let nu = n as usize;
    // Row i as n sums, from the chunks' spans and entries.
    let rows_of = |t: &SparseTransfer| -> Vec<Vec<f64>> {
        let mut rows = vec![vec![0.0f64; nu]; nu];
        for c in &t.chunks {
            let spans: Vec<[u32; 2]> = g.read(&c.spans, c.rows as usize).unwrap();
            let end = spans
                .iter()
                .map(|s| (s[0] + s[1]) as usize)
                .max()
                .unwrap_or(0);
            let entries: Vec<[u32; 2]> = g.read(&c.entries, end.max(1)).unwrap();
            for (k, s) in spans.iter().enumerate() {
                let row = &mut rows[c.first_row as usize + k];
                for e in &entries[s[0] as usize..(s[0] + s[1]) as usize] {
                    row[e[0] as usize] += f32::from_bits(e[1]) as f64;
                }
            }
        }
        rows
    };
    for m in [16u32, 80] {
        let t = gather_on(g, &scene, &r, Basis::Shepard, (m, GatherLists::Full));
        assert_eq!(t.nonzeros, n as u64 * n as u64, "{m} rays: dense rows");
        assert_eq!(t.overflows, 0);
        let rows = rows_of(&t);
        // phi_S sums to 1 wherever an element counts, so a row's entries add up to the
        // number of its rays whose hit has a count.
        let mut worst = 0.0f64;
        for c in &t.chunks {
            let counts: Vec<u32> = g.read(&c.counts, (c.rows * m) as usize).unwrap();
            for k in 0..c.rows as usize {
                let hits = counts[k * m as usize..(k + 1) * m as usize]
                    .iter()
                    .filter(|&&x| x > 0)
                    .count() as f64;
                let sum: f64 = rows[c.first_row as usize + k].iter().sum();
                worst = worst.max((sum - hits).abs() / m as f64);
            }
        }
        eprintln!(
            "phi_S gather, {m} rays: {} chunks, rows' mass off by {worst:.2e} of M at most",
            t.chunks.len()
        );
        assert!(worst < 1e-4, "{m} rays: a row lost {worst} of its rays");
    }
    // The dense rows against the lists summed on the CPU, at 16 rays (where the lists fit
    // the loop limit): the same phi from the same rays.
    let lists = rows_of(&gather_merged_on(
        g,
        &scene,
        &r,
        Basis::Shepard,
        (16, GatherLists::Full),
        false,
    ));
    let dense = rows_of(&gather_on(
        g,
        &scene,
        &r,
        Basis::Shepard,
        (16, GatherLists::Full),
    ));
    let diff = lists
        .iter()
        .zip(&dense)
        .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
        .fold(0.0f64, f64::max);
    assert!(diff < 1e-5, "dense rows against the summed lists: {diff}");
    // Split into chunks of 128 rows and batches of 11 receivers' rays by a binding limit of
    // 2 MiB: the same rows bit for bit (each (row, element) sums its rays in order).
    let small = g.with_binding_limit(2 << 20);
    let split = gather_on(&small, &scene, &r, Basis::Shepard, (16, GatherLists::Full));
    assert_eq!(split.chunks.len(), nu.div_ceil(128));
    assert_eq!(
        rows_of(&split),
        dense,
        "dense rows split into chunks and batches"
    );
    // The batches' counts land where their rows are.
    let counts_of = |t: &SparseTransfer, gp: &gpurad::gpu::Gpu| -> Vec<u32> {
        t.chunks
            .iter()
            .flat_map(|c| gp.read::<u32>(&c.counts, (c.rows * 16) as usize).unwrap())
            .collect()
    };
    let whole = gather_on(g, &scene, &r, Basis::Shepard, (16, GatherLists::Full));
    assert_eq!(counts_of(&split, &small), counts_of(&whole, g));
    // Where the lists do not fit (80 rays, unmerged), an error naming the limit, not rows
    // cut short.
    if g.loop_limit().is_some() {
        let e = try_gather(
            g,
            &scene,
            &r,
            Basis::Shepard,
            (80, GatherLists::Full),
            false,
        )
        .err()
        .expect("80 rays of phi_S lists pass the loop limit");
        assert!(e.to_string().contains("ends every shader loop"), "{e}");
    }
}
