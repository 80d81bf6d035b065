//! `dice-onnx` owns the export of a trained dice model as one ONNX graph, for
//! ONNX Runtime, TensorRT or any other runtime on the robot's computer.
//!
//! The graph computes what [`TrainedModel::predict_covariances`] computes, in
//! `float32`:
//!
//! - input `image`, N × C × H × W in [0, 1] at the network's input size
//!   (C = 1, or 2 for a network that reads the pair: the frame, then the previous
//!   one), N dynamic;
//! - each network g_h of Eq. 10 in evaluation mode (dropout off):
//!   `input_offset` subtracted, per block Conv (zero padding k/2) → LeakyRelu →
//!   2×2 MaxPool, the map flattened channels-last, the dense layer with
//!   LeakyRelu, the linear output α = [l, d];
//! - the LDL head of Eq. 11 in the data's units: d clamped to the network's
//!   `log_variance_range` and to ±[`LOG_VARIANCE_LIMIT`], M = S L(l) diag(exp(d/2)) with
//!   S = diag(s) the error scale, R = M Mᵀ = S L diag(exp d) Lᵀ S;
//! - an ensemble's R = (1/M) Σ R_m (the moment-matched mixture);
//! - with the run's variance ceiling c, R' = D R D, D = diag(min(1, √(c_k / R_kk)));
//! - the run's method ([`Additions::method`], dice's [`Combination`], kept in the
//!   graph's metadata as `method`): with the bound (`dice+cramer-rao`,
//!   `dice+cramer-rao+shift`), an input `cramer_rao`, N × p × p, the odometry's own
//!   bound B = σ̂²(JᵀJ)⁻¹ per frame, and R'' = ½(R' + c·B) with c the run's fitted
//!   factor; with the shift (`dice+cramer-rao+shift`, and every method of a model
//!   trained on e − δ), an input `robust_shift`, N × p, the odometry's shift
//!   δ = z − z_robust per frame, and δδᵀ added to the above;
//! - output `covariance`, N × p × p;
//! - for a carry-over network (the sequence model, `NetworkConfig::carry_over`), a
//!   second output `carry_over`, N × p × p: each member's A = B·tanh(m)/m with
//!   m = √(‖B‖_∞² + ε²) from the p² values after α ([`dice_core::carry_over`]), in the
//!   data's units S A S⁻¹, averaged over the ensemble; `covariance` is then the
//!   covariance of e_i − A_i e_{i−1}.
//!
//! What stays in dice: the familiarity guard, Monte-Carlo dropout (a model
//! that uses it is refused), and the refusal of a frame whose |d| passes
//! [`LOG_VARIANCE_LIMIT`] (dice refuses it; the graph clamps it).

pub mod proto;

use dice_core::carry_over::SMOOTHING;
use dice_core::covariance::{lower_index, n_lower, n_params};
use dice_model::inference::{ExportedDense, ExportedNet};
use dice_model::trained::LOG_VARIANCE_LIMIT;
use dice_model::{CeilingMap, Combination, TrainedModel};
use prost::Message;
use proto::*;

/// The ONNX operator set the graph is written for (every operator it uses has
/// had its current form since then).
pub const OPSET: i64 = 17;

/// ONNX IR version 8, the one of opset 17 (ONNX 1.12).
const IR_VERSION: i64 = 8;

/// Names of the graph's inputs and output.
pub const INPUT: &str = "image";
pub const BOUND: &str = "cramer_rao";
pub const SHIFT: &str = "robust_shift";
pub const OUTPUT: &str = "covariance";
pub const CARRY_OVER: &str = "carry_over";

/// Why a model cannot be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The model's prediction is random (Monte-Carlo dropout), which one graph cannot reproduce.
    #[error(
        "the model averages {0} Monte-Carlo dropout draws per prediction, which one ONNX graph \
         cannot reproduce; export a model trained without mc_dropout_samples"
    )]
    MonteCarloDropout(usize),
    /// A method the model cannot give, or a bound factor given exactly when the method has no bound.
    #[error("{0}")]
    Method(String),
}

/// The method the graph gives, and what it adds to the networks' covariance R for it,
/// each through an input of its own (none by default: the graph is R = g(image)).
#[derive(Clone, Copy, Debug, Default)]
pub struct Additions {
    /// The method: with the bound an input [`BOUND`], each frame's Cramér–Rao bound B, and
    /// ½(R + c·B); with the shift an input [`SHIFT`], each frame's robust shift
    /// δ = z − z_robust, and δδᵀ added last.
    pub method: Combination,
    /// The factor c the run fitted on its training split (c_rest for a model trained on
    /// e − δ), exactly when the method mixes in the bound.
    pub cramer_rao_factor: Option<f64>,
}

/// The model, with `additions`, as the bytes of an ONNX file (see the crate's documentation).
pub fn export_onnx(model: &TrainedModel, additions: Additions) -> Result<Vec<u8>, ExportError> {
    let (method, cramer_rao_factor) = (additions.method, additions.cramer_rao_factor);
    let meta = &model.meta;
    if meta.mc_dropout_samples > 0 {
        return Err(ExportError::MonteCarloDropout(meta.mc_dropout_samples));
    }
    method.check_target(meta.target).map_err(ExportError::Method)?;
    if meta.network.carry_over && method != Combination::Dice {
        return Err(ExportError::Method(format!(
            "a sequence model (network.carry_over) gives the method dice only, not {}",
            method.name()
        )));
    }
    if method.uses_bound() != cramer_rao_factor.is_some() {
        return Err(ExportError::Method(format!(
            "the method {} {} a bound, and a factor was{} given",
            method.name(),
            if method.uses_bound() { "mixes in" } else { "has no" },
            if cramer_rao_factor.is_some() { "" } else { " not" }
        )));
    }
    let robust_shift = method.uses_shift(meta.target);
    let net = &meta.network;
    let mut g = Graph::default();
    let members = model.export();
    let (covariances, carry_overs): (Vec<String>, Vec<Option<String>>) =
        members.iter().enumerate().map(|(m, member)| g.member_covariance(m + 1, member, &meta.error_scale)).unzip();
    let mut last = g.mean("covariance", &covariances);
    let carry_over = net.carry_over.then(|| {
        let members: Vec<String> = carry_overs.into_iter().map(|a| a.expect("a carry-over member")).collect();
        let mean = g.mean("carry_over", &members);
        g.nodes.push(NodeProto {
            input: vec![mean],
            output: vec![CARRY_OVER.into()],
            name: "carry_over".into(),
            op_type: "Identity".into(),
            attribute: vec![],
        });
    });
    if let Some(ceiling) = &meta.variance_ceiling {
        last = g.below_ceiling(&last, ceiling, meta.variance_ceiling_map);
    }
    if let Some(c) = cramer_rao_factor {
        // ½(R + c·B): the scaled bound as one more member with the weight of all the networks.
        let factor = g.scalar("cramer_rao_factor", c as f32);
        let scaled = g.node("Mul", &[BOUND, &factor], vec![]);
        let sum = g.node("Add", &[&last, &scaled], vec![]);
        let half = g.scalar("one_half", 0.5);
        last = g.node("Mul", &[&sum, &half], vec![]);
    }
    if robust_shift {
        // + δδᵀ: δ as N × p × 1 times δ as N × 1 × p, broadcast to N × p × p.
        let column_axis = g.int64s("shift_column_axis".into(), &[2]);
        let row_axis = g.int64s("shift_row_axis".into(), &[1]);
        let column = g.node("Unsqueeze", &[SHIFT, &column_axis], vec![]);
        let row = g.node("Unsqueeze", &[SHIFT, &row_axis], vec![]);
        let outer = g.node("Mul", &[&column, &row], vec![]);
        last = g.node("Add", &[&last, &outer], vec![]);
    }
    g.nodes.push(NodeProto {
        input: vec![last],
        output: vec![OUTPUT.into()],
        name: "covariance".into(),
        op_type: "Identity".into(),
        attribute: vec![],
    });
    let dim = |v: Option<usize>| Dimension {
        value: Some(match v {
            Some(n) => dimension::Value::DimValue(n as i64),
            None => dimension::Value::DimParam("N".into()),
        }),
    };
    let tensor = |name: &str, dims: Vec<Dimension>, doc: &str| ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            tensor_type: Some(TensorTypeProto {
                elem_type: data_type::FLOAT,
                shape: Some(TensorShapeProto { dim: dims }),
            }),
        }),
        doc_string: doc.into(),
    };
    let p = meta.p;
    let graph = GraphProto {
        node: g.nodes,
        name: "dice".into(),
        initializer: g.constants,
        doc_string: "R = g(image): the covariance of the error of the measurement made from each frame".into(),
        input: std::iter::once(tensor(
            INPUT,
            vec![dim(None), dim(Some(net.input_frames)), dim(Some(net.input_height)), dim(Some(net.input_width))],
            "grey frames in [0, 1] at the network's input size (channel 1: the previous frame, for a pair network)",
        ))
        .chain(cramer_rao_factor.map(|_| {
            tensor(
                BOUND,
                vec![dim(None), dim(Some(meta.p)), dim(Some(meta.p))],
                "each frame's Cramér–Rao bound σ̂²(JᵀJ)⁻¹ from the odometry, in the units of the training errors",
            )
        }))
        .chain(robust_shift.then(|| {
            tensor(
                SHIFT,
                vec![dim(None), dim(Some(meta.p))],
                "each frame's robust shift δ = z − z_robust from the odometry, in the units of the training errors",
            )
        }))
        .collect(),
        output: std::iter::once(tensor(
            OUTPUT,
            vec![dim(None), dim(Some(p)), dim(Some(p))],
            "each frame's error covariance, in the units of the training errors (for a carry-over network, \
             that of e_i − A_i e_{i−1})",
        ))
        .chain(carry_over.map(|_| {
            tensor(
                CARRY_OVER,
                vec![dim(None), dim(Some(p)), dim(Some(p))],
                "each frame's carry-over A_i of the previous frame's error, e_i = A_i e_{i−1} + w_i",
            )
        }))
        .collect(),
    };
    let join = |v: &[f64]| v.iter().map(f64::to_string).collect::<Vec<_>>().join(",");
    let props = [
        ("p", p.to_string()),
        ("input_height", net.input_height.to_string()),
        ("input_width", net.input_width.to_string()),
        ("input_frames", net.input_frames.to_string()),
        ("ensemble", members.len().to_string()),
        ("error_scale", join(&meta.error_scale)),
        ("variance_ceiling", meta.variance_ceiling.as_deref().map_or_else(|| "none".into(), join)),
        ("variance_ceiling_map", meta.variance_ceiling_map.name().into()),
        ("target", meta.target.name().into()),
        ("cramer_rao_factor", cramer_rao_factor.map_or_else(|| "none".into(), |c| c.to_string())),
        ("method", method.name().into()),
        ("robust_shift", robust_shift.to_string()),
        ("carry_over", net.carry_over.to_string()),
    ];
    let model = ModelProto {
        ir_version: IR_VERSION,
        producer_name: "dice".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        doc_string: "DICE (Liu et al., ICRA 2018): a covariance network with its LDL head".into(),
        graph: Some(graph),
        opset_import: vec![OperatorSetIdProto { domain: String::new(), version: OPSET }],
        metadata_props: props
            .into_iter()
            .map(|(key, value)| StringStringEntryProto { key: key.into(), value })
            .collect(),
    };
    Ok(model.encode_to_vec())
}

/// Nodes and constants, named in the order they are made.
#[derive(Default)]
struct Graph {
    nodes: Vec<NodeProto>,
    constants: Vec<TensorProto>,
}

fn ints(name: &str, values: &[i64]) -> AttributeProto {
    AttributeProto { name: name.into(), ints: values.to_vec(), r#type: attribute_type::INTS, ..Default::default() }
}

fn int(name: &str, value: i64) -> AttributeProto {
    AttributeProto { name: name.into(), i: value, r#type: attribute_type::INT, ..Default::default() }
}

fn float(name: &str, value: f32) -> AttributeProto {
    AttributeProto { name: name.into(), f: value, r#type: attribute_type::FLOAT, ..Default::default() }
}

impl Graph {
    /// Appends `op` on `inputs`; returns its output's name.
    fn node(&mut self, op: &str, inputs: &[&str], attribute: Vec<AttributeProto>) -> String {
        let name = format!("{}_{}", op.to_lowercase(), self.nodes.len());
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![name.clone()],
            name: name.clone(),
            op_type: op.into(),
            attribute,
        });
        name
    }

    fn constant(&mut self, name: String, dims: &[usize], data_type: i32, raw_data: Vec<u8>) -> String {
        let dims = dims.iter().map(|&d| d as i64).collect();
        self.constants.push(TensorProto { dims, data_type, name: name.clone(), raw_data });
        name
    }

    fn floats(&mut self, name: String, dims: &[usize], values: &[f32]) -> String {
        assert_eq!(dims.iter().product::<usize>(), values.len(), "{name}: shape and values disagree");
        let raw = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.constant(name, dims, data_type::FLOAT, raw)
    }

    fn scalar(&mut self, name: &str, value: f32) -> String {
        self.floats(name.into(), &[], &[value])
    }

    fn int64s(&mut self, name: String, values: &[i64]) -> String {
        let raw = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.constant(name, &[values.len()], data_type::INT64, raw)
    }

    /// y = x W + b for a dense layer, as Gemm.
    fn dense(&mut self, prefix: &str, x: &str, d: &ExportedDense) -> String {
        let w = self.floats(format!("{prefix}_weight"), &[d.d_in, d.d_out], &d.weight);
        let b = self.floats(format!("{prefix}_bias"), &[d.d_out], &d.bias);
        self.node("Gemm", &[x, &w, &b], vec![])
    }

    /// D R D for each R (N × p × p) of `r`, with D = diag(min(1, c_k / R_kk)^((1−γ)/2))
    /// ([`dice_core::covariance::alpha_below_ceiling`]): the square root of the ratio for
    /// the clip (γ = 0), its fourth root for the sqrt map (γ = ½).
    fn below_ceiling(&mut self, r: &str, ceiling: &[f64], map: CeilingMap) -> String {
        let p = ceiling.len();
        // The diagonal as a column, (R ∘ I) 1, then D's diagonal as a column and a row.
        let mut identity = vec![0.0f32; p * p];
        for k in 0..p {
            identity[k * p + k] = 1.0;
        }
        let identity = self.floats("ceiling_identity".into(), &[p, p], &identity);
        let ones = self.floats("ceiling_ones".into(), &[p, 1], &vec![1.0; p]);
        let c: Vec<f32> = ceiling.iter().map(|&c| c as f32).collect();
        let c = self.floats("variance_ceiling".into(), &[p, 1], &c);
        let one = self.scalar("ceiling_one", 1.0);
        let diagonal = self.node("Mul", &[r, &identity], vec![]);
        let diagonal = self.node("MatMul", &[&diagonal, &ones], vec![]);
        let ratio = self.node("Div", &[&c, &diagonal], vec![]);
        let below_one = self.node("Min", &[&ratio, &one], vec![]);
        let mut column = self.node("Sqrt", &[&below_one], vec![]);
        if map == CeilingMap::Sqrt {
            column = self.node("Sqrt", &[&column], vec![]);
        }
        let row = self.node("Transpose", &[&column], vec![ints("perm", &[0, 2, 1])]);
        let rows_scaled = self.node("Mul", &[r, &column], vec![]);
        self.node("Mul", &[&rows_scaled, &row], vec![])
    }

    /// The mean of `members` (each `[N, p, p]`), itself for one.
    fn mean(&mut self, what: &str, members: &[String]) -> String {
        if members.len() == 1 {
            return members[0].clone();
        }
        let sum = self.node("Sum", &members.iter().map(String::as_str).collect::<Vec<_>>(), vec![]);
        let inv = self.scalar(&format!("{what}_inverse_members"), 1.0 / members.len() as f32);
        self.node("Mul", &[&sum, &inv], vec![])
    }

    /// A = B·tanh(m)/m, m = √(‖B‖_∞² + ε²), in the data's units S A S⁻¹, `[N, p, p]`, from
    /// the carry-over parameters `b` (`[N, p²]`) of member `m`.
    fn carry_over(&mut self, m: usize, b: &str, scale: &[f64]) -> String {
        let p = scale.len();
        let square = self.int64s(format!("m{m}_carry_over_shape"), &[-1, p as i64, p as i64]);
        let b = self.node("Reshape", &[b, &square], vec![]);
        let abs = self.node("Abs", &[&b], vec![]);
        let row_axis = self.int64s(format!("m{m}_carry_over_row_axis"), &[2]);
        let row_sums = self.node("ReduceSum", &[&abs, &row_axis], vec![int("keepdims", 1)]);
        let norm = self.node("ReduceMax", &[&row_sums], vec![ints("axes", &[1]), int("keepdims", 1)]);
        let norm_sq = self.node("Mul", &[&norm, &norm], vec![]);
        let eps_sq = self.scalar(&format!("m{m}_carry_over_eps_sq"), (SMOOTHING * SMOOTHING) as f32);
        let smooth = self.node("Add", &[&norm_sq, &eps_sq], vec![]);
        let smooth = self.node("Sqrt", &[&smooth], vec![]);
        let tanh = self.node("Tanh", &[&smooth], vec![]);
        let factor = self.node("Div", &[&tanh, &smooth], vec![]);
        let a = self.node("Mul", &[&b, &factor], vec![]);
        let ratio: Vec<f32> = (0..p * p).map(|k| (scale[k / p] / scale[k % p]) as f32).collect();
        let ratio = self.floats(format!("m{m}_carry_over_units"), &[p, p], &ratio);
        self.node("Mul", &[&a, &ratio], vec![])
    }

    /// Member `m`'s covariance R_m in the data's units, `[N, p, p]`, and its
    /// carry-over A_m for a carry-over network.
    fn member_covariance(&mut self, m: usize, net: &ExportedNet, scale: &[f64]) -> (String, Option<String>) {
        let p = scale.len();
        let (q, nl) = (n_params(p), n_lower(p));
        let leaky = vec![float("alpha", net.slope)];
        let mut x = INPUT.to_string();
        if net.input_offset != 0.0 {
            let offset = self.scalar(&format!("m{m}_input_offset"), net.input_offset);
            x = self.node("Sub", &[&x, &offset], vec![]);
        }
        let (k, pad) = (net.kernel as i64, (net.kernel / 2) as i64);
        for (b, conv) in net.convs.iter().enumerate() {
            let w = self.floats(
                format!("m{m}_conv{b}_weight"),
                &[conv.c_out, conv.c_in, net.kernel, net.kernel],
                &conv.weight,
            );
            let bias = self.floats(format!("m{m}_conv{b}_bias"), &[conv.c_out], &conv.bias);
            let attributes =
                vec![ints("kernel_shape", &[k, k]), ints("pads", &[pad, pad, pad, pad]), ints("strides", &[1, 1])];
            x = self.node("Conv", &[&x, &w, &bias], attributes);
            x = self.node("LeakyRelu", &[&x], leaky.clone());
            x = self.node("MaxPool", &[&x], vec![ints("kernel_shape", &[2, 2]), ints("strides", &[2, 2])]);
        }
        // The dense layers read the map channels-last, (y, x, c).
        x = self.node("Transpose", &[&x], vec![ints("perm", &[0, 2, 3, 1])]);
        x = self.node("Flatten", &[&x], vec![int("axis", 1)]);
        if let Some(hidden) = &net.hidden {
            x = self.dense(&format!("m{m}_hidden"), &x, hidden);
            x = self.node("LeakyRelu", &[&x], leaky);
        }
        let alpha = self.dense(&format!("m{m}_output"), &x, &net.output);
        let axis = self.int64s(format!("m{m}_axis1"), &[1]);
        let slice = |g: &mut Self, from: usize, to: usize, what: &str| {
            let starts = g.int64s(format!("m{m}_{what}_start"), &[from as i64]);
            let ends = g.int64s(format!("m{m}_{what}_end"), &[to as i64]);
            g.node("Slice", &[&alpha, &starts, &ends, &axis], vec![])
        };
        let carry_over = (net.output.d_out > q).then(|| {
            let b = slice(self, q, q + p * p, "b");
            self.carry_over(m, &b, scale)
        });
        // d, clamped as prediction clamps it, and exp(d/2) = √D.
        let d = slice(self, nl, q, "d");
        let limit = LOG_VARIANCE_LIMIT as f32;
        let lo = self.scalar(&format!("m{m}_d_min"), net.d_limits.0.max(-limit));
        let hi = self.scalar(&format!("m{m}_d_max"), net.d_limits.1.min(limit));
        let d = self.node("Clip", &[&d, &lo, &hi], vec![]);
        let half = self.scalar(&format!("m{m}_half"), 0.5);
        let half_d = self.node("Mul", &[&d, &half], vec![]);
        let sqrt_d = self.node("Exp", &[&half_d], vec![]);
        let shape = self.int64s(format!("m{m}_row_shape"), &[-1, 1, p as i64]);
        let sqrt_d = self.node("Reshape", &[&sqrt_d, &shape], vec![]);
        // S L(l), flattened row-major: l E + diag(s), with E[k, i p + j] = s_i where k
        // is the position of L's entry (i, j) in l (Eq. 11's unit lower-triangular L).
        let mut diagonal = vec![0.0f32; p * p];
        for i in 0..p {
            diagonal[i * p + i] = scale[i] as f32;
        }
        let diagonal = self.floats(format!("m{m}_scale_diagonal"), &[p * p], &diagonal);
        let scaled_l = if nl == 0 {
            diagonal
        } else {
            let l = slice(self, 0, nl, "l");
            let mut placement = vec![0.0f32; nl * p * p];
            for i in 1..p {
                for j in 0..i {
                    placement[lower_index(i, j) * p * p + i * p + j] = scale[i] as f32;
                }
            }
            let placement = self.floats(format!("m{m}_lower_placement"), &[nl, p * p], &placement);
            let lower = self.node("MatMul", &[&l, &placement], vec![]);
            self.node("Add", &[&lower, &diagonal], vec![])
        };
        let square = self.int64s(format!("m{m}_square_shape"), &[-1, p as i64, p as i64]);
        let scaled_l = self.node("Reshape", &[&scaled_l, &square], vec![]);
        // M = S L √D (√D scales the columns), R = M Mᵀ.
        let factor = self.node("Mul", &[&scaled_l, &sqrt_d], vec![]);
        let factor_t = self.node("Transpose", &[&factor], vec![ints("perm", &[0, 2, 1])]);
        (self.node("MatMul", &[&factor, &factor_t], vec![]), carry_over)
    }
}
