//! The `[fluid]` section, checked: rest density, relaxation, collision operator, precision and the
//! driving of the fluid (body force, its oscillation, the initial flow). Part of [`super::plan`].
//!
//! Every number is finite and within a range stated with its reason in `limits.rs`; the operator
//! is refused here when the fluid backend would refuse it, so that `check` and `run` agree. The
//! thermal fluctuations (`kt`, `noise_seed`) are checked here too.

use super::limits::{Bound, Check, DENSITY_RANGE, MAX_ANGULAR_FREQUENCY, MAX_TAU, norm};

/// The TRT magic parameters accepted. With tau at most `MAX_TAU` the odd relaxation time
/// tau- = 1/2 + magic / (tau - 1/2) then stays measurably above the stability limit 1/2.
const MAGIC_RANGE: (f64, f64) = (1e-6, 1e3);
use super::plan::Precision;
use super::{FluidConfig, SceneError};
use crate::fluid::Collision;
use crate::fluid::collision::MrtRates;
use crate::fluid::fluctuations::Fluctuations;
use crate::fluid::gpu::Streaming;

/// The MRT rates of `[fluid]`: each key given is finite and in (0, 2), the others take the
/// d'Humieres et al. (2002) values; `mrt_magic` sets s_q and s_m in place of their keys.
fn plan_mrt_rates(check: &Check, f: &FluidConfig, tau: f64) -> Result<MrtRates, SceneError> {
    let paper = MrtRates::DHUMIERES_2002;
    let rate = |key: &str, given: Option<f64>, default: f64| match given {
        None => Ok(default),
        Some(v) => check.number(
            key,
            v,
            Bound::Open(0.0),
            Bound::Open(2.0),
            "a relaxation rate in (0, 2): at 0 the moment never relaxes, at 2 and beyond it is \
             over-relaxed without damping and the run diverges",
        ),
    };
    let mut rates = MrtRates {
        s_e: rate("fluid.mrt_s_e", f.mrt_s_e, paper.s_e)?,
        s_epsilon: rate("fluid.mrt_s_epsilon", f.mrt_s_epsilon, paper.s_epsilon)?,
        s_q: rate("fluid.mrt_s_q", f.mrt_s_q, paper.s_q)?,
        s_pi: rate("fluid.mrt_s_pi", f.mrt_s_pi, paper.s_pi)?,
        s_m: rate("fluid.mrt_s_m", f.mrt_s_m, paper.s_m)?,
    };
    if let Some(magic) = f.mrt_magic {
        if f.mrt_s_q.is_some() || f.mrt_s_m.is_some() {
            return Err(check.invalid(
                "fluid.mrt_magic",
                format!("{magic:?}"),
                "either fluid.mrt_magic or the rates fluid.mrt_s_q and fluid.mrt_s_m, not both: the \
                 magic parameter sets those two rates",
            ));
        }
        let (lo, hi) = MAGIC_RANGE;
        let magic = check.number(
            "fluid.mrt_magic",
            magic,
            Bound::Closed(lo),
            Bound::Closed(hi),
            &format!(
                "a magic parameter in [{lo:e}, {hi:e}]: Lambda = (tau - 1/2)(1/s_q - 1/2) is of order 0.1 \
                 (3/16 puts half-way walls mid-link), and far outside it s_q and s_m sit at the stability \
                 limit or hardly relax"
            ),
        )?;
        let with_magic = MrtRates::dhumieres_with_magic(tau, magic);
        rates.s_q = with_magic.s_q;
        rates.s_m = with_magic.s_m;
    }
    Ok(rates)
}

/// The checked fluid section.
pub(super) struct FluidPlan {
    pub collision: Collision,
    pub precision: Option<Precision>,
    pub streaming: Streaming,
    pub rho0: f64,
    pub body_force: [f64; 3],
    pub body_force_omega: f64,
    pub initial_velocity: [f64; 3],
    pub fluctuations: Option<Fluctuations>,
    pub workgroup: Option<u32>,
    pub warnings: Vec<String>,
}

/// Checks `[fluid]`; `max_speed` is run.max_speed, which bounds what one step of the body force
/// may add to the velocity.
pub(super) fn plan_fluid(
    check: &Check,
    f: &FluidConfig,
    max_speed: f64,
) -> Result<FluidPlan, SceneError> {
    let mut warnings = Vec::new();
    let (lo, hi) = DENSITY_RANGE;
    let rho0 = check.number(
        "fluid.density",
        f.density,
        Bound::Closed(lo),
        Bound::Closed(hi),
        &format!(
            "a rest density in [{lo:e}, {hi:e}]: lattice units put it near 1, and far from it f32 \
             populations underflow or the mass sums overflow"
        ),
    )?;
    let (tau, tau_key, tau_value) = match (f.viscosity, f.tau) {
        (Some(_), Some(_)) => {
            return Err(check.invalid(
                "fluid.tau",
                format!("{:?}", f.tau),
                "give either fluid.viscosity or fluid.tau, not both",
            ));
        }
        (Some(nu), None) => (
            Collision::tau_for_viscosity(nu),
            "fluid.viscosity",
            format!("{nu:?}"),
        ),
        (None, Some(t)) => (t, "fluid.tau", format!("{t:?}")),
        (None, None) => (1.0, "fluid.tau", "1".into()),
    };
    if !(tau.is_finite() && tau > 0.5 && tau <= MAX_TAU) {
        return Err(check.invalid(
            tau_key,
            tau_value,
            format!(
                "tau in (1/2, {MAX_TAU}], i.e. a positive viscosity up to {} (this value gives tau = {tau}); \
                 tau = 1/2 is the stability limit, and beyond {MAX_TAU} the collision barely relaxes",
                (MAX_TAU - 0.5) / 3.0
            ),
        ));
    }
    let collision = match f.collision.as_str() {
        "bgk" => Collision::Bgk { tau },
        "trt" => {
            let (lo, hi) = MAGIC_RANGE;
            let magic = check.number(
                "fluid.trt_magic",
                f.trt_magic,
                Bound::Closed(lo),
                Bound::Closed(hi),
                &format!(
                    "a magic parameter in [{lo:e}, {hi:e}]: Lambda = (tau+ - 1/2)(tau- - 1/2) is of order \
                     0.1 (3/16 puts half-way walls mid-link, 1/4 is the most stable), and far outside it the \
                     odd modes relax at the stability limit or hardly at all"
                ),
            )?;
            Collision::Trt { tau, magic }
        }
        "ladd" => Collision::Ladd {
            lambda_shear: -1.0 / tau,
            lambda_bulk: f.bulk_eigenvalue,
        },
        "mrt" => Collision::Mrt {
            tau,
            rates: plan_mrt_rates(check, f, tau)?,
        },
        other => {
            return Err(check.invalid(
                "fluid.collision",
                format!("\"{other}\""),
                "\"bgk\", \"trt\", \"ladd\" or \"mrt\"",
            ));
        }
    };
    if let Err(reason) = collision.check_stable() {
        let (key, value) = if reason.contains("bulk") {
            ("fluid.bulk_eigenvalue", format!("{:?}", f.bulk_eigenvalue))
        } else if reason.contains("magic") {
            ("fluid.trt_magic", format!("{:?}", f.trt_magic))
        } else {
            (tau_key, tau_value.clone())
        };
        return Err(check.invalid(
            key,
            value,
            format!("{reason} (tau > 1/2 is needed for a positive viscosity)"),
        ));
    }
    if tau < 0.51 {
        warnings.push(format!(
            "tau = {tau:.4} is close to the stability limit 1/2; expect oscillations unless the flow is very slow"
        ));
    }
    if let Collision::Trt { tau, magic } = collision
        && tau < 0.505
    {
        warnings.push(format!(
            "TRT at tau = {tau:.4}: its odd modes relax with tau- = {:.1}, barely at all; a Taylor-Green vortex at \
             U = 0.05 blew up within 1100 steps at tau = 0.501 where BGK and Ladd held (tests/stability.rs)",
            0.5 + magic / (tau - 0.5)
        ));
    }
    if let Collision::Mrt { tau, rates } = collision
        && tau < 0.505
    {
        warnings.push(format!(
            "MRT at tau = {tau:.4}: the shear moments relax with s_nu = {:.4}, near the limit 2, while the \
             ghost moments keep their own rates (s_q = {:.3}, s_m = {:.3})",
            1.0 / tau,
            rates.s_q,
            rates.s_m
        ));
    }
    let precision = match f.precision.as_deref() {
        None => None,
        Some("f32") => Some(Precision::F32),
        Some("f64") => Some(Precision::F64),
        Some("f16") => Some(Precision::F16),
        Some(other) => {
            return Err(check.invalid(
                "fluid.precision",
                format!("\"{other}\""),
                "\"f32\", \"f64\" or \"f16\" (16-bit storage, GPU backend only)",
            ));
        }
    };
    let streaming = match f.streaming.as_deref() {
        None | Some("two-lattices") => Streaming::TwoLattices,
        Some("in-place") => Streaming::InPlace,
        Some(other) => {
            return Err(check.invalid(
                "fluid.streaming",
                format!("\"{other}\""),
                "\"two-lattices\" or \"in-place\" (one lattice overwritten in place)",
            ));
        }
    };
    for (key, v) in [
        ("fluid.body_force", f.body_force),
        ("fluid.initial_velocity", f.initial_velocity),
    ] {
        if !v.iter().all(|x| x.is_finite()) {
            return Err(check.invalid(key, format!("{v:?}"), "finite numbers"));
        }
    }
    // One step of the force alone changes the velocity by F / rho0.
    let kick = norm(f.body_force) / rho0;
    if kick >= max_speed {
        return Err(check.invalid(
            "fluid.body_force",
            format!("{:?}", f.body_force),
            format!(
                "a force density below rho0 * run.max_speed = {}: one step of this force alone would \
                 accelerate the fluid by {kick:.3e}, past run.max_speed",
                rho0 * max_speed
            ),
        ));
    }
    let body_force_omega = check.number(
        "fluid.body_force_omega",
        f.body_force_omega,
        Bound::Closed(0.0),
        Bound::Closed(MAX_ANGULAR_FREQUENCY),
        "an angular frequency in [0, pi] per step: a force cannot oscillate faster than the Nyquist \
         frequency of the time step",
    )?;
    let fluctuations = plan_fluctuations(check, f, collision, rho0, max_speed)?;
    let workgroup = match f.workgroup {
        None => None,
        Some(w) => {
            use crate::fluid::gpu::workgroup::{MAX, MIN};
            let size = u32::try_from(w)
                .ok()
                .filter(|s| s.is_power_of_two() && (MIN..=MAX).contains(s));
            Some(size.ok_or_else(|| {
                check.invalid(
                    "fluid.workgroup",
                    w,
                    format!(
                        "a power of two from {MIN} to {MAX} threads (the GPU adapter's own limit \
                         is checked when the run opens it)"
                    ),
                )
            })?)
        }
    };
    Ok(FluidPlan {
        collision,
        precision,
        streaming,
        rho0,
        body_force: f.body_force,
        body_force_omega,
        initial_velocity: f.initial_velocity,
        fluctuations,
        workgroup,
        warnings,
    })
}

/// The peak of the thermal speed the guard must tolerate, in thermal speeds sqrt(kT / rho): the
/// largest of 10^9 Gaussian values (cells times checked steps) lies near 6 standard deviations.
pub const THERMAL_PEAK: f64 = 6.0;

/// Checks `fluid.kt` and `fluid.noise_seed`.
fn plan_fluctuations(
    check: &Check,
    f: &FluidConfig,
    collision: Collision,
    rho0: f64,
    max_speed: f64,
) -> Result<Option<Fluctuations>, SceneError> {
    let Some(kt) = f.kt else {
        if let Some(seed) = f.noise_seed {
            return Err(check.invalid(
                "fluid.noise_seed",
                seed,
                "a seed only together with fluid.kt, which turns thermal fluctuations on",
            ));
        }
        return Ok(None);
    };
    let seed = match f.noise_seed {
        None => 1,
        Some(s) => u32::try_from(s).map_err(|_| {
            check.invalid(
                "fluid.noise_seed",
                s,
                "an integer from 0 to 2^32 - 1 = 4294967295",
            )
        })?,
    };
    let fluctuations = Fluctuations { kt, seed };
    if let Err(reason) = fluctuations.check(rho0, &collision.into()) {
        let allowed = if collision.name() == "mrt" {
            format!("{reason}; choose fluid.collision = \"bgk\", \"trt\" or \"ladd\"")
        } else {
            format!(
                "{reason}; give a thermal energy in (0, {} x fluid.density]",
                crate::fluid::fluctuations::MAX_KT_OVER_RHO
            )
        };
        return Err(check.invalid("fluid.kt", format!("{kt:?}"), allowed));
    }
    let peak = THERMAL_PEAK * (kt / rho0).sqrt();
    if peak >= max_speed {
        return Err(check.invalid(
            "fluid.kt",
            format!("{kt:?}"),
            format!(
                "a thermal energy whose thermal speed sqrt(kT / rho0) = {:.3e}, times {THERMAL_PEAK} for                  its peaks, stays below run.max_speed = {max_speed}: otherwise the stability guard                  stops the run on an ordinary thermal fluctuation (raise run.max_speed or lower fluid.kt)",
                (kt / rho0).sqrt()
            ),
        ));
    }
    Ok(Some(fluctuations))
}
