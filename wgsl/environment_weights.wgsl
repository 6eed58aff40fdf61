// The environment map's texel weights for drawing directions by them
// (src/solve/environment.rs, wgsl/shared/environment_sampling.wgsl): the largest luminance
// among the texel and its 8 neighbours x sin(theta) at its centre row (a texel's solid
// angle is (2 pi / W) (pi / H) sin theta). The largest of the neighbourhood, not the texel
// alone, because the radiance is read bilinearly (wgsl/shared/environment.wgsl): a point
// of texel t blends the 4 texel centres around it, all within t's 3 x 3, so the radiance
// anywhere in t is at most its weight's luminance, and the ratio of radiance to density
// that the draws' variance grows with stays bounded. With the texel's own luminance a sun
// of a few texels spread half its light into neighbours weighted as sky, which only the
// rare gather ray found (a floor under a 2 x 2-texel sun came out 0.95 of its irradiance
// on average, some pixels many times more). wgsl/scan_f32.wgsl then makes the weights
// cumulative in place.

#include "shared/dispatch.wgsl"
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
    let x = i32(t % environment.width);
    let y = t / environment.width;
    var luminance = 0.0;
    for (var dy = -1; dy <= 1; dy = dy + 1) {
        for (var dx = -1; dx <= 1; dx = dx + 1) {
            let c = max(environment_texel(x + dx, i32(y) + dy) * environment.scale, vec3<f32>(0.0));
            luminance = max(luminance, dot(c, vec3<f32>(0.2126, 0.7152, 0.0722)));
        }
    }
    let theta = (f32(y) + 0.5) / f32(environment.height) * ENV_PI;
    cdf[t] = luminance * sin(theta);
}
