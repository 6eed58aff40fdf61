//! Relighting by superposition: when lights change only in strength (a dimmer on a lamp, a
//! light switched off), the solution and every term of the image are linear in each light
//! group's strength, lambda = (I - R)^-1 epsilon with epsilon linear in the emission and
//! the punctual lights' intensities (method.md M5), and the render's direct terms linear
//! likewise (M7). So the image of any strengths s is sum_g s_g image_g, with image_g the
//! render of group g alone at strength 1: [`Superposition::new`] renders each group once
//! (R and the primary hits reused), and a frame is one weighted sum on the GPU
//! (wgsl/compose.wgsl). Next-event estimation samples every group's emitters by the power
//! of the whole scene (all groups at strength 1), so the groups' estimates add up to the
//! whole scene's with the same samples.

use super::pipeline::{SolveOptions, SolvedScene, Solver};
use super::render::{Image, PrimaryHits};
use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage};
use crate::scene::Scene;
use crate::trace::Pinhole;
use crate::{Error, Result};
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// Keep in sync with wgsl/compose.wgsl `ComposeParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct ComposeParams {
    pixels: u32,
    groups: u32,
    pad: [u32; 2],
}

/// The per-group images of one view on the GPU, and the compose kernel's bindings.
pub struct Superposition {
    pub width: u32,
    pub height: u32,
    pub groups: u32,
    stage: Arc<Stage>,
    kernel: Kernel,
    images: wgpu::Buffer,
    weights: wgpu::Buffer,
    frame: wgpu::Buffer,
    params: wgpu::Buffer,
}

impl Superposition {
    /// Render each of `groups` (scenes with the solve's geometry and albedo, each with one
    /// group's emission and lights on at strength 1 and the rest off) as seen by `cam`,
    /// reusing R and `primary`; `whole` is the scene with every group on, whose emitter
    /// power next-event estimation samples. Leaves `solved` lit by the last group.
    #[allow(
        clippy::too_many_arguments,
        reason = "the view's and the groups' inputs, named apart"
    )]
    pub fn new(
        gpu: &Gpu,
        solver: &Solver,
        solved: &mut SolvedScene,
        whole: &Scene,
        groups: &[Scene],
        cam: &Pinhole,
        o: &SolveOptions,
        primary: Option<&PrimaryHits>,
    ) -> Result<Superposition> {
        let pixels = o.width as u64 * o.height as u64;
        let g = groups.len() as u64;
        if g == 0 {
            return Err(Error::Usage("superposition of no light groups".into()));
        }
        let bytes = g * pixels * 16;
        if bytes > gpu.max_binding_bytes() {
            return Err(Error::Limits(format!(
                "superposition: {g} light groups of {}x{} need {:.1} MiB in one binding, the adapter allows {:.1} MiB",
                o.width,
                o.height,
                bytes as f64 / 1048576.0,
                gpu.max_binding_bytes() as f64 / 1048576.0
            )));
        }
        // The whole scene's emitter power, for every group's next-event estimation.
        solved.materials.rewrite(gpu, whole)?;
        let whole_cdf = solver.emitter_cdf(gpu, solved)?;
        let mut stacked: Vec<[f32; 4]> = Vec::with_capacity((g * pixels) as usize);
        // The coverage gaps are the geometry's, the same in every group; compose.wgsl takes
        // them from group 0's slot.
        let mut gaps: Option<Vec<f32>> = None;
        for (k, scene) in groups.iter().enumerate() {
            // A group with nothing on lights nothing: its image is black (but the last is
            // rendered when no other was, for the gaps).
            let dark = scene.environment.is_none()
                && scene.lights.iter().all(|l| l.intensity == 0.0)
                && scene
                    .materials
                    .iter()
                    .all(|m| m.emissive == glam::Vec3::ZERO);
            if dark && (gaps.is_some() || k + 1 < groups.len()) {
                stacked.extend(std::iter::repeat_n([0.0; 4], pixels as usize));
                continue;
            }
            solver.relight(gpu, solved, scene, o)?;
            if let Some((cdf, _)) = &mut solved.emitters {
                *cdf = whole_cdf.clone();
            }
            let (img, _) = solver.render_with(gpu, solved, cam, o, primary, &|_| {})?;
            stacked.extend(img.radiance.iter().map(|c| [c[0], c[1], c[2], 0.0]));
            gaps.get_or_insert(img.gap_fraction);
        }
        for (p, gap) in stacked.iter_mut().zip(gaps.unwrap_or_default()) {
            p[3] = gap;
        }
        let stage = Stage::new(gpu, "compose.wgsl")?;
        Ok(Superposition {
            width: o.width,
            height: o.height,
            groups: g as u32,
            kernel: stage.kernel(gpu, "compose_main"),
            stage,
            images: gpu.storage_init("light group images", &stacked)?,
            weights: gpu.storage("light group weights", g * 16)?,
            frame: gpu.storage("composed frame", pixels * 16)?,
            params: gpu.uniform(
                "compose params",
                &ComposeParams {
                    pixels: pixels as u32,
                    groups: g as u32,
                    pad: [0; 2],
                },
            ),
        })
    }

    /// The image with group g at strength `strengths[g]`.
    pub fn frame(&self, gpu: &Gpu, strengths: &[f32]) -> Result<Image> {
        if strengths.len() != self.groups as usize {
            return Err(Error::Usage(format!(
                "{} strengths for {} light groups",
                strengths.len(),
                self.groups
            )));
        }
        let w: Vec<[f32; 4]> = strengths.iter().map(|&s| [s, s, s, 0.0]).collect();
        gpu.queue
            .write_buffer(&self.weights, 0, bytemuck::cast_slice(&w));
        let bg = self.stage.bind(
            gpu,
            &[
                ("params", self.params.as_entire_binding()),
                ("weights", self.weights.as_entire_binding()),
                ("images", self.images.as_entire_binding()),
                ("frame", self.frame.as_entire_binding()),
            ],
        )?;
        let pixels = self.width as usize * self.height as usize;
        self.kernel.submit(gpu, &bg, (pixels as u32).div_ceil(64));
        let px: Vec<[f32; 4]> = gpu.read(&self.frame, pixels)?;
        Ok(Image {
            width: self.width,
            height: self.height,
            gap_pixels: px.iter().filter(|p| p[3] > 0.0).count() as u64,
            gap_fraction: px.iter().map(|p| p[3]).collect(),
            radiance: px.iter().map(|p| [p[0], p[1], p[2]]).collect(),
        })
    }
}
