//! Every generated WGSL kernel parses and validates with naga, for every operator and for layouts
//! of one, two and three population buffers, in f32 and in 16-bit storage, in two lattices and in
//! one streamed in place (both arrangements). Needs no GPU: this is what guards the shader
//! generator in CI on any machine. Errors are printed with their source spans.

use ciliasim::fluid::gpu::codegen::{self, Arrangement, OperatorKind};
use ciliasim::fluid::gpu::{PopulationLayout, Storage, Streaming};

fn validate(name: &str, source: &str) {
    let module = naga::front::wgsl::parse_str(source)
        .unwrap_or_else(|e| panic!("{name} does not parse:\n{}", e.emit_to_string(source)));
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        // f16 storage is enabled only where the adapter has shader-f16 (GpuFluid checks).
        naga::valid::Capabilities::default() | naga::valid::Capabilities::SHADER_FLOAT16,
    )
    .validate(&module)
    .unwrap_or_else(|e| panic!("{name} does not validate:\n{}", e.emit_to_string(source)));
    assert!(
        module.entry_points.iter().any(|e| e.name == name),
        "{name}: the entry point should carry the kernel's name"
    );
}

fn layouts() -> Vec<PopulationLayout> {
    let f32_layouts = [(19, 1), (10, 2), (7, 3)].map(|(d, b)| PopulationLayout {
        cells: 4096,
        directions_per_buffer: d,
        buffers: b,
        storage: Storage::F32,
        streaming: Streaming::TwoLattices,
    });
    let f16_layouts = f32_layouts.map(|l| PopulationLayout {
        storage: Storage::F16,
        ..l
    });
    f32_layouts.into_iter().chain(f16_layouts).collect()
}

/// The layouts with the arrangements their lattices take: aligned alone for two lattices, both
/// for each layout streamed in place.
fn variants() -> Vec<(PopulationLayout, Arrangement)> {
    let mut v: Vec<_> = layouts()
        .into_iter()
        .map(|l| (l, Arrangement::Aligned))
        .collect();
    for l in layouts() {
        let l = PopulationLayout {
            streaming: Streaming::InPlace,
            ..l
        };
        v.extend(Arrangement::BOTH.map(|a| (l, a)));
    }
    v
}

#[test]
fn every_generated_kernel_parses_and_validates_with_naga() {
    for (layout, a) in variants() {
        for op in [OperatorKind::TwoRate, OperatorKind::Ladd, OperatorKind::Mrt] {
            validate(
                "stream_collide",
                &codegen::stream_collide(&layout, op, false, 64, a),
            );
        }
        // The thermal variants (MRT has none).
        for op in [OperatorKind::TwoRate, OperatorKind::Ladd] {
            validate(
                "stream_collide",
                &codegen::stream_collide(&layout, op, true, 64, a),
            );
        }
        // Every workgroup size a scene may ask for (the size enters the attribute and the
        // thread index).
        for size in [32, 128, 256, 1024] {
            validate(
                "stream_collide",
                &codegen::stream_collide(&layout, OperatorKind::TwoRate, false, size, a),
            );
        }
        let links = codegen::bounce_back_links(&layout, a);
        for entry in [
            "bounce_back_links",
            "reflect_moving_links",
            "scatter_moving_links",
        ] {
            validate(entry, &links);
        }
        let nodes = codegen::update_moving_nodes(&layout, a);
        validate("update_moving_nodes", &nodes);
        validate("apply_node_flags", &nodes);
        validate("update_fields", &codegen::update_fields(&layout, a));
        if layout.streaming == Streaming::InPlace {
            validate("align_in_place", &codegen::align_in_place(&layout));
        }
    }
}

/// A two-lattice step reads a lattice that is always aligned; asking for its swapped variant is
/// a bug of the caller, caught before any WGSL is written.
#[test]
#[should_panic(expected = "a two-lattice step reads an aligned lattice")]
fn a_two_lattice_kernel_for_a_swapped_lattice_is_refused() {
    codegen::stream_collide(
        &layouts()[0],
        OperatorKind::TwoRate,
        false,
        64,
        Arrangement::Swapped,
    );
}

/// The kernels must be written out direction by direction: a loop over the 19 directions runs 25
/// times slower on lavapipe (DESIGN.md).
#[test]
fn the_stream_collide_kernel_has_no_loops_over_directions() {
    let variants = [
        (OperatorKind::TwoRate, false),
        (OperatorKind::Ladd, false),
        (OperatorKind::Mrt, false),
        (OperatorKind::TwoRate, true),
        (OperatorKind::Ladd, true),
    ];
    for (op, thermal) in variants {
        let src = codegen::stream_collide(&layouts()[0], op, thermal, 64, Arrangement::Aligned);
        assert!(
            !src.contains("for (") && !src.contains("loop {"),
            "{op:?} kernel contains a loop"
        );
        for i in 0..19 {
            assert!(
                src.contains(&format!("let g{i} = ")),
                "{op:?}: direction {i} is not pulled"
            );
        }
    }
}

/// Offsets of the members of a WGSL struct as naga lays them out, and its size.
fn wgsl_layout(source: &str, name: &str) -> (Vec<(String, u32)>, u32) {
    let module = naga::front::wgsl::parse_str(source).expect("generated WGSL parses");
    for (_, ty) in module.types.iter() {
        if ty.name.as_deref() == Some(name)
            && let naga::TypeInner::Struct { members, span } = &ty.inner
        {
            let m = members
                .iter()
                .map(|m| (m.name.clone().unwrap_or_default(), m.offset))
                .collect();
            return (m, *span);
        }
    }
    panic!("struct {name} not found in the generated WGSL");
}

/// The structs shared by host and kernels have the same member offsets and size on both sides
/// (the host side asserts its own offsets at compile time; this checks the WGSL side against it).
#[test]
fn host_and_wgsl_structs_have_the_same_layout() {
    use ciliasim::fluid::Link;
    use ciliasim::fluid::gpu::params::FluidParams;
    use std::mem::{offset_of, size_of};
    let src = codegen::bounce_back_links(&layouts()[0], Arrangement::Aligned);
    let (params, span) = wgsl_layout(&src, "Params");
    let want: Vec<(String, u32)> = [
        ("nx", offset_of!(FluidParams, nx)),
        ("ny", offset_of!(FluidParams, ny)),
        ("nz", offset_of!(FluidParams, nz)),
        ("cells", offset_of!(FluidParams, cells)),
        ("rho0", offset_of!(FluidParams, rho0)),
        ("omega_plus", offset_of!(FluidParams, omega_plus)),
        ("omega_minus", offset_of!(FluidParams, omega_minus)),
        ("link_count", offset_of!(FluidParams, link_count)),
        ("lambda_shear", offset_of!(FluidParams, lambda_shear)),
        ("lambda_bulk", offset_of!(FluidParams, lambda_bulk)),
        ("noise_kt", offset_of!(FluidParams, noise_kt)),
        ("noise_key", offset_of!(FluidParams, noise_key)),
        ("force", offset_of!(FluidParams, force)),
        ("mrt_s_nu", offset_of!(FluidParams, mrt_s_nu)),
        ("mrt_s_e", offset_of!(FluidParams, mrt_s_e)),
        ("mrt_s_epsilon", offset_of!(FluidParams, mrt_s_epsilon)),
        ("mrt_s_q", offset_of!(FluidParams, mrt_s_q)),
        ("mrt_s_pi", offset_of!(FluidParams, mrt_s_pi)),
        ("mrt_s_m", offset_of!(FluidParams, mrt_s_m)),
        ("pad2", offset_of!(FluidParams, pad2)),
        ("pad3", offset_of!(FluidParams, pad3)),
    ]
    .into_iter()
    .map(|(n, o)| (n.to_string(), o as u32))
    .collect();
    assert_eq!(
        params, want,
        "Params in shaders/common.wgsl differs from FluidParams"
    );
    assert_eq!(span as usize, size_of::<FluidParams>());

    let (link, span) = wgsl_layout(&src, "Link");
    let want: Vec<(String, u32)> = [
        ("cell", offset_of!(Link, cell)),
        ("dir", offset_of!(Link, dir)),
        ("upstream", offset_of!(Link, upstream)),
        // `target` is the host name; WGSL calls it target_cell.
        ("target_cell", offset_of!(Link, target)),
        ("wall_velocity", offset_of!(Link, wall_velocity)),
        ("q", offset_of!(Link, q)),
    ]
    .into_iter()
    .map(|(n, o)| (n.to_string(), o as u32))
    .collect();
    assert_eq!(
        link, want,
        "Link in shaders/common.wgsl differs from fluid::Link"
    );
    assert_eq!(span as usize, size_of::<Link>());

    use ciliasim::fluid::NodeChange;
    use ciliasim::fluid::gpu::params::MovingParams;
    let nodes = codegen::update_moving_nodes(&layouts()[0], Arrangement::Aligned);
    let (change, span) = wgsl_layout(&nodes, "NodeChange");
    let want: Vec<(String, u32)> = [
        ("cell", offset_of!(NodeChange, cell)),
        ("kind", offset_of!(NodeChange, kind)),
        ("pad0", offset_of!(NodeChange, pad)),
        ("pad1", offset_of!(NodeChange, pad) + 4),
        ("velocity", offset_of!(NodeChange, velocity)),
    ]
    .into_iter()
    .map(|(n, o)| (n.to_string(), o as u32))
    .collect();
    assert_eq!(change, want, "NodeChange in shaders/common.wgsl differs");
    assert_eq!(span as usize, size_of::<NodeChange>());
    let (moving, span) = wgsl_layout(&nodes, "MovingParams");
    let want: Vec<(String, u32)> = [
        ("link_count", offset_of!(MovingParams, link_count)),
        ("change_count", offset_of!(MovingParams, change_count)),
        ("pad0", offset_of!(MovingParams, pad0)),
        ("pad1", offset_of!(MovingParams, pad1)),
    ]
    .into_iter()
    .map(|(n, o)| (n.to_string(), o as u32))
    .collect();
    assert_eq!(moving, want, "MovingParams in shaders/common.wgsl differs");
    assert_eq!(span as usize, size_of::<MovingParams>());
}
