// Build the uniform grid over the elements' supports (src/solve/support_grid.rs;
// wgsl/shared/support_grid.wgsl reads it): from the support boxes of wgsl/support_boxes.wgsl,
// each element listed in the cells of its box that its ball meets, each cell's list in
// element order.
//
// Passes, in order: `info_main` (one workgroup: the boxes' bounds and mean radius, the cell
// edge, the dimensions), `count_main` (per element: its cells' counts), `place_main` (per
// cell: its span of the item list, taken with one atomic add per workgroup as
// wgsl/compact_rows.wgsl does), then the host reads the total and makes the item list,
// `fill_main` (per element: its index into its cells' spans, in whatever order the lanes
// run, with the cell beside it) and `rank_main` (per item: its place in its cell's span in
// element order, so that every walk over a cell, and every sum over what it finds, is the
// same from run to run). The ranks are counted, not sorted, because llvmpipe ends a loop
// after 65,535 iterations an invocation (src/solve/radii.rs `Radii::cut_searches`): an
// insertion sort of one cell's few hundred items by one invocation passed that, and each
// rank's loop is one cell's length.
//
// The cell edge is the mean support radius times `cell_scale`: a box then overlaps about
// (2 / scale + 1)^3 cells, at scale 1 27 (29 measured on the Cornell box), and the ball
// inside it meets about three quarters of them (21.5 measured): an element is listed only
// in the cells its ball meets (`list_element`). A cell then lists a few times the elements
// that cover a point (BENCHMARKS.md, "The support grid"). Where the bounds would need more
// than `max_cells` cells, the edge grows until they fit.

#include "shared/dispatch.wgsl"
#include "shared/grid_types.wgsl"
#include "shared/boxes.wgsl"

// Keep in sync with src/solve/support_grid.rs `GridParams`.
struct GridParams {
    count: u32,
    max_cells: u32,
    cell_scale: f32,
    pad: u32,
}

@group(0) @binding(0) var<uniform> params: GridParams;
// Per element: the box's lower corner, then its upper (wgsl/support_boxes.wgsl).
@group(0) @binding(1) var<storage, read> boxes: array<f32>;
@group(0) @binding(2) var<storage, read_write> info: GridInfo;
@group(0) @binding(3) var<storage, read_write> cells: array<vec2<u32>>;
// Per cell: its count (count_main), then the items filled so far (fill_main).
@group(0) @binding(4) var<storage, read_write> cursor: array<atomic<u32>>;
// [0]: items placed; [1]: 1 where their total passed 2^32 (the grid is unusable); [2]: the
// most items in one cell.
@group(0) @binding(5) var<storage, read_write> placed: array<atomic<u32>, 4>;
// The items, each cell's in element order (rank_main).
@group(0) @binding(6) var<storage, read_write> items: array<u32>;
// fill_main's items, each cell's in the order its lanes ran, and the cell of each.
@group(0) @binding(7) var<storage, read_write> unsorted: array<u32>;
@group(0) @binding(8) var<storage, read_write> item_cells: array<u32>;

fn box_lo(k: u32) -> vec3<f32> {
    return vec3<f32>(boxes[k * 6u], boxes[k * 6u + 1u], boxes[k * 6u + 2u]);
}

fn box_hi(k: u32) -> vec3<f32> {
    return vec3<f32>(boxes[k * 6u + 3u], boxes[k * 6u + 4u], boxes[k * 6u + 5u]);
}

var<workgroup> red_lo: array<vec3<f32>, 256>;
var<workgroup> red_hi: array<vec3<f32>, 256>;
var<workgroup> red_sum: array<f32, 256>;

@compute @workgroup_size(256)
fn info_main(@builtin(local_invocation_index) lid: u32) {
    // Each lane's strided share, then a tree over the lanes: a fixed order, so the same
    // boxes give the same grid.
    var lo = vec3<f32>(3.402823e38);
    var hi = vec3<f32>(-3.402823e38);
    var sum = 0.0;
    for (var k = lid; k < params.count; k = k + 256u) {
        let a = box_lo(k);
        let b = box_hi(k);
        lo = min(lo, a);
        hi = max(hi, b);
        sum = sum + 0.5 * (b.x - a.x);
    }
    red_lo[lid] = lo;
    red_hi[lid] = hi;
    red_sum[lid] = sum;
    workgroupBarrier();
    for (var s = 128u; s > 0u; s = s >> 1u) {
        if lid < s {
            red_lo[lid] = min(red_lo[lid], red_lo[lid + s]);
            red_hi[lid] = max(red_hi[lid], red_hi[lid + s]);
            red_sum[lid] = red_sum[lid] + red_sum[lid + s];
        }
        workgroupBarrier();
    }
    if lid != 0u {
        return;
    }
    var g = GridInfo(vec3<f32>(0.0), 1.0, vec3<u32>(1u), 1u, 1.0, 0.0, 0u, 0u);
    if params.count > 0u {
        let extent = max(red_hi[0] - red_lo[0], vec3<f32>(0.0));
        let mean = red_sum[0] / f32(params.count);
        // A zero extent (every support a point) still needs a positive edge.
        var cell = max(mean * params.cell_scale, max(max(extent.x, extent.y), extent.z) * 1e-6);
        cell = max(cell, 1e-30);
        var dims = vec3<u32>(1u);
        // At most a few dozen rounds: each grows the edge by a quarter.
        for (var round = 0u; round < 256u; round = round + 1u) {
            dims = vec3<u32>(clamp(ceil(extent / cell), vec3<f32>(1.0), vec3<f32>(1048576.0)));
            if f32(dims.x) * f32(dims.y) * f32(dims.z) <= f32(params.max_cells) {
                break;
            }
            cell = cell * 1.25;
        }
        g = GridInfo(red_lo[0], 1.0 / cell, dims, dims.x * dims.y * dims.z, cell, mean, 0u, 0u);
    }
    info = g;
}

// The first and last cell (inclusive) a box overlaps.
struct CellRange {
    lo: vec3<u32>,
    hi: vec3<u32>,
}

fn cell_range(k: u32) -> CellRange {
    let g = info;
    return CellRange(
        grid_cell_of(box_lo(k), g.origin, g.inv_cell, g.dims),
        grid_cell_of(box_hi(k), g.origin, g.inv_cell, g.dims),
    );
}

// Element k's place in every cell its ball meets: the cell's cursor counts it, and with
// `fill` its index goes to the slot the count gave it (count_main, then fill_main: the same
// cells in the same order).
fn list_element(k: u32, fill: bool) {
    let r = cell_range(k);
    let g = info;
    let dims = g.dims;
    // The support is the box's inscribed ball: a cell of the box that the ball misses
    // (a corner cell, mostly) lists nothing, by the squared distance from the centre to
    // the cell grown by a margin over the rounding of the cells' bounds.
    let lo = box_lo(k);
    let hi = box_hi(k);
    let centre = 0.5 * (lo + hi);
    let radius = 0.5 * (hi.x - lo.x);
    let big = max(max(abs(lo), abs(hi)), abs(g.origin));
    let margin = 1e-3 * g.cell + 1e-6 * max(max(big.x, big.y), big.z);
    for (var z = r.lo.z; z <= r.hi.z; z = z + 1u) {
        for (var y = r.lo.y; y <= r.hi.y; y = y + 1u) {
            for (var x = r.lo.x; x <= r.hi.x; x = x + 1u) {
                let cell_lo = g.origin + vec3<f32>(vec3<u32>(x, y, z)) * g.cell - margin;
                let cell_hi = cell_lo + vec3<f32>(g.cell + 2.0 * margin);
                if box_dist2(cell_lo, cell_hi, centre) > radius * radius {
                    continue;
                }
                let c = grid_cell_index(vec3<u32>(x, y, z), dims);
                let slot = atomicAdd(&cursor[c], 1u);
                if fill {
                    let at = cells[c].x + slot;
                    unsorted[at] = k;
                    item_cells[at] = c;
                }
            }
        }
    }
}

@compute @workgroup_size(256)
fn count_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let k = linear_workgroup(wid, nwg) * 256u + lid;
    if k < params.count {
        list_element(k, false);
    }
}

var<workgroup> offsets: array<u32, 64>;
var<workgroup> base: u32;

@compute @workgroup_size(64)
fn place_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let c = linear_workgroup(wid, nwg) * 64u + lid;
    let ncells = info.cells;
    var count = 0u;
    if c < ncells {
        count = atomicLoad(&cursor[c]);
    }
    offsets[lid] = count;
    workgroupBarrier();
    if lid == 0u {
        var sum = 0u;
        var wrapped = false;
        for (var j = 0u; j < 64u; j = j + 1u) {
            let l = offsets[j];
            offsets[j] = sum;
            wrapped = wrapped || sum + l < sum;
            sum = sum + l;
        }
        base = atomicAdd(&placed[0], sum);
        if wrapped || base + sum < base {
            atomicStore(&placed[1], 1u);
        }
    }
    workgroupBarrier();
    if c >= ncells {
        return;
    }
    cells[c] = vec2<u32>(base + offsets[lid], count);
    atomicStore(&cursor[c], 0u);
    atomicMax(&placed[2], count);
}

@compute @workgroup_size(256)
fn fill_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let k = linear_workgroup(wid, nwg) * 256u + lid;
    if k < params.count {
        list_element(k, true);
    }
}

// An element is listed once per cell, so the ranks within a cell are distinct.
@compute @workgroup_size(64)
fn rank_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 64u + lid;
    if i >= atomicLoad(&placed[0]) {
        return;
    }
    let span = cells[item_cells[i]];
    let v = unsorted[i];
    var rank = 0u;
    for (var j = span.x; j < span.x + span.y; j = j + 1u) {
        rank = rank + select(0u, 1u, unsorted[j] < v);
    }
    items[span.x + rank] = v;
}
