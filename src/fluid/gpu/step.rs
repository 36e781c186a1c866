//! Recording and submitting the kernels of a step: plain, coupled to a moving boundary, or any
//! sequence of [`Kernel`]s.

use super::kernels::{Kernels, dispatch_size, dispatch_size_of};
use super::{FieldBuffers, GpuFluid, Kernel, MAX_IN_FLIGHT, Moving};
use crate::fluid::FluidError;
use crate::fluid::fluctuations::step_key;

impl GpuFluid {
    pub(super) fn write_params(&mut self) {
        self.gpu
            .queue
            .write_buffer(&self.params_buffer, 0, bytemuck::bytes_of(&self.params));
    }

    fn encode(&self, pass: &mut wgpu::ComputePass<'_>, kernel: Kernel, current: usize) {
        let max = self.gpu.limits.max_compute_workgroups_per_dimension;
        match kernel {
            Kernel::BounceBackLinks => {
                if self.links.count() == 0 {
                    return;
                }
                let (x, y) = dispatch_size(self.links.count() as u32, max);
                pass.set_pipeline(&self.kernels.bounce_back_links[current]);
                pass.set_bind_group(0, &self.link_groups[current], &[]);
                pass.dispatch_workgroups(x, y, 1);
            }
            Kernel::StreamCollide => {
                let (x, y) =
                    dispatch_size_of(self.layout.cells, max, self.kernels.stream_workgroup);
                pass.set_pipeline(&self.kernels.stream_collide[current]);
                pass.set_bind_group(0, &self.stream_groups[current], &[]);
                pass.dispatch_workgroups(x, y, 1);
            }
        }
    }

    /// Runs a sequence of kernels in one submission (wgpu orders the dispatches of a pass and puts
    /// the barriers between them).
    pub fn run_kernels(&mut self, kernels: &[Kernel]) -> Result<(), FluidError> {
        if self.fluctuations.is_none() {
            return self.submit_kernels(kernels);
        }
        // Every step's draws have their own key in the uniform, which a write reaches only
        // between submissions: one submission per stream-collide.
        for part in kernels.split_inclusive(|k| *k == Kernel::StreamCollide) {
            if part.contains(&Kernel::StreamCollide) {
                self.advance_noise();
            }
            self.submit_kernels(part)?;
        }
        Ok(())
    }

    /// With fluctuations, writes the key of the next step's thermal draws to the uniform (before
    /// the submission of that step) and counts the step.
    fn advance_noise(&mut self) {
        if let Some(f) = self.fluctuations {
            self.params.noise_key = step_key(f.seed, self.noise_step);
            self.write_params();
            self.noise_step += 1;
        }
    }

    fn submit_kernels(&mut self, kernels: &[Kernel]) -> Result<(), FluidError> {
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("lb"),
                timestamp_writes: None,
            });
            let mut current = self.current;
            for &k in kernels {
                self.encode(&mut pass, k, current);
                if k == Kernel::StreamCollide {
                    current = 1 - current;
                }
            }
            self.current = current;
        }
        let index = self.gpu.queue.submit([enc.finish()]);
        self.in_flight.push_back(index);
        while self.in_flight.len() > MAX_IN_FLIGHT {
            let oldest = self.in_flight.pop_front().expect("the queue is not empty");
            let until = wgpu::PollType::Wait {
                submission_index: Some(oldest),
                timeout: None,
            };
            self.gpu
                .poll_waiting(&self.gpu.waits.throttles, until)
                .map_err(|e| FluidError::Gpu(format!("waiting for a step failed: {e}")))?;
        }
        self.gpu.check()
    }

    /// Advances `steps` LB steps in one submission; returns when they are queued, not finished.
    pub fn steps(&mut self, steps: usize) -> Result<(), FluidError> {
        let seq: Vec<Kernel> = (0..steps)
            .flat_map(|_| [Kernel::BounceBackLinks, Kernel::StreamCollide])
            .collect();
        self.run_kernels(&seq)
    }

    /// Blocks until the queued steps are done (for timing).
    pub fn finish(&mut self) -> Result<(), FluidError> {
        self.in_flight.clear();
        self.gpu.wait()
    }

    /// Records `update_moving_nodes` and then `apply_node_flags` over the staged node changes.
    fn encode_node_changes(&self, pass: &mut wgpu::ComputePass<'_>, m: &Moving, current: usize) {
        let changes = m.exchange.change_count as u32;
        if changes == 0 {
            return;
        }
        let max = self.gpu.limits.max_compute_workgroups_per_dimension;
        let (x, y) = dispatch_size(changes, max);
        pass.set_pipeline(&self.kernels.update_moving_nodes[current]);
        pass.set_bind_group(0, &m.nodes[current], &[]);
        pass.dispatch_workgroups(x, y, 1);
        pass.set_pipeline(&self.kernels.apply_node_flags);
        pass.set_bind_group(0, &m.flags, &[]);
        pass.dispatch_workgroups(x, y, 1);
    }

    /// Records the moving-boundary part of a step (node changes when `with_changes`, the fixed
    /// and moving links) and the stream-collide into one pass.
    /// The kernels of a coupled step before its stream-collide: the node changes, the fixed and
    /// the moving links.
    fn encode_coupled_links(&self, pass: &mut wgpu::ComputePass<'_>, with_changes: bool) {
        let max = self.gpu.limits.max_compute_workgroups_per_dimension;
        let m = self
            .moving
            .as_ref()
            .expect("a coupled step has a moving boundary");
        let current = self.current;
        if with_changes {
            self.encode_node_changes(pass, m, current);
        }
        self.encode(pass, Kernel::BounceBackLinks, current);
        let links = m.exchange.link_count as u32;
        if links > 0 {
            let (x, y) = dispatch_size(links, max);
            pass.set_pipeline(&self.kernels.reflect_moving_links[current]);
            pass.set_bind_group(0, &m.reflect[current], &[]);
            pass.dispatch_workgroups(x, y, 1);
            pass.set_pipeline(&self.kernels.scatter_moving_links[current]);
            pass.set_bind_group(0, &m.scatter[current], &[]);
            pass.dispatch_workgroups(x, y, 1);
        }
    }

    /// One coupled step: the staged boundary's copies, the node changes, the fixed and moving
    /// links and the read-back copy of their forces, then the stream-collide.
    ///
    /// The host needs only the forces, which the links compute before streaming. With `overlap`
    /// the stream-collide is a submission of its own after the read-back's, so the read-back
    /// maps as soon as the links are done and the host spreads the forces, advances the bodies
    /// and finds the next links while the device streams; the next step's submission queues
    /// behind it. Without it, one submission holds everything and the read-back waits for the
    /// whole step.
    pub(super) fn coupled_step(&mut self) -> Result<(), FluidError> {
        self.advance_noise();
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        let moving = self
            .moving
            .as_mut()
            .expect("a coupled step has a moving boundary");
        if moving.exchange.reading() {
            // The last step's forces were never asked for: collect them, so the read-back
            // buffer is free for this step's.
            moving.exchange.finish_readback(&self.gpu)?;
        }
        let slot = moving.exchange.encode_upload(&mut enc);
        if slot.is_none() {
            // No boundary handed over since the last step: the same links, no node changes.
            moving.exchange.change_count = 0;
        }
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("coupled links"),
                timestamp_writes: None,
            });
            self.encode_coupled_links(&mut pass, slot.is_some());
            if !self.overlap {
                self.encode(&mut pass, Kernel::StreamCollide, self.current);
            }
        }
        let moving = self
            .moving
            .as_mut()
            .expect("a coupled step has a moving boundary");
        moving.exchange.encode_readback(&mut enc);
        let index = self.gpu.queue.submit([enc.finish()]);
        moving.exchange.after_submit(slot, index);
        if self.overlap {
            let mut enc = self.gpu.device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("coupled stream-collide"),
                    timestamp_writes: None,
                });
                self.encode(&mut pass, Kernel::StreamCollide, self.current);
            }
            self.gpu.queue.submit([enc.finish()]);
        }
        self.current = 1 - self.current;
        self.gpu.check()
    }

    /// Applies a staged boundary's node changes at once, in a submission of their own (when a
    /// second boundary arrives before a step, as on a resume).
    pub(super) fn flush_staged(&mut self) -> Result<(), FluidError> {
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        let moving = self.moving.as_mut().expect("a boundary is staged");
        let slot = moving.exchange.encode_upload(&mut enc);
        {
            let m = self.moving.as_ref().expect("a boundary is staged");
            let mut pass = enc.begin_compute_pass(&Default::default());
            self.encode_node_changes(&mut pass, m, self.current);
        }
        let moving = self.moving.as_mut().expect("a boundary is staged");
        moving.exchange.encode_readback(&mut enc);
        let index = self.gpu.queue.submit([enc.finish()]);
        moving.exchange.after_submit(slot, index);
        moving.exchange.finish_readback(&self.gpu)
    }
}

/// Records the `update_fields` kernel on lattice `current` into the field arrays of `fb`.
pub(super) fn record_update_fields(
    enc: &mut wgpu::CommandEncoder,
    kernels: &Kernels,
    fb: &FieldBuffers,
    current: usize,
    cells: u32,
    max_per_dimension: u32,
) {
    let mut pass = enc.begin_compute_pass(&Default::default());
    let (x, y) = dispatch_size(cells, max_per_dimension);
    pass.set_pipeline(&kernels.update_fields[current]);
    pass.set_bind_group(0, &fb.groups[current], &[]);
    pass.dispatch_workgroups(x, y, 1);
}
