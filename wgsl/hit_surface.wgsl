// Surface attributes at closest hits (src/trace.rs `RayCaster::encode_surface`): the
// interpolated unit shading normal and the material of the hit triangle.

#include "shared/dispatch.wgsl"
#include "shared/bvh_types.wgsl"
#include "shared/ray.wgsl"

@group(0) @binding(0) var<storage, read> hits: array<Hit>;
// 9 floats per triangle: the shading normals of corners 0, 1, 2 (scene order).
@group(0) @binding(1) var<storage, read> normals: array<f32>;
@group(0) @binding(2) var<storage, read> material_ids: array<u32>;
@group(0) @binding(3) var<storage, read_write> surfaces: array<Surface>;

@compute @workgroup_size(64)
fn surface_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 64u + lid;
    if i >= arrayLength(&hits) {
        return;
    }
    let h = hits[i];
    if h.tri == INVALID {
        surfaces[i] = Surface(vec3<f32>(0.0), INVALID);
        return;
    }
    let b = h.tri * 9u;
    let n0 = vec3<f32>(normals[b], normals[b + 1u], normals[b + 2u]);
    let n1 = vec3<f32>(normals[b + 3u], normals[b + 4u], normals[b + 5u]);
    let n2 = vec3<f32>(normals[b + 6u], normals[b + 7u], normals[b + 8u]);
    let n = n0 * (1.0 - h.u - h.v) + n1 * h.u + n2 * h.v;
    let len = length(n);
    surfaces[i] = Surface(select(n0, n / len, len > 0.0), material_ids[h.tri]);
}
