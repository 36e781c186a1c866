// The stability guard on the device: one partial result per workgroup of 4096 cells from the field
// arrays `update_fields` wrote, so that a check reads back a few numbers per 4096 cells instead of
// the whole field. Each of the 256 threads first folds 16 cells a workgroup's width apart (the
// threads of a workgroup read neighbouring cells at each turn), then the workgroup folds the
// threads' results in a tree: 8 barriers for 4096 cells, where one cell a thread took 8 for 256.
// Per workgroup: the sums of the density deviation and of the momentum rho u over its fluid cells,
// the largest speed and its cell, the smallest density and its cell, and the first cell whose
// density or velocity is not finite. Solid cells (walls, bodies) are left out. GPU twin of the
// default `FluidSolver::guard_stats`, which computes the same from the fields on the host.
// Finiteness is tested on the bits (an exponent of all ones), which no compiler may fold away.

struct GuardParams {
    cells: u32,
    rho0: f32,
    pad0: u32,
    pad1: u32,
}

// Cells each thread folds; keep in sync with `CELLS_PER_THREAD` in src/fluid/gpu/guard.rs.
const CELLS_PER_THREAD: u32 = 16u;

struct Partial {
    sum_drho: f32,
    mx: f32,
    my: f32,
    mz: f32,
    max_speed: f32,
    fastest: u32,
    min_rho: f32,
    lowest: u32,
    bad: u32,
    fluid: u32,
    pad0: u32,
    pad1: u32,
}

const NONE: u32 = 0xffffffffu;

@group(0) @binding(0) var<uniform> gp: GuardParams;
@group(0) @binding(1) var<storage, read> solid: array<u32>;
@group(0) @binding(2) var<storage, read> density_deviation: array<f32>;
@group(0) @binding(3) var<storage, read> velocity_x: array<f32>;
@group(0) @binding(4) var<storage, read> velocity_y: array<f32>;
@group(0) @binding(5) var<storage, read> velocity_z: array<f32>;
@group(0) @binding(6) var<storage, read_write> partials: array<Partial>;

var<workgroup> scratch: array<Partial, 256>;

fn not_finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) == 0x7f800000u;
}

fn neutral() -> Partial {
    return Partial(0.0, 0.0, 0.0, 0.0, -1.0, NONE, 3.0e38, NONE, NONE, 0u, 0u, 0u);
}

fn merge(a: Partial, b: Partial) -> Partial {
    var m = a;
    m.sum_drho = a.sum_drho + b.sum_drho;
    m.mx = a.mx + b.mx;
    m.my = a.my + b.my;
    m.mz = a.mz + b.mz;
    m.fluid = a.fluid + b.fluid;
    if b.max_speed > a.max_speed || (b.max_speed == a.max_speed && b.fastest < a.fastest) {
        m.max_speed = b.max_speed;
        m.fastest = b.fastest;
    }
    if b.min_rho < a.min_rho || (b.min_rho == a.min_rho && b.lowest < a.lowest) {
        m.min_rho = b.min_rho;
        m.lowest = b.lowest;
    }
    m.bad = min(a.bad, b.bad);
    return m;
}

// The partial of one cell (`neutral()` for a solid one or one past the lattice).
fn cell_partial(cell: u32) -> Partial {
    var p = neutral();
    if cell < gp.cells && solid[cell] == 0u {
        let drho = density_deviation[cell];
        let u = vec3<f32>(velocity_x[cell], velocity_y[cell], velocity_z[cell]);
        if not_finite(drho) || not_finite(u.x) || not_finite(u.y) || not_finite(u.z) {
            p.bad = cell;
        } else {
            let rho = gp.rho0 + drho;
            p.sum_drho = drho;
            p.mx = rho * u.x;
            p.my = rho * u.y;
            p.mz = rho * u.z;
            p.max_speed = length(u);
            p.fastest = cell;
            p.min_rho = rho;
            p.lowest = cell;
        }
        p.fluid = 1u;
    }
    return p;
}

@compute @workgroup_size(256)
fn guard_reduce(
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
) {
    let wg = wid.x + wid.y * groups.x;
    let first = wg * (256u * CELLS_PER_THREAD) + lid;
    var p = neutral();
    for (var k = 0u; k < CELLS_PER_THREAD; k = k + 1u) {
        p = merge(p, cell_partial(first + k * 256u));
    }
    scratch[lid] = p;
    workgroupBarrier();
    for (var half = 128u; half > 0u; half = half / 2u) {
        if lid < half {
            scratch[lid] = merge(scratch[lid], scratch[lid + half]);
        }
        workgroupBarrier();
    }
    if lid == 0u {
        partials[wg] = scratch[0];
    }
}
