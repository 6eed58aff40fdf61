//! How much of a run's error is the basis's and how much the solve's (`gpurad validate`,
//! VALIDATION.md "Where the error is"). The solve's basis-mode radiosity is
//! B(p) = sum_k lambda_k phi_k(p) with lambda from the Jacobi iteration; other sets of
//! coefficients over the same elements, evaluated the same way at the same probes, say
//! what a solve could do with them:
//!
//! - **the interpolant**: lambda_k = c_k B_ref(x_k), the reference's radiosity at each
//!   centroid x_k (c_k the row scale that turns a value into a coefficient, 1 but for
//!   phi_G). A collocation solve (method.md M5: the equation is enforced at the centroids)
//!   with an exact transfer would hold these values at its centroids, so this is the error
//!   of the method itself at that density, with no transfer or iteration error in it. The
//!   paper's bases do not interpolate (phi_L and phi_G blend the neighbours' values at a
//!   centroid; only phi_S is 1 there), so this error is not 0 even at the centroids.
//! - **the best fit**: the coefficients that minimise the squared error at the probes
//!   against the reference, each surface's probes weighted by 1 / (its peak^2 x its probe
//!   count), so the sum is the two surfaces' squared relative per-probe RMSEs
//!   (least squares by CGLS from the solve's lambda: the fit's residual is never above the
//!   solve's). No coefficients over these elements come closer to the reference at the
//!   probes: the representation's floor. (The table's metric averages each parallel and
//!   circle first, so its floor is this fit's score, not a strict bound.)
//! - **interpolating coefficients**: the coefficients g whose reconstruction passes through
//!   given values at the centroids, sum_j g_j phi_j(x_i) = v_i (Phi_c g = v, Phi_c the basis
//!   at the centroids; least squares by the same CGLS from g = v), for v the reference's
//!   values (what an interpolating solve with an exact transfer would give) and for v the
//!   solve's own lambda (the solve's values "de-blended": what a pass after the Jacobi could
//!   make of them; iterating the residual correction of a quasi-interpolant converges to the
//!   interpolant, Fasshauer and Zhang, "Iterated approximate moving least squares", 2007).
//!   Not a bound: interpolation follows smooth light more closely than blending but rings at
//!   a jump (the disk's shadow edge in the basis mode).
//!
//! Host code on purpose: this is the check, not the product's solve (the GPU evaluates
//! the basis, src/solve/probe.rs; the fit is a least-squares problem on its matrix).

use super::probe::{ProbeEvaluator, Probes};
use super::reference::{Reference, SphereDisk};
use crate::Result;
use crate::gpu::Gpu;
use crate::solve::centroids::Site;
use crate::solve::pipeline::SolvedScene;
use crate::solve::probe::{BasisMatrix, ProbeValues};
use serde::Serialize;

/// The fit stops when the gradient of its objective has fallen by this factor.
const FIT_TOLERANCE: f64 = 1e-6;
/// And after at most this many CGLS steps.
const FIT_MAX_STEPS: usize = 3000;
/// The basis matrix is read back only up to this many entries (8 bytes each; phi_S lists
/// every element at every probe: 24,624 probes x n).
pub const MAX_MATRIX_ENTRIES: u64 = 16_000_000;

/// Which part of the radiosity a floor is of: all of it (the basis mode, where the basis
/// holds B), or the part after the first scattering (the pixel mode, where the basis
/// holds only the indirect light and the direct part is evaluated at each point).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    Total,
    Indirect,
}

/// Where a surface point is in the reference's coordinates: `Ok(zeta)` (radians) on the
/// sphere, by its direction from the sphere's centre; `Err(u)` on the disk (y below 1), by
/// its radius.
fn coordinates(g: &SphereDisk, p: [f32; 3]) -> Result<f64, f64> {
    let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
    if y > 1.0 {
        let d = glam::DVec3::new(x, y - g.height, z);
        Ok((d.y / d.length()).clamp(-1.0, 1.0).asin())
    } else {
        Err(x.hypot(z))
    }
}

/// The reference's radiosity (or its indirect part) at a surface point.
pub fn reference_at(re: &Reference, g: &SphereDisk, p: [f32; 3], part: Part) -> f64 {
    match (coordinates(g, p), part) {
        (Ok(zeta), Part::Total) => re.b_at(zeta),
        (Ok(zeta), Part::Indirect) => re.b_indirect_at(zeta),
        (Err(u), Part::Total) => re.d_at(u),
        (Err(u), Part::Indirect) => re.d_indirect_at(u),
    }
}

/// The reference at every probe, in both parts: the same for every run (the probes are
/// placed once), so made once per validation rather than once per run and mode.
pub struct ProbeTargets {
    pub total: Vec<f64>,
    pub indirect: Vec<f64>,
}

impl ProbeTargets {
    pub fn new(re: &Reference, g: &SphereDisk, probes: &Probes) -> ProbeTargets {
        let at = |part| {
            probes
                .sites
                .iter()
                .map(|s| reference_at(re, g, s.position, part))
                .collect()
        };
        ProbeTargets {
            total: at(Part::Total),
            indirect: at(Part::Indirect),
        }
    }

    pub fn of(&self, part: Part) -> &[f64] {
        match part {
            Part::Total => &self.total,
            Part::Indirect => &self.indirect,
        }
    }
}

/// The closed-form once-scattered light at a surface point (B* on the sphere, D* on the
/// disk: the pixel mode's direct part, checked against the render in every run).
pub fn direct_at(g: &SphereDisk, p: [f32; 3]) -> f64 {
    match coordinates(g, p) {
        Ok(zeta) => g.b_direct(zeta),
        Err(u) => g.d_direct(u),
    }
}

/// Each probe's weight in the fit: 1 / (peak^2 x count) of its surface (the first
/// `sphere_count` probes are the sphere's), 0 for a probe no element covers.
pub fn probe_weights(
    pv: &ProbeValues,
    sphere_count: usize,
    peak_sphere: f64,
    peak_disk: f64,
) -> Vec<f64> {
    let covered = |r: std::ops::Range<usize>| r.filter(|&k| !pv.is_gap(k)).count().max(1) as f64;
    let (ns, nd) = (
        covered(0..sphere_count),
        covered(sphere_count..pv.counts.len()),
    );
    (0..pv.counts.len())
        .map(|k| {
            if pv.is_gap(k) {
                0.0
            } else if k < sphere_count {
                1.0 / (peak_sphere * peak_sphere * ns)
            } else {
                1.0 / (peak_disk * peak_disk * nd)
            }
        })
        .collect()
}

/// What CGLS reached.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct FitStats {
    pub steps: usize,
    /// The objective's gradient norm at the end over its norm at the start.
    pub gradient_reduction: f64,
    /// The weighted residual norm at the start (the solve's lambda) and at the end.
    pub residual_start: f64,
    pub residual_end: f64,
}

/// Minimise `sum_q w_q ((Phi x)_q - target_q)^2` by conjugate gradients on the normal
/// equations (CGLS, Hestenes-Stiefel) with the columns scaled to unit weighted norm (a
/// diagonal preconditioner: the elements' supports differ in size and probe count), from
/// `x`. The residual norm falls at every step, so the result is never worse than the
/// start. Stops when the gradient has fallen by `tolerance`, when 100 steps together took
/// less than 1e-6 of the residual off, or after `max_steps`. Elements that cover no probe
/// keep their start value.
pub fn least_squares(
    a: &BasisMatrix,
    weights: &[f64],
    target: &[f64],
    x: &mut [f64],
    tolerance: f64,
    max_steps: usize,
) -> FitStats {
    let sw: Vec<f64> = weights.iter().map(|w| w.max(0.0).sqrt()).collect();
    let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
    // Column scale c_j = 1 / |W^(1/2) Phi e_j| (0 for an empty column); x = c y.
    let mut col = vec![0.0f64; a.columns];
    for (q, w) in weights.iter().enumerate().take(a.rows()) {
        for e in a.offsets[q]..a.offsets[q + 1] {
            col[a.elements[e] as usize] += w.max(0.0) * (a.phi[e] as f64).powi(2);
        }
    }
    let c: Vec<f64> = col
        .iter()
        .map(|&d| if d > 0.0 { 1.0 / d.sqrt() } else { 0.0 })
        .collect();
    // B = W^(1/2) Phi C and its transpose.
    let times =
        |u: &[f64], v: &[f64]| -> Vec<f64> { u.iter().zip(v).map(|(a, b)| a * b).collect() };
    let apply = |y: &[f64]| times(&a.apply(&times(y, &c)), &sw);
    let apply_t = |r: &[f64]| times(&a.apply_transposed(&times(r, &sw)), &c);
    let ax = a.apply(x);
    let mut r: Vec<f64> = (0..target.len())
        .map(|q| sw[q] * (target[q] - ax[q]))
        .collect();
    let residual_start = norm(&r);
    let mut s = apply_t(&r);
    let mut p = s.clone();
    let mut gamma: f64 = s.iter().map(|v| v * v).sum();
    let gamma0 = gamma;
    let (mut steps, mut checkpoint) = (0, residual_start);
    while steps < max_steps && gamma > 0.0 && gamma > tolerance * tolerance * gamma0 {
        let q = apply(&p);
        let qq: f64 = q.iter().map(|v| v * v).sum();
        if qq <= 0.0 {
            break;
        }
        let alpha = gamma / qq;
        for ((xi, pi), ci) in x.iter_mut().zip(&p).zip(&c) {
            *xi += alpha * pi * ci;
        }
        for (ri, qi) in r.iter_mut().zip(&q) {
            *ri -= alpha * qi;
        }
        s = apply_t(&r);
        let next: f64 = s.iter().map(|v| v * v).sum();
        let beta = next / gamma;
        for (pi, si) in p.iter_mut().zip(&s) {
            *pi = si + beta * *pi;
        }
        gamma = next;
        steps += 1;
        if steps % 100 == 0 {
            let now = norm(&r);
            if checkpoint - now < 1e-6 * now {
                break;
            }
            checkpoint = now;
        }
    }
    FitStats {
        steps,
        gradient_reduction: if gamma0 > 0.0 {
            (gamma / gamma0).sqrt()
        } else {
            0.0
        },
        residual_start,
        residual_end: norm(&r),
    }
}

/// Per-probe RMSE of `values` against `target` on each surface, relative to its peak
/// (covered probes only): (sphere, disk).
pub fn probe_rel_rmse(
    values: &[f64],
    target: &[f64],
    pv: &ProbeValues,
    sphere_count: usize,
    (peak_sphere, peak_disk): (f64, f64),
) -> (f64, f64) {
    let rms = |r: std::ops::Range<usize>, peak: f64| {
        let (mut s, mut k) = (0.0, 0usize);
        for q in r.filter(|&q| !pv.is_gap(q)) {
            s += (values[q] - target[q]).powi(2);
            k += 1;
        }
        (s / k.max(1) as f64).sqrt() / peak
    };
    (
        rms(0..sphere_count, peak_sphere),
        rms(sphere_count..values.len(), peak_disk),
    )
}

/// Coefficients for every element from one value each (grey: the same in r, g and b).
pub fn upload_coefficients(gpu: &Gpu, label: &str, values: &[f64]) -> Result<wgpu::Buffer> {
    let c: Vec<[f32; 4]> = values
        .iter()
        .map(|&v| [v as f32, v as f32, v as f32, 0.0])
        .collect();
    gpu.storage_init(label, &c)
}

/// The inputs of one run's floors.
pub struct FloorInputs<'a> {
    pub gpu: &'a Gpu,
    pub evaluator: &'a ProbeEvaluator,
    pub solved: &'a SolvedScene,
    pub sites: &'a [Site],
    pub probes: &'a Probes,
    /// The solve's own evaluation at the probes.
    pub pv: &'a ProbeValues,
    pub reference: &'a Reference,
    pub geometry: &'a SphereDisk,
    /// The reference's peaks on the sphere and the disk (the metrics' scale).
    pub peaks: (f64, f64),
    /// The solve's coefficients, read back once ([`SolveValues::read`]).
    pub solve: &'a SolveValues,
    /// The reference at the probes ([`ProbeTargets::new`]).
    pub targets: &'a ProbeTargets,
}

/// The solve's coefficients on the host, one grey value per element: lambda for the
/// total, lambda - epsilon (the light scattered more than once) for the indirect part, and
/// the row scale c_k that turns a value into a coefficient.
pub struct SolveValues {
    pub total: Vec<f64>,
    pub indirect: Vec<f64>,
    pub row_scale: Vec<f32>,
}

impl SolveValues {
    pub fn read(gpu: &Gpu, solved: &SolvedScene) -> Result<SolveValues> {
        let n = solved.sites.count as usize;
        let grey = |c: &[f32; 4]| (c[0] as f64 + c[1] as f64 + c[2] as f64) / 3.0;
        let lambda: Vec<[f32; 4]> = gpu.read(&solved.lambda, n)?;
        let eps: Vec<[f32; 4]> = gpu.read(&solved.rhs.epsilon, n)?;
        Ok(SolveValues {
            total: lambda.iter().map(grey).collect(),
            indirect: lambda
                .iter()
                .zip(&eps)
                .map(|(l, e)| grey(l) - grey(e))
                .collect(),
            row_scale: gpu.read(&solved.rhs.row_scale, n)?,
        })
    }

    pub fn of(&self, part: Part) -> &[f64] {
        match part {
            Part::Total => &self.total,
            Part::Indirect => &self.indirect,
        }
    }
}

/// The basis matrix at the probes, or why it is not read back (too many entries).
pub fn matrix(i: &FloorInputs) -> Result<std::result::Result<BasisMatrix, String>> {
    let entries: u64 =
        i.pv.counts
            .iter()
            .map(|&c| c.min(i.pv.capacity) as u64)
            .sum();
    if entries > MAX_MATRIX_ENTRIES {
        return Ok(Err(format!(
            "the basis matrix at the probes has {entries} entries (more than {MAX_MATRIX_ENTRIES})"
        )));
    }
    Ok(Ok(i.evaluator.matrix(i.gpu, i.solved, &i.probes.sites)?))
}

/// The basis at the centroids themselves (Phi_c), or None where it would have more than
/// [`MAX_MATRIX_ENTRIES`] entries (phi_S: n^2).
pub fn matrix_at_centroids(i: &FloorInputs) -> Result<Option<BasisMatrix>> {
    let n = i.sites.len() as u64;
    if n * i.pv.capacity as u64 > MAX_MATRIX_ENTRIES {
        return Ok(None);
    }
    Ok(Some(i.evaluator.matrix(i.gpu, i.solved, i.sites)?))
}

/// A run's coefficient sets for one part: the interpolant's, the interpolating ones, and
/// the best fit's with its statistics, or why it was not made.
pub struct FloorCoefficients {
    pub interpolant: Vec<f64>,
    /// Interpolating the reference's values and the solve's at the centroids (None without
    /// the basis matrix at the centroids).
    pub interpolating: Option<(Vec<f64>, FitStats)>,
    pub deblended: Option<(Vec<f64>, FitStats)>,
    pub best_fit: std::result::Result<(Vec<f64>, FitStats), String>,
    /// Per-probe relative RMSEs of the solve, the interpolant and the fit (the solve's and
    /// the fit's NaN without the matrix).
    pub probe_rmse: ProbeRmse,
}

/// Per-probe relative RMSEs (sphere, disk) of the three coefficient sets.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct ProbeRmse {
    pub solve: (f64, f64),
    pub interpolant: (f64, f64),
    /// NaN where the fit was not made.
    pub best_fit: (f64, f64),
}

/// The coefficient sets of a run for `part` (see the module comment), the fit on `phi`
/// (the basis matrix at the probes) where it was read back. Returns also the largest
/// difference between the host's `Phi lambda` and the GPU's fold of the solve's lambda at
/// a covered probe (a check of the read-back matrix; NaN without it).
pub fn coefficients(
    i: &FloorInputs,
    phi: std::result::Result<&BasisMatrix, &String>,
    at_centroids: Option<&BasisMatrix>,
    part: Part,
) -> Result<(FloorCoefficients, f64)> {
    let n = i.sites.len();
    let row_scale = &i.solve.row_scale;
    let interpolant: Vec<f64> = i
        .sites
        .iter()
        .zip(row_scale)
        .map(|(s, &c)| c as f64 * reference_at(i.reference, i.geometry, s.position, part))
        .collect();
    let target = i.targets.of(part);
    let sc = i.probes.grid.sphere_count();
    let nan = (f64::NAN, f64::NAN);
    let solve = i.solve.of(part);
    // Values -> coefficients that interpolate them (the values divided by c_k first: v_k
    // here are coefficients of the quasi-interpolant, c_k times a value).
    let interpolate = |v: &[f64]| {
        at_centroids.map(|pc| {
            let values: Vec<f64> = v
                .iter()
                .zip(row_scale)
                .map(|(x, &c)| if c != 0.0 { x / c as f64 } else { 0.0 })
                .collect();
            let mut g = v.to_vec();
            let stats = least_squares(
                pc,
                &vec![1.0; n],
                &values,
                &mut g,
                FIT_TOLERANCE,
                FIT_MAX_STEPS,
            );
            (g, stats)
        })
    };
    let interpolating = interpolate(&interpolant);
    let deblended = interpolate(solve);
    let phi = match phi {
        Ok(phi) => phi,
        Err(why) => {
            return Ok((
                FloorCoefficients {
                    interpolant,
                    interpolating,
                    deblended,
                    best_fit: Err(why.clone()),
                    probe_rmse: ProbeRmse {
                        solve: nan,
                        interpolant: nan,
                        best_fit: nan,
                    },
                },
                f64::NAN,
            ));
        }
    };
    let at_solve = phi.apply(solve);
    let check = if part == Part::Total {
        (0..at_solve.len())
            .filter(|&q| !i.pv.is_gap(q))
            .map(|q| (at_solve[q] - i.pv.b[q]).abs())
            .fold(0.0f64, f64::max)
    } else {
        f64::NAN
    };
    let w = probe_weights(i.pv, sc, i.peaks.0, i.peaks.1);
    let mut x = solve.to_vec();
    let stats = least_squares(phi, &w, target, &mut x, FIT_TOLERANCE, FIT_MAX_STEPS);
    let probe_rmse = ProbeRmse {
        solve: probe_rel_rmse(&at_solve, target, i.pv, sc, i.peaks),
        interpolant: probe_rel_rmse(&phi.apply(&interpolant), target, i.pv, sc, i.peaks),
        best_fit: probe_rel_rmse(&phi.apply(&x), target, i.pv, sc, i.peaks),
    };
    Ok((
        FloorCoefficients {
            interpolant,
            interpolating,
            deblended,
            best_fit: Ok((x, stats)),
            probe_rmse,
        },
        check,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small dense problem written as a sparse matrix, against the normal equations
    /// solved directly (Gaussian elimination), and the residual never above the start's.
    #[test]
    fn least_squares_matches_the_normal_equations() {
        let (rows, cols) = (40usize, 7usize);
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 33) as f64) / (1u64 << 31) as f64 - 0.5
        };
        let mut a = BasisMatrix {
            offsets: vec![0],
            columns: cols,
            ..Default::default()
        };
        let mut dense = vec![vec![0.0f64; cols]; rows];
        for row in dense.iter_mut() {
            for (c, v) in row.iter_mut().enumerate() {
                // About half the entries, as a basis covers a few elements per point.
                if rnd() > 0.0 {
                    let x = rnd() as f32;
                    *v = x as f64;
                    a.elements.push(c as u32);
                    a.phi.push(x);
                }
            }
            a.offsets.push(a.elements.len());
        }
        let target: Vec<f64> = (0..rows).map(|_| rnd()).collect();
        let w: Vec<f64> = (0..rows)
            .map(|q| {
                if q % 5 == 0 {
                    0.0
                } else {
                    1.0 + q as f64 * 0.1
                }
            })
            .collect();
        // Normal equations A^T W A x = A^T W t, by Gaussian elimination with pivoting.
        let mut m = vec![vec![0.0f64; cols + 1]; cols];
        for i in 0..cols {
            for j in 0..cols {
                m[i][j] = (0..rows).map(|q| w[q] * dense[q][i] * dense[q][j]).sum();
            }
            m[i][cols] = (0..rows).map(|q| w[q] * dense[q][i] * target[q]).sum();
        }
        for c in 0..cols {
            let p = (c..cols)
                .max_by(|&x, &y| m[x][c].abs().total_cmp(&m[y][c].abs()))
                .unwrap();
            m.swap(c, p);
            let pivot = m[c].clone();
            for (r, row) in m.iter_mut().enumerate() {
                if r != c {
                    let f = row[c] / pivot[c];
                    for (v, p) in row.iter_mut().zip(&pivot).skip(c) {
                        *v -= f * p;
                    }
                }
            }
        }
        let direct: Vec<f64> = (0..cols).map(|i| m[i][cols] / m[i][i]).collect();
        let mut x = vec![0.3; cols];
        let stats = least_squares(&a, &w, &target, &mut x, 1e-12, 100);
        for (got, want) in x.iter().zip(&direct) {
            assert!((got - want).abs() < 1e-8, "{x:?} against {direct:?}");
        }
        assert!(stats.residual_end <= stats.residual_start);
        assert!(stats.steps <= 2 * cols, "{stats:?}");
        // From the optimum it stays there.
        let mut y = direct.clone();
        let again = least_squares(&a, &w, &target, &mut y, 1e-12, 100);
        assert!(
            (again.residual_end - again.residual_start).abs()
                < 1e-9 * again.residual_start.max(1.0)
        );
    }

    #[test]
    fn the_transpose_is_the_adjoint() {
        let a = BasisMatrix {
            offsets: vec![0, 2, 2, 5],
            elements: vec![0, 3, 1, 2, 3],
            phi: vec![0.5, 0.25, 1.0, -2.0, 4.0],
            columns: 4,
        };
        let x = [1.0, 2.0, 3.0, 4.0];
        let y = [5.0, 6.0, 7.0];
        let ax = a.apply(&x);
        assert_eq!(ax, vec![0.5 + 1.0, 0.0, 2.0 - 6.0 + 16.0]);
        let aty = a.apply_transposed(&y);
        let lhs: f64 = ax.iter().zip(&y).map(|(a, b)| a * b).sum();
        let rhs: f64 = aty.iter().zip(&x).map(|(a, b)| a * b).sum();
        assert_eq!(lhs, rhs);
    }
}
