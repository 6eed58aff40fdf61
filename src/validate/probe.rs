//! Probe points of the sphere-disk scene and the radiosity the solved basis gives there (the
//! seed paper's section VIII-B, figures 11-13): on the sphere along each parallel (latitude
//! `zeta`, longitudes `theta_j = 2 pi j / K`, `j = 0` the meridian `theta = 0`), on the disk
//! along each circle (radius `u`, azimuths `phi_j`, `j = 0` the ray `phi = 0`). Coordinates
//! as in src/validate/reference.rs: sphere normal `(cos zeta cos theta, sin zeta,
//! cos zeta sin theta)` about the centre `(0, h, 0)`, disk point `(u cos phi, 0, u sin phi)`.
//!
//! The probes are placed on the tessellated surface the solve sees (a ray towards the
//! analytic point along its normal, wgsl/trace_closest.wgsl and wgsl/hit_surface.wgsl), and
//! get that surface's shading normal, as the centroids do (method.md M3); the offsets from
//! the analytic surface are reported. The basis is evaluated on the GPU
//! (wgsl/basis_eval.wgsl) and folded with the coefficients by wgsl/probe.wgsl.

use super::reference::SphereDisk;
use crate::bvh::Bvh;
use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage};
use crate::gpu_scene::GpuScene;
use crate::solve::bases::BasisEvaluator;
use crate::solve::centroids::{Site, Sites};
use crate::solve::pipeline::SolvedScene;
use crate::trace::{MISS, Ray, RayCaster};
use crate::{Error, Result};
use bytemuck::{Pod, Zeroable};
use glam::DVec3;
use std::f64::consts::PI;
use std::sync::Arc;

/// Keep in sync with wgsl/probe.wgsl `ProbeParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct ProbeParams {
    num_queries: u32,
    capacity: u32,
    num_elements: u32,
    pad: u32,
}
const _: () = assert!(std::mem::size_of::<ProbeParams>() == 16);

/// Entry-list bytes per batch of probes (bounds memory for phi_S, whose lists hold all n).
const BATCH_BYTES: u64 = 64 << 20;

/// Where the probes are: latitudes and radii, and how many azimuths each parallel / circle
/// is averaged over.
#[derive(Debug, Clone, PartialEq)]
pub struct ProbeGrid {
    /// Latitudes, degrees, in `[-90, 90]`.
    pub zeta_deg: Vec<f64>,
    /// Longitudes per parallel (`theta_j = 2 pi j / K`; `j = 0` is the meridian).
    pub parallel_azimuths: u32,
    /// Disk radii in `[0, R]`.
    pub u: Vec<f64>,
    /// Azimuths per circle (`phi_j = 2 pi j / K`; `j = 0` is the ray `phi = 0`).
    pub circle_azimuths: u32,
}

impl ProbeGrid {
    /// `zeta_steps + 1` latitudes from -90 to 90 degrees and `u_steps + 1` radii from 0 to
    /// `u_max`, equally spaced.
    pub fn uniform(
        zeta_steps: u32,
        parallel_azimuths: u32,
        u_steps: u32,
        u_max: f64,
        circle_azimuths: u32,
    ) -> ProbeGrid {
        let zs = zeta_steps.max(1);
        let us = u_steps.max(1);
        ProbeGrid {
            zeta_deg: (0..=zs)
                .map(|i| -90.0 + 180.0 * i as f64 / zs as f64)
                .collect(),
            parallel_azimuths: parallel_azimuths.max(1),
            u: (0..=us).map(|i| u_max * i as f64 / us as f64).collect(),
            circle_azimuths: circle_azimuths.max(1),
        }
    }

    pub fn sphere_count(&self) -> usize {
        self.zeta_deg.len() * self.parallel_azimuths as usize
    }

    pub fn disk_count(&self) -> usize {
        self.u.len() * self.circle_azimuths as usize
    }

    /// Index of sphere probe (latitude `i`, longitude `j`).
    pub fn sphere_index(&self, i: usize, j: usize) -> usize {
        i * self.parallel_azimuths as usize + j
    }

    /// Index of disk probe (radius `i`, azimuth `j`), after all sphere probes.
    pub fn disk_index(&self, i: usize, j: usize) -> usize {
        self.sphere_count() + i * self.circle_azimuths as usize + j
    }

    /// The analytic points and outward normals, sphere probes first (latitude-major), then
    /// the disk's (radius-major).
    pub fn analytic(&self, g: &SphereDisk) -> Vec<(DVec3, DVec3)> {
        let mut out = Vec::with_capacity(self.sphere_count() + self.disk_count());
        let c = DVec3::new(0.0, g.height, 0.0);
        for z in &self.zeta_deg {
            let (sz, cz) = z.to_radians().sin_cos();
            for j in 0..self.parallel_azimuths {
                let (st, ct) = (2.0 * PI * j as f64 / self.parallel_azimuths as f64).sin_cos();
                let n = DVec3::new(cz * ct, sz, cz * st);
                out.push((c + g.sphere_radius * n, n));
            }
        }
        for u in &self.u {
            for j in 0..self.circle_azimuths {
                let (sp, cp) = (2.0 * PI * j as f64 / self.circle_azimuths as f64).sin_cos();
                out.push((DVec3::new(u * cp, 0.0, u * sp), DVec3::Y));
            }
        }
        out
    }
}

/// The probes as placed on the mesh.
#[derive(Debug, Clone)]
pub struct Probes {
    pub grid: ProbeGrid,
    /// The query points (position and shading normal used) in [`ProbeGrid`] order.
    pub sites: Vec<Site>,
    /// Largest distance from a placed sphere probe to the analytic sphere point.
    pub max_offset_sphere: f64,
    /// The same on the disk.
    pub max_offset_disk: f64,
    /// Largest angle between a probe's shading normal and the analytic normal, degrees.
    pub max_normal_angle_deg: f64,
    /// Probes whose ray missed the mesh (kept at the analytic point; the disk's rim is a
    /// 128-gon inside the circle of radius R).
    pub off_mesh: usize,
    /// Probes whose first ray (exactly along an edge or through a vertex of the mesh)
    /// missed the closed mesh and hit when cast again 1e-3 aside.
    pub retried: usize,
}

/// Place the grid's probes on the mesh of `scene` (its BVH `bvh`): a ray from 1 unit outside
/// the analytic point back along its normal, closest hit within 2 units.
pub fn place(
    gpu: &Gpu,
    caster: &RayCaster,
    bvh: &Bvh,
    scene: &GpuScene,
    g: &SphereDisk,
    grid: &ProbeGrid,
) -> Result<Probes> {
    let analytic = grid.analytic(g);
    let rays: Vec<Ray> = analytic
        .iter()
        .map(|(p, n)| Ray {
            origin: (*p + *n).as_vec3().to_array(),
            tmin: 0.0,
            dir: (-*n).as_vec3().to_array(),
            tmax: 2.0,
        })
        .collect();
    let (mut hits, mut surfaces) = caster.closest_with_surface(gpu, bvh, scene, &rays)?;
    // A ray exactly along a mesh edge or through a vertex can slip between the triangles
    // (the probes' azimuths and latitudes meet the tessellation's); those rays are cast again
    // from 1e-3 units aside, tangentially, and counted.
    let missed: Vec<usize> = (0..hits.len()).filter(|&k| hits[k].tri == MISS).collect();
    let mut retried = 0;
    if !missed.is_empty() {
        let again: Vec<Ray> = missed
            .iter()
            .map(|&k| {
                let (p, n) = analytic[k];
                let t = n.cross(DVec3::new(0.3, 0.5, 0.8)).normalize_or(DVec3::X) * 1e-3;
                Ray {
                    origin: (p + n + t).as_vec3().to_array(),
                    tmin: 0.0,
                    dir: (-n).as_vec3().to_array(),
                    tmax: 2.0,
                }
            })
            .collect();
        let (h2, s2) = caster.closest_with_surface(gpu, bvh, scene, &again)?;
        for (i, &k) in missed.iter().enumerate() {
            if h2[i].tri != MISS {
                hits[k] = h2[i];
                surfaces[k] = s2[i];
                retried += 1;
            }
        }
    }
    let mut probes = Probes {
        grid: grid.clone(),
        sites: Vec::with_capacity(analytic.len()),
        max_offset_sphere: 0.0,
        max_offset_disk: 0.0,
        max_normal_angle_deg: 0.0,
        off_mesh: 0,
        retried,
    };
    for (k, ((p, n), (h, s))) in analytic.iter().zip(hits.iter().zip(&surfaces)).enumerate() {
        let (pos, normal, tri) = if h.tri == MISS {
            probes.off_mesh += 1;
            log::debug!("probe {k} at {p} (normal {n}) missed the mesh");
            (*p, *n, MISS)
        } else {
            // The hit along the (possibly shifted) ray, projected back onto the normal line.
            let q = *p + *n * (1.0 - h.t as f64);
            let sn = DVec3::from_array(s.normal.map(f64::from)).normalize_or(*n);
            let off = (q - *p).length();
            if k < grid.sphere_count() {
                probes.max_offset_sphere = probes.max_offset_sphere.max(off);
            } else {
                probes.max_offset_disk = probes.max_offset_disk.max(off);
            }
            let ang = sn.dot(*n).clamp(-1.0, 1.0).acos().to_degrees();
            probes.max_normal_angle_deg = probes.max_normal_angle_deg.max(ang);
            (q, sn, h.tri)
        };
        probes.sites.push(Site {
            position: pos.as_vec3().to_array(),
            tri,
            normal: normal.as_vec3().to_array(),
            face: 0,
            albedo: [0.0; 3],
            pad0: 0,
            emission: [0.0; 3],
            pad1: 0,
            bary: [h.u, h.v],
            pad2: [0; 2],
        });
    }
    if probes.off_mesh > 0 {
        log::info!(
            "{} of {} probes missed the mesh (kept on the analytic surface)",
            probes.off_mesh,
            analytic.len()
        );
    }
    Ok(probes)
}

/// The basis's values at the probes for one solve.
#[derive(Debug, Clone)]
pub struct ProbeValues {
    /// `sum_k lambda_k phi_k`, the mean of the three channels (the scene is grey).
    pub b: Vec<f64>,
    /// `sum_k epsilon_k phi_k`: the direct component as the basis represents it.
    pub b_direct: Vec<f64>,
    /// `sum_k phi_k` (1 for the partitions of unity phi_L and phi_S).
    pub phi_sum: Vec<f64>,
    /// Elements covering each probe (0: a coverage gap).
    pub counts: Vec<u32>,
    /// Entries kept per probe; a count above it means the list was cut.
    pub capacity: u32,
    /// Largest difference between two channels of `b` (0 for a grey scene up to rounding).
    pub channel_spread: f64,
}

impl ProbeValues {
    pub fn is_gap(&self, k: usize) -> bool {
        self.counts[k] == 0
    }

    /// Probes whose element list was longer than the capacity.
    pub fn truncated(&self) -> usize {
        self.counts.iter().filter(|&&c| c > self.capacity).count()
    }
}

/// The compiled basis evaluation and fold.
pub struct ProbeEvaluator {
    evaluator: BasisEvaluator,
    stage: Arc<Stage>,
    fold: Kernel,
}

impl ProbeEvaluator {
    pub fn new(gpu: &Gpu) -> Result<ProbeEvaluator> {
        let stage = Stage::new(gpu, "probe.wgsl")?;
        Ok(ProbeEvaluator {
            evaluator: BasisEvaluator::new(gpu)?,
            fold: stage.kernel(gpu, "probe_main"),
            stage,
        })
    }

    /// `sum_k c_k phi_k` at every query for `c = lambda` and for `c = epsilon` of `solved`.
    pub fn evaluate(
        &self,
        gpu: &Gpu,
        solved: &SolvedScene,
        queries: &[Site],
    ) -> Result<ProbeValues> {
        self.evaluate_with(gpu, solved, &solved.lambda, queries)
    }

    /// As [`evaluate`](Self::evaluate) with other coefficients in place of lambda
    /// (`[f32; 4]` per element).
    pub fn evaluate_with(
        &self,
        gpu: &Gpu,
        solved: &SolvedScene,
        lambda: &wgpu::Buffer,
        queries: &[Site],
    ) -> Result<ProbeValues> {
        let n = solved.sites.count;
        if n == 0 {
            return Err(Error::Gpu(
                "probe evaluation: the solve has no elements".into(),
            ));
        }
        let capacity = solved.basis.capacity(solved.neighbors, n).max(1);
        let per_batch = (BATCH_BYTES.min(gpu.max_binding_bytes()) / (capacity as u64 * 8))
            .clamp(64, 1 << 20) as usize;
        let mut out = ProbeValues {
            b: Vec::with_capacity(queries.len()),
            b_direct: Vec::with_capacity(queries.len()),
            phi_sum: Vec::with_capacity(queries.len()),
            counts: Vec::with_capacity(queries.len()),
            capacity,
            channel_spread: 0.0,
        };
        for batch in queries.chunks(per_batch) {
            let nq = batch.len() as u32;
            let qbuf = gpu.storage_init("probe points", batch)?;
            let values = self.evaluator.evaluate(
                gpu,
                solved.basis,
                &solved.support_tree,
                &solved.sites,
                &solved.radii,
                &qbuf,
                nq,
                capacity,
            )?;
            let folded = gpu.storage("probe values", nq as u64 * 32)?;
            let params = gpu.uniform(
                "probe params",
                &ProbeParams {
                    num_queries: nq,
                    capacity: values.capacity,
                    num_elements: n,
                    pad: 0,
                },
            );
            let bg = self.stage.bind(
                gpu,
                &[
                    ("params", params.as_entire_binding()),
                    ("entries", values.entries.as_entire_binding()),
                    ("counts", values.counts.as_entire_binding()),
                    ("lambda", lambda.as_entire_binding()),
                    ("epsilon", solved.rhs.epsilon.as_entire_binding()),
                    ("values", folded.as_entire_binding()),
                ],
            )?;
            self.fold.submit(gpu, &bg, nq.div_ceil(64));
            let v: Vec<[f32; 4]> = gpu.read(&folded, 2 * batch.len())?;
            gpu.wait()?;
            for q in v.chunks_exact(2) {
                let (b, d) = (q[0], q[1]);
                let mean = |c: [f32; 4]| (c[0] as f64 + c[1] as f64 + c[2] as f64) / 3.0;
                let spread = (b[0].max(b[1]).max(b[2]) - b[0].min(b[1]).min(b[2])) as f64;
                out.channel_spread = out.channel_spread.max(spread);
                out.b.push(mean(b));
                out.phi_sum.push(b[3] as f64);
                out.b_direct.push(mean(d));
                out.counts.push(d[3] as u32);
            }
        }
        Ok(out)
    }
}

/// Read a solve's sites back (debug views).
pub fn download_sites(gpu: &Gpu, sites: &Sites) -> Result<Vec<Site>> {
    gpu.read(&sites.buffer, sites.count as usize)
}
