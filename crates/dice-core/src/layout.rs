//! The run directory's layout: where a model's files lie in it. The run
//! directory itself (manifest, lock, JSON and CSV files) is `dice-data`'s
//! `run` module; the network's weights are `dice-model`'s.

use std::path::{Path, PathBuf};

/// The metadata file of a model directory.
pub fn meta_path(dir: &Path) -> PathBuf {
    dir.join("model.json")
}

/// The weights file of a model directory.
pub fn weights_path(dir: &Path) -> PathBuf {
    dir.join("model.bpk")
}

/// The directory of ensemble member `m` (1-based): the model directory itself for
/// the first, `member-m/` inside it for the others.
pub fn member_dir(dir: &Path, m: usize) -> PathBuf {
    if m <= 1 { dir.to_path_buf() } else { dir.join(format!("member-{m}")) }
}
