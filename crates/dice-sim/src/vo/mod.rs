//! The downward-camera visual-odometry sensor of Sec. V, simulated: a camera
//! moves over a textured floor in the plane along a smooth closed loop, and a
//! real direct alignment ([`dice_vo::align`]) estimates each frame-to-frame
//! motion. Its error is whatever the alignment gets wrong; nothing here states
//! a noise model. Besides what is in view, the camera has what a real one has
//! and the alignment does not model: sensor noise, gain changes, an uncorrected
//! radial lens distortion and a bouncing height (a changing scale).
//!
//! Scenarios (the paper's test sets, Sec. V-D):
//! - `static`: textured floor, nothing moves;
//! - `white-wall`: stretches of blank floor along the path;
//! - `dynamic`: people (striped ellipses with a head) cross the view;
//! - `unseen-dynamic`: spinning checkerboard boxes cross the view faster, an
//!   appearance and motion no other scenario has.
//!
//! Output in `DIR`:
//! ```text
//! frames/NNNNNN.png   n + 1 frames (8-bit greyscale)
//! labels.csv          frame k ≥ 1 with the error e = z − z* of the motion from
//!                     frame k−1 to k (Δx, Δy in metres in frame k−1's axes, Δθ in
//!                     radians), timestamp, the true position x, y, and the
//!                     fractions of the frame `occluded` and `blank`, and its
//!                     `class`: occluded, blank (≥ 5 %) or clean, and the
//!                     `previous` frame k−1 (the pair the alignment read)
//! cramer-rao.csv      the alignment's own covariance σ̂²(JᵀJ)⁻¹ (covariance CSV)
//! robust-shift.csv    frame, d0, d1, d2: δ = z − z_robust, the measured motion
//!                     minus the alignment's robust re-estimate (Tukey's
//!                     biweight), in the units of e
//! tum/                the same sequence as TUM files: rgb.txt, rgb/ (hard links
//!                     to frames/), groundtruth.txt, estimate.txt (the measured
//!                     motions chained from the first true pose), and
//!                     cramer-rao.csv and robust-shift.csv keyed by the rgb/ names
//! ```

mod world;

use std::path::Path;

use dice_data::tum::{TRAJECTORY_HEADER, planar_pose_line};
use dice_vo::{AlignConfig, align};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use dice_core::se2::wrap_angle;
pub use world::{
    BlankPatch, CROSSING_GAP, Camera, Floor, FrameContent, Look, Occluder, Pose, Scene, closed_loop, occluders,
};

use crate::SimError;

/// Which of the paper's test situations to simulate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scenario {
    /// Textured floor, nothing moves.
    Static,
    /// Stretches of blank floor.
    WhiteWall,
    /// People cross the view.
    Dynamic,
    /// Spinning boxes cross the view (an occluder no other scenario has).
    UnseenDynamic,
}

/// Parameters of `dice simulate vo`.
#[derive(Clone, Debug)]
pub struct VoConfig {
    /// Measurements (frames − 1).
    pub n: usize,
    /// Seed of the path, occluders, blank patches and noise.
    pub seed: u64,
    /// Seed of the floor texture (the world); keep it fixed across data sets.
    pub floor_seed: u64,
    /// The scenario.
    pub scenario: Scenario,
    /// The camera.
    pub camera: Camera,
    /// Mean distance between frames, metres.
    pub step: f64,
    /// Frames per second (for timestamps).
    pub rate: f64,
    /// Frames between occluder crossings (`dynamic`, `unseen-dynamic`), drawn uniformly.
    pub crossing_gap: std::ops::Range<usize>,
}

impl Default for VoConfig {
    fn default() -> Self {
        Self {
            n: 600,
            seed: 0,
            floor_seed: 7,
            scenario: Scenario::Static,
            camera: Camera { width: 320, height: 240, gsd: 0.0025, noise: 0.01, distortion: 0.02, bounce: 0.004 },
            step: 0.02,
            rate: 30.0,
            crossing_gap: CROSSING_GAP,
        }
    }
}

/// One measurement: the frame it ends at and what the sensor made of it.
#[derive(Clone, Debug)]
pub struct Measurement {
    /// Index of the frame (≥ 1); the motion is from frame k−1 to k.
    pub k: usize,
    /// The measured motion z (m, m, rad).
    pub z: [f64; 3],
    /// The true motion z*.
    pub truth: [f64; 3],
    /// The alignment's Cramér–Rao covariance of z.
    pub cramer_rao: nalgebra::Matrix3<f64>,
    /// z minus the alignment's robust re-estimate of it (m, m, rad).
    pub robust_shift: [f64; 3],
    /// What frame k shows.
    pub content: FrameContent,
}

impl Measurement {
    /// e = z − z*, the angle wrapped.
    pub fn error(&self) -> [f64; 3] {
        [self.z[0] - self.truth[0], self.z[1] - self.truth[1], wrap_angle(self.z[2] - self.truth[2])]
    }
}

/// What `simulate_vo` reports.
#[derive(Clone, Debug)]
pub struct VoSummary {
    /// Measurements written.
    pub n: usize,
    /// RMS error per component over all measurements.
    pub rms: [f64; 3],
    /// RMS error per component over clean frames (no occluder, under 5 % blank), and their count.
    pub rms_clean: ([f64; 3], usize),
    /// Measurements with an occluder in view, and with over 5 % blank floor.
    pub occluded: usize,
    /// See `occluded`.
    pub blank: usize,
}

/// The scene, path and measurements of `cfg`; `save(k, frame)` is given every frame.
pub fn measure(
    cfg: &VoConfig,
    save: impl Fn(usize, &dice_vo::GreyImage) -> Result<(), SimError> + Sync,
) -> Result<(Scene, Vec<Pose>, Vec<Measurement>), SimError> {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let poses = closed_loop(cfg.n, cfg.step, &mut rng);
    let cam = cfg.camera;
    // The floor under the path, with the camera's half-diagonal to spare.
    let reach = poses.iter().map(|p| p.x.abs().max(p.y.abs())).fold(0.0, f64::max);
    let floor = Floor::new(
        cfg.floor_seed,
        cam.gsd,
        reach + 0.5 * cam.gsd * ((cam.width.pow(2) + cam.height.pow(2)) as f64).sqrt() + 0.05,
    );
    let patches = if cfg.scenario == Scenario::WhiteWall {
        // Two blank stretches per lap of the path, centred on it.
        let count = (2.0 * (cfg.n as f64 * cfg.step / (std::f64::consts::TAU * 2.0)).round().max(1.0)) as usize;
        (0..count)
            .map(|j| {
                let k = (((j as f64 + rng.random_range(0.2..0.8)) / count as f64) * cfg.n as f64) as usize;
                BlankPatch { centre: (poses[k].x, poses[k].y), radius: rng.random_range(0.4..0.6) }
            })
            .collect()
    } else {
        Vec::new()
    };
    let occ = match cfg.scenario {
        Scenario::Dynamic => occluders(cfg.n, cam.width, cam.height, false, cfg.crossing_gap.clone(), &mut rng),
        Scenario::UnseenDynamic => occluders(cfg.n, cam.width, cam.height, true, cfg.crossing_gap.clone(), &mut rng),
        _ => Vec::new(),
    };
    let scene = Scene { floor, patches, occluders: occ, seed: cfg.seed };
    let align_cfg = AlignConfig::default();
    let g = cam.gsd;
    let d = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(g, g, 1.0));
    // Chunks of consecutive frames, each rendered once (and the one before the chunk again).
    let chunks: Vec<(usize, usize)> = (0..=cfg.n).step_by(16).map(|a| (a, (a + 15).min(cfg.n))).collect();
    let per_chunk: Vec<Vec<Measurement>> = chunks
        .into_par_iter()
        .map(|(a, b)| {
            let first = a.saturating_sub(1);
            let frames: Vec<(dice_vo::GreyImage, FrameContent)> =
                (first..=b).map(|k| scene.render(&cam, &poses[k], k)).collect();
            for k in a..=b {
                save(k, &frames[k - first].0)?;
            }
            Ok((a.max(1)..=b)
                .map(|k| {
                    let (previous, current) = (&frames[k - 1 - first].0, &frames[k - first]);
                    let al = align(previous, &current.0, &align_cfg);
                    // ξ is in pixels of frame k−1's image axes: z = (g·tₓ, g·t_y, θ).
                    Measurement {
                        k,
                        z: [g * al.motion[0], g * al.motion[1], al.motion[2]],
                        truth: poses[k - 1].relative(&poses[k]),
                        cramer_rao: d * al.covariance * d,
                        robust_shift: [
                            g * (al.motion[0] - al.robust_motion[0]),
                            g * (al.motion[1] - al.robust_motion[1]),
                            al.motion[2] - al.robust_motion[2],
                        ],
                        content: current.1,
                    }
                })
                .collect())
        })
        .collect::<Result<_, SimError>>()?;
    Ok((scene, poses, per_chunk.into_iter().flatten().collect()))
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SimError + '_ {
    move |e| SimError::Io(path.to_path_buf(), e)
}

/// Simulates `cfg` into `out`.
pub fn simulate_vo(cfg: &VoConfig, out: &Path) -> Result<VoSummary, SimError> {
    if cfg.n < 10 {
        return Err(SimError::Invalid("--n must be at least 10 (the path is a closed loop)".into()));
    }
    crate::check_new_or_empty(out)?;
    let labels = out.join("labels.csv");
    let frames_dir = out.join("frames");
    let tum_rgb = out.join("tum/rgb");
    for d in [&frames_dir, &tum_rgb] {
        std::fs::create_dir_all(d).map_err(io(d))?;
    }
    let save = |k: usize, img: &dice_vo::GreyImage| {
        let path = frames_dir.join(format!("{k:06}.png"));
        let bytes: Vec<u8> = img.data.iter().map(|&v| (v * 255.0).round() as u8).collect();
        image::GrayImage::from_raw(img.width as u32, img.height as u32, bytes)
            .expect("sized")
            .save(&path)
            .map_err(|e| SimError::Io(path.clone(), std::io::Error::other(e)))?;
        let link = tum_rgb.join(format!("{k:06}.png"));
        let _ = std::fs::remove_file(&link);
        std::fs::hard_link(&path, &link).or_else(|_| std::fs::copy(&path, &link).map(drop)).map_err(io(&link))
    };
    let (_, poses, measurements) = measure(cfg, save)?;

    let f = |v: f64| format!("{v:e}");
    let mut csv = csv::Writer::from_writer(Vec::new());
    csv.write_record(["frame", "e0", "e1", "e2", "timestamp", "x", "y", "occluded", "blank", "class", "previous"])
        .expect("in memory");
    let header = ["frame", "cov_0_0", "cov_0_1", "cov_0_2", "cov_1_1", "cov_1_2", "cov_2_2"];
    let mut cr = csv::Writer::from_writer(Vec::new());
    cr.write_record(header).expect("in memory");
    let mut cr_tum = csv::Writer::from_writer(Vec::new());
    cr_tum.write_record(header).expect("in memory");
    let mut shift = csv::Writer::from_writer(Vec::new());
    shift.write_record(["frame", "d0", "d1", "d2"]).expect("in memory");
    let mut shift_tum = csv::Writer::from_writer(Vec::new());
    shift_tum.write_record(["frame", "d0", "d1", "d2"]).expect("in memory");
    for m in &measurements {
        let e = m.error();
        let name = format!("frames/{:06}.png", m.k);
        let p = &poses[m.k];
        let (occluded, blank) = (m.content.occluded, m.content.blank);
        csv.write_record([
            name.clone(),
            f(e[0]),
            f(e[1]),
            f(e[2]),
            f(m.k as f64 / cfg.rate),
            f(p.x),
            f(p.y),
            f(occluded),
            f(blank),
            m.content.class().into(),
            format!("frames/{:06}.png", m.k - 1),
        ])
        .expect("in memory");
        let c = &m.cramer_rao;
        let upper = [c[(0, 0)], c[(0, 1)], c[(0, 2)], c[(1, 1)], c[(1, 2)], c[(2, 2)]].map(f);
        cr.write_record(std::iter::once(name.clone()).chain(upper.iter().cloned())).expect("in memory");
        cr_tum.write_record(std::iter::once(format!("rgb/{:06}.png", m.k)).chain(upper)).expect("in memory");
        let d = m.robust_shift.map(f);
        shift.write_record(std::iter::once(name).chain(d.iter().cloned())).expect("in memory");
        shift_tum.write_record(std::iter::once(format!("rgb/{:06}.png", m.k)).chain(d)).expect("in memory");
    }
    let write = |path: &Path, bytes: &[u8]| dice_data::atomic::write_atomic(path, bytes).map_err(io(path));
    write(&out.join("cramer-rao.csv"), &cr.into_inner().expect("in memory"))?;
    write(&out.join("tum/cramer-rao.csv"), &cr_tum.into_inner().expect("in memory"))?;
    write(&out.join("robust-shift.csv"), &shift.into_inner().expect("in memory"))?;
    write(&out.join("tum/robust-shift.csv"), &shift_tum.into_inner().expect("in memory"))?;

    // TUM files: poses with yaw about z, and the measured motions chained from the first true pose.
    let tum_pose = |t: f64, p: &Pose| planar_pose_line(t, p.x, p.y, p.theta);
    let stamp = |k: usize| k as f64 / cfg.rate;
    // Marked as a downward camera, so that its planar motion is read in the camera's own axes.
    let mut rgb = format!("# timestamp filename\n{}\n", dice_data::tum::CameraMount::DOWN_MARKER);
    let mut truth = String::from(TRAJECTORY_HEADER);
    let mut estimate = truth.clone();
    let mut chained = poses[0];
    for (k, p) in poses.iter().enumerate() {
        rgb += &format!("{:.6} rgb/{k:06}.png\n", stamp(k));
        truth += &tum_pose(stamp(k), p);
        if k > 0 {
            chained = chained.compose(&measurements[k - 1].z);
        }
        estimate += &tum_pose(stamp(k), &chained);
    }
    write(&out.join("tum/rgb.txt"), rgb.as_bytes())?;
    write(&out.join("tum/groundtruth.txt"), truth.as_bytes())?;
    write(&out.join("tum/estimate.txt"), estimate.as_bytes())?;
    write(&labels, &csv.into_inner().expect("in memory"))?;

    let rms = |set: &[&Measurement]| {
        let mut s = [0.0; 3];
        for m in set {
            for (a, e) in s.iter_mut().zip(m.error()) {
                *a += e * e / set.len().max(1) as f64;
            }
        }
        s.map(f64::sqrt)
    };
    let all: Vec<&Measurement> = measurements.iter().collect();
    let clean: Vec<&Measurement> = measurements.iter().filter(|m| m.content.class() == "clean").collect();
    Ok(VoSummary {
        n: cfg.n,
        rms: rms(&all),
        rms_clean: (rms(&clean), clean.len()),
        occluded: measurements.iter().filter(|m| m.content.occluded > 0.0).count(),
        blank: measurements.iter().filter(|m| m.content.blank >= 0.05).count(),
    })
}
