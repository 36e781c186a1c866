//! Throughput of the fluid backends: million lattice updates per second (MLUPS) and the memory
//! bandwidth that implies, per backend, precision, grid size and collision operator. Used by the
//! `ciliasim bench` command and by benches/fluid_throughput.rs.
//!
//! The scene is a periodic box under a small body force (every cell is a fluid cell, no links), so
//! the numbers measure the bulk stream-collide step that dominates every run. Bandwidth assumes the
//! minimum traffic of a cell update, reading and writing 19 populations: 2 * 19 * sizeof(value)
//! bytes. Timing only; nothing here asserts a speed. A grid is checked before anything is
//! allocated: at least [`MIN_EDGE`] cells a side, 32-bit cell indices, and the memory the two
//! population lattices need within what this process may still allocate.

use crate::fluid::cpu::stream_collide::Stores;
use crate::fluid::cpu::{CpuFluid, Real};
use crate::fluid::gpu::{GpuDevice, GpuFluid, Storage};
use crate::fluid::{Collision, FluidError, FluidSetup, FluidSolver, Grid, Relaxation};
use crate::lattice::Q;
use crate::scene::plan::Precision;
use std::time::Instant;

/// Smallest grid edge measured: a smaller box times start-up and wrap-around, not the bulk step.
pub const MIN_EDGE: usize = 4;

/// Longest measurement asked for, in seconds (per row).
pub const MAX_SECONDS: f64 = 3600.0;

/// Why a benchmark cannot run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The grid or the measurement time is out of range.
    #[error("benchmark grid {size:?}: {reason}")]
    Invalid { size: [usize; 3], reason: String },
    /// The grid does not fit in memory.
    #[error(
        "benchmark grid {size:?} needs about {needed_mib} MiB for its two population lattices but only \
         {available_mib} MiB are available; choose a smaller --size"
    )]
    TooLarge {
        size: [usize; 3],
        needed_mib: u64,
        available_mib: u64,
    },
    /// The backend failed.
    #[error(transparent)]
    Fluid(#[from] FluidError),
    /// The scene's stepper failed.
    #[error("benchmark scene {scene}: {message}")]
    Scene { scene: String, message: String },
}

/// Checks that a grid of `size` can be measured on `backend` before anything is allocated.
pub fn check_grid(backend: BenchBackend, size: [usize; 3]) -> Result<(), BenchError> {
    if size.iter().any(|&n| n < MIN_EDGE) {
        return Err(BenchError::Invalid {
            size,
            reason: format!("every edge must be at least {MIN_EDGE} cells"),
        });
    }
    let cells = size
        .iter()
        .try_fold(1u64, |p, &n| p.checked_mul(n as u64))
        .filter(|&c| c <= u32::MAX as u64)
        .ok_or_else(|| BenchError::Invalid {
            size,
            reason: format!("at most {} cells (cell indices are 32-bit)", u32::MAX),
        })?;
    // The lattices of 19 values, the solid mask, and the f64 fields a backend keeps.
    let copies = backend.streaming().copies();
    let needed = cells.saturating_mul(copies * Q as u64 * backend.value_bytes() as u64 + 1 + 32);
    if let Some(avail) = crate::scene::limits::available_memory()
        && needed > avail
    {
        return Err(BenchError::TooLarge {
            size,
            needed_mib: needed >> 20,
            available_mib: avail >> 20,
        });
    }
    Ok(())
}

/// A backend and precision to measure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BenchBackend {
    CpuF32,
    CpuF64,
    /// The CPU backend with one lattice streamed in place (its row-at-a-time reference kernel).
    CpuF32InPlace,
    CpuF64InPlace,
    /// The wgpu backend (f32) on the adapter [`GpuDevice::open`] picks.
    Gpu,
    /// The wgpu backend with the populations stored in 16 bits (collided in f32).
    GpuF16,
    /// The wgpu backend (f32) with one lattice streamed in place.
    GpuInPlace,
    /// 16-bit storage in one lattice streamed in place.
    GpuF16InPlace,
}

impl std::str::FromStr for BenchBackend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        [
            BenchBackend::CpuF32,
            BenchBackend::CpuF64,
            BenchBackend::CpuF32InPlace,
            BenchBackend::CpuF64InPlace,
            BenchBackend::Gpu,
            BenchBackend::GpuF16,
            BenchBackend::GpuInPlace,
            BenchBackend::GpuF16InPlace,
        ]
        .into_iter()
        .find(|b| b.label() == s)
        .ok_or_else(|| {
            format!(
                "--backend {s}: allowed are cpu-f32, cpu-f64, cpu-f32-in-place, cpu-f64-in-place, \
                 gpu, gpu-f16, gpu-in-place, gpu-f16-in-place"
            )
        })
    }
}

impl BenchBackend {
    /// The name `--backend` takes: cpu-f32, cpu-f64, cpu-f32-in-place, cpu-f64-in-place, gpu,
    /// gpu-f16, gpu-in-place or gpu-f16-in-place.
    pub fn label(&self) -> &'static str {
        match self {
            BenchBackend::CpuF32 => "cpu-f32",
            BenchBackend::CpuF64 => "cpu-f64",
            BenchBackend::CpuF32InPlace => "cpu-f32-in-place",
            BenchBackend::CpuF64InPlace => "cpu-f64-in-place",
            BenchBackend::Gpu => "gpu",
            BenchBackend::GpuF16 => "gpu-f16",
            BenchBackend::GpuInPlace => "gpu-in-place",
            BenchBackend::GpuF16InPlace => "gpu-f16-in-place",
        }
    }

    /// The backend column of a row: cpu or gpu, with -in-place for one lattice streamed in place.
    pub fn name(&self) -> &'static str {
        match self {
            BenchBackend::CpuF32 | BenchBackend::CpuF64 => "cpu",
            BenchBackend::CpuF32InPlace | BenchBackend::CpuF64InPlace => "cpu-in-place",
            BenchBackend::Gpu | BenchBackend::GpuF16 => "gpu",
            BenchBackend::GpuInPlace | BenchBackend::GpuF16InPlace => "gpu-in-place",
        }
    }

    /// Whether it runs on the GPU adapter.
    pub fn is_gpu(&self) -> bool {
        !matches!(
            self,
            BenchBackend::CpuF32
                | BenchBackend::CpuF64
                | BenchBackend::CpuF32InPlace
                | BenchBackend::CpuF64InPlace
        )
    }

    /// The precision the populations are stored in (collided in f32 on the GPU).
    pub fn stored(&self) -> Precision {
        match self {
            BenchBackend::CpuF32
            | BenchBackend::CpuF32InPlace
            | BenchBackend::Gpu
            | BenchBackend::GpuInPlace => Precision::F32,
            BenchBackend::CpuF64 | BenchBackend::CpuF64InPlace => Precision::F64,
            BenchBackend::GpuF16 | BenchBackend::GpuF16InPlace => Precision::F16,
        }
    }

    pub fn precision(&self) -> &'static str {
        self.stored().name()
    }

    /// Bytes of one stored population value.
    pub fn value_bytes(&self) -> usize {
        self.stored().bytes()
    }

    /// How the backend moves the populations.
    pub fn streaming(&self) -> crate::fluid::gpu::Streaming {
        match self {
            BenchBackend::CpuF32InPlace
            | BenchBackend::CpuF64InPlace
            | BenchBackend::GpuInPlace
            | BenchBackend::GpuF16InPlace => crate::fluid::gpu::Streaming::InPlace,
            _ => crate::fluid::gpu::Streaming::TwoLattices,
        }
    }
}

/// What to measure.
#[derive(Clone, Debug)]
pub struct BenchConfig {
    pub backends: Vec<BenchBackend>,
    /// Grid sizes (nx, ny, nz).
    pub sizes: Vec<[usize; 3]>,
    pub collisions: Vec<Collision>,
    /// Steps run before timing (pipeline compilation, caches, thread pools).
    pub warmup_steps: usize,
    /// Each measurement runs whole batches of steps until at least this long.
    pub min_seconds: f64,
}

impl Default for BenchConfig {
    fn default() -> Self {
        Self {
            backends: vec![
                BenchBackend::CpuF32,
                BenchBackend::CpuF64,
                BenchBackend::Gpu,
            ],
            sizes: vec![[64, 64, 64], [96, 96, 96], [140, 140, 140]],
            collisions: vec![
                Collision::Bgk { tau: 0.8 },
                Collision::Trt {
                    tau: 0.8,
                    magic: crate::fluid::collision::TRT_MAGIC_POISEUILLE,
                },
                Collision::Ladd {
                    lambda_shear: -1.25,
                    lambda_bulk: -1.0,
                },
                Collision::Mrt {
                    tau: 0.8,
                    rates: crate::fluid::collision::MrtRates::DHUMIERES_2002,
                },
            ],
            warmup_steps: 3,
            min_seconds: 2.0,
        }
    }
}

/// One measurement.
#[derive(Clone, Debug)]
pub struct BenchRow {
    pub backend: &'static str,
    pub precision: &'static str,
    /// The device: CPU thread count or the GPU adapter.
    pub device: String,
    pub size: [usize; 3],
    pub collision: &'static str,
    pub steps: usize,
    pub seconds: f64,
    /// Million fluid-cell updates per second.
    pub mlups: f64,
    /// Achieved bandwidth at the minimum 2 * 19 * sizeof(value) bytes per cell update, GB/s.
    pub bandwidth_gb_s: f64,
}

impl BenchRow {
    pub const HEADER: &'static str = "backend      precision  grid          collision     steps  seconds    MLUPS   GB/s  device";
}

impl std::fmt::Display for BenchRow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [x, y, z] = self.size;
        write!(
            f,
            "{:<12} {:<9}  {:<12}  {:<10} {:>8} {:>8.2} {:>8.2} {:>6.2}  {}",
            self.backend,
            self.precision,
            format!("{x}x{y}x{z}"),
            self.collision,
            self.steps,
            self.seconds,
            self.mlups,
            self.bandwidth_gb_s,
            self.device
        )
    }
}

/// The benchmark scene: a periodic box at rest under a small body force.
pub fn scene(size: [usize; 3], collision: Collision) -> FluidSetup {
    let grid = Grid::new(size[0], size[1], size[2]);
    FluidSetup {
        grid,
        solid: vec![false; grid.cells()],
        relaxation: Relaxation::from(collision),
        rho0: 1.0,
        body_force: [1e-6, 0.0, 0.0],
    }
}

/// A backend under measurement: steps in batches, and waits for them.
enum Runner {
    Cpu(Box<dyn FluidSolver>),
    Gpu(Box<GpuFluid>),
}

impl Runner {
    /// The backend on `setup`; a GPU one with its stream-collide in workgroups of `workgroup`
    /// threads when given (otherwise its adapter's default).
    fn open(
        backend: BenchBackend,
        setup: FluidSetup,
        workgroup: Option<u32>,
        stores: Option<Stores>,
    ) -> Result<Self, FluidError> {
        let mut runner = Self::open_default(backend, setup, stores)?;
        if let (Runner::Gpu(g), Some(w)) = (&mut runner, workgroup) {
            g.set_stream_workgroup(w)?;
        }
        Ok(runner)
    }

    /// The backend on `setup`, a CPU one writing its lattice with `stores` when given (otherwise
    /// [`Stores::for_this_machine`]).
    fn open_default(
        backend: BenchBackend,
        setup: FluidSetup,
        stores: Option<Stores>,
    ) -> Result<Self, FluidError> {
        fn cpu<T: Real>(
            backend: BenchBackend,
            setup: FluidSetup,
            stores: Option<Stores>,
        ) -> Result<Runner, FluidError> {
            let mut fluid = CpuFluid::<T>::with_streaming(setup, backend.streaming())?;
            if let Some(stores) = stores {
                fluid.set_stores(stores);
            }
            Ok(Runner::Cpu(Box::new(fluid)))
        }
        Ok(match backend {
            BenchBackend::CpuF32 | BenchBackend::CpuF32InPlace => {
                cpu::<f32>(backend, setup, stores)?
            }
            BenchBackend::CpuF64 | BenchBackend::CpuF64InPlace => {
                cpu::<f64>(backend, setup, stores)?
            }
            BenchBackend::Gpu
            | BenchBackend::GpuF16
            | BenchBackend::GpuInPlace
            | BenchBackend::GpuF16InPlace => {
                let storage = match backend.stored() {
                    Precision::F16 => Storage::F16,
                    _ => Storage::F32,
                };
                Runner::Gpu(Box::new(GpuFluid::with_layout(
                    GpuDevice::open()?,
                    setup,
                    storage,
                    backend.streaming(),
                )?))
            }
        })
    }

    fn describe(&self) -> String {
        match self {
            Runner::Cpu(s) => s.describe(),
            Runner::Gpu(g) => format!("{}, workgroup {}", g.adapter_info(), g.stream_workgroup()),
        }
    }

    /// Runs `steps` steps and returns when they are finished.
    fn run(&mut self, steps: usize) -> Result<(), FluidError> {
        match self {
            Runner::Cpu(s) => {
                (0..steps).try_for_each(|_| s.step())?;
                s.finish()
            }
            Runner::Gpu(g) => {
                g.steps(steps)?;
                g.finish()
            }
        }
    }
}

/// Measures one backend on one grid with one operator.
pub fn measure(
    backend: BenchBackend,
    size: [usize; 3],
    collision: Collision,
    warmup_steps: usize,
    min_seconds: f64,
) -> Result<BenchRow, BenchError> {
    measure_workgroup(
        backend,
        size,
        collision,
        warmup_steps,
        min_seconds,
        None,
        None,
    )
}

/// [`measure`], with a GPU backend's stream-collide in workgroups of `workgroup` threads (its
/// adapter's default when `None`) and a CPU backend's lattice written with `stores` (the
/// machine's choice, [`Stores::for_this_machine`], when `None`); a workgroup for a CPU backend
/// and stores for a GPU one are refused.
pub fn measure_workgroup(
    backend: BenchBackend,
    size: [usize; 3],
    collision: Collision,
    warmup_steps: usize,
    min_seconds: f64,
    workgroup: Option<u32>,
    stores: Option<Stores>,
) -> Result<BenchRow, BenchError> {
    check_grid(backend, size)?;
    if workgroup.is_some() && !backend.is_gpu() {
        return Err(BenchError::Invalid {
            size,
            reason: format!(
                "a workgroup size applies to the GPU backends only, not {}",
                backend.name()
            ),
        });
    }
    if stores.is_some() && backend.is_gpu() {
        return Err(BenchError::Invalid {
            size,
            reason: format!(
                "the choice of stores applies to the CPU backends only, not {}",
                backend.name()
            ),
        });
    }
    if !(min_seconds > 0.0 && min_seconds <= MAX_SECONDS) {
        return Err(BenchError::Invalid {
            size,
            reason: format!(
                "the time per measurement {min_seconds} s must lie in (0, {MAX_SECONDS}]"
            ),
        });
    }
    let setup = scene(size, collision);
    let cells = setup.grid.cells();
    let mut runner = Runner::open(backend, setup, workgroup, stores)?;
    runner.run(warmup_steps.max(1))?;
    // Calibrate a batch to about a tenth of the measurement, then run whole batches.
    let t = Instant::now();
    runner.run(1)?;
    let one = t.elapsed().as_secs_f64().max(1e-6);
    let batch = ((0.1 * min_seconds / one).ceil() as usize).clamp(1, 500);
    let mut steps = 0;
    let start = Instant::now();
    while steps == 0 || start.elapsed().as_secs_f64() < min_seconds {
        runner.run(batch)?;
        steps += batch;
    }
    let seconds = start.elapsed().as_secs_f64();
    let mlups = cells as f64 * steps as f64 / seconds / 1e6;
    Ok(BenchRow {
        backend: backend.name(),
        precision: backend.precision(),
        device: runner.describe(),
        size,
        collision: collision.name(),
        steps,
        seconds,
        mlups,
        bandwidth_gb_s: mlups * 1e6 * (2 * Q * backend.value_bytes()) as f64 / 1e9,
    })
}

/// Bytes of each array of the CPU triad: 256 MiB, far beyond any cache of a machine of this
/// class (caches absorbed up to about 200 MB of LB arrays on the 2-core reference machine).
pub const TRIAD_ARRAY_BYTES: usize = 256 << 20;

/// The memory bandwidth of this machine's CPU threads, bytes per second, by a STREAM-like triad
/// a = b + s c over f64 arrays of `array_bytes` each, on the rayon pool, counted as STREAM
/// counts it (24 bytes an element: two reads and a write, no write-allocate), the same convention
/// as the 2 x 19 values of a cell update in [`BenchRow::bandwidth_gb_s`]. Best of the timed
/// passes over at least `min_seconds`.
pub fn cpu_triad_bandwidth(array_bytes: usize, min_seconds: f64) -> Result<f64, BenchError> {
    use rayon::prelude::*;
    let n = array_bytes / 8;
    if n < 1 << 16 || !(min_seconds > 0.0 && min_seconds <= MAX_SECONDS) {
        return Err(BenchError::Invalid {
            size: [n, 1, 1],
            reason: "the triad needs arrays of at least 512 KiB and a time in (0, 3600] s".into(),
        });
    }
    if let Some(avail) = crate::scene::limits::available_memory()
        && (3 * array_bytes) as u64 > avail
    {
        return Err(BenchError::TooLarge {
            size: [n, 3, 1],
            needed_mib: (3 * array_bytes as u64) >> 20,
            available_mib: avail >> 20,
        });
    }
    let mut a = vec![0.0f64; n];
    let b = vec![1.0f64; n];
    let c = vec![2.0f64; n];
    let chunk = (n / (4 * rayon::current_num_threads().max(1))).max(4096);
    let mut pass = |s: f64| {
        a.par_chunks_mut(chunk)
            .zip(b.par_chunks(chunk))
            .zip(c.par_chunks(chunk))
            .for_each(|((a, b), c)| {
                for i in 0..a.len() {
                    a[i] = b[i] + s * c[i];
                }
            });
    };
    pass(0.5);
    let mut best = f64::INFINITY;
    let start = Instant::now();
    let mut k = 0;
    while k < 3 || start.elapsed().as_secs_f64() < min_seconds {
        let t = Instant::now();
        pass(1.0 + k as f64 * 1e-3);
        best = best.min(t.elapsed().as_secs_f64());
        k += 1;
    }
    std::hint::black_box(&a);
    Ok(24.0 * n as f64 / best)
}

/// The MLUPS a bandwidth of `bytes_per_second` allows at the minimum traffic of a cell update,
/// 2 x 19 values of `value_bytes`.
pub fn roofline_mlups(bytes_per_second: f64, value_bytes: usize) -> f64 {
    bytes_per_second / (2 * Q * value_bytes) as f64 / 1e6
}

/// Measures every combination of the configuration, grid by grid.
pub fn run(cfg: &BenchConfig) -> Result<Vec<BenchRow>, BenchError> {
    let mut rows = Vec::new();
    for &size in &cfg.sizes {
        for &collision in &cfg.collisions {
            for &backend in &cfg.backends {
                rows.push(measure(
                    backend,
                    size,
                    collision,
                    cfg.warmup_steps,
                    cfg.min_seconds,
                )?);
            }
        }
    }
    Ok(rows)
}

/// Most steps a scene benchmark may time.
pub const MAX_SCENE_STEPS: u64 = 1_000_000;

/// A coupled step measured on a scene: its whole step and the stages of it, next to the
/// fluid-only rate of the benchmark box of the same size and operator on the same backend.
#[derive(Clone, Debug)]
pub struct SceneBenchRow {
    pub scene: String,
    /// cpu-f32, cpu-f64 or gpu.
    pub backend: &'static str,
    pub device: String,
    pub size: [usize; 3],
    pub steps: u64,
    /// Wall time per coupled step, milliseconds.
    pub ms_per_step: f64,
    /// The stage split over the timed steps.
    pub stages: crate::sim::StageTimes,
    /// The coupling stage's own split over the timed steps, for a scene with coupled bodies.
    pub coupling: Option<crate::coupling::CouplingTimes>,
    /// Wall time per step of the fluid alone (the periodic box of `measure`), milliseconds: the
    /// mean of `fluid_only_around`.
    pub fluid_only_ms: f64,
    /// The fluid alone measured before and after the coupled steps, milliseconds a step: how far
    /// the machine drifted meanwhile, which bounds what the ratio can say.
    pub fluid_only_around: [f64; 2],
}

impl SceneBenchRow {
    /// The coupled step's rate as a fraction of the fluid-only rate.
    pub fn coupled_ratio(&self) -> f64 {
        self.fluid_only_ms / self.ms_per_step
    }
}

impl std::fmt::Display for SceneBenchRow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [x, y, z] = self.size;
        write!(
            f,
            "scene {} on {} ({}), {x}x{y}x{z}: {:.3} ms per coupled step over {} steps, fluid alone \
             {:.3} ms ({:.3} before, {:.3} after): coupled rate {:.0} % of fluid-only\n  {}",
            self.scene,
            self.backend,
            self.device,
            self.ms_per_step,
            self.steps,
            self.fluid_only_ms,
            self.fluid_only_around[0],
            self.fluid_only_around[1],
            100.0 * self.coupled_ratio(),
            self.stages.report()
        )?;
        if let Some(c) = &self.coupling {
            write!(f, "\n  {}", c.report(self.stages.steps))?;
        }
        Ok(())
    }
}

/// Times `steps` steps of a scene's whole stepper on `backend` (after `warmup` steps), with no
/// output, and the fluid alone on the same grid and operator for `fluid_seconds` before and after.
pub fn measure_scene(
    mut plan: crate::scene::Plan,
    backend: BenchBackend,
    steps: u64,
    warmup: u64,
    fluid_seconds: f64,
) -> Result<SceneBenchRow, BenchError> {
    use crate::scene::plan::BackendChoice;
    let scene = plan.name.clone();
    let size = [
        plan.layout.grid.nx,
        plan.layout.grid.ny,
        plan.layout.grid.nz,
    ];
    let err = |message: String| BenchError::Scene {
        scene: scene.clone(),
        message,
    };
    if steps == 0 || steps > MAX_SCENE_STEPS || warmup > MAX_SCENE_STEPS {
        return Err(err(format!(
            "timed steps {steps} and warm-up steps {warmup} must lie in 1..={MAX_SCENE_STEPS} and 0..={MAX_SCENE_STEPS}"
        )));
    }
    let choice = if backend.is_gpu() {
        BackendChoice::Gpu
    } else {
        BackendChoice::Cpu
    };
    // The backend's word decides the precision and the streaming.
    plan.precision = Some(backend.stored());
    plan.streaming = backend.streaming();
    let collision = plan.collision;
    // The scene was checked for memory on its own backend.
    plan.check_memory_on(choice, &scene)
        .map_err(|e| err(e.to_string()))?;
    let cells = (size[0] * size[1] * size[2]) as f64;
    // The fluid alone before and after the scene (one lattice at a time in memory): a shared
    // machine's rate drifts by tens of percent within a minute, and the two say by how much.
    let fluid_only_ms = |b: &BenchRow| cells / (b.mlups * 1e6) * 1e3;
    let before_ms = fluid_only_ms(&measure(backend, size, collision, 3, fluid_seconds)?);
    let fluid = crate::sim::open_backend(&plan, choice)?;
    let mut sim = crate::sim::Simulation::new(plan, fluid).map_err(|e| err(e.to_string()))?;
    for _ in 0..warmup {
        sim.step().map_err(|e| err(e.to_string()))?;
    }
    // Waiting for the backend brackets the timed steps: they start from an idle device (or no
    // stream-collide in flight on the CPU) and end when the last is done. The guard, which reads
    // the fields back whole (seconds a step on a software adapter for a large array), checks the
    // run after the timing.
    let wait = |sim: &mut crate::sim::Simulation| sim.fluid_mut().finish();
    wait(&mut sim)?;
    let before = sim.stage_times();
    let coupling_before = sim.coupling_times();
    let start = Instant::now();
    for _ in 0..steps {
        sim.step().map_err(|e| err(e.to_string()))?;
    }
    wait(&mut sim)?;
    let seconds = start.elapsed().as_secs_f64();
    sim.guard().map_err(|e| err(e.to_string()))?;
    let stages = sim.stage_times().since(&before);
    let coupling = sim
        .coupling_times()
        .zip(coupling_before)
        .map(|(now, then)| now.since(&then));
    let device = sim.device();
    drop(sim);
    let after_ms = fluid_only_ms(&measure(backend, size, collision, 3, fluid_seconds)?);
    Ok(SceneBenchRow {
        scene,
        backend: backend.label(),
        device,
        size,
        steps,
        ms_per_step: seconds * 1e3 / steps as f64,
        stages,
        coupling,
        fluid_only_ms: 0.5 * (before_ms + after_ms),
        fluid_only_around: [before_ms, after_ms],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_cpu_measurement_reports_consistent_throughput_and_bandwidth() {
        let row = measure(
            BenchBackend::CpuF64,
            [8, 8, 8],
            Collision::Bgk { tau: 1.0 },
            1,
            0.01,
        )
        .expect("cpu runs");
        for bad in [[0, 8, 8], [3, 3, 3], [100_000; 3], [usize::MAX, 2, 2]] {
            let err = measure(
                BenchBackend::CpuF32,
                bad,
                Collision::Bgk { tau: 1.0 },
                1,
                0.01,
            )
            .expect_err("refused before allocating");
            assert!(err.to_string().contains(&format!("{bad:?}")), "{err}");
        }
        assert!(row.steps > 0 && row.mlups > 0.0);
        let expect = row.mlups * 1e6 * 2.0 * 19.0 * 8.0 / 1e9;
        assert!((row.bandwidth_gb_s - expect).abs() < 1e-12 * expect.max(1.0));
        assert!(row.to_string().contains("8x8x8"));
    }

    /// The roofline of a bandwidth is that bandwidth spent on 2 x 19 values a cell update: 1 GB/s
    /// carries 1e9 / 152 f32 updates a second.
    #[test]
    fn the_roofline_divides_the_bandwidth_by_the_traffic_of_a_cell_update() {
        assert!((roofline_mlups(1e9, 4) - 1e3 / 152.0).abs() < 1e-12);
        assert!((roofline_mlups(1e9, 8) - 1e3 / 304.0).abs() < 1e-12);
        let bw = cpu_triad_bandwidth(1 << 20, 0.01).expect("a small triad runs");
        assert!(bw.is_finite() && bw > 0.0);
        assert!(
            cpu_triad_bandwidth(16, 0.01).is_err(),
            "too small to mean anything"
        );
        assert!(cpu_triad_bandwidth(1 << 20, f64::NAN).is_err());
    }

    /// A scene's coupled step is timed whole, its stages fit inside it, and hostile step counts
    /// are refused before anything is built.
    #[test]
    fn a_scene_measurement_splits_its_step_and_refuses_hostile_counts() {
        let text = r#"
[domain]
size = [12, 14, 12]
periodic = ["x", "y", "z"]
[fluid]
tau = 1.0
[[particle]]
center = [6.0, 7.0, 6.0]
radius = 3.0
[output]
every = 0
"#;
        let src = crate::scene::SceneSource::parse(text, "bench.toml").expect("parses");
        let plan = crate::scene::Plan::from_scene(&src).expect("valid");
        for (steps, warmup) in [(0, 0), (MAX_SCENE_STEPS + 1, 0), (1, u64::MAX)] {
            let err = measure_scene(plan.clone(), BenchBackend::CpuF64, steps, warmup, 0.01)
                .expect_err("refused");
            assert!(err.to_string().contains("must lie in"), "{err}");
        }
        let row = measure_scene(plan, BenchBackend::CpuF64, 5, 1, 0.01).expect("runs");
        let st = &row.stages;
        assert_eq!(st.steps, 5);
        let staged = st.total();
        assert!(
            staged.as_secs_f64() * 1e3 <= row.ms_per_step * 5.0 * 1.01,
            "the stages ({staged:?}) cannot take longer than the steps: {row}"
        );
        assert!(row.fluid_only_ms > 0.0 && row.coupled_ratio() > 0.0);
        let [before, after] = row.fluid_only_around;
        assert!(
            before > 0.0 && after > 0.0 && row.fluid_only_ms == 0.5 * (before + after),
            "the fluid alone is the mean of its two measurements: {row}"
        );
    }
}
