// Centroid sampling (method.md M3; src/solve/centroids.rs): n sites area-uniform over the
// whole surface, hidden parts included. A double-sided triangle counts twice (a face each
// way), so it gets sites on both faces with opposite normals.
//   areas_main:  the sampled area of each triangle (x2 when double-sided) into `cdf`, which
//                wgsl/scan_f32.wgsl then turns into the cumulative area;
//   sample_main: site i inverts the cumulative area at a uniform draw (binary search), takes
//                a uniform point of that triangle, and evaluates the material there.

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
    pad: u32,
}

@group(0) @binding(0) var<uniform> params: CentroidParams;
@group(0) @binding(1) var<storage, read> positions: array<f32>;
@group(0) @binding(2) var<storage, read> normals: array<f32>;
@group(0) @binding(3) var<storage, read> material_ids: array<u32>;
@group(0) @binding(4) var<storage, read> materials: array<GpuMaterial>;
@group(0) @binding(5) var<storage, read> corner_attrs0: array<f32>;
// The rest of the corner attributes, past the first binding (wgsl/shared/material.wgsl).
@group(0) @binding(6) var<storage, read> corner_attrs1: array<f32>;
@group(0) @binding(7) var<storage, read> textures: array<GpuTexture>;
@group(0) @binding(8) var<storage, read> texels: array<u32>;
@group(0) @binding(9) var<storage, read_write> cdf: array<f32>;
@group(0) @binding(10) var<storage, read_write> sites: array<Site>;

fn face_count(tri: u32) -> f32 {
    return select(1.0, 2.0, is_double_sided(tri));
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
    cdf[t] = 0.5 * length(cross(v[1] - v[0], v[2] - v[0])) * face_count(t);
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
    // Uniform point of the triangle (Turk's square-root parameterisation).
    let r1 = sqrt(rand01(params.seed, i, 1u));
    let r2 = rand01(params.seed, i, 2u);
    let w = vec3<f32>(1.0 - r1, r1 * (1.0 - r2), r1 * r2);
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
    sites[i] = Site(p, t, n, select(0u, 1u, back), eval_albedo(t, w), material_ids[t] + 1u,
                    eval_emission(t, w), 0u, w.yz, 0u, 0u);
}
