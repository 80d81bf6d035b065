//! The Burn LDL loss (Eq. 13), β-NLL and the Student-t loss against dense computations
//! with an explicit determinant and inverse, their gradients against finite differences, and the
//! network's covariances positive definite for extreme inputs.

use burn::tensor::{Device, Tensor, TensorData};
use dice_core::covariance::{alpha_to_cov, n_params};
use dice_model::{CeilingMap, DiceNet, ModelMeta, NetworkConfig, TrainedModel};
use nalgebra::{DMatrix, DVector};

/// ½(ln det R + eᵀ R⁻¹ e) with R built densely and inverted.
fn dense_half_nll(alpha: &[f64], e: &[f64]) -> f64 {
    let p = e.len();
    let r = alpha_to_cov(alpha, p);
    let ev = DVector::from_row_slice(e);
    let inv = r.clone().try_inverse().expect("invertible");
    0.5 * (r.determinant().ln() + (ev.transpose() * inv * &ev)[(0, 0)])
}

fn pseudo_random(n: usize, seed: u64, spread: f64) -> Vec<f64> {
    let mut s = seed.wrapping_add(0x9E3779B97F4A7C15);
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * spread
        })
        .collect()
}

fn to_tensor(v: &[f64], rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    let f: Vec<f32> = v.iter().map(|&x| x as f32).collect();
    Tensor::from_data(TensorData::new(f, [rows, cols]), device)
}

#[test]
fn ldl_nll_matches_dense_formula_for_p_1_to_6() {
    let device = Device::flex();
    for p in 1..=6 {
        let q = n_params(p);
        let batch = 7;
        let alpha = pseudo_random(batch * q, p as u64, 1.0);
        let e = pseudo_random(batch * p, 100 + p as u64, 2.0);
        let got = dice_model::ldl::ldl_nll(to_tensor(&alpha, batch, q, &device), to_tensor(&e, batch, p, &device))
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        for b in 0..batch {
            let want = dense_half_nll(&alpha[b * q..(b + 1) * q], &e[b * p..(b + 1) * p]);
            assert!(
                (got[b] as f64 - want).abs() < 1e-3 * want.abs().max(1.0),
                "p = {p}, sample {b}: burn {} vs dense {want}",
                got[b]
            );
        }
    }
}

#[test]
fn ldl_nll_gradient_matches_finite_differences() {
    let device = Device::flex().autodiff();
    for p in 1..=6 {
        let q = n_params(p);
        let alpha = pseudo_random(q, 7 + p as u64, 0.8);
        let e = pseudo_random(p, 70 + p as u64, 1.5);
        let a = to_tensor(&alpha, 1, q, &device).require_grad();
        let loss = dice_model::ldl::ldl_nll_loss(a.clone(), to_tensor(&e, 1, p, &device));
        let grads = loss.backward();
        let g = a.grad(&grads).unwrap().into_data().try_to_vec::<f32>().unwrap();
        let h = 1e-5;
        for k in 0..q {
            let (mut up, mut down) = (alpha.clone(), alpha.clone());
            up[k] += h;
            down[k] -= h;
            let fd = (dense_half_nll(&up, &e) - dense_half_nll(&down, &e)) / (2.0 * h);
            assert!(
                (g[k] as f64 - fd).abs() < 2e-3 * fd.abs().max(1.0),
                "p = {p}, dα_{k}: autodiff {} vs finite difference {fd}",
                g[k]
            );
        }
    }
}

/// A Burn loss of α (`alpha` as the tensor `a`) against its dense counterpart: the value
/// to 1e-3 and every entry of the autodiff gradient against central finite differences.
fn assert_value_and_gradient(a: &Tensor<2>, loss: Tensor<1>, alpha: &[f64], dense: impl Fn(&[f64]) -> f64) {
    let value = loss.clone().into_scalar::<f32>() as f64;
    assert!((value - dense(alpha)).abs() < 1e-3 * dense(alpha).abs().max(1.0), "{value} vs {}", dense(alpha));
    let g = a.grad(&loss.backward()).unwrap().into_data().try_to_vec::<f32>().unwrap();
    let h = 1e-5;
    for k in 0..alpha.len() {
        let (mut up, mut down) = (alpha.to_vec(), alpha.to_vec());
        up[k] += h;
        down[k] -= h;
        let fd = (dense(&up) - dense(&down)) / (2.0 * h);
        assert!((g[k] as f64 - fd).abs() < 2e-3 * fd.abs().max(1.0), "dα_{k}: autodiff {} vs {fd}", g[k]);
    }
}

/// The normalising constant of the trivariate Student-t with ν = 5,
/// log Γ((ν+p)/2) − log Γ(ν/2) − (p/2) log(νπ), from Γ(4) = 6 and Γ(5/2) = (3/4)√π.
fn student_t_5_log_norm() -> f64 {
    let pi = std::f64::consts::PI;
    6f64.ln() - (0.75 * pi.sqrt()).ln() - 1.5 * (5.0f64 * pi).ln()
}

/// −log p(e) of the multivariate Student-t with ν = 5 degrees of freedom and covariance R
/// (scale Σ = (ν − 2)/ν · R), with Σ built densely and inverted, for p = 3.
fn dense_student_t_5_nll(alpha: &[f64], e: &[f64]) -> f64 {
    let (nu, p) = (5.0f64, 3usize);
    let sigma = alpha_to_cov(alpha, p) * ((nu - 2.0) / nu);
    let ev = DVector::from_row_slice(e);
    let m = (ev.transpose() * sigma.clone().try_inverse().expect("invertible") * &ev)[(0, 0)];
    -student_t_5_log_norm() + 0.5 * sigma.determinant().ln() + 0.5 * (nu + p as f64) * (m / nu).ln_1p()
}

#[test]
fn student_t_loss_is_the_t_density_with_covariance_r_and_tends_to_eq_13() {
    // Value: the mean over the batch of the dense −log p_t(e) less its constant in ν and p,
    // ½ log((ν−2)/ν)·p − log_norm; gradient by finite differences of that dense mean.
    let device = Device::flex().autodiff();
    let (p, batch, nu) = (3, 5, 5.0f64);
    let q = n_params(p);
    let alpha = pseudo_random(batch * q, 21, 0.9);
    let mut e = pseudo_random(batch * p, 22, 1.5);
    e[0] = 40.0; // an odometry failure, far out in the tail
    let constant = -student_t_5_log_norm() + 0.5 * p as f64 * ((nu - 2.0) / nu).ln();
    let dense = |al: &[f64]| {
        (0..batch).map(|b| dense_student_t_5_nll(&al[b * q..(b + 1) * q], &e[b * p..(b + 1) * p])).sum::<f64>()
            / batch as f64
            - constant
    };
    let a = to_tensor(&alpha, batch, q, &device).require_grad();
    let loss = dice_model::ldl::student_t_nll_loss(a.clone(), to_tensor(&e, batch, p, &device), nu);
    assert_value_and_gradient(&a, loss, &alpha, dense);
    // ν → ∞ is Eq. 13 (the Gaussian), without the outlier whose log1p is far from linear.
    let e_small = pseudo_random(batch * p, 23, 1.0);
    let (a0, e0) = (to_tensor(&alpha, batch, q, &device), to_tensor(&e_small, batch, p, &device));
    let wide = dice_model::ldl::student_t_nll_loss(a0.clone(), e0.clone(), 1e6).into_scalar::<f32>() as f64;
    let gauss = dice_model::ldl::ldl_nll_loss(a0, e0).into_scalar::<f32>() as f64;
    assert!((wide - gauss).abs() < 1e-3 * gauss.abs().max(1.0), "ν = 1e6: {wide} vs Eq. 13 {gauss}");
}

#[test]
fn beta_nll_is_the_weighted_nll_with_a_frozen_weight() {
    // Value: mean_i |R_i|^{β/p} · ½(ln|R_i| + e_iᵀR_i⁻¹e_i), |R_i| a dense determinant.
    // Gradient: the same weights held fixed, by finite differences of that dense sum.
    let device = Device::flex().autodiff();
    let (p, batch, beta) = (3, 4, 0.5);
    let q = n_params(p);
    let alpha = pseudo_random(batch * q, 11, 0.9);
    let e = pseudo_random(batch * p, 12, 1.5);
    let weight = |a: &[f64]| alpha_to_cov(a, p).determinant().powf(beta / p as f64);
    let frozen: Vec<f64> = (0..batch).map(|b| weight(&alpha[b * q..(b + 1) * q])).collect();
    let dense = |al: &[f64]| {
        (0..batch).map(|b| frozen[b] * dense_half_nll(&al[b * q..(b + 1) * q], &e[b * p..(b + 1) * p])).sum::<f64>()
            / batch as f64
    };
    let a = to_tensor(&alpha, batch, q, &device).require_grad();
    let loss = dice_model::ldl::beta_nll_loss(a.clone(), to_tensor(&e, batch, p, &device), beta);
    assert_value_and_gradient(&a, loss, &alpha, dense);
    // β = 0 is Eq. 13.
    let a0 = to_tensor(&alpha, batch, q, &device);
    let e0 = to_tensor(&e, batch, p, &device);
    let zero = dice_model::ldl::beta_nll_loss(a0.clone(), e0.clone(), 0.0).into_scalar::<f32>();
    assert_eq!(zero, dice_model::ldl::ldl_nll_loss(a0, e0).into_scalar::<f32>());
}

#[test]
fn predicted_covariances_are_positive_definite_for_extreme_inputs() {
    let device = Device::flex();
    let network = NetworkConfig {
        input_height: 12,
        input_width: 16,
        conv_channels: vec![4],
        hidden: 8,
        ..NetworkConfig::default()
    };
    let p = 3;
    let meta = ModelMeta::new(network.clone(), vec![1e-3, 1.0, 50.0]).unwrap();
    let model = TrainedModel::new(&[DiceNet::new(&network, p, &device)], meta);
    let frame = 12 * 16;
    let mut images = Vec::new();
    for level in [0.0_f32, 1.0, 10.0, -10.0] {
        images.extend(std::iter::repeat_n(level, frame));
    }
    images.extend(pseudo_random(frame, 5, 20.0).iter().map(|&v| v as f32));
    let covs = model.predict_covariances(&images, 2).unwrap();
    assert_eq!(covs.len(), 5);
    for (i, r) in covs.iter().enumerate() {
        let sym: DMatrix<f64> = (r + r.transpose()) * 0.5;
        assert!((r - &sym).abs().max() <= 1e-12 * r.abs().max(), "input {i}: not symmetric");
        assert!(r.clone().cholesky().is_some(), "input {i}: not positive definite: {r}");
        let eig = r.clone().symmetric_eigen().eigenvalues;
        assert!(eig.iter().all(|&v| v > 0.0), "input {i}: eigenvalues {eig}");
    }
}

#[test]
fn constant_output_predicts_the_given_covariance() {
    let device = Device::flex();
    let network =
        NetworkConfig { input_height: 8, input_width: 8, conv_channels: vec![], hidden: 4, ..Default::default() };
    let target = DMatrix::from_row_slice(2, 2, &[2.0, 0.6, 0.6, 0.5]);
    let alpha = dice_core::covariance::cov_to_alpha(&target).unwrap();
    let alpha32: Vec<f32> = alpha.iter().map(|&v| v as f32).collect();
    let net = DiceNet::new(&network, 2, &device).with_constant_output(&alpha32);
    let meta = ModelMeta::new(network, vec![1.0, 1.0]).unwrap();
    let model = TrainedModel::new(&[net], meta);
    let images: Vec<f32> = pseudo_random(3 * 64, 9, 1.0).iter().map(|&v| v as f32).collect();
    for r in model.predict_covariances(&images, 8).unwrap() {
        assert!((&r - &target).abs().max() < 1e-5, "{r}");
    }
}

#[test]
fn log_variance_limits_bound_the_prediction() {
    let device = Device::flex();
    let network = NetworkConfig {
        input_height: 8,
        input_width: 8,
        conv_channels: vec![],
        hidden: 8,
        log_variance_range: Some([-1.0, 0.5]),
        ..Default::default()
    };
    let scale = vec![0.1, 3.0];
    let meta = ModelMeta::new(network.clone(), scale.clone()).unwrap();
    let model = TrainedModel::new(&[DiceNet::new(&network, 2, &device)], meta);
    let images: Vec<f32> = pseudo_random(4 * 64, 3, 1e4).iter().map(|&v| v as f32).collect();
    for a in model.predict_alpha(&images, 4).unwrap() {
        // In data units d_k is shifted by 2 ln s_k (R = S R_s S).
        for k in 0..2 {
            let d = a[1 + k] - 2.0 * scale[k].ln();
            assert!((-1.0 - 1e-6..=0.5 + 1e-6).contains(&d), "d_{k} = {d}");
        }
    }
}

#[test]
fn the_variance_ceiling_brings_the_ensembles_covariance_down_by_d_r_d() {
    let device = Device::flex();
    let network =
        NetworkConfig { input_height: 8, input_width: 8, conv_channels: vec![2], hidden: 6, ..Default::default() };
    let nets = [DiceNet::new(&network, 3, &device), DiceNet::new(&network, 3, &device)];
    let meta = ModelMeta::new(network.clone(), vec![0.5, 2.0, 1e-3]).unwrap();
    let images: Vec<f32> = pseudo_random(6 * 64, 5, 1.0).iter().map(|&v| v as f32).collect();
    let free = TrainedModel::new(&nets, meta.clone()).predict_covariances(&images, 4).unwrap();
    // A ceiling at the median of each variance: about half the frames capped in each.
    let ceiling: Vec<f64> = (0..3)
        .map(|k| {
            let mut v: Vec<f64> = free.iter().map(|r| r[(k, k)]).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        })
        .collect();
    // D_kk = min(1, √(c_k / R_kk)) for the clip, min(1, (c_k / R_kk)^¼) for the sqrt map,
    // whose R'_kk = √(c_k R_kk) above the ceiling.
    for (map, root) in [(CeilingMap::Clip, 2.0), (CeilingMap::Sqrt, 4.0)] {
        let capped_meta =
            ModelMeta { variance_ceiling: Some(ceiling.clone()), variance_ceiling_map: map, ..meta.clone() };
        let capped = TrainedModel::new(&nets, capped_meta).predict_covariances(&images, 4).unwrap();
        let mut any = false;
        for (r, got) in free.iter().zip(&capped) {
            let d =
                DMatrix::from_diagonal(&DVector::from_fn(3, |k, _| (ceiling[k] / r[(k, k)]).powf(1.0 / root).min(1.0)));
            let want = &d * r * &d;
            assert!((got - &want).abs().max() <= 1e-9 * want.abs().max(), "{map:?}: {got} vs {want}");
            any |= (0..3).any(|k| r[(k, k)] > ceiling[k]);
        }
        assert!(any, "no frame over the ceiling");
    }
}

#[test]
fn an_ensemble_predicts_its_members_mean_covariance() {
    let device = Device::flex();
    let network =
        NetworkConfig { input_height: 8, input_width: 8, conv_channels: vec![2], hidden: 6, ..Default::default() };
    let scale = vec![0.5, 2.0, 1e-3];
    let (one, two) = (DiceNet::new(&network, 3, &device), DiceNet::new(&network, 3, &device));
    let meta = ModelMeta::new(network.clone(), scale).unwrap();
    let single = |net: DiceNet| TrainedModel::new(&[net], meta.clone());
    let images: Vec<f32> = pseudo_random(5 * 64, 4, 1.0).iter().map(|&v| v as f32).collect();
    let (a, b) = (
        single(one.clone()).predict_covariances(&images, 2).unwrap(),
        single(two.clone()).predict_covariances(&images, 2).unwrap(),
    );
    // Identical members: exactly the one member.
    let twins = TrainedModel::new(&[one.clone(), one.clone()], meta.clone());
    for (r, want) in twins.predict_covariances(&images, 3).unwrap().iter().zip(&a) {
        assert!((r - want).abs().max() <= 1e-12 * want.abs().max(), "{r} vs {want}");
    }
    // Two different members: the mean of their covariances, wider than the narrower.
    let pair = TrainedModel::new(&[one, two], meta);
    for ((r, ra), rb) in pair.predict_covariances(&images, 5).unwrap().iter().zip(&a).zip(&b) {
        let mean = (ra + rb) * 0.5;
        assert!((r - &mean).abs().max() <= 1e-10 * mean.abs().max(), "{r} vs {mean}");
        assert!(r.determinant() >= ra.determinant().min(rb.determinant()));
    }
}

#[test]
fn the_sequence_loss_is_the_conditional_density_and_a_zero_carry_over_is_eq_13() {
    // ½(log|Q| + wᵀQ⁻¹w) with w = e − A e_prev, A from dice-core's map of B, Q = R(α),
    // dense; and with B = 0 the loss on e itself, bit for bit.
    let device = Device::flex();
    for p in [1, 3, 6] {
        let (q, batch) = (n_params(p), 5);
        let alpha = pseudo_random(batch * q, 7 + p as u64, 1.0);
        let b = pseudo_random(batch * p * p, 17 + p as u64, 3.0);
        let e = pseudo_random(batch * p, 27 + p as u64, 2.0);
        let mut e_prev = pseudo_random(batch * p, 37 + p as u64, 2.0);
        e_prev[..p].iter_mut().for_each(|v| *v = 0.0); // the first starts a run
        let loss = |b: &[f64]| {
            let w = dice_model::ldl::innovation(
                to_tensor(b, batch, p * p, &device),
                to_tensor(&e, batch, p, &device),
                to_tensor(&e_prev, batch, p, &device),
            );
            dice_model::ldl::ldl_nll(to_tensor(&alpha, batch, q, &device), w).into_data().try_to_vec::<f32>().unwrap()
        };
        let got = loss(&b);
        for s in 0..batch {
            let a = dice_core::carry_over::carry_over_matrix(&b[s * p * p..(s + 1) * p * p], p);
            let w = DVector::from_row_slice(&e[s * p..(s + 1) * p])
                - a * DVector::from_row_slice(&e_prev[s * p..(s + 1) * p]);
            let want = dense_half_nll(&alpha[s * q..(s + 1) * q], w.as_slice());
            assert!(
                (got[s] as f64 - want).abs() < 1e-3 * want.abs().max(1.0),
                "p = {p}, sample {s}: {} vs {want}",
                got[s]
            );
        }
        let plain = dice_model::ldl::ldl_nll(to_tensor(&alpha, batch, q, &device), to_tensor(&e, batch, p, &device))
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert_eq!(loss(&vec![0.0; batch * p * p]), plain);
    }
}
