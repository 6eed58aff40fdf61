// Closest- and any-hit traversal of four rays at once (wgsl/trace_closest.wgsl
// `closest4_main`, wgsl/trace_any.wgsl `any4_main`, the shadow rays of wgsl/nee.wgsl): one
// walk over the scene BVH for the packet, each node loaded once and its boxes tested against
// all four rays, a triangle loaded once and intersected with all four. On a CPU adapter a
// node's loads (gathers across the SIMD lanes) are what a step costs (wgsl/shared/
// bvh_walk.wgsl), so rays that walk the same nodes (a receiver's neighbouring gather rays,
// which share their origin; neighbouring pixels) share those loads. The rays are held
// component by component (a vec4 per coordinate), so each test is vec4 arithmetic.
//
// Exact per ray: a node is visited when any ray's box test passes, and every triangle met
// is intersected with all four, so each ray finds every triangle its own walk would have
// found (the box test culls nothing a ray meets; the triangle test is the same Moller-
// Trumbore as wgsl/shared/traverse.wgsl), and keeps the nearest. Only ties (two triangles at
// the same t) may resolve to the other triangle, as the walk's order differs; and a driver
// may round this hand-vectorised arithmetic otherwise than the scalar (llvmpipe's GL path:
// t, u and v in their last bits; lavapipe: bit for bit). Opaque trees only: the alpha test
// runs per ray (`trace_closest`, `transmittance`).

#include "shared/traverse.wgsl"

// Four rays, coordinate by coordinate.
struct Packet4 {
    ox: vec4<f32>,
    oy: vec4<f32>,
    oz: vec4<f32>,
    dx: vec4<f32>,
    dy: vec4<f32>,
    dz: vec4<f32>,
    ix: vec4<f32>,
    iy: vec4<f32>,
    iz: vec4<f32>,
    tmin: vec4<f32>,
}

fn packet4(r0: Ray, r1: Ray, r2: Ray, r3: Ray) -> Packet4 {
    let i0 = safe_inverse(r0.dir);
    let i1 = safe_inverse(r1.dir);
    let i2 = safe_inverse(r2.dir);
    let i3 = safe_inverse(r3.dir);
    return Packet4(
        vec4<f32>(r0.origin.x, r1.origin.x, r2.origin.x, r3.origin.x),
        vec4<f32>(r0.origin.y, r1.origin.y, r2.origin.y, r3.origin.y),
        vec4<f32>(r0.origin.z, r1.origin.z, r2.origin.z, r3.origin.z),
        vec4<f32>(r0.dir.x, r1.dir.x, r2.dir.x, r3.dir.x),
        vec4<f32>(r0.dir.y, r1.dir.y, r2.dir.y, r3.dir.y),
        vec4<f32>(r0.dir.z, r1.dir.z, r2.dir.z, r3.dir.z),
        vec4<f32>(i0.x, i1.x, i2.x, i3.x),
        vec4<f32>(i0.y, i1.y, i2.y, i3.y),
        vec4<f32>(i0.z, i1.z, i2.z, i3.z),
        vec4<f32>(r0.tmin, r1.tmin, r2.tmin, r3.tmin),
    );
}

// `box_entry` for each ray: its entry distance, or F32_MAX where it misses the box or the
// box lies beyond its tmax.
fn box_entry4(bmin: vec3<f32>, bmax: vec3<f32>, pk: Packet4, tmax: vec4<f32>) -> vec4<f32> {
    let t0x = (bmin.x - pk.ox) * pk.ix;
    let t1x = (bmax.x - pk.ox) * pk.ix;
    let t0y = (bmin.y - pk.oy) * pk.iy;
    let t1y = (bmax.y - pk.oy) * pk.iy;
    let t0z = (bmin.z - pk.oz) * pk.iz;
    let t1z = (bmax.z - pk.oz) * pk.iz;
    let tnear = max(max(min(t0x, t1x), min(t0y, t1y)), max(min(t0z, t1z), pk.tmin));
    let tfar = min(min(max(t0x, t1x), max(t0y, t1y)), min(max(t0z, t1z), tmax)) * 1.0000004;
    return select(vec4<f32>(F32_MAX), tnear, tnear <= tfar);
}

// The four rays' closest hits so far.
struct Hits4 {
    t: vec4<f32>,
    tri: vec4<u32>,
    u: vec4<f32>,
    v: vec4<f32>,
}

// `intersect_tri` for each ray, keeping the nearer hits in `h`.
fn intersect_tri4(tri: TriAccel, pk: Packet4, h: ptr<function, Hits4>) {
    // p = cross(dir, e2)
    let px = pk.dy * tri.e2.z - pk.dz * tri.e2.y;
    let py = pk.dz * tri.e2.x - pk.dx * tri.e2.z;
    let pz = pk.dx * tri.e2.y - pk.dy * tri.e2.x;
    let det = tri.e1.x * px + tri.e1.y * py + tri.e1.z * pz;
    let inv_det = 1.0 / det;
    let sx = pk.ox - tri.v0.x;
    let sy = pk.oy - tri.v0.y;
    let sz = pk.oz - tri.v0.z;
    let u = (sx * px + sy * py + sz * pz) * inv_det;
    // q = cross(s, e1)
    let qx = sy * tri.e1.z - sz * tri.e1.y;
    let qy = sz * tri.e1.x - sx * tri.e1.z;
    let qz = sx * tri.e1.y - sy * tri.e1.x;
    let v = (pk.dx * qx + pk.dy * qy + pk.dz * qz) * inv_det;
    let t = (tri.e2.x * qx + tri.e2.y * qy + tri.e2.z * qz) * inv_det;
    let ok = (det != vec4<f32>(0.0)) & (u >= vec4<f32>(0.0)) & (v >= vec4<f32>(0.0))
        & (u + v <= vec4<f32>(1.0)) & (t > pk.tmin) & (t < (*h).t);
    (*h).t = select((*h).t, t, ok);
    (*h).tri = select((*h).tri, vec4<u32>(tri.id), ok);
    (*h).u = select((*h).u, u, ok);
    (*h).v = select((*h).v, v, ok);
}

// A child of the current node for the packet: the child to visit (INVALID when every ray
// misses its box, or it is a leaf, whose triangle is then intersected here), and the
// packet's nearest entry into it.
fn visit_child4(child: u32, bmin: vec3<f32>, bmax: vec3<f32>, pk: Packet4,
                h: ptr<function, Hits4>, t_entry: ptr<function, f32>) -> u32 {
    *t_entry = F32_MAX;
    if child == INVALID {
        return INVALID;
    }
    let t = box_entry4(bmin, bmax, pk, (*h).t);
    let nearest = min(min(t.x, t.y), min(t.z, t.w));
    *t_entry = nearest;
    if nearest == F32_MAX {
        return INVALID;
    }
    if (child & LEAF_BIT) == 0u {
        return child;
    }
    intersect_tri4(load_tri(child & ~LEAF_BIT), pk, h);
    return INVALID;
}

// The walk of `traverse4_opaque`; with `any_hit`, a ray that has hit something is done
// (its t is set below every tmin, so no box passes for it) and the walk stops when all four
// are. Callers pass a constant.
fn walk4(pk: Packet4, tmax: vec4<f32>, any_hit: bool) -> Hits4 {
    var h = Hits4(tmax, vec4<u32>(INVALID), vec4<f32>(0.0), vec4<f32>(0.0));
    if bvh_info.num_tris == 0u {
        return h;
    }
    var sp = 0u;
    var node = 0u;
    loop {
        let nd = load_node(node);
        var tl: f32;
        var tr: f32;
        let next_l = visit_child4(nd.left, nd.lmin, nd.lmax, pk, &h, &tl);
        let next_r = visit_child4(nd.right, nd.rmin, nd.rmax, pk, &h, &tr);
        if any_hit {
            h.t = select(h.t, vec4<f32>(-F32_MAX), h.tri != vec4<u32>(INVALID));
            if all(h.t < pk.tmin) {
                break;
            }
        }
        // The nearer child first, the farther one on the stack.
        if !advance_nearer(next_l, next_r, tl, tr, &sp, &node) {
            break;
        }
    }
    return h;
}

// The closest hit of each ray with tmin < t < tmax (`tmax`: the four rays' own), every
// triangle opaque, as `traverse_opaque` finds it for each.
fn traverse4_opaque(pk: Packet4, tmax: vec4<f32>) -> Hits4 {
    return walk4(pk, tmax, false);
}

// Whether each ray meets a triangle with tmin < t < tmax, every triangle opaque, as
// `traverse_opaque(ray, true)` decides it for each (a ray with tmax below its tmin is none).
fn occluded4_opaque(pk: Packet4, tmax: vec4<f32>) -> vec4<bool> {
    return walk4(pk, tmax, true).tri != vec4<u32>(INVALID);
}
