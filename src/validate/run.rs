//! The validation run (`gpurad validate`): the seed paper's section VIII comparison of the
//! meshless solve with the independent reference (src/validate/reference.rs) on
//! scenes/sphere_disk.gltf, for each basis (phi_L, phi_G, phi_S; paper section VI) and each
//! estimator of R (method.md M5: pairwise with the integral weights, pairwise with the
//! paper's radius weights, gather), at the paper's density (minimum separation 3, m = 10,
//! the direct light in the basis: paper section VIII-B), and a convergence study over
//! several densities. Every number written is what was run; nothing is fitted.
//!
//! Outputs (all in the `--out` folder; see VALIDATION.md for a full run):
//! - CSV of every curve: `reference_sphere.csv`, `reference_disk.csv` (B, D and their
//!   direct and indirect parts, paper figure 10), `<basis>_<estimator>_sphere.csv` and
//!   `_disk.csv` (the meridian `theta = 0` / ray `phi = 0` and the averages over each
//!   parallel / circle, figures 11-13), `convergence.csv`.
//! - Plots (PNG and SVG): `reference`, `<basis>_<estimator>` (both modes), `convergence`
//!   and `<basis>_convergence_curves` (basis mode), `convergence_pixel` and
//!   `<basis>_convergence_curves_pixel` (pixel mode), and `debug_centroids` (figures 3 and 9).
//! - Images of the scene's camera (figure 8): `direct.png` (the direct component in the
//!   phi_L basis), `solution_<basis>.png`; debug views `debug_centroids_view.png`
//!   (figure 3), `debug_site_distance.png` (figure 5), `debug_single_bounce.png` (figure 7).
//! - The table (stdout, `table.md`) and `validation.json`.
//!
//! Every run is scored in two modes (method.md M7): `--direct basis` (the paper's, the
//! keys without a prefix: B = sum_k lambda_k phi_k at each probe, wgsl/probe.wgsl) and
//! `--direct pixel` (the render's default, the JSON key `direct_pixel`, the `pixel_`
//! columns): the render itself run on the probes as its primary hits (src/solve/render.rs
//! with wgsl/hit_sites.wgsl, wgsl/emission.wgsl and wgsl/render_basis.wgsl), so the direct
//! light is evaluated at each probe with its own shadow ray and only the indirect part
//! comes from the basis, exactly as the product's images are made.

use super::floors::{self, FitStats, FloorInputs, Part, ProbeRmse};
use super::plot::{self, Figure, Panel, Series, Style};
use super::probe::{self, ProbeEvaluator, ProbeGrid, ProbeValues, Probes};
use super::reference::{self, Kernel, Reference, Resolution, SphereDisk};
use crate::gpu::Gpu;
use crate::scene::{self, LightKind, LoadOptions, Scene};
use crate::solve::bases::{Basis, Elements};
use crate::solve::centroids::Site;
use crate::solve::integrals::{ElementIntegrals, PairwiseWeights};
use crate::solve::jacobi::{Transfer, TransportKernel};
use crate::solve::pipeline::{Sampling, SolveOptions, SolvedScene, Solver, TransferKind};
use crate::solve::render::{DirectMode, Image, PrimaryHits};
use crate::solve::transfer::PairwiseTransfer;
use crate::trace::{MISS, Pinhole};
use crate::views::{self, Views};
use crate::{Error, Result};
use glam::Vec3;
use serde::Serialize;
use serde_json::json;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The paper's nominal-radius count m (section III).
const NEIGHBORS: u32 = 10;

/// Shadow rays per sample to emissive surfaces in the pixel-mode evaluation: the render
/// command's default `--nee` (src/main.rs). Inert on this scene (no emissive surface, so the
/// solve has no emitters), kept so the evaluation is the product's default render.
const PIXEL_NEE: u32 = 4;

/// Half-width of the band around the shadow edge `u = r` that the check of the pixel mode's
/// direct part on the disk leaves out: the sphere's silhouette is a 96-gon whose edges come
/// `r (1 - cos(pi / 96)) = 0.0027` inside the circle, so a probe at `u = r` may be lit or not.
const DIRECT_EDGE_BAND: f64 = 0.01;

/// The three bases in the order of the paper's figures 11-13 (phi_S, phi_G, phi_L) reversed
/// so phi_L, the one the images' exposure is taken from, runs first.
pub const BASES: [Basis; 3] = [Basis::Lehtinen, Basis::Gaussian, Basis::Shepard];

/// How R is estimated (method.md M5).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Estimator {
    /// Pairwise, point sources weighted by the integral of phi_j (the solve's default).
    PairwiseIntegral,
    /// Pairwise with the paper's weights from the radius (section VII: pi alpha^2 / m).
    PairwiseRadius,
    /// Gather: cosine rays per element, the basis at each hit.
    Gather,
}

pub const ESTIMATORS: [Estimator; 3] = [
    Estimator::PairwiseIntegral,
    Estimator::PairwiseRadius,
    Estimator::Gather,
];

impl Estimator {
    pub fn name(self) -> &'static str {
        match self {
            Estimator::PairwiseIntegral => "pairwise-integral",
            Estimator::PairwiseRadius => "pairwise-radius",
            Estimator::Gather => "gather",
        }
    }

    fn transfer(self) -> (TransferKind, PairwiseWeights) {
        match self {
            Estimator::PairwiseIntegral => (TransferKind::Pairwise, PairwiseWeights::Integral),
            Estimator::PairwiseRadius => (TransferKind::Pairwise, PairwiseWeights::Radius),
            Estimator::Gather => (TransferKind::Gather, PairwiseWeights::Integral),
        }
    }
}

/// The basis's file-name and JSON key.
pub fn basis_name(b: Basis) -> &'static str {
    match b {
        Basis::Lehtinen => "lehtinen",
        Basis::Gaussian => "gaussian",
        Basis::Shepard => "shepard",
    }
}

/// The paper's symbol.
pub fn basis_symbol(b: Basis) -> &'static str {
    match b {
        Basis::Lehtinen => "phi_L",
        Basis::Gaussian => "phi_G",
        Basis::Shepard => "phi_S",
    }
}

/// What to run.
#[derive(Debug, Clone)]
pub struct ValidateOptions {
    /// The sphere-disk scene (scenes/sphere_disk.gltf).
    pub scene: PathBuf,
    /// Output folder (created if missing).
    pub out: PathBuf,
    /// Also write the JSON here (it is always written as `validation.json` in `out`).
    pub json: Option<PathBuf>,
    /// The small CI-sized run.
    pub quick: bool,
    /// Transport kernel of the solve and of the reference (method.md M1).
    pub kernel: TransportKernel,
    /// Minimum separation of the table's runs (the paper's: 3).
    pub separation: f32,
    /// Minimum separations of the convergence study (the table's is reused).
    pub separations: Vec<f32>,
    /// Estimators of the convergence study (of those in `estimators`).
    pub convergence_estimators: Vec<Estimator>,
    /// The bases and estimators to run (all by default; `gpurad validate --bases`,
    /// `--estimators`).
    pub bases: Vec<Basis>,
    pub estimators: Vec<Estimator>,
    /// Pairwise runs only up to this many centroids (n^2 rays and matrix entries).
    pub pairwise_max_n: u32,
    /// phi_S gather runs only up to this many centroids (its rows are dense, n^2 entries,
    /// and a batch of its rays holds all n elements per ray before they are summed).
    pub shepard_gather_max_n: u32,
    /// Gather rays per element.
    pub rays: u32,
    pub seed: u32,
    /// Jacobi stopping tolerance (largest relative change).
    pub tolerance: f32,
    pub grid: ProbeGrid,
    /// Images (figure 8, debug views).
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    /// The command line that made the run (recorded in the JSON and the table).
    pub command: String,
}

/// Disk probes stop short of `R`: the disk's rim is a 128-gon whose edges come within
/// `R cos(pi / 128) = 39.988` of the centre (scenes/generate.py).
const DISK_U_MAX: f64 = 39.95;

impl ValidateOptions {
    /// The full run (VALIDATION.md) or, with `quick`, the CI-sized one.
    pub fn new(scene: PathBuf, out: PathBuf, quick: bool) -> ValidateOptions {
        if quick {
            ValidateOptions {
                scene,
                out,
                json: None,
                quick,
                kernel: TransportKernel::Physical,
                separation: 3.0,
                separations: vec![6.0, 3.0],
                convergence_estimators: vec![Estimator::PairwiseIntegral],
                bases: BASES.to_vec(),
                estimators: ESTIMATORS.to_vec(),
                pairwise_max_n: 6000,
                shepard_gather_max_n: 2000,
                rays: 32,
                seed: 1,
                tolerance: 1e-5,
                grid: ProbeGrid::uniform(36, 12, 40, DISK_U_MAX, 12),
                width: 64,
                height: 48,
                spp: 1,
                command: String::new(),
            }
        } else {
            ValidateOptions {
                scene,
                out,
                json: None,
                quick,
                kernel: TransportKernel::Physical,
                separation: 3.0,
                separations: vec![6.0, 3.0, 1.5, 0.75],
                convergence_estimators: ESTIMATORS.to_vec(),
                bases: BASES.to_vec(),
                estimators: ESTIMATORS.to_vec(),
                pairwise_max_n: 6000,
                shepard_gather_max_n: 6000,
                rays: 64,
                seed: 1,
                tolerance: 1e-5,
                grid: ProbeGrid::uniform(180, 72, 160, DISK_U_MAX, 72),
                width: 640,
                height: 480,
                spp: 4,
                command: String::new(),
            }
        }
    }

    fn reference_kernel(&self) -> Kernel {
        match self.kernel {
            TransportKernel::Physical => Kernel::Physical,
            TransportKernel::Paper => Kernel::Paper,
        }
    }
}

/// Errors of one curve against the reference.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Metrics {
    pub rmse_sphere: f64,
    pub rmse_disk: f64,
    pub max_err_sphere: f64,
    pub max_err_disk: f64,
    /// The same divided by the reference's peak on that surface.
    pub rel_rmse_sphere: f64,
    pub rel_rmse_disk: f64,
    pub rel_max_err_sphere: f64,
    pub rel_max_err_disk: f64,
    /// Where the largest error is (latitude in degrees, disk radius).
    pub max_err_sphere_at_zeta_deg: f64,
    pub max_err_disk_at_u: f64,
    /// The disk without the band `|u - r| < 2 x 3` (twice the paper's separation, the same
    /// for every density) around the shadow edge, where D jumps by beta mu and any smooth
    /// basis must smear the jump over its radius.
    pub rmse_disk_off_edge: f64,
    pub max_err_disk_off_edge: f64,
    pub rel_rmse_disk_off_edge: f64,
    /// Rows (latitudes, radii) left out because no probe of them was covered.
    pub uncovered_rows: usize,
}

/// The curves of one run on the probe grid (NaN where a row had no covered probe).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Curves {
    #[serde(rename = "meridian_B")]
    pub meridian_b: Vec<f64>,
    #[serde(rename = "average_B")]
    pub average_b: Vec<f64>,
    #[serde(rename = "average_B_direct")]
    pub average_b_direct: Vec<f64>,
    #[serde(rename = "ray_D")]
    pub ray_d: Vec<f64>,
    #[serde(rename = "average_D")]
    pub average_d: Vec<f64>,
    #[serde(rename = "average_D_direct")]
    pub average_d_direct: Vec<f64>,
    /// Coverage gaps per latitude / radius (probes no element covers; left out of averages).
    pub gaps_per_parallel: Vec<u32>,
    pub gaps_per_circle: Vec<u32>,
}

/// One solve and what was measured on it.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    pub basis: &'static str,
    pub estimator: &'static str,
    pub separation: f32,
    pub n_centroids: u32,
    pub iterations: u32,
    pub relative_change: f32,
    pub solve_ms: f64,
    /// Against the averages over each parallel / circle.
    pub average: Metrics,
    /// Against the meridian theta = 0 / the ray phi = 0.
    pub meridian: Metrics,
    pub gaps_sphere: usize,
    pub gaps_disk: usize,
    /// Probes whose element list was cut at the evaluation's capacity.
    pub truncated: usize,
    /// Range of sum_k phi_k over the covered probes (1 for phi_L and phi_S).
    pub phi_sum_min: f64,
    pub phi_sum_max: f64,
    pub channel_spread: f64,
    /// The radii (method.md M3) of the sphere's and the disk's elements.
    pub radii: RadiusStats,
    #[serde(skip)]
    pub curves: Curves,
    /// The same solve scored as the render's `--direct pixel` mode shows it.
    pub direct_pixel: PixelResult,
    /// The error in both modes with other coefficients over the same elements
    /// (src/validate/floors.rs): how much of the error is the basis's.
    pub floors: Floors,
}

/// One run's error floors (src/validate/floors.rs), scored as the run itself is: in the
/// basis mode (the basis holds all of B) and in the pixel mode (it holds the indirect
/// part; the direct part is the closed form at each probe).
#[derive(Debug, Clone, Serialize)]
pub struct Floors {
    pub basis: PartFloors,
    pub pixel: PartFloors,
    /// Largest difference between the host's Phi lambda and the GPU's fold at a probe (NaN
    /// where the matrix was not read back).
    pub matrix_check: f64,
}

/// The floors of one mode.
#[derive(Debug, Clone, Serialize)]
pub struct PartFloors {
    /// c_k times the reference's value at each centroid.
    pub interpolant: Metrics,
    /// Coefficients that interpolate the reference's values at the centroids, and the
    /// solve's values de-blended the same way (None where the basis at the centroids was not
    /// read back; `interpolation_fit` and `deblend_fit` their CGLS).
    pub interpolating: Option<Metrics>,
    pub deblended: Option<Metrics>,
    pub interpolation_fit: Option<FitStats>,
    pub deblend_fit: Option<FitStats>,
    /// The least-squares fit at the probes; None where it was not made (`best_fit_skipped`).
    pub best_fit: Option<Metrics>,
    pub best_fit_skipped: Option<String>,
    pub fit: Option<FitStats>,
    /// Per-probe RMSEs / peak (sphere, disk) of the solve, the interpolant and the fit.
    pub probe_rmse: ProbeRmse,
}

/// One solve as the render's pixel mode (method.md M7) evaluates it at the probes:
/// B(x) = E(x) + rho(x) [direct irradiance(x) + sum_k h_k phi_k(x)], h_k = (lambda_k -
/// epsilon_k) / rho_k (wgsl/render_basis.wgsl), scored against the reference as the basis
/// mode is.
#[derive(Debug, Clone, Default, Serialize)]
pub struct PixelResult {
    /// Against the averages over each parallel / circle.
    pub average: Metrics,
    /// Against the meridian theta = 0 / the ray phi = 0.
    pub meridian: Metrics,
    /// Probes the render found no element at (its gap flag) or off the mesh.
    pub gaps_sphere: usize,
    pub gaps_disk: usize,
    /// The direct part at each probe against the scene's closed form.
    pub direct_check: DirectCheck,
    /// Largest |B| difference at a covered probe between the render's basis mode at the
    /// probes (wgsl/render_basis.wgsl's own basis evaluation) and wgsl/probe.wgsl's fold:
    /// that the pixel mode's basis term is the function the basis mode scores.
    pub render_basis_max_diff: f64,
    /// Largest difference between two channels of the pixel-mode B.
    pub channel_spread: f64,
    /// Wall time of the three renders at the probes (total, direct part, basis mode).
    pub render_ms: f64,
    #[serde(skip)]
    pub curves: Curves,
}

/// The pixel mode's direct part, probe by probe (not averaged), against the once-scattered
/// sunlight of the scene (method.md M5): B* = beta mu max(0, sin zeta) on the sphere, D* =
/// beta mu for r <= u <= R on the disk (0 in the shadow).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct DirectCheck {
    pub max_err_sphere: f64,
    pub max_err_sphere_at_zeta_deg: f64,
    /// Over the disk probes with |u - r| > `edge_band`.
    pub max_err_disk: f64,
    pub max_err_disk_at_u: f64,
    pub edge_band: f64,
}

/// Median and largest nominal radius alpha (site distance) and alpha-dot (Euclidean) of the
/// elements on each surface, and the centroids there.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct RadiusStats {
    pub sphere_centroids: usize,
    pub disk_centroids: usize,
    pub sphere_alpha_median: f64,
    pub sphere_alpha_max: f64,
    pub sphere_alpha_dot_median: f64,
    pub sphere_alpha_dot_max: f64,
    pub disk_alpha_median: f64,
    pub disk_alpha_max: f64,
    pub disk_alpha_dot_median: f64,
    pub disk_alpha_dot_max: f64,
}

fn radius_stats(gpu: &Gpu, solved: &SolvedScene, sites: &[Site]) -> Result<RadiusStats> {
    let radii: Vec<[f32; 2]> = gpu.read(&solved.radii.buffer, sites.len())?;
    let pick = |sphere: bool, c: usize| -> Vec<f64> {
        let mut v: Vec<f64> = sites
            .iter()
            .zip(&radii)
            .filter(|(s, _)| (s.position[1] > 1.0) == sphere)
            .map(|(_, r)| r[c] as f64)
            .collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let med = |v: &[f64]| v.get(v.len() / 2).copied().unwrap_or(f64::NAN);
    let max = |v: &[f64]| v.last().copied().unwrap_or(f64::NAN);
    let (sa, sd, da, dd) = (pick(true, 0), pick(true, 1), pick(false, 0), pick(false, 1));
    Ok(RadiusStats {
        sphere_centroids: sa.len(),
        disk_centroids: da.len(),
        sphere_alpha_median: med(&sa),
        sphere_alpha_max: max(&sa),
        sphere_alpha_dot_median: med(&sd),
        sphere_alpha_dot_max: max(&sd),
        disk_alpha_median: med(&da),
        disk_alpha_max: max(&da),
        disk_alpha_dot_median: med(&dd),
        disk_alpha_dot_max: max(&dd),
    })
}

/// A run that was not made, and why.
#[derive(Debug, Clone, Serialize)]
pub struct Skipped {
    pub basis: &'static str,
    pub estimator: &'static str,
    pub separation: f32,
    pub reason: String,
}

/// Everything a validation run measured.
pub struct Report {
    pub json: serde_json::Value,
    pub table: String,
    pub files: Vec<PathBuf>,
    pub runs: Vec<RunResult>,
    pub skipped: Vec<Skipped>,
}

/// The scene's geometry read back from its triangles and light, checked to be a sphere
/// above a disk (paper figure 9), with how far the tessellation is from the analytic
/// surfaces.
#[derive(Debug, Clone, Serialize)]
pub struct SceneCheck {
    pub disk_radius: f64,
    pub sphere_radius: f64,
    pub height: f64,
    pub mu: f64,
    pub beta: f64,
    /// Largest distance of a sphere vertex from the analytic sphere.
    pub sphere_vertex_error: f64,
    /// Largest distance of a sphere triangle's centroid inside the analytic sphere (the
    /// facets' sagitta).
    pub sphere_facet_depth: f64,
    /// Distance from the rim circle of radius R in to the nearest point of the disk
    /// polygon's boundary (the rim's sagitta).
    pub disk_rim_depth: f64,
}

fn scene_err(scene: &Scene, m: String) -> Error {
    Error::scene(
        &scene.source,
        format!("not the sphere-disk validation scene: {m}"),
    )
}

/// Read the sphere-disk geometry off `scene`: triangles above y = 1 are the sphere, the rest
/// the disk (which must lie in y = 0); one directional light pointing down; one grey albedo.
pub fn check_scene(scene: &Scene) -> Result<SceneCheck> {
    let pos = &scene.positions;
    if pos.is_empty() {
        return Err(scene_err(scene, "no triangles".into()));
    }
    let (mut sphere, mut disk): (Vec<usize>, Vec<usize>) = (Vec::new(), Vec::new());
    for t in 0..pos.len() / 3 {
        let cy = (pos[3 * t].y + pos[3 * t + 1].y + pos[3 * t + 2].y) / 3.0;
        if cy > 1.0 {
            sphere.push(t)
        } else {
            disk.push(t)
        }
    }
    if sphere.is_empty() || disk.is_empty() {
        return Err(scene_err(
            scene,
            "needs triangles above y = 1 (sphere) and at y = 0 (disk)".into(),
        ));
    }
    let (mut lo, mut hi) = (glam::DVec3::splat(f64::MAX), glam::DVec3::splat(f64::MIN));
    for &t in &sphere {
        for k in 0..3 {
            let p = pos[3 * t + k].as_dvec3();
            lo = lo.min(p);
            hi = hi.max(p);
        }
    }
    let c = (lo + hi) * 0.5;
    let r = (hi.y - lo.y) * 0.5;
    let (mut vertex_err, mut facet_depth) = (0.0f64, 0.0f64);
    for &t in &sphere {
        let mut cen = glam::DVec3::ZERO;
        for k in 0..3 {
            let p = pos[3 * t + k].as_dvec3();
            vertex_err = vertex_err.max(((p - c).length() - r).abs());
            cen += p / 3.0;
        }
        facet_depth = facet_depth.max(r - (cen - c).length());
    }
    let mut big_r = 0.0f64;
    for &t in &disk {
        for k in 0..3 {
            let p = pos[3 * t + k].as_dvec3();
            if p.y.abs() > 1e-5 {
                return Err(scene_err(
                    scene,
                    format!("disk vertex at y = {} (must be 0)", p.y),
                ));
            }
            big_r = big_r.max(p.x.hypot(p.z));
        }
    }
    // The rim's edges: the inradius of the boundary polygon, from the longest rim edge.
    let mut rim_depth = 0.0f64;
    for &t in &disk {
        for k in 0..3 {
            let a = pos[3 * t + k].as_dvec3();
            let b = pos[3 * t + (k + 1) % 3].as_dvec3();
            let ra = a.x.hypot(a.z);
            let rb = b.x.hypot(b.z);
            if (ra - big_r).abs() < 1e-4 && (rb - big_r).abs() < 1e-4 {
                let m = (a + b) * 0.5;
                rim_depth = rim_depth.max(big_r - m.x.hypot(m.z));
            }
        }
    }
    if vertex_err > 1e-3 * r || c.x.abs() > 1e-3 * r || c.z.abs() > 1e-3 * r {
        return Err(scene_err(
            scene,
            format!(
                "the upper mesh is not a sphere on the y axis (centre {c}, radius {r}, vertex error {vertex_err})"
            ),
        ));
    }
    let dirs: Vec<_> = scene
        .lights
        .iter()
        .filter(|l| l.kind == LightKind::Directional)
        .collect();
    if dirs.len() != 1 || scene.lights.len() != 1 {
        return Err(scene_err(
            scene,
            format!(
                "needs exactly one light, directional; found {}",
                scene.lights.len()
            ),
        ));
    }
    let light = dirs[0];
    if light.direction.dot(Vec3::NEG_Y) < 1.0 - 1e-5 {
        return Err(scene_err(
            scene,
            format!(
                "the light must point straight down (-y), not {}",
                light.direction
            ),
        ));
    }
    let mu = (light.intensity * light.color.x) as f64;
    let albedos: Vec<Vec3> = scene
        .materials
        .iter()
        .map(|m| m.base_color.truncate())
        .collect();
    let beta = albedos.first().map_or(0.0, |a| a.x as f64);
    if albedos
        .iter()
        .any(|a| (a.x as f64 - beta).abs() > 1e-6 || a.y != a.x || a.z != a.x)
        || scene
            .materials
            .iter()
            .any(|m| m.base_color_texture.is_some() || m.emissive != Vec3::ZERO)
        || light.color.y != light.color.x
        || light.color.z != light.color.x
    {
        return Err(scene_err(
            scene,
            "needs one grey, untextured, non-emissive albedo and a white light".into(),
        ));
    }
    Ok(SceneCheck {
        disk_radius: big_r,
        sphere_radius: r,
        height: c.y,
        mu,
        beta,
        sphere_vertex_error: vertex_err,
        sphere_facet_depth: facet_depth,
        disk_rim_depth: rim_depth,
    })
}

impl SceneCheck {
    pub fn geometry(&self) -> SphereDisk {
        SphereDisk {
            disk_radius: self.disk_radius,
            sphere_radius: self.sphere_radius,
            height: self.height,
            mu: self.mu,
            beta: self.beta,
        }
    }
}

/// The reference on the probe grid.
#[derive(Debug, Clone, Serialize)]
pub struct ReferenceCurves {
    pub zeta_deg: Vec<f64>,
    #[serde(rename = "B")]
    pub b: Vec<f64>,
    #[serde(rename = "B_direct")]
    pub b_direct: Vec<f64>,
    #[serde(rename = "B_indirect")]
    pub b_indirect: Vec<f64>,
    pub u: Vec<f64>,
    #[serde(rename = "D")]
    pub d: Vec<f64>,
    #[serde(rename = "D_direct")]
    pub d_direct: Vec<f64>,
    #[serde(rename = "D_indirect")]
    pub d_indirect: Vec<f64>,
}

impl ReferenceCurves {
    fn new(re: &Reference, grid: &ProbeGrid) -> ReferenceCurves {
        let g = re.scene();
        let zr: Vec<f64> = grid.zeta_deg.iter().map(|z| z.to_radians()).collect();
        ReferenceCurves {
            zeta_deg: grid.zeta_deg.clone(),
            b: zr.iter().map(|&z| re.b_at(z)).collect(),
            b_direct: zr.iter().map(|&z| g.b_direct(z)).collect(),
            b_indirect: zr.iter().map(|&z| re.b_indirect_at(z)).collect(),
            u: grid.u.clone(),
            d: grid.u.iter().map(|&u| re.d_at(u)).collect(),
            d_direct: grid.u.iter().map(|&u| g.d_direct(u)).collect(),
            d_indirect: grid.u.iter().map(|&u| re.d_indirect_at(u)).collect(),
        }
    }
}

/// Average over each row of the grid's probes, leaving gaps out (NaN for a row that is all
/// gaps), and the first probe of each row (the meridian / ray).
fn rows(
    values: &[f64],
    pv: &ProbeValues,
    first: usize,
    rows: usize,
    per_row: usize,
) -> (Vec<f64>, Vec<f64>, Vec<u32>) {
    let (mut line, mut avg, mut gaps) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..rows {
        let (mut s, mut k, mut g) = (0.0, 0usize, 0u32);
        for j in 0..per_row {
            let q = first + i * per_row + j;
            if pv.is_gap(q) {
                g += 1;
            } else {
                s += values[q];
                k += 1;
            }
        }
        let q0 = first + i * per_row;
        line.push(if pv.is_gap(q0) { f64::NAN } else { values[q0] });
        avg.push(if k > 0 { s / k as f64 } else { f64::NAN });
        gaps.push(g);
    }
    (line, avg, gaps)
}

fn curves(grid: &ProbeGrid, pv: &ProbeValues) -> Curves {
    let (ns, ks) = (grid.zeta_deg.len(), grid.parallel_azimuths as usize);
    let (nd, kd) = (grid.u.len(), grid.circle_azimuths as usize);
    let s0 = grid.sphere_count();
    let (meridian_b, average_b, gaps_per_parallel) = rows(&pv.b, pv, 0, ns, ks);
    let (_, average_b_direct, _) = rows(&pv.b_direct, pv, 0, ns, ks);
    let (ray_d, average_d, gaps_per_circle) = rows(&pv.b, pv, s0, nd, kd);
    let (_, average_d_direct, _) = rows(&pv.b_direct, pv, s0, nd, kd);
    Curves {
        meridian_b,
        average_b,
        average_b_direct,
        ray_d,
        average_d,
        average_d_direct,
        gaps_per_parallel,
        gaps_per_circle,
    }
}

/// (rmse, max error, where, uncovered) of `x` against `re` over the rows `keep` allows.
fn errors(
    x: &[f64],
    re: &[f64],
    at: &[f64],
    keep: impl Fn(usize) -> bool,
) -> (f64, f64, f64, usize) {
    let (mut s, mut k, mut mx, mut where_, mut un) = (0.0, 0usize, 0.0f64, f64::NAN, 0usize);
    for i in 0..x.len() {
        if !keep(i) {
            continue;
        }
        if !x[i].is_finite() {
            un += 1;
            continue;
        }
        let e = (x[i] - re[i]).abs();
        s += e * e;
        k += 1;
        if e >= mx {
            mx = e;
            where_ = at[i];
        }
    }
    let rmse = if k > 0 {
        (s / k as f64).sqrt()
    } else {
        f64::NAN
    };
    (rmse, if k > 0 { mx } else { f64::NAN }, where_, un)
}

fn metrics(
    b: &[f64],
    d: &[f64],
    re: &ReferenceCurves,
    sphere_radius: f64,
    separation: f64,
) -> Metrics {
    let peak_b = re.b.iter().fold(0.0f64, |m, v| m.max(*v));
    let peak_d = re.d.iter().fold(0.0f64, |m, v| m.max(*v));
    let (rs, ms, ws, us) = errors(b, &re.b, &re.zeta_deg, |_| true);
    let (rd, md, wd, ud) = errors(d, &re.d, &re.u, |_| true);
    let band = 2.0 * separation;
    let (ro, mo, _, _) = errors(d, &re.d, &re.u, |i| (re.u[i] - sphere_radius).abs() >= band);
    Metrics {
        rmse_sphere: rs,
        rmse_disk: rd,
        max_err_sphere: ms,
        max_err_disk: md,
        rel_rmse_sphere: rs / peak_b,
        rel_rmse_disk: rd / peak_d,
        rel_max_err_sphere: ms / peak_b,
        rel_max_err_disk: md / peak_d,
        max_err_sphere_at_zeta_deg: ws,
        max_err_disk_at_u: wd,
        rmse_disk_off_edge: ro,
        max_err_disk_off_edge: mo,
        rel_rmse_disk_off_edge: ro / peak_d,
        uncovered_rows: us + ud,
    }
}

fn out_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Output {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Collects the files written.
struct Writer {
    dir: PathBuf,
    files: Vec<PathBuf>,
}

impl Writer {
    fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    fn text(&mut self, name: &str, text: &str) -> Result<()> {
        let p = self.path(name);
        crate::output::write_atomic(&p, text.as_bytes())?;
        self.files.push(p);
        Ok(())
    }

    /// A CSV with a header and columns of equal length (NaN written as empty).
    fn csv(&mut self, name: &str, header: &[&str], cols: &[&[f64]]) -> Result<()> {
        let mut s = header.join(",");
        s.push('\n');
        let n = cols.iter().map(|c| c.len()).max().unwrap_or(0);
        for i in 0..n {
            let row: Vec<String> = cols
                .iter()
                .map(|c| match c.get(i) {
                    Some(v) if v.is_finite() => format!("{v:.9}"),
                    _ => String::new(),
                })
                .collect();
            s.push_str(&row.join(","));
            s.push('\n');
        }
        self.text(name, &s)
    }

    fn figure(&mut self, stem: &str, fig: &Figure) -> Result<()> {
        let (png, svg) = (
            self.path(&format!("{stem}.png")),
            self.path(&format!("{stem}.svg")),
        );
        plot::write(fig, &png, &svg)?;
        self.files.push(png);
        self.files.push(svg);
        Ok(())
    }

    fn image(&mut self, name: &str, img: &Image, exposure: f32) -> Result<()> {
        let p = self.path(name);
        crate::output::write_png(
            &p,
            img.width,
            img.height,
            &img.radiance,
            exposure,
            &img.gap_fraction,
        )?;
        self.files.push(p);
        Ok(())
    }

    fn rgb(&mut self, name: &str, w: u32, h: u32, rgb: Vec<u8>) -> Result<()> {
        let p = self.path(name);
        crate::output::write_rgb8_png(&p, w, h, rgb)?;
        self.files.push(p);
        Ok(())
    }
}

fn pts(x: &[f64], y: &[f64]) -> Vec<(f64, f64)> {
    x.iter().copied().zip(y.iter().copied()).collect()
}

fn reference_figure(re: &ReferenceCurves) -> Figure {
    Figure {
        panels: vec![
            Panel {
                title: "reference: sphere B(zeta)".into(),
                x_label: "latitude zeta (degrees)".into(),
                y_label: "radiosity".into(),
                series: vec![
                    Series::new("B", pts(&re.zeta_deg, &re.b), plot::BLACK, Style::Solid),
                    Series::new(
                        "B* (direct)",
                        pts(&re.zeta_deg, &re.b_direct),
                        plot::BLUE,
                        Style::Dashed,
                    ),
                    Series::new(
                        "B+ (indirect)",
                        pts(&re.zeta_deg, &re.b_indirect),
                        plot::RED,
                        Style::Solid,
                    ),
                ],
                log_log: false,
                x_range: Some((-90.0, 90.0)),
            },
            Panel {
                title: "reference: disk D(u)".into(),
                x_label: "radius u".into(),
                y_label: "radiosity".into(),
                series: vec![
                    Series::new("D", pts(&re.u, &re.d), plot::BLACK, Style::Solid),
                    Series::new(
                        "D* (direct)",
                        pts(&re.u, &re.d_direct),
                        plot::BLUE,
                        Style::Dashed,
                    ),
                    Series::new(
                        "D+ (indirect)",
                        pts(&re.u, &re.d_indirect),
                        plot::RED,
                        Style::Solid,
                    ),
                ],
                log_log: false,
                x_range: None,
            },
        ],
        width: 1100,
        height: 420,
    }
}

fn run_figure(r: &RunResult, re: &ReferenceCurves) -> Figure {
    let c = &r.curves;
    let title = |s: &str| {
        format!(
            "{} {} (n = {}): {s}",
            basis_symbol_of(r.basis),
            r.estimator,
            r.n_centroids
        )
    };
    Figure {
        panels: vec![
            Panel {
                title: title("sphere"),
                x_label: "latitude zeta (degrees)".into(),
                y_label: "radiosity B".into(),
                series: vec![
                    Series::new(
                        "reference",
                        pts(&re.zeta_deg, &re.b),
                        plot::GREY,
                        Style::Dashed,
                    ),
                    Series::new(
                        "--direct basis: meridian theta = 0",
                        pts(&re.zeta_deg, &c.meridian_b),
                        plot::RED,
                        Style::Solid,
                    ),
                    Series::new(
                        "--direct basis: parallel average",
                        pts(&re.zeta_deg, &c.average_b),
                        plot::BLACK,
                        Style::Solid,
                    ),
                    Series::new(
                        "--direct pixel: parallel average",
                        pts(&re.zeta_deg, &r.direct_pixel.curves.average_b),
                        plot::BLUE,
                        Style::Solid,
                    ),
                ],
                log_log: false,
                x_range: Some((-90.0, 90.0)),
            },
            Panel {
                title: title("disk"),
                x_label: "radius u".into(),
                y_label: "radiosity D".into(),
                series: vec![
                    Series::new("reference", pts(&re.u, &re.d), plot::GREY, Style::Dashed),
                    Series::new(
                        "--direct basis: ray phi = 0",
                        pts(&re.u, &c.ray_d),
                        plot::RED,
                        Style::Solid,
                    ),
                    Series::new(
                        "--direct basis: circle average",
                        pts(&re.u, &c.average_d),
                        plot::BLACK,
                        Style::Solid,
                    ),
                    Series::new(
                        "--direct pixel: circle average",
                        pts(&re.u, &r.direct_pixel.curves.average_d),
                        plot::BLUE,
                        Style::Solid,
                    ),
                ],
                log_log: false,
                x_range: None,
            },
        ],
        width: 1100,
        height: 420,
    }
}

fn basis_symbol_of(name: &str) -> &'static str {
    BASES
        .iter()
        .find(|b| basis_name(**b) == name)
        .map_or("?", |b| basis_symbol(*b))
}

fn basis_color(name: &str) -> (u8, u8, u8) {
    match name {
        "lehtinen" => plot::BLUE,
        "gaussian" => plot::GREEN,
        _ => plot::ORANGE,
    }
}

/// Relative RMSE against n of every basis and estimator, in the basis mode (`pixel` false)
/// or the pixel mode.
fn convergence_figure(runs: &[RunResult], pixel: bool) -> Figure {
    let metric = |r: &RunResult| {
        if pixel {
            r.direct_pixel.average
        } else {
            r.average
        }
    };
    let mode = if pixel {
        "--direct pixel"
    } else {
        "--direct basis"
    };
    let mut sphere = Vec::new();
    let mut disk = Vec::new();
    for b in BASES {
        for e in ESTIMATORS {
            let mut rs: Vec<&RunResult> = runs
                .iter()
                .filter(|r| r.basis == basis_name(b) && r.estimator == e.name())
                .collect();
            if rs.len() < 2 {
                continue;
            }
            rs.sort_by_key(|r| r.n_centroids);
            let style = match e {
                Estimator::PairwiseIntegral => Style::Markers,
                Estimator::PairwiseRadius => Style::Dashed,
                Estimator::Gather => Style::Solid,
            };
            let label = format!("{} {}", basis_symbol(b), e.name());
            let c = basis_color(basis_name(b));
            let n: Vec<f64> = rs.iter().map(|r| r.n_centroids as f64).collect();
            let es: Vec<f64> = rs.iter().map(|r| metric(r).rel_rmse_sphere).collect();
            let ed: Vec<f64> = rs.iter().map(|r| metric(r).rel_rmse_disk).collect();
            sphere.push(Series::new(&label, pts(&n, &es), c, style));
            disk.push(Series::new(&label, pts(&n, &ed), c, style));
        }
    }
    Figure {
        panels: vec![
            Panel {
                title: format!("{mode}: sphere, RMSE / peak vs n"),
                x_label: "centroids n".into(),
                y_label: "relative RMSE (parallel averages)".into(),
                series: sphere,
                log_log: true,
                x_range: None,
            },
            Panel {
                title: format!("{mode}: disk, RMSE / peak vs n"),
                x_label: "centroids n".into(),
                y_label: "relative RMSE (circle averages)".into(),
                series: disk,
                log_log: true,
                x_range: None,
            },
        ],
        width: 1200,
        height: 520,
    }
}

/// One basis's parallel / circle averages at every density (pairwise-integral) over the
/// reference: the convergence the paper claims (section VIII-B), curve by curve, in the basis
/// mode (`pixel` false) or the pixel mode.
fn convergence_curves_figure(
    b: Basis,
    runs: &[RunResult],
    re: &ReferenceCurves,
    pixel: bool,
) -> Figure {
    let mode = if pixel {
        "--direct pixel"
    } else {
        "--direct basis"
    };
    let mut rs: Vec<&RunResult> = runs
        .iter()
        .filter(|r| r.basis == basis_name(b) && r.estimator == Estimator::PairwiseIntegral.name())
        .collect();
    rs.sort_by_key(|r| r.n_centroids);
    let colors = [
        plot::ORANGE,
        plot::GREEN,
        plot::BLUE,
        plot::PURPLE,
        plot::RED,
        plot::BLACK,
    ];
    let mut sphere = vec![Series::new(
        "reference",
        pts(&re.zeta_deg, &re.b),
        plot::GREY,
        Style::Dashed,
    )];
    let mut disk = vec![Series::new(
        "reference",
        pts(&re.u, &re.d),
        plot::GREY,
        Style::Dashed,
    )];
    for (i, r) in rs.iter().enumerate() {
        let c = colors[i % colors.len()];
        let label = format!("n = {} (separation {})", r.n_centroids, r.separation);
        let curves = if pixel {
            &r.direct_pixel.curves
        } else {
            &r.curves
        };
        sphere.push(Series::new(
            &label,
            pts(&re.zeta_deg, &curves.average_b),
            c,
            Style::Solid,
        ));
        disk.push(Series::new(
            &label,
            pts(&re.u, &curves.average_d),
            c,
            Style::Solid,
        ));
    }
    Figure {
        panels: vec![
            Panel {
                title: format!(
                    "{} pairwise-integral, {mode}: sphere, parallel averages",
                    basis_symbol(b)
                ),
                x_label: "latitude zeta (degrees)".into(),
                y_label: "radiosity B".into(),
                series: sphere,
                log_log: false,
                x_range: Some((-90.0, 90.0)),
            },
            Panel {
                title: format!(
                    "{} pairwise-integral, {mode}: disk, circle averages",
                    basis_symbol(b)
                ),
                x_label: "radius u".into(),
                y_label: "radiosity D".into(),
                series: disk,
                log_log: false,
                x_range: None,
            },
        ],
        width: 1100,
        height: 420,
    }
}

/// The longitude (degrees, 0..360) and latitude of a sphere point about the centre `c`.
fn sphere_coords(p: Vec3, c: Vec3) -> (f64, f64) {
    let d = (p - c).normalize_or_zero();
    let zeta = (d.y as f64).clamp(-1.0, 1.0).asin().to_degrees();
    let theta = (d.z as f64)
        .atan2(d.x as f64)
        .to_degrees()
        .rem_euclid(360.0);
    (theta, zeta)
}

fn centroids_figure(sites: &[Site], g: &SphereDisk) -> Figure {
    let c = Vec3::new(0.0, g.height as f32, 0.0);
    let (mut disk, mut sphere) = (Vec::new(), Vec::new());
    for s in sites {
        let p = Vec3::from_array(s.position);
        if p.y > 1.0 {
            sphere.push(sphere_coords(p, c));
        } else {
            disk.push((p.x as f64, p.z as f64));
        }
    }
    let mut ds = Series::new("", disk, plot::BLACK, Style::Points);
    ds.width = 2;
    let mut ss = Series::new("", sphere, plot::RED, Style::Points);
    ss.width = 3;
    Figure {
        panels: vec![
            Panel {
                title: format!("disk centroids, top view (x, z): {}", ds.points.len()),
                x_label: "x".into(),
                y_label: "z".into(),
                series: vec![ds],
                log_log: false,
                x_range: Some((-g.disk_radius, g.disk_radius)),
            },
            Panel {
                title: format!(
                    "sphere centroids (longitude, latitude): {}",
                    ss.points.len()
                ),
                x_label: "longitude theta (degrees)".into(),
                y_label: "latitude zeta (degrees)".into(),
                series: vec![ss],
                log_log: false,
                x_range: Some((0.0, 360.0)),
            },
        ],
        width: 1100,
        height: 520,
    }
}

/// The camera of the scene (its first), else one that frames it.
fn camera(scene: &Scene) -> Pinhole {
    match scene.cameras.first() {
        Some(c) => Pinhole::from_camera(c),
        None => {
            let (lo, hi) = scene.bounds();
            Pinhole::framing(lo, hi, 0.8)
        }
    }
}

fn solve_options(o: &ValidateOptions, basis: Basis, e: Estimator, separation: f32) -> SolveOptions {
    let (transfer, weights) = e.transfer();
    SolveOptions {
        sampling: Sampling::MinSeparation(separation),
        transfer: Some(transfer),
        rays: o.rays,
        gather_lists: crate::solve::transfer::GatherLists::Full,
        neighbors: NEIGHBORS,
        // The seed paper's radii (method.md M3): every other centroid counts.
        radius_neighbors: crate::solve::radii::NeighborSet::All,
        // The paper's nominal radii (method.md M3): the experiment is its basis.
        gap_probes: 0,
        radius_occlusion: 0.0,
        // The seed paper's basis (method.md M4): no groups.
        basis_groups: crate::solve::bases::BasisGroups::None,
        basis,
        weights,
        kernel: o.kernel,
        tolerance: o.tolerance,
        max_iterations: 1000,
        iteration: crate::solve::jacobi::Iteration::Jacobi,
        seed: o.seed,
        width: o.width,
        height: o.height,
        spp: o.spp,
        direct: DirectMode::Basis,
        nee: 0,
    }
}

/// Everything the runs share.
struct Ctx<'a> {
    gpu: &'a Gpu,
    o: &'a ValidateOptions,
    scene: Scene,
    check: SceneCheck,
    solver: Solver,
    evaluator: ProbeEvaluator,
    views: Views,
    reference: ReferenceCurves,
    /// The reference itself, for its values at the centroids (src/validate/floors.rs).
    re: Reference,
    probes: Option<Probes>,
    /// The reference at the probes (made with the probes).
    targets: Option<floors::ProbeTargets>,
    /// The probes as the render's primary hits (made with the probes).
    pixel_hits: Option<PrimaryHits>,
    /// The scene's camera: the render wants one, and uses none with kept primary hits.
    cam: Pinhole,
}

impl Ctx<'_> {
    /// Solve, place the probes on first use, evaluate, measure.
    fn run(
        &mut self,
        basis: Basis,
        e: Estimator,
        separation: f32,
    ) -> Result<(RunResult, SolvedScene)> {
        let opts = solve_options(self.o, basis, e, separation);
        let t = Instant::now();
        let mut solved = self.solver.solve(self.gpu, &self.scene, &opts, &|_| {})?;
        let solve_ms = t.elapsed().as_secs_f64() * 1e3;
        if self.probes.is_none() {
            let p = probe::place(
                self.gpu,
                self.views.caster(),
                &solved.bvh,
                &solved.scene,
                &self.check.geometry(),
                &self.o.grid,
            )?;
            self.pixel_hits = Some(p.primary_hits(self.gpu)?);
            self.targets = Some(floors::ProbeTargets::new(
                &self.re,
                &self.check.geometry(),
                &p,
            ));
            self.probes = Some(p);
        }
        let probes = self
            .probes
            .as_ref()
            .ok_or_else(|| Error::Gpu("probes were not placed".into()))?;
        let pv = self.evaluator.evaluate(self.gpu, &solved, &probes.sites)?;
        let direct_pixel = self.pixel_mode(&mut solved, &opts, &pv, probes)?;
        let c = curves(&self.o.grid, &pv);
        // The shadow-edge band is the same for every density (twice the table's separation),
        // so the convergence study compares like with like.
        let (r, s) = (self.check.sphere_radius, self.o.separation as f64);
        let average = metrics(&c.average_b, &c.average_d, &self.reference, r, s);
        let meridian = metrics(&c.meridian_b, &c.ray_d, &self.reference, r, s);
        let covered: Vec<f64> = (0..pv.phi_sum.len())
            .filter(|&k| !pv.is_gap(k))
            .map(|k| pv.phi_sum[k])
            .collect();
        let sc = probes.grid.sphere_count();
        let sites = probe::download_sites(self.gpu, &solved.sites)?;
        let floors = self.floors(&solved, &sites, probes, &pv)?;
        let result = RunResult {
            basis: basis_name(basis),
            estimator: e.name(),
            separation,
            n_centroids: solved.stats.centroids,
            iterations: solved.stats.iterations,
            relative_change: solved.stats.relative_change,
            solve_ms,
            average,
            meridian,
            gaps_sphere: (0..sc).filter(|&k| pv.is_gap(k)).count(),
            gaps_disk: (sc..pv.counts.len()).filter(|&k| pv.is_gap(k)).count(),
            truncated: pv.truncated(),
            phi_sum_min: covered.iter().copied().fold(f64::INFINITY, f64::min),
            phi_sum_max: covered.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            channel_spread: pv.channel_spread,
            radii: radius_stats(self.gpu, &solved, &sites)?,
            curves: c,
            direct_pixel,
            floors,
        };
        log::info!(
            "{} {} separation {separation}: n = {}, {} iterations, RMSE/peak sphere {:.4} disk {:.4}, \
             --direct pixel {:.4} {:.4} ({:.0} ms)",
            basis_symbol(basis),
            e.name(),
            result.n_centroids,
            result.iterations,
            result.average.rel_rmse_sphere,
            result.average.rel_rmse_disk,
            result.direct_pixel.average.rel_rmse_sphere,
            result.direct_pixel.average.rel_rmse_disk,
            solve_ms
        );
        let px = &result.direct_pixel;
        if px.gaps_sphere + px.gaps_disk != result.gaps_sphere + result.gaps_disk {
            log::warn!(
                "{} {}: the render finds {} gaps at the probes, the basis evaluation {}",
                basis_symbol(basis),
                e.name(),
                px.gaps_sphere + px.gaps_disk,
                result.gaps_sphere + result.gaps_disk
            );
        }
        if result.gaps_sphere + result.gaps_disk > 0 {
            log::warn!(
                "{} {}: {} sphere and {} disk probes are coverage gaps (left out of the averages)",
                basis_symbol(basis),
                e.name(),
                result.gaps_sphere,
                result.gaps_disk
            );
        }
        Ok((result, solved))
    }

    /// The run's error floors (src/validate/floors.rs): the interpolant's, the best fit's
    /// and the interpolating coefficients, evaluated at the probes on the GPU as the solve's
    /// lambda is and scored by the same metrics, in both modes.
    fn floors(
        &self,
        solved: &SolvedScene,
        sites: &[Site],
        probes: &Probes,
        pv: &ProbeValues,
    ) -> Result<Floors> {
        let peak = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(*x));
        let geometry = self.check.geometry();
        let inputs = FloorInputs {
            gpu: self.gpu,
            evaluator: &self.evaluator,
            solved,
            sites,
            probes,
            pv,
            reference: &self.re,
            geometry: &geometry,
            peaks: (peak(&self.reference.b), peak(&self.reference.d)),
            solve: &floors::SolveValues::read(self.gpu, solved)?,
            targets: self
                .targets
                .as_ref()
                .ok_or_else(|| Error::Gpu("the probes' reference values were not made".into()))?,
        };
        let phi = floors::matrix(&inputs)?;
        let at_centroids = floors::matrix_at_centroids(&inputs)?;
        let (r, s) = (self.check.sphere_radius, self.o.separation as f64);
        // Coefficients evaluated at the probes as the solve's are, plus (pixel mode) the
        // closed-form direct part there.
        let score = |coefficients: &[f64], part: Part| -> Result<Metrics> {
            let buf = floors::upload_coefficients(self.gpu, "floor coefficients", coefficients)?;
            let mut v = self
                .evaluator
                .evaluate_with(self.gpu, solved, &buf, &probes.sites)?;
            if part == Part::Indirect {
                for (b, q) in v.b.iter_mut().zip(&probes.sites) {
                    *b += floors::direct_at(&geometry, q.position);
                }
            }
            let cv = curves(&self.o.grid, &v);
            Ok(metrics(&cv.average_b, &cv.average_d, &self.reference, r, s))
        };
        let mut check = f64::NAN;
        let mut mode = |part: Part| -> Result<PartFloors> {
            let (c, ch) = floors::coefficients(&inputs, phi.as_ref(), at_centroids.as_ref(), part)?;
            if part == Part::Total {
                check = ch;
            }
            let (best_fit, fit, best_fit_skipped) = match &c.best_fit {
                Ok((x, stats)) => (Some(score(x, part)?), Some(*stats), None),
                Err(why) => (None, None, Some(why.clone())),
            };
            let scored = |x: &Option<(Vec<f64>, FitStats)>| -> Result<Option<Metrics>> {
                x.as_ref().map(|(g, _)| score(g, part)).transpose()
            };
            Ok(PartFloors {
                interpolant: score(&c.interpolant, part)?,
                interpolating: scored(&c.interpolating)?,
                deblended: scored(&c.deblended)?,
                interpolation_fit: c.interpolating.as_ref().map(|x| x.1),
                deblend_fit: c.deblended.as_ref().map(|x| x.1),
                best_fit,
                best_fit_skipped,
                fit,
                probe_rmse: c.probe_rmse,
            })
        };
        let basis = mode(Part::Total)?;
        let pixel = mode(Part::Indirect)?;
        Ok(Floors {
            basis,
            pixel,
            matrix_check: check,
        })
    }

    /// `solved` as the render's `--direct pixel` mode shows it at the probes (method.md M7):
    /// the render itself ([`Solver::render_with`], the product's code) with the probes as
    /// its kept primary hits, so the material and the direct light come from
    /// wgsl/hit_sites.wgsl and wgsl/emission.wgsl at each probe (one shadow ray per light)
    /// and the indirect part from the basis in wgsl/render_basis.wgsl. Three renders: the
    /// image (B), the same with lambda = epsilon, which makes every element's indirect
    /// irradiance h_k = (lambda_k - epsilon_k) / rho_k exactly 0 and so leaves the pixel
    /// mode's direct part E + rho direct irradiance as the shader forms it (no second
    /// formula here), and the basis mode, against wgsl/probe.wgsl's fold `basis`.
    fn pixel_mode(
        &self,
        solved: &mut SolvedScene,
        opts: &SolveOptions,
        basis: &ProbeValues,
        probes: &Probes,
    ) -> Result<PixelResult> {
        let gpu = self.gpu;
        let hits = self
            .pixel_hits
            .as_ref()
            .ok_or_else(|| Error::Gpu("the probes' primary hits were not made".into()))?;
        let mut o = opts.clone();
        (o.width, o.height, o.spp) = (hits.width, hits.height, 1);
        o.direct = DirectMode::Pixel;
        o.nee = PIXEL_NEE;
        let t = Instant::now();
        let (total, _) =
            self.solver
                .render_with(gpu, solved, &self.cam, &o, Some(hits), &|_| {})?;
        let epsilon = solved.rhs.epsilon.clone();
        let lambda = std::mem::replace(&mut solved.lambda, epsilon);
        let direct = self
            .solver
            .render_with(gpu, solved, &self.cam, &o, Some(hits), &|_| {});
        solved.lambda = lambda;
        let (direct, _) = direct?;
        o.direct = DirectMode::Basis;
        let (in_basis, _) =
            self.solver
                .render_with(gpu, solved, &self.cam, &o, Some(hits), &|_| {})?;
        let render_ms = t.elapsed().as_secs_f64() * 1e3;
        let pv = pixel_values(basis, probes, &total, &direct);
        // The render clamps B at 0 (wgsl/render_basis.wgsl); so does the comparison.
        let (rb, _) = probe_radiosity(&in_basis);
        let render_basis_max_diff = (0..rb.len())
            .filter(|&k| !basis.is_gap(k) && !pv.is_gap(k))
            .map(|k| finite_or_inf((rb[k] - basis.b[k].max(0.0)).abs()))
            .fold(0.0f64, f64::max);
        let c = curves(&self.o.grid, &pv);
        let (r, s) = (self.check.sphere_radius, self.o.separation as f64);
        let sc = probes.grid.sphere_count();
        Ok(PixelResult {
            average: metrics(&c.average_b, &c.average_d, &self.reference, r, s),
            meridian: metrics(&c.meridian_b, &c.ray_d, &self.reference, r, s),
            gaps_sphere: (0..sc).filter(|&k| pv.is_gap(k)).count(),
            gaps_disk: (sc..pv.counts.len()).filter(|&k| pv.is_gap(k)).count(),
            direct_check: direct_check(&pv, probes, &self.check.geometry()),
            render_basis_max_diff,
            channel_spread: pv.channel_spread,
            render_ms,
            curves: c,
        })
    }
}

/// Radiosity B = pi L at each probe of a render at the probes (the mean of the channels:
/// the scene is grey), and the largest difference between two channels.
fn probe_radiosity(img: &Image) -> (Vec<f64>, f64) {
    let mut spread = 0.0f64;
    let b = img
        .radiance
        .iter()
        .map(|c| {
            let c = c.map(|x| std::f64::consts::PI * x as f64);
            spread = spread.max(c[0].max(c[1]).max(c[2]) - c[0].min(c[1]).min(c[2]));
            (c[0] + c[1] + c[2]) / 3.0
        })
        .collect();
    (b, spread)
}

/// The pixel-mode renders at the probes as [`ProbeValues`] (`b` the image, `b_direct` its
/// direct part), so the curves and metrics are made as the basis mode's are. A gap is what
/// the render flags as one (no element covers the probe), or a probe off the mesh.
fn pixel_values(
    basis: &ProbeValues,
    probes: &Probes,
    total: &Image,
    direct: &Image,
) -> ProbeValues {
    let (b, channel_spread) = probe_radiosity(total);
    let (b_direct, _) = probe_radiosity(direct);
    let counts = (0..b.len())
        .map(|k| {
            if probes.sites[k].tri == MISS || total.gap_fraction[k] > 0.0 {
                0
            } else {
                basis.counts[k].max(1)
            }
        })
        .collect();
    ProbeValues {
        b,
        b_direct,
        phi_sum: basis.phi_sum.clone(),
        counts,
        capacity: basis.capacity,
        channel_spread,
    }
}

/// A non-finite error counts as infinite (a NaN would never win a max).
fn finite_or_inf(e: f64) -> f64 {
    if e.is_finite() { e } else { f64::INFINITY }
}

/// The pixel mode's direct part at every probe on the mesh (gaps included: the direct
/// part does not use the basis) against B* and D* (method.md M5), the disk without the
/// probes within [`DIRECT_EDGE_BAND`] of the shadow's edge.
fn direct_check(pv: &ProbeValues, probes: &Probes, g: &SphereDisk) -> DirectCheck {
    let grid = &probes.grid;
    let mut c = DirectCheck {
        max_err_sphere_at_zeta_deg: f64::NAN,
        max_err_disk_at_u: f64::NAN,
        edge_band: DIRECT_EDGE_BAND,
        ..Default::default()
    };
    let on_mesh = |k: usize| probes.sites[k].tri != MISS;
    for (i, &z) in grid.zeta_deg.iter().enumerate() {
        let want = g.b_direct(z.to_radians());
        for j in 0..grid.parallel_azimuths as usize {
            let k = grid.sphere_index(i, j);
            let e = finite_or_inf((pv.b_direct[k] - want).abs());
            if on_mesh(k) && e >= c.max_err_sphere {
                (c.max_err_sphere, c.max_err_sphere_at_zeta_deg) = (e, z);
            }
        }
    }
    for (i, &u) in grid.u.iter().enumerate() {
        if (u - g.sphere_radius).abs() <= DIRECT_EDGE_BAND {
            continue;
        }
        let want = g.d_direct(u);
        for j in 0..grid.circle_azimuths as usize {
            let k = grid.disk_index(i, j);
            let e = finite_or_inf((pv.b_direct[k] - want).abs());
            if on_mesh(k) && e >= c.max_err_disk {
                (c.max_err_disk, c.max_err_disk_at_u) = (e, u);
            }
        }
    }
    c
}

fn run_json(r: &RunResult, with_curves: bool) -> serde_json::Value {
    let mut v = json!({
        "basis": r.basis,
        "estimator": r.estimator,
        "separation": r.separation,
        "n_centroids": r.n_centroids,
        "iterations": r.iterations,
        "relative_change": r.relative_change,
        "solve_ms": r.solve_ms,
        "rmse_sphere": r.average.rmse_sphere,
        "rmse_disk": r.average.rmse_disk,
        "max_err_sphere": r.average.max_err_sphere,
        "max_err_disk": r.average.max_err_disk,
        "rel_rmse_sphere": r.average.rel_rmse_sphere,
        "rel_rmse_disk": r.average.rel_rmse_disk,
        "rel_max_err_sphere": r.average.rel_max_err_sphere,
        "rel_max_err_disk": r.average.rel_max_err_disk,
        "average": r.average,
        "meridian": r.meridian,
        "gaps_sphere": r.gaps_sphere,
        "gaps_disk": r.gaps_disk,
        "truncated": r.truncated,
        "phi_sum_min": r.phi_sum_min,
        "phi_sum_max": r.phi_sum_max,
        "channel_spread": r.channel_spread,
        "radii": r.radii,
    });
    let p = &r.direct_pixel;
    let mut px = json!({
        "rel_rmse_sphere": p.average.rel_rmse_sphere,
        "rel_rmse_disk": p.average.rel_rmse_disk,
        "average": p.average,
        "meridian": p.meridian,
        "gaps_sphere": p.gaps_sphere,
        "gaps_disk": p.gaps_disk,
        "direct_check": p.direct_check,
        "render_basis_max_diff": p.render_basis_max_diff,
        "channel_spread": p.channel_spread,
        "render_ms": p.render_ms,
    });
    if with_curves {
        if let Some(m) = px.as_object_mut() {
            m.insert("curves".into(), json!(p.curves));
        }
        if let Some(m) = v.as_object_mut() {
            m.insert("curves".into(), json!(r.curves));
        }
    }
    if let Some(m) = v.as_object_mut() {
        m.insert("direct_pixel".into(), px);
        m.insert("floors".into(), json!(r.floors));
    }
    v
}

fn fmt_e(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.4}")
    } else {
        "-".into()
    }
}

/// The table at the paper's density for one mode: `pixel` false for `--direct basis` (the
/// paper's), true for `--direct pixel` (the render's default).
fn table(o: &ValidateOptions, runs: &[RunResult], check: &SceneCheck, pixel: bool) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Sphere-disk validation (paper section VIII): minimum separation {}, m = {NEIGHBORS}, --direct {}, kernel {:?}; \
         errors of the parallel / circle averages against the reference (beta = {}, mu = {}), absolute and / peak \
         (peak B = {:.4}, peak D = {:.4}); 'off edge' leaves out |u - r| < {} around the shadow edge.\n",
        o.separation,
        if pixel {
            "pixel (the render's default: direct light at each probe, indirect from the basis)"
        } else {
            "basis (the paper's: B = sum_k lambda_k phi_k)"
        },
        o.kernel,
        check.beta,
        check.mu,
        check.beta * check.mu,
        runs.first()
            .map_or(f64::NAN, |r| r.average.rmse_disk / r.average.rel_rmse_disk),
        2.0 * o.separation
    );
    s.push_str("| basis | estimator | n | RMSE sphere | max err sphere | RMSE disk | max err disk | RMSE/peak sphere | max/peak sphere | RMSE/peak disk | max/peak disk | RMSE/peak disk off edge | iterations |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in runs.iter().filter(|r| r.separation == o.separation) {
        let m = if pixel {
            &r.direct_pixel.average
        } else {
            &r.average
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            basis_symbol_of(r.basis),
            r.estimator,
            r.n_centroids,
            fmt_e(m.rmse_sphere),
            fmt_e(m.max_err_sphere),
            fmt_e(m.rmse_disk),
            fmt_e(m.max_err_disk),
            fmt_e(m.rel_rmse_sphere),
            fmt_e(m.rel_max_err_sphere),
            fmt_e(m.rel_rmse_disk),
            fmt_e(m.rel_max_err_disk),
            fmt_e(m.rel_rmse_disk_off_edge),
            r.iterations
        );
    }
    s
}

fn convergence_table(runs: &[RunResult], skipped: &[Skipped]) -> String {
    let mut s = String::from(
        "| basis | estimator | separation | n | RMSE/peak sphere | RMSE/peak disk | RMSE/peak disk off edge | max/peak sphere | max/peak disk \
         | pixel: RMSE/peak sphere | pixel: RMSE/peak disk | pixel: RMSE/peak disk off edge | pixel: max/peak sphere | pixel: max/peak disk |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut rs: Vec<&RunResult> = runs.iter().collect();
    rs.sort_by(|a, b| {
        (a.basis, a.estimator, a.n_centroids).cmp(&(b.basis, b.estimator, b.n_centroids))
    });
    for r in rs {
        let (m, p) = (&r.average, &r.direct_pixel.average);
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            basis_symbol_of(r.basis),
            r.estimator,
            r.separation,
            r.n_centroids,
            fmt_e(m.rel_rmse_sphere),
            fmt_e(m.rel_rmse_disk),
            fmt_e(m.rel_rmse_disk_off_edge),
            fmt_e(m.rel_max_err_sphere),
            fmt_e(m.rel_max_err_disk),
            fmt_e(p.rel_rmse_sphere),
            fmt_e(p.rel_rmse_disk),
            fmt_e(p.rel_rmse_disk_off_edge),
            fmt_e(p.rel_max_err_sphere),
            fmt_e(p.rel_max_err_disk)
        );
    }
    for k in skipped {
        let _ = writeln!(
            s,
            "| {} | {} | {} | skipped: {} | | | | | | | | | | |",
            basis_symbol_of(k.basis),
            k.estimator,
            k.separation,
            k.reason
        );
    }
    s
}

/// Every run's error beside its floors (src/validate/floors.rs) in one mode (`pixel` false:
/// the basis mode), relative RMSE of the parallel / circle averages (sphere / disk) as in
/// the other tables: the solve's, the interpolant's (the reference's values at the
/// centroids), the best fit's, and the interpolating coefficients' (of the reference's
/// values and of the solve's). The per-probe RMSEs are in the JSON (`floors`).
fn floors_table(runs: &[RunResult], pixel: bool) -> String {
    let mut s = String::from(
        "| basis | estimator | separation | n | solve | interpolant | best fit | interpolating | de-blended solve | fit steps |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut rs: Vec<&RunResult> = runs.iter().collect();
    rs.sort_by(|a, b| {
        (a.basis, a.estimator, a.n_centroids).cmp(&(b.basis, b.estimator, b.n_centroids))
    });
    let pair = |m: Option<&Metrics>| {
        m.map_or("-".into(), |m| {
            format!("{} / {}", fmt_e(m.rel_rmse_sphere), fmt_e(m.rel_rmse_disk))
        })
    };
    for r in rs {
        let (f, m) = if pixel {
            (&r.floors.pixel, &r.direct_pixel.average)
        } else {
            (&r.floors.basis, &r.average)
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            basis_symbol_of(r.basis),
            r.estimator,
            r.separation,
            r.n_centroids,
            pair(Some(m)),
            pair(Some(&f.interpolant)),
            pair(f.best_fit.as_ref()),
            pair(f.interpolating.as_ref()),
            pair(f.deblended.as_ref()),
            f.fit.map_or_else(
                || f.best_fit_skipped.clone().unwrap_or_default(),
                |x| x.steps.to_string()
            ),
        );
    }
    s
}

/// RMS difference between the bases' averaged curves at each (separation, estimator), over
/// the peak: the paper's claim that the bases tend to the same values as n grows.
fn basis_spread(runs: &[RunResult], re: &ReferenceCurves) -> Vec<serde_json::Value> {
    let peak_b = re.b.iter().fold(0.0f64, |m, v| m.max(*v));
    let peak_d = re.d.iter().fold(0.0f64, |m, v| m.max(*v));
    let rms = |a: &[f64], b: &[f64]| -> f64 {
        let d: Vec<f64> = a
            .iter()
            .zip(b)
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .map(|(x, y)| (x - y) * (x - y))
            .collect();
        if d.is_empty() {
            f64::NAN
        } else {
            (d.iter().sum::<f64>() / d.len() as f64).sqrt()
        }
    };
    let mut out = Vec::new();
    let mut keys: Vec<(u32, &str)> = runs
        .iter()
        .map(|r| (r.separation.to_bits(), r.estimator))
        .collect();
    keys.sort();
    keys.dedup();
    for (sep, est) in keys {
        let rs: Vec<&RunResult> = runs
            .iter()
            .filter(|r| r.separation.to_bits() == sep && r.estimator == est)
            .collect();
        let mut pairs = Vec::new();
        for i in 0..rs.len() {
            for j in i + 1..rs.len() {
                pairs.push(json!({
                    "bases": [rs[i].basis, rs[j].basis],
                    "rel_rms_sphere": rms(&rs[i].curves.average_b, &rs[j].curves.average_b) / peak_b,
                    "rel_rms_disk": rms(&rs[i].curves.average_d, &rs[j].curves.average_d) / peak_d,
                }));
            }
        }
        if !pairs.is_empty() {
            out.push(json!({
                "separation": f32::from_bits(sep),
                "estimator": est,
                "n_centroids": rs.first().map_or(0, |r| r.n_centroids),
                "pairs": pairs,
            }));
        }
    }
    out
}

/// `a - b` element by element.
fn minus(a: &[f64], b: &[f64]) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x - y).collect()
}

fn as_f64(v: &[u32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

/// The curves of one run as CSV: `<stem>_sphere.csv` and `<stem>_disk.csv`; the basis
/// mode's columns, then the pixel mode's (`pixel_`).
fn run_csv(
    w: &mut Writer,
    stem: &str,
    r: &RunResult,
    refc: &ReferenceCurves,
    g: &ProbeGrid,
) -> Result<()> {
    let c = &r.curves;
    let p = &r.direct_pixel.curves;
    w.csv(
        &format!("{stem}_sphere.csv"),
        &[
            "zeta_deg",
            "reference_B",
            "meridian_B",
            "average_B",
            "average_B_direct",
            "average_B_indirect",
            "gaps",
            "pixel_meridian_B",
            "pixel_average_B",
            "pixel_average_B_direct",
            "pixel_average_B_indirect",
            "pixel_gaps",
        ],
        &[
            &g.zeta_deg,
            &refc.b,
            &c.meridian_b,
            &c.average_b,
            &c.average_b_direct,
            &minus(&c.average_b, &c.average_b_direct),
            &as_f64(&c.gaps_per_parallel),
            &p.meridian_b,
            &p.average_b,
            &p.average_b_direct,
            &minus(&p.average_b, &p.average_b_direct),
            &as_f64(&p.gaps_per_parallel),
        ],
    )?;
    w.csv(
        &format!("{stem}_disk.csv"),
        &[
            "u",
            "reference_D",
            "ray_D",
            "average_D",
            "average_D_direct",
            "average_D_indirect",
            "gaps",
            "pixel_ray_D",
            "pixel_average_D",
            "pixel_average_D_direct",
            "pixel_average_D_indirect",
            "pixel_gaps",
        ],
        &[
            &g.u,
            &refc.d,
            &c.ray_d,
            &c.average_d,
            &c.average_d_direct,
            &minus(&c.average_d, &c.average_d_direct),
            &as_f64(&c.gaps_per_circle),
            &p.ray_d,
            &p.average_d,
            &p.average_d_direct,
            &minus(&p.average_d, &p.average_d_direct),
            &as_f64(&p.gaps_per_circle),
        ],
    )?;
    Ok(())
}

/// Run the whole validation on `gpu` and write its files.
pub fn validate(gpu: &Gpu, o: &ValidateOptions) -> Result<Report> {
    std::fs::create_dir_all(&o.out).map_err(|e| out_err(&o.out, e))?;
    let mut w = Writer {
        dir: o.out.clone(),
        files: Vec::new(),
    };
    let t0 = Instant::now();
    let scene = scene::load(&o.scene, &LoadOptions::default())?;
    let check = check_scene(&scene)?;
    let geom = check.geometry();
    if (geom.disk_radius - SphereDisk::PAPER.disk_radius).abs() > 1e-3
        || (geom.sphere_radius - SphereDisk::PAPER.sphere_radius).abs() > 1e-3
        || (geom.height - SphereDisk::PAPER.height).abs() > 1e-3
        || (geom.mu - SphereDisk::PAPER.mu).abs() > 1e-6
        || (geom.beta - SphereDisk::PAPER.beta).abs() > 1e-6
    {
        log::warn!(
            "{}: the scene differs from the paper's (R 40, r 5, h 20, mu 0.9, beta 0.9): {geom:?}",
            o.scene.display()
        );
    }
    // paper section VIII-A, method.md M8: FINE changes by < 1e-4 when doubled (reference.rs).
    let t = Instant::now();
    let re = reference::solve(&geom, o.reference_kernel(), Resolution::FINE);
    let ref_ms = t.elapsed().as_secs_f64() * 1e3;
    let refc = ReferenceCurves::new(&re, &o.grid);
    w.csv(
        "reference_sphere.csv",
        &["zeta_deg", "B", "B_direct", "B_indirect"],
        &[&refc.zeta_deg, &refc.b, &refc.b_direct, &refc.b_indirect],
    )?;
    w.csv(
        "reference_disk.csv",
        &["u", "D", "D_direct", "D_indirect"],
        &[&refc.u, &refc.d, &refc.d_direct, &refc.d_indirect],
    )?;
    w.figure("reference", &reference_figure(&refc))?;

    let cam = camera(&scene);
    let mut ctx = Ctx {
        gpu,
        o,
        scene,
        check: check.clone(),
        solver: Solver::new(gpu)?,
        evaluator: ProbeEvaluator::new(gpu)?,
        views: Views::new(gpu)?,
        reference: refc.clone(),
        re: re.clone(),
        probes: None,
        targets: None,
        pixel_hits: None,
        cam,
    };
    let mut runs: Vec<RunResult> = Vec::new();
    let mut skipped: Vec<Skipped> = Vec::new();
    let mut exposure: Option<f32> = None;
    let mut images = serde_json::Map::new();
    // The paper's density: every basis with every estimator (of those asked for).
    for &basis in &o.bases {
        for &e in &o.estimators {
            let (r, mut solved) = ctx.run(basis, e, o.separation)?;
            let stem = format!("{}_{}", r.basis, r.estimator);
            run_csv(&mut w, &stem, &r, &refc, &o.grid)?;
            w.figure(&stem, &run_figure(&r, &refc))?;
            if e == Estimator::PairwiseIntegral {
                // Figure 8: the solution with each basis (and the direct component in phi_L).
                let opts = solve_options(o, basis, e, o.separation);
                let (img, _) = ctx.solver.render(gpu, &solved, &cam, &opts, &|_| {})?;
                let ex =
                    *exposure.get_or_insert_with(|| crate::output::auto_exposure(&img.radiance));
                let name = format!("solution_{}.png", r.basis);
                w.image(&name, &img, ex)?;
                images.insert(name, json!({"basis": r.basis, "estimator": r.estimator, "gap_pixels": img.gap_pixels}));
                if basis == Basis::Lehtinen {
                    debug_views(&mut ctx, &mut w, &mut solved, &cam, &opts, ex, &mut images)?;
                }
            }
            runs.push(r);
        }
    }
    // Convergence study (paper section VIII-B's "further tests": the bases' limit as n grows).
    let n_paper = runs.first().map_or(0, |r| r.n_centroids).max(1) as f64;
    for &sep in &o.separations {
        if sep == o.separation {
            continue;
        }
        // Dart throwing fills the surface at a fixed density: n scales as 1 / separation^2.
        let n_est = n_paper * (o.separation as f64 / sep as f64).powi(2);
        for &basis in &o.bases {
            for &e in o
                .convergence_estimators
                .iter()
                .filter(|e| o.estimators.contains(e))
            {
                let cap = match (basis, e) {
                    (_, Estimator::PairwiseIntegral | Estimator::PairwiseRadius) => {
                        Some((o.pairwise_max_n, "pairwise: n^2 rays and matrix entries"))
                    }
                    (Basis::Shepard, Estimator::Gather) => Some((
                        o.shepard_gather_max_n,
                        "phi_S gather: dense rows, n^2 entries",
                    )),
                    _ => None,
                };
                if let Some((cap, why)) = cap
                    && n_est > cap as f64
                {
                    skipped.push(Skipped {
                        basis: basis_name(basis),
                        estimator: e.name(),
                        separation: sep,
                        reason: format!("n about {n_est:.0} > {cap} ({why})"),
                    });
                    continue;
                }
                let (r, _solved) = ctx.run(basis, e, sep)?;
                run_csv(
                    &mut w,
                    &format!("{}_{}_sep{sep}", r.basis, r.estimator),
                    &r,
                    &refc,
                    &o.grid,
                )?;
                runs.push(r);
            }
        }
    }
    let mut conv = String::from(
        "basis,estimator,separation,n,rmse_sphere,rmse_disk,max_err_sphere,max_err_disk,rel_rmse_sphere,rel_rmse_disk,rel_max_err_sphere,rel_max_err_disk,rel_rmse_disk_off_edge,meridian_rel_rmse_sphere,meridian_rel_rmse_disk,iterations,solve_ms,\
         pixel_rmse_sphere,pixel_rmse_disk,pixel_max_err_sphere,pixel_max_err_disk,pixel_rel_rmse_sphere,pixel_rel_rmse_disk,\
         pixel_rel_max_err_sphere,pixel_rel_max_err_disk,pixel_rel_rmse_disk_off_edge,pixel_meridian_rel_rmse_sphere,\
         pixel_meridian_rel_rmse_disk,pixel_direct_max_err_sphere,pixel_direct_max_err_disk\n",
    );
    for r in &runs {
        let (m, l) = (&r.average, &r.meridian);
        let (pm, pl, pd) = (
            &r.direct_pixel.average,
            &r.direct_pixel.meridian,
            &r.direct_pixel.direct_check,
        );
        let _ = writeln!(
            conv,
            "{},{},{},{},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{},{:.1},\
             {:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9}",
            r.basis,
            r.estimator,
            r.separation,
            r.n_centroids,
            m.rmse_sphere,
            m.rmse_disk,
            m.max_err_sphere,
            m.max_err_disk,
            m.rel_rmse_sphere,
            m.rel_rmse_disk,
            m.rel_max_err_sphere,
            m.rel_max_err_disk,
            m.rel_rmse_disk_off_edge,
            l.rel_rmse_sphere,
            l.rel_rmse_disk,
            r.iterations,
            r.solve_ms,
            pm.rmse_sphere,
            pm.rmse_disk,
            pm.max_err_sphere,
            pm.max_err_disk,
            pm.rel_rmse_sphere,
            pm.rel_rmse_disk,
            pm.rel_max_err_sphere,
            pm.rel_max_err_disk,
            pm.rel_rmse_disk_off_edge,
            pl.rel_rmse_sphere,
            pl.rel_rmse_disk,
            pd.max_err_sphere,
            pd.max_err_disk
        );
    }
    w.text("convergence.csv", &conv)?;
    w.figure("convergence", &convergence_figure(&runs, false))?;
    w.figure("convergence_pixel", &convergence_figure(&runs, true))?;
    for &b in &o.bases {
        w.figure(
            &format!("{}_convergence_curves", basis_name(b)),
            &convergence_curves_figure(b, &runs, &refc, false),
        )?;
        w.figure(
            &format!("{}_convergence_curves_pixel", basis_name(b)),
            &convergence_curves_figure(b, &runs, &refc, true),
        )?;
    }

    let table = format!(
        "{}\n{}",
        table(o, &runs, &check, false),
        table(o, &runs, &check, true)
    );
    let conv_table = convergence_table(&runs, &skipped);
    let floors_table = format!(
        "--direct basis:\n\n{}\n--direct pixel:\n\n{}",
        floors_table(&runs, false),
        floors_table(&runs, true)
    );
    let probes = ctx.probes.as_ref();
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# gpurad validate\n\n`{}`\n\nadapter: {}\n",
        o.command, gpu.info.name
    );
    md.push_str(&table);
    md.push_str("\n## Convergence\n\n");
    md.push_str(&conv_table);
    md.push_str("\n## Where the error is\n\n");
    md.push_str(&floors_table);
    w.text("table.md", &md)?;

    let mut bases = serde_json::Map::new();
    for &b in &o.bases {
        let name = basis_name(b);
        let mut ests = serde_json::Map::new();
        for r in runs
            .iter()
            .filter(|r| r.basis == name && r.separation == o.separation)
        {
            ests.insert(r.estimator.into(), run_json(r, true));
        }
        // The basis's headline numbers: the solve's default estimator at the paper's density.
        let mut head = runs
            .iter()
            .find(|r| {
                r.basis == name
                    && r.separation == o.separation
                    && r.estimator == Estimator::PairwiseIntegral.name()
            })
            .map_or(json!({}), |r| run_json(r, true));
        if let Some(m) = head.as_object_mut() {
            m.insert("symbol".into(), json!(basis_symbol(b)));
            m.insert("estimators".into(), serde_json::Value::Object(ests));
        }
        bases.insert(name.into(), head);
    }
    let convergence: Vec<serde_json::Value> = runs.iter().map(|r| run_json(r, false)).collect();
    let elapsed = t0.elapsed().as_secs_f64();
    let json_path = w.path("validation.json");
    let mut files: Vec<String> = w
        .files
        .iter()
        .map(|p| {
            p.file_name()
                .map_or(String::new(), |f| f.to_string_lossy().into_owned())
        })
        .collect();
    files.push("validation.json".into());
    let doc = json!({
        "command": o.command,
        "adapter": gpu.info.name,
        "quick": o.quick,
        "scene": o.scene.display().to_string(),
        "scene_check": check,
        "kernel": o.kernel,
        "separation": o.separation,
        "neighbors": NEIGHBORS,
        "direct": "basis",
        "direct_modes": {
            "basis": "the keys without a prefix: B = sum_k lambda_k phi_k at each probe (the paper's; wgsl/probe.wgsl)",
            "pixel": "each run's key direct_pixel: the render's default --direct pixel at each probe, direct light there (one shadow ray) plus rho sum_k h_k phi_k (wgsl/render_basis.wgsl)",
        },
        "gather_rays": o.rays,
        "seed": o.seed,
        "tolerance": o.tolerance,
        "reference": {
            "resolution": format!("{:?}", re.resolution()),
            "iterations": re.iterations(),
            "residual": re.residual(),
            "solve_ms": ref_ms,
            "zeta_deg": refc.zeta_deg,
            "B": refc.b,
            "B_direct": refc.b_direct,
            "B_indirect": refc.b_indirect,
            "u": refc.u,
            "D": refc.d,
            "D_direct": refc.d_direct,
            "D_indirect": refc.d_indirect,
        },
        "probes": probes.map(|p| json!({
            "latitudes": p.grid.zeta_deg.len(),
            "parallel_azimuths": p.grid.parallel_azimuths,
            "radii": p.grid.u.len(),
            "circle_azimuths": p.grid.circle_azimuths,
            "u_max": p.grid.u.last(),
            "max_offset_sphere": p.max_offset_sphere,
            "max_offset_disk": p.max_offset_disk,
            "max_normal_angle_deg": p.max_normal_angle_deg,
            "off_mesh": p.off_mesh,
            "retried_edge_rays": p.retried,
        })),
        "bases": bases,
        "convergence": convergence,
        "basis_spread": basis_spread(&runs, &refc),
        "skipped": skipped,
        "images": images,
        "files": files,
        "elapsed_s": elapsed,
    });
    let text = serde_json::to_string_pretty(&doc).map_err(|e| out_err(&json_path, e))?;
    w.text("validation.json", &text)?;
    if let Some(p) = &o.json {
        crate::output::write_atomic(p, text.as_bytes())?;
        w.files.push(p.clone());
    }
    Ok(Report {
        json: doc,
        table: format!(
            "{table}\nConvergence:\n\n{conv_table}\nWhere the error is:\n\n{floors_table}"
        ),
        files: w.files,
        runs,
        skipped,
    })
}

/// The direct image (figure 8, top) and the debug views of figures 3, 5 and 7, from the
/// phi_L solve at the paper's density.
fn debug_views(
    ctx: &mut Ctx<'_>,
    w: &mut Writer,
    solved: &mut SolvedScene,
    cam: &Pinhole,
    opts: &SolveOptions,
    exposure: f32,
    images: &mut serde_json::Map<String, serde_json::Value>,
) -> Result<()> {
    let gpu = ctx.gpu;
    let direct = views::render_with(
        &ctx.solver,
        gpu,
        solved,
        solved.rhs.epsilon.clone(),
        cam,
        opts,
    )?;
    w.image("direct.png", &direct, exposure)?;
    images.insert(
        "direct.png".into(),
        json!({"basis": "lehtinen", "what": "epsilon in the basis (paper figure 8, top)"}),
    );
    let sites = probe::download_sites(gpu, &solved.sites)?;
    let geom = ctx.check.geometry();
    w.figure("debug_centroids", &centroids_figure(&sites, &geom))?;
    let (vw, vh) = (opts.width, opts.height);
    // Figure 3 (bottom) / figure 9 (right): the centroids over the direct image, red where
    // the camera sees them, blue where hidden (the paper samples hidden surfaces too).
    let mut rgb = srgb8(&direct.radiance, exposure);
    let seen = ctx.views.seen(gpu, solved, &sites, cam)?;
    views::draw_centroids(&mut rgb, vw, vh, cam, &sites, &seen, true);
    w.rgb("debug_centroids_view.png", vw, vh, rgb)?;
    // Figure 5: distances from a disk site in front of the sphere, normal +y, in units of
    // the sphere's radius: Euclidean left, site distance right.
    let q = (Vec3::new(0.0, 0.0, 15.0), Vec3::Y);
    let d = ctx.views.distances(gpu, solved, cam, vw, vh, q)?;
    let r = geom.sphere_radius as f32;
    let w2 = 2 * vw;
    let mut rgb = vec![0u8; w2 as usize * vh as usize * 3];
    for (half, values) in [&d.euclidean, &d.site].into_iter().enumerate() {
        let mut part = views::distance_rgb(values, r);
        if let Some(p) = cam.project(vw, vh, q.0) {
            views::mark_x(&mut part, vw, vh, p, views::MARK);
        }
        for (row, line) in part.chunks(vw as usize * 3).enumerate() {
            let at = (row * w2 as usize + half * vw as usize) * 3;
            rgb[at..at + line.len()].copy_from_slice(line);
        }
    }
    w.rgb("debug_site_distance.png", w2, vh, rgb)?;
    images.insert("debug_site_distance.png".into(), json!({"site": q.0.to_array(), "normal": q.1.to_array(), "what": "1/(1 + d/r) in false colour: Euclidean (left), site distance (right)"}));
    // Figure 7: the sphere element facing down towards the camera side lights the disk.
    let want = Vec3::new(0.0, -0.5, 0.866);
    let k = sites
        .iter()
        .enumerate()
        .filter(|(_, s)| s.position[1] > 1.0)
        .max_by(|a, b| {
            Vec3::from_array(a.1.normal)
                .dot(want)
                .total_cmp(&Vec3::from_array(b.1.normal).dot(want))
        })
        .map(|(k, _)| k)
        .ok_or_else(|| Error::Gpu("no centroid on the sphere".into()))?;
    // Column k of R from the pairwise estimator with the paper's radius weights on the
    // solve's elements.
    let e = Elements {
        sites: &solved.sites,
        radii: &solved.radii,
        basis: solved.basis,
        support_grid: &solved.support_grid,
        neighbors: solved.neighbors,
        max_radius: solved.diagonal,
    };
    let weights = ElementIntegrals::new(gpu)?.radius_weights(gpu, &e)?;
    let g = PairwiseTransfer::new(gpu)?.build(
        gpu,
        &solved.bvh,
        &solved.scene,
        &solved.sites,
        &weights,
    )?;
    let coef = ctx.views.single_bounce(
        gpu,
        solved,
        Transfer::Dense(&g),
        &solved.rhs.row_scale,
        ctx.o.kernel,
        k,
    )?;
    let img = views::render_with(&ctx.solver, gpu, solved, coef, cam, opts)?;
    let mut rgb = srgb8(&img.radiance, crate::output::auto_exposure(&img.radiance));
    let pk = Vec3::from_array(sites[k].position);
    if let Some(p) = cam.project(vw, vh, pk) {
        views::mark_x(&mut rgb, vw, vh, p, views::MARK);
    }
    w.rgb("debug_single_bounce.png", vw, vh, rgb)?;
    images.insert("debug_single_bounce.png".into(), json!({"element": k, "position": pk.to_array(), "what": "column k of R (pairwise, radius weights) in the basis (paper figure 7)"}));
    Ok(())
}

/// Linear radiance times `exposure` to 8-bit sRGB, a plain clamp (the debug views only).
fn srgb8(radiance: &[[f32; 3]], exposure: f32) -> Vec<u8> {
    radiance
        .iter()
        .flat_map(|c| c.map(|x| crate::output::encode_srgb8(x * exposure)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(b: Vec<f64>, counts: Vec<u32>) -> ProbeValues {
        let n = b.len();
        ProbeValues {
            b_direct: b.iter().map(|x| x * 0.5).collect(),
            b,
            phi_sum: vec![1.0; n],
            counts,
            capacity: 8,
            channel_spread: 0.0,
        }
    }

    #[test]
    fn gaps_are_left_out_of_averages_not_counted_as_zero() {
        // Two rows of three probes; row 0 has a gap at its first probe (the meridian), row 1
        // is all gaps.
        let pv = values(vec![9.0, 1.0, 3.0, 5.0, 5.0, 5.0], vec![0, 4, 4, 0, 0, 0]);
        let (line, avg, gaps) = rows(&pv.b, &pv, 0, 2, 3);
        assert!(line[0].is_nan() && line[1].is_nan());
        assert_eq!(avg[0], 2.0);
        assert!(avg[1].is_nan());
        assert_eq!(gaps, vec![1, 3]);
        // An uncovered row is reported, not scored.
        let (rmse, max, at, un) = errors(&avg, &[2.5, 0.0], &[-10.0, 10.0], |_| true);
        assert_eq!((rmse, max, at, un), (0.5, 0.5, -10.0, 1));
    }

    #[test]
    fn metrics_are_relative_to_the_reference_peak_and_skip_the_shadow_band() {
        let re = ReferenceCurves {
            zeta_deg: vec![-90.0, 0.0, 90.0],
            b: vec![0.5, 0.2, 0.8],
            b_direct: vec![0.0; 3],
            b_indirect: vec![0.0; 3],
            u: vec![0.0, 5.0, 20.0],
            d: vec![0.1, 0.8, 0.8],
            d_direct: vec![0.0; 3],
            d_indirect: vec![0.0; 3],
        };
        let m = metrics(&[0.5, 0.2, 0.4], &[0.1, 0.4, 0.8], &re, 5.0, 3.0);
        assert!((m.max_err_sphere - 0.4).abs() < 1e-12);
        assert_eq!(m.max_err_sphere_at_zeta_deg, 90.0);
        assert!((m.rel_max_err_sphere - 0.5).abs() < 1e-12);
        assert!((m.rmse_sphere - (0.16f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((m.max_err_disk - 0.4).abs() < 1e-12);
        assert_eq!(m.max_err_disk_at_u, 5.0);
        // |u - r| < 6 leaves out u = 0 and u = 5: only u = 20 is scored off the edge.
        assert_eq!(m.rmse_disk_off_edge, 0.0);
        assert_eq!(m.uncovered_rows, 0);
    }

    #[test]
    fn pixel_direct_check_scores_each_probe_and_skips_off_mesh_and_the_edge() {
        let g = SphereDisk::PAPER;
        // Latitudes -90, 0, 90; radii 0, 5 (the shadow's edge), 10; two azimuths each.
        let grid = ProbeGrid::uniform(2, 2, 2, 10.0, 2);
        let n = grid.sphere_count() + grid.disk_count();
        let mut probes = Probes {
            grid: grid.clone(),
            sites: vec![bytemuck::Zeroable::zeroed(); n],
            materials: vec![0; n],
            max_offset_sphere: 0.0,
            max_offset_disk: 0.0,
            max_normal_angle_deg: 0.0,
            off_mesh: 0,
            retried: 0,
        };
        let mut direct = vec![0.0; n];
        for (i, z) in grid.zeta_deg.iter().enumerate() {
            for j in 0..2 {
                direct[grid.sphere_index(i, j)] = g.b_direct(z.to_radians());
            }
        }
        for (i, &u) in grid.u.iter().enumerate() {
            for j in 0..2 {
                direct[grid.disk_index(i, j)] = g.d_direct(u);
            }
        }
        // Wrong at the edge u = r (left out) and at a probe off the mesh (left out).
        direct[grid.disk_index(1, 0)] = 0.0;
        direct[grid.sphere_index(2, 1)] = 7.0;
        probes.sites[grid.sphere_index(2, 1)].tri = MISS;
        // One real error on the equator.
        direct[grid.sphere_index(1, 0)] = 0.25;
        let mut pv = values(vec![0.0; n], vec![1; n]);
        pv.b_direct = direct;
        let c = direct_check(&pv, &probes, &g);
        assert_eq!(
            (c.max_err_sphere, c.max_err_sphere_at_zeta_deg),
            (0.25, 0.0)
        );
        assert_eq!(c.max_err_disk, 0.0);
        // A NaN is an error, not a pass.
        pv.b_direct[grid.disk_index(2, 1)] = f64::NAN;
        assert_eq!(direct_check(&pv, &probes, &g).max_err_disk, f64::INFINITY);
    }

    fn scene_file(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenes")
            .join(name)
    }

    #[test]
    fn the_scene_file_is_the_papers_sphere_and_disk() {
        let s = scene::load(&scene_file("sphere_disk.gltf"), &LoadOptions::default()).unwrap();
        let c = check_scene(&s).unwrap();
        let p = SphereDisk::PAPER;
        assert!((c.sphere_radius - p.sphere_radius).abs() < 1e-5, "{c:?}");
        assert!((c.height - p.height).abs() < 1e-5, "{c:?}");
        assert!((c.disk_radius - p.disk_radius).abs() < 1e-4, "{c:?}");
        assert!(
            (c.mu - p.mu).abs() < 1e-6 && (c.beta - p.beta).abs() < 1e-6,
            "{c:?}"
        );
        // Vertices on the sphere; facets at most r (1 - cos(pi/96) cos(pi/48))-ish inside:
        // 5 mm on a radius of 5; the disk's 128-gon rim 40 (1 - cos(pi/128)) = 12 mm inside.
        assert!(c.sphere_vertex_error < 1e-5, "{c:?}");
        assert!(
            c.sphere_facet_depth > 1e-3 && c.sphere_facet_depth < 6e-3,
            "{c:?}"
        );
        let rim = 40.0 * (1.0 - (std::f64::consts::PI / 128.0).cos());
        assert!((c.disk_rim_depth - rim).abs() < 1e-4, "{c:?}");
        let cornell =
            scene::load(&scene_file("cornell_box.gltf"), &LoadOptions::default()).unwrap();
        let e = check_scene(&cornell).unwrap_err().to_string();
        assert!(e.contains("not the sphere-disk validation scene"), "{e}");
    }

    #[test]
    fn probe_grid_follows_the_references_coordinates() {
        let g = SphereDisk::PAPER;
        let grid = ProbeGrid::uniform(4, 8, 4, 40.0, 6);
        let pts = grid.analytic(&g);
        assert_eq!(pts.len(), 5 * 8 + 5 * 6);
        for i in 0..5 {
            // The meridian theta = 0 lies in the half plane z = 0, x >= 0.
            let (p, n) = pts[grid.sphere_index(i, 0)];
            assert!(p.z.abs() < 1e-12 && p.x >= -1e-12, "{p}");
            let zeta = grid.zeta_deg[i].to_radians();
            assert!((n.y - zeta.sin()).abs() < 1e-12);
            for j in 0..8 {
                let (p, n) = pts[grid.sphere_index(i, j)];
                let c = glam::DVec3::new(0.0, g.height, 0.0);
                assert!(((p - c).length() - g.sphere_radius).abs() < 1e-12);
                assert!((n - (p - c) / g.sphere_radius).length() < 1e-12);
            }
            let (q, n) = pts[grid.disk_index(i, 0)];
            assert_eq!((q.y, q.z, n), (0.0, 0.0, glam::DVec3::Y));
            assert!((q.x - grid.u[i]).abs() < 1e-12);
        }
    }
}
