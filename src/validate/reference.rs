//! Independent reference solution of the paper's validation scene (paper section VIII,
//! eqs. 20-25; `shared/method.md` sections M1, M5 and M8), in plain CPU code. It is the
//! check the meshless solve is compared with, so it shares no code with the product.
//!
//! # Scene and coordinates
//!
//! A one-sided disk of radius `R` lies in the plane `y = 0` with normal `+y`; a sphere of
//! radius `r` has its centre `C = (0, h, 0)` on the disk's axis (`h > r`). One directional
//! light of irradiance `mu` shines straight down; both surfaces are Lambertian with albedo
//! `beta`. All quantities are radiosity (exitance), one channel.
//!
//! - Sphere point at longitude `theta` and latitude `zeta` (`zeta` in `[-pi/2, pi/2]`,
//!   `+pi/2` is the top, facing the light; `-pi/2` the bottom, facing the disk):
//!   `p = C + r n_p`, `n_p = (cos zeta cos theta, sin zeta, cos zeta sin theta)`.
//! - Disk point at radius `u` in `[0, R]` and azimuth `phi`: `q = (u cos phi, 0, u sin phi)`.
//! - `tau = phi - theta` is the azimuth difference; by symmetry everything depends on it
//!   only through `cos tau`.
//!
//! With `d = |p - q|`:
//!
//! ```text
//! d^2           = u^2 + r^2 + h^2 + 2 h r sin zeta - 2 u r cos zeta cos tau
//! cos_p d       = u cos zeta cos tau - (h sin zeta + r)       (cosine at the sphere point)
//! cos_q d       = h + r sin zeta                              (> 0 because h > r)
//! G(zeta,u,tau) = max(0, cos_p) cos_q / d^2
//!               = max(0, u cos zeta cos tau - h sin zeta - r) (h + r sin zeta) / d^4
//! ```
//!
//! No visibility term is needed: the sphere is convex and the disk flat, so `p` sees `q`
//! exactly when both cosines are positive (paper, text after eq. 21); the sphere does not
//! see itself, the disk does not see itself.
//!
//! # Equations solved
//!
//! Once-scattered sunlight is treated as emission (paper eq. 20):
//! `B*(zeta) = beta mu max(0, sin zeta)`, `D*(u) = beta mu` for `r <= u <= R`, `0` for
//! `u < r` (the sphere's shadow). With the azimuthal kernel
//! `K(zeta, u) = Integral_0^{2 pi} G dtau` the transport equation (method.md M1,
//! `B = E + rho/pi Int B cos cos / d^2 dA`) becomes the two coupled 1-D integral equations
//! of paper eq. 21:
//!
//! ```text
//! B(zeta) = B*(zeta) + c Integral_0^R          D(u)    K(zeta, u) u           du
//! D(u)    = D*(u)    + c Integral_{-pi/2}^{pi/2} B(zeta) K(zeta, u) r^2 cos zeta dzeta
//! ```
//!
//! with `c = beta / pi` for [`Kernel::Physical`] (method.md M1) and `c = beta / (2 pi)` for
//! [`Kernel::Paper`] (the paper's own normalisation, method.md M1 "paper kernel"). The
//! discretised system `lambda = epsilon + R lambda` (paper eqs. 22-25, method.md M5) is
//! solved by Jacobi / Neumann iteration from `lambda = epsilon` to a relative change of
//! `1e-12`.
//!
//! # Quadrature
//!
//! Two rules ([`Rule`]):
//!
//! - [`Rule::Midpoint`] is the paper's scheme (section VIII-A): equally spaced latitudes,
//!   radii and azimuths (midpoints of equal cells), no breakpoints, plain Nystrom.
//!   [`Resolution::PAPER_GRID`] uses it with 100 x 100 x 100 points.
//! - [`Rule::GaussLegendre`] is the accurate one ([`Resolution::FINE`]): composite
//!   Gauss-Legendre (nodes computed here by Newton's method on Legendre polynomials) with
//!   breakpoints wherever an integrand is not smooth, so convergence is spectral:
//!   - `tau`: the cosine at the sphere point is positive exactly for
//!     `cos tau > (h sin zeta + r) / (u cos zeta)`, i.e. for `|tau| < tau0 = acos(...)`
//!     (all `tau` when the ratio is `<= -1`, none when `>= 1`). The integrand is even in
//!     `tau`, so `K = 2 Int_0^tau0`, a smooth integrand on `[0, tau0]`.
//!   - `K(zeta, u)` itself has `(3/2)`-power kinks on the curve
//!     `u cos zeta = |h sin zeta + r|` (where `tau0` reaches `0` or `pi`). These kinks move
//!     with the point, so the node sets cannot contain them; instead each Nystrom row is
//!     computed by *product integration*: the integration interval is cut at the kink of
//!     that row (solved analytically: `u = |h sin zeta + r| / cos zeta` for a row at
//!     `zeta`; `u cos zeta -+ h sin zeta = rho cos(zeta + psi) = +-r`, `rho = hypot(u, h)`,
//!     for a row at `u`), the pieces next to a kink (or close to one just outside the
//!     panel) are integrated in `s` with `x = kink +- L s^2`, which makes the integrand
//!     smooth again, and on the pieces the unknown is the degree-7 Lagrange interpolant
//!     through the 8 Gauss nodes of its panel.
//!   - The unknowns are piecewise smooth with fixed breakpoints, which become panel
//!     boundaries: on the disk `u = r` (`D*` jumps) and `u = R`; on the sphere `zeta = 0`
//!     (`B*` has a kink) and the latitudes whose kink curve meets the jumps of `D`
//!     (`u = r` and `u = R`; `B` has a weak `5/2`-power singularity there). The set is
//!     closed under the kink map (the kink of `zeta = 0` is `u = r`), so no other
//!     breakpoints arise. For the paper's scene the sphere's breakpoints are
//!     `zeta = -69.85, -28.07, 0, 57.02` degrees (above 57.02 the sphere sees no disk).
//!
//! # Accuracy (paper scene, measured)
//!
//! [`Resolution::FINE`] (96 latitudes, 64 radii, 24 azimuths) against every size doubled,
//! at 51 latitudes and 54 radii through [`Reference::b_at`] / [`Reference::d_at`],
//! relative to the value (floored at 1e-3 of the surface's peak, a floor that never
//! binds here): `B` 1.9e-12, `D` 1.8e-10. The closed-form view factor disk point ->
//! sphere, `r^2 h / (u^2 + h^2)^(3/2)`, is met to 1e-14. The paper's 100 x 100 x 100
//! midpoint grid differs from FINE by 0.9 % (`B`) and 0.7 % (`D`).
//!
//! [`Reference::b_at`] and [`Reference::d_at`] are Nystrom interpolants: they evaluate the
//! right-hand side of the integral equation at the requested point from the solved values
//! on the other surface (they reproduce the solved values at the nodes).

use std::f64::consts::PI;

/// Gauss-Legendre points per panel of the composite rules (Lagrange degree `ORDER - 1`).
const ORDER: usize = 8;

/// Relative change at which the Jacobi iteration stops.
const TOLERANCE: f64 = 1e-12;

/// Upper bound on Jacobi iterations (the iteration converges in about 15).
const MAX_ITERATIONS: usize = 10_000;

/// Which transport constant multiplies the integral.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// `rho / pi` (physical, method.md M1; the project's default).
    Physical,
    /// `rho / (2 pi)` (the paper's normalisation: half the physical transfer).
    Paper,
}

impl Kernel {
    /// The factor `k` in `B = B* + rho k Int B cos cos / d^2 dA`: `1/pi` or `1/(2 pi)`.
    pub fn factor(self) -> f64 {
        match self {
            Kernel::Physical => 1.0 / PI,
            Kernel::Paper => 0.5 / PI,
        }
    }
}

/// Geometry and light of the sphere-above-disk validation scene (paper figure 9).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SphereDisk {
    /// Disk radius `R`.
    pub disk_radius: f64,
    /// Sphere radius `r`.
    pub sphere_radius: f64,
    /// Height `h` of the sphere centre above the disk's top face (must exceed `r`).
    pub height: f64,
    /// Irradiance `mu` of the directional light shining straight down.
    pub mu: f64,
    /// Lambertian albedo `beta` of both surfaces (in `[0, 1)`).
    pub beta: f64,
}

impl SphereDisk {
    /// The paper's scene: `R = 40`, `r = 5`, `h = 20`, `mu = 0.9`, `beta = 0.9`.
    pub const PAPER: SphereDisk = SphereDisk {
        disk_radius: 40.0,
        sphere_radius: 5.0,
        height: 20.0,
        mu: 0.9,
        beta: 0.9,
    };

    /// Once-scattered sunlight on the sphere, `B*(zeta) = beta mu max(0, sin zeta)`.
    pub fn b_direct(&self, zeta_rad: f64) -> f64 {
        self.beta * self.mu * zeta_rad.sin().max(0.0)
    }

    /// Once-scattered sunlight on the disk: `beta mu` for `r <= u <= R`, else `0`.
    pub fn d_direct(&self, u: f64) -> f64 {
        if u >= self.sphere_radius && u <= self.disk_radius {
            self.beta * self.mu
        } else {
            0.0
        }
    }

    /// `G = max(0, cos_p) cos_q / d^2` between the sphere point `(0, zeta)` and the disk
    /// point `(tau, u)`.
    pub fn geometric_kernel(&self, zeta_rad: f64, u: f64, tau: f64) -> f64 {
        let g = Geometry::new(self, zeta_rad, u);
        g.integrand(tau.cos())
    }

    /// The disk radius where the kink curve `u cos zeta = |h sin zeta + r|` of `K(zeta, .)`
    /// lies, if it is inside `(0, R)`.
    fn kink_u(&self, zeta: f64) -> Option<f64> {
        let (s, c) = zeta.sin_cos();
        if c <= 0.0 {
            return None;
        }
        let u = (self.height * s + self.sphere_radius).abs() / c;
        (u > 0.0 && u < self.disk_radius).then_some(u)
    }

    /// The latitudes in `(-pi/2, pi/2)` where the kink curve of `K(., u)` lies
    /// (solutions of `u cos zeta = s (h sin zeta + r)`, `s = +-1`).
    fn kink_zeta(&self, u: f64) -> Vec<f64> {
        let (h, r) = (self.height, self.sphere_radius);
        let rho = u.hypot(h);
        let mut out: Vec<f64> = Vec::new();
        for s in [1.0_f64, -1.0] {
            // u cos z - s h sin z = rho cos(z + psi), cos psi = u / rho, sin psi = s h / rho.
            let psi = (s * h).atan2(u);
            let ratio = s * r / rho;
            if ratio.abs() > 1.0 {
                continue;
            }
            let a = ratio.acos();
            for z in [-psi + a, -psi - a] {
                let inside = z > -0.5 * PI && z < 0.5 * PI;
                let on_curve = (u * z.cos() - (h * z.sin() + r).abs()).abs() <= 1e-9 * (u + h);
                if inside && on_curve && out.iter().all(|&o| (o - z).abs() > 1e-12) {
                    out.push(z);
                }
            }
        }
        out.sort_by(f64::total_cmp);
        out
    }

    fn check(&self) {
        assert!(
            self.sphere_radius > 0.0 && self.disk_radius > 0.0,
            "SphereDisk: radii must be positive"
        );
        assert!(
            self.height > self.sphere_radius,
            "SphereDisk: the sphere must lie above the disk (height > sphere_radius)"
        );
        assert!(
            (0.0..1.0).contains(&self.beta),
            "SphereDisk: beta must be in [0, 1)"
        );
    }
}

/// The per-(zeta, u) constants of the integrand `G` as a function of `cos tau`.
struct Geometry {
    /// `u cos zeta` (>= 0).
    alpha: f64,
    /// `h sin zeta + r`.
    a: f64,
    /// `h + r sin zeta` (= cos_q d > 0).
    b: f64,
    /// `u^2 + r^2 + h^2 + 2 h r sin zeta`.
    big_a: f64,
    /// `2 u r cos zeta`.
    big_b: f64,
}

impl Geometry {
    fn new(s: &SphereDisk, zeta: f64, u: f64) -> Geometry {
        let (sz, cz) = zeta.sin_cos();
        let cz = cz.max(0.0);
        let (h, r) = (s.height, s.sphere_radius);
        Geometry {
            alpha: u * cz,
            a: h * sz + r,
            b: h + r * sz,
            big_a: u * u + r * r + h * h + 2.0 * h * r * sz,
            big_b: 2.0 * u * r * cz,
        }
    }

    fn integrand(&self, cos_tau: f64) -> f64 {
        let num = self.alpha * cos_tau - self.a;
        if num <= 0.0 {
            return 0.0;
        }
        let d2 = self.big_a - self.big_b * cos_tau;
        num * self.b / (d2 * d2)
    }

    /// Upper end `tau0` of the visible azimuth range `[0, tau0]` (`None` when empty).
    fn tau0(&self) -> Option<f64> {
        if self.a >= self.alpha {
            None
        } else if self.a <= -self.alpha {
            Some(PI)
        } else {
            Some((self.a / self.alpha).acos())
        }
    }
}

/// Quadrature family (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rule {
    /// Composite Gauss-Legendre with analytic breakpoints and product integration.
    GaussLegendre,
    /// The paper's equally spaced grid: midpoint rule, no breakpoints, plain Nystrom.
    Midpoint,
}

/// Quadrature sizes.
///
/// For [`Rule::GaussLegendre`], `zeta` and `u` are the (approximate) numbers of nodes on
/// the sphere's meridian and on the disk's radius, rounded to whole panels of 8 points
/// spread over the smooth pieces in proportion to their length (at least one panel each);
/// `tau` is the number of Gauss points on the visible azimuth range `[0, tau0]`. For
/// [`Rule::Midpoint`] they are the paper's `m`, `n` and `k` (points on `[-pi/2, pi/2]`,
/// `[0, R]` and `[0, 2 pi]`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Resolution {
    /// Latitude points.
    pub zeta: usize,
    /// Disk-radius points.
    pub u: usize,
    /// Azimuth points.
    pub tau: usize,
    /// Quadrature family.
    pub rule: Rule,
}

impl Resolution {
    /// The paper's grid (section VIII-A): 100 x 100 x 100 equally spaced points.
    pub const PAPER_GRID: Resolution = Resolution {
        zeta: 100,
        u: 100,
        tau: 100,
        rule: Rule::Midpoint,
    };

    /// Accurate grid: doubling every size changes no value of `B` or `D` by more than
    /// `1e-4` relative (measured: 2e-12 for `B`, 2e-10 for `D`; see the module docs).
    pub const FINE: Resolution = Resolution {
        zeta: 96,
        u: 64,
        tau: 24,
        rule: Rule::GaussLegendre,
    };

    /// The same rule with every size doubled (the convergence check).
    pub fn doubled(self) -> Resolution {
        Resolution {
            zeta: 2 * self.zeta,
            u: 2 * self.u,
            tau: 2 * self.tau,
            rule: self.rule,
        }
    }
}

/// Gauss-Legendre nodes and weights on `[-1, 1]` (Newton's method on `P_n`).
fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
    let n = n.max(1);
    let mut x = vec![0.0; n];
    let mut w = vec![0.0; n];
    for i in 0..n.div_ceil(2) {
        let mut z = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        for _ in 0..100 {
            let (p, dp) = legendre(n, z);
            let dz = p / dp;
            z -= dz;
            if dz.abs() <= 1e-16 {
                break;
            }
        }
        let (_, dp) = legendre(n, z);
        let wi = 2.0 / ((1.0 - z * z) * dp * dp);
        x[i] = -z;
        x[n - 1 - i] = z;
        w[i] = wi;
        w[n - 1 - i] = wi;
    }
    (x, w)
}

/// `(P_n(z), P_n'(z))` by the three-term recurrence (`n >= 1`, `|z| < 1`).
fn legendre(n: usize, z: f64) -> (f64, f64) {
    let mut p_prev = 1.0;
    let mut p = z;
    for k in 2..=n {
        let kf = k as f64;
        let next = ((2.0 * kf - 1.0) * z * p - (kf - 1.0) * p_prev) / kf;
        p_prev = p;
        p = next;
    }
    let dp = n as f64 * (z * p - p_prev) / (z * z - 1.0);
    (p, dp)
}

/// One panel of a composite rule: `[a, b]` carrying nodes `first .. first + ORDER`.
#[derive(Clone, Debug)]
struct Panel {
    a: f64,
    b: f64,
    first: usize,
}

/// A 1-D node set (panels empty for the midpoint rule).
#[derive(Clone, Debug)]
struct Grid {
    nodes: Vec<f64>,
    weights: Vec<f64>,
    panels: Vec<Panel>,
}

impl Grid {
    fn midpoint(a: f64, b: f64, n: usize) -> Grid {
        let n = n.max(1);
        let dx = (b - a) / n as f64;
        Grid {
            nodes: (0..n).map(|i| a + (i as f64 + 0.5) * dx).collect(),
            weights: vec![dx; n],
            panels: Vec::new(),
        }
    }

    /// Composite Gauss-Legendre over the pieces between consecutive `breaks`.
    fn composite(breaks: &[f64], nodes: usize, reference: &PanelRule) -> Grid {
        let pieces = breaks.len().saturating_sub(1).max(1);
        let total = nodes.div_ceil(ORDER).max(pieces) as f64;
        let span = breaks[breaks.len() - 1] - breaks[0];
        let mut grid = Grid {
            nodes: Vec::new(),
            weights: Vec::new(),
            panels: Vec::new(),
        };
        for piece in breaks.windows(2) {
            let (a, b) = (piece[0], piece[1]);
            let count = ((total * (b - a) / span).round() as usize).max(1);
            let width = (b - a) / count as f64;
            for k in 0..count {
                let pa = a + k as f64 * width;
                let pb = if k + 1 == count { b } else { pa + width };
                let (mid, half) = (0.5 * (pa + pb), 0.5 * (pb - pa));
                grid.panels.push(Panel {
                    a: pa,
                    b: pb,
                    first: grid.nodes.len(),
                });
                for (t, w) in reference.t.iter().zip(&reference.w) {
                    grid.nodes.push(mid + half * t);
                    grid.weights.push(half * w);
                }
            }
        }
        grid
    }
}

/// Reference Gauss rule of one panel and its barycentric interpolation weights.
#[derive(Clone, Debug)]
struct PanelRule {
    t: Vec<f64>,
    w: Vec<f64>,
    bary: Vec<f64>,
}

impl PanelRule {
    fn new() -> PanelRule {
        let (t, w) = gauss_legendre(ORDER);
        let bary = (0..ORDER)
            .map(|m| {
                let prod: f64 = (0..ORDER)
                    .filter(|&j| j != m)
                    .map(|j| t[m] - t[j])
                    .product();
                1.0 / prod
            })
            .collect();
        PanelRule { t, w, bary }
    }

    /// Lagrange basis through the panel's nodes, evaluated at `t` in `[-1, 1]`.
    fn lagrange(&self, t: f64) -> [f64; ORDER] {
        let mut out = [0.0; ORDER];
        if let Some(m) = self.t.iter().position(|&tm| (t - tm).abs() < 1e-14) {
            out[m] = 1.0;
            return out;
        }
        let mut sum = 0.0;
        for (m, o) in out.iter_mut().enumerate() {
            *o = self.bary[m] / (t - self.t[m]);
            sum += *o;
        }
        for o in &mut out {
            *o /= sum;
        }
        out
    }
}

/// Everything needed to build a Nystrom row anywhere.
#[derive(Clone, Debug)]
struct Discretization {
    scene: SphereDisk,
    /// `beta * kernel.factor()`.
    coef: f64,
    rule: Rule,
    zeta: Grid,
    u: Grid,
    panel: PanelRule,
    /// Azimuth rule: Gauss nodes/weights on `[-1, 1]`, or the midpoint count.
    tau_t: Vec<f64>,
    tau_w: Vec<f64>,
    tau_n: usize,
}

impl Discretization {
    fn new(scene: &SphereDisk, kernel: Kernel, res: Resolution) -> Discretization {
        scene.check();
        let panel = PanelRule::new();
        let (r, big_r) = (scene.sphere_radius, scene.disk_radius);
        let (zeta, u, tau_t, tau_w) = match res.rule {
            Rule::Midpoint => (
                Grid::midpoint(-0.5 * PI, 0.5 * PI, res.zeta),
                Grid::midpoint(0.0, big_r, res.u),
                Vec::new(),
                Vec::new(),
            ),
            Rule::GaussLegendre => {
                let mut zb = vec![-0.5 * PI, 0.0, 0.5 * PI];
                zb.extend(scene.kink_zeta(r.min(big_r)));
                zb.extend(scene.kink_zeta(big_r));
                zb.sort_by(f64::total_cmp);
                zb.dedup_by(|x, y| (*x - *y).abs() < 1e-9);
                let mut ub = vec![0.0, big_r];
                if r < big_r {
                    ub.insert(1, r);
                }
                let (t, w) = gauss_legendre(res.tau);
                (
                    Grid::composite(&zb, res.zeta, &panel),
                    Grid::composite(&ub, res.u, &panel),
                    t,
                    w,
                )
            }
        };
        Discretization {
            scene: *scene,
            coef: scene.beta * kernel.factor(),
            rule: res.rule,
            zeta,
            u,
            panel,
            tau_t,
            tau_w,
            tau_n: res.tau.max(1),
        }
    }

    /// `K(zeta, u) = Int_0^{2 pi} G dtau`.
    fn azimuthal(&self, zeta: f64, u: f64) -> f64 {
        let g = Geometry::new(&self.scene, zeta, u);
        match self.rule {
            Rule::Midpoint => {
                let dt = 2.0 * PI / self.tau_n as f64;
                let sum: f64 = (0..self.tau_n)
                    .map(|s| g.integrand(((s as f64 + 0.5) * dt).cos()))
                    .sum();
                sum * dt
            }
            Rule::GaussLegendre => match g.tau0() {
                None => 0.0,
                Some(tau0) => {
                    let half = 0.5 * tau0;
                    let sum: f64 = self
                        .tau_t
                        .iter()
                        .zip(&self.tau_w)
                        .map(|(t, w)| w * g.integrand((half * (1.0 + t)).cos()))
                        .sum();
                    2.0 * half * sum
                }
            },
        }
    }

    /// Adds `Int_panel f(x) y(x) dx` to `row` (as coefficients of the panel's nodal values
    /// of `y`, through the panel's Lagrange interpolant), minding the `kinks` of `f`.
    ///
    /// The panel is cut at the kinks inside it. A piece whose end is a kink, or lies
    /// closer than twice its length to a kink outside it, is integrated in the variable
    /// `s` of `x = k +- L s^2` centred at that kink `k`, which turns the `(3/2)`-power
    /// kink into a smooth integrand (and does no harm to a smooth one); a piece near kinks
    /// on both sides is halved first. Without kinks nearby the panel's own nodes are used.
    fn integrate_panel(
        &self,
        grid: &Grid,
        panel: &Panel,
        kinks: &[f64],
        f: &dyn Fn(f64) -> f64,
        row: &mut [f64],
    ) {
        let margin = 1e-12 * (panel.b - panel.a);
        let mut edges = vec![panel.a];
        edges.extend(
            kinks
                .iter()
                .copied()
                .filter(|&k| k > panel.a + margin && k < panel.b - margin),
        );
        edges.push(panel.b);
        let mut pieces: Vec<(f64, f64, Option<f64>)> = Vec::new();
        for e in edges.windows(2) {
            let (x0, x1) = (e[0], e[1]);
            let len = x1 - x0;
            let left = kinks
                .iter()
                .copied()
                .filter(|&k| k <= x0 + margin && x0 - k < 2.0 * len)
                .reduce(f64::max);
            let right = kinks
                .iter()
                .copied()
                .filter(|&k| k >= x1 - margin && k - x1 < 2.0 * len)
                .reduce(f64::min);
            match (left, right) {
                (Some(kl), Some(kr)) => {
                    let m = 0.5 * (x0 + x1);
                    pieces.push((x0, m, Some(kl)));
                    pieces.push((m, x1, Some(kr)));
                }
                (Some(k), None) | (None, Some(k)) => pieces.push((x0, x1, Some(k))),
                (None, None) => pieces.push((x0, x1, None)),
            }
        }
        if let [(_, _, None)] = pieces[..] {
            let span = panel.first..panel.first + ORDER;
            let nodes = grid.nodes[span.clone()]
                .iter()
                .zip(&grid.weights[span.clone()]);
            for (v, (x, w)) in row[span].iter_mut().zip(nodes) {
                *v += w * f(*x);
            }
            return;
        }
        let (pmid, phalf) = (0.5 * (panel.a + panel.b), 0.5 * (panel.b - panel.a));
        let mut add = |x: f64, weight: f64| {
            let fx = weight * f(x);
            if fx != 0.0 {
                let basis = self.panel.lagrange((x - pmid) / phalf);
                for (m, l) in basis.iter().enumerate() {
                    row[panel.first + m] += fx * l;
                }
            }
        };
        for (x0, x1, anchor) in pieces {
            match anchor {
                None => {
                    let (mid, half) = (0.5 * (x0 + x1), 0.5 * (x1 - x0));
                    for (t, w) in self.panel.t.iter().zip(&self.panel.w) {
                        add(mid + half * t, half * w);
                    }
                }
                Some(k) => {
                    // x = k + sign L s^2 for s in [s0, 1]; dx = 2 L s ds.
                    let (sign, near, far) = if k <= x0 + margin {
                        (1.0, x0, x1)
                    } else {
                        (-1.0, x1, x0)
                    };
                    let l = (far - k).abs();
                    let s0 = ((near - k).abs() / l).sqrt().min(1.0);
                    let hs = 0.5 * (1.0 - s0);
                    for (t, w) in self.panel.t.iter().zip(&self.panel.w) {
                        let sv = s0 + hs * (1.0 + t);
                        add(k + sign * l * sv * sv, 2.0 * l * sv * hs * w);
                    }
                }
            }
        }
    }

    /// Coefficients `N_j(zeta)` with `B(zeta) = B*(zeta) + sum_j N_j d_j`.
    fn b_row(&self, zeta: f64) -> Vec<f64> {
        let mut row = vec![0.0; self.u.nodes.len()];
        let f = |x: f64| self.coef * x * self.azimuthal(zeta, x);
        match self.rule {
            Rule::Midpoint => {
                for (j, v) in row.iter_mut().enumerate() {
                    *v = self.u.weights[j] * f(self.u.nodes[j]);
                }
            }
            Rule::GaussLegendre => {
                let kinks: Vec<f64> = self.scene.kink_u(zeta).into_iter().collect();
                for panel in &self.u.panels {
                    self.integrate_panel(&self.u, panel, &kinks, &f, &mut row);
                }
            }
        }
        row
    }

    /// Coefficients `M_i(u)` with `D(u) = D*(u) + sum_i M_i b_i`.
    fn d_row(&self, u: f64) -> Vec<f64> {
        let mut row = vec![0.0; self.zeta.nodes.len()];
        let r2 = self.scene.sphere_radius * self.scene.sphere_radius;
        let f = |x: f64| self.coef * r2 * x.cos().max(0.0) * self.azimuthal(x, u);
        match self.rule {
            Rule::Midpoint => {
                for (i, v) in row.iter_mut().enumerate() {
                    *v = self.zeta.weights[i] * f(self.zeta.nodes[i]);
                }
            }
            Rule::GaussLegendre => {
                let kinks = self.scene.kink_zeta(u);
                for panel in &self.zeta.panels {
                    self.integrate_panel(&self.zeta, panel, &kinks, &f, &mut row);
                }
            }
        }
        row
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The solved reference: nodal values on both surfaces plus what the Nystrom
/// interpolants [`Reference::b_at`] and [`Reference::d_at`] need.
#[derive(Clone, Debug)]
pub struct Reference {
    /// Latitudes of the sphere nodes, degrees.
    pub zeta_deg: Vec<f64>,
    /// Radiosity `B` at the sphere nodes.
    pub b: Vec<f64>,
    /// Once-scattered part `B*` at the sphere nodes.
    pub b_direct: Vec<f64>,
    /// Radii of the disk nodes.
    pub u: Vec<f64>,
    /// Radiosity `D` at the disk nodes.
    pub d: Vec<f64>,
    /// Once-scattered part `D*` at the disk nodes.
    pub d_direct: Vec<f64>,
    disc: Discretization,
    kernel: Kernel,
    resolution: Resolution,
    iterations: usize,
    residual: f64,
}

/// Solves the coupled equations for `scene` with the given transport constant and
/// quadrature by Jacobi / Neumann iteration from `lambda = epsilon` until the largest
/// relative change of a nodal value is below `1e-12`.
///
/// # Panics
/// If the scene is not physical: radii must be positive, `height > sphere_radius`,
/// `0 <= beta < 1`.
pub fn solve(scene: &SphereDisk, kernel: Kernel, res: Resolution) -> Reference {
    let disc = Discretization::new(scene, kernel, res);
    let zeta = &disc.zeta.nodes;
    let u = &disc.u.nodes;
    let n_mat: Vec<Vec<f64>> = zeta.iter().map(|&z| disc.b_row(z)).collect();
    let m_mat: Vec<Vec<f64>> = u.iter().map(|&x| disc.d_row(x)).collect();
    let b_star: Vec<f64> = zeta.iter().map(|&z| scene.b_direct(z)).collect();
    let d_star: Vec<f64> = u.iter().map(|&x| scene.d_direct(x)).collect();

    let apply = |b: &[f64], d: &[f64]| -> (Vec<f64>, Vec<f64>) {
        let nb = n_mat
            .iter()
            .zip(&b_star)
            .map(|(row, s)| s + dot(row, d))
            .collect();
        let nd = m_mat
            .iter()
            .zip(&d_star)
            .map(|(row, s)| s + dot(row, b))
            .collect();
        (nb, nd)
    };
    let max_change = |old: &[f64], new: &[f64], scale: f64| -> f64 {
        old.iter()
            .zip(new)
            .map(|(o, n)| (n - o).abs() / n.abs().max(1e-12 * scale).max(f64::MIN_POSITIVE))
            .fold(0.0, f64::max)
    };

    let mut b = b_star.clone();
    let mut d = d_star.clone();
    let mut iterations = 0;
    while iterations < MAX_ITERATIONS {
        let (nb, nd) = apply(&b, &d);
        iterations += 1;
        let scale = nb.iter().chain(&nd).fold(0.0_f64, |m, v| m.max(v.abs()));
        let change = max_change(&b, &nb, scale).max(max_change(&d, &nd, scale));
        b = nb;
        d = nd;
        if change < TOLERANCE {
            break;
        }
    }
    let (rb, rd) = apply(&b, &d);
    let scale = b.iter().chain(&d).fold(0.0_f64, |m, v| m.max(v.abs()));
    let abs_res = b
        .iter()
        .zip(&rb)
        .chain(d.iter().zip(&rd))
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    let residual = if scale > 0.0 {
        abs_res / scale
    } else {
        abs_res
    };

    Reference {
        zeta_deg: zeta.iter().map(|z| z.to_degrees()).collect(),
        u: u.clone(),
        b,
        b_direct: b_star,
        d,
        d_direct: d_star,
        disc,
        kernel,
        resolution: res,
        iterations,
        residual,
    }
}

impl Reference {
    /// Radiosity on the sphere at latitude `zeta_rad` (clamped into `[-pi/2, pi/2]`):
    /// `B*(zeta)` plus the disk's contribution integrated from the solved disk values.
    pub fn b_at(&self, zeta_rad: f64) -> f64 {
        let z = zeta_rad.clamp(-0.5 * PI, 0.5 * PI);
        self.disc.scene.b_direct(z) + dot(&self.disc.b_row(z), &self.d)
    }

    /// Radiosity on the disk at radius `u` (clamped into `[0, R]`): `D*(u)` plus the
    /// sphere's contribution integrated from the solved sphere values.
    pub fn d_at(&self, u: f64) -> f64 {
        let u = u.clamp(0.0, self.disc.scene.disk_radius);
        self.disc.scene.d_direct(u) + dot(&self.disc.d_row(u), &self.b)
    }

    /// Indirect part `B - B*` at latitude `zeta_rad`.
    pub fn b_indirect_at(&self, zeta_rad: f64) -> f64 {
        let z = zeta_rad.clamp(-0.5 * PI, 0.5 * PI);
        dot(&self.disc.b_row(z), &self.d)
    }

    /// Indirect part `D - D*` at radius `u`.
    pub fn d_indirect_at(&self, u: f64) -> f64 {
        let u = u.clamp(0.0, self.disc.scene.disk_radius);
        dot(&self.disc.d_row(u), &self.b)
    }

    /// Form factor from the disk point at radius `u` to the whole sphere, with this
    /// solve's quadrature (`(1/pi) Int cos cos / d^2 dA` over the sphere).
    pub fn view_factor_to_sphere(&self, u: f64) -> f64 {
        self.disc.d_row(u).iter().sum::<f64>() / (self.disc.coef * PI)
    }

    /// Form factor from the sphere point at latitude `zeta_rad` to the whole disk, with
    /// this solve's quadrature.
    pub fn view_factor_to_disk(&self, zeta_rad: f64) -> f64 {
        self.disc.b_row(zeta_rad).iter().sum::<f64>() / (self.disc.coef * PI)
    }

    /// Jacobi iterations performed.
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    /// Final residual `max |epsilon + R lambda - lambda| / max |lambda|`.
    pub fn residual(&self) -> f64 {
        self.residual
    }

    /// The scene solved.
    pub fn scene(&self) -> &SphereDisk {
        &self.disc.scene
    }

    /// The transport constant used.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// The quadrature used.
    pub fn resolution(&self) -> Resolution {
        self.resolution
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: SphereDisk = SphereDisk::PAPER;

    fn zeta_checks() -> Vec<f64> {
        (0..=50)
            .map(|i| (-90.0 + 180.0 * i as f64 / 50.0_f64).to_radians())
            .collect()
    }

    fn u_checks() -> Vec<f64> {
        let mut v: Vec<f64> = (0..=50).map(|i| S.disk_radius * i as f64 / 50.0).collect();
        v.extend([
            S.sphere_radius - 1e-9,
            S.sphere_radius,
            0.5 * S.sphere_radius,
        ]);
        v
    }

    /// Largest difference between two solves over the check points, relative to the value
    /// at the finer solve, floored at 1e-3 of that surface's peak (the floor never binds
    /// for the paper scene, where every value is at least ~3 % of the peak).
    fn max_rel_diff(a: &Reference, b: &Reference) -> (f64, f64) {
        let rel = |xa: &[f64], xb: &[f64]| -> f64 {
            let peak = xb.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
            xa.iter()
                .zip(xb)
                .map(|(p, q)| (p - q).abs() / q.abs().max(1e-3 * peak))
                .fold(0.0, f64::max)
        };
        let zs = zeta_checks();
        let us = u_checks();
        let ba: Vec<f64> = zs.iter().map(|&z| a.b_at(z)).collect();
        let bb: Vec<f64> = zs.iter().map(|&z| b.b_at(z)).collect();
        let da: Vec<f64> = us.iter().map(|&u| a.d_at(u)).collect();
        let db: Vec<f64> = us.iter().map(|&u| b.d_at(u)).collect();
        (rel(&ba, &bb), rel(&da, &db))
    }

    #[test]
    fn gauss_legendre_integrates_polynomials_exactly() {
        let (x, w) = gauss_legendre(7);
        // Exact up to degree 13.
        for deg in 0..=13_i32 {
            let q: f64 = x.iter().zip(&w).map(|(x, w)| w * x.powi(deg)).sum();
            let exact = if deg % 2 == 1 {
                0.0
            } else {
                2.0 / (deg as f64 + 1.0)
            };
            assert!((q - exact).abs() < 1e-14, "degree {deg}: {q} vs {exact}");
        }
        let (_, w) = gauss_legendre(64);
        assert!((w.iter().sum::<f64>() - 2.0).abs() < 1e-13);
    }

    #[test]
    fn kinks_lie_on_the_visibility_curve() {
        // zeta = 0 sees the disk from u = r outwards.
        let k = S.kink_u(0.0).unwrap();
        assert!((k - S.sphere_radius).abs() < 1e-12);
        for u in [0.0, 3.0, 5.0, 17.0, 40.0] {
            let zs = S.kink_zeta(u);
            assert!(!zs.is_empty(), "no kink for u = {u}");
            for z in zs {
                let g = Geometry::new(&S, z, u);
                assert!((g.alpha - g.a.abs()).abs() < 1e-9, "u {u} zeta {z}");
            }
        }
    }

    #[test]
    fn convergence_fine_vs_doubled_and_paper_grid() {
        let t0 = std::time::Instant::now();
        let fine = solve(&S, Kernel::Physical, Resolution::FINE);
        let t_fine = t0.elapsed();
        let fine2 = solve(&S, Kernel::Physical, Resolution::FINE.doubled());
        let paper = solve(&S, Kernel::Physical, Resolution::PAPER_GRID);
        let (db, dd) = max_rel_diff(&fine, &fine2);
        let (pb, pd) = max_rel_diff(&paper, &fine);
        eprintln!(
            "FINE solve {:?}, {} iterations, residual {:.2e}; nodes zeta {} u {}",
            t_fine,
            fine.iterations(),
            fine.residual(),
            fine.b.len(),
            fine.d.len()
        );
        eprintln!("FINE vs doubled: max rel change B {db:.3e}, D {dd:.3e}");
        eprintln!("PAPER_GRID vs FINE: max rel difference B {pb:.3e}, D {pd:.3e}");
        assert!(db < 1e-4 && dd < 1e-4, "not converged: B {db:e}, D {dd:e}");
        assert!(pb.is_finite() && pd.is_finite());
        // The paper's grid is coarse but not wrong: measured 0.9 % (B), 0.7 % (D).
        assert!(
            pb < 0.1 && pd < 0.1,
            "paper grid far off: B {pb:e}, D {pd:e}"
        );
        assert!(fine.residual() < 1e-11);
        for kernel in [Kernel::Physical, Kernel::Paper] {
            let a = solve(&S, kernel, Resolution::FINE);
            let b = solve(&S, kernel, Resolution::FINE.doubled());
            let (eb, ed) = max_rel_diff(&a, &b);
            eprintln!("{kernel:?}: FINE vs doubled B {eb:.3e}, D {ed:.3e}");
            assert!(eb < 1e-4 && ed < 1e-4);
        }
    }

    #[test]
    fn nystrom_interpolants_reproduce_the_nodes() {
        let re = solve(&S, Kernel::Physical, Resolution::FINE);
        for (z, b) in re.zeta_deg.iter().zip(&re.b) {
            assert!((re.b_at(z.to_radians()) - b).abs() < 1e-12);
        }
        for (u, d) in re.u.iter().zip(&re.d) {
            assert!((re.d_at(*u) - d).abs() < 1e-12);
        }
    }

    #[test]
    fn disk_jumps_by_beta_mu_at_the_shadow_edge() {
        let bm = S.beta * S.mu;
        for kernel in [Kernel::Physical, Kernel::Paper] {
            let re = solve(&S, kernel, Resolution::FINE);
            let r = S.sphere_radius;
            let jump = re.d_at(r + 1e-9) - re.d_at(r - 1e-9);
            assert!((jump - bm).abs() < 1e-3 * bm, "{kernel:?}: jump {jump}");
            // The indirect part itself is continuous there.
            let ind = re.d_indirect_at(r + 1e-9) - re.d_indirect_at(r - 1e-9);
            assert!(ind.abs() < 1e-6, "{kernel:?}: indirect jump {ind}");
        }
    }

    /// `c Int_disk D(|q|) (h-r)^2 / d^4 dA` at the sphere's bottom point, by a plain
    /// Cartesian midpoint rule over the disk (cells cut by the circles u = r and u = R are
    /// subsampled), D from a table of `d_at` with linear interpolation of D - D*.
    fn bottom_by_cartesian_midpoint(re: &Reference, coef: f64) -> f64 {
        let (r, big_r, h) = (S.sphere_radius, S.disk_radius, S.height);
        let nt = 800;
        let table: Vec<f64> = (0..=nt)
            .map(|k| re.d_indirect_at(big_r * k as f64 / nt as f64))
            .collect();
        let d_of = |u: f64| -> f64 {
            let s = (u / big_r * nt as f64).clamp(0.0, nt as f64);
            let k = (s.floor() as usize).min(nt - 1);
            let f = s - k as f64;
            S.d_direct(u) + table[k] * (1.0 - f) + table[k + 1] * f
        };
        let dz = h - r;
        let kern = |x: f64, z: f64| -> f64 {
            let d2 = x * x + z * z + dz * dz;
            dz * dz / (d2 * d2)
        };
        let n = 500;
        let sub = 16;
        let dx = big_r / n as f64;
        let mut sum = 0.0;
        // One quadrant, times 4.
        for i in 0..n {
            for j in 0..n {
                let (x0, z0) = (i as f64 * dx, j as f64 * dx);
                let near = x0.hypot(z0);
                let far = (x0 + dx).hypot(z0 + dx);
                let cut = |c: f64| near < c && far > c;
                if cut(r) || cut(big_r) {
                    let ds = dx / sub as f64;
                    for a in 0..sub {
                        for b in 0..sub {
                            let x = x0 + (a as f64 + 0.5) * ds;
                            let z = z0 + (b as f64 + 0.5) * ds;
                            let u = x.hypot(z);
                            if u <= big_r {
                                sum += d_of(u) * kern(x, z) * ds * ds;
                            }
                        }
                    }
                } else if far <= big_r {
                    let x = x0 + 0.5 * dx;
                    let z = z0 + 0.5 * dx;
                    sum += d_of(x.hypot(z)) * kern(x, z) * dx * dx;
                }
            }
        }
        4.0 * coef * sum
    }

    #[test]
    fn bottom_of_sphere_is_lit_by_the_disk_only() {
        for kernel in [Kernel::Physical, Kernel::Paper] {
            let re = solve(&S, kernel, Resolution::FINE);
            let b = re.b_at(-0.5 * PI);
            assert!(b > 0.0);
            // The transport constant spelled out here, not taken from `Kernel::factor`.
            let coef = match kernel {
                Kernel::Physical => S.beta / PI,
                Kernel::Paper => S.beta / (2.0 * PI),
            };
            let check = bottom_by_cartesian_midpoint(&re, coef);
            eprintln!("{kernel:?}: B(-90) = {b:.8}, Cartesian midpoint {check:.8}");
            assert!((b - check).abs() < 1e-3 * b, "{kernel:?}: {b} vs {check}");
        }
    }

    /// `D*(u) + c Int_sphere B cos_p cos_q / d^2 dA` at the disk point `(u, 0, 0)`, by a
    /// plain midpoint rule over (latitude, longitude) with the cosines taken from 3-D
    /// vectors, B from a table of `b_at` with linear interpolation.
    fn disk_point_by_sphere_midpoint(re: &Reference, coef: f64, u: f64) -> f64 {
        let (r, h) = (S.sphere_radius, S.height);
        let nt = 2000;
        let table: Vec<f64> = (0..=nt)
            .map(|k| re.b_at(-0.5 * PI + PI * k as f64 / nt as f64))
            .collect();
        let b_of = |z: f64| -> f64 {
            let s = ((z + 0.5 * PI) / PI * nt as f64).clamp(0.0, nt as f64);
            let k = (s.floor() as usize).min(nt - 1);
            let f = s - k as f64;
            table[k] * (1.0 - f) + table[k + 1] * f
        };
        let (nz, nth) = (500, 1000);
        let (dz, dth) = (PI / nz as f64, 2.0 * PI / nth as f64);
        let mut sum = 0.0;
        for i in 0..nz {
            let z = -0.5 * PI + (i as f64 + 0.5) * dz;
            let (sz, cz) = z.sin_cos();
            let bz = b_of(z);
            for j in 0..nth {
                let (st, ct) = ((j as f64 + 0.5) * dth).sin_cos();
                let n = [cz * ct, sz, cz * st];
                let p = [r * n[0], h + r * n[1], r * n[2]];
                let v = [u - p[0], -p[1], -p[2]];
                let d2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
                let d = d2.sqrt();
                let cos_p = (n[0] * v[0] + n[1] * v[1] + n[2] * v[2]) / d;
                let cos_q = p[1] / d;
                if cos_p > 0.0 && cos_q > 0.0 {
                    sum += bz * cos_p * cos_q / d2 * r * r * cz * dz * dth;
                }
            }
        }
        S.d_direct(u) + coef * sum
    }

    #[test]
    fn disk_matches_a_direct_integral_over_the_sphere() {
        let re = solve(&S, Kernel::Physical, Resolution::FINE);
        for u in [0.0, 3.0, S.sphere_radius - 1e-9, 12.0, 30.0] {
            let d = re.d_at(u);
            let check = disk_point_by_sphere_midpoint(&re, S.beta / PI, u);
            let ind = d - S.d_direct(u);
            let ind_check = check - S.d_direct(u);
            eprintln!("D({u}) = {d:.8}, midpoint over the sphere {check:.8}");
            assert!(ind > 0.0);
            assert!(
                (ind - ind_check).abs() < 1e-3 * ind,
                "u {u}: indirect {ind} vs {ind_check}"
            );
        }
    }

    #[test]
    fn negligible_albedo_gives_the_direct_term() {
        // Indirect light is O(beta) relative to the direct term, so beta = 1e-8 (with
        // beta mu = 1) puts it far below 1e-6.
        let scene = SphereDisk {
            beta: 1e-8,
            mu: 1e8,
            ..S
        };
        let bm = scene.beta * scene.mu;
        let re = solve(&scene, Kernel::Physical, Resolution::FINE);
        for z in zeta_checks() {
            let (b, bs) = (re.b_at(z), scene.b_direct(z));
            if bs > 0.0 {
                assert!((b - bs).abs() <= 1e-6 * bs, "zeta {z}: {b} vs {bs}");
            } else {
                assert!(b.abs() <= 1e-6 * bm, "zeta {z}: {b}");
            }
        }
        for u in u_checks() {
            let (d, ds) = (re.d_at(u), scene.d_direct(u));
            if ds > 0.0 {
                assert!((d - ds).abs() <= 1e-6 * ds, "u {u}: {d} vs {ds}");
            } else {
                assert!(d.abs() <= 1e-6 * bm, "u {u}: {d}");
            }
        }
        // Not trivially zero: the bottom still gets some light from the disk.
        assert!(re.b_indirect_at(-0.5 * PI) > 0.0);
        assert!(re.d_indirect_at(0.0) > 0.0);
    }

    #[test]
    fn form_factors_match_closed_forms() {
        let re = solve(&S, Kernel::Physical, Resolution::FINE);
        let (r, h, big_r) = (S.sphere_radius, S.height, S.disk_radius);
        // On the axis: (r/h)^2.
        let f0 = re.view_factor_to_sphere(0.0);
        let e0 = (r / h).powi(2);
        assert!((f0 - e0).abs() < 1e-8 * e0, "u = 0: {f0} vs {e0}");
        // Off the axis: (r/dist)^2 cos(angle to the centre) = r^2 h / (u^2 + h^2)^(3/2).
        for u in [0.7, 2.5, 4.999, 5.0, 5.001, 9.0, 17.3, 26.0, 33.3, 40.0] {
            let f = re.view_factor_to_sphere(u);
            let e = r * r * h / (u * u + h * h).powf(1.5);
            assert!((f - e).abs() < 1e-8 * e, "u = {u}: {f} vs {e}");
        }
        // The sphere's bottom point sees the coaxial disk: R^2 / (R^2 + (h - r)^2).
        let fb = re.view_factor_to_disk(-0.5 * PI);
        let eb = big_r * big_r / (big_r * big_r + (h - r) * (h - r));
        assert!((fb - eb).abs() < 1e-8 * eb, "bottom: {fb} vs {eb}");
        // The top point sees nothing.
        assert_eq!(re.view_factor_to_disk(0.5 * PI), 0.0);
    }

    #[test]
    fn paper_kernel_transfers_less_and_indirect_is_nonnegative() {
        let phys = solve(&S, Kernel::Physical, Resolution::FINE);
        let paper = solve(&S, Kernel::Paper, Resolution::FINE);
        let peak = S.beta * S.mu;
        let mut compared = 0;
        let mut check = |p: f64, q: f64, at: &str| {
            assert!(p >= -1e-14 * peak && q >= -1e-14 * peak, "{at}: {p} {q}");
            assert!(q <= p, "{at}: paper {q} > physical {p}");
            if p > 1e-6 * peak {
                // Order k of the Neumann series scales with c^k, so the ratio is at most
                // 1/2 (first order); under the sphere D - D* starts at second order
                // (ratio ~ 1/4).
                let ratio = q / p;
                assert!(ratio > 0.2 && ratio <= 0.5 + 1e-12, "{at}: ratio {ratio}");
                compared += 1;
            }
        };
        for z in zeta_checks() {
            let p = phys.b_at(z) - S.b_direct(z);
            let q = paper.b_at(z) - S.b_direct(z);
            check(p, q, &format!("zeta {:.1}", z.to_degrees()));
        }
        for u in u_checks() {
            let p = phys.d_at(u) - S.d_direct(u);
            let q = paper.d_at(u) - S.d_direct(u);
            check(p, q, &format!("u {u}"));
        }
        assert!(
            compared > 60,
            "too few points with indirect light: {compared}"
        );
        // Above the latitude where the sphere's tangent plane clears the disk rim, the
        // sphere sees no disk: B = B* exactly.
        assert_eq!(
            phys.b_at(80.0_f64.to_radians()),
            S.b_direct(80.0_f64.to_radians())
        );
        assert_eq!(phys.b_at(0.5 * PI), peak);
    }

    #[test]
    fn sample_values() {
        let r = S.sphere_radius;
        for kernel in [Kernel::Physical, Kernel::Paper] {
            let t0 = std::time::Instant::now();
            let re = solve(&S, kernel, Resolution::FINE);
            let dt = t0.elapsed();
            let vals = [
                ("B(90)", re.b_at(0.5 * PI)),
                ("B(0)", re.b_at(0.0)),
                ("B(-90)", re.b_at(-0.5 * PI)),
                ("D(0)", re.d_at(0.0)),
                ("D(r-)", re.d_at(r - 1e-12)),
                ("D(r+)", re.d_at(r)),
                ("D(R)", re.d_at(S.disk_radius)),
            ];
            eprintln!(
                "{kernel:?} ({dt:?}, {} iterations, residual {:.1e}):",
                re.iterations(),
                re.residual()
            );
            for (name, v) in vals {
                eprintln!("  {name:7} = {v:.8}");
                assert!(v.is_finite() && v > 0.0, "{name} = {v}");
            }
            assert!(re.iterations() < 100);
        }
    }
}
