// The emitted light each receiver gathers, evaluated exactly where its gather rays land
// (src/solve/transfer.rs `GatherTransfer::emission`; method.md M5):
//   H_i = (1 / M) sum over the M rays of receiver i of E(y), E = pi L_e at the hit y,
// the same rays (same seed and slots) as wgsl/gather.wgsl's row i of R. The solve then
// iterates only the reflected light, u = k c rho H + epsilon_P + R u, and adds the
// emission back (lambda = u + E, wgsl/combine_light.wgsl): an emitter's light reaches a
// receiver at its true strength, not through the basis on the emitter, which spreads it
// onto whatever other surface lies within the emitter's elements' support (a light quad
// 1 cm under a ceiling shares its basis with the ceiling hidden behind it).
//   A miss, or the back of a single-sided surface, gathers nothing (as in R).
// Apart from H, the environment's light (src/scene/environment.rs) where the same rays miss:
//   S_i = (1 / M) sum over the misses of pi L_env(dir),
// the irradiance of the unoccluded part of the hemisphere, by the same cosine-weighted
// estimate (pdf cos / pi). With an environment map whose directions are also drawn by its
// texel weights (K of them, wgsl/environment_sample.wgsl, which adds its share next), each
// miss is weighted by the balance heuristic instead: pi L / M becomes
// L cos / (M cos / pi + K p_env). It is kept apart from H because each has its own
// per-pixel estimate that replaces it in the render (next-event estimation for H,
// wgsl/environment_sample.wgsl for S; src/solve/pipeline.rs `Solver::light`).

#include "shared/dispatch.wgsl"
#include "shared/ray.wgsl"
#include "shared/bvh_types.wgsl"
#include "shared/material.wgsl"
#include "shared/gather_params.wgsl"
#include "shared/site.wgsl"
#include "shared/environment.wgsl"
#include "shared/environment_sampling.wgsl"

const PI: f32 = 3.141592653589793;

@group(0) @binding(0) var<uniform> params: GatherParams;
@group(0) @binding(1) var<storage, read> material_ids: array<u32>;
@group(0) @binding(2) var<storage, read> materials: array<GpuMaterial>;
@group(0) @binding(3) var<storage, read> corner_attrs0: array<f32>;
// The rest of the corner attributes, past the first binding (wgsl/shared/material.wgsl).
@group(0) @binding(4) var<storage, read> corner_attrs1: array<f32>;
@group(0) @binding(5) var<storage, read> texels: array<u32>;
@group(0) @binding(6) var<storage, read> rays: array<Ray>;
@group(0) @binding(7) var<storage, read> hits: array<Hit>;
@group(0) @binding(8) var<storage, read> surfaces: array<Surface>;
// (H_i.rgb, 0) per element; this chunk writes rows first_receiver .. + receivers.
@group(0) @binding(9) var<storage, read_write> gathered: array<vec4<f32>>;
@group(0) @binding(10) var<uniform> environment: EnvironmentParams;
@group(0) @binding(11) var<storage, read> environment_texels: array<vec4<f32>>;
// (S_i.rgb, 0) per element, rows as `gathered`.
@group(0) @binding(12) var<storage, read_write> environment_light: array<vec4<f32>>;
// The receivers (their shading normals: the rays' cosine) and the map's cumulative texel
// weights, for the weight of a miss when directions are also drawn from the map.
@group(0) @binding(13) var<storage, read> sites: array<Site>;
@group(0) @binding(14) var<storage, read> cdf: array<f32>;

@compute @workgroup_size(64)
fn gather_emission_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let r = linear_workgroup(wid, nwg) * 64u + lid;
    if r >= params.receivers {
        return;
    }
    let m = params.rays_per_receiver;
    var sum = vec3<f32>(0.0);
    var sky = vec3<f32>(0.0);
    let normal = sites[params.first_receiver + r].normal;
    for (var j = 0u; j < m; j = j + 1u) {
        let q = r * m + j;
        let h = hits[q];
        if h.tri == INVALID {
            // A ray wgsl/gather.wgsl did not cast (tmax 0: its direction was below the
            // geometric surface) left nothing, and sees no sky either.
            if rays[q].tmax > 0.0 {
                var weight = 1.0;
                if environment.samples > 0u {
                    let d = normalize(rays[q].dir);
                    let c = max(dot(normal, d), 0.0);
                    let mf = f32(m);
                    weight = select(0.0, c * mf / (PI * (mf * c / PI
                        + f32(environment.samples) * environment_pdf(d))), c > 0.0);
                }
                sky = sky + environment_texel_radiance(rays[q].dir) * weight;
            }
            continue;
        }
        // The face the ray arrives at: the back of a single-sided surface emits nothing.
        if dot(surfaces[q].normal, rays[q].dir) > 0.0 && !is_double_sided(h.tri) {
            continue;
        }
        sum = sum + eval_emission(h.tri, vec3<f32>(1.0 - h.u - h.v, h.u, h.v));
    }
    gathered[params.first_receiver + r] = vec4<f32>(PI * sum / f32(m), 0.0);
    environment_light[params.first_receiver + r] = vec4<f32>(PI * sky / f32(m), 0.0);
}
