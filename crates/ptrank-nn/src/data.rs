//! Demonstrations as batches for the nets: images resized to the VAE's input, state vectors,
//! comparison lists, and the seeded streams behind batch order and VAE noise.

use burn::tensor::{Device, Tensor, TensorData};
use ptrank_core::{Comparisons, Demonstrations, Error, Result, RowComparison};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Gray square frames, every frame of every demonstration, in the order of
/// [`Demonstrations::global_index`].
#[derive(Debug, Clone)]
pub struct ImageSet {
    side: usize,
    pixels: Vec<f32>,
}

/// True when an observation shape is a gray (`[H, W]`) or colour (`[H, W, 3]`) image.
pub fn is_image_shape(shape: &[usize]) -> bool {
    (shape.len() == 2 && shape.iter().all(|&s| s >= 2)) || (shape.len() == 3 && shape[2] == 3 && shape[0] >= 2)
}

impl ImageSet {
    /// Frames of `obs` rows with per-frame shape `shape`, converted to gray, resized to
    /// `side × side` (bilinear) and checked to lie in [0, 1].
    pub fn from_rows(obs: ndarray::ArrayView2<'_, f32>, shape: &[usize], side: usize) -> Result<Self> {
        if !is_image_shape(shape) {
            return Err(Error::InvalidData(format!(
                "observations of shape {shape:?} are not images ([H, W] gray or [H, W, 3] colour)"
            )));
        }
        let (h, w) = (shape[0], shape[1]);
        let color = shape.len() == 3;
        if obs.ncols() != shape.iter().product::<usize>() {
            return Err(Error::InvalidData(format!(
                "observation rows hold {} values, but frames of shape {shape:?} need {}",
                obs.ncols(),
                shape.iter().product::<usize>()
            )));
        }
        let mut pixels = Vec::with_capacity(obs.nrows() * side * side);
        let mut gray = vec![0f32; h * w];
        for (t, row) in obs.rows().into_iter().enumerate() {
            for (i, g) in gray.iter_mut().enumerate() {
                // Rec. 709 luma, as frames are read.
                *g = if color {
                    0.2126 * row[3 * i] + 0.7152 * row[3 * i + 1] + 0.0722 * row[3 * i + 2]
                } else {
                    row[i]
                };
            }
            if let Some(bad) = gray.iter().find(|v| !v.is_finite() || **v < 0.0 || **v > 1.0) {
                return Err(Error::InvalidData(format!(
                    "frame {t} holds the pixel value {bad}; image nets need values in [0, 1]"
                )));
            }
            resize_bilinear(&gray, h, w, side, &mut pixels);
        }
        Ok(Self { side, pixels })
    }

    /// All frames of `demos`.
    pub fn from_demos(demos: &Demonstrations, side: usize) -> Result<Self> {
        Self::from_rows(demos.stacked_obs().view(), demos.obs_shape(), side)
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.pixels.len() / (self.side * self.side)
    }

    /// True with no frames.
    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }

    /// Side of the square frames.
    pub fn side(&self) -> usize {
        self.side
    }

    /// Pixels of frame `i`.
    pub fn frame(&self, i: usize) -> &[f32] {
        let n = self.side * self.side;
        &self.pixels[i * n..(i + 1) * n]
    }

    /// Frames `idx` as a `[len, 1, side, side]` tensor.
    pub fn batch(&self, idx: &[usize], device: &Device) -> Tensor<4> {
        let mut v = Vec::with_capacity(idx.len() * self.side * self.side);
        for &i in idx {
            v.extend_from_slice(self.frame(i));
        }
        Tensor::from_data(TensorData::new(v, [idx.len(), 1, self.side, self.side]), device)
    }
}

fn resize_bilinear(src: &[f32], h: usize, w: usize, side: usize, out: &mut Vec<f32>) {
    if h == side && w == side {
        out.extend_from_slice(src);
        return;
    }
    let sample = |n_src: usize, i: usize| -> (usize, usize, f32) {
        let x = ((i as f32 + 0.5) * n_src as f32 / side as f32 - 0.5).clamp(0.0, (n_src - 1) as f32);
        let lo = x.floor() as usize;
        let hi = (lo + 1).min(n_src - 1);
        (lo, hi, x - lo as f32)
    };
    for r in 0..side {
        let (r0, r1, fr) = sample(h, r);
        for c in 0..side {
            let (c0, c1, fc) = sample(w, c);
            let top = src[r0 * w + c0] * (1.0 - fc) + src[r0 * w + c1] * fc;
            let bottom = src[r1 * w + c0] * (1.0 - fc) + src[r1 * w + c1] * fc;
            out.push(top * (1.0 - fr) + bottom * fr);
        }
    }
}

/// State vectors `[n, d]`, row-major.
#[derive(Debug, Clone)]
pub struct StateSet {
    dim: usize,
    values: Vec<f32>,
}

impl StateSet {
    /// Rows of `obs` checked to have `dim` values each.
    pub fn with_width(obs: ndarray::ArrayView2<'_, f32>, dim: usize) -> Result<Self> {
        if obs.ncols() != dim {
            return Err(Error::InvalidData(format!("states have {} values, the net expects {dim}", obs.ncols())));
        }
        Self::from_rows(obs)
    }

    /// Rows of `obs`, checked finite.
    pub fn from_rows(obs: ndarray::ArrayView2<'_, f32>) -> Result<Self> {
        if let Some(bad) = obs.iter().find(|v| !v.is_finite()) {
            return Err(Error::InvalidData(format!("observations hold the non-finite value {bad}")));
        }
        Ok(Self { dim: obs.ncols(), values: obs.iter().copied().collect() })
    }

    /// Feature count.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.values.len() / self.dim.max(1)
    }

    /// True with no rows.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// Rows `idx` as a `[len, d]` tensor.
    pub fn batch(&self, idx: &[usize], device: &Device) -> Tensor<2> {
        let mut v = Vec::with_capacity(idx.len() * self.dim);
        for &i in idx {
            v.extend_from_slice(&self.values[i * self.dim..(i + 1) * self.dim]);
        }
        Tensor::from_data(TensorData::new(v, [idx.len(), self.dim]), device)
    }
}

/// Comparisons as rows of the frame table (global frame indices, [`Demonstrations::global_index`]).
pub fn row_comparisons(demos: &Demonstrations, comparisons: &Comparisons) -> Vec<RowComparison> {
    comparisons
        .iter()
        .map(|c| RowComparison {
            first: demos.global_index(c.demo, c.t1),
            second: demos.global_index(c.demo, c.t2),
            g: c.g,
        })
        .collect()
}

/// A stream seeded by (seed, purpose, index): reproducible from any step, so a resumed run
/// draws exactly what the uninterrupted run would have.
pub fn stream(seed: u64, purpose: u64, index: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(purpose);
    rng.set_word_pos(u128::from(index) << 32);
    rng
}

const ORDER: u64 = 1;
const NOISE: u64 = 2;

/// The shuffled item order of `epoch`.
pub fn epoch_order(seed: u64, epoch: u64, items: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..items).collect();
    order.shuffle(&mut stream(seed, ORDER, epoch));
    order
}

/// Standard-normal noise `[rows, cols]` for training step `step`.
pub fn step_noise(seed: u64, step: u64, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    let mut rng = stream(seed, NOISE, step);
    let v: Vec<f32> = (0..rows * cols).map(|_| StandardNormal.sample(&mut rng)).collect();
    Tensor::from_data(TensorData::new(v, [rows, cols]), device)
}
