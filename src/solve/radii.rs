//! Nominal radii (method.md M3): the distance from each site to its m-th nearest other
//! site, in site distance (alpha) and Euclidean distance (alpha-dot), by a k-nearest search
//! over a BVH of the sites built with the scene's builder (wgsl/site_points.wgsl, then
//! `BvhBuilder`, then wgsl/radii.wgsl).

use super::centroids::Sites;
use crate::bvh::{BuildOptions, Bvh, BvhBuilder};
use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage};
use crate::trace::Traversal;
use crate::{Error, Result};
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// The largest `--neighbors` (keep in sync with wgsl/radii.wgsl MAX_NEIGHBORS).
pub const MAX_NEIGHBORS: u32 = 32;

/// Which other sites count among a site's m nearest for alpha-dot, phi_L's Euclidean radius
/// (`--radius-neighbors`). alpha, the site-distance radius of phi_S and phi_G, only ever
/// counts sites whose normals are within 90 degrees: the others are infinitely far in the
/// site distance (method.md M2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NeighborSet {
    /// The same sites as alpha: those facing within 90 degrees. A site's support then holds
    /// m neighbours that phi_L can weigh, where it meets a perpendicular face (a box's
    /// edges and corners) or the other side of a double-sided surface. This removes most
    /// coverage gaps (BENCHMARKS.md, "Coverage at edges").
    Facing,
    /// Every other site, whatever its normal: method.md M3's wording for alpha-dot, the
    /// paper's; what transfer files from before the option were made with.
    #[default]
    All,
}

impl NeighborSet {
    /// The render's default: facing (measured in BENCHMARKS.md, "Coverage at edges").
    pub const DEFAULT: NeighborSet = NeighborSet::Facing;
}

/// Keep in sync with wgsl/radii.wgsl `RadiiParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct RadiiParams {
    count: u32,
    neighbors: u32,
    /// 1: alpha-dot counts only facing sites ([`NeighborSet::Facing`]).
    facing: u32,
    /// The first site of this dispatch (a range of at most `gpu.caps.sites`).
    first: u32,
}

/// Radii on the GPU: (alpha, alpha-dot) per site as `[f32; 2]`; f32::MAX where fewer than
/// m other sites are at a finite site distance.
pub struct Radii {
    pub buffer: wgpu::Buffer,
    /// The BVH over the sites (leaf ids are site indices).
    pub site_tree: Bvh,
    /// One u32: the searches lavapipe's loop limit cut short (wgsl/radii.wgsl); see
    /// [`Radii::cut_searches`].
    cut: wgpu::Buffer,
    /// The radii before phi_L's occlusion bound shrank them (src/solve/occlusion.rs), where
    /// it ran: the gap fill grows a radius up to MAX_GROWTH times this value, so that it
    /// may cover a probe the bound uncovered. None: the radii themselves are the caps.
    pub caps: Option<wgpu::Buffer>,
}

impl Radii {
    /// How many sites' searches lavapipe's loop limit (65,535 loop iterations per
    /// invocation, llvmpipe's LP_MAX_TGSI_LOOP_ITERATIONS) ended before they were done:
    /// their radii are too large. Read back only on CPU adapters, where the limit exists
    /// (0 elsewhere, without a wait).
    pub fn cut_searches(&self, gpu: &Gpu) -> Result<u32> {
        if gpu.info.device_type != wgpu::DeviceType::Cpu {
            return Ok(0);
        }
        Ok(gpu.read::<u32>(&self.cut, 1)?[0])
    }
}

/// Sites as degenerate triangles (9 floats each) for the BVH builder
/// (wgsl/site_points.wgsl).
pub struct SitePoints {
    stage: Arc<Stage>,
    kernel: Kernel,
}

impl SitePoints {
    pub fn new(gpu: &Gpu) -> Result<SitePoints> {
        let stage = Stage::new(gpu, "site_points.wgsl")?;
        Ok(SitePoints {
            kernel: stage.kernel(gpu, "points_main"),
            stage,
        })
    }

    /// Record and submit: `points` gets 9 floats per site of `sites`.
    pub fn write(&self, gpu: &Gpu, sites: &Sites, points: &wgpu::Buffer) -> Result<()> {
        let bg = self.stage.bind(
            gpu,
            &[
                ("sites", sites.buffer.as_entire_binding()),
                ("points", points.as_entire_binding()),
            ],
        )?;
        let mut enc = gpu.encoder("site points");
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
            self.kernel
                .dispatch(&mut pass, &bg, sites.count.div_ceil(256), max_dim);
        }
        gpu.submit(enc);
        Ok(())
    }
}

pub struct RadiusFinder {
    points: SitePoints,
    radii: Traversal,
    order: (Arc<Stage>, Kernel),
}

impl RadiusFinder {
    pub fn new(gpu: &Gpu) -> Result<RadiusFinder> {
        let order = Stage::new(gpu, "order_sites.wgsl")?;
        Ok(RadiusFinder {
            points: SitePoints::new(gpu)?,
            radii: Traversal::new(gpu, "radii.wgsl", "radii_main")?,
            order: (order.clone(), order.kernel(gpu, "order_main")),
        })
    }

    /// The radii of every site with `neighbors` = m (1..=MAX_NEIGHBORS, and fewer than the
    /// number of sites), the sites kept in their order (a saved transfer's R refers to it).
    pub fn compute(
        &self,
        gpu: &Gpu,
        builder: &BvhBuilder,
        sites: &Sites,
        (neighbors, set): (u32, NeighborSet),
    ) -> Result<Radii> {
        check_neighbors(sites, neighbors)?;
        let site_tree = self.site_tree(gpu, builder, sites)?;
        self.radii_over(gpu, site_tree, sites, (neighbors, set))
    }

    /// [`compute`](Self::compute) for new sites, which are first put in the leaf order of
    /// the tree over them (Morton order, wgsl/order_sites.wgsl): elements that are
    /// neighbours on the surface are then neighbours in every per-element dispatch, whose
    /// walks and memory reads stay coherent (the wgsl file says what that buys).
    pub fn compute_ordered(
        &self,
        gpu: &Gpu,
        builder: &BvhBuilder,
        sites: &mut Sites,
        (neighbors, set): (u32, NeighborSet),
    ) -> Result<Radii> {
        check_neighbors(sites, neighbors)?;
        let site_tree = self.site_tree(gpu, builder, sites)?;
        let ordered = gpu.storage("sites (ordered)", sites.buffer.size())?;
        let mut resources = site_tree.leaf_bindings().to_vec();
        resources.push(("sites_in", sites.buffer.as_entire_binding()));
        resources.push(("sites_out", ordered.as_entire_binding()));
        let bg = self.order.0.bind(gpu, &resources)?;
        let mut enc = gpu.encoder("order sites");
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
            self.order
                .1
                .dispatch(&mut pass, &bg, sites.count.div_ceil(256), max_dim);
        }
        gpu.submit(enc);
        sites.buffer = ordered;
        self.radii_over(gpu, site_tree, sites, (neighbors, set))
    }

    /// The BVH over the sites as points (leaf ids: site indices).
    fn site_tree(&self, gpu: &Gpu, builder: &BvhBuilder, sites: &Sites) -> Result<Bvh> {
        let points = gpu.storage("site points", sites.count as u64 * 36)?;
        self.points.write(gpu, sites, &points)?;
        builder.build(gpu, &points, sites.count, &BuildOptions::default_preset())
    }

    /// wgsl/radii.wgsl over `site_tree`, whose leaves name the slots of `sites`.
    fn radii_over(
        &self,
        gpu: &Gpu,
        site_tree: Bvh,
        sites: &Sites,
        (neighbors, set): (u32, NeighborSet),
    ) -> Result<Radii> {
        let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
        let n = sites.count;
        let radii = gpu.storage("radii", n as u64 * 8)?;
        let cut = gpu.storage_init("radii cut searches", &[0u32])?;
        let (stage, kernel) = self.radii.for_tree(gpu, &site_tree)?;
        // One submission per range of `gpu.caps.sites` sites (src/gpu/submit.rs): each
        // site's search is its own, so the ranges change nothing but the submissions.
        for (first, here) in crate::gpu::submit::ranges(n, gpu.caps.sites as u64) {
            let params = gpu.uniform(
                "radii params",
                &RadiiParams {
                    count: n,
                    neighbors,
                    facing: (set == NeighborSet::Facing) as u32,
                    first,
                },
            );
            let [a, b, c, d, e] = site_tree.bindings();
            let bg = stage.bind(
                gpu,
                &[
                    a,
                    b,
                    c,
                    d,
                    e,
                    ("params", params.as_entire_binding()),
                    ("sites", sites.buffer.as_entire_binding()),
                    ("radii", radii.as_entire_binding()),
                    ("cut", cut.as_entire_binding()),
                ],
            )?;
            let mut enc = gpu.encoder("radii");
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                kernel.dispatch(&mut pass, &bg, here.div_ceil(64), max_dim);
            }
            gpu.submit(enc);
        }
        Ok(Radii {
            buffer: radii,
            site_tree,
            cut,
            caps: None,
        })
    }
}

/// `--neighbors` must be 1..=MAX_NEIGHBORS and below the number of sites.
fn check_neighbors(sites: &Sites, neighbors: u32) -> Result<()> {
    if neighbors == 0 || neighbors > MAX_NEIGHBORS {
        return Err(Error::Limits(format!(
            "--neighbors {neighbors}: must be 1 to {MAX_NEIGHBORS}"
        )));
    }
    if neighbors >= sites.count {
        return Err(Error::Limits(format!(
            "--neighbors {neighbors}: must be less than the number of centroids ({})",
            sites.count
        )));
    }
    Ok(())
}
