//! `dice export --onnx`: a trained run's graph, run by an independent ONNX runtime
//! (tract) on the frames `dice predict` reads, gives `dice predict`'s covariances
//! (the bound mixture's, `export --method dice+cramer-rao`, is checked in pipeline.rs, on a
//! simulated odometry that has bounds).

mod common;
use common::*;

use tract_onnx::prelude::*;

#[test]
fn an_exported_run_predicts_what_dice_predict_writes() {
    let tmp = tempfile::tempdir().unwrap();
    let run = trained_run(tmp.path());
    let onnx = tmp.path().join("model.onnx");
    ok(&["export", "--model", s(&run), "--onnx", s(&onnx)]);

    let data = fixtures().join("light-test");
    let csv = ok(&["predict", "--model", s(&run), s(&data)]);
    let mut rows = csv.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    assert_eq!(&header[..4], ["frame", "cov_0_0", "cov_0_1", "cov_1_1"], "{header:?}");
    let rows: Vec<(String, [f64; 3])> = rows
        .map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            (f[0].to_string(), [1, 2, 3].map(|k| f[k].parse().unwrap()))
        })
        .collect();

    let (n, h, w) = (rows.len(), 48, 64);
    let mut images = Vec::with_capacity(n * h * w);
    for (frame, _) in &rows {
        images.extend(dice_data::frames::load_frame(&data.join(frame), h, w).unwrap());
    }
    let runnable = tract_onnx::onnx().model_for_path(&onnx).unwrap().into_optimized().unwrap().into_runnable().unwrap();
    let out = runnable.run(tvec!(Tensor::from_shape(&[n, 1, h, w], &images).unwrap().into_tvalue())).unwrap();
    let out = out[0].to_plain_array_view::<f32>().unwrap();
    assert_eq!(out.shape(), &[n, 2, 2]);
    for (i, (frame, [c00, c01, c11])) in rows.iter().enumerate() {
        let scale = [c00.sqrt(), c11.sqrt()];
        for (a, b, want) in [(0, 0, c00), (0, 1, c01), (1, 0, c01), (1, 1, c11)] {
            let gap = (out[[i, a, b]] as f64 - want).abs() / (scale[a] * scale[b]);
            assert!(gap < 1e-5, "{frame} R[{a},{b}]: ONNX {} against {want}", out[[i, a, b]]);
        }
    }

    // The bound mixture needs the factor that a run trained without bounds does not have.
    let mixture = tmp.path().join("mixture.onnx");
    let err = fails(&["export", "--model", s(&run), "--onnx", s(&mixture), "--method", "dice+cramer-rao"]);
    assert!(err.contains("no cramer-rao.json"), "{err}");
    assert!(!mixture.exists());

    // A corrupt run is refused as every command refuses it, and the file is not replaced.
    let before = std::fs::read(&onnx).unwrap();
    std::fs::write(run.join("model.json"), "{").unwrap();
    let err = fails(&["export", "--model", s(&run), "--onnx", s(&onnx)]);
    assert!(err.contains("model.json"), "{err}");
    assert_eq!(std::fs::read(&onnx).unwrap(), before);
}
