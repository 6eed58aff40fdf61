//! `gpurad bench scaling`: how each stage of the solve grows with the number of elements
//! and with the number of triangles, and the memory R takes per element.
//!
//! Two sweeps, each a seeded solve and render per point (`bench::solve_options`, after a
//! warm-up that compiles every pipeline): the elements sweep on one scene (the Cornell
//! box: 32 triangles, so only n grows), the triangles sweep on the synthetic benchmark
//! room (`synth::benchmark_room_of`, with a point light) at a fixed n. Per stage, the wall time of every point
//! and the least-squares slope of log(time) against log(x): about 1 for a stage linear in
//! x, 2 for the pairwise estimator's n^2. A point the adapter cannot hold (the solve's
//! memory preflight refuses it, or an allocation fails for want of memory) is recorded with
//! the refusal and left out of the fits; any other error ends the study.

use crate::Result;
use crate::bench::{Spread, bench_solve_runs, solve_options, solve_warm_up};
use crate::gpu::Gpu;
use crate::scene::Scene;
use crate::solve::pipeline::{Solver, TransferKind};
use crate::validate::plot::{self, Figure, Panel, Series, Style};
use serde::Serialize;
use std::path::Path;

/// What to sweep.
#[derive(Debug, Clone)]
pub struct ScalingOptions {
    /// Element counts of the elements sweep.
    pub elements: Vec<u32>,
    /// Triangle counts (approximate) of the triangles sweep.
    pub triangles: Vec<u64>,
    /// Elements of every triangles-sweep point.
    pub triangle_sweep_elements: u32,
    /// The transfer estimator (None: the solve's default).
    pub transfer: Option<TransferKind>,
    /// Gather rays per element.
    pub rays: u32,
    /// What the gather estimator keeps per ray.
    pub gather_lists: crate::solve::transfer::GatherLists,
    /// phi_L's coverage-gap probes per element (0: no fill).
    pub gap_probes: u32,
    /// phi_L's occlusion bound K (0: none).
    pub radius_occlusion: f32,
    /// How the iteration steps.
    pub iteration: crate::solve::jacobi::Iteration,
    /// Image size (square).
    pub size: u32,
    /// Solves per point (the median is reported).
    pub repeats: u32,
}

impl ScalingOptions {
    /// The default sweeps: n = 1,000 to 100,000 on the Cornell box, and 1,000 to 2.3M
    /// triangles (Lehtinen 2008's largest scene) at 10,000 elements; 256 x 256, 32 rays.
    pub fn default_sweeps() -> ScalingOptions {
        ScalingOptions {
            elements: vec![1_000, 3_000, 10_000, 30_000, 100_000],
            triangles: vec![1_000, 10_000, 100_000, 1_000_000, 2_300_000],
            triangle_sweep_elements: 10_000,
            transfer: None,
            rays: 32,
            gather_lists: crate::solve::transfer::GatherLists::Full,
            gap_probes: crate::solve::coverage::DEFAULT_PROBES,
            radius_occlusion: crate::solve::occlusion::DEFAULT_REACH,
            iteration: crate::solve::jacobi::Iteration::DEFAULT,
            size: 256,
            repeats: 1,
        }
    }
}

/// One point of a sweep.
#[derive(Debug, Clone, Serialize)]
pub struct ScalingPoint {
    /// The swept quantity (elements or triangles, as solved).
    pub x: u64,
    pub triangles: u64,
    pub elements: u32,
    pub transfer: Option<TransferKind>,
    pub nonzeros: u64,
    pub iterations: u32,
    /// Median wall time of each stage (ms), in the solve's order.
    pub stages_ms: Vec<(String, f64)>,
    pub total_ms: Option<Spread>,
    /// GPU bytes of the stored R, and per element.
    pub transfer_bytes: u64,
    pub transfer_bytes_per_element: f64,
    pub bvh_bytes: u64,
    /// Why the point was not solved (the preflight's "needs X MiB" or another error).
    pub refused: Option<String>,
}

/// The fitted log-log slope of one stage over a sweep's solved points.
#[derive(Debug, Clone, Serialize)]
pub struct Slope {
    pub stage: String,
    pub slope: f64,
    /// Points fitted (stages under 0.5 ms at some point are fitted over the others).
    pub points: usize,
}

/// One sweep: its points and slopes.
#[derive(Debug, Clone, Serialize)]
pub struct Sweep {
    pub name: String,
    pub scene: String,
    /// What x counts ("elements" or "triangles").
    pub x_label: String,
    pub points: Vec<ScalingPoint>,
    pub slopes: Vec<Slope>,
}

/// Both sweeps on one adapter.
#[derive(Debug, Clone, Serialize)]
pub struct Scaling {
    pub adapter: String,
    pub backend: String,
    pub rays: u32,
    pub gather_lists: crate::solve::transfer::GatherLists,
    pub gap_probes: u32,
    pub radius_occlusion: f32,
    pub size: u32,
    pub repeats: u32,
    pub sweeps: Vec<Sweep>,
}

/// Stage times below this are timer noise on a shared machine: left out of the fits.
const FIT_FLOOR_MS: f64 = 0.5;

/// Least-squares slope of log y against log x; None with fewer than two distinct x.
pub fn log_log_slope(points: &[(f64, f64)]) -> Option<f64> {
    let pts: Vec<(f64, f64)> = points
        .iter()
        .filter(|(x, y)| *x > 0.0 && *y > 0.0)
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let k = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / k,
        pts.iter().map(|p| p.1).sum::<f64>() / k,
    );
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx == 0.0 {
        return None;
    }
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    Some(sxy / sxx)
}

/// One point of a sweep. A point that does not fit the adapter (the memory preflight's
/// refusal, or an allocation the device cannot make) is recorded as refused; any other
/// error (a lost device, a failed stage) ends the study with that error.
fn sweep_point(
    gpu: &Gpu,
    solver: &Solver,
    scene: &Scene,
    x: Option<u64>,
    n: u32,
    o: &ScalingOptions,
) -> Result<ScalingPoint> {
    let opts = crate::solve::pipeline::SolveOptions {
        gap_probes: o.gap_probes,
        radius_occlusion: o.radius_occlusion,
        iteration: o.iteration,
        ..solve_options(n, o.transfer, (o.rays, o.gather_lists), o.size)
    };
    let triangles = scene.triangle_count() as u64;
    let point = match bench_solve_runs(gpu, solver, scene, &opts, o.repeats) {
        Ok(b) => ScalingPoint {
            x: x.unwrap_or(b.centroids as u64),
            triangles,
            elements: b.centroids,
            transfer: Some(b.transfer),
            nonzeros: b.nonzeros,
            iterations: b.iterations,
            stages_ms: b.stages_ms,
            total_ms: Some(b.total_ms),
            transfer_bytes: b.transfer_bytes,
            transfer_bytes_per_element: b.transfer_bytes as f64 / b.centroids.max(1) as f64,
            bvh_bytes: b.bvh_bytes,
            refused: None,
        },
        Err(e @ (crate::Error::Limits(_) | crate::Error::OutOfMemory(_))) => ScalingPoint {
            x: x.unwrap_or(n as u64),
            triangles,
            elements: n,
            transfer: o.transfer,
            nonzeros: 0,
            iterations: 0,
            stages_ms: Vec::new(),
            total_ms: None,
            transfer_bytes: 0,
            transfer_bytes_per_element: 0.0,
            bvh_bytes: 0,
            refused: Some(e.to_string()),
        },
        Err(e) => return Err(e),
    };
    Ok(point)
}

impl ScalingPoint {
    /// The median wall time of `stage` ("total": the whole solve and render) in ms; None
    /// for a refused point or a stage it did not run.
    fn ms(&self, stage: &str) -> Option<f64> {
        if self.refused.is_some() {
            None
        } else if stage == "total" {
            self.total_ms.as_ref().map(|t| t.median)
        } else {
            self.stages_ms.iter().find(|(s, _)| s == stage).map(|x| x.1)
        }
    }
}

/// The (x, ms) points of `stage` that its fit and its plot use (solved, above the floor).
fn fitted(points: &[ScalingPoint], stage: &str) -> Vec<(f64, f64)> {
    points
        .iter()
        .filter_map(|p| {
            p.ms(stage)
                .filter(|&ms| ms >= FIT_FLOOR_MS)
                .map(|ms| (p.x as f64, ms))
        })
        .collect()
}

fn slopes(points: &[ScalingPoint]) -> Vec<Slope> {
    let mut names: Vec<String> = Vec::new();
    for p in points.iter().filter(|p| p.refused.is_none()) {
        for (s, _) in &p.stages_ms {
            if !names.contains(s) {
                names.push(s.clone());
            }
        }
    }
    names.push("total".into());
    names
        .into_iter()
        .filter_map(|stage| {
            let pts = fitted(points, &stage);
            log_log_slope(&pts).map(|slope| Slope {
                stage,
                slope,
                points: pts.len(),
            })
        })
        .collect()
}

/// The synthetic benchmark room of about `triangles` triangles (`[-10, 10] x [0, 20] x
/// [-10, 10]`, closed), lit by a point light under its ceiling so that the iteration has
/// light to carry (the room itself has none).
fn lit_room(triangles: u64) -> Scene {
    let mut scene = crate::synth::benchmark_room_of(triangles);
    scene.lights.push(crate::scene::Light {
        name: "scaling point light".into(),
        kind: crate::scene::LightKind::Point,
        color: glam::Vec3::ONE,
        intensity: 400.0,
        range: None,
        position: glam::Vec3::new(0.0, 18.0, 0.0),
        direction: glam::Vec3::NEG_Y,
    });
    scene
}

/// Run both sweeps of `o` on `gpu`: the elements sweep on `element_scene`, the triangles
/// sweep on the synthetic room. `progress` gets a line per point.
pub fn run(
    gpu: &Gpu,
    element_scene: &Scene,
    o: &ScalingOptions,
    progress: &dyn Fn(&str),
) -> Result<Scaling> {
    // Every variant now: the large points' split-binding trees would compile theirs in
    // their timed stages.
    let solver = Solver::new(&gpu.compiling_every_variant())?;
    solve_warm_up(gpu, &solver, element_scene, o.rays, o.size)?;
    let mut sweeps = Vec::new();
    if !o.elements.is_empty() {
        let mut points = Vec::new();
        for &n in &o.elements {
            progress(&format!("elements sweep: n = {n}"));
            points.push(sweep_point(gpu, &solver, element_scene, None, n, o)?);
        }
        sweeps.push(Sweep {
            name: "elements".into(),
            scene: element_scene.source.file_name().map_or_else(
                || element_scene.source.display().to_string(),
                |f| f.to_string_lossy().into_owned(),
            ),
            x_label: "elements".into(),
            slopes: slopes(&points),
            points,
        });
    }
    if !o.triangles.is_empty() {
        let mut points = Vec::new();
        for &t in &o.triangles {
            let scene = lit_room(t);
            let tris = scene.triangle_count() as u64;
            progress(&format!(
                "triangles sweep: {tris} triangles, n = {}",
                o.triangle_sweep_elements
            ));
            points.push(sweep_point(
                gpu,
                &solver,
                &scene,
                Some(tris),
                o.triangle_sweep_elements,
                o,
            )?);
        }
        sweeps.push(Sweep {
            name: "triangles".into(),
            scene: format!(
                "synthetic room, 100 spheres, {} elements",
                o.triangle_sweep_elements
            ),
            x_label: "triangles".into(),
            slopes: slopes(&points),
            points,
        });
    }
    Ok(Scaling {
        adapter: gpu.info.name.clone(),
        backend: format!("{:?}", gpu.info.backend),
        rays: o.rays,
        gather_lists: o.gather_lists,
        gap_probes: o.gap_probes,
        radius_occlusion: o.radius_occlusion,
        size: o.size,
        repeats: o.repeats.max(1),
        sweeps,
    })
}

/// The stages of a sweep, in the order of its first solved point.
fn stage_names(s: &Sweep) -> Vec<String> {
    s.points
        .iter()
        .find(|p| p.refused.is_none())
        .map(|p| p.stages_ms.iter().map(|(n, _)| n.clone()).collect())
        .unwrap_or_default()
}

impl Scaling {
    /// One table per sweep (a row per stage, a column per point, the slope last), and the
    /// memory per point.
    pub fn markdown(&self) -> String {
        let mut md = format!(
            "Adapter: {} ({}); {} x {} image, {} gather rays per element ({} lists), {} gap probes per element, occlusion bound {}, median of {} solve{} per point.\n",
            self.adapter,
            self.backend,
            self.size,
            self.size,
            self.rays,
            format!("{:?}", self.gather_lists).to_lowercase(),
            self.gap_probes,
            self.radius_occlusion,
            self.repeats,
            if self.repeats == 1 { "" } else { "s" }
        );
        for s in &self.sweeps {
            md += &format!("\n### {} sweep ({})\n\n", s.name, s.scene);
            md += &format!("| stage: ms at {} = |", s.x_label);
            md += &s
                .points
                .iter()
                .map(|p| format!(" {} |", p.x))
                .collect::<String>();
            md += " slope |\n|---|";
            md += &"---:|".repeat(s.points.len() + 1);
            md += "\n";
            let mut rows = stage_names(s);
            rows.push("total".into());
            for stage in rows {
                md += &format!("| {stage} |");
                for p in &s.points {
                    md += &match p.ms(&stage) {
                        Some(v) => format!(" {v:.1} |"),
                        None => " - |".into(),
                    };
                }
                md += &match s.slopes.iter().find(|x| x.stage == stage) {
                    Some(x) => format!(" {:.2} |\n", x.slope),
                    None => " |\n".into(),
                };
            }
            md += "\n| point | elements | triangles | estimator | nonzeros | iterations | R bytes | R bytes per element | BVH bytes |\n|---:|---:|---:|---|---:|---:|---:|---:|---:|\n";
            for p in &s.points {
                match &p.refused {
                    Some(why) => {
                        md += &format!(
                            "| {} | {} | {} | refused: {} | | | | | |\n",
                            p.x,
                            p.elements,
                            p.triangles,
                            why.replace('|', "/")
                        )
                    }
                    None => {
                        md += &format!(
                            "| {} | {} | {} | {:?} | {} | {} | {} | {:.0} | {} |\n",
                            p.x,
                            p.elements,
                            p.triangles,
                            p.transfer.unwrap_or(TransferKind::DEFAULT),
                            p.nonzeros,
                            p.iterations,
                            p.transfer_bytes,
                            p.transfer_bytes_per_element,
                            p.bvh_bytes
                        )
                    }
                }
            }
        }
        md
    }

    /// A log-log plot per sweep (time of each stage against x), as `<stem>_<sweep>.png`
    /// and `.svg` in `dir`.
    pub fn plot(&self, dir: &Path, stem: &str) -> Result<Vec<std::path::PathBuf>> {
        // Ten distinct colours (matplotlib's tab10), one per stage; the total is black.
        const COLORS: [(u8, u8, u8); 10] = [
            (31, 119, 180),
            (255, 127, 14),
            (44, 160, 44),
            (214, 39, 40),
            (148, 103, 189),
            (140, 86, 75),
            (227, 119, 194),
            (127, 127, 127),
            (188, 189, 34),
            (23, 190, 207),
        ];
        let mut written = Vec::new();
        for s in &self.sweeps {
            let mut series = Vec::new();
            let mut rows = stage_names(s);
            rows.push("total".into());
            for (k, stage) in rows.iter().enumerate() {
                let pts = fitted(&s.points, stage);
                if pts.is_empty() {
                    continue;
                }
                let label = match s.slopes.iter().find(|x| &x.stage == stage) {
                    Some(x) => format!("{stage} (slope {:.2})", x.slope),
                    None => stage.clone(),
                };
                // Past the palette, the colours repeat: dashed tells those stages apart.
                let style = if k < COLORS.len() || stage == "total" {
                    Style::Markers
                } else {
                    Style::Dashed
                };
                let color = if stage == "total" {
                    plot::BLACK
                } else {
                    COLORS[k % COLORS.len()]
                };
                let mut ser = Series::new(&label, pts, color, style);
                if stage == "total" {
                    ser.width = 3;
                }
                series.push(ser);
            }
            let fig = Figure {
                panels: vec![Panel {
                    title: format!("{} sweep: {} ({})", s.name, s.scene, self.adapter),
                    x_label: s.x_label.clone(),
                    y_label: "wall time (ms)".into(),
                    series,
                    log_log: true,
                    x_range: None,
                }],
                width: 1000,
                height: 700,
            };
            let png = dir.join(format!("{stem}_{}.png", s.name));
            let svg = dir.join(format!("{stem}_{}.svg", s.name));
            plot::write(&fig, &png, &svg)?;
            written.push(png);
            written.push(svg);
        }
        Ok(written)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slope_of_a_power_law_is_its_exponent() {
        let pts: Vec<(f64, f64)> = [1e3, 1e4, 1e5]
            .iter()
            .map(|&x: &f64| (x, 3.0 * x.powf(1.5)))
            .collect();
        assert!((log_log_slope(&pts).unwrap() - 1.5).abs() < 1e-12);
        assert!(log_log_slope(&pts[..1]).is_none());
        assert!(log_log_slope(&[(10.0, 1.0), (10.0, 2.0)]).is_none());
    }

    #[test]
    fn refused_points_and_tiny_stages_are_left_out_of_the_fit() {
        let point = |x: u64, ms: f64, tiny: f64, refused: bool| ScalingPoint {
            x,
            triangles: 32,
            elements: x as u32,
            transfer: Some(TransferKind::Gather),
            nonzeros: 0,
            iterations: 1,
            stages_ms: vec![("a".into(), ms), ("b".into(), tiny)],
            total_ms: None,
            transfer_bytes: 0,
            transfer_bytes_per_element: 0.0,
            bvh_bytes: 0,
            refused: refused.then(|| "needs 9 MiB".into()),
        };
        let pts = vec![
            point(1000, 10.0, 0.1, false),
            point(10_000, 100.0, 0.2, false),
            point(100_000, 5.0, 7.0, true),
        ];
        let s = slopes(&pts);
        let a = s.iter().find(|x| x.stage == "a").unwrap();
        assert!((a.slope - 1.0).abs() < 1e-12 && a.points == 2);
        assert!(s.iter().all(|x| x.stage != "b"), "sub-floor stage fitted");
    }
}
