//! Every generated WGSL kernel parses and validates with naga, for every operator and for layouts
//! of one, two and three population buffers. Needs no GPU: this is what guards the shader
//! generator in CI on any machine. Errors are printed with their source spans.

use ciliasim::fluid::gpu::PopulationLayout;
use ciliasim::fluid::gpu::codegen::{self, OperatorKind};

fn validate(name: &str, source: &str) {
    let module = naga::front::wgsl::parse_str(source)
        .unwrap_or_else(|e| panic!("{name} does not parse:\n{}", e.emit_to_string(source)));
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::default(),
    )
    .validate(&module)
    .unwrap_or_else(|e| panic!("{name} does not validate:\n{}", e.emit_to_string(source)));
    assert!(
        module.entry_points.iter().any(|e| e.name == name),
        "{name}: the entry point should carry the kernel's name"
    );
}

fn layouts() -> Vec<PopulationLayout> {
    [(19, 1), (10, 2), (7, 3)]
        .into_iter()
        .map(|(d, b)| PopulationLayout {
            cells: 4096,
            directions_per_buffer: d,
            buffers: b,
        })
        .collect()
}

#[test]
fn every_generated_kernel_parses_and_validates_with_naga() {
    for layout in layouts() {
        for op in [OperatorKind::TwoRate, OperatorKind::Ladd] {
            validate("stream_collide", &codegen::stream_collide(&layout, op));
        }
        validate("bounce_back_links", &codegen::bounce_back_links(&layout));
        validate("update_fields", &codegen::update_fields(&layout));
    }
}

/// The kernels must be written out direction by direction: a loop over the 19 directions runs 25
/// times slower on lavapipe (DESIGN.md).
#[test]
fn the_stream_collide_kernel_has_no_loops_over_directions() {
    for op in [OperatorKind::TwoRate, OperatorKind::Ladd] {
        let src = codegen::stream_collide(&layouts()[0], op);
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
