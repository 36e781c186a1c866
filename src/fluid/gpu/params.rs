//! The uniform block every fluid kernel reads, built from the backend's run parameters in one place.
//! Keep in sync with `struct Params` in shaders/common.wgsl.

use crate::fluid::collision::MrtRates;
use crate::fluid::{Grid, Relaxation};

/// GPU uniform of the fluid kernels. Unused relaxation fields of the other operator are zero.
/// Keep in sync with `struct Params` in shaders/common.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct FluidParams {
    pub nx: u32,
    pub ny: u32,
    pub nz: u32,
    pub cells: u32,
    pub rho0: f32,
    pub omega_plus: f32,
    pub omega_minus: f32,
    pub link_count: u32,
    pub lambda_shear: f32,
    pub lambda_bulk: f32,
    /// k_B T of the thermal noise (0 without fluctuations).
    pub noise_kt: f32,
    /// The key of the current step's thermal draws (`fluctuations::step_key`).
    pub noise_key: u32,
    /// Body force density (x, y, z, unused).
    pub force: [f32; 4],
    /// MRT rates (`MrtRates`, with s_nu = 1/tau); zero for the other operators.
    pub mrt_s_nu: f32,
    pub mrt_s_e: f32,
    pub mrt_s_epsilon: f32,
    pub mrt_s_q: f32,
    pub mrt_s_pi: f32,
    pub mrt_s_m: f32,
    pub pad2: u32,
    pub pad3: u32,
}

const _: () = assert!(std::mem::size_of::<FluidParams>() == 96);
const _: () = assert!(std::mem::offset_of!(FluidParams, rho0) == 16);
const _: () = assert!(std::mem::offset_of!(FluidParams, link_count) == 28);
const _: () = assert!(std::mem::offset_of!(FluidParams, lambda_shear) == 32);
const _: () = assert!(std::mem::offset_of!(FluidParams, noise_kt) == 40);
const _: () = assert!(std::mem::offset_of!(FluidParams, force) == 48);
const _: () = assert!(std::mem::offset_of!(FluidParams, mrt_s_nu) == 64);
const _: () = assert!(std::mem::offset_of!(FluidParams, mrt_s_m) == 84);

impl FluidParams {
    pub fn new(
        grid: &Grid,
        relaxation: &Relaxation,
        rho0: f64,
        force: [f64; 3],
        link_count: u32,
    ) -> Self {
        let (omega_plus, omega_minus, lambda_shear, lambda_bulk) = match *relaxation {
            Relaxation::TwoRate {
                omega_plus,
                omega_minus,
            } => (omega_plus, omega_minus, 0.0, 0.0),
            Relaxation::Ladd {
                lambda_shear,
                lambda_bulk,
            } => (0.0, 0.0, lambda_shear, lambda_bulk),
            Relaxation::Mrt { .. } => (0.0, 0.0, 0.0, 0.0),
        };
        let (s_nu, mrt) = match *relaxation {
            Relaxation::Mrt { s_nu, rates } => (s_nu, rates),
            _ => (0.0, MrtRates::all(0.0)),
        };
        Self {
            nx: grid.nx as u32,
            ny: grid.ny as u32,
            nz: grid.nz as u32,
            cells: grid.cells() as u32,
            rho0: rho0 as f32,
            omega_plus: omega_plus as f32,
            omega_minus: omega_minus as f32,
            link_count,
            lambda_shear: lambda_shear as f32,
            lambda_bulk: lambda_bulk as f32,
            noise_kt: 0.0,
            noise_key: 0,
            force: [force[0] as f32, force[1] as f32, force[2] as f32, 0.0],
            mrt_s_nu: s_nu as f32,
            mrt_s_e: mrt.s_e as f32,
            mrt_s_epsilon: mrt.s_epsilon as f32,
            mrt_s_q: mrt.s_q as f32,
            mrt_s_pi: mrt.s_pi as f32,
            mrt_s_m: mrt.s_m as f32,
            pad2: 0,
            pad3: 0,
        }
    }
}

/// Counts of the moving boundary of one step, uploaded with it through the staging ring.
/// Keep in sync with `struct MovingParams` in shaders/common.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct MovingParams {
    pub link_count: u32,
    pub change_count: u32,
    pub pad0: u32,
    pub pad1: u32,
}

const _: () = assert!(std::mem::size_of::<MovingParams>() == 16);
const _: () = assert!(std::mem::offset_of!(MovingParams, change_count) == 4);
