//! Output files: written to a temporary file beside the target and renamed into place, so a
//! failed or interrupted run leaves the old file or none, never a partial one.

use crate::{Error, Result};
use std::io::Write;
use std::path::Path;

pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, &mut |f| f.write_all(bytes))
}

/// [`write_atomic`] for output made piece by piece: `write` streams it into the temporary
/// file (buffered), which is renamed into place only when all of it was written.
pub fn write_atomic_with(
    path: &Path,
    write: &mut dyn FnMut(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let err = |m: String| Error::Output {
        path: path.to_path_buf(),
        message: m,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| err("not a file name".into()))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        write(&mut f)?;
        let f = f.into_inner().map_err(|e| e.into_error())?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(err(e.to_string()));
    }
    Ok(())
}

/// Write linear radiance as OpenEXR (RGB f32), atomically.
pub fn write_exr(path: &Path, width: u32, height: u32, radiance: &[[f32; 3]]) -> Result<()> {
    let err = |m: String| Error::Output {
        path: path.to_path_buf(),
        message: m,
    };
    let data: Vec<f32> = radiance.iter().flatten().copied().collect();
    let img = image::Rgb32FImage::from_raw(width, height, data)
        .ok_or_else(|| err("image size does not match its pixels".into()))?;
    let mut bytes = std::io::Cursor::new(Vec::new());
    image::DynamicImage::ImageRgb32F(img)
        .write_to(&mut bytes, image::ImageFormat::OpenExr)
        .map_err(|e| err(e.to_string()))?;
    write_atomic(path, &bytes.into_inner())
}

/// Luminance of linear Rec. 709 RGB.
pub fn luminance(c: [f32; 3]) -> f32 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

/// Automatic exposure: scale the log-average luminance of the lit pixels to 0.18 (Reinhard
/// et al. 2002's key value).
pub fn auto_exposure(radiance: &[[f32; 3]]) -> f32 {
    let lit: Vec<f32> = radiance
        .iter()
        .map(|&c| luminance(c))
        .filter(|&l| l > 0.0)
        .collect();
    if lit.is_empty() {
        return 1.0;
    }
    let log_avg = (lit.iter().map(|l| (l + 1e-6).ln()).sum::<f32>() / lit.len() as f32).exp();
    0.18 / log_avg
}

/// Linear [0, 1] (clamped) to 8-bit sRGB.
pub fn encode_srgb8(linear: f32) -> u8 {
    let y = linear.clamp(0.0, 1.0);
    let s = if y <= 0.0031308 {
        12.92 * y
    } else {
        1.055 * y.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5) as u8
}

/// The filmic curve (Narkowicz's ACES fit) of exposed linear radiance: the linear display
/// value in [0, 1] before sRGB encoding (what `gpurad bake` stores as COLOR_0).
pub fn filmic(x: f32) -> f32 {
    let (a, b, c, d, e) = (2.51, 0.03, 2.43, 0.59, 0.14);
    ((x * (a * x + b)) / (x * (c * x + d) + e)).clamp(0.0, 1.0)
}

/// A filmic curve (Narkowicz's ACES fit), then sRGB encoding, to 8 bits.
fn tonemap(x: f32) -> u8 {
    encode_srgb8(filmic(x))
}

/// Radiance as tonemapped 8-bit sRGB (RGB, row-major), as [`write_png`] writes it; pixels
/// flagged in `gaps` (coverage gaps) are magenta.
pub fn tonemap_rgb8(radiance: &[[f32; 3]], exposure: f32, gaps: &[f32]) -> Vec<u8> {
    let mut rgb = Vec::with_capacity(radiance.len() * 3);
    for (i, c) in radiance.iter().enumerate() {
        if gaps.get(i).is_some_and(|&g| g > 0.0) {
            rgb.extend([255, 0, 255]);
        } else {
            rgb.extend(c.map(|v| tonemap(v * exposure)));
        }
    }
    rgb
}

/// Write 8-bit RGB pixels (row-major from the top-left) as a PNG, atomically.
pub fn write_rgb8_png(path: &Path, width: u32, height: u32, rgb: Vec<u8>) -> Result<()> {
    let err = |m: String| Error::Output {
        path: path.to_path_buf(),
        message: m,
    };
    let img = image::RgbImage::from_raw(width, height, rgb)
        .ok_or_else(|| err("image size does not match its pixels".into()))?;
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png)
        .map_err(|e| err(e.to_string()))?;
    write_atomic(path, &bytes.into_inner())
}

/// Write radiance as a tonemapped sRGB PNG, atomically; pixels flagged in `gaps` (coverage
/// gaps) are magenta.
pub fn write_png(
    path: &Path,
    width: u32,
    height: u32,
    radiance: &[[f32; 3]],
    exposure: f32,
    gaps: &[f32],
) -> Result<()> {
    write_rgb8_png(path, width, height, tonemap_rgb8(radiance, exposure, gaps))
}
