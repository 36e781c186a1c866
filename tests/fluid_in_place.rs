//! One lattice streamed in place on the CPU backend (`fluid.streaming = "in-place"`, the AA
//! pattern of `fluid::cpu::in_place`) gives the two-lattice run's values to the bit, in f32 and
//! f64: its row kernel collides with the two-lattice kernel's lanes, which match the scalar
//! operators to the bit, so any difference is a slot read or written wrongly, in either
//! arrangement's step, in the links, in the node changes or in the alignment before a read-back.
//! The same scenes and comparison as tests/gpu_in_place.rs (tests/in_place_support).

mod in_place_support;

use ciliasim::scene::plan::BackendChoice;
use in_place_support::{COUPLED, SPHERE, check, check_write};

#[test]
fn a_coupled_run_in_place_on_the_cpu_gives_the_two_lattice_run_bit_for_bit() {
    for precision in ["f32", "f64"] {
        let changes = check(
            &format!("coupled, {precision}"),
            BackendChoice::Cpu,
            COUPLED,
            Some(precision),
            61,
            40,
        );
        assert!(
            changes > 0,
            "the beat should cover and uncover cells within the steps compared"
        );
    }
}

#[test]
fn a_thermal_flow_past_a_sphere_in_place_on_the_cpu_gives_the_two_lattice_run_bit_for_bit() {
    for precision in ["f32", "f64"] {
        check(
            &format!("thermal sphere, {precision}"),
            BackendChoice::Cpu,
            SPHERE,
            Some(precision),
            31,
            20,
        );
    }
}

#[test]
fn populations_written_into_a_swapped_cpu_lattice_continue_the_two_lattice_run_bit_for_bit() {
    check_write(BackendChoice::Cpu, Some("f64"));
}
