// Scale per-element vectors by a per-element factor (src/solve/integrals.rs): the emission
// vector's values at the centroids become basis coefficients, epsilon'_i = c_i epsilon_i,
// where c_i = a_i / w_i is the element's share of the area over its integral (1 for the
// partitions of unity phi_L and phi_S; about 1/10 to 1/20 for phi_G with m = 10, whose
// elements overlap: method.md M4, M5).

#include "shared/dispatch.wgsl"

@group(0) @binding(0) var<storage, read> scale: array<f32>;
@group(0) @binding(1) var<storage, read> values: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> scaled: array<vec4<f32>>;

@compute @workgroup_size(64)
fn scale_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let k = linear_workgroup(wid, nwg) * 64u + lid;
    if k >= arrayLength(&scaled) {
        return;
    }
    scaled[k] = values[k] * scale[k];
}
