//! The library's entry points: a run trained by `dice_train::train` predicts the
//! same covariance for a frame given as a file, as a decoded image, as a grey
//! buffer of another size, and through the data-set path that `dice predict`
//! streams; the guard only ever widens; a corrupt run is refused.

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use dice_data::dataset::{image_folder, read_dataset};
use dice_data::tum::ReadOptions;
use dice_train::{Job, Predictor, Progress, TrainConfig, TrainOutcome};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn trained_run(dir: &Path) -> PathBuf {
    trained_run_of(dir, 1)
}

/// A run of configs/light.json trained two epochs on the light fixture, its network reading `frames` frames.
fn trained_run_of(dir: &Path, frames: usize) -> PathBuf {
    let mut config = TrainConfig::load(&root().join("configs/light.json")).unwrap();
    config.epochs = 2;
    config.network.input_frames = frames;
    let data = read_dataset(&root().join("data-fixtures/light-train"), &ReadOptions::default()).unwrap();
    let run = dir.join("run");
    let mut epochs = 0;
    let job = Job { config: &config, data: &data, read: &ReadOptions::default(), out: &run };
    let outcome = dice_train::train(job, &Device::flex(), &mut |p| {
        if let Progress::Fit(dice_train::Event::EpochEnd(_)) = p {
            epochs += 1;
        }
    })
    .unwrap();
    assert_eq!(epochs, 2, "the observer sees every epoch");
    assert!(
        matches!(outcome, TrainOutcome::Trained { ref members, .. } if members.len() == 1 && members[0].epochs == 2)
    );
    run
}

#[test]
fn a_frame_gets_one_covariance_whatever_form_it_comes_in() {
    let tmp = tempfile::tempdir().unwrap();
    let run = trained_run(tmp.path());
    let predictor = Predictor::open(&run, &Device::flex()).unwrap();
    assert_eq!((predictor.p(), predictor.input_shape()), (2, (48, 64)));
    // A 160×120 frame, larger than the network's 64×48 input.
    let frame = root().join("data-fixtures/tum-fr1-xyz-37/rgb/1305031102.175304.png");
    let from_file = predictor.predict_file(&frame).unwrap();
    let image = image::open(&frame).unwrap();
    assert_eq!(predictor.predict_image(&image).unwrap(), from_file);
    let grey = image.to_luma32f();
    let from_buffer = predictor.predict_grey(grey.as_raw(), 160, 120).unwrap();
    assert_eq!(from_buffer, from_file);
    // The streaming path of `dice predict` and `dice eval`.
    let folder = image_folder(&root().join("data-fixtures/tum-fr1-xyz-37/rgb")).unwrap();
    let mut first = None;
    predictor
        .for_each_chunk(&folder, 7, |start, _, covs| {
            if start == 0 {
                first = Some(covs.dice[0].clone());
            }
            Ok::<(), dice_train::TrainError>(())
        })
        .unwrap();
    let streamed = first.unwrap();
    let gap = (&streamed - &from_file).abs().max() / from_file.abs().max();
    assert!(gap <= 1e-5, "batches of 7 and of 1 agree to f32 precision: {gap}\n{streamed}{from_file}");
    assert!(from_file.clone().cholesky().is_some());
    // A buffer that is not width × height is an error, not a panic.
    assert!(predictor.predict_grey(&[0.5; 10], 4, 4).unwrap_err().to_string().contains("10 values for 4x4"));

    // With the guard, R is never narrower: (1 − w) R + w (R ⊔ C) ⪰ R.
    let guarded = Predictor::open(&run, &Device::flex()).unwrap().with_guard().unwrap();
    let wide = guarded.predict_file(&frame).unwrap();
    let lowest = nalgebra::SymmetricEigen::new(&wide - &from_file).eigenvalues.min();
    assert!(lowest >= -1e-12 * from_file.norm(), "{lowest}");
}

#[test]
fn a_pair_network_reads_the_previous_frame_too() {
    let tmp = tempfile::tempdir().unwrap();
    let predictor = Predictor::open(&trained_run_of(tmp.path(), 2), &Device::flex()).unwrap();
    assert_eq!(predictor.input_frames(), 2);
    let rgb = root().join("data-fixtures/tum-fr1-xyz-37/rgb");
    let folder = image_folder(&rgb).unwrap();
    let grey = |i: usize| image::open(folder.frame_path(i)).unwrap().to_luma32f().into_raw();
    // One image cannot feed it: refused with the way out, never a silent guess.
    let err = predictor.predict_file(&folder.frame_path(1)).unwrap_err().to_string();
    assert!(err.contains("pair") && err.contains("predict_grey_pair"), "{err}");
    assert!(predictor.predict_grey(&grey(1), 160, 120).is_err());
    // A folder's frame k is paired with frame k − 1 (sorted by name), as the grey pair is.
    let pair = predictor.predict_grey_pair(&grey(1), &grey(0), 160, 120).unwrap();
    let mut streamed = None;
    predictor
        .for_each_chunk(&folder, 5, |start, images, covs| {
            if start == 0 {
                assert_eq!(images.len(), covs.dice.len() * 2 * 48 * 64, "two frames a sample");
                streamed = Some(covs.dice[1].clone());
            }
            Ok::<(), dice_train::TrainError>(())
        })
        .unwrap();
    let streamed = streamed.unwrap();
    assert!((&streamed - &pair).abs().max() <= 1e-5 * pair.abs().max(), "{streamed}{pair}");
    // The order of the pair matters: the second channel is read.
    let swapped = predictor.predict_grey_pair(&grey(0), &grey(1), 160, 120).unwrap();
    assert!((&swapped - &pair).abs().max() > 1e-6 * pair.abs().max(), "{swapped}{pair}");
}

#[test]
fn a_corrupt_run_is_refused_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    let run = trained_run(tmp.path());
    let weights = run.join("model.bpk");
    let mut bytes = std::fs::read(&weights).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0xff;
    std::fs::write(&weights, bytes).unwrap();
    let err = Predictor::open(&run, &Device::flex()).err().expect("refused").to_string();
    assert!(err.contains("model.bpk") && err.contains("checksum"), "{err}");
}

#[test]
fn a_frame_gets_the_runs_method_from_its_image_bound_and_shift() {
    // The light fixture with a bound B_i (half its true covariance) and a shift δ_i (0.3 of
    // its error) per frame, trained with the headline's method.
    let tmp = tempfile::tempdir().unwrap();
    let fixture = root().join("data-fixtures/light-train");
    let data_dir = tmp.path().join("data");
    std::fs::create_dir_all(data_dir.join("frames")).unwrap();
    for entry in std::fs::read_dir(fixture.join("frames")).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, data_dir.join("frames").join(path.file_name().unwrap())).unwrap();
    }
    let labels = std::fs::read_to_string(fixture.join("labels.csv")).unwrap();
    let (mut bounds, mut shifts) = (String::from("frame,cov_0_0,cov_0_1,cov_1_1\n"), String::from("frame,d0,d1\n"));
    let mut first = None;
    for line in labels.lines().skip(1) {
        let v: Vec<&str> = line.split(',').collect();
        let x = |k: usize| v[k].parse::<f64>().unwrap();
        bounds += &format!("{},{:e},{:e},{:e}\n", v[0], 0.5 * x(3), 0.5 * x(4), 0.5 * x(5));
        shifts += &format!("{},{:e},{:e}\n", v[0], 0.3 * x(1), 0.3 * x(2));
        first.get_or_insert_with(|| {
            let b = nalgebra::DMatrix::from_row_slice(2, 2, &[0.5 * x(3), 0.5 * x(4), 0.5 * x(4), 0.5 * x(5)]);
            (v[0].to_string(), b, nalgebra::DVector::from_row_slice(&[0.3 * x(1), 0.3 * x(2)]))
        });
    }
    std::fs::write(data_dir.join("labels.csv"), labels).unwrap();
    std::fs::write(data_dir.join("cramer-rao.csv"), bounds).unwrap();
    std::fs::write(data_dir.join("robust-shift.csv"), shifts).unwrap();
    let mut config = TrainConfig::load(&root().join("configs/light.json")).unwrap();
    config.epochs = 1;
    config.method = dice_train::Combination::DiceCramerRaoShift;
    let data = read_dataset(&data_dir, &ReadOptions::default()).unwrap();
    let run = tmp.path().join("run");
    let job = Job { config: &config, data: &data, read: &ReadOptions::default(), out: &run };
    dice_train::train(job, &Device::flex(), &mut |_| {}).unwrap();

    let predictor = Predictor::open(&run, &Device::flex()).unwrap();
    assert_eq!(predictor.method(), dice_train::Combination::DiceCramerRaoShift, "the method model.json keeps");
    let (frame, b, d) = first.unwrap();
    let image = image::open(data_dir.join(&frame)).unwrap();
    let r = Predictor::open(&run, &Device::flex())
        .unwrap()
        .with_method(dice_train::Combination::Dice)
        .unwrap()
        .predict_image(&image)
        .unwrap();
    // ½(R + c·B) + δδᵀ, c read from the run's cramer-rao.json here.
    let factor: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("cramer-rao.json")).unwrap()).unwrap();
    let c = factor["scale"].as_f64().unwrap();
    let want = (&r + &b * c) * 0.5 + &d * d.transpose();
    let got = predictor.predict_frame(&[&image], Some(&b), Some(&d)).unwrap();
    assert!((&got - &want).abs().max() <= 1e-12 * want.abs().max(), "{got}{want}");
    assert!((&got - &r).abs().max() > 1e-3 * r.abs().max(), "the bound and the shift change R here");

    // Exactly what the method takes: each input missing or extra is refused by name.
    let err = predictor.predict_frame(&[&image], None, Some(&d)).unwrap_err().to_string();
    assert!(err.contains("mixes in each frame's Cramér–Rao bound"), "{err}");
    let err = predictor.predict_frame(&[&image], Some(&b), None).unwrap_err().to_string();
    assert!(err.contains("adds each frame's δδᵀ"), "{err}");
    let networks = Predictor::open(&run, &Device::flex()).unwrap().with_method(dice_train::Combination::Dice).unwrap();
    let err = networks.predict_frame(&[&image], Some(&b), None).unwrap_err().to_string();
    assert!(err.contains("the method dice takes no bound"), "{err}");
    assert_eq!(networks.predict_frame(&[&image], None, None).unwrap(), r);
    let err = predictor.predict_frame(&[&image, &image], Some(&b), Some(&d)).unwrap_err().to_string();
    assert!(err.contains("reads 1 frame(s)"), "{err}");
    // The guard goes with the networks alone.
    let err = Predictor::open(&run, &Device::flex())
        .unwrap()
        .with_guard()
        .unwrap()
        .predict_frame(&[&image], Some(&b), Some(&d))
        .unwrap_err()
        .to_string();
    assert!(err.contains("the guard widens"), "{err}");
}
