//! How much memory the adapter can hold, as far as wgpu lets gpurad know, for the solve's
//! memory preflight (src/solve/budget.rs).
//!
//! What wgpu 30 tells: `Adapter::limits` gives per-buffer and per-binding sizes only, and
//! `Device::generate_allocator_report` what gpurad holds now, not what the device has. The
//! device's memory heaps come from Vulkan (`vkGetPhysicalDeviceMemoryProperties`) through
//! `Device::as_hal::<wgpu::hal::api::Vulkan>()`, with no new dependency: a read-only query of
//! the physical device, which cannot break wgpu's own bookkeeping. What other processes use
//! of those heaps (VK_EXT_memory_budget) is not reachable without naming `ash` types, so a GPU's
//! figure is its device-local heaps, an upper bound.
//!
//! A CPU adapter (lavapipe, `DeviceType::Cpu`) allocates device memory from system memory:
//! its heap size is a number the driver reports (2 GiB on lavapipe), not a limit it enforces,
//! so the honest limit is what the kernel says is available now (`MemAvailable` in
//! /proc/meminfo).

use super::Gpu;

/// The adapter's memory as gpurad sees it.
#[derive(Debug, Clone)]
pub struct DeviceMemory {
    /// Bytes the solve may use; None where it cannot be known (allocation errors are then
    /// the only check).
    pub bytes: Option<u64>,
    /// Where the number comes from, for messages ("system memory available (MemAvailable)").
    pub source: String,
    /// The figure is what is free now (system memory), so what gpurad already holds is
    /// not to be subtracted from it again.
    pub measured_now: bool,
}

/// What the adapter of `gpu` can hold (see the module's notes).
pub fn device_memory(gpu: &Gpu) -> DeviceMemory {
    if let Ok(v) = std::env::var("GPURAD_DEVICE_MEMORY_MIB")
        && let Ok(mib) = v.trim().parse::<u64>()
    {
        // Tests and users on shared machines: a smaller figure than the adapter's.
        return DeviceMemory {
            bytes: Some(mib << 20),
            source: "GPURAD_DEVICE_MEMORY_MIB".into(),
            measured_now: false,
        };
    }
    if gpu.info.device_type == wgpu::DeviceType::Cpu {
        return match mem_available() {
            Some(b) => DeviceMemory {
                bytes: Some(b),
                source: format!(
                    "{} is a CPU adapter: system memory available (MemAvailable)",
                    gpu.info.name
                ),
                measured_now: true,
            },
            None => DeviceMemory {
                bytes: None,
                source: format!(
                    "{} is a CPU adapter and /proc/meminfo is unreadable",
                    gpu.info.name
                ),
                measured_now: true,
            },
        };
    }
    match vulkan_device_local_bytes(gpu) {
        Some(b) => DeviceMemory {
            bytes: Some(b),
            source: format!(
                "{}: device-local Vulkan memory heaps (what other programs use of them is unknown)",
                gpu.info.name
            ),
            measured_now: false,
        },
        None => DeviceMemory {
            bytes: None,
            source: format!(
                "{} ({:?}) does not report its memory to gpurad",
                gpu.info.name, gpu.info.backend
            ),
            measured_now: false,
        },
    }
}

/// `MemAvailable` of /proc/meminfo, in bytes.
pub fn mem_available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    parse_mem_available(&text)
}

fn parse_mem_available(text: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line
        .trim_start_matches("MemAvailable:")
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kb * 1024)
}

/// The sum of the device-local memory heaps of a Vulkan device; None on other backends.
/// (For a CPU adapter this is the driver's reported figure, which it does not enforce.)
pub fn vulkan_device_local_bytes(gpu: &Gpu) -> Option<u64> {
    if gpu.info.backend != wgpu::Backend::Vulkan {
        return None;
    }
    // SAFETY: the hal device is only read (the physical device's memory properties, an
    // instance-level query with no side effects); nothing is created or destroyed through
    // it, and the guard is dropped before this function returns.
    let hal = unsafe { gpu.device.as_hal::<wgpu::hal::api::Vulkan>() }?;
    let instance = hal.shared_instance().raw_instance();
    // SAFETY: the physical device belongs to this instance (wgpu opened it from there).
    let props =
        unsafe { instance.get_physical_device_memory_properties(hal.raw_physical_device()) };
    const DEVICE_LOCAL: u32 = 0x1; // VK_MEMORY_HEAP_DEVICE_LOCAL_BIT
    let count = (props.memory_heap_count as usize).min(props.memory_heaps.len());
    let total: u64 = props.memory_heaps[..count]
        .iter()
        .filter(|h| h.flags.as_raw() & DEVICE_LOCAL != 0)
        .map(|h| h.size)
        .sum();
    (total > 0).then_some(total)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mem_available_is_parsed_in_bytes() {
        let text = "MemTotal:       24000000 kB\nMemFree:  100 kB\nMemAvailable:   23462084 kB\n";
        assert_eq!(parse_mem_available(text), Some(23462084 * 1024));
        assert_eq!(parse_mem_available("MemTotal: 1 kB\n"), None);
    }
}
