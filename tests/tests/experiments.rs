//! Every experiment file in `experiments/` loads, and runs end to end when shrunk to a tiny
//! scene: a file that drifts from the code fails here, not in a researcher's hands.

use countertop_runner::{RunOptions, builtin_registry, load_experiment, run};
use std::path::{Path, PathBuf};

fn experiment_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            experiment_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "toml") {
            out.push(p);
        }
    }
}

/// The real-layout fixture each file of experiments/real/ runs on in CI (PCL's frames, the
/// built-in benchmark written in GMU Kitchens' and Washington's layouts, and the
/// malformed-input corpus's good TUM and Redwood sequences), and what the fixture needs set
/// besides: `countertop synth` writes a GMU scene's poses as a COLMAP model, not as the
/// authors' `.mat` files a download has.
fn real_fixture(file: &Path, tmp: &Path) -> Option<(PathBuf, Vec<String>)> {
    let ws = countertop_tests::workspace();
    let name = file.file_name()?.to_str()?;
    Some(match name {
        "pcl.toml" => (ws.join("tests/real/pcl"), Vec::new()),
        "shelf_tote.toml" => (ws.join("tests/real/shelf_tote"), Vec::new()),
        "gmu_kitchens.toml" => {
            let kitchens = countertop_synth::generate(countertop_synth::Preset::Tiny, 0);
            countertop_synth::write::write_kitchen(&kitchens[0], &tmp.join("gmu"), || {}).unwrap();
            (tmp.join("gmu"), vec!["poses.kind=colmap_model".into()])
        }
        "gmu_table4.toml" => {
            // The kitchens in GMU's layout, the products' turntables in BigBird's and
            // background images (a folder: NYUD's .mat needs the hdf5 feature, tested in
            // countertop-datasets), all tiny; a few iterations of every baseline.
            // Two kitchens: Scene Folds need a scene to train on and one to test.
            // (the tiny preset has one kitchen: a second from another seed, renamed).
            for seed in [0, 1] {
                let mut k = countertop_synth::generate(countertop_synth::Preset::Tiny, seed).swap_remove(0);
                k.name = format!("gmu_scene_00{}", seed + 1);
                countertop_synth::write::write_kitchen(&k, &tmp.join("gmu"), || {}).unwrap();
            }
            countertop_synth::turntable::write_turntables(countertop_synth::Preset::Tiny, &tmp.join("bigbird"), || {})
                .unwrap();
            countertop_synth::turntable::write_backgrounds(countertop_synth::Preset::Tiny, 0, &tmp.join("bg"), || {})
                .unwrap();
            let mut more: Vec<String> = vec![
                "poses.kind=colmap_model".into(),
                format!("detection.objects_path={:?}", tmp.join("bigbird/BigBird").display().to_string()),
                format!("detection.backgrounds_path={:?}", tmp.join("bg/backgrounds").display().to_string()),
                "dataset.max_scenes=2".into(),
                "dataset.max_frames=3".into(),
                "detection.test_frame_step=1".into(),
                "detection.max_proposals_per_frame=20".into(),
                "detection.baseline.*.folds=2".into(),
                "detection.baseline.*.scene_folds.frame_step=1".into(),
                "detection.baseline.*.scene_folds.max_background=40".into(),
                "detection.baseline.2.classifier.dictionary_images=12".into(),
                "detection.baseline.2.classifier.ksvd_iterations=1".into(),
                "detection.baseline.2.classifier.ksvd_samples=400".into(),
            ];
            for section in ["turntable", "turntable_background.turntable"] {
                for (k, v) in [("viewpoints", 4), ("crops_per_view", 1), ("background_patches", 8)] {
                    more.push(format!("detection.baseline.*.{section}.{k}={v}"));
                }
            }
            more.push("detection.baseline.*.turntable_background.pastes_per_view=1".into());
            for i in [0, 1, 3] {
                more.push(format!("detection.baseline.{i}.classifier.iterations=2"));
                more.push(format!("detection.baseline.{i}.classifier.batch_size=8"));
            }
            (tmp.join("gmu"), more)
        }
        "washington_v2.toml" => {
            countertop_synth::washington::write_easy_scenes(
                countertop_synth::Preset::Tiny,
                0,
                &tmp.join("wrgbd"),
                || {},
            )
            .unwrap();
            (tmp.join("wrgbd"), Vec::new())
        }
        "washington_v1.toml" => {
            // The v1 layout: three frames (PCL's real floor_laptop frame, as PNG) and the
            // malformed-input corpus's good box file.
            let dir = tmp.join("v1/rgbd-scenes/desk/desk_1");
            std::fs::create_dir_all(&dir).unwrap();
            let real = ws.join("tests/real/pcl/floor_laptop/frame_20121214T142255.814212");
            let color = image::open(real.with_file_name("frame_20121214T142255.814212_rgb.tiff")).unwrap();
            let depth = image::open(real.with_file_name("frame_20121214T142255.814212_depth.tiff")).unwrap();
            for i in 1..=3 {
                color.save(dir.join(format!("desk_1_{i}.png"))).unwrap();
                depth.save(dir.join(format!("desk_1_{i}_depth.png"))).unwrap();
            }
            std::fs::copy(ws.join("tests/corpus/washington/v1_good.mat"), dir.with_file_name("desk_1.mat")).unwrap();
            (tmp.join("v1"), Vec::new())
        }
        "tum_rgbd.toml" => (ws.join("tests/corpus/tum_sequence/rgbd_dataset_freiburg1_good.d"), Vec::new()),
        "redwood.toml" => (ws.join("tests/corpus/redwood_sequence/good.d"), Vec::new()),
        _ => return None,
    })
}

#[test]
fn every_experiment_file_runs_on_a_tiny_scene() {
    let mut files = Vec::new();
    experiment_files(&countertop_tests::workspace().join("experiments"), &mut files);
    files.sort();
    assert!(files.iter().any(|f| f.ends_with("smoke.toml")), "{files:?}");
    for f in &files {
        load_experiment(f, &[]).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        // `[[dataset]]` (several datasets) is shrunk element by element.
        let raw: toml::Table = toml::from_str(&std::fs::read_to_string(f).unwrap()).unwrap();
        let d = if raw.get("dataset").is_some_and(|d| d.is_array()) { "dataset.*" } else { "dataset" };
        // A file with a reduced schedule (`experiment.reduced`) runs that, as `--reduced` does.
        let reduced = raw.get("experiment").and_then(|e| e.get("reduced")).is_some();
        // A file of experiments/real/ runs on its real-layout fixture (dataset.path, as a
        // researcher runs it on a download); its own path missing is an error naming where the
        // dataset comes from.
        let fixtures = tempfile::tempdir().unwrap();
        let real = f.parent().is_some_and(|p| p.ends_with("real"));
        let shrink: Vec<String> = if reduced {
            Vec::new()
        } else if real {
            let missing = run(
                &builtin_registry(),
                f,
                &RunOptions {
                    overrides: vec!["dataset.path=\"/nonexistent/dataset\"".into()],
                    out: Some(fixtures.path().join("missing")),
                    quiet: true,
                    ..Default::default()
                },
            )
            .err()
            .map(|e| format!("{e:#}"))
            .unwrap_or_else(|| panic!("{}: a missing dataset.path ran", f.display()));
            assert!(
                missing.contains("/nonexistent/dataset")
                    && (missing.contains(" from http") || missing.contains("own capture")),
                "{}: {missing}",
                f.display()
            );
            let (path, more) = real_fixture(f, fixtures.path())
                .unwrap_or_else(|| panic!("{}: no real-layout fixture for CI: add one to real_fixture", f.display()));
            let mut o = vec![format!("dataset.path={:?}", path.display().to_string()), "dataset.max_scenes=1".into()];
            o.extend(more);
            o
        } else {
            ["preset=tiny", "max_scenes=1", "max_frames=4"].iter().map(|s| format!("{d}.{s}")).collect()
        };
        let tmp = tempfile::tempdir().unwrap();
        let out = run(
            &builtin_registry(),
            f,
            &RunOptions {
                overrides: shrink.clone(),
                out: Some(tmp.path().join("run")),
                quiet: true,
                reduced,
                ..Default::default()
            },
        )
        .unwrap_or_else(|e| panic!("{}: {e:#}", f.display()));
        for name in ["run.rrd", "results.json", "results.md", "config.toml", "env.json"] {
            assert!(out.dir.join(name).is_file(), "{}: {name} missing", f.display());
        }
        assert!(out.results["proposals"].as_object().is_some_and(|p| !p.is_empty()), "{}", f.display());
        // Detection results: every baseline has AP per class in [0, 1], and the mAP is the
        // mean of the objects' and the background's APs, as the paper computes it.
        if raw.contains_key("detection") {
            let det = out.results["detection"].as_object().unwrap_or_else(|| panic!("{}: no detection", f.display()));
            assert_eq!(det.len(), raw["detection"]["baseline"].as_array().unwrap().len());
            for (name, b) in det {
                let ap = b["ap"].as_object().unwrap();
                assert!(ap.contains_key("background"), "{name}: {ap:?}");
                let vals: Vec<f64> = ap.values().map(|v| v.as_f64().unwrap()).collect();
                assert!(vals.iter().all(|v| (0.0..=1.0).contains(v)), "{name}: {ap:?}");
                let mean = vals.iter().sum::<f64>() / vals.len() as f64;
                assert!((b["map"].as_f64().unwrap() - mean).abs() < 1e-9, "{name}: {b}");
                assert!(b["test_frames"].as_u64().unwrap() > 0, "{name}");
            }
            let md = std::fs::read_to_string(out.dir.join("results.md")).unwrap();
            // The five Washington categories get the paper's Table 5, the kitchens its Table 4.
            let table = if f.ends_with("paper/table5_easy_turntable.toml") { "Table 5" } else { "Table 4" };
            assert!(md.contains(table), "{}: no {table} in results.md:\n{md}", f.display());
            // The recording shows every baseline's decisions over test frames (green/red).
            let tree = countertop_record::inspect::entity_tree(&out.dir.join("run.rrd")).unwrap();
            for name in det.keys() {
                let path = format!("/detections/{name}");
                assert!(
                    tree.iter().any(|(k, v)| k.ends_with(&path) && v.iter().any(|c| c.contains("Boxes2D"))),
                    "{}: no {path} in the recording: {:?}",
                    f.display(),
                    tree.keys().collect::<Vec<_>>()
                );
            }
        }
    }
}
