// BVH build, pass 2 (src/bvh/build.rs): a 30-bit Morton code per triangle centroid,
// quantised in the centroid bounds of pass 1, with the triangle index as the sort value
// (Karras, "Maximizing Parallelism in the Construction of BVHs, Octrees, and k-d Trees",
// HPG 2012, section 3).

#include "shared/dispatch.wgsl"
#include "shared/bvh_build.wgsl"
#include "shared/triangles.wgsl"

@group(0) @binding(0) var<uniform> params: BuildParams;
@group(0) @binding(1) var<storage, read> positions: array<f32>;
@group(0) @binding(2) var<storage, read> centroid_bounds: array<u32, 6>;
@group(0) @binding(3) var<storage, read_write> keys: array<u32>;
@group(0) @binding(4) var<storage, read_write> values: array<u32>;

fn unordered(u: u32) -> f32 {
    return bitcast<f32>(select(~u, u & 0x7fffffffu, (u & 0x80000000u) != 0u));
}

// Spread the low 10 bits of x so there are two zero bits between each.
fn expand_bits(x: u32) -> u32 {
    var v = x & 0x3ffu;
    v = (v * 0x00010001u) & 0xFF0000FFu;
    v = (v * 0x00000101u) & 0x0F00F00Fu;
    v = (v * 0x00000011u) & 0xC30C30C3u;
    v = (v * 0x00000005u) & 0x49249249u;
    return v;
}

@compute @workgroup_size(256)
fn morton_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 256u + lid;
    if i >= params.num_tris {
        return;
    }
    let lo = vec3<f32>(unordered(centroid_bounds[0]), unordered(centroid_bounds[1]),
                       unordered(centroid_bounds[2]));
    let hi = vec3<f32>(unordered(centroid_bounds[3]), unordered(centroid_bounds[4]),
                       unordered(centroid_bounds[5]));
    let c = tri_centroid(i);
    // A flat axis (extent 0) quantises to 0 instead of dividing by zero.
    let extent = hi - lo;
    let rel = select(vec3<f32>(0.0), (c - lo) / extent, extent > vec3<f32>(0.0));
    let q = vec3<u32>(clamp(rel * 1024.0, vec3<f32>(0.0), vec3<f32>(1023.0)));
    keys[i] = (expand_bits(q.x) << 2u) | (expand_bits(q.y) << 1u) | expand_bits(q.z);
    values[i] = i;
}
