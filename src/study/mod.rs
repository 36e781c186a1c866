//! Studies: matrices of runs that measure what a numerical choice buys and what it costs.
//!
//! `accuracy` runs reference problems with known answers (plane Poiseuille flow, the drag of a
//! sphere in a simple cubic array) and a shortened cilia experiment across resolution, wall
//! scheme, collision operator, precision, solid substeps, surface weighting and backend, and
//! writes each case's error, wall time and memory as a CSV, a markdown table and figures.

pub mod accuracy;
pub mod brownian;
