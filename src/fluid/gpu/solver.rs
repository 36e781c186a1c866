//! The [`FluidSolver`] impl of [`GpuFluid`], on the methods of the other files.

use super::exchange::LinkExchange;
use super::step::record_update_fields;
use super::{GpuFluid, Storage, guard};
use crate::fluid::boundary::{apply_node_changes, check_fixed_links, validate_node_changes};
use crate::fluid::fluctuations::Fluctuations;
use crate::fluid::{
    DirectionSlot, DirectionValues, Fields, FluidError, FluidSolver, Grid, Link, NodeChange,
};
use std::ops::ControlFlow;

impl FluidSolver for GpuFluid {
    fn finish(&mut self) -> Result<(), FluidError> {
        GpuFluid::finish(self)
    }

    /// Coupled steps overlap the host's work on the forces with the stream-collide (the default)
    /// or not; the device runs the same kernels in the same order either way, so the results
    /// are the same (`tests/gpu_coupled_parity.rs` holds them to the bit).
    fn set_overlap(&mut self, overlap: bool) {
        self.overlap = overlap;
    }

    fn overlaps(&self) -> bool {
        self.overlap
    }

    fn host_waits(&self) -> crate::fluid::HostWaits {
        self.gpu.waits.read()
    }

    fn describe(&self) -> String {
        let kept = match self.layout.storage {
            Storage::F32 => "f32",
            Storage::F16 => "16-bit storage, f32 arithmetic",
        };
        let lattices = self.layout.streaming.described();
        format!("gpu ({kept}{lattices}, {})", self.gpu.adapter())
    }

    fn precision(&self) -> &'static str {
        // Collided in f32 either way; this is how the populations are kept.
        match self.layout.storage {
            Storage::F32 => "f32",
            Storage::F16 => "f16",
        }
    }

    fn device(&self) -> String {
        self.gpu.adapter().to_string()
    }

    fn solid(&self) -> &[bool] {
        &self.solid
    }

    fn grid(&self) -> Grid {
        self.grid
    }

    fn set_links(&mut self, links: &[Link]) -> Result<(), FluidError> {
        check_fixed_links(&self.grid, &self.fixed_solid, links)?;
        if links.len() > self.links.capacity() {
            self.links = LinkExchange::new(&self.gpu.device, links.len().next_power_of_two());
            self.link_groups = Self::link_groups(
                &self.gpu.device,
                &self.kernels,
                &self.params_buffer,
                &self.solid_buffer,
                &self.links,
                &self.lattices,
            );
        }
        self.links.upload(&self.gpu, links)?;
        self.params.link_count = links.len() as u32;
        self.write_params();
        self.gpu.check()
    }

    fn set_moving_boundary(
        &mut self,
        changes: &[NodeChange],
        links: Option<&[Link]>,
    ) -> Result<(), FluidError> {
        validate_node_changes(
            &self.grid,
            &self.solid,
            &self.fixed_solid,
            changes,
            &mut self.scratch,
        )?;
        // The device applies the changes at the start of the next step; the host mask takes them
        // now, to check the links against the mask they will meet.
        apply_node_changes(&mut self.solid, changes);
        if let Some(l) = links {
            self.checker
                .check(&self.grid, &self.solid, l, &mut self.moving_links)?;
        }
        if self.moving.as_ref().is_some_and(|m| m.exchange.staged()) {
            self.flush_staged()?;
        }
        let fits = self
            .moving
            .as_ref()
            .is_some_and(|m| m.exchange.fits(links.map(|l| l.len()), changes.len()));
        let mut restage = false;
        if !fits {
            if let Some(m) = self.moving.as_mut() {
                m.exchange.finish_readback(&self.gpu)?;
            }
            self.gpu.wait()?;
            let (lc, cc) = self.moving.as_ref().map_or((0, 0), |m| {
                (m.exchange.link_capacity(), m.exchange.change_capacity())
            });
            // Never below the old capacities: growing one list keeps the other's room.
            let want = self.build_moving(self.moving_links.len().max(lc), changes.len().max(cc))?;
            // New device buffers: the links in effect have to travel again.
            restage = links.is_none() && self.moving.is_some();
            self.moving = Some(want);
        }
        let moving = self.moving.as_mut().expect("built above");
        let staged_links = if restage {
            Some(self.moving_links.as_slice())
        } else {
            links.map(|_| self.moving_links.as_slice())
        };
        moving.exchange.stage(&self.gpu, staged_links, changes)?;
        Ok(())
    }

    fn moving_exchange(
        &mut self,
        forces: &mut Vec<[f64; 3]>,
        nodes: &mut Vec<[f64; 4]>,
    ) -> Result<(), FluidError> {
        forces.clear();
        nodes.clear();
        let Some(m) = self.moving.as_mut() else {
            return Ok(());
        };
        m.exchange.finish_readback(&self.gpu)?;
        let (f, e) = m.exchange.last();
        forces.extend(f.iter().map(|f| [f[0] as f64, f[1] as f64, f[2] as f64]));
        nodes.extend(e.iter().map(|e| e.map(|v| v as f64)));
        Ok(())
    }

    fn set_body_force(&mut self, force: [f64; 3]) {
        self.body_force = force;
        self.params.force = [force[0] as f32, force[1] as f32, force[2] as f32, 0.0];
        self.write_params();
    }

    fn gpu_mut(&mut self) -> Option<&mut GpuFluid> {
        Some(self)
    }

    fn step(&mut self) -> Result<(), FluidError> {
        if self.moving.is_some() {
            self.coupled_step()
        } else {
            self.steps(1)
        }
    }

    fn set_fluctuations(
        &mut self,
        fluctuations: Option<Fluctuations>,
        next_step: u64,
    ) -> Result<(), FluidError> {
        if let Some(f) = &fluctuations {
            f.check(self.rho0, &self.relaxation)
                .map_err(FluidError::Fluctuations)?;
        }
        if fluctuations.is_some() != self.fluctuations.is_some() {
            self.rebuild_stream_collide(fluctuations.is_some(), self.kernels.stream_workgroup);
        }
        self.fluctuations = fluctuations;
        self.params.noise_kt = fluctuations.map_or(0.0, |f| f.kt as f32);
        self.write_params();
        self.noise_step = next_step;
        self.gpu.check()
    }

    fn link_forces(&mut self, out: &mut Vec<[f64; 3]>) -> Result<(), FluidError> {
        self.links.download(&self.gpu, out)
    }

    fn fields(&mut self) -> Result<Fields, FluidError> {
        let n = self.layout.cells as u64;
        let max = self.gpu.limits.max_compute_workgroups_per_dimension;
        let current = self.current;
        self.ensure_fields();
        let fb = self.fields.as_ref().expect("field buffers exist");
        let staging = self.download.buffer(&self.gpu.device, 16 * n);
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        record_update_fields(&mut enc, &self.kernels, fb, current, self.layout.cells, max);
        for (k, a) in fb.arrays.iter().enumerate() {
            enc.copy_buffer_to_buffer(a, 0, staging, k as u64 * 4 * n, 4 * n);
        }
        self.gpu.queue.submit([enc.finish()]);
        let cells = n as usize;
        let mut out = Fields {
            density: vec![self.rho0; cells],
            velocity: vec![[0.0; 3]; cells],
        };
        let (rho0, solid) = (self.rho0, &self.solid);
        self.download.read(&self.gpu, 16 * n, |v| {
            for c in 0..cells {
                if solid[c] {
                    continue;
                }
                out.density[c] = rho0 + v[c] as f64;
                out.velocity[c] = [
                    v[cells + c] as f64,
                    v[2 * cells + c] as f64,
                    v[3 * cells + c] as f64,
                ];
            }
        })?;
        Ok(out)
    }

    fn guard_stats(&mut self) -> Result<crate::fluid::GuardStats, FluidError> {
        let max = self.gpu.limits.max_compute_workgroups_per_dimension;
        let current = self.current;
        self.ensure_fields();
        if self.guard.is_none() {
            self.guard = Some(guard::GuardReduction::new(
                &self.gpu,
                self.layout.cells,
                self.rho0,
            ));
        }
        let fb = self.fields.as_ref().expect("field buffers exist");
        let reduction = self.guard.as_mut().expect("built above");
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        record_update_fields(&mut enc, &self.kernels, fb, current, self.layout.cells, max);
        reduction.record(&self.gpu, &mut enc, &self.solid_buffer, &fb.arrays);
        self.gpu.queue.submit([enc.finish()]);
        let stats = reduction.read(&self.gpu, self.rho0)?;
        self.gpu.check()?;
        Ok(stats)
    }

    fn populations(&mut self) -> Result<Vec<f64>, FluidError> {
        self.read_populations()
    }

    fn set_populations(&mut self, g: &[f64]) -> Result<(), FluidError> {
        self.write_populations(g)
    }

    fn stored_populations(&mut self) -> Result<crate::fluid::Populations, FluidError> {
        // f32 holds both storages exactly: 16-bit values are deviations times a power of two.
        self.read_populations().map(crate::fluid::Populations::F32)
    }

    fn set_stored_populations(&mut self, g: &crate::fluid::Populations) -> Result<(), FluidError> {
        match g {
            crate::fluid::Populations::F64(v) => self.write_populations(v),
            crate::fluid::Populations::F32(v) => self.write_populations(v),
        }
    }

    fn visit_directions(
        &mut self,
        visit: &mut dyn FnMut(usize, DirectionValues<'_>) -> ControlFlow<()>,
    ) -> Result<(), FluidError> {
        self.visit_stored(visit)
    }

    fn load_directions(
        &mut self,
        fill: &mut dyn FnMut(usize, DirectionSlot<'_>) -> ControlFlow<()>,
    ) -> Result<(), FluidError> {
        self.load_stored(fill)
    }

    fn set_uniform_flow(&mut self, u: [f64; 3]) -> Result<(), FluidError> {
        self.store_uniform_flow(u)
    }
}
