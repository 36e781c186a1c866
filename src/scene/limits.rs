//! The bounds every scene value is checked against, each with the reason it exists, the helpers
//! that check one value and name its key, and the memory a run will need, estimated before
//! anything is allocated.
//!
//! Every count derived from a scene (cells, nodes, springs, links, substeps, steps) is computed
//! here or in the section checks with checked arithmetic, so that no size can wrap around and pass
//! as small. Nothing here reads a scene section by itself: the section checks in `plan.rs`,
//! `fluid.rs`, `geometry.rs` and `bodies.rs` call these helpers.

use super::SceneError;
use crate::lattice::Q;

/// Most lattice cells a run may have, solid layers included: cell indices are 32-bit in the link
/// records, the contact cell list and the GPU kernels.
pub const MAX_LATTICE_CELLS: u64 = u32::MAX as u64;

/// Most steps a run may take: times are stored as f64 step counts in the output, and above 2^53
/// consecutive steps no longer have distinct times.
pub const MAX_STEPS: u64 = 1 << 53;

/// Largest coordinate or length (lattice units) a scene may give: no lattice is longer than
/// 2^32 cells along an axis, and squared distances of this size still resolve a cell in f64.
pub const MAX_COORDINATE: f64 = 4_294_967_296.0;

/// Largest relaxation time of any mode. Beyond it a collision relaxes less than a thousandth of
/// the non-equilibrium part per step, and the viscous error terms, which grow as (tau - 1/2)^2,
/// dominate the solution.
pub const MAX_TAU: f64 = 1000.0;

/// Rest densities outside this range are refused: lattice units put the density near 1, and far
/// from it f32 populations underflow or the mass sums overflow.
pub const DENSITY_RANGE: (f64, f64) = (1e-6, 1e6);

/// The fastest a driving force may oscillate: pi per step, the Nyquist frequency of the time step.
pub const MAX_ANGULAR_FREQUENCY: f64 = std::f64::consts::PI;

/// Most lattice-spring nodes of one body: a cilium or shell of more nodes costs more per substep
/// than the fluid of any box that fits in memory with it.
pub const MAX_BODY_NODES: u64 = 1 << 24;

/// Shortest spring a body may be built of, in lattice cells: a cilium's node spacing and a
/// shell's mean edge. The fluid sees a surface only where a lattice link crosses it, one cell
/// apart, so nodes closer than half a cell add no resolution, while the solid's cost grows as the
/// number of nodes times the Verlet substeps, which grow as the spacing falls (the nodes' masses
/// shrink with the square of the spacing and their springs' stiffness only with the spacing). A
/// shell of radius 4 at 6 subdivisions (edges of 0.08 cells) took 325 ms a step in its solid,
/// a cilium at a spacing of 0.1 took 956 ms, against 0.2 and 1.6 ms at 1.4 and 0.5 cells; the
/// thesis's bodies are at 1.33 and 1.4.
pub const MIN_BODY_SPACING: f64 = 0.5;

/// Bytes a run holds per lattice cell besides the two population lattices: the solid flags of
/// the CPU backend, fixed, now and ahead (the copy that takes the next step's node changes while
/// a stream-collide still reads the mask).
const MASK_BYTES_PER_CELL: u64 = 3;

/// Bytes per lattice cell of a run that reads the fields (snapshots, planes, tracers): the f64
/// density and velocity read back, and their reordered copy for a snapshot. The stability guard
/// and the diagnostics need none: the CPU reduces the fields without holding them.
const FIELD_BYTES_PER_CELL: u64 = 4 * 8 + 4 * 8;

/// Host bytes per lattice cell of a GPU run, whose populations live on the device: the two solid
/// masks and the u32 flags uploaded once.
const GPU_HOST_MASK_BYTES_PER_CELL: u64 = 2 + 4;

/// Host bytes per lattice cell of a GPU run that reads the fields: the f64 density and velocity
/// read back and their f32 staging copy.
const GPU_HOST_FIELD_BYTES_PER_CELL: u64 = 4 * 8 + 4 * 4;

/// Host bytes per lattice cell that a GPU run's populations pass through, one direction at a
/// time, at its most (resuming from a checkpoint): the direction read from the file in f32 (4),
/// its copy that the backend fills (4), its stored bytes (at most 4: f32, or two directions of
/// 16 bits) and wgpu's staging copy of them (4). Writing one, or searching the last step's
/// populations, one direction comes back through the staging buffer the run keeps (4, or the
/// field read-back's staging when that is larger) and 16-bit values widen into 4 bytes a cell;
/// the initial flow is formed a direction at a time as well (`FluidSolver::set_uniform_flow`).
const GPU_CHECKPOINT_BYTES_PER_CELL: u64 = 4 * 4;

/// Bytes of one wall link: the link record shared with WGSL, its force, and its owner.
const LINK_BYTES: u64 = 32 + 16 + 16;

/// Bytes per lattice-spring node: position, velocity, force, mass and anchor flag in the network,
/// the stage's external-force buffer, the contact stage's copies, and the checkpoint copy.
const NODE_BYTES: u64 = 3 * 24 + 8 + 1 + 24 + 48 + 48;

/// Bytes per spring (two node indices, stiffness and rest length).
const SPRING_BYTES: u64 = 24;

/// The checks of one scene file: every error names this file.
pub(crate) struct Check<'a> {
    pub file: &'a str,
}

impl Check<'_> {
    /// The error for `key` = `value`, which is not allowed: `allowed` says what is.
    pub fn invalid(
        &self,
        key: impl Into<String>,
        value: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> SceneError {
        SceneError::Invalid {
            file: self.file.to_string(),
            key: key.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }

    /// `v` if it is finite and in [lo, hi] (the ends as `open` says), else an error naming `key`.
    pub fn number(
        &self,
        key: &str,
        v: f64,
        lo: Bound,
        hi: Bound,
        allowed: &str,
    ) -> Result<f64, SceneError> {
        if v.is_finite() && lo.below(v) && hi.above(v) {
            Ok(v)
        } else {
            Err(self.invalid(key, format!("{v:?}"), allowed))
        }
    }

    /// A finite position with every coordinate within [`MAX_COORDINATE`].
    pub fn position(&self, key: &str, v: [f64; 3]) -> Result<[f64; 3], SceneError> {
        if v.iter().all(|x| x.is_finite() && x.abs() <= MAX_COORDINATE) {
            Ok(v)
        } else {
            Err(self.invalid(
                key,
                format!("{v:?}"),
                format!("finite coordinates within +-{MAX_COORDINATE:e} (the largest lattice)"),
            ))
        }
    }

    /// The unit vector along `v`, which must be finite and not zero.
    pub fn direction(&self, key: &str, v: [f64; 3]) -> Result<[f64; 3], SceneError> {
        unit(v).ok_or_else(|| self.invalid(key, format!("{v:?}"), "a finite, non-zero direction"))
    }

    /// A whole number of steps in [lo, [`MAX_STEPS`]] from an i64 key.
    pub fn steps(&self, key: &str, v: i64, lo: u64) -> Result<u64, SceneError> {
        match u64::try_from(v) {
            Ok(n) if n >= lo && n <= MAX_STEPS => Ok(n),
            _ => Err(self.invalid(
                key,
                v,
                if lo == 0 {
                    format!("0 (none) or a positive number of steps, at most 2^53 = {MAX_STEPS}")
                } else {
                    format!("a positive number of steps, at most 2^53 = {MAX_STEPS}")
                },
            )),
        }
    }
}

/// One end of an allowed range.
#[derive(Clone, Copy, Debug)]
pub enum Bound {
    /// The end itself is allowed.
    Closed(f64),
    /// Values must stay strictly inside.
    Open(f64),
    /// No bound on this side (finiteness is still required).
    None,
}

impl Bound {
    fn below(self, v: f64) -> bool {
        match self {
            Bound::Closed(lo) => v >= lo,
            Bound::Open(lo) => v > lo,
            Bound::None => true,
        }
    }
    fn above(self, v: f64) -> bool {
        match self {
            Bound::Closed(hi) => v <= hi,
            Bound::Open(hi) => v < hi,
            Bound::None => true,
        }
    }
}

/// Euclidean norm, scaled so that components near f64::MAX do not overflow.
pub fn norm(v: [f64; 3]) -> f64 {
    let scale = v.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
    if scale == 0.0 || !scale.is_finite() {
        return scale;
    }
    let s = v.map(|x| x / scale);
    scale * (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt()
}

/// The unit vector along `v`, or `None` for a zero or non-finite vector.
pub fn unit(v: [f64; 3]) -> Option<[f64; 3]> {
    let n = norm(v);
    (v.iter().all(|x| x.is_finite()) && n > 0.0 && n.is_finite()).then(|| v.map(|x| x / n))
}

/// The memory a run needs, by part, in bytes (saturating: a sum that overflows is "too much").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MemoryEstimate {
    /// Two population lattices, the solid mask and the read-back fields.
    pub fluid: u64,
    /// What checkpoints are written and read through: one direction of populations at a time
    /// (the last step's check searches in place or direction by direction), so a cell's share
    /// is a few bytes, not a copy of the lattice.
    pub checkpoint: u64,
    /// Wall links of the faces and obstacles.
    pub links: u64,
    /// Nodes and springs of every body.
    pub bodies: u64,
}

impl MemoryEstimate {
    pub fn total(&self) -> u64 {
        self.fluid
            .saturating_add(self.checkpoint)
            .saturating_add(self.links)
            .saturating_add(self.bodies)
    }

    /// The fluid of `cells` lattice cells stored at `value_bytes` per population in `lattices`
    /// population lattices (2, or 1 streamed in place), with its fields on the host when the run
    /// `reads_fields`.
    pub fn fluid_in(cells: u64, value_bytes: u64, lattices: u64, reads_fields: bool) -> Self {
        let fields = if reads_fields {
            FIELD_BYTES_PER_CELL
        } else {
            0
        };
        let per_cell = lattices * Q as u64 * value_bytes + MASK_BYTES_PER_CELL + fields;
        Self {
            fluid: cells.saturating_mul(per_cell),
            // A checkpoint is written from the lattice in place; resuming reads one direction
            // at a time at the lattice's precision before it is copied in.
            checkpoint: cells.saturating_mul(value_bytes),
            ..Self::default()
        }
    }

    /// The host side of a GPU run's fluid of `cells` cells: the masks, the field read-backs when
    /// the run `reads_fields` (the populations are on the device), and what populations pass
    /// through one direction at a time (`GPU_CHECKPOINT_BYTES_PER_CELL`).
    pub fn gpu_host(cells: u64, reads_fields: bool) -> Self {
        let fields = if reads_fields {
            GPU_HOST_FIELD_BYTES_PER_CELL
        } else {
            0
        };
        Self {
            fluid: cells.saturating_mul(GPU_HOST_MASK_BYTES_PER_CELL + fields),
            checkpoint: cells.saturating_mul(GPU_CHECKPOINT_BYTES_PER_CELL),
            ..Self::default()
        }
    }

    /// Adds `links` wall links.
    pub fn with_links(mut self, links: u64) -> Self {
        self.links = self.links.saturating_add(links.saturating_mul(LINK_BYTES));
        self
    }

    /// Adds what coupling bodies of `nodes` nodes to a lattice of `cells` cells needs: per cell
    /// the covered-cell index, the masks, the link check's bits and the crossing index (18
    /// bytes), per body node its share of the moving links, their records, forces and owners,
    /// the crossings they are found from and the link search's scratch (5,300 bytes, measured),
    /// counted with the bodies.
    pub fn with_coupling(mut self, cells: u64, nodes: u64) -> Self {
        self.bodies = self
            .bodies
            .saturating_add(cells.saturating_mul(COUPLING_BYTES_PER_CELL))
            .saturating_add(nodes.saturating_mul(COUPLING_BYTES_PER_NODE));
        self
    }

    /// Adds bodies of `nodes` nodes and `springs` springs in all.
    pub fn with_bodies(mut self, nodes: u64, springs: u64) -> Self {
        self.bodies = self.bodies.saturating_add(
            nodes
                .saturating_mul(NODE_BYTES)
                .saturating_add(springs.saturating_mul(SPRING_BYTES)),
        );
        self
    }
}

/// Host bytes per lattice cell of a coupled run: the covered-cell slot (4), the mask copies of the
/// coupling and of the backend (2), the per-cell direction bits of the link check (4) and the
/// index of the nearest crossings (8).
const COUPLING_BYTES_PER_CELL: u64 = 18;
/// Host bytes per body node of a coupled run, measured: the 16 x 16 and the 8 x 8 array of the
/// thesis's cilia (496 nodes each) in the same 480 x 102 x 480 lattice peaked 456 MiB apart
/// (`/usr/bin/time -v`, 2 steps), 5,020 bytes a node of the 192 cilia between them, of which
/// the node and its springs take 354; the rest, 4,670. It is about ten moving links of 32 bytes,
/// their force (16), owner (24) and reflected population (8), the crossings found for them (two
/// of 48), and the scratch the link search keeps between steps: the chunks' crossings, the
/// assembly's runs, the table of nearest crossings (twice the next power of two of their count)
/// and the triangles. The segments each triangle keeps to test (about six of 40 bytes, with the
/// cells of their ends, and a header of 112, two triangles a node) added 77,028 KiB to the
/// 16 x 16 array's peak (3 steps), 621 bytes for each of its 126,976 cilium nodes: 5,291 in all,
/// rounded up here. The table's index has since moved to the cells (counted above); its entries
/// per crossing (16 bytes) are fewer than the hash slots it had (about 32 bytes a crossing), so
/// this is now an overestimate.
const COUPLING_BYTES_PER_NODE: u64 = 5_300;

/// Memory this process may still allocate, if known: the least of the machine's available
/// memory (MemAvailable), the address-space limit (`ulimit -v`) less what the process already
/// maps, and the cgroup's memory limit less its usage (a batch job's allocation).
pub fn available_memory() -> Option<u64> {
    let mut limits = Vec::new();
    if let Ok(text) = std::fs::read_to_string("/proc/meminfo") {
        limits.extend(kib_field(&text, "MemAvailable:"));
    }
    if let (Ok(l), Ok(status)) = (
        std::fs::read_to_string("/proc/self/limits"),
        std::fs::read_to_string("/proc/self/status"),
    ) && let Some(line) = l.lines().find(|l| l.starts_with("Max address space"))
        && let Some(soft) = line.split_whitespace().nth(3)
        && let Ok(bytes) = soft.parse::<u64>()
    {
        let mapped = kib_field(&status, "VmSize:").unwrap_or(0);
        limits.push(bytes.saturating_sub(mapped));
    }
    for (max, current) in [
        ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
        (
            "/sys/fs/cgroup/memory/memory.limit_in_bytes",
            "/sys/fs/cgroup/memory/memory.usage_in_bytes",
        ),
    ] {
        if let Ok(m) = std::fs::read_to_string(max)
            && let Ok(m) = m.trim().parse::<u64>()
        {
            let used = std::fs::read_to_string(current)
                .ok()
                .and_then(|c| c.trim().parse::<u64>().ok())
                .unwrap_or(0);
            limits.push(m.saturating_sub(used));
        }
    }
    limits.into_iter().min()
}

/// A "Name:   123 kB" field of a /proc file, in bytes.
fn kib_field(text: &str, name: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with(name))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib.saturating_mul(1024))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn norms_of_huge_vectors_do_not_overflow_and_bad_ones_have_no_direction() {
        assert_eq!(norm([3e300, 4e300, 0.0]), 5e300);
        assert_eq!(unit([0.0, 1e308, 0.0]), Some([0.0, 1.0, 0.0]));
        assert_eq!(unit([f64::INFINITY, 0.0, 0.0]), None);
        assert_eq!(unit([f64::NAN, 1.0, 0.0]), None);
        assert_eq!(unit([0.0; 3]), None);
    }

    #[test]
    fn a_memory_estimate_saturates_instead_of_wrapping() {
        let m = MemoryEstimate::fluid_in(u64::MAX / 3, 8, 2, true).with_bodies(u64::MAX, u64::MAX);
        assert_eq!(m.total(), u64::MAX);
    }

    #[test]
    fn the_available_memory_is_known_on_linux() {
        let m = available_memory().expect("/proc/meminfo is readable");
        assert!(m > 0);
    }
}
