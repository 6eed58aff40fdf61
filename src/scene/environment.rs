//! The environment: light arriving from infinitely far away in every direction no surface
//! blocks (a sky, or an HDR photograph of one), for the many glTF files that carry no light
//! of their own. glTF 2.0 has no environment, so it comes from the command line
//! (`--environment`), not from the file.
//!
//! The solve sees it where the gather estimator's cosine rays miss the scene
//! (wgsl/gather_emission.wgsl: S_i = (1/M) sum over the misses of pi L_env(dir), the
//! irradiance the unoccluded part of the hemisphere brings) and, for a map, along
//! directions drawn by its brightness (src/solve/environment.rs), so the elements carry
//! its direct light and everything it scatters; the render estimates its direct light per
//! pixel and shows it behind the scene (wgsl/background.wgsl). Radiance is linear, in the
//! units of the scene's emission (L, as the EXR output holds). The light reads a map's
//! texel over its whole area, the background bilinearly (wgsl/shared/environment.wgsl).
//!
//! Directions map to an equirectangular (latitude-longitude) image as
//! wgsl/shared/environment.wgsl `environment_radiance` reads it: the top row looks along +Y
//! (glTF's up), the image's centre column along -Z (where glTF's default camera looks),
//! +X three quarters of the way across; `rotation` turns the environment about +Y,
//! counter-clockwise seen from above.

use glam::Vec3;
use std::path::Path;

use super::texture::{MAX_IMAGE_SIDE, max_pixels};
use crate::{Error, Result};

/// What lights the scene from outside.
#[derive(Debug, Clone, PartialEq)]
pub struct Environment {
    /// Multiplies the map's texels, or is the radiance itself without a map (strength x
    /// colour): finite and not negative.
    pub scale: Vec3,
    /// An equirectangular radiance image, or None for one radiance in every direction.
    pub map: Option<EnvironmentMap>,
    /// Turn about +Y, in degrees (counter-clockwise seen from above).
    pub rotation_deg: f32,
    /// Whether the render shows it where camera rays leave the scene (else black there).
    pub visible: bool,
    /// Directions drawn from a map per element by its texel weights, beside the gather
    /// rays (src/solve/environment.rs); 0 leaves the map to the gather rays alone.
    pub draws: u32,
    /// Where it came from, for the log and the error messages: the colour or the file.
    pub source: String,
}

/// Linear RGB radiance texels, row-major from the top row (+Y).
#[derive(Debug, Clone, PartialEq)]
pub struct EnvironmentMap {
    pub width: u32,
    pub height: u32,
    pub texels: Vec<[f32; 3]>,
}

/// Draws per element from a map unless `--environment-draws` says otherwise. A sun a
/// degree across takes about 1e-4 of the gather rays' directions; most of these draws go
/// to it.
pub const DEFAULT_DRAWS: u32 = 32;

fn problem(input: &str, message: impl Into<String>) -> Error {
    Error::Environment {
        input: input.to_string(),
        message: message.into(),
    }
}

impl Environment {
    /// One radiance in every direction.
    pub fn uniform(radiance: Vec3) -> Result<Environment> {
        let source = format!("{},{},{}", radiance.x, radiance.y, radiance.z);
        if !radiance.is_finite() || radiance.min_element() < 0.0 {
            return Err(problem(
                &source,
                "a radiance must be finite and not negative",
            ));
        }
        Ok(Environment {
            scale: radiance,
            map: None,
            rotation_deg: 0.0,
            visible: true,
            draws: DEFAULT_DRAWS,
            source,
        })
    }

    /// `--environment`'s value: `R,G,B` or one grey value (linear radiance), else the path
    /// of an equirectangular Radiance HDR (.hdr) or OpenEXR (.exr) image.
    pub fn parse(value: &str) -> Result<Environment> {
        // A file of that name first: `sky_4k,v2.hdr` is a path, not three numbers.
        if Path::new(value).is_file() {
            return Environment::load(Path::new(value));
        }
        let parts: Vec<&str> = value.split(',').map(str::trim).collect();
        let numbers: Option<Vec<f32>> = parts.iter().map(|p| p.parse::<f32>().ok()).collect();
        match numbers {
            Some(v) if v.len() == 1 => Environment::uniform(Vec3::splat(v[0])),
            Some(v) if v.len() == 3 => Environment::uniform(Vec3::new(v[0], v[1], v[2])),
            Some(v) => Err(problem(
                value,
                format!("{} numbers; a colour is R,G,B or one grey value", v.len()),
            )),
            None if parts.len() > 1 => Err(problem(
                value,
                "not a colour (R,G,B of numbers) and not a file name",
            )),
            None => Environment::load(Path::new(value)),
        }
    }

    /// An equirectangular radiance image (.hdr or .exr) with scale 1. Texels below 0 are
    /// clamped to 0 with a warning; a texel that is not finite refuses the file.
    pub fn load(path: &Path) -> Result<Environment> {
        let input = path.display().to_string();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        let format = match ext.as_deref() {
            Some("hdr") => image::ImageFormat::Hdr,
            Some("exr") => image::ImageFormat::OpenExr,
            _ => {
                return Err(problem(
                    &input,
                    "an environment image must be .hdr (Radiance) or .exr (OpenEXR); a colour is R,G,B",
                ));
            }
        };
        let file = std::fs::File::open(path).map_err(|e| problem(&input, e.to_string()))?;
        let open = || image::ImageReader::with_format(std::io::BufReader::new(&file), format);
        // Header first: refuse absurd sizes before the decoder allocates.
        let (width, height) = open()
            .into_dimensions()
            .map_err(|e| problem(&input, format!("{format:?} header unreadable: {e}")))?;
        if width == 0 || height == 0 || width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
            return Err(problem(
                &input,
                format!(
                    "{width} x {height} pixels; an environment image may have 1 to {MAX_IMAGE_SIDE} pixels a side"
                ),
            ));
        }
        // A header claiming more pixels than the file's bytes can encode is forged or cut:
        // refused before the decoder allocates for it.
        let len = file
            .metadata()
            .map_err(|e| problem(&input, e.to_string()))?
            .len();
        let most = max_pixels(format, len as usize);
        if u64::from(width) * u64::from(height) > most {
            return Err(problem(
                &input,
                format!(
                    "{width} x {height} pixels is more than {len} bytes of {format:?} can encode (at most {most} pixels); the file is truncated or forged"
                ),
            ));
        }
        use std::io::Seek;
        (&file)
            .seek(std::io::SeekFrom::Start(0))
            .map_err(|e| problem(&input, e.to_string()))?;
        let mut reader = open();
        let mut limits = image::Limits::default();
        limits.max_image_width = Some(MAX_IMAGE_SIDE);
        limits.max_image_height = Some(MAX_IMAGE_SIDE);
        // The decoded RGBA f32 image and its RGB f32 copy at the size limit.
        limits.max_alloc = Some(u64::from(MAX_IMAGE_SIDE).pow(2) * 28 + (256 << 20));
        reader.limits(limits);
        let img = reader
            .decode()
            .map_err(|e| problem(&input, format!("{format:?} decode failed: {e}")))?
            .into_rgb32f();
        let map = EnvironmentMap {
            width: img.width(),
            height: img.height(),
            texels: img.pixels().map(|p| p.0).collect(),
        };
        let map = map.checked(&input)?;
        Ok(Environment {
            scale: Vec3::ONE,
            map: Some(map),
            rotation_deg: 0.0,
            visible: true,
            draws: DEFAULT_DRAWS,
            source: input,
        })
    }

    /// Multiply the radiance by `strength` (finite, not negative).
    pub fn with_strength(mut self, strength: f32) -> Result<Environment> {
        if !strength.is_finite() || strength < 0.0 {
            return Err(problem(
                &self.source,
                format!("--environment-strength {strength}: must be finite and not negative"),
            ));
        }
        self.scale *= strength;
        Ok(self)
    }

    /// Whether it lights a scene as `other` does (the same radiance, map, turn and draws;
    /// its visibility and name aside): S traced for one serves the other.
    pub fn lights_as(&self, other: &Environment) -> bool {
        self.scale == other.scale
            && self.rotation_deg == other.rotation_deg
            && self.draws == other.draws
            && self.map == other.map
    }

    /// Whether it sends no light at all (a black colour or strength 0).
    pub fn is_black(&self) -> bool {
        self.scale == Vec3::ZERO
            || self
                .map
                .as_ref()
                .is_some_and(|m| m.texels.iter().all(|t| *t == [0.0; 3]))
    }

    /// A one-line description for the log.
    pub fn describe(&self) -> String {
        match &self.map {
            Some(m) => format!(
                "{} ({} x {} texels) x ({}, {}, {}), turned {} degrees",
                self.source,
                m.width,
                m.height,
                self.scale.x,
                self.scale.y,
                self.scale.z,
                self.rotation_deg
            ),
            None => format!(
                "uniform radiance ({}, {}, {})",
                self.scale.x, self.scale.y, self.scale.z
            ),
        }
    }
}

impl EnvironmentMap {
    /// The map with negative texels clamped to 0 (warned once, with their count); refused
    /// if any texel is not finite.
    pub fn checked(mut self, input: &str) -> Result<EnvironmentMap> {
        if self.texels.len() as u64 != self.width as u64 * self.height as u64 {
            return Err(problem(input, "texel count differs from width x height"));
        }
        let bad = self
            .texels
            .iter()
            .filter(|t| t.iter().any(|c| !c.is_finite()))
            .count();
        if bad > 0 {
            return Err(problem(
                input,
                format!("{bad} texels are not finite (NaN or infinite radiance)"),
            ));
        }
        let mut negative = 0usize;
        for t in &mut self.texels {
            if t.iter().any(|&c| c < 0.0) {
                negative += 1;
                for c in t.iter_mut() {
                    *c = c.max(0.0);
                }
            }
        }
        if negative > 0 {
            log::warn!(
                "--environment {input}: {negative} texels have negative radiance; clamped to 0"
            );
        }
        Ok(self)
    }

    /// The map halved (2 x 2 box filter, an odd last row or column averaged alone) until it
    /// has at most `max_texels` texels: the light it sends over any solid angle larger than
    /// a few of the new texels is unchanged.
    pub fn fitted(&self, max_texels: u64) -> std::borrow::Cow<'_, EnvironmentMap> {
        let mut map = std::borrow::Cow::Borrowed(self);
        while map.width as u64 * map.height as u64 > max_texels.max(1) {
            let (w, h) = (map.width.div_ceil(2), map.height.div_ceil(2));
            let mut texels = vec![[0.0f32; 3]; (w * h) as usize];
            for y in 0..h {
                for x in 0..w {
                    let mut sum = [0.0f32; 3];
                    let mut count = 0.0f32;
                    for sy in (2 * y)..(2 * y + 2).min(map.height) {
                        for sx in (2 * x)..(2 * x + 2).min(map.width) {
                            let t = map.texels[(sy * map.width + sx) as usize];
                            for c in 0..3 {
                                sum[c] += t[c];
                            }
                            count += 1.0;
                        }
                    }
                    texels[(y * w + x) as usize] = sum.map(|s| s / count);
                }
            }
            map = std::borrow::Cow::Owned(EnvironmentMap {
                width: w,
                height: h,
                texels,
            });
        }
        map
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colours_parse_as_grey_or_rgb() {
        assert_eq!(Environment::parse("0.5").unwrap().scale, Vec3::splat(0.5));
        let e = Environment::parse("0.2, 0.4,1").unwrap();
        assert_eq!(e.scale, Vec3::new(0.2, 0.4, 1.0));
        assert!(e.map.is_none() && e.visible);
    }

    #[test]
    fn bad_colours_and_files_are_refused_with_the_input_named() {
        for (value, expect) in [
            ("-1", "not negative"),
            ("1,2", "2 numbers"),
            ("1,x,2", "not a colour"),
            ("inf,0,0", "finite"),
            ("NaN", "finite"),
            ("sky.png", "must be .hdr"),
            ("/nonexistent/sky.hdr", "sky.hdr"),
        ] {
            let e = Environment::parse(value).unwrap_err().to_string();
            assert!(e.contains(value) && e.contains(expect), "{value}: {e}");
        }
        let e = Environment::parse("1")
            .unwrap()
            .with_strength(-2.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--environment-strength -2"), "{e}");
    }

    #[test]
    fn a_truncated_hdr_file_is_refused() {
        let dir = std::env::temp_dir().join(format!("gpurad-env-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("cut.hdr");
        let img = image::Rgb32FImage::from_pixel(64, 32, image::Rgb([1.0, 2.0, 3.0]));
        let mut bytes = Vec::new();
        image::DynamicImage::ImageRgb32F(img)
            .write_to(
                &mut std::io::Cursor::new(&mut bytes),
                image::ImageFormat::Hdr,
            )
            .unwrap();
        std::fs::write(dir.join("whole.hdr"), &bytes).unwrap();
        let whole = Environment::load(&dir.join("whole.hdr")).unwrap();
        let m = whole.map.as_ref().unwrap();
        assert_eq!((m.width, m.height), (64, 32));
        // RGBE keeps 8 bits of mantissa: 1, 2 and 3 are exact.
        assert!(m.texels.iter().all(|t| *t == [1.0, 2.0, 3.0]));
        // Cut in the pixels, and in the header.
        for (len, expect) in [
            (bytes.len() / 2, "decode failed"),
            (20, "header unreadable"),
        ] {
            std::fs::write(&path, &bytes[..len]).unwrap();
            let e = Environment::load(&path).unwrap_err().to_string();
            assert!(e.contains("cut.hdr") && e.contains(expect), "{e}");
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    fn encoded(format: image::ImageFormat, w: u32, h: u32, texel: [f32; 3]) -> Vec<u8> {
        let img = image::Rgb32FImage::from_fn(w, h, |x, y| {
            image::Rgb([texel[0] + x as f32, texel[1] + y as f32, texel[2]])
        });
        let mut bytes = Vec::new();
        image::DynamicImage::ImageRgb32F(img)
            .write_to(&mut std::io::Cursor::new(&mut bytes), format)
            .unwrap();
        bytes
    }

    #[test]
    fn hostile_environment_files_load_or_are_refused_in_one_line() {
        // Seeded damage to a small .hdr and .exr (truncations, byte and bit flips, a byte
        // run overwritten with 0xff or 0), NaN, infinite and negative texels written by the
        // encoder, and headers claiming 100,000 pixels a side, 4e9 in a row or 16384^2 in
        // 60 bytes: none panics;
        // each refusal is one line naming the file; each map that loads has the size it
        // claims, within the limit, and finite, non-negative texels.
        let dir = std::env::temp_dir().join(format!("gpurad-env-hostile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut sources = vec![
            (
                "hdr",
                encoded(image::ImageFormat::Hdr, 16, 8, [0.5, 1.0, 2.0]),
            ),
            (
                "exr",
                encoded(image::ImageFormat::OpenExr, 16, 8, [0.5, 1.0, 2.0]),
            ),
            (
                "exr",
                encoded(image::ImageFormat::OpenExr, 4, 2, [f32::NAN, 1.0, 2.0]),
            ),
            (
                "exr",
                encoded(image::ImageFormat::OpenExr, 4, 2, [-3.0, 1.0, 2.0]),
            ),
            (
                "exr",
                encoded(image::ImageFormat::OpenExr, 4, 2, [f32::INFINITY, 1.0, 2.0]),
            ),
        ];
        // Radiance headers claiming 100,000 x 100,000, 1 x 4e9 and (within the side limit)
        // 16384 x 16384 pixels, with no data.
        for dims in [
            "-Y 100000 +X 100000",
            "-Y 1 +X 4000000000",
            "-Y 16384 +X 16384",
        ] {
            let h = format!("#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n{dims}\n");
            sources.push(("hdr", h.into_bytes()));
        }
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let (mut loaded, mut refused) = (0u32, 0u32);
        let mut messages = std::collections::BTreeMap::<String, u32>::new();
        for v in 0..1200u32 {
            let (ext, base) = &sources[v as usize % sources.len()];
            let mut bytes = base.clone();
            if v as usize >= sources.len() {
                let n = bytes.len() as u64;
                match next() % 4 {
                    0 => bytes.truncate((next() % n) as usize),
                    1 => {
                        for _ in 0..1 + next() % 8 {
                            let i = (next() % n) as usize;
                            bytes[i] ^= 1 << (next() % 8);
                        }
                    }
                    2 => {
                        let i = (next() % n) as usize;
                        bytes[i] = next() as u8;
                    }
                    _ => {
                        let i = (next() % n) as usize;
                        let fill = if next() % 2 == 0 { 0xff } else { 0 };
                        for b in bytes.iter_mut().skip(i).take(1 + (next() % 16) as usize) {
                            *b = fill;
                        }
                    }
                }
            }
            let path = dir.join(format!("v{v}.{ext}"));
            std::fs::write(&path, &bytes).unwrap();
            let r = std::panic::catch_unwind(|| Environment::load(&path));
            match r.unwrap_or_else(|_| panic!("variant {v} ({ext}) panicked")) {
                Ok(e) => {
                    let m = e.map.as_ref().unwrap();
                    assert_eq!(m.texels.len() as u64, m.width as u64 * m.height as u64);
                    assert!(m.width <= MAX_IMAGE_SIDE && m.height <= MAX_IMAGE_SIDE);
                    assert!(
                        m.texels
                            .iter()
                            .flatten()
                            .all(|c| c.is_finite() && *c >= 0.0)
                    );
                    loaded += 1;
                }
                Err(e) => {
                    let line = e.to_string();
                    assert!(!line.contains('\n'), "variant {v}: {line}");
                    assert!(line.contains(&format!("v{v}.{ext}")), "variant {v}: {line}");
                    // What went wrong, up to the decoder's own words, per format.
                    let kind: String = line
                        .split(": ")
                        .skip(1)
                        .take(2)
                        .collect::<Vec<_>>()
                        .join(": ")
                        .chars()
                        .map(|c| if c.is_ascii_digit() { '#' } else { c })
                        .take(60)
                        .collect();
                    *messages.entry(format!("{ext}: {kind}")).or_default() += 1;
                    refused += 1;
                }
            }
        }
        let mut common: Vec<_> = messages.iter().collect();
        common.sort_by_key(|(_, n)| std::cmp::Reverse(**n));
        eprintln!(
            "environment files: {loaded} loaded, {refused} refused, {} kinds of message, the \
             commonest:",
            messages.len()
        );
        for (m, n) in common.iter().take(12) {
            eprintln!("  {n:4}  {m}");
        }
        assert!(loaded > 50 && refused > 200, "{loaded} / {refused}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn non_finite_texels_are_refused_and_negative_ones_clamped() {
        let map = |t: [f32; 3]| EnvironmentMap {
            width: 2,
            height: 1,
            texels: vec![[1.0; 3], t],
        };
        let e = map([f32::NAN, 0.0, 0.0])
            .checked("x.exr")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("x.exr") && e.contains("1 texels are not finite"),
            "{e}"
        );
        let m = map([-1.0, 2.0, 0.0]).checked("x.exr").unwrap();
        assert_eq!(m.texels[1], [0.0, 2.0, 0.0]);
    }

    #[test]
    fn fitting_halves_until_the_texels_fit_and_keeps_the_mean() {
        let (w, h) = (7u32, 5u32);
        let texels: Vec<[f32; 3]> = (0..w * h)
            .map(|i| [i as f32, (i % 3) as f32, 1.0])
            .collect();
        let m = EnvironmentMap {
            width: w,
            height: h,
            texels,
        };
        assert_eq!(m.fitted(35).width, 7);
        let f = m.fitted(12);
        assert_eq!((f.width, f.height), (4, 3));
        let f2 = m.fitted(2);
        assert_eq!((f2.width, f2.height), (1, 1));
        // Each texel of the halved map is the mean of the texels it covers.
        let t = f.texels[0];
        let expect = (m.texels[0][0] + m.texels[1][0] + m.texels[7][0] + m.texels[8][0]) / 4.0;
        assert_eq!(t[0], expect);
        // The last column (odd width) averages its two texels alone.
        assert_eq!(f.texels[3][0], (m.texels[6][0] + m.texels[13][0]) / 2.0);
    }
}
