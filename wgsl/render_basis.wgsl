// The image (method.md M7; src/solve/render.rs), at each camera sample's closest hit:
//   basis mode: the radiosity the basis represents, B(x) = sum_k lambda_k phi_k(x);
//   pixel mode: B(x) = E(x) + rho(x) [direct irradiance(x) + sum_k h_k phi_k(x)] with the
//     material and the punctual lights' direct light evaluated at the pixel (sharp shadows,
//     full texture detail) and h_k = (R lambda)_k / rho_k = (lambda_k - epsilon_k) / rho_k,
//     element k's indirect irradiance; with next-event estimation (nee = 1) the emitters'
//     direct irradiance at the pixel (wgsl/nee.wgsl) is added and the basis's estimate of
//     it, (k c rho H)_k / rho_k (src/solve/pipeline.rs `Solver::light`), taken out of h_k
//     (wgsl/element_values.wgsl makes h_k), so it is counted once;
// with the elements found through the BVH over their supports (bindings 0-4; phi_S visits
// every element), as radiance L = B / pi added into the image. The hit's normal faces the camera on
// double-sided surfaces; the back of a single-sided surface is black. A point no element
// covers is a coverage gap: counted in .w and shown magenta by the host, never NaN.

#include "shared/dispatch.wgsl"
#include "shared/traverse.wgsl"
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
    // 1: next-event estimation of the emitters' direct light (pixel mode).
    nee: u32,
    // The indirect term's weight relative to `weight` for this sample (pixel mode: the
    // subset of src/solve/render.rs `indirect_subset`; 0: not evaluated); 1 in basis mode.
    indirect_scale: f32,
    // 1: the scene has punctual lights and `pixel_direct` holds their direct light.
    punctual: u32,
    // The first pixel of this dispatch (src/solve/render.rs splits the pixels into ranges).
    first_pixel: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(5) var<uniform> params: RenderParams;
@group(0) @binding(6) var<storage, read> rays: array<Ray>;
@group(0) @binding(7) var<storage, read> hits: array<Hit>;
@group(0) @binding(8) var<storage, read> surfaces: array<Surface>;
// Bit 0: double-sided, per material (src/gpu_scene.rs MATERIAL_DOUBLE_SIDED).
@group(0) @binding(9) var<storage, read> material_flags: array<u32>;
@group(0) @binding(10) var<storage, read> elements: array<Site>;
@group(0) @binding(11) var<storage, read> radii: array<vec2<f32>>;
// What each element carries (element_value): lambda (basis mode) or its indirect
// irradiance h_k (pixel mode, made by wgsl/element_values.wgsl once per render).
@group(0) @binding(12) var<storage, read> values: array<vec4<f32>>;
// Pixel mode: per pixel its site (wgsl/hit_sites.wgsl) and the punctual lights' direct
// irradiance (wgsl/emission.wgsl). Placeholders in basis mode (and the direct light without
// punctual lights).
@group(0) @binding(13) var<storage, read> pixel_sites: array<Site>;
@group(0) @binding(14) var<storage, read> pixel_direct: array<vec4<f32>>;
// With nee: per pixel the emitters' sampled direct irradiance (a placeholder otherwise).
@group(0) @binding(15) var<storage, read> pixel_emitted: array<vec4<f32>>;
// Per pixel: radiance (rgb) and the fraction of samples that were coverage gaps (w).
@group(0) @binding(16) var<storage, read_write> image: array<vec4<f32>>;

// What element k contributes: lambda_k (basis mode) or its indirect irradiance h_k.
fn element_value(k: u32) -> vec3<f32> {
    return values[k].xyz;
}

fn point_in_box(p: vec3<f32>, lo: vec3<f32>, hi: vec3<f32>) -> bool {
    return all(p >= lo) && all(p <= hi);
}

// (sum_k lambda_k w_k, sum_k w_k) over the elements covering p, with raw weights w_k: those
// of the point's group where any covers it, else the others (wgsl/shared/basis.wgsl
// `same_group`, as wgsl/basis_eval.wgsl).
fn accumulate(p: vec3<f32>, n: vec3<f32>, group: u32) -> vec4<f32> {
    var own = vec4<f32>(0.0);
    var other = vec4<f32>(0.0);
    if params.basis == BASIS_SHEPARD {
        for (var k = 0u; k < params.num_elements; k = k + 1u) {
            let e = elements[k];
            let w = raw_weight(BASIS_SHEPARD, p, n, e.position, e.normal, 0.0, 0.0);
            if w >= INF_DISTANCE {
                return vec4<f32>(element_value(k), 1.0); // interpolating at a centroid
            }
            if same_group(group, e.group) {
                own = own + vec4<f32>(w * element_value(k), w);
            } else {
                other = other + vec4<f32>(w * element_value(k), w);
            }
        }
        return select(other, own, own.w > 0.0);
    }
    if bvh_info.num_tris == 0u {
        return own;
    }
    var sp = 0u;
    var node = 0u;
    loop {
        let nd = load_node(node);
        var next = array<u32, 2>(INVALID, INVALID);
        let kids = array<u32, 2>(nd.left, nd.right);
        let lo = array<vec3<f32>, 2>(nd.lmin, nd.rmin);
        let hi = array<vec3<f32>, 2>(nd.lmax, nd.rmax);
        for (var c = 0u; c < 2u; c = c + 1u) {
            if kids[c] == INVALID || !point_in_box(p, lo[c], hi[c]) {
                continue;
            }
            if (kids[c] & LEAF_BIT) == 0u {
                next[c] = kids[c];
                continue;
            }
            let k = load_tri(kids[c] & ~LEAF_BIT).id;
            let e = elements[k];
            let r = radii[k];
            let w = raw_weight(params.basis, p, n, e.position, e.normal, r.x, r.y);
            if w > 0.0 {
                if same_group(group, e.group) {
                    own = own + vec4<f32>(w * element_value(k), w);
                } else {
                    other = other + vec4<f32>(w * element_value(k), w);
                }
            }
        }
        if !advance(next[0], next[1], &walk_stack, &sp, &node) {
            break;
        }
    }
    return select(other, own, own.w > 0.0);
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
    let h = hits[i];
    if h.tri != INVALID {
        let ray = rays[i];
        let s = surfaces[i];
        var n = s.normal;
        var visible_face = true;
        if dot(n, ray.dir) > 0.0 {
            visible_face = (material_flags[s.material] & 1u) != 0u;
            n = -n;
        }
        if visible_face {
            let p = ray.origin + h.t * ray.dir;
            // A uniform branch (the same for every pixel of the dispatch).
            var covered = true;
            var basis_value = vec3<f32>(0.0);
            if params.indirect_scale > 0.0 {
                let acc = accumulate(p, n, s.material + 1u);
                covered = acc.w > 0.0;
                if covered {
                    basis_value = select(acc.xyz / acc.w, acc.xyz, params.basis == BASIS_GAUSSIAN)
                        * params.indirect_scale;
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
                    direct = direct + pixel_emitted[i].xyz * params.indirect_scale;
                }
                b = PI * ps.emission + ps.albedo * (direct + basis_value);
            }
            value = vec4<f32>(max(b, vec3<f32>(0.0)) / PI,
                              select(params.indirect_scale, 0.0, covered));
        }
    }
    add_sample(i, value, params.weight, params.first);
}
