//! The built-in benchmark written to disk in the GMU Kitchens layout reads back through the
//! loader, its COLMAP model gives the poses, and the paper's scale estimation recovers the
//! true scale: the same pipeline then runs on files as on memory.

use countertop_runner::{RunOptions, builtin_registry, run};

#[test]
fn gmu_layout_colmap_poses_and_scale_estimation() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let synth = countertop_synth::generate(countertop_synth::Preset::Tiny, 4);
    countertop_synth::write::write_kitchen(&synth[0], &data, || {}).unwrap();

    let smoke = std::fs::read_to_string(countertop_tests::workspace().join("experiments/smoke.toml")).unwrap();
    let mut t: toml::Table = toml::from_str(&smoke).unwrap();
    t["experiment"]["name"] = "from_disk".into();
    t.insert(
        "dataset".into(),
        toml::Value::Table(
            toml::from_str(&format!("kind = \"gmu_kitchens\"\npath = {:?}", data.display().to_string())).unwrap(),
        ),
    );
    t.insert("poses".into(), toml::Value::Table(toml::from_str("kind = \"colmap_model\"").unwrap()));
    let exp = tmp.path().join("from_disk.toml");
    std::fs::write(&exp, toml::to_string(&t).unwrap()).unwrap();
    let out = run(
        &builtin_registry(),
        &exp,
        &RunOptions { out: Some(tmp.path().join("run")), quiet: true, ..Default::default() },
    )
    .unwrap();

    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("truth/gmu_scene_001/similarity.json")).unwrap())
            .unwrap();
    let true_scale = truth["scale"].as_f64().unwrap();
    let scene = &out.results["scenes"][0];
    let alpha = scene["scale"]["alpha"].as_f64().unwrap();
    assert!((alpha / true_scale - 1.0).abs() < 0.02, "estimated scale {alpha}, true {true_scale}");
    assert_eq!(scene["registered_frames"], 12);
    let recall = out.results["proposals"]["multi_view"]["recall_at_0.5"]["avg"].as_f64().unwrap();
    assert!(recall >= 0.5, "recall from disk {recall}");
    countertop_tests::rrd_verify(&out.dir.join("run.rrd"));

    // A missing model is an error naming the file, not a panic.
    std::fs::remove_file(data.join("GMU_Kitchens/gmu_scene_001/sparse/0/points3D.txt")).unwrap();
    let err = run(
        &builtin_registry(),
        &exp,
        &RunOptions { out: Some(tmp.path().join("run2")), quiet: true, ..Default::default() },
    )
    .unwrap_err();
    assert!(format!("{err:#}").contains("points3D.txt"), "{err:#}");
}

/// Boxes made from 3D segments with a depth test agree with the renderer's boxes (of visible
/// pixels) on objects that are at least half visible.
#[test]
fn boxes_from_3d_segments_agree_with_rendered_boxes() {
    // The small preset's resolution (the figure is for it), on a short path.
    let mut scenes = countertop_synth::generate(countertop_synth::Preset::Small, 2);
    scenes[0].poses.truncate(20);
    let scene = countertop_synth::to_scene(&scenes[0]);
    let gt = scene.ground_truth.as_ref().unwrap();
    let params = countertop_pipeline::annotate::AnnotateParams { depth_tolerance_m: 0.03, min_visible_points: 10 };
    let made = countertop_pipeline::annotate::boxes_from_segments(&scene.frames, &gt.objects, &params).unwrap();
    let mut ious = Vec::new();
    for (f, rendered) in gt.boxes_per_frame.iter().enumerate() {
        for r in rendered.iter().filter(|r| r.visible_fraction.unwrap_or(0.0) >= 0.5) {
            let iou = made[f].iter().find(|m| m.instance == r.instance).map_or(0.0, |m| m.bbox.iou(&r.bbox));
            ious.push(iou);
        }
    }
    assert!(ious.len() > 30, "{} boxes", ious.len());
    let mean = ious.iter().sum::<f32>() / ious.len() as f32;
    let worst = ious.iter().cloned().fold(1.0f32, f32::min);
    eprintln!("boxes from 3D segments vs rendered: mean IoU {mean:.3} over {} boxes, worst {worst:.3}", ious.len());
    assert!(mean >= 0.9, "mean IoU {mean} over {} boxes", ious.len());
}
