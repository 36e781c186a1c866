//! The `ciliasim` binary under faults: a blow-up after the last regular stability check is not
//! reported as completed; results are never overwritten without --force, never over an input,
//! and never while a live run holds them; a second signal or the grace period ends a run inside
//! a step that does not end, leaving a readable file; a file size limit stops a run before the
//! record that does not fit, naming it and its step; bench refuses grids it cannot run; a
//! damaged checkpoint is refused on --resume.
//!
//! The tests take `SERIAL`: HDF5 1.10 locks files with flock and a child process inherits the
//! descriptors of files the test process has open (see tests/output_interrupted.rs), which would
//! make one test's reader look like a live run to another test's `--force`.
#![cfg(feature = "hdf5")]

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use hdf5::types::VarLenUnicode;

const BIN: &str = env!("CARGO_BIN_EXE_ciliasim");
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// A near-inviscid flow past a sphere that blows up between steps 100 and 600 (tau = 0.5001):
/// with check_every = 1000 no regular check sees it.
const BLOWS_UP: &str = r#"
[domain]
size = [24, 16, 24]
[fluid]
tau = 0.5001
collision = "trt"
initial_velocity = [0.2, 0.0, 0.0]
[[obstacle]]
kind = "sphere"
center = [12.0, 8.0, 12.0]
radius = 4.0
[run]
check_every = 1000
backend = "cpu"
[output]
every = 0
checkpoint_every = 600
"#;

/// A tiny Couette cell, quick to step.
const SMALL: &str = r#"
[domain]
size = [4, 8, 4]
[fluid]
tau = 1.0
collision = "bgk"
[[wall]]
face = "y+"
velocity = [0.0078125, 0.0, 0.0]
[run]
steps = 20
backend = "cpu"
[output]
every = 10
"#;

/// One fluid step that takes seconds: a shell of 81,924 nodes (radius 40, edges of 0.69 cells) at
/// the 1000-substep limit, about 7 s a step on 2 cores.
const SLOW_STEP: &str = r#"
[domain]
size = [84, 84, 84]
[fluid]
precision = "f32"
[[particle]]
center = [42.0, 42.0, 42.0]
radius = 40.0
subdivisions = 6
[solid]
substeps = 1000
[run]
steps = 100
backend = "cpu"
[output]
every = 1
"#;

fn run(dir: &Path, scene: &str, args: &[&str]) -> Output {
    let path = dir.join("scene.toml");
    std::fs::write(&path, scene).expect("write the scene");
    Command::new(BIN)
        .current_dir(dir)
        .arg("run")
        .arg("scene.toml")
        .arg("--quiet")
        .args(args)
        .output()
        .expect("the binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn status_of(path: &Path) -> String {
    let file = hdf5::File::open(path).expect("the results file opens");
    let v: VarLenUnicode = file
        .attr("status")
        .expect("status")
        .read_scalar()
        .expect("a string");
    v.as_str().to_string()
}

fn diagnostics_rows(path: &Path) -> usize {
    hdf5::File::open(path)
        .expect("opens")
        .dataset("diagnostics/step")
        .expect("diagnostics")
        .shape()[0]
}

#[test]
fn a_blow_up_after_the_last_regular_check_fails_the_run_and_writes_no_checkpoint() {
    let _s = serial();
    let dir = tempfile::tempdir().expect("temporary directory");
    let o = run(dir.path(), BLOWS_UP, &["--steps", "600", "--out", "r.h5"]);
    let err = stderr(&o);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("unstable at step 600") && !err.contains("panicked"),
        "{err}"
    );
    let st = status_of(&dir.path().join("r.h5"));
    assert!(st.starts_with("failed:") && st.contains("step 600"), "{st}");
    assert!(
        !dir.path().join("r.ckpt.h5").exists(),
        "an unstable state is never checkpointed"
    );
}

#[test]
fn results_are_replaced_only_with_force_and_never_over_the_scene_or_a_live_run() {
    let _s = serial();
    let dir = tempfile::tempdir().expect("temporary directory");
    let d = dir.path();
    assert!(run(d, SMALL, &["--out", "r.h5"]).status.success());
    let first = std::fs::metadata(d.join("r.h5")).expect("written").len();
    let o = run(d, SMALL, &["--out", "r.h5"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("already exists") && stderr(&o).contains("--force"));
    assert_eq!(
        std::fs::metadata(d.join("r.h5")).expect("kept").len(),
        first,
        "a refused run leaves the earlier file as it was"
    );
    assert!(
        run(d, SMALL, &["--out", "r.h5", "--force"])
            .status
            .success()
    );
    assert_eq!(status_of(&d.join("r.h5")), "completed");

    // The scene itself, and a hard link to it under a results name.
    std::fs::hard_link(d.join("scene.toml"), d.join("alias.h5")).expect("link");
    for out in ["scene.toml", "alias.h5", "./scene.toml"] {
        let o = run(d, SMALL, &["--out", out, "--force"]);
        assert!(!o.status.success(), "--out {out}");
        assert!(
            stderr(&o).contains("never write over its input"),
            "{}",
            stderr(&o)
        );
    }
    assert_eq!(
        std::fs::read_to_string(d.join("scene.toml")).expect("the scene is intact"),
        SMALL
    );
    let o = run(
        d,
        &SMALL.replace("[output]", "[output]\nfile = \"scene.toml\""),
        &[],
    );
    assert!(stderr(&o).contains("output.file"), "{}", stderr(&o));

    // A live run holds its file: --force must not touch it.
    std::fs::write(
        d.join("long.toml"),
        SMALL.replace("steps = 20", "steps = 100000000"),
    )
    .expect("write");
    let mut live = Command::new(BIN)
        .current_dir(d)
        .args(["run", "long.toml", "--quiet", "--out", "live.h5"])
        .stderr(Stdio::null())
        .spawn()
        .expect("starts");
    wait_for(&d.join("live.h5"));
    std::thread::sleep(Duration::from_millis(300));
    let before = std::fs::metadata(d.join("live.h5")).expect("live").len();
    let o = run(d, SMALL, &["--out", "live.h5", "--force"]);
    stop(&mut live);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("in use by another process"),
        "{}",
        stderr(&o)
    );
    assert!(std::fs::metadata(d.join("live.h5")).expect("kept").len() >= before);
    assert!(status_of(&d.join("live.h5")).starts_with("interrupted at step"));
}

fn wait_for(path: &Path) {
    let start = Instant::now();
    while !path.exists() {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "{path:?} never appeared"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn signal(child: &Child, name: &str) {
    let ok = Command::new("kill")
        .args([&format!("-{name}"), &child.id().to_string()])
        .status()
        .expect("kill runs")
        .success();
    assert!(ok);
}

fn stop(child: &mut Child) {
    signal(child, "INT");
    let _ = child.wait();
}

/// Waits for `child` at most `limit`, returning its exit code and how long it took.
fn wait_at_most(child: &mut Child, limit: Duration) -> (Option<i32>, Duration) {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("waits") {
            return (status.code(), start.elapsed());
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the run did not stop within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn start_slow(dir: &Path, out: &str, extra: &[&str]) -> Child {
    std::fs::write(dir.join("slow.toml"), SLOW_STEP).expect("write");
    let child = Command::new(BIN)
        .current_dir(dir)
        .args(["run", "slow.toml", "--quiet", "--out", out])
        .args(extra)
        .stderr(Stdio::null())
        .spawn()
        .expect("starts");
    wait_for(&dir.join(out));
    // Let it get into its first (seconds-long) step.
    std::thread::sleep(Duration::from_millis(500));
    child
}

#[test]
fn a_second_signal_ends_a_step_that_does_not_end_and_leaves_a_readable_file() {
    let _s = serial();
    let dir = tempfile::tempdir().expect("temporary directory");
    let mut child = start_slow(dir.path(), "slow.h5", &[]);
    signal(&child, "INT");
    std::thread::sleep(Duration::from_millis(200));
    signal(&child, "INT");
    // One step takes several seconds; the second signal must not wait for it.
    let (code, took) = wait_at_most(&mut child, Duration::from_secs(10));
    assert_eq!(code, Some(130));
    assert!(took < Duration::from_secs(5), "took {took:?}");
    let out = dir.path().join("slow.h5");
    let st = status_of(&out);
    assert!(
        st.starts_with("killed after step 0") && st.contains("second stop signal"),
        "{st}"
    );
    assert_eq!(diagnostics_rows(&out), 1, "the row of step 0 is kept");
    assert!(!dir.path().join("slow.ckpt.h5").exists());
}

#[test]
fn the_grace_period_after_sigterm_ends_a_step_that_does_not_end() {
    let _s = serial();
    let dir = tempfile::tempdir().expect("temporary directory");
    let mut child = start_slow(dir.path(), "slow.h5", &["--grace", "1"]);
    signal(&child, "TERM");
    let (code, took) = wait_at_most(&mut child, Duration::from_secs(10));
    assert_eq!(code, Some(130));
    assert!(took < Duration::from_secs(5), "took {took:?}");
    let st = status_of(&dir.path().join("slow.h5"));
    assert!(st.contains("grace period"), "{st}");
}

#[test]
fn a_full_file_size_limit_stops_the_run_before_the_record_that_does_not_fit() {
    let _s = serial();
    let dir = tempfile::tempdir().expect("temporary directory");
    let scene = r#"
[domain]
size = [32, 32, 32]
[fluid]
body_force = [1e-5, 0.0, 0.0]
[run]
steps = 200
backend = "cpu"
[output]
every = 10
fields_every = 10
"#;
    std::fs::write(dir.path().join("snap.toml"), scene).expect("write");
    // ulimit -f counts 1024-byte blocks in bash; 1500 KiB holds the metadata but no 1 MiB
    // snapshot with the 1 MiB reserve.
    let o = Command::new("bash")
        .current_dir(dir.path())
        .arg("-c")
        .arg(format!(
            "ulimit -f 1500; exec {BIN} run snap.toml --quiet --out snap.h5"
        ))
        .output()
        .expect("bash runs");
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("field snapshot of step 10")
            && err.contains("/fields/step_00000010")
            && err.contains("not enough room"),
        "{err}"
    );
    let out = dir.path().join("snap.h5");
    let st = status_of(&out);
    assert!(
        st.starts_with("failed:") && st.contains("not enough room"),
        "{st}"
    );
    assert_eq!(
        diagnostics_rows(&out),
        2,
        "rows of steps 0 and 10 are complete"
    );
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .expect("list")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp") || n.ends_with(".partial"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn bench_refuses_an_empty_or_a_huge_grid_before_allocating() {
    for (size, want) in [
        ("0", "at least 4"),
        ("100000", "32-bit"),
        ("3", "at least 4"),
    ] {
        let o = Command::new(BIN)
            .args([
                "bench",
                "--backend",
                "cpu-f32",
                "--size",
                size,
                "--seconds",
                "0.01",
            ])
            .output()
            .expect("runs");
        let err = stderr(&o);
        assert!(!o.status.success(), "--size {size}");
        assert!(err.contains(want) && !err.contains("panicked"), "{err}");
    }
    let o = Command::new(BIN)
        .args([
            "bench",
            "--backend",
            "cpu-f32",
            "--size",
            "8",
            "--seconds",
            "1e300",
        ])
        .output()
        .expect("runs");
    assert!(!o.status.success());
}

/// `bench --workgroup` takes powers of two for the GPU: a word, a workgroup for a CPU backend, a
/// size no adapter runs, a list long enough to set the run's length, and a combination with
/// `--scene` are refused with what is allowed, before anything is timed; so are stores that are
/// neither kind, and stores with `--scene`. (A size the adapter
/// refuses is `tests/gpu_workgroup.rs`'s case.)
#[test]
fn bench_refuses_workgroups_it_cannot_run() {
    let many = vec!["64"; 17].join(",");
    for (args, want) in [
        (
            vec!["--backend", "cpu-f32", "--workgroup", "big"],
            "power of two from 32 to the adapter's limit, or `all`",
        ),
        (
            vec!["--backend", "cpu-f32", "--workgroup=-64"],
            "power of two",
        ),
        (
            vec!["--backend", "cpu-f32", "--workgroup", "64"],
            "GPU backends only",
        ),
        (
            vec!["--backend", "cpu-f32", "--workgroup", many.as_str()],
            "at most 16",
        ),
        (
            vec!["--scene", "configs/default.toml", "--workgroup", "64"],
            "cannot be combined with --scene",
        ),
        // The CPU's stores: one of two words, for the fluid box alone.
        (
            vec!["--backend", "cpu-f32", "--stores", "fast"],
            "the stores are `cached` or `streaming`",
        ),
        (
            vec!["--scene", "configs/default.toml", "--stores", "cached"],
            "cannot be combined with --scene",
        ),
    ] {
        let o = Command::new(BIN)
            .args(["bench", "--size", "8", "--seconds", "0.01"])
            .args(&args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .expect("runs");
        let err = stderr(&o);
        assert!(!o.status.success(), "{args:?} was accepted");
        assert!(
            err.contains(want) && !err.contains("panicked"),
            "{args:?}: {err}"
        );
    }
}

#[test]
fn resuming_from_a_damaged_checkpoint_is_refused_before_hdf5_reads_it() {
    let _s = serial();
    let dir = tempfile::tempdir().expect("temporary directory");
    let d = dir.path();
    let scene = SMALL.replace("[output]", "[output]\ncheckpoint_every = 10");
    assert!(run(d, &scene, &["--out", "a.h5"]).status.success());
    let ck = d.join("a.ckpt.h5");
    let mut bytes = std::fs::read(&ck).expect("a checkpoint was written");
    let at = bytes.len() / 2;
    bytes[at] ^= 0x40;
    std::fs::write(&ck, &bytes).expect("write");
    let o = run(d, &scene, &["--resume", "a.ckpt.h5", "--out", "b.h5"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("is damaged"), "{}", stderr(&o));
    assert!(
        !d.join("b.h5").exists(),
        "nothing is written for a refused resume"
    );
}
