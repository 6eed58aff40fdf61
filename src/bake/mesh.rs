//! The baked mesh (CPU geometry only; the solution is never evaluated here): the scene's
//! world-space triangles welded into indexed vertices, one group per material, then
//! subdivided where an edge is long against the local element radius, within a vertex
//! budget.
//!
//! Subdivision splits edges, not triangles: whether an edge is split depends only on its
//! two end points (their positions and the local element radius there), so every triangle
//! that shares the edge, in any group, splits it at the same midpoint and the mesh stays
//! free of cracks and T-junctions. A triangle with all three edges split becomes four
//! (the 1-to-4 midpoint split), with two split edges three, with one two.

use crate::Result;
use crate::scene::Scene;
use glam::Vec3;
use std::collections::hash_map::Entry;
use std::collections::{HashMap, HashSet};

/// Subdivision levels at most (each halves the split edges).
pub const MAX_LEVELS: u32 = 24;

/// A vertex of a group.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vertex {
    /// Position id: every vertex at this point, in any group, has the same one.
    pub pid: u32,
    /// Unit shading normal of the front face.
    pub normal: Vec3,
    /// A scene triangle the vertex lies on, and its barycentrics (u, v) there (the corner
    /// weights are (1 - u - v, u, v)): where the material is looked up.
    pub tri: u32,
    pub bary: [f32; 2],
}

/// The triangles of one scene material.
#[derive(Debug, Clone, PartialEq)]
pub struct Group {
    pub material: u32,
    /// Double-sided materials are baked twice, front and back (the back's colour is that
    /// of the back face, its winding and normals reversed).
    pub double_sided: bool,
    pub vertices: Vec<Vertex>,
    /// Counter-clockwise seen from the front, as the scene's.
    pub triangles: Vec<[u32; 3]>,
    /// The scene triangle each triangle lies in.
    pub source: Vec<u32>,
}

impl Group {
    /// Faces baked: 2 for double-sided materials, else 1.
    pub fn faces(&self) -> u64 {
        if self.double_sided { 2 } else { 1 }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct BakeMesh {
    /// Positions by position id.
    pub positions: Vec<Vec3>,
    /// Groups in material order; materials without triangles have none.
    pub groups: Vec<Group>,
}

/// Bits of a vector, with -0 and +0 the same.
fn bits(v: Vec3) -> [u32; 3] {
    let v = v + Vec3::ZERO;
    [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()]
}

impl BakeMesh {
    /// Weld the scene's corners: one position id per distinct position, one vertex per
    /// distinct (position, normal) in each material.
    pub fn weld(scene: &Scene) -> BakeMesh {
        let mut positions = Vec::new();
        let mut pids: HashMap<[u32; 3], u32> = HashMap::new();
        let mut group_of: HashMap<u32, usize> = HashMap::new();
        let mut groups: Vec<Group> = Vec::new();
        let mut keys: Vec<HashMap<(u32, [u32; 3]), u32>> = Vec::new();
        let mut order: Vec<u32> = scene.material_ids.clone();
        order.sort_unstable();
        order.dedup();
        for m in order {
            group_of.insert(m, groups.len());
            groups.push(Group {
                material: m,
                double_sided: scene
                    .materials
                    .get(m as usize)
                    .is_some_and(|x| x.double_sided),
                vertices: Vec::new(),
                triangles: Vec::new(),
                source: Vec::new(),
            });
            keys.push(HashMap::new());
        }
        for t in 0..scene.triangle_count() {
            let g = group_of[&scene.material_ids[t]];
            let mut tri = [0u32; 3];
            for (c, slot) in tri.iter_mut().enumerate() {
                let p = scene.positions[3 * t + c];
                let n = unit(scene.normals[3 * t + c], face_normal(scene, t));
                let next = positions.len() as u32;
                let pid = *pids.entry(bits(p)).or_insert(next);
                if pid == next {
                    positions.push(p);
                }
                let group = &mut groups[g];
                let count = group.vertices.len() as u32;
                let v = *keys[g].entry((pid, bits(n))).or_insert(count);
                if v == count {
                    let bary = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]][c];
                    group.vertices.push(Vertex {
                        pid,
                        normal: n,
                        tri: t as u32,
                        bary,
                    });
                }
                *slot = v;
            }
            groups[g].triangles.push(tri);
            groups[g].source.push(t as u32);
        }
        BakeMesh { positions, groups }
    }

    /// Vertices of the baked file (double-sided groups count twice).
    pub fn output_vertices(&self) -> u64 {
        self.groups
            .iter()
            .map(|g| g.vertices.len() as u64 * g.faces())
            .sum()
    }

    /// Triangles of the baked file (double-sided groups count twice).
    pub fn output_triangles(&self) -> u64 {
        self.groups
            .iter()
            .map(|g| g.triangles.len() as u64 * g.faces())
            .sum()
    }
}

fn face_normal(scene: &Scene, t: usize) -> Vec3 {
    let [a, b, c] = [0, 1, 2].map(|k| scene.positions[3 * t + k]);
    (b - a).cross(c - a).normalize_or(Vec3::Z)
}

/// `n` normalised, or `fallback` where it has no direction.
fn unit(n: Vec3, fallback: Vec3) -> Vec3 {
    let u = n.normalize_or_zero();
    if u == Vec3::ZERO || !u.is_finite() {
        fallback
    } else {
        u
    }
}

/// A point whose local element radius the subdivision asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Query {
    pub pid: u32,
    pub position: Vec3,
    pub normal: Vec3,
}

/// The local element radius at points (None: no element covers the point).
pub type RadiusAt<'a> = dyn FnMut(&[Query]) -> Result<Vec<Option<f32>>> + 'a;

/// What the subdivision did.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Subdivision {
    /// Levels that split at least one edge.
    pub levels: u32,
    pub edges_split: u64,
    /// The vertex budget stopped it with edges still longer than asked.
    pub budget_stopped: bool,
    /// Edges still longer than asked when it stopped (budget or [`MAX_LEVELS`]).
    pub long_edges_left: u64,
    /// Points without a local radius (coverage gaps): edges there used the fallback.
    pub points_without_radius: u64,
}

/// Barycentrics (u, v) of `p` projected onto scene triangle `t`, clamped into it.
fn barycentrics(scene_positions: &[Vec3], t: u32, p: Vec3) -> [f32; 2] {
    let [a, b, c] = [0, 1, 2].map(|k| scene_positions[3 * t as usize + k].as_dvec3());
    let (e1, e2, d) = (b - a, c - a, p.as_dvec3() - a);
    let (g11, g12, g22) = (e1.dot(e1), e1.dot(e2), e2.dot(e2));
    let det = g11 * g22 - g12 * g12;
    if det <= 0.0 || !det.is_finite() {
        return [1.0 / 3.0; 2];
    }
    let (r1, r2) = (d.dot(e1), d.dot(e2));
    let mut u = ((g22 * r1 - g12 * r2) / det).max(0.0);
    let mut v = ((g11 * r2 - g12 * r1) / det).max(0.0);
    let s = u + v;
    if s > 1.0 {
        u /= s;
        v /= s;
    }
    [u as f32, v as f32]
}

/// Split edges longer than `max_edge` local element radii, level by level, until none is
/// or `budget` output vertices would be exceeded (then the longest edges, relative to
/// their radius, are split first and the subdivision stops). `radius_at` gives the local
/// element radius at points (None: no element covers the point); an edge's radius is the
/// smaller of its ends', `fallback` where neither end has one.
pub fn subdivide(
    mesh: &mut BakeMesh,
    scene_positions: &[Vec3],
    max_edge: f32,
    budget: u64,
    fallback: f32,
    radius_at: &mut RadiusAt<'_>,
) -> Result<Subdivision> {
    let mut report = Subdivision::default();
    let mut radius: Vec<Option<f32>> = Vec::new();
    let mut active: Vec<Vec<u32>> = mesh
        .groups
        .iter()
        .map(|g| (0..g.triangles.len() as u32).collect())
        .collect();
    for _ in 0..MAX_LEVELS {
        // The radii of the points made by the last level (all points at first).
        let known = radius.len();
        if known < mesh.positions.len() {
            let mut queries = Vec::new();
            for g in &mesh.groups {
                for v in g.vertices.iter().filter(|v| v.pid as usize >= known) {
                    queries.push(Query {
                        pid: v.pid,
                        position: mesh.positions[v.pid as usize],
                        normal: v.normal,
                    });
                }
            }
            let r = radius_at(&queries)?;
            radius.resize(mesh.positions.len(), None);
            for (q, r) in queries.iter().zip(r) {
                if let Some(r) = r.filter(|r| r.is_finite() && *r > 0.0) {
                    let slot = &mut radius[q.pid as usize];
                    *slot = Some(slot.map_or(r, |o| o.min(r)));
                }
            }
        }
        let ratio = |a: u32, b: u32| edge_ratio(&mesh.positions, &radius, fallback, max_edge, a, b);
        // Long edges among the triangles the last level made (an edge that was short stays
        // short: its ends and their radii do not change), with the vertices splitting each
        // would add.
        let mut long: HashMap<(u32, u32), (f32, u64)> = HashMap::new();
        let mut mids: HashSet<(usize, u32, u32)> = HashSet::new();
        for (gi, g) in mesh.groups.iter().enumerate() {
            for &t in &active[gi] {
                let tri = g.triangles[t as usize];
                for e in 0..3 {
                    let (va, vb) = (tri[e], tri[(e + 1) % 3]);
                    let (pa, pb) = (g.vertices[va as usize].pid, g.vertices[vb as usize].pid);
                    let key = (pa.min(pb), pa.max(pb));
                    let entry = match long.entry(key) {
                        Entry::Occupied(e) => e.into_mut(),
                        Entry::Vacant(e) => {
                            let r = ratio(key.0, key.1);
                            if r <= 1.0 {
                                continue;
                            }
                            e.insert((r, 0))
                        }
                    };
                    if mids.insert((gi, va.min(vb), va.max(vb))) {
                        entry.1 += g.faces();
                    }
                }
            }
        }
        if long.is_empty() {
            report.points_without_radius = radius.iter().filter(|r| r.is_none()).count() as u64;
            return Ok(report);
        }
        let cost: u64 = long.values().map(|x| x.1).sum();
        let have = mesh.output_vertices();
        let accepted: HashSet<(u32, u32)> = if have + cost <= budget {
            long.keys().copied().collect()
        } else {
            let mut order: Vec<((u32, u32), f32, u64)> =
                long.iter().map(|(k, v)| (*k, v.0, v.1)).collect();
            order.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
            let mut room = budget.saturating_sub(have);
            let mut take = HashSet::new();
            for (k, _, c) in order {
                if c <= room {
                    room -= c;
                    take.insert(k);
                }
            }
            report.budget_stopped = true;
            report.long_edges_left = (long.len() - take.len()) as u64;
            take
        };
        if accepted.is_empty() {
            break;
        }
        report.levels += 1;
        report.edges_split += accepted.len() as u64;
        split(mesh, scene_positions, &mut active, &accepted);
        if report.budget_stopped {
            break;
        }
    }
    if !report.budget_stopped {
        // MAX_LEVELS reached: count what is left.
        let mut left = HashSet::new();
        for (gi, g) in mesh.groups.iter().enumerate() {
            for &t in &active[gi] {
                let tri = g.triangles[t as usize];
                for e in 0..3 {
                    let (pa, pb) = (
                        g.vertices[tri[e] as usize].pid,
                        g.vertices[tri[(e + 1) % 3] as usize].pid,
                    );
                    if edge_ratio(&mesh.positions, &radius, fallback, max_edge, pa, pb) > 1.0 {
                        left.insert((pa.min(pb), pa.max(pb)));
                    }
                }
            }
        }
        report.long_edges_left = left.len() as u64;
    }
    report.points_without_radius = radius.iter().filter(|r| r.is_none()).count() as u64;
    Ok(report)
}

/// An edge's length in units of `max_edge` local radii (the smaller of its ends', the
/// fallback where neither has one): above 1 it is split.
fn edge_ratio(
    positions: &[Vec3],
    radius: &[Option<f32>],
    fallback: f32,
    max_edge: f32,
    a: u32,
    b: u32,
) -> f32 {
    let len = (positions[a as usize] - positions[b as usize]).length();
    let at = |p: u32| radius.get(p as usize).copied().flatten();
    let r = match (at(a), at(b)) {
        (Some(x), Some(y)) => x.min(y),
        (Some(x), None) | (None, Some(x)) => x,
        (None, None) => fallback,
    };
    len / (max_edge * r)
}

/// One level: split the `accepted` edges of the active triangles; the triangles made are
/// the next level's active ones.
fn split(
    mesh: &mut BakeMesh,
    scene_positions: &[Vec3],
    active: &mut [Vec<u32>],
    accepted: &HashSet<(u32, u32)>,
) {
    let mut mid_pid: HashMap<(u32, u32), u32> = HashMap::new();
    for (gi, g) in mesh.groups.iter_mut().enumerate() {
        let mut mid_vertex: HashMap<(u32, u32), u32> = HashMap::new();
        let mut next = Vec::new();
        for &t in &active[gi] {
            let tri = g.triangles[t as usize];
            let src = g.source[t as usize];
            let mut mid = [None; 3];
            for e in 0..3 {
                let (va, vb) = (tri[e], tri[(e + 1) % 3]);
                let (a, b) = (g.vertices[va as usize], g.vertices[vb as usize]);
                let key = (a.pid.min(b.pid), a.pid.max(b.pid));
                if !accepted.contains(&key) {
                    continue;
                }
                let vkey = (va.min(vb), va.max(vb));
                let vid = match mid_vertex.get(&vkey) {
                    Some(&v) => v,
                    None => {
                        let pid = *mid_pid.entry(key).or_insert_with(|| {
                            let p = (mesh.positions[key.0 as usize]
                                + mesh.positions[key.1 as usize])
                                * 0.5;
                            mesh.positions.push(p);
                            (mesh.positions.len() - 1) as u32
                        });
                        let p = mesh.positions[pid as usize];
                        let v = Vertex {
                            pid,
                            normal: unit(a.normal + b.normal, a.normal),
                            tri: src,
                            bary: barycentrics(scene_positions, src, p),
                        };
                        g.vertices.push(v);
                        let id = (g.vertices.len() - 1) as u32;
                        mid_vertex.insert(vkey, id);
                        id
                    }
                };
                mid[e] = Some(vid);
            }
            let marked = mid.iter().filter(|m| m.is_some()).count();
            let children: Vec<[u32; 3]> = match marked {
                0 => continue,
                3 => {
                    let [m0, m1, m2] = mid.map(|m| m.unwrap_or_default());
                    vec![
                        [tri[0], m0, m2],
                        [m0, tri[1], m1],
                        [m2, m1, tri[2]],
                        [m0, m1, m2],
                    ]
                }
                1 => {
                    let r = mid.iter().position(|m| m.is_some()).unwrap_or(0);
                    let (a, b, c) = (tri[r], tri[(r + 1) % 3], tri[(r + 2) % 3]);
                    let m = mid[r].unwrap_or_default();
                    vec![[a, m, c], [m, b, c]]
                }
                _ => {
                    let u = mid.iter().position(|m| m.is_none()).unwrap_or(0);
                    let r = (u + 1) % 3;
                    let (a, b, c) = (tri[r], tri[(r + 1) % 3], tri[(r + 2) % 3]);
                    let (mab, mbc) = (
                        mid[r].unwrap_or_default(),
                        mid[(r + 1) % 3].unwrap_or_default(),
                    );
                    let pos = |v: u32| mesh.positions[g.vertices[v as usize].pid as usize];
                    let d1 = (pos(a) - pos(mbc)).length_squared();
                    let d2 = (pos(mab) - pos(c)).length_squared();
                    if d1 <= d2 {
                        vec![[mab, b, mbc], [a, mab, mbc], [a, mbc, c]]
                    } else {
                        vec![[mab, b, mbc], [a, mab, c], [mab, mbc, c]]
                    }
                }
            };
            g.triangles[t as usize] = children[0];
            next.push(t);
            for ch in &children[1..] {
                g.triangles.push(*ch);
                g.source.push(src);
                next.push((g.triangles.len() - 1) as u32);
            }
        }
        active[gi] = next;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Material;

    /// A unit square of two triangles (material 0) beside a second square (material 1)
    /// sharing an edge, with a crease: the second square is vertical.
    fn two_squares() -> Scene {
        let p = |x: f32, y: f32, z: f32| Vec3::new(x, y, z);
        let positions = vec![
            p(0.0, 0.0, 0.0),
            p(1.0, 0.0, 0.0),
            p(1.0, 1.0, 0.0),
            p(0.0, 0.0, 0.0),
            p(1.0, 1.0, 0.0),
            p(0.0, 1.0, 0.0),
            // Vertical square on the edge x = 1.
            p(1.0, 0.0, 0.0),
            p(1.0, 0.0, 1.0),
            p(1.0, 1.0, 1.0),
            p(1.0, 0.0, 0.0),
            p(1.0, 1.0, 1.0),
            p(1.0, 1.0, 0.0),
        ];
        let mut normals = vec![Vec3::Z; 6];
        normals.extend(vec![Vec3::new(-1.0, 0.0, 0.0); 6]);
        Scene {
            positions,
            normals,
            material_ids: vec![0, 0, 1, 1],
            materials: vec![
                Material::default(),
                Material {
                    double_sided: true,
                    ..Default::default()
                },
            ],
            ..Default::default()
        }
    }

    /// Every edge of the mesh (by position) is used by at most two triangles of a group,
    /// and no vertex lies inside another triangle's edge (no T-junction).
    fn assert_conforming(m: &BakeMesh) {
        let mut pid_set: HashSet<u32> = HashSet::new();
        for g in &m.groups {
            for t in &g.triangles {
                for v in t {
                    pid_set.insert(g.vertices[*v as usize].pid);
                }
            }
        }
        for g in &m.groups {
            for t in &g.triangles {
                for e in 0..3 {
                    let a = m.positions[g.vertices[t[e] as usize].pid as usize];
                    let b = m.positions[g.vertices[t[(e + 1) % 3] as usize].pid as usize];
                    for &q in &pid_set {
                        let p = m.positions[q as usize];
                        if p == a || p == b {
                            continue;
                        }
                        let s = (p - a).dot(b - a) / (b - a).length_squared();
                        let off = (a + (b - a) * s - p).length();
                        assert!(
                            !(s > 1e-4 && s < 1.0 - 1e-4 && off < 1e-6),
                            "T-junction: {p} inside edge {a}-{b}"
                        );
                    }
                }
            }
        }
    }

    fn area(m: &BakeMesh) -> f64 {
        m.groups
            .iter()
            .flat_map(|g| {
                g.triangles.iter().map(|t| {
                    let [a, b, c] = t.map(|v| m.positions[g.vertices[v as usize].pid as usize]);
                    (b - a).cross(c - a).length() as f64 / 2.0
                })
            })
            .sum()
    }

    #[test]
    fn welding_shares_positions_across_materials_and_splits_creases() {
        let m = BakeMesh::weld(&two_squares());
        assert_eq!(m.positions.len(), 6);
        assert_eq!(m.groups.len(), 2);
        assert_eq!(m.groups[0].vertices.len(), 4);
        assert_eq!(m.groups[1].vertices.len(), 4);
        // The second group is double-sided: baked twice.
        assert_eq!(m.output_vertices(), 12);
        assert_eq!(m.output_triangles(), 6);
    }

    #[test]
    fn uneven_radii_subdivide_without_cracks_and_keep_the_area() {
        let scene = two_squares();
        let mut m = BakeMesh::weld(&scene);
        // Fine near the origin, coarse far away: neighbours split differently.
        let mut radius = |q: &[Query]| -> Result<Vec<Option<f32>>> {
            Ok(q.iter()
                .map(|q| Some(0.05 + 0.5 * q.position.length()))
                .collect())
        };
        let r = subdivide(&mut m, &scene.positions, 0.5, 1_000_000, 1.0, &mut radius).unwrap();
        assert!(
            r.levels >= 3 && !r.budget_stopped && r.long_edges_left == 0,
            "{r:?}"
        );
        assert_conforming(&m);
        assert!((area(&m) - 2.0).abs() < 1e-5, "{}", area(&m));
        // Orientation kept: every triangle's normal agrees with its vertices'.
        for g in &m.groups {
            for t in &g.triangles {
                let [a, b, c] = t.map(|v| m.positions[g.vertices[v as usize].pid as usize]);
                let n = (b - a).cross(c - a);
                assert!(n.dot(g.vertices[t[0] as usize].normal) > 0.0);
            }
            for v in &g.vertices {
                assert!((v.normal.length() - 1.0).abs() < 1e-6);
                let [u, w] = v.bary;
                assert!(u >= 0.0 && w >= 0.0 && u + w <= 1.0 + 1e-6);
                // The barycentrics give the vertex back.
                let t = v.tri as usize;
                let [a, b, c] = [0, 1, 2].map(|k| scene.positions[3 * t + k]);
                let p = a * (1.0 - u - w) + b * u + c * w;
                assert!((p - m.positions[v.pid as usize]).length() < 1e-5);
            }
        }
    }

    #[test]
    fn the_budget_stops_the_subdivision() {
        let scene = two_squares();
        let mut m = BakeMesh::weld(&scene);
        let mut radius =
            |q: &[Query]| -> Result<Vec<Option<f32>>> { Ok(vec![Some(0.01); q.len()]) };
        let r = subdivide(&mut m, &scene.positions, 0.5, 200, 1.0, &mut radius).unwrap();
        assert!(r.budget_stopped && r.long_edges_left > 0, "{r:?}");
        assert!(m.output_vertices() <= 200, "{}", m.output_vertices());
        assert!(m.output_vertices() > 100, "{}", m.output_vertices());
        assert_conforming(&m);
        assert!((area(&m) - 2.0).abs() < 1e-5);
    }

    #[test]
    fn gaps_use_the_fallback_radius() {
        let scene = two_squares();
        let mut m = BakeMesh::weld(&scene);
        let mut radius = |q: &[Query]| -> Result<Vec<Option<f32>>> { Ok(vec![None; q.len()]) };
        let r = subdivide(&mut m, &scene.positions, 1.0, 10_000, 0.3, &mut radius).unwrap();
        assert!(
            r.points_without_radius > 0 && r.long_edges_left == 0,
            "{r:?}"
        );
        for g in &m.groups {
            for t in &g.triangles {
                for e in 0..3 {
                    let a = m.positions[g.vertices[t[e] as usize].pid as usize];
                    let b = m.positions[g.vertices[t[(e + 1) % 3] as usize].pid as usize];
                    assert!((a - b).length() <= 0.3 + 1e-6);
                }
            }
        }
    }
}
