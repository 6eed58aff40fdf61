// The uniform grid over the elements' supports (wgsl/support_grid.wgsl builds it;
// src/solve/support_grid.rs): for a surface point, the elements whose support may hold it,
// in element order. Owns bindings 0-2, so a stage that reads it starts its own at 3. A
// query reads one cell (two loads) where a walk over a tree of the supports visited some
// 40 nodes of 8 loads each (BENCHMARKS.md, "The support grid"). Element k is listed in each
// cell of its box that its support ball meets (the cell grown by a margin over rounding),
// and the point's cell comes from the same float expression as the box corners' cells, so
// an element whose ball holds the point is listed in the point's cell.

#include "shared/grid_types.wgsl"

@group(0) @binding(0) var<storage, read> grid_info: GridInfo;
// (first item, item count) per cell.
@group(0) @binding(1) var<storage, read> grid_cells: array<vec2<u32>>;
// Element indices, each cell's in increasing order.
@group(0) @binding(2) var<storage, read> grid_items: array<u32>;

// The items of grid_items listing the elements whose support box may hold p: [x, y).
fn grid_span(p: vec3<f32>) -> vec2<u32> {
    let info = grid_info;
    let c = grid_cell_of(p, info.origin, info.inv_cell, info.dims);
    let span = grid_cells[grid_cell_index(c, info.dims)];
    return vec2<u32>(span.x, span.x + span.y);
}
