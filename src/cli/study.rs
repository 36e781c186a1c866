//! `ciliasim study`: the accuracy study and the Brownian motion measurement.

use super::args::StudyCommand;
use anyhow::{Context, Result, bail};
use ciliasim::scene::plan::BackendChoice;
use std::time::Instant;

pub(crate) fn study(which: StudyCommand) -> Result<()> {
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
