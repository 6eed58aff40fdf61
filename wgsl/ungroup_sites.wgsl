// `--basis-groups none` (src/solve/bases.rs `BasisGroups`): every element in every group,
// the basis as method.md M4 defines it. wgsl/centroids.wgsl gives each site its material's
// group; this clears them (the queries keep theirs, which an ungrouped element matches).

#include "shared/dispatch.wgsl"
#include "shared/site.wgsl"

@group(0) @binding(0) var<storage, read_write> sites: array<Site>;

@compute @workgroup_size(256)
fn ungroup_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * 256u + lid;
    if i < arrayLength(&sites) {
        sites[i].group = 0u;
    }
}
