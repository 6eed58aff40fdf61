// Luminance (Rec. 709 weights) of a linear RGB colour, negatives taken as 0: the emitters'
// power (wgsl/emitter_power.wgsl, wgsl/nee.wgsl) and the environment map's texel weights
// (wgsl/environment_weights.wgsl) that light sampling draws by.

fn luminance(c: vec3<f32>) -> f32 {
    return dot(max(c, vec3<f32>(0.0)), vec3<f32>(0.2126, 0.7152, 0.0722));
}
