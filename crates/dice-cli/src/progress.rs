//! Progress on stderr: bars (hidden when stderr is not a terminal, as in scripts
//! and CI) and training's lines, one per epoch.

use dice_train::Progress;
use indicatif::{ProgressBar, ProgressStyle};

/// A bar counting `len` items, labelled `what`.
pub fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} {msg} ({elapsed}, eta {eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    pb.set_prefix(what.to_string());
    pb
}

/// A counter of `what` for work of unknown length (a bag's frames, streamed).
pub fn counter(what: &str) -> ProgressBar {
    let pb = ProgressBar::new_spinner();
    pb.set_style(ProgressStyle::with_template("{prefix:>12} {pos} ({elapsed})").expect("valid template"));
    pb.set_prefix(what.to_string());
    pb
}

/// Draws training's progress: a bar per decoding and per epoch, a line per epoch.
#[derive(Default)]
pub struct TrainingProgress {
    bar: Option<indicatif::ProgressBar>,
    /// The epoch's loss so far: sum and batches.
    running: (f64, usize),
}

impl TrainingProgress {
    pub fn on(&mut self, event: Progress<'_>) {
        match event {
            Progress::Decoding { frames } => self.bar = Some(bar(frames as u64, "decoding")),
            Progress::Decoded => self.clear(),
            Progress::CelloFitted { cello, split } => crate::out::note(format!(
                "CELLO: k = {}, h = {}, w0 = {} ({split} LL {:.4})",
                cello.k,
                cello.bandwidth,
                cello.prior_weight,
                cello.validation_ll().unwrap_or(f64::NAN)
            )),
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
                self.bar = Some(bar(batches as u64, &format!("epoch {epoch}/{epochs}")));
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
