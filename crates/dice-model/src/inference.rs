//! A forward pass of the trained network for prediction on the CPU, outside Burn:
//! the same function g_h(ξ) of Eq. 10 as [`DiceNet::forward`] in validation mode,
//! computed in a layout chosen for it.
//!
//! Activations are kept channels-last (H × W × C). A convolution is an im2col
//! band of output rows times the kernel matrix, one `gemm` (the matrix product
//! of Burn's CPU backend) per band, followed in the same pass by the bias, the
//! leaky ReLU and the 2×2 max-pooling, so that a band never leaves the cache; the
//! bands of every frame of a block run in parallel. The fully connected layers
//! are one `gemm` for the whole block. The first layer's weight rows are
//! permuted once so that it reads the channels-last features in place of Burn's
//! (C, H, W) flattening.

use burn::tensor::Tensor;
use rayon::prelude::*;

use crate::network::{DiceNet, NetworkConfig};

/// Conv output rows per band (even, so that a band pools to whole rows).
const BAND_ROWS: usize = 4;

/// One convolution block: weights as a (k·k·C_in) × C_out matrix, rows in (dy, dx, c_in) order.
#[derive(Clone, Debug)]
struct ConvBlock {
    weights: Vec<f32>,
    bias: Vec<f32>,
    c_in: usize,
    c_out: usize,
    /// Input height and width.
    h: usize,
    w: usize,
}

/// A dense layer: `weights` is d_in × d_out row-major.
#[derive(Clone, Debug)]
struct Dense {
    weights: Vec<f32>,
    bias: Vec<f32>,
    d_in: usize,
    d_out: usize,
}

/// The network's weights, laid out for [`FastNet::forward`].
#[derive(Clone, Debug)]
pub struct FastNet {
    convs: Vec<ConvBlock>,
    hidden: Option<Dense>,
    output: Dense,
    kernel: usize,
    slope: f32,
    p: usize,
    d_limits: (f32, f32),
    input_offset: f32,
    /// Images per sample (the first convolution's input channels).
    channels: usize,
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().expect("weights are f32")
}

/// SplitMix64's step: a well-mixed 64-bit hash.
fn splitmix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// C = A · B for row-major A (m × k), B (k × n), C (m × n).
pub(crate) fn matmul(c: &mut [f32], a: &[f32], b: &[f32], m: usize, k: usize, n: usize, parallel: bool) {
    assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n);
    let parallelism = if parallel { gemm::Parallelism::Rayon(0) } else { gemm::Parallelism::None };
    // SAFETY: the three buffers hold the row-major matrices asserted above.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            false,
            a.as_ptr(),
            1,
            k as isize,
            b.as_ptr(),
            1,
            n as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// One convolution block of an exported network: maxpool₂ₓ₂(leaky(conv(x))).
#[derive(Clone, Debug)]
pub struct ExportedConv {
    /// The kernels, `[c_out, c_in, k, k]` row-major (Burn's and ONNX's layout).
    pub weight: Vec<f32>,
    /// One bias per output channel.
    pub bias: Vec<f32>,
    /// Input and output channels.
    pub c_in: usize,
    pub c_out: usize,
}

/// A dense layer of an exported network: y = x W + b, `weight` d_in × d_out row-major.
#[derive(Clone, Debug)]
pub struct ExportedDense {
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
    pub d_in: usize,
    pub d_out: usize,
}

/// The network as plain arrays, for writing it in another format (ONNX). The first
/// dense layer reads the last block's map flattened channels-last, (y, x, c).
#[derive(Clone, Debug)]
pub struct ExportedNet {
    pub convs: Vec<ExportedConv>,
    /// Side of the square kernels; the convolutions pad by `kernel / 2` with zeros.
    pub kernel: usize,
    pub hidden: Option<ExportedDense>,
    pub output: ExportedDense,
    /// Negative slope of every leaky ReLU.
    pub slope: f32,
    /// Floor and ceiling on d (±1e30 for none).
    pub d_limits: (f32, f32),
    /// Subtracted from every pixel first.
    pub input_offset: f32,
    /// Images per sample (the input's channels).
    pub channels: usize,
}

impl FastNet {
    /// The weights of `net` (built with `config`, for p-dimensional errors).
    pub fn from_net(net: &DiceNet, config: &NetworkConfig, p: usize) -> Self {
        let parts = net.parts();
        let k = config.kernel_size;
        let (mut h, mut w) = (config.input_height, config.input_width);
        let mut convs = Vec::new();
        for (weight, bias) in parts.convs {
            let [c_out, c_in, kh, kw] = weight.dims();
            assert_eq!((kh, kw), (k, k));
            let wt = values(weight);
            // Burn's [c_out, c_in, dy, dx] → rows (dy, dx, c_in), columns c_out.
            let mut weights = vec![0.0; k * k * c_in * c_out];
            for co in 0..c_out {
                for ci in 0..c_in {
                    for dy in 0..k {
                        for dx in 0..k {
                            weights[((dy * k + dx) * c_in + ci) * c_out + co] =
                                wt[((co * c_in + ci) * k + dy) * k + dx];
                        }
                    }
                }
            }
            let bias = bias.map(values).unwrap_or_else(|| vec![0.0; c_out]);
            convs.push(ConvBlock { weights, bias, c_in, c_out, h, w });
            (h, w) = (h / 2, w / 2);
        }
        let c = convs.last().map_or(config.input_frames, |b| b.c_out);
        let dense = |(weight, bias): (Tensor<2>, Option<Tensor<1>>)| {
            let [d_in, d_out] = weight.dims();
            let weights = values(weight);
            let bias = bias.map(values).unwrap_or_else(|| vec![0.0; d_out]);
            Dense { weights, bias, d_in, d_out }
        };
        // The first dense layer reads Burn's (c, y, x) flattening; give it (y, x, c) rows.
        let to_channels_last = |mut d: Dense| {
            let mut weights = vec![0.0; d.weights.len()];
            for ch in 0..c {
                for y in 0..h {
                    for x in 0..w {
                        let (from, to) = ((ch * h + y) * w + x, (y * w + x) * c + ch);
                        weights[to * d.d_out..(to + 1) * d.d_out]
                            .copy_from_slice(&d.weights[from * d.d_out..(from + 1) * d.d_out]);
                    }
                }
            }
            d.weights = weights;
            d
        };
        let (hidden, output) = match parts.hidden {
            // (hidden and output are Burn's Linear weights: d_input × d_output.)
            Some(hd) => (Some(to_channels_last(dense(hd))), dense(parts.output)),
            None => (None, to_channels_last(dense(parts.output))),
        };
        let (lo, hi) = parts.d_limits;
        Self {
            convs,
            hidden,
            output,
            kernel: k,
            slope: config.leaky_slope as f32,
            p,
            d_limits: (lo.max(-1e30) as f32, hi.min(1e30) as f32),
            input_offset: parts.input_offset as f32,
            channels: config.input_frames,
        }
    }

    /// The weights as plain arrays ([`ExportedNet`]).
    pub fn export(&self) -> ExportedNet {
        let k = self.kernel;
        let convs = self
            .convs
            .iter()
            .map(|b| {
                // Rows (dy, dx, c_in), columns c_out → [c_out, c_in, dy, dx].
                let mut weight = vec![0.0; b.weights.len()];
                for co in 0..b.c_out {
                    for ci in 0..b.c_in {
                        for dy in 0..k {
                            for dx in 0..k {
                                weight[((co * b.c_in + ci) * k + dy) * k + dx] =
                                    b.weights[((dy * k + dx) * b.c_in + ci) * b.c_out + co];
                            }
                        }
                    }
                }
                ExportedConv { weight, bias: b.bias.clone(), c_in: b.c_in, c_out: b.c_out }
            })
            .collect();
        let dense =
            |d: &Dense| ExportedDense { weight: d.weights.clone(), bias: d.bias.clone(), d_in: d.d_in, d_out: d.d_out };
        ExportedNet {
            convs,
            kernel: k,
            hidden: self.hidden.as_ref().map(dense),
            output: dense(&self.output),
            slope: self.slope,
            d_limits: self.d_limits,
            input_offset: self.input_offset,
            channels: self.channels,
        }
    }

    /// α for `n` samples (`[n, c, h, w]` row-major), and if `channel_means`, the guard's
    /// features per image (each block's channel means, then the penultimate layer).
    pub fn forward(&self, images: &[f32], n: usize, channel_means: bool) -> (Vec<f32>, Vec<Vec<f32>>) {
        let (mut alpha, means) = self.forward_sampled(images, n, channel_means, None);
        (alpha.pop().expect("one α"), means)
    }

    /// As [`Self::forward`], with `mc = Some((T, rate))`: α under T dropout masks
    /// (Monte-Carlo dropout), one `[n, q]` block per draw.
    pub fn forward_sampled(
        &self,
        images: &[f32],
        n: usize,
        channel_means: bool,
        mc: Option<(usize, f32)>,
    ) -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
        let mut x: Vec<f32> = if self.channels == 1 {
            images.iter().map(|v| v - self.input_offset).collect()
        } else {
            // A pair's (c, y, x) planes, interleaved channels-last.
            let c = self.channels;
            let hw = images.len() / (n * c);
            images
                .chunks(c * hw)
                .flat_map(|s| (0..hw).flat_map(move |i| (0..c).map(move |ch| s[ch * hw + i])))
                .map(|v| v - self.input_offset)
                .collect()
        };
        let mut means: Vec<Vec<f32>> = vec![Vec::new(); if channel_means { n } else { 0 }];
        for block in &self.convs {
            x = self.conv_block(block, &x, n);
            if channel_means {
                let (hw, c) = ((block.h / 2) * (block.w / 2), block.c_out);
                for (frame, m) in x.chunks(hw * c).zip(&mut means) {
                    let mut sum = vec![0.0f32; c];
                    for px in frame.chunks(c) {
                        sum.iter_mut().zip(px).for_each(|(s, v)| *s += v);
                    }
                    m.extend(sum.iter().map(|s| s / hw as f32));
                }
            }
        }
        let leaky = |v: f32| if v >= 0.0 { v } else { v * self.slope };
        if let Some(hd) = &self.hidden {
            x = self.dense(hd, &x, n);
            x.iter_mut().for_each(|v| *v = leaky(*v));
        }
        if channel_means {
            let r = x.len() / n;
            for (m, f) in means.iter_mut().zip(x.chunks(r)) {
                // Without a hidden layer the features are the maps (or the input), in Burn's (c, y, x) order.
                let c = if self.hidden.is_some() { 1 } else { self.convs.last().map_or(self.channels, |b| b.c_out) };
                let hw = f.len() / c;
                m.extend((0..c).flat_map(|ch| (0..hw).map(move |i| f[i * c + ch])));
            }
        }
        let alpha = self.head(&x, n);
        let alpha = match mc {
            None => vec![alpha],
            Some((samples, rate)) => self.dropout_samples(&x, n, samples, rate),
        };
        (alpha, means)
    }

    /// α from penultimate features `x` (`n` rows): the output layer and the limits on d.
    fn head(&self, x: &[f32], n: usize) -> Vec<f32> {
        let mut alpha = self.dense(&self.output, x, n);
        // d follows l; a carry-over network's B follows d.
        let d_end = dice_core::covariance::n_params(self.p);
        for row in alpha.chunks_mut(self.output.d_out) {
            for d in &mut row[d_end - self.p..d_end] {
                *d = d.clamp(self.d_limits.0, self.d_limits.1);
            }
        }
        alpha
    }

    /// Monte-Carlo dropout (Gal and Ghahramani, ICML 2016): α under `samples` draws
    /// of the dropout mask (each unit kept with probability 1 − `rate`, scaled by
    /// 1/(1 − `rate`)), as in training. A frame's masks are drawn from a hash of its
    /// features, so a frame gets the same prediction in any batch.
    fn dropout_samples(&self, x: &[f32], n: usize, samples: usize, rate: f32) -> Vec<Vec<f32>> {
        let r = x.len() / n;
        let keep = 1.0 - rate;
        let seeds: Vec<u64> = x
            .chunks(r)
            .map(|f| f.iter().fold(0x243F_6A88_85A3_08D3, |h, v| splitmix(h ^ v.to_bits() as u64)))
            .collect();
        (0..samples)
            .map(|t| {
                let masked: Vec<f32> = x
                    .chunks(r)
                    .zip(&seeds)
                    .flat_map(|(f, &seed)| {
                        let mut state = splitmix(seed ^ (t as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
                        f.iter().map(move |&v| {
                            state = splitmix(state);
                            let u = (state >> 40) as f32 / (1u64 << 24) as f32;
                            if u < keep { v / keep } else { 0.0 }
                        })
                    })
                    .collect();
                self.head(&masked, n)
            })
            .collect()
    }

    fn dense(&self, d: &Dense, x: &[f32], n: usize) -> Vec<f32> {
        let mut out: Vec<f32> = d.bias.iter().copied().cycle().take(n * d.d_out).collect();
        let mut product = vec![0.0; n * d.d_out];
        matmul(&mut product, x, &d.weights, n, d.d_in, d.d_out, n >= 16);
        out.iter_mut().zip(&product).for_each(|(o, p)| *o += p);
        out
    }

    /// Convolution ("same" padding), bias, leaky ReLU and 2×2 max-pooling of `n`
    /// channels-last frames; returns the pooled maps, channels-last.
    fn conv_block(&self, b: &ConvBlock, x: &[f32], n: usize) -> Vec<f32> {
        let (k, pad) = (self.kernel, self.kernel / 2);
        let (h, w, ci, co) = (b.h, b.w, b.c_in, b.c_out);
        let (ph, pw) = (h / 2, w / 2);
        let kk = k * k * ci;
        let bands = ph.div_ceil(BAND_ROWS / 2);
        let mut out = vec![0.0f32; n * ph * pw * co];
        let band_len = (BAND_ROWS / 2) * pw * co;
        // Each frame's pooled rows, split into bands of BAND_ROWS / 2 pooled rows.
        let chunks: Vec<(usize, usize, &mut [f32])> = out
            .chunks_mut(ph * pw * co)
            .enumerate()
            .flat_map(|(f, frame)| frame.chunks_mut(band_len).enumerate().map(move |(band, dst)| (f, band, dst)))
            .collect();
        debug_assert_eq!(chunks.len(), n * bands);
        chunks.into_par_iter().for_each(|(f, band, dst)| {
            let src = &x[f * h * w * ci..(f + 1) * h * w * ci];
            let y0 = band * BAND_ROWS;
            let rows = dst.len() / (pw * co) * 2;
            // im2col of the band's conv rows (only the 2·pw columns that pooling reads):
            // for each kernel row dy, the k·c_in values of a patch row are contiguous in
            // the channels-last source, so they are copied at once; padding is zero.
            let cols = 2 * pw;
            SCRATCH.with_borrow_mut(|(patches, conv)| {
                patches.resize(rows * cols * kk, 0.0);
                conv.resize(rows * cols * co, 0.0);
                for r in 0..rows {
                    let y = y0 + r;
                    for xo in 0..cols {
                        let row = &mut patches[(r * cols + xo) * kk..(r * cols + xo + 1) * kk];
                        // Source columns xo − pad … xo − pad + k − 1, clipped to the image.
                        let (x_lo, x_hi) = (xo.saturating_sub(pad), (xo + k - pad).min(w));
                        let skip = (pad - xo.min(pad)) * ci;
                        for dy in 0..k {
                            let dst = &mut row[dy * k * ci..(dy + 1) * k * ci];
                            let sy = (y + dy).wrapping_sub(pad);
                            if sy >= h {
                                dst.fill(0.0);
                                continue;
                            }
                            let from = &src[(sy * w + x_lo) * ci..(sy * w + x_hi) * ci];
                            dst[..skip].fill(0.0);
                            dst[skip..skip + from.len()].copy_from_slice(from);
                            dst[skip + from.len()..].fill(0.0);
                        }
                    }
                }
                matmul(conv, patches, &b.weights, rows * cols, kk, co, false);
                pool_into(dst, conv, &b.bias, pw, cols, co, self.slope);
            });
        });
        out
    }
}

thread_local! {
    /// Each thread's im2col and convolution buffers, reused from band to band.
    static SCRATCH: std::cell::RefCell<(Vec<f32>, Vec<f32>)> = const { std::cell::RefCell::new((Vec::new(), Vec::new())) };
}

/// Bias and leaky ReLU of the convolution rows `conv` (`cols` wide, channels-last),
/// then their 2×2 max into the pooled rows `dst` (`pw` wide).
fn pool_into(dst: &mut [f32], conv: &[f32], bias: &[f32], pw: usize, cols: usize, co: usize, slope: f32) {
    for (py, out_row) in dst.chunks_mut(pw * co).enumerate() {
        for px in 0..pw {
            for c in 0..co {
                let at = |r: usize, xo: usize| {
                    let v = conv[((2 * py + r) * cols + 2 * px + xo) * co + c] + bias[c];
                    if v >= 0.0 { v } else { v * slope }
                };
                out_row[px * co + c] = at(0, 0).max(at(0, 1)).max(at(1, 0)).max(at(1, 1));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{pseudo_random, relative_gap};
    use burn::module::Module;
    use burn::tensor::{Device, TensorData};

    #[test]
    fn matches_burns_forward_and_features_on_every_architecture() {
        let device = Device::flex();
        let cases = NetworkConfig::conformance_cases();
        for (i, cfg) in cases.iter().enumerate() {
            let p = 3;
            let net = DiceNet::new(cfg, p, &device).valid();
            let fast = FastNet::from_net(&net, cfg, p);
            let n = 5;
            let images = pseudo_random(n * cfg.input_len(), i as u64 + 1);
            let x = Tensor::<4>::from_data(
                TensorData::new(images.clone(), [n, cfg.input_frames, cfg.input_height, cfg.input_width]),
                &device,
            );
            let (pen, mut means) = net.features_and_channel_means(x.clone(), true);
            let want = net.forward(x).into_data().try_to_vec::<f32>().unwrap();
            means.push(pen);
            let want_features = Tensor::cat(means, 1).into_data().try_to_vec::<f32>().unwrap();
            let (alpha, features) = fast.forward(&images, n, true);
            assert!(relative_gap(&alpha, &want) < 1e-5, "case {i}: α {:?} vs {:?}", &alpha[..6], &want[..6]);
            let features: Vec<f32> = features.concat();
            assert!(relative_gap(&features, &want_features) < 1e-5, "case {i}: features differ");
        }
    }

    #[test]
    fn dropout_draws_average_to_the_exact_expectation_over_masks() {
        use dice_core::covariance::alpha_to_cov;
        let device = Device::flex();
        // Three hidden units: the 2³ masks of dropout 0.5 are equally likely.
        let cfg = NetworkConfig {
            input_height: 4,
            input_width: 4,
            conv_channels: vec![],
            hidden: 3,
            dropout: 0.5,
            ..Default::default()
        };
        let p = 2;
        let fast = FastNet::from_net(&DiceNet::new(&cfg, p, &device), &cfg, p);
        let image = pseudo_random(16, 7);
        let cov = |a: &[f32]| alpha_to_cov(&a.iter().map(|&v| v as f64).collect::<Vec<_>>(), p);
        // Exact: the hidden activations under each mask, through the output layer.
        let hidden = fast.hidden.as_ref().unwrap();
        let mut h = fast.dense(hidden, &image, 1);
        h.iter_mut().for_each(|v| *v = if *v >= 0.0 { *v } else { *v * fast.slope });
        let mut exact = nalgebra::DMatrix::zeros(p, p);
        for mask in 0..8u32 {
            let masked: Vec<f32> =
                h.iter().enumerate().map(|(j, v)| if mask >> j & 1 == 1 { v / 0.5 } else { 0.0 }).collect();
            exact += cov(&fast.head(&masked, 1)) / 8.0;
        }
        let (draws, _) = fast.forward_sampled(&image, 1, false, Some((20000, 0.5)));
        let mean =
            draws.iter().map(|a| cov(a)).fold(nalgebra::DMatrix::zeros(p, p), |acc, r| acc + r) / draws.len() as f64;
        assert!((&mean - &exact).norm() < 0.03 * exact.norm(), "{mean} vs {exact}");
        // A frame's draws do not depend on the batch it is in.
        let pair: Vec<f32> = pseudo_random(16, 8).into_iter().chain(image.iter().copied()).collect();
        let (in_pair, _) = fast.forward_sampled(&pair, 2, false, Some((5, 0.5)));
        let (alone, _) = fast.forward_sampled(&image, 1, false, Some((5, 0.5)));
        let q = 3;
        for (a, b) in in_pair.iter().zip(&alone) {
            assert!(relative_gap(&a[q..], b) < 1e-6);
        }
    }
}
