// Build the grid over the elements' supports (src/solve/support_grid.rs;
// wgsl/shared/support_grid.wgsl reads it): from the support boxes of wgsl/support_boxes.wgsl,
// each element listed in the buckets of the cells of its box that its ball meets, each
// bucket's list in element order.
//
// Passes, in order: `info_main` (one workgroup: the boxes' bounds and mean radius, the cell
// edge, the dimensions, dense or hashed), `count_main` (per element: its buckets' counts),
// `place_main` (per bucket: its span of the item list, taken with one atomic add per
// workgroup as wgsl/compact_rows.wgsl does), then the host reads the total and makes the
// item list, `fill_main` (per element: its index into its buckets' spans, in whatever order
// the lanes run, with the bucket beside it) and `rank_main` (per item: its place in its
// bucket's span in element order, so that every walk over a bucket, and every sum over what
// it finds, is the same from run to run). The ranks are counted, not sorted, because
// llvmpipe ends a loop after 65,535 iterations an invocation (src/solve/radii.rs
// `Radii::cut_searches`): an insertion sort of one cell's few hundred items by one
// invocation passed that, and each rank's loop is one bucket's length.
//
// The cell edge is the mean support radius times `cell_scale`: a box then overlaps about
// (2 / scale + 1)^3 cells, at scale 1 27 (29 measured on the Cornell box), and the ball
// inside it meets about three quarters of them (21.5 measured): an element is listed only
// in the cells its ball meets (`list_element`). A cell then lists a few times the elements
// that cover a point (BENCHMARKS.md, "The support grid"). Where the bounds need at most
// `max_cells` cells, each cell has its own bucket (dense); where they would need more (the
// bounds mostly empty: clusters far apart, a small object far from the rest), the cells
// keep their edge and share `max_cells` buckets by a hash (wgsl/shared/grid_types.wgsl
// `grid_bucket`), and an element whose ball meets two cells of one bucket is listed there
// twice, side by side after the ranking (readers skip the repeat). An element whose box
// spans more than GRID_WIDE_CELLS cells goes to the wide list, bucket `buckets`.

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
// Per bucket (the wide list last): its (first item, item count).
@group(0) @binding(3) var<storage, read_write> cells: array<vec2<u32>>;
// Per bucket: its count (count_main), then the items filled so far (fill_main).
@group(0) @binding(4) var<storage, read_write> cursor: array<atomic<u32>>;
// [0]: items placed; [1]: 1 where their total passed 2^32 (the grid is unusable); [2]: the
// most items in one bucket; [3]: the wide list's length.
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
var<workgroup> red_kept: array<u32, 256>;

// Radii past this many times the mean do not count towards the edge (info_main).
const TRIM: f32 = 4.0;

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
    // The mean again over the radii within TRIM times it: a few elements far from their
    // neighbours (radii a thousand times the rest) would otherwise set the edge for all
    // (the same mean where no radius passes TRIM times it).
    let first_mean = red_sum[0] / f32(max(params.count, 1u));
    workgroupBarrier();
    var trimmed = 0.0;
    var kept = 0u;
    for (var k = lid; k < params.count; k = k + 256u) {
        let r = 0.5 * (box_hi(k).x - box_lo(k).x);
        if r <= TRIM * first_mean {
            trimmed = trimmed + r;
            kept = kept + 1u;
        }
    }
    red_sum[lid] = trimmed;
    red_kept[lid] = kept;
    workgroupBarrier();
    for (var s = 128u; s > 0u; s = s >> 1u) {
        if lid < s {
            red_sum[lid] = red_sum[lid] + red_sum[lid + s];
            red_kept[lid] = red_kept[lid] + red_kept[lid + s];
        }
        workgroupBarrier();
    }
    if lid != 0u {
        return;
    }
    var g = GridInfo(vec3<f32>(0.0), 1.0, vec3<u32>(1u), 1u, 1.0, 0.0, 0u, 0u);
    if params.count > 0u {
        let extent = max(red_hi[0] - red_lo[0], vec3<f32>(0.0));
        // At least the smallest radius is kept.
        let mean = red_sum[0] / f32(max(red_kept[0], 1u));
        // A zero extent (every support a point) still needs a positive edge.
        var cell = max(mean * params.cell_scale, max(max(extent.x, extent.y), extent.z) * 1e-6);
        cell = max(cell, 1e-30);
        // At most 2^30 cells an axis, so that a cell's coordinates are integers in i32 (the
        // edge grows only where a scene spans 2^30 mean radii).
        let most = max(max(extent.x, extent.y), extent.z);
        cell = max(cell, most / 1073741824.0);
        let dims = vec3<u32>(clamp(ceil(extent / cell), vec3<f32>(1.0), vec3<f32>(1073741824.0)));
        let dense = f32(dims.x) * f32(dims.y) * f32(dims.z) <= f32(params.max_cells);
        var buckets = params.max_cells;
        if dense {
            buckets = dims.x * dims.y * dims.z;
        }
        g = GridInfo(red_lo[0], 1.0 / cell, dims, buckets, cell, mean, select(1u, 0u, dense), 0u);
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

// One listing of element k in bucket c: the bucket's cursor counts it, and with `fill` its
// index goes to the slot the count gave it.
fn list_in(c: u32, k: u32, fill: bool) {
    let slot = atomicAdd(&cursor[c], 1u);
    if fill {
        let at = cells[c].x + slot;
        unsorted[at] = k;
        item_cells[at] = c;
    }
}

// Element k's place in the bucket of every cell its ball meets, or in the wide list
// (count_main, then fill_main: the same buckets in the same order).
fn list_element(k: u32, fill: bool) {
    let r = cell_range(k);
    let g = info;
    let span = vec3<f32>(r.hi - r.lo + vec3<u32>(1u));
    if span.x * span.y * span.z > GRID_WIDE_CELLS {
        list_in(g.buckets, k, fill);
        return;
    }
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
                list_in(grid_bucket(vec3<u32>(x, y, z), g), k, fill);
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
    // The buckets, then the wide list.
    let ncells = info.buckets + 1u;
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
    if c < info.buckets {
        atomicMax(&placed[2], count);
    } else {
        atomicStore(&placed[3], count);
    }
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

// An element is listed once per cell, but hashed cells share buckets: ties go by the
// unsorted slot, so the ranks within a bucket are distinct and an element's listings lie
// side by side.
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
        let u = unsorted[j];
        rank = rank + select(0u, 1u, u < v || (u == v && j < i));
    }
    items[span.x + rank] = v;
}
