//! The carry-over matrix of the sequence model of the errors (issue 47),
//! e_i = A_i e_{i−1} + w_i, w_i ~ N(0, Q_i), from the network's free parameters,
//! stable by construction as the LDL head keeps R positive definite.
//!
//! The network outputs p² unconstrained values B (row-major). With ‖B‖_∞ the
//! largest absolute row sum, max_k Σ_j |B_kj|, and m = √(‖B‖_∞² + ε²),
//!
//!   A = B · tanh(m) / m,
//!
//! so ‖A‖_∞ = ‖B‖_∞ tanh(m)/m < tanh(m) < 1. Every induced norm bounds the spectral
//! radius, and it bounds products too: ‖A_i ⋯ A_j‖_∞ < 1, so a run of carry-overs
//! that change from frame to frame still decays (a spectral radius below 1 per
//! frame would not ensure that). A = 0 at B = 0, where the map is smooth (ε), and
//! A ≈ B for small B. The bound holds in the scaled units the network works in
//! (e_k / s_k); in the data's units A is S A_s S⁻¹, similar to it, so its spectral
//! radius is the same.

use nalgebra::DMatrix;

/// ε of m = √(‖B‖_∞² + ε²): keeps the map smooth at B = 0.
pub const SMOOTHING: f64 = 1e-3;

/// Largest ‖A‖_∞ [`carry_over_params`] maps to: tanh⁻¹ grows without bound at 1.
pub const MAX_START_NORM: f64 = 0.95;

/// ‖B‖_∞, the largest absolute row sum.
pub fn row_sum_norm(b: &DMatrix<f64>) -> f64 {
    b.row_iter().map(|r| r.iter().map(|v| v.abs()).sum::<f64>()).fold(0.0, f64::max)
}

/// A from the p² free parameters `b` (row-major).
pub fn carry_over_matrix(b: &[f64], p: usize) -> DMatrix<f64> {
    assert_eq!(b.len(), p * p, "a carry-over has p² parameters");
    let b = DMatrix::from_row_slice(p, p, b);
    let m = (row_sum_norm(&b).powi(2) + SMOOTHING * SMOOTHING).sqrt();
    b * (m.tanh() / m)
}

/// Free parameters B (row-major) whose [`carry_over_matrix`] is `a` scaled, where its
/// ‖a‖_∞ is above [`MAX_START_NORM`], down to it: a network's start at a fitted
/// constant A. B = a · tanh⁻¹(n)/n with n = ‖a‖_∞, so that ‖B‖_∞ = tanh⁻¹(n) and
/// the map gives a back (to within ε's effect, O(ε²)).
pub fn carry_over_params(a: &DMatrix<f64>) -> Vec<f64> {
    let n = row_sum_norm(a);
    if n == 0.0 {
        return vec![0.0; a.len()];
    }
    let a = if n > MAX_START_NORM { a * (MAX_START_NORM / n) } else { a.clone() };
    let n = n.min(MAX_START_NORM);
    let target = n.atanh();
    // Solve ‖B‖ tanh(m)/m = n for ‖B‖ = t with m = √(t² + ε²), from t = tanh⁻¹(n), by Newton.
    let mut t = target;
    for _ in 0..20 {
        let m = (t * t + SMOOTHING * SMOOTHING).sqrt();
        let f = t * m.tanh() / m - n;
        let df = m.tanh() / m + t * t / m * ((1.0 - m.tanh().powi(2)) / m - m.tanh() / (m * m));
        t -= f / df;
    }
    (a.transpose() * (t / n)).as_slice().to_vec()
}

/// A in the data's units, S A_s S⁻¹ with S = diag(`scale`), from A_s in the scaled
/// units (e_s = S⁻¹ e, so e_i − A e_{i−1} = S (e_{s,i} − A_s e_{s,i−1})).
pub fn unscale_carry_over(a_scaled: &DMatrix<f64>, scale: &[f64]) -> DMatrix<f64> {
    DMatrix::from_fn(a_scaled.nrows(), a_scaled.ncols(), |i, j| a_scaled[(i, j)] * scale[i] / scale[j])
}

/// The column names of A's entries: `a_j_k`, row-major (as predict writes them).
pub fn carry_over_column_names(p: usize) -> Vec<String> {
    (0..p).flat_map(|j| (0..p).map(move |k| format!("a_{j}_{k}"))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_map_is_a_contraction_in_every_row_and_inverts_at_the_start() {
        // Large, mixed-sign parameters: every row's absolute sum stays below 1, and A is B
        // scaled (its direction kept), by tanh(m)/m.
        for seed in 0..6 {
            let b: Vec<f64> = (0..9).map(|k| ((k * 7 + seed * 13) % 11) as f64 - 5.0).collect();
            let a = carry_over_matrix(&b, 3);
            assert!(row_sum_norm(&a) < 1.0, "{a}");
            let m = (row_sum_norm(&DMatrix::from_row_slice(3, 3, &b)).powi(2) + SMOOTHING * SMOOTHING).sqrt();
            assert!((a - DMatrix::from_row_slice(3, 3, &b) * (m.tanh() / m)).abs().max() < 1e-15);
        }
        // B = 0 is A = 0; a small B is about A.
        assert_eq!(carry_over_matrix(&[0.0; 4], 2), DMatrix::zeros(2, 2));
        let small = carry_over_matrix(&[0.01, -0.02, 0.0, 0.005], 2);
        assert!((small[(0, 1)] + 0.02).abs() < 1e-5);
        // The start's parameters give the fitted A back, and one past the bound scaled to it.
        let a = DMatrix::from_row_slice(2, 2, &[0.8, 0.1, -0.2, 0.5]);
        let back = carry_over_matrix(&carry_over_params(&a), 2);
        assert!((&back - &a).abs().max() < 1e-9, "{back}");
        let big = &a * 2.0;
        let back = carry_over_matrix(&carry_over_params(&big), 2);
        assert!((row_sum_norm(&back) - MAX_START_NORM).abs() < 1e-9);
        assert!((back - big * (MAX_START_NORM / 1.8)).abs().max() < 1e-9);
        // In the data's units: the conditional mean's residual is S times the scaled one's.
        let s = [2.0, 0.5];
        let (ep, ei) = (nalgebra::DVector::from_vec(vec![0.3, -1.0]), nalgebra::DVector::from_vec(vec![1.0, 0.2]));
        let sm = DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&s));
        let si = sm.clone().try_inverse().unwrap();
        let scaled = &sm * (&si * &ei - &a * (&si * &ep));
        assert!((ei - unscale_carry_over(&a, &s) * ep - scaled).abs().max() < 1e-12);
        assert_eq!(carry_over_column_names(2), ["a_0_0", "a_0_1", "a_1_0", "a_1_1"]);
    }
}
