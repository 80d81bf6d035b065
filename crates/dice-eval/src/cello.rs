//! CELLO (Vega-Brown et al., ICRA 2013, the paper's ref. [3]): the covariance of
//! a new measurement is the kernel-weighted empirical covariance of the errors of
//! its nearest training measurements in a hand-coded feature space,
//!
//!   R(ξ) = (Σ_j w_j e_j e_jᵀ + w₀ C) / (Σ_j w_j + w₀),   w_j = exp(−‖φ(ξ) − φ(ξ_j)‖² / 2h²),
//!
//! over the k nearest training samples j (a k-d tree, `kiddo`), with the
//! constant covariance C as a prior of weight w₀ (so a query far from every
//! training sample falls back to C instead of a degenerate estimate).
//!
//! # The features φ(ξ)
//!
//! Ten image-space statistics of the preprocessed frame (greyscale in [0, 1],
//! the network's input size), after Vega-Brown's thesis (the paper's ref. [12]);
//! each is standardised by the training set's mean and deviation. They describe
//! what makes photometric alignment fail: too little light, too little contrast,
//! too little texture, texture in one direction only (the aperture problem).
//!
//! | # | feature | why |
//! |---|---|---|
//! | 0 | mean intensity | dark frames are noisy |
//! | 1 | standard deviation of intensity | global contrast |
//! | 2 | dynamic range (max − min) | saturated or washed-out frames |
//! | 3 | histogram entropy (32 bins, nats) | how much the frame can say; 0 for a flat frame |
//! | 4 | mean gradient magnitude | amount of texture alignment can lock on to |
//! | 5 | standard deviation of gradient magnitude | texture concentrated in a few places (e.g. one object) |
//! | 6 | fraction of strong-gradient pixels (\|∇I\| > 0.05) | how much of the frame constrains the motion |
//! | 7 | structure-tensor coherence ((λ₁ − λ₂)/(λ₁ + λ₂))² | one dominant direction: motion along it is unobserved |
//! | 8 | structure-tensor minimum eigenvalue λ₂ (per pixel) | the Shi–Tomasi measure of the weakest constrained direction |
//! | 9 | variance of the Laplacian | fine detail and blur |
//!
//! Gradients are central differences on the interior pixels, (I(x+1) − I(x−1))/2;
//! the structure tensor is J = Σ ∇I ∇Iᵀ over them; the Laplacian is the 4-neighbour
//! stencil on the interior.
//!
//! # Choosing k, h and w₀
//!
//! At training time, on the validation split only: every combination of a grid
//! of k, h and w₀ is scored by the mean log-likelihood of the validation errors
//! with the training split as neighbours, and the best is kept (never test data).

use std::num::NonZeroUsize;

use kiddo::dist::SquaredEuclidean;
use kiddo::{ImmutableKdTree, KdTree};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::EvalError;
use dice_core::covariance::{from_upper_triangle, log_likelihood_and_mahalanobis, upper_triangle};

/// Number of features.
pub const N_FEATURES: usize = 10;

/// Names of the features, in order.
pub const FEATURE_NAMES: [&str; N_FEATURES] = [
    "mean",
    "std",
    "dynamic_range",
    "entropy",
    "grad_mean",
    "grad_std",
    "strong_grad_fraction",
    "coherence",
    "min_eigenvalue",
    "laplacian_var",
];

/// Gradient magnitude above which a pixel counts as strong (intensity units per pixel).
pub const STRONG_GRADIENT: f64 = 0.05;

/// Histogram bins for the entropy.
const BINS: usize = 32;

/// The ten features of an `h × w` frame, row-major, values in [0, 1].
pub fn features(image: &[f32], h: usize, w: usize) -> [f64; N_FEATURES] {
    assert_eq!(image.len(), h * w);
    let n = image.len() as f64;
    let px = |r: usize, c: usize| image[r * w + c] as f64;
    let mean = image.iter().map(|&v| v as f64).sum::<f64>() / n;
    let std = (image.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n).sqrt();
    let (lo, hi) = image.iter().fold((f64::MAX, f64::MIN), |(lo, hi), &v| (lo.min(v as f64), hi.max(v as f64)));
    let mut hist = [0usize; BINS];
    for &v in image {
        hist[((v as f64 * BINS as f64) as usize).min(BINS - 1)] += 1;
    }
    let entropy = -hist
        .iter()
        .filter(|&&c| c > 0)
        .map(|&c| {
            let q = c as f64 / n;
            q * q.ln()
        })
        .sum::<f64>();

    let (mut mags, mut jxx, mut jxy, mut jyy, mut laps) = (Vec::new(), 0.0, 0.0, 0.0, Vec::new());
    for r in 1..h.saturating_sub(1) {
        for c in 1..w.saturating_sub(1) {
            let gx = (px(r, c + 1) - px(r, c - 1)) / 2.0;
            let gy = (px(r + 1, c) - px(r - 1, c)) / 2.0;
            mags.push((gx * gx + gy * gy).sqrt());
            jxx += gx * gx;
            jxy += gx * gy;
            jyy += gy * gy;
            laps.push(px(r - 1, c) + px(r + 1, c) + px(r, c - 1) + px(r, c + 1) - 4.0 * px(r, c));
        }
    }
    let mean_std = |v: &[f64]| {
        if v.is_empty() {
            return (0.0, 0.0);
        }
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (m, (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt())
    };
    let (grad_mean, grad_std) = mean_std(&mags);
    let strong = if mags.is_empty() {
        0.0
    } else {
        mags.iter().filter(|&&m| m > STRONG_GRADIENT).count() as f64 / mags.len() as f64
    };
    // Eigenvalues of the 2x2 structure tensor: (tr ± sqrt((jxx − jyy)² + 4jxy²)) / 2.
    let tr = jxx + jyy;
    let disc = ((jxx - jyy).powi(2) + 4.0 * jxy * jxy).sqrt();
    let (l1, l2) = ((tr + disc) / 2.0, ((tr - disc) / 2.0).max(0.0));
    let coherence = if tr > 0.0 { ((l1 - l2) / (l1 + l2)).powi(2) } else { 0.0 };
    let min_eig = if mags.is_empty() { 0.0 } else { l2 / mags.len() as f64 };
    let lap_var = mean_std(&laps).1.powi(2);
    [mean, std, hi - lo, entropy, grad_mean, grad_std, strong, coherence, min_eig, lap_var]
}

/// A fitted CELLO model, as stored in a run directory's `cello.json`.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cello {
    /// Dimension of the errors.
    pub p: usize,
    /// Number of neighbours.
    pub k: usize,
    /// Kernel bandwidth, in standardised feature units.
    pub bandwidth: f64,
    /// Weight of the constant-covariance prior.
    pub prior_weight: f64,
    /// The prior C (upper triangle).
    pub prior: Vec<f64>,
    /// Training mean of each feature.
    pub feature_mean: Vec<f64>,
    /// Training deviation of each feature (1 where a feature is constant).
    pub feature_std: Vec<f64>,
    /// Standardised features of the training samples.
    pub points: Vec<[f64; N_FEATURES]>,
    /// Their errors.
    pub errors: Vec<Vec<f64>>,
    /// Validation LL of every (k, h, w₀) tried, for the record.
    pub search: Vec<(usize, f64, f64, f64)>,
    #[serde(skip)]
    tree: Option<ImmutableKdTree<f64, N_FEATURES>>,
}

/// The grid searched for k, h (standardised units) and w₀.
pub const K_GRID: [usize; 7] = [8, 16, 32, 64, 128, 256, 512];
/// See [`K_GRID`].
pub const H_GRID: [f64; 6] = [0.1, 0.2, 0.4, 0.8, 1.6, 3.2];
/// See [`K_GRID`].
pub const W0_GRID: [f64; 4] = [0.1, 0.5, 2.0, 8.0];

impl Cello {
    /// Standardises `train` features, and picks k, h and w₀ by the mean LL of
    /// `valid_errors` (neighbours from the training split only).
    pub fn fit(
        train: &[[f64; N_FEATURES]],
        train_errors: &[Vec<f64>],
        valid: &[[f64; N_FEATURES]],
        valid_errors: &[Vec<f64>],
        prior: &DMatrix<f64>,
    ) -> Result<Self, EvalError> {
        if train.is_empty() || train.len() != train_errors.len() || valid.len() != valid_errors.len() {
            return Err(EvalError::Invalid("CELLO needs training samples with errors".into()));
        }
        let n = train.len() as f64;
        let mut mean = [0.0; N_FEATURES];
        let mut std = [0.0; N_FEATURES];
        for f in train {
            for d in 0..N_FEATURES {
                mean[d] += f[d] / n;
            }
        }
        for f in train {
            for d in 0..N_FEATURES {
                std[d] += (f[d] - mean[d]).powi(2) / n;
            }
        }
        let std: Vec<f64> = std.iter().map(|v| if v.sqrt() > 1e-12 { v.sqrt() } else { 1.0 }).collect();
        let mut cello = Cello {
            p: prior.nrows(),
            k: K_GRID[0],
            bandwidth: H_GRID[0],
            prior_weight: W0_GRID[0],
            prior: upper_triangle(prior),
            feature_mean: mean.to_vec(),
            feature_std: std,
            points: Vec::new(),
            errors: train_errors.to_vec(),
            search: Vec::new(),
            tree: None,
        };
        cello.points = train.iter().map(|f| cello.standardise(f)).collect();
        cello.build_tree()?;
        if valid.is_empty() {
            return Ok(cello);
        }
        // Neighbours of every validation sample once, at the largest k.
        let kmax = K_GRID[K_GRID.len() - 1].min(train.len());
        let neighbours: Vec<Vec<(f64, usize)>> =
            valid.iter().map(|f| cello.neighbours(&cello.standardise(f), kmax)).collect();
        let mut best = (f64::NEG_INFINITY, cello.k, cello.bandwidth, cello.prior_weight);
        // k beyond the training split would repeat its largest value under another name.
        for &k in K_GRID.iter().filter(|&&k| k <= kmax || k == K_GRID[0]) {
            for &h in &H_GRID {
                for &w0 in &W0_GRID {
                    let mut ll = 0.0;
                    for (nb, e) in neighbours.iter().zip(valid_errors) {
                        let r = kernel_estimate(&nb[..k.min(nb.len())], &cello.errors, h, w0, prior);
                        ll += log_likelihood_and_mahalanobis(e, &r).map_or(f64::NEG_INFINITY, |v| v.0);
                    }
                    ll /= valid.len() as f64;
                    cello.search.push((k, h, w0, ll));
                    if ll > best.0 {
                        best = (ll, k, h, w0);
                    }
                }
            }
        }
        (cello.k, cello.bandwidth, cello.prior_weight) = (best.1, best.2, best.3);
        Ok(cello)
    }

    /// The validation LL of the chosen (k, h, w₀).
    pub fn validation_ll(&self) -> Option<f64> {
        self.search.iter().find(|s| (s.0, s.1, s.2) == (self.k, self.bandwidth, self.prior_weight)).map(|s| s.3)
    }

    /// Builds the k-d tree over the stored points (after loading from JSON).
    pub fn build_tree(&mut self) -> Result<(), EvalError> {
        let tree = KdTree::new_from_slice(&self.points)
            .map_err(|e| EvalError::Invalid(format!("building the CELLO k-d tree: {e:?}")))?;
        self.tree = Some(tree);
        Ok(())
    }

    /// (φ − mean) / std.
    pub fn standardise(&self, f: &[f64; N_FEATURES]) -> [f64; N_FEATURES] {
        std::array::from_fn(|d| (f[d] - self.feature_mean[d]) / self.feature_std[d])
    }

    /// The `k` nearest training samples to a standardised point: (squared distance, index).
    pub fn neighbours(&self, z: &[f64; N_FEATURES], k: usize) -> Vec<(f64, usize)> {
        let tree = self.tree.as_ref().expect("build_tree was called");
        let Some(k) = NonZeroUsize::new(k.min(self.points.len())) else {
            return Vec::new();
        };
        tree.query(z)
            .nearest_n::<SquaredEuclidean<f64>>(k)
            .execute()
            .into_iter()
            .map(|n| (n.distance, n.item as usize))
            .collect()
    }

    /// CELLO's covariance for a frame with features `f` (raw, not standardised).
    pub fn predict(&self, f: &[f64; N_FEATURES]) -> DMatrix<f64> {
        let nb = self.neighbours(&self.standardise(f), self.k);
        kernel_estimate(&nb, &self.errors, self.bandwidth, self.prior_weight, &from_upper_triangle(&self.prior, self.p))
    }
}

/// (Σ_j w_j e_j e_jᵀ + w₀ C) / (Σ_j w_j + w₀), w_j = exp(−d_j² / 2h²), over
/// `neighbours` given as (squared distance d_j², index into `errors`).
pub fn kernel_estimate(
    neighbours: &[(f64, usize)],
    errors: &[Vec<f64>],
    h: f64,
    w0: f64,
    prior: &DMatrix<f64>,
) -> DMatrix<f64> {
    let mut sum = prior * w0;
    let mut weight = w0;
    for &(d2, j) in neighbours {
        let w = (-d2 / (2.0 * h * h)).exp();
        let e = DVector::from_row_slice(&errors[j]);
        sum += &e * e.transpose() * w;
        weight += w;
    }
    sum / weight
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_image_has_no_texture_and_no_entropy() {
        let f = features(&vec![0.3; 12 * 16], 12, 16);
        assert!((f[0] - 0.3).abs() < 1e-6);
        for k in 1..N_FEATURES {
            assert!(f[k].abs() < 1e-12, "{} = {}", FEATURE_NAMES[k], f[k]);
        }
    }

    #[test]
    fn stripes_and_checkerboard_by_hand() {
        // Vertical stripes two pixels wide: 0 0 1 1 0 0 1 1 … on an 8x8 frame.
        let (h, w) = (8, 8);
        let stripes: Vec<f32> = (0..h * w).map(|i| if (i % w / 2) % 2 == 0 { 0.0 } else { 1.0 }).collect();
        let f = features(&stripes, h, w);
        assert!((f[0] - 0.5).abs() < 1e-12 && (f[1] - 0.5).abs() < 1e-12 && (f[2] - 1.0).abs() < 1e-12);
        assert!((f[3] - 2f64.ln()).abs() < 1e-12, "two equal bins: ln 2");
        // Interior columns 1..7: every |gx| = ½ (each central difference spans one step), gy = 0.
        assert!((f[4] - 0.5).abs() < 1e-12 && f[5].abs() < 1e-12 && (f[6] - 1.0).abs() < 1e-12);
        assert!((f[7] - 1.0).abs() < 1e-12, "one direction only: coherence 1");
        assert!(f[8].abs() < 1e-12, "nothing constrains motion along the stripes");
        // Laplacian on the interior: ±1 at every column (a step up or down on one side).
        assert!((f[9] - 1.0).abs() < 1e-12, "{}", f[9]);

        // One-pixel checkerboard: central differences vanish, the Laplacian is ±4.
        let board: Vec<f32> = (0..h * w).map(|i| ((i / w + i % w) % 2) as f32).collect();
        let f = features(&board, h, w);
        assert!((f[0] - 0.5).abs() < 1e-12 && (f[3] - 2f64.ln()).abs() < 1e-12);
        assert!(f[4].abs() < 1e-12 && f[6].abs() < 1e-12 && f[7].abs() < 1e-12);
        assert!((f[9] - 16.0).abs() < 1e-12, "{}", f[9]);
    }

    fn cloud(n: usize, seed: u64) -> Vec<[f64; N_FEATURES]> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                std::array::from_fn(|_| {
                    s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    (s >> 11) as f64 / (1u64 << 53) as f64
                })
            })
            .collect()
    }

    #[test]
    fn kd_tree_neighbours_equal_brute_force_and_kernel_equals_direct_sum() {
        let train = cloud(500, 1);
        let errors: Vec<Vec<f64>> = train.iter().map(|f| vec![f[0] - 0.5, f[1] * f[2] - 0.2]).collect();
        let prior = DMatrix::from_row_slice(2, 2, &[0.1, 0.02, 0.02, 0.05]);
        let cello = Cello::fit(&train, &errors, &[], &[], &prior).unwrap();
        for q in cloud(20, 99) {
            let z = cello.standardise(&q);
            let tree: Vec<usize> = cello.neighbours(&z, 16).iter().map(|n| n.1).collect();
            let mut brute: Vec<(f64, usize)> = cello
                .points
                .iter()
                .enumerate()
                .map(|(j, p)| ((0..N_FEATURES).map(|d| (p[d] - z[d]).powi(2)).sum(), j))
                .collect();
            brute.sort_by(|a, b| a.0.total_cmp(&b.0));
            assert_eq!(tree, brute[..16].iter().map(|b| b.1).collect::<Vec<_>>());

            // The estimate as a direct weighted sum over the 16 brute-force neighbours.
            let (h, w0) = (cello.bandwidth, cello.prior_weight);
            let mut num = &prior * w0;
            let mut den = w0;
            for &(d2, j) in &brute[..cello.k.min(16)] {
                let w = (-d2 / (2.0 * h * h)).exp();
                let (a, b) = (errors[j][0], errors[j][1]);
                num += DMatrix::from_row_slice(2, 2, &[a * a, a * b, a * b, b * b]) * w;
                den += w;
            }
            let direct = num / den;
            assert!((cello.predict(&q) - direct).abs().max() < 1e-12);
        }
    }

    #[test]
    fn hyper_parameters_come_from_the_validation_split() {
        // Errors whose scale follows feature 0: the search must prefer local estimates over the prior.
        let train = cloud(800, 2);
        let valid = cloud(200, 3);
        let err = |f: &[f64; N_FEATURES], i: usize| {
            let s = 0.05 + f[0];
            vec![s * if i.is_multiple_of(2) { 1.0 } else { -1.0 }]
        };
        let te: Vec<Vec<f64>> = train.iter().enumerate().map(|(i, f)| err(f, i)).collect();
        let ve: Vec<Vec<f64>> = valid.iter().enumerate().map(|(i, f)| err(f, i)).collect();
        let c = te.iter().map(|e| e[0] * e[0]).sum::<f64>() / te.len() as f64;
        let cello = Cello::fit(&train, &te, &valid, &ve, &DMatrix::from_element(1, 1, c)).unwrap();
        assert_eq!(cello.search.len(), K_GRID.len() * H_GRID.len() * W0_GRID.len());
        let best = cello.validation_ll().unwrap();
        assert!(cello.search.iter().all(|s| s.3 <= best));
        let constant_ll = ve
            .iter()
            .map(|e| log_likelihood_and_mahalanobis(e, &DMatrix::from_element(1, 1, c)).unwrap().0)
            .sum::<f64>()
            / 200.0;
        assert!(best > constant_ll, "CELLO {best} should beat the constant {constant_ll} here");
    }
}
