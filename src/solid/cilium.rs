//! Cilia: cantilevers of cubic lattice-spring cells tethered to the bottom wall, alone or on a
//! square pattern.
//!
//! A cilium of length L and square width b with node spacing dx has b/dx + 1 nodes across and
//! L/dx + 1 along its axis (4 x 4 x 31 for the thesis's L = 40, b = 4, dx = 4/3). The base layer
//! lies in the wall plane y = 0 and is anchored: it is the clamp, and the free length above it is
//! exactly L. A tilt rotates the straight cilium about the z axis through its base centre, from
//! the wall normal (+y) toward +x; the base layer then leaves the wall plane by up to
//! (b/2) sin(tilt) on either side, which the coupling treats like any other solid inside the wall.
//! This file builds geometry only; forces on the tip come from `actuation.rs`.

use glam::DVec3;
use serde::Deserialize;

use super::lattice_block::{SurfaceWeighting, build_lattice_block, lattice_spring_constant};
use super::{SolidError, SpringNetwork, Surface};

/// What a scene says about its cilia (lattice units).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CiliumSpec {
    /// Free length L from the wall to the tip.
    pub length: f64,
    /// Width b of the square cross-section.
    pub width: f64,
    /// Lattice-spring node spacing dx; L and b must be whole multiples of it.
    pub node_spacing: f64,
    /// Young's modulus E; the spring constant is k = 2 E dx / 5.
    pub youngs_modulus: f64,
    /// Solid density rho_s; a node carries rho_s dx^3 (thesis section 3.7).
    pub density: f64,
    /// Tilt from the wall normal toward +x, in degrees.
    pub tilt_deg: f64,
    /// Weighting of surface springs and masses; `uniform` is the thesis's model, about twice as
    /// stiff in bending as E b^4 / 12 at 4 nodes across (see tests/solid_cilium.rs).
    pub surface_weighting: SurfaceWeighting,
}

impl Default for CiliumSpec {
    /// The thesis's cilium: L = 40, b = 4, dx = 4/3, E = 1, rho_s = 1, upright.
    fn default() -> Self {
        Self {
            length: 40.0,
            width: 4.0,
            node_spacing: 4.0 / 3.0,
            youngs_modulus: 1.0,
            density: 1.0,
            tilt_deg: 0.0,
            surface_weighting: SurfaceWeighting::Uniform,
        }
    }
}

impl CiliumSpec {
    /// Nodes across the width and along the length, from the whole multiples of dx.
    pub fn node_counts(&self) -> Result<(usize, usize), SolidError> {
        let dx = self.node_spacing;
        if !(dx.is_finite() && dx > 0.0) {
            return Err(invalid(format!("node_spacing = {dx} must be positive")));
        }
        let cells = |len: f64, what: &str| -> Result<usize, SolidError> {
            let c = len / dx;
            // Rounding of a decimal dx such as 1.3333333 leaves ~1e-7; anything larger means the
            // body would not have the length the user asked for.
            if !(c.is_finite() && c >= 1.0 - 1e-6 && (c - c.round()).abs() < 1e-6 * c.max(1.0)) {
                return Err(invalid(format!(
                    "{what} {len} is not a whole multiple of node_spacing {dx} ({c} cells); \
                     change one of them"
                )));
            }
            // More node spacings than any body may have nodes (2^24) is refused before the
            // count is converted, so that it cannot saturate and overflow.
            if c > (1u64 << 24) as f64 {
                return Err(invalid(format!(
                    "{what} {len} is {c:e} node spacings of {dx}: at most 2^24 nodes fit a body"
                )));
            }
            Ok(c.round() as usize)
        };
        Ok((
            cells(self.width, "width")? + 1,
            cells(self.length, "length")? + 1,
        ))
    }

    /// Spring constant k = 2 E dx / 5 of the lattice.
    pub fn spring_constant(&self) -> f64 {
        lattice_spring_constant(self.youngs_modulus, self.node_spacing)
    }

    /// Mass rho_s dx^3 of a bulk node (every node with uniform weighting).
    pub fn node_mass(&self) -> f64 {
        self.density * self.node_spacing.powi(3)
    }

    /// Nominal bending stiffness E b^4 / 12 of the continuum beam, the E I of the sperm number
    /// and of the dimensionless amplitude.
    pub fn bending_stiffness(&self) -> f64 {
        self.youngs_modulus * self.width.powi(4) / 12.0
    }

    fn validate(&self) -> Result<(), SolidError> {
        if !(self.youngs_modulus.is_finite() && self.youngs_modulus > 0.0) {
            return Err(invalid(format!(
                "youngs_modulus = {} must be positive",
                self.youngs_modulus
            )));
        }
        if !(self.density.is_finite() && self.density > 0.0) {
            return Err(invalid(format!(
                "density = {} must be positive",
                self.density
            )));
        }
        if !(self.tilt_deg.is_finite() && self.tilt_deg.abs() < 90.0) {
            return Err(invalid(format!(
                "tilt_deg = {} must lie strictly between -90 and 90",
                self.tilt_deg
            )));
        }
        Ok(())
    }
}

fn invalid(reason: String) -> SolidError {
    SolidError::InvalidSpec {
        what: "cilium",
        reason,
    }
}

/// Where the cilia stand: `count[0]` along x by `count[1]` along z, `spacing` apart, the first
/// base centre at `origin` (normally on the wall, `origin[1] = 0`).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SquarePattern {
    pub count: [usize; 2],
    pub spacing: f64,
    pub origin: [f64; 3],
}

/// One built cilium.
#[derive(Clone, Debug)]
pub struct Cilium {
    pub network: SpringNetwork,
    /// Lateral faces and tip face; the base face sits on the wall and is left out.
    pub surface: Surface,
    /// The closed surface that bounds the body for the fluid coupling: `surface` plus the base
    /// face, which lies in (or, tilted, partly below) the wall plane and closes the box, every
    /// triangle counter-clockwise seen from outside.
    pub fluid_boundary: Vec<[u32; 3]>,
    /// The free-end layer, which receives the actuation force.
    pub tip_nodes: Vec<u32>,
    /// The anchored base layer.
    pub base_nodes: Vec<u32>,
    /// Centre of the base layer.
    pub base_center: DVec3,
    /// Unit vector from base to tip in the rest state.
    pub axis: DVec3,
    /// Nodes across the width (per side) and along the length.
    pub nodes_across: usize,
    pub nodes_along: usize,
}

impl Cilium {
    /// Mean position of the tip nodes.
    pub fn tip_position(&self) -> DVec3 {
        let x = self.network.positions();
        let sum: DVec3 = self.tip_nodes.iter().map(|&i| x[i as usize]).sum();
        sum / self.tip_nodes.len() as f64
    }
}

/// Builds one cilium with its base centre at `base_center`.
pub fn build_cilium(spec: &CiliumSpec, base_center: DVec3) -> Result<Cilium, SolidError> {
    spec.validate()?;
    let (across, along) = spec.node_counts()?;
    let dx = spec.node_spacing;
    let block = build_lattice_block(
        [across, along, across],
        dx,
        spec.spring_constant(),
        spec.node_mass(),
        spec.surface_weighting,
    )?;
    let half = (across - 1) as f64 * dx / 2.0;
    let (sin, cos) = spec.tilt_deg.to_radians().sin_cos();
    let axis = DVec3::new(sin, cos, 0.0);
    let mut network = block.network.clone();
    network.set_positions(|_, p| {
        let local = p - DVec3::new(half, 0.0, half);
        base_center
            + DVec3::new(
                local.x * cos + local.y * sin,
                -local.x * sin + local.y * cos,
                local.z,
            )
    });
    let node = |i: usize, j: usize, l: usize| block.node(i, j, l) as u32;
    let mut base_nodes = Vec::new();
    let mut tip_nodes = Vec::new();
    for l in 0..across {
        for i in 0..across {
            base_nodes.push(node(i, 0, l));
            tip_nodes.push(node(i, along - 1, l));
        }
    }
    for &b in &base_nodes {
        network.anchored[b as usize] = true;
    }
    let dims = [across, along, across];
    let triangles = box_faces(&block.network, dims, &node, &WETTED_FACES);
    let mut fluid_boundary = triangles.clone();
    fluid_boundary.extend(box_faces(&block.network, dims, &node, &[(1, false)]));
    Ok(Cilium {
        network,
        surface: Surface::from_triangles(triangles),
        fluid_boundary,
        tip_nodes,
        base_nodes,
        base_center,
        axis,
        nodes_across: across,
        nodes_along: along,
    })
}

/// The faces of a cilium's node box that touch the fluid, as (fixed axis, at its far end?): the
/// four sides and the tip; the base (axis 1, near end) sits on the wall.
const WETTED_FACES: [(usize, bool); 5] = [(0, false), (0, true), (2, false), (2, true), (1, true)];

/// Outward triangles of the given faces of a node box, from the unrotated `local` network.
fn box_faces(
    local: &SpringNetwork,
    dims: [usize; 3],
    node: &impl Fn(usize, usize, usize) -> u32,
    faces: &[(usize, bool)],
) -> Vec<[u32; 3]> {
    let x = local.positions();
    let centre = (x[0] + x[x.len() - 1]) * 0.5;
    let mut tris = Vec::new();
    for &(axis, far) in faces {
        let (p, q) = match axis {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        let fixed = if far { dims[axis] - 1 } else { 0 };
        let at = |a: usize, b: usize| {
            let mut g = [0; 3];
            g[axis] = fixed;
            g[p] = a;
            g[q] = b;
            node(g[0], g[1], g[2])
        };
        for a in 0..dims[p] - 1 {
            for b in 0..dims[q] - 1 {
                let quad = [at(a, b), at(a + 1, b), at(a + 1, b + 1), at(a, b + 1)];
                for t in [[quad[0], quad[1], quad[2]], [quad[0], quad[2], quad[3]]] {
                    let [pa, pb, pc] = t.map(|i| x[i as usize]);
                    let outward = (pa + pb + pc) / 3.0 - centre;
                    let facing = (pb - pa).cross(pc - pa).dot(outward) > 0.0;
                    tris.push(if facing { t } else { [t[0], t[2], t[1]] });
                }
            }
        }
    }
    tris
}

/// Builds the cilia of a square pattern, row by row along x first.
pub fn build_cilia_array(
    spec: &CiliumSpec,
    pattern: &SquarePattern,
) -> Result<Vec<Cilium>, SolidError> {
    if !(pattern.spacing.is_finite() && pattern.spacing > spec.width) {
        return Err(SolidError::InvalidSpec {
            what: "cilia pattern",
            reason: format!(
                "spacing {} must exceed the cilium width {} so that cilia do not overlap",
                pattern.spacing, spec.width
            ),
        });
    }
    let origin = DVec3::from_array(pattern.origin);
    let mut cilia = Vec::with_capacity(pattern.count[0] * pattern.count[1]);
    for jz in 0..pattern.count[1] {
        for ix in 0..pattern.count[0] {
            let base = origin + DVec3::new(ix as f64, 0.0, jz as f64) * pattern.spacing;
            cilia.push(build_cilium(spec, base)?);
        }
    }
    Ok(cilia)
}

/// The bending stiffness the built lattice actually has, E I_eff = F L^3 / (3 delta), from the
/// linear tip deflection delta under a small tip force F on an upright cilium of this spec
/// (conjugate gradients, a few milliseconds). With the thesis's uniform weighting it is about
/// 2.1 times the nominal E b^4 / 12 at 4 nodes across, so a scene that wants the sperm number or
/// amplitude of the lattice it simulates should pass this to `units` instead of the nominal one.
/// It includes the small shear compliance of the beam (under 1 % for L / b = 10).
pub fn effective_bending_stiffness(spec: &CiliumSpec) -> Result<f64, SolidError> {
    let upright = CiliumSpec {
        tilt_deg: 0.0,
        ..*spec
    };
    let c = build_cilium(&upright, DVec3::ZERO)?;
    // Small enough that the response is linear; the scale cancels.
    let force = 1e-6 * spec.bending_stiffness() / spec.length.powi(2);
    let mut load = vec![DVec3::ZERO; c.network.node_count()];
    for &t in &c.tip_nodes {
        load[t as usize] = DVec3::X * (force / c.tip_nodes.len() as f64);
    }
    let u = super::linear::solve_static(&c.network, &load, 1e-10, 50 * c.network.node_count())?;
    let tip = c.tip_nodes.iter().map(|&t| u[t as usize].x).sum::<f64>() / c.tip_nodes.len() as f64;
    Ok(force * spec.length.powi(3) / (3.0 * tip))
}
