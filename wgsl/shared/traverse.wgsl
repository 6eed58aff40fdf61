// Closest-hit and any-hit traversal of the scene BVH (built by bvh_*.wgsl).
//
// Every stage that traces rays includes this file, which owns bindings 0-4 (the tree); the
// stage's own bindings start at 5. Host side: src/bvh/mod.rs `Bvh::bindings`.

#include "shared/bvh_types.wgsl"
#include "shared/ray.wgsl"

// Nodes are read quantized (wgsl/bvh_quantize.wgsl: 32 bytes, two 16-byte loads, against
// 64 bytes of float boxes) and triangles as vec4 arrays (3 per TriAccel, the same bytes):
// CPU adapters such as lavapipe turn each 32-bit lane of a divergent load into a gather, so
// bytes loaded per step are what a traversal step costs there.
@group(0) @binding(0) var<storage, read> bvh_qnodes0: array<vec4<u32>>;
@group(0) @binding(1) var<storage, read> bvh_qnodes1: array<vec4<u32>>;
@group(0) @binding(2) var<storage, read> bvh_tris0: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bvh_tris1: array<vec4<f32>>;
@group(0) @binding(4) var<uniform> bvh_info: BvhInfo;

// The depth of an LBVH over 30-bit Morton codes with index tie-breaks is at most
// 30 + ceil(log2 n) + 1, and traversal pushes at most one node per level, so 64 entries hold
// any tree of fewer than 2^32 triangles (BvhHost::validate checks the depth).
const STACK_SIZE: u32 = 64u;

// The walk's stack, one per invocation for every walk it makes. WGSL zero-fills a variable
// where it is declared: a function's own stack would be filled anew at each call (each
// shadow ray of a next-event loop), a private one once per invocation. A walk reads only
// what it pushed, so what an earlier walk left there does no harm.
var<private> walk_stack: array<u32, STACK_SIZE>;

// Whether the tree spans two bindings. A pipeline constant (src/trace.rs picks the pipeline
// per tree), so the unsplit case compiles without the second path: CPU adapters execute
// both sides of a branch that lanes disagree on.
override BVH_SPLIT: bool = true;
const F32_MAX: f32 = 3.402823e38;

// A grid point: exact, since base + q < 2^24 and the step is a power of two.
fn grid_point(x: u32, y: u32, z: u32) -> vec3<f32> {
    return vec3<f32>(vec3<i32>(vec3<u32>(x, y, z)) + bvh_info.grid_base) * bvh_info.grid_step;
}

// Both children's boxes (each contains the float box it was made from) and references.
fn node_from(a: vec4<u32>, b: vec4<u32>) -> BvhNode {
    return BvhNode(
        grid_point(a.x & 0xffffu, a.x >> 16u, a.y & 0xffffu), a.w,
        grid_point(a.y >> 16u, a.z & 0xffffu, a.z >> 16u), b.w,
        grid_point(b.x & 0xffffu, b.x >> 16u, b.y & 0xffffu), 0u,
        grid_point(b.y >> 16u, b.z & 0xffffu, b.z >> 16u), 0u,
    );
}

fn load_node(i: u32) -> BvhNode {
    if BVH_SPLIT {
        if i >= bvh_info.node_split {
            let k = (i - bvh_info.node_split) * 2u;
            return node_from(bvh_qnodes1[k], bvh_qnodes1[k + 1u]);
        }
    }
    let k = i * 2u;
    return node_from(bvh_qnodes0[k], bvh_qnodes0[k + 1u]);
}

fn load_tri(i: u32) -> TriAccel {
    if BVH_SPLIT {
        if i >= bvh_info.tri_split {
            let k = (i - bvh_info.tri_split) * 3u;
            let a = bvh_tris1[k];
            return TriAccel(a.xyz, bitcast<u32>(a.w), bvh_tris1[k + 1u].xyz, 0u, bvh_tris1[k + 2u].xyz, 0u);
        }
    }
    let k = i * 3u;
    let a = bvh_tris0[k];
    return TriAccel(a.xyz, bitcast<u32>(a.w), bvh_tris0[k + 1u].xyz, 0u, bvh_tris0[k + 2u].xyz, 0u);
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

// One step of a stack walk over the tree: go to `first` and keep `second` for later when
// both are children to visit (INVALID: nothing there), go to whichever one is, or pop the
// stack. Returns false when the walk is over. Every walk in the stages (closest and any hit,
// k-nearest, support and radius queries) ends its loop body with this.
fn advance(first: u32, second: u32, stack: ptr<private, array<u32, STACK_SIZE>>,
           sp: ptr<function, u32>, node: ptr<function, u32>) -> bool {
    if first != INVALID && second != INVALID {
        *node = first;
        (*stack)[min(*sp, STACK_SIZE - 1u)] = second;
        *sp = *sp + 1u;
    } else if first != INVALID {
        *node = first;
    } else if second != INVALID {
        *node = second;
    } else {
        if *sp == 0u {
            return false;
        }
        *sp = *sp - 1u;
        *node = (*stack)[min(*sp, STACK_SIZE - 1u)];
    }
    return true;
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
// tmin < t < tmax. Callers pass a constant, so each entry point compiles one variant.
fn traverse(ray: Ray, any_hit: bool) -> Hit {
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
        let near_is_left = tl <= tr;
        if !advance(select(next_r, next_l, near_is_left), select(next_l, next_r, near_is_left),
                    &walk_stack, &sp, &node) {
            break;
        }
    }
    return hit;
}

// The closest hit with tmin < t < tmax.
fn trace_closest(ray: Ray) -> Hit {
    return traverse(ray, false);
}

// Whether anything is hit with tmin < t < tmax (shadow rays); stops at the first hit.
fn trace_any(ray: Ray) -> bool {
    return traverse(ray, true).tri != INVALID;
}
