//! Saved transfers (`--save-transfer FILE`, `--load-transfer FILE`): the elements (sites,
//! radii, integrals) and R in one file, so a static scene is solved once and relit many
//! times. R depends on the geometry, the albedo and the elements, not on the lights or the
//! emission strengths (seed, section VII); the file records a fingerprint of exactly those
//! inputs and the options that made the elements, and a load that does not match is
//! refused with what differs.
//!
//! Layout (little-endian):
//!
//! | bytes | what |
//! |---|---|
//! | 8 | magic `GPURADTR` |
//! | 4 | format version ([`VERSION`]) |
//! | 4 | header length h (at most [`MAX_HEADER`]) |
//! | h | header, JSON ([`Header`]): fingerprints, options, counts, section lengths |
//! | ... | the sections the header lists, in its order: `sites` (80 B each, src/solve/centroids.rs `Site`), `radii` (2 f32 each), `weights` and `row_scale` (f32 each, where the solve made element integrals), then `dense` (n x n f32, row-major) or `counts` (n x M u32: elements at each gather ray's hit), `row_lengths` (n u32: each row's entries) and `entries` (the (element, phi) pairs of every row in turn, its repeated elements mostly merged: an element may stand more than once in a row, its entries adding) |
//! | 8 | FNV-1a 64 of every byte before it |

use super::bases::{Basis, BasisGroups};
use super::centroids::Site;
use super::integrals::PairwiseWeights;
use super::pipeline::{Sampling, SolveOptions, SolvedScene, StoredTransfer, TransferKind};
use super::radii::NeighborSet;
use super::transfer::GatherLists;
use crate::gpu::Gpu;
use crate::scene::{AlphaMode, Scene, UvSet};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

pub const MAGIC: [u8; 8] = *b"GPURADTR";
/// Bumped whenever the layout or the meaning of a section changes. 2: the gather rays draw
/// from a salted stream of their own, so a version-1 R no longer came from the rays that
/// trace its emission H again. 3: a row's repeated elements are merged
/// (wgsl/compact_rows.wgsl `merge_main`), so the rows' lengths are a section of their own.
/// 4: phi_S's gather rows are dense (wgsl/compact_rows.wgsl `dense_main`); a version-3 phi_S
/// file written on lavapipe may hold rows its packing cut short at the adapter's loop limit
/// (RELIABILITY.md "lavapipe's loop limit"), so none is read as if whole.
pub const VERSION: u32 = 4;
/// The longest header read (a corrupted length is refused before allocating it).
pub const MAX_HEADER: u32 = 1 << 20;

/// The options the elements and R depend on. The lights, emission strengths, kernel,
/// tolerance and image options are not among them: a load may change those freely.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransferKey {
    pub sampling: Sampling,
    pub seed: u32,
    pub neighbors: u32,
    /// Which sites alpha-dot counts (files from before the option counted all).
    #[serde(default)]
    pub radius_neighbors: NeighborSet,
    /// phi_L: the probes per element its radii were grown to cover (0: the nominal radii,
    /// as in files from before the option; src/solve/coverage.rs).
    #[serde(default)]
    pub gap_probes: u32,
    /// phi_L: K of the occlusion bound on its radii (0: none, as in files from before the
    /// option; src/solve/occlusion.rs).
    #[serde(default)]
    pub radius_occlusion: f32,
    pub basis: Basis,
    /// Whether the basis draws on a point's own material first (files from before the
    /// option hold ungrouped sites).
    #[serde(default)]
    pub basis_groups: BasisGroups,
    pub transfer: TransferKind,
    /// The pairwise estimator's point sources (not used by gather).
    pub weights: PairwiseWeights,
    /// Gather rays per element (not used by pairwise).
    pub rays: u32,
    /// Gather: the lists kept per ray (files from before the option hold full lists).
    #[serde(default)]
    pub lists: GatherLists,
}

impl TransferKey {
    pub fn of(o: &SolveOptions, transfer: TransferKind) -> TransferKey {
        TransferKey {
            sampling: o.sampling,
            seed: o.seed,
            neighbors: o.neighbors,
            radius_neighbors: o.radius_neighbors,
            gap_probes: if o.basis == Basis::Lehtinen {
                o.gap_probes
            } else {
                0
            },
            radius_occlusion: if o.basis == Basis::Lehtinen {
                o.radius_occlusion
            } else {
                0.0
            },
            basis: o.basis,
            basis_groups: o.basis_groups,
            transfer,
            weights: o.weights,
            rays: o.rays,
            lists: o.gather_lists,
        }
    }

    /// Each option that differs from `asked`, as "--flag: FILE's value in the file, ASKED
    /// asked"; options the estimator does not use are not compared.
    pub fn differences(&self, asked: &TransferKey) -> Vec<String> {
        let mut d = Vec::new();
        let sampling = |s: &Sampling| match s {
            Sampling::Count(n) => format!("--centroids {n}"),
            Sampling::MinSeparation(x) => format!("--min-separation {x}"),
        };
        if self.sampling != asked.sampling {
            d.push(format!(
                "{} in the file, {} asked",
                sampling(&self.sampling),
                sampling(&asked.sampling)
            ));
        }
        let mut cmp = |flag: &str, a: String, b: String| {
            if a != b {
                d.push(format!("{flag} {a} in the file, {flag} {b} asked"));
            }
        };
        cmp("--seed", self.seed.to_string(), asked.seed.to_string());
        cmp(
            "--neighbors",
            self.neighbors.to_string(),
            asked.neighbors.to_string(),
        );
        cmp(
            "--radius-neighbors",
            format!("{:?}", self.radius_neighbors).to_lowercase(),
            format!("{:?}", asked.radius_neighbors).to_lowercase(),
        );
        cmp(
            "--gap-probes",
            self.gap_probes.to_string(),
            asked.gap_probes.to_string(),
        );
        cmp(
            "--radius-occlusion",
            self.radius_occlusion.to_string(),
            asked.radius_occlusion.to_string(),
        );
        cmp(
            "--basis",
            format!("{:?}", self.basis).to_lowercase(),
            format!("{:?}", asked.basis).to_lowercase(),
        );
        cmp(
            "--basis-groups",
            format!("{:?}", self.basis_groups).to_lowercase(),
            format!("{:?}", asked.basis_groups).to_lowercase(),
        );
        cmp(
            "--transfer",
            format!("{:?}", self.transfer).to_lowercase(),
            format!("{:?}", asked.transfer).to_lowercase(),
        );
        if self.transfer == asked.transfer {
            match self.transfer {
                TransferKind::Pairwise => cmp(
                    "--weights",
                    format!("{:?}", self.weights).to_lowercase(),
                    format!("{:?}", asked.weights).to_lowercase(),
                ),
                TransferKind::Gather => {
                    cmp("--rays", self.rays.to_string(), asked.rays.to_string());
                    cmp(
                        "--gather-lists",
                        format!("{:?}", self.lists).to_lowercase(),
                        format!("{:?}", asked.lists).to_lowercase(),
                    );
                }
            }
        }
        d
    }
}

/// FNV-1a, 64 bits: the file's checksum and the scene fingerprints (integrity and
/// identity, not security).
#[derive(Debug, Clone, Copy)]
pub struct Fnv64(u64);

impl Default for Fnv64 {
    fn default() -> Self {
        Fnv64(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv64 {
    pub fn update(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }

    pub fn value(self) -> u64 {
        self.0
    }
}

/// What of the scene R depends on: the triangles (positions, shading normals, which
/// material) and the albedo (base colour factors and textures, their coordinates, vertex
/// colours, double-sidedness, alpha cut-outs and blending: what rays and sites see). Emission is left out
/// on purpose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneKey {
    pub triangles: u64,
    pub materials: u64,
    pub geometry: String,
    pub albedo: String,
}

/// A material's use of a texture in a scene key: its transform, size, sampler and texels.
fn texture_key(a: &mut Fnv64, scene: &Scene, t: &Option<crate::scene::TextureRef>) {
    match t {
        Some(t) => {
            a.update(&[1]);
            a.update(bytemuck::cast_slice(&t.transform));
            match scene.textures.get(t.texture as usize) {
                Some(tex) => {
                    a.update(bytemuck::cast_slice(&[tex.width, tex.height]));
                    a.update(format!("{:?}{:?}{}", tex.wrap_s, tex.wrap_t, tex.nearest).as_bytes());
                    a.update(&tex.rgba8);
                }
                None => a.update(&[0]),
            }
        }
        None => a.update(&[0]),
    }
}

impl SceneKey {
    pub fn of(scene: &Scene) -> SceneKey {
        let mut g = Fnv64::default();
        g.update(bytemuck::cast_slice(&scene.positions));
        g.update(bytemuck::cast_slice(&scene.normals));
        g.update(bytemuck::cast_slice(&scene.material_ids));
        let mut a = Fnv64::default();
        for m in &scene.materials {
            a.update(bytemuck::cast_slice(&m.base_color.to_array()));
            a.update(&[m.double_sided as u8]);
            // A mask or blend moves sites and lets rays through: R changes with it.
            // Opaque materials add nothing, so keys of files from before cut-outs still
            // match.
            match m.alpha_mode {
                AlphaMode::Opaque => {}
                AlphaMode::Mask { cutoff } => {
                    a.update(b"mask");
                    a.update(&cutoff.to_le_bytes());
                }
                AlphaMode::Blend => a.update(b"blend"),
            }
            // Transmission lets rays through as a blend does (nothing for materials
            // without it, as above).
            if let Some(t) = &m.transmission {
                a.update(b"transmission");
                a.update(&t.factor.to_le_bytes());
                a.update(&[t.uv as u8]);
                texture_key(&mut a, scene, &t.texture);
            }
            texture_key(&mut a, scene, &m.base_color_texture);
        }
        a.update(bytemuck::cast_slice(&scene.uv_base));
        if scene.materials.iter().any(|m| {
            m.transmission
                .as_ref()
                .is_some_and(|t| t.texture.is_some() && t.uv == UvSet::Emissive)
        }) {
            a.update(bytemuck::cast_slice(&scene.uv_emissive));
        }
        a.update(bytemuck::cast_slice(&scene.colors));
        SceneKey {
            triangles: scene.triangle_count() as u64,
            materials: scene.materials.len() as u64,
            geometry: format!("{:016x}", g.value()),
            albedo: format!("{:016x}", a.value()),
        }
    }

    /// What differs from `other` (the scene being loaded), in words.
    fn differences(&self, other: &SceneKey) -> Vec<String> {
        let mut d = Vec::new();
        if self.triangles != other.triangles {
            d.push(format!(
                "the geometry: {} triangles in the file, {} in the scene",
                self.triangles, other.triangles
            ));
        } else if self.geometry != other.geometry {
            d.push(format!(
                "the geometry: the same {} triangles, but positions, normals or material assignments differ",
                self.triangles
            ));
        }
        if self.materials != other.materials {
            d.push(format!(
                "the materials: {} in the file, {} in the scene",
                self.materials, other.materials
            ));
        } else if self.albedo != other.albedo {
            d.push(
                "the albedo (base colours, base-colour textures, vertex colours or double-sidedness)"
                    .into(),
            );
        }
        d
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Section {
    name: String,
    bytes: u64,
}

/// The file's JSON header.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Header {
    writer: String,
    key: TransferKey,
    scene: SceneKey,
    elements: u32,
    /// Gather: rays per element and entries kept per ray; 0 for pairwise.
    rays_per_receiver: u32,
    capacity: u32,
    nonzeros: u64,
    overflows: u64,
    sections: Vec<Section>,
}

/// A transfer read from a file and checked: whole, uncorrupted, consistent with itself.
/// [`LoadedTransfer::check_scene`] then checks it against the scene it is loaded for.
pub struct LoadedTransfer {
    pub path: PathBuf,
    pub key: TransferKey,
    scene: SceneKey,
    pub sites: Vec<Site>,
    pub radii: Vec<[f32; 2]>,
    /// (weights, row scale), where the solve made element integrals.
    pub integrals: Option<(Vec<f32>, Vec<f32>)>,
    pub matrix: SavedMatrix,
}

/// R as the file holds it.
pub enum SavedMatrix {
    /// n x n, row-major (the pairwise estimator's G).
    Dense(Vec<f32>),
    /// Per gather ray slot (i * M + r): its entry count (up to `capacity` kept; for the
    /// statistics), per row its length, and the (element, phi bits) pairs of all rows in
    /// order.
    Sparse {
        rays_per_receiver: u32,
        capacity: u32,
        counts: Vec<u32>,
        row_lengths: Vec<u32>,
        entries: Vec<[u32; 2]>,
        nonzeros: u64,
        overflows: u64,
    },
}

fn file_err(path: &Path, message: impl Into<String>) -> Error {
    Error::TransferFile {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Write `solved`'s elements and R to `path` (atomically: a temporary file renamed into
/// place), for `scene` solved with `key`. Returns the file's size in bytes.
pub fn save(
    gpu: &Gpu,
    path: &Path,
    solved: &SolvedScene,
    scene: &Scene,
    key: &TransferKey,
) -> Result<u64> {
    let n = solved.sites.count;
    let nn = n as u64;
    let mut sections = vec![
        Section {
            name: "sites".into(),
            bytes: nn * 80,
        },
        Section {
            name: "radii".into(),
            bytes: nn * 8,
        },
    ];
    if solved.integrals.is_some() {
        for name in ["weights", "row_scale"] {
            sections.push(Section {
                name: name.into(),
                bytes: nn * 4,
            });
        }
    }
    let (mut rays_per_receiver, mut capacity, mut nonzeros, mut overflows) = (0, 0, nn * nn, 0);
    match &solved.transfer {
        StoredTransfer::Dense(_) => sections.push(Section {
            name: "dense".into(),
            bytes: nn * nn * 4,
        }),
        StoredTransfer::Sparse(s) => {
            rays_per_receiver = s.rays_per_receiver;
            capacity = s.chunks.first().map_or(1, |c| c.capacity);
            nonzeros = s.nonzeros;
            overflows = s.overflows;
            sections.push(Section {
                name: "counts".into(),
                bytes: nn * s.rays_per_receiver as u64 * 4,
            });
            sections.push(Section {
                name: "row_lengths".into(),
                bytes: nn * 4,
            });
            sections.push(Section {
                name: "entries".into(),
                bytes: s.nonzeros * 8,
            });
        }
    }
    let header = Header {
        writer: format!("gpurad {}", env!("CARGO_PKG_VERSION")),
        key: key.clone(),
        scene: SceneKey::of(scene),
        elements: n,
        rays_per_receiver,
        capacity,
        nonzeros,
        overflows,
        sections,
    };
    let json = serde_json::to_vec(&header).map_err(|e| file_err(path, e.to_string()))?;
    let mut total = 0u64;
    crate::output::write_atomic_with(path, &mut |w| {
        let mut out = Hashing {
            inner: w,
            hash: Fnv64::default(),
            bytes: 0,
        };
        let io = |e: Error| std::io::Error::other(e.to_string());
        out.write_all(&MAGIC)?;
        out.write_all(&VERSION.to_le_bytes())?;
        out.write_all(&(json.len() as u32).to_le_bytes())?;
        out.write_all(&json)?;
        out.write_all(
            &gpu.read_bytes(&solved.sites.buffer, 0, nn * 80)
                .map_err(io)?,
        )?;
        out.write_all(
            &gpu.read_bytes(&solved.radii.buffer, 0, nn * 8)
                .map_err(io)?,
        )?;
        if let Some(i) = &solved.integrals {
            out.write_all(&gpu.read_bytes(&i.weights, 0, nn * 4).map_err(io)?)?;
            out.write_all(&gpu.read_bytes(&i.row_scale, 0, nn * 4).map_err(io)?)?;
        }
        match &solved.transfer {
            StoredTransfer::Dense(d) => {
                for b in &d.bands {
                    let rows = b.download_rows(gpu, n).map_err(io)?;
                    out.write_all(bytemuck::cast_slice(&rows))?;
                }
            }
            StoredTransfer::Sparse(s) => {
                let m = s.rays_per_receiver as usize;
                for c in &s.chunks {
                    let counts: Vec<u32> = gpu.read(&c.counts, c.rows as usize * m).map_err(io)?;
                    out.write_all(bytemuck::cast_slice(&counts))?;
                }
                let spans: Vec<Vec<[u32; 2]>> = s
                    .chunks
                    .iter()
                    .map(|c| gpu.read(&c.spans, c.rows as usize))
                    .collect::<Result<_>>()
                    .map_err(io)?;
                for chunk in &spans {
                    let lengths: Vec<u32> = chunk.iter().map(|s| s[1]).collect();
                    out.write_all(bytemuck::cast_slice(&lengths))?;
                }
                // Row after row, each row's entries (its span).
                for (c, spans) in s.chunks.iter().zip(spans) {
                    let entries: Vec<[u32; 2]> =
                        gpu.read(&c.entries, c.nonzeros as usize).map_err(io)?;
                    for [start, len] in spans {
                        let row = &entries[start as usize..][..len as usize];
                        out.write_all(bytemuck::cast_slice(row))?;
                    }
                }
            }
        }
        let hash = out.hash.value();
        out.inner.write_all(&hash.to_le_bytes())?;
        total = out.bytes + 8;
        Ok(())
    })?;
    Ok(total)
}

/// A writer or reader that hashes what passes through it.
struct Hashing<T> {
    inner: T,
    hash: Fnv64,
    bytes: u64,
}

impl<W: Write> Write for Hashing<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let k = self.inner.write(buf)?;
        self.hash.update(&buf[..k]);
        self.bytes += k as u64;
        Ok(k)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl<R: Read> Read for Hashing<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let k = self.inner.read(buf)?;
        self.hash.update(&buf[..k]);
        self.bytes += k as u64;
        Ok(k)
    }
}

/// Read and check `path`: the magic, version, header, every section's length against the
/// counts, the checksum, and every index and value a GPU stage will trust (site triangles
/// below `num_tris` is checked by [`LoadedTransfer::check_scene`]; element indices below n
/// here). A truncated or corrupted file is refused with what is wrong.
pub fn read(path: &Path) -> Result<LoadedTransfer> {
    let e = |m: String| file_err(path, m);
    let meta = std::fs::metadata(path).map_err(|x| e(format!("cannot read: {x}")))?;
    if !meta.is_file() {
        return Err(e("not a regular file".into()));
    }
    let file_len = meta.len();
    let f = std::fs::File::open(path).map_err(|x| e(format!("cannot read: {x}")))?;
    let mut r = Hashing {
        inner: std::io::BufReader::new(f),
        hash: Fnv64::default(),
        bytes: 0,
    };
    let trunc =
        |what: &str| format!("truncated: the file ends inside its {what} ({file_len} bytes)");
    let mut fixed = [0u8; 16];
    r.read_exact(&mut fixed)
        .map_err(|_| e(trunc("first 16 bytes")))?;
    if fixed[..8] != MAGIC {
        return Err(e("not a gpurad transfer file (no GPURADTR magic)".into()));
    }
    let version = u32::from_le_bytes(fixed[8..12].try_into().expect("4 bytes"));
    if version != VERSION {
        return Err(e(format!(
            "transfer format version {version}; this gpurad reads version {VERSION}: solve again with --save-transfer"
        )));
    }
    let hlen = u32::from_le_bytes(fixed[12..16].try_into().expect("4 bytes"));
    if hlen == 0 || hlen > MAX_HEADER {
        return Err(e(format!(
            "corrupted: a header of {hlen} bytes (at most {MAX_HEADER})"
        )));
    }
    let mut json = vec![0u8; hlen as usize];
    r.read_exact(&mut json).map_err(|_| e(trunc("header")))?;
    let h: Header = serde_json::from_slice(&json)
        .map_err(|x| e(format!("corrupted: the header is not valid: {x}")))?;
    let n = h.elements as u64;
    if n < 2 {
        return Err(e(format!("corrupted: {n} elements")));
    }
    let dense = h.key.transfer == TransferKind::Pairwise;
    let m = h.rays_per_receiver as u64;
    if !dense && (m == 0 || h.capacity == 0) {
        return Err(e(
            "corrupted: a gather transfer with no rays or entries".into()
        ));
    }
    // The sections a file of this header must hold, in order, with their lengths.
    let mut expected: Vec<(&str, u64)> = vec![("sites", n * 80), ("radii", n * 8)];
    let has_integrals = h.sections.iter().any(|s| s.name == "weights");
    if has_integrals {
        expected.push(("weights", n * 4));
        expected.push(("row_scale", n * 4));
    }
    if dense {
        expected.push(("dense", n * n * 4));
    } else {
        expected.push(("counts", n * m * 4));
        expected.push(("row_lengths", n * 4));
        expected.push(("entries", h.nonzeros.saturating_mul(8)));
    }
    let listed: Vec<(&str, u64)> = h
        .sections
        .iter()
        .map(|s| (s.name.as_str(), s.bytes))
        .collect();
    if listed != expected {
        return Err(e(format!(
            "corrupted: sections {listed:?} do not match {n} elements (expected {expected:?})"
        )));
    }
    let body: u64 = expected.iter().map(|s| s.1).sum();
    let want = 16 + hlen as u64 + body + 8;
    if file_len < want {
        return Err(e(format!(
            "truncated: {file_len} bytes, the header declares {want}"
        )));
    }
    if file_len > want {
        return Err(e(format!(
            "corrupted: {file_len} bytes, the header declares {want}"
        )));
    }
    fn section<T: bytemuck::Pod, R: Read>(r: &mut R, count: u64) -> std::io::Result<Vec<T>> {
        let mut v = vec![T::zeroed(); count as usize];
        r.read_exact(bytemuck::cast_slice_mut(&mut v))?;
        Ok(v)
    }
    let io = |x: std::io::Error| e(format!("cannot read: {x}"));
    let sites: Vec<Site> = section(&mut r, n).map_err(io)?;
    let radii: Vec<[f32; 2]> = section(&mut r, n).map_err(io)?;
    let integrals = if has_integrals {
        Some((
            section(&mut r, n).map_err(io)?,
            section(&mut r, n).map_err(io)?,
        ))
    } else {
        None
    };
    let matrix = if dense {
        SavedMatrix::Dense(section(&mut r, n * n).map_err(io)?)
    } else {
        let counts: Vec<u32> = section(&mut r, n * m).map_err(io)?;
        let row_lengths: Vec<u32> = section(&mut r, n).map_err(io)?;
        let entries: Vec<[u32; 2]> = section(&mut r, h.nonzeros).map_err(io)?;
        SavedMatrix::Sparse {
            rays_per_receiver: h.rays_per_receiver,
            capacity: h.capacity,
            counts,
            row_lengths,
            entries,
            nonzeros: h.nonzeros,
            overflows: h.overflows,
        }
    };
    let computed = r.hash.value();
    let mut tail = [0u8; 8];
    r.inner
        .read_exact(&mut tail)
        .map_err(|_| e(trunc("checksum")))?;
    if u64::from_le_bytes(tail) != computed {
        return Err(e(
            "corrupted: the checksum does not match the contents".into()
        ));
    }
    // Values the GPU stages index with or divide by.
    let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
    for (i, s) in sites.iter().enumerate() {
        if !finite(&s.position) || !finite(&s.normal) || !finite(&s.albedo) || s.face > 1 {
            return Err(e(format!("corrupted: site {i} is not a surface point")));
        }
    }
    if radii.iter().any(|r| !(r[0] > 0.0 && r[1] > 0.0)) {
        return Err(e("corrupted: a radius is not positive".into()));
    }
    if let SavedMatrix::Sparse {
        counts,
        row_lengths,
        entries,
        capacity,
        nonzeros,
        ..
    } = &matrix
    {
        let stored: u64 = row_lengths.iter().map(|&l| l as u64).sum();
        if stored != *nonzeros {
            return Err(e(format!(
                "corrupted: the rows hold {stored} entries, the header {nonzeros}"
            )));
        }
        // A merged row holds at most the entries its rays' lists kept; phi_S's dense rows
        // (src/solve/transfer.rs `dense_main`) hold n, whatever its rays found.
        let dense_rows = h.key.basis == super::bases::Basis::Shepard
            && h.key.lists == super::transfer::GatherLists::Full;
        let longer = row_lengths
            .iter()
            .zip(counts.chunks(m as usize))
            .position(|(&l, c)| {
                let kept: u64 = c.iter().map(|&k| k.min(*capacity) as u64).sum();
                l as u64 > if dense_rows { kept.max(n) } else { kept }
            });
        if let Some(i) = longer {
            return Err(e(format!(
                "corrupted: row {i} holds more entries than its rays' lists"
            )));
        }
        if entries.iter().any(|p| p[0] as u64 >= n) {
            return Err(e("corrupted: an entry names an element out of range".into()));
        }
    }
    Ok(LoadedTransfer {
        path: path.to_path_buf(),
        key: h.key,
        scene: h.scene,
        sites,
        radii,
        integrals,
        matrix,
    })
}

impl LoadedTransfer {
    /// Refuse `scene` unless it has the geometry and albedo the transfer was made for
    /// (its lights and emission may differ).
    pub fn check_scene(&self, scene: &Scene) -> Result<()> {
        let d = self.scene.differences(&SceneKey::of(scene));
        if !d.is_empty() {
            return Err(file_err(
                &self.path,
                format!(
                    "made for another scene than {}: {} differ{}",
                    scene.source.display(),
                    d.join("; "),
                    if d.len() == 1 { "s" } else { "" }
                ),
            ));
        }
        let tris = scene.triangle_count() as u64;
        if let Some(i) = self.sites.iter().position(|s| s.tri as u64 >= tris) {
            return Err(file_err(
                &self.path,
                format!(
                    "corrupted: site {i} lies on triangle {} of {tris}",
                    self.sites[i].tri
                ),
            ));
        }
        Ok(())
    }

    /// Refuse options other than those the transfer was made with.
    pub fn check_key(&self, asked: &TransferKey) -> Result<()> {
        let d = self.key.differences(asked);
        if d.is_empty() {
            return Ok(());
        }
        Err(file_err(
            &self.path,
            format!(
                "made with other options ({}); leave them out to use the file's, or solve again",
                d.join("; ")
            ),
        ))
    }
}
