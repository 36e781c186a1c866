//! The `ciliasim` command line: run a scene, check it, list backends, benchmark.
//!
//! Only argument handling, progress and wiring live here; everything else is in the library,
//! except the binary's own modules under `src/cli/` (stopping a run on a signal).

use anyhow::{Context, Result, bail};
use ciliasim::fluid::Fields;
use ciliasim::output::CheckpointOut;
use ciliasim::scene::plan::BackendChoice;
use ciliasim::scene::{Plan, SceneSource};
use ciliasim::sim::measure::{Measurements, StepRecords};
use ciliasim::sim::run::{Outcome, Run, RunSink, SinkError};
use ciliasim::sim::{Diagnostics, Simulation, Stage, open_backend};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The command line's own modules.
mod cli {
    pub mod stop;
}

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
    Run(RunArgs),
    /// Check a scene file and print the derived run parameters, without running it.
    Check {
        /// Scene file (TOML); the embedded default scene when omitted.
        scene: Option<PathBuf>,
    },
    /// List the fluid backends and GPU adapters available on this machine.
    Info,
    /// Draw PNG figures of results files: diagnostics, particle trajectories, cilium tips and
    /// shapes, the mid-plane velocity of the last snapshot, and (across files) the measured
    /// wall-normal velocity against height.
    Plot {
        /// Results files (HDF5) written by `run`.
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Folder for the figures, `<file stem>_<figure>.png`.
        #[arg(long, default_value = ".")]
        out: PathBuf,
        /// Axis units: lattice, or si through each run's [units] reference.
        #[arg(long, default_value = "lattice")]
        units: String,
    },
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
        /// Let every run replace its existing results file (`run --force`).
        #[arg(long)]
        force: bool,
    },
    /// Measure fluid throughput (MLUPS and achieved bandwidth) per backend, grid and operator.
    Bench {
        /// Backends: any of cpu-f32, cpu-f64, gpu, gpu-f16, and each with -in-place for one
        /// lattice streamed in place (gpu-in-place, gpu-f16-in-place); default: cpu-f32, cpu-f64
        /// and gpu where there is an adapter.
        #[arg(long, value_delimiter = ',')]
        backend: Vec<String>,
        /// Cubic grid edges, e.g. 64,96,140 (default 64,96,140).
        #[arg(long, value_delimiter = ',')]
        size: Vec<usize>,
        /// Collision operators: any of bgk, trt, ladd, mrt (default all four).
        #[arg(long, value_delimiter = ',')]
        collision: Vec<String>,
        /// Minimum seconds of timed steps per measurement.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Measure the memory bandwidth first (a triad on the CPU, a copy kernel on the GPU
        /// adapter) and print each row's MLUPS against the roofline it implies.
        #[arg(long)]
        roofline: bool,
        /// Instead of the fluid box: time a scene's whole coupled step (no output) on each
        /// backend, with its stage split and the fluid-only rate of the same grid.
        #[arg(long)]
        scene: Option<PathBuf>,
        /// Timed steps of `--scene` (after 20 warm-up steps).
        #[arg(long, default_value_t = 200)]
        steps: u64,
        /// GPU backends: time the stream-collide kernel in each of these workgroup sizes
        /// (powers of two from 32 to the adapter's limit), one row each, instead of the
        /// adapter's default; `all` for 32,64,128,256.
        #[arg(long, value_delimiter = ',')]
        workgroup: Vec<String>,
    },
    /// Run a study of the numerics: `accuracy` runs reference problems across resolution, wall
    /// scheme, collision operator, precision, substeps, surface weighting and backend, and writes
    /// error against wall time and memory (accuracy.csv, accuracy.md, PNG figures).
    Study {
        #[command(subcommand)]
        which: StudyCommand,
    },
}

#[derive(Subcommand)]
enum StudyCommand {
    /// Error against cost: Poiseuille flow, the drag of a sphere array, a shortened cilia drift.
    Accuracy {
        /// Folder for accuracy.csv, accuracy.md and the figures.
        #[arg(long, default_value = "study")]
        out: PathBuf,
        /// The smallest cases of each axis only (a first look; minutes in a release build).
        #[arg(long)]
        quick: bool,
        /// Problems: any of poiseuille, sphere_drag, cilia_drift (default all three).
        #[arg(long, value_delimiter = ',')]
        problem: Vec<String>,
        /// Backends: any of cpu, gpu (default cpu).
        #[arg(long, value_delimiter = ',')]
        backend: Vec<String>,
        /// Collision operators by scene name (default bgk, trt, ladd, mrt).
        #[arg(long, value_delimiter = ',')]
        collision: Vec<String>,
        /// Periods of each cilia drift case, the first a start-up transient (2 to 50).
        #[arg(long, default_value_t = 3)]
        cilia_periods: u32,
    },
    /// Brownian motion of a shell particle in the fluctuating fluid: its diffusion coefficient
    /// against the Einstein relation and Stokes-Einstein with the finite-box correction.
    Brownian {
        /// Edge of the periodic cube, cells (8 to 64).
        #[arg(long = "box", default_value_t = 16)]
        box_size: usize,
        /// Particle radius, cells (2 to box / 3).
        #[arg(long, default_value_t = 4.0)]
        radius: f64,
        /// Steps recorded for the diffusion (the MSD fit needs many times its window).
        #[arg(long, default_value_t = 150_000)]
        steps: u64,
        /// k_B T in lattice units.
        #[arg(long, default_value_t = 1e-4)]
        kt: f64,
        /// Seed of the thermal draws.
        #[arg(long, default_value_t = 7)]
        seed: u32,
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
    // The command runs on a worker of the thread pool rather than beside it: a parallel loop
    // called from outside the pool hands its work over and sleeps until it is done, and on the
    // 2-core reference machine waking the pool that way cost 100-200 us a loop after a serial
    // stretch (40 us from inside the pool), of which a coupled step runs about ten.
    let pool = rayon::ThreadPoolBuilder::new()
        .build()
        .context("could not start the thread pool")?;
    pool.install(|| dispatch(cli))
}

fn dispatch(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Run(args) => run(args),
        Command::Check { scene } => check(scene),
        Command::Sweep {
            file,
            jobs,
            write_only,
            backend,
            force,
        } => sweep(file, jobs, write_only, backend, force),
        Command::Info => info(),
        Command::Plot { files, out, units } => plot(files, out, units),
        Command::Bench {
            backend,
            size,
            collision,
            seconds,
            roofline,
            scene,
            steps,
            workgroup,
        } => match scene {
            Some(_) if !workgroup.is_empty() => {
                bail!("--workgroup times the fluid box; it cannot be combined with --scene")
            }
            Some(scene) => run_scene_bench(backend, &scene, steps),
            None => run_bench(backend, size, collision, seconds, roofline, workgroup),
        },
        Command::Study { which } => study(which),
    }
}

fn study(which: StudyCommand) -> Result<()> {
    use ciliasim::study::accuracy::{self, AccuracyConfig, Extent, Problem};
    let (out, quick, problem, backend, collision, cilia_periods) = match which {
        StudyCommand::Accuracy {
            out,
            quick,
            problem,
            backend,
            collision,
            cilia_periods,
        } => (out, quick, problem, backend, collision, cilia_periods),
        StudyCommand::Brownian {
            box_size,
            radius,
            steps,
            kt,
            seed,
        } => return brownian(box_size, radius, steps, kt, seed),
    };
    let mut cfg = AccuracyConfig::new(if quick { Extent::Quick } else { Extent::Full });
    if !problem.is_empty() {
        cfg.problems = problem
            .iter()
            .map(|p| Problem::parse(p).map_err(anyhow::Error::msg))
            .collect::<Result<_>>()
            .context("--problem")?;
    }
    if !backend.is_empty() {
        cfg.backends = backend
            .iter()
            .map(|b| match b.as_str() {
                "cpu" => Ok(BackendChoice::Cpu),
                "gpu" => Ok(BackendChoice::Gpu),
                other => bail!("--backend {other}: allowed are cpu and gpu"),
            })
            .collect::<Result<_>>()?;
    }
    if !collision.is_empty() {
        for c in &collision {
            accuracy::check_collision(c).with_context(|| format!("--collision {c}"))?;
        }
        cfg.collisions = collision;
    }
    cfg.cilia_periods = cilia_periods;
    let start = Instant::now();
    let results = accuracy::run(&cfg, |so_far| {
        let Some(r) = so_far.last() else {
            return Ok(());
        };
        eprintln!(
            "[{:>7.1} s] {} {} {} {} {} {} {}: value {:.3e}, error {:.2e}{} in {} steps, {:.2} s",
            start.elapsed().as_secs_f64(),
            r.problem.name(),
            r.resolution,
            r.wall,
            r.collision,
            r.precision,
            r.backend,
            r.weighting,
            r.value,
            r.error,
            match (&r.stopped, r.settled) {
                (Some(why), _) => format!(" (stopped: {why})"),
                (None, true) => String::new(),
                (None, false) => " (not settled)".into(),
            },
            r.steps,
            r.seconds
        );
        // The tables as they stand, so that an interrupted study keeps its finished cases.
        accuracy::write_tables(&out, so_far).map(|_| ())
    })?;
    for path in accuracy::write(&out, &results)? {
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// `ciliasim study brownian`: one measurement, printed.
fn brownian(box_size: usize, radius: f64, steps: u64, kt: f64, seed: u32) -> Result<()> {
    use ciliasim::study::brownian::{BrownianCase, measure};
    let case =
        BrownianCase::for_box(box_size, radius, steps, kt, seed).map_err(anyhow::Error::msg)?;
    eprintln!(
        "friction run of {} steps, then {} + {} steps with kT = {kt:e}; MSD fitted over lags {} to {}",
        case.friction_steps, case.warmup, case.steps, case.lags.0, case.lags.1
    );
    let r = measure(&case).map_err(anyhow::Error::msg)?;
    println!(
        "L = {box_size}, R = {radius}, solid fraction {:.4}: zeta_p = {:.4}, m_p / M_f = {:.4}",
        r.solid_fraction, r.zeta_p, r.mass_ratio
    );
    println!("D_p = {:.4e} +- {:.2e} (batch means)", r.d_p, r.d_p_err);
    println!(
        "Einstein: D_p zeta_p (1 + m_p / M_f) / kT = {:.3} +- {:.3} (expected 1)",
        r.einstein_ratio, r.einstein_ratio_err
    );
    println!(
        "Stokes-Einstein with the finite-box correction: D_p / D_SE = {:.3} +- {:.3}",
        r.stokes_einstein_ratio,
        r.stokes_einstein_ratio * r.d_p_err / r.d_p
    );
    println!("wall time {:.0} s", r.wall_seconds);
    Ok(())
}

fn load(scene: &Option<PathBuf>) -> Result<SceneSource> {
    Ok(match scene {
        Some(p) => SceneSource::read(p)?,
        None => SceneSource::default_scene(),
    })
}

/// What a GPU run keeps on the device, for `check`: the population lattices at their stored
/// precision (the adapter's own limits are checked when the run opens it). `None` for a run that
/// may be on the CPU.
fn device_line(plan: &ciliasim::scene::Plan) -> Option<String> {
    use ciliasim::scene::plan::{BackendChoice, Precision};
    if plan.backend != BackendChoice::Gpu && !plan.gpu_only() {
        return None;
    }
    let cells = plan.layout.grid.cells() as u64;
    let (value, kind) = match plan.precision {
        Some(Precision::F16) => (2, "16-bit"),
        _ => (4, "f32"),
    };
    let copies = plan.streaming.copies();
    let lattices = plan.streaming.words();
    let bytes = copies * ciliasim::lattice::Q as u64 * cells * value;
    Some(format!(
        "populations {} MiB ({lattices} of {kind} values, {cells} cells); the adapter's \
         limits are checked when the run opens it",
        bytes >> 20
    ))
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
    if let Some(f) = &plan.fluctuations {
        println!(
            "thermal    kT = {:e}, seed {}: thermal speed sqrt(kT / rho0) = {:.3e} cells/step",
            f.kt,
            f.seed,
            (f.kt / plan.rho0).sqrt()
        );
    }
    if let Some(w) = plan.workgroup {
        println!("workgroup  {w} threads per stream-collide workgroup on the GPU backend");
    }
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
        if let Some(g) = &b.gravity {
            let free = b
                .particles
                .iter()
                .filter(|p| p.motion == ciliasim::scene::bodies::ParticleMotion::Free)
                .count();
            println!("gravity    {}", g.describe(free));
        }
        println!(
            "coupling   {}",
            if b.coupled {
                "two-way with the fluid (moving links, covered and uncovered cells)"
            } else {
                "none: the bodies move as in vacuum (solid.coupled = false)"
            }
        );
    }
    println!("steps      {}", plan.steps);
    let solids = plan
        .bodies
        .as_ref()
        .map(|b| {
            let lengths = plan.layout.size.map(|n| n as f64);
            ciliasim::sim::solids::SolidStage::new(b, lengths, plan.layout.periodic)
        })
        .transpose()
        .context("building the scene's bodies")?;
    println!(
        "stages     {}",
        Stage::list(&ciliasim::sim::run_stages(&plan, solids.as_ref()))
    );
    print_scales(&plan);
    let m = plan.memory;
    println!(
        "memory     about {} MiB (fluid {}, checkpoint buffers {}, links {}, bodies {})",
        m.total() >> 20,
        m.fluid >> 20,
        m.checkpoint >> 20,
        m.links >> 20,
        m.bodies >> 20
    );
    if let Some(line) = device_line(&plan) {
        println!("device     {line}");
    }
    println!("output     {}", plan.output_file.display());
    for w in &plan.warnings {
        println!("warning    {w}");
    }
    for (path, what) in [
        (plan.output_file.clone(), "results file"),
        (plan.checkpoint_file(), "checkpoint"),
    ] {
        if path.exists() {
            println!(
                "note       the {what} {} exists: `run` refuses to replace it without --force",
                path.display()
            );
        }
    }
    Ok(())
}

/// The physical scales of `[units]` beside the lattice ones.
fn print_scales(plan: &Plan) {
    let sc = &plan.scale;
    let u = sc.units;
    println!(
        "units      {} stands for {} um, in a fluid of nu = {:e} m^2/s, rho = {} kg/m^3 ([units])",
        sc.reference,
        sc.reference_length_m * 1e6,
        sc.viscosity_m2_s,
        sc.density_kg_m3
    );
    let row = |what: &str, lattice: String, si: String| {
        println!("           {what:<12}{lattice:<26}= {si}");
    };
    row(
        "cell size",
        "1 cell".into(),
        format!("{:.4} um", u.length_to_si(1.0) * 1e6),
    );
    row(
        "time step",
        "1 step".into(),
        format!("{:.4e} s", u.time_to_si(1.0)),
    );
    row(
        "velocity",
        "1 cell/step".into(),
        format!("{:.4e} um/s", u.velocity_to_si(1.0) * 1e6),
    );
    row(
        "force",
        "1 (lattice)".into(),
        format!("{:.4e} pN", u.force_to_si(1.0) * 1e12),
    );
    row(
        "viscosity",
        format!("{:.6}", sc.viscosity_lattice),
        format!("{:.4e} m^2/s", u.viscosity_to_si(sc.viscosity_lattice)),
    );
    if let Some(f) = &plan.fluctuations {
        // Energy is force times length.
        let joules = f.kt * u.force_to_si(1.0) * u.length_to_si(1.0);
        const BOLTZMANN: f64 = 1.380_649e-23;
        row(
            "thermal kT",
            format!("{:e}", f.kt),
            format!("{joules:.4e} J, k_B T at T = {:.4e} K", joules / BOLTZMANN),
        );
    }
    if let Some(a) = plan.bodies.as_ref().and_then(|b| b.actuation.as_ref()) {
        let per_step = a.angular_frequency() / (2.0 * std::f64::consts::PI);
        row(
            "beat",
            format!("{per_step:.4e} /step"),
            format!(
                "{:.4} Hz (period {:.4} ms)",
                u.frequency_to_si(per_step),
                u.time_to_si(a.period()) * 1e3
            ),
        );
        row(
            "tip force",
            format!("{:.4e}", a.amplitude()),
            format!("{:.4} pN", u.force_to_si(a.amplitude()) * 1e12),
        );
    }
    if let Some(p) = plan.bodies.as_ref().and_then(|b| b.particles.first()) {
        row(
            "particle 0",
            format!("radius {} cells", p.spec.radius),
            format!("{:.4} um", u.length_to_si(p.spec.radius) * 1e6),
        );
    }
    row(
        "run",
        format!("{} steps", plan.steps),
        format!("{:.4} ms", u.time_to_si(plan.steps as f64) * 1e3),
    );
}

#[cfg(feature = "hdf5")]
fn plot(files: Vec<PathBuf>, out: PathBuf, units: String) -> Result<()> {
    use ciliasim::plot::{PlotOptions, UnitSystem, plot_files};
    let units: UnitSystem = units
        .parse()
        .map_err(|e: String| anyhow::anyhow!("--units: {e}"))?;
    let report = plot_files(
        &files,
        &PlotOptions {
            out_dir: out,
            units,
        },
    )?;
    for p in &report.written {
        println!("wrote    {}", p.display());
    }
    for s in &report.skipped {
        println!(
            "skipped  {} of {}: {}",
            s.figure,
            s.file.display(),
            s.reason
        );
    }
    let faults = report.skipped.iter().filter(|s| s.fault).count();
    if faults > 0 {
        bail!("{faults} figures could not be drawn from faulty data (see the skipped lines above)");
    }
    Ok(())
}

#[cfg(not(feature = "hdf5"))]
fn plot(_files: Vec<PathBuf>, _out: PathBuf, _units: String) -> Result<()> {
    bail!("this ciliasim was built without HDF5 support, so it cannot read results files to plot")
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

fn sweep(
    file: PathBuf,
    jobs: usize,
    write_only: bool,
    backend: Option<String>,
    force: bool,
) -> Result<()> {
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
    sweep.write(backend.as_deref())?;
    eprintln!(
        "{} runs written to {} (manifest.tsv, job.sbatch for a Slurm array)",
        sweep.runs.len(),
        sweep.out_dir.display()
    );
    if write_only {
        return Ok(());
    }
    use ciliasim::sweep::CaseState;
    let states = sweep.states();
    let mut todo = Vec::new();
    for (r, state) in sweep.runs.iter().zip(&states) {
        match state {
            CaseState::Complete if !force => {
                eprintln!("run_{:03} skipped: its results are complete", r.index)
            }
            CaseState::Incomplete(why) if !force => {
                eprintln!("run_{:03} runs again from its start: {why}", r.index);
                todo.push((r, true));
            }
            _ => todo.push((r, force)),
        }
    }
    // A stop request (Ctrl-C, SIGTERM) stops starting runs and passes one interrupt to each run
    // in progress, which checkpoints and records its status; the runs are in process groups of
    // their own, so that a Ctrl-C at the terminal reaches them only once, through here.
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, std::sync::atomic::Ordering::SeqCst))
            .context("installing the Ctrl-C handler")?;
    }
    let total = todo.len();
    let mut pending = todo.into_iter();
    let mut running: Vec<(usize, std::process::Child)> = Vec::new();
    let mut failed = Vec::new();
    let mut interrupted = false;
    let mut done = 0;
    loop {
        if stop.load(std::sync::atomic::Ordering::SeqCst) && !interrupted {
            interrupted = true;
            eprintln!(
                "stop requested: no new runs; interrupting the {} in progress",
                running.len()
            );
            for (_, child) in &running {
                // SAFETY: kill only sends a signal to our own child's process id.
                unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
            }
        }
        while running.len() < jobs && !interrupted {
            let Some((r, replace)) = pending.next() else {
                break;
            };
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
            if replace {
                cmd.arg("--force");
            }
            use std::os::unix::process::CommandExt;
            let child = cmd
                .process_group(0)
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
                    let what = if ok {
                        "finished"
                    } else if status.code() == Some(cli::stop::EXIT_INTERRUPTED) {
                        "interrupted (its checkpoint is kept; the next sweep runs it again)"
                    } else {
                        "FAILED"
                    };
                    eprintln!("run_{index:03} {what} ({done}/{total})");
                    if !ok && status.code() != Some(cli::stop::EXIT_INTERRUPTED) {
                        failed.push(index);
                    }
                }
                None => still.push((index, child)),
            }
        }
        running = still;
    }
    let summary = sweep.write_summary()?;
    eprintln!("summary of every case in {}", summary.display());
    if interrupted {
        eprintln!("sweep interrupted: rerun the same command to finish the remaining cases");
        std::process::exit(cli::stop::EXIT_INTERRUPTED);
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

fn run_scene_bench(backends: Vec<String>, scene: &std::path::Path, steps: u64) -> Result<()> {
    use ciliasim::bench::BenchBackend;
    let plan = Plan::from_scene(&SceneSource::read(scene)?)?;
    let backends = if backends.is_empty() {
        vec!["cpu-f32".to_string()]
    } else {
        backends
    };
    for b in &backends {
        let backend: BenchBackend = b.parse().map_err(anyhow::Error::msg)?;
        let row = ciliasim::bench::measure_scene(plan.clone(), backend, steps, 20, 2.0)?;
        println!("{row}");
    }
    Ok(())
}

fn run_bench(
    backends: Vec<String>,
    sizes: Vec<usize>,
    collisions: Vec<String>,
    seconds: f64,
    roofline: bool,
    workgroups: Vec<String>,
) -> Result<()> {
    use ciliasim::bench::{BenchBackend, BenchConfig, BenchRow};
    let workgroups = parse_workgroups(&workgroups)?;
    use ciliasim::fluid::Collision;
    let mut cfg = BenchConfig::default();
    if !backends.is_empty() {
        cfg.backends = backends
            .iter()
            .map(|b| b.parse::<BenchBackend>().map_err(anyhow::Error::msg))
            .collect::<Result<_>>()?;
    } else if ciliasim::fluid::gpu::list_adapters().is_empty() {
        eprintln!("no GPU adapter: benchmarking the CPU backend only");
        cfg.backends.retain(|b| !b.is_gpu());
    }
    if !workgroups.is_empty() && !cfg.backends.iter().any(|b| b.is_gpu()) {
        bail!(
            "--workgroup sizes the GPU's stream-collide kernel and applies to the GPU backends \
             only; none of the backends benchmarked is one (add --backend gpu)"
        );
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
                "mrt" => Ok(Collision::Mrt {
                    tau,
                    rates: ciliasim::fluid::collision::MrtRates::DHUMIERES_2002,
                }),
                other => bail!("--collision {other}: allowed are bgk, trt, ladd, mrt"),
            })
            .collect::<Result<_>>()?;
    }
    if seconds.is_nan() || seconds <= 0.0 {
        bail!("--seconds must be positive");
    }
    cfg.min_seconds = seconds;
    // Bytes per second of each kind of device, when the roofline is asked for.
    let mut cpu_bw = None;
    let mut gpu_bw = None;
    if roofline {
        let bw = ciliasim::bench::cpu_triad_bandwidth(
            ciliasim::bench::TRIAD_ARRAY_BYTES,
            seconds.min(10.0),
        )
        .context("the CPU triad")?;
        println!(
            "CPU triad ({} threads, 3 x {} MiB f64): {:.2} GB/s; roofline {:.1} MLUPS f32, {:.1} f64",
            rayon::current_num_threads(),
            ciliasim::bench::TRIAD_ARRAY_BYTES >> 20,
            bw / 1e9,
            ciliasim::bench::roofline_mlups(bw, 4),
            ciliasim::bench::roofline_mlups(bw, 8)
        );
        cpu_bw = Some(bw);
        if cfg.backends.iter().any(|b| b.is_gpu()) {
            let gpu = ciliasim::fluid::gpu::GpuDevice::open().context("opening the GPU adapter")?;
            let bw =
                ciliasim::fluid::gpu::bandwidth::copy_bandwidth(&gpu, 512 << 20, seconds.min(10.0))
                    .context("the GPU copy kernel")?;
            println!(
                "GPU copy on {}: {:.2} GB/s; roofline {:.1} MLUPS f32",
                gpu.adapter().name,
                bw / 1e9,
                ciliasim::bench::roofline_mlups(bw, 4)
            );
            gpu_bw = Some(bw);
        }
    }
    println!(
        "{}{}",
        BenchRow::HEADER,
        if roofline { "  roofline  % of it" } else { "" }
    );
    for &size in &cfg.sizes {
        for &collision in &cfg.collisions {
            for &backend in &cfg.backends {
                // A CPU backend has no workgroup; a GPU one runs each size asked for.
                let sizes: Vec<Option<u32>> = if backend.is_gpu() && !workgroups.is_empty() {
                    workgroups.iter().map(|&w| Some(w)).collect()
                } else {
                    vec![None]
                };
                for workgroup in sizes {
                    let row = ciliasim::bench::measure_workgroup(
                        backend,
                        size,
                        collision,
                        cfg.warmup_steps,
                        cfg.min_seconds,
                        workgroup,
                    )
                    .with_context(|| format!("benchmark of {} at {size:?}", backend.name()))?;
                    let bw = if backend.is_gpu() { gpu_bw } else { cpu_bw };
                    match bw {
                        Some(bw) => {
                            let top = ciliasim::bench::roofline_mlups(bw, backend.value_bytes());
                            println!("{row}  {top:>8.1}  {:>6.1} %", 100.0 * row.mlups / top);
                        }
                        None => println!("{row}"),
                    }
                }
            }
        }
    }
    Ok(())
}

/// The sizes of `bench --workgroup`: `all` for the candidates, otherwise numbers (each checked
/// against the adapter when its backend opens). At most 16, so a list cannot set the run's length.
fn parse_workgroups(list: &[String]) -> Result<Vec<u32>> {
    use ciliasim::fluid::gpu::workgroup::CANDIDATES;
    if list.iter().any(|w| w == "all") {
        return Ok(CANDIDATES.to_vec());
    }
    if list.len() > 16 {
        bail!(
            "--workgroup lists {} sizes; at most 16 are allowed",
            list.len()
        );
    }
    list.iter()
        .map(|w| {
            w.parse::<u32>().map_err(|_| {
                anyhow::anyhow!(
                    "--workgroup {w}: a workgroup size is a power of two from 32 to the adapter's \
                     limit, or `all`"
                )
            })
        })
        .collect()
}

/// The arguments of `ciliasim run`.
#[derive(clap::Args)]
struct RunArgs {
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
    /// Replace an existing results file and checkpoint of the same name (never the scene file
    /// or the checkpoint resumed from, and never the file of a run still writing it).
    #[arg(long)]
    force: bool,
    /// Seconds a stop request (Ctrl-C, SIGTERM) waits for the current step to end before the
    /// run is stopped at once; a second signal stops it at once.
    #[arg(long, default_value_t = 20.0)]
    grace: f64,
}

fn run(args: RunArgs) -> Result<()> {
    let RunArgs {
        scene,
        backend,
        out,
        steps,
        quiet,
        resume,
        force,
        grace,
    } = args;
    let src = load(&scene)?;
    let mut plan = Plan::from_scene(&src)?;
    if let Some(n) = steps {
        let max = ciliasim::scene::limits::MAX_STEPS;
        if n == 0 || n > max {
            bail!(
                "--steps {n}: give 1 to 2^53 = {max} steps (times are stored as f64 step counts)"
            );
        }
        plan.steps = n;
    }
    if let Some(o) = &out {
        if let Some(allowed) = ciliasim::scene::plan::output_path_problem(o, scene.as_deref()) {
            bail!("--out {}: use {allowed}", o.display());
        }
        plan.output_file = o.clone();
    }
    if !(grace.is_finite() && (0.0..=86_400.0).contains(&grace)) {
        bail!("--grace {grace}: give 0 to 86400 seconds");
    }
    let choice = match backend {
        Some(b) => b
            .parse::<BackendChoice>()
            .map_err(anyhow::Error::msg)
            .context("--backend")?,
        None => plan.backend,
    };
    if choice != plan.backend {
        // The scene was checked on its own backend; the host needs differ between them.
        plan.check_memory_on(choice, &src.origin)?;
    }
    for w in &plan.warnings {
        eprintln!("warning: {w}");
    }
    let fluid = open_backend(&plan, choice).context("opening the fluid backend")?;
    let mut sim = Simulation::new(plan.clone(), fluid).context("building the scene's bodies")?;
    if let Some(solids) = sim.solids() {
        let sp = solids.substeps();
        eprintln!(
            "solids: {} cilia, {} particles, {} Verlet substeps per fluid step (dt = {:.4}, stability limit {:.4}), {}",
            solids.cilia().len(),
            solids.particles().len(),
            sp.substeps,
            sp.dt,
            sp.dt_limit,
            if sim.coupling().is_some() {
                "coupled to the fluid"
            } else {
                "in vacuum (solid.coupled = false)"
            }
        );
    }
    if let Some(path) = &resume {
        let ck = ciliasim::output::open_checkpoint(path, &sim.checkpoint_layout(&src.text))
            .with_context(|| format!("reading checkpoint {}", path.display()))?;
        sim.restore_from(&ck)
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
    let inputs: Vec<&std::path::Path> = scene.iter().chain(&resume).map(|p| p.as_path()).collect();
    ciliasim::output::RunFiles::claim(&plan.output_file, &plan.checkpoint_file(), &inputs, force)?;
    let rec = output::open(&plan, &src, &sim, force)?;
    let first_step = sim.step_count();
    let mut run = Run::new(sim, &src.text);
    eprintln!("stages: {}", Stage::list(&run.stages()));

    let stop = cli::stop::install(Duration::from_secs_f64(grace), rec.hard_stop())
        .context("installing the Ctrl-C handler")?;
    stop.set_step(first_step);
    // A write past `ulimit -f` then fails with an error the recorder reports, instead of the
    // signal killing the process mid-write (the recorder checks the room before each record).
    // SAFETY: setting a signal to be ignored is async-signal-safe and affects nothing else.
    unsafe { libc::signal(libc::SIGXFSZ, libc::SIG_IGN) };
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
    let mut sink = RunOutput {
        rec,
        plan: &plan,
        stop: &stop,
        bar,
        start,
        first_step,
        fluid_cells,
        period_message: String::new(),
    };
    let result = run.run(&mut sink).map_err(anyhow::Error::new);
    let RunOutput { mut rec, bar, .. } = sink;
    let status = match &result {
        Ok(Outcome::Completed) => "completed".to_string(),
        Ok(Outcome::Interrupted { step }) => format!(
            "interrupted at step {step}; checkpoint {}",
            plan.checkpoint_file().display()
        ),
        Err(e) => format!("failed: {e:#}"),
    };
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    let sim = run.simulation();
    if let Some(m) = run.measurements() {
        // The averages so far, whatever the end: an interrupted run keeps what it measured.
        if let Err(e) = rec.measurements(&StepRecords::default(), &m.summary()) {
            eprintln!("warning: the measurement summary could not be written: {e:#}");
        }
    }
    let finished = rec.finish(sim.step_count(), secs, &status);
    // The run's own error comes first: a failed final status (a full disk, say) is secondary.
    match (&result, finished) {
        (Ok(_), Err(f)) => return Err(f.context("recording the final status")),
        (Err(_), Err(f)) => {
            eprintln!("warning: the final status could not be recorded either: {f:#}")
        }
        _ => {}
    }
    let outcome = result?;
    let n = sim.step_count();
    eprintln!(
        "{status}: {n} steps in {secs:.1} s ({:.1} MLUPS) on {}; results in {}",
        fluid_cells * (n - first_step) as f64 / secs.max(1e-9) / 1e6,
        sim.backend_description(),
        plan.output_file.display()
    );
    if let Some(m) = run.measurements() {
        let sm = m.summary();
        eprintln!(
            "measurements: {} periods, {} after the transient; mean U R Sp^4/nu = ({:.4}, {:.4}, {:.4}) at mean \
             height {:.2}, actuation work {:.4e} per period, efficiency {:.3e}; displacement ({:.3}, {:.3}, {:.3})",
            sm.periods_measured,
            sm.periods_averaged,
            sm.mean_normalised_velocity[0],
            sm.mean_normalised_velocity[1],
            sm.mean_normalised_velocity[2],
            sm.mean_height,
            sm.mean_actuation_work,
            sm.mean_efficiency,
            sm.displacement[0],
            sm.displacement[1],
            sm.displacement[2]
        );
    }
    if let Some(c) = sim.coupling_stats() {
        eprintln!(
            "coupling: {} cells covered, {} moving links; {}",
            c.covered,
            c.links,
            sim.stage_times().report()
        );
    }
    if let Outcome::Interrupted { .. } = outcome {
        std::process::exit(cli::stop::EXIT_INTERRUPTED);
    }
    Ok(())
}

/// Where `ciliasim run` hands a run's records: the results file, the progress bar, and the stop
/// requests of the signal handler.
struct RunOutput<'a> {
    rec: output::Output,
    /// The plan as the command line changed it (its output file, when resumed).
    plan: &'a Plan,
    stop: &'a cli::stop::StopControl,
    bar: indicatif::ProgressBar,
    start: Instant,
    first_step: u64,
    fluid_cells: f64,
    /// The last period measured, for the progress bar.
    period_message: String,
}

impl RunSink for RunOutput<'_> {
    fn stop_requested(&mut self) -> bool {
        let requested = self.stop.requested();
        if requested {
            self.stop.begin_orderly_stop();
        }
        requested
    }

    fn reached(&mut self, step: u64) {
        self.stop.set_step(step);
    }

    fn progress(&mut self, step: u64) {
        let secs = self.start.elapsed().as_secs_f64();
        self.bar.set_position(step);
        self.bar.set_message(format!(
            "{:.1} MLUPS{}",
            self.fluid_cells * (step - self.first_step) as f64 / secs / 1e6,
            self.period_message
        ));
    }

    fn measurement_setup(&mut self, m: &Measurements) -> Result<(), SinkError> {
        Ok(self.rec.measurement_setup(m)?)
    }

    fn diagnostics(&mut self, d: &Diagnostics) -> Result<(), SinkError> {
        Ok(self.rec.diagnostics(d)?)
    }

    fn snapshot(&mut self, step: u64, fields: &Fields) -> Result<(), SinkError> {
        Ok(self.rec.snapshot(step, self.plan, fields)?)
    }

    fn measurements(&mut self, records: &StepRecords, m: &Measurements) -> Result<(), SinkError> {
        self.rec.measurements(records, &m.summary())?;
        if let Some(p) = records.periods.last() {
            self.period_message = format!(
                "  period {}: U R Sp^4/nu = ({:.3}, {:.3}, {:.3}) at y = {:.1}",
                p.index,
                p.normalised_velocity[0],
                p.normalised_velocity[1],
                p.normalised_velocity[2],
                p.height
            );
        }
        Ok(())
    }

    fn bodies(&mut self, sim: &Simulation) -> Result<(), SinkError> {
        Ok(self.rec.bodies(sim)?)
    }

    fn tracers(&mut self, step: u64, planes: &[Vec<[f64; 3]>]) -> Result<(), SinkError> {
        Ok(self.rec.tracers(step, planes)?)
    }

    fn meshes(&mut self, sim: &Simulation) -> Result<(), SinkError> {
        Ok(self.rec.meshes(sim)?)
    }

    fn checkpoint(&mut self, ck: &mut CheckpointOut) -> Result<(), SinkError> {
        Ok(self.rec.checkpoint(&self.plan.checkpoint_file(), ck)?)
    }
}

/// The glue between a run and the HDF5 recorder.
mod output {
    use super::*;
    use ciliasim::output::{BodyMesh, Diagnostics as Row, FieldGeometry, Recorder, RunMetadata};
    use ciliasim::sim::measure::Summary;
    use ciliasim::solid::{Surface, SurfaceMesh};
    use std::sync::{Arc, Mutex, MutexGuard};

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

    impl Output {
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
            let mut guard = lock(&self.recorder);
            let r = guard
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
            let mut guard = lock(&self.recorder);
            let r = guard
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
            let mut guard = lock(&self.recorder);
            let r = guard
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
            let bodies = solids
                .cilia()
                .iter()
                .map(|c| (&c.network, &c.fluid_boundary))
                .chain(
                    solids
                        .particles()
                        .iter()
                        .map(|p| (&p.network, &p.fluid_boundary)),
                );
            let meshes: Vec<SurfaceMesh> = bodies
                .map(|(net, tri)| SurfaceMesh::of(net, &Surface::from_triangles(tri.clone())))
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
            let mut guard = lock(&self.recorder);
            let r = guard
                .as_mut()
                .expect("the recorder should be open until finish");
            r.write_meshes(step, step as f64, &views)?;
            Ok(())
        }

        /// The normalisation of the measurements and the planes and tracers they hold, as
        /// attributes of /measurements and its groups.
        pub fn measurement_setup(&mut self, m: &Measurements) -> Result<()> {
            let mut guard = lock(&self.recorder);
            let r = guard
                .as_mut()
                .expect("the recorder should be open until finish");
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
            let mut guard = lock(&self.recorder);
            let r = guard
                .as_mut()
                .expect("the recorder should be open until finish");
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
            let mut guard = lock(&self.recorder);
            let r = guard
                .as_mut()
                .expect("the recorder should be open until finish");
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
}
