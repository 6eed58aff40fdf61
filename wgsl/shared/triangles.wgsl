// Reading the scene's triangles: 9 floats per triangle (corners v0, v1, v2), scene order
// (src/gpu_scene.rs). A stage that includes this file declares the binding
// `positions: array<f32>` itself, at the number its own list gives it.

fn tri_corner(tri: u32, corner: u32) -> vec3<f32> {
    let b = tri * 9u + corner * 3u;
    return vec3<f32>(positions[b], positions[b + 1u], positions[b + 2u]);
}

fn tri_corners(tri: u32) -> array<vec3<f32>, 3> {
    return array<vec3<f32>, 3>(tri_corner(tri, 0u), tri_corner(tri, 1u), tri_corner(tri, 2u));
}

fn tri_centroid(tri: u32) -> vec3<f32> {
    return (tri_corner(tri, 0u) + tri_corner(tri, 1u) + tri_corner(tri, 2u)) / 3.0;
}
