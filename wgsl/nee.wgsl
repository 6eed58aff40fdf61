// Next-event estimation of the direct light from emissive surfaces at the camera hits
// (method.md M7, pixel mode; src/solve/nee.rs). Per pixel site x, S shadow rays to points y
// drawn on the emitters with density pdf(y) = lum(L_e,t) / P (triangle t by its power in
// the cumulative `cdf`, P = the total; y uniform on t):
//   E_d(x) = (1/S) sum L_e(y) cos_x cos_y V(x, y) / (|x - y|^2 pdf(y)).
// The draws of all a pixel's shaded samples (`slots` calls of S rays) are one correlated
// multi-jittered pattern of slots x S points, scrambled per pixel: each point alone is
// uniform over the square, so each ray keeps that density, and together they are stratified
// over the emitters' power and each triangle's area (Cornell box, 256 spp, 4 rays a shaded
// sample: the diffuse pixels' error 5.3% -> 4.6%, BENCHMARKS.md).
// The render adds rho(x) E_d(x) and takes the once-scattered emission out of the basis's
// indirect term, so the emitters' direct light is counted once (src/solve/render.rs).
//
// Where the emitters are at most EMITTER_LIST_MAX untextured triangles without cut-outs
// (wgsl/emitter_power.wgsl lists them), the estimate has a control variate: the unshadowed
// irradiance E_u(x), in closed form (each triangle's projected solid angle above x's
// horizon, Lambert's polygon formula), minus its estimate from the same rays:
//   E_d(x) = E_u(x) + (1/S) sum [L_e(y) cos_x cos_y (V(x, y) - 1) / (|x - y|^2 pdf(y))].
// Unbiased (the two unshadowed terms have the same mean), and exact wherever every ray
// reaches the emitters: the noise is left to the penumbrae and, a little, the umbrae, where
// the estimate can come out negative. The render clamps it at 0 per sample (a small positive
// bias there, and each light group's term on its own: src/solve/superpose.rs).

#include "shared/dispatch.wgsl"
#include "shared/color.wgsl"
#include "shared/traverse4.wgsl"
#include "shared/triangles.wgsl"
#include "shared/rng.wgsl"
#include "shared/site.wgsl"
#include "shared/material.wgsl"
#include "shared/cdf.wgsl"

// Keep in sync with src/solve/nee.rs `NeeParams`.
struct NeeParams {
    count: u32,
    num_tris: u32,
    samples: u32,
    // The render's pattern seed: the same for every shaded sample of a pixel.
    seed: u32,
    // This call's place among the pixel's shaded samples, and how many there are: its rays
    // are samples slot x samples .. of the pixel's slots x samples, one correlated
    // multi-jittered pattern (wgsl/shared/rng.wgsl `cmj`) on the grid_a x grid_b grid.
    slot: u32,
    slots: u32,
    grid_a: u32,
    grid_b: u32,
    // The first point of this dispatch (src/solve/nee.rs splits the points into ranges).
    first: u32,
    // This dispatch's rays of each point: ray_first .. ray_first + ray_count of its
    // `samples`. src/solve/nee.rs splits a call's rays into dispatches of at most
    // NEE_RAYS_PER_DISPATCH, so that no invocation runs into llvmpipe's loop limit
    // (RELIABILITY.md "lavapipe's loop limit"); the first dispatch writes the estimate and
    // the others add to it.
    ray_first: u32,
    ray_count: u32,
    pad: u32,
}

@group(0) @binding(10) var<uniform> params: NeeParams;
@group(0) @binding(11) var<storage, read> positions: array<f32>;
// Cumulative emitter power per triangle (wgsl/emitter_power.wgsl, scanned).
@group(0) @binding(12) var<storage, read> cdf: array<f32>;
@group(0) @binding(13) var<storage, read> pixel_sites: array<Site>;
// Per pixel: the direct irradiance from emitters (rgb, 0).
@group(0) @binding(14) var<storage, read_write> irradiance: array<vec4<f32>>;

// Keep in sync with wgsl/emitter_power.wgsl `EmitterListBuild`.
const EMITTER_LIST_MAX: u32 = 64u;
struct EmitterList {
    count: u32,
    flags: u32,
    pad0: u32,
    pad1: u32,
    tris: array<u32, 64>,
}
@group(0) @binding(15) var<storage, read> emitter_list: EmitterList;

// The projected solid angle (integral of max(0, n . w) dw) of triangle v seen from x, the part
// above x's tangent plane: the triangle clipped to n . (y - x) > 0 (at most four corners),
// then Lambert's formula, half the sum over the edges of the angle they subtend times n .
// their plane's unit normal.
fn projected_solid_angle(x: vec3<f32>, n: vec3<f32>, v: array<vec3<f32>, 3>) -> f32 {
    var p: array<vec3<f32>, 4>;
    var m = 0u;
    for (var i = 0u; i < 3u; i = i + 1u) {
        let a = v[i] - x;
        let b = v[(i + 1u) % 3u] - x;
        let da = dot(a, n);
        let db = dot(b, n);
        if da > 0.0 {
            p[m] = a;
            m = m + 1u;
        }
        if (da > 0.0) != (db > 0.0) {
            p[m] = a + (da / (da - db)) * (b - a);
            m = m + 1u;
        }
    }
    if m < 3u {
        return 0.0;
    }
    var sum = 0.0;
    for (var i = 0u; i < m; i = i + 1u) {
        let a = normalize(p[i]);
        let b = normalize(p[(i + 1u) % m]);
        let c = cross(a, b);
        let s = length(c);
        if s > 0.0 {
            sum = sum + atan2(s, dot(a, b)) * dot(c, n) / s;
        }
    }
    return 0.5 * abs(sum);
}

// E_u(x): the listed emitters' irradiance at x (normal n) with no occluder, each triangle
// from the side it emits to (both for a double-sided material).
fn unshadowed_irradiance(x: vec3<f32>, n: vec3<f32>) -> vec3<f32> {
    var e = vec3<f32>(0.0);
    for (var k = 0u; k < emitter_list.count; k = k + 1u) {
        let t = emitter_list.tris[k];
        let m = materials[material_ids[t]];
        let v = tri_corners(t);
        let c = cross(v[1] - v[0], v[2] - v[0]);
        let d = dot(c, x - v[0]);
        // x in the triangle's plane (a point of the emitter itself, as a camera ray's hit on
        // a light, or of a coplanar surface) sees none of it. Rounding would put x a hair
        // off the plane, every corner above its tangent plane, and Lambert's formula would
        // give the whole hemisphere, pi: a double-sided light rendered at 1 + rho of its
        // radiance (CornellBox-Original). |d| / |c| is x's distance from the plane; the
        // band is 1e-5 of the larger of x's coordinates and the triangle's size.
        let size = sqrt(length(c));
        let scale = max(max(abs(x.x), abs(x.y)), max(abs(x.z), size));
        if abs(d) <= 1e-5 * scale * length(c) {
            continue;
        }
        let front = d > 0.0;
        if front || (m.flags & MATERIAL_DOUBLE_SIDED) != 0u {
            e = e + m.emissive * projected_solid_angle(x, n, v);
        }
    }
    return e;
}

// `e` plus the light of up to four shadow rays from `origin` (those of length below 0 are
// none), in one walk (wgsl/shared/traverse4.wgsl): the terms of those that reach their
// emitter point, added in ray order, as the loop adding each in turn did.
fn shadow4(e: vec3<f32>, origin: vec3<f32>, dir: array<vec3<f32>, 4>, len: vec4<f32>,
           term: array<vec3<f32>, 4>) -> vec3<f32> {
    let blocked = occluded4_opaque(
        packet4(Ray(origin, 0.0, dir[0], len.x), Ray(origin, 0.0, dir[1], len.y),
                Ray(origin, 0.0, dir[2], len.z), Ray(origin, 0.0, dir[3], len.w)),
        len,
    );
    var sum = e;
    for (var j = 0u; j < 4u; j = j + 1u) {
        if len[j] >= 0.0 && !blocked[j] {
            sum = sum + term[j];
        }
    }
    return sum;
}

@compute @workgroup_size(64)
fn nee_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = params.first + linear_workgroup(wid, nwg) * 64u + lid;
    if i >= params.count {
        return;
    }
    let s = pixel_sites[i];
    let total = cdf[params.num_tris - 1u];
    if s.tri == INVALID || total <= 0.0 {
        irradiance[i] = vec4<f32>(0.0);
        return;
    }
    let vx = tri_corners(s.tri);
    var ngx = normalize(cross(vx[1] - vx[0], vx[2] - vx[0]));
    if s.face == 1u {
        ngx = -ngx;
    }
    let origin = offset_ray_origin(s.position, ngx);
    var e = vec3<f32>(0.0);
    // The same rays' estimate of E_u (occluders ignored), for the control variate.
    var e_free = vec3<f32>(0.0);
    let analytic = emitter_list.count <= EMITTER_LIST_MAX && emitter_list.flags == 0u;
    // The closed form before the rays: llvmpipe stops all of an invocation's loops once
    // they have run 65,535 iterations together (RELIABILITY.md "lavapipe's loop limit"), and
    // this short loop must not be the one cut.
    var unshadowed = vec3<f32>(0.0);
    if analytic && params.ray_first == 0u {
        unshadowed = unshadowed_irradiance(s.position, s.normal);
    }
    let count = max(params.samples, 1u);
    let rays_end = min(params.ray_first + params.ray_count, count);
    // The pixel's pattern: its own scramble, the same for all its shaded samples.
    let pattern = pcg_hash(pcg_hash(params.seed ^ 0x5eed11u) ^ i);
    // Shadow rays waiting for a walk, four at a time in an opaque scene (`shadow4`): their
    // directions, lengths (negative: no ray) and terms.
    var wait_dir: array<vec3<f32>, 4>;
    var wait_len = vec4<f32>(-1.0);
    var wait_term: array<vec3<f32>, 4>;
    var waiting = 0u;
    for (var k = params.ray_first; k < rays_end; k = k + 1u) {
        // One point of the pattern, uniform over the square on its own: its x picks the
        // triangle by power and, rescaled within that triangle's share, the first
        // coordinate on it; its y the second. So the pixel's rays are stratified over the
        // emitters' power and over each triangle's area, and each stays distributed as before.
        let g = cmj(params.slot * count + k, params.grid_a, params.grid_b, pattern);
        let x = min(g.x, 0.99999994) * total;
        let t = cdf_find(x, params.num_tris);
        let m = materials[material_ids[t]];
        let lum = luminance(m.emissive);
        if lum <= 0.0 {
            continue;
        }
        var below = 0.0;
        if t > 0u {
            below = cdf[t - 1u];
        }
        let r1 = sqrt(clamp((x - below) / (cdf[t] - below), 0.0, 0.99999994));
        let r2 = min(g.y, 0.99999994);
        let w = vec3<f32>(1.0 - r1, r1 * (1.0 - r2), r1 * r2);
        // A cut-out point of a masked emitter is no surface: it emits nothing; a blended or
        // transmitting one is met by a ray with probability its coverage, so its light
        // counts that share (the expectation of the ray's draw, with no variance added). The power counts the whole
        // triangle, so the estimate stays unbiased; emitter_power.wgsl then leaves out the
        // closed form, which would count the whole triangle.
        let coverage = surface_coverage(t, w);
        if coverage <= 0.0 {
            continue;
        }
        let v = tri_corners(t);
        let y = v[0] * w.x + v[1] * w.y + v[2] * w.z;
        var ny = normalize(cross(v[1] - v[0], v[2] - v[0]));
        let span = y - s.position;
        let d2 = dot(span, span);
        if d2 <= 0.0 {
            continue;
        }
        let d = sqrt(d2);
        let dir = span / d;
        let cos_x = dot(s.normal, dir);
        var cos_y = -dot(ny, dir);
        // A double-sided emitter emits from the face towards x; a single-sided one only
        // from its front.
        if cos_y < 0.0 && (m.flags & MATERIAL_DOUBLE_SIDED) != 0u {
            cos_y = -cos_y;
            ny = -ny;
        }
        if cos_x <= 0.0 || cos_y <= 0.0 {
            continue;
        }
        // pdf(y) = lum / total (per unit area).
        let term = eval_emission(t, w) * (coverage * cos_x * cos_y / d2) * (total / lum);
        e_free = e_free + term;
        // The geometric side counts as an occluder: the ray would leave through the surface.
        if dot(ngx, dir) <= 0.0 {
            continue;
        }
        let target_point = offset_ray_origin(y, ny);
        let seg = target_point - origin;
        let len = length(seg);
        if tests_alpha() {
            let passed = transmittance(Ray(origin, 0.0, seg / len, len * (1.0 - 1e-5)));
            if passed <= 0.0 {
                continue;
            }
            e = e + term * passed;
            continue;
        }
        wait_dir[waiting] = seg / len;
        wait_len[waiting] = len * (1.0 - 1e-5);
        wait_term[waiting] = term;
        waiting = waiting + 1u;
        if waiting == 4u {
            e = shadow4(e, origin, wait_dir, wait_len, wait_term);
            waiting = 0u;
            wait_len = vec4<f32>(-1.0);
        }
    }
    if waiting > 0u {
        e = shadow4(e, origin, wait_dir, wait_len, wait_term);
    }
    var estimate = e / f32(count);
    if analytic {
        // Below 0 where the rays find the emitters hidden but E_u came out below their
        // unshadowed estimate (an umbra); wgsl/render_basis.wgsl clamps the term per sample.
        estimate = unshadowed + (e - e_free) / f32(count);
    }
    if params.ray_first > 0u {
        estimate = estimate + irradiance[i].xyz;
    }
    irradiance[i] = vec4<f32>(estimate, 0.0);
}
