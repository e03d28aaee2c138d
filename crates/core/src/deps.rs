//! Which files a piece of work read: the inputs a cached stage's result depends on.
//!
//! The runner wraps each stage in [`record`]; every reader of the workspace (images, depth,
//! MAT, PLY, VOC, COLMAP, trajectories, folder listings) calls [`note`] with the path it reads.
//! The runner then fingerprints those files (size and modification time), so that touching
//! one input file makes exactly the stages that read it run again. The collector is
//! process-wide (reads on rayon's worker threads count), so the stages of one process run one
//! at a time, which is how the runner runs them.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

static ACTIVE: Mutex<Option<BTreeSet<PathBuf>>> = Mutex::new(None);

/// Note that `path` (a file, or a folder whose listing was read) was read.
pub fn note(path: &Path) {
    if let Ok(mut active) = ACTIVE.lock()
        && let Some(set) = active.as_mut()
    {
        set.insert(path.to_owned());
    }
}

/// Run `f` and return what it returned with the paths read meanwhile (sorted, unique). A
/// `record` inside another adds its paths to the outer one's as well.
pub fn record<T>(f: impl FnOnce() -> T) -> (T, Vec<PathBuf>) {
    let outer = ACTIVE.lock().map(|mut a| a.replace(BTreeSet::new())).unwrap_or(None);
    let out = f();
    let mine = ACTIVE.lock().map(|mut a| std::mem::replace(&mut *a, outer)).unwrap_or(None).unwrap_or_default();
    if let Ok(mut a) = ACTIVE.lock()
        && let Some(o) = a.as_mut()
    {
        o.extend(mine.iter().cloned());
    }
    (out, mine.into_iter().collect())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    #[test]
    fn reads_are_collected_while_recording_only() {
        note(Path::new("before"));
        let ((), outer) = record(|| {
            note(Path::new("b"));
            let ((), inner) = record(|| note(Path::new("a")));
            assert_eq!(inner, vec![PathBuf::from("a")]);
            note(Path::new("b"));
        });
        assert_eq!(outer, vec![PathBuf::from("a"), PathBuf::from("b")]);
        let ((), none) = record(|| ());
        assert!(none.is_empty());
    }
}
