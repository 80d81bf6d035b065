//! The simulated light sensor of Sec. IV.
//!
//! - The map m ∈ [0, 1]^{k×k} (Sec. IV-A) is a sum of exponential (Gaussian-blob)
//!   and cosine terms,
//!   m̃(u, v) = Σ_j a_j exp(−‖(u, v) − c_j‖² / 2s_j²) + β cos(2πu/λ_u + φ_u) cos(2πv/λ_v + φ_v),
//!   rescaled to [0, 1]; it depends only on `map_seed`, so training and test sets
//!   drawn with different `seed`s share one world.
//! - A position x is drawn uniformly where the 48×64 patch around it fits in the map.
//! - The raw measurement ξ = h(x, m) (Eq. 16) is that patch, written as an 8-bit PNG.
//! - The noise model R = f(x, m) (Eq. 14): with b the mean brightness of the 9×9
//!   window at x and g the brightness gradient at x (central differences over ±8
//!   cells, per cell),
//!   σ₁ = 0.01 m · (0.4 + 6 exp(−4b)) · (1.6 + cos(3πb)) / 1.6,
//!   ρ = 0.2 + 0.8 exp(−|g| / 0.004), σ₂ = ρ σ₁, θ = atan2(g_v, g_u),
//!   R = Rot(θ) diag(σ₁², σ₂²) Rot(θ)ᵀ: dark cells are noisy, and the error
//!   stretches along the brightness gradient where there is one.
//! - The error e ~ N(0, R) (Eq. 15), written with the true covariance `cov_i_j`.

use std::path::Path;

use nalgebra::{Matrix2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::SimError;

/// Parameters of `dice simulate light`.
#[derive(Clone, Debug)]
pub struct LightConfig {
    /// Number of samples.
    pub n: usize,
    /// Seed of the positions and errors.
    pub seed: u64,
    /// Seed of the map (the world); keep it fixed across training and test sets.
    pub map_seed: u64,
    /// Side k of the square map, in cells (one cell is 1 cm).
    pub map_size: usize,
    /// Patch height (the paper's 48).
    pub height: usize,
    /// Patch width (the paper's 64).
    pub width: usize,
}

impl Default for LightConfig {
    fn default() -> Self {
        Self { n: 1000, seed: 0, map_seed: 7, map_size: 512, height: 48, width: 64 }
    }
}

/// The k×k brightness map, row-major, values in [0, 1].
pub fn brightness_map(k: usize, map_seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(map_seed);
    let kf = k as f64;
    let blobs: Vec<(f64, f64, f64, f64)> = (0..14)
        .map(|_| {
            let a = rng.random_range(-1.0..1.0);
            let cu = rng.random_range(0.0..kf);
            let cv = rng.random_range(0.0..kf);
            let s = rng.random_range(0.06..0.18) * kf;
            (a, cu, cv, s)
        })
        .collect();
    let (lu, lv) = (rng.random_range(0.2..0.5) * kf, rng.random_range(0.2..0.5) * kf);
    let (pu, pv) = (rng.random_range(0.0..6.3), rng.random_range(0.0..6.3));
    let mut m: Vec<f64> = (0..k * k)
        .map(|idx| {
            let (v, u) = ((idx / k) as f64, (idx % k) as f64);
            let blob: f64 = blobs
                .iter()
                .map(|&(a, cu, cv, s)| a * (-((u - cu).powi(2) + (v - cv).powi(2)) / (2.0 * s * s)).exp())
                .sum();
            let ripple =
                0.35 * (std::f64::consts::TAU * u / lu + pu).cos() * (std::f64::consts::TAU * v / lv + pv).cos();
            blob + ripple
        })
        .collect();
    let (lo, hi) = m.iter().fold((f64::MAX, f64::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    for v in &mut m {
        *v = (*v - lo) / (hi - lo);
    }
    m
}

/// R = f(x, m) of Eq. 14 at cell (row `r`, column `c`) of the k×k `map`; see the module docs.
pub fn noise_model(map: &[f64], k: usize, r: usize, c: usize) -> Matrix2<f64> {
    let at = |rr: usize, cc: usize| map[rr.min(k - 1) * k + cc.min(k - 1)];
    let mut b = 0.0;
    for dr in 0..9 {
        for dc in 0..9 {
            b += at((r + dr).saturating_sub(4), (c + dc).saturating_sub(4));
        }
    }
    b /= 81.0;
    let h = 8;
    let gu = (at(r, c + h) - at(r, c.saturating_sub(h))) / (2.0 * h as f64);
    let gv = (at(r + h, c) - at(r.saturating_sub(h), c)) / (2.0 * h as f64);
    let g = (gu * gu + gv * gv).sqrt();
    // Size: 1 cm in bright cells up to about 16 cm in dark ones, with a cosine wobble.
    let sigma_major = 0.01 * (0.4 + 6.0 * (-4.0 * b).exp()) * (1.6 + (3.0 * std::f64::consts::PI * b).cos()) / 1.6;
    let rho = 0.2 + 0.8 * (-g / 0.004).exp();
    let sigma_minor = rho * sigma_major;
    let theta = gv.atan2(gu);
    let rot = Matrix2::new(theta.cos(), -theta.sin(), theta.sin(), theta.cos());
    rot * Matrix2::new(sigma_major * sigma_major, 0.0, 0.0, sigma_minor * sigma_minor) * rot.transpose()
}

/// What a simulation wrote.
#[derive(Clone, Debug)]
pub struct LightSummary {
    /// Samples written.
    pub n: usize,
    /// Mean of tr(R) over the samples.
    pub mean_trace: f64,
}

/// Generates the data set into `out` (`labels.csv`, `frames/*.png`, `map.png`).
/// Refuses a directory that already holds a `labels.csv`.
pub fn simulate_light(cfg: &LightConfig, out: &Path) -> Result<LightSummary, SimError> {
    let k = cfg.map_size;
    if cfg.n == 0 {
        return Err(SimError::Invalid("--n must be at least 1".into()));
    }
    if k < cfg.height + 2 || k < cfg.width + 2 {
        return Err(SimError::Invalid(format!(
            "the map ({k} cells) must be larger than the {}x{} patch",
            cfg.height, cfg.width
        )));
    }
    crate::check_new_or_empty(out)?;
    let labels = out.join("labels.csv");
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |e| SimError::Io(p, e)
    };
    let frames_dir = out.join("frames");
    std::fs::create_dir_all(&frames_dir).map_err(io(&frames_dir))?;
    let map = brightness_map(k, cfg.map_seed);
    let map_png = out.join("map.png");
    image::GrayImage::from_fn(k as u32, k as u32, |x, y| {
        image::Luma([(map[y as usize * k + x as usize] * 255.0).round() as u8])
    })
    .save(&map_png)
    .map_err(|e| SimError::Io(map_png.clone(), std::io::Error::other(e)))?;

    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let (hh, hw) = (cfg.height / 2, cfg.width / 2);
    let mut csv = csv::Writer::from_writer(Vec::new());
    csv.write_record(["frame", "e0", "e1", "cov_0_0", "cov_0_1", "cov_1_1", "x", "y"]).expect("in memory");
    let mut trace_sum = 0.0;
    for i in 0..cfg.n {
        let r = rng.random_range(hh..k - (cfg.height - hh));
        let c = rng.random_range(hw..k - (cfg.width - hw));
        let cov = noise_model(&map, k, r, c);
        let l = cov.cholesky().expect("the noise model is positive definite").l();
        let z = Vector2::new(StandardNormal.sample(&mut rng), StandardNormal.sample(&mut rng));
        let e = l * z;
        trace_sum += cov.trace();
        let name = format!("frames/{i:06}.png");
        let path = out.join(&name);
        image::GrayImage::from_fn(cfg.width as u32, cfg.height as u32, |x, y| {
            let v = map[(r - hh + y as usize) * k + (c - hw + x as usize)];
            image::Luma([(v * 255.0).round() as u8])
        })
        .save(&path)
        .map_err(|e| SimError::Io(path.clone(), std::io::Error::other(e)))?;
        let f = |v: f64| format!("{v:e}");
        csv.write_record([
            name,
            f(e.x),
            f(e.y),
            f(cov[(0, 0)]),
            f(cov[(0, 1)]),
            f(cov[(1, 1)]),
            (c as f64 * 0.01).to_string(),
            (r as f64 * 0.01).to_string(),
        ])
        .expect("in memory");
    }
    let bytes = csv.into_inner().map_err(|e| SimError::Invalid(e.to_string()))?;
    dice_data::atomic::write_atomic(&labels, &bytes).map_err(io(&labels))?;
    Ok(LightSummary { n: cfg.n, mean_trace: trace_sum / cfg.n as f64 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_is_normalised_and_noise_varies_in_size_and_orientation() {
        let k = 256;
        let map = brightness_map(k, 7);
        assert!(map.iter().all(|v| (0.0..=1.0).contains(v)));
        let covs: Vec<Matrix2<f64>> = (20..236)
            .step_by(20)
            .flat_map(|r| (20..236).step_by(20).map(move |c| (r, c)))
            .map(|(r, c)| noise_model(&map, k, r, c))
            .collect();
        let traces: Vec<f64> = covs.iter().map(|c| c.trace()).collect();
        let (lo, hi) = traces.iter().fold((f64::MAX, 0.0_f64), |(lo, hi), &t| (lo.min(t), hi.max(t)));
        assert!(hi / lo > 10.0, "size should vary: {lo} … {hi}");
        let signs: Vec<bool> = covs.iter().map(|c| c[(0, 1)] > 0.0).collect();
        assert!(signs.iter().any(|&s| s) && signs.iter().any(|&s| !s), "orientation should vary");
        for c in &covs {
            assert!(c.cholesky().is_some());
        }
    }

    #[test]
    fn same_seed_same_data_and_existing_output_is_kept() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = LightConfig { n: 5, map_size: 128, ..Default::default() };
        simulate_light(&cfg, &dir.path().join("a")).unwrap();
        simulate_light(&cfg, &dir.path().join("b")).unwrap();
        let read = |d: &str| std::fs::read(dir.path().join(d).join("labels.csv")).unwrap();
        assert_eq!(read("a"), read("b"));
        assert!(simulate_light(&cfg, &dir.path().join("a")).is_err());
        assert_eq!(read("a"), read("b"));
    }
}
