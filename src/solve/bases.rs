//! The three bases (method.md M4) and their evaluation at arbitrary surface points (M6):
//! the element supports as boxes (wgsl/support_boxes.wgsl) and a uniform grid over them
//! (src/solve/support_grid.rs), which wgsl/basis_eval.wgsl, the render and the coverage
//! check read. phi_S is global by definition: it visits every element.

use super::centroids::Sites;
use super::radii::Radii;
use super::support_grid::{SupportGrid, SupportGridBuilder};
use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage};
use crate::{Error, Result};
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// Keep the numbering in sync with wgsl/shared/basis.wgsl.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Basis {
    /// phi_L: spline of Euclidean distance times the normal factor, normalised.
    Lehtinen = 0,
    /// phi_G: Gaussian of the site distance, not normalised.
    Gaussian = 1,
    /// phi_S: inverse-square site distance, normalised, global.
    Shepard = 2,
}

/// Whether the basis at a point draws first on the elements of its own material
/// (`--basis-groups`; wgsl/shared/basis.wgsl `same_group`). Each site and query carries its
/// material's group (`Site::group`); an element or query of group 0 belongs to every group.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BasisGroups {
    /// At a point, the elements of its own material where any of them covers it, else all
    /// of them. A layer close to another surface and facing the same way (a light quad
    /// under a ceiling, a rug on a floor, a picture on a wall) then keeps its own light
    /// instead of mixing with that surface's, whose supports reach across the gap. Beyond
    /// method.md M4, whose basis knows no materials (BENCHMARKS.md, "Basis groups").
    Material,
    /// Every element at every point: the basis of method.md M4, the seed paper's, and
    /// `gpurad validate`'s; what transfer files from before the option hold.
    #[default]
    None,
}

impl BasisGroups {
    /// The render's default (measured in BENCHMARKS.md, "Basis groups").
    pub const DEFAULT: BasisGroups = BasisGroups::Material;
}

impl Basis {
    /// Elements to keep per evaluated point. phi_L's support reaches the m-th neighbour, so
    /// about m to 2m elements cover a point; phi_G reaches 4 alpha (G is cut at r = 4), about
    /// 16 m elements (measured: 95 on average, 142 at most in a box with m = 10); phi_S is
    /// global: all n.
    pub fn capacity(self, neighbors: u32, n: u32) -> u32 {
        match self {
            Basis::Lehtinen => (5 * neighbors).clamp(16, 160),
            Basis::Gaussian => (24 * neighbors).clamp(64, 768),
            Basis::Shepard => n,
        }
        .min(n.max(1))
    }
}

/// Stop before a solve whose basis evaluation would loop past the adapter's limit
/// ([`Gpu::loop_limit`]; llvmpipe's 65,535 iterations an invocation): phi_S visits every
/// element at every point, up to three times in wgsl/basis_eval.wgsl `eval_main` (the
/// weights, the move of another group's list, the normalisation) and twice in
/// `shepard_dense_main` and wgsl/element_sums.wgsl, so its elements are capped at a third
/// of the limit. phi_L and phi_G walk the support grid: hundreds of iterations.
pub fn loop_check(gpu: &Gpu, basis: Basis, n: u32) -> Result<()> {
    if basis != Basis::Shepard {
        return Ok(());
    }
    gpu.check_loops(
        3 * n as u64 + 64,
        || format!("--basis shepard: {n} elements; phi_S visits every element up to three times a point"),
        |limit| {
            format!(
                ", so at most {} elements; use fewer --centroids (or a larger --min-separation) \
                 or another --basis",
                (limit - 64) / 3
            )
        },
    )
}

/// The elements and their basis: what every pass that evaluates the basis reads.
pub struct Elements<'a> {
    pub sites: &'a Sites,
    pub radii: &'a Radii,
    pub basis: Basis,
    pub support_grid: &'a SupportGrid,
    pub neighbors: u32,
    /// Cap on a radius (the scene's diagonal).
    pub max_radius: f32,
}

/// Keep in sync with wgsl/support_boxes.wgsl `SupportParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct SupportParams {
    count: u32,
    basis: u32,
    max_radius: f32,
    pad: u32,
}

/// Keep in sync with wgsl/basis_eval.wgsl `EvalParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct EvalParams {
    num_queries: u32,
    num_elements: u32,
    basis: u32,
    capacity: u32,
}

/// The values of the basis at a batch of points: `capacity` (element, phi) slots per query
/// (phi as f32 bits) and the number of elements with phi > 0 (0: a coverage gap; more than
/// `capacity`: the list was cut).
pub struct BasisValues {
    pub capacity: u32,
    pub entries: wgpu::Buffer,
    pub counts: wgpu::Buffer,
}

pub struct BasisEvaluator {
    supports: (Arc<Stage>, Kernel),
    grid: SupportGridBuilder,
    eval: (Arc<Stage>, Kernel),
}

impl BasisEvaluator {
    pub fn new(gpu: &Gpu) -> Result<BasisEvaluator> {
        let s = Stage::new(gpu, "support_boxes.wgsl")?;
        let e = Stage::new(gpu, "basis_eval.wgsl")?;
        Ok(BasisEvaluator {
            supports: (s.clone(), s.kernel(gpu, "supports_main")),
            grid: SupportGridBuilder::new(gpu)?,
            eval: (e.clone(), e.kernel(gpu, "eval_main")),
        })
    }

    /// The grid over the elements' supports for `basis` (an empty one for phi_S, which needs
    /// none). `max_radius` caps a support (the scene's diagonal).
    pub fn support_grid(
        &self,
        gpu: &Gpu,
        sites: &Sites,
        radii: &Radii,
        basis: Basis,
        max_radius: f32,
    ) -> Result<SupportGrid> {
        if basis == Basis::Shepard {
            return SupportGrid::empty(gpu);
        }
        let n = sites.count;
        let boxes = gpu.storage("support boxes", n as u64 * 24)?;
        let params = gpu.uniform(
            "support params",
            &SupportParams {
                count: n,
                basis: basis as u32,
                max_radius,
                pad: 0,
            },
        );
        let bg = self.supports.0.bind(
            gpu,
            &[
                ("params", params.as_entire_binding()),
                ("sites", sites.buffer.as_entire_binding()),
                ("radii", radii.buffer.as_entire_binding()),
                ("boxes", boxes.as_entire_binding()),
            ],
        )?;
        let mut enc = gpu.encoder("supports");
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            self.supports.1.dispatch(
                &mut pass,
                &bg,
                n.div_ceil(256),
                gpu.limits.max_compute_workgroups_per_dimension,
            );
        }
        gpu.submit(enc);
        self.grid.build(gpu, &boxes, n)
    }

    /// Evaluate `basis` at `num_queries` points (`queries`: the Site layout, position and
    /// normal used), keeping up to `capacity` elements per point.
    #[allow(
        clippy::too_many_arguments,
        reason = "the evaluation's inputs, named apart"
    )]
    pub fn evaluate(
        &self,
        gpu: &Gpu,
        basis: Basis,
        grid: &SupportGrid,
        sites: &Sites,
        radii: &Radii,
        queries: &wgpu::Buffer,
        num_queries: u32,
        capacity: u32,
    ) -> Result<BasisValues> {
        let capacity = capacity.max(1);
        let entries = gpu.storage("basis entries", num_queries as u64 * capacity as u64 * 8)?;
        self.evaluate_into(
            gpu,
            basis,
            grid,
            sites,
            radii,
            (queries, num_queries),
            capacity,
            &entries,
        )
    }

    /// [`BasisEvaluator::evaluate`] into `entries` (at least `num_queries x capacity`
    /// slots), a buffer the caller reuses; the counts are new.
    #[allow(
        clippy::too_many_arguments,
        reason = "the evaluation's inputs, named apart"
    )]
    pub fn evaluate_into(
        &self,
        gpu: &Gpu,
        basis: Basis,
        grid: &SupportGrid,
        sites: &Sites,
        radii: &Radii,
        queries: (&wgpu::Buffer, u32),
        capacity: u32,
        entries: &wgpu::Buffer,
    ) -> Result<BasisValues> {
        self.eval_with(
            &self.eval.1,
            gpu,
            basis,
            grid,
            sites,
            radii,
            queries,
            capacity,
            entries,
        )
    }

    /// phi_S at `num_queries` points into `entries` with every element in its own slot
    /// (slot k of a query = element k, phi 0 where it does not count; `capacity` = the
    /// number of elements; `grid` only fills the bindings, phi_S needs none), for the
    /// gather estimator's dense rows
    /// (wgsl/basis_eval.wgsl `shepard_dense_main`); phi is the same as
    /// [`BasisEvaluator::evaluate_into`]'s.
    pub fn evaluate_shepard_dense_into(
        &self,
        gpu: &Gpu,
        grid: &SupportGrid,
        sites: &Sites,
        radii: &Radii,
        queries: (&wgpu::Buffer, u32),
        entries: &wgpu::Buffer,
    ) -> Result<BasisValues> {
        // Made on first use (only phi_S's gather needs it; made once per device).
        self.eval_with(
            &self.eval.0.kernel(gpu, "shepard_dense_main"),
            gpu,
            Basis::Shepard,
            grid,
            sites,
            radii,
            queries,
            sites.count,
            entries,
        )
    }

    #[allow(
        clippy::too_many_arguments,
        reason = "the evaluation's inputs, named apart"
    )]
    fn eval_with(
        &self,
        kernel: &Kernel,
        gpu: &Gpu,
        basis: Basis,
        grid: &SupportGrid,
        sites: &Sites,
        radii: &Radii,
        (queries, num_queries): (&wgpu::Buffer, u32),
        capacity: u32,
        entries: &wgpu::Buffer,
    ) -> Result<BasisValues> {
        let capacity = capacity.max(1);
        let needed = num_queries as u64 * capacity as u64 * 8;
        if entries.size() < needed {
            return Err(Error::Gpu(format!(
                "basis entries: {} bytes for {num_queries} queries x {capacity} entries, which need {needed}",
                entries.size()
            )));
        }
        let entries = entries.clone();
        let counts = gpu.storage("basis counts", num_queries as u64 * 4)?;
        let params = gpu.uniform(
            "basis eval params",
            &EvalParams {
                num_queries,
                num_elements: sites.count,
                basis: basis as u32,
                capacity,
            },
        );
        let stage = &self.eval.0;
        let [a, b, c] = grid.bindings();
        let bg = stage.bind(
            gpu,
            &[
                a,
                b,
                c,
                ("params", params.as_entire_binding()),
                ("elements", sites.buffer.as_entire_binding()),
                ("radii", radii.buffer.as_entire_binding()),
                ("queries", queries.as_entire_binding()),
                ("entries", entries.as_entire_binding()),
                ("counts", counts.as_entire_binding()),
            ],
        )?;
        let mut enc = gpu.encoder("basis eval");
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            kernel.dispatch(
                &mut pass,
                &bg,
                num_queries.div_ceil(64),
                gpu.limits.max_compute_workgroups_per_dimension,
            );
        }
        gpu.submit(enc);
        Ok(BasisValues {
            capacity,
            entries,
            counts,
        })
    }
}
