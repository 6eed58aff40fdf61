//! The solved basis at arbitrary surface points, on the GPU: wgsl/basis_eval.wgsl lists the
//! elements covering each point with their phi, wgsl/probe.wgsl folds them with coefficients
//! (`sum_k c_k phi_k` for lambda and for epsilon, `sum_k phi_k` and the covering count).
//! Used by `gpurad validate` (src/validate/probe.rs places its probes on the sphere-disk
//! mesh) and `gpurad bake` (src/bake/, at the baked mesh's vertices).

use super::bases::BasisEvaluator;
use super::centroids::Site;
use super::pipeline::SolvedScene;
use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage};
use crate::{Error, Result};
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// Keep in sync with wgsl/probe.wgsl `ProbeParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct ProbeParams {
    num_queries: u32,
    capacity: u32,
    num_elements: u32,
    pad: u32,
}
const _: () = assert!(std::mem::size_of::<ProbeParams>() == 16);

/// Entry-list bytes per batch of probes (bounds memory for phi_S, whose lists hold all n).
const BATCH_BYTES: u64 = 64 << 20;

/// The basis's values at the probes for one solve.
#[derive(Debug, Clone)]
pub struct ProbeValues {
    /// `sum_k lambda_k phi_k`, the mean of the three channels (the scene is grey).
    pub b: Vec<f64>,
    /// `sum_k epsilon_k phi_k`: the direct component as the basis represents it.
    pub b_direct: Vec<f64>,
    /// `sum_k phi_k` (1 for the partitions of unity phi_L and phi_S).
    pub phi_sum: Vec<f64>,
    /// Elements covering each probe (0: a coverage gap).
    pub counts: Vec<u32>,
    /// Entries kept per probe; a count above it means the list was cut.
    pub capacity: u32,
    /// Largest difference between two channels of `b` (0 for a grey scene up to rounding).
    pub channel_spread: f64,
}

impl ProbeValues {
    pub fn is_gap(&self, k: usize) -> bool {
        self.counts[k] == 0
    }

    /// Probes whose element list was longer than the capacity.
    pub fn truncated(&self) -> usize {
        self.counts.iter().filter(|&&c| c > self.capacity).count()
    }
}

/// The compiled basis evaluation and fold.
pub struct ProbeEvaluator {
    evaluator: BasisEvaluator,
    stage: Arc<Stage>,
    fold: Kernel,
}

impl ProbeEvaluator {
    pub fn new(gpu: &Gpu) -> Result<ProbeEvaluator> {
        let stage = Stage::new(gpu, "probe.wgsl")?;
        Ok(ProbeEvaluator {
            evaluator: BasisEvaluator::new(gpu)?,
            fold: stage.kernel(gpu, "probe_main"),
            stage,
        })
    }

    /// `sum_k c_k phi_k` at every query for `c = lambda` and for `c = epsilon` of `solved`.
    pub fn evaluate(
        &self,
        gpu: &Gpu,
        solved: &SolvedScene,
        queries: &[Site],
    ) -> Result<ProbeValues> {
        self.evaluate_with(gpu, solved, &solved.lambda, queries)
    }

    /// As [`evaluate`](Self::evaluate) with other coefficients in place of lambda
    /// (`[f32; 4]` per element).
    pub fn evaluate_with(
        &self,
        gpu: &Gpu,
        solved: &SolvedScene,
        lambda: &wgpu::Buffer,
        queries: &[Site],
    ) -> Result<ProbeValues> {
        let folded = self.fold(gpu, solved, lambda, &solved.rhs.epsilon, queries)?;
        let capacity = solved
            .basis
            .capacity(solved.neighbors, solved.sites.count)
            .max(1);
        let mut out = ProbeValues {
            b: Vec::with_capacity(queries.len()),
            b_direct: Vec::with_capacity(queries.len()),
            phi_sum: Vec::with_capacity(queries.len()),
            counts: Vec::with_capacity(queries.len()),
            capacity,
            channel_spread: 0.0,
        };
        for f in &folded {
            let (b, d) = (f.value, f.direct);
            let mean = |c: [f32; 4]| (c[0] as f64 + c[1] as f64 + c[2] as f64) / 3.0;
            let spread = (b[0].max(b[1]).max(b[2]) - b[0].min(b[1]).min(b[2])) as f64;
            out.channel_spread = out.channel_spread.max(spread);
            out.b.push(mean(b));
            out.phi_sum.push(b[3] as f64);
            out.b_direct.push(mean(d));
            out.counts.push(d[3] as u32);
        }
        Ok(out)
    }

    /// The raw fold at every query: `sum_k a_k phi_k` and `sum_k b_k phi_k` for two sets of
    /// coefficients (`[f32; 4]` per element; only rgb is folded), with `sum_k phi_k` and the
    /// number of covering elements. Queries use the [`Site`] layout (position and normal).
    pub fn fold(
        &self,
        gpu: &Gpu,
        solved: &SolvedScene,
        a: &wgpu::Buffer,
        b: &wgpu::Buffer,
        queries: &[Site],
    ) -> Result<Vec<Folded>> {
        let n = solved.sites.count;
        let mut out = Vec::with_capacity(queries.len());
        self.batches(gpu, solved, queries, |batch, values| {
            let nq = batch.len() as u32;
            let folded = gpu.storage("probe values", nq as u64 * 32)?;
            let params = gpu.uniform(
                "probe params",
                &ProbeParams {
                    num_queries: nq,
                    capacity: values.capacity,
                    num_elements: n,
                    pad: 0,
                },
            );
            let bg = self.stage.bind(
                gpu,
                &[
                    ("params", params.as_entire_binding()),
                    ("entries", values.entries.as_entire_binding()),
                    ("counts", values.counts.as_entire_binding()),
                    ("lambda", a.as_entire_binding()),
                    ("epsilon", b.as_entire_binding()),
                    ("values", folded.as_entire_binding()),
                ],
            )?;
            self.fold.submit(gpu, &bg, nq.div_ceil(64));
            let v: Vec<[f32; 4]> = gpu.read(&folded, 2 * batch.len())?;
            gpu.wait()?;
            out.extend(v.chunks_exact(2).map(|q| Folded {
                value: q[0],
                direct: q[1],
            }));
            Ok(())
        })?;
        Ok(out)
    }

    /// The basis itself at every query, read back as a sparse matrix (row q: the elements
    /// covering query q with their phi, as wgsl/basis_eval.wgsl lists them and
    /// wgsl/probe.wgsl folds them), for analyses on the host (`gpurad validate`'s best fit,
    /// src/validate/floors.rs). Memory: 8 bytes per covering element per query.
    pub fn matrix(&self, gpu: &Gpu, solved: &SolvedScene, queries: &[Site]) -> Result<BasisMatrix> {
        let n = solved.sites.count;
        let mut m = BasisMatrix {
            offsets: vec![0],
            elements: Vec::new(),
            phi: Vec::new(),
            columns: n as usize,
        };
        self.batches(gpu, solved, queries, |batch, values| {
            let nq = batch.len();
            let cap = values.capacity as usize;
            let counts: Vec<u32> = gpu.read(&values.counts, nq)?;
            let entries: Vec<[u32; 2]> = gpu.read(&values.entries, nq * cap)?;
            for (q, &count) in counts.iter().enumerate() {
                for e in &entries[q * cap..q * cap + (count as usize).min(cap)] {
                    // As wgsl/probe.wgsl: an index past the elements is no element.
                    if e[0] < n {
                        m.elements.push(e[0]);
                        m.phi.push(f32::from_bits(e[1]));
                    }
                }
                m.offsets.push(m.elements.len());
            }
            Ok(())
        })?;
        Ok(m)
    }

    /// Evaluate the basis of `solved` at `queries` in batches that bound the entry lists'
    /// memory, handing each batch and its lists to `each`.
    fn batches(
        &self,
        gpu: &Gpu,
        solved: &SolvedScene,
        queries: &[Site],
        mut each: impl FnMut(&[Site], &super::bases::BasisValues) -> Result<()>,
    ) -> Result<()> {
        let n = solved.sites.count;
        if n == 0 {
            return Err(Error::Gpu(
                "probe evaluation: the solve has no elements".into(),
            ));
        }
        let capacity = solved.basis.capacity(solved.neighbors, n).max(1);
        let per_batch = (BATCH_BYTES.min(gpu.max_binding_bytes()) / (capacity as u64 * 8))
            .clamp(64, 1 << 20) as usize;
        for batch in queries.chunks(per_batch) {
            let qbuf = gpu.storage_init("probe points", batch)?;
            let values = self.evaluator.evaluate(
                gpu,
                solved.basis,
                &solved.support_grid,
                &solved.sites,
                &solved.radii,
                &qbuf,
                batch.len() as u32,
                capacity,
            )?;
            each(batch, &values)?;
        }
        Ok(())
    }
}

/// The basis at a set of points as a sparse matrix in compressed rows ([`ProbeEvaluator::matrix`]).
#[derive(Debug, Clone, Default)]
pub struct BasisMatrix {
    /// Row q's entries are `offsets[q]..offsets[q + 1]` of `elements` and `phi`.
    pub offsets: Vec<usize>,
    pub elements: Vec<u32>,
    pub phi: Vec<f32>,
    /// The number of elements (columns). A row whose list was longer than the evaluation
    /// kept is cut short, as the fold's sums are ([`ProbeValues::truncated`] counts them).
    pub columns: usize,
}

impl BasisMatrix {
    pub fn rows(&self) -> usize {
        self.offsets.len() - 1
    }

    /// `y = Phi x`.
    pub fn apply(&self, x: &[f64]) -> Vec<f64> {
        (0..self.rows())
            .map(|q| {
                (self.offsets[q]..self.offsets[q + 1])
                    .map(|e| self.phi[e] as f64 * x[self.elements[e] as usize])
                    .sum()
            })
            .collect()
    }

    /// `x = Phi^T y`.
    pub fn apply_transposed(&self, y: &[f64]) -> Vec<f64> {
        let mut x = vec![0.0; self.columns];
        for (q, yq) in y.iter().enumerate() {
            for e in self.offsets[q]..self.offsets[q + 1] {
                x[self.elements[e] as usize] += self.phi[e] as f64 * yq;
            }
        }
        x
    }
}

/// One query's fold (wgsl/probe.wgsl `values`): `value` = (sum_k a_k phi_k, sum_k phi_k),
/// `direct` = (sum_k b_k phi_k, the number of covering elements as f32; 0 is a coverage
/// gap, more than the capacity a cut list).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Folded {
    pub value: [f32; 4],
    pub direct: [f32; 4],
}
