//! Relighting reuses R (seed, section VII): a relit solve must equal a full solve of the
//! same scene with the new lights, to within the Jacobi tolerance.

mod common;

use common::{gpu, lambda, max_rel_diff};
use glam::Vec3;
use gpurad::scene::{Light, LightKind, Scene};
use gpurad::solve::bases::Basis;
use gpurad::solve::pipeline::{Sampling, SolveOptions, Solver, TransferKind};
use gpurad::trace::Pinhole;

const TOLERANCE: f32 = 1e-6;

fn options(transfer: TransferKind, basis: Basis) -> SolveOptions {
    SolveOptions {
        sampling: Sampling::Count(400),
        transfer: Some(transfer),
        rays: 32,
        basis,
        tolerance: TOLERANCE,
        max_iterations: 2000,
        iteration: gpurad::solve::jacobi::Iteration::DEFAULT,
        seed: 7,
        width: 40,
        height: 40,
        nee: 2,
        ..common::small_solve()
    }
}

/// The Cornell box with its ceiling light dimmed to `dim` and a point light added: other
/// emission strengths and other punctual lights, the same geometry and albedo.
fn relit(mut scene: Scene, dim: f32) -> Scene {
    for m in &mut scene.materials {
        if m.name == "light" {
            m.emissive *= dim;
        }
    }
    scene.lights.push(Light {
        name: "added".into(),
        kind: LightKind::Point,
        color: Vec3::new(1.0, 0.8, 0.6),
        intensity: 4.0,
        range: None,
        position: Vec3::new(1.0, 1.5, 1.0),
        direction: Vec3::NEG_Z,
    });
    scene
}

/// The largest channel difference of `a` from `b`, and `b`'s peak.
fn image_diff(a: &gpurad::solve::render::Image, b: &gpurad::solve::render::Image) -> (f32, f32) {
    let peak = b
        .radiance
        .iter()
        .flat_map(|p| p.iter())
        .fold(0.0f32, |m, &x| m.max(x));
    let worst = a
        .radiance
        .iter()
        .zip(&b.radiance)
        .flat_map(|(p, q)| (0..3).map(move |c| (p[c] - q[c]).abs()))
        .fold(0.0f32, f32::max);
    (worst, peak)
}

fn relit_equals_full_solve(transfer: TransferKind, basis: Basis) {
    let g = gpu();
    let solver = Solver::new(g).unwrap();
    let o = options(transfer, basis);
    let base = common::scene_file("cornell_box.gltf");
    let target = relit(base.clone(), 0.25);
    let mut solved = solver.solve(g, &base, &o, &|_| {}).unwrap();
    let before = lambda(&solved);
    let stats = solver.relight(g, &mut solved, &target, &o).unwrap();
    let full = solver.solve(g, &target, &o, &|_| {}).unwrap();
    let (a, b) = (lambda(&solved), lambda(&full));
    // Both iterations stop where the largest relative change is below the tolerance; with
    // the box's albedo (at most 0.8, so the error is at most 0.8/0.2 = 4 times the last
    // change) each is within 4 x tolerance of the fixed point, so they differ by at most
    // 8 x tolerance of the peak; 10 x leaves room for f32 rounding of the sums.
    let d = max_rel_diff(&a, &b);
    assert!(
        d <= 10.0 * TOLERANCE as f64,
        "{transfer:?} {basis:?}: relit lambda differs from a full solve by {d:.2e} of the peak ({} iterations)",
        stats.iterations
    );
    // And the lights did change the solution (the test can fail).
    let moved = max_rel_diff(&before, &b);
    assert!(moved > 0.1, "the relit solution barely moved: {moved:.2e}");
    // The rendered images agree too (the same pixel samples, the same NEE streams).
    let cam = Pinhole::from_camera(&base.cameras[0]);
    let (ia, _) = solver.render(g, &solved, &cam, &o, &|_| {}).unwrap();
    let (ib, _) = solver.render(g, &full, &cam, &o, &|_| {}).unwrap();
    let (worst, peak) = image_diff(&ia, &ib);
    assert!(
        worst <= 1e-4 * peak,
        "{transfer:?} {basis:?}: relit image differs by {worst:.3e} (peak {peak:.3})"
    );
}

#[test]
fn relit_pairwise_lehtinen_equals_a_full_solve() {
    relit_equals_full_solve(TransferKind::Pairwise, Basis::Lehtinen);
}

#[test]
fn relit_gather_lehtinen_equals_a_full_solve() {
    relit_equals_full_solve(TransferKind::Gather, Basis::Lehtinen);
}

#[test]
fn relit_pairwise_gaussian_equals_a_full_solve() {
    relit_equals_full_solve(TransferKind::Pairwise, Basis::Gaussian);
}

#[test]
fn relighting_with_other_geometry_is_refused() {
    let g = gpu();
    let solver = Solver::new(g).unwrap();
    let o = options(TransferKind::Pairwise, Basis::Lehtinen);
    let base = common::scene_file("cornell_box.gltf");
    let mut solved = solver.solve(g, &base, &o, &|_| {}).unwrap();
    let mut other = base.clone();
    other.positions.truncate(other.positions.len() - 3);
    other.normals.truncate(other.normals.len() - 3);
    other.material_ids.pop();
    let Err(err) = solver.relight(g, &mut solved, &other, &o) else {
        panic!("a scene with a triangle less must be refused");
    };
    assert!(
        err.to_string().contains("triangles"),
        "unexpected message: {err}"
    );
}

#[test]
fn superposed_light_groups_equal_a_full_solve_of_those_strengths() {
    use gpurad::solve::superpose::Superposition;
    let g = gpu();
    let solver = Solver::new(g).unwrap();
    let o = options(TransferKind::Gather, Basis::Lehtinen);
    // The box's ceiling light and an added point light, as two groups.
    let whole = relit(common::scene_file("cornell_box.gltf"), 1.0);
    let mut ceiling = whole.clone();
    ceiling.lights.clear();
    let mut point = whole.clone();
    for m in &mut point.materials {
        m.emissive = Vec3::ZERO;
    }
    let cam = Pinhole::from_camera(&whole.cameras[0]);
    let mut solved = solver.solve(g, &whole, &o, &|_| {}).unwrap();
    let primary = solver.primary(g, &solved, &cam, &o, u64::MAX).unwrap();
    let sup = Superposition::new(
        g,
        &solver,
        &mut solved,
        &whole,
        &[ceiling, point],
        &cam,
        &o,
        primary.as_ref(),
    )
    .unwrap();
    let frame = sup.frame(g, &[0.3, 2.0]).unwrap();
    // The same strengths, solved and rendered from scratch.
    let mut target = whole.clone();
    for m in &mut target.materials {
        m.emissive *= 0.3;
    }
    target.lights[0].intensity *= 2.0;
    let full = solver.solve(g, &target, &o, &|_| {}).unwrap();
    let (img, _) = solver.render(g, &full, &cam, &o, &|_| {}).unwrap();
    let (worst, peak) = image_diff(&frame, &img);
    assert!(
        worst <= 1e-4 * peak,
        "superposed frame differs from a full solve by {worst:.3e} (peak {peak:.3})"
    );
    assert_eq!(frame.gap_fraction, img.gap_fraction);
    // And each group matters: without the point light the frame is darker.
    let dark = sup.frame(g, &[0.3, 0.0]).unwrap();
    let sum = |i: &gpurad::solve::render::Image| -> f64 {
        i.radiance.iter().flatten().map(|&x| x as f64).sum()
    };
    let point_only = sup.frame(g, &[0.0, 2.0]).unwrap();
    eprintln!(
        "frame {:.1}, without the point light {:.1}, the point light alone {:.1}",
        sum(&frame),
        sum(&dark),
        sum(&point_only)
    );
    // The groups add: the frame is the dark frame plus the point light's (to rounding).
    assert!(
        sum(&point_only) > 0.01 * sum(&frame),
        "the point light group is black"
    );
    assert!(
        (sum(&dark) + sum(&point_only) - sum(&frame)).abs() < 1e-4 * sum(&frame),
        "the groups do not add"
    );
    assert!(sup.frame(g, &[1.0]).is_err(), "a strength per group");
}

/// The emitters' light H is traced again only when their strengths change: moving or
/// adding punctual lights (a sun sweep) keeps it, and it still equals a fresh trace.
#[test]
fn the_emitters_light_is_traced_again_only_when_it_changes() {
    for transfer in [TransferKind::Gather, TransferKind::Pairwise] {
        let g = gpu();
        let solver = Solver::new(g).unwrap();
        let o = options(transfer, Basis::Lehtinen);
        let base = common::scene_file("cornell_box.gltf");
        let mut solved = solver.solve(g, &base, &o, &|_| {}).unwrap();
        let rays = 400 * 32;
        // Only a punctual light added: the emitters are as solved.
        let mut lit = base.clone();
        lit.lights = relit(base.clone(), 1.0).lights;
        let kept = solver.relight(g, &mut solved, &lit, &o).unwrap();
        assert_eq!(kept.emission_rays, 0, "{transfer:?}: H traced again");
        let with_kept = lambda(&solved);
        // The light dimmed: traced again, then kept for the same dimming.
        let dimmed = relit(base.clone(), 0.25);
        let traced = solver.relight(g, &mut solved, &dimmed, &o).unwrap();
        assert_eq!(traced.emission_rays, rays, "{transfer:?}");
        let again = solver.relight(g, &mut solved, &dimmed, &o).unwrap();
        assert_eq!(again.emission_rays, 0, "{transfer:?}");
        // The kept H is the traced one: a full solve of `lit` gives the same lambda.
        let full = solver.solve(g, &lit, &o, &|_| {}).unwrap();
        let d = max_rel_diff(&with_kept, &lambda(&full));
        assert!(d <= 10.0 * TOLERANCE as f64, "{transfer:?}: {d:.2e}");
    }
}

/// A solve without an environment, relit under a uniform sky: the sky's light (S, traced
/// by the relight; wgsl/gather_emission.wgsl) comes in through the box's open front, the
/// relit lambda equals a full solve under that sky, and the stats name the sky the relight
/// used (not the solve's lighting), and none again once it is taken away.
#[test]
fn a_relit_solve_is_lit_by_an_environment_and_says_so() {
    let g = gpu();
    let solver = Solver::new(g).unwrap();
    let o = options(TransferKind::Gather, Basis::Lehtinen);
    let base = common::scene_file("cornell_box.gltf");
    let mut solved = solver.solve(g, &base, &o, &|_| {}).unwrap();
    assert_eq!(solved.stats.environment, None);
    let before = lambda(&solved);
    let mut sky = base.clone();
    sky.environment = Some(std::sync::Arc::new(
        gpurad::scene::Environment::uniform(Vec3::new(2.0, 3.0, 4.0)).unwrap(),
    ));
    solver.relight(g, &mut solved, &sky, &o).unwrap();
    let full = solver.solve(g, &sky, &o, &|_| {}).unwrap();
    let d = max_rel_diff(&lambda(&solved), &lambda(&full));
    assert!(
        d <= 10.0 * TOLERANCE as f64,
        "relit under a sky: lambda differs from a full solve by {d:.2e} of the peak"
    );
    assert!(
        max_rel_diff(&before, &lambda(&full)) > 0.05,
        "the sky barely changed lambda"
    );
    assert_eq!(solved.stats.environment, full.stats.environment);
    assert!(solved.stats.environment.is_some());
    solver.relight(g, &mut solved, &base, &o).unwrap();
    assert_eq!(solved.stats.environment, None);
    let back = max_rel_diff(&lambda(&solved), &before);
    assert!(
        back <= 10.0 * TOLERANCE as f64,
        "the sky taken away again: lambda differs from the first solve by {back:.2e}"
    );
}
