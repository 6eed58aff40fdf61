//! Ray queries on the GPU: closest hit, any hit and hit-surface attributes over batches of
//! rays (wgsl/trace_closest.wgsl, wgsl/trace_any.wgsl, wgsl/hit_surface.wgsl), and ray
//! batches generated on the GPU for benchmarks and tests (wgsl/ray_gen.wgsl).
//!
//! Batches larger than one storage binding are split into ranges of the same buffers, and
//! each range's dispatch is folded into a 2-D grid, so no batch is truncated.

use crate::bvh::Bvh;
use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage};
use crate::gpu::timer::{GpuTimer, begin_pass};
use crate::gpu_scene::{GpuScene, MaterialFeatures};
use crate::{Error, Result};
use bytemuck::{Pod, Zeroable};
use std::num::NonZeroU64;
use std::sync::Arc;

/// Keep in sync with wgsl/shared/ray.wgsl `Ray`. Hits count for tmin < t < tmax.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Ray {
    pub origin: [f32; 3],
    pub tmin: f32,
    pub dir: [f32; 3],
    pub tmax: f32,
}
const _: () = assert!(std::mem::size_of::<Ray>() == 32);

/// Keep in sync with wgsl/shared/ray.wgsl `Hit`. `tri == MISS` for no hit.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Hit {
    pub t: f32,
    pub tri: u32,
    pub u: f32,
    pub v: f32,
}
const _: () = assert!(std::mem::size_of::<Hit>() == 16);

pub const MISS: u32 = u32::MAX;

/// Keep in sync with wgsl/shared/ray.wgsl `Surface`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Surface {
    pub normal: [f32; 3],
    pub material: u32,
}
const _: () = assert!(std::mem::size_of::<Surface>() == 16);

/// Keep in sync with wgsl/ray_gen.wgsl `RayGenParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
struct RayGenParams {
    count: u32,
    first: u32,
    seed: u32,
    num_tris: u32,
    width: u32,
    height: u32,
    jitter: u32,
    ortho: u32,
    strata: u32,
    strata_b: u32,
    tile: u32,
    tile_stride: u32,
    /// `camera_span_main`: consecutive samples a pixel one dispatch traces (1: one).
    span_samples: u32,
    pad: [u32; 3],
    eye: [f32; 4],
    forward: [f32; 4],
    right: [f32; 4],
    up: [f32; 4],
}
const _: () = assert!(std::mem::size_of::<RayGenParams>() == 128);

const TRACE_WG: u32 = 64;

/// Split `count` elements into ranges that fit one binding for every element size given,
/// each a multiple of 256 elements (so byte offsets meet any offset alignment) but the last.
pub fn chunks(gpu: &Gpu, count: u64, elem_sizes: &[u64]) -> Vec<(u64, u64)> {
    let largest = elem_sizes.iter().copied().max().unwrap_or(1).max(1);
    let align = 256u64.max(gpu.limits.min_storage_buffer_offset_alignment as u64);
    let per = ((gpu.max_binding_bytes() / largest) / align * align).max(align);
    let mut out = Vec::new();
    let mut start = 0;
    while start < count {
        let len = per.min(count - start);
        out.push((start, len));
        start += len;
    }
    out
}

/// Elements `first .. first + len` of `buf` (`elem` bytes each) as a binding.
pub fn range(buf: &wgpu::Buffer, first: u64, len: u64, elem: u64) -> wgpu::BindingResource<'_> {
    wgpu::BindingResource::Buffer(wgpu::BufferBinding {
        buffer: buf,
        offset: first * elem,
        size: NonZeroU64::new(len * elem),
    })
}

fn check_len(what: &str, buf: &wgpu::Buffer, count: u64, elem: u64) -> Result<()> {
    if buf.size() < count * elem {
        return Err(Error::Gpu(format!(
            "{what}: buffer of {} bytes is too small for {count} elements of {elem} bytes",
            buf.size()
        )));
    }
    Ok(())
}

/// A kernel of a stage that walks a BVH (wgsl/shared/bvh_walk.wgsl), in two variants: for
/// trees in one binding and split across two (its `BVH_SPLIT` constant). A stage that traces
/// rays through the scene (wgsl/shared/traverse.wgsl, [`Traversal::tracing`]) has two more,
/// with the alpha test of alphaMode MASK and BLEND and of transmission (its `ALPHA_TEST`
/// constant), and where it evaluates materials (the alpha test, or the stage itself:
/// [`Traversal::shading`]) one for each of the tree's [`MaterialFeatures`]
/// (wgsl/shared/material.wgsl's `TEXTURES` and `VERTEX_COLORS`). The common variant (one
/// binding, no alpha test, the features of `Gpu::compiling_for`) is compiled with the stage;
/// the others the first time a tree asks for one: compiling pipelines is most of what a run
/// does before its first stage on a CPU adapter (BENCHMARKS.md, "Start-up"), and most runs
/// never need them.
pub struct Traversal {
    file: &'static str,
    entry: &'static str,
    tracing: bool,
    /// The stage evaluates materials outside the alpha test (wgsl/nee.wgsl's emitters).
    shading: bool,
    /// Indexed by `split as usize + 2 * alpha_test as usize + 4 * features.index()`.
    kernels: [std::sync::OnceLock<(Arc<Stage>, Kernel)>; 4 * MaterialFeatures::COUNT],
}

fn variant(
    gpu: &Gpu,
    file: &'static str,
    entry: &'static str,
    consts: &[(&str, &str)],
) -> Result<(Arc<Stage>, Kernel)> {
    let s = Stage::variant(gpu, file, consts)?;
    let k = s.kernel(gpu, entry);
    Ok((s, k))
}

impl Traversal {
    /// A stage that walks a point tree (no alpha test).
    pub fn new(gpu: &Gpu, file: &'static str, entry: &'static str) -> Result<Traversal> {
        Traversal::with(gpu, file, entry, false, false)
    }

    /// A stage that traces rays through the scene tree (wgsl/shared/traverse.wgsl).
    pub fn tracing(gpu: &Gpu, file: &'static str, entry: &'static str) -> Result<Traversal> {
        Traversal::with(gpu, file, entry, true, false)
    }

    /// [`Traversal::tracing`] for a stage that also evaluates materials itself
    /// (wgsl/shared/material.wgsl), compiled for the tree's material features whether or not
    /// it tests alpha.
    pub fn shading(gpu: &Gpu, file: &'static str, entry: &'static str) -> Result<Traversal> {
        Traversal::with(gpu, file, entry, true, true)
    }

    fn with(
        gpu: &Gpu,
        file: &'static str,
        entry: &'static str,
        tracing: bool,
        shading: bool,
    ) -> Result<Traversal> {
        let t = Traversal {
            file,
            entry,
            tracing,
            shading,
            kernels: Default::default(),
        };
        let eager = gpu.eager_materials;
        let (features, cell) = t.cell(false, false, eager);
        crate::gpu::kernel::cached(cell, || t.compile(gpu, false, false, features))?;
        if gpu.every_variant {
            let alphas: &[bool] = if tracing { &[false, true] } else { &[false] };
            for &alpha in alphas {
                for split in [false, true] {
                    let (features, cell) = t.cell(split, alpha, eager);
                    crate::gpu::kernel::cached(cell, || t.compile(gpu, split, alpha, features))?;
                }
            }
        }
        Ok(t)
    }

    /// The features a variant is compiled for (those of `features` that its code reads:
    /// none where it evaluates no material; `alpha` is only ever set for a tracing stage),
    /// and its cell.
    #[allow(
        clippy::type_complexity,
        reason = "the cell of `kernels`, whose type is spelled there"
    )]
    fn cell(
        &self,
        split: bool,
        alpha: bool,
        features: MaterialFeatures,
    ) -> (MaterialFeatures, &std::sync::OnceLock<(Arc<Stage>, Kernel)>) {
        let features = if alpha || self.shading {
            features
        } else {
            MaterialFeatures::NONE
        };
        (
            features,
            &self.kernels[split as usize + 2 * alpha as usize + 4 * features.index()],
        )
    }

    fn compile(
        &self,
        gpu: &Gpu,
        split: bool,
        alpha: bool,
        features: MaterialFeatures,
    ) -> Result<(Arc<Stage>, Kernel)> {
        let split = ("BVH_SPLIT", crate::gpu::kernel::flag(split));
        let alpha = ("ALPHA_TEST", crate::gpu::kernel::flag(alpha));
        if self.tracing {
            let [textures, colors] = features.consts();
            variant(
                gpu,
                self.file,
                self.entry,
                &[split, alpha, textures, colors],
            )
        } else {
            variant(gpu, self.file, self.entry, &[split])
        }
    }

    /// The variant for `bvh`, with its stage (for binding), for the materials the tree has
    /// attached.
    pub fn for_tree(&self, gpu: &Gpu, bvh: &Bvh) -> Result<&(Arc<Stage>, Kernel)> {
        self.for_tree_with(gpu, bvh, bvh.material_features)
    }

    /// [`Traversal::for_tree`] for a stage bound to other materials than the tree's
    /// (`Bvh::trace_bindings_with`: next-event estimation binds the call's), with their
    /// features.
    pub fn for_tree_with(
        &self,
        gpu: &Gpu,
        bvh: &Bvh,
        features: MaterialFeatures,
    ) -> Result<&(Arc<Stage>, Kernel)> {
        let i = bvh.info;
        let split = i.node_split < i.num_nodes || i.tri_split < i.num_tris;
        let alpha = self.tracing && i.alpha_test != 0;
        let (features, cell) = self.cell(split, alpha, features);
        crate::gpu::kernel::cached(cell, || self.compile(gpu, split, alpha, features))
    }
}

/// How a closest-hit or any-hit batch is walked: one ray an invocation, or four neighbouring rays in
/// one walk of the tree (wgsl/shared/traverse4.wgsl). Four a walk finds the same triangles
/// but at ties (on lavapipe bit for bit; llvmpipe's GL path rounds the vectorised arithmetic
/// otherwise, so t, u and v may differ in their last bits). It is faster where neighbouring
/// rays walk the same nodes (a receiver's gather rays, neighbouring pixels), slower for
/// scattered rays over a large tree (BENCHMARKS.md, "Four rays a walk").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Walk {
    One,
    Four,
}

impl Walk {
    /// The walk for `bvh`: one ray an invocation where its tree tests alpha, since the
    /// four-ray walk then traces its rays one after another (a quarter of the invocations,
    /// no loads shared).
    pub fn for_tree(self, bvh: &Bvh) -> Walk {
        if bvh.info.alpha_test != 0 {
            Walk::One
        } else {
            self
        }
    }
}

/// The compiled ray-query kernels.
pub struct RayCaster {
    closest: Traversal,
    /// Four rays an invocation (wgsl/shared/traverse4.wgsl).
    closest4: Traversal,
    any: Traversal,
    /// Four rays an invocation, as the next-event estimation's shadow rays.
    any4: Traversal,
    surface: (Arc<Stage>, Kernel),
}

impl RayCaster {
    pub fn new(gpu: &Gpu) -> Result<RayCaster> {
        let surface = Stage::new(gpu, "hit_surface.wgsl")?;
        Ok(RayCaster {
            closest: Traversal::tracing(gpu, "trace_closest.wgsl", "closest_main")?,
            closest4: Traversal::tracing(gpu, "trace_closest.wgsl", "closest4_main")?,
            any: Traversal::tracing(gpu, "trace_any.wgsl", "any_main")?,
            any4: Traversal::tracing(gpu, "trace_any.wgsl", "any4_main")?,
            surface: (surface.clone(), surface.kernel(gpu, "surface_main")),
        })
    }

    #[allow(
        clippy::too_many_arguments,
        reason = "the query's buffers, named apart"
    )]
    fn encode_query(
        &self,
        (which, per_invocation): (&Traversal, u32),
        out_name: &str,
        out_elem: u64,
        gpu: &Gpu,
        enc: &mut wgpu::CommandEncoder,
        bvh: &Bvh,
        rays: &wgpu::Buffer,
        out: &wgpu::Buffer,
        (start, count): (u64, u64),
        timer: Option<&mut GpuTimer>,
    ) -> Result<()> {
        check_len("rays", rays, start + count, 32)?;
        check_len(out_name, out, start + count, out_elem)?;
        let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
        let (stage, kernel) = which.for_tree(gpu, bvh)?;
        let mut groups = Vec::new();
        for (first, len) in chunks(gpu, count, &[32, out_elem]) {
            let first = start + first;
            let bg = stage.bind(
                gpu,
                &[
                    &bvh.trace_bindings()[..],
                    &[
                        ("rays", range(rays, first, len, 32)),
                        (out_name, range(out, first, len, out_elem)),
                    ],
                ]
                .concat(),
            )?;
            groups.push((bg, (len as u32).div_ceil(TRACE_WG * per_invocation)));
        }
        let mut pass = begin_pass(enc, timer, stage.name);
        for (bg, g) in &groups {
            kernel.dispatch(&mut pass, bg, *g, max_dim);
        }
        Ok(())
    }

    /// Record closest-hit queries: `hits[i]` for `rays[i]`, i < count.
    pub fn encode_closest(
        &self,
        gpu: &Gpu,
        enc: &mut wgpu::CommandEncoder,
        bvh: &Bvh,
        rays: &wgpu::Buffer,
        hits: &wgpu::Buffer,
        count: u64,
    ) -> Result<()> {
        self.encode_closest_in(gpu, enc, bvh, (rays, hits), (0, count), Walk::One, None)
    }

    /// [`RayCaster::encode_closest`] for rays `first .. first + count` alone (`first` a
    /// multiple of 16, so the ranges' bindings stay aligned: a pass over part of a batch,
    /// for a submission of its own, src/gpu/submit.rs), walked as `walk` says, in one pass
    /// timed by `timer` where given (benchmarks).
    #[allow(
        clippy::too_many_arguments,
        reason = "encode_closest's buffers, the range, the walk and the timer, named apart"
    )]
    pub fn encode_closest_in(
        &self,
        gpu: &Gpu,
        enc: &mut wgpu::CommandEncoder,
        bvh: &Bvh,
        (rays, hits): (&wgpu::Buffer, &wgpu::Buffer),
        range: (u64, u64),
        walk: Walk,
        timer: Option<&mut GpuTimer>,
    ) -> Result<()> {
        let which = self.closest_kernel(walk, bvh);
        self.encode_query(which, "hits", 16, gpu, enc, bvh, rays, hits, range, timer)
    }

    /// The closest-hit traversal for `walk` over `bvh` ([`Walk::for_tree`]) and the rays
    /// each of its invocations takes.
    fn closest_kernel(&self, walk: Walk, bvh: &Bvh) -> (&Traversal, u32) {
        match walk.for_tree(bvh) {
            Walk::One => (&self.closest, 1),
            Walk::Four => (&self.closest4, 4),
        }
    }

    /// [`RayCaster::closest_kernel`] for any-hit queries.
    fn any_kernel(&self, walk: Walk, bvh: &Bvh) -> (&Traversal, u32) {
        match walk.for_tree(bvh) {
            Walk::One => (&self.any, 1),
            Walk::Four => (&self.any4, 4),
        }
    }

    /// [`RayCaster::encode_closest`] for the rays of piece `piece` of a pixel span
    /// (`tiles.span`, made by [`RayGen::encode_camera_span`]): one indirect dispatch of the
    /// piece's size, `rays` and `hits` bound as the piece's range
    /// ([`CameraTiles::pieces`]). Invocations of the piece's last workgroup past the span
    /// trace whatever rays the buffer holds there; nothing reads their hits.
    pub fn encode_closest_span(
        &self,
        gpu: &Gpu,
        enc: &mut wgpu::CommandEncoder,
        bvh: &Bvh,
        (rays, hits): (&wgpu::Buffer, &wgpu::Buffer),
        (tiles, piece): (&CameraTiles, usize),
    ) -> Result<()> {
        let (first, len) = tiles.pieces[piece];
        // Four neighbouring pixels' rays a walk (the second set of dispatch sizes), or one an
        // invocation where the tree tests alpha (the first).
        let (which, per_invocation) = self.closest_kernel(Walk::Four, bvh);
        let four = per_invocation == 4;
        let (stage, kernel) = which.for_tree(gpu, bvh)?;
        let bg = stage.bind(
            gpu,
            &[
                &bvh.trace_bindings()[..],
                &[
                    ("rays", range(rays, first as u64, len as u64, 32)),
                    ("hits", range(hits, first as u64, len as u64, 16)),
                ],
            ]
            .concat(),
        )?;
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("closest hits (span)"),
            timestamp_writes: None,
        });
        let at = 12
            * (if four {
                tiles.pieces.len() + piece
            } else {
                piece
            }) as u64;
        kernel.dispatch_indirect(&mut pass, &bg, &tiles.span_groups, at);
        Ok(())
    }

    /// Record any-hit queries: `occluded[i]` (u32 0 or 1) for `rays[i]`, walked as `walk`
    /// says.
    #[allow(
        clippy::too_many_arguments,
        reason = "the query's buffers, its count and the walk, named apart"
    )]
    pub fn encode_any(
        &self,
        gpu: &Gpu,
        enc: &mut wgpu::CommandEncoder,
        bvh: &Bvh,
        rays: &wgpu::Buffer,
        occluded: &wgpu::Buffer,
        count: u64,
        walk: Walk,
    ) -> Result<()> {
        self.encode_query(
            self.any_kernel(walk, bvh),
            "occluded",
            4,
            gpu,
            enc,
            bvh,
            rays,
            occluded,
            (0, count),
            None,
        )
    }

    /// Record the shading normal and material at each of `count` hits.
    pub fn encode_surface(
        &self,
        gpu: &Gpu,
        enc: &mut wgpu::CommandEncoder,
        scene: &GpuScene,
        hits: &wgpu::Buffer,
        surfaces: &wgpu::Buffer,
        count: u64,
    ) -> Result<()> {
        self.encode_surface_range(gpu, enc, scene, hits, surfaces, (0, count))
    }

    /// [`RayCaster::encode_surface`] for hits `first .. first + count` alone (`first` a
    /// multiple of 16).
    pub fn encode_surface_range(
        &self,
        gpu: &Gpu,
        enc: &mut wgpu::CommandEncoder,
        scene: &GpuScene,
        hits: &wgpu::Buffer,
        surfaces: &wgpu::Buffer,
        (start, count): (u64, u64),
    ) -> Result<()> {
        check_len("hits", hits, start + count, 16)?;
        check_len("surfaces", surfaces, start + count, 16)?;
        let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
        let mut groups = Vec::new();
        for (first, len) in chunks(gpu, count, &[16]) {
            let first = start + first;
            let bg = self.surface.0.bind(
                gpu,
                &[
                    ("hits", range(hits, first, len, 16)),
                    ("normals", scene.normals.as_entire_binding()),
                    ("material_ids", scene.material_ids.as_entire_binding()),
                    ("surfaces", range(surfaces, first, len, 16)),
                ],
            )?;
            groups.push((bg, (len as u32).div_ceil(TRACE_WG)));
        }
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("hit surface"),
            timestamp_writes: None,
        });
        for (bg, g) in &groups {
            self.surface.1.dispatch(&mut pass, bg, *g, max_dim);
        }
        Ok(())
    }

    /// Upload `rays`, run closest-hit queries and read the hits back (tests, tools).
    pub fn closest(&self, gpu: &Gpu, bvh: &Bvh, rays: &[Ray]) -> Result<Vec<Hit>> {
        self.closest_by(gpu, bvh, rays, Walk::One)
    }

    /// [`RayCaster::closest`] walked as `walk` says (tests).
    pub fn closest_by(&self, gpu: &Gpu, bvh: &Bvh, rays: &[Ray], walk: Walk) -> Result<Vec<Hit>> {
        let rb = gpu.storage_init("rays", rays)?;
        let hb = gpu.storage("hits", rays.len() as u64 * 16)?;
        let mut enc = gpu.encoder("closest hits");
        let n = rays.len() as u64;
        self.encode_closest_in(gpu, &mut enc, bvh, (&rb, &hb), (0, n), walk, None)?;
        gpu.submit(enc);
        gpu.read(&hb, rays.len())
    }

    /// Closest hits with their surface attributes (tests, tools).
    pub fn closest_with_surface(
        &self,
        gpu: &Gpu,
        bvh: &Bvh,
        scene: &GpuScene,
        rays: &[Ray],
    ) -> Result<(Vec<Hit>, Vec<Surface>)> {
        let n = rays.len() as u64;
        let rb = gpu.storage_init("rays", rays)?;
        let hb = gpu.storage("hits", n * 16)?;
        let sb = gpu.storage("surfaces", n * 16)?;
        let mut enc = gpu.encoder("closest hits and surfaces");
        self.encode_closest(gpu, &mut enc, bvh, &rb, &hb, n)?;
        self.encode_surface(gpu, &mut enc, scene, &hb, &sb, n)?;
        gpu.submit(enc);
        Ok((gpu.read(&hb, rays.len())?, gpu.read(&sb, rays.len())?))
    }

    /// Upload `rays`, run any-hit queries and read the flags back (tests, tools).
    pub fn any(&self, gpu: &Gpu, bvh: &Bvh, rays: &[Ray]) -> Result<Vec<bool>> {
        self.any_by(gpu, bvh, rays, Walk::One)
    }

    /// [`RayCaster::any`] walked as `walk` says (tests).
    pub fn any_by(&self, gpu: &Gpu, bvh: &Bvh, rays: &[Ray], walk: Walk) -> Result<Vec<bool>> {
        let rb = gpu.storage_init("rays", rays)?;
        let ob = gpu.storage("occluded", rays.len() as u64 * 4)?;
        let mut enc = gpu.encoder("any hits");
        self.encode_any(gpu, &mut enc, bvh, &rb, &ob, rays.len() as u64, walk)?;
        gpu.submit(enc);
        Ok(gpu
            .read::<u32>(&ob, rays.len())?
            .into_iter()
            .map(|o| o != 0)
            .collect())
    }
}

/// The grid of a pixel's `spp` camera samples (wgsl/ray_gen.wgsl): a x b = spp with a the
/// largest divisor of spp at most sqrt(spp) (a prime spp gives 1 x spp, a Latin hypercube).
/// Sample k lies in cell (k % a, k / a) of the grid (wgsl/shared/rng.wgsl `cmj`).
pub fn sample_grid(spp: u32) -> (u32, u32) {
    let n = spp.max(1);
    let a = (1..=(n as f64).sqrt().floor() as u32)
        .rev()
        .find(|a| n.is_multiple_of(*a))
        .unwrap_or(1);
    (a, n / a)
}

/// A pinhole camera for generated primary rays.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    pub eye: glam::Vec3,
    pub forward: glam::Vec3,
    pub up: glam::Vec3,
    /// Vertical field of view, radians.
    pub yfov: f32,
    /// Orthographic half extents (xmag, ymag) instead of a perspective.
    pub ortho: Option<(f32, f32)>,
}

impl Pinhole {
    /// The camera of a glTF camera node (perspective or orthographic).
    pub fn from_camera(cam: &crate::scene::Camera) -> Pinhole {
        let m = cam.world_from_camera;
        let (yfov, ortho) = match cam.projection {
            crate::scene::Projection::Perspective { yfov, .. } => (yfov, None),
            crate::scene::Projection::Orthographic { xmag, ymag, .. } => (0.0, Some((xmag, ymag))),
        };
        Pinhole {
            eye: m.w_axis.truncate(),
            forward: -m.z_axis.truncate().normalize(),
            up: m.y_axis.truncate().normalize(),
            yfov,
            ortho,
        }
    }

    /// A camera that sees the whole box `lo..hi` from the front (+Z), slightly above.
    pub fn framing(lo: glam::Vec3, hi: glam::Vec3, yfov: f32) -> Pinhole {
        let c = (lo + hi) * 0.5;
        let r = ((hi - lo).length() * 0.5).max(1e-3);
        let back = glam::Vec3::new(0.0, 0.35, 1.0).normalize();
        let dist = r / (yfov * 0.5).sin();
        Pinhole {
            eye: c + back * dist,
            forward: -back,
            up: glam::Vec3::Y,
            yfov,
            ortho: None,
        }
    }
}

impl Pinhole {
    /// The image plane of a `width` x `height` image as wgsl/ray_gen.wgsl spans it: the unit
    /// forward axis, and the right and up axes scaled to the plane's half extents (at
    /// distance 1 for a perspective camera, tan(yfov / 2) times the aspect; for an
    /// orthographic one the glTF ymag, the aspect kept from it). Pixel (x, y) of the image
    /// is at plane coordinates (2 (x + 0.5) / width - 1, 1 - 2 (y + 0.5) / height).
    pub fn image_plane(&self, width: u32, height: u32) -> (glam::Vec3, glam::Vec3, glam::Vec3) {
        let f = self.forward.normalize();
        let right = f.cross(self.up).normalize();
        let up = right.cross(f);
        let th = (self.yfov * 0.5).tan();
        let aspect = width as f32 / height.max(1) as f32;
        let (sx, sy) = match self.ortho {
            Some((_, ymag)) => (ymag * aspect, ymag),
            None => (th * aspect, th),
        };
        (f, right * sx, up * sy)
    }

    /// The camera as the GPU passes take it (wgsl/ray_gen.wgsl `RayGenParams`,
    /// wgsl/emitter_tiles.wgsl `TileParams`): the eye, then [`Pinhole::image_plane`]'s axes.
    pub fn gpu_axes(&self, width: u32, height: u32) -> [[f32; 4]; 4] {
        let (f, right, up) = self.image_plane(width, height);
        [self.eye, f, right, up].map(|v| v.extend(0.0).to_array())
    }

    /// The pixel of a `width` x `height` image that the world point `p` projects to: None
    /// behind the camera (or its plane, orthographic) and outside the image.
    pub fn project(&self, width: u32, height: u32, p: glam::Vec3) -> Option<(u32, u32)> {
        let (f, r, u) = self.image_plane(width, height);
        let v = p - self.eye;
        let z = v.dot(f);
        if z <= 1e-6 {
            return None;
        }
        let depth = if self.ortho.is_some() { 1.0 } else { z };
        let x = v.dot(r) / (depth * r.length_squared());
        let y = v.dot(u) / (depth * u.length_squared());
        let px = ((x + 1.0) * 0.5 * width as f32).floor();
        let py = ((1.0 - y) * 0.5 * height as f32).floor();
        (px >= 0.0 && py >= 0.0 && px < width as f32 && py < height as f32)
            .then_some((px as u32, py as u32))
    }

    /// The primary ray that reaches the world point `p` (None behind the camera), with the
    /// distance along it to `p`: from the eye (perspective) or from the image plane through
    /// the eye (orthographic).
    pub fn ray_to(&self, p: glam::Vec3) -> Option<(Ray, f32)> {
        let f = self.forward.normalize();
        let v = p - self.eye;
        let z = v.dot(f);
        if z <= 1e-6 {
            return None;
        }
        let (origin, dir, dist) = match self.ortho {
            Some(_) => (p - f * z, f, z),
            None => (self.eye, v / v.length(), v.length()),
        };
        Some((
            Ray {
                origin: origin.to_array(),
                tmin: 0.0,
                dir: dir.to_array(),
                tmax: dist * (1.0 + 1e-4) + 1e-3,
            },
            dist,
        ))
    }
}

/// Per screen tile of a view, how many emissive triangles' screen rectangles cover it
/// (src/solve/emitter_tiles.rs): camera rays of pixels in a tile with none are generated with
/// no query ([`RayGen::encode_camera_sample`]), for samples that take only emitted radiance.
pub struct CameraTiles {
    /// i32 per tile, row-major with `stride` entries a row.
    pub buffer: wgpu::Buffer,
    /// Pixels per tile side.
    pub tile: u32,
    pub stride: u32,
    /// Tiles across and down the image.
    pub tiles_x: u32,
    pub tiles_y: u32,
    /// The covered tiles' span (keep in sync with wgsl/shared/tile_span.wgsl): 2 u32, the
    /// tiles listed and the span's length (their pixels, whole tiles), then the list
    /// (ty x tiles_x + tx each, in the order of the GPU's atomics).
    pub span: wgpu::Buffer,
    /// Per piece of the span, the indirect dispatch size of 64-invocation workgroups over it
    /// (2-D folded; 12 bytes a piece, 0 workgroups for a piece past the span's end), one a
    /// pixel; then, after every piece's, the same for four pixels an invocation.
    pub span_groups: wgpu::Buffer,
    /// The span's pieces, as `(first, len)` indices of the span: the pixel ranges of
    /// `src/gpu/submit.rs` over every tile's pixels
    /// (`SubmissionCaps::pixel_ranges(emitter_tiles::span_capacity(width, height))`). Piece
    /// k's rays and hits are that range of the span's buffers.
    pub pieces: Vec<(u32, u32)>,
}

/// Which of the emitters' span's camera rays [`RayGen::encode_camera_span`] makes.
#[derive(Clone, Copy)]
pub enum SpanRays<'a> {
    /// Piece k of the span ([`CameraTiles::pieces`]), one sample.
    Piece(&'a CameraTiles, usize),
    /// `per` consecutive samples (from the call's sample k) of every pixel of the span,
    /// whose length `span` the host has read back ([`CameraTiles::span_pixels`]): ray
    /// j per + s is sample k + s of span index j, into `rays` from its start, in one
    /// dispatch of span x per rays.
    Samples {
        tiles: &'a CameraTiles,
        span: u32,
        per: u32,
    },
}

impl CameraTiles {
    /// The span's length in pixels (its header's second word), read back: what the render
    /// sizes its submissions of emission-only samples by (src/solve/render.rs).
    pub fn span_pixels(&self, gpu: &Gpu) -> Result<u32> {
        Ok(gpu.read::<u32>(&self.span, 2)?[1])
    }
}

/// Generates ray batches on the GPU (wgsl/ray_gen.wgsl).
pub struct RayGen {
    stage: Arc<Stage>,
    incoherent: Kernel,
    camera: Kernel,
    camera_span: Kernel,
    /// Bound as `emitter_tiles` and `emitter_span` where a batch has none (never read then).
    no_tiles: wgpu::Buffer,
}

impl RayGen {
    pub fn new(gpu: &Gpu) -> Result<RayGen> {
        let stage = Stage::new(gpu, "ray_gen.wgsl")?;
        Ok(RayGen {
            incoherent: stage.kernel(gpu, "incoherent_main"),
            camera: stage.kernel(gpu, "camera_main"),
            camera_span: stage.kernel(gpu, "camera_span_main"),
            stage,
            no_tiles: gpu.storage("no emitter tiles", 16)?,
        })
    }

    fn encode(
        &self,
        gpu: &Gpu,
        enc: &mut wgpu::CommandEncoder,
        kernel: &Kernel,
        params: RayGenParams,
        // What the batch reads (the scene's positions, the camera's tiles) and writes.
        (positions, tiles, rays): (&wgpu::Buffer, Option<&CameraTiles>, &wgpu::Buffer),
    ) -> Result<()> {
        check_len("rays", rays, params.count as u64, 32)?;
        let (tiles, span) =
            tiles.map_or((&self.no_tiles, &self.no_tiles), |t| (&t.buffer, &t.span));
        let mut groups = Vec::new();
        for (first, len) in chunks(gpu, params.count as u64, &[32]) {
            let p = RayGenParams {
                count: len as u32,
                first: first as u32,
                ..params
            };
            let pb = gpu.uniform("ray gen params", &p);
            let bg = self.stage.bind(
                gpu,
                &[
                    ("params", pb.as_entire_binding()),
                    ("positions", positions.as_entire_binding()),
                    ("rays", range(rays, first, len, 32)),
                    ("emitter_tiles", tiles.as_entire_binding()),
                    ("emitter_span", span.as_entire_binding()),
                ],
            )?;
            groups.push((bg, (len as u32).div_ceil(64)));
        }
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("ray gen"),
            timestamp_writes: None,
        });
        for (bg, g) in &groups {
            kernel.dispatch(
                &mut pass,
                bg,
                *g,
                gpu.limits.max_compute_workgroups_per_dimension,
            );
        }
        Ok(())
    }

    /// `count` rays from uniformly chosen triangles, at uniform points, cosine-weighted
    /// around the geometric normal (the transfer-matrix workload).
    pub fn encode_incoherent(
        &self,
        gpu: &Gpu,
        enc: &mut wgpu::CommandEncoder,
        scene: &GpuScene,
        rays: &wgpu::Buffer,
        count: u32,
        seed: u32,
    ) -> Result<()> {
        let params = RayGenParams {
            count,
            first: 0,
            seed,
            num_tris: scene.num_tris,
            width: 0,
            height: 0,
            jitter: 0,
            ortho: 0,
            strata: 1,
            strata_b: 1,
            tile: 0,
            tile_stride: 0,
            span_samples: 1,
            pad: [0; 3],
            eye: [0.0; 4],
            forward: [0.0; 4],
            right: [0.0; 4],
            up: [0.0; 4],
        };
        self.encode(
            gpu,
            enc,
            &self.incoherent,
            params,
            (&scene.positions, None, rays),
        )
    }

    /// One primary ray per pixel centre of a `width` x `height` image, row-major from the top.
    #[allow(
        clippy::too_many_arguments,
        reason = "image size and camera are separate inputs"
    )]
    pub fn encode_camera(
        &self,
        gpu: &Gpu,
        enc: &mut wgpu::CommandEncoder,
        scene: &GpuScene,
        rays: &wgpu::Buffer,
        width: u32,
        height: u32,
        cam: &Pinhole,
    ) -> Result<()> {
        self.encode_camera_sample(gpu, enc, scene, rays, width, height, cam, None, None)
    }

    /// Primary rays jittered within each pixel for sample `k` of `seed` (`sample` =
    /// Some((seed, k))), or through pixel centres (None). With `tiles`, a pixel whose tile
    /// no emitter's screen rectangle covers gets a ray with no query (tmax -1), whose closest
    /// hit is a miss: for a sample that takes only the emitted radiance at its hit (the same
    /// image, as no such ray could hit an emitter).
    #[allow(
        clippy::too_many_arguments,
        reason = "image size and camera are separate inputs"
    )]
    pub fn encode_camera_sample(
        &self,
        gpu: &Gpu,
        enc: &mut wgpu::CommandEncoder,
        scene: &GpuScene,
        rays: &wgpu::Buffer,
        width: u32,
        height: u32,
        cam: &Pinhole,
        sample: Option<(u32, u32, u32)>,
        tiles: Option<&CameraTiles>,
    ) -> Result<()> {
        let params = camera_params(scene, width, height, cam, sample, tiles)?;
        self.encode(
            gpu,
            enc,
            &self.camera,
            params,
            (&scene.positions, tiles, rays),
        )
    }

    /// [`RayGen::encode_camera_sample`] with `tiles` for the pixels of the covered tiles'
    /// span alone (`CameraTiles::span`): one piece of it ([`SpanRays::Piece`]), ray j of the
    /// piece's range of `rays` span index first + j's pixel, in one indirect dispatch of the
    /// piece's size; or a run of samples of the whole span ([`SpanRays::Samples`]). A ray past
    /// the image's edge has no query.
    #[allow(
        clippy::too_many_arguments,
        reason = "image size and camera are separate inputs"
    )]
    pub fn encode_camera_span(
        &self,
        gpu: &Gpu,
        enc: &mut wgpu::CommandEncoder,
        scene: &GpuScene,
        rays: &wgpu::Buffer,
        (width, height): (u32, u32),
        cam: &Pinhole,
        sample: Option<(u32, u32, u32)>,
        which: SpanRays<'_>,
    ) -> Result<()> {
        let tiles = match which {
            SpanRays::Piece(t, _) | SpanRays::Samples { tiles: t, .. } => t,
        };
        let mut params = camera_params(scene, width, height, cam, sample, Some(tiles))?;
        let (first, count, per) = match which {
            SpanRays::Piece(t, piece) => {
                check_len("rays", rays, params.count as u64, 32)?;
                let (first, len) = t.pieces[piece];
                (first, len, 1)
            }
            SpanRays::Samples { span, per, .. } => {
                let count = span.checked_mul(per).ok_or_else(|| {
                    Error::Limits(format!("{span} x {per} camera rays: more than 2^32"))
                })?;
                check_len("rays", rays, count as u64, 32)?;
                (0, count, per)
            }
        };
        (params.first, params.count, params.span_samples) = (first, count, per);
        let pb = gpu.uniform("ray gen params", &params);
        let bg = self.stage.bind(
            gpu,
            &[
                ("params", pb.as_entire_binding()),
                ("positions", scene.positions.as_entire_binding()),
                ("rays", range(rays, first as u64, count as u64, 32)),
                ("emitter_tiles", tiles.buffer.as_entire_binding()),
                ("emitter_span", tiles.span.as_entire_binding()),
            ],
        )?;
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("ray gen (span)"),
            timestamp_writes: None,
        });
        match which {
            SpanRays::Piece(t, piece) => self.camera_span.dispatch_indirect(
                &mut pass,
                &bg,
                &t.span_groups,
                12 * piece as u64,
            ),
            SpanRays::Samples { .. } => self.camera_span.dispatch(
                &mut pass,
                &bg,
                count.div_ceil(64),
                gpu.limits.max_compute_workgroups_per_dimension,
            ),
        }
        Ok(())
    }
}

/// The parameters of a batch of camera rays (wgsl/ray_gen.wgsl `camera_main`).
fn camera_params(
    scene: &GpuScene,
    width: u32,
    height: u32,
    cam: &Pinhole,
    sample: Option<(u32, u32, u32)>,
    tiles: Option<&CameraTiles>,
) -> Result<RayGenParams> {
    let [eye, forward, right, up] = cam.gpu_axes(width, height);
    let (seed, jitter, samples) = sample.map_or((0, 0, 1), |(seed, k, n)| (seed, k + 1, n));
    // Correlated multi-jittered over the a x b grid of the pixel (`sample_grid`).
    let (strata, strata_b) = sample_grid(samples);
    let count = width
        .checked_mul(height)
        .ok_or_else(|| Error::Limits(format!("{width} x {height} camera rays: more than 2^32")))?;
    Ok(RayGenParams {
        count,
        first: 0,
        seed,
        num_tris: scene.num_tris,
        width,
        height,
        jitter,
        ortho: cam.ortho.is_some() as u32,
        strata,
        strata_b,
        tile: tiles.map_or(0, |t| t.tile),
        tile_stride: tiles.map_or(0, |t| t.stride),
        span_samples: 1,
        pad: [0; 3],
        eye,
        forward,
        right,
        up,
    })
}
