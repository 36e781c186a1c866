//! Unit conversions: the dimensionless numbers of the cilia (sperm number, dimensionless amplitude)
//! to lattice frequencies and forces, and lattice units to SI.
//!
//! Lattice units: spacing 1, LB time step 1, fluid density as the scene sets it. Every function
//! states its formula. Nothing here reads scenes or builds bodies.

use std::f64::consts::PI;

/// The elastic beam a cilium stands for: Young's modulus E, square width b and length L.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BeamProperties {
    pub youngs_modulus: f64,
    pub width: f64,
    pub length: f64,
}

impl BeamProperties {
    /// Second moment of area of the square section, I = b^4 / 12.
    pub fn second_moment(&self) -> f64 {
        self.width.powi(4) / 12.0
    }

    /// Bending stiffness E I.
    pub fn bending_stiffness(&self) -> f64 {
        self.youngs_modulus * self.second_moment()
    }
}

/// Resistive-force drag coefficient per length of a slender filament used by the sperm number,
/// zeta = 4 pi nu rho (kinematic viscosity nu, density rho).
pub fn drag_coefficient(viscosity: f64, density: f64) -> f64 {
    4.0 * PI * viscosity * density
}

/// Sperm number Sp = L (zeta omega / (E I))^(1/4).
pub fn sperm_number(angular_frequency: f64, beam: &BeamProperties, zeta: f64) -> f64 {
    beam.length * (zeta * angular_frequency / beam.bending_stiffness()).powf(0.25)
}

/// The angular frequency with sperm number `sp`: omega = (Sp / L)^4 E I / zeta.
pub fn angular_frequency_from_sperm_number(sp: f64, beam: &BeamProperties, zeta: f64) -> f64 {
    (sp / beam.length).powi(4) * beam.bending_stiffness() / zeta
}

/// Dimensionless amplitude A = a L^2 / (3 E I) of a tip force amplitude a.
pub fn dimensionless_amplitude(force: f64, beam: &BeamProperties) -> f64 {
    force * beam.length.powi(2) / (3.0 * beam.bending_stiffness())
}

/// Tip force amplitude a = 3 A E I / L^2 of a dimensionless amplitude A.
pub fn force_from_dimensionless_amplitude(a: f64, beam: &BeamProperties) -> f64 {
    3.0 * a * beam.bending_stiffness() / beam.length.powi(2)
}

/// Scales from lattice to SI units: one lattice spacing is `length` metres, one LB step is `time`
/// seconds, and unit lattice density is `density` kg/m^3.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Units {
    pub length: f64,
    pub time: f64,
    pub density: f64,
}

impl Units {
    /// The scales that make a lattice of spacing `length` metres and lattice viscosity `nu_lattice`
    /// represent a fluid of kinematic viscosity `nu_si` (m^2/s): nu_si = nu_lattice dx^2 / dt, so
    /// dt = nu_lattice dx^2 / nu_si.
    pub fn from_viscosity(length: f64, nu_lattice: f64, nu_si: f64, density: f64) -> Self {
        Self {
            length,
            time: nu_lattice * length * length / nu_si,
            density,
        }
    }

    /// Metres of `l` lattice spacings: l dx.
    pub fn length_to_si(&self, l: f64) -> f64 {
        l * self.length
    }

    /// Lattice spacings of `metres`: x / dx.
    pub fn length_from_si(&self, metres: f64) -> f64 {
        metres / self.length
    }

    /// Seconds of `steps` LB steps: t dt.
    pub fn time_to_si(&self, steps: f64) -> f64 {
        steps * self.time
    }

    /// LB steps of `seconds`: t / dt.
    pub fn time_from_si(&self, seconds: f64) -> f64 {
        seconds / self.time
    }

    /// m/s of a lattice velocity: u dx / dt.
    pub fn velocity_to_si(&self, u: f64) -> f64 {
        u * self.length / self.time
    }

    /// Lattice velocity of `m_per_s`: u dt / dx.
    pub fn velocity_from_si(&self, m_per_s: f64) -> f64 {
        m_per_s * self.time / self.length
    }

    /// Hz of a lattice frequency (per step): f / dt.
    pub fn frequency_to_si(&self, f: f64) -> f64 {
        f / self.time
    }

    /// m^2/s of a lattice kinematic viscosity: nu dx^2 / dt.
    pub fn viscosity_to_si(&self, nu: f64) -> f64 {
        nu * self.length * self.length / self.time
    }

    /// kg of a lattice mass: m rho dx^3.
    pub fn mass_to_si(&self, m: f64) -> f64 {
        m * self.density * self.length.powi(3)
    }

    /// Newtons of a lattice force: F rho dx^4 / dt^2.
    pub fn force_to_si(&self, f: f64) -> f64 {
        f * self.density * self.length.powi(4) / (self.time * self.time)
    }

    /// Pascals of a lattice pressure or elastic modulus: p rho dx^2 / dt^2.
    pub fn pressure_to_si(&self, p: f64) -> f64 {
        p * self.density * self.length * self.length / (self.time * self.time)
    }

    /// Lattice modulus of `pascals`: E dt^2 / (rho dx^2).
    pub fn pressure_from_si(&self, pascals: f64) -> f64 {
        pascals * self.time * self.time / (self.density * self.length * self.length)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The thesis's cilium in its fluid: E = 1, b = 4, L = 40, nu = 1/6, rho = 1.
    fn thesis_beam() -> (BeamProperties, f64) {
        let beam = BeamProperties {
            youngs_modulus: 1.0,
            width: 4.0,
            length: 40.0,
        };
        (beam, drag_coefficient(1.0 / 6.0, 1.0))
    }

    /// The worked numbers of experiments.md are quoted to 3 to 4 significant figures, so they are
    /// checked to half a unit of their last digit.
    #[test]
    fn sperm_number_and_amplitude_reproduce_the_worked_numbers() {
        let (beam, zeta) = thesis_beam();
        assert!((beam.bending_stiffness() - 21.33).abs() < 0.005);
        assert!((zeta - 2.094).abs() < 0.0005);
        // (Sp, omega, its half last digit, period, the rounding of "about ...").
        for (sp, omega, omega_tol, period, period_tol) in [
            (3.0, 3.22e-4, 0.005e-4, 19_500.0, 50.0),
            (4.0, 1.02e-3, 0.005e-3, 6_170.0, 5.0),
            (5.0, 2.49e-3, 0.005e-3, 2_530.0, 5.0),
        ] {
            let w = angular_frequency_from_sperm_number(sp, &beam, zeta);
            assert!((w - omega).abs() < omega_tol, "Sp {sp}: omega {w}");
            let t = 2.0 * PI / w;
            assert!((t - period).abs() < period_tol, "Sp {sp}: period {t}");
            assert!((sperm_number(w, &beam, zeta) - sp).abs() < 1e-12);
        }
        for (a_dimless, force) in [(1.0, 0.040), (5.0, 0.200)] {
            let a = force_from_dimensionless_amplitude(a_dimless, &beam);
            assert!((a - force).abs() < 0.0005, "A {a_dimless}: a = {a}");
            assert!((dimensionless_amplitude(a, &beam) - a_dimless).abs() < 1e-12);
        }
    }

    /// Conversions are exact scalings, so round trips hold to rounding.
    #[test]
    fn si_conversions_round_trip_and_keep_viscosity() {
        let u = Units::from_viscosity(1e-6, 1.0 / 6.0, 1e-6, 1000.0);
        assert!((u.viscosity_to_si(1.0 / 6.0) - 1e-6).abs() < 1e-18);
        assert!((u.time_from_si(u.time_to_si(123.0)) - 123.0).abs() < 1e-9);
        assert!((u.length_from_si(u.length_to_si(7.0)) - 7.0).abs() < 1e-12);
        assert!((u.velocity_from_si(u.velocity_to_si(0.01)) - 0.01).abs() < 1e-15);
        assert!((u.pressure_from_si(u.pressure_to_si(0.3)) - 0.3).abs() < 1e-12);
        // A force is a pressure times an area.
        let f = u.force_to_si(1.0);
        assert!((f - u.pressure_to_si(1.0) * u.length * u.length).abs() < 1e-12 * f);
    }
}
