//! Populations between the host and the device, one direction at a time: read-backs
//! (checkpoints, the last step's check), uploads (a resume, an initial flow) and the alignment of
//! an in-place lattice that comes before either. The host never holds a whole lattice.

use super::kernels::dispatch_size;
use super::{GpuFluid, HALF_SCALE, Storage, Streaming};
use crate::fluid::{DirectionSlot, DirectionValues, FluidError};
use crate::lattice::Q;
use std::ops::ControlFlow;

/// Appends the deviations `g` to `bytes` as a population buffer of `storage` stores them.
fn push_stored(bytes: &mut Vec<u8>, storage: Storage, g: impl Iterator<Item = f64>) {
    match storage {
        Storage::F32 => bytes.extend(g.flat_map(|v| (v as f32).to_le_bytes())),
        Storage::F16 => {
            bytes.extend(g.flat_map(|v| half::f16::from_f64(v * HALF_SCALE).to_le_bytes()))
        }
    }
}

/// Population transfers in either host precision, one direction at a time.
impl GpuFluid {
    /// `FluidSolver::visit_directions`: each direction is copied into the staging buffer and
    /// lent to `visit` as f32 (16-bit values widened exactly).
    pub(super) fn visit_stored(
        &mut self,
        visit: &mut dyn FnMut(usize, DirectionValues<'_>) -> ControlFlow<()>,
    ) -> Result<(), FluidError> {
        self.align()?;
        let n = self.layout.cells as usize;
        let storage = self.layout.storage;
        let value = storage.value_bytes();
        // 16-bit values are widened into this, one direction at a time.
        let mut wide: Vec<f32> = Vec::new();
        for i in 0..Q {
            let (b, k) = self.layout.slot(i);
            // Copies move whole 4-byte words: a 16-bit direction of an odd cell count may start
            // two bytes into the first word copied.
            let start = k as u64 * n as u64 * value;
            let from = start & !3;
            let to = (start + n as u64 * value).next_multiple_of(4);
            let staging = self.download.buffer(&self.gpu.device, to - from);
            let mut enc = self.gpu.device.create_command_encoder(&Default::default());
            enc.copy_buffer_to_buffer(&self.lattices[self.current][b], from, staging, 0, to - from);
            self.gpu.queue.submit([enc.finish()]);
            let skip = (start - from) as usize;
            let mut flow = ControlFlow::Continue(());
            self.download.read_bytes(&self.gpu, to - from, |bytes| {
                let bytes = &bytes[skip..skip + n * value as usize];
                flow = match storage {
                    Storage::F32 => visit(i, DirectionValues::F32(bytemuck::cast_slice(bytes))),
                    Storage::F16 => {
                        // A power-of-two scale: the quotient is exact in f32.
                        let scale = HALF_SCALE as f32;
                        wide.clear();
                        wide.extend(
                            bytes
                                .chunks_exact(2)
                                .map(|h| half::f16::from_le_bytes([h[0], h[1]]).to_f32() / scale),
                        );
                        visit(i, DirectionValues::F32(&wide))
                    }
                };
            })?;
            if flow.is_break() {
                return Ok(());
            }
        }
        Ok(())
    }

    /// `FluidSolver::load_directions`.
    pub(super) fn load_stored(
        &mut self,
        fill: &mut dyn FnMut(usize, DirectionSlot<'_>) -> ControlFlow<()>,
    ) -> Result<(), FluidError> {
        // Each direction is filled in f32, which holds both storages exactly.
        let mut wide = vec![0.0_f32; self.layout.cells as usize];
        let storage = self.layout.storage;
        self.store_directions(&mut |i, bytes| {
            let flow = fill(i, DirectionSlot::F32(&mut wide));
            push_stored(bytes, storage, wide.iter().map(|&v| v as f64));
            flow
        })
    }

    /// `FluidSolver::set_uniform_flow`.
    pub(super) fn store_uniform_flow(&mut self, u: [f64; 3]) -> Result<(), FluidError> {
        // Direction by direction, formed straight in the stored precision: the host holds one
        // direction's stored bytes (two for 16-bit storage of an odd cell count), not the 152
        // bytes a cell of all populations in f64.
        let (rho0, solid) = (self.rho0, std::mem::take(&mut self.solid));
        let storage = self.layout.storage;
        let done = self.store_directions(&mut |i, bytes| {
            let g = crate::fluid::cpu::collide::equilibrium(i, 0.0, rho0, u);
            push_stored(
                bytes,
                storage,
                solid.iter().map(|s| if *s { 0.0 } else { g }),
            );
            ControlFlow::Continue(())
        });
        self.solid = solid;
        done
    }

    /// Reads every population deviation back into a host array of `V`, widening exactly, one
    /// direction at a time through the staging buffer.
    pub(super) fn read_populations<V: From<f32> + Copy + Default>(
        &mut self,
    ) -> Result<Vec<V>, FluidError> {
        let n = self.layout.cells as usize;
        let mut out = vec![V::default(); Q * n];
        self.visit_stored(&mut |i, values| {
            let out = &mut out[i * n..(i + 1) * n];
            match values {
                DirectionValues::F32(v) => {
                    for (d, s) in out.iter_mut().zip(v) {
                        *d = V::from(*s);
                    }
                }
                DirectionValues::F64(_) => unreachable!("the GPU lattice holds no f64"),
            }
            ControlFlow::Continue(())
        })?;
        Ok(out)
    }

    /// Overwrites every population deviation from a host array of `V`.
    pub(super) fn write_populations<V: Into<f64> + Copy>(
        &mut self,
        g: &[V],
    ) -> Result<(), FluidError> {
        let n = self.layout.cells as usize;
        if g.len() != Q * n {
            return Err(FluidError::BadLength {
                what: "populations",
                got: g.len(),
                want: Q * n,
            });
        }
        let storage = self.layout.storage;
        self.store_directions(&mut |i, bytes| {
            push_stored(
                bytes,
                storage,
                g[i * n..(i + 1) * n].iter().map(|&v| v.into()),
            );
            ControlFlow::Continue(())
        })
    }

    /// Writes every direction of the current lattice from `put(i, bytes)`, which appends
    /// direction i's values to `bytes` as the lattice stores them, for i = 0, 1, ..., 18 until
    /// it breaks. Each write waits: the host holds one direction's bytes at a time (two for
    /// 16-bit storage of an odd cell count, whose odd directions start mid-word), not a whole
    /// device buffer.
    fn store_directions(
        &mut self,
        put: &mut dyn FnMut(usize, &mut Vec<u8>) -> ControlFlow<()>,
    ) -> Result<(), FluidError> {
        self.align()?;
        let n = self.layout.cells as usize;
        let storage = self.layout.storage;
        let value = storage.value_bytes() as usize;
        let group = if (value * n).is_multiple_of(4) { 1 } else { 2 };
        let mut bytes: Vec<u8> = Vec::with_capacity((group * n * value).next_multiple_of(4));
        for b in 0..self.layout.buffers {
            let directions = self.layout.directions_in(b);
            for (g, first) in directions.clone().step_by(group).enumerate() {
                bytes.clear();
                for i in first..(first + group).min(directions.end) {
                    if put(i, &mut bytes).is_break() {
                        return Ok(());
                    }
                }
                // Whole words; only a buffer's last run can end mid-word, and the buffer is
                // rounded up to whole words.
                bytes.resize(bytes.len().next_multiple_of(4), 0);
                let offset = (g * group * n * value) as u64;
                self.upload_lattice_bytes(b, offset, &bytes)?;
            }
        }
        Ok(())
    }

    /// Brings a swapped in-place lattice back to aligned (`align_in_place`), so that direction i
    /// of cell c is at (c, i) for the host's transfers, as with two lattices. One pass over the
    /// lattice, at read-backs and uploads only; the next step starts from aligned.
    fn align(&mut self) -> Result<(), FluidError> {
        if self.layout.streaming == Streaming::TwoLattices || self.current == 0 {
            return Ok(());
        }
        let (Some(pipeline), Some(group)) = (&self.kernels.align_in_place, &self.align_group)
        else {
            unreachable!("an in-place lattice has its align kernel");
        };
        let max = self.gpu.limits.max_compute_workgroups_per_dimension;
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("align in place"),
                timestamp_writes: None,
            });
            let (x, y) = dispatch_size(self.layout.cells, max);
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, group, &[]);
            pass.dispatch_workgroups(x, y, 1);
        }
        self.gpu.queue.submit([enc.finish()]);
        self.current = 0;
        self.gpu.check()
    }

    /// Writes `bytes` into buffer `b` of the current lattice from byte `offset` on (both whole
    /// words) and waits for it: each write is staged until the next submission, so waiting keeps
    /// the staging memory to these bytes instead of everything written before the next step.
    fn upload_lattice_bytes(&self, b: usize, offset: u64, bytes: &[u8]) -> Result<(), FluidError> {
        self.gpu
            .queue
            .write_buffer(&self.lattices[self.current][b], offset, bytes);
        self.gpu.queue.submit([]);
        self.gpu.wait()
    }
}
