//! Collision operators and their relaxation parameters, shared by every backend.
//!
//! Three operators, all linear in the non-equilibrium part and all forced by the Guo scheme
//! (Guo, Zheng and Shi 2002, second-order body force):
//! - BGK: one rate 1/tau for every mode.
//! - TRT (Ginzburg 2005): rate 1/tau for the even part, a second rate for the odd part chosen by the
//!   magic parameter Lambda = (tau+ - 1/2)(tau- - 1/2); Lambda = 3/16 puts a half-way wall exactly
//!   half-way for Poiseuille flow.
//! - Ladd: the thesis's linearised operator (eqs. 14-15): shear eigenvalue lambda and bulk eigenvalue
//!   lambda_v act on the traceless and trace parts of the non-equilibrium stress; kinetic (ghost) modes
//!   are relaxed fully, so the post-collision state is rebuilt from rho, j and Pi alone.
//!
//! This module holds no kernel code: the CPU twins are in `fluid::cpu::collide`, the WGSL ones in
//! shaders/.

use crate::lattice::CS2;

/// The collision operator of a scene, in its own parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Collision {
    Bgk { tau: f64 },
    Trt { tau: f64, magic: f64 },
    Ladd { lambda_shear: f64, lambda_bulk: f64 },
}

/// The TRT magic parameter that makes half-way bounce-back exact for Poiseuille flow.
pub const TRT_MAGIC_POISEUILLE: f64 = 3.0 / 16.0;

impl Collision {
    /// Kinematic viscosity nu = c_s^2 (tau - 1/2); for Ladd, tau = -1/lambda.
    pub fn viscosity(&self) -> f64 {
        CS2 * (self.tau() - 0.5)
    }

    /// The relaxation time of the shear modes.
    pub fn tau(&self) -> f64 {
        match *self {
            Collision::Bgk { tau } | Collision::Trt { tau, .. } => tau,
            Collision::Ladd { lambda_shear, .. } => -1.0 / lambda_shear,
        }
    }

    /// tau for a kinematic viscosity: tau = nu / c_s^2 + 1/2.
    pub fn tau_for_viscosity(nu: f64) -> f64 {
        nu / CS2 + 0.5
    }

    /// Rates of the even and odd parts (omega+, omega-) for BGK and TRT; `None` for Ladd.
    pub fn two_rates(&self) -> Option<(f64, f64)> {
        match *self {
            Collision::Bgk { tau } => Some((1.0 / tau, 1.0 / tau)),
            Collision::Trt { tau, magic } => {
                let tau_minus = 0.5 + magic / (tau - 0.5);
                Some((1.0 / tau, 1.0 / tau_minus))
            }
            Collision::Ladd { .. } => None,
        }
    }

    /// A name as used in scene files.
    pub fn name(&self) -> &'static str {
        match self {
            Collision::Bgk { .. } => "bgk",
            Collision::Trt { .. } => "trt",
            Collision::Ladd { .. } => "ladd",
        }
    }

    /// Checks linear stability: every rate must lie in (0, 2), i.e. tau > 1/2 and
    /// -2 < lambda < 0. Returns the reason when it does not.
    pub fn check_stable(&self) -> Result<(), String> {
        let ok_tau = |t: f64, what: &str| {
            if t.is_finite() && t > 0.5 {
                Ok(())
            } else {
                Err(format!(
                    "{what} = {t} must be greater than 1/2 (viscosity must be positive)"
                ))
            }
        };
        match *self {
            Collision::Bgk { tau } => ok_tau(tau, "tau"),
            Collision::Trt { tau, magic } => {
                ok_tau(tau, "tau")?;
                if magic > 0.0 && magic.is_finite() {
                    Ok(())
                } else {
                    Err(format!("the TRT magic parameter {magic} must be positive"))
                }
            }
            Collision::Ladd {
                lambda_shear,
                lambda_bulk,
            } => {
                for (l, what) in [
                    (lambda_shear, "the shear eigenvalue"),
                    (lambda_bulk, "the bulk eigenvalue"),
                ] {
                    if !(l > -2.0 && l < 0.0) {
                        return Err(format!("{what} {l} must lie in (-2, 0)"));
                    }
                }
                Ok(())
            }
        }
    }
}

/// Relaxation of one collision operator in the form the kernels use.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Relaxation {
    /// BGK (omega_plus = omega_minus) or TRT.
    TwoRate { omega_plus: f64, omega_minus: f64 },
    /// The thesis's Ladd operator with shear and bulk eigenvalues.
    Ladd { lambda_shear: f64, lambda_bulk: f64 },
}

impl From<Collision> for Relaxation {
    fn from(c: Collision) -> Self {
        match c {
            Collision::Ladd {
                lambda_shear,
                lambda_bulk,
            } => Relaxation::Ladd {
                lambda_shear,
                lambda_bulk,
            },
            other => {
                let (omega_plus, omega_minus) =
                    other.two_rates().expect("BGK and TRT have two rates");
                Relaxation::TwoRate {
                    omega_plus,
                    omega_minus,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tau_one_is_viscosity_one_sixth_in_every_operator() {
        let ops = [
            Collision::Bgk { tau: 1.0 },
            Collision::Trt {
                tau: 1.0,
                magic: TRT_MAGIC_POISEUILLE,
            },
            Collision::Ladd {
                lambda_shear: -1.0,
                lambda_bulk: -1.0,
            },
        ];
        for op in ops {
            assert!((op.viscosity() - 1.0 / 6.0).abs() < 1e-15, "{op:?}");
        }
        assert!((Collision::tau_for_viscosity(1.0 / 6.0) - 1.0).abs() < 1e-15);
    }

    #[test]
    fn trt_odd_rate_satisfies_the_magic_product() {
        let op = Collision::Trt {
            tau: 0.8,
            magic: 3.0 / 16.0,
        };
        let (wp, wm) = op.two_rates().expect("TRT has two rates");
        let lambda = (1.0 / wp - 0.5) * (1.0 / wm - 0.5);
        assert!((lambda - 3.0 / 16.0).abs() < 1e-14);
    }

    #[test]
    fn unstable_parameters_are_refused() {
        assert!(Collision::Bgk { tau: 0.4 }.check_stable().is_err());
        assert!(Collision::Bgk { tau: 0.5 }.check_stable().is_err());
        assert!(
            Collision::Ladd {
                lambda_shear: -2.1,
                lambda_bulk: -1.0
            }
            .check_stable()
            .is_err()
        );
        assert!(
            Collision::Ladd {
                lambda_shear: -1.0,
                lambda_bulk: 0.0
            }
            .check_stable()
            .is_err()
        );
        assert!(Collision::Bgk { tau: 0.51 }.check_stable().is_ok());
    }
}
