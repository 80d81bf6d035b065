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

/// A run of configs like [`tiny_config`], one epoch on the light test fixture, in `tmp/run`.
pub fn trained_run(tmp: &Path) -> PathBuf {
    let run = tmp.join("run");
    let cfg = tiny_config(tmp, 1);
    ok(&["train", "--config", s(&cfg), "--data", s(&fixtures().join("light-test")), "--out", s(&run)]);
    run
}

/// Every file under `dir` (links not followed) with its bytes; a folder, link, FIFO
/// or other special file by its kind, never opened.
pub fn snapshot(dir: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    let mut files = std::collections::BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let path = e.unwrap().path();
            let kind = std::fs::symlink_metadata(&path).unwrap().file_type();
            let name = path.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
            if kind.is_dir() {
                stack.push(path);
                files.insert(name, b"<dir>".to_vec());
            } else if kind.is_file() {
                files.insert(name, std::fs::read(&path).unwrap());
            } else {
                files.insert(name, format!("<{kind:?}>").into_bytes());
            }
        }
    }
    files
}

/// The rows of a labels CSV as (frame, [e0, e1, e2]).
pub fn label_rows(csv: &str) -> Vec<(String, Vec<f64>)> {
    let mut reader = ::csv::Reader::from_reader(csv.as_bytes());
    let header = reader.headers().unwrap().clone();
    let col = |n: &str| header.iter().position(|h| h == n).unwrap();
    let (frame, e) = (col("frame"), [col("e0"), col("e1"), col("e2")]);
    reader
        .records()
        .map(|r| {
            let r = r.unwrap();
            (r[frame].to_string(), e.iter().map(|&i| r[i].parse().unwrap()).collect())
        })
        .collect()
}

/// `dice simulate vo` of a dynamic loop of `n` frames with frequent crossings, into `out`.
pub fn simulate_crowded_loop(out: &Path, n: usize, seed: u64) {
    let (n, seed) = (n.to_string(), seed.to_string());
    ok(&[
        "simulate",
        "vo",
        "--out",
        s(out),
        "--scenario",
        "dynamic",
        "--n",
        &n,
        "--seed",
        &seed,
        "--crossing-gap",
        "3..6",
    ]);
}
