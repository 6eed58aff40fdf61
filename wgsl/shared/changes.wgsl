// The largest change of a workgroup's rows (Jacobi iterations, wgsl/jacobi.wgsl and
// wgsl/jacobi_sparse.wgsl), for the host's convergence test: a tree reduction in shared
// memory over the 64 invocations. Call from uniform control flow.

var<workgroup> wg_change: array<vec2<f32>, 64>;

// (max relative change, max absolute change) of `next` against `old` over the channels.
fn channel_change(next: vec3<f32>, old: vec3<f32>) -> vec2<f32> {
    let diff = abs(next - old);
    let rel = diff / max(abs(next), vec3<f32>(1e-30));
    return vec2<f32>(max(rel.x, max(rel.y, rel.z)), max(diff.x, max(diff.y, diff.z)));
}

fn workgroup_max_change(lid: u32, change: vec2<f32>) -> vec2<f32> {
    wg_change[lid] = change;
    workgroupBarrier();
    for (var s = 32u; s > 0u; s = s >> 1u) {
        if lid < s {
            wg_change[lid] = max(wg_change[lid], wg_change[lid + s]);
        }
        workgroupBarrier();
    }
    return wg_change[0];
}
