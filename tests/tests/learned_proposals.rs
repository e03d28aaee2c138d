//! A learned proposal method (BING) in a run: one model per fold, trained on the fold's
//! training scenes only, each test scene proposed on by the model that did not see it; the
//! models are stage artifacts (a second run loads them), shards of their own layer, and a
//! method that does not learn refuses `folds`.

#![allow(clippy::unwrap_used)] // tests may unwrap

use countertop_runner::{CacheChoice, RunOptions, builtin_registry, run};

const EXPERIMENT: &str = r#"
[experiment]
name = "bing_folds"
seed = 0

[dataset]
kind = "builtin"
preset = "small"
max_scenes = 2
max_frames = 3

[poses]
kind = "dataset"

[planes]
kind = "hough"

[clusterer]
kind = "mean_shift"

[[proposals]]
kind = "bing"
folds = 2
frame_stride = 1
min_size_positives = 2
budget_per_frame = 1000
"#;

#[test]
fn bing_is_trained_per_fold_on_the_other_scenes_and_its_models_are_cached() {
    let tmp = tempfile::tempdir().unwrap();
    let exp = tmp.path().join("bing.toml");
    std::fs::write(&exp, EXPERIMENT).unwrap();
    let cache = tmp.path().join("cache");
    let go = |out: &str| {
        run(
            &builtin_registry(),
            &exp,
            &RunOptions {
                out: Some(tmp.path().join(out)),
                quiet: true,
                cache: CacheChoice::Dir(cache.clone()),
                ..Default::default()
            },
        )
        .unwrap()
    };
    let first = go("first");
    let r = &first.results;
    let bing = &r["proposals"]["bing"];
    let recall = bing["recall_at_0.5"]["avg"].as_f64().unwrap();
    assert!(recall >= 0.5, "BING's recall at IoU 0.5 with 1000 boxes, trained on one other kitchen: {recall}");
    let per_frame = bing["proposals_per_frame"].as_f64().unwrap();
    assert!(per_frame > 100.0 && per_frame <= 1000.0, "{per_frame}");
    // Two folds: two models, each trained on the scene the other tests.
    let stages = r["stages"].as_array().unwrap();
    let training: Vec<&serde_json::Value> = stages.iter().filter(|s| s["stage"] == "proposal_training").collect();
    assert_eq!(
        training.iter().map(|s| s["shard"].as_str().unwrap()).collect::<Vec<_>>(),
        ["bing/fold1", "bing/fold2"],
        "{stages:?}"
    );
    let scenes: Vec<String> =
        r["scenes"].as_array().unwrap().iter().map(|s| s["name"].as_str().unwrap().to_string()).collect();
    assert_eq!(scenes.len(), 2);
    let mut seen_tests = Vec::new();
    for entry in walk(&cache).into_iter().filter(|p| p.ends_with("trained.json")) {
        let t: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&entry).unwrap()).unwrap();
        if t.get("training_scenes").is_none() {
            continue; // a detection classifier's record
        }
        let (train, test) = (t["training_scenes"].as_array().unwrap(), t["test_scenes"].as_array().unwrap());
        assert_eq!(train.len(), 1, "{t}");
        assert!(!test.contains(&train[0]), "a model proposes on its own training scene: {t}");
        assert!(t["counts"]["boxes"].as_u64().unwrap() > 0, "{t}");
        assert!(entry.parent().unwrap().join("model/bing.json").is_file());
        seen_tests.extend(test.iter().map(|s| s.as_str().unwrap().to_string()));
    }
    seen_tests.sort();
    assert_eq!(seen_tests, scenes, "every scene is tested by exactly one model");

    // A second run trains nothing and proposes the same boxes.
    let second = go("second");
    let again: Vec<&serde_json::Value> = second.results["stages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["stage"] == "proposal_training" || s["stage"] == "proposals")
        .collect();
    assert!(!again.is_empty() && again.iter().all(|s| s["loaded"] == true), "{again:?}");
    assert_eq!(
        second.results["proposals"]["bing"]["recall_at_0.5"],
        first.results["proposals"]["bing"]["recall_at_0.5"]
    );

    // Shards: the models are a layer of their own, before the proposals.
    let plan = countertop_runner::plan::Plan::build(&builtin_registry(), &exp, Vec::new()).unwrap();
    let layers = countertop_runner::shards::layers(&plan).unwrap();
    let names: Vec<&str> = layers.iter().map(|l| l.stage.as_str()).collect();
    assert_eq!(names, ["dataset", "poses", "fusion", "proposal_training", "proposals"]);
    assert_eq!(layers[3].shards, ["bing/fold1", "bing/fold2"]);

    // `folds` on a method that does not learn, and folds it cannot make, are refused.
    let bad = tmp.path().join("bad.toml");
    std::fs::write(
        &bad,
        EXPERIMENT
            .replace("kind = \"bing\"", "kind = \"selective_search\"")
            .replace("frame_stride = 1\nmin_size_positives = 2\n", ""),
    )
    .unwrap();
    let e =
        format!("{:#}", run(&builtin_registry(), &bad, &RunOptions { quiet: true, ..Default::default() }).unwrap_err());
    assert!(e.contains("proposals[0].folds") && e.contains("not learned"), "{e}");
    std::fs::write(&bad, EXPERIMENT.replace("folds = 2", "folds = \"thirds\"")).unwrap();
    let e =
        format!("{:#}", run(&builtin_registry(), &bad, &RunOptions { quiet: true, ..Default::default() }).unwrap_err());
    assert!(e.contains("proposals[0].folds") && e.contains("\"paper\""), "{e}");
}

fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.extend(walk(&p));
            } else {
                out.push(p);
            }
        }
    }
    out
}
