//! The obvhs crate (0.4) as a peer ray tracer (`--features obvhs`): its CWBVH (eight-wide
//! compressed BVH of Ylitie et al. 2017, built by PLOC with its `medium_build` preset,
//! "about Embree's build time with faster traversal") and its CPU traversal, which tests
//! four child boxes at a time with SIMD. obvhs traverses one ray per call on the calling
//! thread; gpurad splits each batch over every core ([`super::par_chunks`]). Its builder
//! runs on one thread here (its `parallel` feature would add rayon to the dependencies).

use super::{RayPeer, par_chunks};
use crate::Result;
use crate::trace::{Hit, MISS, Ray};
use glam034::Vec3A;
use obvhs::cwbvh::CwBvh;
use obvhs::cwbvh::builder::build_cwbvh_from_tris;
use obvhs::ray::RayHit;
use obvhs::rt_triangle::RtTriangle;
use obvhs::triangle::Triangle;
use std::time::Duration;

#[derive(Default)]
pub struct Obvhs {
    /// The tree and its triangles in the tree's primitive order (one fetch per leaf
    /// primitive, as obvhs's own examples lay them out).
    built: Option<(CwBvh, Vec<RtTriangle>)>,
}

impl Obvhs {
    pub fn new() -> Obvhs {
        Obvhs::default()
    }
}

impl RayPeer for Obvhs {
    fn name(&self) -> String {
        format!(
            "obvhs 0.4 (CWBVH, medium_build, {} threads)",
            super::threads()
        )
    }

    fn build(&mut self, positions: &[f32]) -> Result<()> {
        let v = |i: usize| Vec3A::new(positions[i], positions[i + 1], positions[i + 2]);
        let tris: Vec<Triangle> = (0..positions.len() / 9)
            .map(|t| Triangle {
                v0: v(9 * t),
                v1: v(9 * t + 3),
                v2: v(9 * t + 6),
            })
            .collect();
        let bvh = build_cwbvh_from_tris(
            &tris,
            obvhs::BvhBuildParams::medium_build(),
            &mut Duration::default(),
        );
        let ordered = bvh
            .primitive_indices
            .iter()
            .map(|&i| RtTriangle::from(&tris[i as usize]))
            .collect();
        self.built = Some((bvh, ordered));
        Ok(())
    }

    fn closest(&self, rays: &[Ray], hits: &mut [Hit]) {
        let miss = Hit {
            t: 0.0,
            tri: MISS,
            u: 0.0,
            v: 0.0,
        };
        let Some((bvh, tris)) = &self.built else {
            hits.fill(miss);
            return;
        };
        par_chunks(rays, hits, |rays, hits| {
            for (r, h) in rays.iter().zip(hits) {
                let ray = obvhs::ray::Ray::new(
                    Vec3A::from_array(r.origin),
                    Vec3A::from_array(r.dir),
                    r.tmin,
                    r.tmax,
                );
                let mut hit = RayHit::none();
                *h = if bvh.ray_traverse(ray, &mut hit, |ray, id| tris[id].intersect(ray)) {
                    Hit {
                        t: hit.t,
                        tri: bvh.primitive_indices[hit.primitive_id as usize],
                        // obvhs returns distances only; gpurad's comparison uses t and
                        // the triangle.
                        u: 0.0,
                        v: 0.0,
                    }
                } else {
                    miss
                };
            }
        });
    }
}
