//! One lattice streamed in place (`fluid.streaming = "in-place"`, the AA pattern) gives the
//! values of two lattices to the bit, on lavapipe in CI: the same f32 (or 16-bit) arithmetic
//! reaches every f*_i(x) through another slot, so any difference is a slot read or written
//! wrongly, in the stream-collide of either arrangement, in the links, in the node changes, in the
//! fields or in the alignment before a read-back.
//!
//! Each scene runs an odd number of steps, so that the lattice is swapped when the fields are
//! read, then its populations are read (which aligns it) and it runs on for an even number of
//! steps from there, so that an aligned lattice after an odd step count is covered too.

mod gpu_support;
mod in_place_support;

use ciliasim::scene::plan::BackendChoice;
use in_place_support::{COUPLED, SPHERE};

/// [`in_place_support::check`] on the GPU; `None` when the test is skipped.
fn check(test: &str, scene: &str, precision: Option<&str>, first: u64, then: u64) -> Option<usize> {
    gpu_support::gpu_or_skip(test)?;
    Some(in_place_support::check(
        test,
        BackendChoice::Gpu,
        scene,
        precision,
        first,
        then,
    ))
}

/// The coupled checks cover the node changes only if the beat covered and uncovered cells in the
/// steps compared.
fn assert_changes(changes: Option<usize>) {
    if let Some(c) = changes {
        assert!(
            c > 0,
            "the beat should cover and uncover cells within the steps compared"
        );
    }
}

#[test]
fn a_coupled_run_in_place_gives_the_two_lattice_run_bit_for_bit() {
    let changes = check(
        "a_coupled_run_in_place_gives_the_two_lattice_run_bit_for_bit",
        COUPLED,
        None,
        61,
        40,
    );
    assert_changes(changes);
}

#[test]
fn a_thermal_flow_past_a_sphere_in_place_gives_the_two_lattice_run_bit_for_bit() {
    check(
        "a_thermal_flow_past_a_sphere_in_place_gives_the_two_lattice_run_bit_for_bit",
        SPHERE,
        None,
        31,
        20,
    );
}

/// 16-bit storage converts on every load and store; in place it does so at other addresses.
/// (An adapter without shader-f16 fails to open the backend, with that reason: lavapipe, CI's
/// adapter, has it.)
#[test]
fn a_16_bit_coupled_run_in_place_gives_the_two_lattice_run_bit_for_bit() {
    let changes = check(
        "a_16_bit_coupled_run_in_place_gives_the_two_lattice_run_bit_for_bit",
        COUPLED,
        Some("f16"),
        61,
        40,
    );
    assert_changes(changes);
}

/// Populations written into a swapped lattice land where a two-lattice run holds them
/// (`in_place_support::check_write`).
#[test]
fn populations_written_into_a_swapped_lattice_continue_the_two_lattice_run_bit_for_bit() {
    let test =
        "populations_written_into_a_swapped_lattice_continue_the_two_lattice_run_bit_for_bit";
    if gpu_support::gpu_or_skip(test).is_none() {
        return;
    }
    in_place_support::check_write(BackendChoice::Gpu, None);
}
