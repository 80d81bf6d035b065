//! `dice trajectory`: the loop-closure experiment of Sec. V-F. The sequence's
//! odometry (the relative motions of its estimate) is closed onto the true
//! motion from the first frame to the last with each method's covariances
//! (Eq. 17, [`dice_eval::trajectory`]), and each result is scored against the
//! ground truth (Table II).

use std::path::Path;

use anyhow::{Context, Result, bail};
use dice_data::tum::{MotionError, TRAJECTORY_HEADER, TumOptions, planar_pose_line, read_planar_track};
use dice_eval::trajectory::{LoopClosure, PoseGraph, Pose2, TrajectoryErrors, absolute_errors, dead_reckon, relative, solve};
use dice_model::TrainedModel;
use dice_train::RunDir;
use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use crate::backend;
use crate::cli::{Compute, Trajectory};

#[derive(Serialize)]
struct Row {
    method: String,
    #[serde(flatten)]
    errors: TrajectoryErrors,
    /// Gauss–Newton steps (0 for the dead-reckoned odometry).
    iterations: usize,
}

#[derive(Serialize)]
struct Report {
    model: String,
    data: String,
    /// s*, the true motion from the first frame to the last.
    closure: Pose2,
    closure_sigma: f64,
    closure_sigma_yaw: f64,
    methods: Vec<Row>,
}

pub fn trajectory(args: Trajectory, compute: &Compute) -> Result<()> {
    let methods = super::parse_methods(&args.baseline)?;
    if !(args.closure_sigma > 0.0 && args.closure_sigma_yaw > 0.0) {
        bail!("--closure-sigma and --closure-sigma-yaw must be positive");
    }
    let device = backend::device(compute.backend, compute.threads)?;
    let run = RunDir::open(&args.model)?;
    let model = TrainedModel::load(&run.path, &device)?;
    if !args.data.join("rgb.txt").is_file() {
        bail!(
            "{}: no rgb.txt; `dice trajectory` needs a TUM sequence (rgb.txt, groundtruth.txt, estimate.txt), as `dice simulate vo` writes in OUT/tum",
            args.data.display()
        );
    }
    let options = TumOptions { max_difference: args.max_time_difference, motion: MotionError::Planar, estimate: args.estimate.clone() };
    let track = read_planar_track(&args.data, &options)?;
    super::check_dimension(&model, &track.data, &run.path)?;
    let guard = super::Guard::load_if(args.guard, &run)?;
    let covs = super::method_covariances(&run, &model, &track.data, &methods, guard.as_ref(), args.batch_size)?;

    let motions: Vec<Pose2> = track.estimate.windows(2).map(|w| relative(&w[0], &w[1])).collect();
    let (start, last) = (track.truth[0], *track.truth.last().expect("two or more frames"));
    let closure = LoopClosure {
        motion: relative(&start, &last),
        covariance: Matrix3::from_diagonal(&Vector3::new(
            args.closure_sigma.powi(2),
            args.closure_sigma.powi(2),
            args.closure_sigma_yaw.powi(2),
        )),
    };
    let odometry = dead_reckon(&start, &motions);
    let mut rows = vec![Row { method: "odometry".into(), errors: absolute_errors(&odometry, &track.truth)?, iterations: 0 }];
    let mut estimates: Vec<(String, Vec<Pose2>)> = vec![("odometry".into(), odometry)];
    for (method, rs) in &covs {
        let graph = PoseGraph {
            start,
            motions: motions.clone(),
            covariances: rs.iter().map(|r| Matrix3::from_iterator(r.iter().copied())).collect(),
            closure: Some(closure.clone()),
        };
        let solution = solve(&graph).with_context(|| format!("loop-closing with the {method} covariances"))?;
        rows.push(Row { method: method.clone(), errors: absolute_errors(&solution.poses, &track.truth)?, iterations: solution.iterations });
        estimates.push((method.clone(), solution.poses));
    }

    if let Some(dir) = &args.out {
        write_tum(dir, &track.timestamps, &estimates)?;
    }
    if let Some(path) = &args.plot {
        let xy = |poses: &[Pose2]| poses.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>();
        let series: Vec<(String, Vec<(f64, f64)>)> = estimates.iter().map(|(m, p)| (m.clone(), xy(p))).collect();
        let title = format!("Loop-closed trajectories, {}", args.data.display());
        dice_plot::trajectories(path, &title, &xy(&track.truth), &series)?;
    }
    if args.json {
        let report = Report {
            model: run.path.display().to_string(),
            data: track.data.source.display().to_string(),
            closure: closure.motion,
            closure_sigma: args.closure_sigma,
            closure_sigma_yaw: args.closure_sigma_yaw,
            methods: rows,
        };
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", table(&rows));
        println!(
            "(APE: position error of each of the {} poses after frame 0, which is held at the truth; odometry: dead-reckoned, no loop closure)",
            rows[0].errors.n
        );
    }
    Ok(())
}

/// The comparison table: one row per method.
fn table(rows: &[Row]) -> String {
    let width = rows.iter().map(|r| r.method.len()).max().unwrap_or(8).max(8);
    let mut out = format!(
        "{:<width$} {:>12} {:>10} {:>10} {:>10} {:>10} {:>6}\n",
        "method", "APE mean (m)", "± s.e.", "RMSE", "max", "yaw (deg)", "steps"
    );
    for r in rows {
        let e = &r.errors;
        out += &format!(
            "{:<width$} {:>12.4} {:>10.4} {:>10.4} {:>10.4} {:>10.3} {:>6}\n",
            r.method,
            e.ape_mean,
            e.ape_standard_error,
            e.ape_rmse,
            e.ape_max,
            e.rotation_mean.to_degrees(),
            r.iterations
        );
    }
    out
}

/// Each trajectory as a TUM file `DIR/NAME.txt` (yaw about z), written atomically.
fn write_tum(dir: &Path, timestamps: &[f64], estimates: &[(String, Vec<Pose2>)]) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    for (method, poses) in estimates {
        let mut text = String::from(TRAJECTORY_HEADER);
        for (&t, p) in timestamps.iter().zip(poses) {
            text += &planar_pose_line(t, p[0], p[1], p[2]);
        }
        let path = dir.join(format!("{}.txt", file_name(method)));
        dice_data::atomic::write_atomic(&path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// A file name for a method label: `file:dir/cramer-rao.csv` becomes `file-cramer-rao`.
fn file_name(method: &str) -> String {
    match method.strip_prefix("file:") {
        Some(path) => format!("file-{}", Path::new(path).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()),
        None => method.to_string(),
    }
}
