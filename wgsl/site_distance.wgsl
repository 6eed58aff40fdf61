// The site-distance debug view (seed paper figure 5; src/views.rs): at each camera hit x,
// with its normal turned towards the camera on double-sided surfaces, the Euclidean
// distance |x - q| and the normal-sensitive site distance of method.md M2,
//   ||x, q|| = |x - q| / max(0, n_x . n_q),
// from one site q. Out per pixel: (Euclidean, site distance or -1 where it is infinite,
// 1 where a surface with a site is seen else 0, n_x . n_q). A miss and the back of a
// single-sided surface (which carries no sites) are 0 in .z.

#include "shared/dispatch.wgsl"
#include "shared/bvh_types.wgsl"
#include "shared/ray.wgsl"

// Keep in sync with src/views.rs `DistanceParams`.
struct DistanceParams {
    // q's position.
    site: vec4<f32>,
    // q's unit normal.
    normal: vec4<f32>,
    pixels: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<uniform> params: DistanceParams;
@group(0) @binding(1) var<storage, read> rays: array<Ray>;
@group(0) @binding(2) var<storage, read> hits: array<Hit>;
@group(0) @binding(3) var<storage, read> surfaces: array<Surface>;
// Bit 0: double-sided, per material (src/gpu_scene.rs MATERIAL_DOUBLE_SIDED).
@group(0) @binding(4) var<storage, read> material_flags: array<u32>;
@group(0) @binding(5) var<storage, read_write> distances: array<vec4<f32>>;

@compute @workgroup_size(64)
fn distance_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 64u + lid;
    if i >= params.pixels {
        return;
    }
    let h = hits[i];
    if h.tri == INVALID {
        distances[i] = vec4<f32>(0.0);
        return;
    }
    let ray = rays[i];
    let s = surfaces[i];
    var n = s.normal;
    if dot(n, ray.dir) > 0.0 {
        if (material_flags[s.material] & 1u) == 0u {
            distances[i] = vec4<f32>(0.0);
            return;
        }
        n = -n;
    }
    let x = ray.origin + h.t * ray.dir;
    let e = length(x - params.site.xyz);
    let c = dot(n, params.normal.xyz);
    let d = select(-1.0, e / c, c > 0.0);
    distances[i] = vec4<f32>(e, d, 1.0, c);
}
