//! From a parsed scene to the derived run parameters: every value checked once, here, with an error
//! that names the file, the key, the value and what is allowed. `ciliasim check` and `run` both
//! go through [`Plan::from_scene`], so they refuse exactly the same scenes: what the fluid
//! backend or the solid builders would refuse is refused here first.
//!
//! The sections are checked in `fluid.rs`, `geometry.rs` and `bodies.rs`, against the bounds of
//! `limits.rs`. Nothing here allocates a lattice: the memory a run needs (fluid, links, bodies)
//! is estimated from the counts, computed with checked arithmetic, and refused before anything
//! large is built.

pub use super::limits::available_memory;
use super::limits::{Bound, Check, MAX_LATTICE_CELLS, MAX_STEPS, MemoryEstimate, norm};
use super::{SceneError, SceneSource};
use crate::fluid::Collision;
use crate::fluid::geometry::Shape;
use crate::fluid::gpu::Streaming;
use crate::fluid::links::Layout;
use crate::lattice::CS2;
use std::path::{Path, PathBuf};

/// Floating-point precision of the fluid populations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    F32,
    F64,
    /// Populations stored in 16 bits on the GPU (collided in f32).
    F16,
}

impl Precision {
    pub fn bytes(&self) -> usize {
        match self {
            Precision::F32 => 4,
            Precision::F64 => 8,
            Precision::F16 => 2,
        }
    }
    pub fn name(&self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::F64 => "f64",
            Precision::F16 => "f16",
        }
    }
}

/// Which fluid backend the scene asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendChoice {
    Cpu,
    Gpu,
    Auto,
}

impl std::str::FromStr for BackendChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "cpu" => Ok(BackendChoice::Cpu),
            "gpu" => Ok(BackendChoice::Gpu),
            "auto" => Ok(BackendChoice::Auto),
            other => Err(format!(
                "unknown backend \"{other}\"; allowed: \"cpu\", \"gpu\", \"auto\""
            )),
        }
    }
}

/// The derived parameters of one run.
#[derive(Clone, Debug)]
pub struct Plan {
    pub name: String,
    pub layout: Layout,
    pub shapes: Vec<Shape>,
    pub collision: Collision,
    /// `None` when the scene leaves it to the backend (f64 on the CPU, f32 on the GPU).
    pub precision: Option<Precision>,
    /// Two population lattices, or one streamed in place.
    pub streaming: Streaming,
    pub rho0: f64,
    pub body_force: [f64; 3],
    pub body_force_omega: f64,
    pub initial_velocity: [f64; 3],
    /// Threads per workgroup of the GPU's stream-collide kernel; `None`: the adapter's default.
    pub workgroup: Option<u32>,
    /// Thermal fluctuations of the fluid, when the scene asks for them (`fluid.kt`).
    pub fluctuations: Option<crate::fluid::fluctuations::Fluctuations>,
    pub steps: u64,
    pub backend: BackendChoice,
    pub max_speed: f64,
    pub check_every: u64,
    pub output_file: PathBuf,
    pub diagnostics_every: u64,
    pub fields_every: u64,
    /// Steps between checkpoints; 0 for none.
    pub checkpoint_every: u64,
    /// Steps between body surface meshes; 0 for none (always 0 without bodies).
    pub meshes_every: u64,
    /// What the lattice units stand for in SI (`[units]`).
    pub scale: super::units::PhysicalScale,
    /// Cilia, particles, actuation and contact, when the scene has bodies.
    pub bodies: Option<super::bodies::BodiesPlan>,
    /// What the run measures per period of the beat, when the scene asks.
    pub measurements: Option<super::measure::MeasurementPlan>,
    /// The memory the run was estimated to need when it was checked.
    pub memory: MemoryEstimate,
    /// Things the user should know that do not stop the run.
    pub warnings: Vec<String>,
}

/// Speeds above this make the LB results inaccurate (compressibility error ~ Ma^2).
pub const SPEED_WARNING: f64 = 0.1;

/// The box size in cells, and the lattice cell count with the solid layers of the walled axes,
/// both bounded by [`MAX_LATTICE_CELLS`] without overflow.
fn plan_size(
    check: &Check,
    size: [i64; 3],
    periodic: [bool; 3],
) -> Result<([usize; 3], u64), SceneError> {
    let allowed = format!(
        "a positive number of cells along each axis, at most {MAX_LATTICE_CELLS} lattice cells in all \
         with the two wall layers of every walled axis (cell indices are 32-bit in the link records \
         and on the GPU)"
    );
    let mut cells: u64 = 1;
    for a in 0..3 {
        let n = u64::try_from(size[a]).ok().filter(|n| *n >= 1);
        let lattice = n
            .and_then(|n| n.checked_add(if periodic[a] { 0 } else { 2 }))
            .and_then(|n| cells.checked_mul(n))
            .filter(|c| *c <= MAX_LATTICE_CELLS);
        match lattice {
            Some(c) => cells = c,
            None => {
                return Err(check.invalid(
                    "domain.size",
                    format!("{size:?}"),
                    format!("{allowed}; axis {} is {}", ["x", "y", "z"][a], size[a]),
                ));
            }
        }
    }
    Ok((size.map(|n| n as usize), cells))
}

/// The host memory of the fluid lattice of `cells` cells on `backend`: the populations and
/// fields on the CPU (at the scene's precision, f64 unless it says f32), only the fields and one
/// direction of populations in transit on the host of a GPU run. `auto` is planned as the CPU,
/// the larger.
fn host_lattice(
    cells: u64,
    backend: BackendChoice,
    precision: Option<Precision>,
    streaming: Streaming,
    reads_fields: bool,
) -> MemoryEstimate {
    match backend {
        BackendChoice::Gpu => MemoryEstimate::gpu_host(cells, reads_fields),
        // 16-bit storage runs on the GPU whatever `auto` finds.
        BackendChoice::Auto if precision == Some(Precision::F16) => {
            MemoryEstimate::gpu_host(cells, reads_fields)
        }
        BackendChoice::Cpu | BackendChoice::Auto => MemoryEstimate::fluid_in(
            cells,
            precision.unwrap_or(Precision::F64).bytes() as u64,
            streaming.copies(),
            reads_fields,
        ),
    }
}

/// Whether a scene as written asks for anything that reads the fields back (snapshots, sampling
/// planes, tracers), before its values are checked: what the first memory checks plan for.
fn scene_reads_fields(scene: &super::Scene) -> bool {
    scene.output.fields_every != 0
        || scene
            .measurements
            .as_ref()
            .is_some_and(|m| !m.planes.is_empty() || !m.tracers.is_empty())
}

impl Plan {
    /// Whether the scene asks for what only the GPU backend does (16-bit storage), so that
    /// `auto` means the GPU.
    pub fn gpu_only(&self) -> bool {
        self.precision == Some(Precision::F16)
    }

    /// This plan's memory estimate on `backend`, which a command line may choose over the
    /// scene's: the links and bodies are the same on every backend, the fluid's share is not.
    pub fn memory_on(&self, backend: BackendChoice) -> MemoryEstimate {
        let lattice = host_lattice(
            self.layout.grid.cells() as u64,
            backend,
            self.precision,
            self.streaming,
            self.reads_fields(),
        );
        MemoryEstimate {
            fluid: lattice.fluid,
            checkpoint: lattice.checkpoint,
            ..self.memory
        }
    }

    /// Whether the run may read the fields back: for snapshots, or for the planes and tracers of
    /// its measurements (counted whether or not the bodies beat, as the scene check counts them
    /// before it knows). The guard, the diagnostics and the last step's check need no fields on
    /// the host.
    pub fn reads_fields(&self) -> bool {
        self.fields_every > 0
            || self
                .measurements
                .as_ref()
                .is_some_and(|m| !m.planes.is_empty() || !m.tracers.is_empty())
    }

    /// Refuses this plan on `backend` if its estimate there exceeds what this process may still
    /// allocate (the plan was checked on the scene's own backend).
    pub fn check_memory_on(&self, backend: BackendChoice, origin: &str) -> Result<(), SceneError> {
        check_memory(
            &Check { file: origin },
            "domain.size",
            &self.memory_on(backend),
            "reduce domain.size or choose the GPU backend",
        )
    }
}

/// Refuses a run whose estimated memory exceeds what this process may still allocate.
pub(super) fn check_memory(
    check: &Check,
    key: &str,
    memory: &MemoryEstimate,
    advice: &str,
) -> Result<(), SceneError> {
    let needed = memory.total();
    let Some(avail) = available_memory() else {
        return Ok(());
    };
    if needed <= avail {
        return Ok(());
    }
    let mib = |b: u64| b >> 20;
    let mut parts = vec![format!("fluid {} MiB", mib(memory.fluid))];
    for (name, b) in [
        ("checkpoint buffers", memory.checkpoint),
        ("wall links", memory.links),
        ("bodies", memory.bodies),
    ] {
        if b > 0 {
            parts.push(format!("{name} {} MiB", mib(b)));
        }
    }
    Err(SceneError::TooLarge {
        file: check.file.to_string(),
        key: key.into(),
        needed_mib: mib(needed),
        available_mib: mib(avail),
        parts: parts.join(", "),
        advice: advice.into(),
    })
}

/// The scene's name: a plain file name, since it names the default results file.
fn plan_name(check: &Check, src: &SceneSource) -> Result<String, SceneError> {
    let name = src.name();
    let plain = !name.is_empty()
        && name.len() <= 200
        && name != "."
        && name != ".."
        && !name
            .chars()
            .any(|c| c == '/' || c == '\\' || c.is_control());
    if plain {
        Ok(name)
    } else {
        Err(check.invalid(
            "name",
            format!("{name:?}"),
            "a plain name of at most 200 bytes, without `/`, `\\` or control characters: it names \
             the default results file <name>.h5",
        ))
    }
}

/// Why `path` cannot be a results file, if it cannot: it must end in a file name other than
/// `.xmf` (the sidecar's), and neither it, its sidecar nor its checkpoint may be the scene file
/// `scene`. `ciliasim run --out` checks the same.
pub fn output_path_problem(path: &Path, scene: Option<&Path>) -> Option<String> {
    let text = path.to_string_lossy();
    let named = path.file_name().is_some() && !text.ends_with('/');
    if text.is_empty() || text.contains('\0') || !named {
        return Some("a file path that ends in a file name (for example \"run.h5\")".into());
    }
    if path.extension().is_some_and(|e| e == "xmf") {
        return Some("an extension other than .xmf (use .h5): the XDMF sidecar takes .xmf".into());
    }
    let scene = scene?;
    let ours = [
        path.to_path_buf(),
        path.with_extension("xmf"),
        path.with_extension("ckpt.h5"),
    ];
    ours.iter()
        .any(|p| crate::output::same_file(p, scene))
        .then(|| {
            format!(
                "a results file whose own name, .xmf sidecar and .ckpt.h5 checkpoint all differ from the \
                 scene file {}: a run must never write over its input",
                scene.display()
            )
        })
}

impl Plan {
    /// Checks a scene and derives the run parameters.
    pub fn from_scene(src: &SceneSource) -> Result<Plan, SceneError> {
        let s = &src.scene;
        let check = Check { file: &src.origin };
        let mut warnings = Vec::new();

        // Domain.
        let periodic = super::geometry::plan_periodic(&check, &s.domain.periodic)?;
        let (size, cells) = plan_size(&check, s.domain.size, periodic)?;

        // The speed limit first: it bounds the driving of the fluid and of the bodies.
        let r = &s.run;
        let max_c = CS2.sqrt();
        let max_speed = check.number(
            "run.max_speed",
            r.max_speed,
            Bound::Open(0.0),
            Bound::Closed(max_c),
            "a speed in (0, 0.577], below the lattice speed of sound",
        )?;

        let f = super::fluid::plan_fluid(&check, &s.fluid, max_speed)?;
        warnings.extend(f.warnings);
        let collision: Collision = f.collision;
        let wall_velocity = super::geometry::plan_walls(&check, &s.walls, periodic)?;

        // Speeds the scene imposes or will reach.
        let imposed = wall_velocity
            .iter()
            .flatten()
            .map(|v| norm(*v))
            .chain([norm(f.initial_velocity)])
            .fold(0.0, f64::max);
        if imposed >= max_speed {
            let walls = wall_velocity
                .iter()
                .flatten()
                .map(|v| norm(*v))
                .fold(0.0, f64::max);
            let key = if norm(f.initial_velocity) >= walls {
                "fluid.initial_velocity".to_string()
            } else {
                let n = s
                    .walls
                    .iter()
                    .position(|w| norm(w.velocity) >= walls)
                    .unwrap_or(0);
                format!("wall[{n}].velocity")
            };
            return Err(check.invalid(
                key,
                format!("{imposed:.4} (speed)"),
                format!(
                    "speeds below run.max_speed = {max_speed} (and below about {SPEED_WARNING} for accuracy)"
                ),
            ));
        }
        let nu = collision.viscosity();
        let gap = (0..3)
            .filter(|a| !periodic[*a])
            .map(|a| size[a])
            .min()
            .unwrap_or(*size.iter().min().expect("3 axes"));
        let forced = norm(f.body_force) / f.rho0 * (gap as f64 * gap as f64) / (8.0 * nu);
        let estimate = imposed.max(forced);
        if estimate > SPEED_WARNING {
            warnings.push(format!(
                "the expected peak speed is about {estimate:.3} (body force F H^2 / (8 nu) over the gap H = {gap}, or the \
                 imposed speeds); above {SPEED_WARNING} compressibility errors grow as Ma^2 and past {max_speed} the run stops"
            ));
        }

        // The lattice alone must fit before the obstacles are resolved on it; a GPU run holds
        // its populations on the device, so its host needs less.
        let backend: BackendChoice = r
            .backend
            .parse()
            .map_err(|e: String| check.invalid("run.backend", format!("\"{}\"", r.backend), e))?;
        let lattice = host_lattice(
            cells,
            backend,
            f.precision,
            f.streaming,
            scene_reads_fields(s),
        );
        check_memory(&check, "domain.size", &lattice, "reduce domain.size")?;
        let layout = Layout::new(size, periodic, wall_velocity);
        let shapes = super::geometry::plan_obstacles(&check, &s.obstacles, &layout)?;

        // Run and output.
        let steps = check.steps("run.steps", r.steps, 1)?;
        if f.precision == Some(Precision::F64) && backend == BackendChoice::Gpu {
            return Err(check.invalid(
                "fluid.precision",
                "\"f64\"",
                "\"f32\" or \"f16\" on the GPU backend (it computes in single precision)",
            ));
        }
        if f.precision == Some(Precision::F16) && backend == BackendChoice::Cpu {
            return Err(check.invalid(
                "fluid.precision",
                "\"f16\"",
                "\"f32\" or \"f64\" on the CPU backend (16-bit storage is a GPU option)",
            ));
        }

        let check_every = check.steps("run.check_every", r.check_every, 1)?;
        let o = &s.output;
        let diagnostics_every = check.steps("output.every", o.every, 0)?;
        let fields_every = check.steps("output.fields_every", o.fields_every, 0)?;
        let checkpoint_every = check.steps("output.checkpoint_every", o.checkpoint_every, 0)?;
        let mut meshes_every = check.steps("output.meshes_every", o.meshes_every, 0)?;
        let name = plan_name(&check, src)?;
        let output_file = o
            .file
            .clone()
            .unwrap_or_else(|| PathBuf::from(format!("{name}.h5")));
        let scene_path = (src.origin != "<default scene>").then(|| Path::new(&src.origin));
        if let Some(allowed) = output_path_problem(&output_file, scene_path) {
            return Err(check.invalid(
                "output.file",
                format!("{:?}", output_file.display().to_string()),
                allowed,
            ));
        }

        // Memory of the lattice and its links, from the counts alone, before the bodies are
        // probed (which builds one of each).
        let memory = lattice.with_links(super::geometry::link_estimate(&layout, &shapes));
        check_memory(&check, "domain.size", &memory, "reduce domain.size")?;

        let (mut bodies, memory) = match super::bodies::plan_bodies(
            src,
            &check,
            size,
            periodic,
            collision.viscosity(),
            f.rho0,
            max_speed,
            memory,
        )? {
            Some((b, m)) => (Some(b), m),
            None => (None, memory),
        };
        if bodies.as_ref().is_some_and(|b| !b.coupled) {
            warnings.push(
                "solid.coupled = false: the cilia and particles move as in vacuum, driven by their actuation \
                 and contact forces only, and the fluid does not see them"
                    .into(),
            );
        }
        for (k, p) in bodies
            .iter()
            .filter(|b| b.coupled)
            .flat_map(|b| b.particles.iter().enumerate())
        {
            use crate::solid::shell::COUPLED_SHELL_THICKNESS;
            if let Some(h) = p.spec.thickness
                && h * p.spec.density / f.rho0 < COUPLED_SHELL_THICKNESS
            {
                warnings.push(format!(
                    "particle[{k}]: a shell {h} cells thick of density {} is thinner or lighter than the \
                     {COUPLED_SHELL_THICKNESS} cells (at the fluid's density) that the coupled step was seen to \
                     hold; it may oscillate and stop as unstable",
                    p.spec.density
                ));
            }
        }
        if let Some(g) = &s.gravity {
            let gravity = super::gravity::plan_gravity(
                &check,
                g.g,
                bodies.as_ref(),
                periodic,
                f.rho0,
                collision.viscosity(),
                max_speed,
                &mut warnings,
            )?;
            if let Some(b) = &mut bodies {
                b.gravity = Some(gravity);
            }
        }
        if meshes_every > 0 && bodies.is_none() {
            warnings.push(format!(
                "output.meshes_every = {meshes_every}: the scene has no cilia or particles, so no \
                 body meshes are recorded"
            ));
            meshes_every = 0;
        }
        let scale = super::units::plan_units(&check, src, collision.viscosity(), f.rho0)?;
        let mut steps = steps;
        if let Some(periods) = r.periods {
            let period = bodies.as_ref().and_then(|b| b.period()).ok_or_else(|| {
                check.invalid(
                    "run.periods",
                    format!("{periods:?}"),
                    "run.steps, or an [actuation] with a non-zero frequency",
                )
            })?;
            let n = (periods * period).ceil();
            if !(periods.is_finite() && periods > 0.0 && n >= 1.0 && n <= MAX_STEPS as f64) {
                return Err(check.invalid(
                    "run.periods",
                    format!("{periods:?}"),
                    format!(
                        "a positive number of periods of {period:.1} steps each, at most 2^53 = {MAX_STEPS} steps in all \
                         (times are stored as f64 step counts)"
                    ),
                ));
            }
            steps = n as u64;
        }
        let measurements = match &s.measurements {
            Some(m) => Some(super::measure::plan_measurements(
                &check,
                m,
                size,
                periodic,
                bodies.as_ref().and_then(|b| b.period()),
                steps,
                &mut warnings,
            )?),
            None => None,
        };

        let mut plan = Plan {
            name,
            layout,
            shapes,
            collision,
            precision: f.precision,
            streaming: f.streaming,
            rho0: f.rho0,
            body_force: f.body_force,
            body_force_omega: f.body_force_omega,
            initial_velocity: f.initial_velocity,
            fluctuations: f.fluctuations,
            workgroup: f.workgroup,
            steps,
            backend,
            max_speed,
            check_every,
            output_file,
            diagnostics_every,
            fields_every,
            checkpoint_every,
            meshes_every,
            scale,
            bodies,
            measurements,
            memory,
            warnings,
        };
        // The checks above planned the fields from the scene as written; the plan's own count is
        // the same or smaller (never larger), so nothing checked above needs checking again.
        plan.memory = plan.memory_on(backend);
        debug_assert!(plan.memory.total() <= memory.total());
        Ok(plan)
    }

    /// Where this run's checkpoints go: next to the results file, `<stem>.ckpt.h5`.
    pub fn checkpoint_file(&self) -> PathBuf {
        self.output_file.with_extension("ckpt.h5")
    }

    /// The body force at time t (the steady force, or F cos(omega t)).
    pub fn body_force_at(&self, t: f64) -> [f64; 3] {
        if self.body_force_omega == 0.0 {
            self.body_force
        } else {
            let c = (self.body_force_omega * t).cos();
            self.body_force.map(|v| v * c)
        }
    }
}
