//! Helpers the binary's tests share.
#![allow(dead_code)]

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The `countertop` binary, run from the workspace root.
pub fn countertop() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_countertop"));
    c.current_dir(workspace());
    c
}

/// A run's results.json.
pub fn results(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap()
}

/// results.json without what may differ between runs of one configuration: timings, and
/// whether a stage came from the cache (its key stays).
pub fn comparable(mut v: Value) -> Value {
    let o = v.as_object_mut().unwrap();
    o.remove("timings_secs");
    let keys: Vec<Value> = o.remove("stages").unwrap().as_array().unwrap().iter().map(|s| s["key"].clone()).collect();
    o.insert("stage_keys".into(), Value::Array(keys));
    for b in o.get_mut("detection").and_then(|d| d.as_object_mut()).into_iter().flat_map(|d| d.values_mut()) {
        let b = b.as_object_mut().unwrap();
        b.retain(|k, _| !k.ends_with("_seconds"));
        for r in b.get_mut("replicates").and_then(|r| r.as_array_mut()).into_iter().flatten() {
            r.as_object_mut().unwrap().retain(|k, _| !k.ends_with("_seconds"));
        }
    }
    v
}

/// Path of the `rerun` CLI (from `pip install rerun-sdk==0.36.3`), which the checks of our
/// recordings need. Missing it is a failure, not a skip: run `scripts/setup.sh`.
pub fn rerun_cli() -> PathBuf {
    let found = std::env::var_os("PATH")
        .and_then(|paths| std::env::split_paths(&paths).map(|p| p.join("rerun")).find(|p| p.is_file()));
    found.expect(
        "the `rerun` CLI is not on PATH: install it with `pip install rerun-sdk==0.36.3` (scripts/setup.sh does)",
    )
}

/// `rerun rrd verify` accepts the recording at `path`.
pub fn rrd_verify(path: &Path) {
    let v = Command::new(rerun_cli()).args(["rrd", "verify"]).arg(path).output().unwrap();
    // It exits 0 on a file that holds no recording ("0 files verified"): its verdict is read.
    let verdict = String::from_utf8_lossy(&v.stderr).contains("1 file verified without error");
    assert!(
        v.status.success() && verdict,
        "rerun rrd verify {} failed: {}",
        path.display(),
        String::from_utf8_lossy(&v.stderr)
    );
}
