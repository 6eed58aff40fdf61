// Material evaluation at a surface point: albedo (base colour factor x base-colour texture x
// vertex colour) and emitted radiance (emissive factor x strength x emissive texture), the
// inputs of method.md M1. Textures are sRGB-encoded RGBA8 texels, decoded here after
// bilinear filtering of the decoded values (glTF's sRGB textures filter in linear space).
//
// A stage that includes this file declares, itself (or through wgsl/shared/traverse.wgsl,
// which declares them for every stage that traces the scene): `materials:
// array<GpuMaterial>`, `material_ids: array<u32>`, `corner_attrs0` and `corner_attrs1:
// array<f32>` (24 floats per triangle) and `texels: array<u32>` (the texture table, a
// GpuTexture of 4 u32 per texture, then every texture's texels: one binding for both, as
// stages are held to 16 storage bindings).
// Keep the structs in sync with src/gpu_scene.rs (`GpuMaterial`, `GpuTexture`).

const NO_TEXTURE: u32 = 0xffffffffu;
const MATERIAL_DOUBLE_SIDED: u32 = 1u;
// alphaMode MASK and BLEND, and KHR_materials_transmission (`alpha_coverage` below).
const MATERIAL_ALPHA_MASK: u32 = 2u;
const MATERIAL_ALPHA_BLEND: u32 = 4u;
const MATERIAL_TRANSMISSION: u32 = 8u;
// Coverage that may be below 1: what the alpha test reads.
const MATERIAL_ALPHA_TESTED: u32 = 14u;

// Whether any of the scene's materials samples a texture (base colour, emissive,
// transmission), and whether any corner has a vertex colour other than white: pipeline
// constants fixed per scene (src/gpu_scene.rs `MaterialFeatures`; src/gpu/kernel.rs
// `MaterialKernel` and src/trace.rs `Traversal` compile the variant). Without them the code
// that reads textures or corner colours is left out: on lavapipe a SIMD group pays for the
// loads of a branch even where none of its lanes takes it (BENCHMARKS.md "What a branch
// saves on lavapipe", "Materials without textures compiled without them"). Every stage sets
// them; the defaults (every path) are for the composed files' naga validation alone.
override TEXTURES: bool = true;
override VERTEX_COLORS: bool = true;

struct GpuMaterial {
    base_color: vec4<f32>,
    emissive: vec3<f32>,
    flags: u32,
    base_texture: u32,
    emissive_texture: u32,
    // alphaMode MASK's alphaCutoff (flags has MATERIAL_ALPHA_MASK).
    alpha_cutoff: f32,
    // transmissionFactor (flags has MATERIAL_TRANSMISSION).
    transmission: f32,
    // KHR_texture_transform rows (a, b, c) and (d, e, f): uv' = (a u + b v + c, d u + e v + f).
    base_xf0: vec4<f32>,
    base_xf1: vec4<f32>,
    emissive_xf0: vec4<f32>,
    emissive_xf1: vec4<f32>,
    transmission_texture: u32,
    // The corner attribute its UV starts at: 0 the base set, 2 the emissive set.
    transmission_uv: u32,
    pad0: u32,
    pad1: u32,
    transmission_xf0: vec4<f32>,
    transmission_xf1: vec4<f32>,
}

// wrap: bits 0-1 wrap_s, bits 2-3 wrap_t (0 repeat, 1 mirrored repeat, 2 clamp), bit 4 nearest.
struct GpuTexture {
    offset: u32,
    width: u32,
    height: u32,
    mode: u32,
}

// Per-corner attributes: uv_base (2), uv_emissive (2), colour (4) = 8 floats per corner,
// in two bindings (`corner_attrs0`, then `corner_attrs1`) as a storage binding is limited
// (128 MiB on lavapipe: 1.4M triangles); the first holds whole triangles and exactly its
// length (src/gpu_scene.rs `GpuMaterials::upload`).
fn corner_attr(tri: u32, corner: u32, k: u32) -> f32 {
    let i = tri * 24u + corner * 8u + k;
    let n0 = arrayLength(&corner_attrs0);
    if i < n0 {
        return corner_attrs0[i];
    }
    return corner_attrs1[i - n0];
}

fn interp2(tri: u32, k: u32, w: vec3<f32>) -> vec2<f32> {
    var r = vec2<f32>(0.0);
    for (var c = 0u; c < 3u; c = c + 1u) {
        r = r + w[c] * vec2<f32>(corner_attr(tri, c, k), corner_attr(tri, c, k + 1u));
    }
    return r;
}

fn vertex_color(tri: u32, w: vec3<f32>) -> vec4<f32> {
    if !VERTEX_COLORS {
        // Every corner white (src/gpu_scene.rs `corner_attributes`): what interpolating
        // them gives, but for the rounding of barycentrics that sum to 1 within an ulp.
        return vec4<f32>(1.0);
    }
    var r = vec4<f32>(0.0);
    for (var c = 0u; c < 3u; c = c + 1u) {
        r = r + w[c] * vec4<f32>(corner_attr(tri, c, 4u), corner_attr(tri, c, 5u),
                                 corner_attr(tri, c, 6u), corner_attr(tri, c, 7u));
    }
    return r;
}

fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        return c / 12.92;
    }
    return pow((c + 0.055) / 1.055, 2.4);
}

fn wrap_coord(i: i32, n: i32, mode: u32) -> i32 {
    if mode == 2u {
        return clamp(i, 0, n - 1);
    }
    if mode == 1u {
        let period = 2 * n;
        var m = i % period;
        if m < 0 {
            m = m + period;
        }
        return select(m, period - 1 - m, m >= n);
    }
    var m = i % n;
    if m < 0 {
        m = m + n;
    }
    return m;
}

// Texture `index` of the table at the front of `texels` (its offset counts from the start).
fn texture_info(index: u32) -> GpuTexture {
    let b = 4u * index;
    return GpuTexture(texels[b], texels[b + 1u], texels[b + 2u], texels[b + 3u]);
}

// Texel (x, y), its RGB decoded from sRGB where `srgb` (colour textures) and left as stored
// otherwise (data textures: transmission); alpha is always linear.
fn texel(t: GpuTexture, x: i32, y: i32, srgb: bool) -> vec4<f32> {
    let xx = wrap_coord(x, i32(t.width), t.mode & 3u);
    let yy = wrap_coord(y, i32(t.height), (t.mode >> 2u) & 3u);
    let p = texels[t.offset + u32(yy) * t.width + u32(xx)];
    let c = unpack4x8unorm(p);
    if !srgb {
        return c;
    }
    return vec4<f32>(srgb_to_linear(c.x), srgb_to_linear(c.y), srgb_to_linear(c.z), c.w);
}

// Sample texture `index` at uv (glTF: (0, 0) is the top-left of the image), filtering the
// decoded values.
fn sample_texture_as(index: u32, uv: vec2<f32>, srgb: bool) -> vec4<f32> {
    let t = texture_info(index);
    if t.width == 0u || t.height == 0u {
        return vec4<f32>(1.0);
    }
    let p = uv * vec2<f32>(f32(t.width), f32(t.height)) - 0.5;
    // Keep huge coordinates finite and inside i32 (a wrapped texture repeats anyway).
    let pc = clamp(p, vec2<f32>(-1e7), vec2<f32>(1e7));
    if (t.mode & 16u) != 0u {
        let q = vec2<i32>(floor(pc + 0.5));
        return texel(t, q.x, q.y, srgb);
    }
    let f = floor(pc);
    let a = pc - f;
    let q = vec2<i32>(f);
    let top = mix(texel(t, q.x, q.y, srgb), texel(t, q.x + 1, q.y, srgb), a.x);
    let bottom = mix(texel(t, q.x, q.y + 1, srgb), texel(t, q.x + 1, q.y + 1, srgb), a.x);
    return mix(top, bottom, a.y);
}

// A colour texture (base colour, emissive: sRGB).
fn sample_texture(index: u32, uv: vec2<f32>) -> vec4<f32> {
    return sample_texture_as(index, uv, true);
}

// A data texture (transmission: linear).
fn sample_texture_linear(index: u32, uv: vec2<f32>) -> vec4<f32> {
    return sample_texture_as(index, uv, false);
}

fn transform_uv(uv: vec2<f32>, r0: vec4<f32>, r1: vec4<f32>) -> vec2<f32> {
    return vec2<f32>(dot(r0.xyz, vec3<f32>(uv, 1.0)), dot(r1.xyz, vec3<f32>(uv, 1.0)));
}

// Linear albedo at barycentrics w of triangle tri.
fn eval_albedo(tri: u32, w: vec3<f32>) -> vec3<f32> {
    let m = materials[material_ids[tri]];
    var c = m.base_color * vertex_color(tri, w);
    if TEXTURES && m.base_texture != NO_TEXTURE {
        c = c * sample_texture(m.base_texture, transform_uv(interp2(tri, 0u, w), m.base_xf0, m.base_xf1));
    }
    return c.xyz;
}

// Alpha at barycentrics w of triangle tri: baseColorFactor x base-colour texture x vertex
// colour (glTF 2.0, 3.9.2; the texture's alpha channel is linear).
fn eval_alpha(tri: u32, w: vec3<f32>) -> f32 {
    let m = materials[material_ids[tri]];
    var a = m.base_color.w * vertex_color(tri, w).w;
    if TEXTURES && m.base_texture != NO_TEXTURE {
        a = a * sample_texture(m.base_texture, transform_uv(interp2(tri, 0u, w), m.base_xf0, m.base_xf1)).w;
    }
    return a;
}

// The share of the surface that is there at barycentrics w of triangle tri, the probability
// that a ray meets the point: by alpha (glTF 2.0, 3.9.4 "Alpha Coverage"), 1 for OPAQUE, for
// MASK 1 where alpha >= alphaCutoff and 0 elsewhere (a cut-out), for BLEND alpha itself
// (stochastic transparency, src/scene/mod.rs `AlphaMode::Blend`); times 1 - transmission
// (KHR_materials_transmission: factor x the texture's R channel, src/scene/mod.rs
// `Transmission`).
fn alpha_coverage(tri: u32, w: vec3<f32>) -> f32 {
    let m = materials[material_ids[tri]];
    if (m.flags & MATERIAL_ALPHA_TESTED) == 0u {
        return 1.0;
    }
    var c = 1.0;
    if (m.flags & (MATERIAL_ALPHA_MASK | MATERIAL_ALPHA_BLEND)) != 0u {
        let a = eval_alpha(tri, w);
        if (m.flags & MATERIAL_ALPHA_MASK) != 0u {
            c = select(0.0, 1.0, a >= m.alpha_cutoff);
        } else {
            c = clamp(a, 0.0, 1.0);
        }
    }
    if (m.flags & MATERIAL_TRANSMISSION) != 0u {
        var t = m.transmission;
        if TEXTURES && m.transmission_texture != NO_TEXTURE {
            let uv = transform_uv(interp2(tri, m.transmission_uv, w), m.transmission_xf0,
                                  m.transmission_xf1);
            t = t * sample_texture_linear(m.transmission_texture, uv).x;
        }
        c = c * (1.0 - clamp(t, 0.0, 1.0));
    }
    return c;
}

// Whether the point at barycentrics w of triangle tri is no surface for any ray (coverage
// 0): where sites may not lie (wgsl/centroids.wgsl). Rays also pass blended or
// transmitting points by their draw (wgsl/shared/traverse.wgsl `cut_out`).
fn alpha_cut_out(tri: u32, w: vec3<f32>) -> bool {
    return alpha_coverage(tri, w) <= 0.0;
}

// Linear emitted radiance L_e at barycentrics w of triangle tri.
fn eval_emission(tri: u32, w: vec3<f32>) -> vec3<f32> {
    let m = materials[material_ids[tri]];
    var e = m.emissive;
    if TEXTURES && m.emissive_texture != NO_TEXTURE && any(e != vec3<f32>(0.0)) {
        e = e * sample_texture(m.emissive_texture,
                               transform_uv(interp2(tri, 2u, w), m.emissive_xf0, m.emissive_xf1)).xyz;
    }
    return e;
}

fn is_double_sided(tri: u32) -> bool {
    return (materials[material_ids[tri]].flags & MATERIAL_DOUBLE_SIDED) != 0u;
}
