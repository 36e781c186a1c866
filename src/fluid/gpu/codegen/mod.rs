//! The shader generator: fills the WGSL templates in shaders/ with code written out for each of
//! the 19 D3Q19 directions, taken from `crate::lattice` (the single source of the constants).
//!
//! Why generate: lavapipe (and other software adapters) neither unroll `for q in 0..19` loops nor
//! keep private arrays in registers; the same kernel ran 25 times faster with the directions written
//! out (DESIGN.md). The templates hold the structure of each kernel (bindings, indexing, the
//! physics formulas that do not depend on the direction); this module writes only the per-direction
//! lines, from one place, so that no lattice constant is ever copied into shaders/ by hand.
//! It builds strings and nothing else: no wgpu, no device. `tests/gpu_shaders_validate.rs` parses and
//! validates every variant with naga.

use super::buffers::{HALF_SCALE, PopulationLayout, Storage, Streaming};
use crate::fluid::NO_UPSTREAM;
use crate::lattice::{C, OPPOSITE, Q, W};
use std::fmt::Write;

mod operators;
use operators::{
    collide_ladd, collide_mrt, collide_two_rate, moments, noise_functions, thermal_noise,
};

/// Threads per workgroup of every kernel but stream-collide, whose size is chosen per adapter
/// (`workgroup.rs`).
pub const WORKGROUP_SIZE: u32 = 64;

const COMMON: &str = include_str!("../../../../shaders/common.wgsl");
const STREAM_COLLIDE: &str = include_str!("../../../../shaders/stream_collide.wgsl");
const BOUNCE_BACK_LINKS: &str = include_str!("../../../../shaders/bounce_back_links.wgsl");
const UPDATE_FIELDS: &str = include_str!("../../../../shaders/update_fields.wgsl");
const UPDATE_MOVING_NODES: &str = include_str!("../../../../shaders/update_moving_nodes.wgsl");
const ALIGN_IN_PLACE: &str = include_str!("../../../../shaders/align_in_place.wgsl");

/// Where a lattice holds the post-collision population f*_i(x) (see [`Streaming::InPlace`]).
/// A two-lattice run is always aligned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Arrangement {
    /// At (x, i).
    Aligned,
    /// At (x + c_i, opposite(i)), after an odd number of in-place steps.
    Swapped,
}

impl Arrangement {
    /// Both, aligned first: the arrangement a lattice is in before the steps of even and of odd
    /// index.
    pub const BOTH: [Arrangement; 2] = [Arrangement::Aligned, Arrangement::Swapped];
}

/// Which collision body the stream-collide pipeline is specialised for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OperatorKind {
    /// BGK or TRT: rates `omega_plus`, `omega_minus` of the uniform.
    TwoRate,
    /// The Ladd operator: eigenvalues `lambda_shear`, `lambda_bulk` of the uniform.
    Ladd,
    /// MRT with the d'Humieres et al. (2002) basis: rates `mrt_s_*` of the uniform.
    Mrt,
}

/// The WGSL source of `stream_collide` for a population layout and an operator, with thermal
/// noise added after the collision when `thermal` (twin of `fluctuations::add_noise`; the
/// uniform's `noise_kt` and `noise_key` set it).
///
/// With two lattices it pulls from `src` into `dst` (`arrangement` is then aligned); in place it
/// reads and writes the one lattice's slots of f_i(x) and f*_i(x) for the `arrangement` the
/// lattice is in before the step (see [`Streaming::InPlace`]).
pub fn stream_collide(
    layout: &PopulationLayout,
    op: OperatorKind,
    thermal: bool,
    workgroup: u32,
    arrangement: Arrangement,
) -> String {
    let s = layout.buffers as u32;
    let in_place = layout.streaming == Streaming::InPlace;
    assert!(
        in_place || arrangement == Arrangement::Aligned,
        "a two-lattice step reads an aligned lattice"
    );
    // (direction, cell) of the slot f_i(x) is read from and of the one f*_i(x) is stored to.
    let slots = |i: usize| -> ((usize, String), (usize, String)) {
        let o = OPPOSITE[i];
        match (in_place, arrangement) {
            (false, _) => ((i, shifted_cell(i, -1, "", "nx", "ny")), (i, "cell".into())),
            (true, Arrangement::Aligned) => (
                (i, shifted_cell(i, -1, "", "nx", "ny")),
                (o, shifted_cell(i, 1, "", "nx", "ny")),
            ),
            (true, Arrangement::Swapped) => ((o, "cell".into()), (i, "cell".into())),
        }
    };
    let (src, dst) = if in_place {
        ("lattice", "lattice")
    } else {
        ("src", "dst")
    };
    let mut pull = String::new();
    for i in 0..Q {
        let ((d, from), _) = slots(i);
        writeln!(pull, "    let g{i} = {};", access(layout, src, d, &from))
            .expect("write to String");
    }
    let mut collide = match op {
        OperatorKind::TwoRate => collide_two_rate(),
        OperatorKind::Ladd => collide_ladd(),
        OperatorKind::Mrt => collide_mrt(),
    };
    let noise_functions = if thermal {
        collide.push_str(&thermal_noise(op));
        noise_functions()
    } else {
        String::new()
    };
    // With noise the stored values are the thermalised t_i, otherwise the collided h_i.
    let stored = if thermal { "t" } else { "h" };
    let mut store = String::new();
    for i in 0..Q {
        let (_, (d, to)) = slots(i);
        let value = format!("{stored}{i}");
        writeln!(store, "    {}", store_to(layout, dst, d, &to, &value)).expect("write to String");
    }
    let (src_bindings, dst_bindings) = if in_place {
        (bindings(layout, "lattice", 2, "read_write"), String::new())
    } else {
        (
            bindings(layout, "src", 2, "read"),
            bindings(layout, "dst", 2 + s, "read_write"),
        )
    };
    with_storage(
        layout,
        fill(
            STREAM_COLLIDE,
            &[
                ("COMMON", common(workgroup)),
                ("SRC_BINDINGS", src_bindings),
                ("DST_BINDINGS", dst_bindings),
                ("NOISE_FUNCTIONS", noise_functions),
                ("PULL", pull),
                ("COLLIDE", collide),
                ("STORE", store),
            ],
        ),
    )
}

/// The index of cell (`{p}x`, `{p}y`, `{p}z`) + `sign` c_i, from the wrapped neighbour
/// coordinates [`coordinates`] declares with prefix `p`; `nx` and `ny` name the grid's sizes.
fn shifted_cell(i: usize, sign: i32, p: &str, nx: &str, ny: &str) -> String {
    let pick = |v: i32, a: &str| match v * sign {
        1 => format!("{p}{a}p"),
        -1 => format!("{p}{a}m"),
        _ => format!("{p}{a}"),
    };
    let c = C[i];
    format!(
        "({} + {nx} * ({} + {ny} * {}))",
        pick(c[0], "x"),
        pick(c[1], "y"),
        pick(c[2], "z")
    )
}

/// `let {p}x = ...;` and the wrapped neighbour coordinates `{p}xm`, `{p}xp`, ... of `cell`.
fn coordinates(cell: &str, p: &str) -> String {
    let mut s = format!(
        "    let {p}x = {cell} % grid_nx;\n    let {p}yz = {cell} / grid_nx;\n    \
         let {p}y = {p}yz % grid_ny;\n    let {p}z = {p}yz / grid_ny;\n"
    );
    for (a, n) in [("x", "grid_nx"), ("y", "grid_ny"), ("z", "grid_nz")] {
        writeln!(
            s,
            "    let {p}{a}m = select({p}{a} - 1u, {n} - 1u, {p}{a} == 0u);\n    \
             let {p}{a}p = select({p}{a} + 1u, 0u, {p}{a} + 1u == {n});"
        )
        .expect("write");
    }
    s
}

/// The declarations the slot expressions of [`slot_of`] need for `cell` (none when aligned).
fn slot_setup(arrangement: Arrangement, cell: &str) -> String {
    match arrangement {
        Arrangement::Aligned => String::new(),
        Arrangement::Swapped => coordinates(cell, "s_"),
    }
}

/// (direction, cell) of the slot holding f*_i(`cell`) in a lattice of `arrangement`.
fn slot_of(arrangement: Arrangement, i: usize, cell: &str) -> (usize, String) {
    match arrangement {
        Arrangement::Aligned => (i, cell.to_string()),
        Arrangement::Swapped => (OPPOSITE[i], shifted_cell(i, 1, "s_", "grid_nx", "grid_ny")),
    }
}

/// `population(i, cell)` and `set_population(i, cell, value)`, f*_i(cell), for a direction known
/// only at run time, over the layout's population buffers named `lattice` in `arrangement`.
fn dynamic_access(layout: &PopulationLayout, arrangement: Arrangement) -> String {
    let setup = slot_setup(arrangement, "cell");
    let mut dynamic = format!(
        "// Population i of a cell for a direction known only at run time.\n\
         fn population(i: u32, cell: u32) -> f32 {{\n    let n = params.cells;\n{setup}    \
         switch i {{\n"
    );
    for i in 0..Q {
        let (d, at) = slot_of(arrangement, i, "cell");
        writeln!(
            dynamic,
            "        case {i}u: {{ return {}; }}",
            access(layout, "lattice", d, &at)
        )
        .expect("write");
    }
    dynamic.push_str("        default: { return 0.0; }\n    }\n}\n\n");
    write!(
        dynamic,
        "fn set_population(i: u32, cell: u32, value: f32) {{\n    let n = params.cells;\n\
         {setup}    switch i {{\n"
    )
    .expect("write");
    for i in 0..Q {
        let (d, at) = slot_of(arrangement, i, "cell");
        writeln!(
            dynamic,
            "        case {i}u: {{ {} }}",
            store_to(layout, "lattice", d, &at, "value")
        )
        .expect("write");
    }
    dynamic.push_str("        default: {}\n    }\n}\n");
    dynamic
}

/// `let g0 = ...; ... let g18 = ...;`: f*_i of `cell` in the buffers named `lattice`.
fn load_at_cell(layout: &PopulationLayout, arrangement: Arrangement) -> String {
    let mut load = slot_setup(arrangement, "cell");
    for i in 0..Q {
        let (d, at) = slot_of(arrangement, i, "cell");
        writeln!(
            load,
            "    let g{i} = {};",
            access(layout, "lattice", d, &at)
        )
        .expect("write to String");
    }
    load
}

/// `let drho = g_0 + ... + g_18` at `cell`.
fn drho_at_cell(layout: &PopulationLayout, arrangement: Arrangement) -> String {
    let terms: Vec<String> = (0..Q)
        .map(|i| {
            let (d, at) = slot_of(arrangement, i, "cell");
            access(layout, "lattice", d, &at)
        })
        .collect();
    format!(
        "{}    let drho = {};\n",
        slot_setup(arrangement, "cell"),
        terms.join(" + ")
    )
}

/// The WGSL source of `bounce_back_links` (the fixed links and the two phases of the moving
/// links) for a population layout.
pub fn bounce_back_links(layout: &PopulationLayout, arrangement: Arrangement) -> String {
    with_storage(
        layout,
        fill(
            BOUNCE_BACK_LINKS,
            &[
                ("COMMON", common(WORKGROUP_SIZE)),
                (
                    "LATTICE_BINDINGS",
                    bindings(layout, "lattice", binding::LINK_LATTICE, "read_write"),
                ),
                ("DYNAMIC_ACCESS", dynamic_access(layout, arrangement)),
                ("DRHO_AT_CELL", drho_at_cell(layout, arrangement)),
            ],
        ),
    )
}

/// The WGSL source of `update_moving_nodes` and `apply_node_flags` for a population layout.
pub fn update_moving_nodes(layout: &PopulationLayout, arrangement: Arrangement) -> String {
    let load = load_at_cell(layout, arrangement);
    let pick = |v: i32, m: &str, p: &str, o: &str| match v {
        1 => p.to_string(),
        -1 => m.to_string(),
        _ => o.to_string(),
    };
    let mut neighbours = String::new();
    for c in C.iter().skip(1) {
        writeln!(
            neighbours,
            "    {{\n        let nb = {} + grid_nx * ({} + grid_ny * {});\n        \
             if solid[nb] == 0u {{\n            sum += drho_of(nb);\n            count += 1u;\n        }}\n    }}",
            pick(c[0], "xm", "xp", "x"),
            pick(c[1], "ym", "yp", "y"),
            pick(c[2], "zm", "zp", "z")
        )
        .expect("write");
    }
    let mut store = String::new();
    for i in 0..Q {
        let cu = dot_c(i, ["ux", "uy", "uz"]);
        writeln!(
            store,
            "    set_population({i}u, cell, {} * (drho + rho * (3.0 * {cu} + 4.5 * {cu} * {cu} - 1.5 * uu)));",
            f32_lit(W[i])
        )
        .expect("write");
    }
    with_storage(
        layout,
        fill(
            UPDATE_MOVING_NODES,
            &[
                ("COMMON", common(WORKGROUP_SIZE)),
                (
                    "LATTICE_BINDINGS",
                    bindings(layout, "lattice", binding::NODES_LATTICE, "read_write"),
                ),
                ("DYNAMIC_ACCESS", dynamic_access(layout, arrangement)),
                ("DRHO_AT_CELL", drho_at_cell(layout, arrangement)),
                ("LOAD_AT_CELL", load),
                ("MOMENTS", moments()),
                ("NEIGHBOUR_DENSITIES", neighbours),
                ("STORE_EQUILIBRIUM", store),
            ],
        ),
    )
}

/// The WGSL source of `update_fields` for a population layout.
pub fn update_fields(layout: &PopulationLayout, arrangement: Arrangement) -> String {
    let s = layout.buffers as u32;
    let load = load_at_cell(layout, arrangement);
    let first_field = 1 + s;
    with_storage(
        layout,
        fill(
            UPDATE_FIELDS,
            &[
                ("COMMON", common(WORKGROUP_SIZE)),
                ("LATTICE_BINDINGS", bindings(layout, "lattice", 1, "read")),
                ("FIELD_BINDING", first_field.to_string()),
                ("FIELD_BINDING_1", (first_field + 1).to_string()),
                ("FIELD_BINDING_2", (first_field + 2).to_string()),
                ("FIELD_BINDING_3", (first_field + 3).to_string()),
                ("LOAD_AT_CELL", load),
                ("MOMENTS", moments()),
            ],
        ),
    )
}

/// The WGSL source of `align_in_place`, which turns a swapped in-place lattice into an aligned one
/// (or back: the exchange is its own inverse). The slots (x, i) and (x + c_i, opposite(i)) of a
/// direction i of the lower half of each pair hold f*_i(x) and f*_opposite(i)(x + c_i) when
/// aligned and the two the other way round when swapped; every such pair is one cell's and one
/// direction's, so each thread exchanges nine pairs that no other thread touches. Solid cells are
/// exchanged too: the stored bits move, unchanged, whatever they hold.
pub fn align_in_place(layout: &PopulationLayout) -> String {
    let mut exchange = coordinates("cell", "s_");
    for i in 0..Q {
        let o = OPPOSITE[i];
        if o <= i {
            continue;
        }
        let here = element(layout, "lattice", i, "cell");
        let there = element(
            layout,
            "lattice",
            o,
            &shifted_cell(i, 1, "s_", "grid_nx", "grid_ny"),
        );
        writeln!(
            exchange,
            "    {{\n        let t = {here};\n        {here} = {there};\n        {there} = t;\n    }}"
        )
        .expect("write");
    }
    with_storage(
        layout,
        fill(
            ALIGN_IN_PLACE,
            &[
                ("COMMON", common(WORKGROUP_SIZE)),
                (
                    "LATTICE_BINDINGS",
                    bindings(layout, "lattice", binding::FIELDS_LATTICE, "read_write"),
                ),
                ("EXCHANGE", exchange),
            ],
        ),
    )
}

/// Binding numbers used by each kernel, for the host's bind groups; keep in sync with the
/// `@binding` declarations of the templates in shaders/.
pub mod binding {
    pub const PARAMS: u32 = 0;
    pub const STREAM_SOLID: u32 = 1;
    pub const STREAM_SRC: u32 = 2;
    pub const LINKS: u32 = 1;
    pub const LINK_FORCES: u32 = 2;
    pub const LINK_SOLID: u32 = 3;
    pub const MOVING_PARAMS: u32 = 4;
    pub const MOVING_LINKS: u32 = 5;
    pub const MOVING_FORCES: u32 = 6;
    pub const REFLECTED: u32 = 7;
    pub const LINK_LATTICE: u32 = 8;
    pub const NODES_MOVING_PARAMS: u32 = 1;
    pub const NODE_CHANGES: u32 = 2;
    pub const NODE_EXCHANGE: u32 = 3;
    pub const NODES_SOLID: u32 = 4;
    pub const NODES_LATTICE: u32 = 5;
    pub const FIELDS_LATTICE: u32 = 1;
}

/// The declarations every kernel shares, for a kernel of `workgroup` threads per workgroup.
fn common(workgroup: u32) -> String {
    fill(
        COMMON,
        &[
            ("NO_UPSTREAM", NO_UPSTREAM.to_string()),
            ("COVERED", crate::fluid::COVERED.to_string()),
            ("WORKGROUP_SIZE", workgroup.to_string()),
            ("LATTICE_FUNCTIONS", lattice_functions()),
        ],
    )
}

/// Replaces every `{{KEY}}` of a template. A placeholder without a value, or a value without a
/// placeholder, is a bug of this module and panics (the naga test exercises every template).
fn fill(template: &str, subs: &[(&str, String)]) -> String {
    let mut out = template.to_string();
    for (key, value) in subs {
        let marker = format!("{{{{{key}}}}}");
        assert!(
            out.contains(&marker),
            "template has no placeholder {marker}"
        );
        out = out.replace(&marker, value);
    }
    if let Some(pos) = out.find("{{") {
        let end = out[pos..].find("}}").map_or(out.len(), |e| pos + e + 2);
        panic!("placeholder {} was left unfilled", &out[pos..end]);
    }
    out
}

/// One storage binding declaration per population buffer.
fn bindings(layout: &PopulationLayout, name: &str, first: u32, access: &str) -> String {
    let ty = match layout.storage {
        Storage::F32 => "f32",
        Storage::F16 => "f16",
    };
    let mut s = String::new();
    for b in 0..layout.buffers as u32 {
        writeln!(
            s,
            "@group(0) @binding({}) var<storage, {access}> {name}{b}: array<{ty}>;",
            first + b
        )
        .expect("write");
    }
    s
}

/// The stored element of population `i` at `cell` (a WGSL lvalue; `n` is the cell count).
fn element(layout: &PopulationLayout, name: &str, i: usize, cell: &str) -> String {
    let (b, o) = layout.slot(i);
    if o == 0 {
        format!("{name}{b}[{cell}]")
    } else {
        format!("{name}{b}[{o}u * n + {cell}]")
    }
}

/// Population `i` at `cell` as an f32 deviation (a WGSL expression).
fn access(layout: &PopulationLayout, name: &str, i: usize, cell: &str) -> String {
    let e = element(layout, name, i, cell);
    match layout.storage {
        Storage::F32 => e,
        Storage::F16 => format!("(f32({e}) * {})", f32_lit(1.0 / HALF_SCALE)),
    }
}

/// The statement storing the f32 deviation `value` as population `i` at `cell`.
fn store_to(layout: &PopulationLayout, name: &str, i: usize, cell: &str, value: &str) -> String {
    let e = element(layout, name, i, cell);
    match layout.storage {
        Storage::F32 => format!("{e} = {value};"),
        Storage::F16 => format!("{e} = f16({value} * {});", f32_lit(HALF_SCALE)),
    }
}

/// The module source with the `enable f16;` directive its f16 bindings need, first.
fn with_storage(layout: &PopulationLayout, source: String) -> String {
    match layout.storage {
        Storage::F32 => source,
        Storage::F16 => format!("enable f16;\n\n{source}"),
    }
}

/// An f32 literal that parses back to exactly `x as f32`.
fn f32_lit(x: f64) -> String {
    format!("{:?}f", x as f32)
}

/// `sum_i s_i g_i` written out, for integer coefficients in {-1, 0, 1}.
fn signed_sum(coef: impl Fn(usize) -> i32, var: &str) -> String {
    let mut s = String::new();
    for i in 0..Q {
        match coef(i) {
            0 => {}
            1 if s.is_empty() => write!(s, "{var}{i}").expect("write"),
            1 => write!(s, " + {var}{i}").expect("write"),
            -1 if s.is_empty() => write!(s, "-{var}{i}").expect("write"),
            -1 => write!(s, " - {var}{i}").expect("write"),
            other => panic!("coefficient {other} is not a D3Q19 velocity component"),
        }
    }
    if s.is_empty() { "0.0".into() } else { s }
}

/// c_i . (vx, vy, vz) written out for direction i.
fn dot_c(i: usize, v: [&str; 3]) -> String {
    let mut s = String::new();
    for a in 0..3 {
        match C[i][a] {
            0 => {}
            1 if s.is_empty() => s.push_str(v[a]),
            1 => write!(s, " + {}", v[a]).expect("write"),
            -1 if s.is_empty() => write!(s, "-{}", v[a]).expect("write"),
            -1 => write!(s, " - {}", v[a]).expect("write"),
            _ => unreachable!("D3Q19 components are -1, 0 or 1"),
        }
    }
    if s.is_empty() {
        "0.0".into()
    } else {
        format!("({s})")
    }
}

/// Switch functions giving c_i, w_i and `OPPOSITE[i]` for a run-time direction.
fn lattice_functions() -> String {
    let mut s = String::from(
        "// Generated from src/lattice.rs.\nfn lattice_velocity(i: u32) -> vec3<f32> {\n    switch i {\n",
    );
    for (i, c) in C.iter().enumerate() {
        writeln!(
            s,
            "        case {i}u: {{ return vec3<f32>({}.0, {}.0, {}.0); }}",
            c[0], c[1], c[2]
        )
        .expect("write");
    }
    s.push_str("        default: { return vec3<f32>(0.0); }\n    }\n}\n\nfn lattice_weight(i: u32) -> f32 {\n    switch i {\n");
    for (i, w) in W.iter().enumerate() {
        writeln!(s, "        case {i}u: {{ return {}; }}", f32_lit(*w)).expect("write");
    }
    s.push_str("        default: { return 0.0; }\n    }\n}\n\nfn lattice_opposite(i: u32) -> u32 {\n    switch i {\n");
    for (i, o) in OPPOSITE.iter().enumerate() {
        writeln!(s, "        case {i}u: {{ return {o}u; }}").expect("write");
    }
    s.push_str("        default: { return 0u; }\n    }\n}\n");
    s
}
