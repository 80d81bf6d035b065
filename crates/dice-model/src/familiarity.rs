//! The familiarity guard: how far an input lies from the training set in the
//! network's own features, and the covariance widened where it is far.
//!
//! The paper's network predicts aleatoric noise only (Sec. III): on an input unlike
//! its training set it may predict a small covariance where the sensor fails. The
//! guard describes an input by the network's own features, layer by layer (each
//! convolution block's channel means and the penultimate features, as in the
//! multi-layer detectors of Lee et al., NeurIPS 2018: the penultimate layer alone
//! can map a blank or saturated frame onto familiar values), standardised over
//! the training split and weighted so that each layer counts equally. It measures
//! novelty as the mean Euclidean distance d(ξ) from these to their k nearest
//! neighbours among (up to a few thousand) training frames, and calibrates a threshold τ as a quantile of d
//! over the validation split, never on test data. Its familiarity is φ = τ / d:
//! above 1 the network's covariance is kept; from 1 down to 1/2 it is blended,
//! with weight w = clamp(1/φ − 1, 0, 1), toward the conservative fallback
//! R ⊔ C, the covariance that bounds both the network's R and the constant C
//! ([`covariance_union`]). The guard only ever widens R.

use dice_core::covariance::covariance_union;
use nalgebra::DMatrix;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::ModelError;
use crate::inference::matmul;

/// The least τ, in standardised feature units (where typical distances are of order 1).
pub const MIN_THRESHOLD: f64 = 1e-6;

/// The guard's summary of a training set (`familiarity.json` in a run directory).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Familiarity {
    /// k: neighbours averaged in d.
    pub neighbours: usize,
    /// Lengths of the feature blocks (layers), in order.
    pub blocks: Vec<usize>,
    /// Per-feature mean over the training split (standardisation).
    pub mean: Vec<f32>,
    /// Per-feature deviation over the training split, floored at 1 % of its block's
    /// mean deviation, times √(its block's length) so that each block counts equally.
    pub deviation: Vec<f32>,
    /// Standardised features of the reference frames (a spread subset of the training split).
    pub reference: Vec<Vec<f32>>,
    /// τ: the quantile [`Self::quantile`] of d over the calibration split.
    pub threshold: f64,
    /// The quantile of the calibration distances τ is set to.
    pub quantile: f64,
    /// The split τ was calibrated on, and its size.
    pub calibration_split: String,
    /// See `calibration_split`.
    pub calibration_n: usize,
}

impl Familiarity {
    /// Summarises `train` features, laid out in `blocks` (up to `max_reference` of
    /// them, evenly spread) and sets τ to the `quantile` of d over `calibration` features.
    pub fn fit(
        train: &[Vec<f32>],
        calibration: &[Vec<f32>],
        blocks: &[usize],
        calibration_split: &str,
        neighbours: usize,
        quantile: f64,
        max_reference: usize,
    ) -> Result<Self, ModelError> {
        let r = train.first().map_or(0, Vec::len);
        if blocks.iter().sum::<usize>() != r || blocks.contains(&0) {
            return Err(ModelError::Config(format!("feature blocks {blocks:?} do not lay out {r} features")));
        }
        if train.len() < neighbours || calibration.is_empty() || r == 0 {
            return Err(ModelError::Config(format!(
                "the familiarity guard needs at least {neighbours} training and 1 calibration frame, got {} and {}",
                train.len(),
                calibration.len()
            )));
        }
        let n = train.len() as f64;
        let mean: Vec<f64> = (0..r).map(|j| train.iter().map(|f| f[j] as f64).sum::<f64>() / n).collect();
        let sd: Vec<f64> =
            (0..r).map(|j| (train.iter().map(|f| (f[j] as f64 - mean[j]).powi(2)).sum::<f64>() / n).sqrt()).collect();
        // A feature that never varies in training (a dead unit) still counts when it
        // moves, on the scale of its block's typical feature rather than by a division by zero.
        let mut deviation = Vec::with_capacity(r);
        let mut start = 0;
        for &len in blocks {
            let block = &sd[start..start + len];
            let floor = 1e-2 * block.iter().sum::<f64>() / len as f64 + f64::MIN_POSITIVE;
            deviation.extend(block.iter().map(|&s| (s.max(floor) * (len as f64).sqrt()) as f32));
            start += len;
        }
        let mut guard = Self {
            neighbours,
            blocks: blocks.to_vec(),
            mean: mean.iter().map(|&m| m as f32).collect(),
            deviation,
            reference: Vec::new(),
            threshold: 0.0,
            quantile,
            calibration_split: calibration_split.to_string(),
            calibration_n: calibration.len(),
        };
        let stride = train.len().div_ceil(max_reference.max(neighbours));
        guard.reference = train.iter().step_by(stride).map(|f| guard.standardise(f)).collect();
        let mut d = guard.distances(calibration);
        d.sort_by(f64::total_cmp);
        // Floored for a training set of identical frames, whose distances are all 0:
        // then any other frame is unfamiliar.
        guard.threshold = quantile_of_sorted(&d, quantile).max(MIN_THRESHOLD);
        Ok(guard)
    }

    fn standardise(&self, f: &[f32]) -> Vec<f32> {
        f.iter().zip(&self.mean).zip(&self.deviation).map(|((x, m), s)| (x - m) / s).collect()
    }

    /// d(ξ) of each feature vector: the mean distance to its k nearest reference frames.
    ///
    /// The squared distances of a block of queries Z to all references R come from one
    /// matrix product, ‖z − r‖² = ‖z‖² + ‖r‖² − 2 z·r (Burn's `gemm`), then each
    /// row's k smallest are kept.
    pub fn distances(&self, features: &[Vec<f32>]) -> Vec<f64> {
        const BLOCK: usize = 256;
        let r = self.mean.len();
        let m = self.reference.len();
        // Rᵀ, r × m row-major, for the product Z Rᵀ.
        let refs_t: Vec<f32> = (0..r).flat_map(|j| self.reference.iter().map(move |v| v[j])).collect();
        let ref_norms: Vec<f32> = self.reference.iter().map(|v| v.iter().map(|x| x * x).sum()).collect();
        let mut out = Vec::with_capacity(features.len());
        for block in features.chunks(BLOCK) {
            let z: Vec<f32> = block.iter().flat_map(|f| self.standardise(f)).collect();
            let n = block.len();
            let mut dot = vec![0.0f32; n * m];
            matmul(&mut dot, &z, &refs_t, n, r, m, true);
            let rows: Vec<f64> = dot
                .par_chunks(m)
                .zip(z.par_chunks(r))
                .map(|(dots, zi)| {
                    let zn: f32 = zi.iter().map(|x| x * x).sum();
                    let mut d2: Vec<f32> =
                        dots.iter().zip(&ref_norms).map(|(d, rn)| (zn + rn - 2.0 * d).max(0.0)).collect();
                    let k = self.neighbours.min(m);
                    d2.select_nth_unstable_by(k - 1, f32::total_cmp);
                    d2[..k].iter().map(|&v| (v as f64).sqrt()).sum::<f64>() / k as f64
                })
                .collect();
            out.extend(rows);
        }
        out
    }

    /// φ = τ / d of each feature vector (capped at 1e6 for an exact training frame).
    pub fn familiarity(&self, features: &[Vec<f32>]) -> Vec<f64> {
        self.distances(features).iter().map(|&d| (self.threshold / d).min(1e6)).collect()
    }
}

/// The weight w = clamp(1/φ − 1, 0, 1) the fallback gets at familiarity φ: none
/// at φ ≥ 1 (no farther than the calibration threshold), all at φ ≤ 1/2.
pub fn guard_weight(familiarity: f64) -> f64 {
    (1.0 / familiarity - 1.0).clamp(0.0, 1.0)
}

/// The guarded covariance (1 − w) R + w (R ⊔ C) for familiarity φ (w = [`guard_weight`]).
pub fn guarded_covariance(r: &DMatrix<f64>, fallback: &DMatrix<f64>, familiarity: f64) -> DMatrix<f64> {
    let w = guard_weight(familiarity);
    if w == 0.0 {
        return r.clone();
    }
    r * (1.0 - w) + covariance_union(r, fallback) * w
}

/// The `q` quantile of ascending `sorted` values, linearly interpolated.
fn quantile_of_sorted(sorted: &[f64], q: f64) -> f64 {
    let at = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (i, t) = (at.floor() as usize, at.fract());
    if i + 1 < sorted.len() { sorted[i] * (1.0 - t) + sorted[i + 1] * t } else { sorted[i] }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spd(seed: u64) -> DMatrix<f64> {
        let mut s = seed;
        let a = DMatrix::from_fn(3, 3, |_, _| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        });
        &a * a.transpose() + DMatrix::identity(3, 3) * 0.05
    }

    #[test]
    fn guard_keeps_familiar_blends_between_and_falls_back_when_far() {
        let (r, c) = (spd(1), spd(2) * 10.0);
        assert_eq!(guarded_covariance(&r, &c, 1.0), r);
        assert_eq!(guarded_covariance(&r, &c, 3.0), r);
        let u = covariance_union(&r, &c);
        assert!((guarded_covariance(&r, &c, 0.5) - &u).norm() < 1e-12);
        assert!((guarded_covariance(&r, &c, 0.1) - &u).norm() < 1e-12);
        // φ = 2/3: w = 1/2.
        let half = (&r + &u) * 0.5;
        assert!((guarded_covariance(&r, &c, 2.0 / 3.0) - half).norm() < 1e-12);
    }

    #[test]
    fn distances_match_a_brute_force_sort_and_threshold_is_the_quantile() {
        let mut s = 9u64;
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        let train: Vec<Vec<f32>> = (0..300).map(|_| (0..4).map(|_| next()).collect()).collect();
        let calib: Vec<Vec<f32>> = (0..101).map(|_| (0..4).map(|_| next()).collect()).collect();
        let g = Familiarity::fit(&train, &calib, &[1, 3], "validation", 3, 0.9, 100).unwrap();
        assert_eq!(g.reference.len(), 100);
        let q = vec![0.3f32, 0.9, 0.1, 0.5];
        let z = g.standardise(&q);
        let mut all: Vec<f64> = g
            .reference
            .iter()
            .map(|r| z.iter().zip(r).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>().sqrt())
            .collect();
        all.sort_by(f64::total_cmp);
        let want = (all[0] + all[1] + all[2]) / 3.0;
        assert!((g.distances(&[q])[0] - want).abs() < 1e-5 * want);
        // 90 of the 101 calibration frames lie at or below τ (the 0.9 quantile).
        let below = g.distances(&calib).iter().filter(|&&d| d <= g.threshold + 1e-12).count();
        assert_eq!(below, 91);
        // A point far outside the cloud is unfamiliar; a reference frame is not.
        let far = g.familiarity(&[vec![5.0, -5.0, 5.0, -5.0], train[0].clone()]);
        assert!(far[0] < 0.5 && far[1] > 1.0, "{far:?}");
    }
}
