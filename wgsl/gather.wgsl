// The gather transfer estimator (method.md M5; src/solve/transfer.rs): each receiver i
// casts M cosine-weighted rays; wherever a ray lands, the basis there gives row i of R:
// R_ik = (rho_i / M) sum over rays of phi_k(y). This file makes the rays and turns their
// hits into basis-evaluation queries; wgsl/trace_closest.wgsl, wgsl/hit_surface.wgsl and
// wgsl/basis_eval.wgsl do the rest, and wgsl/jacobi_sparse.wgsl iterates with the result.
//   rays_main:    ray r of receiver i (index i * M + r), from a self-intersection-free
//                 origin, cosine-weighted about the site's normal, stratified over the M;
//   queries_main: the hit point with its normal turned towards the ray on double-sided
//                 surfaces; a miss, or the back of a single-sided surface, gives a query
//                 with a zero normal, where every basis is 0 (no light comes from there).

#include "shared/dispatch.wgsl"
#include "shared/triangles.wgsl"
#include "shared/rng.wgsl"
#include "shared/ray.wgsl"
#include "shared/site.wgsl"
#include "shared/site_face.wgsl"
#include "shared/bvh_types.wgsl"
#include "shared/gather_params.wgsl"

@group(0) @binding(0) var<uniform> params: GatherParams;
@group(0) @binding(1) var<storage, read> positions: array<f32>;
@group(0) @binding(2) var<storage, read> sites: array<Site>;
@group(0) @binding(3) var<storage, read> material_flags: array<u32>;
@group(0) @binding(4) var<storage, read_write> rays: array<Ray>;
@group(0) @binding(5) var<storage, read> hits: array<Hit>;
@group(0) @binding(6) var<storage, read> surfaces: array<Surface>;
@group(0) @binding(7) var<storage, read_write> queries: array<Site>;

@compute @workgroup_size(64)
fn rays_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let q = linear_workgroup(wid, nwg) * 64u + lid;
    if q >= params.receivers * params.rays_per_receiver {
        return;
    }
    let s = sites[params.first_receiver + q / params.rays_per_receiver];
    // The random stream of the ray's global slot: the same rays however rows are chunked.
    let g = params.first_receiver * params.rays_per_receiver + q;
    let ng = face_normal(s);
    // Stratified over the receiver's M rays on a grid of the square that cosine_direction
    // maps onto the projected hemisphere in equal areas (wgsl/shared/rng.wgsl
    // `grid_stratified`): the row stays unbiased while its variance falls (the basis and
    // the light seen from the receiver are smooth or have edges: about M^0.5 and M^0.25
    // times less than independent rays).
    let m = params.rays_per_receiver;
    let u = grid_stratified(g % m, m, vec2<f32>(rand01(params.seed, g, 0u), rand01(params.seed, g, 1u)));
    let dir = cosine_direction(s.normal, min(u.x, 0.99999994), u.y);
    // A direction below the geometric surface (possible where shading and geometric normals
    // differ) would start inside the surface: it gathers nothing.
    let tmax = select(0.0, 3.402823e38, dot(dir, ng) > 0.0);
    rays[q] = Ray(offset_ray_origin(s.position, ng), 0.0, dir, tmax);
}

@compute @workgroup_size(64)
fn queries_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let q = linear_workgroup(wid, nwg) * 64u + lid;
    if q >= params.receivers * params.rays_per_receiver {
        return;
    }
    let h = hits[q];
    let ray = rays[q];
    var normal = vec3<f32>(0.0);
    var p = ray.origin;
    var group = 0u;
    if h.tri != INVALID {
        let sf = surfaces[q];
        group = sf.material + 1u;
        p = ray.origin + h.t * ray.dir;
        normal = sf.normal;
        if dot(normal, ray.dir) > 0.0 {
            let double_sided = (material_flags[sf.material] & 1u) != 0u;
            normal = select(vec3<f32>(0.0), -normal, double_sided);
        }
    }
    queries[q] = Site(p, h.tri, normal, 0u, vec3<f32>(0.0), group, vec3<f32>(0.0), 0u, vec2<f32>(0.0),
                      0u, 0u);
}
