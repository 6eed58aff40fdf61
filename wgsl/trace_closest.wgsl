// Closest-hit queries for a batch of rays (src/trace.rs `RayCaster::encode_closest`).
// The host binds a range of at most one binding's worth of rays per dispatch, so the batch
// size is arrayLength(&rays).

#include "shared/dispatch.wgsl"
#include "shared/traverse4.wgsl"
#include "shared/batch4.wgsl"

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

// Rays 4i .. 4i + 3 in one walk (wgsl/shared/traverse4.wgsl): for batches whose neighbouring
// rays are alike (src/trace.rs `Walk::Four`). The host walks trees with alpha tests one ray
// an invocation (closest_main); should this run on one, it traces its four rays in turn.
@compute @workgroup_size(64)
fn closest4_main(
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
            hits[k] = trace_closest(rays[k]);
        }
        return;
    }
    let r = batch_rays4(i, n);
    let h = traverse4_opaque(batch_packet4(r), batch_tmax4(r));
    hits[i] = Hit(h.t.x, h.tri.x, h.u.x, h.v.x);
    if i + 1u < n {
        hits[i + 1u] = Hit(h.t.y, h.tri.y, h.u.y, h.v.y);
    }
    if i + 2u < n {
        hits[i + 2u] = Hit(h.t.z, h.tri.z, h.u.z, h.v.z);
    }
    if i + 3u < n {
        hits[i + 3u] = Hit(h.t.w, h.tri.w, h.u.w, h.v.w);
    }
}
