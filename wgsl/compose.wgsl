// A frame as a weighted sum of per-group images (src/solve/superpose.rs): when lights
// change only in strength, the solution and every term of the render are linear in each
// group's strength (method.md M5: lambda = (I - R)^-1 epsilon, epsilon linear in the
// emission and the lights' intensities; M7's direct terms likewise), so
//   image(s) = sum_g s_g image_g
// with image_g the render with group g alone at strength 1. The gap fraction (.w) is the
// geometry's, the same in every group: taken from group 0.

#include "shared/dispatch.wgsl"

// Keep in sync with src/solve/superpose.rs `ComposeParams`.
struct ComposeParams {
    pixels: u32,
    groups: u32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<uniform> params: ComposeParams;
// s_g per group (rgb: a colour scale; w unused).
@group(0) @binding(1) var<storage, read> weights: array<vec4<f32>>;
// Group g's image at [g * pixels + i]: radiance (rgb), gap fraction (w).
@group(0) @binding(2) var<storage, read> images: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> frame: array<vec4<f32>>;

@compute @workgroup_size(64)
fn compose_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 64u + lid;
    if i >= params.pixels {
        return;
    }
    var acc = vec3<f32>(0.0);
    for (var g = 0u; g < params.groups; g = g + 1u) {
        acc = acc + weights[g].xyz * images[g * params.pixels + i].xyz;
    }
    frame[i] = vec4<f32>(acc, images[i].w);
}
