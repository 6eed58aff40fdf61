// Benchmark and test ray batches (src/trace.rs `RayGen`), generated on the GPU:
//   incoherent_main: from random points on random triangles, cosine-weighted around the
//     geometric normal: the ray distribution of transfer-matrix construction (method.md M5);
//   camera_main: one pinhole primary ray per pixel centre (or jittered sample), with no
//     query where wgsl/emitter_tiles.wgsl's tiles say no emitter can be seen;
//   camera_span_main: the same for the pixels of the covered tiles alone.

#include "shared/dispatch.wgsl"
#include "shared/triangles.wgsl"
#include "shared/ray.wgsl"
#include "shared/rng.wgsl"
#include "shared/tile_span.wgsl"

// Keep in sync with src/trace.rs `RayGenParams`.
struct RayGenParams {
    // Rays of this dispatch, and the batch index of its first ray (`rays` is bound from it).
    count: u32,
    first: u32,
    seed: u32,
    num_tris: u32,
    width: u32,
    height: u32,
    // Camera rays: 0 through pixel centres, k > 0 jittered for sample k - 1 (with `seed`).
    jitter: u32,
    // Camera rays: 1 for an orthographic camera (right and up are then the half extents).
    ortho: u32,
    // Camera rays: samples 0 .. strata strata_b - 1 are correlated multi-jittered
    // (wgsl/shared/rng.wgsl `cmj`) on a strata x strata_b grid, with a pattern of the
    // pixel's own (src/trace.rs `sample_grid` makes the grid hold every sample; any beyond
    // it would be uniform).
    strata: u32,
    strata_b: u32,
    // Camera rays: pixels per side of the tiles of `emitter_tiles` (0: no tiles), and that
    // array's row stride.
    tile: u32,
    tile_stride: u32,
    // camera_span_main: consecutive samples a pixel this dispatch traces (0 or 1: one), ray
    // j taking sample jitter - 1 + j % span_samples of span index first + j / span_samples.
    span_samples: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
    // Camera: origin, then the image plane's axes pre-scaled by tan(fov/2) (and the aspect).
    eye: vec4<f32>,
    forward: vec4<f32>,
    right: vec4<f32>,
    up: vec4<f32>,
}

@group(0) @binding(0) var<uniform> params: RayGenParams;
@group(0) @binding(1) var<storage, read> positions: array<f32>;
@group(0) @binding(2) var<storage, read_write> rays: array<Ray>;
// Camera rays with `tile` > 0: how many emissive triangles' screen rectangles cover each tile
// (wgsl/emitter_tiles.wgsl). A pixel of a tile with none gets a ray with no query (tmax -1 <
// tmin: traversal misses the root's boxes, and the hit is a miss): its sample takes only
// emitted radiance, which no ray of that pixel can find.
@group(0) @binding(3) var<storage, read> emitter_tiles: array<i32>;
// camera_span_main: the span of the covered tiles (wgsl/shared/tile_span.wgsl).
@group(0) @binding(4) var<storage, read> emitter_span: array<u32>;

const FAR: f32 = 3.402823e38;

@compute @workgroup_size(64)
fn incoherent_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let local = linear_workgroup(wid, nwg) * 64u + lid;
    if local >= params.count || params.num_tris == 0u {
        return;
    }
    let i = params.first + local;
    let tri = pcg_hash(params.seed ^ pcg_hash(i)) % params.num_tris;
    let v = tri_corners(tri);
    let v0 = v[0];
    let v1 = v[1];
    let v2 = v[2];
    // Uniform point on the triangle (Turk's square-root parameterisation).
    let r1 = sqrt(rand01(params.seed, i, 0u));
    let r2 = rand01(params.seed, i, 1u);
    let p = v0 * (1.0 - r1) + v1 * (r1 * (1.0 - r2)) + v2 * (r1 * r2);
    let ng = normalize(cross(v1 - v0, v2 - v0));
    let dir = cosine_direction(ng, rand01(params.seed, i, 2u), rand01(params.seed, i, 3u));
    rays[local] = Ray(offset_ray_origin(p, ng), 0.0, dir, FAR);
}

// The camera ray of pixel i for this batch's sample.
fn camera_ray(i: u32) -> Ray {
    return camera_ray_of(i, params.jitter);
}

// The camera ray of pixel i for sample `jitter` - 1 (0: through the pixel centre).
fn camera_ray_of(i: u32, jitter: u32) -> Ray {
    let w = max(params.width, 1u);
    let h = max(params.height, 1u);
    var jx = 0.5;
    var jy = 0.5;
    if jitter > 0u {
        let k = jitter - 1u;
        let a = max(params.strata, 1u);
        let b = max(params.strata_b, 1u);
        if k < a * b {
            let j = cmj(k, a, b, pcg_hash(pcg_hash(params.seed) ^ i));
            jx = j.x;
            jy = j.y;
        } else {
            jx = rand01(params.seed, i, 2u * jitter);
            jy = rand01(params.seed, i, 2u * jitter + 1u);
        }
    }
    let x = (f32(i % w) + jx) / f32(w) * 2.0 - 1.0;
    let y = 1.0 - (f32(i / w) + jy) / f32(h) * 2.0;
    var tmax = FAR;
    if params.tile > 0u
        && emitter_tiles[(i / w) / params.tile * params.tile_stride + (i % w) / params.tile] <= 0 {
        tmax = -1.0;
    }
    if params.ortho != 0u {
        let o = params.eye.xyz + x * params.right.xyz + y * params.up.xyz;
        return Ray(o, 0.0, normalize(params.forward.xyz), tmax);
    }
    let dir = normalize(params.forward.xyz + x * params.right.xyz + y * params.up.xyz);
    return Ray(params.eye.xyz, 0.0, dir, tmax);
}

@compute @workgroup_size(64)
fn camera_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let local = linear_workgroup(wid, nwg) * 64u + lid;
    if local >= params.count {
        return;
    }
    rays[local] = camera_ray(params.first + local);
}

// The camera rays of one piece of the span of wgsl/emitter_tiles.wgsl's covered tiles alone
// (an indirect dispatch of the piece's size; `rays` bound from the piece's first ray,
// params.first of the span): ray j is the pixel of span index params.first + j
// (wgsl/shared/tile_span.wgsl), while that is below the span's length. A span index past the
// image's edge, in a tile there, gets a ray with no query (its sample skips it). With
// span_samples S > 1 (a dispatch the host sized from the span's length), a pixel's S
// consecutive samples: ray j is sample jitter - 1 + j % S of span index first + j / S.
@compute @workgroup_size(64)
fn camera_span_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let local = linear_workgroup(wid, nwg) * 64u + lid;
    let per = max(params.span_samples, 1u);
    let j = params.first + local / per;
    if local >= params.count || j >= emitter_span[SPAN_LENGTH] {
        return;
    }
    let tile = max(params.tile, 1u);
    let t = emitter_span[SPAN_LIST + j / (tile * tile)];
    let p = span_pixel(t, j, tile, params.tile_stride - 1u);
    if p.x >= params.width || p.y >= params.height {
        rays[local] = Ray(params.eye.xyz, 0.0, params.forward.xyz, -1.0);
        return;
    }
    rays[local] = camera_ray_of(p.y * params.width + p.x, params.jitter + local % per);
}
