//! The driving force of the cilia: a (t) = a cos(2 pi f t) along a fixed direction, applied to
//! each cilium's free end and shared equally among its tip nodes (thesis section 3.5).
//!
//! Amplitude and frequency come from the dimensionless amplitude A and the sperm number Sp
//! through `crate::units`. Time is in LB steps; the stepper passes the time of each substep's
//! force evaluation. This file computes forces only and never moves a node.

use glam::DVec3;

use crate::units::{self, BeamProperties};

use super::SolidError;

/// An oscillating tip force a cos(omega t + phase) along `direction`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TipActuation {
    direction: DVec3,
    amplitude: f64,
    angular_frequency: f64,
    phase: f64,
}

impl TipActuation {
    /// From the force amplitude `a`, the angular frequency omega = 2 pi f and a direction (any
    /// length; it is normalised).
    pub fn new(
        amplitude: f64,
        angular_frequency: f64,
        direction: DVec3,
    ) -> Result<Self, SolidError> {
        let invalid = |reason: String| SolidError::InvalidSpec {
            what: "tip actuation",
            reason,
        };
        if !amplitude.is_finite() {
            return Err(invalid(format!("amplitude {amplitude} is not finite")));
        }
        if !(angular_frequency.is_finite() && angular_frequency >= 0.0) {
            return Err(invalid(format!(
                "angular frequency {angular_frequency} must be >= 0"
            )));
        }
        let direction = direction
            .try_normalize()
            .ok_or_else(|| invalid(format!("direction {direction} has no length")))?;
        Ok(Self {
            direction,
            amplitude,
            angular_frequency,
            phase: 0.0,
        })
    }

    /// From the scene's dimensionless numbers: a = 3 A E I / L^2 and omega = (Sp / L)^4 E I / zeta
    /// with zeta = 4 pi nu rho, for a fluid of kinematic viscosity `viscosity` and density
    /// `fluid_density`.
    pub fn from_dimensionless(
        sperm_number: f64,
        dimensionless_amplitude: f64,
        beam: &BeamProperties,
        viscosity: f64,
        fluid_density: f64,
        direction: DVec3,
    ) -> Result<Self, SolidError> {
        let zeta = units::drag_coefficient(viscosity, fluid_density);
        let omega = units::angular_frequency_from_sperm_number(sperm_number, beam, zeta);
        let a = units::force_from_dimensionless_amplitude(dimensionless_amplitude, beam);
        Self::new(a, omega, direction)
    }

    /// The same actuation shifted by `phase` radians (for metachronal arrays).
    pub fn with_phase(self, phase: f64) -> Self {
        Self { phase, ..self }
    }

    pub fn amplitude(&self) -> f64 {
        self.amplitude
    }

    pub fn angular_frequency(&self) -> f64 {
        self.angular_frequency
    }

    /// Period 2 pi / omega in LB steps (infinite for a static force).
    pub fn period(&self) -> f64 {
        std::f64::consts::TAU / self.angular_frequency
    }

    pub fn direction(&self) -> DVec3 {
        self.direction
    }

    /// The total tip force at time `t`.
    pub fn force_at(&self, t: f64) -> DVec3 {
        self.direction * (self.amplitude * (self.angular_frequency * t + self.phase).cos())
    }

    /// Adds the share force_at(t) / n of the total force to each of the n `tip_nodes` in
    /// `forces` (indexed by node).
    pub fn add_tip_forces(&self, t: f64, tip_nodes: &[u32], forces: &mut [DVec3]) {
        if tip_nodes.is_empty() {
            return;
        }
        let share = self.force_at(t) / tip_nodes.len() as f64;
        for &i in tip_nodes {
            forces[i as usize] += share;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The thesis's deposition drive: Sp = 3, A = 1 on the L = 40, b = 4, E = 1 cilium in the
    /// nu = 1/6 fluid gives a = 0.040 and omega = 3.22e-4 (experiments.md, to its 3 digits).
    #[test]
    fn deposition_drive_has_the_worked_amplitude_and_frequency() {
        let beam = BeamProperties {
            youngs_modulus: 1.0,
            width: 4.0,
            length: 40.0,
        };
        let drive =
            TipActuation::from_dimensionless(3.0, 1.0, &beam, 1.0 / 6.0, 1.0, DVec3::X * 2.0)
                .expect("valid drive");
        assert!((drive.amplitude() - 0.040).abs() < 0.0005);
        assert!((drive.angular_frequency() - 3.22e-4).abs() < 0.005e-4);
        assert_eq!(drive.direction(), DVec3::X);
    }

    /// The tip nodes share the force equally and their sum is exactly a cos(omega t) along the
    /// direction (rounding only).
    #[test]
    fn tip_nodes_share_the_force_and_sum_to_a_cos_omega_t() {
        let drive = TipActuation::new(0.2, 1e-3, DVec3::new(0.0, 0.0, -1.0)).expect("valid drive");
        let tips: Vec<u32> = (3..19).collect();
        for t in [0.0, 500.0, 1234.5, 3141.6] {
            let mut forces = vec![DVec3::ZERO; 20];
            drive.add_tip_forces(t, &tips, &mut forces);
            let total: DVec3 = forces.iter().sum();
            let expected = DVec3::new(0.0, 0.0, -0.2 * (1e-3 * t).cos());
            assert!((total - expected).length() < 1e-15);
            assert!(
                forces[..3]
                    .iter()
                    .chain(&forces[19..])
                    .all(|f| *f == DVec3::ZERO)
            );
            assert!(
                tips.iter()
                    .all(|&i| (forces[i as usize] - expected / 16.0).length() < 1e-16)
            );
        }
        assert!(
            TipActuation::new(0.2, 1e-3, DVec3::ZERO).is_err(),
            "a direction needs a length"
        );
    }
}
