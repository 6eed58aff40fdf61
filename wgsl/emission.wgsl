// The emission vector (method.md M5; src/solve/emission.rs): epsilon_i = E_i + rho_i *
// (direct irradiance at site i from the punctual lights), with E = pi L_e and one shadow
// ray per light (any-hit, from a self-intersection-free origin on the site's face).

#include "shared/dispatch.wgsl"
#include "shared/traverse.wgsl"
#include "shared/triangles.wgsl"
#include "shared/site.wgsl"
#include "shared/site_face.wgsl"
#include "shared/lights.wgsl"

const PI: f32 = 3.141592653589793;

// Keep in sync with src/solve/emission.rs `EmissionParams`.
struct EmissionParams {
    count: u32,
    num_lights: u32,
    // The first site of this dispatch (src/solve/emission.rs splits the sites into ranges).
    first: u32,
    // This dispatch's lights, light_from .. light_to (at most NEE_RAYS_PER_DISPATCH: a
    // shadow ray each, and llvmpipe ends an invocation's loops after 65,535 iterations in
    // all); the first range writes the site's values, the others add to them.
    light_from: u32,
    light_to: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(10) var<uniform> params: EmissionParams;
@group(0) @binding(11) var<storage, read> positions: array<f32>;
@group(0) @binding(12) var<storage, read> sites: array<Site>;
@group(0) @binding(13) var<storage, read> lights: array<GpuLight>;
// Per site: (epsilon.rgb, 0) and the direct irradiance (rgb, 0) on its own.
@group(0) @binding(14) var<storage, read_write> epsilon: array<vec4<f32>>;
@group(0) @binding(15) var<storage, read_write> direct_irradiance: array<vec4<f32>>;
// Per site: the emission alone, E = pi L_e (rgb, 0): what next-event estimation takes out
// of the basis's indirect term (wgsl/nee.wgsl).
@group(0) @binding(16) var<storage, read_write> emitted: array<vec4<f32>>;

@compute @workgroup_size(64)
fn emission_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = params.first + linear_workgroup(wid, nwg) * 64u + lid;
    if i >= params.count {
        return;
    }
    let s = sites[i];
    let first_range = params.light_from == 0u;
    if s.tri == INVALID {
        // No surface (a camera ray that missed, in pixel mode).
        if first_range {
            direct_irradiance[i] = vec4<f32>(0.0);
            epsilon[i] = vec4<f32>(0.0);
            emitted[i] = vec4<f32>(0.0);
        }
        return;
    }
    let ng = face_normal(s);
    let origin = offset_ray_origin(s.position, ng);
    var irradiance = vec3<f32>(0.0);
    for (var k = params.light_from; k < params.light_to; k = k + 1u) {
        let ls = sample_light(lights[k], s.position);
        let cosine = dot(s.normal, ls.dir);
        // Light from behind the face (shading or geometric normal) does not reach it.
        if cosine <= 0.0 || dot(ng, ls.dir) <= 0.0 || all(ls.irradiance == vec3<f32>(0.0)) {
            continue;
        }
        let shadow = Ray(origin, 0.0, ls.dir, ls.dist * (1.0 - 1e-5));
        let passed = transmittance(shadow);
        if passed > 0.0 {
            irradiance = irradiance + ls.irradiance * (cosine * passed);
        }
    }
    if first_range {
        direct_irradiance[i] = vec4<f32>(irradiance, 0.0);
        epsilon[i] = vec4<f32>(PI * s.emission + s.albedo * irradiance, 0.0);
        emitted[i] = vec4<f32>(PI * s.emission, 0.0);
    } else {
        direct_irradiance[i] = direct_irradiance[i] + vec4<f32>(irradiance, 0.0);
        epsilon[i] = epsilon[i] + vec4<f32>(s.albedo * irradiance, 0.0);
    }
}
