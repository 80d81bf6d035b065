//! `dice eval`: the model and the baselines asked for, scored on one data set.

use anyhow::{Context, Result, bail};
use dice_eval::baseline::{ConstantBaseline, Method, match_frames};
use dice_eval::covcsv::read_covariances;
use dice_eval::metrics::{Scores, score};
use dice_model::TrainedModel;
use dice_train::RunDir;
use nalgebra::DMatrix;
use serde::Serialize;

use crate::backend;
use crate::cli::{Compute, Eval};

#[derive(Serialize)]
struct Row {
    method: String,
    #[serde(flatten)]
    scores: Scores,
}

#[derive(Serialize)]
struct Report {
    model: String,
    data: String,
    p: usize,
    methods: Vec<Row>,
}

pub fn eval(args: Eval, compute: &Compute) -> Result<()> {
    let methods = args
        .baseline
        .iter()
        .filter(|b| !b.trim().is_empty())
        .map(|b| Method::parse(b).map_err(anyhow::Error::msg))
        .collect::<Result<Vec<_>>>()?;
    let device = backend::device(compute.backend, compute.threads)?;
    let run = RunDir::open(&args.model)?;
    let model = TrainedModel::load(&run.path, &device)?;
    let data = super::read_dataset(&args.data, &args.data_options)?;
    super::check_dimension(&model, &data, &run.path)?;
    let truth: Option<Vec<DMatrix<f64>>> =
        data.has_true_cov().then(|| data.samples.iter().map(|s| s.true_cov.clone().unwrap()).collect());
    let errors: Vec<Vec<f64>> = data.samples.iter().map(|s| s.error.clone()).collect();
    let frames: Vec<String> = (0..data.len()).map(|i| super::frame_key(&data, i)).collect();

    let mut dice = Vec::with_capacity(data.len());
    super::predict_dataset(&model, &data, args.batch_size, |_, covs| {
        dice.extend(covs);
        Ok(())
    })?;
    let mut rows = vec![Row { method: "dice".into(), scores: score(&errors, &dice, truth.as_deref())? }];
    for m in &methods {
        let covs = match m {
            Method::Constant => {
                let c: ConstantBaseline = run.read_json("constant.json")?;
                vec![c.matrix(); data.len()]
            }
            Method::Oracle => match &truth {
                Some(t) => t.clone(),
                None => bail!("the oracle baseline needs the true covariance (cov_i_j columns) in {}", data.source.display()),
            },
            Method::File(path) => {
                let (p, map) = read_covariances(path)?;
                if p != data.p {
                    bail!("{} holds {p}x{p} covariances but the data's errors are {}-dimensional", path.display(), data.p);
                }
                match_frames(path, &map, &frames)?
            }
        };
        let scores = score(&errors, &covs, truth.as_deref()).with_context(|| format!("scoring {}", m.label()))?;
        rows.push(Row { method: m.label(), scores });
    }
    if args.json {
        let report = Report { model: run.path.display().to_string(), data: data.source.display().to_string(), p: data.p, methods: rows };
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", table(&rows));
    }
    Ok(())
}

/// The comparison table: one row per method.
fn table(rows: &[Row]) -> String {
    let width = rows.iter().map(|r| r.method.len()).max().unwrap_or(6).max(6);
    let mut out = format!(
        "{:<width$} {:>10} {:>10} {:>9} {:>7} {:>7} {:>7} {:>7}\n",
        "method", "LL", "KLD", "NEES", "cov68", "cov95", "cov99", "n"
    );
    for r in rows {
        let s = &r.scores;
        let kld = s.kld.map(|k| format!("{k:.4}")).unwrap_or_else(|| "-".into());
        out += &format!(
            "{:<width$} {:>10.4} {:>10} {:>9.3} {:>7.3} {:>7.3} {:>7.3} {:>7}\n",
            r.method, s.ll, kld, s.nees, s.coverage[0], s.coverage[1], s.coverage[2], s.n
        );
    }
    out
}
