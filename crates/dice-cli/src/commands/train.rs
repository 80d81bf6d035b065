//! `dice train` (also `--resume`) and `dice fine-tune`: the config and its
//! overrides from the flags, then [`dice_train::train`] and its siblings, with
//! their progress drawn on stderr and their outcome on stdout.

use std::path::Path;

use anyhow::{Context, Result, bail};
use dice_train::{Job, ResumeOverrides, TrainConfig, TrainOutcome};

use crate::backend;
use crate::cli::{Compute, FineTune, Train, TrainFlags};
use crate::progress::TrainingProgress;

pub fn train(args: Train, compute: &Compute) -> Result<()> {
    let device = backend::device(compute.backend, compute.threads)?;
    let mut observer = TrainingProgress::default();
    let outcome = if let Some(dir) = &args.resume {
        let f = &args.flags;
        // Only what does not change the data or the batches may differ from the original run.
        let o = &f.data_options;
        let reading = o.full_motion
            || o.max_time_difference.is_some()
            || o.estimate.is_some()
            || o.camera_mount.is_some()
            || o.frames.is_some();
        if f.data.is_some() || f.seed.is_some() || f.batch_size.is_some() || reading {
            bail!(
                "--resume continues a run as it was configured, reading its data as run.json records: only \
                 --epochs and --learning-rate may be given (not --data, --seed, --batch-size, --frames, \
                 --camera-mount, --full-motion, --max-time-difference or --estimate)"
            );
        }
        let overrides = ResumeOverrides { epochs: f.epochs, learning_rate: f.learning_rate };
        dice_train::resume(dir, overrides, &device, &mut |p| observer.on(p))?
    } else {
        let config = args.config.as_deref().expect("clap requires --config without --resume");
        let cfg = load_config(config, &args.flags)?;
        let data = super::read_dataset(cfg.data.as_deref().expect("load_config sets it"), &args.flags.data_options)?;
        warn_if_runs_assumed(&cfg, &data);
        let read = super::read_options(&args.flags.data_options);
        let job = Job { config: &cfg, data: &data, read: &read, out: &args.out };
        dice_train::train(job, &device, &mut |p| observer.on(p))?
    };
    report(&outcome);
    Ok(())
}

pub fn fine_tune(args: FineTune, compute: &Compute) -> Result<()> {
    let device = backend::device(compute.backend, compute.threads)?;
    let cfg = load_config(&args.config, &args.flags)?;
    let data = super::read_dataset(cfg.data.as_deref().expect("load_config sets it"), &args.flags.data_options)?;
    warn_if_runs_assumed(&cfg, &data);
    let read = super::read_options(&args.flags.data_options);
    let mut observer = TrainingProgress::default();
    let job = Job { config: &cfg, data: &data, read: &read, out: &args.out };
    let outcome = dice_train::fine_tune(&args.model, job, &device, &mut |p| observer.on(p))?;
    report(&outcome);
    Ok(())
}

/// Warns where a sequence model (network.carry_over) would learn from rows taken to
/// follow on only because of their order in the file.
fn warn_if_runs_assumed(cfg: &TrainConfig, data: &dice_data::Dataset) {
    if cfg.network.carry_over && data.previous_by_row_order {
        eprintln!(
            "warning: {} has no `previous` column, so each row is taken to follow the one above it: \
             network.carry_over then learns how each row's error carries over to the next row's. Unless the rows \
             are one recording in order, add `previous` (the frame each motion starts at; empty where a run starts)",
            data.source.display()
        );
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

/// The run's outcome, on stdout.
fn report(outcome: &TrainOutcome) {
    match outcome {
        TrainOutcome::NoEpoch { member } => {
            crate::out::note(format!("no epoch was run; {} holds no model", member.display()))
        }
        TrainOutcome::Trained { run, members } => {
            let ensemble = members.len() > 1;
            for (m, o) in members.iter().enumerate() {
                let who = if ensemble { format!("member {}: ", m + 1) } else { String::new() };
                crate::out::note(format!(
                    "{who}trained {} epochs; best epoch {} (validation NLL {:.4})",
                    o.epochs, o.best_epoch, o.best_nll
                ));
            }
            let what = if ensemble { format!("an ensemble of {}", members.len()) } else { "model".into() };
            crate::out::note(format!("{what} in {}", run.display()));
        }
    }
}
