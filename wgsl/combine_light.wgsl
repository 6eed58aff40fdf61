// One element-wise combination of the light vectors of the gather solve
// (src/solve/pipeline.rs `Solver::light`, wgsl/gather_emission.wgsl), per element i:
//   out_i = a_scale a_i + e_scale c_i E_i + h_scale c_i rho_i H_i + s_scale c_i rho_i S_i
// with c_i the row scale (1, or phi_G's values-to-coefficients factor), E_i the site's
// emission (pi L_e), H_i the emission its gather rays found, S_i the environment's light
// where they missed. The solve uses it four ways:
//   right-hand side  b = epsilon - c E + k c rho (H + S)   (the reflected light's source)
//   warm start       u0 = lambda - c E
//   solution         lambda = u + c E
//   emitters' direct D = k c rho H                 (what next-event estimation replaces)

#include "shared/dispatch.wgsl"
#include "shared/site.wgsl"

// Keep in sync with src/solve/emission.rs `CombineParams` (32 bytes).
struct CombineParams {
    count: u32,
    a_scale: f32,
    e_scale: f32,
    h_scale: f32,
    s_scale: f32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<uniform> params: CombineParams;
@group(0) @binding(1) var<storage, read> sites: array<Site>;
@group(0) @binding(2) var<storage, read> row_scale: array<f32>;
@group(0) @binding(3) var<storage, read> a: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> emitted: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> gathered: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> environment_light: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> combined: array<vec4<f32>>;

@compute @workgroup_size(64)
fn combine_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 64u + lid;
    if i >= params.count {
        return;
    }
    let c = row_scale[i];
    let v = params.a_scale * a[i].xyz + params.e_scale * c * emitted[i].xyz
        + params.h_scale * c * sites[i].albedo * gathered[i].xyz
        + params.s_scale * c * sites[i].albedo * environment_light[i].xyz;
    combined[i] = vec4<f32>(v, 0.0);
}
