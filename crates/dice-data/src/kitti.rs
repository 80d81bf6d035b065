//! KITTI odometry sequences (Geiger et al., CVPR 2012), as evo reads them: a
//! directory with `image_0/` (or `image_2/`) holding `NNNNNN.png`, `times.txt`
//! (one timestamp in seconds a line) and `poses.txt`, the ground truth: for
//! frame i, the 12 numbers r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz of the
//! 3×4 matrix [R | t] (world from camera, the world being the first camera's
//! frame). The estimate is a file in the same 12-number format, `estimate.txt`
//! or `--estimate FILE`, row i for frame i. The cameras are forward-looking
//! optical ones (x right, y down, z forward). The poses are then associated and
//! labelled as a TUM sequence's are ([`crate::tum`]).

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};

use crate::dataset::parse_finite;
use crate::tum::{Recording, StampedPose, data_lines};
use crate::{DataError, FileError};

/// Whether `dir` looks like a KITTI odometry sequence (`times.txt` and `poses.txt`).
pub fn is_kitti(dir: &Path) -> bool {
    dir.join("times.txt").is_file() && dir.join("poses.txt").is_file()
}

/// The image folder of a KITTI sequence: `image_0`, else `image_2`.
fn image_folder(dir: &Path) -> Result<&'static str, FileError> {
    ["image_0", "image_2"]
        .into_iter()
        .find(|f| dir.join(f).is_dir())
        .ok_or_else(|| FileError::File(dir.to_path_buf(), "no image_0/ or image_2/ folder of frames".into()))
}

/// Reads a KITTI sequence's times, frames and both trajectories.
pub fn read_kitti(dir: &Path, estimate: Option<&Path>) -> Result<Recording, DataError> {
    let times_path = dir.join("times.txt");
    let times = data_lines(&times_path)?
        .into_iter()
        .map(|(line, text)| {
            parse_finite(&text, "time")
                .map(|t| (line, t))
                .map_err(|message| DataError::from(FileError::Line { path: times_path.clone(), line, message }))
        })
        .collect::<Result<Vec<_>, _>>()?;
    crate::tum::check_stamps(&times_path, times.iter().copied(), crate::tum::StampOrder::Increasing)?;
    let folder = image_folder(dir)?;
    let frames =
        times.iter().enumerate().map(|(i, &(line, t))| (line, t, PathBuf::from(format!("{folder}/{i:06}.png"))));
    let frames: Vec<_> = frames.collect();
    let read_poses = |path: &Path| -> Result<Vec<StampedPose>, DataError> {
        let poses = read_pose_rows(path)?;
        if poses.len() != times.len() {
            return Err(FileError::File(
                path.to_path_buf(),
                format!(
                    "{} poses for the {} times of {} (one a frame)",
                    poses.len(),
                    times.len(),
                    times_path.display()
                ),
            )
            .into());
        }
        Ok(poses.into_iter().zip(&times).map(|(pose, &(_, t))| StampedPose { t, pose }).collect())
    };
    let estimate_path = estimate.map(Path::to_path_buf).unwrap_or_else(|| dir.join("estimate.txt"));
    if !estimate_path.is_file() {
        return Err(FileError::File(
            dir.to_path_buf(),
            "no estimate.txt (the estimated poses, 12 numbers a row as poses.txt); name one with --estimate".into(),
        )
        .into());
    }
    Ok(Recording {
        truth: read_poses(&dir.join("poses.txt"))?,
        estimate: read_poses(&estimate_path)?,
        source: times_path,
        estimate_path,
        frames,
        marked_down: false,
        // The poses are in the first camera's axes, whose y points down.
        up: -nalgebra::Vector3::y(),
    })
}

/// Reads a file of 3×4 poses, 12 numbers a row, each rotation checked to be one
/// (‖RᵀR − I‖ under 1e-4, then the nearest rotation taken).
pub fn read_pose_rows(path: &Path) -> Result<Vec<Isometry3<f64>>, DataError> {
    data_lines(path)?
        .into_iter()
        .map(|(line, text)| {
            let err = |message: String| DataError::from(FileError::Line { path: path.to_path_buf(), line, message });
            let fields: Vec<&str> = text.split_whitespace().collect();
            if fields.len() != 12 {
                return Err(err(format!("expected 12 numbers (a 3×4 pose [R | t] by rows), found {}", fields.len())));
            }
            let v = fields
                .iter()
                .enumerate()
                .map(|(k, f)| parse_finite(f, &format!("number {}", k + 1)))
                .collect::<Result<Vec<_>, _>>()
                .map_err(err)?;
            let r = Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
            let off = (r.transpose() * r - Matrix3::identity()).norm();
            if off > 1e-4 || r.determinant() < 0.0 {
                return Err(err(format!("the 3×3 part is not a rotation (‖RᵀR − I‖ = {off:.2e})")));
            }
            let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
            Ok(Isometry3::from_parts(Translation3::new(v[3], v[7], v[11]), rotation))
        })
        .collect()
}
