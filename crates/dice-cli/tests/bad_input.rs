//! Bad input through the binary: each case exits with status 1 and one message
//! naming the file (and the row, where there is one), and writes no output file.
//! Also: a labelled data set written here, not by `dice`, works end to end;
//! extreme error magnitudes and constant images train; a full disk loses nothing.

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
        (
            "missing frame",
            "frame,e0\ncam/a/0.png,0.1\ncam/none.png,0.2\n",
            &["labels.csv: line 3: frame", "none.png", "cannot open"],
        ),
        (
            "corrupt frame",
            "frame,e0\ncam/a/0.png,0.1\nbad.png,0.2\n",
            &["labels.csv: line 3: frame", "bad.png", "cannot decode"],
        ),
        (
            "non-numeric",
            "frame,e0\ncam/a/0.png,0.1\ncam/a/2.png,abc\n",
            &["labels.csv: line 3: column `e0`: expected a number, found `abc`"],
        ),
        ("non-finite", "frame,e0\ncam/a/0.png,NaN\n", &["labels.csv: line 2: column `e0`: expected a finite number"]),
        ("no e0", "frame,e1\ncam/a/0.png,0.1\n", &["labels.csv", "`e0` is missing"]),
        (
            "leaves the dataset",
            "frame,e0\n../outside.png,0.1\n",
            &["labels.csv: line 2", "leaves the dataset directory"],
        ),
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
    // (name, how the run is damaged, what the error must mention)
    type Case<'a> = (&'a str, &'a dyn Fn(&Path), &'a [&'a str]);
    let cases: &[Case] = &[
        (
            "broken-meta",
            &|d| std::fs::write(d.join("model.json"), "{ not json").unwrap(),
            &["model.json", "manifest.json records"],
        ),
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
                std::fs::write(
                    d.join("manifest.json"),
                    text.replace("\"format_version\": 1", "\"format_version\": 99"),
                )
                .unwrap();
            },
            &["manifest.json", "format version 99"],
        ),
    ];
    for (name, damage, needles) in cases {
        let dir = copy(name);
        damage(&dir);
        for cmd in
            [&["eval", "--model", s(&dir), "--data", s(&test)][..], &["predict", "--model", s(&dir), s(&test)][..]]
        {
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
fn bad_mirror_signs_are_refused_before_a_run_is_made() {
    let tmp = tempfile::tempdir().unwrap();
    let train = fixtures().join("light-train");
    for (mirror, want) in [
        (r#"{"horizontal": [-1, 1, -1]}"#, "mirror.horizontal has 3 signs but the errors have 2 components"),
        (r#"{"vertical": [1, 0.5]}"#, "mirror.vertical must hold only 1 and -1"),
    ] {
        let cfg = tmp.path().join("mirror.json");
        std::fs::write(
            &cfg,
            format!(r#"{{"network": {{"conv_channels": [4], "hidden": 8}}, "epochs": 1, "mirror": {mirror}}}"#),
        )
        .unwrap();
        let run = tmp.path().join("run");
        let err = fails(&["train", "--config", s(&cfg), "--data", s(&train), "--out", s(&run)]);
        assert!(err.contains(want), "{err}");
        assert!(!run.exists(), "a run directory was made");
    }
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
    std::fs::write(data.join("labels.csv"), "frame,e0,e1\ncam/a/0.png,1,1\ncam/gone.png,1,1\n").unwrap();
    let out = tmp.path().join("covs.csv");
    let err = fails(&["predict", "--model", s(&run), s(&data), "-o", s(&out)]);
    assert!(err.contains("line 3") && err.contains("gone.png"), "{err}");
    assert!(!out.exists());
    std::fs::write(&out, "precious").unwrap();
    fails(&["predict", "--model", s(&run), s(&data), "-o", s(&out)]);
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "precious");
    assert_eq!(
        std::fs::read_dir(tmp.path())
            .unwrap()
            .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().contains(".tmp"))
            .count(),
        0
    );
}

/// Copies the light-test fixture to `dir`, multiplying e0 by `s0` and e1 by `s1` (and
/// the true covariance to match); with `flat_frames` every frame is one mid-grey image.
fn rescaled_fixture(dir: &Path, s0: f64, s1: f64, flat_frames: bool) {
    let src = fixtures().join("light-test");
    std::fs::create_dir_all(dir.join("frames")).unwrap();
    let mut reader = csv::Reader::from_path(src.join("labels.csv")).unwrap();
    let headers = reader.headers().unwrap().clone();
    let mut writer = csv::Writer::from_path(dir.join("labels.csv")).unwrap();
    writer.write_record(&headers).unwrap();
    let factor = |column: &str| match column {
        "e0" => s0,
        "e1" => s1,
        "cov_0_0" => s0 * s0,
        "cov_0_1" => s0 * s1,
        "cov_1_1" => s1 * s1,
        _ => 1.0,
    };
    for row in reader.records() {
        let row = row.unwrap();
        let frame = &row[0];
        if flat_frames {
            image::GrayImage::from_pixel(64, 48, image::Luma([128])).save(dir.join(frame)).unwrap();
        } else {
            std::fs::copy(src.join(frame), dir.join(frame)).unwrap();
        }
        let fields: Vec<String> =
            row.iter()
                .zip(headers.iter())
                .map(|(v, h)| {
                    if factor(h) == 1.0 {
                        v.to_string()
                    } else {
                        format!("{:e}", v.parse::<f64>().unwrap() * factor(h))
                    }
                })
                .collect();
        writer.write_record(&fields).unwrap();
    }
    writer.flush().unwrap();
}

fn method_lls(report: &str) -> Vec<(String, f64)> {
    let report: serde_json::Value = serde_json::from_str(report).unwrap();
    report["methods"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| (m["method"].as_str().unwrap().to_string(), m["ll"].as_f64().unwrap()))
        .collect()
}

#[test]
fn errors_of_1e30_and_1e_30_train_as_well_as_unit_errors() {
    // Scaling e0 by 1e30 and e1 by 1e-30 leaves det(S) = 1, so every method's LL
    // is unchanged in exact arithmetic (LL' = LL − ln|det S|). Training on the
    // unscaled errors in f32 would overflow (1e60 > 3.4e38); per-component
    // error scaling makes the two runs the same to rounding.
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tiny_config(tmp.path(), 2);
    let (plain, extreme) = (tmp.path().join("plain"), tmp.path().join("extreme"));
    rescaled_fixture(&plain, 1.0, 1.0, false);
    rescaled_fixture(&extreme, 1e30, 1e-30, false);
    let mut lls = Vec::new();
    for data in [&plain, &extreme] {
        let run = tmp.path().join(format!("run-{}", data.file_name().unwrap().to_string_lossy()));
        ok(&["train", "--config", s(&cfg), "--data", s(data), "--out", s(&run)]);
        lls.push(method_lls(&ok(&[
            "eval",
            "--model",
            s(&run),
            "--data",
            s(data),
            "--baseline",
            "constant,cello,oracle",
            "--json",
        ])));
    }
    assert_eq!(lls[0].len(), 4);
    for ((method, a), (_, b)) in lls[0].iter().zip(&lls[1]) {
        assert!(a.is_finite() && (a - b).abs() < 2e-3, "{method}: LL {a} on unit errors, {b} on 1e30/1e-30 errors");
    }
}

#[test]
fn constant_images_train_to_the_constant_covariance() {
    // With every frame the same the network can only learn one covariance: its
    // predictions are identical and its LL is the constant baseline's, to within
    // what two epochs of descent from that starting point can move it.
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("flat");
    rescaled_fixture(&data, 1.0, 1.0, true);
    let run = tmp.path().join("run");
    ok(&["train", "--config", s(&tiny_config(tmp.path(), 2)), "--data", s(&data), "--out", s(&run)]);
    let lls =
        method_lls(&ok(&["eval", "--model", s(&run), "--data", s(&data), "--baseline", "constant,cello", "--json"]));
    for (method, ll) in &lls {
        assert!((ll - lls[1].1).abs() < 0.05, "{method}: LL {ll}, constant {}", lls[1].1);
    }
    let csv = ok(&["predict", "--model", s(&run), s(&data)]);
    let rows: std::collections::BTreeSet<&str> = csv.lines().skip(1).map(|l| l.split_once(',').unwrap().1).collect();
    assert_eq!(rows.len(), 1, "identical frames, identical covariances");
}

/// Runs dice under a file-size limit of `kib` KiB: a write past it fails with
/// EFBIG, as a full disk fails with ENOSPC (SIGXFSZ is ignored so that the write
/// returns the error instead of killing the process).
fn dice_with_disk_limit(kib: u64, args: &[&str]) -> String {
    let out = std::process::Command::new("bash")
        .arg("-c")
        .arg(format!("trap '' XFSZ; ulimit -f {kib}; exec \"$0\" \"$@\""))
        .arg(env!("CARGO_BIN_EXE_dice"))
        .args(args)
        .env("RAYON_NUM_THREADS", "2")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
    err
}

#[test]
fn a_full_disk_names_the_file_and_loses_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let test = fixtures().join("light-test");
    let run = tmp.path().join("run");
    ok(&["train", "--config", s(&tiny_config(tmp.path(), 1)), "--data", s(&test), "--out", s(&run)]);
    let before = snapshot(&run);

    // The epoch trains, then its checkpoint (weights of about 200 KB) cannot be written.
    // (config.json, and the manifest recording it, take the new epoch count first.)
    let err = dice_with_disk_limit(16, &["train", "--resume", s(&run), "--epochs", "2"]);
    assert!(err.contains("checkpoint-000002") && err.contains("File too large"), "{err}");
    let after = snapshot(&run);
    let changed: std::collections::BTreeSet<&String> =
        before.keys().chain(after.keys()).filter(|f| before.get(*f) != after.get(*f)).collect();
    assert_eq!(Vec::from_iter(changed), ["config.json", "manifest.json"], "the run directory is as it was");
    ok(&["eval", "--model", s(&run), "--data", s(&test)]);
    ok(&["train", "--resume", s(&run), "--epochs", "2"]);

    // An existing output file is kept when the new one does not fit.
    let out = tmp.path().join("covs.csv");
    std::fs::write(&out, "precious").unwrap();
    let err = dice_with_disk_limit(4, &["predict", "--model", s(&run), s(&test), "-o", s(&out)]);
    assert!(err.contains("covs.csv") && err.contains("File too large"), "{err}");
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "precious");
    assert_eq!(
        std::fs::read_dir(tmp.path())
            .unwrap()
            .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().contains(".tmp"))
            .count(),
        0
    );
}
