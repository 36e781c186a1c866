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
use crate::fluid::{NO_UPSTREAM, fluctuations};
use crate::lattice::{C, MOMENTS, MRT_BASIS, MRT_NORMS, MRT_ODD, OPPOSITE, Q, W};
use std::fmt::Write;

/// Threads per workgroup of every kernel but stream-collide, whose size is chosen per adapter
/// (`workgroup.rs`).
pub const WORKGROUP_SIZE: u32 = 64;

const COMMON: &str = include_str!("../../../shaders/common.wgsl");
const STREAM_COLLIDE: &str = include_str!("../../../shaders/stream_collide.wgsl");
const BOUNCE_BACK_LINKS: &str = include_str!("../../../shaders/bounce_back_links.wgsl");
const UPDATE_FIELDS: &str = include_str!("../../../shaders/update_fields.wgsl");
const UPDATE_MOVING_NODES: &str = include_str!("../../../shaders/update_moving_nodes.wgsl");
const ALIGN_IN_PLACE: &str = include_str!("../../../shaders/align_in_place.wgsl");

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

/// drho and j of `g0..g18` (twin of `collide::moments`).
fn moments() -> String {
    let mut s = String::new();
    writeln!(s, "    let drho = {};", signed_sum(|_| 1, "g")).expect("write");
    for (a, name) in ["jx", "jy", "jz"].iter().enumerate() {
        writeln!(s, "    let {name} = {};", signed_sum(|i| C[i][a], "g")).expect("write");
    }
    s
}

/// Guo-forced velocity and the products both operators use.
fn velocity_block() -> String {
    "    let rho = rho0 + drho;\n\
     \x20   let ux = (jx + 0.5 * fx) / rho;\n\
     \x20   let uy = (jy + 0.5 * fy) / rho;\n\
     \x20   let uz = (jz + 0.5 * fz) / rho;\n"
        .into()
}

/// BGK / TRT with the Guo force (twin of `collide::collide_two_rate`), pair by pair
/// (`(i, OPPOSITE[i])`).
fn collide_two_rate() -> String {
    let mut s = moments();
    s.push_str(&velocity_block());
    s.push_str(
        "    let uu = ux * ux + uy * uy + uz * uz;\n\
         \x20   let uf = ux * fx + uy * fy + uz * fz;\n\
         \x20   let wp = params.omega_plus;\n\
         \x20   let wm = params.omega_minus;\n\
         \x20   let fp = 1.0 - 0.5 * wp;\n\
         \x20   let fm = 1.0 - 0.5 * wm;\n",
    );
    let w0 = f32_lit(W[0]);
    writeln!(
        s,
        "    let h0 = g0 - wp * (g0 - {w0} * (drho + rho * (-1.5 * uu))) + fp * {w0} * (-3.0 * uf);"
    )
    .expect("write");
    let mut i = 1;
    while i < Q {
        let o = OPPOSITE[i];
        assert_eq!(
            o,
            i + 1,
            "the generator pairs each direction with the next one"
        );
        let w = f32_lit(W[i]);
        writeln!(
            s,
            "    {{\n\
             \x20       let cu = {cu};\n\
             \x20       let cf = {cf};\n\
             \x20       let gp = 0.5 * (g{i} + g{o});\n\
             \x20       let gm = 0.5 * (g{i} - g{o});\n\
             \x20       let ep = {w} * (drho + rho * (4.5 * cu * cu - 1.5 * uu));\n\
             \x20       let em = {w} * rho * 3.0 * cu;\n\
             \x20       let even = -wp * (gp - ep) + fp * {w} * (-3.0 * uf + 9.0 * cu * cf);\n\
             \x20       let odd = -wm * (gm - em) + fm * {w} * 3.0 * cf;\n\
             \x20       h{i} = g{i} + even + odd;\n\
             \x20       h{o} = g{o} + even - odd;\n\
             \x20   }}",
            cu = dot_c(i, ["ux", "uy", "uz"]),
            cf = dot_c(i, ["fx", "fy", "fz"]),
        )
        .expect("write");
        i += 2;
    }
    declare_outputs(s)
}

/// The hash and the unit draw of the thermal noise (twins of `fluctuations::hash32` and
/// `fluctuations::unit_draw`).
fn noise_functions() -> String {
    format!(
        "fn hash32(v: u32) -> u32 {{\n\
         \x20   var x = v;\n\
         \x20   x = x ^ (x >> 16u);\n\
         \x20   x = x * 0x7feb352du;\n\
         \x20   x = x ^ (x >> 15u);\n\
         \x20   x = x * 0x846ca68bu;\n\
         \x20   x = x ^ (x >> 16u);\n\
         \x20   return x;\n\
         }}\n\n\
         // (2k + 1) / 2^24 - 1/2 with k the top 23 bits (exact in f32), times sqrt(12).\n\
         fn unit_draw(r: u32) -> f32 {{\n\
         \x20   return ((f32(r >> 9u) * 2.0 + 1.0) / 16777216.0 - 0.5) * {scale};\n\
         }}\n",
        scale = f32_lit(fluctuations::UNIFORM_SCALE)
    )
}

/// `t0..t18`: the collided `h0..h18` with the thermal noise of the cell added (twin of
/// `fluctuations::add_noise`), with the cell's pre-collision density deviation `drho`.
fn thermal_noise(op: OperatorKind) -> String {
    let sw = |i: usize| f32_lit(W[i].sqrt());
    let mut s = String::from("    // Thermal noise (fluctuations.rs).\n");
    writeln!(
        s,
        "    let noise_base = hash32(params.noise_key ^ hash32(cell));"
    )
    .expect("write");
    for i in 0..Q {
        writeln!(
            s,
            "    let z{i} = unit_draw(hash32(noise_base + {}u));",
            (i as u32 + 1).wrapping_mul(fluctuations::DIRECTION_STRIDE)
        )
        .expect("write");
    }
    let weighted_sum = |coef: &dyn Fn(usize) -> f64| {
        let terms: Vec<String> = (0..Q)
            .filter(|&i| coef(i) != 0.0)
            .map(|i| format!("{} * z{i}", f32_lit(W[i].sqrt() * coef(i))))
            .collect();
        terms.join(" + ")
    };
    writeln!(s, "    let s0 = {};", weighted_sum(&|_| 1.0)).expect("write");
    for (a, name) in ["s1x", "s1y", "s1z"].iter().enumerate() {
        writeln!(s, "    let {name} = {};", weighted_sum(&|i| C[i][a] as f64)).expect("write");
    }
    writeln!(
        s,
        "    let amp = sqrt(3.0 * (rho0 + drho) * params.noise_kt);"
    )
    .expect("write");
    // 3 sqrt(w_i) c_i . s1, the momentum part of direction i.
    let momentum = |i: usize| -> String {
        let d = dot_c(i, ["s1x", "s1y", "s1z"]);
        format!("3.0 * {} * {d}", sw(i))
    };
    match op {
        OperatorKind::TwoRate => {
            s.push_str(
                "    let a_even = sqrt(max(params.omega_plus * (2.0 - params.omega_plus), 0.0));\n\
                 \x20   let a_odd = sqrt(max(params.omega_minus * (2.0 - params.omega_minus), 0.0));\n",
            );
            writeln!(
                s,
                "    let t0 = h0 + amp * {w} * (a_even * (z0 - {w} * s0));",
                w = sw(0)
            )
            .expect("write");
            let mut i = 1;
            while i < Q {
                let o = OPPOSITE[i];
                writeln!(
                    s,
                    "    let pe{i} = 0.5 * (z{i} + z{o}) - {w} * s0;\n\
                     \x20   let po{i} = 0.5 * (z{i} - z{o}) - {m};\n\
                     \x20   let t{i} = h{i} + amp * {w} * (a_even * pe{i} + a_odd * po{i});\n\
                     \x20   let t{o} = h{o} + amp * {w} * (a_even * pe{i} - a_odd * po{i});",
                    w = sw(i),
                    m = momentum(i),
                )
                .expect("write");
                i += 2;
            }
        }
        OperatorKind::Ladd => {
            s.push_str(
                "    let a_shear = sqrt(max(-params.lambda_shear * (2.0 + params.lambda_shear), 0.0));\n\
                 \x20   let a_bulk = sqrt(max(-params.lambda_bulk * (2.0 + params.lambda_bulk), 0.0));\n",
            );
            let pairs = [(0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (0, 2)];
            let hab = |i: usize, (a, b): (usize, usize)| {
                (C[i][a] * C[i][b]) as f64 - if a == b { 1.0 / 3.0 } else { 0.0 }
            };
            for (k, p) in pairs.iter().enumerate() {
                writeln!(s, "    let s2_{k} = {};", weighted_sum(&|i| hab(i, *p))).expect("write");
            }
            s.push_str("    let s2_trace = s2_0 + s2_1 + s2_2;\n");
            for i in 0..Q {
                let terms: Vec<String> = pairs
                    .iter()
                    .enumerate()
                    .filter(|(_, p)| hab(i, **p) != 0.0)
                    .map(|(k, p)| {
                        let m = if p.0 == p.1 { 1.0 } else { 2.0 };
                        format!("{} * s2_{k}", f32_lit(m * hab(i, *p)))
                    })
                    .collect();
                let c2 = (C[i][0] * C[i][0] + C[i][1] * C[i][1] + C[i][2] * C[i][2]) as f64;
                writeln!(
                    s,
                    "    let stress{i} = {w} * 4.5 * ({h});\n\
                     \x20   let trace{i} = {w} * {t} * s2_trace * 1.5;\n\
                     \x20   let ghost{i} = z{i} - {w} * (s0 + {m}) - stress{i};\n\
                     \x20   let t{i} = h{i} + amp * {w} * (ghost{i} + a_shear * (stress{i} - trace{i}) + a_bulk * trace{i});",
                    w = sw(i),
                    h = terms.join(" + "),
                    t = f32_lit(c2 - 1.0),
                    m = if i == 0 {
                        "0.0".to_string()
                    } else {
                        format!("3.0 * {}", dot_c(i, ["s1x", "s1y", "s1z"]))
                    },
                )
                .expect("write");
            }
        }
        OperatorKind::Mrt => {
            panic!("thermal noise is not defined for MRT (fluctuations.rs refuses it)")
        }
    }
    s
}

/// `var h1..h18` declared before the pair blocks that assign them.
fn declare_outputs(body: String) -> String {
    let mut s = String::new();
    for i in 1..Q {
        writeln!(s, "    var h{i}: f32;").expect("write");
    }
    s + &body
}

/// The Ladd operator (twin of `collide::collide_ladd`): rebuild from drho, j + F and the relaxed
/// second moment; the kinetic modes come out zero.
fn collide_ladd() -> String {
    let mut s = moments();
    // Second moment of the deviations, order xx, yy, zz, xy, xz, yz.
    let pairs = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)];
    let names = ["xx", "yy", "zz", "xy", "xz", "yz"];
    for (k, &(a, b)) in pairs.iter().enumerate() {
        let coef = |i: usize| if i == 0 { 0 } else { C[i][a] * C[i][b] };
        writeln!(s, "    let p{} = {};", names[k], signed_sum(coef, "g")).expect("write");
    }
    s.push_str(&velocity_block());
    s.push_str(
        "    let third = 1.0 / 3.0;\n\
         \x20   let ls = params.lambda_shear;\n\
         \x20   let lb = params.lambda_bulk;\n\
         \x20   let uxx = ux * ux;\n    let uyy = uy * uy;\n    let uzz = uz * uz;\n\
         \x20   let uxy = ux * uy;\n    let uxz = ux * uz;\n    let uyz = uy * uz;\n\
         \x20   let fxx = 2.0 * ux * fx;\n    let fyy = 2.0 * uy * fy;\n    let fzz = 2.0 * uz * fz;\n\
         \x20   let fxy = ux * fy + uy * fx;\n    let fxz = ux * fz + uz * fx;\n    let fyz = uy * fz + uz * fy;\n\
         \x20   let nxx = pxx - drho * third - rho * uxx;\n\
         \x20   let nyy = pyy - drho * third - rho * uyy;\n\
         \x20   let nzz = pzz - drho * third - rho * uzz;\n\
         \x20   let nxy = pxy - rho * uxy;\n    let nxz = pxz - rho * uxz;\n    let nyz = pyz - rho * uyz;\n\
         \x20   let tr = nxx + nyy + nzz;\n\
         \x20   let tr_f = fxx + fyy + fzz;\n\
         \x20   let shear = 1.0 + ls;\n    let bulk = 1.0 + lb;\n\
         \x20   let shear_f = 1.0 + 0.5 * ls;\n    let bulk_f = 1.0 + 0.5 * lb;\n\
         \x20   let iso = tr * third;\n    let iso_f = tr_f * third;\n\
         \x20   let qxx = rho * uxx + shear * (nxx - iso) + bulk * iso + shear_f * (fxx - iso_f) + bulk_f * iso_f;\n\
         \x20   let qyy = rho * uyy + shear * (nyy - iso) + bulk * iso + shear_f * (fyy - iso_f) + bulk_f * iso_f;\n\
         \x20   let qzz = rho * uzz + shear * (nzz - iso) + bulk * iso + shear_f * (fzz - iso_f) + bulk_f * iso_f;\n\
         \x20   let qxy = rho * uxy + shear * nxy + shear_f * fxy;\n\
         \x20   let qxz = rho * uxz + shear * nxz + shear_f * fxz;\n\
         \x20   let qyz = rho * uyz + shear * nyz + shear_f * fyz;\n\
         \x20   let q_tr = qxx + qyy + qzz;\n\
         \x20   let jsx = jx + fx;\n    let jsy = jy + fy;\n    let jsz = jz + fz;\n",
    );
    // The rebuild a pair of opposite directions at a time, as `collide::collide_ladd` does it.
    writeln!(
        s,
        "    let e0 = drho - 1.5 * q_tr;\n    let h0 = {} * e0;",
        f32_lit(W[0])
    )
    .expect("write");
    for (i, c) in C.iter().enumerate().skip(1).step_by(2) {
        let mut pcc: Vec<String> = Vec::new();
        for (a, n) in ["qxx", "qyy", "qzz"].iter().enumerate() {
            if c[a] != 0 {
                pcc.push((*n).to_string());
            }
        }
        for (k, &(a, b)) in pairs.iter().enumerate().skip(3) {
            match c[a] * c[b] {
                0 => {}
                1 => pcc.push(format!("2.0 * q{}", names[k])),
                _ => pcc.push(format!("-2.0 * q{}", names[k])),
            }
        }
        let w = f32_lit(W[i]);
        let cj = dot_c(i, ["jsx", "jsy", "jsz"]);
        let o = OPPOSITE[i];
        writeln!(
            s,
            "    let e{i} = e0 + 4.5 * ({});\n\
             \x20   let d{i} = 3.0 * {cj};\n\
             \x20   let h{i} = {w} * (e{i} + d{i});\n\
             \x20   let h{o} = {w} * (e{i} - d{i});",
            pcc.join(" + ")
        )
        .expect("write");
    }
    s
}

/// `sum_n c_n x_n` over integer coefficients, zero terms left out, as a WGSL expression.
fn integer_combination(terms: impl IntoIterator<Item = (i32, String)>) -> String {
    let mut s = String::new();
    for (c, x) in terms.into_iter().filter(|(c, _)| *c != 0) {
        let term = match c.abs() {
            1 => x,
            m => format!("{m}.0 * {x}"),
        };
        let sign = if c < 0 { "-" } else { "+" };
        if s.is_empty() {
            s = if c < 0 { format!("-{term}") } else { term };
        } else {
            write!(s, " {sign} {term}").expect("write");
        }
    }
    if s.is_empty() { "0.0".into() } else { s }
}

/// The uniform field holding the rate of MRT moment k (`MrtRates::per_moment`), or `None` for a
/// conserved moment.
fn mrt_rate(k: usize) -> Option<&'static str> {
    match k {
        0 | 3 | 5 | 7 => None,
        1 => Some("params.mrt_s_e"),
        2 => Some("params.mrt_s_epsilon"),
        4 | 6 | 8 => Some("params.mrt_s_q"),
        9 | 11 | 13 | 14 | 15 => Some("params.mrt_s_nu"),
        10 | 12 => Some("params.mrt_s_pi"),
        16..=18 => Some("params.mrt_s_m"),
        _ => unreachable!("the D3Q19 basis has 19 moments"),
    }
}

/// The moments of w_i [d + 3 c.v + 4.5 c c : P - 1.5 tr P] (twin of
/// `collide::mrt_equilibrium_moments`), as WGSL lines `let {name}{k} = ...;` for the relaxed
/// moments; `p` names P's components by the suffixes xx, yy, zz, xy, xz, yz.
fn mrt_equilibrium_moments(name: &str, d: &str, v: [&str; 3], p: &str) -> String {
    let mut s = String::new();
    writeln!(s, "    let {name}_tr = {p}xx + {p}yy + {p}zz;").expect("write");
    writeln!(s, "    let {name}_pxx = 3.0 * {p}xx - {name}_tr;").expect("write");
    writeln!(s, "    let {name}_pww = {p}yy - {p}zz;").expect("write");
    let lines = [
        (1, format!("-11.0 * {d} + 19.0 * {name}_tr")),
        (2, format!("3.0 * {d} - 5.5 * {name}_tr")),
        (4, format!("-(2.0 / 3.0) * {}", v[0])),
        (6, format!("-(2.0 / 3.0) * {}", v[1])),
        (8, format!("-(2.0 / 3.0) * {}", v[2])),
        (9, format!("{name}_pxx")),
        (10, format!("-0.5 * {name}_pxx")),
        (11, format!("{name}_pww")),
        (12, format!("-0.5 * {name}_pww")),
        (13, format!("{p}xy")),
        (14, format!("{p}yz")),
        (15, format!("{p}xz")),
    ];
    for (k, e) in lines {
        writeln!(s, "    let {name}{k} = {e};").expect("write");
    }
    s
}

/// MRT with the d'Humieres et al. (2002) basis and the Guo force in moment space (twin of
/// `collide::collide_mrt`): moments from pair sums and differences, relaxation toward the
/// projected equilibrium, back through M^T D^-1. The third-order moments m have zero equilibrium
/// and source, so they only decay.
fn collide_mrt() -> String {
    let mut s = moments();
    s.push_str(&velocity_block());
    s.push_str(
        "    let vx = jx + 0.5 * fx;
    let vy = jy + 0.5 * fy;
    let vz = jz + 0.5 * fz;
             let exx = vx * ux;
    let eyy = vy * uy;
    let ezz = vz * uz;
             let exy = vx * uy;
    let exz = vx * uz;
    let eyz = vy * uz;
             let sxx = 2.0 * ux * fx;
    let syy = 2.0 * uy * fy;
    let szz = 2.0 * uz * fz;
             let sxy = ux * fy + uy * fx;
    let sxz = ux * fz + uz * fx;
    let syz = uy * fz + uz * fy;
",
    );
    s.push_str(&mrt_equilibrium_moments(
        "meq",
        "drho",
        ["vx", "vy", "vz"],
        "e",
    ));
    s.push_str(&mrt_equilibrium_moments(
        "msrc",
        "0.0",
        ["fx", "fy", "fz"],
        "s",
    ));
    let mut i = 1;
    while i < Q {
        let o = OPPOSITE[i];
        writeln!(
            s,
            "    let sum{i} = g{i} + g{o};
    let dif{i} = g{i} - g{o};"
        )
        .expect("write");
        i += 2;
    }
    let pairs: Vec<usize> = (1..Q).step_by(2).collect();
    for k in 0..MOMENTS {
        let inv = f32_lit(1.0 / MRT_NORMS[k] as f64);
        let Some(rate) = mrt_rate(k) else {
            if k != 0 {
                let f = ["fx", "fy", "fz"][(k - 3) / 2];
                writeln!(s, "    let a{k} = {f} * {inv};").expect("write");
            }
            continue;
        };
        let m = if MRT_ODD[k] {
            integer_combination(pairs.iter().map(|&i| (MRT_BASIS[k][i], format!("dif{i}"))))
        } else {
            integer_combination(
                std::iter::once((MRT_BASIS[k][0], "g0".to_string()))
                    .chain(pairs.iter().map(|&i| (MRT_BASIS[k][i], format!("sum{i}")))),
            )
        };
        writeln!(s, "    let m{k} = {m};").expect("write");
        if k >= 16 {
            writeln!(s, "    let a{k} = -{rate} * m{k} * {inv};").expect("write");
        } else {
            writeln!(
                s,
                "    let a{k} = (-{rate} * (m{k} - meq{k}) + (1.0 - 0.5 * {rate}) * msrc{k}) * {inv};"
            )
            .expect("write");
        }
    }
    let back = |i: usize, odd: bool| {
        integer_combination(
            (1..MOMENTS)
                .filter(|&k| MRT_ODD[k] == odd)
                .map(|k| (MRT_BASIS[k][i], format!("a{k}"))),
        )
    };
    writeln!(s, "    let h0 = g0 + {};", back(0, false)).expect("write");
    let mut i = 1;
    while i < Q {
        let o = OPPOSITE[i];
        writeln!(
            s,
            "    let even{i} = {};
    let odd{i} = {};
                 let h{i} = g{i} + even{i} + odd{i};
    let h{o} = g{o} + even{i} - odd{i};",
            back(i, false),
            back(i, true)
        )
        .expect("write");
        i += 2;
    }
    s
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
