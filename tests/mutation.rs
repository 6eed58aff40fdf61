//! The loader against hostile input (RELIABILITY.md records the runs):
//!
//! 1. a seeded mutation harness: small files of the shared glTF corpus and the scenes in
//!    `scenes/` are truncated, bit-flipped, have numbers replaced by huge, negative, NaN and
//!    infinite values, fields deleted and duplicated, GLB headers broken, sizes inflated,
//!    node graphs made cyclic or deep, materials pushed out of range and URIs pointed outside
//!    the scene's folder; every variant is loaded from memory (`load_from_bytes`, the path
//!    loader's own code path) on a worker thread under `catch_unwind`, with a time limit.
//!    A variant fails if the loader panics, takes over HANG_LIMIT, returns an error that is
//!    not one line naming the file, or returns a scene that breaks the invariants the rest of
//!    gpurad relies on (finite geometry, unit normals, albedo below 1, no negative emission).
//!    Each failure prints the seed that reproduces it alone;
//! 2. hand-built size bombs, NaN geometry, out-of-range materials and path escapes, one test
//!    each, checking the exact refusal or the warning.
//!
//! Environment: `GPURAD_MUTATIONS` (variants, default 10,000), `GPURAD_MUTATION_SEED` (base
//! seed, default below), `GPURAD_MUTATION_REPRO=0x...` (run only the variant of that seed and
//! print it; with `GPURAD_MUTATION_DUMP=DIR` the mutated file is written there too).
//! Without the corpus (../shared/corpus/gltf) the harness mutates the scenes/ files only and
//! says so, as tests/corpus.rs does.

use base64::Engine as _;
use gpurad::scene::{LoadOptions, MAX_ALBEDO, Projection, Scene, load, load_from_bytes};
use serde_json::{Value, json};
use std::cell::{Cell, RefCell};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, Once};
use std::time::{Duration, Instant};

const DEFAULT_VARIANTS: u64 = 10_000;
const DEFAULT_SEED: u64 = 0x0067_7075_7261_6400; // "gpurad" in ASCII
/// A variant that takes longer than this counts as a hang.
const HANG_LIMIT: Duration = Duration::from_secs(2);
/// A variant still running after this long is abandoned: the run reports it and stops waiting.
const ABANDON_AFTER: Duration = Duration::from_secs(30);

/// Small corpus files of every container and feature the loader handles (a few kB each, so a
/// variant costs milliseconds). Paths are relative to the corpus folder.
const CORPUS_FILES: &[&str] = &[
    "Triangle/glTF-Embedded/Triangle.gltf",
    "TriangleWithoutIndices/glTF/TriangleWithoutIndices.gltf",
    "AssetGenerator_Mesh_PrimitiveMode/Mesh_PrimitiveMode_07.gltf",
    "AssetGenerator_Mesh_PrimitiveMode/Mesh_PrimitiveMode_13.gltf",
    "AssetGenerator_Compatibility/Compatibility_01.gltf",
    "AssetGenerator_Compatibility/Compatibility_05.gltf",
    "AssetGenerator_Buffer_Interleaved/Buffer_Interleaved_03.gltf",
    "AssetGenerator_Mesh_Primitives/Mesh_Primitives_00.gltf",
    "Cameras/glTF-Embedded/Cameras.gltf",
    "Box/glTF/Box.gltf",
    "Box/glTF-Binary/Box.glb",
    "Box/glTF-Embedded/Box.gltf",
    "Box/glTF-Draco/Box.gltf",
    "BoxInterleaved/glTF-Binary/BoxInterleaved.glb",
    "BoxVertexColors/glTF/BoxVertexColors.gltf",
    "BoxTextured/glTF-Binary/BoxTextured.glb",
    "BoxTexturedNonPowerOfTwo/glTF-Binary/BoxTexturedNonPowerOfTwo.glb",
    "SimpleSparseAccessor/glTF-Embedded/SimpleSparseAccessor.gltf",
    "SimpleInstancing/glTF-Binary/SimpleInstancing.glb",
    "MultipleScenes/glTF-Embedded/MultipleScenes.gltf",
    "MeshPrimitiveModes/glTF-Embedded/MeshPrimitiveModes.gltf",
    "Duck/glTF-Quantized/Duck.gltf",
    "TextureTransformTest/glTF/TextureTransformTest.gltf",
    "Bevy_CornellBox/CornellBox.glb",
    "Bevy_IrradianceVolumeExample/IrradianceVolumeExample.glb",
    "EmissiveStrengthTest/glTF-Binary/EmissiveStrengthTest.glb",
    "CornellBox-Original/CornellBox-Original.gltf",
    "VertexColorTest/glTF/VertexColorTest.gltf",
];

// ---------------------------------------------------------------------------------------------
// Random numbers: SplitMix64, so a seed means the same variant on every machine
// ---------------------------------------------------------------------------------------------

struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in 0..n (0 when n is 0).
    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next_u64() % n as u64) as usize
        }
    }

    fn chance(&mut self, p: f64) -> bool {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 <= p
    }

    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

/// What one worker is running (variant index) and since when, for the hang watchdog.
type Running = Mutex<Option<(u64, Instant)>>;

/// The seed of variant `i` of a run with base seed `base` (a bijection, so seeds never repeat).
fn variant_seed(base: u64, i: u64) -> u64 {
    Rng(base ^ i.wrapping_mul(0xD1B5_4A32_D192_ED03)).next_u64()
}

// ---------------------------------------------------------------------------------------------
// Sources
// ---------------------------------------------------------------------------------------------

/// An unmutated file, parsed once.
struct Source {
    name: String,
    /// Where the variant "is": its folder is where external URIs resolve.
    path: PathBuf,
    /// The glTF JSON (the JSON chunk of a GLB).
    doc: Value,
    /// The BIN chunk of a GLB (None for .gltf).
    bin: Option<Vec<u8>>,
    is_glb: bool,
    /// The file's bytes as they are.
    bytes: Vec<u8>,
    /// Triangles the unmutated file draws (0 if it is refused).
    triangles: u64,
    /// Relative chance of being picked: big files cost more per variant.
    weight: u32,
    /// Symlinks made for this source by `Escapes::prepare`: (folder, [(uri, buffer index)]).
    links: Option<(PathBuf, Vec<(String, usize)>)>,
}

impl Source {
    fn new(name: String, path: PathBuf, bytes: Vec<u8>) -> Option<Source> {
        let (json_bytes, bin, is_glb) = if bytes.starts_with(b"glTF") {
            let (j, b) = split_glb(&bytes)?;
            (j, b, true)
        } else {
            (bytes.clone(), None, false)
        };
        let doc: Value = serde_json::from_slice(&json_bytes).ok()?;
        let triangles = load_from_bytes(&bytes, &path, &LoadOptions::default())
            .map_or(0, |s| s.stats.triangles_drawn);
        let weight = if bytes.len() > 200_000 { 3 } else { 12 };
        Some(Source {
            name,
            path,
            doc,
            bin,
            is_glb,
            bytes,
            triangles,
            weight,
            links: None,
        })
    }

    /// A source made of a variant's bytes, for stacking mutations (no test load: it keeps
    /// `parent`'s triangle count and links). None if the bytes are no longer a document.
    fn derived(parent: &Source, bytes: Vec<u8>) -> Option<Source> {
        let (json_bytes, bin) = if parent.is_glb {
            split_glb(&bytes)?
        } else {
            (bytes.clone(), None)
        };
        Some(Source {
            name: parent.name.clone(),
            path: parent.path.clone(),
            doc: serde_json::from_slice(&json_bytes).ok()?,
            bin,
            is_glb: parent.is_glb,
            bytes,
            triangles: parent.triangles,
            weight: parent.weight,
            links: None,
        })
    }

    /// The same document as a GLB: buffers[0] with a data: URI moves into the BIN chunk.
    fn as_glb(&self) -> Option<Source> {
        let mut doc = self.doc.clone();
        let uri = doc["buffers"][0]["uri"].as_str()?.to_string();
        let data = decode_data_uri(&uri)?;
        doc["buffers"][0].as_object_mut()?.remove("uri");
        let bytes = glb(&serde_json::to_vec(&doc).ok()?, Some(&data));
        Source::new(
            format!("{} (as GLB)", self.name),
            self.path.with_extension("glb"),
            bytes,
        )
    }

    /// The bytes of a variant whose JSON is `doc` and BIN chunk `bin`. Top-level nulls the
    /// source did not have are dropped first: serde_json's `doc["meshes"]` inserts a null for
    /// a missing key even when only probed, and gltf-json refuses `"meshes": null` before it
    /// reaches whatever the mutation meant to test.
    fn rebuild(&self, doc: &Value, bin: Option<&[u8]>) -> Vec<u8> {
        let mut doc = doc.clone();
        if let (Some(o), Some(orig)) = (doc.as_object_mut(), self.doc.as_object()) {
            o.retain(|k, v| !v.is_null() || orig.contains_key(k));
        }
        let json = serde_json::to_vec(&doc).unwrap_or_default();
        self.wrap(json, bin)
    }

    fn wrap(&self, json: Vec<u8>, bin: Option<&[u8]>) -> Vec<u8> {
        if self.is_glb { glb(&json, bin) } else { json }
    }
}

fn split_glb(bytes: &[u8]) -> Option<(Vec<u8>, Option<Vec<u8>>)> {
    let u32_at = |o: usize| -> Option<usize> {
        Some(u32::from_le_bytes(bytes.get(o..o + 4)?.try_into().ok()?) as usize)
    };
    let json_len = u32_at(12)?;
    let json = bytes.get(20..20 + json_len)?.to_vec();
    let bin_at = 20 + json_len;
    let bin =
        u32_at(bin_at).and_then(|n| bytes.get(bin_at + 8..bin_at + 8 + n).map(<[u8]>::to_vec));
    Some((json, bin))
}

/// A GLB container around `json` and `bin`, both padded to 4 bytes as the spec asks.
fn glb(json: &[u8], bin: Option<&[u8]>) -> Vec<u8> {
    let mut j = json.to_vec();
    while !j.len().is_multiple_of(4) {
        j.push(b' ');
    }
    let mut out = b"glTF".to_vec();
    out.extend(2u32.to_le_bytes());
    out.extend(0u32.to_le_bytes()); // total length, set below
    out.extend((j.len() as u32).to_le_bytes());
    out.extend(b"JSON");
    out.extend(&j);
    if let Some(bin) = bin {
        let mut b = bin.to_vec();
        while b.len() % 4 != 0 {
            b.push(0);
        }
        out.extend((b.len() as u32).to_le_bytes());
        out.extend(b"BIN\0");
        out.extend(&b);
    }
    let total = out.len() as u32;
    out[8..12].copy_from_slice(&total.to_le_bytes());
    out
}

fn b64() -> base64::engine::GeneralPurpose {
    base64::engine::general_purpose::STANDARD
}

fn decode_data_uri(uri: &str) -> Option<Vec<u8>> {
    let (_, payload) = uri.strip_prefix("data:")?.split_once(";base64,")?;
    b64().decode(payload).ok()
}

fn data_uri(bytes: &[u8]) -> String {
    format!(
        "data:application/octet-stream;base64,{}",
        b64().encode(bytes)
    )
}

fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn corpus_dir() -> Option<PathBuf> {
    let dir = crate_dir().join("../shared/corpus/gltf");
    dir.is_dir().then_some(dir)
}

fn collect_models(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            collect_models(&p, out);
        } else if p.extension().is_some_and(|x| x == "gltf" || x == "glb") {
            out.push(p);
        }
    }
}

fn sources() -> Vec<Source> {
    let mut out = Vec::new();
    let scenes = crate_dir().join("scenes");
    let mut names: Vec<PathBuf> = std::fs::read_dir(&scenes)
        .map(|d| d.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    names.sort();
    for p in names
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "gltf"))
    {
        let name = format!(
            "scenes/{}",
            p.file_name().unwrap_or_default().to_string_lossy()
        );
        if let Some(s) = std::fs::read(&p)
            .ok()
            .and_then(|b| Source::new(name, p.clone(), b))
        {
            if let Some(g) = s.as_glb() {
                out.push(g);
            }
            out.push(s);
        }
    }
    match corpus_dir() {
        Some(dir) => {
            for rel in CORPUS_FILES {
                let p = dir.join(rel);
                match std::fs::read(&p)
                    .ok()
                    .and_then(|b| Source::new(rel.to_string(), p.clone(), b))
                {
                    Some(s) => out.push(s),
                    None => eprintln!("note: corpus file {rel} missing or unreadable; not mutated"),
                }
            }
            // The Khronos validator's test files: hundreds of small, odd, often invalid files
            // (weight 1 each, so together about as likely as the files above).
            let mut suite = Vec::new();
            collect_models(&dir.join("glTF-Validator-tests"), &mut suite);
            suite.sort();
            for p in suite {
                let rel = p.strip_prefix(&dir).unwrap_or(&p).display().to_string();
                if let Some(mut s) = std::fs::read(&p)
                    .ok()
                    .and_then(|b| Source::new(rel, p.clone(), b))
                {
                    s.weight = 1;
                    out.push(s);
                }
            }
        }
        None => eprintln!(
            "SKIPPED (corpus part): corpus not found at {}; mutating scenes/ only",
            crate_dir().join("../shared/corpus/gltf").display()
        ),
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Path escapes: symlinks out of a folder, prepared once per run
// ---------------------------------------------------------------------------------------------

/// A temporary folder holding, per source, a folder with symbolic links that point out of it
/// (to the source's real buffer files, or to copies of its embedded buffers in `outside/`).
struct Escapes {
    root: PathBuf,
}

impl Escapes {
    fn prepare(sources: &mut [Source]) -> Escapes {
        static N: AtomicUsize = AtomicUsize::new(0);
        let root = std::env::temp_dir().join(format!(
            "gpurad-mutation-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&root);
        let outside = root.join("outside");
        let _ = std::fs::create_dir_all(&outside);
        for (si, s) in sources.iter_mut().enumerate() {
            let dir = root.join(format!("src{si}"));
            if std::fs::create_dir_all(&dir).is_err() {
                continue;
            }
            let mut links = Vec::new();
            let n = s.doc["buffers"].as_array().map_or(0, Vec::len);
            for k in 0..n {
                // The buffer's bytes as a real file outside `dir`.
                let target = match s.doc["buffers"][k]["uri"].as_str() {
                    Some(u) if u.starts_with("data:") => decode_data_uri(u).and_then(|d| {
                        let t = outside.join(format!("src{si}-buffer{k}.bin"));
                        std::fs::write(&t, d).ok().map(|_| t)
                    }),
                    Some(u) => s.path.parent().map(|p| {
                        p.join(
                            percent_encoding::percent_decode_str(u)
                                .decode_utf8_lossy()
                                .as_ref(),
                        )
                    }),
                    None if k == 0 => s.bin.as_ref().and_then(|b| {
                        let t = outside.join(format!("src{si}-buffer{k}.bin"));
                        std::fs::write(&t, b).ok().map(|_| t)
                    }),
                    None => None,
                };
                let Some(target) = target.and_then(|t| std::fs::canonicalize(t).ok()) else {
                    continue;
                };
                let link = format!("link{k}.bin");
                let up = format!("up{k}");
                if symlink(&target, &dir.join(&link)) {
                    links.push((link, k));
                }
                if let (Some(parent), Some(file)) = (target.parent(), target.file_name())
                    && symlink(parent, &dir.join(&up))
                {
                    links.push((format!("{up}/{}", file.to_string_lossy()), k));
                }
            }
            // External images are linked under their own names, so a variant in this folder is
            // refused over a link (whichever the loader meets first), not over a missing file.
            for img in s.doc["images"].as_array().into_iter().flatten() {
                let Some(u) = img["uri"].as_str().filter(|u| !u.starts_with("data:")) else {
                    continue;
                };
                let rel = percent_encoding::percent_decode_str(u)
                    .decode_utf8_lossy()
                    .into_owned();
                let (Some(parent), link) = (s.path.parent(), dir.join(&rel)) else {
                    continue;
                };
                if let Some(d) = link.parent() {
                    let _ = std::fs::create_dir_all(d);
                }
                if let Ok(target) = std::fs::canonicalize(parent.join(&rel)) {
                    symlink(&target, &link);
                }
            }
            s.links = Some((dir, links));
        }
        Escapes { root }
    }
}

impl Drop for Escapes {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

#[cfg(unix)]
fn symlink(target: &Path, link: &Path) -> bool {
    std::os::unix::fs::symlink(target, link).is_ok()
}

#[cfg(not(unix))]
fn symlink(_target: &Path, _link: &Path) -> bool {
    // Creating symlinks needs privileges on Windows; the symlink variants are skipped there.
    false
}

// ---------------------------------------------------------------------------------------------
// Mutations
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Debug)]
enum Class {
    Truncate,
    ByteFlip,
    NumberText,
    NanGeometry,
    FieldDelete,
    FieldDuplicate,
    GlbHeader,
    SizeBomb,
    Graph,
    Material,
    PathEscape,
    Stacked,
}

const CLASSES: [Class; 12] = [
    Class::Truncate,
    Class::ByteFlip,
    Class::NumberText,
    Class::NanGeometry,
    Class::FieldDelete,
    Class::FieldDuplicate,
    Class::GlbHeader,
    Class::SizeBomb,
    Class::Graph,
    Class::Material,
    Class::PathEscape,
    Class::Stacked,
];

impl Class {
    fn name(self) -> &'static str {
        match self {
            Class::Truncate => "truncation",
            Class::ByteFlip => "byte flips",
            Class::NumberText => "number replacement (JSON)",
            Class::NanGeometry => "NaN/inf/huge values in buffers",
            Class::FieldDelete => "field deletion",
            Class::FieldDuplicate => "field duplication",
            Class::GlbHeader => "GLB header damage",
            Class::SizeBomb => "size bombs",
            Class::Graph => "node cycles / deep graphs",
            Class::Material => "albedo / emission / light / camera out of range",
            Class::PathEscape => "path escapes",
            Class::Stacked => "2-3 of the above at once",
        }
    }

    /// Can this class mutate `s`?
    fn applies(self, s: &Source) -> bool {
        match self {
            Class::GlbHeader => s.is_glb,
            Class::NanGeometry => !memory_buffers(s).is_empty(),
            Class::PathEscape => s.triangles > 0 && s.doc["buffers"].is_array(),
            _ => true,
        }
    }
}

/// One mutated file.
struct Variant {
    class: Class,
    source: usize,
    /// What was done, for the failure report.
    what: String,
    path: PathBuf,
    bytes: Vec<u8>,
    /// The variant must be refused (its geometry is only reachable through an escaping URI).
    must_refuse: bool,
}

/// `make_variant_unguarded`, except that a mutation whose JSON editing panics (serde_json's
/// `value[key] = ...` panics where a document has, say, a string in place of an object, as
/// the validator suite's files and earlier stacked steps do) becomes byte flips of the same
/// source with the same seed: still deterministic, and never a harness crash.
fn make_variant(seed: u64, sources: &[Source]) -> Variant {
    IN_HARNESS.with(|h| h.set(true));
    let r = std::panic::catch_unwind(|| make_variant_unguarded(seed, sources));
    IN_HARNESS.with(|h| h.set(false));
    LAST_PANIC.with(|p| p.borrow_mut().take());
    r.unwrap_or_else(|_| {
        FALLBACKS.fetch_add(1, Ordering::Relaxed);
        let mut rng = Rng(seed);
        let source = rng.below(sources.len());
        let s = &sources[source];
        let mut v = Variant {
            class: Class::ByteFlip,
            source,
            what: String::new(),
            path: s.path.clone(),
            bytes: Vec::new(),
            must_refuse: false,
        };
        byte_flips(&mut rng, s, &mut v);
        v.what = format!("(generator fallback) {}", v.what);
        v
    })
}

/// Variants whose generator fell back to byte flips (reported with the run).
static FALLBACKS: AtomicU64 = AtomicU64::new(0);

fn make_variant_unguarded(seed: u64, sources: &[Source]) -> Variant {
    let mut rng = Rng(seed);
    let class = CLASSES[rng.below(CLASSES.len())];
    let eligible: Vec<usize> = (0..sources.len())
        .filter(|&i| class.applies(&sources[i]))
        .collect();
    // Every run has GLB sources (the scenes/ files converted), so no class is left without one;
    // fall back to byte flips on the first source if that ever changes.
    let (class, eligible) = if eligible.is_empty() {
        (Class::ByteFlip, (0..sources.len()).collect())
    } else {
        (class, eligible)
    };
    let total: u32 = eligible.iter().map(|&i| sources[i].weight).sum();
    let mut ticket = rng.below(total as usize) as u32;
    let mut si = eligible[0];
    for &i in &eligible {
        if ticket < sources[i].weight {
            si = i;
            break;
        }
        ticket -= sources[i].weight;
    }
    let s = &sources[si];
    let mut v = Variant {
        class,
        source: si,
        what: String::new(),
        path: s.path.clone(),
        bytes: Vec::new(),
        must_refuse: false,
    };
    match class {
        Class::Truncate => truncate(&mut rng, s, &mut v),
        Class::ByteFlip => byte_flips(&mut rng, s, &mut v),
        Class::NumberText => number_text(&mut rng, s, &mut v),
        Class::NanGeometry => nan_geometry(&mut rng, s, &mut v),
        Class::FieldDelete => field_delete(&mut rng, s, &mut v),
        Class::FieldDuplicate => field_duplicate(&mut rng, s, &mut v),
        Class::GlbHeader => glb_header(&mut rng, s, &mut v),
        Class::SizeBomb => size_bomb(&mut rng, s, &mut v),
        Class::Graph => graph(&mut rng, s, &mut v),
        Class::Material => material(&mut rng, s, &mut v),
        Class::PathEscape => path_escape(&mut rng, s, &mut v),
        Class::Stacked => stacked(&mut rng, s, &mut v),
    }
    v
}

/// Two or three mutations of the document-level classes applied one after another (a file
/// broken in several places at once reaches checks that one break stops short of).
fn stacked(rng: &mut Rng, s: &Source, v: &mut Variant) {
    const STACKABLE: [Class; 8] = [
        Class::NumberText,
        Class::NanGeometry,
        Class::FieldDelete,
        Class::FieldDuplicate,
        Class::SizeBomb,
        Class::Graph,
        Class::Material,
        Class::ByteFlip,
    ];
    let mut current: Option<Source> = None;
    let mut what = Vec::new();
    v.bytes = s.bytes.clone();
    for _ in 0..2 + rng.below(2) {
        let src = current.as_ref().unwrap_or(s);
        let class = *rng.pick(&STACKABLE);
        if !class.applies(src) {
            continue;
        }
        let mut step = Variant {
            class,
            source: v.source,
            what: String::new(),
            path: v.path.clone(),
            bytes: Vec::new(),
            must_refuse: false,
        };
        match class {
            Class::NumberText => number_text(rng, src, &mut step),
            Class::NanGeometry => nan_geometry(rng, src, &mut step),
            Class::FieldDelete => field_delete(rng, src, &mut step),
            Class::FieldDuplicate => field_duplicate(rng, src, &mut step),
            Class::SizeBomb => size_bomb(rng, src, &mut step),
            Class::Graph => graph(rng, src, &mut step),
            Class::Material => material(rng, src, &mut step),
            _ => byte_flips(rng, src, &mut step),
        }
        what.push(format!("{}: {}", class.name(), step.what));
        v.bytes = step.bytes;
        // A step that broke the JSON ends the stack: later steps need a document.
        match Source::derived(s, v.bytes.clone()) {
            Some(next) => current = Some(next),
            None => break,
        }
    }
    v.what = what.join(" | ");
}

fn truncate(rng: &mut Rng, s: &Source, v: &mut Variant) {
    let n = s.bytes.len();
    let embedded = memory_buffers(s);
    if !embedded.is_empty() && rng.chance(0.3) {
        // Keep the container whole and cut the buffer data instead (byteLength unchanged).
        let (k, data) = &embedded[rng.below(embedded.len())];
        let cut = rng.below(data.len().max(1));
        v.what = format!("buffers[{k}] data cut to {cut} of {} bytes", data.len());
        v.bytes = with_buffer(s, *k, &data[..cut]);
        return;
    }
    let cut = if rng.chance(0.3) {
        n.saturating_sub(1 + rng.below(64.min(n.max(1))))
    } else {
        rng.below(n)
    };
    v.what = format!("file cut to {cut} of {n} bytes");
    v.bytes = s.bytes[..cut].to_vec();
}

/// Byte ranges of the file outside base64 payloads (where flips hit structure, not data).
fn structural_ranges(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut at = 0;
    let marker = b";base64,";
    while let Some(p) = bytes[at..].windows(marker.len()).position(|w| w == marker) {
        let start = at + p + marker.len();
        out.push((at, start));
        let end = bytes[start..]
            .iter()
            .position(|&b| b == b'"')
            .map_or(bytes.len(), |e| start + e);
        at = end;
    }
    out.push((at, bytes.len()));
    out.retain(|(a, b)| b > a);
    out
}

fn byte_flips(rng: &mut Rng, s: &Source, v: &mut Variant) {
    let mut bytes = s.bytes.clone();
    if bytes.is_empty() {
        v.bytes = bytes;
        return;
    }
    let structural = structural_ranges(&bytes);
    let flips = 1 + rng.below(8);
    let mut at = Vec::new();
    for _ in 0..flips {
        let i = if rng.chance(0.6) {
            let (a, b) = *rng.pick(&structural);
            a + rng.below(b - a)
        } else {
            rng.below(bytes.len())
        };
        let bit = 1u8 << rng.below(8);
        bytes[i] ^= if rng.chance(0.2) { 0xFF } else { bit };
        at.push(i);
    }
    v.what = format!("{flips} flips at bytes {at:?}");
    v.bytes = bytes;
}

/// Byte spans of the number tokens of JSON text (outside strings).
fn number_spans(text: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let (mut i, mut in_str) = (0, false);
    while i < text.len() {
        let c = text[i];
        if in_str {
            match c {
                b'\\' => i += 1,
                b'"' => in_str = false,
                _ => {}
            }
            i += 1;
            continue;
        }
        if c == b'"' {
            in_str = true;
            i += 1;
        } else if c == b'-' || c.is_ascii_digit() {
            let start = i;
            while i < text.len()
                && matches!(text[i], b'-' | b'+' | b'.' | b'e' | b'E' | b'0'..=b'9')
            {
                i += 1;
            }
            spans.push((start, i));
        } else {
            i += 1;
        }
    }
    spans
}

/// Numbers a mutation writes: huge, negative, non-finite (as JSON cannot say NaN, also the
/// bare words a careless writer emits), edge integers and ordinary values.
const NUMBERS: &[&str] = &[
    "1e39",
    "-1e39",
    "1e308",
    "-1e308",
    "1e400",
    "3.4028235e38",
    "4294967295",
    "4294967296",
    "2147483648",
    "18446744073709551615",
    "18446744073709551616",
    "9007199254740993",
    "1099511627776",
    "-1",
    "-2147483649",
    "-0",
    "-0.5",
    "0",
    "0.5",
    "1",
    "1.0000001",
    "2",
    "3",
    "255",
    "65535",
    "100000",
    "1e-45",
    "NaN",
    "Infinity",
    "-Infinity",
    "nan",
    "null",
    "\"NaN\"",
    "true",
];

fn number_text(rng: &mut Rng, s: &Source, v: &mut Variant) {
    let mut text = serde_json::to_vec(&s.doc).unwrap_or_default();
    let spans = number_spans(&text);
    if spans.is_empty() {
        v.bytes = s.bytes.clone();
        v.what = "no numbers".into();
        return;
    }
    let n = 1 + rng.below(3);
    let mut chosen: Vec<(usize, usize, &str)> = (0..n)
        .map(|_| {
            let (a, b) = *rng.pick(&spans);
            (a, b, *rng.pick(NUMBERS))
        })
        .collect();
    chosen.sort_by_key(|c| std::cmp::Reverse(c.0));
    chosen.dedup_by_key(|c| c.0);
    let mut what = Vec::new();
    for (a, b, new) in chosen {
        what.push(format!(
            "{} -> {new} at byte {a}",
            String::from_utf8_lossy(&text[a..b])
        ));
        text.splice(a..b, new.bytes());
    }
    v.what = what.join("; ");
    v.bytes = s.wrap(text, s.bin.as_deref());
}

/// The in-memory buffers of a source: (buffer index, bytes) for GLB BIN and data: URIs.
fn memory_buffers(s: &Source) -> Vec<(usize, Vec<u8>)> {
    let mut out = Vec::new();
    for (k, b) in s.doc["buffers"]
        .as_array()
        .into_iter()
        .flatten()
        .enumerate()
    {
        match b["uri"].as_str() {
            Some(u) => {
                if let Some(d) = decode_data_uri(u) {
                    out.push((k, d));
                }
            }
            None if k == 0 => {
                if let Some(bin) = &s.bin {
                    out.push((k, bin.clone()));
                }
            }
            None => {}
        }
    }
    out
}

/// The source's bytes with buffers[k]'s data replaced by `data` (byteLength unchanged).
fn with_buffer(s: &Source, k: usize, data: &[u8]) -> Vec<u8> {
    if s.is_glb && s.doc["buffers"][k]["uri"].is_null() {
        return s.rebuild(&s.doc, Some(data));
    }
    let mut doc = s.doc.clone();
    doc["buffers"][k]["uri"] = json!(data_uri(data));
    s.rebuild(&doc, s.bin.as_deref())
}

const FLOAT_BITS: &[u32] = &[
    0x7FC0_0000, // NaN
    0xFFC0_0001, // negative NaN with payload
    0x7F80_0000, // +inf
    0xFF80_0000, // -inf
    0x7F7F_FFFF, // f32::MAX
    0xFF7F_FFFF, // -f32::MAX
    0x6C00_0000, // about 6e26
    0x0000_0001, // smallest subnormal
    0x8000_0000, // -0
    0xFFFF_FFFF, // all ones (also a huge index)
    0x0001_0000, // 65536 as an index
];

fn nan_geometry(rng: &mut Rng, s: &Source, v: &mut Variant) {
    let bufs = memory_buffers(s);
    let (k, mut data) = bufs[rng.below(bufs.len())].clone();
    // Aim at accessor data of this buffer when possible, else anywhere.
    let mut targets: Vec<(usize, usize, usize)> = Vec::new(); // (accessor, offset, component size)
    for (ai, a) in s.doc["accessors"]
        .as_array()
        .into_iter()
        .flatten()
        .enumerate()
    {
        let Some(view) = a["bufferView"]
            .as_u64()
            .and_then(|bv| s.doc["bufferViews"].get(bv as usize))
        else {
            continue;
        };
        if view["buffer"].as_u64() != Some(k as u64) {
            continue;
        }
        let size = match a["componentType"].as_u64() {
            Some(5120 | 5121) => 1,
            Some(5122 | 5123) => 2,
            _ => 4,
        };
        let comps = match a["type"].as_str() {
            Some("SCALAR") => 1,
            Some("VEC2") => 2,
            Some("VEC3") => 3,
            Some("VEC4") | Some("MAT2") => 4,
            Some("MAT3") => 9,
            _ => 16,
        };
        let base = view["byteOffset"].as_u64().unwrap_or(0) + a["byteOffset"].as_u64().unwrap_or(0);
        let stride = view["byteStride"].as_u64().unwrap_or((size * comps) as u64);
        let count = a["count"].as_u64().unwrap_or(0).max(1);
        let e = rng.below(count as usize) as u64;
        let c = rng.below(comps) as u64;
        targets.push((ai, (base + e * stride + c * size as u64) as usize, size));
    }
    let writes = 1 + rng.below(4);
    let mut what = Vec::new();
    for _ in 0..writes {
        let bits = *rng.pick(FLOAT_BITS);
        let (label, off, size) = if !targets.is_empty() && rng.chance(0.85) {
            let (ai, off, size) = *rng.pick(&targets);
            (format!("accessors[{ai}]"), off, size)
        } else {
            let off = rng.below(data.len().max(1)) & !3;
            (format!("buffers[{k}]"), off, 4)
        };
        let le = bits.to_le_bytes();
        // Integer components of 1 or 2 bytes get the top bytes of the pattern (0xFF.. = max).
        let src = &le[4 - size..];
        if let Some(dst) = data.get_mut(off..off + size) {
            dst.copy_from_slice(src);
            what.push(format!("{label} byte {off} = 0x{bits:08X}"));
        }
    }
    v.what = what.join("; ");
    v.bytes = with_buffer(s, k, &data);
}

/// Every (container path, key-or-index) slot of a JSON document, in document order.
fn slots(v: &Value, path: &mut Vec<Value>, out: &mut Vec<Vec<Value>>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                path.push(json!(k));
                out.push(path.clone());
                slots(x, path, out);
                path.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                path.push(json!(i));
                out.push(path.clone());
                slots(x, path, out);
                path.pop();
            }
        }
        _ => {}
    }
}

fn slots_of(doc: &Value) -> Vec<Vec<Value>> {
    let mut out = Vec::new();
    slots(doc, &mut Vec::new(), &mut out);
    // Base64 payloads are leaves, so this skips nothing big; arrays of raw numbers (matrices,
    // factors) are kept: deleting an element there is a useful mutation too.
    out
}

fn path_text(path: &[Value]) -> String {
    path.iter()
        .map(|p| match p {
            Value::String(s) => format!(".{s}"),
            other => format!("[{other}]"),
        })
        .collect()
}

fn container_mut<'a>(doc: &'a mut Value, path: &[Value]) -> Option<&'a mut Value> {
    let mut at = doc;
    for p in path {
        at = match p {
            Value::String(s) => at.get_mut(s.as_str())?,
            Value::Number(n) => at.get_mut(n.as_u64()? as usize)?,
            _ => return None,
        };
    }
    Some(at)
}

fn remove_slot(doc: &mut Value, path: &[Value]) -> bool {
    let Some((last, parent)) = path.split_last() else {
        return false;
    };
    match (container_mut(doc, parent), last) {
        (Some(Value::Object(m)), Value::String(k)) => m.remove(k).is_some(),
        (Some(Value::Array(a)), Value::Number(i)) => {
            let i = i.as_u64().unwrap_or(u64::MAX) as usize;
            (i < a.len()).then(|| a.remove(i)).is_some()
        }
        _ => false,
    }
}

fn field_delete(rng: &mut Rng, s: &Source, v: &mut Variant) {
    let mut doc = s.doc.clone();
    let n = 1 + rng.below(3);
    let mut what = Vec::new();
    for _ in 0..n {
        let all = slots_of(&doc);
        if all.is_empty() {
            break;
        }
        let p = rng.pick(&all).clone();
        if rng.chance(0.25) {
            // Replace instead of delete: the wrong type where a value is expected.
            let wrong = rng
                .pick(&[
                    json!(null),
                    json!("x"),
                    json!({}),
                    json!([]),
                    json!(-1),
                    json!(1.5),
                ])
                .clone();
            if let Some(slot) = container_mut(&mut doc, &p) {
                what.push(format!("{} = {wrong}", path_text(&p)));
                *slot = wrong;
            }
        } else if remove_slot(&mut doc, &p) {
            what.push(format!("deleted {}", path_text(&p)));
        }
    }
    v.what = what.join("; ");
    v.bytes = s.rebuild(&doc, s.bin.as_deref());
}

/// Writes `v` as JSON, emitting slot number `target` (in `slots` order) twice: the second
/// time with `second` as its value (object keys appear twice; array elements are repeated).
fn write_dup(v: &Value, out: &mut String, next: &mut usize, target: usize, second: &Value) {
    let key = |out: &mut String, k: &str| {
        out.push_str(&serde_json::to_string(k).unwrap_or_default());
        out.push(':');
    };
    match v {
        Value::Object(m) => {
            out.push('{');
            for (i, (k, x)) in m.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                let me = *next;
                *next += 1;
                key(out, k);
                write_dup(x, out, next, target, second);
                if me == target {
                    out.push(',');
                    key(out, k);
                    out.push_str(&second.to_string());
                }
            }
            out.push('}');
        }
        Value::Array(a) => {
            out.push('[');
            for (i, x) in a.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                let me = *next;
                *next += 1;
                write_dup(x, out, next, target, second);
                if me == target {
                    out.push(',');
                    out.push_str(&second.to_string());
                }
            }
            out.push(']');
        }
        other => out.push_str(&other.to_string()),
    }
}

fn field_duplicate(rng: &mut Rng, s: &Source, v: &mut Variant) {
    let all = slots_of(&s.doc);
    if all.is_empty() {
        v.bytes = s.bytes.clone();
        return;
    }
    let t = rng.below(all.len());
    let original = container_mut(&mut s.doc.clone(), &all[t])
        .cloned()
        .unwrap_or(Value::Null);
    let second = if rng.chance(0.5) {
        original
    } else {
        // The same key again with another value found somewhere in the file.
        let other = rng.pick(&all).clone();
        container_mut(&mut s.doc.clone(), &other)
            .cloned()
            .unwrap_or(Value::Null)
    };
    let mut text = String::new();
    write_dup(&s.doc, &mut text, &mut 0, t, &second);
    let shown: String = second.to_string().chars().take(40).collect();
    v.what = format!("{} duplicated (second value {shown})", path_text(&all[t]));
    v.bytes = s.wrap(text.into_bytes(), s.bin.as_deref());
}

fn glb_header(rng: &mut Rng, s: &Source, v: &mut Variant) {
    let mut b = s.bytes.clone();
    let len = b.len();
    let json_len = u32::from_le_bytes([b[12], b[13], b[14], b[15]]) as usize;
    let bin_at = 20 + json_len;
    let put = |b: &mut Vec<u8>, at: usize, val: u32| {
        if let Some(d) = b.get_mut(at..at + 4) {
            d.copy_from_slice(&val.to_le_bytes());
        }
    };
    let lengths = [
        0u32,
        1,
        3,
        4,
        11,
        12,
        19,
        20,
        0x7FFF_FFFF,
        0x8000_0000,
        u32::MAX,
    ];
    let what = match rng.below(12) {
        0 => {
            let i = rng.below(4);
            b[i] ^= 1 << rng.below(8);
            format!("magic byte {i} flipped")
        }
        1 => {
            let ver = *rng.pick(&[0u32, 1, 3, u32::MAX]);
            put(&mut b, 4, ver);
            format!("version {ver}")
        }
        2 => {
            let l = if rng.chance(0.5) {
                *rng.pick(&lengths)
            } else {
                (len as i64 + rng.below(17) as i64 - 8).max(0) as u32
            };
            put(&mut b, 8, l);
            format!("total length {l} (file {len})")
        }
        3 => {
            let l = if rng.chance(0.5) {
                *rng.pick(&lengths)
            } else {
                (json_len as i64 + rng.below(17) as i64 - 8).max(0) as u32
            };
            put(&mut b, 12, l);
            format!("JSON chunk length {l} (was {json_len})")
        }
        4 => {
            let t = *rng.pick(&[0u32, 0x004E_4942, 0x4E4F_534B, u32::MAX]);
            put(&mut b, 16, t);
            format!("JSON chunk type 0x{t:08X}")
        }
        5 if b.len() >= bin_at + 8 => {
            let old = u32::from_le_bytes([b[bin_at], b[bin_at + 1], b[bin_at + 2], b[bin_at + 3]]);
            let l = if rng.chance(0.5) {
                *rng.pick(&lengths)
            } else {
                (old as i64 + rng.below(17) as i64 - 8).max(0) as u32
            };
            put(&mut b, bin_at, l);
            format!("BIN chunk length {l} (was {old})")
        }
        6 if b.len() >= bin_at + 8 => {
            let t = *rng.pick(&[0u32, 0x4E4F_534A, 0x004E_4943, u32::MAX]);
            put(&mut b, bin_at + 4, t);
            format!("BIN chunk type 0x{t:08X}")
        }
        7 if b.len() >= bin_at + 8 => {
            // Drop the BIN chunk, fixing the total length or not.
            b.truncate(bin_at);
            if rng.chance(0.5) {
                let l = b.len() as u32;
                put(&mut b, 8, l);
                "BIN chunk removed, length fixed".into()
            } else {
                "BIN chunk removed".into()
            }
        }
        8 => {
            // An unknown chunk (to be ignored) or a second JSON / BIN chunk after the others.
            let ty = *rng.pick(&[0x1234_5678u32, 0x4E4F_534A, 0x004E_4942]);
            let body_len = *rng.pick(&[0usize, 4, 5, 64]);
            b.extend((body_len as u32).to_le_bytes());
            b.extend(ty.to_le_bytes());
            b.extend(std::iter::repeat_n(0x20u8, body_len));
            let l = b.len() as u32;
            put(&mut b, 8, l);
            format!("extra chunk 0x{ty:08X} of {body_len} bytes")
        }
        9 if b.len() >= bin_at + 8 => {
            // Swap the chunk order: BIN first.
            let json_chunk = b[12..bin_at].to_vec();
            let bin_chunk = b[bin_at..].to_vec();
            b.truncate(12);
            b.extend(bin_chunk);
            b.extend(json_chunk);
            "BIN chunk before JSON".into()
        }
        10 => {
            let cut = 12 + rng.below(16);
            b.truncate(cut.min(len));
            format!("cut inside the chunk headers at {cut}")
        }
        _ => {
            // A JSON chunk length that is not a multiple of 4 (content unchanged).
            let l = (json_len as u32).saturating_sub(1 + rng.below(3) as u32);
            put(&mut b, 12, l);
            format!("JSON chunk length {l} unaligned")
        }
    };
    v.what = what;
    v.bytes = b;
}

const HUGE: &[u64] = &[
    1 << 31,
    (1 << 32) - 1,
    1 << 32,
    3 << 30,
    1 << 40,
    1_000_000_000,
    100_000_000,
    u64::MAX,
    (1 << 53) + 1,
];

/// A PNG whose IHDR claims `w` x `h` (valid CRC), followed by an empty IDAT and IEND.
fn png_header(w: u32, h: u32) -> Vec<u8> {
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    let chunk = |png: &mut Vec<u8>, ty: &[u8], data: &[u8]| {
        png.extend((data.len() as u32).to_be_bytes());
        let mut body = ty.to_vec();
        body.extend(data);
        png.extend(&body);
        png.extend(crc32(&body).to_be_bytes());
    };
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend(h.to_be_bytes());
    ihdr.extend([8, 6, 0, 0, 0]);
    chunk(&mut png, b"IHDR", &ihdr);
    chunk(
        &mut png,
        b"IDAT",
        &[0x78, 0x9C, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01],
    );
    chunk(&mut png, b"IEND", &[]);
    png
}

/// A greyscale baseline JPEG claiming `w` x `h`: the tables and headers a decoder reads
/// before the scan (SOI, DQT, SOF0, DHT, SOS), then no scan data at all (EOI).
fn jpeg_header(w: u16, h: u16) -> Vec<u8> {
    let mut j = vec![0xFF, 0xD8];
    j.extend([0xFF, 0xDB, 0x00, 0x43, 0x00]);
    j.extend([1u8; 64]);
    j.extend([0xFF, 0xC0, 0x00, 0x0B, 0x08]);
    j.extend(h.to_be_bytes());
    j.extend(w.to_be_bytes());
    j.extend([0x01, 0x01, 0x11, 0x00]);
    for class in [0x00u8, 0x10] {
        // One 1-bit code for symbol 0 (DC: no difference; AC: end of block).
        j.extend([0xFF, 0xC4, 0x00, 0x14, class, 0x01]);
        j.extend([0u8; 15]);
        j.push(0x00);
    }
    j.extend([0xFF, 0xDA, 0x00, 0x08, 0x01, 0x01, 0x00, 0x00, 0x3F, 0x00]);
    j.extend([0xFF, 0xD9]);
    j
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

fn len_of(doc: &Value, key: &str) -> usize {
    doc[key].as_array().map_or(0, Vec::len)
}

/// Makes every mesh primitive use `materials[0]`, creating a plain material if there is none.
fn ensure_material(doc: &mut Value) {
    if len_of(doc, "materials") == 0 {
        doc["materials"] = json!([{"name": "mutated"}]);
    }
    for m in doc["meshes"].as_array_mut().into_iter().flatten() {
        for p in m["primitives"].as_array_mut().into_iter().flatten() {
            if p["material"].is_null() {
                p["material"] = json!(0);
            }
        }
    }
}

fn size_bomb(rng: &mut Rng, s: &Source, v: &mut Variant) {
    let mut doc = s.doc.clone();
    let huge = *rng.pick(HUGE);
    let what = match rng.below(8) {
        0 | 1 if len_of(&doc, "accessors") > 0 => {
            let a = rng.below(len_of(&doc, "accessors"));
            doc["accessors"][a]["count"] = json!(huge);
            format!("accessors[{a}].count = {huge}")
        }
        2 if len_of(&doc, "accessors") > 0 => {
            // No bufferView: a zero-filled accessor of huge count.
            let a = rng.below(len_of(&doc, "accessors"));
            if let Some(o) = doc["accessors"][a].as_object_mut() {
                o.remove("bufferView");
                o.remove("byteOffset");
            }
            doc["accessors"][a]["count"] = json!(huge);
            format!("accessors[{a}] zero-filled, count {huge}")
        }
        3 if len_of(&doc, "buffers") > 0 => {
            let k = rng.below(len_of(&doc, "buffers"));
            doc["buffers"][k]["byteLength"] = json!(huge);
            format!("buffers[{k}].byteLength = {huge}")
        }
        4 if len_of(&doc, "bufferViews") > 0 => {
            let k = rng.below(len_of(&doc, "bufferViews"));
            let field = *rng.pick(&["byteLength", "byteOffset"]);
            doc["bufferViews"][k][field] = json!(huge);
            format!("bufferViews[{k}].{field} = {huge}")
        }
        5 if len_of(&doc, "meshes") > 0 && len_of(&doc, "nodes") > 0 => {
            // EXT_mesh_gpu_instancing with a zero-filled TRANSLATION of huge count.
            let a = len_of(&doc, "accessors");
            if !doc["accessors"].is_array() {
                doc["accessors"] = json!([]);
            }
            if let Some(acc) = doc["accessors"].as_array_mut() {
                acc.push(json!({"componentType": 5126, "count": huge, "type": "VEC3"}));
            }
            let n = (0..len_of(&doc, "nodes"))
                .find(|&i| !doc["nodes"][i]["mesh"].is_null())
                .unwrap_or(0);
            doc["nodes"][n]["mesh"] = json!(0);
            doc["nodes"][n]["extensions"] =
                json!({"EXT_mesh_gpu_instancing": {"attributes": {"TRANSLATION": a}}});
            format!("nodes[{n}] instanced {huge} times")
        }
        _ => {
            // An image whose header claims a huge size, used by materials[0].
            let (w, h) = *rng.pick(&[
                (100_000u32, 100_000u32),
                (16_385, 1),
                (1, 4_000_000_000),
                (65_535, 65_535),
                (16_384, 16_384),
            ]);
            let bytes = if rng.chance(0.5) || w > 65_535 || h > 65_535 {
                png_header(w, h)
            } else {
                jpeg_header(w as u16, h as u16)
            };
            ensure_material(&mut doc);
            let img = len_of(&doc, "images");
            if !doc["images"].is_array() {
                doc["images"] = json!([]);
            }
            if let Some(a) = doc["images"].as_array_mut() {
                a.push(json!({"uri": format!("data:image/png;base64,{}", b64().encode(&bytes))}));
            }
            let t = len_of(&doc, "textures");
            if !doc["textures"].is_array() {
                doc["textures"] = json!([]);
            }
            if let Some(a) = doc["textures"].as_array_mut() {
                a.push(json!({"source": img}));
            }
            doc["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"] = json!({"index": t});
            format!("materials[0] texture image claims {w}x{h}")
        }
    };
    v.what = what;
    v.bytes = s.rebuild(&doc, s.bin.as_deref());
}

fn graph(rng: &mut Rng, s: &Source, v: &mut Variant) {
    let mut doc = s.doc.clone();
    let n = len_of(&doc, "nodes");
    let push_child = |doc: &mut Value, parent: usize, child: Value| {
        if !doc["nodes"][parent]["children"].is_array() {
            doc["nodes"][parent]["children"] = json!([]);
        }
        if let Some(c) = doc["nodes"][parent]["children"].as_array_mut() {
            c.push(child);
        }
    };
    let what = match rng.below(7) {
        0 if n > 0 => {
            let i = rng.below(n);
            push_child(&mut doc, i, json!(i));
            format!("nodes[{i}] is its own child")
        }
        1 if n > 0 => {
            // Any edge i -> j: a cycle when j is an ancestor of i, else a second parent or a
            // legal re-parenting of a root.
            let (i, j) = (rng.below(n), rng.below(n));
            push_child(&mut doc, i, json!(j));
            format!("nodes[{i}].children += {j}")
        }
        2 if n > 0 => {
            let i = rng.below(n);
            let bad = rng
                .pick(&[
                    json!(n),
                    json!(-1),
                    json!(u64::MAX),
                    json!("0"),
                    json!(1e39),
                ])
                .clone();
            push_child(&mut doc, i, bad.clone());
            format!("nodes[{i}].children += {bad}")
        }
        3 if n > 0 && len_of(&doc, "scenes") > 0 => {
            let i = rng.below(n);
            if let Some(a) = doc["scenes"][0]["nodes"].as_array_mut() {
                a.push(json!(i));
            }
            format!("scenes[0].nodes += {i}")
        }
        4 => {
            // JSON nested far deeper than any glTF needs.
            let depth = *rng.pick(&[100usize, 127, 128, 129, 10_000, 100_000]);
            let text = format!("{}{}", "[".repeat(depth), "]".repeat(depth));
            let mut t = serde_json::to_vec(&doc).unwrap_or_default();
            // Insert as the value of a top-level "extras" (first key position).
            let at = 1;
            let insert = format!("\"extras\":{text},");
            t.splice(at..at, insert.bytes());
            v.what = format!("extras nested {depth} deep");
            v.bytes = s.wrap(t, s.bin.as_deref());
            return;
        }
        _ => {
            // A chain of new nodes under scene 0, the last drawing mesh 0 when there is one.
            let depth = *rng.pick(&[10usize, 1000, 1023, 1024, 1025, 2000, 20_000]);
            if !doc["nodes"].is_array() {
                doc["nodes"] = json!([]);
            }
            let mesh = (len_of(&doc, "meshes") > 0).then_some(0);
            if let Some(nodes) = doc["nodes"].as_array_mut() {
                for k in 0..depth {
                    let mut node = if k + 1 < depth {
                        json!({"children": [n + k + 1]})
                    } else {
                        json!({})
                    };
                    if k + 1 == depth
                        && let Some(m) = mesh
                    {
                        node["mesh"] = json!(m);
                    }
                    nodes.push(node);
                }
            }
            if len_of(&doc, "scenes") == 0 {
                doc["scenes"] = json!([{"nodes": []}]);
            }
            if !doc["scenes"][0]["nodes"].is_array() {
                doc["scenes"][0]["nodes"] = json!([]);
            }
            if let Some(a) = doc["scenes"][0]["nodes"].as_array_mut() {
                a.push(json!(n));
            }
            doc["scene"] = json!(0);
            format!("chain of {depth} nodes")
        }
    };
    v.what = what;
    v.bytes = s.rebuild(&doc, s.bin.as_deref());
}

const FACTORS: &[f64] = &[
    1.0, 1.0000001, 1.5, 100.0, 1e30, -0.1, -1e30, 0.99, 1e39, -1e39, 0.0,
];

fn material(rng: &mut Rng, s: &Source, v: &mut Variant) {
    let mut doc = s.doc.clone();
    let f = |rng: &mut Rng| *rng.pick(FACTORS);
    let what = match rng.below(8) {
        0 | 1 => {
            ensure_material(&mut doc);
            let m = rng.below(len_of(&doc, "materials"));
            let c = [f(rng), f(rng), f(rng), f(rng)];
            doc["materials"][m]["pbrMetallicRoughness"]["baseColorFactor"] = json!(c);
            format!("materials[{m}].baseColorFactor = {c:?}")
        }
        2 => {
            ensure_material(&mut doc);
            let m = rng.below(len_of(&doc, "materials"));
            let c = [f(rng), f(rng), f(rng)];
            doc["materials"][m]["emissiveFactor"] = json!(c);
            format!("materials[{m}].emissiveFactor = {c:?}")
        }
        3 => {
            ensure_material(&mut doc);
            let m = rng.below(len_of(&doc, "materials"));
            let st = f(rng);
            doc["materials"][m]["emissiveFactor"] = json!([1.0, 1.0, 1.0]);
            doc["materials"][m]["extensions"] =
                json!({"KHR_materials_emissive_strength": {"emissiveStrength": st}});
            format!("materials[{m}] emissiveStrength = {st}")
        }
        4 => {
            // A light with out-of-range values on the first node.
            let field = *rng.pick(&["intensity", "color", "range", "spot"]);
            let val = f(rng);
            let mut light = json!({"type": *rng.pick(&["point", "spot", "directional"])});
            light[field] = match field {
                "color" => json!([val, f(rng), f(rng)]),
                "spot" => json!({"innerConeAngle": val, "outerConeAngle": f(rng)}),
                _ => json!(val),
            };
            if len_of(&doc, "nodes") == 0 {
                doc["nodes"] = json!([{}]);
                doc["scenes"] = json!([{"nodes": [0]}]);
            }
            doc["extensions"]["KHR_lights_punctual"] = json!({"lights": [light.clone()]});
            doc["nodes"][0]["extensions"]["KHR_lights_punctual"] = json!({"light": 0});
            format!("light {light}")
        }
        5 => {
            let persp = rng.chance(0.5);
            let mut cam = if persp {
                json!({"type": "perspective", "perspective": {"yfov": 0.8, "znear": 0.1, "zfar": 100.0, "aspectRatio": 1.5}})
            } else {
                json!({"type": "orthographic", "orthographic": {"xmag": 1.0, "ymag": 1.0, "znear": 0.1, "zfar": 100.0}})
            };
            let (obj, fields): (&str, &[&str]) = if persp {
                ("perspective", &["yfov", "znear", "zfar", "aspectRatio"])
            } else {
                ("orthographic", &["xmag", "ymag", "znear", "zfar"])
            };
            let field = *rng.pick(fields);
            cam[obj][field] = json!(f(rng));
            if len_of(&doc, "nodes") == 0 {
                doc["nodes"] = json!([{}]);
                doc["scenes"] = json!([{"nodes": [0]}]);
            }
            doc["cameras"] = json!([cam.clone()]);
            doc["nodes"][0]["camera"] = json!(0);
            format!("camera {cam}")
        }
        6 if len_of(&doc, "textures") > 0 => {
            ensure_material(&mut doc);
            let m = rng.below(len_of(&doc, "materials"));
            let t = json!({"offset": [f(rng), 0.0], "rotation": f(rng), "scale": [f(rng), 1.0]});
            doc["materials"][m]["pbrMetallicRoughness"]["baseColorTexture"] =
                json!({"index": 0, "extensions": {"KHR_texture_transform": t.clone()}});
            format!("materials[{m}] texture transform {t}")
        }
        _ => {
            // Vertex colours: a float COLOR_0 with values outside [0, 1] (or non-finite).
            let a = len_of(&doc, "accessors");
            let mut colors = Vec::new();
            for _ in 0..4 {
                colors.push(*rng.pick(&[2.0f32, -1.0, f32::NAN, f32::INFINITY, 0.5, 1e30]));
            }
            let Some(pos) = doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"].as_u64()
            else {
                v.what = "no primitive to colour".into();
                v.bytes = s.rebuild(&doc, s.bin.as_deref());
                return;
            };
            // An earlier stacked step may have made the count huge: colour at most 64k
            // vertices (the accessor then disagrees with POSITION, which is a mutation too).
            let count = doc["accessors"][pos as usize]["count"]
                .as_u64()
                .unwrap_or(0)
                .min(1 << 16);
            let data: Vec<u8> = (0..count)
                .flat_map(|i| colors[(i % 4) as usize].to_le_bytes().repeat(4))
                .collect();
            let k = len_of(&doc, "buffers");
            if let Some(b) = doc["buffers"].as_array_mut() {
                b.push(json!({"byteLength": data.len(), "uri": data_uri(&data)}));
            }
            let bv = len_of(&doc, "bufferViews");
            if !doc["bufferViews"].is_array() {
                doc["bufferViews"] = json!([]);
            }
            if let Some(b) = doc["bufferViews"].as_array_mut() {
                b.push(json!({"buffer": k, "byteLength": data.len()}));
            }
            if let Some(acc) = doc["accessors"].as_array_mut() {
                acc.push(json!({"bufferView": bv, "componentType": 5126, "count": count, "type": "VEC4"}));
            }
            doc["meshes"][0]["primitives"][0]["attributes"]["COLOR_0"] = json!(a);
            format!("COLOR_0 values {colors:?}")
        }
    };
    v.what = what;
    v.bytes = s.rebuild(&doc, s.bin.as_deref());
}

fn path_escape(rng: &mut Rng, s: &Source, v: &mut Variant) {
    let mut doc = s.doc.clone();
    let folder = s
        .path
        .parent()
        .and_then(|p| p.file_name())
        .map_or("x".to_string(), |f| f.to_string_lossy().into_owned());
    let mut what = Vec::new();
    // A symlink variant moves the file into the prepared folder of links.
    let links = s
        .links
        .as_ref()
        .filter(|(_, l)| !l.is_empty())
        .filter(|_| rng.chance(0.3));
    let n = len_of(&doc, "buffers");
    for k in 0..n {
        let own = s.doc["buffers"][k]["uri"]
            .as_str()
            .filter(|u| !u.starts_with("data:"))
            .unwrap_or("x.bin")
            .to_string();
        let abs = s
            .path
            .parent()
            .map(|p| p.join(&own).to_string_lossy().replace('\\', "/"))
            .unwrap_or_default();
        let uri = if let Some((_, l)) = links {
            // A link for this buffer if there is one, else any (it points at the wrong data,
            // which must not matter: it is refused before reading).
            l.iter()
                .find(|(_, b)| *b == k)
                .unwrap_or(&l[rng.below(l.len())])
                .0
                .clone()
        } else {
            match rng.below(13) {
                0 => abs,
                1 => format!("../{folder}/{own}"),
                2 => "../../../../../../../../etc/passwd".into(),
                3 => format!("..%2F{folder}%2F{own}"),
                4 => format!("..\\{folder}\\{own}"),
                5 => format!("http://example.com/{own}"),
                6 => format!("https://example.com/{own}"),
                7 => format!("file://{abs}"),
                8 => "file:///etc/passwd".into(),
                9 => format!("//server/share/{own}"),
                10 => format!("C:/models/{own}"),
                11 => format!("sub/../../{folder}/{own}"),
                _ => format!("ftp://example.com/{own}"),
            }
        };
        what.push(format!("buffers[{k}].uri = {uri:?}"));
        doc["buffers"][k]["uri"] = json!(uri);
    }
    if let Some((dir, _)) = links {
        let ext = if s.is_glb { "glb" } else { "gltf" };
        v.path = dir.join(format!("scene.{ext}"));
    }
    v.what = what.join("; ");
    // Every buffer now lies outside the folder, and the file drew triangles from them.
    v.must_refuse = true;
    v.bytes = s.rebuild(&doc, s.bin.as_deref());
}

// ---------------------------------------------------------------------------------------------
// Memory: a counting allocator, so a variant that allocates too much is a failure with its seed
// ---------------------------------------------------------------------------------------------

/// The system allocator, counting the bytes each thread holds. A variant whose loading peaks
/// more than MEMORY_LIMIT above where it started is a failure (a size bomb not refused before
/// allocating); a thread that asks for more than ABORT_LIMIT while it works on a variant is
/// stopped at once (the allocation fails, which aborts the process) after printing the seed,
/// since the kernel's OOM killer would lose it. Allocations count when asked for, not when
/// touched, so a huge `Vec::reserve` counts even though it costs nothing until used.
mod meter {
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;
    use std::io::Write as _;

    pub const MEMORY_LIMIT: i64 = 1 << 30;
    pub const ABORT_LIMIT: i64 = 8 << 30;

    thread_local! {
        static LIVE: Cell<i64> = const { Cell::new(0) };
        static PEAK: Cell<i64> = const { Cell::new(0) };
        /// The seed of the variant this thread works on (0: none).
        static SEED: Cell<u64> = const { Cell::new(0) };
    }

    pub struct Meter;

    /// Counts `delta` bytes; false if the thread would hold more than ABORT_LIMIT during a
    /// variant. `try_with`: the thread-locals may be gone while a thread exits.
    fn track(delta: i64) -> bool {
        let Ok(live) = LIVE.try_with(|l| {
            let v = l.get() + delta;
            l.set(v);
            v
        }) else {
            return true;
        };
        let _ = PEAK.try_with(|p| p.set(p.get().max(live)));
        let seed = SEED.try_with(Cell::get).unwrap_or(0);
        if delta > 0 && seed != 0 && live > ABORT_LIMIT {
            // Built in a stack buffer: no allocation inside the allocator.
            let mut buf = *b"\nABORT: variant seed 0x0000000000000000 asked for over 8 GiB; reproduce with GPURAD_MUTATION_REPRO=<that seed>\n";
            for k in 0..16 {
                let nibble = (seed >> (60 - 4 * k)) & 0xF;
                buf[24 + k] = b"0123456789ABCDEF"[nibble as usize];
            }
            let _ = std::io::stderr().write_all(&buf);
            return false;
        }
        true
    }

    // SAFETY: every method forwards to `System` with the caller's layout and pointer unchanged;
    // the counting beside it touches only this thread's counters.
    unsafe impl GlobalAlloc for Meter {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            if !track(layout.size() as i64) {
                return std::ptr::null_mut();
            }
            // SAFETY: as the caller promised for this layout.
            unsafe { System.alloc(layout) }
        }

        unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
            if !track(layout.size() as i64) {
                return std::ptr::null_mut();
            }
            // SAFETY: as the caller promised for this layout.
            unsafe { System.alloc_zeroed(layout) }
        }

        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            track(-(layout.size() as i64));
            // SAFETY: `ptr` came from this allocator (so from System) with this layout.
            unsafe { System.dealloc(ptr, layout) }
        }

        unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
            if !track(new_size as i64 - layout.size() as i64) {
                return std::ptr::null_mut();
            }
            // SAFETY: `ptr` came from this allocator with `layout`, as the caller promised.
            unsafe { System.realloc(ptr, layout, new_size) }
        }
    }

    /// Marks this thread as working on `seed` (for the abort message).
    pub fn working_on(seed: u64) {
        let _ = SEED.try_with(|s| s.set(seed));
    }

    /// Starts measuring on this thread: returns the bytes held now.
    pub fn start() -> i64 {
        let live = LIVE.try_with(Cell::get).unwrap_or(0);
        let _ = PEAK.try_with(|p| p.set(live));
        live
    }

    /// The most bytes held above `base` since `start`.
    pub fn peak_above(base: i64) -> i64 {
        PEAK.try_with(Cell::get).unwrap_or(base) - base
    }
}

#[global_allocator]
static METER: meter::Meter = meter::Meter;

// ---------------------------------------------------------------------------------------------
// Running a variant
// ---------------------------------------------------------------------------------------------

thread_local! {
    /// Set while a harness variant runs on this thread: its panics are recorded, not printed.
    static IN_HARNESS: Cell<bool> = const { Cell::new(false) };
    static LAST_PANIC: RefCell<Option<String>> = const { RefCell::new(None) };
    /// Warnings logged on this thread while `capture_warnings` runs.
    static CAPTURED: RefCell<Option<Vec<String>>> = const { RefCell::new(None) };
}

/// Installs, once, a panic hook that records harness panics (with their location) instead of
/// printing thousands of them, and a logger that captures warnings for `capture_warnings`.
fn install_hooks() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if IN_HARNESS.with(Cell::get) {
                let msg = info
                    .payload()
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| info.payload().downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "non-string panic".into());
                let at = info
                    .location()
                    .map_or(String::new(), |l| format!(" at {}:{}", l.file(), l.line()));
                LAST_PANIC.with(|p| *p.borrow_mut() = Some(format!("{msg}{at}")));
            } else {
                previous(info);
            }
        }));
        struct Capture;
        impl log::Log for Capture {
            fn enabled(&self, m: &log::Metadata) -> bool {
                m.level() <= log::Level::Warn
            }
            fn log(&self, r: &log::Record) {
                if r.level() <= log::Level::Warn {
                    CAPTURED.with(|c| {
                        if let Some(v) = c.borrow_mut().as_mut() {
                            v.push(r.args().to_string());
                        }
                    });
                }
            }
            fn flush(&self) {}
        }
        static LOGGER: Capture = Capture;
        // Another logger may already be installed in this process; then warnings are simply
        // not captured and the tests that need them say so.
        if log::set_logger(&LOGGER).is_ok() {
            log::set_max_level(log::LevelFilter::Warn);
        }
    });
}

/// Runs `f`, returning its result and the warnings it logged on this thread.
fn capture_warnings<R>(f: impl FnOnce() -> R) -> (R, Vec<String>) {
    install_hooks();
    CAPTURED.with(|c| *c.borrow_mut() = Some(Vec::new()));
    let r = f();
    let w = CAPTURED.with(|c| c.borrow_mut().take()).unwrap_or_default();
    (r, w)
}

enum Outcome {
    Loaded,
    Refused(String),
    Failed(String),
}

/// Loads one variant under catch_unwind and judges the result.
fn run_variant(v: &Variant) -> (Outcome, Duration) {
    let start = Instant::now();
    let base = meter::start();
    IN_HARNESS.with(|h| h.set(true));
    let r =
        std::panic::catch_unwind(|| load_from_bytes(&v.bytes, &v.path, &LoadOptions::default()));
    IN_HARNESS.with(|h| h.set(false));
    let took = start.elapsed();
    let outcome = match r {
        Err(_) => Outcome::Failed(format!(
            "PANIC {}",
            LAST_PANIC
                .with(|p| p.borrow_mut().take())
                .unwrap_or_default()
        )),
        Ok(Ok(scene)) if v.must_refuse => Outcome::Failed(format!(
            "loaded {} triangles through URIs outside the folder",
            scene.stats.triangles_drawn
        )),
        Ok(Ok(scene)) => match scene_problem(&scene) {
            Some(p) => Outcome::Failed(format!("accepted bad data: {p}")),
            None => Outcome::Loaded,
        },
        Ok(Err(e)) => match refusal_problem(&e, &v.path) {
            Some(p) => Outcome::Failed(p),
            None if v.must_refuse && !e.to_string().contains("uri") => {
                Outcome::Failed(format!("path escape refused without naming the uri: {e}"))
            }
            None => Outcome::Refused(e.to_string()),
        },
    };
    let peak = meter::peak_above(base);
    if took > HANG_LIMIT {
        return (
            Outcome::Failed(format!("HANG: took {took:?}, over {HANG_LIMIT:?}")),
            took,
        );
    }
    if peak > meter::MEMORY_LIMIT {
        return (
            Outcome::Failed(format!(
                "MEMORY: allocated up to {} MiB, over {} MiB",
                peak >> 20,
                meter::MEMORY_LIMIT >> 20
            )),
            took,
        );
    }
    (outcome, took)
}

/// Why a refusal is not a proper one-line message naming the file, if it is not.
fn refusal_problem(e: &gpurad::Error, path: &Path) -> Option<String> {
    let line = e.to_string();
    let gpurad::Error::Scene { path: p, message } = e else {
        return Some(format!("not a Scene error: {line}"));
    };
    if p != path {
        return Some(format!(
            "names {} instead of {}",
            p.display(),
            path.display()
        ));
    }
    if !line.starts_with(&format!("{}: ", path.display())) {
        return Some(format!("message does not start with the file: {line}"));
    }
    if message.trim().is_empty() {
        return Some("empty message".into());
    }
    if line.contains(['\n', '\r']) {
        return Some(format!("message spans lines: {line:?}"));
    }
    if message.chars().count() > 500 {
        return Some(format!("message of {} characters", message.chars().count()));
    }
    None
}

/// What in a loaded scene breaks what the rest of gpurad relies on, if anything.
fn scene_problem(s: &Scene) -> Option<String> {
    let n = s.positions.len();
    if !n.is_multiple_of(3)
        || s.normals.len() != n
        || s.uv_base.len() != n
        || s.uv_emissive.len() != n
        || s.colors.len() != n
        || s.material_ids.len() * 3 != n
    {
        return Some("per-corner arrays differ in length".into());
    }
    if let Some(i) = s.positions.iter().position(|p| !p.is_finite()) {
        return Some(format!("position {i} is not finite: {}", s.positions[i]));
    }
    let (lo, hi) = s.bounds();
    if !(hi - lo).is_finite() {
        return Some(format!("scene extent overflows: {lo} .. {hi}"));
    }
    if let Some(i) = s
        .normals
        .iter()
        .position(|n| !n.is_finite() || (n.length() - 1.0).abs() > 1e-3)
    {
        return Some(format!("normal {i} is not a unit vector: {}", s.normals[i]));
    }
    if s.uv_base
        .iter()
        .chain(&s.uv_emissive)
        .any(|u| !u.is_finite())
    {
        return Some("a texture coordinate is not finite".into());
    }
    if let Some(c) = s
        .colors
        .iter()
        .find(|c| !c.is_finite() || c.min_element() < 0.0 || c.max_element() > 1.0)
    {
        return Some(format!("vertex colour {c} is outside [0, 1]"));
    }
    if s.material_ids
        .iter()
        .any(|&m| m as usize >= s.materials.len())
    {
        return Some("material id out of range".into());
    }
    for m in &s.materials {
        let rgb = m.base_color.truncate();
        if !rgb.is_finite() || rgb.min_element() < 0.0 || rgb.max_element() > MAX_ALBEDO {
            return Some(format!(
                "material {:?}: albedo {rgb} outside [0, {MAX_ALBEDO}]",
                m.name
            ));
        }
        if !(0.0..=1.0).contains(&m.base_color.w) {
            return Some(format!("material {:?}: alpha {}", m.name, m.base_color.w));
        }
        if let gpurad::scene::AlphaMode::Mask { cutoff: c } = m.alpha_mode
            && !(c.is_finite() && c >= 0.0)
        {
            return Some(format!("material {:?}: alphaCutoff {c}", m.name));
        }
        if let Some(t) = &m.transmission
            && !(t.factor > 0.0 && t.factor <= 1.0)
        {
            return Some(format!("material {:?}: transmission {}", m.name, t.factor));
        }
        if !m.emissive.is_finite() || m.emissive.min_element() < 0.0 {
            return Some(format!("material {:?}: emission {}", m.name, m.emissive));
        }
        for t in [
            &m.base_color_texture,
            &m.emissive_texture,
            &m.transmission.as_ref().and_then(|t| t.texture.clone()),
        ]
        .into_iter()
        .flatten()
        {
            if t.texture as usize >= s.textures.len()
                || t.transform.iter().flatten().any(|x| !x.is_finite())
            {
                return Some(format!(
                    "material {:?}: bad texture reference {t:?}",
                    m.name
                ));
            }
        }
    }
    for t in &s.textures {
        if t.width == 0
            || t.height == 0
            || t.rgba8.len() != t.width as usize * t.height as usize * 4
        {
            return Some(format!(
                "texture {:?}: {}x{} with {} bytes",
                t.name,
                t.width,
                t.height,
                t.rgba8.len()
            ));
        }
    }
    for l in &s.lights {
        let ok = l.color.is_finite()
            && l.color.min_element() >= 0.0
            && l.intensity.is_finite()
            && l.intensity >= 0.0
            && l.position.is_finite()
            && l.direction.is_finite()
            && (l.direction.length() - 1.0).abs() < 1e-3
            && l.range.is_none_or(|r| r.is_finite() && r > 0.0);
        let cone_ok = match l.kind {
            gpurad::scene::LightKind::Spot {
                inner_cone_angle: i,
                outer_cone_angle: o,
            } => {
                i.is_finite()
                    && o.is_finite()
                    && 0.0 <= i
                    && i < o
                    && o <= std::f32::consts::FRAC_PI_2
            }
            _ => true,
        };
        if !ok || !cone_ok {
            return Some(format!("light {l:?} out of range"));
        }
    }
    for c in &s.cameras {
        let ok = c.world_from_camera.is_finite()
            && match c.projection {
                Projection::Perspective {
                    yfov,
                    aspect_ratio,
                    znear,
                    zfar,
                } => {
                    yfov.is_finite()
                        && yfov > 0.0
                        && yfov < std::f32::consts::PI
                        && aspect_ratio.is_none_or(|a| a.is_finite() && a > 0.0)
                        && znear.is_finite()
                        && znear > 0.0
                        && zfar.is_none_or(|f| f.is_finite() && f > znear)
                }
                Projection::Orthographic {
                    xmag,
                    ymag,
                    znear,
                    zfar,
                } => {
                    xmag.is_finite()
                        && ymag.is_finite()
                        && xmag != 0.0
                        && ymag != 0.0
                        && znear.is_finite()
                        && znear >= 0.0
                        && zfar.is_finite()
                        && zfar > znear
                }
            };
        if !ok {
            return Some(format!("camera {c:?} out of range"));
        }
    }
    None
}

// ---------------------------------------------------------------------------------------------
// The run
// ---------------------------------------------------------------------------------------------

#[derive(Default)]
struct ClassStats {
    tried: u64,
    loaded: u64,
    refused: u64,
    failures: Vec<String>,
    /// Refusal messages with numbers and file names masked -> count.
    kinds: BTreeMap<String, u64>,
    slowest: Duration,
}

/// A refusal message with its file, numbers and quoted text masked, so like refusals group.
fn refusal_kind(msg: &str, path: &Path) -> String {
    let msg = msg
        .strip_prefix(&format!("{}: ", path.display()))
        .unwrap_or(msg);
    let mut out = String::new();
    let mut quoted = false;
    for c in msg.chars() {
        if c == '"' {
            quoted = !quoted;
            if quoted {
                out.push_str("\"…\"");
            }
            continue;
        }
        if quoted {
            continue;
        }
        if c.is_ascii_digit() {
            if !out.ends_with('#') {
                out.push('#');
            }
        } else {
            out.push(c);
        }
    }
    out.chars().take(90).collect()
}

fn env_u64(name: &str) -> Option<u64> {
    let v = std::env::var(name).ok()?;
    let v = v.trim().replace('_', "");
    match v.strip_prefix("0x") {
        Some(h) => u64::from_str_radix(h, 16).ok(),
        None => v.parse().ok(),
    }
}

#[test]
fn mutation_harness() {
    install_hooks();
    let mut srcs = sources();
    assert!(!srcs.is_empty(), "no sources: scenes/ is missing");
    let _escapes = Escapes::prepare(&mut srcs);
    let srcs = Arc::new(srcs);

    if let Some(seed) = env_u64("GPURAD_MUTATION_REPRO") {
        meter::working_on(seed);
        let v = make_variant(seed, &srcs);
        println!(
            "seed 0x{seed:016X}: {} on {}: {}",
            v.class.name(),
            srcs[v.source].name,
            v.what
        );
        if let Some(dir) = std::env::var_os("GPURAD_MUTATION_DUMP") {
            let ext = if v.bytes.starts_with(b"glTF") {
                "glb"
            } else {
                "gltf"
            };
            let out = Path::new(&dir).join(format!("mutation-{seed:016x}.{ext}"));
            std::fs::write(&out, &v.bytes).expect("write the dump");
            println!("written to {}", out.display());
        }
        let (outcome, took) = run_variant(&v);
        match outcome {
            Outcome::Loaded => println!("loaded in {took:?}"),
            Outcome::Refused(m) => println!("refused in {took:?}: {m}"),
            Outcome::Failed(m) => panic!("FAILED in {took:?}: {m}"),
        }
        return;
    }

    let total = env_u64("GPURAD_MUTATIONS").unwrap_or(DEFAULT_VARIANTS);
    let base = env_u64("GPURAD_MUTATION_SEED").unwrap_or(DEFAULT_SEED);
    let threads = std::thread::available_parallelism()
        .map_or(2, |n| n.get())
        .min(16);
    println!(
        "mutation harness: {total} variants of {} sources, base seed 0x{base:016X}, {threads} threads",
        srcs.len()
    );
    let next = Arc::new(AtomicU64::new(0));
    let stats: Arc<Mutex<BTreeMap<Class, ClassStats>>> = Arc::default();
    // Per worker: the variant it is running and since when (for the hang watchdog).
    let running: Arc<Vec<Running>> = Arc::new((0..threads).map(|_| Mutex::new(None)).collect());
    let start = Instant::now();
    let workers: Vec<_> = (0..threads)
        .map(|w| {
            let (srcs, next, stats, running) =
                (srcs.clone(), next.clone(), stats.clone(), running.clone());
            std::thread::spawn(move || {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= total {
                        break;
                    }
                    let seed = variant_seed(base, i);
                    meter::working_on(seed);
                    let v = make_variant(seed, &srcs);
                    *running[w].lock().unwrap_or_else(|e| e.into_inner()) =
                        Some((seed, Instant::now()));
                    let (outcome, took) = run_variant(&v);
                    *running[w].lock().unwrap_or_else(|e| e.into_inner()) = None;
                    let mut st = stats.lock().unwrap_or_else(|e| e.into_inner());
                    let c = st.entry(v.class).or_default();
                    c.tried += 1;
                    c.slowest = c.slowest.max(took);
                    match outcome {
                        Outcome::Loaded => c.loaded += 1,
                        Outcome::Refused(m) => {
                            c.refused += 1;
                            *c.kinds.entry(refusal_kind(&m, &v.path)).or_default() += 1;
                        }
                        Outcome::Failed(m) => c.failures.push(format!(
                            "seed 0x{seed:016X} ({} on {}: {}): {m}",
                            v.class.name(),
                            srcs[v.source].name,
                            v.what.chars().take(200).collect::<String>()
                        )),
                    }
                }
            })
        })
        .collect();

    // Watchdog: a variant stuck past ABANDON_AFTER is a hang the run cannot wait out (its
    // thread cannot be stopped); report it and fail now. The process exit ends the thread.
    let mut stuck = None;
    while workers.iter().any(|w| !w.is_finished()) {
        std::thread::sleep(Duration::from_millis(50));
        for r in running.iter() {
            if let Some((seed, since)) = *r.lock().unwrap_or_else(|e| e.into_inner())
                && since.elapsed() > ABANDON_AFTER
            {
                stuck = Some(seed);
            }
        }
        if stuck.is_some() {
            break;
        }
    }
    if let Some(seed) = stuck {
        panic!(
            "HANG: variant seed 0x{seed:016X} still running after {ABANDON_AFTER:?}; reproduce with GPURAD_MUTATION_REPRO=0x{seed:016X}"
        );
    }
    for w in workers {
        let _ = w.join();
    }
    let elapsed = start.elapsed();

    let stats = stats.lock().unwrap_or_else(|e| e.into_inner());
    let mut failures = Vec::new();
    println!(
        "\n{:<50} {:>8} {:>8} {:>8} {:>8} {:>9}",
        "class", "tried", "loaded", "refused", "failed", "slowest"
    );
    for (class, c) in stats.iter() {
        println!(
            "{:<50} {:>8} {:>8} {:>8} {:>8} {:>7.0}ms",
            class.name(),
            c.tried,
            c.loaded,
            c.refused,
            c.failures.len(),
            c.slowest.as_secs_f64() * 1e3
        );
        failures.extend(c.failures.iter().cloned());
    }
    let tried: u64 = stats.values().map(|c| c.tried).sum();
    println!(
        "\n{tried} variants in {:.1} s ({:.0} per second), {} failures",
        elapsed.as_secs_f64(),
        tried as f64 / elapsed.as_secs_f64(),
        failures.len()
    );
    println!(
        "({} variants fell back to byte flips because their generator met a document it could not edit)",
        FALLBACKS.load(Ordering::Relaxed)
    );
    println!("\nmost common refusals per class:");
    for (class, c) in stats.iter() {
        let mut kinds: Vec<(&String, &u64)> = c.kinds.iter().collect();
        kinds.sort_by(|a, b| b.1.cmp(a.1));
        println!("  {}:", class.name());
        for (k, n) in kinds.iter().take(6) {
            println!("    {n:>7}  {k}");
        }
    }
    // Failures grouped by what went wrong (the text after the variant's description).
    let mut groups: BTreeMap<String, (u64, &String)> = BTreeMap::new();
    for f in &failures {
        let what = f.rsplit_once("): ").map_or(f.as_str(), |(_, w)| w);
        let e = groups
            .entry(refusal_kind(what, Path::new("")))
            .or_insert((0, f));
        e.0 += 1;
    }
    for (kind, (n, example)) in &groups {
        println!("FAIL x{n}: {kind}\n    e.g. {example}");
    }
    assert_eq!(tried, total, "not every variant ran");
    assert!(
        failures.is_empty(),
        "{} of {tried} variants failed (first: {}); reproduce one with GPURAD_MUTATION_REPRO=<seed>",
        failures.len(),
        failures[0]
    );
}

// ---------------------------------------------------------------------------------------------
// Hand-built hostile files, one test each
// ---------------------------------------------------------------------------------------------

/// A fresh, empty folder for one test.
fn tmpdir(name: &str) -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let d = std::env::temp_dir().join(format!(
        "gpurad-mutation-test-{}-{}-{name}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create a temp folder");
    d
}

/// One triangle (positions, normals, indices) in buffer 0, drawn by node 0 of scene 0, with
/// material 0 when `material` is given. Returns the document and the buffer's bytes.
fn triangle_doc(
    normals: [[f32; 3]; 3],
    positions: [[f32; 3]; 3],
    material: Option<Value>,
) -> (Value, Vec<u8>) {
    let mut bin: Vec<u8> = positions
        .iter()
        .flatten()
        .flat_map(|f| f.to_le_bytes())
        .collect();
    bin.extend(normals.iter().flatten().flat_map(|f| f.to_le_bytes()));
    bin.extend([0u16, 1, 2, 0].iter().flat_map(|i| i.to_le_bytes()));
    let mut prim = json!({"attributes": {"POSITION": 0, "NORMAL": 1}, "indices": 2});
    let mut doc = json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "buffers": [{"byteLength": bin.len(), "uri": data_uri(&bin)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 36},
            {"buffer": 0, "byteOffset": 36, "byteLength": 36},
            {"buffer": 0, "byteOffset": 72, "byteLength": 6}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
             "min": [0.0, 0.0, 0.0], "max": [1.0, 1.0, 0.0]},
            {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5123, "count": 3, "type": "SCALAR"}
        ],
        "meshes": [{"primitives": []}],
    });
    if let Some(m) = material {
        prim["material"] = json!(0);
        doc["materials"] = json!([m]);
    }
    doc["meshes"][0]["primitives"] = json!([prim]);
    (doc, bin)
}

const UNIT_TRIANGLE: [[f32; 3]; 3] = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
const UP: [[f32; 3]; 3] = [[0.0, 0.0, 1.0]; 3];

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).expect("write a test file");
    p
}

/// Loads `path` and returns the whole error line, checking it is one line naming the file.
fn refusal(path: &Path, opts: &LoadOptions) -> String {
    let start = Instant::now();
    let e = match load(path, opts) {
        Ok(s) => panic!(
            "{} loaded ({} triangles), must be refused",
            path.display(),
            s.triangle_count()
        ),
        Err(e) => e,
    };
    assert!(
        start.elapsed() < HANG_LIMIT,
        "refusal took {:?}",
        start.elapsed()
    );
    if let Some(p) = refusal_problem(&e, path) {
        panic!("{p}");
    }
    e.to_string()
}

fn refusal_of(doc: &Value, name: &str) -> String {
    let dir = tmpdir(name);
    let p = write(
        &dir,
        &format!("{name}.gltf"),
        &serde_json::to_vec(doc).unwrap_or_default(),
    );
    refusal(&p, &LoadOptions::default())
}

/// Loads `doc` from memory, returning the scene and the warnings logged.
fn load_with_warnings(doc: &Value) -> (Scene, Vec<String>) {
    let bytes = serde_json::to_vec(doc).unwrap_or_default();
    let path = Path::new("/nonexistent/warned.gltf");
    let (r, w) = capture_warnings(|| load_from_bytes(&bytes, path, &LoadOptions::default()));
    (r.unwrap_or_else(|e| panic!("{e}")), w)
}

#[test]
fn buffer_declaring_gigabytes_refused_with_the_limit() {
    // A data: URI buffer, a GLB BIN buffer and an external file buffer, each declaring 8 GiB.
    let (mut doc, bin) = triangle_doc(UP, UNIT_TRIANGLE, None);
    doc["buffers"][0]["byteLength"] = json!(8u64 << 30);
    let e = refusal_of(&doc, "gigabuffer");
    assert!(e.contains("buffers[0]") && e.contains("2 GiB limit"), "{e}");

    let dir = tmpdir("gigaglb");
    doc["buffers"][0].as_object_mut().map(|o| o.remove("uri"));
    let p = write(
        &dir,
        "t.glb",
        &glb(&serde_json::to_vec(&doc).unwrap_or_default(), Some(&bin)),
    );
    let e = refusal(&p, &LoadOptions::default());
    assert!(e.contains("buffers[0]") && e.contains("2 GiB limit"), "{e}");

    doc["buffers"][0]["uri"] = json!("t.bin");
    write(&dir, "t.bin", &bin);
    let p = write(
        &dir,
        "ext.gltf",
        &serde_json::to_vec(&doc).unwrap_or_default(),
    );
    let e = refusal(&p, &LoadOptions::default());
    assert!(e.contains("buffers[0]") && e.contains("2 GiB limit"), "{e}");
}

#[test]
fn accessor_declaring_gigabytes_refused_with_the_limit() {
    // Drawn through its count: 2^31 vertices is 715 million triangles, refused by the triangle
    // limit before anything is decoded.
    let (mut doc, _) = triangle_doc(UP, UNIT_TRIANGLE, None);
    let mut unindexed = doc.clone();
    unindexed["meshes"][0]["primitives"][0]
        .as_object_mut()
        .map(|p| p.remove("indices"));
    unindexed["accessors"][0]["count"] = json!(1u64 << 31);
    unindexed["accessors"][1]["count"] = json!(1u64 << 31);
    let e = refusal_of(&unindexed, "gigaaccessor");
    assert!(
        e.contains("scenes[0] draws 715827882 triangles") && e.contains("limit of 33554432"),
        "{e}"
    );

    // Indexed (3 indices), so the triangle count is fine, but POSITION claims 16 GiB of a
    // 36-byte view: refused by the range check, which names the view's length.
    doc["accessors"][0]["count"] = json!(1u64 << 30);
    let e = refusal_of(&doc, "gigaposition");
    assert!(
        e.contains("accessors[0]") && e.contains("more than bufferViews[0] byteLength 36"),
        "{e}"
    );

    // No bufferView at all: zeros of a huge count, refused by the zero-fill limit.
    doc["accessors"][0] = json!({"componentType": 5126, "count": 1u64 << 30, "type": "VEC3",
                                 "min": [0.0, 0.0, 0.0], "max": [0.0, 0.0, 0.0]});
    let e = refusal_of(&doc, "gigazeros");
    assert!(
        e.contains("accessors[0]")
            && e.contains("zero-fill (gpurad's limit is 67108864 components)"),
        "{e}"
    );
}

#[test]
fn instancing_bomb_refused_with_the_limit() {
    // A 1 kB file asking for 2^40 instances of a triangle through a zero-filled accessor.
    let (mut doc, _) = triangle_doc(UP, UNIT_TRIANGLE, None);
    if let Some(a) = doc["accessors"].as_array_mut() {
        a.push(json!({"componentType": 5126, "count": 1u64 << 40, "type": "VEC3"}));
    }
    doc["nodes"][0]["extensions"] =
        json!({"EXT_mesh_gpu_instancing": {"attributes": {"TRANSLATION": 3}}});
    doc["extensionsUsed"] = json!(["EXT_mesh_gpu_instancing"]);
    let e = refusal_of(&doc, "instances");
    assert!(
        e.contains("1099511627776 triangles") && e.contains("limit of 33554432"),
        "{e}"
    );
}

#[test]
fn image_header_claiming_100000_pixels_refused_with_the_limit() {
    for (kind, bytes) in [
        ("png", png_header(100_000, 100_000)),
        ("jpeg", jpeg_header(65_000, 65_000)),
    ] {
        let mat =
            json!({"name": "bomb", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}});
        let (mut doc, _) = triangle_doc(UP, UNIT_TRIANGLE, Some(mat));
        doc["images"] =
            json!([{"uri": format!("data:image/{kind};base64,{}", b64().encode(&bytes))}]);
        doc["textures"] = json!([{"source": 0}]);
        let e = refusal_of(&doc, kind);
        assert!(
            e.contains("images[0]") && e.contains("exceeds the 16384x16384 limit"),
            "{kind}: {e}"
        );
    }
}

#[test]
fn node_cycles_refused() {
    let (base, _) = triangle_doc(UP, UNIT_TRIANGLE, None);
    // Self-loop; a two-node loop under the root; a loop with no root at all.
    for (nodes, scene_nodes, want) in [
        (
            json!([{"mesh": 0, "children": [0]}]),
            json!([0]),
            "nodes[0] lists itself as a child (a cycle)",
        ),
        (
            json!([{"children": [1]}, {"children": [2]}, {"mesh": 0, "children": [1]}]),
            json!([0]),
            "nodes[1] has two parents",
        ),
        (
            json!([{"children": [1]}, {"mesh": 0, "children": [0]}]),
            json!([]),
            "is part of a cycle in the node hierarchy",
        ),
    ] {
        let mut doc = base.clone();
        doc["nodes"] = nodes;
        doc["scenes"][0]["nodes"] = scene_nodes;
        let e = refusal_of(&doc, "cycle");
        assert!(e.contains(want), "{e}");
    }
}

#[test]
fn million_level_node_chain_refused_with_the_limit() {
    // Written as text: 1,000,000 nodes, each the only child of the one before (20 MB of JSON).
    const LEVELS: usize = 1_000_000;
    let (doc, _) = triangle_doc(UP, UNIT_TRIANGLE, None);
    let mut text = serde_json::to_string(&doc).unwrap_or_default();
    let mut nodes = String::with_capacity(LEVELS * 20);
    nodes.push('[');
    for i in 0..LEVELS {
        if i + 1 < LEVELS {
            nodes.push_str(&format!("{{\"children\":[{}]}},", i + 1));
        } else {
            nodes.push_str("{\"mesh\":0}]");
        }
    }
    text = text.replace("\"nodes\":[{\"mesh\":0}]", &format!("\"nodes\":{nodes}"));
    let dir = tmpdir("deep");
    let p = write(&dir, "deep.gltf", text.as_bytes());
    let start = Instant::now();
    let e = load(&p, &LoadOptions::default())
        .map(|_| ())
        .expect_err("a million levels must be refused");
    println!(
        "1,000,000-level chain refused in {:?}: {e}",
        start.elapsed()
    );
    assert!(e.to_string().contains("more than 1024 levels deep"), "{e}");
}

#[test]
fn nan_infinite_and_huge_positions_refused_naming_the_accessor() {
    for (bad, want) in [
        (f32::NAN, "element 1 is not finite"),
        (f32::INFINITY, "element 1 is not finite"),
        (f32::NEG_INFINITY, "element 1 is not finite"),
        (3e38, "beyond gpurad's coordinate limit 1e18"),
    ] {
        let mut p = UNIT_TRIANGLE;
        p[1][0] = bad;
        let (doc, _) = triangle_doc(UP, p, None);
        let e = refusal_of(&doc, "nanpos");
        assert!(
            e.contains("accessors[0] (POSITION of meshes[0].primitives[0])") && e.contains(want),
            "{bad}: {e}"
        );
    }
    // Finite in the file, infinite once the node scales it.
    let (mut doc, _) = triangle_doc(UP, UNIT_TRIANGLE, None);
    doc["nodes"][0]["scale"] = json!([1e30, 1e30, 1e30]);
    doc["nodes"] = json!([{"children": [1], "scale": [1e30, 1e30, 1e30]}, {"mesh": 0, "scale": [1e30, 1e30, 1e30]}]);
    let e = refusal_of(&doc, "scaled");
    assert!(e.contains("nodes[") && e.contains("not finite"), "{e}");
}

#[test]
fn nan_normals_become_flat_with_a_warning_naming_the_accessor() {
    let (doc, _) = triangle_doc(
        [
            [f32::NAN, 0.0, 1.0],
            [0.0, 0.0, f32::INFINITY],
            [0.0, 0.0, 1.0],
        ],
        UNIT_TRIANGLE,
        None,
    );
    let (s, w) = load_with_warnings(&doc);
    assert_eq!(s.normals, vec![glam::Vec3::Z; 3]);
    assert!(
        w.iter().any(|m| m.contains(
            "accessors[1] (NORMAL of meshes[0].primitives[0]): 2 of 3 normals are not finite"
        )),
        "{w:?}"
    );
}

#[test]
fn albedo_at_or_above_one_clamped_with_a_warning_naming_the_material() {
    for (factor, want) in [
        (
            [1.0, 1.0, 1.0, 1.0],
            [MAX_ALBEDO, MAX_ALBEDO, MAX_ALBEDO, 1.0],
        ),
        ([1.5, -0.2, 0.5, 2.0], [MAX_ALBEDO, 0.0, 0.5, 1.0]),
        ([1e30, 0.99, 0.2, -1.0], [MAX_ALBEDO, 0.99, 0.2, 0.0]),
    ] {
        let mat = json!({"name": "Snow", "pbrMetallicRoughness": {"baseColorFactor": factor}});
        let (doc, _) = triangle_doc(UP, UNIT_TRIANGLE, Some(mat));
        let (s, w) = load_with_warnings(&doc);
        assert_eq!(s.materials[0].base_color.to_array(), want, "{factor:?}");
        assert!(
            w.iter()
                .any(|m| m.contains("materials[0] \"Snow\": baseColorFactor")),
            "{factor:?}: {w:?}"
        );
        assert!(
            w.iter()
                .all(|m| m.starts_with("/nonexistent/warned.gltf: ")),
            "{w:?}"
        );
    }
    // In range: no warning. No material: gpurad's default, white at MAX_ALBEDO.
    let mat =
        json!({"name": "Grey", "pbrMetallicRoughness": {"baseColorFactor": [0.5, 0.5, 0.5, 1.0]}});
    let (s, w) = load_with_warnings(&triangle_doc(UP, UNIT_TRIANGLE, Some(mat)).0);
    assert!(w.is_empty() && s.materials[0].base_color.x == 0.5, "{w:?}");
    let (s, _) = load_with_warnings(&triangle_doc(UP, UNIT_TRIANGLE, None).0);
    assert_eq!(
        s.materials[0].base_color.truncate(),
        glam::Vec3::splat(MAX_ALBEDO)
    );
    // Not finite: refused, naming the material.
    let mat = json!({"pbrMetallicRoughness": {"baseColorFactor": [1e39, 0.5, 0.5, 1.0]}});
    let e = refusal_of(&triangle_doc(UP, UNIT_TRIANGLE, Some(mat)).0, "infalbedo");
    assert!(
        e.contains("materials[0]: baseColorFactor or emissive factor is not finite"),
        "{e}"
    );
}

#[test]
fn negative_emission_clamped_with_a_warning_naming_the_material() {
    let mat = json!({"name": "Lamp", "emissiveFactor": [-1.0, 0.5, 2.0]});
    let (s, w) = load_with_warnings(&triangle_doc(UP, UNIT_TRIANGLE, Some(mat)).0);
    assert_eq!(s.materials[0].emissive, glam::Vec3::new(0.0, 0.5, 2.0));
    assert!(
        w.iter()
            .any(|m| m.contains("materials[0] \"Lamp\": emission") && m.contains("negative")),
        "{w:?}"
    );
    // A negative KHR_materials_emissive_strength turns the whole emission negative.
    let mat = json!({"emissiveFactor": [1.0, 1.0, 1.0],
                     "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": -3.0}}});
    let (s, w) = load_with_warnings(&triangle_doc(UP, UNIT_TRIANGLE, Some(mat)).0);
    assert_eq!(s.materials[0].emissive, glam::Vec3::ZERO);
    assert!(
        w.iter()
            .any(|m| m.contains("materials[0]: emission (-3, -3, -3) is negative")),
        "{w:?}"
    );
}

#[test]
fn vertex_colours_outside_unit_range_clamped_with_a_warning() {
    let (mut doc, mut bin) = triangle_doc(UP, UNIT_TRIANGLE, None);
    let colours = [
        [2.0f32, 0.5, -1.0, 1.0],
        [f32::NAN, 0.0, 0.0, 1.0],
        [0.25, 0.25, 0.25, 1.0],
    ];
    let at = bin.len();
    bin.extend([0u8; 2]); // align to 4
    bin.extend(colours.iter().flatten().flat_map(|f| f.to_le_bytes()));
    doc["buffers"][0] = json!({"byteLength": bin.len(), "uri": data_uri(&bin)});
    if let Some(v) = doc["bufferViews"].as_array_mut() {
        v.push(json!({"buffer": 0, "byteOffset": at + 2, "byteLength": 48}));
    }
    if let Some(a) = doc["accessors"].as_array_mut() {
        a.push(json!({"bufferView": 3, "componentType": 5126, "count": 3, "type": "VEC4"}));
    }
    doc["meshes"][0]["primitives"][0]["attributes"]["COLOR_0"] = json!(3);
    let (s, w) = load_with_warnings(&doc);
    assert_eq!(s.colors[0], glam::Vec4::new(1.0, 0.5, 0.0, 1.0));
    assert_eq!(s.colors[1], glam::Vec4::ONE);
    assert_eq!(s.colors[2], glam::Vec4::new(0.25, 0.25, 0.25, 1.0));
    assert!(
        w.iter().any(
            |m| m.contains("accessors[3] (COLOR_0 of meshes[0].primitives[0]): 2 of 3 colours")
        ),
        "{w:?}"
    );
}

#[test]
fn lights_and_cameras_out_of_range_clamped_or_skipped_with_warnings() {
    let (mut doc, _) = triangle_doc(UP, UNIT_TRIANGLE, None);
    doc["extensionsUsed"] = json!(["KHR_lights_punctual"]);
    doc["extensions"] = json!({"KHR_lights_punctual": {"lights": [
        {"type": "point", "color": [-1.0, 1.0, 1.0], "intensity": -5.0},
        {"type": "spot", "spot": {"innerConeAngle": 1.0, "outerConeAngle": 0.5}},
        {"type": "spot", "spot": {"innerConeAngle": 0.0, "outerConeAngle": 0.0}},
    ]}});
    doc["cameras"] = json!([
        {"type": "perspective", "perspective": {"yfov": -1.0, "znear": 0.1}},
        {"type": "orthographic", "orthographic": {"xmag": 1.0, "ymag": 1.0, "znear": 1.0, "zfar": 0.5}},
        {"type": "perspective", "perspective": {"yfov": 0.8, "znear": 0.1}},
    ]);
    let mut nodes = vec![json!({"mesh": 0, "children": [1, 2, 3, 4, 5, 6]})];
    for l in 0..3 {
        nodes.push(json!({"extensions": {"KHR_lights_punctual": {"light": l}}}));
    }
    for c in 0..3 {
        nodes.push(json!({"camera": c}));
    }
    doc["nodes"] = json!(nodes);
    let (s, w) = load_with_warnings(&doc);
    assert_eq!(s.lights.len(), 2, "{:?}", s.lights);
    assert_eq!(
        (s.lights[0].color, s.lights[0].intensity),
        (glam::Vec3::new(0.0, 1.0, 1.0), 0.0)
    );
    match s.lights[1].kind {
        gpurad::scene::LightKind::Spot {
            inner_cone_angle: i,
            outer_cone_angle: o,
        } => assert!(i < o && o == 0.5, "{i} {o}"),
        k => panic!("{k:?}"),
    }
    assert_eq!(s.cameras.len(), 1);
    for want in [
        "lights[0]: colour",
        "lights[0]: intensity -5 is negative",
        "lights[1]: spot cone angles",
        "lights[2]: outerConeAngle 0 lights nothing",
        "cameras[0]: perspective.yfov -1 is not in (0, pi); camera skipped",
        "cameras[1]: orthographic.zfar 0.5 is not beyond znear 1; camera skipped",
    ] {
        assert!(w.iter().any(|m| m.contains(want)), "{want}: {w:?}");
    }
}

/// A triangle file `t.gltf` in a fresh folder whose buffer 0 has `uri`, plus `tri.bin`
/// (the buffer) in a sibling folder `outside`, for the path-escape tests.
fn escape_case(name: &str, uri: &dyn Fn(&Path) -> String) -> (PathBuf, PathBuf) {
    let root = tmpdir(name);
    let (inside, outside) = (root.join("inside"), root.join("outside"));
    for d in [&inside, &outside] {
        std::fs::create_dir_all(d).expect("create a test folder");
    }
    let (mut doc, bin) = triangle_doc(UP, UNIT_TRIANGLE, None);
    write(&outside, "tri.bin", &bin);
    doc["buffers"][0]["uri"] = json!(uri(&outside));
    let p = write(
        &inside,
        "t.gltf",
        &serde_json::to_vec(&doc).unwrap_or_default(),
    );
    (p, outside)
}

fn allow() -> LoadOptions {
    LoadOptions {
        allow_outside_paths: true,
        ..Default::default()
    }
}

#[test]
fn absolute_path_uri_refused_unless_allowed() {
    let (p, _) = escape_case("abs", &|out| {
        out.join("tri.bin").to_string_lossy().replace('\\', "/")
    });
    let e = refusal(&p, &LoadOptions::default());
    assert!(
        e.contains("buffers[0].uri") && e.contains("is an absolute path"),
        "{e}"
    );
    assert_eq!(load(&p, &allow()).map(|s| s.triangle_count()).ok(), Some(1));
}

#[test]
fn dotdot_escape_refused_unless_allowed() {
    for uri in [
        "../outside/tri.bin",
        "sub/../../outside/tri.bin",
        "..%2Foutside%2Ftri.bin",
        "..\\outside\\tri.bin",
    ] {
        let (p, _) = escape_case("dotdot", &|_| uri.to_string());
        let e = refusal(&p, &LoadOptions::default());
        assert!(
            e.contains("buffers[0].uri") && e.contains("leaves the glTF's folder"),
            "{uri}: {e}"
        );
    }
    let (p, _) = escape_case("dotdot-allowed", &|_| "../outside/tri.bin".into());
    assert_eq!(load(&p, &allow()).map(|s| s.triangle_count()).ok(), Some(1));
}

#[test]
fn network_schemes_refused_even_when_allowed() {
    for uri in [
        "http://example.com/tri.bin",
        "https://example.com/tri.bin",
        "ftp://example.com/tri.bin",
    ] {
        let (p, _) = escape_case("net", &|_| uri.to_string());
        for opts in [LoadOptions::default(), allow()] {
            let e = refusal(&p, &opts);
            assert!(
                e.contains("buffers[0].uri") && e.contains("is not supported"),
                "{uri}: {e}"
            );
        }
    }
}

#[test]
fn file_uri_refused_unless_allowed() {
    let (p, _) = escape_case("fileuri", &|out| {
        format!(
            "file://{}",
            out.join("tri.bin").to_string_lossy().replace('\\', "/")
        )
    });
    let e = refusal(&p, &LoadOptions::default());
    assert!(
        e.contains("buffers[0].uri") && e.contains("URI scheme \"file:\" is not supported"),
        "{e}"
    );
    assert_eq!(load(&p, &allow()).map(|s| s.triangle_count()).ok(), Some(1));
}

#[cfg(unix)]
#[test]
fn symlinks_out_of_the_folder_refused_unless_allowed() {
    // A link to a file outside, and a link to a folder outside with the file reached through it.
    for (link, uri) in [("tri.bin", "tri.bin"), ("out", "out/tri.bin")] {
        let (p, outside) = escape_case("symlink", &|_| uri.to_string());
        let inside = p.parent().unwrap_or(Path::new("."));
        let target = if link == "out" {
            outside.clone()
        } else {
            outside.join("tri.bin")
        };
        assert!(
            symlink(&target, &inside.join(link)),
            "cannot create a symlink"
        );
        let e = refusal(&p, &LoadOptions::default());
        assert!(
            e.contains("buffers[0].uri") && e.contains("leads through a symbolic link"),
            "{uri}: {e}"
        );
        assert_eq!(
            load(&p, &allow()).map(|s| s.triangle_count()).ok(),
            Some(1),
            "{uri}"
        );
    }
    // A link that stays inside the folder is fine, and so is a folder reached through a link.
    let (p, _) = escape_case("symlink-inside", &|_| "alias.bin".into());
    let inside = p.parent().unwrap_or(Path::new(".")).to_path_buf();
    let (_, bin) = triangle_doc(UP, UNIT_TRIANGLE, None);
    write(&inside, "real.bin", &bin);
    assert!(symlink(&inside.join("real.bin"), &inside.join("alias.bin")));
    assert_eq!(
        load(&p, &LoadOptions::default())
            .map(|s| s.triangle_count())
            .ok(),
        Some(1)
    );
    let via = inside.parent().unwrap_or(Path::new(".")).join("via");
    assert!(symlink(&inside, &via));
    assert_eq!(
        load(&via.join("t.gltf"), &LoadOptions::default())
            .map(|s| s.triangle_count())
            .ok(),
        Some(1)
    );
}

#[test]
fn data_uris_load() {
    let (doc, _) = triangle_doc(UP, UNIT_TRIANGLE, None);
    let bytes = serde_json::to_vec(&doc).unwrap_or_default();
    let s = load_from_bytes(
        &bytes,
        Path::new("/nonexistent/folder/t.gltf"),
        &LoadOptions::default(),
    );
    assert_eq!(s.map(|s| s.triangle_count()).ok(), Some(1));
}

#[test]
fn refusals_stay_on_one_line_and_short() {
    // A URI with a line break and a megabyte of text: quoted abbreviated, on one line.
    let (mut doc, _) = triangle_doc(UP, UNIT_TRIANGLE, None);
    doc["buffers"][0]["uri"] = json!(format!("/abs\nolute/{}", "x".repeat(1 << 20)));
    let e = refusal_of(&doc, "longuri");
    assert!(
        e.contains("is an absolute path") && e.len() < 600,
        "{} chars: {}",
        e.len(),
        &e[..e.len().min(300)]
    );
    // A refusal from a file read from memory names the path it was given.
    let p = Path::new("/somewhere/else/scene.glb");
    let e = load_from_bytes(b"glTF\x02\0\0\0", p, &LoadOptions::default())
        .map(|_| ())
        .expect_err("refused");
    assert_eq!(refusal_problem(&e, p), None);
    assert_eq!(
        e.to_string(),
        "/somewhere/else/scene.glb: GLB: 8 bytes is shorter than the 12-byte header"
    );
}

#[test]
fn file_and_memory_loaders_agree() {
    let dir = tmpdir("agree");
    let (doc, _) = triangle_doc(UP, UNIT_TRIANGLE, None);
    let bytes = serde_json::to_vec(&doc).unwrap_or_default();
    let p = write(&dir, "t.gltf", &bytes);
    let a = load(&p, &LoadOptions::default()).expect("file");
    let b = load_from_bytes(&bytes, &p, &LoadOptions::default()).expect("memory");
    assert_eq!(
        (a.positions, a.normals, a.materials, a.source),
        (b.positions, b.normals, b.materials, b.source)
    );
}

#[cfg(unix)]
#[test]
fn fifo_as_scene_or_buffer_refused_without_blocking() {
    // Opening a FIFO for reading blocks until a writer comes: the loader must look first.
    let dir = tmpdir("fifo");
    let made = |name: &str| {
        std::process::Command::new("mkfifo")
            .arg(dir.join(name))
            .status()
            .is_ok_and(|s| s.success())
    };
    if !made("scene.gltf") || !made("tri.bin") {
        eprintln!("SKIPPED: mkfifo not available");
        return;
    }
    let e = refusal(&dir.join("scene.gltf"), &LoadOptions::default());
    assert!(e.contains("not a regular file"), "{e}");
    let (mut doc, _) = triangle_doc(UP, UNIT_TRIANGLE, None);
    doc["buffers"][0]["uri"] = json!("tri.bin");
    let p = write(
        &dir,
        "t.gltf",
        &serde_json::to_vec(&doc).unwrap_or_default(),
    );
    let e = refusal(&p, &LoadOptions::default());
    assert!(
        e.contains("buffers[0]") && e.contains("not a regular file"),
        "{e}"
    );
}
