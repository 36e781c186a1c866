//! End-to-end runs of the `ciliasim` binary: the HDF5 file of a run reopens with the stated
//! shapes and values, bad input exits with a message and no panic, and an interrupted run leaves a
//! readable file that says so.
#![cfg(feature = "hdf5")]

use hdf5::types::VarLenUnicode;
use std::path::Path;
use std::process::{Command, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_ciliasim");

/// Couette flow between a wall at rest (y = 0) and one moving at U = 1/128 (y = H = 8); 1/128 is
/// exact in f32, so the wall speed reaches the kernels unrounded.
const COUETTE: &str = r#"
name = "couette"
[domain]
size = [4, 8, 4]
[fluid]
tau = 1.0
collision = "bgk"
[[wall]]
face = "y+"
velocity = [0.0078125, 0.0, 0.0]
[run]
steps = 3000
backend = "cpu"
[output]
every = 100
fields_every = 1500
"#;

fn string_attr(file: &hdf5::File, name: &str) -> String {
    let v: VarLenUnicode = file
        .attr(name)
        .expect("attribute exists")
        .read_scalar()
        .expect("a string");
    v.as_str().to_string()
}

#[test]
fn a_couette_run_writes_a_file_with_the_stated_layout_and_the_linear_profile() {
    let dir = tempfile::tempdir().expect("temporary directory");
    let scene = dir.path().join("couette.toml");
    std::fs::write(&scene, COUETTE).expect("write scene");
    let out = dir.path().join("couette.h5");
    let status = Command::new(BIN)
        .args([
            "run",
            scene.to_str().expect("utf-8 path"),
            "--quiet",
            "--out",
            out.to_str().expect("utf-8"),
        ])
        .status()
        .expect("the binary runs");
    assert!(status.success());

    let file = hdf5::File::open(&out).expect("the results file reopens");
    assert_eq!(string_attr(&file, "status"), "completed");
    assert_eq!(string_attr(&file, "scene_text"), COUETTE);
    assert_eq!(string_attr(&file, "precision"), "f64");
    // Diagnostics at steps 0, 100, ..., 3000.
    let steps: Vec<u64> = file
        .dataset("diagnostics/step")
        .expect("steps")
        .read_raw()
        .expect("read");
    assert_eq!(steps, (0..=30).map(|k| 100 * k).collect::<Vec<u64>>());
    let momentum = file.dataset("diagnostics/momentum").expect("momentum");
    assert_eq!(momentum.shape(), vec![31, 3]);
    // Half-way bounce-back on moving walls conserves mass exactly (the wall term is odd in c_i).
    let mass: Vec<f64> = file
        .dataset("diagnostics/mass")
        .expect("mass")
        .read_raw()
        .expect("read");
    assert!(
        mass.iter().all(|m| (m - mass[0]).abs() < 1e-10 * mass[0]),
        "{mass:?}"
    );

    let v = file
        .dataset("fields/step_00003000/velocity")
        .expect("last snapshot");
    assert_eq!(v.shape(), vec![4, 8, 4, 3]);
    let u: Vec<f64> = v.read_raw().expect("velocity values");
    // Steady Couette flow is linear, u = U y / H, and LB with half-way walls reproduces it exactly;
    // after 3000 steps the slowest transient has decayed by exp(-nu pi^2 t / H^2) ~ e^-77.
    for k in 0..4 {
        for j in 0..8 {
            for i in 0..4 {
                let c = 3 * (i + 4 * (j + 8 * k));
                let exact = 0.0078125 * (j as f64 + 0.5) / 8.0;
                assert!(
                    (u[c] - exact).abs() < 1e-12,
                    "u_x at y = {}: {} vs {exact}",
                    j as f64 + 0.5,
                    u[c]
                );
                assert!(u[c + 1].abs() < 1e-12 && u[c + 2].abs() < 1e-12);
            }
        }
    }
    assert!(
        Path::new(&out.with_extension("xmf")).exists(),
        "the XDMF sidecar is written"
    );
}

#[test]
fn a_bad_scene_exits_with_an_error_that_names_the_key_and_does_not_panic() {
    let dir = tempfile::tempdir().expect("temporary directory");
    let scene = dir.path().join("bad.toml");
    std::fs::write(&scene, "[domain]\nsize = [4, 4, 4]\n[fluid]\ntau = 0.4\n").expect("write");
    let out = Command::new(BIN)
        .args(["run", scene.to_str().expect("utf-8")])
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.toml") && err.contains("fluid.tau"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn an_interrupted_run_leaves_a_readable_file_that_says_where_it_stopped() {
    let dir = tempfile::tempdir().expect("temporary directory");
    let scene = dir.path().join("long.toml");
    std::fs::write(&scene, COUETTE.replace("steps = 3000", "steps = 100000000")).expect("write");
    let out = dir.path().join("long.h5");
    let mut child = Command::new(BIN)
        .args([
            "run",
            scene.to_str().expect("utf-8"),
            "--quiet",
            "--out",
            out.to_str().expect("utf-8"),
        ])
        .stderr(Stdio::null())
        .spawn()
        .expect("the binary starts");
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let killed = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(killed.success());
    let status = child.wait().expect("the run ends");
    assert_eq!(
        status.code(),
        Some(130),
        "an interrupted run exits with 130"
    );
    let file = hdf5::File::open(&out).expect("the file of an interrupted run reopens");
    let st = string_attr(&file, "status");
    assert!(
        st.starts_with("interrupted at step") && st.contains("checkpoint"),
        "{st}"
    );
    assert!(
        out.with_extension("ckpt.h5").exists(),
        "an interrupted run writes a checkpoint to resume from"
    );
    let rows = file.dataset("diagnostics/step").expect("steps").shape()[0];
    assert!(
        rows >= 1,
        "diagnostics recorded before the interrupt are kept"
    );
}

#[test]
fn a_run_with_bodies_records_tips_particle_and_sampled_nodes_at_the_body_cadence() {
    let dir = tempfile::tempdir().expect("temporary directory");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cilia_solids.toml");
    let out = dir.path().join("bodies.h5");
    let status = Command::new(BIN)
        .args([
            "run",
            scene.to_str().expect("utf-8"),
            "--quiet",
            "--steps",
            "100",
            "--out",
            out.to_str().expect("utf-8"),
        ])
        .stderr(Stdio::null())
        .status()
        .expect("the binary runs");
    assert!(status.success());
    let file = hdf5::File::open(&out).expect("reopens");
    // bodies_every = 10 over 100 steps: records at 0, 10, ..., 100.
    let steps: Vec<f64> = file
        .dataset("bodies/step")
        .expect("steps")
        .read_raw()
        .expect("read");
    assert_eq!(steps, (0..=10).map(|k| 10.0 * k as f64).collect::<Vec<_>>());
    assert_eq!(
        file.dataset("bodies/cilia/tip_position")
            .expect("tips")
            .shape(),
        vec![11, 4 * 3]
    );
    for name in ["center", "velocity", "force"] {
        let d = file
            .dataset(&format!("bodies/particle_0/{name}"))
            .expect("particle series");
        assert_eq!(d.shape(), vec![11, 3], "{name}");
    }
    let c: Vec<f64> = file
        .dataset("bodies/particle_0/center")
        .expect("center")
        .read_raw()
        .expect("read");
    // The particle starts at its scene centre (geodesic nodes are symmetric about it).
    for (a, want) in [12.0, 22.0, 12.0].iter().enumerate() {
        assert!((c[a] - want).abs() < 1e-9, "centre[{a}] = {}", c[a]);
    }
    // node_stride = 8: a cilium of 4 x 4 x 13 = 208 nodes gives 26 sampled nodes.
    assert_eq!(
        file.dataset("bodies/nodes/body_0").expect("nodes").shape(),
        vec![11, 26 * 3]
    );
}

/// The solid cell of configs/cilia_solids.toml with a field snapshot and a checkpoint cadence.
fn resumable_scene() -> String {
    let base = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cilia_solids.toml"),
    )
    .expect("shipped scene");
    base.replace(
        "[output]\n",
        "[output]\nfields_every = 60\ncheckpoint_every = 30\n",
    )
}

fn run_to(scene: &Path, out: &Path, steps: u64, resume: Option<&Path>) {
    let mut cmd = Command::new(BIN);
    cmd.args([
        "run",
        scene.to_str().expect("utf-8"),
        "--quiet",
        "--backend",
        "cpu",
    ]);
    cmd.args([
        "--steps",
        &steps.to_string(),
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    if let Some(r) = resume {
        cmd.args(["--resume", r.to_str().expect("utf-8")]);
    }
    let status = cmd.stderr(Stdio::null()).status().expect("the binary runs");
    assert!(status.success(), "run to {steps} failed");
}

#[test]
fn a_run_resumed_from_its_checkpoint_ends_exactly_where_an_uninterrupted_run_ends() {
    let dir = tempfile::tempdir().expect("temporary directory");
    resumes_to_the_bit(dir.path(), &resumable_scene());
}

/// An f32 run's checkpoint holds its populations as they were (the file's f64 values are f32
/// values widened), so resuming from it loses nothing either.
#[test]
fn an_f32_run_resumed_from_its_checkpoint_ends_exactly_where_an_uninterrupted_run_ends() {
    let scene = resumable_scene() + "\n[fluid]\nprecision = \"f32\"\n";
    let dir = tempfile::tempdir().expect("temporary directory");
    let checkpoint = resumes_to_the_bit(dir.path(), &scene);
    let g: Vec<f64> = hdf5::File::open(&checkpoint)
        .expect("reopens")
        .dataset("populations")
        .expect("populations")
        .read_raw()
        .expect("values");
    assert!(g.iter().any(|&v| v != 0.0), "the flow has started");
    assert!(
        g.iter().all(|&v| v == v as f32 as f64),
        "every stored value is an f32 value"
    );
}

/// The values of dataset `name` of the results file at `path`.
fn read(path: &Path, name: &str) -> Vec<f64> {
    hdf5::File::open(path)
        .expect("reopens")
        .dataset(name)
        .expect(name)
        .read_raw()
        .expect("values")
}

/// Runs `text` in `dir` 60 steps whole and 30 + 30 steps through a checkpoint, requires the two
/// to agree to the bit, and returns the checkpoint's path.
fn resumes_to_the_bit(dir: &Path, text: &str) -> std::path::PathBuf {
    let scene = dir.join("resume.toml");
    std::fs::write(&scene, text).expect("write scene");
    let whole = dir.join("whole.h5");
    run_to(&scene, &whole, 60, None);
    let first = dir.join("first.h5");
    run_to(&scene, &first, 30, None);
    let second = dir.join("second.h5");
    let checkpoint = first.with_extension("ckpt.h5");
    run_to(&scene, &second, 60, Some(&checkpoint));

    // The CPU step is deterministic (no reduction feeds back into the state), so the fluid and
    // the bodies after 30 + 30 steps must equal those after 60 steps bit for bit.
    let u_whole = read(&whole, "fields/step_00000060/velocity");
    let u_resumed = read(&second, "fields/step_00000060/velocity");
    assert_eq!(u_whole, u_resumed, "velocity field after resuming");
    let tips_whole = read(&whole, "bodies/cilia/tip_position");
    let tips_resumed = read(&second, "bodies/cilia/tip_position");
    assert_eq!(
        tips_whole[tips_whole.len() - 12..],
        tips_resumed[tips_resumed.len() - 12..],
        "tips after resuming"
    );
    let steps: Vec<f64> = read(&second, "bodies/step");
    assert_eq!(
        steps.first(),
        Some(&30.0),
        "the resumed run records from the checkpoint's step on"
    );
    checkpoint
}

#[test]
fn a_checkpoint_of_another_scene_is_refused() {
    let dir = tempfile::tempdir().expect("temporary directory");
    let scene = dir.path().join("resume.toml");
    std::fs::write(&scene, resumable_scene()).expect("write scene");
    let first = dir.path().join("first.h5");
    run_to(&scene, &first, 30, None);
    let other = dir.path().join("other.toml");
    std::fs::write(
        &other,
        resumable_scene().replace("sperm_number = 4.0", "sperm_number = 5.0"),
    )
    .expect("write");
    let out = Command::new(BIN)
        .args(["run", other.to_str().expect("utf-8"), "--quiet", "--resume"])
        .arg(first.with_extension("ckpt.h5"))
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("different scene"), "{err}");
}

/// A run streamed in place (`fluid.streaming = "in-place"`), checkpointed after an odd step count
/// (its lattice swapped) and resumed, ends where the uninterrupted in-place run and the
/// two-lattice run end, bit for bit: the checkpoint is written from the aligned lattice and read
/// back into one.
#[test]
fn an_in_place_run_resumed_from_an_odd_step_ends_where_the_two_lattice_run_ends() {
    let dir = tempfile::tempdir().expect("temporary directory");
    let base = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cilia_solids.toml"),
    )
    .expect("shipped scene")
    .replace(
        "[output]\n",
        "[output]\nfields_every = 62\ncheckpoint_every = 31\n",
    );
    let two = dir.path().join("two.toml");
    std::fs::write(&two, format!("{base}\n[fluid]\nprecision = \"f32\"\n")).expect("write");
    let one = dir.path().join("one.toml");
    std::fs::write(
        &one,
        format!("{base}\n[fluid]\nprecision = \"f32\"\nstreaming = \"in-place\"\n"),
    )
    .expect("write");
    let two_whole = dir.path().join("two_whole.h5");
    run_to(&two, &two_whole, 62, None);
    let first = dir.path().join("first.h5");
    run_to(&one, &first, 31, None);
    let resumed = dir.path().join("resumed.h5");
    run_to(&one, &resumed, 62, Some(&first.with_extension("ckpt.h5")));
    for name in [
        "fields/step_00000062/velocity",
        "fields/step_00000062/density",
    ] {
        let (a, b) = (read(&two_whole, name), read(&resumed, name));
        assert!(a.iter().any(|&v| v != a[0]), "{name}: the flow has started");
        assert_eq!(a, b, "{name} after resuming in place");
    }
    let (a, b) = (
        read(&two_whole, "bodies/cilia/tip_position"),
        read(&resumed, "bodies/cilia/tip_position"),
    );
    assert_eq!(
        a[a.len() - 12..],
        b[b.len() - 12..],
        "tips after resuming in place"
    );
}
