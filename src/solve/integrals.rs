//! Element integrals and basis sums (method.md M4, M5): wgsl/element_sums.wgsl and
//! wgsl/scale_rows.wgsl, over basis values from wgsl/basis_eval.wgsl.
//!
//! | pass | reads | writes |
//! |---|---|---|
//! | centroids.wgsl `sample_main` | cdf, the scene | query points (area-uniform, a batch) |
//! | basis_eval.wgsl | support grid, sites, radii, query points | entries, counts |
//! | element_sums.wgsl `accumulate_main` | entries, counts | sums of phi and of shares (fixed point) |
//! | element_sums.wgsl `weights_main` | sums, cdf | weights |
//! | element_sums.wgsl `radius_main` | radii | weights |
//! | element_sums.wgsl `row_scale_main` | sums | share / integral (phi_G) |
//! | scale_rows.wgsl `scale_main` | scale, a vec4 per element | the scaled vector |
//!
//! The pairwise estimator treats element j as a point source of intensity w_j = the
//! integral of phi_j over the surface (paper section VII). The paper estimates it from the
//! radius (pi alpha^2 / m); near edges and corners that estimate is wrong exactly where the
//! transfer is largest (alpha-dot counts centroids of the perpendicular face, so edge
//! elements get small weights while their partition-of-unity share is not small), and the
//! weights do not sum to the area. The default here is the integral itself, by Monte Carlo
//! over area-uniform points: unbiased, and for a partition of unity the weights sum to the
//! covered area.
//!
//! phi_G is not a partition of unity: with m = 10 about 10-20 elements overlap at a point,
//! so values at the centroids are not coefficients. The solve turns a value v_k into the
//! coefficient v_k a_k / w_k, where a_k is the element's share of the area (the integral of
//! phi_k / sum_j phi_j) and w_k its integral: element k then carries the power of the value
//! over its share (a mass-conserving lumping; f = sum_k lambda_k phi_k reproduces a
//! constant where the elements are alike). For phi_L and phi_S, a_k = w_k.

pub use super::bases::Elements;
use super::bases::{Basis, BasisEvaluator};
use super::centroids::CentroidSampler;
use super::emission::EmissionVector;
use super::jacobi::Rhs;
use crate::Result;
use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage};
use crate::gpu_scene::{GpuMaterials, GpuScene};
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// How the pairwise estimator weighs its point sources (method.md M5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum PairwiseWeights {
    /// The integral of phi_j over the surface, by Monte Carlo (the default).
    Integral,
    /// The paper's estimate from the radius: pi alpha^2 / m, or 2 pi alpha^2 for phi_G.
    Radius,
}

/// Keep in sync with wgsl/element_sums.wgsl `SumParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct SumParams {
    num_queries: u32,
    capacity: u32,
    num_elements: u32,
    num_tris: u32,
    total_queries: f32,
    basis: u32,
    neighbors: u32,
    max_radius: f32,
}

/// Area-uniform points per element for the weight integral: each element's support then
/// holds about this many times its overlap count of points (relative noise of a weight
/// about 1 / sqrt(32 x 15), well below the pairwise estimator's own error).
pub const SAMPLES_PER_ELEMENT: u32 = 32;

/// Query points per batch of basis evaluation: bounds the entry lists' memory.
const BATCH_BYTES: u64 = 64 << 20;

pub struct ElementIntegrals {
    sums: Arc<Stage>,
    accumulate: Kernel,
    weights: Kernel,
    radius: Kernel,
    row_scale: Kernel,
    scale_stage: Arc<Stage>,
    scale: Kernel,
}

/// What the integration gives, `f32` per element.
pub struct Integrals {
    /// w_k = the integral of phi_k over the surface.
    pub weights: wgpu::Buffer,
    /// a_k / w_k for phi_G (a_k: the element's share of the area, the integral of
    /// phi_k / sum_j phi_j); 1 for the partitions of unity.
    pub row_scale: wgpu::Buffer,
}

fn ones(gpu: &Gpu, n: u32) -> Result<wgpu::Buffer> {
    gpu.storage_init("row scale", &vec![1.0f32; n as usize])
}

impl ElementIntegrals {
    pub fn new(gpu: &Gpu) -> Result<ElementIntegrals> {
        let sums = Stage::new(gpu, "element_sums.wgsl")?;
        let scale_stage = Stage::new(gpu, "scale_rows.wgsl")?;
        Ok(ElementIntegrals {
            accumulate: sums.kernel(gpu, "accumulate_main"),
            weights: sums.kernel(gpu, "weights_main"),
            radius: sums.kernel(gpu, "radius_main"),
            row_scale: sums.kernel(gpu, "row_scale_main"),
            sums,
            scale: scale_stage.kernel(gpu, "scale_main"),
            scale_stage,
        })
    }

    fn capacity(e: &Elements<'_>) -> u32 {
        e.basis.capacity(e.neighbors, e.sites.count)
    }

    #[allow(clippy::too_many_arguments, reason = "the pass's buffers, named apart")]
    fn bind(
        &self,
        gpu: &Gpu,
        params: &SumParams,
        entries: &wgpu::Buffer,
        counts: &wgpu::Buffer,
        sums: &wgpu::Buffer,
        cdf: &wgpu::Buffer,
        radii: &wgpu::Buffer,
        out: &wgpu::Buffer,
    ) -> Result<wgpu::BindGroup> {
        let params = gpu.uniform("element sums params", params);
        self.sums.bind(
            gpu,
            &[
                ("params", params.as_entire_binding()),
                ("entries", entries.as_entire_binding()),
                ("counts", counts.as_entire_binding()),
                ("sums", sums.as_entire_binding()),
                ("cdf", cdf.as_entire_binding()),
                ("radii", radii.as_entire_binding()),
                ("out", out.as_entire_binding()),
            ],
        )
    }

    /// The paper's point-source intensities from the radii: pi alpha^2 / m, or
    /// 2 pi alpha^2 for phi_G (`f32` per element).
    pub fn radius_weights(&self, gpu: &Gpu, e: &Elements<'_>) -> Result<wgpu::Buffer> {
        let n = e.sites.count;
        let out = gpu.storage("element weights", n as u64 * 4)?;
        let none = gpu.storage("no entries", 16)?;
        let (sums, cdf) = (gpu.storage("no sums", 16)?, gpu.storage("no cdf", 16)?);
        let params = self.params(e, 0, 1, 0.0);
        let bg = self.bind(
            gpu,
            &params,
            &none,
            &none,
            &sums,
            &cdf,
            &e.radii.buffer,
            &out,
        )?;
        self.radius.submit(gpu, &bg, n.div_ceil(64));
        Ok(out)
    }

    fn params(&self, e: &Elements<'_>, capacity: u32, num_tris: u32, total: f32) -> SumParams {
        SumParams {
            num_queries: 0,
            capacity,
            num_elements: e.sites.count,
            num_tris,
            total_queries: total,
            basis: e.basis as u32,
            neighbors: e.neighbors,
            max_radius: e.max_radius,
        }
    }

    /// The integral of every phi_k over the surface and, for phi_G, the factor from values
    /// to coefficients: Monte Carlo over `samples_per_element` x n area-uniform points from
    /// `seed`, in batches whose basis values fit the binding limit.
    #[allow(clippy::too_many_arguments, reason = "the stage's inputs, named apart")]
    pub fn integrate(
        &self,
        gpu: &Gpu,
        sampler: &CentroidSampler,
        evaluator: &BasisEvaluator,
        scene: &GpuScene,
        mats: &GpuMaterials,
        e: &Elements<'_>,
        samples_per_element: u32,
        seed: u32,
    ) -> Result<Integrals> {
        let n = e.sites.count;
        let weights = gpu.storage("element weights", n as u64 * 4)?;
        let sums = gpu.storage("element sums", n as u64 * 16)?;
        let capacity = Self::capacity(e);
        let cdf = sampler.cumulative_area(gpu, scene, mats)?;
        let total = n as u64 * samples_per_element.max(1) as u64;
        let mut params = self.params(e, capacity, scene.num_tris, total as f32);
        let per_batch =
            (BATCH_BYTES.min(gpu.max_binding_bytes()) / (capacity as u64 * 8)).clamp(64, 1 << 20);
        let mut done = 0u64;
        let mut batch = 0u32;
        while done < total {
            let count = per_batch.min(total - done) as u32;
            // Each batch its own stream of points, apart from the centroids' own.
            let points =
                sampler.sample_with(gpu, scene, mats, &cdf, count, batch_seed(seed, batch))?;
            let values = evaluator.evaluate(
                gpu,
                e.basis,
                e.support_grid,
                e.sites,
                e.radii,
                &points.buffer,
                count,
                capacity,
            )?;
            params.num_queries = count;
            let bg = self.bind(
                gpu,
                &params,
                &values.entries,
                &values.counts,
                &sums,
                &cdf,
                &e.radii.buffer,
                &weights,
            )?;
            self.accumulate.submit(gpu, &bg, count.div_ceil(64));
            done += count as u64;
            batch += 1;
        }
        let none = gpu.storage("no entries", 16)?;
        let bg = self.bind(
            gpu,
            &params,
            &none,
            &none,
            &sums,
            &cdf,
            &e.radii.buffer,
            &weights,
        )?;
        self.weights.submit(gpu, &bg, n.div_ceil(64));
        let row_scale = if e.basis == Basis::Gaussian {
            let out = gpu.storage("row scale", n as u64 * 4)?;
            let bg = self.bind(
                gpu,
                &params,
                &none,
                &none,
                &sums,
                &cdf,
                &e.radii.buffer,
                &out,
            )?;
            self.row_scale.submit(gpu, &bg, n.div_ceil(64));
            out
        } else {
            ones(gpu, n)?
        };
        Ok(Integrals { weights, row_scale })
    }

    /// The system's right-hand side (src/solve/jacobi.rs `Rhs`): epsilon as it is for the
    /// partitions of unity; for phi_G epsilon and the rows of R times the row scale of
    /// `integrals`.
    pub fn rhs(
        &self,
        gpu: &Gpu,
        basis: Basis,
        integrals: Option<&Integrals>,
        emission: &EmissionVector,
        n: u32,
    ) -> Result<Rhs> {
        match integrals {
            Some(i) if basis == Basis::Gaussian => Ok(Rhs {
                epsilon: self.scale_vec4(gpu, &i.row_scale, &emission.epsilon, n)?,
                row_scale: i.row_scale.clone(),
            }),
            _ => Rhs::unscaled(gpu, emission, n),
        }
    }

    /// `values[k] * scale[k]` for a vec4 per element (the emission vector into coefficients).
    pub fn scale_vec4(
        &self,
        gpu: &Gpu,
        scale: &wgpu::Buffer,
        values: &wgpu::Buffer,
        n: u32,
    ) -> Result<wgpu::Buffer> {
        let scaled = gpu.storage("scaled vector", n as u64 * 16)?;
        let bg = self.scale_stage.bind(
            gpu,
            &[
                ("scale", scale.as_entire_binding()),
                ("values", values.as_entire_binding()),
                ("scaled", scaled.as_entire_binding()),
            ],
        )?;
        self.scale.submit(gpu, &bg, n.div_ceil(64));
        Ok(scaled)
    }
}

/// The seed of batch `b` of integral points, apart from the centroids' stream of `seed`.
fn batch_seed(seed: u32, b: u32) -> u32 {
    (seed ^ 0x9e37_79b9)
        .wrapping_mul(0x85eb_ca6b)
        .wrapping_add(b.wrapping_mul(0xc2b2_ae35))
        | 1
}
