//! Elastic moduli of the cubic lattice-spring model: Young's modulus E = 5k / (2 dx) and Poisson
//! ratio 1/4 (thesis eq. 27 with c = 0), measured on a block built by the library.

use ciliasim::solid::lattice_block::lattice_spring_constant;
use ciliasim::solid::{LatticeBlock, SurfaceWeighting, build_lattice_block};
use glam::{DMat3, DVec3};

const DX: f64 = 4.0 / 3.0;
const E: f64 = 1.0;

fn block() -> LatticeBlock {
    build_lattice_block(
        [5, 5, 5],
        DX,
        lattice_spring_constant(E, DX),
        1.0,
        SurfaceWeighting::Uniform,
    )
    .expect("block")
}

/// Stress at the centre node of the block under the affine displacement gradient `grad`
/// (x -> x + grad x): the node's spring virial over the volume dx^3 per node. Under a uniform
/// strain every spring of one orientation carries the same force, so the centre node's springs
/// give the stress of the infinite lattice exactly, without surface effects.
fn stress(grad: DMat3) -> DMat3 {
    let mut b = block();
    let centre = b.node(2, 2, 2);
    b.network.set_positions(|_, x| x + grad * x);
    b.network.node_virial(centre) / DX.powi(3)
}

/// Strain 1e-5 keeps the geometric nonlinearity of the springs (relative error of order the
/// strain) far below the 1 % the brief asks for; the comparison itself is held to 1 %.
const STRAIN: f64 = 1e-5;
const TOL: f64 = 0.01;

#[test]
fn uniaxial_and_shear_strain_give_e_5k_over_2dx_and_poisson_one_quarter() {
    let k = lattice_spring_constant(E, DX);
    // Uniaxial strain along y: sigma_yy = (lambda + 2 mu) e, sigma_xx = sigma_zz = lambda e.
    let s = stress(DMat3::from_diagonal(DVec3::new(0.0, STRAIN, 0.0)));
    let lambda = s.x_axis.x / STRAIN;
    let lambda_2mu = s.y_axis.y / STRAIN;
    assert!(
        (s.z_axis.z - s.x_axis.x).abs() < 1e-9 * lambda,
        "transverse stresses differ"
    );
    // Simple shear gamma in x-y: sigma_xy = mu gamma.
    let s = stress(DMat3::from_cols(
        DVec3::ZERO,
        DVec3::new(STRAIN, 0.0, 0.0),
        DVec3::ZERO,
    ));
    let mu = s.y_axis.x / STRAIN;
    // The cubic lattice is isotropic only if C11 - C12 = 2 C44.
    assert!(
        ((lambda_2mu - lambda) / (2.0 * mu) - 1.0).abs() < TOL,
        "lattice is not isotropic"
    );
    let youngs = mu * (3.0 * lambda + 2.0 * mu) / (lambda + mu);
    let poisson = lambda / (2.0 * (lambda + mu));
    println!(
        "lambda = {lambda:.6}, mu = {mu:.6}, E = {youngs:.6} (5k/2dx = {:.6}), nu = {poisson:.6}",
        5.0 * k / (2.0 * DX)
    );
    assert!(
        (youngs / (5.0 * k / (2.0 * DX)) - 1.0).abs() < TOL,
        "E = {youngs}"
    );
    assert!((poisson / 0.25 - 1.0).abs() < TOL, "nu = {poisson}");
    assert!(
        (youngs / E - 1.0).abs() < TOL,
        "k = 2 E dx / 5 does not give the requested E"
    );
}

/// Uniaxial stress: prescribe the axial strain, find the lateral strain that leaves the lateral
/// stress zero (the stress is linear in the strain, so two evaluations fix it), and read E and
/// nu off directly; the same 1 % holds.
#[test]
fn uniaxial_stress_contracts_laterally_by_one_quarter() {
    let axial = stress(DMat3::from_diagonal(DVec3::new(0.0, STRAIN, 0.0)));
    let lateral = stress(DMat3::from_diagonal(DVec3::new(STRAIN, 0.0, STRAIN)));
    // sigma_xx(axial e, lateral t) = axial_xx + (t / e) lateral_xx = 0.
    let t = -STRAIN * axial.x_axis.x / lateral.x_axis.x;
    let sigma_yy = axial.y_axis.y + t / STRAIN * lateral.y_axis.y;
    let nu = -t / STRAIN;
    let youngs = sigma_yy / STRAIN;
    println!("uniaxial stress: E = {youngs:.6}, nu = {nu:.6}");
    assert!((nu / 0.25 - 1.0).abs() < TOL);
    assert!((youngs / E - 1.0).abs() < TOL);
}
