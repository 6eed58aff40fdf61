// The environment's radiance in a direction (src/scene/environment.rs): light from
// infinitely far away, seen where a ray leaves the scene. A stage that includes this file
// declares `environment: EnvironmentParams` (uniform) and
// `environment_texels: array<vec4<f32>>` (storage, read; one placeholder texel without a
// map).

const ENVIRONMENT_NONE: u32 = 0u;
const ENVIRONMENT_UNIFORM: u32 = 1u;
const ENVIRONMENT_MAP: u32 = 2u;

// Keep in sync with src/gpu_scene.rs `EnvironmentParams` (48 bytes).
struct EnvironmentParams {
    // The radiance without a map, the map's multiplier with one (strength x colour).
    scale: vec3<f32>,
    kind: u32,
    width: u32,
    height: u32,
    // cos and sin of the turn about +Y (counter-clockwise seen from above).
    rot_cos: f32,
    rot_sin: f32,
    // Directions drawn per element by the map's texel weights
    // (wgsl/shared/environment_sampling.wgsl); 0: the cosine rays alone.
    samples: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

const ENV_PI: f32 = 3.141592653589793;

// Texel (x, y) of the map, x wrapped around the horizon, y clamped at the poles.
fn environment_texel(x: i32, y: i32) -> vec3<f32> {
    let w = i32(environment.width);
    let h = i32(environment.height);
    let xw = ((x % w) + w) % w;
    let yc = clamp(y, 0, h - 1);
    return environment_texels[u32(yc * w + xw)].xyz;
}

// The map's coordinates of world direction d (unit): u across from the -Z column at 0.5
// (+X at 0.75), v down from +Y at 0; after turning d back by the environment's rotation.
fn environment_uv(d: vec3<f32>) -> vec2<f32> {
    let x = environment.rot_cos * d.x - environment.rot_sin * d.z;
    let z = environment.rot_sin * d.x + environment.rot_cos * d.z;
    var u = 0.5;
    // atan2(0, 0) is undefined in SPIR-V: straight up or down the column does not matter.
    if abs(x) + abs(z) > 0.0 {
        u = 0.5 + atan2(x, -z) / (2.0 * ENV_PI);
    }
    let v = acos(clamp(d.y, -1.0, 1.0)) / ENV_PI;
    return vec2<f32>(u, v);
}

// The radiance that lights the scene from direction dir: the map's texel around it, read
// as it is (nearest), so that drawing directions by the texels' weights
// (wgsl/shared/environment_sampling.wgsl) has the radiance's own shape inside each texel
// and a small sun is drawn with nearly constant radiance over density. (Read bilinearly,
// a 2 x 2-texel sun spreads into 16 texels of falling radiance, and per-pixel estimates of
// one draw ranged over 0.06-3.3 of the truth.) The background is read bilinearly
// (`environment_radiance`); the two integrate to the same over the whole map (in u, v).
fn environment_texel_radiance(dir: vec3<f32>) -> vec3<f32> {
    if environment.kind == ENVIRONMENT_NONE {
        return vec3<f32>(0.0);
    }
    if environment.kind == ENVIRONMENT_UNIFORM {
        return environment.scale;
    }
    return environment.scale * environment_texels[environment_texel_index(normalize(dir))].xyz;
}

// The texel around unit direction d, row-major: the one whose radiance lights along d and
// whose weight the draws' density there takes (wgsl/shared/environment_sampling.wgsl);
// the two must read the same texel for the weights of multiple importance sampling to hold.
fn environment_texel_index(d: vec3<f32>) -> u32 {
    let uv = environment_uv(d);
    let x = min(u32(uv.x * f32(environment.width)), environment.width - 1u);
    let y = min(u32(uv.y * f32(environment.height)), environment.height - 1u);
    return y * environment.width + x;
}

// The radiance seen looking in direction dir, bilinear between texel centres: the image's
// background (wgsl/background.wgsl).
fn environment_radiance(dir: vec3<f32>) -> vec3<f32> {
    if environment.kind == ENVIRONMENT_NONE {
        return vec3<f32>(0.0);
    }
    if environment.kind == ENVIRONMENT_UNIFORM {
        return environment.scale;
    }
    // Bilinear between the four texel centres around the point.
    let uv = environment_uv(normalize(dir));
    let fx = uv.x * f32(environment.width) - 0.5;
    let fy = uv.y * f32(environment.height) - 0.5;
    let x0 = floor(fx);
    let y0 = floor(fy);
    let tx = fx - x0;
    let ty = fy - y0;
    let ix = i32(x0);
    let iy = i32(y0);
    let top = mix(environment_texel(ix, iy), environment_texel(ix + 1, iy), tx);
    let bottom = mix(environment_texel(ix, iy + 1), environment_texel(ix + 1, iy + 1), tx);
    return environment.scale * mix(top, bottom, ty);
}
