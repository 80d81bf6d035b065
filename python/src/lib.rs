//! `dice-python` owns dice's Python module: `dice.Model(run)` opens a trained
//! run as the CLI does (every file its manifest records checked), on the CPU or,
//! with the cargo feature `wgpu`, a GPU (`backend="wgpu"`), and
//! `Model.predict` gives the covariance R = g(ξ) of each frame, from a numpy
//! array of grey frames of any size (resized exactly as the CLI resizes a
//! frame read from a file) or from image paths (decoded as `dice predict`
//! decodes them), by the run's method (or `method=`'s: the networks alone, or mixed
//! with the odometry's own scaled Cramér–Rao bound and robust shift, as `dice predict
//! --method`), optionally guarded. Errors are `dice.DiceError`
//! with the CLI's message. The work is [`dice_train::Predictor`]'s; this crate
//! only converts arrays.

use std::path::PathBuf;
use std::sync::OnceLock;

use burn::tensor::Device;
use dice_data::{Dataset, Sample};
use dice_train::{Combination, Predictor};
use nalgebra::{DMatrix, DVector};
use numpy::ndarray::{Array1, Array3, ArrayView3};
use numpy::{IntoPyArray, PyArray1, PyArray3, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::PyList;

/// As the `dice` binary: freed memory is kept for reuse (page faults cost speed).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

pyo3::create_exception!(dice, DiceError, PyException, "An error of dice, with the message the CLI prints.");

/// The error and its causes, as the CLI prints them (a cause the message already quotes is not repeated).
fn dice_error(err: impl std::error::Error) -> PyErr {
    let mut message = err.to_string();
    let mut cause = err.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !message.contains(&text) {
            message += &format!("\n  caused by: {text}");
        }
        cause = c.source();
    }
    DiceError::new_err(message)
}

/// The backends this module was built with, by the names `Model(run, backend=...)` takes:
/// burn-flex on the CPU, and wgpu (Vulkan, Metal, DirectX 12) with the cargo feature `wgpu`.
const BACKENDS: &[&str] = &[
    "flex",
    #[cfg(feature = "wgpu")]
    "wgpu",
];

/// The device of the backend named `name`, or an error naming those built in.
fn device(name: &str) -> PyResult<Device> {
    match name {
        "flex" => Ok(Device::flex()),
        #[cfg(feature = "wgpu")]
        "wgpu" => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
        _ => Err(DiceError::new_err(format!(
            "backend {name:?} is not built into this module; it has: {}{}",
            BACKENDS.join(", "),
            if cfg!(feature = "wgpu") { "" } else { " (wgpu needs the cargo feature `wgpu`)" }
        ))),
    }
}

/// A trained dice run, ready to predict covariances.
#[pyclass(module = "dice", frozen)]
struct Model {
    path: PathBuf,
    device: Device,
    plain: Predictor,
    /// The same run with the familiarity guard, opened when first asked for.
    guarded: OnceLock<Predictor>,
}

/// What `predict` was given: grey frames at the input size, or image files (as the
/// samples of a data set, each with its previous frame for a pair network).
enum Frames {
    Pixels(Vec<f32>),
    Files(Dataset),
}

/// The odometry's Cramér–Rao bounds σ̂²(JᵀJ)⁻¹ given to `predict`, an N×p×p array, as
/// matrices; an error unless there is one per frame, each symmetric positive definite.
fn bounds(array: &Bound<'_, PyAny>, n: usize, p: usize) -> PyResult<Vec<DMatrix<f64>>> {
    let array = array.extract::<PyReadonlyArray3<'_, f64>>().map_err(|_| {
        DiceError::new_err(format!("cramer_rao: expected a float64 numpy array {n}×{p}×{p}, one bound per frame"))
    })?;
    let array = array.as_array();
    if array.dim() != (n, p, p) {
        let (a, b, c) = array.dim();
        return Err(DiceError::new_err(format!(
            "cramer_rao is {a}×{b}×{c}: expected {n}×{p}×{p}, one bound per frame"
        )));
    }
    array
        .outer_iter()
        .enumerate()
        .map(|(i, b)| {
            let m = DMatrix::from_fn(p, p, |r, c| b[(r, c)]);
            let asymmetry = (&m - m.transpose()).abs().max();
            if !m.iter().all(|v| v.is_finite()) || asymmetry > 1e-9 * m.abs().max() || m.clone().cholesky().is_none() {
                return Err(DiceError::new_err(format!(
                    "cramer_rao[{i}] is not a symmetric positive definite covariance: {m}"
                )));
            }
            Ok(m)
        })
        .collect()
}

/// The odometry's robust shifts δ = z − z_robust given to `predict`, an N×p array (what a
/// data set's robust-shift.csv holds); an error unless there is one finite shift per frame.
fn shifts(array: &Bound<'_, PyAny>, n: usize, p: usize) -> PyResult<Vec<DVector<f64>>> {
    let array = array.extract::<PyReadonlyArray2<'_, f64>>().map_err(|_| {
        DiceError::new_err(format!("robust_shift: expected a float64 numpy array {n}×{p}, one shift per frame"))
    })?;
    let array = array.as_array();
    if array.dim() != (n, p) {
        let (a, b) = array.dim();
        return Err(DiceError::new_err(format!("robust_shift is {a}×{b}: expected {n}×{p}, one shift per frame")));
    }
    array
        .outer_iter()
        .enumerate()
        .map(|(i, d)| {
            let d = DVector::from_iterator(p, d.iter().copied());
            if !d.iter().all(|v| v.is_finite()) {
                return Err(DiceError::new_err(format!("robust_shift[{i}] is not finite: {}", d.transpose())));
            }
            Ok(d)
        })
        .collect()
}

/// Fails unless there is one previous frame per frame.
fn check_one_previous_each(previous: usize, frames: usize) -> PyResult<()> {
    if previous == frames {
        return Ok(());
    }
    Err(DiceError::new_err(format!(
        "{previous} previous frames for {frames} frames: give one previous frame per frame"
    )))
}

impl Model {
    fn predictor(&self, guard: bool) -> PyResult<&Predictor> {
        if !guard {
            return Ok(&self.plain);
        }
        if let Some(p) = self.guarded.get() {
            return Ok(p);
        }
        let opened = Predictor::open(&self.path, &self.device)
            .and_then(|p| p.with_method(self.plain.method()))
            .and_then(Predictor::with_guard)
            .map_err(dice_error)?;
        Ok(self.guarded.get_or_init(|| opened))
    }

    /// Frames `[n, h, w]` of any size as grey values in [0, 1], resized to the input.
    fn resized(&self, frames: ArrayView3<'_, f32>) -> PyResult<Vec<f32>> {
        let (n, height, width) = frames.dim();
        let (h, w) = self.plain.input_shape();
        let mut out = Vec::with_capacity(n * h * w);
        for frame in frames.outer_iter() {
            let pixels: Vec<f32> = frame.iter().copied().collect();
            if let Some(bad) = pixels.iter().find(|v| !(0.0..=1.0).contains(*v)) {
                return Err(DiceError::new_err(format!("a float32 frame holds {bad}: grey values must be in [0, 1]")));
            }
            if (height, width) == (h, w) {
                out.extend(pixels);
            } else {
                let resized = dice_data::frames::resize_grey(&pixels, width, height, w, h)
                    .map_err(|m| DiceError::new_err(format!("a {width}x{height} grey frame: {m}")))?;
                out.extend(resized);
            }
        }
        Ok(out)
    }

    /// An N×H×W array of `uint8` (0…255), or `float32` or `float64` in [0, 1], as grey values at the input size.
    fn pixels(&self, array: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<f32>> {
        if let Ok(a) = array.extract::<PyReadonlyArray3<'_, u8>>() {
            // As a PNG's 8-bit grey is read: v / 255.
            let grey = a.as_array().mapv(|v| v as f32 / 255.0);
            return self.resized(grey.view());
        }
        if let Ok(a) = array.extract::<PyReadonlyArray3<'_, f32>>() {
            return self.resized(a.as_array());
        }
        if let Ok(a) = array.extract::<PyReadonlyArray3<'_, f64>>() {
            // numpy's default float type, taken as float32 as every frame is.
            return self.resized(a.as_array().mapv(|v| v as f32).view());
        }
        let got = match (array.getattr("ndim"), array.getattr("dtype")) {
            (Ok(ndim), Ok(dtype)) => format!("a {ndim}-dimensional array of {dtype}"),
            _ => format!("a {}", array.get_type().name().map_or_else(|_| "value".into(), |n| n.to_string())),
        };
        Err(DiceError::new_err(format!(
            "{what}: expected a numpy array N×H×W of uint8, or of float32 or float64 grey values in [0, 1], \
             or a list of image paths; got {got}"
        )))
    }

    fn frames(&self, images: &Bound<'_, PyAny>, previous: Option<&Bound<'_, PyAny>>) -> PyResult<(Frames, usize)> {
        if images.is_instance_of::<PyList>() || images.is_instance_of::<pyo3::types::PyTuple>() {
            let paths: Vec<PathBuf> = images.extract()?;
            let n = paths.len();
            let previous: Vec<Option<PathBuf>> = match previous {
                Some(p) => p.extract::<Vec<PathBuf>>()?.into_iter().map(Some).collect(),
                None => vec![None; n],
            };
            check_one_previous_each(previous.len(), n)?;
            let samples =
                paths.into_iter().zip(previous).map(|(path, before)| Sample::unlabelled(path, before)).collect();
            let source = PathBuf::from("the paths given to predict");
            return Ok((
                Frames::Files(Dataset {
                    root: PathBuf::new(),
                    source,
                    p: 0,
                    samples,
                    mount: None,
                    association: None,
                    previous_by_row_order: false,
                }),
                n,
            ));
        }
        let pixels = self.pixels(images, "images")?;
        let (h, w) = self.plain.input_shape();
        let n = pixels.len() / (h * w);
        let Some(previous) = previous else { return Ok((Frames::Pixels(pixels), n)) };
        let before = self.pixels(previous, "previous")?;
        check_one_previous_each(before.len() / (h * w), n)?;
        // Each sample is [frame, previous] ([n, 2, h, w]).
        let mut pair = Vec::with_capacity(2 * pixels.len());
        for (now, then) in pixels.chunks(h * w).zip(before.chunks(h * w)) {
            pair.extend_from_slice(now);
            pair.extend_from_slice(then);
        }
        Ok((Frames::Pixels(pair), n))
    }
}

#[pymethods]
impl Model {
    /// Opens the run directory `run`, checking every file its manifest records;
    /// raises `DiceError` for a missing or corrupt run, as the CLI refuses it, or
    /// for a `backend` not among `dice.backends`. `predict` gives the covariances of the
    /// run's method (model.json's `method`, as `dice predict`), or of `method`: `"dice"`,
    /// `"dice+cramer-rao"` or `"dice+cramer-rao+shift"` (as `dice predict --method`).
    #[new]
    #[pyo3(signature = (run, *, backend = "flex", method = None))]
    fn new(run: PathBuf, backend: &str, method: Option<&str>) -> PyResult<Self> {
        let device = device(backend)?;
        let mut plain = Predictor::open(&run, &device).map_err(dice_error)?;
        if let Some(name) = method {
            let method = Combination::parse(name).map_err(DiceError::new_err)?;
            plain = plain.with_method(method).map_err(dice_error)?;
        }
        Ok(Self { path: run, device, plain, guarded: OnceLock::new() })
    }

    /// The method `predict` gives the covariances of: `"dice"`, `"dice+cramer-rao"` or
    /// `"dice+cramer-rao+shift"`, under the name `dice eval` scores it.
    #[getter]
    fn method(&self) -> &'static str {
        self.plain.method().name()
    }

    /// The dimension p of the errors: `predict` returns N×p×p covariances.
    #[getter]
    fn p(&self) -> usize {
        self.plain.p()
    }

    /// The network's input (height, width): frames of any other size are resized to it.
    #[getter]
    fn input_shape(&self) -> (usize, usize) {
        self.plain.input_shape()
    }

    /// Frames per sample: 1, or 2 for a network that reads the pair the odometry aligned.
    #[getter]
    fn input_frames(&self) -> usize {
        self.plain.input_frames()
    }

    /// Whether the model is a carry-over network (the sequence model): its covariance of
    /// a frame is that of e_i − A_i e_{i−1}, and `predict(..., carry_over=True)` gives A_i.
    #[getter]
    fn carry_over(&self) -> bool {
        self.plain.has_carry_over()
    }

    /// What the networks give the covariance of: `"error"`, or `"error_less_shift"`, the
    /// rest e − δ after the robust shift (`predict` then needs `robust_shift`).
    #[getter]
    fn target(&self) -> &'static str {
        self.plain.target().name()
    }

    /// The run directory.
    #[getter]
    fn path(&self) -> PathBuf {
        self.path.clone()
    }

    /// The covariance of each frame, an N×p×p `float64` array in the data's units,
    /// equal to what `dice predict` writes for the same frames.
    ///
    /// `images`: a numpy array N×H×W of grey `uint8`, or `float32` or `float64` in [0, 1], of
    /// any size (resized as the CLI resizes), or a list of image paths (decoded
    /// as the CLI decodes them). For a pair network, `previous` gives each frame's
    /// previous frame in the same form. With `guard=True` (the method `dice` alone),
    /// returns the guarded covariances and each frame's familiarity φ (an N array).
    ///
    /// The model's `method` says what else each frame needs, and exactly that is taken:
    /// with the bound (`dice+cramer-rao`, `dice+cramer-rao+shift`), `cramer_rao`, an N×p×p
    /// `float64` array of the odometry's own bounds B = σ̂²(JᵀJ)⁻¹ for the same frames (what a
    /// data set's cramer-rao.csv holds), mixed in as ½(R + c·B), c the factor fitted at
    /// training (c_rest for a model trained on e − δ); with the shift
    /// (`dice+cramer-rao+shift`, and every method of a model trained on e − δ, `target`
    /// `error_less_shift`), `robust_shift`, an N×p `float64` array of the odometry's robust
    /// shifts δ = z − z_robust (what a data set's robust-shift.csv holds), adding δδᵀ.
    ///
    /// With `carry_over=True` (a carry-over model only), returns the covariances and each
    /// frame's carry-over A_i (N×p×p) of the previous frame's error, e_i = A_i e_{i−1} + w_i,
    /// the covariances being those of w_i (then φ, with the guard): the network's own per
    /// frame. Where a run starts, the error has no predecessor: take A = 0 and the
    /// stationary covariance P = A P Aᵀ + Q of that frame's (A, Q), as `dice predict` does.
    #[pyo3(signature = (images, *, previous=None, guard=false, cramer_rao=None, robust_shift=None, carry_over=false, batch_size=256))]
    #[allow(clippy::too_many_arguments)] // each is one of Python's keyword arguments
    fn predict<'py>(
        &self,
        py: Python<'py>,
        images: &Bound<'py, PyAny>,
        previous: Option<&Bound<'py, PyAny>>,
        guard: bool,
        cramer_rao: Option<&Bound<'py, PyAny>>,
        robust_shift: Option<&Bound<'py, PyAny>>,
        carry_over: bool,
        batch_size: usize,
    ) -> PyResult<Py<PyAny>> {
        if batch_size == 0 {
            return Err(DiceError::new_err("batch_size must be at least 1"));
        }
        if carry_over && !self.plain.has_carry_over() {
            return Err(DiceError::new_err(format!(
                "the model in {} treats errors as independent (no network.carry_over): carry_over=True is for a \
                 sequence model",
                self.path.display()
            )));
        }
        let predictor = self.predictor(guard)?;
        predictor.check_method_inputs(cramer_rao.is_some(), robust_shift.is_some()).map_err(dice_error)?;
        let frames = predictor.input_frames();
        match (frames, previous.is_some()) {
            (2, false) => {
                return Err(DiceError::new_err(format!(
                    "the model in {} reads the pair of frames the odometry aligned: give previous=",
                    self.path.display()
                )));
            }
            (1, true) => {
                return Err(DiceError::new_err(format!(
                    "the model in {} reads one frame: previous= is for a pair network",
                    self.path.display()
                )));
            }
            _ => {}
        }
        let (input, n) = self.frames(images, previous)?;
        let p = predictor.p();
        // B_i and δ_i, checked before any frame is predicted.
        let bounds = cramer_rao.map(|b| bounds(b, n, p)).transpose()?;
        let shifts = robust_shift.map(|d| shifts(d, n, p)).transpose()?;
        let (covariances, familiarity, carry_overs) = py
            .detach(|| -> Result<_, dice_train::TrainError> {
                let mut covs = Vec::with_capacity(n);
                let (mut phi, mut carry_overs) = (Vec::new(), Vec::new());
                let mut keep = |c: dice_train::Covariances| {
                    carry_overs.extend(c.carry_over);
                    match c.guarded {
                        Some((g, f)) => {
                            covs.extend(g);
                            phi.extend(f);
                        }
                        None => covs.extend(c.dice),
                    }
                };
                match input {
                    Frames::Pixels(pixels) => keep(predictor.predict_input(&pixels, batch_size)?),
                    Frames::Files(data) => predictor.for_each_chunk(&data, batch_size, |_, _, c| {
                        keep(c);
                        Ok::<_, dice_train::TrainError>(())
                    })?,
                }
                Ok((covs, phi, carry_overs))
            })
            .map_err(dice_error)?;
        let covariances = covariances
            .into_iter()
            .enumerate()
            .map(|(i, r)| predictor.combine(r, bounds.as_ref().map(|b| &b[i]), shifts.as_ref().map(|d| &d[i])))
            .collect::<Result<Vec<_>, _>>()
            .map_err(dice_error)?;
        let matrices = |ms: &[nalgebra::DMatrix<f64>]| -> Bound<'py, PyArray3<f64>> {
            let values: Vec<f64> = ms.iter().flat_map(|r| r.transpose().iter().copied().collect::<Vec<_>>()).collect();
            Array3::from_shape_vec((n, p, p), values).expect("n matrices of p×p").into_pyarray(py)
        };
        let array = matrices(&covariances);
        let phi = || -> Bound<'py, PyArray1<f64>> { Array1::from(familiarity.clone()).into_pyarray(py) };
        match (carry_over, guard) {
            (true, true) => Ok((array, matrices(&carry_overs), phi()).into_pyobject(py)?.into_any().unbind()),
            (true, false) => Ok((array, matrices(&carry_overs)).into_pyobject(py)?.into_any().unbind()),
            (false, true) => Ok((array, phi()).into_pyobject(py)?.into_any().unbind()),
            (false, false) => Ok(array.into_any().unbind()),
        }
    }

    fn __repr__(&self) -> String {
        let (h, w) = self.plain.input_shape();
        format!(
            "dice.Model({:?}, p={}, input_shape=({h}, {w}), method={:?})",
            self.path.display().to_string(),
            self.plain.p(),
            self.plain.method().name()
        )
    }
}

/// dice: covariances of a sensor's errors, predicted from its raw data by a trained run.
#[pymodule]
fn dice(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Model>()?;
    m.add("DiceError", m.py().get_type::<DiceError>())?;
    m.add("backends", BACKENDS.to_vec())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
