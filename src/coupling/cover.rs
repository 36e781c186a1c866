//! Which lattice cells a body covers: the nodes inside its closed surface, by parity along
//! lattice columns.
//!
//! For every triangle, the columns (x, z) through its shadow on the x-z plane are found and the
//! height at which each crosses it. A node of such a column is inside the body when an odd number
//! of the crossings lie below it, decided per crossing with [`Triangle::is_below`], the same side
//! test the links use (see `geometry.rs`). The cost is the body's shadow area times its depth,
//! never the grid. Each covered cell records the triangle nearest to it along its column and the
//! barycentric weights there: the body's velocity at the cell and the nodes that receive the
//! momentum it exchanges when it is covered or uncovered. Fixed solid cells and cells beyond the
//! walls are never marked.

use super::Owner;
use super::geometry::{Triangle, ceil_int, floor_int};
use crate::fluid::links::Layout;
use glam::DVec3;

/// One crossing of a column with a triangle.
#[derive(Clone, Copy, Debug)]
pub struct ColumnHit {
    column: (i64, i64),
    triangle: u32,
    height: f64,
    weights: [f64; 3],
}

/// A covered cell and the surface point that owns it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Covered {
    pub cell: u32,
    pub owner: Owner,
}

/// Appends to `out` every cell that `triangles` (one closed surface of body `body`) cover.
/// `hits` is scratch kept between calls.
pub fn cover_body(
    layout: &Layout,
    fixed_solid: &[bool],
    body: u32,
    triangles: &[Triangle],
    hits: &mut Vec<ColumnHit>,
    out: &mut Vec<Covered>,
) {
    hits.clear();
    for (index, t) in triangles.iter().enumerate() {
        if t.is_degenerate() || t.normal.y == 0.0 {
            continue;
        }
        let lo = t.p[0].min(t.p[1]).min(t.p[2]);
        let hi = t.p[0].max(t.p[1]).max(t.p[2]);
        // The columns x = i + 1/2 within a quarter of a cell of the bounding box: the
        // perturbation can put a column on the box inside, and the rounding of the edge tests
        // moves an edge by some 1e-14 cells, so a column farther out is outside in every
        // arithmetic. (The whole cells around the box that were visited before added two
        // columns an axis, three times the columns of a cell-sized triangle, and none was
        // inside in 3,000 steps of each of five shipped scenes nor in the coupling tests, checked
        // with an assertion.) Half-open: an inclusive range's iterator keeps a flag of its own.
        const PAD: f64 = 0.25;
        let range =
            |l: f64, h: f64| ceil_int(l - 0.5 - PAD)..floor_int(h - 0.5 + PAD).saturating_add(1);
        let shadow = t.shadow();
        for i in range(lo.x, hi.x) {
            for k in range(lo.z, hi.z) {
                let (x, z) = (i as f64 + 0.5, k as f64 + 0.5);
                if !shadow.contains(x, z) {
                    continue;
                }
                let height = t.column_height(x, z);
                let weights = t
                    .weights(DVec3::new(x, height, z))
                    .unwrap_or([1.0 / 3.0; 3]);
                hits.push(ColumnHit {
                    column: (i, k),
                    triangle: index as u32,
                    height,
                    weights,
                });
            }
        }
    }
    hits.sort_unstable_by_key(|h| (h.column, h.triangle));
    for column in hits.chunk_by(|a, b| a.column == b.column) {
        let (i, k) = column[0].column;
        let (ymin, ymax) = column
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), h| {
                (a.min(h.height), b.max(h.height))
            });
        for j in (ymin - 0.5).floor() as i64..=(ymax - 0.5).ceil() as i64 {
            let p = DVec3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5);
            let below = column
                .iter()
                .filter(|h| triangles[h.triangle as usize].is_below(p))
                .count();
            if below % 2 == 0 {
                continue;
            }
            let Some(cell) = layout.cell_at([i, j, k]) else {
                continue;
            };
            if fixed_solid[cell] {
                continue;
            }
            let nearest = column
                .iter()
                .min_by(|a, b| {
                    (a.height - p.y)
                        .abs()
                        .total_cmp(&(b.height - p.y).abs())
                        .then(a.triangle.cmp(&b.triangle))
                })
                .expect("a column has at least one crossing");
            out.push(Covered {
                cell: cell as u32,
                owner: Owner {
                    body,
                    nodes: triangles[nearest.triangle as usize].nodes,
                    weights: nearest.weights.map(|w| w as f32),
                },
            });
        }
    }
}
