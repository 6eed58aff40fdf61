// Put the sites in the leaf order of the BVH built over them (Morton order: the builder
// sorts its primitives by Morton code before clustering, wgsl/bvh_pack.wgsl), and relabel
// the tree's leaves to match; src/solve/radii.rs `RadiusFinder::compute_ordered`.
//
// Why: consecutive elements are then neighbours on the surface, so the invocations of one
// SIMD group or warp (consecutive elements in every per-element stage) start their walks
// close together and read nearby memory: the k-nearest search of wgsl/radii.wgsl, the
// pairwise estimator's rays to consecutive targets, the rows the Jacobi iteration gathers.
// Measured on lavapipe (BENCHMARKS.md, "Element order"): radii 1.7x, the whole solve 1.2x.
//
// Leaf k moves the site it names to slot k and then names k: the tree's boxes do not
// change, so it stays a valid tree of the reordered sites.

#include "shared/dispatch.wgsl"
#include "shared/bvh_types.wgsl"
#include "shared/site.wgsl"

@group(0) @binding(0) var<uniform> bvh_info: BvhInfo;
// The tree's leaves: 3 vec4 per TriAccel, the id in the first one's w, split across two
// bindings at bvh_info.tri_split. Read as u32, so the ids are moved as bits (a float store of an
// id's bit pattern, a denormal, could be flushed to zero).
@group(0) @binding(1) var<storage, read_write> bvh_tris0: array<vec4<u32>>;
@group(0) @binding(2) var<storage, read_write> bvh_tris1: array<vec4<u32>>;
@group(0) @binding(3) var<storage, read> sites_in: array<Site>;
@group(0) @binding(4) var<storage, read_write> sites_out: array<Site>;

@compute @workgroup_size(256)
fn order_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let k = linear_workgroup(wid, nwg) * 256u + lid;
    if k >= bvh_info.num_tris {
        return;
    }
    if k < bvh_info.tri_split {
        let a = bvh_tris0[k * 3u];
        sites_out[k] = sites_in[a.w];
        bvh_tris0[k * 3u] = vec4<u32>(a.xyz, k);
    } else {
        let j = (k - bvh_info.tri_split) * 3u;
        let a = bvh_tris1[j];
        sites_out[k] = sites_in[a.w];
        bvh_tris1[j] = vec4<u32>(a.xyz, k);
    }
}
