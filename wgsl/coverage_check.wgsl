// Whether any element covers each probe of the coverage-gap fill (src/solve/coverage.rs;
// wgsl/fill_gaps.wgsl then grows a radius for each probe that is not): psi_L > 0 by
// wgsl/shared/basis.wgsl `raw_weight`, as wgsl/basis_eval.wgsl decides it, over the
// elements the probe's cell of the support grid lists (bindings 0-2,
// wgsl/shared/support_grid.wgsl), ending at the first that does (almost every probe is
// covered).

#include "shared/dispatch.wgsl"
#include "shared/support_grid.wgsl"
#include "shared/site.wgsl"
#include "shared/basis.wgsl"
#include "shared/fill_params.wgsl"

@group(0) @binding(3) var<uniform> params: FillParams;
// The probes: position and shading normal (the Site layout).
@group(0) @binding(4) var<storage, read> probes: array<Site>;
// Per probe: 1 where an element covers it, 0 (a gap) where none does.
@group(0) @binding(5) var<storage, read_write> covered: array<u32>;
@group(0) @binding(6) var<storage, read> sites: array<Site>;
// The nominal (alpha, alpha-dot) per site (wgsl/radii.wgsl).
@group(0) @binding(7) var<storage, read> radii: array<vec2<f32>>;

@compute @workgroup_size(64)
fn check_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let q = linear_workgroup(wid, nwg) * 64u + lid;
    if q >= params.num_probes {
        return;
    }
    let p = probes[q].position;
    let normal = probes[q].normal;
    // No surface there (wgsl/centroids.wgsl `triangle_probes_main`): nothing to cover.
    var found = all(normal == vec3<f32>(0.0));
    if !found {
        // The probe's bucket, then the wide list (wgsl/shared/support_grid.wgsl).
        var walk = grid_walk(p);
        for (var k = grid_next(&walk); k != GRID_NONE; k = grid_next(&walk)) {
            let r = radii[k];
            if raw_weight(BASIS_LEHTINEN, p, normal, sites[k].position, sites[k].normal, r.x, r.y) > 0.0 {
                found = true;
                break;
            }
        }
    }
    covered[q] = select(0u, 1u, found);
}
