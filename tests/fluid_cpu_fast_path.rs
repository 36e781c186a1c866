//! The chunked CPU `stream_collide` against the straightforward per-cell formulation it replaces:
//! for each fluid cell, gather g_i(x - c_i) with periodic wrap in x, y and z, apply the scalar
//! `collide::collide` (the twin of the WGSL shader), store; solid cells untouched.
//!
//! Grids are chosen for the chunk boundaries (16 cells along x in f32, 8 in f64): rows shorter
//! than a chunk (1, 2, and 13 in f32), rows with a partial tail (13 in f64, 17, 37, 70; their last
//! chunk overlaps the one before), whole chunks only (16, 32), a row of one chunk that is both
//! its first and its last (16 in f32), whole chunks of fluid cells (the fluid-chunk path, which
//! sets the lanes that wrap at the row's ends alone) at the row's ends, away from them, and beside
//! solid cells of the same row (70), whole chunks with a few solid cells (which take that path
//! too and give their solid lanes back) and mostly solid ones, and chunks that are entirely
//! solid; every operator, with a body force and without one (the two-rate operators' branch
//! without source terms), f64 and f32; and the thermal variant (every operator but MRT), whose
//! lane-wise noise must equal the per-cell `fluctuations::add_noise` after the scalar collision.
//!
//! Tolerance: the chunked kernel performs the scalar operations of `collide.rs` in the same order
//! per cell, so today the two agree to the bit. The bound, 8 ulps of the cell's largest output
//! deviation, leaves room for a reordering of the 19-term sums for speed (each reordered sum can
//! move its result by a few ulps of its largest term) while a wrong direction, weight or wrap is
//! off by a sizeable fraction of a deviation.

use ciliasim::fluid::collision::MrtRates;
use ciliasim::fluid::cpu::Real;
use ciliasim::fluid::cpu::aligned::AlignedBuf;
use ciliasim::fluid::cpu::collide::collide;
use ciliasim::fluid::cpu::stream_collide::{
    StepNoise, Stores, stream_collide_storing, stream_collide_with_noise, uses_streaming_stores,
};
use ciliasim::fluid::fluctuations::{NoiseModes, add_noise, step_key};
use ciliasim::fluid::{Grid, Relaxation};
use ciliasim::lattice::{C, Q, W};

const RHO0: f64 = 1.0;
const FORCE: [f64; 3] = [2e-5, -1e-5, 3e-6];

/// A small deterministic generator (64-bit LCG), uniform in [0, 1).
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64) / ((1u64 << 53) as f64)
    }
}

/// Random deviations of a few percent of w_i rho0 in every cell, solid or not.
fn random_lattice<T: Real>(n: usize, rng: &mut Rng) -> Vec<T> {
    (0..Q * n)
        .map(|k| T::of(W[k / n] * RHO0 * 0.05 * (rng.uniform() - 0.5)))
        .collect()
}

fn operators() -> [Relaxation; 4] {
    [
        // BGK, tau = 0.8.
        Relaxation::TwoRate {
            omega_plus: 1.25,
            omega_minus: 1.25,
        },
        // TRT with distinct even and odd rates.
        Relaxation::TwoRate {
            omega_plus: 1.6,
            omega_minus: 0.7,
        },
        Relaxation::Ladd {
            lambda_shear: -1.3,
            lambda_bulk: -0.7,
        },
        // MRT with the rates of d'Humieres et al. (2002), tau = 0.8.
        Relaxation::Mrt {
            s_nu: 1.25,
            rates: MrtRates::DHUMIERES_2002,
        },
    ]
}

/// The per-cell formulation, written for obviousness.
fn reference<T: Real>(
    grid: &Grid,
    solid: &[bool],
    src: &[T],
    dst: &mut [T],
    relax: &Relaxation,
    force: [f64; 3],
    noise: Option<&StepNoise>,
) {
    let (nx, ny, nz) = (grid.nx as i64, grid.ny as i64, grid.nz as i64);
    let n = grid.cells();
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let cell = (x + nx * (y + ny * z)) as usize;
                if solid[cell] {
                    continue;
                }
                let mut g = [T::zero(); Q];
                for i in 0..Q {
                    let c = C[i].map(i64::from);
                    let sx = (x - c[0]).rem_euclid(nx);
                    let sy = (y - c[1]).rem_euclid(ny);
                    let sz = (z - c[2]).rem_euclid(nz);
                    g[i] = src[i * n + (sx + nx * (sy + ny * sz)) as usize];
                }
                let drho = g.iter().fold(T::zero(), |s, v| s + *v);
                collide(&mut g, relax, T::of(RHO0), force.map(T::of));
                if let Some(noise) = noise {
                    let rho = T::of(RHO0) + drho;
                    add_noise(&mut g, rho, T::of(noise.kt), &noise.modes, noise.key, cell);
                }
                for i in 0..Q {
                    dst[i * n + cell] = g[i];
                }
            }
        }
    }
}

fn check<T: Real>(size: [usize; 3], solid_fraction: f64, force: [f64; 3], seed: u64) {
    let grid = Grid::new(size[0], size[1], size[2]);
    let n = grid.cells();
    let mut rng = Rng(seed);
    let mut solid: Vec<bool> = (0..n).map(|_| rng.uniform() < solid_fraction).collect();
    if size[0] >= 32 {
        // Whole chunks of solid cells (one in f32, two in f64), the branch that skips a chunk.
        solid[16..32].fill(true);
    }
    let src = random_lattice::<T>(n, &mut rng);
    // The destination starts with other random values, so that a write to a solid cell shows.
    let before = random_lattice::<T>(n, &mut rng);
    let eps = T::epsilon().as_f64();
    let thermal = operators().into_iter().filter_map(|relax| {
        let noise = StepNoise {
            kt: 1e-4,
            modes: NoiseModes::of(&relax).ok()?,
            key: step_key(5, seed),
        };
        Some((relax, Some(noise)))
    });
    let cases: Vec<_> = operators()
        .into_iter()
        .map(|r| (r, None))
        .chain(thermal)
        .collect();
    for (relax, noise) in cases {
        let mut want = before.clone();
        reference(
            &grid,
            &solid,
            &src,
            &mut want,
            &relax,
            force,
            noise.as_ref(),
        );
        let mut got = before.clone();
        stream_collide_with_noise(
            &grid,
            &solid,
            &src,
            &mut got,
            &relax,
            T::of(RHO0),
            force.map(T::of),
            noise.as_ref(),
        );
        let mut worst = 0.0f64;
        for cell in 0..n {
            let scale = (0..Q)
                .map(|i| want[i * n + cell].as_f64().abs())
                .fold(0.0, f64::max);
            let tol = 8.0 * eps * scale;
            for i in 0..Q {
                let k = i * n + cell;
                let (w, g) = (want[k].as_f64(), got[k].as_f64());
                let diff = (w - g).abs();
                worst = worst.max(diff / scale);
                assert!(
                    diff <= tol,
                    "{} {size:?} {relax:?}: cell {cell} (solid {}) direction {i}: chunked {g:e}, \
                     per-cell {w:e}, difference {diff:e} > {tol:e}",
                    T::NAME,
                    solid[cell]
                );
            }
        }
        eprintln!(
            "{} {size:?} {relax:?} force {force:?} (thermal: {}): largest difference {:.2} ulps \
             of the cell scale",
            T::NAME,
            noise.is_some(),
            worst / eps
        );
    }
}

fn check_all<T: Real>() {
    let sizes = [
        [13, 7, 5],
        [1, 4, 3],
        [17, 1, 1],
        [32, 3, 2],
        [37, 2, 3],
        [2, 1, 5],
        // Rows of four whole chunks and part of a fifth in f32: with the solid run at 16..32,
        // the fluid chunk at 32..48 of the same row takes the fluid-chunk path (as 8..16 in f64).
        [70, 3, 2],
        [16, 3, 2],
    ];
    for (k, size) in sizes.into_iter().enumerate() {
        check::<T>(size, 0.0, FORCE, 100 + k as u64);
        // A fifth of the cells solid: whole chunks with some solid cells, which take the
        // fluid-chunk path and give their solid lanes back. Seven tenths: mostly solid chunks,
        // which take the general path.
        check::<T>(size, 0.2, FORCE, 200 + k as u64);
        check::<T>(size, 0.7, FORCE, 400 + k as u64);
        // Without a body force the two-rate operators take their branch without source terms.
        check::<T>(size, 0.0, [0.0; 3], 300 + k as u64);
    }
}

#[test]
fn chunked_stream_collide_equals_the_per_cell_formulation_in_f64() {
    check_all::<f64>();
}

#[test]
fn chunked_stream_collide_equals_the_per_cell_formulation_in_f32() {
    check_all::<f32>();
}

/// Non-temporal stores write the values cached stores write: the same lanes go to the same
/// addresses by another instruction, so the lattices must agree to the bit. The grid has whole
/// chunks of fluid (the streaming path), chunks with solid cells and entirely solid chunks (the
/// cached path beside it); a grid whose rows are not whole chunks, and a destination off the
/// line, must fall back to cached stores and still agree.
fn streaming_stores_match_cached_stores<T: Real>() {
    let lanes = 64 / std::mem::size_of::<T>();
    for (size, aligned, want_streaming) in [
        ([2 * lanes, 5, 3], true, cfg!(target_arch = "x86_64")),
        ([4 * lanes, 5, 3], true, cfg!(target_arch = "x86_64")),
        ([2 * lanes + 1, 4, 3], true, false),
        ([2 * lanes, 5, 3], false, false),
    ] {
        let grid = Grid::new(size[0], size[1], size[2]);
        let n = grid.cells();
        let mut rng = Rng(7 + size[0] as u64);
        let mut solid: Vec<bool> = (0..n).map(|_| rng.uniform() < 0.05).collect();
        solid[lanes..2 * lanes].fill(true);
        // Rows 1 and 2 without solid cells: with four chunks a row, all four take the fluid-chunk
        // path, with its own stores.
        solid[size[0]..3 * size[0]].fill(false);
        let src = random_lattice::<T>(n, &mut rng);
        let before = random_lattice::<T>(n, &mut rng);
        for relax in operators() {
            let mut cached = before.clone();
            stream_collide_storing(
                &grid,
                &solid,
                &src,
                &mut cached,
                &relax,
                T::of(RHO0),
                FORCE.map(T::of),
                Stores::Cached,
            );
            // One value more than needed, so that the destination can start one value off the line.
            let mut buf = AlignedBuf::<T>::zeroed(Q * n + 1);
            let dst = if aligned {
                &mut buf[..Q * n]
            } else {
                &mut buf[1..]
            };
            dst.copy_from_slice(&before);
            assert_eq!(
                uses_streaming_stores(&grid, dst, Stores::Streaming),
                want_streaming,
                "{} {size:?} aligned {aligned}",
                T::NAME
            );
            stream_collide_storing(
                &grid,
                &solid,
                &src,
                dst,
                &relax,
                T::of(RHO0),
                FORCE.map(T::of),
                Stores::Streaming,
            );
            for k in 0..Q * n {
                assert!(
                    dst[k].as_f64().to_bits() == cached[k].as_f64().to_bits(),
                    "{} {size:?} {relax:?}: value {k}: streaming {:e}, cached {:e}",
                    T::NAME,
                    dst[k].as_f64(),
                    cached[k].as_f64()
                );
            }
        }
    }
}

#[test]
fn streaming_stores_match_cached_stores_in_f32() {
    streaming_stores_match_cached_stores::<f32>();
}

#[test]
fn streaming_stores_match_cached_stores_in_f64() {
    streaming_stores_match_cached_stores::<f64>();
}

/// The CPU backend written with non-temporal stores steps to the populations it steps to with
/// cached ones, bit for bit, with its stream-collide left running on the thread pool between
/// steps (the stores of one task must be fenced before the next reads them): a lattice whose rows
/// are whole chunks, so that every full chunk takes the streaming path, with a solid block, a
/// body force and a flow from random populations, 12 steps. In place there is no write-allocate
/// to skip and the backend reports cached stores whatever it is asked.
#[test]
fn the_cpu_backend_steps_alike_with_either_stores() {
    use ciliasim::fluid::cpu::CpuFluid;
    use ciliasim::fluid::gpu::Streaming;
    use ciliasim::fluid::{FluidSetup, FluidSolver};
    let grid = Grid::new(32, 6, 5);
    let n = grid.cells();
    let solid: Vec<bool> = (0..n).map(|c| grid.coords(c) == [9, 2, 3]).collect();
    let mut rng = Rng(41);
    let start: Vec<f64> = random_lattice::<f64>(n, &mut rng);
    let run = |streaming: Streaming, stores: Stores| {
        let mut fluid = CpuFluid::<f32>::with_streaming(
            FluidSetup {
                grid,
                solid: solid.clone(),
                relaxation: operators()[1],
                rho0: 1.0,
                body_force: [1e-4, -2e-5, 0.0],
            },
            streaming,
        )
        .expect("mask matches grid");
        fluid.set_stores(stores);
        fluid
            .set_populations(&start)
            .expect("populations of the grid");
        for _ in 0..12 {
            fluid.step().expect("steps");
        }
        (
            fluid.uses_streaming_stores(),
            fluid.populations().expect("populations"),
        )
    };
    let (cached_used, cached) = run(Streaming::TwoLattices, Stores::Cached);
    let (streaming_used, streamed) = run(Streaming::TwoLattices, Stores::Streaming);
    assert!(!cached_used);
    assert_eq!(streaming_used, cfg!(target_arch = "x86_64"));
    assert_eq!(cached.len(), streamed.len());
    for (k, (a, b)) in cached.iter().zip(&streamed).enumerate() {
        assert_eq!(
            a.to_bits(),
            b.to_bits(),
            "value {k}: {a} cached, {b} streaming"
        );
    }
    let (in_place_used, _) = run(Streaming::InPlace, Stores::Streaming);
    assert!(!in_place_used);
}
