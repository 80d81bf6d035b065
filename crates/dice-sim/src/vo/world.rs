//! The world the downward camera sees: a floor texture, blank stretches of
//! floor, a closed-loop path, and occluders crossing the view.

use dice_core::se2::{self, Pose2, wrap_angle};
use dice_vo::GreyImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

/// Half the side of the square floor, in metres (the floor is [−4, 4]²).
pub const FLOOR_HALF_SIDE: f64 = 4.0;

/// A planar pose: position (m) and heading (rad).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// x, metres.
    pub x: f64,
    /// y, metres.
    pub y: f64,
    /// Heading, radians.
    pub theta: f64,
}

impl Pose {
    /// The pose as (x, y, θ).
    pub fn as_array(&self) -> Pose2 {
        [self.x, self.y, self.theta]
    }

    /// The motion from `self` to `next` in `self`'s frame: (Δx, Δy, Δθ), Δθ wrapped to (−π, π].
    pub fn relative(&self, next: &Pose) -> Pose2 {
        se2::relative(&self.as_array(), &next.as_array())
    }

    /// `self` followed by the motion `m` (in `self`'s frame).
    pub fn compose(&self, m: &Pose2) -> Pose {
        let [x, y, theta] = se2::compose(&self.as_array(), m);
        Pose { x, y, theta }
    }
}

/// A random value in [−1, 1] for a lattice point (splitmix64 of its coordinates).
fn lattice(seed: u64, octave: u64, ix: i64, iy: i64) -> f64 {
    let mut z = seed
        ^ octave.wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ (ix as u64).wrapping_mul(0xbf58_476d_1ce4_e5b9)
        ^ (iy as u64).wrapping_mul(0x94d0_49bb_1331_11eb);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// The floor: a texture of value noise over six octaves (lattice spacings of 4 to
/// 128 texels, amplitude ∝ spacing^½, smoothstep interpolation), normalised to
/// mean 0.5 and deviation 0.16, at `texel` metres per texel. The texture is a
/// fixed function of the world point and `seed`; only the square
/// [−half_side, half_side]² that a path needs is tabulated.
pub struct Floor {
    /// Metres per texel.
    pub texel: f64,
    /// World coordinate of texel 0 (both axes).
    start: f64,
    side: usize,
    data: Vec<f32>,
}

impl Floor {
    /// The floor of `seed`, tabulated over [−half_side, half_side]² (at most the
    /// whole floor, [−4, 4]²).
    pub fn new(seed: u64, texel: f64, half_side: f64) -> Self {
        let half_side = half_side.min(FLOOR_HALF_SIDE);
        let spacings = [4.0f64, 8.0, 16.0, 32.0, 64.0, 128.0];
        // Lattice coordinates count texels from the floor's corner, whatever part is tabulated.
        let value = |x: i64, y: i64| -> f64 {
            spacings
                .iter()
                .enumerate()
                .map(|(o, &s)| {
                    let (u, v) = (x as f64 / s, y as f64 / s);
                    let (iu, iv) = (u.floor() as i64, v.floor() as i64);
                    let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
                    let (fu, fv) = (smooth(u - iu as f64), smooth(v - iv as f64));
                    let l = |a, b| lattice(seed, o as u64, iu + a, iv + b);
                    let top = l(0, 0) * (1.0 - fu) + l(1, 0) * fu;
                    let bottom = l(0, 1) * (1.0 - fu) + l(1, 1) * fu;
                    (s / 128.0).sqrt() * (top * (1.0 - fv) + bottom * fv)
                })
                .sum()
        };
        // Normalised by the statistics of a fixed 1024² block, so that every tabulation agrees.
        let reference: Vec<f64> = (0..1024 * 1024).into_par_iter().map(|i| value(i % 1024, i / 1024)).collect();
        let n = reference.len() as f64;
        let mean = reference.iter().sum::<f64>() / n;
        let sd = (reference.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt().max(1e-12);
        let first = ((FLOOR_HALF_SIDE - half_side) / texel).floor() as i64;
        let side = (2.0 * half_side / texel).ceil() as usize + 2;
        let data = (0..side * side)
            .into_par_iter()
            .map(|i| (0.5 + 0.16 * (value(first + (i % side) as i64, first + (i / side) as i64) - mean) / sd) as f32)
            .collect();
        Self { texel, start: first as f64 * texel - FLOOR_HALF_SIDE, side, data }
    }

    /// The texture at world point (x, y), bilinearly interpolated (clamped at the tabulated edge).
    pub fn at(&self, x: f64, y: f64) -> f32 {
        let u = ((x - self.start) / self.texel).clamp(0.0, (self.side - 1) as f64);
        let v = ((y - self.start) / self.texel).clamp(0.0, (self.side - 1) as f64);
        let (u0, v0) = ((u as usize).min(self.side - 2), (v as usize).min(self.side - 2));
        let (fu, fv) = ((u - u0 as f64) as f32, (v - v0 as f64) as f32);
        let t = |a: usize, b: usize| self.data[(v0 + b) * self.side + u0 + a];
        (t(0, 0) * (1.0 - fu) + t(1, 0) * fu) * (1.0 - fv) + (t(0, 1) * (1.0 - fu) + t(1, 1) * fu) * fv
    }
}

/// A stretch of blank floor: a disc where the texture's contrast falls
/// to `BLANK_CONTRAST` of its value, with a smooth edge.
#[derive(Clone, Copy, Debug)]
pub struct BlankPatch {
    /// Centre, metres.
    pub centre: (f64, f64),
    /// Radius of the blank core, metres.
    pub radius: f64,
}

/// The contrast left inside a blank patch.
pub const BLANK_CONTRAST: f64 = 0.0;
/// Width of a blank patch's edge, metres.
const BLANK_EDGE: f64 = 0.15;

/// The contrast factor at (x, y): 1 on textured floor, `BLANK_CONTRAST` in a patch.
pub fn contrast(patches: &[BlankPatch], x: f64, y: f64) -> f64 {
    patches.iter().fold(1.0, |c, p| {
        let d = ((x - p.centre.0).powi(2) + (y - p.centre.1).powi(2)).sqrt() - p.radius;
        let t = (d / BLANK_EDGE).clamp(0.0, 1.0);
        let inside = 1.0 - t * t * (3.0 - 2.0 * t);
        c * (1.0 - (1.0 - BLANK_CONTRAST) * inside)
    })
}

/// A smooth closed path: turns of an ellipse (radius about 2 m, less for a short
/// path) plus three random harmonics of the whole loop, so that it ends where it
/// started. Harmonic j has an amplitude under 0.15 r₀/j², so that together they
/// change the ellipse's velocity by at most 0.28 r₀·2π (it is at least 0.8 r₀·2π)
/// and its acceleration by at most 0.45 of its own: the path has no cusp;
/// `n + 1` poses spaced about `step` metres apart with a ±30 % speed variation,
/// heading along the path with a ±0.15 rad sway.
pub fn closed_loop(n: usize, step: f64, rng: &mut ChaCha8Rng) -> Vec<Pose> {
    // Laps of radius about 2 m, or one smaller lap (at least 0.25 m) for a short path.
    let length = n as f64 * step;
    let laps = (length / (std::f64::consts::TAU * 2.0)).round().max(1.0);
    let r0 = (length / (0.9 * std::f64::consts::TAU * laps)).clamp(0.25, 2.0);
    let harmonics: Vec<(f64, f64, f64, f64)> = (1..=3)
        .map(|j: i32| {
            let h = 0.15 * r0 / f64::from(j * j);
            (rng.random_range(0.0..h), rng.random_range(0.0..h), rng.random_range(0.0..6.3), rng.random_range(0.0..6.3))
        })
        .collect();
    let (sway_phase, speed_phase) = (rng.random_range(0.0..6.3), rng.random_range(0.0..6.3));
    let tau = std::f64::consts::TAU;
    let point = |u: f64| {
        let a = tau * laps * u;
        let (mut x, mut y) = (r0 * a.cos(), 0.8 * r0 * a.sin());
        for (j, (ax, ay, px, py)) in harmonics.iter().enumerate() {
            let b = tau * (j + 1) as f64 * u;
            x += ax * (b + px).cos();
            y += ay * (b + py).sin();
        }
        (x, y)
    };
    // Arc length on a fine grid, then poses at (modulated) equal arc steps.
    let m = 64 * (n + 1);
    let grid: Vec<(f64, f64)> = (0..=m).map(|i| point(i as f64 / m as f64)).collect();
    let mut arc = vec![0.0; m + 1];
    for i in 1..=m {
        arc[i] = arc[i - 1] + ((grid[i].0 - grid[i - 1].0).powi(2) + (grid[i].1 - grid[i - 1].1).powi(2)).sqrt();
    }
    let total = arc[m];
    let warp = |k: usize| {
        let t = k as f64 / n.max(1) as f64;
        // ∫ of a speed 1 + 0.3 sin(…) with an integer number of cycles: ends at 1.
        t - 0.3 / (tau * 7.0) * ((tau * 7.0 * t + speed_phase).cos() - speed_phase.cos())
    };
    let mut j = 0;
    (0..=n)
        .map(|k| {
            let target = warp(k) * total;
            while j + 1 < m && arc[j + 1] < target {
                j += 1;
            }
            let f = ((target - arc[j]) / (arc[j + 1] - arc[j]).max(1e-15)).clamp(0.0, 1.0);
            let u = (j as f64 + f) / m as f64;
            let (x, y) = point(u);
            let (x1, y1) = point(u + 1e-6);
            let heading = (y1 - y).atan2(x1 - x) + 0.15 * (tau * 5.0 * u + sway_phase).sin();
            Pose { x, y, theta: wrap_angle(heading) }
        })
        .collect()
}

/// What an occluder looks like.
#[derive(Clone, Copy, Debug)]
pub enum Look {
    /// A person seen from above: an ellipse of shoulders and a round head, in
    /// striped clothing (the `dynamic` scenario's, seen in training).
    Person {
        /// Mean brightness.
        brightness: f64,
        /// Stripe period, pixels.
        period: f64,
    },
    /// A spinning checkerboard box (the `unseen-dynamic` scenario's only).
    Box {
        /// Checker period, pixels.
        period: f64,
    },
}

/// An occluder crossing the image from `from` to `to` (pixels) during frames
/// `start .. start + duration`, turning at `spin` rad per frame.
#[derive(Clone, Copy, Debug)]
pub struct Occluder {
    /// First frame it is in.
    pub start: usize,
    /// Frames it stays.
    pub duration: usize,
    /// Image position at `start`.
    pub from: (f64, f64),
    /// Image position at `start + duration`.
    pub to: (f64, f64),
    /// Orientation at `start`.
    pub angle: f64,
    /// Turn per frame.
    pub spin: f64,
    /// Appearance.
    pub look: Look,
}

impl Occluder {
    /// Its intensity at pixel (x, y) of frame k, if it covers it.
    pub fn at(&self, k: usize, x: f64, y: f64) -> Option<f32> {
        if k < self.start || k >= self.start + self.duration {
            return None;
        }
        let t = (k - self.start) as f64 / self.duration as f64;
        let (cx, cy) = (self.from.0 + (self.to.0 - self.from.0) * t, self.from.1 + (self.to.1 - self.from.1) * t);
        let (s, c) = (self.angle + self.spin * (k - self.start) as f64).sin_cos();
        let (dx, dy) = (x - cx, y - cy);
        let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
        match self.look {
            Look::Person { brightness, period } => {
                let body = (u / 45.0).powi(2) + (v / 80.0).powi(2) <= 1.0;
                let head = u * u + v * v <= 28.0 * 28.0;
                if head {
                    Some((0.25 + 0.05 * (u / 6.0).sin()) as f32)
                } else if body {
                    Some((brightness + 0.2 * (std::f64::consts::TAU * v / period).sin()) as f32)
                } else {
                    None
                }
            }
            Look::Box { period } => {
                if u.abs() <= 70.0 && v.abs() <= 45.0 {
                    let odd = ((u / period).floor() as i64 + (v / period).floor() as i64).rem_euclid(2) == 1;
                    Some(if odd { 0.9 } else { 0.1 })
                } else {
                    None
                }
            }
        }
    }
}

/// The frames between one crossing's end and the next one's start, drawn
/// uniformly from `min..max` (`dice simulate vo`'s default: 100..220).
pub const CROSSING_GAP: std::ops::Range<usize> = 100..220;

/// Occluders for frames 0..=n: a crossing after every gap drawn from `gap`
/// (frames), each lasting 25–45 frames (a person) or 15–30 (a box), entering at
/// a random side and leaving by the opposite one.
pub fn occluders(
    n: usize,
    width: usize,
    height: usize,
    boxes: bool,
    gap: std::ops::Range<usize>,
    rng: &mut ChaCha8Rng,
) -> Vec<Occluder> {
    let (cx, cy) = (width as f64 / 2.0, height as f64 / 2.0);
    let reach = 0.5 * ((width * width + height * height) as f64).sqrt() + 90.0;
    let mut out = Vec::new();
    let mut k = rng.random_range(10..60);
    while k < n {
        let duration = if boxes { rng.random_range(15..30) } else { rng.random_range(25..45) };
        let a = rng.random_range(0.0..std::f64::consts::TAU);
        let b = a + std::f64::consts::PI + rng.random_range(-0.5..0.5);
        let (off_x, off_y) = (rng.random_range(-40.0..40.0), rng.random_range(-40.0..40.0));
        let look = if boxes {
            Look::Box { period: rng.random_range(12.0..20.0) }
        } else {
            Look::Person { brightness: rng.random_range(0.2..0.8), period: rng.random_range(8.0..16.0) }
        };
        out.push(Occluder {
            start: k,
            duration,
            from: (cx + off_x + reach * a.cos(), cy + off_y + reach * a.sin()),
            to: (cx + off_x + reach * b.cos(), cy + off_y + reach * b.sin()),
            // A person faces where they walk; a box turns as it goes.
            angle: if boxes { rng.random_range(0.0..std::f64::consts::TAU) } else { a + std::f64::consts::FRAC_PI_2 },
            spin: if boxes {
                rng.random_range(0.04..0.08) * if rng.random_bool(0.5) { 1.0 } else { -1.0 }
            } else {
                0.0
            },
            look,
        });
        k += duration + rng.random_range(gap.clone());
    }
    out
}

/// What a frame shows besides its pixels.
#[derive(Clone, Copy, Debug, Default)]
pub struct FrameContent {
    /// Fraction of pixels covered by an occluder.
    pub occluded: f64,
    /// Fraction of pixels on blank floor (contrast under one half).
    pub blank: f64,
}

impl FrameContent {
    /// The frame's class, as written in labels.csv's `class` column: `occluded`
    /// (an occluder in view), else `blank` (at least 5 % blank floor), else `clean`.
    pub fn class(&self) -> &'static str {
        if self.occluded > 0.0 {
            "occluded"
        } else if self.blank >= 0.05 {
            "blank"
        } else {
            "clean"
        }
    }
}

/// The camera and its sensor.
#[derive(Clone, Copy, Debug)]
pub struct Camera {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Metres of floor per pixel.
    pub gsd: f64,
    /// Deviation of the sensor noise (intensities in [0, 1]).
    pub noise: f64,
    /// Radial lens distortion the alignment does not model: a pixel at a fraction
    /// ρ of the half-diagonal sees the floor (1 + k ρ²) times farther out.
    pub distortion: f64,
    /// Amplitude of the camera's height oscillation (the robot's bounce), as a
    /// fraction of its height; it scales the view, which a rigid alignment cannot follow.
    pub bounce: f64,
}

/// The scene: floor, blank patches, occluders.
pub struct Scene {
    /// The floor texture.
    pub floor: Floor,
    /// Blank stretches.
    pub patches: Vec<BlankPatch>,
    /// Occluders.
    pub occluders: Vec<Occluder>,
    /// Seed of the per-frame noise and brightness.
    pub seed: u64,
}

impl Scene {
    /// Renders frame `k` seen from `pose`: pixel p shows the floor at
    /// pose ⊕ gsd_k·(1 + kρ²)(p − c) (a bouncing height, a distorting lens), under
    /// any occluder, times a slowly varying gain
    /// (±4 % and ±2 % sinusoids), plus Gaussian noise, quantised to 8 bits.
    pub fn render(&self, camera: &Camera, pose: &Pose, k: usize) -> (GreyImage, FrameContent) {
        let (w, h) = (camera.width, camera.height);
        let (c0, c1) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        let (s, c) = pose.theta.sin_cos();
        let phase = (self.seed % 1000) as f64;
        let gain = 1.0
            + 0.04 * (std::f64::consts::TAU * k as f64 / 173.0 + phase).sin()
            + 0.02 * (std::f64::consts::TAU * k as f64 / 41.0 + 2.0 * phase).sin();
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed.wrapping_mul(0x2545_f491_4f6c_dd1d).wrapping_add(k as u64));
        let normal = Normal::new(0.0, camera.noise).expect("finite noise");
        let half_diagonal2 = c0 * c0 + c1 * c1;
        // Height, and so metres per pixel, bounce with two incommensurate periods.
        let scale = camera.gsd
            * (1.0
                + camera.bounce
                    * (0.7 * (std::f64::consts::TAU * k as f64 / 37.0 + phase).sin()
                        + 0.3 * (std::f64::consts::TAU * k as f64 / 11.0).sin()));
        let (mut occluded, mut blank) = (0usize, 0usize);
        let mut data = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let (px, py) = (x as f64, y as f64);
                let cover = self.occluders.iter().find_map(|o| o.at(k, px, py));
                let value = match cover {
                    Some(v) => {
                        occluded += 1;
                        v as f64
                    }
                    None => {
                        let (ox, oy) = (px - c0, py - c1);
                        let stretch = scale * (1.0 + camera.distortion * (ox * ox + oy * oy) / half_diagonal2);
                        let (dx, dy) = (stretch * ox, stretch * oy);
                        let (wx, wy) = (pose.x + c * dx - s * dy, pose.y + s * dx + c * dy);
                        let k = contrast(&self.patches, wx, wy);
                        if k < 0.5 {
                            blank += 1;
                        }
                        0.5 + (self.floor.at(wx, wy) as f64 - 0.5) * k
                    }
                };
                let v: f64 = gain * value + normal.sample(&mut rng);
                data.push((v.clamp(0.0, 1.0) * 255.0).round() as f32 / 255.0);
            }
        }
        let n = (w * h) as f64;
        (GreyImage::new(w, h, data), FrameContent { occluded: occluded as f64 / n, blank: blank as f64 / n })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_and_compose_are_inverse() {
        let a = Pose { x: 1.0, y: -2.0, theta: 3.0 };
        let b = Pose { x: 1.3, y: -1.8, theta: -3.1 };
        let m = a.relative(&b);
        let back = a.compose(&m);
        assert!(
            (back.x - b.x).abs() < 1e-12
                && (back.y - b.y).abs() < 1e-12
                && wrap_angle(back.theta - b.theta).abs() < 1e-12
        );
        assert!(m[2].abs() < 0.2, "the turn wraps through ±π: {}", m[2]);
    }

    #[test]
    fn the_heading_turns_smoothly_on_every_path() {
        for n in [300, 500, 1500] {
            for seed in 0..40 {
                let poses = closed_loop(n, 0.02, &mut ChaCha8Rng::seed_from_u64(seed));
                let worst = poses.windows(2).map(|w| wrap_angle(w[1].theta - w[0].theta).abs()).fold(0.0, f64::max);
                assert!(worst < 0.1, "n {n}, seed {seed}: the heading turns {worst} rad in one step");
            }
        }
    }

    #[test]
    fn the_loop_closes_and_keeps_its_step() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let poses = closed_loop(900, 0.02, &mut rng);
        let (first, last) = (poses[0], poses[900]);
        assert!((first.x - last.x).hypot(first.y - last.y) < 1e-6 && wrap_angle(first.theta - last.theta).abs() < 1e-6);
        let steps: Vec<f64> = poses.windows(2).map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y)).collect();
        let mean = steps.iter().sum::<f64>() / steps.len() as f64;
        assert!((0.012..0.03).contains(&mean) && steps.iter().all(|&s| s < 0.05), "{mean}");
        assert!(poses.iter().all(|p| p.x.abs() < FLOOR_HALF_SIDE - 0.6 && p.y.abs() < FLOOR_HALF_SIDE - 0.6));
    }

    #[test]
    fn the_floor_is_the_same_whatever_part_is_tabulated() {
        let (small, large) = (Floor::new(3, 0.0025, 0.5), Floor::new(3, 0.0025, 1.5));
        for (x, y) in [(0.0, 0.0), (0.3, -0.41), (-0.49, 0.2)] {
            assert!((small.at(x, y) - large.at(x, y)).abs() < 1e-6, "({x}, {y})");
        }
        let values: Vec<f32> = (0..200).map(|i| large.at(-1.4 + 0.014 * i as f64, 0.7)).collect();
        let mean = values.iter().sum::<f32>() / 200.0;
        assert!((0.35..0.65).contains(&mean), "{mean}");
    }

    #[test]
    fn blank_patches_remove_the_contrast() {
        let patches = [BlankPatch { centre: (0.0, 0.0), radius: 0.5 }];
        assert!((contrast(&patches, 0.1, 0.0) - BLANK_CONTRAST).abs() < 1e-12);
        assert_eq!(contrast(&patches, 1.0, 0.0), 1.0);
    }

    #[test]
    fn crossings_follow_their_gaps() {
        for (gap, boxes) in [(CROSSING_GAP, false), (20..60, false), (5..6, true)] {
            let crossings = occluders(3000, 320, 240, boxes, gap.clone(), &mut ChaCha8Rng::seed_from_u64(4));
            for pair in crossings.windows(2) {
                let between = pair[1].start - (pair[0].start + pair[0].duration);
                assert!(gap.contains(&between), "a gap of {between} frames, not in {gap:?}");
            }
            // Crossings, each with its gap, fill the frames: n / (mean duration + mean gap), within 25 %.
            let duration = if boxes { 22.0 } else { 35.0 };
            let expected = 3000.0 / (duration + (gap.start + gap.end - 1) as f64 / 2.0);
            let count = crossings.len() as f64;
            assert!(
                (count - expected).abs() < 0.25 * expected,
                "{count} crossings with gaps {gap:?}, expected {expected}"
            );
        }
    }
}
