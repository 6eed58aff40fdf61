//! Recording and submitting command buffers: every submission of gpurad goes through
//! [`Gpu::encoder`] and [`Gpu::submit`], so each has a label and can be timed.
//!
//! Why time submissions: a display GPU's watchdog resets the device when one submission
//! runs for more than a second or two (Windows' TDR default is 2 s), so no single submission
//! may be long (RELIABILITY.md "Watchdog-sized submissions"). With
//! [`Gpu::time_submissions`] on, [`Gpu::submit`] waits for each submission before returning
//! and records how long it took, with the queue otherwise idle; `gpurad --time-submissions`
//! reports the longest per label. The waits serialise host and device, so this is a
//! measuring mode, off by default.

use super::Gpu;
use serde::Serialize;
use std::time::{Duration, Instant};

/// How much work one submission may carry, per kind of work (more only where a single
/// indivisible piece is larger: one band of R, 64 rows of gather rays). The defaults are
/// sized so that lavapipe on 2 cores finishes each piece in about a second at most
/// (RELIABILITY.md "Watchdog-sized submissions" has the measured times). A GPU should be
/// many times faster, so its watchdog never sees a long submission; that is not measured
/// here (no GPU was available). What the caps guarantee is that no submission grows with
/// the scene. Results do not depend on the caps: each piece is work the GPU would do the
/// same way in one submission (tests/submissions.rs runs with the smallest caps).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SubmissionCaps {
    /// Bytes of stored transfer R the iteration reads (src/solve/jacobi.rs); lavapipe reads
    /// about 350 MB/s, so 128 MiB is about 0.4 s.
    pub transfer_bytes: u64,
    /// Gather rays traced and evaluated in the basis (src/solve/transfer.rs); lavapipe
    /// evaluates about 250,000 a second at 50,000 elements.
    pub gather_rays: u64,
    /// Sites whose radii one dispatch searches for (src/solve/radii.rs).
    pub sites: u32,
    /// Pixels of one render sample per submission of its camera hits and pixel sites, and
    /// of its basis walk (src/solve/render.rs).
    pub pixels: u32,
    /// Shadow rays to the emitters (src/solve/nee.rs); lavapipe traces about 1.8 million a
    /// second into the Cornell box.
    pub shadow_rays: u64,
    /// Triangles or clusters the BVH builder's passes visit, summed over one submission's
    /// passes (src/bvh/build.rs, sort.rs and ploc.rs; at least one pass).
    pub bvh_items: u64,
}

impl SubmissionCaps {
    pub const fn default_caps() -> SubmissionCaps {
        SubmissionCaps {
            transfer_bytes: 128 << 20,
            gather_rays: 1 << 19,
            sites: 1 << 16,
            pixels: 1 << 17,
            shadow_rays: 1 << 19,
            bvh_items: 1 << 21,
        }
    }

    /// The smallest pieces each stage can split into, for tests of the splitting.
    /// The ranges of an image's `pixels` that one submission of a render's per-pixel passes
    /// covers, `pixels` of these caps each: the render's pieces (src/solve/render.rs) and
    /// the emitters' span's (src/trace.rs `CameraTiles::pieces`), which must be the same.
    pub fn pixel_ranges(&self, pixels: u32) -> impl Iterator<Item = (u32, u32)> + use<> {
        ranges(pixels, self.pixels as u64)
    }

    pub const fn tiny() -> SubmissionCaps {
        SubmissionCaps {
            transfer_bytes: 1,
            gather_rays: 1,
            sites: 64,
            pixels: 64,
            shadow_rays: 1,
            bvh_items: 1,
        }
    }
}

impl Default for SubmissionCaps {
    fn default() -> Self {
        SubmissionCaps::default_caps()
    }
}

/// A command encoder with the label it was made with, which [`Gpu::submit`] files its
/// time under. Derefs to the wgpu encoder, so passes and copies are recorded as usual.
pub struct Encoder {
    inner: wgpu::CommandEncoder,
    label: String,
    /// The work recorded so far, in the unit of [`Gpu::make_room`]'s caller.
    work: u64,
}

impl std::ops::Deref for Encoder {
    type Target = wgpu::CommandEncoder;
    fn deref(&self) -> &wgpu::CommandEncoder {
        &self.inner
    }
}

impl std::ops::DerefMut for Encoder {
    fn deref_mut(&mut self) -> &mut wgpu::CommandEncoder {
        &mut self.inner
    }
}

/// The timed submissions of one label.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SubmissionStat {
    pub label: String,
    pub count: u32,
    /// The longest one, in ms.
    pub max_ms: f64,
    pub total_ms: f64,
}

/// Every submission timed so far, in order: (label, ms).
pub(super) type SubmissionLog = std::sync::Arc<std::sync::Mutex<Option<Vec<(String, f64)>>>>;

/// Query pairs the stage clock holds: wgpu's most queries in one set, two a submission. A
/// stage with more submissions than this reports no GPU time.
const CLOCK_PAIRS: u32 = 2048;

/// The stage clock (`Gpu::time_stages`): a timestamp at the start and at the end of each
/// command buffer, so the sum over a stage's submissions is the time the device spent on
/// them, idle gaps between them left out.
pub(crate) struct StageClock {
    set: wgpu::QuerySet,
    /// Queries written since the last reading.
    used: u32,
    /// A submission found the set full since the last reading.
    full: bool,
}

pub(crate) type StageClockSlot = std::sync::Arc<std::sync::Mutex<Option<StageClock>>>;

impl Gpu {
    /// A labelled encoder (the label names it in wgpu's errors and in submission times).
    pub fn encoder(&self, label: &str) -> Encoder {
        Encoder {
            inner: self
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) }),
            label: label.to_string(),
            work: 0,
        }
    }

    /// Before recording `work` more into `enc` (items a pass visits): if what `enc` holds
    /// already and `work` together pass `cap`, submit what it holds and go on in a fresh
    /// encoder of the same label. A pass larger than `cap` alone still gets a submission of
    /// its own.
    pub fn make_room(&self, enc: &mut Encoder, work: u64, cap: u64) {
        if enc.work > 0 && enc.work.saturating_add(work) > cap {
            let fresh = self.encoder(&enc.label);
            self.submit(std::mem::replace(enc, fresh));
        }
        enc.work = enc.work.saturating_add(work);
    }

    /// Submit what `enc` recorded. When submissions are timed, wait for it and record its
    /// time (a failed wait is left for the caller's next [`Gpu::wait`] to report).
    pub fn submit(&self, enc: Encoder) -> wgpu::SubmissionIndex {
        let Encoder {
            mut inner, label, ..
        } = enc;
        let timing = self.submissions.lock().is_ok_and(|s| s.is_some());
        let start = Instant::now();
        // With the stage clock on, a timestamp just before the command buffer (in one of its
        // own, submitted with it) and one at its end: every pair taken is written.
        let mut before = None;
        if let Ok(mut slot) = self.stage_clock.lock()
            && let Some(c) = slot.as_mut()
        {
            if c.used + 2 <= 2 * CLOCK_PAIRS {
                let mut b = self
                    .device
                    .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                        label: Some("stage clock start"),
                    });
                b.write_timestamp(&c.set, c.used);
                inner.write_timestamp(&c.set, c.used + 1);
                c.used += 2;
                before = Some(b.finish());
            } else {
                c.full = true;
            }
        }
        let index = self
            .queue
            .submit(before.into_iter().chain([inner.finish()]));
        if timing {
            // A raw poll, not `wait_for`: that takes the pending wgpu error, which must stay
            // for the caller's own wait to report.
            let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                self.device.poll(wgpu::PollType::Wait {
                    submission_index: Some(index.clone()),
                    timeout: Some(Duration::from_secs(60)),
                })
            }));
            let ms = start.elapsed().as_secs_f64() * 1e3;
            if let Ok(mut log) = self.submissions.lock()
                && let Some(log) = log.as_mut()
            {
                log.push((label, ms));
            }
        }
        index
    }

    /// From now on, time every submission (see the module comment); clears earlier times.
    pub fn time_submissions(&self) {
        if let Ok(mut log) = self.submissions.lock() {
            *log = Some(Vec::new());
        }
    }

    /// From now on, record each submission's GPU time (the adapter must allow timestamps
    /// inside command encoders; otherwise nothing is recorded), for [`Gpu::stage_gpu_ms`].
    pub fn time_stages(&self) {
        let features = self.device.features();
        if !features.contains(wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS) {
            return;
        }
        let set = self.device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("stage clock"),
            ty: wgpu::QueryType::Timestamp,
            count: 2 * CLOCK_PAIRS,
        });
        if let Ok(mut slot) = self.stage_clock.lock() {
            *slot = Some(StageClock {
                set,
                used: 0,
                full: false,
            });
        }
    }

    /// The GPU time, in ms, of the submissions since the last call (or since
    /// [`Gpu::time_stages`]), once they have completed: the sum of each command buffer's
    /// end timestamp less its start. None when stages are not timed, or more were submitted
    /// than the clock holds. Reads the timestamps back (a wait), untimed itself.
    pub fn stage_gpu_ms(&self) -> crate::Result<Option<f64>> {
        // Out of its slot while it is read, so that the readback's own encoders are not
        // timed.
        let Some(mut c) = self.stage_clock.lock().ok().and_then(|mut s| s.take()) else {
            return Ok(None);
        };
        let result = (|| -> crate::Result<Option<f64>> {
            if c.full {
                return Ok(None);
            }
            if c.used == 0 {
                return Ok(Some(0.0));
            }
            let resolve = self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("stage clock resolve"),
                size: c.used as u64 * 8,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            let mut enc = self.encoder("stage clock resolve");
            enc.resolve_query_set(&c.set, 0..c.used, &resolve, 0);
            self.submit(enc);
            let ticks: Vec<u64> = self.read(&resolve, c.used as usize)?;
            let period = self.queue.get_timestamp_period() as f64;
            let ticks_sum: u64 = ticks
                .chunks_exact(2)
                .map(|p| p[1].saturating_sub(p[0]))
                .sum();
            Ok(Some(ticks_sum as f64 * period / 1e6))
        })();
        c.used = 0;
        c.full = false;
        if let Ok(mut slot) = self.stage_clock.lock() {
            *slot = Some(c);
        }
        result
    }

    /// The submissions timed since [`Gpu::time_submissions`], summed per label, the longest
    /// first; None when they are not timed.
    pub fn submission_times(&self) -> Option<Vec<SubmissionStat>> {
        let log = self.submissions.lock().ok()?;
        Some(summarize(log.as_ref()?))
    }
}

/// `0..count` in consecutive ranges `(first, len)` of at most `cap` (rounded down to a
/// multiple of the 64-wide workgroups, and at least 64), for a stage that dispatches a
/// range per submission; none when `count` is 0.
pub fn ranges(count: u32, cap: u64) -> impl Iterator<Item = (u32, u32)> {
    ranges_aligned(count, cap, 64)
}

/// [`ranges`] with every range starting at a multiple of `align` > 0 (the cap rounded down
/// to a multiple of it, and at least `align`), for passes that work in blocks (the PLOC
/// scans' 4,096 clusters).
pub fn ranges_aligned(count: u32, cap: u64, align: u32) -> impl Iterator<Item = (u32, u32)> {
    let step = (cap.clamp(align as u64, 1 << 31) as u32) / align * align;
    (0..count.div_ceil(step)).map(move |k| {
        let first = k * step;
        (first, step.min(count - first))
    })
}

/// Per-label count, longest and total of `log`, sorted by the longest (then by label).
pub fn summarize(log: &[(String, f64)]) -> Vec<SubmissionStat> {
    let mut stats: Vec<SubmissionStat> = Vec::new();
    for (label, ms) in log {
        match stats.iter_mut().find(|s| &s.label == label) {
            Some(s) => {
                s.count += 1;
                s.max_ms = s.max_ms.max(*ms);
                s.total_ms += ms;
            }
            None => stats.push(SubmissionStat {
                label: label.clone(),
                count: 1,
                max_ms: *ms,
                total_ms: *ms,
            }),
        }
    }
    stats.sort_by(|a, b| b.max_ms.total_cmp(&a.max_ms).then(a.label.cmp(&b.label)));
    stats
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_cover_the_count_in_workgroup_multiples() {
        let r: Vec<(u32, u32)> = ranges(300, 100).collect();
        assert_eq!(r, [(0, 64), (64, 64), (128, 64), (192, 64), (256, 44)]);
        let r: Vec<(u32, u32)> = ranges_aligned(10_000, 9_000, 4096).collect();
        assert_eq!(r, [(0, 8192), (8192, 1808)]);
        let r: Vec<(u32, u32)> = ranges_aligned(5000, 1, 4096).collect();
        assert_eq!(r, [(0, 4096), (4096, 904)]);
        assert_eq!(ranges(300, 1000).collect::<Vec<_>>(), [(0, 300)]);
        assert_eq!(ranges(128, 1).collect::<Vec<_>>(), [(0, 64), (64, 64)]);
        assert_eq!(ranges(0, 64).count(), 0);
        assert_eq!(
            ranges(u32::MAX, u64::MAX)
                .map(|(_, n)| n as u64)
                .sum::<u64>(),
            u32::MAX as u64
        );
    }

    #[test]
    fn summarize_counts_sums_and_orders_by_the_longest() {
        let log: Vec<(String, f64)> = [("a", 1.0), ("b", 5.0), ("a", 3.0), ("c", 5.0)]
            .iter()
            .map(|(l, t)| (l.to_string(), *t))
            .collect();
        let s = summarize(&log);
        let got: Vec<(&str, u32, f64, f64)> = s
            .iter()
            .map(|s| (s.label.as_str(), s.count, s.max_ms, s.total_ms))
            .collect();
        assert_eq!(
            got,
            [("b", 1, 5.0, 5.0), ("c", 1, 5.0, 5.0), ("a", 2, 3.0, 4.0)]
        );
        assert!(summarize(&[]).is_empty());
    }
}
