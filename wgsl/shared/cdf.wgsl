// Inverting a cumulative distribution by binary search: the first entry of `cdf` above u.
// A stage that includes this file declares `cdf: array<f32>` itself (the cumulative face
// area in wgsl/centroids.wgsl, the cumulative emitter power in wgsl/nee.wgsl).

fn cdf_find(u: f32, count: u32) -> u32 {
    var lo = 0u;
    var hi = count - 1u;
    while lo < hi {
        let mid = (lo + hi) / 2u;
        if cdf[mid] > u {
            hi = mid;
        } else {
            lo = mid + 1u;
        }
    }
    return lo;
}
