//! The glue between a run and the HDF5 recorder.

use crate::cli;
use anyhow::{Context, Result};
use ciliasim::fluid::Fields;
use ciliasim::output::{
    BodyMesh, CheckpointOut, Diagnostics as Row, FieldGeometry, Recorder, RunMetadata,
};
use ciliasim::scene::{Plan, SceneSource};
use ciliasim::sim::measure::{Measurements, StepRecords, Summary};
use ciliasim::sim::{Diagnostics, Simulation};
use ciliasim::solid::{Surface, SurfaceMesh};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// The recorder, shared with the signal thread so that a hard stop can finish the file. It
/// is locked around every HDF5 write (checkpoints too: libhdf5 is not thread-safe), and taken
/// (`None`) once finished.
type Shared = Arc<Mutex<Option<Recorder>>>;

pub struct Output {
    recorder: Shared,
}

fn lock(shared: &Shared) -> MutexGuard<'_, Option<Recorder>> {
    // A panic while writing leaves the file as of its last flush; keep using it.
    shared.lock().unwrap_or_else(|e| e.into_inner())
}

pub fn open(plan: &Plan, src: &SceneSource, sim: &Simulation, force: bool) -> Result<Output> {
    let meta = RunMetadata {
        version: env!("CARGO_PKG_VERSION").into(),
        backend: sim.backend_description(),
        precision: sim.precision().into(),
        device: sim.device(),
        scene_name: plan.name.clone(),
        scene_text: src.text.clone(),
        started: chrono_like_now(),
        command_line: std::env::args().collect::<Vec<_>>().join(" "),
    };
    let geometry = FieldGeometry {
        size: plan.layout.size,
        origin: [0.5; 3],
        spacing: 1.0,
    };
    let recorder = if force {
        Recorder::replace(&plan.output_file, &meta, &geometry)
    } else {
        Recorder::create(&plan.output_file, &meta, &geometry)
    }
    .with_context(|| format!("creating {}", plan.output_file.display()))?;
    Ok(Output {
        recorder: Arc::new(Mutex::new(Some(recorder))),
    })
}

/// The recorder of an unfinished run, locked for one write.
struct Locked<'a>(MutexGuard<'a, Option<Recorder>>);

impl std::ops::Deref for Locked<'_> {
    type Target = Recorder;

    fn deref(&self) -> &Recorder {
        self.0
            .as_ref()
            .expect("the recorder should be open until finish")
    }
}

impl std::ops::DerefMut for Locked<'_> {
    fn deref_mut(&mut self) -> &mut Recorder {
        self.0
            .as_mut()
            .expect("the recorder should be open until finish")
    }
}

impl Output {
    /// The recorder, locked: every record's write goes through it.
    fn locked(&self) -> Locked<'_> {
        Locked(lock(&self.recorder))
    }

    /// What a hard stop does with the file (see `cli::stop`): waits up to `wait` for the
    /// lock, takes the recorder and writes the final status. `false` if a write held the
    /// lock all that time.
    pub fn hard_stop(&self) -> Arc<cli::stop::HardStop> {
        let shared = self.recorder.clone();
        Arc::new(move |step, secs, status: &str, wait| {
            let until = Instant::now() + wait;
            let mut guard = loop {
                match shared.try_lock() {
                    Ok(guard) => break guard,
                    // A panic while writing leaves the file as of its last flush.
                    Err(std::sync::TryLockError::Poisoned(p)) => break p.into_inner(),
                    Err(std::sync::TryLockError::WouldBlock) if Instant::now() < until => {
                        std::thread::sleep(Duration::from_millis(10))
                    }
                    Err(std::sync::TryLockError::WouldBlock) => return false,
                }
            };
            if let Some(r) = guard.take() {
                let _ = r.finish(step, secs, status);
            }
            // Keep the lock: no write may start before the process exits.
            std::mem::forget(guard);
            true
        })
    }

    /// Writes a checkpoint, under the same lock as the records.
    pub fn checkpoint(&mut self, path: &std::path::Path, ck: &mut CheckpointOut) -> Result<()> {
        let _guard = lock(&self.recorder);
        ciliasim::output::write_checkpoint_out(path, ck)?;
        Ok(())
    }

    pub fn diagnostics(&mut self, d: &Diagnostics) -> Result<()> {
        let mut r = self.locked();
        r.append_diagnostics(&Row {
            step: d.step,
            time: d.step as f64,
            mass: d.mass,
            momentum: d.momentum,
            max_speed: d.max_speed,
        })?;
        Ok(())
    }

    pub fn snapshot(&mut self, step: u64, plan: &Plan, fields: &Fields) -> Result<()> {
        let size = plan.layout.size;
        let mut density = Vec::with_capacity(size.iter().product());
        let mut velocity = Vec::with_capacity(density.capacity());
        for k in 0..size[2] {
            for j in 0..size[1] {
                for i in 0..size[0] {
                    let c = plan.layout.cell_of([i, j, k]);
                    density.push(fields.density[c]);
                    velocity.push(fields.velocity[c]);
                }
            }
        }
        let mut r = self.locked();
        r.write_snapshot(step, step as f64, &density, &velocity)?;
        Ok(())
    }

    /// One record of every body: tip positions, particle centre, velocity and force, and the
    /// sampled node positions, each as a row of an extendable series under /bodies.
    pub fn bodies(&mut self, sim: &Simulation) -> Result<()> {
        let Some(solids) = sim.solids() else {
            return Ok(());
        };
        let mut r = self.locked();
        r.append_series("bodies", "step", &[sim.step_count() as f64])?;
        if !solids.cilia().is_empty() {
            r.append_series("bodies/cilia", "tip_position", &solids.tip_positions())?;
        }
        for (i, p) in solids.particle_states().iter().enumerate() {
            let g = format!("bodies/particle_{i}");
            r.append_series(&g, "center", &p.center.to_array())?;
            r.append_series(&g, "velocity", &p.velocity.to_array())?;
            r.append_series(&g, "force", &p.force.to_array())?;
            r.append_series(&g, "angular_velocity", &p.angular_velocity.to_array())?;
            if sim.coupling().is_some() {
                r.append_series(&g, "hydrodynamic_force", &p.hydrodynamic_force.to_array())?;
                r.append_series(&g, "hydrodynamic_torque", &p.hydrodynamic_torque.to_array())?;
            }
        }
        let bodies = solids.cilia().len() + solids.particles().len();
        for b in 0..bodies {
            if let Some(x) = solids.sampled_nodes(b) {
                r.append_series("bodies/nodes", &format!("body_{b}"), &x)?;
            }
        }
        Ok(())
    }

    /// One record of every body's surface mesh (cilia first, then particles): the closed
    /// surface the fluid sees, with each surface node's position, velocity and strain.
    pub fn meshes(&mut self, sim: &Simulation) -> Result<()> {
        let Some(solids) = sim.solids() else {
            return Ok(());
        };
        let meshes: Vec<SurfaceMesh> = solids
            .bodies()
            .map(|(net, tri)| SurfaceMesh::of(net, &Surface::from_triangles(tri.to_vec())))
            .collect();
        let names = solids.body_names();
        let views: Vec<BodyMesh> = meshes
            .iter()
            .zip(&names)
            .map(|(m, (name, _))| BodyMesh {
                name,
                nodes: &m.nodes,
                triangles: &m.triangles,
                positions: &m.positions,
                velocities: &m.velocities,
                strain: &m.strain,
            })
            .collect();
        let step = sim.step_count();
        let mut r = self.locked();
        r.write_meshes(step, step as f64, &views)?;
        Ok(())
    }

    /// The normalisation of the measurements and the planes and tracers they hold, as
    /// attributes of /measurements and its groups.
    pub fn measurement_setup(&mut self, m: &Measurements) -> Result<()> {
        let mut r = self.locked();
        r.set_attributes(
            "measurements",
            &m.scales().attributes(m.plan().transient_periods),
        )?;
        for (k, p) in m.plan().planes.iter().enumerate() {
            r.set_attributes(
                &format!("measurements/planes/plane_{k}"),
                &[("normal_axis", vec![p.normal as f64]), ("at", vec![p.at])],
            )?;
        }
        for (k, t) in m.plan().tracers.iter().enumerate() {
            r.set_attributes(
                &format!("measurements/tracers/plane_{k}"),
                &[
                    ("normal_axis", vec![t.plane.normal as f64]),
                    ("at", vec![t.plane.at]),
                    ("spacing", vec![t.spacing]),
                ],
            )?;
        }
        Ok(())
    }

    /// The records of one step and the averages so far.
    pub fn measurements(&mut self, records: &StepRecords, summary: &Summary) -> Result<()> {
        let mut r = self.locked();
        for p in &records.periods {
            for (name, row) in p.rows() {
                r.append_series("measurements/periods", name, &row)?;
            }
        }
        for s in &records.shapes {
            r.append_series("measurements/shapes", "time_phase", &[s.time, s.phase])?;
            r.append_series("measurements/shapes", "centerlines", &s.centerlines)?;
        }
        for p in &records.planes {
            let g = format!("measurements/planes/plane_{}", p.plane);
            r.append_series(&g, "period", &[p.period as f64])?;
            r.append_series(&g, "velocity", &p.velocity)?;
            r.append_series(&g, "samples", &p.samples)?;
        }
        r.set_attributes("measurements", &summary.attributes())?;
        Ok(())
    }

    /// The tracer positions of every seeded plane, one row per record.
    pub fn tracers(&mut self, step: u64, planes: &[Vec<[f64; 3]>]) -> Result<()> {
        let mut r = self.locked();
        r.append_series("measurements/tracers", "step", &[step as f64])?;
        // A plane whose every seed fell inside a body has no tracers to record.
        for (k, x) in planes.iter().enumerate().filter(|(_, x)| !x.is_empty()) {
            let flat: Vec<f64> = x.iter().flatten().copied().collect();
            r.append_series(
                &format!("measurements/tracers/plane_{k}"),
                "position",
                &flat,
            )?;
        }
        Ok(())
    }

    pub fn finish(&mut self, steps: u64, secs: f64, status: &str) -> Result<()> {
        if let Some(r) = lock(&self.recorder).take() {
            r.finish(steps, secs, status)?;
        }
        Ok(())
    }
}

/// UTC time as ISO 8601, from the system clock (no time-zone database needed).
fn chrono_like_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let days = secs / 86400;
    let rem = secs % 86400;
    // Civil-from-days (Howard Hinnant's algorithm).
    let z = days as i64 + 719468;
    let era = z.div_euclid(146097);
    let doe = z - era * 146097;
    let yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if m <= 2 { y + 1 } else { y };
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}
