//! The GPU BVH builder: a linear BVH (Karras, HPG 2012) in six compute passes,
//!
//! | pass | file                      | reads                        | writes                |
//! |------|---------------------------|------------------------------|-----------------------|
//! | 1    | wgsl/bvh_bounds.wgsl      | positions                    | centroid_bounds       |
//! | 2    | wgsl/bvh_morton.wgsl      | positions, centroid_bounds   | keys, values          |
//! | 3    | wgsl/radix_sort.wgsl      | keys, values                 | keys, values (sorted) |
//! | 4    | wgsl/bvh_hierarchy.wgsl   | keys                         | children, parents     |
//! | 5    | wgsl/bvh_refit.wgsl       | positions, values, children, parents | boxes         |
//! | 6    | wgsl/bvh_pack.wgsl        | positions, values, children, boxes | nodes, tris     |
//! | 7    | wgsl/bvh_quantize.wgsl    | nodes                        | qnodes, info (grid)   |
//!
//! recorded into one command buffer (pass 7 into a second). That is the linear BVH ([`Builder::Lbvh`]); the
//! default [`Builder::Ploc`] replaces passes 4-5 and the node half of pass 6 by the
//! clustering iterations of wgsl/bvh_ploc.wgsl (`ploc.rs`; the last ones, from 256 clusters,
//! in one workgroup: `tail_main`). The CPU only sizes buffers
//! and records dispatches.

use super::Bvh;
use super::ploc::Ploc;
use super::sort::RadixSort;
use super::types::{BvhInfo, BvhNode, QNode, TriAccel};
use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage};
use crate::gpu::timer::{GpuTimer, begin_pass};
use crate::{Error, Result};
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// Keep in sync with wgsl/shared/bvh_build.wgsl `BuildParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct BuildParams {
    num_tris: u32,
    node_split: u32,
    tri_split: u32,
    /// The first node of a quantize dispatch (a range of the nodes); 0 for the other passes.
    first: u32,
}
const _: () = assert!(std::mem::size_of::<BuildParams>() == 16);

/// Which algorithm builds the tree's hierarchy (both start from Morton-sorted triangles).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Builder {
    /// Karras' linear BVH: fastest to build, worst trees (the split is by Morton bits).
    Lbvh,
    /// Parallel locally-ordered clustering with this search radius: near-SAH trees.
    Ploc { radius: u32 },
}

/// Build settings, as `const` presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BuildOptions {
    pub builder: Builder,
    /// Cap on the bytes of one storage binding, below the device's own limit. Only tests
    /// set it, to exercise the split of node and triangle arrays on small scenes.
    pub max_binding_bytes: Option<u64>,
}

impl BuildOptions {
    /// The default: PLOC with radius 8 (Meister and Bittner's quality/speed balance).
    pub const fn default_preset() -> BuildOptions {
        BuildOptions {
            builder: Builder::Ploc { radius: 8 },
            max_binding_bytes: None,
        }
    }

    /// The linear BVH, for comparison and for the fastest possible build.
    pub const fn lbvh() -> BuildOptions {
        BuildOptions {
            builder: Builder::Lbvh,
            max_binding_bytes: None,
        }
    }

    /// PLOC with another search radius.
    pub const fn ploc(radius: u32) -> BuildOptions {
        BuildOptions {
            builder: Builder::Ploc { radius },
            max_binding_bytes: None,
        }
    }

    /// The same, with bindings split at `bytes` (tests of the two-binding layout).
    pub const fn with_binding_cap(self, bytes: u64) -> BuildOptions {
        BuildOptions {
            max_binding_bytes: Some(bytes),
            ..self
        }
    }
}

impl Default for BuildOptions {
    fn default() -> Self {
        Self::default_preset()
    }
}

const WG: u32 = 256;

/// The compiled build kernels; make once, build many trees.
pub struct BvhBuilder {
    bounds: (Arc<Stage>, Kernel),
    morton: (Arc<Stage>, Kernel),
    sort: RadixSort,
    hierarchy: (Arc<Stage>, Kernel),
    refit: (Arc<Stage>, Kernel),
    pack: (Arc<Stage>, Kernel, Kernel),
    quantize: (Arc<Stage>, Kernel),
    ploc: Ploc,
}

fn single(gpu: &Gpu, file: &'static str, entry: &'static str) -> Result<(Arc<Stage>, Kernel)> {
    let s = Stage::new(gpu, file)?;
    let k = s.kernel(gpu, entry);
    Ok((s, k))
}

/// Elements of `elem` bytes that fit in one binding of `cap` bytes.
fn per_binding(cap: u64, elem: u64) -> u64 {
    cap / elem
}

impl BvhBuilder {
    pub fn new(gpu: &Gpu) -> Result<BvhBuilder> {
        let pack = Stage::new(gpu, "bvh_pack.wgsl")?;
        Ok(BvhBuilder {
            bounds: single(gpu, "bvh_bounds.wgsl", "centroid_bounds_main")?,
            morton: single(gpu, "bvh_morton.wgsl", "morton_main")?,
            sort: RadixSort::new(gpu)?,
            hierarchy: single(gpu, "bvh_hierarchy.wgsl", "hierarchy_main")?,
            refit: single(gpu, "bvh_refit.wgsl", "refit_main")?,
            pack: (
                pack.clone(),
                pack.kernel(gpu, "pack_nodes_main"),
                pack.kernel(gpu, "pack_tris_main"),
            ),
            quantize: single(gpu, "bvh_quantize.wgsl", "quantize_main")?,
            ploc: Ploc::new(gpu)?,
        })
    }

    /// The scene's tree as every stage that traces the scene reads it: built over its
    /// triangles with the default preset, and its materials attached for the alpha test of
    /// alphaMode MASK (`Bvh::attach_materials`).
    pub fn build_scene(
        &self,
        gpu: &Gpu,
        scene: &crate::gpu_scene::GpuScene,
        mats: &crate::gpu_scene::GpuMaterials,
    ) -> Result<Bvh> {
        let mut bvh = self.build(
            gpu,
            &scene.positions,
            scene.num_tris,
            &BuildOptions::default_preset(),
        )?;
        bvh.attach_materials(gpu, scene, mats);
        Ok(bvh)
    }

    /// Record and submit the build over `num_tris` triangles whose corners are in
    /// `positions` (9 f32 per triangle). Returns without waiting; the tree is ready for any
    /// later submission on the same queue.
    pub fn build(
        &self,
        gpu: &Gpu,
        positions: &wgpu::Buffer,
        num_tris: u32,
        opts: &BuildOptions,
    ) -> Result<Bvh> {
        self.build_timed(gpu, positions, num_tris, opts, None)
    }

    /// [`build`](Self::build), with each pass timed on the GPU by `timer` (per-pass
    /// timestamps; see `GpuTimer::read`).
    pub fn build_timed(
        &self,
        gpu: &Gpu,
        positions: &wgpu::Buffer,
        num_tris: u32,
        opts: &BuildOptions,
        mut timer: Option<&mut GpuTimer>,
    ) -> Result<Bvh> {
        let n = num_tris;
        if n >= LEAF_LIMIT {
            return Err(Error::Limits(format!(
                "{n} triangles: the BVH indexes at most {} triangles",
                LEAF_LIMIT - 1
            )));
        }
        let cap = opts
            .max_binding_bytes
            .map_or(gpu.max_binding_bytes(), |c| c.min(gpu.max_binding_bytes()));
        let num_nodes = n.saturating_sub(1).max(1);
        let node_bytes = std::mem::size_of::<BvhNode>() as u64;
        let tri_bytes = std::mem::size_of::<TriAccel>() as u64;
        let node_split = per_binding(cap, node_bytes).min(num_nodes as u64) as u32;
        let tri_split = per_binding(cap, tri_bytes).min(n as u64) as u32;
        let nodes_rest = (num_nodes - node_split) as u64;
        let tris_rest = (n - tri_split) as u64;
        if nodes_rest * node_bytes > cap || tris_rest * tri_bytes > cap {
            return Err(Error::Limits(format!(
                "BVH over {n} triangles needs {:.1} MiB of nodes and {:.1} MiB of triangles; \
                 the adapter allows two bindings of {:.1} MiB each",
                (num_nodes as u64 * node_bytes) as f64 / 1048576.0,
                (n as u64 * tri_bytes) as f64 / 1048576.0,
                cap as f64 / 1048576.0
            )));
        }
        let info = BvhInfo::counts(node_split, tri_split, n, num_nodes);
        let q_bytes = std::mem::size_of::<QNode>() as u64;
        let bvh = Bvh {
            info,
            nodes: [
                gpu.storage("bvh nodes0", node_split as u64 * node_bytes)?,
                gpu.storage("bvh nodes1", nodes_rest.max(1) * node_bytes)?,
            ],
            qnodes: [
                gpu.storage("bvh qnodes0", node_split as u64 * q_bytes)?,
                gpu.storage("bvh qnodes1", nodes_rest.max(1) * q_bytes)?,
            ],
            tris: [
                gpu.storage("bvh tris0", tri_split.max(1) as u64 * tri_bytes)?,
                gpu.storage("bvh tris1", tris_rest.max(1) * tri_bytes)?,
            ],
            info_buf: gpu.uniform_writable("bvh info", &info),
            surface: super::surface_placeholder(gpu)?,
            material_features: crate::gpu_scene::MaterialFeatures::NONE,
        };
        let (nodes, qnodes, info_buf) = (&bvh.nodes, &bvh.qnodes, &bvh.info_buf);
        if n == 0 {
            // An empty root, quantized on the host (traversal reads nothing of it).
            gpu.queue
                .write_buffer(&nodes[0], 0, bytemuck::bytes_of(&BvhNode::EMPTY));
            let (grid, q) = super::BvhHost {
                nodes: vec![BvhNode::EMPTY],
                tris: Vec::new(),
            }
            .quantize();
            gpu.queue
                .write_buffer(&qnodes[0], 0, bytemuck::cast_slice(&q));
            let with_grid = BvhInfo {
                grid_base: grid.base,
                grid_step: grid.step,
                ..info
            };
            gpu.queue
                .write_buffer(info_buf, 0, bytemuck::bytes_of(&with_grid));
            return Ok(bvh);
        }

        let nn = n as u64;
        let params = gpu.uniform(
            "bvh build params",
            &BuildParams {
                num_tris: n,
                node_split,
                tri_split,
                first: 0,
            },
        );
        let centroid_bounds = gpu.storage("bvh centroid bounds", 24)?;
        let init: [u32; 6] = [u32::MAX, u32::MAX, u32::MAX, 0, 0, 0];
        gpu.queue
            .write_buffer(&centroid_bounds, 0, bytemuck::cast_slice(&init));
        let keys = gpu.storage("bvh morton keys", nn * 4)?;
        let values = gpu.storage("bvh sort values", nn * 4)?;
        let tmp_keys = gpu.storage("bvh sort tmp keys", nn * 4)?;
        let tmp_values = gpu.storage("bvh sort tmp values", nn * 4)?;
        // The LBVH's intermediate arrays; PLOC writes nodes directly (and the pack stage
        // then only reads these as placeholders).
        let lbvh = opts.builder == Builder::Lbvh || n == 1;
        let (lb_nodes, lb_all) = if lbvh {
            (num_nodes as u64, 2 * nn - 1)
        } else {
            (1, 1)
        };
        let children = gpu.storage("bvh children", lb_nodes * 8)?;
        let parents = gpu.storage("bvh parents", lb_all * 4)?;
        let boxes = gpu.storage("bvh boxes", lb_all * 24)?;
        let arrivals = gpu.storage("bvh arrivals", lb_nodes * 4)?;

        let b_bounds = self.bounds.0.bind(
            gpu,
            &[
                ("params", params.as_entire_binding()),
                ("positions", positions.as_entire_binding()),
                ("centroid_bounds", centroid_bounds.as_entire_binding()),
            ],
        )?;
        let b_morton = self.morton.0.bind(
            gpu,
            &[
                ("params", params.as_entire_binding()),
                ("positions", positions.as_entire_binding()),
                ("centroid_bounds", centroid_bounds.as_entire_binding()),
                ("keys", keys.as_entire_binding()),
                ("values", values.as_entire_binding()),
            ],
        )?;
        let b_hier = self.hierarchy.0.bind(
            gpu,
            &[
                ("params", params.as_entire_binding()),
                ("keys", keys.as_entire_binding()),
                ("children", children.as_entire_binding()),
                ("parents", parents.as_entire_binding()),
            ],
        )?;
        let b_refit = self.refit.0.bind(
            gpu,
            &[
                ("params", params.as_entire_binding()),
                ("positions", positions.as_entire_binding()),
                ("values", values.as_entire_binding()),
                ("children", children.as_entire_binding()),
                ("parents", parents.as_entire_binding()),
                ("boxes", boxes.as_entire_binding()),
                ("arrivals", arrivals.as_entire_binding()),
            ],
        )?;
        let b_pack = self.pack.0.bind(
            gpu,
            &[
                ("params", params.as_entire_binding()),
                ("positions", positions.as_entire_binding()),
                ("values", values.as_entire_binding()),
                ("children", children.as_entire_binding()),
                ("boxes", boxes.as_entire_binding()),
                ("nodes0", nodes[0].as_entire_binding()),
                ("nodes1", nodes[1].as_entire_binding()),
                ("tris0", bvh.tris[0].as_entire_binding()),
                ("tris1", bvh.tris[1].as_entire_binding()),
            ],
        )?;
        // The quantize pass over the nodes `first ..` (its own params, the range's start).
        let b_quantize = |first: u32| {
            let params = gpu.uniform(
                "bvh quantize params",
                &BuildParams {
                    num_tris: n,
                    node_split,
                    tri_split,
                    first,
                },
            );
            self.quantize.0.bind(
                gpu,
                &[
                    ("params", params.as_entire_binding()),
                    ("nodes0", nodes[0].as_entire_binding()),
                    ("nodes1", nodes[1].as_entire_binding()),
                    ("qnodes0", qnodes[0].as_entire_binding()),
                    ("qnodes1", qnodes[1].as_entire_binding()),
                    ("bvh_info", info_buf.as_entire_binding()),
                ],
            )
        };

        let groups = n.div_ceil(WG);
        let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
        let mut enc = gpu.encoder("bvh build");
        // One compute pass per build pass, so each can be timed. Each visits every
        // triangle: a big scene's build takes a submission or more per pass
        // (src/gpu/submit.rs).
        let cap = gpu.caps.bvh_items;
        let items = n as u64;
        let mut begin = |enc: &mut wgpu::CommandEncoder, name: &str| {
            begin_pass(enc, timer.as_deref_mut(), name)
        };
        gpu.make_room(&mut enc, items, cap);
        self.bounds.1.dispatch(
            &mut begin(&mut enc, "bvh: centroid bounds"),
            &b_bounds,
            groups,
            max_dim,
        );
        gpu.make_room(&mut enc, items, cap);
        self.morton.1.dispatch(
            &mut begin(&mut enc, "bvh: morton codes"),
            &b_morton,
            groups,
            max_dim,
        );
        self.sort.encode(
            gpu,
            &mut enc,
            timer.as_deref_mut(),
            &keys,
            &values,
            &tmp_keys,
            &tmp_values,
            n,
            30,
        )?;
        let mut begin = |enc: &mut wgpu::CommandEncoder, name: &str| {
            begin_pass(enc, timer.as_deref_mut(), name)
        };
        gpu.make_room(&mut enc, items, cap);
        self.pack.2.dispatch(
            &mut begin(&mut enc, "bvh: pack triangles"),
            &b_pack,
            groups,
            max_dim,
        );
        match opts.builder {
            Builder::Ploc { radius } if n >= 2 => {
                let height = self.ploc.build(
                    gpu,
                    enc,
                    timer.as_deref_mut(),
                    positions,
                    &values,
                    [&nodes[0], &nodes[1]],
                    n,
                    node_split,
                    radius.max(1),
                )?;
                if height > super::MAX_DEPTH {
                    // Greedy clustering has no depth bound (triangles of geometrically
                    // growing size make a chain); the LBVH's is 63 levels. Rebuild as one.
                    log::warn!(
                        "PLOC tree is {height} levels deep (traversal allows {}); using the linear BVH",
                        super::MAX_DEPTH
                    );
                    return self.build_timed(
                        gpu,
                        positions,
                        num_tris,
                        &BuildOptions {
                            builder: Builder::Lbvh,
                            ..*opts
                        },
                        None,
                    );
                }
            }
            _ => {
                gpu.make_room(&mut enc, items, cap);
                enc.clear_buffer(&arrivals, 0, None);
                self.hierarchy.1.dispatch(
                    &mut begin(&mut enc, "bvh: hierarchy"),
                    &b_hier,
                    groups,
                    max_dim,
                );
                gpu.make_room(&mut enc, items, cap);
                self.refit.1.dispatch(
                    &mut begin(&mut enc, "bvh: refit"),
                    &b_refit,
                    groups,
                    max_dim,
                );
                gpu.make_room(&mut enc, items, cap);
                self.pack.1.dispatch(
                    &mut begin(&mut enc, "bvh: pack nodes"),
                    &b_pack,
                    num_nodes.div_ceil(WG),
                    max_dim,
                );
                gpu.submit(enc);
            }
        }
        // In ranges of at most `gpu.caps.bvh_items` nodes, a submission each
        // (src/gpu/submit.rs): at 2.3M triangles one pass took 0.27 s on lavapipe.
        for (first, len) in crate::gpu::submit::ranges(num_nodes, gpu.caps.bvh_items) {
            let bg = b_quantize(first)?;
            let mut enc = gpu.encoder("bvh quantize");
            self.quantize.1.dispatch(
                &mut begin_pass(&mut enc, timer.as_deref_mut(), "bvh: quantize nodes"),
                &bg,
                len.div_ceil(WG),
                max_dim,
            );
            gpu.submit(enc);
        }
        Ok(bvh)
    }
}

/// Leaf indices carry LEAF_BIT, so a tree holds fewer than 2^31 triangles.
const LEAF_LIMIT: u32 = super::types::LEAF_BIT;
