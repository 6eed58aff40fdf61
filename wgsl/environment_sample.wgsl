// The environment's light at each element by directions drawn from its map
// (src/solve/environment.rs), the second technique of a multiple-importance-sampled
// estimate of S_i = integral of L_env(w) V(w) cos(w) dw (Veach & Guibas 1995, the balance
// heuristic with sample counts): the gather rays (M per element, density cos / pi,
// wgsl/gather_emission.wgsl) and K directions drawn by the map's texel weights
// (wgsl/shared/environment_sampling.wgsl), each sample weighted
//   L V cos / (M cos / pi + K p_env)
// whichever technique drew it. A small bright source (a sun) that M cosine rays would
// rarely find is then found by the K draws, and a dim wide sky by the cosine rays. Each
// draw is a shadow ray to infinity, its transmittance through cut-out or blended surfaces
// as the punctual lights' (wgsl/emission.wgsl). Adds to `environment_light`, which
// gather_emission.wgsl wrote for the same elements first.
//   The render's pixel sites (pixel mode with --nee) take both techniques here, C cosine
// rays as shadow rays to infinity and K draws, each weighted L V cos / (C cos / pi + K p_env):
// the environment's direct irradiance at the pixel, with sharp shadows, written or added to
// the next-event estimate's buffer (src/solve/render.rs).

#include "shared/dispatch.wgsl"
#include "shared/traverse.wgsl"
#include "shared/triangles.wgsl"
#include "shared/site.wgsl"
#include "shared/site_face.wgsl"
#include "shared/rng.wgsl"
#include "shared/environment.wgsl"
#include "shared/environment_sampling.wgsl"

const PI: f32 = 3.141592653589793;
const NO_LIMIT: f32 = 3.402823e38;

// Keep in sync with src/solve/environment.rs `SampleParams`.
struct SampleParams {
    count: u32,
    // The first site of this dispatch (src/solve/environment.rs splits them into ranges).
    first: u32,
    // M: the cosine rays per site of the other technique (the gather rays, or `cosine`).
    rays_per_receiver: u32,
    seed: u32,
    // C: cosine rays cast here (0 for elements, whose gather rays were cast already).
    cosine: u32,
    // K: directions drawn from the map per site (0 without a map).
    draws: u32,
    // 1: add to `environment_light`; 0: overwrite it.
    accumulate: u32,
    pad0: u32,
    // This dispatch's share: cosine rays cosine_from .. cosine_to of C and draws
    // draws_from .. draws_to of K (src/solve/environment.rs runs at most
    // NEE_RAYS_PER_DISPATCH a site per dispatch: llvmpipe ends an invocation's loops after
    // 65,535 iterations in all, and each ray's traversal takes hundreds).
    cosine_from: u32,
    cosine_to: u32,
    draws_from: u32,
    draws_to: u32,
}

@group(0) @binding(10) var<uniform> params: SampleParams;
@group(0) @binding(11) var<storage, read> positions: array<f32>;
@group(0) @binding(12) var<storage, read> sites: array<Site>;
@group(0) @binding(13) var<uniform> environment: EnvironmentParams;
@group(0) @binding(14) var<storage, read> environment_texels: array<vec4<f32>>;
@group(0) @binding(15) var<storage, read> cdf: array<f32>;
@group(0) @binding(16) var<storage, read_write> environment_light: array<vec4<f32>>;

@compute @workgroup_size(64)
fn sample_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = params.first + linear_workgroup(wid, nwg) * 64u + lid;
    if i >= params.count {
        return;
    }
    let s = sites[i];
    if s.tri == INVALID {
        if params.accumulate == 0u {
            environment_light[i] = vec4<f32>(0.0);
        }
        return;
    }
    let ng = face_normal(s);
    let origin = offset_ray_origin(s.position, ng);
    let k_draws = params.draws;
    let m = f32(params.rays_per_receiver);
    var sum = vec3<f32>(0.0);
    // The cosine rays (pixel sites): stratified on a grid as the gather rays.
    let c_rays = params.cosine;
    for (var j = params.cosine_from; j < params.cosine_to; j = j + 1u) {
        let g = (i * c_rays + j) ^ 0x9e3779b9u;
        let u = grid_stratified(j, c_rays, vec2<f32>(rand01(params.seed, g, 3u), rand01(params.seed, g, 4u)));
        let d = cosine_direction(s.normal, min(u.x, 0.99999994), u.y);
        let c = dot(s.normal, d);
        if c <= 0.0 || dot(ng, d) <= 0.0 {
            continue;
        }
        let passed = transmittance(Ray(origin, 0.0, d, NO_LIMIT));
        if passed <= 0.0 {
            continue;
        }
        let p = m * c / PI + f32(k_draws) * environment_pdf(d);
        sum = sum + environment_texel_radiance(d) * (c * passed / p);
    }
    for (var k = params.draws_from; k < params.draws_to; k = k + 1u) {
        let g = i * k_draws + k;
        // Stratified over the cumulative weights: each draw its 1/K of the light.
        let u0 = (f32(k) + rand01(params.seed, g, 0u)) / f32(k_draws);
        let drawn = environment_draw(min(u0, 0.99999994), rand01(params.seed, g, 1u),
                                     rand01(params.seed, g, 2u));
        let d = drawn.xyz;
        let c = dot(s.normal, d);
        // Behind the face (shading or geometric normal): none of the site's light.
        if drawn.w <= 0.0 || c <= 0.0 || dot(ng, d) <= 0.0 {
            continue;
        }
        let passed = transmittance(Ray(origin, 0.0, d, NO_LIMIT));
        if passed <= 0.0 {
            continue;
        }
        sum = sum + environment_texel_radiance(d) * (c * passed / (m * c / PI + f32(k_draws) * drawn.w));
    }
    var before = vec4<f32>(0.0);
    if params.accumulate != 0u {
        before = environment_light[i];
    }
    environment_light[i] = before + vec4<f32>(sum, 0.0);
}
