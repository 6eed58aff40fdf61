// Centroid sampling (method.md M3; src/solve/centroids.rs): n sites area-uniform over the
// whole surface, hidden parts included. A double-sided triangle counts twice (a face each
// way), so it gets sites on both faces with opposite normals. Where an alphaMode MASK
// material cuts the surface out (wgsl/shared/traverse.wgsl `cut_out`) there is no surface,
// so no site: a masked triangle's area counts by the share of it that stays.
//   areas_main:  the sampled area of each triangle (x2 when double-sided; x the share of
//                CUT_OUT_PROBES fixed points that are not cut out, for a masked one) into
//                `cdf`, which wgsl/scan_f32.wgsl then turns into the cumulative area;
//   sample_main: site i inverts the cumulative area at a uniform draw (binary search), takes
//                a uniform point of that triangle, and evaluates the material there; on a
//                masked triangle it draws again where the point is cut out (up to
//                CUT_OUT_TRIES points, then the first probe that is not).

#include "shared/dispatch.wgsl"
#include "shared/triangles.wgsl"
#include "shared/rng.wgsl"
#include "shared/material.wgsl"
#include "shared/site.wgsl"
#include "shared/cdf.wgsl"

// Keep in sync with src/solve/centroids.rs `CentroidParams`.
struct CentroidParams {
    num_tris: u32,
    count: u32,
    seed: u32,
    // triangle_probes_main: the first triangle of this dispatch.
    first: u32,
    // 1: probes of the gap fill, which read a site's position and normal only: the
    // material is not evaluated (albedo and emission 0; triangle_probes_main always).
    geometry_only: u32,
    // large_faces_main: a face expecting at least this many area-uniform probes (one
    // element's worth) has its edges probed.
    edges_from: u32,
    // large_faces_main, edge_probes_main: the large-face list's room (entries past it are
    // dropped; the fill's probe count bounds the faces by n).
    capacity: u32,
    // edge_probes_main: the most points an edge gets (slots per face: 3 x this).
    edge_points: u32,
}

@group(0) @binding(0) var<uniform> params: CentroidParams;
@group(0) @binding(1) var<storage, read> positions: array<f32>;
@group(0) @binding(2) var<storage, read> normals: array<f32>;
@group(0) @binding(3) var<storage, read> material_ids: array<u32>;
@group(0) @binding(4) var<storage, read> materials: array<GpuMaterial>;
@group(0) @binding(5) var<storage, read> corner_attrs0: array<f32>;
// The rest of the corner attributes, past the first binding (wgsl/shared/material.wgsl).
@group(0) @binding(6) var<storage, read> corner_attrs1: array<f32>;
@group(0) @binding(7) var<storage, read> texels: array<u32>;
@group(0) @binding(8) var<storage, read_write> cdf: array<f32>;
@group(0) @binding(9) var<storage, read_write> sites: array<Site>;
// The gap fill's large faces (large_faces_main, edge_probes_main): [0] the count, then
// 2 t + face per face; a word of no use to the other passes.
@group(0) @binding(10) var<storage, read_write> large_faces: array<atomic<u32>>;

fn face_count(tri: u32) -> f32 {
    return select(1.0, 2.0, is_double_sided(tri));
}

// Fixed points per triangle that estimate the share of a masked triangle that is not cut
// out, and draws a site makes before it takes the first of them that is not. Where none of
// the CUT_OUT_PROBES stays and the triangle spans more texels of a texture its coverage
// reads than there are probes, FINE_PROBES more look again: a thin opaque feature (a
// frame's line, a twig) may cover a share of its triangle that 64 probes miss, and a
// triangle of weight 0 gets no sites, so rays that hit the feature would find no element
// there (a coverage gap; tests/alpha_mask.rs
// `thin_opaque_lines_of_a_masked_triangle_get_sites`). A triangle within fewer texels has
// its texels probed about once each already: the many small triangles of a transparent
// mesh (glTF-Sample-Assets' TransmissionTest spheres) stop at 64.
const CUT_OUT_PROBES: u32 = 64u;
const FINE_PROBES: u32 = 1024u;
const CUT_OUT_TRIES: u32 = 32u;

// MASK, BLEND or transmission: sites keep to the points of coverage > 0 (`alpha_cut_out`).
fn partly_covers(tri: u32) -> bool {
    return (materials[material_ids[tri]].flags & MATERIAL_ALPHA_TESTED) != 0u;
}

// Barycentrics of a uniform point of a triangle from (r1, r2) in [0, 1)^2 (Turk's
// square-root parameterisation).
fn uniform_point(r1: f32, r2: f32) -> vec3<f32> {
    let s = sqrt(r1);
    return vec3<f32>(1.0 - s, s * (1.0 - r2), s * r2);
}

// Probe j of a set of `count`: stratified in r1, a golden-ratio sequence in r2.
fn probe(j: u32, count: u32) -> vec3<f32> {
    return uniform_point((f32(j) + 0.5) / f32(count), fract(f32(j) * 0.618034));
}

// How many of the `count` probes of triangle tri stay.
fn probes_kept(tri: u32, count: u32) -> u32 {
    var kept = 0u;
    for (var j = 0u; j < count; j = j + 1u) {
        kept = kept + select(0u, 1u, !alpha_cut_out(tri, probe(j, count)));
    }
    return kept;
}

// The texels of texture `index` that triangle tri spans through UV set k (corner attribute)
// and transform (r0, r1).
fn texel_span(tri: u32, index: u32, k: u32, r0: vec4<f32>, r1: vec4<f32>) -> f32 {
    let t = texture_info(index);
    let a = transform_uv(interp2(tri, k, vec3<f32>(1.0, 0.0, 0.0)), r0, r1);
    let b = transform_uv(interp2(tri, k, vec3<f32>(0.0, 1.0, 0.0)), r0, r1);
    let c = transform_uv(interp2(tri, k, vec3<f32>(0.0, 0.0, 1.0)), r0, r1);
    let e = b - a;
    let f = c - a;
    return 0.5 * abs(e.x * f.y - e.y * f.x) * f32(t.width) * f32(t.height);
}

// The most texels the triangle spans of the textures its coverage reads (the base colour's
// alpha under MASK or BLEND, the transmission texture).
fn coverage_texels(tri: u32) -> f32 {
    if !TEXTURES {
        // No texture in the scene (wgsl/shared/material.wgsl's variants).
        return 0.0;
    }
    let m = materials[material_ids[tri]];
    var n = 0.0;
    if (m.flags & (MATERIAL_ALPHA_MASK | MATERIAL_ALPHA_BLEND)) != 0u && m.base_texture != NO_TEXTURE {
        n = texel_span(tri, m.base_texture, 0u, m.base_xf0, m.base_xf1);
    }
    if (m.flags & MATERIAL_TRANSMISSION) != 0u && m.transmission_texture != NO_TEXTURE {
        n = max(n, texel_span(tri, m.transmission_texture, m.transmission_uv,
                              m.transmission_xf0, m.transmission_xf1));
    }
    return n;
}

// Whether the material's factors alone leave no coverage anywhere, whatever its textures
// and vertex colours (which only multiply by at most 1): transmission 1 without a texture,
// BLEND with alpha 0, MASK with alpha below the cutoff.
fn never_covered(tri: u32) -> bool {
    let m = materials[material_ids[tri]];
    let a = m.base_color.w;
    return ((m.flags & MATERIAL_TRANSMISSION) != 0u && m.transmission >= 1.0
            && m.transmission_texture == NO_TEXTURE)
        || ((m.flags & MATERIAL_ALPHA_BLEND) != 0u && a <= 0.0)
        || ((m.flags & MATERIAL_ALPHA_MASK) != 0u && a < m.alpha_cutoff);
}

// Whether the vertex colours' alpha, which MASK and BLEND read, is the same at the three
// corners (so the same everywhere on the triangle).
fn vertex_alpha_constant(tri: u32) -> bool {
    if !VERTEX_COLORS {
        // Every corner white (wgsl/shared/material.wgsl's variants).
        return true;
    }
    let a = corner_attr(tri, 0u, 7u);
    return corner_attr(tri, 1u, 7u) == a && corner_attr(tri, 2u, 7u) == a;
}

// The share of triangle tri that is not cut out (1 unless masked), by its probes: the
// coarse set's, or the fine set's where none of the coarse stays on a triangle of more
// texels than probes.
fn kept_share(tri: u32) -> f32 {
    if !partly_covers(tri) {
        return 1.0;
    }
    if never_covered(tri) {
        return 0.0;
    }
    let texels = coverage_texels(tri);
    if texels == 0.0 && vertex_alpha_constant(tri) {
        // The same coverage everywhere on the triangle (factors alone): one probe says all.
        return select(0.0, 1.0, !alpha_cut_out(tri, vec3<f32>(1.0 / 3.0)));
    }
    let kept = probes_kept(tri, CUT_OUT_PROBES);
    if kept > 0u || texels <= f32(CUT_OUT_PROBES) {
        return f32(kept) / f32(CUT_OUT_PROBES);
    }
    return f32(probes_kept(tri, FINE_PROBES)) / f32(FINE_PROBES);
}

@compute @workgroup_size(256)
fn areas_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let t = linear_workgroup(wid, nwg) * 256u + lid;
    if t >= params.num_tris {
        return;
    }
    let v = tri_corners(t);
    cdf[t] = 0.5 * length(cross(v[1] - v[0], v[2] - v[0])) * face_count(t) * kept_share(t);
}

@compute @workgroup_size(64)
fn sample_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 64u + lid;
    if i >= params.count || params.num_tris == 0u {
        return;
    }
    let total = cdf[params.num_tris - 1u];
    let u = rand01(params.seed, i, 0u) * total;
    // The first triangle whose cumulative area exceeds u.
    let t = cdf_find(u, params.num_tris);
    let before = select(0.0, cdf[max(t, 1u) - 1u], t > 0u);
    let faces = face_count(t);
    // Which face: the half of the triangle's interval the draw fell in.
    let back = faces > 1.0 && (u - before) * 2.0 > (cdf[t] - before);
    // Uniform point of the triangle, drawn again (numbers 3, 4, ... of the site's stream)
    // while it is cut out: uniform over what stays. A triangle has sites only if one of its
    // probes stays (kept_share > 0), so the fall-back to the probes always finds one.
    var w = uniform_point(rand01(params.seed, i, 1u), rand01(params.seed, i, 2u));
    if alpha_cut_out(t, w) {
        var found = false;
        for (var k = 0u; k < CUT_OUT_TRIES && !found; k = k + 1u) {
            let d = 3u + 2u * k;
            w = uniform_point(rand01(params.seed, i, d), rand01(params.seed, i, d + 1u));
            found = !alpha_cut_out(t, w);
        }
        for (var j = 0u; j < CUT_OUT_PROBES && !found; j = j + 1u) {
            w = probe(j, CUT_OUT_PROBES);
            found = !alpha_cut_out(t, w);
        }
        for (var j = 0u; j < FINE_PROBES && !found; j = j + 1u) {
            w = probe(j, FINE_PROBES);
            found = !alpha_cut_out(t, w);
        }
    }
    sites[i] = site_at(t, w, back, params.geometry_only == 0u);
}

// The site at barycentrics w of triangle t, on its back face if `back`: the interpolated
// shading normal (the face normal where it vanishes), and the material there if `material`
// (else albedo and emission 0).
fn site_at(t: u32, w: vec3<f32>, back: bool, material: bool) -> Site {
    let v = tri_corners(t);
    let p = v[0] * w.x + v[1] * w.y + v[2] * w.z;
    let b = t * 9u;
    let n0 = vec3<f32>(normals[b], normals[b + 1u], normals[b + 2u]);
    let n1 = vec3<f32>(normals[b + 3u], normals[b + 4u], normals[b + 5u]);
    let n2 = vec3<f32>(normals[b + 6u], normals[b + 7u], normals[b + 8u]);
    var n = n0 * w.x + n1 * w.y + n2 * w.z;
    let len = length(n);
    n = select(normalize(cross(v[1] - v[0], v[2] - v[0])), n / len, len > 1e-12);
    if back {
        n = -n;
    }
    var albedo = vec3<f32>(0.0);
    var emission = vec3<f32>(0.0);
    if material {
        albedo = eval_albedo(t, w);
        emission = eval_emission(t, w);
    }
    return Site(p, t, n, select(0u, 1u, back), albedo, material_ids[t] + 1u, emission, 0u,
                w.yz, 0u, 0u);
}

// The faces' shares of the area-uniform probes, `seed` of them here.
fn expected_probes(t: u32) -> f32 {
    let before = select(0.0, cdf[max(t, 1u) - 1u], t > 0u);
    let share = (cdf[t] - before) / face_count(t) / cdf[params.num_tris - 1u];
    return f32(params.seed) * share;
}

fn no_surface(i: u32, t: u32) {
    sites[i] = Site(vec3<f32>(0.0), t, vec3<f32>(0.0), 0u, vec3<f32>(0.0), 0u,
                    vec3<f32>(0.0), 0u, vec2<f32>(0.0), 0u, 0u);
}

// Fixed points of the small faces, for the coverage-gap fill (src/solve/coverage.rs): a
// small feature (a chair's foot, a rail) gets few area-uniform probes or none, and its
// own normal may face away from every centroid near it. Probe j of this dispatch is the
// barycentre of face j % 2 of triangle `first` + j / 2, if that face expects fewer than one
// of the area-uniform probes; a larger face, a back face of a single-sided triangle, or a
// point cut out is written with a zero normal, which the fill skips. (Three more points
// near the corners closed no more gaps on the corpus models of BENCHMARKS.md, "Filling
// coverage gaps".)
const TRIANGLE_PROBES: u32 = 2u;

@compute @workgroup_size(64)
fn triangle_probes_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 64u + lid;
    if i >= params.count {
        return;
    }
    let t = params.first + i / TRIANGLE_PROBES;
    let back = (i % TRIANGLE_PROBES) == 1u;
    let w = vec3<f32>(1.0 / 3.0);
    let small = t < params.num_tris && expected_probes(t) < 1.0;
    if !small || (back && !is_double_sided(t)) || alpha_cut_out(t, w) {
        no_surface(i, t);
        return;
    }
    sites[i] = site_at(t, w, back, false);
}

// The large faces, for the fill's edge probes: each face of triangle i that expects at
// least `edges_from` area-uniform probes (one element's area or more: a room's walls,
// never a fine mesh's faces) appends 2 i + face to `large_faces`. At most n faces can, as
// the faces' expectations sum to n x edges_from; the list's order is the atomics' and
// the fill's result does not depend on it (its growth is a maximum).
@compute @workgroup_size(64)
fn large_faces_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let t = linear_workgroup(wid, nwg) * 64u + lid;
    if t >= params.num_tris || expected_probes(t) < f32(params.edges_from) {
        return;
    }
    for (var f = 0u; f < u32(face_count(t)); f = f + 1u) {
        let k = atomicAdd(&large_faces[0], 1u);
        if k < params.capacity {
            atomicStore(&large_faces[1u + k], 2u * t + f);
        }
    }
}

// Points along the edges of each large face, a hair inside (CORNER_INSET of the way to the
// third corner): where a large face meets others (a room's corners and edges, the floor's
// end at an open side) the supports that the occlusion bound shrank
// (src/solve/occlusion.rs) leave slivers narrower than the area-uniform probes' spacing,
// along the edges and at the corners (BENCHMARKS.md, "The large faces' edges as probes").
// Edge k runs from corner k to corner k + 1 and gets K = clamp(ceil(length / s), 1,
// edge_points) points, at fractions 0, 1/K, ..., (K - 1)/K of its length (the first is the
// corner), s the area-uniform probes' mean spacing sqrt(area / probes) (their count is in
// `seed` here). Probe j of this dispatch is point (j mod edge_points) of edge
// (j / edge_points) mod 3 of list entry `first` + j / (3 edge_points); a point past its
// edge's K, an entry past the list's count, or a point cut out, a zero normal.
const CORNER_INSET: f32 = 1e-3;

@compute @workgroup_size(64)
fn edge_probes_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 64u + lid;
    if i >= params.count {
        return;
    }
    let per_edge = max(params.edge_points, 1u);
    let e = params.first + i / (3u * per_edge);
    if e >= min(atomicLoad(&large_faces[0]), params.capacity) {
        no_surface(i, 0u);
        return;
    }
    let face = atomicLoad(&large_faces[1u + e]);
    let t = face / 2u;
    let edge = (i / per_edge) % 3u;
    let m = i % per_edge;
    let v = tri_corners(t);
    let spacing = sqrt(cdf[params.num_tris - 1u] / f32(max(params.seed, 1u)));
    let points = u32(clamp(ceil(length(v[(edge + 1u) % 3u] - v[edge]) / spacing), 1.0,
                           f32(per_edge)));
    if m >= points {
        no_surface(i, t);
        return;
    }
    let f = f32(m) / f32(points);
    var w = vec3<f32>(CORNER_INSET);
    w[edge] = (1.0 - 2.0 * CORNER_INSET) * (1.0 - f) + CORNER_INSET;
    w[(edge + 1u) % 3u] = (1.0 - 2.0 * CORNER_INSET) * f + CORNER_INSET;
    if alpha_cut_out(t, w) {
        no_surface(i, t);
        return;
    }
    sites[i] = site_at(t, w, face % 2u == 1u, false);
}
