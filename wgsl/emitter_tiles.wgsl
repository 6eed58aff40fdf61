// Which screen tiles a camera ray can see an emitter from (src/solve/emitter_tiles.rs): the
// union of the screen rectangles of the emissive triangles, as a count of rectangles per
// tile. A camera sample that takes only the emitted radiance at its hit
// (wgsl/emission_sample.wgsl) adds 0 wherever no emitter can be hit, so wgsl/ray_gen.wgsl
// gives those pixels a ray with no query (tmax < tmin) and the sample's closest hits cost one
// node step there: the same image, bit for bit, for a fraction of the rays.
//
// Three passes over one (tiles_x + 1) x (tiles_y + 1) array of i32, row-major:
//   mark_main       per triangle: an emissive triangle's tile rectangle [x0, x1] x [y0, y1]
//                   as a 2-D difference array: +1 at (x0, y0) and (x1 + 1, y1 + 1), -1 at
//                   (x1 + 1, y0) and (x0, y1 + 1); four atomics, whatever its size;
//   scan_rows_main  per tile row: the prefix sum along it;
//   scan_cols_main  per tile column: the prefix sum down it. Tile (x, y) then holds how many
//                   rectangles cover it.
//   list_main       per tile: a covered tile appends itself to the span's list
//                   (wgsl/shared/tile_span.wgsl; the order is the atomics', and each pixel's
//                   value does not depend on it);
//   span_main       per piece of the span: the span's length, the listed tiles' pixels
//                   (invocation 0 stores it), and the indirect dispatch size of this piece
//                   of the per-sample passes that run over that span alone. A piece is
//                   `piece` indices of the span (the render's pixel ranges over the tiles'
//                   pixels, src/gpu/submit.rs), so no submission grows with the span; pieces
//                   past the span's end get 0.
// Each invocation's loop runs at most tiles_x or tiles_y times (the host keeps both at most
// 4,096), far below llvmpipe's 65,535 loop iterations per invocation.
//
// The rectangle is conservative. Every camera ray starts at the eye (or on the camera plane,
// orthographic) and goes forward (dot(dir, forward) > 0; hits need t > 0), so a triangle with
// no corner in front of the camera plane is never hit and is skipped. Otherwise, a
// perspective triangle with a corner at or behind the plane (or within 1e-6 of its distance
// from the eye) may project anywhere: it marks every tile. A triangle wholly in front
// projects inside the hull of its corners' projections (perspective projection maps
// segments in front of the eye to segments; orthographic projection is affine, so there any
// triangle does), and the rectangle is that hull's pixel bounds widened by one pixel for
// rounding. Emissive means a positive emissive factor x strength in some channel: the
// emission sample adds max(emission, 0), and a texture only scales the factor by values in
// [0, 1].

#include "shared/dispatch.wgsl"
#include "shared/triangles.wgsl"
#include "shared/material.wgsl"
#include "shared/tile_span.wgsl"

// Keep in sync with src/solve/emitter_tiles.rs `TileParams`.
struct TileParams {
    num_tris: u32,
    width: u32,
    height: u32,
    // Pixels per tile side.
    tile: u32,
    tiles_x: u32,
    tiles_y: u32,
    // 1: orthographic (rays along `forward` from the camera plane).
    ortho: u32,
    // The most workgroups along one dimension (span_main's fold, as src/gpu/kernel.rs `grid`).
    max_groups_per_dim: u32,
    // The span's pieces: `pieces` of `piece` pixels (a multiple of 64 where there are
    // several), as src/trace.rs `CameraTiles::pieces` lists them.
    piece: u32,
    pieces: u32,
    pad0: u32,
    pad1: u32,
    // The camera as wgsl/ray_gen.wgsl's `RayGenParams` holds it: the eye, then the image
    // plane's orthogonal axes pre-scaled by tan(fov / 2) (and the aspect), or the half extents.
    eye: vec4<f32>,
    forward: vec4<f32>,
    right: vec4<f32>,
    up: vec4<f32>,
}

@group(0) @binding(0) var<uniform> params: TileParams;
@group(0) @binding(1) var<storage, read> positions: array<f32>;
@group(0) @binding(2) var<storage, read> material_ids: array<u32>;
@group(0) @binding(3) var<storage, read> materials: array<GpuMaterial>;
@group(0) @binding(4) var<storage, read> corner_attrs0: array<f32>;
// The rest of the corner attributes, past the first binding (wgsl/shared/material.wgsl).
@group(0) @binding(5) var<storage, read> corner_attrs1: array<f32>;
@group(0) @binding(6) var<storage, read> texels: array<u32>;
// (tiles_x + 1) x (tiles_y + 1): the difference array, then the count per tile. Zeroed by
// the host before mark_main.
@group(0) @binding(7) var<storage, read_write> tiles: array<atomic<i32>>;
// Keep in sync with src/trace.rs `CameraTiles::span` (zeroed at creation): the covered
// tiles' count and list (list_main) and the span's length (span_main), as
// wgsl/shared/tile_span.wgsl lays them out.
@group(0) @binding(8) var<storage, read_write> span: array<atomic<u32>>;
// Per piece of the span, the indirect dispatch size of 64-invocation workgroups over it
// (span_main): 3 u32 a piece.
@group(0) @binding(9) var<storage, read_write> span_groups: array<u32>;

fn cell(x: u32, y: u32) -> u32 {
    return y * (params.tiles_x + 1u) + x;
}

@compute @workgroup_size(64)
fn mark_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let t = linear_workgroup(wid, nwg) * 64u + lid;
    if t >= params.num_tris {
        return;
    }
    if !any(materials[material_ids[t]].emissive > vec3<f32>(0.0)) {
        return;
    }
    let v = tri_corners(t);
    let f = params.forward.xyz;
    let r = params.right.xyz;
    let u = params.up.xyz;
    let w = f32(params.width);
    let h = f32(params.height);
    var lo = vec2<f32>(3.402823e38);
    var hi = vec2<f32>(-3.402823e38);
    var in_front = 0u;
    var whole = false;
    for (var j = 0u; j < 3u; j++) {
        let d = v[j] - params.eye.xyz;
        let z = dot(d, f);
        if z > 0.0 {
            in_front += 1u;
        }
        var depth = 1.0;
        if params.ortho == 0u {
            if z <= 1e-6 * length(d) {
                whole = true;
                continue;
            }
            depth = z;
        }
        let x = dot(d, r) / (depth * dot(r, r));
        let y = dot(d, u) / (depth * dot(u, u));
        let p = vec2<f32>((x + 1.0) * 0.5 * w, (1.0 - y) * 0.5 * h);
        lo = min(lo, p);
        hi = max(hi, p);
    }
    if in_front == 0u {
        return;
    }
    var x0 = 0u;
    var y0 = 0u;
    var x1 = params.width - 1u;
    var y1 = params.height - 1u;
    if !whole {
        // Pixel bounds widened by one pixel, clamped in float first (no overflow in the
        // conversion); a rectangle wholly off the image marks nothing.
        let a = floor(clamp(lo, vec2<f32>(-2.0), vec2<f32>(w + 2.0, h + 2.0))) - 1.0;
        let b = floor(clamp(hi, vec2<f32>(-2.0), vec2<f32>(w + 2.0, h + 2.0))) + 1.0;
        if b.x < 0.0 || b.y < 0.0 || a.x > w - 1.0 || a.y > h - 1.0 {
            return;
        }
        x0 = u32(max(a.x, 0.0));
        y0 = u32(max(a.y, 0.0));
        x1 = u32(min(b.x, w - 1.0));
        y1 = u32(min(b.y, h - 1.0));
    }
    let tx0 = x0 / params.tile;
    let ty0 = y0 / params.tile;
    let tx1 = x1 / params.tile + 1u;
    let ty1 = y1 / params.tile + 1u;
    atomicAdd(&tiles[cell(tx0, ty0)], 1);
    atomicAdd(&tiles[cell(tx1, ty0)], -1);
    atomicAdd(&tiles[cell(tx0, ty1)], -1);
    atomicAdd(&tiles[cell(tx1, ty1)], 1);
}

@compute @workgroup_size(64)
fn scan_rows_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let y = linear_workgroup(wid, nwg) * 64u + lid;
    if y >= params.tiles_y {
        return;
    }
    var sum = 0;
    for (var x = 0u; x < params.tiles_x; x++) {
        sum += atomicLoad(&tiles[cell(x, y)]);
        atomicStore(&tiles[cell(x, y)], sum);
    }
}

@compute @workgroup_size(64)
fn scan_cols_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let x = linear_workgroup(wid, nwg) * 64u + lid;
    if x >= params.tiles_x {
        return;
    }
    var sum = 0;
    for (var y = 0u; y < params.tiles_y; y++) {
        sum += atomicLoad(&tiles[cell(x, y)]);
        atomicStore(&tiles[cell(x, y)], sum);
    }
}

@compute @workgroup_size(64)
fn list_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let t = linear_workgroup(wid, nwg) * 64u + lid;
    if t >= params.tiles_x * params.tiles_y {
        return;
    }
    if atomicLoad(&tiles[cell(t % params.tiles_x, t / params.tiles_x)]) > 0 {
        let k = atomicAdd(&span[SPAN_TILES], 1u);
        atomicStore(&span[SPAN_LIST + k], t);
    }
}

@compute @workgroup_size(64)
fn span_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let k = linear_workgroup(wid, nwg) * 64u + lid;
    if k >= params.pieces {
        return;
    }
    let count = atomicLoad(&span[SPAN_TILES]) * params.tile * params.tile;
    if k == 0u {
        atomicStore(&span[SPAN_LENGTH], count);
    }
    // This piece's pixels of the span: piece k covers span pixels k piece .. (k + 1) piece.
    var here = 0u;
    if count > k * params.piece {
        here = min(count - k * params.piece, params.piece);
    }
    // 64 pixels a workgroup, then (after every piece's) 256: the four-ray walks of
    // src/trace.rs `RayCaster::encode_closest_span`.
    for (var half = 0u; half < 2u; half = half + 1u) {
        let per = 64u << (2u * half);
        let groups = (here + per - 1u) / per;
        let m = max(params.max_groups_per_dim, 1u);
        var size = vec3<u32>(groups, 1u, 1u);
        if groups > m {
            let y = (groups + m - 1u) / m;
            size = vec3<u32>((groups + y - 1u) / y, y, 1u);
        }
        let at = 3u * (k + half * params.pieces);
        span_groups[at] = size.x;
        span_groups[at + 1u] = size.y;
        span_groups[at + 2u] = size.z;
    }
}
