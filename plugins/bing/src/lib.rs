//! # BING, objectness by binarised normed gradients
//!
//! Cheng, Zhang, Lin and Torr, "BING: Binarized Normed Gradients for Objectness Estimation at
//! 300fps", CVPR 2014, as its authors' code (`Objectness.cpp`) computes it, float path:
//!
//! 1. **Normed gradients** ([`normed_gradient`]): per pixel, `min(|gx| + |gy|, 255)` where
//!    `gx` is the largest of the three channels' `|I(x+1) - I(x-1)|` (at the first and last
//!    column twice the one-sided difference), `gy` the same down the rows.
//! 2. **Quantised window sizes**: widths and heights `2^min_log2 ..= 2^max_log2` pixels (the
//!    authors' 16 to 512, six each: 36 sizes; base 2). For a window of `w x h` the image is
//!    resized (bilinear) by `8 / w` across and `8 / h` down, so that every 8x8 block of the
//!    resized image's normed gradients is the feature of one window (the 64-d "NG feature").
//!    Windows wider or taller than twice the image are skipped, those larger than the image
//!    shrunk to it, as the authors do.
//! 3. **Stage I**: a linear SVM `w` over the 64-d feature, scored at every position of every
//!    size (an 8x8 correlation); per size, non-maximum suppression in a `(2 nms + 1)^2`
//!    neighbourhood of the resized grid keeps the `per_size` best.
//! 4. **Stage II**: per size `i` a calibration `o = v_i s + t_i` of the stage-I score `s`,
//!    fitted by a one-dimensional linear SVM on the stage-I windows of the training images
//!    (positive: IoU >= 0.5 with a ground-truth box). Sizes without enough training
//!    positives are dropped (the authors keep only the sizes objects come in, so a 16x512
//!    window is never proposed). All windows of all sizes are ranked by `o`.
//!
//! **Training** ([`train`]): for each ground-truth box, windows of the quantised sizes near
//! its own, placed at its corner, with IoU >= 0.5 to it (and their mirror images) are the
//! positives; `negatives_per_image` random boxes with IoU < 0.5 to every ground-truth box are
//! the negatives; their features come from the window cropped and resized to 8x8. Both stages
//! use the dual coordinate descent linear SVM of the `hmp_svm` plugin (L2-regularised,
//! squared hinge: liblinear's `-s 1`; the authors' stage I is liblinear's L1-regularised
//! `-s 5`, which gives a sparser `w`).
//!
//! **Binarised** (`binarised = true`, the paper's section 3.3): proposing scores stage I with
//! [`BinaryFilter`], `w` approximated by `binary_bases` signed binary vectors and the normed
//! gradients cut to their top `gradient_bits` bits, each window's score from ANDs and
//! popcounts of 64-bit masks ([`stage1_binarised`]). Training and stage II stay float; the
//! float path is the reference.
//!
//! The generator is learned: in an experiment, `countertop run` trains one per fold on the
//! fold's training scenes (`folds` in the method's table) and proposes on its test scenes with
//! it; `model = "bing.json"` proposes with a model trained before ([`Model::save`]).

use countertop_core::{Box2, Proposal2d, Rgb8Image, Scene};
use countertop_plugin_hmp_svm::svm::{DcdOptions, Loss, dcd};
use countertop_traits::{
    ConfigError, Context, LearnedProposals, PluginError, ProposalGenerator, ProposalInput, ProposalSet, ProposalUses,
    Registry, check, factory,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// The side of the feature window (BING's `_W`).
pub const WINDOW: usize = 8;
/// The feature's length.
pub const DIM: usize = WINDOW * WINDOW;
/// The model file's name in a trained model's folder.
pub const MODEL_FILE: &str = "bing.json";
const FORMAT: &str = "countertop-bing-1";

/// Parameters of `kind = "bing"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BingParams {
    /// The smallest window side is `2^min_log2` pixels (the authors': 4, 16 px).
    #[serde(default = "d_min_log2")]
    pub min_log2: u32,
    /// The largest is `2^max_log2` (the authors': 9, 512 px).
    #[serde(default = "d_max_log2")]
    pub max_log2: u32,
    /// Non-maximum suppression radius in the resized grid (the authors' `NSS`, 2).
    #[serde(default = "d_nms")]
    pub nms_radius: u32,
    /// Windows kept per size after suppression (the authors' 130).
    #[serde(default = "d_per_size")]
    pub per_size: u64,
    /// At most this many boxes per frame, best first.
    #[serde(default = "d_budget")]
    pub budget_per_frame: u64,
    /// Training: random negatives per image (the authors' 100).
    #[serde(default = "d_negatives")]
    pub negatives_per_image: u64,
    /// Training: every `frame_stride`-th frame of each training scene is a training image.
    #[serde(default = "d_stride")]
    pub frame_stride: u64,
    /// Training: stage I's SVM cost (the authors' 10).
    #[serde(default = "d_c1")]
    pub c_stage1: f64,
    /// Training: stage II's SVM cost (the authors' 100).
    #[serde(default = "d_c2")]
    pub c_stage2: f64,
    /// Training: a size is calibrated (and proposed) when at least this many of its stage-I
    /// windows on the training images are positives.
    #[serde(default = "d_min_positives")]
    pub min_size_positives: u64,
    /// A model trained before (`bing.json`): propose with it instead of training per fold.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<PathBuf>,
    /// Propose with the paper's binarised approximation (section 3.3): stage I's `w` as
    /// `binary_bases` signed binary vectors, the normed gradients as their top
    /// `gradient_bits` bits, scores by AND and popcount. Off: the float path (the reference).
    #[serde(default)]
    pub binarised: bool,
    /// The binarised path's `N_w` (the authors' 2).
    #[serde(default = "d_bases")]
    pub binary_bases: u32,
    /// The binarised path's `N_g` (the authors' 4).
    #[serde(default = "d_gradient_bits")]
    pub gradient_bits: u32,
}

fn d_min_log2() -> u32 {
    4
}
fn d_max_log2() -> u32 {
    9
}
fn d_nms() -> u32 {
    2
}
fn d_per_size() -> u64 {
    130
}
fn d_budget() -> u64 {
    3000
}
fn d_negatives() -> u64 {
    100
}
fn d_stride() -> u64 {
    5
}
fn d_c1() -> f64 {
    10.0
}
fn d_c2() -> f64 {
    100.0
}
fn d_min_positives() -> u64 {
    10
}
fn d_bases() -> u32 {
    2
}
fn d_gradient_bits() -> u32 {
    4
}

impl Default for BingParams {
    fn default() -> Self {
        Self {
            min_log2: d_min_log2(),
            max_log2: d_max_log2(),
            nms_radius: d_nms(),
            per_size: d_per_size(),
            budget_per_frame: d_budget(),
            negatives_per_image: d_negatives(),
            frame_stride: d_stride(),
            c_stage1: d_c1(),
            c_stage2: d_c2(),
            min_size_positives: d_min_positives(),
            model: None,
            binarised: false,
            binary_bases: d_bases(),
            gradient_bits: d_gradient_bits(),
        }
    }
}

impl BingParams {
    /// Check ranges; `section` is the dotted path for messages.
    pub fn validate(&self, section: &str) -> Result<(), ConfigError> {
        check::count(&format!("{section}.min_log2"), u64::from(self.min_log2), 3, 12)?;
        check::count(&format!("{section}.max_log2"), u64::from(self.max_log2), u64::from(self.min_log2), 12)?;
        check::count(&format!("{section}.nms_radius"), u64::from(self.nms_radius), 0, 64)?;
        check::count(&format!("{section}.per_size"), self.per_size, 1, 1_000_000)?;
        check::count(&format!("{section}.budget_per_frame"), self.budget_per_frame, 1, 1_000_000)?;
        check::count(&format!("{section}.negatives_per_image"), self.negatives_per_image, 1, 100_000)?;
        check::count(&format!("{section}.frame_stride"), self.frame_stride, 1, 1_000_000)?;
        check::in_range(&format!("{section}.c_stage1"), self.c_stage1, 1e-6, 1e6)?;
        check::in_range(&format!("{section}.c_stage2"), self.c_stage2, 1e-6, 1e6)?;
        check::count(&format!("{section}.min_size_positives"), self.min_size_positives, 1, 1_000_000)?;
        check::count(&format!("{section}.binary_bases"), u64::from(self.binary_bases), 1, 64)?;
        check::count(&format!("{section}.gradient_bits"), u64::from(self.gradient_bits), 1, 8)?;
        Ok(())
    }

    /// The quantised sizes `(width, height)` in pixels, widths varying fastest.
    pub fn sizes(&self) -> Vec<(u32, u32)> {
        let sides: Vec<u32> = (self.min_log2..=self.max_log2).map(|k| 1u32 << k).collect();
        sides.iter().flat_map(|&h| sides.iter().map(move |&w| (w, h))).collect()
    }
}

/// The largest of the channels' absolute differences (BING's `bgrMaxDist`).
fn max_dist(a: [u8; 3], b: [u8; 3]) -> u32 {
    (0..3).map(|k| u32::from(a[k].abs_diff(b[k]))).max().unwrap_or(0)
}

/// BING's normed gradient map of an image (`gradientRGB` and `gradientXY`): row-major
/// `min(|gx| + |gy|, 255)` per pixel. An image narrower or lower than 2 pixels has no
/// gradient across that side (zeros).
pub fn normed_gradient(image: &Rgb8Image) -> Vec<u8> {
    let (w, h) = (image.width as usize, image.height as usize);
    let px = |x: usize, y: usize| image.get(x as u32, y as u32);
    let mut out = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let gx = if w < 2 {
                0
            } else if x == 0 {
                2 * max_dist(px(1, y), px(0, y))
            } else if x == w - 1 {
                2 * max_dist(px(w - 1, y), px(w - 2, y))
            } else {
                max_dist(px(x - 1, y), px(x + 1, y))
            };
            let gy = if h < 2 {
                0
            } else if y == 0 {
                2 * max_dist(px(x, 1), px(x, 0))
            } else if y == h - 1 {
                2 * max_dist(px(x, h - 1), px(x, h - 2))
            } else {
                max_dist(px(x, y - 1), px(x, y + 1))
            };
            out[y * w + x] = (gx + gy).min(255) as u8;
        }
    }
    out
}

/// The 64-d NG feature of `bbox` (clipped to the image): the window cropped, resized to 8x8
/// (bilinear) and its normed gradients, row-major and scaled to `[0, 1]` (the authors' `getFeature`).
/// `None` for a box outside the image.
pub fn window_feature(image: &Rgb8Image, bbox: &Box2) -> Option<[f32; DIM]> {
    let crop = countertop_traits::crop(image, bbox)?;
    let small = crop.resize_bilinear(WINDOW as u32, WINDOW as u32);
    let g = normed_gradient(&small);
    let mut f = [0f32; DIM];
    for (o, &v) in f.iter_mut().zip(&g) {
        *o = f32::from(v) / 255.0;
    }
    Some(f)
}

/// The feature of the window's mirror image (columns reversed).
fn mirrored(f: &[f32; DIM]) -> [f32; DIM] {
    let mut m = [0f32; DIM];
    for y in 0..WINDOW {
        for x in 0..WINDOW {
            m[y * WINDOW + x] = f[y * WINDOW + WINDOW - 1 - x];
        }
    }
    m
}

/// One quantised size's calibration (stage II).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SizeCalibration {
    /// Window width, pixels.
    pub width: u32,
    /// Window height, pixels.
    pub height: u32,
    /// `o = v s + t`.
    pub v: f32,
    /// See `v`.
    pub t: f32,
}

/// A trained BING model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Model {
    /// Always `countertop-bing-1`.
    pub format: String,
    /// Stage I's weights over the 8x8 feature (row-major, features in `[0, 1]`).
    pub stage1: Vec<f32>,
    /// Stage II: the sizes proposed and their calibrations.
    pub sizes: Vec<SizeCalibration>,
    /// What it was trained on.
    pub training: TrainingSummary,
}

/// What a model was trained on.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainingSummary {
    /// Training images.
    pub images: usize,
    /// Ground-truth boxes in them.
    pub boxes: usize,
    /// Stage I's positive and negative windows.
    pub positives: usize,
    /// See `positives`.
    pub negatives: usize,
    /// The sizes stage II saw enough positives of (of those configured).
    pub sizes_kept: usize,
}

impl Model {
    /// Write `bing.json` into `dir`.
    pub fn save(&self, dir: &Path) -> Result<PathBuf, PluginError> {
        let path = dir.join(MODEL_FILE);
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| PluginError::bad_input("bing", format!("cannot encode the model: {e}")))?;
        std::fs::write(&path, text).map_err(|e| PluginError::bad_input("bing", format!("{}: {e}", path.display())))?;
        Ok(path)
    }

    /// Read a model file, checked: its format, 64 stage-I weights, at least one size, every
    /// number finite.
    pub fn load(path: &Path) -> Result<Self, PluginError> {
        let bad = |m: String| PluginError::bad_input("bing", format!("{}: {m}", path.display()));
        let text = std::fs::read_to_string(path).map_err(|e| bad(format!("cannot read the model ({e})")))?;
        let m: Model = serde_json::from_str(&text)
            .map_err(|e| bad(format!("not a BING model (`countertop run` writes one per fold): {e}")))?;
        if m.format != FORMAT {
            return Err(bad(format!("format is {:?}, expected {FORMAT:?}", m.format)));
        }
        if m.stage1.len() != DIM {
            return Err(bad(format!("stage1 has {} weights, expected {DIM} (8x8)", m.stage1.len())));
        }
        if m.sizes.is_empty() {
            return Err(bad("sizes is empty: the model proposes no window size".into()));
        }
        let finite =
            m.stage1.iter().all(|v| v.is_finite()) && m.sizes.iter().all(|s| s.v.is_finite() && s.t.is_finite());
        if !finite {
            return Err(bad("a weight is NaN or infinite".into()));
        }
        if let Some(s) = m.sizes.iter().find(|s| s.width < WINDOW as u32 || s.height < WINDOW as u32) {
            return Err(bad(format!("size {}x{} is below the {WINDOW}x{WINDOW} feature window", s.width, s.height)));
        }
        Ok(m)
    }
}

/// A stage-I window: its box and score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scored {
    /// The box in the image.
    pub bbox: Box2,
    /// `w . feature`.
    pub score: f32,
}

/// The paper's binarised stage-I filter (Cheng et al. 2014, section 3.3, Algorithm 1): `w`
/// approximated by `sum_j beta_j a_j` with `a_j` in `{-1, 1}^64`, each `a_j` the sign of what
/// the earlier ones leave and `beta_j = <a_j, residual> / 64`. Bit `8 dy + dx` of a mask is
/// the filter's row `dy`, column `dx`.
#[derive(Debug, Clone, PartialEq)]
pub struct BinaryFilter {
    /// `(a_j+, beta_j)`: the positions where `a_j` is +1, and its weight.
    pub bases: Vec<(u64, f32)>,
    /// The normed gradients' top bits used (`N_g`).
    pub gradient_bits: u32,
}

impl BinaryFilter {
    /// Approximate `w` (64 weights) by `bases` binary vectors.
    pub fn new(w: &[f32], bases: u32, gradient_bits: u32) -> Self {
        let mut residual: Vec<f32> = w.to_vec();
        let mut out = Vec::new();
        for _ in 0..bases {
            let mut mask = 0u64;
            let mut dot = 0f32;
            for (i, &r) in residual.iter().enumerate().take(DIM) {
                if r >= 0.0 {
                    mask |= 1 << i;
                    dot += r;
                } else {
                    dot -= r;
                }
            }
            let beta = dot / DIM as f32;
            for (i, r) in residual.iter_mut().enumerate().take(DIM) {
                *r -= if mask >> i & 1 == 1 { beta } else { -beta };
            }
            out.push((mask, beta));
        }
        Self { bases: out, gradient_bits: gradient_bits.clamp(1, 8) }
    }

    /// The approximated filter `sum_j beta_j a_j`.
    pub fn approximation(&self) -> [f32; DIM] {
        let mut w = [0f32; DIM];
        for &(mask, beta) in &self.bases {
            for (i, v) in w.iter_mut().enumerate() {
                *v += if mask >> i & 1 == 1 { beta } else { -beta };
            }
        }
        w
    }

    /// A normed gradient value as the binarised path sees it: its top `gradient_bits` bits.
    pub fn truncate(&self, g: u8) -> u8 {
        let drop = 8 - self.gradient_bits;
        (g >> drop) << drop
    }
}

/// How stage I scores a window.
enum Filter<'a> {
    Float(&'a [f32]),
    Binary(&'a BinaryFilter),
}

/// Stage I for one window size: every position scored, suppressed, the `per_size` best,
/// best first. Empty when the size is more than twice the image on either side.
pub fn stage1(image: &Rgb8Image, w: &[f32], width: u32, height: u32, nms_radius: u32, per_size: usize) -> Vec<Scored> {
    stage1_with(image, &Filter::Float(w), width, height, nms_radius, per_size)
}

/// [`stage1`] with the binarised filter: each window's score is
/// `sum_j beta_j sum_k 2^(7-k) (2 |a_j+ AND b_k| - |b_k|) / 255` over the top `N_g` bit planes
/// `b_k` of its 8x8 normed gradients (64-bit masks, popcounts): `<w~, g~> / 255` for the
/// approximated filter `w~` and the truncated gradients `g~`, on the float path's scale.
pub fn stage1_binarised(
    image: &Rgb8Image,
    filter: &BinaryFilter,
    width: u32,
    height: u32,
    nms_radius: u32,
    per_size: usize,
) -> Vec<Scored> {
    stage1_with(image, &Filter::Binary(filter), width, height, nms_radius, per_size)
}

/// Scores of every 8x8 window of a `rw x rh` normed-gradient map, by the float filter.
fn float_scores(g8: &[u8], rw: usize, rh: usize, w: &[f32]) -> Vec<f32> {
    let g: Vec<f32> = g8.iter().map(|&v| f32::from(v) / 255.0).collect();
    let (sw, sh) = (rw - WINDOW + 1, rh - WINDOW + 1);
    let mut scores = vec![0f32; sw * sh];
    for y in 0..sh {
        for dy in 0..WINDOW {
            let row = &g[(y + dy) * rw..(y + dy + 1) * rw];
            let wr = &w[dy * WINDOW..(dy + 1) * WINDOW];
            let out = &mut scores[y * sw..(y + 1) * sw];
            for (x, o) in out.iter_mut().enumerate() {
                let r = &row[x..x + WINDOW];
                *o += r.iter().zip(wr).map(|(a, b)| a * b).sum::<f32>();
            }
        }
    }
    scores
}

/// The same by the binarised filter: per bit plane, each pixel's 8-pixel row run as a byte
/// (bit `dx` = pixel `x + dx`), eight of them stacked into a window's 64-bit mask.
fn binary_scores(g8: &[u8], rw: usize, rh: usize, f: &BinaryFilter) -> Vec<f32> {
    let (sw, sh) = (rw - WINDOW + 1, rh - WINDOW + 1);
    let mut scores = vec![0f32; sw * sh];
    let mut runs = vec![0u8; sw * rh];
    for k in 0..f.gradient_bits {
        let bit = 7 - k;
        for y in 0..rh {
            let row = &g8[y * rw..(y + 1) * rw];
            for x in 0..sw {
                let mut r = 0u8;
                for dx in 0..WINDOW {
                    r |= ((row[x + dx] >> bit) & 1) << dx;
                }
                runs[y * sw + x] = r;
            }
        }
        let scale = f32::from(1u8 << bit) / 255.0;
        for y in 0..sh {
            for x in 0..sw {
                let mut b = 0u64;
                for dy in 0..WINDOW {
                    b |= u64::from(runs[(y + dy) * sw + x]) << (8 * dy);
                }
                let nb = b.count_ones() as f32;
                let s: f32 = f.bases.iter().map(|&(a, beta)| beta * (2.0 * (a & b).count_ones() as f32 - nb)).sum();
                scores[y * sw + x] += scale * s;
            }
        }
    }
    scores
}

fn stage1_with(
    image: &Rgb8Image,
    filter: &Filter<'_>,
    width: u32,
    height: u32,
    nms_radius: u32,
    per_size: usize,
) -> Vec<Scored> {
    let (iw, ih) = (image.width, image.height);
    if iw == 0 || ih == 0 || width > 2 * iw || height > 2 * ih {
        return Vec::new();
    }
    let (width, height) = (width.min(iw), height.min(ih));
    let rw = ((WINDOW as f64 * f64::from(iw) / f64::from(width)).round() as u32).max(WINDOW as u32);
    let rh = ((WINDOW as f64 * f64::from(ih) / f64::from(height)).round() as u32).max(WINDOW as u32);
    let resized = image.resize_bilinear(rw, rh);
    let g8 = normed_gradient(&resized);
    let (rw, rh) = (rw as usize, rh as usize);
    let (sw, sh) = (rw - WINDOW + 1, rh - WINDOW + 1);
    let scores = match filter {
        Filter::Float(w) => float_scores(&g8, rw, rh, w),
        Filter::Binary(f) => binary_scores(&g8, rw, rh, f),
    };
    let mut order: Vec<u32> = (0..scores.len() as u32).collect();
    order.sort_by(|&a, &b| scores[b as usize].total_cmp(&scores[a as usize]).then(a.cmp(&b)));
    let mut suppressed = vec![false; scores.len()];
    let (ratio_x, ratio_y) = (f64::from(width) / WINDOW as f64, f64::from(height) / WINDOW as f64);
    let r = nms_radius as usize;
    let mut out = Vec::new();
    for k in order {
        if out.len() >= per_size {
            break;
        }
        let k = k as usize;
        if suppressed[k] {
            continue;
        }
        let (x, y) = (k % sw, k / sw);
        for yy in y.saturating_sub(r)..(y + r + 1).min(sh) {
            for xx in x.saturating_sub(r)..(x + r + 1).min(sw) {
                suppressed[yy * sw + xx] = true;
            }
        }
        let x0 = (x as f64 * ratio_x).round() as f32;
        let y0 = (y as f64 * ratio_y).round() as f32;
        let b = Box2::new(x0, y0, (x0 + width as f32).min(iw as f32), (y0 + height as f32).min(ih as f32));
        if b.width() > 0.0 && b.height() > 0.0 {
            out.push(Scored { bbox: b, score: scores[k] });
        }
    }
    out
}

/// BING's proposals for one image with a trained model: every calibrated size's stage-I
/// windows ranked by `v s + t`, exact duplicates dropped, at most `budget`.
pub fn propose_image(image: &Rgb8Image, model: &Model, params: &BingParams) -> Vec<Proposal2d> {
    let binary = params.binarised.then(|| BinaryFilter::new(&model.stage1, params.binary_bases, params.gradient_bits));
    let filter = match &binary {
        Some(b) => Filter::Binary(b),
        None => Filter::Float(&model.stage1),
    };
    let mut all: Vec<(f32, Box2)> = model
        .sizes
        .par_iter()
        .flat_map_iter(|s| {
            stage1_with(image, &filter, s.width, s.height, params.nms_radius, params.per_size as usize)
                .into_iter()
                .map(move |w| (s.v * w.score + s.t, w.bbox))
        })
        .collect();
    all.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut seen = HashSet::new();
    let mut out = Vec::new();
    for (score, bbox) in all {
        if out.len() as u64 >= params.budget_per_frame {
            break;
        }
        if seen.insert([bbox.min_x.to_bits(), bbox.min_y.to_bits(), bbox.max_x.to_bits(), bbox.max_y.to_bits()]) {
            out.push(Proposal2d { bbox, score, proposal3d: None });
        }
    }
    out
}

/// A training image: its colour and its ground-truth boxes.
struct TrainImage {
    color: Rgb8Image,
    boxes: Vec<Box2>,
}

fn max_iou(b: &Box2, gts: &[Box2]) -> f32 {
    gts.iter().map(|g| g.iou(b)).fold(0.0, f32::max)
}

/// The windows of quantised sizes near `gt`'s own, at its corner, with IoU >= 0.5 to it
/// (the authors' `gtBndBoxSampling`), as (size index, box).
fn sampled_windows(gt: &Box2, params: &BingParams) -> Vec<(usize, Box2)> {
    let (lo, hi) = (params.min_log2 as i64, params.max_log2 as i64);
    let n = (hi - lo + 1) as usize;
    let (wv, hv) = (f64::from(gt.width()).max(1.0).log2(), f64::from(gt.height()).max(1.0).log2());
    let range = |v: f64| ((v - 0.5) as i64).max(lo)..=((v + 1.5) as i64).min(hi);
    let mut out = Vec::new();
    for hk in range(hv) {
        for wk in range(wv) {
            let (w, h) = ((1u32 << wk) as f32, (1u32 << hk) as f32);
            let b = Box2::new(gt.min_x, gt.min_y, gt.min_x + w, gt.min_y + h);
            if b.iou(gt) >= 0.5 {
                out.push(((hk - lo) as usize * n + (wk - lo) as usize, b));
            }
        }
    }
    out
}

fn svm_1d(x: &[f32], y: &[f64], c: f64, seed: u64) -> (f32, f32) {
    let opts = DcdOptions { c, loss: Loss::SquaredHinge, tolerance: 1e-3, max_iterations: 1000, seed };
    let (m, _) = dcd(x, 1, y, &opts);
    (m.w[0] as f32, m.b as f32)
}

/// Train a model on boxed scenes (every `frame_stride`-th frame of each; frames without boxes
/// count as images with no object). Deterministic for a seed.
pub fn train(scenes: &[&Scene], params: &BingParams, seed: u64) -> Result<Model, PluginError> {
    let mut images = Vec::new();
    for s in scenes {
        let Some(gt) = &s.ground_truth else {
            return Err(PluginError::bad_input(
                "bing",
                format!("training scene {} has no ground truth: BING learns from its frames' boxes", s.name),
            ));
        };
        for (f, frame) in s.frames.iter().enumerate().step_by(params.frame_stride as usize) {
            let boxes: Vec<Box2> = gt
                .boxes_per_frame
                .get(f)
                .map(|b| b.iter().map(|g| g.bbox).filter(|b| b.width() >= 1.0 && b.height() >= 1.0).collect())
                .unwrap_or_default();
            images.push(TrainImage { color: frame.load()?.color.clone(), boxes });
        }
    }
    let n_boxes: usize = images.iter().map(|i| i.boxes.len()).sum();
    if n_boxes == 0 {
        let names: Vec<&str> = scenes.iter().map(|s| s.name.as_str()).collect();
        return Err(PluginError::bad_input(
            "bing",
            format!(
                "no ground-truth box in the training frames of {} (every {}th frame): nothing to learn objects from",
                if names.is_empty() { "(no scenes)".to_string() } else { names.join(", ") },
                params.frame_stride
            ),
        ));
    }
    let sizes = params.sizes();
    // Stage I: positives at the quantised sizes near each box, random negatives.
    let per_image: Vec<(Vec<[f32; DIM]>, Vec<[f32; DIM]>)> = images
        .par_iter()
        .enumerate()
        .map(|(i, im)| {
            let mut pos = Vec::new();
            for gt in &im.boxes {
                for (_, b) in sampled_windows(gt, params) {
                    if let Some(f) = window_feature(&im.color, &b) {
                        pos.push(mirrored(&f));
                        pos.push(f);
                    }
                }
            }
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            let (w, h) = (im.color.width, im.color.height);
            let mut neg = Vec::new();
            // An empty frame has no windows (and no range to draw them from).
            let draws = if w == 0 || h == 0 { 0 } else { params.negatives_per_image };
            for _ in 0..draws {
                let (x1, x2) = (rng.random_range(0..w), rng.random_range(0..w));
                let (y1, y2) = (rng.random_range(0..h), rng.random_range(0..h));
                let b = Box2::from_pixel_range(x1.min(x2), y1.min(y2), x1.max(x2), y1.max(y2));
                if max_iou(&b, &im.boxes) < 0.5
                    && let Some(f) = window_feature(&im.color, &b)
                {
                    neg.push(f);
                }
            }
            (pos, neg)
        })
        .collect();
    let (mut x, mut y) = (Vec::new(), Vec::new());
    let (mut positives, mut negatives) = (0, 0);
    for (pos, neg) in &per_image {
        for f in pos {
            x.extend_from_slice(f);
            y.push(1.0);
            positives += 1;
        }
        for f in neg {
            x.extend_from_slice(f);
            y.push(-1.0);
            negatives += 1;
        }
    }
    if positives == 0 || negatives == 0 {
        return Err(PluginError::bad_input(
            "bing",
            format!(
                "stage I has {positives} positive and {negatives} negative windows: the boxes are below {} px or cover the frames",
                1 << params.min_log2
            ),
        ));
    }
    let opts = DcdOptions { c: params.c_stage1, loss: Loss::SquaredHinge, tolerance: 1e-3, max_iterations: 1000, seed };
    let (m, _) = dcd(&x, DIM, &y, &opts);
    let w: Vec<f32> = m.w.iter().map(|&v| v as f32).collect();
    if w.iter().any(|v| !v.is_finite()) {
        return Err(PluginError::bad_input("bing", "stage I's SVM gave a NaN or infinite weight"));
    }
    // Stage II: per size, the stage-I windows of the training images labelled by IoU >= 0.5.
    let per_size: Vec<Option<SizeCalibration>> = sizes
        .par_iter()
        .enumerate()
        .map(|(k, &(sw, sh))| {
            let (mut xs, mut ys) = (Vec::new(), Vec::new());
            for im in &images {
                for s in stage1(&im.color, &w, sw, sh, params.nms_radius, params.per_size as usize) {
                    xs.push(s.score);
                    ys.push(if max_iou(&s.bbox, &im.boxes) >= 0.5 { 1.0 } else { -1.0 });
                }
            }
            let pos = ys.iter().filter(|&&v| v > 0.0).count();
            if (pos as u64) < params.min_size_positives || pos == ys.len() {
                return None;
            }
            let (v, t) = svm_1d(&xs, &ys, params.c_stage2, seed ^ k as u64);
            (v.is_finite() && t.is_finite()).then_some(SizeCalibration { width: sw, height: sh, v, t })
        })
        .collect();
    let kept: Vec<SizeCalibration> = per_size.into_iter().flatten().collect();
    if kept.is_empty() {
        return Err(PluginError::bad_input(
            "bing",
            format!(
                "no window size has {} stage-I positives on the {} training images: too few boxes, or min_size_positives too high",
                params.min_size_positives,
                images.len()
            ),
        ));
    }
    Ok(Model {
        format: FORMAT.into(),
        stage1: w,
        training: TrainingSummary {
            images: images.len(),
            boxes: n_boxes,
            positives,
            negatives,
            sizes_kept: kept.len(),
        },
        sizes: kept,
    })
}

/// `kind = "bing"`: untrained (learned per fold by the runner) or with a `model`.
#[derive(Debug, Clone)]
pub struct Bing {
    params: BingParams,
    model: Option<Model>,
}

impl Bing {
    /// A generator with checked parameters (`section` names them in errors), reading
    /// `params.model` when given.
    pub fn new(section: &str, params: BingParams) -> Result<Self, ConfigError> {
        params.validate(section)?;
        let model = match &params.model {
            Some(path) => Some(Model::load(path).map_err(|e| ConfigError::Invalid {
                field: format!("{section}.model"),
                value: path.display().to_string(),
                expected: format!("a BING model file ({e})"),
            })?),
            None => None,
        };
        Ok(Self { params, model })
    }

    /// A generator proposing with `model`.
    pub fn with_model(params: BingParams, model: Model) -> Self {
        Self { params, model: Some(model) }
    }

    /// The model, once trained or read.
    pub fn model(&self) -> Option<&Model> {
        self.model.as_ref()
    }
}

impl ProposalGenerator for Bing {
    fn name(&self) -> &str {
        "bing"
    }

    fn uses(&self) -> ProposalUses {
        ProposalUses::FRAMES_ONLY
    }

    fn learned(&self) -> Option<&dyn LearnedProposals> {
        if self.model.is_none() { Some(self) } else { None }
    }

    fn propose(&self, input: &ProposalInput<'_>, _ctx: &Context) -> Result<ProposalSet, PluginError> {
        let Some(model) = &self.model else {
            return Err(PluginError::bad_input(
                "bing",
                "not trained: give the method `folds` (the run trains one model per fold) or `model = \"bing.json\"`",
            ));
        };
        ProposalSet::from_frames(input.scene, |image| Ok(propose_image(image, model, &self.params)))
    }
}

impl LearnedProposals for Bing {
    fn train(&self, scenes: &[&Scene], dir: &Path, ctx: &Context) -> Result<toml::Table, PluginError> {
        let model = train(scenes, &self.params, ctx.seed)?;
        model.save(dir)?;
        toml::Table::try_from(&model.training).map_err(|e| PluginError::bad_input("bing", e.to_string()))
    }

    fn trained(&self, dir: &Path) -> Result<Box<dyn ProposalGenerator>, PluginError> {
        let model = Model::load(&dir.join(MODEL_FILE))?;
        Ok(Box::new(Bing::with_model(self.params.clone(), model)))
    }
}

/// Register `bing` as a proposal generator.
pub fn register(registry: &mut Registry) {
    registry
        .proposal_generators
        .register("bing", factory(|s, p: BingParams| Ok(Box::new(Bing::new(s, p)?) as Box<dyn ProposalGenerator>)));
}
