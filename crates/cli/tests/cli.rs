//! The `countertop` binary as a user meets it: bad experiment files exit non-zero with a
//! message naming the key and the value, `--help` is useful, and the smoke experiment writes
//! a complete run directory whose recording the real Rerun tooling accepts.

mod common;

use common::{rerun_cli, rrd_verify};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn countertop() -> Command {
    Command::new(env!("CARGO_BIN_EXE_countertop"))
}

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn smoke() -> PathBuf {
    workspace().join("experiments/smoke.toml")
}

fn run_with(args: &[&str], out: &Path) -> Output {
    let mut c = countertop();
    c.arg("run").arg(smoke()).arg("--quiet").arg("--out").arg(out);
    for a in args {
        c.arg(a);
    }
    c.output().expect("the countertop binary runs")
}

/// Run with one bad override; assert failure, that stderr names `key` and `value`, and that
/// no run directory was made.
fn assert_rejected(set: &str, key: &str, value: &str) -> String {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let o = run_with(&["--set", set], &out);
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(!o.status.success(), "--set {set} was accepted");
    assert!(stderr.contains(key), "--set {set}: stderr does not name `{key}`:\n{stderr}");
    assert!(stderr.contains(value), "--set {set}: stderr does not show the value `{value}`:\n{stderr}");
    assert!(!out.exists() && !tmp.path().join("run.partial").exists(), "a run directory was left behind");
    stderr
}

#[test]
fn unknown_keys_are_refused_with_key_and_value() {
    let e = assert_rejected("experiment.colour=7", "experiment.colour", "7");
    assert!(e.contains("seed"), "the allowed keys are listed: {e}");
    assert!(!e.contains("did you mean"), "nothing is close to `colour`: {e}");
    // A misspelt section, key or kind: the closest valid name is suggested.
    let e = assert_rejected("clusterr.kind=euclidean", "clusterr", "{ ... }");
    assert!(e.contains("did you mean `clusterer`?"), "{e}");
    let e = assert_rejected("planes.hough.min_plane_sise=3", "planes.hough.min_plane_sise", "3");
    assert!(e.contains("did you mean `min_plane_size`?"), "{e}");
    let e = assert_rejected("fusion.voxel=0.02", "fusion.voxel", "0.02");
    assert!(e.contains("did you mean `voxel_size_m`?"), "{e}");
    let e = assert_rejected("clusterer.kind=meanshift", "clusterer.kind", "meanshift");
    assert!(e.contains("did you mean \"mean_shift\"?") && !e.contains("one of one of"), "{e}");
    // A dataset folder that is not there: where the dataset comes from and its layout.
    let tmp = tempfile::tempdir().unwrap();
    let o = run_with(
        &["--set", "dataset.kind=gmu_kitchens", "--set", "dataset.gmu_kitchens.path=\"/nonexistent/gmu\""],
        &tmp.path().join("run"),
    );
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("/nonexistent/gmu: no such folder"), "{e}");
    assert!(e.contains("cs.gmu.edu") && e.contains("gmu_scene_00k/") && e.contains("countertop synth"), "{e}");
    assert_rejected("clusterer.euclidean.min_pionts=5", "clusterer.euclidean.min_pionts", "5");
    assert_rejected("planes.ransac.distance_treshold_m=0.01", "planes.ransac.distance_treshold_m", "0.01");
    assert_rejected("bogus_section.x=1", "bogus_section", "x");
}

#[test]
fn wrong_types_are_refused_with_key_and_value() {
    assert_rejected("experiment.seed=\"abc\"", "experiment.seed", "abc");
    let e = assert_rejected("planes.ransac.iterations=\"many\"", "planes.ransac.iterations", "many");
    assert!(e.contains("integer") || e.contains("u64"), "the expected type is said: {e}");
    assert_rejected("proposals.radii_m=0.5", "proposals.radii_m", "0.5");
}

#[test]
fn out_of_range_values_are_refused_with_key_value_and_range() {
    let e = assert_rejected("planes.ransac.distance_threshold_m=-0.5", "planes.ransac.distance_threshold_m", "-0.5");
    assert_rejected("planes.distance_threshold_m=0.01", "planes.distance_threshold_m", "either directly");
    assert!(e.contains("to 10 m"), "the allowed range is said: {e}");
    assert_rejected("fusion.voxel_size_m=0", "fusion.voxel_size_m", "0");
    assert_rejected("proposals.radii_m=[0.02, -1.0]", "proposals.radii_m[1]", "-1");
    assert_rejected("evaluation.min_visible_fraction=1.5", "evaluation.min_visible_fraction", "1.5");
    assert_rejected("experiment.name=\"a b\"", "experiment.name", "a b");
}

/// Sizes that used to wrap, saturate or abort on allocation: each is refused with its range,
/// also in the subtable of a kind that is not the active one (it is validated all the same).
#[test]
fn sizes_beyond_memory_or_their_integer_type_are_refused() {
    let e = assert_rejected("fusion.pixel_stride=4294967297", "fusion.pixel_stride", "4294967297");
    assert!(e.contains("from 1 to 1024"), "{e}");
    let e = assert_rejected("fusion.voxel_size_m=1e-11", "fusion.voxel_size_m", "= 1e-11:");
    assert!(e.contains("from 0.0001 m"), "{e}");
    assert_rejected("planes.hough.rho_step_m=1e-300", "planes.hough.rho_step_m", "from 0.0001 m");
    assert_rejected("planes.hough.phi_num=1000000000000", "planes.hough.phi_num", "1000000000000");
    assert_rejected("planes.hough.theta_num=4000000000", "planes.hough.theta_num", "from 4 to 100000");
    assert_rejected("proposals.max_per_frame=18446744073709551615", "proposals.max_per_frame", "18446744073709551615");
    assert_rejected("recording.max_points=1000000000000", "recording.max_points", "1000000000000");
}

/// BigBird's turntable views cannot be fused (depth not registered, no poses): a run is
/// refused at validation with the reason, not failed on reading `.h5` depth as PNG.
#[test]
fn a_dataset_a_run_cannot_use_is_refused_with_the_reason() {
    let tmp = tempfile::tempdir().unwrap();
    let exp = tmp.path().join("bb.toml");
    let smoke_toml = std::fs::read_to_string(smoke()).unwrap();
    let bigbird = format!("[dataset]\nkind = \"bigbird\"\npath = {:?}\n", tmp.path().display());
    std::fs::write(&exp, smoke_toml.replace("[dataset]\nkind = \"builtin\"\npreset = \"tiny\"\n", &bigbird)).unwrap();
    assert!(std::fs::read_to_string(&exp).unwrap().contains("bigbird"));
    let out = tmp.path().join("run");
    let o = countertop().arg("run").arg(&exp).arg("--quiet").arg("--out").arg(&out).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("dataset.kind") && e.contains("not registered"), "{e}");
    assert!(!out.exists() && !tmp.path().join("run.partial").exists());
}

#[test]
fn unknown_kinds_are_refused_and_the_known_ones_listed() {
    let e = assert_rejected("clusterer.kind=kmeans", "clusterer.kind", "kmeans");
    assert!(e.contains("euclidean"), "known kinds listed: {e}");
    let e = assert_rejected("planes.kind=hough9", "planes.kind", "hough9");
    assert!(e.contains("ransac"), "{e}");
    assert_rejected("proposals.kind=magic", "proposals.kind", "magic");
    assert_rejected("poses.kind=gps", "poses.kind", "gps");
    let e = assert_rejected("dataset.kind=nowhere", "dataset", "nowhere");
    assert!(e.contains("builtin"), "{e}");
    let e = assert_rejected("dataset.preset=huge", "dataset.preset", "huge");
    assert!(e.contains("tiny"), "{e}");
}

#[test]
fn switching_a_kind_uses_that_kinds_parameters() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let o = run_with(
        &["--set", "planes.kind=hough", "--set", "clusterer.kind=mean_shift", "--set", "proposals.radii_m=[0.05]"],
        &out,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let resolved = std::fs::read_to_string(out.join("config.toml")).unwrap();
    let t: toml::Table = toml::from_str(resolved.split_once("\n\n").map_or(resolved.as_str(), |x| x.1)).unwrap();
    assert_eq!(t["planes"]["kind"].as_str(), Some("hough"));
    assert!(t["planes"]["hough"].get("rho_step_m").is_some(), "hough's defaults are written out");
    assert!(t["planes"]["ransac"].get("distance_threshold_m").is_some(), "the other kind's table is kept");
    assert_eq!(t["clusterer"]["kind"].as_str(), Some("mean_shift"));
}

#[test]
fn malformed_files_and_overrides_are_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("bad.toml");
    std::fs::write(&bad, "[experiment\nname = 1").unwrap();
    let o = countertop().arg("run").arg(&bad).arg("--quiet").output().unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("bad.toml") && e.contains("TOML"), "{e}");
    let o = countertop().arg("run").arg(tmp.path().join("missing.toml")).output().unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    // Said once (it printed "os error 2" twice, as the error and as its cause).
    assert!(e.contains("missing.toml") && e.matches("os error 2").count() == 1, "{e}");
    let o = run_with(&["--set", "noequals"], &tmp.path().join("r"));
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("KEY=VALUE"));
}

#[test]
fn help_is_useful_on_every_subcommand() {
    for (sub, words) in [
        ("run", &["--set", "--out", "EXPERIMENT", "--spawn", "--connect", "--threads"][..]),
        ("synth", &["--preset", "--seed", "--out"][..]),
        ("inspect", &["--json", ".rrd"][..]),
        ("compare", &["--json", "B minus A"][..]),
        ("reproduce", &["--tables", "--preset", "--reduced", "report.html"][..]),
        ("propose", &["--config", "--radii-m", "propose.rrd"][..]),
        ("bench render", &["--frames"][..]),
        ("bench meanshift", &["--sizes", "--sklearn-max-points", "PYTHON"][..]),
        ("bench proposals", &["--scene", "PYTHON"][..]),
        ("bench fusion", &["--frames"][..]),
        ("bench scale", &["--voxels-mm", "--unthinned-max-points", "--experiment"][..]),
    ] {
        let o = countertop().args(sub.split(' ')).arg("--help").output().unwrap();
        assert!(o.status.success());
        let s = String::from_utf8_lossy(&o.stdout);
        for w in words {
            assert!(s.contains(w), "`countertop {sub} --help` lacks {w}:\n{s}");
        }
        assert!(s.contains("Example"), "`countertop {sub} --help` has no example");
    }
    // The top level names every subcommand (it said "run, synth, inspect").
    let o = countertop().arg("--help").output().unwrap();
    let s = String::from_utf8_lossy(&o.stdout);
    for sub in ["run", "status", "shard", "cache", "synth", "propose", "bench", "inspect", "compare", "reproduce"] {
        assert!(s.lines().any(|l| l.trim_start().starts_with(sub)), "`countertop --help` lacks {sub}:\n{s}");
    }
}

#[test]
fn smoke_experiment_writes_a_complete_run_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("smoke");
    let o = run_with(&[], &out);
    assert!(o.status.success(), "smoke run failed:\n{}", String::from_utf8_lossy(&o.stderr));
    for f in ["run.rrd", "config.toml", "results.json", "results.md", "recall_vs_iou.png", "env.json"] {
        let p = out.join(f);
        assert!(p.is_file() && std::fs::metadata(&p).unwrap().len() > 0, "{f} missing or empty");
    }
    assert!(!tmp.path().join("smoke.partial").exists());

    // The resolved config is complete (defaults filled) and runs again as it is.
    let resolved = std::fs::read_to_string(out.join("config.toml")).unwrap();
    assert!(resolved.contains("min_visible_points"), "plugin defaults are written out:\n{resolved}");
    let again = tmp.path().join("again");
    // On one thread (`--threads 1`), with the same numbers.
    let o = countertop()
        .arg("run")
        .arg(out.join("config.toml"))
        .args(["--quiet", "--threads", "1", "--out"])
        .arg(&again)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let env: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(again.join("env.json")).unwrap()).unwrap();
    assert_eq!(env["threads"], 1, "{env}");
    let a: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    let b: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(again.join("results.json")).unwrap()).unwrap();
    assert_eq!(a["proposals"], b["proposals"], "same config, same numbers");

    // The terminal's summary: the figure without the transparent object, the paper's, and
    // where every table is.
    let stdout = String::from_utf8_lossy(&o.stdout);
    for s in ["without the transparent object", "the paper, on GMU Kitchens: 85.8% (90.8%)", "every table: "] {
        assert!(stdout.contains(s), "{s:?} missing:\n{stdout}");
    }
    assert!(stdout.contains(&again.join("results.md").display().to_string()), "{stdout}");
    assert!(a.get("reduced").is_none() && !stdout.contains("reduced schedule"), "{stdout}");

    // The recording's id names the configuration: the same for the same configuration, another
    // for a changed value (two runs opened together stay two recordings); its name, the run.
    let id = |rrd: &Path| {
        let o = Command::new(rerun_cli()).args(["rrd", "print"]).arg(rrd).output().unwrap();
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        text.lines().find(|l| l.contains("\"smoke-seed0")).map(|l| l.trim().to_string()).unwrap_or(text)
    };
    let other = tmp.path().join("other");
    let o = countertop()
        .args(["run", "--set", "proposals.radii_m=[0.05]", "--out"])
        .arg(&other)
        .arg(smoke())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Not --quiet, with stderr not a terminal (a batch job's log): a line as each stage starts
    // computing and as it ends, and progress lines instead of bars.
    let log = String::from_utf8_lossy(&o.stderr);
    for s in [
        "stage proposals multi_view/gmu_scene_001: computing",
        "stage proposals multi_view/gmu_scene_001: done (",
        "stage fusion gmu_scene_001: loaded from the cache",
    ] {
        assert!(log.contains(s), "{s:?} missing from stderr:\n{log}");
    }
    assert!(!log.contains('\r') && !log.contains("\x1b["), "no bar drawn into a log:\n{log}");
    let (first, same, changed) = (id(&out.join("run.rrd")), id(&again.join("run.rrd")), id(&other.join("run.rrd")));
    assert!(first.starts_with("\"smoke-seed0-") && first.len() == "\"smoke-seed0-\",".len() + 12, "{first}");
    assert_eq!(first, same);
    assert_ne!(first, changed);
    let tree = countertop_record::inspect::entity_tree(&other.join("run.rrd")).unwrap();
    assert!(
        tree.keys().any(|k| k.contains("__properties")),
        "no recording name: {:?}",
        tree.keys().take(5).collect::<Vec<_>>()
    );

    // `compare` names exactly the key that differs, and each figure's change is B minus A.
    let o = countertop().args(["compare", "--json"]).arg(&out).arg(&other).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let c: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let keys: Vec<&str> = c["config"].as_array().unwrap().iter().map(|k| k["key"].as_str().unwrap()).collect();
    // (The resolved configuration's name of it: a kind's parameters are in its subtable.)
    assert_eq!(keys, ["proposals.multi_view.radii_m"], "{c}");
    assert_eq!(c["overrides"], serde_json::json!([[], ["proposals.radii_m=[0.05]"]]), "{c}");
    assert_eq!(c["config"][0]["a"], "[0.03, 0.05, 0.08]");
    assert_eq!(c["config"][0]["b"], "[0.05]");
    let b: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(other.join("results.json")).unwrap()).unwrap();
    let mv = c["proposals"].as_array().unwrap().iter().find(|m| m["method"] == "multi_view").unwrap();
    let (ra, rb) = (
        a["proposals"]["multi_view"]["recall_at_0.5"]["avg"].as_f64().unwrap(),
        b["proposals"]["multi_view"]["recall_at_0.5"]["avg"].as_f64().unwrap(),
    );
    assert_eq!(mv["recall_at_05"]["delta"].as_f64(), Some(rb - ra));
    let (pa, pb) = (
        a["proposals"]["multi_view"]["proposals_per_frame"].as_f64().unwrap(),
        b["proposals"]["multi_view"]["proposals_per_frame"].as_f64().unwrap(),
    );
    assert!(pb < pa, "one radius gives fewer proposals: {pa} against {pb}");
    assert_eq!(mv["proposals_per_frame"]["delta"].as_f64(), Some(pb - pa));
    let o = countertop().arg("compare").arg(&out).arg(&other).output().unwrap();
    let md = String::from_utf8_lossy(&o.stdout);
    let delta = format!("{:+.1}", 100.0 * (rb - ra));
    for s in
        ["1 configuration key differs", "`proposals.multi_view.radii_m`", "`--set proposals.radii_m=[0.05]`", &delta]
    {
        assert!(md.contains(s), "{s:?} missing:\n{md}");
    }
    let o = countertop().arg("compare").arg(&out).arg(&again).output().unwrap();
    let md = String::from_utf8_lossy(&o.stdout);
    assert!(md.contains("The configurations are the same.") && md.contains("+0.0"), "{md}");
    let o = countertop().arg("compare").arg(&out).arg(tmp.path().join("nowhere")).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("nowhere") && e.contains("no such run directory"), "{e}");

    // results.json has the documented fields, with recall as fractions.
    assert_eq!(a["schema_version"], 1);
    let mv = &a["proposals"]["multi_view"];
    let avg = mv["recall_at_0.5"]["avg"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&avg));
    assert!(avg >= 0.5, "multi-view recall on the tiny kitchen is {avg}");
    assert!(mv["proposals_per_frame"].as_f64().unwrap() > 0.0);
    assert_eq!(mv["recall_vs_iou"].as_array().unwrap().len(), 11);
    let env: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("env.json")).unwrap()).unwrap();
    assert_eq!(env["seed"], 0);
    assert!(env["command_line"].as_array().unwrap().len() > 2);
    // Built in a git checkout, env.json names its commit (it was always null); elsewhere null.
    let head = Command::new("git")
        .args(["-C", env!("CARGO_MANIFEST_DIR"), "rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
    match (&head, env["git_commit"].as_str()) {
        (Some(sha), Some(commit)) => {
            assert!(commit == sha || commit == format!("{sha}+modified"), "git_commit {commit:?}, HEAD {sha}")
        }
        (None, None) => {}
        (h, c) => panic!("HEAD {h:?} but env.json's git_commit is {c:?}"),
    }

    // The real Rerun tooling accepts the recording.
    rrd_verify(&out.join("run.rrd"));

    // `inspect` reads the run directory and the recording.
    let o = countertop().arg("inspect").arg(&out).output().unwrap();
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("multi_view"));
    let o = countertop().arg("inspect").arg(out.join("run.rrd")).arg("--json").output().unwrap();
    let tree: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(tree.get("world/gmu_scene_001/fused").is_some(), "{tree}");
    // The curated cuboids the default view shows: the best per object and the best-ranked.
    for e in ["world/gmu_scene_001/curated/multi_view/best", "world/gmu_scene_001/curated/multi_view/top"] {
        assert!(tree.get(e).is_some_and(|c| c.to_string().contains("Boxes3D")), "{e}: {tree}");
    }
    assert!(!String::from_utf8_lossy(&o.stderr).contains("warning"), "a finished recording has its footer");

    // A recording that is empty or cut short is said to be so, not listed as a smaller tree.
    let whole = std::fs::read(out.join("run.rrd")).unwrap();
    for (name, len) in [("empty.rrd", 0), ("ten.rrd", 10)] {
        let p = tmp.path().join(name);
        std::fs::write(&p, &whole[..len]).unwrap();
        let o = countertop().arg("inspect").arg(&p).output().unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains(name) && e.contains("not a recording"), "{name}: {e}");
    }
    let cut = tmp.path().join("cut.rrd");
    std::fs::write(&cut, &whole[..whole.len() / 2]).unwrap();
    let o = countertop().arg("inspect").arg(&cut).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("cut.rrd") && e.contains("cut short"), "a truncated recording is not passed off as whole: {e}");
}

#[test]
fn an_existing_non_empty_out_dir_is_not_overwritten() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("keep.txt"), "precious").unwrap();
    let o = run_with(&[], tmp.path());
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("not empty"));
    assert_eq!(std::fs::read_to_string(tmp.path().join("keep.txt")).unwrap(), "precious");
}

#[test]
fn synth_writes_the_gmu_layout_and_inspect_reads_it() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("tiny");
    let o = countertop().args(["synth", "--preset", "tiny", "--seed", "2", "--out"]).arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let scene = out.join("GMU_Kitchens/gmu_scene_001");
    for f in ["Images/rgb_1.png", "Depths/depth_12.png", "Annotations/rgb_3.xml", "sparse/0/images.txt"] {
        assert!(scene.join(f).is_file(), "{f} missing");
    }
    assert!(out.join("truth/gmu_scene_001/poses.txt").is_file());
    assert!(out.join("truth/gmu_scene_001/masks/mask_12.png").is_file());
    rrd_verify(&out.join("synth.rrd"));
    for f in [
        "BigBird/red_bull/NP1_0.jpg",
        "BigBird/red_bull/NP5_330.jpg",
        "BigBird/red_bull/masks/NP3_90_mask.pbm",
        "backgrounds/kitchen_003.png",
        "rgbd-scenes-v2/imgs/scene_01/00000-color.png",
        "rgbd-scenes-v2/pc/01.label",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let o = countertop().arg("inspect").arg(&out).arg("--json").output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["kind"], "gmu_kitchens");
    assert_eq!(v["scenes"][0]["frames"], 12);
    let rows = &v["table1"];
    assert_eq!(rows[0]["frames"], 12);
    let n = rows[0]["objects"].as_u64().unwrap();
    assert!((10..=16).contains(&n), "{n} objects");
    assert!(rows[0]["dense_points"].as_u64().unwrap() > 10_000);
    assert!(rows[0]["sparse_points"].as_u64().unwrap() > 100);
    let o = countertop().arg("inspect").arg(&out).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains("| gmu_scene_001 |"));
    // An empty image is not a frame (a warning names it); a garbage sparse model is an error
    // naming the file, not a blank cell.
    let scene = out.join("GMU_Kitchens/gmu_scene_001");
    std::fs::write(scene.join("Images/rgb_999.png"), "").unwrap();
    let o = countertop().arg("inspect").arg(&out).arg("--json").output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["table1"][0]["frames"], 12);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("rgb_999.png") && e.contains("empty"), "{e}");
    std::fs::write(scene.join("sparse/0/points3D.txt"), "1 garbage\n").unwrap();
    let o = countertop().arg("inspect").arg(&out).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("points3D.txt"), "{e}");
    let o = countertop().args(["synth", "--preset", "huge", "--out"]).arg(tmp.path().join("x")).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("tiny"));
}

#[test]
fn synth_is_byte_identical_for_a_seed_and_differs_for_another() {
    let tmp = tempfile::tempdir().unwrap();
    let generate = |name: &str, seed: &str| {
        let out = tmp.path().join(name);
        let o = countertop().args(["synth", "--preset", "tiny", "--seed", seed, "--out"]).arg(&out).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        out
    };
    let (a, b, c) = (generate("a", "7"), generate("b", "7"), generate("c", "8"));
    fn files(root: &Path, dir: &Path, out: &mut Vec<(String, Vec<u8>)>) {
        let mut entries: Vec<_> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                files(root, &p, out);
            } else if p.extension().is_some_and(|e| e == "rrd") {
                // The recording of what was made carries wall-clock log times; the data does not.
                continue;
            } else {
                out.push((p.strip_prefix(root).unwrap().display().to_string(), std::fs::read(&p).unwrap()));
            }
        }
    }
    let (mut fa, mut fb, mut fc) = (Vec::new(), Vec::new(), Vec::new());
    files(&a, &a, &mut fa);
    files(&b, &b, &mut fb);
    files(&c, &c, &mut fc);
    assert!(fa.len() > 40, "{} files", fa.len());
    assert_eq!(fa.len(), fb.len());
    for (x, y) in fa.iter().zip(&fb) {
        assert_eq!(x.0, y.0);
        assert!(x.1 == y.1, "{} differs between two runs with the same seed", x.0);
    }
    let img = |f: &[(String, Vec<u8>)]| f.iter().find(|(n, _)| n.ends_with("Images/rgb_1.png")).unwrap().1.clone();
    assert_ne!(img(&fa), img(&fc), "another seed gives another scene");
}

/// The best IoU any of `props` (proposals.json's `proposals`) reaches with `b`.
fn best_iou(props: &[serde_json::Value], b: &countertop_core::Box2) -> f32 {
    props
        .iter()
        .map(|p| serde_json::from_value::<countertop_core::Box2>(p["bbox"].clone()).unwrap().iou(b))
        .fold(0.0, f32::max)
}

#[test]
fn propose_defaults_are_for_real_depth_and_find_the_objects_of_real_frames() {
    let tmp = tempfile::tempdir().unwrap();
    // A PCL Kinect frame the real-depth settings were chosen on, and the TUM desk, held out
    // from that choice (tests/real/*/README.md).
    let frames: [(&str, &str, &[&str]); 2] = [
        (
            "tests/real/pcl/floor_bottles",
            "milk_cartoon_all_small_clorox",
            &["--color", "tests/real/pcl/floor_bottles/milk_cartoon_all_small_clorox.pcd"],
        ),
        (
            "tests/real/tum_heldout/desk",
            "desk",
            &[
                "--color",
                "tests/real/tum_heldout/desk/desk_rgb.png",
                "--depth",
                "tests/real/tum_heldout/desk/desk_depth.png",
                "--intrinsics",
                "525,525,319.5,239.5",
                "--depth-units-per-m",
                "5000",
            ],
        ),
    ];
    let run = |args: &[&str], extra: &[&str], to: &str| -> (serde_json::Value, String) {
        let out = tmp.path().join(to);
        let o = countertop()
            .current_dir(workspace())
            .arg("propose")
            .args(args)
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{extra:?}: {}", String::from_utf8_lossy(&o.stderr));
        let j = serde_json::from_str(&std::fs::read_to_string(out.join("proposals.json")).unwrap()).unwrap();
        (j, String::from_utf8_lossy(&o.stdout).into_owned())
    };
    for (i, (dir, frame, args)) in frames.iter().enumerate() {
        let text = std::fs::read_to_string(workspace().join(dir).join("boxes.toml")).unwrap();
        let gt: toml::Table = toml::from_str(&text).unwrap();
        // The solid objects with depth: what a 3D method can find.
        let solid: Vec<countertop_core::Box2> = gt["object"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|o| o["frame"].as_str() == Some(*frame))
            .filter(|o| {
                !["flat", "no_depth", "transparent"].iter().any(|k| o.get(*k).and_then(|v| v.as_bool()) == Some(true))
            })
            .map(|o| {
                let b: Vec<f32> = o["box"].as_array().unwrap().iter().map(|v| v.as_integer().unwrap() as f32).collect();
                countertop_core::Box2::new(b[0], b[1], b[2], b[3])
            })
            .collect();
        let found = |j: &serde_json::Value| {
            let props = j["proposals"].as_array().unwrap();
            solid.iter().filter(|b| best_iou(props, b) >= 0.5).count()
        };
        let (default, said) = run(args, &[], &format!("d{i}"));
        let (file, _) = run(args, &["--config", "experiments/real/pcl.toml"], &format!("f{i}"));
        let (paper, said_paper) = run(args, &["--profile", "paper"], &format!("p{i}"));
        // Without flags: the real-depth profile, said so, the same boxes as the file it names.
        assert!(said.contains("real-depth profile") && said.contains("experiments/real/pcl.toml"), "{said}");
        assert!(said_paper.contains("paper profile"), "{said_paper}");
        assert_eq!(default["proposals"], file["proposals"], "{dir}");
        assert_eq!(default["parameters"], file["parameters"], "{dir}");
        // The kitchens' settings find few of a real frame's objects; the defaults most of
        // them (floor_bottles: all 4 solid objects; the desk: 9 of its 13 at IoU 0.5, the
        // kitchens' settings 3).
        let (d, p) = (found(&default), found(&paper));
        let floor = [4, 9][i];
        assert!(d >= floor && d > p, "{dir}: defaults found {d} of {}, the paper profile {p}", solid.len());
    }
}

#[test]
fn propose_on_a_users_rgbd_pair() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let o = countertop().args(["synth", "--preset", "tiny", "--out"]).arg(&data).output().unwrap();
    assert!(o.status.success());
    let scene = data.join("GMU_Kitchens/gmu_scene_001");
    let out = tmp.path().join("props");
    let args = |intr: &str, depth: &Path| {
        let mut c = countertop();
        c.arg("propose").arg("--color").arg(scene.join("Images/rgb_6.png")).arg("--depth").arg(depth);
        c.args(["--depth-units-per-m", "1000", "--intrinsics", intr, "--out"]).arg(&out);
        c.output().unwrap()
    };
    // The tiny preset's camera: Kinect v2 colour scaled to 240x135.
    let o = args("131.0,131.4,119.5,66.6", &scene.join("Depths/depth_6.png"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("proposals.json")).unwrap()).unwrap();
    let props = j["proposals"].as_array().unwrap();
    assert!(!props.is_empty());
    for p in props {
        let b = &p["bbox"];
        assert!(b["min_x"].as_f64().unwrap() >= 0.0 && b["max_x"].as_f64().unwrap() <= 240.0);
    }
    assert!(out.join("proposals.png").is_file());
    // Every box names its cuboid; the score and the frame are documented; planes are listed.
    let cuboids = j["cuboids"].as_array().unwrap();
    assert!(!cuboids.is_empty() && !j["planes"].as_array().unwrap().is_empty(), "{j}");
    for p in props {
        let c = p["cuboid"].as_u64().expect("a box without its cuboid") as usize;
        assert!(c < cuboids.len());
        assert!(p["score"].as_f64().unwrap() <= cuboids[c]["points"].as_f64().unwrap(), "{p}");
    }
    assert!(j["score"].as_str().unwrap().contains("points") && j["camera_frame"].is_string(), "{j}");
    // The recording of it: the frame's cloud, planes, clusters, cuboids and boxes.
    rrd_verify(&out.join("propose.rrd"));
    let tree = countertop_record::inspect::entity_tree(&out.join("propose.rrd")).unwrap();
    for e in ["world/propose/fused", "world/propose/planes", "world/propose/proposals3d/single_view"] {
        assert!(tree.contains_key(e), "{e} missing: {:?}", tree.keys().collect::<Vec<_>>());
    }
    assert!(tree.keys().any(|k| k.starts_with("world/propose/clusters/")), "{:?}", tree.keys().collect::<Vec<_>>());
    // An experiment file's settings: its radii are used, and a flag overrides them.
    let smoke_text = std::fs::read_to_string(smoke()).unwrap();
    let one_radius = tmp.path().join("one_radius.toml");
    std::fs::write(&one_radius, smoke_text.replace("radii_m = [0.03, 0.05, 0.08]", "radii_m = [0.05]")).unwrap();
    let with = |extra: &[&str], to: &Path| -> serde_json::Value {
        let mut c = countertop();
        c.arg("propose").arg("--color").arg(scene.join("Images/rgb_6.png"));
        c.arg("--depth").arg(scene.join("Depths/depth_6.png"));
        c.args(["--intrinsics", "131.0,131.4,119.5,66.6", "--out"]).arg(to).args(extra);
        let o = c.output().unwrap();
        assert!(o.status.success(), "{extra:?}: {}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_str(&std::fs::read_to_string(to.join("proposals.json")).unwrap()).unwrap()
    };
    let from_file = with(&["--config", one_radius.to_str().unwrap()], &tmp.path().join("p1"));
    let by_flag = with(&["--config", smoke().to_str().unwrap(), "--radii-m", "0.05"], &tmp.path().join("p2"));
    assert_eq!(from_file["proposals"], by_flag["proposals"]);
    assert_eq!(from_file["parameters"]["proposals"]["single_view"]["radii_m"], serde_json::json!([0.05]));
    assert!(from_file["cuboids"].as_array().unwrap().len() < cuboids.len(), "one radius, fewer cuboids");
    let image_only = tmp.path().join("ss.toml");
    std::fs::write(&image_only, smoke_text.replace("kind = \"multi_view\"", "kind = \"selective_search\"")).unwrap();
    let o = countertop()
        .arg("propose")
        .arg("--config")
        .arg(&image_only)
        .arg("--color")
        .arg(scene.join("Images/rgb_6.png"))
        .arg("--depth")
        .arg(scene.join("Depths/depth_6.png"))
        .args(["--intrinsics", "131.0,131.4,119.5,66.6", "--out"])
        .arg(tmp.path().join("p3"))
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("ss.toml") && e.contains("no 3D method"), "{e}");
    let o = args("131.0,131.4", &scene.join("Depths/depth_6.png"));
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--intrinsics"));
    // Values that used to give 0 proposals with exit 0, or an error about a TOML line the
    // user never wrote.
    let flag = |extra: &[&str]| {
        let mut c = countertop();
        c.arg("propose")
            .arg("--color")
            .arg(scene.join("Images/rgb_6.png"))
            .arg("--depth")
            .arg(scene.join("Depths/depth_6.png"));
        c.args(["--intrinsics", "131.0,131.4,119.5,66.6", "--out"]).arg(&out).args(extra);
        let o = c.output().unwrap();
        assert!(!o.status.success(), "{extra:?} was accepted");
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    for v in ["inf", "1e-30", "NaN", "0"] {
        let e = flag(&["--depth-units-per-m", v]);
        assert!(e.contains("--depth-units-per-m") && e.contains("1000000"), "{v}: {e}");
    }
    let e = flag(&["--max-proposals", "18446744073709551615"]);
    assert!(e.contains("--max-proposals") && !e.contains("TOML"), "{e}");
    let e = flag(&["--max-proposals", "0"]);
    assert!(e.contains("--max-proposals"), "{e}");
    let o = args("131.0,131.4,119.5,66.6", &scene.join("Depths/missing.png"));
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("missing.png"));
    // A colour image given as depth is refused with what was expected.
    let o = args("131.0,131.4,119.5,66.6", &scene.join("Images/rgb_6.png"));
    assert!(
        !o.status.success() && String::from_utf8_lossy(&o.stderr).contains("16-bit"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // A real organized PCD cloud (PCL's test data) alone: depth and camera come from it.
    let pcd = workspace().join("tests/real/pcl/floor_bottles/milk_cartoon_all_small_clorox.pcd");
    let o =
        countertop().arg("propose").arg("--color").arg(&pcd).arg("--out").arg(tmp.path().join("p4")).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success() && e.contains("fx 525.00") && e.contains("cx 319.50"), "{e}");
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("p4/proposals.json")).unwrap()).unwrap();
    assert!(j["proposals"].as_array().is_some_and(|p| !p.is_empty()), "{j}");
    // The real-frame experiment's single view as it is: its depth-edge regions are proposed
    // (and recorded), which the same file without them does not give.
    let real = workspace().join("experiments/real/pcl.toml");
    let no_edges = tmp.path().join("no_edges.toml");
    let real_text = std::fs::read_to_string(&real).unwrap();
    assert!(real_text.contains("depth_edges = true"));
    std::fs::write(&no_edges, real_text.replace("depth_edges = true", "depth_edges = false")).unwrap();
    let on_pcd = |config: &Path, to: &str| -> serde_json::Value {
        let o = countertop()
            .arg("propose")
            .arg("--color")
            .arg(&pcd)
            .arg("--config")
            .arg(config)
            .arg("--out")
            .arg(tmp.path().join(to))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join(to).join("proposals.json")).unwrap()).unwrap()
    };
    let (with_edges, without) = (on_pcd(&real, "p6"), on_pcd(&no_edges, "p7"));
    assert_eq!(with_edges["parameters"]["proposals"]["single_view"]["depth_edges"], serde_json::json!(true));
    assert_ne!(with_edges["proposals"], without["proposals"]);
    let tree = countertop_record::inspect::entity_tree(&tmp.path().join("p6/propose.rrd")).unwrap();
    assert!(tree.keys().any(|k| k.contains("depth_edges")), "{:?}", tree.keys().collect::<Vec<_>>());
    // Without --intrinsics, a PNG is refused with what to give.
    let o = countertop()
        .arg("propose")
        .arg("--color")
        .arg(scene.join("Images/rgb_6.png"))
        .arg("--depth")
        .arg(scene.join("Depths/depth_6.png"))
        .arg("--out")
        .arg(tmp.path().join("p5"))
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("--intrinsics FX,FY,CX,CY") && e.contains(".pcd"), "{e}");
}

#[test]
fn a_closed_stdout_ends_the_program_quietly() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    assert!(run_with(&["--no-cache"], &out).status.success());
    // The reader is gone before countertop writes its first line (it decodes the recording
    // first): every write then fails with a broken pipe.
    let mut child = countertop()
        .arg("inspect")
        .arg(out.join("run.rrd"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(matches!(o.status.code(), Some(0) | Some(141)), "exit {:?}:\n{stderr}", o.status);
    assert!(!stderr.contains("panicked") && !stderr.contains("backtrace"), "{stderr}");
}

#[test]
fn a_partial_directory_countertop_did_not_make_is_never_touched() {
    let tmp = tempfile::tempdir().unwrap();
    for (cmd, out) in [("run", tmp.path().join("mine")), ("synth", tmp.path().join("data"))] {
        let partial = out.with_file_name(format!("{}.partial", out.file_name().unwrap().to_string_lossy()));
        std::fs::create_dir_all(&partial).unwrap();
        std::fs::write(partial.join("precious.txt"), "a week of work").unwrap();
        let o = match cmd {
            "run" => run_with(&["--no-cache"], &out),
            _ => countertop().args(["synth", "--preset", "tiny", "--out"]).arg(&out).output().unwrap(),
        };
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{cmd} replaced a .partial it did not make");
        assert!(
            stderr.contains(&partial.display().to_string()) && stderr.contains("not made by countertop"),
            "{stderr}"
        );
        assert_eq!(std::fs::read_to_string(partial.join("precious.txt")).unwrap(), "a week of work");
    }
}

#[test]
fn a_second_run_into_the_same_directory_fails_at_once_naming_the_first() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let exp = workspace().join("experiments/paper/table4_detection.toml");
    let mut first = countertop()
        .args(["run", "--reduced", "--quiet", "--no-cache", "--out"])
        .arg(&out)
        .arg(&exp)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let lock = tmp.path().join("run.partial/.countertop-run.lock");
    let started = std::time::Instant::now();
    while std::fs::read_to_string(&lock).map_or(true, |s| s.trim().is_empty()) {
        assert!(started.elapsed().as_secs() < 60, "the first run never took its lock");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let second =
        countertop().args(["run", "--reduced", "--quiet", "--no-cache", "--out"]).arg(&out).arg(&exp).output().unwrap();
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert!(!second.status.success(), "two runs wrote one directory");
    assert!(stderr.contains(&format!("pid {}", first.id())), "{stderr}");
    assert!(first.wait().unwrap().success(), "the first run is unharmed");
    assert!(out.join("results.json").is_file());
    // A reduced run says so, in results.json and above its tables.
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(r["reduced"], true);
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(md.contains("**The reduced schedule**") && md.contains("not comparable with"), "{md}");
}

/// The headless browser (Debian's chromium, installed by scripts/setup.sh).
fn chromium() -> Command {
    let bin = std::env::var_os("CHROMIUM").unwrap_or_else(|| "chromium".into());
    let mut c = Command::new(bin);
    c.args(["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars"]);
    c
}

#[test]
fn reproduce_reduced_writes_a_report_a_real_browser_renders_and_a_second_call_loads_everything() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let reproduce = |out: &Path| {
        let o = countertop()
            .current_dir(workspace())
            .args(["reproduce", "--reduced", "--quiet", "--out"])
            .arg(out)
            .arg("--cache")
            .arg(&cache)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read_to_string(out.join("report.md")).unwrap()
    };
    let first = tmp.path().join("first");
    let md = reproduce(&first);
    for s in [
        "## The paper's findings",
        "multi-view 3D proposals recall more than single-view ones (Table 2)",
        "CNN Scene Folds detects better than Turntable Background (Table 4)",
        "## Table 1: the data",
        "## Table 2: proposals on the kitchens",
        "## Table3",
        "## Table 4: detection on the kitchens",
        "## Table 5: detection on the easy scenes",
        "multi_view (paper)",
        "**The reduced schedule**",
        "Rerun SDK 0.36.3",
    ] {
        let s = if s == "## Table3" { "## Table 3: easy scenes against the kitchens" } else { s };
        assert!(md.contains(s), "{s:?} missing from report.md:\n{md}");
    }
    // Every finding is judged, none left unmeasured.
    assert_eq!(md.matches("- **Holds**").count() + md.matches("- **Does not hold here**").count(), 5, "{md}");
    // Single-view methods keep no scene cuboids: no "single_view: 0" read as a failure.
    assert!(!md.contains("single_view: 0") && md.contains("– (per frame, not kept)"), "{md}");

    // The report's own figures: recall against proposals per frame across methods, AP per
    // class of the detection tables; each drawn (not blank) and named in report.md.
    for fig in ["recall_vs_proposals.png", "ap_per_class_table4.png", "ap_per_class_table5.png"] {
        assert!(md.contains(&format!("](figures/{fig})")), "{fig} is not in report.md:\n{md}");
        let img = image::open(first.join("figures").join(fig)).unwrap().to_rgb8();
        let coloured = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(coloured * 20 > img.len(), "{fig} is nearly blank ({coloured} of {} pixels drawn)", img.len());
    }
    assert!(md.contains("Made by `countertop reproduce --reduced"), "the report names its command:\n{md}");

    // The HTML page is self-contained: figures embedded, nothing fetched.
    let html = std::fs::read_to_string(first.join("report.html")).unwrap();
    assert!(html.matches("data:image/png;base64,").count() >= 7, "the figures are embedded");
    assert!(!html.contains("src=\"http") && !html.contains("href=\"http"), "the page fetches nothing");
    // A real browser renders it: a screenshot that is not blank, and the tables' text in the
    // page it laid out.
    let shot = tmp.path().join("report.png");
    let url = format!("file://{}", first.join("report.html").display());
    let o = chromium()
        .arg(format!("--screenshot={}", shot.display()))
        .arg("--window-size=1280,2400")
        .arg(&url)
        .output()
        .expect("chromium runs (scripts/setup.sh installs Debian's chromium)");
    assert!(o.status.success() && shot.is_file(), "{}", String::from_utf8_lossy(&o.stderr));
    let img = image::open(&shot).unwrap().to_rgb8();
    let dark = img.pixels().filter(|p| p.0.iter().map(|&c| c as u32).sum::<u32>() < 300).count();
    let colours: std::collections::HashSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
    assert!(
        dark * 200 > img.len() / 3 && colours.len() > 50,
        "a blank page: {dark} dark pixels, {} colours",
        colours.len()
    );
    let o = chromium().arg("--dump-dom").arg(&url).output().unwrap();
    let dom = String::from_utf8_lossy(&o.stdout);
    for s in ["<table>", "Table 4: detection on the kitchens", "cnn_scene_folds (ours)", "The paper's findings"] {
        assert!(dom.contains(s), "{s:?} missing from the rendered page");
    }

    // A second call computes nothing: every stage comes from the cache, with the same findings.
    let second = tmp.path().join("second");
    let again = reproduce(&second);
    let findings = |m: &str| m[m.find("## The paper's findings").unwrap()..m.find("## Table 1").unwrap()].to_string();
    assert_eq!(findings(&md), findings(&again));
    for run in std::fs::read_dir(&second).unwrap().flatten().filter(|e| e.path().is_dir() && e.file_name() != "figures")
    {
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(run.path().join("results.json")).unwrap()).unwrap();
        let computed: Vec<&serde_json::Value> = r["stages"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|s| s["loaded"] == false && s["stage"] != "evaluation")
            .collect();
        assert!(computed.is_empty(), "{}: computed again {computed:?}", run.path().display());
    }

    // Bad arguments and a folder that is not its own are refused, the folder untouched.
    let o = countertop().current_dir(workspace()).args(["reproduce", "--tables", "2,7"]).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("--tables") && e.contains("1 to 5"), "{e}");
    let theirs = tmp.path().join("theirs");
    std::fs::create_dir(&theirs).unwrap();
    std::fs::write(theirs.join("notes.txt"), "mine").unwrap();
    let o =
        countertop().current_dir(workspace()).args(["reproduce", "--reduced", "--out"]).arg(&theirs).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("not empty"), "{e}");
    assert_eq!(std::fs::read_dir(&theirs).unwrap().count(), 1);
}

#[test]
fn connect_streams_the_recording_to_the_address_and_a_viewer_going_away_does_not_stop_the_run() {
    use std::io::Read as _;
    // A listener that takes the connection, reads what the run sends, then goes away (a viewer
    // closed in the middle of a run).
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let got = std::thread::spawn(move || {
        let (mut c, _) = listener.accept().unwrap();
        c.set_read_timeout(Some(std::time::Duration::from_secs(20))).unwrap();
        let mut buf = vec![0u8; 64];
        let mut n = 0;
        while n < 24 {
            match c.read(&mut buf[n..]) {
                Ok(0) | Err(_) => break,
                Ok(k) => n += k,
            }
        }
        buf.truncate(n);
        buf
    });
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("live");
    let o = run_with(&["--connect", &addr.to_string()], &out);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "a viewer going away stopped the run: {e}");
    assert!(e.contains("went away") && e.contains(&addr.to_string()), "{e}");
    // What reached the address is a gRPC (HTTP/2) stream, as Rerun's viewer takes.
    let bytes = got.join().unwrap();
    assert!(bytes.starts_with(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n"), "{:?}", String::from_utf8_lossy(&bytes));
    // The file is written all the same.
    rrd_verify(&out.join("run.rrd"));
    let o = countertop().args(["run", "--spawn", "--connect", "127.0.0.1:1"]).arg(smoke()).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("cannot be used with"));
}

#[test]
fn notebooks_execute_on_a_smoke_run_and_a_reduced_table4_run() {
    let tmp = tempfile::tempdir().unwrap();
    let (smoke_dir, table4_dir) = (tmp.path().join("smoke"), tmp.path().join("table4"));
    let o = run_with(&[], &smoke_dir);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = countertop()
        .arg("run")
        .arg(workspace().join("experiments/paper/table4_detection.toml"))
        .args(["--reduced", "--quiet", "--out"])
        .arg(&table4_dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // results.json keeps each class's precision-recall curve for the notebook, its recall
    // rising to the class's true positives over its ground truth.
    let r = common::results(&table4_dir);
    let curves: Vec<&serde_json::Value> = r["detection"]
        .as_object()
        .unwrap()
        .values()
        .flat_map(|b| b["report"]["classes"].as_array().unwrap())
        .filter(|c| c.get("curve").is_some())
        .collect();
    assert!(!curves.is_empty(), "no precision-recall curve in results.json");
    for c in curves {
        let last = c["curve"].as_array().unwrap().last().unwrap();
        let want = c["true_positives"].as_f64().unwrap() / c["ground_truth"].as_f64().unwrap();
        assert!((last[0].as_f64().unwrap() - want).abs() < 1e-6, "{c}");
    }
    let runs = format!("{}:{}", smoke_dir.display(), table4_dir.display());
    let figures = tmp.path().join("figures");
    for (book, made) in [
        ("proposals", &["recall_vs_iou.png", "missed_by_size_and_visibility.png"][..]),
        ("detection", &["ap_per_class.png", "precision_recall_per_class.png", "training_loss.png"][..]),
        ("recording", &["fused_from_above.png"][..]),
    ] {
        // The notebook as a user has it, executed by Jupyter (nbconvert, installed by setup.sh).
        let o = Command::new("python3")
            .args(["-m", "jupyter", "nbconvert", "--to", "notebook", "--execute", "--output-dir"])
            .arg(tmp.path().join("executed"))
            .arg(workspace().join(format!("notebooks/{book}.ipynb")))
            .env("COUNTERTOP_RUNS", &runs)
            .env("COUNTERTOP_FIGURES", &figures)
            .output()
            .expect("python3 runs (scripts/setup.sh installs nbconvert)");
        assert!(o.status.success(), "{book}.ipynb failed:\n{}", String::from_utf8_lossy(&o.stderr));
        for f in made {
            let p = figures.join(f);
            let img = image::open(&p).unwrap_or_else(|e| panic!("{book}: {f}: {e}")).to_rgb8();
            let colours: std::collections::HashSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
            assert!(colours.len() > 20, "{book}: {f} is blank");
        }
        let executed = std::fs::read_to_string(tmp.path().join(format!("executed/{book}.ipynb"))).unwrap();
        assert!(!executed.contains("\"output_type\": \"error\""), "{book}: a cell failed");
    }
    // The training curves come from the recording: the reduced Table 4 run has some.
    let executed = std::fs::read_to_string(tmp.path().join("executed/detection.ipynb")).unwrap();
    assert!(!executed.contains("0 training curves"), "no training curve was read from run.rrd");
}

#[test]
fn bench_proposals_on_a_real_folder_tables_every_frame_and_its_planes_and_takes_overrides() {
    let o = countertop()
        .current_dir(workspace())
        .args(["bench", "proposals", "--real", "tests/real/pcl", "--skip-peers"])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // One row per annotated frame with its solid objects (tests/real/pcl/README.md: 4, 6, 11),
    // the pooled row, and the planes of each frame's cloud.
    for row in
        ["| floor_bottles | milk_cartoon_all_small_clorox | 4 |", "| floor_laptop |", "| office | office1 | 11 |"]
    {
        assert!(out.contains(row), "{row}:\n{out}");
    }
    assert!(out.contains("| all | | |") && out.contains("/21)"), "{out}");
    // Every solid object single view missed is named, with how close it came: as many names
    // as the pooled row says are missing.
    let all = out.lines().find(|l| l.starts_with("| all | | |")).unwrap();
    let found: usize = all.split(" (").nth(1).and_then(|t| t.split('/').next()).unwrap().parse().unwrap();
    let named: usize = out
        .lines()
        .filter(|l| l.contains(" | single_view | "))
        .map(|l| l.split(" | single_view | ").nth(1).unwrap().matches(" (0.").count())
        .sum();
    assert_eq!(named, 21 - found, "{out}");
    // Each frame's plane coverage (the `ours coverage` column), in frame order.
    let coverage = |out: &str| -> Vec<f64> {
        let planes = out.split("Planes on each frame's own cloud").nth(1).expect("the planes table");
        planes
            .lines()
            .filter(|l| l.starts_with("| ") && l.contains("% |"))
            .map(|l| l.split(" | ").nth(4).unwrap().trim_end_matches('%').parse().unwrap())
            .collect()
    };
    let configured = coverage(&out);
    assert_eq!(configured.len(), 3, "{out}");
    // One component swapped by --set: with the Hough planes polished they cover more of some
    // frame and less of none (the polish only keeps what raises the coverage), at least what
    // Open3D 0.20's segment_plane reached at its best on these clouds (as many planes, the
    // same 1.2 cm, iterations swept to 10,000: 96.4, 96.6 and 87.0%, the bench with its
    // peers, `countertop bench proposals --real`), and the table says what was set.
    let o = countertop()
        .current_dir(workspace())
        .args(["bench", "proposals", "--real", "tests/real/pcl", "--skip-peers"])
        .args(["--set", "planes.hough.polish_iterations=1000"])
        .output()
        .unwrap();
    let polished = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(polished.contains("--set planes.hough.polish_iterations=1000"), "{polished}");
    let more = coverage(&polished);
    assert!(more.iter().zip(&configured).all(|(a, b)| a >= b), "{more:?} against {configured:?}");
    assert!(more.iter().zip(&configured).any(|(a, b)| a > b), "{more:?} against {configured:?}");
    for (c, open3d) in more.iter().zip([96.4, 96.6, 87.0]) {
        assert!(*c >= open3d, "{more:?}");
    }
    let o = countertop()
        .current_dir(workspace())
        .args(["bench", "proposals", "--real", "tests/real/pcl", "--set", "planes.hough.polish_iters=3"])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("polish_iters"), "{e}");
    let o = countertop().args(["bench", "proposals", "--real", "/nonexistent/frames"]).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("/nonexistent/frames") && e.contains("boxes.toml"), "{e}");
}

#[test]
fn bench_scale_tables_each_density_with_the_working_cloud_and_the_growth() {
    let o = countertop()
        .args(["bench", "scale", "--voxels-mm", "20,7", "--unthinned-max-points", "1000000"])
        .current_dir(workspace())
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{out}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("working_voxel_m = 0.005"), "{out}");
    let cells = |prefix: &str| -> Vec<String> {
        let line = out.lines().find(|l| l.starts_with(prefix)).unwrap_or_else(|| panic!("no {prefix} row:\n{out}"));
        line.split('|').map(|c| c.trim().to_string()).collect()
    };
    let (coarse, fine) = (cells("| 20 mm |"), cells("| 7 mm |"));
    let n = |c: &[String], i: usize| c[i].parse::<usize>().unwrap();
    // Columns: voxel, fused points, fusion s, working points, ...
    assert!(n(&fine, 2) > 4 * n(&coarse, 2), "7 mm is denser than 20 mm: {fine:?} {coarse:?}");
    // 20 mm is coarser than the working voxel: worked on as it is; 7 mm is thinned.
    assert_eq!(n(&coarse, 4), n(&coarse, 2));
    assert!(n(&fine, 4) < n(&fine, 2));
    // The cloud as it is was run beside it at 7 mm, and each column has its exponent.
    assert!(fine.last().is_some_and(|c| c.is_empty()) && fine[12].contains(" s, "), "{fine:?}");
    assert!(cells("| growth (log-log slope) |").iter().filter(|c| c.starts_with("N^")).count() >= 3, "{out}");
}

#[test]
fn bench_alexnet_tables_burn_against_pytorch_with_and_without_lrn() {
    let o = countertop()
        .args(["bench", "alexnet", "--archs", "alexnet_small", "--iterations", "1", "--thread-counts", "1"])
        .current_dir(workspace())
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{out}\n{}", String::from_utf8_lossy(&o.stderr));
    for lrn in ["yes", "no"] {
        let prefix = format!("| alexnet_small | {lrn} | 64x64 | 32 | 1 | 1 |");
        let row = out.lines().find(|l| l.starts_with(&prefix)).unwrap_or_else(|| panic!("no {prefix} row:\n{out}"));
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        let (burn, torch): (f64, f64) = (
            cells[7].parse().unwrap(),
            cells[8].parse().unwrap_or_else(|_| panic!("PyTorch did not run (scripts/setup.sh installs torch): {row}")),
        );
        assert!(burn > 0.0 && torch > 0.0, "{row}");
        // The ratio is the two figures' (to the printed precision).
        let ratio: f64 = cells[9].trim_end_matches('x').parse().unwrap();
        assert!((ratio - burn / torch).abs() < 0.02 + 0.01 * ratio, "{row}");
        // The scoring table: ours batched, burn's forward, PyTorch's, and both ratios.
        let prefix = format!("| alexnet_small | {lrn} | 1 |");
        let row = out.lines().find(|l| l.starts_with(&prefix)).unwrap_or_else(|| panic!("no {prefix} row:\n{out}"));
        let cells: Vec<f64> =
            row.split('|').map(str::trim).skip(4).filter_map(|c| c.trim_end_matches('x').parse().ok()).collect();
        assert_eq!(cells.len(), 5, "{row}");
        assert!(cells[..3].iter().all(|v| *v > 0.0), "{row}");
        assert!((cells[3] - cells[0] / cells[2]).abs() < 0.02 + 0.01 * cells[3], "{row}");
        assert!((cells[4] - cells[0] / cells[1]).abs() < 0.02 + 0.01 * cells[4], "{row}");
    }
    assert!(out.contains("PyTorch: threads 1 torch 2.15.0"), "{out}");
}

#[test]
fn bench_rpn_trains_ours_and_torchvisions_on_the_same_kitchens_and_tables_both() {
    let o = countertop()
        .args([
            "bench",
            "rpn",
            "--train-scenes",
            "0",
            "--test-scenes",
            "1",
            "--iterations",
            "4",
            "--frame-stride",
            "30",
            "--test-stride",
            "30",
            "--short-side",
            "180",
            "--threads",
            "1",
        ])
        .current_dir(workspace())
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{out}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        out.contains("4 steps, 1 image each; backbone alexnet_small, input short side 180 px; 1 threads each"),
        "{out}"
    );
    let cells = |prefix: &str| -> Vec<String> {
        let row = out.lines().find(|l| l.starts_with(prefix)).unwrap_or_else(|| panic!("no {prefix} row:\n{out}"));
        row.split('|').map(|c| c.trim().to_string()).collect()
    };
    let ours = cells("| ours (burn flex) |");
    let theirs = cells("| torchvision (PyTorch CPU) |");
    for row in [&ours, &theirs] {
        let train: f64 =
            row[2].parse().unwrap_or_else(|_| panic!("torchvision did not run (scripts/setup.sh): {row:?}"));
        assert!(train > 0.0, "{row:?}");
        // Recall grows with the budget and is a percentage.
        let r: Vec<f64> = row[5..9].iter().map(|c| c.trim_end_matches('%').parse().unwrap()).collect();
        assert!(r.windows(2).all(|w| w[0] <= w[1]) && r[3] <= 100.0, "{row:?}");
        let per_frame: f64 = row[10].parse().unwrap();
        assert!(per_frame > 0.0 && per_frame <= 3000.0, "{row:?}");
    }
    assert!(out.contains("training time ours / torchvision = "), "{out}");
    assert!(out.contains("torchvision: torch 2.15.0"), "{out}");
}

#[test]
fn inspect_reads_a_dataset_folder_of_any_kind() {
    // The Shelf & Tote views: found as that kind, with the camera, the depth's units and
    // encoding, and the boxes per object.
    let o = countertop().arg("inspect").arg(workspace().join("tests/real/shelf_tote")).output().unwrap();
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for w in [
        "`shelf_tote` dataset",
        "fx 615.20",
        "rotated left by 3",
        "12 boxes of 4 objects",
        "| kleenex_tissue_box | 3 | 3 | yes |",
    ] {
        assert!(s.contains(w), "lacks {w:?}:\n{s}");
    }
    // A folder of one's own frames, as JSON.
    let o = countertop().arg("inspect").arg(workspace().join("tests/real/tum_heldout")).arg("--json").output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["kind"], "rgbd_folder");
    assert_eq!(v["scenes"][0]["depth_units_per_m"], 5000.0, "camera.toml's units: {v}");
    // The wrong kind, or no kind at all, is an error naming the folder.
    let o = countertop()
        .args(["inspect", "--kind", "tum_rgbd"])
        .arg(workspace().join("tests/real/shelf_tote"))
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("shelf_tote") && e.contains("tum_rgbd"), "{e}");
    let empty = tempfile::tempdir().unwrap();
    let o = countertop().arg("inspect").arg(empty.path()).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("no dataset kind reads this folder"), "{e}");
}
