//! # A region proposal network
//!
//! Ren, He, Girshick and Sun, "Faster R-CNN: Towards Real-Time Object Detection with Region
//! Proposal Networks", NeurIPS 2015, section 3.1, as torchvision's
//! `torchvision.models.detection.rpn` implements it (so that it can be checked against it):
//!
//! * **Backbone**: the conv layers of the AlexNet plugin ([`AlexNetFeatures`]; `backbone` is
//!   one of its architectures), initialised at random or from `pretrained` weights (the same
//!   files the classifier reads). `alexnet_small` has a stride of 8 pixels, `alexnet` and
//!   `alexnet_torchvision` 16.
//! * **Head**: a 3x3 convolution keeping the backbone's width, ReLU, then two 1x1
//!   convolutions: an objectness logit and four box deltas per anchor (torchvision's
//!   `RPNHead`, weights drawn from N(0, 0.01²), biases zero).
//! * **Anchors**: at every feature cell, `anchor_sizes` x `aspect_ratios` (height over width)
//!   boxes of area `size²`, centred on the cell's top-left input pixel (torchvision's
//!   `AnchorGenerator`, stride = input side / feature side, integer division).
//! * **Training** (one image per step, SGD with momentum and weight decay): anchors with an
//!   IoU of at least `fg_iou` to a ground-truth box are positive, and for every box the anchors of highest
//!   IoU with it; IoU < `bg_iou` negative; the rest ignored. `batch_per_image` anchors are
//!   sampled, at most `positive_fraction` of them positive. Loss: binary cross-entropy of the
//!   objectness over the sampled anchors (mean) plus smooth L1 (beta 1/9) of the positives'
//!   deltas, summed and divided by the number sampled. Deltas are Faster R-CNN's
//!   `(dx, dy, dw, dh)` with unit weights, `dw` and `dh` clipped at `log(1000 / 16)`.
//! * **Proposing**: the `pre_nms_top_n` best anchors by objectness decoded, clipped to the
//!   image, boxes under `min_size` pixels dropped, NMS at `nms_iou`, the `budget_per_frame`
//!   best kept, scaled back to the frame.
//!
//! Images are resized so that their short side is `short_side` pixels (the long one at most
//! `max_side`), then `(pixel - mean) * pixel_scale` per channel with the training images'
//! mean. The schedule ([`schedule`]) visits the training images in a fresh seeded order every
//! epoch, each mirrored with probability one half when `augment` is on.
//!
//! The generator is learned: `countertop run` trains one per fold (`folds`); `model =
//! "rpn.json"` proposes with a model saved before ([`Rpn`]'s `train` writes `rpn.json` and
//! `model.safetensors`). Checkpoints go into the stage's work folder (or `checkpoint_dir`)
//! every `checkpoint_every` steps, as the AlexNet classifier's, and a killed training resumes
//! from the last one.

use burn::module::{Module, Param};
use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::momentum::MomentumConfig;
use burn::optim::{GradientsParams, SgdConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Int, Tensor, TensorData};
use burn_store::{ModuleSnapshot, SafetensorsStore};
use countertop_core::{Box2, Proposal2d, Rgb8Image, Scene, nms_indices};
use countertop_plugin_alexnet::data::Fnv;
use countertop_plugin_alexnet::model::param_paths;
use countertop_plugin_alexnet::{AlexNetFeatures, Arch, checkpoint, load_weights_into};
use countertop_traits::{
    ConfigError, Context, LearnedProposals, LogItem, PluginError, ProposalGenerator, ProposalInput, ProposalSet,
    ProposalUses, Registry, check, factory,
};
use indicatif::{ProgressBar, ProgressStyle};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

const NAME: &str = "rpn";
/// The description file of a trained model (its weights are `model.safetensors` beside it).
pub const MODEL_FILE: &str = "rpn.json";
/// The weights file beside [`MODEL_FILE`].
pub const WEIGHTS_FILE: &str = "model.safetensors";
const FORMAT: &str = "countertop-rpn-1";
/// Faster R-CNN's clip of the width and height deltas, `log(1000 / 16)`.
pub const DELTA_CLIP: f32 = 4.135_166_5;
/// Smooth L1's beta in the RPN loss (torchvision's 1/9).
pub const SMOOTH_L1_BETA: f32 = 1.0 / 9.0;

/// Parameters of `kind = "rpn"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RpnParams {
    /// The conv layers: an architecture of the AlexNet plugin (`alexnet_small`, `alexnet`,
    /// `alexnet_torchvision`).
    #[serde(default = "d_backbone")]
    pub backbone: Arch,
    /// LRN after conv1 and conv2: the architecture's own when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lrn: Option<bool>,
    /// Backbone weights from a `.safetensors` / `.pt` / `.pth` file (conv1..conv5, named as
    /// the AlexNet classifier's `pretrained`); random when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pretrained: Option<PathBuf>,
    /// Anchor sides in input pixels (square root of the area); the paper's 128, 256, 512 at a
    /// 600-pixel short side are objects the size of the image's fifth to its whole; the kitchens'
    /// objects are 20 to 200 pixels in a 360-pixel frame.
    #[serde(default = "d_sizes")]
    pub anchor_sizes: Vec<f64>,
    /// Anchor aspect ratios, height over width (the paper's 0.5, 1, 2).
    #[serde(default = "d_ratios")]
    pub aspect_ratios: Vec<f64>,
    /// Images are resized so that their short side has this many pixels.
    #[serde(default = "d_short")]
    pub short_side: u32,
    /// ... and their long side at most this many.
    #[serde(default = "d_long")]
    pub max_side: u32,
    /// Anchors with at least this IoU to a box are positive (the paper's 0.7).
    #[serde(default = "d_fg")]
    pub fg_iou: f64,
    /// Anchors under this IoU to every box are negative (0.3).
    #[serde(default = "d_bg")]
    pub bg_iou: f64,
    /// Anchors sampled per image for the loss (256).
    #[serde(default = "d_batch")]
    pub batch_per_image: u64,
    /// At most this fraction of them positive (0.5).
    #[serde(default = "d_pos_fraction")]
    pub positive_fraction: f64,
    /// SGD learning rate (constant).
    #[serde(default = "d_lr")]
    pub learning_rate: f64,
    /// SGD momentum in [0, 1).
    #[serde(default = "d_momentum")]
    pub momentum: f64,
    /// L2 weight decay.
    #[serde(default = "d_wd")]
    pub weight_decay: f64,
    /// Training steps (one image each).
    #[serde(default = "d_iterations")]
    pub iterations: u64,
    /// Mirror each training image with probability 1/2.
    #[serde(default = "d_augment")]
    pub augment: bool,
    /// Every `frame_stride`-th frame of each training scene with a box is a training image.
    #[serde(default = "d_stride")]
    pub frame_stride: u64,
    /// Input = (pixel - mean) * `pixel_scale` (1 / (255 x 0.226) by default: unit-range pixels
    /// over the ImageNet standard deviation).
    #[serde(default = "d_pixel_scale")]
    pub pixel_scale: f64,
    /// Proposing: the anchors with the best objectness decoded before NMS.
    #[serde(default = "d_pre_nms")]
    pub pre_nms_top_n: u64,
    /// Proposing: NMS IoU (the paper's 0.7).
    #[serde(default = "d_nms")]
    pub nms_iou: f64,
    /// Proposing: boxes narrower or lower than this (input pixels) are dropped.
    #[serde(default = "d_min_size")]
    pub min_size: f64,
    /// At most this many boxes per frame after NMS, best first.
    #[serde(default = "d_budget")]
    pub budget_per_frame: u64,
    /// Mixed with the stage's seed for every random choice.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Where checkpoints go; the stage's work folder when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint_dir: Option<PathBuf>,
    /// A checkpoint every this many steps, and at the end.
    #[serde(default = "d_checkpoint_every")]
    pub checkpoint_every: u64,
    /// A model trained before (`rpn.json`, its weights beside it): propose with it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<PathBuf>,
    /// A progress bar on stderr while training.
    #[serde(default = "d_progress")]
    pub progress: bool,
}

fn d_backbone() -> Arch {
    Arch::AlexnetSmall
}
fn d_sizes() -> Vec<f64> {
    vec![32.0, 64.0, 128.0]
}
fn d_ratios() -> Vec<f64> {
    vec![0.5, 1.0, 2.0]
}
fn d_short() -> u32 {
    360
}
fn d_long() -> u32 {
    1000
}
fn d_fg() -> f64 {
    0.7
}
fn d_bg() -> f64 {
    0.3
}
fn d_batch() -> u64 {
    256
}
fn d_pos_fraction() -> f64 {
    0.5
}
fn d_lr() -> f64 {
    0.02
}
fn d_momentum() -> f64 {
    0.9
}
fn d_wd() -> f64 {
    0.0005
}
fn d_iterations() -> u64 {
    2000
}
fn d_augment() -> bool {
    true
}
fn d_stride() -> u64 {
    1
}
fn d_pixel_scale() -> f64 {
    // 1 / (255 x 0.226): pixels in [0, 1] divided by the ImageNet standard deviation that
    // torchvision's detection models normalise by. At 1/255 a network trained from scratch
    // learns its few positive anchors far more slowly.
    1.0 / (255.0 * 0.226)
}
fn d_pre_nms() -> u64 {
    6000
}
fn d_nms() -> f64 {
    0.7
}
fn d_min_size() -> f64 {
    1.0
}
fn d_budget() -> u64 {
    3000
}
fn d_checkpoint_every() -> u64 {
    500
}
fn d_progress() -> bool {
    true
}

impl Default for RpnParams {
    fn default() -> Self {
        Self {
            backbone: d_backbone(),
            lrn: None,
            pretrained: None,
            anchor_sizes: d_sizes(),
            aspect_ratios: d_ratios(),
            short_side: d_short(),
            max_side: d_long(),
            fg_iou: d_fg(),
            bg_iou: d_bg(),
            batch_per_image: d_batch(),
            positive_fraction: d_pos_fraction(),
            learning_rate: d_lr(),
            momentum: d_momentum(),
            weight_decay: d_wd(),
            iterations: d_iterations(),
            augment: d_augment(),
            frame_stride: d_stride(),
            pixel_scale: d_pixel_scale(),
            pre_nms_top_n: d_pre_nms(),
            nms_iou: d_nms(),
            min_size: d_min_size(),
            budget_per_frame: d_budget(),
            seed: None,
            checkpoint_dir: None,
            checkpoint_every: d_checkpoint_every(),
            model: None,
            progress: d_progress(),
        }
    }
}

fn invalid(field: String, value: impl std::fmt::Display, expected: &str) -> ConfigError {
    ConfigError::Invalid { field, value: value.to_string(), expected: expected.to_string() }
}

impl RpnParams {
    /// Check ranges; `section` is the dotted path for messages.
    pub fn validate(&self, section: &str) -> Result<(), ConfigError> {
        let f = |k: &str| format!("{section}.{k}");
        if self.anchor_sizes.is_empty() || self.anchor_sizes.iter().any(|s| !(s.is_finite() && *s >= 1.0)) {
            return Err(invalid(
                f("anchor_sizes"),
                format!("{:?}", self.anchor_sizes),
                "a non-empty list of sides >= 1 px",
            ));
        }
        if self.aspect_ratios.is_empty() || self.aspect_ratios.iter().any(|r| !(r.is_finite() && *r > 0.0)) {
            return Err(invalid(
                f("aspect_ratios"),
                format!("{:?}", self.aspect_ratios),
                "a non-empty list of ratios > 0",
            ));
        }
        let spec = self.backbone.spec();
        check::count(&f("short_side"), u64::from(self.short_side), spec.conv1.0 as u64 * 4, 4096)?;
        check::count(&f("max_side"), u64::from(self.max_side), u64::from(self.short_side), 8192)?;
        check::in_range(&f("fg_iou"), self.fg_iou, 0.0, 1.0)?;
        check::in_range(&f("bg_iou"), self.bg_iou, 0.0, self.fg_iou)?;
        check::count(&f("batch_per_image"), self.batch_per_image, 1, 1_000_000)?;
        check::in_range(&f("positive_fraction"), self.positive_fraction, 0.0, 1.0)?;
        check::positive(&f("learning_rate"), self.learning_rate)?;
        if !(0.0..1.0).contains(&self.momentum) {
            return Err(invalid(f("momentum"), self.momentum, "a number in [0, 1)"));
        }
        if !(self.weight_decay >= 0.0 && self.weight_decay.is_finite()) {
            return Err(invalid(f("weight_decay"), self.weight_decay, "a finite number >= 0"));
        }
        check::count(&f("iterations"), self.iterations, 1, 1_000_000_000)?;
        check::count(&f("frame_stride"), self.frame_stride, 1, 1_000_000)?;
        check::positive(&f("pixel_scale"), self.pixel_scale)?;
        check::count(&f("pre_nms_top_n"), self.pre_nms_top_n, 1, 10_000_000)?;
        check::in_range(&f("nms_iou"), self.nms_iou, 0.0, 1.0)?;
        check::in_range(&f("min_size"), self.min_size, 0.0, 1e4)?;
        check::count(&f("budget_per_frame"), self.budget_per_frame, 1, 1_000_000)?;
        check::count(&f("checkpoint_every"), self.checkpoint_every, 1, 1_000_000_000)?;
        if let Some(p) = &self.pretrained {
            let ext = p.extension().and_then(|e| e.to_str()).unwrap_or("");
            if !matches!(ext, "safetensors" | "pt" | "pth") {
                return Err(invalid(f("pretrained"), p.display(), "a .safetensors, .pt or .pth file"));
            }
        }
        Ok(())
    }

    /// Anchors per feature cell.
    pub fn anchors_per_cell(&self) -> usize {
        self.anchor_sizes.len() * self.aspect_ratios.len()
    }

    /// The network input's size `(width, height)` for a `w x h` image and the scale factors
    /// `(sx, sy)` from image to input pixels.
    pub fn input_size(&self, w: u32, h: u32) -> (u32, u32, f32, f32) {
        let (short, long) = (f64::from(w.min(h).max(1)), f64::from(w.max(h).max(1)));
        let mut s = f64::from(self.short_side) / short;
        if long * s > f64::from(self.max_side) {
            s = f64::from(self.max_side) / long;
        }
        let iw = ((f64::from(w) * s).round() as u32).max(1);
        let ih = ((f64::from(h) * s).round() as u32).max(1);
        (iw, ih, iw as f32 / w.max(1) as f32, ih as f32 / h.max(1) as f32)
    }
}

/// The zero-centred anchors of one cell (torchvision's `AnchorGenerator.generate_anchors`):
/// ratio-major, size-minor, `[-w/2, -h/2, w/2, h/2]` rounded, `h/w` = ratio, `w h` = size².
pub fn cell_anchors(sizes: &[f64], ratios: &[f64]) -> Vec<[f32; 4]> {
    let mut out = Vec::new();
    for &r in ratios {
        let hr = r.sqrt();
        let wr = 1.0 / hr;
        for &s in sizes {
            let (ws, hs) = (wr * s, hr * s);
            out.push([
                (-ws / 2.0).round() as f32,
                (-hs / 2.0).round() as f32,
                (ws / 2.0).round() as f32,
                (hs / 2.0).round() as f32,
            ]);
        }
    }
    out
}

/// Every anchor of a `fw x fh` feature map over an `iw x ih` input, cell-major (row, column,
/// then the cell's anchors): the order of the head's flattened outputs.
pub fn anchors(iw: u32, ih: u32, fw: usize, fh: usize, base: &[[f32; 4]]) -> Vec<Box2> {
    let (sx, sy) = ((iw as usize / fw.max(1)) as f32, (ih as usize / fh.max(1)) as f32);
    let mut out = Vec::with_capacity(fw * fh * base.len());
    for y in 0..fh {
        for x in 0..fw {
            let (cx, cy) = (x as f32 * sx, y as f32 * sy);
            for b in base {
                out.push(Box2 { min_x: cx + b[0], min_y: cy + b[1], max_x: cx + b[2], max_y: cy + b[3] });
            }
        }
    }
    out
}

/// Faster R-CNN's regression target of `gt` from `anchor` (unit weights).
pub fn encode(anchor: &Box2, gt: &Box2) -> [f32; 4] {
    let (aw, ah) = (anchor.width(), anchor.height());
    let (ax, ay) = (anchor.min_x + 0.5 * aw, anchor.min_y + 0.5 * ah);
    let (gw, gh) = (gt.width(), gt.height());
    let (gx, gy) = (gt.min_x + 0.5 * gw, gt.min_y + 0.5 * gh);
    [(gx - ax) / aw, (gy - ay) / ah, (gw / aw).ln(), (gh / ah).ln()]
}

/// The box `delta` moves `anchor` to (`dw` and `dh` clipped at [`DELTA_CLIP`]).
pub fn decode(anchor: &Box2, d: [f32; 4]) -> Box2 {
    let (aw, ah) = (anchor.width(), anchor.height());
    let (ax, ay) = (anchor.min_x + 0.5 * aw, anchor.min_y + 0.5 * ah);
    let (cx, cy) = (d[0] * aw + ax, d[1] * ah + ay);
    let (w, h) = (d[2].min(DELTA_CLIP).exp() * aw, d[3].min(DELTA_CLIP).exp() * ah);
    Box2 { min_x: cx - 0.5 * w, min_y: cy - 0.5 * h, max_x: cx + 0.5 * w, max_y: cy + 0.5 * h }
}

/// An anchor's training label.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Label {
    /// Matched to ground-truth box `i`.
    Positive(usize),
    /// Background.
    Negative,
    /// Neither: left out of the loss.
    Ignored,
}

/// Labels of `anchors` against `gts` (torchvision's `Matcher` with low-quality matches): an
/// IoU of at least `fg` positive (matched to its best box), < `bg` negative, between ignored; and every
/// anchor whose IoU with some box equals that box's best IoU (over 0) positive, matched to its
/// own best box.
pub fn assign(anchors: &[Box2], gts: &[Box2], fg: f32, bg: f32) -> Vec<Label> {
    let ious: Vec<Vec<f32>> = gts.iter().map(|gt| anchors.iter().map(|an| an.iou(gt)).collect()).collect();
    let mut best = vec![(0f32, usize::MAX); anchors.len()];
    for (g, row) in ious.iter().enumerate() {
        for (a, &v) in row.iter().enumerate() {
            if v > best[a].0 || best[a].1 == usize::MAX {
                best[a] = (v, g);
            }
        }
    }
    let gt_best: Vec<f32> = ious.iter().map(|row| row.iter().copied().fold(0.0, f32::max)).collect();
    let mut labels: Vec<Label> = best
        .iter()
        .map(|&(v, g)| {
            if g == usize::MAX || v < bg {
                Label::Negative
            } else if v >= fg {
                Label::Positive(g)
            } else {
                Label::Ignored
            }
        })
        .collect();
    for (row, &top) in ious.iter().zip(&gt_best) {
        if top <= 0.0 {
            continue;
        }
        for (a, &v) in row.iter().enumerate() {
            if v == top {
                labels[a] = Label::Positive(best[a].1);
            }
        }
    }
    labels
}

/// The anchors sampled for the loss (torchvision's `BalancedPositiveNegativeSampler`): at most
/// `batch * fraction` positives, negatives filling the rest, each drawn without replacement.
pub fn sample(labels: &[Label], batch: usize, fraction: f64, rng: &mut ChaCha8Rng) -> (Vec<usize>, Vec<usize>) {
    let mut pos: Vec<usize> = (0..labels.len()).filter(|&i| matches!(labels[i], Label::Positive(_))).collect();
    let mut neg: Vec<usize> = (0..labels.len()).filter(|&i| labels[i] == Label::Negative).collect();
    let n_pos = pos.len().min((batch as f64 * fraction) as usize);
    let n_neg = neg.len().min(batch - n_pos);
    pos.shuffle(rng);
    neg.shuffle(rng);
    pos.truncate(n_pos);
    neg.truncate(n_neg);
    (pos, neg)
}

/// The training schedule: for each step, the image and whether it is mirrored. Every epoch
/// visits the images in an order drawn from `seed`'s stream of that epoch.
pub fn schedule(images: usize, iterations: u64, augment: bool, seed: u64) -> Vec<(usize, bool)> {
    let mut out = Vec::with_capacity(iterations as usize);
    let mut epoch = 0u64;
    while (out.len() as u64) < iterations && images > 0 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(epoch);
        let mut order: Vec<usize> = (0..images).collect();
        order.shuffle(&mut rng);
        for i in order {
            if out.len() as u64 >= iterations {
                break;
            }
            let flip = augment && rng.random::<bool>();
            out.push((i, flip));
        }
        epoch += 1;
    }
    out
}

/// The network: AlexNet's conv layers and the RPN head.
#[derive(Module, Debug)]
pub struct RpnNet {
    /// conv1..conv5.
    pub backbone: AlexNetFeatures,
    /// The head's 3x3 convolution (+ ReLU).
    pub conv: Conv2d,
    /// Objectness logits, one channel per anchor.
    pub cls_logits: Conv2d,
    /// Box deltas, four channels per anchor (anchor-major).
    pub bbox_pred: Conv2d,
}

fn normal(rng: &mut ChaCha8Rng, n: usize, std: f32) -> Vec<f32> {
    // Box-Muller: the weights depend on our seeded generator only (not burn's global one).
    (0..n)
        .map(|_| {
            let u1: f32 = rng.random::<f32>().max(f32::MIN_POSITIVE);
            let u2: f32 = rng.random();
            std * (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
        })
        .collect()
}

fn head_conv(rng: &mut ChaCha8Rng, device: &Device, c_in: usize, c_out: usize, k: usize) -> Conv2d {
    let shape = [c_out, c_in, k, k];
    let pad = k / 2;
    Conv2d {
        weight: Param::from_data(TensorData::new(normal(rng, c_out * c_in * k * k, 0.01), shape), device),
        bias: Some(Param::from_data(TensorData::new(vec![0.0f32; c_out], [c_out]), device)),
        stride: [1, 1],
        kernel_size: [k, k],
        dilation: [1, 1],
        groups: 1,
        padding: PaddingConfig2d::Explicit(pad, pad, pad, pad),
    }
}

impl RpnNet {
    /// A fresh network; the weights depend only on `rng`'s state.
    pub fn new(arch: Arch, lrn: Option<bool>, anchors: usize, rng: &mut ChaCha8Rng, device: &Device) -> Self {
        let mut backbone = AlexNetFeatures::new(arch, rng, device);
        if let Some(on) = lrn {
            backbone = backbone.with_lrn(on);
        }
        let c = arch.spec().channels[4];
        Self {
            backbone,
            conv: head_conv(rng, device, c, c, 3),
            cls_logits: head_conv(rng, device, c, anchors, 1),
            bbox_pred: head_conv(rng, device, c, 4 * anchors, 1),
        }
    }

    /// Objectness logits `[n, A, h, w]` and deltas `[n, 4A, h, w]`.
    pub fn forward(&self, x: Tensor<4>) -> (Tensor<4>, Tensor<4>) {
        let f = relu(self.conv.forward(self.backbone.forward(x)));
        (self.cls_logits.forward(f.clone()), self.bbox_pred.forward(f))
    }
}

/// `[1, A, h, w]` logits and `[1, 4A, h, w]` deltas flattened cell-major: `[h w A]` and
/// `[h w A, 4]`, the order of [`anchors`].
fn flatten_head(obj: Tensor<4>, reg: Tensor<4>) -> (Tensor<1>, Tensor<2>) {
    let [n, a, h, w] = obj.dims();
    let obj = obj.permute([0, 2, 3, 1]).reshape([n * h * w * a]);
    let reg: Tensor<5> = reg.reshape([n, a, 4, h, w]);
    let reg = reg.permute([0, 3, 4, 1, 2]).reshape([n * h * w * a, 4]);
    (obj, reg)
}

/// An image as the network's input: resized (bilinear), optionally mirrored, `(pixel - mean)
/// * scale`, `[1, 3, h, w]` values.
pub fn input_values(image: &Rgb8Image, mean: [f32; 3], scale: f32) -> Vec<f32> {
    let (w, h) = (image.width as usize, image.height as usize);
    let mut out = vec![0f32; 3 * w * h];
    for (i, px) in image.data.chunks_exact(3).enumerate() {
        for c in 0..3 {
            out[c * w * h + i] = (f32::from(px[c]) - mean[c]) * scale;
        }
    }
    out
}

/// The image mirrored left to right.
pub fn mirror(image: &Rgb8Image) -> Rgb8Image {
    let mut out = Rgb8Image::new(image.width, image.height);
    for y in 0..image.height {
        for x in 0..image.width {
            out.put(image.width - 1 - x, y, image.get(x, y));
        }
    }
    out
}

/// A training image at the network's input size, with its boxes in input pixels.
#[derive(Debug, Clone)]
pub struct TrainImage {
    /// Resized colour.
    pub image: Rgb8Image,
    /// Ground-truth boxes, input pixels.
    pub boxes: Vec<Box2>,
    /// Where it came from (`scene/frame`).
    pub name: String,
}

/// The training images of `scenes`: every `frame_stride`-th frame with at least one box of
/// at least a pixel, resized to the input size.
pub fn training_images(scenes: &[&Scene], params: &RpnParams) -> Result<Vec<TrainImage>, PluginError> {
    let mut out = Vec::new();
    for s in scenes {
        let Some(gt) = &s.ground_truth else {
            return Err(PluginError::bad_input(
                NAME,
                format!("training scene {} has no ground truth: the RPN learns from its frames' boxes", s.name),
            ));
        };
        for (f, frame) in s.frames.iter().enumerate().step_by(params.frame_stride as usize) {
            let boxes: Vec<Box2> = gt
                .boxes_per_frame
                .get(f)
                .map(|b| b.iter().map(|g| g.bbox).filter(|b| b.width() >= 1.0 && b.height() >= 1.0).collect())
                .unwrap_or_default();
            if boxes.is_empty() {
                continue;
            }
            let color = &frame.load()?.color;
            if color.width == 0 || color.height == 0 {
                continue;
            }
            let (iw, ih, sx, sy) = params.input_size(color.width, color.height);
            let image =
                if (iw, ih) == (color.width, color.height) { color.clone() } else { color.resize_bilinear(iw, ih) };
            let boxes = boxes
                .iter()
                .map(|b| Box2 { min_x: b.min_x * sx, min_y: b.min_y * sy, max_x: b.max_x * sx, max_y: b.max_y * sy })
                .collect();
            out.push(TrainImage { image, boxes, name: format!("{}/{}", s.name, frame.name) });
        }
    }
    if out.is_empty() {
        let names: Vec<&str> = scenes.iter().map(|s| s.name.as_str()).collect();
        return Err(PluginError::bad_input(
            NAME,
            format!(
                "no ground-truth box in the training frames of {} (every {}th frame): nothing to learn objects from",
                if names.is_empty() { "(no scenes)".to_string() } else { names.join(", ") },
                params.frame_stride
            ),
        ));
    }
    Ok(out)
}

/// The per-channel mean of the images' pixels.
pub fn channel_mean(images: &[TrainImage]) -> [f32; 3] {
    let mut sum = [0f64; 3];
    let mut n = 0u64;
    for im in images {
        for px in im.image.data.chunks_exact(3) {
            for c in 0..3 {
                sum[c] += f64::from(px[c]);
            }
            n += 1;
        }
    }
    sum.map(|s| (s / n.max(1) as f64) as f32)
}

/// One training step's figures.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrainStep {
    /// Step number, 1-based.
    pub iteration: u64,
    /// Objectness loss plus box loss, before the step.
    pub loss: f32,
    /// Fraction of the sampled anchors whose objectness sign matched their label.
    pub accuracy: f32,
}

/// What `rpn.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SavedModel {
    /// Always `countertop-rpn-1`.
    pub format: String,
    /// The backbone the weights are for.
    pub backbone: Arch,
    /// LRN as trained.
    pub lrn: Option<bool>,
    /// The anchors the head predicts for.
    pub anchor_sizes: Vec<f64>,
    /// See `anchor_sizes`.
    pub aspect_ratios: Vec<f64>,
    /// The input scaling trained with.
    pub short_side: u32,
    /// See `short_side`.
    pub max_side: u32,
    /// See [`RpnParams::pixel_scale`].
    pub pixel_scale: f64,
    /// The training images' channel mean (f32 values widened).
    pub mean: [f64; 3],
    /// Training images and boxes.
    pub images: usize,
    /// See `images`.
    pub boxes: usize,
    /// The loss curve.
    pub history: Vec<TrainStep>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct CheckpointState {
    fingerprint: String,
    iteration: u64,
    history: Vec<TrainStep>,
}

/// A trained network with what it needs to propose.
#[derive(Debug)]
pub struct Trained {
    /// The network (evaluation device).
    pub net: RpnNet,
    /// Its description.
    pub saved: SavedModel,
}

fn bad(message: impl Into<String>) -> PluginError {
    PluginError::bad_input(NAME, message)
}

fn ext(message: impl Into<String>) -> PluginError {
    PluginError::External { plugin: NAME.to_string(), message: message.into() }
}

/// Train on `images` (at input size) for `params.iterations` steps with `seed`. Logs each
/// step to `ctx` and checkpoints into `checkpoint_dir` (resuming from a matching one there).
pub fn train(
    images: &[TrainImage],
    params: &RpnParams,
    seed: u64,
    ctx: &Context,
    checkpoint_dir: Option<&Path>,
) -> Result<Trained, PluginError> {
    if images.is_empty() {
        return Err(bad("no training images"));
    }
    let device = Device::flex().autodiff();
    let a = params.anchors_per_cell();
    let mut init = ChaCha8Rng::seed_from_u64(seed);
    let mut net = RpnNet::new(params.backbone, params.lrn, a, &mut init, &device);
    let mean = channel_mean(images);
    let mut optim = SgdConfig::new()
        .with_momentum(Some(MomentumConfig::new().with_momentum(params.momentum).with_dampening(0.0)))
        .with_weight_decay((params.weight_decay > 0.0).then(|| WeightDecayConfig::new(params.weight_decay as f32)))
        .init();
    let key = serde_json::json!({
        "params": { "backbone": params.backbone, "lrn": params.lrn, "pretrained": params.pretrained,
            "anchor_sizes": params.anchor_sizes, "aspect_ratios": params.aspect_ratios, "fg_iou": params.fg_iou,
            "bg_iou": params.bg_iou, "batch_per_image": params.batch_per_image,
            "positive_fraction": params.positive_fraction, "learning_rate": params.learning_rate,
            "momentum": params.momentum, "weight_decay": params.weight_decay, "augment": params.augment,
            "pixel_scale": params.pixel_scale },
        "seed": seed,
    })
    .to_string();
    let mut h = Fnv::default();
    h.write(key.as_bytes());
    for b in images.iter().flat_map(|im| &im.boxes) {
        for v in [b.min_x, b.min_y, b.max_x, b.max_y] {
            h.write(&v.to_le_bytes());
        }
    }
    for im in images {
        h.write(&im.image.data);
    }
    let fingerprint = format!("{:016x}", h.finish());
    let mut start = 0u64;
    let mut history = Vec::new();
    if let Some(dir) = checkpoint_dir {
        let (m, o, state) =
            checkpoint::load(dir, net, optim, |s: &CheckpointState| s.fingerprint == fingerprint).map_err(ext)?;
        net = m;
        optim = o;
        if let Some(s) = state {
            start = s.iteration.min(params.iterations);
            history = s.history;
            history.truncate(start as usize);
        }
    }
    for s in &history {
        ctx.log(LogItem::TrainingStep { step: s.iteration, loss: s.loss, accuracy: s.accuracy })?;
    }
    if start == 0
        && let Some(path) = &params.pretrained
    {
        let keep: Vec<String> = param_paths().into_iter().filter(|p| p.starts_with("conv")).collect();
        load_weights_into(&mut net.backbone, path, &keep).map_err(ext)?;
    }
    let plan = schedule(images.len(), params.iterations, params.augment, seed);
    let base = cell_anchors(&params.anchor_sizes, &params.aspect_ratios);
    let mut anchor_cache: HashMap<(u32, u32, usize, usize), Vec<Box2>> = HashMap::new();
    let bar = if params.progress { ProgressBar::new(params.iterations) } else { ProgressBar::hidden() };
    if let Ok(style) = ProgressStyle::with_template("rpn {bar:30} {pos}/{len} {msg} [{elapsed} < {eta}]") {
        bar.set_style(style);
    }
    bar.set_position(start);
    let scale = params.pixel_scale as f32;
    for it in start..params.iterations {
        let (i, flip) = plan[it as usize];
        let im = &images[i];
        let (img, boxes) = if flip {
            let w = im.image.width as f32;
            let b: Vec<Box2> = im
                .boxes
                .iter()
                .map(|b| Box2 { min_x: w - b.max_x, min_y: b.min_y, max_x: w - b.min_x, max_y: b.max_y })
                .collect();
            (Cow::Owned(mirror(&im.image)), Cow::Owned(b))
        } else {
            (Cow::Borrowed(&im.image), Cow::Borrowed(&im.boxes))
        };
        let (iw, ih) = (img.width, img.height);
        let x = Tensor::<4>::from_data(
            TensorData::new(input_values(&img, mean, scale), [1, 3, ih as usize, iw as usize]),
            &device,
        );
        let (obj, reg) = net.forward(x);
        let [_, _, fh, fw] = obj.dims();
        let anchors = anchor_cache.entry((iw, ih, fw, fh)).or_insert_with(|| anchors(iw, ih, fw, fh, &base));
        let labels = assign(anchors, &boxes, params.fg_iou as f32, params.bg_iou as f32);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(1 + it);
        let (pos, neg) = sample(&labels, params.batch_per_image as usize, params.positive_fraction, &mut rng);
        let n_sampled = (pos.len() + neg.len()).max(1);
        let (obj, reg) = flatten_head(obj, reg);
        let sampled: Vec<i64> = pos.iter().chain(&neg).map(|&k| k as i64).collect();
        let targets: Vec<f32> = pos.iter().map(|_| 1.0).chain(neg.iter().map(|_| 0.0)).collect();
        let idx = Tensor::<1, Int>::from_data(TensorData::new(sampled.clone(), [sampled.len()]), &device);
        // The positives lead `sampled`.
        let pidx = &sampled[..pos.len()];
        let logits = obj.select(0, idx);
        let y = Tensor::<1>::from_data(TensorData::new(targets.clone(), [targets.len()]), &device);
        // Binary cross-entropy with logits, stable form: max(x, 0) - x y + log(1 + exp(-|x|)).
        let bce =
            logits.clone().clamp_min(0.0) - logits.clone() * y + logits.clone().abs().neg().exp().add_scalar(1.0).log();
        let mut loss = bce.mean();
        if !pos.is_empty() {
            let t: Vec<f32> = pos
                .iter()
                .flat_map(|&k| match labels[k] {
                    Label::Positive(g) => encode(&anchors[k], &boxes[g]),
                    _ => [0.0; 4],
                })
                .collect();
            let pred = reg.select(0, Tensor::<1, Int>::from_data(TensorData::new(pidx.to_vec(), [pos.len()]), &device));
            let t = Tensor::<2>::from_data(TensorData::new(t, [pos.len(), 4]), &device);
            let d = (pred - t).abs();
            let quad = d.clone().powf_scalar(2.0).mul_scalar(0.5 / SMOOTH_L1_BETA);
            let lin = d.clone().sub_scalar(0.5 * SMOOTH_L1_BETA);
            let l1 = quad.mask_where(d.greater_equal_elem(SMOOTH_L1_BETA), lin);
            loss = loss + l1.sum().div_scalar(n_sampled as f32);
        }
        let logit_values: Vec<f32> = logits.clone().into_data().try_to_vec().unwrap_or_default();
        let correct = logit_values.iter().zip(&targets).filter(|(x, t)| (**x > 0.0) == (**t > 0.5)).count();
        let loss_value: f32 = loss.clone().into_scalar::<f32>();
        if !loss_value.is_finite() {
            bar.abandon();
            return Err(bad(format!(
                "training diverged at step {} (image {}): loss {loss_value} (lower learning_rate, now {})",
                it + 1,
                im.name,
                params.learning_rate
            )));
        }
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(params.learning_rate, net, grads);
        let step =
            TrainStep { iteration: it + 1, loss: loss_value, accuracy: correct as f32 / targets.len().max(1) as f32 };
        history.push(step);
        ctx.log(LogItem::TrainingStep { step: step.iteration, loss: step.loss, accuracy: step.accuracy })?;
        bar.set_message(format!("loss {:.4} acc {:.3}", step.loss, step.accuracy));
        bar.inc(1);
        if let Some(dir) = checkpoint_dir
            && ((it + 1) % params.checkpoint_every == 0 || it + 1 == params.iterations)
        {
            let state =
                CheckpointState { fingerprint: fingerprint.clone(), iteration: it + 1, history: history.clone() };
            checkpoint::save(dir, &net, &optim, &state).map_err(ext)?;
        }
    }
    bar.finish_and_clear();
    let saved = SavedModel {
        format: FORMAT.into(),
        backbone: params.backbone,
        lrn: params.lrn,
        anchor_sizes: params.anchor_sizes.clone(),
        aspect_ratios: params.aspect_ratios.clone(),
        short_side: params.short_side,
        max_side: params.max_side,
        pixel_scale: params.pixel_scale,
        mean: mean.map(f64::from),
        images: images.len(),
        boxes: images.iter().map(|i| i.boxes.len()).sum(),
        history,
    };
    Ok(Trained { net: net.valid(), saved })
}

impl Trained {
    /// Write `rpn.json` and `model.safetensors` into `dir`.
    pub fn save(&self, dir: &Path) -> Result<(), PluginError> {
        let path = dir.join(WEIGHTS_FILE);
        let mut store = SafetensorsStore::from_file(&path).metadata("format", FORMAT).overwrite(true);
        self.net.save_into(&mut store).map_err(|e| ext(format!("cannot write {}: {e}", path.display())))?;
        let json = serde_json::to_string_pretty(&self.saved).map_err(|e| ext(e.to_string()))?;
        let path = dir.join(MODEL_FILE);
        std::fs::write(&path, json).map_err(|e| ext(format!("cannot write {}: {e}", path.display())))
    }

    /// Read a model saved by [`Trained::save`]: `path` is its `rpn.json`, the weights beside
    /// it. Every tensor must be there with the shape the description implies.
    pub fn load(path: &Path) -> Result<Self, PluginError> {
        let fail = |m: String| bad(format!("{}: {m}", path.display()));
        let text = std::fs::read_to_string(path).map_err(|e| fail(format!("cannot read the model ({e})")))?;
        let saved: SavedModel = serde_json::from_str(&text)
            .map_err(|e| fail(format!("not an RPN model (`countertop run` writes one per fold): {e}")))?;
        if saved.format != FORMAT {
            return Err(fail(format!("format is {:?}, expected {FORMAT:?}", saved.format)));
        }
        let as_params = RpnParams {
            backbone: saved.backbone,
            anchor_sizes: saved.anchor_sizes.clone(),
            aspect_ratios: saved.aspect_ratios.clone(),
            short_side: saved.short_side,
            max_side: saved.max_side,
            pixel_scale: saved.pixel_scale,
            ..RpnParams::default()
        };
        as_params.validate("rpn.json").map_err(|e| fail(e.to_string()))?;
        if saved.mean.iter().any(|m| !m.is_finite()) {
            return Err(fail("mean is NaN or infinite".into()));
        }
        let device = Device::flex();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut net = RpnNet::new(saved.backbone, saved.lrn, as_params.anchors_per_cell(), &mut rng, &device);
        let wpath = path.with_file_name(WEIGHTS_FILE);
        if !wpath.exists() {
            return Err(bad(format!("{}: missing (the weights of {})", wpath.display(), path.display())));
        }
        let mut store = SafetensorsStore::from_file(&wpath);
        let result = net.load_from(&mut store).map_err(|e| {
            bad(format!(
                "{}: not the weights of a {} RPN with {} anchors per cell ({e})",
                wpath.display(),
                saved.backbone.name(),
                as_params.anchors_per_cell()
            ))
        })?;
        if !result.errors.is_empty() || !result.missing.is_empty() {
            return Err(bad(format!(
                "{}: not the weights of a {} RPN with {} anchors per cell: {}{}",
                wpath.display(),
                saved.backbone.name(),
                as_params.anchors_per_cell(),
                result.errors.iter().map(|e| e.to_string()).collect::<Vec<_>>().join("; "),
                if result.missing.is_empty() {
                    String::new()
                } else {
                    format!(" missing tensors {:?}", result.missing)
                }
            )));
        }
        Ok(Self { net, saved })
    }

    /// Proposals for one image (frame pixels), best first.
    pub fn propose(&self, image: &Rgb8Image, params: &RpnParams) -> Result<Vec<Proposal2d>, PluginError> {
        let s = &self.saved;
        if image.width == 0 || image.height == 0 {
            return Ok(Vec::new());
        }
        let scaling = RpnParams { short_side: s.short_side, max_side: s.max_side, ..RpnParams::default() };
        let (iw, ih, sx, sy) = scaling.input_size(image.width, image.height);
        let min_side = self.saved.backbone.spec().conv1.0 as u32 * 4;
        if iw.min(ih) < min_side {
            return Err(bad(format!(
                "a {}x{} frame is {iw}x{ih} at the input scale: below the {} backbone's {min_side} pixels",
                image.width,
                image.height,
                s.backbone.name()
            )));
        }
        let resized =
            if (iw, ih) == (image.width, image.height) { image.clone() } else { image.resize_bilinear(iw, ih) };
        let mean = s.mean.map(|v| v as f32);
        let x = Tensor::<4>::from_data(
            TensorData::new(input_values(&resized, mean, s.pixel_scale as f32), [1, 3, ih as usize, iw as usize]),
            &Device::flex(),
        );
        let (obj, reg) = self.net.forward(x);
        let [_, _, fh, fw] = obj.dims();
        let (obj, reg) = flatten_head(obj, reg);
        let logits: Vec<f32> = obj.into_data().try_to_vec().map_err(|e| ext(format!("{e:?}")))?;
        let deltas: Vec<f32> = reg.into_data().try_to_vec().map_err(|e| ext(format!("{e:?}")))?;
        let anchors = anchors(iw, ih, fw, fh, &cell_anchors(&s.anchor_sizes, &s.aspect_ratios));
        let mut order: Vec<usize> = (0..logits.len()).collect();
        order.sort_by(|&a, &b| logits[b].total_cmp(&logits[a]).then(a.cmp(&b)));
        order.truncate(params.pre_nms_top_n as usize);
        let (w, h) = (iw as f32, ih as f32);
        let min = params.min_size as f32;
        let mut boxes = Vec::new();
        let mut scores = Vec::new();
        for k in order {
            let d = [deltas[4 * k], deltas[4 * k + 1], deltas[4 * k + 2], deltas[4 * k + 3]];
            let b = decode(&anchors[k], d);
            let b = Box2 {
                min_x: b.min_x.clamp(0.0, w),
                min_y: b.min_y.clamp(0.0, h),
                max_x: b.max_x.clamp(0.0, w),
                max_y: b.max_y.clamp(0.0, h),
            };
            if b.width() >= min && b.height() >= min && b.width() > 0.0 && b.height() > 0.0 && logits[k].is_finite() {
                boxes.push(b);
                scores.push(logits[k]);
            }
        }
        let keep = nms_indices(&boxes, &scores, params.nms_iou as f32);
        let (fw_img, fh_img) = (image.width as f32, image.height as f32);
        Ok(keep
            .into_iter()
            .take(params.budget_per_frame as usize)
            .filter_map(|k| {
                let b = boxes[k];
                let b = Box2 {
                    min_x: (b.min_x / sx).clamp(0.0, fw_img),
                    min_y: (b.min_y / sy).clamp(0.0, fh_img),
                    max_x: (b.max_x / sx).clamp(0.0, fw_img),
                    max_y: (b.max_y / sy).clamp(0.0, fh_img),
                };
                (b.width() > 0.0 && b.height() > 0.0).then(|| Proposal2d {
                    bbox: b,
                    score: 1.0 / (1.0 + (-scores[k]).exp()),
                    proposal3d: None,
                })
            })
            .collect())
    }
}

/// `kind = "rpn"`: untrained (learned per fold by the runner) or with a `model`.
#[derive(Debug)]
pub struct Rpn {
    params: RpnParams,
    trained: Option<Trained>,
}

impl Rpn {
    /// A generator with checked parameters, reading `params.model` when given.
    pub fn new(section: &str, params: RpnParams) -> Result<Self, ConfigError> {
        params.validate(section)?;
        let trained = match &params.model {
            Some(path) => Some(Trained::load(path).map_err(|e| ConfigError::Invalid {
                field: format!("{section}.model"),
                value: path.display().to_string(),
                expected: format!("an RPN model file ({e})"),
            })?),
            None => None,
        };
        Ok(Self { params, trained })
    }

    /// A generator proposing with `trained`.
    pub fn with_model(params: RpnParams, trained: Trained) -> Self {
        Self { params, trained: Some(trained) }
    }

    /// The trained network, once trained or read.
    pub fn trained(&self) -> Option<&Trained> {
        self.trained.as_ref()
    }
}

impl ProposalGenerator for Rpn {
    fn name(&self) -> &str {
        NAME
    }

    fn uses(&self) -> ProposalUses {
        ProposalUses::FRAMES_ONLY
    }

    fn learned(&self) -> Option<&dyn LearnedProposals> {
        if self.trained.is_none() { Some(self) } else { None }
    }

    fn propose(&self, input: &ProposalInput<'_>, _ctx: &Context) -> Result<ProposalSet, PluginError> {
        let Some(t) = &self.trained else {
            return Err(bad(
                "not trained: give the method `folds` (the run trains one model per fold) or `model = \"rpn.json\"`",
            ));
        };
        ProposalSet::from_frames(input.scene, |image| t.propose(image, &self.params))
    }
}

impl LearnedProposals for Rpn {
    fn train(&self, scenes: &[&Scene], dir: &Path, ctx: &Context) -> Result<toml::Table, PluginError> {
        let images = training_images(scenes, &self.params)?;
        let seed = self.params.seed.map_or(ctx.seed, |s| ctx.mixed(s));
        let ckpt = self.params.checkpoint_dir.clone().or_else(|| ctx.work_dir.map(|d| d.join("checkpoints")));
        let t = train(&images, &self.params, seed, ctx, ckpt.as_deref())?;
        t.save(dir)?;
        let last = t.saved.history.last().map_or(f64::NAN, |s| f64::from(s.loss));
        let mut table = toml::Table::new();
        table.insert("images".into(), (t.saved.images as i64).into());
        table.insert("boxes".into(), (t.saved.boxes as i64).into());
        table.insert("iterations".into(), (self.params.iterations as i64).into());
        table.insert("final_loss".into(), last.into());
        Ok(table)
    }

    fn trained(&self, dir: &Path) -> Result<Box<dyn ProposalGenerator>, PluginError> {
        let t = Trained::load(&dir.join(MODEL_FILE))?;
        Ok(Box::new(Rpn::with_model(self.params.clone(), t)))
    }
}

/// Register `rpn` as a proposal generator.
pub fn register(registry: &mut Registry) {
    registry
        .proposal_generators
        .register(NAME, factory(|s, p: RpnParams| Ok(Box::new(Rpn::new(s, p)?) as Box<dyn ProposalGenerator>)));
}
