//! The `[gravity]` section, checked, and what gravity does to a run. Part of [`super::plan`].
//!
//! Gravity is the scene's acceleration g, in cells per step squared. What it acts on, decided
//! here and written down in the README:
//! - The free particles, as their weight less the buoyancy of the fluid they displace: a
//!   constant force m (1 - rho_0 / rho_s) g on every node of mass m of a shell of density rho_s,
//!   (rho_s - rho_0) V_s g on the particle (`crate::solid::shell` derives it). The fluid itself
//!   is given no weight: without it there is no hydrostatic pressure to balance, and the
//!   buoyancy is carried by the excess density alone.
//! - Not the cilia: they stand anchored on the wall, which would carry their weight, and the
//!   thesis's cilia have the fluid's density (neutrally buoyant). A scene whose cilia are denser
//!   or lighter than the fluid is warned that their weight is left out.
//! - Not fixed or prescribed particles, whose motion is imposed.
//!
//! Along each periodic axis, the particles' total excess weight is given back to the fluid as a
//! uniform body force spread over all its cells (the inside of the shells too), so that fluid plus
//! particles feel no net force along that axis and the periodic frame keeps zero total momentum:
//! the mean pressure gradient that the bottom of a closed vessel would set up, as in the
//! textbook sedimentation through a periodic array. Along a walled axis the walls carry the
//! weight and nothing is given back. This is automatic, shown by `ciliasim check` and by the
//! stage list (`Stage::GravityBalance`), and adds to the scene's own body force.
//!
//! Refused: a g that is not finite or is zero (leave `[gravity]` out instead), |g| above
//! run.max_speed (a node accelerating at g from rest would pass that speed within one step), a
//! scene without a free particle (nothing to act on), uncoupled bodies (`solid.coupled = false`:
//! without the fluid's drag a weight accelerates a particle without bound), and a particle whose
//! Stokes settling speed F / (6 pi mu R) reaches run.max_speed. A particle of the fluid's density
//! feels no net force; the scene is warned, not refused, so that a density sweep may pass through it.

use super::SceneError;
use super::bodies::{BodiesPlan, ParticleMotion};
use super::limits::{Check, norm};
use super::plan::SPEED_WARNING;
use crate::solid::shell::{shell_thickness, shell_volume};

/// Gravity as a run applies it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GravityPlan {
    /// The acceleration, cells per step squared.
    pub g: [f64; 3],
    /// The rest density rho_0 of the fluid, whose buoyancy is taken off the weight.
    pub fluid_density: f64,
    /// The axes along which the particles' excess weight is given back to the fluid: the
    /// periodic ones along which g has a component.
    pub balanced: [bool; 3],
}

impl GravityPlan {
    /// Whether any of the weight is given back to the fluid.
    pub fn is_balanced(&self) -> bool {
        self.balanced.iter().any(|b| *b)
    }

    /// The force on a free node of mass `mass` in a body of density `density`: its weight less
    /// the buoyancy of the fluid it displaces, m (1 - rho_0 / rho) g.
    pub fn node_force(&self, mass: f64, density: f64) -> [f64; 3] {
        let excess = mass * (1.0 - self.fluid_density / density);
        self.g.map(|g| excess * g)
    }

    /// One line for `ciliasim check`.
    pub fn describe(&self, free_particles: usize) -> String {
        let axes: Vec<&str> = ["x", "y", "z"]
            .iter()
            .zip(self.balanced)
            .filter(|(_, b)| *b)
            .map(|(a, _)| *a)
            .collect();
        let balance = if axes.is_empty() {
            "the walls carry it".to_string()
        } else {
            format!(
                "along the periodic {} it is given back to the fluid as a uniform body force",
                axes.join(", ")
            )
        };
        format!(
            "g = {:?} on {free_particles} free particle(s), (rho_s - rho_0) V_shell g each (weight less \
             buoyancy); {balance}",
            self.g
        )
    }
}

/// Checks `[gravity]` against the bodies it would act on. `bodies` is the planned bodies (their
/// `gravity` is not read); `nu` and `rho0` are the fluid's, `max_speed` is run.max_speed.
#[expect(
    clippy::too_many_arguments,
    reason = "the fluid, box and body values the checks need, passed plainly"
)]
pub(super) fn plan_gravity(
    check: &Check,
    g: [f64; 3],
    bodies: Option<&BodiesPlan>,
    periodic: [bool; 3],
    rho0: f64,
    nu: f64,
    max_speed: f64,
    warnings: &mut Vec<String>,
) -> Result<GravityPlan, SceneError> {
    let magnitude = norm(g);
    if !(g.iter().all(|c| c.is_finite()) && magnitude > 0.0 && magnitude <= max_speed) {
        return Err(check.invalid(
            "gravity.g",
            format!("{g:?}"),
            format!(
                "a finite, non-zero acceleration [gx, gy, gz] in cells per step squared, of magnitude at most \
                 run.max_speed = {max_speed} (a node accelerated at g passes that speed within one step); \
                 leave [gravity] out for none"
            ),
        ));
    }
    let free: Vec<_> = bodies
        .iter()
        .flat_map(|b| b.particles.iter().enumerate())
        .filter(|(_, p)| p.motion == ParticleMotion::Free)
        .collect();
    if free.is_empty() {
        return Err(check.invalid(
            "gravity",
            format!("g = {g:?}"),
            "a scene with at least one free [[particle]] (motion = \"free\") for gravity to act on: it \
             weighs free particles only (not cilia, fixed or prescribed particles, nor the fluid)",
        ));
    }
    if bodies.is_some_and(|b| !b.coupled) {
        return Err(check.invalid(
            "gravity",
            format!("g = {g:?} with solid.coupled = false"),
            "coupled bodies: gravity is a particle's weight less the fluid's buoyancy, and without the \
             fluid's drag it would accelerate the particle without bound",
        ));
    }
    if let Some((spec, _)) = bodies.and_then(|b| b.cilia.as_ref())
        && spec.density != rho0
    {
        warnings.push(format!(
            "gravity: the cilia (density {}) are not weighed; gravity acts on the free particles only, \
             and cilia anchored to the wall are taken as neutrally buoyant (fluid density {rho0})",
            spec.density
        ));
    }
    // The Stokes settling speed of an isolated sphere is the fastest a particle settles: its
    // neighbours' images in a periodic box (K > 1) and walls both slow it.
    // The default thickness measures a geodesic sphere: once per level and radius.
    let mut thicknesses: Vec<((u32, u64), f64)> = Vec::new();
    for (n, p) in free {
        let s = &p.spec;
        let shape = (s.subdivisions, s.radius.to_bits());
        let h = match (s.thickness, thicknesses.iter().find(|(k, _)| *k == shape)) {
            (Some(h), _) => h,
            (None, Some((_, h))) => *h,
            (None, None) => {
                let h = shell_thickness(s);
                thicknesses.push((shape, h));
                h
            }
        };
        let force = (s.density - rho0).abs() * shell_volume(s.radius, h) * magnitude;
        let speed = force / (6.0 * std::f64::consts::PI * rho0 * nu * s.radius);
        if speed >= max_speed {
            return Err(check.invalid(
                "gravity.g",
                format!("{g:?}"),
                format!(
                    "a smaller acceleration: particle[{n}] (density {}, fluid {rho0}) would settle at about \
                     {speed:.3} (Stokes, F / (6 pi mu R) with F = |rho_s - rho_0| V_shell |g|), at or above \
                     run.max_speed = {max_speed}",
                    s.density
                ),
            ));
        }
        if speed > SPEED_WARNING {
            warnings.push(format!(
                "gravity: particle[{n}] may settle at up to {speed:.3} (Stokes); above {SPEED_WARNING} \
                 compressibility errors grow as Ma^2"
            ));
        }
        if s.density == rho0 {
            warnings.push(format!(
                "gravity: particle[{n}] has the fluid's density {rho0}, so its weight and buoyancy cancel"
            ));
        }
    }
    let balanced = std::array::from_fn(|a| periodic[a] && g[a] != 0.0);
    Ok(GravityPlan {
        g,
        fluid_density: rho0,
        balanced,
    })
}
