// The pairwise transfer estimator (method.md M5; src/solve/transfer.rs), the seed paper's:
// element j as a point source of weight w_j at p_j, one visibility ray per pair, with the
// disk form-factor regularisation of Wallace et al. 1989:
//   G_ij = w_j cos_i cos_j V(p_i, p_j) / (pi d^2 + w_j),    R_ij = rho_i G_ij,
// V the share of light that passes between them (wgsl/shared/traverse.wgsl `transmittance`).
// The albedo is applied by the iteration (wgsl/jacobi.wgsl), so one scalar matrix serves
// all three channels. Rows are stored densely, a band of rows per dispatch (`first_row`),
// so the matrix can span several buffers within the binding limit. With `reach` > 0 the
// pairs whose support lies within reach of the receiver are left 0 here and summed by
// quadrature over j's support instead (wgsl/transfer_near.wgsl says why).

#include "shared/dispatch.wgsl"
#include "shared/traverse.wgsl"
#include "shared/triangles.wgsl"
#include "shared/site.wgsl"
#include "shared/site_face.wgsl"

// Keep in sync with src/solve/transfer.rs `PairwiseParams`.
struct PairwiseParams {
    count: u32,
    first_row: u32,
    rows: u32,
    // The near field (wgsl/transfer_near.wgsl) takes the pairs with
    // d_ij + alpha-dot_j <= reach alpha-dot_i; 0: every pair is a point source.
    reach: f32,
}

@group(0) @binding(10) var<uniform> params: PairwiseParams;
@group(0) @binding(11) var<storage, read> positions: array<f32>;
@group(0) @binding(12) var<storage, read> sites: array<Site>;
// w_j per element: the point source's intensity, the integral of phi_j over the surface
// or the paper's estimate from the radius (wgsl/element_sums.wgsl).
@group(0) @binding(13) var<storage, read> weights: array<f32>;
// rows x count, row-major, for rows first_row .. first_row + rows.
@group(0) @binding(14) var<storage, read_write> g: array<f32>;
// (alpha, alpha-dot) per element (wgsl/radii.wgsl), for the near-field test.
@group(0) @binding(15) var<storage, read> radii: array<vec2<f32>>;

const PI: f32 = 3.141592653589793;

@compute @workgroup_size(64)
fn pairwise_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let idx = linear_workgroup(wid, nwg) * 64u + lid;
    let n = params.count;
    if idx >= params.rows * n {
        return;
    }
    let i = params.first_row + idx / n;
    let j = idx % n;
    if i == j {
        g[idx] = 0.0;
        return;
    }
    let si = sites[i];
    let sj = sites[j];
    let v = sj.position - si.position;
    let d2 = dot(v, v);
    let d = sqrt(d2);
    // Near pairs: j's whole support within reach of p_i; the near-field pass sums them.
    if params.reach > 0.0 && d + radii[j].y <= params.reach * radii[i].y {
        g[idx] = 0.0;
        return;
    }
    let dir = v / max(d, 1e-30);
    let ci = dot(si.normal, dir);
    let cj = -dot(sj.normal, dir);
    let ngi = face_normal(si);
    let ngj = face_normal(sj);
    // Both faces must see each other (shading and geometric normals).
    if d == 0.0 || ci <= 0.0 || cj <= 0.0 || dot(ngi, dir) <= 0.0 || dot(ngj, dir) >= 0.0 {
        g[idx] = 0.0;
        return;
    }
    let o = offset_ray_origin(si.position, ngi);
    let target_point = offset_ray_origin(sj.position, ngj);
    let span = target_point - o;
    let len = length(span);
    let passed = transmittance(Ray(o, 0.0, span / len, len * (1.0 - 1e-6)));
    // A blended source (alphaMode BLEND) is met by a ray with probability its alpha: the
    // point source stands for that share of its area (1 elsewhere).
    let w = weights[j] * surface_coverage(sj.tri, site_barycentrics(sj));
    g[idx] = select(0.0, w * ci * cj / (PI * d2 + w) * passed, passed > 0.0);
}
