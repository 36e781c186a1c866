//! Thermal fluctuations of the fluid (fluid/fluctuations.rs) on the CPU backend: equipartition,
//! exact conservation, repeatable draws and a resumed run that continues an uninterrupted one.
//!
//! Equipartition. In a periodic box at rest the fluctuating LBM with thermalised ghost modes has
//! a Gaussian equilibrium in which every population fluctuates independently with variance
//! mu w_i, mu = rho k_B T / c_s^2 (Adhikari et al. 2005; Dunweg, Schiller and Ladd 2007), so per
//! cell <rho u_a^2> = k_B T for each component and <drho^2> = rho k_B T / c_s^2, at every
//! wavelength. The box's total mass and momentum are conserved exactly, which lowers the variance
//! per cell by the factor 1 - 1/N (N = 4096 here, 2.4e-4: negligible), and u = j / rho differs
//! from j / rho_0 at order k_B T / rho_0 = 1e-4. The tolerance is five standard errors of the
//! time average, estimated from the samples themselves by batch means (10 batches of 40 samples
//! 5 steps apart), which accounts for the correlation of the slowly decaying long waves.

use ciliasim::fluid::cpu::{CpuFluid, Real};
use ciliasim::fluid::fluctuations::Fluctuations;
use ciliasim::fluid::{Collision, FluidSetup, FluidSolver, Grid, Relaxation};

const KT: f64 = 1e-4;
const RHO0: f64 = 1.0;

fn periodic_box<T: Real>(n: usize, collision: Collision, seed: u32) -> CpuFluid<T> {
    let grid = Grid::new(n, n, n);
    let mut fluid = CpuFluid::<T>::new(FluidSetup {
        grid,
        solid: vec![false; grid.cells()],
        relaxation: Relaxation::from(collision),
        rho0: RHO0,
        body_force: [0.0; 3],
    })
    .expect("a small periodic box");
    fluid
        .set_fluctuations(Some(Fluctuations { kt: KT, seed }), 0)
        .expect("the operator can be thermalised");
    fluid
}

/// Per-sample spatial means of rho u_a^2 / kT (over the three components) and drho^2 / (3 rho kT).
fn sample(fluid: &mut dyn FluidSolver) -> (f64, f64) {
    let f = fluid.fields().expect("fields");
    let n = f.density.len() as f64;
    let mut ke = 0.0;
    let mut dd = 0.0;
    for (rho, u) in f.density.iter().zip(&f.velocity) {
        ke += rho * (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]) / 3.0;
        dd += (rho - RHO0) * (rho - RHO0);
    }
    (ke / (n * KT), dd / (n * 3.0 * RHO0 * KT))
}

/// Mean and standard error by batch means.
fn batch_mean(values: &[f64], batches: usize) -> (f64, f64) {
    let per = values.len() / batches;
    let means: Vec<f64> = values
        .chunks(per)
        .take(batches)
        .map(|c| c.iter().sum::<f64>() / c.len() as f64)
        .collect();
    let m = means.iter().sum::<f64>() / batches as f64;
    let var = means.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (batches - 1) as f64;
    (m, (var / batches as f64).sqrt())
}

fn check_equipartition<T: Real>(collision: Collision) {
    let mut fluid = periodic_box::<T>(16, collision, 5);
    // Ghost and stress modes settle in a few steps; the longest sound wave of the box decays
    // over about 1 / (nu_b k^2) ~ 40 steps at tau = 1: 300 steps are many of those.
    for _ in 0..300 {
        fluid.step().expect("step");
    }
    let (mut ke, mut dd) = (Vec::new(), Vec::new());
    for _ in 0..400 {
        for _ in 0..5 {
            fluid.step().expect("step");
        }
        let (k, d) = sample(&mut fluid);
        ke.push(k);
        dd.push(d);
    }
    let (k, k_err) = batch_mean(&ke, 10);
    let (d, d_err) = batch_mean(&dd, 10);
    eprintln!(
        "{} {}: <rho u^2>/kT = {k:.4} +- {k_err:.4}, <drho^2>/(rho kT/cs^2) = {d:.4} +- {d_err:.4}",
        collision.name(),
        T::NAME
    );
    assert!(
        (k - 1.0).abs() < 5.0 * k_err.max(1e-3),
        "{}: kinetic energy per component {k} kT, expected 1 within 5 x {k_err}",
        collision.name()
    );
    assert!(
        (d - 1.0).abs() < 5.0 * d_err.max(1e-3),
        "{}: density variance {d} (rho kT / cs^2), expected 1 within 5 x {d_err}",
        collision.name()
    );
}

#[test]
fn bgk_fluid_at_rest_holds_equipartition() {
    check_equipartition::<f64>(Collision::Bgk { tau: 1.0 });
}

#[test]
fn trt_fluid_in_f32_holds_equipartition() {
    check_equipartition::<f32>(Collision::Trt {
        tau: 0.8,
        magic: 3.0 / 16.0,
    });
}

#[test]
fn ladd_fluid_holds_equipartition() {
    check_equipartition::<f64>(Collision::Ladd {
        lambda_shear: -1.25,
        lambda_bulk: -0.8,
    });
}

/// The noise conserves mass and momentum cell by cell: over 500 steps the box's totals stay at
/// their start (zero momentum, N rho0 mass) to f64 round-off, while the velocities fluctuate.
#[test]
fn thermal_noise_conserves_mass_and_momentum() {
    let mut fluid = periodic_box::<f64>(12, Collision::Bgk { tau: 0.9 }, 3);
    for _ in 0..500 {
        fluid.step().expect("step");
    }
    let mass0 = 12.0f64.powi(3) * RHO0;
    let f = fluid.fields().expect("fields");
    let mut momentum = [0.0f64; 3];
    let mut peak = 0.0f64;
    for (rho, u) in f.density.iter().zip(&f.velocity) {
        for a in 0..3 {
            momentum[a] += rho * u[a];
        }
        peak = peak.max(u.iter().map(|v| v.abs()).fold(0.0, f64::max));
    }
    // Each step adds about 1e-2-sized noise to each of 1728 x 19 populations in sums that cancel;
    // the round-off of one step's totals is about 1e-16 x sqrt(3e4) x 1e-2 ~ 2e-16, and 500 steps
    // accumulate it as a random walk: 5e-15. Bound 1e-12 leaves a wide margin while a noise
    // with a momentum component (of order 1e-2 per cell) would miss it by ten orders.
    assert!(
        (fluid.mass() - mass0).abs() < 1e-12 * mass0,
        "mass {}",
        fluid.mass()
    );
    for (a, m) in momentum.iter().enumerate() {
        assert!(m.abs() < 1e-12, "momentum {a}: {m}");
    }
    // The thermal speed is sqrt(kT / rho) = 1e-2: the field does fluctuate.
    assert!(peak > 1e-2, "peak speed {peak}: no fluctuations");
}

/// Draws depend on the seed and the step only: two runs of one seed agree to the bit, another
/// seed differs, and a run stopped after 10 steps and resumed from its populations (as from a
/// checkpoint) continues exactly as the uninterrupted one.
#[test]
fn draws_are_repeatable_and_a_resumed_run_continues_the_same_noise() {
    let op = Collision::Trt {
        tau: 0.7,
        magic: 0.25,
    };
    let run = |seed: u32, steps: usize| {
        let mut f = periodic_box::<f64>(8, op, seed);
        for _ in 0..steps {
            f.step().expect("step");
        }
        f.populations().expect("populations")
    };
    let a = run(11, 20);
    assert_eq!(a, run(11, 20), "same seed, same run");
    let other = run(12, 20);
    let differ = a.iter().zip(&other).filter(|(x, y)| x != y).count();
    assert!(
        differ > a.len() / 2,
        "another seed changed only {differ} values"
    );

    let half = run(11, 10);
    let mut resumed = periodic_box::<f64>(8, op, 11);
    resumed.set_populations(&half).expect("restore");
    resumed
        .set_fluctuations(Some(Fluctuations { kt: KT, seed: 11 }), 10)
        .expect("same fluctuations");
    for _ in 0..10 {
        resumed.step().expect("step");
    }
    assert_eq!(
        a,
        resumed.populations().expect("populations"),
        "the resumed run drew other noise"
    );
}

#[test]
fn mrt_cannot_be_thermalised() {
    let grid = Grid::new(4, 4, 4);
    let mut fluid = CpuFluid::<f64>::new(FluidSetup {
        grid,
        solid: vec![false; grid.cells()],
        relaxation: Relaxation::from(Collision::Mrt {
            tau: 0.8,
            rates: ciliasim::fluid::collision::MrtRates::DHUMIERES_2002,
        }),
        rho0: RHO0,
        body_force: [0.0; 3],
    })
    .expect("box");
    let err = fluid
        .set_fluctuations(Some(Fluctuations { kt: KT, seed: 1 }), 0)
        .expect_err("MRT has no thermal noise");
    assert!(err.to_string().contains("mrt"), "{err}");
}

/// Through the stepper: a thermal scene checkpointed at step 10 and resumed in a new simulation
/// reaches step 20 with the populations of the uninterrupted run, to the bit (the restore hands
/// the backend the checkpoint's step, which keys the draws).
#[test]
fn a_thermal_run_resumed_from_its_checkpoint_continues_to_the_bit() {
    use ciliasim::scene::plan::BackendChoice;
    use ciliasim::scene::{Plan, SceneSource};
    use ciliasim::sim::{Simulation, open_backend};
    let text = r#"
[domain]
size = [8, 10, 6]
[fluid]
tau = 0.9
collision = "bgk"
kt = 1e-4
noise_seed = 77
[run]
steps = 20
backend = "cpu"
[output]
every = 0
"#;
    let src = SceneSource::parse(text, "thermal.toml").expect("parses");
    let plan = Plan::from_scene(&src).expect("valid");
    let open = || {
        Simulation::new(
            plan.clone(),
            open_backend(&plan, BackendChoice::Cpu).expect("backend"),
        )
        .expect("builds")
    };
    let mut straight = open();
    for _ in 0..20 {
        straight.step().expect("step");
    }
    let mut first = open();
    for _ in 0..10 {
        first.step().expect("step");
    }
    let ck = first.checked_checkpoint(text).expect("a checkpoint");
    let mut resumed = open();
    resumed.restore(&ck, text).expect("restores");
    for _ in 0..10 {
        resumed.step().expect("step");
    }
    let a = straight.fluid_mut().populations().expect("populations");
    let b = resumed.fluid_mut().populations().expect("populations");
    assert_eq!(a, b, "the resumed run drew other noise");
}
