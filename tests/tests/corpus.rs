//! The malformed-input corpus (`tests/corpus/`): every file there is listed in
//! `tests/corpus/expected.toml` with the reader it goes to and what must happen: an `error`
//! naming the file (and saying each string of `says`), a `warning` (the reader returns, and a
//! warning says each string of `says`), or `accepted` (no error and no warning). Each case runs
//! on its own thread under a time limit, so a hang or a panic is counted and reported, not
//! fatal to the rest; an abort (a failed allocation) ends the test binary, which fails it.
//!
//! The files are made by `tests/corpus/generate.py` (run it after adding a case; it rewrites
//! the files and the manifest). The book's corpus page (docs/src/internals/corpus.md) shows
//! the counts per reader, and is checked against them here, so it cannot go stale.
//!
//! The same binary holds the readers' fuzz targets (`corpus/fuzz.rs`, seeded from these
//! files) and the property tests of projection, plane detection and clustering
//! (`corpus/properties.rs`): one test binary to link instead of three.

use countertop_datasets::{bigbird, calib, colmap, gmu, mat, ply, redwood, tum, voc, washington};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

#[path = "corpus/fuzz.rs"]
mod fuzz;
#[path = "corpus/properties.rs"]
mod properties;

#[derive(Deserialize)]
struct Manifest {
    case: Vec<Case>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct Case {
    /// The file or folder, relative to `tests/corpus`.
    path: String,
    reader: String,
    expect: Expect,
    /// What the error or warning must say (besides the file's name, for errors).
    #[serde(default)]
    says: Vec<String>,
    /// What the case is (for the reader of the manifest).
    #[allow(dead_code)]
    why: String,
}

#[derive(Deserialize, Clone, Copy, PartialEq, Eq, Debug)]
#[serde(rename_all = "lowercase")]
enum Expect {
    Error,
    Warning,
    Accepted,
}

/// What a reader did: `Ok(warnings)` or `Err(message)`.
type Outcome = Result<Vec<String>, String>;

/// What a reader returned: its warnings and, for the fuzz targets' checks, its value as
/// `{:?}` (empty where the value is large or has no `Debug`).
#[derive(Debug, Default)]
struct Read {
    warnings: Vec<String>,
    value: String,
}

fn ok<T: std::fmt::Debug>(r: Result<T, impl std::fmt::Display>) -> Result<Read, String> {
    // `{:#}`: the whole chain of an anyhow error, as the CLI prints it.
    r.map(|v| Read { warnings: Vec::new(), value: format!("{v:?}") }).map_err(|e| format!("{e:#}"))
}

fn ok_opaque<T>(r: Result<T, impl std::fmt::Display>) -> Result<Read, String> {
    r.map(|_| Read::default()).map_err(|e| format!("{e:#}"))
}

fn with_notes<T>(r: Result<(T, gmu::LoadNotes), impl std::fmt::Display>) -> Result<Read, String> {
    r.map(|(_, notes)| Read { warnings: notes.warnings, value: String::new() }).map_err(|e| format!("{e:#}"))
}

fn read(reader: &str, path: &Path) -> Outcome {
    read_value(reader, path).map(|r| r.warnings)
}

/// The readers the corpus reaches, by the name the manifest uses.
fn read_value(reader: &str, path: &Path) -> Result<Read, String> {
    match reader {
        "colmap_cameras_txt" => ok(colmap::read_cameras(path)),
        "colmap_images_txt" => ok(colmap::read_images(path)),
        "colmap_points_txt" => ok(colmap::read_points(path)),
        "colmap_cameras_bin" => ok(colmap::read_cameras_bin(path)),
        "colmap_images_bin" => ok(colmap::read_images_bin(path)),
        "colmap_points_bin" => ok(colmap::read_points_bin(path)),
        "colmap_model" => ok(colmap::read_model(path)),
        "ply" => ok(ply::read(path)),
        "mat" => ok_opaque(mat::read(path)),
        "gmu_poses" => ok(gmu::read_poses(path)),
        "gmu_boxes" => ok(gmu::read_boxes(path)),
        "gmu_scale" => ok(gmu::read_scale(path, 1)),
        "gmu_scene" => with_notes(gmu::load_scene(path, &path.join("GMU_Kitchens").join("gmu_scene_001"), None)),
        "washington_v1_boxes" => ok(washington::read_v1_boxes(path)),
        "voc" => ok(voc::read(path)),
        "calib" => ok(calib::read(path)),
        "tum_trajectory" => ok(tum::read_trajectory(path)),
        "tum_list" => ok(tum::read_file_list(path)),
        "tum_sequence" => with_notes(tum::load_sequence(path, &tum::TumOptions::default())),
        "redwood_log" => ok(redwood::read_log(path)),
        "redwood_sequence" => with_notes(redwood::load_sequence(
            path,
            &redwood::RedwoodOptions { trajectory: Some(path.join("trajectory.log")), ..Default::default() },
        )),
        "pbm" => ok(bigbird::read_pbm(path)),
        "rgb_image" => ok_opaque(countertop_core::Rgb8Image::read(path)),
        "depth_image" => ok_opaque(countertop_core::DepthImage::read(path, 1000.0)),
        "experiment" => {
            ok_opaque(countertop_runner::plan::Plan::build(&countertop_runner::builtin_registry(), path, Vec::new()))
        }
        other => Err(format!("the corpus names an unknown reader `{other}`")),
    }
}

/// How a case went wrong, or `None` when it did what the manifest says.
fn judge(case: &Case, path: &Path, outcome: &Outcome) -> Option<String> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let says_all = |text: &str| case.says.iter().filter(|s| !text.contains(s.as_str())).cloned().collect::<Vec<_>>();
    match (case.expect, outcome) {
        (Expect::Error, Err(e)) => {
            let mut missing = says_all(e);
            if !e.contains(name) {
                missing.insert(0, name.to_string());
            }
            (!missing.is_empty()).then(|| format!("the error does not say {missing:?}: {e}"))
        }
        (Expect::Error, Ok(w)) => Some(format!("accepted (warnings: {w:?}); expected an error")),
        (Expect::Warning, Ok(w)) if w.is_empty() => Some("accepted without a warning".into()),
        (Expect::Warning, Ok(w)) => {
            let all = w.join("\n");
            let missing = says_all(&all);
            (!missing.is_empty()).then(|| format!("no warning says {missing:?}: {all}"))
        }
        (Expect::Warning, Err(e)) => Some(format!("an error where a warning was expected: {e}")),
        (Expect::Accepted, Ok(w)) if w.is_empty() => None,
        (Expect::Accepted, Ok(w)) => Some(format!("warnings where none were expected: {w:?}")),
        (Expect::Accepted, Err(e)) => Some(format!("refused, expected accepted: {e}")),
    }
}

/// Runs `case` on a thread of its own: a panic or a hang comes back as an error to report.
fn run_case(root: &Path, case: &Case, limit: Duration) -> Result<Outcome, String> {
    let (tx, rx) = std::sync::mpsc::channel();
    let path = root.join(&case.path);
    let reader = case.reader.clone();
    std::thread::spawn(move || {
        let r = std::panic::catch_unwind(|| read(&reader, &path));
        let _ = tx.send(r);
    });
    match rx.recv_timeout(limit) {
        Ok(Ok(outcome)) => Ok(outcome),
        Ok(Err(panic)) => {
            let msg = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            Err(format!("PANIC: {msg}"))
        }
        Err(_) => Err(format!("HANG: no answer in {} s", limit.as_secs())),
    }
}

/// Every file and folder under the corpus that is a case: files in `<reader group>/`, and
/// folders directly below a group whose name ends in `.d` (a dataset folder is one case).
fn case_paths(root: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut groups: Vec<_> =
        std::fs::read_dir(root).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_dir()).collect();
    groups.sort();
    for g in groups {
        let mut entries: Vec<_> = std::fs::read_dir(&g).unwrap().map(|e| e.unwrap().path()).collect();
        entries.sort();
        for e in entries {
            let is_case = if e.is_dir() { e.extension().is_some_and(|x| x == "d") } else { true };
            if is_case {
                out.push(e.strip_prefix(root).unwrap().to_string_lossy().replace('\\', "/"));
            }
        }
    }
    out
}

/// The corpus's manifest, `expected.toml`.
fn manifest(root: &Path) -> Manifest {
    let text = std::fs::read_to_string(root.join("expected.toml")).expect("tests/corpus/expected.toml");
    toml::from_str(&text).expect("expected.toml parses")
}

fn workspace_corpus() -> std::path::PathBuf {
    countertop_tests::workspace().join("tests").join("corpus")
}

#[test]
fn every_malformed_input_is_refused_or_warned_and_every_good_one_read() {
    let root = workspace_corpus();
    let manifest = manifest(&root);

    // The manifest and the folder agree: no case without an expectation, none missing.
    let listed: std::collections::BTreeSet<&str> = manifest.case.iter().map(|c| c.path.as_str()).collect();
    assert_eq!(listed.len(), manifest.case.len(), "a path is listed twice in expected.toml");
    let on_disk = case_paths(&root);
    let unlisted: Vec<_> = on_disk.iter().filter(|p| !listed.contains(p.as_str())).collect();
    let missing: Vec<_> = listed.iter().filter(|p| !on_disk.iter().any(|d| d == *p)).collect();
    assert!(
        unlisted.is_empty() && missing.is_empty(),
        "not in expected.toml: {unlisted:?}; listed but absent: {missing:?}"
    );

    let dump = std::env::var_os("CORPUS_DUMP").is_some();
    let mut failures = Vec::new();
    let mut counts: BTreeMap<String, [usize; 3]> = BTreeMap::new();
    let (mut panics, mut hangs) = (0, 0);
    for case in &manifest.case {
        let path = root.join(&case.path);
        let c = counts.entry(case.reader.clone()).or_default();
        c[case.expect as usize] += 1;
        match run_case(&root, case, Duration::from_secs(60)) {
            Ok(outcome) => {
                if dump {
                    println!("{} [{:?}] -> {:?}", case.path, case.expect, outcome);
                }
                if let Some(why) = judge(case, &path, &outcome) {
                    failures.push(format!("{} ({}): {why}", case.path, case.reader));
                }
            }
            Err(e) => {
                panics += usize::from(e.starts_with("PANIC"));
                hangs += usize::from(e.starts_with("HANG"));
                failures.push(format!("{} ({}): {e}", case.path, case.reader));
            }
        }
    }

    // The table the book's corpus page shows.
    let mut table = String::from("| reader | cases | error | warning | accepted |\n|---|---:|---:|---:|---:|\n");
    let mut total = [0usize; 3];
    for (reader, c) in &counts {
        table += &format!("| `{reader}` | {} | {} | {} | {} |\n", c.iter().sum::<usize>(), c[0], c[1], c[2]);
        for k in 0..3 {
            total[k] += c[k];
        }
    }
    table += &format!("| all | {} | {} | {} | {} |\n", total.iter().sum::<usize>(), total[0], total[1], total[2]);
    println!("{table}");

    assert!(
        failures.is_empty(),
        "{} of {} corpus cases failed ({panics} panics, {hangs} hangs):\n{}",
        failures.len(),
        manifest.case.len(),
        failures.join("\n")
    );
    assert!(manifest.case.len() >= 150, "the corpus has {} cases; it keeps at least 150", manifest.case.len());
    let page = countertop_tests::workspace().join("docs/src/internals/corpus.md");
    let text = std::fs::read_to_string(&page).unwrap();
    assert!(text.contains(&table), "{}: its table is not the corpus's; it should read:\n{table}", page.display());
}
