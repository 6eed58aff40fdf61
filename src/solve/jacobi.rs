//! The Jacobi / Neumann iteration lambda <- epsilon + R lambda (method.md M5):
//! wgsl/jacobi.wgsl over the bands of the dense transfer matrix (wgsl/jacobi_sparse.wgsl
//! over the gather's sparse rows), from lambda = epsilon, until the largest relative change
//! is below the tolerance or the iteration limit, by default with Chebyshev's acceleration
//! ([`Iteration`]). The stop is decided on the GPU (wgsl/jacobi_gate.wgsl after every
//! step), so the host never waits between iterations: it reads each batch's state while the
//! next batch runs.

use super::centroids::Sites;
use super::emission::EmissionVector;
use super::transfer::{DenseTransfer, SparseTransfer};
use crate::gpu::Gpu;
use crate::gpu::kernel::{self, Stage};
use crate::{Error, Result};
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// Keep in sync with wgsl/jacobi.wgsl `JacobiParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct JacobiParams {
    count: u32,
    first_row: u32,
    rows: u32,
    kernel_scale: f32,
}

/// Keep in sync with wgsl/jacobi_sparse.wgsl `SparseParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct SparseParams {
    count: u32,
    rays_per_receiver: u32,
    first_row: u32,
    rows: u32,
    kernel_scale: f32,
    pad: [u32; 3],
}
const _: () = assert!(std::mem::size_of::<SparseParams>() == 32);

/// The system's right-hand side in the basis: epsilon as coefficients, and the factor
/// applied to row i of R (src/solve/integrals.rs: 1 for the partitions of unity, the
/// value-to-coefficient factor a_i / w_i for phi_G).
pub struct Rhs {
    /// `[f32; 4]` per element.
    pub epsilon: wgpu::Buffer,
    /// `f32` per element.
    pub row_scale: wgpu::Buffer,
}

impl Rhs {
    /// epsilon as it is, every row factor 1: the partitions of unity, whose values at the
    /// centroids are their coefficients.
    pub fn unscaled(gpu: &Gpu, emission: &EmissionVector, n: u32) -> Result<Rhs> {
        Ok(Rhs {
            epsilon: emission.epsilon.clone(),
            row_scale: gpu.storage_init("row scale", &vec![1.0f32; n as usize])?,
        })
    }
}

/// Either estimator's matrix.
#[derive(Clone, Copy)]
pub enum Transfer<'a> {
    Dense(&'a DenseTransfer),
    Sparse(&'a SparseTransfer),
}

/// method.md M1: the physical transfer rho/pi, or the paper's rho/(2 pi).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum TransportKernel {
    Physical,
    Paper,
}

impl TransportKernel {
    pub fn scale(self) -> f32 {
        match self {
            TransportKernel::Physical => 1.0,
            TransportKernel::Paper => 0.5,
        }
    }
}

/// How the iteration steps (`--iteration`): the same fixed point and stopping rule either
/// way.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Iteration {
    /// Chebyshev's semi-iterative acceleration of the Jacobi steps, with sigma (the
    /// interval [-sigma, sigma] it takes R's eigenvalues in) chosen adaptively on the GPU
    /// (wgsl/jacobi_gate.wgsl has the method): six plain steps, whose largest relative
    /// residual's rate of fall over the last two estimates R's spectral radius (at most the
    /// largest row sum of |R|), then lambda_{k+1} = lambda_{k-1} + omega_{k+1} (epsilon +
    /// R lambda_k - lambda_{k-1}) with Chebyshev's weights, sigma raised (and the weights
    /// restarted) where the residuals fall more slowly than it predicts, and plain steps
    /// again from a relative residual 8 times the run's smallest (the guard against a
    /// spectrum off the real axis). BENCHMARKS.md "Chebyshev's acceleration" has what it
    /// saves.
    #[default]
    Chebyshev,
    /// The plain Jacobi / Neumann steps of method.md M5 (`gpurad validate`'s).
    Jacobi,
}

impl Iteration {
    pub const DEFAULT: Iteration = Iteration::Chebyshev;
}

/// Where the iteration stops, and how it steps.
#[derive(Debug, Clone, Copy)]
pub struct Stopping {
    /// The largest relative change of an element's value at which it stops.
    pub tolerance: f32,
    pub max_iterations: u32,
    pub iteration: Iteration,
}

/// The result: lambda per element (`[f32; 4]`, rgb), with how it got there.
pub struct Solution {
    pub lambda: wgpu::Buffer,
    pub iterations: u32,
    /// Largest relative change in the last iteration.
    pub relative_change: f32,
    /// Largest |epsilon + R lambda - lambda| over elements and channels, at the lambda the
    /// last iteration started from (for the plain steps lambda' - lambda).
    pub residual: f32,
    /// The Chebyshev acceleration's last sigma (its estimate of R's spectral radius); 0
    /// where the steps were plain throughout ([`Iteration::Jacobi`], no interreflection,
    /// or a stop before the first run).
    pub sigma: f32,
    /// Runs restarted with a raised sigma.
    pub restarts: u32,
    /// The largest row sum of |R| over the max-albedo channel (a bound on R's spectral
    /// radius, as R >= 0), capped at 0.999, from the first step; 0 with plain steps.
    pub bound: f32,
    /// Whether the acceleration's guard ended it (the steps after it plain).
    pub fell_back: bool,
}

/// Rows per workgroup of the iteration, so also per entry of its change buffer:
/// wgsl/jacobi.wgsl shares each dense row among 8 invocations (8 rows a workgroup),
/// wgsl/jacobi_sparse.wgsl gives each sparse row one (64 a workgroup).
fn rows_per_group(transfer: Transfer<'_>) -> u32 {
    match transfer {
        Transfer::Dense(_) => 8,
        Transfer::Sparse(_) => 64,
    }
}

/// Iterations recorded per submission. The GPU decides where the iteration stops
/// (wgsl/jacobi_gate.wgsl), so the batch only bounds a submission's length and how many
/// empty steps follow the last one run; the host reads each batch's state while the next
/// runs.
const BATCH: u32 = 8;

/// The bytes of R each band's step reads (one dispatch of the iteration per band, in
/// `step_groups`' order).
fn band_bytes(transfer: Transfer<'_>) -> Vec<u64> {
    match transfer {
        Transfer::Dense(t) => t.bands.iter().map(|b| b.buffer.size()).collect(),
        Transfer::Sparse(t) => t
            .chunks
            .iter()
            .map(|c| c.entries.size() + c.spans.size())
            .collect(),
    }
}

/// Whether a submission holding `bytes` of R takes a band of `band` more under `cap`:
/// always its first band, however large.
fn has_room(bytes: u64, band: u64, cap: u64) -> bool {
    bytes == 0 || bytes + band <= cap
}

/// Keep in sync with wgsl/jacobi_gate.wgsl `GateParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct GateParams {
    entries: u32,
    bands: u32,
    tolerance: f32,
    /// 1: [`Iteration::Chebyshev`].
    accelerate: u32,
}

/// Keep in sync with wgsl/shared/changes.wgsl `JacobiState` (the gate writes it, the
/// steps read `omega`; all zero: before the first step, every step plain).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
struct JacobiState {
    iterations: u32,
    /// 0 running, 1 converged, 2 a value was not finite.
    stop: u32,
    relative_change: f32,
    residual: f32,
    sigma: f32,
    omega: f32,
    best_change: f32,
    run_start: u32,
    run_change: f32,
    bound: f32,
    restarts: u32,
    /// FELL_BACK (1) | RESTART (2).
    flags: u32,
    early_change: f32,
}
const _: () = assert!(std::mem::size_of::<JacobiState>() == 52);

/// wgsl/shared/changes.wgsl `FELL_BACK`.
const FELL_BACK: u32 = 1;

/// Bytes of one workgroup's report in the steps' `changes` (wgsl/shared/changes.wgsl
/// `step_change`: relative change, residual, row bound, relative residual).
const CHANGE_BYTES: u64 = 16;

pub struct Jacobi {
    stage: Arc<Stage>,
    kernel: kernel::Kernel,
    sparse_stage: Arc<Stage>,
    sparse: kernel::Kernel,
    gate_stage: Arc<Stage>,
    gate: kernel::Kernel,
}

impl Jacobi {
    pub fn new(gpu: &Gpu) -> Result<Jacobi> {
        let stage = Stage::new(gpu, "jacobi.wgsl")?;
        let sparse_stage = Stage::new(gpu, "jacobi_sparse.wgsl")?;
        let gate_stage = Stage::new(gpu, "jacobi_gate.wgsl")?;
        Ok(Jacobi {
            gate: gate_stage.kernel(gpu, "gate_main"),
            gate_stage,
            kernel: stage.kernel(gpu, "jacobi_main"),
            stage,
            sparse: sparse_stage.kernel(gpu, "jacobi_main"),
            sparse_stage,
        })
    }

    /// The bind groups (with workgroup counts) of one iteration step lambda_out <-
    /// epsilon + R lambda_in over every band or chunk of `transfer`.
    #[allow(clippy::too_many_arguments, reason = "the step's buffers, named apart")]
    fn step_groups(
        &self,
        gpu: &Gpu,
        sites: &Sites,
        transfer: Transfer<'_>,
        rhs: &Rhs,
        kernel: TransportKernel,
        lambda_in: &wgpu::Buffer,
        lambda_out: &wgpu::Buffer,
        (changes, state): (&wgpu::Buffer, &wgpu::Buffer),
    ) -> Result<Vec<(wgpu::BindGroup, u32)>> {
        let n = sites.count;
        let mut g = Vec::new();
        match transfer {
            Transfer::Dense(t) => {
                for band in &t.bands {
                    let params = gpu.uniform(
                        "jacobi params",
                        &JacobiParams {
                            count: n,
                            first_row: band.first_row,
                            rows: band.rows,
                            kernel_scale: kernel.scale(),
                        },
                    );
                    let bg = self.stage.bind(
                        gpu,
                        &[
                            ("params", params.as_entire_binding()),
                            ("sites", sites.buffer.as_entire_binding()),
                            ("g", band.buffer.as_entire_binding()),
                            ("epsilon", rhs.epsilon.as_entire_binding()),
                            ("row_scale", rhs.row_scale.as_entire_binding()),
                            ("lambda_in", lambda_in.as_entire_binding()),
                            ("lambda_out", lambda_out.as_entire_binding()),
                            ("changes", changes.as_entire_binding()),
                            ("state", state.as_entire_binding()),
                        ],
                    )?;
                    g.push((bg, band.rows.div_ceil(rows_per_group(transfer))));
                }
            }
            Transfer::Sparse(t) => {
                for chunk in &t.chunks {
                    let params = gpu.uniform(
                        "sparse jacobi params",
                        &SparseParams {
                            count: n,
                            rays_per_receiver: t.rays_per_receiver,
                            first_row: chunk.first_row,
                            rows: chunk.rows,
                            kernel_scale: kernel.scale(),
                            pad: [0; 3],
                        },
                    );
                    let bg = self.sparse_stage.bind(
                        gpu,
                        &[
                            ("params", params.as_entire_binding()),
                            ("sites", sites.buffer.as_entire_binding()),
                            ("entries", chunk.entries.as_entire_binding()),
                            ("spans", chunk.spans.as_entire_binding()),
                            ("epsilon", rhs.epsilon.as_entire_binding()),
                            ("row_scale", rhs.row_scale.as_entire_binding()),
                            ("lambda_in", lambda_in.as_entire_binding()),
                            ("lambda_out", lambda_out.as_entire_binding()),
                            ("changes", changes.as_entire_binding()),
                            ("state", state.as_entire_binding()),
                        ],
                    )?;
                    g.push((bg, chunk.rows.div_ceil(rows_per_group(transfer))));
                }
            }
        }
        Ok(g)
    }

    fn step_kernel(&self, transfer: Transfer<'_>) -> &kernel::Kernel {
        match transfer {
            Transfer::Dense(_) => &self.kernel,
            Transfer::Sparse(_) => &self.sparse,
        }
    }

    /// y = R x (as one step with epsilon = 0): the transfer applied once to a vector of
    /// coefficients, `[f32; 4]` per element (the once-scattered light of a source x).
    pub fn apply(
        &self,
        gpu: &Gpu,
        sites: &Sites,
        transfer: Transfer<'_>,
        row_scale: &wgpu::Buffer,
        kernel: TransportKernel,
        x: &wgpu::Buffer,
    ) -> Result<wgpu::Buffer> {
        let n = sites.count;
        let zero = Rhs {
            epsilon: gpu.storage("zero epsilon", n as u64 * 16)?,
            row_scale: row_scale.clone(),
        };
        let y = gpu.storage("transfer applied", n as u64 * 16)?;
        let changes = gpu.storage(
            "apply changes",
            n.div_ceil(rows_per_group(transfer)) as u64 * CHANGE_BYTES,
        )?;
        // All zero: omega 0, a plain step.
        let state = gpu.storage_init("apply state", &[JacobiState::default()])?;
        let groups = self.step_groups(
            gpu,
            sites,
            transfer,
            &zero,
            kernel,
            x,
            &y,
            (&changes, &state),
        )?;
        let step = self.step_kernel(transfer);
        // Bands packed into submissions of at most `gpu.caps.transfer_bytes` of R (at least
        // one band each), as the iteration packs them.
        let band_bytes = band_bytes(transfer);
        let mut next = 0;
        while next < groups.len() {
            let mut enc = gpu.encoder("apply transfer");
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                let mut bytes = 0u64;
                while next < groups.len()
                    && has_room(bytes, band_bytes[next], gpu.caps.transfer_bytes)
                {
                    bytes += band_bytes[next];
                    let (bg, count) = &groups[next];
                    step.dispatch(
                        &mut pass,
                        bg,
                        *count,
                        gpu.limits.max_compute_workgroups_per_dimension,
                    );
                    next += 1;
                }
            }
            gpu.submit(enc);
        }
        Ok(y)
    }

    #[allow(
        clippy::too_many_arguments,
        reason = "the iteration's inputs, named apart"
    )]
    pub fn solve(
        &self,
        gpu: &Gpu,
        sites: &Sites,
        transfer: Transfer<'_>,
        rhs: &Rhs,
        kernel: TransportKernel,
        tolerance: f32,
        max_iterations: u32,
    ) -> Result<Solution> {
        let stop = Stopping {
            tolerance,
            max_iterations,
            iteration: Iteration::DEFAULT,
        };
        self.solve_from(gpu, sites, transfer, rhs, kernel, stop, None)
    }

    /// [`Jacobi::solve`] from `start` (`[f32; 4]` per element) instead of lambda = epsilon:
    /// relighting starts from the last frame's solution, which is near the new one when the
    /// lights move a little. The fixed point, and so the stopping rule, is the same. And
    /// `stop` says how it steps, where [`Jacobi::solve`] takes the default.
    #[allow(
        clippy::too_many_arguments,
        reason = "the iteration's inputs, named apart"
    )]
    pub fn solve_from(
        &self,
        gpu: &Gpu,
        sites: &Sites,
        transfer: Transfer<'_>,
        rhs: &Rhs,
        kernel: TransportKernel,
        stop: Stopping,
        start: Option<&wgpu::Buffer>,
    ) -> Result<Solution> {
        let Stopping {
            tolerance,
            max_iterations,
            iteration,
        } = stop;
        let n = sites.count;
        let groups_total = n.div_ceil(rows_per_group(transfer));
        let lambda = [
            gpu.storage("lambda a", n as u64 * 16)?,
            gpu.storage("lambda b", n as u64 * 16)?,
        ];
        let changes = gpu.storage("iteration changes", groups_total as u64 * CHANGE_BYTES)?;
        let state = gpu.storage_init("jacobi state", &[JacobiState::default()])?;
        let mut enc = gpu.encoder("jacobi start");
        enc.copy_buffer_to_buffer(
            start.unwrap_or(&rhs.epsilon),
            0,
            &lambda[0],
            0,
            n as u64 * 16,
        );
        gpu.submit(enc);
        // Bind groups per band and direction: [from a, from b].
        let groups = [
            self.step_groups(
                gpu,
                sites,
                transfer,
                rhs,
                kernel,
                &lambda[0],
                &lambda[1],
                (&changes, &state),
            )?,
            self.step_groups(
                gpu,
                sites,
                transfer,
                rhs,
                kernel,
                &lambda[1],
                &lambda[0],
                (&changes, &state),
            )?,
        ];
        let step = self.step_kernel(transfer);
        let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
        // The steps' dispatch sizes, which the gate zeroes once the iteration stops.
        let sizes: Vec<[u32; 4]> = groups[0]
            .iter()
            .map(|(_, g)| {
                let [x, y, z] = kernel::indirect_size(*g, max_dim);
                [x, y, z, 0]
            })
            .collect();
        let args = gpu.indirect_init("jacobi step sizes", &sizes);
        let gate_params = gpu.uniform(
            "jacobi gate params",
            &GateParams {
                entries: groups_total,
                bands: sizes.len() as u32,
                tolerance,
                accelerate: (iteration == Iteration::Chebyshev) as u32,
            },
        );
        let gate_bg = self.gate_stage.bind(
            gpu,
            &[
                ("params", gate_params.as_entire_binding()),
                ("changes", changes.as_entire_binding()),
                ("state", state.as_entire_binding()),
                ("args", args.as_entire_binding()),
            ],
        )?;
        let read_state = |pending: crate::gpu::buffers::PendingRead| -> Result<JacobiState> {
            Ok(bytemuck::pod_read_unaligned(&pending.wait(gpu)?))
        };
        // Submit batch after batch, reading each one's state while the next runs: the
        // device never waits for the host, and the steps recorded past the stop run empty.
        // A batch holds at most BATCH iterations and, past its first band step, no more
        // than `gpu.caps.transfer_bytes` of R (src/gpu/submit.rs: a watchdog-sized
        // submission), so a large R is iterated a band or a few at a time.
        let band_bytes = band_bytes(transfer);
        let bands = band_bytes.len();
        if bands == 0 {
            return Err(Error::Gpu("jacobi: the transfer has no rows".into()));
        }
        let mut recorded = 0u32;
        let mut band = 0usize;
        let mut from = 0usize;
        let mut in_flight = None;
        let last = loop {
            let mut enc = gpu.encoder("jacobi");
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                let (mut bytes, mut iterations) = (0u64, 0u32);
                loop {
                    if !has_room(bytes, band_bytes[band], gpu.caps.transfer_bytes) {
                        break;
                    }
                    bytes += band_bytes[band];
                    step.dispatch_indirect(
                        &mut pass,
                        &groups[from][band].0,
                        &args,
                        band as u64 * 16,
                    );
                    band += 1;
                    if band == bands {
                        self.gate.dispatch(&mut pass, &gate_bg, 1, max_dim);
                        from = 1 - from;
                        band = 0;
                        recorded += 1;
                        iterations += 1;
                        if recorded >= max_iterations.max(1) || iterations == BATCH {
                            break;
                        }
                    }
                }
            }
            let staged = gpu.stage_read(
                &mut enc,
                &state,
                0,
                std::mem::size_of::<JacobiState>() as u64,
            );
            let pending = staged.map(gpu.submit(enc));
            let before = in_flight.replace(pending);
            let stopped = match before {
                Some(p) => {
                    let s = read_state(p)?;
                    (s.stop != 0).then_some(s)
                }
                None => None,
            };
            if let Some(s) = stopped {
                break s;
            }
            if recorded >= max_iterations.max(1) && band == 0 {
                break read_state(in_flight.take().expect("a batch was submitted"))?;
            }
        };
        let done = last.iterations;
        if last.stop == 2 {
            return Err(Error::Gpu(format!(
                "the iteration diverged after {done} iterations: the transfer's row sums exceed 1 \
                 (an albedo at or above 1, or overlapping unnormalised elements such as phi_G \
                 in a closed scene)"
            )));
        }
        // Iteration k (from 0) reads lambda[k % 2]: after `done` of them the result is in
        // lambda[done % 2].
        let [a, b] = lambda;
        Ok(Solution {
            lambda: if done.is_multiple_of(2) { a } else { b },
            iterations: done,
            relative_change: last.relative_change,
            residual: last.residual,
            sigma: last.sigma,
            restarts: last.restarts,
            bound: last.bound,
            fell_back: last.flags & FELL_BACK != 0,
        })
    }
}
