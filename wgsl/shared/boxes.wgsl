// Point-against-box tests of the walks over point and support trees: whether a support's
// box holds a point (wgsl/shared/bvh_walk.wgsl `children_holding`, the step of the support
// walks of wgsl/basis_eval.wgsl, wgsl/render_basis.wgsl and wgsl/fill_gaps.wgsl
// `check_main`) and the squared distance from a point to a box, the bound of the
// nearest-site walks (wgsl/radii.wgsl, wgsl/poisson.wgsl, wgsl/fill_gaps.wgsl `fill_main`).

fn point_in_box(p: vec3<f32>, lo: vec3<f32>, hi: vec3<f32>) -> bool {
    return all(p >= lo) && all(p <= hi);
}

// Squared distance from p to the box (0 inside).
fn box_dist2(bmin: vec3<f32>, bmax: vec3<f32>, p: vec3<f32>) -> f32 {
    let d = max(max(bmin - p, p - bmax), vec3<f32>(0.0));
    return dot(d, d);
}
