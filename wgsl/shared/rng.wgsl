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

// Sample r of m stratified on a grid of a x b cells over the unit square, a = floor(sqrt m),
// b = floor(m / a): sample r < a b takes cell r (column r % a, row r / a) jittered by the
// uniforms u; the other m - a b samples are u as they are. Each cell holds 1/(a b) of the
// square and each sample weighs 1/m, so averages stay unbiased while their variance falls
// (the gather rays, wgsl/gather.wgsl, and the environment's cosine rays,
// wgsl/environment_sample.wgsl).
fn grid_stratified(r: u32, m: u32, u: vec2<f32>) -> vec2<f32> {
    let a = u32(floor(sqrt(f32(m) + 0.5)));
    let b = m / max(a, 1u);
    if r < a * b {
        return vec2<f32>((f32(r % a) + u.x) / f32(a), (f32(r / a) + u.y) / f32(b));
    }
    return u;
}

// Cosine-weighted direction around unit n from two uniforms (Malley's method).
fn cosine_direction(n: vec3<f32>, u1: f32, u2: f32) -> vec3<f32> {
    let r = sqrt(u1);
    let phi = 6.283185307179586 * u2;
    let t = onb(n);
    let z = sqrt(max(0.0, 1.0 - u1));
    return normalize(t[0] * (r * cos(phi)) + t[1] * (r * sin(phi)) + n * z);
}

// Correlated multi-jittered sampling (Kensler, "Correlated Multi-Jittered Sampling", Pixar
// technical memo 13-01, 2013): `permute` is the memo's hash-based permutation of 0 .. l - 1
// for pattern p, `cmj` sample s of the m x n pattern p. The m n samples are stratified on
// the m x n grid and, in each axis alone, in m n strata (an edge along either axis is
// resolved as by m n samples in one dimension); each sample alone is uniform over the
// square when p is random, so averages over the pattern stay unbiased.
fn cmj_permute(index: u32, l: u32, p: u32) -> u32 {
    var w = l - 1u;
    w = w | (w >> 1u);
    w = w | (w >> 2u);
    w = w | (w >> 4u);
    w = w | (w >> 8u);
    w = w | (w >> 16u);
    var i = index;
    loop {
        i = i ^ p;
        i = i * 0xe170893du;
        i = i ^ (p >> 16u);
        i = i ^ ((i & w) >> 4u);
        i = i ^ (p >> 8u);
        i = i * 0x0929eb3fu;
        i = i ^ (p >> 23u);
        i = i ^ ((i & w) >> 1u);
        i = i * (1u | (p >> 27u));
        i = i * 0x6935fa69u;
        i = i ^ ((i & w) >> 11u);
        i = i * 0x74dcb303u;
        i = i ^ ((i & w) >> 2u);
        i = i * 0x9e501cc3u;
        i = i ^ ((i & w) >> 2u);
        i = i * 0xc860a3dfu;
        i = i & w;
        i = i ^ (i >> 5u);
        if i < l {
            break;
        }
    }
    return (i + p) % l;
}

fn cmj_rand(index: u32, p: u32) -> f32 {
    var i = index ^ p;
    i = i ^ (i >> 17u);
    i = i ^ (i >> 10u);
    i = i * 0xb36534e5u;
    i = i ^ (i >> 12u);
    i = i ^ (i >> 21u);
    i = i * 0x93fc4795u;
    i = i ^ 0xdf6e307fu;
    i = i ^ (i >> 17u);
    i = i * (1u | (p >> 18u));
    // The top 24 bits: in [0, 1) exactly, as rand01.
    return f32(i >> 8u) * (1.0 / 16777216.0);
}

fn cmj(s: u32, m: u32, n: u32, p: u32) -> vec2<f32> {
    let sx = cmj_permute(s % m, m, p * 0xa511e9b3u);
    let sy = cmj_permute(s / m, n, p * 0x63d83595u);
    let jx = cmj_rand(s, p * 0xa399d265u);
    let jy = cmj_rand(s, p * 0x711ad6a5u);
    return vec2<f32>((f32(s % m) + (f32(sy) + jx) / f32(n)) / f32(m),
                     (f32(s / m) + (f32(sx) + jy) / f32(m)) / f32(n));
}
