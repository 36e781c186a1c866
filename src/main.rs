//! The `ciliasim` command line: run a scene, check it, list backends, benchmark.
//!
//! Only argument handling, progress and wiring live here; everything else is in the library.

use anyhow::{Context, Result, bail};
use ciliasim::scene::plan::BackendChoice;
use ciliasim::scene::{Plan, SceneSource};
use ciliasim::sim::{Simulation, open_backend};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "ciliasim",
    version,
    about = "Lattice Boltzmann / lattice spring simulator of actuated cilia"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene (the embedded default scene when no file is given) and write HDF5 results.
    Run {
        /// Scene file (TOML); see configs/ for examples.
        scene: Option<PathBuf>,
        /// Fluid backend: cpu, gpu or auto (overrides [run] backend).
        #[arg(long)]
        backend: Option<String>,
        /// Output HDF5 file (overrides [output] file).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Number of LB steps (overrides [run] steps).
        #[arg(long)]
        steps: Option<u64>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Continue from a checkpoint written by an earlier run of the same scene; results go to a
        /// new file (`<stem>_from_<step>.h5` unless --out is given).
        #[arg(long)]
        resume: Option<PathBuf>,
    },
    /// Check a scene file and print the derived run parameters, without running it.
    Check {
        /// Scene file (TOML); the embedded default scene when omitted.
        scene: Option<PathBuf>,
    },
    /// List the fluid backends and GPU adapters available on this machine.
    Info,
    /// Expand a parameter sweep into independent runs (scene files, manifest.tsv, a Slurm array
    /// job script) and run them here, `--jobs` at a time, unless `--write-only`.
    Sweep {
        /// Sweep file (TOML): a base scene and the values of each swept key.
        file: PathBuf,
        /// Runs at a time on this machine.
        #[arg(long, default_value_t = 1)]
        jobs: usize,
        /// Only write the run files and the job script (for `sbatch job.sbatch`).
        #[arg(long)]
        write_only: bool,
        /// Fluid backend for every run: cpu, gpu or auto.
        #[arg(long)]
        backend: Option<String>,
    },
    /// Measure fluid throughput (MLUPS and achieved bandwidth) per backend, grid and operator.
    Bench {
        /// Backends: any of cpu-f32, cpu-f64, gpu (default: all that are available).
        #[arg(long, value_delimiter = ',')]
        backend: Vec<String>,
        /// Cubic grid edges, e.g. 64,96,140 (default 64,96,140).
        #[arg(long, value_delimiter = ',')]
        size: Vec<usize>,
        /// Collision operators: any of bgk, trt, ladd (default all three).
        #[arg(long, value_delimiter = ',')]
        collision: Vec<String>,
        /// Minimum seconds of timed steps per measurement.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
    },
}

fn main() -> Result<()> {
    // Mesa's Vulkan loader prints "XDG_RUNTIME_DIR is invalid or not set" on every adapter probe
    // when the variable is missing (headless machines, batch jobs); the message is harmless but
    // reads like a failure, so point it at the temporary folder before any thread starts.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none_or(|d| !std::path::Path::new(&d).is_dir()) {
        // SAFETY: nothing else runs yet: no thread has been started and no environment is read
        // concurrently.
        unsafe { std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir()) };
    }
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    let cli = Cli::parse();
    match cli.command {
        Command::Run {
            scene,
            backend,
            out,
            steps,
            quiet,
            resume,
        } => run(scene, backend, out, steps, quiet, resume),
        Command::Check { scene } => check(scene),
        Command::Sweep {
            file,
            jobs,
            write_only,
            backend,
        } => sweep(file, jobs, write_only, backend),
        Command::Info => info(),
        Command::Bench {
            backend,
            size,
            collision,
            seconds,
        } => run_bench(backend, size, collision, seconds),
    }
}

fn load(scene: &Option<PathBuf>) -> Result<SceneSource> {
    Ok(match scene {
        Some(p) => SceneSource::read(p)?,
        None => SceneSource::default_scene(),
    })
}

fn check(scene: Option<PathBuf>) -> Result<()> {
    let src = load(&scene)?;
    let plan = Plan::from_scene(&src)?;
    let g = plan.layout.grid;
    println!("scene      {} ({})", plan.name, src.origin);
    println!(
        "box        {:?} cells, periodic {:?}",
        plan.layout.size, plan.layout.periodic
    );
    println!(
        "lattice    {} x {} x {} = {} cells (solid layers included)",
        g.nx,
        g.ny,
        g.nz,
        g.cells()
    );
    println!(
        "collision  {} (tau = {:.4}, viscosity = {:.6})",
        plan.collision.name(),
        plan.collision.tau(),
        plan.collision.viscosity()
    );
    println!("obstacles  {}", plan.shapes.len());
    if let Some(b) = &plan.bodies {
        if let Some((spec, pattern)) = &b.cilia {
            println!(
                "cilia      {} x {} at spacing {}, L = {}, b = {}, E = {}, tilt {} deg",
                pattern.count[0],
                pattern.count[1],
                pattern.spacing,
                spec.length,
                spec.width,
                spec.youngs_modulus,
                spec.tilt_deg
            );
        }
        if let Some(a) = &b.actuation {
            println!(
                "actuation  a = {:.4e}, omega = {:.4e} (period {:.0} steps)",
                a.amplitude(),
                a.angular_frequency(),
                a.period()
            );
        }
        println!("particles  {}", b.particles.len());
    }
    println!("steps      {}", plan.steps);
    println!("output     {}", plan.output_file.display());
    for w in &plan.warnings {
        println!("warning    {w}");
    }
    Ok(())
}

fn info() -> Result<()> {
    println!("backends:");
    println!(
        "  cpu   reference backend, f32 and f64, {} threads",
        rayon::current_num_threads()
    );
    let adapters = ciliasim::fluid::gpu::list_adapters();
    if adapters.is_empty() {
        println!("  gpu   {}", ciliasim::fluid::gpu::adapter::INSTALL_HINT);
    } else {
        println!("  gpu   f32, on the first of these adapters (hardware preferred to software):");
        for a in &adapters {
            println!(
                "        {} [{} {}] driver {} {}{}",
                a.name,
                a.backend,
                a.device_type,
                a.driver,
                a.driver_info,
                if a.software { " (software)" } else { "" }
            );
        }
    }
    let auto = if adapters.iter().any(|a| a.hardware) {
        "gpu on the hardware adapter (cpu if the scene asks for f64)"
    } else {
        "cpu (no hardware GPU; the CPU backend was measured faster than the software adapter)"
    };
    println!("  auto  {auto}");
    Ok(())
}

fn sweep(file: PathBuf, jobs: usize, write_only: bool, backend: Option<String>) -> Result<()> {
    if jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    if let Some(b) = &backend {
        b.parse::<BackendChoice>()
            .map_err(anyhow::Error::msg)
            .context("--backend")?;
    }
    let sweep = ciliasim::sweep::Sweep::read(&file)?;
    let exe = std::env::current_exe().context("locating the ciliasim binary")?;
    sweep.write(&exe.display().to_string())?;
    eprintln!(
        "{} runs written to {} (manifest.tsv, job.sbatch for a Slurm array)",
        sweep.runs.len(),
        sweep.out_dir.display()
    );
    if write_only {
        return Ok(());
    }
    let mut pending = sweep.runs.iter();
    let mut running: Vec<(usize, std::process::Child)> = Vec::new();
    let mut failed = Vec::new();
    let mut done = 0;
    loop {
        while running.len() < jobs {
            let Some(r) = pending.next() else { break };
            let name = r
                .scene_file
                .file_name()
                .expect("run files have names")
                .to_owned();
            let log = std::fs::File::create(r.scene_file.with_extension("log"))
                .with_context(|| format!("creating the log of run {}", r.index))?;
            let mut cmd = std::process::Command::new(&exe);
            cmd.current_dir(&sweep.out_dir)
                .arg("run")
                .arg(&name)
                .arg("--quiet");
            if let Some(b) = &backend {
                cmd.args(["--backend", b]);
            }
            let child = cmd
                .stdout(log.try_clone().context("sharing the run log")?)
                .stderr(log)
                .spawn()
                .with_context(|| format!("starting run {}", r.index))?;
            running.push((r.index, child));
        }
        if running.is_empty() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
        let mut still = Vec::new();
        for (index, mut child) in running {
            match child.try_wait().context("waiting for a run")? {
                Some(status) => {
                    done += 1;
                    let ok = status.success();
                    eprintln!(
                        "run_{index:03} {} ({done}/{})",
                        if ok { "finished" } else { "FAILED" },
                        sweep.runs.len()
                    );
                    if !ok {
                        failed.push(index);
                    }
                }
                None => still.push((index, child)),
            }
        }
        running = still;
    }
    if !failed.is_empty() {
        let list: Vec<String> = failed.iter().map(|i| format!("run_{i:03}")).collect();
        bail!(
            "{} of {} runs failed: {} (see their .log files in {})",
            failed.len(),
            sweep.runs.len(),
            list.join(", "),
            sweep.out_dir.display()
        );
    }
    Ok(())
}

fn run_bench(
    backends: Vec<String>,
    sizes: Vec<usize>,
    collisions: Vec<String>,
    seconds: f64,
) -> Result<()> {
    use ciliasim::bench::{BenchBackend, BenchConfig, BenchRow};
    use ciliasim::fluid::Collision;
    let mut cfg = BenchConfig::default();
    if !backends.is_empty() {
        cfg.backends = backends
            .iter()
            .map(|b| match b.as_str() {
                "cpu-f32" => Ok(BenchBackend::CpuF32),
                "cpu-f64" => Ok(BenchBackend::CpuF64),
                "gpu" => Ok(BenchBackend::Gpu),
                other => bail!("--backend {other}: allowed are cpu-f32, cpu-f64, gpu"),
            })
            .collect::<Result<_>>()?;
    } else if ciliasim::fluid::gpu::list_adapters().is_empty() {
        eprintln!("no GPU adapter: benchmarking the CPU backend only");
        cfg.backends.retain(|b| *b != BenchBackend::Gpu);
    }
    if !sizes.is_empty() {
        cfg.sizes = sizes.iter().map(|&n| [n, n, n]).collect();
    }
    if !collisions.is_empty() {
        let tau = 0.8;
        cfg.collisions = collisions
            .iter()
            .map(|c| match c.as_str() {
                "bgk" => Ok(Collision::Bgk { tau }),
                "trt" => Ok(Collision::Trt {
                    tau,
                    magic: ciliasim::fluid::collision::TRT_MAGIC_POISEUILLE,
                }),
                "ladd" => Ok(Collision::Ladd {
                    lambda_shear: -1.0 / tau,
                    lambda_bulk: -1.0,
                }),
                other => bail!("--collision {other}: allowed are bgk, trt, ladd"),
            })
            .collect::<Result<_>>()?;
    }
    if seconds.is_nan() || seconds <= 0.0 {
        bail!("--seconds must be positive");
    }
    cfg.min_seconds = seconds;
    println!("{}", BenchRow::HEADER);
    for &size in &cfg.sizes {
        for &collision in &cfg.collisions {
            for &backend in &cfg.backends {
                let row = ciliasim::bench::measure(
                    backend,
                    size,
                    collision,
                    cfg.warmup_steps,
                    cfg.min_seconds,
                )
                .with_context(|| format!("benchmark of {} at {size:?}", backend.name()))?;
                println!("{row}");
            }
        }
    }
    Ok(())
}

fn run(
    scene: Option<PathBuf>,
    backend: Option<String>,
    out: Option<PathBuf>,
    steps: Option<u64>,
    quiet: bool,
    resume: Option<PathBuf>,
) -> Result<()> {
    let src = load(&scene)?;
    let mut plan = Plan::from_scene(&src)?;
    if let Some(n) = steps {
        if n == 0 {
            bail!("--steps must be positive");
        }
        plan.steps = n;
    }
    if let Some(o) = &out {
        plan.output_file = o.clone();
    }
    let choice = match backend {
        Some(b) => b
            .parse::<BackendChoice>()
            .map_err(anyhow::Error::msg)
            .context("--backend")?,
        None => plan.backend,
    };
    for w in &plan.warnings {
        eprintln!("warning: {w}");
    }
    let fluid = open_backend(&plan, choice).context("opening the fluid backend")?;
    let mut sim = Simulation::new(plan.clone(), fluid).context("building the scene's bodies")?;
    if let Some(solids) = sim.solids() {
        let sp = solids.substeps();
        eprintln!(
            "solids: {} cilia, {} particles, {} Verlet substeps per fluid step (dt = {:.4}, stability limit {:.4})",
            solids.cilia().len(),
            solids.particles().len(),
            sp.substeps,
            sp.dt,
            sp.dt_limit
        );
    }
    if let Some(path) = &resume {
        let ck = ciliasim::output::read_checkpoint(path)
            .with_context(|| format!("reading checkpoint {}", path.display()))?;
        sim.restore(&ck, &src.text)
            .with_context(|| format!("resuming from {}", path.display()))?;
        if out.is_none() {
            let stem = plan
                .output_file
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            plan.output_file = plan
                .output_file
                .with_file_name(format!("{stem}_from_{}.h5", ck.step));
        }
        eprintln!("resuming at step {} from {}", ck.step, path.display());
    }
    let mut rec = output::open(&plan, &src, &sim)?;
    let first_step = sim.step_count();

    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst))
            .context("installing the Ctrl-C handler")?;
    }
    let bar = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(plan.steps)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} steps  {msg}  elapsed {elapsed}  left {eta}",
        )
        .expect("the progress template should be valid"),
    );
    let fluid_cells = plan.layout.grid.cells() as f64;
    let start = Instant::now();
    let mut status = String::from("completed");
    let result = (|| -> Result<()> {
        if plan.diagnostics_every > 0 {
            let (d, _) = sim.diagnostics()?;
            rec.diagnostics(&d)?;
        }
        let bodies_every = plan.bodies.as_ref().map(|b| b.record_every).unwrap_or(0);
        if bodies_every > 0 {
            rec.bodies(&sim)?;
        }
        while sim.step_count() < plan.steps {
            if interrupted.load(Ordering::SeqCst) {
                let ck = plan.checkpoint_file();
                ciliasim::output::write_checkpoint(&ck, &sim.checkpoint(&src.text)?)?;
                status = format!(
                    "interrupted at step {}; checkpoint {}",
                    sim.step_count(),
                    ck.display()
                );
                break;
            }
            sim.step()?;
            let n = sim.step_count();
            let last = n == plan.steps;
            let diag_due = sim.due(plan.diagnostics_every);
            let snap_due = plan.fields_every > 0 && (sim.due(plan.fields_every) || last);
            if diag_due || sim.due(plan.check_every) || snap_due {
                let (d, fields) = sim.diagnostics()?;
                if diag_due {
                    rec.diagnostics(&d)?;
                }
                if snap_due {
                    rec.snapshot(n, &plan, &fields)?;
                }
            }
            if sim.due(bodies_every) {
                rec.bodies(&sim)?;
            }
            if sim.due(plan.checkpoint_every) {
                ciliasim::output::write_checkpoint(
                    &plan.checkpoint_file(),
                    &sim.checkpoint(&src.text)?,
                )?;
            }
            if n.is_multiple_of(50) || last {
                let secs = start.elapsed().as_secs_f64();
                bar.set_position(n);
                bar.set_message(format!(
                    "{:.1} MLUPS",
                    fluid_cells * (n - first_step) as f64 / secs / 1e6
                ));
            }
        }
        Ok(())
    })();
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    if let Err(e) = &result {
        status = format!("failed: {e:#}");
    }
    rec.finish(sim.step_count(), secs, &status)?;
    result?;
    let n = sim.step_count();
    eprintln!(
        "{status}: {n} steps in {secs:.1} s ({:.1} MLUPS) on {}; results in {}",
        fluid_cells * (n - first_step) as f64 / secs.max(1e-9) / 1e6,
        sim.backend_description(),
        plan.output_file.display()
    );
    if status.starts_with("interrupted") {
        std::process::exit(130);
    }
    Ok(())
}

/// The glue between a run and the HDF5 recorder.
mod output {
    use super::*;
    use ciliasim::fluid::Fields;
    use ciliasim::output::{Diagnostics as Row, FieldGeometry, Recorder, RunMetadata};
    use ciliasim::sim::Diagnostics;

    pub struct Output {
        recorder: Option<Recorder>,
    }

    pub fn open(plan: &Plan, src: &SceneSource, sim: &Simulation) -> Result<Output> {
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
        let recorder = Recorder::create(&plan.output_file, &meta, &geometry)
            .with_context(|| format!("creating {}", plan.output_file.display()))?;
        Ok(Output {
            recorder: Some(recorder),
        })
    }

    impl Output {
        pub fn diagnostics(&mut self, d: &Diagnostics) -> Result<()> {
            let r = self
                .recorder
                .as_mut()
                .expect("the recorder should be open until finish");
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
            let r = self
                .recorder
                .as_mut()
                .expect("the recorder should be open until finish");
            r.write_snapshot(step, step as f64, &density, &velocity)?;
            Ok(())
        }

        /// One record of every body: tip positions, particle centre, velocity and force, and the
        /// sampled node positions, each as a row of an extendable series under /bodies.
        pub fn bodies(&mut self, sim: &Simulation) -> Result<()> {
            let Some(solids) = sim.solids() else {
                return Ok(());
            };
            let r = self
                .recorder
                .as_mut()
                .expect("the recorder should be open until finish");
            r.append_series("bodies", "step", &[sim.step_count() as f64])?;
            if !solids.cilia().is_empty() {
                r.append_series("bodies/cilia", "tip_position", &solids.tip_positions())?;
            }
            for (i, p) in solids.particle_states().iter().enumerate() {
                let g = format!("bodies/particle_{i}");
                r.append_series(&g, "center", &p.center.to_array())?;
                r.append_series(&g, "velocity", &p.velocity.to_array())?;
                r.append_series(&g, "force", &p.force.to_array())?;
            }
            let bodies = solids.cilia().len() + solids.particles().len();
            for b in 0..bodies {
                if let Some(x) = solids.sampled_nodes(b) {
                    r.append_series("bodies/nodes", &format!("body_{b}"), &x)?;
                }
            }
            Ok(())
        }

        pub fn finish(&mut self, steps: u64, secs: f64, status: &str) -> Result<()> {
            if let Some(r) = self.recorder.take() {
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
}
