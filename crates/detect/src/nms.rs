//! Greedy non-maximum suppression, as R-CNN applies it per class at test time (IoU 0.3).

use crate::Detection;
use countertop_core::Box2;
pub use countertop_core::nms_indices;
use std::collections::BTreeMap;

/// NMS per `(frame, class)`: the kept detections, grouped by frame then class (ascending), by
/// decreasing score within a group.
pub fn nms(detections: &[Detection], iou_threshold: f32) -> Vec<Detection> {
    let mut groups: BTreeMap<(usize, usize), Vec<Detection>> = BTreeMap::new();
    for d in detections {
        groups.entry((d.frame, d.class)).or_default().push(*d);
    }
    let mut out = Vec::with_capacity(detections.len());
    for group in groups.values() {
        let boxes: Vec<Box2> = group.iter().map(|d| d.bbox).collect();
        let scores: Vec<f32> = group.iter().map(|d| d.score).collect();
        out.extend(nms_indices(&boxes, &scores, iou_threshold).into_iter().map(|i| group[i]));
    }
    out
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    fn b(x0: f32, y0: f32, x1: f32, y1: f32) -> Box2 {
        Box2::new(x0, y0, x1, y1)
    }

    #[test]
    fn greedy_suppression_by_score_at_threshold() {
        // A = [0,10)^2 (0.9), B = A shifted 2 in x (0.8): IoU 80/120 = 0.667 > 0.3, dropped.
        // C = A shifted 6 in x (0.7): IoU with A 40/160 = 0.25 <= 0.3, kept; C vs B: 60/140 =
        // 0.43 but B is already gone, so B does not suppress C. D far away (0.95) kept first.
        let boxes = [b(0., 0., 10., 10.), b(2., 0., 12., 10.), b(6., 0., 16., 10.), b(50., 50., 60., 60.)];
        let scores = [0.9, 0.8, 0.7, 0.95];
        assert_eq!(nms_indices(&boxes, &scores, 0.3), vec![3, 0, 2]);
        // At threshold 0.7, B (0.667) survives; C vs A 0.25 and C vs B 0.43 survive too.
        assert_eq!(nms_indices(&boxes, &scores, 0.7), vec![3, 0, 1, 2]);
        // At 0.2, C (0.25 with A) goes as well.
        assert_eq!(nms_indices(&boxes, &scores, 0.2), vec![3, 0]);
    }

    #[test]
    fn nms_is_per_class_and_per_frame() {
        let d = |frame, class, score, bbox| Detection { frame, class, score, bbox };
        let a = b(0., 0., 10., 10.);
        let dets = [d(0, 0, 0.9, a), d(0, 0, 0.8, a), d(0, 1, 0.7, a), d(1, 0, 0.6, a)];
        let kept = nms(&dets, 0.3);
        // Same box in another class or frame is not suppressed; the duplicate in (0, 0) is.
        assert_eq!(kept, vec![dets[0], dets[2], dets[3]]);
    }
}
