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
        self.read_bytes(gpu, bytes, |v| read(bytemuck::cast_slice(v)))
    }

    /// [`Download::read`] of the raw bytes.
    pub fn read_bytes(
        &self,
        gpu: &GpuDevice,
        bytes: u64,
        read: impl FnOnce(&[u8]),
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
            read(&view);
        }
        buffer.unmap();
        Ok(())
    }
}

/// The moving boundary's buffers on the device and the transfers that feed them, reused from step
/// to step (nothing is allocated per step once the capacities fit).
///
/// Uploads go through a ring of staging buffers that are mapped for writing while the GPU works
/// (wgpu's StagingBelt pattern): a step writes its counts, links and node changes into a slot that
/// is already mapped, unmaps it, and the step's own command buffer copies them to the device; the
/// slot is re-mapped asynchronously once that submission is done. The link forces and node
/// exchanges are copied into a read-back buffer by the same command buffer and mapped
/// asynchronously; [`MovingExchange::finish_readback`] waits for that one submission, the only
/// wait of a coupled step. Capacities are a quarter above what was asked for when they grow,
/// never the next power of two, and are checked against the adapter's storage binding limit.
pub struct MovingExchange {
    /// Counts of the step (UNIFORM | COPY_DST).
    pub params: wgpu::Buffer,
    pub links: wgpu::Buffer,
    pub forces: wgpu::Buffer,
    /// The reflected population of each moving link, between the two link phases.
    pub reflected: wgpu::Buffer,
    pub changes: wgpu::Buffer,
    pub exchange: wgpu::Buffer,
    ring: Vec<StagingSlot>,
    next: usize,
    readback: wgpu::Buffer,
    readback_done: Arc<AtomicBool>,
    link_capacity: usize,
    change_capacity: usize,
    /// Moving links in effect and node changes of the step being prepared.
    pub link_count: usize,
    pub change_count: usize,
    /// A slot written and not yet copied: (slot, whether it carries links).
    staged: Option<(usize, bool)>,
    /// The submission whose forces are being read back, with the counts it copied.
    in_flight: Option<(wgpu::SubmissionIndex, usize, usize)>,
    last_forces: Vec<LinkForce>,
    last_exchange: Vec<NodeExchange>,
}

struct StagingSlot {
    buffer: wgpu::Buffer,
    ready: Arc<AtomicBool>,
}

/// Staging slots in the ring: one being written, one being copied, one spare.
const RING: usize = 3;
const PARAMS_BYTES: u64 = std::mem::size_of::<MovingParams>() as u64;
const CHANGE_BYTES: u64 = std::mem::size_of::<NodeChange>() as u64;
const EXCHANGE_BYTES: u64 = std::mem::size_of::<NodeExchange>() as u64;

use super::params::MovingParams;
use crate::fluid::{NodeChange, NodeExchange};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

impl MovingExchange {
    /// Buffers for at least `links` moving links and `changes` node changes.
    pub fn new(gpu: &GpuDevice, links: usize, changes: usize) -> Result<Self, FluidError> {
        let grow = |n: usize| n + n / 4 + 64;
        let (lc, cc) = (grow(links), grow(changes));
        let limit = gpu.limits.max_storage_buffer_binding_size;
        for (what, count, bytes) in [
            ("moving links", lc, LINK_BYTES),
            ("node changes", cc, CHANGE_BYTES),
        ] {
            if count as u64 * bytes > limit {
                return Err(FluidError::Gpu(format!(
                    "the moving bodies need {count} {what} ({} bytes), above this adapter's storage \
                     binding limit of {limit} bytes; use fewer or coarser bodies, or a larger GPU",
                    count as u64 * bytes
                )));
            }
        }
        let device = &gpu.device;
        let buf = |label: &str, size: u64, usage: wgpu::BufferUsages, mapped: bool| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: size.max(16),
                usage,
                mapped_at_creation: mapped,
            })
        };
        use wgpu::BufferUsages as U;
        let staging = PARAMS_BYTES + lc as u64 * LINK_BYTES + cc as u64 * CHANGE_BYTES;
        let ring = (0..RING)
            .map(|_| StagingSlot {
                buffer: buf("moving staging", staging, U::MAP_WRITE | U::COPY_SRC, true),
                ready: Arc::new(AtomicBool::new(true)),
            })
            .collect();
        Ok(Self {
            params: buf(
                "moving params",
                PARAMS_BYTES,
                U::UNIFORM | U::COPY_DST,
                false,
            ),
            links: buf(
                "moving links",
                lc as u64 * LINK_BYTES,
                U::STORAGE | U::COPY_DST,
                false,
            ),
            forces: buf(
                "moving link forces",
                lc as u64 * FORCE_BYTES,
                U::STORAGE | U::COPY_SRC,
                false,
            ),
            reflected: buf("reflected populations", lc as u64 * 4, U::STORAGE, false),
            changes: buf(
                "node changes",
                cc as u64 * CHANGE_BYTES,
                U::STORAGE | U::COPY_DST,
                false,
            ),
            exchange: buf(
                "node exchange",
                cc as u64 * EXCHANGE_BYTES,
                U::STORAGE | U::COPY_SRC,
                false,
            ),
            ring,
            next: 0,
            readback: buf(
                "moving read-back",
                lc as u64 * FORCE_BYTES + cc as u64 * EXCHANGE_BYTES,
                U::MAP_READ | U::COPY_DST,
                false,
            ),
            readback_done: Arc::new(AtomicBool::new(false)),
            link_capacity: lc,
            change_capacity: cc,
            link_count: 0,
            change_count: 0,
            staged: None,
            in_flight: None,
            last_forces: Vec::new(),
            last_exchange: Vec::new(),
        })
    }

    /// Whether the buffers hold `links` (when given) and `changes` without growing.
    pub fn fits(&self, links: Option<usize>, changes: usize) -> bool {
        links.is_none_or(|l| l <= self.link_capacity) && changes <= self.change_capacity
    }

    /// Writes the boundary of the next step into a mapped staging slot. The caller has checked
    /// [`MovingExchange::fits`] and validated the contents.
    pub fn stage(
        &mut self,
        gpu: &GpuDevice,
        links: Option<&[Link]>,
        changes: &[NodeChange],
    ) -> Result<(), FluidError> {
        assert!(
            self.fits(links.map(|l| l.len()), changes.len()),
            "the moving buffers should have been grown first"
        );
        assert!(
            self.staged.is_none(),
            "a staged boundary should be applied before the next is staged"
        );
        let slot = &self.ring[self.next];
        while !slot.ready.load(Ordering::Acquire) {
            // The slot's last copy is still running: wait for the queue (rare with three slots).
            gpu.poll_waiting(&gpu.waits.drains, wgpu::PollType::wait_indefinitely())
                .map_err(|e| {
                    FluidError::Gpu(format!("waiting for a staging buffer failed: {e}"))
                })?;
        }
        if let Some(l) = links {
            self.link_count = l.len();
        }
        self.change_count = changes.len();
        let params = MovingParams {
            link_count: self.link_count as u32,
            change_count: self.change_count as u32,
            pad0: 0,
            pad1: 0,
        };
        {
            let mut view = slot.buffer.slice(..).get_mapped_range_mut().map_err(|e| {
                FluidError::Gpu(format!("the moving staging buffer is not mapped: {e}"))
            })?;
            view.slice(..PARAMS_BYTES as usize)
                .copy_from_slice(bytemuck::bytes_of(&params));
            let mut at = PARAMS_BYTES as usize;
            if let Some(l) = links {
                let bytes: &[u8] = bytemuck::cast_slice(l);
                view.slice(at..at + bytes.len()).copy_from_slice(bytes);
                at += self.link_capacity * LINK_BYTES as usize;
            } else {
                at += self.link_capacity * LINK_BYTES as usize;
            }
            let bytes: &[u8] = bytemuck::cast_slice(changes);
            view.slice(at..at + bytes.len()).copy_from_slice(bytes);
        }
        slot.buffer.unmap();
        slot.ready.store(false, Ordering::Release);
        self.staged = Some((self.next, links.is_some()));
        self.next = (self.next + 1) % RING;
        Ok(())
    }

    /// Records the copies of the staged boundary into the step's command buffer; returns the slot
    /// to re-map once the step is submitted.
    pub fn encode_upload(&mut self, enc: &mut wgpu::CommandEncoder) -> Option<usize> {
        let (slot, carries_links) = self.staged.take()?;
        let src = &self.ring[slot].buffer;
        enc.copy_buffer_to_buffer(src, 0, &self.params, 0, PARAMS_BYTES);
        if carries_links && self.link_count > 0 {
            enc.copy_buffer_to_buffer(
                src,
                PARAMS_BYTES,
                &self.links,
                0,
                self.link_count as u64 * LINK_BYTES,
            );
        }
        if self.change_count > 0 {
            enc.copy_buffer_to_buffer(
                src,
                PARAMS_BYTES + self.link_capacity as u64 * LINK_BYTES,
                &self.changes,
                0,
                self.change_count as u64 * CHANGE_BYTES,
            );
        }
        Some(slot)
    }

    /// Records the copy of this step's link forces and node exchanges into the read-back buffer.
    pub fn encode_readback(&self, enc: &mut wgpu::CommandEncoder) {
        let fb = self.link_count as u64 * FORCE_BYTES;
        if fb > 0 {
            enc.copy_buffer_to_buffer(&self.forces, 0, &self.readback, 0, fb);
        }
        let eb = self.change_count as u64 * EXCHANGE_BYTES;
        if eb > 0 {
            enc.copy_buffer_to_buffer(
                &self.exchange,
                0,
                &self.readback,
                self.link_capacity as u64 * FORCE_BYTES,
                eb,
            );
        }
    }

    /// After the step's submission: re-maps the staging slot it read and maps the read-back,
    /// both asynchronously.
    pub fn after_submit(&mut self, slot: Option<usize>, index: wgpu::SubmissionIndex) {
        if let Some(s) = slot {
            let ready = self.ring[s].ready.clone();
            self.ring[s]
                .buffer
                .slice(..)
                .map_async(wgpu::MapMode::Write, move |r| {
                    ready.store(r.is_ok(), Ordering::Release);
                });
        }
        self.readback_done.store(false, Ordering::Release);
        let done = self.readback_done.clone();
        // The whole buffer: its size was fixed with the capacities, so mapping it allocates nothing.
        self.readback
            .slice(..)
            .map_async(wgpu::MapMode::Read, move |r| {
                done.store(r.is_ok(), Ordering::Release);
            });
        self.in_flight = Some((index, self.link_count, self.change_count));
    }

    /// Waits for the last step's read-back (once) and keeps its forces and exchanges.
    pub fn finish_readback(&mut self, gpu: &GpuDevice) -> Result<(), FluidError> {
        let Some((index, links, changes)) = self.in_flight.take() else {
            return Ok(());
        };
        let until = wgpu::PollType::Wait {
            submission_index: Some(index),
            timeout: None,
        };
        gpu.poll_waiting(&gpu.waits.exchanges, until)
            .map_err(|e| FluidError::Gpu(format!("waiting for the coupled step failed: {e}")))?;
        if !self.readback_done.load(Ordering::Acquire) {
            return Err(FluidError::Gpu(
                "the moving read-back did not map after its step finished".into(),
            ));
        }
        {
            let view =
                self.readback.slice(..).get_mapped_range().map_err(|e| {
                    FluidError::Gpu(format!("the moving read-back is not mapped: {e}"))
                })?;
            let fb = links * FORCE_BYTES as usize;
            self.last_forces.clear();
            self.last_forces
                .extend_from_slice(bytemuck::cast_slice(&view[..fb]));
            let at = self.link_capacity * FORCE_BYTES as usize;
            self.last_exchange.clear();
            self.last_exchange.extend_from_slice(bytemuck::cast_slice(
                &view[at..at + changes * EXCHANGE_BYTES as usize],
            ));
        }
        self.readback.unmap();
        gpu.check()
    }

    /// The forces and exchanges of the last step read back.
    pub fn last(&self) -> (&[LinkForce], &[NodeExchange]) {
        (&self.last_forces, &self.last_exchange)
    }

    /// Whether a boundary is staged and not yet copied.
    pub fn staged(&self) -> bool {
        self.staged.is_some()
    }

    /// Whether a step's read-back is still pending.
    pub fn reading(&self) -> bool {
        self.in_flight.is_some()
    }

    pub fn link_capacity(&self) -> usize {
        self.link_capacity
    }

    pub fn change_capacity(&self) -> usize {
        self.change_capacity
    }
}
