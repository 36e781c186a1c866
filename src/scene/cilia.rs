//! The `[cilia]` and `[actuation]` sections, checked: the cilium spec and its node counts,
//! where the pattern stands in the box, and the tip drive with its frequency bound. Part of
//! [`super::bodies`], which builds the probes and counts the memory of all bodies.

use super::SceneError;
use super::limits::{
    Bound, Check, MAX_ANGULAR_FREQUENCY, MAX_BODY_NODES, MAX_COORDINATE, MIN_BODY_SPACING,
};
use crate::solid::{CiliumSpec, SquarePattern, TipActuation};
use crate::units::BeamProperties;
use glam::DVec3;

/// Nodes and springs of a cilium block of `across` x `along` x `across` nodes: 3 axial and 6
/// face-diagonal neighbours per node, counted once per pair (as `build_lattice_block` joins them).
/// `None` above [`MAX_BODY_NODES`] nodes (or for fewer than 2 nodes along an axis).
pub(super) fn cilium_counts(across: u64, along: u64) -> Option<(u64, u64)> {
    let (a, l) = (across, along);
    let nodes = a.checked_mul(a)?.checked_mul(l)?;
    if nodes > MAX_BODY_NODES || a < 2 || l < 2 {
        return None;
    }
    let axial = (a - 1) * a * l * 2 + a * a * (l - 1);
    let diagonal = 2 * ((a - 1) * (l - 1) * a * 2 + (a - 1) * (a - 1) * l);
    Some((nodes, axial.checked_add(diagonal)?))
}

/// The checked cilia section and the per-cilium counts.
pub(super) struct CiliaCheck {
    pub spec: CiliumSpec,
    pub pattern: SquarePattern,
    pub nodes: u64,
    pub springs: u64,
}

pub(super) fn plan_cilia(
    check: &Check,
    c: &super::CiliaConfig,
    size: [usize; 3],
    periodic: [bool; 3],
) -> Result<CiliaCheck, SceneError> {
    let d = CiliumSpec::default();
    let height = size[1] as f64;
    let length = |key: &str, v: f64, what: &str| {
        check.number(
            key,
            v,
            Bound::Open(0.0),
            Bound::Closed(MAX_COORDINATE),
            &format!("a positive, finite {what} up to {MAX_COORDINATE:e}"),
        )
    };
    // Moduli and densities have no bound of their own: the substep bound refuses a cilium too
    // stiff or too light to integrate, with the reason.
    let positive = |key: &str, v: f64, what: &str| {
        check.number(
            key,
            v,
            Bound::Open(0.0),
            Bound::None,
            &format!("a positive, finite {what}"),
        )
    };
    let spec = CiliumSpec {
        length: length("cilia.length", c.length.unwrap_or(d.length), "length")?,
        width: length("cilia.width", c.width.unwrap_or(d.width), "width")?,
        node_spacing: check.number(
            "cilia.node_spacing",
            c.node_spacing.unwrap_or(d.node_spacing),
            Bound::Closed(MIN_BODY_SPACING),
            Bound::Closed(MAX_COORDINATE),
            &format!(
                "a finite node spacing of at least {MIN_BODY_SPACING} cells: the fluid resolves \
                 nothing finer, and the solid's substeps grow as the spacing shrinks"
            ),
        )?,
        youngs_modulus: positive(
            "cilia.youngs_modulus",
            c.youngs_modulus.unwrap_or(d.youngs_modulus),
            "Young's modulus",
        )?,
        density: positive("cilia.density", c.density.unwrap_or(d.density), "density")?,
        tilt_deg: check.number(
            "cilia.tilt_deg",
            c.tilt_deg.unwrap_or(d.tilt_deg),
            Bound::Open(-90.0),
            Bound::Open(90.0),
            "a tilt from the wall normal strictly between -90 and 90 degrees",
        )?,
        surface_weighting: c.surface_weighting.unwrap_or(d.surface_weighting),
    };
    let (across, along) = spec.node_counts().map_err(|e| {
        let text = e.to_string();
        let key = if text.contains("width") {
            "cilia.width"
        } else if text.contains("length") {
            "cilia.length"
        } else {
            "cilia.node_spacing"
        };
        check.invalid(key, format!("{spec:?}"), text)
    })?;
    let Some((nodes, springs)) = cilium_counts(across as u64, along as u64) else {
        return Err(check.invalid(
            "cilia.node_spacing",
            format!("{:?}", spec.node_spacing),
            format!(
                "a node spacing that gives at most {MAX_BODY_NODES} nodes a cilium; width {} and length {} \
                 at this spacing give {across} x {across} x {along}",
                spec.width, spec.length
            ),
        ));
    };
    if spec.length >= height {
        return Err(check.invalid(
            "cilia.length",
            format!("{:?}", spec.length),
            format!("a length below the box height {height}"),
        ));
    }
    let p = c.pattern;
    if p.count[0] == 0 || p.count[1] == 0 {
        return Err(check.invalid(
            "cilia.pattern.count",
            format!("{:?}", p.count),
            "at least one cilium along each axis",
        ));
    }
    if !(p.spacing.is_finite() && p.spacing > spec.width) {
        return Err(check.invalid(
            "cilia.pattern.spacing",
            format!("{:?}", p.spacing),
            format!(
                "a finite spacing above the cilium width {} so that cilia do not overlap",
                spec.width
            ),
        ));
    }
    check.position("cilia.pattern.origin", p.origin)?;
    if p.origin[1] != 0.0 {
        return Err(check.invalid(
            "cilia.pattern.origin",
            format!("{:?}", p.origin),
            "a base on the bottom wall, origin[1] = 0",
        ));
    }
    // The bases must stand in the box: along x (count[0]) and z (count[1]), from the first base
    // centre to the last; on a periodic axis the last cilium must also clear the image of the
    // first, on a walled one the walls.
    for (k, a) in [(0, 0), (1, 2)] {
        let l = size[a] as f64;
        let first = p.origin[a];
        let span = (p.count[k] - 1) as f64 * p.spacing;
        let last = first + span;
        let half = spec.width / 2.0;
        let fits = if periodic[a] {
            first >= 0.0 && last < l && l - span > spec.width
        } else {
            first - half >= 0.0 && last + half <= l
        };
        if !fits {
            let axis = ["x", "y", "z"][a];
            return Err(check.invalid(
                "cilia.pattern.count",
                format!("{:?} at spacing {} from origin {:?}", p.count, p.spacing, p.origin),
                format!(
                    "cilia whose bases lie in the box along {axis} (length {l}): these span {first} to {last}{}",
                    if periodic[a] {
                        format!(
                            ", and along a periodic axis the last must clear the image of the first by more \
                             than the width {}",
                            spec.width
                        )
                    } else {
                        format!(", and must clear the walls by half the width {half}")
                    }
                ),
            ));
        }
    }
    Ok(CiliaCheck {
        spec,
        pattern: p,
        nodes,
        springs,
    })
}

pub(super) fn plan_actuation(
    check: &Check,
    a: &super::ActuationConfig,
    spec: &CiliumSpec,
    viscosity: f64,
    density: f64,
) -> Result<(TipActuation, f64), SceneError> {
    let nominal = BeamProperties {
        youngs_modulus: spec.youngs_modulus,
        width: spec.width,
        length: spec.length,
    };
    let beam = match a.bending_stiffness.as_str() {
        "nominal" => nominal,
        "lattice" => {
            let ei = crate::solid::cilium::effective_bending_stiffness(spec)
                .map_err(|e| check.invalid("cilia", format!("{spec:?}"), e.to_string()))?;
            BeamProperties {
                youngs_modulus: ei / nominal.second_moment(),
                ..nominal
            }
        }
        other => {
            return Err(check.invalid(
                "actuation.bending_stiffness",
                format!("\"{other}\""),
                "\"nominal\" (E b^4 / 12) or \"lattice\"",
            ));
        }
    };
    let zeta = crate::units::drag_coefficient(viscosity, density);
    let (omega, key) = match (a.sperm_number, a.angular_frequency) {
        (Some(sp), None) if sp > 0.0 && sp.is_finite() => (
            crate::units::angular_frequency_from_sperm_number(sp, &beam, zeta),
            "actuation.sperm_number",
        ),
        (None, Some(w)) if w >= 0.0 && w.is_finite() => (w, "actuation.angular_frequency"),
        (Some(_), Some(_)) | (None, None) => {
            return Err(check.invalid(
                "actuation.sperm_number",
                if a.sperm_number.is_some() {
                    "given with actuation.angular_frequency"
                } else {
                    "missing, and so is actuation.angular_frequency"
                },
                "exactly one of sperm_number and angular_frequency",
            ));
        }
        (sp, w) => {
            let key = if sp.is_some() {
                "actuation.sperm_number"
            } else {
                "actuation.angular_frequency"
            };
            return Err(check.invalid(
                key,
                format!("{:?}", sp.or(w)),
                "a positive, finite sperm number or a non-negative, finite angular frequency",
            ));
        }
    };
    if !(omega.is_finite() && omega <= MAX_ANGULAR_FREQUENCY) {
        return Err(check.invalid(
            key,
            format!(
                "{:?} (omega = {omega:e} per step)",
                a.sperm_number.or(a.angular_frequency).unwrap_or_default()
            ),
            "an actuation of angular frequency at most pi per step: the tip force cannot oscillate \
             faster than the Nyquist frequency of the fluid step",
        ));
    }
    let force = match (a.amplitude, a.force) {
        (Some(amp), None) if amp.is_finite() => {
            crate::units::force_from_dimensionless_amplitude(amp, &beam)
        }
        (None, Some(f)) if f.is_finite() => f,
        (amp, force) => {
            let key = if force.is_some() && amp.is_none() {
                "actuation.force"
            } else {
                "actuation.amplitude"
            };
            return Err(check.invalid(
                key,
                format!("{amp:?} / force {force:?}"),
                "exactly one finite value of amplitude (dimensionless A) or force",
            ));
        }
    };
    if !force.is_finite() {
        return Err(check.invalid(
            "actuation.amplitude",
            format!("{:?}", a.amplitude),
            "an amplitude whose force a = 3 A E I / L^2 is finite",
        ));
    }
    let drive = TipActuation::new(force, omega, DVec3::from_array(a.direction)).map_err(|e| {
        check.invalid(
            "actuation.direction",
            format!("{:?}", a.direction),
            e.to_string(),
        )
    })?;
    Ok((drive, crate::units::sperm_number(omega, &beam, zeta)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solid::build_cilium;

    #[test]
    fn the_counted_nodes_and_springs_are_those_the_builder_makes() {
        for (width, length) in [(4.0, 16.0), (4.0, 40.0), (8.0, 12.0)] {
            let spec = CiliumSpec {
                width,
                length,
                ..CiliumSpec::default()
            };
            let (across, along) = spec.node_counts().expect("whole multiples");
            let built = build_cilium(&spec, DVec3::ZERO).expect("builds");
            assert_eq!(
                cilium_counts(across as u64, along as u64),
                Some((
                    built.network.node_count() as u64,
                    built.network.spring_count() as u64
                ))
            );
        }
        assert_eq!(cilium_counts(u64::MAX, 3), None, "no overflow, no panic");
        assert_eq!(cilium_counts(1 << 20, 1 << 20), None);
    }
}
