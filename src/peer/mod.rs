//! Peer ray tracers for `gpurad bench all`: mature CPU ray casters run in the same process
//! on exactly the rays gpurad traced (read back from the GPU) over the same world-space
//! triangles (`Scene::positions`, node transforms applied), so their rate and gpurad's
//! compare equal work. Each peer is behind a cargo feature, so the default build needs
//! neither: `embree` (Embree 3 through a hand-written FFI to libembree3) and `obvhs` (the
//! obvhs crate's CWBVH, traversed on every core). [`compare`] counts how many closest hits
//! agree, so a ratio is only reported beside the proof that both did the same work.

#[cfg(feature = "embree")]
pub mod embree;
#[cfg(feature = "obvhs")]
pub mod obvhs;

use crate::Result;
use crate::trace::{Hit, MISS, Ray};
use serde::Serialize;

/// A CPU ray tracer that builds its own acceleration structure over a triangle soup and
/// answers closest-hit queries with gpurad's conventions: `Hit::tri` is the index of the
/// triangle in the soup, `MISS` for none, hits count for `tmin < t < tmax` (peers with an
/// inclusive `tmin` differ only for hits exactly at the origin, which gpurad's offset ray
/// origins avoid).
pub trait RayPeer: Send + Sync {
    /// What runs, as reported: library, version, traversal and thread count.
    fn name(&self) -> String;
    /// Build (or rebuild) over `positions`: 9 f32 per triangle, world space.
    fn build(&mut self, positions: &[f32]) -> Result<()>;
    /// Closest hits of `rays` into `hits` (same length), on every core.
    fn closest(&self, rays: &[Ray], hits: &mut [Hit]);
}

/// Every peer compiled into this build, each opened (an Embree device is created here).
#[allow(
    unused_mut,
    clippy::vec_init_then_push,
    reason = "each push is behind its own feature; with none the list stays empty"
)]
pub fn available() -> Result<Vec<Box<dyn RayPeer>>> {
    let mut peers: Vec<Box<dyn RayPeer>> = Vec::new();
    #[cfg(feature = "embree")]
    peers.push(Box::new(embree::Embree::new()?));
    #[cfg(feature = "obvhs")]
    peers.push(Box::new(obvhs::Obvhs::new()));
    Ok(peers)
}

/// The threads a peer traces on: every core the process may use.
pub fn threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Run `f` over `rays` and `hits` split into one contiguous share per thread (incoherent
/// batches have no order worth keeping per thread; camera batches keep their scanline
/// coherence within each share).
pub fn par_chunks(rays: &[Ray], hits: &mut [Hit], f: impl Fn(&[Ray], &mut [Hit]) + Sync) {
    assert_eq!(rays.len(), hits.len(), "one hit per ray");
    let per = rays.len().div_ceil(threads()).max(1);
    std::thread::scope(|s| {
        for (r, h) in rays.chunks(per).zip(hits.chunks_mut(per)) {
            let f = &f;
            s.spawn(move || f(r, h));
        }
    });
}

/// How two tracers' closest hits of the same rays agree. A ray agrees when both miss, or
/// both hit at distances within the tolerance (`|t_a - t_b| <= rel * max(t_a, t_b) + abs`):
/// a different triangle at the same distance is a tie (a shared edge or coplanar overlap),
/// not a disagreement, and is counted apart in `other_triangle`.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Agreement {
    pub rays: u64,
    pub agree: u64,
    pub both_miss: u64,
    pub same_triangle: u64,
    /// Both hit within the tolerance, on different triangles.
    pub other_triangle: u64,
    /// Only the first (gpurad) hit.
    pub only_first: u64,
    /// Only the second (the peer) hit.
    pub only_second: u64,
    /// Both hit, at distances outside the tolerance.
    pub t_differs: u64,
    pub rel_tol: f32,
    pub abs_tol: f32,
}

impl Agreement {
    pub fn fraction(&self) -> f64 {
        self.agree as f64 / self.rays.max(1) as f64
    }
}

/// Compare hit lists `a` and `b` of the same rays (see [`Agreement`]).
pub fn compare(a: &[Hit], b: &[Hit], rel_tol: f32, abs_tol: f32) -> Agreement {
    assert_eq!(a.len(), b.len(), "hits of the same rays");
    let mut g = Agreement {
        rays: a.len() as u64,
        rel_tol,
        abs_tol,
        ..Default::default()
    };
    for (x, y) in a.iter().zip(b) {
        match (x.tri == MISS, y.tri == MISS) {
            (true, true) => {
                g.both_miss += 1;
                g.agree += 1;
            }
            (false, true) => g.only_first += 1,
            (true, false) => g.only_second += 1,
            (false, false) => {
                if (x.t - y.t).abs() <= rel_tol * x.t.max(y.t) + abs_tol {
                    g.agree += 1;
                    if x.tri == y.tri {
                        g.same_triangle += 1;
                    } else {
                        g.other_triangle += 1;
                    }
                } else {
                    g.t_differs += 1;
                }
            }
        }
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hit(t: f32, tri: u32) -> Hit {
        Hit {
            t,
            tri,
            u: 0.0,
            v: 0.0,
        }
    }

    #[test]
    fn compare_counts_each_kind_of_agreement() {
        let a = [
            hit(0.0, MISS),
            hit(1.0, 3),
            hit(2.0, 4),
            hit(1.0, 5),
            hit(0.0, MISS),
            hit(1.0, 6),
        ];
        let b = [
            hit(0.0, MISS),
            hit(1.00001, 3),
            hit(2.0, 7),
            hit(0.0, MISS),
            hit(1.0, 1),
            hit(1.5, 6),
        ];
        let g = compare(&a, &b, 1e-4, 0.0);
        assert_eq!(
            (g.agree, g.both_miss, g.same_triangle, g.other_triangle),
            (3, 1, 1, 1)
        );
        assert_eq!((g.only_first, g.only_second, g.t_differs), (1, 1, 1));
    }

    #[test]
    fn par_chunks_covers_every_ray_once() {
        let rays: Vec<Ray> = (0..1001)
            .map(|i| Ray {
                origin: [i as f32, 0.0, 0.0],
                tmin: 0.0,
                dir: [1.0, 0.0, 0.0],
                tmax: 1.0,
            })
            .collect();
        let mut hits = vec![hit(0.0, MISS); rays.len()];
        par_chunks(&rays, &mut hits, |r, h| {
            for (r, h) in r.iter().zip(h) {
                h.tri = r.origin[0] as u32;
            }
        });
        assert!(hits.iter().enumerate().all(|(i, h)| h.tri == i as u32));
    }
}
