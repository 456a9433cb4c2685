//! Stationary kernels with log-space hyperparameters and their gradients.

use serde::{Deserialize, Serialize};

/// Kernel family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum KernelKind {
    /// Matérn ν = 3/2: `σ² (1 + √3 r/l) exp(−√3 r/l)` (the paper's PTR kernel).
    Matern32,
    /// Squared exponential: `σ² exp(−r² / (2 l²))`.
    Rbf,
}

/// A stationary kernel of distance `r`, parameterised by `log l` and `log σ²`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Kernel {
    /// Family.
    pub kind: KernelKind,
    /// `log` of the length scale `l`.
    pub log_lengthscale: f64,
    /// `log` of the amplitude `σ²` (0 for unit amplitude, as in the paper's PTR model).
    pub log_variance: f64,
}

impl Kernel {
    /// A kernel with length scale `l` and unit amplitude.
    pub fn new(kind: KernelKind, lengthscale: f64) -> Self {
        Self { kind, log_lengthscale: lengthscale.ln(), log_variance: 0.0 }
    }

    /// Length scale `l`.
    pub fn lengthscale(&self) -> f64 {
        self.log_lengthscale.exp()
    }

    /// `k(r)`.
    pub fn eval(&self, r: f64) -> f64 {
        self.eval_with_grad(r).0
    }

    /// `(k(r), ∂k/∂log l)`; `∂k/∂log σ² = k`.
    pub fn eval_with_grad(&self, r: f64) -> (f64, f64) {
        let var = self.log_variance.exp();
        let l = self.lengthscale();
        match self.kind {
            KernelKind::Matern32 => {
                let a = 3f64.sqrt() * r / l;
                let e = (-a).exp();
                (var * (1.0 + a) * e, var * a * a * e)
            }
            KernelKind::Rbf => {
                let q = (r / l).powi(2);
                let k = var * (-0.5 * q).exp();
                (k, k * q)
            }
        }
    }

    /// The symmetric matrices `k(dist)` and `∂k/∂log l (dist)` into `k` and `dk` (all `n × n`):
    /// the lower triangle one column at a time (contiguous in faer's column-major storage, one
    /// vectorised pass each), then mirrored.
    ///
    /// On x86-64 CPUs with AVX2 the columns are filled by the same code compiled for AVX2 (four
    /// lanes instead of SSE2's two; no fused multiply-adds, so the same bits).
    pub fn fill_symmetric_with_grad(&self, dist: &faer::Mat<f64>, k: &mut faer::Mat<f64>, dk: &mut faer::Mat<f64>) {
        self.fill_lower_with_symmetric_grad(dist, k, dk);
        let n = dist.nrows();
        for j in 0..n {
            for i in j + 1..n {
                k[(j, i)] = k[(i, j)];
            }
        }
    }

    /// As [`Kernel::fill_symmetric_with_grad`], but only the lower triangle of `k` (with the
    /// diagonal) is written — all a Cholesky factorisation reads; `dk` is still symmetric.
    pub fn fill_lower_with_symmetric_grad(
        &self,
        dist: &faer::Mat<f64>,
        k: &mut faer::Mat<f64>,
        dk: &mut faer::Mat<f64>,
    ) {
        let n = dist.nrows();
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            #[target_feature(enable = "avx2")]
            fn columns_avx2(kern: &Kernel, dist: &faer::Mat<f64>, k: &mut faer::Mat<f64>, dk: &mut faer::Mat<f64>) {
                kern.fill_lower(dist, k, dk);
            }
            // SAFETY: AVX2 was detected just above; the body is safe code.
            #[allow(unsafe_code)]
            unsafe {
                columns_avx2(self, dist, k, dk)
            };
        } else {
            self.fill_lower(dist, k, dk);
        }
        #[cfg(not(target_arch = "x86_64"))]
        self.fill_lower(dist, k, dk);
        for j in 0..n {
            for i in j + 1..n {
                dk[(j, i)] = dk[(i, j)];
            }
        }
    }

    /// The lower triangles of `k(dist)` and `∂k/∂log l`, one column at a time.
    #[inline(always)]
    fn fill_lower(&self, dist: &faer::Mat<f64>, k: &mut faer::Mat<f64>, dk: &mut faer::Mat<f64>) {
        for j in 0..dist.nrows() {
            self.eval_with_grad_many_inline(
                &dist.col_as_slice(j)[j..],
                &mut k.col_as_slice_mut(j)[j..],
                &mut dk.col_as_slice_mut(j)[j..],
            );
        }
    }

    /// [`Kernel::eval`] for many distances at once, into `k` (vectorised as
    /// [`Kernel::eval_with_grad_many`] is).
    ///
    /// # Panics
    /// If the slices differ in length.
    pub fn eval_many(&self, r: &[f64], k: &mut [f64]) {
        let n = r.len();
        assert!(k.len() == n, "eval_many: slices of different lengths");
        let k = &mut k[..n];
        let var = self.log_variance.exp();
        let inv_l = self.lengthscale().recip();
        match self.kind {
            KernelKind::Matern32 => {
                let c = 3f64.sqrt() * inv_l;
                for i in 0..n {
                    let a = c * r[i];
                    k[i] = var * (1.0 + a) * crate::fastmath::exp_nonpositive(-a);
                }
            }
            KernelKind::Rbf => {
                for i in 0..n {
                    let s = r[i] * inv_l;
                    k[i] = var * crate::fastmath::exp_nonpositive(-0.5 * s * s);
                }
            }
        }
    }

    /// [`Kernel::eval_with_grad`] for many distances at once, into `k` and `dk`: one loop the
    /// compiler vectorises (the branch-free `exp` of `fastmath`, the amplitude and length scale
    /// exponentiated once instead of per entry). Agrees with the scalar version to ~1e-15.
    ///
    /// # Panics
    /// If the slices differ in length.
    pub fn eval_with_grad_many(&self, r: &[f64], k: &mut [f64], dk: &mut [f64]) {
        self.eval_with_grad_many_inline(r, k, dk);
    }

    #[inline(always)]
    fn eval_with_grad_many_inline(&self, r: &[f64], k: &mut [f64], dk: &mut [f64]) {
        let n = r.len();
        assert!(k.len() == n && dk.len() == n, "eval_with_grad_many: slices of different lengths");
        let (k, dk) = (&mut k[..n], &mut dk[..n]);
        let var = self.log_variance.exp();
        let inv_l = self.lengthscale().recip();
        match self.kind {
            KernelKind::Matern32 => {
                let c = 3f64.sqrt() * inv_l;
                for i in 0..n {
                    let a = c * r[i];
                    let e = crate::fastmath::exp_nonpositive(-a);
                    k[i] = var * (1.0 + a) * e;
                    dk[i] = var * a * a * e;
                }
            }
            KernelKind::Rbf => {
                for i in 0..n {
                    let s = r[i] * inv_l;
                    let q = s * s;
                    let v = var * crate::fastmath::exp_nonpositive(-0.5 * q);
                    k[i] = v;
                    dk[i] = v * q;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lengthscale_gradient_matches_finite_differences() {
        for kind in [KernelKind::Matern32, KernelKind::Rbf] {
            for r in [0.0, 0.3, 1.0, 2.5] {
                let k = Kernel { kind, log_lengthscale: 0.2, log_variance: 0.3 };
                let h = 1e-6;
                let up = Kernel { log_lengthscale: 0.2 + h, ..k }.eval(r);
                let down = Kernel { log_lengthscale: 0.2 - h, ..k }.eval(r);
                let (_, g) = k.eval_with_grad(r);
                assert!((g - (up - down) / (2.0 * h)).abs() < 1e-8, "{kind:?} r={r}");
            }
        }
    }

    #[test]
    fn batch_agrees_with_the_scalar_version() {
        let r: Vec<f64> = (0..4000).map(|i| (i as f64 * 0.013).powi(2)).collect();
        for kind in [KernelKind::Matern32, KernelKind::Rbf] {
            for (ll, lv) in [(0.2, 0.3), (-4.0, 0.0), (3.0, -1.0)] {
                let kern = Kernel { kind, log_lengthscale: ll, log_variance: lv };
                let (mut k, mut dk) = (vec![0.0; r.len()], vec![0.0; r.len()]);
                kern.eval_with_grad_many(&r, &mut k, &mut dk);
                let mut k_only = vec![0.0; r.len()];
                kern.eval_many(&r, &mut k_only);
                assert_eq!(k_only, k);
                for i in 0..r.len() {
                    let (want, dwant) = kern.eval_with_grad(r[i]);
                    // The exponent is rounded differently (√3/l·r against √3·r/l): an error of
                    // one ulp in an exponent x is x ulps in e^−x.
                    let x = match kind {
                        KernelKind::Matern32 => 3f64.sqrt() * r[i] / kern.lengthscale(),
                        KernelKind::Rbf => 0.5 * (r[i] / kern.lengthscale()).powi(2),
                    };
                    let tol = |v: f64| 1e-15 * (4.0 + x) * v.abs() + 1e-300;
                    assert!((k[i] - want).abs() <= tol(want), "{kind:?} r={}: {} vs {want}", r[i], k[i]);
                    assert!((dk[i] - dwant).abs() <= tol(dwant), "{kind:?} r={}: {} vs {dwant}", r[i], dk[i]);
                }
            }
        }
    }

    #[test]
    fn closed_form_values() {
        let m = Kernel::new(KernelKind::Matern32, 2.0);
        let a = 3f64.sqrt() * 0.5;
        assert!((m.eval(1.0) - (1.0 + a) * (-a).exp()).abs() < 1e-15);
        assert_eq!(m.eval(0.0), 1.0);
        let r = Kernel::new(KernelKind::Rbf, 1.0);
        assert!((r.eval(1.0) - (-0.5f64).exp()).abs() < 1e-15);
    }
}
