//! Proposal recall against ground truth.

use countertop_core::{Box2, ClassSet, GtBox, Proposal2d};
use serde::Serialize;
use std::collections::BTreeMap;

/// For each ground-truth box, the best IoU any proposal of its frame reaches.
#[derive(Debug, Clone, Default)]
pub struct RecallAccumulator {
    /// `(class name, transparent, best IoU)` per ground-truth box of an evaluated class.
    best: Vec<(String, bool, f32)>,
    proposals: usize,
    frames: usize,
}

/// Recall figures, fractions in `[0, 1]`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RecallReport {
    /// Recall at IoU 0.5 per class, plus `avg` (mean over classes) and
    /// `avg_without_transparent`. Without a single evaluated ground-truth box (a dataset
    /// without boxes) both means are `None` (`null` in results.json): no recall, not 0%.
    #[serde(rename = "recall_at_0.5")]
    pub recall_at_05: BTreeMap<String, Option<f64>>,
    /// Ground-truth boxes per class.
    pub gt_boxes: BTreeMap<String, usize>,
    /// Mean number of proposals per frame.
    pub proposals_per_frame: f64,
    /// `(IoU threshold, mean recall over classes)` from 0.5 to 1.0; empty without ground
    /// truth.
    pub recall_vs_iou: Vec<(f64, f64)>,
}

impl RecallReport {
    /// Whether there was any evaluated ground-truth box.
    pub fn has_ground_truth(&self) -> bool {
        !self.gt_boxes.is_empty()
    }

    /// Recall at IoU 0.5 of a class or of `avg` / `avg_without_transparent`; `None` where
    /// there is no ground truth for it.
    pub fn recall(&self, name: &str) -> Option<f64> {
        self.recall_at_05.get(name).copied().flatten()
    }
}

/// The IoU thresholds of recall curves: 0.5 to 1.0 in steps of 0.05.
pub fn iou_thresholds() -> Vec<f64> {
    (0..=10).map(|k| 0.5 + 0.05 * k as f64).collect()
}

impl RecallAccumulator {
    /// Add one frame: its ground truth and its proposals.
    pub fn add_frame(&mut self, classes: &ClassSet, gt: &[GtBox], proposals: &[Proposal2d]) {
        self.frames += 1;
        self.proposals += proposals.len();
        for g in gt {
            let Some(class) = classes.get(g.class) else { continue };
            if !class.evaluated {
                continue;
            }
            let best = best_iou(&g.bbox, proposals.iter().map(|p| &p.bbox));
            self.best.push((class.name.clone(), class.transparent, best));
        }
    }

    /// Add everything `other` accumulated (after this one's frames, as if added here).
    pub fn merge(&mut self, other: &Self) {
        self.best.extend(other.best.iter().cloned());
        self.proposals += other.proposals;
        self.frames += other.frames;
    }

    /// The report.
    pub fn report(&self) -> RecallReport {
        let mut per_class: BTreeMap<String, (bool, Vec<f32>)> = BTreeMap::new();
        for (name, transparent, iou) in &self.best {
            per_class.entry(name.clone()).or_insert((*transparent, Vec::new())).1.push(*iou);
        }
        let recall_at = |t: f64, skip_transparent: bool| -> (BTreeMap<String, Option<f64>>, Option<f64>) {
            let mut m = BTreeMap::new();
            let mut sum = 0.0;
            let mut n = 0usize;
            for (name, (transparent, ious)) in &per_class {
                let r = ious.iter().filter(|&&v| v as f64 >= t - 1e-9).count() as f64 / ious.len() as f64;
                m.insert(name.clone(), Some(r));
                if !(skip_transparent && *transparent) {
                    sum += r;
                    n += 1;
                }
            }
            (m, (n > 0).then(|| sum / n as f64))
        };
        let (mut recall_at_05, avg) = recall_at(0.5, false);
        let (_, avg_wo) = recall_at(0.5, true);
        recall_at_05.insert("avg".into(), avg);
        recall_at_05.insert("avg_without_transparent".into(), avg_wo);
        RecallReport {
            recall_at_05,
            gt_boxes: per_class.iter().map(|(k, (_, v))| (k.clone(), v.len())).collect(),
            proposals_per_frame: if self.frames > 0 { self.proposals as f64 / self.frames as f64 } else { 0.0 },
            recall_vs_iou: iou_thresholds().into_iter().filter_map(|t| Some((t, recall_at(t, false).1?))).collect(),
        }
    }
}

/// The largest IoU of `gt` with any of `boxes` (0 for none).
pub fn best_iou<'a>(gt: &Box2, boxes: impl Iterator<Item = &'a Box2>) -> f32 {
    boxes.map(|b| gt.iou(b)).fold(0.0, f32::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use countertop_core::ClassId;

    /// A dataset without boxes (TUM, Redwood) has no recall: `null`, not 0%.
    #[test]
    fn no_ground_truth_is_no_recall_not_zero() {
        let classes = ClassSet::bigbird();
        let mut acc = RecallAccumulator::default();
        let p = Proposal2d { bbox: Box2::new(0.0, 0.0, 10.0, 10.0), score: 1.0, proposal3d: None };
        acc.add_frame(&classes, &[], &[p.clone(), p]);
        let r = acc.report();
        assert!(!r.has_ground_truth());
        assert_eq!((r.recall("avg"), r.recall("avg_without_transparent")), (None, None));
        assert!(r.recall_vs_iou.is_empty());
        assert_eq!(r.proposals_per_frame, 2.0);
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(json["recall_at_0.5"]["avg"], serde_json::Value::Null);
    }

    #[test]
    fn recall_matches_a_hand_count() {
        let classes = ClassSet::bigbird();
        let gt = |class: u16, x: f32| GtBox {
            instance: 0,
            class: ClassId(class),
            bbox: Box2::new(x, 0.0, x + 10.0, 10.0),
            visible_fraction: None,
        };
        let prop = |x: f32| Proposal2d { bbox: Box2::new(x, 0.0, x + 10.0, 10.0), score: 1.0, proposal3d: None };
        let mut acc = RecallAccumulator::default();
        // Class 1: two boxes, one hit exactly, one missed (IoU 1/3 with a box shifted by 5).
        assert!(!acc.report().recall_at_05.contains_key("coffee_mate_french_vanilla"));
        acc.add_frame(&classes, &[gt(1, 0.0), gt(1, 100.0)], &[prop(0.0), prop(105.0)]);
        // Class 0 (transparent): one box, hit at IoU 0.6 (shift 2.5: 75/125).
        acc.add_frame(&classes, &[gt(0, 0.0)], &[prop(2.5)]);
        let r = acc.report();
        assert_eq!(r.recall("coffee_mate_french_vanilla"), Some(0.5));
        assert_eq!(r.recall("coca_cola_glass_bottle"), Some(1.0));
        assert_eq!(r.recall("avg"), Some(0.75));
        assert_eq!(r.recall("avg_without_transparent"), Some(0.5));
        assert_eq!(r.proposals_per_frame, 1.5);
        // At IoU 0.65 the transparent box (0.6) is lost: (0.5 + 0) / 2.
        let at = |t: f64| r.recall_vs_iou.iter().find(|(x, _)| (x - t).abs() < 1e-9).unwrap().1;
        assert_eq!(at(0.65), 0.25);
        assert_eq!(at(1.0), 0.25);
    }
}
