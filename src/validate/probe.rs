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
//! (wgsl/basis_eval.wgsl) and folded with the coefficients by wgsl/probe.wgsl
//! (src/solve/probe.rs). For the render's `--direct pixel` mode (method.md M7) the same
//! points are handed to the render as its primary hits ([`Probes::primary_hits`]).

use super::reference::SphereDisk;
use crate::Result;
use crate::bvh::Bvh;
use crate::gpu::Gpu;
use crate::gpu_scene::GpuScene;
use crate::solve::centroids::{Site, Sites};
use crate::solve::render::PrimaryHits;
use crate::trace::{Hit, MISS, Ray, RayCaster, Surface};
use glam::{DVec3, Vec3};
use std::f64::consts::PI;

/// The basis evaluated at probe points (src/solve/probe.rs, shared with `gpurad bake`).
pub use crate::solve::probe::{ProbeEvaluator, ProbeValues};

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
    /// The material of each probe's triangle (0 for a probe off the mesh).
    pub materials: Vec<u32>,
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
        materials: Vec::with_capacity(analytic.len()),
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
            // In every group (the validation's basis is ungrouped).
            group: 0,
            emission: [0.0; 3],
            pad1: 0,
            bary: [h.u, h.v],
            pad2: [0; 2],
        });
        probes
            .materials
            .push(if h.tri == MISS { 0 } else { s.material });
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

impl Probes {
    /// The probes as the render's kept primary hits (src/solve/render.rs [`PrimaryHits`],
    /// one sample of a `probes x 1` image): each probe a hit at distance 0 on a ray onto its
    /// face along its shading normal, as `gpurad bake` passes its vertices
    /// (src/bake/mod.rs), so the render (wgsl/hit_sites.wgsl, wgsl/emission.wgsl,
    /// wgsl/render_basis.wgsl) shades exactly the points the basis is probed at, with the
    /// same normal. A probe off the mesh keeps `tri = MISS`: the render leaves it black and
    /// the caller counts it as a gap.
    pub fn primary_hits(&self, gpu: &Gpu) -> Result<PrimaryHits> {
        let rays: Vec<Ray> = self
            .sites
            .iter()
            .map(|s| Ray {
                origin: s.position,
                tmin: 0.0,
                dir: (-Vec3::from_array(s.normal)).to_array(),
                tmax: 1.0,
            })
            .collect();
        let hits: Vec<Hit> = self
            .sites
            .iter()
            .map(|s| Hit {
                t: 0.0,
                tri: s.tri,
                u: s.bary[0],
                v: s.bary[1],
            })
            .collect();
        let surfaces: Vec<Surface> = self
            .sites
            .iter()
            .zip(&self.materials)
            .map(|(s, &material)| Surface {
                normal: s.normal,
                material,
            })
            .collect();
        Ok(PrimaryHits {
            width: self.sites.len() as u32,
            height: 1,
            samples: vec![[
                gpu.storage_init("probe rays (render)", &rays)?,
                gpu.storage_init("probe hits (render)", &hits)?,
                gpu.storage_init("probe surfaces (render)", &surfaces)?,
            ]],
        })
    }
}

/// Read a solve's sites back (debug views).
pub fn download_sites(gpu: &Gpu, sites: &Sites) -> Result<Vec<Site>> {
    gpu.read(&sites.buffer, sites.count as usize)
}
