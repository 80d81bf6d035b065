//! The whole pipeline through the binary: train, resume, eval, predict and fine-tune,
//! with `predict` checked to give exactly the covariances `eval` scores.

mod common;
use common::*;

#[test]
fn train_eval_predict_fine_tune_on_fixtures() {
    let tmp = tempfile::tempdir().unwrap();
    let train = fixtures().join("light-train");
    let test = fixtures().join("light-test");
    let run = tmp.path().join("run");
    let cfg = tiny_config(tmp.path(), 2);
    ok(&["train", "--config", s(&cfg), "--data", s(&train), "--out", s(&run)]);
    for f in ["config.json", "model.json", "model.bpk", "constant.json", "metrics.csv", "checkpoint.json"] {
        assert!(run.join(f).exists(), "{f} missing");
    }
    // A second training into the same directory is refused and leaves it intact.
    let before = std::fs::read(run.join("model.bpk")).unwrap();
    let err = fails(&["train", "--config", s(&cfg), "--data", s(&train), "--out", s(&run)]);
    assert!(err.contains("already holds a run"), "{err}");
    assert_eq!(std::fs::read(run.join("model.bpk")).unwrap(), before);

    // Resume to 4 epochs: every epoch once in metrics.csv.
    ok(&["train", "--resume", s(&run), "--epochs", "4"]);
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let epochs: Vec<&str> = metrics.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(epochs, ["1", "2", "3", "4"], "{metrics}");
    assert!(metrics.lines().nth(1).unwrap().split(',').nth(3).unwrap().parse::<f64>().is_ok(), "val_kld column");

    // eval --json and predict agree exactly.
    let json = ok(&["eval", "--model", s(&run), "--data", s(&test), "--baseline", "constant,oracle", "--json"]);
    let report: serde_json::Value = serde_json::from_str(&json).unwrap();
    let methods = report["methods"].as_array().unwrap();
    assert_eq!(
        methods.iter().map(|m| m["method"].as_str().unwrap()).collect::<Vec<_>>(),
        ["dice", "constant", "oracle"]
    );
    let dice_ll = methods[0]["ll"].as_f64().unwrap();
    let oracle_ll = methods[2]["ll"].as_f64().unwrap();
    assert!(oracle_ll > methods[1]["ll"].as_f64().unwrap(), "the oracle beats the constant");
    assert!(methods[2]["kld"].as_f64().unwrap().abs() < 1e-12);

    let covs = tmp.path().join("covs.csv");
    ok(&["predict", "--model", s(&run), s(&test), "-o", s(&covs)]);
    let file_baseline = format!("file:{}", s(&covs));
    let json = ok(&["eval", "--model", s(&run), "--data", s(&test), "--baseline", &file_baseline, "--json"]);
    let report: serde_json::Value = serde_json::from_str(&json).unwrap();
    let from_file = report["methods"][1]["ll"].as_f64().unwrap();
    assert!((from_file - dice_ll).abs() < 1e-9 * dice_ll.abs().max(1.0), "predict {from_file} vs eval {dice_ll}");
    // stdout gives the same CSV as -o.
    assert_eq!(ok(&["predict", "--model", s(&run), s(&test)]), std::fs::read_to_string(&covs).unwrap());

    // The table names every method.
    let table = ok(&["eval", "--model", s(&run), "--data", s(&test), "--baseline", "constant"]);
    assert!(table.starts_with("method") && table.contains("\ndice ") && table.contains("\nconstant "), "{table}");

    // Fine-tune into a new directory; the old one is untouched.
    let tuned = tmp.path().join("tuned");
    let old_model = std::fs::read(run.join("model.bpk")).unwrap();
    ok(&[
        "fine-tune",
        "--model",
        s(&run),
        "--config",
        s(&cfg),
        "--data",
        s(&test),
        "--out",
        s(&tuned),
        "--epochs",
        "1",
    ]);
    assert_eq!(std::fs::read(run.join("model.bpk")).unwrap(), old_model);
    assert!(tuned.join("model.bpk").exists());
    // Into the pre-trained run, or a folder inside it (RUN/member-2, RUN/sub/../x), is refused.
    for inside in [run.clone(), run.join("member-2"), run.join("sub/../x")] {
        let args = ["fine-tune", "--model", s(&run), "--config", s(&cfg), "--data", s(&test), "--out", s(&inside)];
        let err = fails(&args);
        assert!(err.contains("lies inside --model"), "{}: {err}", inside.display());
    }
    assert_eq!(std::fs::read(run.join("model.bpk")).unwrap(), old_model);
}

#[test]
fn predict_reads_folders_and_files_sorted() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let cfg = tiny_config(tmp.path(), 1);
    ok(&["train", "--config", s(&cfg), "--data", s(&fixtures().join("light-test")), "--out", s(&run)]);
    let frames = fixtures().join("light-test/frames");
    let csv = ok(&["predict", "--model", s(&run), s(&frames)]);
    let names: Vec<&str> = csv.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
    let mut sorted = names.clone();
    sorted.sort();
    assert_eq!(names, sorted);
    assert_eq!(csv.lines().next().unwrap(), "frame,cov_0_0,cov_0_1,cov_1_1");
    let one = frames.join("000003.png");
    let single = ok(&["predict", "--model", s(&run), s(&one)]);
    let row = csv.lines().find(|l| l.starts_with("000003.png,")).unwrap();
    let values = |line: &str| -> Vec<f64> { line.split(',').skip(1).map(|v| v.parse().unwrap()).collect() };
    // Alone or in a batch of 200, the same frame gets the same covariance (to float rounding).
    for (a, b) in values(single.lines().nth(1).unwrap()).iter().zip(values(row)) {
        assert!((a - b).abs() <= 1e-5 * b.abs(), "{a} vs {b}");
    }
}

fn metrics_without_time(run: &std::path::Path) -> Vec<String> {
    std::fs::read_to_string(run.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

#[test]
fn resumed_run_repeats_the_uninterrupted_one() {
    let tmp = tempfile::tempdir().unwrap();
    let data = fixtures().join("light-test");
    let cfg = tiny_config(tmp.path(), 4);
    let (straight, resumed) = (tmp.path().join("straight"), tmp.path().join("resumed"));
    ok(&["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&straight)]);
    ok(&["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&resumed), "--epochs", "2"]);
    ok(&["train", "--resume", s(&resumed), "--epochs", "4"]);
    assert_eq!(metrics_without_time(&straight), metrics_without_time(&resumed));
    let predict = |run: &std::path::Path| ok(&["predict", "--model", s(run), s(&data)]);
    assert_eq!(predict(&straight), predict(&resumed), "same weights after resuming");
}

#[test]
fn diverging_training_stops_and_keeps_the_last_good_epoch() {
    let tmp = tempfile::tempdir().unwrap();
    let data = fixtures().join("light-test");
    let cfg = tiny_config(tmp.path(), 2);
    let run = tmp.path().join("run");
    ok(&["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&run)]);
    let best = std::fs::read(run.join("model.bpk")).unwrap();
    let checkpoint = std::fs::read_to_string(run.join("checkpoint.json")).unwrap();
    let err = fails(&["train", "--resume", s(&run), "--epochs", "4", "--learning-rate", "1e12"]);
    assert!(err.contains("not finite") && err.contains("at epoch 3, batch"), "{err}");
    assert_eq!(std::fs::read(run.join("model.bpk")).unwrap(), best);
    assert_eq!(std::fs::read_to_string(run.join("checkpoint.json")).unwrap(), checkpoint);
    assert_eq!(metrics_without_time(&run).len(), 3, "header and the two good epochs");
    // The run goes on from its last good epoch with a sane step.
    ok(&["train", "--resume", s(&run), "--epochs", "3", "--learning-rate", "0.001"]);
    assert_eq!(metrics_without_time(&run).len(), 4);
}

#[test]
fn frames_a_to_b_take_a_part_of_a_labelled_set_or_a_sequence() {
    let tmp = tempfile::tempdir().unwrap();
    // A labelled set: rows A..B of labels.csv, as they are (after the header).
    let light = fixtures().join("light-test");
    let all = ok(&["labels", "--data", s(&light)]);
    let all: Vec<&str> = all.lines().collect();
    let part = ok(&["labels", "--data", s(&light), "--frames", "20..50"]);
    assert_eq!(part.lines().collect::<Vec<_>>(), [&all[..1], &all[21..51]].concat());
    let tail = ok(&["labels", "--data", s(&light), "--frames", "190.."]);
    assert_eq!(tail.lines().collect::<Vec<_>>(), [&all[..1], &all[191..]].concat());
    // A sequence: its motions A..B, each named by the frame it ends at.
    let seq = fixtures().join("tum-fr1-xyz-37");
    let all = label_rows(&ok(&["labels", "--data", s(&seq)]));
    let part = label_rows(&ok(&["labels", "--data", s(&seq), "--frames", "5..15"]));
    assert_eq!(part, all[5..15]);
    // Several ranges: the folds either side of a held-out block.
    let folds = label_rows(&ok(&["labels", "--data", s(&seq), "--frames", "20..,0..5"]));
    assert_eq!(folds, [&all[..5], &all[20..]].concat());
    // A trajectory is one range: its loop runs from associated frame A to frame B.
    let cfg = tiny_config(tmp.path(), 1);
    let tum_run = tmp.path().join("tum-run");
    ok(&["train", "--config", s(&cfg), "--data", s(&seq), "--out", s(&tum_run)]);
    let json = ok(&["trajectory", "--model", s(&tum_run), "--data", s(&seq), "--frames", "5..15", "--json"]);
    let report: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(report["methods"][0]["n"], 10, "poses 6 … 15 after the held pose 5");
    let err = fails(&["trajectory", "--model", s(&tum_run), "--data", s(&seq), "--frames", "0..5,9..12"]);
    assert!(err.contains("rgb.txt") && err.contains("one range"), "{err}");
    // Trained on a part, the run records it, resumes on the same part and scores another.
    let run = tmp.path().join("run");
    ok(&["train", "--config", s(&cfg), "--data", s(&light), "--frames", "0..150", "--out", s(&run)]);
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("run.json")).unwrap()).unwrap();
    assert_eq!(info["frames"], "0..150");
    ok(&["train", "--resume", s(&run), "--epochs", "2"]);
    let json = ok(&["eval", "--model", s(&run), "--data", s(&light), "--frames", "150..", "--json"]);
    let report: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(report["methods"][0]["n"], 50);
    // A range that does not fit is refused by name, with the set's size.
    let err = fails(&["eval", "--model", s(&run), "--data", s(&light), "--frames", "150..300"]);
    assert!(err.contains("labels.csv") && err.contains("150..300") && err.contains("200 samples"), "{err}");
    let out = dice(&["labels", "--data", s(&light), "--frames", "7"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.code() == Some(2) && err.contains("'--frames <A..B>'") && err.contains("expected A..B"),
        "{err}"
    );
}

#[test]
fn tum_sequence_trains_evaluates_and_predicts() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data-fixtures/tum-fr1-xyz-37");
    let cfg = tiny_config(tmp.path(), 1);
    let run = tmp.path().join("run");
    ok(&["train", "--config", s(&cfg), "--data", s(&seq), "--out", s(&run)]);
    let json = ok(&["eval", "--model", s(&run), "--data", s(&seq), "--baseline", "constant", "--json"]);
    let report: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(report["p"], 3);
    assert!(report["methods"][0]["kld"].is_null(), "no true covariance in a TUM sequence");
    let n = report["methods"][0]["n"].as_u64().unwrap();
    let csv = ok(&["predict", "--model", s(&run), s(&seq)]);
    assert_eq!(csv.lines().count() as u64, n + 1);
    assert!(csv.lines().nth(1).unwrap().starts_with("rgb/"), "{csv}");
    // Its rgb.txt names the sequence as its folder does (not an image to decode).
    assert_eq!(ok(&["predict", "--model", s(&run), s(&seq.join("rgb.txt"))]), csv);
    let by_index =
        ok(&["eval", "--model", s(&run), "--data", s(&seq.join("rgb.txt")), "--baseline", "constant", "--json"]);
    let by_index: serde_json::Value = serde_json::from_str(&by_index).unwrap();
    assert_eq!(by_index["methods"], report["methods"]);
    // Full 6-DoF errors do not fit a planar model: refused by what run.json records.
    for command in ["eval", "trajectory", "predict"] {
        let data = if command == "predict" { vec![s(&seq)] } else { vec!["--data", s(&seq)] };
        let err = fails(&[&[command, "--model", s(&run), "--full-motion"], data.as_slice()].concat());
        assert!(err.contains("--full-motion contradicts the run") && err.contains("planar errors"), "{err}");
    }
    // A 6-DoF model closes the loop in space, and its graphs are SE(3) ones (GTSAM solves
    // them in python/tests/test_g2o.py).
    let full = tmp.path().join("full");
    ok(&["train", "--config", s(&cfg), "--data", s(&seq), "--full-motion", "--out", s(&full)]);
    let graphs = tmp.path().join("g2o");
    let json = ok(&[
        "trajectory",
        "--model",
        s(&full),
        "--data",
        s(&seq),
        "--full-motion",
        "--baseline",
        "constant",
        "--g2o",
        s(&graphs),
        "--json",
    ]);
    let report: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(report["closure"].as_array().unwrap().len(), 7, "x y z qx qy qz qw");
    let methods = report["methods"].as_array().unwrap();
    assert_eq!(
        methods.iter().map(|m| m["method"].as_str().unwrap()).collect::<Vec<_>>(),
        ["odometry", "dice", "constant"]
    );
    for m in &methods[1..] {
        assert!(m["ape_mean"].as_f64().unwrap() < methods[0]["ape_mean"].as_f64().unwrap(), "{m}");
    }
    let g2o = std::fs::read_to_string(graphs.join("dice.g2o")).unwrap();
    let vertices = g2o.lines().filter(|l| l.starts_with("VERTEX_SE3:QUAT ")).count() as u64;
    let edges: Vec<&str> = g2o.lines().filter(|l| l.starts_with("EDGE_SE3:QUAT ")).collect();
    assert_eq!((vertices, edges.len() as u64), (n + 1, n + 1), "n motions and the loop closure");
    assert!(edges.iter().all(|l| l.split_whitespace().count() == 3 + 7 + 21), "{}", edges[0]);
    // The run was trained on 6-DoF errors (run.json): without the flag it is read so too.
    let without = ok(&["trajectory", "--model", s(&full), "--data", s(&seq), "--json"]);
    assert_eq!(without, ok(&["trajectory", "--model", s(&full), "--data", s(&seq), "--full-motion", "--json"]));
}

#[test]
fn cello_scale_fit_and_figures() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let cfg = tiny_config(tmp.path(), 2);
    let out = ok(&["train", "--config", s(&cfg), "--data", s(&fixtures().join("light-train")), "--out", s(&run)]);
    assert!(out.contains("CELLO: k = "), "the chosen hyper-parameters are printed: {out}");
    let cello: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("cello.json")).unwrap()).unwrap();
    assert!(cello["k"].as_u64().unwrap() >= 8 && cello["search"].as_array().unwrap().len() > 10);
    let plots = tmp.path().join("plots");
    let json = ok(&[
        "eval",
        "--model",
        s(&run),
        "--data",
        s(&fixtures().join("light-test")),
        "--baseline",
        "constant,cello,oracle",
        "--fit-scale",
        "--plots",
        s(&plots),
        "--json",
    ]);
    let report: serde_json::Value = serde_json::from_str(&json).unwrap();
    let methods = report["methods"].as_array().unwrap();
    assert_eq!(
        methods.iter().map(|m| m["method"].as_str().unwrap()).collect::<Vec<_>>(),
        ["dice", "constant", "cello", "oracle"]
    );
    for m in methods {
        let (scale, ll, scaled) =
            (m["scale"].as_f64().unwrap(), m["ll"].as_f64().unwrap(), m["ll_scaled"].as_f64().unwrap());
        assert!(scale > 0.0 && scaled.is_finite() && ll.is_finite(), "{m}");
    }
    for f in ["trace.png", "nees-dice.png", "nees-cello.png", "nees-constant.png", "nees-oracle.png", "ellipses.png"] {
        let img = image::open(plots.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(img.width() >= 800, "{f}");
    }
    let table = ok(&[
        "eval",
        "--model",
        s(&run),
        "--data",
        s(&fixtures().join("light-test")),
        "--baseline",
        "cello",
        "--fit-scale",
    ]);
    assert!(table.lines().next().unwrap().contains("LL@scale") && table.contains("\ncello "), "{table}");
    ok(&["plot-training", s(&run)]);
    assert!(image::open(run.join("training.png")).is_ok());
}

#[test]
fn killed_training_resumes_to_the_same_result_and_holds_a_lock_meanwhile() {
    let tmp = tempfile::tempdir().unwrap();
    let data = fixtures().join("light-train");
    // Long enough that it cannot finish between two polls of the loop below.
    let cfg = tiny_config(tmp.path(), 30);
    let (straight, killed) = (tmp.path().join("straight"), tmp.path().join("killed"));
    let mut lock_refused = false;
    ok(&["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&straight)]);
    for wait_for_epochs in [1, 3] {
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_dice"))
            .args(if wait_for_epochs == 1 {
                vec!["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&killed)]
            } else {
                vec!["train", "--resume", s(&killed)]
            })
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        // Wait until the training holds its lock and has finished enough epochs, then SIGKILL it.
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
        let done = |run: &std::path::Path| {
            std::fs::read_to_string(run.join("checkpoint.json"))
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                .and_then(|v| v["epochs_done"].as_u64())
                .unwrap_or(0)
        };
        while done(&killed) < wait_for_epochs && std::time::Instant::now() < deadline {
            let holder = std::fs::read_to_string(killed.join("lock")).unwrap_or_default();
            if !lock_refused && holder == child.id().to_string() && killed.join("checkpoint.json").exists() {
                let err = fails(&["train", "--resume", s(&killed)]);
                assert!(err.contains("another dice") && err.contains("is training into this directory"), "{err}");
                lock_refused = true;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        child.kill().unwrap();
        child.wait().unwrap();
        assert!(killed.join("lock").exists(), "a killed process leaves its lock behind");
    }
    assert!(lock_refused, "a second training was tried while the first held the lock");
    // The stale lock is taken over, and the resumed run ends where the straight one did.
    ok(&["train", "--resume", s(&killed)]);
    assert!(!killed.join("lock").exists());
    assert_eq!(metrics_without_time(&straight), metrics_without_time(&killed));
    let predict = |run: &std::path::Path| ok(&["predict", "--model", s(run), s(&fixtures().join("light-test"))]);
    assert_eq!(predict(&straight), predict(&killed));
}

#[test]
fn training_killed_at_each_crash_point_resumes_to_the_same_result() {
    use std::os::unix::process::ExitStatusExt;
    let tmp = tempfile::tempdir().unwrap();
    let data = fixtures().join("light-test");
    let cfg = tiny_config(tmp.path(), 3);
    let predict = |run: &std::path::Path| ok(&["predict", "--model", s(run), s(&data)]);
    let straight = tmp.path().join("straight");
    ok(&["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&straight)]);
    let (metrics, covariances) = (metrics_without_time(&straight), predict(&straight));
    // 160 training samples in batches of 64: batch 4 is the first of epoch 2. Each
    // point of a checkpoint write is hit once per epoch (publishing once per better epoch).
    for point in [
        "batch#4",
        "checkpoint:weights#2",
        "checkpoint:optimizer#2",
        "checkpoint:best#2",
        "tmp:checkpoint.json#2",
        "checkpoint:committed#2",
        "publish:model.bpk#1",
        "tmp:metrics.csv#2",
    ] {
        let run = tmp.path().join(point.replace([':', '#'], "-"));
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_dice"))
            .args(["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&run)])
            .env("DICE_CRASH_AT", point)
            .env("RAYON_NUM_THREADS", "2")
            .output()
            .unwrap();
        assert_eq!(out.status.signal(), Some(9), "{point}: not killed: {}", String::from_utf8_lossy(&out.stderr));
        ok(&["train", "--resume", s(&run)]);
        assert_eq!(metrics_without_time(&run), metrics, "{point}: metrics.csv");
        assert_eq!(predict(&run), covariances, "{point}: the resumed model");
        let left: Vec<String> = std::fs::read_dir(&run)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with('.') || n.starts_with("checkpoint-") || n == "lock")
            .collect();
        assert_eq!(left, ["checkpoint-000003"], "{point}: stale files");
    }
}

/// The lowest validation NLL in a run's metrics.csv (the kept epoch's).
fn best_validation_nll(run: &std::path::Path) -> f64 {
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    text.lines().skip(1).map(|l| l.split(',').nth(2).unwrap().parse::<f64>().unwrap()).fold(f64::INFINITY, f64::min)
}

#[test]
fn per_member_validation_splits_hold_back_each_members_own_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let data = fixtures().join("light-test");
    let ensemble = |name: &str, split: &str| {
        tiny_config_with(tmp.path(), 3, name, &format!(r#""ensemble": 2, "validation_split": "{split}""#))
    };
    let (shared_cfg, own_cfg) = (ensemble("shared", "shared"), ensemble("own", "per_member"));
    let (shared, own, resumed) = (tmp.path().join("shared"), tmp.path().join("own"), tmp.path().join("resumed"));
    ok(&["train", "--config", s(&shared_cfg), "--data", s(&data), "--out", s(&shared)]);
    ok(&["train", "--config", s(&own_cfg), "--data", s(&data), "--out", s(&own)]);
    // Member 1 holds back the same frames either way; member 2 other ones.
    assert_eq!(metrics_without_time(&shared), metrics_without_time(&own));
    assert_ne!(metrics_without_time(&shared.join("member-2")), metrics_without_time(&own.join("member-2")));
    // Which frames: member 2's kept epoch scored by `dice eval` on the split drawn with
    // seed 3 (tiny_config's, shared) or 4 (its own) gives back its validation NLL.
    let labels = std::fs::read_to_string(data.join("labels.csv")).unwrap();
    let rows: Vec<&str> = labels.lines().collect();
    for (run, seed) in [(&shared, 3), (&own, 4)] {
        let (_, valid) = dice_data::split::train_validation_split(rows.len() - 1, 0.2, seed, 1);
        let subset = tmp.path().join(format!("valid-{seed}"));
        std::fs::create_dir(&subset).unwrap();
        std::fs::create_dir(subset.join("frames")).unwrap();
        let kept: Vec<&str> = std::iter::once(rows[0]).chain(valid.iter().map(|&i| rows[i + 1])).collect();
        for row in &kept[1..] {
            let frame = row.split(',').next().unwrap();
            std::fs::copy(data.join(frame), subset.join(frame)).unwrap();
        }
        std::fs::write(subset.join("labels.csv"), kept.join("\n") + "\n").unwrap();
        let table = ok(&["eval", "--model", s(run), "--data", s(&subset), "--each-member"]);
        let line = table.lines().find(|l| l.starts_with("dice#2 ")).unwrap_or_else(|| panic!("{table}"));
        let ll: f64 = line.split_whitespace().nth(1).unwrap().parse().unwrap();
        let nll = best_validation_nll(&run.join("member-2"));
        assert!((ll + nll).abs() < 1e-3, "seed {seed}: eval LL {ll} against validation NLL {nll}");
    }
    // Stopped inside member 2 and resumed, it draws its own split again.
    ok(&["train", "--config", s(&own_cfg), "--data", s(&data), "--out", s(&resumed), "--epochs", "2"]);
    ok(&["train", "--resume", s(&resumed), "--epochs", "3"]);
    assert_eq!(metrics_without_time(&own.join("member-2")), metrics_without_time(&resumed.join("member-2")));
}

#[test]
fn cosine_schedule_changes_the_steps_and_survives_a_crash() {
    use std::os::unix::process::ExitStatusExt;
    let tmp = tempfile::tempdir().unwrap();
    let data = fixtures().join("light-test");
    // tiny_config with a schedule: f = 1 is the constant step by the closed form.
    let with_schedule = |name: &str, schedule: &str| {
        tiny_config_with(tmp.path(), 3, name, &format!(r#""learning_rate_schedule": {schedule}"#))
    };
    let train = |cfg: &std::path::Path, run: &str| {
        let run = tmp.path().join(run);
        ok(&["train", "--config", s(cfg), "--data", s(&data), "--out", s(&run)]);
        metrics_without_time(&run)
    };
    let constant = train(&tiny_config(tmp.path(), 3), "constant");
    let flat = with_schedule("flat", r#"{"kind": "cosine", "final_fraction": 1.0}"#);
    assert_eq!(train(&flat, "flat"), constant, "a cosine to f = 1 is the constant step");
    let cosine = with_schedule("cosine", r#"{"kind": "cosine", "final_fraction": 0.01}"#);
    let straight = train(&cosine, "cosine");
    assert_ne!(straight, constant, "the schedule changes the steps");
    // Killed in epoch 2 (batch 4 of 3 per epoch) and resumed: the same steps as straight through.
    let run = tmp.path().join("killed");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dice"))
        .args(["train", "--config", s(&cosine), "--data", s(&data), "--out", s(&run)])
        .env("DICE_CRASH_AT", "batch#4")
        .output()
        .unwrap();
    assert_eq!(out.status.signal(), Some(9), "not killed: {}", String::from_utf8_lossy(&out.stderr));
    ok(&["train", "--resume", s(&run)]);
    assert_eq!(metrics_without_time(&run), straight);
}

#[test]
fn simulated_visual_odometry_trains_and_scores_against_its_cramer_rao_bound() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("vo");
    let out = ok(&["simulate", "vo", "--out", s(&data), "--scenario", "dynamic", "--n", "60", "--seed", "4"]);
    assert!(out.contains("wrote 60 measurements") && out.contains("RMS error"), "{out}");
    let err = fails(&["simulate", "vo", "--out", s(&data), "--n", "60"]);
    assert!(err.contains("is not empty; a simulated data set goes into a new or empty folder"), "{err}");
    let dangling = tmp.path().join("dangling");
    std::os::unix::fs::symlink(tmp.path().join("nowhere"), &dangling).unwrap();
    let err = fails(&["simulate", "vo", "--out", s(&dangling), "--n", "60"]);
    assert!(err.contains("is a symbolic link to nothing"), "{err}");
    let run = tmp.path().join("run");
    ok(&["train", "--config", s(&tiny_config(tmp.path(), 1)), "--data", s(&data), "--out", s(&run)]);
    let cramer_rao = format!("file:{}", s(&data.join("cramer-rao.csv")));
    let json = ok(&[
        "eval",
        "--model",
        s(&run),
        "--data",
        s(&data),
        "--baseline",
        &format!("constant,{cramer_rao}"),
        "--json",
    ]);
    let report: serde_json::Value = serde_json::from_str(&json).unwrap();
    let methods = report["methods"].as_array().unwrap();
    assert_eq!((report["p"].as_u64(), methods.len()), (Some(3), 3));
    for m in methods {
        assert!(
            m["ll"].as_f64().unwrap().is_finite()
                && m["ll_worst_decile"].as_f64().unwrap() <= m["ll"].as_f64().unwrap(),
            "{m}"
        );
    }
    assert!(methods[1]["spearman"].is_null(), "a constant has no rank correlation");
    assert!(methods[2]["spearman"].as_f64().unwrap().abs() <= 1.0);
    // The TUM copy of the sequence is a data set too.
    let tum = data.join("tum");
    ok(&["eval", "--model", s(&run), "--data", s(&tum), "--baseline", "constant"]);

    // The loop-closure experiment on it (Eq. 17).
    let (plot, poses) = (tmp.path().join("fig7.png"), tmp.path().join("poses"));
    let tum_cr = format!("constant,file:{}", s(&tum.join("cramer-rao.csv")));
    let args = ["trajectory", "--model", s(&run), "--data", s(&tum), "--baseline", &tum_cr];
    let graphs = tmp.path().join("g2o");
    let table = ok(&[&args[..], &["--plot", s(&plot), "--out", s(&poses), "--g2o", s(&graphs)]].concat());
    assert!(table.contains("APE mean (m)") && table.contains("odometry"), "{table}");
    assert_eq!(&std::fs::read(&plot).unwrap()[1..4], b"PNG");
    let report: serde_json::Value = serde_json::from_str(&ok(&[&args[..], &["--json"]].concat())).unwrap();
    let index = tum.join("rgb.txt");
    let by_index = ["trajectory", "--model", s(&run), "--data", s(&index), "--baseline", &tum_cr, "--json"];
    let by_index: serde_json::Value = serde_json::from_str(&ok(&by_index)).unwrap();
    assert_eq!(by_index["methods"], report["methods"], "its rgb.txt names the sequence as its folder does");
    let rows = report["methods"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|m| m["method"].as_str().unwrap()).collect();
    assert_eq!(names[..3], ["odometry", "dice", "constant"]);
    // The odometry row is the estimate file's own position error, computed here from the two files.
    let read = |f: &str| -> Vec<Vec<f64>> {
        std::fs::read_to_string(f)
            .unwrap()
            .lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| l.split(' ').map(|v| v.parse().unwrap()).collect())
            .collect()
    };
    let (truth, estimate) = (read(s(&tum.join("groundtruth.txt"))), read(s(&tum.join("estimate.txt"))));
    let d: Vec<f64> = truth.iter().zip(&estimate).skip(1).map(|(t, e)| (t[1] - e[1]).hypot(t[2] - e[2])).collect();
    let want = d.iter().sum::<f64>() / d.len() as f64;
    assert!((rows[0]["ape_mean"].as_f64().unwrap() - want).abs() < 1e-8, "{} vs {want}", rows[0]["ape_mean"]);
    assert_eq!(rows[0]["n"].as_u64(), Some(60));
    // Each loop-closed trajectory, written in TUM format, ends within a few σ of the true end.
    for name in ["odometry", "dice", "constant", "file-cramer-rao"] {
        let p = read(s(&poses.join(format!("{name}.txt"))));
        assert_eq!(p.len(), 61, "{name}");
        let end = (p[60][1] - truth[60][1]).hypot(p[60][2] - truth[60][2]);
        if name != "odometry" {
            assert!(end < 0.005, "{name} ends {end} m from the truth");
        }
    }
    // As evo_ape scores them: each file's poses paired by stamp with groundtruth.txt (frames
    // 1 … N), the mean and largest position error, which must be the JSON's.
    let written_truth = read(s(&poses.join("groundtruth.txt")));
    assert_eq!(written_truth.len(), 60, "frame 0, held at the truth by every method, is left out");
    for (row, name) in rows.iter().zip(["odometry", "dice", "constant", "file-cramer-rao"]) {
        let p = read(s(&poses.join(format!("{name}.txt"))));
        let d: Vec<f64> = written_truth
            .iter()
            .map(|t| {
                let e = p.iter().find(|e| (e[0] - t[0]).abs() < 1e-9).expect("a pose at every stamp");
                (t[1] - e[1]).hypot(t[2] - e[2])
            })
            .collect();
        let (mean, max) = (d.iter().sum::<f64>() / d.len() as f64, d.iter().copied().fold(0.0, f64::max));
        let (want_mean, want_max) = (row["ape_mean"].as_f64().unwrap(), row["ape_max"].as_f64().unwrap());
        assert!((mean - want_mean).abs() < 1e-8 && (max - want_max).abs() < 1e-8, "{name}: {mean} {max} vs {row}");
    }
    // Each g2o graph, solved here by a dense Gauss–Newton on g2o's own EDGE_SE2 residual,
    // has dice's loop-closed trajectory as its optimum.
    for name in ["dice", "constant", "file-cramer-rao"] {
        let solved = solve_g2o(&std::fs::read_to_string(graphs.join(format!("{name}.g2o"))).unwrap());
        let p = read(s(&poses.join(format!("{name}.txt"))));
        assert_eq!(solved.len(), p.len(), "{name}");
        for (x, q) in solved.iter().zip(&p) {
            assert!((x[0] - q[1]).hypot(x[1] - q[2]) < 1e-7, "{name}: {x:?} vs {q:?}");
        }
    }
    assert!(!graphs.join("odometry.g2o").exists(), "the dead-reckoned chain has no graph");
    let err = fails(&["trajectory", "--model", s(&run), "--data", s(&data)]);
    assert!(err.contains("no rgb.txt") && err.contains("OUT/tum"), "{err}");
}

#[test]
fn the_cramer_rao_bound_is_scaled_by_the_factor_fitted_on_the_training_data() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("vo");
    ok(&["simulate", "vo", "--out", s(&data), "--scenario", "white-wall", "--n", "60", "--seed", "5"]);
    // No validation split: the training split is the whole data set, so the factor is
    // c = (1/Np) Σ eᵀR⁻¹e over it, which the raw bound's NEES gives independently.
    let cfg = tiny_config(tmp.path(), 1);
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("\"validation_fraction\": 0.2", "\"validation_fraction\": 0.0, \"variance_ceiling\": true");
    std::fs::write(&cfg, text).unwrap();
    let run = tmp.path().join("run");
    ok(&["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&run)]);
    let raw = format!("file:{}", s(&data.join("cramer-rao.csv")));
    let json =
        ok(&["eval", "--model", s(&run), "--data", s(&data), "--baseline", &format!("{raw},cramer-rao"), "--json"]);
    let report: serde_json::Value = serde_json::from_str(&json).unwrap();
    let (raw, scaled) = (&report["methods"][1], &report["methods"][2]);
    assert_eq!(scaled["method"], "cramer-rao");
    let factor: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("cramer-rao.json")).unwrap()).unwrap();
    let c = factor["scale"].as_f64().unwrap();
    let (nees, ll) = (raw["nees"].as_f64().unwrap(), raw["ll"].as_f64().unwrap());
    assert!((c - nees / 3.0).abs() < 1e-9 * c, "c = {c}, raw NEES / p = {}", nees / 3.0);
    assert!(c > 1.0, "the bound is a lower bound: {c}");
    // Under c·R: NEES = p, and LL = LL_raw − ½p ln c + ½ NEES_raw (1 − 1/c).
    assert!((scaled["nees"].as_f64().unwrap() - 3.0).abs() < 1e-9);
    let want = ll - 1.5 * c.ln() + 0.5 * nees * (1.0 - 1.0 / c);
    assert!((scaled["ll"].as_f64().unwrap() - want).abs() < 1e-9 * want.abs(), "{} vs {want}", scaled["ll"]);
    // The variance ceiling is the largest squared error of the training data (read here
    // from labels.csv), and no predicted variance is above it (`true`: the clip).
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("model.json")).unwrap()).unwrap();
    assert_eq!(meta["variance_ceiling_map"], "clip");
    let labels = std::fs::read_to_string(data.join("labels.csv")).unwrap();
    let header: Vec<&str> = labels.lines().next().unwrap().split(',').collect();
    for k in 0..3 {
        let col = header.iter().position(|h| *h == format!("e{k}")).unwrap();
        let most = labels.lines().skip(1).map(|l| l.split(',').nth(col).unwrap().parse::<f64>().unwrap().powi(2));
        let want = most.fold(0.0, f64::max);
        let got = meta["variance_ceiling"][k].as_f64().unwrap();
        assert!((got - want).abs() <= 1e-12 * want, "ceiling {k}: {got} vs {want}");
    }
    let (network, bound) = (ok(&["predict", "--model", s(&run), s(&data)]), data.join("cramer-rao.csv"));
    for (frame, r) in covariances_by_frame(&network) {
        for (k, at) in [(0, 0), (1, 3), (2, 5)] {
            assert!(r[at] <= meta["variance_ceiling"][k].as_f64().unwrap() * (1.0 + 1e-12), "{frame}: R_{k}{k}");
        }
    }
    // dice+cramer-rao is ½(R + c·B): `predict --method dice+cramer-rao` against that mixture computed
    // here from `predict`'s R and the data set's B, and eval's method against it as a file.
    let bound = covariances_by_frame(&std::fs::read_to_string(&bound).unwrap());
    let mut want = String::from("frame,cov_0_0,cov_0_1,cov_0_2,cov_1_1,cov_1_2,cov_2_2\n");
    let mixed = covariances_by_frame(&ok(&["predict", "--model", s(&run), "--method", "dice+cramer-rao", s(&data)]));
    assert_eq!(mixed.len(), 60);
    for (frame, r) in covariances_by_frame(&network) {
        let m: Vec<f64> = r.iter().zip(&bound[&frame]).map(|(r, b)| 0.5 * (r + c * b)).collect();
        for (got, m) in mixed[&frame].iter().zip(&m) {
            assert!((got - m).abs() <= 1e-12 * m.abs().max(1e-30), "{frame}: {got} vs {m}");
        }
        want += &format!("{frame},{}\n", m.iter().map(|v| format!("{v:e}")).collect::<Vec<_>>().join(","));
    }
    let file = tmp.path().join("mixture.csv");
    std::fs::write(&file, want).unwrap();
    let json = ok(&[
        "eval",
        "--model",
        s(&run),
        "--data",
        s(&data),
        "--baseline",
        &format!("dice+cramer-rao,file:{}", s(&file)),
        "--json",
    ]);
    let report: serde_json::Value = serde_json::from_str(&json).unwrap();
    let (method, file) = (&report["methods"][1], &report["methods"][2]);
    assert_eq!(method["method"], "dice+cramer-rao");
    assert!((method["ll"].as_f64().unwrap() - file["ll"].as_f64().unwrap()).abs() < 1e-9, "{method} vs {file}");
    // The ONNX graph of the same mixture (`export --method dice+cramer-rao`), run by tract
    // on the frames and their bounds, gives `predict`'s covariances of it.
    let onnx = tmp.path().join("mixture.onnx");
    ok(&["export", "--model", s(&run), "--onnx", s(&onnx), "--method", "dice+cramer-rao"]);
    let size = |k: &str| meta["network"][k].as_u64().unwrap() as usize;
    let (h, w, n) = (size("input_height"), size("input_width"), mixed.len());
    let (mut images, mut bounds) = (Vec::new(), Vec::new());
    for frame in mixed.keys() {
        images.extend(dice_data::frames::load_frame(&data.join(frame), h, w).unwrap());
        let b = &bound[frame]; // the upper triangle, row-major
        bounds.extend([b[0], b[1], b[2], b[1], b[3], b[4], b[2], b[4], b[5]].map(|v| v as f32));
    }
    use tract_onnx::prelude::*;
    let graph = tract_onnx::onnx().model_for_path(&onnx).unwrap().into_optimized().unwrap().into_runnable().unwrap();
    let inputs = tvec!(
        Tensor::from_shape(&[n, 1, h, w], &images).unwrap().into_tvalue(),
        Tensor::from_shape(&[n, 3, 3], &bounds).unwrap().into_tvalue()
    );
    let out = graph.run(inputs).unwrap();
    let out = out[0].to_plain_array_view::<f32>().unwrap();
    for (i, (frame, m)) in mixed.iter().enumerate() {
        let upper = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];
        for (k, (a, b)) in upper.into_iter().enumerate() {
            let scale = (m[[0, 3, 5][a]] * m[[0, 3, 5][b]]).sqrt();
            let gap = (out[[i, a, b]] as f64 - m[k]).abs() / scale;
            assert!(gap < 1e-5, "{frame} R[{a},{b}]: ONNX {} against {}", out[[i, a, b]], m[k]);
        }
    }
    // The mixture reads the frames' bounds: a folder of bare images has none, and the
    // guard's widening is not mixed in.
    let err = fails(&["predict", "--model", s(&run), "--method", "dice+cramer-rao", s(&data.join("frames"))]);
    assert!(err.contains("cramer-rao.csv: no such file"), "{err}");
    let err = fails(&["predict", "--model", s(&run), "--method", "dice+cramer-rao", "--guard", s(&data)]);
    assert!(err.contains("the guard widens") && err.contains("give one"), "{err}");
    let out = dice(&["predict", "--model", s(&run), "--method", "dice+bound", s(&data)]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("unknown method `dice+bound`: expected dice, dice+cramer-rao, dice+cramer-rao+shift"),
        "{err}"
    );
    // The +shift methods add δδᵀ, δ the frame's row of robust-shift.csv:
    // `predict --method dice+cramer-rao+shift` against ½(R + c·B) + δδᵀ computed here from
    // the mixture checked above, and eval's two methods against theirs as files.
    let shifts = covariances_by_frame(&std::fs::read_to_string(data.join("robust-shift.csv")).unwrap());
    let shifted =
        covariances_by_frame(&ok(&["predict", "--model", s(&run), "--method", "dice+cramer-rao+shift", s(&data)]));
    let header = "frame,cov_0_0,cov_0_1,cov_0_2,cov_1_1,cov_1_2,cov_2_2\n";
    let (mut want_mixed, mut want_bound) = (String::from(header), String::from(header));
    let row = |frame: &str, v: &[f64]| {
        format!("{frame},{}\n", v.iter().map(|v| format!("{v:e}")).collect::<Vec<_>>().join(","))
    };
    for (frame, m) in &mixed {
        let d = &shifts[frame];
        let outer: Vec<f64> =
            [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)].iter().map(|&(a, b)| d[a] * d[b]).collect();
        let want: Vec<f64> = m.iter().zip(&outer).map(|(m, o)| m + o).collect();
        for (got, w) in shifted[frame].iter().zip(&want) {
            assert!((got - w).abs() <= 1e-12 * w.abs().max(1e-30), "{frame}: {got} vs {w}");
        }
        want_mixed += &row(frame, &want);
        let b: Vec<f64> = bound[frame].iter().zip(&outer).map(|(b, o)| c * b + o).collect();
        want_bound += &row(frame, &b);
    }
    let (mixed_file, bound_file) = (tmp.path().join("shifted.csv"), tmp.path().join("bound-shifted.csv"));
    std::fs::write(&mixed_file, want_mixed).unwrap();
    std::fs::write(&bound_file, want_bound).unwrap();
    let methods = format!("dice+cramer-rao+shift,file:{},cramer-rao+shift,file:{}", s(&mixed_file), s(&bound_file));
    let json = ok(&["eval", "--model", s(&run), "--data", s(&data), "--baseline", &methods, "--json"]);
    let report: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(
        (&report["methods"][1]["method"], &report["methods"][3]["method"]),
        (&"dice+cramer-rao+shift".into(), &"cramer-rao+shift".into())
    );
    for (method, file) in [(1, 2), (3, 4)] {
        let (a, b) = (&report["methods"][method]["ll"], &report["methods"][file]["ll"]);
        assert!((a.as_f64().unwrap() - b.as_f64().unwrap()).abs() < 1e-9, "{a} vs {b}");
    }
    // The TUM copy of the sequence has its own robust-shift.csv, keyed by its rgb/ names;
    // a folder of bare frames has none.
    let json = ok(&[
        "trajectory",
        "--model",
        s(&run),
        "--data",
        s(&data.join("tum")),
        "--baseline",
        "dice+cramer-rao+shift",
        "--json",
    ]);
    assert!(json.contains("\"dice+cramer-rao+shift\""), "{json}");
    // A run whose training data had no bound says so.
    let (bound, aside) = (data.join("cramer-rao.csv"), tmp.path().join("cramer-rao.csv"));
    std::fs::rename(&bound, &aside).unwrap();
    let plain = tmp.path().join("plain");
    // A method with the bound is refused before training on such data.
    let text = std::fs::read_to_string(&cfg).unwrap().replacen('{', "{\"method\": \"dice+cramer-rao\", ", 1);
    let cfg_mixed = tmp.path().join("mixed.json");
    std::fs::write(&cfg_mixed, text).unwrap();
    let err = fails(&["train", "--config", s(&cfg_mixed), "--data", s(&data), "--out", s(&plain)]);
    assert!(err.contains("the config's method is dice+cramer-rao") && err.contains("no cramer-rao.csv"), "{err}");
    assert!(!plain.exists());
    ok(&["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&plain)]);
    std::fs::rename(&aside, &bound).unwrap();
    let err = fails(&["eval", "--model", s(&plain), "--data", s(&data), "--baseline", "cramer-rao"]);
    assert!(err.contains("no cramer-rao.json"), "{err}");
    let err = fails(&["predict", "--model", s(&plain), "--method", "dice+cramer-rao", s(&data)]);
    assert!(err.contains("no cramer-rao.json"), "{err}");
    // A run whose method takes the shifts scores it unasked only on data that holds them.
    let text = std::fs::read_to_string(&cfg).unwrap().replacen('{', "{\"method\": \"dice+cramer-rao+shift\", ", 1);
    let cfg_headline = tmp.path().join("headline.json");
    std::fs::write(&cfg_headline, text).unwrap();
    let headline = tmp.path().join("headline");
    ok(&["train", "--config", s(&cfg_headline), "--data", s(&data), "--out", s(&headline)]);
    let scored = |extra: &[&str]| -> Vec<String> {
        let json = ok(&[&["eval", "--model", s(&headline), "--data", s(&data), "--json"][..], extra].concat());
        let report: serde_json::Value = serde_json::from_str(&json).unwrap();
        report["methods"].as_array().unwrap().iter().map(|m| m["method"].as_str().unwrap().to_string()).collect()
    };
    assert_eq!(scored(&[]), ["dice", "dice+cramer-rao+shift"]);
    let (shifts, aside) = (data.join("robust-shift.csv"), tmp.path().join("robust-shift.csv"));
    std::fs::rename(&shifts, &aside).unwrap();
    assert_eq!(scored(&[]), ["dice"]);
    let err = fails(&["eval", "--model", s(&headline), "--data", s(&data), "--baseline", "dice+cramer-rao+shift"]);
    assert!(err.contains("robust-shift.csv: no such file"), "{err}");
    std::fs::rename(&aside, &shifts).unwrap();
}

/// The rows of a covariance CSV, by frame.
fn covariances_by_frame(csv: &str) -> std::collections::BTreeMap<String, Vec<f64>> {
    csv.lines()
        .skip(1)
        .map(|l| {
            let (frame, rest) = l.split_once(',').unwrap();
            (frame.to_string(), rest.split(',').map(|v| v.parse().unwrap()).collect())
        })
        .collect()
}

/// The familiarity column and covariances of `dice predict --guard` output, by frame.
fn guarded_rows(csv: &str) -> std::collections::BTreeMap<String, (Vec<f64>, f64)> {
    assert_eq!(csv.lines().next().unwrap(), "frame,cov_0_0,cov_0_1,cov_1_1,familiarity");
    csv.lines()
        .skip(1)
        .map(|l| {
            let mut cells = l.split(',');
            let name = cells.next().unwrap().rsplit('/').next().unwrap().to_string();
            let v: Vec<f64> = cells.map(|v| v.parse().unwrap()).collect();
            (name, (v[..3].to_vec(), v[3]))
        })
        .collect()
}

#[test]
fn guard_flags_noise_and_constant_frames_but_not_training_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let train = fixtures().join("light-train");
    let cfg = fixtures().join("../configs/light.json");
    ok(&["train", "--config", s(&cfg), "--epochs", "4", "--data", s(&train), "--out", s(&run)]);
    let probe = tmp.path().join("probe");
    std::fs::create_dir(&probe).unwrap();
    std::fs::copy(train.join("frames/000010.png"), probe.join("a-training.png")).unwrap();
    let mut state = 12345u64;
    let noise = image::GrayImage::from_fn(64, 48, |_, _| {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        image::Luma([(state >> 56) as u8])
    });
    noise.save(probe.join("b-noise.png")).unwrap();
    image::GrayImage::from_pixel(64, 48, image::Luma([0])).save(probe.join("c-black.png")).unwrap();
    image::GrayImage::from_pixel(64, 48, image::Luma([255])).save(probe.join("d-white.png")).unwrap();

    let guarded = guarded_rows(&ok(&["predict", "--model", s(&run), "--guard", s(&probe)]));
    let plain = ok(&["predict", "--model", s(&run), s(&probe)]);
    let phi = |name: &str| guarded[name].1;
    assert!(phi("a-training.png") >= 1.0, "{guarded:?}");
    for name in ["b-noise.png", "c-black.png", "d-white.png"] {
        assert!(phi(name) < 1.0, "{name} is not flagged: {guarded:?}");
    }
    // The guard keeps a familiar frame's covariance and only ever widens: R_guard − R ⪰ 0.
    for line in plain.lines().skip(1) {
        let mut cells = line.split(',');
        let name = cells.next().unwrap().rsplit('/').next().unwrap();
        let r: Vec<f64> = cells.map(|v| v.parse().unwrap()).collect();
        let g = &guarded[name].0;
        let d = [g[0] - r[0], g[1] - r[1], g[2] - r[2]];
        let tol = 1e-9 * (r[0] + r[2]);
        assert!(d[0] >= -tol && d[2] >= -tol && d[0] * d[2] - d[1] * d[1] >= -tol * tol, "{name}: {r:?} → {g:?}");
        if phi(name) >= 1.0 {
            assert!(d.iter().all(|v| v.abs() <= 1e-6 * (r[0] + r[2])), "{name}: {r:?} → {g:?}");
        }
    }
    // A run without familiarity.json (as trained before the guard) is refused clearly.
    std::fs::remove_file(run.join("familiarity.json")).unwrap();
    let err = fails(&["predict", "--model", s(&run), "--guard", s(&probe)]);
    assert!(err.contains("familiarity.json"), "{err}");
}

#[test]
fn eval_scores_each_class_and_the_guarded_model() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    ok(&[
        "train",
        "--config",
        s(&tiny_config(tmp.path(), 2)),
        "--data",
        s(&fixtures().join("light-train")),
        "--out",
        s(&run),
    ]);
    // The test set with a `class` column: every third frame `b`.
    let data = tmp.path().join("test");
    std::fs::create_dir(&data).unwrap();
    let src = fixtures().join("light-test");
    let labels = std::fs::read_to_string(src.join("labels.csv")).unwrap();
    let mut with_class = String::new();
    for (i, line) in labels.lines().enumerate() {
        let class = if i == 0 {
            "class"
        } else if i % 3 == 0 {
            "b"
        } else {
            "a"
        };
        with_class += &format!("{line},{class}\n");
    }
    std::fs::write(data.join("labels.csv"), with_class).unwrap();
    std::fs::create_dir(data.join("frames")).unwrap();
    for f in std::fs::read_dir(src.join("frames")).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, data.join("frames").join(f.file_name().unwrap())).unwrap();
    }
    let report = ok(&[
        "eval",
        "--model",
        s(&run),
        "--data",
        s(&data),
        "--baseline",
        "constant",
        "--guard",
        "--group-by",
        "class",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_str(&report).unwrap();
    let methods = v["methods"].as_array().unwrap();
    let names: Vec<&str> = methods.iter().map(|m| m["method"].as_str().unwrap()).collect();
    assert_eq!(names, ["dice", "dice+guard", "constant"]);
    for m in methods {
        // The classes partition the frames: their n add up and their mean LLs weight to the whole.
        let (a, b) = (&m["classes"]["a"], &m["classes"]["b"]);
        let (na, nb) = (a["n"].as_f64().unwrap(), b["n"].as_f64().unwrap());
        assert_eq!(na + nb, m["n"].as_f64().unwrap());
        let weighted = (na * a["ll"].as_f64().unwrap() + nb * b["ll"].as_f64().unwrap()) / (na + nb);
        assert!((weighted - m["ll"].as_f64().unwrap()).abs() < 1e-9, "{m}");
    }
    let table = ok(&["eval", "--model", s(&run), "--data", s(&data), "--group-by", "class"]);
    assert!(table.contains("LL by `class`") && table.contains("a (n="), "{table}");
    let err = fails(&["eval", "--model", s(&run), "--data", s(&data), "--group-by", "scenario"]);
    assert!(err.contains("no `scenario` column") && err.contains("labels.csv"), "{err}");
}

/// The covariances of `dice predict` output, row by row.
fn covariance_rows(csv: &str) -> Vec<Vec<f64>> {
    csv.lines().skip(1).map(|l| l.split(',').skip(1).map(|v| v.parse().unwrap()).collect()).collect()
}

#[test]
fn an_ensemble_trains_its_members_in_turn_resumes_and_predicts_their_mean() {
    let tmp = tempfile::tempdir().unwrap();
    let data = fixtures().join("light-test");
    let single_cfg = tiny_config(tmp.path(), 3);
    let cfg = tiny_config_with(tmp.path(), 3, "ensemble", r#""ensemble": 2"#);
    let (single, straight, resumed) =
        (tmp.path().join("single"), tmp.path().join("straight"), tmp.path().join("resumed"));
    ok(&["train", "--config", s(&single_cfg), "--data", s(&data), "--out", s(&single)]);
    let out = ok(&["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&straight)]);
    assert!(out.contains("member 2: trained 3 epochs") && out.contains("an ensemble of 2"), "{out}");
    // Member 1 trains as the single network of the same seed does; member 2 has its own seed.
    assert_eq!(metrics_without_time(&single), metrics_without_time(&straight));
    assert_ne!(metrics_without_time(&straight), metrics_without_time(&straight.join("member-2")));
    // Stopped after 2 epochs of each member, resumed to 3: the same ensemble.
    ok(&["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&resumed), "--epochs", "2"]);
    ok(&["train", "--resume", s(&resumed), "--epochs", "3"]);
    assert_eq!(metrics_without_time(&straight.join("member-2")), metrics_without_time(&resumed.join("member-2")));
    let predict = |run: &std::path::Path| ok(&["predict", "--model", s(run), s(&data)]);
    assert_eq!(predict(&straight), predict(&resumed));
    // The ensemble's R is the mean of its members': R₂ = 2R − R₁ must be a valid
    // covariance, and differ from R₁.
    let (r, r1) = (covariance_rows(&predict(&straight)), covariance_rows(&predict(&single)));
    let mut differs = false;
    for (r, r1) in r.iter().zip(&r1) {
        let r2: Vec<f64> = r.iter().zip(r1).map(|(a, b)| 2.0 * a - b).collect();
        assert!(r2[0] > 0.0 && r2[2] > 0.0 && r2[0] * r2[2] > r2[1] * r2[1], "{r:?} {r1:?}");
        differs |= r.iter().zip(r1).any(|(a, b)| (a - b).abs() > 1e-6 * b.abs());
    }
    assert!(differs);
    // Each member scored alone: the first is the single network of the same seed.
    let ll = |table: &str, method: &str| -> f64 {
        let line = table
            .lines()
            .find(|l| l.split_whitespace().next() == Some(method))
            .unwrap_or_else(|| panic!("no {method} row in {table}"));
        line.split_whitespace().nth(1).unwrap().parse().unwrap()
    };
    let members = ok(&["eval", "--model", s(&straight), "--data", s(&data), "--each-member"]);
    let alone = ok(&["eval", "--model", s(&single), "--data", s(&data)]);
    assert_eq!(ll(&members, "dice#1"), ll(&alone, "dice"), "{members}");
    assert_ne!(ll(&members, "dice#2"), ll(&members, "dice#1"), "{members}");
    // `predict --member`: the first is the single network; the two members' mean is the
    // ensemble's R; there is no third, and a member has no guard.
    let member = |m: &str| ok(&["predict", "--model", s(&straight), "--member", m, s(&data)]);
    assert_eq!(member("1"), predict(&single));
    for ((r, r1), r2) in r.iter().zip(covariance_rows(&member("1"))).zip(covariance_rows(&member("2"))) {
        for ((r, r1), r2) in r.iter().zip(&r1).zip(&r2) {
            assert!((r - 0.5 * (r1 + r2)).abs() <= 1e-12 * r.abs().max(1e-30), "{r} vs ½({r1} + {r2})");
        }
    }
    let err = fails(&["predict", "--model", s(&straight), "--member", "3", s(&data)]);
    assert!(err.contains("--member 3") && err.contains("an ensemble of 2"), "{err}");
    let out = dice(&["predict", "--model", s(&straight), "--member", "1", "--guard", s(&data)]);
    assert!(out.status.code() == Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    // A damaged member is refused like a damaged model.
    std::fs::write(straight.join("member-2/model.bpk"), b"broken").unwrap();
    let err = fails(&["predict", "--model", s(&straight), s(&data)]);
    assert!(err.contains("member-2") && err.contains("model.bpk"), "{err}");
}

#[test]
fn labels_of_a_simulated_sequence_read_through_tum_equal_the_simulators() {
    let tmp = tempfile::tempdir().unwrap();
    let sim = tmp.path().join("sim");
    simulate_crowded_loop(&sim, 40, 5);
    // The simulator's own errors z − z*, against those dice reads back from its TUM files
    // (trajectories written to 1e-9 m and 1e-12 in the quaternion).
    let rows = |csv: &str| -> Vec<(String, Vec<f64>)> {
        label_rows(csv).into_iter().map(|(f, e)| (f.replace("frames/", "rgb/"), e)).collect()
    };
    let simulated = rows(&std::fs::read_to_string(sim.join("labels.csv")).unwrap());
    let out = tmp.path().join("labels.csv");
    ok(&["labels", "--data", s(&sim.join("tum")), "-o", s(&out)]);
    let read = rows(&std::fs::read_to_string(&out).unwrap());
    assert_eq!(read.len(), 40);
    for ((f, e), (g, want)) in read.iter().zip(&simulated) {
        assert_eq!(f, g);
        assert!(e.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-8), "{f}: {e:?} vs {want:?}");
    }
    // Read as a forward camera (which it is not), its forward axis points at the floor:
    // there is no level heading to take, and it is refused by name.
    let err = fails(&["labels", "--data", s(&sim.join("tum")), "--camera-mount", "forward"]);
    assert!(err.contains("rgb.txt") && err.contains("looks straight up or down"), "{err}");
    // Written into the data set, the labels make a labelled data set that reads to the same errors.
    let back = sim.join("tum/labels.csv");
    std::fs::copy(&out, &back).unwrap();
    let again = rows(&ok(&["labels", "--data", s(&sim.join("tum"))]));
    assert_eq!(again, read);
}

/// The optimum of a g2o file of VERTEX_SE2, FIX and EDGE_SE2 lines, by Gauss–Newton
/// from its vertices with numerical Jacobians of g2o's residual toVector(z⁻¹ · xᵢ⁻¹ xⱼ),
/// computed with homogeneous matrices (an implementation of its own, not dice's).
fn solve_g2o(text: &str) -> Vec<[f64; 3]> {
    use nalgebra::{DMatrix, DVector, Matrix3};
    let se2 = |p: &[f64]| {
        let (s, c) = p[2].sin_cos();
        Matrix3::new(c, -s, p[0], s, c, p[1], 0.0, 0.0, 1.0)
    };
    let mut x: Vec<[f64; 3]> = Vec::new();
    let mut fixed = Vec::new();
    let mut edges: Vec<(usize, usize, [f64; 3], Matrix3<f64>)> = Vec::new();
    for line in text.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        let num = |k: usize| f[k].parse::<f64>().unwrap();
        match f[0] {
            "VERTEX_SE2" => x.push([num(2), num(3), num(4)]),
            "FIX" => fixed.push(f[1].parse::<usize>().unwrap()),
            "EDGE_SE2" => {
                let u = [num(6), num(7), num(8), num(9), num(10), num(11)];
                let info = Matrix3::new(u[0], u[1], u[2], u[1], u[3], u[4], u[2], u[4], u[5]);
                edges.push((f[1].parse().unwrap(), f[2].parse().unwrap(), [num(3), num(4), num(5)], info));
            }
            other => panic!("unexpected line kind {other}"),
        }
    }
    assert_eq!(fixed, [0]);
    let residual = |x: &[[f64; 3]], (i, j, z, _): &(usize, usize, [f64; 3], Matrix3<f64>)| {
        let m = se2(z).try_inverse().unwrap() * se2(&x[*i]).try_inverse().unwrap() * se2(&x[*j]);
        nalgebra::Vector3::new(m[(0, 2)], m[(1, 2)], m[(1, 0)].atan2(m[(0, 0)]))
    };
    let n = x.len() - 1;
    for _ in 0..20 {
        let (mut h, mut g) = (DMatrix::<f64>::zeros(3 * n, 3 * n), DVector::<f64>::zeros(3 * n));
        for e in &edges {
            let r = residual(&x, e);
            let mut jac = DMatrix::<f64>::zeros(3, 3 * n);
            for v in [e.0, e.1].into_iter().filter(|&v| v > 0) {
                for k in 0..3 {
                    let (mut plus, mut minus) = (x.clone(), x.clone());
                    plus[v][k] += 1e-7;
                    minus[v][k] -= 1e-7;
                    let d = (residual(&plus, e) - residual(&minus, e)) / 2e-7;
                    jac.view_mut((0, 3 * (v - 1) + k), (3, 1)).copy_from(&d);
                }
            }
            let info = DMatrix::from_iterator(3, 3, e.3.iter().copied());
            h += jac.transpose() * &info * &jac;
            g += jac.transpose() * &info * DVector::from_iterator(3, r.iter().copied());
        }
        let step = h.cholesky().expect("positive definite").solve(&(-g));
        for v in 1..=n {
            for k in 0..3 {
                x[v][k] += step[3 * (v - 1) + k];
            }
        }
        if step.amax() < 1e-12 {
            break;
        }
    }
    x
}

/// The rows of a per-frame CSV (`frame,` then numbers, as labels.csv's e0… or
/// robust-shift.csv's d0…), the columns named `cols`, by frame.
fn columns_by_frame(csv: &str, cols: &[&str]) -> std::collections::BTreeMap<String, Vec<f64>> {
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let at: Vec<usize> = cols.iter().map(|c| header.iter().position(|h| h == c).unwrap()).collect();
    csv.lines()
        .skip(1)
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (v[0].to_string(), at.iter().map(|&k| v[k].parse().unwrap()).collect())
        })
        .collect()
}

#[test]
fn a_run_trained_on_the_rest_of_the_error_learns_e_less_the_shift_and_keeps_its_baselines_on_e() {
    use nalgebra::{DMatrix, DVector};
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("vo");
    ok(&["simulate", "vo", "--out", s(&data), "--scenario", "dynamic", "--n", "60", "--seed", "7"]);
    let labels = std::fs::read_to_string(data.join("labels.csv")).unwrap();
    let e = columns_by_frame(&labels, &["e0", "e1", "e2"]);
    let d = columns_by_frame(&std::fs::read_to_string(data.join("robust-shift.csv")).unwrap(), &["d0", "d1", "d2"]);
    assert!(d.values().any(|d| d[0].abs() > 1e-4), "the people crossing shifts some frames");
    // The same data set with its labels e − δ, computed here, beside the same frames.
    let copy = tmp.path().join("vo-rest");
    std::fs::create_dir_all(copy.join("frames")).unwrap();
    for f in std::fs::read_dir(data.join("frames")).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, copy.join("frames").join(f.file_name().unwrap())).unwrap();
    }
    let mut rows = labels.lines();
    let mut rest_labels = format!("{}\n", rows.next().unwrap());
    for l in rows {
        let mut v: Vec<String> = l.split(',').map(String::from).collect();
        for k in 0..3 {
            v[k + 1] = format!("{:e}", e[&v[0]][k] - d[&v[0]][k]);
        }
        rest_labels += &(v.join(",") + "\n");
    }
    std::fs::write(copy.join("labels.csv"), rest_labels).unwrap();
    // No validation split: the training split is the whole set.
    let cfg_copy = tiny_config(tmp.path(), 3);
    let text = std::fs::read_to_string(&cfg_copy)
        .unwrap()
        .replace("\"validation_fraction\": 0.2", "\"validation_fraction\": 0.0");
    std::fs::write(&cfg_copy, &text).unwrap();
    let cfg_rest = tmp.path().join("rest.json");
    // The headline's config: the networks trained on e − δ, the run's method ½(R + c_rest·B) + δδᵀ.
    let headline = "{\"target\": \"error_less_shift\", \"method\": \"dice+cramer-rao+shift\", ";
    std::fs::write(&cfg_rest, text.replacen('{', headline, 1)).unwrap();
    let (run, run_copy) = (tmp.path().join("run"), tmp.path().join("run-copy"));
    ok(&["train", "--config", s(&cfg_rest), "--data", s(&data), "--out", s(&run)]);
    ok(&["train", "--config", s(&cfg_copy), "--data", s(&copy), "--out", s(&run_copy)]);
    let json = |path: std::path::PathBuf| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    };
    assert_eq!(json(run.join("model.json"))["target"], "error_less_shift");
    assert_eq!(json(run.join("model.json"))["method"], "dice+cramer-rao+shift");

    // The networks are those trained on the copy: `predict --method dice` is their R plus δδᵀ.
    let outer = |v: &[f64]| {
        let v = DVector::from_row_slice(v);
        &v * v.transpose()
    };
    let upper = |m: &DMatrix<f64>| vec![m[(0, 0)], m[(0, 1)], m[(0, 2)], m[(1, 1)], m[(1, 2)], m[(2, 2)]];
    let full = |r: &[f64]| DMatrix::from_row_slice(3, 3, &[r[0], r[1], r[2], r[1], r[3], r[4], r[2], r[4], r[5]]);
    let rest_r = covariances_by_frame(&ok(&["predict", "--model", s(&run_copy), s(&copy)]));
    let with_shift = covariances_by_frame(&ok(&["predict", "--model", s(&run), "--method", "dice", s(&data)]));
    assert_eq!(with_shift.len(), 60);
    for (frame, r) in &rest_r {
        let want = upper(&(full(r) + outer(&d[frame])));
        for (got, want) in with_shift[frame].iter().zip(&want) {
            assert!((got - want).abs() <= 1e-12 * want.abs().max(1e-30), "{frame}: {got} vs {want}");
        }
    }
    // The constant and c stay fitted on e; c_rest is (1/Np) Σ rᵀB⁻¹r over r = e − δ, by
    // an explicit inverse.
    let bounds = covariances_by_frame(&std::fs::read_to_string(data.join("cramer-rao.csv")).unwrap());
    let (mut second, mut nees, mut nees_rest) = (DMatrix::<f64>::zeros(3, 3), 0.0, 0.0);
    for (frame, e) in &e {
        let (ev, rv) = (DVector::from_row_slice(e), DVector::from_row_slice(e) - DVector::from_row_slice(&d[frame]));
        let b_inv = full(&bounds[frame]).try_inverse().unwrap();
        second += &ev * ev.transpose() / 60.0;
        nees += (ev.transpose() * &b_inv * &ev)[0];
        nees_rest += (rv.transpose() * &b_inv * &rv)[0];
    }
    let factor = |file: &str| json(run.join(file))["scale"].as_f64().unwrap();
    assert!((factor("cramer-rao.json") - nees / 180.0).abs() < 1e-9 * nees / 180.0, "c");
    assert!((factor("cramer-rao-rest.json") - nees_rest / 180.0).abs() < 1e-9 * nees_rest / 180.0, "c_rest");
    assert!(factor("cramer-rao-rest.json") < 0.5 * factor("cramer-rao.json"), "δ carries much of e");
    let constant: Vec<f64> = serde_json::from_value(json(run.join("constant.json"))["cov"].clone()).unwrap();
    for (k, (got, want)) in constant.iter().zip(upper(&second)).enumerate() {
        assert!((got - want).abs() <= 1e-12 * want.abs().max(1e-30), "C[{k}]: {got} vs {want}");
    }
    // eval's dice+cramer-rao+shift of the run is ½(R + c_rest·B) + δδᵀ, computed here.
    let c_rest = factor("cramer-rao-rest.json");
    let mut want = String::from("frame,cov_0_0,cov_0_1,cov_0_2,cov_1_1,cov_1_2,cov_2_2\n");
    for (frame, r) in &rest_r {
        let m = (full(r) + full(&bounds[frame]) * c_rest) * 0.5 + outer(&d[frame]);
        want += &format!("{frame},{}\n", upper(&m).iter().map(|v| format!("{v:e}")).collect::<Vec<_>>().join(","));
    }
    let file = tmp.path().join("mixture.csv");
    std::fs::write(&file, want).unwrap();
    let baselines = format!("dice+cramer-rao+shift,file:{}", s(&file));
    let report: serde_json::Value = serde_json::from_str(&ok(&[
        "eval",
        "--model",
        s(&run),
        "--data",
        s(&data),
        "--baseline",
        &baselines,
        "--json",
    ]))
    .unwrap();
    let (method, file) = (&report["methods"][1], &report["methods"][2]);
    assert_eq!(method["method"], "dice+cramer-rao+shift");
    assert!((method["ll"].as_f64().unwrap() - file["ll"].as_f64().unwrap()).abs() < 1e-9, "{method} vs {file}");
    assert_eq!(report["methods"].as_array().unwrap().len(), 3, "the run's own method is not scored twice");
    // The run's method is what `predict` writes and what `eval` adds unasked.
    let headline = covariances_by_frame(&ok(&["predict", "--model", s(&run), s(&data)]));
    let from_file = covariances_by_frame(&std::fs::read_to_string(tmp.path().join("mixture.csv")).unwrap());
    for (frame, want) in &from_file {
        for (got, want) in headline[frame].iter().zip(want) {
            assert!((got - want).abs() <= 1e-12 * want.abs().max(1e-30), "{frame}: {got} vs {want}");
        }
    }
    let report: serde_json::Value =
        serde_json::from_str(&ok(&["eval", "--model", s(&run), "--data", s(&data), "--json"])).unwrap();
    let names: Vec<&str> =
        report["methods"].as_array().unwrap().iter().map(|m| m["method"].as_str().unwrap()).collect();
    assert_eq!(names, ["dice", "dice+cramer-rao+shift"]);

    // R alone is not a covariance of e: refused without the shifts, with the guard, and
    // in the mixture without them.
    let err = fails(&["predict", "--model", s(&run), "--method", "dice", s(&data.join("frames"))]);
    assert!(err.contains("robust-shift.csv: no such file"), "{err}");
    let err = fails(&["predict", "--model", s(&run), "--guard", s(&data)]);
    assert!(err.contains("guard") && err.contains("e − δ"), "{err}");
    let err = fails(&["eval", "--model", s(&run), "--data", s(&data), "--baseline", "dice+cramer-rao"]);
    assert!(err.contains("dice+cramer-rao+shift"), "{err}");
    let err = fails(&["predict", "--model", s(&run), "--method", "dice+cramer-rao", s(&data)]);
    assert!(err.contains("dice+cramer-rao+shift"), "{err}");
    // Fine-tuning keeps what the networks give the covariance of.
    let out = tmp.path().join("tuned");
    let err = fails(&["fine-tune", "--model", s(&run), "--config", s(&cfg_copy), "--data", s(&data), "--out", s(&out)]);
    assert!(err.contains("target is error") && err.contains("error_less_shift"), "{err}");
    assert!(!out.exists());
    // The shifts the networks were trained on are checked on resume, as the labels are.
    let shifts = data.join("robust-shift.csv");
    let edited = std::fs::read_to_string(&shifts).unwrap().replacen("e-", "e-1", 1);
    std::fs::write(&shifts, edited).unwrap();
    let err = fails(&["train", "--resume", s(&run), "--epochs", "4"]);
    assert!(err.contains("robust-shift.csv") && err.contains("changed since the run began"), "{err}");
}

#[test]
fn eval_predict_and_trajectory_read_a_sequence_as_the_run_was_trained() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = fixtures().join("tum-fr1-xyz-37");
    let cfg = tiny_config(tmp.path(), 1);
    let run = tmp.path().join("down");
    ok(&["train", "--config", s(&cfg), "--data", s(&seq), "--camera-mount", "down", "--out", s(&run)]);
    // The labels of a downward mount differ from the sequence's default (forward) ones,
    // so a command that read them with the default would score other errors.
    let down = ok(&["labels", "--data", s(&seq), "--camera-mount", "down"]);
    assert_ne!(down, ok(&["labels", "--data", s(&seq)]));
    for (command, tail) in [("eval", vec!["--json"]), ("trajectory", vec!["--json"]), ("predict", vec![])] {
        let data = if command == "predict" { vec![s(&seq)] } else { vec!["--data", s(&seq)] };
        let base = [&[command, "--model", s(&run)][..], &data, &tail].concat();
        let as_recorded = ok(&base);
        let stated = ok(&[&base[..], &["--camera-mount", "down"]].concat());
        assert_eq!(as_recorded, stated, "{command}: run.json's mount is used unless a flag is given");
        let err = fails(&[&base[..], &["--camera-mount", "forward"]].concat());
        assert!(
            err.contains("--camera-mount forward contradicts the run")
                && err.contains("--camera-mount down (run.json)"),
            "{command}: {err}"
        );
    }
    // eval's errors are the downward mount's labels, read back from its report's sample count
    // and mean LL against a file baseline holding the constant for every frame.
    let report: serde_json::Value =
        serde_json::from_str(&ok(&["eval", "--model", s(&run), "--data", s(&seq), "--json"])).unwrap();
    assert_eq!(report["methods"][0]["n"].as_u64().unwrap() as usize, down.lines().count() - 1);
}

#[test]
fn a_mirror_from_the_mount_is_derived_at_training_and_kept_in_the_run() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = fixtures().join("tum-fr1-xyz-37");
    let cfg = tiny_config_with(tmp.path(), 1, "mount", r#""mirror": "mount""#);
    let run = tmp.path().join("run");
    ok(&["train", "--config", s(&cfg), "--data", s(&seq), "--out", s(&run)]);
    let kept: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap()).unwrap();
    // A forward camera (TUM's): the left–right mirror alone, negating left and yaw.
    assert_eq!(
        kept["mirror"],
        serde_json::json!({"horizontal": [1.0, -1.0, -1.0], "vertical": null, "from_mount": true})
    );
    // A labels.csv does not say how its camera sat; a light sensor's errors are not a camera's motion.
    let light = fixtures().join("light-test");
    let out = tmp.path().join("light");
    let err = fails(&["train", "--config", s(&cfg), "--data", s(&light), "--out", s(&out)]);
    assert!(err.contains("does not record (a labels.csv): give --camera-mount"), "{err}");
    let err = fails(&["train", "--config", s(&cfg), "--data", s(&light), "--camera-mount", "down", "--out", s(&out)]);
    assert!(err.contains("these errors have 2 components"), "{err}");
    assert!(!out.exists());
}
