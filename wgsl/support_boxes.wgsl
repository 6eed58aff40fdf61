// Element supports as boxes for the grid over supports (method.md M6; src/solve/bases.rs,
// wgsl/support_grid.wgsl): each element's support ball's box, lower corner then upper.
// Support radius: alpha-dot (phi_L, K = 0 beyond 1) or 4 alpha (phi_G, a Euclidean bound
// since the site distance is never smaller).

#include "shared/dispatch.wgsl"
#include "shared/site.wgsl"
#include "shared/basis.wgsl"

// Keep in sync with src/solve/bases.rs `SupportParams`.
struct SupportParams {
    count: u32,
    basis: u32,
    // Cap on a support radius (an element with no neighbour at finite site distance would
    // have an infinite one): the scene's diagonal.
    max_radius: f32,
    pad: u32,
}

@group(0) @binding(0) var<uniform> params: SupportParams;
@group(0) @binding(1) var<storage, read> sites: array<Site>;
@group(0) @binding(2) var<storage, read> radii: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read_write> boxes: array<f32>;

fn support_radius(k: u32) -> f32 {
    let r = radii[k];
    if params.basis == BASIS_LEHTINEN {
        return min(r.y, params.max_radius);
    }
    return min(4.0 * min(r.x, params.max_radius), params.max_radius);
}

@compute @workgroup_size(256)
fn supports_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let k = linear_workgroup(wid, nwg) * 256u + lid;
    if k >= params.count {
        return;
    }
    let c = sites[k].position;
    let r = vec3<f32>(support_radius(k));
    let corners = array<vec3<f32>, 2>(c - r, c + r);
    for (var j = 0u; j < 2u; j = j + 1u) {
        boxes[k * 6u + j * 3u] = corners[j].x;
        boxes[k * 6u + j * 3u + 1u] = corners[j].y;
        boxes[k * 6u + j * 3u + 2u] = corners[j].z;
    }
}
