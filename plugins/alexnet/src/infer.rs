//! Scoring on the CPU without burn's tensor graph: a trained [`AlexNetModel`]'s forward pass in
//! evaluation mode (no dropout), its weights copied out once, each convolution `crate::tiled`'s
//! (im2col and a faer GEMM per group, a tile of images at a time), as in training.
//!
//! Written here rather than run through burn because of how burn 0.22's `flex` backend
//! convolves: one im2col tile of at most 512 output pixels per image, one GEMM per tile that
//! packs the weights again each time, and an NCHW to NHWC copy of every input on one thread.
//! On `alexnet_small`'s maps (32x32 down to 7x7) those GEMMs are small and the packing and
//! copies cost as much as the arithmetic. Tiles of whole images give faer's GEMM operands large
//! enough to run at speed and small enough to stay in cache (see `crate::tiled` and `countertop
//! bench alexnet`'s scoring column). Training stays on burn (it needs the gradients); this path
//! only reads the weights, and the tests hold it to burn's own forward pass.
//!
//! Activations are kept channel-major, `[C, N, H, W]`: a GEMM's output rows are then the next
//! layer's channel planes, with no transposition between layers.

use crate::model::{AlexNetModel, Lrn};
use crate::tiled::{self, Geometry};
use burn::nn::Linear;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

/// Channel-major activations `[c, n, h, w]`.
pub(crate) struct Maps {
    pub(crate) data: Vec<f32>,
    pub(crate) c: usize,
    pub(crate) n: usize,
    pub(crate) h: usize,
    pub(crate) w: usize,
}

impl Maps {
    /// From `n` images `[n, c, h, w]` (NCHW).
    pub(crate) fn from_nchw(v: &[f32], n: usize, c: usize, h: usize, w: usize) -> Self {
        let plane = h * w;
        let mut data = vec![0f32; v.len()];
        for i in 0..n {
            for ch in 0..c {
                data[(ch * n + i) * plane..(ch * n + i + 1) * plane]
                    .copy_from_slice(&v[(i * c + ch) * plane..(i * c + ch + 1) * plane]);
            }
        }
        Self { data, c, n, h, w }
    }
}

struct Conv {
    /// `[c_out, c_in / groups, k, k]`, row-major (burn's and PyTorch's layout).
    weight: Vec<f32>,
    bias: Vec<f32>,
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    pad: usize,
    groups: usize,
}

struct Dense {
    /// `[d_in, d_out]`, row-major (burn's layout).
    weight: Vec<f32>,
    bias: Vec<f32>,
    d_in: usize,
    d_out: usize,
}

/// A trained network's weights, ready to score batches.
pub struct Forward {
    convs: Vec<Conv>,
    fcs: Vec<Dense>,
    lrn: Option<Lrn>,
    side: usize,
}

fn values(t: burn::tensor::Tensor<1>) -> Result<Vec<f32>, String> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().map_err(|e| format!("cannot read a weight tensor: {e:?}"))
}

fn conv(c: &Conv2d) -> Result<Conv, String> {
    let [c_out, c_in_g, k, k2] = c.weight.dims();
    let pad = match c.padding {
        PaddingConfig2d::Explicit(a, b, l, r) if a == b && b == l && l == r => a,
        PaddingConfig2d::Valid => 0,
        ref p => return Err(format!("unsupported convolution padding {p:?}")),
    };
    if k != k2 || c.stride[0] != c.stride[1] || c.dilation != [1, 1] {
        return Err(format!(
            "unsupported convolution: kernel {k}x{k2}, stride {:?}, dilation {:?}",
            c.stride, c.dilation
        ));
    }
    Ok(Conv {
        weight: values(c.weight.val().flatten(0, 3))?,
        bias: match &c.bias {
            Some(b) => values(b.val())?,
            None => vec![0.0; c_out],
        },
        c_in: c_in_g * c.groups,
        c_out,
        k,
        stride: c.stride[0],
        pad,
        groups: c.groups,
    })
}

fn dense(l: &Linear) -> Result<Dense, String> {
    let [d_in, d_out] = l.weight.dims();
    Ok(Dense {
        weight: values(l.weight.val().flatten(0, 1))?,
        bias: match &l.bias {
            Some(b) => values(b.val())?,
            None => vec![0.0; d_out],
        },
        d_in,
        d_out,
    })
}

/// `dst = lhs * rhs` with faer, on the current rayon pool's threads when it has more than one
/// and the product is large enough to share.
pub(crate) fn gemm(dst: MatMut<'_, f32>, lhs: MatRef<'_, f32>, rhs: MatRef<'_, f32>) {
    let work = dst.nrows() * dst.ncols() * lhs.ncols();
    let par = if rayon::current_num_threads() > 1 && work >= 64 * 64 * 64 { Par::rayon(0) } else { Par::Seq };
    faer::linalg::matmul::matmul(dst, Accum::Replace, lhs, rhs, 1.0, par);
}

/// `dst[m, n] = lhs[m, k] * rhs[k, n]`, all row-major and contiguous.
fn matmul(m: usize, n: usize, k: usize, dst: &mut [f32], lhs: &[f32], rhs: &[f32]) {
    gemm(
        MatMut::from_row_major_slice_mut(&mut dst[..m * n], m, n),
        MatRef::from_row_major_slice(&lhs[..m * k], m, k),
        MatRef::from_row_major_slice(&rhs[..k * n], k, n),
    );
}

impl Conv {
    /// Convolution, bias and ReLU.
    fn forward(&self, x: &Maps) -> Maps {
        let g = Geometry::new(
            [x.c, x.n, x.h, x.w],
            [self.c_out, self.c_in / self.groups, self.k, self.k],
            self.stride,
            self.pad,
            self.groups,
        );
        Maps {
            data: tiled::forward(&x.data, &self.weight, &self.bias, &g, true),
            c: self.c_out,
            n: x.n,
            h: g.oh,
            w: g.ow,
        }
    }
}

/// LRN across channels, as [`Lrn::forward`] computes it: the training pass's own
/// (`conv::lrn_forward`), so that scoring gives training's numbers. The loop this replaced
/// tested `beta` inside its loop and divided, which kept the compiler from vectorising it: it
/// took about two thirds of `alexnet_small`'s scoring time (`countertop bench alexnet`,
/// 537 images/s with LRN against 1661 without, one thread, at b80f043).
fn lrn(l: &Lrn, x: &Maps) -> Maps {
    let window = ((l.size - 1) / 2, l.size / 2);
    let shape = [x.c, x.n, x.h, x.w];
    let (y, ..) = crate::conv::lrn_forward(&x.data, &shape, window, l.alpha as f32, l.beta as f32, l.k as f32);
    Maps { data: y, ..*x }
}

/// 3x3 max pooling with stride 2, no padding (the network's [`burn::nn::pool::MaxPool2d`]).
///
/// The maximum of each column of three input rows first, over whole rows (independent values
/// the compiler vectorises), then of three of those per output: the nine maxima in one chain
/// per output that this replaced were a fifth of `alexnet_small`'s scoring time (`perf`,
/// at b80f043). `max` has no rounding, so the order gives the same values (but for a window of
/// nine NaNs, NaN now where it was -inf).
fn max_pool(x: &Maps) -> Maps {
    let (oh, ow) = ((x.h - 3) / 2 + 1, (x.w - 3) / 2 + 1);
    let mut out = vec![0f32; x.c * x.n * oh * ow];
    out.par_chunks_mut(oh * ow).zip(x.data.par_chunks(x.h * x.w)).for_each(|(dst, src)| {
        let mut columns = vec![0f32; x.w];
        for (y, dst) in dst.chunks_exact_mut(ow).enumerate() {
            let rows = &src[2 * y * x.w..(2 * y + 3) * x.w];
            let (r0, rest) = rows.split_at(x.w);
            let (r1, r2) = rest.split_at(x.w);
            for (((m, a), b), c) in columns.iter_mut().zip(r0).zip(r1).zip(r2) {
                *m = a.max(*b).max(*c);
            }
            for (xo, d) in dst.iter_mut().enumerate() {
                *d = columns[2 * xo].max(columns[2 * xo + 1]).max(columns[2 * xo + 2]);
            }
        }
    });
    Maps { data: out, h: oh, w: ow, ..*x }
}

impl Dense {
    /// `[n, d_out]` from `[n, d_in]`, with ReLU if `relu`.
    fn forward(&self, x: &[f32], n: usize, relu: bool) -> Vec<f32> {
        let mut out = vec![0f32; n * self.d_out];
        matmul(n, self.d_out, self.d_in, &mut out, x, &self.weight);
        for row in out.chunks_mut(self.d_out) {
            for (v, b) in row.iter_mut().zip(&self.bias) {
                *v += b;
                if relu {
                    *v = v.max(0.0);
                }
            }
        }
        out
    }
}

impl std::fmt::Debug for Forward {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let params: usize = self.convs.iter().map(|c| c.weight.len() + c.bias.len()).sum::<usize>()
            + self.fcs.iter().map(|d| d.weight.len() + d.bias.len()).sum::<usize>();
        f.debug_struct("Forward")
            .field("side", &self.side)
            .field("lrn", &self.lrn)
            .field("parameters", &params)
            .finish()
    }
}

impl Forward {
    /// Copy `model`'s weights (on any device) for scoring.
    pub fn new(model: &AlexNetModel, side: usize) -> Result<Self, String> {
        let convs = [&model.conv1, &model.conv2, &model.conv3, &model.conv4, &model.conv5]
            .into_iter()
            .map(conv)
            .collect::<Result<Vec<_>, _>>()?;
        let fcs = [&model.fc6, &model.fc7, &model.fc8].into_iter().map(dense).collect::<Result<Vec<_>, _>>()?;
        Ok(Self { convs, fcs, lrn: model.lrn.clone(), side })
    }

    /// Images per scoring batch: at most 64, fewer where one image's largest layer is large (the
    /// full AlexNet), so a batch's activations stay bounded (16 M values of im2col columns a
    /// batch, the bound from when a batch's columns were built whole).
    pub fn batch(&self) -> usize {
        let mut side = self.side;
        let mut most = 0usize;
        for (i, c) in self.convs.iter().enumerate() {
            side = (side + 2 * c.pad - c.k) / c.stride + 1;
            most = most.max(c.c_in / c.groups * c.k * c.k * side * side);
            if i < 2 {
                side = (side - 3) / 2 + 1;
            }
        }
        ((16usize << 20) / most.max(1)).clamp(1, 64)
    }

    /// Class probabilities (softmax of the logits) `[n][outputs]` for `n` images given as
    /// `[n, 3, side, side]` (the training batches' layout and normalisation).
    pub fn probabilities(&self, images: &[f32], n: usize) -> Vec<Vec<f32>> {
        self.logits(images, n)
            .chunks(self.fcs[2].d_out)
            .map(|l| {
                let m = l.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let e: Vec<f32> = l.iter().map(|v| (v - m).exp()).collect();
                let s: f32 = e.iter().sum();
                e.into_iter().map(|v| v / s).collect()
            })
            .collect()
    }

    /// The logits `[n, outputs]` (row-major) of `n` images `[n, 3, side, side]`.
    pub fn logits(&self, images: &[f32], n: usize) -> Vec<f32> {
        let plane = self.side * self.side;
        assert_eq!(images.len(), n * 3 * plane, "images: expected [n, 3, side, side]");
        let mut x = Maps::from_nchw(images, n, 3, self.side, self.side);
        for (i, conv) in self.convs.iter().enumerate() {
            x = conv.forward(&x);
            if i < 2 {
                if let Some(l) = &self.lrn {
                    x = lrn(l, &x);
                }
                x = max_pool(&x);
            }
        }
        x = max_pool(&x);
        // Flatten as burn does, per image (c, y, x).
        let hw = x.h * x.w;
        let d = x.c * hw;
        let mut flat = vec![0f32; n * d];
        for i in 0..n {
            for c in 0..x.c {
                flat[i * d + c * hw..i * d + (c + 1) * hw]
                    .copy_from_slice(&x.data[(c * n + i) * hw..(c * n + i + 1) * hw]);
            }
        }
        let h = self.fcs[0].forward(&flat, n, true);
        let h = self.fcs[1].forward(&h, n, true);
        self.fcs[2].forward(&h, n, false)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;
    use crate::model::Arch;
    use burn::tensor::{Device, Tensor, TensorData};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Our forward pass against burn's on the same weights and images: every architecture,
    /// LRN on and off, a batch split across GEMM batches, logits within 1e-4 relative.
    #[test]
    fn logits_equal_burns_forward_pass() {
        let device = Device::flex();
        for (arch, lrn, n) in [
            (Arch::AlexnetSmall, true, 70),
            (Arch::AlexnetSmall, false, 5),
            (Arch::Alexnet, true, 2),
            (Arch::AlexnetTorchvision, false, 2),
        ] {
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            let model = AlexNetModel::new(arch, 12, &mut rng, &device).with_lrn(lrn);
            let side = arch.spec().input;
            let images: Vec<f32> = (0..n * 3 * side * side).map(|_| rng.random_range(-2.0f32..2.0)).collect();
            let x = Tensor::<4>::from_data(TensorData::new(images.clone(), [n, 3, side, side]), &device);
            let want: Vec<f32> = model.forward(x, None).into_data().try_to_vec().unwrap();
            let forward = Forward::new(&model, side).unwrap();
            let mut got = Vec::new();
            let per = forward.batch().min(32);
            let plane = 3 * side * side;
            for (i, chunk) in images.chunks(per * plane).enumerate() {
                let m = chunk.len() / plane;
                got.extend(forward.logits(chunk, m));
                assert!(i * per + m <= n);
            }
            assert_eq!(got.len(), want.len());
            let scale = want.iter().fold(0f32, |a, v| a.max(v.abs()));
            assert!(scale > 1e-3, "{arch:?}: logits all near zero, the test would say nothing");
            for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                assert!((g - w).abs() <= 1e-4 * scale.max(1.0), "{arch:?} lrn {lrn}: logit {k}: {g} vs {w}");
            }
            let p = forward.probabilities(&images[..plane], 1);
            assert!((p[0].iter().sum::<f32>() - 1.0).abs() < 1e-5);
        }
    }

    #[test]
    fn the_full_alexnet_scores_in_smaller_gemm_batches() {
        let device = Device::flex();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let small = Forward::new(&AlexNetModel::new(Arch::AlexnetSmall, 3, &mut rng, &device), 64).unwrap();
        let full = Forward::new(&AlexNetModel::new(Arch::Alexnet, 3, &mut rng, &device), 227).unwrap();
        assert_eq!(small.batch(), 64);
        // conv1's columns: 3 * 11 * 11 rows x 55 * 55 pixels = 1.1 M values an image.
        assert_eq!(full.batch(), (16 << 20) / (363 * 55 * 55));
    }
}
