// The gap fill's parameters: wgsl/fill_gaps.wgsl and wgsl/coverage_check.wgsl.

// Keep in sync with src/solve/coverage.rs `FillParams`.
struct FillParams {
    num_probes: u32,
    num_sites: u32,
    // The grown radius over the probe's distance (> 1: the probe then lies inside, and so
    // do the points around it up to about the probes' spacing).
    reach: f32,
    // A radius grows to at most this many times its nominal value; a probe that would
    // need more stays a gap (counted in `tally[2]`).
    max_growth: f32,
}
