//! The run as stages with typed, cached artifacts.
//!
//! ```text
//!   dataset(scene) ── poses(scene) ── fusion(scene) ──┐
//!        │                 │                           ├── proposals(method, scene) ── evaluation(method, scene) ──┐
//!        │                 └───────────────────────────┘                    │                                    │
//!        │                                                                  │                                    ├── report
//!        └─────────── detection_training(baseline, fold, replicate) ── detection_scoring(baseline, scene) ──────┘
//! ```
//!
//! Each stage is a module: a `key` function (what its result depends on: its part of the
//! resolved configuration and its inputs' keys), a `compute` function (the work, callable on
//! its own: `bench proposals` and `propose` call the same ones), its artifact's `save` and
//! `load` ([`Artifact`]), and what the run's recording shows of it. [`RunCtx::stage`] runs a
//! stage or loads it from the [`crate::cache::Cache`], records what its plugins log into the
//! stage's own recording part (kept with the artifact), appends that part to the run's
//! recording, and adds a row to results.json's `stages`.

pub mod dataset;
pub mod detection_scoring;
pub mod detection_training;
pub mod evaluation;
pub mod fusion;
pub mod poses;
pub mod proposal_training;
pub mod proposals;
pub mod scene;

use crate::cache::{Cache, Dep, Key, Lookup};
use crate::plan::PlannedScene;
use anyhow::{Context as _, Result};
use countertop_record::{Recorder, Scope, ScopedSink};
use countertop_traits::Sink;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A stage's result as it is kept on disk.
pub trait Artifact: Sized {
    /// Write into `dir` (an existing, empty folder).
    fn save(&self, dir: &Path) -> Result<()>;
    /// Read what [`Artifact::save`] wrote.
    fn load(dir: &Path) -> Result<Self>;
    /// Files the artifact refers to but did not read while it was made (a scene's frames,
    /// read later): they are inputs of the stage too.
    fn inputs(&self) -> Vec<PathBuf> {
        Vec::new()
    }
    /// Whether the stage's value is read back from its artifact once saved (saving moved
    /// files the value referred to, as the dataset stage does with frames rendered to disk).
    const RELOAD_AFTER_SAVE: bool = false;
}

/// One row of results.json's `stages`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct StageRow {
    /// The stage.
    pub stage: String,
    /// Which part of the run.
    pub shard: String,
    /// Its key (what downstream stages are keyed by: the configuration, the inputs' keys, the
    /// fingerprints of the files it read).
    pub key: String,
    /// Loaded from the cache (`true`) or computed in this run.
    pub loaded: bool,
    /// Seconds it took in this run (loading, or computing).
    pub seconds: f64,
}

/// A stage's outcome.
pub struct Done<A> {
    /// The result.
    pub value: A,
    /// The key downstream stages are keyed by.
    pub id: Key,
    /// Whether it came from the cache.
    pub loaded: bool,
}

/// The name of a stage's recording part in its cache entry.
pub const PART: &str = "part.rrd";

/// What a stage's computation gets: its recording part (through a sink for plugins, and the
/// recorder itself for the stage's own logs) and a folder for resumable state.
pub struct StageIo<'a> {
    /// Where its plugins log.
    pub sink: &'a dyn Sink,
    /// The stage's recording part.
    pub rec: &'a Recorder,
    /// A folder that survives an interruption (the cache's work folder for the key), when
    /// there is a cache.
    pub work_dir: Option<&'a Path>,
}

/// The state of a run that every stage uses.
pub struct RunCtx {
    /// The cache, unless `--no-cache`.
    pub cache: Option<Cache>,
    /// The run's recording (`run.rrd`); `None` in a shard process (the run that joins the
    /// shards records).
    pub rec: Option<Recorder>,
    /// In a shard process, the one stage and shard it computes: every other stage it needs
    /// must be in the cache already.
    pub target: Option<(String, String)>,
    /// No progress lines.
    pub quiet: bool,
    /// results.json's `stages`.
    pub stages: Vec<StageRow>,
    /// Cache problems met (corrupt or stale entries), for results.json's `warnings`.
    pub warnings: Vec<String>,
    /// Where parts go without a cache (inside the run directory).
    scratch: PathBuf,
    parts: usize,
    /// Learned proposal methods' generators trained (or loaded) in this process, by (method,
    /// fold), with their models' keys.
    pub trained_proposals:
        std::collections::HashMap<(usize, usize), (Key, std::sync::Arc<dyn countertop_traits::ProposalGenerator>)>,
    /// Folders whose files are never a stage's inputs: the run directory (outputs, scratch)
    /// and the cache (its entries are checked by checksum).
    not_inputs: Vec<PathBuf>,
}

impl RunCtx {
    /// A context recording into `rec`, with scratch space in `scratch` (made here), for a run
    /// writing into `run_dir`.
    pub fn new(
        cache: Option<Cache>,
        rec: Option<Recorder>,
        run_dir: &Path,
        scratch: PathBuf,
        quiet: bool,
    ) -> Result<Self> {
        std::fs::create_dir_all(&scratch).with_context(|| format!("{}: cannot create", scratch.display()))?;
        let mut not_inputs = vec![std::path::absolute(run_dir)?];
        if let Some(c) = &cache {
            not_inputs.push(std::path::absolute(c.root())?);
        }
        Ok(Self {
            cache,
            rec,
            target: None,
            quiet,
            stages: Vec::new(),
            warnings: Vec::new(),
            scratch,
            parts: 0,
            trained_proposals: Default::default(),
            not_inputs,
        })
    }

    /// The run's scratch space (inside the run directory).
    pub fn scratch_dir(&self) -> &Path {
        &self.scratch
    }

    /// The run's recording, unless this is a shard process.
    pub fn rec(&self) -> Option<&Recorder> {
        self.rec.as_ref()
    }

    fn append(&self, part: &Path) -> Result<()> {
        if let Some(rec) = &self.rec {
            rec.append_part(part)?;
            // The recording on disk is complete up to this stage (see Recorder::flush).
            rec.flush()?;
        }
        Ok(())
    }

    /// A stage a shard process needs but does not compute: from the cache, or an error.
    fn load_only<A: Artifact>(&mut self, stage: &str, shard: &str, key: &Key, t: Instant) -> Result<Done<A>> {
        let (ts, tsh) = self.target.clone().unwrap_or_default();
        let missing = |why: &str| {
            anyhow::anyhow!(
                "shard {ts} {tsh} needs stage {stage} {shard}, which {why}: its shards run first (countertop status RUN_DIR)"
            )
        };
        let Some(cache) = self.cache.clone() else { return Err(missing("cannot be loaded without a cache")) };
        match cache.lookup(stage, key) {
            Lookup::Hit(entry) => {
                let value = A::load(&entry.dir).map_err(|e| missing(&format!("cannot be read ({e:#})")))?;
                let id = key.with_deps(&entry.meta.deps);
                Ok(self.finish(stage, shard, id, true, t, value))
            }
            Lookup::Invalid(why) => Err(missing(&format!("is unusable in the cache ({why})"))),
            Lookup::Miss => Err(missing("is not in the cache")),
        }
    }

    /// A line on stderr (unless quiet), so that a run under a batch system shows where it is.
    pub fn say(&self, line: &str) {
        if !self.quiet {
            eprintln!("{line}");
        }
    }

    /// In a log (stderr not a terminal), a line when a stage starts computing: a batch job's
    /// log shows what it is doing, not only what it did.
    fn computing(&self, stage: &str, shard: &str) {
        if !self.quiet && !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
            eprintln!("stage {stage} {shard}: computing");
        }
    }

    fn warn(&mut self, line: String) {
        eprintln!("warning: {line}");
        self.warnings.push(line);
    }

    /// Run stage `stage` for `shard` under `key`, or load it from the cache. `compute` does the
    /// work; what its plugins log goes to a sink scoped by `scope`. `cacheable = false` runs it
    /// every time (a classifier that cannot be saved).
    pub fn stage<A: Artifact>(
        &mut self,
        stage: &str,
        shard: &str,
        key: &Key,
        scope: Scope,
        cacheable: bool,
        compute: impl FnOnce(&StageIo<'_>) -> Result<A>,
    ) -> Result<Done<A>> {
        let t = Instant::now();
        if let Some((ts, tsh)) = &self.target
            && (ts != stage || tsh != shard)
        {
            return self.load_only(stage, shard, key, t);
        }
        crate::interrupt::check(stage, shard)?;
        let cache = self.cache.clone().filter(|_| cacheable);

        let Some(cache) = cache else {
            self.computing(stage, shard);
            self.parts += 1;
            let part = self.scratch.join(format!("{:04}-{stage}.rrd", self.parts));
            let (value, deps) = record_part(&part, key, scope, None, &self.not_inputs, compute)?;
            self.append(&part)?;
            let _ = std::fs::remove_file(&part);
            let id = key.with_deps(&deps);
            return Ok(self.finish(stage, shard, id, false, t, value));
        };
        let _lock = cache.lock(key)?;
        match cache.lookup(stage, key) {
            Lookup::Hit(entry) => match A::load(&entry.dir) {
                Ok(value) => {
                    self.append(&entry.file(PART))?;
                    let id = key.with_deps(&entry.meta.deps);
                    return Ok(self.finish(stage, shard, id, true, t, value));
                }
                Err(e) => self.warn(format!("{}: cannot be read ({e:#}); computing it again", entry.dir.display())),
            },
            Lookup::Invalid(why) => self.warn(format!("stage cache: {why}; computing it again")),
            Lookup::Miss => {}
        }
        self.computing(stage, shard);
        let pending = cache.begin(stage, shard, key)?;
        let work = cache.work_dir(key);
        std::fs::create_dir_all(&work).with_context(|| format!("{}: cannot create", work.display()))?;
        let part = pending.dir().join(PART);
        let (value, deps) = record_part(&part, key, scope, Some(&work), &self.not_inputs, compute)?;
        value.save(pending.dir()).with_context(|| format!("{stage} {shard}: writing its artifact"))?;
        let entry = cache.commit(pending, t.elapsed().as_secs_f64(), deps.clone())?;
        self.append(&entry.file(PART))?;
        let value = if A::RELOAD_AFTER_SAVE {
            A::load(&entry.dir).with_context(|| format!("{stage} {shard}: reading back {}", entry.dir.display()))?
        } else {
            value
        };
        Ok(self.finish(stage, shard, key.with_deps(&deps), false, t, value))
    }

    /// A stage that is not cached (cheap ones: evaluation), for the `stages` table.
    pub fn uncached<A>(
        &mut self,
        stage: &str,
        shard: &str,
        key: &Key,
        compute: impl FnOnce() -> Result<A>,
    ) -> Result<Done<A>> {
        let t = Instant::now();
        crate::interrupt::check(stage, shard)?;
        let value = compute()?;
        Ok(self.finish(stage, shard, key.clone(), false, t, value))
    }

    fn finish<A>(&mut self, stage: &str, shard: &str, id: Key, loaded: bool, t: Instant, value: A) -> Done<A> {
        let seconds = t.elapsed().as_secs_f64();
        self.say(&format!(
            "stage {stage} {shard}: {} ({seconds:.1} s)",
            if loaded { "loaded from the cache" } else { "done" }
        ));
        self.stages.push(StageRow { stage: stage.into(), shard: shard.into(), key: id.0.clone(), loaded, seconds });
        Done { value, id, loaded }
    }
}

/// Run `compute` recording into the part file `part`, and collect the files it read (and the
/// artifact's own inputs) as fingerprints.
fn record_part<A: Artifact>(
    part: &Path,
    key: &Key,
    scope: Scope,
    work_dir: Option<&Path>,
    not_inputs: &[PathBuf],
    compute: impl FnOnce(&StageIo<'_>) -> Result<A>,
) -> Result<(A, Vec<Dep>)> {
    // Plugins thin what they log (countertop_record::sink), so parts keep every point they are
    // given: a part is the same whatever the run's recording settings.
    let rec = Recorder::to_file(part, &key.0, usize::MAX, None)?;
    let sink = ScopedSink::new(&rec, scope);
    let (value, mut read) = countertop_core::deps::record(|| compute(&StageIo { sink: &sink, rec: &rec, work_dir }));
    drop(sink);
    rec.finish()?;
    let value = value?;
    read.extend(value.inputs());
    let mut deps = Dep::all(&read);
    deps.retain(|d| !not_inputs.iter().any(|n| Path::new(&d.path).starts_with(n)));
    Ok((value, deps))
}

/// A seed made from the experiment's seed and stable names (a stage, a scene, a baseline, a
/// fold), never from where something sits in the experiment file or the run: a result depends
/// only on its own configuration, so a scene gives the same proposals alone or among others,
/// and a baseline the same AP alone or beside others. FNV-1a over the names, each ended by a
/// 0xFF byte (which UTF-8 never holds, so `["ab", "c"]` and `["a", "bc"]` differ), mixed with
/// the seed by [`countertop_traits::mix_seeds`].
pub fn named_seed(seed: u64, names: &[&str]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in names.iter().flat_map(|n| n.bytes().chain([0xFF])) {
        h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
    }
    countertop_traits::mix_seeds(seed, h)
}

/// The seed of stage `stage` for `scene`: from the experiment's seed, the stage's name and the
/// scene's [`PlannedScene::seed_name`] (its dataset's label and its name there).
pub fn stage_seed(seed: u64, stage: &str, scene: &PlannedScene) -> u64 {
    named_seed(seed, &[stage, &scene.seed_name])
}

/// Which of `n` items (frames) to show in the recording: at most `max`, spread evenly.
pub fn logged_frames(n: usize, max: usize) -> Vec<usize> {
    if max == 0 || n == 0 {
        return Vec::new();
    }
    if n <= max {
        return (0..n).collect();
    }
    (0..max).map(|k| k * (n - 1) / (max - 1).max(1)).collect()
}

/// Progress of a long piece of work: on a terminal, a bar with the time taken and the time
/// left; elsewhere (a batch job's log, a pipe), a line at every tenth of the work and one at
/// the end, so that a log shows where the run is; nothing when quiet.
#[derive(Debug)]
pub struct Progress {
    bar: indicatif::ProgressBar,
    msg: String,
    /// Lines instead of a bar (stderr is not a terminal).
    lines: bool,
    /// The position at which the next line is printed.
    next_line: std::sync::atomic::AtomicU64,
    started: Instant,
}

impl Progress {
    /// `len` steps of work called `msg`.
    pub fn new(len: u64, msg: String, quiet: bool) -> Self {
        use std::io::IsTerminal as _;
        let lines = !quiet && !std::io::stderr().is_terminal();
        let bar = if quiet || lines {
            indicatif::ProgressBar::hidden()
        } else {
            let pb = indicatif::ProgressBar::new(len).with_message(msg.clone());
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{spinner} {msg:28} [{bar:30}] {pos}/{len} {elapsed} (about {eta} left)",
            ) {
                pb.set_style(style.progress_chars("=> "));
            }
            pb
        };
        bar.set_length(len);
        Self {
            bar,
            msg,
            lines,
            next_line: std::sync::atomic::AtomicU64::new(len.div_ceil(10).max(1)),
            started: Instant::now(),
        }
    }

    /// A spinner for work of unknown length (it turns while the work runs; on a terminal only).
    pub fn spinner(msg: String, quiet: bool) -> Self {
        use std::io::IsTerminal as _;
        let bar = if !quiet && std::io::stderr().is_terminal() {
            let pb = indicatif::ProgressBar::new_spinner().with_message(msg.clone());
            if let Ok(style) = indicatif::ProgressStyle::with_template("{spinner} {msg} {elapsed}") {
                pb.set_style(style);
            }
            pb.enable_steady_tick(std::time::Duration::from_millis(200));
            pb
        } else {
            indicatif::ProgressBar::hidden()
        };
        Self { bar, msg, lines: false, next_line: std::sync::atomic::AtomicU64::new(1), started: Instant::now() }
    }

    /// `n` more steps done.
    pub fn inc(&self, n: u64) {
        self.bar.inc(n);
        self.line_if_due();
    }

    /// `pos` steps done in all.
    pub fn set_position(&self, pos: u64) {
        self.bar.set_position(pos);
        self.line_if_due();
    }

    fn line_if_due(&self) {
        use std::sync::atomic::Ordering;
        if !self.lines {
            return;
        }
        let (pos, len) = (self.bar.position(), self.bar.length().unwrap_or(0));
        let due = self.next_line.load(Ordering::Relaxed);
        if pos < due || pos >= len {
            return;
        }
        let step = len.div_ceil(10).max(1);
        let next = (pos / step + 1) * step;
        // One thread prints a given tenth.
        if self.next_line.compare_exchange(due, next, Ordering::Relaxed, Ordering::Relaxed).is_ok() {
            let secs = self.started.elapsed().as_secs_f64();
            let left = secs * (len - pos) as f64 / pos.max(1) as f64;
            eprintln!("{}: {pos}/{len} after {secs:.0} s, about {left:.0} s left", self.msg);
        }
    }

    /// The work is done: the bar goes (a line says so in a log).
    pub fn finish_and_clear(&self) {
        self.bar.finish_and_clear();
        if self.lines {
            let len = self.bar.length().unwrap_or(0);
            eprintln!("{}: {len}/{len} in {:.1} s", self.msg, self.started.elapsed().as_secs_f64());
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        // A spinner (or a bar left behind by an error) goes with its work.
        if !self.bar.is_finished() {
            self.bar.finish_and_clear();
        }
    }
}

/// A progress bar for `len` steps (see [`Progress`]; nothing when quiet).
pub fn bar(len: u64, msg: String, quiet: bool) -> Progress {
    Progress::new(len, msg, quiet)
}
