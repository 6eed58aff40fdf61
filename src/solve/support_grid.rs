//! The uniform grid over element supports (wgsl/support_grid.wgsl builds it,
//! wgsl/shared/support_grid.wgsl reads it): the structure wgsl/basis_eval.wgsl finds the
//! elements at a point through, in place of a walk over the support tree (method.md M6 asks
//! for "a BVH over element supports"; a grid answers the same query with one bucket's list
//! and the wide list).
//!
//! Area-uniform centroids (M3) make the supports about the same size everywhere, so one
//! cell edge serves the whole scene: the mean support radius. A query reads its bucket's and
//! the wide list's spans (four loads) and evaluates the listed elements, a few times those
//! that cover it, where a walk over a BVH of the supports visited about 42 nodes of 8 loads
//! each for 15 boxes (BENCHMARKS.md, "The support grid"). Each element is listed in the
//! cells its support ball meets: about 21.5 u32 items per element.
//!
//! Two cases keep a query's list short where a dense grid would not (BENCHMARKS.md, "The
//! support grid on sparse scenes"): bounds mostly empty (a small object far from the rest)
//! would need more cells than `max_cells`; the cells then keep the mean radius as their
//! edge and share `max_cells` buckets by a hash of the cell, in place of widening until a
//! cell held a whole cluster. And an element whose support spans more than
//! `GRID_WIDE_CELLS` (1024) cells, one far from its neighbours, goes to a wide list that
//! every query reads, in place of filling thousands of cells; the mean that sets the edge
//! leaves out radii past 4 times the plain mean, so such elements do not widen every cell.
//! Both rules hold for dense grids too. A query walks its bucket, then the wide list, each
//! in element order (wgsl/shared/support_grid.wgsl `grid_next`): with no wide element the
//! sums over what it finds are the same whatever the grid's layout; with some, they differ
//! by rounding. Past `WIDE_MAX` wide elements the edge doubles; at the widest edge tried,
//! the list is kept however long (slow, still exact).

use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage};
use crate::{Error, Result};
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// The cell edge over the mean support radius (wgsl/support_grid.wgsl's header has what it
/// trades). Measured on the Cornell box at 12,000 elements (BENCHMARKS.md, "The support
/// grid"): the gather's basis evaluation 257-267 ms at 1 and 248-265 ms at 0.5 (where the
/// cap of 4 n + 4096 cells then widened the edge; since, the cells share buckets instead),
/// against 669-706 ms for the tree walk it
/// replaced; 29 and 48 items an element (each element then listed in every cell of its
/// box; in the cells its ball meets since, 21.5 at 1).
pub const CELL_SCALE: f32 = 1.0;

/// Buckets at most, for `n` elements: where the bounds need more cells than this at the
/// mean radius, the cells share this many buckets by a hash (wgsl/shared/grid_types.wgsl
/// `grid_bucket`): some occupied cells share one (the far-diagonal scene of BENCHMARKS.md's
/// "The support grid on sparse scenes": at most 99 items in a bucket against the box's 65 in
/// a cell). The wide list is one more.
pub const fn max_cells(n: u32) -> u32 {
    let c = 4 * n as u64 + 4096;
    if c > (1 << 23) { 1 << 23 } else { c as u32 }
}

/// The most elements the wide list may hold: each query reads all of them, so past this the
/// edge doubles instead (every ball then spans an eighth of the cells).
pub const WIDE_MAX: u32 = 256;

/// Items per element the memory preflight allows for: at most (2 / CELL_SCALE + 1)^3 = 27
/// cells of a box for supports of the mean radius, more where radii vary; the ball meets
/// fewer (21.5 measured on the Cornell box at 12,000 elements).
pub const ITEMS_PER_ELEMENT: u64 = 32;

/// Bytes the grid holds for `n` elements, as the memory preflight counts them: the header
/// and its counters (272: an offset alignment of 256 apart), the cells' spans, and the
/// items, at most one binding (`max_binding` bytes: the build widens the cells until they
/// fit).
pub const fn grid_bytes(n: u64, max_binding: u64) -> u64 {
    let items = 4 * ITEMS_PER_ELEMENT * n;
    272 + 8
        * (max_cells(if n > u32::MAX as u64 {
            u32::MAX
        } else {
            n as u32
        }) as u64
            + 1)
        + if items < max_binding {
            items
        } else {
            max_binding
        }
}

/// Keep in sync with wgsl/shared/grid_types.wgsl `GridInfo` (48 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GridInfo {
    pub origin: [f32; 3],
    pub inv_cell: f32,
    /// Cells per axis over the supports' bounds.
    pub dims: [u32; 3],
    /// Buckets of the cells' lists (one per cell where `hashed` is 0); the wide list is
    /// bucket `buckets`.
    pub buckets: u32,
    pub cell: f32,
    pub mean_radius: f32,
    /// 1 where cells share buckets by a hash.
    pub hashed: u32,
    pub pad: u32,
}
const _: () = assert!(std::mem::size_of::<GridInfo>() == 48);

/// Keep in sync with wgsl/support_grid.wgsl `GridParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct GridParams {
    count: u32,
    max_cells: u32,
    cell_scale: f32,
    pad: u32,
}

/// The grid on the GPU: its header, each bucket's (first item, count) and the wide list's,
/// and the items.
pub struct SupportGrid {
    pub info: GridInfo,
    /// Items in all (elements listed, each once per cell its ball meets, and the wide ones).
    pub items: u64,
    /// The most items in one bucket: with `wide`, the longest loop of a query.
    pub largest_cell: u32,
    /// Elements in the wide list, which every query reads.
    pub wide: u32,
    info_buf: wgpu::Buffer,
    cells: wgpu::Buffer,
    items_buf: wgpu::Buffer,
}

impl SupportGrid {
    /// Bindings 0-2 of every stage that reads the grid (wgsl/shared/support_grid.wgsl), in
    /// order.
    pub fn bindings(&self) -> [(&'static str, wgpu::BindingResource<'_>); 3] {
        [
            ("grid_info", crate::trace::range(&self.info_buf, 0, 1, 48)),
            ("grid_cells", self.cells.as_entire_binding()),
            ("grid_items", self.items_buf.as_entire_binding()),
        ]
    }

    /// A grid over no supports (phi_S, which visits every element): one empty cell.
    pub fn empty(gpu: &Gpu) -> Result<SupportGrid> {
        let info = GridInfo {
            inv_cell: 1.0,
            dims: [1; 3],
            buckets: 1,
            cell: 1.0,
            ..Default::default()
        };
        Ok(SupportGrid {
            info,
            items: 0,
            largest_cell: 0,
            wide: 0,
            info_buf: gpu.storage_init("support grid info", &[info])?,
            // One empty bucket and an empty wide list.
            cells: gpu.storage("support grid cells", 16)?,
            items_buf: gpu.storage("support grid items", 4)?,
        })
    }

    /// Bytes on the GPU.
    pub fn bytes(&self) -> u64 {
        self.info_buf.size() + self.cells.size() + self.items_buf.size()
    }

    pub fn stats(&self) -> GridStats {
        GridStats {
            dims: self.info.dims,
            buckets: self.info.buckets,
            hashed: self.info.hashed != 0,
            cell: self.info.cell,
            mean_radius: self.info.mean_radius,
            items: self.items,
            largest_cell: self.largest_cell,
            wide: self.wide,
            bytes: self.bytes(),
        }
    }

    /// The buckets' spans (the wide list's last) and the items, downloaded (tests).
    pub fn download(&self, gpu: &Gpu) -> Result<(Vec<[u32; 2]>, Vec<u32>)> {
        Ok((
            gpu.read(&self.cells, self.info.buckets as usize + 1)?,
            gpu.read(&self.items_buf, self.items as usize)?,
        ))
    }
}

/// What `--stats` reports of the grid.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct GridStats {
    pub dims: [u32; 3],
    /// Buckets of the cells' lists, and whether cells share them by a hash (the bounds
    /// would need more than `max_cells` cells).
    pub buckets: u32,
    pub hashed: bool,
    /// The cell's edge and the mean support radius it came from.
    pub cell: f32,
    pub mean_radius: f32,
    /// Elements listed, summed over the buckets, and the most in one bucket.
    pub items: u64,
    pub largest_cell: u32,
    /// Elements in the wide list (read by every query).
    pub wide: u32,
    /// GPU memory of the grid, in bytes.
    pub bytes: u64,
}

/// The compiled passes of wgsl/support_grid.wgsl.
pub struct SupportGridBuilder {
    stage: Arc<Stage>,
    info: Kernel,
    count: Kernel,
    place: Kernel,
    fill: Kernel,
    rank: Kernel,
}

impl SupportGridBuilder {
    pub fn new(gpu: &Gpu) -> Result<SupportGridBuilder> {
        let stage = Stage::new(gpu, "support_grid.wgsl")?;
        Ok(SupportGridBuilder {
            info: stage.kernel(gpu, "info_main"),
            count: stage.kernel(gpu, "count_main"),
            place: stage.kernel(gpu, "place_main"),
            fill: stage.kernel(gpu, "fill_main"),
            rank: stage.kernel(gpu, "rank_main"),
            stage,
        })
    }

    /// The grid over `n` support boxes (`boxes`: wgsl/support_boxes.wgsl's layout, 6 f32
    /// per element). Reads back the header and the item total once, to size the items; where
    /// they would not fit one binding, or the wide list would pass `WIDE_MAX`, the edge
    /// doubles and the grid is made again.
    pub fn build(&self, gpu: &Gpu, boxes: &wgpu::Buffer, n: u32) -> Result<SupportGrid> {
        let mut scale = CELL_SCALE;
        loop {
            // At the widest edge a long wide list is kept (slow, still exact).
            match self.build_at(gpu, boxes, n, scale, scale >= 1024.0)? {
                Some(grid) => return Ok(grid),
                None if scale < 1024.0 => scale *= 2.0,
                None => {
                    return Err(Error::Limits(format!(
                        "the support grid over {n} elements needs more items than one \
                         storage binding holds ({} MiB) even with cells {scale} times the mean support radius",
                        gpu.max_binding_bytes() >> 20
                    )));
                }
            }
        }
    }

    /// One try at `scale`; None where the items would not fit one binding or the wide list
    /// would pass `WIDE_MAX` (unless `last`).
    fn build_at(
        &self,
        gpu: &Gpu,
        boxes: &wgpu::Buffer,
        n: u32,
        scale: f32,
        last: bool,
    ) -> Result<Option<SupportGrid>> {
        let max_cells = max_cells(n);
        let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
        let params = gpu.uniform(
            "support grid params",
            &GridParams {
                count: n,
                max_cells,
                cell_scale: scale,
                pad: 0,
            },
        );
        // The header and, an offset alignment after it, the placement's counters: one
        // buffer, so that the one readback reads both.
        let placed_at = 256u64.max(gpu.limits.min_storage_buffer_offset_alignment as u64);
        let info_buf = gpu.storage("support grid header", placed_at + 16)?;
        // The buckets and, one past them, the wide list.
        let cells = gpu.storage("support grid cells", 8 * (max_cells as u64 + 1))?;
        let cursor = gpu.storage("support grid cursors", 4 * (max_cells as u64 + 1))?;
        let bind = |[items, unsorted, item_cells]: [&wgpu::Buffer; 3]| {
            self.stage.bind(
                gpu,
                &[
                    ("params", params.as_entire_binding()),
                    ("boxes", boxes.as_entire_binding()),
                    ("info", crate::trace::range(&info_buf, 0, 1, 48)),
                    ("cells", cells.as_entire_binding()),
                    ("cursor", cursor.as_entire_binding()),
                    (
                        "placed",
                        crate::trace::range(&info_buf, placed_at / 16, 1, 16),
                    ),
                    ("items", items.as_entire_binding()),
                    ("unsorted", unsorted.as_entire_binding()),
                    ("item_cells", item_cells.as_entire_binding()),
                ],
            )
        };
        let no_items = gpu.storage("support grid items (none yet)", 4)?;
        let bg = bind([&no_items; 3])?;
        let mut enc = gpu.encoder("support grid");
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            self.info.dispatch(&mut pass, &bg, 1, max_dim);
            self.count
                .dispatch(&mut pass, &bg, n.div_ceil(256), max_dim);
            self.place
                .dispatch(&mut pass, &bg, (max_cells + 1).div_ceil(64), max_dim);
        }
        gpu.submit(enc);
        // The one readback: how many items to make room for.
        let header = gpu.read_bytes(&info_buf, 0, placed_at + 16)?;
        let info: GridInfo = bytemuck::pod_read_unaligned(&header[..48]);
        let [total, wrapped, largest, wide]: [u32; 4] =
            bytemuck::pod_read_unaligned(&header[placed_at as usize..]);
        if wrapped != 0 || total as u64 * 4 > gpu.max_binding_bytes() || (wide > WIDE_MAX && !last)
        {
            return Ok(None);
        }
        let items_buf = gpu.storage("support grid items", 4 * total as u64)?;
        let unsorted = gpu.storage("support grid items unsorted", 4 * total as u64)?;
        let item_cells = gpu.storage("support grid items' cells", 4 * total as u64)?;
        let bg = bind([&items_buf, &unsorted, &item_cells])?;
        let mut enc = gpu.encoder("support grid");
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            self.fill.dispatch(&mut pass, &bg, n.div_ceil(256), max_dim);
            self.rank
                .dispatch(&mut pass, &bg, total.div_ceil(64), max_dim);
        }
        gpu.submit(enc);
        log::debug!(
            "support grid: {} x {} x {} cells of {:.4} (mean support radius {:.4}) in {} buckets{}, {total} items for {n} elements, at most {largest} in a bucket, {wide} wide",
            info.dims[0],
            info.dims[1],
            info.dims[2],
            info.cell,
            info.mean_radius,
            info.buckets,
            if info.hashed != 0 { " by hash" } else { "" }
        );
        // A query walks its bucket and the wide list, about two loop iterations an item
        // (wgsl/shared/support_grid.wgsl), where llvmpipe ends an invocation's loops after
        // `Gpu::loop_limit` iterations.
        if let Some(limit) = gpu.loop_limit()
            && 2 * (largest as u64 + wide as u64) + 64 > limit
        {
            log::warn!(
                "support grid: a bucket lists {largest} elements and the wide list {wide}; {} ends every shader loop \
                 after {limit} iterations, so that bucket's order and its points' bases may come out wrong \
                 (the scene's elements are crowded into a small part of its bounds)",
                gpu.info.name
            );
        }
        Ok(Some(SupportGrid {
            info,
            items: total as u64,
            largest_cell: largest,
            wide,
            info_buf,
            cells,
            items_buf,
        }))
    }
}
