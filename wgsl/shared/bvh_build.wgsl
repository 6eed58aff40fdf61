// Parameters shared by the BVH build passes (bvh_*.wgsl).
// Keep in sync with src/bvh/build.rs `BuildParams`.
struct BuildParams {
    num_tris: u32,
    node_split: u32,
    tri_split: u32,
    // The first node of a wgsl/bvh_quantize.wgsl dispatch (the pass runs in ranges of at
    // most `gpu.caps.bvh_items` nodes, src/bvh/build.rs); 0 for every other pass.
    first: u32,
}
