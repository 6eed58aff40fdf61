// A camera sample that takes only the emitted radiance at its closest hit (src/solve/render.rs,
// pixel mode): the samples outside the shaded subset (`indirect_subset`) in a scene without
// punctual lights, where wgsl/render_basis.wgsl would add rho (direct + indirect) = 0. One pass
// instead of wgsl/hit_surface.wgsl, wgsl/hit_sites.wgsl and wgsl/render_basis.wgsl, with the
// same visible-face rule and the same arithmetic, so the image is the same bit for bit: the
// radiance max(pi L_e, 0) / pi of the hit's material where its visible face is hit, 0 on a
// miss or on the back of a single-sided surface, added with the sample's weight.

#include "shared/dispatch.wgsl"
#include "shared/ray.wgsl"
#include "shared/bvh_types.wgsl"
#include "shared/material.wgsl"
#include "shared/surface.wgsl"
#include "shared/image.wgsl"
#include "shared/tile_span.wgsl"

const PI: f32 = 3.141592653589793;

// Keep in sync with src/solve/render.rs `EmissionSampleParams`.
struct EmissionSampleParams {
    pixels: u32,
    // 1 for the first sample (the image is overwritten), else 0 (added).
    first: u32,
    // 1 / samples per pixel.
    weight: f32,
    // 1: the rays and hits are those of one piece of the span of wgsl/emitter_tiles.wgsl's
    // covered tiles alone (bound from the piece's first ray, span_first of the span: ray j
    // is the pixel of span index span_first + j, wgsl/shared/tile_span.wgsl; an indirect
    // dispatch of the piece's size), and pixels outside the span are left as they are (they
    // add 0: no emitter can be seen there).
    in_span: u32,
    span_first: u32,
    // With in_span: the tiles' side and count across, and the image's size (a span index
    // past its edge is skipped).
    tile: u32,
    tiles_x: u32,
    width: u32,
    height: u32,
    // emission_batch_main: consecutive samples a pixel (hit j S + s is sample s of span
    // index j).
    span_samples: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<uniform> params: EmissionSampleParams;
@group(0) @binding(1) var<storage, read> material_ids: array<u32>;
@group(0) @binding(2) var<storage, read> materials: array<GpuMaterial>;
@group(0) @binding(3) var<storage, read> corner_attrs0: array<f32>;
// The rest of the corner attributes, past the first binding (wgsl/shared/material.wgsl).
@group(0) @binding(4) var<storage, read> corner_attrs1: array<f32>;
@group(0) @binding(5) var<storage, read> texels: array<u32>;
@group(0) @binding(6) var<storage, read> normals: array<f32>;
@group(0) @binding(7) var<storage, read> rays: array<Ray>;
@group(0) @binding(8) var<storage, read> hits: array<Hit>;
// Per pixel: radiance (rgb) and the fraction of samples that were coverage gaps (w: none here).
@group(0) @binding(9) var<storage, read_write> image: array<vec4<f32>>;
// With in_span: the span (wgsl/shared/tile_span.wgsl; a placeholder otherwise).
@group(0) @binding(10) var<storage, read> span: array<u32>;

@compute @workgroup_size(64)
fn emission_sample_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let j = linear_workgroup(wid, nwg) * 64u + lid;
    var i = j;
    if params.in_span != 0u {
        if j >= params.pixels {
            return;
        }
        i = span_image_pixel(params.span_first + j);
        if i == INVALID {
            return;
        }
    } else if i >= params.pixels {
        return;
    }
    add_sample(i, emitted(j), params.weight, params.first);
}

// The image pixel of span index s, or INVALID past the span's length or the image's edge.
fn span_image_pixel(s: u32) -> u32 {
    if s >= span[SPAN_LENGTH] {
        return INVALID;
    }
    let tile = max(params.tile, 1u);
    let p = span_pixel(span[SPAN_LIST + s / (tile * tile)], s, tile, params.tiles_x);
    if p.x >= params.width || p.y >= params.height {
        return INVALID;
    }
    return p.y * params.width + p.x;
}

// The emitted radiance that hit j sees: max(pi L_e, 0) / pi where its visible face is hit.
fn emitted(j: u32) -> vec4<f32> {
    var value = vec4<f32>(0.0);
    let h = hits[j];
    if h.tri != INVALID {
        let ray = rays[j];
        if dot(shading_normal(h), ray.dir) <= 0.0 || is_double_sided(h.tri) {
            let w = vec3<f32>(1.0 - h.u - h.v, h.u, h.v);
            value = vec4<f32>(max(PI * eval_emission(h.tri, w), vec3<f32>(0.0)) / PI, 0.0);
        }
    }
    return value;
}

// span_samples consecutive samples (never the first) of the whole span in one pass: span
// index j (below params.pixels, the span's length) adds its hits j S .. j S + S - 1 in
// sample order, each as emission_sample_main would, so the image is the same bit for bit.
@compute @workgroup_size(64)
fn emission_batch_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let j = linear_workgroup(wid, nwg) * 64u + lid;
    if j >= params.pixels {
        return;
    }
    let i = span_image_pixel(j);
    if i == INVALID {
        return;
    }
    let per = max(params.span_samples, 1u);
    for (var s = 0u; s < per; s = s + 1u) {
        add_sample(i, emitted(j * per + s), params.weight, 0u);
    }
}
