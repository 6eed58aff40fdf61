//! Watchdog-sized submissions (src/gpu/submit.rs; issue: reliability): the stages that split
//! their work into submissions by `Gpu::caps` give the same image with the smallest caps as
//! with the defaults, and split exactly as the caps say (counted with the submission log).
//! Its own test binary, since the log is shared by every user of the device.

mod common;

use common::gpu;
use gpurad::gpu::submit::{SubmissionCaps, SubmissionStat};
use gpurad::gpu_scene::{GpuMaterials, GpuScene};
use gpurad::solve::emitter_tiles::EmitterTiles;
use gpurad::solve::pipeline::{SolveOptions, Solver, solve_and_render};
use gpurad::solve::render::{DirectMode, INDIRECT_SAMPLES, indirect_scale, indirect_subset};
use gpurad::trace::Pinhole;

/// The submission log is the device's: one test at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn options(direct: DirectMode) -> SolveOptions {
    SolveOptions {
        spp: 2,
        direct,
        nee: 2,
        ..common::small_solve()
    }
}

fn count(times: &[SubmissionStat], label: &str) -> u32 {
    times
        .iter()
        .find(|s| s.label == label)
        .map_or(0, |s| s.count)
}

#[test]
fn the_smallest_caps_split_every_stage_and_give_the_same_image() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let scene = common::scene_file("cornell_box.gltf");
    let cam = Pinhole::from_camera(&scene.cameras[0]);
    for direct in [DirectMode::Pixel, DirectMode::Basis] {
        let o = options(direct);
        let (usual, usual_stats) = solve_and_render(gpu(), &scene, &cam, &o).unwrap();
        let tiny = gpu().with_submission_caps(SubmissionCaps::tiny());
        tiny.time_submissions();
        let (split, split_stats) = solve_and_render(&tiny, &scene, &cam, &o).unwrap();
        let times = tiny.submission_times().expect("timed");
        assert_eq!(usual_stats.iterations, split_stats.iterations);
        assert_eq!(usual_stats.nonzeros, split_stats.nonzeros);
        assert!(
            usual.radiance == split.radiance,
            "{direct:?}: the image changed with the caps"
        );
        assert!(usual.radiance.iter().flatten().any(|&v| v > 0.0));
        // 600 sites in ranges of 64; gather chunks of 64 rows (at least one piece each).
        assert_eq!(count(&times, "radii"), 10, "{times:?}");
        assert_eq!(count(&times, "gather"), 10, "{times:?}");
        assert_eq!(count(&times, "basis eval"), 10, "{times:?}");
        // Each of the 10 bands of R a submission of its own, for every iteration recorded.
        let iterations = split_stats.iterations;
        assert!(
            count(&times, "jacobi") >= 10 * iterations,
            "{} jacobi submissions for {iterations} iterations of 10 bands",
            count(&times, "jacobi")
        );
        // 1,024 pixels in ranges of 64, in both samples.
        assert_eq!(count(&times, "render"), 2 * 16, "{times:?}");
        match direct {
            // Both samples shaded, each with its shadow rays in ranges of 64 points, and
            // its camera hits and pixel sites in ranges of 64 pixels.
            DirectMode::Pixel => {
                assert_eq!(count(&times, "nee_main"), 2 * 16, "{times:?}");
                assert_eq!(count(&times, "primary sites"), 2 * 16, "{times:?}");
            }
            DirectMode::Basis => {
                assert_eq!(count(&times, "nee_main"), 0, "{times:?}");
                assert_eq!(count(&times, "camera rays"), 2 * 16, "{times:?}");
            }
        }
        eprintln!(
            "{direct:?}: {} submissions with the smallest caps, the image bit-identical",
            times.iter().map(|s| s.count).sum::<u32>()
        );
    }
}

#[test]
fn punctual_lights_split_their_shadow_rays_and_give_the_same_image() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // The textured room: a point and a spot light, one shadow ray each per site and pixel.
    let scene = common::scene_file("textured_room.gltf");
    let cam = Pinhole::from_camera(&scene.cameras[0]);
    let o = options(DirectMode::Pixel);
    let (usual, _) = solve_and_render(gpu(), &scene, &cam, &o).unwrap();
    let tiny = gpu().with_submission_caps(SubmissionCaps::tiny());
    tiny.time_submissions();
    let (split, _) = solve_and_render(&tiny, &scene, &cam, &o).unwrap();
    let times = tiny.submission_times().expect("timed");
    assert!(
        usual.radiance == split.radiance,
        "the image changed with the caps"
    );
    // The 600 sites' epsilon, then both samples' 1,024 pixel sites, in ranges of 64.
    assert_eq!(count(&times, "emission"), 10 + 2 * 16, "{times:?}");
}

#[test]
fn emission_only_samples_split_over_the_image_and_give_the_same_image() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // 32 spp: 16 shaded samples, 16 that add only the emitted radiance at their hits. With
    // dark rays traced (no emitter tiles) those run over the whole image, in pieces; with
    // them skipped, over the span of the tile rows that see the light (the ceiling's, at the
    // top), in the same pieces of that span, those past its end dispatching nothing.
    let scene = common::scene_file("cornell_box.gltf");
    let cam = Pinhole::from_camera(&scene.cameras[0]);
    let o = SolveOptions {
        spp: 32,
        ..options(DirectMode::Pixel)
    };
    let mut solver = Solver::new(gpu()).unwrap();
    let solved = solver.solve(gpu(), &scene, &o, &|_| {}).unwrap();
    // The span's length, and whether sample 0 (which writes every pixel, over the whole
    // image) is one of the emission-only samples.
    let span = EmitterTiles::new(gpu())
        .unwrap()
        .tiles(
            gpu(),
            &GpuScene::upload(gpu(), &scene).unwrap(),
            &GpuMaterials::upload(gpu(), &scene).unwrap(),
            &cam,
            (o.width, o.height),
        )
        .unwrap()
        .span_pixels(gpu())
        .unwrap();
    assert!(span > 0 && span < 1024, "span {span}");
    let subset = indirect_subset(o.spp, o.seed, INDIRECT_SAMPLES);
    let unshaded = |k: u32| indirect_scale(k, o.spp, subset) == 0.0;
    let first_unshaded = unshaded(0);
    // Under the usual caps a run of consecutive emission-only samples past sample 0 is one
    // submission (a shaded sample between them submits what they recorded first).
    let runs = (1..o.spp)
        .filter(|&k| unshaded(k) && (k == 1 || !unshaded(k - 1)))
        .count() as u32;
    let mut images = Vec::new();
    for skip_dark_rays in [false, true] {
        solver.set_skip_dark_rays(skip_dark_rays);
        let usual_caps = gpu().with_submission_caps(SubmissionCaps::default());
        usual_caps.time_submissions();
        let (usual, _) = solver
            .render(&usual_caps, &solved, &cam, &o, &|_| {})
            .unwrap();
        let usual_times = usual_caps.submission_times().expect("timed");
        let tiny = gpu().with_submission_caps(SubmissionCaps::tiny());
        tiny.time_submissions();
        let (split, _) = solver.render(&tiny, &solved, &cam, &o, &|_| {}).unwrap();
        let times = tiny.submission_times().expect("timed");
        assert!(
            usual.radiance == split.radiance,
            "skip_dark_rays {skip_dark_rays}: the image changed with the caps"
        );
        // 16 emission-only samples of 1,024 pixels in ranges of 64; 16 shaded ones. With
        // the dark rays skipped, those past sample 0 cover the span alone, its pieces up to
        // its end, and under the usual caps each run of them shares one submission.
        let (tiny_want, usual_want) = match skip_dark_rays {
            false => (16 * 16, 16),
            true => {
                let (whole, spans) = match first_unshaded {
                    true => (1, 15),
                    false => (0, 16),
                };
                (whole * 16 + spans * span.div_ceil(64), whole + runs)
            }
        };
        assert!(runs < 16, "{runs} runs of 16 samples");
        assert_eq!(count(&times, "emission sample"), tiny_want, "{times:?}");
        assert_eq!(count(&times, "primary sites"), 16 * 16, "{times:?}");
        assert_eq!(
            count(&usual_times, "emission sample"),
            usual_want,
            "{usual_times:?}"
        );
        images.push(split.radiance);
    }
    assert!(
        images[0] == images[1],
        "skipping the dark rays changed the split image"
    );
}
