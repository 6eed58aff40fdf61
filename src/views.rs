//! Debug views of a solved scene, for any scene and camera: the seed paper's figures 3 (the
//! centroids on the surface), 5 (the site distance from one site against the Euclidean
//! one) and 7 (the single-bounce radiance from one element). The render command writes
//! them (`gpurad SCENE --out FILE --view centroids|site-distance [K]|element K`, [`Views::write`]);
//! `gpurad validate` builds its debug images from the same pieces (src/validate/run.rs).
//!
//! What is evaluated per pixel or per centroid runs on the GPU: camera rays
//! (wgsl/ray_gen.wgsl), ray queries (src/trace.rs), the distances
//! (wgsl/site_distance.wgsl), the transfer applied to a unit vector (src/solve/jacobi.rs
//! `apply`) and the render (src/solve/render.rs). The host chooses the site, draws the
//! markers and maps values to colours.
//!
//! Files of the render command (`--out FILE`, S its path without the extension):
//! - `centroids` (PNG only): the render (the command's options) with a dot at each
//!   centroid the camera sees (red, white ring; hidden ones are not drawn), and
//!   `S_centroids.csv`: every centroid's index, position, normal, pixel (empty outside the
//!   image) and whether the camera sees it (1: the primary ray to it meets nothing first
//!   and it faces the camera).
//! - `site-distance [K]`: FILE the site distance (method.md M2) from site K, and
//!   `S_euclidean.EXT` the Euclidean distance, both the asked size. PNG: false colour of
//!   1 / (1 + d / a), a = site K's Euclidean radius alpha-dot (so d = a is mid-scale, and
//!   an infinite site distance is the colour of 0), with an X at the site; EXR: d itself,
//!   +inf where the normals are 90 degrees or more apart, NaN where no surface with sites is
//!   seen. Without K: the site nearest, in site distance, to the surface at the image's
//!   centre pixel.
//! - `element K`: the radiance of R e_K in the basis (paper figure 7): element K alone as
//!   the source, with a unit coefficient, one application of R (the solve's own transfer
//!   and kernel), rendered in `basis` mode; PNG with an X at the element, EXR linear
//!   radiance.

use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage};
use crate::solve::centroids::Site;
use crate::solve::jacobi::{Jacobi, Transfer, TransportKernel};
use crate::solve::pipeline::{Sampling, SolveOptions, SolvedScene, Solver};
use crate::solve::render::{DirectMode, Image};
use crate::trace::{MISS, Pinhole, RayCaster, RayGen, Surface, Walk};
use crate::{Error, Result};
use bytemuck::{Pod, Zeroable};
use glam::Vec3;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// One view of the render command's `--view`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    Centroids,
    /// The site's index; None: the site nearest the surface at the image centre.
    SiteDistance(Option<u32>),
    Element(u32),
}

/// What `--view` accepts, for messages.
pub const VIEW_FORMS: &str = "centroids, site-distance [K] or element K";

fn usage(m: String) -> Error {
    Error::Usage(m)
}

impl View {
    /// The words of `--view`: `centroids`, `site-distance [K]`, `element K` (K may also be
    /// written `element=K`).
    pub fn parse(words: &[String]) -> Result<View> {
        let joined = words.join(" ");
        let mut parts: Vec<&str> = words.iter().flat_map(|w| w.split(['=', ' '])).collect();
        parts.retain(|p| !p.is_empty());
        let index = |s: &str| -> Result<u32> {
            s.parse().map_err(|_| {
                usage(format!(
                    "--view {joined}: {s:?} is not an index K (a whole number from 0)"
                ))
            })
        };
        match parts.as_slice() {
            ["centroids"] => Ok(View::Centroids),
            ["site-distance"] => Ok(View::SiteDistance(None)),
            ["site-distance", k] => Ok(View::SiteDistance(Some(index(k)?))),
            ["element", k] => Ok(View::Element(index(k)?)),
            ["element"] => Err(usage(
                "--view element: give the element, --view element K (K from 0 to the number of centroids - 1)"
                    .into(),
            )),
            _ => Err(usage(format!(
                "--view {joined}: expected {VIEW_FORMS}"
            ))),
        }
    }

    /// The view as `--view` spells it.
    pub fn name(&self) -> String {
        match self {
            View::Centroids => "centroids".into(),
            View::SiteDistance(None) => "site-distance".into(),
            View::SiteDistance(Some(k)) => format!("site-distance {k}"),
            View::Element(k) => format!("element {k}"),
        }
    }

    /// What can be refused before the solve: the output format, and an index K at or above
    /// `--centroids N` (the sampler places exactly N).
    pub fn check(&self, out: &Path, sampling: Sampling) -> Result<()> {
        let exr = out
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("exr"));
        if *self == View::Centroids && exr {
            return Err(usage(format!(
                "--view centroids draws markers: --out {} must be a .png",
                out.display()
            )));
        }
        if let (Some(k), Sampling::Count(n)) = (self.index(), sampling) {
            check_index(self, k, n)?;
        }
        Ok(())
    }

    fn index(&self) -> Option<u32> {
        match *self {
            View::SiteDistance(k) => k,
            View::Element(k) => Some(k),
            View::Centroids => None,
        }
    }
}

fn check_index(view: &View, k: u32, n: u32) -> Result<()> {
    if k < n {
        return Ok(());
    }
    let what = match view {
        View::Element(_) => "element",
        _ => "site",
    };
    Err(usage(format!(
        "--view {}: no {what} {k}: K must be in 0..={} (the solve has {n} centroids)",
        view.name(),
        n.saturating_sub(1)
    )))
}

/// Keep in sync with wgsl/site_distance.wgsl `DistanceParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct DistanceParams {
    site: [f32; 4],
    normal: [f32; 4],
    pixels: u32,
    pad: [u32; 3],
}
const _: () = assert!(std::mem::size_of::<DistanceParams>() == 48);

/// Distances from one site at each pixel's surface, row-major from the top-left: NaN where
/// no surface with sites is seen, +inf where the site distance is infinite.
pub struct Distances {
    pub width: u32,
    pub height: u32,
    pub euclidean: Vec<f32>,
    pub site: Vec<f32>,
}

/// What a view wrote.
pub struct ViewReport {
    pub files: Vec<PathBuf>,
    /// One line for the terminal.
    pub summary: String,
}

/// Colour of the markers of a site or element (X) and of seen centroids (dots).
pub const MARK: [u8; 3] = [230, 20, 20];
/// The centre pixel of a seen centroid's dot: pure red, which the tonemapped render makes
/// only where green and blue are all but black (a test counts these pixels).
pub const SEEN: [u8; 3] = [255, 0, 0];
const SEEN_RING: [u8; 3] = [255, 255, 255];
const HIDDEN: [u8; 3] = [0, 0, 255];
const HIDDEN_RING: [u8; 3] = [0, 0, 0];
/// Pixels that see no surface in the distance views.
pub const BACKGROUND: [u8; 3] = [30, 30, 45];

/// How many centroids a centroid view drew: seen and hidden ones inside the image, and
/// those outside it (or behind the camera).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CentroidCounts {
    pub seen: usize,
    pub hidden: usize,
    pub outside: usize,
}

/// The pipelines the views use beyond the solver's.
pub struct Views {
    raygen: RayGen,
    caster: RayCaster,
    jacobi: Jacobi,
    distance: (Arc<Stage>, Kernel),
}

impl Views {
    pub fn new(gpu: &Gpu) -> Result<Views> {
        let stage = Stage::new(gpu, "site_distance.wgsl")?;
        Ok(Views {
            raygen: RayGen::new(gpu)?,
            caster: RayCaster::new(gpu)?,
            jacobi: Jacobi::new(gpu)?,
            distance: (stage.clone(), stage.kernel(gpu, "distance_main")),
        })
    }

    /// The ray queries (for callers that need their own).
    pub fn caster(&self) -> &RayCaster {
        &self.caster
    }

    /// Which of `sites` the camera sees: the primary ray that reaches the site meets no
    /// surface before it (a closest-hit query on the GPU) and the site's face is turned
    /// towards the camera.
    pub fn seen(
        &self,
        gpu: &Gpu,
        solved: &SolvedScene,
        sites: &[Site],
        cam: &Pinhole,
    ) -> Result<Vec<bool>> {
        let rays: Vec<_> = sites
            .iter()
            .map(|s| cam.ray_to(Vec3::from_array(s.position)))
            .collect();
        let batch: Vec<_> = rays.iter().flatten().map(|(r, _)| *r).collect();
        let hits = if batch.is_empty() {
            Vec::new()
        } else {
            self.caster.closest(gpu, &solved.bvh, &batch)?
        };
        let mut hit = hits.iter();
        Ok(sites
            .iter()
            .zip(&rays)
            .map(|(s, r)| {
                let Some((ray, dist)) = r else {
                    return false;
                };
                let Some(h) = hit.next() else {
                    return false;
                };
                let clear = h.tri == MISS || h.t >= dist - 1e-3 * dist.max(1.0);
                let facing = Vec3::from_array(s.normal).dot(Vec3::from_array(ray.dir)) < 0.0;
                clear && facing
            })
            .collect())
    }

    /// The Euclidean and the site distance from the site `(position, unit normal)` at the
    /// surface each pixel centre of a `width` x `height` image of `cam` sees
    /// (wgsl/site_distance.wgsl).
    pub fn distances(
        &self,
        gpu: &Gpu,
        solved: &SolvedScene,
        cam: &Pinhole,
        width: u32,
        height: u32,
        site: (Vec3, Vec3),
    ) -> Result<Distances> {
        let (rays, hits, surfaces) = self.trace_camera(gpu, solved, cam, width, height)?;
        let pixels = width as u64 * height as u64;
        let out = gpu.storage_unbound("site distances", pixels * 16)?;
        let (stage, kernel) = &self.distance;
        let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
        let mut groups = Vec::new();
        for (first, len) in crate::trace::chunks(gpu, pixels, &[32, 16]) {
            let params = gpu.uniform(
                "site distance params",
                &DistanceParams {
                    site: site.0.extend(0.0).to_array(),
                    normal: site.1.extend(0.0).to_array(),
                    pixels: len as u32,
                    pad: [0; 3],
                },
            );
            use crate::trace::range;
            let bg = stage.bind(
                gpu,
                &[
                    ("params", params.as_entire_binding()),
                    ("rays", range(&rays, first, len, 32)),
                    ("hits", range(&hits, first, len, 16)),
                    ("surfaces", range(&surfaces, first, len, 16)),
                    ("material_flags", solved.materials.flags.as_entire_binding()),
                    ("distances", range(&out, first, len, 16)),
                ],
            )?;
            groups.push((bg, (len as u32).div_ceil(64)));
        }
        let mut enc = gpu.encoder("site distance view");
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            for (bg, g) in &groups {
                kernel.dispatch(&mut pass, bg, *g, max_dim);
            }
        }
        gpu.submit(enc);
        let px: Vec<[f32; 4]> = gpu.read(&out, pixels as usize)?;
        let pick = |p: &[f32; 4], v: f32| match (p[2] > 0.0, v >= 0.0) {
            (false, _) => f32::NAN,
            (true, false) => f32::INFINITY,
            (true, true) => v,
        };
        Ok(Distances {
            width,
            height,
            euclidean: px.iter().map(|p| pick(p, p[0])).collect(),
            site: px.iter().map(|p| pick(p, p[1])).collect(),
        })
    }

    /// Camera rays through pixel centres, their closest hits and surfaces, on the GPU.
    fn trace_camera(
        &self,
        gpu: &Gpu,
        solved: &SolvedScene,
        cam: &Pinhole,
        width: u32,
        height: u32,
    ) -> Result<(wgpu::Buffer, wgpu::Buffer, wgpu::Buffer)> {
        let pixels = width as u64 * height as u64;
        let rays = gpu.storage_unbound("view rays", pixels * 32)?;
        let hits = gpu.storage_unbound("view hits", pixels * 16)?;
        let surfaces = gpu.storage_unbound("view surfaces", pixels * 16)?;
        let mut enc = gpu.encoder("view primary rays");
        self.raygen
            .encode_camera(gpu, &mut enc, &solved.scene, &rays, width, height, cam)?;
        self.caster.encode_closest_in(
            gpu,
            &mut enc,
            &solved.bvh,
            (&rays, &hits),
            (0, pixels),
            Walk::Four,
            None,
        )?;
        self.caster
            .encode_surface(gpu, &mut enc, &solved.scene, &hits, &surfaces, pixels)?;
        gpu.submit(enc);
        Ok((rays, hits, surfaces))
    }

    /// The default site of the distance view: the one nearest, in site distance, to the
    /// surface the image's centre pixel sees (its normal turned towards the camera). None
    /// when that pixel sees nothing or no site is at a finite site distance.
    pub fn default_site(
        &self,
        gpu: &Gpu,
        solved: &SolvedScene,
        sites: &[Site],
        cam: &Pinhole,
        width: u32,
        height: u32,
    ) -> Result<Option<usize>> {
        let (rays, hits, surfaces) = self.trace_camera(gpu, solved, cam, width, height)?;
        let centre = (height / 2) as u64 * width as u64 + (width / 2) as u64;
        let ray: crate::trace::Ray =
            bytemuck::pod_read_unaligned(&gpu.read_bytes(&rays, centre * 32, 32)?);
        let hit: crate::trace::Hit =
            bytemuck::pod_read_unaligned(&gpu.read_bytes(&hits, centre * 16, 16)?);
        let surface: Surface =
            bytemuck::pod_read_unaligned(&gpu.read_bytes(&surfaces, centre * 16, 16)?);
        if hit.tri == MISS {
            return Ok(None);
        }
        let dir = Vec3::from_array(ray.dir);
        let x = Vec3::from_array(ray.origin) + dir * hit.t;
        let mut n = Vec3::from_array(surface.normal);
        if n.dot(dir) > 0.0 {
            n = -n;
        }
        Ok(sites
            .iter()
            .enumerate()
            .map(|(i, s)| (i, site_distance(x, n, s)))
            .filter(|(_, d)| d.is_finite())
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i))
    }

    /// Column k of R as coefficients (paper section VII, figure 7): the light once
    /// scattered from element k alone with a unit coefficient, R e_k, with `transfer` and
    /// `row_scale` (wgsl/jacobi.wgsl's row i applied to e_k: kernel c_i rho_i G_ik).
    pub fn single_bounce(
        &self,
        gpu: &Gpu,
        solved: &SolvedScene,
        transfer: Transfer<'_>,
        row_scale: &wgpu::Buffer,
        kernel: TransportKernel,
        k: usize,
    ) -> Result<wgpu::Buffer> {
        let n = solved.sites.count as usize;
        let mut unit = vec![[0.0f32; 4]; n];
        let e = unit
            .get_mut(k)
            .ok_or_else(|| Error::Gpu(format!("element {k} of {n}: no such element")))?;
        *e = [1.0, 1.0, 1.0, 0.0];
        let x = gpu.storage_init("unit source", &unit)?;
        self.jacobi
            .apply(gpu, &solved.sites, transfer, row_scale, kernel, &x)
    }

    /// Write `view` of `solved` as seen by `cam` to `out` (and its companion files; see the
    /// module's documentation), with the image options of `o`. Everything the view can
    /// refuse is checked before the first file is written.
    #[allow(clippy::too_many_arguments, reason = "the view's inputs, named apart")]
    pub fn write(
        &self,
        gpu: &Gpu,
        solver: &Solver,
        solved: &mut SolvedScene,
        view: View,
        cam: &Pinhole,
        o: &SolveOptions,
        out: &Path,
        exposure: Option<f32>,
    ) -> Result<ViewReport> {
        view.check(out, Sampling::Count(solved.sites.count))?;
        let (w, h) = (o.width, o.height);
        let exr = out
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("exr"));
        let sites: Vec<Site> = gpu.read(&solved.sites.buffer, solved.sites.count as usize)?;
        let n = sites.len();
        let mut summary = format!("--view {}: ", view.name());
        let mut files = vec![out.to_path_buf()];
        match view {
            View::Centroids => {
                let (image, _) = solver.render(gpu, solved, cam, o, &|_| {})?;
                let ex = exposure.unwrap_or_else(|| crate::output::auto_exposure(&image.radiance));
                let mut rgb = crate::output::tonemap_rgb8(&image.radiance, ex, &image.gap_fraction);
                let seen = self.seen(gpu, solved, &sites, cam)?;
                let c = draw_centroids(&mut rgb, w, h, cam, &sites, &seen, false);
                let csv = companion(out, "centroids", "csv");
                let text = centroids_csv(&sites, &seen, cam, w, h);
                crate::output::write_rgb8_png(out, w, h, rgb)?;
                crate::output::write_atomic(&csv, text.as_bytes())?;
                files.push(csv);
                let _ = write!(
                    summary,
                    "{n} centroids, {} seen in the image (drawn), {} hidden, {} outside it",
                    c.seen, c.hidden, c.outside
                );
            }
            View::SiteDistance(k) => {
                let k = match k {
                    Some(k) => k as usize,
                    None => self
                        .default_site(gpu, solved, &sites, cam, w, h)?
                        .ok_or_else(|| {
                            usage(format!(
                                "--view site-distance: the image's centre sees no surface with a site at a finite \
                                 site distance; name the site: --view site-distance K, K in 0..={}",
                                n.saturating_sub(1)
                            ))
                        })?,
                };
                let s = &sites[k];
                let (q, nq) = (Vec3::from_array(s.position), Vec3::from_array(s.normal));
                let d = self.distances(gpu, solved, cam, w, h, (q, nq))?;
                let radii: Vec<[f32; 2]> = gpu.read(&solved.radii.buffer, n)?;
                let scale = match radii[k][1] {
                    a if a.is_finite() && a > 0.0 && a < f32::MAX => a,
                    _ => solved.diagonal * 0.1,
                };
                let euclid = companion(out, "euclidean", if exr { "exr" } else { "png" });
                let mark = cam.project(w, h, q);
                for (values, file) in [(&d.site, out), (&d.euclidean, euclid.as_path())] {
                    if exr {
                        let px: Vec<[f32; 3]> = values.iter().map(|&v| [v, v, v]).collect();
                        crate::output::write_exr(file, w, h, &px)?;
                    } else {
                        let mut rgb = distance_rgb(values, scale);
                        if let Some(p) = mark {
                            mark_x(&mut rgb, w, h, p, MARK);
                        }
                        crate::output::write_rgb8_png(file, w, h, rgb)?;
                    }
                }
                files.push(euclid);
                let _ = write!(
                    summary,
                    "site {k} of {n} at {q:.3}, normal {nq:.3}, alpha-dot {scale:.4}, {}",
                    mark.map_or("outside the image".into(), |(x, y)| format!(
                        "pixel ({x}, {y})"
                    ))
                );
            }
            View::Element(k) => {
                let kernel = solved.stats.kernel;
                let coef = self.single_bounce(
                    gpu,
                    solved,
                    solved.transfer.view(),
                    &solved.rhs.row_scale,
                    kernel,
                    k as usize,
                )?;
                let basis_opts = SolveOptions {
                    direct: DirectMode::Basis,
                    nee: 0,
                    ..o.clone()
                };
                let image = render_with(solver, gpu, solved, coef, cam, &basis_opts)?;
                let p = Vec3::from_array(sites[k as usize].position);
                let mark = cam.project(w, h, p);
                if exr {
                    crate::output::write_exr(out, w, h, &image.radiance)?;
                } else {
                    let ex =
                        exposure.unwrap_or_else(|| crate::output::auto_exposure(&image.radiance));
                    let mut rgb =
                        crate::output::tonemap_rgb8(&image.radiance, ex, &image.gap_fraction);
                    if let Some(m) = mark {
                        mark_x(&mut rgb, w, h, m, MARK);
                    }
                    crate::output::write_rgb8_png(out, w, h, rgb)?;
                }
                let _ = write!(
                    summary,
                    "element {k} of {n} at {p:.3}, {}, R e_K rendered in the basis",
                    mark.map_or("outside the image".into(), |(x, y)| format!(
                        "pixel ({x}, {y})"
                    ))
                );
            }
        }
        let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
        let _ = write!(summary, "; wrote {}", names.join(", "));
        Ok(ViewReport { files, summary })
    }
}

/// ||x, q|| of method.md M2 from the point `x` with unit normal `n` to the site `q`.
fn site_distance(x: Vec3, n: Vec3, q: &Site) -> f32 {
    let c = n.dot(Vec3::from_array(q.normal));
    if c > 0.0 {
        (x - Vec3::from_array(q.position)).length() / c
    } else {
        f32::INFINITY
    }
}

/// `out` with `_<suffix>` after its stem and the extension `ext`.
pub fn companion(out: &Path, suffix: &str, ext: &str) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    out.with_file_name(format!("{stem}_{suffix}.{ext}"))
}

fn centroids_csv(sites: &[Site], seen: &[bool], cam: &Pinhole, w: u32, h: u32) -> String {
    let mut s = String::from("index,x,y,z,nx,ny,nz,px,py,seen\n");
    for (i, (site, &v)) in sites.iter().zip(seen).enumerate() {
        let [x, y, z] = site.position;
        let [nx, ny, nz] = site.normal;
        let (px, py) = cam
            .project(w, h, Vec3::from_array(site.position))
            .map_or((String::new(), String::new()), |(a, b)| {
                (a.to_string(), b.to_string())
            });
        let _ = writeln!(s, "{i},{x},{y},{z},{nx},{ny},{nz},{px},{py},{}", v as u8);
    }
    s
}

/// Render `solved` with `coefficients` in place of lambda (in the mode `o` names), and put
/// lambda back.
pub fn render_with(
    solver: &Solver,
    gpu: &Gpu,
    solved: &mut SolvedScene,
    coefficients: wgpu::Buffer,
    cam: &Pinhole,
    o: &SolveOptions,
) -> Result<Image> {
    let saved = std::mem::replace(&mut solved.lambda, coefficients);
    let r = solver.render(gpu, solved, cam, o, &|_| {});
    solved.lambda = saved;
    Ok(r?.0)
}

/// Set pixel (x, y) of an RGB image if it is inside.
pub fn put(rgb: &mut [u8], w: u32, h: u32, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && x < w as i64 && y < h as i64 {
        let i = (y as usize * w as usize + x as usize) * 3;
        rgb[i..i + 3].copy_from_slice(&c);
    }
}

/// An X of 11 pixels across, 2 wide, centred on `(x, y)`.
pub fn mark_x(rgb: &mut [u8], w: u32, h: u32, (x, y): (u32, u32), c: [u8; 3]) {
    let (x, y) = (x as i64, y as i64);
    for d in -5..=5i64 {
        for t in 0..2 {
            put(rgb, w, h, x + d + t, y + d, c);
            put(rgb, w, h, x + d + t, y - d, c);
        }
    }
}

/// Draw each centroid inside the image as a 3 x 3 dot: seen ones (`seen[i]`) with a
/// [`SEEN`] centre and a white ring, hidden ones (when `show_hidden`) blue with a black
/// ring. Every ring is drawn before any centre, so each centroid's pixel keeps its centre
/// colour (a seen centre wins over a hidden one).
pub fn draw_centroids(
    rgb: &mut [u8],
    w: u32,
    h: u32,
    cam: &Pinhole,
    sites: &[Site],
    seen: &[bool],
    show_hidden: bool,
) -> CentroidCounts {
    let mut c = CentroidCounts::default();
    let mut dots = Vec::new();
    for (s, &v) in sites.iter().zip(seen) {
        match cam.project(w, h, Vec3::from_array(s.position)) {
            None => c.outside += 1,
            Some(p) => {
                if v {
                    c.seen += 1;
                } else {
                    c.hidden += 1;
                }
                if v || show_hidden {
                    dots.push((p, v));
                }
            }
        }
    }
    for &((x, y), v) in &dots {
        let ring = if v { SEEN_RING } else { HIDDEN_RING };
        for dy in -1..=1 {
            for dx in -1..=1 {
                put(rgb, w, h, x as i64 + dx, y as i64 + dy, ring);
            }
        }
    }
    for pass in [false, true] {
        for &((x, y), v) in dots.iter().filter(|d| d.1 == pass) {
            put(rgb, w, h, x as i64, y as i64, if v { SEEN } else { HIDDEN });
        }
    }
    c
}

/// A false-colour ramp (dark purple, magenta, orange, pale yellow) of t in [0, 1].
fn ramp(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [0.0, 0.0, 4.0],
        [87.0, 16.0, 110.0],
        [188.0, 55.0, 84.0],
        [249.0, 142.0, 9.0],
        [252.0, 255.0, 164.0],
    ];
    let x = t.clamp(0.0, 1.0) * 4.0;
    let i = (x.floor() as usize).min(3);
    let f = x - i as f32;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    [0, 1, 2].map(|c| (a[c] + (b[c] - a[c]) * f + 0.5) as u8)
}

/// Distances as false colour: 1 / (1 + d / scale) on [`ramp`] (pale yellow at d = 0, the
/// ramp's middle at d = scale, dark for large and infinite d); NaN (no surface) is
/// [`BACKGROUND`].
pub fn distance_rgb(values: &[f32], scale: f32) -> Vec<u8> {
    values
        .iter()
        .flat_map(|&d| {
            if d.is_nan() {
                BACKGROUND
            } else {
                ramp(1.0 / (1.0 + d / scale))
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn words(s: &str) -> Vec<String> {
        s.split(' ').map(String::from).collect()
    }

    #[test]
    fn view_words_parse_and_bad_ones_say_what_is_accepted() {
        assert_eq!(View::parse(&words("centroids")).unwrap(), View::Centroids);
        assert_eq!(
            View::parse(&words("site-distance")).unwrap(),
            View::SiteDistance(None)
        );
        assert_eq!(
            View::parse(&words("site-distance 7")).unwrap(),
            View::SiteDistance(Some(7))
        );
        assert_eq!(View::parse(&words("element 3")).unwrap(), View::Element(3));
        assert_eq!(View::parse(&words("element=3")).unwrap(), View::Element(3));
        for bad in ["element", "element -1", "elements 2", "centroids 4"] {
            let e = View::parse(&words(bad)).unwrap_err().to_string();
            assert!(e.starts_with("--view "), "{bad}: {e}");
        }
        let e = View::Element(10)
            .check(Path::new("a.png"), Sampling::Count(10))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("0..=9") && e.contains("--view element 10"),
            "{e}"
        );
        assert!(
            View::Element(9)
                .check(Path::new("a.png"), Sampling::Count(10))
                .is_ok()
        );
        // Dart throwing: n is known after the solve only.
        assert!(
            View::Element(90)
                .check(Path::new("a.png"), Sampling::MinSeparation(1.0))
                .is_ok()
        );
        let e = View::Centroids
            .check(Path::new("a.EXR"), Sampling::Count(10))
            .unwrap_err()
            .to_string();
        assert!(e.contains(".png"), "{e}");
    }

    #[test]
    fn projection_inverts_the_image_plane() {
        for ortho in [None, Some((3.0, 2.0))] {
            let cam = Pinhole {
                eye: Vec3::new(1.0, 2.0, 30.0),
                forward: Vec3::new(0.1, -0.2, -1.0),
                up: Vec3::Y,
                yfov: 0.7,
                ortho,
            };
            let (w, h) = (40, 30);
            let (f, r, u) = cam.image_plane(w, h);
            for py in (0..h).step_by(7) {
                for px in (0..w).step_by(5) {
                    // The plane point of the pixel centre, as wgsl/ray_gen.wgsl makes it.
                    let x = (px as f32 + 0.5) / w as f32 * 2.0 - 1.0;
                    let y = 1.0 - (py as f32 + 0.5) / h as f32 * 2.0;
                    let p = match ortho {
                        None => cam.eye + (f + x * r + y * u).normalize() * 50.0,
                        Some(_) => cam.eye + x * r + y * u + f * 50.0,
                    };
                    assert_eq!(cam.project(w, h, p), Some((px, py)), "{ortho:?}");
                    let (ray, dist) = cam.ray_to(p).unwrap();
                    let q = Vec3::from_array(ray.origin) + Vec3::from_array(ray.dir) * dist;
                    assert!((q - p).length() < 1e-3, "{q} {p}");
                }
            }
            assert!(cam.project(w, h, cam.eye - cam.forward).is_none());
            assert!(cam.ray_to(cam.eye - cam.forward).is_none());
        }
    }

    #[test]
    fn seen_centres_survive_overlapping_rings() {
        let cam = Pinhole {
            eye: Vec3::ZERO,
            forward: -Vec3::Z,
            up: Vec3::Y,
            yfov: 1.0,
            ortho: None,
        };
        let site = |x: f32| Site {
            position: [x, 0.0, -10.0],
            normal: [0.0, 0.0, 1.0],
            ..Site::zeroed()
        };
        let (w, h) = (20, 20);
        // Two neighbouring pixels' centroids and one behind the camera.
        let sites = [
            site(0.0),
            site(0.55),
            Site {
                position: [0.0, 0.0, 5.0],
                ..site(0.0)
            },
        ];
        let mut rgb = vec![7u8; (w * h * 3) as usize];
        let c = draw_centroids(&mut rgb, w, h, &cam, &sites, &[true, true, true], false);
        assert_eq!(
            c,
            CentroidCounts {
                seen: 2,
                hidden: 0,
                outside: 1
            }
        );
        let centres = rgb.chunks(3).filter(|p| *p == SEEN).count();
        assert_eq!(centres, 2);
    }

    #[test]
    fn the_distance_colours_run_from_pale_to_dark() {
        let c = distance_rgb(&[0.0, 1.0, f32::INFINITY, f32::NAN], 1.0);
        assert_eq!(&c[0..3], &[252, 255, 164]);
        assert_eq!(&c[3..6], &[188, 55, 84]);
        assert_eq!(&c[6..9], &[0, 0, 4]);
        assert_eq!(&c[9..12], &BACKGROUND);
    }
}
