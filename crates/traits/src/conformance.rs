//! The conformance suite: what every plugin of a trait must do, whatever else it does. Each
//! plugin crate calls the function of its trait from its tests, with a registry holding its
//! kinds, so a new plugin is checked against the same contract as the built-in ones:
//!
//! ```ignore
//! #[test]
//! fn conformance() {
//!     let mut r = countertop_traits::Registry::default();
//!     register(&mut r);
//!     countertop_traits::conformance::clusterer(&r, "my_clusterer", &[("min_points = -1", "min_points")]);
//! }
//! ```
//!
//! Every function panics with a message naming the kind and the broken rule (they are test
//! helpers). `invalid` lists parameter tables (TOML, below `kind`) that must be refused, with
//! a fragment of the field the error must name.

use crate::{
    Classifier, Clusterer, Context, DatasetSource, Patch, PlaneDetector, PoseSource, ProposalGenerator, ProposalInput,
    Registry,
};
use countertop_core::{
    Box2, ClassId, ClassSet, DepthImage, Frame, FrameImages, FrameSource, GroundTruth, GtBox, GtObject, Intrinsics,
    ObjectClass, PointCloud, Pose, Rgb8Image, Scene,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

fn table(kind: &str, params: &str) -> toml::Value {
    let mut t: toml::Table = toml::from_str(params).unwrap_or_else(|e| panic!("{kind}: test table {params:?}: {e}"));
    t.insert("kind".into(), toml::Value::String(kind.into()));
    toml::Value::Table(t)
}

/// Each of `invalid` (a parameter table below `kind = kind`, a fragment of the field its
/// error must name) is refused by `build`.
pub fn refuses<T: ?Sized>(
    kind: &str,
    invalid: &[(&str, &str)],
    build: impl Fn(&toml::Value) -> Result<crate::Built<T>, crate::ConfigError>,
) {
    check_invalid(kind, invalid, build)
}

fn check_invalid<T: ?Sized>(
    kind: &str,
    invalid: &[(&str, &str)],
    build: impl Fn(&toml::Value) -> Result<crate::Built<T>, crate::ConfigError>,
) {
    for (params, field) in invalid {
        match build(&table(kind, params)) {
            Ok(_) => panic!("{kind}: the parameters {params:?} were accepted"),
            Err(e) => assert!(
                e.field().contains(field),
                "{kind}: {params:?} was refused naming `{}`, not `{field}`",
                e.field()
            ),
        }
    }
}

/// Two separated blobs, a floor and a wall: a cloud for clusterers and plane detectors.
pub fn test_cloud() -> PointCloud {
    let mut pts = Vec::new();
    for i in 0..40 {
        for j in 0..40 {
            pts.push([i as f32 * 0.025, j as f32 * 0.025, ((i * 7 + j * 13) % 5) as f32 * 0.0005]);
        }
    }
    for i in 0..40 {
        for k in 0..24 {
            pts.push([i as f32 * 0.025, 1.2, 0.05 + k as f32 * 0.025]);
        }
    }
    for (c, centre) in [[0.3f32, 0.3, 0.2], [0.7, 0.6, 0.2]].iter().enumerate() {
        for k in 0..150 {
            let f = k as f32;
            pts.push([
                centre[0] + 0.02 * (f * 0.37 + c as f32).sin(),
                centre[1] + 0.02 * (f * 0.71).cos(),
                centre[2] + 0.02 * (f * 0.13).sin(),
            ]);
        }
    }
    PointCloud::from_positions(pts)
}

/// A clusterer: builds with its defaults, refuses `invalid`, gives one label per point with
/// ids `0..k` without gaps, an empty result for an empty cloud, a label for a lone point or
/// none, an error for a radius that is not positive, and the same labels for the same seed.
pub fn clusterer(registry: &Registry, kind: &str, invalid: &[(&str, &str)]) {
    let c =
        registry.clusterers.build("clusterer", &table(kind, "")).unwrap_or_else(|e| panic!("{kind}: defaults: {e}"));
    check_invalid(kind, invalid, |t| registry.clusterers.build("clusterer", t));
    let c: &dyn Clusterer = c.plugin.as_ref();
    assert_eq!(c.name(), kind, "name() must be the kind");
    let ctx = Context::new(7);
    assert!(c.cluster(&PointCloud::default(), 0.05, &ctx).unwrap_or_else(|e| panic!("{kind}: empty: {e}")).is_empty());
    let one = c.cluster(&PointCloud::from_positions(vec![[0.1, 0.2, 0.3]]), 0.05, &ctx);
    assert_eq!(one.unwrap_or_else(|e| panic!("{kind}: one point: {e}")).len(), 1, "{kind}: one label for one point");
    for r in [0.0, -0.1, f32::NAN] {
        assert!(
            c.cluster(&PointCloud::from_positions(vec![[0.0; 3]]), r, &ctx).is_err(),
            "{kind}: radius {r} accepted"
        );
    }
    let cloud = test_cloud();
    let labels = c.cluster(&cloud, 0.05, &ctx).unwrap_or_else(|e| panic!("{kind}: {e}"));
    assert_eq!(labels.len(), cloud.len(), "{kind}: one label per point");
    let k = labels.iter().flatten().map(|&l| l + 1).max().unwrap_or(0);
    for id in 0..k {
        assert!(labels.contains(&Some(id)), "{kind}: cluster ids must be 0..{k} without gaps, {id} is missing");
    }
    assert_eq!(labels, c.cluster(&cloud, 0.05, &ctx).unwrap_or_default(), "{kind}: not deterministic for one seed");
}

/// A plane detector: defaults build, `invalid` refused; empty and one-point clouds give no
/// plane; planes come largest first, with unit normals, ascending unique inliers in range,
/// each point in at most one plane; the same seed gives the same planes.
pub fn plane_detector(registry: &Registry, kind: &str, invalid: &[(&str, &str)]) {
    let d =
        registry.plane_detectors.build("planes", &table(kind, "")).unwrap_or_else(|e| panic!("{kind}: defaults: {e}"));
    check_invalid(kind, invalid, |t| registry.plane_detectors.build("planes", t));
    let d: &dyn PlaneDetector = d.plugin.as_ref();
    assert_eq!(d.name(), kind, "name() must be the kind");
    let ctx = Context::new(3);
    assert!(d.detect(&PointCloud::default(), &ctx).unwrap_or_else(|e| panic!("{kind}: empty: {e}")).is_empty());
    let one = d
        .detect(&PointCloud::from_positions(vec![[0.0; 3]]), &ctx)
        .unwrap_or_else(|e| panic!("{kind}: one point: {e}"));
    assert!(one.is_empty(), "{kind}: a plane in one point");
    let cloud = test_cloud();
    let planes = d.detect(&cloud, &ctx).unwrap_or_else(|e| panic!("{kind}: {e}"));
    let mut seen = vec![false; cloud.len()];
    for (k, p) in planes.iter().enumerate() {
        let n = p.normal.iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!((n - 1.0).abs() < 1e-3, "{kind}: plane {k}'s normal has length {n}");
        assert!(p.inliers.windows(2).all(|w| w[0] < w[1]), "{kind}: plane {k}'s inliers are not ascending and unique");
        for &i in &p.inliers {
            let s = seen.get_mut(i as usize).unwrap_or_else(|| panic!("{kind}: inlier {i} out of range"));
            assert!(!*s, "{kind}: point {i} is in two planes");
            *s = true;
        }
        if k > 0 {
            assert!(planes[k - 1].inliers.len() >= p.inliers.len(), "{kind}: planes not sorted largest first");
        }
    }
    assert_eq!(planes, d.detect(&cloud, &ctx).unwrap_or_default(), "{kind}: not deterministic for one seed");
}

/// Frames of a box on a floor seen from above (`width` x `height`, the box's top 0.3 m under
/// the camera, the floor 0.6 m), each shifted sideways: a scene for proposal generators and
/// pose sources, with its fused cloud.
pub fn test_scene(frames: usize) -> (Scene, PointCloud) {
    let (w, h) = (48u32, 36u32);
    let k = Intrinsics::pinhole(w, h, 40.0, 40.0, 23.5, 17.5);
    let mut out = Vec::new();
    let mut pts = Vec::new();
    for f in 0..frames {
        let shift = f as f64 * 0.02;
        // Camera looking down the world's -z (its z forward), from 0.6 m above the floor.
        let pose = Pose::from_rotation_rows_translation(
            [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
            [shift, 0.0, 0.6],
        );
        let mut color = Rgb8Image::new(w, h);
        let mut depth = DepthImage::new(w, h);
        for j in 0..h {
            for i in 0..w {
                let x = (i as f64 - k.cx) / k.fx;
                let y = (j as f64 - k.cy) / k.fy;
                // The box: |world x| < 0.08, |world y| < 0.08 at height 0.3.
                let on_box = |z: f64| ((x * z + shift).abs() < 0.08) && ((y * z).abs() < 0.08);
                let (z, rgb) = if on_box(0.3) { (0.3, [200, 40, 40]) } else { (0.6, [90, 90, 90]) };
                depth.depth_m[(j * w + i) as usize] = z as f32;
                color.put(i, j, rgb);
                if f == 0 {
                    let p = pose.transform_point([x * z, y * z, z]);
                    pts.push(p.map(|v| v as f32));
                }
            }
        }
        out.push(Frame {
            name: format!("frame_{f}"),
            intrinsics: k.clone(),
            world_from_camera: Some(pose),
            source: FrameSource::InMemory(Arc::new(FrameImages { color, depth })),
        });
    }
    let mut classes = ClassSet::default();
    classes.add(ObjectClass { name: "box".into(), evaluated: true, transparent: false });
    let scene = Scene {
        name: "conformance".into(),
        frames: out,
        classes,
        ground_truth: None,
        sparse: None,
        source_dir: None,
        poses_metric: true,
    };
    (scene, PointCloud::from_positions(pts))
}

/// A proposal generator built from `params` (TOML below `kind`): `invalid` refused; one entry
/// per frame; every box inside the image, not empty, at most `budget` per frame; 3D indices in
/// range; the same seed gives the same proposals. `planes` and `clusters` are the kinds of
/// `registry` it is given (say `ransac` and `euclidean`).
pub fn proposal_generator(
    registry: &Registry,
    kind: &str,
    params: &str,
    budget: usize,
    planes: &str,
    clusters: &str,
    invalid: &[(&str, &str)],
) {
    let g =
        registry.proposal_generators.build("proposals", &table(kind, params)).unwrap_or_else(|e| panic!("{kind}: {e}"));
    check_invalid(kind, invalid, |t| registry.proposal_generators.build("proposals", t));
    let p = registry.plane_detectors.build("planes", &table(planes, "")).unwrap_or_else(|e| panic!("{planes}: {e}"));
    let c = registry.clusterers.build("clusterer", &table(clusters, "")).unwrap_or_else(|e| panic!("{clusters}: {e}"));
    assert_eq!(g.plugin.name(), kind, "name() must be the kind");
    let (scene, fused) = test_scene(3);
    let input = ProposalInput {
        scene: &scene,
        fused_in_world: Some(&fused),
        plane_detector: p.plugin.as_ref(),
        clusterer: c.plugin.as_ref(),
    };
    let ctx = Context::new(11);
    // A learned generator is trained on the scene (its box drawn where the frames show it red)
    // and read back from the folder it wrote: what the runner does per fold.
    let mut scene_with_boxes = scene.clone();
    scene_with_boxes.ground_truth = Some(red_boxes(&scene));
    let dir = std::env::temp_dir().join(format!("countertop-conformance-{kind}-{}", std::process::id()));
    let trained;
    let g: &dyn ProposalGenerator = match g.plugin.learned() {
        Some(learner) => {
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
            learner
                .train(&[&scene_with_boxes], &dir, &ctx)
                .unwrap_or_else(|e| panic!("{kind}: training on the boxed test scene: {e}"));
            let first = learner.trained(&dir).unwrap_or_else(|e| panic!("{kind}: reading its model back: {e}"));
            trained = learner.trained(&dir).unwrap_or_else(|e| panic!("{kind}: reading its model back: {e}"));
            let (a, b) = (first.propose(&input, &ctx), trained.propose(&input, &ctx));
            let (a, b) = (a.unwrap_or_else(|e| panic!("{kind}: {e}")), b.unwrap_or_else(|e| panic!("{kind}: {e}")));
            assert_eq!(a.per_frame, b.per_frame, "{kind}: a model read twice proposes differently");
            assert!(
                trained.learned().is_none(),
                "{kind}: a trained generator still says it must be trained (learned() is Some)"
            );
            trained.as_ref()
        }
        None => g.plugin.as_ref(),
    };
    let set = g.propose(&input, &ctx).unwrap_or_else(|e| panic!("{kind}: {e}"));
    assert_eq!(set.per_frame.len(), scene.frames.len(), "{kind}: one entry per frame");
    for (f, props) in set.per_frame.iter().enumerate() {
        assert!(props.len() <= budget, "{kind}: frame {f} has {} proposals, over the budget {budget}", props.len());
        for p in props {
            let b = p.bbox;
            assert!(b.width() > 0.0 && b.height() > 0.0, "{kind}: an empty box {b:?}");
            assert!(
                b.min_x >= 0.0 && b.min_y >= 0.0 && b.max_x <= 48.0 && b.max_y <= 36.0,
                "{kind}: {b:?} outside the image"
            );
            if let Some(k) = p.proposal3d {
                assert!((k as usize) < set.proposals3d.len(), "{kind}: 3D index {k} out of range");
            }
        }
    }
    let again = g.propose(&input, &ctx).unwrap_or_else(|e| panic!("{kind}: {e}"));
    assert_eq!(set.per_frame, again.per_frame, "{kind}: not deterministic for one seed");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The test scene's ground truth: per frame, the box around its red pixels (the box).
fn red_boxes(scene: &Scene) -> GroundTruth {
    let boxes_per_frame = scene
        .frames
        .iter()
        .map(|f| {
            let Ok(images) = f.load() else { return Vec::new() };
            let c = &images.color;
            let red: Vec<(u32, u32)> = (0..c.height)
                .flat_map(|j| (0..c.width).map(move |i| (i, j)))
                .filter(|&(i, j)| c.get(i, j) == [200, 40, 40])
                .collect();
            let (Some(x0), Some(x1)) = (red.iter().map(|p| p.0).min(), red.iter().map(|p| p.0).max()) else {
                return Vec::new();
            };
            let (y0, y1) = (red.iter().map(|p| p.1).min().unwrap_or(0), red.iter().map(|p| p.1).max().unwrap_or(0));
            vec![GtBox {
                instance: 0,
                class: ClassId(0),
                bbox: Box2::from_pixel_range(x0, y0, x1, y1),
                visible_fraction: Some(1.0),
            }]
        })
        .collect();
    GroundTruth {
        objects: vec![GtObject { instance: 0, class: ClassId(0), segment_in_world_m: Vec::new() }],
        boxes_per_frame,
    }
}

/// A pose source on the test scene: one entry per frame, the same twice.
pub fn pose_source(registry: &Registry, kind: &str, params: &str, invalid: &[(&str, &str)]) {
    let s = registry.pose_sources.build("poses", &table(kind, params)).unwrap_or_else(|e| panic!("{kind}: {e}"));
    check_invalid(kind, invalid, |t| registry.pose_sources.build("poses", t));
    let s: &dyn PoseSource = s.plugin.as_ref();
    assert_eq!(s.name(), kind, "name() must be the kind");
    let (scene, _) = test_scene(3);
    let ctx = Context::new(5);
    let est = s.estimate(&scene, &ctx).unwrap_or_else(|e| panic!("{kind}: {e}"));
    assert_eq!(est.world_from_camera.len(), scene.frames.len(), "{kind}: one entry per frame");
    let again = s.estimate(&scene, &ctx).unwrap_or_else(|e| panic!("{kind}: {e}"));
    assert_eq!(est.world_from_camera, again.world_from_camera, "{kind}: not deterministic for one seed");
}

/// Patches of two classes (red, blue squares) and background (grey noise).
pub fn test_patches() -> (ClassSet, Vec<Patch>) {
    let mut classes = ClassSet::default();
    classes.add(ObjectClass { name: "red".into(), evaluated: true, transparent: false });
    classes.add(ObjectClass { name: "blue".into(), evaluated: true, transparent: false });
    let mut patches = Vec::new();
    for k in 0..12u32 {
        for label in 0..3usize {
            let side = 20 + (k % 5) * 3;
            let mut img = Rgb8Image::new(side, side);
            for j in 0..side {
                for i in 0..side {
                    let n = ((i * 31 + j * 17 + k * 7) % 23) as u8;
                    let rgb = match label {
                        0 => [200 + n, 30 + n, 30],
                        1 => [30, 40 + n, 200 + n],
                        _ => [100 + 3 * n, 100 + 2 * n, 100 + n],
                    };
                    img.put(i, j, rgb);
                }
            }
            patches.push(Patch { image: img, label });
        }
    }
    (classes, patches)
}

/// A classifier built from `params`: `invalid` refused; `score` before `fit` and `fit` on no
/// patches or a bad label are errors; scores have `classes + 1` finite values per patch; the
/// same seed gives the same scores; and, when it can be saved, a classifier loaded from what
/// `save` wrote scores exactly (to the bit) as the saved one, and loading nothing is an error.
pub fn classifier(registry: &Registry, kind: &str, params: &str, invalid: &[(&str, &str)]) {
    let build = || -> Box<dyn Classifier> {
        registry.classifiers.build("classifier", &table(kind, params)).unwrap_or_else(|e| panic!("{kind}: {e}")).plugin
    };
    check_invalid(kind, invalid, |t| registry.classifiers.build("classifier", t));
    let (classes, patches) = test_patches();
    let tests: Vec<Rgb8Image> = patches.iter().step_by(5).map(|p| p.image.clone()).collect();
    let mut c = build();
    assert_eq!(c.name(), kind, "name() must be the kind");
    assert!(c.score(&tests).is_err(), "{kind}: score before fit must be an error");
    let ctx = Context::new(13);
    assert!(c.fit(&classes, &[], &ctx).is_err(), "{kind}: fit on no patches must be an error");
    let bad = vec![Patch { image: patches[0].image.clone(), label: 9 }];
    assert!(c.fit(&classes, &bad, &ctx).is_err(), "{kind}: a label beyond the classes must be an error");
    c.fit(&classes, &patches, &ctx).unwrap_or_else(|e| panic!("{kind}: fit: {e}"));
    let scores = c.score(&tests).unwrap_or_else(|e| panic!("{kind}: score: {e}"));
    assert_eq!(scores.len(), tests.len(), "{kind}: one score vector per patch");
    assert!(scores.iter().all(|s| s.len() == classes.len() + 1 && s.iter().all(|v| v.is_finite())), "{kind}: scores");
    let mut d = build();
    d.fit(&classes, &patches, &ctx).unwrap_or_else(|e| panic!("{kind}: fit: {e}"));
    assert_eq!(scores, d.score(&tests).unwrap_or_default(), "{kind}: not deterministic for one seed");
    if c.can_save() {
        let dir = std::env::temp_dir().join(format!("countertop-conformance-{kind}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        c.save(&dir).unwrap_or_else(|e| panic!("{kind}: save: {e}"));
        let mut l = build();
        l.load(&classes, &dir).unwrap_or_else(|e| panic!("{kind}: load: {e}"));
        let back = l.score(&tests).unwrap_or_default();
        let bits = |s: &[Vec<f32>]| s.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&scores), bits(&back), "{kind}: the loaded classifier scores differently");
        let empty = dir.join("empty");
        let _ = std::fs::create_dir_all(&empty);
        assert!(build().load(&classes, &empty).is_err(), "{kind}: loading from an empty folder must be an error");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// A dataset source built from `params`: `invalid` refused; its scenes named once each, the
/// same twice; each loads with at most `max_frames` frames, ground truth (if any) a list per
/// frame; an unknown scene is an error.
pub fn dataset(registry: &Registry, kind: &str, params: &str, invalid: &[(&str, &str)]) {
    let d = registry.datasets.build("dataset", &table(kind, params)).unwrap_or_else(|e| panic!("{kind}: {e}"));
    check_invalid(kind, invalid, |t| registry.datasets.build("dataset", t));
    let d: &dyn DatasetSource = d.plugin.as_ref();
    assert_eq!(d.name(), kind, "name() must be the kind");
    let names = d.scenes().unwrap_or_else(|e| panic!("{kind}: scenes: {e}"));
    assert!(!names.is_empty(), "{kind}: no scenes");
    let mut unique = names.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), names.len(), "{kind}: a scene named twice");
    assert_eq!(names, d.scenes().unwrap_or_default(), "{kind}: scenes() changed between calls");
    let ctx = Context::new(0);
    for n in &names {
        let s = d.load(n, Some(2), &ctx).unwrap_or_else(|e| panic!("{kind}: scene {n}: {e}")).scene;
        assert!(
            !s.frames.is_empty() && s.frames.len() <= 2,
            "{kind}: scene {n} has {} frames (max_frames 2)",
            s.frames.len()
        );
        if let Some(gt) = &s.ground_truth {
            assert_eq!(gt.boxes_per_frame.len(), s.frames.len(), "{kind}: scene {n}: ground truth per frame");
        }
    }
    assert!(d.load("no such scene", None, &ctx).is_err(), "{kind}: an unknown scene loaded");
}

/// A `w x h` image of three solid rectangles (sides drawn from `sides`, apart from each other)
/// on a smooth background, and their boxes: images where what has strong edges is an object,
/// for learned 2D proposal generators. The same `seed` gives the same image.
pub fn boxed_image(seed: u64, w: u32, h: u32, sides: std::ops::Range<u32>) -> (Rgb8Image, Vec<Box2>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut im = Rgb8Image::new(w, h);
    let (a, b) = (rng.random_range(60..120u32), rng.random_range(60..120u32));
    for j in 0..h {
        for i in 0..w {
            let v = (a + (i * 40 / w) + (j * b / 2 / h)) as u8;
            im.put(i, j, [v, v.saturating_add(5), v.saturating_sub(5)]);
        }
    }
    let mut boxes: Vec<Box2> = Vec::new();
    while boxes.len() < 3 {
        let (bw, bh) = (rng.random_range(sides.clone()), rng.random_range(sides.clone()));
        let (x0, y0) = (rng.random_range(0..w - bw), rng.random_range(0..h - bh));
        let b = Box2::from_pixel_range(x0, y0, x0 + bw - 1, y0 + bh - 1);
        if boxes.iter().any(|o| o.intersection(&b).is_some()) {
            continue;
        }
        let c = [rng.random_range(0..40u8), rng.random_range(180..255u8), rng.random_range(0..255u8)];
        for j in y0..y0 + bh {
            for i in x0..x0 + bw {
                im.put(i, j, c);
            }
        }
        boxes.push(b);
    }
    (im, boxes)
}

/// A scene of [`boxed_image`]s of 160x120 pixels, one frame per seed, with their boxes as
/// ground truth (class `block`).
pub fn boxed_scene(name: &str, seeds: std::ops::Range<u64>, sides: std::ops::Range<u32>) -> Scene {
    let mut frames = Vec::new();
    let mut boxes_per_frame = Vec::new();
    for s in seeds {
        let (color, boxes) = boxed_image(s, 160, 120, sides.clone());
        let (w, h) = (color.width, color.height);
        frames.push(Frame {
            name: format!("frame_{s}"),
            intrinsics: Intrinsics::pinhole(w, h, 100.0, 100.0, 80.0, 60.0),
            world_from_camera: None,
            source: FrameSource::InMemory(Arc::new(FrameImages { color, depth: DepthImage::new(w, h) })),
        });
        boxes_per_frame.push(
            boxes
                .into_iter()
                .enumerate()
                .map(|(k, bbox)| GtBox { instance: k as u32, class: ClassId(0), bbox, visible_fraction: Some(1.0) })
                .collect(),
        );
    }
    let mut classes = ClassSet::default();
    classes.add(ObjectClass { name: "block".into(), evaluated: true, transparent: false });
    Scene {
        name: name.into(),
        frames,
        classes,
        ground_truth: Some(GroundTruth { objects: Vec::new(), boxes_per_frame }),
        sparse: None,
        source_dir: None,
        poses_metric: true,
    }
}
