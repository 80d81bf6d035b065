//! `dice plot-training`: a run's training curves.

use anyhow::Result;
use dice_plot::EpochPoint;

use crate::cli::PlotTraining;

/// `dice plot-training RUN`: NLL and KLD per epoch from RUN/metrics.csv.
pub fn plot_training(args: PlotTraining) -> Result<()> {
    let run = dice_data::run::RunDir { path: args.run.clone() };
    let rows: Vec<EpochPoint> = run
        .read_metrics()?
        .into_iter()
        .map(|r| EpochPoint { epoch: r.epoch, train_nll: r.train_nll, val_nll: r.val_nll, val_kld: r.val_kld })
        .collect();
    if rows.is_empty() {
        anyhow::bail!("{}: no epochs yet", run.file("metrics.csv").display());
    }
    let out = args.out.unwrap_or_else(|| args.run.join("training.png"));
    dice_plot::training_curves(&out, &rows)?;
    crate::out::note(format!("wrote {}", out.display()));
    Ok(())
}
