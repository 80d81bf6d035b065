//! `dice predict --bag`: a ROS 2 bag written back with dice's covariance of each
//! odometry step as that message's twist covariance, on a topic of its own.
//!
//! dice's R is the covariance of one step's motion error, from frame k − 1 to frame k
//! (the later frame predicts it, Sec. V-A). An odometry message whose stamp is
//! associated with frame k (nearest stamps within `--max-time-difference`, as
//! `labels` associates) while the one before it is associated with frame k − 1 gets
//! R_k / Δt² as its twist covariance, Δt the time between the two messages: the
//! velocity the step implies, in the step's own axes, has that covariance. The pose
//! covariance is left as the odometry wrote it.

use std::path::Path;

use anyhow::{Context, Result, bail};
use dice_data::bag_out::{copy_with_twist_covariances, scan_odometry};
use dice_eval::sequence::stationary_covariance;
use dice_train::{Combination, Predictor};
use nalgebra::DMatrix;

use crate::cli::{BagCompression, Predict};

/// The variance written for the twist components a planar model does not observe
/// (z, rotation about x and y): large, so that a filter fusing them learns nothing.
pub const UNOBSERVED_VARIANCE: f64 = 1e6;

/// Frames predicted at a time, as `dice predict` predicts a data set (so that a frame
/// gets the same R from the bag as from its file).
const CHUNK: usize = dice_train::Predictor::CHUNK;

pub fn predict_bag(args: &Predict, bag: &Path, predictor: &Predictor) -> Result<()> {
    let (image_topic, odometry_topic, output) = (
        args.image_topic.as_deref().expect("clap requires it"),
        args.odometry_topic.as_deref().expect("clap requires it"),
        args.output.as_deref().expect("clap requires it"),
    );
    let new_topic = args.dice_topic.clone().unwrap_or_else(|| format!("{odometry_topic}/dice"));
    // What is refused before the bag is read.
    if args.data_options.frames.is_some() {
        bail!("--frames selects samples of a data set; --bag predicts every odometry message of the bag");
    }
    if predictor.target() == dice_train::Target::ErrorLessShift {
        bail!(
            "--bag: the run was trained on e − δ (model.json's target is error_less_shift): each of its methods adds \
             the frame's δδᵀ, and a bag holds no robust shifts"
        );
    }
    let (bound, shift) = predictor.method_inputs();
    if bound || shift {
        bail!(
            "--bag: the method {} takes each frame's {}, which a bag does not hold; give --method {}",
            predictor.method().name(),
            if bound { "Cramér–Rao bound" } else { "robust shift" },
            Combination::Dice.name()
        );
    }
    let p = predictor.p();
    if p != 3 && p != 6 {
        bail!("--bag: the model predicts {p}×{p} covariances; a twist covariance takes planar (3) or 6-DoF (6) ones");
    }
    // The bag's folder: a rosbag2 folder holds one .mcap, which another would make unreadable.
    let input = dice_data::atomic::resolved(bag)?;
    let folder = match input.parent() {
        Some(parent) if input.is_file() && parent.join("metadata.yaml").is_file() => parent.to_path_buf(),
        _ => input.clone(),
    };
    let out = dice_data::atomic::resolved(output)?;
    if out == input || out.starts_with(&folder) {
        bail!("-o {}: is the bag it reads, or inside its folder; write the new bag elsewhere", output.display());
    }
    // An MCAP writer seeks back to finish its records: a pipe or a device cannot take it.
    if std::fs::metadata(output).is_ok_and(|m| !m.is_file()) {
        bail!(
            "-o {}: not a regular file; a bag is written with seeks (its chunks point back into it), so write it \
             to a file",
            output.display()
        );
    }
    check_topic_name(&new_topic)?;
    // The run's reading options: a contradicting --camera-mount or --full-motion is refused.
    let options = super::read_options_for_run(&args.data_options, predictor, None)?;
    if p == 3 && options.mount == Some(dice_data::tum::CameraMount::Down) {
        eprintln!(
            "warning: the bag is read as a downward camera's (--camera-mount down, or the run's mount): planar errors \
             in the camera's own x, y and yaw about its optical axis, not REP 103's forward, left and yaw about up; \
             the twist covariance is in those axes"
        );
    }

    // Pass 1: every frame predicted, chunk by chunk, and the odometry's stamps.
    let (h, w) = predictor.input_shape();
    let pair = predictor.input_frames() == 2;
    let (mut stamps, mut covariances) = (Vec::new(), Vec::new());
    let (mut inputs, mut previous): (Vec<f32>, Option<Vec<f32>>) = (Vec::new(), None);
    let batch = args.run.batch_size;
    let predict_chunk = |inputs: &mut Vec<f32>, covariances: &mut Vec<DMatrix<f64>>| -> Result<()> {
        if inputs.is_empty() {
            return Ok(());
        }
        let covs = predictor.predict_input(inputs, batch)?;
        let carry_over = covs.carry_over;
        let covs = covs.guarded.map_or(covs.dice, |(g, _)| g);
        for (k, r) in covs.into_iter().enumerate() {
            // A sequence model's R is the covariance of e_i − A_i e_{i−1}; a bag's consumer
            // takes each step's error as independent, so it gets the marginal along the
            // stream, P_i = A_i P_{i−1} A_iᵀ + R_i, from the stationary covariance of the
            // first frame's (A, R).
            let r = match (carry_over.get(k), covariances.last()) {
                (Some(a), Some(last)) => a * last * a.transpose() + r,
                (Some(a), None) => stationary_covariance(a, &r),
                (None, _) => r,
            };
            covariances.push(predictor.combine(r, None, None)?);
        }
        inputs.clear();
        Ok(())
    };
    let file = dice_data::bag::mcap_file(bag)?;
    let limit =
        dice_data::bag::frame_limit(std::fs::metadata(&file).with_context(|| format!("{}", file.display()))?.len());
    let pb = crate::progress::counter("frames");
    let scan = scan_odometry(bag, image_topic, odometry_topic, |t, bytes| {
        let frame = dice_data::frames::frame_from_bytes(&bytes, h, w, limit).map_err(|m| {
            dice_data::FileError::File(bag.to_path_buf(), format!("topic {image_topic}, frame at {t} s: {m}"))
        })?;
        inputs.extend_from_slice(&frame);
        if pair {
            inputs.extend_from_slice(previous.as_deref().unwrap_or(&frame));
            previous = Some(frame);
        }
        stamps.push(t);
        pb.inc(1);
        if stamps.len() % CHUNK == 0 {
            predict_chunk(&mut inputs, &mut covariances)
                .map_err(|e| dice_data::FileError::File(bag.to_path_buf(), e.to_string()))?;
        }
        Ok(())
    })?;
    predict_chunk(&mut inputs, &mut covariances)?;
    pb.finish_and_clear();

    // Each odometry message's frame, and the step it ends.
    if let Some(existing) = scan.topics.iter().find(|t| **t == new_topic) {
        bail!("--dice-topic {existing}: the bag has that topic already; a new topic needs a name of its own");
    }
    let max_difference = options.max_difference;
    let odometry_stamps: Vec<f64> = scan.odometry.iter().map(|&(_, t)| t).collect();
    let frame_of: std::collections::HashMap<usize, usize> =
        dice_data::tum::associate(&odometry_stamps, &stamps, max_difference).into_iter().collect();
    let mut twist = std::collections::HashMap::new();
    for i in 1..scan.odometry.len() {
        let (Some(&k), Some(&before)) = (frame_of.get(&i), frame_of.get(&(i - 1))) else { continue };
        let dt = scan.odometry[i].1 - scan.odometry[i - 1].1;
        if k >= 1 && before == k - 1 && dt > 0.0 {
            twist.insert(scan.odometry[i].0, twist_covariance(&covariances[k], dt));
        }
    }
    if twist.is_empty() {
        bail!(
            "{}: none of the {} messages of {odometry_topic} ends a step between two consecutive frames of {image_topic} \
             ({} frames; stamps associated within {max_difference} s, --max-time-difference): nothing to write",
            bag.display(),
            scan.odometry.len(),
            stamps.len()
        );
    }

    // Pass 2: the copy, record by record, into a temporary file renamed into place.
    let compression = match args.compression {
        BagCompression::Zstd => Some(dice_data::bag_out::Compression::Zstd),
        BagCompression::Lz4 => Some(dice_data::bag_out::Compression::Lz4),
        BagCompression::None => None,
    };
    let mut failure = None;
    let mut added = 0;
    dice_data::atomic::write_atomic_with(output, |file| {
        match copy_with_twist_covariances(bag, &scan, odometry_topic, &new_topic, compression, file, |n| {
            twist.get(&n).copied()
        }) {
            Ok(n) => {
                added = n;
                Ok(())
            }
            Err(e) => {
                failure = Some(e);
                Err(std::io::Error::other("copying the bag failed"))
            }
        }
    })
    .map_err(|e| failure.take().map_or_else(|| anyhow::Error::new(e), anyhow::Error::new))
    .with_context(|| format!("writing {}", output.display()))?;
    eprintln!(
        "wrote {}: every record of {} and {added} messages on {new_topic} (of {} on {odometry_topic}; the others end no \
         step between consecutive frames)",
        output.display(),
        bag.display(),
        scan.odometry.len()
    );
    Ok(())
}

/// Fails unless `name` is a ROS 2 topic name: `/`-separated tokens of letters, digits
/// and underscores, none empty or starting with a digit (the ROS 2 naming rules, less
/// the `~` and `{}` substitutions, which a bag's recorded names never hold).
fn check_topic_name(name: &str) -> Result<()> {
    let body = name.strip_prefix('/').unwrap_or(name);
    let token_ok = |t: &str| {
        t.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
            && t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
    };
    if body.is_empty() || !body.split('/').all(token_ok) {
        bail!("--dice-topic `{name}`: not a ROS 2 topic name (`/`-separated letters, digits and underscores)");
    }
    Ok(())
}

/// The twist covariance (ROS's 6×6, row-major: x, y, z, rotation about x, y, z) of a
/// step whose motion error has covariance `r` over `dt` seconds: r / Δt², a planar
/// (x, y, yaw) model's in rows and columns 0, 1 and 5 and [`UNOBSERVED_VARIANCE`] on the
/// diagonal of the others; a 6-DoF (translation, rotation vector) model's whole.
pub fn twist_covariance(r: &DMatrix<f64>, dt: f64) -> [f64; 36] {
    let index: &[usize] = if r.nrows() == 3 { &[0, 1, 5] } else { &[0, 1, 2, 3, 4, 5] };
    let mut c = [0.0; 36];
    for k in 0..6 {
        c[7 * k] = UNOBSERVED_VARIANCE;
    }
    for (a, &i) in index.iter().enumerate() {
        for (b, &j) in index.iter().enumerate() {
            c[6 * i + j] = r[(a, b)] / (dt * dt);
        }
    }
    c
}
