// The largest change of a workgroup's rows (Jacobi iterations, wgsl/jacobi.wgsl and
// wgsl/jacobi_sparse.wgsl), for the convergence test of wgsl/jacobi_gate.wgsl: a tree
// reduction in shared memory over the 64 invocations. Call from uniform control flow.

var<workgroup> wg_change: array<vec2<f32>, 64>;

// The change that marks a non-finite result (the iteration diverged). WGSL lets an
// implementation assume that floats are finite, so a NaN could vanish in a max; the flag is
// a finite value above any real change (those are capped at 1e30 below).
const NON_FINITE_CHANGE: f32 = 3.0e38;

// Whether any channel is infinite or NaN, read from the bits (an exponent of all ones),
// which no floating-point assumption can fold away.
fn any_non_finite(v: vec3<f32>) -> bool {
    let exponent = bitcast<vec3<u32>>(v) & vec3<u32>(0x7f800000u);
    return any(exponent == vec3<u32>(0x7f800000u));
}

// (max relative change, max absolute change) of `next` against `old` over the channels;
// both NON_FINITE_CHANGE when `next` is not finite.
fn channel_change(next: vec3<f32>, old: vec3<f32>) -> vec2<f32> {
    if any_non_finite(next) {
        return vec2<f32>(NON_FINITE_CHANGE);
    }
    let diff = abs(next - old);
    let rel = diff / max(abs(next), vec3<f32>(1e-30));
    let c = vec2<f32>(max(rel.x, max(rel.y, rel.z)), max(diff.x, max(diff.y, diff.z)));
    return min(c, vec2<f32>(1e30));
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
