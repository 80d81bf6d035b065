//! `dice predict`: the covariance CSV for data sets, image folders or image files,
//! streamed in chunks (constant memory whatever the number of frames).

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use dice_core::carry_over::carry_over_column_names;
use dice_data::covcsv::CovarianceWriter;
use dice_data::dataset::image_folder;
use dice_data::tum::ReadOptions;
use dice_data::{Dataset, Sample};
use dice_eval::sequence::run_terms;
use dice_train::{MethodInputs, Predictor};

use crate::cli::{Compute, Predict};
use crate::progress;

/// The frames one PATH argument names: a data set (its folder, its labels file or a
/// TUM sequence's rgb.txt, as `eval --data` takes), every image under a folder, or one
/// image (not for a network that reads pairs: one image has no previous frame).
fn frames_of(path: &Path, options: &ReadOptions, frames: usize) -> Result<Dataset> {
    let labels_file = path.is_file() && path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    if labels_file
        || dice_data::dataset::sequence_of_index(path).is_some()
        || path.is_dir() && (path.join("labels.csv").exists() || dice_data::tum::is_sequence(path))
    {
        Ok(dice_data::dataset::read_dataset(path, options)?)
    } else if path.is_dir() {
        Ok(image_folder(path)?)
    } else if path.is_file() && frames > 1 {
        anyhow::bail!(
            "{}: the model reads the pair of frames the odometry aligned; give a folder of frames or a data set",
            path.display()
        )
    } else if path.is_file() {
        let sample = Sample::unlabelled(path.to_path_buf(), None);
        Ok(Dataset {
            root: PathBuf::new(),
            source: path.to_path_buf(),
            p: 0,
            samples: vec![sample],
            mount: None,
            association: None,
            previous_by_row_order: false,
        })
    } else {
        anyhow::bail!("{}: no such file or directory", path.display())
    }
}

pub fn predict(args: Predict, compute: &Compute) -> Result<()> {
    if let Some(path) = &args.output {
        super::refuse_inside_run("-o", path, &args.run.model)?;
    }
    if args.bag.is_none() {
        for (flag, given) in [
            ("--image-topic", args.image_topic.is_some()),
            ("--odometry-topic", args.odometry_topic.is_some()),
            ("--dice-topic", args.dice_topic.is_some()),
        ] {
            if given {
                anyhow::bail!("{flag} is for a bag: give --bag BAG (it reads nothing from PATHs)");
            }
        }
    }
    let mut predictor = super::open_predictor(&args.run, compute)?;
    if let Some(method) = args.method {
        predictor = predictor.with_method(method)?;
    }
    if let Some(m) = args.member {
        let n = predictor.model().meta.ensemble;
        predictor = predictor.member(m).with_context(|| {
            format!("--member {m}: {} is an ensemble of {n} (members 1 to {n})", args.run.model.display())
        })?;
    }
    if let Some(bag) = &args.bag {
        return super::predict_bag::predict_bag(&args, bag, &predictor);
    }
    let options = {
        let one = match args.paths.as_slice() {
            [one] => Some(one.as_path()),
            _ => None,
        };
        super::read_options_for_run(&args.data_options, &predictor, one)?
    };
    let sets =
        args.paths.iter().map(|p| frames_of(p, &options, predictor.input_frames())).collect::<Result<Vec<_>>>()?;
    refuse_shared_names(&sets, &args.paths)?;
    for (set, path) in sets.iter().zip(&args.paths) {
        super::note_unpredicted_frames(path, set);
        // p = 0: frames without labels (an image folder or file), which any model predicts.
        if set.p != 0 && set.p != predictor.p() {
            anyhow::bail!(
                "{}: its errors are {}-dimensional but the model in {} predicts {p}x{p} covariances",
                path.display(),
                set.p,
                args.run.model.display(),
                p = predictor.p()
            );
        }
        if set.p == 0 && args.data_options.frames.is_some() {
            anyhow::bail!(
                "--frames selects samples of a data set; {} is image files, each predicted: give the files wanted",
                path.display()
            );
        }
    }
    // Each set's bounds and shifts where the method takes them, read (and matched to the
    // frames) before any frame is predicted.
    let (bound, shift) = predictor.method_inputs();
    predictor.check_method_inputs(bound, shift)?;
    let inputs = sets.iter().map(|set| predictor.method_inputs_of(set)).collect::<Result<Vec<_>, _>>()?;
    let total: usize = sets.iter().map(Dataset::len).sum();
    let write_all = |out: &mut dyn Write| -> Result<()> {
        // A carry-over model's A_i (a_j_k, row-major), then the guard's familiarity.
        let mut extra = if predictor.has_carry_over() { carry_over_column_names(predictor.p()) } else { Vec::new() };
        if predictor.has_guard() {
            extra.push("familiarity".into());
        }
        let extra: Vec<&str> = extra.iter().map(String::as_str).collect();
        let mut csv = CovarianceWriter::with_extra(out, predictor.p(), &extra)?;
        let pb = progress::bar(total as u64, "predicting");
        for (set, inputs) in sets.iter().zip(&inputs) {
            predict_into(&predictor, set, inputs, args.run.batch_size, &mut csv, &pb)?;
        }
        pb.finish_and_clear();
        csv.finish()?;
        Ok(())
    };
    match &args.output {
        Some(path) => {
            let mut failure = None;
            dice_data::atomic::write_atomic_with(path, |file| {
                let mut file = std::io::BufWriter::new(file);
                if let Err(e) = write_all(&mut file) {
                    failure = Some(e);
                    return Err(std::io::Error::other("prediction failed"));
                }
                file.flush()
            })
            .map_err(|e| failure.take().unwrap_or_else(|| anyhow::Error::new(e)))
            .with_context(|| format!("writing {}", path.display()))?;
            eprintln!("wrote {total} covariances to {}", path.display());
        }
        None => write_all(&mut std::io::stdout().lock()).context("writing the covariances to stdout")?,
    }
    Ok(())
}

/// Writes the covariances of `set`'s frames by the predictor's method: each frame's
/// R (guarded, with the guard) combined with its bound and shift (`inputs`, from the
/// data set's files where the method takes them: [`Predictor::combine`]).
fn predict_into(
    predictor: &Predictor,
    set: &Dataset,
    inputs: &MethodInputs,
    batch: usize,
    csv: &mut CovarianceWriter<&mut dyn Write>,
    pb: &indicatif::ProgressBar,
) -> Result<()> {
    // A carry-over model's rows: where a run starts (no sample before it in the set whose
    // frame its motion starts from; a loose image file), A = 0 and R the stationary
    // covariance of the network's (A, R), so that the file is the whole model.
    let preds = set.predecessors();
    predictor.for_each_chunk(set, batch, |start, _, covs| -> Result<()> {
        // With the guard: its covariances, and each frame's φ as the last column; before
        // it, a carry-over model's A_i.
        let mut carry_over = covs.carry_over;
        let (mut covs, phi) = covs.guarded.unwrap_or((covs.dice, Vec::new()));
        let n = covs.len();
        if !carry_over.is_empty() {
            run_terms(&mut carry_over, &mut covs, &preds[start..start + n]);
        }
        for (k, r) in covs.into_iter().enumerate() {
            let (bound, shift) = inputs.of(start + k);
            let mut extra: Vec<f64> = carry_over.get(k).map_or(Vec::new(), |a| a.transpose().as_slice().to_vec());
            extra.extend(phi.get(k));
            csv.write(&set.frame_name(start + k), &predictor.combine(r, bound, shift)?, &extra)?;
        }
        pb.inc(n as u64);
        Ok(())
    })
}

/// Fails if two of the PATHs give a frame the same name in the CSV (two folders
/// that hold the same relative path, or one PATH given twice): the rows could not be
/// told apart.
fn refuse_shared_names(sets: &[Dataset], paths: &[PathBuf]) -> Result<()> {
    let mut seen = std::collections::HashMap::new();
    for (set, path) in sets.iter().zip(paths) {
        for i in 0..set.len() {
            if let Some(first) = seen.insert(set.frame_name(i), path) {
                if first == path {
                    anyhow::bail!(
                        "{}: the frame `{}` would be predicted twice (the PATH given twice?)",
                        path.display(),
                        set.frame_name(i)
                    );
                }
                anyhow::bail!(
                    "{} and {} both hold a frame named `{}`: the CSV's rows could not be told apart; \
                     predict them into separate files",
                    first.display(),
                    path.display(),
                    set.frame_name(i)
                );
            }
        }
    }
    Ok(())
}
