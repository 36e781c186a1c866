//! Shared helpers of the analytic fluid validation tests: channels with half-way or interpolated
//! (BFL) walls, running to a steady state, velocity profiles, error norms and convergence-order fits.
//!
//! Nothing here asserts physics; the tests in tests/fluid_*.rs state the claims and the tolerances.
#![allow(
    dead_code,
    reason = "each test binary uses its own subset of the helpers"
)]

use ciliasim::fluid::cpu::CpuFluid;
use ciliasim::fluid::geometry::Shape;
use ciliasim::fluid::links::{Layout, StaticWalls, build_static_walls};
use ciliasim::fluid::{Collision, FluidSetup, FluidSolver, Link};

/// A channel periodic in x and z between two plane walls normal to y, with everything a test
/// needs to compare a profile u_x(y) with an analytic solution.
pub struct Channel {
    pub fluid: CpuFluid<f64>,
    pub layout: Layout,
    pub walls: StaticWalls,
    /// Positions of the low and high wall planes, scene coordinates.
    pub y_low: f64,
    pub y_high: f64,
    pub nu: f64,
}

impl Channel {
    /// Distance between the walls.
    pub fn width(&self) -> f64 {
        self.y_high - self.y_low
    }

    /// (y, u_x) of the fluid nodes on the column x = 0, z = 0, in increasing y.
    pub fn profile(&mut self) -> Vec<(f64, f64)> {
        let fields = self
            .fluid
            .fields()
            .expect("the CPU backend always reports fields");
        let grid = self.layout.grid;
        (0..grid.ny)
            .map(|y| grid.index(0, y, 0))
            .filter(|&c| !self.walls.solid[c])
            .map(|c| (self.layout.position(c)[1], fields.velocity[c][0]))
            .collect()
    }

    /// Sum of the momentum-exchange forces of every link, over the last step.
    pub fn total_wall_force(&mut self) -> [f64; 3] {
        let mut forces = Vec::new();
        self.fluid
            .link_forces(&mut forces)
            .expect("the CPU backend always reports link forces");
        forces
            .iter()
            .fold([0.0; 3], |s, f| [s[0] + f[0], s[1] + f[1], s[2] + f[2]])
    }

    pub fn fluid_cells(&self) -> usize {
        self.walls.solid.iter().filter(|s| !**s).count()
    }
}

fn fluid_from(
    layout: &Layout,
    walls: &StaticWalls,
    collision: Collision,
    force: [f64; 3],
) -> CpuFluid<f64> {
    collision
        .check_stable()
        .expect("test parameters should be linearly stable");
    let setup = FluidSetup {
        grid: layout.grid,
        solid: walls.solid.clone(),
        relaxation: collision.into(),
        rho0: 1.0,
        body_force: force,
    };
    let mut fluid = CpuFluid::<f64>::new(setup).expect("the solid mask matches the grid");
    fluid
        .set_links(&walls.links)
        .expect("links from build_static_walls are valid");
    fluid
}

/// A channel of `h` cells between half-way bounce-back walls at y = 0 and y = h (the layout's face
/// walls), `nx` x `nz` cells across, with the high wall moving at `top_velocity`.
pub fn half_way_channel(
    nx: usize,
    h: usize,
    nz: usize,
    collision: Collision,
    force: [f64; 3],
    top_velocity: [f64; 3],
) -> Channel {
    let mut wall_velocity = [[[0.0; 3]; 2]; 3];
    wall_velocity[1][1] = top_velocity;
    let layout = Layout::new([nx, h, nz], [true, false, true], wall_velocity);
    let walls = build_static_walls(&layout, &[]);
    let fluid = fluid_from(&layout, &walls, collision, force);
    Channel {
        fluid,
        layout,
        walls,
        y_low: 0.0,
        y_high: h as f64,
        nu: collision.viscosity(),
    }
}

/// A channel with `m` fluid node rows between two off-lattice planes (Shape::HalfSpace) that both sit
/// at the fractional distance `q` from the nearest fluid node, so every wall link has this q and is
/// handled by the BFL interpolation.
///
/// Layout: the box is walled in y (its face layers are solid and never touched by a fluid link) and
/// holds m + 2 rows: row 0 and row m + 1 lie inside the planes, rows 1..=m are fluid. The planes sit
/// at y = 3/2 - q and y = m + 1/2 + q, so the channel is m - 1 + 2q wide.
pub fn bfl_channel(m: usize, q: f64, collision: Collision, force: [f64; 3]) -> Channel {
    assert!(
        q > 0.0 && q < 1.0,
        "q must lie in (0, 1) so the first and last rows are fluid"
    );
    let layout = Layout::new([1, m + 2, 1], [true, false, true], [[[0.0; 3]; 2]; 3]);
    let (y_low, y_high) = (1.5 - q, m as f64 + 0.5 + q);
    let shapes = [
        Shape::HalfSpace {
            point: [0.0, y_low, 0.0],
            normal: [0.0, 1.0, 0.0],
        },
        Shape::HalfSpace {
            point: [0.0, y_high, 0.0],
            normal: [0.0, -1.0, 0.0],
        },
    ];
    let walls = build_static_walls(&layout, &shapes);
    assert!(
        walls.links.iter().all(|l| (l.q as f64 - q).abs() < 1e-6),
        "every link should cross a plane at q = {q}"
    );
    let fluid = fluid_from(&layout, &walls, collision, force);
    // Link stores q in f32 (it is shared with WGSL), so the scheme sees the walls at the f32 q;
    // compare with the walls where the scheme puts them (a shift of at most 3e-8 for q < 1).
    let q_seen = q as f32 as f64;
    let (y_low, y_high) = (1.5 - q_seen, m as f64 + 0.5 + q_seen);
    Channel {
        fluid,
        layout,
        walls,
        y_low,
        y_high,
        nu: collision.viscosity(),
    }
}

/// Gives every link of obstacle `owner` the wall velocity `u` (build_static_walls leaves obstacles at rest).
pub fn move_obstacle(channel: &mut Channel, owner: usize, u: [f64; 3]) {
    let links: Vec<Link> = channel
        .walls
        .links
        .iter()
        .zip(&channel.walls.owner)
        .map(|(l, o)| {
            if *o == Some(owner) {
                Link {
                    wall_velocity: u.map(|v| v as f32),
                    ..*l
                }
            } else {
                *l
            }
        })
        .collect();
    channel
        .fluid
        .set_links(&links)
        .expect("only the wall velocity changed");
    channel.walls.links = links;
}

/// Steps until the largest change of u_x over `every` steps falls below `tol` times the largest |u_x|,
/// and returns the number of steps taken. Panics after `max_steps`: a test that never settles
/// must not compare a transient with a steady solution.
pub fn run_to_steady(channel: &mut Channel, every: usize, tol: f64, max_steps: usize) -> usize {
    let mut last = channel.profile();
    let mut steps = 0;
    while steps < max_steps {
        for _ in 0..every {
            channel
                .fluid
                .step()
                .expect("the CPU backend steps without error");
        }
        steps += every;
        let now = channel.profile();
        let scale = now.iter().map(|p| p.1.abs()).fold(0.0, f64::max);
        let change = now
            .iter()
            .zip(&last)
            .map(|(a, b)| (a.1 - b.1).abs())
            .fold(0.0, f64::max);
        if change <= tol * scale {
            return steps;
        }
        last = now;
    }
    panic!("no steady state within {max_steps} steps");
}

/// Steady plane Poiseuille flow between walls at y_low and y_high under body force f: F/(2 nu) (y - y_low)(y_high - y).
pub fn poiseuille(y: f64, y_low: f64, y_high: f64, f: f64, nu: f64) -> f64 {
    f / (2.0 * nu) * (y - y_low) * (y_high - y)
}

/// Relative L2 error sqrt(sum (a - b)^2 / sum b^2).
pub fn l2_relative(num: &[f64], exact: &[f64]) -> f64 {
    assert_eq!(num.len(), exact.len());
    let e: f64 = num.iter().zip(exact).map(|(a, b)| (a - b) * (a - b)).sum();
    let n: f64 = exact.iter().map(|b| b * b).sum();
    (e / n).sqrt()
}

/// Largest |a - b| over the largest |b|.
pub fn max_relative(num: &[f64], exact: &[f64]) -> f64 {
    assert_eq!(num.len(), exact.len());
    let e = num
        .iter()
        .zip(exact)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    e / exact.iter().map(|b| b.abs()).fold(0.0, f64::max)
}

/// Least-squares slope p of log(err) = log(C) - p log(n): the observed order of convergence.
pub fn convergence_order(n: &[f64], err: &[f64]) -> f64 {
    assert_eq!(n.len(), err.len());
    let xs: Vec<f64> = n.iter().map(|v| v.ln()).collect();
    let ys: Vec<f64> = err.iter().map(|v| v.ln()).collect();
    let k = xs.len() as f64;
    let mx = xs.iter().sum::<f64>() / k;
    let my = ys.iter().sum::<f64>() / k;
    let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx) * (x - mx)).sum();
    -sxy / sxx
}

/// Least-squares slope of y against x.
pub fn slope(x: &[f64], y: &[f64]) -> f64 {
    let k = x.len() as f64;
    let mx = x.iter().sum::<f64>() / k;
    let my = y.iter().sum::<f64>() / k;
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx) * (a - mx)).sum();
    sxy / sxx
}
