//! `gpurad bake`: the scene with its radiosity solution baked into per-vertex colour, as a
//! binary glTF (GLB) any viewer or engine reads. See README.md ("Bake").
//!
//! 1. The scene's triangles, already flattened into world space by the loader, are welded
//!    into one vertex list per material ([`mesh::BakeMesh::weld`]).
//! 2. The normal solve runs ([`Solver::solve`]).
//! 3. Triangles are subdivided where an edge is longer than `--max-edge` local element
//!    radii (the basis-weighted alpha-dot of the elements covering each end, evaluated on
//!    the GPU by src/solve/probe.rs), within `--max-vertices` ([`mesh::subdivide`]).
//! 4. The radiosity B is evaluated at every vertex on the GPU. `vertex` mode (default), as
//!    the render's pixel mode without next-event estimation: the vertex's own emission and
//!    punctual lights' direct light (wgsl/hit_sites.wgsl for the material,
//!    wgsl/emission.wgsl with one shadow ray per light) plus the basis's multiply-reflected
//!    light, `B = epsilon(x) + sum_k (lambda_k - epsilon_k) phi_k(x)`; `basis` mode, as the
//!    paper, `B = sum_k lambda_k phi_k(x)` (wgsl/basis_eval.wgsl, wgsl/probe.wgsl).
//!    Double-sided materials are evaluated and written for each face.
//! 5. The GLB ([`glb::encode`]): per vertex POSITION, NORMAL, COLOR_0 = the PNG output's
//!    filmic curve of the exposed radiance in linear space (the PNG's pixels before sRGB
//!    encoding), `_RADIANCE` = the linear radiance L = B / pi; KHR_materials_unlit
//!    materials so viewers show COLOR_0 as it is.

pub mod glb;
pub mod mesh;

use crate::gpu::Gpu;
use crate::gpu::kernel::MaterialKernel;
use crate::scene::Scene;
use crate::solve::centroids::{Site, Sites};
use crate::solve::emission::EmissionStage;
use crate::solve::pipeline::{SolveOptions, SolveStats, SolvedScene, Solver};
use crate::solve::probe::ProbeEvaluator;
use crate::trace::{Hit, Ray, Surface};
use crate::{Error, Result};
use glam::Vec3;
use mesh::{BakeMesh, Query};
use std::path::Path;

/// Where a vertex's direct light comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum BakeDirect {
    /// Emission and punctual lights evaluated at the vertex, indirect light from the basis.
    Vertex,
    /// Everything from the basis (the seed paper's `sum_k lambda_k phi_k`).
    Basis,
}

#[derive(Debug, Clone, PartialEq)]
pub struct BakeOptions {
    /// Vertices of the baked file at most (double-sided faces count twice).
    pub max_vertices: u64,
    /// Split edges longer than this many local element radii.
    pub max_edge: f32,
    /// Exposure of COLOR_0 (None: automatic, the area-weighted log-average luminance to
    /// 0.18, as the PNG output's).
    pub exposure: Option<f32>,
    pub direct: BakeDirect,
}

impl Default for BakeOptions {
    fn default() -> Self {
        BakeOptions {
            max_vertices: 2_000_000,
            max_edge: 0.5,
            exposure: None,
            direct: BakeDirect::Vertex,
        }
    }
}

/// What a bake made.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BakeReport {
    pub vertices: u64,
    pub triangles: u64,
    pub primitives: usize,
    /// Vertices of the welded scene before subdivision.
    pub scene_vertices: u64,
    pub subdivision: mesh::Subdivision,
    /// Vertices no element covers (their colour has no light from the basis).
    pub gap_vertices: u64,
    pub exposure: f32,
    pub direct: BakeDirect,
    pub bytes: usize,
    pub solve: SolveStats,
}

/// The baked file and what went into it.
pub struct Baked {
    pub glb: Vec<u8>,
    pub report: BakeReport,
}

/// Vertices evaluated per GPU batch (80-byte sites: 20 MiB, within every binding limit).
const CHUNK: usize = 1 << 18;

/// Check `out` before any work: a .glb name, an existing folder, not the input.
pub fn check_output(input: &Path, out: &Path) -> Result<()> {
    let err = |m: String| Error::Output {
        path: out.to_path_buf(),
        message: m,
    };
    let ext = out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if ext.as_deref() != Some("glb") {
        return Err(err("the baked file's name must end in .glb".into()));
    }
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty())
        && !dir.is_dir()
    {
        return Err(err(format!("folder {} does not exist", dir.display())));
    }
    if let (Ok(a), Ok(b)) = (std::fs::canonicalize(input), std::fs::canonicalize(out))
        && a == b
    {
        return Err(err(
            "that is the input scene; gpurad never overwrites its input".into(),
        ));
    }
    Ok(())
}

/// Check that `scene` can be baked with `o` before any GPU work (triangles to bake, the
/// vertex budget); returns the welded mesh.
pub fn check_scene(scene: &Scene, o: &BakeOptions) -> Result<BakeMesh> {
    if !(o.max_edge.is_finite() && o.max_edge > 0.0) {
        return Err(Error::scene(
            &scene.source,
            format!("bake: --max-edge {} is not a positive number", o.max_edge),
        ));
    }
    if scene.triangle_count() == 0 {
        return Err(Error::scene(
            &scene.source,
            "the scene has no triangles to bake",
        ));
    }
    let mesh = BakeMesh::weld(scene);
    let vertices = mesh.output_vertices();
    if vertices > o.max_vertices {
        return Err(Error::scene(
            &scene.source,
            format!(
                "the scene has {vertices} vertices to bake (double-sided faces count twice), \
                 more than --max-vertices {}",
                o.max_vertices
            ),
        ));
    }
    Ok(mesh)
}

/// A vertex's radiosity in two parts: its own (epsilon(x), or 0) and the basis's (None in
/// a coverage gap). See [`Evaluator::radiosity`].
type Parts = ([f32; 3], Option<[f32; 3]>);

/// The GPU passes of the bake, compiled once.
struct Evaluator {
    probe: ProbeEvaluator,
    emission: EmissionStage,
    /// wgsl/hit_sites.wgsl, per the scene's material features.
    hit_sites: MaterialKernel,
}

impl Evaluator {
    fn new(gpu: &Gpu) -> Result<Evaluator> {
        Ok(Evaluator {
            probe: ProbeEvaluator::new(gpu)?,
            emission: EmissionStage::new(gpu)?,
            hit_sites: MaterialKernel::new(gpu, "hit_sites.wgsl", "hit_sites_main")?,
        })
    }

    /// The local element radius at each query: `sum_k phi_k alpha-dot_k / sum_k phi_k`.
    fn radii(
        &self,
        gpu: &Gpu,
        solved: &SolvedScene,
        coefficients: &wgpu::Buffer,
        queries: &[Query],
    ) -> Result<Vec<Option<f32>>> {
        let sites: Vec<Site> = queries
            .iter()
            .map(|q| query_site(q.position, q.normal, (0, 0), 0, [0.0; 2]))
            .collect();
        let mut out = Vec::with_capacity(queries.len());
        for batch in sites.chunks(CHUNK) {
            let f = self
                .probe
                .fold(gpu, solved, coefficients, coefficients, batch)?;
            out.extend(
                f.iter().map(|f| {
                    (f.direct[3] > 0.0 && f.value[3] > 0.0).then(|| f.value[0] / f.value[3])
                }),
            );
        }
        Ok(out)
    }

    /// Radiosity at each site (position, normal turned to the face, face, the scene
    /// triangle and barycentrics) in two parts: the site's own (vertex mode: epsilon(x);
    /// basis mode: 0) and the basis's (vertex mode: `sum_k (lambda_k - epsilon_k)
    /// phi_k(x)`; basis mode: `sum_k lambda_k phi_k(x)`; None where no element covers it).
    fn radiosity(
        &self,
        gpu: &Gpu,
        solved: &SolvedScene,
        direct: BakeDirect,
        sites: &[Site],
    ) -> Result<Vec<Parts>> {
        let mut out = Vec::with_capacity(sites.len());
        for batch in sites.chunks(CHUNK) {
            let folded =
                self.probe
                    .fold(gpu, solved, &solved.lambda, &solved.rhs.epsilon, batch)?;
            let own = match direct {
                BakeDirect::Vertex => Some(self.own_light(gpu, solved, batch)?),
                BakeDirect::Basis => None,
            };
            for (i, f) in folded.iter().enumerate() {
                let finite = |x: f32| if x.is_finite() { x } else { 0.0 };
                let mine: [f32; 3] = match &own {
                    Some(e) => std::array::from_fn(|c| finite(e[i][c])),
                    None => [0.0; 3],
                };
                let basis: [f32; 3] = std::array::from_fn(|c| match &own {
                    Some(_) => finite(f.value[c] - f.direct[c]),
                    None => finite(f.value[c]),
                });
                out.push((mine, (f.direct[3] > 0.0).then_some(basis)));
            }
        }
        Ok(out)
    }

    /// epsilon at each site: its emission and the punctual lights' direct light, with the
    /// material evaluated there (wgsl/hit_sites.wgsl: textures, vertex colour) and one
    /// shadow ray per light (wgsl/emission.wgsl).
    fn own_light(&self, gpu: &Gpu, solved: &SolvedScene, batch: &[Site]) -> Result<Vec<[f32; 4]>> {
        let n = batch.len();
        // Each site as a camera hit at distance 0 along a ray onto its face: hit_sites
        // turns the front normal to the ray (face 1 for a double-sided material's back),
        // evaluates the material there and marks the face.
        let rays: Vec<Ray> = batch
            .iter()
            .map(|s| Ray {
                origin: s.position,
                tmin: 0.0,
                dir: (-Vec3::from_array(s.normal)).to_array(),
                tmax: 1.0,
            })
            .collect();
        let hits: Vec<Hit> = batch
            .iter()
            .map(|s| Hit {
                t: 0.0,
                tri: s.tri,
                u: s.bary[0],
                v: s.bary[1],
            })
            .collect();
        let surfaces: Vec<Surface> = batch
            .iter()
            .map(|s| Surface {
                normal: if s.face == 1 {
                    (-Vec3::from_array(s.normal)).to_array()
                } else {
                    s.normal
                },
                material: 0,
            })
            .collect();
        let rays = gpu.storage_init("bake rays", &rays)?;
        let hits = gpu.storage_init("bake hits", &hits)?;
        let surfaces = gpu.storage_init("bake surfaces", &surfaces)?;
        let sites = gpu.storage("bake sites", n as u64 * 80)?;
        let m = &solved.materials;
        let [mat0, mat1, mat2, mat3] = m.bindings();
        let hit_sites = self.hit_sites.get(gpu, m.features)?;
        let bg = hit_sites.stage.bind(
            gpu,
            &[
                (
                    "material_ids",
                    solved.scene.material_ids.as_entire_binding(),
                ),
                mat0,
                mat1,
                mat2,
                mat3,
                ("positions", solved.scene.positions.as_entire_binding()),
                ("rays", rays.as_entire_binding()),
                ("hits", hits.as_entire_binding()),
                ("surfaces", surfaces.as_entire_binding()),
                ("pixel_sites", sites.as_entire_binding()),
            ],
        )?;
        hit_sites.submit(gpu, &bg, (n as u32).div_ceil(64));
        let set = Sites {
            count: n as u32,
            buffer: sites,
        };
        let e = self
            .emission
            .compute(gpu, &solved.bvh, &solved.scene, &solved.lights, &set)?;
        let eps: Vec<[f32; 4]> = gpu.read(&e.epsilon, n)?;
        gpu.wait()?;
        Ok(eps)
    }
}

/// A query point in the [`Site`] layout (what wgsl/basis_eval.wgsl reads: position,
/// normal and basis group; tri, face and barycentrics for the material).
fn query_site(
    position: Vec3,
    normal: Vec3,
    (tri, group): (u32, u32),
    face: u32,
    bary: [f32; 2],
) -> Site {
    Site {
        position: position.to_array(),
        tri,
        normal: normal.to_array(),
        face,
        albedo: [0.0; 3],
        group,
        emission: [0.0; 3],
        pad1: 0,
        bary,
        pad2: [0; 2],
    }
}

/// Bake `scene`: solve it with `solve`, then [`bake_solved`].
/// Nothing is written; the caller writes [`Baked::glb`] (atomically).
pub fn bake(
    gpu: &Gpu,
    scene: &Scene,
    solve: &SolveOptions,
    o: &BakeOptions,
    progress: &dyn Fn(&str),
) -> Result<Baked> {
    check_scene(scene, o)?;
    let solver = Solver::for_scene(gpu, scene)?;
    let solved = solver.solve(gpu, scene, solve, progress)?;
    bake_solved(gpu, scene, &solved, o, progress)
}

/// Bake `scene` as solved in `solved` (by [`Solver::solve`], or from a saved transfer):
/// subdivide, evaluate at the vertices, encode.
pub fn bake_solved(
    gpu: &Gpu,
    scene: &Scene,
    solved: &SolvedScene,
    o: &BakeOptions,
    progress: &dyn Fn(&str),
) -> Result<Baked> {
    let mut mesh = check_scene(scene, o)?;
    let scene_vertices = mesh.output_vertices();
    // Its material stage compiled up front for the solved materials' variant.
    let ev = Evaluator::new(&gpu.compiling_for(solved.materials.features))?;

    // The elements' Euclidean radii (alpha-dot) as coefficients, capped at the diagonal;
    // their median stands in where no element covers an edge's ends.
    let clock = std::time::Instant::now();
    let n = solved.sites.count as usize;
    let radii: Vec<[f32; 2]> = gpu.read(&solved.radii.buffer, n)?;
    let mut dots: Vec<f32> = radii
        .iter()
        .map(|r| {
            if r[1].is_finite() && r[1] > 0.0 {
                r[1].min(solved.diagonal)
            } else {
                solved.diagonal
            }
        })
        .collect();
    let coefficients: Vec<[f32; 4]> = dots.iter().map(|&r| [r, r, r, 0.0]).collect();
    let coefficients = gpu.storage_init("bake radius coefficients", &coefficients)?;
    dots.sort_by(f32::total_cmp);
    let fallback = dots.get(dots.len() / 2).copied().unwrap_or(solved.diagonal);
    let sub = mesh::subdivide(
        &mut mesh,
        &scene.positions,
        o.max_edge,
        o.max_vertices,
        fallback,
        &mut |q| ev.radii(gpu, solved, &coefficients, q),
    )?;
    if sub.budget_stopped {
        log::warn!(
            "bake: --max-vertices {} stopped the subdivision after {} level(s): {} edge(s) \
             still longer than --max-edge {} element radii",
            o.max_vertices,
            sub.levels,
            sub.long_edges_left,
            o.max_edge
        );
    } else if sub.long_edges_left > 0 {
        log::warn!(
            "bake: the subdivision stopped at {} levels with {} edge(s) still longer than \
             --max-edge {} element radii",
            mesh::MAX_LEVELS,
            sub.long_edges_left,
            o.max_edge
        );
    }
    log::info!(
        "bake: subdivision: {} -> {} vertices, {} levels, {} edges split, {:.0} ms",
        scene_vertices,
        mesh.output_vertices(),
        sub.levels,
        sub.edges_split,
        clock.elapsed().as_secs_f64() * 1e3
    );
    progress("subdivide");

    // Every vertex of every face: the query sites, in primitive order.
    let clock = std::time::Instant::now();
    let mut sites = Vec::with_capacity(mesh.output_vertices() as usize);
    for g in &mesh.groups {
        for face in 0..g.faces() as u32 {
            let sign = if face == 0 { 1.0 } else { -1.0 };
            for v in &g.vertices {
                sites.push(query_site(
                    mesh.positions[v.pid as usize],
                    v.normal * sign,
                    // The vertex's material's group, as a site there would have.
                    (v.tri, scene.material_ids[v.tri as usize] + 1),
                    face,
                    v.bary,
                ));
            }
        }
    }
    let mut b = ev.radiosity(gpu, solved, o.direct, &sites)?;
    let gap_vertices = b.iter().filter(|(_, basis)| basis.is_none()).count() as u64;
    for (s, _) in sites.iter().zip(&b).filter(|(_, b)| b.1.is_none()).take(20) {
        log::debug!(
            "bake: no element covers the vertex at {:?} (normal {:?})",
            s.position,
            s.normal
        );
    }
    // Coverage gaps (vertices no element's support reaches, typically along the edges of
    // walls): the basis's part from the covered neighbours.
    let mut base = 0usize;
    let mut unfilled = 0u64;
    for g in &mesh.groups {
        for _ in 0..g.faces() {
            let nv = g.vertices.len();
            unfilled += fill_gaps(&mut b[base..base + nv], &g.triangles);
            base += nv;
        }
    }
    if gap_vertices > 0 {
        log::info!(
            "bake: {gap_vertices} of {} vertices lie in coverage gaps: the basis's light there \
             is the mean of their covered neighbours'",
            b.len()
        );
    }
    if unfilled > 0 {
        log::warn!(
            "bake: {unfilled} vertices lie in surfaces no element covers at all: they get no \
             light from the basis"
        );
    }
    let radiance: Vec<[f32; 3]> = b
        .iter()
        .map(|(own, basis)| {
            let basis = basis.unwrap_or([0.0; 3]);
            std::array::from_fn(|c| (own[c] + basis[c]).max(0.0) / std::f32::consts::PI)
        })
        .collect();
    log::info!(
        "bake: {} vertices evaluated in {:.0} ms",
        radiance.len(),
        clock.elapsed().as_secs_f64() * 1e3
    );
    progress("evaluate");

    // The primitives, and each vertex's share of the area for the exposure.
    let mut primitives = Vec::new();
    let mut materials = Vec::new();
    let mut weights = vec![0.0f64; radiance.len()];
    let mut base = 0usize;
    for g in &mesh.groups {
        let name = scene
            .materials
            .get(g.material as usize)
            .map(|m| m.name.clone())
            .filter(|s| !s.is_empty())
            .unwrap_or_else(|| format!("material {}", g.material));
        for face in 0..g.faces() as usize {
            let nv = g.vertices.len();
            let mut p = glb::Primitive {
                material: materials.len(),
                ..Default::default()
            };
            materials.push(glb::UnlitMaterial {
                name: if face == 0 {
                    name.clone()
                } else {
                    format!("{name} (back)")
                },
            });
            let sign = if face == 0 { 1.0 } else { -1.0 };
            for v in &g.vertices {
                p.positions.push(mesh.positions[v.pid as usize].to_array());
                p.normals.push((v.normal * sign).to_array());
            }
            p.radiance = radiance[base..base + nv].to_vec();
            for t in &g.triangles {
                let idx = if face == 0 { *t } else { [t[0], t[2], t[1]] };
                p.indices.extend(idx);
                let [a, b, c] = t.map(|v| mesh.positions[g.vertices[v as usize].pid as usize]);
                let share = (b - a).cross(c - a).length() as f64 / 6.0;
                for v in t {
                    weights[base + *v as usize] += share;
                }
            }
            primitives.push(p);
            base += nv;
        }
    }
    let exposure = o
        .exposure
        .unwrap_or_else(|| weighted_auto_exposure(&radiance, &weights));
    let mut base = 0usize;
    for p in &mut primitives {
        let nv = p.positions.len();
        p.colors = radiance[base..base + nv]
            .iter()
            .map(|c| c.map(|x| crate::output::filmic(x * exposure)))
            .collect();
        base += nv;
    }
    let stats = solved.stats.clone();
    let extras = serde_json::json!({
        "gpurad": {
            "COLOR_0": "the display colour: the PNG output's filmic curve (Narkowicz's ACES fit) of exposure x radiance, linear (a viewer's sRGB output encoding gives the PNG's pixels); show it unlit",
            "_RADIANCE": "linear outgoing radiance L = B / pi per vertex (RGB), for engines that apply their own exposure",
            "exposure": exposure,
            "direct": o.direct,
            "centroids": stats.centroids,
            "basis": stats.basis,
            "transfer": stats.transfer,
            "kernel": stats.kernel,
        }
    });
    let bytes = glb::encode(&primitives, &materials, &scene.cameras, extras)?;
    let report = BakeReport {
        vertices: mesh.output_vertices(),
        triangles: mesh.output_triangles(),
        primitives: primitives.len(),
        scene_vertices,
        subdivision: sub,
        gap_vertices,
        exposure,
        direct: o.direct,
        bytes: bytes.len(),
        solve: stats,
    };
    Ok(Baked { glb: bytes, report })
}

/// Give each uncovered vertex (basis part None) the mean of its covered neighbours' basis
/// parts, ring by ring outwards (each ring from the previous ones only, so the result does
/// not depend on the vertex order); returns the vertices left uncovered (no covered
/// vertex in their connected part of the mesh).
fn fill_gaps(values: &mut [Parts], triangles: &[[u32; 3]]) -> u64 {
    let mut gaps: Vec<usize> = (0..values.len())
        .filter(|&v| values[v].1.is_none())
        .collect();
    if gaps.is_empty() {
        return 0;
    }
    let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); values.len()];
    for t in triangles {
        for e in 0..3 {
            let (a, b) = (t[e], t[(e + 1) % 3]);
            neighbours[a as usize].push(b);
            neighbours[b as usize].push(a);
        }
    }
    for n in &mut neighbours {
        n.sort_unstable();
        n.dedup();
    }
    loop {
        let ring: Vec<(usize, [f32; 3])> = gaps
            .iter()
            .filter_map(|&v| {
                let mut sum = [0.0f64; 3];
                let mut n = 0u32;
                for &u in &neighbours[v] {
                    if let Some(x) = values[u as usize].1 {
                        for c in 0..3 {
                            sum[c] += x[c] as f64;
                        }
                        n += 1;
                    }
                }
                (n > 0).then(|| (v, sum.map(|s| (s / n as f64) as f32)))
            })
            .collect();
        if ring.is_empty() {
            return gaps.len() as u64;
        }
        for (v, x) in ring {
            values[v].1 = Some(x);
        }
        gaps.retain(|&v| values[v].1.is_none());
        if gaps.is_empty() {
            return 0;
        }
    }
}

/// The PNG output's automatic exposure (log-average luminance to 0.18) over the vertices,
/// each weighted by its share of the surface area.
fn weighted_auto_exposure(radiance: &[[f32; 3]], weights: &[f64]) -> f32 {
    let (mut sum, mut total) = (0.0f64, 0.0f64);
    for (c, w) in radiance.iter().zip(weights) {
        let l = crate::output::luminance(*c);
        if l > 0.0 && *w > 0.0 {
            sum += w * ((l + 1e-6) as f64).ln();
            total += w;
        }
    }
    if total <= 0.0 {
        return 1.0;
    }
    (0.18 / (sum / total).exp()) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_are_filled_ring_by_ring_from_covered_neighbours() {
        // A strip 0-1-2-3-4 (triangles 012, 132, 234) and a lone triangle 567 with no
        // coverage.
        let tris = [[0, 1, 2], [1, 3, 2], [2, 3, 4], [5, 6, 7]];
        let mut v: Vec<Parts> = vec![([1.0; 3], None); 8];
        v[0].1 = Some([4.0, 0.0, 0.0]);
        v[2].1 = Some([2.0, 0.0, 0.0]);
        let left = fill_gaps(&mut v, &tris);
        assert_eq!(left, 3);
        // One ring, each from the vertices covered before it: 1 touches 0 and 2 (and 3, a
        // gap): their mean; 3 and 4 touch 2 only among those.
        assert_eq!(v[1].1, Some([3.0, 0.0, 0.0]));
        assert_eq!(v[3].1, Some([2.0, 0.0, 0.0]));
        assert_eq!(v[4].1, Some([2.0, 0.0, 0.0]));
        assert!(v[5..].iter().all(|x| x.1.is_none()));
        // The vertices' own light is never touched.
        assert!(v.iter().all(|x| x.0 == [1.0; 3]));
    }
}
