// BVH build, pass 5 (src/bvh/build.rs): node boxes, bottom-up. One thread per leaf writes
// its triangle's box and climbs; at each internal node the first child to arrive stops and
// the second merges both boxes and carries on (Karras, HPG 2012, section 4), so every node
// is computed once, by a thread that knows both children are done.
//
// Boxes are read and written with atomics: WGSL has no memory fences across workgroups,
// and atomic accesses to one location are coherent, so the merging thread sees the box
// its sibling stored before that sibling touched the shared counter.

#include "shared/dispatch.wgsl"
#include "shared/triangles.wgsl"
#include "shared/bvh_build.wgsl"
#include "shared/bvh_types.wgsl"

@group(0) @binding(0) var<uniform> params: BuildParams;
@group(0) @binding(1) var<storage, read> positions: array<f32>;
@group(0) @binding(2) var<storage, read> values: array<u32>;
@group(0) @binding(3) var<storage, read> children: array<vec2<u32>>;
@group(0) @binding(4) var<storage, read> parents: array<u32>;
// 6 floats (as bits) per node: internal nodes 0..n-2 first, then leaves at n-1+j.
@group(0) @binding(5) var<storage, read_write> boxes: array<atomic<u32>>;
// Arrival counters per internal node, zeroed by the host before the pass.
@group(0) @binding(6) var<storage, read_write> arrivals: array<atomic<u32>>;

fn store_box(node: u32, lo: vec3<f32>, hi: vec3<f32>) {
    let b = node * 6u;
    atomicStore(&boxes[b], bitcast<u32>(lo.x));
    atomicStore(&boxes[b + 1u], bitcast<u32>(lo.y));
    atomicStore(&boxes[b + 2u], bitcast<u32>(lo.z));
    atomicStore(&boxes[b + 3u], bitcast<u32>(hi.x));
    atomicStore(&boxes[b + 4u], bitcast<u32>(hi.y));
    atomicStore(&boxes[b + 5u], bitcast<u32>(hi.z));
}

fn load_lo(node: u32) -> vec3<f32> {
    let b = node * 6u;
    return vec3<f32>(bitcast<f32>(atomicLoad(&boxes[b])), bitcast<f32>(atomicLoad(&boxes[b + 1u])),
                     bitcast<f32>(atomicLoad(&boxes[b + 2u])));
}

fn load_hi(node: u32) -> vec3<f32> {
    let b = node * 6u + 3u;
    return vec3<f32>(bitcast<f32>(atomicLoad(&boxes[b])), bitcast<f32>(atomicLoad(&boxes[b + 1u])),
                     bitcast<f32>(atomicLoad(&boxes[b + 2u])));
}

// Node id in `boxes` numbering for a child reference.
fn box_slot(child: u32) -> u32 {
    if (child & LEAF_BIT) != 0u {
        return params.num_tris - 1u + (child & ~LEAF_BIT);
    }
    return child;
}

@compute @workgroup_size(256)
fn refit_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let j = linear_workgroup(wid, nwg) * 256u + lid;
    let n = params.num_tris;
    if j >= n {
        return;
    }
    let v = tri_corners(values[j]);
    let v0 = v[0];
    let v1 = v[1];
    let v2 = v[2];
    store_box(n - 1u + j, min(v0, min(v1, v2)), max(v0, max(v1, v2)));
    if n == 1u {
        return;
    }
    var node = parents[n - 1u + j];
    // At most one climb per level; the bound only guards against a corrupt tree.
    for (var step = 0u; step < 128u; step = step + 1u) {
        if atomicAdd(&arrivals[node], 1u) == 0u {
            return; // the sibling subtree is not done yet; its thread will continue
        }
        let c = children[node];
        let a = box_slot(c.x);
        let z = box_slot(c.y);
        store_box(node, min(load_lo(a), load_lo(z)), max(load_hi(a), load_hi(z)));
        if node == 0u {
            return;
        }
        node = parents[node];
    }
}
