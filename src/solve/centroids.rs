//! Centroid sampling (method.md M3): wgsl/centroids.wgsl and wgsl/scan_f32.wgsl.
//!
//! | pass | reads | writes |
//! |---|---|---|
//! | centroids.wgsl `areas_main` | positions, material_ids, materials | cdf (face area per triangle) |
//! | scan_f32.wgsl (3 entry points) | cdf | cdf (cumulative area), block sums |
//! | centroids.wgsl `sample_main` | cdf, the scene and its materials | sites (grouped by material) |
//! | centroids.wgsl `triangle_probes_main` (the gap fill) | cdf, the scene and its materials | the barycentres of the small faces |
//! | centroids.wgsl `large_faces_main` (the gap fill) | cdf, materials | large_faces (the faces of an element's area or more) |
//! | centroids.wgsl `edge_probes_main` (the gap fill) | large_faces, cdf, the scene and its materials | points along their edges |
//! | ungroup_sites.wgsl `ungroup_main` (`--basis-groups none`) | sites | sites' groups (0) |

use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, MaterialKernel, Stage};
use crate::gpu_scene::{GpuMaterials, GpuScene};
use crate::{Error, Result};
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// Keep in sync with wgsl/shared/site.wgsl `Site`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Site {
    pub position: [f32; 3],
    pub tri: u32,
    pub normal: [f32; 3],
    pub face: u32,
    pub albedo: [f32; 3],
    /// The basis group: the material's index + 1, or 0 for every group
    /// (`super::bases::BasisGroups`).
    pub group: u32,
    pub emission: [f32; 3],
    pub pad1: u32,
    pub bary: [f32; 2],
    pub pad2: [u32; 2],
}
const _: () = assert!(std::mem::size_of::<Site>() == 80);

/// Keep in sync with wgsl/centroids.wgsl `CentroidParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct CentroidParams {
    num_tris: u32,
    count: u32,
    seed: u32,
    /// `triangle_probes_main`: the first triangle of the dispatch.
    first: u32,
    /// 1: the gap fill's probes, without their material.
    geometry_only: u32,
    /// `large_faces_main`: a face expecting at least this many area-uniform probes has its
    /// edges probed.
    edges_from: u32,
    /// `large_faces_main`, `edge_probes_main`: the large-face list's room.
    capacity: u32,
    /// `edge_probes_main`: the most points an edge gets.
    edge_points: u32,
}
const _: () = assert!(std::mem::size_of::<CentroidParams>() == 32);

/// Keep in sync with wgsl/scan_f32.wgsl `ScanParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct ScanParams {
    count: u32,
    num_blocks: u32,
    pad: [u32; 2],
}

const SCAN_BLOCK: u32 = 4096;

/// Inclusive prefix sum of f32 values in place (wgsl/scan_f32.wgsl).
pub struct ScanF32 {
    stage: Arc<Stage>,
    blocks: Kernel,
    sums: Kernel,
    add: Kernel,
}

impl ScanF32 {
    pub fn new(gpu: &Gpu) -> Result<ScanF32> {
        let stage = Stage::new(gpu, "scan_f32.wgsl")?;
        Ok(ScanF32 {
            blocks: stage.kernel(gpu, "blocks_main"),
            sums: stage.kernel(gpu, "sums_main"),
            add: stage.kernel(gpu, "add_main"),
            stage,
        })
    }

    /// Record the scan of the first `count` values of `values` into `pass`.
    pub fn encode(
        &self,
        gpu: &Gpu,
        pass: &mut wgpu::ComputePass<'_>,
        values: &wgpu::Buffer,
        count: u32,
    ) -> Result<()> {
        let num_blocks = count.div_ceil(SCAN_BLOCK);
        let block_sums = gpu.storage("scan block sums", num_blocks as u64 * 4)?;
        let params = gpu.uniform(
            "scan params",
            &ScanParams {
                count,
                num_blocks,
                pad: [0; 2],
            },
        );
        let bg = self.stage.bind(
            gpu,
            &[
                ("params", params.as_entire_binding()),
                ("values", values.as_entire_binding()),
                ("block_sums", block_sums.as_entire_binding()),
            ],
        )?;
        let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
        self.blocks.dispatch(pass, &bg, num_blocks, max_dim);
        self.sums.dispatch(pass, &bg, 1, max_dim);
        self.add.dispatch(pass, &bg, count.div_ceil(256), max_dim);
        Ok(())
    }
}

/// Fixed probes per triangle of [`CentroidSampler::triangle_probes`] (keep in sync with
/// wgsl/centroids.wgsl TRIANGLE_PROBES).
pub const TRIANGLE_PROBES: u32 = 2;

/// The points an edge of a large face may get ([`CentroidSampler::edge_probes_into`]), at
/// least and at most: [`edge_points`] picks between them.
pub const EDGE_POINTS: (u32, u32) = (8, 1024);

/// The most points an edge of each of `listed` large faces gets: as many slots in all as
/// `area_probes` where that is within [`EDGE_POINTS`] (a room's few walls get an edge point
/// every probe spacing; a scene of many large faces, a few each).
pub fn edge_points(area_probes: u32, listed: u32) -> u32 {
    let share = area_probes as u64 / (3 * listed.max(1) as u64);
    share.clamp(EDGE_POINTS.0 as u64, EDGE_POINTS.1 as u64) as u32
}

/// What one run of the sampler's stage does.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Pass {
    /// The cumulative face area.
    Areas,
    /// Sites inverting it.
    Sample,
    /// The same points without their material.
    Probes,
    /// Fixed points per small triangle (those expecting fewer than one of this many
    /// area-uniform points).
    TriangleProbes(u32),
    /// The faces expecting at least `edges_from` of `area_probes` points, into a list of
    /// room `capacity`.
    LargeFaces {
        area_probes: u32,
        edges_from: u32,
        capacity: u32,
    },
    /// Points along the edges of a list's faces, spaced like `area_probes` points, at most
    /// `edge_points` an edge.
    EdgeProbes {
        capacity: u32,
        area_probes: u32,
        edge_points: u32,
    },
}

/// Sites on the GPU.
pub struct Sites {
    pub count: u32,
    pub buffer: wgpu::Buffer,
}

/// wgsl/centroids.wgsl's passes, each per the scene's material features (the alpha test's
/// coverage and the sites' materials; one stage per variant, so one bind group serves them).
pub struct CentroidSampler {
    areas: MaterialKernel,
    sample: MaterialKernel,
    triangle_probes: MaterialKernel,
    large_faces: MaterialKernel,
    edge_probes: MaterialKernel,
    /// The large-face list's binding for the passes that do not read it.
    no_list: wgpu::Buffer,
    scan: ScanF32,
    ungroup: (Arc<Stage>, Kernel),
}

impl CentroidSampler {
    pub fn new(gpu: &Gpu) -> Result<CentroidSampler> {
        let file = "centroids.wgsl";
        Ok(CentroidSampler {
            areas: MaterialKernel::new(gpu, file, "areas_main")?,
            sample: MaterialKernel::new(gpu, file, "sample_main")?,
            triangle_probes: MaterialKernel::new(gpu, file, "triangle_probes_main")?,
            large_faces: MaterialKernel::new(gpu, file, "large_faces_main")?,
            edge_probes: MaterialKernel::new(gpu, file, "edge_probes_main")?,
            no_list: gpu.storage("large faces (unused)", 4)?,
            scan: ScanF32::new(gpu)?,
            ungroup: {
                let s = Stage::new(gpu, "ungroup_sites.wgsl")?;
                (s.clone(), s.kernel(gpu, "ungroup_main"))
            },
        })
    }

    /// Put every site in every group (`--basis-groups none`: the basis of method.md M4).
    pub fn ungroup(&self, gpu: &Gpu, sites: &Sites) -> Result<()> {
        let bg = self
            .ungroup
            .0
            .bind(gpu, &[("sites", sites.buffer.as_entire_binding())])?;
        self.ungroup.1.submit(gpu, &bg, sites.count.div_ceil(256));
        Ok(())
    }

    /// `count` sites area-uniform over the scene from `seed`; also returns the cumulative
    /// face-area buffer (tests check the sampling against it).
    pub fn sample(
        &self,
        gpu: &Gpu,
        scene: &GpuScene,
        mats: &GpuMaterials,
        count: u32,
        seed: u32,
    ) -> Result<(Sites, wgpu::Buffer)> {
        let cdf = self.cumulative_area(gpu, scene, mats)?;
        let sites = self.sample_with(gpu, scene, mats, &cdf, count, seed)?;
        Ok((sites, cdf))
    }

    /// The cumulative face area per triangle (the last entry is the sampled total).
    pub fn cumulative_area(
        &self,
        gpu: &Gpu,
        scene: &GpuScene,
        mats: &GpuMaterials,
    ) -> Result<wgpu::Buffer> {
        let cdf = gpu.storage("cumulative face area", scene.num_tris as u64 * 4)?;
        let inputs = (scene, mats, &cdf, None);
        self.run(gpu, inputs, (0, 0), (Pass::Areas, None))?;
        Ok(cdf)
    }

    /// The sampled total area: the last entry of [`cumulative_area`](Self::cumulative_area)'s
    /// `cdf` for `scene` (one readback of one number).
    pub fn total_area(gpu: &Gpu, scene: &GpuScene, cdf: &wgpu::Buffer) -> Result<f32> {
        if scene.num_tris == 0 {
            return Ok(0.0);
        }
        let last = gpu.read_bytes(cdf, (scene.num_tris as u64 - 1) * 4, 4)?;
        Ok(f32::from_le_bytes([last[0], last[1], last[2], last[3]]))
    }

    /// `count` sites from `seed`, inverting a cumulative area made by
    /// [`cumulative_area`](Self::cumulative_area).
    pub fn sample_with(
        &self,
        gpu: &Gpu,
        scene: &GpuScene,
        mats: &GpuMaterials,
        cdf: &wgpu::Buffer,
        count: u32,
        seed: u32,
    ) -> Result<Sites> {
        self.run(
            gpu,
            (scene, mats, cdf, None),
            (count, seed),
            (Pass::Sample, None),
        )
    }

    /// [`sample_with`](Self::sample_with) into `out` (at least `count` sites), a buffer the
    /// caller reuses from batch to batch, with positions and normals only (the gap fill's
    /// probes: albedo and emission 0, the material not evaluated).
    pub fn probes_into(
        &self,
        gpu: &Gpu,
        (scene, mats, cdf): (&GpuScene, &GpuMaterials, &wgpu::Buffer),
        (count, seed): (u32, u32),
        out: &wgpu::Buffer,
    ) -> Result<Sites> {
        self.run(
            gpu,
            (scene, mats, cdf, None),
            (count, seed),
            (Pass::Probes, Some(out)),
        )
    }

    /// The barycentre of each face of triangles `first..first + count / TRIANGLE_PROBES`
    /// ([`TRIANGLE_PROBES`] per triangle) into `out`: the gap fill's probes
    /// of small features (src/solve/coverage.rs), on the faces that expect fewer than one
    /// of `area_probes` area-uniform points. A larger face, a back face of a single-sided
    /// triangle, a point cut out or a triangle past the last is written with a zero normal
    /// (no surface).
    pub fn triangle_probes_into(
        &self,
        gpu: &Gpu,
        (scene, mats, cdf): (&GpuScene, &GpuMaterials, &wgpu::Buffer),
        (first, count, area_probes): (u32, u32, u32),
        out: &wgpu::Buffer,
    ) -> Result<Sites> {
        self.run(
            gpu,
            (scene, mats, cdf, None),
            (count, first),
            (Pass::TriangleProbes(area_probes), Some(out)),
        )
    }

    /// The faces that expect at least `edges_from` of `area_probes` area-uniform points
    /// (2 t + face each) into `list`: its word 0 counts them (zero it first), then
    /// `capacity` entries; those past its room are counted and dropped. The fill's edge
    /// probes read it ([`edge_probes_into`](Self::edge_probes_into)); with `edges_from`
    /// the probes per element, at most n faces qualify.
    pub fn large_faces_into(
        &self,
        gpu: &Gpu,
        (scene, mats, cdf): (&GpuScene, &GpuMaterials, &wgpu::Buffer),
        (area_probes, edges_from, capacity): (u32, u32, u32),
        list: &wgpu::Buffer,
    ) -> Result<()> {
        let pass = Pass::LargeFaces {
            area_probes,
            edges_from,
            capacity,
        };
        self.run(gpu, (scene, mats, cdf, Some(list)), (0, 0), (pass, None))?;
        Ok(())
    }

    /// Points along the three edges, a hair inside, of entries `first..first + count / (3
    /// edge_points)` of a large-face list of room `capacity`
    /// ([`large_faces_into`](Self::large_faces_into)) into `out`, 3 `edge_points` slots a
    /// face: the gap fill's probes where large faces meet. An edge gets a point every mean
    /// spacing of `area_probes` area-uniform points, its first corner first, at most
    /// `edge_points`. The slots past an edge's points, entries past the list's count and
    /// points cut out are written with a zero normal (no surface).
    pub fn edge_probes_into(
        &self,
        gpu: &Gpu,
        (scene, mats, cdf, list): (&GpuScene, &GpuMaterials, &wgpu::Buffer, &wgpu::Buffer),
        (first, count, capacity): (u32, u32, u32),
        (area_probes, edge_points): (u32, u32),
        out: &wgpu::Buffer,
    ) -> Result<Sites> {
        let pass = Pass::EdgeProbes {
            capacity,
            area_probes,
            edge_points,
        };
        self.run(
            gpu,
            (scene, mats, cdf, Some(list)),
            (count, first),
            (pass, Some(out)),
        )
    }

    fn run(
        &self,
        gpu: &Gpu,
        (scene, mats, cdf, list): (
            &GpuScene,
            &GpuMaterials,
            &wgpu::Buffer,
            Option<&wgpu::Buffer>,
        ),
        (count, seed): (u32, u32),
        (which, out): (Pass, Option<&wgpu::Buffer>),
    ) -> Result<Sites> {
        if scene.num_tris == 0 {
            return Err(Error::Limits(
                "centroid sampling: the scene has no triangles".into(),
            ));
        }
        let n = scene.num_tris;
        let bytes = count.max(1) as u64 * std::mem::size_of::<Site>() as u64;
        let sites = match out {
            Some(b) if b.size() >= bytes => b.clone(),
            Some(b) => {
                return Err(Error::Gpu(format!(
                    "centroid sampling: {} bytes for {count} sites, which need {bytes}",
                    b.size()
                )));
            }
            None => gpu.storage("sites", bytes)?,
        };
        // What every pass shares; each pass sets what it reads besides.
        let base = CentroidParams {
            num_tris: n,
            count,
            seed,
            first: 0,
            geometry_only: 1,
            edges_from: 0,
            capacity: 0,
            edge_points: 0,
        };
        let params = gpu.uniform(
            "centroid params",
            &match which {
                Pass::TriangleProbes(area_probes) => CentroidParams {
                    seed: area_probes,
                    first: seed,
                    ..base
                },
                Pass::LargeFaces {
                    area_probes,
                    edges_from,
                    capacity,
                } => CentroidParams {
                    seed: area_probes,
                    edges_from,
                    capacity,
                    ..base
                },
                Pass::EdgeProbes {
                    capacity,
                    area_probes,
                    edge_points,
                } => CentroidParams {
                    seed: area_probes,
                    first: seed,
                    capacity,
                    edge_points,
                    ..base
                },
                Pass::Areas | Pass::Sample | Pass::Probes => CentroidParams {
                    geometry_only: (which == Pass::Probes) as u32,
                    ..base
                },
            },
        );
        let kernel = match which {
            Pass::Areas => &self.areas,
            Pass::Sample | Pass::Probes => &self.sample,
            Pass::TriangleProbes(_) => &self.triangle_probes,
            Pass::LargeFaces { .. } => &self.large_faces,
            Pass::EdgeProbes { .. } => &self.edge_probes,
        }
        .get(gpu, mats.features)?;
        let [mat0, mat1, mat2, mat3] = mats.bindings();
        let bg = kernel.stage.bind(
            gpu,
            &[
                ("params", params.as_entire_binding()),
                ("positions", scene.positions.as_entire_binding()),
                ("normals", scene.normals.as_entire_binding()),
                ("material_ids", scene.material_ids.as_entire_binding()),
                mat0,
                mat1,
                mat2,
                mat3,
                ("cdf", cdf.as_entire_binding()),
                ("sites", sites.as_entire_binding()),
                (
                    "large_faces",
                    list.unwrap_or(&self.no_list).as_entire_binding(),
                ),
            ],
        )?;
        let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
        let mut enc = gpu.encoder("centroids");
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("centroids"),
                timestamp_writes: None,
            });
            match which {
                Pass::Areas => {
                    kernel.dispatch(&mut pass, &bg, n.div_ceil(256), max_dim);
                    self.scan.encode(gpu, &mut pass, cdf, n)?;
                }
                Pass::LargeFaces { .. } => {
                    kernel.dispatch(&mut pass, &bg, n.div_ceil(64), max_dim);
                }
                Pass::Sample | Pass::Probes | Pass::TriangleProbes(_) | Pass::EdgeProbes { .. } => {
                    kernel.dispatch(&mut pass, &bg, count.div_ceil(64), max_dim);
                }
            }
        }
        gpu.submit(enc);
        Ok(Sites {
            count,
            buffer: sites,
        })
    }
}
