//! Scoring a frame's proposals with a classifier: crop with context, score in batches, one
//! candidate per object class per box, per-class NMS.

use crate::ap::BackgroundScore;
use crate::crop::crop_with_context;
use crate::nms::nms;
use crate::training::limit_side;
use crate::{DetectError, Detection};
use countertop_core::{Proposal2d, Rgb8Image};
use countertop_traits::Classifier;
use serde::{Deserialize, Serialize};

/// Detection settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectParams {
    /// Context around each proposal, in pixels of the classifier's input (R-CNN: 16). `>= 0`,
    /// `2 context_px < input_size`.
    #[serde(default = "default_context_px")]
    pub context_px: f32,
    /// The classifier's input side, pixels (AlexNet: 227); only used to size the context.
    #[serde(default = "default_input_size")]
    pub input_size: u32,
    /// Patches per `score` call, `>= 1`.
    #[serde(default = "default_batch_size")]
    pub batch_size: usize,
    /// NMS IoU per class (R-CNN: 0.3), in `[0, 1]`.
    #[serde(default = "default_nms_iou")]
    pub nms_iou: f32,
    /// Keep only detections scoring above this (before NMS); `None` keeps all.
    #[serde(default)]
    pub score_threshold: Option<f32>,
    /// Crops with a longer side are scaled down to it before scoring (pixels, `>= 1`; the
    /// training builders' `patch_max_side`, so that training and test patches are made alike).
    #[serde(default = "default_patch_max_side")]
    pub patch_max_side: u32,
}

fn default_context_px() -> f32 {
    16.0
}
fn default_input_size() -> u32 {
    227
}
fn default_batch_size() -> usize {
    64
}
fn default_nms_iou() -> f32 {
    0.3
}
fn default_patch_max_side() -> u32 {
    256
}

impl Default for DetectParams {
    fn default() -> Self {
        Self {
            context_px: default_context_px(),
            input_size: default_input_size(),
            batch_size: default_batch_size(),
            nms_iou: default_nms_iou(),
            score_threshold: None,
            patch_max_side: default_patch_max_side(),
        }
    }
}

impl DetectParams {
    /// Check the ranges; the error names the field.
    pub fn check(&self) -> Result<(), DetectError> {
        let bad = |f: &str, e: &str| Err(DetectError::Input(format!("detect.{f}: expected {e}")));
        if self.context_px.is_nan() || self.context_px < 0.0 {
            return bad("context_px", &format!("a number >= 0, found {}", self.context_px));
        }
        if self.input_size == 0 || 2.0 * self.context_px >= self.input_size as f32 {
            return bad("input_size", &format!("more than 2 * context_px, found {}", self.input_size));
        }
        if self.patch_max_side == 0 {
            return bad("patch_max_side", "at least 1, found 0");
        }
        if self.batch_size == 0 {
            return bad("batch_size", "at least 1, found 0");
        }
        if !(0.0..=1.0).contains(&self.nms_iou) {
            return bad("nms_iou", &format!("a value in [0, 1], found {}", self.nms_iou));
        }
        Ok(())
    }
}

/// A frame's detections and, for the background AP, every scored proposal's background score.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FrameDetections {
    /// Detections after the score threshold and per-class NMS.
    pub detections: Vec<Detection>,
    /// One entry per scored proposal (before NMS): its box and background score.
    pub background: Vec<BackgroundScore>,
    /// The classifier's own decisions, for showing: proposals whose best score (background
    /// included) is an object class, with that class and score, after per-class NMS. The
    /// paper's first figure draws these.
    pub decided: Vec<Detection>,
}

/// Detect objects in one frame: crop every proposal with context, score the crops in batches,
/// give each box one candidate per object class with that class's score, drop candidates at or
/// below `score_threshold`, and apply NMS per class. Proposals that do not overlap the image
/// are skipped. `num_classes` is the classifier's object class count (it returns
/// `num_classes + 1` scores per patch, the last background).
pub fn detect_frame(
    frame: usize,
    image: &Rgb8Image,
    proposals: &[Proposal2d],
    classifier: &dyn Classifier,
    num_classes: usize,
    params: &DetectParams,
) -> Result<FrameDetections, DetectError> {
    let mut out = detect_frame_with(frame, image, proposals, &[classifier], num_classes, params)?;
    Ok(out.pop().unwrap_or_default())
}

/// [`detect_frame`] for several classifiers over the same classes (a baseline's replicates):
/// each batch of crops is cut once and scored by every classifier in turn, so the result for
/// each classifier is what [`detect_frame`] gives it alone. One [`FrameDetections`] per
/// classifier, in order.
pub fn detect_frame_with(
    frame: usize,
    image: &Rgb8Image,
    proposals: &[Proposal2d],
    classifiers: &[&dyn Classifier],
    num_classes: usize,
    params: &DetectParams,
) -> Result<Vec<FrameDetections>, DetectError> {
    params.check()?;
    let mut candidates = vec![Vec::new(); classifiers.len()];
    let mut out = vec![FrameDetections::default(); classifiers.len()];
    let mut decided = vec![Vec::new(); classifiers.len()];
    // Crop one batch at a time: a frame has thousands of proposals.
    let mut pending = proposals.iter().enumerate();
    loop {
        let mut chunk: Vec<usize> = Vec::with_capacity(params.batch_size);
        let mut patches: Vec<Rgb8Image> = Vec::with_capacity(params.batch_size);
        for (k, p) in pending.by_ref() {
            if let Some(c) = crop_with_context(image, &p.bbox, params.context_px, params.input_size) {
                chunk.push(k);
                patches.push(limit_side(c, params.patch_max_side));
                if patches.len() == params.batch_size {
                    break;
                }
            }
        }
        if patches.is_empty() {
            break;
        }
        for (ci, classifier) in classifiers.iter().enumerate() {
            let scores = classifier.score(&patches)?;
            if scores.len() != patches.len() {
                return Err(DetectError::Input(format!(
                    "classifier {}: returned {} score vectors for {} patches",
                    classifier.name(),
                    scores.len(),
                    patches.len()
                )));
            }
            for (&k, s) in chunk.iter().zip(&scores) {
                if s.len() != num_classes + 1 {
                    return Err(DetectError::Input(format!(
                        "classifier {}: returned {} scores for a patch, expected {} ({} classes + background)",
                        classifier.name(),
                        s.len(),
                        num_classes + 1,
                        num_classes
                    )));
                }
                if let Some(bad) = s.iter().find(|v| !v.is_finite()) {
                    return Err(DetectError::Input(format!(
                        "classifier {}: returned a non-finite score {bad}",
                        classifier.name()
                    )));
                }
                let bbox = proposals[k].bbox;
                out[ci].background.push(BackgroundScore { frame, bbox, score: s[num_classes] });
                // First maximum wins ties, so the decision does not depend on float noise order.
                let best = (0..s.len()).fold(0, |b, c| if s[c] > s[b] { c } else { b });
                if best < num_classes {
                    decided[ci].push(Detection { frame, class: best, score: s[best], bbox });
                }
                for (class, &score) in s[..num_classes].iter().enumerate() {
                    if params.score_threshold.is_none_or(|t| score > t) {
                        candidates[ci].push(Detection { frame, class, score, bbox });
                    }
                }
            }
        }
    }
    for ((o, c), d) in out.iter_mut().zip(&candidates).zip(&decided) {
        o.detections = nms(c, params.nms_iou);
        o.decided = nms(d, params.nms_iou);
    }
    Ok(out)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;
    use countertop_core::{Box2, ClassSet};
    use countertop_traits::{Context, Patch, PluginError};
    use std::sync::Mutex;

    /// Scores a patch by its mean red (class 0), mean green (class 1), and 0.1 (background);
    /// records the patch sizes and batch sizes it was asked for.
    struct ColourClassifier {
        calls: Mutex<Vec<Vec<(u32, u32)>>>,
    }

    impl Classifier for ColourClassifier {
        fn name(&self) -> &str {
            "colour"
        }
        fn fit(&mut self, _: &ClassSet, _: &[Patch], _: &Context) -> Result<(), PluginError> {
            Ok(())
        }
        fn score(&self, patches: &[Rgb8Image]) -> Result<Vec<Vec<f32>>, PluginError> {
            self.calls.lock().unwrap().push(patches.iter().map(|p| (p.width, p.height)).collect());
            Ok(patches
                .iter()
                .map(|p| {
                    let n = (p.width * p.height) as f32;
                    let mean = |c: usize| p.data.chunks(3).map(|px| px[c] as f32).sum::<f32>() / n / 255.0;
                    vec![mean(0), mean(1), 0.1]
                })
                .collect())
        }
    }

    #[test]
    fn scores_crops_in_batches_and_suppresses_per_class() {
        // 100x40 image: left half red (255, 0, 0), right half green (0, 255, 0).
        let mut img = Rgb8Image::new(100, 40);
        for j in 0..40 {
            for i in 0..100 {
                img.put(i, j, if i < 50 { [255, 0, 0] } else { [0, 255, 0] });
            }
        }
        let p = |x0, x1, score| Proposal2d { bbox: Box2::new(x0, 10.0, x1, 30.0), score, proposal3d: None };
        // Two overlapping red boxes (IoU 16/24 = 0.67), one green box, one off the image.
        let proposals = [p(10.0, 30.0, 1.0), p(14.0, 34.0, 1.0), p(60.0, 80.0, 1.0), p(200.0, 220.0, 1.0)];
        let clf = ColourClassifier { calls: Mutex::new(Vec::new()) };
        // Context 0 so crops are the boxes; threshold 0.5 keeps only the dominant colour.
        let params = DetectParams {
            context_px: 0.0,
            input_size: 227,
            batch_size: 2,
            nms_iou: 0.3,
            score_threshold: Some(0.5),
            patch_max_side: 256,
        };
        let out = detect_frame(7, &img, &proposals, &clf, 2, &params).unwrap();
        let calls = clf.calls.lock().unwrap().clone();
        assert_eq!(calls, vec![vec![(20, 20), (20, 20)], vec![(20, 20)]]);
        // Red boxes both score 1.0 for class 0; NMS keeps the first. Green box: class 1.
        assert_eq!(out.detections.len(), 2);
        assert_eq!((out.detections[0].class, out.detections[0].bbox), (0, proposals[0].bbox));
        assert_eq!((out.detections[1].class, out.detections[1].bbox), (1, proposals[2].bbox));
        assert!(out.detections.iter().all(|d| d.frame == 7 && (d.score - 1.0).abs() < 1e-6));
        assert_eq!(out.background.len(), 3);
        assert!(out.background.iter().all(|b| (b.score - 0.1).abs() < 1e-6));
        // Without a threshold every class of every box is a candidate: 2 classes x 3 boxes,
        // minus the suppressed duplicate in each class (both red boxes score equally per class).
        let all =
            detect_frame(7, &img, &proposals, &clf, 2, &DetectParams { score_threshold: None, ..params }).unwrap();
        assert_eq!(all.detections.len(), 4);
        // With 16 px of context at input 227 the crop is wider than the box.
        let ctx =
            detect_frame(0, &img, &proposals[..1], &clf, 2, &DetectParams { context_px: 16.0, ..params }).unwrap();
        assert_eq!(ctx.detections.len(), 1);
        let last = clf.calls.lock().unwrap().last().unwrap().clone();
        // 20 * 227/195 = 23.28 around centre 20: [8.36, 31.64), whole pixels 8..32: 24 wide.
        assert_eq!(last, vec![(24, 24)]);
        // Crops longer than patch_max_side are scaled down: 24 -> 12.
        detect_frame(
            0,
            &img,
            &proposals[..1],
            &clf,
            2,
            &DetectParams { context_px: 16.0, patch_max_side: 12, ..params },
        )
        .unwrap();
        assert_eq!(clf.calls.lock().unwrap().last().unwrap().clone(), vec![(12, 12)]);
    }

    /// Class 0 green, class 1 red: another classifier of the same classes.
    struct SwappedColours(ColourClassifier);

    impl Classifier for SwappedColours {
        fn name(&self) -> &str {
            "swapped"
        }
        fn fit(&mut self, _: &ClassSet, _: &[Patch], _: &Context) -> Result<(), PluginError> {
            Ok(())
        }
        fn score(&self, patches: &[Rgb8Image]) -> Result<Vec<Vec<f32>>, PluginError> {
            Ok(self.0.score(patches)?.into_iter().map(|s| vec![s[1], s[0], s[2] + 0.3]).collect())
        }
    }

    #[test]
    fn several_classifiers_share_the_crops_and_each_gets_its_own_result() {
        let mut img = Rgb8Image::new(100, 40);
        for j in 0..40 {
            for i in 0..100 {
                img.put(i, j, if i < 50 { [255, 0, 0] } else { [0, 255, 0] });
            }
        }
        let p = |x0, x1| Proposal2d { bbox: Box2::new(x0, 10.0, x1, 30.0), score: 1.0, proposal3d: None };
        let proposals = [p(10.0, 30.0), p(40.0, 60.0), p(60.0, 80.0), p(200.0, 220.0), p(0.0, 100.0)];
        let params = DetectParams { batch_size: 2, score_threshold: Some(0.2), ..Default::default() };
        let (a, b) = (
            ColourClassifier { calls: Mutex::new(Vec::new()) },
            SwappedColours(ColourClassifier { calls: Mutex::new(Vec::new()) }),
        );
        let both = detect_frame_with(3, &img, &proposals, &[&a, &b], 2, &params).unwrap();
        assert_eq!(both.len(), 2);
        // The same batches (four crops on the image, two per call) reached both.
        let seen = a.calls.lock().unwrap().clone();
        assert_eq!(seen.iter().map(Vec::len).collect::<Vec<_>>(), vec![2, 2]);
        assert_eq!(seen, b.0.calls.lock().unwrap().clone());
        // Each result is what the classifier gives alone.
        assert_eq!(both[0], detect_frame(3, &img, &proposals, &a, 2, &params).unwrap());
        assert_eq!(both[1], detect_frame(3, &img, &proposals, &b, 2, &params).unwrap());
        assert_ne!(both[0], both[1]);
        assert!(both[1].background.iter().all(|s| (s.score - 0.4).abs() < 1e-6));
        assert!(detect_frame_with(3, &img, &proposals, &[], 2, &params).unwrap().is_empty());
    }

    #[test]
    fn wrong_score_count_and_bad_params_are_errors() {
        let img = Rgb8Image::new(10, 10);
        let proposals = [Proposal2d { bbox: Box2::new(0.0, 0.0, 5.0, 5.0), score: 1.0, proposal3d: None }];
        let clf = ColourClassifier { calls: Mutex::new(Vec::new()) };
        let e = detect_frame(0, &img, &proposals, &clf, 3, &DetectParams::default()).unwrap_err().to_string();
        assert!(e.contains("returned 3 scores") && e.contains("expected 4"), "{e}");
        let e = detect_frame(0, &img, &proposals, &clf, 2, &DetectParams { batch_size: 0, ..Default::default() })
            .unwrap_err()
            .to_string();
        assert!(e.contains("detect.batch_size"), "{e}");
    }
}
