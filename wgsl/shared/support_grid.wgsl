// The grid over the elements' supports (wgsl/support_grid.wgsl builds it;
// src/solve/support_grid.rs): for a surface point, the elements whose support may hold it,
// in element order (the wide list's after the bucket's). Owns bindings 0-2, so a stage that
// reads it starts its own at 3. A query reads one bucket's span and the wide list's (four
// loads) where a walk over a tree of the supports visited some 40 nodes of 8 loads each
// (BENCHMARKS.md, "The support grid").
// Element k is listed in the bucket of each cell of its box that its support ball meets
// (the cell grown by a margin over rounding), or in the wide list, and the point's cell comes
// from the same float expression as the box corners' cells, so an element whose ball holds
// the point is listed in the point's bucket or the wide list.
//
// A reader walks the candidates with `grid_next`, each once (an element may be listed twice
// in a hashed bucket, by two of its cells):
//     var walk = grid_walk(p);
//     for (var k = grid_next(&walk); k != GRID_NONE; k = grid_next(&walk)) { ... }

#include "shared/grid_types.wgsl"

@group(0) @binding(0) var<storage, read> grid_info: GridInfo;
// (first item, item count) per bucket, then the wide list's.
@group(0) @binding(1) var<storage, read> grid_cells: array<vec2<u32>>;
// Element indices, each bucket's in increasing order (an element twice where two of the
// bucket's cells list it).
@group(0) @binding(2) var<storage, read> grid_items: array<u32>;

// No element: the end of a walk, and what its `last` starts as.
const GRID_NONE: u32 = 0xffffffffu;

// Where a walk over the candidates for a point stands: the span left of the part it is in
// (its bucket, then the wide list), the wide list's span while in the bucket, and the last
// element it gave.
struct GridWalk {
    at: u32,
    end: u32,
    wide_at: u32,
    wide_end: u32,
    last: u32,
}

// The walk over the elements whose support may hold p: its bucket's items, then the wide
// list's, each in element order. Not merged: with wide elements the order is the bucket's
// then the wide list's (the sums then differ from one list's by rounding), since a merge
// made the basis evaluation about 1.5 times slower on lavapipe, even with the wide list
// empty (BENCHMARKS.md, "The support grid on sparse scenes").
fn grid_walk(p: vec3<f32>) -> GridWalk {
    let info = grid_info;
    let c = grid_cell_of(p, info.origin, info.inv_cell, info.dims);
    let own = grid_cells[grid_bucket(c, info)];
    let wide = grid_cells[info.buckets];
    return GridWalk(own.x, own.x + own.y, wide.x, wide.x + wide.y, GRID_NONE);
}

// The walk's next element, or GRID_NONE at its end. An element listed twice in its bucket
// comes out once (its listings lie side by side).
fn grid_next(w: ptr<function, GridWalk>) -> u32 {
    var next = GRID_NONE;
    loop {
        if (*w).at == (*w).end {
            if (*w).wide_at == (*w).wide_end {
                break;
            }
            (*w).at = (*w).wide_at;
            (*w).end = (*w).wide_end;
            (*w).wide_at = (*w).wide_end;
        }
        let k = grid_items[(*w).at];
        (*w).at = (*w).at + 1u;
        if k != (*w).last {
            (*w).last = k;
            next = k;
            break;
        }
    }
    return next;
}
