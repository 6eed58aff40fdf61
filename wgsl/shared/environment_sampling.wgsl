// Drawing directions by the environment map's texel weights, and that draw's density
// (src/solve/environment.rs; Pharr, Jakob & Humphreys, "Physically Based Rendering",
// 4th ed., 12.5 "Image infinite lights"): texel t is drawn with probability
// (cdf[t] - cdf[t - 1]) / cdf[last], the weights being wgsl/environment_weights.wgsl's
// luminance x sin(theta) (the texel's solid angle), then a point uniform in the texel's
// (u, v). A direction's density over solid angle is therefore
//   p(d) = P(t) W H / (2 pi^2 sin theta(d)),
// with the texel read from the stored cumulative sums themselves, so the density is the
// one the draw has up to the sums' rounding (wgsl/scan_f32.wgsl's sums may step down by
// an ulp between threads' runs; such a texel counts as 0). A stage that includes this file includes
// shared/environment.wgsl and declares `cdf: array<f32>` (the map's cumulative weights,
// W x H of them).

#include "shared/cdf.wgsl"

// Texel t's share of the draws.
fn environment_texel_probability(t: u32) -> f32 {
    let count = environment.width * environment.height;
    let total = cdf[count - 1u];
    if total <= 0.0 {
        return 0.0;
    }
    var below = 0.0;
    if t > 0u {
        below = cdf[t - 1u];
    }
    return max(cdf[t] - below, 0.0) / total;
}

// The density over solid angle of drawing world direction d (unit); 0 without draws.
fn environment_pdf(d: vec3<f32>) -> f32 {
    if environment.samples == 0u || environment.kind != ENVIRONMENT_MAP {
        return 0.0;
    }
    let sin_theta = sqrt(max(0.0, 1.0 - d.y * d.y));
    if sin_theta <= 0.0 {
        return 0.0;
    }
    let p = environment_texel_probability(environment_texel_index(d));
    return p * f32(environment.width * environment.height) / (2.0 * ENV_PI * ENV_PI * sin_theta);
}

// A world direction drawn by the texel weights from three uniform numbers in [0, 1), and
// its density (w); density 0 where nothing can be drawn (a black map).
fn environment_draw(u0: f32, u1: f32, u2: f32) -> vec4<f32> {
    let count = environment.width * environment.height;
    let total = cdf[count - 1u];
    if total <= 0.0 {
        return vec4<f32>(0.0, 1.0, 0.0, 0.0);
    }
    let t = cdf_find(u0 * total, count);
    let x = t % environment.width;
    let y = t / environment.width;
    let u = (f32(x) + u1) / f32(environment.width);
    let v = (f32(y) + u2) / f32(environment.height);
    // environment_uv inverted: u = 0.5 + atan2(mx, -mz) / (2 pi), v = theta / pi.
    let a = (u - 0.5) * 2.0 * ENV_PI;
    let theta = v * ENV_PI;
    let st = sin(theta);
    let m = vec3<f32>(sin(a) * st, cos(theta), -cos(a) * st);
    // Turned forward by the rotation (environment_uv turns world directions back).
    let d = vec3<f32>(environment.rot_cos * m.x + environment.rot_sin * m.z, m.y,
                      -environment.rot_sin * m.x + environment.rot_cos * m.z);
    let p = environment_texel_probability(t);
    if st <= 0.0 || p <= 0.0 {
        return vec4<f32>(d, 0.0);
    }
    return vec4<f32>(d, p * f32(count) / (2.0 * ENV_PI * ENV_PI * st));
}
