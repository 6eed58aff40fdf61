// phi_L's support bounded by what its centroid sees (`--radius-occlusion K`, beyond
// method.md M3; src/solve/occlusion.rs): alpha-dot_i <- min(alpha-dot_i, K H_i), H_i the
// harmonic mean of the distances that OCCLUSION_RAYS cosine rays from centroid i travel
// before they hit anything (rays that leave the scene add nothing to the mean of 1 / t).
// It is the validity radius of Ward, Rubinstein and Clear's irradiance cache ("A Ray
// Tracing Solution for Diffuse Interreflection", SIGGRAPH 1988): a point close to other
// geometry sees light that changes over a short distance, so its value must not be spread
// far. Here it keeps an element whose centroid lies in a narrow gap (the ceiling above a
// light quad hung 1 cm under it, a wall behind a picture) from smearing the gap's light,
// or its darkness, over the open surface beside the gap, which no nominal radius (the
// distance to the m-th neighbour, blind to occluders) can tell apart from it.
//
// The rays are wgsl/gather.wgsl's `rays_main` (stratified cosine rays from the site's
// self-intersection-free origin) with a seed of their own; this pass reads their hits. A
// radius never shrinks below 1 / MIN_SHARE of its nominal value: an element whose support
// vanishes would hold a coefficient no point reads.

#include "shared/dispatch.wgsl"
#include "shared/bvh_types.wgsl"
#include "shared/ray.wgsl"

const MIN_SHARE: f32 = 8.0;

// Keep in sync with src/solve/occlusion.rs `OcclusionParams`.
struct OcclusionParams {
    // This chunk's sites, first_site .. first_site + sites (hit slot r * rays + j).
    first_site: u32,
    sites: u32,
    rays_per_site: u32,
    // K: the support reaches at most K harmonic-mean distances.
    reach: f32,
}

@group(0) @binding(0) var<uniform> params: OcclusionParams;
@group(0) @binding(1) var<storage, read> hits: array<Hit>;
// (alpha, alpha-dot) per site (wgsl/radii.wgsl); alpha-dot is bounded in place.
@group(0) @binding(2) var<storage, read_write> radii: array<vec2<f32>>;
// The radii bounded so far.
@group(0) @binding(3) var<storage, read_write> bounded: array<atomic<u32>, 1>;

@compute @workgroup_size(64)
fn bound_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let r = linear_workgroup(wid, nwg) * 64u + lid;
    if r >= params.sites {
        return;
    }
    let m = params.rays_per_site;
    var inverse_sum = 0.0;
    for (var j = 0u; j < m; j = j + 1u) {
        let h = hits[r * m + j];
        if h.tri != INVALID {
            inverse_sum = inverse_sum + 1.0 / max(h.t, 1e-30);
        }
    }
    let i = params.first_site + r;
    let radius = radii[i];
    // reach * H = reach * m / sum(1 / t); no bound where every ray left the scene.
    if inverse_sum > 0.0 {
        let bound = max(params.reach * f32(m) / inverse_sum, radius.y / MIN_SHARE);
        if bound < radius.y {
            radii[i] = vec2<f32>(radius.x, bound);
            atomicAdd(&bounded[0], 1u);
        }
    }
}
