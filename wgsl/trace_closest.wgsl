// Closest-hit queries for a batch of rays (src/trace.rs `RayCaster::encode_closest`).
// The host binds a range of at most one binding's worth of rays per dispatch, so the batch
// size is arrayLength(&rays).

#include "shared/dispatch.wgsl"
#include "shared/traverse.wgsl"

@group(0) @binding(10) var<storage, read> rays: array<Ray>;
@group(0) @binding(11) var<storage, read_write> hits: array<Hit>;

@compute @workgroup_size(64)
fn closest_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 64u + lid;
    if i >= arrayLength(&rays) {
        return;
    }
    hits[i] = trace_closest(rays[i]);
}
