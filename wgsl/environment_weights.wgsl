// The environment map's texel weights for drawing directions by them
// (src/solve/environment.rs, wgsl/shared/environment_sampling.wgsl): the luminance of the
// texel's radiance (as the light reads it, nearest: wgsl/shared/environment.wgsl
// `environment_texel_radiance`) x sin(theta) at its centre row (a texel's solid angle is
// (2 pi / W) (pi / H) sin theta). wgsl/scan_f32.wgsl then makes them cumulative in place.

#include "shared/dispatch.wgsl"
#include "shared/color.wgsl"
#include "shared/environment.wgsl"

@group(0) @binding(0) var<uniform> environment: EnvironmentParams;
@group(0) @binding(1) var<storage, read> environment_texels: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> cdf: array<f32>;

@compute @workgroup_size(256)
fn weights_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let t = linear_workgroup(wid, nwg) * 256u + lid;
    if t >= environment.width * environment.height {
        return;
    }
    let y = t / environment.width;
    let theta = (f32(y) + 0.5) / f32(environment.height) * ENV_PI;
    cdf[t] = luminance(environment_texels[t].xyz * environment.scale) * sin(theta);
}
