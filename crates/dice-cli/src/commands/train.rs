//! `dice train` (also `--resume`) and `dice fine-tune`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use burn::tensor::Device;
use dice_data::Dataset;
use dice_data::batcher::TensorBatcher;
use std::collections::BTreeMap;

use dice_eval::baseline::{ConstantBaseline, fit_scale};
use dice_eval::cello::{Cello, N_FEATURES};
use dice_core::covariance::cov_to_alpha;
use dice_model::trained::{load_weights, member_dir, weights_path};
use dice_model::{DiceNet, Familiarity, ModelMeta, TrainedModel};
use dice_train::fit::FitData;
use dice_train::run::TrainState;
use dice_train::{Event, GuardConfig, RunDir, TrainConfig, ValidationSplit};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::backend;
use crate::cli::{Compute, DataOptions, FineTune, Train, TrainFlags};
use crate::progress;

/// What a run keeps besides the training config (`run.json`), so `--resume`
/// rebuilds exactly the same data.
#[derive(Serialize, Deserialize)]
struct RunInfo {
    full_motion: bool,
    max_time_difference: f64,
    estimate: Option<PathBuf>,
    fine_tuned_from: Option<PathBuf>,
}

impl RunInfo {
    fn data_options(&self) -> DataOptions {
        DataOptions {
            full_motion: self.full_motion,
            max_time_difference: self.max_time_difference,
            estimate: self.estimate.clone(),
        }
    }
}

/// Reads the config and applies the command-line overrides.
fn load_config(path: &Path, flags: &TrainFlags) -> Result<TrainConfig> {
    let mut cfg = TrainConfig::load(path)?;
    if let Some(d) = &flags.data {
        cfg.data = Some(d.clone());
    }
    let Some(data) = &cfg.data else {
        bail!("no training data: give --data DIR or set `data` in {}", path.display());
    };
    cfg.data = Some(std::path::absolute(data).with_context(|| format!("resolving {}", data.display()))?);
    if let Some(v) = flags.epochs {
        cfg.epochs = v;
    }
    if let Some(v) = flags.seed {
        cfg.seed = v;
    }
    if let Some(v) = flags.batch_size {
        cfg.batch_size = v;
    }
    if let Some(v) = flags.learning_rate {
        cfg.optimizer.set_learning_rate(v);
    }
    cfg.validate().map_err(|m| anyhow::anyhow!("{}: {m}", path.display()))?;
    Ok(cfg)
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

/// What the baselines are fitted or tuned on, per split; the split's frames
/// themselves live only in its batcher (one copy of the data set in memory).
#[derive(Clone)]
struct Split {
    errors: Vec<Vec<f64>>,
    cello_features: Vec<[f64; N_FEATURES]>,
    truth: Option<Vec<DMatrix<f64>>>,
}

/// Everything a run needs from its data.
struct Prepared {
    /// The tensors the network trains on.
    fit: FitData,
    /// The constant covariance of the training split.
    constant: ConstantBaseline,
    /// The training split (CELLO's neighbours).
    train: Split,
    /// The validation split (CELLO's search and the scale fit), or the training
    /// split again when there is no validation split.
    holdout: Split,
    /// Which split `holdout` is.
    holdout_name: &'static str,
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
fn over_frames<T>(set: &TensorBatcher, indices: &[usize], mut each: impl FnMut(&[f32]) -> Result<Vec<T>>) -> Result<Vec<T>> {
    let mut out = Vec::with_capacity(indices.len());
    for chunk in indices.chunks(FRAME_CHUNK) {
        out.extend(each(&set.frames(chunk))?);
    }
    Ok(out)
}

/// The split, decoded frames and scaled errors of a run (the first member's split),
/// on `device`.
fn prepare(cfg: &TrainConfig, data: &Dataset, meta: &ModelMeta, device: &Device) -> Result<Prepared> {
    let (train_idx, valid_idx) = cfg.member_split(1, data.len());
    let constant = ConstantBaseline::fit(&train_idx.iter().map(|&i| data.samples[i].error.clone()).collect::<Vec<_>>())
        .with_context(|| format!("fitting the constant covariance to {}", data.source.display()))?;
    let (fit, train, valid) = decode_split(data, meta, &train_idx, &valid_idx, device)?;
    let (holdout, holdout_name) = if fit.valid.is_some() { (valid, "validation") } else { (train.clone(), "training") };
    Ok(Prepared { fit, constant, train, holdout, holdout_name })
}

/// The tensors of the split (`train_idx`, `valid_idx`) of `data` and both splits'
/// errors and CELLO features. Each split is decoded straight into the buffer its
/// batcher keeps, so one call holds the data set once, as the prepared tensors.
fn decode_split(data: &Dataset, meta: &ModelMeta, train_idx: &[usize], valid_idx: &[usize], device: &Device) -> Result<(FitData, Split, Split)> {
    let (h, w) = (meta.network.input_height, meta.network.input_width);
    let scale = &meta.error_scale;
    let spinner = progress::bar(data.len() as u64, "decoding");
    let split = |idx: &[usize]| -> Result<(Split, TensorBatcher)> {
        let images = dice_data::frames::load_frames(&data.subset(idx), h, w)?;
        let split = Split {
            errors: idx.iter().map(|&i| data.samples[i].error.clone()).collect(),
            cello_features: super::frame_features(&images, h, w),
            truth: data.has_true_cov().then(|| idx.iter().map(|&i| data.samples[i].true_cov.clone().unwrap()).collect()),
        };
        let errors = split.errors.iter().flat_map(|e| e.iter().zip(scale).map(|(e, s)| (e / s) as f32)).collect();
        Ok((split, TensorBatcher::new(images, h, w, errors, data.p, device)))
    };
    let (train, train_frames) = split(train_idx)?;
    let (valid, valid_frames) = split(valid_idx)?;
    spinner.finish_and_clear();
    let s_inv = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(data.p, scale.iter().map(|s| 1.0 / s)));
    let has_valid = !valid_idx.is_empty();
    let fit = FitData {
        train: train_frames,
        valid: has_valid.then_some(valid_frames),
        valid_true_cov: valid.truth.as_ref().filter(|_| has_valid).map(|t| t.iter().map(|r| &s_inv * r * &s_inv).collect()),
        nll_offset: 0.5 * data.p as f64 * (2.0 * std::f64::consts::PI).ln() + scale.iter().map(|s| s.ln()).sum::<f64>(),
    };
    Ok((fit, train, valid))
}

/// Fits CELLO on the training split, choosing k, h and w₀ on the holdout split.
fn fit_cello(prep: &Prepared) -> Result<Cello> {
    let cello = Cello::fit(
        &prep.train.cello_features,
        &prep.train.errors,
        &prep.holdout.cello_features,
        &prep.holdout.errors,
        &prep.constant.matrix(),
    )?;
    println!(
        "CELLO: k = {}, h = {}, w0 = {} ({} LL {:.4})",
        cello.k,
        cello.bandwidth,
        cello.prior_weight,
        prep.holdout_name,
        cello.validation_ll().unwrap_or(f64::NAN)
    );
    Ok(cello)
}

/// The scale factor of every method on the holdout split (`calibration.json`).
fn calibrate(run: &RunDir, prep: &Prepared, model: &TrainedModel) -> Result<()> {
    let errors = &prep.holdout.errors;
    let all: Vec<usize> = (0..errors.len()).collect();
    let dice = over_frames(prep.holdout_frames(), &all, |images| super::predict(model, images, 256))?;
    let mut scales = BTreeMap::new();
    scales.insert("dice".to_string(), fit_scale(errors, &dice)?);
    scales.insert("constant".to_string(), fit_scale(errors, &vec![prep.constant.matrix(); errors.len()])?);
    let cello = super::load_cello(run)?;
    let covs: Vec<DMatrix<f64>> = prep.holdout.cello_features.iter().map(|f| cello.predict(f)).collect();
    scales.insert("cello".to_string(), fit_scale(errors, &covs)?);
    if let Some(t) = &prep.holdout.truth {
        scales.insert("oracle".to_string(), fit_scale(errors, t)?);
    }
    let calibration = super::Calibration { split: prep.holdout_name.to_string(), n: errors.len(), scales };
    run.write_json("calibration.json", &calibration)?;
    Ok(())
}

/// The familiarity guard's summary (`familiarity.json`): reference features from up to
/// `reference_frames` training frames spread evenly over the split, τ from the
/// validation split (or, without one, the training split's odd frames against its even ones).
fn summarise_training_set(prep: &Prepared, model: &TrainedModel, cfg: &GuardConfig, run: &RunDir) -> Result<()> {
    let features = |set: &TensorBatcher, idx: &[usize]| {
        over_frames(set, idx, |images| Ok(model.predict_with_features(images, 256).context("computing the familiarity features")?.features))
    };
    let n = prep.fit.train.len();
    let (reference, calibration, split) = if let Some(valid) = &prep.fit.valid {
        let stride = n.div_ceil(cfg.reference_frames);
        let reference: Vec<usize> = (0..n).step_by(stride).collect();
        let all: Vec<usize> = (0..valid.len()).collect();
        (features(&prep.fit.train, &reference)?, features(valid, &all)?, "validation")
    } else {
        let stride = 2 * n.div_ceil(2 * cfg.reference_frames);
        let even: Vec<usize> = (0..n).step_by(stride).collect();
        let odd: Vec<usize> = (1..n).step_by(2).collect();
        (features(&prep.fit.train, &even)?, features(&prep.fit.train, &odd)?, "training (odd frames)")
    };
    let blocks = model.meta.network.guard_feature_blocks();
    let guard = Familiarity::fit(&reference, &calibration, &blocks, split, cfg.neighbours, cfg.quantile, cfg.reference_frames)?;
    run.write_json("familiarity.json", &guard)?;
    Ok(())
}

/// Trains one network into `run` from `state`, drawing progress.
fn fit_member(
    net: DiceNet,
    optim: burn::optim::ModuleOptimizer,
    state: TrainState,
    fit: &FitData,
    cfg: &TrainConfig,
    run: &RunDir,
    device: &Device,
) -> Result<TrainState> {
    let mut bar: Option<indicatif::ProgressBar> = None;
    let mut running = (0.0, 0usize);
    let mut on = |event: Event| match event {
        Event::EpochStart { epoch, epochs, batches } => {
            let pb = progress::bar(batches as u64, &format!("epoch {epoch}/{epochs}"));
            running = (0.0, 0);
            bar = Some(pb);
        }
        Event::Batch { loss } => {
            running = (running.0 + loss, running.1 + 1);
            if let Some(pb) = &bar {
                pb.set_message(format!("loss {:.4}", running.0 / running.1 as f64));
                pb.inc(1);
            }
        }
        Event::EpochEnd(row) => {
            if let Some(pb) = bar.take() {
                pb.finish_and_clear();
            }
            let opt = |v: Option<f64>| v.map(|v| format!("{v:.4}")).unwrap_or_else(|| "-".into());
            eprintln!(
                "epoch {:>4}  train NLL {:.4}  val NLL {}  val KLD {}  {:.1} s",
                row.epoch,
                row.train_nll,
                opt(row.val_nll),
                opt(row.val_kld),
                row.seconds
            );
        }
    };
    Ok(dice_train::fit(net, optim, state, fit, cfg, run, &device.clone().autodiff(), &mut on)?)
}

/// A fresh network for ensemble member `m`: the pre-trained one's weights (its member
/// m where it has one, else its first), or the training set's constant covariance.
fn initial_net(m: usize, meta: &ModelMeta, prep: &Prepared, cfg: &TrainConfig, init_from: Option<&Path>, ad: &Device) -> Result<DiceNet> {
    ad.seed(cfg.for_member(m).seed);
    let net = DiceNet::new(&meta.network, meta.p, ad);
    Ok(match init_from {
        Some(old) => {
            let member = weights_path(&member_dir(old, m));
            load_weights(net, &if member.exists() { member } else { weights_path(old) })?
        }
        None => {
            // Start at the training set's constant covariance, in scaled units: C_s = S⁻¹ C S⁻¹.
            let c = prep.constant.matrix();
            let cs = DMatrix::from_fn(meta.p, meta.p, |i, j| c[(i, j)] / (meta.error_scale[i] * meta.error_scale[j]));
            let alpha: Vec<f32> = cov_to_alpha(&cs).expect("the constant covariance is positive definite").iter().map(|&v| v as f32).collect();
            net.with_constant_output(&alpha)
        }
    })
}

/// Trains every member of the ensemble in turn (the first into `run`, member m
/// into `run/member-m`), each from its checkpoint where it has one, then
/// calibrates the whole model and summarises the training set for the guard.
fn train_members(
    prep: &Prepared,
    data: &Dataset,
    cfg: &TrainConfig,
    meta: &ModelMeta,
    run: &RunDir,
    init_from: Option<&Path>,
    device: &Device,
) -> Result<()> {
    let ad = device.clone().autodiff();
    let mut outcomes = Vec::new();
    for m in 1..=cfg.ensemble {
        let member_cfg = cfg.for_member(m);
        let member = run.member(m);
        let optim = cfg.optimizer.build(cfg.gradient_clip_norm);
        let (net, optim, state) = if member.file("checkpoint.json").exists() {
            let (net, optim, state) = member.load_checkpoint(DiceNet::new(&meta.network, meta.p, &ad), optim)?;
            if cfg.ensemble > 1 {
                eprintln!("member {m} of {}: resuming after epoch {}", cfg.ensemble, state.epochs_done);
            }
            (net, optim, state)
        } else {
            if m > 1 {
                RunDir::create(&member.path)?;
                eprintln!("member {m} of {} (seed {})", cfg.ensemble, member_cfg.seed);
            }
            (initial_net(m, meta, prep, cfg, init_from, &ad)?, optim, TrainState::default())
        };
        // A member with a split of its own and epochs left decodes it (and frees it when done).
        let own_split = m > 1 && cfg.validation_split == ValidationSplit::PerMember && cfg.validation_fraction > 0.0;
        let own = if own_split && !state.finished(member_cfg.epochs, member_cfg.patience) {
            let (train_idx, valid_idx) = cfg.member_split(m, data.len());
            Some(decode_split(data, meta, &train_idx, &valid_idx, device)?.0)
        } else {
            None
        };
        let state = fit_member(net, optim, state, own.as_ref().unwrap_or(&prep.fit), &member_cfg, &member, device)?;
        let Some(best) = state.best else {
            println!("no epoch was run; {} holds no model", member.path.display());
            return Ok(());
        };
        outcomes.push((state.epochs_done, best));
    }
    let model = TrainedModel::load(&run.path, device)?;
    calibrate(run, prep, &model)?;
    summarise_training_set(prep, &model, &cfg.guard, run)?;
    for (m, (epochs, (nll, epoch))) in outcomes.iter().enumerate() {
        let who = if cfg.ensemble > 1 { format!("member {}: ", m + 1) } else { String::new() };
        println!("{who}trained {epochs} epochs; best epoch {epoch} (validation NLL {nll:.4})");
    }
    let what = if cfg.ensemble > 1 { format!("an ensemble of {}", cfg.ensemble) } else { "model".into() };
    println!("{what} in {}", run.path.display());
    Ok(())
}

/// Creates the run directory, writes its files and trains from scratch or from weights.
fn start_run(
    cfg: &TrainConfig,
    data: &Dataset,
    mut meta: ModelMeta,
    out: &Path,
    info: RunInfo,
    init_from: Option<&Path>,
    device: &Device,
) -> Result<()> {
    if let Some(m) = &cfg.mirror {
        m.check_dimension(data.p).map_err(|e| anyhow::anyhow!("the config's {e} ({})", data.source.display()))?;
    }
    (meta.ensemble, meta.mc_dropout_samples) = (cfg.ensemble, cfg.mc_dropout_samples);
    let prep = prepare(cfg, data, &meta, device)?;
    let run = RunDir::create(out)?;
    let _lock = run.lock()?;
    run.write_json("config.json", cfg)?;
    run.write_json("run.json", &info)?;
    run.write_json("model.json", &meta)?;
    run.write_json("constant.json", &prep.constant)?;
    run.write_json("cello.json", &fit_cello(&prep)?)?;
    let n_valid = prep.fit.valid.as_ref().map_or(0, |v| v.len());
    eprintln!(
        "training on {} samples ({n_valid} for validation) from {}",
        prep.fit.train.len() + n_valid,
        data.source.display()
    );
    train_members(&prep, data, cfg, &meta, &run, init_from, device)
}

pub fn train(args: Train, compute: &Compute) -> Result<()> {
    let device = backend::device(compute.backend, compute.threads)?;
    if let Some(dir) = &args.resume {
        return resume(dir, &args.flags, &device);
    }
    let config = args.config.as_deref().expect("clap requires --config without --resume");
    let cfg = load_config(config, &args.flags)?;
    let data = super::read_dataset(cfg.data.as_deref().unwrap(), &args.flags.data_options)?;
    let (train_idx, _) = cfg.member_split(1, data.len());
    let meta = ModelMeta::new(cfg.network.clone(), error_scale(&data, &train_idx))
        .with_context(|| format!("training on {}", data.source.display()))?;
    let o = &args.flags.data_options;
    let info = RunInfo { full_motion: o.full_motion, max_time_difference: o.max_time_difference, estimate: o.estimate.clone(), fine_tuned_from: None };
    start_run(&cfg, &data, meta, &args.out, info, None, &device)
}

pub fn fine_tune(args: FineTune, compute: &Compute) -> Result<()> {
    let device = backend::device(compute.backend, compute.threads)?;
    let old = RunDir::open(&args.model)?;
    // The pre-trained model fixes the architecture and the error scaling.
    let pretrained = TrainedModel::load(&old.path, &device)?;
    let mut cfg = load_config(&args.config, &args.flags)?;
    cfg.network = pretrained.meta.network.clone();
    let data = super::read_dataset(cfg.data.as_deref().unwrap(), &args.flags.data_options)?;
    super::check_dimension(&pretrained, &data, &old.path)?;
    let o = &args.flags.data_options;
    let info = RunInfo {
        full_motion: o.full_motion,
        max_time_difference: o.max_time_difference,
        estimate: o.estimate.clone(),
        fine_tuned_from: Some(std::path::absolute(&old.path)?),
    };
    if std::path::absolute(&args.out)? == std::path::absolute(&old.path)? {
        bail!("--out must differ from --model: fine-tuning leaves the pre-trained run untouched");
    }
    start_run(&cfg, &data, pretrained.meta.clone(), &args.out, info, Some(&old.path), &device)
}

fn resume(dir: &Path, flags: &TrainFlags, device: &Device) -> Result<()> {
    let run = RunDir { path: dir.to_path_buf() };
    if !run.file("checkpoint.json").exists() {
        bail!("{}: no checkpoint.json: not a run directory, or no epoch finished before it stopped", dir.display());
    }
    let _lock = run.lock()?;
    let mut cfg: TrainConfig = run.read_json("config.json")?;
    // Only what does not change the data or the batches may differ from the original run.
    if flags.data.is_some() || flags.seed.is_some() || flags.batch_size.is_some() {
        bail!("--resume continues a run as it was configured: only --epochs and --learning-rate may be given");
    }
    if let Some(e) = flags.epochs {
        cfg.epochs = e;
    }
    if let Some(lr) = flags.learning_rate {
        cfg.optimizer.set_learning_rate(lr);
    }
    let info: RunInfo = run.read_json("run.json")?;
    let meta: ModelMeta = run.read_json("model.json")?;
    let data = super::read_dataset(cfg.data.as_deref().context("config.json names no data")?, &info.data_options())?;
    if data.p != meta.p {
        bail!("{} now has {}-dimensional errors; the run was trained on {}", data.source.display(), data.p, meta.p);
    }
    let prep = prepare(&cfg, &data, &meta, device)?;
    if flags.epochs.is_some() || flags.learning_rate.is_some() {
        run.write_json("config.json", &cfg)?;
    }
    eprintln!("resuming {}", dir.display());
    train_members(&prep, &data, &cfg, &meta, &run, info.fine_tuned_from.as_deref(), device)
}
