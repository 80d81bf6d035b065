//! `dice trajectory`: the loop-closure experiment of Sec. V-F. The sequence's
//! odometry (the relative motions of its estimate) is closed onto the true
//! motion from the first frame to the last with each method's covariances
//! (Eq. 17, [`dice_eval::trajectory::close_loops`]), and each result is scored
//! against the ground truth (Table II).

use std::path::Path;

use anyhow::{Context, Result, bail};
use dice_data::tum::{TRAJECTORY_HEADER, Track, planar_pose_line, pose_line};
use dice_eval::baseline::Method;
use dice_eval::trajectory::{ChainNoise, ClosedLoop, GraphPose, Pose2, Pose3, Stop, TrajectoryErrors, close_loops};
use dice_train::Predictor;
use serde::Serialize;

use crate::cli::{Compute, Trajectory};

#[derive(Serialize)]
struct Row<'a> {
    method: &'a str,
    #[serde(flatten)]
    errors: &'a TrajectoryErrors,
    /// Gauss–Newton steps (0 for the dead-reckoned odometry).
    iterations: usize,
    /// Whether Eq. 17 was solved to its optimum (the odometry: nothing to solve).
    converged: bool,
    /// Why the solve stopped: converged, line search failed, iteration limit, or
    /// none (the odometry).
    stop: &'static str,
}

/// A solve's [`Stop`] as the report names it.
fn stop_name(stop: Option<Stop>) -> &'static str {
    match stop {
        None => "none",
        Some(Stop::Converged) => "converged",
        Some(Stop::LineSearchFailed { .. }) => "line search failed",
        Some(Stop::IterationLimit) => "iteration limit",
    }
}

#[derive(Serialize)]
struct Report<'a> {
    model: String,
    data: String,
    /// s*, the true motion from the first frame to the last: (x, y, yaw), or with
    /// --full-motion (x, y, z, qx, qy, qz, qw).
    closure: Vec<f64>,
    closure_sigma: f64,
    closure_sigma_yaw: f64,
    methods: Vec<Row<'a>>,
}

/// A pose's line in a TUM trajectory file.
trait TumPose {
    fn tum_line(&self, t: f64) -> String;
}

impl TumPose for Pose2 {
    fn tum_line(&self, t: f64) -> String {
        planar_pose_line(t, self[0], self[1], self[2])
    }
}

impl TumPose for Pose3 {
    fn tum_line(&self, t: f64) -> String {
        pose_line(t, self)
    }
}

pub fn trajectory(args: Trajectory, compute: &Compute) -> Result<()> {
    let methods = super::parse_methods(&args.scoring.baseline)?;
    if !(args.closure_sigma > 0.0 && args.closure_sigma_yaw > 0.0) {
        bail!("--closure-sigma and --closure-sigma-yaw must be positive");
    }
    let predictor = super::open_predictor(&args.scoring.run, compute)?;
    let sequence = dice_data::dataset::sequence_of_index(&args.scoring.data).unwrap_or(&args.scoring.data);
    if !dice_data::tum::is_sequence(sequence) {
        bail!(
            "{}: no rgb.txt (nor KITTI's times.txt and poses.txt); `dice trajectory` needs a sequence: TUM (rgb.txt, groundtruth.txt, estimate.txt, as `dice simulate vo` writes in OUT/tum) or KITTI",
            args.scoring.data.display()
        );
    }
    // Where the outputs go, checked before any work: never into the sequence or the run.
    let inputs = [sequence, args.scoring.run.model.as_path()];
    let resolved = dice_data::atomic::resolved;
    let dirs: Vec<(&str, &Path)> = [("--out", &args.out), ("--g2o", &args.g2o)]
        .into_iter()
        .filter_map(|(f, d)| Some((f, d.as_deref()?)))
        .collect();
    for (flag, dir) in &dirs {
        let clash =
            args.plot.as_deref().map(resolved).transpose()?.filter(|p| resolved(dir).is_ok_and(|d| p.starts_with(d)));
        if clash.is_some() {
            bail!("--plot lies in {flag} {}: give each output a place of its own", dir.display());
        }
    }
    if let [(_, a), (_, b)] = dirs.as_slice()
        && resolved(a)? == resolved(b)?
    {
        bail!("--out and --g2o are one folder, {}: give each its own", a.display());
    }
    for (flag, dir) in [("--out", &args.out), ("--g2o", &args.g2o)] {
        if let Some(dir) = dir {
            dice_data::atomic::prepare_output_dir(dir, &inputs)
                .map_err(|e| anyhow::anyhow!("{flag} {}: {e}", dir.display()))?;
        }
    }
    if let Some(path) = &args.plot {
        super::refuse_inside_run("--plot", path, &args.scoring.run.model)?;
        // The folder it goes into is checked now, not after the loop is closed.
        let folder = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        if !folder.is_dir() {
            bail!("--plot {}: the folder {} does not exist", path.display(), folder.display());
        }
    }
    let options = super::read_options_for_run(&args.data_options, &predictor, Some(&args.scoring.data))?;
    let (s, r) = (args.closure_sigma, args.closure_sigma_yaw);
    if options.motion == dice_data::tum::MotionError::Full {
        let track = dice_data::tum::read_full_track(sequence, &options)?;
        close_and_report(&args, &predictor, &methods, track, [s, s, s, r, r, r])
    } else {
        let track = dice_data::tum::read_planar_track(sequence, &options)?;
        close_and_report(&args, &predictor, &methods, track, [s, s, r])
    }
}

/// Closes the loop of `track` with each method's covariances and writes what was asked.
fn close_and_report<P: GraphPose<D> + TumPose, const D: usize>(
    args: &Trajectory,
    predictor: &Predictor,
    methods: &[Method],
    track: Track<P>,
    sigma: [f64; D],
) -> Result<()> {
    predictor.check_dimension(&track.data)?;
    // constant+ar1, a carry-over network and a file with a carry-over close the loop
    // with it (the whitened residuals), not with per-frame covariances alone, which
    // would treat their errors as independent. The chain's first motion starts its
    // run: A_1 = 0.
    let (covs, carry_over) =
        predictor.method_covariances_and_carry_over(&track.data, methods, args.scoring.run.batch_size)?;
    let chain_noise = covs
        .into_iter()
        .map(|(label, rs)| {
            Ok(if label == Method::ConstantAr1.label() {
                ChainNoise::constant_ar1(label, &predictor.constant_ar1()?, rs.len())
            } else if let Some(a) = carry_over.get(&label) {
                ChainNoise { method: label, covariances: rs, carry_over: a.clone() }
            } else {
                ChainNoise::independent((label, rs))
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let (closure, loops) = close_loops(&track.truth, &track.estimate, sigma, &chain_noise)?;

    if let Some(dir) = &args.out {
        write_tum(dir, &track.timestamps, &track.truth, &loops)?;
    }
    if let Some(dir) = &args.g2o {
        write_g2o(dir, &loops)?;
    }
    if let Some(path) = &args.plot {
        let xy = |poses: &[P]| poses.iter().map(|p| (p.position().x, p.position().y)).collect::<Vec<_>>();
        let series: Vec<(String, Vec<(f64, f64)>)> = loops.iter().map(|l| (l.method.clone(), xy(&l.poses))).collect();
        let title = format!("Loop-closed trajectories, {}", args.scoring.data.display());
        dice_plot::trajectories(path, &title, &xy(&track.truth), &series)?;
    }
    let rows: Vec<Row> = loops
        .iter()
        .map(|l| Row {
            method: &l.method,
            errors: &l.errors,
            iterations: l.iterations,
            converged: l.stop.is_none_or(|s| s.converged()),
            stop: stop_name(l.stop),
        })
        .collect();
    for r in rows.iter().filter(|r| !r.converged) {
        eprintln!(
            "warning: Eq. 17 with the {} covariances did not converge ({} after {} steps): its row scores the last \
             accepted poses",
            r.method, r.stop, r.iterations
        );
    }
    if args.scoring.json {
        let report = Report {
            model: predictor.run().path.display().to_string(),
            data: track.data.source.display().to_string(),
            closure: P::fields(&closure.motion),
            closure_sigma: args.closure_sigma,
            closure_sigma_yaw: args.closure_sigma_yaw,
            methods: rows,
        };
        crate::out::line(serde_json::to_string_pretty(&report)?)?;
    } else {
        crate::out::line(table(&rows, if D == 3 { "yaw (deg)" } else { "rot (deg)" }).trim_end())?;
        crate::out::line(format!(
            "(APE: position error of each of the {} poses after frame 0, which is held at the truth; odometry: dead-reckoned, no loop closure)",
            rows[0].errors.n
        ))?;
    }
    Ok(())
}

/// The comparison table: one row per method.
fn table(rows: &[Row], rotation: &str) -> String {
    let width = rows.iter().map(|r| r.method.len()).max().unwrap_or(8).max(8);
    let mut out = format!(
        "{:<width$} {:>12} {:>10} {:>10} {:>10} {:>10} {:>6}\n",
        "method", "APE mean (m)", "± s.e.", "RMSE", "max", rotation, "steps"
    );
    for r in rows {
        let e = r.errors;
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

/// Each trajectory as a TUM file `DIR/NAME.txt` (planar poses with the yaw as a rotation
/// about z, or the poses in space), and the truth as `DIR/groundtruth.txt` at the stamps of frames 1 … N,
/// without frame 0, which every method holds at the truth: `evo_ape`, which pairs
/// poses by stamp, then scores the N poses dice's APE scores. Written atomically.
fn write_tum<P: TumPose, const D: usize>(
    dir: &Path,
    timestamps: &[f64],
    truth: &[P],
    loops: &[ClosedLoop<P, D>],
) -> Result<()> {
    let names = distinct_file_names(loops.iter().map(|l| l.method.as_str()));
    let write = |name: &str, stamps: &[f64], poses: &[P]| -> Result<()> {
        let mut text = String::from(TRAJECTORY_HEADER);
        for (&t, p) in stamps.iter().zip(poses) {
            text += &p.tum_line(t);
        }
        let path = dir.join(format!("{name}.txt"));
        dice_data::atomic::write_atomic(&path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))
    };
    for (l, name) in loops.iter().zip(names) {
        write(&name, timestamps, &l.poses)?;
    }
    write("groundtruth", &timestamps[1..], &truth[1..])
}

/// Each method's pose graph as `DIR/NAME.g2o`, with the names of [`write_tum`], written atomically.
fn write_g2o<P: GraphPose<D>, const D: usize>(dir: &Path, loops: &[ClosedLoop<P, D>]) -> Result<()> {
    let names = distinct_file_names(loops.iter().map(|l| l.method.as_str()));
    for (l, name) in loops.iter().zip(names) {
        let Some(graph) = &l.graph else { continue };
        // Errors carried over couple three poses a term, which g2o's edges cannot hold:
        // such a graph goes into dice's line format (PoseGraph::to_carry_over_text).
        let (path, text) = if graph.carry_over.is_empty() {
            (dir.join(format!("{name}.g2o")), graph.to_g2o()?)
        } else {
            (dir.join(format!("{name}.carry-over.txt")), graph.to_carry_over_text())
        };
        dice_data::atomic::write_atomic(&path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// A file name for each method label, distinct: `file:dir/covs.csv` becomes
/// `file-covs`, and a second `file:` baseline of that file name `file-covs-2`.
fn distinct_file_names<'m>(methods: impl Iterator<Item = &'m str>) -> Vec<String> {
    let mut used = std::collections::HashSet::new();
    methods
        .map(|m| {
            let base = match m.strip_prefix("file:") {
                Some(path) => format!("file-{}", Path::new(path).file_stem().unwrap_or_default().to_string_lossy()),
                None => m.to_string(),
            };
            (1..).map(|k| if k == 1 { base.clone() } else { format!("{base}-{k}") }).find(|n| used.insert(n.clone()))
        })
        .map(|n| n.expect("an unused name"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_baselines_of_one_file_name_get_two_trajectory_files() {
        let names = distinct_file_names(
            ["dice", "file:a/covs.csv", "file:b/covs.csv", "file:c/covs-2.csv", "file:covs.csv"].into_iter(),
        );
        assert_eq!(names, ["dice", "file-covs", "file-covs-2", "file-covs-2-2", "file-covs-3"]);
    }
}
