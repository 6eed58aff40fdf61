//! The PLOC builder's host side: buffers and the recorded iterations of wgsl/bvh_ploc.wgsl
//! and wgsl/bvh_ploc_state.wgsl. Iterations are recorded in batches with indirect
//! dispatches sized on the GPU; after a batch the host reads the cluster count once, and
//! records another batch only if the tree is not finished (each iteration merges at least
//! the globally closest pair, and in practice about a third of the clusters).

use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage, indirect_size};
use crate::gpu::timer::{GpuTimer, begin_pass};
use crate::{Error, Result};
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// Keep in sync with wgsl/shared/ploc_types.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct PlocParams {
    num_tris: u32,
    node_split: u32,
    radius: u32,
    max_groups_per_dim: u32,
    /// The first cluster of the dispatch: 0, or a range's start (a multiple of BLOCK) when
    /// an iteration runs in ranges.
    first: u32,
    pad: [u32; 3],
}
const _: () = assert!(std::mem::size_of::<PlocParams>() == 32);

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct PlocState {
    count: u32,
    next_count: u32,
    merged: u32,
    new_nodes: u32,
    root_height: u32,
    /// Iterations that merged clusters (wgsl/bvh_ploc_state.wgsl counts them).
    worked: u32,
    pad: [u32; 2],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct PlocArgs {
    clusters: [u32; 3],
    pad0: u32,
    blocks: [u32; 3],
    pad1: u32,
}
const _: () = assert!(std::mem::size_of::<PlocArgs>() == 32);

/// Iterations recorded per batch at most. A batch holds about as many as the clusters left
/// need ([`iterations_left`]), since an iteration recorded after the tree is done still
/// costs its six dispatches (about 75 us each on lavapipe: the Cornell box's 32 triangles
/// need 10 iterations, and a batch of 40 took 18 ms of `bvh: ploc iterations` in `gpurad
/// bench rays`).
const BATCH: u32 = 40;

/// About how many iterations `clusters` clusters take to merge into one: 2 ceil(log2 c).
/// Measured (`gpurad -vv` logs each build's count) 10 for 32 triangles, 24-26 for 1,200,
/// 35 for 9,812, 40 for 20,000, 46 for 100,812 and 61 for 998,412: about right for small
/// trees, short for large ones, whose first iterations over many clusters are submitted
/// one by one anyway; a short batch costs one more readback, each iteration too many six
/// empty dispatches.
fn iterations_left(clusters: u32) -> u32 {
    let log2_ceil = 32 - clusters.max(2).saturating_sub(1).leading_zeros();
    (2 * log2_ceil).max(2)
}
/// Give up (a bug, not a scene) after this many iterations.
const MAX_ITERATIONS: u32 = 4000;
const WG: u32 = 256;
const BLOCK: u32 = 4096;
/// Clusters wgsl/bvh_ploc.wgsl `tail_main` finishes in one workgroup (its `TAIL`).
const TAIL: u32 = 256;

/// The items of `gpu.caps.bvh_items` one cluster of one iteration counts for (see
/// [`Ploc::build`]).
const PLOC_WEIGHT: u64 = 4;

pub struct Ploc {
    stage: Arc<Stage>,
    state_stage: Arc<Stage>,
    init: Kernel,
    nn: Kernel,
    flags: Kernel,
    scan_blocks: Kernel,
    scan_sums: Kernel,
    compact: Kernel,
    tail: Kernel,
    state: Kernel,
}

impl Ploc {
    pub fn new(gpu: &Gpu) -> Result<Ploc> {
        let stage = Stage::new(gpu, "bvh_ploc.wgsl")?;
        let state_stage = Stage::new(gpu, "bvh_ploc_state.wgsl")?;
        Ok(Ploc {
            init: stage.kernel(gpu, "init_main"),
            nn: stage.kernel(gpu, "nn_main"),
            flags: stage.kernel(gpu, "flags_main"),
            scan_blocks: stage.kernel(gpu, "scan_blocks_main"),
            scan_sums: stage.kernel(gpu, "scan_sums_main"),
            compact: stage.kernel(gpu, "compact_main"),
            tail: stage.kernel(gpu, "tail_main"),
            state: state_stage.kernel(gpu, "state_main"),
            stage,
            state_stage,
        })
    }

    /// Build the internal nodes of a tree over `n >= 2` triangles sorted by Morton code
    /// (`values`: triangle index per sorted position) into `nodes` (split at `node_split`).
    /// Submits `enc` (the sort before it) with the passes that start the clustering. Returns
    /// the tree's height (the iterations it took are logged at debug).
    #[allow(
        clippy::too_many_arguments,
        reason = "the build's buffers, named apart"
    )]
    pub fn build(
        &self,
        gpu: &Gpu,
        mut enc: crate::gpu::submit::Encoder,
        mut timer: Option<&mut GpuTimer>,
        positions: &wgpu::Buffer,
        values: &wgpu::Buffer,
        nodes: [&wgpu::Buffer; 2],
        n: u32,
        node_split: u32,
        radius: u32,
    ) -> Result<u32> {
        let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
        let params_from = |first: u32| {
            gpu.uniform(
                "ploc params",
                &PlocParams {
                    num_tris: n,
                    node_split,
                    radius,
                    max_groups_per_dim: max_dim,
                    first,
                    pad: [0; 3],
                },
            )
        };
        let params = params_from(0);
        let nn64 = n as u64;
        let clusters = [
            gpu.storage("ploc clusters a", nn64 * 32)?,
            gpu.storage("ploc clusters b", nn64 * 32)?,
        ];
        let nn = gpu.storage("ploc nearest", nn64 * 4)?;
        let flags = gpu.storage("ploc flags", nn64 * 8)?;
        let block_sums = gpu.storage("ploc block sums", n.div_ceil(BLOCK) as u64 * 8)?;
        let state = gpu.storage_init(
            "ploc state",
            &[PlocState {
                count: n,
                next_count: n,
                merged: 0,
                new_nodes: 0,
                root_height: 0,
                worked: 0,
                pad: [0; 2],
            }],
        )?;
        let args = gpu.indirect_init(
            "ploc dispatch sizes",
            &[PlocArgs {
                clusters: indirect_size(n.div_ceil(WG), max_dim),
                pad0: 0,
                blocks: indirect_size(n.div_ceil(BLOCK), max_dim),
                pad1: 0,
            }],
        );
        // Bind groups for both ping-pong directions: [a -> b, b -> a], with `params`.
        let bind_with = |from: usize, params: &wgpu::Buffer| {
            self.stage.bind(
                gpu,
                &[
                    ("params", params.as_entire_binding()),
                    ("positions", positions.as_entire_binding()),
                    ("values", values.as_entire_binding()),
                    ("clusters_in", clusters[from].as_entire_binding()),
                    ("clusters_out", clusters[1 - from].as_entire_binding()),
                    ("nn", nn.as_entire_binding()),
                    ("flags", flags.as_entire_binding()),
                    ("block_sums", block_sums.as_entire_binding()),
                    ("state", state.as_entire_binding()),
                    ("nodes0", nodes[0].as_entire_binding()),
                    ("nodes1", nodes[1].as_entire_binding()),
                ],
            )
        };
        let bind = |from: usize| bind_with(from, &params);
        // Init writes clusters_out, so it runs with the b -> a group: clusters start in a.
        let groups = [bind(0)?, bind(1)?];
        let state_bg = self.state_stage.bind(
            gpu,
            &[
                ("params", params.as_entire_binding()),
                ("state", state.as_entire_binding()),
                ("args", args.as_entire_binding()),
            ],
        )?;
        gpu.make_room(&mut enc, n as u64, gpu.caps.bvh_items);
        {
            let mut pass = begin_pass(&mut enc, timer.as_deref_mut(), "bvh: ploc init");
            self.init
                .dispatch(&mut pass, &groups[1], n.div_ceil(WG), max_dim);
        }
        // The passes before the iterations in a submission of their own, then batches of
        // iterations of at most `gpu.caps.bvh_items / PLOC_WEIGHT` clusters in all
        // (src/gpu/submit.rs), sized from the count the last batch left: the first
        // iterations, over every triangle, one a submission or, past that many clusters, one
        // in several (ranges); the later ones, on few clusters, about as many as the
        // clusters left need (`iterations_left`), at most BATCH.
        gpu.submit(enc);
        let mut enc = gpu.encoder("ploc");
        let mut clusters = n;
        let mut iterations = 0;
        let mut from = 0usize;
        // Whether the last batch began at TAIL clusters or fewer, so that its tail pass
        // (wgsl/bvh_ploc.wgsl `tail_main`) had to finish the tree.
        let mut tail_ran;
        loop {
            // A cluster's share of an iteration (the window search, the flags, the scans and
            // the move) costs about three times an item of the other build passes (lavapipe,
            // 2.3M triangles: 1.2 s for one iteration against 0.39 s for a pass over 2^21
            // items), so it counts as PLOC_WEIGHT items of `gpu.caps.bvh_items`.
            let room = (gpu.caps.bvh_items / PLOC_WEIGHT).max(1);
            if clusters as u64 > room {
                tail_ran = false;
                // One iteration over more clusters than a submission may hold: its passes in
                // ranges of whole scan blocks, a submission each, in the order the passes
                // need (every nearest neighbour before any flag, every block's scan before
                // the totals, the totals before any move).
                drop(enc);
                let ranged = crate::gpu::submit::ranges_aligned(clusters, room, BLOCK)
                    .map(|(first, len)| Ok((bind_with(from, &params_from(first))?, len)))
                    .collect::<Result<Vec<(wgpu::BindGroup, u32)>>>()?;
                let mut run = |passes: &[(&Kernel, u32)], whole: Option<&wgpu::BindGroup>| {
                    let each: Vec<(&wgpu::BindGroup, u32)> = match whole {
                        Some(bg) => vec![(bg, 1)],
                        None => ranged.iter().map(|(bg, len)| (bg, *len)).collect(),
                    };
                    for (bg, len) in each {
                        let mut enc = gpu.encoder("ploc");
                        {
                            let mut pass =
                                begin_pass(&mut enc, timer.as_deref_mut(), "bvh: ploc iterations");
                            for &(k, per_group) in passes {
                                k.dispatch(&mut pass, bg, len.div_ceil(per_group), max_dim);
                            }
                        }
                        gpu.submit(enc);
                    }
                };
                run(&[(&self.nn, WG)], None);
                run(&[(&self.flags, WG), (&self.scan_blocks, BLOCK)], None);
                run(&[(&self.scan_sums, 1)], Some(&groups[from]));
                run(&[(&self.compact, WG)], None);
                run(&[(&self.state, 1)], Some(&state_bg));
                from = 1 - from;
                iterations += 1;
            } else {
                // Iterations until about TAIL clusters are left, then the tail pass, which
                // finishes the tree from there (or does nothing while more are left).
                tail_ran = clusters <= TAIL;
                let batch = if tail_ran {
                    0
                } else {
                    let to_tail = iterations_left(clusters).saturating_sub(iterations_left(TAIL));
                    (room / clusters.max(1) as u64).clamp(1, BATCH.min(to_tail.max(1)) as u64)
                        as u32
                };
                {
                    let mut pass =
                        begin_pass(&mut enc, timer.as_deref_mut(), "bvh: ploc iterations");
                    for _ in 0..batch {
                        let bg = &groups[from];
                        for (k, offset) in
                            [(&self.nn, 0), (&self.flags, 0), (&self.scan_blocks, 16)]
                        {
                            k.dispatch_indirect(&mut pass, bg, &args, offset);
                        }
                        self.scan_sums.dispatch(&mut pass, bg, 1, max_dim);
                        self.compact.dispatch_indirect(&mut pass, bg, &args, 0);
                        self.state.dispatch(&mut pass, &state_bg, 1, max_dim);
                        from = 1 - from;
                    }
                    self.tail.dispatch(&mut pass, &groups[from], 1, max_dim);
                }
                gpu.submit(enc);
                iterations += batch;
            }
            let s: Vec<PlocState> = gpu.read(&state, 1)?;
            let before = clusters;
            clusters = s[0].count;
            if s[0].count > 1 && tail_ran {
                return Err(Error::Gpu(format!(
                    "PLOC's last iterations left {} of {before} clusters unmerged",
                    s[0].count
                )));
            }
            if s[0].count <= 1 {
                if s[0].merged + 1 != n {
                    return Err(Error::Gpu(format!(
                        "PLOC finished with {} nodes for {n} triangles",
                        s[0].merged
                    )));
                }
                log::debug!(
                    "PLOC over {n} items: {} iterations merged, {iterations} recorded",
                    s[0].worked
                );
                return Ok(s[0].root_height);
            }
            if iterations >= MAX_ITERATIONS {
                return Err(Error::Gpu(format!(
                    "PLOC did not converge: {} clusters left after {iterations} iterations",
                    s[0].count
                )));
            }
            enc = gpu.encoder("ploc");
        }
    }
}
