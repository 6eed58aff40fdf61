//! Texture decoding (PNG and JPEG to RGBA8), sampler settings and KHR_texture_transform.
//!
//! Texels stay sRGB-encoded as stored: the shader decodes them, so a linear-space filter or
//! resample never happens on the CPU. Image headers are checked against a size limit before any
//! pixel memory is allocated, so a 40-byte PNG that claims to be 100k x 100k is refused cheaply,
//! and so is a small file claiming more pixels than its bytes can encode (see `max_pixels`).

use super::Wrap;
use gltf::json::{
    self,
    texture::{MagFilter, WrappingMode},
    validation::Checked,
};
use image::{ImageFormat, ImageReader, Limits};
use std::io::Cursor;

/// Largest accepted image side, in pixels (the common GPU 2D texture limit).
pub(crate) const MAX_IMAGE_SIDE: u32 = 16384;

/// Images up to this many pixels (4 MiB as RGBA8) are decoded whatever their encoded size.
const SMALL_IMAGE_PIXELS: u64 = 1 << 20;

/// The most pixels `len` encoded bytes of `format` can describe, with a factor of 2 to spare
/// (and never less than SMALL_IMAGE_PIXELS). A baseline or progressive JPEG spends at least
/// one bit on every 8 x 8 block (its DC code), so at most 512 pixels per byte; PNG's deflate
/// expands at most 1032-fold and 1-bit rows pack 8 pixels per byte, so at most 8256. A header
/// claiming more is a truncated or forged file, and decoders do not always stop at the end
/// of the data: a 140-byte JPEG claiming 16384 x 16384 (1 GiB as RGBA) with no scan data
/// kept the JPEG decoder busy for 7 to 17 s (found by tests/mutation.rs). The environment's
/// maps (src/scene/environment.rs): a Radiance HDR scanline's run-length code spends at
/// least 2 bytes on 127 pixels of each of its 4 channels, so at most about 16 pixels per
/// byte; OpenEXR's strongest codec, deflate, expands at most 1032-fold on pixels of at least
/// 3 halves (6 bytes), so at most 172.
pub(crate) fn max_pixels(format: ImageFormat, len: usize) -> u64 {
    let per_byte: u64 = match format {
        ImageFormat::Jpeg => 2 * 512,
        ImageFormat::Hdr => 2 * 16,
        ImageFormat::OpenExr => 2 * 172,
        _ => 2 * 8256,
    };
    (len as u64)
        .saturating_mul(per_byte)
        .max(SMALL_IMAGE_PIXELS)
}

/// A decoded image: RGBA8, row-major from the top-left.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct DecodedImage {
    pub width: u32,
    pub height: u32,
    pub rgba8: Vec<u8>,
}

/// Why an image was not decoded.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum ImageProblem {
    /// A format gpurad does not decode (KTX2, WebP, ...): skip the texture, keep the factor.
    Unsupported(String),
    /// A PNG/JPEG that is broken or too large: the file is refused.
    Invalid(String),
}

/// What the first bytes of an image say it is.
fn sniff(bytes: &[u8]) -> Result<ImageFormat, String> {
    const KTX2_MAGIC: &[u8] = b"\xABKTX 20\xBB\r\n\x1A\n";
    if bytes.starts_with(KTX2_MAGIC) {
        return Err("KTX2".into());
    }
    match image::guess_format(bytes) {
        Ok(f @ (ImageFormat::Png | ImageFormat::Jpeg)) => Ok(f),
        Ok(other) => Err(format!("{other:?}")),
        Err(_) => Err("unrecognised".into()),
    }
}

/// Decodes a PNG or JPEG to RGBA8. `mime` (from the glTF) only improves the message for
/// formats gpurad skips; the bytes themselves decide the format.
pub(crate) fn decode_image(bytes: &[u8], mime: Option<&str>) -> Result<DecodedImage, ImageProblem> {
    let format = sniff(bytes).map_err(|name| {
        ImageProblem::Unsupported(match mime {
            Some(m) if !m.is_empty() => format!("{name} image data ({m})"),
            _ => format!("{name} image data"),
        })
    })?;

    // Header first: refuse absurd dimensions before the decoder allocates anything.
    let (width, height) = ImageReader::with_format(Cursor::new(bytes), format)
        .into_dimensions()
        .map_err(|e| ImageProblem::Invalid(format!("{format:?} header unreadable: {e}")))?;
    if width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
        return Err(ImageProblem::Invalid(format!(
            "{width}x{height} pixels exceeds the {MAX_IMAGE_SIDE}x{MAX_IMAGE_SIDE} limit"
        )));
    }
    if width == 0 || height == 0 {
        return Err(ImageProblem::Invalid(format!(
            "{width}x{height} image is empty"
        )));
    }
    let pixels = u64::from(width) * u64::from(height);
    let most = max_pixels(format, bytes.len());
    if pixels > most {
        return Err(ImageProblem::Invalid(format!(
            "{width}x{height} pixels is more than {} bytes of {format:?} can encode (at most {most} pixels); the image is truncated or forged",
            bytes.len()
        )));
    }

    let mut reader = ImageReader::with_format(Cursor::new(bytes), format);
    let mut limits = Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    // A 16-bit RGBA PNG at the size limit needs 2 GiB; the default 512 MiB cap is too low.
    limits.max_alloc = Some(u64::from(MAX_IMAGE_SIDE).pow(2) * 8 + (256 << 20));
    reader.limits(limits);
    let img = reader
        .decode()
        .map_err(|e| ImageProblem::Invalid(format!("{format:?} decode failed: {e}")))?;
    let rgba = img.into_rgba8();
    Ok(DecodedImage {
        width: rgba.width(),
        height: rgba.height(),
        rgba8: rgba.into_raw(),
    })
}

/// (wrapS, wrapT, nearest magnification) of `samplers[index]`; glTF defaults when absent.
pub(crate) fn sampler_params(root: &json::Root, index: Option<usize>) -> (Wrap, Wrap, bool) {
    let Some(s) = index.and_then(|i| root.samplers.get(i)) else {
        return (Wrap::Repeat, Wrap::Repeat, false);
    };
    let wrap = |w: &Checked<WrappingMode>| match w {
        Checked::Valid(WrappingMode::ClampToEdge) => Wrap::ClampToEdge,
        Checked::Valid(WrappingMode::MirroredRepeat) => Wrap::MirroredRepeat,
        _ => Wrap::Repeat,
    };
    let nearest = matches!(s.mag_filter, Some(Checked::Valid(MagFilter::Nearest)));
    (wrap(&s.wrap_s), wrap(&s.wrap_t), nearest)
}

/// The identity UV transform.
pub(crate) const IDENTITY_UV: [[f32; 3]; 2] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];

/// KHR_texture_transform as a 2x3 affine matrix (rows), uv' = m * (u, v, 1).
///
/// The extension spec composes uv' = T * R * S * uv with T = translate(offset),
/// S = diag(scale) and R with rows [[cos r, sin r], [-sin r, cos r]] (the reading the Khronos
/// sample viewer, three.js and CesiumJS agree on; UV v points down the image).
pub(crate) fn transform_matrix(offset: [f32; 2], rotation: f32, scale: [f32; 2]) -> [[f32; 3]; 2] {
    let (s, c) = rotation.sin_cos();
    [
        [c * scale[0], s * scale[1], offset[0]],
        [-s * scale[0], c * scale[1], offset[1]],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn apply(m: [[f32; 3]; 2], uv: [f32; 2]) -> [f32; 2] {
        [
            m[0][0] * uv[0] + m[0][1] * uv[1] + m[0][2],
            m[1][0] * uv[0] + m[1][1] * uv[1] + m[1][2],
        ]
    }

    fn close(a: [f32; 2], b: [f32; 2]) -> bool {
        (a[0] - b[0]).abs() < 1e-6 && (a[1] - b[1]).abs() < 1e-6
    }

    #[test]
    fn identity_transform() {
        assert_eq!(transform_matrix([0.0, 0.0], 0.0, [1.0, 1.0]), IDENTITY_UV);
    }

    #[test]
    fn transform_is_translate_rotate_scale() {
        // Scale first, then rotate by +90 degrees ([[0,1],[-1,0]]), then offset.
        let m = transform_matrix([0.5, 0.25], std::f32::consts::FRAC_PI_2, [2.0, 3.0]);
        // uv (1,0): scaled (2,0), rotated (0,-2), offset (0.5,-1.75).
        assert!(close(apply(m, [1.0, 0.0]), [0.5, -1.75]));
        // uv (0,1): scaled (0,3), rotated (3,0), offset (3.5,0.25).
        assert!(close(apply(m, [0.0, 1.0]), [3.5, 0.25]));
    }

    #[test]
    fn transform_matches_matrix_product() {
        // T * R * S built as full 3x3 matrices (glam is column-major: R's columns are
        // (cos, -sin) and (sin, cos), i.e. rows [[cos, sin], [-sin, cos]]), multiplied out.
        let (o, r, s) = ([0.1f32, 0.2], 0.3f32, [1.5f32, 0.5]);
        let t = glam::Mat3::from_cols_array(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, o[0], o[1], 1.0]);
        let rot = glam::Mat3::from_cols_array(&[
            r.cos(),
            -r.sin(),
            0.0,
            r.sin(),
            r.cos(),
            0.0,
            0.0,
            0.0,
            1.0,
        ]);
        let sc = glam::Mat3::from_diagonal(glam::Vec3::new(s[0], s[1], 1.0));
        let reference = t * rot * sc;
        let m = transform_matrix(o, r, s);
        for uv in [[0.0, 0.0], [1.0, 0.0], [0.3, 0.7]] {
            let want = reference * glam::Vec3::new(uv[0], uv[1], 1.0);
            assert!(close(apply(m, uv), [want.x, want.y]));
        }
    }

    #[test]
    fn decodes_png_to_rgba8() {
        let img = image::RgbImage::from_pixel(3, 2, image::Rgb([10, 20, 30]));
        let mut png = Vec::new();
        img.write_to(&mut Cursor::new(&mut png), ImageFormat::Png)
            .unwrap();
        let d = decode_image(&png, Some("image/png")).unwrap();
        assert_eq!((d.width, d.height), (3, 2));
        assert_eq!(&d.rgba8[..4], &[10, 20, 30, 255]);
    }

    #[test]
    fn oversized_header_refused_before_decoding() {
        // A PNG signature + IHDR claiming 20000 x 20000, and no pixel data at all.
        let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
        let mut ihdr = b"IHDR".to_vec();
        ihdr.extend(20000u32.to_be_bytes());
        ihdr.extend(20000u32.to_be_bytes());
        ihdr.extend([8, 6, 0, 0, 0]);
        png.extend(13u32.to_be_bytes());
        png.extend(&ihdr);
        // CRC over type + data (the decoder checks it).
        png.extend(crc32(&ihdr).to_be_bytes());
        // The header is complete once the first IDAT starts; its (absent) data never matters.
        png.extend(0u32.to_be_bytes());
        png.extend(b"IDAT");
        png.extend(crc32(b"IDAT").to_be_bytes());
        match decode_image(&png, None) {
            Err(ImageProblem::Invalid(m)) => assert!(m.contains("20000x20000"), "{m}"),
            other => panic!("expected a size refusal, got {other:?}"),
        }
    }

    #[test]
    fn header_claiming_more_pixels_than_the_data_holds_is_refused() {
        // 2048 x 2048 (4 Mpx) in a 60-byte PNG: within the side limit, but no PNG this small
        // can hold that many pixels.
        let img = image::GrayImage::from_pixel(2048, 2048, image::Luma([7]));
        let mut png = Vec::new();
        img.write_to(&mut Cursor::new(&mut png), ImageFormat::Png)
            .unwrap();
        // The real file is fine (flat images compress well, but not past the bound)...
        assert!(
            png.len() as u64 * 2 * 8256 >= 2048 * 2048,
            "{} bytes",
            png.len()
        );
        assert_eq!(decode_image(&png, None).map(|d| d.width), Ok(2048));
        // ...its first 60 bytes (the header and a stub of data) are not.
        match decode_image(&png[..60], None) {
            Err(ImageProblem::Invalid(m)) => assert!(m.contains("truncated or forged"), "{m}"),
            other => panic!("expected a refusal, got {:?}", other.map(|d| d.width)),
        }
        assert_eq!(max_pixels(ImageFormat::Jpeg, 1), SMALL_IMAGE_PIXELS);
        assert_eq!(max_pixels(ImageFormat::Jpeg, 1 << 20), 1 << 30);
    }

    #[test]
    fn ktx2_and_webp_are_unsupported_not_errors() {
        let ktx2 = b"\xABKTX 20\xBB\r\n\x1A\n\0\0\0\0".to_vec();
        assert!(
            matches!(decode_image(&ktx2, Some("image/ktx2")), Err(ImageProblem::Unsupported(m)) if m.contains("KTX2"))
        );
        let webp = b"RIFF\x10\0\0\0WEBPVP8 ".to_vec();
        assert!(matches!(
            decode_image(&webp, None),
            Err(ImageProblem::Unsupported(_))
        ));
    }

    #[test]
    fn broken_png_is_invalid() {
        let png = b"\x89PNG\r\n\x1a\n\0\0\0\x0dIHDR".to_vec();
        assert!(matches!(
            decode_image(&png, None),
            Err(ImageProblem::Invalid(_))
        ));
    }

    fn crc32(data: &[u8]) -> u32 {
        let mut crc = 0xFFFF_FFFFu32;
        for &b in data {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 != 0 {
                    (crc >> 1) ^ 0xEDB8_8320
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }
}
