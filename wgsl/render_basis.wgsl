// The image (method.md M7; src/solve/render.rs), at each camera sample's closest hit:
//   basis mode: the radiosity the basis represents, B(x) = sum_k lambda_k phi_k(x);
//   pixel mode: B(x) = E(x) + rho(x) [direct irradiance(x) + sum_k h_k phi_k(x)] with the
//     material and the punctual lights' direct light evaluated at the pixel (sharp shadows,
//     full texture detail) and h_k = (R lambda)_k / rho_k = (lambda_k - epsilon_k) / rho_k,
//     element k's indirect irradiance; with next-event estimation (nee = 1) the emitters'
//     direct irradiance at the pixel (wgsl/nee.wgsl) is added and the basis's estimate of
//     it, (k c rho H)_k / rho_k (src/solve/pipeline.rs `Solver::light`), taken out of h_k
//     (wgsl/element_values.wgsl makes h_k), so it is counted once;
// with the elements found through the grid over their supports (bindings 0-2,
// wgsl/shared/support_grid.wgsl; phi_S visits every element), as radiance L = B / pi added
// into the image. With `reuse`, `cache_main` first evaluates the basis once per pixel at the
// hit of the ray through its centre, and a shaded sample on the same surface close to that
// point (well inside the smallest support there, see `reuses`) takes that value instead of
// evaluating the basis again: the basis is smooth on the scale of its supports, and the
// centre's value is the mean of a linear variation over the pixel's stratified samples.
// Samples across an edge evaluate it anew. The hit's normal faces the camera on
// double-sided surfaces; the back of a single-sided surface is black. A point no element
// covers is a coverage gap: counted in .w and shown magenta by the host, never NaN.

#include "shared/dispatch.wgsl"
#include "shared/bvh_types.wgsl"
#include "shared/support_grid.wgsl"
#include "shared/ray.wgsl"
#include "shared/site.wgsl"
#include "shared/basis.wgsl"
#include "shared/image.wgsl"

const PI: f32 = 3.141592653589793;

// Keep in sync with src/solve/render.rs `RenderParams`.
struct RenderParams {
    pixels: u32,
    num_elements: u32,
    basis: u32,
    // 1 for the first sample (the image is overwritten), else 0 (added).
    first: u32,
    // 1 / samples per pixel.
    weight: f32,
    // 0: basis mode, 1: pixel mode.
    pixel_mode: u32,
    // 1: `pixel_emitted` holds a per-pixel estimate of direct light (pixel mode): the
    // emitters' by next-event estimation, the environment's (wgsl/environment_sample.wgsl),
    // or both summed.
    nee: u32,
    // The indirect term's weight relative to `weight` for this sample (pixel mode: the
    // subset of src/solve/render.rs `indirect_subset`; 0: not evaluated); 1 in basis mode.
    indirect_scale: f32,
    // 1: the scene has punctual lights and `pixel_direct` holds their direct light.
    punctual: u32,
    // The first pixel of this dispatch (src/solve/render.rs splits the pixels into ranges).
    first_pixel: u32,
    // 1: shaded samples may take the pixel centre's basis value from `cache`.
    reuse: u32,
    // The transport kernel's factor on `pixel_emitted` (src/solve/render.rs): 1 physical,
    // 0.5 the paper's, as the basis's k c rho (H + S) that it replaces.
    emitted_scale: f32,
}

// The basis at one pixel's centre hit (`cache_main`); reach 0 where there is none (a miss,
// a back face, a coverage gap, a Shepard centroid). GPU-only: written and read here.
struct CachedBasis {
    position: vec3<f32>,
    // The smallest scale over which the contributing weights change (`Accumulated`).
    reach: f32,
    normal: vec3<f32>,
    group: u32,
    // The basis's value (sum lambda phi, or h phi in pixel mode), unscaled.
    value: vec3<f32>,
    pad: u32,
    // Its gradient along the surface, per channel (w unused): a reusing sample takes
    // value + gradient . (p - position), so the first-order change is not lost where only
    // part of a pixel's samples reuse.
    grad_r: vec4<f32>,
    grad_g: vec4<f32>,
    grad_b: vec4<f32>,
}

// A shaded sample takes the centre's value when it lies on the same material, with a normal
// within about 2.6 degrees, and within this fraction of the centre's reach: the weights
// then change by a few per cent across the pixel, and the linear part of that change
// averages out over the samples (BENCHMARKS.md "The basis once per pixel").
const REUSE_FRACTION: f32 = 0.15;
const REUSE_COS: f32 = 0.999;

@group(0) @binding(3) var<uniform> params: RenderParams;
@group(0) @binding(4) var<storage, read> rays: array<Ray>;
@group(0) @binding(5) var<storage, read> hits: array<Hit>;
@group(0) @binding(6) var<storage, read> surfaces: array<Surface>;
// Bit 0: double-sided, per material (src/gpu_scene.rs MATERIAL_DOUBLE_SIDED).
@group(0) @binding(7) var<storage, read> material_flags: array<u32>;
@group(0) @binding(8) var<storage, read> elements: array<Site>;
@group(0) @binding(9) var<storage, read> radii: array<vec2<f32>>;
// What each element carries (element_value): lambda (basis mode) or its indirect
// irradiance h_k (pixel mode, made by wgsl/element_values.wgsl once per render).
@group(0) @binding(10) var<storage, read> values: array<vec4<f32>>;
// Pixel mode: per pixel its site (wgsl/hit_sites.wgsl) and the punctual lights' direct
// irradiance (wgsl/emission.wgsl). Placeholders in basis mode (and the direct light without
// punctual lights).
@group(0) @binding(11) var<storage, read> pixel_sites: array<Site>;
@group(0) @binding(12) var<storage, read> pixel_direct: array<vec4<f32>>;
// With nee: per pixel the emitters' and the environment's sampled direct irradiance (a
// placeholder otherwise).
@group(0) @binding(13) var<storage, read> pixel_emitted: array<vec4<f32>>;
// Per pixel: radiance (rgb) and the fraction of samples that were coverage gaps (w).
@group(0) @binding(14) var<storage, read_write> image: array<vec4<f32>>;
// Per pixel: the basis at its centre's hit (written by `cache_main`, read with `reuse`).
@group(0) @binding(15) var<storage, read_write> cache: array<CachedBasis>;

// What element k contributes: lambda_k (basis mode) or its indirect irradiance h_k.
fn element_value(k: u32) -> vec3<f32> {
    return values[k].xyz;
}

// The basis sums at a point: (sum_k lambda_k w_k, sum_k w_k) and the reach of the weights
// that went into them: the smallest alpha-dot (phi_L), alpha (phi_G) or site distance to an
// element (phi_S), the length over which the sum can change much.
// With the gradients of the raw sums: dw = sum_k grad w_k, dr/dg/db = sum_k lambda_k grad w_k
// per channel.
struct Accumulated {
    sum: vec4<f32>,
    reach: f32,
    dw: vec3<f32>,
    dr: vec3<f32>,
    dg: vec3<f32>,
    db: vec3<f32>,
}

fn no_sum() -> Accumulated {
    let z = vec3<f32>(0.0);
    return Accumulated(vec4<f32>(0.0), INF_DISTANCE, z, z, z, z);
}

// Element k with raw weight w and its gradient grad into the sums, its scale into `reach`.
fn add_element(a: ptr<function, Accumulated>, k: u32, w: f32, grad: vec3<f32>, scale: f32) {
    let v = element_value(k);
    (*a).sum = (*a).sum + vec4<f32>(w * v, w);
    (*a).reach = min((*a).reach, scale);
    (*a).dw = (*a).dw + grad;
    (*a).dr = (*a).dr + v.x * grad;
    (*a).dg = (*a).dg + v.y * grad;
    (*a).db = (*a).db + v.z * grad;
}

// The gradient in p of `raw_weight` (wgsl/shared/basis.wgsl) at a weight w > 0, with n held
// fixed (along the surface): phi_L K'(r) / alpha-dot max(0, n . n_k) (p - p_k) / |p - p_k|,
// phi_G G'(r) / alpha (p - p_k) / (|p - p_k| n . n_k), phi_S -2 w (p - p_k) / |p - p_k|^2.
fn raw_weight_gradient(basis: u32, p: vec3<f32>, n: vec3<f32>, pk: vec3<f32>, nk: vec3<f32>,
                       w: f32, alpha: f32, alpha_dot: f32) -> vec3<f32> {
    let d = p - pk;
    let len = length(d);
    if len <= 0.0 {
        return vec3<f32>(0.0);
    }
    let u = d / len;
    if basis == BASIS_LEHTINEN {
        let r = len / alpha_dot;
        return 6.0 * r * (r - 1.0) / alpha_dot * max(0.0, dot(n, nk)) * u;
    }
    if basis == BASIS_GAUSSIAN {
        let c = dot(n, nk);
        let r = len / (c * alpha);
        return -r * w / (c * alpha) * u;
    }
    return -2.0 * w / len * u;
}

// The point's own group's sums where any of its elements covers it, else the others'.
fn pick(own: Accumulated, other: Accumulated) -> Accumulated {
    if own.sum.w > 0.0 {
        return own;
    }
    return other;
}

// The sums over the elements covering p, with raw weights w_k: those of the point's group
// where any covers it, else the others (wgsl/shared/basis.wgsl `same_group`, as
// wgsl/basis_eval.wgsl).
fn accumulate(p: vec3<f32>, n: vec3<f32>, group: u32) -> Accumulated {
    var own = no_sum();
    var other = own;
    if params.basis == BASIS_SHEPARD {
        for (var k = 0u; k < params.num_elements; k = k + 1u) {
            let e = elements[k];
            let w = raw_weight(BASIS_SHEPARD, p, n, e.position, e.normal, 0.0, 0.0);
            if w >= INF_DISTANCE {
                // Interpolating at a centroid: nothing to reuse around it.
                var at = no_sum();
                at.sum = vec4<f32>(element_value(k), 1.0);
                at.reach = 0.0;
                return at;
            }
            if w <= 0.0 {
                continue;
            }
            let grad = raw_weight_gradient(BASIS_SHEPARD, p, n, e.position, e.normal, w, 0.0, 0.0);
            let sd = inverseSqrt(w);
            if same_group(group, e.group) {
                add_element(&own, k, w, grad, sd);
            } else {
                add_element(&other, k, w, grad, sd);
            }
        }
        return pick(own, other);
    }
    // Every element the point's cell of the support grid lists, in element order
    // (wgsl/shared/support_grid.wgsl); those that do not reach the point weigh 0.
    // (The point's bucket, then the wide list: wgsl/shared/support_grid.wgsl.)
    var walk = grid_walk(p);
    for (var k = grid_next(&walk); k != GRID_NONE; k = grid_next(&walk)) {
        let e = elements[k];
        let r = radii[k];
        let w = raw_weight(params.basis, p, n, e.position, e.normal, r.x, r.y);
        if w > 0.0 {
            let scale = select(r.x, r.y, params.basis == BASIS_LEHTINEN);
            let grad = raw_weight_gradient(params.basis, p, n, e.position, e.normal, w, r.x, r.y);
            if same_group(group, e.group) {
                add_element(&own, k, w, grad, scale);
            } else {
                add_element(&other, k, w, grad, scale);
            }
        }
    }
    return pick(own, other);
}

// The point a camera sample shades: the hit, its normal facing the camera, its basis group;
// ok false for a miss or the back of a single-sided surface.
struct Shading {
    ok: bool,
    p: vec3<f32>,
    n: vec3<f32>,
    group: u32,
}

fn shading_point(i: u32) -> Shading {
    let h = hits[i];
    var out = Shading(false, vec3<f32>(0.0), vec3<f32>(0.0), 0u);
    if h.tri == INVALID {
        return out;
    }
    let ray = rays[i];
    let s = surfaces[i];
    var n = s.normal;
    if dot(n, ray.dir) > 0.0 {
        if (material_flags[s.material] & 1u) == 0u {
            return out;
        }
        n = -n;
    }
    return Shading(true, ray.origin + h.t * ray.dir, n, s.material + 1u);
}

// The basis's value from its sums (phi_G is not normalised).
fn basis_of(acc: vec4<f32>) -> vec3<f32> {
    return select(acc.xyz / acc.w, acc.xyz, params.basis == BASIS_GAUSSIAN);
}

// Whether a sample at (p, n) of `group` takes the pixel centre's value `c`.
fn reuses(c: CachedBasis, p: vec3<f32>, n: vec3<f32>, group: u32) -> bool {
    return c.reach > 0.0 && c.group == group && dot(n, c.normal) >= REUSE_COS
        && distance(p, c.position) <= REUSE_FRACTION * c.reach;
}

// The basis at each pixel centre's hit (rays, hits and surfaces bound as the centre rays').
@compute @workgroup_size(64)
fn cache_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = params.first_pixel + linear_workgroup(wid, nwg) * 64u + lid;
    if i >= params.pixels {
        return;
    }
    let z = vec4<f32>(0.0);
    var entry = CachedBasis(vec3<f32>(0.0), 0.0, vec3<f32>(0.0), 0u, vec3<f32>(0.0), 0u, z, z, z);
    let sp = shading_point(i);
    if sp.ok {
        let a = accumulate(sp.p, sp.n, sp.group);
        if a.sum.w > 0.0 {
            let value = basis_of(a.sum);
            // grad (sum lambda w / sum w) = (sum lambda grad w - B sum grad w) / sum w; phi_G's
            // sum is not normalised.
            var gr = a.dr;
            var gg = a.dg;
            var gb = a.db;
            if params.basis != BASIS_GAUSSIAN {
                gr = (a.dr - value.x * a.dw) / a.sum.w;
                gg = (a.dg - value.y * a.dw) / a.sum.w;
                gb = (a.db - value.z * a.dw) / a.sum.w;
            }
            entry = CachedBasis(sp.p, a.reach, sp.n, sp.group, value, 0u,
                                vec4<f32>(gr, 0.0), vec4<f32>(gg, 0.0), vec4<f32>(gb, 0.0));
        }
    }
    cache[i] = entry;
}

@compute @workgroup_size(64)
fn render_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = params.first_pixel + linear_workgroup(wid, nwg) * 64u + lid;
    if i >= params.pixels {
        return;
    }
    var value = vec4<f32>(0.0);
    let sp = shading_point(i);
    if sp.ok {
        // A uniform branch (the same for every pixel of the dispatch).
        var covered = true;
        var basis_value = vec3<f32>(0.0);
        if params.indirect_scale > 0.0 {
            var reused = false;
            if params.reuse != 0u {
                let c = cache[i];
                if reuses(c, sp.p, sp.n, sp.group) {
                    let dp = sp.p - c.position;
                    let step = vec3<f32>(dot(c.grad_r.xyz, dp), dot(c.grad_g.xyz, dp),
                                         dot(c.grad_b.xyz, dp));
                    basis_value = (c.value + step) * params.indirect_scale;
                    reused = true;
                }
            }
            if !reused {
                let acc = accumulate(sp.p, sp.n, sp.group);
                covered = acc.sum.w > 0.0;
                if covered {
                    basis_value = basis_of(acc.sum) * params.indirect_scale;
                }
            }
        }
        var b = basis_value;
        if params.pixel_mode != 0u {
            let ps = pixel_sites[i];
            var direct = vec3<f32>(0.0);
            if params.punctual != 0u {
                direct = pixel_direct[i].xyz;
            }
            // Next-event estimates are cast at the shaded samples only (src/solve/render.rs
            // `indirect_subset`), with the indirect term's weight.
            if params.nee != 0u && params.indirect_scale > 0.0 {
                // At 0 or above: the estimate's control variate (wgsl/nee.wgsl) can leave it
                // below in an umbra.
                direct = direct + max(pixel_emitted[i].xyz, vec3<f32>(0.0))
                    * (params.indirect_scale * params.emitted_scale);
            }
            b = PI * ps.emission + ps.albedo * (direct + basis_value);
        }
        value = vec4<f32>(max(b, vec3<f32>(0.0)) / PI,
                          select(params.indirect_scale, 0.0, covered));
    }
    add_sample(i, value, params.weight, params.first);
}
