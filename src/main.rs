//! The `ciliasim` command line: run a scene, check it, list backends, benchmark.
//!
//! Only argument handling, progress and wiring live here and in the binary's own modules under
//! `src/cli/` (the arguments, one module per subcommand, the glue between a run and the HDF5
//! recorder, stopping a run on a signal); everything else is in the library.

use anyhow::{Context, Result, bail};
use ciliasim::scene::SceneSource;
use clap::Parser;
use cli::args::{Cli, Command};
use cli::bench::{run_bench, run_scene_bench};
use cli::check::check;
use cli::run::run;
use cli::study::study;
use cli::sweep::sweep;
use std::path::PathBuf;

mod cli;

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
            stores,
        } => match scene {
            Some(_) if !workgroup.is_empty() => {
                bail!("--workgroup times the fluid box; it cannot be combined with --scene")
            }
            Some(_) if stores.is_some() => {
                bail!("--stores times the fluid box; it cannot be combined with --scene")
            }
            Some(scene) => run_scene_bench(backend, &scene, steps),
            None => run_bench(
                backend, size, collision, seconds, roofline, workgroup, stores,
            ),
        },
        Command::Study { which } => study(which),
    }
}

fn load(scene: &Option<PathBuf>) -> Result<SceneSource> {
    Ok(match scene {
        Some(p) => SceneSource::read(p)?,
        None => SceneSource::default_scene(),
    })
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
