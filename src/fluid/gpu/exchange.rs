//! Transfers between host and GPU through mapped buffers, allocated once and reused: the staging
//! area the CPU writes links into (and, later, node changes), the read-back of link forces, and a
//! download buffer for fields and populations. Nothing here is allocated per step; buffers grow only
//! when a longer link list or a larger read arrives.

use super::adapter::GpuDevice;
use crate::fluid::{FluidError, Link, LinkForce};

/// Maps `slice` and blocks until the map completes.
pub fn map_blocking(
    gpu: &GpuDevice,
    slice: wgpu::BufferSlice<'_>,
    mode: wgpu::MapMode,
) -> Result<(), FluidError> {
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(mode, move |r| {
        let _ = tx.send(r);
    });
    gpu.wait()?;
    rx.recv()
        .map_err(|_| FluidError::Gpu("the buffer map callback never ran".into()))?
        .map_err(|e| FluidError::Gpu(format!("mapping a staging buffer failed: {e}")))
}

/// The link list on the GPU and its two staging areas.
pub struct LinkExchange {
    /// Links the kernel reads (STORAGE | COPY_DST).
    pub links: wgpu::Buffer,
    /// One force per link, written by the kernel (STORAGE | COPY_SRC).
    pub forces: wgpu::Buffer,
    /// CPU-written staging area for links (MAP_WRITE | COPY_SRC).
    upload: wgpu::Buffer,
    /// Read-back of the forces (MAP_READ | COPY_DST).
    download: wgpu::Buffer,
    capacity: usize,
    count: usize,
}

const LINK_BYTES: u64 = std::mem::size_of::<Link>() as u64;
const FORCE_BYTES: u64 = std::mem::size_of::<LinkForce>() as u64;

impl LinkExchange {
    pub fn new(device: &wgpu::Device, capacity: usize) -> Self {
        let capacity = capacity.max(1);
        let buf = |label: &str, size: u64, usage: wgpu::BufferUsages| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage,
                mapped_at_creation: false,
            })
        };
        use wgpu::BufferUsages as U;
        let n = capacity as u64;
        Self {
            links: buf("links", n * LINK_BYTES, U::STORAGE | U::COPY_DST),
            forces: buf("link forces", n * FORCE_BYTES, U::STORAGE | U::COPY_SRC),
            upload: buf("link upload", n * LINK_BYTES, U::MAP_WRITE | U::COPY_SRC),
            download: buf(
                "link force download",
                n * FORCE_BYTES,
                U::MAP_READ | U::COPY_DST,
            ),
            capacity,
            count: 0,
        }
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    pub fn count(&self) -> usize {
        self.count
    }

    /// Writes the links through the staging area; the caller has checked `links.len() <= capacity`.
    pub fn upload(&mut self, gpu: &GpuDevice, links: &[Link]) -> Result<(), FluidError> {
        assert!(
            links.len() <= self.capacity,
            "the link buffers should have been grown first"
        );
        self.count = links.len();
        if links.is_empty() {
            return Ok(());
        }
        let bytes = links.len() as u64 * LINK_BYTES;
        let slice = self.upload.slice(..bytes);
        map_blocking(gpu, slice, wgpu::MapMode::Write)?;
        {
            let mut view = slice
                .get_mapped_range_mut()
                .map_err(|e| FluidError::Gpu(format!("link staging area is not mapped: {e}")))?;
            view.copy_from_slice(bytemuck::cast_slice(links));
        }
        self.upload.unmap();
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(&self.upload, 0, &self.links, 0, bytes);
        gpu.queue.submit([enc.finish()]);
        gpu.check()
    }

    /// Reads the forces of the last step back, in link order.
    pub fn download(&self, gpu: &GpuDevice, out: &mut Vec<[f64; 3]>) -> Result<(), FluidError> {
        out.clear();
        if self.count == 0 {
            return Ok(());
        }
        let bytes = self.count as u64 * FORCE_BYTES;
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(&self.forces, 0, &self.download, 0, bytes);
        gpu.queue.submit([enc.finish()]);
        let slice = self.download.slice(..bytes);
        map_blocking(gpu, slice, wgpu::MapMode::Read)?;
        {
            let view = slice
                .get_mapped_range()
                .map_err(|e| FluidError::Gpu(format!("force read-back is not mapped: {e}")))?;
            let forces: &[LinkForce] = bytemuck::cast_slice(&view);
            out.extend(
                forces
                    .iter()
                    .map(|f| [f[0] as f64, f[1] as f64, f[2] as f64]),
            );
        }
        self.download.unmap();
        Ok(())
    }
}

/// A reusable MAP_READ buffer for fields and populations, grown on demand.
#[derive(Default)]
pub struct Download {
    buffer: Option<wgpu::Buffer>,
}

impl Download {
    /// The staging buffer, grown first to at least `total` bytes if it is smaller.
    pub fn buffer(&mut self, device: &wgpu::Device, total: u64) -> &wgpu::Buffer {
        if self.buffer.as_ref().is_none_or(|b| b.size() < total) {
            self.buffer = Some(device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("download"),
                size: total,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }));
        }
        self.buffer
            .as_ref()
            .expect("the download buffer was just created")
    }

    /// Maps the first `bytes`, hands them to `read` as f32, and unmaps.
    pub fn read(
        &self,
        gpu: &GpuDevice,
        bytes: u64,
        read: impl FnOnce(&[f32]),
    ) -> Result<(), FluidError> {
        let buffer = self
            .buffer
            .as_ref()
            .expect("a copy into the download buffer should precede the read");
        let slice = buffer.slice(..bytes);
        map_blocking(gpu, slice, wgpu::MapMode::Read)?;
        {
            let view = slice
                .get_mapped_range()
                .map_err(|e| FluidError::Gpu(format!("download is not mapped: {e}")))?;
            read(bytemuck::cast_slice(&view));
        }
        buffer.unmap();
        Ok(())
    }
}
