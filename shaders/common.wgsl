//! Declarations shared by every fluid kernel: the uniform block, the link record and the D3Q19
//! lattice functions. The placeholders in double braces are filled by src/fluid/gpu/codegen/ from
//! src/lattice.rs; nothing here repeats a lattice constant by hand. This part holds no kernel.

// Keep in sync with `FluidParams` in src/fluid/gpu/params.rs (size and offsets asserted there).
struct Params {
    nx: u32,
    ny: u32,
    nz: u32,
    cells: u32,
    rho0: f32,
    omega_plus: f32,
    omega_minus: f32,
    link_count: u32,
    lambda_shear: f32,
    lambda_bulk: f32,
    // k_B T of the thermal noise and the key of this step's draws (zero without fluctuations).
    noise_kt: f32,
    noise_key: u32,
    force: vec4<f32>,
    mrt_s_nu: f32,
    mrt_s_e: f32,
    mrt_s_epsilon: f32,
    mrt_s_q: f32,
    mrt_s_pi: f32,
    mrt_s_m: f32,
    pad2: u32,
    pad3: u32,
}

// Keep in sync with `Link` in src/fluid/mod.rs (32 bytes; offsets asserted there).
struct Link {
    cell: u32,
    dir: u32,
    upstream: u32,
    target_cell: u32,
    wall_velocity: vec3<f32>,
    q: f32,
}

// Keep in sync with `NodeChange` in src/fluid/mod.rs (32 bytes; offsets asserted there).
struct NodeChange {
    cell: u32,
    kind: u32,
    pad0: u32,
    pad1: u32,
    velocity: vec4<f32>,
}

// Counts of the moving boundary of one step; keep in sync with `MovingParams` in
// src/fluid/gpu/params.rs.
struct MovingParams {
    link_count: u32,
    change_count: u32,
    pad0: u32,
    pad1: u32,
}

// `NodeChange::kind` of a cell a body now covers; keep in sync with `COVERED` in src/fluid/mod.rs.
const COVERED: u32 = {{COVERED}}u;

// Grid dimensions as pipeline-overridable constants, set when the pipeline is created for one
// lattice: the index arithmetic of stream_collide then divides by constants, which the compiler
// turns into multiplications (a run-time u32 division per cell is costly on software adapters).
override grid_nx: u32;
override grid_ny: u32;
override grid_nz: u32;

// The momentum-exchange force of one link (x, y, z, unused); keep in sync with `LinkForce` in
// src/fluid/mod.rs.
alias LinkForce = vec4<f32>;

// Marks a link without a fluid upstream cell; keep in sync with `NO_UPSTREAM` in src/fluid/mod.rs.
const NO_UPSTREAM: u32 = {{NO_UPSTREAM}}u;

// Threads per workgroup, the `@workgroup_size` of every entry point of the module (one value,
// so the attribute and the thread index cannot disagree); dispatches are two-dimensional, see
// `thread_index`.
const WORKGROUP_SIZE: u32 = {{WORKGROUP_SIZE}}u;

// A dispatch may exceed the per-dimension workgroup limit, so the host spreads it over (x, y).
fn thread_index(gid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return gid.x + gid.y * groups.x * WORKGROUP_SIZE;
}

{{LATTICE_FUNCTIONS}}
