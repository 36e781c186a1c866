//! Interpolated bounce-back (Bouzidi, Firdaouss and Lallemand 2001) with the moving-wall term on
//! every link, and the momentum-exchange force of each link (thesis eq. 32). GPU twin of
//! src/fluid/cpu/bounce_back_links.rs; see there for the formulas. Three entry points, all on the
//! post-collision lattice:
//! - `bounce_back_links`, the fixed links, in place: each reads fluid cells only and writes slot
//!   OPPOSITE[dir] of its fixed solid target, which no other link writes. A link whose cell a
//!   body now covers is skipped, one whose upstream cell is covered falls back to half-way.
//! - `reflect_moving_links` then `scatter_moving_links`, the moving links in two dispatches: every
//!   reflected population is computed before any is stored, since a moving link's target may be a
//!   fluid cell another link reads (a diagonal through a thin shell). They run after the fixed
//!   links, so a moving link that shadows a fixed one wins.

{{COMMON}}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> links: array<Link>;
@group(0) @binding(2) var<storage, read_write> forces: array<LinkForce>;
@group(0) @binding(3) var<storage, read> solid: array<u32>;
@group(0) @binding(4) var<uniform> moving: MovingParams;
@group(0) @binding(5) var<storage, read> moving_links: array<Link>;
@group(0) @binding(6) var<storage, read_write> moving_forces: array<LinkForce>;
@group(0) @binding(7) var<storage, read_write> reflected: array<f32>;
{{LATTICE_BINDINGS}}

{{DYNAMIC_ACCESS}}

// The reflected population of a link (x) and its momentum-exchange force (y, z, w).
fn reflect(link: Link, upstream_fluid: bool) -> vec4<f32> {
    let n = params.cells;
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
    var r: f32;
    if q < 0.5 {
        // Without a fluid upstream cell the q < 1/2 branch degrades to half-way bounce-back.
        var upstream = gi;
        var q_eff = 0.5;
        if upstream_fluid {
            upstream = population(i, link.upstream);
            q_eff = q;
        }
        r = 2.0 * q_eff * gi + (1.0 - 2.0 * q_eff) * upstream - 6.0 * w * rho * cu;
    } else {
        let gk = population(k, cell);
        r = gi / (2.0 * q) + (2.0 * q - 1.0) / (2.0 * q) * gk - 3.0 * w * rho * cu / q;
    }
    // The ambient term of eq. 32 is taken at the rest density, so it drops out of the deviations
    // (see the CPU twin for why the local density would remove the pressure drag).
    let m = gi + r;
    return vec4<f32>(r, m * ci.x, m * ci.y, m * ci.z);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn bounce_back_links(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let index = thread_index(gid, groups);
    if index >= params.link_count {
        return;
    }
    let link = links[index];
    if solid[link.cell] != 0u {
        forces[index] = LinkForce(0.0, 0.0, 0.0, 0.0);
        return;
    }
    let upstream_fluid = link.upstream != NO_UPSTREAM && solid[link.upstream] == 0u;
    let r = reflect(link, upstream_fluid);
    set_population(lattice_opposite(link.dir), link.target_cell, r.x);
    forces[index] = LinkForce(r.y, r.z, r.w, 0.0);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn reflect_moving_links(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let index = thread_index(gid, groups);
    if index >= moving.link_count {
        return;
    }
    let link = moving_links[index];
    let r = reflect(link, link.upstream != NO_UPSTREAM);
    reflected[index] = r.x;
    moving_forces[index] = LinkForce(r.y, r.z, r.w, 0.0);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn scatter_moving_links(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let index = thread_index(gid, groups);
    if index >= moving.link_count {
        return;
    }
    let link = moving_links[index];
    set_population(lattice_opposite(link.dir), link.target_cell, reflected[index]);
}
