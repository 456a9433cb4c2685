//! Exact GP regression with bounded maximum-likelihood hyperparameters (Rasmussen & Williams
//! 2006, ch. 2 and 5.4). Used by the GP explorer and Bayesian optimisation.

use faer::Mat;
use ndarray::{Array1, ArrayView1, ArrayView2};
use serde::{Deserialize, Serialize};

use crate::kernel::{Kernel, KernelKind};
use crate::linalg::{Cholesky, distances};
use crate::{Error, Result};

const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// Settings of an exact GP fit. The noise variance is fixed (scikit-learn's `alpha`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExactGpConfig {
    /// Kernel family.
    pub kernel: KernelKind,
    /// Bounds of the length scale searched by maximum likelihood; equal bounds fix it.
    pub lengthscale_bounds: (f64, f64),
    /// Kernel amplitude `σ²` (fixed unless `variance_bounds` differ).
    pub variance: f64,
    /// Bounds of the amplitude; equal bounds (the default) keep `variance` fixed.
    pub variance_bounds: (f64, f64),
    /// Observation noise variance added to the diagonal.
    pub noise: f64,
    /// Subtract the mean of the targets before fitting.
    pub normalize_mean: bool,
    /// Starting points per optimised dimension (spread evenly in log space).
    pub starts: usize,
}

impl Default for ExactGpConfig {
    fn default() -> Self {
        Self {
            kernel: KernelKind::Rbf,
            lengthscale_bounds: (1e-5, 1e5),
            variance: 1.0,
            variance_bounds: (1.0, 1.0),
            noise: 1e-10,
            normalize_mean: false,
            starts: 5,
        }
    }
}

/// A fitted exact GP.
#[derive(Debug, Clone)]
pub struct ExactGp {
    x: ndarray::Array2<f64>,
    kernel: Kernel,
    noise: f64,
    chol: Cholesky,
    alpha: Vec<f64>,
    y_offset: f64,
    log_marginal_likelihood: f64,
}

/// Log marginal likelihood of `y` and its gradient in `(log l, log σ²)`.
pub fn log_marginal_likelihood(
    dist: &Mat<f64>,
    y: &[f64],
    kernel: Kernel,
    noise: f64,
) -> Result<(f64, [f64; 2], Cholesky, Vec<f64>)> {
    let n = y.len();
    let mut c = Mat::<f64>::zeros(n, n);
    let mut dl = Mat::<f64>::zeros(n, n);
    // The lower triangle one column at a time (vectorised), then mirrored.
    for j in 0..n {
        kernel.eval_with_grad_many(
            &dist.col_as_slice(j)[j..],
            &mut c.col_as_slice_mut(j)[j..],
            &mut dl.col_as_slice_mut(j)[j..],
        );
    }
    for j in 0..n {
        for i in j + 1..n {
            c[(j, i)] = c[(i, j)];
            dl[(j, i)] = dl[(i, j)];
        }
        c[(j, j)] += noise;
    }
    let chol = Cholesky::new(&c, "the GP covariance K + noise·I")?;
    let alpha = chol.solve_vec(y);
    let value =
        -0.5 * y.iter().zip(&alpha).map(|(a, b)| a * b).sum::<f64>() - 0.5 * chol.log_det() - 0.5 * n as f64 * LN_2PI;
    let cinv = chol.inverse();
    let (mut gl, mut gv) = (0.0, 0.0);
    for j in 0..n {
        for i in 0..n {
            let w = alpha[i] * alpha[j] - cinv[(i, j)];
            gl += 0.5 * w * dl[(i, j)];
            // ∂K/∂log σ² = K (without the noise).
            let k = if i == j { c[(i, j)] - noise } else { c[(i, j)] };
            gv += 0.5 * w * k;
        }
    }
    Ok((value, [gl, gv], chol, alpha))
}

impl ExactGpConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        let (a, b) = self.lengthscale_bounds;
        let (c, d) = self.variance_bounds;
        if !(a > 0.0 && a <= b && b.is_finite()) {
            return Err(Error::InvalidConfig(format!("lengthscale bounds ({a}, {b}) must satisfy 0 < lower ≤ upper")));
        }
        if !(c > 0.0 && c <= d && d.is_finite()) {
            return Err(Error::InvalidConfig(format!("variance bounds ({c}, {d}) must satisfy 0 < lower ≤ upper")));
        }
        if !(self.noise >= 0.0 && self.noise.is_finite()) {
            return Err(Error::InvalidConfig("noise must be non-negative".into()));
        }
        Ok(())
    }

    /// Fits hyperparameters by bounded maximum likelihood (projected gradient ascent in log
    /// space from evenly spread starts) and conditions on `(x, y)`.
    pub fn fit(&self, x: ArrayView2<'_, f64>, y: ArrayView1<'_, f64>) -> Result<ExactGp> {
        self.validate()?;
        if x.nrows() != y.len() || x.nrows() == 0 {
            return Err(Error::InvalidInput(format!("{} inputs but {} targets", x.nrows(), y.len())));
        }
        if x.iter().chain(y.iter()).any(|v| !v.is_finite()) {
            return Err(Error::InvalidInput("GP training data contains a non-finite value".into()));
        }
        let y_offset = if self.normalize_mean { y.mean().unwrap_or(0.0) } else { 0.0 };
        let yc: Vec<f64> = y.iter().map(|v| v - y_offset).collect();
        let dist = distances(x, x);
        let lo = [self.lengthscale_bounds.0.ln(), self.variance_bounds.0.ln()];
        let hi = [self.lengthscale_bounds.1.ln(), self.variance_bounds.1.ln()];
        let free = [hi[0] > lo[0], hi[1] > lo[1]];
        let eval = |t: [f64; 2]| {
            let k = Kernel { kind: self.kernel, log_lengthscale: t[0], log_variance: t[1] };
            log_marginal_likelihood(&dist, &yc, k, self.noise).map(|(v, g, _, _)| (v, g))
        };
        let starts = self.starts.max(1);
        let grid = |d: usize, s: usize| {
            if !free[d] {
                lo[d]
            } else if starts == 1 {
                0.5 * (lo[d] + hi[d])
            } else {
                lo[d] + (hi[d] - lo[d]) * (s as f64 + 0.5) / starts as f64
            }
        };
        let mut best: Option<([f64; 2], f64)> = None;
        for s0 in 0..if free[0] { starts } else { 1 } {
            for s1 in 0..if free[1] { starts } else { 1 } {
                let start = [grid(0, s0), grid(1, s1)];
                let (t, v) = projected_ascent(start, lo, hi, free, &eval)?;
                if best.is_none_or(|(_, bv)| v > bv) {
                    best = Some((t, v));
                }
            }
        }
        let (theta, _) = best.ok_or_else(|| Error::Diverged("no start point could be evaluated".into()))?;
        let kernel = Kernel { kind: self.kernel, log_lengthscale: theta[0], log_variance: theta[1] };
        let (lml, _, chol, alpha) = log_marginal_likelihood(&dist, &yc, kernel, self.noise)?;
        Ok(ExactGp { x: x.to_owned(), kernel, noise: self.noise, chol, alpha, y_offset, log_marginal_likelihood: lml })
    }
}

type Eval<'a> = dyn Fn([f64; 2]) -> Result<(f64, [f64; 2])> + 'a;

fn projected_ascent(
    mut t: [f64; 2],
    lo: [f64; 2],
    hi: [f64; 2],
    free: [bool; 2],
    eval: &Eval<'_>,
) -> Result<([f64; 2], f64)> {
    let project = |mut t: [f64; 2]| {
        for d in 0..2 {
            t[d] = if free[d] { t[d].clamp(lo[d], hi[d]) } else { lo[d] };
        }
        t
    };
    t = project(t);
    let (mut v, mut g) = eval(t)?;
    let mut step = 1.0;
    for _ in 0..200 {
        let mut improved = false;
        while step > 1e-10 {
            let trial = project([
                t[0] + step * g[0] * f64::from(u8::from(free[0])),
                t[1] + step * g[1] * f64::from(u8::from(free[1])),
            ]);
            if trial == t {
                break;
            }
            match eval(trial) {
                Ok((tv, tg)) if tv > v + 1e-12 => {
                    let moved = (trial[0] - t[0]).abs() + (trial[1] - t[1]).abs();
                    t = trial;
                    v = tv;
                    g = tg;
                    step *= 2.0;
                    improved = moved > 1e-9;
                    break;
                }
                _ => step *= 0.5,
            }
        }
        if !improved {
            break;
        }
    }
    Ok((t, v))
}

impl ExactGp {
    /// The fitted kernel.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// Log marginal likelihood at the fitted hyperparameters.
    pub fn log_marginal_likelihood(&self) -> f64 {
        self.log_marginal_likelihood
    }

    /// Predictive mean and variance of the latent function at the rows of `xs`.
    pub fn predict(&self, xs: ArrayView2<'_, f64>) -> Result<(Array1<f64>, Array1<f64>)> {
        if xs.ncols() != self.x.ncols() {
            return Err(Error::InvalidInput(format!("inputs have {} columns, the GP {}", xs.ncols(), self.x.ncols())));
        }
        let n = self.x.nrows();
        let d = distances(self.x.view(), xs);
        let mut kstar = Mat::<f64>::zeros(n, xs.nrows());
        for j in 0..xs.nrows() {
            self.kernel.eval_many(d.col_as_slice(j), kstar.col_as_slice_mut(j));
        }
        let v = self.chol.solve_lower(&kstar);
        let prior = self.kernel.eval(0.0);
        let mean = (0..xs.nrows())
            .map(|j| self.y_offset + (0..n).map(|i| kstar[(i, j)] * self.alpha[i]).sum::<f64>())
            .collect();
        let var =
            (0..xs.nrows()).map(|j| (prior - (0..n).map(|i| v[(i, j)] * v[(i, j)]).sum::<f64>()).max(0.0)).collect();
        Ok((mean, var))
    }

    /// The noise variance the GP was fitted with.
    pub fn noise(&self) -> f64 {
        self.noise
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn one_point_closed_form() {
        let cfg = ExactGpConfig { lengthscale_bounds: (0.7, 0.7), noise: 0.5, ..Default::default() };
        let gp = cfg.fit(array![[0.0]].view(), array![2.0].view()).unwrap();
        let expected = -0.5 * 4.0 / 1.5 - 0.5 * 1.5f64.ln() - 0.5 * LN_2PI;
        assert!((gp.log_marginal_likelihood() - expected).abs() < 1e-12);
        let (m, v) = gp.predict(array![[0.3]].view()).unwrap();
        let k = (-0.5 * (0.3f64 / 0.7).powi(2)).exp();
        assert!((m[0] - k * 2.0 / 1.5).abs() < 1e-12);
        assert!((v[0] - (1.0 - k * k / 1.5)).abs() < 1e-12);
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let x = array![[0.0], [0.4], [1.1], [2.0]];
        let y = [0.3, -0.2, 0.8, 0.1];
        let dist = distances(x.view(), x.view());
        for kind in [KernelKind::Rbf, KernelKind::Matern32] {
            let k = Kernel { kind, log_lengthscale: -0.3, log_variance: 0.2 };
            let (_, g, _, _) = log_marginal_likelihood(&dist, &y, k, 0.1).unwrap();
            let h = 1e-6;
            let f = |dl: f64, dv: f64| {
                let k2 = Kernel { log_lengthscale: k.log_lengthscale + dl, log_variance: k.log_variance + dv, ..k };
                log_marginal_likelihood(&dist, &y, k2, 0.1).unwrap().0
            };
            assert!((g[0] - (f(h, 0.0) - f(-h, 0.0)) / (2.0 * h)).abs() < 1e-6);
            assert!((g[1] - (f(0.0, h) - f(0.0, -h)) / (2.0 * h)).abs() < 1e-6);
        }
    }

    #[test]
    fn bounded_mle_finds_the_grid_maximum_and_respects_bounds() {
        let x = ndarray::Array2::from_shape_fn((12, 1), |(i, _)| i as f64 * 0.5);
        let y: Array1<f64> = x.column(0).mapv(|v| (v * 1.3).sin());
        let cfg = ExactGpConfig { lengthscale_bounds: (0.05, 20.0), noise: 1e-4, ..Default::default() };
        let gp = cfg.fit(x.view(), y.view()).unwrap();
        let dist = distances(x.view(), x.view());
        let ys = y.to_vec();
        let grid_best = (0..400)
            .map(|i| 0.05f64.ln() + (20f64.ln() - 0.05f64.ln()) * i as f64 / 399.0)
            .map(|t| {
                log_marginal_likelihood(
                    &dist,
                    &ys,
                    Kernel { kind: KernelKind::Rbf, log_lengthscale: t, log_variance: 0.0 },
                    1e-4,
                )
                .unwrap()
                .0
            })
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(gp.log_marginal_likelihood() >= grid_best - 1e-6);
        // A tight upper bound is respected.
        let capped = ExactGpConfig { lengthscale_bounds: (1e-3, 0.1), ..cfg }.fit(x.view(), y.view()).unwrap();
        assert!(capped.kernel().lengthscale() <= 0.1 + 1e-12);
    }
}
