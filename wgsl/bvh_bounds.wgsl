// BVH build, pass 1 (src/bvh/build.rs): the bounds of all triangle centroids, which the
// Morton codes of pass 2 are quantised in. One workgroup reduces 256 centroids in shared
// memory, then merges into the global box with integer atomics on order-preserving float
// bits (no float atomics needed).

#include "shared/dispatch.wgsl"
#include "shared/bvh_build.wgsl"
#include "shared/triangles.wgsl"

@group(0) @binding(0) var<uniform> params: BuildParams;
// 9 floats per triangle: corners v0, v1, v2 (scene order).
@group(0) @binding(1) var<storage, read> positions: array<f32>;
// [min.xyz, max.xyz] as ordered bits; the host sets min = 0xffffffff, max = 0 first.
@group(0) @binding(2) var<storage, read_write> centroid_bounds: array<atomic<u32>, 6>;

var<workgroup> wg_min: array<vec3<f32>, 256>;
var<workgroup> wg_max: array<vec3<f32>, 256>;

// Monotonic map of f32 to u32: a < b as floats iff ordered(a) < ordered(b) as integers.
fn ordered(f: f32) -> u32 {
    let b = bitcast<u32>(f);
    return select(b | 0x80000000u, ~b, (b & 0x80000000u) != 0u);
}

@compute @workgroup_size(256)
fn centroid_bounds_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 256u + lid;
    var lo = vec3<f32>(3.402823e38);
    var hi = vec3<f32>(-3.402823e38);
    if i < params.num_tris {
        let c = tri_centroid(i);
        lo = c;
        hi = c;
    }
    wg_min[lid] = lo;
    wg_max[lid] = hi;
    workgroupBarrier();
    for (var s = 128u; s > 0u; s = s >> 1u) {
        if lid < s {
            wg_min[lid] = min(wg_min[lid], wg_min[lid + s]);
            wg_max[lid] = max(wg_max[lid], wg_max[lid + s]);
        }
        workgroupBarrier();
    }
    if lid == 0u && wg_min[0].x <= wg_max[0].x {
        let m = wg_min[0];
        let x = wg_max[0];
        atomicMin(&centroid_bounds[0], ordered(m.x));
        atomicMin(&centroid_bounds[1], ordered(m.y));
        atomicMin(&centroid_bounds[2], ordered(m.z));
        atomicMax(&centroid_bounds[3], ordered(x.x));
        atomicMax(&centroid_bounds[4], ordered(x.y));
        atomicMax(&centroid_bounds[5], ordered(x.z));
    }
}
