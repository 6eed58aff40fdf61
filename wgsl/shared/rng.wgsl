// Counter-based random numbers: PCG hash (Jarzynski and Olano, "Hash Functions for GPU
// Rendering", JCGT 2020). Stateless, so any thread can draw the k-th number of stream s.

fn pcg_hash(x: u32) -> u32 {
    let state = x * 747796405u + 2891336453u;
    let word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

// Uniform in [0, 1) with 24 bits.
fn rand01(seed: u32, stream: u32, k: u32) -> f32 {
    let h = pcg_hash(pcg_hash(pcg_hash(seed) ^ stream) + k);
    return f32(h >> 8u) * (1.0 / 16777216.0);
}

// An orthonormal basis around unit n (Duff et al., "Building an Orthonormal Basis,
// Revisited", JCGT 2017). Returns (tangent, bitangent).
fn onb(n: vec3<f32>) -> array<vec3<f32>, 2> {
    let s = select(-1.0, 1.0, n.z >= 0.0);
    let a = -1.0 / (s + n.z);
    let b = n.x * n.y * a;
    return array<vec3<f32>, 2>(
        vec3<f32>(1.0 + s * n.x * n.x * a, s * b, -s * n.x),
        vec3<f32>(b, s + n.y * n.y * a, -n.y),
    );
}

// Cosine-weighted direction around unit n from two uniforms (Malley's method).
fn cosine_direction(n: vec3<f32>, u1: f32, u2: f32) -> vec3<f32> {
    let r = sqrt(u1);
    let phi = 6.283185307179586 * u2;
    let t = onb(n);
    let z = sqrt(max(0.0, 1.0 - u1));
    return normalize(t[0] * (r * cos(phi)) + t[1] * (r * sin(phi)) + n * z);
}
