//! A compute kernel: one entry point of one stage file, with its bind-group layout built from
//! the stage's reflected bindings. Binding is by name, in the stage's binding order, so a
//! caller states what the pass reads and writes and a mismatch with the WGSL is an error
//! rather than a silently swapped buffer.

use super::Gpu;
use super::shaders::{self, BindingDecl, BindingKind};
use crate::gpu_scene::MaterialFeatures;
use crate::{Error, Result};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// The stages and kernels compiled on one device, by stage key (file and constants) and by
/// (stage key, entry point). Compiling is most of a run's start-up on a CPU adapter
/// (BENCHMARKS.md, "Start-up"); what two owners ask for alike is compiled once.
#[derive(Clone, Default)]
pub(crate) struct Compiled {
    stages: Arc<Mutex<HashMap<String, Arc<Stage>>>>,
    kernels: Arc<Mutex<HashMap<(String, &'static str), wgpu::ComputePipeline>>>,
}

/// The cache's lock; a panic elsewhere while it was held leaves the map as it was.
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The compiled module and layout of one stage file, shared by its entry points.
pub struct Stage {
    pub name: &'static str,
    /// The file and its constants: what the device's compile cache knows it by.
    key: String,
    pub bindings: Vec<BindingDecl>,
    module: wgpu::ShaderModule,
    layout: wgpu::BindGroupLayout,
    pipeline_layout: wgpu::PipelineLayout,
}

/// Stages compiled without wgpu's runtime bounds checks and loop bounding: the BVH
/// traversal kernels, where the checks cost about half the throughput on lavapipe. Their
/// indices are safe by construction: node and leaf references come from the BVH builder
/// (whose trees `BvhHost::validate` checks in tests, on degenerate inputs too), the stack
/// index is clamped in wgsl/shared/traverse.wgsl, ray and site indices are guarded by
/// arrayLength or the count. Every other stage keeps the checks. wgsl/radii.wgsl was in
/// this list until its radii, compiled unchecked, came out wrong at 366 of 20,000 Cornell
/// sites (smaller than brute force) while the checked build was exact
/// (`tests/radii.rs` `radii_are_exact_where_the_walks_are_long`); the cause was not found.
const TRUSTED: &[&str] = &["trace_closest.wgsl", "trace_any.wgsl"];

impl Stage {
    pub fn new(gpu: &Gpu, name: &'static str) -> Result<Arc<Stage>> {
        Self::variant(gpu, name, &[])
    }

    /// A stage that evaluates materials (wgsl/shared/material.wgsl), compiled for
    /// `features` (its `TEXTURES` and `VERTEX_COLORS`; `MaterialFeatures::ALL` for every
    /// path).
    pub fn for_materials(
        gpu: &Gpu,
        name: &'static str,
        features: MaterialFeatures,
    ) -> Result<Arc<Stage>> {
        Self::variant(gpu, name, &features.consts())
    }

    /// The stage with some `override` constants fixed at compose time
    /// (`shaders::compose_with`).
    pub fn variant(gpu: &Gpu, name: &'static str, consts: &[(&str, &str)]) -> Result<Arc<Stage>> {
        let key = std::iter::once(name.to_string())
            .chain(consts.iter().map(|(c, v)| format!("{c}={v}")))
            .collect::<Vec<_>>()
            .join(" ");
        if let Some(s) = lock(&gpu.compiled.stages).get(&key) {
            return Ok(s.clone());
        }
        let stage = Arc::new(Self::compile(gpu, name, consts, key.clone())?);
        // Another thread may have compiled it meanwhile: either is the same.
        Ok(lock(&gpu.compiled.stages)
            .entry(key)
            .or_insert(stage)
            .clone())
    }

    fn compile(
        gpu: &Gpu,
        name: &'static str,
        consts: &[(&str, &str)],
        key: String,
    ) -> Result<Stage> {
        let source = shaders::compose_with(name, consts)?;
        let naga_module = shaders::validate_source(name, &source)?;
        let bindings = shaders::reflect_bindings(name, &naga_module)?;
        let desc = wgpu::ShaderModuleDescriptor {
            label: Some(name),
            source: wgpu::ShaderSource::Wgsl(source.into()),
        };
        let module = if TRUSTED.contains(&name) {
            // SAFETY: see TRUSTED: every index these shaders compute is in range by the
            // invariants above, so the checks wgpu would add can never fire.
            unsafe {
                gpu.device
                    .create_shader_module_trusted(desc, wgpu::ShaderRuntimeChecks::unchecked())
            }
        } else {
            gpu.device.create_shader_module(desc)
        };
        let entries: Vec<wgpu::BindGroupLayoutEntry> = bindings
            .iter()
            .map(|b| wgpu::BindGroupLayoutEntry {
                binding: b.binding,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: match b.kind {
                        BindingKind::StorageRead => {
                            wgpu::BufferBindingType::Storage { read_only: true }
                        }
                        BindingKind::StorageReadWrite => {
                            wgpu::BufferBindingType::Storage { read_only: false }
                        }
                        BindingKind::Uniform => wgpu::BufferBindingType::Uniform,
                    },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            })
            .collect();
        let layout = gpu
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(name),
                entries: &entries,
            });
        let pipeline_layout = gpu
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(name),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
        Ok(Stage {
            name,
            key,
            bindings,
            module,
            layout,
            pipeline_layout,
        })
    }

    /// A pipeline for one entry point of this stage.
    pub fn kernel(self: &Arc<Self>, gpu: &Gpu, entry: &'static str) -> Kernel {
        let id = (self.key.clone(), entry);
        if let Some(p) = lock(&gpu.compiled.kernels).get(&id) {
            return Kernel {
                stage: self.clone(),
                entry,
                pipeline: p.clone(),
            };
        }
        let label = format!("{}::{entry}", self.name);
        let pipeline = gpu
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(&label),
                layout: Some(&self.pipeline_layout),
                module: &self.module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            });
        lock(&gpu.compiled.kernels).insert(id, pipeline.clone());
        Kernel {
            stage: self.clone(),
            entry,
            pipeline,
        }
    }

    /// A bind group from `(name, resource)` pairs given in the stage's binding order.
    pub fn bind(
        &self,
        gpu: &Gpu,
        resources: &[(&str, wgpu::BindingResource<'_>)],
    ) -> Result<wgpu::BindGroup> {
        let names: Vec<&str> = resources.iter().map(|(n, _)| *n).collect();
        let expected: Vec<&str> = self.bindings.iter().map(|b| b.name.as_str()).collect();
        if names != expected {
            return Err(Error::Shader {
                name: self.name.into(),
                message: format!("bound {names:?}, the shader declares {expected:?}"),
            });
        }
        let entries: Vec<wgpu::BindGroupEntry> = resources
            .iter()
            .enumerate()
            .map(|(i, (_, r))| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: r.clone(),
            })
            .collect();
        Ok(gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(self.name),
            layout: &self.layout,
            entries: &entries,
        }))
    }
}

/// One entry point of a stage that evaluates materials (wgsl/shared/material.wgsl) and
/// traces nothing, in a variant per scene's [`MaterialFeatures`] (the constants `TEXTURES`
/// and `VERTEX_COLORS`): the one of `Gpu::compiling_for` made with it, the others when a
/// scene first asks ([`MaterialKernel::get`]). Those of one stage and variant share their
/// [`Stage`] through the device's compile cache, so one bind group serves them all.
pub struct MaterialKernel {
    file: &'static str,
    entry: &'static str,
    /// Indexed by `MaterialFeatures::index`.
    kernels: [std::sync::OnceLock<Kernel>; MaterialFeatures::COUNT],
}

impl MaterialKernel {
    pub fn new(gpu: &Gpu, file: &'static str, entry: &'static str) -> Result<MaterialKernel> {
        let k = MaterialKernel {
            file,
            entry,
            kernels: Default::default(),
        };
        k.get(gpu, gpu.eager_materials)?;
        Ok(k)
    }

    /// The variant for materials with `features` (`GpuMaterials::features`); bind with its
    /// `stage`.
    pub fn get(&self, gpu: &Gpu, features: MaterialFeatures) -> Result<&Kernel> {
        cached(&self.kernels[features.index()], || {
            Ok(Stage::for_materials(gpu, self.file, features)?.kernel(gpu, self.entry))
        })
    }
}

/// A pipeline variant held in `cell`, compiled by `make` the first time it is asked for.
/// Another thread may compile it meanwhile: either is the same, and the first kept.
pub(crate) fn cached<T>(
    cell: &std::sync::OnceLock<T>,
    make: impl FnOnce() -> Result<T>,
) -> Result<&T> {
    if let Some(v) = cell.get() {
        return Ok(v);
    }
    let _ = cell.set(make()?);
    Ok(cell.get().expect("set above"))
}

/// A boolean pipeline constant's value as `Stage::variant` takes it.
pub(crate) fn flag(on: bool) -> &'static str {
    if on { "true" } else { "false" }
}

/// One entry point, ready to dispatch.
pub struct Kernel {
    pub stage: Arc<Stage>,
    pub entry: &'static str,
    pub pipeline: wgpu::ComputePipeline,
}

impl Kernel {
    /// Record a dispatch of `groups` workgroups, folded into a 2-D grid when it exceeds the
    /// per-dimension limit. Shaders recover the linear index with `linear_workgroup()`
    /// (wgsl/shared/dispatch.wgsl) and guard against the padding.
    pub fn dispatch(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind_group: &wgpu::BindGroup,
        groups: u32,
        max_per_dim: u32,
    ) {
        if groups == 0 {
            return;
        }
        let [x, y] = grid(groups, max_per_dim);
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, bind_group, &[]);
        pass.dispatch_workgroups(x, y, 1);
    }

    /// Record a dispatch whose size a GPU pass wrote into `args` (x, y, z at byte `offset`,
    /// folded as [`indirect_size`] folds).
    pub fn dispatch_indirect(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind_group: &wgpu::BindGroup,
        args: &wgpu::Buffer,
        offset: u64,
    ) {
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, bind_group, &[]);
        pass.dispatch_workgroups_indirect(args, offset);
    }

    /// One dispatch in a pass of its own, submitted now (for a stage's single steps).
    pub fn submit(&self, gpu: &Gpu, bind_group: &wgpu::BindGroup, groups: u32) {
        let mut enc = gpu.encoder(self.entry);
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(self.entry),
                timestamp_writes: None,
            });
            self.dispatch(
                &mut pass,
                bind_group,
                groups,
                gpu.limits.max_compute_workgroups_per_dimension,
            );
        }
        gpu.submit(enc);
    }
}

/// [`grid`] as the `(x, y, z)` of an indirect dispatch, which a shader that counts
/// workgroups on the GPU writes in the same fold (wgsl/bvh_ploc_state.wgsl `fold`).
pub fn indirect_size(groups: u32, max_per_dim: u32) -> [u32; 3] {
    let [x, y] = grid(groups, max_per_dim);
    [x, y, 1]
}

/// Fold `groups` into `[x, y]` with `x <= max_per_dim` and `x * y >= groups`.
pub fn grid(groups: u32, max_per_dim: u32) -> [u32; 2] {
    let max = max_per_dim.max(1);
    if groups <= max {
        [groups, 1]
    } else {
        let y = groups.div_ceil(max);
        [groups.div_ceil(y), y]
    }
}

#[cfg(test)]
mod tests {
    use super::grid;

    #[test]
    fn grid_covers_every_group_within_the_limit() {
        for &(g, m) in &[
            (1, 65535),
            (65535, 65535),
            (65536, 65535),
            (1 << 24, 65535),
            (7, 2),
        ] {
            let [x, y] = grid(g, m);
            assert!(
                x <= m && (x as u64) * (y as u64) >= g as u64,
                "{g} {m} -> {x} {y}"
            );
            assert!(
                (x as u64) * (y as u64) < g as u64 + x as u64,
                "too much padding"
            );
        }
    }
}
