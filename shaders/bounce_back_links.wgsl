//! Interpolated bounce-back (Bouzidi, Firdaouss and Lallemand 2001) with the moving-wall term on
//! every link, and the momentum-exchange force of each link (thesis eq. 32). GPU twin of
//! src/fluid/cpu/bounce_back_links.rs; see there for the formulas. Runs in place on the
//! post-collision lattice: it reads fluid cells only and writes slot OPPOSITE[dir] of each link's
//! solid target, which no other link writes, so threads never race.

{{COMMON}}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> links: array<Link>;
@group(0) @binding(2) var<storage, read_write> forces: array<LinkForce>;
{{LATTICE_BINDINGS}}

{{DYNAMIC_ACCESS}}

@compute @workgroup_size({{WORKGROUP_SIZE}})
fn bounce_back_links(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let index = thread_index(gid, groups);
    if index >= params.link_count {
        return;
    }
    let n = params.cells;
    let link = links[index];
    let cell = link.cell;
    let i = link.dir;
    let k = lattice_opposite(i);
{{DRHO_AT_CELL}}
    let rho = params.rho0 + drho;
    let ci = lattice_velocity(i);
    let cu = ci.x * link.wall_velocity.x + ci.y * link.wall_velocity.y + ci.z * link.wall_velocity.z;
    let w = lattice_weight(i);
    let q = link.q;
    let gi = population(i, cell);
    var reflected: f32;
    if q < 0.5 {
        // Without a fluid upstream cell the q < 1/2 branch degrades to half-way bounce-back.
        var upstream = gi;
        var q_eff = 0.5;
        if link.upstream != NO_UPSTREAM {
            upstream = population(i, link.upstream);
            q_eff = q;
        }
        reflected = 2.0 * q_eff * gi + (1.0 - 2.0 * q_eff) * upstream - 6.0 * w * rho * cu;
    } else {
        let gk = population(k, cell);
        reflected = gi / (2.0 * q) + (2.0 * q - 1.0) / (2.0 * q) * gk - 3.0 * w * rho * cu / q;
    }
    set_population(k, link.target_cell, reflected);
    // The ambient term of eq. 32 is taken at the rest density, so it drops out of the deviations
    // (see the CPU twin for why the local density would remove the pressure drag).
    let m = gi + reflected;
    forces[index] = LinkForce(m * ci.x, m * ci.y, m * ci.z, 0.0);
}
