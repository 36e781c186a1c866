//! `ciliasim sweep`: a parameter sweep expanded into runs, run here `--jobs` at a time.

use crate::cli;
use anyhow::{Context, Result, bail};
use ciliasim::scene::plan::BackendChoice;
use std::path::PathBuf;

pub(crate) fn sweep(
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
