//! The geometric predicates the coupling is built on: which side of a surface triangle's plane a
//! lattice node lies on, whether a lattice column passes through a triangle's shadow, and where a
//! lattice link crosses a triangle.
//!
//! The covered cells (`cover.rs`) and the links (`surface_links.rs`) must agree: a fluid cell
//! whose neighbour is covered has to find a link to it, or it would pull a stale population out
//! of the body. Both therefore decide "which side of triangle T is node p on" with the one
//! function [`Triangle::outside`], and ties (a node exactly on a plane, a column exactly on a
//! shadow edge) are broken by one symbolic perturbation of every lattice node,
//! p + (e1, e2, e3) with 0 < e3 << e2 << e1 infinitesimal, so that no node ever lies on a plane or
//! an edge and every surface is crossed exactly once per sheet. The shadow test computes each
//! edge's function from the edge's endpoints in a fixed (node index) order, so the two triangles
//! sharing an edge get exactly opposite values and a column on the edge counts for one of them
//! only. Nothing here knows about cells, bodies or the fluid.

use glam::DVec3;

/// A surface triangle at the current node positions, with its outward (fluid-side) normal.
#[derive(Clone, Copy, Debug)]
pub struct Triangle {
    /// Corner positions, counter-clockwise seen from the fluid.
    pub p: [DVec3; 3],
    /// Corner node indices (for the fixed edge order of the shadow test).
    pub nodes: [u32; 3],
    /// (p1 - p0) x (p2 - p0): outward, twice the area.
    pub normal: DVec3,
}

/// Sign of the perturbation n . (e1, e2, e3): the sign of the first non-zero component of n.
#[inline]
fn perturbed_positive(n: DVec3) -> bool {
    if n.x != 0.0 {
        n.x > 0.0
    } else if n.y != 0.0 {
        n.y > 0.0
    } else {
        n.z > 0.0
    }
}

impl Triangle {
    pub fn new(p: [DVec3; 3], nodes: [u32; 3]) -> Self {
        let normal = (p[1] - p[0]).cross(p[2] - p[0]);
        Self { p, nodes, normal }
    }

    /// Whether the triangle has no area (its plane is undefined); such a triangle is ignored.
    pub fn is_degenerate(&self) -> bool {
        let area2 = self.normal.length_squared();
        area2.is_nan() || area2 <= 0.0 || !self.normal.is_finite()
    }

    /// Signed distance of `x` from the plane, times |normal|.
    #[inline]
    pub fn plane_value(&self, x: DVec3) -> f64 {
        self.normal.dot(x - self.p[0])
    }

    /// Whether `x` (a lattice node, perturbed) lies on the fluid side of the plane.
    #[inline]
    pub fn outside(&self, x: DVec3) -> bool {
        self.side(x).0
    }

    /// [`Triangle::outside`] and [`Triangle::plane_value`] together.
    #[inline]
    pub fn side(&self, x: DVec3) -> (bool, f64) {
        let d = self.plane_value(x);
        let out = if d != 0.0 {
            d > 0.0
        } else {
            perturbed_positive(self.normal)
        };
        (out, d)
    }

    /// Whether the plane passes below the perturbed lattice node `x` along its column, for a
    /// triangle that the column crosses (normal.y != 0).
    #[inline]
    pub fn is_below(&self, x: DVec3) -> bool {
        self.outside(x) == (self.normal.y > 0.0)
    }

    /// Whether the perturbed column through (x, z) passes through the triangle's shadow on the
    /// x-z plane. Triangles that are vertical in projection are never crossed.
    pub fn shadow_contains(&self, x: f64, z: f64) -> bool {
        self.shadow().contains(x, z)
    }

    /// The triangle's shadow on the x-z plane, set up for testing many columns.
    pub fn shadow(&self) -> Shadow {
        let edges = [0, 1, 2].map(|a| {
            let b = (a + 1) % 3;
            // The edge function from the endpoints in node-index order, so the neighbour that
            // shares this edge (traversed the other way) computes exactly the negated value.
            let (u, v, flip) = if self.nodes[a] < self.nodes[b] {
                (self.p[a], self.p[b], false)
            } else {
                (self.p[b], self.p[a], true)
            };
            ShadowEdge {
                u: [u.x, u.z],
                d: [v.x - u.x, v.z - u.z],
                // d/dx of the edge function is -(v.z - u.z); the perturbation moves x first.
                on_edge: if v.z != u.z { v.z < u.z } else { v.x > u.x },
                flip,
            }
        });
        Shadow {
            edges,
            area: self.normal.y,
        }
    }

    /// Height y at which the plane meets the column through (x, z) (normal.y != 0).
    pub fn column_height(&self, x: f64, z: f64) -> f64 {
        let n = self.normal;
        let a = self.p[0];
        a.y - (n.x * (x - a.x) + n.z * (z - a.z)) / n.y
    }

    /// A fast form of [`Triangle::weights`] for many points of the plane: the triangle projected
    /// along its normal's largest axis, with the inverse of its edge matrix.
    pub fn projector(&self) -> Projector {
        let n = self.normal.abs();
        let drop = if n.x >= n.y && n.x >= n.z {
            0
        } else if n.y >= n.z {
            1
        } else {
            2
        };
        let (u, v) = match drop {
            0 => (1, 2),
            1 => (2, 0),
            _ => (0, 1),
        };
        let a = [self.p[0][u], self.p[0][v]];
        let e1 = [self.p[1][u] - a[0], self.p[1][v] - a[1]];
        let e2 = [self.p[2][u] - a[0], self.p[2][v] - a[1]];
        let det = e1[0] * e2[1] - e1[1] * e2[0];
        Projector {
            axes: [u, v],
            origin: a,
            inverse: [e2[1] / det, -e2[0] / det, -e1[1] / det, e1[0] / det],
        }
    }

    /// Barycentric weights of a point in the triangle's plane, clamped into the triangle and
    /// normalised; `None` if the point lies outside by more than a relative 1e-9 (the link test is
    /// inclusive so that a crossing on a shared edge is found by at least one of the two).
    pub fn weights(&self, x: DVec3) -> Option<[f64; 3]> {
        let v0 = self.p[1] - self.p[0];
        let v1 = self.p[2] - self.p[0];
        let v2 = x - self.p[0];
        let (d00, d01, d11) = (v0.dot(v0), v0.dot(v1), v1.dot(v1));
        let (d20, d21) = (v2.dot(v0), v2.dot(v1));
        let den = d00 * d11 - d01 * d01;
        if den.is_nan() || den <= 0.0 {
            return None;
        }
        let wb = (d11 * d20 - d01 * d21) / den;
        let wc = (d00 * d21 - d01 * d20) / den;
        let wa = 1.0 - wb - wc;
        const TOL: f64 = 1e-9;
        if wa < -TOL || wb < -TOL || wc < -TOL {
            return None;
        }
        let w = [wa.max(0.0), wb.max(0.0), wc.max(0.0)];
        let s = w[0] + w[1] + w[2];
        Some(w.map(|v| v / s))
    }
}

/// Barycentric weights of points in one triangle's plane, from a 2-D projection (see
/// [`Triangle::projector`]).
#[derive(Clone, Copy, Debug)]
pub struct Projector {
    axes: [usize; 2],
    origin: [f64; 2],
    /// Inverse of the 2 x 2 matrix of the projected edges, row-major.
    inverse: [f64; 4],
}

impl Projector {
    /// As [`Triangle::weights`]: clamped and normalised, or `None` outside by more than 1e-9.
    #[inline]
    pub fn weights(&self, x: DVec3) -> Option<[f64; 3]> {
        let d = [
            x[self.axes[0]] - self.origin[0],
            x[self.axes[1]] - self.origin[1],
        ];
        let wb = self.inverse[0] * d[0] + self.inverse[1] * d[1];
        let wc = self.inverse[2] * d[0] + self.inverse[3] * d[1];
        let wa = 1.0 - wb - wc;
        const TOL: f64 = 1e-9;
        if !(wa >= -TOL && wb >= -TOL && wc >= -TOL) {
            return None;
        }
        let w = [wa.max(0.0), wb.max(0.0), wc.max(0.0)];
        let s = w[0] + w[1] + w[2];
        Some(w.map(|v| v / s))
    }
}

/// floor and ceil as integers, saturating; without SSE4.1 (the baseline target) `f64::floor`
/// is a library call, which cost the line scan a tenth of its time.
pub fn floor_int(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

pub fn ceil_int(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) < x {
        t.saturating_add(1)
    } else {
        t
    }
}

/// One edge of a [`Shadow`]: its first endpoint on the (x, z) axes and the step to the second,
/// in node-index order.
#[derive(Clone, Copy, Debug)]
struct ShadowEdge {
    u: [f64; 2],
    d: [f64; 2],
    /// The side the perturbation puts a column exactly on the edge's line.
    on_edge: bool,
    /// Whether node-index order runs against the triangle's own.
    flip: bool,
}

/// A triangle's shadow on the x-z plane (see [`Triangle::shadow`]).
#[derive(Clone, Copy, Debug)]
pub struct Shadow {
    edges: [ShadowEdge; 3],
    /// The triangle's normal.y: minus the shadow's area, twice.
    area: f64,
}

impl Shadow {
    /// Whether the perturbed column through (x, z) passes through the shadow.
    #[inline]
    pub fn contains(&self, x: f64, z: f64) -> bool {
        if self.area == 0.0 {
            return false;
        }
        let mut inside = true;
        for e in &self.edges {
            let value = e.d[0] * (z - e.u[1]) - e.d[1] * (x - e.u[0]);
            let positive = if value != 0.0 { value > 0.0 } else { e.on_edge };
            // The edge function of a -> b is positive exactly when `positive != flip`. Interior
            // points give every edge the sign of the projected area (b - a) x (c - a) on the
            // (x, z) axes, which is -normal.y.
            inside &= (positive != e.flip) == (self.area < 0.0);
        }
        inside
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tri(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> Triangle {
        Triangle::new([DVec3::from(a), DVec3::from(b), DVec3::from(c)], [0, 1, 2])
    }

    #[test]
    fn a_column_through_a_shared_edge_counts_for_exactly_one_triangle() {
        // Two triangles of an upward face share the edge (0,0,0)-(1,0,1); columns on the edge,
        // at its ends and off it must hit exactly one of them.
        let p = [
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(1.0, 0.0, 0.0),
            DVec3::new(1.0, 0.0, 1.0),
            DVec3::new(0.0, 0.0, 1.0),
        ];
        // Counter-clockwise seen from +y: (0, 3, 2) and (0, 2, 1) face up.
        let t1 = Triangle::new([p[0], p[3], p[2]], [0, 3, 2]);
        let t2 = Triangle::new([p[0], p[2], p[1]], [0, 2, 1]);
        assert!(t1.normal.y > 0.0 && t2.normal.y > 0.0);
        // On the outer edges the perturbation (x + e1, z + e3) decides: in at x = 0 and z = 0,
        // out at x = 1.
        for (x, z) in [
            (0.5, 0.5),
            (0.25, 0.25),
            (0.7, 0.3),
            (0.3, 0.7),
            (0.5, 0.0),
            (0.0, 0.5),
        ] {
            let hits = [&t1, &t2]
                .iter()
                .filter(|t| t.shadow_contains(x, z))
                .count();
            assert_eq!(hits, 1, "column ({x}, {z}) hit {hits} triangles");
        }
        for (x, z) in [(1.5, 0.5), (1.0, 0.5), (0.5, 1.0)] {
            assert!(
                !t1.shadow_contains(x, z) && !t2.shadow_contains(x, z),
                "({x}, {z})"
            );
        }
    }

    #[test]
    fn a_node_on_a_plane_is_put_on_one_side_consistently() {
        let t = tri([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]);
        // normal = (1,0,0) x (0,0,-1) = (0, 1, 0): outside is +y.
        assert!(t.normal.y > 0.0);
        assert!(t.outside(DVec3::new(0.2, 1e-300, -0.2)));
        assert!(!t.outside(DVec3::new(0.2, -1e-300, -0.2)));
        // Exactly on the plane: the perturbation moves it by +e2 along y, to the outside.
        assert!(t.outside(DVec3::new(0.2, 0.0, -0.2)));
    }

    #[test]
    fn weights_interpolate_the_corners_and_refuse_points_outside() {
        let t = tri([0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]);
        let w = t.weights(DVec3::new(0.5, 0.5, 0.0)).expect("inside");
        assert!((w[0] - 0.5).abs() < 1e-15 && (w[1] - 0.25).abs() < 1e-15);
        assert!(t.weights(DVec3::new(1.5, 1.5, 0.0)).is_none());
        let fast = t.projector();
        let wf = fast.weights(DVec3::new(0.5, 0.5, 0.0)).expect("inside");
        assert!(wf.iter().zip(&w).all(|(a, b)| (a - b).abs() < 1e-15));
        assert!(fast.weights(DVec3::new(1.5, 1.5, 0.0)).is_none());
        let slope = tri([0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, -1.0]);
        assert!((slope.column_height(0.25, -0.5) - 0.25).abs() < 1e-15);
    }
}
