// One camera sample's contribution to the image, the same arithmetic in every stage that adds
// one (wgsl/render_basis.wgsl, wgsl/emission_sample.wgsl), so their images agree bit for bit.
// A stage that includes this file declares `image: array<vec4<f32>>` (read_write): radiance
// (rgb) and the fraction of samples that were coverage gaps (w).

// Add value * weight at pixel i, or overwrite it with that for the first sample (first != 0).
fn add_sample(i: u32, value: vec4<f32>, weight: f32, first: u32) {
    let add = value * weight;
    if first != 0u {
        image[i] = add;
    } else {
        image[i] = image[i] + add;
    }
}
