//! Analytic wall shapes for fixed obstacles: half-spaces (off-lattice planes), spheres and infinite
//! cylinders, with the fractional distance along a lattice link to their surface.
//!
//! Positions are in the scene's continuous coordinates, where the node of cell (i, j, k) sits at
//! (i + 1/2, j + 1/2, k + 1/2). Periodic images are the caller's business (see [`Shape::contains`]).

/// A fixed solid region.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Solid where (p - point) . normal < 0; `normal` is a unit vector pointing into the fluid.
    HalfSpace {
        point: [f64; 3],
        normal: [f64; 3],
    },
    Sphere {
        center: [f64; 3],
        radius: f64,
    },
    /// Infinite cylinder around the line through `point` along the unit vector `axis`.
    Cylinder {
        point: [f64; 3],
        axis: [f64; 3],
        radius: f64,
    },
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn reject(v: [f64; 3], axis: [f64; 3]) -> [f64; 3] {
    let d = dot(v, axis);
    [v[0] - d * axis[0], v[1] - d * axis[1], v[2] - d * axis[2]]
}

/// Smallest root t in [0, 1] of |d0 + t e|^2 = r^2.
fn ray_quadric(d0: [f64; 3], e: [f64; 3], r: f64) -> Option<f64> {
    let a = dot(e, e);
    let b = 2.0 * dot(d0, e);
    let c = dot(d0, d0) - r * r;
    if a == 0.0 {
        return None;
    }
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return None;
    }
    let s = disc.sqrt();
    [(-b - s) / (2.0 * a), (-b + s) / (2.0 * a)]
        .into_iter()
        .find(|t| (0.0..=1.0).contains(t))
}

impl Shape {
    /// Whether the point lies in the solid. `shift` maps a point to the periodic image nearest the
    /// shape (identity on non-periodic axes).
    pub fn contains(&self, p: [f64; 3]) -> bool {
        match *self {
            Shape::HalfSpace { point, normal } => dot(sub(p, point), normal) < 0.0,
            Shape::Sphere { center, radius } => {
                let d = sub(p, center);
                dot(d, d) < radius * radius
            }
            Shape::Cylinder {
                point,
                axis,
                radius,
            } => {
                let d = reject(sub(p, point), axis);
                dot(d, d) < radius * radius
            }
        }
    }

    /// Fraction t in (0, 1] of the segment from the fluid point `from` to the solid point `to` at
    /// which it crosses the surface.
    pub fn crossing(&self, from: [f64; 3], to: [f64; 3]) -> Option<f64> {
        let e = sub(to, from);
        let t = match *self {
            Shape::HalfSpace { point, normal } => {
                let s0 = dot(sub(from, point), normal);
                let de = dot(e, normal);
                if de == 0.0 { None } else { Some(-s0 / de) }
            }
            Shape::Sphere { center, radius } => ray_quadric(sub(from, center), e, radius),
            Shape::Cylinder {
                point,
                axis,
                radius,
            } => ray_quadric(reject(sub(from, point), axis), reject(e, axis), radius),
        }?;
        // A node exactly on the surface counts as fluid: clamp the crossing into (0, 1].
        Some(t.clamp(1e-6, 1.0))
    }

    /// The centre-like anchor used for periodic images.
    pub fn anchor(&self) -> [f64; 3] {
        match *self {
            Shape::HalfSpace { point, .. } => point,
            Shape::Sphere { center, .. } => center,
            Shape::Cylinder { point, .. } => point,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_crossing_is_the_fractional_distance() {
        let s = Shape::HalfSpace {
            point: [0.0, 1.25, 0.0],
            normal: [0.0, 1.0, 0.0],
        };
        assert!(s.contains([0.0, 1.0, 0.0]));
        assert!(!s.contains([0.0, 1.5, 0.0]));
        let t = s
            .crossing([0.0, 1.5, 0.0], [0.0, 0.5, 0.0])
            .expect("segment crosses the plane");
        assert!((t - 0.25).abs() < 1e-12);
        let t = s
            .crossing([0.0, 1.5, 0.0], [1.0, 0.5, 0.0])
            .expect("diagonal crosses too");
        assert!((t - 0.25).abs() < 1e-12);
    }

    #[test]
    fn sphere_crossing_matches_the_radius() {
        let s = Shape::Sphere {
            center: [0.0; 3],
            radius: 2.3,
        };
        let t = s
            .crossing([3.0, 0.0, 0.0], [2.0, 0.0, 0.0])
            .expect("crosses");
        assert!((t - 0.7).abs() < 1e-12);
    }

    #[test]
    fn cylinder_ignores_the_axial_component() {
        let s = Shape::Cylinder {
            point: [0.0; 3],
            axis: [0.0, 0.0, 1.0],
            radius: 1.5,
        };
        assert!(s.contains([1.0, 1.0, 100.0]));
        let t = s
            .crossing([2.0, 0.0, 5.0], [1.0, 0.0, 6.0])
            .expect("crosses");
        assert!((t - 0.5).abs() < 1e-12);
    }
}
