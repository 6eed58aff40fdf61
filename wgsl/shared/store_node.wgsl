// Writing BvhNodes across the two node bindings (wgsl/shared/bvh_types.wgsl explains the
// split). A stage that includes this file declares `nodes0` and `nodes1`
// (array<BvhNode>, read_write) itself.

fn store_node_split(i: u32, split: u32, nd: BvhNode) {
    if i < split {
        nodes0[i] = nd;
    } else {
        nodes1[i - split] = nd;
    }
}
