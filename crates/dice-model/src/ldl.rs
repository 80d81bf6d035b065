//! The LDL head and the Gaussian negative log-likelihood of Eq. 13 on Burn tensors.
//!
//! The network outputs α = [l, d] per sample (Eq. 10, layout as in
//! [`dice_core::covariance`]). With R = L D(exp d) Lᵀ (Eq. 11) and u = L⁻¹e by
//! forward substitution, u_k = e_k − Σ_{j<k} L_kj u_j, the per-sample loss is
//! ½(Σ_k d_k + Σ_k u_k² exp(−d_k)) = ½(log|R| + eᵀR⁻¹e) (Eq. 12–13): no matrix
//! is formed or inverted, and the loss is differentiable everywhere in α.

use burn::tensor::Tensor;

use dice_core::carry_over::SMOOTHING;
use dice_core::covariance::{lower_index, n_lower, n_params};

/// ½(log|R| + eᵀR⁻¹e) per sample, shape `[batch]`, for α `[batch, q]` and e `[batch, p]`.
pub fn ldl_nll(alpha: Tensor<2>, e: Tensor<2>) -> Tensor<1> {
    let (log_det, quad) = log_det_and_mahalanobis(alpha, e);
    (log_det + quad) * 0.5
}

/// log|R| = Σ_k d_k and eᵀR⁻¹e = Σ_k u_k² exp(−d_k) per sample, each of shape `[batch]`.
fn log_det_and_mahalanobis(alpha: Tensor<2>, e: Tensor<2>) -> (Tensor<1>, Tensor<1>) {
    let [batch, p] = e.dims();
    assert_eq!(alpha.dims()[1], n_params(p), "alpha must have p(p+1)/2 columns");
    let nl = n_lower(p);
    let d = alpha.clone().narrow(1, nl, p);
    // Forward substitution u = L⁻¹ e, one column at a time (p ≤ 6, so p² small ops).
    let mut u: Vec<Tensor<2>> = Vec::with_capacity(p);
    for k in 0..p {
        let mut v = e.clone().narrow(1, k, 1);
        for (j, uj) in u.iter().enumerate() {
            let l_kj = alpha.clone().narrow(1, lower_index(k, j), 1);
            v = v - l_kj * uj.clone();
        }
        u.push(v);
    }
    let u = Tensor::cat(u, 1);
    let quad = (u.clone() * u * d.clone().neg().exp()).sum_dim(1);
    let log_det = d.sum_dim(1);
    (log_det.reshape([batch]), quad.reshape([batch]))
}

/// The sequence model's innovation w = e − A e_prev per sample (issue 47), `[batch, p]`,
/// with A = B·tanh(m)/m, m = √(‖B‖_∞² + ε²) ([`dice_core::carry_over`]), from the
/// carry-over parameters `b` `[batch, p²]` (row-major) the network gives after α, the
/// errors `e` and each sample's previous error `e_prev` (zero where a run starts, so
/// that w = e there). Any loss below on (α, w) is then the conditional likelihood of
/// e given e_prev: log N(e − A e_prev; 0, Q) with Q = R(α); with A = 0 it is the loss
/// itself on e, Eq. 13 for the NLL.
pub fn innovation(b: Tensor<2>, e: Tensor<2>, e_prev: Tensor<2>) -> Tensor<2> {
    let [batch, p] = e.dims();
    let b: Tensor<3> = b.reshape([batch, p, p]);
    let row_sums = b.clone().abs().sum_dim(2).max_dim(1);
    let m = (row_sums.square() + SMOOTHING * SMOOTHING).sqrt();
    let a = b * (m.clone().tanh() / m);
    let carried: Tensor<3> = (a * e_prev.reshape([batch, 1, p])).sum_dim(2);
    e - carried.reshape([batch, p])
}

/// The loss of Eq. 13 as a mean over the batch (a scalar tensor of shape `[1]`).
pub fn ldl_nll_loss(alpha: Tensor<2>, e: Tensor<2>) -> Tensor<1> {
    ldl_nll(alpha, e).mean()
}

/// β-NLL (Seitzer et al., ICLR 2022) for a full covariance: the mean over the
/// batch of w_i · ½(log|R_i| + e_iᵀR_i⁻¹e_i) with w_i = |R_i|^{β/p} = exp((β/p) Σ_k d_k),
/// the weight held constant in the gradient (stop-gradient). β = 0 is Eq. 13;
/// β > 0 gives the samples with a larger predicted covariance more weight.
pub fn beta_nll_loss(alpha: Tensor<2>, e: Tensor<2>, beta: f64) -> Tensor<1> {
    let [batch, p] = e.dims();
    let d_sum = alpha.clone().narrow(1, n_lower(p), p).sum_dim(1).reshape([batch]);
    let weight = (d_sum * (beta / p as f64)).exp().detach();
    (ldl_nll(alpha, e) * weight).mean()
}

/// The negative log-likelihood of e under a multivariate Student-t with ν degrees of
/// freedom whose *covariance* is R (its scale matrix is Σ = (ν − 2)/ν · R, so ν > 2),
/// as a mean over the batch, up to a constant in ν and p:
/// ½ log|R| + ((ν + p)/2) · log(1 + eᵀR⁻¹e/(ν − 2)).
/// From −log p(e) = ½ log|Σ| + ((ν + p)/2) log(1 + eᵀΣ⁻¹e/ν) + c(ν, p). Its gradient
/// in a sample's Mahalanobis distance falls off as 1/(ν − 2 + eᵀR⁻¹e), so a few gross
/// odometry failures pull R up less than under Eq. 13, which it becomes as ν → ∞; the
/// network still predicts a covariance, which is what every consumer reads.
pub fn student_t_nll_loss(alpha: Tensor<2>, e: Tensor<2>, nu: f64) -> Tensor<1> {
    assert!(nu > 2.0, "a Student-t has a covariance only for ν > 2, got {nu}");
    let p = e.dims()[1] as f64;
    let (log_det, quad) = log_det_and_mahalanobis(alpha, e);
    (log_det * 0.5 + (quad / (nu - 2.0)).log1p() * (0.5 * (nu + p))).mean()
}
