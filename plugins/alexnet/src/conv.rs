//! Convolution, LRN and max pooling for training on the CPU, as burn backend extensions with
//! their backward passes written here. The convolution (`GemmConv`) is `crate::tiled`'s: per
//! tile of images an im2col and a faer GEMM per group, the weights' gradient one GEMM per group
//! and tile against the tile's columns (built again from the saved input), the input's (at
//! stride 1) the convolution of the output's gradient with the flipped kernels, an im2col and a
//! GEMM per group and tile (at other strides a GEMM and a col2im), the bias's a sum. The ReLU
//! after it is fused in (`relu`).
//!
//! Why not burn's `Conv2d::forward` on `flex`: burn 0.22's `flex` convolution runs one GEMM per
//! 512-pixel im2col tile of each image (repacking the weights each time), its weight gradient
//! goes through a generic convolution of the swapped tensors and its input gradient through
//! `conv_transpose2d`'s loops; on `alexnet_small`'s 32x32 to 7x7 maps those took most of a
//! training step (`countertop bench alexnet`). The scoring path (`infer.rs`) runs the same
//! forward code; this is it with gradients, inside burn's autodiff graph, so the optimiser,
//! checkpoints and the rest of the network stay burn's.
//!
//! The extensions here take and give *channel-major* maps, `[c, n, h, w]`: a GEMM's output rows
//! are then the next layer's channel planes, so the network's conv stack runs without a
//! transposition between layers (one `swap_dims` at each end, see `model::conv_stack`); LRN
//! (`LrnOp`) and max pooling (`MaxPoolOp`, which does not care about the order of the first
//! two dimensions) join it there. [`conv2d`] and [`lrn`] wrap them for NCHW tensors.
//!
//! Only the `flex` backend (with or without autodiff) implements them; the wrappers fall back
//! to burn's operations on any other device (a CUDA build's GPU), for another dtype and for
//! convolutions outside what they compute (unequal strides or padding, dilation).

use crate::model::Lrn;
use crate::tiled::{self, Geometry};
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::tensor::{DType, Device, Tensor, TensorData};
use rayon::prelude::*;
use std::borrow::Cow;
use std::sync::Arc;

/// A grouped 2D convolution with square kernels, equal strides and equal padding on every side,
/// and optionally the ReLU after it.
#[backend_extension(Flex, Autodiff)]
pub trait GemmConv: burn::backend::Backend {
    /// `x` `[c_in, n, h, w]` (channel-major), `weight` `[c_out, c_in / groups, k, k]`, `bias`
    /// `[c_out]`: the convolution `[c_out, n, oh, ow]`, the same numbers as burn's `conv2d` of
    /// the NCHW maps to float rounding; with `relu`, burn's `relu` of it (one pass over the
    /// output instead of two, and no ReLU node in the graph).
    fn gemm_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: usize,
        pad: usize,
        groups: usize,
        relu: bool,
    ) -> FloatTensor<Self>;
}

/// The padding of `c` when [`GemmConv`] computes it: f32 weights, square kernels, equal
/// strides and padding, no dilation.
pub fn fits(c: &Conv2d) -> Option<usize> {
    let pad = match c.padding {
        PaddingConfig2d::Explicit(a, b, l, r) if a == b && b == l && l == r => a,
        PaddingConfig2d::Valid => 0,
        _ => return None,
    };
    let fits = c.kernel_size[0] == c.kernel_size[1]
        && c.stride[0] == c.stride[1]
        && c.dilation == [1, 1]
        && c.weight.val().dtype() == DType::F32;
    fits.then_some(pad)
}

/// `c` on channel-major maps `x` `[c_in, n, h, w]` through [`GemmConv`], with the ReLU after
/// it when `relu`; the caller has checked [`fits`] and [`on_flex`].
pub fn conv2d_channel_major(c: &Conv2d, x: Tensor<4>, pad: usize, relu: bool) -> Tensor<4> {
    let bias = match &c.bias {
        Some(b) => b.val(),
        None => Tensor::zeros([c.weight.dims()[0]], &x.device()),
    };
    Tensor::from_dispatch(<Dispatch as GemmConv>::gemm_conv2d(
        x.into_dispatch(),
        c.weight.val().into_dispatch(),
        bias.into_dispatch(),
        c.stride[0],
        pad,
        c.groups,
        relu,
    ))
}

/// `c.forward(x)` on NCHW maps, and the ReLU after it when `relu`, through [`GemmConv`] where
/// it applies, burn's own otherwise.
pub fn conv2d(c: &Conv2d, x: Tensor<4>, relu: bool) -> Tensor<4> {
    match fits(c) {
        Some(pad) if on_flex(&x) => conv2d_channel_major(c, x.swap_dims(0, 1), pad, relu).swap_dims(0, 1),
        _ if relu => burn::tensor::activation::relu(c.forward(x)),
        _ => c.forward(x),
    }
}

/// `l.forward(x)` on channel-major maps `[c, n, h, w]` through [`LrnOp`] (on the CPU, f32).
pub fn lrn_channel_major(l: &Lrn, x: Tensor<4>) -> Tensor<4> {
    let (before, after) = ((l.size - 1) / 2, l.size / 2);
    Tensor::from_dispatch(<Dispatch as LrnOp>::lrn_across_channels(
        x.into_dispatch(),
        before,
        after,
        l.alpha,
        l.beta,
        l.k,
    ))
}

/// `l` on NCHW maps, through [`LrnOp`] on the CPU, as `Lrn::forward_composite` elsewhere.
pub fn lrn(l: &Lrn, x: Tensor<4>) -> Tensor<4> {
    if on_flex(&x) { lrn_channel_major(l, x.swap_dims(0, 1)).swap_dims(0, 1) } else { l.forward_composite(x) }
}

/// The f32 values of a tensor in row-major order (a copy only where it is not contiguous f32).
fn values(t: &FlexTensor) -> Cow<'_, [f32]> {
    if let Some(v) = t.as_slice::<f32>() {
        return Cow::Borrowed(v);
    }
    let data = t.clone().into_data().convert::<f32>();
    // `convert::<f32>()` has just made the data f32, which is all `to_vec::<f32>` checks.
    #[allow(clippy::expect_used)]
    Cow::Owned(data.try_to_vec::<f32>().expect("f32 data after convert::<f32>()"))
}

/// The sizes of the convolution of `x` `[c_in, n, h, w]` by `weight`.
fn geometry(x: &FlexTensor, weight: &FlexTensor, stride: usize, pad: usize, groups: usize) -> Geometry {
    let dims = |t: &FlexTensor| -> [usize; 4] {
        let s = t.shape();
        [s[0], s[1], s[2], s[3]]
    };
    Geometry::new(dims(x), dims(weight), stride, pad, groups)
}

fn tensor(values: Vec<f32>, shape: [usize; 4]) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}

/// What the backward pass needs of the forward pass.
#[derive(Clone)]
struct Saved {
    geometry: Geometry,
    weight: FlexTensor,
    /// The input, to build the columns again from tile by tile.
    input: FlexTensor,
    /// The rectified output, where the ReLU was fused in: its gradient passes where it is
    /// positive.
    relu_output: Option<FlexTensor>,
}

impl std::fmt::Debug for Saved {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Saved").field("geometry", &self.geometry).field("relu", &self.relu_output.is_some()).finish()
    }
}

impl GemmConv for Flex {
    fn gemm_conv2d(
        x: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        stride: usize,
        pad: usize,
        groups: usize,
        relu: bool,
    ) -> FlexTensor {
        let g = geometry(&x, &weight, stride, pad, groups);
        tensor(tiled::forward(&values(&x), &values(&weight), &values(&bias), &g, relu), [g.c_out, g.n, g.oh, g.ow])
    }
}

#[derive(Debug)]
struct GemmConvBackward;

impl Backward<Flex, 3> for GemmConvBackward {
    type State = Saved;

    fn backward(self, ops: Ops<Saved, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_x, node_w, node_b] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let s = ops.state;
        let g = s.geometry;
        let relu_output = s.relu_output.as_ref().map(values);
        let grads_of = tiled::backward(
            &values(&s.input),
            &values(&s.weight),
            &values(&grad),
            relu_output.as_deref(),
            &g,
            node_w.is_some(),
            node_x.is_some(),
        );
        if let Some(node) = node_b {
            grads.register::<Flex>(node.id, FlexTensor::from_data(TensorData::new(grads_of.bias, [g.c_out])));
        }
        if let (Some(node), Some(dw)) = (node_w, grads_of.weight) {
            grads.register::<Flex>(node.id, tensor(dw, [g.c_out, g.c_in / g.groups, g.k, g.k]));
        }
        if let (Some(node), Some(dx)) = (node_x, grads_of.input) {
            grads.register::<Flex>(node.id, tensor(dx, [g.c_in, g.n, g.h, g.w]));
        }
    }
}

impl<C: CheckpointStrategy> GemmConv for Autodiff<Flex, C> {
    fn gemm_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: usize,
        pad: usize,
        groups: usize,
        relu: bool,
    ) -> FloatTensor<Self> {
        match GemmConvBackward.prepare::<C>([x.node(), weight.node(), bias.node()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let (xp, wp) = (x.primitive(), weight.primitive());
                let g = geometry(xp, wp, stride, pad, groups);
                let y = tiled::forward(&values(xp), &values(wp), &values(bias.primitive()), &g, relu);
                let out = tensor(y, [g.c_out, g.n, g.oh, g.ow]);
                let relu_output = relu.then(|| out.clone());
                prep.finish(Saved { geometry: g, weight: wp.clone(), input: xp.clone(), relu_output }, out)
            }
            OpsKind::UnTracked(prep) => prep.finish(Flex::gemm_conv2d(
                x.into_primitive(),
                weight.into_primitive(),
                bias.into_primitive(),
                stride,
                pad,
                groups,
                relu,
            )),
        }
    }
}

/// AlexNet's LRN across channels (see [`crate::model::Lrn`]) with its closed-form gradient:
/// `y_i = x_i d_i^-b`, `d_i = k + a sum_{j in W(i)} x_j^2`, so
/// `dL/dx_i = g_i d_i^-b - 2ab x_i sum_{j: i in W(j)} g_j x_j d_j^(-b-1)`.
#[backend_extension(Flex, Autodiff)]
pub trait LrnOp: burn::backend::Backend {
    /// Channel-major maps `x` `[c, n, h, w]` normalised across their channels, the window
    /// `before` channels below and `after` above each, cut at the ends.
    fn lrn_across_channels(
        x: FloatTensor<Self>,
        before: usize,
        after: usize,
        alpha: f64,
        beta: f64,
        k: f64,
    ) -> FloatTensor<Self>;
}

/// `true` where [`LrnOp`] and [`GemmConv`] run: an f32 tensor on the `flex` device.
pub fn on_flex(x: &Tensor<4>) -> bool {
    x.dtype() == DType::F32 && x.device().inner() == Device::flex()
}

/// `d^-beta` for each of `d`, by two square roots at AlexNet's 0.75 (far cheaper than `powf`;
/// the test on `beta` outside the loop, so that it vectorises).
fn inverse_powers(d: &[f32], out: &mut [f32], beta: f32) {
    if beta == 0.75 {
        for (o, d) in out.iter_mut().zip(d) {
            *o = 1.0 / (d.sqrt() * d.sqrt().sqrt());
        }
    } else {
        for (o, d) in out.iter_mut().zip(d) {
            *o = d.powf(-beta);
        }
    }
}

/// The LRN's output, its denominators `d` and their powers `d^-beta` (`[c, n, h, w]` each) of
/// the channel-major values `x`, one task per channel.
pub(crate) fn lrn_forward(
    x: &[f32],
    shape: &[usize],
    window: (usize, usize),
    alpha: f32,
    beta: f32,
    k: f32,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let (c, plane) = (shape[0], shape[1] * shape[2] * shape[3]);
    let mut y = vec![0f32; x.len()];
    let mut d = vec![0f32; x.len()];
    let mut scale = vec![0f32; x.len()];
    y.par_chunks_mut(plane).zip(d.par_chunks_mut(plane)).zip(scale.par_chunks_mut(plane)).enumerate().for_each(
        |(ch, ((y, d), scale))| {
            let (lo, hi) = (ch.saturating_sub(window.0), (ch + window.1).min(c - 1));
            for j in lo..=hi {
                for (s, v) in d.iter_mut().zip(&x[j * plane..(j + 1) * plane]) {
                    *s += v * v;
                }
            }
            for s in d.iter_mut() {
                *s = k + alpha * *s;
            }
            inverse_powers(d, scale, beta);
            for ((out, v), f) in y.iter_mut().zip(&x[ch * plane..(ch + 1) * plane]).zip(scale.iter()) {
                *out = v * f;
            }
        },
    );
    (y, d, scale)
}

impl LrnOp for Flex {
    fn lrn_across_channels(x: FlexTensor, before: usize, after: usize, alpha: f64, beta: f64, k: f64) -> FlexTensor {
        let shape = x.shape();
        let (y, ..) = lrn_forward(&values(&x), &shape, (before, after), alpha as f32, beta as f32, k as f32);
        FlexTensor::from_data(TensorData::new(y, shape))
    }
}

#[derive(Debug)]
struct LrnBackward;

/// What the LRN's backward pass keeps: the input (channel-major), the denominators and the
/// constants.
#[derive(Clone)]
struct LrnSaved {
    x: FlexTensor,
    d: Arc<Vec<f32>>,
    /// `d^-beta`.
    scale: Arc<Vec<f32>>,
    window: (usize, usize),
    alpha: f32,
    beta: f32,
}

impl std::fmt::Debug for LrnSaved {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LrnSaved").field("x", &self.x).field("window", &self.window).finish()
    }
}

impl Backward<Flex, 1> for LrnBackward {
    type State = LrnSaved;

    fn backward(self, ops: Ops<LrnSaved, 1>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_x] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let Some(node) = node_x else { return };
        let s = ops.state;
        let g = values(&grad);
        let x = values(&s.x);
        let shape = s.x.shape();
        let (c, plane) = (shape[0], shape[1] * shape[2] * shape[3]);
        let (alpha, beta) = (s.alpha, s.beta);
        // t_j = g_j x_j d_j^(-b-1); then each channel gathers the t of the windows it is in.
        let t: Vec<f32> =
            x.par_iter().zip(&*g).zip(&*s.d).zip(&*s.scale).map(|(((x, g), d), f)| g * x * f / d).collect();
        let mut dx = vec![0f32; x.len()];
        dx.par_chunks_mut(plane).enumerate().for_each(|(ch, dst)| {
            // i is in W(j) for j from i - after to i + before.
            let (lo, hi) = (ch.saturating_sub(s.window.1), (ch + s.window.0).min(c - 1));
            for j in lo..=hi {
                for (acc, tj) in dst.iter_mut().zip(&t[j * plane..(j + 1) * plane]) {
                    *acc += tj;
                }
            }
            let range = ch * plane..(ch + 1) * plane;
            for (((acc, x), g), f) in dst.iter_mut().zip(&x[range.clone()]).zip(&g[range.clone()]).zip(&s.scale[range])
            {
                *acc = g * f - 2.0 * alpha * beta * x * *acc;
            }
        });
        grads.register::<Flex>(node.id, FlexTensor::from_data(TensorData::new(dx, shape)));
    }
}

impl<C: CheckpointStrategy> LrnOp for Autodiff<Flex, C> {
    fn lrn_across_channels(
        x: FloatTensor<Self>,
        before: usize,
        after: usize,
        alpha: f64,
        beta: f64,
        k: f64,
    ) -> FloatTensor<Self> {
        match LrnBackward.prepare::<C>([x.node()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let shape = x.primitive().shape();
                let xv = values(x.primitive());
                let (alpha, beta) = (alpha as f32, beta as f32);
                let (y, d, scale) = lrn_forward(&xv, &shape, (before, after), alpha, beta, k as f32);
                let saved = LrnSaved {
                    x: x.primitive().clone(),
                    d: Arc::new(d),
                    scale: Arc::new(scale),
                    window: (before, after),
                    alpha,
                    beta,
                };
                prep.finish(saved, FlexTensor::from_data(TensorData::new(y, shape)))
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(Flex::lrn_across_channels(x.into_primitive(), before, after, alpha, beta, k))
            }
        }
    }
}

/// Max pooling without padding (AlexNet's 3x3, stride 2), its backward pass sending each
/// output's gradient to the input it took (the first of equal maxima). Each of the
/// `shape[0] * shape[1]` planes is pooled alone, so NCHW and channel-major maps alike.
///
/// Why: burn 0.22's `flex` max pooling goes through its 3D pooling with indices, which took
/// about a sixth of a training step of `alexnet_small`.
#[backend_extension(Flex, Autodiff)]
pub trait MaxPoolOp: burn::backend::Backend {
    /// `x` `[n, c, h, w]` max-pooled over `kernel`x`kernel` windows `stride` apart.
    fn max_pool_unpadded(x: FloatTensor<Self>, kernel: usize, stride: usize) -> FloatTensor<Self>;
}

/// The pooled planes `[n, c, oh, ow]` and, for each output, the index in its input plane of
/// the value it took.
fn pool_forward(x: &[f32], shape: &[usize], kernel: usize, stride: usize) -> ([usize; 4], Vec<f32>, Vec<u32>) {
    let (h, w) = (shape[2], shape[3]);
    assert!(h >= kernel && w >= kernel && stride > 0, "max pooling: a {kernel}x{kernel} window does not fit {h}x{w}");
    let (oh, ow) = ((h - kernel) / stride + 1, (w - kernel) / stride + 1);
    let planes = shape[0] * shape[1];
    let mut y = vec![0f32; planes * oh * ow];
    let mut at = vec![0u32; planes * oh * ow];
    y.par_chunks_mut(oh * ow).zip(at.par_chunks_mut(oh * ow)).zip(x.par_chunks(h * w)).for_each(|((y, at), src)| {
        for yo in 0..oh {
            for xo in 0..ow {
                let (mut best, mut arg) = (f32::NEG_INFINITY, (yo * stride * w + xo * stride) as u32);
                for dy in 0..kernel {
                    let row = (yo * stride + dy) * w + xo * stride;
                    for (dx, &v) in src[row..row + kernel].iter().enumerate() {
                        // Selects, not a branch: which value wins is data, not a pattern.
                        let better = v > best;
                        best = if better { v } else { best };
                        arg = if better { (row + dx) as u32 } else { arg };
                    }
                }
                y[yo * ow + xo] = best;
                at[yo * ow + xo] = arg;
            }
        }
    });
    ([shape[0], shape[1], oh, ow], y, at)
}

impl MaxPoolOp for Flex {
    fn max_pool_unpadded(x: FlexTensor, kernel: usize, stride: usize) -> FlexTensor {
        let (shape, y, _) = pool_forward(&values(&x), &x.shape(), kernel, stride);
        tensor(y, shape)
    }
}

#[derive(Debug)]
struct MaxPoolBackward;

/// Where each output came from, and the input's shape.
#[derive(Clone)]
struct PoolSaved {
    at: Arc<Vec<u32>>,
    input: [usize; 4],
    output: [usize; 4],
}

impl std::fmt::Debug for PoolSaved {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PoolSaved").field("input", &self.input).field("output", &self.output).finish()
    }
}

impl Backward<Flex, 1> for MaxPoolBackward {
    type State = PoolSaved;

    fn backward(self, ops: Ops<PoolSaved, 1>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_x] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let Some(node) = node_x else { return };
        let s = ops.state;
        let g = values(&grad);
        let (hw, ohw) = (s.input[2] * s.input[3], s.output[2] * s.output[3]);
        let mut dx = vec![0f32; s.input.iter().product()];
        dx.par_chunks_mut(hw).zip(g.par_chunks(ohw)).zip(s.at.par_chunks(ohw)).for_each(|((dx, g), at)| {
            for (&i, &v) in at.iter().zip(g) {
                dx[i as usize] += v;
            }
        });
        grads.register::<Flex>(node.id, tensor(dx, s.input));
    }
}

impl<C: CheckpointStrategy> MaxPoolOp for Autodiff<Flex, C> {
    fn max_pool_unpadded(x: FloatTensor<Self>, kernel: usize, stride: usize) -> FloatTensor<Self> {
        match MaxPoolBackward.prepare::<C>([x.node()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let shape = x.primitive().shape();
                let (output, y, at) = pool_forward(&values(x.primitive()), &shape, kernel, stride);
                let saved = PoolSaved { at: Arc::new(at), input: [shape[0], shape[1], shape[2], shape[3]], output };
                prep.finish(saved, tensor(y, output))
            }
            OpsKind::UnTracked(prep) => prep.finish(Flex::max_pool_unpadded(x.into_primitive(), kernel, stride)),
        }
    }
}

/// `pool.forward(x)` through [`MaxPoolOp`] on the CPU (`flex`, f32) where the pooling has no
/// padding and no dilation, burn's own otherwise.
pub fn max_pool2d(pool: &burn::nn::pool::MaxPool2d, x: Tensor<4>) -> Tensor<4> {
    let unpadded = matches!(pool.padding, PaddingConfig2d::Valid | PaddingConfig2d::Explicit(0, 0, 0, 0));
    if unpadded
        && pool.kernel_size[0] == pool.kernel_size[1]
        && pool.stride[0] == pool.stride[1]
        && pool.dilation == [1, 1]
        && !pool.ceil_mode
        && on_flex(&x)
    {
        Tensor::from_dispatch(<Dispatch as MaxPoolOp>::max_pool_unpadded(
            x.into_dispatch(),
            pool.kernel_size[0],
            pool.stride[0],
        ))
    } else {
        pool.forward(x)
    }
}
