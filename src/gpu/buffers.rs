//! Buffer helpers: labelled creation with a size check against the device's limits, uploads
//! and blocking readbacks (readbacks are for output, statistics and tests only).

use super::Gpu;
use crate::{Error, Result};

const MIB: f64 = 1024.0 * 1024.0;

impl Gpu {
    /// Refuse a buffer the device cannot hold, naming it and both sizes.
    pub fn check_size(&self, label: &str, bytes: u64, as_binding: bool) -> Result<()> {
        let limit = if as_binding {
            self.max_binding_bytes()
        } else {
            self.limits.max_buffer_size
        };
        if bytes > limit {
            return Err(Error::Limits(format!(
                "{label} needs {:.1} MiB, the adapter allows {:.1} MiB per {} ({})",
                bytes as f64 / MIB,
                limit as f64 / MIB,
                if as_binding {
                    "storage binding"
                } else {
                    "buffer"
                },
                self.info.name
            )));
        }
        Ok(())
    }

    /// A storage buffer of `bytes` (at least 16, so empty inputs still bind), bound whole,
    /// so it must fit one binding.
    pub fn storage(&self, label: &str, bytes: u64) -> Result<wgpu::Buffer> {
        self.storage_buffer(label, bytes, true)
    }

    /// A storage buffer that may exceed one binding: stages bind it by ranges (batches of
    /// rays, hits). Limited by the device's largest buffer.
    pub fn storage_unbound(&self, label: &str, bytes: u64) -> Result<wgpu::Buffer> {
        self.storage_buffer(label, bytes, false)
    }

    fn storage_buffer(&self, label: &str, bytes: u64, as_binding: bool) -> Result<wgpu::Buffer> {
        let bytes = bytes.max(16).next_multiple_of(4);
        self.check_size(label, bytes, as_binding)?;
        self.allocating(label, bytes, None)
    }

    /// Create a storage buffer of `bytes` (holding `contents`, copied through a mapping
    /// at creation, where given) in an out-of-memory error scope, so an allocation the
    /// device cannot satisfy is an `Err` naming the buffer at once rather than an invalid
    /// buffer found later; on a lost device, the loss.
    fn allocating(&self, label: &str, bytes: u64, contents: Option<&[u8]>) -> Result<wgpu::Buffer> {
        self.check_lost()?;
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let buffer = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: bytes,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: contents.is_some(),
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::OutOfMemory(format!(
                "allocating {label} ({:.1} MiB): the device is out of memory{}; \
                 use fewer --centroids, --rays or pixels",
                bytes as f64 / MIB,
                match e {
                    wgpu::Error::OutOfMemory { .. } => String::new(),
                    e => format!(" ({e})"),
                }
            )));
        }
        if let Some(data) = contents {
            // wgpu's `create_buffer_init` panics where this mapping fails (an invalid buffer
            // of a lost device): here it is an error, with the loss named when it is one.
            match buffer.get_mapped_range_mut(..) {
                Ok(mut range) => range.slice(..data.len()).copy_from_slice(data),
                Err(e) => {
                    // wgpu tells of a loss once the queue is drained: wait for that.
                    let _ = self.wait();
                    self.check_lost()?;
                    return Err(Error::Gpu(format!("allocating {label}: {e}")));
                }
            }
            buffer.unmap();
        }
        Ok(buffer)
    }

    /// A storage buffer holding `data` (padded to 16 bytes when empty).
    pub fn storage_init<T: bytemuck::Pod>(&self, label: &str, data: &[T]) -> Result<wgpu::Buffer> {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        if bytes.len() < 16 || !bytes.len().is_multiple_of(4) {
            let buf = self.storage(label, bytes.len() as u64)?;
            if !bytes.is_empty() {
                let mut padded = bytes.to_vec();
                padded.resize(bytes.len().next_multiple_of(4), 0);
                self.queue.write_buffer(&buf, 0, &padded);
            }
            return Ok(buf);
        }
        self.check_size(label, bytes.len() as u64, true)?;
        self.allocating(label, bytes.len() as u64, Some(bytes))
    }

    /// A buffer of indirect dispatch sizes holding `data`, which compute passes may also
    /// write as storage (to zero or resize the dispatches they gate).
    pub fn indirect_init<T: bytemuck::Pod>(&self, label: &str, data: &[T]) -> wgpu::Buffer {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        let buffer = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: (bytes.len() as u64).next_multiple_of(wgpu::COPY_BUFFER_ALIGNMENT),
            // COPY_SRC: tests read dispatch sizes back.
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::INDIRECT
                | wgpu::BufferUsages::COPY_DST
                | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        self.queue.write_buffer(&buffer, 0, bytes);
        buffer
    }

    /// A uniform buffer holding one `T`.
    /// Written through the queue rather than mapped at creation: on a lost device the
    /// buffer is invalid and mapping it would panic inside wgpu; the loss is then reported
    /// by the next wait.
    pub fn uniform<T: bytemuck::Pod>(&self, label: &str, value: &T) -> wgpu::Buffer {
        self.uniform_with(label, value, wgpu::BufferUsages::empty())
    }

    /// [`uniform`](Self::uniform) that a compute pass may also write as storage and tests
    /// read back (the BVH's info, whose grid the quantize pass fills in).
    pub fn uniform_writable<T: bytemuck::Pod>(&self, label: &str, value: &T) -> wgpu::Buffer {
        self.uniform_with(
            label,
            value,
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        )
    }

    fn uniform_with<T: bytemuck::Pod>(
        &self,
        label: &str,
        value: &T,
        extra: wgpu::BufferUsages,
    ) -> wgpu::Buffer {
        let bytes = bytemuck::bytes_of(value);
        let buffer = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: (bytes.len() as u64).next_multiple_of(wgpu::COPY_BUFFER_ALIGNMENT),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST | extra,
            mapped_at_creation: false,
        });
        if (bytes.len() as u64).is_multiple_of(wgpu::COPY_BUFFER_ALIGNMENT) {
            self.queue.write_buffer(&buffer, 0, bytes);
        } else {
            let mut padded = bytes.to_vec();
            padded.resize(bytes.len().next_multiple_of(4), 0);
            self.queue.write_buffer(&buffer, 0, &padded);
        }
        buffer
    }

    /// Copy `bytes` bytes of `buf` from `offset` back to the host (blocking).
    #[track_caller]
    pub fn read_bytes(&self, buf: &wgpu::Buffer, offset: u64, bytes: u64) -> Result<Vec<u8>> {
        if bytes == 0 {
            return Ok(Vec::new());
        }
        log::debug!(
            "readback: {bytes} bytes at {}",
            std::panic::Location::caller()
        );
        let mut enc = self.encoder("readback");
        let staged = self.stage_read(&mut enc, buf, offset, bytes);
        let index = self.submit(enc);
        staged.map(index).wait(self)
    }

    /// Record a copy of `bytes` bytes of `buf` from `offset` into `enc`, to read once the
    /// encoder is submitted ([`StagedRead::map`]): the host can queue more work before it
    /// waits for this part.
    pub fn stage_read(
        &self,
        enc: &mut wgpu::CommandEncoder,
        buf: &wgpu::Buffer,
        offset: u64,
        bytes: u64,
    ) -> StagedRead {
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback staging"),
            size: bytes.max(wgpu::COPY_BUFFER_ALIGNMENT),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        if bytes > 0 {
            enc.copy_buffer_to_buffer(buf, offset, &staging, 0, bytes);
        }
        StagedRead {
            staging,
            bytes,
            source: format!("{buf:?}"),
        }
    }

    /// Read `count` elements of `T` from the start of `buf`.
    #[track_caller]
    pub fn read<T: bytemuck::Pod>(&self, buf: &wgpu::Buffer, count: usize) -> Result<Vec<T>> {
        let bytes = self.read_bytes(buf, 0, (count * std::mem::size_of::<T>()) as u64)?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }
}

/// A readback recorded by [`Gpu::stage_read`], not yet submitted.
pub struct StagedRead {
    staging: wgpu::Buffer,
    bytes: u64,
    source: String,
}

impl StagedRead {
    /// Ask for the data once `index` (the submission that holds the copy) completes.
    pub fn map(self, index: wgpu::SubmissionIndex) -> PendingRead {
        let (tx, rx) = flume::bounded(1);
        self.staging
            .slice(..)
            .map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send(r);
            });
        PendingRead {
            staged: self,
            index,
            rx,
        }
    }
}

/// A readback whose submission is queued: [`PendingRead::wait`] blocks until that
/// submission (not the work queued after it) completes.
pub struct PendingRead {
    staged: StagedRead,
    index: wgpu::SubmissionIndex,
    rx: flume::Receiver<std::result::Result<(), wgpu::BufferAsyncError>>,
}

impl PendingRead {
    pub fn wait(self, gpu: &Gpu) -> Result<Vec<u8>> {
        let s = &self.staged;
        gpu.wait_for(Some(self.index))?;
        self.rx
            .recv()
            .map_err(|_| Error::Gpu("readback callback was dropped".into()))?
            .map_err(|e| Error::Gpu(format!("mapping {} for readback: {e}", s.source)))?;
        let data = s
            .staging
            .slice(..)
            .get_mapped_range()
            .map_err(|e| Error::Gpu(format!("reading mapped {}: {e}", s.source)))?
            [..s.bytes as usize]
            .to_vec();
        s.staging.unmap();
        Ok(data)
    }
}
