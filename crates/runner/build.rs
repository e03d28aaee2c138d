//! The code version of the stage cache's keys: a SHA-256 of the workspace's library sources
//! (every `.rs` file and `Cargo.toml` of `crates/` and `plugins/`, tests, examples and benches
//! aside), so that an entry made by other code is never taken for this code's result. And the
//! git commit the binary was built from, for env.json (`+modified` when the sources differ from
//! it; absent outside a git checkout).

use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

fn collect(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else { return };
    for e in rd.flatten() {
        let p = e.path();
        let name = e.file_name().to_string_lossy().into_owned();
        if p.is_dir() {
            if !matches!(name.as_str(), "tests" | "examples" | "benches" | "target") {
                collect(&p, out);
            }
        } else if name.ends_with(".rs") || name == "Cargo.toml" {
            out.push(p);
        }
    }
}

fn main() {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap_or_default());
    let root = manifest.join("../..");
    let mut files = Vec::new();
    for top in ["crates", "plugins"] {
        let d = root.join(top);
        println!("cargo:rerun-if-changed={}", d.display());
        if let Ok(rd) = std::fs::read_dir(&d) {
            for e in rd.flatten() {
                for sub in ["src", "Cargo.toml", "build.rs"] {
                    println!("cargo:rerun-if-changed={}", e.path().join(sub).display());
                }
            }
        }
        collect(&d, &mut files);
    }
    files.sort();
    let mut h = Sha256::new();
    for f in &files {
        let rel = f.strip_prefix(&root).unwrap_or(f);
        h.update(rel.to_string_lossy().as_bytes());
        h.update([0]);
        h.update(std::fs::read(f).unwrap_or_default());
        h.update([0]);
    }
    let hex: String = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
    println!("cargo:rustc-env=COUNTERTOP_SOURCE_HASH={}", &hex[..16]);
    if let Some(commit) = git_commit(&root) {
        println!("cargo:rustc-env=COUNTERTOP_GIT_COMMIT={commit}");
    }
}

/// `git rev-parse HEAD` of the checkout, `+modified` when crates/ or plugins/ differ from it.
/// The script runs again when HEAD moves (HEAD and the branch it names are watched) and when
/// a source changes (above).
fn git_commit(root: &Path) -> Option<String> {
    let git = |args: &[&str]| std::process::Command::new("git").arg("-C").arg(root).args(args).output().ok();
    let out = git(&["rev-parse", "--git-dir", "HEAD"]).filter(|o| o.status.success())?;
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let mut lines = text.lines();
    let git_dir = root.join(lines.next()?.trim());
    let commit = lines.next()?.trim().to_string();
    println!("cargo:rerun-if-changed={}", git_dir.join("HEAD").display());
    if let Ok(head) = std::fs::read_to_string(git_dir.join("HEAD"))
        && let Some(r) = head.trim().strip_prefix("ref: ")
    {
        println!("cargo:rerun-if-changed={}", git_dir.join(r).display());
        println!("cargo:rerun-if-changed={}", git_dir.join("packed-refs").display());
    }
    let clean = git(&["diff", "--quiet", "HEAD", "--", "crates", "plugins"]).is_some_and(|o| o.status.success());
    Some(if clean { commit } else { format!("{commit}+modified") })
}
