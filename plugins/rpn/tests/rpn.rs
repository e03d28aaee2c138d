//! The RPN: anchors, matching and box coding by hand; overfitting one image; the conformance
//! suite; bad models and training data refused.

#![allow(clippy::unwrap_used)] // tests may unwrap

use countertop_core::{Box2, Rgb8Image, Scene};
use countertop_plugin_rpn::{
    Label, RpnParams, Trained, anchors, assign, cell_anchors, decode, encode, sample, schedule, train, training_images,
};
use countertop_traits::Context;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[test]
fn cell_anchors_are_torchvisions() {
    // torchvision's AnchorGenerator.generate_anchors((32,), (0.5, 1.0, 2.0)): h_ratio = sqrt(r),
    // w = s / h_ratio, h = s * h_ratio, [-w/2, -h/2, w/2, h/2] rounded (half to even):
    // r = 0.5: w = 45.25, h = 22.63 -> [-23, -11, 23, 11]; r = 1: [-16, -16, 16, 16];
    // r = 2: [-11, -23, 11, 23].
    let a = cell_anchors(&[32.0], &[0.5, 1.0, 2.0]);
    assert_eq!(a, vec![[-23.0, -11.0, 23.0, 11.0], [-16.0, -16.0, 16.0, 16.0], [-11.0, -23.0, 11.0, 23.0]]);
    // Two sizes: ratio-major.
    let a = cell_anchors(&[16.0, 32.0], &[1.0, 2.0]);
    assert_eq!(a[1], [-16.0, -16.0, 16.0, 16.0]);
    assert_eq!(a[2], [-6.0, -11.0, 6.0, 11.0]);
    // Over a grid: stride = input / feature side (integer division), cell-major, x fastest.
    let all = anchors(65, 40, 8, 5, &cell_anchors(&[16.0], &[1.0]));
    assert_eq!(all.len(), 40);
    assert_eq!(all[0], Box2 { min_x: -8.0, min_y: -8.0, max_x: 8.0, max_y: 8.0 });
    assert_eq!(all[1].min_x, 0.0, "65 / 8 = 8 px stride");
    assert_eq!(all[8].min_y, 0.0);
}

#[test]
fn matching_and_box_coding_follow_faster_rcnn() {
    let gt = Box2 { min_x: 10.0, min_y: 10.0, max_x: 30.0, max_y: 30.0 };
    let anchors = vec![
        Box2 { min_x: 10.0, min_y: 10.0, max_x: 30.0, max_y: 30.0 }, // IoU 1
        Box2 { min_x: 12.0, min_y: 10.0, max_x: 32.0, max_y: 30.0 }, // 360 / 440 = 0.818
        Box2 { min_x: 20.0, min_y: 10.0, max_x: 40.0, max_y: 30.0 }, // 200 / 600 = 0.333
        Box2 { min_x: 50.0, min_y: 50.0, max_x: 70.0, max_y: 70.0 }, // 0
    ];
    let l = assign(&anchors, &[gt], 0.7, 0.3);
    assert_eq!(l, vec![Label::Positive(0), Label::Positive(0), Label::Ignored, Label::Negative]);
    // A box no anchor reaches 0.7 with still gets its best anchor (low-quality match).
    let far = Box2 { min_x: 20.0, min_y: 10.0, max_x: 45.0, max_y: 30.0 };
    let l = assign(&anchors[2..], &[far], 0.7, 0.3);
    assert_eq!(l, vec![Label::Positive(0), Label::Negative]);
    // Encoding by hand: anchor centre (20, 20) 20x20; box centre (25, 22) 30x10.
    let a = anchors[0];
    let b = Box2 { min_x: 10.0, min_y: 17.0, max_x: 40.0, max_y: 27.0 };
    let d = encode(&a, &b);
    let want = [0.25, 0.1, (1.5f32).ln(), (0.5f32).ln()];
    for k in 0..4 {
        assert!((d[k] - want[k]).abs() < 1e-6, "{d:?} vs {want:?}");
    }
    let back = decode(&a, d);
    assert!((back.min_x - b.min_x).abs() < 1e-4 && (back.max_y - b.max_y).abs() < 1e-4, "{back:?}");
    // Sampling: at most half positive, negatives fill, never an ignored anchor.
    let labels: Vec<Label> = (0..100)
        .map(|i| {
            if i < 10 {
                Label::Positive(0)
            } else if i < 20 {
                Label::Ignored
            } else {
                Label::Negative
            }
        })
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (p, n) = sample(&labels, 16, 0.5, &mut rng);
    assert_eq!((p.len(), n.len()), (8, 8));
    assert!(p.iter().all(|&i| i < 10) && n.iter().all(|&i| i >= 20));
    let (p, n) = sample(&labels, 256, 0.5, &mut rng);
    assert_eq!((p.len(), n.len()), (10, 80));
    // The schedule visits every image once per epoch.
    let s = schedule(5, 12, true, 3);
    assert_eq!(s.len(), 12);
    let mut first: Vec<usize> = s[..5].iter().map(|x| x.0).collect();
    first.sort_unstable();
    assert_eq!(first, vec![0, 1, 2, 3, 4]);
    assert!(s.iter().any(|x| x.1) && s.iter().any(|x| !x.1), "some mirrored, some not");
    assert_eq!(schedule(5, 12, true, 3), s, "seeded");
}

fn scene_of(name: &str, seeds: std::ops::Range<u64>) -> Scene {
    countertop_traits::conformance::boxed_scene(name, seeds, 20..60)
}

fn small_params() -> RpnParams {
    RpnParams {
        short_side: 120,
        anchor_sizes: vec![24.0, 40.0, 64.0],
        iterations: 150,
        augment: false,
        progress: false,
        ..RpnParams::default()
    }
}

fn recall(t: &Trained, scene: &Scene, params: &RpnParams, iou: f32) -> f64 {
    let gt = scene.ground_truth.as_ref().unwrap();
    let (mut hit, mut all) = (0, 0);
    for (f, frame) in scene.frames.iter().enumerate() {
        let props = t.propose(&frame.load().unwrap().color, params).unwrap();
        assert!(props.len() as u64 <= params.budget_per_frame);
        for g in &gt.boxes_per_frame[f] {
            all += 1;
            if props.iter().any(|p| p.bbox.iou(&g.bbox) >= iou) {
                hit += 1;
            }
        }
    }
    hit as f64 / all as f64
}

#[test]
fn it_overfits_one_image_to_full_recall_with_few_proposals() {
    let scene = scene_of("one", 0..1);
    let params = RpnParams { budget_per_frame: 10, iterations: 300, ..small_params() };
    let images = training_images(&[&scene], &params).unwrap();
    assert_eq!(images.len(), 1);
    let t = train(&images, &params, 5, &Context::new(0), None).unwrap();
    let h = &t.saved.history;
    assert_eq!(h.len(), 300);
    let early: f32 = h[..10].iter().map(|s| s.loss).sum::<f32>() / 10.0;
    let late: f32 = h[h.len() - 10..].iter().map(|s| s.loss).sum::<f32>() / 10.0;
    assert!(late < 0.5 * early, "the loss falls: {early} -> {late}");
    // Its three boxes among its ten best proposals, at IoU 0.7.
    assert_eq!(recall(&t, &scene, &params, 0.7), 1.0);
    // An untrained network (one step at a tiny rate) does not find them in its ten.
    let untrained =
        train(&images, &RpnParams { iterations: 1, learning_rate: 1e-9, ..params.clone() }, 5, &Context::new(0), None)
            .unwrap();
    assert!(recall(&untrained, &scene, &params, 0.7) < 1.0);
    // Saved and read back, it proposes the same.
    let dir = tempfile::tempdir().unwrap();
    t.save(dir.path()).unwrap();
    let back = Trained::load(&dir.path().join("rpn.json")).unwrap();
    let im = scene.frames[0].load().unwrap().color.clone();
    assert_eq!(back.propose(&im, &params).unwrap(), t.propose(&im, &params).unwrap());
    assert_eq!(back.saved, t.saved);
}

#[test]
fn training_resumes_from_its_checkpoint_and_diverging_training_is_an_error() {
    let scene = scene_of("two", 0..2);
    let params = RpnParams { iterations: 6, checkpoint_every: 3, ..small_params() };
    let images = training_images(&[&scene], &params).unwrap();
    let full = train(&images, &params, 9, &Context::new(0), None).unwrap();
    let dir = tempfile::tempdir().unwrap();
    // Three steps, then the same training asked for six: it resumes at step 3.
    train(&images, &RpnParams { iterations: 3, ..params.clone() }, 9, &Context::new(0), Some(dir.path())).unwrap();
    let resumed = train(&images, &params, 9, &Context::new(0), Some(dir.path())).unwrap();
    let (a, b): (Vec<f32>, Vec<f32>) =
        (full.saved.history.iter().map(|s| s.loss).collect(), resumed.saved.history.iter().map(|s| s.loss).collect());
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() <= 1e-4 * x.abs().max(1.0), "{a:?} vs {b:?}");
    }
    // A learning rate that blows up names the step where the loss stopped being finite.
    let e =
        train(&images, &RpnParams { learning_rate: 1e6, iterations: 30, ..params.clone() }, 9, &Context::new(0), None)
            .err()
            .unwrap()
            .to_string();
    assert!(e.contains("diverged at step") && e.contains("learning_rate"), "{e}");
}

#[test]
fn bad_training_data_and_bad_models_are_refused_naming_what_is_wrong() {
    let mut s = scene_of("no_truth_here", 0..2);
    s.ground_truth = None;
    let e = training_images(&[&s], &RpnParams::default()).unwrap_err().to_string();
    assert!(e.contains("no_truth_here") && e.contains("ground truth"), "{e}");
    let mut s = scene_of("empty_kitchen", 0..2);
    s.ground_truth.as_mut().unwrap().boxes_per_frame.iter_mut().for_each(Vec::clear);
    let e = training_images(&[&s], &RpnParams::default()).unwrap_err().to_string();
    assert!(e.contains("empty_kitchen") && e.contains("no ground-truth box"), "{e}");

    // Weights of another backbone under a model file's description: refused, naming the file.
    let scene = scene_of("w", 0..1);
    let params = RpnParams { iterations: 1, ..small_params() };
    let t = train(&training_images(&[&scene], &params).unwrap(), &params, 0, &Context::new(0), None).unwrap();
    let dir = tempfile::tempdir().unwrap();
    t.save(dir.path()).unwrap();
    let path = dir.path().join("rpn.json");
    let text = std::fs::read_to_string(&path).unwrap().replace("\"alexnet_small\"", "\"alexnet\"");
    std::fs::write(&path, text).unwrap();
    let e = Trained::load(&path).unwrap_err().to_string();
    assert!(e.contains("model.safetensors") && e.contains("alexnet"), "{e}");
    let other = dir.path().join("other.json");
    std::fs::write(&other, "{\"format\": 3}").unwrap();
    let e = Trained::load(&other).unwrap_err().to_string();
    assert!(e.contains("other.json") && e.contains("not an RPN model"), "{e}");
    // A frame too small for the backbone at the input scale (the long side capped at
    // max_side = 1000 leaves it 2 pixels high).
    let e = t.propose(&Rgb8Image::new(1000, 2), &params).unwrap_err().to_string();
    assert!(e.contains("1000x2") && e.contains("backbone"), "{e}");
    // Through the registry a bad `model` is refused when the experiment is read.
    let mut r = countertop_traits::Registry::default();
    countertop_plugin_rpn::register(&mut r);
    let mut tb = toml::Table::new();
    tb.insert("kind".into(), "rpn".into());
    tb.insert("model".into(), other.display().to_string().into());
    let e = r.proposal_generators.build("proposals", &toml::Value::Table(tb)).err().unwrap().to_string();
    assert!(e.contains("proposals.model") && e.contains("other.json"), "{e}");
}

#[test]
fn conformance() {
    let mut r = countertop_traits::Registry::default();
    countertop_plugin_rpn::register(&mut r);
    countertop_plugin_ransac::register(&mut r);
    countertop_plugin_euclidean::register(&mut r);
    countertop_traits::conformance::proposal_generator(
        &r,
        "rpn",
        "budget_per_frame = 40\nshort_side = 36\niterations = 5\nanchor_sizes = [8.0, 16.0, 24.0]\nprogress = false",
        40,
        "ransac",
        "euclidean",
        &[
            ("budget_per_frame = 0", "budget_per_frame"),
            ("anchor_sizes = []", "anchor_sizes"),
            ("bg_iou = 0.8", "bg_iou"),
            ("short_side = 4", "short_side"),
            ("pretrained = \"weights.txt\"", "pretrained"),
            ("model = \"/no/such/rpn.json\"", "model"),
        ],
    );
}
