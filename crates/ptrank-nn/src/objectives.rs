//! What the trainers minimise: ML-PTR on states, ML-PTR and ML-PTR-VAE on images (the paper's
//! eq. for 𝓛𝓛), and the VAE alone.

use burn::tensor::{Device, Tensor, TensorData};

use crate::data::{ImageSet, StateSet, step_noise};
use crate::loss::{pairwise_bce, reparameterise, vae_terms};
use crate::train::Objective;
use crate::{ConvVae, ImageRewardNet, RewardMlp};
use ptrank_core::RowComparison;

fn split_pairs(pairs: &[RowComparison], batch: &[usize], device: &Device) -> (Vec<usize>, Tensor<1>) {
    let mut frames = Vec::with_capacity(2 * batch.len());
    frames.extend(batch.iter().map(|&i| pairs[i].first));
    frames.extend(batch.iter().map(|&i| pairs[i].second));
    let g: Vec<f32> = batch.iter().map(|&i| pairs[i].label()).collect();
    (frames, Tensor::from_data(TensorData::new(g, [batch.len()]), device))
}

fn halves(r: Tensor<1>, n: usize) -> (Tensor<1>, Tensor<1>) {
    (r.clone().narrow(0, 0, n), r.narrow(0, n, n))
}

/// ML-PTR on state vectors: ranking BCE through a [`RewardMlp`].
#[derive(Debug)]
pub struct StatePairs {
    /// Every frame's state.
    pub states: StateSet,
    /// The comparisons.
    pub pairs: Vec<RowComparison>,
}

impl Objective for StatePairs {
    type Net = RewardMlp;

    fn items(&self) -> usize {
        self.pairs.len()
    }

    fn loss(
        &self,
        net: &RewardMlp,
        batch: &[usize],
        _step: u64,
        device: &Device,
    ) -> (Tensor<1>, Vec<(&'static str, f64)>) {
        let (frames, g) = split_pairs(&self.pairs, batch, device);
        // Both frames of every pair in one pass, so RunningNorm pools them together.
        let (r1, r2) = halves(net.forward(self.states.batch(&frames, device)), batch.len());
        (pairwise_bce(r1, r2, g), Vec::new())
    }

    fn name(&self) -> String {
        format!("ml-ptr/states:{}", self.states.dim())
    }
}

/// ML-PTR (no decoder) or ML-PTR-VAE (with one) on images.
///
/// With a decoder the loss is the paper's: for each pair, the VAE loss of both frames
/// (pixel BCE + KL), averaged over pairs, plus `ranking_weight` × the mean ranking BCE; rewards
/// are read from the reparameterised latent sample. Without one, rewards come from the latent
/// mean and the loss is the ranking BCE alone.
#[derive(Debug)]
pub struct ImagePairs {
    /// Every frame.
    pub images: ImageSet,
    /// The comparisons.
    pub pairs: Vec<RowComparison>,
    /// Weight of the ranking term against the VAE terms (the paper: 1).
    pub ranking_weight: f64,
    /// Seed of the VAE noise.
    pub seed: u64,
    /// With a decoder: read the ranking rewards from the latent mean instead of the sample.
    pub reward_on_mean: bool,
    /// The net has a decoder (ML-PTR-VAE); names checkpoints apart from ML-PTR's.
    pub joint: bool,
}

impl Objective for ImagePairs {
    type Net = ImageRewardNet;

    fn items(&self) -> usize {
        self.pairs.len()
    }

    fn loss(
        &self,
        net: &ImageRewardNet,
        batch: &[usize],
        step: u64,
        device: &Device,
    ) -> (Tensor<1>, Vec<(&'static str, f64)>) {
        let n = batch.len();
        let (frames, g) = split_pairs(&self.pairs, batch, device);
        let x = self.images.batch(&frames, device);
        let (mean, log_var) = net.encoder.forward(x.clone());
        match &net.decoder {
            None => {
                let (r1, r2) = halves(net.head.forward(mean), n);
                (pairwise_bce(r1, r2, g), Vec::new())
            }
            Some(decoder) => {
                let [rows, latent] = mean.dims();
                let mean_for_reward = mean.clone();
                let z =
                    reparameterise(mean.clone(), log_var.clone(), step_noise(self.seed, step, rows, latent, device));
                let (recon, kl) = vae_terms(decoder.forward(z.clone()), x, mean, log_var);
                let (r1, r2) = halves(net.head.forward(if self.reward_on_mean { mean_for_reward } else { z }), n);
                let bce = pairwise_bce(r1, r2, g);
                let recon = recon.sum() / n as f64;
                let kl = kl.sum() / n as f64;
                let values = vec![
                    ("bce", f64::from(bce.clone().into_scalar::<f32>())),
                    ("recon", f64::from(recon.clone().into_scalar::<f32>())),
                    ("kl", f64::from(kl.clone().into_scalar::<f32>())),
                ];
                (recon + kl + bce * self.ranking_weight, values)
            }
        }
    }

    fn name(&self) -> String {
        format!(
            "{}/images:{}/ranking_weight:{}/reward_on_mean:{}",
            if self.joint { "ml-ptr-vae" } else { "ml-ptr" },
            self.images.side(),
            self.ranking_weight,
            self.reward_on_mean
        )
    }
}

/// The VAE alone on frames: mean per-image pixel BCE + KL.
#[derive(Debug)]
pub struct Frames {
    /// The frames.
    pub images: ImageSet,
    /// Seed of the VAE noise.
    pub seed: u64,
}

impl Objective for Frames {
    type Net = ConvVae;

    fn items(&self) -> usize {
        self.images.len()
    }

    fn loss(
        &self,
        net: &ConvVae,
        batch: &[usize],
        step: u64,
        device: &Device,
    ) -> (Tensor<1>, Vec<(&'static str, f64)>) {
        let x = self.images.batch(batch, device);
        let (mean, log_var) = net.encoder.forward(x.clone());
        let [rows, latent] = mean.dims();
        let z = reparameterise(mean.clone(), log_var.clone(), step_noise(self.seed, step, rows, latent, device));
        let (recon, kl) = vae_terms(net.decoder.forward(z), x, mean, log_var);
        let values = vec![
            ("recon", f64::from(recon.clone().mean().into_scalar::<f32>())),
            ("kl", f64::from(kl.clone().mean().into_scalar::<f32>())),
        ];
        ((recon + kl).mean(), values)
    }

    fn name(&self) -> String {
        format!("vae/images:{}", self.images.side())
    }
}
