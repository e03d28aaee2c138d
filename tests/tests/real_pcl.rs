//! Real Kinect frames from PCL's test data (tests/real/pcl/, BSD licence): the PCD and TIFF
//! readers on files no one here wrote, and `experiments/real/pcl.toml` end to end against
//! the hand-drawn boxes.

use countertop_core::{Frame, pcd};
use countertop_datasets::rgbd_folder::{FolderOptions, load_scene};
use countertop_runner::{RunOptions, builtin_registry, run};
use std::path::PathBuf;

fn real() -> PathBuf {
    countertop_tests::workspace().join("tests/real/pcl")
}

fn valid_depth(f: &Frame) -> usize {
    f.load().unwrap().depth.depth_m.iter().filter(|d| **d > 0.0).count()
}

#[test]
fn pcl_clouds_and_tiffs_read_as_pcl_wrote_them() {
    let opts = FolderOptions { intrinsics: None, depth_units_per_m: 1000.0, max_frames: None };
    // Points with a finite position: the counts Open3D 0.20 reads from the same files
    // (`o3d.t.io.read_point_cloud`, np.isfinite(z).sum()).
    // PCL's OpenNI grabbers projected with the Kinect's nominal 525 px and the image centre,
    // (319.5, 239.5) or (320, 240) by version.
    for (scene, points, centre) in [("floor_bottles", 241_407, 319.5), ("office", 254_456, 320.0)] {
        let (s, notes) = load_scene(&real().join(scene), &opts).unwrap();
        assert_eq!(s.frames.len(), 1);
        let k = &s.frames[0].intrinsics;
        assert_eq!((k.width, k.height), (640, 480));
        for (got, want) in [(k.fx, 525.0), (k.fy, 525.0), (k.cx, centre), (k.cy, centre - 80.0)] {
            assert!((got - want).abs() < 0.05, "{scene}: {k:?}");
        }
        assert!(notes.found.iter().any(|n| n.contains("recovered from the organized grid")), "{notes:?}");
        assert_eq!(valid_depth(&s.frames[0]), points, "{scene}");
        let cloud = pcd::read(&real().join(scene).join(format!("{}.pcd", s.frames[0].name))).unwrap();
        assert_eq!(cloud.header.data, pcd::PcdData::BinaryCompressed);
    }
    // office1.pcd's VIEWPOINT is rotated 180 degrees about x while its points are in the
    // camera's frame (z > 0): the depth is the points' z as stored.
    let (s, _) = load_scene(&real().join("office"), &opts).unwrap();
    let depth = s.frames[0].load().unwrap().depth.clone();
    assert!((depth.get(300, 200).unwrap() - 5.125).abs() < 1e-3);

    // The TIFF pair: 8-bit RGB and 16-bit millimetres, the camera from the grabber's XML.
    let (s, notes) = load_scene(&real().join("floor_laptop"), &opts).unwrap();
    let k = &s.frames[0].intrinsics;
    assert_eq!((k.fx, k.fy, k.cx, k.cy), (525.0, 525.0, 320.0, 240.0));
    assert!(notes.found.iter().any(|n| n.contains(".xml")), "{notes:?}");
    let images = s.frames[0].load().unwrap();
    let max = images.depth.depth_m.iter().cloned().fold(0.0f32, f32::max);
    assert!((max - 1.713).abs() < 1e-6, "the file's largest value is 1713 mm: {max}");
    assert_eq!((images.color.width, images.color.height), (640, 480));
    // The boxes: 6 objects, the flat and the no-depth ones flagged.
    let gt = s.ground_truth.as_ref().unwrap();
    assert_eq!(gt.boxes_per_frame[0].len(), 6);
}

#[test]
fn the_real_pcl_experiment_scores_the_hand_drawn_boxes() {
    let (results, dir, _tmp) = run_real_on("tests/real/pcl");
    let p = &results["proposals"];
    for method in ["single_view", "selective_search"] {
        let rep = &p[method];
        // 23 boxes are evaluated: 25 objects less the two flat ones; each its own class.
        let boxes: u64 = rep["gt_boxes"].as_object().unwrap().values().map(|v| v.as_u64().unwrap()).sum();
        assert_eq!(boxes, 23, "{method}: {rep}");
        assert!(rep["proposals_per_frame"].as_f64().unwrap() <= 1000.0, "{method}");
        assert!(rep["gt_boxes"].get("keyboard").is_none(), "flat objects are not evaluated");
    }
    let recall = |m: &str, k: &str| p[m]["recall_at_0.5"][k].as_f64().unwrap();
    // Selective Search with 1000 boxes a frame finds nearly every box (all 23 when measured).
    assert!(recall("selective_search", "avg") >= 0.9, "{}", p["selective_search"]);
    // Single-view 3D proposals with the file's settings: 15 of the 21 solid objects when
    // measured (71.4%, the target 70%); a floor one object below it.
    assert!(recall("single_view", "avg_without_transparent") >= 0.66, "{}", p["single_view"]);
    let at_07 = p["single_view"]["recall_vs_iou"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| (r[0].as_f64().unwrap() - 0.7).abs() < 1e-6)
        .map(|r| r[1].as_f64().unwrap())
        .unwrap();
    assert!(at_07 >= 0.35, "recall at IoU 0.7: {at_07} (measured 10 of 23 boxes, 43.5%)");
    // The recording shows, over each frame, what came closest to every missed object.
    let tree = countertop_record::inspect::entity_tree(&dir.join("run.rrd")).unwrap();
    for scene in ["floor_bottles", "floor_laptop", "office"] {
        let path = format!("world/{scene}/camera/misses/single_view");
        assert!(
            tree.iter().any(|(k, v)| k.ends_with(&path) && v.iter().any(|c| c.contains("Boxes2D"))),
            "no {path}: {:?}",
            tree.keys().collect::<Vec<_>>()
        );
    }
    let md = std::fs::read_to_string(dir.join("results.md")).unwrap();
    assert!(md.contains("the dataset's own objects") && md.contains("| laptop | 1 |"), "{md}");
    // The scene table counts each folder's boxed objects (boxes.toml: 6, 6 and 13).
    for (scene, n) in [("floor_bottles", 6), ("floor_laptop", 6), ("office", 13)] {
        assert!(
            md.contains(&format!("| {scene} | {n} | 1 | 1 |")),
            "{scene}'s object count:
{md}"
        );
    }
    assert!(!md.contains("coca cola"), "the paper's product columns do not apply to these objects:\n{md}");
}

#[test]
fn the_held_out_frames_read_with_their_boxes() {
    let held = countertop_tests::workspace().join("tests/real/pcl_heldout");
    let opts = FolderOptions { intrinsics: None, depth_units_per_m: 1000.0, max_frames: None };
    // Finite points as Open3D 0.20 reads them; the boxes of boxes.toml.
    for (scene, points, boxes) in [("people", 239_075, 6), ("mug", 209_280, 1)] {
        let (s, _) = load_scene(&held.join(scene), &opts).unwrap();
        assert_eq!(s.frames.len(), 1, "{scene}");
        assert_eq!(valid_depth(&s.frames[0]), points, "{scene}");
        assert_eq!(s.ground_truth.as_ref().unwrap().boxes_per_frame[0].len(), boxes, "{scene}");
    }
}

#[test]
fn the_tum_frame_reads_with_its_folders_camera_and_boxes() {
    let desk = countertop_tests::workspace().join("tests/real/tum_heldout/desk");
    let opts = FolderOptions { intrinsics: None, depth_units_per_m: 1000.0, max_frames: None };
    let (s, notes) = load_scene(&desk, &opts).unwrap();
    let k = &s.frames[0].intrinsics;
    assert_eq!((k.width, k.height, k.fx, k.fy, k.cx, k.cy), (640, 480, 525.0, 525.0, 319.5, 239.5));
    assert!(notes.found.iter().any(|n| n.contains("camera.toml")), "{notes:?}");
    // 16-bit PNG at 5000 units per metre (camera.toml), not the dataset's 1000: the centre
    // pixel holds 10920 (2.184 m); 248 250 pixels have depth (numpy on the same file).
    let images = s.frames[0].load().unwrap();
    assert!((images.depth.get(320, 240).unwrap() - 2.184).abs() < 1e-5);
    assert_eq!(valid_depth(&s.frames[0]), 248_250);
    // 27 objects: 13 solid, 8 transparent, 5 flat (not evaluated), 1 without depth.
    let gt = s.ground_truth.as_ref().unwrap();
    assert_eq!(gt.boxes_per_frame[0].len(), 27);
    assert_eq!(s.classes.classes.iter().filter(|c| c.evaluated).count(), 22);
}

/// `experiments/real/pcl.toml` run on a folder of the workspace (`--set dataset.path=...`:
/// the file names its data relative to the workspace).
fn run_real_on(dir: &str) -> (serde_json::Value, PathBuf, tempfile::TempDir) {
    let tmp = tempfile::tempdir().unwrap();
    let exp = countertop_tests::workspace().join("experiments/real/pcl.toml");
    let path = countertop_tests::workspace().join(dir).display().to_string();
    let out = run(
        &builtin_registry(),
        &exp,
        &RunOptions {
            overrides: vec![format!("dataset.path={path:?}")],
            out: Some(tmp.path().join("run")),
            quiet: true,
            ..Default::default()
        },
    )
    .unwrap();
    (out.results, out.dir, tmp)
}

#[test]
fn the_held_out_frames_keep_their_people_and_the_tum_desk_its_objects() {
    // PCL's corridor (five people, 1.6 to 1.8 m tall, touching; a monitor with 9% depth) and
    // the mug: 6 of the 7 when measured. Before the Hough fix for quantised depth and the 2 m
    // cuboids: 3 of 7 (the corridor had no plane at all, every person exceeded 1.2 m).
    let (r, dir, _tmp) = run_real_on("tests/real/pcl_heldout");
    let sv = &r["proposals"]["single_view"];
    let found = |k: &str| sv["recall_at_0.5"][k].as_f64().unwrap();
    for person in ["person_green_shirt", "person_blue_top", "person_dark_shirt"] {
        assert_eq!(found(person), 1.0, "{person}: {sv}");
    }
    assert!(found("avg_without_transparent") >= 5.0 / 7.0, "{sv}");
    let tree = countertop_record::inspect::entity_tree(&dir.join("run.rrd")).unwrap();
    assert!(tree.keys().any(|k| k.ends_with("world/people/camera/misses/single_view")), "the missed monitor");
    // The TUM RGB-D desk (another lab, sensor and scene; boxed before any run): 9 of its 13
    // solid objects when measured.
    let (r, _, _tmp) = run_real_on("tests/real/tum_heldout");
    let sv = &r["proposals"]["single_view"];
    assert!(sv["recall_at_0.5"]["avg_without_transparent"].as_f64().unwrap() >= 8.0 / 13.0, "{sv}");
}
