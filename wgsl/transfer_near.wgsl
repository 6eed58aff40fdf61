// The pairwise estimator's near field (method.md M5; src/solve/transfer.rs `NearField`).
//
// Why: the paper's estimator (seed paper section VII) puts all of element j at its site p_j,
// a point source of intensity w_j. That is accurate while the kernel
// cos_x cos_y / (pi |x - y|^2) barely varies over j's support, i.e. for far pairs. For close
// pairs it does vary (and the disk regularisation of Wallace et al. 1989 caps it), and for a
// receiver on the same plane as p_j the point source gives 0 although part of j's support
// bends around the box's edge into the receiver's view: the closed white furnace renders
// 2.8% dark (README "Checked against analytic answers"). So for the pairs whose support lies
// within `reach` receiver radii (d_ij + alpha-dot_j <= reach alpha-dot_i) the point source is
// replaced by the integral it approximates, by quadrature over area-uniform points y_q of
// the whole surface (each standing for the area a = A / N) with the basis at them:
//   G_ij = sum_q a phi_j(y_q) cos_i cos_q V(p_i, y_q) / (pi d_iq^2 + a),
// each point itself regularised as a disk of its area (the same Wallace form as the far
// field, so a point next to the receiver adds at most a). The diagonal G_ii is included:
// element i's own support seen from p_i around an edge. The far pairs keep the point source
// (wgsl/transfer_pairwise.wgsl writes 0 for the near ones; this pass runs after it).
//
// One invocation per row: it alone writes the row's near entries, in the points' order, so
// the sums are deterministic without atomics. It visits the points (distance test) and
// traces a visibility ray to those within reach alpha-dot_i of p_i, a range of points per
// dispatch (src/solve/transfer.rs `near_points_per_dispatch`): on lavapipe an invocation
// that traced more than about a thousand rays in one dispatch lost the terms of its later
// points, deterministically (measured with the CPU twin in tests/solve.rs: one dispatch of
// 9,600 points at n = 300 summed only the first ~3,800; ranges of 1,024 summed all). That is
// llvmpipe's loop limit (65,535 iterations of all of an invocation's loops, src/gpu/mod.rs
// `Gpu::loop_limit`), so the ranges shrink as the reach holds more elements (--neighbors):
// about 180 rays a row a dispatch.

#include "shared/dispatch.wgsl"
#include "shared/traverse.wgsl"
#include "shared/triangles.wgsl"
#include "shared/site.wgsl"
#include "shared/site_face.wgsl"

// Keep in sync with src/solve/transfer.rs `NearParams`.
struct NearParams {
    count: u32,
    first_row: u32,
    rows: u32,
    // This dispatch's points: first_point .. end_point.
    end_point: u32,
    capacity: u32,
    // Area each point stands for: the sampled surface area / the number of points.
    point_area: f32,
    // Near pairs: d_ij + alpha-dot_j <= reach alpha-dot_i.
    reach: f32,
    first_point: u32,
}

@group(0) @binding(10) var<uniform> params: NearParams;
@group(0) @binding(11) var<storage, read> positions: array<f32>;
@group(0) @binding(12) var<storage, read> sites: array<Site>;
// (alpha, alpha-dot) per element (wgsl/radii.wgsl).
@group(0) @binding(13) var<storage, read> radii: array<vec2<f32>>;
// Area-uniform quadrature points (the Site layout) and the basis at them
// (wgsl/basis_eval.wgsl: capacity (element, bitcast phi) entries per point, and counts).
@group(0) @binding(14) var<storage, read> points: array<Site>;
@group(0) @binding(15) var<storage, read> entries: array<vec2<u32>>;
@group(0) @binding(16) var<storage, read> counts: array<u32>;
// rows x count, row-major, for rows first_row .. first_row + rows.
@group(0) @binding(17) var<storage, read_write> g: array<f32>;

const PI: f32 = 3.141592653589793;

@compute @workgroup_size(64)
fn near_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let row = linear_workgroup(wid, nwg) * 64u + lid;
    if row >= params.rows {
        return;
    }
    let n = params.count;
    let i = params.first_row + row;
    let si = sites[i];
    let ngi = face_normal(si);
    let o = offset_ray_origin(si.position, ngi);
    let reach = params.reach * radii[i].y;
    let a = params.point_area;
    let base = row * n;
    for (var q = params.first_point; q < params.end_point; q = q + 1u) {
        // The position alone first: CPU adapters load a struct member by member.
        let v = points[q].position - si.position;
        let d2 = dot(v, v);
        if d2 > reach * reach || d2 == 0.0 {
            continue;
        }
        let sq = points[q];
        let dir = v * inverseSqrt(d2);
        let ci = dot(si.normal, dir);
        let cq = -dot(sq.normal, dir);
        if ci <= 0.0 || cq <= 0.0 || dot(ngi, dir) <= 0.0 {
            continue;
        }
        let ngq = face_normal(sq);
        if dot(ngq, dir) >= 0.0 {
            continue;
        }
        let target_point = offset_ray_origin(sq.position, ngq);
        let span = target_point - o;
        let len = length(span);
        let passed = transmittance(Ray(o, 0.0, span / len, len * (1.0 - 1e-6)));
        if passed <= 0.0 {
            continue;
        }
        // The point stands for its area's covered share (alphaMode BLEND; 1 elsewhere).
        let aq = a * surface_coverage(sq.tri, site_barycentrics(sq));
        let k = aq * ci * cq / (PI * d2 + aq) * passed;
        let c = min(counts[q], params.capacity);
        for (var e = 0u; e < c; e = e + 1u) {
            let en = entries[q * params.capacity + e];
            let j = en.x;
            let dj = distance(sites[j].position, si.position);
            if dj + radii[j].y <= reach {
                g[base + j] = g[base + j] + bitcast<f32>(en.y) * k;
            }
        }
    }
}
