//! `dice predict`: the covariance CSV for data sets, image folders or image files,
//! streamed in chunks (constant memory whatever the number of frames).

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use dice_data::covcsv::CovarianceWriter;
use dice_data::dataset::image_folder;
use dice_data::{Dataset, Sample};
use dice_train::Predictor;
use dice_train::{add_shift_terms, frame_key, mix_with_bounds, shift_terms};
use nalgebra::DMatrix;

use crate::cli::{Compute, Predict};
use crate::progress;

/// The frames one PATH argument names: a data set (its folder, its labels file or a
/// TUM sequence's rgb.txt, as `eval --data` takes), every image under a folder, or one
/// image (not for a network that reads pairs: one image has no previous frame).
fn frames_of(path: &Path, args: &Predict, frames: usize) -> Result<Dataset> {
    let labels_file = path.is_file() && path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    if labels_file
        || dice_data::dataset::sequence_of_index(path).is_some()
        || path.is_dir() && (path.join("labels.csv").exists() || dice_data::tum::is_sequence(path))
    {
        super::read_dataset(path, &args.data_options)
    } else if path.is_dir() {
        Ok(image_folder(path)?)
    } else if path.is_file() && frames > 1 {
        anyhow::bail!(
            "{}: the model reads the pair of frames the odometry aligned; give a folder of frames or a data set",
            path.display()
        )
    } else if path.is_file() {
        let sample = Sample::unlabelled(path.to_path_buf(), None);
        Ok(Dataset { root: PathBuf::new(), source: path.to_path_buf(), p: 0, samples: vec![sample] })
    } else {
        anyhow::bail!("{}: no such file or directory", path.display())
    }
}

pub fn predict(args: Predict, compute: &Compute) -> Result<()> {
    let mut predictor = super::open_predictor(&args.run, compute)?;
    if let Some(m) = args.member {
        let n = predictor.model().meta.ensemble;
        predictor = predictor.member(m).with_context(|| {
            format!("--member {m}: {} is an ensemble of {n} (members 1 to {n})", args.run.model.display())
        })?;
    }
    predictor.check_shift_given(args.robust_shift)?;
    let sets = args.paths.iter().map(|p| frames_of(p, &args, predictor.input_frames())).collect::<Result<Vec<_>>>()?;
    refuse_shared_names(&sets, &args.paths)?;
    let total: usize = sets.iter().map(Dataset::len).sum();
    let write_all = |out: &mut dyn Write| -> Result<()> {
        let extra: &[&str] = if predictor.has_guard() { &["familiarity"] } else { &[] };
        let mut csv = CovarianceWriter::with_extra(out, predictor.p(), extra)?;
        let pb = progress::bar(total as u64, "predicting");
        for set in &sets {
            let bounds = if args.cramer_rao { Some(predictor.mixed_bounds(set)?) } else { None };
            let shifts = if args.robust_shift { Some(shift_terms(set)?) } else { None };
            let additions = Additions { scaled_bounds: bounds.as_deref(), shift_terms: shifts.as_deref() };
            predict_into(&predictor, set, additions, args.run.batch_size, &mut csv, &pb)?;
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
        None => write_all(&mut std::io::stdout().lock())?,
    }
    Ok(())
}

/// What is combined with dice's covariances of a data set's frames, each per frame.
struct Additions<'a> {
    /// c·B_i, mixed in as ½(R_i + c·B_i).
    scaled_bounds: Option<&'a [DMatrix<f64>]>,
    /// δ_i δ_iᵀ, added.
    shift_terms: Option<&'a [DMatrix<f64>]>,
}

/// Writes the covariances of `set`'s frames: dice's, guarded ones with the guard, with
/// `scaled_bounds` the mixture ½(R_i + c·B_i), and with `shift_terms` plus δ_i δ_iᵀ.
fn predict_into(
    predictor: &Predictor,
    set: &Dataset,
    additions: Additions,
    batch: usize,
    csv: &mut CovarianceWriter<&mut dyn Write>,
    pb: &indicatif::ProgressBar,
) -> Result<()> {
    predictor.for_each_chunk(set, batch, |start, _, covs| -> Result<()> {
        // With the guard: its covariances, and each frame's φ as the extra column.
        let (mut covs, phi) = covs.guarded.unwrap_or((covs.dice, Vec::new()));
        let chunk = start..start + covs.len();
        if let Some(bounds) = additions.scaled_bounds {
            covs = mix_with_bounds(&covs, &bounds[chunk.clone()]);
        }
        if let Some(terms) = additions.shift_terms {
            covs = add_shift_terms(covs, &terms[chunk]);
        }
        for (k, r) in covs.iter().enumerate() {
            csv.write(&frame_key(set, start + k), r, phi.get(k..=k).unwrap_or(&[]))?;
        }
        pb.inc(covs.len() as u64);
        Ok(())
    })
}

/// Fails if two of the PATHs give a frame the same name in the CSV (two folders
/// that hold the same relative path): the rows could not be told apart.
fn refuse_shared_names(sets: &[Dataset], paths: &[PathBuf]) -> Result<()> {
    let mut seen = std::collections::HashMap::new();
    for (set, path) in sets.iter().zip(paths) {
        for i in 0..set.len() {
            if let Some(first) = seen.insert(frame_key(set, i), path)
                && first != path
            {
                anyhow::bail!(
                    "{} and {} both hold a frame named `{}`: the CSV's rows could not be told apart; \
                     predict them into separate files",
                    first.display(),
                    path.display(),
                    frame_key(set, i)
                );
            }
        }
    }
    Ok(())
}
