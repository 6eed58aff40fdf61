// BVH build, pass 6 (src/bvh/build.rs): the traversal layout. Each internal node becomes a
// BvhNode holding both children's boxes; each leaf's triangle is copied, in BVH order, as a
// TriAccel with its edges precomputed. Both arrays may be split across two bindings.

#include "shared/dispatch.wgsl"
#include "shared/triangles.wgsl"
#include "shared/store_node.wgsl"
#include "shared/bvh_build.wgsl"
#include "shared/bvh_types.wgsl"

@group(0) @binding(0) var<uniform> params: BuildParams;
@group(0) @binding(1) var<storage, read> positions: array<f32>;
@group(0) @binding(2) var<storage, read> values: array<u32>;
@group(0) @binding(3) var<storage, read> children: array<vec2<u32>>;
@group(0) @binding(4) var<storage, read> boxes: array<f32>;
@group(0) @binding(5) var<storage, read_write> nodes0: array<BvhNode>;
@group(0) @binding(6) var<storage, read_write> nodes1: array<BvhNode>;
@group(0) @binding(7) var<storage, read_write> tris0: array<TriAccel>;
@group(0) @binding(8) var<storage, read_write> tris1: array<TriAccel>;

fn box_slot(child: u32) -> u32 {
    if (child & LEAF_BIT) != 0u {
        return params.num_tris - 1u + (child & ~LEAF_BIT);
    }
    return child;
}

fn lo_of(slot: u32) -> vec3<f32> {
    return vec3<f32>(boxes[slot * 6u], boxes[slot * 6u + 1u], boxes[slot * 6u + 2u]);
}

fn hi_of(slot: u32) -> vec3<f32> {
    return vec3<f32>(boxes[slot * 6u + 3u], boxes[slot * 6u + 4u], boxes[slot * 6u + 5u]);
}

fn store_node(i: u32, nd: BvhNode) {
    store_node_split(i, params.node_split, nd);
}

@compute @workgroup_size(256)
fn pack_nodes_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 256u + lid;
    let n = params.num_tris;
    if n == 1u {
        // One triangle: a root whose only child is leaf 0.
        if i == 0u {
            let empty = vec3<f32>(0.0);
            store_node(0u, BvhNode(lo_of(0u), LEAF_BIT, hi_of(0u), INVALID, empty, 0u, empty, 0u));
        }
        return;
    }
    if i + 1u >= n {
        return;
    }
    let c = children[i];
    let a = box_slot(c.x);
    let z = box_slot(c.y);
    store_node(i, BvhNode(lo_of(a), c.x, hi_of(a), c.y, lo_of(z), 0u, hi_of(z), 0u));
}

@compute @workgroup_size(256)
fn pack_tris_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let j = linear_workgroup(wid, nwg) * 256u + lid;
    if j >= params.num_tris {
        return;
    }
    let id = values[j];
    let v = tri_corners(id);
    let v0 = v[0];
    let v1 = v[1];
    let v2 = v[2];
    let t = TriAccel(v0, id, v1 - v0, 0u, v2 - v0, 0u);
    if j < params.tri_split {
        tris0[j] = t;
    } else {
        tris1[j - params.tri_split] = t;
    }
}
