//! Covariance maths in `f64` on the CPU: the LDL parameterisation of Eq. 11–12,
//! conversions both ways, and the per-component error scaling.
//!
//! The free parameters of a p×p covariance are α = [l, d] (Eq. 10), with
//! q = p(p+1)/2 entries: `l` holds the p(p−1)/2 strictly-lower entries of the
//! unit lower-triangular L, row by row ((1,0), (2,0), (2,1), (3,0), …), and `d`
//! the p log-diagonal entries, so that R = L diag(exp d) Lᵀ (Eq. 11) and
//! log|R| = Σ d (Eq. 12).

use nalgebra::DMatrix;

/// Number of free parameters q = p(p+1)/2 of a p×p covariance.
pub fn n_params(p: usize) -> usize {
    p * (p + 1) / 2
}

/// Number of strictly-lower entries p(p−1)/2 of L.
pub fn n_lower(p: usize) -> usize {
    p * (p - 1) / 2
}

/// Position in `l` of L's entry (i, j), i > j (row-major over the strict lower triangle).
pub fn lower_index(i: usize, j: usize) -> usize {
    debug_assert!(i > j);
    i * (i - 1) / 2 + j
}

/// The dimension p whose q = p(p+1)/2 equals `q`, if there is one.
pub fn dim_from_n_params(q: usize) -> Option<usize> {
    (1..=64).find(|&p| n_params(p) == q)
}

/// The unit lower-triangular L(l) of Eq. 11.
pub fn unit_lower(l: &[f64], p: usize) -> DMatrix<f64> {
    assert_eq!(l.len(), n_lower(p));
    let mut m = DMatrix::identity(p, p);
    for i in 1..p {
        for j in 0..i {
            m[(i, j)] = l[lower_index(i, j)];
        }
    }
    m
}

/// R = L(l) diag(exp d) L(l)ᵀ from α = [l, d] (Eq. 11, with the exponential of Sec. III-D).
pub fn alpha_to_cov(alpha: &[f64], p: usize) -> DMatrix<f64> {
    assert_eq!(alpha.len(), n_params(p), "alpha has the wrong length for p = {p}");
    let (l, d) = alpha.split_at(n_lower(p));
    let lm = unit_lower(l, p);
    let dm = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(p, d.iter().map(|v| v.exp())));
    let r = &lm * dm * lm.transpose();
    // Exact symmetry, so downstream Cholesky factorisations see a symmetric matrix.
    (&r + r.transpose()) * 0.5
}

/// The LDLᵀ factorisation of a symmetric positive-definite R, returned as α = [l, ln D].
/// `None` when R is not positive definite (a pivot is not positive and finite).
pub fn cov_to_alpha(r: &DMatrix<f64>) -> Option<Vec<f64>> {
    let p = r.nrows();
    assert_eq!(p, r.ncols());
    let mut lm = DMatrix::<f64>::identity(p, p);
    let mut dv = vec![0.0; p];
    for j in 0..p {
        let mut dj = r[(j, j)];
        for k in 0..j {
            dj -= lm[(j, k)] * lm[(j, k)] * dv[k];
        }
        if !(dj > 0.0 && dj.is_finite()) {
            return None;
        }
        dv[j] = dj;
        for i in j + 1..p {
            let mut v = r[(i, j)];
            for k in 0..j {
                v -= lm[(i, k)] * lm[(j, k)] * dv[k];
            }
            lm[(i, j)] = v / dj;
        }
    }
    let mut alpha = Vec::with_capacity(n_params(p));
    for i in 1..p {
        for j in 0..i {
            alpha.push(lm[(i, j)]);
        }
    }
    alpha.extend(dv.iter().map(|v| v.ln()));
    Some(alpha)
}

/// eᵀR⁻¹e for R given as α, by forward substitution u = L⁻¹e (no inverse):
/// eᵀR⁻¹e = Σ_k u_k² exp(−d_k).
pub fn mahalanobis_sq_alpha(alpha: &[f64], e: &[f64]) -> f64 {
    let p = e.len();
    let (l, d) = alpha.split_at(n_lower(p));
    let mut u = vec![0.0; p];
    let mut total = 0.0;
    for k in 0..p {
        let mut v = e[k];
        for j in 0..k {
            v -= l[lower_index(k, j)] * u[j];
        }
        u[k] = v;
        total += v * v * (-d[k]).exp();
    }
    total
}

/// Map α of a covariance in scaled units (errors divided per component by `scale`)
/// to α of the covariance in the data's units, R = S R_s S with S = diag(scale):
/// L_ij ← L_ij s_i / s_j and d_k ← d_k + 2 ln s_k.
pub fn unscale_alpha(alpha: &[f64], scale: &[f64]) -> Vec<f64> {
    let p = scale.len();
    let mut out = alpha.to_vec();
    for i in 1..p {
        for j in 0..i {
            out[lower_index(i, j)] *= scale[i] / scale[j];
        }
    }
    for k in 0..p {
        out[n_lower(p) + k] += 2.0 * scale[k].ln();
    }
    out
}

/// α of R with each variance above its ceiling brought down: D R D with
/// D = diag(min(1, c_k / R_kk)^((1−γ)/2)), so that R'_kk = c_k (R_kk / c_k)^γ where
/// R_kk > c_k (γ = 0: capped at c_k; γ = ½: √(c_k R_kk), which keeps the order of the
/// sizes above the ceiling) and R'_kk = R_kk below it. A congruence by a positive
/// diagonal, so R keeps its correlations, stays positive definite and keeps its LDL
/// form ([`unscale_alpha`] with scale D).
pub fn alpha_below_ceiling(alpha: &[f64], ceiling: &[f64], gamma: f64) -> Vec<f64> {
    let r = alpha_to_cov(alpha, ceiling.len());
    let d: Vec<f64> =
        ceiling.iter().enumerate().map(|(k, c)| (c / r[(k, k)]).min(1.0).powf((1.0 - gamma) / 2.0)).collect();
    unscale_alpha(alpha, &d)
}

/// The inverse of [`unscale_alpha`]: α in data units to α in scaled units.
pub fn scale_alpha(alpha: &[f64], scale: &[f64]) -> Vec<f64> {
    let inv: Vec<f64> = scale.iter().map(|s| 1.0 / s).collect();
    unscale_alpha(alpha, &inv)
}

/// The upper triangle of R, row-major: the `cov_i_j` column order (i ≤ j).
pub fn upper_triangle(r: &DMatrix<f64>) -> Vec<f64> {
    let p = r.nrows();
    let mut out = Vec::with_capacity(n_params(p));
    for i in 0..p {
        for j in i..p {
            out.push(r[(i, j)]);
        }
    }
    out
}

/// The symmetric matrix whose upper triangle, row-major, is `upper`.
pub fn from_upper_triangle(upper: &[f64], p: usize) -> DMatrix<f64> {
    assert_eq!(upper.len(), n_params(p));
    let mut m = DMatrix::zeros(p, p);
    let mut it = upper.iter();
    for i in 0..p {
        for j in i..p {
            let v = *it.next().unwrap();
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
    m
}

/// Names of the covariance columns in the order of [`upper_triangle`]: `cov_0_0`, `cov_0_1`, …
pub fn cov_column_names(p: usize) -> Vec<String> {
    let mut names = Vec::with_capacity(n_params(p));
    for i in 0..p {
        for j in i..p {
            names.push(format!("cov_{i}_{j}"));
        }
    }
    names
}

/// The Cholesky factor of R and ln|R| = 2 Σ ln L_kk. `None` if R is not positive definite.
fn cholesky_log_det(r: &DMatrix<f64>) -> Option<(nalgebra::Cholesky<f64, nalgebra::Dyn>, f64)> {
    let ch = r.clone().cholesky()?;
    let log_det = 2.0 * ch.l_dirty().diagonal().iter().map(|v| v.ln()).sum::<f64>();
    Some((ch, log_det))
}

/// ln|R| = 2 Σ ln L_kk from the Cholesky factor L. `None` if R is not positive definite.
pub fn log_det(r: &DMatrix<f64>) -> Option<f64> {
    cholesky_log_det(r).map(|(_, d)| d)
}

/// KL(N(0, R̂) ‖ N(0, R*)) = ½(tr(R*⁻¹R̂) − p + ln|R*| − ln|R̂|), the direction of Eq. 5.
/// `None` when either matrix is not positive definite.
pub fn kl_divergence(r_hat: &DMatrix<f64>, r_true: &DMatrix<f64>) -> Option<f64> {
    let (ch_true, log_det_true) = cholesky_log_det(r_true)?;
    let (_, log_det_hat) = cholesky_log_det(r_hat)?;
    let trace = ch_true.solve(r_hat).trace();
    Some(0.5 * (trace - r_hat.nrows() as f64 + log_det_true - log_det_hat))
}

/// ln N(e; 0, R) = −½(p ln 2π + ln|R| + eᵀR⁻¹e) in nats, and eᵀR⁻¹e, from one
/// Cholesky factorisation. `None` if R is not positive definite.
pub fn log_likelihood_and_mahalanobis(e: &[f64], r: &DMatrix<f64>) -> Option<(f64, f64)> {
    let (ch, log_det) = cholesky_log_det(r)?;
    let ev = nalgebra::DVector::from_row_slice(e);
    let maha = ev.dot(&ch.solve(&ev));
    let ll = -0.5 * (e.len() as f64 * (2.0 * std::f64::consts::PI).ln() + log_det + maha);
    Some((ll, maha))
}

/// R ⊔ C: with R = L Lᵀ (Cholesky) and L⁻¹ C L⁻ᵀ = V Λ Vᵀ, the matrix
/// L V max(Λ, I) Vᵀ Lᵀ. It is ⪰ R and ⪰ C (Loewner order), equals the larger one
/// when they are ordered, and the element-wise maximum when both are diagonal;
/// its error ellipsoid is the smallest one, along C's axes in R's whitened frame,
/// that contains both.
pub fn covariance_union(r: &DMatrix<f64>, c: &DMatrix<f64>) -> DMatrix<f64> {
    let l = r.clone().cholesky().expect("R is positive definite").l();
    let l_inv = l.clone().try_inverse().expect("a Cholesky factor is invertible");
    let whitened = &l_inv * c * l_inv.transpose();
    let eig = nalgebra::SymmetricEigen::new((&whitened + whitened.transpose()) * 0.5);
    let lambda = DMatrix::from_diagonal(&eig.eigenvalues.map(|v| v.max(1.0)));
    let m = &l * &eig.eigenvectors;
    &m * lambda * m.transpose()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spd(p: usize, seed: u64) -> DMatrix<f64> {
        // A deterministic, well-conditioned SPD matrix: A Aᵀ + p I.
        let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let a = DMatrix::from_fn(p, p, |_, _| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        });
        &a * a.transpose() + DMatrix::identity(p, p) * 0.5
    }

    #[test]
    fn cov_alpha_cov_round_trip() {
        for p in 1..=6 {
            let r = spd(p, p as u64);
            let alpha = cov_to_alpha(&r).unwrap();
            assert_eq!(alpha.len(), n_params(p));
            let back = alpha_to_cov(&alpha, p);
            assert!((&back - &r).abs().max() < 1e-10, "p = {p}");
        }
    }

    #[test]
    fn alpha_cov_alpha_round_trip() {
        for p in 1..=6 {
            let alpha: Vec<f64> = (0..n_params(p)).map(|k| ((k as f64) * 0.7).sin()).collect();
            let back = cov_to_alpha(&alpha_to_cov(&alpha, p)).unwrap();
            for (a, b) in alpha.iter().zip(&back) {
                assert!((a - b).abs() < 1e-9, "p = {p}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn log_det_is_sum_of_d_and_mahalanobis_matches_inverse() {
        for p in 1..=6 {
            let r = spd(p, 10 + p as u64);
            let alpha = cov_to_alpha(&r).unwrap();
            let sum_d: f64 = alpha[n_lower(p)..].iter().sum();
            assert!((sum_d - r.determinant().ln()).abs() < 1e-9);
            let e = nalgebra::DVector::from_fn(p, |i, _| 0.3 * i as f64 - 0.4);
            let dense = (e.transpose() * r.clone().try_inverse().unwrap() * &e)[(0, 0)];
            let fast = mahalanobis_sq_alpha(&alpha, e.as_slice());
            assert!((dense - fast).abs() < 1e-9 * dense.max(1.0));
        }
    }

    #[test]
    fn scaling_alpha_matches_s_r_s() {
        let p = 3;
        let r = spd(p, 3);
        let scale = [0.01, 2.0, 30.0];
        let s = DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&scale));
        let alpha = cov_to_alpha(&r).unwrap();
        let unscaled = alpha_to_cov(&unscale_alpha(&alpha, &scale), p);
        let direct = &s * &r * &s;
        assert!((&unscaled - &direct).abs().max() < 1e-9 * direct.abs().max());
        let again = scale_alpha(&unscale_alpha(&alpha, &scale), &scale);
        for (a, b) in alpha.iter().zip(&again) {
            assert!((a - b).abs() < 1e-9);
        }
    }

    #[test]
    fn the_ceiling_brings_each_variance_down_and_keeps_the_correlations() {
        let r = spd(3, 5);
        let alpha = cov_to_alpha(&r).unwrap();
        // Component 0 under its ceiling, 1 and 2 over theirs.
        let ceiling = [r[(0, 0)] * 2.0, r[(1, 1)] * 0.25, r[(2, 2)] * 0.01];
        let corr = |m: &DMatrix<f64>, i: usize, j: usize| m[(i, j)] / (m[(i, i)] * m[(j, j)]).sqrt();
        // γ = 0 caps at c_k; γ = ½ takes the geometric mean √(c_k R_kk) above it.
        for gamma in [0.0, 0.5] {
            let above = |v: f64, c: f64| if gamma == 0.0 { c } else { (v * c).sqrt() };
            let capped = alpha_to_cov(&alpha_below_ceiling(&alpha, &ceiling, gamma), 3);
            for k in 0..3 {
                let want = if r[(k, k)] > ceiling[k] { above(r[(k, k)], ceiling[k]) } else { r[(k, k)] };
                assert!(
                    (capped[(k, k)] - want).abs() < 1e-9 * want,
                    "γ {gamma}: R'_{k}{k} = {} vs {want}",
                    capped[(k, k)]
                );
            }
            for (i, j) in [(0, 1), (0, 2), (1, 2)] {
                assert!((corr(&capped, i, j) - corr(&r, i, j)).abs() < 1e-9, "γ {gamma}: ρ_{i}{j}");
            }
            // Under every ceiling: R itself.
            let loose = alpha_to_cov(&alpha_below_ceiling(&alpha, &[1e9; 3], gamma), 3);
            assert!((&loose - &r).abs().max() < 1e-12 * r.abs().max());
        }
    }

    #[test]
    fn non_positive_definite_is_refused() {
        let r = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(cov_to_alpha(&r).is_none());
    }

    #[test]
    fn upper_triangle_round_trip_and_names() {
        let r = spd(3, 7);
        assert_eq!(from_upper_triangle(&upper_triangle(&r), 3), r);
        assert_eq!(cov_column_names(2), ["cov_0_0", "cov_0_1", "cov_1_1"]);
        assert_eq!(dim_from_n_params(21), Some(6));
        assert_eq!(dim_from_n_params(4), None);
    }

    #[test]
    fn kl_and_likelihood_against_closed_forms() {
        // Scalar case: KL(N(0,a)‖N(0,b)) = ½(a/b − 1 + ln b − ln a).
        let (a, b) = (0.3_f64, 2.0_f64);
        let kl = kl_divergence(&DMatrix::from_element(1, 1, a), &DMatrix::from_element(1, 1, b)).unwrap();
        assert!((kl - 0.5 * (a / b - 1.0 + b.ln() - a.ln())).abs() < 1e-12);
        let r = spd(4, 9);
        assert!(kl_divergence(&r, &r).unwrap().abs() < 1e-10);
        // Standard normal in 2-D at e = (1, 1): −ln 2π − 1.
        let (ll, maha) = log_likelihood_and_mahalanobis(&[1.0, 1.0], &DMatrix::identity(2, 2)).unwrap();
        assert!((ll - (-(2.0 * std::f64::consts::PI).ln() - 1.0)).abs() < 1e-12);
        assert!((maha - 2.0).abs() < 1e-12);
    }

    fn min_eigenvalue(m: &DMatrix<f64>) -> f64 {
        nalgebra::SymmetricEigen::new(m.clone()).eigenvalues.min()
    }

    #[test]
    fn union_bounds_both_and_reduces_to_closed_forms() {
        for seed in 0..20 {
            let (r, c) = (spd(3, seed), spd(3, seed + 100) * 3.0);
            let u = covariance_union(&r, &c);
            assert!(min_eigenvalue(&(&u - &r)) > -1e-10 && min_eigenvalue(&(&u - &c)) > -1e-10, "seed {seed}");
            // Ordered pairs: the larger one.
            let big = &r + &c;
            assert!((covariance_union(&r, &big) - &big).norm() < 1e-9 * big.norm());
            assert!((covariance_union(&big, &r) - &big).norm() < 1e-9 * big.norm());
        }
        let a = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![1.0, 5.0, 0.1]));
        let b = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![2.0, 3.0, 0.2]));
        let max = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![2.0, 5.0, 0.2]));
        assert!((covariance_union(&a, &b) - max).norm() < 1e-12);
    }
}
