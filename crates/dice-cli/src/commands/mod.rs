//! One module per subcommand, and what they share: reading data sets and
//! predicting a data set's covariances in bounded memory.

mod eval;
mod plots;
mod predict;
mod simulate;
mod train;
mod trajectory;

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result, bail};
use dice_data::tum::{MotionError, TumOptions};
use dice_data::Dataset;
use dice_eval::baseline::{ConstantBaseline, Method};
use dice_eval::cello::{Cello, N_FEATURES, features};
use dice_data::covcsv::{match_frames, read_covariances};
use dice_train::RunDir;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use dice_core::covariance::alpha_to_cov;
use dice_model::familiarity::guarded_covariance;
use dice_model::{Familiarity, TrainedModel};
use nalgebra::DMatrix;

use crate::cli::{Cli, Command, DataOptions, Simulate};

/// Frames decoded and predicted at a time: bounds memory on any data set size.
const PREDICT_CHUNK: usize = 4096;

/// Runs the parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Simulate(Simulate::Light(args)) => simulate::light(args),
        Command::Simulate(Simulate::Vo(args)) => simulate::vo(args),
        Command::Train(args) => train::train(args, &cli.compute),
        Command::FineTune(args) => train::fine_tune(args, &cli.compute),
        Command::Eval(args) => eval::eval(args, &cli.compute),
        Command::Predict(args) => predict::predict(args, &cli.compute),
        Command::Trajectory(args) => trajectory::trajectory(args, &cli.compute),
        Command::PlotTraining(args) => plots::plot_training(args),
    }
}

/// How TUM sequences are read, from the flags.
fn tum_options(o: &DataOptions) -> TumOptions {
    TumOptions {
        max_difference: o.max_time_difference,
        motion: if o.full_motion { MotionError::Full } else { MotionError::Planar },
        estimate: o.estimate.clone(),
    }
}

/// Reads a labelled data set or TUM sequence.
fn read_dataset(path: &Path, o: &DataOptions) -> Result<Dataset> {
    Ok(dice_data::dataset::read_dataset(path, &tum_options(o))?)
}

/// Fails unless the data's error dimension is the model's.
fn check_dimension(model: &TrainedModel, data: &Dataset, model_dir: &Path) -> Result<()> {
    if data.p != model.meta.p {
        bail!(
            "{} has {}-dimensional errors but the model in {} predicts {}x{} covariances",
            data.source.display(),
            data.p,
            model_dir.display(),
            model.meta.p,
            model.meta.p
        );
    }
    Ok(())
}

/// Decodes the frames of `data` at `h × w`, [`PREDICT_CHUNK`] at a time, and hands
/// each chunk's first index and images to `each`: memory stays bounded on any data set.
fn for_each_chunk(data: &Dataset, h: usize, w: usize, mut each: impl FnMut(usize, Vec<f32>) -> Result<()>) -> Result<()> {
    for start in (0..data.len()).step_by(PREDICT_CHUNK) {
        let idx: Vec<usize> = (start..(start + PREDICT_CHUNK).min(data.len())).collect();
        each(start, dice_data::frames::load_frames(&data.subset(&idx), h, w)?)?;
    }
    Ok(())
}

/// The model's covariances for `images`, with context on failure.
fn predict(model: &TrainedModel, images: &[f32], batch: usize) -> Result<Vec<DMatrix<f64>>> {
    model.predict_covariances(images, batch).context("predicting covariances")
}

/// CELLO's features of each `h × w` frame in `images`, in parallel.
fn frame_features(images: &[f32], h: usize, w: usize) -> Vec<[f64; N_FEATURES]> {
    images.par_chunks(h * w).map(|im| features(im, h, w)).collect()
}

/// The run's CELLO model (`cello.json`), ready to query.
fn load_cello(run: &RunDir) -> Result<Cello> {
    let mut cello: Cello = run.read_json("cello.json")?;
    cello.build_tree()?;
    Ok(cello)
}

/// The baselines named by `--baseline` (empty names skipped).
fn parse_methods(names: &[String]) -> Result<Vec<Method>> {
    names.iter().filter(|b| !b.trim().is_empty()).map(|b| Method::parse(b).map_err(anyhow::Error::msg)).collect()
}

/// A run's familiarity guard and the constant covariance it falls back to.
struct Guard {
    familiarity: Familiarity,
    constant: DMatrix<f64>,
}

impl Guard {
    /// Reads `familiarity.json` and `constant.json` from the run.
    fn load(run: &RunDir) -> Result<Self> {
        if !run.file("familiarity.json").exists() {
            bail!("{}: no familiarity.json (the run predates the guard); train it again to use --guard", run.path.display());
        }
        let constant: ConstantBaseline = run.read_json("constant.json")?;
        Ok(Self { familiarity: run.read_json("familiarity.json")?, constant: constant.matrix() })
    }

    /// The guard of `run` if `wanted`.
    fn load_if(wanted: bool, run: &RunDir) -> Result<Option<Self>> {
        wanted.then(|| Self::load(run)).transpose()
    }
}

/// dice's covariances of one chunk of images, and with a guard, the guarded
/// covariances and each frame's familiarity φ.
struct ChunkPrediction {
    dice: Vec<DMatrix<f64>>,
    guarded: Option<(Vec<DMatrix<f64>>, Vec<f64>)>,
}

fn predict_chunk(model: &TrainedModel, guard: Option<&Guard>, images: &[f32], batch: usize) -> Result<ChunkPrediction> {
    let Some(guard) = guard else {
        return Ok(ChunkPrediction { dice: predict(model, images, batch)?, guarded: None });
    };
    let prediction = model.predict_with_features(images, batch).context("predicting covariances")?;
    let dice: Vec<DMatrix<f64>> = prediction.alpha.iter().map(|a| alpha_to_cov(a, model.meta.p)).collect();
    let phi = guard.familiarity.familiarity(&prediction.features);
    let guarded = dice.iter().zip(&phi).map(|(r, &f)| guarded_covariance(r, &guard.constant, f)).collect();
    Ok(ChunkPrediction { dice, guarded: Some((guarded, phi)) })
}

/// The covariances of every sample of `data` by dice (first, labelled `dice`),
/// by the guarded dice (`dice+guard`) when `guard` is given, and by each of
/// `methods`, in data order.
fn method_covariances(
    run: &RunDir,
    model: &TrainedModel,
    data: &Dataset,
    methods: &[Method],
    guard: Option<&Guard>,
    batch_size: usize,
) -> Result<Vec<(String, Vec<DMatrix<f64>>)>> {
    let (h, w) = (model.meta.network.input_height, model.meta.network.input_width);
    let cello = if methods.contains(&Method::Cello) { Some(load_cello(run)?) } else { None };
    let (mut dice, mut guarded, mut cello_covs) = (Vec::with_capacity(data.len()), Vec::new(), Vec::new());
    for_each_chunk(data, h, w, |_, images| {
        let chunk = predict_chunk(model, guard, &images, batch_size)?;
        dice.extend(chunk.dice);
        guarded.extend(chunk.guarded.into_iter().flat_map(|(g, _)| g));
        if let Some(c) = &cello {
            cello_covs.extend(frame_features(&images, h, w).iter().map(|f| c.predict(f)));
        }
        Ok(())
    })?;
    let mut all: Vec<(String, Vec<DMatrix<f64>>)> = vec![("dice".into(), dice)];
    if guard.is_some() {
        all.push(("dice+guard".into(), guarded));
    }
    for m in methods {
        let covs = match m {
            Method::Constant => {
                let c: ConstantBaseline = run.read_json("constant.json")?;
                vec![c.matrix(); data.len()]
            }
            Method::Cello => std::mem::take(&mut cello_covs),
            Method::Oracle => {
                if !data.has_true_cov() {
                    bail!("the oracle baseline needs the true covariance (cov_i_j columns) in {}", data.source.display());
                }
                data.samples.iter().map(|s| s.true_cov.clone().expect("checked")).collect()
            }
            Method::File(path) => {
                let (p, map) = read_covariances(path)?;
                if p != data.p {
                    bail!("{} holds {p}x{p} covariances but the data's errors are {}-dimensional", path.display(), data.p);
                }
                let frames: Vec<String> = (0..data.len()).map(|i| frame_key(data, i)).collect();
                match_frames(path, &map, &frames)?
            }
        };
        all.push((m.label(), covs));
    }
    Ok(all)
}

/// The scale factors fitted at training time (`calibration.json`, for `eval --fit-scale`).
#[derive(Serialize, Deserialize)]
struct Calibration {
    /// The split they were fitted on (`validation`, or `training` when there is none).
    split: String,
    /// Its size.
    n: usize,
    /// Method name → the scalar c maximising that split's LL under c·R.
    scales: BTreeMap<String, f64>,
}

/// The key that matches a sample's frame to a covariance CSV row: its path as written.
fn frame_key(data: &Dataset, i: usize) -> String {
    data.samples[i].frame.to_string_lossy().into_owned()
}
