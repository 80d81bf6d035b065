//! Bad input through the binary: each case exits with status 1 and one message
//! naming the file (and the row, where there is one), and writes no output file.
//! Also: a labelled data set written here, not by `dice`, works end to end.

mod common;
use std::path::Path;

use common::*;

/// Writes `n` greyscale frames (16x12, nested folders, png and jpeg) and a labels.csv
/// whose columns are in an unusual order with extra ones, for p = 3.
fn foreign_dataset(dir: &Path, n: usize) {
    std::fs::create_dir_all(dir.join("cam/a")).unwrap();
    let mut labels = String::from("id,e2,frame,e0,comment,e1,timestamp\n");
    for i in 0..n {
        let level = (i * 255 / n) as u8;
        let img = image::GrayImage::from_fn(16, 12, |x, y| image::Luma([level.wrapping_add((x * y) as u8)]));
        let name = if i % 2 == 0 { format!("cam/a/{i}.png") } else { format!("cam/{i}.jpg") };
        img.save(dir.join(&name)).unwrap();
        let scale = 0.01 + 0.1 * (i as f64 / n as f64);
        let e = |k: f64| scale * ((i as f64 * 1.7 * (k + 1.0) + k).sin());
        labels += &format!("{i},{},{name},{},\"a, b\",{},{}\n", e(2.0), e(0.0), e(1.0), i as f64 * 0.1);
    }
    std::fs::write(dir.join("labels.csv"), labels).unwrap();
}

fn trained_run(tmp: &Path) -> std::path::PathBuf {
    let run = tmp.join("run");
    let cfg = tiny_config(tmp, 1);
    ok(&["train", "--config", s(&cfg), "--data", s(&fixtures().join("light-test")), "--out", s(&run)]);
    run
}

#[test]
fn a_dataset_dice_did_not_make_works_end_to_end() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("foreign");
    foreign_dataset(&data, 40);
    let run = tmp.path().join("run");
    let cfg = tiny_config(tmp.path(), 2);
    ok(&["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&run)]);
    let table = ok(&["eval", "--model", s(&run), "--data", s(&data), "--baseline", "constant"]);
    assert!(table.contains("dice") && table.contains("constant"), "{table}");
    let err = fails(&["eval", "--model", s(&run), "--data", s(&data), "--baseline", "oracle"]);
    assert!(err.contains("oracle baseline needs the true covariance"), "{err}");
    let csv = ok(&["predict", "--model", s(&run), s(&data)]);
    assert_eq!(csv.lines().count(), 41);
    assert!(csv.starts_with("frame,cov_0_0,cov_0_1,cov_0_2,cov_1_1,cov_1_2,cov_2_2\ncam/a/0.png,"), "{csv}");
}

#[test]
fn bad_labels_and_frames_name_the_file_and_line() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tiny_config(tmp.path(), 1);
    let cases: &[(&str, &str, &[&str])] = &[
        ("missing frame", "frame,e0\ncam/a/0.png,0.1\ncam/none.png,0.2\n", &["labels.csv: line 3: frame", "none.png", "cannot open"]),
        ("corrupt frame", "frame,e0\ncam/a/0.png,0.1\nbad.png,0.2\n", &["labels.csv: line 3: frame", "bad.png", "cannot decode"]),
        ("non-numeric", "frame,e0\ncam/a/0.png,0.1\ncam/a/2.png,abc\n", &["labels.csv: line 3: column `e0`: expected a number, found `abc`"]),
        ("non-finite", "frame,e0\ncam/a/0.png,NaN\n", &["labels.csv: line 2: column `e0`: expected a finite number"]),
        ("no e0", "frame,e1\ncam/a/0.png,0.1\n", &["labels.csv", "no `e0` column"]),
        ("leaves the dataset", "frame,e0\n../outside.png,0.1\n", &["labels.csv: line 2", "leaves the dataset directory"]),
        ("absolute", "frame,e0\n/etc/passwd,0.1\n", &["labels.csv: line 2", "is absolute"]),
    ];
    for (what, labels, needles) in cases {
        let data = tmp.path().join(what.replace(' ', "-"));
        foreign_dataset(&data, 4);
        std::fs::write(data.join("bad.png"), b"\x89PNG\r\n\x1a\ntruncated").unwrap();
        std::fs::write(data.join("labels.csv"), labels).unwrap();
        let out = tmp.path().join(format!("run-{}", what.replace(' ', "-")));
        let err = fails(&["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&out)]);
        for n in *needles {
            assert!(err.contains(n), "{what}: `{n}` not in: {err}");
        }
        assert_eq!(err.lines().filter(|l| l.starts_with("dice: error:")).count(), 1, "{what}: one message: {err}");
        assert!(!out.join("model.json").exists(), "{what}: a run was left behind");
    }
}

#[test]
fn missing_or_corrupt_run_directories_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let test = fixtures().join("light-test");
    let err = fails(&["eval", "--model", s(&tmp.path().join("nope")), "--data", s(&test)]);
    assert!(err.contains("nope") && err.contains("no such run directory"), "{err}");
    let err = fails(&["eval", "--model", s(tmp.path()), "--data", s(&test)]);
    assert!(err.contains("no model.json"), "{err}");

    let run = trained_run(tmp.path());
    let copy = |name: &str| {
        let dir = tmp.path().join(name);
        std::fs::create_dir_all(&dir).unwrap();
        for f in std::fs::read_dir(&run).unwrap() {
            let f = f.unwrap();
            if f.file_type().unwrap().is_file() {
                std::fs::copy(f.path(), dir.join(f.file_name())).unwrap();
            }
        }
        dir
    };
    let cases: &[(&str, &dyn Fn(&Path), &[&str])] = &[
        ("broken-meta", &|d| std::fs::write(d.join("model.json"), "{ not json").unwrap(), &["model.json", "manifest.json records"]),
        (
            "truncated-weights",
            &|d| {
                let bytes = std::fs::read(d.join("model.bpk")).unwrap();
                std::fs::write(d.join("model.bpk"), &bytes[..bytes.len() / 2]).unwrap();
            },
            &["model.bpk", "truncated"],
        ),
        (
            "bit-flipped-weights",
            &|d| {
                let mut bytes = std::fs::read(d.join("model.bpk")).unwrap();
                let at = bytes.len() - 7;
                bytes[at] ^= 0x10;
                std::fs::write(d.join("model.bpk"), &bytes).unwrap();
            },
            &["model.bpk", "checksum mismatch"],
        ),
        ("missing-weights", &|d| std::fs::remove_file(d.join("model.bpk")).unwrap(), &["model.bpk", "missing"]),
        ("no-manifest", &|d| std::fs::remove_file(d.join("manifest.json")).unwrap(), &["no manifest.json"]),
        (
            "future-version",
            &|d| {
                let text = std::fs::read_to_string(d.join("manifest.json")).unwrap();
                std::fs::write(d.join("manifest.json"), text.replace("\"format_version\": 1", "\"format_version\": 99")).unwrap();
            },
            &["manifest.json", "format version 99"],
        ),
    ];
    for (name, damage, needles) in cases {
        let dir = copy(name);
        damage(&dir);
        for cmd in [&["eval", "--model", s(&dir), "--data", s(&test)][..], &["predict", "--model", s(&dir), s(&test)][..]] {
            let err = fails(cmd);
            for n in *needles {
                assert!(err.contains(n), "{name}: `{n}` not in {err}");
            }
        }
    }
    // The undamaged copy still works.
    ok(&["eval", "--model", s(&copy("intact")), "--data", s(&test)]);
}

#[test]
fn dimension_mismatch_and_failed_predictions_leave_no_output() {
    let tmp = tempfile::tempdir().unwrap();
    let run = trained_run(tmp.path());
    let data = tmp.path().join("p3");
    foreign_dataset(&data, 4);
    let err = fails(&["eval", "--model", s(&run), "--data", s(&data)]);
    assert!(err.contains("labels.csv has 3-dimensional errors") && err.contains("2x2"), "{err}");

    // A frame that fails mid-way: no file appears, and an existing one is kept.
    std::fs::write(data.join("labels.csv"), "frame,e0\ncam/a/0.png,1\ncam/gone.png,1\n").unwrap();
    let out = tmp.path().join("covs.csv");
    let err = fails(&["predict", "--model", s(&run), s(&data), "-o", s(&out)]);
    assert!(err.contains("line 3") && err.contains("gone.png"), "{err}");
    assert!(!out.exists());
    std::fs::write(&out, "precious").unwrap();
    fails(&["predict", "--model", s(&run), s(&data), "-o", s(&out)]);
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "precious");
    assert_eq!(std::fs::read_dir(tmp.path()).unwrap().filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().contains(".tmp")).count(), 0);
}
