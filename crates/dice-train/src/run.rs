//! The run directory: everything a trained model needs later, so that `eval`
//! and `predict` take nothing but the directory.
//!
//! ```text
//! RUN/config.json        the effective training config (flags applied, data path absolute)
//! RUN/model.json         the model's metadata (architecture, p, error scaling)
//! RUN/model.bpk          the weights of the best epoch (lowest validation NLL)
//! RUN/constant.json      the constant-covariance baseline fitted on the training split
//! RUN/cello.json         the CELLO baseline (training split, tuned on the validation split)
//! RUN/calibration.json   each method's LL-maximising scale on the validation split
//! RUN/familiarity.json   the familiarity guard's summary of the training split
//! RUN/member-M/          ensemble members 2, 3, …: each a run directory of its own
//!                        (model.bpk, metrics.csv, checkpoint, manifest)
//! RUN/metrics.csv        one row per epoch: epoch,train_nll,val_nll,val_kld,seconds
//! RUN/checkpoint.json    the state after the last complete epoch, naming its files:
//! RUN/checkpoint-NNNNNN/ weights.bpk, optimizer.bpk and best.bpk (the best weights so far)
//! ```
//! Every file is written atomically (a temporary file renamed into place), a
//! checkpoint's files are complete before `checkpoint.json` points at them, and
//! `model.bpk` is published from the committed checkpoint
//! ([`RunDir::save_checkpoint`] gives the order), so a training killed at any
//! moment resumes from its last complete epoch.
//!
//! Crash points for [`dice_data::atomic::crash_point`] (`DICE_CRASH_AT`):
//! `batch` (after each optimiser step), `checkpoint:weights`,
//! `checkpoint:optimizer`, `checkpoint:best`, `tmp:checkpoint.json`,
//! `checkpoint:committed`, `publish:model.bpk`, `tmp:metrics.csv`.
//!
//! Integrity: `manifest.json` records the SHA-256 and size of every file above
//! except `metrics.csv` and the checkpoint (whose files are recorded in
//! `checkpoint.json`), and [`RunDir::open`] refuses a run whose files do not
//! match it: a truncated or bit-flipped model is never loaded. A training holds
//! `RUN/lock` (its process id) so that a second training into the same
//! directory is refused; a lock left by a killed process is taken over.

use dice_core::FileError;
use std::path::{Path, PathBuf};

use burn::optim::ModuleOptimizer;
use dice_data::atomic::{crash_point, is_temporary, write_atomic, write_atomic_with};
use dice_model::DiceNet;
use dice_model::trained::{load_weights, member_dir, meta_path, save_weights, weights_path};
use serde::{Deserialize, Serialize, de::DeserializeOwned};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;

use crate::TrainError;
use crate::fit::MetricsRow;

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

/// Version of `manifest.json`.
pub const MANIFEST_VERSION: u32 = 1;

/// What `manifest.json` holds.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// [`MANIFEST_VERSION`].
    pub format_version: u32,
    /// File name → (SHA-256, bytes).
    pub files: BTreeMap<String, (String, u64)>,
}

/// The SHA-256 (hex) and size of a file.
pub fn file_digest(path: &Path) -> Result<(String, u64), TrainError> {
    let bytes = std::fs::read(path).map_err(|e| TrainError::File(FileError::Io(path.to_path_buf(), e)))?;
    Ok((format!("{:x}", Sha256::digest(&bytes)), bytes.len() as u64))
}

/// Holds a run directory's lock while alive.
#[derive(Debug)]
pub struct RunLock {
    path: PathBuf,
}

impl Drop for RunLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// A run directory.
#[derive(Clone, Debug)]
pub struct RunDir {
    /// Its path.
    pub path: PathBuf,
}

impl RunDir {
    /// Creates a new run directory; refuses one that already holds trained weights or a
    /// checkpoint (a run that failed before its first epoch can be started again).
    pub fn create(path: &Path) -> Result<Self, TrainError> {
        let run = Self { path: path.to_path_buf() };
        for existing in [weights_path(path), run.file("checkpoint.json")] {
            if existing.exists() {
                return Err(TrainError::File(FileError::File(
                    path.to_path_buf(),
                    format!(
                        "already holds a run ({} exists); choose another --out, or continue it with --resume",
                        existing.display()
                    ),
                )));
            }
        }
        std::fs::create_dir_all(path).map_err(|e| TrainError::File(FileError::Io(path.to_path_buf(), e)))?;
        Ok(run)
    }

    /// Opens an existing run directory that holds a trained model.
    pub fn open(path: &Path) -> Result<Self, TrainError> {
        if !path.is_dir() {
            return Err(TrainError::File(FileError::File(path.to_path_buf(), "no such run directory".into())));
        }
        let meta = meta_path(path);
        if !meta.exists() {
            return Err(TrainError::File(FileError::File(
                path.to_path_buf(),
                "not a run directory (no model.json); give the --out of a `dice train`".into(),
            )));
        }
        let run = Self { path: path.to_path_buf() };
        run.verify()?;
        for m in 2.. {
            let member = run.member(m);
            if !member.path.is_dir() {
                break;
            }
            member.verify()?;
        }
        Ok(run)
    }

    /// Ensemble member `m`'s run directory (1-based; the first is this one).
    pub fn member(&self, m: usize) -> RunDir {
        RunDir { path: member_dir(&self.path, m) }
    }

    /// Checks every file recorded in `manifest.json` against its checksum and size.
    pub fn verify(&self) -> Result<(), TrainError> {
        let manifest = self.manifest()?;
        if manifest.format_version != MANIFEST_VERSION {
            return Err(TrainError::File(FileError::File(
                self.file("manifest.json"),
                format!("format version {} (this dice reads version {MANIFEST_VERSION})", manifest.format_version),
            )));
        }
        for (name, (sha, bytes)) in &manifest.files {
            let path = self.file(name);
            if !path.exists() {
                return Err(TrainError::File(FileError::File(path, "missing (manifest.json records it)".into())));
            }
            let (got_sha, got_bytes) = file_digest(&path)?;
            if got_bytes != *bytes {
                return Err(TrainError::File(FileError::File(
                    path,
                    format!("{got_bytes} bytes, manifest.json records {bytes}: the file is truncated or was replaced"),
                )));
            }
            if got_sha != *sha {
                return Err(TrainError::File(FileError::File(
                    path,
                    "checksum mismatch with manifest.json: the file is corrupt or was changed after training".into(),
                )));
            }
        }
        Ok(())
    }

    fn manifest(&self) -> Result<Manifest, TrainError> {
        let path = self.file("manifest.json");
        if !path.exists() {
            return Err(TrainError::File(FileError::File(
                self.path.clone(),
                "no manifest.json: the run is incomplete or was made by another tool".into(),
            )));
        }
        self.read_json("manifest.json")
    }

    /// Records `name`'s current checksum in `manifest.json`.
    fn record(&self, name: &str) -> Result<(), TrainError> {
        let mut manifest = if self.file("manifest.json").exists() {
            self.manifest()?
        } else {
            Manifest { format_version: MANIFEST_VERSION, ..Default::default() }
        };
        manifest.files.insert(name.to_string(), file_digest(&self.file(name))?);
        self.write_json_unrecorded("manifest.json", &manifest)
    }

    /// Takes the run's lock, refusing while another live process holds it.
    pub fn lock(&self) -> Result<RunLock, TrainError> {
        let path = self.file("lock");
        for _ in 0..2 {
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    use std::io::Write;
                    write!(f, "{}", std::process::id())
                        .map_err(|e| TrainError::File(FileError::Io(path.clone(), e)))?;
                    return Ok(RunLock { path });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let holder = std::fs::read_to_string(&path).unwrap_or_default();
                    let alive =
                        holder.trim().parse::<u32>().is_ok_and(|pid| Path::new(&format!("/proc/{pid}")).exists());
                    if alive {
                        return Err(TrainError::File(FileError::File(
                            self.path.clone(),
                            format!("another dice (process {}) is training into this directory", holder.trim()),
                        )));
                    }
                    // Left by a process that no longer runs: take it over.
                    let _ = std::fs::remove_file(&path);
                }
                Err(e) => return Err(TrainError::File(FileError::Io(path, e))),
            }
        }
        Err(TrainError::File(FileError::File(path, "cannot take the lock".into())))
    }

    /// A file in the run directory.
    pub fn file(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    /// Writes `value` as pretty JSON to `name`, atomically, and records it in the manifest.
    pub fn write_json<T: Serialize>(&self, name: &str, value: &T) -> Result<(), TrainError> {
        self.write_json_unrecorded(name, value)?;
        self.record(name)
    }

    fn write_json_unrecorded<T: Serialize>(&self, name: &str, value: &T) -> Result<(), TrainError> {
        let path = self.file(name);
        let mut text = serde_json::to_string_pretty(value).expect("serialisable");
        text.push('\n');
        write_atomic(&path, text.as_bytes()).map_err(|e| TrainError::File(FileError::Io(path, e)))
    }

    /// Reads JSON from `name`.
    pub fn read_json<T: DeserializeOwned>(&self, name: &str) -> Result<T, TrainError> {
        let path = self.file(name);
        let text = std::fs::read_to_string(&path).map_err(|e| TrainError::File(FileError::Io(path.clone(), e)))?;
        serde_json::from_str(&text).map_err(|e| TrainError::File(FileError::File(path, format!("not valid: {e}"))))
    }

    /// Rewrites `metrics.csv` from `rows`.
    pub fn write_metrics(&self, rows: &[MetricsRow]) -> Result<(), TrainError> {
        let mut w = csv::Writer::from_writer(Vec::new());
        w.write_record(["epoch", "train_nll", "val_nll", "val_kld", "seconds"]).expect("in memory");
        let opt = |v: Option<f64>| v.map(|v| format!("{v:.6}")).unwrap_or_default();
        for r in rows {
            w.write_record([
                r.epoch.to_string(),
                format!("{:.6}", r.train_nll),
                opt(r.val_nll),
                opt(r.val_kld),
                format!("{:.3}", r.seconds),
            ])
            .expect("in memory");
        }
        let path = self.file("metrics.csv");
        let bytes = w.into_inner().expect("in memory");
        write_atomic(&path, &bytes).map_err(|e| TrainError::File(FileError::Io(path, e)))
    }

    /// Saves the checkpoint of the epoch just completed, then publishes its best model.
    ///
    /// Order (each step atomic, so a kill between any two leaves a consistent run):
    /// 1. `checkpoint-NNNNNN/` gets `weights.bpk`, `optimizer.bpk` and `best.bpk` (the
    ///    best weights so far: `net` if this epoch `improved`, else the previous
    ///    checkpoint's, hard-linked);
    /// 2. `checkpoint.json` is renamed into place: the commit point;
    /// 3. `model.bpk` is made a copy of `best.bpk` and recorded in the manifest
    ///    ([`RunDir::publish_best`], repeated on resume should a kill interrupt it);
    /// 4. older checkpoint directories are removed.
    ///
    /// `metrics.csv` is rewritten after it (and again on resume).
    ///
    /// A failed write (a full disk) removes the half-made directory and leaves the
    /// previous checkpoint and model as they were.
    pub fn save_checkpoint(
        &self,
        net: &DiceNet,
        optim: &ModuleOptimizer,
        state: &mut TrainState,
        improved: bool,
    ) -> Result<(), TrainError> {
        let name = format!("checkpoint-{:06}", state.epochs_done);
        let dir = self.file(&name);
        let previous_best = state.checkpoint_dir.as_ref().map(|d| self.file(d).join("best.bpk"));
        let written = self.write_checkpoint_files(&dir, net, optim, improved, previous_best.as_deref());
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
        self.write_json_unrecorded("checkpoint.json", &next)?;
        *state = next;
        crash_point("checkpoint:committed");
        self.publish_best(state)?;
        self.remove_stale_files(state);
        Ok(())
    }

    /// Step 1 of [`RunDir::save_checkpoint`]: the checkpoint's files and their SHA-256.
    fn write_checkpoint_files(
        &self,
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
    fn publish_best(&self, state: &TrainState) -> Result<(), TrainError> {
        let (Some(dir), Some(sha)) = (&state.checkpoint_dir, state.checkpoint_sha256.get("best.bpk")) else {
            return Ok(());
        };
        let model = weights_path(&self.path);
        if !model.exists() || file_digest(&model)?.0 != *sha {
            let best = self.file(dir).join("best.bpk");
            write_atomic_with(&model, |tmp| {
                std::fs::copy(&best, tmp).and_then(|_| std::fs::File::open(tmp)?.sync_all())
            })
            .map_err(|e| TrainError::File(FileError::Io(model.clone(), e)))?;
            crash_point("publish:model.bpk");
        }
        let recorded = self.file("manifest.json").exists()
            && self.manifest()?.files.get("model.bpk").is_some_and(|(s, _)| s == sha);
        if !recorded {
            self.record("model.bpk")?;
        }
        Ok(())
    }

    /// Removes what a killed process may have left: checkpoint directories other
    /// than `state`'s and temporary files. Only called while holding the lock.
    fn remove_stale_files(&self, state: &TrainState) {
        let current = state.checkpoint_dir.as_deref().unwrap_or_default();
        let mut dirs = vec![self.path.clone()];
        dirs.extend(state.checkpoint_dir.as_ref().map(|d| self.file(d)));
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

    /// Loads the last checkpoint into `net` and `optim` and repairs what a kill
    /// after it left unfinished (publishing its best model, rewriting
    /// `metrics.csv`, removing stale files).
    pub fn load_checkpoint(
        &self,
        net: DiceNet,
        optim: ModuleOptimizer,
    ) -> Result<(DiceNet, ModuleOptimizer, TrainState), TrainError> {
        let state: TrainState = self.read_json("checkpoint.json")?;
        let dir = self.file(state.checkpoint_dir.as_deref().unwrap_or_default());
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
        self.publish_best(&state)?;
        self.write_metrics(&state.rows)?;
        self.remove_stale_files(&state);
        Ok((net, optim, state))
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
