// The sites' emission evaluated anew from the materials (src/solve/pipeline.rs `relight`):
// relighting changes emission strengths, not geometry or albedo, so the sites keep their
// position, normal and albedo and only `emission` (L_e at the site, method.md M5's E / pi)
// is rewritten, by the same material evaluation as the centroid sampler
// (wgsl/centroids.wgsl) at the site's barycentric coordinates.

#include "shared/dispatch.wgsl"
#include "shared/bvh_types.wgsl"
#include "shared/site.wgsl"
#include "shared/material.wgsl"

@group(0) @binding(0) var<storage, read> material_ids: array<u32>;
@group(0) @binding(1) var<storage, read> materials: array<GpuMaterial>;
@group(0) @binding(2) var<storage, read> corner_attrs0: array<f32>;
// The rest of the corner attributes, past the first binding (wgsl/shared/material.wgsl).
@group(0) @binding(3) var<storage, read> corner_attrs1: array<f32>;
@group(0) @binding(4) var<storage, read> texels: array<u32>;
@group(0) @binding(5) var<storage, read_write> sites: array<Site>;

@compute @workgroup_size(64)
fn site_emission_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 64u + lid;
    if i >= arrayLength(&sites) {
        return;
    }
    let s = sites[i];
    if s.tri == INVALID {
        return;
    }
    sites[i].emission = eval_emission(s.tri, site_barycentrics(s));
}
