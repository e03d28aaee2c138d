//! Washington RGB-D Scenes v2 easy scenes (written by the built-in benchmark) read back, get
//! boxes projected from their labelled points, and single-view proposals find the objects.

use countertop_runner::{RunOptions, builtin_registry, run};

#[test]
fn single_view_on_washington_scenes_from_disk() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    countertop_synth::washington::write_easy_scenes(countertop_synth::Preset::Tiny, 1, &data, || {}).unwrap();
    let exp = tmp.path().join("easy.toml");
    std::fs::write(
        &exp,
        format!(
            r#"
[experiment]
name = "easy"
[dataset]
kind = "washington_v2"
path = {:?}
max_frames = 4
[planes]
kind = "hough"
[clusterer]
kind = "mean_shift"
[proposals]
kind = "single_view"
radii_m = [0.03, 0.05, 0.08, 0.12, 0.16]
"#,
            data.display().to_string()
        ),
    )
    .unwrap();
    let out = run(
        &builtin_registry(),
        &exp,
        &RunOptions { out: Some(tmp.path().join("run")), quiet: true, ..Default::default() },
    )
    .unwrap();
    let sv = &out.results["proposals"]["single_view"];
    let gt: u64 = sv["gt_boxes"].as_object().unwrap().values().map(|v| v.as_u64().unwrap()).sum();
    assert!(gt >= 4, "{gt} ground-truth boxes projected");
    let recall = sv["recall_at_0.5"]["avg"].as_f64().unwrap();
    let ppf = sv["proposals_per_frame"].as_f64().unwrap();
    eprintln!("easy scene, single view: recall {recall:.3} with {ppf:.1} proposals per frame over {gt} boxes");
    assert!(recall >= 0.6, "single-view recall on an easy scene {recall}");
}
