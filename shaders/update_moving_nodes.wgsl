//! The cells a moving body covered or uncovered since the last step leave or rejoin the fluid.
//! GPU twin of src/fluid/cpu/update_moving_nodes.rs; see there for the rules. Two entry points,
//! run before the links on the post-collision lattice of the last step:
//! - `update_moving_nodes`, with the mask as it was: a covered cell reports the mass and momentum
//!   of its fluid; an uncovered one is refilled with the equilibrium at the body's velocity and the
//!   mean density of its neighbours that were fluid, and reports minus what was stored. It reads
//!   only cells that were fluid and writes only cells that were solid, so threads never race;
//! - `apply_node_flags`, afterwards: the mask of every changed cell flips.

{{COMMON}}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<uniform> moving: MovingParams;
@group(0) @binding(2) var<storage, read> changes: array<NodeChange>;
@group(0) @binding(3) var<storage, read_write> exchange: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> solid: array<u32>;
{{LATTICE_BINDINGS}}

{{DYNAMIC_ACCESS}}

// Density deviation of a cell.
fn drho_of(cell: u32) -> f32 {
    let n = params.cells;
{{DRHO_AT_CELL}}
    return drho;
}

// Momentum (x, y, z) and mass (w) of a cell's populations.
fn moments_of(cell: u32) -> vec4<f32> {
    let n = params.cells;
{{LOAD_AT_CELL}}
{{MOMENTS}}
    return vec4<f32>(jx, jy, jz, params.rho0 + drho);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn update_moving_nodes(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let index = thread_index(gid, groups);
    if index >= moving.change_count {
        return;
    }
    let change = changes[index];
    let cell = change.cell;
    if change.kind == COVERED {
        exchange[index] = moments_of(cell);
        return;
    }
    let x = cell % grid_nx;
    let yz = cell / grid_nx;
    let y = yz % grid_ny;
    let z = yz / grid_ny;
    let xm = select(x - 1u, grid_nx - 1u, x == 0u);
    let xp = select(x + 1u, 0u, x + 1u == grid_nx);
    let ym = select(y - 1u, grid_ny - 1u, y == 0u);
    let yp = select(y + 1u, 0u, y + 1u == grid_ny);
    let zm = select(z - 1u, grid_nz - 1u, z == 0u);
    let zp = select(z + 1u, 0u, z + 1u == grid_nz);
    var sum = 0.0;
    var count = 0u;
{{NEIGHBOUR_DENSITIES}}
    var drho = 0.0;
    if count > 0u {
        drho = sum / f32(count);
    }
    let rho = params.rho0 + drho;
    let ux = change.velocity.x;
    let uy = change.velocity.y;
    let uz = change.velocity.z;
    let uu = ux * ux + uy * uy + uz * uz;
{{STORE_EQUILIBRIUM}}
    exchange[index] = -moments_of(cell);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn apply_node_flags(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let index = thread_index(gid, groups);
    if index >= moving.change_count {
        return;
    }
    let change = changes[index];
    solid[change.cell] = select(0u, 1u, change.kind == COVERED);
}
