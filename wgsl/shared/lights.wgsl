// KHR_lights_punctual lights and the irradiance they give a surface point (method.md M1):
// directional intensity is irradiance at normal incidence; point and spot intensity is
// radiant intensity I, irradiance I cos(theta) / d^2, with the extension's range window
// and spot cone falloff. Keep `GpuLight` in sync with src/solve/emission.rs.

const LIGHT_DIRECTIONAL: u32 = 0u;
const LIGHT_POINT: u32 = 1u;
const LIGHT_SPOT: u32 = 2u;

struct GpuLight {
    position: vec3<f32>,
    kind: u32,
    // Unit direction the light points along (directional and spot).
    direction: vec3<f32>,
    // 0 for an infinite range.
    range: f32,
    // Colour x intensity.
    intensity: vec3<f32>,
    cos_inner: f32,
    cos_outer: f32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

// Unit vector from p towards the light, the distance to it (F32 max for directional), and
// the irradiance at normal incidence, as (dir, dist, E). E is 0 outside range or cone.
struct LightSample {
    dir: vec3<f32>,
    dist: f32,
    irradiance: vec3<f32>,
}

fn sample_light(l: GpuLight, p: vec3<f32>) -> LightSample {
    if l.kind == LIGHT_DIRECTIONAL {
        return LightSample(-l.direction, 3.402823e38, l.intensity);
    }
    let v = l.position - p;
    let d2 = max(dot(v, v), 1e-20);
    let d = sqrt(d2);
    let dir = v / d;
    var e = l.intensity / d2;
    if l.range > 0.0 {
        // KHR_lights_punctual's recommended window: clamp(1 - (d / range)^4, 0, 1)^2.
        let r = d / l.range;
        let w = clamp(1.0 - r * r * r * r, 0.0, 1.0);
        e = e * (w * w);
    }
    if l.kind == LIGHT_SPOT {
        let cd = dot(l.direction, -dir);
        let t = clamp((cd - l.cos_outer) / max(l.cos_inner - l.cos_outer, 1e-4), 0.0, 1.0);
        e = e * (t * t);
    }
    return LightSample(dir, d, e);
}
