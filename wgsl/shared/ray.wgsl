// Ray and hit records, and self-intersection-free ray origins.
// Keep in sync with src/trace.rs (`Ray`, `Hit`, `Surface`).

// 32 bytes. Hits are accepted for tmin < t < tmax.
struct Ray {
    origin: vec3<f32>,
    tmin: f32,
    dir: vec3<f32>,
    tmax: f32,
}

// 16 bytes. `tri` is the scene's triangle index, INVALID (0xffffffff) for a miss; (u, v) are
// the barycentrics of corners 1 and 2 (corner 0 has 1 - u - v).
struct Hit {
    t: f32,
    tri: u32,
    u: f32,
    v: f32,
}

// 16 bytes: the shading normal at a hit (wgsl/hit_surface.wgsl) and its material. For a
// miss: normal 0, material INVALID.
struct Surface {
    normal: vec3<f32>,
    material: u32,
}

// Move a surface point off its surface along the geometric normal `n` (pointing to the side
// the new ray leaves from) by a few ULPs of the position, so the new ray cannot hit the
// surface it starts on. Wachter and Binder, "A Fast and Robust Method for Avoiding
// Self-Intersection", Ray Tracing Gems (2019), ch. 6: integer ULP offsets far from the origin,
// a small float offset near it. The offset is a few ULPs of p itself, so p must carry no
// more error than that: take it from the hit's barycentrics (as wgsl/centroids.wgsl and
// wgsl/hit_sites.wgsl do), not as origin + t dir, whose error is an ULP of the ray's length.
fn offset_ray_origin(p: vec3<f32>, n: vec3<f32>) -> vec3<f32> {
    let origin = 1.0 / 32.0;
    let float_scale = 1.0 / 65536.0;
    let int_scale = 256.0;
    let of_i = vec3<i32>(int_scale * n);
    let pi = vec3<f32>(
        bitcast<f32>(bitcast<i32>(p.x) + select(of_i.x, -of_i.x, p.x < 0.0)),
        bitcast<f32>(bitcast<i32>(p.y) + select(of_i.y, -of_i.y, p.y < 0.0)),
        bitcast<f32>(bitcast<i32>(p.z) + select(of_i.z, -of_i.z, p.z < 0.0)),
    );
    return vec3<f32>(
        select(pi.x, p.x + float_scale * n.x, abs(p.x) < origin),
        select(pi.y, p.y + float_scale * n.y, abs(p.y) < origin),
        select(pi.z, p.z + float_scale * n.z, abs(p.z) < origin),
    );
}
