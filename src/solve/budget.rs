//! The memory preflight: what a run's stages hold on the device at their peak, estimated
//! from the options before anything big is allocated, against what the adapter can hold
//! (src/gpu/memory.rs; `GPURAD_DEVICE_MEMORY_MIB` states a smaller figure). A run that cannot fit stops before it starts:
//! `the solve needs X MiB at its peak (transfer), the adapter allows Y MiB (...): the
//! dense transfer of 60000 elements: 13.4 GiB; use --transfer gather or fewer --centroids`.
//! Where the adapter's memory cannot be known, one log line says so and allocation errors
//! are the check (src/gpu/buffers.rs).
//!
//! The estimate is a list of stages in run order; each holds buffers it keeps for the rest
//! of the run (`kept`) and buffers it frees when it ends (`transient`). The peak is
//!
//!   peak = max over stages s of ( sum of kept(s') for s' up to s  +  transient(s) ).
//!
//! The sizes, with t triangles, n elements, P pixels (width x height), m gather rays, c =
//! `Basis::capacity`, b the storage-binding limit, and tree(x) = a BVH over x leaves =
//! 96 (x - 1) nodes (64 B and a 32-byte quantized copy) + 48 x leaves, build(x) = 92 x (sort keys and values 16 x, PLOC
//! clusters, nearest and flags 76 x; the LBVH's arrays, 68 x, are fewer), grid(n) = the
//! support grid, 272 + 8 (cells(n) + 1) + items(n), items(n) = min(4 x 32 n, b) (an
//! allowance of 32 items an element, 21.6 measured; src/solve/support_grid.rs `grid_bytes`),
//! cells(n) = min(4 n + 4096, 2^23) buckets (and the wide list):
//!
//! | stage | kept | transient |
//! |---|---|---|
//! | scene | positions and normals 72 t, material ids 4 t, corner attributes 96 t, materials 112 each, textures 16 each + their texels | |
//! | scene BVH | tree(t) | build(t) |
//! | centroids (`--centroids n`) | sites 80 n | area cdf 4 t |
//! | centroids (`--min-separation`, k = 12 area / (pi d^2 / 4) candidates) | sites 80 n | cdf 4 t; candidates 80 k, points 36 k, tree(k) + build(k), states and flags 16 k, compacted 80 k |
//! | radii | radii 8 n, site tree tree(n) | points 36 n, build(n) |
//! | occlusion bound (phi_L, `--radius-occlusion` K > 0) | the radii before the bound 8 n (until the gap fill ends) | a chunk of r = min(2^20 / 16, rows per binding) rays, 16 each, with their hits and surfaces r 16 64 |
//! | support grid (not phi_S) | grid(n) | boxes 24 n, the grid's build 4 (cells(n) + 1) + 2 items(n) |
//! | gap fill (phi_L, `--gap-probes` g > 0) | | a batch of b = min(g n or 2 t, 2^18) probes and their flags 84 b, grown radii and flags 12 n, cdf 4 t; the support grid made again beside the old: grid(n), boxes 24 n, the grid's build |
//! | element integrals (pairwise with integral weights, or phi_G) | weights and row scale 8 n | sums 16 n, cdf 4 t, and q = 32 n points in batches that may all be alive before the stage's wait: (84 + 8 c) q |
//! | transfer, pairwise | G: 4 n^2 | phi_L with integral weights: the near field's cdf 4 t and q = 8 n points, (84 + 8 c) q |
//! | transfer, gather | at most: packed entries and counts n m (8 k + 4), row spans 8 n, k = c entries per ray kept (a bound: the entries are at most the lists' actual lengths, about 8 of c = 50 for phi_L, m = 10, and fewer once a row's repeats are merged; each chunk's repacked rows are made after the padded lists are freed), or k = 1 with `--gather-lists sampled`; phi_S's dense rows (full lists): n (8 n + 4 m + 8) | a chunk of r = rows per binding: r m (144 + 4 readback) and its padded lists r m 8 c; phi_S: a batch of b receivers whose slots fit one binding, b m (148 + 8 n) |
//! | light | epsilon, row scale, lambda 36 n; emitter cdf 4 t and the emitters' once-scattered light 16 n (emissive scenes) | emission 48 n, lambda b 16 n, applied and zero vectors 32 n, the first placeholders 36 n; emissive scenes: H, the reflected light's source, start and sum 64 n, a chunk of r = min(2^20 / m, rows per binding) emission rays r m 64 |
//! | render | kept primary hits 64 P spp (`gpurad animate`) | camera rays and hits 48 max(P, the emitter tiles' span capacity), surfaces 16 P; image 16 P and its readback 16 P; past 1 spp the basis at the pixel centres 96 P (and their rays, hits and surfaces 64 P with kept hits); pixel mode: pixel sites 80 P, the emitters' screen tiles (at most 0.3 MiB) and the elements' values 16 n, and per sample (none waited for before the next) their emission 48 P and next-event irradiance 16 P |
//!
//! The sizes come from the stages' own buffer sizes (`tests/budget.rs` compares them with
//! the allocations wgpu's allocator reports for a small run). `n` with `--min-separation` is
//! estimated before the sampling as k / 12 x 0.55 (random sequential adsorption covers
//! about 55 % of the plane with disks of radius d/2) and the check runs again with the real
//! count after it. Host copies (readbacks, saved transfers) are not counted.

use super::bases::Basis;
use super::integrals::PairwiseWeights;
use super::pipeline::{Sampling, SolveOptions, TransferKind};
use super::render::DirectMode;
use super::support_grid::grid_bytes;
use crate::gpu::Gpu;
use crate::gpu::memory::{DeviceMemory, device_memory};
use crate::scene::Scene;
use crate::{Error, Result};

const MIB: f64 = 1024.0 * 1024.0;
const GIB: f64 = 1024.0 * MIB;

/// One buffer (or set of buffers) a stage holds.
#[derive(Debug, Clone)]
pub struct Need {
    /// What it is, for messages: "the dense transfer of 60000 elements".
    pub what: String,
    pub bytes: u64,
    /// What to change when this part dominates ("; use --transfer gather").
    pub hint: &'static str,
}

/// One stage of the run: what it keeps for the rest of the run, and what it frees when it
/// ends.
#[derive(Debug, Clone)]
pub struct Stage {
    pub name: &'static str,
    pub kept: Vec<Need>,
    pub transient: Vec<Need>,
}

/// The device memory of a whole run, stage by stage (the module's formula).
#[derive(Debug, Clone)]
pub struct Estimate {
    pub stages: Vec<Stage>,
    /// Elements assumed (exact for `--centroids`, an estimate for `--min-separation`).
    pub elements: u64,
    pub elements_estimated: bool,
}

/// The inputs of the estimate: the scene's sizes and the run's options.
#[derive(Debug, Clone)]
pub struct Work {
    pub triangles: u64,
    pub materials: u64,
    pub textures: u64,
    pub texel_bytes: u64,
    /// The environment map on the GPU: its texels (16 bytes each, within one binding) and
    /// their cumulative weights (4 bytes each).
    pub environment_bytes: u64,
    /// The sampled surface area (double-sided faces twice), for `--min-separation`.
    pub area: f64,
    pub sampling: Sampling,
    pub transfer: TransferKind,
    pub rays: u32,
    pub gather_lists: super::transfer::GatherLists,
    pub neighbors: u32,
    pub basis: Basis,
    /// The gap fill's probes per element (0: no fill).
    pub gap_probes: u32,
    /// phi_L's occlusion bound K (0: none).
    pub radius_occlusion: f32,
    pub weights: PairwiseWeights,
    pub pixels: u64,
    /// The camera rays and hits a render holds: every pixel's, or every index of the
    /// emitters' tile span where that is more (`emitter_tiles::span_capacity`).
    pub camera_rays: u64,
    pub spp: u32,
    pub direct: DirectMode,
    pub nee: u32,
    pub emissive: bool,
    /// Primary hits kept for every frame (`gpurad animate`).
    pub keep_primary: bool,
    /// The device's storage-binding limit (batch and chunk sizes depend on it).
    pub max_binding: u64,
}

/// Candidates thrown per separation disk (src/solve/poisson.rs `CANDIDATES_PER_DISK`).
const CANDIDATES_PER_DISK: f64 = 12.0;
/// Points per element of the element integrals (src/solve/integrals.rs).
use super::integrals::SAMPLES_PER_ELEMENT;

impl Work {
    /// The work of solving `scene` with `o` on `gpu` (the render's size included).
    pub fn of(gpu: &Gpu, scene: &Scene, o: &SolveOptions) -> Work {
        let area: f64 = (0..scene.triangle_count())
            .map(|t| {
                let p = &scene.positions[3 * t..3 * t + 3];
                let a = 0.5 * (p[1] - p[0]).cross(p[2] - p[0]).length() as f64;
                let two = scene
                    .materials
                    .get(scene.material_ids[t] as usize)
                    .is_some_and(|m| m.double_sided);
                if two { 2.0 * a } else { a }
            })
            .sum();
        Work {
            triangles: scene.triangle_count() as u64,
            materials: scene.materials.len().max(1) as u64,
            textures: scene.textures.len() as u64,
            texel_bytes: scene.textures.iter().map(|t| t.rgba8.len() as u64).sum(),
            environment_bytes: scene
                .environment
                .as_ref()
                .and_then(|e| e.map.as_ref())
                .map_or(0, |m| {
                    let texels =
                        (m.width as u64 * m.height as u64).min(gpu.max_binding_bytes() / 16);
                    20 * texels
                }),
            area,
            sampling: o.sampling,
            transfer: o.transfer.unwrap_or(TransferKind::DEFAULT),
            rays: o.rays,
            gather_lists: o.gather_lists,
            neighbors: o.neighbors,
            basis: o.basis,
            gap_probes: o.gap_probes,
            radius_occlusion: o.radius_occlusion,
            weights: o.weights,
            pixels: o.width as u64 * o.height as u64,
            camera_rays: (o.width as u64 * o.height as u64)
                .max(super::emitter_tiles::span_capacity(o.width, o.height)),
            spp: o.spp.max(1),
            direct: o.direct,
            nee: o.nee,
            emissive: scene
                .materials
                .iter()
                .any(|m| m.emissive != glam::Vec3::ZERO),
            keep_primary: false,
            max_binding: gpu.max_binding_bytes(),
        }
    }
}

/// Candidates `--min-separation d` throws over `area` (as src/solve/poisson.rs sizes them).
fn candidates(area: f64, d: f32) -> u64 {
    let disk = std::f64::consts::PI * (d as f64 * 0.5).powi(2);
    (CANDIDATES_PER_DISK * area / disk).ceil().max(2.0) as u64
}

/// The elements `--min-separation d` is expected to keep (the module's notes).
fn min_separation_elements(area: f64, d: f32) -> u64 {
    if !(d.is_finite() && d > 0.0) {
        return 0;
    }
    ((candidates(area, d) as f64 / CANDIDATES_PER_DISK * 0.55).ceil() as u64).max(1)
}

fn need(what: impl Into<String>, bytes: u64, hint: &'static str) -> Need {
    Need {
        what: what.into(),
        bytes,
        hint,
    }
}

/// The support grid's build (freed after it): the cells' cursors and, per item, its
/// unsorted copy and its cell.
fn grid_build_bytes(n: u64, max_binding: u64) -> u64 {
    let items = (4 * super::support_grid::ITEMS_PER_ELEMENT * n).min(max_binding);
    4 * (super::support_grid::max_cells(n.min(u32::MAX as u64) as u32) as u64 + 1) + 2 * items
}

/// A BVH over `x` leaves: nodes (64 B, and their quantized copy, 32 B) and leaves (48 B),
/// each at least one.
fn tree_bytes(x: u64) -> u64 {
    96 * x.saturating_sub(1).max(1) + 48 * x.max(1)
}

/// The builder's temporaries over `x` leaves (src/bvh/build.rs, src/bvh/ploc.rs).
fn build_bytes(x: u64) -> u64 {
    92 * x
}

const FEWER: &str = "; use fewer --centroids";
const SCENE: &str = "; the scene is too large for this adapter";
const PIXELS: &str = "; use a smaller --width and --height";

/// The estimate for `w` (the module's table).
pub fn estimate(w: &Work) -> Estimate {
    let (n, estimated) = match w.sampling {
        Sampling::Count(n) => (n as u64, false),
        Sampling::MinSeparation(d) => (min_separation_elements(w.area, d), true),
    };
    estimate_for(w, n, estimated)
}

/// The estimate for `w` with `n` elements.
pub fn estimate_for(w: &Work, n: u64, elements_estimated: bool) -> Estimate {
    let t = w.triangles;
    let mut stages = Vec::new();
    stages.push(Stage {
        name: "scene",
        kept: vec![
            need(format!("the scene's {t} triangles"), 176 * t, SCENE),
            need(
                "materials and textures",
                std::mem::size_of::<crate::gpu_scene::GpuMaterial>() as u64 * w.materials
                    + 16 * w.textures
                    + w.texel_bytes,
                SCENE,
            ),
            need("the environment map", w.environment_bytes, SCENE),
        ],
        transient: vec![],
    });
    stages.push(Stage {
        name: "scene BVH",
        kept: vec![need("the scene BVH", tree_bytes(t), SCENE)],
        transient: vec![need("the scene BVH's build", build_bytes(t), SCENE)],
    });
    let mut centroid_tmp = vec![need("the area cdf", 4 * t, SCENE)];
    if let Sampling::MinSeparation(d) = w.sampling
        && d.is_finite()
        && d > 0.0
    {
        let k = candidates(w.area, d);
        centroid_tmp.push(need(
            format!("dart throwing's {k} candidates"),
            (80 + 36 + 16 + 80) * k + tree_bytes(k) + build_bytes(k),
            "; use a larger --min-separation",
        ));
    }
    stages.push(Stage {
        name: "centroids",
        kept: vec![need(format!("the {n} sites"), 80 * n, FEWER)],
        transient: centroid_tmp,
    });
    stages.push(Stage {
        name: "radii",
        kept: vec![need(
            "the radii and site tree",
            8 * n + tree_bytes(n),
            FEWER,
        )],
        transient: vec![need(
            "the site tree's build",
            36 * n + build_bytes(n),
            FEWER,
        )],
    });
    if w.radius_occlusion > 0.0 && w.basis == Basis::Lehtinen {
        // src/solve/occlusion.rs: one chunk of GatherTransfer::trace_sites's scratch.
        let m = super::occlusion::OCCLUSION_RAYS;
        let rows = super::transfer::emission_chunk_rows(w.max_binding, m, n as u32);
        stages.push(Stage {
            name: "occlusion bound",
            // The radii before the bound, the gap fill's caps (freed after the fill).
            kept: vec![need("the radii before the occlusion bound", 8 * n, FEWER)],
            transient: vec![need(
                "the occlusion bound's rays",
                rows as u64 * m as u64 * 64 + 4,
                FEWER,
            )],
        });
    }
    // phi_S is global and walks no grid (an empty one fills the bindings: bytes).
    if w.basis != Basis::Shepard {
        stages.push(Stage {
            name: "support grid",
            kept: vec![need(
                "the support grid",
                grid_bytes(n, w.max_binding),
                FEWER,
            )],
            transient: vec![need(
                "the support grid's build",
                24 * n + grid_build_bytes(n, w.max_binding),
                FEWER,
            )],
        });
    }
    if w.gap_probes > 0 && w.basis == Basis::Lehtinen {
        let probes = (w.gap_probes as u64 * n)
            .max(super::centroids::TRIANGLE_PROBES as u64 * t)
            .max(3 * super::centroids::EDGE_POINTS.0 as u64 * n)
            .min(super::coverage::BATCH as u64);
        stages.push(Stage {
            name: "gap fill",
            kept: Vec::new(),
            transient: vec![need(
                "the gap fill's probes, grown radii, large faces and new support grid",
                84 * probes
                    + 16 * n
                    + 4
                    + 4 * t
                    + grid_bytes(n, w.max_binding)
                    + 24 * n
                    + grid_build_bytes(n, w.max_binding),
                FEWER,
            )],
        });
    }
    let cap = w.basis.capacity(w.neighbors, n.min(u32::MAX as u64) as u32) as u64;
    let integrals = (w.transfer == TransferKind::Pairwise
        && w.weights == PairwiseWeights::Integral)
        || w.basis == Basis::Gaussian;
    if integrals {
        // The batches are submitted without a wait between them, so each one's buffers
        // may live until the stage ends: all of them count.
        let q = SAMPLES_PER_ELEMENT as u64 * n;
        stages.push(Stage {
            name: "element integrals",
            kept: vec![need("the element integrals", 8 * n, FEWER)],
            transient: vec![need(
                format!("the element integrals' {q} points"),
                16 * n + 4 * t + (84 + 8 * cap) * q,
                FEWER,
            )],
        });
    } else if w.transfer == TransferKind::Pairwise {
        stages.push(Stage {
            name: "element integrals",
            kept: vec![need("the radius weights", 4 * n, FEWER)],
            transient: vec![],
        });
    }
    match w.transfer {
        TransferKind::Pairwise => {
            // phi_L with integral weights: the near field's quadrature points and their
            // basis values (src/solve/transfer.rs `NearField`), alive through the stage.
            let near = if w.basis == Basis::Lehtinen && w.weights == PairwiseWeights::Integral {
                let q = super::transfer::NEAR_SAMPLES_PER_ELEMENT as u64 * n;
                vec![need(
                    format!("the near field's {q} points"),
                    4 * t + (84 + 8 * cap) * q,
                    FEWER,
                )]
            } else {
                vec![]
            };
            stages.push(Stage {
                name: "transfer",
                kept: vec![need(
                    format!("the dense transfer of {n} elements"),
                    4 * n * n,
                    "; use --transfer gather or fewer --centroids",
                )],
                transient: near,
            })
        }
        TransferKind::Gather
            if w.basis == Basis::Shepard
                && w.gather_lists == super::transfer::GatherLists::Full =>
        {
            // phi_S's dense rows (src/solve/transfer.rs `dense_chunk`): n entries a row and
            // the rays' counts kept; a batch of rays' slots, M x n each, while it runs.
            let m = w.rays.max(1) as u64;
            let batch = super::transfer::dense_rows(w.max_binding, u64::MAX, n as u32, m as u32)
                .map_or(1, |(_, b)| b as u64);
            stages.push(Stage {
                name: "transfer",
                kept: vec![need(
                    format!("the gather transfer of {n} elements (phi_S: dense rows)"),
                    n * (8 * n + 4 * m + 8),
                    "; use fewer --centroids",
                )],
                transient: vec![need(
                    "a batch of gather rays",
                    batch.min(n) * m * (148 + 8 * n),
                    "; use fewer --rays",
                )],
            });
        }
        TransferKind::Gather => {
            let m = w.rays.max(1) as u64;
            let kept = w.gather_lists.kept_per_ray(cap as u32) as u64;
            let rows = super::transfer::gather_chunk_rows(
                w.max_binding,
                u64::MAX,
                n as u32,
                m as u32,
                cap as u32,
            )
            .map_or(64, u64::from);
            stages.push(Stage {
                name: "transfer",
                // The packed rows are at most as long as the basis lists at the hits (less
                // once merged); before the run their length is bounded by every list being
                // full.
                kept: vec![need(
                    format!("the gather transfer of {n} elements x {m} rays x {kept} entries"),
                    n * m * (8 * kept + 4) + 8 * n,
                    "; use fewer --rays or --centroids",
                )],
                transient: vec![need(
                    "a chunk of gather rays",
                    rows.min(n) * m * (148 + 8 * cap),
                    "; use fewer --rays",
                )],
            });
        }
    }
    stages.push(Stage {
        name: "light",
        kept: {
            let mut k = vec![need("the solution vectors", 36 * n, FEWER)];
            if w.emissive {
                k.push(need("the emitters' light", 4 * t + 16 * n, FEWER));
            }
            k
        },
        transient: {
            let mut t = vec![need("the iteration's vectors", 132 * n, FEWER)];
            if w.emissive {
                // The emission the cosine rays find (src/solve/transfer.rs
                // `GatherTransfer::emission`): H and the reflected light's source, start and
                // sum, and one chunk of at most 2^20 rays with their hits and surfaces.
                let m = w.rays.max(1);
                let rows = super::transfer::emission_chunk_rows(w.max_binding, m, n as u32);
                t.push(need(
                    "the emitted light's rays and vectors",
                    64 * n + rows as u64 * m as u64 * 64,
                    FEWER,
                ));
            }
            t
        },
    });
    let p = w.pixels;
    let pixel = w.direct == DirectMode::Pixel;
    // Camera rays and hits 48 bytes each, surfaces, image and its readback 48 a pixel.
    let render_bytes = 48 * w.camera_rays.max(p) + 48 * p;
    let mut render_tmp = vec![need(
        format!("the render's {p} pixels"),
        render_bytes,
        PIXELS,
    )];
    if pixel {
        // Each sample's light at the pixel sites is made anew, with no wait between the
        // samples: up to spp sets alive.
        let per_sample = 48 + if w.nee > 0 { 16 } else { 0 };
        render_tmp.push(need(
            "the pixel sites and their light",
            (80 + per_sample * w.spp as u64) * p + super::emitter_tiles::MAX_BYTES,
            PIXELS,
        ));
        render_tmp.push(need("the elements' values for the render", 16 * n, FEWER));
    }
    if w.spp > 1 {
        // The basis at the pixel centres' hits (src/solve/render.rs, `--basis-reuse`), with
        // the centre rays' own buffers where the samples' hits are kept.
        let centre_rays = if w.keep_primary { 64 } else { 0 };
        render_tmp.push(need(
            "the basis at the pixel centres",
            (96 + centre_rays) * p,
            PIXELS,
        ));
    }
    let kept = if w.keep_primary {
        vec![need(
            format!("the kept primary hits of {p} pixels x {} samples", w.spp),
            64 * p * w.spp as u64,
            "; use fewer --spp or pixels",
        )]
    } else {
        vec![]
    };
    stages.push(Stage {
        name: "render",
        kept,
        transient: render_tmp,
    });
    Estimate {
        stages,
        elements: n,
        elements_estimated,
    }
}

impl Estimate {
    /// The peak bytes and the stage (index into `stages`) where it is reached.
    pub fn peak(&self) -> (u64, usize) {
        let mut held = 0u64;
        let mut best = (0u64, 0usize);
        for (i, s) in self.stages.iter().enumerate() {
            held += s.kept.iter().map(|x| x.bytes).sum::<u64>();
            let at = held + s.transient.iter().map(|x| x.bytes).sum::<u64>();
            if at > best.0 {
                best = (at, i);
            }
        }
        best
    }

    /// What every stage keeps, summed: the run's memory after its last stage.
    pub fn kept_total(&self) -> u64 {
        self.stages
            .iter()
            .flat_map(|s| &s.kept)
            .map(|x| x.bytes)
            .sum()
    }

    /// The largest part alive at the peak.
    pub fn dominant(&self) -> &Need {
        let (_, at) = self.peak();
        self.stages[..=at]
            .iter()
            .flat_map(|s| &s.kept)
            .chain(&self.stages[at].transient)
            .max_by_key(|x| x.bytes)
            .expect("every estimate has a scene stage")
    }

    /// The refusal when the peak exceeds `limit` bytes.
    pub fn refusal(&self, limit: u64, source: &str) -> Option<String> {
        let (peak, at) = self.peak();
        if peak <= limit {
            return None;
        }
        let d = self.dominant();
        Some(format!(
            "the run needs {:.1} MiB at its peak ({}{}), the adapter allows {:.1} MiB ({source}): {}: {}{}",
            peak as f64 / MIB,
            self.stages[at].name,
            if self.elements_estimated {
                format!(", about {} elements expected", self.elements)
            } else {
                String::new()
            },
            limit as f64 / MIB,
            d.what,
            size(d.bytes),
            d.hint
        ))
    }
}

/// Bytes in the unit that reads best (MiB below a GiB).
pub fn size(bytes: u64) -> String {
    if bytes as f64 >= GIB {
        format!("{:.1} GiB", bytes as f64 / GIB)
    } else {
        format!("{:.1} MiB", bytes as f64 / MIB)
    }
}

/// Refuse `estimate` when it exceeds `memory`; log where the memory is unknown.
pub fn check(memory: &DeviceMemory, estimate: &Estimate) -> Result<()> {
    let (peak, at) = estimate.peak();
    match memory.bytes {
        Some(limit) => {
            log::debug!(
                "memory preflight: {} at the peak ({}), {} allowed ({})",
                size(peak),
                estimate.stages[at].name,
                size(limit),
                memory.source
            );
            match estimate.refusal(limit, &memory.source) {
                Some(m) => Err(Error::Limits(m)),
                None => Ok(()),
            }
        }
        None => {
            log::info!(
                "memory preflight: the run needs about {} at its peak ({}); {}, so only allocation errors will tell if it does not fit",
                size(peak),
                estimate.stages[at].name,
                memory.source
            );
            Ok(())
        }
    }
}

/// The preflight of a solve (and its render) of `scene` with `o`, before anything is
/// allocated: `Err(Error::Limits)` when it cannot fit the adapter.
pub fn preflight(gpu: &Gpu, scene: &Scene, o: &SolveOptions) -> Result<()> {
    if let Sampling::Count(n) = o.sampling {
        super::bases::loop_check(gpu, o.basis, n)?;
    }
    let work = Work::of(gpu, scene, o);
    check(&device_memory(gpu), &estimate(&work))
}

/// The same check once the elements are placed (`--min-separation`: their count is known).
pub fn preflight_elements(gpu: &Gpu, scene: &Scene, o: &SolveOptions, n: u32) -> Result<()> {
    if matches!(o.sampling, Sampling::Count(_)) {
        return Ok(());
    }
    super::bases::loop_check(gpu, o.basis, n)?;
    let mut work = Work::of(gpu, scene, o);
    work.transfer = o.transfer.unwrap_or(TransferKind::DEFAULT);
    check(&device_memory(gpu), &estimate_for(&work, n as u64, false))
}

/// The preflight of a solve from a saved transfer: the file's elements and estimator.
pub fn preflight_loaded(
    gpu: &Gpu,
    scene: &Scene,
    loaded: &super::transfer_file::LoadedTransfer,
    o: &SolveOptions,
) -> Result<()> {
    let mut work = Work::of(gpu, scene, o);
    let key = &loaded.key;
    work.transfer = key.transfer;
    work.basis = key.basis;
    work.neighbors = key.neighbors;
    work.weights = key.weights;
    work.rays = key.rays;
    work.gather_lists = key.lists;
    // The file's radii are used as they are: no occlusion bound, no gap fill.
    work.gap_probes = 0;
    work.radius_occlusion = 0.0;
    let n = loaded.sites.len() as u64;
    super::bases::loop_check(gpu, key.basis, n as u32)?;
    let mut est = estimate_for(&work, n, false);
    // Nothing is sampled or integrated: the integrals are uploaded, not computed.
    for s in &mut est.stages {
        if s.name == "element integrals" || s.name == "centroids" {
            s.transient.clear();
        }
    }
    check(&device_memory(gpu), &est)
}

/// Whether the primary hits of the view `o` (64 bytes per pixel sample) can be kept beside
/// what the device holds now and the render's own buffers (`Solver::primary`, `gpurad
/// animate`); true where the adapter's memory is unknown. What is held now is the
/// allocator's report, or nothing for system memory (`MemAvailable` is measured now).
pub fn room_for_primary(gpu: &Gpu, o: &SolveOptions) -> bool {
    let mem = device_memory(gpu);
    let Some(limit) = mem.bytes else {
        return true;
    };
    let held = if mem.measured_now {
        0
    } else {
        gpu.device
            .generate_allocator_report()
            .map_or(0, |r| r.total_reserved_bytes)
    };
    let p = o.width as u64 * o.height as u64;
    let kept = 64 * p * o.spp.max(1) as u64;
    let render = (96 + 80 + 48 + 16) * p;
    let fits = held + kept + render <= limit;
    if !fits {
        log::info!(
            "the primary hits of {p} pixels x {} samples ({}) do not fit beside {} held ({}): traced per frame",
            o.spp.max(1),
            size(kept),
            size(held),
            mem.source
        );
    }
    fits
}

#[cfg(test)]
mod tests {
    use super::*;

    fn work(n: u32, transfer: TransferKind) -> Work {
        Work {
            triangles: 32,
            materials: 4,
            textures: 0,
            texel_bytes: 0,
            environment_bytes: 0,
            area: 6.0,
            sampling: Sampling::Count(n),
            transfer,
            rays: 64,
            gather_lists: Default::default(),
            neighbors: 8,
            basis: Basis::Lehtinen,
            gap_probes: 16,
            radius_occlusion: 2.0,
            weights: PairwiseWeights::Integral,
            pixels: 64 * 48,
            camera_rays: 64 * 48,
            spp: 1,
            direct: DirectMode::Pixel,
            nee: 0,
            emissive: false,
            keep_primary: false,
            max_binding: 128 << 20,
        }
    }

    #[test]
    fn the_dense_transfer_dominates_large_pairwise_runs() {
        let e = estimate(&work(60000, TransferKind::Pairwise));
        let d = e.dominant();
        assert_eq!(d.bytes, 4 * 60000 * 60000);
        let m = e.refusal(8 << 30, "test").expect("refused");
        assert!(
            m.contains("the dense transfer of 60000 elements: 13.4 GiB; use --transfer gather"),
            "{m}"
        );
        assert!(m.contains("the adapter allows 8192.0 MiB"), "{m}");
        assert!(e.refusal(16 << 30, "test").is_none());
    }

    #[test]
    fn the_peak_adds_kept_parts_to_one_stage_s_temporaries() {
        let e = estimate(&work(1000, TransferKind::Gather));
        let (peak, at) = e.peak();
        let kept: u64 = e.stages[..=at]
            .iter()
            .flat_map(|s| &s.kept)
            .map(|x| x.bytes)
            .sum();
        let tmp: u64 = e.stages[at].transient.iter().map(|x| x.bytes).sum();
        assert_eq!(peak, kept + tmp);
        assert!(
            peak <= e.kept_total()
                + e.stages
                    .iter()
                    .map(|s| s.transient.iter().map(|x| x.bytes).sum::<u64>())
                    .max()
                    .unwrap()
        );
        // Gather: entries of capacity 40 per ray, 64 rays a row.
        let cap = Basis::Lehtinen.capacity(8, 1000) as u64;
        let g = e.stages.iter().find(|s| s.name == "transfer").unwrap();
        assert_eq!(g.kept[0].bytes, 1000 * 64 * (8 * cap + 4) + 8 * 1000);
    }

    #[test]
    fn min_separation_is_estimated_from_the_area() {
        let mut w = work(0, TransferKind::Gather);
        w.sampling = Sampling::MinSeparation(0.05);
        let e = estimate(&w);
        assert!(e.elements_estimated);
        // 12 candidates per disk of radius 0.025 over 6 m^2, 55 % of a disk each kept.
        let disks = 6.0 / (std::f64::consts::PI * 0.025f64.powi(2));
        assert!(
            (e.elements as f64 / (disks * 0.55) - 1.0).abs() < 0.01,
            "{}",
            e.elements
        );
    }
}
