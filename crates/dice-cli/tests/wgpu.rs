//! Training and prediction on a GPU through wgpu give what they give on flex, the
//! CPU backend. Built with the `wgpu` feature only (scripts/test.sh builds with it);
//! where no GPU is present they run on lavapipe, Mesa's Vulkan device on the CPU,
//! which scripts/ensure-vulkan.sh installs. Without any Vulkan device they fail:
//! they never skip.
#![cfg(feature = "wgpu")]

mod common;
use common::*;

/// Relative difference |a − b| / max(|a|, |b|, floor).
fn relative(a: f64, b: f64, floor: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(floor)
}

/// (train NLL, validation NLL) per epoch of a run's metrics.csv.
fn losses(run: &std::path::Path) -> Vec<(f64, f64)> {
    std::fs::read_to_string(run.join("metrics.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<f64> = l.split(',').take(3).map(|v| v.parse().unwrap()).collect();
            (f[1], f[2])
        })
        .collect()
}

/// Every covariance entry of `dice predict`'s CSV, in order.
fn entries(csv: &str) -> Vec<f64> {
    csv.lines()
        .skip(1)
        .flat_map(|l| l.split(',').skip(1).map(|v| v.parse::<f64>().unwrap()).collect::<Vec<_>>())
        .collect()
}

/// The largest relative difference between two CSVs' entries, each against the
/// scale of its own covariance (√(R_ii R_jj) for p = 2's three entries).
fn largest_gap(a: &str, b: &str) -> f64 {
    let (a, b) = (entries(a), entries(b));
    assert_eq!(a.len(), b.len());
    a.chunks(3)
        .zip(b.chunks(3))
        .map(|(x, y)| {
            let scale = (x[0] * x[2]).sqrt();
            (0..3).map(|k| (x[k] - y[k]).abs() / scale).fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
}

/// A tiny two-epoch config without dropout, whose masks come from each backend's own generator.
fn no_dropout_config(dir: &std::path::Path) -> std::path::PathBuf {
    let path = dir.join("tiny.json");
    std::fs::write(
        &path,
        r#"{"network": {"conv_channels": [4], "hidden": 16, "dropout": 0.0, "log_variance_range": [-20.0, 20.0]},
            "optimizer": {"kind": "adam", "learning_rate": 0.003},
            "batch_size": 64, "epochs": 2, "validation_fraction": 0.2, "seed": 3}"#,
    )
    .unwrap();
    path
}

#[test]
fn training_prediction_and_eval_on_wgpu_match_flex() {
    let tmp = tempfile::tempdir().unwrap();
    let (train, test) = (fixtures().join("light-train"), fixtures().join("light-test"));
    let cfg = no_dropout_config(tmp.path());
    // One start for both: a run trained on flex, then fine-tuned for two epochs (14
    // batches) on each backend. Initial weights are drawn by each backend's own
    // generator, so the runs start from the same file instead.
    let start = tmp.path().join("start");
    ok(&["train", "--config", s(&cfg), "--data", s(&train), "--out", s(&start), "--epochs", "1"]);
    let (on_flex, on_wgpu) = (tmp.path().join("flex"), tmp.path().join("wgpu"));
    ok(&["fine-tune", "--model", s(&start), "--config", s(&cfg), "--data", s(&train), "--out", s(&on_flex)]);
    ok(&[
        "fine-tune",
        "--backend",
        "wgpu",
        "--model",
        s(&start),
        "--config",
        s(&cfg),
        "--data",
        s(&train),
        "--out",
        s(&on_wgpu),
    ]);
    // The losses of every epoch agree.
    let (lf, lw) = (losses(&on_flex), losses(&on_wgpu));
    assert_eq!(lf.len(), 2);
    for ((tf, vf), (tw, vw)) in lf.iter().zip(&lw) {
        assert!(relative(*tf, *tw, 1.0) < 1e-4 && relative(*vf, *vw, 1.0) < 1e-4, "flex {lf:?}, wgpu {lw:?}");
    }
    // The weights the gradient steps reached agree: both runs predict alike (on flex).
    let (pf, pw) =
        (ok(&["predict", "--model", s(&on_flex), s(&test)]), ok(&["predict", "--model", s(&on_wgpu), s(&test)]));
    let steps = largest_gap(&pf, &pw);
    assert!(steps < 1e-4, "after 14 steps on each backend the covariances differ by {steps}");
    // The run trained on wgpu predicts on wgpu (through Burn's forward pass) what flex
    // (through FastNet) predicts from the same weights, and the scores agree.
    let on_gpu = ok(&["predict", "--backend", "wgpu", "--model", s(&on_wgpu), s(&test)]);
    let gap = largest_gap(&pw, &on_gpu);
    eprintln!(
        "losses flex {lf:?}, wgpu {lw:?}; covariances after the steps {steps:e} apart; wgpu against flex prediction {gap:e}"
    );
    assert!(gap < 1e-5, "the same model predicts {gap} apart on flex and wgpu");
    let eval = |backend: &str| {
        let json = ok(&[
            "eval",
            "--backend",
            backend,
            "--model",
            s(&on_wgpu),
            "--data",
            s(&test),
            "--baseline",
            "constant",
            "--guard",
            "--json",
        ]);
        let report: serde_json::Value = serde_json::from_str(&json).unwrap();
        report["methods"].as_array().unwrap().clone()
    };
    let (ef, ew) = (eval("flex"), eval("wgpu"));
    // The guard's familiarity comes from the network's features, on wgpu Burn's.
    assert_eq!(
        ef.iter().map(|m| m["method"].as_str().unwrap()).collect::<Vec<_>>(),
        ["dice", "dice+guard", "constant"]
    );
    for (f, w) in ef.iter().zip(&ew) {
        assert_eq!(f["method"], w["method"]);
        for metric in ["ll", "kld", "nees", "ll_worst_decile"] {
            let (a, b) = (f[metric].as_f64().unwrap(), w[metric].as_f64().unwrap());
            assert!(relative(a, b, 1.0) < 1e-5, "{} {metric}: flex {a}, wgpu {b}", f["method"]);
        }
    }
}

#[test]
fn a_checkpoint_written_on_one_backend_resumes_on_the_other() {
    let tmp = tempfile::tempdir().unwrap();
    let train = fixtures().join("light-train");
    let cfg = no_dropout_config(tmp.path());
    // Each backend's run, interrupted after one epoch and resumed on the other, repeats
    // that backend's uninterrupted run: weights and the optimiser's moments cross over.
    for (first, then) in [("flex", "wgpu"), ("wgpu", "flex")] {
        let (whole, halves) = (tmp.path().join(format!("{first}-whole")), tmp.path().join(format!("{first}-{then}")));
        ok(&["train", "--backend", first, "--config", s(&cfg), "--data", s(&train), "--out", s(&whole)]);
        ok(&[
            "train",
            "--backend",
            first,
            "--config",
            s(&cfg),
            "--data",
            s(&train),
            "--out",
            s(&halves),
            "--epochs",
            "1",
        ]);
        ok(&["train", "--backend", then, "--resume", s(&halves), "--epochs", "2"]);
        let (a, b) = (losses(&whole), losses(&halves));
        assert_eq!((a.len(), b.len()), (2, 2));
        for ((ta, va), (tb, vb)) in a.iter().zip(&b) {
            assert!(
                relative(*ta, *tb, 1.0) < 1e-4 && relative(*va, *vb, 1.0) < 1e-4,
                "{first} {a:?}, then {then} {b:?}"
            );
        }
    }
}
