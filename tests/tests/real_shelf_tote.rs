//! Real RealSense views of a shelf bin from the APC 2016 Shelf & Tote benchmark
//! (tests/real/shelf_tote/, BSD-2): the `shelf_tote` reader on files no one here wrote, and
//! `experiments/real/shelf_tote.toml` end to end against the benchmark's own labels.

use countertop_datasets::shelf_tote::{PoseChoice, ShelfToteOptions, load_scene};
use countertop_runner::{RunOptions, builtin_registry, run};
use std::path::PathBuf;

fn root() -> PathBuf {
    countertop_tests::workspace().join("tests/real/shelf_tote")
}

#[test]
fn the_scene_reads_as_the_toolbox_reads_it() {
    let opts = ShelfToteOptions::default();
    let (scene, notes) = load_scene(&root(), &root().join("scene-0000"), &opts).unwrap();
    assert_eq!(scene.name, "scene-0000");
    let names: Vec<&str> = scene.frames.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["frame-000000", "frame-000007", "frame-000014"]);
    let k = &scene.frames[0].intrinsics;
    assert_eq!((k.width, k.height), (640, 480));
    assert!((k.fx - 615.195190).abs() < 1e-6 && (k.cy - 247.519196).abs() < 1e-6, "{k:?}");
    // readDepth.m: ((v << 13) | (v >> 3)) & 0xFFFF tenths of a millimetre. numpy on the file:
    // 89 463 pixels with depth, 7744 at pixel (353, 252).
    let images = scene.frames[1].load().unwrap();
    assert_eq!(images.depth.depth_m.iter().filter(|d| **d > 0.0).count(), 89_463);
    assert!((images.depth.get(353, 252).unwrap() - 0.7744).abs() < 1e-6);
    // The calibrated poses (loadCalib.m): the pivot frame 7 keeps its recorded pose.
    assert!(notes.found.iter().any(|n| n.contains("cam.poses.B.txt")), "{notes:?}");
    let recorded =
        load_scene(&root(), &root().join("scene-0000"), &ShelfToteOptions { poses: PoseChoice::Recorded, ..opts })
            .unwrap()
            .0;
    let centre = |s: &countertop_core::Scene, i: usize| s.frames[i].world_from_camera.unwrap().center();
    let d = |a: [f64; 3], b: [f64; 3]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
    assert!(d(centre(&scene, 1), centre(&recorded, 1)) < 1e-9, "the pivot's pose is the recorded one");
    let moved = d(centre(&scene, 0), centre(&recorded, 0));
    assert!(moved > 1e-4 && moved < 0.05, "the calibration moves frame 0 a little: {moved} m");
    // Four objects, one box each per view (value / 6 = 8, 19, 22, 24).
    let gt = scene.ground_truth.as_ref().unwrap();
    assert!(gt.boxes_per_frame.iter().all(|b| b.len() == 4), "{:?}", gt.boxes_per_frame);
    assert_eq!(gt.object_count(), 4);
    let names: Vec<&str> = scene.classes.classes.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(
        names,
        ["creativity_chenille_stems", "i_am_a_bunny_book", "kleenex_tissue_box", "laugh_out_loud_joke_book"]
    );
    // The tissue box in frame 0 as scipy finds its labels (value 132): two 8-connected
    // components, of 17 146 and 4 pixels; without the speck, columns 348..486, rows 260..399.
    let tissue = scene.classes.id_of("kleenex_tissue_box").unwrap();
    let b = gt.boxes_per_frame[0].iter().find(|b| b.class == tissue).unwrap().bbox;
    assert_eq!((b.min_x, b.min_y, b.max_x, b.max_y), (348.0, 260.0, 486.0, 399.0));
    // Its 3D segment is the size of a tissue box, not of the wall behind its outline.
    let seg = gt.objects.iter().find(|o| o.class == tissue).unwrap();
    let c = countertop_core::Cuboid::bounding(seg.segment_in_world_m.iter().copied()).unwrap();
    assert!(c.size_m().iter().all(|&e| e < 0.3), "{:?}", c.size_m());
}

#[test]
fn the_shelf_tote_experiment_fills_its_tables() {
    let tmp = tempfile::tempdir().unwrap();
    let exp = countertop_tests::workspace().join("experiments/real/shelf_tote.toml");
    let out = run(
        &builtin_registry(),
        &exp,
        &RunOptions {
            overrides: vec![format!("dataset.path={:?}", root().display().to_string())],
            out: Some(tmp.path().join("run")),
            quiet: true,
            ..Default::default()
        },
    )
    .unwrap();
    let p = &out.results["proposals"];
    for method in ["multi_view", "single_view", "selective_search"] {
        let boxes: u64 = p[method]["gt_boxes"].as_object().unwrap().values().map(|v| v.as_u64().unwrap()).sum();
        assert_eq!(boxes, 12, "{method}: {}", p[method]);
        assert!(p[method]["proposals_per_frame"].as_f64().unwrap() <= 1000.0, "{method}");
    }
    assert_eq!(out.results["scenes"][0]["objects"], 4);
    let md = std::fs::read_to_string(out.dir.join("results.md")).unwrap();
    assert!(md.contains("| scene-0000 | 4 | 3 | 3 |"), "the scene's object count:\n{md}");
    for o in ["creativity_chenille_stems", "i_am_a_bunny_book", "kleenex_tissue_box", "laugh_out_loud_joke_book"] {
        assert!(md.contains(&format!("| {o} | 3 |")), "no per-object row for {o}:\n{md}");
    }
}
