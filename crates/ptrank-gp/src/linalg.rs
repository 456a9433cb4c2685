//! A thin wrapper over faer: Cholesky with jitter-and-retry, conversions from ndarray.

use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Mat, Side};
use ndarray::{Array2, ArrayView2};

use crate::{Error, Result};

/// A Cholesky factorisation `A + jitter·I = L Lᵀ`.
#[derive(Debug, Clone)]
pub struct Cholesky {
    llt: faer::linalg::solvers::Llt<f64>,
    /// Jitter that was added to the diagonal (0 when none was needed).
    pub jitter: f64,
}

impl Cholesky {
    /// Factorises `a`; on a non-positive pivot retries with jitter `1e-10·mean(diag)`, growing
    /// ×10 up to `1e-4·mean(diag)`, then fails with [`Error::NotPositiveDefinite`].
    pub fn new(a: &Mat<f64>, matrix: &'static str) -> Result<Self> {
        let n = a.nrows();
        if let Ok(llt) = a.llt(Side::Lower) {
            return Ok(Self { llt, jitter: 0.0 });
        }
        let scale = (0..n).map(|i| a[(i, i)].abs()).sum::<f64>() / n.max(1) as f64;
        let scale = if scale > 0.0 && scale.is_finite() { scale } else { 1.0 };
        let mut jitter = 1e-10 * scale;
        let mut pivot = 0;
        let mut work = a.clone();
        while jitter <= 1e-4 * scale * 1.000001 {
            for i in 0..n {
                work[(i, i)] = a[(i, i)] + jitter;
            }
            match work.llt(Side::Lower) {
                Ok(llt) => return Ok(Self { llt, jitter }),
                Err(faer::linalg::cholesky::llt::factor::LltError::NonPositivePivot { index }) => pivot = index,
            }
            jitter *= 10.0;
        }
        Err(Error::NotPositiveDefinite { matrix, pivot, jitter: jitter / 10.0 })
    }

    /// The lower factor `L`.
    pub fn l(&self) -> faer::MatRef<'_, f64> {
        self.llt.L()
    }

    /// `log |A + jitter·I|`.
    pub fn log_det(&self) -> f64 {
        let l = self.llt.L();
        2.0 * (0..l.nrows()).map(|i| l[(i, i)].ln()).sum::<f64>()
    }

    /// `A⁻¹ b` for a vector `b`.
    pub fn solve_vec(&self, b: &[f64]) -> Vec<f64> {
        let mut m = Mat::from_fn(b.len(), 1, |i, _| b[i]);
        self.llt.solve_in_place(m.as_mut());
        (0..b.len()).map(|i| m[(i, 0)]).collect()
    }

    /// `A⁻¹ B` for a matrix `B`.
    pub fn solve_mat(&self, b: &Mat<f64>) -> Mat<f64> {
        let mut m = b.clone();
        self.llt.solve_in_place(m.as_mut());
        m
    }

    /// `L⁻¹ B` (forward substitution).
    pub fn solve_lower(&self, b: &Mat<f64>) -> Mat<f64> {
        let mut m = b.clone();
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(self.llt.L(), m.as_mut(), faer::Par::Seq);
        m
    }

    /// `A⁻¹`, symmetric.
    pub fn inverse(&self) -> Mat<f64> {
        self.llt.inverse()
    }
}

/// A Cholesky factorisation that reuses its buffers: for the `N × N` factorisation and inverse of
/// every ADVI iteration, where allocating, zeroing and faulting in fresh matrices each step
/// (faer's owned [`Cholesky`] path) cost about a third of a dense GP-PTR fit at N = 100. Same
/// jitter-and-retry rule and the same faer kernels as [`Cholesky`], so the same numbers.
pub struct CholeskyWork {
    /// The lower factor (its upper triangle is scratch).
    l: Mat<f64>,
    /// The inverse, once [`CholeskyWork::inverse`] has run.
    inv: Mat<f64>,
    scratch: faer::dyn_stack::MemBuffer,
    /// Jitter that was added to the diagonal by the last factorisation.
    pub jitter: f64,
}

impl CholeskyWork {
    /// Buffers for `n × n` matrices.
    pub fn new(n: usize) -> Self {
        use faer::linalg::cholesky::llt::{factor, inverse};
        let req = factor::cholesky_in_place_scratch::<f64>(n, faer::Par::Seq, Default::default())
            .or(inverse::inverse_scratch::<f64>(n, faer::Par::Seq));
        Self { l: Mat::zeros(n, n), inv: Mat::zeros(n, n), scratch: faer::dyn_stack::MemBuffer::new(req), jitter: 0.0 }
    }

    /// Factorises `a` (its lower triangle), as [`Cholesky::new`] does.
    pub fn factor(&mut self, a: &Mat<f64>, matrix: &'static str) -> Result<()> {
        let n = a.nrows();
        assert!(
            a.ncols() == n && self.l.nrows() == n,
            "CholeskyWork::factor: a {}×{} matrix for {} buffers",
            n,
            a.ncols(),
            self.l.nrows()
        );
        self.jitter = 0.0;
        if self.try_factor(a, 0.0).is_ok() {
            return Ok(());
        }
        let scale = (0..n).map(|i| a[(i, i)].abs()).sum::<f64>() / n.max(1) as f64;
        let scale = if scale > 0.0 && scale.is_finite() { scale } else { 1.0 };
        let mut jitter = 1e-10 * scale;
        let mut pivot = 0;
        while jitter <= 1e-4 * scale * 1.000001 {
            match self.try_factor(a, jitter) {
                Ok(()) => {
                    self.jitter = jitter;
                    return Ok(());
                }
                Err(index) => pivot = index,
            }
            jitter *= 10.0;
        }
        Err(Error::NotPositiveDefinite { matrix, pivot, jitter: jitter / 10.0 })
    }

    fn try_factor(&mut self, a: &Mat<f64>, jitter: f64) -> std::result::Result<(), usize> {
        use faer::linalg::cholesky::llt::factor::{LltError, cholesky_in_place};
        self.l.copy_from_triangular_lower(a);
        for i in 0..a.nrows() {
            self.l[(i, i)] += jitter;
        }
        let stack = faer::dyn_stack::MemStack::new(&mut self.scratch);
        match cholesky_in_place(self.l.as_mut(), Default::default(), faer::Par::Seq, stack, Default::default()) {
            Ok(_) => {
                // The factorisation leaves scratch above the diagonal; clear it, as faer's
                // owned `Llt` does, so that `l` is exactly L.
                let n = self.l.nrows();
                for j in 1..n {
                    self.l.col_as_slice_mut(j)[..j].fill(0.0);
                }
                Ok(())
            }
            Err(LltError::NonPositivePivot { index }) => Err(index),
        }
    }

    /// `log |A + jitter·I|` of the last factorisation.
    pub fn log_det(&self) -> f64 {
        2.0 * (0..self.l.nrows()).map(|i| self.l[(i, i)].ln()).sum::<f64>()
    }

    /// `A⁻¹ b`.
    pub fn solve_vec(&self, b: &[f64]) -> Vec<f64> {
        let mut m = Mat::from_fn(b.len(), 1, |i, _| b[i]);
        let l = self.l.as_ref();
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(l, m.as_mut(), faer::Par::Seq);
        faer::linalg::triangular_solve::solve_upper_triangular_in_place(l.transpose(), m.as_mut(), faer::Par::Seq);
        (0..b.len()).map(|i| m[(i, 0)]).collect()
    }

    /// `A⁻¹` (both triangles) of the last factorisation, into the reused buffer.
    pub fn inverse(&mut self) -> &Mat<f64> {
        let n = self.l.nrows();
        let stack = faer::dyn_stack::MemStack::new(&mut self.scratch);
        // Only the lower triangle of `l` is the factor.
        let l = self.l.as_ref();
        faer::linalg::cholesky::llt::inverse::inverse(self.inv.as_mut(), l, faer::Par::Seq, stack);
        for j in 0..n {
            for i in j + 1..n {
                self.inv[(j, i)] = self.inv[(i, j)];
            }
        }
        &self.inv
    }
}

impl std::fmt::Debug for CholeskyWork {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CholeskyWork").field("n", &self.l.nrows()).field("jitter", &self.jitter).finish()
    }
}

/// Copies an ndarray matrix into faer.
pub fn to_faer(a: ArrayView2<'_, f64>) -> Mat<f64> {
    Mat::from_fn(a.nrows(), a.ncols(), |i, j| a[[i, j]])
}

/// Copies a faer matrix into ndarray.
pub fn to_ndarray(a: faer::MatRef<'_, f64>) -> Array2<f64> {
    Array2::from_shape_fn((a.nrows(), a.ncols()), |(i, j)| a[(i, j)])
}

/// Euclidean distances between the rows of `a` and the rows of `b`.
pub fn distances(a: ArrayView2<'_, f64>, b: ArrayView2<'_, f64>) -> Mat<f64> {
    let na: Vec<f64> = a.rows().into_iter().map(|r| r.dot(&r)).collect();
    let nb: Vec<f64> = b.rows().into_iter().map(|r| r.dot(&r)).collect();
    let ab = a.dot(&b.t());
    Mat::from_fn(a.nrows(), b.nrows(), |i, j| (na[i] + nb[j] - 2.0 * ab[[i, j]]).max(0.0).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jitter_rescues_semidefinite_and_reports_indefinite() {
        // Rank-one PSD matrix: singular without jitter.
        let a = Mat::from_fn(3, 3, |_, _| 1.0);
        let c = Cholesky::new(&a, "test matrix").unwrap();
        assert!(c.jitter > 0.0);
        let bad = Mat::from_fn(2, 2, |i, j| if i == j { -1.0 } else { 0.0 });
        match Cholesky::new(&bad, "test matrix") {
            Err(Error::NotPositiveDefinite { pivot, .. }) => assert_eq!(pivot, 0),
            other => panic!("expected NotPositiveDefinite, got {other:?}"),
        }
    }

    #[test]
    fn solve_inverse_and_logdet_agree_with_closed_form() {
        let a = Mat::from_fn(2, 2, |i, j| if i == j { 2.0 } else { 1.0 });
        let c = Cholesky::new(&a, "test").unwrap();
        assert!((c.log_det() - 3f64.ln()).abs() < 1e-12);
        let x = c.solve_vec(&[1.0, 0.0]);
        assert!((x[0] - 2.0 / 3.0).abs() < 1e-12 && (x[1] + 1.0 / 3.0).abs() < 1e-12);
        let inv = c.inverse();
        assert!((inv[(0, 1)] + 1.0 / 3.0).abs() < 1e-12 && (inv[(1, 0)] + 1.0 / 3.0).abs() < 1e-12);
    }
}
