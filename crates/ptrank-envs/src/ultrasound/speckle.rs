//! The fixed scatterer field: one complex amplitude per cell of a world-aligned 3-D grid,
//! a hash of the cell's integer coordinates and the phantom's seed. Nothing is stored, so the
//! field covers the whole container at a fine spacing, and the same world point always holds
//! the same scatterer.

/// A 32-bit integer hash with full avalanche (the "lowbias32" constants of C. Wellons'
/// hash-prospector search).
#[inline(always)]
pub(super) fn mix32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// A uniform number in (0, 1] from a hash.
#[inline(always)]
pub(super) fn unit(h: u32) -> f32 {
    ((h >> 8) as f32 + 1.0) * (1.0 / 16_777_216.0)
}

const GOLDEN: u32 = 0x9e37_79b9;

/// Scatterers on a grid of a given spacing; see the module header.
#[derive(Debug, Clone, Copy)]
pub(super) struct ScattererField {
    seed: u32,
}

impl ScattererField {
    pub fn new(seed: u32) -> Self {
        Self { seed }
    }

    /// The key of the grid row (all x) at elevation index `iy` and height index `iz`.
    #[inline]
    pub fn row_key(&self, iy: i32, iz: i32) -> u32 {
        mix32(mix32(self.seed ^ (iz as u32).wrapping_mul(0x85eb_ca6b)) ^ (iy as u32).wrapping_mul(0xc2b2_ae35))
    }

    /// Adds `weight ×` the raw 16-bit real and imaginary parts of the cells `ix0, ix0 + 1, ...`
    /// of one row into `re`, `im`. Raw parts are in [0, 65535]; [`Self::finish`] centres and
    /// scales the sum.
    #[inline]
    pub fn accumulate(&self, key: u32, ix0: i32, weight: f32, re: &mut [f32], im: &mut [f32]) {
        let base = key.wrapping_add((ix0 as u32).wrapping_mul(GOLDEN));
        for (i, (r, m)) in re.iter_mut().zip(im.iter_mut()).enumerate() {
            let v = mix32(base.wrapping_add((i as u32).wrapping_mul(GOLDEN)));
            *r += weight * (v & 0xffff) as f32;
            *m += weight * (v >> 16) as f32;
        }
    }

    /// Maps an accumulated raw sum with total weight `weight_sum` and Σ weight² = 1 to a
    /// zero-mean complex amplitude with E|a|² = 1: each part is uniform on [−1, 1]
    /// (variance 1/3), so both are scaled by √(3/2).
    #[inline(always)]
    pub fn finish(raw: f32, weight_sum: f32) -> f32 {
        const SCALE: f32 = 2.0 / 65_535.0;
        const NORM: f32 = 1.224_744_9; // √1.5
        NORM * (raw * SCALE - weight_sum)
    }
}
