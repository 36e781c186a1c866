//! Cilia in vacuum: the builder's geometry, static deflection and vibration against beam theory,
//! and the large deflection of the A = 5 experiment.

use ciliasim::solid::linear::{Mode, lowest_mode, solve_static};
use ciliasim::solid::{
    Cilium, CiliumSpec, RelaxOptions, SquarePattern, SurfaceWeighting, build_cilia_array,
    build_cilium, effective_bending_stiffness, relax_static,
};
use ciliasim::units::{BeamProperties, force_from_dimensionless_amplitude};
use glam::DVec3;

fn thesis_cilium() -> Cilium {
    build_cilium(&CiliumSpec::default(), DVec3::ZERO).expect("thesis cilium builds")
}

fn tip_load(c: &Cilium, force: DVec3) -> Vec<DVec3> {
    let mut load = vec![DVec3::ZERO; c.network.node_count()];
    for &t in &c.tip_nodes {
        load[t as usize] = force / c.tip_nodes.len() as f64;
    }
    load
}

fn mean_tip(c: &Cilium, u: &[DVec3]) -> DVec3 {
    c.tip_nodes.iter().map(|&t| u[t as usize]).sum::<DVec3>() / c.tip_nodes.len() as f64
}

#[test]
fn thesis_cilium_is_4_by_4_nodes_across_and_31_long_with_its_base_on_the_wall() {
    let c = thesis_cilium();
    assert_eq!((c.nodes_across, c.nodes_along), (4, 31));
    assert_eq!(c.network.node_count(), 4 * 4 * 31);
    assert_eq!(c.tip_nodes.len(), 16);
    assert_eq!(c.base_nodes.len(), 16);
    let x = c.network.positions();
    for &b in &c.base_nodes {
        assert!(c.network.is_anchored(b as usize));
        assert!(
            x[b as usize].y.abs() < 1e-12,
            "base layer sits in the wall plane y = 0"
        );
    }
    // Exact multiples of dx: the geometry is exact to rounding.
    assert!((c.tip_position().y - 40.0).abs() < 1e-12);
    let (lo, hi) = x.iter().fold((DVec3::MAX, DVec3::MIN), |(lo, hi), p| {
        (lo.min(*p), hi.max(*p))
    });
    assert!(((hi - lo) - DVec3::new(4.0, 40.0, 4.0)).length() < 1e-12);
    // Springs: 3 axial and 6 face-diagonal directions, minus those leaving the 4 x 31 x 4 block.
    let (n, m) = (4usize, 31usize);
    let axial = 2 * (n - 1) * m * n + n * n * (m - 1);
    let diagonal = 2 * (n - 1) * (n - 1) * m + 4 * (n - 1) * (m - 1) * n;
    assert_eq!(c.network.spring_count(), axial + diagonal);
}

#[test]
fn cilium_surface_is_closed_but_for_the_base_and_faces_outward() {
    let c = thesis_cilium();
    let x = c.network.positions();
    // Four 4 x 40 sides and a 4 x 4 tip.
    assert!((c.surface.area(x) - (4.0 * 160.0 + 16.0)).abs() < 1e-9);
    // An open box's area vectors sum to the missing base, outward -y: -(b^2) y.
    let open = c.surface.total_area_vector(x);
    assert!(
        (open - DVec3::new(0.0, 16.0, 0.0)).length() < 1e-9,
        "{open}"
    );
    // Every node but the 2 x 2 core of the 30 layers below the tip (the base face is not wetted).
    assert_eq!(c.surface.nodes().len(), 496 - 4 * 30);
}

#[test]
fn tilted_cilium_leans_toward_plus_x_by_its_angle_and_arrays_follow_the_pattern() {
    let spec = CiliumSpec {
        tilt_deg: 45.0,
        ..Default::default()
    };
    let c = build_cilium(&spec, DVec3::new(15.0, 0.0, 15.0)).expect("tilted cilium builds");
    let tip = c.tip_position() - c.base_center;
    let expected = DVec3::new(1.0, 1.0, 0.0).normalize() * 40.0;
    assert!((tip - expected).length() < 1e-9, "{tip}");
    assert!((c.axis - expected / 40.0).length() < 1e-12);
    let pattern = SquarePattern {
        count: [2, 2],
        spacing: 30.0,
        origin: [15.0, 0.0, 15.0],
    };
    let array = build_cilia_array(&CiliumSpec::default(), &pattern).expect("array builds");
    let bases: Vec<[f64; 3]> = array.iter().map(|c| c.base_center.to_array()).collect();
    assert_eq!(
        bases,
        vec![
            [15.0, 0.0, 15.0],
            [45.0, 0.0, 15.0],
            [15.0, 0.0, 45.0],
            [45.0, 0.0, 45.0]
        ]
    );
    let bad = SquarePattern {
        spacing: 3.0,
        ..pattern
    };
    assert!(
        build_cilia_array(&CiliumSpec::default(), &bad).is_err(),
        "overlapping cilia"
    );
    let bad_length = CiliumSpec {
        length: 41.0,
        ..Default::default()
    };
    assert!(
        build_cilium(&bad_length, DVec3::ZERO).is_err(),
        "L not a multiple of dx"
    );
}

/// Linear tip deflection under a tip force, relative to F L^3 / (3 E I) with I = b^4 / 12 for
/// the same L = 40 and b = 4 resolved by `across` nodes (dx = b / (across - 1)).
fn deflection_ratio(across: usize) -> f64 {
    deflection_ratio_weighted(across, SurfaceWeighting::Uniform)
}

fn deflection_ratio_weighted(across: usize, surface_weighting: SurfaceWeighting) -> f64 {
    let spec = CiliumSpec {
        node_spacing: 4.0 / (across - 1) as f64,
        surface_weighting,
        ..Default::default()
    };
    let c = build_cilium(&spec, DVec3::ZERO).expect("cilium builds");
    let force = 1e-4;
    let u = solve_static(&c.network, &tip_load(&c, DVec3::X * force), 1e-10, 100_000)
        .expect("CG converges on an anchored cantilever");
    mean_tip(&c, &u).x / (force * 40.0_f64.powi(3) / (3.0 * spec.bending_stiffness()))
}

/// The lattice with every spring at full k (the thesis's model) is stiffer in bending than the
/// continuum beam of width b: surface springs carry the stiffness of a node-centred cube dx^3
/// that reaches dx/2 beyond the surface nodes, so the section bends roughly like one of width
/// b + dx. The excess falls like 1/(nodes across); measured (deflection / beam theory):
/// 3 across 0.353, 4 across 0.479, 6 across 0.628, 8 across 0.711, that is EI_eff / EI - 1 =
/// 1.83, 1.09, 0.59, 0.41, with (n - 1)(EI_eff/EI - 1) = 3.66, 3.27, 2.95, 2.87 levelling off.
/// The tolerance (1 % on each ratio) is the spread expected from CG's 1e-10 residual plus a
/// margin for summation order; what is asserted is the measured convergence table.
#[test]
fn static_tip_deflection_approaches_beam_theory_as_the_section_is_resolved() {
    let measured: Vec<(usize, f64)> = [3, 4, 6]
        .into_iter()
        .map(|n| (n, deflection_ratio(n)))
        .collect();
    for (n, r) in &measured {
        println!("{n} nodes across: deflection / (F L^3 / 3 E I) = {r:.4}");
    }
    for ((_, expected), (n, r)) in [(3, 0.353), (4, 0.479), (6, 0.628)].iter().zip(&measured) {
        assert!((r / expected - 1.0).abs() < 0.01, "{n} across: {r}");
    }
    // The model converges to beam theory: the excess stiffness shrinks at least like 1/(n - 1).
    let excess = |r: f64| 1.0 / r - 1.0;
    assert!(measured.windows(2).all(|w| excess(w[1].1) < excess(w[0].1)));
    assert!(excess(measured[2].1) * 5.0 < excess(measured[0].1) * 2.0 * 1.05);
}

/// With springs and masses weighted by the cells that share them, the block is an assembly of
/// identical cubic cells whose outer nodes bound the beam, and the deflection converges to beam
/// theory at second order: measured ratios 0.812, 0.905, 0.964 for 3, 4, 6 nodes across, so
/// (n - 1)^2 (1 - ratio) = 0.75, 0.86, 0.90. The mass is then exactly rho b^2 L. Same 1 % band
/// as above on the recorded values.
#[test]
fn cell_shared_weighting_converges_to_beam_theory_at_second_order() {
    let measured: Vec<(usize, f64)> = [3, 4, 6]
        .into_iter()
        .map(|n| {
            (
                n,
                deflection_ratio_weighted(n, SurfaceWeighting::CellShared),
            )
        })
        .collect();
    for (n, r) in &measured {
        println!("cell-shared, {n} nodes across: deflection / (F L^3 / 3 E I) = {r:.4}");
    }
    for ((_, expected), (n, r)) in [(3, 0.812), (4, 0.905), (6, 0.964)].iter().zip(&measured) {
        assert!((r / expected - 1.0).abs() < 0.01, "{n} across: {r}");
    }
    let spec = CiliumSpec {
        surface_weighting: SurfaceWeighting::CellShared,
        ..Default::default()
    };
    let c = build_cilium(&spec, DVec3::ZERO).expect("cilium builds");
    assert!((c.network.total_mass() / (16.0 * 40.0) - 1.0).abs() < 1e-12);
}

/// Roots of the cantilever with a tip point mass of ratio r = M_tip / (mu L):
/// 1 + cos x cosh x + r x (cos x sinh x - sin x cosh x) = 0, x = beta L. For r = 0 the roots are
/// 1.8751 and 4.6941.
fn cantilever_root(r: f64, guess: f64) -> f64 {
    let g = |x: f64| 1.0 + x.cos() * x.cosh() + r * x * (x.cos() * x.sinh() - x.sin() * x.cosh());
    let (mut lo, mut hi) = (guess - 0.8, guess + 0.2);
    assert!(g(lo) * g(hi) < 0.0, "bracket the root near {guess}");
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if g(lo) * g(mid) <= 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn first_two_bending_frequencies_match_euler_bernoulli_with_the_lattice_stiffness_and_mass() {
    assert!((cantilever_root(0.0, 1.8751) - 1.8751).abs() < 1e-4);
    assert!((cantilever_root(0.0, 4.6941) - 4.6941).abs() < 1e-4);
    let spec = CiliumSpec::default();
    let c = thesis_cilium();
    // Beam theory with the lattice's own E I (from the static deflection, which includes the
    // surface stiffening above) and its own mass: 16 nodes of rho dx^3 per layer dx, plus the
    // tip layer's extra half layer as a point mass (a lumped layer stands for dx of beam, the end
    // layer for dx / 2), r = 1/60.
    let ei = spec.bending_stiffness() / deflection_ratio(4);
    let mu = 16.0 * spec.node_mass() / spec.node_spacing;
    let r = 8.0 * spec.node_mass() / (mu * 40.0);
    let omega = |x: f64| x * x / 1600.0 * (ei / mu).sqrt();
    let x = c.network.positions();
    let shape = |f: &dyn Fn(f64) -> f64, axis: DVec3| -> Vec<DVec3> {
        x.iter().map(|p| axis * f(p.y / 40.0)).collect()
    };
    let iterations = 40;
    let m1 =
        lowest_mode(&c.network, &shape(&|s| s * s, DVec3::X), &[], iterations).expect("mode 1");
    // The square section makes the two bending planes degenerate: deflate both.
    let m1z = lowest_mode(
        &c.network,
        &shape(&|s| s * s, DVec3::Z),
        std::slice::from_ref(&m1),
        iterations,
    )
    .expect("mode 1 in z");
    let deflate: Vec<Mode> = vec![m1.clone(), m1z.clone()];
    let m2 = lowest_mode(
        &c.network,
        &shape(&|s| s * s - 1.5 * s * s * s, DVec3::X),
        &deflate,
        iterations,
    )
    .expect("mode 2");
    let (b1, b2) = (
        omega(cantilever_root(r, 1.8751)),
        omega(cantilever_root(r, 4.6941)),
    );
    let (e1, e2) = (m1.omega / b1 - 1.0, m2.omega / b2 - 1.0);
    println!(
        "omega_1 = {:.5e} (beam {b1:.5e}, {:+.2} %), omega_1z = {:.5e}, omega_2 = {:.5e} (beam {b2:.5e}, {:+.2} %)",
        m1.omega,
        e1 * 100.0,
        m1z.omega,
        m2.omega,
        e2 * 100.0
    );
    println!(
        "plain Euler-Bernoulli with the nominal E I = 21.33 and rho b^2: omega_1 = {:.5e}, omega_2 = {:.5e}",
        1.8751_f64.powi(2) / 1600.0 * (21.333 / 16.0_f64).sqrt(),
        4.6941_f64.powi(2) / 1600.0 * (21.333 / 16.0_f64).sqrt()
    );
    assert!(
        (m1z.omega / m1.omega - 1.0).abs() < 1e-6,
        "square section: degenerate planes"
    );
    // Tolerances from Timoshenko's corrections for L / b_eff ~ 7.5 (b_eff = b + dx): shear and
    // rotary inertia lower omega_n by about (beta_n r_g)^2 (1 + E / (kappa G)) / 2 with r_g^2 =
    // b_eff^2 / 12 and E / (kappa G) = 3 for nu = 1/4: about 1 % for mode 1 and 7 % for mode 2
    // (the static E I already absorbs the shear part for mode 1). Bound: 2 % and 8 %; measured
    // -0.43 % and -6.1 %.
    assert!(e1.abs() < 0.02, "mode 1 off by {e1}");
    assert!(e2.abs() < 0.08, "mode 2 off by {e2}");
}

/// A = 5 (a = 3 A E I / L^2 = 0.2) pushes the tip far past the small-deflection range. Damped
/// relaxation must settle to a bounded equilibrium that matches the inextensible elastica with
/// the lattice's E I; the 5 % tolerance covers the shear compliance and the axial stretch that
/// the elastica leaves out (a few per cent at this aspect ratio, see the deflection test).
#[test]
fn amplitude_five_static_deflection_is_large_bounded_and_matches_the_elastica() {
    let spec = CiliumSpec::default();
    let beam = BeamProperties {
        youngs_modulus: 1.0,
        width: 4.0,
        length: 40.0,
    };
    let force = force_from_dimensionless_amplitude(5.0, &beam);
    let mut c = thesis_cilium();
    let load = tip_load(&c, DVec3::X * force);
    let report = relax_static(
        &mut c.network,
        &load,
        RelaxOptions {
            dt: 1.0 / 3.0,
            damping_rate: 0.01,
            force_tolerance: 1e-9,
            max_steps: 400_000,
        },
    )
    .expect("damped relaxation settles");
    let tip = c.tip_position();
    let ei = spec.bending_stiffness() / deflection_ratio(4);
    let (ex, ey) = elastica_tip(force * 1600.0 / ei);
    println!(
        "A = 5: tip at ({:.3}, {:.3}) after {} steps; elastica ({:.3}, {:.3})",
        tip.x,
        tip.y,
        report.steps,
        ex * 40.0,
        ey * 40.0
    );
    assert!(
        tip.is_finite() && tip.length() < 41.0,
        "bounded: the beam barely stretches"
    );
    assert!(
        tip.x > 20.0,
        "large deflection: the linear theory's 5 L is far off"
    );
    assert!((tip.x / (ex * 40.0) - 1.0).abs() < 0.05);
    assert!((tip.y / (ey * 40.0) - 1.0).abs() < 0.05);
}

/// Tip position (x, y) / L of an inextensible cantilever under a fixed-direction tip load with
/// alpha = F L^2 / (E I): theta'' = -alpha cos(theta) in s / L, theta(0) = 0, theta'(1) = 0,
/// solved by shooting on theta'(0) with RK4.
fn elastica_tip(alpha: f64) -> (f64, f64) {
    let shoot = |k0: f64| -> (f64, f64, f64) {
        let n = 4000;
        let h = 1.0 / n as f64;
        let (mut th, mut k, mut x, mut y) = (0.0_f64, k0, 0.0, 0.0);
        let f = |th: f64, k: f64| (k, -alpha * th.cos(), th.sin(), th.cos());
        for _ in 0..n {
            let a = f(th, k);
            let b = f(th + 0.5 * h * a.0, k + 0.5 * h * a.1);
            let c = f(th + 0.5 * h * b.0, k + 0.5 * h * b.1);
            let d = f(th + h * c.0, k + h * c.1);
            th += h / 6.0 * (a.0 + 2.0 * b.0 + 2.0 * c.0 + d.0);
            k += h / 6.0 * (a.1 + 2.0 * b.1 + 2.0 * c.1 + d.1);
            x += h / 6.0 * (a.2 + 2.0 * b.2 + 2.0 * c.2 + d.2);
            y += h / 6.0 * (a.3 + 2.0 * b.3 + 2.0 * c.3 + d.3);
        }
        (k, x, y)
    };
    // theta'(1) decreases with theta'(0) on the first branch; bisect it to zero.
    let (mut lo, mut hi) = (0.0, alpha);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if shoot(mid).0 > 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let (_, x, y) = shoot(0.5 * (lo + hi));
    (x, y)
}

/// Specs are plain data for the scene file: missing keys take the thesis's values, unknown keys
/// are refused so that a typo cannot silently fall back to a default.
#[test]
fn cilium_spec_reads_from_toml_with_defaults_and_refuses_unknown_keys() {
    let spec: CiliumSpec = toml::from_str("tilt_deg = 45.0\nsurface_weighting = \"cell_shared\"")
        .expect("valid spec parses");
    assert_eq!(spec.tilt_deg, 45.0);
    assert_eq!(spec.surface_weighting, SurfaceWeighting::CellShared);
    assert_eq!(spec.length, 40.0);
    assert!(toml::from_str::<CiliumSpec>("lenght = 40.0").is_err());
    let shell: ciliasim::solid::ShellSpec =
        toml::from_str("radius = 8.0").expect("shell spec parses");
    assert_eq!(
        (shell.radius, shell.subdivisions, shell.thickness),
        (8.0, 3, None)
    );
    let morse: ciliasim::solid::MorseContact =
        toml::from_str("epsilon = 0.01").expect("morse parses");
    assert_eq!((morse.r0, morse.epsilon), (1.8, 0.01));
}

/// Hard case, dynamically: the A = 5 tip force ramped up smoothly, F (1 - cos(pi t / T)) / 2
/// over T = 8000 steps (3.4 periods of mode 1, so the ramp leaves little free vibration), then
/// held for 4000 steps, undamped in vacuum at the planned 3 substeps. The cilium must follow the
/// large deflection without blowing up: the tip stays within 5 % of L of the relaxed static
/// state (residual vibration of the finite ramp) and no spring strains more than 10 % beyond the
/// static state's largest strain (about 18 %: at A = 5 the base carries a moment F y_tip ~ 4, a
/// curvature M / EI_eff ~ 0.09 and so outer-fibre strains near 0.09 b / 2).
/// (Switched on abruptly instead, the undamped cilium overshoots through the wall plane, which
/// cilia do not feel, and its vibration energy spreads into the fast lattice modes with 50 %
/// local strains; that stays bounded and is the same at half the substep, but it only means
/// something with the fluid's damping.)
#[test]
fn smoothly_ramped_amplitude_five_drive_in_vacuum_follows_the_static_deflection() {
    let beam = BeamProperties {
        youngs_modulus: 1.0,
        width: 4.0,
        length: 40.0,
    };
    let force = force_from_dimensionless_amplitude(5.0, &beam);
    let mut relaxed = thesis_cilium();
    let load = tip_load(&relaxed, DVec3::X * force);
    relax_static(
        &mut relaxed.network,
        &load,
        RelaxOptions {
            dt: 1.0 / 3.0,
            damping_rate: 0.01,
            force_tolerance: 1e-9,
            max_steps: 400_000,
        },
    )
    .expect("damped relaxation settles");
    let target = relaxed.tip_position();
    let static_strain = max_spring_strain(&relaxed);
    let mut c = thesis_cilium();
    c.network.refresh_forces(None).expect("forces");
    let mut external = vec![DVec3::ZERO; c.network.node_count()];
    let (dt, ramp, hold) = (1.0 / 3.0, 8000.0, 4000.0);
    let substeps = ((ramp + hold) / dt) as usize;
    let (mut max_miss, mut max_strain) = (0.0_f64, 0.0_f64);
    for s in 0..substeps {
        let t = (s + 1) as f64 * dt;
        let ramp_factor = if t < ramp {
            0.5 * (1.0 - (std::f64::consts::PI * t / ramp).cos())
        } else {
            1.0
        };
        for (f, l) in external.iter_mut().zip(&load) {
            *f = *l * ramp_factor;
        }
        c.network
            .substep(dt, &external)
            .expect("the drive must not blow the cilium up");
        if t > ramp {
            max_miss = max_miss.max((c.tip_position() - target).length());
        }
        if s % 50 == 0 {
            max_strain = max_strain.max(max_spring_strain(&c));
        }
    }
    println!(
        "ramped A = 5: static tip ({:.2}, {:.2}), static max strain {static_strain:.4}; after the ramp \
         the tip stays within {max_miss:.3}; max spring strain {max_strain:.4}",
        target.x, target.y
    );
    assert!(max_miss < 0.05 * 40.0);
    assert!(max_strain < 1.1 * static_strain);
}

fn max_spring_strain(c: &Cilium) -> f64 {
    let x = c.network.positions();
    c.network
        .springs()
        .iter()
        .map(|sp| ((x[sp.b as usize] - x[sp.a as usize]).length() / sp.rest_length - 1.0).abs())
        .fold(0.0, f64::max)
}

/// The library's effective bending stiffness is the deflection test's E I_eff: 21.33 / 0.4787 =
/// 44.6 for the thesis's cilium (same 1 % band), and close to nominal for a well-resolved
/// cell-shared section (8 across: ratio 0.982 measured, so within 3 %).
#[test]
fn effective_bending_stiffness_reports_the_lattice_beam() {
    let thesis = effective_bending_stiffness(&CiliumSpec::default()).expect("solves");
    println!("thesis cilium: E I_eff = {thesis:.3} (nominal 21.333)");
    assert!((thesis / 44.57 - 1.0).abs() < 0.01);
    let fine = CiliumSpec {
        node_spacing: 4.0 / 7.0,
        surface_weighting: SurfaceWeighting::CellShared,
        ..Default::default()
    };
    let ei = effective_bending_stiffness(&fine).expect("solves");
    assert!((ei / fine.bending_stiffness() - 1.0).abs() < 0.03, "{ei}");
}
