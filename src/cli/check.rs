//! `ciliasim check`: a scene's derived run parameters, printed without running it.

use crate::load;
use anyhow::{Context, Result};
use ciliasim::scene::Plan;
use ciliasim::sim::Stage;
use std::path::PathBuf;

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

pub(crate) fn check(scene: Option<PathBuf>) -> Result<()> {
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
