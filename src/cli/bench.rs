//! `ciliasim bench`: fluid throughput per backend, grid and operator, or a scene's whole step.

use anyhow::{Context, Result, bail};
use ciliasim::scene::{Plan, SceneSource};

pub(crate) fn run_scene_bench(
    backends: Vec<String>,
    scene: &std::path::Path,
    steps: u64,
) -> Result<()> {
    use ciliasim::bench::BenchBackend;
    let plan = Plan::from_scene(&SceneSource::read(scene)?)?;
    let backends = if backends.is_empty() {
        vec!["cpu-f32".to_string()]
    } else {
        backends
    };
    for b in &backends {
        let backend: BenchBackend = b.parse().map_err(anyhow::Error::msg)?;
        let row = ciliasim::bench::measure_scene(plan.clone(), backend, steps, 20, 2.0)?;
        println!("{row}");
    }
    Ok(())
}

/// Seconds of the triad `bench --roofline` takes after each CPU row (at most the row's own).
const ROW_TRIAD_SECONDS: f64 = 1.0;

pub(crate) fn run_bench(
    backends: Vec<String>,
    sizes: Vec<usize>,
    collisions: Vec<String>,
    seconds: f64,
    roofline: bool,
    workgroups: Vec<String>,
    stores: Option<String>,
) -> Result<()> {
    use ciliasim::bench::{BenchBackend, BenchConfig, BenchRow};
    use ciliasim::fluid::cpu::stream_collide::Stores;
    let workgroups = parse_workgroups(&workgroups)?;
    let stores = match stores.as_deref() {
        None => None,
        Some(word) => Some(Stores::from_name(word).ok_or_else(|| {
            let [a, b] = Stores::ALL.map(Stores::name);
            anyhow::anyhow!("--stores {word:?}: the stores are `{a}` or `{b}`")
        })?),
    };
    use ciliasim::fluid::Collision;
    let mut cfg = BenchConfig::default();
    if !backends.is_empty() {
        cfg.backends = backends
            .iter()
            .map(|b| b.parse::<BenchBackend>().map_err(anyhow::Error::msg))
            .collect::<Result<_>>()?;
    } else if ciliasim::fluid::gpu::list_adapters().is_empty() {
        eprintln!("no GPU adapter: benchmarking the CPU backend only");
        cfg.backends.retain(|b| !b.is_gpu());
    }
    if !workgroups.is_empty() && !cfg.backends.iter().any(|b| b.is_gpu()) {
        bail!(
            "--workgroup sizes the GPU's stream-collide kernel and applies to the GPU backends \
             only; none of the backends benchmarked is one (add --backend gpu)"
        );
    }
    if stores.is_some() && cfg.backends.iter().all(|b| b.is_gpu()) {
        bail!(
            "--stores chooses how the CPU backends write their lattice; none of the backends \
             benchmarked is one (add --backend cpu-f32)"
        );
    }
    if !sizes.is_empty() {
        cfg.sizes = sizes.iter().map(|&n| [n, n, n]).collect();
    }
    if !collisions.is_empty() {
        let tau = 0.8;
        cfg.collisions = collisions
            .iter()
            .map(|c| match c.as_str() {
                "bgk" => Ok(Collision::Bgk { tau }),
                "trt" => Ok(Collision::Trt {
                    tau,
                    magic: ciliasim::fluid::collision::TRT_MAGIC_POISEUILLE,
                }),
                "ladd" => Ok(Collision::Ladd {
                    lambda_shear: -1.0 / tau,
                    lambda_bulk: -1.0,
                }),
                "mrt" => Ok(Collision::Mrt {
                    tau,
                    rates: ciliasim::fluid::collision::MrtRates::DHUMIERES_2002,
                }),
                other => bail!("--collision {other}: allowed are bgk, trt, ladd, mrt"),
            })
            .collect::<Result<_>>()?;
    }
    if seconds.is_nan() || seconds <= 0.0 {
        bail!("--seconds must be positive");
    }
    cfg.min_seconds = seconds;
    // Bytes per second of each kind of device, when the roofline is asked for.
    let mut cpu_bw = None;
    let mut gpu_bw = None;
    if roofline {
        let bw = ciliasim::bench::cpu_triad_bandwidth(
            ciliasim::bench::TRIAD_ARRAY_BYTES,
            seconds.min(10.0),
        )
        .context("the CPU triad")?;
        println!(
            "CPU triad ({} threads, 3 x {} MiB f64): {:.2} GB/s; roofline {:.1} MLUPS f32, {:.1} f64",
            rayon::current_num_threads(),
            ciliasim::bench::TRIAD_ARRAY_BYTES >> 20,
            bw / 1e9,
            ciliasim::bench::roofline_mlups(bw, 4),
            ciliasim::bench::roofline_mlups(bw, 8)
        );
        cpu_bw = Some(bw);
        if cfg.backends.iter().any(|b| b.is_gpu()) {
            let gpu = ciliasim::fluid::gpu::GpuDevice::open().context("opening the GPU adapter")?;
            let bw =
                ciliasim::fluid::gpu::bandwidth::copy_bandwidth(&gpu, 512 << 20, seconds.min(10.0))
                    .context("the GPU copy kernel")?;
            println!(
                "GPU copy on {}: {:.2} GB/s; roofline {:.1} MLUPS f32",
                gpu.adapter().name,
                bw / 1e9,
                ciliasim::bench::roofline_mlups(bw, 4)
            );
            gpu_bw = Some(bw);
        }
    }
    println!(
        "{}{}",
        BenchRow::HEADER,
        if roofline {
            "  roofline  % of it  triad GB/s"
        } else {
            ""
        }
    );
    for &size in &cfg.sizes {
        for &collision in &cfg.collisions {
            for &backend in &cfg.backends {
                // A CPU backend has no workgroup; a GPU one runs each size asked for.
                let sizes: Vec<Option<u32>> = if backend.is_gpu() && !workgroups.is_empty() {
                    workgroups.iter().map(|&w| Some(w)).collect()
                } else {
                    vec![None]
                };
                for workgroup in sizes {
                    let row = ciliasim::bench::measure_workgroup(
                        backend,
                        size,
                        collision,
                        cfg.warmup_steps,
                        cfg.min_seconds,
                        workgroup,
                        stores.filter(|_| !backend.is_gpu()),
                    )
                    .with_context(|| format!("benchmark of {} at {size:?}", backend.name()))?;
                    // The memory of a shared machine is not as fast from one minute to the
                    // next (its triad moved by half within an hour here): each CPU row is set
                    // against a triad taken right after it, beside the first one.
                    if cpu_bw.is_some() && !backend.is_gpu() {
                        cpu_bw = Some(
                            ciliasim::bench::cpu_triad_bandwidth(
                                ciliasim::bench::TRIAD_ARRAY_BYTES,
                                ROW_TRIAD_SECONDS.min(seconds),
                            )
                            .context("the CPU triad")?,
                        );
                    }
                    let bw = if backend.is_gpu() { gpu_bw } else { cpu_bw };
                    match bw {
                        Some(bw) => {
                            let top = ciliasim::bench::roofline_mlups(bw, backend.value_bytes());
                            println!(
                                "{row}  {top:>8.1}  {:>6.1} %  {:>10.1}",
                                100.0 * row.mlups / top,
                                bw / 1e9
                            );
                        }
                        None => println!("{row}"),
                    }
                }
            }
        }
    }
    Ok(())
}

/// The sizes of `bench --workgroup`: `all` for the candidates, otherwise numbers (each checked
/// against the adapter when its backend opens). At most 16, so a list cannot set the run's length.
fn parse_workgroups(list: &[String]) -> Result<Vec<u32>> {
    use ciliasim::fluid::gpu::workgroup::CANDIDATES;
    if list.iter().any(|w| w == "all") {
        return Ok(CANDIDATES.to_vec());
    }
    if list.len() > 16 {
        bail!(
            "--workgroup lists {} sizes; at most 16 are allowed",
            list.len()
        );
    }
    list.iter()
        .map(|w| {
            w.parse::<u32>().map_err(|_| {
                anyhow::anyhow!(
                    "--workgroup {w}: a workgroup size is a power of two from 32 to the adapter's \
                     limit, or `all`"
                )
            })
        })
        .collect()
}
