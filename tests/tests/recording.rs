//! The recording module's output is accepted by the real `rerun rrd verify`, and its entity
//! tree (the scheme documented in countertop-record) is pinned by a snapshot.

use countertop_core::{Box2, Cuboid, DepthImage, Intrinsics, PointCloud, Pose, Rgb8Image};
use countertop_record::{Recorder, colors, inspect, paths, timeline};

#[test]
fn a_small_recording_verifies_and_has_the_documented_entity_tree() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("small.rrd");
    let layout = countertop_record::blueprint(&["scene a".to_string()], &["recall_vs_iou"]);
    let rec = Recorder::to_file(&file, "test-recording", 1000, Some(layout)).unwrap();
    rec.scene_root("scene a").unwrap();
    let mut cloud = PointCloud::from_positions((0..5000).map(|i| [i as f32 * 1e-3, 0.0, 0.0]).collect());
    cloud.colors = Some(vec![[200, 10, 10]; 5000]);
    rec.cloud(&paths::fused("scene a"), &cloud, 0.01).unwrap();
    rec.labelled_points(&paths::planes("scene a"), &cloud.positions_m, &vec![Some(1); 5000], 0.01).unwrap();
    rec.labelled_points(&paths::gt_segment("scene a", "red_bull_0"), &cloud.positions_m[..10], &[None; 10], 0.01)
        .unwrap();
    rec.cuboids(
        &paths::proposals3d("scene a", "multi_view"),
        &[Cuboid::new([0.0; 3], [1.0; 3])],
        &["p0".into()],
        colors::PROPOSAL,
    )
    .unwrap();
    let k = Intrinsics::pinhole(32, 24, 30.0, 30.0, 15.5, 11.5);
    let poses = [Pose::identity(), Pose::look_at([1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0])];
    rec.camera_path(&paths::path("scene a"), &poses).unwrap();
    for (i, p) in poses.iter().enumerate() {
        rec.frustum(&paths::frustum("scene a", &format!("rgb_{i}")), &k, p, 0.1).unwrap();
        rec.set_frame(i);
        rec.camera(&paths::camera("scene a"), &k, p).unwrap();
        rec.rgb(&paths::rgb("scene a"), &Rgb8Image::new(32, 24)).unwrap();
        let mut d = DepthImage::new(32, 24);
        d.depth_m.iter_mut().for_each(|v| *v = 1.5);
        rec.depth(&paths::depth("scene a"), &d).unwrap();
        rec.boxes2d(&paths::gt_boxes("scene a"), &[Box2::new(1.0, 1.0, 5.0, 5.0)], &["red_bull".into()], colors::GT)
            .unwrap();
        rec.boxes2d(
            &paths::proposals2d("scene a", "multi_view"),
            &[Box2::new(1.0, 1.0, 6.0, 5.0)],
            &[],
            colors::CORRECT,
        )
        .unwrap();
    }
    rec.reset_time();
    for s in 50..=100 {
        rec.scalar(&paths::plot("recall_vs_iou", "multi_view"), timeline::IOU_PERCENT, s, 1.0 - s as f64 / 100.0)
            .unwrap();
    }
    rec.series_name(&paths::plot("recall_vs_iou", "multi_view"), "multi_view").unwrap();
    rec.markdown(paths::SUMMARY, "# results").unwrap();
    rec.warning("frame rgb_3 has no pose").unwrap();
    rec.flush().unwrap();
    drop(rec);

    countertop_tests::rrd_verify(&file);
    let tree = inspect::entity_tree(&file).unwrap();
    insta::assert_yaml_snapshot!("entity_tree", tree);
}

/// A file recording is complete, footer included, after every flush, not only once closed: a
/// process killed later (here the recorder is leaked, so nothing ever closes it) leaves a file
/// that `rerun rrd verify` accepts, with what was logged up to the last flush and nothing after.
/// (Rerun's own file sink writes the footer only on close: such a file failed with "Missing
/// RRD footer".)
#[test]
fn a_file_recording_is_complete_after_every_flush_even_if_never_closed() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("killed.rrd");
    let layout = countertop_record::blueprint(&["a".to_string(), "b".to_string()], &[]);
    let rec = Recorder::to_file(&file, "test-flushes", 1000, Some(layout)).unwrap();
    let cloud = PointCloud::from_positions((0..3000).map(|i| [i as f32 * 1e-3, 0.0, 1.0]).collect());
    rec.cloud(&paths::fused("a"), &cloud, 0.01).unwrap();
    rec.flush().unwrap();
    assert!(inspect::has_footer(&file).unwrap());
    countertop_tests::rrd_verify(&file);
    let first = inspect::entity_tree(&file).unwrap();
    assert!(first.contains_key(&paths::fused("a")), "{first:?}");

    for (i, p) in [Pose::identity(), Pose::look_at([1.0, 0.0, 0.0], [0.0; 3], [0.0, 0.0, 1.0])].iter().enumerate() {
        rec.set_frame(i);
        rec.camera(&paths::camera("b"), &Intrinsics::pinhole(32, 24, 30.0, 30.0, 15.5, 11.5), p).unwrap();
        rec.rgb(&paths::rgb("b"), &Rgb8Image::new(32, 24)).unwrap();
    }
    rec.reset_time();
    rec.cloud(&paths::fused("b"), &cloud, 0.01).unwrap();
    rec.flush().unwrap();
    countertop_tests::rrd_verify(&file);
    let second = inspect::entity_tree(&file).unwrap();
    for p in [paths::fused("a"), paths::fused("b"), paths::rgb("b")] {
        assert!(second.contains_key(&p), "{p} missing: {second:?}");
    }

    // Logged, never flushed, never closed.
    rec.markdown(paths::SUMMARY, "# after the last flush").unwrap();
    std::mem::forget(rec);
    countertop_tests::rrd_verify(&file);
    let last = inspect::entity_tree(&file).unwrap();
    assert_eq!(last, second, "only what was flushed is in the file");
}
