//! The white furnace in the image (method.md M1, M5, M7): a closed box, albedo 0.5, every
//! surface emitting radiance 1, must show radiance E / (1 - rho) / pi = 2 everywhere.

mod common;

use common::gpu;
use gpurad::scene::{Camera, Material, Projection, Scene};
use gpurad::solve::bases::Basis;
use gpurad::solve::pipeline::{Sampling, SolveOptions, Solver, TransferKind};
use gpurad::solve::render::DirectMode;
use gpurad::trace::Pinhole;

fn furnace() -> Scene {
    let mut room = gpurad::synth::room_with_spheres(4.0, 1, 3, 3);
    for v in [&mut room.positions, &mut room.normals] {
        v.truncate(36);
    }
    room.uv_base.truncate(36);
    room.uv_emissive.truncate(36);
    room.colors.truncate(36);
    room.material_ids = vec![0; 12];
    room.materials = vec![Material {
        base_color: glam::Vec4::new(0.5, 0.5, 0.5, 1.0),
        emissive: glam::Vec3::ONE,
        ..Default::default()
    }];
    let eye = glam::Vec3::new(0.5, 2.0, 1.5);
    room.cameras = vec![Camera {
        name: "inside".into(),
        projection: Projection::Perspective {
            yfov: 1.4,
            aspect_ratio: Some(1.0),
            znear: 0.01,
            zfar: None,
        },
        world_from_camera: glam::Mat4::look_at_rh(
            eye,
            glam::Vec3::new(-1.0, 0.8, -2.0),
            glam::Vec3::Y,
        )
        .inverse(),
    }];
    room
}

fn check(
    basis: Basis,
    transfer: TransferKind,
    direct: DirectMode,
    centroids: u32,
) -> (f64, f64, u64) {
    check_with(basis, transfer, direct, centroids, 0, 1).0
}

/// The furnace image's (mean / 2, worst pixel's distance from 2, gap pixels), and its
/// pixels / 2, with `nee` shadow rays per sample to the emitters and `spp` samples.
fn check_with(
    basis: Basis,
    transfer: TransferKind,
    direct: DirectMode,
    centroids: u32,
    nee: u32,
    spp: u32,
) -> ((f64, f64, u64), Vec<f64>) {
    let physical = gpurad::solve::jacobi::TransportKernel::Physical;
    check_under(
        physical,
        basis,
        transfer,
        direct,
        centroids,
        (nee, spp, None),
    )
}

/// [`check_with`] under `kernel`, with `shaded` the renderer's shaded samples a pixel (None:
/// its default): the answer is B = E / (1 - k rho) with rho = 0.5, so radiance 2 under the
/// physical kernel (k = 1) and 4/3 under the paper's (k = 1/2); the figures are relative to
/// it.
fn check_under(
    kernel: gpurad::solve::jacobi::TransportKernel,
    basis: Basis,
    transfer: TransferKind,
    direct: DirectMode,
    centroids: u32,
    (nee, spp, shaded): (u32, u32, Option<u32>),
) -> ((f64, f64, u64), Vec<f64>) {
    let want = 1.0 / (1.0 - 0.5 * kernel.scale() as f64);
    let scene = furnace();
    let cam = Pinhole::from_camera(&scene.cameras[0]);
    let o = SolveOptions {
        sampling: Sampling::Count(centroids),
        transfer: Some(transfer),
        rays: 32,
        basis,
        kernel,
        tolerance: 1e-6,
        max_iterations: 500,
        iteration: gpurad::solve::jacobi::Iteration::DEFAULT,
        seed: 1,
        width: 48,
        height: 48,
        spp,
        direct,
        nee,
        ..common::small_solve()
    };
    let mut solver = Solver::new(gpu()).unwrap();
    if let Some(want) = shaded {
        solver.set_shaded_samples(want);
    }
    let (img, stats) = solver.run(gpu(), &scene, &cam, &o, &|_| {}).unwrap();
    let vals: Vec<f64> = img
        .radiance
        .iter()
        .zip(&img.gap_fraction)
        .filter(|(_, g)| **g == 0.0)
        .map(|(c, _)| c[0] as f64)
        .collect();
    assert!(
        vals.len() > 48 * 40,
        "{basis:?}: too many gap pixels ({})",
        stats.coverage_gap_pixels
    );
    let worst = vals
        .iter()
        .map(|v| (v / want - 1.0).abs())
        .fold(0.0, f64::max);
    let mean = vals.iter().sum::<f64>() / vals.len() as f64 / want;
    eprintln!(
        "furnace {kernel:?} {basis:?} {transfer:?} {direct:?} nee {nee}: mean {mean:.4} of {want:.4}, worst pixel {worst:.4}, {} gap pixels",
        stats.coverage_gap_pixels
    );
    let rel = vals.iter().map(|v| v / want).collect();
    ((mean, worst, stats.coverage_gap_pixels), rel)
}

/// The phi_L gather furnace in pixel mode with 16 shadow rays per shaded sample at `spp`
/// (`shaded`: the renderer's shaded samples a pixel, None its default): (mean / 2, 10th and
/// 90th percentile of the pixels / 2).
fn nee_furnace(spp: u32, shaded: Option<u32>) -> (f64, f64, f64) {
    let physical = gpurad::solve::jacobi::TransportKernel::Physical;
    let ((mean, _, _), mut rel) = check_under(
        physical,
        Basis::Lehtinen,
        TransferKind::Gather,
        DirectMode::Pixel,
        1000,
        (16, spp, shaded),
    );
    rel.sort_by(f64::total_cmp);
    (mean, rel[rel.len() / 10], rel[rel.len() * 9 / 10])
}

#[test]
fn next_event_estimation_counts_the_emitters_direct_light_once() {
    // Every wall of the furnace box emits: the emitters' direct irradiance at any point is
    // pi (the whole hemisphere at radiance 1). With next-event estimation the render adds
    // it per pixel and takes the basis's own estimate of it out of the indirect term; the
    // image must still be radiance 2 (counted twice it would be 2.5, not at all 1.5).
    let (mean, p10, p90) = nee_furnace(1, None);
    eprintln!("furnace with nee 16: mean {mean:.4}, 10th-90th percentile {p10:.3}-{p90:.3}");
    // Measured: mean 0.995, 10th-90th percentile 0.898-1.079 (16 area samples per pixel
    // over the six walls: the noise of next-event estimation, worst in a closed box).
    assert!((mean - 1.0).abs() < 0.02, "mean {mean}");
    assert!(p10 > 0.85 && p90 < 1.15, "spread {p10}-{p90}");
}

#[test]
fn next_event_estimation_on_the_shaded_subset_stays_unbiased() {
    // Past 16 spp the shadow rays are cast from about 16 of a pixel's samples only (the
    // subset that also walks the basis: src/solve/render.rs `indirect_subset`) and weighted
    // by the subset's step, 4 at 64 spp. The furnace's radiance 2 is the emission 1, the
    // emitters' direct light reflected 0.5 and the rest 0.5: weighted 1 instead of 4, the
    // image would be 1.625 (0.81 of 2), cast and weighted 4 at every sample 3.5.
    let (mean, p10, p90) = nee_furnace(64, Some(16));
    eprintln!("furnace with nee 16 on 16 of 64 spp: mean {mean:.4}, 10th-90th {p10:.3}-{p90:.3}");
    // Measured: mean 1.0000, 10th-90th percentile 0.961-1.024.
    assert!((mean - 1.0).abs() < 0.02, "mean {mean}");
    assert!(p10 > 0.9 && p90 < 1.1, "spread {p10}-{p90}");
}

#[test]
fn a_shaded_subset_smaller_than_the_grids_rows_stays_unbiased() {
    // 4 shaded samples of 64 (8 x 8): every other row of the grid, one cell each, weighted
    // 16 (src/solve/render.rs `indirect_subset` with a step past the grid's width). Weighted
    // 8 (the widest diagonal's step), the emitters' reflected 0.5 and the basis's 0.5 would
    // count half: 1.5, 0.75 of 2; taken at 8 samples of the 64, 2.5.
    let (mean, p10, p90) = nee_furnace(64, Some(4));
    eprintln!("furnace with nee 16 on 4 of 64 spp: mean {mean:.4}, 10th-90th {p10:.3}-{p90:.3}");
    // Measured: mean 1.0000, 10th-90th percentile 1.000-1.000 (the unoccluded box leaves
    // the closed-form control variate of src/solve/nee.rs no noise to add).
    assert!((mean - 1.0).abs() < 0.02, "mean {mean}");
    assert!(p10 > 0.85 && p90 < 1.15, "spread {p10}-{p90}");
}

#[test]
fn gather_furnace_image_is_two_within_two_percent() {
    for basis in [Basis::Lehtinen, Basis::Shepard] {
        let n = if basis == Basis::Shepard { 200 } else { 1000 };
        for direct in [DirectMode::Pixel, DirectMode::Basis] {
            let (_, worst, _) = check(basis, TransferKind::Gather, direct, n);
            assert!(
                worst < 0.02,
                "{basis:?} {direct:?}: a pixel is {worst} off radiance 2"
            );
        }
    }
}

#[test]
fn pairwise_furnace_image_mean_is_two_within_two_percent() {
    // The pairwise point-source estimator alone under-counts transfer between close,
    // non-facing elements (along the box's edges): mean 0.972 at n = 1000 with the integral
    // weights, worst pixel 0.227 off (0.914 with the paper's radius weights, which keep
    // the point sources throughout). With the near pairs summed by quadrature over the
    // support (src/solve/transfer.rs `NearField`): mean 0.9907, worst pixel 0.144 off; and
    // with the emitted light gathered by cosine rays (src/solve/pipeline.rs `light`),
    // measured at n = 1000: mean 0.9954, worst pixel 0.072 off. The mean meets 2%; single
    // pixels do not: the near field's area-uniform points are sparse where the kernel peaks
    // (receivers within a point spacing of an edge), so the rows near the edges stay noisy.
    let (mean, _, _) = check(
        Basis::Lehtinen,
        TransferKind::Pairwise,
        DirectMode::Pixel,
        1000,
    );
    assert!((mean - 1.0).abs() < 0.02, "mean {mean}");
}

#[test]
fn gaussian_furnace_image_converges_near_two() {
    // phi_G (not a partition of unity) solved for coefficients through the lumping of
    // src/solve/integrals.rs: it converges in the closed box, near radiance 2 but not as
    // exactly as the partitions of unity (the lumping reproduces a constant only where
    // neighbouring elements are alike). Measured at n = 1000: gather 1.069, pairwise 0.980;
    // 10th-90th percentile of the pixels 0.815-1.249 and 0.742-1.147: the basis's own
    // oscillations (the paper's finding for phi_G), so no per-pixel bound is asserted.
    for transfer in [TransferKind::Gather, TransferKind::Pairwise] {
        let ((mean, worst, _), rel) =
            check_with(Basis::Gaussian, transfer, DirectMode::Basis, 1000, 0, 1);
        let mut sorted = rel.clone();
        sorted.sort_by(f64::total_cmp);
        let pct = |q: usize| sorted[(sorted.len() - 1) * q / 100];
        let within = rel.iter().filter(|v| (*v - 1.0).abs() < 0.02).count();
        eprintln!(
            "phi_G {transfer:?}: mean {mean:.4}, worst pixel {worst:.3}, percentiles 1/10/50/90/99: \
             {:.3} {:.3} {:.3} {:.3} {:.3}; {:.1}% of pixels within 2%",
            pct(1),
            pct(10),
            pct(50),
            pct(90),
            pct(99),
            100.0 * within as f64 / rel.len() as f64
        );
        assert!(mean > 0.8 && mean < 1.15, "{transfer:?}: mean {mean}");
    }
}

#[test]
fn the_indirect_term_on_a_subset_of_the_samples_keeps_the_furnace_at_two() {
    // 64 samples: pixel mode evaluates the basis at 16 of them, weighted 4
    // (src/solve/render.rs `indirect_subset`), the emission at all 64.
    let ((mean, worst, gaps), _) = check_with(
        Basis::Lehtinen,
        TransferKind::Gather,
        DirectMode::Pixel,
        1000,
        0,
        64,
    );
    assert_eq!(gaps, 0);
    assert!(
        (mean - 1.0).abs() < 0.005 && worst < 0.02,
        "mean {mean}, worst {worst}"
    );
}

#[test]
fn the_papers_kernel_halves_the_emitters_light_per_pixel_too() {
    // The seed paper's kernel rho / (2 pi) (method.md M1) halves all transport: the furnace
    // is then B = E / (1 - rho / 2), radiance 1 / 0.75 = 4/3. In pixel mode the emitters'
    // direct light, estimated per pixel by next-event estimation, replaces the basis's
    // k c rho H and must take the same factor (measured without it: 1.1875 of the answer
    // with --nee 16; basis mode and --nee 0 do not use the estimate).
    for (direct, nee) in [
        (DirectMode::Basis, 0),
        (DirectMode::Pixel, 0),
        (DirectMode::Pixel, 16),
    ] {
        let paper = gpurad::solve::jacobi::TransportKernel::Paper;
        let ((mean, _, _), _) = check_under(
            paper,
            Basis::Lehtinen,
            TransferKind::Gather,
            direct,
            1000,
            (nee, 1, None),
        );
        assert!(
            (mean - 1.0).abs() < 0.02,
            "{direct:?} nee {nee}: mean {mean} of 4/3"
        );
    }
}
