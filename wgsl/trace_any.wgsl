// Any-hit (shadow) queries for a batch of rays (src/trace.rs `RayCaster::encode_any`):
// occluded[i] = 1 when something lies on ray i with tmin < t < tmax, else 0.

#include "shared/dispatch.wgsl"
#include "shared/traverse4.wgsl"
#include "shared/batch4.wgsl"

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

// Rays 4i .. 4i + 3 in one any-hit walk (wgsl/shared/traverse4.wgsl `occluded4_opaque`, the
// walk wgsl/nee.wgsl's shadow rays take): src/trace.rs `Walk::Four`. As closest4_main, it
// traces its four rays in turn should the host run it on a tree with alpha tests.
@compute @workgroup_size(64)
fn any4_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = (linear_workgroup(wid, nwg) * 64u + lid) * 4u;
    let n = arrayLength(&rays);
    if i >= n {
        return;
    }
    if tests_alpha() {
        for (var k = i; k < min(i + 4u, n); k = k + 1u) {
            occluded[k] = select(0u, 1u, trace_any(rays[k]));
        }
        return;
    }
    let r = batch_rays4(i, n);
    let o = occluded4_opaque(batch_packet4(r), batch_tmax4(r));
    for (var k = 0u; k < min(4u, n - i); k = k + 1u) {
        occluded[i + k] = select(0u, 1u, o[k]);
    }
}
