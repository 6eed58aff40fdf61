// BVH node and leaf-triangle layouts.
// Keep in sync with src/bvh/types.rs (`BvhNode`, `TriAccel`, `BvhInfo`).

const INVALID: u32 = 0xffffffffu;
const LEAF_BIT: u32 = 0x80000000u;

// A binary node that stores both children's boxes, so one fetch tests both (64 bytes).
// `left`/`right`: an internal node index, LEAF_BIT | leaf index, or INVALID (no child: only
// in the root of a one-triangle or empty tree).
struct BvhNode {
    lmin: vec3<f32>,
    left: u32,
    lmax: vec3<f32>,
    right: u32,
    rmin: vec3<f32>,
    pad0: u32,
    rmax: vec3<f32>,
    pad1: u32,
}

// A leaf triangle in BVH order, pre-transformed for Moller-Trumbore (48 bytes):
// v0 and the edges e1 = v1 - v0, e2 = v2 - v0; `id` is the scene's triangle index.
struct TriAccel {
    v0: vec3<f32>,
    id: u32,
    e1: vec3<f32>,
    pad0: u32,
    e2: vec3<f32>,
    pad1: u32,
}

// Where the node and triangle arrays are split across two bindings (a storage binding is
// limited, 128 MiB on lavapipe): element i lives in the first binding when i < split.
// The grid of the quantized nodes traversal reads (wgsl/bvh_quantize.wgsl): a stored
// coordinate q means (grid_base + q) * grid_step, exactly. Written by the quantize pass (or
// the host, for uploaded trees); the counts by the host.
struct BvhInfo {
    node_split: u32,
    tri_split: u32,
    num_tris: u32,
    num_nodes: u32,
    grid_base: vec3<i32>,
    // 1: test the alpha of every hit (wgsl/shared/traverse.wgsl `cut_out`); only a scene
    // tree whose materials include alphaMode MASK sets it (src/bvh/mod.rs).
    alpha_test: u32,
    grid_step: vec3<f32>,
    pad1: u32,
}
