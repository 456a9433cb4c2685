//! The step from observations to latent states, pluggable so a VAE encoder can replace it.

use ndarray::{Array2, ArrayView2};
use ptrank_core::Result;

/// Maps flattened observations (rows) to latent states (rows).
pub trait Encoder {
    /// Latent states for the rows of `obs`.
    fn encode(&self, obs: ArrayView2<'_, f32>) -> Result<Array2<f64>>;
    /// A short name for model files and messages.
    fn name(&self) -> &'static str;
}

/// The observation itself, flattened, is the latent state.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IdentityEncoder;

impl Encoder for IdentityEncoder {
    fn encode(&self, obs: ArrayView2<'_, f32>) -> Result<Array2<f64>> {
        Ok(obs.mapv(f64::from))
    }

    fn name(&self) -> &'static str {
        "identity"
    }
}
