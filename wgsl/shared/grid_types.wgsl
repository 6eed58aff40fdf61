// The support grid's header and cell arithmetic, shared by its build (wgsl/support_grid.wgsl)
// and its queries (wgsl/shared/support_grid.wgsl).

// Keep in sync with src/solve/support_grid.rs `GridInfo` (48 bytes).
struct GridInfo {
    origin: vec3<f32>,
    inv_cell: f32,
    // Cells per axis over the supports' bounds (at most 2^30 each).
    dims: vec3<u32>,
    // Buckets of cells' lists. Dense (hashed == 0): one per cell, bucket = the cell's index.
    // Hashed: fewer buckets than cells, bucket = a hash of the cell (`grid_bucket`). Bucket
    // `buckets`, one past the last, holds the wide elements (`GRID_WIDE_CELLS`).
    buckets: u32,
    // The cell's edge, and the mean support radius it was chosen from (for the stats).
    cell: f32,
    mean_radius: f32,
    hashed: u32,
    pad: u32,
}

// An element whose support box spans more cells than this is not listed in its cells but
// in the wide list, which every query reads: one such ball (an element far from its
// neighbours) would otherwise fill thousands of cells, or widen every cell until it did not.
const GRID_WIDE_CELLS: f32 = 1024.0;

// The grid cell of a point, clamped to the grid (a point outside it takes the border cell,
// as a box reaching outside lists itself there).
fn grid_cell_of(p: vec3<f32>, origin: vec3<f32>, inv_cell: f32, dims: vec3<u32>) -> vec3<u32> {
    let g = vec3<i32>(floor((p - origin) * inv_cell));
    return vec3<u32>(clamp(g, vec3<i32>(0), vec3<i32>(dims) - 1));
}

// The bucket that lists cell c's elements. Hashed, several cells share one: a query then
// meets the other cells' elements too, which weigh 0 where their supports do not reach it
// (the basis is exact either way; spatial hashing as in Teschner et al., "Optimized Spatial
// Hashing for Collision Detection of Deformable Objects", VMV 2003, with a final mix so
// that neighbouring cells spread over the buckets). Keep in sync with tests/bases.rs
// `grid_bucket`.
fn grid_bucket(c: vec3<u32>, info: GridInfo) -> u32 {
    if info.hashed == 0u {
        return (c.z * info.dims.y + c.y) * info.dims.x + c.x;
    }
    var h = (c.x * 73856093u) ^ (c.y * 19349663u) ^ (c.z * 83492791u);
    h = (h ^ (h >> 16u)) * 0x7feb352du;
    h = (h ^ (h >> 15u)) * 0x846ca68bu;
    h = h ^ (h >> 16u);
    return h % info.buckets;
}
