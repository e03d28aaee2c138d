//! Seeds come from names, not places: a scene gives the same proposals alone or among other
//! scenes, and a detection baseline the same AP alone in a file or beside another baseline
//! (before, a scene's seed mixed its index in the run and a baseline's its index in the file).

use countertop_runner::{RunOptions, builtin_registry, run};
use std::path::Path;

fn run_file(file: &Path, out: &Path, overrides: &[&str]) -> serde_json::Value {
    run(
        &builtin_registry(),
        file,
        &RunOptions {
            overrides: overrides.iter().map(|s| s.to_string()).collect(),
            out: Some(out.to_path_buf()),
            quiet: true,
            ..Default::default()
        },
    )
    .unwrap_or_else(|e| panic!("{}: {e:#}", file.display()))
    .results
}

/// The rows of `gt_matches.csv` (every ground-truth box's best IoU and best proposal) of `scene`.
fn matches_of(dir: &Path, scene: &str) -> Vec<String> {
    let csv = std::fs::read_to_string(dir.join("gt_matches.csv")).unwrap();
    csv.lines().filter(|l| l.starts_with(&format!("{scene},"))).map(str::to_string).collect()
}

/// A scene's row of results.json (frames, points, planes, cuboids, warnings).
fn summary_of<'a>(results: &'a serde_json::Value, scene: &str) -> &'a serde_json::Value {
    results["scenes"].as_array().unwrap().iter().find(|s| s["name"] == scene).unwrap_or_else(|| panic!("{scene}"))
}

#[test]
fn a_scene_gives_the_same_proposals_alone_and_among_others() {
    let tmp = tempfile::tempdir().unwrap();
    let smoke = countertop_tests::workspace().join("experiments/smoke.toml");
    // Two `small` kitchens of 4 frames, then the second alone: it was scene 1 of the run and is
    // scene 0, which gave it another Hough seed and 485 cuboids instead of 484.
    let common = ["dataset.preset=small", "dataset.max_frames=4"];
    let both = run_file(&smoke, &tmp.path().join("both"), &[&common[..], &["dataset.max_scenes=2"]].concat());
    let alone =
        run_file(&smoke, &tmp.path().join("alone"), &[&common[..], &["dataset.scenes=[\"gmu_scene_002\"]"]].concat());
    assert_eq!(both["scenes"].as_array().unwrap().len(), 2);
    let (a, b) = (summary_of(&both, "gmu_scene_002"), summary_of(&alone, "gmu_scene_002"));
    assert!(a["proposals3d"]["multi_view"].as_u64().is_some_and(|n| n > 0), "{a}");
    assert_eq!(a, b, "among others {a}, alone {b}");
    let (ma, mb) =
        (matches_of(&tmp.path().join("both"), "gmu_scene_002"), matches_of(&tmp.path().join("alone"), "gmu_scene_002"));
    assert!(!ma.is_empty());
    assert_eq!(ma, mb, "the scene's best matches differ between the two runs");
}

/// One Turntable baseline of a few AlexNet iterations on the smoke kitchen, named `name`.
fn baseline(name: &str) -> String {
    format!(
        "
[[detection.baseline]]
name = \"{name}\"
training = \"turntable\"
[detection.baseline.turntable]
viewpoints = 4
crops_per_view = 1
background_patches = 8
[detection.baseline.classifier]
kind = \"alexnet\"
arch = \"alexnet_small\"
iterations = 3
batch_size = 8
"
    )
}

#[test]
fn a_baseline_gives_the_same_ap_alone_and_beside_another() {
    let tmp = tempfile::tempdir().unwrap();
    let smoke = std::fs::read_to_string(countertop_tests::workspace().join("experiments/smoke.toml")).unwrap();
    let head = format!("{smoke}\n[detection]\nturntable_preset = \"tiny\"\nmax_proposals_per_frame = 20\n");
    let two = tmp.path().join("two.toml");
    std::fs::write(&two, format!("{head}{}{}", baseline("first"), baseline("second"))).unwrap();
    let alone = tmp.path().join("alone.toml");
    std::fs::write(&alone, format!("{head}{}", baseline("second"))).unwrap();
    let frames = ["dataset.max_frames=4"];
    let with_two = run_file(&two, &tmp.path().join("two"), &frames);
    let by_itself = run_file(&alone, &tmp.path().join("alone"), &frames);
    let (a, b) = (&with_two["detection"]["second"], &by_itself["detection"]["second"]);
    assert!(a["map"].is_number(), "{with_two}");
    // Before, `second` alone trained with the seed `first` had in the two-baseline file: 25.4
    // against 49.7 mAP.
    assert_eq!(a["ap"], b["ap"], "beside `first`: {a}\nalone: {b}");
    assert_eq!(a["map"], b["map"]);
    // Two baselines alike but for their names are two draws, not one result twice.
    assert_ne!(with_two["detection"]["first"]["ap"], a["ap"], "{with_two}");
}
