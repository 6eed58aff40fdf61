// Structs of the PLOC builder (wgsl/bvh_ploc.wgsl, wgsl/bvh_ploc_state.wgsl).
// Keep in sync with src/bvh/ploc.rs.

struct PlocParams {
    num_tris: u32,
    node_split: u32,
    radius: u32,
    max_groups_per_dim: u32,
    // The first cluster of this dispatch (a multiple of BLOCK): 0 for an iteration in one
    // indirect dispatch per pass, the range's start when an iteration over more clusters
    // than one submission may hold runs in ranges (src/bvh/ploc.rs).
    first: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

// A cluster: a subtree's box, its node reference (internal index or LEAF_BIT | leaf) and
// its height (0 for a leaf).
struct Cluster {
    lo: vec3<f32>,
    node: u32,
    hi: vec3<f32>,
    height: u32,
}

// The iteration's state on the GPU, so the host records iterations without reading back.
struct PlocState {
    // Clusters this iteration, and after it.
    count: u32,
    next_count: u32,
    // Nodes made in earlier iterations, and in this one.
    merged: u32,
    new_nodes: u32,
    // Height of the finished tree (set when the root is made).
    root_height: u32,
    // Iterations that merged clusters (those recorded after the tree was done do nothing).
    worked: u32,
    pad1: u32,
    pad2: u32,
}

// Indirect dispatch sizes (x, y, z) for per-cluster and per-block kernels.
struct PlocArgs {
    clusters: vec3<u32>,
    pad0: u32,
    blocks: vec3<u32>,
    pad1: u32,
}
