// Mother functions and raw element weights of the three bases (method.md M4), with the
// normal-sensitive site distance of M2. Keep the basis numbering in sync with
// src/solve/bases.rs `Basis`.

const BASIS_LEHTINEN: u32 = 0u;
const BASIS_GAUSSIAN: u32 = 1u;
const BASIS_SHEPARD: u32 = 2u;
const INF_DISTANCE: f32 = 3.402823e38;

// Gaussian G(r) = exp(-r^2 / 2), taken as 0 for r > 4.
fn mother_gaussian(r: f32) -> f32 {
    return select(0.0, exp(-0.5 * r * r), r <= 4.0);
}

// Spline K(r) = 2 r^3 - 3 r^2 + 1 for r <= 1, else 0.
fn mother_spline(r: f32) -> f32 {
    return select(0.0, (2.0 * r - 3.0) * r * r + 1.0, r < 1.0);
}

// ||p, q|| = |p. - q.| / max(0, p-> . q->); INF_DISTANCE when the normals are 90 degrees or
// more apart.
fn site_distance(p: vec3<f32>, np: vec3<f32>, q: vec3<f32>, nq: vec3<f32>) -> f32 {
    let c = dot(np, nq);
    if c <= 0.0 {
        return INF_DISTANCE;
    }
    return length(p - q) / c;
}

// Whether an element of group `element` counts at a point of group `point` in the first
// place (src/solve/bases.rs `BasisGroups`): the same material, or either ungrouped (0). The
// basis at a point uses the elements that count where any of them covers it, else all of
// them, so a layer (a light quad under a ceiling, a rug on a floor) does not mix with the
// surface beside it, and a point no element of its own covers still gets a value.
fn same_group(point: u32, element: u32) -> bool {
    return point == element || point == 0u || element == 0u;
}

// The raw (unnormalised) weight of element k at point p with normal n:
// Lehtinen psi_L = K(|p - p_k| / alpha-dot_k) max(0, n . n_k); Gaussian G(||p, p_k|| / alpha_k);
// Shepard 1 / ||p, p_k||^2 (INF_DISTANCE where p is the centroid itself: the caller handles
// interpolation).
fn raw_weight(basis: u32, p: vec3<f32>, n: vec3<f32>, pk: vec3<f32>, nk: vec3<f32>,
              alpha: f32, alpha_dot: f32) -> f32 {
    if basis == BASIS_LEHTINEN {
        return mother_spline(length(p - pk) / alpha_dot) * max(0.0, dot(n, nk));
    }
    let sd = site_distance(p, n, pk, nk);
    if sd >= INF_DISTANCE {
        return 0.0;
    }
    if basis == BASIS_GAUSSIAN {
        return mother_gaussian(sd / alpha);
    }
    if sd == 0.0 {
        return INF_DISTANCE;
    }
    return 1.0 / (sd * sd);
}
