//! `dice-model` owns the learned part of DICE (Liu et al., ICRA 2018): the
//! convolutional network g_h of Eq. 10, the LDL head and Gaussian negative
//! log-likelihood of Eq. 11–13 on any Burn device (each convolution block one
//! operation with its own backward pass on burn-flex), the sequence model's
//! carry-over head and its innovation e − A e_prev ([`ldl::innovation`]), the covariance maths in
//! `f64` (LDL conversions both ways, the KL divergence of Eq. 5, error
//! scaling), the familiarity guard (distance to the training set in the
//! network's penultimate features, and the widened covariance where it is far),
//! and a trained model's files (`model.json`, `model.bpk`).
//!
//! Nothing here prints or exits; errors are [`ModelError`].

pub mod conv_block;
pub mod familiarity;
pub mod inference;
pub mod ldl;
pub mod network;
pub mod trained;

#[cfg(test)]
mod test_support {
    //! Inputs and comparisons shared by the unit tests.

    /// Deterministic pseudo-random values in [−1, 1) (xorshift64).
    pub fn pseudo_random(n: usize, seed: u64) -> Vec<f32> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 40) as f32 / (1u64 << 23) as f32 - 1.0
            })
            .collect()
    }

    /// The largest |a − b| over max |b|.
    pub fn relative_gap(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        a.iter().zip(b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs())) / scale
    }
}

pub use familiarity::Familiarity;
pub use network::{DiceNet, NetworkConfig};
pub use trained::{CeilingMap, Combination, ModelMeta, Prediction, Target, TrainedModel};

use std::path::PathBuf;

/// What can go wrong building, loading or running a model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// An invalid architecture or metadata.
    #[error("invalid model configuration: {0}")]
    Config(String),
    /// A model file could not be read or written.
    #[error("{}: {}", .0.display(), .1)]
    Io(PathBuf, #[source] std::io::Error),
    /// A model file was read but is not a valid model.
    #[error("{}: not a valid dice model file: {}", .0.display(), .1)]
    Corrupt(PathBuf, String),
    /// The network produced something no covariance can be built from.
    #[error("prediction failed: {0}")]
    Prediction(String),
}
