// Parameters shared by the BVH build passes (bvh_*.wgsl).
// Keep in sync with src/bvh/build.rs `BuildParams`.
struct BuildParams {
    num_tris: u32,
    node_split: u32,
    tri_split: u32,
    pad: u32,
}
