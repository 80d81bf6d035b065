//! One convolution block of the network of Sec. V-C (a k×k convolution with
//! "same" padding, its bias, the leaky ReLU and 2×2 max-pooling) as a single
//! Burn operation with its own backward pass, for training on burn-flex.
//!
//! Composed from Burn's primitives the block is four operations, each with a
//! full-size intermediate and its own backward (the leaky ReLU's and the
//! pooling's are masks over the whole pre-pooling map). Here, per frame and per
//! band of output rows, in the frame's (C, H, W) layout:
//!
//! - forward: im2col of the band, Xᵀ (k²·C_in × band), then the pre-activation
//!   Z = W Xᵀ + b (one `gemm`, W the `[C_out, C_in·k·k]` weight as stored), and
//!   y = max over each 2×2 window of leaky(Z). leaky is increasing, so the
//!   window's argmax is that of Z; it is kept (2 bits, and 1 bit for the sign of
//!   the maximum) as the backward pass's only state besides x and W;
//! - backward: ∂L/∂Z is ∂L/∂y routed to the argmax and scaled by leaky′ (1 or
//!   the slope); then ∂L/∂W += ∂L/∂Z · X (Xᵀ recomputed, not stored),
//!   ∂L/∂b += Σ ∂L/∂Z, and, where x needs a gradient, ∂L/∂Xᵀ = Wᵀ ∂L/∂Z folded
//!   back onto the input (col2im).
//!
//! The frames of a batch run in parallel; the weight gradients are summed over
//! fixed groups of frames and then over the groups in order, so that they do
//! not depend on the number of threads. [`conv_block`] uses it on flex devices and
//! falls back to [`reference_conv_block`], the composition of Burn's
//! operations, elsewhere; the tests check the two agree, values and gradients.

use burn::backend::autodiff::Autodiff;
use burn::backend::autodiff::checkpoint::{base::Checkpointer, strategy::CheckpointStrategy};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Backend, DispatchDevice, Flex, backend_extension, tensor::FloatTensor};
use burn::nn::conv::Conv2d;
use burn::nn::pool::MaxPool2dConfig;
use burn::nn::{LeakyReluConfig, PaddingConfig2d};
use burn::tensor::{DType, Tensor, TensorData};
use rayon::prelude::*;

/// The sizes of one block: input `[c_in, h, w]` per frame, a `k`×`k` kernel
/// (odd; padding k/2), `c_out` channels, output `[c_out, h/2, w/2]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BlockShape {
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Kernel side.
    pub k: usize,
}

impl BlockShape {
    /// Taps of one output pixel: the rows of Xᵀ.
    fn taps(&self) -> usize {
        self.c_in * self.k * self.k
    }

    /// Pooled height and width.
    fn pooled(&self) -> (usize, usize) {
        (self.h / 2, self.w / 2)
    }

    fn in_len(&self) -> usize {
        self.c_in * self.h * self.w
    }

    fn out_len(&self) -> usize {
        let (ph, pw) = self.pooled();
        self.c_out * ph * pw
    }

    /// Conv rows per band: even, and Xᵀ of a band about 512 KiB (in L2).
    fn band_rows(&self) -> usize {
        let rows = (1usize << 17) / (self.taps() * self.w).max(1);
        rows.max(2) & !1
    }

    /// The bands `(first row, rows)` covering the conv rows that pooling reads.
    fn bands(&self) -> impl Iterator<Item = (usize, usize)> {
        let (rows, used) = (self.band_rows(), 2 * self.pooled().0);
        (0..used).step_by(rows).map(move |y0| (y0, rows.min(used - y0)))
    }
}

/// dst (m × n, row-major) = [dst +] a · b, with a and b given by (row, column) strides.
#[allow(clippy::too_many_arguments)]
fn gemm_strided(
    dst: &mut [f32],
    m: usize,
    n: usize,
    k: usize,
    a: &[f32],
    a_strides: (usize, usize),
    b: &[f32],
    b_strides: (usize, usize),
    accumulate: bool,
) {
    assert!(dst.len() >= m * n);
    let last = |(rs, cs): (usize, usize), rows: usize, cols: usize| (rows - 1) * rs + (cols - 1) * cs;
    assert!(m == 0 || n == 0 || k == 0 || (a.len() > last(a_strides, m, k) && b.len() > last(b_strides, k, n)));
    // SAFETY: every element read or written lies inside the slices, as asserted.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.as_ptr(),
            a_strides.1 as isize,
            a_strides.0 as isize,
            b.as_ptr(),
            b_strides.1 as isize,
            b_strides.0 as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// The source columns `[lo, hi)` of an output row shifted by `shift` that lie inside a row of `w`.
fn valid_columns(w: usize, shift: isize) -> (usize, usize) {
    let lo = (-shift).clamp(0, w as isize) as usize;
    let hi = (w as isize - shift).clamp(lo as isize, w as isize) as usize;
    (lo, hi)
}

/// Calls `each` for every `w`-wide row of a band's Xᵀ (conv rows `y0 .. y0 + rows`,
/// `taps × rows·w`) with its offset in Xᵀ and, where the frame row (`[c_in, h, w]`) it
/// reads is inside the frame, the frame offset of column `lo` and the columns `lo..hi`
/// that lie inside it. Row (c, dy, dx) is the input shifted by (dy, dx) − k/2, zero outside.
fn for_each_band_source(
    s: &BlockShape,
    y0: usize,
    rows: usize,
    mut each: impl FnMut(usize, Option<(usize, usize, usize)>),
) {
    let (k, pad, w) = (s.k, s.k / 2, s.w);
    for tap in 0..s.taps() {
        let (c, dy, dx) = (tap / (k * k), tap / k % k, tap % k);
        let (lo, hi) = valid_columns(w, dx as isize - pad as isize);
        for r in 0..rows {
            let sy = (y0 + r + dy).wrapping_sub(pad);
            let at = (tap * rows + r) * w;
            each(at, (sy < s.h).then(|| ((c * s.h + sy) * w + lo + dx - pad, lo, hi)));
        }
    }
}

/// Xᵀ of conv rows `y0 .. y0 + rows` of one frame `x` into `cols` ([`for_each_band_source`]).
fn im2col(s: &BlockShape, x: &[f32], y0: usize, rows: usize, cols: &mut [f32]) {
    for_each_band_source(s, y0, rows, |at, source| {
        let dst = &mut cols[at..at + s.w];
        match source {
            None => dst.fill(0.0),
            Some((from, lo, hi)) => {
                dst[..lo].fill(0.0);
                dst[lo..hi].copy_from_slice(&x[from..from + hi - lo]);
                dst[hi..].fill(0.0);
            }
        }
    });
}

/// The transpose of [`im2col`]: adds each row of `cols` back onto the input positions it was read from.
fn col2im_add(s: &BlockShape, cols: &[f32], y0: usize, rows: usize, x: &mut [f32]) {
    for_each_band_source(s, y0, rows, |at, source| {
        if let Some((to, lo, hi)) = source {
            x[to..to + hi - lo].iter_mut().zip(&cols[at + lo..at + hi]).for_each(|(d, v)| *d += v);
        }
    });
}

/// Bits of a pooled output's switch: which of the window's four (0..3), and 4 if its Z < 0.
const NEGATIVE: u8 = 4;

/// Offset from a 2×2 window's top-left corner, in a row-major map `w` wide, of its position `code & 3`.
fn window_offset(code: u8, w: usize) -> usize {
    (code as usize >> 1 & 1) * w + (code as usize & 1)
}

/// The block's forward pass on one frame, writing its pooled output and switches.
#[allow(clippy::too_many_arguments)] // the kernel's slices, each read or written once
fn forward_frame(
    s: &BlockShape,
    x: &[f32],
    weight: &[f32],
    bias: &[f32],
    slope: f32,
    out: &mut [f32],
    switches: &mut [u8],
    scratch: &mut (Vec<f32>, Vec<f32>),
) {
    let (ph, pw) = s.pooled();
    let (cols, z) = scratch;
    for (y0, rows) in s.bands() {
        let n = rows * s.w;
        cols.resize(s.taps() * n, 0.0);
        z.resize(s.c_out * n, 0.0);
        im2col(s, x, y0, rows, cols);
        for (zc, &b) in z.chunks_mut(n).zip(bias) {
            zc.fill(b);
        }
        gemm_strided(z, s.c_out, n, s.taps(), weight, (s.taps(), 1), cols, (n, 1), true);
        for (c, zc) in z.chunks(n).enumerate() {
            for pr in 0..rows / 2 {
                let at = (c * ph + y0 / 2 + pr) * pw;
                for px in 0..pw {
                    let base = 2 * pr * s.w + 2 * px;
                    let (mut best, mut code) = (zc[base], 0u8);
                    for q in 1..4u8 {
                        let v = zc[base + window_offset(q, s.w)];
                        if v > best {
                            (best, code) = (v, q);
                        }
                    }
                    let negative = best < 0.0;
                    out[at + px] = if negative { best * slope } else { best };
                    switches[at + px] = code | if negative { NEGATIVE } else { 0 };
                }
            }
        }
    }
}

/// The block's backward pass on one frame: adds to `gw` and `gb`, and writes ∂L/∂x into `gx` if given.
#[allow(clippy::too_many_arguments)]
fn backward_frame(
    s: &BlockShape,
    x: &[f32],
    weight: &[f32],
    slope: f32,
    gy: &[f32],
    switches: &[u8],
    mut gx: Option<&mut [f32]>,
    gw: &mut [f32],
    gb: &mut [f32],
    scratch: &mut (Vec<f32>, Vec<f32>, Vec<f32>),
) {
    let (ph, pw) = s.pooled();
    let (cols, gz, gcols) = scratch;
    for (y0, rows) in s.bands() {
        let n = rows * s.w;
        gz.clear();
        gz.resize(s.c_out * n, 0.0);
        for (c, gzc) in gz.chunks_mut(n).enumerate() {
            let mut sum = 0.0;
            for pr in 0..rows / 2 {
                let at = (c * ph + y0 / 2 + pr) * pw;
                for px in 0..pw {
                    let code = switches[at + px];
                    let g = if code & NEGATIVE != 0 { gy[at + px] * slope } else { gy[at + px] };
                    gzc[2 * pr * s.w + 2 * px + window_offset(code, s.w)] = g;
                    sum += g;
                }
            }
            gb[c] += sum;
        }
        cols.resize(s.taps() * n, 0.0);
        im2col(s, x, y0, rows, cols);
        // ∂L/∂W (c_out × taps) += ∂L/∂Z (c_out × n) · X (n × taps), X = colsᵀ.
        gemm_strided(gw, s.c_out, s.taps(), n, gz, (n, 1), cols, (1, n), true);
        if let Some(gx) = gx.as_deref_mut() {
            // ∂L/∂Xᵀ (taps × n) = Wᵀ (taps × c_out) · ∂L/∂Z (c_out × n).
            gcols.resize(s.taps() * n, 0.0);
            gemm_strided(gcols, s.taps(), n, s.c_out, weight, (1, s.taps()), gz, (n, 1), false);
            col2im_add(s, gcols, y0, rows, gx);
        }
    }
}

/// The block on `n` frames `x` (`[n, c_in, h, w]`): the pooled output `[n, c_out, h/2, w/2]` and its switches.
pub fn forward(s: &BlockShape, n: usize, x: &[f32], weight: &[f32], bias: &[f32], slope: f32) -> (Vec<f32>, Vec<u8>) {
    assert_eq!((x.len(), weight.len(), bias.len()), (n * s.in_len(), s.c_out * s.taps(), s.c_out));
    let mut out = vec![0.0f32; n * s.out_len()];
    let mut switches = vec![0u8; n * s.out_len()];
    if s.out_len() > 0 {
        out.par_chunks_mut(s.out_len())
            .zip(switches.par_chunks_mut(s.out_len()))
            .zip(x.par_chunks(s.in_len().max(1)))
            .for_each_init(
                || (Vec::new(), Vec::new()),
                |scratch, ((o, sw), xf)| forward_frame(s, xf, weight, bias, slope, o, sw, scratch),
            );
    }
    (out, switches)
}

/// Frames whose weight gradients are summed together before the chunks' sums are
/// added in order: a fixed grouping, so that the sum, and so training, is the same
/// bit for bit on any number of threads (a resumed run repeats the uninterrupted one).
const FRAMES_PER_SUM: usize = 16;

/// Gradients of the block on `n` frames from ∂L/∂y: (∂L/∂x if `want_gx`, ∂L/∂W, ∂L/∂b).
#[allow(clippy::too_many_arguments)] // the kernel's slices, each read or written once
pub fn backward(
    s: &BlockShape,
    n: usize,
    x: &[f32],
    weight: &[f32],
    slope: f32,
    gy: &[f32],
    switches: &[u8],
    want_gx: bool,
) -> (Option<Vec<f32>>, Vec<f32>, Vec<f32>) {
    assert_eq!((x.len(), gy.len(), switches.len()), (n * s.in_len(), n * s.out_len(), n * s.out_len()));
    let mut gx = if want_gx { vec![0.0f32; n * s.in_len()] } else { Vec::new() };
    let mut gx_frames: Vec<Option<&mut [f32]>> =
        if want_gx { gx.chunks_mut(s.in_len().max(1)).map(Some).collect() } else { (0..n).map(|_| None).collect() };
    let zeros = || (vec![0.0f32; s.c_out * s.taps()], vec![0.0f32; s.c_out]);
    let sums: Vec<(Vec<f32>, Vec<f32>)> = gx_frames
        .par_chunks_mut(FRAMES_PER_SUM)
        .enumerate()
        .map(|(chunk, frames)| {
            let ((mut gw, mut gb), mut scratch) = (zeros(), (Vec::new(), Vec::new(), Vec::new()));
            for (j, gxf) in frames.iter_mut().enumerate() {
                let f = chunk * FRAMES_PER_SUM + j;
                let (xf, yf) = (&x[f * s.in_len()..(f + 1) * s.in_len()], f * s.out_len()..(f + 1) * s.out_len());
                backward_frame(
                    s,
                    xf,
                    weight,
                    slope,
                    &gy[yf.clone()],
                    &switches[yf],
                    gxf.as_deref_mut(),
                    &mut gw,
                    &mut gb,
                    &mut scratch,
                );
            }
            (gw, gb)
        })
        .collect();
    let (mut gw, mut gb) = zeros();
    for (w2, b2) in &sums {
        gw.iter_mut().zip(w2).for_each(|(a, b)| *a += b);
        gb.iter_mut().zip(b2).for_each(|(a, b)| *a += b);
    }
    (want_gx.then_some(gx), gw, gb)
}

fn flex_values(t: &FlexTensor) -> std::borrow::Cow<'_, [f32]> {
    match t.as_slice::<f32>() {
        Some(v) => std::borrow::Cow::Borrowed(v),
        None => std::borrow::Cow::Owned(t.to_contiguous().as_slice::<f32>().expect("f32 after to_contiguous").to_vec()),
    }
}

fn flex_tensor(values: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}

/// The block's shape and batch from x `[n, c_in, h, w]` and W `[c_out, c_in, k, k]`.
fn shape_of(x: &FlexTensor, weight: &FlexTensor) -> (BlockShape, usize) {
    let (xd, wd) = (x.layout().shape().to_vec(), weight.layout().shape().to_vec());
    assert_eq!((xd.len(), wd.len(), xd[1]), (4, 4, wd[1]), "conv_block: x [n, c, h, w] and W [c_out, c, k, k]");
    (BlockShape { c_in: xd[1], c_out: wd[0], h: xd[2], w: xd[3], k: wd[2] }, xd[0])
}

fn flex_forward(x: &FlexTensor, weight: &FlexTensor, bias: &FlexTensor, slope: f32) -> (FlexTensor, Vec<u8>) {
    let (s, n) = shape_of(x, weight);
    let (out, switches) = forward(&s, n, &flex_values(x), &flex_values(weight), &flex_values(bias), slope);
    let (ph, pw) = s.pooled();
    (flex_tensor(out, vec![n, s.c_out, ph, pw]), switches)
}

/// The fused block as a backend operation: flex computes it, and its autodiff wrapper differentiates it.
#[backend_extension(Flex, Autodiff)]
pub trait ConvBlockBackend: Backend {
    /// y = maxpool₂ₓ₂(leaky(conv(x, W) + b)) for x `[n, c_in, h, w]`, W `[c_out, c_in, k, k]`, b `[c_out]`.
    fn conv_block(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        slope: f32,
    ) -> FloatTensor<Self>;
}

impl ConvBlockBackend for Flex {
    fn conv_block(x: FlexTensor, weight: FlexTensor, bias: FlexTensor, slope: f32) -> FlexTensor {
        flex_forward(&x, &weight, &bias, slope).0
    }
}

/// What the backward pass keeps: the input, the weight, the slope and the pooling switches.
#[derive(Clone)]
struct BlockState {
    x: FlexTensor,
    weight: FlexTensor,
    slope: f32,
    switches: std::sync::Arc<Vec<u8>>,
}

impl std::fmt::Debug for BlockState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "BlockState {{ x: {:?}, weight: {:?}, slope: {} }}",
            self.x.layout().shape(),
            self.weight.layout().shape(),
            self.slope
        )
    }
}

#[derive(Debug)]
struct ConvBlockBackward;

impl Backward<Flex, 3> for ConvBlockBackward {
    type State = BlockState;

    fn backward(self, ops: Ops<BlockState, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_x, node_w, node_b] = ops.parents;
        let gy = grads.consume::<Flex>(&ops.node);
        let st = ops.state;
        let (s, n) = shape_of(&st.x, &st.weight);
        let (gx, gw, gb) = backward(
            &s,
            n,
            &flex_values(&st.x),
            &flex_values(&st.weight),
            st.slope,
            &flex_values(&gy),
            &st.switches,
            node_x.is_some(),
        );
        if let (Some(node), Some(gx)) = (node_x, gx) {
            grads.register::<Flex>(node.id, flex_tensor(gx, vec![n, s.c_in, s.h, s.w]));
        }
        if let Some(node) = node_w {
            grads.register::<Flex>(node.id, flex_tensor(gw, vec![s.c_out, s.c_in, s.k, s.k]));
        }
        if let Some(node) = node_b {
            grads.register::<Flex>(node.id, flex_tensor(gb, vec![s.c_out]));
        }
    }
}

impl<C: CheckpointStrategy> ConvBlockBackend for Autodiff<Flex, C> {
    fn conv_block(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        slope: f32,
    ) -> FloatTensor<Self> {
        match ConvBlockBackward.prepare::<C>([x.node(), weight.node(), bias.node()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let (xp, wp) = (x.primitive().clone(), weight.primitive().clone());
                let (out, switches) = flex_forward(&xp, &wp, bias.primitive(), slope);
                prep.finish(BlockState { x: xp, weight: wp, slope, switches: std::sync::Arc::new(switches) }, out)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(flex_forward(x.primitive(), weight.primitive(), bias.primitive(), slope).0)
            }
        }
    }
}

/// The block composed from Burn's operations: conv2d, leaky ReLU, 2×2 max-pooling.
pub fn reference_conv_block(conv: &Conv2d, x: Tensor<4>, slope: f64) -> Tensor<4> {
    let pool = MaxPool2dConfig::new([2, 2]).with_strides([2, 2]).init();
    pool.forward(LeakyReluConfig::new().with_negative_slope(slope).init().forward(conv.forward(x)))
}

/// Whether the fused block runs on `x`'s device: f32 on flex (with or without autodiff), slope ≥ 0.
fn fused_applies(x: &Tensor<4>, slope: f64) -> bool {
    let device = x.device().inner();
    slope >= 0.0 && x.dtype() == DType::F32 && matches!(device.as_dispatch(), DispatchDevice::Flex(_))
}

/// One block of the network: maxpool₂ₓ₂(leaky(conv(x))), fused where [`fused_applies`], else [`reference_conv_block`].
pub fn conv_block(conv: &Conv2d, x: Tensor<4>, slope: f64) -> Tensor<4> {
    let [c_out, _, kh, kw] = conv.weight.dims();
    let square_same =
        kh == kw && kh % 2 == 1 && conv.padding == PaddingConfig2d::Explicit(kh / 2, kh / 2, kh / 2, kh / 2);
    if !square_same || conv.stride != [1, 1] || conv.dilation != [1, 1] || conv.groups != 1 || !fused_applies(&x, slope)
    {
        return reference_conv_block(conv, x, slope);
    }
    let bias = match &conv.bias {
        Some(b) => b.val(),
        None => Tensor::zeros([c_out], &x.device()),
    };
    let y = <burn::backend::Dispatch as ConvBlockBackend>::conv_block(
        x.into_dispatch(),
        conv.weight.val().into_dispatch(),
        bias.into_dispatch(),
        slope as f32,
    );
    Tensor::from_dispatch(y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{pseudo_random, relative_gap};
    use burn::module::Param;
    use burn::nn::conv::Conv2dConfig;
    use burn::tensor::Device;

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    /// Shapes with odd sizes (pooling drops the last row and column), one and several
    /// channels, kernels of 1, 3 and 5, bands of several rows, and a kernel wider than the image.
    const CASES: [(usize, usize, usize, usize, usize, usize); 5] = [
        // (n, c_in, c_out, h, w, k)
        (3, 1, 4, 9, 11, 5),
        (2, 3, 5, 8, 6, 3),
        (2, 2, 3, 5, 7, 1),
        (4, 32, 8, 24, 32, 5),
        (2, 2, 2, 4, 2, 5),
    ];

    fn conv(c_in: usize, c_out: usize, k: usize, device: &Device) -> Conv2d {
        Conv2dConfig::new([c_in, c_out], [k, k])
            .with_padding(PaddingConfig2d::Explicit(k / 2, k / 2, k / 2, k / 2))
            .init(device)
    }

    #[test]
    fn fused_block_runs_on_flex_with_and_without_autodiff() {
        let x = |d: &Device| Tensor::<4>::zeros([1, 1, 2, 2], d);
        assert!(fused_applies(&x(&Device::flex()), 0.01));
        assert!(fused_applies(&x(&Device::flex().autodiff()), 0.01));
        assert!(!fused_applies(&x(&Device::flex()), -0.1));
    }

    #[test]
    fn forward_matches_burns_conv_leaky_relu_and_pooling() {
        let device = Device::flex();
        for (i, &(n, c_in, c_out, h, w, k)) in CASES.iter().enumerate() {
            let conv = conv(c_in, c_out, k, &device);
            let x = Tensor::<4>::from_data(
                TensorData::new(pseudo_random(n * c_in * h * w, i as u64 + 1), [n, c_in, h, w]),
                &device,
            );
            for slope in [0.01, 0.3] {
                let fused = values(conv_block(&conv, x.clone(), slope));
                let want = values(reference_conv_block(&conv, x.clone(), slope));
                assert!(relative_gap(&fused, &want) < 1e-5, "case {i}, slope {slope}");
            }
        }
    }

    #[test]
    fn every_block_of_the_conformance_architectures_matches_burns_composition() {
        let device = Device::flex();
        for (i, cfg) in crate::NetworkConfig::conformance_cases().iter().enumerate() {
            let (mut c_in, mut h, mut w) = (cfg.input_frames, cfg.input_height, cfg.input_width);
            for (b, &c_out) in cfg.conv_channels.iter().enumerate() {
                let conv = conv(c_in, c_out, cfg.kernel_size, &device);
                let n = 2;
                let x = Tensor::<4>::from_data(
                    TensorData::new(pseudo_random(n * c_in * h * w, (10 * i + b) as u64 + 1), [n, c_in, h, w]),
                    &device,
                );
                assert!(fused_applies(&x, cfg.leaky_slope), "case {i}, block {b}: the fused block is not used");
                let fused = values(conv_block(&conv, x.clone(), cfg.leaky_slope));
                let want = values(reference_conv_block(&conv, x, cfg.leaky_slope));
                assert!(relative_gap(&fused, &want) < 1e-5, "case {i}, block {b}");
                (c_in, h, w) = (c_out, h / 2, w / 2);
            }
        }
    }

    #[test]
    fn gradients_match_burns_autodiff_of_the_composed_block() {
        let device = Device::flex().autodiff();
        for (i, &(n, c_in, c_out, h, w, k)) in CASES.iter().enumerate() {
            let mut conv = conv(c_in, c_out, k, &device);
            // A bias large enough that some windows' maxima are positive and some negative.
            conv.bias = Some(Param::from_tensor(Tensor::from_data(
                TensorData::new(pseudo_random(c_out, 40 + i as u64), [c_out]),
                &device,
            )));
            let x = || {
                Tensor::<4>::from_data(
                    TensorData::new(pseudo_random(n * c_in * h * w, i as u64 + 1), [n, c_in, h, w]),
                    &device,
                )
                .require_grad()
            };
            // L = Σ r ⊙ y for a fixed random r, so ∂L/∂y = r.
            let (ph, pw) = (h / 2, w / 2);
            let r = Tensor::<4>::from_data(
                TensorData::new(pseudo_random(n * c_out * ph * pw, 90 + i as u64), [n, c_out, ph, pw]),
                &device,
            );
            let grads_of = |block: &dyn Fn(Tensor<4>) -> Tensor<4>| {
                let x = x();
                let loss = (block(x.clone()) * r.clone()).sum();
                let grads = loss.backward();
                let g = |t: Tensor<1>| values(t);
                (
                    values(x.grad(&grads).unwrap()),
                    values(conv.weight.val().grad(&grads).unwrap()),
                    g(conv.bias.as_ref().unwrap().val().grad(&grads).unwrap()),
                )
            };
            let fused = grads_of(&|x| conv_block(&conv, x, 0.2));
            let want = grads_of(&|x| reference_conv_block(&conv, x, 0.2));
            assert!(relative_gap(&fused.0, &want.0) < 1e-5, "case {i}: ∂L/∂x");
            assert!(relative_gap(&fused.1, &want.1) < 1e-5, "case {i}: ∂L/∂W");
            assert!(relative_gap(&fused.2, &want.2) < 1e-5, "case {i}: ∂L/∂b");
        }
    }

    #[test]
    fn gradients_are_the_same_bit_for_bit_on_one_thread_and_on_several() {
        let s = BlockShape { c_in: 3, c_out: 4, h: 8, w: 10, k: 5 };
        let n = 37;
        let (x, weight, bias) =
            (pseudo_random(n * s.in_len(), 1), pseudo_random(s.c_out * s.taps(), 2), pseudo_random(s.c_out, 3));
        let gy = pseudo_random(n * s.out_len(), 4);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let (_, switches) = forward(&s, n, &x, &weight, &bias, 0.01);
                backward(&s, n, &x, &weight, 0.01, &gy, &switches, true)
            })
        };
        assert_eq!(run(1), run(3));
    }

    #[test]
    fn weight_gradient_matches_finite_differences() {
        // One frame, 1 → 2 channels, 3×3 kernel: ∂L/∂W of L = Σ r ⊙ y by central differences in f64.
        let s = BlockShape { c_in: 1, c_out: 2, h: 6, w: 6, k: 3 };
        let x = pseudo_random(s.in_len(), 5);
        let weight = pseudo_random(s.c_out * s.taps(), 6);
        let bias = [0.05, -0.05];
        let r = pseudo_random(s.out_len(), 7);
        let loss = |w: &[f32]| {
            let (y, _) = forward(&s, 1, &x, w, &bias, 0.1);
            y.iter().zip(&r).map(|(a, b)| (a * b) as f64).sum::<f64>()
        };
        let (_, switches) = forward(&s, 1, &x, &weight, &bias, 0.1);
        let (_, gw, _) = backward(&s, 1, &x, &weight, 0.1, &r, &switches, false);
        for j in 0..weight.len() {
            let h = 1e-3;
            let (mut up, mut down) = (weight.clone(), weight.clone());
            up[j] += h;
            down[j] -= h;
            let fd = (loss(&up) - loss(&down)) / (2.0 * h as f64);
            assert!((gw[j] as f64 - fd).abs() < 1e-3 * (1.0 + fd.abs()), "W[{j}]: {} vs {fd}", gw[j]);
        }
    }
}
