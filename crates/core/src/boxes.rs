//! Axis-aligned 2D boxes in pixels and axis-aligned 3D cuboids in metres.

use serde::{Deserialize, Serialize};

/// An axis-aligned box in image coordinates.
///
/// **Pixel convention** (the one used throughout countertop): continuous coordinates with
/// `(0, 0)` at the top-left corner of the top-left pixel, x to the right, y down. Pixel `(i, j)`
/// covers `[i, i+1) x [j, j+1)` and has its centre at `(i + 0.5, j + 0.5)`. A box is the
/// half-open rectangle `[min_x, max_x) x [min_y, max_y)`, so the box around pixels `i0..=i1`
/// has `min_x = i0` and `max_x = i1 + 1`, and its width is the number of pixel columns.
///
/// PASCAL VOC and MATLAB boxes (1-based, inclusive `xmin..=xmax`) convert with
/// [`Box2::from_one_based_inclusive`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Box2 {
    /// Left edge (pixels).
    pub min_x: f32,
    /// Top edge (pixels).
    pub min_y: f32,
    /// Right edge, exclusive (pixels).
    pub max_x: f32,
    /// Bottom edge, exclusive (pixels).
    pub max_y: f32,
}

impl Box2 {
    /// A box from its edges; edges given in the wrong order are swapped.
    pub fn new(min_x: f32, min_y: f32, max_x: f32, max_y: f32) -> Self {
        Self { min_x: min_x.min(max_x), min_y: min_y.min(max_y), max_x: min_x.max(max_x), max_y: min_y.max(max_y) }
    }

    /// The box covering pixels `i0..=i1` by `j0..=j1` (0-based pixel indices).
    pub fn from_pixel_range(i0: u32, j0: u32, i1: u32, j1: u32) -> Self {
        Self::new(i0 as f32, j0 as f32, i1 as f32 + 1.0, j1 as f32 + 1.0)
    }

    /// From a PASCAL VOC / MATLAB box: 1-based, inclusive on both ends.
    pub fn from_one_based_inclusive(xmin: f32, ymin: f32, xmax: f32, ymax: f32) -> Self {
        Self::new(xmin - 1.0, ymin - 1.0, xmax, ymax)
    }

    /// Back to PASCAL VOC's 1-based inclusive `(xmin, ymin, xmax, ymax)`.
    pub fn to_one_based_inclusive(&self) -> [f32; 4] {
        [self.min_x + 1.0, self.min_y + 1.0, self.max_x, self.max_y]
    }

    /// Width in pixels (never negative).
    pub fn width(&self) -> f32 {
        (self.max_x - self.min_x).max(0.0)
    }

    /// Height in pixels (never negative).
    pub fn height(&self) -> f32 {
        (self.max_y - self.min_y).max(0.0)
    }

    /// Area in square pixels.
    pub fn area(&self) -> f32 {
        self.width() * self.height()
    }

    /// The overlap of two boxes, if they overlap with positive area.
    pub fn intersection(&self, other: &Self) -> Option<Self> {
        let b = Self {
            min_x: self.min_x.max(other.min_x),
            min_y: self.min_y.max(other.min_y),
            max_x: self.max_x.min(other.max_x),
            max_y: self.max_y.min(other.max_y),
        };
        (b.max_x > b.min_x && b.max_y > b.min_y).then_some(b)
    }

    /// Intersection over union, in `[0, 1]`; `0` when either box is empty.
    pub fn iou(&self, other: &Self) -> f32 {
        let inter = self.intersection(other).map_or(0.0, |b| b.area());
        let union = self.area() + other.area() - inter;
        if union > 0.0 { inter / union } else { 0.0 }
    }

    /// The box clipped to an image of `width x height` pixels; `None` if nothing is left.
    pub fn clip(&self, width: u32, height: u32) -> Option<Self> {
        self.intersection(&Self::new(0.0, 0.0, width as f32, height as f32))
    }

    /// `(min_x, min_y)` and `(width, height)`, the form Rerun's `Boxes2D` takes.
    pub fn min_and_size(&self) -> ([f32; 2], [f32; 2]) {
        ([self.min_x, self.min_y], [self.width(), self.height()])
    }
}

/// An axis-aligned cuboid in the world frame, in metres: the closed box `[min, max]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cuboid {
    /// Smallest corner (metres, world frame).
    pub min_m: [f32; 3],
    /// Largest corner (metres, world frame).
    pub max_m: [f32; 3],
}

impl Cuboid {
    /// A cuboid from two corners in any order.
    pub fn new(a: [f32; 3], b: [f32; 3]) -> Self {
        Self {
            min_m: [a[0].min(b[0]), a[1].min(b[1]), a[2].min(b[2])],
            max_m: [a[0].max(b[0]), a[1].max(b[1]), a[2].max(b[2])],
        }
    }

    /// The tightest cuboid around `points`; `None` for no points.
    pub fn bounding(points: impl IntoIterator<Item = [f32; 3]>) -> Option<Self> {
        let mut it = points.into_iter();
        let first = it.next()?;
        let (mut lo, mut hi) = (first, first);
        for p in it {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        Some(Self { min_m: lo, max_m: hi })
    }

    /// Edge lengths (metres).
    pub fn size_m(&self) -> [f32; 3] {
        [self.max_m[0] - self.min_m[0], self.max_m[1] - self.min_m[1], self.max_m[2] - self.min_m[2]]
    }

    /// Centre (metres, world frame).
    pub fn center_m(&self) -> [f32; 3] {
        [
            0.5 * (self.min_m[0] + self.max_m[0]),
            0.5 * (self.min_m[1] + self.max_m[1]),
            0.5 * (self.min_m[2] + self.max_m[2]),
        ]
    }

    /// Volume (cubic metres).
    pub fn volume_m3(&self) -> f32 {
        let s = self.size_m();
        s[0].max(0.0) * s[1].max(0.0) * s[2].max(0.0)
    }

    /// Whether `p` lies inside or on the boundary.
    pub fn contains(&self, p: [f32; 3]) -> bool {
        (0..3).all(|k| p[k] >= self.min_m[k] && p[k] <= self.max_m[k])
    }

    /// 3D intersection over union, in `[0, 1]`.
    pub fn iou(&self, other: &Self) -> f32 {
        let mut inter = 1.0;
        for k in 0..3 {
            let lo = self.min_m[k].max(other.min_m[k]);
            let hi = self.max_m[k].min(other.max_m[k]);
            if hi <= lo {
                return 0.0;
            }
            inter *= hi - lo;
        }
        let union = self.volume_m3() + other.volume_m3() - inter;
        if union > 0.0 { inter / union } else { 0.0 }
    }

    /// The eight corners.
    pub fn corners(&self) -> [[f32; 3]; 8] {
        let (a, b) = (self.min_m, self.max_m);
        [
            [a[0], a[1], a[2]],
            [b[0], a[1], a[2]],
            [a[0], b[1], a[2]],
            [b[0], b[1], a[2]],
            [a[0], a[1], b[2]],
            [b[0], a[1], b[2]],
            [a[0], b[1], b[2]],
            [b[0], b[1], b[2]],
        ]
    }
}

/// Indices of the boxes kept by greedy NMS: repeatedly keep the highest-scoring remaining box
/// and drop every remaining box whose IoU with it is **above** `iou_threshold` (R-CNN's `nms`).
/// Kept indices are in order of decreasing score; ties keep input order. NaN scores rank last.
pub fn nms_indices(boxes: &[Box2], scores: &[f32], iou_threshold: f32) -> Vec<usize> {
    let n = boxes.len().min(scores.len());
    let key = |i: usize| if scores[i].is_nan() { f32::NEG_INFINITY } else { scores[i] };
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| key(b).total_cmp(&key(a)));
    let mut suppressed = vec![false; n];
    let mut keep = Vec::new();
    for (k, &i) in order.iter().enumerate() {
        if suppressed[i] {
            continue;
        }
        keep.push(i);
        for &j in &order[k + 1..] {
            if !suppressed[j] && boxes[i].iou(&boxes[j]) > iou_threshold {
                suppressed[j] = true;
            }
        }
    }
    keep
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_of_hand_computed_boxes() {
        // 10x10 boxes shifted by 5 in x: intersection 50, union 150.
        let a = Box2::new(0.0, 0.0, 10.0, 10.0);
        let b = Box2::new(5.0, 0.0, 15.0, 10.0);
        assert!((a.iou(&b) - 1.0 / 3.0).abs() < 1e-6);
        assert_eq!(a.iou(&a), 1.0);
        assert_eq!(a.iou(&Box2::new(20.0, 20.0, 30.0, 30.0)), 0.0);
        assert_eq!(Box2::new(1.0, 1.0, 1.0, 5.0).iou(&a), 0.0);
    }

    #[test]
    fn pixel_ranges_and_voc_boxes_agree() {
        // Pixels 0..=9 are ten columns wide; VOC writes them as 1..=10.
        let b = Box2::from_pixel_range(0, 0, 9, 4);
        assert_eq!(b.width(), 10.0);
        assert_eq!(b.height(), 5.0);
        assert_eq!(Box2::from_one_based_inclusive(1.0, 1.0, 10.0, 5.0), b);
        assert_eq!(b.to_one_based_inclusive(), [1.0, 1.0, 10.0, 5.0]);
    }

    #[test]
    fn cuboid_iou_and_bounds() {
        let a = Cuboid::new([0.0; 3], [1.0; 3]);
        let b = Cuboid::new([0.5, 0.0, 0.0], [1.5, 1.0, 1.0]);
        assert!((a.iou(&b) - 1.0 / 3.0).abs() < 1e-6);
        let c = Cuboid::bounding([[0.0, 2.0, -1.0], [1.0, 0.0, 3.0]]).unwrap();
        assert_eq!(c.min_m, [0.0, 0.0, -1.0]);
        assert_eq!(c.size_m(), [1.0, 2.0, 4.0]);
        assert!(Cuboid::bounding(std::iter::empty()).is_none());
    }
}
