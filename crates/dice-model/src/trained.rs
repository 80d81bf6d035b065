//! A trained covariance model: the network (or a deep ensemble of them) together
//! with what is needed to turn its output into covariances in the data's units
//! (the error scaling), saved as `model.json` (this metadata) beside `model.bpk`
//! (Burn's weights; member m ≥ 2 of an ensemble in `member-m/model.bpk`).
//!
//! An ensemble of M networks trained from different seeds predicts the moment-
//! matched Gaussian of its members' mixture: every member predicts a zero-mean
//! error, N(0, R_m), so the mixture (1/M) Σ N(0, R_m) has covariance
//! R = (1/M) Σ R_m, exactly. The arithmetic mean is the right rule: where the
//! members disagree it is dominated by the widest, so disagreement widens R
//! (a geometric or harmonic mean would let one over-confident member narrow it).
//! Monte-Carlo dropout (`mc_dropout_samples`) treats each dropout draw as a member.

pub use dice_core::layout::{member_dir, meta_path, weights_path};
use std::path::Path;

use burn::module::Module;
use burn::tensor::Device;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::ModelError;
use crate::inference::FastNet;
use crate::network::{DiceNet, NetworkConfig};
use dice_core::carry_over::{carry_over_matrix, unscale_carry_over};
use dice_core::covariance::{alpha_below_ceiling, alpha_to_cov, cov_to_alpha, n_params, unscale_alpha};

/// Version of the `model.json` format; a file with another version is refused.
pub const MODEL_FORMAT_VERSION: u32 = 1;

/// Largest |d_k| (scaled units) accepted from the network at prediction time: the
/// exponential stays finite and R stays positive definite in `f64`.
pub const LOG_VARIANCE_LIMIT: f64 = 60.0;

/// What `model.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelMeta {
    /// [`MODEL_FORMAT_VERSION`] at the time of writing.
    pub format_version: u32,
    /// The network's architecture.
    pub network: NetworkConfig,
    /// Dimension p of the errors.
    pub p: usize,
    /// Per-component scale s_k of the errors (their root mean square over the
    /// training set): the network works on e_k / s_k.
    pub error_scale: Vec<f64>,
    /// Members M of the deep ensemble (1: a single network, the paper).
    #[serde(default = "one")]
    pub ensemble: usize,
    /// Monte-Carlo dropout draws T per prediction (0: none, the paper); R is the mean
    /// of the T (times M) covariances, as for an ensemble.
    #[serde(default)]
    pub mc_dropout_samples: usize,
    /// The variance ceiling c_k per component, in the data's units: the largest
    /// squared error of the training data, above which R_kk is brought down by
    /// `variance_ceiling_map` (`null`: none, as for runs trained before it or with the
    /// config's `variance_ceiling: false`).
    #[serde(default)]
    pub variance_ceiling: Option<Vec<f64>>,
    /// How a variance above the ceiling comes down (`clip` for runs that stored a
    /// ceiling before the choice existed).
    #[serde(default)]
    pub variance_ceiling_map: CeilingMap,
    /// What the networks' R is the covariance of ([`Target`]; `error` for runs trained
    /// before the choice existed).
    #[serde(default)]
    pub target: Target,
    /// How the run's covariance of a frame is made from the networks' R, the odometry's
    /// bound B and robust shift δ ([`Combination`]; `dice`, the networks alone, for runs trained
    /// before the choice existed).
    #[serde(default)]
    pub method: Combination,
}

/// The method of a run: how its covariance of a frame is combined from the networks' R,
/// the odometry's bound B and robust shift δ, named as `dice eval` scores it:
/// what `dice predict`, `dice export` and Python's `Model.predict` give unless told
/// otherwise. For a run trained on e − δ ([`Target::ErrorLessShift`]) every method adds
/// the frame's δδᵀ, since its R is the covariance of the rest: E[eeᵀ | δ] = R + δδᵀ.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Combination {
    /// The networks' R (the paper).
    #[default]
    #[serde(rename = "dice")]
    Dice,
    /// ½(R + c·B): the bound, times the factor c fitted at training, as one more member
    /// of the ensemble with the weight of all its networks.
    #[serde(rename = "dice+cramer-rao")]
    DiceCramerRao,
    /// ½(R + c·B) + δδᵀ (c_rest for a run trained on e − δ).
    #[serde(rename = "dice+cramer-rao+shift")]
    DiceCramerRaoShift,
}

impl Combination {
    /// Every method, in the order of their names in [`Combination::parse`]'s error.
    pub const ALL: [Combination; 3] = [Combination::Dice, Combination::DiceCramerRao, Combination::DiceCramerRaoShift];

    /// Its name in model.json, in a config and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Combination::Dice => "dice",
            Combination::DiceCramerRao => "dice+cramer-rao",
            Combination::DiceCramerRaoShift => "dice+cramer-rao+shift",
        }
    }

    /// The method named `name`.
    pub fn parse(name: &str) -> Result<Self, String> {
        Self::ALL.into_iter().find(|m| m.name() == name.trim()).ok_or_else(|| {
            let names: Vec<&str> = Self::ALL.iter().map(|m| m.name()).collect();
            format!("unknown method `{name}`: expected {}", names.join(", "))
        })
    }

    /// Whether it mixes in each frame's bound B.
    pub fn uses_bound(self) -> bool {
        self != Combination::Dice
    }

    /// Whether it adds each frame's δδᵀ, for networks trained on `target`.
    pub fn uses_shift(self, target: Target) -> bool {
        self == Combination::DiceCramerRaoShift || target == Target::ErrorLessShift
    }

    /// Fails for a method that networks trained on `target` cannot give: the mixture
    /// without the shift of a run trained on e − δ would leave δδᵀ out.
    pub fn check_target(self, target: Target) -> Result<(), String> {
        if self == Combination::DiceCramerRao && target == Target::ErrorLessShift {
            return Err(format!(
                "method {}: the networks are trained on e − δ (target error_less_shift), whose mixture with the \
                 bound is {}",
                self.name(),
                Combination::DiceCramerRaoShift.name()
            ));
        }
        Ok(())
    }

    /// The method's covariance of a frame from the networks' `r`: ½(r + `scaled_bound`)
    /// where one is given (c·B, from [`Combination::uses_bound`]), plus δδᵀ where a `shift` δ is
    /// given (from [`Combination::uses_shift`]); the caller checks which the method takes.
    pub fn combine(r: DMatrix<f64>, scaled_bound: Option<&DMatrix<f64>>, shift: Option<&DVector<f64>>) -> DMatrix<f64> {
        let r = match scaled_bound {
            Some(b) => (r + b) * 0.5,
            None => r,
        };
        match shift {
            Some(d) => r + d * d.transpose(),
            None => r,
        }
    }
}

/// What a model's networks were trained to give the covariance of.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Target {
    /// The error e = z − z* of the measurement (the paper): R = Cov(e).
    #[default]
    Error,
    /// The rest of the error after the odometry's robust shift, e − δ with
    /// δ = z − z_robust (the data set's robust-shift.csv): R = Cov(e − δ), the second
    /// term of E[eeᵀ | δ] = δδᵀ + Cov(e − δ), so the covariance of e is R + δδᵀ and a
    /// frame's own shift is needed to use it.
    ErrorLessShift,
}

impl Target {
    /// Its name in model.json and in a config.
    pub fn name(self) -> &'static str {
        match self {
            Target::Error => "error",
            Target::ErrorLessShift => "error_less_shift",
        }
    }
}

/// How a predicted variance R_kk above its ceiling c_k is brought down, by the
/// congruence R' = D R D that keeps R's correlations
/// ([`dice_core::covariance::alpha_below_ceiling`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CeilingMap {
    /// R'_kk = c_k: every frame above the ceiling gets the same size.
    #[default]
    Clip,
    /// R'_kk = √(c_k R_kk): sizes above the ceiling keep their order, their ratios
    /// compressed to the square root.
    Sqrt,
}

impl CeilingMap {
    /// The exponent γ of R'_kk = c_k (R_kk / c_k)^γ above the ceiling.
    pub fn gamma(self) -> f64 {
        match self {
            CeilingMap::Clip => 0.0,
            CeilingMap::Sqrt => 0.5,
        }
    }

    /// Its name in model.json and in a config.
    pub fn name(self) -> &'static str {
        match self {
            CeilingMap::Clip => "clip",
            CeilingMap::Sqrt => "sqrt",
        }
    }
}

fn one() -> usize {
    1
}

impl ModelMeta {
    /// Metadata for a new model, checking the scale is usable.
    pub fn new(network: NetworkConfig, error_scale: Vec<f64>) -> Result<Self, ModelError> {
        network.validate().map_err(ModelError::Config)?;
        if error_scale.is_empty() || error_scale.len() > 6 {
            return Err(ModelError::Config(format!("p must be between 1 and 6, got {}", error_scale.len())));
        }
        if let Some(k) = error_scale.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(ModelError::Config(format!(
                "error component e{k} has scale {} (all its training errors are zero or not finite)",
                error_scale[k]
            )));
        }
        Ok(Self {
            format_version: MODEL_FORMAT_VERSION,
            p: error_scale.len(),
            network,
            error_scale,
            ensemble: 1,
            mc_dropout_samples: 0,
            variance_ceiling: None,
            variance_ceiling_map: CeilingMap::Clip,
            target: Target::Error,
            method: Combination::Dice,
        })
    }
}

/// What the network makes of a set of images.
#[derive(Clone, Debug)]
pub struct Prediction {
    /// Free parameters α per image, in the data's units.
    pub alpha: Vec<Vec<f64>>,
    /// The familiarity guard's features per image (empty unless asked for).
    pub features: Vec<Vec<f32>>,
    /// The carry-over A_i per image in the data's units, for a carry-over network
    /// ([`NetworkConfig::carry_over`]; the mean over an ensemble's members), else empty.
    pub carry_over: Vec<DMatrix<f64>>,
}

/// A network (or an ensemble) and its metadata, ready to predict.
#[derive(Debug)]
pub struct TrainedModel {
    /// Its metadata.
    pub meta: ModelMeta,
    /// The ensemble's networks, laid out for prediction on the CPU; the first
    /// also gives the familiarity guard's features.
    fast: Vec<FastNet>,
    /// The same networks as Burn modules on a device that is not the CPU (a GPU),
    /// which then predicts through Burn's forward pass; empty on the CPU.
    on_device: Vec<DiceNet>,
}

/// Whether `device` is one of the CPU backends, where [`FastNet`] predicts.
fn is_cpu(device: &Device) -> bool {
    let plain = device.clone().inner();
    matches!(plain.as_dispatch(), burn::backend::DispatchDevice::Flex(_))
        // ndarray's variant exists only in builds with its feature.
        || format!("{:?}", plain.as_dispatch()).starts_with("NdArray")
}

impl TrainedModel {
    /// Loads `model.json` and `model.bpk` from `dir` onto `device`.
    pub fn load(dir: &Path, device: &Device) -> Result<Self, ModelError> {
        let mp = meta_path(dir);
        let text = std::fs::read_to_string(&mp).map_err(|e| ModelError::Io(mp.clone(), e))?;
        let meta: ModelMeta =
            serde_json::from_str(&text).map_err(|e| ModelError::Corrupt(mp.clone(), e.to_string()))?;
        if meta.format_version != MODEL_FORMAT_VERSION {
            return Err(ModelError::Corrupt(
                mp,
                format!("format version {} (this dice reads version {MODEL_FORMAT_VERSION})", meta.format_version),
            ));
        }
        let (ensemble, mc, ceiling, map, target, method) = (
            meta.ensemble,
            meta.mc_dropout_samples,
            meta.variance_ceiling,
            meta.variance_ceiling_map,
            meta.target,
            meta.method,
        );
        let mut meta = ModelMeta::new(meta.network, meta.error_scale)
            .map_err(|e| ModelError::Corrupt(mp.clone(), e.to_string()))?;
        if ensemble == 0 {
            return Err(ModelError::Corrupt(mp, "ensemble must be at least 1".into()));
        }
        if let Some(c) = &ceiling
            && (c.len() != meta.p || c.iter().any(|v| !(v.is_finite() && *v > 0.0)))
        {
            return Err(ModelError::Corrupt(
                mp,
                format!("variance_ceiling must hold {} positive variances, got {c:?}", meta.p),
            ));
        }
        if let Err(m) = method.check_target(target) {
            return Err(ModelError::Corrupt(mp, m));
        }
        (meta.ensemble, meta.mc_dropout_samples, meta.variance_ceiling, meta.variance_ceiling_map) =
            (ensemble, mc, ceiling, map);
        (meta.target, meta.method) = (target, method);
        let members = (1..=ensemble)
            .map(|m| {
                let net = DiceNet::new(&meta.network, meta.p, device);
                load_weights(net, &weights_path(&member_dir(dir, m)))
            })
            .collect::<Result<Vec<_>, ModelError>>()?;
        let on_cpu = is_cpu(device);
        if !on_cpu && meta.mc_dropout_samples > 0 {
            return Err(ModelError::Prediction(
                "Monte-Carlo dropout predicts on the CPU backends only (--backend flex)".into(),
            ));
        }
        let mut model = Self::new(&members, meta);
        if !on_cpu {
            model.on_device = members.iter().map(|net| net.valid()).collect();
        }
        Ok(model)
    }

    /// A model of the networks `members` (one, or an ensemble) with `meta`, predicting on the CPU.
    pub fn new(members: &[DiceNet], meta: ModelMeta) -> Self {
        assert!(!members.is_empty(), "a model has at least one network");
        let fast = members.iter().map(|net| FastNet::from_net(net, &meta.network, meta.p)).collect();
        Self { meta, fast, on_device: Vec::new() }
    }

    /// Network `m` (1-based) of the ensemble on its own, as a one-network model.
    pub fn member(&self, m: usize) -> Option<Self> {
        let fast = self.fast.get(m.checked_sub(1)?)?.clone();
        let on_device = self.on_device.get(m - 1).cloned().into_iter().collect();
        let meta = ModelMeta { ensemble: 1, ..self.meta.clone() };
        Some(Self { meta, fast: vec![fast], on_device })
    }

    /// Each network of the ensemble as plain arrays, for export.
    pub fn export(&self) -> Vec<crate::inference::ExportedNet> {
        self.fast.iter().map(FastNet::export).collect()
    }

    /// Free parameters α, in the data's units, for `n` images stored row-major
    /// as `[n, height, width]` in `images`, evaluated `batch` at a time.
    pub fn predict_alpha(&self, images: &[f32], batch: usize) -> Result<Vec<Vec<f64>>, ModelError> {
        Ok(self.run(images, batch, false)?.alpha)
    }

    /// α as [`Self::predict_alpha`], with each image's familiarity features: the
    /// blocks of [`NetworkConfig::guard_feature_blocks`], concatenated.
    pub fn predict_with_features(&self, images: &[f32], batch: usize) -> Result<Prediction, ModelError> {
        self.run(images, batch, true)
    }

    /// α and the carry-over A_i (for a carry-over network) of each image, with the
    /// familiarity features where `keep_features`.
    pub fn run(&self, images: &[f32], batch: usize, keep_features: bool) -> Result<Prediction, ModelError> {
        let frame = self.meta.network.input_len();
        assert_eq!(images.len() % frame, 0, "images must be whole samples of {frame} values");
        let (p, q) = (self.meta.p, n_params(self.meta.p));
        let (nl, width) = (q - p, self.meta.network.n_outputs(p));
        let mut out = Prediction {
            alpha: Vec::with_capacity(images.len() / frame),
            features: Vec::new(),
            carry_over: Vec::new(),
        };
        for chunk in images.chunks(frame * batch.max(1)) {
            let n = chunk.len() / frame;
            let mc = (self.meta.mc_dropout_samples > 0)
                .then_some((self.meta.mc_dropout_samples, self.meta.network.dropout as f32));
            let mut alphas = Vec::new();
            if self.on_device.is_empty() {
                for (m, net) in self.fast.iter().enumerate() {
                    let (alpha, features) = net.forward_sampled(chunk, n, keep_features && m == 0, mc);
                    out.features.extend(features);
                    alphas.extend(alpha);
                }
            } else {
                for (m, net) in self.on_device.iter().enumerate() {
                    let (alpha, features) = burn_forward(net, &self.meta.network, chunk, n, keep_features && m == 0);
                    out.features.extend(features);
                    alphas.push(alpha);
                }
            }
            for i in 0..n {
                let mut members = Vec::with_capacity(alphas.len());
                let mut carry_over = DMatrix::zeros(p, p);
                for alpha in &alphas {
                    let row: Vec<f64> = alpha[i * width..(i + 1) * width].iter().map(|&v| v as f64).collect();
                    let (row, b) = row.split_at(q);
                    if let Some(k) = row
                        .iter()
                        .position(|v| !v.is_finite())
                        .or_else(|| row[nl..].iter().position(|v| v.abs() > LOG_VARIANCE_LIMIT).map(|k| k + nl))
                    {
                        return Err(ModelError::Prediction(format!(
                            "the network's output {k} for image {} is {} \
                             (outside what a covariance can be built from)",
                            out.alpha.len(),
                            row[k]
                        )));
                    }
                    if let Some(k) = b.iter().position(|v| !v.is_finite()) {
                        return Err(ModelError::Prediction(format!(
                            "the network's carry-over output {k} for image {} is {}",
                            out.alpha.len(),
                            b[k]
                        )));
                    }
                    members.push(unscale_alpha(row, &self.meta.error_scale));
                    if !b.is_empty() {
                        carry_over += unscale_carry_over(&carry_over_matrix(b, p), &self.meta.error_scale);
                    }
                }
                if self.meta.network.carry_over {
                    // The mean of contractions is one: ‖Σ A_m / M‖_∞ ≤ max ‖A_m‖_∞ < 1 (scaled units).
                    out.carry_over.push(carry_over / alphas.len() as f64);
                }
                let alpha = mixture_alpha(members, self.meta.p);
                out.alpha.push(match &self.meta.variance_ceiling {
                    Some(ceiling) => alpha_below_ceiling(&alpha, ceiling, self.meta.variance_ceiling_map.gamma()),
                    None => alpha,
                });
            }
        }
        Ok(out)
    }

    /// Covariances R = L D Lᵀ in the data's units for `images` (see [`Self::predict_alpha`]).
    pub fn predict_covariances(&self, images: &[f32], batch: usize) -> Result<Vec<DMatrix<f64>>, ModelError> {
        Ok(self.predict_alpha(images, batch)?.iter().map(|a| alpha_to_cov(a, self.meta.p)).collect())
    }
}

/// α (`[n, q]`, row-major) and, if `keep_features`, each image's familiarity
/// features (the channel means of each block, then the penultimate features, as
/// [`FastNet`] gives them) from Burn's forward pass on the network's own device.
fn burn_forward(
    net: &DiceNet,
    config: &NetworkConfig,
    images: &[f32],
    n: usize,
    keep_features: bool,
) -> (Vec<f32>, Vec<Vec<f32>>) {
    let device = net.parts().output.0.device();
    let shape = [n, config.input_frames, config.input_height, config.input_width];
    let x = burn::tensor::Tensor::<4>::from_data(burn::tensor::TensorData::new(images.to_vec(), shape), &device);
    let (features, means) = net.features_and_channel_means(x, keep_features);
    let host = |t: burn::tensor::Tensor<2>| t.into_data().convert::<f32>().try_to_vec::<f32>().expect("f32 values");
    let alpha = host(net.head(features.clone()));
    if !keep_features {
        return (alpha, Vec::new());
    }
    let blocks: Vec<(usize, Vec<f32>)> = means.into_iter().chain([features]).map(|t| (t.dims()[1], host(t))).collect();
    let per_image =
        (0..n).map(|i| blocks.iter().flat_map(|(width, v)| v[i * width..(i + 1) * width].iter().copied()).collect());
    (alpha, per_image.collect())
}

/// α of the members' (or dropout draws') mixture covariance R = (1/M) Σ R_m (the α
/// itself for one).
fn mixture_alpha(mut members: Vec<Vec<f64>>, p: usize) -> Vec<f64> {
    if members.len() == 1 {
        return members.pop().expect("one member");
    }
    let m = members.len() as f64;
    let mean = members.iter().map(|a| alpha_to_cov(a, p)).fold(DMatrix::zeros(p, p), |acc, r| acc + r) / m;
    cov_to_alpha(&mean).expect("a mean of positive definite matrices is positive definite")
}

/// Loads Burn weights from `path` into `net`, refusing a file that does not fit it.
pub fn load_weights(net: DiceNet, path: &Path) -> Result<DiceNet, ModelError> {
    if !path.exists() {
        return Err(ModelError::Io(
            path.to_path_buf(),
            std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        ));
    }
    net.try_load_file(path).map_err(|e| ModelError::Corrupt(path.to_path_buf(), format!("{e:?}")))
}

/// Saves the network's weights to `path` (a `.bpk` path). Burn's burnpack writer
/// writes a scratch file and renames it into place, so the write is atomic.
pub fn save_weights(net: &DiceNet, path: &Path) -> Result<(), ModelError> {
    net.clone().save_file(path).map_err(|e| ModelError::Io(path.to_path_buf(), std::io::Error::other(format!("{e:?}"))))
}

#[cfg(test)]
mod tests {
    use super::CeilingMap;

    #[test]
    fn a_ceiling_maps_name_is_the_one_model_json_and_configs_spell() {
        // name() writes the ONNX metadata; serde reads and writes model.json and configs.
        for map in [CeilingMap::Clip, CeilingMap::Sqrt] {
            assert_eq!(serde_json::to_string(&map).unwrap(), format!("\"{}\"", map.name()));
            assert_eq!(serde_json::from_str::<CeilingMap>(&format!("\"{}\"", map.name())).unwrap(), map);
        }
    }
}
