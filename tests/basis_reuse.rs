//! The basis once per pixel (`--basis-reuse`, wgsl/render_basis.wgsl `cache_main` and
//! `reuses`): a render whose shaded samples take their pixel centre's basis value, corrected
//! by its gradient, stays within a stated tolerance of the render in which every shaded
//! sample walks the support tree, for each basis and both direct modes, with the same
//! coverage gaps; and the reuse does take effect (the images are not the same).

mod common;

use common::gpu;
use gpurad::solve::bases::Basis;
use gpurad::solve::pipeline::{SolveOptions, Solver};
use gpurad::solve::render::{DirectMode, Image};
use gpurad::trace::Pinhole;

fn options(basis: Basis, direct: DirectMode) -> SolveOptions {
    SolveOptions {
        basis,
        width: 96,
        height: 96,
        spp: 16,
        direct,
        ..common::small_solve()
    }
}

#[test]
fn reusing_the_centre_basis_stays_within_the_tolerance_of_walking_every_sample() {
    let g = gpu();
    let scene = common::scene_file("cornell_box.gltf");
    let cam = Pinhole::from_camera(&scene.cameras[0]);
    let mut solver = Solver::new(g).unwrap();
    for basis in [Basis::Lehtinen, Basis::Gaussian, Basis::Shepard] {
        for direct in [DirectMode::Pixel, DirectMode::Basis] {
            let o = options(basis, direct);
            let solved = solver.solve(g, &scene, &o, &|_| {}).unwrap();
            solver.set_basis_reuse(false);
            let (walked, _) = solver.render(g, &solved, &cam, &o, &|_| {}).unwrap();
            solver.set_basis_reuse(true);
            let (reused, stats) = solver.render(g, &solved, &cam, &o, &|_| {}).unwrap();
            assert!(stats.basis_reuse);
            let (rms, largest, differ) = common::image_difference(&walked, &reused);
            println!(
                "{basis:?} {direct:?}: RMS {rms:.2e} of the mean, largest {largest:.2e} of the \
                 peak, {differ} of {} pixels differ",
                walked.radiance.len()
            );
            // Measured on lavapipe (96 x 96, 16 spp, 600 elements), RMS of the mean / largest
            // of the peak: pixel mode 8.3e-4 / 1.7e-4 (phi_L), 1.0e-4 / 9.6e-6 (phi_G),
            // 5.8e-5 / 6.0e-6 (phi_S); basis mode, where the basis holds the shadows' edges
            // too, 5.8e-3 / 1.1e-2, 4.5e-4 / 6.1e-4, 9.0e-4 / 1.9e-3. Without the gradient
            // term phi_L's basis mode has 8.8e-3 / 3.9e-2 and fails the bound.
            let (rms_bound, largest_bound) = match direct {
                DirectMode::Pixel => (2e-3, 1e-3),
                DirectMode::Basis => (1e-2, 2e-2),
            };
            assert!(rms < rms_bound, "{basis:?} {direct:?}: RMS {rms:e}");
            assert!(
                largest < largest_bound,
                "{basis:?} {direct:?}: largest {largest:e}"
            );
            assert!(
                differ > walked.radiance.len() / 20,
                "{basis:?} {direct:?}: only {differ} pixels differ: was the centre's value used?"
            );
            assert_eq!(walked.gap_pixels, reused.gap_pixels, "{basis:?} {direct:?}");
        }
    }
}

#[test]
fn one_shaded_sample_a_pixel_does_not_reuse() {
    // With one shaded sample there is nothing to share: the render is the walk's, bit for bit.
    let g = gpu();
    let scene = common::scene_file("cornell_box.gltf");
    let cam = Pinhole::from_camera(&scene.cameras[0]);
    let mut solver = Solver::new(g).unwrap();
    let o = SolveOptions {
        spp: 1,
        ..options(Basis::Lehtinen, DirectMode::Pixel)
    };
    let solved = solver.solve(g, &scene, &o, &|_| {}).unwrap();
    solver.set_basis_reuse(false);
    let (a, _) = solver.render(g, &solved, &cam, &o, &|_| {}).unwrap();
    solver.set_basis_reuse(true);
    let (b, _) = solver.render(g, &solved, &cam, &o, &|_| {}).unwrap();
    let bits =
        |i: &Image| -> Vec<u32> { i.radiance.iter().flatten().map(|x| x.to_bits()).collect() };
    assert_eq!(bits(&a), bits(&b));
}
