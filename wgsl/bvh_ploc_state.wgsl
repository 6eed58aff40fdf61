// PLOC iteration bookkeeping (src/bvh/ploc.rs): after wgsl/bvh_ploc.wgsl's compaction,
// move to the next iteration's cluster count and write its indirect dispatch sizes (folded
// into 2-D like src/gpu/kernel.rs `grid`). A separate file because the dispatch-size buffer
// must not be bound to the kernels it sizes.

#include "shared/ploc_types.wgsl"

@group(0) @binding(0) var<uniform> params: PlocParams;
@group(0) @binding(1) var<storage, read_write> state: PlocState;
@group(0) @binding(2) var<storage, read_write> args: PlocArgs;

fn fold(groups: u32) -> vec3<u32> {
    if groups == 0u {
        return vec3<u32>(0u, 1u, 1u);
    }
    let m = max(params.max_groups_per_dim, 1u);
    if groups <= m {
        return vec3<u32>(groups, 1u, 1u);
    }
    let y = (groups + m - 1u) / m;
    return vec3<u32>((groups + y - 1u) / y, y, 1u);
}

@compute @workgroup_size(1)
fn state_main() {
    if state.count > 1u {
        state.worked = state.worked + 1u;
        state.merged = state.merged + state.new_nodes;
        state.count = state.next_count;
    }
    let count = select(0u, state.count, state.count > 1u);
    args.clusters = fold((count + 255u) / 256u);
    args.blocks = fold((count + 4095u) / 4096u);
}
