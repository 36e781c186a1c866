//! Velocity Verlet on lattice-spring bodies in vacuum: energy conservation, clamped anchors, the
//! substep count for the thesis's bodies and the stability bound behind it.

use ciliasim::solid::linear::solve_static;
use ciliasim::solid::{
    CiliumSpec, ShellSpec, SolidError, SpringNetwork, VERLET_SAFETY, build_cilium, build_shell,
    stability_time_step, substeps_for_stability,
};
use glam::DVec3;

/// A small deterministic generator (splitmix64), so runs are reproducible without a dependency.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
    fn vec(&mut self) -> DVec3 {
        DVec3::new(self.next(), self.next(), self.next())
    }
}

/// Highest angular frequency of the linearised network by power iteration on M^-1 K.
fn highest_frequency(net: &SpringNetwork) -> f64 {
    let n = net.node_count();
    let mut rng = Rng(7);
    let mut u: Vec<DVec3> = (0..n).map(|_| rng.vec()).collect();
    let mut ku = vec![DVec3::ZERO; n];
    let mut lambda = 0.0;
    for _ in 0..400 {
        net.apply_linear_stiffness(&u, &mut ku);
        let w: Vec<DVec3> = (0..n).map(|i| ku[i] / net.masses()[i]).collect();
        let norm = w.iter().map(|v| v.length_squared()).sum::<f64>().sqrt();
        lambda = norm / u.iter().map(|v| v.length_squared()).sum::<f64>().sqrt();
        u = w.into_iter().map(|v| v / norm).collect();
    }
    lambda.sqrt()
}

/// Velocity Verlet on a harmonic mode conserves v^2/2 + omega^2 x^2 (1 - (omega dt)^2 / 4) / 2,
/// so the true energy of mode j departs from its start by at most (omega_j dt)^2 / 4 of that
/// mode's energy. Summed over modes for a start from rest at displacement `u` (or at the rest
/// shape with velocity `u`) the relative bound is (dt^2 / 4) sum_j E_j omega_j^2 / E, that is
/// (dt^2 / 4) (K u)^T M^-1 (K u) / (u^T K u) (or (dt^2 / 4) u^T K u / (u^T M u)).
fn verlet_energy_bound(net: &SpringNetwork, u: &[DVec3], dt: f64, from_rest: bool) -> f64 {
    let mut ku = vec![DVec3::ZERO; u.len()];
    net.apply_linear_stiffness(u, &mut ku);
    let m = net.masses();
    let free = |i: usize| {
        if net.is_anchored(i) {
            DVec3::ZERO
        } else {
            u[i]
        }
    };
    let uku: f64 = (0..u.len()).map(|i| free(i).dot(ku[i])).sum();
    let ratio = if from_rest {
        (0..u.len())
            .map(|i| ku[i].length_squared() / m[i])
            .sum::<f64>()
            / uku
    } else {
        uku / (0..u.len())
            .map(|i| m[i] * free(i).length_squared())
            .sum::<f64>()
    };
    dt * dt / 4.0 * ratio
}

#[test]
fn substeps_for_the_thesis_bodies_are_three_set_by_the_cilium() {
    let cilium = build_cilium(&CiliumSpec::default(), DVec3::ZERO).expect("cilium");
    let shell = build_shell(&ShellSpec::default(), DVec3::splat(30.0)).expect("shell");
    let plan = substeps_for_stability(&[&cilium.network, &shell.network], VERLET_SAFETY, None)
        .expect("plan");
    println!(
        "cilium dt limit {:.4}, shell dt limit {:.4}: {} substeps of {:.4}",
        stability_time_step(&cilium.network),
        stability_time_step(&shell.network),
        plan.substeps,
        plan.dt
    );
    // Interior cilium node: 18 springs of k = 2 E dx / 5 = 8/15 on m = (4/3)^3, so
    // dt_limit = 2 / sqrt(2 * 18 k / m) = 0.7027 and 1 / (0.5 * 0.7027) -> 3 substeps.
    let k = 8.0 / 15.0;
    let m = (4.0_f64 / 3.0).powi(3);
    assert!((plan.dt_limit - 2.0 / (36.0 * k / m).sqrt()).abs() < 1e-12);
    assert_eq!(plan.substeps, 3);
    assert!(
        substeps_for_stability(&[&shell.network], VERLET_SAFETY, None)
            .expect("shell")
            .substeps
            <= 2
    );
    // A fixed count is honoured when stable and refused with advice when not.
    assert_eq!(
        substeps_for_stability(&[&cilium.network], VERLET_SAFETY, Some(4))
            .expect("4")
            .substeps,
        4
    );
    let refused = substeps_for_stability(&[&cilium.network], VERLET_SAFETY, Some(1));
    assert!(
        matches!(refused, Err(SolidError::InvalidSpec { .. })),
        "{refused:?}"
    );
}

#[test]
fn stability_bound_lies_above_the_highest_vibration_frequency() {
    let cilium = build_cilium(&CiliumSpec::default(), DVec3::ZERO).expect("cilium");
    let shell = build_shell(&ShellSpec::default(), DVec3::ZERO).expect("shell");
    for (name, net) in [("cilium", &cilium.network), ("shell", &shell.network)] {
        let bound = 2.0 / stability_time_step(net);
        let actual = highest_frequency(net);
        println!(
            "{name}: omega_max = {actual:.4}, bound {bound:.4} (ratio {:.3})",
            actual / bound
        );
        // Power iteration approaches omega_max from below; the bound is rigorous, so any
        // excess beyond rounding would be a bug.
        assert!(actual <= bound * (1.0 + 1e-9));
    }
}

/// Plucks the thesis cilium by releasing it from rest in its linear static shape under the tip
/// force `force`, runs `periods` periods of mode 1 with substep `dt`, and returns the worst
/// relative energy deviation and the linear Verlet bound for that start.
fn pluck(force: f64, dt: f64, periods: f64) -> (f64, f64) {
    let mut c = build_cilium(&CiliumSpec::default(), DVec3::ZERO).expect("cilium");
    let mut load = vec![DVec3::ZERO; c.network.node_count()];
    for &t in &c.tip_nodes {
        load[t as usize] = DVec3::X * (force / 16.0);
    }
    // The static tip-load shape is the shape closest to mode 1 that needs no eigen-solve.
    let u = solve_static(&c.network, &load, 1e-12, 100_000).expect("static shape");
    let bound = verlet_energy_bound(&c.network, &u, dt, true);
    c.network.set_positions(|i, x| x + u[i]);
    let base: Vec<DVec3> = c
        .base_nodes
        .iter()
        .map(|&b| c.network.positions()[b as usize])
        .collect();
    c.network.refresh_forces(None).expect("forces");
    let zero = vec![DVec3::ZERO; c.network.node_count()];
    let e0 = c.network.energy();
    let steps = (periods * std::f64::consts::TAU / 2.652e-3 / dt) as usize;
    let mut worst = 0.0_f64;
    for _ in 0..steps {
        c.network.substep(dt, &zero).expect("stable");
        worst = worst.max((c.network.energy() / e0 - 1.0).abs());
    }
    for (&b, x0) in c.base_nodes.iter().zip(&base) {
        assert_eq!(
            c.network.positions()[b as usize],
            *x0,
            "anchored nodes never move"
        );
        assert_eq!(c.network.velocities()[b as usize], DVec3::ZERO);
    }
    (worst, bound)
}

/// A small pluck (tip deflection 2e-6) is linear: over ten periods of mode 1 at the planned 3
/// substeps the energy stays within the linear Verlet bound of `verlet_energy_bound`.
#[test]
fn small_pluck_conserves_energy_within_the_linear_verlet_bound() {
    let (worst, bound) = pluck(2e-9, 1.0 / 3.0, 10.0);
    println!("small pluck: worst relative energy deviation {worst:.2e}, bound {bound:.2e}");
    assert!(worst < bound);
}

/// A large pluck (tip deflection 2, 5 % of L) feeds energy through the springs' geometric
/// nonlinearity into fast axial and shear modes, where Verlet's energy error is largest, so the
/// deviation rises above the linear bound (measured 1.6e-3 at dt = 1/3). It must stay bounded and
/// be Verlet's own error: halving dt must cut it by 4 (second order), here held to 3.5 to 4.5.
#[test]
fn large_pluck_energy_error_is_bounded_and_second_order_in_the_substep() {
    let (coarse, _) = pluck(2e-3, 1.0 / 3.0, 3.0);
    let (fine, _) = pluck(2e-3, 1.0 / 6.0, 3.0);
    println!("large pluck: worst deviation {coarse:.3e} at dt = 1/3, {fine:.3e} at 1/6");
    assert!(coarse < 2e-3);
    assert!(
        (3.5..4.5).contains(&(coarse / fine)),
        "order: ratio {}",
        coarse / fine
    );
}

/// Random velocities excite every mode, the fastest at omega_max dt = 0.52 (omega_max = 1.557
/// from the power iteration above). The energy fluctuates within the linear Verlet bound of
/// `verlet_energy_bound` (plus 10 %) and must not drift: the mean over the last 500 substeps
/// stays within 1 % of the mean over the first 500.
#[test]
fn randomly_excited_cilium_energy_fluctuates_but_does_not_drift() {
    let mut c = build_cilium(&CiliumSpec::default(), DVec3::ZERO).expect("cilium");
    let mut rng = Rng(42);
    c.network.set_velocities(|_, _| rng.vec() * 1e-3);
    c.network.refresh_forces(None).expect("forces");
    let bound = 1.1 * verlet_energy_bound(&c.network, c.network.velocities(), 1.0 / 3.0, false);
    let zero = vec![DVec3::ZERO; c.network.node_count()];
    let e0 = c.network.energy();
    let mut history = Vec::new();
    for _ in 0..30_000 {
        c.network.substep(1.0 / 3.0, &zero).expect("stable");
        history.push(c.network.energy());
    }
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let (first, last) = (mean(&history[..500]), mean(&history[history.len() - 500..]));
    let worst = history
        .iter()
        .map(|e| (e / e0 - 1.0).abs())
        .fold(0.0, f64::max);
    println!(
        "random: worst deviation {worst:.3e} (bound {bound:.3e}), drift of the mean {:.2e}",
        last / first - 1.0
    );
    assert!(worst < bound);
    assert!((last / first - 1.0).abs() < 0.01);
    for &b in &c.base_nodes {
        assert_eq!(
            c.network.velocities()[b as usize],
            DVec3::ZERO,
            "anchors stay at rest"
        );
    }
}

/// A time step far above the limit must stop with an error naming the cause, not run on with NaN.
#[test]
fn unstable_time_step_stops_with_a_non_finite_error() {
    let mut s = build_shell(&ShellSpec::default(), DVec3::ZERO).expect("shell");
    let dt = 3.0 * stability_time_step(&s.network);
    let mut rng = Rng(3);
    s.network.set_velocities(|_, _| rng.vec() * 1e-3);
    s.network.refresh_forces(None).expect("forces");
    let zero = vec![DVec3::ZERO; s.network.node_count()];
    let outcome = (0..100_000).try_for_each(|_| s.network.substep(dt, &zero));
    assert!(
        matches!(outcome, Err(SolidError::NonFinite { .. })),
        "{outcome:?}"
    );
}
