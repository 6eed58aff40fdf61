// The environment behind the scene (src/solve/render.rs, src/scene/environment.rs): a camera
// sample whose ray leaves the scene sees the environment's radiance in its direction, added
// with the sample's weight after the sample's own pass has written or added its value (0 on
// a miss there). Pixels of one range: rays, hits and image bound from the range's first
// pixel.

#include "shared/dispatch.wgsl"
#include "shared/ray.wgsl"
#include "shared/bvh_types.wgsl"
#include "shared/environment.wgsl"

// Keep in sync with src/solve/render.rs `BackgroundParams`.
struct BackgroundParams {
    pixels: u32,
    // 1 / samples per pixel.
    weight: f32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<uniform> params: BackgroundParams;
@group(0) @binding(1) var<storage, read> rays: array<Ray>;
@group(0) @binding(2) var<storage, read> hits: array<Hit>;
@group(0) @binding(3) var<storage, read_write> image: array<vec4<f32>>;
@group(0) @binding(4) var<uniform> environment: EnvironmentParams;
@group(0) @binding(5) var<storage, read> environment_texels: array<vec4<f32>>;

@compute @workgroup_size(64)
fn background_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 64u + lid;
    if i >= params.pixels || hits[i].tri != INVALID {
        return;
    }
    let l = environment_radiance(rays[i].dir) * params.weight;
    image[i] = image[i] + vec4<f32>(l, 0.0);
}
