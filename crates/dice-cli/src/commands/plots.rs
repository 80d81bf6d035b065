//! The figures of `dice eval --plots DIR` and `dice plot-training`.

use std::path::Path;

use anyhow::{Context, Result};
use dice_core::covariance::log_likelihood_and_mahalanobis;
use dice_data::Dataset;
use dice_plot::{EllipseSample, EpochPoint};
use nalgebra::DMatrix;

use crate::cli::PlotTraining;
use dice_eval::baseline::Labelled;

/// A file-name-safe form of a method name.
fn slug(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '-' }).collect()
}

/// trace.png, nees-METHOD.png for each method, and ellipses.png for p = 2.
pub fn draw(dir: &Path, data: &Dataset, methods: &[Labelled], truth: Option<&[DMatrix<f64>]>) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let err_sq: Vec<f64> = data.samples.iter().map(|s| s.error.iter().map(|e| e * e).sum()).collect();
    let traces: Vec<(String, Vec<f64>)> =
        methods.iter().map(|(n, c)| (n.clone(), c.iter().map(|r| r.trace()).collect())).collect();
    dice_plot::trace_vs_error(&dir.join("trace.png"), &traces, &err_sq)?;
    for (name, covs) in methods {
        let nees: Vec<f64> = data
            .samples
            .iter()
            .zip(covs)
            .map(|(s, r)| log_likelihood_and_mahalanobis(&s.error, r).map_or(f64::NAN, |v| v.1))
            .collect();
        dice_plot::nees_histogram(&dir.join(format!("nees-{}.png", slug(name))), name, &nees, data.p)?;
    }
    if data.p == 2 {
        let picks: Vec<usize> = (0..12.min(data.len())).map(|k| k * data.len() / 12.min(data.len())).collect();
        let mut named: Vec<(String, &[DMatrix<f64>])> =
            methods.iter().map(|(n, c)| (n.clone(), c.as_slice())).collect();
        if let Some(t) = truth.filter(|_| !methods.iter().any(|m| m.0 == "oracle")) {
            named.push(("true".into(), t));
        }
        let sigma = picks.iter().flat_map(|&i| named.iter().map(move |(_, c)| c[i].trace().sqrt())).fold(0.0, f64::max);
        // Positions from the data's x, y columns; otherwise a 4-wide grid.
        let centers: Vec<(f64, f64)> = picks
            .iter()
            .enumerate()
            .map(|(k, &i)| {
                data.samples[i].position.unwrap_or(((k % 4) as f64 * 4.0 * sigma, (k / 4) as f64 * 4.0 * sigma))
            })
            .collect();
        let (x0, x1) = centers.iter().fold((f64::MAX, f64::MIN), |a, c| (a.0.min(c.0), a.1.max(c.0)));
        let (y0, y1) = centers.iter().fold((f64::MAX, f64::MIN), |a, c| (a.0.min(c.1), a.1.max(c.1)));
        let extent = (x1 - x0).max(y1 - y0);
        // Enlarge so that the largest ellipse spans about 6 % of the picture.
        let scale = if extent > 0.0 && sigma > 0.0 { (0.06 * extent / sigma).max(1.0).round() } else { 1.0 };
        let samples: Vec<EllipseSample> = picks
            .iter()
            .zip(&centers)
            .map(|(&i, &center)| EllipseSample {
                center,
                covs: named.iter().map(|(n, c)| (n.clone(), c[i].clone())).collect(),
            })
            .collect();
        dice_plot::ellipses(&dir.join("ellipses.png"), &samples, scale)?;
    }
    eprintln!("figures written to {}", dir.display());
    Ok(())
}

/// `dice plot-training RUN`: NLL and KLD per epoch from RUN/metrics.csv.
pub fn plot_training(args: PlotTraining) -> Result<()> {
    let path = args.run.join("metrics.csv");
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let opt = |v: &str| if v.is_empty() { None } else { v.parse().ok() };
    let rows = text
        .lines()
        .enumerate()
        .skip(1)
        .map(|(i, line)| {
            let f: Vec<&str> = line.split(',').collect();
            let bad = || {
                anyhow::anyhow!("{}: line {}: expected epoch,train_nll,val_nll,val_kld,seconds", path.display(), i + 1)
            };
            if f.len() != 5 {
                return Err(bad());
            }
            Ok(EpochPoint {
                epoch: f[0].parse().map_err(|_| bad())?,
                train_nll: f[1].parse().map_err(|_| bad())?,
                val_nll: opt(f[2]),
                val_kld: opt(f[3]),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    if rows.is_empty() {
        anyhow::bail!("{}: no epochs yet", path.display());
    }
    let out = args.out.unwrap_or_else(|| args.run.join("training.png"));
    dice_plot::training_curves(&out, &rows)?;
    println!("wrote {}", out.display());
    Ok(())
}
