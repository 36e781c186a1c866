//! Bad scene files are refused with an error that names the file, the key, the value and what is
//! allowed, and never with a panic.

use ciliasim::scene::{Plan, SceneError, SceneSource};

const GOOD: &str = r#"
[domain]
size = [8, 6, 4]

[fluid]
tau = 0.8
collision = "bgk"
"#;

fn plan(text: &str) -> Result<Plan, SceneError> {
    let src = SceneSource::parse(text, "bad.toml")?;
    Plan::from_scene(&src)
}

fn message(text: &str) -> String {
    plan(text)
        .expect_err("the scene should be refused")
        .to_string()
}

#[test]
fn the_good_scene_and_the_embedded_default_are_accepted() {
    plan(GOOD).expect("the reference scene is valid");
    let src = SceneSource::default_scene();
    let p = Plan::from_scene(&src).expect("the default scene is valid");
    assert!(p.steps > 0);
    assert!(
        p.warnings.is_empty(),
        "default scene warns: {:?}",
        p.warnings
    );
}

#[test]
fn an_unknown_key_names_the_key_and_the_file() {
    let m = message(&GOOD.replace("tau = 0.8", "tau = 0.8\nviscocity = 0.1"));
    assert!(m.contains("bad.toml"), "{m}");
    assert!(m.contains("viscocity"), "{m}");
    assert!(m.contains("viscosity"), "should list the allowed keys: {m}");
}

#[test]
fn an_unknown_section_is_refused() {
    let m = message(&format!("{GOOD}\n[fluidd]\ntau = 1.0\n"));
    assert!(m.contains("fluidd"), "{m}");
}

#[test]
fn a_value_of_the_wrong_type_names_the_key() {
    let m = message(&GOOD.replace("tau = 0.8", "tau = \"fast\""));
    assert!(m.contains("bad.toml") && m.contains("tau"), "{m}");
}

#[test]
fn tau_below_one_half_is_refused_as_unstable() {
    let m = message(&GOOD.replace("tau = 0.8", "tau = 0.4"));
    assert!(
        m.contains("fluid.tau") && m.contains("0.4") && m.contains("1/2"),
        "{m}"
    );
    let m = message(&GOOD.replace("tau = 0.8", "viscosity = -0.01"));
    assert!(m.contains("fluid.viscosity") && m.contains("-0.01"), "{m}");
}

#[test]
fn a_negative_size_is_refused() {
    let m = message(&GOOD.replace("[8, 6, 4]", "[8, -6, 4]"));
    assert!(m.contains("domain.size") && m.contains("-6"), "{m}");
}

#[test]
fn an_unknown_operator_lists_the_allowed_ones() {
    let m = message(&GOOD.replace("\"bgk\"", "\"mrt2\""));
    assert!(
        m.contains("fluid.collision") && m.contains("\"ladd\""),
        "{m}"
    );
}

#[test]
fn a_wall_on_a_periodic_axis_is_refused() {
    let m = message(&format!(
        "{GOOD}\n[[wall]]\nface = \"x+\"\nvelocity = [0.0, 0.01, 0.0]\n"
    ));
    assert!(m.contains("wall[0].face") && m.contains("periodic"), "{m}");
}

#[test]
fn a_wall_speed_beyond_the_limit_is_refused_and_a_fast_force_warns() {
    let m = message(&format!(
        "{GOOD}\n[[wall]]\nface = \"y+\"\nvelocity = [0.5, 0.0, 0.0]\n"
    ));
    assert!(m.contains("max_speed"), "{m}");
    // F H^2 / (8 nu) with H = 6, nu = 0.1: F = 0.05 gives 2.25, far beyond 0.1.
    let p = plan(&GOOD.replace(
        "collision = \"bgk\"",
        "collision = \"bgk\"\nbody_force = [0.05, 0.0, 0.0]",
    ))
    .expect("a fast force is warned about, not refused");
    assert!(
        p.warnings.iter().any(|w| w.contains("peak speed")),
        "{:?}",
        p.warnings
    );
}

#[test]
fn a_domain_larger_than_memory_is_refused_before_allocating() {
    // 1600^3 cells fit 32-bit cell indices but need about 1.3 TiB.
    let m = message(&GOOD.replace("[8, 6, 4]", "[1600, 1600, 1600]"));
    assert!(
        m.contains("MiB") && m.contains("`domain.size`") && m.contains("fluid"),
        "{m}"
    );
    // 4000^3 cells do not fit 32-bit cell indices at all.
    let m = message(&GOOD.replace("[8, 6, 4]", "[4000, 4000, 4000]"));
    assert!(m.contains("domain.size") && m.contains("32-bit"), "{m}");
}

/// A GPU run keeps its populations on the device: its host estimate counts the masks (6 bytes a
/// cell) and what one direction of populations passes through on its way to or from a
/// checkpoint (16 bytes a cell), not two lattices. The same scene on the CPU counts two lattices
/// at its precision and the masks (2 x 19 x 8 + 3 bytes a cell in f64) and one direction read
/// from a checkpoint at its precision (8 in f64, 4 in f32): checkpoints pass one direction at a
/// time, without a copy of the lattice. The fields are counted only for a scene that reads them
/// (48 bytes a cell on the GPU's host, 64 on the CPU): the guard and the diagnostics need none.
#[test]
fn a_gpu_run_is_planned_with_the_host_memory_it_needs() {
    let gpu = plan(&format!("{GOOD}\n[run]\nbackend = \"gpu\"\n")).expect("valid");
    let cpu = plan(&format!("{GOOD}\n[run]\nbackend = \"cpu\"\n")).expect("valid");
    let cells = gpu.layout.grid.cells() as u64;
    assert_eq!(gpu.memory.fluid, cells * 6);
    assert_eq!(gpu.memory.checkpoint, cells * 16);
    assert_eq!(cpu.memory.fluid, cells * (2 * 19 * 8 + 3));
    let snapshots = "\n[output]\nfields_every = 10\n";
    for (backend, fields) in [("gpu", 48), ("cpu", 64)] {
        let without = plan(&format!("{GOOD}\n[run]\nbackend = \"{backend}\"\n")).expect("valid");
        let with = plan(&format!(
            "{GOOD}\n[run]\nbackend = \"{backend}\"\n{snapshots}"
        ))
        .expect("valid");
        assert_eq!(
            with.memory.fluid,
            without.memory.fluid + cells * fields,
            "{backend}"
        );
    }
    assert_eq!(cpu.memory.checkpoint, cells * 8);
    let cpu32 = plan(&format!(
        "{}\n[run]\nbackend = \"cpu\"\n",
        GOOD.replace(
            "collision = \"bgk\"",
            "collision = \"bgk\"\nprecision = \"f32\""
        )
    ))
    .expect("valid");
    assert_eq!(cpu32.memory.fluid, cells * (2 * 19 * 4 + 3));
    assert_eq!(cpu32.memory.checkpoint, cells * 4);
    assert_eq!(gpu.memory.links, cpu.memory.links);
    // Switching backends on the command line re-estimates the fluid's share alone.
    use ciliasim::scene::plan::BackendChoice;
    assert_eq!(gpu.memory_on(BackendChoice::Cpu), cpu.memory);
    assert_eq!(cpu.memory_on(BackendChoice::Gpu), gpu.memory);
    // A grid too large for the host is still refused on the GPU backend, by the same key.
    let m = message(&format!(
        "{}\n[run]\nbackend = \"gpu\"\n",
        GOOD.replace("[8, 6, 4]", "[1600, 1600, 1600]")
    ));
    assert!(m.contains("`domain.size`") && m.contains("MiB"), "{m}");
}

#[test]
fn f64_on_the_gpu_is_refused() {
    let m = message(&format!(
        "{}\n[run]\nbackend = \"gpu\"\n",
        GOOD.replace(
            "collision = \"bgk\"",
            "collision = \"bgk\"\nprecision = \"f64\""
        )
    ));
    assert!(m.contains("fluid.precision"), "{m}");
}

#[test]
fn every_shipped_scene_is_valid() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).expect("configs/ exists") {
        let path = entry.expect("readable entry").path();
        if path.extension().is_some_and(|e| e == "toml") {
            let src = SceneSource::read(&path).unwrap_or_else(|e| panic!("{e}"));
            Plan::from_scene(&src).unwrap_or_else(|e| panic!("{e}"));
            n += 1;
        }
    }
    assert!(n >= 1, "configs/ should hold scenes");
}

/// An MRT rate outside (0, 2) is refused with a message naming the key, the value and the range;
/// rates left out take the d'Humieres et al. (2002) values.
#[test]
fn an_mrt_rate_outside_zero_two_names_the_key_and_the_range() {
    use ciliasim::fluid::Collision;
    use ciliasim::fluid::collision::MrtRates;
    let mrt = GOOD.replace("\"bgk\"", "\"mrt\"");
    let p = plan(&mrt).expect("MRT with its default rates is valid");
    assert_eq!(
        p.collision,
        Collision::Mrt {
            tau: 0.8,
            rates: MrtRates::DHUMIERES_2002
        }
    );
    for key in ["mrt_s_e", "mrt_s_epsilon", "mrt_s_q", "mrt_s_pi", "mrt_s_m"] {
        for bad in ["2.0", "0.0", "-0.5", "nan", "1e300"] {
            let m = message(&format!("{mrt}{key} = {bad}\n"));
            assert!(
                m.contains(&format!("fluid.{key}")) && m.contains("(0, 2)"),
                "{key} = {bad}: {m}"
            );
        }
    }
    let p = plan(&format!("{mrt}mrt_s_q = 1.1\nmrt_s_pi = 1.9\n")).expect("rates inside (0, 2)");
    let Collision::Mrt { rates, .. } = p.collision else {
        panic!("the scene asked for MRT, got {:?}", p.collision)
    };
    assert_eq!((rates.s_q, rates.s_pi, rates.s_e), (1.1, 1.9, 1.19));
}

#[test]
fn gravity_without_a_free_particle_is_refused_with_what_it_acts_on() {
    let m = message(&format!("{GOOD}\n[gravity]\ng = [0.0, -1e-5, 0.0]\n"));
    assert!(m.contains("bad.toml") && m.contains("`gravity`"), "{m}");
    assert!(
        m.contains("free [[particle]]"),
        "should say what it needs: {m}"
    );
}

/// The weight goes back to the fluid along the periodic axes of g only; along a walled one the
/// walls carry it. The cilia, denser than the fluid, are not weighed, and the scene says so.
#[test]
fn gravity_is_balanced_along_its_periodic_axes_only_and_unweighed_cilia_are_warned() {
    let text = r#"
[domain]
size = [24, 28, 24]
[cilia]
pattern = { count = [1, 1], spacing = 12.0, origin = [6.0, 0.0, 6.0] }
length = 12.0
density = 1.5
[[particle]]
center = [12.0, 18.0, 12.0]
radius = 4.0
density = 2.0
[gravity]
g = [1e-5, -1e-5, 0.0]
"#;
    let p = plan(text).expect("a heavy particle beside cilia can be weighed");
    let g = p
        .bodies
        .as_ref()
        .and_then(|b| b.gravity)
        .expect("the plan has gravity");
    assert_eq!(g.balanced, [true, false, false]);
    assert!(
        p.warnings
            .iter()
            .any(|w| w.contains("cilia") && w.contains("not weighed")),
        "{:?}",
        p.warnings
    );
    let without = plan(&text.replace("[gravity]\ng = [1e-5, -1e-5, 0.0]\n", ""))
        .expect("the same scene without gravity");
    assert!(without.bodies.expect("bodies").gravity.is_none());
}
