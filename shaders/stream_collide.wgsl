//! Fused pull-stream and collide of every fluid cell, from lattice `src` into lattice `dst`.
//! GPU twin of src/fluid/cpu/stream_collide.rs (streaming) and src/fluid/cpu/collide.rs (the
//! operator). Solid cells are left untouched. The 19 directions are written out by the generator
//! (lavapipe does not unroll loops); the operator body is specialised per pipeline.

{{COMMON}}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> solid: array<u32>;
{{SRC_BINDINGS}}
{{DST_BINDINGS}}

{{NOISE_FUNCTIONS}}

@compute @workgroup_size(WORKGROUP_SIZE)
fn stream_collide(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let nx = grid_nx;
    let ny = grid_ny;
    let nz = grid_nz;
    let n = nx * ny * nz;
    let cell = thread_index(gid, groups);
    if cell >= n {
        return;
    }
    if solid[cell] != 0u {
        return;
    }
    let x = cell % nx;
    let yz = cell / nx;
    let y = yz % ny;
    let z = yz / ny;
    // Neighbour coordinates, wrapped periodically (walls are solid layers, never wrapped through).
    let xm = select(x - 1u, nx - 1u, x == 0u);
    let xp = select(x + 1u, 0u, x + 1u == nx);
    let ym = select(y - 1u, ny - 1u, y == 0u);
    let yp = select(y + 1u, 0u, y + 1u == ny);
    let zm = select(z - 1u, nz - 1u, z == 0u);
    let zp = select(z + 1u, 0u, z + 1u == nz);

    // Pull: g_i(x) = g_i*(x - c_i).
{{PULL}}

    let rho0 = params.rho0;
    let fx = params.force.x;
    let fy = params.force.y;
    let fz = params.force.z;
{{COLLIDE}}

{{STORE}}
}
