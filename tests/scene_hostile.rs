//! Every input of a scene has a stated range, and a hostile value of each is refused by the
//! planner (so by `ciliasim check` as by `run`) with an error that names the file and that key:
//! overflowing sizes, NaN and infinite positions, radii and directions, moduli and densities of
//! zero or 1e300, counts and cadences beyond what a run can hold, geometry that vanishes or fills
//! the box. The cases are the failures of the reliability issue and one more for each new bound.

use ciliasim::scene::{Plan, SceneSource};

/// A scene with every section, valid as it stands; each case edits one line of it.
const BASE: &str = r#"
name = "hostile"
[domain]
size = [24, 28, 24]
[fluid]
density = 1.0
viscosity = 0.1666667
collision = "ladd"
body_force = [1e-6, 0.0, 0.0]
body_force_omega = 0.0
[[wall]]
face = "y+"
velocity = [0.01, 0.0, 0.0]
[[obstacle]]
kind = "sphere"
center = [3.0, 25.0, 3.0]
radius = 2.0
[cilia]
pattern = { count = [2, 2], spacing = 12.0, origin = [6.0, 0.0, 6.0] }
length = 16.0
width = 4.0
node_spacing = 1.3333333
youngs_modulus = 1.0
density = 1.0
tilt_deg = 0.0
[actuation]
sperm_number = 4.0
amplitude = 1.0
direction = [1.0, 0.0, 0.0]
[[particle]]
center = [12.0, 22.0, 12.0]
radius = 4.0
thickness = 1.0
shell_modulus = 0.2777778
density = 1.0
subdivisions = 2
[contact]
r0 = 1.8
epsilon = 0.005
kappa = 1.0
[run]
steps = 100
max_speed = 0.35
check_every = 100
[output]
file = "hostile.h5"
every = 10
fields_every = 50
bodies_every = 10
node_stride = 4
checkpoint_every = 50
meshes_every = 50
[units]
reference_length = 4.0
reference_length_m = 1e-5
viscosity_m2_s = 1e-6
density_kg_m3 = 1000.0
"#;

fn plan(text: &str) -> Result<Plan, String> {
    SceneSource::parse(text, "hostile.toml")
        .and_then(|s| Plan::from_scene(&s))
        .map_err(|e| e.to_string())
}

/// (the line as in BASE, its hostile replacement, the key the error must name)
const CASES: &[(&str, &str, &str)] = &[
    // Sizes and counts that overflow or cannot be held.
    (
        "size = [24, 28, 24]",
        "size = [4611686018427387904, 2, 4]",
        "`domain.size`",
    ),
    (
        "size = [24, 28, 24]",
        "size = [4294967296, 4294967294, 1]",
        "`domain.size`",
    ),
    (
        "size = [24, 28, 24]",
        "size = [1, 9223372036854775807, 1]",
        "`domain.size`",
    ),
    (
        "size = [24, 28, 24]",
        "size = [1600, 1600, 1600]",
        "`domain.size`",
    ),
    (
        "count = [2, 2]",
        "count = [1000, 1000]",
        "`cilia.pattern.count`",
    ),
    (
        "count = [2, 2]",
        "count = [100000, 100000]",
        "`cilia.pattern.count`",
    ),
    (
        "node_spacing = 1.3333333",
        "node_spacing = 0.001",
        "`cilia.",
    ),
    (
        "node_spacing = 1.3333333",
        "node_spacing = 1e-300",
        "`cilia.",
    ),
    // 40 nodes to the cell: each step's solid took a second.
    (
        "node_spacing = 1.3333333",
        "node_spacing = 0.1",
        "`cilia.node_spacing`",
    ),
    ("steps = 100", "steps = 9223372036854775807", "`run.steps`"),
    ("steps = 100", "periods = 1e300", "`run.periods`"),
    ("steps = 100", "periods = nan", "`run.periods`"),
    ("check_every = 100", "check_every = 0", "`run.check_every`"),
    ("\nevery = 10", "\nevery = -1", "`output.every`"),
    (
        "fields_every = 50",
        "fields_every = 9223372036854775807",
        "`output.fields_every`",
    ),
    (
        "bodies_every = 10",
        "bodies_every = -5",
        "`output.bodies_every`",
    ),
    (
        "node_stride = 4",
        "node_stride = -1",
        "`output.node_stride`",
    ),
    (
        "checkpoint_every = 50",
        "checkpoint_every = -1",
        "`output.checkpoint_every`",
    ),
    (
        "meshes_every = 50",
        "meshes_every = -3",
        "`output.meshes_every`",
    ),
    (
        "meshes_every = 50",
        "meshes_every = 9223372036854775807",
        "`output.meshes_every`",
    ),
    // The physical reference.
    (
        "reference_length = 4.0",
        "reference_length = -4.0",
        "`units.reference_length`",
    ),
    (
        "reference_length_m = 1e-5",
        "reference_length_m = 0.0",
        "`units.reference_length_m`",
    ),
    (
        "reference_length_m = 1e-5",
        "reference_length_m = nan",
        "`units.reference_length_m`",
    ),
    (
        "viscosity_m2_s = 1e-6",
        "viscosity_m2_s = 1e300",
        "`units.viscosity_m2_s`",
    ),
    (
        "density_kg_m3 = 1000.0",
        "density_kg_m3 = inf",
        "`units.density_kg_m3`",
    ),
    // The fluid.
    (
        "density = 1.0\nviscosity",
        "density = nan\nviscosity",
        "`fluid.density`",
    ),
    (
        "density = 1.0\nviscosity",
        "density = 1e300\nviscosity",
        "`fluid.density`",
    ),
    (
        "viscosity = 0.1666667",
        "viscosity = -1",
        "`fluid.viscosity`",
    ),
    ("viscosity = 0.1666667", "tau = 1e300", "`fluid.tau`"),
    (
        "collision = \"ladd\"",
        "collision = \"trt\"\ntrt_magic = 1e300",
        "`fluid.trt_magic`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"trt\"\ntrt_magic = 1e-300",
        "`fluid.trt_magic`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"ladd\"\nbulk_eigenvalue = -2.5",
        "`fluid.bulk_eigenvalue`",
    ),
    // Every MRT rate must be finite and in (0, 2).
    (
        "collision = \"ladd\"",
        "collision = \"mrt\"\nmrt_s_e = 0.0",
        "`fluid.mrt_s_e`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"mrt\"\nmrt_s_epsilon = 2.0",
        "`fluid.mrt_s_epsilon`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"mrt\"\nmrt_s_q = nan",
        "`fluid.mrt_s_q`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"mrt\"\nmrt_s_pi = -1e300",
        "`fluid.mrt_s_pi`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"mrt\"\nmrt_s_m = inf",
        "`fluid.mrt_s_m`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"mrt\"\nmrt_magic = 1e300",
        "`fluid.mrt_magic`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"mrt\"\nmrt_magic = 0.1875\nmrt_s_q = 1.2",
        "`fluid.mrt_magic`",
    ),
    (
        "body_force = [1e-6, 0.0, 0.0]",
        "body_force = [1.0, 0.0, 0.0]",
        "`fluid.body_force`",
    ),
    (
        "body_force = [1e-6, 0.0, 0.0]",
        "body_force = [nan, 0.0, 0.0]",
        "`fluid.body_force`",
    ),
    (
        "body_force_omega = 0.0",
        "body_force_omega = 1e300",
        "`fluid.body_force_omega`",
    ),
    ("max_speed = 0.35", "max_speed = nan", "`run.max_speed`"),
    // Walls and obstacles: NaN and infinity never vanish silently, nor does geometry.
    ("face = \"y+\"", "face = \"q+\"", "`wall[0].face`"),
    (
        "velocity = [0.01, 0.0, 0.0]",
        "velocity = [nan, 0.0, 0.0]",
        "`wall[0].velocity`",
    ),
    (
        "center = [3.0, 25.0, 3.0]",
        "center = [nan, 8.0, 8.0]",
        "`obstacle[0].center`",
    ),
    (
        "center = [3.0, 25.0, 3.0]",
        "center = [8.0, 8.0]",
        "`obstacle[0].center`",
    ),
    // Along a periodic axis a centre at 300 is its image at 300 mod 24; along the walled y it
    // lies outside the box and covers no node.
    (
        "center = [3.0, 25.0, 3.0]",
        "center = [3.0, 300.0, 3.0]",
        "`obstacle[0]`",
    ),
    (
        "radius = 2.0\n[cilia]",
        "radius = inf\n[cilia]",
        "`obstacle[0].radius`",
    ),
    (
        "radius = 2.0\n[cilia]",
        "radius = 0.01\n[cilia]",
        "`obstacle[0]`",
    ),
    (
        "radius = 2.0\n[cilia]",
        "radius = 1e6\n[cilia]",
        "`obstacle[0]`",
    ),
    ("kind = \"sphere\"", "kind = \"cube\"", "`obstacle[0].kind`"),
    (
        "kind = \"sphere\"",
        "kind = \"cylinder\"",
        "`obstacle[0].axis`",
    ),
    (
        "radius = 2.0\n[cilia]",
        "radius = 2.0\naxis = [inf, 0.0, 0.0]\n[cilia]",
        "`obstacle[0].axis`",
    ),
    // Cilia.
    ("tilt_deg = 0.0", "tilt_deg = 180", "`cilia.tilt_deg`"),
    ("tilt_deg = 0.0", "tilt_deg = nan", "`cilia.tilt_deg`"),
    ("spacing = 12.0", "spacing = nan", "`cilia.pattern.spacing`"),
    (
        "origin = [6.0, 0.0, 6.0]",
        "origin = [6e300, 0.0, 6.0]",
        "`cilia.pattern.origin`",
    ),
    (
        "origin = [6.0, 0.0, 6.0]",
        "origin = [nan, 0.0, 6.0]",
        "`cilia.pattern.origin`",
    ),
    (
        "youngs_modulus = 1.0",
        "youngs_modulus = 0.0",
        "`cilia.youngs_modulus`",
    ),
    // A stiffer cilium at the same sperm number is driven at omega ~ E: refused there first.
    (
        "youngs_modulus = 1.0",
        "youngs_modulus = 1e300",
        "`actuation.sperm_number`",
    ),
    ("length = 16.0", "length = nan", "`cilia.length`"),
    ("width = 4.0", "width = inf", "`cilia.width`"),
    // Actuation.
    (
        "sperm_number = 4.0",
        "angular_frequency = 1e300",
        "`actuation.angular_frequency`",
    ),
    (
        "sperm_number = 4.0",
        "sperm_number = nan",
        "`actuation.sperm_number`",
    ),
    (
        "amplitude = 1.0",
        "amplitude = inf",
        "`actuation.amplitude`",
    ),
    (
        "direction = [1.0, 0.0, 0.0]",
        "direction = [0.0, 0.0, 0.0]",
        "`actuation.direction`",
    ),
    // Particles.
    (
        "center = [12.0, 22.0, 12.0]",
        "center = [nan, 22.0, 12.0]",
        "`particle[0].center`",
    ),
    (
        "center = [12.0, 22.0, 12.0]",
        "center = [inf, 22.0, 12.0]",
        "`particle[0].center`",
    ),
    (
        "center = [12.0, 22.0, 12.0]",
        "center = [1e300, 22.0, 12.0]",
        "`particle[0].center`",
    ),
    (
        "center = [12.0, 22.0, 12.0]",
        "center = [12.0, 22.0, 9.2e18]",
        "`particle[0].center`",
    ),
    (
        "center = [12.0, 22.0, 12.0]",
        "center = [30.0, 22.0, 12.0]",
        "`particle[0].center`",
    ),
    ("radius = 4.0", "radius = 1e-9", "`particle[0].radius`"),
    (
        "thickness = 1.0",
        "thickness = 10.0",
        "`particle[0].thickness`",
    ),
    (
        "thickness = 1.0",
        "thickness = nan",
        "`particle[0].thickness`",
    ),
    (
        "shell_modulus = 0.2777778",
        "shell_modulus = 0.0",
        "`particle[0].shell_modulus`",
    ),
    (
        "shell_modulus = 0.2777778",
        "shell_modulus = -1.0",
        "`particle[0].shell_modulus`",
    ),
    (
        "shell_modulus = 0.2777778",
        "shell_modulus = 1e300",
        "`particle[0]`",
    ),
    (
        "density = 1.0\nsubdivisions",
        "density = nan\nsubdivisions",
        "`particle[0].density`",
    ),
    (
        "density = 1.0\nsubdivisions",
        "density = 1e-300\nsubdivisions",
        "`particle[0]`",
    ),
    (
        "subdivisions = 2",
        "subdivisions = 7",
        "`particle[0].subdivisions`",
    ),
    // Edges of 0.08 cells at radius 4: the solid took a third of a second a step.
    (
        "subdivisions = 2",
        "subdivisions = 6",
        "`particle[0].subdivisions`",
    ),
    (
        "subdivisions = 2",
        "subdivisions = 2\nmotion = \"floating\"",
        "`particle[0].motion`",
    ),
    // Contact and substeps.
    ("r0 = 1.8", "r0 = inf", "`contact.r0`"),
    ("r0 = 1.8", "r0 = 1e300", "`contact.r0`"),
    ("r0 = 1.8", "r0 = 0.0", "`contact.r0`"),
    ("epsilon = 0.005", "epsilon = -1.0", "`contact.epsilon`"),
    ("kappa = 1.0", "kappa = 0.0", "`contact.kappa`"),
    (
        "[run]",
        "[solid]\nsubsteps = 9223372036854775807\n[run]",
        "`solid.substeps`",
    ),
    ("[run]", "[solid]\nsubsteps = 1\n[run]", "`solid.substeps`"),
    // Gravity: its value, and what it needs to act on.
    ("[run]", "[gravity]\n[run]", "`gravity`"),
    (
        "[run]",
        "[gravity]\ng = [nan, 0.0, 0.0]\n[run]",
        "`gravity.g`",
    ),
    (
        "[run]",
        "[gravity]\ng = [0.0, -inf, 0.0]\n[run]",
        "`gravity.g`",
    ),
    (
        "[run]",
        "[gravity]\ng = [1e300, 0.0, 0.0]\n[run]",
        "`gravity.g`",
    ),
    (
        "[run]",
        "[gravity]\ng = [0.0, 0.0, 0.0]\n[run]",
        "`gravity.g`",
    ),
    (
        "[run]",
        "[gravity]\ng = [0.0, -1.0, 0.0]\n[run]",
        "`gravity.g`",
    ),
    (
        "density = 1.0\nsubdivisions = 2",
        "density = 3.0\nsubdivisions = 2\n[gravity]\ng = [0.0, -0.05, 0.0]",
        "`gravity.g`",
    ),
    (
        "subdivisions = 2\n[contact]",
        "subdivisions = 2\nmotion = \"fixed\"\n[gravity]\ng = [0.0, -1e-5, 0.0]\n[contact]",
        "`gravity`",
    ),
    (
        "[run]",
        "[solid]\ncoupled = false\n[gravity]\ng = [0.0, -1e-5, 0.0]\n[run]",
        "`gravity`",
    ),
    // Thermal fluctuations: the energy, its seed, and an operator it cannot thermalise.
    (
        "collision = \"ladd\"",
        "collision = \"ladd\"\nkt = nan",
        "`fluid.kt`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"ladd\"\nkt = -1e-4",
        "`fluid.kt`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"ladd\"\nkt = 0.0",
        "`fluid.kt`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"ladd\"\nkt = 1e300",
        "`fluid.kt`",
    ),
    // sqrt(5e-3) x 6 = 0.42 thermal peak, past run.max_speed = 0.35.
    (
        "collision = \"ladd\"",
        "collision = \"ladd\"\nkt = 5e-3",
        "`fluid.kt`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"mrt\"\nkt = 1e-5",
        "`fluid.kt`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"ladd\"\nkt = 1e-5\nnoise_seed = -1",
        "`fluid.noise_seed`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"ladd\"\nkt = 1e-5\nnoise_seed = 4294967296",
        "`fluid.noise_seed`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"ladd\"\nnoise_seed = 3",
        "`fluid.noise_seed`",
    ),
    // The GPU's stream-collide workgroup: a power of two from 32 to 1024.
    (
        "collision = \"ladd\"",
        "collision = \"ladd\"\nworkgroup = 0",
        "`fluid.workgroup`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"ladd\"\nworkgroup = -64",
        "`fluid.workgroup`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"ladd\"\nworkgroup = 96",
        "`fluid.workgroup`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"ladd\"\nworkgroup = 16",
        "`fluid.workgroup`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"ladd\"\nworkgroup = 2048",
        "`fluid.workgroup`",
    ),
    (
        "collision = \"ladd\"",
        "collision = \"ladd\"\nworkgroup = 4294967296",
        "`fluid.workgroup`",
    ),
    // Names and files.
    ("name = \"hostile\"", "name = \"../../x/y\"", "`name`"),
    ("file = \"hostile.h5\"", "file = \"\"", "`output.file`"),
    (
        "file = \"hostile.h5\"",
        "file = \"run.xmf\"",
        "`output.file`",
    ),
];

#[test]
fn the_base_scene_is_valid() {
    plan(BASE).unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn every_hostile_value_is_refused_with_the_file_and_its_key() {
    let mut failures = Vec::new();
    for (from, to, key) in CASES {
        assert!(BASE.contains(from), "the case edits a line of BASE: {from}");
        match plan(&BASE.replacen(from, to, 1)) {
            Ok(_) => failures.push(format!("{to:?} was accepted")),
            Err(m) if !(m.contains("hostile.toml") && m.contains(key)) => {
                failures.push(format!("{to:?} should name {key}: {m}"))
            }
            Err(_) => {}
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn a_run_that_needs_too_many_substeps_is_refused_with_the_reason() {
    let m = plan(&BASE.replace("shell_modulus = 0.2777778", "shell_modulus = 1e300"))
        .expect_err("a modulus of 1e300 is not a particle");
    assert!(
        m.contains("substeps") && m.contains("1000") && m.contains("softer"),
        "{m}"
    );
}

/// 16-bit storage is a GPU option: a scene that asks for it on the CPU backend is refused, naming
/// the key and what the CPU stores instead; on the GPU (or `auto`) it plans.
#[test]
fn sixteen_bit_storage_on_the_cpu_backend_is_refused() {
    let f16 = BASE.replacen(
        "collision = \"ladd\"",
        "collision = \"ladd\"\nprecision = \"f16\"",
        1,
    );
    let m = plan(&f16.replacen("[run]", "[run]\nbackend = \"cpu\"", 1))
        .expect_err("f16 on the CPU backend");
    assert!(
        m.contains("hostile.toml") && m.contains("`fluid.precision`") && m.contains("GPU"),
        "{m}"
    );
    plan(&f16.replacen("[run]", "[run]\nbackend = \"gpu\"", 1))
        .unwrap_or_else(|e| panic!("f16 on the GPU backend should plan: {e}"));
}

/// `fluid.streaming` takes two words. Another is refused naming the key and both; "in-place"
/// plans on every backend, and on the CPU its memory estimate holds one lattice of populations
/// (19 values a cell at the scene's f64) instead of two.
#[test]
fn in_place_streaming_takes_its_two_words_and_plans_one_lattice() {
    let with = |value: &str| {
        BASE.replacen(
            "collision = \"ladd\"",
            &format!("collision = \"ladd\"\nstreaming = {value}"),
            1,
        )
    };
    for hostile in ["\"aa\"", "\"\"", "\"IN-PLACE\"", "\"in-place \""] {
        let m = plan(&with(hostile)).expect_err("not a streaming scheme");
        assert!(
            m.contains("hostile.toml")
                && m.contains("`fluid.streaming`")
                && m.contains("\"two-lattices\"")
                && m.contains("\"in-place\""),
            "{hostile}: {m}"
        );
    }
    let m = plan(&with("1")).expect_err("a number is not a word");
    assert!(m.contains("streaming"), "{m}");
    let cpu = |value: &str| {
        plan(&with(value).replacen("[run]", "[run]\nbackend = \"cpu\"", 1))
            .unwrap_or_else(|e| panic!("{value} on the CPU should plan: {e}"))
    };
    let (one, two) = (cpu("\"in-place\""), cpu("\"two-lattices\""));
    assert_eq!(one.streaming, ciliasim::fluid::gpu::Streaming::InPlace);
    assert_eq!(two.streaming, ciliasim::fluid::gpu::Streaming::TwoLattices);
    let cells = one.layout.grid.cells() as u64;
    assert_eq!(two.memory.fluid - one.memory.fluid, cells * 19 * 8);
    for backend in ["gpu", "auto"] {
        let p = plan(&with("\"in-place\"").replacen(
            "[run]",
            &format!("[run]\nbackend = \"{backend}\""),
            1,
        ))
        .unwrap_or_else(|e| panic!("in place on {backend} should plan: {e}"));
        assert_eq!(p.streaming, ciliasim::fluid::gpu::Streaming::InPlace);
    }
}
