//! TUM RGB-D style sequences (Sturm et al., IROS 2012): `rgb.txt`
//! (`timestamp path`), `groundtruth.txt` and an estimate file (`timestamp tx ty
//! tz qx qy qz qw`), `#` comments. Frames are sorted by time, then associated
//! with poses by nearest timestamp as TUM's `associate.py` does (every pair
//! within the maximum difference is a candidate, the closest pairs are taken
//! first, each timestamp is used once), and each frame is labelled with the
//! error of the motion from the previous associated frame:
//!
//! - planar (p = 3): the estimate's planar motion minus the truth's, yaw wrapped,
//!   e = (Δx_est − Δx_gt, Δy_est − Δy_gt, wrap(Δψ_est − Δψ_gt)), with the camera's
//!   mounting ([`CameraMount`], matrix M from camera to ground axes: forward, left,
//!   up). A forward camera's planar motion a → b (world from camera, R, t) is taken
//!   in a level plane ([`GroundFrame`]): the truth's plane is normal to its world's
//!   up direction u as the format defines it ([`Recording::up`]), the estimate's to
//!   the same direction carried into its world by the first pose's true attitude,
//!   u_est = R_est,0 R_gt,0ᵀ u; x̄ is the first pose's forward axis f_0 = R_0 Mᵀ x̂
//!   made normal to u and ȳ = u × x̄; a pose's planar pose is
//!   P = (x̄·(t − t_0), ȳ·(t − t_0), atan2(ȳ·f, x̄·f)), f = R Mᵀ x̂ its forward axis,
//!   and the motion is the SE(2) one, P_a⁻¹ P_b. Because SE(2) motions chain, the
//!   estimate chained from its motions lands on its projected poses, and a pitched
//!   or rolling camera's exact odometry has zero labels and closes its loop exactly
//!   (taking each motion in the earlier camera's own tilted axes would not). A
//!   downward camera's motion is taken in the earlier camera's axes: (Δx, Δy) the
//!   first two components of M R_aᵀ (t_b − t_a), and Δψ = atan2(G₁₀, G₀₀) with
//!   G = M R_aᵀ R_b Mᵀ (the simulator's camera is level by construction);
//! - full (p = 6): with T_rel = T_{i−1}⁻¹ T_i of each trajectory,
//!   e = (t_est − t_gt, log(R_gtᵀ R_est)), the translation difference and the
//!   rotation vector of the rotation error, in the camera's own axes.
//!
//! The frame of sample i is the later image, the one the motion ends at (Sec. V-A:
//! the latest image predicts the error).

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Quaternion, Translation3, UnitQuaternion, Vector3};

use dice_core::se2::{relative, wrap_angle};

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

/// How the camera sits on a ground robot, which says what its planar motion is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraMount {
    /// An optical camera (x right, y down, z forward) looking ahead: the ground
    /// axes are forward = z, left = −x, up = −y. The TUM, KITTI and EuRoC convention.
    Forward,
    /// A camera looking down at the floor: the ground axes are the camera's own
    /// x, y, z (the simulator's camera, `dice simulate vo`).
    Down,
}

impl CameraMount {
    /// The marker `dice simulate vo` writes in rgb.txt's comments for a downward camera.
    pub const DOWN_MARKER: &'static str = "# camera-mount: down";

    /// M, the rotation from camera axes to ground axes (forward, left, up): its rows
    /// are the ground axes in camera coordinates.
    pub fn ground_from_camera(self) -> Matrix3<f64> {
        match self {
            CameraMount::Forward => Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0),
            CameraMount::Down => Matrix3::identity(),
        }
    }
}

/// How a data set is read: a sequence's association and labels, and the part of
/// any data set that is used.
#[derive(Clone, Debug)]
pub struct ReadOptions {
    /// Largest timestamp difference for an association, seconds (TUM's default 0.02).
    pub max_difference: f64,
    /// Planar or full errors.
    pub motion: MotionError,
    /// The estimate file; `None` looks for `estimate.txt`, else the one `estimate*.txt`.
    pub estimate: Option<PathBuf>,
    /// The camera's mounting for planar errors; `None`: `down` where rgb.txt carries
    /// [`CameraMount::DOWN_MARKER`] (sequences of `dice simulate vo`), else `forward`.
    pub mount: Option<CameraMount>,
    /// The samples used (`--frames A..B`); `None`: all.
    pub frames: Option<crate::split::FrameSelection>,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self { max_difference: 0.02, motion: MotionError::Planar, estimate: None, mount: None, frames: None }
    }
}

/// The level plane a forward camera's planar poses are taken in (see the module
/// docs): normal to the world's up direction, through the trajectory's first
/// position, its x axis the first camera's forward axis made level.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundFrame {
    /// t_0, the plane's origin.
    origin: Vector3<f64>,
    /// x̄ and ȳ, the plane's axes in world coordinates.
    axes: [Vector3<f64>; 2],
    /// Mᵀ x̂, the camera's forward ground axis in camera coordinates.
    forward: Vector3<f64>,
}

impl GroundFrame {
    /// The plane normal to `up` (world coordinates) of a trajectory whose first pose
    /// is `first`, or `None` where that camera's forward axis is along `up`.
    pub fn at(first: &Isometry3<f64>, up: &Vector3<f64>, mount: CameraMount) -> Option<Self> {
        let forward = mount.ground_from_camera().row(0).transpose();
        let (u, f) = (up.try_normalize(1e-12)?, first.rotation * forward);
        let x = (f - u * u.dot(&f)).try_normalize(1e-9)?;
        Some(Self { origin: first.translation.vector, axes: [x, u.cross(&x)], forward })
    }

    /// P = (x̄·(t − t_0), ȳ·(t − t_0), atan2(ȳ·f, x̄·f)), the planar pose of `pose`.
    pub fn planar_pose(&self, pose: &Isometry3<f64>) -> [f64; 3] {
        let [x, y] = &self.axes;
        let d = pose.translation.vector - self.origin;
        let f = pose.rotation * self.forward;
        [x.dot(&d), y.dot(&d), y.dot(&f).atan2(x.dot(&f))]
    }
}

/// Where a sequence's planar motions are taken (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PlanarFrames {
    /// In the earlier camera's own ground axes, for a mounting (a downward camera).
    Camera(CameraMount),
    /// In level planes, one per trajectory (a forward camera).
    Level {
        /// The truth's.
        truth: GroundFrame,
        /// The estimate's.
        estimate: GroundFrame,
    },
}

/// The planar motion of poses a → b (world from camera) in the earlier camera's
/// ground axes for `mount` (see the module docs): (Δx, Δy, Δψ).
pub fn planar_motion(a: &Isometry3<f64>, b: &Isometry3<f64>, mount: CameraMount) -> [f64; 3] {
    let m = mount.ground_from_camera();
    let ra_t = a.rotation.to_rotation_matrix().into_inner().transpose();
    let t = m * ra_t * (b.translation.vector - a.translation.vector);
    let g = m * ra_t * b.rotation.to_rotation_matrix().into_inner() * m.transpose();
    [t.x, t.y, g[(1, 0)].atan2(g[(0, 0)])]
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

/// One line of a trajectory file for a pose in space (world from body).
pub fn pose_line(t: f64, pose: &Isometry3<f64>) -> String {
    let (v, q) = (pose.translation.vector, pose.rotation.quaternion());
    format!("{t:.6} {:.9} {:.9} {:.9} {:.12} {:.12} {:.12} {:.12}\n", v.x, v.y, v.z, q.i, q.j, q.k, q.w)
}

/// Lines that carry data: not blank, not `#` comments, with their 1-based numbers.
pub(crate) fn data_lines(path: &Path) -> Result<Vec<(u64, String)>, DataError> {
    Ok(data_lines_of(&dice_core::read_regular_to_string(path)?))
}

/// The data lines of a file's text (see [`data_lines`]).
fn data_lines_of(text: &str) -> Vec<(u64, String)> {
    // A byte-order mark is no part of the first line (spreadsheets write one).
    text.strip_prefix('\u{feff}')
        .unwrap_or(text)
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .map(|(i, l)| (i as u64 + 1, l.to_string()))
        .collect()
}

/// Reads `rgb.txt`: (line, timestamp, relative path), in the file's order.
pub fn read_frame_list(path: &Path) -> Result<Vec<(u64, f64, PathBuf)>, DataError> {
    frame_list_of(path, &dice_core::read_regular_to_string(path)?)
}

/// The frames of rgb.txt's `text` (`path` names it in errors).
fn frame_list_of(path: &Path, text: &str) -> Result<Vec<(u64, f64, PathBuf)>, DataError> {
    let frames = data_lines_of(text)
        .into_iter()
        .map(|(line, text)| {
            let err = |message: String| DataError::from(FileError::Line { path: path.to_path_buf(), line, message });
            let mut fields = text.split_whitespace();
            let (Some(t), Some(p), None) = (fields.next(), fields.next(), fields.next()) else {
                return Err(err(format!("expected `timestamp path`, found `{}`", text.trim())));
            };
            Ok((line, parse_finite(t, "timestamp").map_err(err)?, check_relative_path(p).map_err(err)?))
        })
        .collect::<Result<Vec<_>, DataError>>()?;
    check_stamps(path, frames.iter().map(|f| (f.0, f.1)), StampOrder::Distinct)?;
    Ok(frames)
}

/// What a file's stamps must be: strictly increasing (a trajectory), or only distinct (a
/// list of frames, which is sorted by time when read).
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum StampOrder {
    Increasing,
    Distinct,
}

/// Fails at the first of `stamps` (line, seconds) that repeats an earlier one, or for
/// [`StampOrder::Increasing`] that is not after the one before it: two poses or frames
/// at one time, or a file out of order, are corrupt and would be associated arbitrarily.
pub(crate) fn check_stamps(
    path: &Path,
    stamps: impl Iterator<Item = (u64, f64)>,
    order: StampOrder,
) -> Result<(), DataError> {
    let mut seen: std::collections::HashMap<u64, u64> = std::collections::HashMap::new();
    let mut previous: Option<(u64, f64)> = None;
    for (line, t) in stamps {
        let at = |message: String| DataError::from(FileError::Line { path: path.to_path_buf(), line, message });
        if let Some(first) = seen.insert(t.to_bits(), line) {
            return Err(at(format!("timestamp {t} repeats line {first}'s")));
        }
        if order == StampOrder::Increasing
            && let Some((before, t0)) = previous
            && t < t0
        {
            return Err(at(format!("timestamp {t} is before line {before}'s ({t0}): the poses must be in time order")));
        }
        previous = Some((line, t));
    }
    Ok(())
}

/// The rotation of a unit quaternion as a file writes it (w, x, y, z): an error unless
/// its norm is 1 within 1e-3 (printed files round to 4 digits or more; anything further
/// off is not a rotation, and normalising it would read it as one).
pub(crate) fn unit_quaternion(q: Quaternion<f64>) -> Result<UnitQuaternion<f64>, String> {
    let norm = q.norm();
    if !((1.0 - 1e-3)..=(1.0 + 1e-3)).contains(&norm) {
        return Err(format!(
            "the quaternion (x y z w) = ({} {} {} {}) has norm {norm:.6}, not 1: not a rotation",
            q.i, q.j, q.k, q.w
        ));
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

/// Reads a trajectory file (`timestamp tx ty tz qx qy qz qw`), its stamps increasing and
/// its quaternions unit ones.
pub fn read_trajectory(path: &Path) -> Result<Vec<StampedPose>, DataError> {
    let lines = data_lines(path)?;
    check_stamps(
        path,
        lines.iter().filter_map(|(line, text)| Some((*line, text.split_whitespace().next()?.parse::<f64>().ok()?))),
        StampOrder::Increasing,
    )?;
    lines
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
            let q = unit_quaternion(Quaternion::new(v[7], v[4], v[5], v[6])).map_err(err)?;
            let pose = Isometry3::from_parts(Translation3::new(v[1], v[2], v[3]), q);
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
    planar: &PlanarFrames,
) -> Vec<f64> {
    match motion {
        MotionError::Planar => {
            let (e, g) = match planar {
                PlanarFrames::Camera(mount) => {
                    (planar_motion(est_prev, est, *mount), planar_motion(gt_prev, gt, *mount))
                }
                PlanarFrames::Level { truth, estimate } => (
                    relative(&estimate.planar_pose(est_prev), &estimate.planar_pose(est)),
                    relative(&truth.planar_pose(gt_prev), &truth.planar_pose(gt)),
                ),
            };
            vec![e[0] - g[0], e[1] - g[1], wrap_angle(e[2] - g[2])]
        }
        MotionError::Full => {
            let (rel_e, rel_g) = (est_prev.inverse() * est, gt_prev.inverse() * gt);
            let dr: Vector3<f64> = (rel_g.rotation.inverse() * rel_e.rotation).scaled_axis();
            let dt = rel_e.translation.vector - rel_g.translation.vector;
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
    /// (frame, ground-truth pose, estimated pose) indices, in time order.
    matched: Vec<(usize, usize, usize)>,
    /// The mounting planar errors are taken for.
    mount: CameraMount,
    /// Where they are taken.
    planar: PlanarFrames,
}

/// Whether `dir` is a sequence dice reads: TUM (`rgb.txt`), KITTI (`times.txt`,
/// `poses.txt`) or EuRoC (`mav0/cam0/data.csv`).
pub fn is_sequence(dir: &Path) -> bool {
    dir.join("rgb.txt").is_file() || crate::kitti::is_kitti(dir) || crate::euroc::mav0(dir).is_some()
}

/// What a recorded sequence holds, whatever its format: its frames and both
/// trajectories, before they are associated.
pub struct Recording {
    /// The file that lists the frames (rgb.txt, times.txt, data.csv, the bag).
    pub source: PathBuf,
    /// The estimate file read.
    pub estimate_path: PathBuf,
    /// (line or message number, timestamp in seconds, frame path relative to the data set).
    pub frames: Vec<(u64, f64, PathBuf)>,
    /// The ground truth (world from camera).
    pub truth: Vec<StampedPose>,
    /// The estimate (world from camera).
    pub estimate: Vec<StampedPose>,
    /// Whether the sequence is marked as a downward camera's ([`CameraMount::DOWN_MARKER`]).
    pub marked_down: bool,
    /// The truth's up direction, in its world coordinates, as the format defines it
    /// (TUM, EuRoC and REP 103's odometry frames: z; KITTI, whose world is the first
    /// camera's: −y).
    pub up: Vector3<f64>,
}

fn read_tum_files(dir: &Path, options: &ReadOptions) -> Result<Recording, DataError> {
    let rgb_path = dir.join("rgb.txt");
    // Read once: the frames, and whether a comment marks a downward camera.
    let rgb = dice_core::read_regular_to_string(&rgb_path)?;
    let frames = frame_list_of(&rgb_path, &rgb)?;
    let gt = read_trajectory(&dir.join("groundtruth.txt"))?;
    let est_path = match &options.estimate {
        Some(p) => p.clone(),
        None => find_estimate(dir)?,
    };
    let est = read_trajectory(&est_path)?;
    let marked_down = mount_mark(&rgb_path, &rgb)? == Some(CameraMount::Down);
    Ok(Recording {
        source: rgb_path,
        estimate_path: est_path,
        frames,
        truth: gt,
        estimate: est,
        marked_down,
        up: Vector3::z(),
    })
}

/// The camera mount an rgb.txt's comment states (`# camera-mount: down`, as
/// [`CameraMount::DOWN_MARKER`], or `# camera-mount: forward`), if any: a comment that
/// names the mount in any other way, or a second such comment, is refused by line.
fn mount_mark(path: &Path, rgb: &str) -> Result<Option<CameraMount>, FileError> {
    let mut mark: Option<(CameraMount, u64)> = None;
    for (i, line) in rgb.lines().enumerate() {
        let Some(comment) = line.trim().strip_prefix('#') else { continue };
        if !comment.trim_start().to_ascii_lowercase().starts_with("camera-mount") {
            continue;
        }
        let line_no = i as u64 + 1;
        let error = |message: String| FileError::Line { path: path.to_path_buf(), line: line_no, message };
        let mount = match line.trim() {
            CameraMount::DOWN_MARKER => CameraMount::Down,
            "# camera-mount: forward" => CameraMount::Forward,
            other => {
                return Err(error(format!(
                    "`{other}`: a camera-mount mark is `# camera-mount: down` or `# camera-mount: forward`"
                )));
            }
        };
        if let Some((_, first)) = mark {
            return Err(error(format!("a second camera-mount mark (the first is on line {first})")));
        }
        mark = Some((mount, line_no));
    }
    Ok(mark.map(|(m, _)| m))
}

/// The associated frames of a track's part, `options.frames`: motions A..B run from
/// associated frame A to frame B, so frames A..=B (one range; the level planes stay
/// the whole sequence's, so the part's labels are the whole one's).
fn keep_track_frames(mut a: Associated, options: &ReadOptions) -> Result<Associated, DataError> {
    if let Some(frames) = &options.frames {
        let range = frames.single().ok_or_else(|| {
            FileError::File(a.rgb_path.clone(), format!("--frames {frames}: a trajectory is one range A..B"))
        })?;
        let motions = range.resolve(a.matched.len() - 1).map_err(|m| FileError::File(a.rgb_path.clone(), m))?;
        a.matched = a.matched[motions.start..=motions.end].to_vec();
    }
    Ok(a)
}

fn associate_sequence(dir: &Path, options: &ReadOptions) -> Result<Associated, DataError> {
    let files = if dir.join("rgb.txt").is_file() {
        read_tum_files(dir, options)?
    } else if crate::kitti::is_kitti(dir) {
        crate::kitti::read_kitti(dir, options.estimate.as_deref())?
    } else if crate::euroc::mav0(dir).is_some() {
        crate::euroc::read_euroc(dir, options.estimate.as_deref())?
    } else {
        return Err(FileError::File(
            dir.to_path_buf(),
            "not a sequence: no rgb.txt (TUM), times.txt and poses.txt (KITTI) or mav0/cam0/data.csv (EuRoC)".into(),
        )
        .into());
    };
    associate_files(files, options)
}

/// Associates a sequence's frames with both trajectories (see the module docs).
fn associate_files(files: Recording, options: &ReadOptions) -> Result<Associated, DataError> {
    let Recording { source: rgb_path, estimate_path: est_path, mut frames, truth: gt, estimate: est, marked_down, up } =
        files;
    // In time order whatever the file's order (a stable sort: equal stamps keep theirs).
    frames.sort_by(|a, b| a.1.total_cmp(&b.1));
    let mount = match options.mount {
        Some(m) => m,
        None if marked_down => CameraMount::Down,
        None => CameraMount::Forward,
    };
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
                "fewer than two frames associate with both the ground truth and {} within {} s",
                est_path.display(),
                options.max_difference
            ),
        )
        .into());
    }
    let planar = match mount {
        CameraMount::Down => PlanarFrames::Camera(mount),
        CameraMount::Forward => {
            // The estimate's up: the truth's, carried by the first pose's true attitude into
            // the estimate's world, u_est = R_est,0 R_gt,0ᵀ u (an estimate that starts at the
            // identity, as a VO's does, has its up in the first camera's axes).
            let (g0, e0) = (&gt[matched[0].1].pose, &est[matched[0].2].pose);
            let est_up = e0.rotation * (g0.rotation.inverse() * up);
            let level = |pose: &Isometry3<f64>, up: &Vector3<f64>, path: &Path| {
                GroundFrame::at(pose, up, mount).ok_or_else(|| {
                    FileError::File(path.to_path_buf(), "the first associated camera looks straight up or down".into())
                })
            };
            PlanarFrames::Level { truth: level(g0, &up, &rgb_path)?, estimate: level(e0, &est_up, &est_path)? }
        }
    };
    Ok(Associated { rgb_path, est_path, frames, gt, est, matched, mount, planar })
}

/// Reads a ROS 2 bag ([`crate::bag`]) into a labelled data set rooted at `out`: its
/// frames are written into `frames_dir` (which `out/frames` is to become), its poses
/// associated and labelled as a TUM sequence's.
pub fn read_bag_sequence(
    bag: &Path,
    topics: &crate::bag::BagTopics,
    out: &Path,
    frames_dir: &Path,
    options: &ReadOptions,
) -> Result<Dataset, DataError> {
    let recording = crate::bag::read_bag(bag, topics, frames_dir)?;
    let data = sequence_dataset(out, &associate_files(recording, options)?, options.motion)?;
    crate::dataset::select_frames(data, options.frames.as_ref())
}

/// Reads a TUM-style sequence directory into a labelled dataset.
pub fn read_sequence(dir: &Path, options: &ReadOptions) -> Result<Dataset, DataError> {
    crate::dataset::select_frames(
        sequence_dataset(dir, &associate_sequence(dir, options)?, options.motion)?,
        options.frames.as_ref(),
    )
}

/// The labelled samples of an associated sequence: each motion's error e (Eq. 15's
/// labels), refused by the frame's line where a pose makes it not finite or beyond the
/// magnitude whose square stays in f64 (a pose of 1e300 m would score as NaN).
fn sequence_dataset(dir: &Path, a: &Associated, motion: MotionError) -> Result<Dataset, DataError> {
    let samples: Vec<Sample> = a
        .matched
        .windows(2)
        .map(|w| {
            let (i0, g0, e0) = w[0];
            let (i, g1, e1) = w[1];
            let error = relative_motion_error(
                &a.est[e0].pose,
                &a.est[e1].pose,
                &a.gt[g0].pose,
                &a.gt[g1].pose,
                motion,
                &a.planar,
            );
            if let Some((k, v)) =
                error.iter().enumerate().find(|(_, v)| !v.is_finite() || v.abs() > crate::dataset::MAGNITUDE.1)
            {
                return Err(DataError::from(FileError::Line {
                    path: a.rgb_path.clone(),
                    line: a.frames[i].0,
                    message: format!(
                        "the motion from {} to this frame has the error e{k} = {v:e}: the ground-truth or estimated \
                         poses at these stamps are not plausible (|e| at most {:e})",
                        a.frames[i0].2.display(),
                        crate::dataset::MAGNITUDE.1
                    ),
                }));
            }
            Ok(Sample {
                frame: a.frames[i].2.clone(),
                previous: Some(a.frames[i0].2.clone()),
                error,
                timestamp: Some(a.frames[i].1),
                true_cov: None,
                position: Some((a.gt[g1].pose.translation.x, a.gt[g1].pose.translation.y)),
                line: a.frames[i].0,
            })
        })
        .collect::<Result<_, DataError>>()?;
    let p = match motion {
        MotionError::Planar => 3,
        MotionError::Full => 6,
    };
    Ok(Dataset {
        root: dir.to_path_buf(),
        source: a.rgb_path.clone(),
        p,
        samples,
        mount: Some(a.mount),
        association: Some((a.frames.len(), a.matched.len())),
        previous_by_row_order: false,
    })
}

/// A sequence read for the loop-closure experiment: the labelled data set (sample
/// i is the motion from associated frame i to frame i + 1, labelled with its
/// frame i + 1) and, for every associated frame, its timestamp and its true and
/// estimated poses: planar (x, y, yaw) in a [`PlanarTrack`], in space in a [`FullTrack`].
#[derive(Clone, Debug)]
pub struct Track<P> {
    /// The labelled motions, as [`read_sequence`] reads them.
    pub data: Dataset,
    /// The estimate file read.
    pub estimate_path: PathBuf,
    /// The mounting the planar poses are taken for.
    pub mount: CameraMount,
    /// Timestamps of the associated frames, seconds.
    pub timestamps: Vec<f64>,
    /// Ground-truth poses of the associated frames.
    pub truth: Vec<P>,
    /// Estimated poses of the associated frames.
    pub estimate: Vec<P>,
}

/// A track of planar poses, labelled with planar errors (p = 3).
pub type PlanarTrack = Track<[f64; 3]>;

/// A track of poses in space (world from camera), labelled with full errors (p = 6).
pub type FullTrack = Track<Isometry3<f64>>;

/// Reads a TUM-style sequence as a [`PlanarTrack`]. For a downward camera the
/// poses are the world's x, y and the yaw about its z. For a forward camera the
/// truth is each pose's planar pose in its level plane ([`GroundFrame`], the one
/// the robot starts in), and the estimate chains its planar motions from there, so
/// that consecutive estimated poses differ by exactly the motions the labels are
/// taken of.
pub fn read_planar_track(dir: &Path, options: &ReadOptions) -> Result<PlanarTrack, DataError> {
    let a = keep_track_frames(associate_sequence(dir, options)?, options)?;
    let (truth, estimate) = match a.planar {
        PlanarFrames::Camera(_) => {
            let planar = |p: &Isometry3<f64>| {
                let m = p.rotation.to_rotation_matrix();
                [p.translation.x, p.translation.y, m[(1, 0)].atan2(m[(0, 0)])]
            };
            (
                a.matched.iter().map(|&(_, g, _)| planar(&a.gt[g].pose)).collect(),
                a.matched.iter().map(|&(_, _, e)| planar(&a.est[e].pose)).collect(),
            )
        }
        PlanarFrames::Level { truth, estimate } => {
            let track = a.matched.iter().map(|&(_, g, _)| truth.planar_pose(&a.gt[g].pose));
            let motions: Vec<[f64; 3]> = a
                .matched
                .windows(2)
                .map(|w| {
                    relative(&estimate.planar_pose(&a.est[w[0].2].pose), &estimate.planar_pose(&a.est[w[1].2].pose))
                })
                .collect();
            (track.collect(), dice_core::se2::dead_reckon(&[0.0; 3], &motions))
        }
    };
    track(dir, &a, MotionError::Planar, truth, estimate)
}

/// Reads a TUM-style sequence as a [`FullTrack`]: both trajectories' poses as
/// recorded, the samples labelled with full errors (in the camera's axes, so
/// the mounting plays no part).
pub fn read_full_track(dir: &Path, options: &ReadOptions) -> Result<FullTrack, DataError> {
    let a = keep_track_frames(associate_sequence(dir, options)?, options)?;
    let truth = a.matched.iter().map(|&(_, g, _)| a.gt[g].pose).collect();
    let estimate = a.matched.iter().map(|&(_, _, e)| a.est[e].pose).collect();
    track(dir, &a, MotionError::Full, truth, estimate)
}

fn track<P>(
    dir: &Path,
    a: &Associated,
    motion: MotionError,
    truth: Vec<P>,
    estimate: Vec<P>,
) -> Result<Track<P>, DataError> {
    Ok(Track {
        data: sequence_dataset(dir, a, motion)?,
        timestamps: a.matched.iter().map(|&(i, _, _)| a.frames[i].1).collect(),
        truth,
        estimate,
        estimate_path: a.est_path.clone(),
        mount: a.mount,
    })
}
