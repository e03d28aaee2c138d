//! BING: the normed gradient by hand, stage I against a brute-force scoring, learning boxes on
//! images where objects are what has edges, the conformance suite, and bad models refused.

#![allow(clippy::unwrap_used)] // tests may unwrap

use countertop_core::{Rgb8Image, Scene};
use countertop_plugin_bing::{BingParams, DIM, Model, WINDOW, normed_gradient, propose_image, stage1, train};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn grey(rows: &[&[u8]]) -> Rgb8Image {
    let mut im = Rgb8Image::new(rows[0].len() as u32, rows.len() as u32);
    for (j, r) in rows.iter().enumerate() {
        for (i, &v) in r.iter().enumerate() {
            im.put(i as u32, j as u32, [v, v, v]);
        }
    }
    im
}

#[test]
fn the_normed_gradient_is_the_hand_computed_one() {
    let mut im = grey(&[&[0, 10, 30, 60], &[0, 20, 50, 100], &[5, 5, 5, 5]]);
    // Worked out by hand from BING's gradientRGB: |I(x+1) - I(x-1)| inside, twice the
    // one-sided difference at the borders, the same down the rows, summed, clipped at 255.
    assert_eq!(normed_gradient(&im), vec![20, 50, 90, 140, 45, 55, 105, 155, 10, 30, 90, 190]);
    // One channel of pixel (3, 1) raised: the largest channel difference counts, and the sums
    // clip at 255 (row 0: 60 + 2 * 195; row 1: 2 * 205 + 55 and 235 + 25; row 2: 2 * 250).
    im.put(3, 1, [255, 100, 100]);
    assert_eq!(normed_gradient(&im), vec![20, 50, 90, 255, 45, 55, 255, 255, 10, 30, 90, 255]);
    // A one-pixel-wide image has no gradient across.
    assert_eq!(normed_gradient(&grey(&[&[0], &[100]])), vec![200, 200]);
}

fn random_image(w: u32, h: u32, seed: u64) -> Rgb8Image {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut im = Rgb8Image::new(w, h);
    for v in &mut im.data {
        *v = rng.random();
    }
    im
}

#[test]
fn stage_one_scores_every_window_as_the_dot_product_of_its_8x8_normed_gradients() {
    let im = random_image(50, 37, 3);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let w: Vec<f32> = (0..DIM).map(|_| rng.random_range(-1.0..1.0)).collect();
    let (width, height) = (16u32, 32u32);
    // No suppression, every window: the best score is the best brute-force dot product over
    // the image resized by 8/16 across and 8/32 down.
    let all = stage1(&im, &w, width, height, 0, usize::MAX);
    let (rw, rh) = ((8.0 * 50.0 / 16.0f64).round() as usize, (8.0 * 37.0 / 32.0f64).round() as usize);
    assert_eq!(all.len(), (rw - WINDOW + 1) * (rh - WINDOW + 1), "one window per position");
    let g = normed_gradient(&im.resize_bilinear(rw as u32, rh as u32));
    let mut best = f32::NEG_INFINITY;
    for y in 0..=rh - WINDOW {
        for x in 0..=rw - WINDOW {
            let mut s = 0f32;
            for dy in 0..WINDOW {
                for dx in 0..WINDOW {
                    s += w[dy * WINDOW + dx] * f32::from(g[(y + dy) * rw + x + dx]) / 255.0;
                }
            }
            best = best.max(s);
        }
    }
    assert!((all[0].score - best).abs() < 1e-4, "{} against {best}", all[0].score);
    assert!(all.windows(2).all(|p| p[0].score >= p[1].score), "best first");
    // Windows are the size asked for, inside the image.
    for s in &all {
        assert!(s.bbox.max_x <= 50.0 && s.bbox.max_y <= 37.0 && s.bbox.min_x >= 0.0 && s.bbox.min_y >= 0.0);
        assert!(s.bbox.width() <= 16.0 && s.bbox.height() <= 32.0);
    }
    // Suppression keeps no two windows within 2 cells of each other, and at most `per_size`.
    let kept = stage1(&im, &w, width, height, 2, 3);
    assert_eq!(kept.len(), 3);
    for (a, b) in kept.iter().zip(&kept[1..]).chain([(&kept[0], &kept[2])]) {
        // A cell is 16 / 8 = 2 px across and 32 / 8 = 4 px down.
        let (dx, dy) = ((a.bbox.min_x - b.bbox.min_x).abs(), (a.bbox.min_y - b.bbox.min_y).abs());
        assert!(dx > 2.0 * 2.0 || dy > 2.0 * 4.0, "{a:?} and {b:?} are within 2 cells");
    }
    // A window more than twice the image is not scored.
    assert!(stage1(&im, &w, 128, 16, 2, 10).is_empty());
}

fn scene_of(name: &str, seeds: std::ops::Range<u64>) -> Scene {
    countertop_traits::conformance::boxed_scene(name, seeds, 18..60)
}

fn recall(scene: &Scene, model: &Model, params: &BingParams, iou: f32) -> f64 {
    let gt = scene.ground_truth.as_ref().unwrap();
    let (mut hit, mut all) = (0, 0);
    for (f, frame) in scene.frames.iter().enumerate() {
        let props = propose_image(&frame.load().unwrap().color, model, params);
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
fn trained_on_boxed_images_it_finds_the_boxes_of_other_images_but_overlaps_them_loosely() {
    let training = scene_of("train", 0..12);
    let test = scene_of("test", 100..110);
    let params = BingParams { frame_stride: 1, budget_per_frame: 300, min_size_positives: 3, ..BingParams::default() };
    let model = train(&[&training], &params, 7).unwrap();
    assert_eq!(model.stage1.len(), DIM);
    assert_eq!(model.training.images, 12);
    assert_eq!(model.training.boxes, 36);
    assert!(model.training.sizes_kept >= 3 && model.sizes.len() == model.training.sizes_kept);
    // The windows come in the sizes objects come in: none taller or wider than 128 px.
    assert!(model.sizes.iter().all(|s| s.width <= 128 && s.height <= 128), "{:?}", model.sizes);
    let r = recall(&test, &model, &params, 0.5);
    assert!(r >= 0.9, "recall at IoU 0.5 with 300 proposals on unseen images: {r}");
    // As the paper finds of BING: its windows come in 36 sizes on an 8-pixel grid, so few
    // overlap an object closely: recall at IoU 0.7 is a fraction of that at 0.5.
    let r07 = recall(&test, &model, &params, 0.7);
    assert!(r07 < 0.5 * r, "recall at 0.7 is {r07} against {r} at 0.5");
    // With 30 proposals it still finds more than half.
    let few = recall(&test, &model, &BingParams { budget_per_frame: 30, ..params.clone() }, 0.5);
    assert!(few > 0.5, "30 proposals: {few}");
    // Objectness matters: the same windows ranked by a stage I that prefers no edges at all
    // (weights negated) find far fewer boxes in the first 30.
    let mut flat = model.clone();
    flat.stage1.iter_mut().for_each(|v| *v = -*v);
    for s in &mut flat.sizes {
        s.v = s.v.abs();
    }
    let worse = recall(&test, &flat, &BingParams { budget_per_frame: 30, ..params.clone() }, 0.5);
    assert!(worse + 0.25 < few, "30 proposals with negated weights: {worse} against {few}");
    // The same seed trains the same model; the model survives a save and a load.
    assert_eq!(train(&[&training], &params, 7).unwrap(), model);
    let dir = tempfile::tempdir().unwrap();
    let path = model.save(dir.path()).unwrap();
    assert_eq!(Model::load(&path).unwrap(), model);
}

#[test]
fn training_without_boxes_and_bad_models_are_refused_naming_what_is_missing() {
    let mut s = scene_of("no_boxes_here", 0..2);
    s.ground_truth = None;
    let e = train(&[&s], &BingParams::default(), 0).unwrap_err().to_string();
    assert!(e.contains("no_boxes_here") && e.contains("ground truth"), "{e}");
    let mut s = scene_of("empty_kitchen", 0..2);
    s.ground_truth.as_mut().unwrap().boxes_per_frame.iter_mut().for_each(Vec::clear);
    let e = train(&[&s], &BingParams::default(), 0).unwrap_err().to_string();
    assert!(e.contains("empty_kitchen") && e.contains("no ground-truth box"), "{e}");

    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let sizes = r#"[{"width": 16, "height": 16, "v": 1.0, "t": 0.0}]"#;
    let training = r#"{"images": 1, "boxes": 1, "positives": 1, "negatives": 1, "sizes_kept": 1}"#;
    let short = write(
        "short.json",
        &format!(
            r#"{{"format": "countertop-bing-1", "stage1": [1.0, 2.0], "sizes": {sizes}, "training": {training}}}"#
        ),
    );
    let e = Model::load(&short).unwrap_err().to_string();
    assert!(e.contains("short.json") && e.contains("stage1 has 2 weights, expected 64"), "{e}");
    let w = vec!["0.5"; 64].join(", ");
    let other = write(
        "other.json",
        &format!(r#"{{"format": "yolo", "stage1": [{w}], "sizes": {sizes}, "training": {training}}}"#),
    );
    let e = Model::load(&other).unwrap_err().to_string();
    assert!(e.contains("other.json") && e.contains("format"), "{e}");
    let e = Model::load(&write("nonsense.json", "{\"stage1\": 3}")).unwrap_err().to_string();
    assert!(e.contains("nonsense.json") && e.contains("not a BING model"), "{e}");
    let good = write(
        "good.json",
        &format!(r#"{{"format": "countertop-bing-1", "stage1": [{w}], "sizes": {sizes}, "training": {training}}}"#),
    );
    assert!(Model::load(&good).is_ok());
    // Through the registry, a bad `model` is refused when the experiment is read.
    let mut r = countertop_traits::Registry::default();
    countertop_plugin_bing::register(&mut r);
    let mut t = toml::Table::new();
    t.insert("kind".into(), "bing".into());
    t.insert("model".into(), short.display().to_string().into());
    let e = r.proposal_generators.build("proposals", &toml::Value::Table(t)).err().unwrap().to_string();
    assert!(e.contains("proposals.model") && e.contains("short.json"), "{e}");
}

#[test]
fn conformance() {
    let mut r = countertop_traits::Registry::default();
    countertop_plugin_bing::register(&mut r);
    countertop_plugin_ransac::register(&mut r);
    countertop_plugin_euclidean::register(&mut r);
    countertop_traits::conformance::proposal_generator(
        &r,
        "bing",
        "budget_per_frame = 50\nframe_stride = 1\nmin_size_positives = 1\nnegatives_per_image = 50",
        50,
        "ransac",
        "euclidean",
        &[
            ("budget_per_frame = 0", "budget_per_frame"),
            ("min_log2 = 5\nmax_log2 = 4", "max_log2"),
            ("c_stage1 = -1.0", "c_stage1"),
            ("frame_stride = 0", "frame_stride"),
            ("model = \"/no/such/bing.json\"", "model"),
            ("gradient_bits = 9", "gradient_bits"),
            ("binary_bases = 0", "binary_bases"),
        ],
    );
}

#[test]
fn the_binarised_path_scores_the_approximated_filter_on_the_truncated_gradients() {
    use countertop_plugin_bing::{BinaryFilter, stage1_binarised};
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let w: Vec<f32> = (0..DIM).map(|_| rng.random_range(-1.0..1.0)).collect();
    // Algorithm 1 by hand on the first basis: a_1 = sign(w), beta_1 = mean |w|.
    let f = BinaryFilter::new(&w, 2, 4);
    let mean_abs = w.iter().map(|v| v.abs()).sum::<f32>() / DIM as f32;
    assert!((f.bases[0].1 - mean_abs).abs() < 1e-6);
    for (i, v) in w.iter().enumerate() {
        assert_eq!(f.bases[0].0 >> i & 1 == 1, *v >= 0.0, "bit {i}");
    }
    // More bases approximate w better.
    let err = |n: u32| -> f32 {
        let a = BinaryFilter::new(&w, n, 8).approximation();
        w.iter().zip(&a).map(|(x, y)| (x - y).powi(2)).sum()
    };
    assert!(err(1) > err(2) && err(2) > err(4) && err(4) > err(8), "{} {} {} {}", err(1), err(2), err(4), err(8));
    assert_eq!(f.truncate(0b1011_0111), 0b1011_0000);

    // Every window's popcount score is the float score of the approximated filter on the
    // truncated gradients: the same best window and score.
    let im = random_image(48, 40, 9);
    let (width, height) = (16u32, 16u32);
    let bin = stage1_binarised(&im, &f, width, height, 0, usize::MAX);
    let (rw, rh) = (24usize, 20usize);
    let g = normed_gradient(&im.resize_bilinear(rw as u32, rh as u32));
    let wa = f.approximation();
    let mut best = f32::NEG_INFINITY;
    for y in 0..=rh - WINDOW {
        for x in 0..=rw - WINDOW {
            let mut s = 0f32;
            for dy in 0..WINDOW {
                for dx in 0..WINDOW {
                    s += wa[dy * WINDOW + dx] * f32::from(f.truncate(g[(y + dy) * rw + x + dx])) / 255.0;
                }
            }
            best = best.max(s);
        }
    }
    assert_eq!(bin.len(), (rw - WINDOW + 1) * (rh - WINDOW + 1));
    assert!((bin[0].score - best).abs() < 1e-3, "{} against {best}", bin[0].score);
}

#[test]
fn binarised_proposals_recall_nearly_what_the_float_path_recalls() {
    let training = scene_of("train", 0..12);
    let test = scene_of("test", 100..110);
    let params = BingParams { frame_stride: 1, budget_per_frame: 300, min_size_positives: 3, ..BingParams::default() };
    let model = train(&[&training], &params, 7).unwrap();
    let float = recall(&test, &model, &params, 0.5);
    let binary = recall(&test, &model, &BingParams { binarised: true, ..params.clone() }, 0.5);
    assert!(binary >= float - 0.1, "binarised {binary} against float {float}");
    assert!(binary >= 0.8, "{binary}");
    // With one basis and one gradient bit the approximation is coarse and the scores differ.
    let im = scene_of("one", 200..201).frames[0].load().unwrap().color.clone();
    let coarse = BingParams { binarised: true, binary_bases: 1, gradient_bits: 1, ..params.clone() };
    assert_ne!(propose_image(&im, &model, &coarse), propose_image(&im, &model, &params));
}
