//! Shell particles: two concentric geodesic spheres of lattice-spring nodes joined by normal and
//! diagonal springs (thesis section 3.8).
//!
//! Each sphere is an icosahedron subdivided `subdivisions` times (three give 642 nodes) with its
//! vertices projected onto the sphere. Springs of constant k run along every surface edge of both
//! spheres and between each inner node and its outer partner; diagonal springs of 2k/3 join each
//! inner node to the outer neighbours of its partner (which also covers each outer node to the
//! inner neighbours of its partner). The gap between the spheres defaults to the mean edge length
//! of a sphere at the mid-surface radius, 1.40 for R = 10.
//!
//! Modulus. Treating the bilayer as a flat plate of thickness h = gap with edge length a = h, a
//! uniform in-plane strain, relaxed through the thickness (plane stress), stores per node
//! (k a^2/2)(2 sum_e s_e^2 + (2/3) sum_e (s_e + e_zz)^2 + e_zz^2) over the three edge directions
//! e, with s_e the strain along e. Matching this to an isotropic plate with area sqrt(3) a^2 / 2
//! per node gives Poisson ratio 1/4 and E = 5 k / (sqrt(3) h), so k = sqrt(3) h E / 5. Curvature,
//! the shorter inner edges and the spread of edge lengths make the real network differ a little;
//! tests/solid_shell.rs measures it. Masses: density times the shell volume, shared equally by all
//! nodes. The inside of the shell is fluid (see [`ShellParticle::fluid_boundary`]): with the
//! shell's own density times its volume and fluid of the same density filling it, the particle
//! weighs, and once its inside moves with it turns, like a solid sphere of that density.
//!
//! Weight and buoyancy (a scene's `[gravity]`). The fluid is given no weight, so no hydrostatic
//! pressure gradient carries the buoyancy: it goes onto the shell instead. The particle is the
//! shell, of mass rho_s V_s, and the fluid of volume V_in inside it, which moves with it; it
//! weighs (rho_s V_s + rho_0 V_in) g and displaces fluid of weight rho_0 (V_s + V_in) g, so the
//! net force on it is (rho_s - rho_0) V_s g: the weight and buoyancy of the inside cancel. Each
//! of the 2n nodes, of mass m = rho_s V_s / 2n, takes m (1 - rho_0 / rho_s) g
//! (`crate::sim::solids`). A shell of density rho_s therefore settles like a solid sphere of
//! density rho_0 + (rho_s - rho_0) V_s / V, V = 4 pi R^3 / 3, not like one of density rho_s; its
//! inertia is not that sphere's, which changes the transient, not the terminal velocity.

use std::collections::HashMap;

use glam::DVec3;
use serde::Deserialize;

use super::{SolidError, SpringNetwork, Surface};

/// What a scene says about a shell particle (lattice units).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShellSpec {
    /// Outer radius R.
    pub radius: f64,
    /// Gap between the spheres; `None` takes the mean edge length at the mid-surface radius.
    pub thickness: Option<f64>,
    /// Young's modulus E of the shell material, through k = sqrt(3) h E / 5.
    pub shell_modulus: f64,
    pub density: f64,
    /// Icosahedron subdivisions: 10 4^s + 2 nodes per sphere.
    pub subdivisions: u32,
}

impl Default for ShellSpec {
    /// The thesis's particle: R = 10, 642 nodes per sphere, E = 5/18, density 1.
    fn default() -> Self {
        Self {
            radius: 10.0,
            thickness: None,
            shell_modulus: 5.0 / 18.0,
            density: 1.0,
            subdivisions: 3,
        }
    }
}

/// The thinnest shell the coupled step was seen to hold, in cells (times the shell's density over
/// the fluid's): the thesis's 1.4. A free shell of 1.1 cells beside a beating cilium, and one of
/// 0.68 cells (density 2) in a stream, blew up, while 1.35 and 1.4 ran thousands of steps; the
/// default thickness is never below it.
pub const COUPLED_SHELL_THICKNESS: f64 = 1.4;

/// The subdivision level whose mean edge at `radius` is nearest, on a log scale, the thesis's
/// 1.4 cells (3 at R = 10, 2 at R = 5), between 0 and 6. A shell's thickness defaults to its mean
/// edge, and a shell much thinner than a lattice cell, or lighter than about rho_0 per unit area
/// on each of its layers, is not stable in the coupled step (see `crate::coupling`). The level is
/// chosen with a mean edge of 1.1 / 2^s on the unit sphere; the built spheres' mean edges are
/// 1.05 at level 0 and 1.16 to 1.21 / 2^s at levels 1 to 6 (`scene::bodies` keeps the table).
pub fn subdivisions_for_radius(radius: f64) -> u32 {
    let level = (1.1 * radius / 1.4).log2().round();
    if level.is_nan() {
        return 0;
    }
    level.clamp(0.0, 6.0) as u32
}

/// Spring constant k = sqrt(3) h E / 5 of the surface and normal springs (diagonals take 2k/3).
pub fn shell_spring_constant(shell_modulus: f64, thickness: f64) -> f64 {
    3.0_f64.sqrt() * thickness * shell_modulus / 5.0
}

/// One built shell particle. Nodes 0..n are the outer sphere, n..2n the inner one, with inner
/// node n + i beneath outer node i.
#[derive(Clone, Debug)]
pub struct ShellParticle {
    pub network: SpringNetwork,
    /// The outer sphere's triangles, facing out.
    pub surface: Surface,
    /// The closed surface that bounds the shell for the fluid coupling: the outer sphere facing
    /// out and the inner sphere facing the centre, so that the fluid fills the shell's inside as
    /// well as its outside. Triangles `0..surface.triangles().len()` are the outer ones.
    pub fluid_boundary: Vec<[u32; 3]>,
    pub nodes_per_sphere: usize,
    pub radius: f64,
    pub thickness: f64,
    /// The k of surface and normal springs.
    pub spring_constant: f64,
}

impl ShellParticle {
    /// Indices of the outer sphere's nodes, the ones that touch fluid and take part in contact.
    pub fn outer_nodes(&self) -> std::ops::Range<usize> {
        0..self.nodes_per_sphere
    }

    /// Mean outer radius about the centre of mass.
    pub fn mean_outer_radius(&self) -> f64 {
        let c = self.network.center_of_mass();
        let x = self.network.positions();
        self.outer_nodes().map(|i| (x[i] - c).length()).sum::<f64>() / self.nodes_per_sphere as f64
    }
}

/// Builds a shell particle centred at `center`.
pub fn build_shell(spec: &ShellSpec, center: DVec3) -> Result<ShellParticle, SolidError> {
    let invalid = |reason: String| SolidError::InvalidSpec {
        what: "shell particle",
        reason,
    };
    if !(spec.radius.is_finite() && spec.radius > 0.0) {
        return Err(invalid(format!(
            "radius = {} must be positive",
            spec.radius
        )));
    }
    if !(spec.shell_modulus.is_finite() && spec.shell_modulus > 0.0) {
        return Err(invalid(format!(
            "shell_modulus = {} must be positive",
            spec.shell_modulus
        )));
    }
    if !(spec.density.is_finite() && spec.density > 0.0) {
        return Err(invalid(format!(
            "density = {} must be positive",
            spec.density
        )));
    }
    if spec.subdivisions > 6 {
        return Err(invalid(format!(
            "subdivisions = {} is above 6 (40962 nodes)",
            spec.subdivisions
        )));
    }
    let (unit, triangles) = geodesic_sphere(spec.subdivisions);
    let edges = edges_of(&triangles);
    let h = spec
        .thickness
        .unwrap_or_else(|| default_thickness(spec.radius, mean_edge(&unit, &edges)));
    if !(h.is_finite() && h > 0.0 && h < spec.radius) {
        return Err(invalid(format!(
            "thickness = {h} must be positive and below the radius"
        )));
    }
    let n = unit.len();
    let k = shell_spring_constant(spec.shell_modulus, h);
    let mass = spec.density * shell_volume(spec.radius, h) / (2 * n) as f64;
    let mut network = SpringNetwork::new();
    for r in [spec.radius, spec.radius - h] {
        for u in &unit {
            network.add_node(center + *u * r, mass, false)?;
        }
    }
    for &(a, b) in &edges {
        let (a, b) = (a as usize, b as usize);
        network.add_spring(a, b, k)?;
        network.add_spring(n + a, n + b, k)?;
        // Both diagonals of the quad between the two spheres over this edge.
        network.add_spring(n + a, b, 2.0 * k / 3.0)?;
        network.add_spring(n + b, a, 2.0 * k / 3.0)?;
    }
    for i in 0..n {
        network.add_spring(i, n + i, k)?;
    }
    let n32 = n as u32;
    let mut fluid_boundary = triangles.clone();
    fluid_boundary.extend(
        triangles
            .iter()
            .map(|&[a, b, c]| [n32 + a, n32 + c, n32 + b]),
    );
    Ok(ShellParticle {
        network,
        surface: Surface::from_triangles(triangles),
        fluid_boundary,
        nodes_per_sphere: n,
        radius: spec.radius,
        thickness: h,
        spring_constant: k,
    })
}

/// The mean edge length of a mesh with vertices `unit` and edges `edges`.
fn mean_edge(unit: &[DVec3], edges: &[(u32, u32)]) -> f64 {
    edges
        .iter()
        .map(|&(a, b)| (unit[a as usize] - unit[b as usize]).length())
        .sum::<f64>()
        / edges.len() as f64
}

/// The gap a shell of outer radius `radius` takes when its spec gives none: the mean edge length
/// at the mid-surface radius R - h/2, the a = h of the modulus estimate, h = a_unit (R - h/2) with
/// `unit_edge` = a_unit the mean edge of the unit geodesic sphere. For R = 10 and 642 nodes this
/// is the thesis's 1.4; smaller shells keep that thickness (see COUPLED_SHELL_THICKNESS).
fn default_thickness(radius: f64, unit_edge: f64) -> f64 {
    (unit_edge * radius / (1.0 + unit_edge / 2.0)).max(COUPLED_SHELL_THICKNESS)
}

/// The gap between the two spheres of the shell `spec` describes: its `thickness`, or the
/// default the builder takes. Builds the unit geodesic sphere of the spec's level to measure its
/// edges (at most 40962 vertices); the spec is not otherwise checked.
pub fn shell_thickness(spec: &ShellSpec) -> f64 {
    spec.thickness
        .unwrap_or_else(|| default_thickness(spec.radius, unit_mean_edge(spec.subdivisions)))
}

/// The mean edge length of the unit geodesic sphere subdivided `levels` times (clamped to the
/// builder's 6), measured on the sphere the builder makes: at most 40962 vertices.
pub fn unit_mean_edge(levels: u32) -> f64 {
    let (unit, triangles) = geodesic_sphere(levels.min(6));
    mean_edge(&unit, &edges_of(&triangles))
}

/// The volume of solid between the two spheres of a shell of outer radius `radius` and gap
/// `thickness`: the volume its mass is the density times.
pub fn shell_volume(radius: f64, thickness: f64) -> f64 {
    4.0 / 3.0 * std::f64::consts::PI * (radius.powi(3) - (radius - thickness).powi(3))
}

/// Unit-sphere vertices and outward triangles of an icosahedron subdivided `levels` times, each
/// new midpoint projected onto the sphere.
pub fn geodesic_sphere(levels: u32) -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let t = (1.0 + 5.0_f64.sqrt()) / 2.0;
    let mut v: Vec<DVec3> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|p| DVec3::from_array(*p).normalize())
    .collect();
    let mut f: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut midpoint = |a: u32, b: u32, v: &mut Vec<DVec3>| -> u32 {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                v.push(((v[a as usize] + v[b as usize]) * 0.5).normalize());
                (v.len() - 1) as u32
            })
        };
        let mut next = Vec::with_capacity(4 * f.len());
        for [a, b, c] in f {
            let ab = midpoint(a, b, &mut v);
            let bc = midpoint(b, c, &mut v);
            let ca = midpoint(c, a, &mut v);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        f = next;
    }
    (v, f)
}

/// Every edge of a triangle mesh once, as (smaller, larger) index pairs in a stable order.
fn edges_of(triangles: &[[u32; 3]]) -> Vec<(u32, u32)> {
    let mut e: Vec<(u32, u32)> = triangles
        .iter()
        .flat_map(|&[a, b, c]| [(a, b), (b, c), (c, a)])
        .map(|(a, b)| (a.min(b), a.max(b)))
        .collect();
    e.sort_unstable();
    e.dedup();
    e
}
