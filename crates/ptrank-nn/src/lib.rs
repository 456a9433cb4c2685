//! # ptrank-nn
//!
//! Neural probabilistic temporal ranking (the paper's "A deterministic neural approximation to
//! PTR"), on burn 0.22.1 with its `flex` CPU backend (CUDA behind the `cuda` feature):
//!
//! - [`RunningNorm`] and [`RewardMlp`], the low-dimensional RewardNet (ML-PTR on states);
//! - [`ConvVae`], [`ConvEncoder`], [`ConvDecoder`], [`RewardHead`] and [`ImageRewardNet`], the
//!   convolutional VAE and image reward nets (ML-PTR, ML-PTR-VAE, the VAE* embeddings);
//! - [`loss`]: pairwise ranking BCE and the VAE loss;
//! - [`train`]: seeded trainers with checkpoints, resume and observers;
//! - [`saliency`]: gradient-of-reward saliency maps;
//! - [`conv`]: the VAE's convolutions with a batched im2col + GEMM weight gradient on the CPU;
//! - [`memory`]: keep freed memory between training steps (glibc's `M_TOP_PAD`).
//!
//! Every random draw is seeded: initial weights through [`params::seeded`], batch order and VAE
//! noise through our own ChaCha streams.
//!
//! ```
//! use burn::tensor::{Tensor, TensorData};
//! use ptrank_nn::{Compute, RewardMlp, RewardMlpConfig, params};
//!
//! let device = Compute::Cpu.device().unwrap();
//! let net = params::seeded(7, &device, |d| RewardMlp::new(3, &RewardMlpConfig::default(), d));
//! let x = Tensor::<2>::from_data(TensorData::new(vec![0.5f32; 6], [2, 3]), &device);
//! assert_eq!(net.forward(x).dims(), [2]);
//! ```

pub mod conv;
pub mod data;
pub mod device;
pub mod loss;
pub mod memory;
pub mod mlp;
pub mod norm;
pub mod objectives;
pub mod params;
pub mod saliency;
pub mod train;
pub mod vae;

pub use device::Compute;
pub use mlp::{MlpOutput, RewardMlp, RewardMlpConfig};
pub use norm::RunningNorm;
pub use vae::{ConvDecoder, ConvEncoder, ConvVae, ConvVaeConfig, ImageRewardNet, RewardHead};
