// Camera hits as surface sites, for `pixel` mode (method.md M7; src/solve/render.rs): the
// hit point (from its barycentrics), its normal turned towards the camera on double-sided
// surfaces (face = 1 when that is the triangle's back), and the material evaluated there at
// full texture resolution. A miss, or the back of a single-sided surface, gets tri = INVALID
// and a zero normal. wgsl/emission.wgsl then gives the direct light at these sites.
// `gpurad bake` (src/bake/mod.rs) passes its vertices as hits at distance 0 along a ray onto
// their face.

#include "shared/dispatch.wgsl"
#include "shared/ray.wgsl"
#include "shared/bvh_types.wgsl"
#include "shared/site.wgsl"
#include "shared/material.wgsl"
#include "shared/triangles.wgsl"

@group(0) @binding(0) var<storage, read> material_ids: array<u32>;
@group(0) @binding(1) var<storage, read> materials: array<GpuMaterial>;
@group(0) @binding(2) var<storage, read> corner_attrs0: array<f32>;
// The rest of the corner attributes, past the first binding (wgsl/shared/material.wgsl).
@group(0) @binding(3) var<storage, read> corner_attrs1: array<f32>;
@group(0) @binding(4) var<storage, read> texels: array<u32>;
@group(0) @binding(5) var<storage, read> positions: array<f32>;
@group(0) @binding(6) var<storage, read> rays: array<Ray>;
@group(0) @binding(7) var<storage, read> hits: array<Hit>;
@group(0) @binding(8) var<storage, read> surfaces: array<Surface>;
@group(0) @binding(9) var<storage, read_write> pixel_sites: array<Site>;

@compute @workgroup_size(64)
fn hit_sites_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 64u + lid;
    if i >= arrayLength(&pixel_sites) {
        return;
    }
    // One store of the site, whichever way it comes out: llvmpipe stores a struct field by
    // field, lane by lane, and runs a store for every SIMD group whether or not any of its
    // lanes takes that path (BENCHMARKS.md "What a branch saves on lavapipe"), so a miss's
    // early store of its own was paid by every hit too.
    let h = hits[i];
    let ray = rays[i];
    var site = Site(ray.origin, INVALID, vec3<f32>(0.0), 0u, vec3<f32>(0.0), 0u, vec3<f32>(0.0),
                    0u, vec2<f32>(0.0), 0u, 0u);
    if h.tri != INVALID {
        var n = surfaces[i].normal;
        var face = 0u;
        var seen = true;
        if dot(n, ray.dir) > 0.0 {
            seen = is_double_sided(h.tri);
            n = -n;
            face = 1u;
        }
        if seen {
            let w = vec3<f32>(1.0 - h.u - h.v, h.u, h.v);
            // The point from its barycentrics, as wgsl/centroids.wgsl places a site, not as
            // origin + t dir: that carries the rounding of the ray's length (about an ULP of
            // the camera's distance), which near the world's axes exceeds the few ULPs of the
            // point itself that offset_ray_origin (wgsl/shared/ray.wgsl) moves it off its
            // surface by, and its shadow rays then start behind the surface and hit it.
            // Wachter and Binder (Ray Tracing Gems, ch. 6) ask for the barycentric point for
            // this reason.
            let v = tri_corners(h.tri);
            let p = v[0] * w.x + v[1] * w.y + v[2] * w.z;
            site = Site(p, h.tri, n, face, eval_albedo(h.tri, w), material_ids[h.tri] + 1u,
                        eval_emission(h.tri, w), 0u, vec2<f32>(h.u, h.v), 0u, 0u);
        }
    }
    pixel_sites[i] = site;
}
