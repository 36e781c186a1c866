//! Density deviation and velocity of every cell from the post-collision lattice, only when output
//! or coupling asks for them. GPU twin of src/fluid/cpu/update_fields.rs: collision added F to the
//! momentum, so the step's velocity is u = (sum_i c_i g_i* - F/2) / rho. Solid cells are computed
//! like the others and replaced by rest values on the host, which owns the solid mask.

{{COMMON}}

@group(0) @binding(0) var<uniform> params: Params;
{{LATTICE_BINDINGS}}
@group(0) @binding({{FIELD_BINDING}}) var<storage, read_write> density_deviation: array<f32>;
@group(0) @binding({{FIELD_BINDING_1}}) var<storage, read_write> velocity_x: array<f32>;
@group(0) @binding({{FIELD_BINDING_2}}) var<storage, read_write> velocity_y: array<f32>;
@group(0) @binding({{FIELD_BINDING_3}}) var<storage, read_write> velocity_z: array<f32>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn update_fields(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let cell = thread_index(gid, groups);
    if cell >= params.cells {
        return;
    }
    let n = params.cells;
{{LOAD_AT_CELL}}
{{MOMENTS}}
    let rho = params.rho0 + drho;
    density_deviation[cell] = drho;
    velocity_x[cell] = (jx - 0.5 * params.force.x) / rho;
    velocity_y[cell] = (jy - 0.5 * params.force.y) / rho;
    velocity_z[cell] = (jz - 0.5 * params.force.z) / rho;
}
