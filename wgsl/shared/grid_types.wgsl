// The support grid's header and cell arithmetic, shared by its build (wgsl/support_grid.wgsl)
// and its queries (wgsl/shared/support_grid.wgsl).

// Keep in sync with src/solve/support_grid.rs `GridInfo` (48 bytes).
struct GridInfo {
    origin: vec3<f32>,
    inv_cell: f32,
    dims: vec3<u32>,
    cells: u32,
    // The cell's edge, and the mean support radius it was chosen from (for the stats).
    cell: f32,
    mean_radius: f32,
    pad0: u32,
    pad1: u32,
}

// The grid cell of a point, clamped to the grid (a point outside it takes the border cell,
// as a box reaching outside lists itself there).
fn grid_cell_of(p: vec3<f32>, origin: vec3<f32>, inv_cell: f32, dims: vec3<u32>) -> vec3<u32> {
    let g = vec3<i32>(floor((p - origin) * inv_cell));
    return vec3<u32>(clamp(g, vec3<i32>(0), vec3<i32>(dims) - 1));
}

fn grid_cell_index(c: vec3<u32>, dims: vec3<u32>) -> u32 {
    return (c.z * dims.y + c.y) * dims.x + c.x;
}
