//! Checkpoints of a run directory ([`dice_data::run::RunDir`]): the state after
//! each complete epoch (`checkpoint.json`, [`TrainState`]), the network's and
//! optimiser's weights beside it, and the publication of the best model, in an
//! order that survives a kill at any moment ([`save_checkpoint`]).

use std::collections::BTreeMap;
use std::path::Path;

use burn::optim::ModuleOptimizer;
use dice_core::FileError;
use dice_core::layout::weights_path;
use dice_data::atomic::{crash_point, is_temporary, write_atomic_with};
use dice_data::run::{MetricsRow, RunDir, file_digest};
use dice_model::DiceNet;
use dice_model::trained::{load_weights, save_weights};
use serde::{Deserialize, Serialize};

use crate::TrainError;

/// Where training stands after a complete epoch (`checkpoint.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Epochs completed.
    pub epochs_done: usize,
    /// Lowest validation NLL so far and its epoch (1-based).
    pub best: Option<(f64, usize)>,
    /// The metrics of every completed epoch.
    pub rows: Vec<MetricsRow>,
    /// The checkpoint directory holding this epoch's weights and optimiser state.
    pub checkpoint_dir: Option<String>,
    /// SHA-256 of the checkpoint's files, by name.
    #[serde(default)]
    pub checkpoint_sha256: BTreeMap<String, String>,
}

impl TrainState {
    /// Whether no epoch is left: `epochs` are done, or `patience` epochs have passed
    /// without a better one.
    pub fn finished(&self, epochs: usize, patience: Option<usize>) -> bool {
        let out_of_patience =
            matches!((patience, self.best), (Some(p), Some((_, best))) if self.epochs_done >= best + p);
        self.epochs_done >= epochs || out_of_patience
    }
}

/// Saves the checkpoint of the epoch just completed, then publishes its best model.
///
/// Order (each step atomic, so a kill between any two leaves a consistent run):
/// 1. `checkpoint-NNNNNN/` gets `weights.bpk`, `optimizer.bpk` and `best.bpk` (the
///    best weights so far: `net` if this epoch `improved`, else the previous
///    checkpoint's, hard-linked);
/// 2. `checkpoint.json` is renamed into place: the commit point;
/// 3. `model.bpk` is made a copy of `best.bpk` and recorded in the manifest
///    ([`publish_best`], repeated on resume should a kill interrupt it);
/// 4. older checkpoint directories are removed.
///
/// `metrics.csv` is rewritten after it (and again on resume).
///
/// A failed write (a full disk) removes the half-made directory and leaves the
/// previous checkpoint and model as they were.
pub fn save_checkpoint(
    run: &RunDir,
    net: &DiceNet,
    optim: &ModuleOptimizer,
    state: &mut TrainState,
    improved: bool,
) -> Result<(), TrainError> {
    let name = format!("checkpoint-{:06}", state.epochs_done);
    let dir = run.file(&name);
    let previous_best = state.checkpoint_dir.as_ref().map(|d| run.file(d).join("best.bpk"));
    let written = write_checkpoint_files(&dir, net, optim, improved, previous_best.as_deref());
    let digests = match written {
        Ok(d) => d,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&dir);
            return Err(e);
        }
    };
    let mut next = state.clone();
    next.checkpoint_dir = Some(name);
    next.checkpoint_sha256 = digests;
    run.write_json_unrecorded("checkpoint.json", &next)?;
    *state = next;
    crash_point("checkpoint:committed");
    publish_best(run, state)?;
    remove_stale_files(run, state);
    Ok(())
}

/// Loads the last checkpoint into `net` and `optim` and repairs what a kill
/// after it left unfinished (publishing its best model, rewriting
/// `metrics.csv`, removing stale files).
pub fn load_checkpoint(
    run: &RunDir,
    net: DiceNet,
    optim: ModuleOptimizer,
) -> Result<(DiceNet, ModuleOptimizer, TrainState), TrainError> {
    let state: TrainState = run.read_json("checkpoint.json")?;
    let dir = run.file(state.checkpoint_dir.as_deref().unwrap_or_default());
    for (f, sha) in &state.checkpoint_sha256 {
        if file_digest(&dir.join(f))?.0 != *sha {
            return Err(TrainError::File(FileError::File(
                dir.join(f),
                "checksum mismatch with checkpoint.json: the checkpoint is corrupt".into(),
            )));
        }
    }
    let net = load_weights(net, &dir.join("weights.bpk"))?;
    let opt_path = dir.join("optimizer.bpk");
    let optim = optim.load(&opt_path).map_err(|e| {
        TrainError::File(FileError::File(opt_path.clone(), format!("cannot load the optimiser state: {e:?}")))
    })?;
    publish_best(run, &state)?;
    run.write_metrics(&state.rows)?;
    remove_stale_files(run, &state);
    Ok((net, optim, state))
}

/// Step 1 of [`save_checkpoint`]: the checkpoint's files and their SHA-256.
fn write_checkpoint_files(
    dir: &Path,
    net: &DiceNet,
    optim: &ModuleOptimizer,
    improved: bool,
    previous_best: Option<&Path>,
) -> Result<BTreeMap<String, String>, TrainError> {
    std::fs::create_dir_all(dir).map_err(|e| TrainError::File(FileError::Io(dir.to_path_buf(), e)))?;
    save_weights(net, &dir.join("weights.bpk"))?;
    crash_point("checkpoint:weights");
    let opt_path = dir.join("optimizer.bpk");
    optim
        .save(&opt_path)
        .map_err(|e| TrainError::File(FileError::Io(opt_path.clone(), std::io::Error::other(format!("{e:?}")))))?;
    crash_point("checkpoint:optimizer");
    let best = dir.join("best.bpk");
    match previous_best.filter(|_| !improved) {
        None => save_weights(net, &best)?,
        Some(prev) => {
            let _ = std::fs::remove_file(&best);
            std::fs::hard_link(prev, &best)
                .or_else(|_| std::fs::copy(prev, &best).map(drop))
                .map_err(|e| TrainError::File(FileError::Io(best.clone(), e)))?;
        }
    }
    crash_point("checkpoint:best");
    ["weights.bpk", "optimizer.bpk", "best.bpk"]
        .iter()
        .map(|f| Ok((f.to_string(), file_digest(&dir.join(f))?.0)))
        .collect()
}

/// Makes `model.bpk` the checkpoint's `best.bpk` and records it in the manifest,
/// unless both already agree with the checkpoint.
fn publish_best(run: &RunDir, state: &TrainState) -> Result<(), TrainError> {
    let (Some(dir), Some(sha)) = (&state.checkpoint_dir, state.checkpoint_sha256.get("best.bpk")) else {
        return Ok(());
    };
    let model = weights_path(&run.path);
    if !model.exists() || file_digest(&model)?.0 != *sha {
        let best = run.file(dir).join("best.bpk");
        write_atomic_with(&model, |f| std::io::copy(&mut std::fs::File::open(&best)?, f).map(drop))
            .map_err(|e| TrainError::File(FileError::Io(model.clone(), e)))?;
        crash_point("publish:model.bpk");
    }
    let recorded =
        run.file("manifest.json").exists() && run.manifest()?.files.get("model.bpk").is_some_and(|(s, _)| s == sha);
    if !recorded {
        run.record("model.bpk")?;
    }
    Ok(())
}

/// Removes what a killed process may have left: checkpoint directories other
/// than `state`'s and temporary files. Only called while holding the lock.
fn remove_stale_files(run: &RunDir, state: &TrainState) {
    let current = state.checkpoint_dir.as_deref().unwrap_or_default();
    let mut dirs = vec![run.path.clone()];
    dirs.extend(state.checkpoint_dir.as_ref().map(|d| run.file(d)));
    for dir in dirs {
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for path in entries.filter_map(|e| e.ok()).map(|e| e.path()) {
            let name = path.file_name().unwrap_or_default().to_string_lossy().into_owned();
            if is_temporary(&path) {
                let _ = std::fs::remove_file(&path);
            } else if name.starts_with("checkpoint-") && name != current && path.is_dir() {
                let _ = std::fs::remove_dir_all(&path);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_is_finished_after_its_epochs_or_its_patience() {
        let state = |epochs_done, best| TrainState { epochs_done, best, ..Default::default() };
        assert!(!state(0, None).finished(10, Some(3)));
        assert!(!state(9, Some((1.0, 7))).finished(10, Some(3)));
        assert!(state(10, Some((1.0, 7))).finished(10, Some(3)), "all epochs done");
        assert!(state(8, Some((1.0, 5))).finished(10, Some(3)), "3 epochs since the best");
        assert!(!state(8, Some((1.0, 5))).finished(10, None), "no patience");
        assert!(!state(8, Some((1.0, 5))).finished(20, Some(4)));
    }
}
