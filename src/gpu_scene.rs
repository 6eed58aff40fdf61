//! The scene's geometry on the GPU, in the flat layouts the stages read: 9 floats per
//! triangle for corner positions and for corner normals, one material index per triangle.

use crate::Result;
use crate::gpu::Gpu;
use crate::scene::Scene;

pub struct GpuScene {
    pub num_tris: u32,
    /// v0.xyz v1.xyz v2.xyz per triangle (scene order).
    pub positions: wgpu::Buffer,
    /// n0.xyz n1.xyz n2.xyz per triangle.
    pub normals: wgpu::Buffer,
    pub material_ids: wgpu::Buffer,
}

/// Corner vectors as a flat f32 array (3 per corner).
pub fn flatten(v: &[glam::Vec3]) -> Vec<f32> {
    v.iter().flat_map(|p| p.to_array()).collect()
}

impl GpuScene {
    pub fn upload(gpu: &Gpu, scene: &Scene) -> Result<GpuScene> {
        Self::upload_raw(
            gpu,
            &flatten(&scene.positions),
            &flatten(&scene.normals),
            &scene.material_ids,
        )
    }

    /// From flat arrays (tests and synthetic scenes): 9 floats per triangle each.
    pub fn upload_raw(
        gpu: &Gpu,
        positions: &[f32],
        normals: &[f32],
        material_ids: &[u32],
    ) -> Result<GpuScene> {
        Ok(GpuScene {
            num_tris: (positions.len() / 9) as u32,
            positions: gpu.storage_init("scene positions", positions)?,
            normals: gpu.storage_init("scene normals", normals)?,
            material_ids: gpu.storage_init("scene material ids", material_ids)?,
        })
    }
}
