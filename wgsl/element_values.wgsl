// What each element's basis function carries into the render (src/solve/render.rs), made
// once per render rather than at every element of every walk of wgsl/render_basis.wgsl
// (there, lambda, epsilon, k c rho H and the element's albedo were four loads per element
// visited; the same arithmetic here, so the image is the same bit for bit). Pixel mode only:
// basis mode reads lambda itself.
//   h_k = (lambda_k - epsilon_k) / rho_k, element k's indirect irradiance, with next-event
//   estimation (nee = 1) less the basis's estimate of the emitters' direct light,
//   (k c rho H)_k / rho_k, and with the environment's direct light per pixel
//   (environment = 1) less the basis's estimate of that, (k c rho S)_k / rho_k; 0 for a
//   black element (rho = 0 scatters nothing).

#include "shared/dispatch.wgsl"
#include "shared/site.wgsl"

// Keep in sync with src/solve/render.rs `ValueParams`.
struct ValueParams {
    count: u32,
    // 1: next-event estimation of the emitters' direct light.
    nee: u32,
    // 1: the environment's direct light estimated per pixel.
    environment: u32,
    pad1: u32,
}

@group(0) @binding(0) var<uniform> params: ValueParams;
@group(0) @binding(1) var<storage, read> elements: array<Site>;
@group(0) @binding(2) var<storage, read> lambda: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> epsilon: array<vec4<f32>>;
// With nee: k c rho H as coefficients (a placeholder otherwise).
@group(0) @binding(4) var<storage, read> emitted_once: array<vec4<f32>>;
// With environment: k c rho S as coefficients (a placeholder otherwise).
@group(0) @binding(5) var<storage, read> environment_once: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> values: array<vec4<f32>>;

@compute @workgroup_size(64)
fn values_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let k = linear_workgroup(wid, nwg) * 64u + lid;
    if k >= params.count {
        return;
    }
    let rho = elements[k].albedo;
    var scattered = lambda[k].xyz - epsilon[k].xyz;
    if params.nee != 0u {
        scattered = scattered - emitted_once[k].xyz;
    }
    if params.environment != 0u {
        scattered = scattered - environment_once[k].xyz;
    }
    values[k] = vec4<f32>(select(vec3<f32>(0.0), scattered / rho, rho > vec3<f32>(0.0)), 0.0);
}
