//! `dice eval`: the model and the baselines asked for, scored on one data set.

use std::collections::BTreeMap;

use anyhow::{Context, Result};
use dice_data::Dataset;
use dice_eval::baseline::{Labelled, Method};
use dice_eval::metrics::{MethodScores, score_methods};
use dice_eval::sequence::{marginal_covariances, sequence_log_likelihoods};
use dice_train::Predictor;
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::cli::{Compute, Eval};

#[derive(Serialize)]
struct Report {
    model: String,
    data: String,
    p: usize,
    methods: Vec<MethodScores>,
}

pub fn eval(args: Eval, compute: &Compute) -> Result<()> {
    let methods = super::parse_methods(&args.scoring.baseline)?;
    let predictor = super::open_predictor(&args.scoring.run, compute)?;
    let options = super::read_options_for_run(&args.data_options, &predictor, Some(&args.scoring.data))?;
    if let Some(dir) = &args.plots {
        let inputs = [args.scoring.data.as_path(), args.scoring.run.model.as_path()];
        dice_data::atomic::prepare_output_dir(dir, &inputs)
            .map_err(|e| anyhow::anyhow!("--plots {}: {e}", dir.display()))?;
    }
    let data = dice_data::dataset::read_dataset(&args.scoring.data, &options)?;
    super::note_unpredicted_frames(&args.scoring.data, &data);
    predictor.check_dimension(&data)?;
    let truth = data.true_covariances();
    let errors = data.errors();
    // Class name → the indices of its frames.
    let mut classes: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    if let Some(column) = &args.group_by {
        for (i, class) in dice_data::dataset::read_column(&data, column)?.into_iter().enumerate() {
            classes.entry(class).or_default().push(i);
        }
    }

    let batch = args.scoring.run.batch_size;
    // carry_over: label → A_i, for the methods whose R_i is the covariance of e_i − A_i e_{i−1}.
    let (mut all, mut carry_over) = predictor.method_covariances_and_carry_over(&data, &methods, batch)?;
    if args.each_member {
        for m in 1..=predictor.model().meta.ensemble {
            let member = predictor.member(m).expect("m is a member");
            let (mut covs, mut a) = member.method_covariances_and_carry_over(&data, &[], batch)?;
            let label = format!("dice#{m}");
            if let Some(a) = a.remove("dice") {
                carry_over.insert(label.clone(), a);
            }
            all.push((label, covs.swap_remove(0).1));
        }
    }
    let preds = data.predecessors();
    // The per-frame scores of a carry-over model are those of its marginal covariances.
    let per_frame: Vec<Labelled> = all
        .iter()
        .map(|(label, covs)| match carry_over.get(label) {
            Some(a) => (label.clone(), marginal_covariances(a, covs, &preds)),
            None => (label.clone(), covs.clone()),
        })
        .collect();
    let calibration = if args.fit_scale { Some(predictor.calibration()?) } else { None };
    let scales = calibration.as_ref().map(|c| &c.scales);
    let mut rows = score_methods(&errors, truth.as_deref(), &per_frame, scales, &classes)?;
    add_sequence_ll(&mut rows, &all, &carry_over, &data, &preds, &predictor)?;
    if let Some(dir) = &args.plots {
        let positions: Vec<Option<(f64, f64)>> = data.samples.iter().map(|s| s.position).collect();
        dice_plot::evaluation_figures(dir, &errors, &positions, &per_frame, truth.as_deref())?;
        eprintln!("figures written to {}", dir.display());
    }
    if args.scoring.json {
        let report = Report {
            model: predictor.run().path.display().to_string(),
            data: data.source.display().to_string(),
            p: data.p,
            methods: rows,
        };
        crate::out::line(serde_json::to_string_pretty(&report)?)?;
    } else {
        let with_sequence = methods.contains(&Method::ConstantAr1) || !carry_over.is_empty();
        crate::out::line(table(&rows, args.fit_scale, with_sequence).trim_end())?;
        if let Some(column) = &args.group_by {
            crate::out::line(class_table(&rows, column).trim_end())?;
        }
        if let Some(c) = &calibration {
            crate::out::line(format!(
                "(scale: the factor c maximising the LL of c·R on the run's {} split, {} samples; LL@scale: the LL above under c·R)",
                c.split, c.n
            ))?;
        }
    }
    Ok(())
}

/// Each method's joint log-likelihood of the errors in their runs, per sample (issue 47):
/// a run is samples whose motions follow on (`preds`); a per-frame method's R_i
/// scores each error alone (A = 0: its LL again), `constant+ar1` the carry-over model's
/// conditionals log N(e_i − A e_{i−1}; 0, Q), a run's first error under P, and a
/// carry-over network (`carry_over`'s labels) log N(e_i − A_i e_{i−1}; 0, R_i), a
/// run's first error under R_i.
fn add_sequence_ll(
    rows: &mut [MethodScores],
    all: &[Labelled],
    carry_over: &BTreeMap<String, Vec<DMatrix<f64>>>,
    data: &Dataset,
    preds: &[Option<usize>],
    predictor: &Predictor,
) -> Result<()> {
    let errors: Vec<DVector<f64>> = data.samples.iter().map(|s| DVector::from_vec(s.error.clone())).collect();
    let ar1 = match all.iter().any(|(label, _)| *label == Method::ConstantAr1.label()) {
        true => Some(predictor.constant_ar1()?),
        false => None,
    };
    let zero = DMatrix::zeros(data.p, data.p);
    for (row, (label, covs)) in rows.iter_mut().zip(all) {
        let lls = match (&ar1, *label == Method::ConstantAr1.label(), carry_over.get(label)) {
            (Some(m), true, _) => sequence_log_likelihoods(&errors, preds, |_| (m.a(), m.q(), m.stationary())),
            (_, _, Some(a)) => {
                sequence_log_likelihoods(&errors, preds, |i| (a[i].clone(), covs[i].clone(), covs[i].clone()))
            }
            _ => sequence_log_likelihoods(&errors, preds, |i| (zero.clone(), covs[i].clone(), covs[i].clone())),
        };
        let lls = lls.with_context(|| format!("{label}: a covariance that is not positive definite"))?;
        row.sequence_ll = Some(lls.iter().sum::<f64>() / lls.len().max(1) as f64);
    }
    Ok(())
}

/// The comparison table: one row per method (the sequence LL where a sequence model is asked for).
fn table(rows: &[MethodScores], with_scale: bool, with_sequence: bool) -> String {
    let width = rows.iter().map(|r| r.method.len()).max().unwrap_or(6).max(6);
    let mut out = format!(
        "{:<width$} {:>10} {:>10} {:>10} {:>9} {:>7} {:>7} {:>7} {:>8} {:>7}",
        "method", "LL", "LL worst10", "KLD", "NEES", "cov68", "cov95", "cov99", "spearman", "n"
    );
    if with_scale {
        out += &format!(" {:>9} {:>10}", "scale", "LL@scale");
    }
    if with_sequence {
        out += &format!(" {:>10}", "seq LL");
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
        if with_sequence {
            out += &format!(" {:>10}", r.sequence_ll.map(|v| format!("{v:.4}")).unwrap_or_else(|| "-".into()));
        }
        out.push('\n');
    }
    out
}

/// Mean LL (and worst-decile LL) per method and class of frames.
fn class_table(rows: &[MethodScores], column: &str) -> String {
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
