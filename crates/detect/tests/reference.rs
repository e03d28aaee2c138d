//! Average precision against the reference tools on seeded random detection sets:
//! pycocotools (IoU 0.5, 101 points) and a port of py-faster-rcnn's `voc_eval`
//! (`use_07_metric` True and False), via `tests/reference_ap.py`. Needs `python3` with numpy
//! and pycocotools (`scripts/setup.sh` installs them); without them the test fails.

#![allow(clippy::unwrap_used)] // tests may unwrap

use countertop_core::Box2;
use countertop_detect::{ApMethod, Detection, GtBox2, class_ap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};
use std::path::Path;
use std::process::Command;

const CLASSES: usize = 3;

fn python_ready() {
    let out = Command::new("python3").args(["-c", "import numpy, pycocotools.cocoeval"]).output();
    match out {
        Ok(o) if o.status.success() => {}
        Ok(o) => panic!(
            "python3 lacks numpy or pycocotools, needed to check AP against the reference tools: \
             run `python3 -m pip install numpy pycocotools` (scripts/setup.sh does). python said: {}",
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => panic!("python3 not found ({e}); it is needed with numpy and pycocotools (scripts/setup.sh)"),
    }
}

fn random_box(rng: &mut ChaCha8Rng) -> Box2 {
    let (x, y) = (rng.random_range(0..200) as f32, rng.random_range(0..150) as f32);
    let (w, h) = (rng.random_range(8..80) as f32, rng.random_range(8..80) as f32);
    Box2::new(x, y, x + w, y + h)
}

fn jitter(rng: &mut ChaCha8Rng, b: &Box2, frac: f32) -> Box2 {
    let mut d = |s: f32| (rng.random_range(-frac..=frac) * s).round();
    let (w, h) = (b.width(), b.height());
    let nb = Box2::new(b.min_x + d(w), b.min_y + d(h), b.max_x + d(w), b.max_y + d(h));
    if nb.width() < 1.0 || nb.height() < 1.0 { *b } else { nb }
}

/// A random case: ground truth in 10 frames (some boxes of one class overlapping each other,
/// some difficult when `difficult`), detections near the ground truth (jittered, duplicated)
/// and far from it, with distinct scores. No detection has an IoU of exactly 0.5 with a box
/// of its frame and class (py-faster-rcnn tests `> 0.5`, the devkit and we `>= 0.5`).
fn random_case(seed: u64, difficult: bool) -> (Vec<GtBox2>, Vec<Detection>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut gts = Vec::new();
    for frame in 0..10 {
        for class in 0..CLASSES {
            for _ in 0..rng.random_range(0..4) {
                let b = random_box(&mut rng);
                let d = difficult && rng.random_bool(0.2);
                gts.push(GtBox2 { frame, class, bbox: b, difficult: d });
                if rng.random_bool(0.25) {
                    // A neighbour of the same class overlapping it: VOC and COCO matching differ.
                    let n = jitter(&mut rng, &b, 0.2);
                    gts.push(GtBox2 { frame, class, bbox: n, difficult: false });
                }
            }
        }
    }
    let mut dets = Vec::new();
    for g in &gts {
        for _ in 0..rng.random_range(0..3) {
            let frac = if rng.random_bool(0.7) { 0.15 } else { 0.5 };
            dets.push((g.frame, g.class, jitter(&mut rng, &g.bbox, frac)));
        }
    }
    for _ in 0..40 {
        dets.push((rng.random_range(0..10), rng.random_range(0..CLASSES), random_box(&mut rng)));
    }
    let near_half = |f: usize, c: usize, b: &Box2| {
        gts.iter().any(|g| g.frame == f && g.class == c && (countertop_detect::ap::iou(b, &g.bbox) - 0.5).abs() < 1e-9)
    };
    dets.retain(|(f, c, b)| !near_half(*f, *c, b));
    // Distinct scores: a shuffled ladder.
    let n = dets.len();
    let mut ranks: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        ranks.swap(i, rng.random_range(0..=i));
    }
    let dets = dets
        .into_iter()
        .zip(ranks)
        .map(|((frame, class, bbox), r)| Detection { frame, class, score: (r as f32 + 0.5) / n as f32, bbox })
        .collect();
    (gts, dets)
}

fn voc_box(b: &Box2) -> [f32; 4] {
    b.to_one_based_inclusive()
}
fn coco_box(b: &Box2) -> [f32; 4] {
    [b.min_x, b.min_y, b.width(), b.height()]
}

fn reference(dir: &Path, name: &str, gts: &[GtBox2], dets: &[Detection], coco: bool) -> Value {
    let input = json!({
        "num_classes": CLASSES,
        "coco": coco,
        "gts": gts.iter().map(|g| json!({"frame": g.frame, "class": g.class, "voc": voc_box(&g.bbox),
            "coco": coco_box(&g.bbox), "difficult": g.difficult})).collect::<Vec<_>>(),
        "dets": dets.iter().map(|d| json!({"frame": d.frame, "class": d.class, "score": d.score,
            "voc": voc_box(&d.bbox), "coco": coco_box(&d.bbox)})).collect::<Vec<_>>(),
    });
    let (inp, out) = (dir.join(format!("{name}_in.json")), dir.join(format!("{name}_out.json")));
    std::fs::write(&inp, serde_json::to_string(&input).unwrap()).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/reference_ap.py");
    let o = Command::new("python3").arg(&script).arg(&inp).arg(&out).output().unwrap();
    assert!(o.status.success(), "reference_ap.py failed: {}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap()
}

fn compare(ours: Option<f64>, theirs: &Value, what: &str) {
    match (ours, theirs.as_f64()) {
        (Some(a), Some(b)) => assert!((a - b).abs() < 1e-6, "{what}: ours {a}, reference {b}"),
        (None, None) => {}
        (a, b) => panic!("{what}: ours {a:?}, reference {b:?}"),
    }
}

#[test]
fn ap_agrees_with_pycocotools_and_py_faster_rcnn_voc_eval() {
    python_ready();
    let dir = tempfile::tempdir().unwrap();
    let mut checked = 0;
    let mut voc_coco_differ = false;
    for seed in 0..12u64 {
        // Odd seeds carry difficult boxes: VOC only (pycocotools has no non-crowd ignore flag).
        let difficult = seed % 2 == 1;
        let (gts, dets) = random_case(seed, difficult);
        let r = reference(dir.path(), &format!("case{seed}"), &gts, &dets, !difficult);
        for c in 0..CLASSES {
            let v11 = class_ap(&dets, &gts, c, ApMethod::Voc11, 0.5).ap;
            let area = class_ap(&dets, &gts, c, ApMethod::Area, 0.5).ap;
            compare(v11, &r["voc07"][c], &format!("seed {seed} class {c} voc11"));
            compare(area, &r["voc10"][c], &format!("seed {seed} class {c} area"));
            if !difficult {
                let coco = class_ap(&dets, &gts, c, ApMethod::Coco101, 0.5).ap;
                compare(coco, &r["coco"][c], &format!("seed {seed} class {c} coco101"));
                // With one TP per GT the matching rules agree; count cases where they differ so
                // the test is known to exercise both rules.
                let tp_voc = class_ap(&dets, &gts, c, ApMethod::Area, 0.5).true_positives;
                let tp_coco = class_ap(&dets, &gts, c, ApMethod::Coco101, 0.5).true_positives;
                voc_coco_differ |= tp_voc != tp_coco;
            }
            checked += 1;
        }
    }
    assert_eq!(checked, 12 * CLASSES);
    assert!(voc_coco_differ, "no random case separates VOC and COCO matching; the test data is too easy");
}
