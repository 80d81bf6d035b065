//! The exported graph run by an independent ONNX runtime (tract) against dice's
//! own prediction, on 256 frames, for every architecture of
//! `NetworkConfig::conformance_cases` (the paper's network first), the reduced network
//! (no convolutions), an ensemble of pair networks, a variance ceiling, the
//! mixture with the odometry's bound, and that mixture plus the robust shift's δδᵀ.

use burn::tensor::Device;
use dice_model::{CeilingMap, Combination, DiceNet, ModelMeta, NetworkConfig, TrainedModel};
use tract_onnx::prelude::*;

const FRAMES: usize = 256;

/// Frames in [0, 1]: smooth ramps with a deterministic speckle, so the convolutions see structure.
fn frames(n: usize, c: usize, h: usize, w: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut noise = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32
    };
    let mut out = Vec::with_capacity(n * c * h * w);
    for i in 0..n {
        for _ in 0..c {
            for y in 0..h {
                for x in 0..w {
                    let ramp = ((x + 2 * y + 7 * i) % 97) as f32 / 97.0;
                    out.push(0.6 * ramp + 0.4 * noise());
                }
            }
        }
    }
    out
}

fn model(config: NetworkConfig, scale: Vec<f64>, members: usize) -> TrainedModel {
    let device = Device::flex();
    let p = scale.len();
    let nets: Vec<DiceNet> = (0..members).map(|_| DiceNet::new(&config, p, &device)).collect();
    let mut meta = ModelMeta::new(config, scale).unwrap();
    meta.ensemble = members;
    TrainedModel::new(&nets, meta)
}

/// The outputs of the ONNX graph `bytes` on `inputs`, as tract runs it.
fn run_in_tract(bytes: &[u8], inputs: TVec<TValue>) -> TVec<TValue> {
    let graph = tract_onnx::onnx().model_for_read(&mut &bytes[..]).unwrap().into_optimized().unwrap();
    graph.into_runnable().unwrap().run(inputs).unwrap()
}

/// The largest |R_onnx − R_dice|_ij / √(R_ii R_jj) over all frames (scale-free in every entry).
fn onnx_against_dice(model: &TrainedModel, seed: u64) -> f64 {
    let net = &model.meta.network;
    let (c, h, w, p) = (net.input_frames, net.input_height, net.input_width, model.meta.p);
    let images = frames(FRAMES, c, h, w, seed);
    let expected = model.predict_covariances(&images, 64).unwrap();

    let input = Tensor::from_shape(&[FRAMES, c, h, w], &images).unwrap();
    let out = run_in_tract(&dice_onnx::export_onnx(model, Default::default()).unwrap(), tvec!(input.into_tvalue()));
    let out = out[0].to_plain_array_view::<f32>().unwrap();
    assert_eq!(out.shape(), &[FRAMES, p, p]);
    let mut worst = 0.0f64;
    for (n, r) in expected.iter().enumerate() {
        for i in 0..p {
            for j in 0..p {
                let gap = (out[[n, i, j]] as f64 - r[(i, j)]).abs() / (r[(i, i)] * r[(j, j)]).sqrt();
                worst = worst.max(gap);
            }
        }
    }
    worst
}

#[test]
fn every_conformance_architecture_exports_to_the_same_covariances() {
    // The paper's network first (NetworkConfig::conformance_cases, the list every pass is tested on).
    for (i, config) in NetworkConfig::conformance_cases().into_iter().enumerate() {
        let m = model(config, vec![0.02, 0.015, 0.004], 1);
        let gap = onnx_against_dice(&m, i as u64 + 1);
        assert!(gap < 1e-5, "case {i}: relative gap {gap}");
    }
}

#[test]
fn the_reduced_network_exports_to_the_same_covariances() {
    // No convolution (Sec. IV-B), six-dimensional errors (every entry of L), limits on d.
    let config = NetworkConfig {
        conv_channels: vec![],
        hidden: 0,
        input_height: 24,
        input_width: 32,
        log_variance_range: Some([-0.05, 0.05]),
        ..Default::default()
    };
    let m = model(config, vec![0.3, 2.0, 0.01, 1.0, 5.0, 0.07], 1);
    let gap = onnx_against_dice(&m, 2);
    assert!(gap < 1e-5, "relative gap {gap}");
}

#[test]
fn an_ensemble_of_pair_networks_exports_to_its_mixture() {
    let config = NetworkConfig {
        conv_channels: vec![8, 6],
        kernel_size: 3,
        hidden: 16,
        input_height: 20,
        input_width: 28,
        input_offset: 0.5,
        input_frames: 2,
        leaky_slope: 0.1,
        ..Default::default()
    };
    let m = model(config, vec![1.5, 0.2], 3);
    let gap = onnx_against_dice(&m, 3);
    assert!(gap < 1e-5, "relative gap {gap}");
    // Each member alone differs from the mixture: the graph does average them.
    let single = m.member(1).unwrap();
    let bytes = (
        dice_onnx::export_onnx(&single, Default::default()).unwrap(),
        dice_onnx::export_onnx(&m, Default::default()).unwrap(),
    );
    assert!(bytes.0.len() * 2 < bytes.1.len());
}

#[test]
fn a_variance_ceiling_exports_to_the_capped_mixture() {
    let config =
        NetworkConfig { conv_channels: vec![4], hidden: 8, input_height: 16, input_width: 16, ..Default::default() };
    let mut m = model(config, vec![0.02, 0.015, 0.004], 2);
    let net = &m.meta.network;
    let free = m.predict_covariances(&frames(FRAMES, 1, net.input_height, net.input_width, 4), 64).unwrap();
    // Each ceiling at the median of its variance: about half the frames capped in each.
    let ceiling: Vec<f64> = (0..3)
        .map(|k| {
            let mut v: Vec<f64> = free.iter().map(|r| r[(k, k)]).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        })
        .collect();
    m.meta.variance_ceiling = Some(ceiling);
    for map in [CeilingMap::Clip, CeilingMap::Sqrt] {
        m.meta.variance_ceiling_map = map;
        let gap = onnx_against_dice(&m, 4);
        assert!(gap < 1e-5, "{map:?}: relative gap {gap}");
    }
}

#[test]
fn monte_carlo_dropout_is_refused() {
    let mut m = model(NetworkConfig { conv_channels: vec![], hidden: 4, ..Default::default() }, vec![1.0], 1);
    m.meta.mc_dropout_samples = 8;
    let err = dice_onnx::export_onnx(&m, Default::default()).unwrap_err().to_string();
    assert!(err.contains("Monte-Carlo dropout"), "{err}");
}

/// The largest gap, relative to √(want_ii want_jj), of the graph exported with the scaled
/// bound, and with the robust shift if `shift`, from ½(R + c·B) (+ δδᵀ) computed here by
/// nalgebra on 256 frames; fails unless each addition changes every frame by over 1 %.
fn mixture_against_formula(shift: bool) -> f64 {
    let config =
        NetworkConfig { conv_channels: vec![4], hidden: 8, input_height: 16, input_width: 16, ..Default::default() };
    let m = model(config, vec![0.02, 0.015, 0.004], 2);
    let (h, w, p) = (16, 16, 3);
    let images = frames(FRAMES, 1, h, w, 6);
    let free = m.predict_covariances(&images, 64).unwrap();
    // A bound per frame, B = A Aᵀ + 10⁻⁶ I with A a speckle in the size of R, and a factor c
    // that makes c·B as large as R: the mixture then differs from R in every entry. A shift
    // δ per frame, 0.5 to 1.5 times R's standard deviations.
    let speckle = frames(FRAMES, 1, p, p, 7);
    let c = 40.0;
    let bounds: Vec<nalgebra::DMatrix<f64>> = (0..FRAMES)
        .map(|n| {
            let a = nalgebra::DMatrix::from_fn(p, p, |i, j| speckle[n * p * p + i * p + j] as f64 * 0.01);
            (&a * a.transpose() + nalgebra::DMatrix::identity(p, p) * 1e-6) / c
        })
        .collect();
    let shifts: Vec<nalgebra::DVector<f64>> = (0..FRAMES)
        .map(|n| nalgebra::DVector::from_fn(p, |i, _| (speckle[n * p * p + i] as f64 + 0.5) * free[n][(i, i)].sqrt()))
        .collect();
    let image = Tensor::from_shape(&[FRAMES, 1, h, w], &images).unwrap();
    let flat: Vec<f32> =
        bounds.iter().flat_map(|b| b.transpose().iter().map(|&v| v as f32).collect::<Vec<_>>()).collect();
    let mut inputs = tvec!(image.into_tvalue(), Tensor::from_shape(&[FRAMES, p, p], &flat).unwrap().into_tvalue());
    if shift {
        let flat: Vec<f32> = shifts.iter().flat_map(|d| d.iter().map(|&v| v as f32)).collect();
        inputs.push(Tensor::from_shape(&[FRAMES, p], &flat).unwrap().into_tvalue());
    }
    let method = if shift { Combination::DiceCramerRaoShift } else { Combination::DiceCramerRao };
    let additions = dice_onnx::Additions { method, cramer_rao_factor: Some(c) };
    let out = run_in_tract(&dice_onnx::export_onnx(&m, additions).unwrap(), inputs);
    let out = out[0].to_plain_array_view::<f32>().unwrap();
    let mut worst = 0.0f64;
    for (n, (r, b)) in free.iter().zip(&bounds).enumerate() {
        let mixed = (r + b * c) * 0.5;
        assert!((&mixed - r).abs().max() > 1e-2 * r.abs().max(), "the bound changes nothing on frame {n}");
        let want = if shift { &mixed + &shifts[n] * shifts[n].transpose() } else { mixed.clone() };
        if shift {
            assert!((&want - &mixed).abs().max() > 1e-2 * mixed.abs().max(), "the shift changes nothing on frame {n}");
        }
        for i in 0..p {
            for j in 0..p {
                let gap = (out[[n, i, j]] as f64 - want[(i, j)]).abs() / (want[(i, i)] * want[(j, j)]).sqrt();
                worst = worst.max(gap);
            }
        }
    }
    worst
}

#[test]
fn the_bound_mixture_exports_to_half_the_sum_with_the_scaled_bound() {
    let worst = mixture_against_formula(false);
    assert!(worst < 1e-5, "relative gap {worst}");
}

#[test]
fn the_headline_exports_to_the_bound_mixture_plus_the_shifts_outer_product() {
    let worst = mixture_against_formula(true);
    assert!(worst < 1e-5, "relative gap {worst}");
}

#[test]
fn a_carry_over_ensemble_exports_its_mean_carry_over() {
    let config = NetworkConfig::conformance_cases().into_iter().find(|c| c.carry_over).expect("a carry-over case");
    let (c, h, w) = (config.input_frames, config.input_height, config.input_width);
    let m = model(config, vec![0.02, 0.015, 0.004], 2);
    let images = frames(FRAMES, c, h, w, 9);
    let expected = m.run(&images, 64, false).unwrap().carry_over;
    assert_eq!(expected.len(), FRAMES);
    let input = Tensor::from_shape(&[FRAMES, c, h, w], &images).unwrap();
    let out = run_in_tract(&dice_onnx::export_onnx(&m, Default::default()).unwrap(), tvec!(input.into_tvalue()));
    assert_eq!(out.len(), 2, "covariance and carry_over");
    let a = out[1].to_plain_array_view::<f32>().unwrap();
    let mut worst = 0.0f64;
    for (n, want) in expected.iter().enumerate() {
        for i in 0..3 {
            for j in 0..3 {
                worst = worst.max((a[[n, i, j]] as f64 - want[(i, j)]).abs() / want.abs().max().max(1e-6));
            }
        }
    }
    assert!(worst < 1e-5, "relative gap {worst}");
    // The members' A differ, so the mean is not one member's.
    let first = m.member(1).unwrap().run(&images, 64, false).unwrap().carry_over;
    assert!((&first[0] - &expected[0]).abs().max() > 1e-4);
}
