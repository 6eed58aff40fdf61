// Sites as degenerate triangles (all three corners at the site), so the scene's BVH builder
// builds the point hierarchy the radius search needs (method.md M6: "the same GPU builder
// ... can build it"); src/solve/radii.rs.

#include "shared/dispatch.wgsl"
#include "shared/site.wgsl"

@group(0) @binding(0) var<storage, read> sites: array<Site>;
@group(0) @binding(1) var<storage, read_write> points: array<f32>;

@compute @workgroup_size(256)
fn points_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 256u + lid;
    if i >= arrayLength(&sites) {
        return;
    }
    let p = sites[i].position;
    for (var c = 0u; c < 3u; c = c + 1u) {
        points[i * 9u + c * 3u] = p.x;
        points[i * 9u + c * 3u + 1u] = p.y;
        points[i * 9u + c * 3u + 2u] = p.z;
    }
}
