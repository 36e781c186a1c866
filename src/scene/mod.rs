//! Scene files: the TOML a user writes, exactly as written, with a documented default for every key.
//!
//! This module only parses. Checking values and turning them into run parameters is in
//! [`plan`], so that the config a user writes, the derived parameters and the GPU uniforms stay
//! three separate types converted in one place. Unknown keys are rejected everywhere.

pub mod bodies;
mod cilia;
mod fluid;
mod geometry;
pub mod gravity;
pub mod limits;
pub mod measure;
pub mod plan;
pub mod units;

use serde::Deserialize;
use std::path::{Path, PathBuf};

pub use plan::{Plan, Precision};

/// The scene used when `ciliasim run` is given no file.
pub const DEFAULT_SCENE: &str = include_str!("../../configs/default.toml");

/// A whole scene file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// A short name for output metadata (default: the file stem).
    #[serde(default)]
    pub name: Option<String>,
    pub domain: DomainConfig,
    #[serde(default)]
    pub fluid: FluidConfig,
    /// Moving face walls; faces not listed here are at rest.
    #[serde(default, rename = "wall")]
    pub walls: Vec<WallConfig>,
    /// Fixed obstacles.
    #[serde(default, rename = "obstacle")]
    pub obstacles: Vec<ObstacleConfig>,
    /// A square array of cilia tethered to the bottom wall (y = 0).
    #[serde(default)]
    pub cilia: Option<CiliaConfig>,
    /// The oscillating tip force of the cilia.
    #[serde(default)]
    pub actuation: Option<ActuationConfig>,
    /// Shell particles.
    #[serde(default, rename = "particle")]
    pub particles: Vec<ParticleConfig>,
    /// The repulsive Morse contact between particles, cilia and walls (thesis defaults).
    #[serde(default)]
    pub contact: Option<crate::solid::MorseContact>,
    /// A uniform gravity on the free particles, less the buoyancy of the fluid (off when absent).
    #[serde(default)]
    pub gravity: Option<GravityConfig>,
    /// Integration of the solids.
    #[serde(default)]
    pub solid: SolidConfig,
    #[serde(default)]
    pub run: RunConfig,
    /// What to measure per period of the beat (needs an actuation).
    #[serde(default)]
    pub measurements: Option<measure::MeasurementsConfig>,
    #[serde(default)]
    pub output: OutputConfig,
    /// What lattice units stand for in SI, for `check` and `plot --units si`.
    #[serde(default)]
    pub units: UnitsConfig,
}

/// `[units]`: a physical reference for the lattice units (water and a 10 micrometre reference
/// by default). The run never reads it; `check` prints the derived scales and `plot --units si`
/// labels its axes with them.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnitsConfig {
    /// The reference length in cells (default: the radius of `particle[0]`, else `cilia.length`,
    /// else `domain.size[1]`).
    #[serde(default)]
    pub reference_length: Option<f64>,
    /// Metres the reference length stands for (default 1e-5, a 10 micrometre particle radius).
    #[serde(default = "default_reference_m")]
    pub reference_length_m: f64,
    /// Kinematic viscosity of the fluid, m^2/s (default 1.0e-6, water near 20 C).
    #[serde(default = "default_water_viscosity")]
    pub viscosity_m2_s: f64,
    /// Density of the fluid, kg/m^3, which the rest density stands for (default 1000, water).
    #[serde(default = "default_water_density")]
    pub density_kg_m3: f64,
}

impl Default for UnitsConfig {
    fn default() -> Self {
        toml::from_str("").expect("an empty [units] table should take every default")
    }
}

fn default_reference_m() -> f64 {
    1e-5
}
fn default_water_viscosity() -> f64 {
    1.0e-6
}
fn default_water_density() -> f64 {
    1000.0
}

/// `[domain]`: the box, in lattice units.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DomainConfig {
    /// Cells along x, y (wall-normal) and z.
    pub size: [i64; 3],
    /// Periodic axes, any of "x", "y", "z" (default x and z). The faces of every other axis are
    /// no-slip walls placed half-way between the last node and the solid layer.
    #[serde(default = "default_periodic")]
    pub periodic: Vec<String>,
}

fn default_periodic() -> Vec<String> {
    vec!["x".into(), "z".into()]
}

/// `[fluid]`: the lattice Boltzmann fluid.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FluidConfig {
    /// Rest density rho_0 (default 1).
    #[serde(default = "one")]
    pub density: f64,
    /// Kinematic viscosity nu (default 1/6, i.e. tau = 1). Give this or `tau`, not both.
    #[serde(default)]
    pub viscosity: Option<f64>,
    /// Relaxation time tau of the shear modes.
    #[serde(default)]
    pub tau: Option<f64>,
    /// "bgk", "trt", "ladd" or "mrt" (default "ladd", the thesis's operator).
    #[serde(default = "default_collision")]
    pub collision: String,
    /// TRT magic parameter (default 3/16).
    #[serde(default = "default_magic")]
    pub trt_magic: f64,
    /// Ladd bulk eigenvalue lambda_v in (-2, 0) (default -1: bulk modes relaxed fully).
    #[serde(default = "minus_one")]
    pub bulk_eigenvalue: f64,
    /// MRT rate s_e of the energy moment, in (0, 2) (default 1.19, d'Humieres et al. 2002); sets
    /// the bulk viscosity (2/9)(1/s_e - 1/2).
    #[serde(default)]
    pub mrt_s_e: Option<f64>,
    /// MRT rate of the energy square epsilon, in (0, 2) (default 1.4, d'Humieres et al. 2002).
    #[serde(default)]
    pub mrt_s_epsilon: Option<f64>,
    /// MRT rate of the energy flux q, in (0, 2) (default 1.2, d'Humieres et al. 2002).
    #[serde(default)]
    pub mrt_s_q: Option<f64>,
    /// MRT rate of the fourth-order moments pi, in (0, 2) (default 1.4, d'Humieres et al. 2002).
    #[serde(default)]
    pub mrt_s_pi: Option<f64>,
    /// MRT rate of the third-order moments m, in (0, 2) (default 1.98, d'Humieres et al. 2002).
    #[serde(default)]
    pub mrt_s_m: Option<f64>,
    /// MRT magic parameter (default none): when given, s_q and s_m follow from
    /// Lambda = (tau - 1/2)(1/s - 1/2) instead (3/16 puts half-way walls mid-link).
    #[serde(default)]
    pub mrt_magic: Option<f64>,
    /// "f32" or "f64" (default "f64" on the CPU backend; the GPU backend computes in f32 and refuses f64).
    #[serde(default)]
    pub precision: Option<String>,
    /// "two-lattices" (default) or "in-place": one population lattice, which each step overwrites
    /// in place (the AA pattern), half the memory for the same values.
    #[serde(default)]
    pub streaming: Option<String>,
    /// Uniform body force density (default zero), lattice units.
    #[serde(default)]
    pub body_force: [f64; 3],
    /// Angular frequency of an oscillating body force F cos(omega t) (default 0: steady force).
    #[serde(default)]
    pub body_force_omega: f64,
    /// Initial uniform velocity (default zero).
    #[serde(default)]
    pub initial_velocity: [f64; 3],
    /// Thermal energy k_B T in lattice units for thermal fluctuations (fluctuating LBM, with the
    /// bgk, trt or ladd operator); absent: none.
    #[serde(default)]
    pub kt: Option<f64>,
    /// Seed of the thermal draws, 0 to 2^32 - 1 (default 1; needs `kt`).
    #[serde(default)]
    pub noise_seed: Option<i64>,
    /// Threads per workgroup of the GPU's stream-collide kernel, a power of two from 32 to the
    /// adapter's limit; absent: the adapter's default (`fluid::gpu::workgroup`). No result
    /// depends on it.
    #[serde(default)]
    pub workgroup: Option<i64>,
}

impl Default for FluidConfig {
    fn default() -> Self {
        toml::from_str("").expect("an empty [fluid] table should take every default")
    }
}

fn one() -> f64 {
    1.0
}
fn minus_one() -> f64 {
    -1.0
}
fn default_collision() -> String {
    "ladd".into()
}
fn default_magic() -> f64 {
    3.0 / 16.0
}

/// `[[wall]]`: a face wall moving tangentially (Couette flow, sheared boxes).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallConfig {
    /// "x-", "x+", "y-", "y+", "z-" or "z+"; the axis must not be periodic.
    pub face: String,
    /// Wall velocity, lattice units; the component normal to the face must be zero.
    pub velocity: [f64; 3],
}

/// `[[obstacle]]`: a fixed solid with an analytic surface, resolved by interpolated bounce-back.
///
/// One flat table rather than a tagged enum, so that an error in any key names that key
/// (`obstacle[0].center`): serde buffers an internally tagged enum before it reads the variant,
/// and loses the path. Which keys each kind takes is checked in `geometry.rs`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleConfig {
    /// "sphere" (`center`, `radius`), "cylinder" (`center`, `axis`, `radius`: an infinite
    /// cylinder around the line through `center`) or "plane" (`point`, `normal`: the solid
    /// half-space behind the plane, `normal` pointing into the fluid).
    pub kind: String,
    pub center: Option<[f64; 3]>,
    pub radius: Option<f64>,
    pub axis: Option<[f64; 3]>,
    pub point: Option<[f64; 3]>,
    pub normal: Option<[f64; 3]>,
}

/// `[cilia]`: an array of identical cilia; every key but `pattern` defaults to the thesis's cilium.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CiliaConfig {
    /// `{ count = [nx, nz], spacing = B, origin = [x, 0, z] }`: base centre of the first cilium.
    pub pattern: crate::solid::SquarePattern,
    /// Free length L (default 40).
    pub length: Option<f64>,
    /// Width b of the square section (default 4).
    pub width: Option<f64>,
    /// Lattice-spring node spacing (default 4/3, at least 0.5 cells).
    pub node_spacing: Option<f64>,
    /// Young's modulus E (default 1).
    pub youngs_modulus: Option<f64>,
    /// Solid density (default 1).
    pub density: Option<f64>,
    /// Tilt from the wall normal toward +x, degrees (default 0).
    pub tilt_deg: Option<f64>,
    /// "uniform" (the thesis's springs and masses, default) or "cell_shared".
    pub surface_weighting: Option<crate::solid::SurfaceWeighting>,
}

/// `[actuation]`: the tip force a cos(omega t) on every cilium.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuationConfig {
    /// Sperm number Sp = L (zeta omega / (E I))^(1/4); give this or `angular_frequency`.
    pub sperm_number: Option<f64>,
    /// Angular frequency omega, per LB step.
    pub angular_frequency: Option<f64>,
    /// Dimensionless amplitude A = a L^2 / (3 E I); give this or `force`.
    pub amplitude: Option<f64>,
    /// Force amplitude a, lattice units.
    pub force: Option<f64>,
    /// Direction of the force (default [1, 0, 0]).
    #[serde(default = "x_axis")]
    pub direction: [f64; 3],
    /// Which E I converts Sp and A: "nominal" (E b^4 / 12, the thesis's, default) or "lattice"
    /// (the bending stiffness the spring lattice really has, about twice as large).
    #[serde(default = "default_stiffness")]
    pub bending_stiffness: String,
}

fn x_axis() -> [f64; 3] {
    [1.0, 0.0, 0.0]
}
fn default_stiffness() -> String {
    "nominal".into()
}

/// `[[particle]]`: a shell particle of two concentric geodesic spheres.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParticleConfig {
    /// Centre at the start.
    pub center: [f64; 3],
    /// Outer radius R (default 10).
    pub radius: Option<f64>,
    /// Gap between the two spheres (default: the mean edge length, about 1.4 at R = 10).
    pub thickness: Option<f64>,
    /// Shell Young's modulus (default 5/18).
    pub shell_modulus: Option<f64>,
    /// Density (default 1).
    pub density: Option<f64>,
    /// Icosahedron subdivisions (default: the level whose edges are about 1.4 cells long, 3 at
    /// R = 10, giving 642 nodes a sphere); at most 6, and at most the level whose edges are 0.5
    /// cells.
    pub subdivisions: Option<u32>,
    /// `"free"` (default), `"fixed"` (held in place) or `"prescribed"` (moved rigidly at `velocity`).
    pub motion: Option<String>,
    /// The velocity of a `"prescribed"` particle, lattice units.
    pub velocity: Option<[f64; 3]>,
}

/// `[gravity]`: the acceleration of gravity, acting on the free particles as their weight less
/// the buoyancy of the fluid they displace (see [`gravity`]). Absent: no gravity.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GravityConfig {
    /// The acceleration [gx, gy, gz], lattice units (cells per step squared); no default.
    pub g: [f64; 3],
}

/// `[solid]`: integration of the lattice-spring bodies.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolidConfig {
    /// Velocity-Verlet substeps per fluid step (default: from the stability bound with margin 1/2).
    pub substeps: Option<i64>,
    /// Whether the bodies and the fluid act on each other (default true); `false` moves the
    /// bodies as in vacuum, for comparison.
    pub coupled: Option<bool>,
}

/// `[run]`: how long and where.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Number of LB steps (default 1000).
    #[serde(default = "default_steps")]
    pub steps: i64,
    /// Run length in actuation periods instead of steps (needs `[actuation]`).
    #[serde(default)]
    pub periods: Option<f64>,
    /// "cpu", "gpu" or "auto" (default "auto").
    #[serde(default = "default_backend")]
    pub backend: String,
    /// Largest fluid speed tolerated before the run is stopped as unstable (default 0.35, about
    /// 0.6 c_s: past it the LB equilibrium is no longer a valid expansion).
    #[serde(default = "default_max_speed")]
    pub max_speed: f64,
    /// Steps between stability checks (default 100; diagnostics steps are always checked).
    #[serde(default = "default_guard")]
    pub check_every: i64,
}

impl Default for RunConfig {
    fn default() -> Self {
        toml::from_str("").expect("an empty [run] table should take every default")
    }
}

fn default_steps() -> i64 {
    1000
}
fn default_backend() -> String {
    "auto".into()
}
fn default_max_speed() -> f64 {
    0.35
}
fn default_guard() -> i64 {
    100
}

/// `[output]`: what to record and how often.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    /// HDF5 file (default `"<scene name>.h5"` in the working directory); an XDMF sidecar with the
    /// same stem is written next to it when fields are recorded.
    #[serde(default)]
    pub file: Option<PathBuf>,
    /// Steps between diagnostics rows (mass, momentum, max |u|); 0 records none (default 100).
    #[serde(default = "default_every")]
    pub every: i64,
    /// Steps between density and velocity snapshots; 0 records none (default 0). The last step
    /// is always written when this is not 0.
    #[serde(default)]
    pub fields_every: i64,
    /// Steps between body records (tips, particle centre, velocity and force); default `every`.
    #[serde(default)]
    pub bodies_every: Option<i64>,
    /// Record every n-th node position of every body with the body records; 0 for none (default 0).
    #[serde(default)]
    pub node_stride: i64,
    /// Steps between body surface meshes (every body's surface nodes with their positions,
    /// velocities and strains, which ParaView shows through the sidecar); 0 records none
    /// (default 0). Needs bodies.
    #[serde(default)]
    pub meshes_every: i64,
    /// Steps between checkpoints (`<file stem>.ckpt.h5`, overwritten each time); 0 for none
    /// (default 0). An interrupted run always writes one.
    #[serde(default)]
    pub checkpoint_every: i64,
}

impl Default for OutputConfig {
    fn default() -> Self {
        toml::from_str("").expect("an empty [output] table should take every default")
    }
}

fn default_every() -> i64 {
    100
}

/// Everything that can be wrong with a scene file. Every variant names the file and, where the
/// fault lies in one, the key (`fluid.tau`, `obstacle[0].center`).
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The file could not be read.
    #[error("cannot read scene file {file}: {source}")]
    Read {
        file: String,
        source: std::io::Error,
    },
    /// The TOML is malformed, has an unknown key or a value of the wrong type.
    #[error("scene file {file}: {}{message}", key.as_ref().map(|k| format!("key `{k}`: ")).unwrap_or_default())]
    Parse {
        file: String,
        /// The key at fault, when the value was read at all (`None` for a syntax error, whose
        /// message shows the line).
        key: Option<String>,
        message: String,
    },
    /// A value is out of its allowed range.
    #[error("scene file {file}: key `{key}` = {value} is not allowed: {allowed}")]
    Invalid {
        file: String,
        key: String,
        value: String,
        allowed: String,
    },
    /// The run needs more memory than this machine, its limits or its job allocation have.
    #[error(
        "scene file {file}: key `{key}`: the run needs about {needed_mib} MiB ({parts}) but only \
         {available_mib} MiB are available; {advice}"
    )]
    TooLarge {
        file: String,
        key: String,
        needed_mib: u64,
        available_mib: u64,
        /// What the memory is for, e.g. "fluid 1200 MiB, bodies 3 MiB".
        parts: String,
        /// What to change.
        advice: String,
    },
}

/// A scene as read, with the text it came from (stored in the output) and where it came from.
#[derive(Clone, Debug)]
pub struct SceneSource {
    pub scene: Scene,
    pub text: String,
    /// The file name for messages (`"<default scene>"` for the embedded one).
    pub origin: String,
}

impl SceneSource {
    /// Parses scene text; `origin` names it in error messages, and an error in a value names its
    /// key as a dotted path with array indices (`particle[1].center`).
    pub fn parse(text: &str, origin: &str) -> Result<Self, SceneError> {
        let parse_error = |key: Option<String>, e: toml::de::Error| SceneError::Parse {
            file: origin.into(),
            key,
            message: e.to_string().trim_end().to_string(),
        };
        let de = toml::Deserializer::parse(text).map_err(|e| parse_error(None, e))?;
        let scene: Scene = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            // The root path "." names nothing; the message then names the key itself
            // ("missing field `domain`", "unknown field `fluidd`").
            let key = (path != ".").then_some(path);
            parse_error(key, e.into_inner())
        })?;
        Ok(Self {
            scene,
            text: text.into(),
            origin: origin.into(),
        })
    }

    pub fn read(path: &Path) -> Result<Self, SceneError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::Read {
            file: origin.clone(),
            source,
        })?;
        Self::parse(&text, &origin)
    }

    /// The embedded default scene.
    pub fn default_scene() -> Self {
        Self::parse(DEFAULT_SCENE, "<default scene>")
            .expect("the embedded default scene should parse")
    }

    /// The scene's name: `name` if given, else the file stem.
    pub fn name(&self) -> String {
        self.scene.name.clone().unwrap_or_else(|| {
            Path::new(&self.origin)
                .file_stem()
                .map(|s| {
                    s.to_string_lossy()
                        .trim_start_matches('<')
                        .trim_end_matches('>')
                        .replace(' ', "_")
                })
                .unwrap_or_else(|| "scene".into())
        })
    }
}
