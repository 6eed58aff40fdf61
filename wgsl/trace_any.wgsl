// Any-hit (shadow) queries for a batch of rays (src/trace.rs `RayCaster::encode_any`):
// occluded[i] = 1 when something lies on ray i with tmin < t < tmax, else 0.

#include "shared/dispatch.wgsl"
#include "shared/traverse.wgsl"

@group(0) @binding(10) var<storage, read> rays: array<Ray>;
@group(0) @binding(11) var<storage, read_write> occluded: array<u32>;

@compute @workgroup_size(64)
fn any_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 64u + lid;
    if i >= arrayLength(&rays) {
        return;
    }
    occluded[i] = select(0u, 1u, trace_any(rays[i]));
}
