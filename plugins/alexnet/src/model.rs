//! The networks: the full AlexNet of Krizhevsky et al. (2012) and a narrower variant for CPU
//! training, built from the same layer types (grouped convolutions, LRN, overlapping max
//! pooling, two dropout-regularised fully connected layers).

use crate::conv::{conv2d_channel_major, fits, lrn_channel_major, max_pool2d, on_flex};
use burn::module::{Module, Param};
use burn::nn::conv::Conv2d;
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{Linear, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Which network `arch` selects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Arch {
    /// The full AlexNet: 227x227 input, conv 96-256-384-384-256, fc 4096-4096 (about 57 M
    /// parameters with 11 outputs; 61 M with ImageNet's 1000).
    Alexnet,
    /// A narrower AlexNet for CPU training: 64x64 input, conv 48-64-96-96-64 (5x5 stride 2
    /// first), fc 256-256; same layer types, LRN after conv1 and conv2, conv2/4/5 in two groups.
    AlexnetSmall,
    /// torchvision's `alexnet` (the one-GPU variant of Krizhevsky's "One weird trick", 2014):
    /// 224x224 input, conv 64-192-384-256-256 (11x11/4 pad 2 first), no groups, no LRN, fc
    /// 4096-4096; its ImageNet weights load from a torchvision state dict (`features.0.weight`
    /// ... `classifier.6.bias`, see `pretrained`).
    AlexnetTorchvision,
}

/// The numbers that define one architecture.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ArchSpec {
    /// Square input side (pixels).
    pub input: usize,
    /// Output channels of conv1..conv5.
    pub channels: [usize; 5],
    /// conv1 kernel side, stride and padding.
    pub conv1: (usize, usize, usize),
    /// conv2 kernel side and padding (stride 1).
    pub conv2: (usize, usize),
    /// Width of fc6 and fc7.
    pub fc: usize,
    /// conv2, conv4 and conv5 in two groups (the two GPUs of the original).
    pub grouped: bool,
    /// LRN after conv1 and conv2.
    pub lrn: bool,
}

impl Arch {
    /// The layer sizes of this architecture.
    pub fn spec(self) -> ArchSpec {
        match self {
            // PAPER.md section 4: conv 96 11x11/4, LRN, pool 3/2; conv 256 5x5 pad 2 (2 groups),
            // LRN, pool; conv 384 3x3; conv 384 3x3 (2 groups); conv 256 3x3 (2 groups); pool;
            // fc 4096, dropout; fc 4096, dropout; fc classes.
            Arch::Alexnet => ArchSpec {
                input: 227,
                channels: [96, 256, 384, 384, 256],
                conv1: (11, 4, 0),
                conv2: (5, 2),
                fc: 4096,
                grouped: true,
                lrn: true,
            },
            Arch::AlexnetSmall => ArchSpec {
                input: 64,
                channels: [48, 64, 96, 96, 64],
                conv1: (5, 2, 2),
                conv2: (5, 2),
                fc: 256,
                grouped: true,
                lrn: true,
            },
            // torchvision.models.alexnet: features = conv 64 11x11/4 pad 2, pool 3/2, conv 192
            // 5x5 pad 2, pool, conv 384, 256, 256 3x3 pad 1, pool; an adaptive average pool to
            // 6x6 (the identity at 224x224); classifier = dropout, fc 4096, dropout, fc 4096, fc.
            Arch::AlexnetTorchvision => ArchSpec {
                input: 224,
                channels: [64, 192, 384, 256, 256],
                conv1: (11, 4, 2),
                conv2: (5, 2),
                fc: 4096,
                grouped: false,
                lrn: false,
            },
        }
    }

    /// The name used in configs.
    pub fn name(self) -> &'static str {
        match self {
            Arch::Alexnet => "alexnet",
            Arch::AlexnetSmall => "alexnet_small",
            Arch::AlexnetTorchvision => "alexnet_torchvision",
        }
    }
}

impl ArchSpec {
    /// Side of the feature map that enters fc6 (after conv1, three 3/2 poolings).
    pub fn final_side(&self) -> usize {
        let (k, s, p) = self.conv1;
        let pool = |n: usize| (n - 3) / 2 + 1;
        let c1 = (self.input + 2 * p - k) / s + 1;
        // conv2..conv5 keep the side (padding (k-1)/2).
        pool(pool(pool(c1)))
    }

    /// Number of inputs of fc6.
    pub fn fc6_inputs(&self) -> usize {
        self.channels[4] * self.final_side() * self.final_side()
    }
}

/// The AlexNet layer stack. Parameter names follow Caffe's `bvlc_alexnet`
/// (`conv1`..`conv5`, `fc6`..`fc8`, each with `weight` and `bias`), which is what a
/// safetensors/PyTorch import must use (see `pretrained`).
#[derive(Module, Debug)]
pub struct AlexNetModel {
    /// conv1 (+ ReLU, LRN, pool).
    pub conv1: Conv2d,
    /// conv2, two groups (+ ReLU, LRN, pool).
    pub conv2: Conv2d,
    /// conv3 (+ ReLU).
    pub conv3: Conv2d,
    /// conv4, two groups (+ ReLU).
    pub conv4: Conv2d,
    /// conv5, two groups (+ ReLU, pool).
    pub conv5: Conv2d,
    /// fc6 (+ ReLU, dropout).
    pub fc6: Linear,
    /// fc7 (+ ReLU, dropout).
    pub fc7: Linear,
    /// fc8: the class scores (logits), classes + background.
    pub fc8: Linear,
    /// After conv1 and conv2, where the architecture has it.
    pub(crate) lrn: Option<Lrn>,
    pool: MaxPool2d,
}

/// AlexNet's LRN: `b_i = a_i / (k + alpha * sum_{j=i-n/2}^{i+n/2} a_j^2)^beta` with n = 5,
/// alpha = 1e-4, beta = 0.75, k = 2 (Krizhevsky et al. 2012, section 3.3), the window cut at
/// the channel ends.
pub fn alexnet_lrn() -> Lrn {
    Lrn { size: 5, alpha: 1e-4, beta: 0.75, k: 2.0 }
}

/// Local response normalisation across channels (see [`alexnet_lrn`]), the window sum taken
/// as one matrix product of a constant banded `[C, C]` matrix with the squares `[N, C, H*W]`,
/// so forward and backward are each one GEMM and a few element-wise passes.
///
/// Written here rather than taken from burn: burn 0.22's `LocalResponseNorm` moves the
/// channels last and average-pools a `[N*H*W, 1, C]` tensor, and on the `flex` backend that
/// pooling and its gradient took about half of `alexnet_small`'s inference time and a fifth
/// of a training step (`countertop bench alexnet`). The same formula: the tests compare the two.
#[derive(Module, Debug)]
pub struct Lrn {
    /// Channels in the window `n`.
    pub size: usize,
    /// `alpha` as the paper writes it (applied to the sum, not to the mean).
    pub alpha: f64,
    /// Exponent.
    pub beta: f64,
    /// Additive constant.
    pub k: f64,
}

impl Lrn {
    /// The banded matrix: `alpha` where channel `j` is in channel `i`'s window.
    fn band(&self, c: usize, device: &Device) -> Tensor<3> {
        let (before, after) = ((self.size - 1) / 2, self.size / 2);
        let band: Vec<f32> = (0..c * c)
            .map(|ij| {
                let (i, j) = (ij / c, ij % c);
                if j + before >= i && j <= i + after { self.alpha as f32 } else { 0.0 }
            })
            .collect();
        Tensor::<3>::from_data(TensorData::new(band, [1, c, c]), device)
    }

    /// Normalise `x` `[N, C, H, W]` across its channels: on the CPU (`flex`) through
    /// [`crate::conv::LrnOp`] (one pass forward and one backward, the gradient in closed form),
    /// elsewhere as [`Lrn::forward_composite`].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        crate::conv::lrn(self, x)
    }

    /// The same normalisation from burn's differentiable operations, for any backend.
    pub fn forward_composite(&self, x: Tensor<4>) -> Tensor<4> {
        let [n, c, h, w] = x.dims();
        let squares: Tensor<3> = (x.clone() * x.clone()).reshape([n, c, h * w]);
        let sums = self.band(c, &x.device()).expand([n, c, c]).matmul(squares);
        let base = sums.add_scalar(self.k);
        // t^0.75 = sqrt(t) * sqrt(sqrt(t)): two square roots cost far less than a `powf` per
        // element (which took most of the rest of this layer's time).
        let denominator = if self.beta == 0.75 {
            let root = base.sqrt();
            root.clone() * root.sqrt()
        } else {
            base.powf_scalar(self.beta)
        };
        x / denominator.reshape([n, c, h, w])
    }
}

/// A uniform He (Kaiming) initialisation from our own seeded generator, so that the initial
/// weights depend only on the seed: burn's `Device::seed` is global to the process and parallel
/// tests (or two classifiers) would race on it.
fn he_uniform(rng: &mut ChaCha8Rng, shape: &[usize], fan_in: usize) -> Vec<f32> {
    let n: usize = shape.iter().product();
    let bound = (6.0 / fan_in as f64).sqrt() as f32;
    (0..n).map(|_| rng.random_range(-bound..bound)).collect()
}

#[allow(clippy::too_many_arguments)] // one argument per conv hyper-parameter, named at the call sites
fn conv(
    rng: &mut ChaCha8Rng,
    device: &Device,
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    pad: usize,
    groups: usize,
) -> Conv2d {
    let shape = [c_out, c_in / groups, k, k];
    let w = he_uniform(rng, &shape, c_in / groups * k * k);
    Conv2d {
        weight: Param::from_data(TensorData::new(w, shape), device),
        bias: Some(Param::from_data(TensorData::new(vec![0.0f32; c_out], [c_out]), device)),
        stride: [stride, stride],
        kernel_size: [k, k],
        dilation: [1, 1],
        groups,
        padding: PaddingConfig2d::Explicit(pad, pad, pad, pad),
    }
}

fn linear(rng: &mut ChaCha8Rng, device: &Device, d_in: usize, d_out: usize) -> Linear {
    // burn stores linear weights as [d_input, d_output].
    let w = he_uniform(rng, &[d_in, d_out], d_in);
    Linear {
        weight: Param::from_data(TensorData::new(w, [d_in, d_out]), device),
        bias: Some(Param::from_data(TensorData::new(vec![0.0f32; d_out], [d_out]), device)),
    }
}

impl AlexNetModel {
    /// A freshly initialised network with `outputs` scores (classes + background); the weights
    /// depend only on `rng`'s state.
    pub fn new(arch: Arch, outputs: usize, rng: &mut ChaCha8Rng, device: &Device) -> Self {
        let s = arch.spec();
        // The conv layers first, then the fully connected ones, from the same generator.
        let f = AlexNetFeatures::new(arch, rng, device);
        Self {
            conv1: f.conv1,
            conv2: f.conv2,
            conv3: f.conv3,
            conv4: f.conv4,
            conv5: f.conv5,
            fc6: linear(rng, device, s.fc6_inputs(), s.fc),
            fc7: linear(rng, device, s.fc, s.fc),
            fc8: linear(rng, device, s.fc, outputs),
            lrn: f.lrn,
            pool: f.pool,
        }
    }

    /// The same network with LRN after conv1 and conv2 (`on`) or without, whatever its
    /// architecture's default (LRN has no parameters, so the weights stay as they are).
    pub fn with_lrn(mut self, on: bool) -> Self {
        self.lrn = on.then(alexnet_lrn);
        self
    }

    /// Logits `[batch, outputs]` for a batch `[batch, 3, input, input]`. With `dropout` =
    /// `Some((p, rng))` the fc6 and fc7 outputs are dropped with probability `p` (inverted
    /// dropout, masks drawn from `rng`); `None` is evaluation.
    pub fn forward(&self, x: Tensor<4>, dropout: Option<(f64, &mut ChaCha8Rng)>) -> Tensor<2> {
        let extensions = on_flex(&x);
        self.forward_with(x, dropout, extensions)
    }

    /// [`AlexNetModel::forward`] with the conv layers through the CPU extensions
    /// (`extensions`) or burn's operations.
    pub(crate) fn forward_with(
        &self,
        x: Tensor<4>,
        dropout: Option<(f64, &mut ChaCha8Rng)>,
        extensions: bool,
    ) -> Tensor<2> {
        let convs = [&self.conv1, &self.conv2, &self.conv3, &self.conv4, &self.conv5];
        let x = conv_stack_with(convs, self.lrn.as_ref(), &self.pool, x, extensions);
        let x = if extensions { max_pool2d(&self.pool, x) } else { self.pool.forward(x) };
        let x: Tensor<2> = x.flatten(1, 3);
        let mut dropout = dropout;
        let x = drop(relu(self.fc6.forward(x)), &mut dropout);
        let x = drop(relu(self.fc7.forward(x)), &mut dropout);
        self.fc8.forward(x)
    }
}

/// conv1..conv5 with their ReLUs, LRN (when given) and the poolings after conv1 and conv2. On
/// the CPU (`flex`, f32) through the extensions of [`crate::conv`] on channel-major maps (one
/// `swap_dims` at each end), elsewhere through burn's own operations.
fn conv_stack(c: [&Conv2d; 5], lrn: Option<&Lrn>, pool: &MaxPool2d, x: Tensor<4>) -> Tensor<4> {
    let extensions = on_flex(&x);
    conv_stack_with(c, lrn, pool, x, extensions)
}

/// [`conv_stack`], through the CPU extensions (`extensions`, where every layer fits them) or
/// through burn's operations.
fn conv_stack_with(c: [&Conv2d; 5], lrn: Option<&Lrn>, pool: &MaxPool2d, x: Tensor<4>, extensions: bool) -> Tensor<4> {
    let pads: Option<Vec<usize>> = c.iter().map(|c| fits(c)).collect();
    match pads {
        Some(p) if extensions => {
            let norm = |x: Tensor<4>| match lrn {
                Some(l) => lrn_channel_major(l, x),
                None => x,
            };
            let x = x.swap_dims(0, 1);
            let x = max_pool2d(pool, norm(conv2d_channel_major(c[0], x, p[0], true)));
            let x = max_pool2d(pool, norm(conv2d_channel_major(c[1], x, p[1], true)));
            let x = conv2d_channel_major(c[2], x, p[2], true);
            let x = conv2d_channel_major(c[3], x, p[3], true);
            conv2d_channel_major(c[4], x, p[4], true).swap_dims(0, 1)
        }
        _ => {
            let norm = |x: Tensor<4>| match lrn {
                Some(l) => l.forward_composite(x),
                None => x,
            };
            let x = pool.forward(norm(relu(c[0].forward(x))));
            let x = pool.forward(norm(relu(c[1].forward(x))));
            let x = relu(c[2].forward(x));
            let x = relu(c[3].forward(x));
            relu(c[4].forward(x))
        }
    }
}

/// AlexNet's convolutional layers alone (`conv1`..`conv5` with their ReLUs, LRN and the two
/// poolings after conv1 and conv2, not the one after conv5): a backbone for dense heads such
/// as a region proposal network. Its parameters are named as [`AlexNetModel`]'s, so the same
/// pretrained files load into it ([`crate::load_weights_into`]).
#[derive(Module, Debug)]
pub struct AlexNetFeatures {
    /// conv1 (+ ReLU, LRN, pool).
    pub conv1: Conv2d,
    /// conv2 (+ ReLU, LRN, pool).
    pub conv2: Conv2d,
    /// conv3 (+ ReLU).
    pub conv3: Conv2d,
    /// conv4 (+ ReLU).
    pub conv4: Conv2d,
    /// conv5 (+ ReLU).
    pub conv5: Conv2d,
    lrn: Option<Lrn>,
    pool: MaxPool2d,
}

impl AlexNetFeatures {
    /// Freshly initialised conv layers of `arch` (the same draws as the first five layers of
    /// [`AlexNetModel::new`] from the same `rng` state).
    pub fn new(arch: Arch, rng: &mut ChaCha8Rng, device: &Device) -> Self {
        let s = arch.spec();
        let c = s.channels;
        let (k1, s1, p1) = s.conv1;
        let (k2, p2) = s.conv2;
        let g = if s.grouped { 2 } else { 1 };
        Self {
            conv1: conv(rng, device, 3, c[0], k1, s1, p1, 1),
            conv2: conv(rng, device, c[0], c[1], k2, 1, p2, g),
            conv3: conv(rng, device, c[1], c[2], 3, 1, 1, 1),
            conv4: conv(rng, device, c[2], c[3], 3, 1, 1, g),
            conv5: conv(rng, device, c[3], c[4], 3, 1, 1, g),
            lrn: s.lrn.then(alexnet_lrn),
            pool: MaxPool2dConfig::new([3, 3]).with_strides([2, 2]).init(),
        }
    }

    /// With LRN after conv1 and conv2 (`on`) or without.
    pub fn with_lrn(mut self, on: bool) -> Self {
        self.lrn = on.then(alexnet_lrn);
        self
    }

    /// conv5's rectified output `[batch, channels[4], h, w]` for images `[batch, 3, H, W]` of
    /// any size at least conv1's kernel.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        conv_stack([&self.conv1, &self.conv2, &self.conv3, &self.conv4, &self.conv5], self.lrn.as_ref(), &self.pool, x)
    }
}

/// Inverted dropout with a mask from our own generator (burn's `Dropout` draws from the
/// backend's process-global generator, which would make training depend on other threads and
/// could not be resumed exactly from a checkpoint).
fn drop(x: Tensor<2>, dropout: &mut Option<(f64, &mut ChaCha8Rng)>) -> Tensor<2> {
    let Some((p, rng)) = dropout else { return x };
    if *p <= 0.0 {
        return x;
    }
    let [b, n] = x.dims();
    let keep = 1.0 / (1.0 - *p) as f32;
    let mask: Vec<f32> = (0..b * n).map(|_| if rng.random::<f64>() < *p { 0.0 } else { keep }).collect();
    let mask = Tensor::<2>::from_data(TensorData::new(mask, [b, n]), &x.device());
    x * mask
}

/// torchvision's names of the layers (`features.0` is conv1, ..., `classifier.6` is fc8), as
/// (regex over a torchvision tensor name, our name): what `pretrained` renames on import.
pub const TORCHVISION_NAMES: [(&str, &str); 8] = [
    (r"^features\.0\.", "conv1."),
    (r"^features\.3\.", "conv2."),
    (r"^features\.6\.", "conv3."),
    (r"^features\.8\.", "conv4."),
    (r"^features\.10\.", "conv5."),
    (r"^classifier\.1\.", "fc6."),
    (r"^classifier\.4\.", "fc7."),
    (r"^classifier\.6\.", "fc8."),
];

/// The parameter paths of the network, in layer order (`conv1.weight`, `conv1.bias`, ...).
pub fn param_paths() -> Vec<String> {
    ["conv1", "conv2", "conv3", "conv4", "conv5", "fc6", "fc7", "fc8"]
        .iter()
        .flat_map(|l| [format!("{l}.weight"), format!("{l}.bias")])
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;
    use crate::conv::conv2d;
    use rand::SeedableRng;

    #[test]
    fn spec_sizes_match_the_paper() {
        let s = Arch::Alexnet.spec();
        // 227 -> conv1 55 -> pool 27 -> pool 13 -> pool 6; 256 * 6 * 6 = 9216 inputs of fc6.
        assert_eq!(s.final_side(), 6);
        assert_eq!(s.fc6_inputs(), 9216);
        // 64 -> 32 -> 15 -> 7 -> 3.
        assert_eq!(Arch::AlexnetSmall.spec().final_side(), 3);
        // torchvision: 224 -> (224 + 4 - 11) / 4 + 1 = 55 -> 27 -> 13 -> 6; 256 * 36 = 9216.
        assert_eq!(Arch::AlexnetTorchvision.spec().fc6_inputs(), 9216);
    }

    /// Ours (the CPU extension and the composite form) against burn's `LocalResponseNorm`
    /// (which divides alpha by n) on random activations, values and input gradients, at the
    /// channel ends too.
    #[test]
    fn lrn_matches_burns_local_response_norm_forward_and_backward() {
        use burn::nn::LocalResponseNormConfig;
        let device = Device::flex().autodiff();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let shape = [2, 9, 4, 5];
        let n: usize = shape.iter().product();
        let a: Vec<f32> = (0..n).map(|_| rng.random_range(-30.0f32..30.0)).collect();
        let r: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let theirs = LocalResponseNormConfig::new(5).with_alpha(5e-4).with_beta(0.75).with_k(2.0).init();
        let run = |ours: usize| {
            let x = Tensor::<4>::from_data(TensorData::new(a.clone(), shape), &device).require_grad();
            let w = Tensor::<4>::from_data(TensorData::new(r.clone(), shape), &device);
            let y = match ours {
                0 => alexnet_lrn().forward(x.clone()),
                1 => alexnet_lrn().forward_composite(x.clone()),
                _ => theirs.forward(x.clone()),
            };
            let grads = (y.clone() * w).sum().backward();
            let g: Vec<f32> = x.grad(&grads).unwrap().into_data().try_to_vec().unwrap();
            let y: Vec<f32> = y.into_data().try_to_vec().unwrap();
            (y, g)
        };
        let (theirs_y, theirs_g) = run(2);
        for ours in [0, 1] {
            let (y, g) = run(ours);
            for (u, v) in y.iter().zip(&theirs_y).chain(g.iter().zip(&theirs_g)) {
                assert!((u - v).abs() <= 1e-5 * (1.0 + v.abs()), "{} {u} vs {v}", ["LrnOp", "composite"][ours]);
            }
        }
    }

    /// `conv2d` (the GEMM extension) against burn's convolution, values and the input's,
    /// weights' and bias's gradients, on every conv layer of the small and the full network
    /// (strided, padded, grouped), with an input that needs no gradient (conv1) too; alone and
    /// with the ReLU fused in against burn's `relu` after it.
    #[test]
    fn gemm_convolution_matches_burns_and_its_gradients() {
        let device = Device::flex().autodiff();
        for (arch, side) in [(Arch::AlexnetSmall, 20), (Arch::Alexnet, 31)] {
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            let f = AlexNetFeatures::new(arch, &mut rng, &device);
            for (layer, c) in [&f.conv1, &f.conv2, &f.conv3, &f.conv4, &f.conv5].into_iter().enumerate() {
                // A bias that is not zero (the initialisation's is).
                let mut c = c.clone();
                let c_out = c.weight.dims()[0];
                let b: Vec<f32> = (0..c_out).map(|_| rng.random_range(-1.0f32..1.0)).collect();
                c.bias = Some(Param::from_data(TensorData::new(b, [c_out]), &device));
                let c = &c;
                let c_in = c.weight.dims()[1] * c.groups;
                let side = if layer == 0 { side } else { 9 };
                let shape = [3, c_in, side, side];
                let n: usize = shape.iter().product();
                let a: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
                let tracked = layer > 0;
                for relu in [false, true] {
                    let run = |ours: bool| {
                        let x = Tensor::<4>::from_data(TensorData::new(a.clone(), shape), &device);
                        let x = if tracked { x.require_grad() } else { x };
                        let y = match (ours, relu) {
                            (true, _) => conv2d(c, x.clone(), relu),
                            (false, false) => c.forward(x.clone()),
                            (false, true) => burn::tensor::activation::relu(c.forward(x.clone())),
                        };
                        let r = Tensor::<4>::from_data(
                            TensorData::new(
                                (0..y.dims().iter().product::<usize>()).map(|i| (i % 7) as f32 - 3.0).collect(),
                                y.dims(),
                            ),
                            &device,
                        );
                        let grads = (y.clone() * r).sum().backward();
                        let gw: Vec<f32> = c.weight.grad(&grads).unwrap().into_data().try_to_vec().unwrap();
                        let gb: Vec<f32> =
                            c.bias.as_ref().unwrap().grad(&grads).unwrap().into_data().try_to_vec().unwrap();
                        let gx: Vec<f32> = match x.grad(&grads) {
                            Some(g) => g.into_data().try_to_vec().unwrap(),
                            None => Vec::new(),
                        };
                        assert_eq!(gx.is_empty(), !tracked, "{arch:?} conv{}: input gradient", layer + 1);
                        let y: Vec<f32> = y.into_data().try_to_vec().unwrap();
                        (y, gw, gb, gx)
                    };
                    let (ours, theirs) = (run(true), run(false));
                    for (u, v) in
                        [(&ours.0, &theirs.0), (&ours.1, &theirs.1), (&ours.2, &theirs.2), (&ours.3, &theirs.3)]
                    {
                        assert_eq!(u.len(), v.len());
                        let scale = v.iter().fold(1f32, |m, x| m.max(x.abs()));
                        for (a, b) in u.iter().zip(v.iter()) {
                            assert!(
                                (a - b).abs() <= 1e-4 * scale,
                                "{arch:?} conv{} (relu {relu}): {a} vs {b}",
                                layer + 1
                            );
                        }
                    }
                }
            }
        }
    }

    /// `max_pool2d` (the extension) against burn's 3x3 stride-2 pooling: values and the
    /// input's gradient, on a side the windows cover exactly (15) and one they do not (16).
    #[test]
    fn max_pooling_matches_burns_and_its_gradient() {
        let device = Device::flex().autodiff();
        let pool = MaxPool2dConfig::new([3, 3]).with_strides([2, 2]).init();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for side in [15, 16] {
            let shape = [2, 3, side, side];
            let a: Vec<f32> = (0..shape.iter().product()).map(|_| rng.random_range(-1.0f32..1.0)).collect();
            let run = |ours: bool| {
                let x = Tensor::<4>::from_data(TensorData::new(a.clone(), shape), &device).require_grad();
                let y = if ours { max_pool2d(&pool, x.clone()) } else { pool.forward(x.clone()) };
                let r: Vec<f32> = (0..y.dims().iter().product::<usize>()).map(|i| (i % 5) as f32 - 2.0).collect();
                let grads =
                    (y.clone() * Tensor::<4>::from_data(TensorData::new(r, y.dims()), &device)).sum().backward();
                let g: Vec<f32> = x.grad(&grads).unwrap().into_data().try_to_vec().unwrap();
                (y.dims(), y.into_data().try_to_vec::<f32>().unwrap(), g)
            };
            assert_eq!(run(true), run(false), "side {side}");
        }
    }

    /// The whole network through the CPU extensions against burn's operations: logits and the
    /// gradient of every parameter, with LRN and without, for the small and the full network.
    #[test]
    fn the_network_through_the_extensions_equals_it_through_burns_operations() {
        let device = Device::flex().autodiff();
        for (arch, lrn, n) in [(Arch::AlexnetSmall, true, 3), (Arch::AlexnetSmall, false, 2), (Arch::Alexnet, true, 1)]
        {
            let mut rng = ChaCha8Rng::seed_from_u64(11);
            let model = AlexNetModel::new(arch, 4, &mut rng, &device).with_lrn(lrn);
            let side = arch.spec().input;
            let a: Vec<f32> = (0..n * 3 * side * side).map(|_| rng.random_range(-1.0f32..1.0)).collect();
            let run = |extensions: bool| {
                let x = Tensor::<4>::from_data(TensorData::new(a.clone(), [n, 3, side, side]), &device);
                let y = model.forward_with(x, None, extensions);
                let r: Vec<f32> = (0..n * 4).map(|i| (i % 3) as f32 - 1.0).collect();
                let grads = (y.clone() * Tensor::<2>::from_data(TensorData::new(r, [n, 4]), &device)).sum().backward();
                let mut out: Vec<Vec<f32>> = vec![y.into_data().try_to_vec().unwrap()];
                for c in [&model.conv1, &model.conv2, &model.conv3, &model.conv4, &model.conv5] {
                    out.push(c.weight.grad(&grads).unwrap().into_data().try_to_vec().unwrap());
                    out.push(c.bias.as_ref().unwrap().grad(&grads).unwrap().into_data().try_to_vec().unwrap());
                }
                out.push(model.fc6.weight.grad(&grads).unwrap().into_data().try_to_vec().unwrap());
                out
            };
            let (ours, theirs) = (run(true), run(false));
            for (k, (u, v)) in ours.iter().zip(&theirs).enumerate() {
                assert_eq!(u.len(), v.len());
                let scale = v.iter().fold(0f32, |m, x| m.max(x.abs()));
                assert!(scale > 0.0, "{arch:?}: tensor {k} is all zero, the comparison would say nothing");
                for (a, b) in u.iter().zip(v) {
                    assert!((a - b).abs() <= 1e-4 * scale, "{arch:?} lrn {lrn}: tensor {k}: {a} vs {b}");
                }
            }
        }
    }

    #[test]
    fn lrn_equals_the_paper_formula() {
        let device = Device::flex();
        // One pixel, seven channels a = 10, 20, ..., 70.
        let a: Vec<f32> = (1..=7).map(|i| 10.0 * i as f32).collect();
        let x = Tensor::<4>::from_data(TensorData::new(a.clone(), [1, 7, 1, 1]), &device);
        let y: Vec<f32> = alexnet_lrn().forward(x).into_data().try_to_vec().unwrap();
        // By hand, channel 0: window {0, 1, 2}: 100 + 400 + 900 = 1400;
        // 10 / (2 + 1e-4 * 1400)^0.75 = 10 / 2.14^0.75 = 5.651838.
        assert!((y[0] - 5.651838).abs() < 1e-4, "{}", y[0]);
        // Channel 3: window {1..5}: 400+900+1600+2500+3600 = 9000; 40 / 2.9^0.75 = 17.99954.
        assert!((y[3] - 17.99954).abs() < 1e-3, "{}", y[3]);
        for i in 0..7usize {
            let lo = i.saturating_sub(2);
            let hi = (i + 2).min(6);
            let s: f64 = (lo..=hi).map(|j| (a[j] as f64).powi(2)).sum();
            let want = a[i] as f64 / (2.0 + 1e-4 * s).powf(0.75);
            assert!((y[i] as f64 - want).abs() < 1e-4 * want, "channel {i}: {} vs {want}", y[i]);
        }
    }
}
