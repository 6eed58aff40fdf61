//! How far apart two renders of the same scene are (bench/compare_adapters.sh: a real
//! GPU's EXR against lavapipe's, and one adapter's two runs), as one line of JSON:
//!
//! ```sh
//! cargo run --release --example exr_diff -- A.exr B.exr
//! ```
//!
//! `identical`: the files' bytes are equal (the reliability issue's "bit-identical EXR");
//! `max_abs` the largest channel difference and `max_rel_peak` that over B's peak channel;
//! `rmse_rel_mean` the RMSE over pixels and channels over B's mean (the metric of
//! BENCHMARKS.md's path-tracer comparison); `over_1pct_peak` the pixels with a channel
//! more than 1 % of the peak apart.

use anyhow::{Context, Result, bail};

fn read(path: &str) -> Result<image::Rgb32FImage> {
    Ok(image::open(path)
        .with_context(|| format!("{path}: not an image this build reads"))?
        .to_rgb32f())
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [a_path, b_path] = args.as_slice() else {
        bail!("usage: exr_diff A.exr B.exr");
    };
    let identical = std::fs::read(a_path)? == std::fs::read(b_path)?;
    let (a, b) = (read(a_path)?, read(b_path)?);
    if a.dimensions() != b.dimensions() {
        bail!(
            "{a_path} is {:?} and {b_path} is {:?}: not the same size",
            a.dimensions(),
            b.dimensions()
        );
    }
    let (mut max_abs, mut sum2, mut peak, mut sum_b, mut over) = (0f64, 0f64, 0f64, 0f64, 0u64);
    for q in b.pixels() {
        for c in 0..3 {
            peak = peak.max(q.0[c] as f64);
        }
    }
    for (p, q) in a.pixels().zip(b.pixels()) {
        let mut far = false;
        for c in 0..3 {
            let (x, y) = (p.0[c] as f64, q.0[c] as f64);
            if !x.is_finite() || !y.is_finite() {
                bail!("{a_path} / {b_path}: a channel that is not finite");
            }
            let d = (x - y).abs();
            max_abs = max_abs.max(d);
            sum2 += d * d;
            sum_b += y;
            far |= d > 0.01 * peak;
        }
        over += far as u64;
    }
    let values = 3.0 * (a.width() as f64) * (a.height() as f64);
    let mean_b = sum_b / values;
    println!(
        "{{\"a\": {a_path:?}, \"b\": {b_path:?}, \"identical\": {identical}, \"max_abs\": {max_abs:.6e}, \"max_rel_peak\": {:.6e}, \"rmse_rel_mean\": {:.6e}, \"over_1pct_peak\": {over}, \"pixels\": {}}}",
        max_abs / peak.max(f64::MIN_POSITIVE),
        (sum2 / values).sqrt() / mean_b.max(f64::MIN_POSITIVE),
        a.width() as u64 * a.height() as u64
    );
    Ok(())
}
