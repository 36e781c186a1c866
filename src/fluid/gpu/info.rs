//! What a [`GpuFluid`] runs on and how it is laid out, and the settings it takes between steps.

use super::{AdapterSummary, GpuDevice, GpuFluid, PopulationLayout, workgroup};
use crate::fluid::{FluidError, Relaxation};

impl GpuFluid {
    /// The adapter this backend runs on (name, backend, driver), e.g. for HDF5 attributes.
    pub fn adapter_info(&self) -> &AdapterSummary {
        self.gpu.adapter()
    }

    /// The device this backend runs on.
    pub fn device(&self) -> &GpuDevice {
        &self.gpu
    }

    /// Gives the device back, so that another lattice can be built on it without reopening it.
    pub fn into_device(self) -> GpuDevice {
        self.gpu
    }

    /// How the populations are split over storage buffers.
    pub fn layout(&self) -> &PopulationLayout {
        &self.layout
    }

    pub fn solid(&self) -> &[bool] {
        &self.solid
    }

    /// Threads per workgroup of the stream-collide kernel.
    pub fn stream_workgroup(&self) -> u32 {
        self.kernels.stream_workgroup
    }

    /// Runs the stream-collide kernel in workgroups of `size` threads from now on, a size checked
    /// against the device's limits (`workgroup::check`). The results are those of any other size.
    pub fn set_stream_workgroup(&mut self, size: u32) -> Result<(), FluidError> {
        workgroup::check(size, &self.gpu.limits)
            .map_err(|e| FluidError::Gpu(format!("{e} on {}", self.gpu.adapter.name)))?;
        if size != self.kernels.stream_workgroup {
            self.rebuild_stream_collide(self.fluctuations.is_some(), size);
        }
        self.gpu.check()
    }

    pub fn relaxation(&self) -> Relaxation {
        self.relaxation
    }
}
