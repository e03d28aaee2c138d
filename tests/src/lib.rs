//! Workspace-level tests live in `tests/tests/`; this library only holds what they share.

use std::path::PathBuf;

/// The workspace root.
pub fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The `rerun` CLI (`pip install rerun-sdk==0.36.3`, done by `scripts/setup.sh`). Missing it
/// fails the test: recordings must be checked by the real tooling.
pub fn rerun_cli() -> PathBuf {
    std::env::var_os("PATH")
        .and_then(|paths| std::env::split_paths(&paths).map(|p| p.join("rerun")).find(|p| p.is_file()))
        .unwrap_or_else(|| {
            panic!("the `rerun` CLI is not on PATH: run scripts/setup.sh (pip install rerun-sdk==0.36.3)")
        })
}

/// Run `rerun rrd verify` on a file; panics with its output when it fails.
pub fn rrd_verify(path: &std::path::Path) {
    let out = std::process::Command::new(rerun_cli()).args(["rrd", "verify"]).arg(path).output().expect("rerun runs");
    // It exits 0 on a file that holds no recording at all ("0 files verified"), so its
    // verdict is read too.
    assert!(
        out.status.success() && String::from_utf8_lossy(&out.stderr).contains("1 file verified without error"),
        "rerun rrd verify {} failed:\n{}\n{}",
        path.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}
