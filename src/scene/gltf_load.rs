//! glTF 2.0 loading: `.gltf` (JSON with external or data-URI resources) and `.glb`, flattened
//! into a world-space [`Scene`].
//!
//! The loader treats every file as hostile input: it never panics, checks every offset with
//! checked arithmetic, refuses size bombs before allocating (buffers over 2 GiB or larger than
//! their data, images over 16384 x 16384 or with more pixels than their bytes can encode,
//! scenes over MAX_TRIANGLES, node graphs that are cyclic or deeper than 1024), and resolves
//! external files only inside the glTF's own folder (no absolute paths, `..`, schemes other
//! than data:, or symbolic links leading out) unless told otherwise. Non-finite or out-of-range
//! positions are refused; unusable normals, UVs and vertex colours, albedo at or above
//! MAX_ALBEDO, negative emission and out-of-range lights and cameras are clamped or skipped
//! with a `log::warn!` naming the accessor, material, light or camera. Errors are one line
//! naming the file and the part at fault (a JSON path such as `accessors[3]`).
//! tests/mutation.rs checks all of this against seeded mutations of real files
//! (RELIABILITY.md has the counts).
//!
//! [`load_from_bytes`] is the loader; [`load`] reads the file and calls it.
//!
//! Order of work: container -> JSON -> version and required extensions -> gltf-json validation
//! -> scene walk (transforms, lights, cameras) -> triangle count (cheap, from accessor counts,
//! so a huge scene is refused before its geometry is decoded) -> materials and only the
//! textures they use -> geometry, decoded once per primitive and transformed per instance.
//! Buffers are read lazily, so a file is only refused over a buffer the chosen scene uses.

use super::accessor::{self, BufferSource, Floats};
use super::texture::{self, ImageProblem};
use super::{
    AlphaMode, Camera, Light, LightKind, MAX_ALBEDO, Material, Projection, Scene, Texture,
    TextureRef, Transmission, Unsupported, UvSet,
};
use base64::Engine as _;
use glam::{Mat3, Mat4, Quat, Vec2, Vec3, Vec4};
use gltf::json::{
    self,
    mesh::{Mode, Semantic},
    validation::{Checked, Validate},
};
use std::borrow::Cow;
use std::cell::OnceCell;
use std::collections::{BTreeMap, BTreeSet, HashMap, hash_map::Entry};
use std::io::Read as _;
use std::path::{Path, PathBuf};

/// How to load a file.
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    /// Scene index to load; None = the file's default scene, else scene 0.
    pub scene: Option<usize>,
    /// Allow URIs that leave the glTF's folder (absolute paths, `..`, `file:` URIs).
    pub allow_outside_paths: bool,
}

/// Extensions gpurad implements, so files may list them in `extensionsRequired`.
pub(crate) const SUPPORTED_EXTENSIONS: &[&str] = &[
    "KHR_lights_punctual",
    "KHR_materials_emissive_strength",
    "KHR_texture_transform",
    "KHR_mesh_quantization",
    "EXT_mesh_gpu_instancing",
    "KHR_materials_transmission",
];

/// Largest buffer or external image file accepted.
const MAX_RESOURCE_BYTES: u64 = 2 << 30;
/// Largest scene file accepted: a GLB's length field is a u32, so no valid GLB is larger, and
/// a .gltf JSON document this big would need tens of GiB once parsed.
const MAX_FILE_BYTES: u64 = u32::MAX as u64;
/// Longest refusal message, in characters (see [`one_line`]).
const MAX_MESSAGE_CHARS: usize = 400;
/// Longest URI or name quoted in a message, in characters.
const MAX_QUOTED_CHARS: usize = 64;
/// Deepest node hierarchy accepted.
const MAX_NODE_DEPTH: usize = 1024;
/// Largest coordinate accepted, local or world. Later stages square distances across the
/// scene in f32 (radii, form factors): (2 x 1e18)^2 x 3 is about 1.2e37, still finite.
const MAX_COORDINATE: f32 = 1e18;
/// Most triangles one load may produce (~6 GB of per-corner data): a small file that
/// instances a big mesh many times is refused instead of exhausting memory.
const MAX_TRIANGLES: u64 = 1 << 25;

/// Loads `path` (.gltf or .glb) and flattens the chosen scene. See the module docs.
pub fn load(path: &Path, opts: &LoadOptions) -> crate::Result<Scene> {
    let bytes = read_scene_file(path).map_err(|message| crate::Error::scene(path, message))?;
    load_from_bytes(&bytes, path, opts)
}

/// Loads a glTF or GLB document already in memory, as if it had been read from `path`: `path`
/// is named in every message and is `Scene::source`, and its folder is where external URIs
/// resolve (the file itself need not exist). [`load`] reads the file and calls this, so the
/// file and in-memory loaders are one code path.
pub fn load_from_bytes(bytes: &[u8], path: &Path, opts: &LoadOptions) -> crate::Result<Scene> {
    load_inner(bytes, path, opts).map_err(|message| crate::Error::scene(path, one_line(&message)))
}

fn load_inner(bytes: &[u8], path: &Path, opts: &LoadOptions) -> Result<Scene, String> {
    let named_glb = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("glb"));
    let (json_bytes, bin) = if bytes.starts_with(b"glTF") {
        let glb = parse_glb(bytes)?;
        (glb.json, glb.bin)
    } else if named_glb {
        return Err("GLB: bad magic (the file does not start with \"glTF\")".into());
    } else {
        (bytes, None)
    };
    let root = parse_json(json_bytes)?;
    check_version(&root.asset)?;
    check_required_extensions(&root)?;
    validate(&root)?;

    let base_dir = path.parent().unwrap_or(Path::new(""));
    let resolver = Resolver {
        base_dir,
        allow_outside: opts.allow_outside_paths,
    };
    let loader = Loader {
        root: &root,
        path,
        resolver,
        buffers: Buffers {
            root: &root,
            resolver,
            bin,
            cells: (0..root.buffers.len()).map(|_| OnceCell::new()).collect(),
        },
        scene: Scene {
            source: path.to_path_buf(),
            ..Scene::default()
        },
        textures: HashMap::new(),
    };
    loader.run(opts)
}

/// The scene file itself, refused over MAX_FILE_BYTES before anything is allocated.
fn read_scene_file(path: &Path) -> Result<Vec<u8>, String> {
    let meta = std::fs::metadata(path).map_err(|e| format!("cannot read file: {e}"))?;
    if !meta.is_file() {
        return Err("cannot read file: not a regular file".into());
    }
    if meta.len() > MAX_FILE_BYTES {
        return Err(format!(
            "the file is {} bytes, over gpurad's {MAX_FILE_BYTES}-byte limit",
            meta.len()
        ));
    }
    std::fs::read(path).map_err(|e| format!("cannot read file: {e}"))
}

/// `message` made fit for one line of output: line breaks and other control characters
/// (which can come from the file, through names and URIs quoted in a message) become spaces,
/// and a message longer than MAX_MESSAGE_CHARS is cut, so a refusal never floods a terminal.
fn one_line(message: &str) -> String {
    let mut out: String = message
        .chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect();
    if let Some((cut, _)) = out.char_indices().nth(MAX_MESSAGE_CHARS) {
        out.truncate(cut);
        out.push_str("...");
    }
    out
}

/// `s` (a URI or name from the file) shortened for a message: data: URIs of a megabyte are
/// common and must not be quoted whole.
fn abbreviated(s: &str) -> Cow<'_, str> {
    match s.char_indices().nth(MAX_QUOTED_CHARS) {
        Some((cut, _)) => Cow::Owned(format!("{}...", &s[..cut])),
        None => Cow::Borrowed(s),
    }
}

// ---------------------------------------------------------------------------------------------
// Container, JSON, version, extensions, validation
// ---------------------------------------------------------------------------------------------

#[derive(Debug)]
struct Glb<'a> {
    json: &'a [u8],
    bin: Option<&'a [u8]>,
}

/// Splits a GLB container into its JSON and BIN chunks (glTF 2.0 section 4.4).
fn parse_glb(data: &[u8]) -> Result<Glb<'_>, String> {
    const CHUNK_JSON: u32 = 0x4E4F_534A;
    const CHUNK_BIN: u32 = 0x004E_4942;
    let u32_at = |d: &[u8], off: usize| -> Option<u32> {
        d.get(off..off.checked_add(4)?)?
            .try_into()
            .ok()
            .map(u32::from_le_bytes)
    };
    if data.len() < 12 {
        return Err(format!(
            "GLB: {} bytes is shorter than the 12-byte header",
            data.len()
        ));
    }
    let version = u32_at(data, 4).unwrap_or(0);
    if version != 2 {
        return Err(format!("GLB: container version {version}, expected 2"));
    }
    let length = u32_at(data, 8).unwrap_or(0) as usize;
    if length > data.len() {
        return Err(format!(
            "GLB: header length {length} exceeds the file size {}",
            data.len()
        ));
    }
    if length < 20 {
        return Err(format!(
            "GLB: header length {length} leaves no room for a JSON chunk"
        ));
    }
    // Bytes after the declared length are ignored (the validator only warns about them).
    let data = data.get(..length).unwrap_or(data);

    let (mut json, mut bin) = (None, None);
    let (mut off, mut k) = (12usize, 0usize);
    while off < length {
        let (Some(chunk_len), Some(chunk_type)) = (u32_at(data, off), u32_at(data, off + 4)) else {
            return Err(format!("GLB: chunk {k} header at byte {off} is truncated"));
        };
        let start = off + 8;
        let body = start
            .checked_add(chunk_len as usize)
            .and_then(|end| data.get(start..end))
            .ok_or_else(|| {
                format!(
                    "GLB: chunk {k} (length {chunk_len}) runs past the declared length {length}"
                )
            })?;
        match (chunk_type, k) {
            (CHUNK_JSON, 0) => json = Some(body),
            (CHUNK_JSON, _) => return Err("GLB: more than one JSON chunk".into()),
            (other, 0) => {
                return Err(format!(
                    "GLB: first chunk has type 0x{other:08X}, expected JSON"
                ));
            }
            (CHUNK_BIN, _) if bin.is_some() => return Err("GLB: more than one BIN chunk".into()),
            (CHUNK_BIN, 1) => bin = Some(body),
            (CHUNK_BIN, _) => {
                return Err("GLB: the BIN chunk must directly follow the JSON chunk".into());
            }
            // Unknown chunk types must be ignored (spec).
            _ => {}
        }
        off = start + body.len();
        k += 1;
    }
    let json = json.ok_or("GLB: no JSON chunk")?;
    if json.is_empty() {
        return Err("GLB: JSON chunk is empty".into());
    }
    Ok(Glb { json, bin })
}

/// Parses the glTF JSON. gltf-json is stricter than the glTF spec in a few places, so when the
/// strict parse fails the document is retried after [`relax`]; the first error is reported if
/// that does not help either.
fn parse_json(bytes: &[u8]) -> Result<json::Root, String> {
    // GLB JSON chunks are padded with spaces; some writers pad with NULs.
    let end = bytes
        .iter()
        .rposition(|b| !matches!(b, b' ' | b'\t' | b'\r' | b'\n' | 0))
        .map_or(0, |i| i + 1);
    let text = bytes.get(..end).unwrap_or(bytes);
    if text.is_empty() {
        return Err("JSON: the document is empty".into());
    }
    match json::Root::from_slice(text) {
        Ok(root) => Ok(root),
        Err(first) => serde_json::from_slice::<serde_json::Value>(text)
            .ok()
            .and_then(|mut v| relax(&mut v).then_some(v))
            .and_then(|v| serde_json::to_vec(&v).ok())
            .and_then(|b| json::Root::from_slice(&b).ok())
            .ok_or_else(|| format!("JSON: {first}")),
    }
}

/// Rewrites valid glTF that gltf-json cannot deserialize; true if anything changed:
/// integers written as floats (`"bufferView": 0.0`, legal JSON-schema integers), scenes
/// without `nodes` (optional in the spec), and animations, which gpurad never reads and
/// gltf-json models too strictly (a channel target's `node` is optional since glTF 2.0.1).
fn relax(doc: &mut serde_json::Value) -> bool {
    let mut changed = integral_floats_to_ints(doc);
    if let Some(root) = doc.as_object_mut() {
        changed |= root.remove("animations").is_some();
        if let Some(scenes) = root.get_mut("scenes").and_then(|s| s.as_array_mut()) {
            for scene in scenes.iter_mut().filter_map(|s| s.as_object_mut()) {
                if !scene.contains_key("nodes") {
                    scene.insert("nodes".into(), serde_json::Value::Array(Vec::new()));
                    changed = true;
                }
            }
        }
    }
    changed
}

/// Replaces floats with no fractional part by integers; true if anything changed. Recursion is
/// bounded by serde_json's nesting limit (128) on the parsed value.
fn integral_floats_to_ints(v: &mut serde_json::Value) -> bool {
    use serde_json::Value;
    match v {
        Value::Number(n) if n.is_f64() => match n.as_f64() {
            Some(f) if f.fract() == 0.0 && f.abs() < 9.0e15 => {
                *v = if f >= 0.0 {
                    Value::from(f as u64)
                } else {
                    Value::from(f as i64)
                };
                true
            }
            _ => false,
        },
        Value::Array(a) => a
            .iter_mut()
            .fold(false, |changed, x| integral_floats_to_ints(x) | changed),
        Value::Object(o) => o
            .values_mut()
            .fold(false, |changed, x| integral_floats_to_ints(x) | changed),
        _ => false,
    }
}

fn parse_version(s: &str) -> Option<(u32, u32)> {
    let (major, minor) = s.split_once('.')?;
    let digits = |p: &str| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit());
    if !digits(major) || !digits(minor) {
        return None;
    }
    Some((major.parse().ok()?, minor.parse().ok()?))
}

fn check_version(asset: &json::Asset) -> Result<(), String> {
    let (major, _) = parse_version(&asset.version).ok_or_else(|| {
        format!(
            "asset.version {:?} is not of the form MAJOR.MINOR",
            asset.version
        )
    })?;
    if major != 2 {
        return Err(format!(
            "asset.version {} is not glTF 2.x; gpurad reads glTF 2.0",
            asset.version
        ));
    }
    if let Some(min) = &asset.min_version {
        let v = parse_version(min)
            .ok_or_else(|| format!("asset.minVersion {min:?} is not of the form MAJOR.MINOR"))?;
        if v > (2, 0) {
            return Err(format!(
                "asset.minVersion {min} is newer than glTF 2.0, which is what gpurad implements"
            ));
        }
    }
    Ok(())
}

fn check_required_extensions(root: &json::Root) -> Result<(), String> {
    let mut missing: Vec<&str> = Vec::new();
    for ext in &root.extensions_required {
        if !SUPPORTED_EXTENSIONS.contains(&ext.as_str()) && !missing.contains(&ext.as_str()) {
            missing.push(ext);
        }
    }
    match missing.len() {
        0 => Ok(()),
        1 => Err(format!(
            "requires extension {}, which gpurad does not implement",
            missing[0]
        )),
        _ => Err(format!(
            "requires extensions {}, which gpurad does not implement",
            missing.join(", ")
        )),
    }
}

/// Runs gltf-json's validation (index ranges, enum values, required properties) and refuses
/// the file on any problem it finds, except the few listed in [`tolerated`].
fn validate(root: &json::Root) -> Result<(), String> {
    // gltf-json's primitive hook indexes `accessors[POSITION]` without a bounds check, so those
    // indices are checked here first to keep validation panic-free.
    for (mi, mesh) in root.meshes.iter().enumerate() {
        for (pi, prim) in mesh.primitives.iter().enumerate() {
            if let Some(a) = prim.attributes.get(&Checked::Valid(Semantic::Positions))
                && a.value() >= root.accessors.len()
            {
                return Err(format!(
                    "meshes[{mi}].primitives[{pi}].attributes.POSITION: accessor {} does not exist (the file has {})",
                    a.value(),
                    root.accessors.len()
                ));
            }
        }
    }
    let mut problems: Vec<String> = Vec::new();
    root.validate(root, json::Path::new, &mut |path, err| {
        let path = path();
        if !tolerated(path.as_str(), err) {
            problems.push(format!("{path}: {}", describe(err)));
        }
    });
    match problems.len() {
        0 => Ok(()),
        1 => Err(problems.swap_remove(0)),
        n => Err(format!("{} (and {} more problems)", problems[0], n - 1)),
    }
}

fn describe(err: json::validation::Error) -> &'static str {
    use json::validation::Error as E;
    match err {
        E::IndexOutOfBounds => "index out of range",
        E::Invalid => "invalid value",
        E::Missing => "missing required property",
        E::Oversize => "value too large",
        E::Unsupported => "unsupported",
    }
}

/// gltf-json problems that gpurad handles itself instead of refusing the file (each is valid
/// glTF, or something the Khronos validator only warns about).
fn tolerated(path: &str, err: json::validation::Error) -> bool {
    use json::validation::Error as E;
    let indexed = |prefix: &str, suffix: &str| {
        path.strip_prefix(prefix)
            .and_then(|rest| rest.strip_suffix(suffix))
            .is_some_and(|i| !i.is_empty() && i.bytes().all(|b| b.is_ascii_digit()))
    };
    match err {
        // gpurad checks extensionsRequired against what it implements (check_required_extensions).
        E::Unsupported => path.starts_with("extensionsRequired"),
        E::Invalid => {
            // A light type from a newer spec: the light is skipped with an Unsupported entry.
            indexed("extensions.khrLightsPunctual.lights[", "].type")
                || indexed("extensions.KHR_lights_punctual.lights[", "].type")
                // An unknown accessor type: refused only if a drawn primitive reads it.
                || indexed("accessors[", "].type")
        }
        E::Missing => {
            // No bufferView is legal: the accessor is zeros (plus any sparse values).
            indexed("accessors[", "].bufferView")
                // No source is legal (an extension may supply one): such a texture is
                // skipped when used, and the material keeps its factor.
                || indexed("textures[", "].source")
                // A primitive without POSITION draws nothing: skipped with an Unsupported entry.
                || (path.starts_with("meshes[") && path.ends_with(".attributes[\"POSITION\"]"))
        }
        _ => false,
    }
}

// ---------------------------------------------------------------------------------------------
// URIs and buffers
// ---------------------------------------------------------------------------------------------

/// Resolves URIs relative to the glTF's folder.
#[derive(Clone, Copy)]
struct Resolver<'a> {
    base_dir: &'a Path,
    allow_outside: bool,
}

enum UriTarget {
    Data { mime: String, bytes: Vec<u8> },
    File(PathBuf),
}

/// The URI scheme (`http`, `data`, ...) if `uri` has one. Single letters are Windows drive
/// letters, not schemes.
fn uri_scheme(uri: &str) -> Option<&str> {
    let end = uri.find(':')?;
    let scheme = uri.get(..end)?;
    let mut chars = scheme.chars();
    let first_ok = chars.next().is_some_and(|c| c.is_ascii_alphabetic());
    let rest_ok = chars.all(|c| c.is_ascii_alphanumeric() || matches!(c, '+' | '-' | '.'));
    (scheme.len() >= 2 && first_ok && rest_ok).then_some(scheme)
}

impl Resolver<'_> {
    fn resolve(&self, uri: &str, what: &str) -> Result<UriTarget, String> {
        match uri_scheme(uri) {
            Some(s) if s.eq_ignore_ascii_case("data") => {
                let (mime, bytes) = parse_data_uri(uri, what)?;
                Ok(UriTarget::Data { mime, bytes })
            }
            Some(s) if s.eq_ignore_ascii_case("file") && self.allow_outside => {
                let rest = uri.get(s.len() + 1..).unwrap_or("");
                let rest = rest.strip_prefix("//").unwrap_or(rest);
                Ok(UriTarget::File(PathBuf::from(percent_decoded(rest, what)?)))
            }
            Some(s) => Err(format!(
                "{what}: URI scheme \"{s}:\" is not supported; gpurad reads only files next to the glTF and data: URIs"
            )),
            None => self.file_path(uri, what).map(UriTarget::File),
        }
    }

    /// A relative URI as a path inside `base_dir`; absolute paths, `..` escapes and symbolic
    /// links that lead out of the folder are refused unless `allow_outside`.
    fn file_path(&self, uri: &str, what: &str) -> Result<PathBuf, String> {
        let decoded = percent_decoded(uri, what)?;
        if self.allow_outside {
            return Ok(self.base_dir.join(decoded));
        }
        let shown = abbreviated(uri);
        // Exporters on Windows sometimes write backslashes: treat them as separators too, so
        // `..\secret` cannot slip past the escape check.
        let p = decoded.replace('\\', "/");
        let bytes = p.as_bytes();
        let drive = bytes.len() >= 2 && bytes[0].is_ascii_alphabetic() && bytes[1] == b':';
        if p.starts_with('/') || drive {
            return Err(format!(
                "{what}: {shown:?} is an absolute path; gpurad reads only files inside the glTF's folder (allow_outside_paths is off)"
            ));
        }
        let mut parts: Vec<&str> = Vec::new();
        for part in p.split('/') {
            match part {
                "" | "." => {}
                ".." => {
                    if parts.pop().is_none() {
                        return Err(format!(
                            "{what}: {shown:?} leaves the glTF's folder; refused (allow_outside_paths is off)"
                        ));
                    }
                }
                _ => parts.push(part),
            }
        }
        if parts.is_empty() {
            return Err(format!("{what}: {shown:?} names no file"));
        }
        let path = parts
            .iter()
            .fold(self.base_dir.to_path_buf(), |acc, part| acc.join(part));
        self.check_real_path(&path, &shown, what)?;
        Ok(path)
    }

    /// Refuses `path` (lexically inside `base_dir`) if it really lies outside: a symbolic link
    /// on the way, to a file or a folder, can lead anywhere. Both sides are resolved with
    /// `canonicalize`, so a folder reached through a link itself still compares equal. A path
    /// that does not resolve (a missing file) passes: reading it reports the error.
    fn check_real_path(&self, path: &Path, shown: &str, what: &str) -> Result<(), String> {
        let Ok(real) = std::fs::canonicalize(path) else {
            return Ok(());
        };
        let base = if self.base_dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            self.base_dir
        };
        let inside = std::fs::canonicalize(base).is_ok_and(|b| real.starts_with(b));
        if inside {
            Ok(())
        } else {
            Err(format!(
                "{what}: {shown:?} leads through a symbolic link to {}, outside the glTF's folder; refused (allow_outside_paths is off)",
                real.display()
            ))
        }
    }
}

fn percent_decoded(s: &str, what: &str) -> Result<String, String> {
    percent_encoding::percent_decode_str(s)
        .decode_utf8()
        .map(|c| c.into_owned())
        .map_err(|_| {
            format!(
                "{what}: {:?} is not UTF-8 after percent-decoding",
                abbreviated(s)
            )
        })
}

/// Decodes `data:[<mime>][;base64],<payload>`.
fn parse_data_uri(uri: &str, what: &str) -> Result<(String, Vec<u8>), String> {
    let rest = uri.get(5..).unwrap_or("");
    let (header, payload) = rest
        .split_once(',')
        .ok_or_else(|| format!("{what}: data URI has no ',' before its payload"))?;
    let (mime, base64) = match header.len().checked_sub(7).and_then(|i| header.get(i..)) {
        Some(tail) if tail.eq_ignore_ascii_case(";base64") => (&header[..header.len() - 7], true),
        _ => (header, false),
    };
    let mime = mime
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    let bytes = if base64 {
        // Accept data with or without '=' padding: both occur in the wild.
        let engine = base64::engine::GeneralPurpose::new(
            &base64::alphabet::STANDARD,
            base64::engine::GeneralPurposeConfig::new()
                .with_decode_padding_mode(base64::engine::DecodePaddingMode::Indifferent),
        );
        engine
            .decode(payload.trim())
            .map_err(|e| format!("{what}: data URI is not valid base64 ({e})"))?
    } else {
        percent_encoding::percent_decode_str(payload).collect()
    };
    Ok((mime, bytes))
}

/// Reads a whole external file, refusing files over `limit` bytes before reading.
fn read_file(path: &Path, limit: u64, what: &str) -> Result<Vec<u8>, String> {
    let meta = std::fs::metadata(path)
        .map_err(|e| format!("{what}: cannot read {}: {e}", path.display()))?;
    if !meta.is_file() {
        return Err(format!("{what}: {} is not a file", path.display()));
    }
    if meta.len() > limit {
        return Err(format!(
            "{what}: {} is {} bytes, over the {limit}-byte limit",
            path.display(),
            meta.len()
        ));
    }
    std::fs::read(path).map_err(|e| format!("{what}: cannot read {}: {e}", path.display()))
}

/// Lazily loaded buffers: a buffer is read (or base64-decoded) the first time an accessor or
/// image of the chosen scene needs it, so unused broken buffers do not refuse the file.
struct Buffers<'a> {
    root: &'a json::Root,
    resolver: Resolver<'a>,
    bin: Option<&'a [u8]>,
    cells: Vec<OnceCell<Result<Cow<'a, [u8]>, String>>>,
}

impl BufferSource for Buffers<'_> {
    fn buffer(&self, index: usize) -> Result<&[u8], String> {
        let cell = self.cells.get(index).ok_or_else(|| {
            format!(
                "buffers[{index}] does not exist (the file has {})",
                self.cells.len()
            )
        })?;
        match cell.get_or_init(|| self.load(index)) {
            Ok(bytes) => Ok(bytes),
            Err(e) => Err(e.clone()),
        }
    }
}

impl<'a> Buffers<'a> {
    /// The bytes of `buffers[index]`, exactly byteLength long.
    fn load(&self, index: usize) -> Result<Cow<'a, [u8]>, String> {
        let what = format!("buffers[{index}]");
        let buf = self
            .root
            .buffers
            .get(index)
            .ok_or_else(|| format!("{what} does not exist"))?;
        let len = buf.byte_length.0;
        if len > MAX_RESOURCE_BYTES {
            return Err(format!(
                "{what}: byteLength {len} is over gpurad's 2 GiB limit"
            ));
        }
        let len_usize =
            usize::try_from(len).map_err(|_| format!("{what}: byteLength {len} too large"))?;
        let Some(uri) = &buf.uri else {
            return match (index, self.bin) {
                (0, Some(bin)) => bin.get(..len_usize).map(Cow::Borrowed).ok_or_else(|| {
                    format!(
                        "{what}: byteLength {len} exceeds the {}-byte GLB BIN chunk",
                        bin.len()
                    )
                }),
                (0, None) => Err(format!(
                    "{what} has no uri and the file has no GLB BIN chunk"
                )),
                _ => Err(format!(
                    "{what} has no uri (only buffers[0] of a .glb may use the BIN chunk)"
                )),
            };
        };
        match self.resolver.resolve(uri, &format!("{what}.uri"))? {
            UriTarget::Data { mut bytes, .. } => {
                if bytes.len() < len_usize {
                    return Err(format!(
                        "{what}: byteLength {len} exceeds the {} bytes of its data URI",
                        bytes.len()
                    ));
                }
                bytes.truncate(len_usize);
                Ok(Cow::Owned(bytes))
            }
            UriTarget::File(path) => {
                let shown = path.display();
                // Checked before opening: opening a FIFO for reading blocks until a writer
                // comes, and a device such as /dev/zero never ends.
                let regular = std::fs::metadata(&path)
                    .map_err(|e| format!("{what}: cannot read {shown}: {e}"))?
                    .is_file();
                if !regular {
                    return Err(format!("{what}: {shown} is not a regular file"));
                }
                let file = std::fs::File::open(&path)
                    .map_err(|e| format!("{what}: cannot read {shown}: {e}"))?;
                let size = file
                    .metadata()
                    .map_err(|e| format!("{what}: cannot read {shown}: {e}"))?
                    .len();
                if size < len {
                    return Err(format!(
                        "{what}: byteLength {len} exceeds the {size} bytes of {shown}"
                    ));
                }
                // Read exactly byteLength: the size check above came before any allocation.
                let mut bytes = Vec::with_capacity(len_usize);
                file.take(len)
                    .read_to_end(&mut bytes)
                    .map_err(|e| format!("{what}: cannot read {shown}: {e}"))?;
                if bytes.len() < len_usize {
                    return Err(format!(
                        "{what}: {shown} ended after {} of {len} bytes",
                        bytes.len()
                    ));
                }
                Ok(Cow::Owned(bytes))
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Scene walk
// ---------------------------------------------------------------------------------------------

/// Checks the whole node graph: every node has at most one parent, no cycles, depth within
/// MAX_NODE_DEPTH. Returns each node's parent. Done for all nodes, not just the chosen scene's,
/// because such a graph is broken no matter which scene is drawn.
fn check_node_graph(root: &json::Root) -> Result<Vec<Option<usize>>, String> {
    let n = root.nodes.len();
    let mut parent: Vec<Option<usize>> = vec![None; n];
    for (i, node) in root.nodes.iter().enumerate() {
        for child in node.children.iter().flatten() {
            let c = child.value();
            if c == i {
                return Err(format!("nodes[{i}] lists itself as a child (a cycle)"));
            }
            let slot = parent
                .get_mut(c)
                .ok_or_else(|| format!("nodes[{i}].children: node {c} does not exist"))?;
            if let Some(p) = *slot {
                return Err(if p == i {
                    format!("nodes[{i}].children lists nodes[{c}] twice")
                } else {
                    format!("nodes[{c}] has two parents, nodes[{p}] and nodes[{i}]")
                });
            }
            *slot = Some(i);
        }
    }
    // With at most one parent each, walking down from the parentless nodes reaches every node
    // once; a node it never reaches hangs off a cycle.
    let mut depth = vec![0usize; n];
    let mut stack: Vec<usize> = (0..n).filter(|&i| parent[i].is_none()).collect();
    for &i in &stack {
        depth[i] = 1;
    }
    while let Some(i) = stack.pop() {
        for child in root
            .nodes
            .get(i)
            .and_then(|nd| nd.children.as_ref())
            .into_iter()
            .flatten()
        {
            let c = child.value();
            let d = depth[i] + 1;
            if d > MAX_NODE_DEPTH {
                return Err(format!(
                    "nodes[{c}] is more than {MAX_NODE_DEPTH} levels deep in the node hierarchy"
                ));
            }
            if let Some(slot) = depth.get_mut(c) {
                *slot = d;
                stack.push(c);
            }
        }
    }
    if let Some(i) = depth.iter().position(|&d| d == 0) {
        return Err(format!(
            "nodes[{i}] is part of a cycle in the node hierarchy"
        ));
    }
    Ok(parent)
}

/// A node's local transform: `matrix` if present, else TRS.
fn local_transform(node: &json::Node) -> Mat4 {
    if let Some(m) = node.matrix {
        return Mat4::from_cols_array(&m);
    }
    let t = node.translation.map_or(Vec3::ZERO, Vec3::from_array);
    let s = node.scale.map_or(Vec3::ONE, Vec3::from_array);
    // Normalise: validators only warn about non-unit rotations; a zero quaternion -> identity.
    let r = node
        .rotation
        .map_or(Quat::IDENTITY, |q| unit_quat(Vec4::from_array(q.0)));
    Mat4::from_scale_rotation_translation(s, r, t)
}

/// `v` (x, y, z, w) as a unit quaternion; identity if it has no usable length.
fn unit_quat(v: Vec4) -> Quat {
    let len = v.length();
    if len.is_finite() && len > 1e-12 {
        Quat::from_vec4(v / len)
    } else {
        Quat::IDENTITY
    }
}

/// `v` scaled to unit length; None if it has no direction (zero or not finite). It is divided
/// by its largest component first: glam's normalize squares the components, which loses
/// precision for tiny vectors (a transformed normal with components near 1e-20 came out 0.2%
/// too long, found by tests/mutation.rs) and overflows for huge ones.
fn unit(v: Vec3) -> Option<Vec3> {
    let m = v.abs().max_element();
    if !(m.is_finite() && m > 0.0) {
        return None;
    }
    (v / m).try_normalize()
}

/// A node placed in the world by the scene walk.
struct Placed {
    node: usize,
    world: Mat4,
}

/// Walks `scenes[scene_index]` depth-first in file order, computing world transforms.
fn walk_scene(
    root: &json::Root,
    scene_index: usize,
    parent: &[Option<usize>],
) -> Result<Vec<Placed>, String> {
    let scene = root
        .scenes
        .get(scene_index)
        .ok_or_else(|| format!("scenes[{scene_index}] does not exist"))?;
    let mut seen = vec![false; root.nodes.len()];
    let mut placed = Vec::new();
    let mut stack: Vec<(usize, Mat4)> = Vec::new();
    for r in scene.nodes.iter().rev() {
        let r = r.value();
        match parent.get(r) {
            None => {
                return Err(format!(
                    "scenes[{scene_index}].nodes: node {r} does not exist"
                ));
            }
            Some(Some(p)) => {
                return Err(format!(
                    "scenes[{scene_index}].nodes lists nodes[{r}], which is a child of nodes[{p}]"
                ));
            }
            Some(None) => stack.push((r, Mat4::IDENTITY)),
        }
    }
    while let Some((i, parent_world)) = stack.pop() {
        let node = root
            .nodes
            .get(i)
            .ok_or_else(|| format!("node {i} does not exist"))?;
        let seen_slot = seen
            .get_mut(i)
            .ok_or_else(|| format!("node {i} does not exist"))?;
        if *seen_slot {
            return Err(format!(
                "scenes[{scene_index}].nodes lists nodes[{i}] twice"
            ));
        }
        *seen_slot = true;
        let world = parent_world * local_transform(node);
        if !world.is_finite() {
            return Err(format!("nodes[{i}]: world transform is not finite"));
        }
        for c in node.children.iter().flatten().rev() {
            stack.push((c.value(), world));
        }
        placed.push(Placed { node: i, world });
    }
    Ok(placed)
}

/// Why a camera's projection cannot make an image (glTF 2.0 section 5.12/5.13 ranges), if it
/// cannot: a field of view outside (0, pi), a near plane not in front of the camera, a far
/// plane not beyond it, a zero or non-finite aspect ratio or magnification.
fn projection_problem(p: &Projection) -> Option<String> {
    let positive = |v: f32| v.is_finite() && v > 0.0;
    match *p {
        Projection::Perspective {
            yfov,
            aspect_ratio,
            znear,
            zfar,
        } => {
            if !(positive(yfov) && yfov < std::f32::consts::PI) {
                Some(format!("perspective.yfov {yfov} is not in (0, pi)"))
            } else if !positive(znear) {
                Some(format!("perspective.znear {znear} is not positive"))
            } else if let Some(f) = zfar.filter(|&f| !(f.is_finite() && f > znear)) {
                Some(format!("perspective.zfar {f} is not beyond znear {znear}"))
            } else {
                aspect_ratio
                    .filter(|&a| !positive(a))
                    .map(|a| format!("perspective.aspectRatio {a} is not positive"))
            }
        }
        Projection::Orthographic {
            xmag,
            ymag,
            znear,
            zfar,
        } => {
            if !(xmag.is_finite() && ymag.is_finite() && xmag != 0.0 && ymag != 0.0) {
                Some(format!(
                    "orthographic.xmag {xmag} / ymag {ymag} must be finite and not zero"
                ))
            } else if !(znear.is_finite() && znear >= 0.0) {
                Some(format!("orthographic.znear {znear} is negative"))
            } else if !(zfar.is_finite() && zfar > znear) {
                Some(format!(
                    "orthographic.zfar {zfar} is not beyond znear {znear}"
                ))
            } else {
                None
            }
        }
    }
}

/// Removes scale (and shear) from a camera's world matrix: the -Z view axis keeps its
/// direction, +Y is made orthogonal to it, X completes a right-handed frame.
fn orthonormalize(m: &Mat4) -> Mat4 {
    let z = unit(m.z_axis.truncate()).unwrap_or(Vec3::Z);
    let y0 = m.y_axis.truncate();
    let y = unit(y0 - z * y0.dot(z)).unwrap_or_else(|| z.any_orthonormal_vector());
    let x = y.cross(z);
    Mat4::from_cols(
        x.extend(0.0),
        y.extend(0.0),
        z.extend(0.0),
        m.w_axis.truncate().extend(1.0),
    )
}

// ---------------------------------------------------------------------------------------------
// Geometry
// ---------------------------------------------------------------------------------------------

/// Triangles (vertex-index triples) of a primitive's vertex sequence, per glTF 2.0 section
/// 3.7.2.1: strips alternate winding so every triangle keeps the first one's orientation;
/// fans pivot on the first vertex. Other modes give no triangles.
pub(crate) fn triangulate(mode: Mode, v: &[u32]) -> Vec<[u32; 3]> {
    match mode {
        Mode::Triangles => v.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
        Mode::TriangleStrip => v
            .windows(3)
            .enumerate()
            .map(|(i, w)| {
                if i % 2 == 0 {
                    [w[0], w[1], w[2]]
                } else {
                    [w[0], w[2], w[1]]
                }
            })
            .collect(),
        Mode::TriangleFan => match v.split_first() {
            Some((&first, rest)) => rest.windows(2).map(|w| [w[0], w[1], first]).collect(),
            None => Vec::new(),
        },
        _ => Vec::new(),
    }
}

/// Triangles a primitive of `mode` draws from `n` vertices (indices, or positions when
/// non-indexed). None for modes gpurad skips.
fn triangle_count(mode: Mode, n: u64) -> Option<u64> {
    match mode {
        Mode::Triangles => Some(n / 3),
        Mode::TriangleStrip | Mode::TriangleFan => Some(n.saturating_sub(2)),
        _ => None,
    }
}

fn mode_name(mode: Mode) -> &'static str {
    match mode {
        Mode::Points => "POINTS",
        Mode::Lines => "LINES",
        Mode::LineLoop => "LINE_LOOP",
        Mode::LineStrip => "LINE_STRIP",
        Mode::Triangles => "TRIANGLES",
        Mode::TriangleStrip => "TRIANGLE_STRIP",
        Mode::TriangleFan => "TRIANGLE_FAN",
    }
}

/// A primitive decoded in its mesh's local space, shared by every instance that draws it.
struct LocalPrim {
    positions: Vec<Vec3>,
    normals: Option<Vec<Vec3>>,
    uv_base: Option<Vec<Vec2>>,
    uv_emissive: Option<Vec<Vec2>>,
    colors: Option<Vec<Vec4>>,
    triangles: Vec<[u32; 3]>,
    material: u32,
}

/// Appends `prim` transformed by `world` to `scene`: corners swapped where the transform
/// mirrors (so front faces stay counter-clockwise), normals by the inverse transpose, flat
/// normals where the file has none (or they are unusable), zero-area triangles dropped.
fn emit(scene: &mut Scene, prim: &LocalPrim, world: &Mat4, node: usize) -> Result<(), String> {
    let m3 = Mat3::from_mat4(*world);
    let det = m3.determinant();
    let mirrored = det < 0.0;
    let normal_matrix = if det != 0.0 && det.is_finite() {
        m3.inverse().transpose()
    } else {
        m3
    };

    // Transform each vertex once, not once per corner.
    let wp: Vec<Vec3> = prim
        .positions
        .iter()
        .map(|&p| world.transform_point3(p))
        .collect();
    if wp.iter().any(|p| !p.is_finite()) {
        return Err(format!(
            "nodes[{node}]: transformed vertex positions are not finite"
        ));
    }
    if let Some(p) = wp.iter().find(|p| p.abs().max_element() > MAX_COORDINATE) {
        return Err(format!(
            "nodes[{node}]: transformed vertex position {p} is beyond gpurad's coordinate limit {MAX_COORDINATE:e}"
        ));
    }
    let wn: Option<Vec<Vec3>> = prim.normals.as_ref().map(|ns| {
        ns.iter()
            .map(|&n| unit(normal_matrix * n).unwrap_or(Vec3::ZERO))
            .collect()
    });

    for tri in &prim.triangles {
        let corners = if mirrored {
            [tri[0], tri[2], tri[1]]
        } else {
            *tri
        };
        let [a, b, c] = corners.map(|i| wp.get(i as usize).copied());
        let (Some(a), Some(b), Some(c)) = (a, b, c) else {
            return Err(format!("nodes[{node}]: triangle index out of range"));
        };
        // Degenerate = the two edges are (numerically) parallel or zero. Normalising the edges
        // first keeps the test scale-free and the cross product from overflowing.
        let (e1, e2) = ((b - a).normalize_or_zero(), (c - a).normalize_or_zero());
        let cross = e1.cross(e2);
        let sine = cross.length();
        if sine.is_nan() || sine <= f32::EPSILON {
            scene.stats.degenerate += 1;
            continue;
        }
        let flat = cross.normalize();
        for (k, &i) in corners.iter().enumerate() {
            let i = i as usize;
            scene.positions.push([a, b, c][k]);
            let n = wn.as_ref().and_then(|w| w.get(i)).copied();
            scene.normals.push(
                n.filter(|n| n.is_finite() && *n != Vec3::ZERO)
                    .unwrap_or(flat),
            );
            let uv = |set: &Option<Vec<Vec2>>| {
                set.as_ref()
                    .and_then(|s| s.get(i))
                    .copied()
                    .filter(|u| u.is_finite())
                    .unwrap_or(Vec2::ZERO)
            };
            scene.uv_base.push(uv(&prim.uv_base));
            scene.uv_emissive.push(uv(&prim.uv_emissive));
            scene.colors.push(
                prim.colors
                    .as_ref()
                    .and_then(|s| s.get(i))
                    .copied()
                    .filter(|c| c.is_finite())
                    .unwrap_or(Vec4::ONE),
            );
        }
        scene.material_ids.push(prim.material);
    }
    Ok(())
}

/// A material's alphaMode (glTF 2.0, 3.9.4 "Alpha Coverage"): MASK with its alphaCutoff
/// (0.5 by default; the surface is there where alpha >= alphaCutoff), BLEND (alpha as
/// coverage: `AlphaMode::Blend`), or OPAQUE.
fn alpha_mode(label: &str, m: &json::Material) -> std::result::Result<AlphaMode, String> {
    use json::material::AlphaMode as Json;
    match &m.alpha_mode {
        Checked::Valid(Json::Mask) => {
            let cutoff = m.alpha_cutoff.map_or(0.5, |c| c.0);
            // The schema's minimum is 0; a cutoff of NaN or infinity would make every
            // point of the surface vanish or stay for no reason the file states.
            if !cutoff.is_finite() || cutoff < 0.0 {
                return Err(format!(
                    "{label}: alphaCutoff {cutoff} is not a finite number >= 0"
                ));
            }
            Ok(AlphaMode::Mask { cutoff })
        }
        Checked::Valid(Json::Blend) => Ok(AlphaMode::Blend),
        _ => Ok(AlphaMode::Opaque),
    }
}

/// `materials[3] "Wood"`: how warnings name a material (index and, if any, the name).
fn material_label(mi: usize, name: Option<&str>) -> String {
    match name {
        Some(n) if !n.is_empty() => format!("materials[{mi}] {:?}", abbreviated(n)),
        _ => format!("materials[{mi}]"),
    }
}

fn vec2_at(f: &Floats, i: usize) -> Vec2 {
    match f.get(i) {
        [x, y, ..] => Vec2::new(*x, *y),
        _ => Vec2::ZERO,
    }
}

fn vec3_at(f: &Floats, i: usize) -> Vec3 {
    match f.get(i) {
        [x, y, z, ..] => Vec3::new(*x, *y, *z),
        _ => Vec3::ZERO,
    }
}

fn vec4_at(f: &Floats, i: usize, default_w: f32) -> Vec4 {
    match f.get(i) {
        [x, y, z, w, ..] => Vec4::new(*x, *y, *z, *w),
        [x, y, z] => Vec4::new(*x, *y, *z, default_w),
        _ => Vec4::ZERO,
    }
}

// ---------------------------------------------------------------------------------------------
// The loader
// ---------------------------------------------------------------------------------------------

/// A node instance that draws a mesh.
struct Draw {
    node: usize,
    mesh: usize,
    world: Mat4,
    /// EXT_mesh_gpu_instancing copies (None = the node's own transform only).
    instances: Option<u64>,
}

/// A material as placed in `Scene::materials`, with the UV sets its textures read.
#[derive(Clone, Copy)]
struct MaterialSlot {
    id: u32,
    base_set: u32,
    emissive_set: u32,
}

struct Loader<'a> {
    root: &'a json::Root,
    path: &'a Path,
    resolver: Resolver<'a>,
    buffers: Buffers<'a>,
    scene: Scene,
    /// glTF texture index -> index in `scene.textures` (None = skipped as unsupported).
    textures: HashMap<usize, Option<u32>>,
}

impl Loader<'_> {
    fn unsupported(&mut self, what: impl Into<String>, why: impl Into<String>) {
        self.scene.stats.unsupported.push(Unsupported {
            what: what.into(),
            why: why.into(),
        });
    }

    fn run(mut self, opts: &LoadOptions) -> Result<Scene, String> {
        let root = self.root;
        self.note_ignored_extensions();

        if root.scenes.is_empty() {
            if let Some(s) = opts.scene {
                return Err(format!(
                    "scene {s} was requested but the file has no scenes"
                ));
            }
            if !root.meshes.is_empty() {
                log::warn!(
                    "{}: the file has meshes but no scenes: nothing to draw",
                    self.path.display()
                );
            }
            return Ok(self.scene);
        }
        let scene_index = match opts.scene {
            Some(s) if s >= root.scenes.len() => {
                return Err(format!(
                    "scene {s} was requested but the file has {} scene(s)",
                    root.scenes.len()
                ));
            }
            Some(s) => s,
            None => root.scene.map_or(0, |s| s.value()),
        };
        self.scene.stats.scene_index = scene_index;

        let parent = check_node_graph(root)?;
        let placed = walk_scene(root, scene_index, &parent)?;
        let mut draws = Vec::new();
        for p in &placed {
            let node = root
                .nodes
                .get(p.node)
                .ok_or_else(|| format!("nodes[{}] does not exist", p.node))?;
            if let Some(mesh) = node.mesh {
                let instances = self.instance_count(p.node, node)?;
                draws.push(Draw {
                    node: p.node,
                    mesh: mesh.value(),
                    world: p.world,
                    instances,
                });
            }
            self.place_light(p, node);
            self.place_camera(p, node);
        }

        let used = self.count_triangles(&draws)?;
        let slots = self.build_materials(&used)?;
        self.build_geometry(&draws, &slots)?;
        Ok(self.scene)
    }

    /// Optional extensions gpurad does not use: one info line, one Unsupported entry each.
    fn note_ignored_extensions(&mut self) {
        let mut ignored: Vec<&str> = Vec::new();
        for e in &self.root.extensions_used {
            if !SUPPORTED_EXTENSIONS.contains(&e.as_str()) && !ignored.contains(&e.as_str()) {
                ignored.push(e);
            }
        }
        if ignored.is_empty() {
            return;
        }
        log::info!(
            "{}: ignoring optional extensions gpurad does not implement: {}",
            self.path.display(),
            ignored.join(", ")
        );
        for e in ignored {
            self.unsupported(e, "optional extension gpurad does not implement; ignored");
        }
    }

    /// The EXT_mesh_gpu_instancing attribute accessors of `node`: (name, accessor index).
    fn instancing_attributes(
        &self,
        ni: usize,
        node: &json::Node,
    ) -> Result<Vec<(&'static str, usize)>, String> {
        let Some(ext) = node
            .extensions
            .as_ref()
            .and_then(|e| e.others.get("EXT_mesh_gpu_instancing"))
        else {
            return Ok(Vec::new());
        };
        let what = format!("nodes[{ni}].extensions.EXT_mesh_gpu_instancing");
        let attrs = ext
            .get("attributes")
            .and_then(|a| a.as_object())
            .ok_or_else(|| format!("{what}: no attributes object"))?;
        let mut out = Vec::new();
        for name in ["TRANSLATION", "ROTATION", "SCALE"] {
            if let Some(v) = attrs.get(name) {
                let idx = v
                    .as_u64()
                    .and_then(|i| usize::try_from(i).ok())
                    .filter(|&i| i < self.root.accessors.len())
                    .ok_or_else(|| {
                        format!("{what}.attributes.{name}: {v} is not an accessor index")
                    })?;
                out.push((name, idx));
            }
        }
        Ok(out)
    }

    /// How many instancing copies `node` draws (None = not instanced).
    fn instance_count(&self, ni: usize, node: &json::Node) -> Result<Option<u64>, String> {
        let attrs = self.instancing_attributes(ni, node)?;
        let counts: Vec<u64> = attrs
            .iter()
            .map(|&(_, a)| accessor::count(self.root, a).unwrap_or(0))
            .collect();
        match counts.split_first() {
            None => Ok(None),
            Some((&first, rest)) if rest.iter().all(|&c| c == first) => Ok(Some(first)),
            Some(_) => Err(format!(
                "nodes[{ni}].extensions.EXT_mesh_gpu_instancing: attribute counts differ ({counts:?})"
            )),
        }
    }

    /// The per-instance transforms T * R * S of an instanced node.
    fn instance_transforms(&self, ni: usize) -> Result<Vec<Mat4>, String> {
        let node = self
            .root
            .nodes
            .get(ni)
            .ok_or_else(|| format!("nodes[{ni}] does not exist"))?;
        let attrs = self.instancing_attributes(ni, node)?;
        let what = format!("nodes[{ni}].extensions.EXT_mesh_gpu_instancing.attributes");
        let (mut t, mut r, mut s) = (None, None, None);
        for (name, idx) in attrs {
            let f = accessor::read_f32(self.root, &self.buffers, idx)?;
            let want = if name == "ROTATION" { 4 } else { 3 };
            if f.components != want {
                return Err(format!(
                    "{what}.{name}: accessors[{idx}] has {} components, expected {want}",
                    f.components
                ));
            }
            match name {
                "TRANSLATION" => t = Some(f),
                "ROTATION" => r = Some(f),
                _ => s = Some(f),
            }
        }
        let n = [&t, &r, &s]
            .iter()
            .filter_map(|f| f.as_ref().map(Floats::len))
            .max()
            .unwrap_or(0);
        Ok((0..n)
            .map(|i| {
                let tr = t.as_ref().map_or(Vec3::ZERO, |f| vec3_at(f, i));
                let sc = s.as_ref().map_or(Vec3::ONE, |f| vec3_at(f, i));
                let rot = r
                    .as_ref()
                    .map_or(Quat::IDENTITY, |f| unit_quat(vec4_at(f, i, 1.0)));
                Mat4::from_scale_rotation_translation(sc, rot, tr)
            })
            .collect())
    }

    fn place_light(&mut self, p: &Placed, node: &json::Node) {
        let Some(li) = node
            .extensions
            .as_ref()
            .and_then(|e| e.khr_lights_punctual.as_ref())
            .map(|l| l.light.value())
        else {
            return;
        };
        let Some(light) = self
            .root
            .extensions
            .as_ref()
            .and_then(|e| e.khr_lights_punctual.as_ref())
            .and_then(|l| l.lights.get(li))
        else {
            self.unsupported(
                format!("nodes[{}] light {li}", p.node),
                "light does not exist; skipped",
            );
            return;
        };
        use json::extensions::scene::khr_lights_punctual::Type;
        let kind = match light.type_ {
            Checked::Valid(Type::Directional) => LightKind::Directional,
            Checked::Valid(Type::Point) => LightKind::Point,
            Checked::Valid(Type::Spot) => {
                // Spec defaults when the spot object is absent: inner 0, outer pi/4.
                let (inner, outer) = light
                    .spot
                    .as_ref()
                    .map_or((0.0, std::f32::consts::FRAC_PI_4), |s| {
                        (s.inner_cone_angle, s.outer_cone_angle)
                    });
                LightKind::Spot {
                    inner_cone_angle: inner,
                    outer_cone_angle: outer,
                }
            }
            Checked::Invalid => {
                self.unsupported(
                    format!("extensions.KHR_lights_punctual.lights[{li}]"),
                    "light type is not directional, point or spot; skipped",
                );
                return;
            }
        };
        let name = light
            .name
            .clone()
            .or_else(|| self.root.nodes.get(p.node).and_then(|n| n.name.clone()))
            .unwrap_or_else(|| format!("lights[{li}]"));
        let label = format!("extensions.KHR_lights_punctual.lights[{li}]");
        let Some((kind, color, intensity)) =
            self.usable_light(&label, kind, Vec3::from_array(light.color), light.intensity)
        else {
            return;
        };
        let direction = unit(p.world.transform_vector3(Vec3::NEG_Z)).unwrap_or(Vec3::NEG_Z);
        self.scene.lights.push(Light {
            name,
            kind,
            color,
            intensity,
            range: light.range.filter(|r| r.is_finite() && *r > 0.0),
            position: p.world.w_axis.truncate(),
            direction,
        });
    }

    /// A light's kind, colour and intensity made usable: negative colour or intensity (negative
    /// light) clamped to zero, spot cones put in 0 <= inner < outer <= pi/2 as the extension
    /// requires, each with a warning. None (the light skipped, with a warning and an
    /// Unsupported entry) when a value is not finite or the cone is empty.
    fn usable_light(
        &mut self,
        label: &str,
        kind: LightKind,
        color: Vec3,
        intensity: f32,
    ) -> Option<(LightKind, Vec3, f32)> {
        let file = self.path.display().to_string();
        let cone_finite = match kind {
            LightKind::Spot {
                inner_cone_angle: i,
                outer_cone_angle: o,
            } => i.is_finite() && o.is_finite(),
            _ => true,
        };
        if !color.is_finite() || !intensity.is_finite() || !cone_finite {
            log::warn!(
                "{file}: {label}: colour, intensity or cone angle is not finite; light skipped"
            );
            self.unsupported(
                label,
                "colour, intensity or cone angle is not finite; skipped",
            );
            return None;
        }
        let clamped = color.max(Vec3::ZERO);
        if clamped != color {
            log::warn!("{file}: {label}: colour {color} is negative; clamped to {clamped}");
        }
        if intensity < 0.0 {
            log::warn!("{file}: {label}: intensity {intensity} is negative; clamped to 0");
        }
        let kind = match kind {
            LightKind::Spot {
                inner_cone_angle: inner,
                outer_cone_angle: outer,
            } => {
                let half_pi = std::f32::consts::FRAC_PI_2;
                if outer <= 0.0 {
                    log::warn!(
                        "{file}: {label}: outerConeAngle {outer} lights nothing; light skipped"
                    );
                    self.unsupported(label, "spot light with an empty cone; skipped");
                    return None;
                }
                let o = outer.min(half_pi);
                // Just inside the outer cone when inner >= outer: the hard-edged spot the
                // file most likely means.
                let i = inner.clamp(0.0, o * (1.0 - 1e-3));
                if (i, o) != (inner, outer) {
                    log::warn!(
                        "{file}: {label}: spot cone angles inner {inner}, outer {outer} are outside 0 <= inner < outer <= pi/2; clamped to {i}, {o}"
                    );
                }
                LightKind::Spot {
                    inner_cone_angle: i,
                    outer_cone_angle: o,
                }
            }
            other => other,
        };
        Some((kind, clamped, intensity.max(0.0)))
    }

    fn place_camera(&mut self, p: &Placed, node: &json::Node) {
        let Some(ci) = node.camera.map(|c| c.value()) else {
            return;
        };
        let Some(cam) = self.root.cameras.get(ci) else {
            return;
        };
        use json::camera::Type;
        let projection = match (&cam.type_, &cam.perspective, &cam.orthographic) {
            (Checked::Valid(Type::Perspective), Some(pc), _) => Projection::Perspective {
                yfov: pc.yfov,
                aspect_ratio: pc.aspect_ratio,
                znear: pc.znear,
                zfar: pc.zfar,
            },
            (Checked::Valid(Type::Orthographic), _, Some(o)) => Projection::Orthographic {
                xmag: o.xmag,
                ymag: o.ymag,
                znear: o.znear,
                zfar: o.zfar,
            },
            _ => {
                self.unsupported(
                    format!("cameras[{ci}]"),
                    "camera type without matching parameters; skipped",
                );
                return;
            }
        };
        if let Some(why) = projection_problem(&projection) {
            log::warn!(
                "{}: cameras[{ci}]: {why}; camera skipped",
                self.path.display()
            );
            self.unsupported(format!("cameras[{ci}]"), format!("{why}; skipped"));
            return;
        }
        let name = cam
            .name
            .clone()
            .or_else(|| node.name.clone())
            .unwrap_or_else(|| format!("cameras[{ci}]"));
        self.scene.cameras.push(Camera {
            name,
            projection,
            world_from_camera: orthonormalize(&p.world),
        });
    }

    /// Counts `stats.triangles_drawn` from accessor counts alone (nothing decoded yet) and
    /// refuses scenes over MAX_TRIANGLES. Returns the glTF materials the drawn triangles use
    /// (None = the default material).
    fn count_triangles(&mut self, draws: &[Draw]) -> Result<BTreeSet<Option<usize>>, String> {
        let root = self.root;
        let mut total: u64 = 0;
        let mut used = BTreeSet::new();
        let mut skipped_modes: BTreeMap<(usize, usize), Mode> = BTreeMap::new();
        let mut no_position: BTreeSet<(usize, usize)> = BTreeSet::new();
        for d in draws {
            let mesh = root
                .meshes
                .get(d.mesh)
                .ok_or_else(|| format!("meshes[{}] does not exist", d.mesh))?;
            let copies = d.instances.unwrap_or(1);
            for (pi, prim) in mesh.primitives.iter().enumerate() {
                let Checked::Valid(mode) = prim.mode else {
                    continue;
                };
                let Some(pos) = prim.attributes.get(&Checked::Valid(Semantic::Positions)) else {
                    no_position.insert((d.mesh, pi));
                    continue;
                };
                let n = match prim.indices {
                    Some(ix) => accessor::count(root, ix.value()),
                    None => accessor::count(root, pos.value()),
                }
                .unwrap_or(0);
                let Some(tris) = triangle_count(mode, n) else {
                    skipped_modes.insert((d.mesh, pi), mode);
                    continue;
                };
                total = total.saturating_add(tris.saturating_mul(copies));
                if tris > 0 && copies > 0 {
                    used.insert(prim.material.map(|m| m.value()));
                }
            }
        }
        self.scene.stats.triangles_drawn = total;
        if total > MAX_TRIANGLES {
            return Err(format!(
                "scenes[{}] draws {total} triangles, more than gpurad's limit of {MAX_TRIANGLES}",
                self.scene.stats.scene_index
            ));
        }
        if !skipped_modes.is_empty() {
            let mut names: Vec<&str> = skipped_modes.values().map(|&m| mode_name(m)).collect();
            names.sort_unstable();
            names.dedup();
            let what = format!(
                "{} primitives of mode {}",
                skipped_modes.len(),
                names.join("/")
            );
            log::warn!(
                "{}: skipping {what}: gpurad renders only triangles",
                self.path.display()
            );
            self.unsupported(what, "gpurad renders only triangles; skipped");
        }
        if !no_position.is_empty() {
            self.unsupported(
                format!("{} primitives without POSITION", no_position.len()),
                "nothing to draw; skipped",
            );
        }
        Ok(used)
    }

    /// Builds `scene.materials` from the used glTF materials (in file order, then the default
    /// material if any primitive has none), decoding only the textures they reference.
    fn build_materials(
        &mut self,
        used: &BTreeSet<Option<usize>>,
    ) -> Result<HashMap<Option<usize>, MaterialSlot>, String> {
        let mut slots = HashMap::new();
        // BTreeSet orders None first; the default material goes last.
        for &mi in used
            .iter()
            .filter(|m| m.is_some())
            .chain(used.iter().filter(|m| m.is_none()))
        {
            let id = u32::try_from(self.scene.materials.len())
                .map_err(|_| "too many materials".to_string())?;
            let (material, base_set, emissive_set) = match mi {
                Some(mi) => self.material(mi)?,
                None => (Material::default(), 0, 0),
            };
            self.scene.materials.push(material);
            slots.insert(
                mi,
                MaterialSlot {
                    id,
                    base_set,
                    emissive_set,
                },
            );
        }
        Ok(slots)
    }

    /// `materials[mi]` and the UV sets of its base-colour and emissive textures.
    fn material(&mut self, mi: usize) -> Result<(Material, u32, u32), String> {
        let m = self
            .root
            .materials
            .get(mi)
            .ok_or_else(|| format!("materials[{mi}] does not exist"))?;
        let pbr = &m.pbr_metallic_roughness;
        let base_color = Vec4::from_array(pbr.base_color_factor.0);
        let strength = m
            .extensions
            .as_ref()
            .and_then(|e| e.emissive_strength.as_ref())
            .map_or(1.0, |s| s.emissive_strength.0);
        let emissive = Vec3::from_array(m.emissive_factor.0) * strength;
        if !base_color.is_finite() || !emissive.is_finite() {
            return Err(format!(
                "materials[{mi}]: baseColorFactor or emissive factor is not finite"
            ));
        }
        let label = material_label(mi, m.name.as_deref());
        let alpha_mode = alpha_mode(&label, m)?;
        let base_color = self.usable_base_color(&label, base_color);
        let emissive = self.usable_emission(&label, emissive);
        let (base_tex, base_set) = match &pbr.base_color_texture {
            Some(info) => self.texture_ref(info)?,
            None => (None, 0),
        };
        let (emissive_tex, mut emissive_set) = match &m.emissive_texture {
            Some(info) => self.texture_ref(info)?,
            None => (None, 0),
        };
        let mut base_set = base_set;
        let transmission = match m
            .extensions
            .as_ref()
            .and_then(|e| e.others.get("KHR_materials_transmission"))
        {
            Some(ext) => {
                let used = (
                    pbr.base_color_texture.is_some(),
                    m.emissive_texture.is_some(),
                );
                self.transmission(&label, ext, used, (&mut base_set, &mut emissive_set))?
            }
            None => None,
        };
        let material = Material {
            name: m.name.clone().unwrap_or_else(|| format!("materials[{mi}]")),
            base_color,
            base_color_texture: base_tex,
            emissive,
            emissive_texture: emissive_tex,
            double_sided: m.double_sided,
            alpha_mode,
            transmission,
        };
        Ok((material, base_set, emissive_set))
    }

    /// A material's KHR_materials_transmission (`ext`, its JSON object): the factor (0 by
    /// default; clamped to [0, 1] with a warning, refused when not a finite number) and the
    /// texture. The scene keeps two UV sets per corner (`UvSet`): the texture reads whichever
    /// of them holds its TEXCOORD set, or takes one that no texture of the material uses
    /// (`used`: whether the base-colour and the emissive texture are there; `sets` updated
    /// to match); where both hold other sets, the factor alone is used, with a warning and an
    /// Unsupported entry. None where the factor is 0: nothing passes.
    fn transmission(
        &mut self,
        label: &str,
        ext: &serde_json::Value,
        used: (bool, bool),
        sets: (&mut u32, &mut u32),
    ) -> Result<Option<Transmission>, String> {
        let what = format!("{label}: KHR_materials_transmission");
        let factor = match ext.get("transmissionFactor") {
            None => 0.0,
            Some(v) => match v.as_f64() {
                Some(f) if f.is_finite() => f,
                _ => {
                    return Err(format!(
                        "{what}: transmissionFactor {v} is not a finite number"
                    ));
                }
            },
        };
        let in_range = factor.clamp(0.0, 1.0);
        let clamped = in_range as f32;
        if in_range != factor {
            log::warn!(
                "{}: {what}: transmissionFactor {factor} is outside [0, 1]; clamped to {clamped}",
                self.path.display()
            );
        }
        if clamped == 0.0 {
            return Ok(None);
        }
        let mut texture = None;
        let mut uv = UvSet::Base;
        if let Some(t) = ext.get("transmissionTexture") {
            let info: json::texture::Info = serde_json::from_value(t.clone()).map_err(|e| {
                format!("{what}: transmissionTexture: {}", one_line(&e.to_string()))
            })?;
            let (tex, set) = self
                .texture_ref(&info)
                .map_err(|e| format!("{what}: transmissionTexture: {e}"))?;
            let (base_set, emissive_set) = sets;
            let slot = if set == *base_set || !used.0 {
                *base_set = set;
                Some(UvSet::Base)
            } else if set == *emissive_set || !used.1 {
                *emissive_set = set;
                Some(UvSet::Emissive)
            } else {
                None
            };
            match slot {
                Some(s) => {
                    texture = tex;
                    uv = s;
                }
                None => {
                    log::warn!(
                        "{}: {what}: transmissionTexture reads TEXCOORD_{set}, beside the base \
                         colour's and the emissive texture's own sets; the factor alone is used",
                        self.path.display()
                    );
                    self.unsupported(
                        format!("{what}.transmissionTexture"),
                        format!("a third UV set (TEXCOORD_{set}); the factor alone is used"),
                    );
                }
            }
        }
        Ok(Some(Transmission {
            factor: clamped,
            texture,
            uv,
        }))
    }

    /// `base_color` with its RGB capped to [0, MAX_ALBEDO] and alpha to [0, 1]. glTF allows
    /// an albedo of 1 (the default), but radiosity cannot converge on one (see MAX_ALBEDO);
    /// values outside [0, 1] are invalid glTF. Either way the material loads, with a warning.
    fn usable_base_color(&self, label: &str, base_color: Vec4) -> Vec4 {
        let rgb = base_color.truncate();
        let capped = rgb.clamp(Vec3::ZERO, Vec3::splat(MAX_ALBEDO));
        if capped != rgb {
            log::warn!(
                "{}: {label}: baseColorFactor ({}, {}, {}) is outside [0, {MAX_ALBEDO}] (radiosity needs an albedo below 1); clamped to ({}, {}, {})",
                self.path.display(),
                rgb.x,
                rgb.y,
                rgb.z,
                capped.x,
                capped.y,
                capped.z
            );
        }
        let alpha = base_color.w.clamp(0.0, 1.0);
        if alpha != base_color.w {
            log::warn!(
                "{}: {label}: baseColorFactor alpha {} is outside [0, 1]; clamped to {alpha}",
                self.path.display(),
                base_color.w
            );
        }
        capped.extend(alpha)
    }

    /// `emissive` with negative components (negative light, from a negative emissiveFactor or
    /// emissiveStrength) set to zero, with a warning.
    fn usable_emission(&self, label: &str, emissive: Vec3) -> Vec3 {
        let clamped = emissive.max(Vec3::ZERO);
        if clamped != emissive {
            log::warn!(
                "{}: {label}: emission ({}, {}, {}) is negative; clamped to ({}, {}, {})",
                self.path.display(),
                emissive.x,
                emissive.y,
                emissive.z,
                clamped.x,
                clamped.y,
                clamped.z
            );
        }
        clamped
    }

    /// A material's textureInfo: the decoded texture (None if skipped) with its
    /// KHR_texture_transform, and the UV set to read (the extension's texCoord overrides).
    fn texture_ref(
        &mut self,
        info: &json::texture::Info,
    ) -> Result<(Option<TextureRef>, u32), String> {
        let tt = info
            .extensions
            .as_ref()
            .and_then(|e| e.texture_transform.as_ref());
        let set = tt.and_then(|t| t.tex_coord).unwrap_or(info.tex_coord);
        let transform = tt.map_or(texture::IDENTITY_UV, |t| {
            texture::transform_matrix(t.offset.0, t.rotation.0, t.scale.0)
        });
        let transform = if transform.iter().flatten().all(|x| x.is_finite()) {
            transform
        } else {
            log::warn!(
                "{}: textures[{}]: KHR_texture_transform is not finite; the identity is used",
                self.path.display(),
                info.index.value()
            );
            texture::IDENTITY_UV
        };
        let tex = self.texture(info.index.value())?;
        Ok((tex.map(|texture| TextureRef { texture, transform }), set))
    }

    /// `textures[ti]` decoded into `scene.textures` (once), or None if its image format is one
    /// gpurad does not decode.
    fn texture(&mut self, ti: usize) -> Result<Option<u32>, String> {
        if let Some(&done) = self.textures.get(&ti) {
            return Ok(done);
        }
        let root = self.root;
        let tex = root
            .textures
            .get(ti)
            .ok_or_else(|| format!("textures[{ti}] does not exist"))?;
        let src = tex.source.value();
        let result = match root.images.get(src) {
            None => {
                // No core source: at most an extension image (KHR_texture_basisu, ...).
                let exts: Vec<&str> = tex
                    .extensions
                    .iter()
                    .flat_map(|e| e.others.keys().map(String::as_str))
                    .collect();
                let why = if exts.is_empty() {
                    "no source image; materials use their factors".to_string()
                } else {
                    format!(
                        "image only through {}, which gpurad does not decode; materials use their factors",
                        exts.join(", ")
                    )
                };
                self.unsupported(format!("textures[{ti}]"), why);
                None
            }
            Some(img) => {
                let (bytes, mime) = self.image_bytes(src, img)?;
                match texture::decode_image(&bytes, mime.as_deref()) {
                    Ok(d) => {
                        let (wrap_s, wrap_t, nearest) =
                            texture::sampler_params(root, tex.sampler.map(|s| s.value()));
                        let name = tex
                            .name
                            .clone()
                            .or_else(|| img.name.clone())
                            .or_else(|| img.uri.clone().filter(|u| !u.starts_with("data:")))
                            .unwrap_or_else(|| format!("textures[{ti}]"));
                        let id = u32::try_from(self.scene.textures.len())
                            .map_err(|_| "too many textures".to_string())?;
                        self.scene.textures.push(Texture {
                            name,
                            width: d.width,
                            height: d.height,
                            rgba8: d.rgba8,
                            wrap_s,
                            wrap_t,
                            nearest,
                        });
                        Some(id)
                    }
                    Err(ImageProblem::Unsupported(kind)) => {
                        self.unsupported(
                            format!("textures[{ti}] (images[{src}])"),
                            format!("{kind} is not decoded by gpurad (PNG and JPEG only); materials use their factors"),
                        );
                        None
                    }
                    Err(ImageProblem::Invalid(msg)) => return Err(format!("images[{src}]: {msg}")),
                }
            }
        };
        self.textures.insert(ti, result);
        Ok(result)
    }

    /// The encoded bytes of `images[ii]` and its MIME type if known.
    fn image_bytes(
        &self,
        ii: usize,
        img: &json::Image,
    ) -> Result<(Cow<'_, [u8]>, Option<String>), String> {
        let what = format!("images[{ii}]");
        let declared = img.mime_type.as_ref().map(|m| m.0.clone());
        if let Some(uri) = &img.uri {
            return match self.resolver.resolve(uri, &format!("{what}.uri"))? {
                UriTarget::Data { mime, bytes } => Ok((
                    Cow::Owned(bytes),
                    Some(mime).filter(|m| !m.is_empty()).or(declared),
                )),
                UriTarget::File(p) => Ok((
                    Cow::Owned(read_file(&p, MAX_RESOURCE_BYTES, &what)?),
                    declared,
                )),
            };
        }
        match img.buffer_view {
            Some(bv) => {
                let (bytes, _) = accessor::view_bytes(self.root, &self.buffers, bv.value())?;
                Ok((Cow::Borrowed(bytes), declared))
            }
            None => Err(format!("{what} has neither uri nor bufferView")),
        }
    }

    /// Decodes every drawn primitive once and appends each instance to the scene.
    fn build_geometry(
        &mut self,
        draws: &[Draw],
        slots: &HashMap<Option<usize>, MaterialSlot>,
    ) -> Result<(), String> {
        // No reserve from `stats.triangles_drawn`: that count comes from the accessors'
        // declared counts, before any data is checked, so a file declaring 33 million
        // triangles it does not contain had 5.3 GiB reserved before its first accessor was
        // refused (found by tests/mutation.rs). The vectors grow with what is really kept.
        let mut cache: HashMap<(usize, usize), LocalPrim> = HashMap::new();
        for d in draws {
            let Some(mesh) = self.root.meshes.get(d.mesh) else {
                continue;
            };
            let transforms = match d.instances {
                Some(_) => self
                    .instance_transforms(d.node)?
                    .into_iter()
                    .map(|m| d.world * m)
                    .collect(),
                None => vec![d.world],
            };
            for (pi, prim) in mesh.primitives.iter().enumerate() {
                let Checked::Valid(mode) = prim.mode else {
                    continue;
                };
                if triangle_count(mode, 0).is_none()
                    || !prim
                        .attributes
                        .contains_key(&Checked::Valid(Semantic::Positions))
                {
                    continue;
                }
                let local = match cache.entry((d.mesh, pi)) {
                    Entry::Occupied(e) => e.into_mut(),
                    Entry::Vacant(v) => {
                        let slot = slots
                            .get(&prim.material.map(|m| m.value()))
                            .copied()
                            .unwrap_or(MaterialSlot {
                                id: 0,
                                base_set: 0,
                                emissive_set: 0,
                            });
                        v.insert(self.decode_primitive(d.mesh, pi, prim, mode, slot)?)
                    }
                };
                for world in &transforms {
                    if !world.is_finite() {
                        return Err(format!(
                            "nodes[{}]: instance transform is not finite",
                            d.node
                        ));
                    }
                    emit(&mut self.scene, local, world, d.node)?;
                }
            }
        }
        Ok(())
    }

    /// Reads an attribute accessor, checking its components per element and its count.
    fn attribute(
        &self,
        prim: &json::mesh::Primitive,
        semantic: Semantic,
        what: &str,
        components: &[usize],
        count: Option<usize>,
    ) -> Result<Option<Floats>, String> {
        let Some(idx) = prim.attributes.get(&Checked::Valid(semantic.clone())) else {
            return Ok(None);
        };
        let idx = idx.value();
        let name = match semantic {
            Semantic::Positions => "POSITION".to_string(),
            Semantic::Normals => "NORMAL".to_string(),
            Semantic::TexCoords(n) => format!("TEXCOORD_{n}"),
            Semantic::Colors(n) => format!("COLOR_{n}"),
            other => format!("{other:?}"),
        };
        let f = accessor::read_f32(self.root, &self.buffers, idx)?;
        if !components.contains(&f.components) {
            return Err(format!(
                "{what}.attributes.{name}: accessors[{idx}] has {} components per element, expected {}",
                f.components,
                components
                    .iter()
                    .map(|c| c.to_string())
                    .collect::<Vec<_>>()
                    .join(" or ")
            ));
        }
        if let Some(n) = count
            && f.len() != n
        {
            return Err(format!(
                "{what}.attributes.{name}: accessors[{idx}] count {} differs from the POSITION count {n}",
                f.len()
            ));
        }
        Ok(Some(f))
    }

    fn decode_primitive(
        &self,
        mi: usize,
        pi: usize,
        prim: &json::mesh::Primitive,
        mode: Mode,
        slot: MaterialSlot,
    ) -> Result<LocalPrim, String> {
        let what = format!("meshes[{mi}].primitives[{pi}]");
        let pos = self
            .attribute(prim, Semantic::Positions, &what, &[3], None)?
            .ok_or_else(|| format!("{what} has no POSITION"))?;
        let n = pos.len();
        let positions: Vec<Vec3> = (0..n).map(|i| vec3_at(&pos, i)).collect();
        let accessor_of = |semantic: Semantic| {
            prim.attributes
                .get(&Checked::Valid(semantic))
                .map_or(0, |a| a.value())
        };
        if let Some(bad) = positions.iter().position(|p| !p.is_finite()) {
            return Err(format!(
                "accessors[{}] (POSITION of {what}): element {bad} is not finite",
                accessor_of(Semantic::Positions)
            ));
        }
        if let Some(bad) = positions
            .iter()
            .position(|p| p.abs().max_element() > MAX_COORDINATE)
        {
            return Err(format!(
                "accessors[{}] (POSITION of {what}): element {bad} {} is beyond gpurad's coordinate limit {MAX_COORDINATE:e}",
                accessor_of(Semantic::Positions),
                positions[bad]
            ));
        }
        let normals: Option<Vec<Vec3>> = self
            .attribute(prim, Semantic::Normals, &what, &[3], Some(n))?
            .map(|f| (0..n).map(|i| vec3_at(&f, i)).collect());
        if let Some(ns) = &normals {
            // `emit` replaces unusable normals by the triangle's flat normal; say so.
            let bad = ns
                .iter()
                .filter(|v| !v.is_finite() || *v == &Vec3::ZERO)
                .count();
            if bad > 0 {
                log::warn!(
                    "{}: accessors[{}] (NORMAL of {what}): {bad} of {n} normals are not finite or zero; flat normals used there",
                    self.path.display(),
                    accessor_of(Semantic::Normals)
                );
            }
        }
        let uvs = |set: u32| -> Result<Option<Vec<Vec2>>, String> {
            let uv: Option<Vec<Vec2>> = self
                .attribute(prim, Semantic::TexCoords(set), &what, &[2], Some(n))?
                .map(|f| (0..n).map(|i| vec2_at(&f, i)).collect());
            let bad = uv.iter().flatten().filter(|u| !u.is_finite()).count();
            if bad > 0 {
                // `emit` reads them as (0, 0).
                log::warn!(
                    "{}: accessors[{}] (TEXCOORD_{set} of {what}): {bad} of {n} coordinates are not finite; (0, 0) used there",
                    self.path.display(),
                    accessor_of(Semantic::TexCoords(set))
                );
            }
            Ok(uv)
        };
        let uv_base = uvs(slot.base_set)?;
        let uv_emissive = if slot.emissive_set == slot.base_set {
            uv_base.clone()
        } else {
            uvs(slot.emissive_set)?
        };
        let colors: Option<Vec<Vec4>> = self
            .attribute(prim, Semantic::Colors(0), &what, &[3, 4], Some(n))?
            .map(|f| (0..n).map(|i| vec4_at(&f, i, 1.0)).collect());
        let colors = colors.map(|cs| {
            // COLOR_0 multiplies the albedo, so it must stay in [0, 1] (the range glTF gives
            // it): a colour of 2 would double the albedo past MAX_ALBEDO.
            let mut bad = 0usize;
            let fixed: Vec<Vec4> = cs
                .iter()
                .map(|c| {
                    let f = if c.is_finite() {
                        c.clamp(Vec4::ZERO, Vec4::ONE)
                    } else {
                        Vec4::ONE
                    };
                    bad += usize::from(f != *c);
                    f
                })
                .collect();
            if bad > 0 {
                log::warn!(
                    "{}: accessors[{}] (COLOR_0 of {what}): {bad} of {n} colours are outside [0, 1] or not finite; clamped (non-finite ones to white)",
                    self.path.display(),
                    accessor_of(Semantic::Colors(0))
                );
            }
            fixed
        });

        let vertex_ids: Vec<u32> = match prim.indices {
            Some(ix) => {
                let ix = ix.value();
                let ids = accessor::read_u32(self.root, &self.buffers, ix)?;
                if let Some(&bad) = ids.iter().find(|&&i| i as usize >= n) {
                    return Err(format!(
                        "accessors[{ix}] (indices of {what}): index {bad} is out of range for {n} vertices"
                    ));
                }
                ids
            }
            None => {
                let n32 = u32::try_from(n).map_err(|_| format!("{what}: too many vertices"))?;
                (0..n32).collect()
            }
        };
        Ok(LocalPrim {
            positions,
            normals,
            uv_base,
            uv_emissive,
            colors,
            triangles: triangulate(mode, &vertex_ids),
            material: slot.id,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strips_alternate_winding() {
        let tris = triangulate(Mode::TriangleStrip, &[0, 1, 2, 3, 4]);
        assert_eq!(tris, vec![[0, 1, 2], [1, 3, 2], [2, 3, 4]]);
        // Every strip triangle of a planar zig-zag faces the same way.
        let p = [
            Vec3::ZERO,
            Vec3::X,
            Vec3::Y,
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(0.0, 2.0, 0.0),
        ];
        for t in &tris {
            let [a, b, c] = t.map(|i| p[i as usize]);
            assert!((b - a).cross(c - a).z > 0.0, "{t:?}");
        }
    }

    #[test]
    fn fans_pivot_on_first_vertex() {
        assert_eq!(
            triangulate(Mode::TriangleFan, &[0, 1, 2, 3]),
            vec![[1, 2, 0], [2, 3, 0]]
        );
        assert!(triangulate(Mode::TriangleFan, &[0, 1]).is_empty());
        assert!(triangulate(Mode::TriangleFan, &[]).is_empty());
    }

    #[test]
    fn triangle_lists_drop_trailing_vertices() {
        assert_eq!(
            triangulate(Mode::Triangles, &[0, 1, 2, 3, 4]),
            vec![[0, 1, 2]]
        );
        assert!(triangulate(Mode::Lines, &[0, 1, 2]).is_empty());
    }

    #[test]
    fn counts_match_modes() {
        assert_eq!(triangle_count(Mode::Triangles, 7), Some(2));
        assert_eq!(triangle_count(Mode::TriangleStrip, 5), Some(3));
        assert_eq!(triangle_count(Mode::TriangleFan, 1), Some(0));
        assert_eq!(triangle_count(Mode::Points, 9), None);
    }

    fn unit_triangle(normals: Option<Vec<Vec3>>) -> LocalPrim {
        LocalPrim {
            positions: vec![Vec3::ZERO, Vec3::X, Vec3::Y],
            normals,
            uv_base: Some(vec![Vec2::ZERO, Vec2::X, Vec2::Y]),
            uv_emissive: None,
            colors: None,
            triangles: vec![[0, 1, 2]],
            material: 0,
        }
    }

    fn geometric_normal(s: &Scene, t: usize) -> Vec3 {
        let p = &s.positions[t * 3..t * 3 + 3];
        (p[1] - p[0]).cross(p[2] - p[0]).normalize()
    }

    #[test]
    fn negative_scale_flips_winding() {
        for (scale, expect) in [
            (Vec3::ONE, Vec3::Z),
            (Vec3::new(1.0, 1.0, -1.0), -Vec3::Z),
            (Vec3::new(-1.0, 1.0, 1.0), Vec3::Z),
        ] {
            let mut s = Scene::default();
            emit(
                &mut s,
                &unit_triangle(Some(vec![Vec3::Z; 3])),
                &Mat4::from_scale(scale),
                0,
            )
            .unwrap();
            let g = geometric_normal(&s, 0);
            // The front face (counter-clockwise) agrees with the transformed shading normal.
            assert!(
                g.dot(s.normals[0]) > 0.999,
                "scale {scale}: geometric {g}, shading {}",
                s.normals[0]
            );
            assert!(g.abs_diff_eq(expect, 1e-6), "scale {scale}: {g}");
            // The swap keeps each corner's own attributes.
            let i = s
                .positions
                .iter()
                .position(|p| p.abs_diff_eq(Vec3::new(scale.x, 0.0, 0.0), 1e-6))
                .unwrap();
            assert_eq!(s.uv_base[i], Vec2::X);
        }
    }

    #[test]
    fn flat_normals_when_missing_and_degenerate_dropped() {
        let mut s = Scene::default();
        let mut p = unit_triangle(None);
        p.positions.push(Vec3::new(2.0, 0.0, 0.0));
        p.triangles.push([0, 1, 3]); // collinear
        p.triangles.push([1, 1, 2]); // repeated vertex
        emit(&mut s, &p, &Mat4::from_scale(Vec3::new(2.0, 2.0, -2.0)), 0).unwrap();
        assert_eq!(s.triangle_count(), 1);
        assert_eq!(s.stats.degenerate, 2);
        assert!(s.normals.iter().all(|n| n.abs_diff_eq(-Vec3::Z, 1e-6)));
        assert_eq!(s.colors, vec![Vec4::ONE; 3]);
    }

    #[test]
    fn normals_use_inverse_transpose() {
        // A slanted normal under non-uniform scale must stay perpendicular to the surface.
        let mut s = Scene::default();
        let n = Vec3::new(1.0, 0.0, 1.0).normalize();
        let tri = LocalPrim {
            positions: vec![Vec3::ZERO, Vec3::Y, Vec3::new(1.0, 0.0, -1.0)],
            normals: Some(vec![n; 3]),
            uv_base: None,
            uv_emissive: None,
            colors: None,
            triangles: vec![[0, 2, 1]],
            material: 0,
        };
        emit(&mut s, &tri, &Mat4::from_scale(Vec3::new(3.0, 1.0, 1.0)), 0).unwrap();
        let g = geometric_normal(&s, 0);
        assert!(g.dot(s.normals[0]) > 0.9999, "{g} vs {}", s.normals[0]);
    }

    #[test]
    fn orthonormalize_removes_scale() {
        let m = Mat4::from_scale_rotation_translation(
            Vec3::new(2.0, 3.0, 4.0),
            Quat::from_rotation_y(0.7),
            Vec3::new(1.0, 2.0, 3.0),
        );
        let o = orthonormalize(&m);
        let want =
            Mat4::from_rotation_translation(Quat::from_rotation_y(0.7), Vec3::new(1.0, 2.0, 3.0));
        assert!(o.abs_diff_eq(want, 1e-5), "{o}");
    }

    #[test]
    fn uri_resolution_rules() {
        let r = Resolver {
            base_dir: Path::new("/models/box"),
            allow_outside: false,
        };
        let ok = |u: &str| match r.resolve(u, "buffers[0].uri") {
            Ok(UriTarget::File(p)) => p,
            Ok(_) => panic!("{u}: not a file"),
            Err(e) => panic!("{u}: {e}"),
        };
        assert_eq!(
            ok("Box%20With%20Spaces.bin"),
            Path::new("/models/box/Box With Spaces.bin")
        );
        assert_eq!(ok("sub/./../tex.png"), Path::new("/models/box/tex.png"));
        for bad in [
            "../x.bin",
            "a/../../x.bin",
            "..%2Fx.bin",
            "..\\x.bin",
            "/etc/passwd",
            "C:/x.bin",
            "http://example.com/b.bin",
            "file:///etc/passwd",
        ] {
            assert!(
                r.resolve(bad, "buffers[0].uri").is_err(),
                "{bad} should be refused"
            );
        }
        let open = Resolver {
            base_dir: Path::new("/models/box"),
            allow_outside: true,
        };
        assert!(matches!(
            open.resolve("../x.bin", "u"),
            Ok(UriTarget::File(_))
        ));
        assert!(open.resolve("https://example.com/b.bin", "u").is_err());
    }

    #[test]
    fn unit_vectors_from_tiny_and_huge_ones() {
        for v in [
            Vec3::new(1.0, -5.6e-9, -8.6e-19),
            Vec3::new(3e-39, 1e-40, 0.0),
            Vec3::new(1e30, 1e30, -1e30),
            Vec3::new(0.0, 0.0, 2.0),
        ] {
            let u = unit(v).unwrap();
            assert!(
                (u.length() - 1.0).abs() < 1e-6,
                "{v} -> {u} ({})",
                u.length()
            );
            assert!(u.dot(v.signum()) > 0.0, "{v} -> {u}");
        }
        assert_eq!(unit(Vec3::ZERO), None);
        assert_eq!(unit(Vec3::new(f32::NAN, 1.0, 0.0)), None);
        assert_eq!(unit(Vec3::new(f32::INFINITY, 1.0, 0.0)), None);
    }

    #[test]
    fn messages_are_one_short_line() {
        assert_eq!(one_line("a\nb\r\tc"), "a b  c");
        let m = one_line(&"x".repeat(1000));
        assert_eq!(m.chars().count(), MAX_MESSAGE_CHARS + 3);
        assert!(m.ends_with("..."));
        assert_eq!(abbreviated("Box0.bin"), "Box0.bin");
        // Cut on a character boundary, not a byte.
        let long = abbreviated(&"\u{e9}".repeat(100)).into_owned();
        assert_eq!(long.chars().count(), MAX_QUOTED_CHARS + 3);
    }

    #[test]
    fn projection_ranges() {
        let persp = |yfov, znear, zfar, aspect| Projection::Perspective {
            yfov,
            aspect_ratio: aspect,
            znear,
            zfar,
        };
        assert_eq!(projection_problem(&persp(0.8, 0.1, None, None)), None);
        assert_eq!(
            projection_problem(&persp(0.8, 0.1, Some(100.0), Some(1.5))),
            None
        );
        for bad in [
            persp(0.0, 0.1, None, None),
            persp(3.2, 0.1, None, None),
            persp(f32::NAN, 0.1, None, None),
            persp(0.8, 0.0, None, None),
            persp(0.8, 0.1, Some(0.05), None),
            persp(0.8, 0.1, Some(f32::INFINITY), None),
            persp(0.8, 0.1, None, Some(0.0)),
        ] {
            assert!(projection_problem(&bad).is_some(), "{bad:?}");
        }
        let ortho = |xmag, znear, zfar| Projection::Orthographic {
            xmag,
            ymag: 1.0,
            znear,
            zfar,
        };
        assert_eq!(projection_problem(&ortho(-2.0, 0.0, 10.0)), None);
        for bad in [
            ortho(0.0, 0.0, 10.0),
            ortho(1.0, -1.0, 10.0),
            ortho(1.0, 1.0, 1.0),
        ] {
            assert!(projection_problem(&bad).is_some(), "{bad:?}");
        }
    }

    #[test]
    fn data_uris() {
        let (mime, bytes) =
            parse_data_uri("data:application/octet-stream;base64,AAEC", "u").unwrap();
        assert_eq!(
            (mime.as_str(), bytes),
            ("application/octet-stream", vec![0, 1, 2])
        );
        // Unpadded base64 is accepted.
        assert_eq!(
            parse_data_uri("data:;base64,AAECAw", "u").unwrap().1,
            vec![0, 1, 2, 3]
        );
        assert_eq!(
            parse_data_uri("data:text/plain,a%20b", "u").unwrap().1,
            b"a b".to_vec()
        );
        assert!(parse_data_uri("data:;base64,@@@@", "u").is_err());
        assert!(parse_data_uri("data:nocomma", "u").is_err());
    }

    #[test]
    fn glb_container_errors() {
        let mut glb = b"glTF".to_vec();
        glb.extend(2u32.to_le_bytes());
        glb.extend(100u32.to_le_bytes());
        assert!(
            parse_glb(&glb)
                .unwrap_err()
                .contains("exceeds the file size")
        );
        assert!(parse_glb(b"glTF\x02\0\0").unwrap_err().contains("shorter"));
        let json = br#"{"asset":{"version":"2.0"}}   "#; // 28 bytes, 4-aligned
        let mut ok = b"glTF".to_vec();
        ok.extend(2u32.to_le_bytes());
        ok.extend((12 + 8 + json.len() as u32 + 8 + 4).to_le_bytes());
        ok.extend((json.len() as u32).to_le_bytes());
        ok.extend(b"JSON");
        ok.extend(json);
        ok.extend(4u32.to_le_bytes());
        ok.extend(b"BIN\0");
        ok.extend([1, 2, 3, 4]);
        let g = parse_glb(&ok).unwrap();
        assert_eq!(g.bin, Some(&[1u8, 2, 3, 4][..]));
        assert!(parse_json(g.json).is_ok());
    }

    #[test]
    fn integers_written_as_floats() {
        let root = parse_json(
            br#"{"asset":{"version":"2.0"},"scene":0.0,"scenes":[{"nodes":[0.0]}],"nodes":[{}]}"#,
        )
        .unwrap();
        assert_eq!(root.scene.map(|s| s.value()), Some(0));
        assert!(
            parse_json(br#"{"asset":{"version":"2.0"},"scene":0.5}"#)
                .unwrap_err()
                .starts_with("JSON")
        );
    }

    #[test]
    fn versions() {
        let asset = |v: &str, min: Option<&str>| json::Asset {
            version: v.into(),
            min_version: min.map(Into::into),
            ..Default::default()
        };
        assert!(check_version(&asset("2.0", None)).is_ok());
        assert!(check_version(&asset("2.1", Some("2.0"))).is_ok());
        assert!(
            check_version(&asset("1.0", None))
                .unwrap_err()
                .contains("asset.version")
        );
        assert!(
            check_version(&asset("2.1", Some("2.1")))
                .unwrap_err()
                .contains("minVersion")
        );
        assert!(check_version(&asset("1.0.1-dev", None)).is_err());
    }
}
