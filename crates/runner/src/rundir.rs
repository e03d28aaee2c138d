//! The run directory: made as `<dir>.partial`, renamed when the run completes.

use anyhow::{Context as _, Result, bail};
use std::path::{Path, PathBuf};

/// A run directory being written.
pub struct RunDir {
    /// Where files go while the run is going.
    pub partial: PathBuf,
    /// Where they end up.
    pub final_dir: PathBuf,
}

impl RunDir {
    /// Prepare `final_dir` (which must not exist, or be an empty directory).
    pub fn create(final_dir: PathBuf) -> Result<Self> {
        if final_dir.exists() {
            let empty = std::fs::read_dir(&final_dir)
                .with_context(|| format!("{}: cannot read", final_dir.display()))?
                .next()
                .is_none();
            if !empty {
                bail!("{}: already exists and is not empty; choose another --out", final_dir.display());
            }
            std::fs::remove_dir(&final_dir).with_context(|| format!("{}: cannot replace", final_dir.display()))?;
        }
        let name = final_dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "run".into());
        let partial = final_dir.with_file_name(format!("{name}.partial"));
        if partial.exists() {
            std::fs::remove_dir_all(&partial)
                .with_context(|| format!("{}: cannot remove the leftover of an interrupted run", partial.display()))?;
        }
        std::fs::create_dir_all(&partial).with_context(|| format!("{}: cannot create", partial.display()))?;
        Ok(Self { partial, final_dir })
    }

    /// Path of a file inside the run directory being written.
    pub fn file(&self, name: &str) -> PathBuf {
        self.partial.join(name)
    }

    /// Move the complete run into place.
    pub fn finish(self) -> Result<PathBuf> {
        std::fs::rename(&self.partial, &self.final_dir)
            .with_context(|| format!("moving {} to {}", self.partial.display(), self.final_dir.display()))?;
        Ok(self.final_dir)
    }
}

/// Write `contents` to `path` atomically enough for our purposes (write, then rename).
pub fn write_file(path: &Path, contents: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, contents).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))
}
