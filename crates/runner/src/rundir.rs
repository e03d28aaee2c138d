//! The run directory: written as `<dir>.partial`, renamed when the run completes. A
//! `.partial` directory carries a marker naming the configuration it is a run of; running the
//! same configuration again continues it (its stages come from the cache), and a `.partial`
//! without the marker (not countertop's) is never touched.

use anyhow::{Context as _, Result, bail};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The marker file in a `.partial` run directory.
pub const MARKER: &str = ".countertop-run.json";
const LOCK: &str = ".countertop-run.lock";

/// What the marker says.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Marker {
    /// The hash of the resolved configuration the run is of.
    pub config_key: String,
    /// The experiment's name.
    pub experiment: String,
    /// When the run was first started (UTC).
    pub started_utc: String,
    /// Whether it runs the file's reduced schedule (`--reduced`): a run that continues it (a
    /// Slurm join, which runs the resolved config.toml) reports it as reduced too.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub reduced: bool,
}

/// A run directory being written.
pub struct RunDir {
    /// Where files go while the run is going.
    pub partial: PathBuf,
    /// Where they end up.
    pub final_dir: PathBuf,
    /// Whether this continues an interrupted run.
    pub resumed: bool,
    /// Whether it is a reduced-schedule run (this process's `--reduced`, or the marker's of the
    /// run it continues).
    pub reduced: bool,
    _lock: std::fs::File,
}

fn partial_of(final_dir: &Path) -> PathBuf {
    let name = final_dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "run".into());
    final_dir.with_file_name(format!("{name}.partial"))
}

fn read_marker(partial: &Path) -> Option<Marker> {
    let bytes = std::fs::read(partial.join(MARKER)).ok()?;
    serde_json::from_slice(&bytes).ok()
}

impl RunDir {
    /// The interrupted run of `config_key` under `parent` (`recordings/<experiment>/`), if one
    /// is there: what a run without `--out` continues.
    pub fn find_interrupted(parent: &Path, config_key: &str) -> Option<PathBuf> {
        let mut found: Vec<PathBuf> = std::fs::read_dir(parent)
            .ok()?
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.is_dir() && p.extension().is_some_and(|e| e == "partial"))
            .filter(|p| read_marker(p).is_some_and(|m| m.config_key == config_key))
            .collect();
        found.sort();
        found.pop().map(|p| p.with_extension(""))
    }

    /// Prepare `final_dir` (which must not exist, or be an empty directory): its `.partial`
    /// is made, or continued when it is an interrupted run of the same configuration. A
    /// `.partial` of another configuration that countertop made is replaced; one without
    /// countertop's marker is an error naming it.
    pub fn create(final_dir: PathBuf, marker: &Marker) -> Result<Self> {
        if final_dir.exists() {
            let empty = std::fs::read_dir(&final_dir)
                .with_context(|| format!("{}: cannot read", final_dir.display()))?
                .next()
                .is_none();
            if !empty {
                bail!("{}: already exists and is not empty; choose another --out", final_dir.display());
            }
        }
        let partial = partial_of(&final_dir);
        let mut resumed = false;
        if partial.exists() {
            match read_marker(&partial) {
                None => bail!(
                    "{}: exists and was not made by countertop (no {MARKER}); remove it or choose another --out",
                    partial.display()
                ),
                Some(m) if m.config_key == marker.config_key => resumed = true,
                Some(_) => {}
            }
        }
        std::fs::create_dir_all(&partial).with_context(|| format!("{}: cannot create", partial.display()))?;
        let lock_path = partial.join(LOCK);
        let lock = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .read(true)
            .write(true)
            .open(&lock_path)
            .with_context(|| format!("{}: cannot open", lock_path.display()))?;
        if lock.try_lock().is_err() {
            let holder = std::fs::read_to_string(&lock_path).unwrap_or_default();
            bail!(
                "{}: another countertop process ({}) is writing this run; wait for it or choose another --out",
                partial.display(),
                if holder.trim().is_empty() { "pid unknown".to_string() } else { format!("pid {}", holder.trim()) }
            );
        }
        std::fs::write(&lock_path, std::process::id().to_string())
            .with_context(|| format!("{}: cannot write", lock_path.display()))?;
        if !resumed {
            // Ours (the marker said so) but of another configuration, or new: start clean.
            for e in
                std::fs::read_dir(&partial).with_context(|| format!("{}: cannot read", partial.display()))?.flatten()
            {
                if e.file_name() == LOCK {
                    continue;
                }
                let p = e.path();
                let r = if p.is_dir() { std::fs::remove_dir_all(&p) } else { std::fs::remove_file(&p) };
                r.with_context(|| format!("{}: cannot remove the leftover of an interrupted run", p.display()))?;
            }
        }
        let m = if resumed { read_marker(&partial).unwrap_or_else(|| marker.clone()) } else { marker.clone() };
        std::fs::write(partial.join(MARKER), serde_json::to_vec_pretty(&m)?)
            .with_context(|| format!("{}: cannot write", partial.join(MARKER).display()))?;
        Ok(Self { partial, final_dir, resumed, reduced: m.reduced || marker.reduced, _lock: lock })
    }

    /// Path of a file inside the run directory being written.
    pub fn file(&self, name: &str) -> PathBuf {
        self.partial.join(name)
    }

    /// Move the complete run into place (its marker and lock removed: a finished run is not
    /// resumed).
    pub fn finish(self) -> Result<PathBuf> {
        let (partial, final_dir) = (self.partial.clone(), self.final_dir.clone());
        let _ = std::fs::remove_file(partial.join(MARKER));
        if final_dir.exists() {
            std::fs::remove_dir(&final_dir).with_context(|| format!("{}: cannot replace", final_dir.display()))?;
        }
        std::fs::rename(&partial, &final_dir)
            .with_context(|| format!("moving {} to {}", partial.display(), final_dir.display()))?;
        let _ = std::fs::remove_file(final_dir.join(LOCK));
        Ok(final_dir)
    }
}

/// Write `contents` to `path` atomically enough for our purposes (write, then rename).
pub fn write_file(path: &Path, contents: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, contents).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))
}
