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
