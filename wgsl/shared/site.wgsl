// A site of the meshless basis (method.md M2, M3): a surface point with its normal and the
// material there. Keep in sync with src/solve/centroids.rs `Site` (80 bytes).
struct Site {
    position: vec3<f32>,
    // Scene triangle the site lies on.
    tri: u32,
    // Unit shading normal of the face the site is on.
    normal: vec3<f32>,
    // 0: the triangle's front face, 1: its back face (double-sided materials).
    face: u32,
    albedo: vec3<f32>,
    // The basis group (src/solve/bases.rs `BasisGroups`): the material's index + 1, or 0
    // for a site that belongs to every group (`--basis-groups none`, a host-built query, a
    // transfer file from before groups).
    group: u32,
    // Emitted radiance L_e (E = pi L_e, method.md M1).
    emission: vec3<f32>,
    pad1: u32,
    // Barycentrics (u, v) of corners 1 and 2.
    bary: vec2<f32>,
    pad2: u32,
    pad3: u32,
}

// The site's barycentrics on its triangle, all three.
fn site_barycentrics(s: Site) -> vec3<f32> {
    return vec3<f32>(1.0 - s.bary.x - s.bary.y, s.bary.x, s.bary.y);
}
