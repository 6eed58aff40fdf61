// A BVH built by bvh_*.wgsl, as every walk over it reads it: the quantized nodes, the leaves,
// the walk's stack and its step. Walks over point trees (the k-nearest and radius queries
// over the sites) include this file, which owns bindings 0-4 (the tree), so their own
// bindings start at 5; ray traversal of the scene is wgsl/shared/traverse.wgsl. Host side:
// src/bvh/mod.rs `Bvh::bindings`.

#include "shared/bvh_types.wgsl"
#include "shared/boxes.wgsl"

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

// `advance` for a node's two children with the nearer one first, by the entry distances
// `t_left` and `t_right` (the ray walks: wgsl/shared/traverse.wgsl, traverse4.wgsl).
fn advance_nearer(left: u32, right: u32, t_left: f32, t_right: f32, sp: ptr<function, u32>,
                  node: ptr<function, u32>) -> bool {
    let near_is_left = t_left <= t_right;
    return advance(select(right, left, near_is_left), select(left, right, near_is_left),
                   &walk_stack, sp, node);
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
