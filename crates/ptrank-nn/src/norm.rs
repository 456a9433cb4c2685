//! `RunningNorm`: inputs standardised by a pooled running mean and variance.
//!
//! The statistics pool every row seen in training (Chan et al.'s parallel update of count, mean
//! and sum of squares), not an exponential average: after rows x₁…x_n the mean is their mean and
//! the variance their population variance. They change only in training (an autodiff device and
//! the layer's training flag on), are never trained by the optimiser, and are saved with the net.

use burn::module::{Flag, Module, Param, RunningState};
use burn::tensor::{Device, Tensor};

/// Variance floor added before the square root.
pub const RUNNING_NORM_EPS: f64 = 1e-5;

/// Standardises each input feature by the statistics of the training data seen so far.
#[derive(Module, Debug)]
pub struct RunningNorm {
    /// Running mean per feature.
    pub mean: RunningState<Tensor<1>>,
    /// Running population variance per feature.
    pub var: RunningState<Tensor<1>>,
    /// Rows pooled so far (one element).
    pub count: RunningState<Tensor<1>>,
    /// On while training; `Module::valid` turns it off.
    pub training: Param<Flag>,
}

impl RunningNorm {
    /// A norm over `features` inputs: mean 0, variance 1, nothing seen yet.
    pub fn new(features: usize, device: &Device) -> Self {
        Self {
            mean: RunningState::new(Tensor::zeros([features], device)),
            var: RunningState::new(Tensor::ones([features], device)),
            count: RunningState::new(Tensor::zeros([1], device)),
            training: Param::from_bool(true),
        }
    }

    /// Standardises the rows of `x` (`[batch, features]`), first pooling them into the statistics
    /// when training.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let device = x.device();
        let (mean, var) = if device.is_autodiff() && self.training.is_enabled() {
            self.update(x.clone().detach())
        } else {
            (self.mean.value().to_device(&device), self.var.value().to_device(&device))
        };
        let scale = var.add_scalar(RUNNING_NORM_EPS).sqrt().unsqueeze_dim(0);
        (x - mean.unsqueeze_dim(0)) / scale
    }

    fn update(&self, x: Tensor<2>) -> (Tensor<1>, Tensor<1>) {
        let device = x.device();
        let [rows, _] = x.dims();
        let n_b = rows as f64;
        let batch_mean = x.clone().mean_dim(0).squeeze_dim::<1>(0);
        let centred = x - batch_mean.clone().unsqueeze_dim(0);
        let batch_var = centred.square().mean_dim(0).squeeze_dim::<1>(0);
        let mean = self.mean.value_sync().to_device(&device).detach();
        let var = self.var.value_sync().to_device(&device).detach();
        let count = self.count.value_sync().to_device(&device).detach();
        let n_a: f64 = count.clone().into_scalar::<f32>() as f64;
        let total = n_a + n_b;
        let delta = batch_mean - mean.clone();
        let new_mean = mean + delta.clone().mul_scalar(n_b / total);
        let m2 = var.mul_scalar(n_a) + batch_var.mul_scalar(n_b) + delta.square().mul_scalar(n_a * n_b / total);
        let new_var = m2.div_scalar(total);
        self.mean.update(new_mean.clone().detach());
        self.var.update(new_var.clone().detach());
        self.count.update(count.add_scalar(n_b).detach());
        (new_mean.detach(), new_var.detach())
    }
}
