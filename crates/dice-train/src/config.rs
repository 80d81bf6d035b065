//! The training config, a JSON file (`configs/paper.json` holds the paper's
//! hyper-parameters, Sec. V-C). Every field has a default; unknown fields are
//! refused so a misspelt option is not silently ignored. Flags on the command
//! line override the file.

use dice_core::FileError;
use dice_data::Dataset;
use std::path::{Path, PathBuf};

use dice_data::tum::CameraMount;
use dice_model::{CeilingMap, Combination, NetworkConfig, Target};
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

use crate::TrainError;

/// The optimiser and its parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum OptimizerConfig {
    /// Stochastic gradient descent, with (Nesterov) momentum as in the paper.
    Sgd {
        /// Step size (the paper: 1e-4).
        learning_rate: f64,
        /// Momentum (the paper: 0.9); 0 for none.
        #[serde(default = "default_momentum")]
        momentum: f64,
        /// Nesterov momentum (the paper: true).
        #[serde(default = "default_true")]
        nesterov: bool,
        /// L2 weight decay.
        #[serde(default)]
        weight_decay: f64,
    },
    /// Adam (Kingma and Ba).
    Adam {
        /// Step size.
        learning_rate: f64,
        /// First-moment decay.
        #[serde(default = "default_beta1")]
        beta1: f64,
        /// Second-moment decay.
        #[serde(default = "default_beta2")]
        beta2: f64,
        /// Denominator guard.
        #[serde(default = "default_epsilon")]
        epsilon: f64,
        /// L2 weight decay.
        #[serde(default)]
        weight_decay: f64,
    },
}

impl OptimizerConfig {
    /// Checks the optimiser's values, naming the field that is out of range.
    fn validate(&self) -> Result<(), String> {
        let in_unit = |name: &str, v: f64| {
            if (0.0..1.0).contains(&v) { Ok(()) } else { Err(format!("optimizer.{name} must be in [0, 1), got {v}")) }
        };
        let lr = self.learning_rate();
        if !(lr > 0.0 && lr.is_finite()) {
            return Err(format!("optimizer.learning_rate must be positive, got {lr}"));
        }
        let weight_decay = match *self {
            OptimizerConfig::Sgd { momentum, weight_decay, .. } => {
                in_unit("momentum", momentum)?;
                weight_decay
            }
            OptimizerConfig::Adam { beta1, beta2, epsilon, weight_decay, .. } => {
                in_unit("beta1", beta1)?;
                in_unit("beta2", beta2)?;
                if !(epsilon > 0.0 && epsilon.is_finite()) {
                    return Err(format!("optimizer.epsilon must be positive, got {epsilon}"));
                }
                weight_decay
            }
        };
        if !(weight_decay >= 0.0 && weight_decay.is_finite()) {
            return Err(format!("optimizer.weight_decay must be at least 0, got {weight_decay}"));
        }
        Ok(())
    }
}

fn default_momentum() -> f64 {
    0.9
}
fn default_true() -> bool {
    true
}
fn default_beta1() -> f64 {
    0.9
}
fn default_beta2() -> f64 {
    0.999
}
fn default_epsilon() -> f64 {
    1e-8
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        OptimizerConfig::Sgd { learning_rate: 1e-4, momentum: 0.9, nesterov: true, weight_decay: 0.0 }
    }
}

impl OptimizerConfig {
    /// The step size.
    pub fn learning_rate(&self) -> f64 {
        match self {
            OptimizerConfig::Sgd { learning_rate, .. } | OptimizerConfig::Adam { learning_rate, .. } => *learning_rate,
        }
    }

    /// Overrides the step size.
    pub fn set_learning_rate(&mut self, lr: f64) {
        match self {
            OptimizerConfig::Sgd { learning_rate, .. } | OptimizerConfig::Adam { learning_rate, .. } => {
                *learning_rate = lr
            }
        }
    }

    /// A fresh Burn optimiser; `clip_norm` clips each parameter tensor's gradient to that L2 norm.
    pub fn build(&self, clip_norm: Option<f64>) -> burn::optim::ModuleOptimizer {
        use burn::grad_clipping::GradientClippingConfig;
        use burn::optim::decay::WeightDecayConfig;
        use burn::optim::momentum::MomentumConfig;
        let decay = |w: f64| (w > 0.0).then(|| WeightDecayConfig::new(w as f32));
        let clip = clip_norm.map(|c| GradientClippingConfig::Norm(c as f32));
        match *self {
            OptimizerConfig::Sgd { momentum, nesterov, weight_decay, .. } => burn::optim::SgdConfig::new()
                // Burn's dampening defaults to 0.1; the paper's (PyTorch's) Nesterov SGD has none.
                .with_momentum((momentum > 0.0).then_some(MomentumConfig { momentum, dampening: 0.0, nesterov }))
                .with_weight_decay(decay(weight_decay))
                .with_gradient_clipping(clip)
                .init(),
            OptimizerConfig::Adam { beta1, beta2, epsilon, weight_decay, .. } => burn::optim::AdamConfig::new()
                .with_beta_1(beta1 as f32)
                .with_beta_2(beta2 as f32)
                .with_epsilon(epsilon as f32)
                .with_weight_decay(decay(weight_decay))
                .with_grad_clipping(clip)
                .init(),
        }
    }
}

/// Which frames each member of an ensemble holds back for early stopping and the
/// choice of its best epoch.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ValidationSplit {
    /// One split, drawn with `seed`, for every member.
    #[default]
    Shared,
    /// Member m draws its own with its seed (seed + m − 1), so that every block the
    /// first member holds back trains the others: a rare kind of frame that falls
    /// in few blocks (a stretch of blank floor) is not lost to the whole ensemble
    /// when one of them lands in the validation split. The calibration and the
    /// familiarity guard still use the first member's split, on part of which the
    /// other members trained. Members 2… decode their split while they train, so
    /// memory holds the decoded frames twice meanwhile.
    PerMember,
}

/// How the step size changes over a run: a factor on the optimiser's
/// `learning_rate` at each mini-batch, a function of the step's place in the
/// whole run only, so a resumed run takes the uninterrupted run's steps (the
/// run's `epochs` is its length: resuming with another `--epochs` reshapes
/// the steps still to come).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum LearningRateSchedule {
    /// `learning_rate` throughout (the paper).
    #[default]
    Constant,
    /// Cosine annealing (Loshchilov and Hutter, ICLR 2017, without restarts):
    /// η_t = η·(f + (1 − f)·½(1 + cos πt)), t running from 0 at the first
    /// mini-batch to 1 at the last of the last epoch, so the last steps, which
    /// pick the final and best models, are small and the epoch-to-epoch noise
    /// of the validation NLL settles.
    Cosine {
        /// f: the last step's share of `learning_rate`.
        #[serde(default = "default_final_fraction")]
        final_fraction: f64,
    },
}

fn default_final_fraction() -> f64 {
    0.01
}

impl LearningRateSchedule {
    /// The factor on `learning_rate` at `step` (0-based) of `steps` in the run.
    pub fn factor(&self, step: usize, steps: usize) -> f64 {
        match *self {
            LearningRateSchedule::Constant => 1.0,
            LearningRateSchedule::Cosine { final_fraction } => {
                let t = if steps > 1 { step.min(steps - 1) as f64 / (steps - 1) as f64 } else { 0.0 };
                final_fraction + (1.0 - final_fraction) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())
            }
        }
    }

    fn validate(&self) -> Result<(), String> {
        match *self {
            LearningRateSchedule::Cosine { final_fraction } if !(final_fraction > 0.0 && final_fraction <= 1.0) => {
                Err(format!("learning_rate_schedule.final_fraction must be in (0, 1], got {final_fraction}"))
            }
            _ => Ok(()),
        }
    }
}

/// The sign of each error component (±1) under a mirror of the image, for the
/// mirrors that map the sensor onto itself. For the planar visual odometry of
/// Sec. V, whose errors (Δx, Δy, Δθ) are in the image's axes, mirroring left to
/// right negates Δx and Δθ: `"horizontal": [-1, 1, -1]`, `"vertical": [1, -1, -1]`.
/// A visual odometry's config says `"mirror": "mount"` instead, and training derives
/// the signs from the data's camera mount ([`MirrorSigns::for_mount`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MirrorSigns {
    /// Left–right mirror (the image's columns reversed).
    #[serde(default)]
    pub horizontal: Option<Vec<f64>>,
    /// Top–bottom mirror (the image's rows reversed).
    #[serde(default)]
    pub vertical: Option<Vec<f64>>,
    /// The signs are derived from the camera mount at training (the config's `"mount"`);
    /// a run's config.json keeps the signs derived beside it.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub from_mount: bool,
}

impl MirrorSigns {
    /// The mirrors of a camera mounted as `mount`, and the signs of its p = 3 planar or
    /// p = 6 full errors under each. Mirroring the image reverses a camera axis, the
    /// reflection F = diag(−1, 1, 1) (columns reversed) or diag(1, −1, 1) (rows
    /// reversed): the mirrored image is the camera's view of the mirrored world, whose
    /// motions are the conjugates F T F, translations F t and rotation vectors
    /// det(F) F ω = −F ω. The 6-DoF errors are in the camera's axes, so their signs are
    /// (diag F, −diag F); the planar ones in the ground axes (forward, left, up), where
    /// the reflection is G = M F Mᵀ (M the mount's ground-from-camera rotation), so
    /// (G₀₀, G₁₁, −G₂₂). A mirror is kept only where it keeps the world's up: a forward
    /// camera's top–bottom mirror puts the floor above the horizon, which its sensor never
    /// sees, so it has the left–right mirror alone; a downward camera has both.
    pub fn for_mount(mount: CameraMount, p: usize) -> Result<Self, String> {
        let m = mount.ground_from_camera();
        let up = m.row(2).transpose(); // the world's up in camera axes
        let signs = |axis: usize| -> Option<Vec<f64>> {
            let mut f = Matrix3::identity();
            f[(axis, axis)] = -1.0;
            if (f * up - up).norm() > 1e-12 {
                return None;
            }
            let g = m * f * m.transpose();
            Some(match p {
                3 => vec![g[(0, 0)], g[(1, 1)], -g[(2, 2)]],
                _ => (0..3).map(|k| f[(k, k)]).chain((0..3).map(|k| -f[(k, k)])).collect(),
            })
        };
        if p != 3 && p != 6 {
            return Err(format!(
                "mirror \"mount\" derives the signs of a visual odometry's planar (p = 3) or 6-DoF (p = 6) \
                 errors, and these errors have {p} components: give the signs"
            ));
        }
        Ok(Self { horizontal: signs(0), vertical: signs(1), from_mount: true })
    }

    fn lists(&self) -> [(&'static str, Option<&Vec<f64>>); 2] {
        [("horizontal", self.horizontal.as_ref()), ("vertical", self.vertical.as_ref())]
    }

    /// Fails unless every sign is ±1.
    pub fn validate(&self) -> Result<(), String> {
        for (name, signs) in self.lists() {
            if let Some(s) = signs
                && s.iter().any(|&v| v != 1.0 && v != -1.0)
            {
                return Err(format!("mirror.{name} must hold only 1 and -1, got {s:?}"));
            }
        }
        Ok(())
    }

    /// Fails unless each list has one sign per error component.
    pub fn check_dimension(&self, p: usize) -> Result<(), String> {
        for (name, signs) in self.lists() {
            if let Some(s) = signs
                && s.len() != p
            {
                return Err(format!("mirror.{name} has {} signs but the errors have {p} components", s.len()));
            }
        }
        Ok(())
    }
}

/// How the familiarity guard summarises the training set (`familiarity.json`,
/// see `dice_model::familiarity`); the guard itself is applied at prediction
/// time, with `--guard`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GuardConfig {
    /// k: the novelty d is the mean distance to this many nearest training frames.
    pub neighbours: usize,
    /// τ is this quantile of d over the validation split.
    pub quantile: f64,
    /// At most this many training frames are kept as references (evenly spread).
    pub reference_frames: usize,
}

impl Default for GuardConfig {
    fn default() -> Self {
        Self { neighbours: 5, quantile: 0.99, reference_frames: 4096 }
    }
}

/// The training loss.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Loss {
    /// The Gaussian negative log-likelihood of Eq. 13 (the paper).
    #[default]
    Nll,
    /// β-NLL (Seitzer et al., ICLR 2022): each sample's NLL weighted by the
    /// stop-gradient |R|^{β/p}, so that the samples predicted to be noisy (the rare,
    /// badly measured ones) weigh more in the fit than under Eq. 13
    /// ([`dice_model::ldl::beta_nll_loss`]).
    BetaNll {
        /// β in [0, 1]: 0 is Eq. 13.
        beta: f64,
    },
    /// The NLL of a multivariate Student-t whose covariance is R, for heavy-tailed
    /// errors (odometry failures): a sample far out in R's Mahalanobis distance pulls R
    /// up less than under Eq. 13, which it becomes as ν → ∞
    /// ([`dice_model::ldl::student_t_nll_loss`]).
    StudentT {
        /// Degrees of freedom ν > 2 (the covariance exists).
        nu: f64,
    },
}

/// Everything `dice train` needs besides the data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// The training dataset (overridden by `--data`), relative to the working directory.
    pub data: Option<PathBuf>,
    /// The architecture.
    pub network: NetworkConfig,
    /// The optimiser.
    pub optimizer: OptimizerConfig,
    /// How the optimiser's step size changes over the epochs.
    pub learning_rate_schedule: LearningRateSchedule,
    /// The loss minimised (validation, early stopping and the best model always use Eq. 13's NLL).
    pub loss: Loss,
    /// Mini-batch size (the paper: 500).
    pub batch_size: usize,
    /// Number of passes over the training set.
    pub epochs: usize,
    /// Stop when the validation NLL has not improved for this many epochs; `null` never stops early.
    pub patience: Option<usize>,
    /// Fraction of the data held back for validation (early stopping and the best model).
    pub validation_fraction: f64,
    /// The validation split is drawn in blocks of this many consecutive samples
    /// (1: a plain random split). On a sequence, use tens of frames: neighbouring
    /// frames are near copies, and a random split would validate on copies of
    /// training frames.
    pub validation_block: usize,
    /// Whether the members of an ensemble share one validation split or each
    /// holds back its own ([`ValidationSplit`]).
    pub validation_split: ValidationSplit,
    /// Mirror augmentation (`null`: none): how each error component changes sign
    /// when the image is mirrored, for each mirror that leaves the sensor's
    /// error statistics the same; `"mount"`: derived at training from the data's
    /// camera mount ([`MirrorSigns::for_mount`]).
    #[serde(deserialize_with = "mirror_choice")]
    pub mirror: Option<MirrorSigns>,
    /// Seed of the split, the initial weights, the batch order and dropout.
    pub seed: u64,
    /// Clip each parameter tensor's gradient to this L2 norm; `null`: no clipping (the paper).
    pub gradient_clip_norm: Option<f64>,
    /// The familiarity guard's summary of the training set.
    pub guard: GuardConfig,
    /// Members M of a deep ensemble (Lakshminarayanan et al., NeurIPS 2017): M
    /// networks trained in turn with seeds seed, seed + 1, … (on one split, or each
    /// on its own: `validation_split`),
    /// predicting the mean of their covariances (1: one network, the paper).
    pub ensemble: usize,
    /// Monte-Carlo dropout at prediction time (Gal and Ghahramani, 2016): this many
    /// draws of the dropout mask per frame, R the mean of their covariances (0: none).
    pub mc_dropout_samples: usize,
    /// Bring down each variance of the predicted R above the largest squared error the
    /// training data (both splits) holds in that component, c_k (stored in model.json),
    /// by R' = D R D, which keeps R's correlations: `"sqrt"` to √(c_k R_kk), which keeps
    /// the order of the sizes above the ceiling (configs/vo.json's, adopted on the
    /// tuning loops: experiments/vo-sim/results/tuning-variance-compression.md); `"clip"` (or `true`) to
    /// c_k, which on fresh tuning loops cost the loop closure more than it gained
    /// (experiments/vo-sim/results/tuning-ceiling-fresh.md); `false` or `null` (the default, the paper):
    /// the networks' R as they are.
    #[serde(deserialize_with = "ceiling_choice")]
    pub variance_ceiling: Option<CeilingMap>,
    /// What the networks learn the covariance of: `"error"` (the default, the paper), or
    /// `"error_less_shift"`, the rest e − δ after the odometry's robust shift δ (the data
    /// set's robust-shift.csv), whose covariance R gives E[eeᵀ | δ] = R + δδᵀ: the occluder's
    /// error is then carried by δδᵀ alone, not counted again in R ([`Target`]). The
    /// constant, CELLO and the Cramér–Rao factor c stay fitted on e; the factor of the
    /// rest, c_rest, is fitted beside it, over both splits (cramer-rao-rest.json).
    pub target: Target,
    /// The run's method, stored in model.json ([`Combination`]): how `predict`, `export`
    /// and Python combine the networks' R with the odometry's bound B and robust shift δ
    /// of a frame unless told otherwise, and the row `eval` and `trajectory` add beside
    /// `dice`: `"dice"` (the default, the paper: R alone), `"dice+cramer-rao"` (½(R + c·B))
    /// or `"dice+cramer-rao+shift"` (½(R + c·B) + δδᵀ). A method with the bound needs the
    /// training data's cramer-rao.csv (c is fitted on it), one with the shift its
    /// robust-shift.csv.
    pub method: Combination,
}

/// `mirror` as a config writes it: `null`, the signs, or `"mount"`.
fn mirror_choice<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<MirrorSigns>, D::Error> {
    use serde_json::Value;
    match Value::deserialize(d)? {
        Value::Null => Ok(None),
        Value::String(s) if s == "mount" => Ok(Some(MirrorSigns { from_mount: true, ..MirrorSigns::default() })),
        Value::String(s) => Err(serde::de::Error::custom(format!(
            "mirror must be \"mount\" or {{\"horizontal\": [...], \"vertical\": [...]}}, got \"{s}\""
        ))),
        other => MirrorSigns::deserialize(other).map(Some).map_err(serde::de::Error::custom),
    }
}

/// `variance_ceiling` as a config writes it: `false` or `null`, `true` (the clip, as
/// configs wrote it before there was a choice of map), or a map's name.
fn ceiling_choice<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<CeilingMap>, D::Error> {
    use serde_json::Value;
    match Value::deserialize(d)? {
        Value::Null | Value::Bool(false) => Ok(None),
        Value::Bool(true) => Ok(Some(CeilingMap::Clip)),
        other => CeilingMap::deserialize(other.clone()).map(Some).map_err(|_| {
            serde::de::Error::custom(format!("variance_ceiling must be false, \"sqrt\" or \"clip\", got {other}"))
        }),
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            data: None,
            network: NetworkConfig::default(),
            optimizer: OptimizerConfig::default(),
            learning_rate_schedule: LearningRateSchedule::Constant,
            loss: Loss::Nll,
            batch_size: 500,
            epochs: 100,
            patience: None,
            validation_fraction: 0.1,
            validation_block: 1,
            validation_split: ValidationSplit::Shared,
            mirror: None,
            seed: 0,
            gradient_clip_norm: None,
            guard: GuardConfig::default(),
            ensemble: 1,
            mc_dropout_samples: 0,
            variance_ceiling: None,
            target: Target::Error,
            method: Combination::Dice,
        }
    }
}

impl TrainConfig {
    /// Reads and checks a config file.
    pub fn load(path: &Path) -> Result<Self, TrainError> {
        let text = dice_core::read_regular_to_string(path).map_err(TrainError::File)?;
        let cfg: Self = serde_json::from_str(&text)
            .map_err(|e| TrainError::File(FileError::File(path.to_path_buf(), e.to_string())))?;
        cfg.validate().map_err(|m| TrainError::File(FileError::File(path.to_path_buf(), m)))?;
        Ok(cfg)
    }

    /// The config of ensemble member `m` (1-based): the seed of its weights, batch
    /// order, dropout and mirrors is seed + m − 1; the split stays the run's.
    pub fn for_member(&self, m: usize) -> Self {
        Self { seed: self.seed.wrapping_add(m as u64 - 1), ..self.clone() }
    }

    /// The (training, validation) indices of member `m` (1-based) among `data`'s
    /// samples: the split drawn with `seed`, or with the member's own seed under
    /// [`ValidationSplit::PerMember`].
    pub fn member_split(&self, m: usize, data: &Dataset) -> (Vec<usize>, Vec<usize>) {
        let seed = match self.validation_split {
            ValidationSplit::Shared => self.seed,
            ValidationSplit::PerMember => self.for_member(m).seed,
        };
        dice_data::split::train_validation_split(data.len(), self.validation_fraction, seed, self.validation_block)
    }

    /// Checks the values make sense, naming the field that does not.
    pub fn validate(&self) -> Result<(), String> {
        self.network.validate().map_err(|m| format!("network: {m}"))?;
        if self.batch_size == 0 {
            return Err("batch_size must be at least 1".into());
        }
        if !(0.0..1.0).contains(&self.validation_fraction) {
            return Err(format!("validation_fraction must be in [0, 1), got {}", self.validation_fraction));
        }
        if let Loss::BetaNll { beta } = self.loss
            && !(0.0..=1.0).contains(&beta)
        {
            return Err(format!("loss.beta must be in [0, 1], got {beta}"));
        }
        if let Loss::StudentT { nu } = self.loss
            && !(nu > 2.0 && nu.is_finite())
        {
            return Err(format!("loss.nu must be a finite number above 2 (the covariance exists), got {nu}"));
        }
        if self.validation_block == 0 {
            return Err("validation_block must be at least 1".into());
        }
        if let Some(m) = &self.mirror {
            m.validate()?;
        }
        if let Some(c) = self.gradient_clip_norm
            && !(c > 0.0 && c.is_finite())
        {
            return Err(format!("gradient_clip_norm must be positive, got {c}"));
        }
        if self.ensemble == 0 {
            return Err("ensemble must be at least 1".into());
        }
        if self.mc_dropout_samples > 0 && self.network.dropout == 0.0 {
            return Err("mc_dropout_samples needs network.dropout above 0".into());
        }
        let g = &self.guard;
        if g.neighbours == 0 || g.reference_frames < g.neighbours {
            return Err(format!(
                "guard: neighbours must be at least 1 and at most reference_frames, got {} and {}",
                g.neighbours, g.reference_frames
            ));
        }
        if !(g.quantile > 0.0 && g.quantile <= 1.0) {
            return Err(format!("guard.quantile must be in (0, 1], got {}", g.quantile));
        }
        if self.epochs == 0 {
            return Err("epochs must be at least 1".into());
        }
        self.optimizer.validate()?;
        self.learning_rate_schedule.validate()?;
        self.method.check_target(self.target)?;
        if self.network.carry_over && (self.method != Combination::Dice || self.target != Target::Error) {
            return Err(format!(
                "network.carry_over: the sequence model learns the errors themselves by the method dice \
                 (target error, method dice), not target {} with method {}",
                self.target.name(),
                self.method.name()
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers() {
        let cfg: TrainConfig = serde_json::from_str("{}").unwrap();
        assert_eq!(cfg.batch_size, 500);
        assert_eq!(cfg.network.conv_channels, vec![32, 32]);
        assert_eq!(
            cfg.optimizer,
            OptimizerConfig::Sgd { learning_rate: 1e-4, momentum: 0.9, nesterov: true, weight_decay: 0.0 }
        );
    }

    #[test]
    fn unknown_fields_are_refused() {
        assert!(serde_json::from_str::<TrainConfig>(r#"{"epoch": 3}"#).is_err());
        assert!(serde_json::from_str::<TrainConfig>(r#"{"network": {"hiden": 3}}"#).is_err());
        let adam: TrainConfig =
            serde_json::from_str(r#"{"optimizer": {"kind": "adam", "learning_rate": 0.001}}"#).unwrap();
        assert!(matches!(adam.optimizer, OptimizerConfig::Adam { beta2, .. } if beta2 == 0.999));
    }

    #[test]
    fn epistemic_settings_are_checked() {
        let parse = |text: &str| serde_json::from_str::<TrainConfig>(text).unwrap().validate();
        assert!(parse(r#"{"ensemble": 3, "mc_dropout_samples": 20}"#).is_ok());
        assert!(parse(r#"{"ensemble": 0}"#).unwrap_err().contains("ensemble"));
        let err = parse(r#"{"network": {"dropout": 0.0}, "mc_dropout_samples": 20}"#).unwrap_err();
        assert!(err.contains("mc_dropout_samples") && err.contains("dropout"), "{err}");
        assert!(parse(r#"{"guard": {"quantile": 1.5}}"#).unwrap_err().contains("guard.quantile"));
        assert!(parse(r#"{"guard": {"neighbours": 10, "reference_frames": 5}}"#).unwrap_err().contains("neighbours"));
        // Member m trains with seed + m − 1.
        let cfg: TrainConfig = serde_json::from_str(r#"{"seed": 7}"#).unwrap();
        assert_eq!((cfg.for_member(1).seed, cfg.for_member(3).seed), (7, 9));
    }

    #[test]
    fn cosine_schedule_falls_from_one_to_the_final_fraction() {
        let cosine: TrainConfig =
            serde_json::from_str(r#"{"learning_rate_schedule": {"kind": "cosine", "final_fraction": 0.1}}"#).unwrap();
        let s = cosine.learning_rate_schedule;
        // Closed forms at t = 0, ¼, ½, 1 (steps 0, 25, 50, 100 of 101): f + (1 − f)(1 + cos πt)/2.
        let expected = [(0, 1.0), (25, 0.1 + 0.9 * (1.0 + 0.5f64.sqrt()) / 2.0), (50, 0.55), (100, 0.1)];
        for (step, want) in expected {
            assert!((s.factor(step, 101) - want).abs() < 1e-12, "step {step}: {} against {want}", s.factor(step, 101));
        }
        assert!((1..101).all(|k| s.factor(k, 101) < s.factor(k - 1, 101)), "not decreasing");
        assert_eq!(LearningRateSchedule::Constant.factor(70, 101), 1.0);
        assert_eq!(TrainConfig::default().learning_rate_schedule, LearningRateSchedule::Constant);
        let bad = serde_json::from_str::<TrainConfig>(
            r#"{"learning_rate_schedule": {"kind": "cosine", "final_fraction": 0}}"#,
        )
        .unwrap();
        assert!(bad.validate().unwrap_err().contains("final_fraction"));
    }

    #[test]
    fn the_variance_ceiling_reads_a_map_or_a_flag() {
        let parse = |text: &str| serde_json::from_str::<TrainConfig>(text).map(|c| c.variance_ceiling);
        assert_eq!(parse("{}").unwrap(), None);
        assert_eq!(parse(r#"{"variance_ceiling": false}"#).unwrap(), None);
        assert_eq!(parse(r#"{"variance_ceiling": null}"#).unwrap(), None);
        assert_eq!(parse(r#"{"variance_ceiling": true}"#).unwrap(), Some(CeilingMap::Clip));
        assert_eq!(parse(r#"{"variance_ceiling": "sqrt"}"#).unwrap(), Some(CeilingMap::Sqrt));
        let err = parse(r#"{"variance_ceiling": "log"}"#).unwrap_err().to_string();
        assert!(err.contains("variance_ceiling must be false, \"sqrt\" or \"clip\", got \"log\""), "{err}");
    }

    #[test]
    fn mirror_signs_from_the_mount_are_those_of_the_mirrored_world() {
        use nalgebra::{Rotation3, Vector3};
        // The simulator's downward camera: the signs its study typed by hand.
        let vo = TrainConfig::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/vo.json"));
        let typed = vo.unwrap().mirror.unwrap();
        let down = MirrorSigns::for_mount(CameraMount::Down, 3).unwrap();
        assert_eq!((&down.horizontal, &down.vertical), (&typed.horizontal, &typed.vertical));
        // A forward camera: the left–right mirror negates left and yaw (the issue's
        // [1, −1, −1]); the top–bottom one would put the floor overhead and is not kept.
        let forward = MirrorSigns::for_mount(CameraMount::Forward, 3).unwrap();
        assert_eq!((forward.horizontal, forward.vertical), (Some(vec![1.0, -1.0, -1.0]), None));
        // Independently: a planar motion (x, y, ψ) in ground axes, as the camera's motion
        // Mᵀ T M, mirrored in the camera's axes (F T F) and read back in ground axes.
        let (x, y, psi) = (0.3, -0.2, 0.25);
        for mount in [CameraMount::Down, CameraMount::Forward] {
            let m = mount.ground_from_camera();
            let signs = MirrorSigns::for_mount(mount, 3).unwrap();
            for (axis, kept) in [(0, &signs.horizontal), (1, &signs.vertical)] {
                let mut f = Matrix3::identity();
                f[(axis, axis)] = -1.0;
                let g = m * f * m.transpose();
                let Some(kept) = kept else {
                    assert_eq!(g[(2, 2)], -1.0, "{mount:?}: a mirror is dropped only where it turns up down");
                    continue;
                };
                let r = *Rotation3::from_axis_angle(&Vector3::z_axis(), psi).matrix();
                let (r_cam, t_cam) = (m.transpose() * r * m, m.transpose() * Vector3::new(x, y, 0.0));
                let (r_mirror, t_mirror) = (f * r_cam * f, f * t_cam);
                let (r_g, t_g) = (m * r_mirror * m.transpose(), m * t_mirror);
                let got = [t_g.x, t_g.y, r_g[(1, 0)].atan2(r_g[(0, 0)])];
                for (k, (got, want)) in got.iter().zip([x, y, psi]).enumerate() {
                    assert!(
                        (got - kept[k] * want).abs() < 1e-12,
                        "{mount:?} axis {axis} e{k}: {got} vs {}",
                        kept[k] * want
                    );
                }
            }
        }
        // 6-DoF errors (t_est − t_gt, log(R_gtᵀ R_est)) in the camera's axes, of a motion and
        // its estimate, against those of the mirrored motions.
        let signs = MirrorSigns::for_mount(CameraMount::Down, 6).unwrap();
        let (r_gt, r_est) = (
            Rotation3::from_scaled_axis(Vector3::new(0.1, -0.2, 0.3)),
            Rotation3::from_scaled_axis(Vector3::new(0.12, -0.17, 0.33)),
        );
        let (t_gt, t_est) = (Vector3::new(0.5, 0.1, -0.2), Vector3::new(0.52, 0.07, -0.19));
        let error = |r_gt: Rotation3<f64>, r_est: Rotation3<f64>, t_gt: Vector3<f64>, t_est: Vector3<f64>| {
            let w = (r_gt.inverse() * r_est).scaled_axis();
            let d = t_est - t_gt;
            [d.x, d.y, d.z, w.x, w.y, w.z]
        };
        let e = error(r_gt, r_est, t_gt, t_est);
        for (axis, kept) in [(0, signs.horizontal.unwrap()), (1, signs.vertical.unwrap())] {
            let mut f = Matrix3::identity();
            f[(axis, axis)] = -1.0;
            let mirror = |r: Rotation3<f64>| Rotation3::from_matrix_unchecked(f * r.matrix() * f);
            let mirrored = error(mirror(r_gt), mirror(r_est), f * t_gt, f * t_est);
            for k in 0..6 {
                assert!(
                    (mirrored[k] - kept[k] * e[k]).abs() < 1e-12,
                    "axis {axis} e{k}: {} vs {}",
                    mirrored[k],
                    kept[k] * e[k]
                );
            }
        }
        assert_eq!(MirrorSigns::for_mount(CameraMount::Forward, 6).unwrap().vertical, None);
        assert!(MirrorSigns::for_mount(CameraMount::Down, 2).unwrap_err().contains("these errors have 2 components"));
        // The config's word for it, and what is refused.
        let cfg: TrainConfig = serde_json::from_str(r#"{"mirror": "mount"}"#).unwrap();
        assert!(cfg.mirror.unwrap().from_mount);
        let err = serde_json::from_str::<TrainConfig>(r#"{"mirror": "flip"}"#).unwrap_err().to_string();
        assert!(err.contains("mirror must be \"mount\" or"), "{err}");
    }

    #[test]
    fn bundled_configs_load() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        let paper = TrainConfig::load(&dir.join("paper.json")).unwrap();
        // Sec. V-C: 48x64 input, two 5x5x32 conv blocks, FC 256, dropout 0.5,
        // SGD with Nesterov momentum 0.9, learning rate 1e-4, mini-batch 500, 6000 epochs.
        assert_eq!(paper.network, NetworkConfig::default());
        assert_eq!(paper.optimizer, OptimizerConfig::default());
        assert_eq!((paper.batch_size, paper.epochs), (500, 6000));
        TrainConfig::load(&dir.join("light.json")).unwrap();
        // configs/vo-rest.json is configs/vo.json with the networks trained on e − δ and the headline's method.
        let (vo, rest) =
            (TrainConfig::load(&dir.join("vo.json")).unwrap(), TrainConfig::load(&dir.join("vo-rest.json")).unwrap());
        assert_eq!((vo.target, rest.target), (Target::Error, Target::ErrorLessShift));
        assert_eq!(rest.method, Combination::DiceCramerRaoShift, "the headline's method");
        assert_eq!(TrainConfig { target: Target::Error, method: Combination::Dice, ..rest }, vo);
        // configs/vo-seq.json is configs/vo.json with the sequence model's carry-over head, and nothing else.
        let seq = TrainConfig::load(&dir.join("vo-seq.json")).unwrap();
        assert!(seq.network.carry_over && !vo.network.carry_over);
        let mut network = seq.network.clone();
        network.carry_over = false;
        assert_eq!(TrainConfig { network, ..seq }, vo);
        // It refuses the methods the sequence model does not have.
        let refused =
            TrainConfig { method: Combination::DiceCramerRao, ..TrainConfig::load(&dir.join("vo-seq.json")).unwrap() };
        assert!(refused.validate().unwrap_err().contains("carry_over"), "{:?}", refused.validate());
    }
}
