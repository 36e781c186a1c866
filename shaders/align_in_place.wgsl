//! Exchanges the two slots of every pair of opposite directions between a cell and its neighbour,
//! which turns a swapped in-place lattice into an aligned one and back (see `Streaming::InPlace` in
//! src/fluid/gpu/buffers.rs). The host runs it before it reads or writes populations of a swapped
//! lattice, so that what it moves is always f*_i(x) at (x, i), as with two lattices.

{{COMMON}}

@group(0) @binding(0) var<uniform> params: Params;
{{LATTICE_BINDINGS}}

@compute @workgroup_size(WORKGROUP_SIZE)
fn align_in_place(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let cell = thread_index(gid, groups);
    let n = params.cells;
    if cell >= n {
        return;
    }
{{EXCHANGE}}
}
