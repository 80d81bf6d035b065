//! TUM association and relative-motion errors against hand-computed cases and
//! against the real TUM slice in `data-fixtures/tum-fr1-xyz-37`.

use std::path::PathBuf;

use dice_data::tum::{
    CameraMount, GroundFrame, MotionError, PlanarFrames, ReadOptions, associate, planar_motion, read_frame_list,
    read_planar_track, read_sequence, read_trajectory, relative_motion_error,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

fn slice() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data-fixtures/tum-fr1-xyz-37")
}

fn planar(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(x, y, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.0, yaw))
}

#[test]
fn association_is_strict_closest_first_and_one_to_one() {
    // 0.98 is exactly 0.02 away from 1.0: not within the (strict) limit.
    assert_eq!(associate(&[0.0, 1.0, 2.0], &[0.01, 0.98, 1.015, 3.0], 0.02), vec![(0, 0), (1, 2)]);
    // Both a's want b0; the closer one (a1, 0.004 away) gets it.
    assert_eq!(associate(&[0.0, 0.01], &[0.006], 0.02), vec![(1, 0)]);
    // Unsorted input works the same.
    assert_eq!(associate(&[2.0, 1.0], &[1.001, 2.002], 0.02), vec![(0, 1), (1, 0)]);
}

#[test]
fn planar_error_by_hand() {
    // Estimated motion: 1 m forward, yaw 0.1; true motion: (0.9, 0.05), yaw 0.08.
    // The error is (0.1, −0.05, 0.02), whatever the previous pose is.
    for prev in [planar(0.0, 0.0, 0.0), planar(5.0, -3.0, std::f64::consts::FRAC_PI_2)] {
        let est = prev * planar(1.0, 0.0, 0.1);
        let gt = prev * planar(0.9, 0.05, 0.08);
        let e = relative_motion_error(
            &prev,
            &est,
            &prev,
            &gt,
            MotionError::Planar,
            &PlanarFrames::Camera(CameraMount::Down),
        );
        for (got, want) in e.iter().zip([0.1, -0.05, 0.02]) {
            assert!((got - want).abs() < 1e-12, "{e:?}");
        }
    }
    // Yaw errors wrap: 3.1 − (−3.1) is −0.0832, not 6.2.
    let id = planar(0.0, 0.0, 0.0);
    let (est, gt) = (planar(0.0, 0.0, 3.1), planar(0.0, 0.0, -3.1));
    let e = relative_motion_error(&id, &est, &id, &gt, MotionError::Planar, &PlanarFrames::Camera(CameraMount::Down));
    assert!((e[2] - (6.2 - std::f64::consts::TAU)).abs() < 1e-12, "{e:?}");
}

/// The pose of an optical camera (x right, y down, z forward) on a robot at ground
/// pose (x, y, yaw), `height` above the floor: world from camera is
/// [Rz(yaw) · C, (x, y, height)], C's columns the camera axes in ground axes.
fn forward_camera(x: f64, y: f64, yaw: f64, height: f64) -> Isometry3<f64> {
    let c = nalgebra::Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    let r = nalgebra::Rotation3::from_euler_angles(0.0, 0.0, yaw) * nalgebra::Rotation3::from_matrix_unchecked(c);
    Isometry3::from_parts(Translation3::new(x, y, height), UnitQuaternion::from_rotation_matrix(&r))
}

#[test]
fn forward_camera_planar_error_by_hand() {
    // The robot drives 1 m forward turning 0.1 rad, measured as (0.9, 0.05) turning 0.08: the
    // error is (0.1, −0.05, 0.02) in the robot's ground axes, wherever it starts.
    for (x, y, yaw) in [(0.0, 0.0, 0.0), (5.0, -3.0, std::f64::consts::FRAC_PI_2), (1.0, 2.0, -2.5)] {
        let ground = |dx: f64, dy: f64, dyaw: f64| {
            let (s, c) = yaw.sin_cos();
            forward_camera(x + c * dx - s * dy, y + s * dx + c * dy, yaw + dyaw, 0.4)
        };
        let prev = ground(0.0, 0.0, 0.0);
        let (est, gt) = (ground(1.0, 0.0, 0.1), ground(0.9, 0.05, 0.08));
        let level = GroundFrame::at(&prev, &Vector3::z(), CameraMount::Forward).unwrap();
        let frames = PlanarFrames::Level { truth: level, estimate: level };
        let e = relative_motion_error(&prev, &est, &prev, &gt, MotionError::Planar, &frames);
        for (got, want) in e.iter().zip([0.1, -0.05, 0.02]) {
            assert!((got - want).abs() < 1e-12, "{e:?}");
        }
        // Read as a downward camera, the forward error lies along the camera's z, which is
        // dropped; the leftward −0.05 shows on the camera's x (right) as +0.05, the turn not at all.
        let down = relative_motion_error(
            &prev,
            &est,
            &prev,
            &gt,
            MotionError::Planar,
            &PlanarFrames::Camera(CameraMount::Down),
        );
        for (got, want) in down.iter().zip([0.05, 0.0, 0.0]) {
            assert!((got - want).abs() < 1e-12, "{down:?}");
        }
    }
}

#[test]
fn full_error_by_hand() {
    let id = Isometry3::identity();
    let est = Isometry3::from_parts(
        Translation3::new(0.1, 0.2, 0.3),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.03, 0.0, 0.0)),
    );
    let gt = Isometry3::from_parts(Translation3::new(0.1, 0.25, 0.3), UnitQuaternion::identity());
    let e = relative_motion_error(&id, &est, &id, &gt, MotionError::Full, &PlanarFrames::Camera(CameraMount::Forward));
    for (got, want) in e.iter().zip([0.0, -0.05, 0.0, 0.03, 0.0, 0.0]) {
        assert!((got - want).abs() < 1e-12, "{e:?}");
    }
}

/// Rotation matrix of a unit quaternion (x, y, z, w), written out by hand.
fn rot(q: [f64; 4]) -> [[f64; 3]; 3] {
    let [x, y, z, w] = q;
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
        [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
        [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
    ]
}

fn unit_quaternion(v: &[f64]) -> [f64; 4] {
    let n = (v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]).sqrt();
    [v[3] / n, v[4] / n, v[5] / n, v[6] / n]
}

/// The planar pose (x, y, ψ) of a forward-looking optical camera's pose `[tx ty tz qx qy qz
/// qw]` in the level plane normal to `up` of the trajectory that starts at `first`, by
/// dense sums: the plane's x axis is the first camera's forward axis R₀ (0, 0, 1) with its
/// part along `up` removed, y = up × x; the pose's position is projected on x and y, its
/// heading is that of its forward axis R (0, 0, 1).
fn level_pose(first: &[f64], up: [f64; 3], pose: &[f64]) -> [f64; 3] {
    let (r0, r) = (rot(unit_quaternion(first)), rot(unit_quaternion(pose)));
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let f0 = [r0[0][2], r0[1][2], r0[2][2]];
    let along = dot(up, f0);
    let x = [f0[0] - along * up[0], f0[1] - along * up[1], f0[2] - along * up[2]];
    let n = dot(x, x).sqrt();
    let x = [x[0] / n, x[1] / n, x[2] / n];
    let y = [up[1] * x[2] - up[2] * x[1], up[2] * x[0] - up[0] * x[2], up[0] * x[1] - up[1] * x[0]];
    let d = [pose[0] - first[0], pose[1] - first[1], pose[2] - first[2]];
    let f = [r[0][2], r[1][2], r[2][2]];
    [dot(x, d), dot(y, d), dot(y, f).atan2(dot(x, f))]
}

/// The SE(2) motion from planar pose a to planar pose b, in a's axes.
fn rel_planar(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    let (s, c) = a[2].sin_cos();
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    [c * dx + s * dy, -s * dx + c * dy, b[2] - a[2]]
}

fn numbers(line: &str) -> Vec<f64> {
    line.split_whitespace().map(|f| f.parse().unwrap()).collect()
}

#[test]
fn real_slice_associates_and_its_errors_match_an_independent_computation() {
    let dir = slice();
    let frames = read_frame_list(&dir.join("rgb.txt")).unwrap();
    assert_eq!(frames.len(), 37);
    let data = read_sequence(&dir, &ReadOptions::default()).unwrap();
    assert_eq!(data.p, 3);

    // Brute-force association, as associate.py: all pairs under 0.02 s, closest first.
    let load = |name: &str| -> Vec<Vec<f64>> {
        std::fs::read_to_string(dir.join(name))
            .unwrap()
            .lines()
            .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
            .map(numbers)
            .collect()
    };
    let (gt, est) = (load("groundtruth.txt"), load("estimate-rgbdslam.txt"));
    let brute = |other: &[Vec<f64>]| -> Vec<Option<usize>> {
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (i, f) in frames.iter().enumerate() {
            for (j, o) in other.iter().enumerate() {
                let d = (f.1 - o[0]).abs();
                if d < 0.02 {
                    pairs.push((d, i, j));
                }
            }
        }
        pairs.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let mut out = vec![None; frames.len()];
        let mut used = vec![false; other.len()];
        for (_, i, j) in pairs {
            if out[i].is_none() && !used[j] {
                out[i] = Some(j);
                used[j] = true;
            }
        }
        out
    };
    let (ag, ae) = (brute(&gt), brute(&est));
    let matched: Vec<usize> = (0..frames.len()).filter(|&i| ag[i].is_some() && ae[i].is_some()).collect();
    assert!(matched.len() >= 30, "only {} frames associate", matched.len());
    assert_eq!(data.len(), matched.len() - 1);

    for (s, w) in data.samples.iter().zip(matched.windows(2)) {
        let (i0, i1) = (w[0], w[1]);
        assert_eq!(s.frame, frames[i1].2);
        // TUM's world z is up; the estimate's up is R_e0 R_g0ᵀ z (columns of R_g0ᵀ z: R_g0's third row).
        let (e0, g0) = (&est[ae[matched[0]].unwrap()][1..], &gt[ag[matched[0]].unwrap()][1..]);
        let (re0, rg0) = (rot(unit_quaternion(e0)), rot(unit_quaternion(g0)));
        let carried: [f64; 3] = std::array::from_fn(|i| (0..3).map(|k| re0[i][k] * rg0[2][k]).sum());
        let re = rel_planar(
            level_pose(e0, carried, &est[ae[i0].unwrap()][1..]),
            level_pose(e0, carried, &est[ae[i1].unwrap()][1..]),
        );
        let rg = rel_planar(
            level_pose(g0, [0.0, 0.0, 1.0], &gt[ag[i0].unwrap()][1..]),
            level_pose(g0, [0.0, 0.0, 1.0], &gt[ag[i1].unwrap()][1..]),
        );
        let wrap = |a: f64| (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        let want = [re[0] - rg[0], re[1] - rg[1], wrap(re[2] - rg[2])];
        for (got, want) in s.error.iter().zip(want) {
            assert!((got - want).abs() < 1e-9, "frame {}: {:?} vs {want}", s.frame.display(), s.error);
        }
        // A good SLAM system on fr1/xyz: frame-to-frame errors of centimetres and a few degrees at most.
        assert!(s.error[0].abs() < 0.05 && s.error[1].abs() < 0.05 && s.error[2].abs() < 0.1, "{:?}", s.error);
    }
    let full = read_sequence(&dir, &ReadOptions { motion: MotionError::Full, ..Default::default() }).unwrap();
    assert_eq!(full.p, 6);
    assert_eq!(full.len(), data.len());
}

/// A copy of the real slice whose rgb.txt is `rgb`'s lines (frames hard-linked).
fn slice_with_rgb(rgb: impl FnOnce(Vec<String>) -> Vec<String>) -> tempfile::TempDir {
    let tmp = tempfile::tempdir().unwrap();
    for name in ["groundtruth.txt", "estimate-rgbdslam.txt"] {
        std::fs::copy(slice().join(name), tmp.path().join(name)).unwrap();
    }
    let lines = std::fs::read_to_string(slice().join("rgb.txt")).unwrap().lines().map(String::from).collect();
    std::fs::write(tmp.path().join("rgb.txt"), rgb(lines).join("\n") + "\n").unwrap();
    tmp
}

#[test]
fn a_forward_camera_on_the_real_slice_moves_as_a_hand_held_one() {
    // fr1/xyz: a hand-held Kinect moved slowly along its axes; the slice keeps one frame in
    // a few, so the truth's planar steps are millimetres to centimetres (22 mm at most)
    // and at most a degree or so (0.023 rad), and the ground-frame path stays within 0.4 m (0.37 m
    // forward, along the view, the motion a downward reading would drop).
    let track = read_planar_track(&slice(), &ReadOptions::default()).unwrap();
    assert_eq!(track.mount, CameraMount::Forward, "a TUM sequence without the mark is a forward camera");
    let steps: Vec<[f64; 3]> = track.truth.windows(2).map(|w| dice_core::se2::relative(&w[0], &w[1])).collect();
    let longest = steps.iter().map(|s| s[0].hypot(s[1])).fold(0.0, f64::max);
    let turn = steps.iter().map(|s| s[2].abs()).fold(0.0, f64::max);
    assert!((0.005..0.05).contains(&longest) && turn < 0.05, "longest step {longest} m, largest turn {turn} rad");
    assert!(track.truth.iter().all(|p| p[0].hypot(p[1]) < 0.4), "{:?}", track.truth);
}

#[test]
fn a_shuffled_rgb_txt_gives_the_sorted_ones_labels() {
    let sorted = read_sequence(&slice(), &ReadOptions::default()).unwrap();
    let shuffled = slice_with_rgb(|mut lines| {
        let (comments, mut data): (Vec<String>, Vec<String>) = lines.drain(..).partition(|l| l.starts_with('#'));
        // A fixed permutation: every 7th line first, then the rest reversed.
        data.reverse();
        data.rotate_left(7);
        comments.into_iter().chain(data).collect()
    });
    let read = read_sequence(shuffled.path(), &ReadOptions::default()).unwrap();
    assert_eq!(read.len(), sorted.len());
    for (a, b) in read.samples.iter().zip(&sorted.samples) {
        assert_eq!((&a.frame, &a.previous, a.timestamp, &a.error), (&b.frame, &b.previous, b.timestamp, &b.error));
    }
}

#[test]
fn the_down_marker_and_the_flag_choose_the_mounting() {
    let marked = slice_with_rgb(|mut lines| {
        lines.insert(0, CameraMount::DOWN_MARKER.to_string());
        lines
    });
    let read = |dir: &std::path::Path, mount| read_sequence(dir, &ReadOptions { mount, ..Default::default() }).unwrap();
    let errors = |d: &dice_data::Dataset| d.samples.iter().map(|s| s.error.clone()).collect::<Vec<_>>();
    let down = errors(&read(&slice(), Some(CameraMount::Down)));
    let forward = errors(&read(&slice(), Some(CameraMount::Forward)));
    assert_ne!(down, forward);
    assert_eq!(errors(&read(marked.path(), None)), down, "the mark reads as a downward camera");
    assert_eq!(errors(&read(marked.path(), Some(CameraMount::Forward))), forward, "the flag wins");
}

#[test]
fn a_pose_whose_motion_error_leaves_f64s_range_is_refused_by_the_frames_line() {
    let tmp = slice_with_rgb(|lines| lines);
    let truth = std::fs::read_to_string(slice().join("groundtruth.txt")).unwrap();
    // The truth 1e300 m east for a tenth of a second amid the frames (a constant offset
    // over the whole track would cancel in every motion).
    let edited: Vec<String> = truth
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let mut f: Vec<String> = l.split_whitespace().map(String::from).collect();
            if (1305031102.5..1305031102.6).contains(&f[0].parse::<f64>().unwrap()) {
                f[1] = "1e300".into();
            }
            f.join(" ")
        })
        .collect();
    std::fs::write(tmp.path().join("groundtruth.txt"), edited.join("\n") + "\n").unwrap();
    let err = read_sequence(tmp.path(), &ReadOptions::default()).unwrap_err().to_string();
    assert!(err.contains("rgb.txt: line") && err.contains("are not plausible"), "{err}");
}

#[test]
fn a_camera_mount_mark_dice_does_not_know_or_a_second_one_is_refused_by_line() {
    for (marks, want) in [
        (vec!["# camera-mount: sideways"], "line 1: `# camera-mount: sideways`"),
        (vec!["# Camera-Mount: Down"], "line 1: `# Camera-Mount: Down`"),
        (vec!["#camera-mount:down"], "line 1"),
        (vec!["# camera-mount: down # x"], "line 1"),
        (vec![CameraMount::DOWN_MARKER, "# camera-mount: forward"], "line 2: a second camera-mount mark"),
    ] {
        let dir = slice_with_rgb(|mut lines| {
            for (i, m) in marks.iter().enumerate() {
                lines.insert(i, m.to_string());
            }
            lines
        });
        let err = read_sequence(dir.path(), &ReadOptions::default()).unwrap_err().to_string();
        assert!(err.contains("rgb.txt") && err.contains(want), "{marks:?}: {err}");
    }
    let forward = slice_with_rgb(|mut lines| {
        lines.insert(0, "# camera-mount: forward".to_string());
        lines
    });
    let read = read_sequence(forward.path(), &ReadOptions::default()).unwrap();
    assert_eq!(read.mount, Some(CameraMount::Forward));
}

/// A forward camera driven once round a circle of 1 m radius in `n` steps, pitched and
/// rolled by `tilt(k)` = (pitch, roll) at step k: world from camera is
/// [Rz(heading) · Ry(pitch) · Rx(roll) · C], C the optical camera's axes in ground axes.
fn tilted_circle(n: usize, tilt: impl Fn(usize) -> (f64, f64)) -> Vec<Isometry3<f64>> {
    let c = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
    ));
    (0..=n)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            let (pitch, roll) = tilt(k);
            let r = nalgebra::Rotation3::from_euler_angles(0.0, 0.0, a + std::f64::consts::FRAC_PI_2)
                * nalgebra::Rotation3::from_euler_angles(0.0, pitch, 0.0)
                * nalgebra::Rotation3::from_euler_angles(roll, 0.0, 0.0)
                * c;
            Isometry3::from_parts(Translation3::new(a.cos(), a.sin(), 0.3), UnitQuaternion::from_rotation_matrix(&r))
        })
        .collect()
}

/// A TUM sequence of `truth` with the estimate `estimate`, frames at 10 Hz.
fn write_sequence(dir: &std::path::Path, truth: &[Isometry3<f64>], estimate: &[Isometry3<f64>]) {
    let lines = |poses: &[Isometry3<f64>]| -> String {
        poses.iter().enumerate().map(|(k, p)| dice_data::tum::pose_line(k as f64 * 0.1, p)).collect()
    };
    std::fs::write(dir.join("groundtruth.txt"), lines(truth)).unwrap();
    std::fs::write(dir.join("estimate.txt"), lines(estimate)).unwrap();
    let rgb: String = (0..truth.len()).map(|k| format!("{:.6} rgb/{k}.png\n", k as f64 * 0.1)).collect();
    std::fs::write(dir.join("rgb.txt"), rgb).unwrap();
}

#[test]
fn exact_odometry_of_a_pitched_or_rolling_camera_has_zero_labels_and_closes_its_loop() {
    // Taking each motion in the earlier camera's tilted axes gave this loop millimetres of
    // dead-reckoned drift (2.6 mm mean at a constant pitch of 0.1 rad) from labels of ~1e-5.
    let constant: fn(usize) -> (f64, f64) = |_| (0.1, 0.0);
    let oscillating: fn(usize) -> (f64, f64) = |k| (0.1 * (0.3 * k as f64).sin(), 0.08 * (0.7 * k as f64).cos());
    let tilts = [("a constant pitch", constant), ("an oscillating pitch and roll", oscillating)];
    // The estimate the truth itself, and as a VO writes it, in the frame of its own first
    // pose (then the files' rounding to 1e-9 m, differently in each frame, is all there is).
    let same: fn(&[Isometry3<f64>]) -> Vec<Isometry3<f64>> = |truth| truth.to_vec();
    let own: fn(&[Isometry3<f64>]) -> Vec<Isometry3<f64>> =
        |truth| truth.iter().map(|p| truth[0].inverse() * p).collect();
    for ((what, tilt), (frame, estimate, tolerance)) in
        tilts.into_iter().flat_map(|t| [(t, ("the truth's world", same, 1e-9)), (t, ("its own", own, 1e-8))])
    {
        let truth = tilted_circle(60, tilt);
        let tmp = tempfile::tempdir().unwrap();
        write_sequence(tmp.path(), &truth, &estimate(&truth));
        let what = format!("{what}, the estimate in {frame} frame");
        let data = read_sequence(tmp.path(), &ReadOptions::default()).unwrap();
        assert_eq!(data.len(), 60);
        let largest = data.samples.iter().flat_map(|s| s.error.iter()).fold(0.0_f64, |m, e| m.max(e.abs()));
        assert!(largest < tolerance, "{what}: a label of {largest}");
        let track = read_planar_track(tmp.path(), &ReadOptions::default()).unwrap();
        let gap = track
            .truth
            .iter()
            .zip(&track.estimate)
            .map(|(t, e)| (t[0] - e[0]).hypot(t[1] - e[1]).max(dice_core::se2::wrap_angle(t[2] - e[2]).abs()))
            .fold(0.0_f64, f64::max);
        assert!(gap < tolerance, "{what}: the chained estimate is {gap} from the truth");
        // The rule before the level planes: the truth as each pose's motion from the first in
        // the first camera's tilted axes, the estimate chained from motions in each earlier
        // camera's axes. Exact odometry then drifts by millimetres.
        let steps: Vec<[f64; 3]> =
            truth.windows(2).map(|w| planar_motion(&w[0], &w[1], CameraMount::Forward)).collect();
        let chained = dice_core::se2::dead_reckon(&[0.0; 3], &steps);
        let old_gap = truth
            .iter()
            .zip(&chained)
            .map(|(p, c)| {
                let t = planar_motion(&truth[0], p, CameraMount::Forward);
                (t[0] - c[0]).hypot(t[1] - c[1])
            })
            .fold(0.0_f64, f64::max);
        assert!(old_gap > 1e-3, "{what}: the old rule drifts by {old_gap} m");
        // The truth's planar track is the level circle itself: the start faces along the
        // world's +y, so the circle's centre, 1 m to the world's −x, is 1 m to the left.
        for p in &track.truth {
            assert!((p[0].hypot(p[1] - 1.0) - 1.0).abs() < 1e-9, "{what}: {p:?} is off the circle");
        }
    }
}

#[test]
fn malformed_trajectory_lines_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("groundtruth.txt");
    std::fs::write(&path, "# c\n1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n").unwrap();
    let msg = read_trajectory(&path).unwrap_err().to_string();
    assert!(msg.contains("groundtruth.txt: line 3: expected 8 fields"), "{msg}");
    std::fs::write(&path, "1.0 0 0 x 0 0 0 1\n").unwrap();
    assert!(read_trajectory(&path).unwrap_err().to_string().contains("line 1: tz: expected a number"));
}

#[test]
fn repeated_or_unordered_stamps_and_non_unit_quaternions_are_refused_by_line() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    std::fs::create_dir(&dir).unwrap();
    let trajectory = dir.join("estimate.txt");
    let lines = ["1.0 0 0 0 0 0 0 1", "1.1 0 0 0 0 0 0 1", "1.1 1 0 0 0 0 0 1"];
    std::fs::write(&trajectory, lines.join("\n")).unwrap();
    let err = read_trajectory(&trajectory).unwrap_err().to_string();
    assert!(err.contains("estimate.txt: line 3") && err.contains("timestamp 1.1 repeats line 2's"), "{err}");
    std::fs::write(&trajectory, ["1.0 0 0 0 0 0 0 1", "0.9 0 0 0 0 0 0 1"].join("\n")).unwrap();
    let err = read_trajectory(&trajectory).unwrap_err().to_string();
    assert!(err.contains("estimate.txt: line 2") && err.contains("is before line 1's"), "{err}");
    // A quaternion of norm 2 was normalised and read as a rotation; 1e-4 off is rounding.
    std::fs::write(&trajectory, ["1.0 0 0 0 0 0 0 1.0001", "2.0 0 0 0 0 0 0 2"].join("\n")).unwrap();
    let err = read_trajectory(&trajectory).unwrap_err().to_string();
    assert!(err.contains("estimate.txt: line 2") && err.contains("has norm 2.000000, not 1"), "{err}");
    // A frame list may come unsorted (it is sorted by time), but not with a time twice.
    let rgb = dir.join("rgb.txt");
    std::fs::write(&rgb, "2.0 rgb/b.png\n1.0 rgb/a.png\n2.0 rgb/c.png\n").unwrap();
    let err = read_frame_list(&rgb).unwrap_err().to_string();
    assert!(err.contains("rgb.txt: line 3") && err.contains("repeats line 1's"), "{err}");
    std::fs::write(&rgb, "2.0 rgb/b.png\n1.0 rgb/a.png\n").unwrap();
    assert_eq!(read_frame_list(&rgb).unwrap().len(), 2);
}
