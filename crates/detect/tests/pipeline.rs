//! Proposals -> classifier -> NMS -> AP, end to end on a hand-made frame set where a colour
//! classifier is perfect: every object AP, the background AP and the mAP must be 1.

#![allow(clippy::unwrap_used)] // tests may unwrap

use countertop_core::{Box2, ClassSet, Proposal2d, Rgb8Image};
use countertop_detect::{ApMethod, DetectParams, GtBox2, detect_frame, evaluate};
use countertop_traits::{Classifier, Context, Patch, PluginError};

const COLOURS: [[u8; 3]; 3] = [[200, 0, 0], [0, 200, 0], [0, 0, 200]];

/// Class `c`'s score is the fraction of pixels of colour `COLOURS[c]`; background's is the
/// fraction of grey pixels.
struct Perfect;

impl Classifier for Perfect {
    fn name(&self) -> &str {
        "perfect"
    }
    fn fit(&mut self, _: &ClassSet, _: &[Patch], _: &Context) -> Result<(), PluginError> {
        Ok(())
    }
    fn score(&self, patches: &[Rgb8Image]) -> Result<Vec<Vec<f32>>, PluginError> {
        Ok(patches
            .iter()
            .map(|p| {
                let n = (p.width * p.height) as f32;
                let frac = |c: [u8; 3]| p.data.chunks(3).filter(|px| px == &c).count() as f32 / n;
                let mut s: Vec<f32> = COLOURS.iter().map(|&c| frac(c)).collect();
                s.push(frac([90, 90, 90]));
                s
            })
            .collect())
    }
}

#[test]
fn a_perfect_classifier_gives_ap_one_everywhere() {
    let mut gts = Vec::new();
    let mut all = Vec::new();
    let mut background = Vec::new();
    for frame in 0..4usize {
        // Grey 120x60 frame with one 20x20 square per class, placed by frame.
        let mut img = Rgb8Image::new(120, 60);
        img.data.chunks_mut(3).for_each(|px| px.copy_from_slice(&[90, 90, 90]));
        let mut proposals = Vec::new();
        for (c, colour) in COLOURS.iter().enumerate() {
            let x0 = 5 + 38 * c as u32;
            let y0 = 5 + 8 * frame as u32;
            for j in y0..y0 + 20 {
                for i in x0..x0 + 20 {
                    img.put(i, j, *colour);
                }
            }
            let b = Box2::from_pixel_range(x0, y0, x0 + 19, y0 + 19);
            gts.push(GtBox2 { frame, class: c, bbox: b, difficult: false });
            // The exact box, a slightly larger duplicate (IoU 400/484 > 0.3: suppressed).
            let big = Box2::new(b.min_x - 1.0, b.min_y - 1.0, b.max_x + 1.0, b.max_y + 1.0);
            for bbox in [b, big] {
                proposals.push(Proposal2d { bbox, score: 1.0, proposal3d: None });
            }
        }
        // Two background proposals on grey, between and after the squares.
        for x in [26.0, 102.0] {
            proposals.push(Proposal2d { bbox: Box2::new(x, 40.0, x + 15.0, 55.0), score: 1.0, proposal3d: None });
        }
        let params = DetectParams { context_px: 0.0, score_threshold: Some(0.5), ..Default::default() };
        let out = detect_frame(frame, &img, &proposals, &Perfect, 3, &params).unwrap();
        // One detection per object: the exact box (score 1) beats the larger one (400/484).
        assert_eq!(out.detections.len(), 3, "{:?}", out.detections);
        assert_eq!(out.background.len(), proposals.len());
        // The classifier's decisions: each square named by its own class (the grey boxes are
        // background, the larger duplicates suppressed), at the exact box.
        assert_eq!(out.decided.len(), 3, "{:?}", out.decided);
        for d in &out.decided {
            let g = gts.iter().rev().find(|g| g.frame == frame && g.class == d.class).unwrap();
            assert_eq!(d.bbox, g.bbox, "{d:?}");
        }
        all.extend(out.detections);
        background.extend(out.background);
    }
    for method in [ApMethod::Voc11, ApMethod::Area, ApMethod::Coco101] {
        let r = evaluate(&all, &gts, Some(&background), 3, method, 0.5);
        for c in &r.classes {
            assert!((c.ap.unwrap() - 1.0).abs() < 1e-9, "{method:?} {c:?}");
        }
        // Background positives (the grey boxes) score 1, the object boxes below 1 (the
        // larger duplicate has a grey rim, 84/484): ranked first, AP 1.
        let b = r.background.unwrap();
        assert_eq!(b.ground_truth, 8);
        assert!((b.ap.unwrap() - 1.0).abs() < 1e-9, "{method:?} {b:?}");
        assert!((r.map.unwrap() - 1.0).abs() < 1e-9);
    }
}
