//! Prediction from a trained run: [`Predictor`] opens a run directory (its
//! manifest checked), and gives the covariance R = g(ξ) of the error of each
//! frame ξ, from image files, decoded images or grey pixel buffers of any size
//! (resized as training resized them), optionally widened by the familiarity
//! guard toward R ⊔ C where a frame is far from the training set. It also
//! computes the baselines a run keeps (constant, CELLO) for the same frames.
//!
//! ```no_run
//! use burn::tensor::Device;
//! use dice_train::Predictor;
//!
//! let predictor = Predictor::open("runs/vo".as_ref(), &Device::flex())?;
//! let r = predictor.predict_file("frame.png".as_ref())?;
//! println!("{}x{} covariance: {r}", predictor.p(), predictor.p());
//! # Ok::<(), dice_train::TrainError>(())
//! ```

use dice_core::FileError;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use burn::tensor::Device;
use dice_core::covariance::alpha_to_cov;
use dice_data::covcsv::{match_frames, read_covariances, read_covariances_with_carry_over, read_shifts};
use dice_data::{DataError, Dataset};
use dice_eval::baseline::{ConstantBaseline, CramerRaoScale, Labelled, Method};
use dice_eval::cello::{Cello, N_FEATURES, features};
use dice_eval::sequence::{CONSTANT_AR1_FILE, ConstantAr1, run_terms};
use dice_model::familiarity::guarded_covariance;
use dice_model::{Combination, Familiarity, Target, TrainedModel};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::TrainError;
use dice_data::run::RunDir;
use dice_data::tum::ReadOptions;

/// A data set's own Cramér–Rao covariances (a covariance CSV beside its labels).
pub const CRAMER_RAO_FILE: &str = "cramer-rao.csv";

/// The run's factor for them ([`CramerRaoScale`]).
pub const CRAMER_RAO_SCALE: &str = "cramer-rao.json";

/// A run trained on e − δ: the factor c_rest fitted on the rest e − δ instead of e.
pub const CRAMER_RAO_REST_SCALE: &str = "cramer-rao-rest.json";

/// The data set's robust shifts δ = z − z_robust, one row per frame (`frame,d0,…`).
pub const ROBUST_SHIFT_FILE: &str = "robust-shift.csv";

/// Frames a batch of the network holds by default.
pub const DEFAULT_BATCH: usize = 256;

/// A run's familiarity guard and the constant covariance C it falls back to.
pub struct Guard {
    familiarity: Familiarity,
    constant: DMatrix<f64>,
}

impl Guard {
    /// Reads `familiarity.json` and `constant.json` from the run.
    pub fn load(run: &RunDir) -> Result<Self, TrainError> {
        if !run.file("familiarity.json").exists() {
            return Err(TrainError::File(FileError::File(
                run.path.clone(),
                "no familiarity.json (the run predates the guard); train it again to use --guard".into(),
            )));
        }
        let constant: ConstantBaseline = run.read_json("constant.json")?;
        Ok(Self { familiarity: run.read_json("familiarity.json")?, constant: constant.matrix() })
    }
}

/// The scale factors fitted at training time (`calibration.json`, for `eval --fit-scale`).
#[derive(Serialize, Deserialize)]
pub struct Calibration {
    /// The split they were fitted on (`validation`, or `training` when there is none).
    pub split: String,
    /// Its size.
    pub n: usize,
    /// Method name → the scalar c maximising that split's LL under c·R.
    pub scales: BTreeMap<String, f64>,
}

/// Method label → A_i of every sample, for the methods whose R_i is the covariance of
/// e_i − A_i e_{i−1} ([`Predictor::method_covariances_and_carry_over`]).
pub type CarryOvers = BTreeMap<String, Vec<DMatrix<f64>>>;

/// dice's covariances of a chunk of frames and, with the guard, the guarded
/// covariances and each frame's familiarity φ.
pub struct Covariances {
    /// R of each frame, in the data's units.
    pub dice: Vec<DMatrix<f64>>,
    /// With the guard: (1 − w) R + w (R ⊔ C) of each frame, and its φ.
    pub guarded: Option<(Vec<DMatrix<f64>>, Vec<f64>)>,
    /// For a carry-over model, A_i of each frame (its R is then the covariance of
    /// e_i − A_i e_{i−1}); else empty.
    pub carry_over: Vec<DMatrix<f64>>,
}

/// The per-frame inputs of a run's method for the samples of a data set
/// ([`Predictor::method_inputs_of`]).
pub struct MethodInputs {
    /// B_i, where the method mixes the bound in.
    pub bounds: Option<Vec<DMatrix<f64>>>,
    /// δ_i, where it adds the shift.
    pub shifts: Option<Vec<DVector<f64>>>,
}

impl MethodInputs {
    /// Sample i's (B_i, δ_i), each where the method takes it.
    pub fn of(&self, i: usize) -> (Option<&DMatrix<f64>>, Option<&DVector<f64>>) {
        (self.bounds.as_ref().map(|b| &b[i]), self.shifts.as_ref().map(|d| &d[i]))
    }
}

/// A trained run, ready to predict covariances by its method ([`Combination`]).
pub struct Predictor {
    run: RunDir,
    model: TrainedModel,
    guard: Option<Guard>,
    method: Combination,
    /// The factor of the bound mixed in ([`Predictor::mixed_bound_factor`]), read once,
    /// where the method mixes in the bound.
    bound_factor: Option<f64>,
}

impl Predictor {
    /// Frames decoded and predicted at a time ([`Predictor::for_each_chunk`]): bounds
    /// memory on any data set size.
    pub const CHUNK: usize = 4096;

    /// Opens the run directory `run` (checking every file its manifest records)
    /// and loads its model onto `device`.
    pub fn open(run: &Path, device: &Device) -> Result<Self, TrainError> {
        let run = RunDir::open(run)?;
        let model = TrainedModel::load(&run.path, device)?;
        let method = model.meta.method;
        Self { run, model, guard: None, method: Combination::Dice, bound_factor: None }.with_method(method)
    }

    /// The same predictor giving `method`'s covariances instead of the run's own
    /// (model.json's `method`): an error for a method the run cannot give (the mixture
    /// of a run trained on e − δ without its shift, a bound with no factor fitted).
    pub fn with_method(mut self, method: Combination) -> Result<Self, TrainError> {
        let refuse = |m: String| Err(TrainError::Mismatch(format!("{}: {m}", self.run.path.display())));
        if let Err(m) = method.check_target(self.target()) {
            return refuse(m);
        }
        if self.has_carry_over() && method != Combination::Dice {
            return refuse(format!(
                "a sequence model (network.carry_over) gives the method dice only: its R is the covariance of \
                 e_i − A_i e_{{i−1}}, which {} would mix as if it were a frame's own",
                method.name()
            ));
        }
        self.bound_factor = if method.uses_bound() { Some(self.mixed_bound_factor()?) } else { None };
        self.method = method;
        Ok(self)
    }

    /// The method the predictor gives the covariances of.
    pub fn method(&self) -> Combination {
        self.method
    }

    /// The same predictor with the run's familiarity guard applied to every prediction
    /// of the networks ([`Predictor::combine`] then takes the method `dice` alone).
    pub fn with_guard(mut self) -> Result<Self, TrainError> {
        if self.target() == Target::ErrorLessShift {
            return Err(TrainError::Mismatch(format!(
                "{}: the guard widens R toward the constant covariance of e, and this run's R is of e − δ \
                 (model.json's target is error_less_shift), whose covariance of e is R + δδᵀ with each frame's own shift: \
                 predict without the guard",
                self.run.path.display()
            )));
        }
        self.guard = Some(Guard::load(&self.run)?);
        Ok(self)
    }

    /// [`Predictor::with_guard`] when `wanted`.
    pub fn with_guard_if(self, wanted: bool) -> Result<Self, TrainError> {
        if wanted { self.with_guard() } else { Ok(self) }
    }

    /// Whether the guard is applied.
    pub fn has_guard(&self) -> bool {
        self.guard.is_some()
    }

    /// The run directory.
    pub fn run(&self) -> &RunDir {
        &self.run
    }

    /// How the run's training data was read (run.json: the camera mount, 6-DoF
    /// errors, the association's largest time difference, the estimate file, the frames).
    pub fn training_read_options(&self) -> Result<ReadOptions, TrainError> {
        Ok(self.run.read_json::<crate::pipeline::RunInfo>("run.json")?.read_options())
    }

    /// The scalars c fitted at training that maximise the held split's LL under c·R,
    /// by method name (`calibration.json`, for `eval --fit-scale`).
    pub fn calibration(&self) -> Result<Calibration, TrainError> {
        Ok(self.run.read_json("calibration.json")?)
    }

    /// The model (all members of an ensemble).
    pub fn model(&self) -> &TrainedModel {
        &self.model
    }

    /// The same run with only ensemble member `m` (1-based), no guard, and the same method.
    pub fn member(&self, m: usize) -> Option<Self> {
        let (method, bound_factor) = (self.method, self.bound_factor);
        Some(Self { run: self.run.clone(), model: self.model.member(m)?, guard: None, method, bound_factor })
    }

    /// What the networks' R is the covariance of (model.json's target).
    pub fn target(&self) -> Target {
        self.model.meta.target
    }

    /// Whether the method takes each frame's Cramér–Rao bound B and its robust shift δ.
    pub fn method_inputs(&self) -> (bool, bool) {
        (self.method.uses_bound(), self.method.uses_shift(self.target()))
    }

    /// The method's covariance of a frame from the networks' (or the guard's) `r`, the
    /// frame's `bound` B and its `shift` δ: ½(r + c·B) for a method with the bound, plus
    /// δδᵀ for one with the shift ([`Combination::combine`]). An error unless exactly what
    /// the method takes is given.
    pub fn combine(
        &self,
        r: DMatrix<f64>,
        bound: Option<&DMatrix<f64>>,
        shift: Option<&DVector<f64>>,
    ) -> Result<DMatrix<f64>, TrainError> {
        self.check_method_inputs(bound.is_some(), shift.is_some())?;
        // A bound is given only to a method with it, whose factor with_method read.
        let scaled = bound.zip(self.bound_factor).map(|(b, c)| b * c);
        Ok(Combination::combine(r, scaled.as_ref(), shift))
    }

    /// Fails unless a bound is given exactly when the method takes one, and a shift too,
    /// or for a method other than `dice` beside the guard.
    pub fn check_method_inputs(&self, bound_given: bool, shift_given: bool) -> Result<(), TrainError> {
        let (bound, shift) = self.method_inputs();
        let name = self.method.name();
        let problem = match (bound == bound_given, shift == shift_given) {
            _ if self.guard.is_some() && self.method != Combination::Dice => format!(
                "the guard widens the networks' R toward the constant, and the method {name} is already \
                 cautious in its own way: give one (the guard with the method dice)"
            ),
            (true, true) => return Ok(()),
            (false, _) if bound => format!("the method {name} mixes in each frame's Cramér–Rao bound B: give it"),
            (false, _) => format!("the method {name} takes no bound: give none, or a method that mixes it in"),
            (_, false) if shift && self.target() == Target::ErrorLessShift => format!(
                "the networks were trained on e − δ (model.json's target is error_less_shift): their R is the \
                 covariance of the rest after the robust shift, so the method {name} adds each frame's δδᵀ: give \
                 the robust shifts δ"
            ),
            (_, false) if shift => format!("the method {name} adds each frame's δδᵀ: give the robust shifts δ"),
            (_, false) => format!("the method {name} takes no robust shift: give none, or a method that adds it"),
        };
        Err(TrainError::Mismatch(format!("{}: {problem}", self.run.path.display())))
    }

    /// The method's covariance of one frame: `images` the frame's decoded images as the
    /// network reads them (the frame, then for a pair network the one its motion starts
    /// from), converted to grey and resized; `bound` and `shift` the frame's B and δ where
    /// the method takes them ([`Predictor::combine`]).
    pub fn predict_frame(
        &self,
        images: &[&image::DynamicImage],
        bound: Option<&DMatrix<f64>>,
        shift: Option<&DVector<f64>>,
    ) -> Result<DMatrix<f64>, TrainError> {
        self.check_method_inputs(bound.is_some(), shift.is_some())?;
        let greys: Vec<_> = images.iter().map(|im| im.to_luma32f()).collect();
        let r = match greys.as_slice() {
            [one] if self.input_frames() == 1 => {
                self.predict_grey(one.as_raw(), one.width() as usize, one.height() as usize)?
            }
            [current, previous] if self.input_frames() == 2 && current.dimensions() == previous.dimensions() => {
                let (w, h) = (current.width() as usize, current.height() as usize);
                self.predict_grey_pair(current.as_raw(), previous.as_raw(), w, h)?
            }
            _ => {
                return Err(TrainError::Input(format!(
                    "the model in {} reads {} frame(s) of one size per sample, given {}",
                    self.run.path.display(),
                    self.input_frames(),
                    images.len()
                )));
            }
        };
        self.combine(r, bound, shift)
    }

    /// Each sample's bound B and shift δ from `data`'s own files (cramer-rao.csv,
    /// robust-shift.csv), those the method takes, in data order.
    pub fn method_inputs_of(&self, data: &Dataset) -> Result<MethodInputs, TrainError> {
        let (bound, shift) = self.method_inputs();
        Ok(MethodInputs {
            bounds: if bound { Some(self.bounds_times(1.0, data)?) } else { None },
            shifts: if shift { Some(robust_shifts(data)?) } else { None },
        })
    }

    /// Whether the model is a carry-over network (the sequence model of issue 47): its
    /// R_i is the covariance of e_i − A_i e_{i−1}, and it gives A_i too.
    pub fn has_carry_over(&self) -> bool {
        self.model.meta.network.carry_over
    }

    /// The dimension p of the errors (R is p×p).
    pub fn p(&self) -> usize {
        self.model.meta.p
    }

    /// The network's input (height, width); frames of any other size are resized to it.
    pub fn input_shape(&self) -> (usize, usize) {
        (self.model.meta.network.input_height, self.model.meta.network.input_width)
    }

    /// Frames per sample: 1, or 2 for a network that reads the pair the odometry
    /// aligned (the frame, then the one its motion starts from).
    pub fn input_frames(&self) -> usize {
        self.model.meta.network.input_frames
    }

    /// The covariances of `images`, stored row-major as `[n, input_frames, height, width]`
    /// at [`Predictor::input_shape`] in [0, 1], `batch` samples at a time through the network.
    pub fn predict_input(&self, images: &[f32], batch: usize) -> Result<Covariances, TrainError> {
        let prediction = self.model.run(images, batch, self.guard.is_some())?;
        let p = self.p();
        let dice: Vec<DMatrix<f64>> = prediction.alpha.iter().map(|a| alpha_to_cov(a, p)).collect();
        let guarded = self.guard.as_ref().map(|guard| {
            let phi = guard.familiarity.familiarity(&prediction.features);
            (dice.iter().zip(&phi).map(|(r, &f)| guarded_covariance(r, &guard.constant, f)).collect(), phi)
        });
        Ok(Covariances { dice, guarded, carry_over: prediction.carry_over })
    }

    /// The covariance of one grey frame, `width × height` row-major values in [0, 1]
    /// (guarded when the predictor has the guard).
    pub fn predict_grey(&self, pixels: &[f32], width: usize, height: usize) -> Result<DMatrix<f64>, TrainError> {
        self.single_frame_input()?;
        self.one(&self.resize(pixels, width, height)?)
    }

    /// For a pair network: the covariance of the motion from the grey frame
    /// `previous` to `current`, both `width × height` row-major values in [0, 1].
    pub fn predict_grey_pair(
        &self,
        current: &[f32],
        previous: &[f32],
        width: usize,
        height: usize,
    ) -> Result<DMatrix<f64>, TrainError> {
        if self.input_frames() != 2 {
            return Err(TrainError::Input(format!(
                "the model in {} reads one frame, not a pair: use predict_grey",
                self.run.path.display()
            )));
        }
        let mut input = self.resize(current, width, height)?;
        input.extend(self.resize(previous, width, height)?);
        self.one(&input)
    }

    fn resize(&self, pixels: &[f32], width: usize, height: usize) -> Result<Vec<f32>, TrainError> {
        let (h, w) = self.input_shape();
        dice_data::frames::resize_grey(pixels, width, height, w, h)
            .map_err(|m| TrainError::Input(format!("a {width}x{height} grey frame: {m}")))
    }

    /// Fails for a pair network, which one image cannot feed.
    fn single_frame_input(&self) -> Result<(), TrainError> {
        if self.input_frames() == 1 {
            return Ok(());
        }
        Err(TrainError::Input(format!(
            "the model in {} reads the pair of frames the odometry aligned: \
             give the previous frame too (predict_grey_pair, or a data set or folder of frames)",
            self.run.path.display()
        )))
    }

    /// The covariance of one decoded image, converted to grey (Rec. 709 luma) and resized.
    pub fn predict_image(&self, image: &image::DynamicImage) -> Result<DMatrix<f64>, TrainError> {
        let grey = image.to_luma32f();
        self.predict_grey(grey.as_raw(), grey.width() as usize, grey.height() as usize)
    }

    /// The covariance of the image file at `path`.
    pub fn predict_file(&self, path: &Path) -> Result<DMatrix<f64>, TrainError> {
        self.single_frame_input()?;
        let (h, w) = self.input_shape();
        let frame = dice_data::frames::load_frame(path, h, w).map_err(|message| DataError::Frame {
            labels: path.to_path_buf(),
            line: None,
            frame: path.to_path_buf(),
            message,
        })?;
        self.one(&frame)
    }

    fn one(&self, frame: &[f32]) -> Result<DMatrix<f64>, TrainError> {
        let c = self.predict_input(frame, 1)?;
        Ok(c.guarded.map_or(c.dice, |(g, _)| g).swap_remove(0))
    }

    /// Decodes the frames of `data` [`Predictor::CHUNK`] at a time and hands each
    /// chunk's first index, its samples' frames at the input size (`[n, input_frames, h, w]`)
    /// and their covariances to `each`: memory stays bounded on any data set.
    pub fn for_each_chunk<E: From<TrainError>>(
        &self,
        data: &Dataset,
        batch: usize,
        mut each: impl FnMut(usize, &[f32], Covariances) -> Result<(), E>,
    ) -> Result<(), E> {
        let (h, w) = self.input_shape();
        for start in (0..data.len()).step_by(Self::CHUNK) {
            let idx: Vec<usize> = (start..(start + Self::CHUNK).min(data.len())).collect();
            let images = dice_data::frames::load_frames(&data.subset(&idx), self.input_frames(), h, w)
                .map_err(TrainError::from)?;
            let covs = self.predict_input(&images, batch)?;
            each(start, &images, covs)?;
        }
        Ok(())
    }

    /// Fails unless the data's error dimension is the model's.
    pub fn check_dimension(&self, data: &Dataset) -> Result<(), TrainError> {
        check_dimension(data, self.p(), &self.run.path)
    }

    /// The run's CELLO model (`cello.json`), ready to query.
    pub fn cello(&self) -> Result<Cello, TrainError> {
        load_cello(&self.run)
    }

    /// The covariances of every sample of `data` by dice (first, labelled `dice`: the
    /// networks' R, or R + δδᵀ for a run trained on e − δ), by the guarded dice
    /// (`dice+guard`) when the predictor has the guard, and by each of `methods`, in data
    /// order; the predictor's method is one of them, added last where `methods` lacks it
    /// and `data` holds the bounds and shifts it takes.
    pub fn method_covariances(
        &self,
        data: &Dataset,
        methods: &[Method],
        batch: usize,
    ) -> Result<Vec<Labelled>, TrainError> {
        Ok(self.method_covariances_and_carry_over(data, methods, batch)?.0)
    }

    /// [`Self::method_covariances`], and the A_i of every sample of each method whose R_i
    /// is the covariance of e_i − A_i e_{i−1}: `dice` and `dice+guard` of a carry-over
    /// model (the networks' A_i, which they share), and a `file:` baseline with a_j_k
    /// columns (`dice predict`'s of such a model). Where a run starts (a sample whose
    /// motion does not start where the one before ended) A_i is 0 and R_i the
    /// stationary covariance of (A_i, R_i) ([`run_terms`]).
    pub fn method_covariances_and_carry_over(
        &self,
        data: &Dataset,
        methods: &[Method],
        batch: usize,
    ) -> Result<(Vec<Labelled>, CarryOvers), TrainError> {
        let own = match self.method {
            Combination::Dice => None,
            Combination::DiceCramerRao => Some(Method::DiceCramerRao),
            Combination::DiceCramerRaoShift => Some(Method::DiceCramerRaoShift),
        };
        // Unasked, the run's method is scored only where the data holds what it takes.
        let (bound, shift) = self.method_inputs();
        let has = |file: &str| data.root.join(file).is_file();
        let own = own
            .filter(|m| !methods.contains(m) && (!bound || has(CRAMER_RAO_FILE)) && (!shift || has(ROBUST_SHIFT_FILE)));
        let methods: Vec<Method> = methods.iter().cloned().chain(own).collect();
        let methods = methods.as_slice();
        let (h, w) = self.input_shape();
        let cello = if methods.contains(&Method::Cello) { Some(self.cello()?) } else { None };
        let (mut dice, mut guarded, mut cello_covs) = (Vec::with_capacity(data.len()), Vec::new(), Vec::new());
        let mut carry_over = Vec::new();
        self.for_each_chunk(data, batch, |_, images, covs| -> Result<(), TrainError> {
            dice.extend(covs.dice);
            carry_over.extend(covs.carry_over);
            guarded.extend(covs.guarded.into_iter().flat_map(|(g, _)| g));
            if let Some(c) = &cello {
                cello_covs.extend(frame_features(images, self.input_frames(), h, w).iter().map(|f| c.predict(f)));
            }
            Ok(())
        })?;
        let preds = data.predecessors();
        if !carry_over.is_empty() {
            if !guarded.is_empty() {
                run_terms(&mut carry_over.clone(), &mut guarded, &preds);
            }
            run_terms(&mut carry_over, &mut dice, &preds);
        }
        let mut carry_overs = CarryOvers::new();
        let networks = dice;
        let rest = self.target() == Target::ErrorLessShift;
        if self.has_carry_over()
            && let Some(m) = methods.iter().find(|m| matches!(m, Method::DiceCramerRao | Method::DiceCramerRaoShift))
        {
            return Err(TrainError::Mismatch(format!(
                "--baseline {}: the model in {} is a sequence model (network.carry_over), whose R is the covariance \
                 of e_i − A_i e_{{i−1}}: it mixes with no bound",
                m.label(),
                self.run.path.display()
            )));
        }
        if methods.contains(&Method::DiceCramerRao)
            && let Err(m) = Combination::DiceCramerRao.check_target(self.target())
        {
            return Err(TrainError::Mismatch(format!("--baseline: the model in {}: {m}", self.run.path.display())));
        }
        // δ_i δ_iᵀ, read once for every method that adds it.
        let uses_shifts = rest || methods.iter().any(Method::uses_shifts);
        let terms = if uses_shifts { shift_terms(data)? } else { Vec::new() };
        let mut baselines: Vec<Labelled> = Vec::with_capacity(methods.len());
        for m in methods {
            let covs = match m {
                Method::Constant => {
                    let c: ConstantBaseline = self.run.read_json("constant.json")?;
                    vec![c.matrix(); data.len()]
                }
                Method::ConstantAr1 => vec![self.constant_ar1()?.stationary(); data.len()],
                Method::Cello => std::mem::take(&mut cello_covs),
                Method::Oracle => {
                    if !data.has_true_cov() {
                        return Err(TrainError::Mismatch(format!(
                            "the oracle baseline needs the true covariance (cov_i_j columns) in {}",
                            data.source.display()
                        )));
                    }
                    data.samples.iter().map(|s| s.true_cov.clone().expect("checked")).collect()
                }
                Method::File(path) => {
                    let rows = read_covariances_with_carry_over(path)?;
                    let rows = rows_for_samples(path, data, rows, |p| format!("{p}x{p} covariances"))?;
                    let (mut covs, a): (Vec<_>, Vec<_>) = rows.into_iter().unzip();
                    // The header decides: every row has an A or none has.
                    if let Some(mut a) = a.into_iter().collect::<Option<Vec<_>>>() {
                        run_terms(&mut a, &mut covs, &preds);
                        carry_overs.insert(m.label(), a);
                    }
                    covs
                }
                Method::CramerRao => self.scaled_bounds(data)?,
                Method::DiceCramerRao => mix_with_bounds(&networks, &self.mixed_bounds(data)?),
                Method::CramerRaoShift => add_shift_terms(self.scaled_bounds(data)?, &terms),
                Method::DiceCramerRaoShift => {
                    add_shift_terms(mix_with_bounds(&networks, &self.mixed_bounds(data)?), &terms)
                }
            };
            baselines.push((m.label(), covs));
        }
        let dice = if rest { add_shift_terms(networks, &terms) } else { networks };
        let mut all: Vec<Labelled> = vec![("dice".into(), dice)];
        if self.guard.is_some() {
            all.push(("dice+guard".into(), guarded));
        }
        if !carry_over.is_empty() {
            for (label, _) in &all {
                carry_overs.insert(label.clone(), carry_over.clone());
            }
        }
        all.extend(baselines);
        Ok((all, carry_overs))
    }

    /// The run's constant carry-over model (constant-ar1.json), or an error where it has none.
    pub fn constant_ar1(&self) -> Result<ConstantAr1, TrainError> {
        if !self.run.file(CONSTANT_AR1_FILE).exists() {
            return Err(TrainError::Mismatch(format!(
                "{}: no {CONSTANT_AR1_FILE}: the run was trained before it, or its training split had too few \
                 consecutive samples to fit it",
                self.run.path.display()
            )));
        }
        Ok(self.run.read_json(CONSTANT_AR1_FILE)?)
    }

    /// The factor c that scales the odometry's Cramér–Rao bound to its errors, fitted on
    /// the run's training split (cramer-rao.json), or an error where the run has none.
    pub fn cramer_rao_factor(&self) -> Result<f64, TrainError> {
        self.factor(CRAMER_RAO_SCALE, "")
    }

    /// The factor of the bound that is mixed with the networks' R, ½(R + c·B): c, or for a
    /// run trained on e − δ the factor of the rest, c_rest (cramer-rao-rest.json).
    pub fn mixed_bound_factor(&self) -> Result<f64, TrainError> {
        match self.target() {
            Target::Error => self.cramer_rao_factor(),
            Target::ErrorLessShift => self.factor(CRAMER_RAO_REST_SCALE, " (the factor of the rest e − δ)"),
        }
    }

    fn factor(&self, file: &str, what: &str) -> Result<f64, TrainError> {
        if !self.run.file(file).exists() {
            return Err(TrainError::Mismatch(format!(
                "{}: no {file}{what}: the run's training data had no cramer-rao.csv to fit the factor on",
                self.run.path.display()
            )));
        }
        Ok(self.run.read_json::<CramerRaoScale>(file)?.scale)
    }

    /// c·B_i for each sample of `data`: B_i its Cramér–Rao covariance (the data set's
    /// cramer-rao.csv), c the factor fitted on the run's training split (cramer-rao.json).
    pub fn scaled_bounds(&self, data: &Dataset) -> Result<Vec<DMatrix<f64>>, TrainError> {
        self.bounds_times(self.cramer_rao_factor()?, data)
    }

    /// The bounds that are mixed with the networks' R ([`Predictor::mixed_bound_factor`] times B_i).
    pub fn mixed_bounds(&self, data: &Dataset) -> Result<Vec<DMatrix<f64>>, TrainError> {
        self.bounds_times(self.mixed_bound_factor()?, data)
    }

    fn bounds_times(&self, scale: f64, data: &Dataset) -> Result<Vec<DMatrix<f64>>, TrainError> {
        let path = data.root.join(CRAMER_RAO_FILE);
        if !path.is_file() {
            return Err(TrainError::Mismatch(format!(
                "{}: no such file: the Cramér–Rao methods read the data set's own bounds \
                 (`dice simulate vo` writes them; another odometry writes its σ̂²(JᵀJ)⁻¹ per frame as a covariance CSV)",
                path.display()
            )));
        }
        Ok(file_covariances(&path, data)?.into_iter().map(|b| b * scale).collect())
    }
}

/// ½(R_i + c·B_i): the scaled bound as one more member of the ensemble, with the weight of
/// all its networks (the `dice+cramer-rao` method).
pub(crate) fn mix_with_bounds(dice: &[DMatrix<f64>], scaled_bounds: &[DMatrix<f64>]) -> Vec<DMatrix<f64>> {
    dice.iter().zip(scaled_bounds).map(|(r, b)| Combination::combine(r.clone(), Some(b), None)).collect()
}

/// δ_i for each sample of `data`: its robust shift, the odometry's measurement minus its
/// robust re-estimate (the data set's robust-shift.csv, which `dice simulate vo` writes).
pub(crate) fn robust_shifts(data: &Dataset) -> Result<Vec<DVector<f64>>, TrainError> {
    let path = data.root.join(ROBUST_SHIFT_FILE);
    if !path.is_file() {
        return Err(TrainError::Mismatch(format!(
            "{}: no such file: the +shift methods and a run trained on e − δ read the data set's robust shifts \
             (`dice simulate vo` writes them; another odometry writes frame,d0,…,d{{p-1}}: its measurement minus \
             a robust re-estimate)",
            path.display()
        )));
    }
    rows_for_samples(&path, data, read_shifts(&path)?, |p| format!("{p}-dimensional shifts"))
}

/// δ_i δ_iᵀ for each sample of `data` ([`robust_shifts`]).
pub(crate) fn shift_terms(data: &Dataset) -> Result<Vec<DMatrix<f64>>, TrainError> {
    Ok(robust_shifts(data)?.iter().map(|d| d * d.transpose()).collect())
}

/// R_i + δ_i δ_iᵀ for each covariance and shift term ([`shift_terms`]).
pub(crate) fn add_shift_terms(covs: Vec<DMatrix<f64>>, terms: &[DMatrix<f64>]) -> Vec<DMatrix<f64>> {
    covs.into_iter().zip(terms).map(|(r, t)| r + t).collect()
}

/// The covariances of a covariance CSV for the samples of `data`, matched by frame path.
pub(crate) fn file_covariances(path: &Path, data: &Dataset) -> Result<Vec<DMatrix<f64>>, TrainError> {
    rows_for_samples(path, data, read_covariances(path)?, |p| format!("{p}x{p} covariances"))
}

/// The rows of the per-frame CSV at `path`, read as (p, frame → row), for the samples of
/// `data`, matched by frame path; an error unless p is the data's (`what` names p's rows).
fn rows_for_samples<T: Clone>(
    path: &Path,
    data: &Dataset,
    (p, map): (usize, HashMap<String, T>),
    what: impl Fn(usize) -> String,
) -> Result<Vec<T>, TrainError> {
    if p != data.p {
        return Err(TrainError::Mismatch(format!(
            "{} holds {} but the data's errors are {}-dimensional",
            path.display(),
            what(p),
            data.p
        )));
    }
    let frames: Vec<String> = (0..data.len()).map(|i| data.frame_name(i)).collect();
    Ok(match_frames(path, &map, &frames)?)
}

/// Fails unless `data`'s errors are p-dimensional, as the model in `run` predicts.
pub(crate) fn check_dimension(data: &Dataset, p: usize, run: &Path) -> Result<(), TrainError> {
    if data.p != p {
        return Err(TrainError::Mismatch(format!(
            "{} has {}-dimensional errors but the model in {} predicts {p}x{p} covariances",
            data.source.display(),
            data.p,
            run.display(),
        )));
    }
    Ok(())
}

/// CELLO's features of each sample's `h × w` frame (the first of its `frames`) in `images`, in parallel.
pub(crate) fn frame_features(images: &[f32], frames: usize, h: usize, w: usize) -> Vec<[f64; N_FEATURES]> {
    images.par_chunks(frames * h * w).map(|im| features(&im[..h * w], h, w)).collect()
}

/// The run's CELLO model (`cello.json`), ready to query.
pub(crate) fn load_cello(run: &RunDir) -> Result<Cello, TrainError> {
    let mut cello: Cello = run.read_json("cello.json")?;
    cello.build_tree()?;
    Ok(cello)
}
