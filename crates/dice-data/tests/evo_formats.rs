//! evo's other formats: the real TUM slice rewritten as a KITTI sequence (12-number
//! pose rows by frame index) and as a EuRoC one (nanosecond stamps, body poses and
//! the camera's T_BS) reads to the TUM reader's labels, and malformed files are
//! named by file and line.

use std::path::{Path, PathBuf};

use dice_data::tum::{ReadOptions, associate, read_frame_list, read_sequence, read_trajectory};
use nalgebra::Isometry3;

fn slice() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data-fixtures/tum-fr1-xyz-37")
}

/// A pose as KITTI writes it: the rows of [R | t].
fn kitti_row(p: &Isometry3<f64>) -> String {
    let (r, t) = (p.rotation.to_rotation_matrix(), p.translation.vector);
    let row = |i: usize| format!("{:e} {:e} {:e} {:e}", r[(i, 0)], r[(i, 1)], r[(i, 2)], t[i]);
    format!("{} {} {}\n", row(0), row(1), row(2))
}

/// The slice's frames that associate with both trajectories, as a KITTI sequence in `dir`.
/// KITTI's world has its y down (its first camera's axes) where TUM's has z up, so the
/// poses are written in the TUM world turned by W (x → x, y → z, z → −y): the same up,
/// as KITTI defines it, and the same labels.
fn write_kitti(dir: &Path) {
    let w = nalgebra::UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(
        nalgebra::Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0),
    ));
    let kitti_world = |p: &Isometry3<f64>| Isometry3::from_parts(Default::default(), w) * p;
    let frames = read_frame_list(&slice().join("rgb.txt")).unwrap();
    let gt = read_trajectory(&slice().join("groundtruth.txt")).unwrap();
    let est = read_trajectory(&slice().join("estimate-rgbdslam.txt")).unwrap();
    let ft: Vec<f64> = frames.iter().map(|f| f.1).collect();
    let to = |poses: &[dice_data::tum::StampedPose]| -> std::collections::HashMap<usize, usize> {
        associate(&ft, &poses.iter().map(|p| p.t).collect::<Vec<_>>(), 0.02).into_iter().collect()
    };
    let (to_gt, to_est) = (to(&gt), to(&est));
    std::fs::create_dir_all(dir.join("image_0")).unwrap();
    let (mut times, mut poses, mut estimate) = (String::new(), String::new(), String::new());
    for (i, f) in frames.iter().enumerate() {
        let (Some(&g), Some(&e)) = (to_gt.get(&i), to_est.get(&i)) else { continue };
        times += &format!("{:.6}\n", f.1);
        poses += &kitti_row(&kitti_world(&gt[g].pose));
        estimate += &kitti_row(&kitti_world(&est[e].pose));
    }
    std::fs::write(dir.join("times.txt"), times).unwrap();
    std::fs::write(dir.join("poses.txt"), poses).unwrap();
    std::fs::write(dir.join("estimate.txt"), estimate).unwrap();
}

#[test]
fn a_kitti_sequence_reads_to_the_tum_readers_labels() {
    let tmp = tempfile::tempdir().unwrap();
    write_kitti(tmp.path());
    let (tum, kitti) = (
        read_sequence(&slice(), &ReadOptions::default()).unwrap(),
        read_sequence(tmp.path(), &ReadOptions::default()).unwrap(),
    );
    assert_eq!(kitti.len(), tum.len());
    assert_eq!(kitti.source, tmp.path().join("times.txt"));
    for (k, (a, b)) in kitti.samples.iter().zip(&tum.samples).enumerate() {
        assert_eq!(a.frame, PathBuf::from(format!("image_0/{:06}.png", k + 1)));
        assert!(a.error.iter().zip(&b.error).all(|(x, y)| (x - y).abs() < 1e-9), "{:?} vs {:?}", a.error, b.error);
    }
}

#[test]
fn malformed_kitti_files_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    write_kitti(tmp.path());
    let read = || read_sequence(tmp.path(), &ReadOptions::default()).unwrap_err().to_string();
    let poses = std::fs::read_to_string(tmp.path().join("poses.txt")).unwrap();
    let n = poses.lines().count();
    // One pose short of times.txt.
    let short: String = poses.lines().take(n - 1).map(|l| format!("{l}\n")).collect();
    std::fs::write(tmp.path().join("poses.txt"), &short).unwrap();
    let msg = read();
    assert!(msg.contains("poses.txt") && msg.contains(&format!("{} poses for the {n} times", n - 1)), "{msg}");
    // A row whose 3×3 part is not a rotation, and a row of 11 numbers.
    let mut rows: Vec<String> = poses.lines().map(String::from).collect();
    rows[2] = "2 0 0 0 0 1 0 0 0 0 1 0".into();
    std::fs::write(tmp.path().join("poses.txt"), rows.join("\n") + "\n").unwrap();
    let msg = read();
    assert!(msg.contains("poses.txt: line 3: the 3×3 part is not a rotation"), "{msg}");
    rows[2] = "1 0 0 0 0 1 0 0 0 0 1".into();
    std::fs::write(tmp.path().join("poses.txt"), rows.join("\n") + "\n").unwrap();
    assert!(read().contains("line 3: expected 12 numbers"), "{}", read());
    // No estimate.
    std::fs::write(tmp.path().join("poses.txt"), poses).unwrap();
    std::fs::remove_file(tmp.path().join("estimate.txt")).unwrap();
    assert!(read().contains("no estimate.txt"), "{}", read());
}

/// The slice as a EuRoC sequence in `dir`: frames at their stamps in ns, the truth as
/// body poses T_WB = T_WC · T_BS⁻¹ for a camera mounted at `t_bs`, the estimate likewise
/// as estimate.csv.
fn write_euroc(dir: &Path, t_bs: &Isometry3<f64>) {
    let m = dir.join("mav0");
    std::fs::create_dir_all(m.join("cam0/data")).unwrap();
    std::fs::create_dir_all(m.join("state_groundtruth_estimate0")).unwrap();
    let ns = |t: f64| (t * 1e6).round() as u64 * 1000;
    let frames = read_frame_list(&slice().join("rgb.txt")).unwrap();
    let mut csv = String::from("#timestamp [ns],filename\n");
    for f in &frames {
        csv += &format!("{},{}.png\n", ns(f.1), ns(f.1));
    }
    std::fs::write(m.join("cam0/data.csv"), csv).unwrap();
    let h = t_bs.to_homogeneous();
    let data: Vec<String> = h.transpose().iter().map(|v| format!("{v:e}")).collect();
    let yaml = format!(
        "sensor_type: camera\ncomment: VI-Sensor cam0\nT_BS:\n  cols: 4\n  rows: 4\n  data: [{},\n         {}]\nrate_hz: 20\n",
        data[..8].join(", "),
        data[8..].join(", ")
    );
    std::fs::write(m.join("cam0/sensor.yaml"), yaml).unwrap();
    let body = |file: &str| -> String {
        let mut out = String::from(
            "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []\n",
        );
        for p in read_trajectory(&slice().join(file)).unwrap() {
            let b = p.pose * t_bs.inverse();
            let (t, q) = (b.translation.vector, b.rotation.quaternion());
            // TUM stamps have 4 decimals: exact in ns.
            out += &format!("{},{:e},{:e},{:e},{:e},{:e},{:e},{:e}\n", ns(p.t), t.x, t.y, t.z, q.w, q.i, q.j, q.k);
        }
        out
    };
    std::fs::write(m.join("state_groundtruth_estimate0/data.csv"), body("groundtruth.txt")).unwrap();
    std::fs::write(dir.join("estimate.csv"), body("estimate-rgbdslam.txt")).unwrap();
}

#[test]
fn a_euroc_sequence_reads_to_the_tum_readers_labels() {
    let tmp = tempfile::tempdir().unwrap();
    // A camera 10 cm ahead of the body, turned a little: the labels are the camera's motion.
    let t_bs = Isometry3::new(nalgebra::Vector3::new(0.1, -0.02, 0.05), nalgebra::Vector3::new(0.02, -0.3, 0.1));
    write_euroc(tmp.path(), &t_bs);
    let (tum, euroc) = (
        read_sequence(&slice(), &ReadOptions::default()).unwrap(),
        read_sequence(tmp.path(), &ReadOptions::default()).unwrap(),
    );
    assert_eq!(euroc.len(), tum.len());
    assert!(euroc.source.ends_with("mav0/cam0/data.csv"));
    for (a, b) in euroc.samples.iter().zip(&tum.samples) {
        assert!(a.frame.starts_with("mav0/cam0/data"), "{}", a.frame.display());
        assert!(a.error.iter().zip(&b.error).all(|(x, y)| (x - y).abs() < 1e-9), "{:?} vs {:?}", a.error, b.error);
    }
    // The same sequence read from inside mav0/ (the estimate then named).
    let inner = ReadOptions { estimate: Some(tmp.path().join("estimate.csv")), ..Default::default() };
    assert_eq!(read_sequence(&tmp.path().join("mav0"), &inner).unwrap().len(), tum.len());
    // A T_BS that is not 4×4 is named.
    let yaml = tmp.path().join("mav0/cam0/sensor.yaml");
    std::fs::write(&yaml, "T_BS:\n  data: [1, 0, 0, 0]\n").unwrap();
    let msg = read_sequence(tmp.path(), &ReadOptions::default()).unwrap_err().to_string();
    assert!(msg.contains("sensor.yaml") && msg.contains("`T_BS` has 4 numbers"), "{msg}");
}
