//! The experiment file: sections, defaults, `--set` overrides, validation.

use countertop_traits::{ConfigError, check, parse_params};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A whole experiment file. Every section refuses unknown keys.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentFile {
    /// `[experiment]`: name, description, seed.
    pub experiment: ExperimentSection,
    /// `[dataset]` (or `[[dataset]]`, several datasets in one run): where the scenes come from,
    /// a `kind` (built by the registry, as `[planes]` is) plus `scenes`, `max_scenes` and
    /// `max_frames` (see [`crate::plan::DatasetSpec`]).
    pub dataset: toml::Value,
    /// `[poses]`: the pose source (`kind` plus its parameters). Default `kind = "dataset"`.
    #[serde(default = "default_poses")]
    pub poses: toml::Value,
    /// `[fusion]`: how depth maps become the fused cloud.
    #[serde(default)]
    pub fusion: FusionSection,
    /// `[planes]`: the plane detector (`kind` plus parameters).
    pub planes: toml::Value,
    /// `[clusterer]`: the clusterer (`kind` plus parameters).
    pub clusterer: toml::Value,
    /// `[proposals]`: the proposal generator (`kind` plus parameters).
    pub proposals: toml::Value,
    /// `[evaluation]`: how proposals are scored.
    #[serde(default)]
    pub evaluation: EvaluationSection,
    /// `[recording]`: what goes into `run.rrd`.
    #[serde(default)]
    pub recording: RecordingSection,
    /// `[detection]`: classifiers and average precision (optional).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detection: Option<crate::detection::DetectionSection>,
    /// `[cache]`: the stage cache (it affects no result).
    #[serde(default)]
    pub cache: CacheSection,
    /// `[executor]`: where the stages' shards run (it affects no result).
    #[serde(default)]
    pub executor: ExecutorSection,
}

/// `[executor]`: where the shards of the run's stages run (see [`crate::shards`]). The
/// command line's `--executor` and `--jobs` win over it; no executor changes a result.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExecutorSection {
    /// `inline` (this process, stage after stage), `local` (each layer's shards in `jobs`
    /// worker processes of this machine), `slurm` (each layer a job array on a Slurm cluster).
    #[serde(default)]
    pub kind: ExecutorKind,
    /// `local`: worker processes at once (>= 1; default 2).
    #[serde(default = "d_jobs")]
    pub jobs: u64,
    /// `slurm`: the cluster's settings.
    #[serde(default)]
    pub slurm: SlurmSection,
}

/// `[executor.slurm]`: how shards are submitted (see [`crate::slurm`]).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlurmSection {
    /// `--partition` (none: the cluster's default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub partition: Option<String>,
    /// `--account`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub account: Option<String>,
    /// `--qos`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub qos: Option<String>,
    /// At most this many shards of a layer at once (`--array=...%N`, >= 1).
    #[serde(default = "d_max_parallel")]
    pub max_parallel: u64,
    /// More `sbatch` options, each as one argument (`["--constraint=skylake"]`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub extra_args: Vec<String>,
    /// Per stage (`dataset`, `poses`, `fusion`, `proposals`, `detection_training`,
    /// `detection_scoring`, and `join`, the job that joins the shards): `time`, `mem`,
    /// `cpus_per_task`, over the defaults ([`crate::slurm::default_resources`]).
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub resources: std::collections::BTreeMap<String, SlurmResources>,
    /// The Slurm commands (`sbatch`, `squeue`, `sacct`, `scancel`) are looked for here
    /// (none: on PATH).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bin_dir: Option<std::path::PathBuf>,
}

fn d_max_parallel() -> u64 {
    16
}

impl Default for SlurmSection {
    fn default() -> Self {
        Self {
            partition: None,
            account: None,
            qos: None,
            max_parallel: d_max_parallel(),
            extra_args: Vec::new(),
            resources: Default::default(),
            bin_dir: None,
        }
    }
}

/// What a stage's shard asks Slurm for.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlurmResources {
    /// `--time` (`HH:MM:SS`, or `D-HH:MM:SS`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<String>,
    /// `--mem` (`4G`, `16000M`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mem: Option<String>,
    /// `--cpus-per-task` (>= 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpus_per_task: Option<u64>,
}

fn d_jobs() -> u64 {
    2
}

impl Default for ExecutorSection {
    fn default() -> Self {
        Self { kind: ExecutorKind::default(), jobs: d_jobs(), slurm: SlurmSection::default() }
    }
}

/// The executors.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExecutorKind {
    /// This process, stage after stage.
    #[default]
    Inline,
    /// Worker processes on this machine.
    Local,
    /// Job arrays on a Slurm cluster.
    Slurm,
}

fn default_poses() -> toml::Value {
    let mut t = toml::Table::new();
    t.insert("kind".into(), "dataset".into());
    toml::Value::Table(t)
}

/// `[experiment]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSection {
    /// Name: letters, digits, `_` and `-` (it names the run directory).
    pub name: String,
    /// One line on what the experiment is for.
    #[serde(default)]
    pub description: String,
    /// Seed of every random choice (dataset generation, sampling in plugins).
    #[serde(default)]
    pub seed: u64,
    /// The reduced schedule: `--set` overrides that `countertop run --reduced` applies first
    /// (a quick run of a long experiment, as CI runs it).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub reduced: Vec<String>,
}

/// `[cache]`: where stage results are kept between runs (see [`crate::cache`]). The
/// command line's `--cache DIR` and `--no-cache` win over it; neither changes a result.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CacheSection {
    /// The cache folder (default: `$COUNTERTOP_CACHE`, else the user's cache folder,
    /// `~/.cache/countertop`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dir: Option<std::path::PathBuf>,
    /// `false`: every stage runs and nothing is kept (as `--no-cache`).
    #[serde(default = "d_true")]
    pub enabled: bool,
}

fn d_true() -> bool {
    true
}

/// A file without `[cache]` uses the cache (a derived default would turn it off).
impl Default for CacheSection {
    fn default() -> Self {
        Self { dir: None, enabled: true }
    }
}

/// `[fusion]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FusionSection {
    /// Voxel edge of the fused cloud, metres (> 0).
    #[serde(default = "d_voxel")]
    pub voxel_size_m: f64,
    /// Depths beyond this are not fused, metres (> 0).
    #[serde(default = "d_max_depth")]
    pub max_depth_m: f64,
    /// Use every n-th pixel in each direction (>= 1).
    #[serde(default = "d_stride")]
    pub pixel_stride: u64,
}

fn d_voxel() -> f64 {
    0.01
}
fn d_max_depth() -> f64 {
    4.0
}
fn d_stride() -> u64 {
    1
}

impl Default for FusionSection {
    fn default() -> Self {
        Self { voxel_size_m: d_voxel(), max_depth_m: d_max_depth(), pixel_stride: d_stride() }
    }
}

/// `[evaluation]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluationSection {
    /// Ground-truth boxes of objects less visible than this are not counted (`[0, 1]`).
    #[serde(default)]
    pub min_visible_fraction: f64,
}

impl Default for EvaluationSection {
    fn default() -> Self {
        Self { min_visible_fraction: 0.0 }
    }
}

/// `[recording]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingSection {
    /// Clouds are logged with at most this many points (uniform subsample; >= 1).
    #[serde(default = "d_max_points")]
    pub max_points: u64,
    /// Images, depth and boxes are logged for at most this many frames per scene, evenly
    /// spread (0 logs none).
    #[serde(default = "d_frames")]
    pub max_frames_logged: u64,
}

fn d_max_points() -> u64 {
    300_000
}
fn d_frames() -> u64 {
    30
}

impl Default for RecordingSection {
    fn default() -> Self {
        Self { max_points: d_max_points(), max_frames_logged: d_frames() }
    }
}

/// Errors of loading an experiment.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file cannot be read.
    #[error("{path}: cannot read: {message}")]
    Io {
        /// The file.
        path: String,
        /// Why (the I/O error's message: kept as text, not as a source, so that printing the
        /// error with its causes does not say it twice).
        message: String,
    },
    /// The file is not valid TOML.
    #[error("{path}: not valid TOML: {message}")]
    Syntax {
        /// The file.
        path: String,
        /// The parser's message, with line and column.
        message: String,
    },
    /// A `--set` override is malformed.
    #[error("--set {arg}: {message}")]
    Override {
        /// The argument as given.
        arg: String,
        /// What is wrong.
        message: String,
    },
    /// A value is not allowed.
    #[error("{path}: {error}")]
    Config {
        /// The file.
        path: String,
        /// The problem, naming the field.
        error: ConfigError,
    },
}

impl LoadError {
    /// The configuration error inside, if that is what this is.
    pub fn config_error(&self) -> Option<&ConfigError> {
        match self {
            LoadError::Config { error, .. } => Some(error),
            _ => None,
        }
    }
}

/// Apply `a.b.c=value` to `table`. The value is parsed as TOML (`0.5`, `true`, `[1, 2]`,
/// `"text"`); anything that is not valid TOML is taken as a string, so `kind=dbscan` works.
pub fn apply_override(table: &mut toml::Table, arg: &str) -> Result<(), LoadError> {
    let err = |m: &str| LoadError::Override { arg: arg.to_string(), message: m.to_string() };
    let (key, raw) = arg.split_once('=').ok_or_else(|| err("expected KEY=VALUE, e.g. clusterer.kind=euclidean"))?;
    let parts: Vec<&str> = key.trim().split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(err("the key has an empty part"));
    }
    let value = match toml::from_str::<toml::Table>(&format!("v = {raw}")) {
        Ok(mut t) => t.remove("v").unwrap_or_else(|| toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.trim().to_string()),
    };
    set_path(table, &parts, 0, &value).map_err(|m| err(&m))
}

/// Keys of a kind section that belong to the section, not to its kind: they stay where they
/// are when the kind is switched.
const SECTION_KEYS: [&str; 5] = ["kind", "name", "scenes", "max_scenes", "max_frames"];

/// Switching a section's kind (`--set dataset.kind=gmu_kitchens`) on a table whose old kind's
/// parameters sit directly in it (`[dataset] kind = "builtin"  preset = "small"`) moves those
/// parameters into the old kind's own table (`[dataset.builtin]`), where they are kept (and
/// still checked) while the new kind takes its parameters from its table: so switching is one
/// `--set` whichever way the file is written.
fn park_old_kind(table: &mut toml::Table, new_kind: &toml::Value) {
    let Some(old) = table.get("kind").and_then(|k| k.as_str()).map(str::to_string) else { return };
    if new_kind.as_str() == Some(old.as_str()) || table.contains_key(&old) {
        return;
    }
    let params: Vec<String> = table
        .iter()
        .filter(|(k, v)| !SECTION_KEYS.contains(&k.as_str()) && !v.is_table())
        .map(|(k, _)| k.clone())
        .collect();
    if params.is_empty() {
        return;
    }
    let mut sub = toml::Table::new();
    for k in params {
        if let Some(v) = table.remove(&k) {
            sub.insert(k, v);
        }
    }
    table.insert(old, toml::Value::Table(sub));
}

/// Set `parts[i..]` below `table` to `value`. A numeric part indexes an array of tables
/// (`detection.baseline.0.folds`), `*` stands for every element.
fn set_path(table: &mut toml::Table, parts: &[&str], i: usize, value: &toml::Value) -> Result<(), String> {
    let p = parts[i];
    if i + 1 == parts.len() {
        if p == "kind" {
            park_old_kind(table, value);
        }
        table.insert(p.to_string(), value.clone());
        return Ok(());
    }
    let entry = table.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let shown = |k: usize| parts[..=k].join(".");
    match entry {
        toml::Value::Table(t) => set_path(t, parts, i + 1, value),
        toml::Value::Array(items) => {
            let next = parts[i + 1];
            if i + 2 == parts.len() {
                return Err(format!("`{}` is an array: name a field of its elements", shown(i + 1)));
            }
            let picked: Vec<usize> = if next == "*" {
                (0..items.len()).collect()
            } else {
                let k: usize = next.parse().map_err(|_| {
                    format!("`{}` is an array: expected an index (0, 1, ...) or `*` after it, found `{next}`", shown(i))
                })?;
                if k >= items.len() {
                    return Err(format!("`{}` has {} elements, index {k} is out of range", shown(i), items.len()));
                }
                vec![k]
            };
            for k in picked {
                let t = items[k].as_table_mut().ok_or_else(|| format!("`{}` is not a table", shown(i + 1)))?;
                set_path(t, parts, i + 2, value)?;
            }
            Ok(())
        }
        _ => Err(format!("`{}` is not a table", shown(i))),
    }
}

/// The `experiment.reduced` overrides of an experiment file (empty when it has none).
pub fn reduced_overrides(path: &Path) -> Result<Vec<String>, LoadError> {
    let p = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| LoadError::Io { path: p.clone(), message: e.to_string() })?;
    let table: toml::Table =
        toml::from_str(&text).map_err(|e| LoadError::Syntax { path: p.clone(), message: e.to_string() })?;
    let Some(v) = table.get("experiment").and_then(|e| e.get("reduced")) else { return Ok(Vec::new()) };
    v.as_array().and_then(|a| a.iter().map(|x| x.as_str().map(str::to_string)).collect::<Option<Vec<_>>>()).ok_or_else(
        || LoadError::Config {
            path: p,
            error: ConfigError::Invalid {
                field: "experiment.reduced".into(),
                value: v.to_string(),
                expected: "a list of KEY=VALUE strings, as --set takes them".into(),
            },
        },
    )
}

/// Read an experiment file, apply overrides, and check every typed section (plugins are
/// checked when built, see [`crate::experiment`]).
pub fn load_experiment(path: &Path, overrides: &[String]) -> Result<(ExperimentFile, toml::Table), LoadError> {
    let p = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| LoadError::Io { path: p.clone(), message: e.to_string() })?;
    let mut table: toml::Table =
        toml::from_str(&text).map_err(|e| LoadError::Syntax { path: p.clone(), message: e.to_string() })?;
    for o in overrides {
        apply_override(&mut table, o)?;
    }
    let root = toml::Value::Table(table.clone());
    let file: ExperimentFile = parse_params("", &root).map_err(|error| LoadError::Config { path: p.clone(), error })?;
    file.validate().map_err(|error| LoadError::Config { path: p, error })?;
    Ok((file, table))
}

impl ExperimentFile {
    /// Range checks of the typed sections.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let name = &self.experiment.name;
        if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
            return Err(ConfigError::Invalid {
                field: "experiment.name".into(),
                value: format!("{name:?}"),
                expected: "a non-empty name of letters, digits, `_` and `-`".into(),
            });
        }
        check::length_m("fusion.voxel_size_m", self.fusion.voxel_size_m, 1e-4, 1.0)?;
        check::length_m("fusion.max_depth_m", self.fusion.max_depth_m, 0.01, 100.0)?;
        check::count("fusion.pixel_stride", self.fusion.pixel_stride, 1, 1024)?;
        check::in_range("evaluation.min_visible_fraction", self.evaluation.min_visible_fraction, 0.0, 1.0)?;
        check::count("recording.max_points", self.recording.max_points, 1, 100_000_000)?;
        check::in_range("executor.jobs", self.executor.jobs as f64, 1.0, 1024.0)?;
        let sl = &self.executor.slurm;
        check::in_range("executor.slurm.max_parallel", sl.max_parallel as f64, 1.0, 100_000.0)?;
        for (stage, r) in &sl.resources {
            if !crate::shards::LAYERS.contains(&stage.as_str()) && stage != "join" {
                return Err(ConfigError::UnknownKey {
                    field: format!("executor.slurm.resources.{stage}"),
                    value: "{ ... }".into(),
                    allowed: format!("{}, join", crate::shards::LAYERS.join(", ")),
                });
            }
            if let Some(c) = r.cpus_per_task {
                check::in_range(&format!("executor.slurm.resources.{stage}.cpus_per_task"), c as f64, 1.0, 4096.0)?;
            }
            for (k, v) in [("time", &r.time), ("mem", &r.mem)] {
                if let Some(v) = v
                    && (v.is_empty() || v.contains(char::is_whitespace))
                {
                    return Err(ConfigError::Invalid {
                        field: format!("executor.slurm.resources.{stage}.{k}"),
                        value: format!("{v:?}"),
                        expected: "a Slurm value without spaces (time \"02:00:00\", mem \"8G\")".into(),
                    });
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    #[test]
    fn overrides_parse_toml_values_and_bare_strings() {
        let mut t = toml::Table::new();
        apply_override(&mut t, "clusterer.kind=euclidean").unwrap();
        apply_override(&mut t, "proposals.radii_m=[0.1, 0.2]").unwrap();
        apply_override(&mut t, "experiment.seed=4").unwrap();
        assert_eq!(t["clusterer"]["kind"].as_str(), Some("euclidean"));
        assert_eq!(t["proposals"]["radii_m"].as_array().unwrap().len(), 2);
        assert_eq!(t["experiment"]["seed"].as_integer(), Some(4));
        assert!(apply_override(&mut t, "noequals").is_err());
        assert!(apply_override(&mut t, "experiment.seed.x=1").is_err());
    }

    #[test]
    fn switching_a_kind_keeps_the_old_kinds_parameters_in_its_own_table() {
        let mut t: toml::Table =
            toml::from_str("[dataset]\nkind = \"builtin\"\npreset = \"small\"\nmax_frames = 3\n").unwrap();
        apply_override(&mut t, "dataset.kind=gmu_kitchens").unwrap();
        apply_override(&mut t, "dataset.gmu_kitchens.path=data/gmu").unwrap();
        let d = &t["dataset"];
        assert_eq!(d["kind"].as_str(), Some("gmu_kitchens"));
        assert_eq!(d["builtin"]["preset"].as_str(), Some("small"));
        assert_eq!(d["gmu_kitchens"]["path"].as_str(), Some("data/gmu"));
        assert_eq!(d["max_frames"].as_integer(), Some(3), "selection keys stay");
        assert!(d.get("preset").is_none());
        // Setting the same kind again, or a file already in subtables, moves nothing.
        apply_override(&mut t, "dataset.kind=gmu_kitchens").unwrap();
        assert_eq!(t["dataset"]["gmu_kitchens"]["path"].as_str(), Some("data/gmu"));
    }

    #[test]
    fn overrides_reach_into_arrays_of_tables() {
        let mut t: toml::Table =
            toml::from_str("[[detection.baseline]]\nname = \"a\"\n[[detection.baseline]]\nname = \"b\"\n").unwrap();
        apply_override(&mut t, "detection.baseline.1.folds=2").unwrap();
        assert_eq!(t["detection"]["baseline"][1]["folds"].as_integer(), Some(2));
        assert!(t["detection"]["baseline"][0].get("folds").is_none());
        apply_override(&mut t, "detection.baseline.*.classifier.iterations=5").unwrap();
        for k in 0..2 {
            assert_eq!(t["detection"]["baseline"][k]["classifier"]["iterations"].as_integer(), Some(5));
        }
        let e = apply_override(&mut t, "detection.baseline.2.folds=2").unwrap_err().to_string();
        assert!(e.contains("has 2 elements"), "{e}");
        let e = apply_override(&mut t, "detection.baseline.x.folds=2").unwrap_err().to_string();
        assert!(e.contains("expected an index"), "{e}");
        assert!(apply_override(&mut t, "detection.baseline.0=2").is_err());
    }
}
