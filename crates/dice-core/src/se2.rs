//! Planar poses and motions, SE(2) as (x, y, θ): metres and radians.
//!
//! A pose a = (x, y, θ) maps a point p of its own axes to R(θ) p + t in the
//! world's. a ⊕ d is the pose reached by the motion d expressed in a's axes,
//! and a ⊖ b = a⁻¹ ⊕ b the motion from a to b in a's axes, so that
//! a ⊕ (a ⊖ b) = b.

/// A planar pose or motion (x, y, θ): metres and radians.
pub type Pose2 = [f64; 3];

/// An angle wrapped to (−π, π]: a − 2π·round(a / 2π), exact for angles already in range.
pub fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let w = a - t * (a / t).round();
    if w <= -std::f64::consts::PI { w + t } else { w }
}

/// a ⊕ d = (t_a + R(θ_a) t_d, θ_a + θ_d): the pose reached by the motion d (in a's axes) from a.
pub fn compose(a: &Pose2, d: &Pose2) -> Pose2 {
    let (s, c) = a[2].sin_cos();
    [a[0] + c * d[0] - s * d[1], a[1] + s * d[0] + c * d[1], wrap_angle(a[2] + d[2])]
}

/// a⁻¹ ⊕ b = (R(θ_a)ᵀ (t_b − t_a), θ_b − θ_a): the motion from a to b in a's axes.
pub fn relative(a: &Pose2, b: &Pose2) -> Pose2 {
    let (s, c) = a[2].sin_cos();
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    [c * dx + s * dy, -s * dx + c * dy, wrap_angle(b[2] - a[2])]
}

/// The poses x_0 … x_N reached by chaining `motions` from `start` (dead reckoning):
/// x_i = x_{i−1} ⊕ z_i.
pub fn dead_reckon(start: &Pose2, motions: &[Pose2]) -> Vec<Pose2> {
    let mut poses = Vec::with_capacity(motions.len() + 1);
    poses.push(*start);
    for z in motions {
        let next = compose(poses.last().expect("starts with one pose"), z);
        poses.push(next);
    }
    poses
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn wrap_angle_lands_in_the_half_open_interval_and_keeps_angles_in_range() {
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert_eq!(wrap_angle(3.0 * PI), PI);
        for a in [0.0, 0.3, -0.3, 3.0, -3.0, 1e-17, -1e-17] {
            assert_eq!(wrap_angle(a), a, "an angle in range is returned exactly");
        }
        for k in -5..=5 {
            let a = 0.7 + k as f64 * std::f64::consts::TAU;
            assert!((wrap_angle(a) - 0.7).abs() < 1e-12, "{a}");
        }
    }

    #[test]
    fn compose_and_relative_match_homogeneous_matrices() {
        // An independent computation: 3×3 homogeneous transforms.
        let m = |p: &Pose2| {
            nalgebra::Matrix3::new(p[2].cos(), -p[2].sin(), p[0], p[2].sin(), p[2].cos(), p[1], 0.0, 0.0, 1.0)
        };
        let (a, d) = ([0.4, -1.2, 2.9], [0.3, 0.1, 0.7]);
        let ad = compose(&a, &d);
        let want = m(&a) * m(&d);
        assert!((m(&ad) - want).norm() < 1e-12);
        let back = relative(&a, &ad);
        assert!((back[0] - d[0]).abs() < 1e-12 && (back[1] - d[1]).abs() < 1e-12 && (back[2] - d[2]).abs() < 1e-12);
        assert!(ad[2] < 0.0, "θ wraps past π");
    }

    #[test]
    fn dead_reckoning_chains_the_motions() {
        let start = [1.0, 2.0, 0.5];
        let motions = [[1.0, 0.0, PI / 2.0]; 4];
        let poses = dead_reckon(&start, &motions);
        assert_eq!(poses.len(), 5);
        // Four quarter turns after unit steps: back to the start.
        let last = poses[4];
        assert!((last[0] - start[0]).abs() < 1e-12 && (last[1] - start[1]).abs() < 1e-12);
        assert!((wrap_angle(last[2] - start[2])).abs() < 1e-12);
    }
}
