//! `replicates = N` on a detection baseline: N classifiers trained with their own seeds on the
//! same training set; results give the mean, the spread and each replicate, and the first
//! replicate is what the baseline gives without replicates.

use countertop_runner::{RunOptions, builtin_registry, run};

/// The smoke kitchen (4 frames) with one Turntable baseline of a few AlexNet iterations.
fn config(replicates: u64) -> String {
    let smoke = std::fs::read_to_string(countertop_tests::workspace().join("experiments/smoke.toml")).unwrap();
    format!(
        "{smoke}
[detection]
turntable_preset = \"tiny\"
max_proposals_per_frame = 20

[[detection.baseline]]
name = \"turntable\"
training = \"turntable\"
replicates = {replicates}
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

fn run_with(replicates: u64) -> (serde_json::Value, String) {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("replicates.toml");
    std::fs::write(&file, config(replicates)).unwrap();
    let out = run(
        &builtin_registry(),
        &file,
        &RunOptions {
            overrides: vec!["dataset.max_frames=4".into()],
            out: Some(tmp.path().join("run")),
            quiet: true,
            ..Default::default()
        },
    )
    .unwrap_or_else(|e| panic!("replicates = {replicates}: {e:#}"));
    let md = std::fs::read_to_string(out.dir.join("results.md")).unwrap();
    (out.results["detection"]["turntable"].clone(), md)
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn replicates_give_the_mean_the_spread_and_the_single_run_first() {
    let (one, _) = run_with(1);
    let (three, md) = run_with(3);
    // One replicate: no spread and no list, as before replicates existed.
    assert!(one.get("map_sd").is_none() && one.get("replicates").is_none(), "{one}");

    let reps = three["replicates"].as_array().unwrap();
    assert_eq!(reps.len(), 3, "{three}");
    // The first replicate is the single run, to the bit.
    assert_eq!(reps[0]["ap"], one["ap"], "{three}\n{one}");
    assert_eq!(reps[0]["map"], one["map"]);
    // The others train with other seeds, so the scores differ.
    let maps: Vec<f64> = reps.iter().map(|r| f(&r["map"])).collect();
    let aps: Vec<&serde_json::Value> = reps.iter().map(|r| &r["ap"]).collect();
    assert!(aps[1] != aps[0] && aps[2] != aps[0] && aps[1] != aps[2], "{aps:?}");
    // Mean and sample standard deviation, computed here by hand.
    let mean = maps.iter().sum::<f64>() / 3.0;
    let sd = (maps.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / 2.0).sqrt();
    assert!((f(&three["map"]) - mean).abs() < 1e-12, "{three}");
    assert!((f(&three["map_sd"]) - sd).abs() < 1e-12, "{three}");
    for (class, ap) in three["ap"].as_object().unwrap() {
        let m = reps.iter().map(|r| f(&r["ap"][class])).sum::<f64>() / 3.0;
        assert!((f(ap) - m).abs() < 1e-12, "{class}: {ap} against {m}");
        assert!(three["ap_sd"][class].is_number(), "{class}: {three}");
    }
    // Timings add up over the replicates (the baseline's training time also counts building
    // the training set, once); every replicate scores the same frames.
    let train: f64 = reps.iter().map(|r| f(&r["train_seconds"])).sum();
    let test: f64 = reps.iter().map(|r| f(&r["test_seconds"])).sum();
    assert!(f(&three["train_seconds"]) >= train && train > 0.0, "{three}");
    assert!((f(&three["test_seconds"]) - test).abs() < 1e-9, "{three}");
    assert_eq!(three["test_frames"], one["test_frames"]);
    // results.md shows the spread and each replicate's mAP.
    let shown: Vec<String> = maps.iter().map(|m| format!("{:.1}", 100.0 * m)).collect();
    assert!(md.contains(&format!("{:.1} ± {:.1}", 100.0 * mean, 100.0 * sd)), "{md}");
    assert!(md.contains(&format!("- turntable: 3 replicates, mAP {}", shown.join(", "))), "{md}");
}

#[test]
fn zero_replicates_is_refused_naming_the_field() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("replicates.toml");
    std::fs::write(&file, config(0)).unwrap();
    let out = tmp.path().join("run");
    let opts = RunOptions { out: Some(out.clone()), quiet: true, ..Default::default() };
    let e = format!("{:#}", run(&builtin_registry(), &file, &opts).map(|_| ()).unwrap_err());
    assert!(e.contains("detection.baseline[0].replicates") && e.contains("replicates.toml"), "{e}");
    // Found before any output.
    assert!(!out.exists() && !tmp.path().join("run.partial").exists());
}
