//! Hard cases stay numerically stable, or stop with an error that names the step, the place and
//! the cause. Each case states what "stable" means for it: no non-finite value anywhere (the
//! stability guard's population check), mass within a stated bound, and an energy bounded by the
//! physics of the case.

use ciliasim::fluid::cpu::CpuFluid;
use ciliasim::fluid::links::Layout;
use ciliasim::fluid::{Collision, FluidSetup, FluidSolver};
use ciliasim::scene::plan::BackendChoice;
use ciliasim::scene::{Plan, SceneSource};
use ciliasim::sim::{SimError, Simulation, open_backend};
use glam::DVec3;
use std::f64::consts::PI;

fn simulation(text: &str) -> Simulation {
    let src = SceneSource::parse(text, "stability.toml").expect("parses");
    let plan = Plan::from_scene(&src).expect("valid scene");
    let fluid = open_backend(&plan, BackendChoice::Cpu).expect("CPU backend");
    Simulation::new(plan, fluid).expect("builds")
}

/// Runs `steps` steps with the stability guard every `every` steps; the first error stops it.
fn run_guarded(sim: &mut Simulation, steps: u64, every: u64) -> Result<(), SimError> {
    for t in 1..=steps {
        sim.step()?;
        if t % every == 0 {
            sim.diagnostics()?;
        }
    }
    Ok(())
}

fn kinetic_energy(f: &ciliasim::fluid::Fields, solid: &[bool]) -> f64 {
    f.density
        .iter()
        .zip(&f.velocity)
        .zip(solid)
        .filter(|(_, s)| !**s)
        .map(|((r, u), _)| 0.5 * r * (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]))
        .sum()
}

/// A Taylor-Green vortex of U0 = 0.05 (Mach 0.087) on 32 x 32 cells at t = 0, for one operator.
fn taylor_green(collision: Collision) -> (CpuFluid<f64>, Layout) {
    let l = 32;
    let layout = Layout::new([l, l, 1], [true; 3], [[[0.0; 3]; 2]; 3]);
    let n = layout.grid.cells();
    let mut fluid = CpuFluid::<f64>::new(FluidSetup {
        grid: layout.grid,
        solid: vec![false; n],
        relaxation: collision.into(),
        rho0: 1.0,
        body_force: [0.0; 3],
    })
    .expect("mask matches grid");
    let k = 2.0 * PI / l as f64;
    let u0 = 0.05;
    fluid.set_equilibrium(
        |c| {
            let p = layout.position(c);
            1.0 - 3.0 * u0 * u0 / 4.0 * ((2.0 * k * p[0]).cos() + (2.0 * k * p[1]).cos())
        },
        |c| {
            let p = layout.position(c);
            let (x, y) = (k * p[0], k * p[1]);
            [u0 * x.sin() * y.cos(), -u0 * x.cos() * y.sin(), 0.0]
        },
    );
    (fluid, layout)
}

/// The Taylor-Green vortex with tau = 0.5 + 1e-3 (nu = 3.3e-4, U0 L / nu = 4,800 on 32 cells)
/// over 2,000 steps. BGK and Ladd hold: with no forcing and no walls nothing feeds energy in, so
/// the kinetic energy never exceeds its initial value (a growing mode is the instability), and the
/// periodic box conserves mass to the rounding of f64 sums (1e-12 relative). TRT holds at tau =
/// 0.505; at 0.501 its odd modes relax with tau- = 188 and it blows up within 1,100 steps (the
/// scene check warns of it), and the stability guard of the stepper stops it with the step, the
/// place and the cause.
#[test]
fn tau_near_one_half_stays_stable_or_is_stopped_by_the_guard() {
    let trt = |tau| Collision::Trt {
        tau,
        magic: ciliasim::fluid::collision::TRT_MAGIC_POISEUILLE,
    };
    for collision in [
        Collision::Bgk { tau: 0.501 },
        Collision::Ladd {
            lambda_shear: -1.0 / 0.501,
            lambda_bulk: -1.0,
        },
        trt(0.505),
    ] {
        let (mut fluid, layout) = taylor_green(collision);
        let solid = vec![false; layout.grid.cells()];
        let f0 = fluid.fields().expect("fields");
        let (e0, m0) = (kinetic_energy(&f0, &solid), f0.density.iter().sum::<f64>());
        for t in 1..=2000 {
            fluid.step().expect("CPU step");
            if t % 100 == 0 {
                let f = fluid.fields().expect("fields");
                let e = kinetic_energy(&f, &solid);
                let m: f64 = f.density.iter().sum();
                assert!(
                    e.is_finite() && e <= e0,
                    "{collision:?} step {t}: energy {e:e} > {e0:e}"
                );
                assert!(
                    ((m - m0) / m0).abs() < 1e-12,
                    "{collision:?} step {t}: mass {m0} -> {m}"
                );
            }
        }
        let g = fluid.populations().expect("populations");
        assert!(
            g.iter().all(|v| v.is_finite()),
            "{collision:?}: a non-finite population"
        );
    }

    let scene = r#"
[domain]
size = [32, 32, 1]
periodic = ["x", "y", "z"]
[fluid]
tau = 0.501
collision = "trt"
[run]
steps = 2000
"#;
    let src = SceneSource::parse(scene, "trt.toml").expect("parses");
    let plan = Plan::from_scene(&src).expect("valid, with a warning");
    assert!(
        plan.warnings
            .iter()
            .any(|w| w.contains("TRT at tau = 0.5010")),
        "{:?}",
        plan.warnings
    );
    let mut sim = Simulation::new(
        plan.clone(),
        open_backend(&plan, BackendChoice::Cpu).expect("CPU"),
    )
    .expect("builds");
    let (mut start, _) = taylor_green(trt(0.501));
    sim.fluid_mut()
        .set_populations(&start.populations().expect("populations"))
        .expect("same lattice");
    let mut stopped = None;
    for t in 1..=2000 {
        sim.step().expect("the step itself does not fail");
        if t % 100 == 0
            && let Err(e) = sim.diagnostics()
        {
            stopped = Some(e);
            break;
        }
    }
    match stopped {
        Some(SimError::Unstable { step, cause }) => {
            println!("TRT at tau = 0.501 stopped at step {step}: {cause}");
            assert!(step % 100 == 0 && step <= 2000, "step {step}");
            assert!(cause.contains(" at ("), "the place is named: {cause}");
        }
        other => {
            panic!("TRT at tau = 0.501 was expected to be stopped by the guard, got {other:?}")
        }
    }
}

/// Poiseuille flow driven to a peak speed of Mach 0.1 (u_max = F H^2 / (8 nu) = 0.0577 for
/// F = 6.0e-5, nu = 1/30, H = 16) with a strong body force: the flow starts from rest and must
/// approach the analytic profile from below, never overshooting it by more than the lattice's
/// compressibility error (Ma^2 = 1 %, allowed 2 %), with half-way walls keeping the mass exactly.
#[test]
fn a_mach_point_one_channel_flow_under_a_strong_force_stays_bounded() {
    let mut sim = simulation(
        r#"
[domain]
size = [2, 16, 2]
[fluid]
tau = 0.6
collision = "trt"
body_force = [6.0e-5, 0.0, 0.0]
[run]
steps = 6000
"#,
    );
    let u_max = 6.0e-5 * 256.0 / (8.0 / 30.0);
    let (d0, _) = sim.diagnostics().expect("finite start");
    let mut peak: f64 = 0.0;
    for t in 1..=6000 {
        sim.step().expect("step");
        if t % 200 == 0 {
            let (d, _) = sim.diagnostics().expect("stable");
            peak = peak.max(d.max_speed);
            assert!(
                ((d.mass - d0.mass) / d0.mass).abs() < 1e-12,
                "step {t}: mass drift"
            );
        }
    }
    sim.check_state().expect("the whole state passes the guard");
    assert!(peak <= 1.02 * u_max, "peak {peak} against u_max {u_max}");
    assert!(
        peak >= 0.9 * u_max,
        "the flow reached {peak} of {u_max}: too little driving to test"
    );
}

/// One tilted cilium of the thesis (L = 40, b = 4, 45 degrees) under experiment T's drive, A = 5, at
/// the highest and the lowest sperm number of the experiments, for 2,600 steps (one period at
/// Sp = 5; the first eighth of one at Sp = 3, where the force is near its peak and the cilium is
/// pushed hardest). A = 5 would deflect a free beam by 5 L statically: the fluid holds it. The
/// run must stay finite and below the speed guard, or stop with the step, the body and the cause.
#[test]
fn experiment_t_drive_at_the_extreme_sperm_numbers_stays_stable_or_stops_clearly() {
    for sp in [3.0, 5.0] {
        let mut sim = simulation(&format!(
            r#"
[domain]
size = [40, 48, 16]
[fluid]
viscosity = 0.16666666666666666
precision = "f32"
[cilia]
pattern = {{ count = [1, 1], spacing = 40.0, origin = [10.0, 0.0, 8.0] }}
tilt_deg = 45.0
[actuation]
sperm_number = {sp}
amplitude = 5.0
[run]
steps = 2600
"#
        ));
        let mut outcome = Ok(());
        let mut lowest_tip = f64::INFINITY;
        for t in 1..=2600u64 {
            if let Err(e) = sim.step() {
                outcome = Err(e);
                break;
            }
            lowest_tip = lowest_tip.min(sim.solids().expect("bodies").tip_positions()[1]);
            if t % 100 == 0
                && let Err(e) = sim.diagnostics()
            {
                outcome = Err(e);
                break;
            }
        }
        match outcome {
            Ok(()) => {
                sim.check_state().expect("the whole state passes the guard");
                println!(
                    "Sp = {sp}, A = 5: stable over 2,600 steps, lowest tip height {lowest_tip:.2}"
                );
            }
            Err(e) => {
                let text = e.to_string();
                println!("Sp = {sp}, A = 5: stopped: {text}");
                assert!(
                    text.contains("step") && (text.contains("cilium 0") || text.contains("at (")),
                    "the error names the step and the place: {text}"
                );
            }
        }
    }
}

/// A free particle thrown at 0.02 cells per step at the bottom wall from a one-cell gap, or at an
/// upright cilium from a one-cell gap between their surfaces: the fluid in the closing gap and the
/// Morse contact (range 1.8) must stop it short of the obstacle (its lowest node above y = 0; no
/// particle node inside the cilium's rest volume), with every value finite and the flow below the
/// speed guard.
#[test]
fn a_particle_thrown_at_the_wall_or_a_cilium_from_a_one_cell_gap_stops_short_of_it() {
    let cases = [
        (
            "wall",
            r#"
[domain]
size = [24, 24, 24]
[[particle]]
center = [12.0, 6.0, 12.0]
radius = 5.0
[run]
steps = 400
"#,
            DVec3::new(0.0, -0.02, 0.0),
        ),
        (
            "cilium",
            r#"
[domain]
size = [24, 24, 24]
[cilia]
pattern = { count = [1, 1], spacing = 24.0, origin = [6.0, 0.0, 12.0] }
length = 16.0
[actuation]
angular_frequency = 0.0
force = 0.0
[[particle]]
center = [14.0, 12.0, 12.0]
radius = 5.0
[run]
steps = 400
"#,
            DVec3::new(-0.02, 0.0, 0.0),
        ),
    ];
    for (what, scene, velocity) in cases {
        let mut sim = simulation(scene);
        let solids = sim.solids_mut().expect("a particle");
        solids.particles_mut()[0]
            .network
            .set_velocities(|_, _| velocity);
        let mut closest = f64::INFINITY;
        for t in 1..=400 {
            sim.step().expect("the coupled step holds");
            let solids = sim.solids().expect("bodies");
            let x = solids.particles()[0].network.positions();
            let gap = match what {
                "wall" => x.iter().map(|p| p.y).fold(f64::INFINITY, f64::min),
                // The cilium's rest faces are x = 4 and 8 (b = 4 about x = 6).
                _ => x.iter().map(|p| p.x - 8.0).fold(f64::INFINITY, f64::min),
            };
            closest = closest.min(gap);
            if t % 50 == 0 {
                sim.diagnostics().expect("stable");
            }
        }
        sim.check_state().expect("the whole state passes the guard");
        println!("particle thrown at the {what}: closest approach {closest:.3} cells");
        assert!(
            closest > 0.0,
            "the particle entered the {what}: gap {closest}"
        );
    }
}

/// A particle towed at 0.005 cells per step toward the bottom wall from a 1.5-cell gap to a
/// 0.25-cell gap (250 steps): the fluid gap closes to less than one lattice node, the hardest case
/// for the links (a fluid node with a body on one side and the wall on the other). The run must
/// stay finite and below the speed guard, or stop with the step and the cause.
#[test]
fn a_particle_towed_into_a_sub_cell_gap_at_the_wall_stays_finite_or_stops_clearly() {
    let mut sim = simulation(
        r#"
[domain]
size = [24, 24, 24]
[[particle]]
center = [12.0, 6.5, 12.0]
radius = 5.0
motion = "prescribed"
velocity = [0.0, -0.005, 0.0]
[run]
steps = 250
"#,
    );
    match run_guarded(&mut sim, 250, 10) {
        Ok(()) => {
            sim.check_state().expect("the whole state passes the guard");
            let low = sim.solids().expect("bodies").particles()[0]
                .network
                .positions()
                .iter()
                .map(|p| p.y)
                .fold(f64::INFINITY, f64::min);
            println!("towed into the wall gap: stable, lowest node at y = {low:.3}");
            assert!((low - 0.25).abs() < 0.05, "towed to a gap of {low}");
        }
        Err(e) => {
            let text = e.to_string();
            println!("towed into the wall gap: stopped: {text}");
            assert!(text.contains("step"), "{text}");
        }
    }
}

/// A particle towed at 0.3 cells per step (Mach 0.52, just under run.max_speed = 0.35) across a
/// periodic box: the surface moves a third of a cell each step, so covered and uncovered cells
/// change every step. It must stay finite, or stop with the step and the cause.
#[test]
fn a_surface_moving_fast_across_the_lattice_stays_finite_or_stops_clearly() {
    let mut sim = simulation(
        r#"
[domain]
size = [32, 16, 16]
periodic = ["x", "y", "z"]
[[particle]]
center = [8.0, 8.0, 8.0]
radius = 4.0
motion = "prescribed"
velocity = [0.3, 0.0, 0.0]
[run]
steps = 200
"#,
    );
    match run_guarded(&mut sim, 200, 10) {
        Ok(()) => {
            sim.check_state().expect("the whole state passes the guard");
            let x = sim.solids().expect("bodies").particle_states()[0].center.x;
            assert!((x - (8.0 + 0.3 * 200.0)).abs() < 1e-9, "towed to {x}");
            println!("towed particle at 0.3: stable over 200 steps");
        }
        Err(SimError::Unstable { step, cause }) => {
            println!("towed particle at 0.3: stopped at step {step}: {cause}");
            assert!(
                cause.contains(" at (") || cause.contains("speed"),
                "{cause}"
            );
        }
        Err(e) => panic!("an error other than the guard's: {e}"),
    }
}

/// A small coupled scene (one short cilium, driven at a period of 100 steps) for 20,000 fluid
/// steps, two hundred beats: every state stays finite, the fluid speed stays below twice the
/// cilium tip's largest speed (nothing else drives the fluid, and the fluid moves no faster than
/// the wall that drives it in a flow this slow, up to the difference between the tip's mean motion
/// and its fastest node), and the fluid mass stays within 1e-4 of that after the first step
/// (covering and uncovering exchange mass with the body at each step; the refill takes the
/// neighbours' mean density, so the exchange averages out over beats). The thousand beats of
/// `a_small_coupled_scene_runs_100000_steps` hold the same bounds; they took three to five
/// minutes when tests were built at opt-level 1, and 82 s at the test profile's opt-level 3
/// (this run 17 s), a tenth of a whole CI run on 2 cores.
#[test]
fn a_small_coupled_scene_runs_20000_steps() {
    small_coupled_scene(20_000);
}

/// The scene of `a_small_coupled_scene_runs_20000_steps` for 100,000 steps, a thousand beats:
/// `cargo test --release --test stability -- --ignored`.
#[test]
#[ignore = "about a minute in release: the thousand-beat run"]
fn a_small_coupled_scene_runs_100000_steps() {
    small_coupled_scene(100_000);
}

fn small_coupled_scene(steps: u64) {
    let mut sim = simulation(&format!(
        r#"
[domain]
size = [12, 16, 12]
[fluid]
precision = "f32"
[cilia]
pattern = {{ count = [1, 1], spacing = 12.0, origin = [6.0, 0.0, 6.0] }}
length = 8.0
width = 4.0
node_spacing = 1.3333333333333333
[actuation]
angular_frequency = 0.06283185307179587
force = 0.002
[run]
steps = {steps}
"#
    ));
    // The fluid mass of the first step is the reference: the cells the cilium covers at its first
    // step leave the fluid then (about 5.6 % of this box).
    sim.step().expect("first step");
    let (d0, _) = sim.diagnostics().expect("finite after the first step");
    let mut last_tip = DVec3::from_slice(&sim.solids().expect("bodies").tip_positions());
    let mut tip_speed: f64 = 0.0;
    let mut worst_mass: f64 = 0.0;
    for t in 2..=steps {
        sim.step().expect("the coupled step holds");
        let tip = DVec3::from_slice(&sim.solids().expect("bodies").tip_positions());
        tip_speed = tip_speed.max((tip - last_tip).length());
        last_tip = tip;
        if t % 1000 == 0 {
            let (d, _) = sim.diagnostics().expect("stable");
            worst_mass = worst_mass.max(((d.mass - d0.mass) / d0.mass).abs());
            assert!(
                d.max_speed <= 2.0 * tip_speed,
                "step {t}: fluid speed {} against the tip's {tip_speed}",
                d.max_speed
            );
        }
    }
    sim.check_state().expect("the whole state passes the guard");
    println!("{steps} steps: largest tip speed {tip_speed:.3e}, worst mass drift {worst_mass:.2e}");
    assert!(worst_mass < 1e-4, "fluid mass drifted by {worst_mass:e}");
}

/// The hottest fluid a scene may ask for, near the viscous stability limit: kT = 1e-3 (thermal
/// speed 0.032, peaks near 0.19 per cell) at tau = 0.51 on each operator that can be
/// thermalised, with a free shell particle in the box. Each either runs 3000 steps with every
/// value finite, the fluid's mass, with what the node changes exchanged, within 1 % of its start,
/// and the mean kinetic energy per cell within a factor 2 of equipartition, 3 kT / 2; or it stops with an error that names the cause and the
/// place: the guard's (step and position), the coupling's when a shell node outruns
/// `run.max_speed` (particle and node), or the solid stage's when a node's substep goes
/// non-finite (the node); the step is the one the loop was taking, which `run` adds to the
/// message. The noise itself conserves mass cell by cell; what is not counted is the mass the
/// moving-wall term of the links carries across a surface whose nodes jitter at thermal speeds.
/// Measured: BGK stopped at step 442 (a shell node outran 0.3 cells a step) and TRT at step 50
/// (a node went non-finite in a substep): the shell's light nodes, kicked by the noise, are the
/// limit of running this hot near tau = 1/2 (kT = 1e-4 at tau = 1 runs, `tests/brownian.rs`).
/// Ladd ran, at 0.98 of equipartition, with the fluid mass 4.4e-2 below its start and 2.0e-3
/// once the node changes are counted: the 1 % bound is five times that uncounted part.
#[test]
fn a_hot_fluid_near_the_stability_limit_stays_at_its_temperature_or_stops_clearly() {
    for collision in ["bgk", "trt", "ladd"] {
        let text = format!(
            r#"
[domain]
size = [16, 16, 16]
periodic = ["x", "y", "z"]
[fluid]
tau = 0.51
collision = "{collision}"
kt = 1e-3
[[particle]]
center = [8.3, 8.1, 7.7]
radius = 3.0
[run]
steps = 3000
max_speed = 0.3
backend = "cpu"
[output]
every = 0
"#
        );
        let mut sim = simulation(&text);
        let (d0, _) = sim.diagnostics().expect("the start is finite");
        let mut stop = None;
        // The mass the node changes took out of the fluid (covered cells report what they held,
        // uncovered ones minus what they were filled with).
        let mut exchanged = 0.0;
        for t in 1..=3000u64 {
            let r = sim.step().and_then(|_| {
                if t % 100 == 0 {
                    sim.diagnostics().map(|_| ())
                } else {
                    Ok(())
                }
            });
            if let Err(e) = r {
                stop = Some((t, e));
                break;
            }
            if let Some((_, nodes)) = sim.last_exchange() {
                exchanged += nodes.iter().map(|e| e[3]).sum::<f64>();
            }
        }
        match stop {
            None => {
                let (d, fields) = sim.check_state().expect("a finite state");
                let cells = fields.density.len() as f64;
                let ke = kinetic_energy(&fields, sim.fluid().solid()) / cells;
                let ratio = ke / (1.5 * 1e-3);
                let drift = (d.mass + exchanged - d0.mass) / d0.mass;
                println!(
                    "{collision}: stable, fluid mass {:+.2e} of its start, {:+.2e} with what the node \
                     changes exchanged; kinetic energy per cell {ratio:.3} of 3kT/2",
                    (d.mass - d0.mass) / d0.mass,
                    drift
                );
                assert!(drift.abs() < 1e-2, "{collision}: mass {drift:e}");
                assert!(
                    (0.5..2.0).contains(&ratio),
                    "{collision}: kinetic energy {ratio} of equipartition"
                );
            }
            Some((t, e)) => {
                let m = e.to_string();
                println!("{collision}: stopped at step {t}: {m}");
                let guard = m.contains("unstable at step") && m.contains("at (");
                let coupling = m.contains("particle 0: node") && m.contains("run.max_speed");
                let solid = m.contains("solid node") && m.contains("non-finite during a substep");
                assert!(
                    guard || coupling || solid,
                    "{collision}: the stop should name the place and the cause: {m}"
                );
            }
        }
    }
}

/// The whole-state check of a run's last step, which searches the populations where the backend
/// keeps them, reports the first one beyond the bound by its direction and place, and a checkpoint
/// of that state is refused; in f32 as in f64 (the CPU's two precisions).
#[test]
fn a_population_beyond_the_bound_is_named_by_the_whole_state_check() {
    for precision in ["f64", "f32"] {
        let text = format!(
            "[domain]\nsize = [4, 3, 2]\n[fluid]\ntau = 0.8\nprecision = \"{precision}\"\n[run]\nsteps = 10\n"
        );
        let mut sim = simulation(&text);
        for _ in 0..3 {
            sim.step().expect("step");
        }
        sim.check_state().expect("a state at rest passes");
        let mut ck = sim.checkpoint(&text).expect("checkpoint");
        let layout = &sim.plan().layout;
        let cells = layout.grid.cells();
        // Populations 5 and its opposite of the scene's cell (1, 1, 1), centred at (1.5, 1.5,
        // 1.5), and a pair of a direction stored after them in another cell: in opposite pairs,
        // so that the cells' momentum stays zero and only the populations are beyond the bound.
        use ciliasim::lattice::OPPOSITE;
        let (cell, later) = (layout.cell_of([1, 1, 1]), layout.cell_of([2, 0, 0]));
        assert_eq!(layout.position(cell), [1.5; 3]);
        assert!(
            OPPOSITE[5] > 5 && OPPOSITE[11] > 5,
            "pairs stored after direction 5"
        );
        let mut g = ck.populations.to_f64();
        for (i, c, v) in [(5, cell, 1.25), (11, later, 1.1)] {
            g[i * cells + c] = v;
            g[OPPOSITE[i] * cells + c] = v;
        }
        ck.populations = match ck.populations {
            ciliasim::fluid::Populations::F64(_) => g.into(),
            ciliasim::fluid::Populations::F32(_) => {
                g.iter().map(|&v| v as f32).collect::<Vec<f32>>().into()
            }
        };
        sim.restore(&ck, &text).expect("restores");
        let err = sim
            .check_state()
            .expect_err("the state is beyond the bound");
        let msg = err.to_string();
        assert!(
            msg.contains("population 5 at (1.5, 1.5, 1.5)") && msg.contains("1.25e0"),
            "{precision}: {msg}"
        );
        let refused = sim
            .checked_checkpoint(&text)
            .expect_err("no checkpoint of it");
        assert_eq!(
            refused.to_string(),
            msg,
            "{precision}: the checkpoint's refusal"
        );
    }
}
