//! Average precision: PASCAL VOC (2007 11-point, 2010+ area) and COCO (101-point at one IoU).
//!
//! # Matching
//!
//! Per class, detections are taken in order of decreasing score (ties keep input order).
//!
//! * [`ApMethod::Voc11`] and [`ApMethod::Area`] match as the VOC devkit and py-faster-rcnn's
//!   `voc_eval` do: a detection's candidate is the ground-truth box of its frame and class with
//!   the **highest IoU among all of them, claimed or not**. If that IoU is `>= threshold`: a
//!   `difficult` candidate makes the detection neither true nor false positive; an unclaimed one
//!   is claimed (true positive); an already claimed one makes it a false positive (a duplicate).
//!   Otherwise it is a false positive. (py-faster-rcnn tests `ovmax > 0.5`, the MATLAB devkit
//!   `ovmax >= 0.5`; we follow the devkit; the two differ only at an IoU of exactly 0.5.)
//! * [`ApMethod::Coco101`] matches as pycocotools' `evaluateImg` does: the candidate is the
//!   **unclaimed** box of highest IoU `>= threshold`, non-difficult boxes first (a difficult box
//!   plays the part of COCO's "ignore" flag: a detection matched to it is dropped, and difficult
//!   boxes do not count towards recall).
//!
//! The two rules differ only when two ground-truth boxes of one class overlap the same
//! detection by at least the threshold; each method uses the rule of its reference tool, so
//! the numbers agree with the tools (see `tests/reference.rs`).
//!
//! # Interpolation
//!
//! With `tp`, `fp` the cumulative counts down the ranked list and `npos` the number of
//! non-difficult ground-truth boxes: recall `tp / npos`, precision `tp / max(tp + fp, eps)`.
//!
//! * `voc11` (VOC2007): the mean over `t = 0, 0.1, ..., 1` of the largest precision at recall
//!   `>= t` (0 where there is none).
//! * `area` (VOC2010+): the area under the monotone envelope of the precision-recall curve,
//!   `sum (r[i+1] - r[i]) * p_env[i+1]` with the curve padded by `(0, 0)` and `(1, 0)`.
//! * `coco101`: the mean over `r = 0, 0.01, ..., 1` of the monotone envelope of the precision
//!   at the first rank whose recall is `>= r` (0 past the last rank).
//!
//! # Boxes
//!
//! IoU is computed in `f64` from the [`Box2`] edges with countertop's pixel convention (a box
//! around pixels `i0..=i1` has width `i1 + 1 - i0`, no `+1` in the formula). VOC's `+1` formula
//! on 1-based inclusive boxes ([`Box2::to_one_based_inclusive`]) gives the same numbers, and so
//! does COCO's `[x, y, w, h]` with `w = max_x - min_x`.
//!
//! # Background and mAP (the paper's Table 4)
//!
//! The paper reports an AP for the background class and a mAP over 12 values: the 11 objects
//! and the background (Table 4: Turntable's 11 object APs sum to 152.0; with background 89.5
//! the mean of 12 is 20.1, the mean of 11 would be 13.8). It does not say how the background
//! AP is computed. Background cannot be matched to boxes, so we compute it as R-CNN labels
//! background windows: every scored proposal is a background "detection" with the classifier's
//! background score, and it is a positive when its IoU with every ground-truth object box of its
//! frame is below `background_max_iou` (0.5: not a true positive for any object under the VOC
//! criterion); the number of positives is `npos`. This ranking AP is dominated by how common
//! background proposals are, which fits the paper's values (89.5, 89.5, 86.5, 90.6 for four
//! very different classifiers). See [`background_ap`] and [`evaluate`].

use countertop_core::Box2;
use serde::{Deserialize, Serialize};

use crate::Detection;

/// How the precision-recall curve is summarised (`ap_method` in configs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ApMethod {
    /// PASCAL VOC2007: 11-point interpolated AP, VOC matching.
    Voc11,
    /// PASCAL VOC2010+: area under the monotone precision-recall curve, VOC matching.
    Area,
    /// COCO: 101-point interpolated AP at the given IoU, COCO matching (pycocotools).
    Coco101,
}

impl ApMethod {
    /// The config name (`"voc11"`, `"area"`, `"coco101"`).
    pub fn name(self) -> &'static str {
        match self {
            ApMethod::Voc11 => "voc11",
            ApMethod::Area => "area",
            ApMethod::Coco101 => "coco101",
        }
    }
}

/// A ground-truth box for evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GtBox2 {
    /// Which frame (any numbering shared with the detections).
    pub frame: usize,
    /// Object class index (the classifier's class index, `0..classes.len()`).
    pub class: usize,
    /// The box (countertop's pixel convention).
    pub bbox: Box2,
    /// VOC's `difficult` flag: neither counted for recall nor against precision.
    #[serde(default)]
    pub difficult: bool,
}

/// A scored proposal for the background AP: its box and the classifier's background score.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BackgroundScore {
    /// Which frame.
    pub frame: usize,
    /// The proposal's box.
    pub bbox: Box2,
    /// The classifier's background score (larger is more confident).
    pub score: f32,
}

/// The AP of one class, with the counts behind it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassAp {
    /// Class index (`classes.len()` for the background).
    pub class: usize,
    /// Average precision in `[0, 1]`; `None` when the class has no (non-difficult) ground truth.
    pub ap: Option<f64>,
    /// Non-difficult ground-truth instances (`npos`).
    pub ground_truth: usize,
    /// Detections of the class.
    pub detections: usize,
    /// True positives among them.
    pub true_positives: usize,
    /// False positives among them.
    pub false_positives: usize,
    /// The precision-recall curve: `[recall, precision]` at each rank where a true positive
    /// comes (the curve's upper corners), in rank order, thinned to at most [`CURVE_POINTS`]
    /// (the last one always kept). Empty without ground truth or true positives.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub curve: Vec<[f32; 2]>,
}

/// Points kept of a class's precision-recall curve in [`ClassAp::curve`].
pub const CURVE_POINTS: usize = 100;

/// `[recall, precision]` at each true positive of ranked `outcomes` (VOC's precision: ignored
/// ranks count for neither), thinned evenly to at most [`CURVE_POINTS`], the last kept.
fn pr_curve(outcomes: &[Outcome], npos: usize) -> Vec<[f32; 2]> {
    if npos == 0 {
        return Vec::new();
    }
    let (mut tp, mut fp) = (0usize, 0usize);
    let mut corners = Vec::new();
    for o in outcomes {
        match o {
            Outcome::Tp => {
                tp += 1;
                corners.push([(tp as f64 / npos as f64) as f32, (tp as f64 / (tp + fp) as f64) as f32]);
            }
            Outcome::Fp => fp += 1,
            Outcome::Ignored => {}
        }
    }
    if corners.len() <= CURVE_POINTS {
        return corners;
    }
    let n = corners.len();
    (0..CURVE_POINTS).map(|k| corners[(k + 1) * n / CURVE_POINTS - 1]).collect()
}

/// AP per class, background AP and mAP.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ApReport {
    /// The method used.
    pub method: ApMethod,
    /// The IoU a match needs.
    pub iou_threshold: f64,
    /// Per object class, in class order.
    pub classes: Vec<ClassAp>,
    /// The background class, where background scores were given.
    pub background: Option<ClassAp>,
    /// The paper's mAP: the mean over the object classes that have an AP and the background
    /// AP (12 values for the paper's 11 objects).
    pub map: Option<f64>,
    /// The mean over the object classes only.
    pub map_objects: Option<f64>,
}

/// IoU of two boxes in `f64` (countertop's pixel convention: no `+1`).
pub fn iou(a: &Box2, b: &Box2) -> f64 {
    let (ax0, ay0, ax1, ay1) = (a.min_x as f64, a.min_y as f64, a.max_x as f64, a.max_y as f64);
    let (bx0, by0, bx1, by1) = (b.min_x as f64, b.min_y as f64, b.max_x as f64, b.max_y as f64);
    let iw = (ax1.min(bx1) - ax0.max(bx0)).max(0.0);
    let ih = (ay1.min(by1) - ay0.max(by0)).max(0.0);
    let inter = iw * ih;
    let union = (ax1 - ax0).max(0.0) * (ay1 - ay0).max(0.0) + (bx1 - bx0).max(0.0) * (by1 - by0).max(0.0) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// Outcome of one ranked detection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outcome {
    Tp,
    Fp,
    /// Matched a difficult box: neither.
    Ignored,
}

/// Indices of `scores` by decreasing score; ties (and NaN, ranked last) keep input order.
fn ranked(scores: impl Iterator<Item = f32>) -> Vec<usize> {
    let s: Vec<f32> = scores.map(|v| if v.is_nan() { f32::NEG_INFINITY } else { v }).collect();
    let mut idx: Vec<usize> = (0..s.len()).collect();
    idx.sort_by(|&a, &b| s[b].total_cmp(&s[a]));
    idx
}

/// The AP of one object class.
pub fn class_ap(
    detections: &[Detection],
    ground_truth: &[GtBox2],
    class: usize,
    method: ApMethod,
    iou_threshold: f64,
) -> ClassAp {
    use std::collections::HashMap;
    let dets: Vec<&Detection> = detections.iter().filter(|d| d.class == class).collect();
    let mut gts: HashMap<usize, Vec<&GtBox2>> = HashMap::new();
    for g in ground_truth.iter().filter(|g| g.class == class) {
        gts.entry(g.frame).or_default().push(g);
    }
    let npos = ground_truth.iter().filter(|g| g.class == class && !g.difficult).count();
    // COCO tries non-difficult boxes first (pycocotools sorts ignored ground truth last).
    if method == ApMethod::Coco101 {
        for v in gts.values_mut() {
            v.sort_by_key(|g| g.difficult);
        }
    }
    let mut claimed: HashMap<usize, Vec<bool>> = gts.iter().map(|(f, v)| (*f, vec![false; v.len()])).collect();
    let order = ranked(dets.iter().map(|d| d.score));
    let mut outcomes = Vec::with_capacity(dets.len());
    for &k in &order {
        let d = dets[k];
        let (Some(frame_gts), Some(taken)) = (gts.get(&d.frame), claimed.get_mut(&d.frame)) else {
            outcomes.push(Outcome::Fp);
            continue;
        };
        let outcome = match method {
            ApMethod::Voc11 | ApMethod::Area => {
                // np.argmax: the first of equal maxima.
                let mut best = (f64::NEG_INFINITY, usize::MAX);
                for (j, g) in frame_gts.iter().enumerate() {
                    let o = iou(&d.bbox, &g.bbox);
                    if o > best.0 {
                        best = (o, j);
                    }
                }
                let (ov, j) = best;
                if j != usize::MAX && ov >= iou_threshold {
                    if frame_gts[j].difficult {
                        Outcome::Ignored
                    } else if !taken[j] {
                        taken[j] = true;
                        Outcome::Tp
                    } else {
                        Outcome::Fp
                    }
                } else {
                    Outcome::Fp
                }
            }
            ApMethod::Coco101 => {
                // pycocotools evaluateImg, with `difficult` as the (non-crowd) ignore flag.
                let mut best_iou = iou_threshold.min(1.0 - 1e-10);
                let mut m: Option<usize> = None;
                for (j, g) in frame_gts.iter().enumerate() {
                    if taken[j] {
                        continue;
                    }
                    if let Some(mm) = m
                        && !frame_gts[mm].difficult
                        && g.difficult
                    {
                        break;
                    }
                    let o = iou(&d.bbox, &g.bbox);
                    if o < best_iou {
                        continue;
                    }
                    best_iou = o;
                    m = Some(j);
                }
                match m {
                    Some(j) => {
                        taken[j] = true;
                        if frame_gts[j].difficult { Outcome::Ignored } else { Outcome::Tp }
                    }
                    None => Outcome::Fp,
                }
            }
        };
        outcomes.push(outcome);
    }
    summarise(class, &outcomes, npos, method)
}

fn summarise(class: usize, outcomes: &[Outcome], npos: usize, method: ApMethod) -> ClassAp {
    let true_positives = outcomes.iter().filter(|o| **o == Outcome::Tp).count();
    let false_positives = outcomes.iter().filter(|o| **o == Outcome::Fp).count();
    let ap = (npos > 0).then(|| ap_from_outcomes(outcomes, npos, method));
    ClassAp {
        class,
        ap,
        ground_truth: npos,
        detections: outcomes.len(),
        true_positives,
        false_positives,
        curve: pr_curve(outcomes, npos),
    }
}

/// AP from ranked outcomes; `npos > 0`.
/// AP in `[0, 1]`: the sums below can land a rounding error above 1 (eleven times 1/11), as
/// the references' do; clamped so a perfect detector reports exactly 1.
fn ap_from_outcomes(outcomes: &[Outcome], npos: usize, method: ApMethod) -> f64 {
    ap_from_outcomes_unclamped(outcomes, npos, method).clamp(0.0, 1.0)
}

fn ap_from_outcomes_unclamped(outcomes: &[Outcome], npos: usize, method: ApMethod) -> f64 {
    // COCO drops ignored detections; VOC keeps them as ranks where nothing changes.
    let kept: Vec<Outcome> = match method {
        ApMethod::Coco101 => outcomes.iter().copied().filter(|o| *o != Outcome::Ignored).collect(),
        _ => outcomes.to_vec(),
    };
    let (mut tp, mut fp) = (0.0f64, 0.0f64);
    let mut rec = Vec::with_capacity(kept.len());
    let mut prec = Vec::with_capacity(kept.len());
    let npos = npos as f64;
    for o in &kept {
        match o {
            Outcome::Tp => tp += 1.0,
            Outcome::Fp => fp += 1.0,
            Outcome::Ignored => {}
        }
        rec.push(tp / npos);
        prec.push(match method {
            // numpy's eps is f64::EPSILON; pycocotools adds np.spacing(1), the same number.
            ApMethod::Coco101 => tp / (fp + tp + f64::EPSILON),
            _ => tp / (tp + fp).max(f64::EPSILON),
        });
    }
    match method {
        ApMethod::Voc11 => {
            let mut ap = 0.0;
            for i in 0..11 {
                let t = i as f64 * 0.1; // np.arange(0., 1.1, 0.1)
                let p = rec
                    .iter()
                    .zip(&prec)
                    .filter(|(r, _)| **r >= t)
                    .map(|(_, p)| *p)
                    .fold(None, |m: Option<f64>, p| Some(m.map_or(p, |m| m.max(p))));
                ap += p.unwrap_or(0.0) / 11.0;
            }
            ap
        }
        ApMethod::Area => {
            let mut mrec = Vec::with_capacity(rec.len() + 2);
            mrec.push(0.0);
            mrec.extend_from_slice(&rec);
            mrec.push(1.0);
            let mut mpre = Vec::with_capacity(prec.len() + 2);
            mpre.push(0.0);
            mpre.extend_from_slice(&prec);
            mpre.push(0.0);
            for i in (1..mpre.len()).rev() {
                mpre[i - 1] = mpre[i - 1].max(mpre[i]);
            }
            (0..mrec.len() - 1).filter(|&i| mrec[i + 1] != mrec[i]).map(|i| (mrec[i + 1] - mrec[i]) * mpre[i + 1]).sum()
        }
        ApMethod::Coco101 => {
            for i in (1..prec.len()).rev() {
                if prec[i] > prec[i - 1] {
                    prec[i - 1] = prec[i];
                }
            }
            let mut sum = 0.0;
            for i in 0..=100 {
                // np.linspace(0, 1, 101): i * 0.01, the last exactly 1.
                let r = if i == 100 { 1.0 } else { i as f64 * 0.01 };
                // np.searchsorted(rc, r, side='left'): the first rank with recall >= r.
                let k = rec.partition_point(|&x| x < r);
                if k < prec.len() {
                    sum += prec[k];
                }
            }
            sum / 101.0
        }
    }
}

/// The background AP (see the module docs): every scored proposal ranks by its background
/// score; it is a positive when its IoU with every ground-truth box of its frame (any class,
/// difficult included) is below `background_max_iou`. The class index reported is
/// `background_class` (conventionally `classes.len()`).
pub fn background_ap(
    scores: &[BackgroundScore],
    ground_truth: &[GtBox2],
    background_class: usize,
    method: ApMethod,
    background_max_iou: f64,
) -> ClassAp {
    use std::collections::HashMap;
    let mut gts: HashMap<usize, Vec<&GtBox2>> = HashMap::new();
    for g in ground_truth {
        gts.entry(g.frame).or_default().push(g);
    }
    let is_background = |s: &BackgroundScore| {
        gts.get(&s.frame).is_none_or(|v| v.iter().all(|g| iou(&s.bbox, &g.bbox) < background_max_iou))
    };
    let positive: Vec<bool> = scores.iter().map(is_background).collect();
    let npos = positive.iter().filter(|p| **p).count();
    let outcomes: Vec<Outcome> = ranked(scores.iter().map(|s| s.score))
        .into_iter()
        .map(|k| if positive[k] { Outcome::Tp } else { Outcome::Fp })
        .collect();
    summarise(background_class, &outcomes, npos, method)
}

/// AP of every object class `0..num_classes`, the background AP where `background` scores are
/// given (class index `num_classes`, positives below IoU 0.5 with every object box), and the
/// two means.
pub fn evaluate(
    detections: &[Detection],
    ground_truth: &[GtBox2],
    background: Option<&[BackgroundScore]>,
    num_classes: usize,
    method: ApMethod,
    iou_threshold: f64,
) -> ApReport {
    let classes: Vec<ClassAp> =
        (0..num_classes).map(|c| class_ap(detections, ground_truth, c, method, iou_threshold)).collect();
    let background = background.map(|b| background_ap(b, ground_truth, num_classes, method, 0.5));
    let mean = |v: Vec<f64>| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let objects: Vec<f64> = classes.iter().filter_map(|c| c.ap).collect();
    let map_objects = mean(objects.clone());
    let mut all = objects;
    all.extend(background.as_ref().and_then(|b| b.ap));
    ApReport { method, iou_threshold, classes, background, map: mean(all), map_objects }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    fn det(frame: usize, class: usize, score: f32, b: [f32; 4]) -> Detection {
        Detection { frame, class, score, bbox: Box2::new(b[0], b[1], b[2], b[3]) }
    }
    fn gt(frame: usize, class: usize, b: [f32; 4], difficult: bool) -> GtBox2 {
        GtBox2 { frame, class, bbox: Box2::new(b[0], b[1], b[2], b[3]), difficult }
    }

    #[test]
    fn hand_computed_voc_area_and_11_point() {
        // Two GT boxes in frame 0, one in frame 1 (npos = 3). Ranked detections:
        //  0.9 frame 0 on gt A (IoU 1)             -> TP  tp=1 fp=0  rec 1/3 prec 1
        //  0.8 frame 0 on gt A again (duplicate)   -> FP  tp=1 fp=1  rec 1/3 prec 1/2
        //  0.7 frame 1 far from everything         -> FP  tp=1 fp=2  rec 1/3 prec 1/3
        //  0.6 frame 1 on gt C, IoU 50/60 = 0.833  -> TP  tp=2 fp=2  rec 2/3 prec 1/2
        // gt B is never found.
        // Area: envelope 1 on (0, 1/3], 1/2 on (1/3, 2/3], 0 after: 1/3 + 1/6 = 0.5.
        // 11-point: t = 0, .1, .2, .3 -> 1 (4 points); t = .4, .5, .6 -> 1/2 (3 points);
        //           t >= .7 -> 0. AP = (4 + 1.5) / 11 = 0.5.
        // COCO 101: r = 0..=0.33 (34 points, 0.33 < 1/3) -> 1; r = 0.34..=0.66 (33 points) -> 1/2;
        //           rest 0. AP = (34 + 16.5) / 101 = 0.5.
        let gts = vec![
            gt(0, 0, [0., 0., 10., 10.], false),
            gt(0, 0, [50., 50., 60., 60.], false),
            gt(1, 0, [0., 0., 10., 6.], false),
        ];
        let dets = vec![
            det(0, 0, 0.9, [0., 0., 10., 10.]),
            det(0, 0, 0.8, [0., 0., 10., 10.]),
            det(1, 0, 0.7, [80., 80., 90., 90.]),
            det(1, 0, 0.6, [0., 0., 10., 5.]),
        ];
        let area = class_ap(&dets, &gts, 0, ApMethod::Area, 0.5);
        assert!((area.ap.unwrap() - 0.5).abs() < 1e-12, "{area:?}");
        assert_eq!((area.true_positives, area.false_positives, area.ground_truth), (2, 2, 3));
        let v11 = class_ap(&dets, &gts, 0, ApMethod::Voc11, 0.5).ap.unwrap();
        assert!((v11 - 5.5 / 11.0).abs() < 1e-12, "{v11}");
        let coco = class_ap(&dets, &gts, 0, ApMethod::Coco101, 0.5).ap.unwrap();
        assert!((coco - 50.5 / 101.0).abs() < 1e-12, "{coco}");
        // The curve's corners: at the two true positives (ranks 1 and 4).
        assert_eq!(area.curve, vec![[1.0 / 3.0, 1.0], [2.0 / 3.0, 0.5]]);
    }

    #[test]
    fn long_curves_are_thinned_keeping_the_last_corner() {
        // 250 true positives among 500 ranked outcomes (TP, FP, TP, FP, ...), npos 250.
        let outcomes: Vec<Outcome> = (0..500).map(|i| if i % 2 == 0 { Outcome::Tp } else { Outcome::Fp }).collect();
        let c = pr_curve(&outcomes, 250);
        assert_eq!(c.len(), CURVE_POINTS);
        // The last corner: recall 1 at rank 499 (250 TP, 249 FP).
        assert_eq!(c[CURVE_POINTS - 1], [1.0, (250.0f64 / 499.0) as f32]);
        assert!(c.windows(2).all(|w| w[0][0] < w[1][0]));
        assert!(pr_curve(&outcomes, 0).is_empty());
    }

    #[test]
    fn hand_computed_coco_differs_from_area_where_precision_rises() {
        // npos = 2 in one frame. Ranked: FP, TP, TP.
        //  rec 0, 1/2, 1; prec 0, 1/2, 2/3. Envelope: 2/3 everywhere up to recall 1.
        // Area: (1/2 - 0) * 2/3 + (1 - 1/2) * 2/3 = 2/3.
        // 11-point: every t has max precision 2/3 (at rec 1): 2/3.
        // COCO: r = 0 -> first rank with rec >= 0 is rank 0, envelope 2/3; all 101 -> 2/3.
        let gts = vec![gt(0, 0, [0., 0., 10., 10.], false), gt(0, 0, [20., 0., 30., 10.], false)];
        let dets = vec![
            det(0, 0, 0.9, [40., 0., 50., 10.]),
            det(0, 0, 0.8, [0., 0., 10., 10.]),
            det(0, 0, 0.7, [20., 0., 30., 10.]),
        ];
        for m in [ApMethod::Area, ApMethod::Voc11, ApMethod::Coco101] {
            let ap = class_ap(&dets, &gts, 0, m, 0.5).ap.unwrap();
            assert!((ap - 2.0 / 3.0).abs() < 1e-12, "{m:?} {ap}");
        }
    }

    #[test]
    fn iou_exactly_half_matches_and_difficult_is_ignored() {
        // 10x10 GT, detection 10x5 inside it: IoU 50/100 = 0.5 exactly, a match (>= 0.5).
        let gts = vec![gt(0, 0, [0., 0., 10., 10.], false)];
        let dets = vec![det(0, 0, 0.9, [0., 0., 10., 5.])];
        // (11 x 1/11 and 101 x 1/101 sum to 1 only up to rounding.)
        for m in [ApMethod::Area, ApMethod::Voc11, ApMethod::Coco101] {
            assert!((class_ap(&dets, &gts, 0, m, 0.5).ap.unwrap() - 1.0).abs() < 1e-12, "{m:?}");
        }
        // A detection on a difficult box is neither TP nor FP: one real GT found by the second
        // detection gives AP 1 under every method (VOC: rank 1 has tp=fp=0, prec 0/eps = 0 at
        // recall 0; rank 2 rec 1 prec 1 -> area 1, 11-point 1).
        let gts = vec![gt(0, 0, [0., 0., 10., 10.], true), gt(0, 0, [50., 0., 60., 10.], false)];
        let dets = vec![det(0, 0, 0.9, [0., 0., 10., 10.]), det(0, 0, 0.8, [50., 0., 60., 10.])];
        for m in [ApMethod::Area, ApMethod::Voc11, ApMethod::Coco101] {
            let r = class_ap(&dets, &gts, 0, m, 0.5);
            assert!((r.ap.unwrap() - 1.0).abs() < 1e-12, "{m:?}");
            assert_eq!((r.true_positives, r.false_positives, r.ground_truth), (1, 0, 1));
        }
    }

    #[test]
    fn voc_and_coco_matching_differ_on_overlapping_ground_truth() {
        // GT A = [0,10)x[0,10), GT B = [2,12)x[0,10) (IoU(A,B) = 80/120). Detection 1 = A
        // (claims A under both rules). Detection 2 = [1,11)x[0,10): IoU with A 90/110 = 0.818,
        // with B 90/110 = 0.818 too; np.argmax picks A (first), already claimed -> VOC FP.
        // COCO skips claimed A and takes B -> TP.
        // VOC area: ranks TP, FP: rec 1/2, 1/2; prec 1, 1/2 -> AP = 1/2.
        // COCO: TP, TP -> AP 1.
        let gts = vec![gt(0, 0, [0., 0., 10., 10.], false), gt(0, 0, [2., 0., 12., 10.], false)];
        let dets = vec![det(0, 0, 0.9, [0., 0., 10., 10.]), det(0, 0, 0.8, [1., 0., 11., 10.])];
        assert!((class_ap(&dets, &gts, 0, ApMethod::Area, 0.5).ap.unwrap() - 0.5).abs() < 1e-12);
        assert!((class_ap(&dets, &gts, 0, ApMethod::Coco101, 0.5).ap.unwrap() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn background_ap_and_map_over_objects_and_background() {
        // One GT of class 0 in frame 0. Background scores of three proposals:
        //  0.9 far away (a positive), 0.8 on the GT (not background), 0.1 far (a positive).
        // npos = 2; ranks TP, FP, TP: rec 1/2, 1/2, 1; prec 1, 1/2, 2/3.
        // Area: 1/2 * 1 + 1/2 * 2/3 = 5/6.
        let gts = vec![gt(0, 0, [0., 0., 10., 10.], false)];
        let bg = vec![
            BackgroundScore { frame: 0, bbox: Box2::new(50., 50., 60., 60.), score: 0.9 },
            BackgroundScore { frame: 0, bbox: Box2::new(0., 0., 10., 10.), score: 0.8 },
            BackgroundScore { frame: 0, bbox: Box2::new(70., 50., 80., 60.), score: 0.1 },
        ];
        let b = background_ap(&bg, &gts, 2, ApMethod::Area, 0.5);
        assert!((b.ap.unwrap() - 5.0 / 6.0).abs() < 1e-12);
        assert_eq!(b.class, 2);
        // Class 0 found perfectly (AP 1), class 1 has no GT (None, left out of the means):
        // mAP = (1 + 5/6) / 2 = 11/12, objects only 1.
        let dets = vec![det(0, 0, 0.5, [0., 0., 10., 10.]), det(0, 1, 0.5, [0., 0., 10., 10.])];
        let r = evaluate(&dets, &gts, Some(&bg), 2, ApMethod::Area, 0.5);
        assert_eq!(r.classes[1].ap, None);
        assert!((r.map.unwrap() - 11.0 / 12.0).abs() < 1e-12);
        assert_eq!(r.map_objects, Some(1.0));
    }

    #[test]
    fn no_detections_give_zero_and_method_names_round_trip() {
        let gts = vec![gt(0, 0, [0., 0., 10., 10.], false)];
        for m in [ApMethod::Area, ApMethod::Voc11, ApMethod::Coco101] {
            assert_eq!(class_ap(&[], &gts, 0, m, 0.5).ap, Some(0.0));
        }
        #[derive(Deserialize, Serialize)]
        struct C {
            ap_method: ApMethod,
        }
        for (s, m) in [("voc11", ApMethod::Voc11), ("area", ApMethod::Area), ("coco101", ApMethod::Coco101)] {
            let c: C = toml::from_str(&format!("ap_method = \"{s}\"")).unwrap();
            assert_eq!(c.ap_method, m);
            assert_eq!(m.name(), s);
        }
        assert!(toml::from_str::<C>("ap_method = \"voc12\"").is_err());
    }
}
