//! Shared by every GPU test: opening the adapter (never passing silently), the backends a parity
//! test is instantiated for, random inputs, and the comparison that prints the worst mismatches.
//!
//! With CILIASIM_REQUIRE_GPU=1 (set by CI) a missing adapter fails the test; otherwise the test
//! prints why it is skipped and returns.

#![allow(
    dead_code,
    reason = "each test binary uses a different part of this helper"
)]

use ciliasim::fluid::cpu::CpuFluid;
use ciliasim::fluid::gpu::{GpuDevice, GpuFluid};
use ciliasim::fluid::{FluidSetup, FluidSolver};
use ciliasim::lattice::{Q, W};

/// Opens the GPU for `test`, or decides what a missing adapter means (see the module docs).
pub fn gpu_or_skip(test: &str) -> Option<GpuDevice> {
    match GpuDevice::open() {
        Ok(d) => {
            eprintln!("{test}: running on {}", d.adapter());
            Some(d)
        }
        Err(e) => {
            if std::env::var("CILIASIM_REQUIRE_GPU").is_ok_and(|v| v == "1") {
                panic!("{test}: CILIASIM_REQUIRE_GPU=1 but no GPU adapter could be opened: {e}");
            }
            eprintln!(
                "SKIPPED {test}: no GPU adapter ({e}); set CILIASIM_REQUIRE_GPU=1 to make this a failure"
            );
            None
        }
    }
}

/// A backend a parity test is instantiated for. `open` returns `None` only for a skipped test.
pub trait Backend {
    const NAME: &'static str;
    fn open(test: &str, setup: FluidSetup) -> Option<Box<dyn FluidSolver>>;
}

pub struct Gpu;
impl Backend for Gpu {
    const NAME: &'static str = "gpu f32";
    fn open(test: &str, setup: FluidSetup) -> Option<Box<dyn FluidSolver>> {
        let device = gpu_or_skip(test)?;
        Some(Box::new(
            GpuFluid::with_device(device, setup)
                .expect("the GPU backend should build on an open device"),
        ))
    }
}

pub struct CpuF32;
impl Backend for CpuF32 {
    const NAME: &'static str = "cpu f32";
    fn open(_test: &str, setup: FluidSetup) -> Option<Box<dyn FluidSolver>> {
        Some(Box::new(
            CpuFluid::<f32>::new(setup).expect("the CPU backend should build"),
        ))
    }
}

/// splitmix64, so that tests need no extra dependency and inputs are reproducible.
pub struct Rng(u64);
impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [-a, a).
    pub fn sym(&mut self, a: f64) -> f64 {
        a * (2.0 * self.uniform() - 1.0)
    }
}

/// Random small deviations g_i = w_i * eps * r, r in [-1, 1), rounded to f32 so that both sides
/// start from identical inputs. Layout: structure-of-arrays, direction-major.
pub fn random_populations(cells: usize, eps: f64, seed: u64) -> Vec<f64> {
    let mut rng = Rng::new(seed);
    (0..Q * cells)
        .map(|k| (W[k / cells] * rng.sym(eps)) as f32 as f64)
        .collect()
}

/// Compares `got` with `reference` element by element; on failure prints the worst mismatches
/// (index described by `describe`, both values, absolute and relative difference) and panics.
/// Returns the largest absolute difference so tests can report it.
pub fn assert_close(
    what: &str,
    reference: &[f64],
    got: &[f64],
    tol: f64,
    describe: impl Fn(usize) -> String,
) -> f64 {
    assert_eq!(reference.len(), got.len(), "{what}: lengths differ");
    assert!(
        !reference.is_empty(),
        "{what}: nothing to compare (an empty read-back must not pass)"
    );
    let mut diffs: Vec<(f64, usize)> = reference
        .iter()
        .zip(got)
        .enumerate()
        .map(|(k, (r, g))| {
            (
                if g.is_finite() {
                    (r - g).abs()
                } else {
                    f64::INFINITY
                },
                k,
            )
        })
        .collect();
    diffs.sort_by(|a, b| b.0.total_cmp(&a.0));
    let worst = diffs[0].0;
    let bad = diffs.iter().filter(|d| d.0 > tol).count();
    let report = |n: usize| {
        let mut s = String::new();
        for &(d, k) in diffs.iter().take(n) {
            let rel = d / reference[k].abs().max(1e-30);
            s += &format!(
                "  {}: reference {:.9e}, got {:.9e}, abs {:.3e}, rel {:.3e}\n",
                describe(k),
                reference[k],
                got[k],
                d,
                rel
            );
        }
        s
    };
    if bad > 0 {
        panic!(
            "{what}: {bad} of {} values differ by more than {tol:.3e}; worst:\n{}",
            reference.len(),
            report(10)
        );
    }
    eprintln!(
        "{what}: worst difference {worst:.3e} (tolerance {tol:.3e})\n{}",
        report(1)
    );
    worst
}

/// "cell c (x, y, z), direction i" for an index into a structure-of-arrays population vector.
pub fn population_index(grid: ciliasim::fluid::Grid) -> impl Fn(usize) -> String {
    move |k| {
        let n = grid.cells();
        let (i, c) = (k / n, k % n);
        format!("cell {c} {:?}, direction {i}", grid.coords(c))
    }
}
