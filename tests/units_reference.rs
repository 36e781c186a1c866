//! Lattice units to SI through a stated physical reference: the `Units` conversions against
//! numbers worked by hand, the `[units]` defaults (the first particle's radius is 10 micrometres
//! of water), and what `ciliasim check` prints.

use ciliasim::scene::units::physical_scale;
use ciliasim::scene::{Plan, SceneSource};
use ciliasim::units::Units;

/// Relative agreement to 1e-12: every number below is an exact scaling worked to at least 13
/// significant figures, so only floating-point rounding separates them.
fn close(got: f64, want: f64) -> bool {
    (got - want).abs() <= 1e-12 * want.abs()
}

/// R = 10 cells standing for 10 um, water (nu = 1e-6 m^2/s, rho = 1000 kg/m^3), tau = 1:
/// - dx = 10 um / 10 = 1e-6 m;
/// - nu_lattice = (tau - 1/2) / 3 = 1/6, so dt = nu_lattice dx^2 / nu = (1/6) 1e-12 / 1e-6
///   = 1.666...e-7 s;
/// - velocity scale dx / dt = 1e-6 / 1.666...e-7 = 6 m/s, so 1e-3 cells/step = 6 mm/s;
/// - force scale rho dx^4 / dt^2 = 1000 x 1e-24 / 2.777...e-14 = 3.6e-8 N = 36,000 pN;
/// - the thesis's Sp = 4 frequency omega = 1.02e-3 per step is f = omega / (2 pi dt)
///   = 1.6234e-4 / 1.666...e-7 = 974.03 Hz;
/// - pressure scale rho dx^2 / dt^2 = 1000 x 1e-12 / 2.777...e-14 = 36,000 Pa.
#[test]
fn a_ten_micrometre_particle_in_water_gives_the_hand_worked_scales() {
    let u = Units::from_viscosity(1e-6, 1.0 / 6.0, 1e-6, 1000.0);
    assert!(close(u.length_to_si(1.0), 1e-6));
    assert!(close(u.time_to_si(1.0), 1.0 / 6.0 * 1e-6), "{}", u.time);
    assert!(close(u.velocity_to_si(1e-3), 6e-3));
    assert!(close(u.force_to_si(1.0), 3.6e-8), "{}", u.force_to_si(1.0));
    assert!(close(u.pressure_to_si(1.0), 3.6e4));
    let f = u.frequency_to_si(1.02e-3 / (2.0 * std::f64::consts::PI));
    // 974.03 Hz to the 5 figures worked above.
    assert!((f - 974.03).abs() < 0.01, "{f}");
    assert!(close(u.mass_to_si(1.0), 1000.0 * 1e-18));
}

const SCENE: &str = r#"
[domain]
size = [30, 40, 30]
[fluid]
tau = 1.0
[[particle]]
center = [15.0, 20.0, 15.0]
radius = 10.0
[run]
steps = 10
"#;

#[test]
fn the_default_reference_is_the_first_particle_radius_at_ten_micrometres_of_water() {
    let src = SceneSource::parse(SCENE, "units.toml").expect("the scene parses");
    let sc = physical_scale(&src).expect("the defaults are valid");
    assert_eq!(sc.reference_length, 10.0);
    assert!(
        sc.reference.contains("particle[0].radius"),
        "{}",
        sc.reference
    );
    assert!(close(sc.units.length_to_si(1.0), 1e-6));
    assert!(close(sc.units.time_to_si(1.0), 1.0 / 6.0 * 1e-6));
    // The planner derives the same scale as the stand-alone reader of a stored scene.
    let plan = Plan::from_scene(&src).expect("the scene plans");
    assert_eq!(plan.scale, sc);

    // A stated reference wins: 20 cells are 1 mm of glycerol (nu = 1.1e-3, rho = 1260), so
    // dx = 5e-5 m and dt = (1/6) 2.5e-9 / 1.1e-3 = 3.787878...e-7 s.
    let text = format!(
        "{SCENE}[units]\nreference_length = 20.0\nreference_length_m = 1e-3\n\
         viscosity_m2_s = 1.1e-3\ndensity_kg_m3 = 1260.0\n"
    );
    let src = SceneSource::parse(&text, "units.toml").expect("the scene parses");
    let sc = physical_scale(&src).expect("valid");
    assert!(close(sc.units.length_to_si(1.0), 5e-5));
    assert!(close(sc.units.time_to_si(1.0), 2.5e-9 / 6.0 / 1.1e-3));
    assert!(close(sc.units.density, 1260.0));
}

/// What `ciliasim check` prints for a scene of this text (which it must accept).
fn check_output(scene_text: &str) -> String {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let scene = dir.path().join("units.toml");
    std::fs::write(&scene, scene_text).expect("the scene is written");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ciliasim"))
        .arg("check")
        .arg(&scene)
        .current_dir(dir.path())
        .output()
        .expect("ciliasim runs");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{text}");
    text
}

#[test]
fn check_prints_the_physical_scales_beside_the_lattice_ones() {
    let text = check_output(SCENE);
    for expected in [
        "particle[0].radius = 10 cells stands for 10 um",
        "1.0000 um",     // the cell size
        "1.6667e-7 s",   // the time step
        "6.0000e6 um/s", // one cell per step
        "3.6000e4 pN",   // the force scale
        "10.0000 um",    // the particle radius
    ] {
        assert!(text.contains(expected), "missing {expected:?} in\n{text}");
    }
}

/// With thermal fluctuations `check` gives k_B T in SI: the energy scale is the force scale
/// times the cell size, 3.6e-8 N x 1e-6 m = 3.6e-14 J, so kT = 1e-4 is 3.6e-18 J, the thermal
/// energy of 3.6e-18 / 1.380649e-23 = 2.6075e5 K (a lattice this coarse is hot at kT = 1e-4).
#[test]
fn check_prints_the_thermal_energy_in_si() {
    let text = check_output(&SCENE.replace("tau = 1.0", "tau = 1.0\nkt = 1e-4"));
    for expected in ["kT = 1e-4, seed 1", "3.6000e-18 J, k_B T at T = 2.6075e5 K"] {
        assert!(text.contains(expected), "missing {expected:?} in\n{text}");
    }
}
