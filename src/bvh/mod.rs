//! The scene BVH: built on the GPU (`build.rs`, wgsl/bvh_*.wgsl), traversed in
//! wgsl/shared/traverse.wgsl. On the host there is only what tests and statistics need: a
//! download, `validate()` of every structural invariant, and the SAH cost.

mod build;
mod ploc;
mod sort;
pub mod types;

pub use build::{BuildOptions, Builder, BvhBuilder};
pub use sort::RadixSort;
pub use types::{BvhInfo, BvhNode, INVALID, LEAF_BIT, QNode, TriAccel};

use crate::Result;
use crate::gpu::Gpu;

/// What a tree without [`Bvh::attach_materials`] binds in place of the materials, one
/// buffer in all five bindings: its `alpha_test` is 0, so nothing reads it, but every
/// binding needs room for one element (a `GpuMaterial` is the largest).
fn surface_placeholder(gpu: &Gpu) -> Result<[wgpu::Buffer; 5]> {
    let size = std::mem::size_of::<crate::gpu_scene::GpuMaterial>() as u64;
    let b = gpu.storage("no alpha test", size)?;
    Ok(std::array::from_fn(|_| b.clone()))
}

/// A BVH on the GPU: nodes and leaf triangles, each split across two bindings (the second
/// holds a dummy element when everything fits the first). The float nodes are what the
/// builder writes and `download` returns; traversal reads their quantized copy
/// (`QNode`, wgsl/bvh_quantize.wgsl), split at the same node index.
pub struct Bvh {
    /// The counts and split; the grid only for uploaded trees (a built tree's grid is
    /// written on the GPU and stays there).
    pub info: BvhInfo,
    nodes: [wgpu::Buffer; 2],
    qnodes: [wgpu::Buffer; 2],
    tris: [wgpu::Buffer; 2],
    info_buf: wgpu::Buffer,
    /// What the alpha test of wgsl/shared/traverse.wgsl reads, in its binding order
    /// (material ids, materials, corner attributes x 2, texture table and texels): the
    /// scene's, once [`Bvh::attach_materials`] has run; else placeholders.
    surface: [wgpu::Buffer; 5],
    /// The attached materials' features (wgsl/shared/material.wgsl `TEXTURES`,
    /// `VERTEX_COLORS`): the variant of the tracing stages over this tree
    /// ([`crate::trace::Traversal::for_tree`]). Before [`Bvh::attach_materials`], the
    /// placeholders' (factors alone).
    pub(crate) material_features: crate::gpu_scene::MaterialFeatures,
}

/// The names of wgsl/shared/traverse.wgsl's bindings 5-9 (the alpha test's inputs).
pub const SURFACE_BINDINGS: [&str; 5] = [
    "material_ids",
    "materials",
    "corner_attrs0",
    "corner_attrs1",
    "texels",
];

/// Where `BvhInfo::alpha_test` lies in the tree's info buffer.
const ALPHA_TEST_OFFSET: u64 = std::mem::offset_of!(BvhInfo, alpha_test) as u64;

impl Bvh {
    /// The tree's bindings 0-4 (wgsl/shared/bvh_walk.wgsl), in order: every walk's.
    pub fn bindings(&self) -> [(&'static str, wgpu::BindingResource<'_>); 5] {
        [
            ("bvh_qnodes0", self.qnodes[0].as_entire_binding()),
            ("bvh_qnodes1", self.qnodes[1].as_entire_binding()),
            ("bvh_tris0", self.tris[0].as_entire_binding()),
            ("bvh_tris1", self.tris[1].as_entire_binding()),
            ("bvh_info", self.info_buf.as_entire_binding()),
        ]
    }

    /// Bindings 0-9 of every stage that traces rays (wgsl/shared/traverse.wgsl), in order:
    /// the tree, then what its alpha test reads (the attached materials, or placeholders).
    pub fn trace_bindings(&self) -> [(&'static str, wgpu::BindingResource<'_>); 10] {
        self.trace_bindings_with(&self.surface)
    }

    /// [`Bvh::trace_bindings`] with `surface` (`GpuMaterials::surface_buffers`) in place of
    /// the attached materials.
    pub fn trace_bindings_with<'a>(
        &'a self,
        surface: &'a [wgpu::Buffer; 5],
    ) -> [(&'static str, wgpu::BindingResource<'a>); 10] {
        let [a, b, c, d, e] = self.bindings();
        let s = |i: usize| (SURFACE_BINDINGS[i], surface[i].as_entire_binding());
        [a, b, c, d, e, s(0), s(1), s(2), s(3), s(4)]
    }

    /// Let rays through the tree pass where its triangles are cut out or, by chance, where
    /// they are blended or transmit (alphaMode MASK and BLEND, KHR_materials_transmission;
    /// wgsl/shared/traverse.wgsl `cut_out`):
    /// the scene's materials, for a tree built over `scene`'s triangles in their order.
    /// Traversal reads them only when some material is (`GpuMaterials::alpha_test`), so an
    /// opaque scene's rays cost what they did.
    pub fn attach_materials(
        &mut self,
        gpu: &Gpu,
        scene: &crate::gpu_scene::GpuScene,
        mats: &crate::gpu_scene::GpuMaterials,
    ) {
        self.surface = mats.surface_buffers(scene);
        self.info.alpha_test = mats.alpha_test as u32;
        self.material_features = mats.features;
        gpu.queue.write_buffer(
            &self.info_buf,
            ALPHA_TEST_OFFSET,
            bytemuck::bytes_of(&self.info.alpha_test),
        );
    }

    /// Upload a tree built elsewhere (tests compare traversal over reference trees), with
    /// its nodes quantized on the host ([`BvhHost::quantize`], the twin of the GPU pass).
    /// The product always builds on the GPU (`BvhBuilder`).
    pub fn upload(gpu: &Gpu, host: &BvhHost) -> Result<Bvh> {
        let num_tris = host.tris.len() as u32;
        let num_nodes = host.nodes.len() as u32;
        let (grid, qnodes) = host.quantize();
        let info = BvhInfo {
            grid_base: grid.base,
            grid_step: grid.step,
            ..BvhInfo::counts(num_nodes, num_tris, num_tris, num_nodes)
        };
        Ok(Bvh {
            info,
            nodes: [
                gpu.storage_init("bvh nodes0", &host.nodes)?,
                gpu.storage("bvh nodes1", 64)?,
            ],
            qnodes: [
                gpu.storage_init("bvh qnodes0", &qnodes)?,
                gpu.storage("bvh qnodes1", 32)?,
            ],
            tris: [
                if host.tris.is_empty() {
                    gpu.storage("bvh tris0", 48)?
                } else {
                    gpu.storage_init("bvh tris0", &host.tris)?
                },
                gpu.storage("bvh tris1", 48)?,
            ],
            info_buf: gpu.uniform_writable("bvh info", &info),
            surface: surface_placeholder(gpu)?,
            material_features: crate::gpu_scene::MaterialFeatures::NONE,
        })
    }

    /// Bytes of GPU memory the tree occupies.
    pub fn bytes(&self) -> u64 {
        self.nodes
            .iter()
            .chain(&self.qnodes)
            .chain(&self.tris)
            .map(|b| b.size())
            .sum()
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

    /// Copy the quantized nodes and the grid back (tests compare them with
    /// [`BvhHost::quantize`]).
    pub fn download_quantized(&self, gpu: &Gpu) -> Result<(Grid, Vec<QNode>)> {
        let i = self.info;
        let mut q: Vec<QNode> = gpu.read(&self.qnodes[0], i.node_split as usize)?;
        q.extend(gpu.read::<QNode>(&self.qnodes[1], (i.num_nodes - i.node_split) as usize)?);
        let info: Vec<BvhInfo> = gpu.read(&self.info_buf, 1)?;
        Ok((
            Grid {
                base: info[0].grid_base,
                step: info[0].grid_step,
            },
            q,
        ))
    }
}

/// The grid of the quantized nodes: a stored coordinate q means (base + q) * step per axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    pub base: [i32; 3],
    pub step: [f32; 3],
}

/// The smallest power of two at or above `x` (positive, normal): exact, and so is its
/// inverse.
fn pow2_ceil(x: f32) -> f32 {
    let bits = x.to_bits();
    let mut e = bits & 0x7f80_0000;
    if bits & 0x007f_ffff != 0 {
        e += 0x0080_0000;
    }
    f32::from_bits(e)
}

impl Grid {
    /// The grid over a root box (wgsl/bvh_quantize.wgsl has the reasoning): per axis the
    /// power-of-two step at or above max(extent 2^-16 (1 + 2^-10), max|coord| 2^-23), and
    /// the base cell of the box's minimum. Every operation is exact or one correctly rounded
    /// f32 product, so the GPU pass gives the same bits.
    pub fn over(lo: [f32; 3], hi: [f32; 3]) -> Grid {
        let mut g = Grid {
            base: [0; 3],
            step: [0.0; 3],
        };
        for a in 0..3 {
            let extent = hi[a] - lo[a];
            let big = lo[a].abs().max(hi[a].abs());
            let want = (extent * ((1.0 + 1.0 / 1024.0) / 65536.0))
                .max(big * (1.0 / 8_388_608.0))
                .max(f32::from_bits(0x0d80_0000)); // 2^-100: a flat axis at 0 still has a step
            g.step[a] = pow2_ceil(want);
            g.base[a] = (lo[a] / g.step[a]).floor() as i32;
        }
        g
    }

    /// A box as 16-bit grid coordinates, packed as the GPU pass packs them: it contains the
    /// float box. (Division by the power-of-two step is exact, as the pass's product with
    /// its inverse.)
    pub fn quantize(&self, lo: [f32; 3], hi: [f32; 3]) -> [u32; 3] {
        let q = |v: f32, a: usize, up: bool| -> u32 {
            let c = if up {
                (v / self.step[a]).ceil()
            } else {
                (v / self.step[a]).floor()
            };
            ((c as i32) - self.base[a]).clamp(0, 65535) as u32
        };
        let (l, h) = (
            [q(lo[0], 0, false), q(lo[1], 1, false), q(lo[2], 2, false)],
            [q(hi[0], 0, true), q(hi[1], 1, true), q(hi[2], 2, true)],
        );
        [
            l[0] | (l[1] << 16),
            l[2] | (h[0] << 16),
            h[1] | (h[2] << 16),
        ]
    }

    /// The box that packed coordinates stand for (what traversal tests).
    pub fn dequantize(&self, w: [u32; 3]) -> ([f32; 3], [f32; 3]) {
        let c = |q: u32, a: usize| ((self.base[a] + q as i32) as f32) * self.step[a];
        (
            [c(w[0] & 0xffff, 0), c(w[0] >> 16, 1), c(w[1] & 0xffff, 2)],
            [c(w[1] >> 16, 0), c(w[2] & 0xffff, 1), c(w[2] >> 16, 2)],
        )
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
    /// The quantized nodes traversal reads, and their grid: the CPU twin of
    /// wgsl/bvh_quantize.wgsl (`Bvh::upload` uses it; tests compare it with the GPU pass).
    pub fn quantize(&self) -> (Grid, Vec<QNode>) {
        let (lo, hi) = self.root_box().unwrap_or(([0.0; 3], [0.0; 3]));
        let grid = Grid::over(lo, hi);
        let q = self
            .nodes
            .iter()
            .map(|n| {
                let [l0, l1, l2] = grid.quantize(n.lmin, n.lmax);
                let [r0, r1, r2] = grid.quantize(n.rmin, n.rmax);
                QNode {
                    a: [l0, l1, l2, n.left],
                    b: [r0, r1, r2, n.right],
                }
            })
            .collect();
        (grid, q)
    }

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
