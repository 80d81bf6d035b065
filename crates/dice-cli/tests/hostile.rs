//! Hostile inputs through the binary, one test per class of protection
//! (docs/internals.md, "Reliability"): nothing dice did not make is replaced or
//! deleted, nothing hangs, a closed reader ends the output quietly.

mod common;
use std::os::unix::fs::FileTypeExt;
use std::path::Path;
use std::time::{Duration, Instant};

use common::*;

fn mkfifo(path: &Path) {
    assert!(std::process::Command::new("mkfifo").arg(path).status().unwrap().success());
}

/// Runs dice with `env`, killing it after `limit`; returns its output, or panics if it hung.
fn dice_within(limit: Duration, args: &[&str], env: &[(&str, &str)]) -> std::process::Output {
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_dice"))
        .args(args)
        .envs(env.iter().copied())
        .env("RAYON_NUM_THREADS", "2")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > limit {
            child.kill().unwrap();
            panic!("dice {args:?} still running after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// A copy of the fixture `name` at `to`, for a test that may write beside it.
fn copy_fixture(name: &str, to: &Path) {
    assert!(std::process::Command::new("cp").arg("-r").arg(fixtures().join(name)).arg(to).status().unwrap().success());
}

#[test]
fn outputs_never_replace_what_dice_did_not_make() {
    let tmp = tempfile::tempdir().unwrap();
    let run = trained_run(tmp.path());
    let data = fixtures().join("light-test");
    let want = ok(&["predict", "--model", s(&run), s(&data)]);
    let out = tmp.path().join("out");
    std::fs::create_dir(&out).unwrap();

    // The data set's labels file names the same frames as its folder (as `eval --data` takes it).
    assert_eq!(ok(&["predict", "--model", s(&run), s(&data.join("labels.csv"))]), want);

    // Two folders holding the same relative path would give two rows one name: refused.
    for d in ["a", "b"] {
        std::fs::create_dir_all(out.join(d)).unwrap();
        image::GrayImage::new(16, 12).save(out.join(d).join("x.png")).unwrap();
    }
    let err = fails(&["predict", "--model", s(&run), s(&out.join("a")), s(&out.join("b"))]);
    assert!(err.contains("both hold a frame named `x.png`"), "{err}");
    for d in ["a", "b"] {
        std::fs::remove_dir_all(out.join(d)).unwrap();
    }

    // A FIFO gets the CSV as a stream and stays a FIFO.
    let fifo = out.join("covs.fifo");
    mkfifo(&fifo);
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read_to_string(fifo).unwrap())
    };
    ok(&["predict", "--model", s(&run), s(&data), "-o", s(&fifo)]);
    assert_eq!(reader.join().unwrap(), want);
    assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());

    // A symbolic link is written through: its target gets the CSV, the link stays.
    let target = out.join("target.csv");
    std::fs::write(&target, "old").unwrap();
    let link = out.join("link.csv");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    ok(&["predict", "--model", s(&run), s(&data), "-o", s(&link)]);
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
    assert_eq!(std::fs::read_to_string(&target).unwrap(), want);

    // A directory is refused by name and left as it was.
    let before = snapshot(&out);
    let err = fails(&["predict", "--model", s(&run), s(&data), "-o", s(&out)]);
    assert!(err.contains(s(&out)) && err.contains("is a directory"), "{err}");
    // Figures are outputs like any other.
    let err = fails(&["plot-training", s(&run), "--out", s(&out)]);
    assert!(err.contains("is a directory"), "{err}");
    assert_eq!(snapshot(&out), before);

    // Interrupted (SIGINT, SIGTERM) with the output complete but not yet renamed:
    // the temporary file is removed, the previous file stays.
    let covs = out.join("covs.csv");
    std::fs::write(&covs, "previous").unwrap();
    let before = snapshot(&out);
    for signal in ["INT", "TERM"] {
        let args = ["predict", "--model", s(&run), s(&data), "-o", s(&covs)];
        let env = [("DICE_CRASH_AT", "tmp:covs.csv"), ("DICE_CRASH_SIGNAL", signal)];
        let result = dice_within(Duration::from_secs(60), &args, &env);
        assert_eq!(result.status.code(), Some(130), "SIG{signal}: {}", String::from_utf8_lossy(&result.stderr));
        assert_eq!(snapshot(&out), before, "SIG{signal} left a temporary file or replaced covs.csv");
    }

    // Interrupted training (before its first checkpoint) removes its lock and starts again.
    let cfg = tiny_config(tmp.path(), 2);
    let run2 = tmp.path().join("run2");
    let args = ["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&run2)];
    let result =
        dice_within(Duration::from_secs(120), &args, &[("DICE_CRASH_AT", "batch#2"), ("DICE_CRASH_SIGNAL", "INT")]);
    assert_eq!(result.status.code(), Some(130), "{}", String::from_utf8_lossy(&result.stderr));
    assert!(!run2.join("lock").exists(), "the lock outlived the interrupted training");
    ok(&args);
}

#[test]
fn training_into_a_folder_of_the_users_is_refused_before_anything_is_touched() {
    let tmp = tempfile::tempdir().unwrap();
    let folder = tmp.path().join("mine");
    std::fs::create_dir_all(folder.join("checkpoint-keep")).unwrap();
    std::fs::write(folder.join("checkpoint-keep/notes.txt"), "mine").unwrap();
    std::fs::write(folder.join(".draft.tmp-1"), "mine").unwrap();
    std::fs::write(folder.join("metrics.csv"), "my,own,metrics\n").unwrap();
    let before = snapshot(&folder);
    let cfg = tiny_config(tmp.path(), 1);
    let data = fixtures().join("light-test");
    let err = fails(&["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&folder)]);
    assert!(err.contains(s(&folder)) && err.contains("not a dice run"), "{err}");
    assert_eq!(snapshot(&folder), before);
    // An empty folder is fine.
    let empty = tmp.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    ok(&["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&empty)]);
}

#[test]
fn inputs_that_are_not_regular_files_are_refused_without_hanging() {
    let tmp = tempfile::tempdir().unwrap();
    let run = trained_run(tmp.path());
    // A data set whose labels.csv is a FIFO (no writer: opening it would wait forever).
    let data = tmp.path().join("data");
    std::fs::create_dir(&data).unwrap();
    mkfifo(&data.join("labels.csv"));
    let limit = Duration::from_secs(30);
    for args in [vec!["eval", "--model", s(&run), "--data", s(&data)], vec!["predict", "--model", s(&run), s(&data)]] {
        let out = dice_within(limit, &args, &[]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains("labels.csv") && err.contains("not a regular file"), "{err}");
    }
    // A config that is a FIFO.
    let cfg = tmp.path().join("config.json");
    mkfifo(&cfg);
    let out = dice_within(
        limit,
        &["train", "--config", s(&cfg), "--data", s(&fixtures().join("light-test")), "--out", s(&tmp.path().join("r"))],
        &[],
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a regular file"));
    // A folder with links to its parent and to itself is listed once, each image once.
    let frames = tmp.path().join("frames");
    std::fs::create_dir_all(frames.join("sub")).unwrap();
    image::GrayImage::new(16, 12).save(frames.join("a.png")).unwrap();
    image::GrayImage::new(16, 12).save(frames.join("sub/b.png")).unwrap();
    std::os::unix::fs::symlink(&frames, frames.join("sub/up")).unwrap();
    std::os::unix::fs::symlink(frames.join("sub"), frames.join("sub/again")).unwrap();
    std::os::unix::fs::symlink(frames.join("a.png"), frames.join("c.png")).unwrap();
    let out = dice_within(limit, &["predict", "--model", s(&run), s(&frames)], &[]);
    let csv = String::from_utf8_lossy(&out.stdout);
    let names: Vec<&str> = csv.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(names, ["a.png", "sub/b.png"], "{csv}");
    // --threads is bounded.
    let err = fails_usage(&["predict", "--threads", "100000", "--model", s(&run), s(&frames)]);
    assert!(err.contains("--threads") && err.contains("1024"), "{err}");
}

#[test]
fn a_reader_that_goes_away_ends_the_output_quietly() {
    let tmp = tempfile::tempdir().unwrap();
    let run = trained_run(tmp.path());
    let script = format!(
        "set -o pipefail; \"$0\" predict --model '{}' '{}' 2>'{}' | head -1 > /dev/null",
        s(&run),
        s(&fixtures().join("light-test")),
        s(&tmp.path().join("stderr"))
    );
    // Where the write fails (a row, or the flush at the end) depends on when head exits: try it often.
    for _ in 0..20 {
        let status =
            std::process::Command::new("bash").arg("-c").arg(&script).arg(env!("CARGO_BIN_EXE_dice")).status().unwrap();
        let stderr = std::fs::read_to_string(tmp.path().join("stderr")).unwrap();
        assert!(status.success() && stderr.is_empty(), "{status:?}: {stderr}");
    }
}

#[test]
fn every_command_that_prints_survives_a_closed_or_full_stdout() {
    let tmp = tempfile::tempdir().unwrap();
    let run = trained_run(tmp.path());
    let (light, tum) = (fixtures().join("light-test"), fixtures().join("tum-fr1-xyz-37"));
    let sim = tmp.path().join("sim");
    let runs = |name: &str| s(&tmp.path().join(name)).to_string();
    let cfg = tiny_config(tmp.path(), 1);
    // What each command prints is its result (eval, trajectory) or a report beside files it
    // keeps (train, simulate, plot-training): with stdout closed at once (`| head -c0`) none
    // panics and each keeps its files; with stdout a full disk, the first two fail by name.
    let commands: Vec<(Vec<String>, Option<String>)> = vec![
        (vec!["eval".into(), "--model".into(), s(&run).into(), "--data".into(), s(&light).into()], None),
        (
            vec!["eval".into(), "--model".into(), s(&run).into(), "--data".into(), s(&light).into(), "--json".into()],
            None,
        ),
        (vec!["trajectory".into(), "--model".into(), runs("tum-run"), "--data".into(), s(&tum).into()], None),
        (
            vec![
                "train".into(),
                "--config".into(),
                s(&cfg).into(),
                "--data".into(),
                s(&light).into(),
                "--out".into(),
                runs("closed"),
            ],
            Some(runs("closed/model.bpk")),
        ),
        (
            vec!["simulate".into(), "light".into(), "--n".into(), "20".into(), "--out".into(), s(&sim).into()],
            Some(s(&sim.join("labels.csv")).into()),
        ),
        (vec!["plot-training".into(), s(&run).into()], Some(s(&run.join("training.png")).into())),
    ];
    ok(&["train", "--config", s(&cfg), "--data", s(&tum), "--out", &runs("tum-run")]);
    for (args, kept) in &commands {
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_dice"))
            .args(args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take()); // the reader goes away before the first line
        let out = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success() && !stderr.contains("panicked"), "{args:?}: {:?} {stderr}", out.status);
        if let Some(file) = kept {
            assert!(Path::new(file).is_file(), "{args:?}: {file} was not kept");
        }
    }
    // Nor on a full stderr: the training goes on to its weights.
    let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
    let (args, kept) = &commands[3];
    std::fs::remove_dir_all(tmp.path().join("closed")).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dice")).args(args).stderr(full).output().unwrap();
    assert!(out.status.success(), "{args:?} with a full stderr: {:?}", out.status);
    assert!(Path::new(kept.as_ref().unwrap()).is_file());
    for args in &commands[..3] {
        let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_dice")).args(&args.0).stdout(full).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{:?}: {stderr}", args.0);
        assert!(stderr.contains("writing to stdout: No space left on device"), "{:?}: {stderr}", args.0);
    }
}

#[test]
fn outputs_stay_out_of_the_users_folders_and_of_what_is_read() {
    use std::os::unix::fs::PermissionsExt;
    let tmp = tempfile::tempdir().unwrap();
    let run = trained_run(tmp.path());
    let light = fixtures().join("light-test");
    // A copy of the TUM slice, a run trained on it, and a folder of the user's.
    let seq = tmp.path().join("seq");
    copy_fixture("tum-fr1-xyz-37", &seq);
    let tum_run = tmp.path().join("tum-run");
    ok(&["train", "--config", s(&tiny_config(tmp.path(), 1)), "--data", s(&seq), "--out", s(&tum_run)]);
    let users = tmp.path().join("users");
    std::fs::create_dir(&users).unwrap();
    std::fs::write(users.join("notes.txt"), "mine").unwrap();
    let (seq_before, users_before) = (snapshot(&seq), snapshot(&users));
    let trajectory =
        |flag: &str, dir: &Path| dice(&["trajectory", "--model", s(&tum_run), "--data", s(&seq), flag, s(dir)]);
    for flag in ["--out", "--g2o"] {
        let err = String::from_utf8_lossy(&trajectory(flag, &seq).stderr).into_owned();
        assert!(err.contains("lies inside") && err.contains("which the command reads"), "{flag}: {err}");
        let err = String::from_utf8_lossy(&trajectory(flag, &users).stderr).into_owned();
        assert!(err.contains("holds files dice did not write"), "{flag}: {err}");
    }
    let err = String::from_utf8_lossy(&trajectory("--plot", &seq.join("groundtruth.txt")).stderr).into_owned();
    assert!(err.contains("which the command reads") && err.contains("dice does not write into its inputs"), "{err}");
    // A new folder is taken, and taken again by the next run (it holds dice's marker).
    let poses = tmp.path().join("poses");
    for _ in 0..2 {
        assert!(trajectory("--out", &poses).status.success());
    }
    assert!(poses.join("groundtruth.txt").is_file() && poses.join(".dice-output").is_file());
    // A simulation goes into a new or empty folder only.
    let err = fails(&["simulate", "light", "--n", "20", "--out", s(&users)]);
    assert!(err.contains("is not empty"), "{err}");
    // eval's figures, labels, predict and export keep off what they read.
    let err = fails(&["eval", "--model", s(&run), "--data", s(&light), "--plots", s(&users)]);
    assert!(err.contains("holds files dice did not write"), "{err}");
    let err = fails(&["labels", "--data", s(&seq), "-o", s(&seq.join("groundtruth.txt"))]);
    assert!(err.contains("which the command reads"), "{err}");
    let copy = tmp.path().join("light");
    copy_fixture("light-test", &copy);
    let err = fails(&["predict", "--model", s(&run), s(&copy), "-o", s(&copy.join("labels.csv"))]);
    assert!(err.contains("which the command reads"), "{err}");
    let err = fails(&["export", "--model", s(&run), "--onnx", s(&run.join("model.onnx"))]);
    assert!(err.contains("lies inside the run"), "{err}");
    assert!(!run.join("model.onnx").exists());
    let before = snapshot(&run);
    let err = fails(&["predict", "--model", s(&run), s(&light), "-o", s(&run.join("model.json"))]);
    assert!(err.contains("inside") && err.contains("which the command reads"), "{err}");
    assert_eq!(snapshot(&run), before);
    // A folder that does not exist yet and `..` back into the sequence is still inside it.
    let back = tmp.path().join("new/../seq/poses");
    let err = String::from_utf8_lossy(&trajectory("--out", &back).stderr).into_owned();
    assert!(err.contains("lies inside"), "{err}");
    assert!(!tmp.path().join("new").exists());
    // A link in a folder dice made, to a file of the sequence, is not written through.
    std::fs::remove_file(poses.join("groundtruth.txt")).unwrap();
    std::os::unix::fs::symlink(seq.join("groundtruth.txt"), poses.join("groundtruth.txt")).unwrap();
    let err = String::from_utf8_lossy(&trajectory("--out", &poses).stderr).into_owned();
    assert!(err.contains("which the command reads") && err.contains("dice does not write into its inputs"), "{err}");
    // A figure never goes into the run, and a missing folder is found before the loop is closed.
    let err = String::from_utf8_lossy(&trajectory("--plot", &tum_run.join("closed.png")).stderr).into_owned();
    assert!(err.contains("lies inside the run"), "{err}");
    let err = String::from_utf8_lossy(&trajectory("--plot", &tmp.path().join("no/such/x.png")).stderr).into_owned();
    assert!(err.contains("does not exist"), "{err}");
    assert_eq!((snapshot(&seq), snapshot(&users)), (seq_before, users_before));
    // A replaced file keeps its permissions; a write-protected one is not replaced.
    let covs = tmp.path().join("covs.csv");
    std::fs::write(&covs, "old").unwrap();
    std::fs::set_permissions(&covs, std::fs::Permissions::from_mode(0o600)).unwrap();
    ok(&["predict", "--model", s(&run), s(&light), "-o", s(&covs)]);
    assert_eq!(std::fs::metadata(&covs).unwrap().permissions().mode() & 0o777, 0o600);
    std::fs::set_permissions(&covs, std::fs::Permissions::from_mode(0o444)).unwrap();
    let kept = std::fs::read(&covs).unwrap();
    let err = fails(&["predict", "--model", s(&run), s(&light), "-o", s(&covs)]);
    assert!(err.contains("write-protected"), "{err}");
    assert_eq!(std::fs::read(&covs).unwrap(), kept);
}

#[test]
fn dices_own_outputs_inside_an_input_are_its_to_replace_and_the_users_files_are_not() {
    let tmp = tempfile::tempdir().unwrap();
    let light = tmp.path().join("light");
    copy_fixture("light-test", &light);
    // A run is not trained inside the data it reads (its files would join the data set)...
    let inside = light.join("run");
    let err = fails(&["train", "--config", s(&tiny_config(tmp.path(), 1)), "--data", s(&light), "--out", s(&inside)]);
    assert!(err.contains("lies inside the data it trains on"), "{err}");
    assert!(!inside.exists());
    let err = fails(&[
        "train",
        "--config",
        s(&tiny_config(tmp.path(), 1)),
        "--data",
        s(&light.join("labels.csv")),
        "--out",
        s(&inside),
    ]);
    assert!(err.contains("lies inside the data it trains on"), "{err}");
    // ...and a run's figure, inside the run plot-training reads, is its own to draw again.
    let run = tmp.path().join("run");
    ok(&["train", "--config", s(&tiny_config(tmp.path(), 1)), "--data", s(&light), "--out", s(&run)]);
    for _ in 0..2 {
        ok(&["plot-training", s(&run)]);
    }
    // A new file beside the data may be made; made, it is inside what the next
    // prediction reads, and is refused before any frame is predicted.
    let covs = light.join("covs.csv");
    ok(&["predict", "--model", s(&run), s(&light), "-o", s(&covs)]);
    let before = std::fs::read(&covs).unwrap();
    let err = fails(&["predict", "--model", s(&run), s(&light), "-o", s(&covs)]);
    assert!(
        err.starts_with(&format!("dice: error: -o {}", covs.display())) && err.contains("which the command reads"),
        "{err}"
    );
    assert_eq!(std::fs::read(&covs).unwrap(), before);
}

#[test]
fn flags_that_contradict_the_run_or_its_data_are_refused_naming_both() {
    let tmp = tempfile::tempdir().unwrap();
    let run = trained_run(tmp.path());
    let (light, seq) = (fixtures().join("light-test"), fixtures().join("tum-fr1-xyz-37"));
    // The light run predicts 2×2 covariances; the TUM slice's errors are planar, p = 3.
    let err = fails(&["predict", "--model", s(&run), s(&seq)]);
    assert!(err.contains("its errors are 3-dimensional") && err.contains("predicts 2x2 covariances"), "{err}");
    // The association's tolerance does nothing to a labelled set: no note there.
    let out = dice(&["eval", "--model", s(&run), "--data", s(&light), "--max-time-difference", "0.05"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && !err.contains("--max-time-difference"), "{err}");
    let err = fails(&["predict", "--model", s(&run), s(&light.join("frames")), "--frames", "0..1"]);
    assert!(err.contains("--frames selects samples of a data set"), "{err}");
    let err = fails(&["predict", "--model", s(&run), s(&light), s(&light)]);
    assert!(err.contains("would be predicted twice"), "{err}");
    // A sequence's frames without a sample are counted, with why (the slice: 37 frames).
    let tum_run = tmp.path().join("tum-run");
    ok(&["train", "--config", s(&tiny_config(tmp.path(), 1)), "--data", s(&seq), "--out", s(&tum_run)]);
    let out = dice(&["predict", "--model", s(&tum_run), s(&seq)]);
    let (rows, err) = (String::from_utf8_lossy(&out.stdout).lines().count() - 1, String::from_utf8_lossy(&out.stderr));
    // The slice: 31 of its 37 frames have both poses within 0.02 s, so 30 motions (issue 44).
    assert_eq!(rows, 30);
    let want = "30 samples of its 37 frames (6 have no ground-truth and estimated pose within the time tolerance; \
                the first associated one starts the first motion)";
    assert!(err.contains(want), "{err}");
    let out = dice(&["eval", "--model", s(&tum_run), "--data", s(&seq), "--max-time-difference", "0.05"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && err.contains("--max-time-difference 0.05 overrides the run's 0.02"), "{err}");
    let before = snapshot(&run);
    for flag in [&["--frames", "0..5"][..], &["--camera-mount", "down"], &["--full-motion"]] {
        let mut args = vec!["train", "--resume", s(&run), "--epochs", "3"];
        args.extend_from_slice(flag);
        let err = fails(&args);
        assert!(err.contains("--resume continues a run as it was configured"), "{flag:?}: {err}");
    }
    assert_eq!(snapshot(&run), before);
}

/// Runs dice expecting a usage error (status 2); returns stderr.
fn fails_usage(args: &[&str]) -> String {
    let out = dice(args);
    assert_eq!(out.status.code(), Some(2), "{args:?}");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn values_out_of_range_are_refused_before_anything_is_made_or_changed() {
    let tmp = tempfile::tempdir().unwrap();
    let data = fixtures().join("light-test");
    for (name, fields, want) in [
        ("zero-epochs", r#""epochs": 0"#, "epochs must be at least 1"),
        ("beta1", r#""optimizer": {"kind": "adam", "learning_rate": 0.001, "beta1": 1.0}"#, "optimizer.beta1"),
        ("epsilon", r#""optimizer": {"kind": "adam", "learning_rate": 0.001, "epsilon": 0}"#, "optimizer.epsilon"),
        ("momentum", r#""optimizer": {"kind": "sgd", "learning_rate": 0.001, "momentum": -0.5}"#, "optimizer.momentum"),
        ("decay", r#""optimizer": {"kind": "sgd", "learning_rate": 0.001, "weight_decay": -1}"#, "weight_decay"),
        ("huge", r#""network": {"conv_channels": [100000, 100000]}"#, "weights"),
    ] {
        // tiny_config_with puts the fields first; serde keeps the last of a repeated key, so
        // the tiny config's own optimizer or network would win: write these configs whole.
        let cfg = tmp.path().join(format!("{name}.json"));
        std::fs::write(&cfg, format!("{{{fields}}}")).unwrap();
        let out = tmp.path().join(name);
        let err = fails(&["train", "--config", s(&cfg), "--data", s(&data), "--out", s(&out)]);
        assert!(err.contains(want), "{name}: {err}");
        assert!(!out.exists(), "{name}: a run directory was made");
    }
    // A training set too small for the guard is refused before training, not after a model is written.
    let small = tmp.path().join("small");
    assert!(std::process::Command::new("cp").arg("-r").arg(&data).arg(&small).status().unwrap().success());
    let labels = std::fs::read_to_string(small.join("labels.csv")).unwrap();
    std::fs::write(small.join("labels.csv"), labels.lines().take(5).collect::<Vec<_>>().join("\n") + "\n").unwrap();
    let out = tmp.path().join("small-run");
    let err = fails(&["train", "--config", s(&tiny_config(tmp.path(), 1)), "--data", s(&small), "--out", s(&out)]);
    assert!(err.contains("too few samples for the familiarity guard"), "{err}");
    assert!(!out.exists(), "a run directory was made");
    // A non-finite flag is refused by name.
    let out = tmp.path().join("sim");
    let err = fails_usage(&["simulate", "vo", "--out", s(&out), "--lens-distortion", "NaN"]);
    assert!(err.contains("--lens-distortion") && err.contains("finite"), "{err}");
    assert!(!out.exists());
    // On resume the overrides are checked as on a first train, and a refused resume changes nothing.
    let run = trained_run(tmp.path());
    let before = snapshot(&run);
    for lr in ["NaN", "inf", "-1", "0"] {
        let flag = format!("--learning-rate={lr}");
        let args = ["train", "--resume", s(&run), "--epochs", "3", &flag];
        let err = if lr.parse::<f64>().unwrap().is_finite() { fails(&args) } else { fails_usage(&args) };
        assert!(err.contains("learning_rate must be positive") || err.contains("finite"), "{lr}: {err}");
        assert_eq!(snapshot(&run), before, "--learning-rate {lr}: the run changed");
    }
    // A config.json edited by hand, or data changed, since the run began: refused, nothing changed.
    let config = std::fs::read_to_string(run.join("config.json")).unwrap();
    std::fs::write(run.join("config.json"), config.replace("\"batch_size\": 64", "\"batch_size\": 65")).unwrap();
    let edited = snapshot(&run);
    let err = fails(&["train", "--resume", s(&run), "--epochs", "2"]);
    assert!(err.contains("config.json") && err.contains("edited since the run began"), "{err}");
    assert_eq!(snapshot(&run), edited);
    std::fs::write(run.join("config.json"), &config).unwrap();
    ok(&["train", "--resume", s(&run), "--epochs", "2"]);
    let copy = tmp.path().join("data-copy");
    assert!(std::process::Command::new("cp").arg("-r").arg(&data).arg(&copy).status().unwrap().success());
    let cfg = tiny_config(tmp.path(), 1);
    let run2 = tmp.path().join("run-copy");
    ok(&["train", "--config", s(&cfg), "--data", s(&copy), "--out", s(&run2)]);
    let labels = std::fs::read_to_string(copy.join("labels.csv")).unwrap();
    // One row changed (its position x, from 4.26 to 4.27).
    std::fs::write(copy.join("labels.csv"), labels.replacen(",4.26,", ",4.27,", 1)).unwrap();
    assert_ne!(std::fs::read_to_string(copy.join("labels.csv")).unwrap(), labels);
    let err = fails(&["train", "--resume", s(&run2), "--epochs", "2"]);
    assert!(err.contains("labels.csv") && err.contains("changed since the run began"), "{err}");
}

#[test]
fn resume_refuses_changed_ground_truth_or_frames_and_survives_a_kill_while_recording_its_config() {
    let tmp = tempfile::tempdir().unwrap();
    let copy = |from: &Path, name: &str| {
        let to = tmp.path().join(name);
        assert!(std::process::Command::new("cp").arg("-r").arg(from).arg(&to).status().unwrap().success());
        to
    };
    // A TUM sequence's labels come from groundtruth.txt and the estimate, not only rgb.txt:
    // the second half of the true path moved by 1 mm is a change of the labels (of one step).
    let seq = copy(&fixtures().join("tum-fr1-xyz-37"), "seq");
    let run = tmp.path().join("tum-run");
    ok(&["train", "--config", s(&tiny_config(tmp.path(), 1)), "--data", s(&seq), "--out", s(&run)]);
    let truth = std::fs::read_to_string(seq.join("groundtruth.txt")).unwrap();
    let lines: Vec<&str> = truth.lines().collect();
    let moved = lines.iter().enumerate().map(|(i, l)| {
        if i < lines.len() / 2 || l.starts_with('#') {
            return l.to_string();
        }
        let mut fields: Vec<String> = l.split(' ').map(String::from).collect();
        fields[1] = format!("{}", fields[1].parse::<f64>().unwrap() + 0.001);
        fields.join(" ")
    });
    std::fs::write(seq.join("groundtruth.txt"), moved.collect::<Vec<_>>().join("\n") + "\n").unwrap();
    let before = snapshot(&run);
    let err = fails(&["train", "--resume", s(&run), "--epochs", "2"]);
    // The message blames the sequence's labels, not its frame list alone (rgb.txt is unchanged).
    assert!(
        err.contains("the labels of this sequence")
            && err.contains("ground truth")
            && err.contains("changed since the run began"),
        "{err}"
    );
    assert_eq!(snapshot(&run), before, "a refused resume changes nothing");
    std::fs::write(seq.join("groundtruth.txt"), &truth).unwrap();
    ok(&["train", "--resume", s(&run), "--epochs", "2"]);

    // A frame whose pixels changed (same name, same labels) is a change of the data too.
    let data = copy(&fixtures().join("light-test"), "light");
    let run = tmp.path().join("light-run");
    ok(&["train", "--config", s(&tiny_config(tmp.path(), 1)), "--data", s(&data), "--out", s(&run)]);
    let frame = data.join("frames/000003.png");
    let mut image = image::open(&frame).unwrap().to_luma8();
    image.pixels_mut().for_each(|p| p.0[0] = 255 - p.0[0]);
    image.save(&frame).unwrap();
    let before = snapshot(&run);
    let err = fails(&["train", "--resume", s(&run), "--epochs", "2"]);
    assert!(err.contains("frames it names") && err.contains("changed since the run began"), "{err}");
    assert_eq!(snapshot(&run), before);
    std::fs::copy(fixtures().join("light-test/frames/000003.png"), &frame).unwrap();

    // Killed after a resume's new config.json is in place but before the manifest records it:
    // the next resume and every reader accept it (it was pending in the manifest).
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dice"))
        .args(["train", "--resume", s(&run), "--epochs", "2"])
        .env("DICE_CRASH_AT", "written:config.json")
        .output()
        .unwrap();
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(out.status.signal(), Some(9), "not killed: {}", String::from_utf8_lossy(&out.stderr));
    let config = std::fs::read_to_string(run.join("config.json")).unwrap();
    assert!(config.contains("\"epochs\": 2"), "{config}");
    ok(&["predict", "--model", s(&run), s(&data)]);
    ok(&["train", "--resume", s(&run), "--epochs", "3"]);
    assert_eq!(metrics_rows(&run), 3, "three epochs in metrics.csv");
}

fn metrics_rows(run: &Path) -> usize {
    std::fs::read_to_string(run.join("metrics.csv")).unwrap().lines().count() - 1
}
