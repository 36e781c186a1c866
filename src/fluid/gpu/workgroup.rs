//! The workgroup size of the stream-collide kernel, the one kernel whose grouping matters for
//! speed (every other kernel keeps `codegen::WORKGROUP_SIZE`).
//!
//! A cell's update reads and writes the same values whatever workgroup its thread falls in, so the
//! size changes no result (`tests/gpu_workgroup.rs` holds every size to the default bit for
//! bit); it changes how the adapter schedules the threads and how their loads coalesce. The size
//! comes from the scene (`fluid.workgroup`), or else from [`default_for`], the table of what was
//! measured per kind of adapter; `ciliasim bench --workgroup` measures it on any adapter.

use super::adapter::AdapterSummary;

/// The sizes `bench --workgroup` tries when given none, and the range a scene may ask for.
pub const CANDIDATES: [u32; 4] = [32, 64, 128, 256];

/// The largest size a scene may ask for: the most invocations per workgroup any adapter offers
/// (Vulkan and D3D12 devices top out at 1024); the adapter's own limit is checked when it opens.
pub const MAX: u32 = 1024;

/// The smallest size a scene may ask for: one warp of an NVIDIA GPU, half an AMD wavefront; a
/// smaller group leaves lanes of the hardware's SIMD width idle.
pub const MIN: u32 = 32;

/// The largest size the adapter runs: its limits on invocations per workgroup and on the x size.
pub fn limit(limits: &wgpu::Limits) -> u32 {
    limits
        .max_compute_invocations_per_workgroup
        .min(limits.max_compute_workgroup_size_x)
}

/// Whether the adapter with `limits` can run stream-collide in workgroups of `size`: a power of
/// two from [`MIN`] to [`limit`]. The error says what is allowed.
pub fn check(size: u32, limits: &wgpu::Limits) -> Result<(), String> {
    let max = limit(limits);
    if size.is_power_of_two() && (MIN..=max).contains(&size) {
        Ok(())
    } else {
        Err(format!(
            "a stream-collide workgroup of {size} threads: the size must be a power of two from \
             {MIN} to {max} (this adapter's limit)"
        ))
    }
}

/// The size used when the scene names none, by kind of adapter, from `ciliasim bench
/// --workgroup` (README, "GPU workgroup size"). On lavapipe (2 cores, 64^3 and 96^3, BGK and
/// Ladd, two rounds) no size from 32 to 256 stood out of the run-to-run spread (9 to 22 MLUPS
/// for every size), so it keeps 64. No hardware GPU has been measured yet: they keep 64, the
/// size the kernels were written and checked with, until `tools/gpu-check` has run on one.
pub fn default_for(adapter: &AdapterSummary) -> u32 {
    if adapter.software { SOFTWARE } else { HARDWARE }
}

/// Software adapters (lavapipe).
const SOFTWARE: u32 = 64;
/// Hardware GPUs, until measured.
const HARDWARE: u32 = 64;

#[cfg(test)]
mod tests {
    use super::*;

    /// Sizes off the powers of two, below the minimum or over the adapter's limit are refused,
    /// and the message names the range; the candidates fit the default limits of every adapter.
    #[test]
    fn sizes_are_checked_against_the_adapter() {
        let limits = wgpu::Limits::default();
        for size in CANDIDATES {
            assert!(check(size, &limits).is_ok(), "{size}");
        }
        for size in [0, 1, 16, 31, 48, 100, 2048, u32::MAX] {
            let e = check(size, &limits).unwrap_err();
            assert!(e.contains("power of two from 32 to 256"), "{size}: {e}");
        }
    }
}
