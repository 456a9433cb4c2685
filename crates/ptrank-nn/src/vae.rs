//! The paper's convolutional VAE (appendix, "Neural architecture parameters") and the image
//! reward nets built on its encoder.
//!
//! Encoder: four 5×5 stride-2 convolutions (32, 64, 128, 256 channels, ReLU; padding 2, so
//! 112 → 56 → 28 → 14 → 7), a dense 1024 ReLU, and a dense to the 16-d mean and log-variance.
//! Decoder: a dense 1024 ReLU, then **one layer the table does not list**, a dense to 256·7·7
//! (ReLU) reshaped to 256 × 7 × 7 — the table's transposed convolutions cannot start from a flat
//! 1024 without it, and this mirrors the encoder's last feature map — then transposed
//! convolutions 128 (5×5), 64 (5×5), 32 (6×6) with ReLU and 1 (6×6), stride 2, which give
//! 7 → 14 → 28 → 56 → 112. The last layer outputs logits: the table's ReLU there cannot give an
//! image in (0, 1), so the output is sigmoid(logits) and the pixel loss is BCE-with-logits.
//!
//! The image side may be any multiple of 16 (`image_size`; 112 is the paper's); tests use 32.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::{Linear, LinearConfig, PaddingConfig2d, Relu};
use burn::tensor::{Device, Tensor};
use ptrank_core::{Error, Result};
use serde::{Deserialize, Serialize};

/// Shape of the convolutional VAE and the reward head.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConvVaeConfig {
    /// Side of the square gray input (a multiple of 16; the paper: 112).
    pub image_size: usize,
    /// Latent dimension (the paper: 16).
    pub latent: usize,
    /// Width of the dense layers (the paper: 1024).
    pub dense: usize,
    /// Hidden width of the reward head on the latent. The paper's table gives "Dense FC, relu,
    /// output dims 1" and its text "a wide single layer" network: one hidden ReLU layer of this
    /// width, then a linear output.
    pub reward_hidden: usize,
}

impl Default for ConvVaeConfig {
    fn default() -> Self {
        Self { image_size: 112, latent: 16, dense: 1024, reward_hidden: 128 }
    }
}

const CHANNELS: [usize; 4] = [32, 64, 128, 256];

/// Largest square input of the conv nets (the paper: 112).
pub const MAX_IMAGE_SIZE: usize = 1024;

/// Widest dense layer of any net (a 16 384-wide square layer is 1 GiB of f32 weights).
pub const MAX_WIDTH: usize = 16_384;

impl ConvVaeConfig {
    /// Checks the sizes.
    pub fn validate(&self) -> Result<()> {
        if self.image_size < 16 || !self.image_size.is_multiple_of(16) {
            return Err(Error::InvalidConfig(format!(
                "image_size must be a positive multiple of 16 (four stride-2 layers), got {}",
                self.image_size
            )));
        }
        if self.image_size > MAX_IMAGE_SIZE {
            return Err(Error::InvalidConfig(format!(
                "image_size = {} is over {MAX_IMAGE_SIZE} (the first convolution's activations alone would need {:.1} GiB per frame)",
                self.image_size,
                (self.image_size as f64 / 2.0).powi(2) * 32.0 * 4.0 / f64::from(1u32 << 30)
            )));
        }
        if self.latent == 0 || self.dense == 0 || self.reward_hidden == 0 {
            return Err(Error::InvalidConfig("latent, dense and reward_hidden must be at least 1".into()));
        }
        for (name, v) in [("latent", self.latent), ("dense", self.dense), ("reward_hidden", self.reward_hidden)] {
            if v > MAX_WIDTH {
                return Err(Error::InvalidConfig(format!(
                    "{name} = {v} is over the widest layer allowed, {MAX_WIDTH}"
                )));
            }
        }
        Ok(())
    }

    fn base(&self) -> usize {
        self.image_size / 16
    }

    /// Pixels per image.
    pub fn pixels(&self) -> usize {
        self.image_size * self.image_size
    }
}

/// Image → (latent mean, latent log-variance).
#[derive(Module, Debug)]
pub struct ConvEncoder {
    /// Convolutions 32, 64, 128, 256.
    pub convs: Vec<Conv2d>,
    /// Dense 1024.
    pub fc: Linear,
    /// Dense to mean and log-variance.
    pub head: Linear,
    act: Relu,
    latent: usize,
}

impl ConvEncoder {
    /// The paper's encoder.
    pub fn new(config: &ConvVaeConfig, device: &Device) -> Self {
        let mut convs = Vec::new();
        let mut c_in = 1;
        for c in CHANNELS {
            convs.push(
                Conv2dConfig::new([c_in, c], [5, 5])
                    .with_stride([2, 2])
                    .with_padding(PaddingConfig2d::Explicit(2, 2, 2, 2))
                    .init(device),
            );
            c_in = c;
        }
        let flat = CHANNELS[3] * config.base() * config.base();
        Self {
            convs,
            fc: LinearConfig::new(flat, config.dense).init(device),
            head: LinearConfig::new(config.dense, 2 * config.latent).init(device),
            act: Relu::new(),
            latent: config.latent,
        }
    }

    /// `[batch, 1, S, S]` images → (`[batch, latent]` mean, `[batch, latent]` log-variance).
    pub fn forward(&self, x: Tensor<4>) -> (Tensor<2>, Tensor<2>) {
        let mut h = x;
        for conv in &self.convs {
            h = self.act.forward(crate::conv::conv2d(conv, h));
        }
        let h = self.act.forward(self.fc.forward(h.flatten::<2>(1, 3)));
        let out = self.head.forward(h);
        let mean = out.clone().narrow(1, 0, self.latent);
        let log_var = out.narrow(1, self.latent, self.latent);
        (mean, log_var)
    }
}

/// Latent → pixel logits.
#[derive(Module, Debug)]
pub struct ConvDecoder {
    /// Dense 1024.
    pub fc: Linear,
    /// Dense to the 256 × b × b feature map (the added reshape layer).
    pub to_map: Linear,
    /// Transposed convolutions 128, 64, 32, 1.
    pub deconvs: Vec<ConvTranspose2d>,
    act: Relu,
    base: usize,
}

impl ConvDecoder {
    /// The paper's decoder, with the reshape layer described in the module docs.
    pub fn new(config: &ConvVaeConfig, device: &Device) -> Self {
        let base = config.base();
        let spec = [(CHANNELS[3], 128, 5, 1), (128, 64, 5, 1), (64, 32, 6, 0), (32, 1, 6, 0)];
        let deconvs = spec
            .iter()
            .map(|&(c_in, c_out, k, pad_out)| {
                ConvTranspose2dConfig::new([c_in, c_out], [k, k])
                    .with_stride([2, 2])
                    .with_padding([2, 2])
                    .with_padding_out([pad_out, pad_out])
                    .init(device)
            })
            .collect();
        Self {
            fc: LinearConfig::new(config.latent, config.dense).init(device),
            to_map: LinearConfig::new(config.dense, CHANNELS[3] * base * base).init(device),
            deconvs,
            act: Relu::new(),
            base,
        }
    }

    /// `[batch, latent]` → `[batch, 1, S, S]` pixel logits.
    pub fn forward(&self, z: Tensor<2>) -> Tensor<4> {
        let [batch, _] = z.dims();
        let h = self.act.forward(self.fc.forward(z));
        let h = self.act.forward(self.to_map.forward(h));
        let mut h = h.reshape([batch, CHANNELS[3], self.base, self.base]);
        let last = self.deconvs.len() - 1;
        for (i, deconv) in self.deconvs.iter().enumerate() {
            h = crate::conv::conv_transpose2d(deconv, h);
            if i < last {
                h = self.act.forward(h);
            }
        }
        h
    }
}

/// Latent → reward: one hidden ReLU layer, then a linear output.
#[derive(Module, Debug)]
pub struct RewardHead {
    /// Hidden layer.
    pub fc: Linear,
    /// Output.
    pub out: Linear,
    act: Relu,
}

impl RewardHead {
    /// A head over `latent` inputs.
    pub fn new(config: &ConvVaeConfig, device: &Device) -> Self {
        Self {
            fc: LinearConfig::new(config.latent, config.reward_hidden).init(device),
            out: LinearConfig::new(config.reward_hidden, 1).init(device),
            act: Relu::new(),
        }
    }

    /// `[batch, latent]` → `[batch]` rewards.
    pub fn forward(&self, z: Tensor<2>) -> Tensor<1> {
        self.out.forward(self.act.forward(self.fc.forward(z))).squeeze_dim::<1>(1)
    }
}

/// The VAE alone (the VAE* variants' pretrained embedding).
#[derive(Module, Debug)]
pub struct ConvVae {
    /// Encoder.
    pub encoder: ConvEncoder,
    /// Decoder.
    pub decoder: ConvDecoder,
}

impl ConvVae {
    /// A fresh VAE.
    pub fn new(config: &ConvVaeConfig, device: &Device) -> Self {
        Self { encoder: ConvEncoder::new(config, device), decoder: ConvDecoder::new(config, device) }
    }
}

/// An image reward net: the encoder's latent into a reward head, with a decoder when trained
/// jointly as a VAE (ML-PTR-VAE) and without one for ML-PTR.
#[derive(Module, Debug)]
pub struct ImageRewardNet {
    /// Encoder.
    pub encoder: ConvEncoder,
    /// Decoder (ML-PTR-VAE only).
    pub decoder: Option<ConvDecoder>,
    /// Reward head.
    pub head: RewardHead,
}

impl ImageRewardNet {
    /// A fresh net; `with_decoder` for ML-PTR-VAE.
    pub fn new(config: &ConvVaeConfig, with_decoder: bool, device: &Device) -> Self {
        Self {
            encoder: ConvEncoder::new(config, device),
            decoder: with_decoder.then(|| ConvDecoder::new(config, device)),
            head: RewardHead::new(config, device),
        }
    }

    /// Rewards of images `[batch, 1, S, S]`, from the latent mean.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<1> {
        let (mean, _) = self.encoder.forward(x);
        self.head.forward(mean)
    }
}
