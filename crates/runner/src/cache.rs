//! The stage cache: every stage's result, stored under a key that says what it was computed
//! from, so that a run loads what an earlier run (or its own interrupted self) already made.
//!
//! ```text
//! <cache>/v1/
//!   <stage>/<k0k1>/<key>/        one entry (a folder, made whole by one rename)
//!     entry.json                 stage, shard, key, when, every file's size and SHA-256,
//!                                the input files it depends on (size, modification time)
//!     part.rrd                   what the stage recorded while it ran (a Rerun recording)
//!     ...                        the artifact: JSON, .safetensors, .ply, .png (the book's stage-cache page)
//!   work/<key>/                  resumable state of a stage being computed (checkpoints),
//!                                and generated turntables shared by runs and shards
//!   locks/<key>.lock             held while a process computes that key
//!   tmp/                         entries being written
//! ```
//!
//! A key is the SHA-256 of the stage's name, its code version, the canonical JSON of the
//! configuration that affects it and the keys of its inputs ([`Key::of`]). An entry is used
//! only when every file still has the size and checksum `entry.json` lists and every input
//! file the stage read still has its size and modification time; anything else is reported
//! (once, with its path) and computed again. Writes go to `tmp/` and are renamed into place,
//! and a process holds the key's lock while it computes it, so runs sharing a cache neither
//! see half-written entries nor compute one key twice at once.

use anyhow::{Context as _, Result, bail};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

/// A hash of the sources this binary was built from (crates/ and plugins/, tests aside): a
/// rebuilt binary with other code never takes an entry of the old code for its own result.
pub const CODE_VERSION: &str = env!("COUNTERTOP_SOURCE_HASH");

/// The layout version of the cache folder.
const LAYOUT: &str = "v1";
/// The file an entry describes itself in.
pub const ENTRY_FILE: &str = "entry.json";

/// A stage's key: a SHA-256, in hex.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Key(pub String);

impl Key {
    /// The key of `stage` (code version `version`) computed from `inputs`: its configuration
    /// and its inputs' keys, as JSON. The code is part of it: countertop's version and a hash
    /// of the workspace's library sources at build time ([`CODE_VERSION`]).
    pub fn of(stage: &str, version: u32, inputs: &serde_json::Value) -> Self {
        let doc = serde_json::json!({
            "stage": stage,
            "stage_version": version,
            "countertop": env!("CARGO_PKG_VERSION"),
            "code": CODE_VERSION,
            "inputs": inputs,
        });
        Self(hex(&Sha256::digest(canonical_json(&doc).as_bytes())))
    }

    /// This key combined with the fingerprints of the files a stage read: what the stages
    /// downstream of it are keyed by (a changed file changes their keys too).
    pub fn with_deps(&self, deps: &[Dep]) -> Self {
        if deps.is_empty() {
            return self.clone();
        }
        let mut h = Sha256::new();
        h.update(self.0.as_bytes());
        for d in deps {
            h.update(format!("\n{}\t{}\t{}", d.path, d.bytes, d.mtime_ns).as_bytes());
        }
        Self(hex(&h.finalize()))
    }

    /// The first 12 hex digits, for messages.
    pub fn short(&self) -> &str {
        &self.0[..12.min(self.0.len())]
    }
}

impl std::fmt::Display for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// JSON with every object's keys sorted, no spaces: the same value always gives the same text.
pub fn canonical_json(v: &serde_json::Value) -> String {
    use serde_json::Value;
    match v {
        Value::Object(m) => {
            let mut keys: Vec<&String> = m.keys().collect();
            keys.sort();
            let items: Vec<String> =
                keys.iter().map(|k| format!("{}:{}", Value::String((*k).clone()), canonical_json(&m[*k]))).collect();
            format!("{{{}}}", items.join(","))
        }
        Value::Array(a) => format!("[{}]", a.iter().map(canonical_json).collect::<Vec<_>>().join(",")),
        other => other.to_string(),
    }
}

/// A TOML value as JSON (for keys).
pub fn toml_json(v: &toml::Value) -> serde_json::Value {
    serde_json::to_value(v).unwrap_or(serde_json::Value::Null)
}

/// An input file (or folder) a stage read, as it was when the stage ran.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Dep {
    /// Absolute path.
    pub path: String,
    /// Size in bytes (0 for a folder).
    pub bytes: u64,
    /// Modification time, nanoseconds since the Unix epoch.
    pub mtime_ns: i128,
}

impl Dep {
    /// The fingerprint of `path` now, `None` when it does not exist.
    pub fn of(path: &Path) -> Option<Self> {
        let abs = std::path::absolute(path).ok()?;
        let m = std::fs::metadata(&abs).ok()?;
        let mtime_ns = m
            .modified()
            .ok()
            .and_then(|t| t.duration_since(SystemTime::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos() as i128);
        Some(Self { path: abs.display().to_string(), bytes: if m.is_dir() { 0 } else { m.len() }, mtime_ns })
    }

    /// Fingerprints of `paths` (sorted, unique; paths that no longer exist are left out:
    /// scratch files a stage made and removed are not its inputs).
    pub fn all(paths: &[PathBuf]) -> Vec<Self> {
        let mut out: Vec<Self> = paths.iter().filter_map(|p| Self::of(p)).collect();
        out.sort_by(|a, b| a.path.cmp(&b.path));
        out.dedup_by(|a, b| a.path == b.path);
        out
    }
}

/// A file of an entry: its size and SHA-256.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileSum {
    /// Bytes.
    pub bytes: u64,
    /// SHA-256, hex.
    pub sha256: String,
}

/// What `entry.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EntryMeta {
    /// The stage (`fusion`, `detection_training`, ...).
    pub stage: String,
    /// Which part of the run (`gmu_scene_001`, `multi_view/gmu_scene_001`, ...).
    pub shard: String,
    /// The key.
    pub key: Key,
    /// When it was written (UTC, RFC 3339).
    pub created_utc: String,
    /// Seconds the stage took to compute.
    pub seconds: f64,
    /// The entry's files (relative paths) with sizes and checksums.
    pub files: BTreeMap<String, FileSum>,
    /// The input files the stage read.
    pub deps: Vec<Dep>,
}

/// The stage cache.
#[derive(Debug, Clone)]
pub struct Cache {
    root: PathBuf,
}

/// What a lookup found.
#[derive(Debug)]
pub enum Lookup {
    /// A complete, intact entry.
    Hit(Entry),
    /// Nothing under this key.
    Miss,
    /// An entry that cannot be used (why, with its path): it is computed again.
    Invalid(String),
}

/// A committed entry.
#[derive(Debug, Clone)]
pub struct Entry {
    /// Its folder.
    pub dir: PathBuf,
    /// Its `entry.json`.
    pub meta: EntryMeta,
}

impl Entry {
    /// A file of the entry.
    pub fn file(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

/// A held key lock (released when dropped).
#[derive(Debug)]
pub struct KeyLock {
    _file: std::fs::File,
}

/// An entry being written: files go into [`Pending::dir`], then [`Cache::commit`].
#[derive(Debug)]
pub struct Pending {
    dir: PathBuf,
    stage: String,
    shard: String,
    key: Key,
}

impl Pending {
    /// Where the entry's files go.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

impl Drop for Pending {
    fn drop(&mut self) {
        // Still here: not committed (an error on the way); nothing of it is kept.
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn sha256_file(path: &Path) -> Result<FileSum> {
    let mut f = std::fs::File::open(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut bytes = 0u64;
    loop {
        let n = f.read(&mut buf).with_context(|| format!("{}: cannot read", path.display()))?;
        if n == 0 {
            break;
        }
        bytes += n as u64;
        h.update(&buf[..n]);
    }
    Ok(FileSum { bytes, sha256: hex(&h.finalize()) })
}

/// Every file under `dir`, as paths relative to it (sorted).
fn files_under(dir: &Path) -> Result<Vec<String>> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).with_context(|| format!("{}: cannot list", d.display()))? {
            let e = e.with_context(|| format!("{}: cannot list", d.display()))?;
            let p = e.path();
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                stack.push(p);
            } else if let Ok(rel) = p.strip_prefix(dir) {
                out.push(rel.to_string_lossy().replace('\\', "/"));
            }
        }
    }
    out.sort();
    Ok(out)
}

fn now_utc() -> String {
    chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Secs, true)
}

impl Cache {
    /// The cache under `root` (made if missing). An unwritable place is an error naming it.
    pub fn open(root: &Path) -> Result<Self> {
        let base = root.join(LAYOUT);
        for sub in ["tmp", "locks", "work"] {
            let d = base.join(sub);
            std::fs::create_dir_all(&d).with_context(|| {
                format!(
                    "the stage cache {}: cannot create {} (choose another with --cache DIR, or --no-cache)",
                    root.display(),
                    d.display()
                )
            })?;
        }
        // Writable? (A read-only cache fails here, not half-way through a run.)
        let probe = base.join("tmp").join(format!("probe-{}", std::process::id()));
        std::fs::write(&probe, b"").with_context(|| {
            format!(
                "the stage cache {}: cannot write there (choose another with --cache DIR, or --no-cache)",
                root.display()
            )
        })?;
        let _ = std::fs::remove_file(&probe);
        Ok(Self { root: root.to_path_buf() })
    }

    /// The default place: `$COUNTERTOP_CACHE`, else the user's cache folder
    /// (`$XDG_CACHE_HOME/countertop`, `~/.cache/countertop`).
    pub fn default_root() -> Option<PathBuf> {
        if let Some(p) = std::env::var_os("COUNTERTOP_CACHE").filter(|p| !p.is_empty()) {
            return Some(PathBuf::from(p));
        }
        dirs::cache_dir().map(|d| d.join("countertop"))
    }

    /// The cache's root folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    fn base(&self) -> PathBuf {
        self.root.join(LAYOUT)
    }

    fn entry_dir(&self, stage: &str, key: &Key) -> PathBuf {
        self.base().join(stage).join(&key.0[..2.min(key.0.len())]).join(&key.0)
    }

    /// A folder for the resumable state of `key`'s computation (kept across interruptions,
    /// removed when its entry is committed).
    pub fn work_dir(&self, key: &Key) -> PathBuf {
        self.base().join("work").join(&key.0)
    }

    /// Wait for, then hold, the lock of `key` (another process computing it finishes first).
    pub fn lock(&self, key: &Key) -> Result<KeyLock> {
        let path = self.base().join("locks").join(format!("{}.lock", key.0));
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .with_context(|| format!("{}: cannot open the lock", path.display()))?;
        file.lock().with_context(|| format!("{}: cannot take the lock", path.display()))?;
        Ok(KeyLock { _file: file })
    }

    /// Find `key`'s entry of `stage` and check it: every file's size and checksum, every input
    /// file's size and modification time.
    pub fn lookup(&self, stage: &str, key: &Key) -> Lookup {
        let dir = self.entry_dir(stage, key);
        let meta_path = dir.join(ENTRY_FILE);
        if !dir.exists() {
            return Lookup::Miss;
        }
        let meta: EntryMeta = match std::fs::read(&meta_path)
            .map_err(|e| e.to_string())
            .and_then(|b| serde_json::from_slice(&b).map_err(|e| e.to_string()))
        {
            Ok(m) => m,
            Err(e) => return Lookup::Invalid(format!("{}: unreadable ({e})", meta_path.display())),
        };
        if meta.key != *key || meta.stage != stage {
            return Lookup::Invalid(format!(
                "{}: belongs to another entry ({} {})",
                meta_path.display(),
                meta.stage,
                meta.key
            ));
        }
        for dep in &meta.deps {
            match Dep::of(Path::new(&dep.path)) {
                Some(now) if now == *dep => {}
                Some(_) => return Lookup::Invalid(format!("{}: input {} changed since", dir.display(), dep.path)),
                None => return Lookup::Invalid(format!("{}: input {} is gone", dir.display(), dep.path)),
            }
        }
        for (name, want) in &meta.files {
            let path = dir.join(name);
            match sha256_file(&path) {
                Ok(got) if got == *want => {}
                Ok(got) => {
                    return Lookup::Invalid(format!(
                        "{}: checksum mismatch ({} bytes, expected {}): corrupt or changed",
                        path.display(),
                        got.bytes,
                        want.bytes
                    ));
                }
                Err(e) => return Lookup::Invalid(format!("{}: {e:#}", path.display())),
            }
        }
        Lookup::Hit(Entry { dir, meta })
    }

    /// Start writing `key`'s entry of `stage`.
    pub fn begin(&self, stage: &str, shard: &str, key: &Key) -> Result<Pending> {
        let dir = self.base().join("tmp").join(format!("{}-{}-{}", key.short(), std::process::id(), unique()));
        std::fs::create_dir_all(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
        Ok(Pending { dir, stage: stage.to_string(), shard: shard.to_string(), key: key.clone() })
    }

    /// Checksum the pending entry's files, write its `entry.json`, and move it into place
    /// (replacing an unusable entry of the same key). The caller holds the key's lock.
    pub fn commit(&self, pending: Pending, seconds: f64, deps: Vec<Dep>) -> Result<Entry> {
        let mut files = BTreeMap::new();
        for rel in files_under(&pending.dir)? {
            files.insert(rel.clone(), sha256_file(&pending.dir.join(&rel))?);
        }
        let meta = EntryMeta {
            stage: pending.stage.clone(),
            shard: pending.shard.clone(),
            key: pending.key.clone(),
            created_utc: now_utc(),
            seconds,
            files,
            deps,
        };
        let meta_path = pending.dir.join(ENTRY_FILE);
        std::fs::write(&meta_path, serde_json::to_vec_pretty(&meta)?)
            .with_context(|| format!("{}: cannot write", meta_path.display()))?;
        let target = self.entry_dir(&pending.stage, &pending.key);
        if let Some(parent) = target.parent() {
            std::fs::create_dir_all(parent).with_context(|| format!("{}: cannot create", parent.display()))?;
        }
        if target.exists() {
            // An unusable entry of this key (we hold the lock): moved aside, then removed.
            let trash = self.base().join("tmp").join(format!("old-{}-{}", pending.key.short(), unique()));
            std::fs::rename(&target, &trash).with_context(|| format!("{}: cannot replace", target.display()))?;
            let _ = std::fs::remove_dir_all(&trash);
        }
        std::fs::rename(&pending.dir, &target)
            .with_context(|| format!("moving {} to {}", pending.dir.display(), target.display()))?;
        let _ = std::fs::remove_dir_all(self.work_dir(&pending.key));
        std::mem::forget(pending);
        Ok(Entry { dir: target, meta })
    }

    /// Every entry (committed), with its folder's size in bytes.
    pub fn entries(&self) -> Result<Vec<(Entry, u64)>> {
        let mut out = Vec::new();
        let base = self.base();
        let Ok(stages) = std::fs::read_dir(&base) else { return Ok(out) };
        for s in stages.flatten() {
            let name = s.file_name().to_string_lossy().into_owned();
            if matches!(name.as_str(), "tmp" | "locks" | "work") || !s.path().is_dir() {
                continue;
            }
            for prefix in std::fs::read_dir(s.path()).into_iter().flatten().flatten() {
                for e in std::fs::read_dir(prefix.path()).into_iter().flatten().flatten() {
                    let meta_path = e.path().join(ENTRY_FILE);
                    let Ok(bytes) = std::fs::read(&meta_path) else { continue };
                    let Ok(meta) = serde_json::from_slice::<EntryMeta>(&bytes) else { continue };
                    let size = dir_size(&e.path());
                    out.push((Entry { dir: e.path(), meta }, size));
                }
            }
        }
        out.sort_by(|a, b| (&a.0.meta.stage, &a.0.meta.created_utc).cmp(&(&b.0.meta.stage, &b.0.meta.created_utc)));
        Ok(out)
    }

    /// Remove one entry.
    pub fn remove(&self, entry: &Entry) -> Result<()> {
        if !entry.dir.starts_with(self.base()) {
            bail!("{}: not an entry of the cache {}", entry.dir.display(), self.root.display());
        }
        std::fs::remove_dir_all(&entry.dir).with_context(|| format!("{}: cannot remove", entry.dir.display()))
    }

    /// Remove what interrupted runs left in `tmp/` and `work/` (older than `older_than`).
    pub fn clean_scratch(&self, older_than: std::time::Duration) -> Result<u64> {
        let mut freed = 0;
        for sub in ["tmp", "work"] {
            for e in std::fs::read_dir(self.base().join(sub)).into_iter().flatten().flatten() {
                let old = e
                    .metadata()
                    .and_then(|m| m.modified())
                    .ok()
                    .and_then(|t| t.elapsed().ok())
                    .is_some_and(|a| a >= older_than);
                if old {
                    freed += dir_size(&e.path());
                    let _ = if e.path().is_dir() {
                        std::fs::remove_dir_all(e.path())
                    } else {
                        std::fs::remove_file(e.path())
                    };
                }
            }
        }
        Ok(freed)
    }
}

/// Bytes under `path`.
pub fn dir_size(path: &Path) -> u64 {
    let Ok(m) = std::fs::symlink_metadata(path) else { return 0 };
    if !m.is_dir() {
        return m.len();
    }
    std::fs::read_dir(path).into_iter().flatten().flatten().map(|e| dir_size(&e.path())).sum()
}

fn unique() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let t = SystemTime::now().duration_since(SystemTime::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
    t ^ NEXT.fetch_add(1, Ordering::Relaxed).rotate_left(48)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    #[test]
    fn keys_are_canonical_and_entries_are_checked() {
        let a = Key::of("s", 1, &serde_json::json!({"b": 1, "a": [1.5, "x"]}));
        let b = Key::of("s", 1, &serde_json::json!({"a": [1.5, "x"], "b": 1}));
        assert_eq!(a, b);
        assert_ne!(a, Key::of("s", 2, &serde_json::json!({"a": [1.5, "x"], "b": 1})));
        assert_ne!(a, Key::of("t", 1, &serde_json::json!({"a": [1.5, "x"], "b": 1})));

        let tmp = tempfile::tempdir().unwrap();
        let cache = Cache::open(tmp.path()).unwrap();
        assert!(matches!(cache.lookup("s", &a), Lookup::Miss));
        let input = tmp.path().join("input.txt");
        std::fs::write(&input, "x").unwrap();
        let _lock = cache.lock(&a).unwrap();
        let p = cache.begin("s", "shard", &a).unwrap();
        std::fs::create_dir_all(p.dir().join("sub")).unwrap();
        std::fs::write(p.dir().join("sub/data.bin"), [1u8, 2, 3]).unwrap();
        let e = cache.commit(p, 0.5, Dep::all(&[input.clone(), tmp.path().join("gone")])).unwrap();
        assert_eq!(e.meta.files.len(), 1);
        assert_eq!(e.meta.deps.len(), 1, "a path that does not exist is no input");
        let Lookup::Hit(hit) = cache.lookup("s", &a) else { panic!("expected a hit") };
        assert_eq!(std::fs::read(hit.file("sub/data.bin")).unwrap(), vec![1, 2, 3]);
        // A flipped byte is found.
        std::fs::write(hit.file("sub/data.bin"), [1u8, 2, 4]).unwrap();
        let Lookup::Invalid(why) = cache.lookup("s", &a) else { panic!("expected invalid") };
        assert!(why.contains("data.bin") && why.contains("checksum"), "{why}");
        std::fs::write(hit.file("sub/data.bin"), [1u8, 2, 3]).unwrap();
        assert!(matches!(cache.lookup("s", &a), Lookup::Hit(_)));
        // A touched input makes the entry stale.
        std::thread::sleep(std::time::Duration::from_millis(20));
        std::fs::write(&input, "y").unwrap();
        let Lookup::Invalid(why) = cache.lookup("s", &a) else { panic!("expected stale") };
        assert!(why.contains("input.txt"), "{why}");
        // Recomputed and committed again: replaces the stale one.
        let p = cache.begin("s", "shard", &a).unwrap();
        std::fs::write(p.dir().join("data.bin"), [9u8]).unwrap();
        cache.commit(p, 0.1, Dep::all(&[input])).unwrap();
        assert!(matches!(cache.lookup("s", &a), Lookup::Hit(_)));
        assert_eq!(cache.entries().unwrap().len(), 1);
        // An abandoned pending entry leaves nothing.
        let p = cache.begin("s", "shard", &b).unwrap();
        let d = p.dir().to_path_buf();
        drop(p);
        assert!(!d.exists());
    }

    #[test]
    fn an_unwritable_cache_is_an_error_naming_it() {
        let tmp = tempfile::tempdir().unwrap();
        let file = tmp.path().join("file");
        std::fs::write(&file, "").unwrap();
        let e = format!("{:#}", Cache::open(&file.join("cache")).unwrap_err());
        assert!(e.contains("file/cache") && e.contains("--no-cache"), "{e}");
    }
}
