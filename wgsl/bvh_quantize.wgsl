// BVH build, last pass (src/bvh/build.rs `BvhBuilder::quantize`): the nodes traversal
// reads. Each 64-byte BvhNode becomes a 32-byte QNode whose two child boxes are 16-bit
// integers on a grid over the root's box, so a node is two 16-byte loads instead of four:
// CPU adapters such as lavapipe turn each 32-bit lane of a divergent load into a gather,
// and the node loads are most of a traversal step there.
//
// The grid (per axis, the same arithmetic as the CPU twin `quantize_nodes` in
// src/bvh/mod.rs, which tests compare with this pass exactly):
//   step = the power of two at or above max(extent * 2^-16 * (1 + 2^-10), max|coord| * 2^-23)
//   base = floor(root min / step)
//   a box [lo, hi] is stored as floor(lo / step) - base, ceil(hi / step) - base.
// With a power-of-two step every product is exact, base + q stays below 2^24 (so it is an
// exact f32), and traversal's (base + q) * step is exactly the grid point: the stored box
// contains the float box, with no rounding margin to reason about. The range is at most
// extent / step + 2 < 65,474 steps, so it fits 16 bits.

#include "shared/dispatch.wgsl"
#include "shared/bvh_build.wgsl"
#include "shared/bvh_types.wgsl"

@group(0) @binding(0) var<uniform> params: BuildParams;
@group(0) @binding(1) var<storage, read> nodes0: array<BvhNode>;
@group(0) @binding(2) var<storage, read> nodes1: array<BvhNode>;
@group(0) @binding(3) var<storage, read_write> qnodes0: array<vec4<u32>>;
@group(0) @binding(4) var<storage, read_write> qnodes1: array<vec4<u32>>;
// Only the grid is written (by invocation 0); the counts were written by the host.
@group(0) @binding(5) var<storage, read_write> bvh_info: BvhInfo;

fn node(i: u32) -> BvhNode {
    if i >= params.node_split {
        return nodes1[i - params.node_split];
    }
    return nodes0[i];
}

// The smallest power of two >= x (x positive and normal), and its inverse: both exact.
fn pow2_ceil(x: f32) -> vec2<f32> {
    let bits = bitcast<u32>(x);
    var e = bits & 0x7f800000u;
    if (bits & 0x007fffffu) != 0u {
        e = e + 0x00800000u;
    }
    return vec2<f32>(bitcast<f32>(e), bitcast<f32>(0x7f000000u - e));
}

fn quantize(lo: vec3<f32>, hi: vec3<f32>, inv: vec3<f32>, base: vec3<i32>) -> vec3<u32> {
    let qlo = clamp(vec3<i32>(floor(lo * inv)) - base, vec3<i32>(0), vec3<i32>(65535));
    let qhi = clamp(vec3<i32>(ceil(hi * inv)) - base, vec3<i32>(0), vec3<i32>(65535));
    let q = vec3<u32>(qlo);
    let r = vec3<u32>(qhi);
    return vec3<u32>(q.x | (q.y << 16u), q.z | (r.x << 16u), r.y | (r.z << 16u));
}

@compute @workgroup_size(256)
fn quantize_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = params.first + linear_workgroup(wid, nwg) * 256u + lid;
    let num_nodes = max(params.num_tris, 2u) - 1u;
    if i >= num_nodes {
        return;
    }
    // The root's box: the union of its children (a one-triangle root has only the left).
    let root = node(0u);
    var bmin = root.lmin;
    var bmax = root.lmax;
    if root.right != INVALID {
        bmin = min(bmin, root.rmin);
        bmax = max(bmax, root.rmax);
    }
    let extent = bmax - bmin;
    let big = max(abs(bmin), abs(bmax));
    let want = max(max(extent * (1.0009765625 / 65536.0), big * (1.0 / 8388608.0)),
                   vec3<f32>(bitcast<f32>(0x0d800000u))); // 2^-100: a flat axis at 0 still has a step
    let sx = pow2_ceil(want.x);
    let sy = pow2_ceil(want.y);
    let sz = pow2_ceil(want.z);
    let step = vec3<f32>(sx.x, sy.x, sz.x);
    let inv = vec3<f32>(sx.y, sy.y, sz.y);
    let base = vec3<i32>(floor(bmin * inv));
    if i == 0u {
        bvh_info.grid_base = base;
        bvh_info.grid_step = step;
    }
    let nd = node(i);
    let l = quantize(nd.lmin, nd.lmax, inv, base);
    let r = quantize(nd.rmin, nd.rmax, inv, base);
    let a = vec4<u32>(l, nd.left);
    let b = vec4<u32>(r, nd.right);
    if i >= params.node_split {
        let k = (i - params.node_split) * 2u;
        qnodes1[k] = a;
        qnodes1[k + 1u] = b;
    } else {
        qnodes0[i * 2u] = a;
        qnodes0[i * 2u + 1u] = b;
    }
}
