//! The stepper runs only the stages a scene calls for, and the stability guard stops an unstable
//! run with the step and the cause.

use ciliasim::scene::plan::BackendChoice;
use ciliasim::scene::{Plan, SceneSource};
use ciliasim::sim::run::Run;
use ciliasim::sim::solids::SolidStage;
use ciliasim::sim::{SimError, Simulation, Stage, open_backend, run_stages};

fn simulation(text: &str) -> Simulation {
    let src = SceneSource::parse(text, "test.toml").expect("scene parses");
    let plan = Plan::from_scene(&src).expect("scene is valid");
    let fluid = open_backend(&plan, BackendChoice::Cpu).expect("the CPU backend always opens");
    Simulation::new(plan, fluid).expect("a fluid-only scene builds")
}

const CHANNEL: &str = r#"
[domain]
size = [4, 8, 4]
[fluid]
tau = 0.9
body_force = [1e-6, 0.0, 0.0]
[output]
every = 10
"#;

#[test]
fn a_steady_fluid_only_scene_runs_only_the_fluid_and_diagnostics() {
    let sim = simulation(CHANNEL);
    assert_eq!(sim.stages(), vec![Stage::Fluid, Stage::Diagnostics]);
}

#[test]
fn an_oscillating_force_and_snapshots_add_their_stages() {
    let text = CHANNEL
        .replace(
            "body_force = [1e-6, 0.0, 0.0]",
            "body_force = [1e-6, 0.0, 0.0]\nbody_force_omega = 0.01",
        )
        .replace("every = 10", "every = 10\nfields_every = 5");
    let sim = simulation(&text);
    assert_eq!(
        sim.stages(),
        vec![
            Stage::OscillatingForce,
            Stage::Fluid,
            Stage::Diagnostics,
            Stage::Snapshots
        ]
    );
}

fn particle(periodic: &str, extra: &str) -> String {
    format!(
        r#"
[domain]
size = [16, 16, 16]
periodic = {periodic}
[fluid]
tau = 1.0
{extra}
[[particle]]
center = [8.2, 7.9, 8.1]
radius = 4.0
density = 2.0
[output]
every = 0
"#
    )
}

#[test]
fn gravity_adds_its_stages_only_when_the_scene_has_it() {
    let all = r#"["x", "y", "z"]"#;
    let base = [
        Stage::Coupling,
        Stage::Fluid,
        Stage::ForceSpreading,
        Stage::Solids,
        Stage::Diagnostics,
    ];
    assert_eq!(simulation(&particle(all, "")).stages(), base.to_vec());

    // Along a walled axis the walls carry the weight: nothing is given back to the fluid.
    let gravity = "[gravity]\ng = [0.0, -1e-5, 0.0]";
    let walled = simulation(&format!("{}\n{gravity}", particle(r#"["x", "z"]"#, ""))).stages();
    assert!(walled.contains(&Stage::Gravity), "{walled:?}");
    assert!(!walled.contains(&Stage::GravityBalance), "{walled:?}");

    // Fully periodic: the balance runs after the coupling (which knows the covered cells) and
    // before the oscillating force, which then sets the sum of the two.
    let text = format!(
        "{}\n{gravity}",
        particle(
            all,
            "body_force = [1e-6, 0.0, 0.0]\nbody_force_omega = 0.01"
        )
    );
    assert_eq!(
        simulation(&text).stages(),
        vec![
            Stage::Coupling,
            Stage::GravityBalance,
            Stage::OscillatingForce,
            Stage::Fluid,
            Stage::ForceSpreading,
            Stage::Solids,
            Stage::Gravity,
            Stage::Diagnostics,
        ]
    );
}

/// The embedded default scene is a small experiment D: coupled cilia and a free particle, with
/// contact. At t = 0 the tip force a cos(omega t) is at its positive maximum along x, and the
/// cilia start straight and at rest, so in the first steps every tip moves toward +x.
#[test]
fn the_default_scene_is_a_coupled_deposition_cell_whose_tips_start_toward_the_force() {
    let src = SceneSource::default_scene();
    let plan = Plan::from_scene(&src).expect("default scene is valid");
    let fluid = open_backend(&plan, BackendChoice::Cpu).expect("CPU backend");
    let mut sim = Simulation::new(plan, fluid).expect("the default scene builds");
    let stages = sim.stages();
    for s in [
        Stage::Coupling,
        Stage::Fluid,
        Stage::ForceSpreading,
        Stage::Solids,
        Stage::Contact,
    ] {
        assert!(stages.contains(&s), "{s:?} missing from {stages:?}");
    }
    let tips = |sim: &Simulation| sim.solids().expect("bodies").tip_positions();
    let start = tips(&sim);
    assert_eq!(start.len(), 12, "four cilia");
    for _ in 0..20 {
        sim.step().expect("a step of the default scene succeeds");
    }
    sim.diagnostics().expect("stable after 20 steps");
    let now = tips(&sim);
    for c in 0..4 {
        assert!(
            now[3 * c] > start[3 * c],
            "cilium {c}: tip x {} -> {}",
            start[3 * c],
            now[3 * c]
        );
    }
}

#[test]
fn an_unstable_run_stops_with_the_step_and_the_cause() {
    // tau = 0.5005 with a strong force: the flow accelerates past run.max_speed within a few
    // hundred steps (a viscosity of 1.7e-4 barely resists F = 1e-3 in a 8-cell channel).
    let text = r#"
[domain]
size = [4, 8, 4]
[fluid]
tau = 0.5005
collision = "bgk"
body_force = [1e-3, 0.0, 0.0]
[run]
max_speed = 0.2
"#;
    let mut sim = simulation(text);
    let mut failure = None;
    for _ in 0..2000 {
        sim.step().expect("the fluid step itself does not fail");
        if sim.due(10)
            && let Err(e) = sim.diagnostics()
        {
            failure = Some(e);
            break;
        }
    }
    match failure {
        Some(SimError::Unstable { step, cause }) => {
            assert!(step > 0 && step % 10 == 0, "step {step}");
            assert!(
                cause.contains("max_speed") || cause.contains("finite"),
                "{cause}"
            );
        }
        other => panic!("expected an instability error, got {other:?}"),
    }
}

/// The default scene with every record it can take: what `ciliasim check` lists (from the plan and
/// the bodies, without a fluid backend) and what the run loop iterates are one list, in the order
/// they run; the stepper's list is that one without the records that read nothing from the fluid.
#[test]
fn check_the_stepper_and_the_run_loop_list_the_same_stages() {
    let mut text: toml::Value =
        toml::from_str(ciliasim::scene::DEFAULT_SCENE).expect("the default scene is TOML");
    let t = text.as_table_mut().expect("a table");
    let extra: toml::Value = toml::from_str(
        r#"
fields_every = 10
plane = [{ normal = "y", at = 25.0 }]
tracers = [{ normal = "y", at = 40.0 }]
"#,
    )
    .expect("TOML");
    let m = t
        .get_mut("measurements")
        .and_then(|m| m.as_table_mut())
        .expect("[measurements]");
    m.extend(extra.as_table().expect("a table").clone());
    let out = t
        .get_mut("output")
        .and_then(|o| o.as_table_mut())
        .expect("[output]");
    out.insert("meshes_every".into(), toml::Value::Integer(100));
    out.insert("checkpoint_every".into(), toml::Value::Integer(1000));
    let text = toml::to_string(&text).expect("serialises");
    let src = SceneSource::parse(&text, "all.toml").expect("scene parses");
    let plan = Plan::from_scene(&src).expect("scene is valid");
    let bodies = plan.bodies.as_ref().expect("bodies");
    let solids = SolidStage::new(
        bodies,
        plan.layout.size.map(|n| n as f64),
        plan.layout.periodic,
    )
    .expect("the bodies build");
    let listed = run_stages(&plan, Some(&solids));
    assert_eq!(
        listed,
        vec![
            Stage::Coupling,
            Stage::Fluid,
            Stage::ForceSpreading,
            Stage::Solids,
            Stage::Contact,
            Stage::Diagnostics,
            Stage::Snapshots,
            Stage::Measurements,
            Stage::PlaneAverages,
            Stage::Tracers,
            Stage::BodyRecords,
            Stage::Meshes,
            Stage::Checkpoints,
        ]
    );
    let fluid = open_backend(&plan, BackendChoice::Cpu).expect("CPU backend");
    let sim = Simulation::new(plan, fluid).expect("the scene builds");
    // The stepper lists its own stages and the record stages that read the fluid back.
    let stepper: Vec<Stage> = listed
        .iter()
        .copied()
        .filter(|s| ![Stage::Measurements, Stage::BodyRecords, Stage::Meshes].contains(s))
        .collect();
    assert_eq!(sim.stages(), stepper);
    let run = Run::new(sim, &text);
    assert_eq!(run.stages(), listed);
}

/// `ciliasim check` prints the stage list of a scene without running it.
#[test]
fn check_prints_the_stages_of_a_fluid_only_scene() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ciliasim"))
        .args([
            "check",
            concat!(env!("CARGO_MANIFEST_DIR"), "/configs/couette.toml"),
        ])
        .output()
        .expect("the binary runs");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(
        text.lines()
            .any(|l| l == "stages     fluid, diagnostics, snapshots"),
        "{text}"
    );
}

/// `ciliasim check` of a GPU scene prints what the device keeps: the 16 x 16 array (480 x 102 x
/// 480 cells) in one lattice of 16-bit values holds 19 x 2 bytes a cell, 851 MiB, and in two
/// lattices of f32 four times that.
#[test]
fn check_prints_the_device_memory_of_a_gpu_scene() {
    let scene = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/large_array_sp5.toml"
    ))
    .expect("the shipped scene");
    let dir = std::env::temp_dir().join(format!("ciliasim-check-device-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let device_line = |text: &str, name: &str| {
        let path = dir.join(name);
        std::fs::write(&path, text).expect("scene written");
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_ciliasim"))
            .arg("check")
            .arg(&path)
            .output()
            .expect("the binary runs");
        let stdout = String::from_utf8_lossy(&out.stdout).to_string();
        assert!(out.status.success(), "{stdout}");
        stdout
            .lines()
            .find(|l| l.starts_with("device "))
            .map(str::to_string)
    };
    let cells: u64 = 480 * 102 * 480;
    let gpu = scene.replace("[run]", "[run]\nbackend = \"gpu\"");
    let two = device_line(&gpu, "two.toml").expect("a GPU scene has a device line");
    assert!(
        two.contains(&format!("{} MiB", (2 * 19 * cells * 4) >> 20))
            && two.contains("two lattices"),
        "{two}"
    );
    let one = gpu.replace(
        "precision = \"f32\"",
        "precision = \"f16\"\nstreaming = \"in-place\"",
    );
    let one = device_line(&one, "one.toml").expect("a GPU scene has a device line");
    assert!(
        one.contains(&format!("{} MiB", (19 * cells * 2) >> 20)) && one.contains("in place"),
        "{one}"
    );
    assert_eq!((19 * cells * 2) >> 20, 851);
    let cpu = scene.replace("[run]", "[run]\nbackend = \"cpu\"");
    assert_eq!(
        device_line(&cpu, "cpu.toml"),
        None,
        "a CPU run has no device line"
    );
    std::fs::remove_dir_all(&dir).ok();
}
