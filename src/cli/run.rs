//! `ciliasim run`: a scene run to its end or a stop request, with its records handed to the
//! results file and the progress bar.

use super::output;
use crate::{cli, load};
use anyhow::{Context, Result, bail};
use ciliasim::fluid::Fields;
use ciliasim::output::CheckpointOut;
use ciliasim::scene::Plan;
use ciliasim::scene::plan::BackendChoice;
use ciliasim::sim::measure::{Measurements, StepRecords};
use ciliasim::sim::run::{Outcome, Run, RunSink, SinkError};
use ciliasim::sim::{Diagnostics, Simulation, Stage, open_backend};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The arguments of `ciliasim run`.
#[derive(clap::Args)]
pub(crate) struct RunArgs {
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

pub(crate) fn run(args: RunArgs) -> Result<()> {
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
