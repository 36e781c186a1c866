//! Criterion benchmark of one LB step per backend (CPU f32, CPU f64, GPU f32), grid size and
//! collision operator; criterion's element throughput is lattice updates per second (divide by
//! 1e6 for MLUPS; bandwidth is MLUPS * 2 * 19 * sizeof(value) / 1e3 GB/s).
//!
//! `CILIASIM_BENCH_TABLE=1 cargo bench --bench fluid_throughput` prints instead the table of
//! `ciliasim::bench::run` (64^3, 96^3, 140^3; MLUPS and GB/s), the numbers the README quotes.
//! Without an adapter the GPU rows are skipped with a printed reason.
//!
//! The `stores` groups time the CPU kernel at 192^3 (BGK, 2.1 GB of f64 lattices, past the
//! caches) with cached against non-temporal stores, the choice `Stores` documents; filter with
//! `cargo bench --bench fluid_throughput -- stores`.

use ciliasim::bench::{self, BenchBackend, BenchConfig, BenchRow};
use ciliasim::fluid::cpu::aligned::AlignedBuf;
use ciliasim::fluid::cpu::stream_collide::{Stores, stream_collide_storing, uses_streaming_stores};
use ciliasim::fluid::cpu::{CpuFluid, Real};
use ciliasim::fluid::gpu::{GpuDevice, GpuFluid};
use ciliasim::fluid::{Collision, FluidSolver};
use ciliasim::fluid::{Grid, Relaxation};
use ciliasim::lattice::{Q, W};
use criterion::{BenchmarkId, Criterion, Throughput};
use std::time::{Duration, Instant};

fn gpu_available() -> bool {
    match GpuDevice::open() {
        Ok(d) => {
            eprintln!("GPU: {}", d.adapter());
            true
        }
        Err(e) => {
            eprintln!("GPU rows skipped: {e}");
            false
        }
    }
}

fn fluid_throughput(c: &mut Criterion) {
    let mut backends = vec![BenchBackend::CpuF32, BenchBackend::CpuF64];
    if gpu_available() {
        backends.push(BenchBackend::Gpu);
    }
    let collisions = [
        Collision::Bgk { tau: 0.8 },
        Collision::Ladd {
            lambda_shear: -1.25,
            lambda_bulk: -1.0,
        },
    ];
    for backend in backends {
        let mut group =
            c.benchmark_group(format!("step/{}-{}", backend.name(), backend.precision()));
        group
            .sample_size(10)
            .measurement_time(Duration::from_secs(3))
            .warm_up_time(Duration::from_secs(1));
        for n in [32usize, 64] {
            for collision in collisions {
                let setup = bench::scene([n, n, n], collision);
                group.throughput(Throughput::Elements(setup.grid.cells() as u64));
                let id = BenchmarkId::new(collision.name(), format!("{n}^3"));
                match backend {
                    BenchBackend::Gpu => {
                        let device = GpuDevice::open().expect("the adapter was found above");
                        let mut gpu = GpuFluid::with_device(device, setup).expect("GPU backend");
                        group.bench_function(id, |b| {
                            b.iter_custom(|iters| {
                                let t = Instant::now();
                                gpu.steps(iters as usize).expect("steps");
                                gpu.finish().expect("finish");
                                t.elapsed()
                            })
                        });
                    }
                    cpu => {
                        let mut s: Box<dyn FluidSolver> = if cpu == BenchBackend::CpuF32 {
                            Box::new(CpuFluid::<f32>::new(setup).expect("CPU backend"))
                        } else {
                            Box::new(CpuFluid::<f64>::new(setup).expect("CPU backend"))
                        };
                        group.bench_function(id, |b| b.iter(|| s.step().expect("step")));
                    }
                }
            }
        }
        group.finish();
    }
}

/// One BGK step of the chunked kernel at 192^3 in precision `T` with each kind of store, from a
/// lattice at rest with a small perturbation into a second one (both on cache lines, so that the
/// non-temporal path really runs: checked before timing).
fn stores<T: Real>(c: &mut Criterion) {
    let n = 192;
    let grid = Grid {
        nx: n,
        ny: n,
        nz: n,
    };
    let cells = grid.cells();
    let solid = vec![false; cells];
    let mut src = AlignedBuf::<T>::zeroed(Q * cells);
    for (k, v) in src.iter_mut().enumerate() {
        *v = T::of(W[k / cells] * 1e-3 * ((k % 7) as f64 - 3.0));
    }
    let mut dst = AlignedBuf::<T>::zeroed(Q * cells);
    let relax = Relaxation::TwoRate {
        omega_plus: 1.25,
        omega_minus: 1.25,
    };
    let mut group = c.benchmark_group(format!("stores/cpu-{}", T::NAME));
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(6))
        .warm_up_time(Duration::from_secs(1))
        .throughput(Throughput::Elements(cells as u64));
    for (name, kind) in [("cached", Stores::Cached), ("streaming", Stores::Streaming)] {
        assert_eq!(
            uses_streaming_stores(&grid, &dst, kind),
            kind == Stores::Streaming,
            "the 192^3 lattices should take the non-temporal path exactly when asked"
        );
        group.bench_function(BenchmarkId::new(name, "192^3"), |b| {
            b.iter(|| {
                stream_collide_storing(
                    &grid,
                    &solid,
                    &src,
                    &mut dst,
                    &relax,
                    T::of(1.0),
                    [T::of(0.0); 3],
                    kind,
                )
            })
        });
    }
    group.finish();
}

fn table() {
    let mut cfg = BenchConfig::default();
    if !gpu_available() {
        cfg.backends.retain(|b| *b != BenchBackend::Gpu);
    }
    if let Ok(s) = std::env::var("CILIASIM_BENCH_SECONDS") {
        cfg.min_seconds = s
            .parse()
            .expect("CILIASIM_BENCH_SECONDS should be a number of seconds");
    }
    println!("{}", BenchRow::HEADER);
    for &size in &cfg.sizes {
        for &collision in &cfg.collisions {
            for &backend in &cfg.backends {
                let row =
                    bench::measure(backend, size, collision, cfg.warmup_steps, cfg.min_seconds)
                        .expect("benchmark run");
                println!("{row}");
            }
        }
    }
}

fn main() {
    if std::env::var("CILIASIM_BENCH_TABLE").is_ok_and(|v| v == "1") {
        table();
        return;
    }
    let mut c = Criterion::default().configure_from_args();
    fluid_throughput(&mut c);
    stores::<f32>(&mut c);
    stores::<f64>(&mut c);
    c.final_summary();
}
