//! EuRoC MAV / ASL sequences (Burri et al., IJRR 2016), as evo reads them: a
//! directory holding `mav0/` (or `mav0/` itself) with
//! - `cam0/data.csv`: `#timestamp [ns],filename`, the images in `cam0/data/`;
//! - `cam0/sensor.yaml`: `T_BS`, the camera's pose in the body frame (16 numbers, row-major);
//! - `state_groundtruth_estimate0/data.csv`: the body's poses, `timestamp [ns], p_x,
//!   p_y, p_z, q_w, q_x, q_y, q_z, …` (further columns ignored).
//!
//! The estimate is the body's trajectory too, as a visual-inertial estimator
//! gives it: an EuRoC-style CSV (`estimate.csv`, or `--estimate FILE.csv`) or a TUM
//! file (`estimate.txt`, or `--estimate FILE`, seconds). Both trajectories are
//! moved to the camera, T_WC = T_WB · T_BS, then associated and labelled as a TUM
//! sequence's are ([`crate::tum`]); the camera is a forward-looking optical one.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Matrix4, Quaternion, Rotation3, Translation3, UnitQuaternion};

use crate::dataset::{check_relative_path, parse_finite};
use crate::tum::{Recording, StampedPose, data_lines, read_trajectory};
use crate::{DataError, FileError};

/// The `mav0` folder of `dir`: `dir/mav0`, or `dir` itself when it holds `cam0/data.csv`.
pub fn mav0(dir: &Path) -> Option<PathBuf> {
    [dir.join("mav0"), dir.to_path_buf()].into_iter().find(|m| m.join("cam0/data.csv").is_file())
}

/// Comma-separated data rows of `path` (`#` header and blank lines skipped), each field trimmed.
fn csv_rows(path: &Path) -> Result<Vec<(u64, Vec<String>)>, DataError> {
    Ok(data_lines(path)?
        .into_iter()
        .map(|(line, text)| (line, text.split(',').map(|f| f.trim().to_string()).collect()))
        .collect())
}

/// Nanoseconds (an integer) as seconds.
fn seconds(text: &str) -> Result<f64, String> {
    text.parse::<u64>()
        .map(|ns| ns as f64 * 1e-9)
        .map_err(|_| format!("expected a timestamp in nanoseconds, found `{text}`"))
}

/// Reads body poses from an EuRoC-style CSV: ns, p_x, p_y, p_z, q_w, q_x, q_y, q_z, ….
pub fn read_euroc_poses(path: &Path) -> Result<Vec<StampedPose>, DataError> {
    csv_rows(path)?
        .into_iter()
        .map(|(line, f)| {
            let err = |message: String| DataError::from(FileError::Line { path: path.to_path_buf(), line, message });
            if f.len() < 8 {
                return Err(err(format!(
                    "expected at least 8 fields `timestamp [ns], p_x, p_y, p_z, q_w, q_x, q_y, q_z`, found {}",
                    f.len()
                )));
            }
            let t = seconds(&f[0]).map_err(err)?;
            let names = ["p_x", "p_y", "p_z", "q_w", "q_x", "q_y", "q_z"];
            let v = (1..8).map(|k| parse_finite(&f[k], names[k - 1])).collect::<Result<Vec<_>, _>>().map_err(err)?;
            let q = crate::tum::unit_quaternion(Quaternion::new(v[3], v[4], v[5], v[6])).map_err(err)?;
            let pose = Isometry3::from_parts(Translation3::new(v[0], v[1], v[2]), q);
            Ok(StampedPose { t, pose })
        })
        .collect::<Result<Vec<_>, DataError>>()
        .and_then(|poses| {
            let lines = csv_rows(path)?.into_iter().map(|(line, _)| line);
            crate::tum::check_stamps(path, lines.zip(poses.iter().map(|p| p.t)), crate::tum::StampOrder::Increasing)?;
            Ok(poses)
        })
}

/// Fails unless a camera's data.csv header, where it has one, is EuRoC's two columns,
/// `#timestamp [ns],filename`: another names columns dice would read as those.
fn check_frame_list_header(path: &Path) -> Result<(), DataError> {
    let text = dice_core::read_regular_to_string(path)?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let Some((i, header)) = text.lines().enumerate().find(|(_, l)| !l.trim().is_empty()) else { return Ok(()) };
    let Some(columns) = header.trim().strip_prefix('#') else { return Ok(()) };
    let names: Vec<&str> = columns.split(',').map(str::trim).collect();
    if names.len() != 2 || !names[0].starts_with("timestamp") || names[1] != "filename" {
        return Err(FileError::Line {
            path: path.to_path_buf(),
            line: i as u64 + 1,
            message: format!("the header `{}` is not EuRoC's `#timestamp [ns],filename`", header.trim()),
        }
        .into());
    }
    Ok(())
}

/// `T_BS` of a sensor.yaml: the 16 numbers of `data: [...]` after `T_BS:`, row-major.
pub fn read_body_from_sensor(path: &Path) -> Result<Isometry3<f64>, DataError> {
    let text = dice_core::read_regular_to_string(path)?;
    let err = |m: &str| DataError::from(FileError::File(path.to_path_buf(), m.to_string()));
    let keys = text.lines().filter(|l| l.trim_start().starts_with("T_BS:")).count();
    if keys > 1 {
        return Err(err(&format!("`T_BS:` appears {keys} times: which is the camera's pose is not said")));
    }
    let after = text.split_once("T_BS:").ok_or_else(|| err("no `T_BS:` (the camera's pose in the body frame)"))?.1;
    let (block, list) = after.split_once("data:").ok_or_else(|| err("no `data:` list under `T_BS:`"))?;
    // The matrix's declared shape, where the block states it, is a 4×4's.
    for key in ["rows:", "cols:"] {
        if let Some(value) = block.lines().find_map(|l| l.trim().strip_prefix(key))
            && value.trim() != "4"
        {
            return Err(err(&format!("`T_BS`'s `{key} {}`: a pose in the body frame is a 4×4 matrix", value.trim())));
        }
    }
    let (open, close) = (list.find('['), list.find(']'));
    let (Some(open), Some(close)) = (open, close) else {
        return Err(err("`T_BS`'s `data:` is not a [ … ] list"));
    };
    let numbers = list[open + 1..close.max(open + 1)]
        .split(',')
        .map(|v| parse_finite(v, "T_BS"))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|m| err(&m))?;
    if numbers.len() != 16 {
        return Err(err(&format!("`T_BS` has {} numbers, expected the 16 of a 4×4 matrix", numbers.len())));
    }
    let m = Matrix4::from_row_slice(&numbers);
    let last = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
    if last != [0.0, 0.0, 0.0, 1.0] {
        return Err(err(&format!("`T_BS`'s last row is {last:?}, not [0, 0, 0, 1]: not a rigid transform")));
    }
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let off = (r.transpose() * r - Matrix3::identity()).norm();
    if off > 1e-4 {
        return Err(err(&format!("`T_BS`'s 3×3 part is not a rotation (‖RᵀR − I‖ = {off:.2e})")));
    }
    if r.determinant() < 0.0 {
        return Err(err("`T_BS`'s 3×3 part is a reflection (determinant −1), not a rotation"));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r)),
    ))
}

/// Finds the estimate of a EuRoC sequence: `estimate.csv` or `estimate.txt` in `dir`.
fn find_estimate(dir: &Path) -> Result<PathBuf, FileError> {
    let found: Vec<PathBuf> =
        ["estimate.csv", "estimate.txt"].into_iter().map(|n| dir.join(n)).filter(|p| p.is_file()).collect();
    match found.as_slice() {
        [one] => Ok(one.clone()),
        [] => Err(FileError::File(
            dir.to_path_buf(),
            "no estimate.csv (EuRoC-style) or estimate.txt (TUM) with the estimated body poses; name one with --estimate"
                .into(),
        )),
        _ => Err(FileError::File(dir.to_path_buf(), "both estimate.csv and estimate.txt; name one with --estimate".into())),
    }
}

/// Reads a EuRoC sequence's frames and both trajectories, moved to the camera.
pub fn read_euroc(dir: &Path, estimate: Option<&Path>) -> Result<Recording, DataError> {
    let m = mav0(dir).ok_or_else(|| FileError::File(dir.to_path_buf(), "no mav0/cam0/data.csv".into()))?;
    let prefix = m.strip_prefix(dir).unwrap_or(Path::new("")).join("cam0/data");
    let frames_path = m.join("cam0/data.csv");
    check_frame_list_header(&frames_path)?;
    let frames = csv_rows(&frames_path)?
        .into_iter()
        .map(|(line, f)| {
            let err = |message: String| DataError::from(FileError::Line { path: frames_path.clone(), line, message });
            let [t, name] = f.as_slice() else {
                return Err(err(format!("expected `timestamp [ns],filename`, found {} fields", f.len())));
            };
            Ok((line, seconds(t).map_err(err)?, prefix.join(check_relative_path(name).map_err(err)?)))
        })
        .collect::<Result<Vec<_>, _>>()?;
    crate::tum::check_stamps(&frames_path, frames.iter().map(|f| (f.0, f.1)), crate::tum::StampOrder::Distinct)?;
    let body_from_camera = read_body_from_sensor(&m.join("cam0/sensor.yaml"))?;
    let to_camera = |poses: Vec<StampedPose>| -> Vec<StampedPose> {
        poses.into_iter().map(|p| StampedPose { t: p.t, pose: p.pose * body_from_camera }).collect()
    };
    let truth = to_camera(read_euroc_poses(&m.join("state_groundtruth_estimate0/data.csv"))?);
    let estimate_path = match estimate {
        Some(p) => p.to_path_buf(),
        None => find_estimate(dir)?,
    };
    let estimate = if estimate_path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv")) {
        read_euroc_poses(&estimate_path)?
    } else {
        read_trajectory(&estimate_path)?
    };
    Ok(Recording {
        source: frames_path,
        estimate_path,
        frames,
        truth,
        estimate: to_camera(estimate),
        marked_down: false,
        // The motion-capture world is gravity-aligned, z up.
        up: nalgebra::Vector3::z(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sensor_transform_must_be_rigid() {
        let tmp = tempfile::tempdir().unwrap();
        let yaml = tmp.path().join("sensor.yaml");
        let write = |rows: &str| std::fs::write(&yaml, format!("T_BS:\n  rows: 4\n  data: [{rows}]\n")).unwrap();
        write("1, 0, 0, 0.1,  0, 1, 0, 0.2,  0, 0, 1, 0.3,  0, 0, 0, 1");
        assert_eq!(read_body_from_sensor(&yaml).unwrap().translation.vector, nalgebra::Vector3::new(0.1, 0.2, 0.3));
        write("1, 0, 0, 0.1,  0, 1, 0, 0.2,  0, 0, 1, 0.3,  0, 0, 0.5, 1");
        let err = read_body_from_sensor(&yaml).unwrap_err().to_string();
        assert!(err.contains("last row is [0.0, 0.0, 0.5, 1.0], not [0, 0, 0, 1]"), "{err}");
        write("2, 0, 0, 0.1,  0, 1, 0, 0.2,  0, 0, 1, 0.3,  0, 0, 0, 1");
        assert!(read_body_from_sensor(&yaml).unwrap_err().to_string().contains("is not a rotation"));
        write("-1, 0, 0, 0.1,  0, 1, 0, 0.2,  0, 0, 1, 0.3,  0, 0, 0, 1");
        assert!(read_body_from_sensor(&yaml).unwrap_err().to_string().contains("is a reflection (determinant −1)"));
        let identity = "1, 0, 0, 0,  0, 1, 0, 0,  0, 0, 1, 0,  0, 0, 0, 1";
        std::fs::write(&yaml, format!("T_BS:\n  rows: 3\n  data: [{identity}]\n")).unwrap();
        assert!(
            read_body_from_sensor(&yaml)
                .unwrap_err()
                .to_string()
                .contains("`rows: 3`: a pose in the body frame is a 4×4")
        );
        std::fs::write(&yaml, format!("T_BS:\n  data: [{identity}]\nT_BS:\n  data: [{identity}]\n")).unwrap();
        assert!(read_body_from_sensor(&yaml).unwrap_err().to_string().contains("`T_BS:` appears 2 times"));
    }

    #[test]
    fn a_frame_list_header_must_be_eurocs() {
        let tmp = tempfile::tempdir().unwrap();
        let csv = tmp.path().join("data.csv");
        for (header, ok) in
            [("#timestamp [ns],filename", true), ("#time,file", false), ("#timestamp [ns],filename,exposure", false)]
        {
            std::fs::write(&csv, format!("{header}\n1403636579763555584,1403636579763555584.png\n")).unwrap();
            let got = check_frame_list_header(&csv);
            assert_eq!(got.is_ok(), ok, "{header}: {got:?}");
            if !ok {
                assert!(got.unwrap_err().to_string().contains("data.csv: line 1"), "{header}");
            }
        }
    }
}
