//! GPU radix sort of (key, value) u32 pairs: wgsl/radix_sort.wgsl, 4 bits per pass.

use crate::Result;
use crate::gpu::Gpu;
use crate::gpu::kernel::{Kernel, Stage};
use crate::gpu::timer::{GpuTimer, begin_pass};
use bytemuck::{Pod, Zeroable};

/// Keep in sync with wgsl/radix_sort.wgsl `SortParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct SortParams {
    count: u32,
    shift: u32,
    num_groups: u32,
    pad: u32,
}
const _: () = assert!(std::mem::size_of::<SortParams>() == 16);

/// Keys per workgroup: 256 threads x 16 keys (keep in sync with wgsl/radix_sort.wgsl BLOCK).
const BLOCK: u32 = 4096;
const BITS_PER_PASS: u32 = 4;

pub struct RadixSort {
    stage: std::sync::Arc<Stage>,
    histogram: Kernel,
    scan: Kernel,
    scatter: Kernel,
}

impl RadixSort {
    pub fn new(gpu: &Gpu) -> Result<RadixSort> {
        let stage = Stage::new(gpu, "radix_sort.wgsl")?;
        Ok(RadixSort {
            histogram: stage.kernel(gpu, "histogram_main"),
            scan: stage.kernel(gpu, "scan_main"),
            scatter: stage.kernel(gpu, "scatter_main"),
            stage,
        })
    }

    /// Record a stable sort of `count` pairs by the low `key_bits` bits of the keys. The
    /// sorted pairs end in `keys`/`values` (the pass count is rounded up to an even number,
    /// so the ping-pong through `tmp_*` ends where it started).
    #[allow(
        clippy::too_many_arguments,
        reason = "four buffers of one sort, named apart"
    )]
    pub fn encode(
        &self,
        gpu: &Gpu,
        enc: &mut crate::gpu::submit::Encoder,
        mut timer: Option<&mut GpuTimer>,
        keys: &wgpu::Buffer,
        values: &wgpu::Buffer,
        tmp_keys: &wgpu::Buffer,
        tmp_values: &wgpu::Buffer,
        count: u32,
        key_bits: u32,
    ) -> Result<()> {
        if count <= 1 {
            return Ok(());
        }
        let num_groups = count.div_ceil(BLOCK);
        let table = gpu.storage("radix table", num_groups as u64 * 16 * 4)?;
        let passes = key_bits.div_ceil(BITS_PER_PASS).next_multiple_of(2);
        let max_dim = gpu.limits.max_compute_workgroups_per_dimension;
        for p in 0..passes {
            // A digit's passes visit the keys three times; big sorts take a submission or
            // more per digit (src/gpu/submit.rs).
            gpu.make_room(enc, 3 * count as u64, gpu.caps.bvh_items);
            let params = gpu.uniform(
                "radix params",
                &SortParams {
                    count,
                    shift: p * BITS_PER_PASS,
                    num_groups,
                    pad: 0,
                },
            );
            let (ki, vi, ko, vo) = if p % 2 == 0 {
                (keys, values, tmp_keys, tmp_values)
            } else {
                (tmp_keys, tmp_values, keys, values)
            };
            let bg = self.stage.bind(
                gpu,
                &[
                    ("params", params.as_entire_binding()),
                    ("keys_in", ki.as_entire_binding()),
                    ("values_in", vi.as_entire_binding()),
                    ("keys_out", ko.as_entire_binding()),
                    ("values_out", vo.as_entire_binding()),
                    ("table", table.as_entire_binding()),
                ],
            )?;
            let mut pass = begin_pass(enc, timer.as_deref_mut(), "sort: histogram");
            self.histogram.dispatch(&mut pass, &bg, num_groups, max_dim);
            drop(pass);
            let mut pass = begin_pass(enc, timer.as_deref_mut(), "sort: scan");
            self.scan.dispatch(&mut pass, &bg, 1, max_dim);
            drop(pass);
            let mut pass = begin_pass(enc, timer.as_deref_mut(), "sort: scatter");
            self.scatter.dispatch(&mut pass, &bg, num_groups, max_dim);
        }
        Ok(())
    }
}
