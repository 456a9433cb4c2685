//! Losses: the pairwise ranking BCE of PTR and the VAE's evidence lower bound.

use burn::tensor::{Tensor, activation};

/// Element-wise binary cross-entropy of logits `l` against labels `y` in [0, 1],
/// `softplus(l) − y·l` (stable for any logit): the one BCE of the nets — comparisons, pixels of
/// the VAE's Bernoulli decoder, and the adversarial discriminators.
pub fn bce_with_logits<const D: usize>(l: Tensor<D>, y: Tensor<D>) -> Tensor<D> {
    activation::softplus(l.clone(), 1.0) - l * y
}

/// Mean binary cross-entropy of comparisons under p(g = 1) = sigmoid(r₂ − r₁).
pub fn pairwise_bce(r1: Tensor<1>, r2: Tensor<1>, g: Tensor<1>) -> Tensor<1> {
    bce_with_logits(r2 - r1, g).mean()
}

/// Per-image VAE loss terms: the pixel BCE-with-logits summed over each image (−log p(Z|x) for a
/// Bernoulli decoder), and KL(q(x|Z) ‖ N(0, I)). Both `[batch]`.
pub fn vae_terms(logits: Tensor<4>, target: Tensor<4>, mean: Tensor<2>, log_var: Tensor<2>) -> (Tensor<1>, Tensor<1>) {
    let recon = bce_with_logits(logits, target).flatten::<2>(1, 3).sum_dim(1).squeeze_dim::<1>(1);
    let kl = (log_var.clone().exp() + mean.square() - log_var - 1.0).sum_dim(1).squeeze_dim::<1>(1) * 0.5;
    (recon, kl)
}

/// The reparameterised latent sample mean + exp(log_var / 2) · ε.
pub fn reparameterise(mean: Tensor<2>, log_var: Tensor<2>, eps: Tensor<2>) -> Tensor<2> {
    mean + (log_var * 0.5).exp() * eps
}
