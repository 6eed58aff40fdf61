//! The scene BVH: built on the GPU (`build.rs`, wgsl/bvh_*.wgsl), traversed in
//! wgsl/shared/traverse.wgsl. On the host there is only what tests and statistics need: a
//! download, `validate()` of every structural invariant, and the SAH cost.

mod build;
mod ploc;
mod sort;
pub mod types;

pub use build::{BuildOptions, Builder, BvhBuilder};
pub use sort::RadixSort;
pub use types::{BvhInfo, BvhNode, INVALID, LEAF_BIT, TriAccel};

use crate::Result;
use crate::gpu::Gpu;

/// A BVH on the GPU: nodes and leaf triangles, each split across two bindings (the second
/// holds a dummy element when everything fits the first).
pub struct Bvh {
    pub info: BvhInfo,
    nodes: [wgpu::Buffer; 2],
    tris: [wgpu::Buffer; 2],
    info_buf: wgpu::Buffer,
}

impl Bvh {
    /// The tree's bindings 0-4 of every tracing stage (wgsl/shared/traverse.wgsl), in order.
    pub fn bindings(&self) -> [(&'static str, wgpu::BindingResource<'_>); 5] {
        [
            ("bvh_nodes0", self.nodes[0].as_entire_binding()),
            ("bvh_nodes1", self.nodes[1].as_entire_binding()),
            ("bvh_tris0", self.tris[0].as_entire_binding()),
            ("bvh_tris1", self.tris[1].as_entire_binding()),
            ("bvh_info", self.info_buf.as_entire_binding()),
        ]
    }

    /// Upload a tree built elsewhere (tests compare traversal over reference trees). The
    /// product always builds on the GPU (`BvhBuilder`).
    pub fn upload(gpu: &Gpu, host: &BvhHost) -> Result<Bvh> {
        let num_tris = host.tris.len() as u32;
        let num_nodes = host.nodes.len() as u32;
        let info = BvhInfo {
            node_split: num_nodes,
            tri_split: num_tris,
            num_tris,
            num_nodes,
        };
        Ok(Bvh {
            info,
            nodes: [
                gpu.storage_init("bvh nodes0", &host.nodes)?,
                gpu.storage("bvh nodes1", 64)?,
            ],
            tris: [
                if host.tris.is_empty() {
                    gpu.storage("bvh tris0", 48)?
                } else {
                    gpu.storage_init("bvh tris0", &host.tris)?
                },
                gpu.storage("bvh tris1", 48)?,
            ],
            info_buf: gpu.uniform("bvh info", &info),
        })
    }

    /// Bytes of GPU memory the tree occupies.
    pub fn bytes(&self) -> u64 {
        self.nodes.iter().chain(&self.tris).map(|b| b.size()).sum()
    }

    /// The leaf triangles and the split, for the one stage that relabels leaves
    /// (wgsl/order_sites.wgsl binds them read-write under these names).
    pub fn leaf_bindings(&self) -> [(&'static str, wgpu::BindingResource<'_>); 3] {
        [
            ("bvh_info", self.info_buf.as_entire_binding()),
            ("bvh_tris0", self.tris[0].as_entire_binding()),
            ("bvh_tris1", self.tris[1].as_entire_binding()),
        ]
    }

    /// Copy the tree back (tests and statistics only).
    pub fn download(&self, gpu: &Gpu) -> Result<BvhHost> {
        let i = self.info;
        let mut nodes: Vec<BvhNode> = gpu.read(&self.nodes[0], i.node_split as usize)?;
        nodes.extend(gpu.read::<BvhNode>(&self.nodes[1], (i.num_nodes - i.node_split) as usize)?);
        let mut tris: Vec<TriAccel> = gpu.read(&self.tris[0], i.tri_split as usize)?;
        tris.extend(gpu.read::<TriAccel>(&self.tris[1], (i.num_tris - i.tri_split) as usize)?);
        Ok(BvhHost { nodes, tris })
    }
}

/// A BVH in host memory, in the GPU layout (root = node 0).
#[derive(Debug, Clone, Default)]
pub struct BvhHost {
    pub nodes: Vec<BvhNode>,
    pub tris: Vec<TriAccel>,
}

/// Facts `validate()` established about a tree.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TreeStats {
    /// Levels from the root to the deepest leaf (a root with leaf children has depth 1).
    pub depth: u32,
    pub internal_nodes: u32,
    pub leaves: u32,
}

/// The traversal stack of wgsl/shared/traverse.wgsl: a deeper tree could not be traversed.
pub const MAX_DEPTH: u32 = 64;

/// Cost of one node visit (two box tests) and one triangle test in the SAH cost.
pub const SAH_TRAVERSAL_COST: f64 = 1.0;
pub const SAH_INTERSECTION_COST: f64 = 1.0;

/// An axis-aligned box as (min, max) corners.
pub type Aabb = ([f32; 3], [f32; 3]);

fn area(lo: [f32; 3], hi: [f32; 3]) -> f64 {
    let d = [0, 1, 2].map(|k| (hi[k] as f64 - lo[k] as f64).max(0.0));
    2.0 * (d[0] * d[1] + d[1] * d[2] + d[2] * d[0])
}

/// The smallest box holding both.
pub fn union(a: Aabb, b: Aabb) -> Aabb {
    (
        [0, 1, 2].map(|k| a.0[k].min(b.0[k])),
        [0, 1, 2].map(|k| a.1[k].max(b.1[k])),
    )
}

impl BvhHost {
    /// The root's box (the union of its children's).
    pub fn root_box(&self) -> Option<Aabb> {
        self.nodes
            .first()?
            .children()
            .map(|c| (c.1, c.2))
            .reduce(union)
    }

    /// Check every structural invariant against the triangles the tree was built from
    /// (`positions`: 9 floats per triangle, scene order): each triangle in exactly one leaf
    /// and each leaf's copy equal to the scene's triangle; every node reached exactly once
    /// from the root (no cycles, no orphans); each child's box inside the box its parent
    /// stores for it and each leaf box containing its triangle; boxes finite; depth within
    /// [`MAX_DEPTH`].
    pub fn validate(&self, positions: &[f32]) -> std::result::Result<TreeStats, String> {
        let n = positions.len() / 9;
        if self.tris.len() != n {
            return Err(format!(
                "{} leaf triangles for {n} scene triangles",
                self.tris.len()
            ));
        }
        if n == 0 {
            return match self.nodes.first() {
                Some(r) if r.left == INVALID && r.right == INVALID => Ok(TreeStats {
                    depth: 0,
                    internal_nodes: 0,
                    leaves: 0,
                }),
                _ => Err("empty tree must be one node with no children".into()),
            };
        }
        let expect_nodes = n.saturating_sub(1).max(1);
        if self.nodes.len() != expect_nodes {
            return Err(format!(
                "{} nodes for {n} triangles, expected {expect_nodes}",
                self.nodes.len()
            ));
        }
        let mut seen_tri = vec![false; n];
        for (j, t) in self.tris.iter().enumerate() {
            let id = t.id as usize;
            if id >= n || std::mem::replace(&mut seen_tri[id], true) {
                return Err(format!(
                    "leaf {j} holds triangle {id}: out of range or repeated"
                ));
            }
            let v0 = &positions[id * 9..id * 9 + 3];
            if t.v0 != [v0[0], v0[1], v0[2]] {
                return Err(format!(
                    "leaf {j}: v0 {:?} differs from triangle {id}'s {v0:?}",
                    t.v0
                ));
            }
        }
        let mut visited = vec![false; self.nodes.len()];
        let mut leaf_seen = vec![false; n];
        let mut depth = 0u32;
        // (node, depth of node, the box its parent stores for it)
        let mut stack: Vec<(u32, u32, Option<Aabb>)> = vec![(0, 1, None)];
        let inside = |inner: Aabb, outer: Aabb| {
            (0..3).all(|k| inner.0[k] >= outer.0[k] && inner.1[k] <= outer.1[k])
        };
        while let Some((ni, d, parent_box)) = stack.pop() {
            let idx = ni as usize;
            if idx >= self.nodes.len() {
                return Err(format!(
                    "child reference to node {ni} of {}",
                    self.nodes.len()
                ));
            }
            if std::mem::replace(&mut visited[idx], true) {
                return Err(format!("node {ni} reached twice (cycle or shared child)"));
            }
            depth = depth.max(d);
            let node = &self.nodes[idx];
            let kids: Vec<_> = node.children().collect();
            if kids.is_empty() || (kids.len() == 1 && n > 1) {
                return Err(format!("node {ni} has {} children", kids.len()));
            }
            for (c, lo, hi) in kids {
                if lo.iter().chain(&hi).any(|v| !v.is_finite()) || (0..3).any(|k| lo[k] > hi[k]) {
                    return Err(format!(
                        "node {ni}: child box {lo:?}..{hi:?} not finite or inverted"
                    ));
                }
                if let Some(pb) = parent_box
                    && !inside((lo, hi), pb)
                {
                    return Err(format!(
                        "node {ni}: child box {lo:?}..{hi:?} outside {pb:?}"
                    ));
                }
                if c & LEAF_BIT != 0 {
                    let j = (c & !LEAF_BIT) as usize;
                    if j >= n || std::mem::replace(&mut leaf_seen[j], true) {
                        return Err(format!("node {ni}: leaf {j} out of range or repeated"));
                    }
                    let id = self.tris[j].id as usize;
                    for corner in positions[id * 9..id * 9 + 9].chunks(3) {
                        if !(0..3).all(|k| corner[k] >= lo[k] && corner[k] <= hi[k]) {
                            return Err(format!(
                                "leaf {j} (triangle {id}): corner {corner:?} outside {lo:?}..{hi:?}"
                            ));
                        }
                    }
                    depth = depth.max(d);
                } else {
                    stack.push((c, d + 1, Some((lo, hi))));
                }
            }
        }
        if let Some(i) = visited.iter().position(|v| !v) {
            return Err(format!("node {i} is not reachable from the root"));
        }
        if let Some(j) = leaf_seen.iter().position(|v| !v) {
            return Err(format!("leaf {j} is not reachable from the root"));
        }
        if depth > MAX_DEPTH {
            return Err(format!(
                "depth {depth} exceeds the traversal stack ({MAX_DEPTH})"
            ));
        }
        Ok(TreeStats {
            depth,
            internal_nodes: self.nodes.len() as u32,
            leaves: n as u32,
        })
    }

    /// Surface-area-heuristic cost: every node visit costs [`SAH_TRAVERSAL_COST`] and every
    /// triangle test [`SAH_INTERSECTION_COST`], each weighted by the probability that a
    /// random ray through the root box enters the box in question (area ratio). Root visit
    /// included. 0 for an empty tree.
    pub fn sah_cost(&self) -> f64 {
        let Some(root) = self.root_box() else {
            return 0.0;
        };
        let root_area = area(root.0, root.1);
        if root_area <= 0.0 {
            return SAH_TRAVERSAL_COST + self.tris.len() as f64 * SAH_INTERSECTION_COST;
        }
        let mut cost = SAH_TRAVERSAL_COST; // the root is always visited
        for node in &self.nodes {
            for (c, lo, hi) in node.children() {
                let p = area(lo, hi) / root_area;
                cost += p * if c & LEAF_BIT != 0 {
                    SAH_INTERSECTION_COST
                } else {
                    SAH_TRAVERSAL_COST
                };
            }
        }
        cost
    }
}
