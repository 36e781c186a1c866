//! A copy of a lattice's population deviations in the precision its backend stores them in.
//!
//! A checkpoint and the whole-state check need every population once. Held as f64 whatever the
//! backend, that copy was 152 bytes a cell, twice the f32 lattice it was taken from; held in the
//! backend's own precision it is 76 bytes for f32 (and for 16-bit GPU storage, whose values
//! widen to f32 exactly) and nothing is rounded on the way out or back in.

/// Population deviations g_i, direction-major (population i of cell c at i * cells + c).
#[derive(Clone, Debug, PartialEq)]
pub enum Populations {
    F64(Vec<f64>),
    F32(Vec<f32>),
}

impl Default for Populations {
    fn default() -> Self {
        Self::F64(Vec::new())
    }
}

impl From<Vec<f64>> for Populations {
    fn from(v: Vec<f64>) -> Self {
        Self::F64(v)
    }
}

impl From<Vec<f32>> for Populations {
    fn from(v: Vec<f32>) -> Self {
        Self::F32(v)
    }
}

impl Populations {
    pub fn len(&self) -> usize {
        match self {
            Self::F64(v) => v.len(),
            Self::F32(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Bytes of one stored value.
    pub fn value_bytes(&self) -> usize {
        match self {
            Self::F64(_) => 8,
            Self::F32(_) => 4,
        }
    }

    /// Value `i`, widened to f64 (exactly).
    pub fn get(&self, i: usize) -> f64 {
        match self {
            Self::F64(v) => v[i],
            Self::F32(v) => v[i] as f64,
        }
    }

    /// Every value widened to f64, for tests and tools that compare across precisions.
    pub fn to_f64(&self) -> Vec<f64> {
        match self {
            Self::F64(v) => v.clone(),
            Self::F32(v) => v.iter().map(|&g| g as f64).collect(),
        }
    }

    /// The first value (index and value) that is not finite or whose magnitude exceeds `bound`.
    pub fn first_outside(&self, bound: f64) -> Option<(usize, f64)> {
        match self {
            Self::F64(v) => first_outside(v, bound),
            Self::F32(v) => first_outside(v, bound),
        }
    }
}

/// One direction's population deviations (every cell, in the lattice's cell order), in the
/// precision the backend stores them in: what a checkpoint is written from one direction at a
/// time, so that no copy of the whole lattice is made on the host.
#[derive(Clone, Copy, Debug)]
pub enum DirectionValues<'a> {
    F64(&'a [f64]),
    F32(&'a [f32]),
}

impl DirectionValues<'_> {
    pub fn len(&self) -> usize {
        match self {
            Self::F64(v) => v.len(),
            Self::F32(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The first value (index in the direction, and value) that is not finite or whose
    /// magnitude exceeds `bound`.
    pub fn first_outside(&self, bound: f64) -> Option<(usize, f64)> {
        match self {
            Self::F64(v) => first_outside(v, bound),
            Self::F32(v) => first_outside(v, bound),
        }
    }
}

/// Room for one direction's population deviations, in the precision the backend stores them in,
/// for a reader to fill (a checkpoint restored one direction at a time).
#[derive(Debug)]
pub enum DirectionSlot<'a> {
    F64(&'a mut [f64]),
    F32(&'a mut [f32]),
}

impl DirectionSlot<'_> {
    pub fn len(&self) -> usize {
        match self {
            Self::F64(v) => v.len(),
            Self::F32(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The values as they are now, for checking what a reader put there.
    pub fn values(&self) -> DirectionValues<'_> {
        match self {
            Self::F64(v) => DirectionValues::F64(v),
            Self::F32(v) => DirectionValues::F32(v),
        }
    }
}

impl Populations {
    /// Direction `i` of a copy of `cells` cells a direction.
    pub fn direction(&self, i: usize, cells: usize) -> DirectionValues<'_> {
        let r = i * cells..(i + 1) * cells;
        match self {
            Self::F64(v) => DirectionValues::F64(&v[r]),
            Self::F32(v) => DirectionValues::F32(&v[r]),
        }
    }
}

/// A value that widens to f64 exactly: the precisions populations are stored in.
pub trait Widen: Copy + Send + Sync {
    fn widen(self) -> f64;
}

impl Widen for f64 {
    fn widen(self) -> f64 {
        self
    }
}

impl Widen for f32 {
    fn widen(self) -> f64 {
        self as f64
    }
}

/// The first of `values` (index and value, widened) that is not finite or has a magnitude above
/// `bound`, with the same answer as a plain scan.
///
/// The values are searched in blocks of 16,384 (`SEARCH_BLOCK`), in parallel over the blocks
/// from a million values on: a block is tested whole by a loop without early exit, which
/// vectorises, and only the first block that holds an offending value is searched value by value.
/// A parallel search value by value (rayon's `position_first` over the values) tested the shared
/// best match before every value: 5.7 s of CPU time for the 16 x 16 array's 437 million
/// populations, where reading them takes a tenth of a second.
pub fn first_outside<T: Widen>(values: &[T], bound: f64) -> Option<(usize, f64)> {
    use rayon::prelude::*;
    let bad = |g: f64| !(g.is_finite() && g.abs() <= bound);
    let any_bad = |block: &[T]| block.iter().fold(false, |acc, g| acc | bad(g.widen()));
    let block = values
        .par_chunks(SEARCH_BLOCK)
        .with_min_len((1 << 20) / SEARCH_BLOCK)
        .position_first(any_bad)?;
    let start = block * SEARCH_BLOCK;
    let end = values.len().min(start + SEARCH_BLOCK);
    let i = start
        + values[start..end]
            .iter()
            .position(|g| bad(g.widen()))
            .expect("the block holds an offending value");
    Some((i, values[i].widen()))
}

/// Values per block of [`first_outside`]'s search.
const SEARCH_BLOCK: usize = 1 << 14;

#[cfg(test)]
mod tests {
    use super::*;

    /// The search finds the first offending value whatever its kind, in both precisions, and in
    /// the parallel range as in the serial one.
    #[test]
    fn first_outside_finds_the_first_bad_value() {
        for n in [10usize, 3 << 20, SEARCH_BLOCK, SEARCH_BLOCK + 1] {
            let mut v = vec![0.25_f64; n];
            assert_eq!(first_outside(&v, 1.0), None);
            v[n - 1] = f64::NAN;
            v[n / 2] = -1.5;
            v[n / 3 + 1] = f64::INFINITY;
            let want = (n / 3 + 1, f64::INFINITY);
            assert_eq!(Populations::F64(v.clone()).first_outside(1.0), Some(want));
            let v32: Vec<f32> = v.iter().map(|&g| g as f32).collect();
            assert_eq!(Populations::F32(v32).first_outside(1.0), Some(want));
            // The bound itself is allowed.
            let edge = vec![1.0_f32, -1.0];
            assert_eq!(first_outside(&edge, 1.0), None);
        }
    }

    /// The block search gives the plain scan's answer wherever the offending values lie: at a
    /// block's first or last value, at either end of the values, several in one block, and one in
    /// each of several blocks searched in parallel, in both precisions.
    #[test]
    fn the_block_search_gives_the_plain_scan() {
        let n = 3 << 20;
        let b = SEARCH_BLOCK;
        let placements: [&[usize]; 8] = [
            &[0],
            &[n - 1],
            &[b - 1],
            &[b],
            &[7 * b - 1, 7 * b],
            &[5 * b + 3, 5 * b + 2, 5 * b + 9],
            &[n - 2, 100 * b + 17, 150 * b],
            &[40 * b + 1, 39 * b + b - 1, n / 2],
        ];
        let plain = |v: &[f64]| {
            v.iter()
                .position(|g| !(g.is_finite() && g.abs() <= 1.0))
                .map(|i| (i, v[i]))
        };
        for (k, at) in placements.iter().enumerate() {
            let mut v = vec![-0.5_f64; n];
            for (j, &i) in at.iter().enumerate() {
                v[i] = [f64::NAN, 2.0, f64::NEG_INFINITY][j % 3];
            }
            let want = plain(&v);
            assert!(want.is_some());
            let got = first_outside(&v, 1.0);
            assert_eq!(
                format!("{got:?}"),
                format!("{want:?}"),
                "placement {k} in f64"
            );
            let v32: Vec<f32> = v.iter().map(|&g| g as f32).collect();
            let got = first_outside(&v32, 1.0);
            assert_eq!(
                format!("{got:?}"),
                format!("{want:?}"),
                "placement {k} in f32"
            );
        }
    }

    #[test]
    fn values_widen_exactly() {
        let p = Populations::F32(vec![0.1, -3.5e-8]);
        assert_eq!(p.to_f64(), vec![0.1_f32 as f64, -3.5e-8_f32 as f64]);
        assert_eq!(p.get(0), 0.1_f32 as f64);
        assert_eq!(p.value_bytes(), 4);
        assert_eq!(p.len(), 2);
    }
}
