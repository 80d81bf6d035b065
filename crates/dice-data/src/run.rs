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
//! (`dice-train`'s `Checkpoints::save_checkpoint` gives the order), so a training killed at any
//! moment resumes from its last complete epoch.
//!
//! Crash points for [`crate::atomic::crash_point`] (`DICE_CRASH_AT`):
//! `batch` (after each optimiser step), `checkpoint:weights`,
//! `checkpoint:optimizer`, `checkpoint:best`, `tmp:checkpoint.json`,
//! `checkpoint:committed`, `publish:model.bpk`, `tmp:metrics.csv`, and `written:NAME`
//! (a run JSON file replaced, its digest still pending in the manifest).
//!
//! Integrity: `manifest.json` records the SHA-256 and size of every file above
//! except `metrics.csv` and the checkpoint (whose files are recorded in
//! `checkpoint.json`), and [`RunDir::open`] refuses a run whose files do not
//! match it: a truncated or bit-flipped model is never loaded. A training holds
//! `RUN/lock` (its process id) so that a second training into the same
//! directory is refused; a lock left by a killed process is taken over.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dice_core::FileError;
use dice_core::layout::{member_dir, meta_path, weights_path};
use serde::{Deserialize, Serialize, de::DeserializeOwned};
use sha2::{Digest, Sha256};

use crate::atomic::write_atomic;

/// One row of `metrics.csv`. NLLs are per sample, in nats, in the data's units
/// with the ½p ln 2π constant included (so −NLL is the LL that `dice eval` reports).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricsRow {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean training loss over the epoch's batches (dropout active).
    pub train_nll: f64,
    /// Validation NLL (no dropout), where there is a validation split.
    pub val_nll: Option<f64>,
    /// Validation KL divergence to the true covariance (Eq. 5), where known.
    pub val_kld: Option<f64>,
    /// Wall-clock seconds of the epoch.
    pub seconds: f64,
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
    /// Contents being written: [`RunDir::write_json`] records a file's new digest here
    /// before replacing it and moves it to `files` after, so that a kill between the
    /// two leaves a file the manifest accepts. Left out when empty.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub pending: BTreeMap<String, (String, u64)>,
}

impl Manifest {
    /// Whether `digest` is what the manifest records for `name`, or the new contents
    /// of a write of it that a kill interrupted; a file it does not record is accepted.
    pub fn accepts(&self, name: &str, digest: &(String, u64)) -> bool {
        self.files.get(name).is_none_or(|d| d == digest) || self.pending.get(name) == Some(digest)
    }
}

/// `value` as pretty JSON with a final newline, as run files are written.
fn json_text<T: Serialize>(value: &T) -> String {
    let mut text = serde_json::to_string_pretty(value).expect("serialisable");
    text.push('\n');
    text
}

/// The SHA-256 (hex) and size of a file.
pub fn file_digest(path: &Path) -> Result<(String, u64), FileError> {
    Ok(bytes_digest(&dice_core::read_regular(path)?))
}

/// The SHA-256 (hex) and length of `bytes`, as [`file_digest`] gives them for a file.
fn bytes_digest(bytes: &[u8]) -> (String, u64) {
    (format!("{:x}", Sha256::digest(bytes)), bytes.len() as u64)
}

/// Holds a run directory's lock while alive.
#[derive(Debug)]
pub struct RunLock {
    path: PathBuf,
}

impl Drop for RunLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
        crate::atomic::finished(&self.path);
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
    /// checkpoint (a run that failed before its first epoch can be started again), and
    /// a folder that is not empty and not a run (no `manifest.json` or `lock` of dice's):
    /// nothing in it is touched.
    pub fn create(path: &Path) -> Result<Self, FileError> {
        let run = Self { path: path.to_path_buf() };
        if path.exists() {
            let refuse = |m: &str| Err(FileError::File(path.to_path_buf(), m.into()));
            if !path.is_dir() {
                return refuse("exists and is not a directory; --out names the folder a run is written to");
            }
            let empty = std::fs::read_dir(path).map_err(|e| FileError::Io(path.to_path_buf(), e))?.next().is_none();
            if !empty && !run.file("manifest.json").exists() && !run.file("lock").exists() {
                return refuse(
                    "is not empty and is not a dice run (no manifest.json): choose a new or empty folder; \
                     nothing in it was touched",
                );
            }
        }
        for existing in [weights_path(path), run.file("checkpoint.json")] {
            if existing.exists() {
                return Err(FileError::File(
                    path.to_path_buf(),
                    format!(
                        "already holds a run ({} exists); choose another --out, or continue it with --resume",
                        existing.display()
                    ),
                ));
            }
        }
        std::fs::create_dir_all(path).map_err(|e| FileError::Io(path.to_path_buf(), e))?;
        Ok(run)
    }

    /// Opens an existing run directory that holds a trained model.
    pub fn open(path: &Path) -> Result<Self, FileError> {
        if !path.is_dir() {
            return Err(FileError::File(path.to_path_buf(), "no such run directory".into()));
        }
        let meta = meta_path(path);
        if !meta.exists() {
            return Err(FileError::File(
                path.to_path_buf(),
                "not a run directory (no model.json); give the --out of a `dice train`".into(),
            ));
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
    pub fn verify(&self) -> Result<(), FileError> {
        let manifest = self.manifest()?;
        if manifest.format_version != MANIFEST_VERSION {
            return Err(FileError::File(
                self.file("manifest.json"),
                format!("format version {} (this dice reads version {MANIFEST_VERSION})", manifest.format_version),
            ));
        }
        for (name, (sha, bytes)) in &manifest.files {
            let path = self.file(name);
            if !path.exists() {
                return Err(FileError::File(path, "missing (manifest.json records it)".into()));
            }
            let got = file_digest(&path)?;
            if manifest.accepts(name, &got) {
                continue;
            }
            let (got_sha, got_bytes) = got;
            if got_bytes != *bytes {
                return Err(FileError::File(
                    path,
                    format!("{got_bytes} bytes, manifest.json records {bytes}: the file is truncated or was replaced"),
                ));
            }
            if got_sha != *sha {
                return Err(FileError::File(
                    path,
                    "checksum mismatch with manifest.json: the file is corrupt or was changed after training".into(),
                ));
            }
        }
        Ok(())
    }

    /// Reads `manifest.json`.
    pub fn manifest(&self) -> Result<Manifest, FileError> {
        let path = self.file("manifest.json");
        if !path.exists() {
            return Err(FileError::File(
                self.path.clone(),
                "no manifest.json: the run is incomplete or was made by another tool".into(),
            ));
        }
        self.read_json("manifest.json")
    }

    /// Records `name`'s current checksum in `manifest.json`.
    pub fn record(&self, name: &str) -> Result<(), FileError> {
        let mut manifest = self.manifest_or_new()?;
        manifest.files.insert(name.to_string(), file_digest(&self.file(name))?);
        self.write_json_unrecorded("manifest.json", &manifest)
    }

    /// Takes the run's lock, refusing while another live process holds it.
    pub fn lock(&self) -> Result<RunLock, FileError> {
        let path = self.file("lock");
        for _ in 0..2 {
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    use std::io::Write;
                    crate::atomic::unfinished_file(&path);
                    write!(f, "{}", std::process::id()).map_err(|e| FileError::Io(path.clone(), e))?;
                    return Ok(RunLock { path });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let holder = std::fs::read_to_string(&path).unwrap_or_default();
                    let alive =
                        holder.trim().parse::<u32>().is_ok_and(|pid| Path::new(&format!("/proc/{pid}")).exists());
                    if alive {
                        return Err(FileError::File(
                            self.path.clone(),
                            format!("another dice (process {}) is training into this directory", holder.trim()),
                        ));
                    }
                    // Left by a process that no longer runs: take it over.
                    let _ = std::fs::remove_file(&path);
                }
                Err(e) => return Err(FileError::Io(path, e)),
            }
        }
        Err(FileError::File(path, "cannot take the lock".into()))
    }

    /// A file in the run directory.
    pub fn file(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    /// Writes `value` as pretty JSON to `name`, atomically, and records it in the manifest.
    ///
    /// Three atomic steps, so that a kill between any two leaves every file as the
    /// manifest accepts it: the new digest is recorded as pending, the file is
    /// replaced (crash point `written:NAME` after it), and the digest is recorded.
    pub fn write_json<T: Serialize>(&self, name: &str, value: &T) -> Result<(), FileError> {
        let text = json_text(value);
        let digest = bytes_digest(text.as_bytes());
        let mut manifest = self.manifest_or_new()?;
        manifest.pending.insert(name.to_string(), digest.clone());
        self.write_json_unrecorded("manifest.json", &manifest)?;
        let path = self.file(name);
        write_atomic(&path, text.as_bytes()).map_err(|e| FileError::Io(path, e))?;
        crate::atomic::crash_point(&format!("written:{name}"));
        manifest.pending.remove(name);
        manifest.files.insert(name.to_string(), digest);
        self.write_json_unrecorded("manifest.json", &manifest)
    }

    /// Writes `value` as pretty JSON to `name`, atomically, without recording it
    /// in the manifest (for files that change during training).
    pub fn write_json_unrecorded<T: Serialize>(&self, name: &str, value: &T) -> Result<(), FileError> {
        let path = self.file(name);
        write_atomic(&path, json_text(value).as_bytes()).map_err(|e| FileError::Io(path, e))
    }

    /// The manifest, or an empty one in a run that has none yet.
    fn manifest_or_new(&self) -> Result<Manifest, FileError> {
        if self.file("manifest.json").exists() {
            self.manifest()
        } else {
            Ok(Manifest { format_version: MANIFEST_VERSION, ..Default::default() })
        }
    }

    /// Reads JSON from `name`.
    pub fn read_json<T: DeserializeOwned>(&self, name: &str) -> Result<T, FileError> {
        let path = self.file(name);
        let text = dice_core::read_regular_to_string(&path)?;
        serde_json::from_str(&text).map_err(|e| FileError::File(path, format!("not valid: {e}")))
    }

    /// Rewrites `metrics.csv` from `rows`.
    pub fn write_metrics(&self, rows: &[MetricsRow]) -> Result<(), FileError> {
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
        write_atomic(&path, &bytes).map_err(|e| FileError::Io(path, e))
    }

    /// Reads `metrics.csv` (as [`RunDir::write_metrics`] writes it).
    pub fn read_metrics(&self) -> Result<Vec<MetricsRow>, FileError> {
        let path = self.file("metrics.csv");
        let text = dice_core::read_regular_to_string(&path)?;
        let opt = |v: &str| if v.is_empty() { None } else { v.parse().ok() };
        text.lines()
            .enumerate()
            .skip(1)
            .map(|(i, line)| {
                let f: Vec<&str> = line.split(',').collect();
                let bad = || FileError::Line {
                    path: path.clone(),
                    line: i as u64 + 1,
                    message: "expected epoch,train_nll,val_nll,val_kld,seconds".into(),
                };
                if f.len() != 5 {
                    return Err(bad());
                }
                Ok(MetricsRow {
                    epoch: f[0].parse().map_err(|_| bad())?,
                    train_nll: f[1].parse().map_err(|_| bad())?,
                    val_nll: opt(f[2]),
                    val_kld: opt(f[3]),
                    seconds: f[4].parse().map_err(|_| bad())?,
                })
            })
            .collect()
    }
}
