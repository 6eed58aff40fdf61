// The squared distance from a point to a box: the bound of the nearest-site walks over the
// point trees (wgsl/radii.wgsl, wgsl/poisson.wgsl, wgsl/fill_gaps.wgsl `fill_main`).

// Squared distance from p to the box (0 inside).
fn box_dist2(bmin: vec3<f32>, bmax: vec3<f32>, p: vec3<f32>) -> f32 {
    let d = max(max(bmin - p, p - bmax), vec3<f32>(0.0));
    return dot(d, d);
}
