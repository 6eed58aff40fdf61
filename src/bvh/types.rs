//! GPU-visible BVH structs. Keep in sync with wgsl/shared/bvh_types.wgsl (and `QNode` with
//! wgsl/bvh_quantize.wgsl and wgsl/shared/traverse.wgsl).

use bytemuck::{Pod, Zeroable};

/// Child reference flag: the low 31 bits index a leaf (a triangle in BVH order).
pub const LEAF_BIT: u32 = 0x8000_0000;
/// No child (only in the root of a tree with fewer than two triangles).
pub const INVALID: u32 = 0xffff_ffff;

/// A binary node storing both children's boxes, so one 64-byte fetch tests both.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct BvhNode {
    pub lmin: [f32; 3],
    pub left: u32,
    pub lmax: [f32; 3],
    pub right: u32,
    pub rmin: [f32; 3],
    pub pad0: u32,
    pub rmax: [f32; 3],
    pub pad1: u32,
}
const _: () = assert!(std::mem::size_of::<BvhNode>() == 64);

impl BvhNode {
    /// The root of an empty tree: no children.
    pub const EMPTY: BvhNode = BvhNode {
        lmin: [0.0; 3],
        left: INVALID,
        lmax: [0.0; 3],
        right: INVALID,
        rmin: [0.0; 3],
        pad0: 0,
        rmax: [0.0; 3],
        pad1: 0,
    };

    /// (child reference, box min, box max) of both children, skipping INVALID ones.
    pub fn children(&self) -> impl Iterator<Item = (u32, [f32; 3], [f32; 3])> {
        [
            (self.left, self.lmin, self.lmax),
            (self.right, self.rmin, self.rmax),
        ]
        .into_iter()
        .filter(|c| c.0 != INVALID)
    }
}

/// A leaf triangle in BVH order: v0 and the edges to v1 and v2 (Moller-Trumbore), and the
/// scene's index of the triangle.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct TriAccel {
    pub v0: [f32; 3],
    pub id: u32,
    pub e1: [f32; 3],
    pub pad0: u32,
    pub e2: [f32; 3],
    pub pad1: u32,
}
const _: () = assert!(std::mem::size_of::<TriAccel>() == 48);

/// A node as traversal reads it (wgsl/bvh_quantize.wgsl, wgsl/shared/traverse.wgsl): both
/// children's boxes as 16-bit grid coordinates, min xyz then max xyz packed two to a word,
/// and the child references (32 bytes, half a [`BvhNode`]).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Pod, Zeroable)]
pub struct QNode {
    /// Left box (3 words) and `left`.
    pub a: [u32; 4],
    /// Right box (3 words) and `right`.
    pub b: [u32; 4],
}
const _: () = assert!(std::mem::size_of::<QNode>() == 32);

/// Where the node and triangle arrays split across their two bindings, and the grid of the
/// quantized nodes: a stored coordinate q means (grid_base + q) * grid_step.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct BvhInfo {
    pub node_split: u32,
    pub tri_split: u32,
    pub num_tris: u32,
    pub num_nodes: u32,
    pub grid_base: [i32; 3],
    /// 1: traversal tests its hits' alpha (wgsl/shared/traverse.wgsl `cut_out`); set by
    /// `Bvh::attach_materials` for a scene with alphaMode MASK materials.
    pub alpha_test: u32,
    pub grid_step: [f32; 3],
    pub pad1: u32,
}
const _: () = assert!(std::mem::size_of::<BvhInfo>() == 48);

impl BvhInfo {
    /// The counts, with the grid left to the quantize pass.
    pub fn counts(node_split: u32, tri_split: u32, num_tris: u32, num_nodes: u32) -> BvhInfo {
        BvhInfo {
            node_split,
            tri_split,
            num_tris,
            num_nodes,
            ..Zeroable::zeroed()
        }
    }
}
