//! Helpers for the command-line tests: run the built `dice`, find the fixtures.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Output;

pub fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data-fixtures")
}

pub fn dice(args: &[&str]) -> Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_dice"))
        .args(args)
        .env("RAYON_NUM_THREADS", "2")
        .output()
        .expect("dice runs")
}

/// Runs dice, panicking with its stderr unless it succeeds; returns stdout.
pub fn ok(args: &[&str]) -> String {
    let out = dice(args);
    assert!(out.status.success(), "dice {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// Runs dice, expecting failure; returns stderr.
pub fn fails(args: &[&str]) -> String {
    let out = dice(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "dice {args:?} should fail; stdout:\n{}", String::from_utf8_lossy(&out.stdout));
    assert_eq!(out.status.code(), Some(1), "{err}");
    err
}

/// A small, fast training config.
pub fn tiny_config(dir: &Path, epochs: usize) -> PathBuf {
    let path = dir.join("tiny.json");
    std::fs::write(
        &path,
        format!(
            r#"{{"network": {{"conv_channels": [4], "hidden": 16, "dropout": 0.1, "log_variance_range": [-20.0, 20.0]}},
                "optimizer": {{"kind": "adam", "learning_rate": 0.003}},
                "batch_size": 64, "epochs": {epochs}, "validation_fraction": 0.2, "seed": 3,
                "gradient_clip_norm": 100.0}}"#
        ),
    )
    .unwrap();
    path
}

/// [`tiny_config`] with the JSON fields `fields` (`"key": value, …`) added, in `dir/NAME.json`.
pub fn tiny_config_with(dir: &Path, epochs: usize, name: &str, fields: &str) -> PathBuf {
    let text = std::fs::read_to_string(tiny_config(dir, epochs)).unwrap();
    let path = dir.join(format!("{name}.json"));
    std::fs::write(&path, text.replacen('{', &format!("{{{fields}, "), 1)).unwrap();
    path
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}
