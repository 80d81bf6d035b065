//! TUM RGB-D style sequences (Sturm et al., IROS 2012): `rgb.txt`
//! (`timestamp path`), `groundtruth.txt` and an estimate file (`timestamp tx ty
//! tz qx qy qz qw`), `#` comments. Frames are associated with poses by nearest
//! timestamp as TUM's `associate.py` does (every pair within the maximum
//! difference is a candidate, the closest pairs are taken first, each
//! timestamp is used once), and each frame is labelled with the error of the
//! motion from the previous associated frame:
//!
//! - relative motions T_rel = T_{i−1}⁻¹ T_i of the estimate and of the ground truth;
//! - planar (p = 3): e = (Δx_est − Δx_gt, Δy_est − Δy_gt, wrap(Δψ_est − Δψ_gt)),
//!   the translation in the previous pose's frame and ψ the rotation about its z axis;
//! - full (p = 6): e = (t_est − t_gt, log(R_gtᵀ R_est)), the translation difference
//!   and the rotation vector of the rotation error.
//!
//! The frame of sample i is the later image, the one the motion ends at (Sec. V-A:
//! the latest image predicts the error).

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use dice_core::se2::wrap_angle;

use crate::FileError;
use crate::dataset::{check_relative_path, parse_finite};
use crate::{DataError, Dataset, Sample};

/// Which error a TUM sequence is labelled with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MotionError {
    /// (x, y, yaw), p = 3.
    Planar,
    /// (x, y, z, rotation vector), p = 6.
    Full,
}

/// How a TUM sequence is read.
#[derive(Clone, Debug)]
pub struct TumOptions {
    /// Largest timestamp difference for an association, seconds (TUM's default 0.02).
    pub max_difference: f64,
    /// Planar or full errors.
    pub motion: MotionError,
    /// The estimate file; `None` looks for `estimate.txt`, else the one `estimate*.txt`.
    pub estimate: Option<PathBuf>,
}

impl Default for TumOptions {
    fn default() -> Self {
        Self { max_difference: 0.02, motion: MotionError::Planar, estimate: None }
    }
}

/// A timestamped pose.
#[derive(Clone, Debug)]
pub struct StampedPose {
    /// Seconds.
    pub t: f64,
    /// The pose (world from body).
    pub pose: Isometry3<f64>,
}

/// The header line of a trajectory file.
pub const TRAJECTORY_HEADER: &str = "# timestamp tx ty tz qx qy qz qw\n";

/// One line of a trajectory file for a planar pose: (x, y) at z = 0 and the yaw
/// as a rotation about z, q = (0, 0, sin ψ/2, cos ψ/2).
pub fn planar_pose_line(t: f64, x: f64, y: f64, yaw: f64) -> String {
    let (s, c) = (yaw / 2.0).sin_cos();
    format!("{t:.6} {x:.9} {y:.9} 0 0 0 {s:.12} {c:.12}\n")
}

/// Lines that carry data: not blank, not `#` comments, with their 1-based numbers.
fn data_lines(path: &Path) -> Result<Vec<(u64, String)>, DataError> {
    let text = dice_core::read_regular_to_string(path)?;
    Ok(text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .map(|(i, l)| (i as u64 + 1, l.to_string()))
        .collect())
}

/// Reads `rgb.txt`: (line, timestamp, relative path).
pub fn read_frame_list(path: &Path) -> Result<Vec<(u64, f64, PathBuf)>, DataError> {
    data_lines(path)?
        .into_iter()
        .map(|(line, text)| {
            let err = |message: String| DataError::from(FileError::Line { path: path.to_path_buf(), line, message });
            let mut fields = text.split_whitespace();
            let (Some(t), Some(p), None) = (fields.next(), fields.next(), fields.next()) else {
                return Err(err(format!("expected `timestamp path`, found `{}`", text.trim())));
            };
            Ok((line, parse_finite(t, "timestamp").map_err(err)?, check_relative_path(p).map_err(err)?))
        })
        .collect()
}

/// Reads a trajectory file (`timestamp tx ty tz qx qy qz qw`).
pub fn read_trajectory(path: &Path) -> Result<Vec<StampedPose>, DataError> {
    data_lines(path)?
        .into_iter()
        .map(|(line, text)| {
            let err = |message: String| DataError::from(FileError::Line { path: path.to_path_buf(), line, message });
            let fields: Vec<&str> = text.split_whitespace().collect();
            if fields.len() != 8 {
                return Err(err(format!("expected 8 fields `timestamp tx ty tz qx qy qz qw`, found {}", fields.len())));
            }
            let names = ["timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"];
            let v = fields
                .iter()
                .zip(names)
                .map(|(f, n)| parse_finite(f, n))
                .collect::<Result<Vec<_>, _>>()
                .map_err(err)?;
            let q = Quaternion::new(v[7], v[4], v[5], v[6]);
            if q.norm() < 1e-6 {
                return Err(err("the quaternion is zero".into()));
            }
            let pose = Isometry3::from_parts(Translation3::new(v[1], v[2], v[3]), UnitQuaternion::from_quaternion(q));
            Ok(StampedPose { t: v[0], pose })
        })
        .collect()
}

/// Pairs (i, j) of `a[i]` and `b[j]` within `max_difference`, closest first and each
/// index used once, as TUM's `associate.py`; returned sorted by `i`.
pub fn associate(a: &[f64], b: &[f64], max_difference: f64) -> Vec<(usize, usize)> {
    let mut order_b: Vec<usize> = (0..b.len()).collect();
    order_b.sort_by(|&x, &y| b[x].total_cmp(&b[y]));
    let sorted_b: Vec<f64> = order_b.iter().map(|&j| b[j]).collect();
    let mut candidates = Vec::new();
    for (i, &ta) in a.iter().enumerate() {
        let start = sorted_b.partition_point(|&tb| tb < ta - max_difference);
        for k in start..sorted_b.len() {
            let d = (sorted_b[k] - ta).abs();
            if sorted_b[k] > ta + max_difference {
                break;
            }
            if d < max_difference {
                candidates.push((d, i, order_b[k]));
            }
        }
    }
    candidates.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let (mut used_a, mut used_b) = (vec![false; a.len()], vec![false; b.len()]);
    let mut pairs = Vec::new();
    for (_, i, j) in candidates {
        if !used_a[i] && !used_b[j] {
            used_a[i] = true;
            used_b[j] = true;
            pairs.push((i, j));
        }
    }
    pairs.sort_unstable();
    pairs
}

/// The error of the estimated relative motion against the true one (see the module docs).
pub fn relative_motion_error(
    est_prev: &Isometry3<f64>,
    est: &Isometry3<f64>,
    gt_prev: &Isometry3<f64>,
    gt: &Isometry3<f64>,
    motion: MotionError,
) -> Vec<f64> {
    let rel_e = est_prev.inverse() * est;
    let rel_g = gt_prev.inverse() * gt;
    let (te, tg) = (rel_e.translation.vector, rel_g.translation.vector);
    match motion {
        MotionError::Planar => {
            let yaw = |q: &UnitQuaternion<f64>| {
                let m = q.to_rotation_matrix();
                m[(1, 0)].atan2(m[(0, 0)])
            };
            vec![te.x - tg.x, te.y - tg.y, wrap_angle(yaw(&rel_e.rotation) - yaw(&rel_g.rotation))]
        }
        MotionError::Full => {
            let dr: Vector3<f64> = (rel_g.rotation.inverse() * rel_e.rotation).scaled_axis();
            let dt = te - tg;
            vec![dt.x, dt.y, dt.z, dr.x, dr.y, dr.z]
        }
    }
}

/// Finds the estimate file of a sequence directory.
fn find_estimate(dir: &Path) -> Result<PathBuf, FileError> {
    let plain = dir.join("estimate.txt");
    if plain.exists() {
        return Ok(plain);
    }
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| FileError::Io(dir.to_path_buf(), e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let n = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            n.starts_with("estimate") && n.ends_with(".txt")
        })
        .collect();
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => {
            Err(FileError::File(dir.to_path_buf(), "no estimate.txt (the estimated trajectory) in the sequence".into()))
        }
        _ => {
            Err(FileError::File(dir.to_path_buf(), format!("several estimate*.txt files ({}); name one", found.len())))
        }
    }
}

/// A sequence's frames associated with both trajectories.
struct Associated {
    rgb_path: PathBuf,
    est_path: PathBuf,
    frames: Vec<(u64, f64, PathBuf)>,
    gt: Vec<StampedPose>,
    est: Vec<StampedPose>,
    /// (frame, ground-truth pose, estimated pose) indices, in frame order.
    matched: Vec<(usize, usize, usize)>,
}

fn associate_sequence(dir: &Path, options: &TumOptions) -> Result<Associated, DataError> {
    let rgb_path = dir.join("rgb.txt");
    let frames = read_frame_list(&rgb_path)?;
    let gt = read_trajectory(&dir.join("groundtruth.txt"))?;
    let est_path = match &options.estimate {
        Some(p) => p.clone(),
        None => find_estimate(dir)?,
    };
    let est = read_trajectory(&est_path)?;
    let ft: Vec<f64> = frames.iter().map(|f| f.1).collect();
    let to_gt: std::collections::HashMap<usize, usize> =
        associate(&ft, &gt.iter().map(|p| p.t).collect::<Vec<_>>(), options.max_difference).into_iter().collect();
    let to_est: std::collections::HashMap<usize, usize> =
        associate(&ft, &est.iter().map(|p| p.t).collect::<Vec<_>>(), options.max_difference).into_iter().collect();
    let matched: Vec<(usize, usize, usize)> =
        (0..frames.len()).filter_map(|i| Some((i, *to_gt.get(&i)?, *to_est.get(&i)?))).collect();
    if matched.len() < 2 {
        return Err(FileError::File(
            rgb_path,
            format!(
                "fewer than two frames associate with both groundtruth.txt and {} within {} s",
                est_path.display(),
                options.max_difference
            ),
        )
        .into());
    }
    Ok(Associated { rgb_path, est_path, frames, gt, est, matched })
}

/// Reads a TUM-style sequence directory into a labelled dataset.
pub fn read_sequence(dir: &Path, options: &TumOptions) -> Result<Dataset, DataError> {
    Ok(sequence_dataset(dir, &associate_sequence(dir, options)?, options.motion))
}

fn sequence_dataset(dir: &Path, a: &Associated, motion: MotionError) -> Dataset {
    let samples: Vec<Sample> = a
        .matched
        .windows(2)
        .map(|w| {
            let (i0, g0, e0) = w[0];
            let (i, g1, e1) = w[1];
            Sample {
                frame: a.frames[i].2.clone(),
                previous: Some(a.frames[i0].2.clone()),
                error: relative_motion_error(&a.est[e0].pose, &a.est[e1].pose, &a.gt[g0].pose, &a.gt[g1].pose, motion),
                timestamp: Some(a.frames[i].1),
                true_cov: None,
                position: Some((a.gt[g1].pose.translation.x, a.gt[g1].pose.translation.y)),
                line: a.frames[i].0,
            }
        })
        .collect();
    let p = match motion {
        MotionError::Planar => 3,
        MotionError::Full => 6,
    };
    Dataset { root: dir.to_path_buf(), source: a.rgb_path.clone(), p, samples }
}

/// A sequence read for the loop-closure experiment: the planar data set (sample
/// i is the motion from associated frame i to frame i + 1, labelled with its
/// frame i + 1) and, for every associated frame, its timestamp and its true and
/// estimated planar poses (x, y, yaw about z).
#[derive(Clone, Debug)]
pub struct PlanarTrack {
    /// The labelled motions, as [`read_sequence`] reads them with planar errors.
    pub data: Dataset,
    /// The estimate file read.
    pub estimate_path: PathBuf,
    /// Timestamps of the associated frames, seconds.
    pub timestamps: Vec<f64>,
    /// Ground-truth poses of the associated frames.
    pub truth: Vec<[f64; 3]>,
    /// Estimated poses of the associated frames.
    pub estimate: Vec<[f64; 3]>,
}

/// Reads a TUM-style sequence as a [`PlanarTrack`].
pub fn read_planar_track(dir: &Path, options: &TumOptions) -> Result<PlanarTrack, DataError> {
    let a = associate_sequence(dir, options)?;
    let planar = |p: &Isometry3<f64>| {
        let m = p.rotation.to_rotation_matrix();
        [p.translation.x, p.translation.y, m[(1, 0)].atan2(m[(0, 0)])]
    };
    Ok(PlanarTrack {
        data: sequence_dataset(dir, &a, MotionError::Planar),
        timestamps: a.matched.iter().map(|&(i, _, _)| a.frames[i].1).collect(),
        truth: a.matched.iter().map(|&(_, g, _)| planar(&a.gt[g].pose)).collect(),
        estimate: a.matched.iter().map(|&(_, _, e)| planar(&a.est[e].pose)).collect(),
        estimate_path: a.est_path.clone(),
    })
}
