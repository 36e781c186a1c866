//! The command line's arguments: the clap definitions of `ciliasim` and its subcommands (those
//! of `run` beside it, in `run.rs`).

use super::run::RunArgs;
use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "ciliasim",
    version,
    about = "Lattice Boltzmann / lattice spring simulator of actuated cilia"
)]
pub(crate) struct Cli {
    #[command(subcommand)]
    pub(crate) command: Command,
}

#[derive(Subcommand)]
pub(crate) enum Command {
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
        /// adapter) and print each row's MLUPS against the roofline it implies; each CPU row
        /// against a triad taken right after it (its GB/s in the last column), as a shared
        /// machine's memory is not as fast from one minute to the next.
        #[arg(long)]
        roofline: bool,
        /// Instead of the fluid box: time a scene's whole coupled step (no output) on each
        /// backend, with its stage split (and the coupling's own: cover, line scan, table,
        /// assembly, join) and the fluid-only rate of the same grid.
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
        /// CPU backends with two lattices: write the lattice with `cached` or `streaming`
        /// (non-temporal) stores instead of the machine's choice (streaming on a core with
        /// AVX-512 for lattices of 256 MiB and more, cached otherwise); the values are the same.
        #[arg(long)]
        stores: Option<String>,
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
pub(crate) enum StudyCommand {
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
