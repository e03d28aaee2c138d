//! The run as stages with a cache, as a user meets it: a second run loads what did not change
//! and gives the same results to the bit; a killed run resumes and ends as an uninterrupted
//! one; a changed parameter or input file recomputes exactly the stages that depend on it; a
//! corrupt entry is found and recomputed; two runs share one cache at once.

mod common;

use common::{comparable, countertop, results, rrd_verify, workspace};
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn experiment(name: &str) -> PathBuf {
    workspace().join("experiments").join(name)
}

/// `countertop run EXP --out OUT` plus `args`; panics on failure. Returns stderr.
fn run(exp: &Path, out: &Path, args: &[&str]) -> String {
    let o: Output = countertop().arg("run").arg(exp).arg("--out").arg(out).args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "countertop run {} {args:?} failed:\n{stderr}", exp.display());
    stderr
}

/// `(stage, shard)` of the stages computed (not loaded) in a run.
fn computed(dir: &Path) -> Vec<(String, String)> {
    results(dir)["stages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["loaded"] == false && s["stage"] != "evaluation")
        .map(|s| (s["stage"].as_str().unwrap().to_string(), s["shard"].as_str().unwrap().to_string()))
        .collect()
}

fn loaded(dir: &Path) -> usize {
    results(dir)["stages"].as_array().unwrap().iter().filter(|s| s["loaded"] == true).count()
}

fn entity_paths(rrd: &Path) -> Vec<String> {
    let o = countertop().arg("inspect").arg(rrd).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).lines().map(str::to_string).collect()
}

#[test]
fn results_are_the_same_to_the_bit_with_and_without_the_cache() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let cache = cache.to_str().unwrap();
    for (exp, extra) in [("smoke.toml", None), ("paper/table4_detection.toml", Some("--reduced"))] {
        let exp = experiment(exp);
        let args = |more: &[&'static str]| -> Vec<&str> {
            let mut a: Vec<&str> = extra.into_iter().collect();
            a.extend_from_slice(more);
            a
        };
        let name = exp.file_stem().unwrap().to_string_lossy().to_string();
        let (cold, warm, none) = (
            tmp.path().join(format!("{name}-cold")),
            tmp.path().join(format!("{name}-warm")),
            tmp.path().join(format!("{name}-none")),
        );
        let mut a = args(&["--cache"]);
        a.push(cache);
        run(&exp, &cold, &a);
        run(&exp, &warm, &a);
        run(&exp, &none, &args(&["--no-cache", "--quiet"]));
        assert_eq!(loaded(&cold), 0, "{name}: the first run computes everything");
        assert!(computed(&warm).is_empty(), "{name}: the second run computes {:?}", computed(&warm));
        assert!(loaded(&warm) > 0);
        let c = comparable(results(&cold));
        assert_eq!(c, comparable(results(&warm)), "{name}: cached results differ");
        assert_eq!(c, comparable(results(&none)), "{name}: results without the cache differ");
        for f in ["gt_matches.csv", "config.toml"] {
            assert_eq!(
                std::fs::read(cold.join(f)).unwrap(),
                std::fs::read(warm.join(f)).unwrap(),
                "{name}: {f} differs"
            );
        }
        rrd_verify(&warm.join("run.rrd"));
        assert_eq!(
            entity_paths(&cold.join("run.rrd")),
            entity_paths(&warm.join("run.rrd")),
            "{name}: recordings differ"
        );
        // The shards in two worker processes, then the join: the same results again.
        let local = tmp.path().join(format!("{name}-local"));
        let own_cache = tmp.path().join(format!("{name}-local-cache"));
        let mut a = args(&["--executor", "local", "--jobs", "2", "--cache"]);
        a.push(own_cache.to_str().unwrap());
        let stderr = run(&exp, &local, &a);
        assert!(stderr.contains("layer proposals"), "{stderr}");
        assert!(computed(&local).is_empty(), "{name}: the join computed {:?}", computed(&local));
        assert_eq!(c, comparable(results(&local)), "{name}: results of the local executor differ");
        assert!(local.join("logs").is_dir() && local.join("shards.json").is_file());
        assert_eq!(
            entity_paths(&cold.join("run.rrd")),
            entity_paths(&local.join("run.rrd")),
            "{name}: recordings differ"
        );
    }
}

#[test]
fn a_killed_run_resumes_and_ends_as_an_uninterrupted_one() {
    let tmp = tempfile::tempdir().unwrap();
    let exp = experiment("paper/table4_detection.toml");
    let whole = tmp.path().join("whole");
    run(&exp, &whole, &["--reduced", "--cache", tmp.path().join("cache-a").to_str().unwrap()]);

    let killed = tmp.path().join("killed");
    let cache = tmp.path().join("cache-b");
    let mut child = countertop()
        .arg("run")
        .arg(&exp)
        .args(["--reduced", "--out"])
        .arg(&killed)
        .arg("--cache")
        .arg(&cache)
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    // Wait for a training stage to have finished, then kill -9.
    let stderr = child.stderr.take().unwrap();
    let mut seen = Vec::new();
    for line in BufReader::new(stderr).lines() {
        let line = line.unwrap();
        let done = line.starts_with("stage detection_training") && line.contains(": done");
        seen.push(line);
        if done {
            break;
        }
    }
    child.kill().unwrap();
    let _ = child.wait();
    assert!(seen.iter().any(|l| l.starts_with("stage detection_training")), "no training stage finished:\n{seen:#?}");
    assert!(!killed.exists() && tmp.path().join("killed.partial").is_dir(), "the killed run must stay .partial");
    // The killed run's recording is complete up to its last stage (it is flushed, footer and
    // all, after each): it verifies, and holds a part of the whole run's entities.
    let partial = tmp.path().join("killed.partial/run.rrd");
    rrd_verify(&partial);
    let (some, all) = (entity_paths(&partial), entity_paths(&whole.join("run.rrd")));
    assert!(some.iter().any(|p| p.starts_with("world/")), "{some:#?}");
    assert!(some.iter().all(|p| all.contains(p)), "{some:#?}");

    let stderr = run(&exp, &killed, &["--reduced", "--cache", cache.to_str().unwrap()]);
    assert!(stderr.contains("continuing the interrupted run"), "{stderr}");
    assert!(loaded(&killed) > 0, "the resumed run loads what the killed one finished");
    assert_eq!(comparable(results(&killed)), comparable(results(&whole)), "the resumed run's results differ");
    rrd_verify(&killed.join("run.rrd"));
    assert_eq!(entity_paths(&killed.join("run.rrd")), entity_paths(&whole.join("run.rrd")));
    assert!(!tmp.path().join("killed.partial").exists());
}

/// Ctrl-C (SIGINT): the run stops after the stage being computed, exits 130 saying where the
/// run is, and leaves a recording that verifies; the same command continues it to the results
/// of an uninterrupted run.
#[test]
fn ctrl_c_stops_at_a_stage_boundary_and_the_same_command_continues() {
    let tmp = tempfile::tempdir().unwrap();
    let exp = experiment("smoke.toml");
    let whole = tmp.path().join("whole");
    run(&exp, &whole, &["--cache", tmp.path().join("cache-a").to_str().unwrap()]);
    let stopped = tmp.path().join("stopped");
    let cache = tmp.path().join("cache-b");
    let mut child = countertop()
        .arg("run")
        .arg(&exp)
        .arg("--out")
        .arg(&stopped)
        .arg("--cache")
        .arg(&cache)
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let mut seen = Vec::new();
    for line in lines.by_ref() {
        let line = line.unwrap();
        let first = line.starts_with("stage ") && line.contains(": done");
        seen.push(line);
        if first {
            break;
        }
    }
    assert!(Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap().success());
    seen.extend(lines.map_while(Result::ok));
    let status = child.wait().unwrap();
    let text = seen.join("\n");
    assert_eq!(status.code(), Some(130), "{text}");
    assert!(text.contains("stopped; the run stays in") && text.contains("stopped.partial"), "{text}");
    assert!(!stopped.exists() && tmp.path().join("stopped.partial").is_dir(), "the run stays .partial");
    rrd_verify(&tmp.path().join("stopped.partial/run.rrd"));

    let stderr = run(&exp, &stopped, &["--cache", cache.to_str().unwrap()]);
    assert!(stderr.contains("continuing the interrupted run"), "{stderr}");
    assert!(loaded(&stopped) > 0, "the continued run loads what the stopped one finished");
    assert_eq!(comparable(results(&stopped)), comparable(results(&whole)), "the continued run's results differ");
}

/// Two TUM-layout sequences of four 32x24 frames each: a from-disk dataset whose files a
/// test can touch.
fn tum_dataset(root: &Path) {
    for (s, name) in ["rgbd_dataset_freiburg1_a", "rgbd_dataset_freiburg1_b"].iter().enumerate() {
        let d = root.join(name);
        std::fs::create_dir_all(d.join("rgb")).unwrap();
        std::fs::create_dir_all(d.join("depth")).unwrap();
        let (mut rgb, mut depth, mut gt) = (String::new(), String::new(), String::new());
        for k in 0..4 {
            let t = format!("{}.{k}", 10 + s);
            let mut img = image::RgbImage::new(32, 24);
            let mut dep = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(32, 24);
            for (x, y, p) in img.enumerate_pixels_mut() {
                let near = (8..16).contains(&x) && (8..16).contains(&y);
                *p = if near { image::Rgb([200, 30, 30]) } else { image::Rgb([90, 90, 90]) };
                dep.put_pixel(x, y, image::Luma([if near { 3000 } else { 6000 }]));
            }
            img.save(d.join(format!("rgb/{t}.png"))).unwrap();
            dep.save(d.join(format!("depth/{t}.png"))).unwrap();
            rgb += &format!("{t} rgb/{t}.png\n");
            depth += &format!("{t} depth/{t}.png\n");
            gt += &format!("{t} {} 0 0 0 0 0 1\n", 0.01 * k as f64);
        }
        std::fs::write(d.join("rgb.txt"), rgb).unwrap();
        std::fs::write(d.join("depth.txt"), depth).unwrap();
        std::fs::write(d.join("groundtruth.txt"), gt).unwrap();
    }
}

#[test]
fn a_change_recomputes_exactly_the_stages_that_depend_on_it() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let c = ["--quiet", "--cache", cache.to_str().unwrap()];
    let smoke = experiment("smoke.toml");
    let out = |n: &str| tmp.path().join(n);
    run(&smoke, &out("base"), &c);
    let with = |set: &str| -> Vec<String> {
        let mut a = c.to_vec();
        a.extend(["--set", set]);
        let o = out(&set.replace(['/', '"', ' ', '[', ']', ','], "_"));
        run(&smoke, &o, &a);
        computed(&o).into_iter().map(|(stage, _)| stage).collect()
    };
    assert_eq!(with("fusion.voxel_size_m=0.012"), ["fusion", "proposals"]);
    assert_eq!(with("proposals.radii_m=[0.03, 0.05]"), ["proposals"]);
    assert_eq!(with("planes.hough.min_plane_size=300"), ["proposals"]);
    assert_eq!(with("clusterer.mean_shift.min_points=25"), ["proposals"]);
    assert!(with("recording.max_frames_logged=3").is_empty(), "the recording's settings are not part of any key");
    assert!(with("evaluation.min_visible_fraction=0.2").is_empty(), "evaluation runs every time, cached stages stay");
    assert_eq!(with("experiment.seed=1"), ["dataset", "poses", "fusion", "proposals"]);
    // Switching the plane detector back and forth: both are kept.
    assert_eq!(with("planes.kind=ransac"), ["proposals"]);
    assert!(with("planes.kind=hough").is_empty());

    // A dataset on disk: touching one file of one sequence recomputes that sequence only.
    let data = tmp.path().join("tum");
    tum_dataset(&data);
    let t = format!("dataset={{ kind = \"tum_rgbd\", path = {:?} }}", data.display().to_string());
    let tum = |n: &str| {
        let o = out(n);
        let mut a = c.to_vec();
        a.extend(["--set", &t, "--set", "proposals.kind=single_view"]);
        run(&smoke, &o, &a);
        computed(&o)
    };
    assert_eq!(tum("tum1").len(), 8, "two sequences, four stages each");
    assert!(tum("tum2").is_empty());
    let touched = data.join("rgbd_dataset_freiburg1_b/depth/11.2.png");
    let bytes = std::fs::read(&touched).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(20));
    std::fs::write(&touched, &bytes).unwrap();
    let again = tum("tum3");
    let stages: Vec<&str> = again.iter().map(|(s, _)| s.as_str()).collect();
    assert_eq!(stages, ["dataset", "poses", "fusion", "proposals"], "{again:?}");
    assert!(again.iter().all(|(_, shard)| shard.ends_with("rgbd_dataset_freiburg1_b")), "{again:?}");
}

#[test]
fn a_corrupt_entry_is_recomputed_with_a_warning_and_runs_share_a_cache() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let c = ["--quiet", "--cache", cache.to_str().unwrap()];
    let smoke = experiment("smoke.toml");
    run(&smoke, &tmp.path().join("first"), &c);
    // Flip one byte of the fused cloud's artifact.
    let ply = walk(&cache).into_iter().find(|p| p.ends_with("fused.ply")).expect("a cached fused cloud");
    let mut bytes = std::fs::read(&ply).unwrap();
    let k = bytes.len() - 7;
    bytes[k] ^= 0x40;
    std::fs::write(&ply, bytes).unwrap();
    let stderr = run(&smoke, &tmp.path().join("second"), &c);
    assert!(stderr.contains("fused.ply") && stderr.contains("checksum"), "the corruption is reported:\n{stderr}");
    let r = results(&tmp.path().join("second"));
    assert!(r["warnings"].as_array().is_some_and(|w| w.iter().any(|w| w.as_str().unwrap_or("").contains("fused.ply"))));
    assert_eq!(computed(&tmp.path().join("second")), [("fusion".to_string(), "gmu_scene_001".to_string())]);
    let strip = |mut v: Value| {
        v.as_object_mut().unwrap().remove("warnings");
        comparable(v)
    };
    assert_eq!(strip(r), strip(results(&tmp.path().join("first"))));

    // Two runs at once on one (new) cache: the same results as one run.
    let shared = tmp.path().join("shared");
    let spawn = |n: &str| {
        countertop()
            .arg("run")
            .arg(experiment("paper/table4_detection.toml"))
            .args(["--reduced", "--quiet", "--cache"])
            .arg(&shared)
            .arg("--out")
            .arg(tmp.path().join(n))
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn("a"), spawn("b"));
    for ch in [a, b] {
        let o = ch.wait_with_output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let one = tmp.path().join("alone");
    run(&experiment("paper/table4_detection.toml"), &one, &["--reduced", "--quiet", "--no-cache"]);
    let want = comparable(results(&one));
    assert_eq!(comparable(results(&tmp.path().join("a"))), want);
    assert_eq!(comparable(results(&tmp.path().join("b"))), want);
    // Between them every stage was computed once: the second waited for the first's entry.
    let total = computed(&tmp.path().join("a")).len() + computed(&tmp.path().join("b")).len();
    assert_eq!(total, computed(&one).len(), "each stage computed once by one of the two runs");

    // The cache commands see the entries and can empty it.
    let ls = countertop().args(["cache", "ls", "--json", "--cache"]).arg(&shared).output().unwrap();
    let rows: Value = serde_json::from_slice(&ls.stdout).unwrap();
    assert_eq!(rows.as_array().unwrap().len(), total);
    let gc = countertop().args(["cache", "gc", "--max-size", "0", "--cache"]).arg(&shared).output().unwrap();
    assert!(gc.status.success());
    let ls = countertop().args(["cache", "ls", "--json", "--cache"]).arg(&shared).output().unwrap();
    assert_eq!(serde_json::from_slice::<Value>(&ls.stdout).unwrap().as_array().unwrap().len(), 0);
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// A file without `[cache]` and a command line without `--cache` use the default cache
/// (`$COUNTERTOP_CACHE` here), as `run --help` says: the second run loads every stage. (A
/// derived default once turned the cache off for such files.)
#[test]
fn without_cache_flags_or_section_the_default_cache_is_used() {
    let tmp = tempfile::tempdir().unwrap();
    let exp = experiment("smoke.toml");
    assert!(!std::fs::read_to_string(&exp).unwrap().contains("[cache]"));
    let cache = tmp.path().join("default-cache");
    for out in ["first", "second"] {
        let o = countertop()
            .env("COUNTERTOP_CACHE", &cache)
            .args(["run", "-q"])
            .arg(&exp)
            .arg("--out")
            .arg(tmp.path().join(out))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert!(cache.is_dir(), "no cache at {}", cache.display());
    let second = tmp.path().join("second");
    assert!(computed(&second).is_empty(), "computed again: {:?}", computed(&second));
    assert!(loaded(&second) >= 4, "{}", results(&second)["stages"]);
    let env: Value = serde_json::from_str(&std::fs::read_to_string(second.join("env.json")).unwrap()).unwrap();
    assert_eq!(env["cache"].as_str().map(PathBuf::from), Some(cache), "{env}");
}
