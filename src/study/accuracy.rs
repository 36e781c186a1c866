//! `ciliasim study accuracy`: error against cost over a matrix of cases.
//!
//! Problems and their references:
//! - **Poiseuille**: plane channel flow driven by a body force, steady, against the parabola
//!   F/(2 nu) (y - y0)(y1 - y) between the walls where each scheme puts them: half-way bounce-back
//!   on the domain's faces (walls on the cell faces, channel H cells wide) or BFL interpolated
//!   bounce-back on two off-lattice planes a quarter cell from the nearest nodes (H - 1/2 wide).
//!   Error: relative L2 norm of u_x over the fluid cells. tau = 0.8 (nu = 0.1), so that BGK's
//!   viscosity-dependent wall position shows; peak velocity 0.01.
//! - **Sphere drag**: a fixed shell particle of radius R in a periodic cube at solid fraction
//!   c = 0.125, flow driven by a body force, against the Sangani and Acrivos (1982) series for
//!   simple cubic arrays (K = 4.29 at c = 0.125, Zick and Homsy's table 4.292). Error: K / K_ref - 1.
//! - **Cilia drift**: the embedded default scene (a small experiment D, Sp = 3) over a few
//!   periods, varied one choice at a time from its baseline. There is no analytic answer: the
//!   error is the change of the particle's wall-normal drift over the last period against the
//!   most careful variant (f64, doubled solid substeps), averaged over the periods after the
//!   first, so it measures sensitivity to each choice at this resolution, not convergence.
//!
//! Cost: the wall time of the stepping (setup excluded), the steps, and the memory the scene
//! planner estimates for the run (`Plan::memory`, the figure it refuses scenes by).
//!
//! Every case runs to its own end condition with a bounded number of steps; a case that does not
//! settle within its bound is reported with its last error and `settled = false`, never dropped.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::scene::plan::BackendChoice;
use crate::scene::{Plan, SceneSource};
use crate::sim::{Simulation, open_backend};

/// Which problems a study runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Problem {
    Poiseuille,
    SphereDrag,
    CiliaDrift,
}

impl Problem {
    pub fn name(self) -> &'static str {
        match self {
            Problem::Poiseuille => "poiseuille",
            Problem::SphereDrag => "sphere_drag",
            Problem::CiliaDrift => "cilia_drift",
        }
    }

    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "poiseuille" => Ok(Problem::Poiseuille),
            "sphere_drag" | "drag" => Ok(Problem::SphereDrag),
            "cilia_drift" | "cilia" => Ok(Problem::CiliaDrift),
            other => Err(format!(
                "unknown problem `{other}`: expected poiseuille, sphere_drag or cilia_drift"
            )),
        }
    }
}

/// Size of the matrix.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Extent {
    /// The smallest cases of each axis: minutes in a release build, for a first look.
    Quick,
    /// The whole matrix of the README's table.
    Full,
}

/// What to run.
#[derive(Clone, Debug)]
pub struct AccuracyConfig {
    pub problems: Vec<Problem>,
    pub backends: Vec<BackendChoice>,
    pub extent: Extent,
    /// The collision operators, by scene name.
    pub collisions: Vec<String>,
    /// Periods of the cilia drift cases (the first is the start-up transient).
    pub cilia_periods: u32,
}

impl AccuracyConfig {
    pub fn new(extent: Extent) -> Self {
        Self {
            problems: vec![
                Problem::Poiseuille,
                Problem::SphereDrag,
                Problem::CiliaDrift,
            ],
            backends: vec![BackendChoice::Cpu],
            extent,
            collisions: vec!["bgk".into(), "trt".into(), "ladd".into(), "mrt".into()],
            cilia_periods: 3,
        }
    }
}

/// Most periods a cilia drift case may ask for: each is about 1,200 steps of the default scene.
pub const MAX_CILIA_PERIODS: u32 = 50;

/// One case's outcome.
#[derive(Clone, Debug)]
pub struct CaseResult {
    pub problem: Problem,
    /// Cells across the channel, the sphere's radius, or the cilium length in cells.
    pub resolution: f64,
    /// "half-way" or "bfl" for Poiseuille; "links" (interpolated moving-boundary links) otherwise.
    pub wall: String,
    pub collision: String,
    pub precision: String,
    pub backend: String,
    /// Solid substeps per fluid step (0 where there are no bodies).
    pub substeps: usize,
    /// The cilium's surface weighting, "" where there is none.
    pub weighting: String,
    /// The measured quantity: L2 relative error, K / K_ref - 1, or the drift U_y.
    pub value: f64,
    /// The error plotted and tabulated: |value| for the problems with a reference; for the
    /// cilia, |U - U_ref| / |U_ref|.
    pub error: f64,
    pub settled: bool,
    /// Why the run stopped before its end, when it did (the guard or a body moving too fast);
    /// the case's value and error are then NaN.
    pub stopped: Option<String>,
    pub steps: u64,
    pub seconds: f64,
    pub memory_bytes: u64,
}

/// Errors of a study: a case that cannot be built or run, or files that cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error("study case {case}: {message}")]
    Case { case: String, message: String },
    #[error("writing {path}: {message}")]
    Write { path: PathBuf, message: String },
    #[error("{0}")]
    Config(String),
}

fn case_err(case: &str, e: impl std::fmt::Display) -> StudyError {
    StudyError::Case {
        case: case.to_string(),
        message: e.to_string(),
    }
}

fn backend_name(b: BackendChoice) -> &'static str {
    match b {
        BackendChoice::Cpu => "cpu",
        BackendChoice::Gpu => "gpu",
        BackendChoice::Auto => "auto",
    }
}

/// The scene lines of the `[fluid]` table for an operator at tau.
fn fluid_keys(collision: &str, tau: f64, precision: &str) -> String {
    // Quoted by TOML's own rules: a name from the command line cannot add keys.
    let quoted = |s: &str| toml::Value::String(s.into()).to_string();
    format!(
        "tau = {tau}\ncollision = {}\nprecision = {}\n",
        quoted(collision),
        quoted(precision)
    )
}

/// Refuses an operator name the scenes do not know, before any case runs: the scene's own check
/// of `fluid.collision`, on a small box.
pub fn check_collision(name: &str) -> Result<(), StudyError> {
    let text = format!(
        "[domain]\nsize = [4, 4, 4]\nperiodic = [\"x\", \"y\", \"z\"]\n[fluid]\n{}",
        fluid_keys(name, STUDY_TAU, "f64")
    );
    plan_of(&text, "--collision").map(|_| ())
}

fn plan_of(text: &str, case: &str) -> Result<Plan, StudyError> {
    let src = SceneSource::parse(text, case).map_err(|e| case_err(case, e))?;
    Plan::from_scene(&src).map_err(|e| case_err(case, e))
}

fn simulation(plan: Plan, backend: BackendChoice, case: &str) -> Result<Simulation, StudyError> {
    let fluid = open_backend(&plan, backend).map_err(|e| case_err(case, e))?;
    Simulation::new(plan, fluid).map_err(|e| case_err(case, e))
}

/// Precisions a backend stores its populations in (the GPU collides in f32 either way).
fn precisions(backend: BackendChoice) -> &'static [&'static str] {
    match backend {
        BackendChoice::Gpu => &["f32", "f16"],
        _ => &["f64", "f32"],
    }
}

/// Runs the study and returns every case; after each case `progress` sees all the cases so far
/// (the newest last), to report it and to keep the tables written as the study goes, so that an
/// interrupted study keeps what it measured. An error from `progress` stops the study.
pub fn run(
    cfg: &AccuracyConfig,
    mut progress: impl FnMut(&[CaseResult]) -> Result<(), StudyError>,
) -> Result<Vec<CaseResult>, StudyError> {
    if cfg.cilia_periods < 2 || cfg.cilia_periods > MAX_CILIA_PERIODS {
        return Err(StudyError::Config(format!(
            "--cilia-periods {} must lie in 2..={MAX_CILIA_PERIODS} (one start-up period and at \
             least one measured)",
            cfg.cilia_periods
        )));
    }
    let mut out = Vec::new();
    let mut push = |r: CaseResult, out: &mut Vec<CaseResult>| {
        out.push(r);
        progress(out)
    };
    let quick = cfg.extent == Extent::Quick;
    for &problem in &cfg.problems {
        match problem {
            Problem::Poiseuille => {
                let widths: &[usize] = if quick { &[8, 16] } else { &[8, 16, 32] };
                for &backend in &cfg.backends {
                    for &precision in precisions(backend) {
                        for collision in &cfg.collisions {
                            for wall in ["half-way", "bfl"] {
                                for &h in widths {
                                    let r = poiseuille(h, wall, collision, precision, backend)?;
                                    push(r, &mut out)?;
                                }
                            }
                        }
                    }
                }
            }
            Problem::SphereDrag => {
                let radii: &[f64] = if quick {
                    &[4.0, 6.0]
                } else {
                    &[4.0, 6.0, 8.0, 12.0]
                };
                for &backend in &cfg.backends {
                    for &precision in precisions(backend) {
                        for collision in &cfg.collisions {
                            for &r in radii {
                                let res = sphere_drag(r, collision, precision, backend)?;
                                push(res, &mut out)?;
                            }
                        }
                    }
                }
            }
            Problem::CiliaDrift => {
                for &backend in &cfg.backends {
                    cilia_drift(
                        backend,
                        &cfg.collisions,
                        cfg.cilia_periods,
                        quick,
                        &mut |r| push(r, &mut out),
                    )?;
                }
            }
        }
    }
    Ok(out)
}

/// Peak velocity of the Poiseuille cases.
const POISEUILLE_PEAK: f64 = 0.01;
/// tau of the Poiseuille and sphere cases (nu = 0.1).
const STUDY_TAU: f64 = 0.8;

/// One Poiseuille case: `h` fluid rows across the channel.
pub fn poiseuille(
    h: usize,
    wall: &str,
    collision: &str,
    precision: &str,
    backend: BackendChoice,
) -> Result<CaseResult, StudyError> {
    let case = format!(
        "poiseuille {wall} H={h} {collision} {precision} {}",
        backend_name(backend)
    );
    let nu = (STUDY_TAU - 0.5) / 3.0;
    // Fluid rows and the wall positions where each scheme puts them (cell j spans [j, j + 1]).
    let q = 0.25;
    let (ny, y0, y1, walls) = match wall {
        "half-way" => (
            h,
            0.0,
            h as f64,
            "[[wall]]\nface = \"y-\"\nvelocity = [0.0, 0.0, 0.0]\n[[wall]]\nface = \"y+\"\nvelocity = [0.0, 0.0, 0.0]\n".to_string(),
        ),
        "bfl" => {
            // Rows 1..=h are fluid; the planes sit q from rows 1 and h, at the f32 q the links hold.
            let qs = q as f32 as f64;
            let (y0, y1) = (1.5 - qs, h as f64 + 0.5 + qs);
            (
                h + 2,
                y0,
                y1,
                format!(
                    "[[obstacle]]\nkind = \"plane\"\npoint = [0.0, {y0}, 0.0]\nnormal = [0.0, 1.0, 0.0]\n\
                     [[obstacle]]\nkind = \"plane\"\npoint = [0.0, {y1}, 0.0]\nnormal = [0.0, -1.0, 0.0]\n"
                ),
            )
        }
        other => return Err(case_err(&case, format!("unknown wall scheme {other}"))),
    };
    let width = y1 - y0;
    let force = 8.0 * nu * POISEUILLE_PEAK / (width * width);
    let text = format!(
        "[domain]\nsize = [4, {ny}, 4]\nperiodic = [\"x\", \"z\"]\n[fluid]\n{}body_force = [{force:e}, 0.0, 0.0]\n{walls}\
         [run]\nsteps = 100000000\nbackend = \"{}\"\n[output]\nevery = 0\n",
        fluid_keys(collision, STUDY_TAU, precision),
        backend_name(backend)
    );
    let plan = plan_of(&text, &case)?;
    let memory = plan.memory.total();
    let layout = plan.layout.clone();
    let mut sim = simulation(plan, backend, &case)?;
    let profile = |sim: &mut Simulation| -> Result<(Vec<f64>, Vec<f64>), StudyError> {
        let fields = sim.fields().map_err(|e| case_err(&case, e))?;
        let (mut num, mut exact) = (Vec::new(), Vec::new());
        for (cell, u) in fields.velocity.iter().enumerate() {
            let p = layout.position(cell);
            let [ix, _, iz] = layout.grid.coords(cell);
            if ix != 0 || iz != 0 || p[1] <= y0 || p[1] >= y1 {
                continue;
            }
            num.push(u[0]);
            exact.push(force / (2.0 * nu) * (p[1] - y0) * (y1 - p[1]));
        }
        Ok((num, exact))
    };
    // The slowest mode decays like exp(-pi^2 nu t / W^2): a check every W^2 / 4 steps sees it
    // shrink by a fifth of an e-fold or more; 1e-7 of the peak leaves the error untouched at the
    // 1e-4 level; 400 W^2 steps bound a case that never settles.
    let every = ((width * width / 4.0).ceil() as u64).max(50);
    let max_steps = (400.0 * width * width) as u64;
    let start = Instant::now();
    let (mut last, _) = profile(&mut sim)?;
    let mut settled = false;
    let mut stopped = None;
    'run: while sim.step_count() < max_steps {
        for _ in 0..every {
            if let Err(e) = sim.step() {
                stopped = Some(e.to_string());
                break 'run;
            }
        }
        let (now, _) = profile(&mut sim)?;
        let scale = now.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let change = now
            .iter()
            .zip(&last)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        last = now;
        if change <= 1e-7 * scale {
            settled = true;
            break;
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let error = if stopped.is_some() {
        f64::NAN
    } else {
        let (num, exact) = profile(&mut sim)?;
        l2_relative(&num, &exact)
    };
    Ok(CaseResult {
        problem: Problem::Poiseuille,
        resolution: width,
        wall: wall.into(),
        collision: collision.into(),
        precision: precision.into(),
        backend: backend_name(backend).into(),
        substeps: 0,
        weighting: String::new(),
        value: error,
        error,
        settled,
        stopped,
        steps: sim.step_count(),
        seconds,
        memory_bytes: memory,
    })
}

/// Relative L2 norm of `num - exact`.
pub fn l2_relative(num: &[f64], exact: &[f64]) -> f64 {
    let e: f64 = num.iter().zip(exact).map(|(a, b)| (a - b) * (a - b)).sum();
    let n: f64 = exact.iter().map(|b| b * b).sum();
    (e / n).sqrt()
}

/// K(c) of a simple cubic array of spheres, Sangani and Acrivos (1982): the reference of the
/// drag tests and of the study, checked against Zick and Homsy's table in tests/study_accuracy.rs.
pub fn sangani_acrivos_k(c: f64) -> f64 {
    let s = c.cbrt();
    1.0 / (1.0 - 1.7601 * s + c - 1.5593 * c * c + 3.9799 * s.powi(8) - 3.0734 * s.powi(10))
}

/// One sphere drag case: a fixed shell of radius `r` in the cube at c = 0.125.
pub fn sphere_drag(
    r: f64,
    collision: &str,
    precision: &str,
    backend: BackendChoice,
) -> Result<CaseResult, StudyError> {
    use std::f64::consts::PI;
    let case = format!(
        "sphere_drag R={r} {collision} {precision} {}",
        backend_name(backend)
    );
    let l = (r * (4.0 * PI / (3.0 * 0.125)).cbrt()).round() as usize;
    let nu = (STUDY_TAU - 0.5) / 3.0;
    let force = 1e-6;
    // Off the lattice's symmetry points, so that the shell cuts cells generically.
    let c0 = [
        l as f64 / 2.0 + 0.3,
        l as f64 / 2.0 - 0.2,
        l as f64 / 2.0 + 0.1,
    ];
    let text = format!(
        "[domain]\nsize = [{l}, {l}, {l}]\nperiodic = [\"x\", \"y\", \"z\"]\n[fluid]\n{}body_force = [{force:e}, 0.0, 0.0]\n\
         [[particle]]\ncenter = [{}, {}, {}]\nradius = {r}\nsubdivisions = 3\nmotion = \"fixed\"\n\
         [run]\nsteps = 100000000\nbackend = \"{}\"\n[output]\nevery = 0\n",
        fluid_keys(collision, STUDY_TAU, precision),
        c0[0],
        c0[1],
        c0[2],
        backend_name(backend)
    );
    let plan = plan_of(&text, &case)?;
    let memory = plan.memory.total();
    let layout = plan.layout.clone();
    let mut sim = simulation(plan, backend, &case)?;
    let substeps = sim.solids().map_or(0, |s| s.substeps().substeps);
    let thickness = sim
        .solids()
        .and_then(|s| s.particles().first())
        .map(|p| p.thickness);
    let Some(thickness) = thickness else {
        return Err(case_err(&case, "the scene built no particle"));
    };
    let drag = |sim: &Simulation| {
        sim.solids()
            .and_then(|s| s.particle_states().first().map(|p| p.hydrodynamic_force.x))
            .unwrap_or(f64::NAN)
    };
    // As in tests/coupling_drag.rs: the drag settles to 2e-5 within 40 L^2 steps.
    let every = ((l * l / 20).max(50)) as u64;
    let max_steps = 40 * (l * l) as u64;
    let start = Instant::now();
    let mut last = 0.0;
    let mut settled = false;
    let mut stopped = None;
    'run: while sim.step_count() < max_steps {
        for _ in 0..every {
            if let Err(e) = sim.step() {
                stopped = Some(e.to_string());
                break 'run;
            }
        }
        let f = drag(&sim);
        if (f - last).abs() < 2e-5 * f.abs() {
            settled = true;
            break;
        }
        last = f;
    }
    let seconds = start.elapsed().as_secs_f64();
    let f = drag(&sim);
    let fields = sim.fields().map_err(|e| case_err(&case, e))?;
    let centre = glam::DVec3::from(c0);
    let flux: f64 = fields
        .velocity
        .iter()
        .enumerate()
        .filter(|(cell, _)| {
            (glam::DVec3::from(layout.position(*cell)) - centre).length() > r - 0.5 * thickness
        })
        .map(|(_, u)| u[0])
        .sum();
    let cells = (l * l * l) as f64;
    let u = flux / cells;
    let c = 4.0 / 3.0 * PI * r.powi(3) / cells;
    // The fluid's force on the outer surface balances f over the fluid outside: (1 - c) of the
    // array drag 6 pi mu R K U (tests/coupling_drag.rs).
    let k = f / ((1.0 - c) * 6.0 * PI * nu * r * u);
    let value = if stopped.is_some() {
        f64::NAN
    } else {
        k / sangani_acrivos_k(c) - 1.0
    };
    Ok(CaseResult {
        problem: Problem::SphereDrag,
        resolution: r,
        wall: "links".into(),
        collision: collision.into(),
        precision: precision.into(),
        backend: backend_name(backend).into(),
        substeps,
        weighting: String::new(),
        value,
        error: value.abs(),
        settled,
        stopped,
        steps: sim.step_count(),
        seconds,
        memory_bytes: memory,
    })
}

/// Sets `path` in a TOML document, making the tables on the way.
fn set(root: &mut toml::Value, path: &[&str], value: toml::Value) {
    let mut node = root;
    for p in &path[..path.len() - 1] {
        let table = node.as_table_mut().expect("scene tables are tables");
        node = table
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(Default::default()));
    }
    node.as_table_mut()
        .expect("scene tables are tables")
        .insert(path[path.len() - 1].to_string(), value);
}

/// One variant of the cilia drift: what differs from the baseline.
struct Variant {
    collision: String,
    precision: &'static str,
    /// Multiplier of the automatic substeps.
    substep_factor: usize,
    weighting: &'static str,
}

/// The cilia drift cases on one backend: the default scene's baseline (Ladd, f32, automatic
/// substeps, uniform weighting) and one change at a time, against the reference variant.
fn cilia_drift(
    backend: BackendChoice,
    collisions: &[String],
    periods: u32,
    quick: bool,
    push: &mut dyn FnMut(CaseResult) -> Result<(), StudyError>,
) -> Result<(), StudyError> {
    let gpu = backend == BackendChoice::Gpu;
    let base = |collision: &str, precision, substep_factor, weighting| Variant {
        collision: collision.into(),
        precision,
        substep_factor,
        weighting,
    };
    // The reference first: the others are compared with it.
    let mut variants = vec![
        base("ladd", if gpu { "f32" } else { "f64" }, 2, "uniform"),
        base("ladd", "f32", 1, "uniform"),
    ];
    if gpu {
        variants.push(base("ladd", "f16", 1, "uniform"));
    } else {
        variants.push(base("ladd", "f64", 1, "uniform"));
    }
    variants.push(base("ladd", "f32", 2, "uniform"));
    variants.push(base("ladd", "f32", 1, "cell_shared"));
    if !quick {
        for c in collisions.iter().filter(|c| c.as_str() != "ladd") {
            variants.push(base(c, "f32", 1, "uniform"));
        }
    }
    let mut reference: Option<f64> = None;
    for v in variants {
        let case = format!(
            "cilia_drift {} {} substeps x{} {} {}",
            v.collision,
            v.precision,
            v.substep_factor,
            v.weighting,
            backend_name(backend)
        );
        let mut doc: toml::Value =
            toml::from_str(crate::scene::DEFAULT_SCENE).map_err(|e| case_err(&case, e))?;
        set(
            &mut doc,
            &["fluid", "collision"],
            v.collision.clone().into(),
        );
        set(&mut doc, &["fluid", "precision"], v.precision.into());
        set(
            &mut doc,
            &["cilia", "surface_weighting"],
            v.weighting.into(),
        );
        set(
            &mut doc,
            &["run", "periods"],
            toml::Value::Float(periods as f64),
        );
        set(&mut doc, &["run", "backend"], backend_name(backend).into());
        set(&mut doc, &["output", "every"], toml::Value::Integer(0));
        set(
            &mut doc,
            &["output", "fields_every"],
            toml::Value::Integer(0),
        );
        set(
            &mut doc,
            &["output", "bodies_every"],
            toml::Value::Integer(0),
        );
        if let Some(t) = doc.as_table_mut() {
            t.remove("measurements");
        }
        if v.substep_factor > 1 {
            // The automatic count comes from the stiffest spring; build once to read it.
            let text = toml::to_string(&doc).map_err(|e| case_err(&case, e))?;
            let sim = simulation(plan_of(&text, &case)?, BackendChoice::Cpu, &case)?;
            let auto = sim.solids().map_or(1, |s| s.substeps().substeps);
            let n = auto
                .checked_mul(v.substep_factor)
                .and_then(|n| i64::try_from(n).ok())
                .ok_or_else(|| case_err(&case, "substep count overflows"))?;
            set(&mut doc, &["solid", "substeps"], toml::Value::Integer(n));
        }
        let text = toml::to_string(&doc).map_err(|e| case_err(&case, e))?;
        let plan = plan_of(&text, &case)?;
        let memory = plan.memory.total();
        let period = plan
            .bodies
            .as_ref()
            .and_then(|b| b.period())
            .ok_or_else(|| case_err(&case, "the default scene has no beat period"))?;
        let length = plan
            .bodies
            .as_ref()
            .and_then(|b| b.cilia.as_ref())
            .map_or(0.0, |c| c.0.length);
        let mut sim = simulation(plan, backend, &case)?;
        let substeps = sim.solids().map_or(0, |s| s.substeps().substeps);
        let height = |sim: &Simulation| {
            sim.solids()
                .and_then(|s| s.particle_states().first().map(|p| p.center.y))
                .unwrap_or(f64::NAN)
        };
        let start = Instant::now();
        // The drift averaged over every period after the first (the start-up transient): the
        // height at the end of the first period and at the end of the run.
        let last_start = period.round() as u64;
        let end = (periods as f64 * period).round() as u64;
        let mut y_start = f64::NAN;
        let mut stopped = None;
        while sim.step_count() < end {
            if sim.step_count() == last_start {
                y_start = height(&sim);
            }
            if let Err(e) = sim.step() {
                stopped = Some(e.to_string());
                break;
            }
        }
        let seconds = start.elapsed().as_secs_f64();
        let drift = if stopped.is_some() {
            f64::NAN
        } else {
            (height(&sim) - y_start) / (end - last_start) as f64
        };
        let reference_drift = match reference {
            Some(r) => r,
            None if drift.is_finite() => *reference.insert(drift),
            None => {
                return Err(case_err(
                    &case,
                    format!(
                        "the reference variant stopped: {}",
                        stopped.unwrap_or_default()
                    ),
                ));
            }
        };
        let error = ((drift - reference_drift) / reference_drift).abs();
        push(CaseResult {
            problem: Problem::CiliaDrift,
            resolution: length,
            wall: "links".into(),
            collision: v.collision.clone(),
            precision: v.precision.into(),
            backend: backend_name(backend).into(),
            substeps,
            weighting: v.weighting.into(),
            value: drift,
            error,
            settled: drift.is_finite(),
            stopped,
            steps: sim.step_count(),
            seconds,
            memory_bytes: memory,
        })?;
    }
    Ok(())
}

/// The CSV of every case, one row each.
pub fn csv(results: &[CaseResult]) -> String {
    let mut s = String::from(
        "problem,resolution,wall,collision,precision,backend,substeps,weighting,value,error,settled,stopped,steps,seconds,memory_mib\n",
    );
    for r in results {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{:e},{:e},{},\"{}\",{},{:.3},{:.2}",
            r.problem.name(),
            r.resolution,
            r.wall,
            r.collision,
            r.precision,
            r.backend,
            r.substeps,
            r.weighting,
            r.value,
            r.error,
            r.settled,
            // One CSV field: quoted, with its own quotes and line breaks made plain.
            r.stopped
                .as_deref()
                .unwrap_or("")
                .replace('"', "'")
                .replace(['\n', '\r'], " "),
            r.steps,
            r.seconds,
            r.memory_bytes as f64 / (1 << 20) as f64
        );
    }
    s
}

/// The markdown table, one section per problem.
pub fn markdown(results: &[CaseResult]) -> String {
    let mut s = String::from("# Accuracy against cost\n\n");
    for problem in [
        Problem::Poiseuille,
        Problem::SphereDrag,
        Problem::CiliaDrift,
    ] {
        let rows: Vec<&CaseResult> = results.iter().filter(|r| r.problem == problem).collect();
        if rows.is_empty() {
            continue;
        }
        let (res, val) = match problem {
            Problem::Poiseuille => ("width (cells)", "L2 error"),
            Problem::SphereDrag => ("R (cells)", "K/K_ref - 1"),
            Problem::CiliaDrift => ("cilium length", "drift U_y (periods 2 on)"),
        };
        let _ = writeln!(
            s,
            "## {}\n\n| {res} | wall | collision | precision | backend | substeps | weighting | {val} | error | settled | steps | seconds | memory MiB |\n|---:|---|---|---|---|---:|---|---:|---:|---|---:|---:|---:|",
            problem.name()
        );
        for r in rows {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {:.3e} | {:.2e} | {} | {} | {:.2} | {:.1} |",
                r.resolution,
                r.wall,
                r.collision,
                r.precision,
                r.backend,
                r.substeps,
                r.weighting,
                r.value,
                r.error,
                match (&r.stopped, r.settled) {
                    (Some(why), _) => format!(
                        "stopped: {}",
                        why.replace('|', "/").replace(['\n', '\r'], " ")
                    ),
                    (None, true) => "yes".into(),
                    (None, false) => "no".into(),
                },
                r.steps,
                r.seconds,
                r.memory_bytes as f64 / (1 << 20) as f64
            );
        }
        s.push('\n');
    }
    s
}

/// Writes accuracy.csv and accuracy.md into `dir` (and, with HDF5 support compiled in, the
/// figures); returns the paths written.
pub fn write(dir: &Path, results: &[CaseResult]) -> Result<Vec<PathBuf>, StudyError> {
    #[cfg_attr(
        not(feature = "hdf5"),
        expect(unused_mut, reason = "the figures need HDF5")
    )]
    let mut written = write_tables(dir, results)?;
    #[cfg(feature = "hdf5")]
    written.extend(figures(dir, results)?);
    Ok(written)
}

/// Writes accuracy.csv and accuracy.md into `dir`, each replaced whole.
pub fn write_tables(dir: &Path, results: &[CaseResult]) -> Result<Vec<PathBuf>, StudyError> {
    std::fs::create_dir_all(dir).map_err(|e| StudyError::Write {
        path: dir.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut written = Vec::new();
    for (name, text) in [
        ("accuracy.csv", csv(results)),
        ("accuracy.md", markdown(results)),
    ] {
        let path = dir.join(name);
        write_through_rename(&path, &text).map_err(|e| StudyError::Write {
            path: path.clone(),
            message: e.to_string(),
        })?;
        written.push(path);
    }
    Ok(written)
}

/// Writes `text` to `path` through `path.tmp` and a rename, so that an interrupted study leaves
/// the previous table whole; the temporary is removed when the write fails.
fn write_through_rename(path: &Path, text: &str) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let result = std::fs::write(&tmp, text).and_then(|()| std::fs::rename(&tmp, path));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Error against wall time and against memory, log10 both ways, one pair of figures per problem
/// (`accuracy_<problem>_time.png`, `accuracy_<problem>_memory.png`), one series per wall,
/// operator, precision, backend and weighting along the resolution (or the substeps).
#[cfg(feature = "hdf5")]
fn figures(dir: &Path, results: &[CaseResult]) -> Result<Vec<PathBuf>, StudyError> {
    use std::collections::BTreeMap;
    let mut written = Vec::new();
    for problem in [
        Problem::Poiseuille,
        Problem::SphereDrag,
        Problem::CiliaDrift,
    ] {
        let rows: Vec<&CaseResult> = results.iter().filter(|r| r.problem == problem).collect();
        if rows.is_empty() {
            continue;
        }
        for (what, x_label, x_of) in [
            (
                "time",
                "log10 wall time of the stepping [s]",
                (|r: &CaseResult| r.seconds) as fn(&CaseResult) -> f64,
            ),
            (
                "memory",
                "log10 estimated memory [MiB]",
                |r: &CaseResult| r.memory_bytes as f64 / (1 << 20) as f64,
            ),
        ] {
            let mut series: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
            for r in &rows {
                let mut label = format!("{} {} {} {}", r.wall, r.collision, r.precision, r.backend);
                if !r.weighting.is_empty() {
                    label = format!("{label} {}", r.weighting);
                }
                if r.error > 0.0 && x_of(r) > 0.0 {
                    series
                        .entry(label)
                        .or_default()
                        .push((x_of(r).log10(), r.error.log10()));
                }
            }
            let path = dir.join(format!("accuracy_{}_{what}.png", problem.name()));
            let title = match problem {
                Problem::Poiseuille => "Poiseuille: L2 error against cost, along the width",
                Problem::SphereDrag => "Sphere array drag: |K/K_ref - 1| against cost, along R",
                Problem::CiliaDrift => {
                    "Cilia drift: change from the reference variant against cost"
                }
            };
            crate::plot::line_chart_png(
                &path,
                title,
                x_label,
                "log10 error",
                series.into_iter().collect(),
            )
            .map_err(|e| StudyError::Write {
                path: path.clone(),
                message: e.to_string(),
            })?;
            written.push(path);
        }
    }
    Ok(written)
}
