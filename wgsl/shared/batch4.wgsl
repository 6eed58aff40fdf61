// Four consecutive rays of a batch for one walk of wgsl/shared/traverse4.wgsl
// (wgsl/trace_closest.wgsl `closest4_main`, wgsl/trace_any.wgsl `any4_main`). It reads the
// including file's `rays` (its batch: arrayLength(&rays) rays), so only those files include it.

// Rays i .. i + 3 of the batch of n; past its end, a ray that meets nothing (tmin above
// tmax), so a short last packet walks as its real rays alone would.
fn batch_rays4(i: u32, n: u32) -> array<Ray, 4> {
    let none = Ray(rays[i].origin, 1.0, rays[i].dir, 0.0);
    var r = array<Ray, 4>(rays[i], none, none, none);
    if i + 3u < n {
        r[1] = rays[i + 1u];
        r[2] = rays[i + 2u];
        r[3] = rays[i + 3u];
    } else if i + 2u < n {
        r[1] = rays[i + 1u];
        r[2] = rays[i + 2u];
    } else if i + 1u < n {
        r[1] = rays[i + 1u];
    }
    return r;
}

// The packet of `batch_rays4` and the four rays' tmax.
fn batch_packet4(r: array<Ray, 4>) -> Packet4 {
    return packet4(r[0], r[1], r[2], r[3]);
}

fn batch_tmax4(r: array<Ray, 4>) -> vec4<f32> {
    return vec4<f32>(r[0].tmax, r[1].tmax, r[2].tmax, r[3].tmax);
}
