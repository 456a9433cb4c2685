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
    /// Lower Cholesky factor of `K + (noise + jitter)·I`.
    l: Mat<f64>,
    /// Jitter the factorisation needed (0 when none).
    jitter: f64,
    alpha: Vec<f64>,
    /// The targets minus `y_offset`.
    y: Vec<f64>,
    y_offset: f64,
    log_marginal_likelihood: f64,
    log_det: f64,
    /// `C⁻¹` and `∂K/∂log l`, kept by [`ExactGpConfig::fit_extendable`] so that
    /// [`ExactGp::append`] can extend the fit in `O(n²)`.
    extension: Option<Box<Extension>>,
}

#[derive(Debug, Clone)]
struct Extension {
    cinv: Mat<f64>,
    dk: Mat<f64>,
}

/// Everything one evaluation of the log marginal likelihood computes.
struct Lml {
    value: f64,
    grad: [f64; 2],
    chol: Cholesky,
    alpha: Vec<f64>,
    cinv: Mat<f64>,
    dl: Mat<f64>,
}

/// Log marginal likelihood of `y` and its gradient in `(log l, log σ²)`.
pub fn log_marginal_likelihood(
    dist: &Mat<f64>,
    y: &[f64],
    kernel: Kernel,
    noise: f64,
) -> Result<(f64, [f64; 2], Cholesky, Vec<f64>)> {
    lml(dist, y, kernel, noise).map(|p| (p.value, p.grad, p.chol, p.alpha))
}

fn lml(dist: &Mat<f64>, y: &[f64], kernel: Kernel, noise: f64) -> Result<Lml> {
    let n = y.len();
    let mut c = Mat::<f64>::zeros(n, n);
    let mut dl = Mat::<f64>::zeros(n, n);
    kernel.fill_symmetric_with_grad(dist, &mut c, &mut dl);
    for j in 0..n {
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
    Ok(Lml { value, grad: [gl, gv], chol, alpha, cinv, dl })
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
        self.fit_with(x, y, false)
    }

    /// As [`ExactGpConfig::fit`], keeping `C⁻¹` and `∂K/∂log l` (two more `n × n` matrices) so
    /// that [`ExactGp::append`] can add observations one at a time in `O(n²)`.
    pub fn fit_extendable(&self, x: ArrayView2<'_, f64>, y: ArrayView1<'_, f64>) -> Result<ExactGp> {
        self.fit_with(x, y, true)
    }

    fn fit_with(&self, x: ArrayView2<'_, f64>, y: ArrayView1<'_, f64>, extendable: bool) -> Result<ExactGp> {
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
        let parts = lml(&dist, &yc, kernel, self.noise)?;
        Ok(ExactGp {
            x: x.to_owned(),
            kernel,
            noise: self.noise,
            l: parts.chol.l().to_owned(),
            jitter: parts.chol.jitter,
            alpha: parts.alpha,
            y: yc,
            y_offset,
            log_marginal_likelihood: parts.value,
            log_det: parts.chol.log_det(),
            extension: extendable.then(|| Box::new(Extension { cinv: parts.cinv, dk: parts.dl })),
        })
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
        let (kstar, v) = self.cross(xs)?;
        let prior = self.kernel.eval(0.0);
        let mean = (0..xs.nrows())
            .map(|j| self.y_offset + kstar.col_as_slice(j).iter().zip(&self.alpha).map(|(k, a)| k * a).sum::<f64>())
            .collect();
        let var =
            (0..xs.nrows()).map(|j| (prior - v.col_as_slice(j).iter().map(|v| v * v).sum::<f64>()).max(0.0)).collect();
        Ok((mean, var))
    }

    /// `K(X, xs)` (`n × m`) and `L⁻¹ K(X, xs)`.
    fn cross(&self, xs: ArrayView2<'_, f64>) -> Result<(Mat<f64>, Mat<f64>)> {
        if xs.ncols() != self.x.ncols() {
            return Err(Error::InvalidInput(format!("inputs have {} columns, the GP {}", xs.ncols(), self.x.ncols())));
        }
        let d = distances(self.x.view(), xs);
        let mut kstar = Mat::<f64>::zeros(self.x.nrows(), xs.nrows());
        for j in 0..xs.nrows() {
            self.kernel.eval_many(d.col_as_slice(j), kstar.col_as_slice_mut(j));
        }
        let mut v = kstar.clone();
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(self.l.as_ref(), v.as_mut(), faer::Par::Seq);
        Ok((kstar, v))
    }

    /// `L⁻¹ K(X, xs)` (`n × m`) and `L⁻¹ (y − offset)`: predictions at `xs` are
    /// `offset + vᵀβ` and `k(0) − ‖v_j‖²`, and both grow by one row when the fit is extended
    /// with [`ExactGp::append`] (rows of `L` above the new one do not change).
    pub fn whitened(&self, xs: ArrayView2<'_, f64>) -> Result<(Mat<f64>, Vec<f64>)> {
        let (_, v) = self.cross(xs)?;
        let mut beta = Mat::from_fn(self.y.len(), 1, |i, _| self.y[i]);
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(self.l.as_ref(), beta.as_mut(), faer::Par::Seq);
        Ok((v, (0..self.y.len()).map(|i| beta[(i, 0)]).collect()))
    }

    /// The lower Cholesky factor `L` of `K + noise·I`.
    pub fn lower_factor(&self) -> faer::MatRef<'_, f64> {
        self.l.as_ref()
    }

    /// The training inputs.
    pub fn inputs(&self) -> ArrayView2<'_, f64> {
        self.x.view()
    }

    /// The training targets minus the offset subtracted before fitting.
    pub fn centred_targets(&self) -> &[f64] {
        &self.y
    }

    /// The offset subtracted from the targets (their mean with `normalize_mean`, else 0).
    pub fn y_offset(&self) -> f64 {
        self.y_offset
    }

    /// The fit extended by one observation in `O(n²)` — a new row of `L`, a rank-one update of
    /// `C⁻¹`, new `α` and likelihood — with the hyperparameters kept, if they still satisfy the
    /// bounded fit's optimality conditions on the extended data: fixed, or on a bound of `config`
    /// with the log-likelihood gradient pointing out of the box (a KKT point, so a local
    /// maximum of the bounded likelihood, which is what one L-BFGS-B start finds too). `None`
    /// when they do not, or when the extension is not possible (a fit made without
    /// [`ExactGpConfig::fit_extendable`], a free amplitude, `normalize_mean`, a new pivot that is
    /// not positive, a different kernel or noise in `config`): then refit.
    pub fn append(&self, config: &ExactGpConfig, x_new: &[f64], y_new: f64) -> Result<Option<ExactGp>> {
        let Some(ext) = &self.extension else { return Ok(None) };
        if x_new.len() != self.x.ncols() {
            return Err(Error::InvalidInput(format!(
                "an input of {} values for a GP on {}",
                x_new.len(),
                self.x.ncols()
            )));
        }
        if !x_new.iter().all(|v| v.is_finite()) || !y_new.is_finite() {
            return Err(Error::InvalidInput("GP training data contains a non-finite value".into()));
        }
        let fixed_variance = config.variance_bounds.0 == config.variance_bounds.1;
        if config.normalize_mean || !fixed_variance || config.kernel != self.kernel.kind || config.noise != self.noise {
            return Ok(None);
        }
        let n = self.x.nrows();
        let (mut b, mut db) = (vec![0.0; n], vec![0.0; n]);
        let r: Vec<f64> =
            (0..n).map(|i| self.x.row(i).iter().zip(x_new).map(|(a, c)| (a - c).powi(2)).sum::<f64>().sqrt()).collect();
        self.kernel.eval_with_grad_many(&r, &mut b, &mut db);
        let c = self.kernel.eval(0.0) + self.noise + self.jitter;
        // New row of L: l = L⁻¹ b, pivot d² = c − ‖l‖².
        let mut row = Mat::from_fn(n, 1, |i, _| b[i]);
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(self.l.as_ref(), row.as_mut(), faer::Par::Seq);
        let d2 = c - (0..n).map(|i| row[(i, 0)] * row[(i, 0)]).sum::<f64>();
        // A pivot that is not clearly positive (or NaN): refit with the jitter rule instead.
        if d2.is_nan() || d2 <= 1e-12 * c {
            return Ok(None);
        }
        let mut l = Mat::<f64>::zeros(n + 1, n + 1);
        for j in 0..n {
            l.col_as_slice_mut(j)[..n].copy_from_slice(self.l.col_as_slice(j));
            l[(n, j)] = row[(j, 0)];
        }
        l[(n, n)] = d2.sqrt();
        // C⁻¹ of the bordered matrix: u = C⁻¹ b, s = c − bᵀu = d².
        let u: Vec<f64> = (0..n).map(|i| ext.cinv.col_as_slice(i).iter().zip(&b).map(|(a, c)| a * c).sum()).collect();
        let mut cinv = Mat::<f64>::zeros(n + 1, n + 1);
        let mut dk = Mat::<f64>::zeros(n + 1, n + 1);
        for j in 0..n {
            let (src, dst) = (ext.cinv.col_as_slice(j), &mut cinv.col_as_slice_mut(j)[..n]);
            for i in 0..n {
                dst[i] = src[i] + u[i] * u[j] / d2;
            }
            cinv[(n, j)] = -u[j] / d2;
            cinv[(j, n)] = -u[j] / d2;
            dk.col_as_slice_mut(j)[..n].copy_from_slice(ext.dk.col_as_slice(j));
            dk[(n, j)] = db[j];
            dk[(j, n)] = db[j];
        }
        cinv[(n, n)] = 1.0 / d2;
        dk[(n, n)] = self.kernel.eval_with_grad(0.0).1;
        let mut y = self.y.clone();
        y.push(y_new - self.y_offset);
        let alpha: Vec<f64> = (0..=n).map(|i| cinv.col_as_slice(i).iter().zip(&y).map(|(a, c)| a * c).sum()).collect();
        let log_det = self.log_det + d2.ln();
        let m = (n + 1) as f64;
        let value = -0.5 * y.iter().zip(&alpha).map(|(a, b)| a * b).sum::<f64>() - 0.5 * log_det - 0.5 * m * LN_2PI;
        let (lo, hi) = (config.lengthscale_bounds.0.ln(), config.lengthscale_bounds.1.ln());
        let t = self.kernel.log_lengthscale;
        if hi > lo {
            // ∂/∂log l = ½ Σ (α αᵀ − C⁻¹) ∘ ∂K/∂log l.
            let mut g = 0.0;
            for j in 0..=n {
                let (cj, dj) = (cinv.col_as_slice(j), dk.col_as_slice(j));
                g += (0..=n).map(|i| (alpha[i] * alpha[j] - cj[i]) * dj[i]).sum::<f64>();
            }
            let kkt = (t >= hi && g >= 0.0) || (t <= lo && g <= 0.0);
            if !kkt {
                return Ok(None);
            }
        }
        let mut x = self.x.clone();
        x.push_row(ndarray::ArrayView1::from(x_new)).map_err(|e| Error::InvalidInput(e.to_string()))?;
        Ok(Some(ExactGp {
            x,
            kernel: self.kernel,
            noise: self.noise,
            l,
            jitter: self.jitter,
            alpha,
            y,
            y_offset: self.y_offset,
            log_marginal_likelihood: value,
            log_det,
            extension: Some(Box::new(Extension { cinv, dk })),
        }))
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

    /// Appending one observation at a time equals refitting on everything, where the
    /// hyperparameters stay put: a fixed length scale, and one pinned at its upper bound.
    #[test]
    fn append_equals_a_full_fit() {
        let pts =
            |n: usize| ndarray::Array2::from_shape_fn((n, 3), |(i, d)| 0.05 * ((i * 7 + d * 3) as f64 * 0.618).fract());
        let bump = |x: ArrayView2<'_, f64>| {
            x.rows()
                .into_iter()
                .map(|r| (-(r[0] - 0.03).powi(2) / 1.28e-4 - (r[1] - 0.02).powi(2) / 1.28e-4).exp())
                .collect::<Array1<f64>>()
        };
        let pinned = ExactGpConfig { lengthscale_bounds: (1e-5, 0.01), noise: 0.5, starts: 3, ..Default::default() };
        let fixed = ExactGpConfig { lengthscale_bounds: (0.02, 0.02), ..pinned.clone() };
        let x = pts(40);
        let y = bump(x.view());
        let test = pts(57).slice(ndarray::s![40.., ..]).to_owned();
        for cfg in [pinned, fixed] {
            let mut gp = cfg.fit_extendable(x.slice(ndarray::s![..20, ..]), y.slice(ndarray::s![..20])).unwrap();
            for i in 20..40 {
                gp = gp.append(&cfg, x.row(i).as_slice().unwrap(), y[i]).unwrap().expect("the length scale stays put");
            }
            let full = cfg.fit(x.view(), y.view()).unwrap();
            assert_eq!(gp.kernel(), full.kernel());
            assert!((gp.log_marginal_likelihood() - full.log_marginal_likelihood()).abs() < 1e-9);
            let ((m1, v1), (m2, v2)) = (gp.predict(test.view()).unwrap(), full.predict(test.view()).unwrap());
            for j in 0..test.nrows() {
                assert!(
                    (m1[j] - m2[j]).abs() < 1e-10 && (v1[j] - v2[j]).abs() < 1e-10,
                    "{j}: {} {} vs {} {}",
                    m1[j],
                    v1[j],
                    m2[j],
                    v2[j]
                );
            }
        }
    }

    #[test]
    fn append_declines_when_the_optimum_moves() {
        // An interior maximum-likelihood length scale: no bound holds it, so every new
        // observation asks for a refit.
        let x = ndarray::Array2::from_shape_fn((12, 1), |(i, _)| i as f64 * 0.5);
        let y: Array1<f64> = x.column(0).mapv(|v| (v * 1.3).sin());
        let cfg = ExactGpConfig { lengthscale_bounds: (0.05, 20.0), noise: 1e-2, ..Default::default() };
        let gp = cfg.fit_extendable(x.view(), y.view()).unwrap();
        assert!(gp.append(&cfg, &[6.2], (6.2f64 * 1.3).sin()).unwrap().is_none());
        // Without the kept matrices, or with another noise, it declines too.
        let plain = cfg.fit(x.view(), y.view()).unwrap();
        let fixed = ExactGpConfig { lengthscale_bounds: (1.0, 1.0), ..cfg.clone() };
        assert!(plain.append(&fixed, &[6.2], 0.1).unwrap().is_none());
        let gp = fixed.fit_extendable(x.view(), y.view()).unwrap();
        assert!(gp.append(&ExactGpConfig { noise: 0.5, ..fixed.clone() }, &[6.2], 0.1).unwrap().is_none());
        assert!(gp.append(&fixed, &[6.2], 0.1).unwrap().is_some());
        assert!(gp.append(&fixed, &[f64::NAN], 0.1).is_err());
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
