//! GPU timestamps around compute passes, where the adapter offers TIMESTAMP_QUERY; the
//! per-stage GPU times in benchmarks and `--stats`. Without the feature every pass gets no
//! timestamp writes and `read` returns an empty list (callers fall back to wall time).

use super::Gpu;
use crate::Result;

pub struct GpuTimer {
    query_set: Option<wgpu::QuerySet>,
    capacity: u32,
    names: Vec<String>,
}

impl GpuTimer {
    /// Room for `capacity` timed passes.
    pub fn new(gpu: &Gpu, capacity: u32) -> GpuTimer {
        let query_set = gpu.timestamps.then(|| {
            gpu.device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("gpurad pass timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count: capacity * 2,
            })
        });
        GpuTimer {
            query_set,
            capacity,
            names: Vec::new(),
        }
    }

    /// Timestamp writes for the next pass, called `name` (None when out of room or
    /// unsupported).
    pub fn pass(&mut self, name: &str) -> Option<wgpu::ComputePassTimestampWrites<'_>> {
        let qs = self.query_set.as_ref()?;
        let i = self.names.len() as u32;
        if i >= self.capacity {
            return None;
        }
        self.names.push(name.to_string());
        Some(wgpu::ComputePassTimestampWrites {
            query_set: qs,
            beginning_of_pass_write_index: Some(2 * i),
            end_of_pass_write_index: Some(2 * i + 1),
        })
    }

    /// A compute pass with this timer's timestamps (when available).
    pub fn begin(
        &mut self,
        enc: &mut wgpu::CommandEncoder,
        name: &str,
    ) -> wgpu::ComputePass<'static> {
        let tw = self.pass(name);
        enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(name),
            timestamp_writes: tw,
        })
        .forget_lifetime()
    }

    /// Milliseconds per timed pass, summed by name, in first-seen order. Submits a resolve
    /// and waits: call after the timed work was submitted.
    pub fn read(&self, gpu: &Gpu) -> Result<Vec<(String, f64)>> {
        let Some(ticks) = self.ticks(gpu)? else {
            return Ok(Vec::new());
        };
        let period = gpu.queue.get_timestamp_period() as f64;
        let mut out: Vec<(String, f64)> = Vec::new();
        for (i, name) in self.names.iter().enumerate() {
            let ms = ticks[2 * i + 1].saturating_sub(ticks[2 * i]) as f64 * period / 1e6;
            match out.iter_mut().find(|(n, _)| n == name) {
                Some(e) => e.1 += ms,
                None => out.push((name.clone(), ms)),
            }
        }
        Ok(out)
    }

    /// Milliseconds from the first timed pass's start to the last one's end (None without
    /// timestamps or passes): the GPU time of work whose passes overlap (lavapipe runs
    /// passes concurrently, so the per-pass times of [`GpuTimer::read`] can sum to more).
    /// Submits a resolve and waits, as `read` does.
    pub fn span_ms(&self, gpu: &Gpu) -> Result<Option<f64>> {
        let Some(ticks) = self.ticks(gpu)? else {
            return Ok(None);
        };
        let first = ticks.iter().step_by(2).copied().min().unwrap_or(0);
        let last = ticks.iter().skip(1).step_by(2).copied().max().unwrap_or(0);
        let period = gpu.queue.get_timestamp_period() as f64;
        Ok(Some(last.saturating_sub(first) as f64 * period / 1e6))
    }

    /// The raw begin/end ticks of every timed pass (None without timestamps or passes).
    fn ticks(&self, gpu: &Gpu) -> Result<Option<Vec<u64>>> {
        let Some(qs) = &self.query_set else {
            return Ok(None);
        };
        let n = self.names.len() as u32;
        if n == 0 {
            return Ok(None);
        }
        let bytes = n as u64 * 16;
        let resolve = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("timestamp resolve"),
            size: bytes,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let mut enc = gpu.encoder("timestamp resolve");
        enc.resolve_query_set(qs, 0..2 * n, &resolve, 0);
        gpu.submit(enc);
        Ok(Some(gpu.read(&resolve, 2 * n as usize)?))
    }
}

/// A compute pass named `name`, timed by `timer` when one is given.
pub fn begin_pass(
    enc: &mut wgpu::CommandEncoder,
    timer: Option<&mut GpuTimer>,
    name: &str,
) -> wgpu::ComputePass<'static> {
    match timer {
        Some(t) => t.begin(enc, name),
        None => enc
            .begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(name),
                timestamp_writes: None,
            })
            .forget_lifetime(),
    }
}
