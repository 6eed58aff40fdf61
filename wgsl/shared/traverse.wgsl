// Closest-hit and any-hit traversal of the scene BVH (built by bvh_*.wgsl), with glTF's
// alpha cut-outs (alphaMode MASK), blending (BLEND, as stochastic transparency) and
// thin-walled transmission (KHR_materials_transmission, the same way), and the
// transmittance of shadow rays through them.
//
// Every stage that traces rays through the scene includes this file. It owns bindings 0-9:
// the tree (0-4, wgsl/shared/bvh_walk.wgsl) and what the alpha test reads (5-9); the
// stage's own bindings start at 10. Host side: src/bvh/mod.rs `Bvh::trace_bindings`.

#include "shared/bvh_walk.wgsl"
#include "shared/ray.wgsl"
#include "shared/rng.wgsl"

// The scene's materials (wgsl/shared/material.wgsl), read only where bvh_info.alpha_test is
// set: the tree's triangles have an alphaMode MASK or BLEND material or one that transmits
// (src/bvh/mod.rs `Bvh::attach_materials`). Other trees bind placeholders.
// Five storage bindings, so that with the tree's four and a stage's own (seven at most) they
// stay within 16, the GL backend's limit per stage and many devices' (a unit test in
// src/gpu/shaders.rs holds every stage to it): hence no array of material flags apart.
@group(0) @binding(5) var<storage, read> material_ids: array<u32>;
@group(0) @binding(6) var<storage, read> materials: array<GpuMaterial>;
@group(0) @binding(7) var<storage, read> corner_attrs0: array<f32>;
@group(0) @binding(8) var<storage, read> corner_attrs1: array<f32>;
@group(0) @binding(9) var<storage, read> texels: array<u32>;

#include "shared/material.wgsl"

// Whether this variant tests alpha at all. A pipeline constant (src/trace.rs `Traversal`
// picks the variant per tree, compiling the one with the test only for a tree whose scene
// has masked, blended or transmitting materials): the test's texture fetch, even never
// taken, slowed every ray of an opaque scene by 5-15 % on lavapipe (`gpurad bench rays`),
// as its code shares the walk's registers.
override ALPHA_TEST: bool = true;

// Whether the traversal reads the materials at all (the scene has MASK or BLEND materials,
// or transmitting ones).
fn tests_alpha() -> bool {
    return ALPHA_TEST && bvh_info.alpha_test != 0u;
}

// The draw that decides whether `ray` meets a blended point of triangle tri: uniform in
// [0, 1), a hash of the ray's origin, direction and the triangle. So the same ray makes the
// same decisions in every run and for a closest-hit and an any-hit query alike (the tests'
// CPU twin, tests/alpha_mask.rs `blend_draw`, repeats it), and rays of different origins
// or directions decide independently: a pixel's jittered samples average to the surface's
// "over" blend, and a ray's chance of passing is the transmittance (which shadow rays take
// as it is: `transmittance` below).
fn blend_draw(ray: Ray, tri: u32) -> f32 {
    var h = pcg_hash(tri ^ 0xb1e4d5u);
    h = pcg_hash(h ^ bitcast<u32>(ray.origin.x));
    h = pcg_hash(h ^ bitcast<u32>(ray.origin.y));
    h = pcg_hash(h ^ bitcast<u32>(ray.origin.z));
    h = pcg_hash(h ^ bitcast<u32>(ray.dir.x));
    h = pcg_hash(h ^ bitcast<u32>(ray.dir.y));
    h = pcg_hash(h ^ bitcast<u32>(ray.dir.z));
    return f32(h >> 8u) * (1.0 / 16777216.0);
}

// Whether `ray` passes the point (u, v) of triangle tri: it meets it with probability its
// coverage (wgsl/shared/material.wgsl `alpha_coverage`). A cut-out point (coverage 0) is no
// surface at all, for every ray gpurad casts (camera, shadow, gather, visibility) and for
// the sites (wgsl/centroids.wgsl); a blended or transmitting one (coverage in (0, 1)) is
// passed by the ray's draw, which only such a point needs.
fn cut_out(tri: u32, u: f32, v: f32, ray: Ray) -> bool {
    if !tests_alpha() {
        return false;
    }
    let c = alpha_coverage(tri, vec3<f32>(1.0 - u - v, u, v));
    if c <= 0.0 || c >= 1.0 {
        return c <= 0.0;
    }
    return c <= blend_draw(ray, tri);
}

// The coverage of a point that a light sample or a quadrature point stands for, where no
// ray meets it (next-event estimation's emitter points, the pairwise estimator's point
// sources): 1 unless the scene tests alpha (wgsl/shared/material.wgsl `alpha_coverage`), or
// for a point on no triangle (INVALID: a host-built site).
fn surface_coverage(tri: u32, w: vec3<f32>) -> f32 {
    if !tests_alpha() || tri == INVALID {
        return 1.0;
    }
    return alpha_coverage(tri, w);
}

// Slab test; returns the entry distance, or F32_MAX when the box is missed or lies beyond
// tmax. The far distance is widened by 1 + 2 gamma(3) (Ize, "Robust BVH Ray Traversal",
// JCGT 2013) so rounding never culls a box the ray touches.
fn box_entry(bmin: vec3<f32>, bmax: vec3<f32>, org: vec3<f32>, inv_dir: vec3<f32>,
             tmin: f32, tmax: f32) -> f32 {
    let t0 = (bmin - org) * inv_dir;
    let t1 = (bmax - org) * inv_dir;
    let tnear = max(max(min(t0.x, t1.x), min(t0.y, t1.y)), max(min(t0.z, t1.z), tmin));
    let tfar = min(min(max(t0.x, t1.x), max(t0.y, t1.y)), min(max(t0.z, t1.z), tmax))
        * 1.0000004;
    return select(F32_MAX, tnear, tnear <= tfar);
}

// Moller-Trumbore. Barycentric bounds are inclusive with no epsilon (a ray through a shared
// edge hits one of the two triangles, or both with the same t), and a triangle seen exactly
// edge-on (det == 0) is missed. Both faces are hit: culling is the caller's decision, since
// radiosity gathers from double-sided surfaces. Returns (t, u, v); t = F32_MAX for a miss.
fn intersect_tri(tri: TriAccel, org: vec3<f32>, dir: vec3<f32>, tmin: f32, tmax: f32)
    -> vec3<f32> {
    let p = cross(dir, tri.e2);
    let det = dot(tri.e1, p);
    let inv_det = 1.0 / det;
    let s = org - tri.v0;
    let u = dot(s, p) * inv_det;
    let q = cross(s, tri.e1);
    let v = dot(dir, q) * inv_det;
    let t = dot(tri.e2, q) * inv_det;
    let ok = det != 0.0 && u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > tmin && t < tmax;
    return vec3<f32>(select(F32_MAX, t, ok), u, v);
}

fn safe_inverse(d: vec3<f32>) -> vec3<f32> {
    // A zero component would give inf * 0 = NaN in the slab test; a tiny one keeps the
    // sign and makes the slab infinite instead.
    let tiny = 1e-30;
    let dd = select(d, select(vec3<f32>(tiny), vec3<f32>(-tiny), d < vec3<f32>(0.0)),
                    abs(d) < vec3<f32>(tiny));
    return 1.0 / dd;
}

// Test a child of the current node: a box hit either yields a triangle test (leaves) or
// the child to visit (returned; INVALID when missed or a leaf). Updates `hit`.
fn visit_child(child: u32, bmin: vec3<f32>, bmax: vec3<f32>, ray: Ray, inv_dir: vec3<f32>,
               hit: ptr<function, Hit>, t_entry: ptr<function, f32>) -> u32 {
    *t_entry = F32_MAX;
    if child == INVALID {
        return INVALID;
    }
    let t = box_entry(bmin, bmax, ray.origin, inv_dir, ray.tmin, (*hit).t);
    *t_entry = t;
    if t == F32_MAX {
        return INVALID;
    }
    if (child & LEAF_BIT) == 0u {
        return child;
    }
    let tri = load_tri(child & ~LEAF_BIT);
    let r = intersect_tri(tri, ray.origin, ray.dir, ray.tmin, (*hit).t);
    if r.x != F32_MAX {
        *hit = Hit(r.x, tri.id, r.y, r.z);
    }
    return INVALID;
}

// Ordered traversal: the nearer child first, the farther one on the stack. With `any_hit`
// it stops at the first hit found (shadow rays); otherwise it returns the closest hit with
// tmin < t < tmax. Every triangle counts as opaque here. Callers pass a constant, so each
// entry point compiles one variant.
fn traverse_opaque(ray: Ray, any_hit: bool) -> Hit {
    var hit = Hit(ray.tmax, INVALID, 0.0, 0.0);
    if bvh_info.num_tris == 0u {
        return hit;
    }
    let inv_dir = safe_inverse(ray.dir);
    var sp = 0u;
    var node = 0u;
    loop {
        let nd = load_node(node);
        var tl: f32;
        var tr: f32;
        let next_l = visit_child(nd.left, nd.lmin, nd.lmax, ray, inv_dir, &hit, &tl);
        let next_r = visit_child(nd.right, nd.rmin, nd.rmax, ray, inv_dir, &hit, &tr);
        if any_hit && hit.tri != INVALID {
            break;
        }
        // The nearer child first, the farther one on the stack.
        if !advance_nearer(next_l, next_r, tl, tr, &sp, &node) {
            break;
        }
    }
    return hit;
}

// Cut-out or passed layers a ray goes through before its next hit counts whatever its
// alpha (a bound on the loop below; a real scene's rays cross a few).
const MAX_CUT_OUT_LAYERS: u32 = 256u;

// traverse_opaque with alphaMode MASK and BLEND: a hit on a cut-out point, or on a blended
// one the ray's draw passes, is no hit, and the ray goes on past it (tmin = its t; the same
// triangle's t is the same, so it is not found again).
// The alpha test runs outside the walk, not at each triangle inside it: inside, the texture
// fetch made the walk's loop too big for lavapipe to keep in registers (rays 4x slower).
// Moving tmin past a first hit is right only for the nearest one, so with cut-outs a shadow
// ray walks as a closest-hit ray.
fn traverse(ray: Ray, any_hit: bool) -> Hit {
    if !tests_alpha() {
        return traverse_opaque(ray, any_hit);
    }
    var r = ray;
    var hit: Hit;
    for (var layer = 0u; layer <= MAX_CUT_OUT_LAYERS; layer = layer + 1u) {
        hit = traverse_opaque(r, false);
        if hit.tri == INVALID || !cut_out(hit.tri, hit.u, hit.v, ray) {
            break;
        }
        r.tmin = hit.t;
    }
    return hit;
}

// The closest hit with tmin < t < tmax.
fn trace_closest(ray: Ray) -> Hit {
    return traverse(ray, false);
}

// Whether anything is hit with tmin < t < tmax; stops at the first hit. A blended point is
// hit by the ray's draw, as in trace_closest.
fn trace_any(ray: Ray) -> bool {
    return traverse(ray, true).tri != INVALID;
}

// The share of light that passes along the ray from tmin to tmax (shadow and visibility
// rays): 0 or 1 in an opaque scene, as trace_any. Where alpha is tested, the product of
// 1 - coverage over the points the ray crosses (0 at an opaque one, 1 at a cut-out one,
// 1 - alpha at a blended one): the expectation of trace_any's pass over the draws, with
// none of their noise, so a shadow through a blended pane is smooth at one ray a light.
// Past MAX_CUT_OUT_LAYERS layers the ray counts as blocked, as traverse's last hit counts.
fn transmittance(ray: Ray) -> f32 {
    if !tests_alpha() {
        return select(1.0, 0.0, traverse_opaque(ray, true).tri != INVALID);
    }
    var r = ray;
    var passed = 1.0;
    for (var layer = 0u; layer <= MAX_CUT_OUT_LAYERS; layer = layer + 1u) {
        let hit = traverse_opaque(r, false);
        if hit.tri == INVALID {
            return passed;
        }
        passed = passed * (1.0 - alpha_coverage(hit.tri, vec3<f32>(1.0 - hit.u - hit.v, hit.u, hit.v)));
        if passed <= 0.0 {
            return 0.0;
        }
        r.tmin = hit.t;
    }
    return 0.0;
}
