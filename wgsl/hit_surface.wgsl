// Surface attributes at closest hits (src/trace.rs `RayCaster::encode_surface`): the
// interpolated unit shading normal and the material of the hit triangle.

#include "shared/dispatch.wgsl"
#include "shared/bvh_types.wgsl"
#include "shared/ray.wgsl"
#include "shared/surface.wgsl"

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
    surfaces[i] = Surface(shading_normal(h), material_ids[h.tri]);
}
