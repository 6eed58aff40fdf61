//! Where on the screen a camera ray can see an emitter (wgsl/emitter_tiles.wgsl): per tile of
//! the image, how many emissive triangles' screen rectangles cover it. The render's samples
//! that take only the emitted radiance at their hit (src/solve/render.rs, pixel mode without
//! punctual lights, outside the shaded subset) add 0 at any pixel whose rays cannot reach an
//! emitter, so their camera rays there are generated with no query (src/trace.rs
//! `RayGen::encode_camera_sample`), and past the first sample the sample's passes run over
//! the covered tiles' pixels alone (`RayGen::encode_camera_span`, indirect dispatches, one
//! submission per piece of the span: `CameraTiles::pieces`): the same image, bit for bit,
//! with closest hits traced only near the emitters (the Cornell box's light at 256 x 256:
//! 18 of its 1,024 tiles).
//!
//! | pass | reads | writes |
//! |---|---|---|
//! | `mark_main` (per triangle) | positions, materials, the camera | tiles (a 2-D difference array of the emissive triangles' tile rectangles) |
//! | `scan_rows_main` (per tile row) | tiles | tiles (prefix sums along rows) |
//! | `scan_cols_main` (per tile column) | tiles | tiles (the count of rectangles per tile) |
//! | `list_main` (per tile) | tiles | span (the covered tiles' list and count) |
//! | `span_main` (per piece of the span) | span | span (its length, the listed tiles' pixels), span groups (per piece, the indirect dispatch size over the span's indices in it) |
//!
//! [`tiles_reference`] is the CPU twin the tests compare with.

use crate::Result;
use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage};
use crate::gpu_scene::{GpuMaterials, GpuScene};
use crate::trace::{CameraTiles, Pinhole};
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// Keep in sync with wgsl/emitter_tiles.wgsl `TileParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct TileParams {
    num_tris: u32,
    width: u32,
    height: u32,
    tile: u32,
    tiles_x: u32,
    tiles_y: u32,
    ortho: u32,
    max_groups_per_dim: u32,
    /// The span's pieces ([`CameraTiles::pieces`]): `pieces` of `piece` pixels.
    piece: u32,
    pieces: u32,
    pad: [u32; 2],
    eye: [f32; 4],
    forward: [f32; 4],
    right: [f32; 4],
    up: [f32; 4],
}
const _: () = assert!(std::mem::size_of::<TileParams>() == 112);

/// The most tiles along either side: each scan invocation loops over one row or column, and
/// llvmpipe ends an invocation's loops silently after 65,535 iterations.
const MAX_TILES_PER_SIDE: u32 = 4096;
/// The most tiles in all (256 KiB of counts).
const MAX_TILES: u64 = 1 << 16;

/// The most bytes a view's tiles take: (tiles across + 1) x (tiles down + 1) i32.
pub const MAX_BYTES: u64 = (MAX_TILES + 2 * MAX_TILES_PER_SIDE as u64 + 1) * 4;

/// The tile side for a `width` x `height` image: 8 pixels, doubled until the grid fits
/// [`MAX_TILES`] and [`MAX_TILES_PER_SIDE`].
pub const fn tile_side(width: u32, height: u32) -> u32 {
    let mut tile = 8u32;
    loop {
        let tx = width.div_ceil(tile);
        let ty = height.div_ceil(tile);
        if (tx as u64) * (ty as u64) <= MAX_TILES
            && tx <= MAX_TILES_PER_SIDE
            && ty <= MAX_TILES_PER_SIDE
        {
            return tile;
        }
        tile *= 2;
    }
}

/// The length of the span of every tile of a `width` x `height` image: the most indices the
/// covered tiles' span can hold (whole tiles, so at the image's right and bottom edges more
/// than its pixels), and the rays and hits a render keeps for it.
pub const fn span_capacity(width: u32, height: u32) -> u64 {
    let tile = tile_side(width, height);
    width.div_ceil(tile) as u64 * height.div_ceil(tile) as u64 * (tile as u64 * tile as u64)
}

pub struct EmitterTiles {
    mark: Kernel,
    scan_rows: Kernel,
    scan_cols: Kernel,
    list: Kernel,
    span: Kernel,
    stage: Arc<Stage>,
}

impl EmitterTiles {
    pub fn new(gpu: &Gpu) -> Result<EmitterTiles> {
        // Once per triangle: every material path compiled in (MaterialFeatures::ALL), no
        // variant per scene.
        let stage = Stage::for_materials(
            gpu,
            "emitter_tiles.wgsl",
            crate::gpu_scene::MaterialFeatures::ALL,
        )?;
        Ok(EmitterTiles {
            mark: stage.kernel(gpu, "mark_main"),
            scan_rows: stage.kernel(gpu, "scan_rows_main"),
            scan_cols: stage.kernel(gpu, "scan_cols_main"),
            list: stage.kernel(gpu, "list_main"),
            span: stage.kernel(gpu, "span_main"),
            stage,
        })
    }

    /// Record and submit the tiles of a `width` x `height` view through `cam`.
    pub fn tiles(
        &self,
        gpu: &Gpu,
        scene: &GpuScene,
        mats: &GpuMaterials,
        cam: &Pinhole,
        (width, height): (u32, u32),
    ) -> Result<CameraTiles> {
        let (width, height) = (width.max(1), height.max(1));
        let tile = tile_side(width, height);
        let (tiles_x, tiles_y) = (width.div_ceil(tile), height.div_ceil(tile));
        let stride = tiles_x + 1;
        // Zero-filled at creation (wgpu clears new buffers): the difference array's start.
        let buffer = gpu.storage("emitter tiles", stride as u64 * (tiles_y as u64 + 1) * 4)?;
        // Zero-filled too: the header (wgsl/shared/tile_span.wgsl), then room for every tile.
        let span = gpu.storage(
            "emitter tile span",
            (2 + tiles_x as u64 * tiles_y as u64) * 4,
        )?;
        // The span in the render's pixel ranges (src/solve/render.rs `pieces`) over the most
        // it can hold: piece k is indices k step .. of the span, so no submission over it
        // grows past the cap.
        let capacity = span_capacity(width, height) as u32;
        let pieces: Vec<(u32, u32)> = gpu.caps.pixel_ranges(capacity).collect();
        let piece = pieces.first().map_or(0, |&(_, len)| len);
        let span_groups = gpu.indirect_init(
            "emitter tile span groups",
            &[0u32, 1, 1].repeat(2 * pieces.len()),
        );
        let [eye, forward, right, up] = cam.gpu_axes(width, height);
        let params = gpu.uniform(
            "emitter tile params",
            &TileParams {
                num_tris: scene.num_tris,
                width,
                height,
                tile,
                tiles_x,
                tiles_y,
                ortho: cam.ortho.is_some() as u32,
                max_groups_per_dim: gpu.limits.max_compute_workgroups_per_dimension,
                piece,
                pieces: pieces.len() as u32,
                pad: [0; 2],
                eye,
                forward,
                right,
                up,
            },
        );
        let [mat0, mat1, mat2, mat3] = mats.bindings();
        let bg = self.stage.bind(
            gpu,
            &[
                ("params", params.as_entire_binding()),
                ("positions", scene.positions.as_entire_binding()),
                ("material_ids", scene.material_ids.as_entire_binding()),
                mat0,
                mat1,
                mat2,
                mat3,
                ("tiles", buffer.as_entire_binding()),
                ("span", span.as_entire_binding()),
                ("span_groups", span_groups.as_entire_binding()),
            ],
        )?;
        let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
        let mut enc = gpu.encoder("emitter tiles");
        // Five passes, each reading what the pass before it wrote.
        for (kernel, groups) in [
            (&self.mark, scene.num_tris.div_ceil(64)),
            (&self.scan_rows, tiles_y.div_ceil(64)),
            (&self.scan_cols, tiles_x.div_ceil(64)),
            (&self.list, (tiles_x * tiles_y).div_ceil(64)),
            (&self.span, (pieces.len() as u32).div_ceil(64)),
        ] {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(kernel.entry),
                timestamp_writes: None,
            });
            kernel.dispatch(&mut pass, &bg, groups, max_dim);
        }
        gpu.submit(enc);
        Ok(CameraTiles {
            buffer,
            tile,
            stride,
            tiles_x,
            tiles_y,
            span,
            span_groups,
            pieces,
        })
    }
}

/// The CPU twin of [`EmitterTiles::tiles`] for tests: the count of emissive triangles'
/// rectangles per tile, row-major, `tiles_x` a row. `positions`: 9 f32 per triangle (world
/// space); `emissive[t]`: whether triangle t's material has a positive emissive channel. The
/// same float operations in the same order as wgsl/emitter_tiles.wgsl `mark_main`, then the
/// rectangles are counted tile by tile.
pub fn tiles_reference(
    positions: &[f32],
    emissive: &[bool],
    cam: &Pinhole,
    (width, height): (u32, u32),
) -> (u32, Vec<i32>) {
    let tile = tile_side(width, height);
    let (tiles_x, tiles_y) = (width.div_ceil(tile), height.div_ceil(tile));
    let (f, r, u) = cam.image_plane(width, height);
    let (w, h) = (width as f32, height as f32);
    let mut counts = vec![0i32; tiles_x as usize * tiles_y as usize];
    for (t, _) in emissive.iter().enumerate().filter(|(_, e)| **e) {
        let mut lo = glam::Vec2::splat(f32::MAX);
        let mut hi = glam::Vec2::splat(-f32::MAX);
        let (mut in_front, mut whole) = (0, false);
        for j in 0..3 {
            let p = glam::Vec3::from_slice(&positions[t * 9 + j * 3..t * 9 + j * 3 + 3]);
            let d = p - cam.eye;
            let z = d.dot(f);
            if z > 0.0 {
                in_front += 1;
            }
            let mut depth = 1.0;
            if cam.ortho.is_none() {
                if z <= 1e-6 * d.length() {
                    whole = true;
                    continue;
                }
                depth = z;
            }
            let x = d.dot(r) / (depth * r.dot(r));
            let y = d.dot(u) / (depth * u.dot(u));
            let q = glam::Vec2::new((x + 1.0) * 0.5 * w, (1.0 - y) * 0.5 * h);
            lo = lo.min(q);
            hi = hi.max(q);
        }
        if in_front == 0 {
            continue;
        }
        let (mut x0, mut y0, mut x1, mut y1) = (0, 0, width - 1, height - 1);
        if !whole {
            let lim = glam::Vec2::new(w + 2.0, h + 2.0);
            let a = lo.clamp(glam::Vec2::splat(-2.0), lim).floor() - 1.0;
            let b = hi.clamp(glam::Vec2::splat(-2.0), lim).floor() + 1.0;
            if b.x < 0.0 || b.y < 0.0 || a.x > w - 1.0 || a.y > h - 1.0 {
                continue;
            }
            x0 = a.x.max(0.0) as u32;
            y0 = a.y.max(0.0) as u32;
            x1 = b.x.min(w - 1.0) as u32;
            y1 = b.y.min(h - 1.0) as u32;
        }
        for ty in y0 / tile..=y1 / tile {
            for tx in x0 / tile..=x1 / tile {
                counts[(ty * tiles_x + tx) as usize] += 1;
            }
        }
    }
    (tile, counts)
}
