//! The training-set builders on real inputs: the synthetic BigBird turntables, backgrounds and
//! kitchens of `countertop-synth` (Preset::Tiny), and a hand-made scene with known labels.

#![allow(clippy::unwrap_used)] // tests may unwrap

use countertop_core::{
    Box2, ClassId, ClassSet, DepthImage, Frame, FrameImages, FrameSource, GroundTruth, GtBox, Intrinsics, ObjectClass,
    Proposal2d, Rgb8Image, Scene,
};
use countertop_detect::{
    SceneFoldParams, TrainingSet, TurntableBackgroundParams, TurntableParams, scene_folds, turntable,
    turntable_background,
};
use countertop_synth::Preset;
use countertop_synth::turntable::{write_backgrounds, write_turntables};
use std::path::Path;
use std::sync::{Arc, OnceLock};

/// The Tiny turntables (11 objects, 5 cameras x 12 angles = 60 views) and 4 backgrounds,
/// written once for all tests of this file.
fn synth_dir() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        write_turntables(Preset::Tiny, dir.path(), || {}).unwrap();
        write_backgrounds(Preset::Tiny, 5, dir.path(), || {}).unwrap();
        dir
    })
    .path()
}

fn counts(set: &TrainingSet) -> Vec<usize> {
    set.counts.per_class.iter().map(|c| c.patches).collect()
}

fn same_patches(a: &TrainingSet, b: &TrainingSet) -> bool {
    a.patches.len() == b.patches.len()
        && a.patches.iter().zip(&b.patches).all(|(x, y)| x.label == y.label && x.image == y.image)
}

/// Fraction of pixels close to the turntable backdrop's greys (floor 235, wall 215/220).
fn backdrop_fraction(img: &Rgb8Image) -> f64 {
    let n =
        img.data.chunks(3).filter(|p| p.iter().all(|&v| (195..=250).contains(&v)) && p[0].abs_diff(p[2]) < 12).count();
    n as f64 / (img.width * img.height) as f64
}

#[test]
fn turntable_has_the_papers_3600_patches_and_is_deterministic() {
    let d = synth_dir();
    let classes = ClassSet::bigbird();
    let params = TurntableParams::default();
    let a = turntable(&d.join("BigBird"), &classes, &d.join("backgrounds"), &params, 7).unwrap();
    // 60 views x 5 crops per object, 300 background patches: 11 x 300 + 300 = 3600 (paper).
    assert_eq!(counts(&a), [vec![300; 11], vec![300]].concat());
    assert_eq!(a.counts.total, 3600);
    assert_eq!(a.counts.per_class[11].name, "background");
    let b = turntable(&d.join("BigBird"), &classes, &d.join("backgrounds"), &params, 7).unwrap();
    assert!(same_patches(&a, &b), "same seed, different patches");
    let c = turntable(&d.join("BigBird"), &classes, &d.join("backgrounds"), &params, 8).unwrap();
    assert!(!same_patches(&a, &c), "another seed gave the same patches");
    // Object crops hold the object on the backdrop; background patches come from kitchens.
    let obj: f64 = a.patches.iter().filter(|p| p.label == 3).map(|p| backdrop_fraction(&p.image)).sum::<f64>() / 300.0;
    let bg: f64 = a.patches.iter().filter(|p| p.label == 11).map(|p| backdrop_fraction(&p.image)).sum::<f64>() / 300.0;
    assert!(obj > 0.1 && obj < 0.9, "object crops: backdrop fraction {obj}");
    assert!(a.patches.iter().all(|p| p.image.width.max(p.image.height) <= params.patch_max_side));
    println!("backdrop fraction: object crops {obj:.3}, background patches {bg:.3}");
    // Fewer viewpoints: 12 views x 5 crops.
    let few = TurntableParams { viewpoints: 12, background_patches: 10, ..params };
    let s = turntable(&d.join("BigBird"), &classes, &d.join("backgrounds"), &few, 7).unwrap();
    assert_eq!(counts(&s), [vec![60; 11], vec![10]].concat());
}

#[test]
fn turntable_background_skips_the_glass_bottle_and_pastes_the_rest() {
    let d = synth_dir();
    let classes = ClassSet::bigbird();
    let params = TurntableBackgroundParams::default();
    let set = turntable_background(&d.join("BigBird"), &classes, &d.join("backgrounds"), &params, 7).unwrap();
    for m in &set.counts.masks {
        println!("{:60} coverage {:.3} pasted {}", m.name, m.coverage, m.pasted);
    }
    let glass = &set.counts.masks[0];
    assert_eq!(glass.name, "coca_cola_glass_bottle");
    assert!(!glass.pasted && glass.coverage < 0.2, "{glass:?}");
    assert!(set.counts.masks[1..].iter().all(|m| m.pasted && m.coverage >= 0.8), "{:?}", set.counts.masks);
    // Turntable's 3600 plus 60 views x 5 pastes for the 10 complete objects.
    let mut expect = vec![600; 11];
    expect[0] = 300;
    expect.push(300);
    assert_eq!(counts(&set), expect);
    assert_eq!(set.counts.total, 3600 + 3000);
    // The Turntable part is the same as `turntable`'s with the same seed...
    let plain = turntable(&d.join("BigBird"), &classes, &d.join("backgrounds"), &params.turntable, 7).unwrap();
    let n = plain.patches.len();
    assert!(set.patches[..n].iter().zip(&plain.patches).all(|(a, b)| a.image == b.image && a.label == b.label));
    // ...and the pasted patches have the backdrop replaced by kitchen pixels.
    let frac = |ps: &[countertop_traits::Patch]| {
        let v: Vec<f64> = ps.iter().filter(|p| p.label == 5).map(|p| backdrop_fraction(&p.image)).collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let (crops, pasted) = (frac(&set.patches[..n]), frac(&set.patches[n..]));
    println!("backdrop fraction of class 5: crops {crops:.3}, pasted {pasted:.3}");
    assert!(pasted < 0.5 * crops, "pasted {pasted} vs crops {crops}");
    let again = turntable_background(&d.join("BigBird"), &classes, &d.join("backgrounds"), &params, 7).unwrap();
    assert!(same_patches(&set, &again));
}

#[test]
fn missing_inputs_are_clear_errors() {
    let d = synth_dir();
    let mut classes = ClassSet::bigbird();
    classes.add(ObjectClass { name: "no_such_object".into(), evaluated: true, transparent: false });
    let e = turntable(&d.join("BigBird"), &classes, &d.join("backgrounds"), &TurntableParams::default(), 1)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no_such_object") && e.contains("no folder"), "{e}");
    let e = turntable(&d.join("BigBird"), &ClassSet::bigbird(), &d.join("BigBird"), &TurntableParams::default(), 1)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no background images"), "{e}");
    let bad = TurntableParams { crop_scale: [0.5, 1.0], ..Default::default() };
    let e =
        turntable(&d.join("BigBird"), &ClassSet::bigbird(), &d.join("backgrounds"), &bad, 1).unwrap_err().to_string();
    assert!(e.contains("turntable.crop_scale"), "{e}");
}

/// 12 frames of 100x80, frame `f` filled with red `10 f`; a red bull box and a bowl (clutter)
/// box in every frame.
fn hand_scene() -> (Scene, Vec<Vec<Proposal2d>>) {
    let mut classes = ClassSet::default();
    let red_bull = classes.add(ObjectClass { name: "red_bull".into(), evaluated: true, transparent: false });
    let bowl = classes.add(ObjectClass { name: "bowl".into(), evaluated: false, transparent: false });
    let k = Intrinsics::pinhole(100, 80, 100.0, 100.0, 50.0, 40.0);
    let mut frames = Vec::new();
    let mut boxes = Vec::new();
    let mut proposals = Vec::new();
    let p = |x0, y0, x1, y1| Proposal2d { bbox: Box2::new(x0, y0, x1, y1), score: 1.0, proposal3d: None };
    for f in 0..12u8 {
        let mut color = Rgb8Image::new(100, 80);
        color.data.chunks_mut(3).for_each(|px| px[0] = 10 * f);
        frames.push(Frame {
            name: format!("rgb_{}", f + 1),
            intrinsics: k.clone(),
            world_from_camera: None,
            source: FrameSource::InMemory(Arc::new(FrameImages { color, depth: DepthImage::new(100, 80) })),
        });
        boxes.push(vec![
            GtBox { instance: 1, class: red_bull, bbox: Box2::new(10., 10., 40., 50.), visible_fraction: None },
            GtBox { instance: 2, class: bowl, bbox: Box2::new(60., 10., 90., 40.), visible_fraction: None },
        ]);
        proposals.push(vec![
            p(13., 10., 43., 50.), // IoU 1080/1320 = 0.82 with the red bull: red bull
            p(25., 10., 55., 50.), // IoU 600/1800 = 0.33: ignored
            p(60., 10., 90., 40.), // on the bowl, not an object of interest: background
            p(0., 60., 20., 80.),  // nothing: background
        ]);
    }
    let scene = Scene {
        name: "hand".into(),
        frames,
        classes,
        ground_truth: Some(GroundTruth { objects: Vec::new(), boxes_per_frame: boxes }),
        sparse: None,
        source_dir: None,
        poses_metric: true,
    };
    (scene, proposals)
}

#[test]
fn scene_folds_label_as_rcnn_every_tenth_frame() {
    let (scene, proposals) = hand_scene();
    let classes = ClassSet::bigbird(); // red_bull is label 10, background 11
    let params = SceneFoldParams::default();
    let set = scene_folds(&[(&scene, &proposals)], &classes, &params, 3).unwrap();
    // Frames 0 and 10: per frame the GT red bull and one proposal are red bull, two proposals
    // background, one ignored.
    let mut expect = vec![0; 12];
    expect[10] = 4;
    expect[11] = 4;
    assert_eq!(counts(&set), expect);
    assert_eq!(set.counts.ignored_proposals, 2);
    // Patches come from frames 0 and 10 only (red 0 or 100), with 16 px of context at 227:
    // the 30x40 GT box becomes 34.9 x 46.6 -> 36 x 48 whole pixels (floor/ceil of the edges).
    assert!(set.patches.iter().all(|p| p.image.data.chunks(3).all(|px| px[0] == 0 || px[0] == 100)));
    assert!(set.patches.iter().any(|p| p.image.data[0] == 100));
    let gt_patch = &set.patches[0];
    assert_eq!((gt_patch.label, gt_patch.image.width, gt_patch.image.height), (10, 36, 48));
    // Without the GT boxes, and with at most one background patch.
    let p2 = SceneFoldParams { include_ground_truth: false, max_background: Some(1), ..params.clone() };
    let small = scene_folds(&[(&scene, &proposals)], &classes, &p2, 3).unwrap();
    assert_eq!((small.counts.per_class[10].patches, small.counts.per_class[11].patches), (2, 1));
    // Every frame.
    let p3 = SceneFoldParams { frame_step: 1, ..params.clone() };
    assert_eq!(scene_folds(&[(&scene, &proposals)], &classes, &p3, 3).unwrap().counts.total, 12 * 4);
    // A proposal list per frame is required.
    let e = scene_folds(&[(&scene, &proposals[..5])], &classes, &params, 3).unwrap_err().to_string();
    assert!(e.contains("scene hand") && e.contains("5 proposal lists"), "{e}");
    let _ = ClassId(0);
}

#[test]
fn scene_folds_on_a_synthetic_kitchen() {
    let synth = countertop_synth::generate(Preset::Tiny, 11);
    let scene = countertop_synth::to_scene(&synth[0]);
    let gt = scene.ground_truth.as_ref().unwrap();
    // Proposals: each GT box, the box shifted by a tenth of its width, and a corner box.
    let proposals: Vec<Vec<Proposal2d>> = gt
        .boxes_per_frame
        .iter()
        .map(|bs| {
            let mut v: Vec<Proposal2d> = bs
                .iter()
                .flat_map(|b| {
                    let s = 0.1 * b.bbox.width();
                    [b.bbox, Box2::new(b.bbox.min_x + s, b.bbox.min_y, b.bbox.max_x + s, b.bbox.max_y)]
                })
                .map(|bbox| Proposal2d { bbox, score: 1.0, proposal3d: None })
                .collect();
            v.push(Proposal2d { bbox: Box2::new(0.0, 0.0, 12.0, 12.0), score: 1.0, proposal3d: None });
            v
        })
        .collect();
    let classes = ClassSet::bigbird();
    let set = scene_folds(&[(&scene, &proposals)], &classes, &SceneFoldParams::default(), 1).unwrap();
    // Frames 0 and 10 of 12. Evaluated objects in those frames, by name.
    let evaluated: usize = [0usize, 10]
        .iter()
        .map(|&f| {
            gt.boxes_per_frame[f]
                .iter()
                .filter(|b| classes.id_of(&scene.classes.classes[b.class.0 as usize].name).is_some())
                .count()
        })
        .sum();
    assert!(evaluated > 0, "the Tiny kitchen shows no evaluated object in frames 0 and 10");
    let objects: usize = set.counts.per_class[..11].iter().map(|c| c.patches).sum();
    // Each evaluated GT box gives itself (GT), its own proposal (IoU 1) and, unless another box
    // overlaps it more, its shifted copy (IoU 0.82): at least 2 per box.
    assert!(objects >= 2 * evaluated && objects <= 3 * evaluated, "{objects} object patches for {evaluated} boxes");
    assert!(set.counts.per_class[11].patches >= 2, "the corner boxes are background");
    assert_eq!(set.counts.total, set.patches.len());
    println!("synthetic kitchen fold: {:?}", set.counts);
}
