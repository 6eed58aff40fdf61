// The grid over the elements' supports (wgsl/support_grid.wgsl builds it;
// src/solve/support_grid.rs): for a surface point, the elements whose support may hold it,
// in element order. Owns bindings 0-2, so a stage that reads it starts its own at 3. A
// query reads one bucket's span and the wide list's (four loads) where a walk over a tree of
// the supports visited some 40 nodes of 8 loads each (BENCHMARKS.md, "The support grid").
// Element k is listed in the bucket of each cell of its box that its support ball meets
// (the cell grown by a margin over rounding), or in the wide list, and the point's cell comes
// from the same float expression as the box corners' cells, so an element whose ball holds
// the point is listed in the point's bucket or the wide list.
//
// A reader visits both spans and skips an element listed twice in a row (two cells of a
// hashed bucket):
//     let spans = grid_spans(p);
//     var last = GRID_NONE;
//     for (var part = 0u; part < 2u; part = part + 1u) {
//         let span = grid_part(spans, part);
//         for (var j = span.x; j < span.y; j = j + 1u) {
//             let k = grid_items[j];
//             if k == last { continue; }
//             last = k;
//             ...

#include "shared/grid_types.wgsl"

@group(0) @binding(0) var<storage, read> grid_info: GridInfo;
// (first item, item count) per bucket, then the wide list's.
@group(0) @binding(1) var<storage, read> grid_cells: array<vec2<u32>>;
// Element indices, each bucket's in increasing order (an element twice where two of the
// bucket's cells list it).
@group(0) @binding(2) var<storage, read> grid_items: array<u32>;

// No element: what a reader's `last` starts as.
const GRID_NONE: u32 = 0xffffffffu;

// The items of grid_items listing the elements whose support may hold p: [x, y) in its
// bucket, then [z, w) in the wide list.
fn grid_spans(p: vec3<f32>) -> vec4<u32> {
    let info = grid_info;
    let c = grid_cell_of(p, info.origin, info.inv_cell, info.dims);
    let own = grid_cells[grid_bucket(c, info)];
    let wide = grid_cells[info.buckets];
    return vec4<u32>(own.x, own.x + own.y, wide.x, wide.x + wide.y);
}

// Part 0 (the bucket) or 1 (the wide list) of grid_spans.
fn grid_part(spans: vec4<u32>, part: u32) -> vec2<u32> {
    return select(spans.zw, spans.xy, part == 0u);
}
