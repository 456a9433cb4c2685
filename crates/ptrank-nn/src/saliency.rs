//! Saliency maps (the paper's Fig. 1d): |∂ reward / ∂ pixel| for each frame, and inference
//! helpers that run nets over many frames in chunks.

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use ptrank_core::{Error, Result};

use crate::data::{ImageSet, StateSet};
use crate::{ConvEncoder, ImageRewardNet, RewardMlp};

/// Frames per forward pass at inference.
pub const CHUNK: usize = 64;

fn chunks(n: usize) -> impl Iterator<Item = Vec<usize>> {
    (0..n.div_ceil(CHUNK)).map(move |c| (c * CHUNK..((c + 1) * CHUNK).min(n)).collect())
}

fn values<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.try_into_vec_as::<f32>().map_err(|e| Error::Numerical(format!("cannot read a tensor back: {e:?}")))
}

/// Rewards of every frame (latent mean → head).
pub fn image_rewards(net: &ImageRewardNet, images: &ImageSet, device: &Device) -> Result<Vec<f32>> {
    let net = net.valid();
    let mut out = Vec::with_capacity(images.len());
    for idx in chunks(images.len()) {
        out.extend(values(net.forward(images.batch(&idx, device)))?);
    }
    Ok(out)
}

/// Latent means of every frame, row-major `[n, latent]`.
pub fn encode_images(encoder: &ConvEncoder, images: &ImageSet, device: &Device) -> Result<(Vec<f32>, usize)> {
    let encoder = encoder.valid();
    let mut latent = 0;
    let mut out = Vec::new();
    for idx in chunks(images.len()) {
        let (mean, _) = encoder.forward(images.batch(&idx, device));
        latent = mean.dims()[1];
        out.extend(values(mean)?);
    }
    Ok((out, latent))
}

/// Rewards of every state.
pub fn state_rewards(net: &RewardMlp, states: &StateSet, device: &Device) -> Result<Vec<f32>> {
    let net = net.valid();
    let mut out = Vec::with_capacity(states.len());
    for idx in chunks(states.len()) {
        out.extend(values(net.forward(states.batch(&idx, device)))?);
    }
    Ok(out)
}

/// |∂ r / ∂ pixel| of every frame, row-major `[n, side²]`. `device` is the plain inference
/// device; the gradient is taken on its autodiff twin.
pub fn image_saliency(net: &ImageRewardNet, images: &ImageSet, device: &Device) -> Result<Vec<f32>> {
    let net = net.valid();
    let ad = device.clone().autodiff();
    let mut out = Vec::new();
    for idx in chunks(images.len()) {
        let x: Tensor<4> = images.batch(&idx, &ad).require_grad();
        // Each reward depends only on its own frame, so the gradient of the sum is per frame.
        let grads = net.forward(x.clone()).sum().backward();
        let g = x.grad(&grads).ok_or_else(|| Error::Numerical("no gradient reached the input frames".into()))?;
        out.extend(values(g.abs())?);
    }
    Ok(out)
}
