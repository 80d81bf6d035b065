//! The covariance network g_h of Eq. 10: a convolutional feature extractor f_k
//! followed by a fully connected layer and a linear output of q = p(p+1)/2
//! free parameters α = [l, d].
//!
//! The default is the network of Sec. V-C: a 48×64 greyscale input, two blocks
//! of a 5×5 convolution with 32 kernels, leaky ReLU and 2×2 max-pooling, one
//! fully connected layer of 256 units with leaky ReLU, dropout 0.5, and the
//! linear output. `conv_channels: []` gives the reduced network of Sec. IV-B
//! (no convolution), `hidden: 0` drops the fully connected layer.

use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Dropout, DropoutConfig, LeakyRelu, LeakyReluConfig, Linear, LinearConfig, PaddingConfig2d};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::conv_block::conv_block;
use dice_core::covariance::n_params;

/// The architecture, as stored in a run directory's `model.json` and in the
/// `network` block of a training config. Every field has the paper's default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetworkConfig {
    /// Input image height in pixels (the paper: 48).
    pub input_height: usize,
    /// Input image width in pixels (the paper: 64).
    pub input_width: usize,
    /// Output channels of each convolution block; its length is the number of
    /// blocks (the paper: `[32, 32]`; `[]` is the reduced network of Sec. IV-B).
    pub conv_channels: Vec<usize>,
    /// Side of the square convolution kernels, odd (the paper: 5).
    pub kernel_size: usize,
    /// Units of the fully connected layer; 0 for none (the paper: 256).
    pub hidden: usize,
    /// Dropout rate before the output layer (the paper: 0.5).
    pub dropout: f64,
    /// Negative slope of the leaky ReLU (Maas et al., the paper's ref. [9]: 0.01).
    pub leaky_slope: f64,
    /// Floor and ceiling `[lo, hi]` on the predicted log-variances d (in the scaled
    /// error units, where the training set's variance is 1, so d = 0 is "typical"):
    /// d is clamped to them in training and prediction alike. `null`: no limits (the paper).
    pub log_variance_range: Option<[f64; 2]>,
    /// Subtracted from every input pixel (intensities in [0, 1]) before the first
    /// convolution. The convolutions pad with zeros, so with 0 (the paper) the
    /// border of every mid-grey frame reads as an edge; 0.5 centres the input so
    /// that the padding reads as mid-grey. Left out of model.json when 0, so such
    /// models stay readable by versions without it.
    #[serde(skip_serializing_if = "is_zero")]
    pub input_offset: f64,
    /// Images per sample, the input's channels: 1, the frame the measurement
    /// ends at (the paper); 2, that frame and the one its motion starts from, the
    /// pair the odometry aligned (an occluded or blank frame shows in either).
    /// Left out of model.json when 1.
    #[serde(skip_serializing_if = "is_one")]
    pub input_frames: usize,
    /// The sequence model of the errors (issue 47): besides α, the output layer gives
    /// p² more values B, the carry-over A_i = B·tanh(m)/m of
    /// [`dice_core::carry_over`] (‖A_i‖_∞ < 1), and R is then Q_i, the covariance of
    /// e_i − A_i e_{i−1}, trained by the conditional likelihood of each error given the
    /// one before. `false` (the paper): errors independent. Left out of model.json
    /// when false.
    #[serde(skip_serializing_if = "is_false")]
    pub carry_over: bool,
}

/// Most weights a network may have (1 GiB of f32): a larger one is refused before allocation.
const MAX_WEIGHTS: u128 = 1 << 28;

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

fn is_one(v: &usize) -> bool {
    *v == 1
}

fn is_false(v: &bool) -> bool {
    !*v
}

impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            input_height: 48,
            input_width: 64,
            conv_channels: vec![32, 32],
            kernel_size: 5,
            hidden: 256,
            dropout: 0.5,
            leaky_slope: 0.01,
            log_variance_range: None,
            input_offset: 0.0,
            input_frames: 1,
            carry_over: false,
        }
    }
}

impl NetworkConfig {
    /// The architectures every forward pass is tested on against Burn's modules
    /// ([`DiceNet::forward`]): the fused convolution block (each block's shape),
    /// `FastNet` and the ONNX graph all iterate over this one list, so that an
    /// architecture a pass gets wrong fails its test. It spans the fields that change
    /// the computation: the paper's network (Sec. V-C), odd sizes (pooling floors), no
    /// hidden layer, a 3×3 kernel, limits on d, no convolution (Sec. IV-B), another
    /// leaky slope, the centred input, pairs of frames with and without convolutions,
    /// and the carry-over's wider output.
    pub fn conformance_cases() -> Vec<NetworkConfig> {
        let small = |h, w, conv_channels: Vec<usize>, hidden| NetworkConfig {
            input_height: h,
            input_width: w,
            conv_channels,
            hidden,
            ..Default::default()
        };
        vec![
            NetworkConfig::default(),
            small(12, 16, vec![4, 3], 5),
            NetworkConfig { kernel_size: 3, log_variance_range: Some([-0.05, 0.05]), ..small(13, 19, vec![3], 0) },
            NetworkConfig { leaky_slope: 0.2, ..small(6, 7, vec![], 4) },
            NetworkConfig { input_offset: 0.5, ..small(48, 64, vec![8, 8], 16) },
            NetworkConfig { input_frames: 2, ..small(10, 12, vec![4, 3], 5) },
            NetworkConfig { input_frames: 2, ..small(6, 5, vec![], 0) },
            NetworkConfig {
                input_frames: 2,
                carry_over: true,
                log_variance_range: Some([-0.05, 0.05]),
                ..small(10, 12, vec![4], 6)
            },
        ]
    }

    /// Checks the architecture can be built, with a message naming the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.input_height == 0 || self.input_width == 0 {
            return Err("input_height and input_width must be positive".into());
        }
        if self.kernel_size.is_multiple_of(2) {
            return Err(format!("kernel_size must be odd, got {}", self.kernel_size));
        }
        if self.conv_channels.contains(&0) {
            return Err("conv_channels entries must be positive".into());
        }
        let (h, w) = self.feature_map_size();
        if h == 0 || w == 0 {
            return Err(format!(
                "{} pooling blocks reduce a {}x{} input to nothing",
                self.conv_channels.len(),
                self.input_height,
                self.input_width
            ));
        }
        // Weights: k²·c_in·c_out per convolution, r·hidden for the dense layer (the output
        // layer's width is at most 21, or 57 with the carry-over, at p = 6). Counted in u128
        // so that no size overflows.
        let mut weights: u128 = 0;
        let mut c_in = self.input_frames as u128;
        for &c in &self.conv_channels {
            weights += (self.kernel_size as u128).pow(2) * c_in * c as u128;
            c_in = c as u128;
        }
        let (fh, fw) = self.feature_map_size();
        let features = fh as u128 * fw as u128 * c_in;
        weights += features * self.hidden.max(self.n_outputs(6)) as u128;
        if weights > MAX_WEIGHTS {
            return Err(format!(
                "the network would have {weights} weights ({:.1} GiB of f32, with as much again for the \
                 optimiser); at most {MAX_WEIGHTS}: reduce conv_channels, hidden or the input size",
                weights as f64 * 4.0 / (1u64 << 30) as f64
            ));
        }
        if let Some([lo, hi]) = self.log_variance_range
            && lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less)
        {
            return Err(format!("log_variance_range must be [lo, hi] with lo < hi, got [{lo}, {hi}]"));
        }
        if !self.input_offset.is_finite() {
            return Err(format!("input_offset must be finite, got {}", self.input_offset));
        }
        if !(1..=2).contains(&self.input_frames) {
            return Err(format!("input_frames must be 1 (the frame) or 2 (the pair), got {}", self.input_frames));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(format!("dropout must be in [0, 1), got {}", self.dropout));
        }
        Ok(())
    }

    /// Height and width after every 2×2 pooling (each halves, rounding down).
    pub fn feature_map_size(&self) -> (usize, usize) {
        let n = self.conv_channels.len() as u32;
        (self.input_height >> n, self.input_width >> n)
    }

    /// Length r of the vectorised features f_k(ξ) (Eq. 4).
    pub fn n_features(&self) -> usize {
        let (h, w) = self.feature_map_size();
        h * w * self.conv_channels.last().copied().unwrap_or(self.input_frames)
    }

    /// Values of one sample's input: `input_frames` frames of `input_height × input_width`.
    pub fn input_len(&self) -> usize {
        self.input_frames * self.input_height * self.input_width
    }

    /// Width of the output layer for p-dimensional errors: α's q = p(p+1)/2, and the
    /// carry-over's p² where [`Self::carry_over`].
    pub fn n_outputs(&self, p: usize) -> usize {
        n_params(p) + if self.carry_over { p * p } else { 0 }
    }

    /// Length of the penultimate features ([`DiceNet::features`]).
    pub fn n_penultimate(&self) -> usize {
        if self.hidden > 0 { self.hidden } else { self.n_features() }
    }

    /// Lengths of the blocks of the familiarity guard's features, in order: each
    /// convolution block's channel means, then the penultimate features.
    pub fn guard_feature_blocks(&self) -> Vec<usize> {
        self.conv_channels.iter().copied().chain([self.n_penultimate()]).collect()
    }
}

/// A weight tensor and its bias.
pub type Layer<const D: usize> = (Tensor<D>, Option<Tensor<1>>);

/// The weights of a [`DiceNet`] ([`DiceNet::parts`]).
pub struct NetParts {
    /// Each convolution's `[c_out, c_in, k, k]` weight and bias.
    pub convs: Vec<Layer<4>>,
    /// The fully connected layer, if any.
    pub hidden: Option<Layer<2>>,
    /// The output layer.
    pub output: Layer<2>,
    /// Floor and ceiling on d (±∞ for none).
    pub d_limits: (f64, f64),
    /// Subtracted from every pixel first.
    pub input_offset: f64,
}

/// The network g_h(ξ) = W f_k(ξ) + b of Eq. 10.
#[derive(Module, Debug)]
pub struct DiceNet {
    convs: Vec<Conv2d>,
    activation: LeakyRelu,
    hidden: Option<Linear>,
    dropout: Dropout,
    output: Linear,
    /// Error dimension p, and the limits on d (±∞ for none).
    p: usize,
    d_min: f64,
    d_max: f64,
    /// Subtracted from every input pixel first ([`NetworkConfig::input_offset`]).
    input_offset: f64,
}

impl DiceNet {
    /// A freshly initialised network for p-dimensional errors.
    pub fn new(config: &NetworkConfig, p: usize, device: &Device) -> Self {
        let pad = config.kernel_size / 2;
        let mut convs = Vec::new();
        let mut in_ch = config.input_frames;
        for &out_ch in &config.conv_channels {
            convs.push(
                Conv2dConfig::new([in_ch, out_ch], [config.kernel_size, config.kernel_size])
                    .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
                    .init(device),
            );
            in_ch = out_ch;
        }
        let features = config.n_features();
        let (hidden, out_in) = if config.hidden > 0 {
            (Some(LinearConfig::new(features, config.hidden).init(device)), config.hidden)
        } else {
            (None, features)
        };
        Self {
            convs,
            activation: LeakyReluConfig::new().with_negative_slope(config.leaky_slope).init(),
            hidden,
            dropout: DropoutConfig::new(config.dropout).init(),
            output: LinearConfig::new(out_in, config.n_outputs(p)).init(device),
            p,
            d_min: config.log_variance_range.map_or(f64::NEG_INFINITY, |r| r[0]),
            d_max: config.log_variance_range.map_or(f64::INFINITY, |r| r[1]),
            input_offset: config.input_offset,
        }
    }

    /// Sets the output layer to W = 0, b = `alpha`, so that the network predicts the
    /// covariance whose free parameters are `alpha` for every input (used to start
    /// from the training set's constant covariance; for a carry-over network `alpha`
    /// is followed by the constant carry-over's parameters B).
    pub fn with_constant_output(mut self, alpha: &[f32]) -> Self {
        let weight = self.output.weight.val();
        let device = weight.device();
        let dims = weight.dims();
        assert_eq!(dims[1], alpha.len(), "alpha length must equal the output width");
        self.output.weight = Param::from_tensor(Tensor::zeros(dims, &device));
        self.output.bias =
            Some(Param::from_tensor(Tensor::from_data(TensorData::new(alpha.to_vec(), [alpha.len()]), &device)));
        self
    }

    /// α = g_h(ξ) for images `[batch, input_frames, height, width]`, returns `[batch, q]`
    /// (then the carry-over's p² parameters B for a carry-over network:
    /// [`NetworkConfig::n_outputs`] columns).
    pub fn forward(&self, images: Tensor<4>) -> Tensor<2> {
        self.head(self.features(images))
    }

    /// The penultimate features of `[batch, input_frames, height, width]` images, `[batch, r']`:
    /// the fully connected layer's activations (or f_k(ξ) of Eq. 4 without one).
    pub fn features(&self, images: Tensor<4>) -> Tensor<2> {
        self.features_and_channel_means(images, false).0
    }

    /// The penultimate features and, if `channel_means`, each convolution block's
    /// output averaged over the map, `[batch, channels]` per block: the spaces in
    /// which the familiarity guard measures distances.
    pub fn features_and_channel_means(&self, images: Tensor<4>, channel_means: bool) -> (Tensor<2>, Vec<Tensor<2>>) {
        let mut x = if self.input_offset != 0.0 { images - self.input_offset as f32 } else { images };
        let mut means = Vec::new();
        for conv in &self.convs {
            x = conv_block(conv, x, self.activation.negative_slope);
            if channel_means {
                means.push(x.clone().mean_dim(3).mean_dim(2).flatten(1, 3));
            }
        }
        let x: Tensor<2> = x.flatten(1, 3);
        let features = match &self.hidden {
            Some(hidden) => self.activation.forward(hidden.forward(x)),
            None => x,
        };
        (features, means)
    }

    /// The weights, for [`crate::inference::FastNet`]: each convolution's weight and
    /// bias, the hidden and output layers' (`[d_input, d_output]`) and bias, and the limits on d.
    pub fn parts(&self) -> NetParts {
        let dense = |l: &Linear| (l.weight.val(), l.bias.as_ref().map(|b| b.val()));
        NetParts {
            convs: self.convs.iter().map(|c| (c.weight.val(), c.bias.as_ref().map(|b| b.val()))).collect(),
            hidden: self.hidden.as_ref().map(dense),
            output: dense(&self.output),
            d_limits: (self.d_min, self.d_max),
            input_offset: self.input_offset,
        }
    }

    /// α (and B) from penultimate features: dropout, the linear output, and the limits on d.
    pub fn head(&self, features: Tensor<2>) -> Tensor<2> {
        let alpha = self.output.forward(self.dropout.forward(features));
        if self.d_min.is_finite() || self.d_max.is_finite() {
            let [_, width] = alpha.dims();
            let nl = n_params(self.p) - self.p;
            let d = alpha.clone().narrow(1, nl, self.p).clamp(self.d_min.max(-1e30), self.d_max.min(1e30));
            let mut parts = vec![d];
            if nl > 0 {
                parts.insert(0, alpha.clone().narrow(1, 0, nl));
            }
            if width > nl + self.p {
                parts.push(alpha.narrow(1, nl + self.p, width - nl - self.p));
            }
            return Tensor::cat(parts, 1);
        }
        alpha
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::pseudo_random;

    #[test]
    fn a_carry_over_network_whose_carry_over_is_zero_predicts_the_per_frame_networks_covariances() {
        // The same weights, and zero rows for B: α bit for bit, and A = 0 for every frame.
        let device = Device::flex();
        let cfg = NetworkConfig {
            input_height: 12,
            input_width: 16,
            conv_channels: vec![3],
            hidden: 5,
            ..Default::default()
        };
        let (p, n) = (3, 7);
        let plain = DiceNet::new(&cfg, p, &device);
        let seq_cfg = NetworkConfig { carry_over: true, ..cfg.clone() };
        let mut seq = DiceNet::new(&seq_cfg, p, &device);
        (seq.convs, seq.hidden) = (plain.convs.clone(), plain.hidden.clone());
        let weight = plain.output.weight.val();
        let d_in = weight.dims()[0];
        seq.output.weight = Param::from_tensor(Tensor::cat(vec![weight, Tensor::zeros([d_in, p * p], &device)], 1));
        let bias = plain.output.bias.as_ref().expect("a bias").val();
        seq.output.bias = Some(Param::from_tensor(Tensor::cat(vec![bias, Tensor::zeros([p * p], &device)], 0)));
        let scale = vec![0.5, 2.0, 0.01];
        let run = |net: &DiceNet, cfg: &NetworkConfig| {
            let meta = crate::ModelMeta::new(cfg.clone(), scale.clone()).unwrap();
            crate::TrainedModel::new(std::slice::from_ref(net), meta)
                .run(&pseudo_random(n * 12 * 16, 5), 4, false)
                .unwrap()
        };
        let (per_frame, sequence) = (run(&plain, &cfg), run(&seq, &seq_cfg));
        assert_eq!(per_frame.alpha, sequence.alpha);
        assert!(per_frame.carry_over.is_empty() && sequence.carry_over.len() == n);
        assert!(sequence.carry_over.iter().all(|a| a.iter().all(|&v| v == 0.0)));
    }

    #[test]
    fn input_offset_shifts_the_pixels_before_the_first_convolution() {
        let device = Device::flex();
        let cfg = NetworkConfig {
            input_height: 8,
            input_width: 10,
            conv_channels: vec![3],
            hidden: 4,
            input_offset: 0.5,
            ..Default::default()
        };
        let net = DiceNet::new(&cfg, 2, &device).valid();
        let mut plain = net.clone();
        plain.input_offset = 0.0;
        let images = pseudo_random(2 * 80, 3);
        let alpha = |net: &DiceNet, pixels: Vec<f32>| {
            net.forward(Tensor::from_data(TensorData::new(pixels, [2, 1, 8, 10]), &device))
                .into_data()
                .try_to_vec::<f32>()
                .unwrap()
        };
        // The offset network on x is the plain one on x − 0.5, and differs from the plain one on x
        // (the zero padding makes a shift of the input more than a change of bias).
        let shifted = images.iter().map(|v| v - 0.5).collect();
        assert_eq!(alpha(&net, images.clone()), alpha(&plain, shifted));
        assert_ne!(alpha(&net, images.clone()), alpha(&plain, images));
        let bad = NetworkConfig { input_offset: f64::NAN, ..Default::default() };
        assert!(bad.validate().unwrap_err().contains("input_offset"));
        // A network too large to allocate is refused by its size, before any allocation.
        let huge = NetworkConfig { conv_channels: vec![100_000, 100_000], ..Default::default() };
        assert!(huge.validate().unwrap_err().contains("weights"), "{:?}", huge.validate());
        assert!(NetworkConfig::default().validate().is_ok());
        // model.json: absent at 0 (readable by versions without it), kept otherwise.
        assert!(!serde_json::to_string(&NetworkConfig::default()).unwrap().contains("input_offset"));
        let back: NetworkConfig = serde_json::from_str(&serde_json::to_string(&cfg).unwrap()).unwrap();
        assert_eq!(back, cfg);
    }
}
