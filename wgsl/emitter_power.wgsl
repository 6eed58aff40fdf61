// The emitters' power per triangle (src/solve/nee.rs), for next-event estimation: area x
// luminance of the material's emitted radiance (emissive factor x strength; a texture only
// modulates it, so the pdf stays positive wherever light can come from). wgsl/scan_f32.wgsl
// turns it into the cumulative distribution that wgsl/nee.wgsl samples.

#include "shared/dispatch.wgsl"
#include "shared/triangles.wgsl"
#include "shared/material.wgsl"

@group(0) @binding(0) var<storage, read> positions: array<f32>;
@group(0) @binding(1) var<storage, read> material_ids: array<u32>;
@group(0) @binding(2) var<storage, read> materials: array<GpuMaterial>;
@group(0) @binding(3) var<storage, read> corner_attrs0: array<f32>;
// The rest of the corner attributes, past the first binding (wgsl/shared/material.wgsl).
@group(0) @binding(4) var<storage, read> corner_attrs1: array<f32>;
@group(0) @binding(5) var<storage, read> textures: array<GpuTexture>;
@group(0) @binding(6) var<storage, read> texels: array<u32>;
@group(0) @binding(7) var<storage, read_write> cdf: array<f32>;

fn luminance(c: vec3<f32>) -> f32 {
    return dot(max(c, vec3<f32>(0.0)), vec3<f32>(0.2126, 0.7152, 0.0722));
}

@compute @workgroup_size(256)
fn power_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let t = linear_workgroup(wid, nwg) * 256u + lid;
    if t >= arrayLength(&cdf) {
        return;
    }
    let v = tri_corners(t);
    let area = 0.5 * length(cross(v[1] - v[0], v[2] - v[0]));
    cdf[t] = area * luminance(materials[material_ids[t]].emissive);
}
