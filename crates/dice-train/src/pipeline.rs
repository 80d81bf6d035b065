//! What `dice train`, `dice fine-tune` and `dice train --resume` do, as library
//! calls: [`train`], [`fine_tune`] and [`resume`].
//!
//! A run is prepared from its data set once: the deterministic split, the
//! error scaling s_k = sqrt(mean e_k²) over the training errors (so the network
//! learns S⁻¹ R S⁻¹ with S = diag(s)), the constant covariance C = (1/N) Σ e eᵀ
//! of the training split, and CELLO fitted on the training split with its
//! hyper-parameters chosen on the validation split. The networks learn the
//! covariance of the config's target: the errors e, or the rest e − δ after
//! each frame's robust shift (`Target::ErrorLessShift`), whose scaling, starting
//! covariance and ceiling are then those of e − δ while the baselines stay
//! fitted on e. Then each ensemble member is trained (from the constant
//! covariance, or from a pre-trained run's weights), and the whole model is
//! calibrated (the scale c maximising the held-out LL of c·R, per method) and
//! summarised for the familiarity guard.
//!
//! Progress is reported through a [`Progress`] callback; nothing here prints.

use dice_core::FileError;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::batcher::TensorBatcher;
use burn::tensor::Device;
use dice_core::carry_over::{MAX_START_NORM, carry_over_matrix, carry_over_params, row_sum_norm, unscale_carry_over};
use dice_core::covariance::{alpha_to_cov, cov_to_alpha};
use dice_data::Dataset;
use dice_data::run::file_digest;
use dice_data::split::FrameSelection;
use dice_data::tum::{CameraMount, MotionError, ReadOptions};
use dice_eval::baseline::{ConstantBaseline, CramerRaoScale, fit_scale};
use dice_eval::cello::{Cello, N_FEATURES};
use dice_eval::sequence::{CONSTANT_AR1_FILE, ConstantAr1, stationary_covariance};
use dice_model::trained::{load_weights, member_dir, weights_path};
use dice_model::{DiceNet, Familiarity, ModelMeta, Target, TrainedModel};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::fit::{Event, FitData};
use crate::predictor::{
    CRAMER_RAO_FILE, CRAMER_RAO_REST_SCALE, CRAMER_RAO_SCALE, Calibration, DEFAULT_BATCH, ROBUST_SHIFT_FILE,
    check_dimension, file_covariances, frame_features, load_cello, robust_shifts,
};
use crate::run::{TrainState, load_checkpoint};
use crate::{GuardConfig, MirrorSigns, TrainConfig, TrainError, ValidationSplit};
use dice_data::run::RunDir;

/// What training reports as it goes.
pub enum Progress<'a> {
    /// `frames` frames are being decoded.
    Decoding {
        /// How many.
        frames: usize,
    },
    /// The frames are decoded.
    Decoded,
    /// CELLO was fitted; its hyper-parameters were chosen on `split`.
    CelloFitted {
        /// The fitted model.
        cello: &'a Cello,
        /// `validation`, or `training` when there is no validation split.
        split: &'a str,
    },
    /// Training begins on `samples` samples, `validation` of them held back.
    Starting {
        /// All samples.
        samples: usize,
        /// Those held back for validation.
        validation: usize,
        /// Where they were read from.
        source: &'a Path,
    },
    /// A stopped run goes on.
    Resuming {
        /// Its directory.
        run: &'a Path,
    },
    /// An ensemble member starts (from scratch, `resumed_after` = None) or resumes.
    Member {
        /// 1-based.
        member: usize,
        /// Members in all.
        of: usize,
        /// Its seed.
        seed: u64,
        /// The epochs it had done, when it resumes.
        resumed_after: Option<usize>,
    },
    /// An event of the training loop of the current member.
    Fit(Event<'a>),
}

/// How one ensemble member's training ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MemberOutcome {
    /// Epochs done.
    pub epochs: usize,
    /// The lowest validation NLL (per sample, nats).
    pub best_nll: f64,
    /// The epoch that reached it.
    pub best_epoch: usize,
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum TrainOutcome {
    /// Every member trained; the run holds a model.
    Trained {
        /// The run directory.
        run: PathBuf,
        /// Each member's outcome, in order.
        members: Vec<MemberOutcome>,
    },
    /// No epoch was run (`--epochs 0`): the member's directory holds no model.
    NoEpoch {
        /// That member's directory.
        member: PathBuf,
    },
}

/// How a run's data set was read, kept in `run.json` so `--resume` rebuilds
/// exactly the same data.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(crate) struct RunInfo {
    /// Full 6-DoF errors of a TUM sequence (else planar).
    pub full_motion: bool,
    /// TUM association's largest time difference, seconds.
    pub max_time_difference: f64,
    /// The TUM estimate file, when not found in the sequence.
    pub estimate: Option<PathBuf>,
    /// The run this one was fine-tuned from.
    pub fine_tuned_from: Option<PathBuf>,
    /// SHA-256 of the labels file the run was trained on (labels.csv, or a TUM
    /// sequence's rgb.txt), which `--resume` checks; absent in runs made before it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data_sha256: Option<String>,
    /// SHA-256 of the labels as read (each sample's frame and previous frame paths and
    /// its errors, whatever files they came from: a TUM sequence's ground truth and
    /// estimate too), which `--resume` checks; absent in runs made before it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub labels_sha256: Option<String>,
    /// SHA-256 of the decoded frames the network trains on, which `--resume` checks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames_sha256: Option<String>,
    /// The camera mount the labels were taken for (`forward`, `down`): `--camera-mount`,
    /// or a sequence's own default as resolved; absent for a labels.csv read without the flag.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_mount: Option<CameraMount>,
    /// `--frames A..B` as given: the part of the data set trained on; absent: all of it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames: Option<FrameSelection>,
    /// SHA-256 of each per-frame file beside the labels that training read (the bounds
    /// cramer-rao.csv, the shifts robust-shift.csv), which `--resume` checks.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub side_files_sha256: std::collections::BTreeMap<String, String>,
}

impl RunInfo {
    /// The record of data read with `read`.
    pub fn new(read: &ReadOptions, fine_tuned_from: Option<PathBuf>) -> Self {
        Self {
            full_motion: read.motion == MotionError::Full,
            max_time_difference: read.max_difference,
            estimate: read.estimate.clone(),
            fine_tuned_from,
            data_sha256: None,
            labels_sha256: None,
            frames_sha256: None,
            camera_mount: read.mount,
            frames: read.frames.clone(),
            side_files_sha256: Default::default(),
        }
    }

    /// How to read the data again.
    pub fn read_options(&self) -> ReadOptions {
        ReadOptions {
            max_difference: self.max_time_difference,
            motion: if self.full_motion { MotionError::Full } else { MotionError::Planar },
            estimate: self.estimate.clone(),
            mount: self.camera_mount,
            frames: self.frames.clone(),
        }
    }
}

/// Changes a resumed run may take: neither changes the data or the batches.
#[derive(Clone, Copy, Debug, Default)]
pub struct ResumeOverrides {
    /// A new last epoch.
    pub epochs: Option<usize>,
    /// A new step size.
    pub learning_rate: Option<f64>,
}

/// The callback training reports to.
pub type Observer<'o> = &'o mut dyn FnMut(Progress<'_>);

/// What a new run is made from.
#[derive(Clone, Copy)]
pub struct Job<'a> {
    /// The training config; its `data` names where `data` was read from (for `--resume`).
    pub config: &'a TrainConfig,
    /// The data set.
    pub data: &'a Dataset,
    /// How the data set was read (kept in `run.json`).
    pub read: &'a ReadOptions,
    /// The new run directory.
    pub out: &'a Path,
}

/// Trains `job.config` on `job.data` into the new run directory `job.out`.
pub fn train(job: Job, device: &Device, observe: Observer) -> Result<TrainOutcome, TrainError> {
    let Job { config: cfg, data, read, out } = job;
    let net = network_data(cfg.target, data)?;
    let (train_idx, _) = cfg.member_split(1, &net);
    let meta = ModelMeta::new(cfg.network.clone(), error_scale(&net, &train_idx))
        .map_err(|e| FileError::File(data.source.clone(), format!("training on it: {e}")))?;
    start_run(cfg, data, &net, meta, out, RunInfo::new(read, None), None, device, observe)
}

/// `path` with every link and `..` resolved ([`dice_core::atomic::resolved`]).
fn resolved(path: &Path) -> Result<std::path::PathBuf, TrainError> {
    dice_core::atomic::resolved(path).map_err(|e| TrainError::File(FileError::Io(path.to_path_buf(), e)))
}

/// Trains on `job.data` from the weights of the run `pretrained` into the new run
/// `job.out`: the pre-trained run fixes the architecture and the error scaling, and
/// stays untouched.
pub fn fine_tune(pretrained: &Path, job: Job, device: &Device, observe: Observer) -> Result<TrainOutcome, TrainError> {
    let Job { config: cfg, data, read, out } = job;
    let old = RunDir::open(pretrained)?;
    let model = TrainedModel::load(&old.path, device)?;
    check_dimension(data, model.meta.p, &old.path)?;
    let old_real = resolved(&old.path)?;
    if resolved(out)?.starts_with(&old_real) {
        return Err(TrainError::Mismatch(format!(
            "--out {} lies inside --model {}: fine-tuning leaves the pre-trained run untouched, \
             so the new run goes elsewhere",
            out.display(),
            old.path.display()
        )));
    }
    if cfg.target != model.meta.target {
        return Err(TrainError::Mismatch(format!(
            "the config's target is {} but the model in {} was trained on {}: fine-tuning keeps what the \
             networks give the covariance of",
            cfg.target.name(),
            old.path.display(),
            model.meta.target.name()
        )));
    }
    if cfg.network.carry_over != model.meta.network.carry_over {
        return Err(TrainError::Mismatch(format!(
            "the config's network.carry_over is {} but the model in {} was trained with {}: fine-tuning keeps \
             the pre-trained network, whose output layer is that model's",
            cfg.network.carry_over,
            old.path.display(),
            model.meta.network.carry_over
        )));
    }
    let cfg = TrainConfig { network: model.meta.network.clone(), ..cfg.clone() };
    cfg.validate()
        .map_err(|m| TrainError::Mismatch(format!("the config with {}'s network: {m}", old.path.display())))?;
    let info = RunInfo::new(read, Some(old_real));
    let net = network_data(cfg.target, data)?;
    start_run(&cfg, data, &net, model.meta.clone(), out, info, Some(&old.path), device, observe)
}

/// Goes on with the stopped run `dir` from its checkpoints.
pub fn resume(
    dir: &Path,
    overrides: ResumeOverrides,
    device: &Device,
    observe: Observer,
) -> Result<TrainOutcome, TrainError> {
    let run = RunDir { path: dir.to_path_buf() };
    if !run.file("checkpoint.json").exists() {
        return Err(TrainError::File(FileError::File(
            dir.to_path_buf(),
            "no checkpoint.json: not a run directory, or no epoch finished before it stopped".into(),
        )));
    }
    let _lock = run.lock()?;
    let mut cfg: TrainConfig = run.read_json("config.json")?;
    if let Some(e) = overrides.epochs {
        cfg.epochs = e;
    }
    if let Some(lr) = overrides.learning_rate {
        cfg.optimizer.set_learning_rate(lr);
    }
    // The overrides are checked as a first `train` checks its config, before anything is written.
    cfg.validate().map_err(|m| TrainError::File(FileError::File(dir.to_path_buf(), format!("--resume: {m}"))))?;
    let info: RunInfo = run.read_json("run.json")?;
    let meta: ModelMeta = run.read_json("model.json")?;
    let Some(source) = cfg.data.as_deref() else {
        return Err(TrainError::File(FileError::File(run.file("config.json"), "config.json names no data".into())));
    };
    let data = dice_data::dataset::read_dataset(source, &info.read_options())?;
    check_unchanged_since_start(&run, &info, &data)?;
    if data.p != meta.p {
        return Err(TrainError::File(FileError::File(
            data.source.clone(),
            format!("now has {}-dimensional errors; the run was trained on {}", data.p, meta.p),
        )));
    }
    let net = network_data(meta.target, &data)?;
    let prep = prepare(&cfg, &data, &net, &meta, device, observe)?;
    check_inputs_unchanged(&info, &prep.inputs, &data)?;
    if overrides.epochs.is_some() || overrides.learning_rate.is_some() {
        run.write_json("config.json", &cfg)?;
    }
    observe(Progress::Resuming { run: dir });
    train_members(&prep, (&data, &net), &cfg, &meta, &run, info.fine_tuned_from.as_deref(), device, observe)
}

/// Refuses a resume whose `config.json` was edited since the run began (its checksum is
/// not the one `manifest.json` records) or whose labels file changed (run.json's digest):
/// the run would go on from weights trained on other data or another config.
fn check_unchanged_since_start(run: &RunDir, info: &RunInfo, data: &Dataset) -> Result<(), TrainError> {
    let config = run.file("config.json");
    if !run.manifest()?.accepts("config.json", &file_digest(&config)?) {
        return Err(TrainError::File(FileError::File(
            config,
            "was edited since the run began (manifest.json records another checksum); resume changes only \
             --epochs and --learning-rate: start a new run, or fine-tune from this one, for other changes"
                .into(),
        )));
    }
    if let Some(sha) = &info.data_sha256
        && file_digest(&data.source)?.0 != *sha
    {
        return Err(TrainError::File(FileError::File(
            data.source.clone(),
            "changed since the run began (run.json records another checksum): resuming would train on \
             other data; start a new run, or fine-tune from this one"
                .into(),
        )));
    }
    let now = side_file_digests(data)?;
    for (name, sha) in &info.side_files_sha256 {
        if now.get(name) != Some(sha) {
            return Err(TrainError::File(FileError::File(
                data.root.join(name),
                format!(
                    "{} since the run began (run.json records its checksum): resuming would train on other data; \
                     start a new run, or fine-tune from this one",
                    if now.contains_key(name) { "changed" } else { "was removed" }
                ),
            )));
        }
    }
    Ok(())
}

/// The SHA-256 of each per-frame file beside `data`'s labels that training reads
/// (cramer-rao.csv, robust-shift.csv), by name, for those that exist.
fn side_file_digests(data: &Dataset) -> Result<std::collections::BTreeMap<String, String>, TrainError> {
    let mut digests = std::collections::BTreeMap::new();
    for name in [CRAMER_RAO_FILE, ROBUST_SHIFT_FILE] {
        let path = data.root.join(name);
        if path.is_file() {
            digests.insert(name.to_string(), file_digest(&path)?.0);
        }
    }
    Ok(digests)
}

/// Refuses a resume whose labels as read, or whose decoded frames, differ from what the
/// run began on (run.json's digests; runs made before them are not checked).
fn check_inputs_unchanged(info: &RunInfo, now: &InputDigests, data: &Dataset) -> Result<(), TrainError> {
    let changed = |what: &str| {
        TrainError::File(FileError::File(
            data.source.clone(),
            format!(
                "{what} changed since the run began (run.json records another checksum): resuming would \
                 train on other data; start a new run, or fine-tune from this one"
            ),
        ))
    };
    if info.labels_sha256.as_ref().is_some_and(|sha| *sha != now.labels) {
        // A sequence's labels come from its frame list and both trajectories, not the
        // frame list (`data.source`) alone: a changed poses.txt must not blame times.txt.
        let sequence = data.source.file_name().is_some_and(|n| n != "labels.csv");
        return Err(changed(if sequence {
            "the labels of this sequence (frame paths or errors, from its frame list, ground truth, estimate or \
             camera transform)"
        } else {
            "the labels read from it (frame paths or errors)"
        }));
    }
    if info.frames_sha256.as_ref().is_some_and(|sha| *sha != now.frames) {
        return Err(changed("the frames it names (their decoded pixels)"));
    }
    Ok(())
}

/// SHA-256 digests of what training read: the labels and the decoded frames.
struct InputDigests {
    labels: String,
    frames: String,
}

/// Adds one split's labels and decoded frames to the digests' hashers.
fn digest_split(labels: &mut Sha256, frames: &mut Sha256, data: &Dataset, idx: &[usize], images: &[f32]) {
    for &i in idx {
        let sample = &data.samples[i];
        for path in [Some(&sample.frame), sample.previous.as_ref()] {
            let bytes = path.map_or(&b""[..], |p| p.as_os_str().as_encoded_bytes());
            labels.update((bytes.len() as u64).to_le_bytes());
            labels.update(bytes);
        }
        sample.error.iter().for_each(|e| labels.update(e.to_le_bytes()));
    }
    for chunk in images.chunks(16 * 1024) {
        let bytes: Vec<u8> = chunk.iter().flat_map(|v| v.to_le_bytes()).collect();
        frames.update(&bytes);
    }
}

/// s_k = sqrt(mean e_k²) over the training errors, computed as
/// m·sqrt(mean (e_k/m)²) with m = max |e_k| so that it neither overflows nor underflows.
fn error_scale(data: &Dataset, train: &[usize]) -> Vec<f64> {
    (0..data.p)
        .map(|k| {
            let m = train.iter().map(|&i| data.samples[i].error[k].abs()).fold(0.0, f64::max);
            if m == 0.0 {
                return 0.0;
            }
            m * (train.iter().map(|&i| (data.samples[i].error[k] / m).powi(2)).sum::<f64>() / train.len() as f64).sqrt()
        })
        .collect()
}

/// The mirror signs of `data`'s camera mount ([`MirrorSigns::for_mount`]), for a config's
/// `"mirror": "mount"`.
fn mirror_for_mount(data: &Dataset) -> Result<MirrorSigns, TrainError> {
    let refuse = |m: String| TrainError::File(FileError::File(data.source.clone(), m));
    let mount = data.mount.ok_or_else(|| {
        refuse(
            "the config's mirror \"mount\" derives the signs from the camera mount, which this data set does \
             not record (a labels.csv): give --camera-mount, or the signs"
                .into(),
        )
    })?;
    MirrorSigns::for_mount(mount, data.p).map_err(|m| refuse(format!("the config's {m}")))
}

/// Fails, before anything is trained, unless `data` holds what the config's method
/// combines: the bounds its factor c is fitted on, the shifts it adds.
fn check_method_inputs(cfg: &TrainConfig, data: &Dataset) -> Result<(), TrainError> {
    let method = cfg.method;
    let needed = [(method.uses_bound(), CRAMER_RAO_FILE), (method.uses_shift(cfg.target), ROBUST_SHIFT_FILE)];
    for (_, file) in needed.into_iter().filter(|(uses, _)| *uses) {
        if !data.root.join(file).is_file() {
            return Err(TrainError::Mismatch(format!(
                "the config's method is {} but {} has no {file} beside its labels: the method combines \
                 what it holds (`dice simulate vo` writes it; experiments/real/README.md says how to write it \
                 from your own odometry)",
                method.name(),
                data.source.display()
            )));
        }
    }
    Ok(())
}

/// What the networks learn the covariance of, per sample ([`Target`]): `data` itself, or a
/// copy whose errors are the rest e − δ after each frame's robust shift (its true
/// covariances, of e, dropped).
fn network_data(target: Target, data: &Dataset) -> Result<Cow<'_, Dataset>, TrainError> {
    match target {
        Target::Error => Ok(Cow::Borrowed(data)),
        Target::ErrorLessShift => {
            let mut rest = data.clone();
            for (sample, shift) in rest.samples.iter_mut().zip(robust_shifts(data)?) {
                sample.error.iter_mut().zip(shift.iter()).for_each(|(e, d)| *e -= d);
                sample.true_cov = None;
            }
            Ok(Cow::Owned(rest))
        }
    }
}

/// What the baselines are fitted or tuned on, per split; the split's frames
/// themselves live only in its batcher (one copy of the data set in memory).
#[derive(Clone)]
struct Split {
    errors: Vec<Vec<f64>>,
    /// What the networks learn the covariance of (`errors`, or e − δ: [`network_data`]).
    targets: Vec<Vec<f64>>,
    cello_features: Vec<[f64; N_FEATURES]>,
    truth: Option<Vec<DMatrix<f64>>>,
    /// For a carry-over network, each sample's predecessor's target (none where a run starts).
    previous: Option<Vec<Option<Vec<f64>>>>,
}

/// Everything a run needs from its data.
struct Prepared {
    /// The tensors the network trains on.
    fit: FitData,
    /// The constant covariance of the training split.
    constant: ConstantBaseline,
    /// That of the networks' targets, which each network starts from (`constant` for [`Target::Error`]).
    start: ConstantBaseline,
    /// For a carry-over network, the training split's constant carry-over model within the
    /// network's bound ([`carry_over_start`]), which each network starts from instead (none
    /// where it could not be fitted: A = 0, R = `start`).
    start_carry_over: Option<ConstantAr1>,
    /// The training split (CELLO's neighbours).
    train: Split,
    /// Its samples' indices in the data set.
    train_indices: Vec<usize>,
    /// The validation split (CELLO's search and the scale fit), or the training
    /// split again when there is no validation split.
    holdout: Split,
    /// Which split `holdout` is.
    holdout_name: &'static str,
    /// Digests of the labels and frames read, in split order.
    inputs: InputDigests,
}

impl Prepared {
    /// The frames of the holdout split.
    fn holdout_frames(&self) -> &TensorBatcher {
        self.fit.valid.as_ref().unwrap_or(&self.fit.train)
    }
}

/// Frames handed at a time from a batcher to a prediction (bounds the copies).
const FRAME_CHUNK: usize = 4096;

/// `each` applied to the frames of `set` at `indices`, [`FRAME_CHUNK`] at a time, results in order.
fn over_frames<T>(
    set: &TensorBatcher,
    indices: &[usize],
    mut each: impl FnMut(&[f32]) -> Result<Vec<T>, TrainError>,
) -> Result<Vec<T>, TrainError> {
    let mut out = Vec::with_capacity(indices.len());
    for chunk in indices.chunks(FRAME_CHUNK) {
        out.extend(each(&set.frames(chunk))?);
    }
    Ok(out)
}

/// The constant carry-over model (issue 47) of the training split's errors in the data
/// set's order, each paired with the one before where its motion starts at that one's
/// frame; `None` where the split has too few such pairs to fit it.
fn fit_constant_ar1(data: &Dataset, train: &[usize]) -> Option<ConstantAr1> {
    let (errors, preds) = training_pairs(data, train);
    ConstantAr1::fit(&errors, &preds).ok()
}

/// The training split's errors in the data set's order and each one's predecessor among them.
fn training_pairs(data: &Dataset, train: &[usize]) -> (Vec<DVector<f64>>, Vec<Option<usize>>) {
    let mut idx = train.to_vec();
    idx.sort_unstable();
    let errors: Vec<DVector<f64>> = idx.iter().map(|&i| DVector::from_vec(data.samples[i].error.clone())).collect();
    (errors, data.subset(&idx).predecessors())
}

/// A carry-over network's start: the training split's constant+ar1 where its A is within
/// the network's bound in the scaled units (‖S⁻¹ A S‖_∞ ≤ [`MAX_START_NORM`]); else A
/// scaled down to that bound and Q refitted to the training pairs for it, so that the
/// start is the best constant model the network can represent with that A.
fn carry_over_start(data: &Dataset, train: &[usize], scale: &[f64]) -> Option<ConstantAr1> {
    let ar1 = fit_constant_ar1(data, train)?;
    let a_scaled = DMatrix::from_fn(ar1.p, ar1.p, |i, j| ar1.a()[(i, j)] * scale[j] / scale[i]);
    if row_sum_norm(&a_scaled) <= MAX_START_NORM {
        return Some(ar1);
    }
    let bounded = unscale_carry_over(&carry_over_matrix(&carry_over_params(&a_scaled), ar1.p), scale);
    let (errors, preds) = training_pairs(data, train);
    ConstantAr1::with_carry_over(&errors, &preds, bounded).ok()
}

/// The split, decoded frames and scaled errors of a run (the first member's split),
/// on `device`.
fn prepare(
    cfg: &TrainConfig,
    data: &Dataset,
    net: &Dataset,
    meta: &ModelMeta,
    device: &Device,
    observe: Observer,
) -> Result<Prepared, TrainError> {
    let (train_idx, valid_idx) = cfg.member_split(1, data);
    let constant_of = |set: &Dataset| {
        ConstantBaseline::fit(&train_idx.iter().map(|&i| set.samples[i].error.clone()).collect::<Vec<_>>()).map_err(
            |e| TrainError::File(FileError::File(data.source.clone(), format!("fitting the constant covariance: {e}"))),
        )
    };
    let constant = constant_of(data)?;
    // The networks' targets are the errors themselves unless the run learns e − δ.
    let start = if meta.target == Target::Error { constant.clone() } else { constant_of(net)? };
    let start_carry_over = if meta.network.carry_over {
        if !data.predecessors().iter().any(Option::is_some) {
            return Err(TrainError::Mismatch(format!(
                "{}: network.carry_over learns how an error carries over to the next sample, and no sample's \
                 motion starts at the frame the one before it ends at (labels.csv's `previous` column, its rows \
                 in the order of the recording)",
                data.source.display()
            )));
        }
        carry_over_start(data, &train_idx, &meta.error_scale)
    } else {
        None
    };
    let (fit, train, valid, inputs) = decode_split((data, net), meta, &train_idx, &valid_idx, device, observe)?;
    let (holdout, holdout_name) = if fit.valid.is_some() { (valid, "validation") } else { (train.clone(), "training") };
    Ok(Prepared {
        fit,
        constant,
        start,
        start_carry_over,
        train,
        train_indices: train_idx,
        holdout,
        holdout_name,
        inputs,
    })
}

/// The tensors of the split (`train_idx`, `valid_idx`) of `data` (its errors, the networks'
/// targets: those of `net`) and both splits' errors, targets and CELLO features, and the
/// digests of what was read. Each split is decoded straight into the buffer its batcher
/// keeps, so one call holds the data set once, as the prepared tensors.
fn decode_split(
    (data, net): (&Dataset, &Dataset),
    meta: &ModelMeta,
    train_idx: &[usize],
    valid_idx: &[usize],
    device: &Device,
    observe: Observer,
) -> Result<(FitData, Split, Split, InputDigests), TrainError> {
    let (c, h, w) = (meta.network.input_frames, meta.network.input_height, meta.network.input_width);
    let scale = &meta.error_scale;
    observe(Progress::Decoding { frames: data.len() });
    let (mut labels, mut frames) = (Sha256::new(), Sha256::new());
    // The sequence model's inputs: each sample's predecessor in the data set's order (its
    // error is known, like its frames, whichever split holds it).
    let predecessors = meta.network.carry_over.then(|| data.predecessors());
    let mut split = |idx: &[usize]| -> Result<(Split, TensorBatcher), TrainError> {
        let images = dice_data::frames::load_frames(&data.subset(idx), c, h, w)?;
        digest_split(&mut labels, &mut frames, data, idx, &images);
        let split = Split {
            errors: idx.iter().map(|&i| data.samples[i].error.clone()).collect(),
            targets: idx.iter().map(|&i| net.samples[i].error.clone()).collect(),
            cello_features: frame_features(&images, c, h, w),
            truth: net.has_true_cov().then(|| idx.iter().map(|&i| net.samples[i].true_cov.clone().unwrap()).collect()),
            previous: predecessors
                .as_ref()
                .map(|preds| idx.iter().map(|&i| preds[i].map(|j| net.samples[j].error.clone())).collect()),
        };
        let scaled = |e: &[f64]| e.iter().zip(scale).map(|(e, s)| (e / s) as f32).collect::<Vec<_>>();
        let errors = split.targets.iter().flat_map(|e| scaled(e)).collect();
        let previous = split.previous.as_ref().map(|previous| {
            previous.iter().flat_map(|prev| prev.as_deref().map_or(vec![0.0; data.p], scaled)).collect()
        });
        Ok((split, TensorBatcher::new(images, [c, h, w], (errors, previous), data.p, device)))
    };
    let (train, train_frames) = split(train_idx)?;
    let (valid, valid_frames) = split(valid_idx)?;
    observe(Progress::Decoded);
    // Validation's true covariances in scaled units: S⁻¹ R* S⁻¹.
    let s_inv = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(data.p, scale.iter().map(|s| 1.0 / s)));
    let has_valid = !valid_idx.is_empty();
    let fit = FitData {
        train: train_frames,
        valid: has_valid.then_some(valid_frames),
        // (A carry-over network's R is the covariance of e_i given e_{i−1}, not the truth's R*.)
        valid_true_cov: valid
            .truth
            .as_ref()
            .filter(|_| has_valid && !meta.network.carry_over)
            .map(|t| t.iter().map(|r| &s_inv * r * &s_inv).collect()),
        // The NLL in data units: ½p ln 2π + ln|S| added to the scaled loss.
        nll_offset: 0.5 * data.p as f64 * (2.0 * std::f64::consts::PI).ln() + scale.iter().map(|s| s.ln()).sum::<f64>(),
    };
    let inputs =
        InputDigests { labels: format!("{:x}", labels.finalize()), frames: format!("{:x}", frames.finalize()) };
    Ok((fit, train, valid, inputs))
}

/// The variance ceiling: the largest squared error of the training data per component,
/// c_k = maxₙ eₙₖ², over both splits (as scripts/score-variance-ceiling.py measured it);
/// none where a component's errors are all zero, which no ceiling could hold.
fn variance_ceiling(data: &Dataset) -> Option<Vec<f64>> {
    let c: Vec<f64> =
        (0..data.p).map(|k| data.samples.iter().map(|s| s.error[k].powi(2)).fold(0.0, f64::max)).collect();
    c.iter().all(|v| *v > 0.0).then_some(c)
}

/// The factor c of the data set's own Cramér–Rao covariances (its `cramer-rao.csv`,
/// if it has one), fitted on the training split `train`: the c maximising the LL of
/// c·R_CR there, c = (1/Np) Σ eᵀR_CR⁻¹e ([`fit_scale`]), e `data`'s errors (for the
/// factor of the rest, c_rest, those of [`network_data`], e − δ, over both splits).
fn fit_cramer_rao(data: &Dataset, train: &[usize]) -> Result<Option<CramerRaoScale>, TrainError> {
    let path = data.root.join(CRAMER_RAO_FILE);
    if !path.is_file() {
        return Ok(None);
    }
    let split = data.subset(train);
    let bounds = file_covariances(&path, &split)?;
    Ok(Some(CramerRaoScale { scale: fit_scale(&split.errors(), &bounds)?, n: split.len() }))
}

/// Fits CELLO on the training split, choosing k, h and w₀ on the holdout split.
fn fit_cello(prep: &Prepared) -> Result<Cello, TrainError> {
    Ok(Cello::fit(
        &prep.train.cello_features,
        &prep.train.errors,
        &prep.holdout.cello_features,
        &prep.holdout.errors,
        &prep.constant.matrix(),
    )?)
}

/// The scale factor of every method on the holdout split (`calibration.json`).
fn calibrate(run: &RunDir, prep: &Prepared, model: &TrainedModel) -> Result<(), TrainError> {
    let errors = &prep.holdout.errors;
    let all: Vec<usize> = (0..errors.len()).collect();
    let mut scales = BTreeMap::new();
    if let Some(previous) = &prep.holdout.previous {
        // A sequence model's c scales its Q: fitted on each innovation e − A e_prev under Q (a run's
        // first error under the stationary covariance), it scales the marginals eval scores by c too.
        let terms = over_frames(prep.holdout_frames(), &all, |images| {
            let p = model.run(images, DEFAULT_BATCH, false)?;
            Ok(p.alpha.iter().map(|a| alpha_to_cov(a, model.meta.p)).zip(p.carry_over).collect())
        })?;
        let (innovations, covs): (Vec<Vec<f64>>, Vec<DMatrix<f64>>) = terms
            .into_iter()
            .zip(errors.iter().zip(previous))
            .map(|((q, a), (e, prev))| match prev {
                Some(prev) => {
                    let w = DVector::from_column_slice(e) - &a * DVector::from_column_slice(prev);
                    (w.as_slice().to_vec(), q)
                }
                None => (e.clone(), stationary_covariance(&a, &q)),
            })
            .unzip();
        scales.insert("dice".to_string(), fit_scale(&innovations, &covs)?);
    } else {
        let dice =
            over_frames(prep.holdout_frames(), &all, |images| Ok(model.predict_covariances(images, DEFAULT_BATCH)?))?;
        // dice's covariance of e: R + δδᵀ, δ = e − (the target), zero for a run trained on e.
        let dice: Vec<DMatrix<f64>> = dice
            .into_iter()
            .zip(errors.iter().zip(&prep.holdout.targets))
            .map(|(r, (e, target))| {
                let d = nalgebra::DVector::from_iterator(e.len(), e.iter().zip(target).map(|(e, t)| e - t));
                r + &d * d.transpose()
            })
            .collect();
        scales.insert("dice".to_string(), fit_scale(errors, &dice)?);
    }
    scales.insert("constant".to_string(), fit_scale(errors, &vec![prep.constant.matrix(); errors.len()])?);
    let cello = load_cello(run)?;
    let covs: Vec<DMatrix<f64>> = prep.holdout.cello_features.iter().map(|f| cello.predict(f)).collect();
    scales.insert("cello".to_string(), fit_scale(errors, &covs)?);
    if let Some(t) = &prep.holdout.truth {
        scales.insert("oracle".to_string(), fit_scale(errors, t)?);
    }
    let calibration = Calibration { split: prep.holdout_name.to_string(), n: errors.len(), scales };
    Ok(run.write_json("calibration.json", &calibration)?)
}

/// The familiarity guard's summary (`familiarity.json`): reference features from up to
/// `reference_frames` training frames spread evenly over the split, τ from the
/// validation split (or, without one, the training split's odd frames against its even ones).
fn summarise_training_set(
    prep: &Prepared,
    model: &TrainedModel,
    cfg: &GuardConfig,
    run: &RunDir,
) -> Result<(), TrainError> {
    let features = |set: &TensorBatcher, idx: &[usize]| {
        over_frames(set, idx, |images| Ok(model.predict_with_features(images, DEFAULT_BATCH)?.features))
    };
    let (reference, odd) = guard_frames(prep, cfg);
    let (reference, calibration, split) = if let Some(valid) = &prep.fit.valid {
        let all: Vec<usize> = (0..valid.len()).collect();
        (features(&prep.fit.train, &reference)?, features(valid, &all)?, "validation")
    } else {
        (features(&prep.fit.train, &reference)?, features(&prep.fit.train, &odd)?, "training (odd frames)")
    };
    let blocks = model.meta.network.guard_feature_blocks();
    let guard =
        Familiarity::fit(&reference, &calibration, &blocks, split, cfg.neighbours, cfg.quantile, cfg.reference_frames)?;
    Ok(run.write_json("familiarity.json", &guard)?)
}

/// The guard's reference frames (training indices, at most `reference_frames`,
/// evenly spread) and, without a validation split, its calibration frames (the
/// odd training frames; the reference then takes only even ones).
fn guard_frames(prep: &Prepared, cfg: &GuardConfig) -> (Vec<usize>, Vec<usize>) {
    let n = prep.fit.train.len();
    if prep.fit.valid.is_some() {
        ((0..n).step_by(n.div_ceil(cfg.reference_frames).max(1)).collect(), Vec::new())
    } else {
        ((0..n).step_by(2 * n.div_ceil(2 * cfg.reference_frames).max(1)).collect(), (1..n).step_by(2).collect())
    }
}

/// Fails, before anything is written, where the guard could not be fitted after training.
fn check_guard_fits(prep: &Prepared, cfg: &GuardConfig, data: &Dataset) -> Result<(), TrainError> {
    let (reference, odd) = guard_frames(prep, cfg);
    let calibration = prep.fit.valid.as_ref().map_or(odd.len(), |v| v.len());
    if reference.len() < cfg.neighbours || calibration == 0 {
        return Err(TrainError::File(FileError::File(
            data.source.clone(),
            format!(
                "too few samples for the familiarity guard: it needs at least guard.neighbours = {} reference \
                 frames and 1 calibration frame, and this split gives {} and {calibration}",
                cfg.neighbours,
                reference.len()
            ),
        )));
    }
    Ok(())
}

/// A fresh network for ensemble member `m`: the pre-trained one's weights (its member
/// m where it has one, else its first), or the training set's constant covariance.
fn initial_net(
    m: usize,
    meta: &ModelMeta,
    prep: &Prepared,
    cfg: &TrainConfig,
    init_from: Option<&Path>,
    ad: &Device,
) -> Result<DiceNet, TrainError> {
    ad.seed(cfg.for_member(m).seed);
    let net = DiceNet::new(&meta.network, meta.p, ad);
    Ok(match init_from {
        Some(old) => {
            let member = weights_path(&member_dir(old, m));
            load_weights(net, &if member.exists() { member } else { weights_path(old) })?
        }
        None => {
            // Start at the training set's constant covariance of the targets, in scaled units: C_s = S⁻¹ C S⁻¹;
            // a carry-over network at the constant carry-over model, Q_s = S⁻¹ Q S⁻¹ and A_s = S⁻¹ A S.
            let s = &meta.error_scale;
            let (c, a) = match (&prep.start_carry_over, meta.network.carry_over) {
                (Some(ar1), true) => (ar1.q(), Some(ar1.a())),
                (None, true) => (prep.start.matrix(), Some(DMatrix::zeros(meta.p, meta.p))),
                (_, false) => (prep.start.matrix(), None),
            };
            let cs = DMatrix::from_fn(meta.p, meta.p, |i, j| c[(i, j)] / (s[i] * s[j]));
            let mut alpha = cov_to_alpha(&cs).expect("the constant covariance is positive definite");
            if let Some(a) = a {
                let a_scaled = DMatrix::from_fn(meta.p, meta.p, |i, j| a[(i, j)] * s[j] / s[i]);
                alpha.extend(carry_over_params(&a_scaled));
            }
            net.with_constant_output(&alpha.iter().map(|&v| v as f32).collect::<Vec<_>>())
        }
    })
}

/// Trains every member of the ensemble in turn (the first into `run`, member m
/// into `run/member-m`), each from its checkpoint where it has one, then
/// calibrates the whole model and summarises the training set for the guard.
#[allow(clippy::too_many_arguments)]
fn train_members(
    prep: &Prepared,
    (data, targets): (&Dataset, &Dataset),
    cfg: &TrainConfig,
    meta: &ModelMeta,
    run: &RunDir,
    init_from: Option<&Path>,
    device: &Device,
    observe: Observer,
) -> Result<TrainOutcome, TrainError> {
    let ad = device.clone().autodiff();
    let mut members = Vec::new();
    for m in 1..=cfg.ensemble {
        let member_cfg = cfg.for_member(m);
        let member = run.member(m);
        let optim = cfg.optimizer.build(cfg.gradient_clip_norm);
        let (net, optim, state) = if member.file("checkpoint.json").exists() {
            let (net, optim, state) = load_checkpoint(&member, DiceNet::new(&meta.network, meta.p, &ad), optim)?;
            let resumed_after = Some(state.epochs_done);
            observe(Progress::Member { member: m, of: cfg.ensemble, seed: member_cfg.seed, resumed_after });
            (net, optim, state)
        } else {
            if m > 1 {
                RunDir::create(&member.path)?;
            }
            observe(Progress::Member { member: m, of: cfg.ensemble, seed: member_cfg.seed, resumed_after: None });
            (initial_net(m, meta, prep, cfg, init_from, &ad)?, optim, TrainState::default())
        };
        // A member with a split of its own and epochs left decodes it (and frees it when done).
        let own_split = m > 1 && cfg.validation_split == ValidationSplit::PerMember && cfg.validation_fraction > 0.0;
        let own = if own_split && !state.finished(member_cfg.epochs, member_cfg.patience) {
            let (train_idx, valid_idx) = cfg.member_split(m, data);
            Some(decode_split((data, targets), meta, &train_idx, &valid_idx, device, observe)?.0)
        } else {
            None
        };
        let fit = own.as_ref().unwrap_or(&prep.fit);
        let state =
            crate::fit::fit(net, optim, state, fit, &member_cfg, &member, &ad, &mut |e| observe(Progress::Fit(e)))?;
        let Some((best_nll, best_epoch)) = state.best else {
            return Ok(TrainOutcome::NoEpoch { member: member.path });
        };
        members.push(MemberOutcome { epochs: state.epochs_done, best_nll, best_epoch });
    }
    let model = TrainedModel::load(&run.path, device)?;
    calibrate(run, prep, &model)?;
    summarise_training_set(prep, &model, &cfg.guard, run)?;
    Ok(TrainOutcome::Trained { run: run.path.clone(), members })
}

/// Creates the run directory, writes its files and trains from scratch or from weights.
#[allow(clippy::too_many_arguments)]
fn start_run(
    cfg: &TrainConfig,
    data: &Dataset,
    net: &Dataset,
    mut meta: ModelMeta,
    out: &Path,
    info: RunInfo,
    init_from: Option<&Path>,
    device: &Device,
    observe: Observer,
) -> Result<TrainOutcome, TrainError> {
    let derived;
    let cfg = match &cfg.mirror {
        Some(m) if m.from_mount => {
            derived = TrainConfig { mirror: Some(mirror_for_mount(data)?), ..cfg.clone() };
            &derived
        }
        _ => cfg,
    };
    if let Some(m) = &cfg.mirror {
        m.check_dimension(data.p)
            .map_err(|e| TrainError::File(FileError::File(data.source.clone(), format!("the config's {e}"))))?;
    }
    check_method_inputs(cfg, data)?;
    (meta.ensemble, meta.mc_dropout_samples, meta.target) = (cfg.ensemble, cfg.mc_dropout_samples, cfg.target);
    meta.method = cfg.method;
    let prep = prepare(cfg, data, net, &meta, device, observe)?;
    if let Some(map) = cfg.variance_ceiling {
        (meta.variance_ceiling, meta.variance_ceiling_map) = (variance_ceiling(net), map);
    }
    check_guard_fits(&prep, &cfg.guard, data)?;
    let run = RunDir::create(out)?;
    let _lock = run.lock()?;
    run.write_json("config.json", cfg)?;
    let info = RunInfo {
        data_sha256: Some(file_digest(&data.source)?.0),
        labels_sha256: Some(prep.inputs.labels.clone()),
        frames_sha256: Some(prep.inputs.frames.clone()),
        side_files_sha256: side_file_digests(data)?,
        // The mount the labels were taken for, as resolved (the sequence's default too):
        // what later commands read the run's data with.
        camera_mount: data.mount.or(info.camera_mount),
        ..info
    };
    run.write_json("run.json", &info)?;
    run.write_json("model.json", &meta)?;
    run.write_json("constant.json", &prep.constant)?;
    if let Some(ar1) = fit_constant_ar1(data, &prep.train_indices) {
        run.write_json(CONSTANT_AR1_FILE, &ar1)?;
    }
    if let Some(factor) = fit_cramer_rao(data, &prep.train_indices)? {
        run.write_json(CRAMER_RAO_SCALE, &factor)?;
    }
    // c_rest over both splits, as experiments/vo-sim/tune-rest-target.sh chose it: (e − δ)ᵀB⁻¹(e − δ) is
    // heavy-tailed, and the validation blocks' few large values double it on reproduce-paper's set.
    if meta.target == Target::ErrorLessShift
        && let Some(factor) = fit_cramer_rao(net, &(0..net.len()).collect::<Vec<_>>())?
    {
        run.write_json(CRAMER_RAO_REST_SCALE, &factor)?;
    }
    let cello = fit_cello(&prep)?;
    observe(Progress::CelloFitted { cello: &cello, split: prep.holdout_name });
    run.write_json("cello.json", &cello)?;
    let validation = prep.fit.valid.as_ref().map_or(0, |v| v.len());
    observe(Progress::Starting { samples: prep.fit.train.len() + validation, validation, source: &data.source });
    train_members(&prep, (data, net), cfg, &meta, &run, init_from, device, observe)
}
