//! The command line (docs/guide.md, "Commands"). Flags override the config file.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use dice_data::split::FrameSelection;
use dice_train::Combination;

use crate::backend::Backend;

/// Learn a sensor's noise model from its raw data (DICE, Liu et al., ICRA 2018).
#[derive(Parser, Debug)]
#[command(name = "dice", version, about, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
    #[command(flatten)]
    pub compute: Compute,
}

/// Where the network runs.
#[derive(Args, Debug, Clone)]
pub struct Compute {
    /// Backend for the network: flex or ndarray on the CPU, or wgpu or cuda on a GPU (a
    /// build with the `wgpu` or `cuda` cargo feature).
    #[arg(long, global = true, value_enum, default_value = "flex")]
    pub backend: Backend,
    /// Worker threads (0: one per core; at most 1024, each thread costs memory).
    #[arg(long, global = true, default_value_t = 0,
          value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(0..=1024))]
    pub threads: usize,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Generate a simulated data set.
    #[command(subcommand)]
    Simulate(Simulate),
    /// Train a model on a labelled data set or TUM sequence.
    Train(Train),
    /// Continue training a model on new data, into a new run directory.
    FineTune(FineTune),
    /// Score a model and baselines on a data set.
    Eval(Eval),
    /// Write predicted covariances (CSV) for frames or data sets.
    Predict(Predict),
    /// Loop-close a TUM sequence's odometry with each method's covariances (Eq. 17)
    /// and report the absolute position error (Table II).
    Trajectory(Trajectory),
    /// Draw a run's training curves (NLL and KLD per epoch) as a PNG.
    PlotTraining(PlotTraining),
    /// Write the labels dice would train on (labels.csv: frame, previous, timestamp,
    /// e0 …) for a labelled data set or a TUM sequence.
    Labels(Labels),
    /// Write a trained model as one ONNX graph (the network, its LDL head and the
    /// error scaling), for ONNX Runtime or any other runtime.
    Export(Export),
}

#[derive(Args, Debug)]
pub struct Export {
    /// Run directory of the trained model.
    #[arg(long)]
    pub model: PathBuf,
    /// The ONNX file to write (atomically): input `image`, float32 N×C×H×W in [0, 1]
    /// at the network's input size; output `covariance`, float32 N×p×p in the data's
    /// units; an ensemble's is the mean of its members'; a sequence model's second output
    /// `carry_over`, N×p×p, each frame's A_i. The guard stays in dice.
    #[arg(long)]
    pub onnx: PathBuf,
    /// Export this method instead of the run's own (model.json's `method`, as `predict
    /// --method`): with the bound, a second input `cramer_rao`, float32 N×p×p, each frame's
    /// Cramér–Rao bound B from the odometry, and the output ½(R + c·B), c the factor the run
    /// fitted at training; with the shift (`dice+cramer-rao+shift`, and every method of a
    /// run trained on e − δ), an input `robust_shift`, float32 N×p, each frame's δ, and δδᵀ
    /// added.
    #[arg(long, value_name = "METHOD", value_parser = parse_method)]
    pub method: Option<Combination>,
}

#[derive(Args, Debug)]
pub struct Labels {
    /// The labelled data set, sequence (TUM, KITTI, EuRoC) or ROS 2 bag (an .mcap
    /// file, or a rosbag2 directory holding one) to read.
    #[arg(long)]
    pub data: PathBuf,
    /// Write the CSV to this file (atomically) instead of stdout. Frame paths are
    /// relative to the data set, so `-o DATA/labels.csv` makes DATA a labelled data set.
    /// For a bag it is required: the frames are written beside it, in `frames/`.
    #[arg(long, short)]
    pub output: Option<PathBuf>,
    /// For a bag: the topic of the camera's images (sensor_msgs/msg/Image or CompressedImage).
    #[arg(long)]
    pub image_topic: Option<String>,
    /// For a bag: the topic of the ground-truth poses (geometry_msgs/msg/PoseStamped,
    /// nav_msgs/msg/Odometry or geometry_msgs/msg/TransformStamped).
    #[arg(long)]
    pub groundtruth_topic: Option<String>,
    /// For a bag: the topic of the estimated poses (the same types).
    #[arg(long)]
    pub estimate_topic: Option<String>,
    #[command(flatten)]
    pub data_options: DataOptions,
}

#[derive(Args, Debug)]
pub struct PlotTraining {
    /// The run directory.
    pub run: PathBuf,
    /// The PNG to write (default: RUN/training.png).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Subcommand, Debug)]
pub enum Simulate {
    /// The light sensor of the paper's Sec. IV.
    Light(SimulateLight),
    /// A downward camera over a textured floor and its visual odometry (Sec. V).
    Vo(SimulateVo),
}

/// The scenarios of `dice simulate vo` (the paper's test sets, Sec. V-D).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum VoScenario {
    /// Textured floor, nothing moves.
    Static,
    /// Stretches of blank floor.
    WhiteWall,
    /// People cross the view.
    Dynamic,
    /// Spinning boxes cross the view, unlike anything in the other scenarios.
    UnseenDynamic,
}

#[derive(Args, Debug)]
pub struct SimulateVo {
    /// Output directory (labels.csv, frames/, cramer-rao.csv, tum/).
    #[arg(long)]
    pub out: PathBuf,
    /// What happens in view.
    #[arg(long, value_enum, default_value = "static")]
    pub scenario: VoScenario,
    /// Number of measurements (frames − 1).
    #[arg(long, default_value_t = 600)]
    pub n: usize,
    /// Seed of the path, occluders, blank patches and sensor noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Seed of the floor texture; keep it the same for training and test sets.
    #[arg(long, default_value_t = 7)]
    pub floor_seed: u64,
    /// Radial lens distortion k the alignment does not model: a pixel at a fraction ρ
    /// of the half-diagonal sees the floor (1 + k ρ²) times farther out (a bias).
    #[arg(long, default_value_t = 0.02, value_parser = finite)]
    pub lens_distortion: f64,
    /// Frames between one occluder crossing and the next (`dynamic`, `unseen-dynamic`),
    /// drawn uniformly from MIN..MAX (MAX excluded); a smaller gap gives more crossings.
    #[arg(long, value_name = "MIN..MAX", default_value = "100..220", value_parser = frame_range)]
    pub crossing_gap: std::ops::Range<usize>,
}

#[derive(Args, Debug)]
pub struct SimulateLight {
    /// Output directory (labels.csv, frames/, map.png).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of samples.
    #[arg(long, default_value_t = 1000)]
    pub n: usize,
    /// Seed of positions and errors.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Seed of the map; keep it the same for training and test sets.
    #[arg(long, default_value_t = 7)]
    pub map_seed: u64,
    /// Side of the square map, in cells of 1 cm.
    #[arg(long, default_value_t = 512)]
    pub map_size: usize,
}

/// A bag's chunk compression (`predict --compression`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BagCompression {
    /// Zstandard (the ROS 2 default for MCAP).
    Zstd,
    /// LZ4.
    Lz4,
    /// None.
    None,
}

/// A camera's mounting (`--camera-mount`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Mount {
    /// An optical camera looking ahead (TUM, KITTI, EuRoC).
    Forward,
    /// A camera looking down at the floor (`dice simulate vo`).
    Down,
}

impl From<Mount> for dice_data::tum::CameraMount {
    fn from(m: Mount) -> Self {
        match m {
            Mount::Forward => Self::Forward,
            Mount::Down => Self::Down,
        }
    }
}

/// Options for reading a data set.
#[derive(Args, Debug, Clone)]
pub struct DataOptions {
    /// For TUM sequences: full 6-DoF errors instead of planar (x, y, yaw) (for `eval`,
    /// `predict` and `trajectory`, as the run was trained unless given).
    #[arg(long)]
    pub full_motion: bool,
    /// For TUM sequences: largest timestamp difference for an association, seconds
    /// (default: 0.02, or for `eval`, `predict` and `trajectory` the run's, as run.json
    /// records it; another value overrides it, with a note).
    #[arg(long, value_parser = positive)]
    pub max_time_difference: Option<f64>,
    /// For TUM sequences: the estimated trajectory (default: estimate.txt, or the one estimate*.txt).
    #[arg(long)]
    pub estimate: Option<PathBuf>,
    /// For sequences (TUM, KITTI): how the camera is mounted, which says what planar motion is
    /// (forward: an optical camera looking ahead, ground axes forward = z, left = −x,
    /// up = −y; down: the camera's own x, y and the yaw about its z). Default: for `eval`,
    /// `predict` and `trajectory` the run's (run.json), else down for the sequences
    /// `dice simulate vo` writes (marked in rgb.txt), else forward.
    #[arg(long, value_enum)]
    pub camera_mount: Option<Mount>,
    /// Only the samples A..B (0-based, B excluded; `A..` or `..B` leave an end open;
    /// several ranges separated by commas): labels.csv's rows, or a sequence's motions
    /// (sample i ends at associated frame i + 1), so that one recording can be trained
    /// on in part and scored on the rest. `trajectory` takes one range.
    #[arg(long, value_name = "A..B")]
    pub frames: Option<FrameSelection>,
}

/// Training flags shared by `train` and `fine-tune`.
#[derive(Args, Debug, Clone)]
pub struct TrainFlags {
    /// Training data set (overrides the config's `data`).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Epochs (overrides the config).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Seed (overrides the config).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Mini-batch size (overrides the config).
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Learning rate (overrides the config).
    #[arg(long, value_parser = finite)]
    pub learning_rate: Option<f64>,
    #[command(flatten)]
    pub data_options: DataOptions,
}

#[derive(Args, Debug)]
pub struct Train {
    /// JSON training config (see configs/).
    #[arg(long, required_unless_present = "resume")]
    pub config: Option<PathBuf>,
    /// Run directory to create.
    #[arg(long, default_value = "runs/latest", conflicts_with = "resume")]
    pub out: PathBuf,
    /// Continue the interrupted run in this directory from its last checkpoint.
    #[arg(long, conflicts_with = "config")]
    pub resume: Option<PathBuf>,
    #[command(flatten)]
    pub flags: TrainFlags,
}

#[derive(Args, Debug)]
pub struct FineTune {
    /// The run directory whose weights to start from (left untouched).
    #[arg(long)]
    pub model: PathBuf,
    /// JSON training config (its `network` is ignored: the model's is kept).
    #[arg(long)]
    pub config: PathBuf,
    /// The new run directory.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub flags: TrainFlags,
}

#[derive(Args, Debug)]
pub struct Eval {
    #[command(flatten)]
    pub scoring: Scoring,
    /// Also report each method's LL after scaling its covariances by the one factor
    /// that maximises the LL on the run's validation split (fitted at training time).
    #[arg(long)]
    pub fit_scale: bool,
    /// Write figures (PNG) into this directory: trace against squared error, NEES
    /// histograms, and covariance ellipses for p = 2.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// Also score each class of frames on its own: the classes are the values of
    /// this column of labels.csv (`dice simulate vo` writes `class`: clean, blank, occluded).
    #[arg(long, value_name = "COLUMN")]
    pub group_by: Option<String>,
    /// Also score each network of an ensemble on its own, as the methods
    /// `dice#1` … `dice#M`: what the ensemble gains over its members.
    #[arg(long)]
    pub each_member: bool,
    #[command(flatten)]
    pub data_options: DataOptions,
}

#[derive(Args, Debug)]
pub struct Trajectory {
    #[command(flatten)]
    pub scoring: Scoring,
    /// Standard deviation of the loop closure's position, metres (S = diag(σ², σ², σ_yaw²);
    /// with --full-motion, σ on each of x, y and z).
    #[arg(long, default_value_t = 0.001, value_parser = finite)]
    pub closure_sigma: f64,
    /// Standard deviation of the loop closure's yaw, radians (with --full-motion, of each
    /// component of its rotation vector).
    #[arg(long, default_value_t = 0.001, value_parser = finite)]
    pub closure_sigma_yaw: f64,
    /// Draw the loop-closed trajectories over the ground truth into this PNG (Fig. 7).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Write each loop-closed trajectory, and the dead-reckoned one, as TUM files
    /// (METHOD.txt) into this directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write each method's problem (Eq. 17) as a g2o pose graph, METHOD.g2o (the names
    /// `--out` uses), into this directory: the dead-reckoned chain as initial values,
    /// the information matrices for g2o's between-factor residual (VERTEX_SE2 and
    /// EDGE_SE2; VERTEX_SE3:QUAT and EDGE_SE3:QUAT with --full-motion). A method whose
    /// errors carry over (constant+ar1) couples three poses a term, which g2o cannot
    /// hold: METHOD.carry-over.txt, dice's line format (the guide, `dice trajectory`).
    #[arg(long)]
    pub g2o: Option<PathBuf>,
    // How the sequence is read: with --full-motion the loop is closed in space (SE(3))
    // with the 6-DoF errors of a model trained with it; with --frames A..B it is the
    // part from associated frame A to frame B.
    #[command(flatten)]
    pub data_options: DataOptions,
}

#[derive(Args, Debug)]
pub struct Predict {
    #[command(flatten)]
    pub run: RunArgs,
    /// Data sets (labels.csv or rgb.txt), folders (every image under them) or image files.
    #[arg(required_unless_present = "bag", conflicts_with = "bag")]
    pub paths: Vec<PathBuf>,
    /// Write the CSV to this file (atomically) instead of stdout; with --bag, the new bag.
    #[arg(long, short)]
    pub output: Option<PathBuf>,
    /// A ROS 2 bag (an .mcap file, or a rosbag2 folder holding one) to write back with
    /// dice's covariances: `-o OUT.mcap` gets every record of it unchanged, and one more
    /// topic (--dice-topic) repeating each message of --odometry-topic
    /// (nav_msgs/msg/Odometry) with the covariance of its step as its twist covariance
    /// (docs/guide.md, "Covariances back into the bag").
    #[arg(long, requires_all = ["image_topic", "odometry_topic", "output"], conflicts_with = "member")]
    pub bag: Option<PathBuf>,
    /// With --bag: the camera's image topic (sensor_msgs/msg/Image or CompressedImage).
    #[arg(long, requires = "bag")]
    pub image_topic: Option<String>,
    /// With --bag: the odometry topic (nav_msgs/msg/Odometry) whose steps get covariances.
    #[arg(long, requires = "bag")]
    pub odometry_topic: Option<String>,
    /// With --bag: the new topic (default: the odometry topic followed by `/dice`).
    #[arg(long, requires = "bag")]
    pub dice_topic: Option<String>,
    /// With --bag: the new bag's chunk compression.
    #[arg(long, value_enum, default_value = "zstd")]
    pub compression: BagCompression,
    /// Write this method's covariances instead of the run's own (model.json's `method`,
    /// which the training config chose; `eval` scores each under the same name): `dice`,
    /// the networks' R; `dice+cramer-rao`, ½(R + c·B), B the odometry's own Cramér–Rao bound
    /// (each data set's cramer-rao.csv) and c the factor fitted at training: never more than
    /// twice as confident as the bound, even on what the networks have not seen;
    /// `dice+cramer-rao+shift`, ½(R + c·B) + δδᵀ, δ = z − z_robust each frame's robust shift
    /// (each data set's robust-shift.csv). A run trained on e − δ (`target`:
    /// `error_less_shift`), whose R is the covariance of the rest, adds δδᵀ to each, and its
    /// mixture takes c_rest, the bound's factor fitted on e − δ. `--guard` goes with `dice`.
    #[arg(long, value_name = "METHOD", value_parser = parse_method)]
    pub method: Option<Combination>,
    /// Write network M of the ensemble alone (1-based; `eval --each-member` scores it
    /// as `dice#M`) instead of the ensemble's mean, to see which network says what.
    #[arg(long, value_name = "M", conflicts_with = "guard",
          value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub member: Option<usize>,
    #[command(flatten)]
    pub data_options: DataOptions,
}

/// The trained run that `eval`, `trajectory` and `predict` predict with.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// Run directory of the trained model.
    #[arg(long)]
    pub model: PathBuf,
    /// Apply the familiarity guard: frames unlike the training set (in the
    /// network's features, calibrated on the validation split) get covariances
    /// widened toward the constant one. `eval` and `trajectory` report them as the
    /// method `dice+guard`; `predict` writes them with a `familiarity` column φ
    /// (φ ≥ 1: as the network predicts; fully the fallback at φ ≤ 0.5).
    #[arg(long)]
    pub guard: bool,
    /// Frames per network batch (at least 1).
    #[arg(long, default_value_t = 256,
          value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub batch_size: usize,
}

/// What `eval` and `trajectory` score: a run's covariances and the baselines' on one data set.
#[derive(Args, Debug)]
pub struct Scoring {
    #[command(flatten)]
    pub run: RunArgs,
    /// The data set to score on (`trajectory`: a TUM sequence, rgb.txt, groundtruth.txt
    /// and estimate.txt, whose estimate is the chained odometry; `dice simulate vo`
    /// writes one in OUT/tum).
    #[arg(long)]
    pub data: PathBuf,
    /// Baselines beside dice, comma-separated: constant, cello, oracle (where the
    /// data has true covariances), cramer-rao, dice+cramer-rao, cramer-rao+shift,
    /// dice+cramer-rao+shift (where it has cramer-rao.csv and robust-shift.csv),
    /// file:PATH (a covariance CSV).
    #[arg(long, value_delimiter = ',')]
    pub baseline: Vec<String>,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// `MIN..MAX` with 0 ≤ MIN < MAX, a range of frame counts.
fn frame_range(text: &str) -> Result<std::ops::Range<usize>, String> {
    let (min, max) = text.split_once("..").ok_or_else(|| format!("expected MIN..MAX (e.g. 100..220), got {text:?}"))?;
    let parse = |v: &str| v.trim().parse::<usize>().map_err(|e| format!("{v:?} in {text:?}: {e}"));
    let (min, max) = (parse(min)?, parse(max)?);
    if min >= max {
        return Err(format!("expected MIN < MAX, got {text:?}"));
    }
    Ok(min..max)
}

/// A flag's number: finite (NaN and infinities are refused by clap with the flag named).
fn parse_method(text: &str) -> Result<Combination, String> {
    Combination::parse(text)
}

fn positive(text: &str) -> Result<f64, String> {
    match finite(text)? {
        v if v > 0.0 => Ok(v),
        v => Err(format!("expected a positive number, got {v}")),
    }
}

fn finite(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(v) => Err(format!("expected a finite number, got {v}")),
        Err(e) => Err(e.to_string()),
    }
}
