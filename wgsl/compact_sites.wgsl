// Keep the chosen candidates as the sites, in candidate order (src/solve/poisson.rs):
// `offsets` is the inclusive prefix sum of the kept flags (wgsl/scan_f32.wgsl over 0/1
// values: exact below 2^24 candidates, which the host checks).

#include "shared/dispatch.wgsl"
#include "shared/site.wgsl"

@group(0) @binding(0) var<storage, read> candidates: array<Site>;
@group(0) @binding(1) var<storage, read> state: array<u32>;
@group(0) @binding(2) var<storage, read_write> flags: array<f32>;
@group(0) @binding(3) var<storage, read> offsets: array<f32>;
@group(0) @binding(4) var<storage, read_write> sites: array<Site>;

@compute @workgroup_size(256)
fn flags_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let c = linear_workgroup(wid, nwg) * 256u + lid;
    if c >= arrayLength(&state) {
        return;
    }
    flags[c] = select(0.0, 1.0, state[c] == 1u);
}

@compute @workgroup_size(256)
fn compact_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let c = linear_workgroup(wid, nwg) * 256u + lid;
    if c >= arrayLength(&state) || state[c] != 1u {
        return;
    }
    sites[u32(offsets[c]) - 1u] = candidates[c];
}
