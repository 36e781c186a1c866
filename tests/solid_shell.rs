//! Shell particles in vacuum: the built geometry, rigid-body invariance, momentum conservation and
//! the breathing mode against the thin-shell estimate of the modulus relation.

use ciliasim::solid::shell::shell_spring_constant;
use ciliasim::solid::{ShellParticle, ShellSpec, SpringNetwork, build_shell};
use glam::{DQuat, DVec3};

fn thesis_shell() -> ShellParticle {
    build_shell(&ShellSpec::default(), DVec3::new(30.0, 50.0, 30.0)).expect("thesis shell builds")
}

#[test]
fn thesis_shell_has_two_spheres_of_642_nodes_a_gap_of_1_4_and_a_closed_outward_surface() {
    let s = thesis_shell();
    assert_eq!(s.nodes_per_sphere, 642);
    assert_eq!(s.network.node_count(), 1284);
    // 1920 edges per sphere: two surface springs, two diagonals each, plus 642 normal springs.
    assert_eq!(s.network.spring_count(), 1920 * 4 + 642);
    assert_eq!(s.surface.triangles().len(), 1280);
    assert_eq!(s.surface.nodes().len(), 642);
    // The thesis quotes "about 1.4".
    println!("gap {:.4}, k {:.5}", s.thickness, s.spring_constant);
    assert!((s.thickness - 1.4).abs() < 0.01);
    let x = s.network.positions();
    // Closed: area vectors cancel to rounding; outward: positive enclosed volume, a little under
    // the sphere's (an inscribed polyhedron of 1280 faces loses under 1 %).
    assert!(s.surface.total_area_vector(x).length() < 1e-9);
    let sphere = 4.0 / 3.0 * std::f64::consts::PI * 1000.0;
    let v = s.surface.enclosed_volume(
        &x.iter()
            .map(|p| *p - DVec3::new(30.0, 50.0, 30.0))
            .collect::<Vec<_>>(),
    );
    assert!(v > 0.99 * sphere && v < sphere, "volume {v} of {sphere}");
    // Masses: density 1 times the shell volume.
    let shell_volume = 4.0 / 3.0 * std::f64::consts::PI * (1000.0 - (10.0 - s.thickness).powi(3));
    assert!((s.network.total_mass() / shell_volume - 1.0).abs() < 1e-12);
}

#[test]
fn rigid_translation_and_rotation_store_no_spring_energy() {
    let mut s = thesis_shell();
    let c = s.network.center_of_mass();
    let q = DQuat::from_axis_angle(DVec3::new(1.0, 2.0, -0.5).normalize(), 1.234);
    s.network
        .set_positions(|_, x| c + DVec3::new(3.5, -7.25, 11.0) + q * (x - c));
    // Springs are exactly frame-indifferent; what is left is rounding of positions near 40 in
    // magnitude, about (1e-14)^2 k per spring.
    let energy = s.network.spring_energy();
    println!("energy after rigid motion {energy:e}");
    assert!(energy < 1e-20);
    let mut f = vec![DVec3::ZERO; s.network.node_count()];
    s.network.accumulate_spring_forces(&mut f);
    assert!(f.iter().all(|v| v.length() < 1e-12));
}

#[test]
fn free_shell_conserves_momentum_and_angular_momentum() {
    let mut s = thesis_shell();
    // A spin, a drift and a squeeze: all interact through the springs.
    let c = s.network.center_of_mass();
    s.network.set_velocities(|i, x| {
        let r = x - c;
        DVec3::new(1e-3, 0.0, -2e-3)
            + DVec3::new(0.0, 0.0, 5e-4).cross(r)
            + r * (1e-3 * ((i % 7) as f64 - 3.0))
    });
    s.network.refresh_forces(None).expect("forces");
    let momentum = |n: &SpringNetwork| n.center_of_mass_velocity() * n.total_mass();
    let angular = |n: &SpringNetwork| -> DVec3 {
        n.positions()
            .iter()
            .zip(n.velocities())
            .zip(n.masses())
            .map(|((x, v), m)| x.cross(*v) * *m)
            .sum()
    };
    let (p0, l0) = (momentum(&s.network), angular(&s.network));
    let zero = vec![DVec3::ZERO; s.network.node_count()];
    for _ in 0..2000 {
        s.network.substep(0.5, &zero).expect("stable");
    }
    // Pairwise central forces conserve both exactly; rounding of sums over 1284 nodes of
    // magnitude ~50 leaves ~1e-12 relative.
    assert!((momentum(&s.network) - p0).length() < 1e-12 * p0.length().max(1.0));
    assert!((angular(&s.network) - l0).length() < 1e-10 * l0.length());
}

/// Spring energy with the outer sphere scaled radially by (R + d_out) / R and the inner one by
/// (R_i + d_in) / R_i about the centre.
fn breathing_energy(s: &ShellParticle, d_out: f64, d_in: f64) -> f64 {
    let mut n = s.network.clone();
    let c = n.center_of_mass();
    let (r_out, r_in) = (s.radius, s.radius - s.thickness);
    let split = s.nodes_per_sphere;
    n.set_positions(|i, x| {
        let (r, d) = if i < split {
            (r_out, d_out)
        } else {
            (r_in, d_in)
        };
        c + (x - c) * ((r + d) / r)
    });
    n.spring_energy()
}

/// The breathing mode: the radially symmetric motions of the two spheres span a 2 x 2 problem
/// (stiffness from finite differences of the spring energy, mass N m per sphere); its lower root
/// is breathing, the upper one the thickness mode. The thin-shell estimate is
/// omega^2 = 2 E h / ((1 - nu) R_m^2 sigma), R_m the mid-surface radius, sigma the mass per area,
/// with E from k = sqrt(3) h E / 5 and nu = 1/4 (shell.rs).
#[test]
fn breathing_frequency_matches_the_thin_shell_estimate_of_the_modulus_relation() {
    let spec = ShellSpec::default();
    let s = build_shell(&spec, DVec3::ZERO).expect("shell");
    let d = 1e-4;
    let e = |a: f64, b: f64| breathing_energy(&s, a, b);
    let koo = (e(d, 0.0) - 2.0 * e(0.0, 0.0) + e(-d, 0.0)) / (d * d);
    let kii = (e(0.0, d) - 2.0 * e(0.0, 0.0) + e(0.0, -d)) / (d * d);
    let koi = (e(d, d) - e(d, -d) - e(-d, d) + e(-d, -d)) / (4.0 * d * d);
    let m = s.network.total_mass() / 2.0;
    let (tr, det) = ((koo + kii) / m, (koo * kii - koi * koi) / (m * m));
    let omega_b = (0.5 * (tr - (tr * tr - 4.0 * det).sqrt())).sqrt();
    let omega_t = (0.5 * (tr + (tr * tr - 4.0 * det).sqrt())).sqrt();
    let rm = s.radius - s.thickness / 2.0;
    let sigma = s.network.total_mass() / (4.0 * std::f64::consts::PI * rm * rm);
    let thin = (2.0 * spec.shell_modulus * s.thickness / (0.75 * rm * rm * sigma)).sqrt();
    let e_network = spec.shell_modulus * (omega_b / thin).powi(2);
    println!(
        "breathing omega {omega_b:.5} (thin shell {thin:.5}, {:+.2} %), thickness mode {omega_t:.4}; \
         modulus the network shows in breathing {e_network:.4} vs {:.4}",
        (omega_b / thin - 1.0) * 100.0,
        spec.shell_modulus
    );
    assert!(
        (shell_spring_constant(spec.shell_modulus, s.thickness) - s.spring_constant).abs() < 1e-15
    );

    // The 2 x 2 estimate is the real dynamics: release the breathing eigenvector and time it.
    let (a, b) = (koo / m - omega_b * omega_b, koi / m);
    let (d_out, d_in) = (-b, a);
    let scale = 1e-3 / d_out.abs().max(d_in.abs());
    let mut n = s.network.clone();
    let split = s.nodes_per_sphere;
    let (r_out, r_in) = (s.radius, s.radius - s.thickness);
    n.set_positions(|i, x| {
        let (r, dd) = if i < split {
            (r_out, d_out)
        } else {
            (r_in, d_in)
        };
        x * ((r + dd * scale) / r)
    });
    n.refresh_forces(None).expect("forces");
    let zero = vec![DVec3::ZERO; n.node_count()];
    let dt = 0.25;
    let radius = |n: &SpringNetwork| {
        n.positions()[..split]
            .iter()
            .map(|p| p.length())
            .sum::<f64>()
            / split as f64
    };
    let r0 = radius(&s.network);
    let (mut crossings, mut prev) = (Vec::new(), radius(&n) - r0);
    for step in 1..=4000 {
        n.substep(dt, &zero).expect("stable");
        let now = radius(&n) - r0;
        if prev * now < 0.0 {
            crossings.push(dt * (step as f64 - now / (now - prev)));
        }
        prev = now;
    }
    let period =
        2.0 * (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64;
    let omega_dyn = std::f64::consts::TAU / period;
    println!(
        "timed breathing omega {omega_dyn:.5} over {} half periods",
        crossings.len() - 1
    );
    println!(
        "timed vs thin shell {:+.2} %",
        (omega_dyn / thin - 1.0) * 100.0
    );
    // The 2 x 2 problem restricts nodes to uniform radial motion, so it is a Rayleigh-Ritz upper
    // bound; the free network also relaxes tangentially (12 five-valent nodes, edge lengths
    // spread by the projection) and breathes lower, measured 1.7 % lower. Verlet at
    // omega dt = 0.023 shifts the timed frequency by only (omega dt)^2 / 24 ~ 2e-5.
    assert!(omega_dyn < omega_b);
    assert!(omega_b / omega_dyn - 1.0 < 0.03);
    // Against the thin shell: +0.55 % (Ritz) and -1.1 % (timed). Thick-shell terms are of order
    // (h / R_m)^2 / 12 ~ 0.2 %, so the mesh's tangential softness is the main deviation; 3 %
    // holds both with room for the mesh effects.
    assert!((omega_b / thin - 1.0).abs() < 0.03);
    assert!((omega_dyn / thin - 1.0).abs() < 0.03);
}
