//! `dice eval`: the model and the baselines asked for, scored on one data set.

use std::collections::BTreeMap;

use anyhow::{Context, Result};
use dice_eval::metrics::{Scores, score};
use dice_model::TrainedModel;
use dice_train::RunDir;
use nalgebra::DMatrix;
use serde::Serialize;

use crate::backend;
use super::plots;
use crate::cli::{Compute, Eval};

#[derive(Serialize)]
struct Row {
    method: String,
    #[serde(flatten)]
    scores: Scores,
    /// With `--fit-scale`: the factor fitted at training time, and the LL under c·R.
    #[serde(skip_serializing_if = "Option::is_none")]
    scale: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    ll_scaled: Option<f64>,
    /// With `--group-by`: the scores of each class of frames.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    classes: BTreeMap<String, Scores>,
}

#[derive(Serialize)]
struct Report {
    model: String,
    data: String,
    p: usize,
    methods: Vec<Row>,
}

pub fn eval(args: Eval, compute: &Compute) -> Result<()> {
    let methods = super::parse_methods(&args.baseline)?;
    let device = backend::device(compute.backend, compute.threads)?;
    let run = RunDir::open(&args.model)?;
    let model = TrainedModel::load(&run.path, &device)?;
    let data = super::read_dataset(&args.data, &args.data_options)?;
    super::check_dimension(&model, &data, &run.path)?;
    let truth: Option<Vec<DMatrix<f64>>> =
        data.has_true_cov().then(|| data.samples.iter().map(|s| s.true_cov.clone().unwrap()).collect());
    let errors: Vec<Vec<f64>> = data.samples.iter().map(|s| s.error.clone()).collect();
    // Class name → the indices of its frames.
    let mut classes: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    if let Some(column) = &args.group_by {
        for (i, class) in dice_data::dataset::read_column(&data, column)?.into_iter().enumerate() {
            classes.entry(class).or_default().push(i);
        }
    }

    let guard = super::Guard::load_if(args.guard, &run)?;
    let mut all = super::method_covariances(&run, &model, &data, &methods, guard.as_ref(), args.batch_size)?;
    if args.each_member {
        for m in 1..=model.meta.ensemble {
            let member = model.member(m).expect("m is a member");
            let (_, covs) = super::method_covariances(&run, &member, &data, &[], None, args.batch_size)?.swap_remove(0);
            all.push((format!("dice#{m}"), covs));
        }
    }
    let calibration: Option<super::Calibration> = if args.fit_scale { Some(run.read_json("calibration.json")?) } else { None };
    let mut rows = Vec::new();
    for (method, covs) in &all {
        let scores = score(&errors, covs, truth.as_deref()).with_context(|| format!("scoring {method}"))?;
        let scale = calibration.as_ref().and_then(|c| c.scales.get(method).copied());
        let ll_scaled = match scale {
            Some(c) => Some(score(&errors, &covs.iter().map(|r| r * c).collect::<Vec<_>>(), None)?.ll),
            None => None,
        };
        let mut by_class = BTreeMap::new();
        for (class, idx) in &classes {
            let t = truth.as_ref().map(|t| pick(t, idx));
            let s = score(&pick(&errors, idx), &pick(covs, idx), t.as_deref()).with_context(|| format!("scoring {method} on class {class}"))?;
            by_class.insert(class.clone(), s);
        }
        rows.push(Row { method: method.clone(), scores, scale, ll_scaled, classes: by_class });
    }
    if let Some(dir) = &args.plots {
        plots::draw(dir, &data, &all, truth.as_deref())?;
    }
    if args.json {
        let report = Report { model: run.path.display().to_string(), data: data.source.display().to_string(), p: data.p, methods: rows };
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", table(&rows, args.fit_scale));
        if let Some(column) = &args.group_by {
            print!("{}", class_table(&rows, column));
        }
        if let Some(c) = &calibration {
            println!("(scale: the factor c maximising the LL of c·R on the run's {} split, {} samples; LL@scale: the LL above under c·R)", c.split, c.n);
        }
    }
    Ok(())
}

/// The elements of `v` at `idx`.
fn pick<T: Clone>(v: &[T], idx: &[usize]) -> Vec<T> {
    idx.iter().map(|&i| v[i].clone()).collect()
}

/// The comparison table: one row per method.
fn table(rows: &[Row], with_scale: bool) -> String {
    let width = rows.iter().map(|r| r.method.len()).max().unwrap_or(6).max(6);
    let mut out = format!(
        "{:<width$} {:>10} {:>10} {:>10} {:>9} {:>7} {:>7} {:>7} {:>8} {:>7}",
        "method", "LL", "LL worst10", "KLD", "NEES", "cov68", "cov95", "cov99", "spearman", "n"
    );
    if with_scale {
        out += &format!(" {:>9} {:>10}", "scale", "LL@scale");
    }
    out.push('\n');
    for r in rows {
        let s = &r.scores;
        let kld = s.kld.map(|k| format!("{k:.4}")).unwrap_or_else(|| "-".into());
        let rho = s.spearman.map(|v| format!("{v:.3}")).unwrap_or_else(|| "-".into());
        out += &format!(
            "{:<width$} {:>10.4} {:>10.4} {:>10} {:>9.3} {:>7.3} {:>7.3} {:>7.3} {:>8} {:>7}",
            r.method, s.ll, s.ll_worst_decile, kld, s.nees, s.coverage[0], s.coverage[1], s.coverage[2], rho, s.n
        );
        if with_scale {
            let opt = |v: Option<f64>, prec: usize| v.map(|v| format!("{v:.prec$}")).unwrap_or_else(|| "-".into());
            out += &format!(" {:>9} {:>10}", opt(r.scale, 3), opt(r.ll_scaled, 4));
        }
        out.push('\n');
    }
    out
}

/// Mean LL (and worst-decile LL) per method and class of frames.
fn class_table(rows: &[Row], column: &str) -> String {
    let width = rows.iter().map(|r| r.method.len()).max().unwrap_or(6).max(6);
    let Some(first) = rows.first() else { return String::new() };
    let mut out = format!("\nLL by `{column}` (mean / worst decile):\n{:<width$}", "method");
    for (class, s) in &first.classes {
        out += &format!(" {:>24}", format!("{class} (n={})", s.n));
    }
    out.push('\n');
    for r in rows {
        out += &format!("{:<width$}", r.method);
        for s in r.classes.values() {
            out += &format!(" {:>24}", format!("{:.3} / {:.3}", s.ll, s.ll_worst_decile));
        }
        out.push('\n');
    }
    out
}
