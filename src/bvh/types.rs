//! GPU-visible BVH structs. Keep in sync with wgsl/shared/bvh_types.wgsl.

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

/// Where the node and triangle arrays split across their two bindings.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Pod, Zeroable)]
pub struct BvhInfo {
    pub node_split: u32,
    pub tri_split: u32,
    pub num_tris: u32,
    pub num_nodes: u32,
}
const _: () = assert!(std::mem::size_of::<BvhInfo>() == 16);
