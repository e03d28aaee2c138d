//! The Slurm executor on a real (one-node) Slurm cluster: `.ci/run` starts one with
//! `scripts/slurm-local.sh start` and sets `SLURM_CONF`. Without one these tests fail: they
//! check countertop against the real scheduler, not a stand-in.

mod common;

use common::{comparable, countertop, results, workspace};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn cluster() {
    let conf = std::env::var_os("SLURM_CONF").map(PathBuf::from);
    assert!(
        conf.as_ref().is_some_and(|c| c.is_file()),
        "these tests need a Slurm cluster: eval \"$(bash scripts/slurm-local.sh start)\" (as .ci/run does)"
    );
    let o = Command::new("sinfo").arg("-h").output().expect("sinfo runs");
    assert!(o.status.success(), "the cluster does not answer: {}", String::from_utf8_lossy(&o.stderr));
}

fn table4() -> PathBuf {
    workspace().join("experiments/paper/table4_detection.toml")
}

/// One core per shard, so that the two-core node runs two at a time.
const ONE_CORE: [&str; 12] = [
    "--set",
    "executor.slurm.resources.dataset.cpus_per_task=1",
    "--set",
    "executor.slurm.resources.fusion.cpus_per_task=1",
    "--set",
    "executor.slurm.resources.proposals.cpus_per_task=1",
    "--set",
    "executor.slurm.resources.detection_training.cpus_per_task=1",
    "--set",
    "executor.slurm.resources.detection_scoring.cpus_per_task=1",
    "--set",
    "executor.slurm.resources.join.cpus_per_task=1",
];

fn run(args: &[&str]) -> Output {
    countertop().arg("run").args(args).output().unwrap()
}

fn ok(o: Output) -> String {
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "{stderr}\n{}", String::from_utf8_lossy(&o.stdout));
    stderr
}

fn jobs(partial: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(partial.join("slurm/jobs.json")).unwrap()).unwrap()
}

fn squeue(ids: &[String]) -> String {
    let o = Command::new("squeue").args(["-h", "-r", "-o", "%i %T", "-j", &ids.join(",")]).output().unwrap();
    String::from_utf8_lossy(&o.stdout).to_string()
}

fn all_ids(j: &Value) -> Vec<String> {
    j["layers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l[1].as_str().unwrap().to_string())
        .chain(j["join"].as_str().map(String::from))
        .collect()
}

#[test]
fn table4_reduced_through_slurm_equals_the_inline_run_and_a_cancelled_shard_is_resubmitted() {
    cluster();
    let tmp = tempfile::tempdir().unwrap();
    let t = |n: &str| tmp.path().join(n);
    let exp = table4();
    let exp = exp.to_str().unwrap();
    // Replicate 0 of the first baseline trains long enough to be cancelled while it runs (its
    // other two replicates, as long, would only add a minute of CI). 150 iterations were enough
    // until training got faster: on a faster machine they took 3.2 s, and the
    // shard finished within the 2 s between the cancel's SIGTERM and its SIGKILL; 600 run four
    // times as long.
    let slow =
        ["--set", "detection.baseline.0.classifier.iterations=600", "--set", "detection.baseline.0.replicates=1"];
    let inline = t("inline");
    let inline_args: Vec<&str> = [exp, "--reduced", "--quiet", "--no-cache", "--out", inline.to_str().unwrap()]
        .into_iter()
        .chain(slow)
        .collect();
    ok(run(&inline_args));

    let out = t("slurm");
    let cache = t("cache");
    let base: Vec<&str> =
        [exp, "--reduced", "--executor", "slurm", "--out", out.to_str().unwrap(), "--cache", cache.to_str().unwrap()]
            .into_iter()
            .chain(slow)
            .chain(ONE_CORE)
            .collect();
    let o = run(&base);
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    ok(o);
    assert!(stdout.contains("submitted to Slurm"), "{stdout}");
    let partial = t("slurm.partial");
    let first = jobs(&partial);
    // A second submission while the first one's jobs are queued is refused, naming them, and
    // submits nothing.
    let o = run(&base);
    let e = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(!o.status.success() && e.contains("still being computed by Slurm jobs"), "{e}");
    assert_eq!(jobs(&partial), first, "the refused submission changed jobs.json");
    let training = first["layers"].as_array().unwrap().iter().find(|l| l[0] == "detection_training").unwrap()[1]
        .as_str()
        .unwrap()
        .to_string();
    // Cancel the first training shard once it runs.
    let task = format!("{training}_0");
    let started = Instant::now();
    while !squeue(&[training.clone()]).lines().any(|l| l == format!("{task} RUNNING")) {
        assert!(started.elapsed() < Duration::from_secs(240), "{task} never ran:\n{}", squeue(&[training.clone()]));
        std::thread::sleep(Duration::from_millis(100));
    }
    // The controller's cancel (not `--signal KILL`, which goes to slurmd and is lost while the
    // batch step is still being launched): SIGTERM, then SIGKILL after the local cluster's
    // KillWait of 2 s, well before the 600-iteration training ends; under SIGTERM alone a
    // shard would finish and commit its stage.
    assert!(Command::new("scancel").arg(&task).status().unwrap().success());
    // Its dependents can never run: the cluster drops them (kill_invalid_depend).
    let ids = all_ids(&first);
    let started = Instant::now();
    while !squeue(&ids).trim().is_empty() {
        assert!(started.elapsed() < Duration::from_secs(300), "the jobs did not drain:\n{}", squeue(&ids));
        std::thread::sleep(Duration::from_millis(500));
    }
    assert!(!out.join("results.json").exists());
    let status = countertop().args(["status"]).arg(&partial).arg("--cache").arg(&cache).output().unwrap();
    let status = String::from_utf8_lossy(&status.stdout).to_string();
    assert!(status.contains("detection_training") && status.contains("turntable/fold1/rep0"), "{status}");
    // The finished stages report what their longest shard took, from the shards' logs.
    let dataset = status.lines().find(|l| l.starts_with("| dataset |")).expect("the dataset row");
    assert!(dataset.ends_with(" MiB |") && dataset.contains(" s | "), "{status}");

    // A script in the run directory resubmits by hand: its shards run again (from the cache).
    let script = std::fs::read_dir(partial.join("slurm"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.file_name().is_some_and(|n| n.to_string_lossy().ends_with("-dataset.sbatch")));
    let script = script.expect("the dataset layer's script");
    let o = Command::new("sbatch").args(["--wait", "--parsable"]).arg(&script).output().unwrap();
    assert!(o.status.success(), "sbatch {}: {}", script.display(), String::from_utf8_lossy(&o.stderr));

    // The same command again, waiting: only what is missing goes in.
    let mut again = base.clone();
    again.push("--wait");
    ok(run(&again));
    let second: Value = serde_json::from_str(&std::fs::read_to_string(out.join("slurm/jobs.json")).unwrap()).unwrap();
    let layers = second["layers"].as_array().unwrap();
    assert!(
        layers.iter().all(|l| !["dataset", "poses", "fusion", "proposals"].contains(&l[0].as_str().unwrap())),
        "{second}"
    );
    let resubmitted = layers.iter().find(|l| l[0] == "detection_training").expect("the training layer")[2].clone();
    assert_eq!(resubmitted, serde_json::json!([0]), "exactly the cancelled shard: {second}");
    assert_eq!(comparable(results(&out)), comparable(results(&inline)), "results through Slurm differ from inline");

    // sacct lists the array tasks.
    let sacct = Command::new("sacct").args(["-n", "-X", "-o", "JobID,State", "-j", &training]).output().unwrap();
    let sacct = String::from_utf8_lossy(&sacct.stdout).to_string();
    assert!(sacct.contains(&format!("{training}_1")) && sacct.contains("COMPLETED"), "{sacct}");
    assert!(sacct.contains(&task) && sacct.contains("CANCELLED"), "{sacct}");
}

#[test]
fn slurm_errors_name_the_command_and_slurms_message_and_leave_the_run_resumable() {
    cluster();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let smoke = workspace().join("experiments/smoke.toml");
    let cache = tmp.path().join("cache");
    let args = |more: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = vec![
            smoke.display().to_string(),
            "--executor".into(),
            "slurm".into(),
            "--out".into(),
            out.display().to_string(),
            "--cache".into(),
            cache.display().to_string(),
        ];
        a.extend(more.iter().map(|s| s.to_string()));
        a
    };
    let o = countertop().arg("run").args(args(&["--set", "executor.slurm.bin_dir=\"/nonexistent\""])).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("/nonexistent/") && e.contains("slurm-local.sh"), "{e}");
    let o = countertop()
        .arg("run")
        .args(args(&["--set", "executor.slurm.partition=\"nosuchpartition\""]))
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("sbatch") && e.contains("nosuchpartition"), "{e}");
    assert!(tmp.path().join("run.partial").is_dir(), "the run stays resumable");
    // Then it goes through.
    let o = countertop().arg("run").args(args(&["--wait"])).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("results.json").is_file());
}
