//! The `[units]` section, checked: the physical reference that turns lattice units into SI for
//! `ciliasim check` and `ciliasim plot --units si`. Part of [`super::plan`].
//!
//! The simulation itself runs in lattice units and never reads this section; it only says what
//! one cell and one step stand for. A reference length (in cells, by default the radius of the
//! first particle, else the cilium length, else the channel height) is `reference_length_m`
//! metres, and the lattice viscosity is the fluid's `viscosity_m2_s`; together they fix the
//! cell size dx and the time step dt = nu_lattice dx^2 / nu (see [`crate::units::Units`]).

use super::limits::{Bound, Check, MAX_COORDINATE};
use super::{SceneError, SceneSource};
use crate::units::Units;

/// Physical lengths accepted for the reference, metres: from a picometre to a kilometre. Within
/// it every derived scale (the force scale rho dx^4 / dt^2 included) stays far inside f64.
pub const REFERENCE_LENGTH_RANGE_M: (f64, f64) = (1e-12, 1e3);
/// Kinematic viscosities accepted, m^2/s (water is 1.0e-6, air 1.5e-5, glycerol 1.1e-3).
pub const VISCOSITY_RANGE_M2_S: (f64, f64) = (1e-12, 1e3);
/// Densities accepted, kg/m^3 (a rarefied gas to the densest metals and beyond).
pub const DENSITY_RANGE_KG_M3: (f64, f64) = (1e-6, 1e6);

/// What one cell and one step stand for, with the reference they were derived from.
#[derive(Clone, Debug, PartialEq)]
pub struct PhysicalScale {
    pub units: Units,
    /// The reference in words, for example `"particle[0].radius = 10 cells"`.
    pub reference: String,
    /// The reference length in cells.
    pub reference_length: f64,
    /// The reference length in metres.
    pub reference_length_m: f64,
    /// The fluid's kinematic viscosity in lattice units and in m^2/s.
    pub viscosity_lattice: f64,
    pub viscosity_m2_s: f64,
    /// The fluid's density, kg/m^3, which the lattice rest density stands for.
    pub density_kg_m3: f64,
}

/// The physical scale of a scene alone, without planning the run (no memory check, no bodies
/// built): what `plot --units si` needs from the scene text stored in a results file. The fluid
/// section is checked as `check` checks it, with the loosest speed limit.
pub fn physical_scale(src: &SceneSource) -> Result<PhysicalScale, SceneError> {
    let check = Check { file: &src.origin };
    let f = super::fluid::plan_fluid(&check, &src.scene.fluid, crate::lattice::CS2.sqrt())?;
    plan_units(&check, src, f.collision.viscosity(), f.rho0)
}

/// Checks `[units]` for a fluid of lattice viscosity `nu_lattice` and rest density `rho0`.
pub(super) fn plan_units(
    check: &Check,
    src: &SceneSource,
    nu_lattice: f64,
    rho0: f64,
) -> Result<PhysicalScale, SceneError> {
    let s = &src.scene;
    let u = &s.units;
    let (reference, default_length) = if let Some(p) = s.particles.first() {
        let r = p
            .radius
            .unwrap_or(crate::solid::ShellSpec::default().radius);
        (format!("particle[0].radius = {r} cells"), r)
    } else if let Some(c) = &s.cilia {
        let l = c
            .length
            .unwrap_or(crate::solid::CiliumSpec::default().length);
        (format!("cilia.length = {l} cells"), l)
    } else {
        let h = s.domain.size[1] as f64;
        (
            format!("domain.size[1] = {h} cells (the channel height)"),
            h,
        )
    };
    let (length, reference) = match u.reference_length {
        Some(l) => (l, format!("units.reference_length = {l} cells")),
        None => (default_length, reference),
    };
    let length = check.number(
        "units.reference_length",
        length,
        Bound::Open(0.0),
        Bound::Closed(MAX_COORDINATE),
        &format!(
            "a positive length in cells, at most {MAX_COORDINATE:e} (default: the radius of \
             particle[0], else cilia.length, else domain.size[1])"
        ),
    )?;
    let in_range = |key: &str, v: f64, (lo, hi): (f64, f64), what: &str| {
        check.number(
            key,
            v,
            Bound::Closed(lo),
            Bound::Closed(hi),
            &format!("{what} in [{lo:e}, {hi:e}]"),
        )
    };
    let metres = in_range(
        "units.reference_length_m",
        u.reference_length_m,
        REFERENCE_LENGTH_RANGE_M,
        "a length in metres",
    )?;
    let nu = in_range(
        "units.viscosity_m2_s",
        u.viscosity_m2_s,
        VISCOSITY_RANGE_M2_S,
        "a kinematic viscosity in m^2/s (water: 1.0e-6)",
    )?;
    let rho = in_range(
        "units.density_kg_m3",
        u.density_kg_m3,
        DENSITY_RANGE_KG_M3,
        "a density in kg/m^3 (water: 1000)",
    )?;
    let dx = metres / length;
    if !(dx.is_finite() && dx > 0.0) {
        return Err(check.invalid(
            "units.reference_length_m",
            format!("{metres:?}"),
            format!("a length that gives a finite, positive cell size over {length} cells"),
        ));
    }
    Ok(PhysicalScale {
        units: Units::from_viscosity(dx, nu_lattice, nu, rho / rho0),
        reference,
        reference_length: length,
        reference_length_m: metres,
        viscosity_lattice: nu_lattice,
        viscosity_m2_s: nu,
        density_kg_m3: rho,
    })
}
