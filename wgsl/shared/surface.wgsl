// The interpolated unit shading normal at a hit (the first corner's where the interpolation
// vanishes). A stage that includes this file declares `normals: array<f32>`: 9 floats per
// triangle, the shading normals of corners 0, 1, 2 (scene order).

fn shading_normal(h: Hit) -> vec3<f32> {
    let b = h.tri * 9u;
    let n0 = vec3<f32>(normals[b], normals[b + 1u], normals[b + 2u]);
    let n1 = vec3<f32>(normals[b + 3u], normals[b + 4u], normals[b + 5u]);
    let n2 = vec3<f32>(normals[b + 6u], normals[b + 7u], normals[b + 8u]);
    let n = n0 * (1.0 - h.u - h.v) + n1 * h.u + n2 * h.v;
    let len = length(n);
    return select(n0, n / len, len > 0.0);
}
