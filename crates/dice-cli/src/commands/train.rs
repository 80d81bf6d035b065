//! `dice train` (also `--resume`) and `dice fine-tune`: the config and its
//! overrides from the flags, then [`dice_train::train`] and its siblings, with
//! their progress drawn on stderr and their outcome on stdout.

use std::path::Path;

use anyhow::{Context, Result, bail};
use dice_train::{Progress, ResumeOverrides, TrainConfig, TrainOutcome};

use crate::backend;
use crate::cli::{Compute, FineTune, Train, TrainFlags};
use crate::progress;

pub fn train(args: Train, compute: &Compute) -> Result<()> {
    let device = backend::device(compute.backend, compute.threads)?;
    let mut observer = Observer::default();
    let outcome = if let Some(dir) = &args.resume {
        let f = &args.flags;
        // Only what does not change the data or the batches may differ from the original run.
        if f.data.is_some() || f.seed.is_some() || f.batch_size.is_some() {
            bail!("--resume continues a run as it was configured: only --epochs and --learning-rate may be given");
        }
        let overrides = ResumeOverrides { epochs: f.epochs, learning_rate: f.learning_rate };
        dice_train::resume(dir, overrides, &device, &mut |p| observer.on(p))?
    } else {
        let config = args.config.as_deref().expect("clap requires --config without --resume");
        let cfg = load_config(config, &args.flags)?;
        let data = super::read_dataset(cfg.data.as_deref().expect("load_config sets it"), &args.flags.data_options)?;
        let tum = super::tum_options(&args.flags.data_options);
        dice_train::train(&cfg, &data, &tum, &args.out, &device, &mut |p| observer.on(p))?
    };
    report(&outcome);
    Ok(())
}

pub fn fine_tune(args: FineTune, compute: &Compute) -> Result<()> {
    let device = backend::device(compute.backend, compute.threads)?;
    let cfg = load_config(&args.config, &args.flags)?;
    let data = super::read_dataset(cfg.data.as_deref().expect("load_config sets it"), &args.flags.data_options)?;
    let tum = super::tum_options(&args.flags.data_options);
    let mut observer = Observer::default();
    let outcome = dice_train::fine_tune(&args.model, &cfg, &data, &tum, &args.out, &device, &mut |p| observer.on(p))?;
    report(&outcome);
    Ok(())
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

/// Draws training's progress: a bar per decoding and per epoch, a line per epoch.
#[derive(Default)]
struct Observer {
    bar: Option<indicatif::ProgressBar>,
    /// The epoch's loss so far: sum and batches.
    running: (f64, usize),
}

impl Observer {
    fn on(&mut self, progress: Progress<'_>) {
        match progress {
            Progress::Decoding { frames } => self.bar = Some(progress::bar(frames as u64, "decoding")),
            Progress::Decoded => self.clear(),
            Progress::CelloFitted { cello, split } => println!(
                "CELLO: k = {}, h = {}, w0 = {} ({split} LL {:.4})",
                cello.k,
                cello.bandwidth,
                cello.prior_weight,
                cello.validation_ll().unwrap_or(f64::NAN)
            ),
            Progress::Starting { samples, validation, source } => {
                eprintln!("training on {samples} samples ({validation} for validation) from {}", source.display())
            }
            Progress::Resuming { run } => eprintln!("resuming {}", run.display()),
            Progress::Member { member, of, seed, resumed_after } => match resumed_after {
                Some(done) if of > 1 => eprintln!("member {member} of {of}: resuming after epoch {done}"),
                None if member > 1 => eprintln!("member {member} of {of} (seed {seed})"),
                _ => {}
            },
            Progress::Fit(dice_train::Event::EpochStart { epoch, epochs, batches }) => {
                self.bar = Some(progress::bar(batches as u64, &format!("epoch {epoch}/{epochs}")));
                self.running = (0.0, 0);
            }
            Progress::Fit(dice_train::Event::Batch { loss }) => {
                self.running = (self.running.0 + loss, self.running.1 + 1);
                if let Some(pb) = &self.bar {
                    pb.set_message(format!("loss {:.4}", self.running.0 / self.running.1 as f64));
                    pb.inc(1);
                }
            }
            Progress::Fit(dice_train::Event::EpochEnd(row)) => {
                self.clear();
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
        }
    }

    fn clear(&mut self) {
        if let Some(pb) = self.bar.take() {
            pb.finish_and_clear();
        }
    }
}

/// The run's outcome, on stdout.
fn report(outcome: &TrainOutcome) {
    match outcome {
        TrainOutcome::NoEpoch { member } => println!("no epoch was run; {} holds no model", member.display()),
        TrainOutcome::Trained { run, members } => {
            let ensemble = members.len() > 1;
            for (m, o) in members.iter().enumerate() {
                let who = if ensemble { format!("member {}: ", m + 1) } else { String::new() };
                println!(
                    "{who}trained {} epochs; best epoch {} (validation NLL {:.4})",
                    o.epochs, o.best_epoch, o.best_nll
                );
            }
            let what = if ensemble { format!("an ensemble of {}", members.len()) } else { "model".into() };
            println!("{what} in {}", run.display());
        }
    }
}
