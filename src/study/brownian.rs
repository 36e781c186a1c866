//! Brownian motion of a shell particle in the fluctuating fluid, against the Einstein relation and
//! Stokes-Einstein with the finite-box correction.
//!
//! Two runs of one scene: a free shell particle in a fully periodic cube, Ladd operator, f64.
//! 1. The friction, without fluctuations: the particle settles under a small gravity whose weight
//!    F the fluid takes back uniformly (`[gravity]` along periodic axes), until its velocity U_p
//!    is steady; zeta_p = F / U_p.
//! 2. The diffusion, with k_B T and no gravity: the mean squared displacement of the particle's
//!    centre of mass over lags tau, fitted by 6 D_p tau between `lags.0` and `lags.1` (well past
//!    the velocity relaxation time m / zeta and the decay of the box's slowest shear mode,
//!    L^2 / (4 pi^2 nu)).
//!
//! The frame. Fluid and particle exchange momentum and conserve it together, so with the fluid's
//! total mass M_f the fluid's centre of mass moves by -(m_p / M_f) times the particle's
//! displacement (m_p the shell's mass), and the coordinate that the friction acts on is the
//! particle relative to the fluid, x_rel = (1 + a) x_p, a = m_p / M_f, in both runs. The Einstein
//! relation for it reads D_rel zeta_rel = k_B T, that is
//!   D_p zeta_p (1 + a) / k_B T = 1,
//! a statement of the fluctuation-dissipation theorem independent of how well the shell's drag is
//! resolved. Stokes-Einstein with the finite-box correction predicts the diffusion of the
//! particle in the frame of zero total momentum from the drag of a simple cubic array:
//! D_SE = k_B T / (6 pi mu R K(c)), K of Sangani and Acrivos (1982) at the solid fraction
//! c = (4/3) pi R^3 / L^3 (the series whose first order is Hasimoto's 1 - 2.837 R / L, the
//! correction of Dunweg and Kremer 1993). That comparison carries, besides the statistics, the
//! resolved shell's drag error (its settling velocity is 1.048 times the array's at R = 5,
//! L = 17, tests/gravity_settling.rs) and terms of the order of the particle's mass share a,
//! which the series, for a particle of negligible mass, leaves out: both some 5 to 10 % here.
//!
//! The statistical error of D_p is estimated from the run itself by batch means: the run is cut
//! into `batches` segments, D_p is fitted in each, and the standard error is their standard
//! deviation over sqrt(batches).

use crate::scene::plan::BackendChoice;
use crate::scene::{Plan, SceneSource};
use crate::sim::{Simulation, open_backend};
use crate::study::accuracy::sangani_acrivos_k;
use glam::DVec3;
use std::f64::consts::PI;

/// What one measurement runs.
#[derive(Clone, Copy, Debug)]
pub struct BrownianCase {
    /// Box edge, cells.
    pub box_size: usize,
    /// Particle radius, cells.
    pub radius: f64,
    /// Shell density.
    pub density: f64,
    /// k_B T of the diffusion run.
    pub kt: f64,
    /// Gravity of the friction run (its weight stays far below thermal forces' effect on flow).
    pub g: f64,
    /// Steps of the friction run, and the step its average starts at.
    pub friction_steps: u64,
    pub friction_settled: u64,
    /// Steps of the diffusion run before and while recording.
    pub warmup: u64,
    pub steps: u64,
    /// The lags of the MSD fit (inclusive), steps.
    pub lags: (usize, usize),
    pub batches: usize,
    pub seed: u32,
}

/// What it measured.
#[derive(Clone, Copy, Debug)]
pub struct BrownianResult {
    /// Friction coefficient of the particle, F / U_p.
    pub zeta_p: f64,
    /// Shell mass over fluid mass.
    pub mass_ratio: f64,
    /// Diffusion coefficient of the particle's centre of mass and its standard error.
    pub d_p: f64,
    pub d_p_err: f64,
    /// D_p zeta_p (1 + a) / kT: 1 by the Einstein relation.
    pub einstein_ratio: f64,
    pub einstein_ratio_err: f64,
    /// D_p / D_SE, Stokes-Einstein with the finite-box correction of Sangani and Acrivos.
    pub stokes_einstein_ratio: f64,
    /// Solid fraction (4/3) pi R^3 / L^3.
    pub solid_fraction: f64,
    pub wall_seconds: f64,
}

impl BrownianCase {
    /// A case for an L^3 box and radius R at k_B T, `steps` recorded steps: the MSD window from
    /// three to six decay times of the box's slowest shear mode, L^2 / (4 pi^2 nu) at tau = 1,
    /// shell density 2 and g = 1e-4 for the friction run. Refuses what cannot give a result:
    /// boxes outside 8 to 64 cells, radii outside 2 to L/3, k_B T outside (0, 1e-3] (thermal
    /// speeds past 0.03), fewer recorded steps than 10 batches of 10 windows each, or more than
    /// 10^8.
    pub fn for_box(
        box_size: usize,
        radius: f64,
        steps: u64,
        kt: f64,
        seed: u32,
    ) -> Result<Self, String> {
        if !(8..=64).contains(&box_size) {
            return Err(format!("box {box_size}: give 8 to 64 cells"));
        }
        if !(radius.is_finite() && radius >= 2.0 && radius <= box_size as f64 / 3.0) {
            return Err(format!(
                "radius {radius}: give 2 to L / 3 = {:.2} cells (a shell needs room in its box)",
                box_size as f64 / 3.0
            ));
        }
        if !(kt.is_finite() && kt > 0.0 && kt <= 1e-3) {
            return Err(format!("kT {kt}: give a thermal energy in (0, 1e-3]"));
        }
        let nu = 1.0 / 6.0;
        let box_time = (box_size * box_size) as f64 / (4.0 * PI * PI * nu);
        let lo = (3.0 * box_time).ceil() as usize;
        let hi = 2 * lo;
        let batches = 10;
        let least = (batches * 10 * hi) as u64;
        if !(least..=100_000_000).contains(&steps) {
            return Err(format!(
                "steps {steps}: give {least} (10 batches of 10 fit windows of {hi} steps) to 10^8"
            ));
        }
        Ok(BrownianCase {
            box_size,
            radius,
            density: 2.0,
            kt,
            g: 1e-4,
            friction_steps: 1500,
            friction_settled: 500,
            warmup: 500,
            steps,
            lags: (lo, hi),
            batches,
            seed,
        })
    }
}

fn scene(case: &BrownianCase, thermal: bool, steps: u64) -> String {
    let l = case.box_size;
    // Off the lattice's symmetry points, so that the shell cuts cells generically.
    let c = [0.52, 0.49, 0.51].map(|f| f * l as f64);
    let extra = if thermal {
        format!("kt = {:e}\nnoise_seed = {}", case.kt, case.seed)
    } else {
        String::new()
    };
    let gravity = if thermal {
        String::new()
    } else {
        format!("[gravity]\ng = [0.0, -{:e}, 0.0]\n", case.g)
    };
    format!(
        r#"
[domain]
size = [{l}, {l}, {l}]
periodic = ["x", "y", "z"]
[fluid]
tau = 1.0
collision = "ladd"
precision = "f64"
{extra}
[[particle]]
center = [{}, {}, {}]
radius = {}
density = {}
{gravity}
[run]
steps = {steps}
backend = "cpu"
[output]
every = 0
"#,
        c[0], c[1], c[2], case.radius, case.density
    )
}

fn simulation(case: &BrownianCase, thermal: bool, steps: u64) -> Result<Simulation, String> {
    let text = scene(case, thermal, steps);
    let src = SceneSource::parse(&text, "brownian.toml").map_err(|e| e.to_string())?;
    let plan = Plan::from_scene(&src).map_err(|e| e.to_string())?;
    let fluid = open_backend(&plan, BackendChoice::Cpu).map_err(|e| e.to_string())?;
    Simulation::new(plan, fluid).map_err(|e| e.to_string())
}

fn particle_center(sim: &Simulation) -> DVec3 {
    sim.solids().expect("the scene has a particle").particles()[0]
        .network
        .center_of_mass()
}

/// The least-squares slope of the MSD over lags `lo..=hi` of the trajectory `x`, over 6: D.
fn msd_slope(x: &[DVec3], lo: usize, hi: usize) -> f64 {
    let (mut st, mut sm, mut stt, mut stm, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for lag in lo..=hi {
        let pairs = x.len().saturating_sub(lag);
        if pairs == 0 {
            break;
        }
        let msd = (0..pairs)
            .map(|k| (x[k + lag] - x[k]).length_squared())
            .sum::<f64>()
            / pairs as f64;
        let t = lag as f64;
        st += t;
        sm += msd;
        stt += t * t;
        stm += t * msd;
        n += 1.0;
    }
    (n * stm - st * sm) / (n * stt - st * st) / 6.0
}

/// Runs both parts of the measurement.
pub fn measure(case: &BrownianCase) -> Result<BrownianResult, String> {
    let start = std::time::Instant::now();
    // The friction.
    let mut sim = simulation(case, false, case.friction_steps)?;
    let weight = sim.solids().expect("a particle").excess_weight();
    let shell_mass: f64 = sim.solids().expect("a particle").particles()[0]
        .network
        .masses()
        .iter()
        .sum();
    let (mut u_sum, mut samples, mut fluid_cells) = (0.0, 0u64, 0.0);
    let mut last = particle_center(&sim);
    for step in 1..=case.friction_steps {
        sim.step().map_err(|e| format!("friction run: {e}"))?;
        let now = particle_center(&sim);
        if step > case.friction_settled {
            u_sum += (now - last).y;
            samples += 1;
            fluid_cells += sim.fluid().solid().iter().filter(|s| !**s).count() as f64;
        }
        last = now;
    }
    let u_p = u_sum / samples as f64;
    let zeta_p = weight.y / u_p;
    let mass_ratio = shell_mass / (sim.plan().rho0 * fluid_cells / samples as f64);

    // The diffusion.
    let mut sim = simulation(case, true, case.warmup + case.steps)?;
    for _ in 0..case.warmup {
        sim.step().map_err(|e| format!("diffusion run: {e}"))?;
    }
    let mut x = Vec::with_capacity(case.steps as usize + 1);
    x.push(particle_center(&sim));
    for _ in 0..case.steps {
        sim.step().map_err(|e| format!("diffusion run: {e}"))?;
        x.push(particle_center(&sim));
    }
    let (lo, hi) = case.lags;
    let d_p = msd_slope(&x, lo, hi);
    let per = x.len() / case.batches;
    let batch: Vec<f64> = (0..case.batches)
        .map(|b| msd_slope(&x[b * per..(b + 1) * per], lo, hi))
        .collect();
    let mean = batch.iter().sum::<f64>() / batch.len() as f64;
    let var =
        batch.iter().map(|d| (d - mean) * (d - mean)).sum::<f64>() / (batch.len() as f64 - 1.0);
    let d_p_err = (var / batch.len() as f64).sqrt();
    let einstein = zeta_p * (1.0 + mass_ratio) / case.kt;
    let c = 4.0 / 3.0 * PI * case.radius.powi(3) / (case.box_size as f64).powi(3);
    let mu = sim.plan().rho0 * sim.plan().collision.viscosity();
    let d_se = case.kt / (6.0 * PI * mu * case.radius * sangani_acrivos_k(c));
    Ok(BrownianResult {
        zeta_p,
        mass_ratio,
        d_p,
        d_p_err,
        einstein_ratio: d_p * einstein,
        einstein_ratio_err: d_p_err * einstein,
        stokes_einstein_ratio: d_p / d_se,
        solid_fraction: c,
        wall_seconds: start.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hostile_cases_are_refused() {
        assert!(BrownianCase::for_box(16, 4.0, 100_000, 1e-4, 1).is_ok());
        for (l, r, steps, kt) in [
            (7, 2.0, 100_000, 1e-4),
            (usize::MAX, 2.0, 100_000, 1e-4),
            (16, 1.0, 100_000, 1e-4),
            (16, 6.0, 100_000, 1e-4),
            (16, f64::NAN, 100_000, 1e-4),
            (16, 4.0, 100, 1e-4),
            (16, 4.0, u64::MAX, 1e-4),
            (16, 4.0, 100_000, 0.0),
            (16, 4.0, 100_000, f64::INFINITY),
            (16, 4.0, 100_000, 1.0),
        ] {
            assert!(
                BrownianCase::for_box(l, r, steps, kt, 1).is_err(),
                "{l} {r} {steps} {kt}"
            );
        }
    }

    /// A straight trajectory x = v t has MSD |v|^2 tau^2, whose fitted slope over lags lo..hi is
    /// |v|^2 (lo + hi); a random walk of unit steps along x has MSD tau, D = 1/6.
    #[test]
    fn the_msd_fit_recovers_known_motions() {
        let v = DVec3::new(0.1, 0.0, 0.0);
        let line: Vec<DVec3> = (0..100).map(|t| v * t as f64).collect();
        let d = msd_slope(&line, 5, 15);
        assert!((d * 6.0 - 0.01 * 20.0).abs() < 1e-12, "{d}");
        let mut walk = vec![DVec3::ZERO];
        let mut state = 1u32;
        for _ in 0..200_000 {
            state = crate::fluid::fluctuations::hash32(state);
            let step = if state & 1 == 0 { 1.0 } else { -1.0 };
            let last = *walk.last().expect("not empty");
            walk.push(last + DVec3::new(step, 0.0, 0.0));
        }
        // Relative standard error of the MSD at lag 20 over 2e5 origins: about
        // sqrt(4 x 20 / (3 x 2e5)) = 1.2 %; 6 % is five of them.
        let d = msd_slope(&walk, 10, 20);
        assert!((d * 6.0 - 1.0).abs() < 0.06, "{}", d * 6.0);
    }
}
