//! The experiment file: sections, defaults, `--set` overrides, validation.

use countertop_synth::Preset;
use countertop_traits::{ConfigError, check, parse_params};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A whole experiment file. Every section refuses unknown keys.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentFile {
    /// `[experiment]`: name, description, seed.
    pub experiment: ExperimentSection,
    /// `[dataset]` (or `[[dataset]]`, several datasets in one run): where the scenes come from.
    pub dataset: Datasets,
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

/// One `[dataset]`, or several as `[[dataset]]`: each dataset's scenes are evaluated apart,
/// and with several datasets a method's results are named `{method}_{dataset}` (the dataset's
/// name is its `set` for the built-in data, else its `kind`, numbered where two are alike).
#[derive(Debug, Clone)]
pub struct Datasets(pub Vec<DatasetSection>);

impl Datasets {
    /// A name per dataset (see the type's docs).
    pub fn names(&self) -> Vec<String> {
        let base: Vec<String> = self
            .0
            .iter()
            .map(|d| match d {
                DatasetSection::Builtin { set, .. } => match set {
                    BuiltinSet::Kitchens => "kitchens".to_string(),
                    BuiltinSet::Easy => "easy".to_string(),
                },
                other => serde_json::to_value(other)
                    .ok()
                    .and_then(|v| v.get("kind").and_then(|k| k.as_str()).map(str::to_string))
                    .unwrap_or_else(|| "dataset".into()),
            })
            .collect();
        base.iter()
            .enumerate()
            .map(|(i, b)| if base.iter().filter(|x| *x == b).count() > 1 { format!("{b}{}", i + 1) } else { b.clone() })
            .collect()
    }
}

impl Serialize for Datasets {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.0.as_slice() {
            [one] => one.serialize(s),
            many => many.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for Datasets {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        match toml::Value::deserialize(d)? {
            toml::Value::Array(items) => {
                if items.is_empty() {
                    return Err(D::Error::custom("[[dataset]] is empty: expected at least one dataset"));
                }
                items
                    .into_iter()
                    .enumerate()
                    .map(|(i, it)| {
                        DatasetSection::deserialize(it)
                            .map_err(|e| D::Error::custom(format!("[[dataset]] number {}: {e}", i + 1)))
                    })
                    .collect::<Result<Vec<_>, _>>()
                    .map(Datasets)
            }
            other => DatasetSection::deserialize(other).map(|d| Datasets(vec![d])).map_err(D::Error::custom),
        }
    }
}

/// `[dataset]`, chosen by `kind`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DatasetSection {
    /// The built-in benchmark, generated in memory.
    Builtin {
        /// `tiny` (tests), `small` (the demo) or `paper` (Table 1's frame counts at 1920x1080).
        preset: Preset,
        /// `kitchens` (the GMU-like scenes) or `easy` (Washington-like: one table, 3 to 6
        /// objects of five categories, 640x480).
        #[serde(default)]
        set: BuiltinSet,
        /// Use only the first this many scenes (all when absent).
        #[serde(default)]
        max_scenes: Option<u64>,
        /// Use only the first this many frames of each scene (all when absent).
        #[serde(default)]
        max_frames: Option<u64>,
    },
    /// Washington RGB-D Scenes v2 on disk (a download, or `countertop synth` output); boxes
    /// are made from the labelled 3D points with a depth test, as v2 ships none.
    WashingtonV2 {
        /// The folder holding `rgbd-scenes-v2/` (or that folder itself).
        path: std::path::PathBuf,
        /// Scene folder names to use (all `scene_*` when absent).
        #[serde(default)]
        scenes: Option<Vec<String>>,
        /// Use only the first this many scenes (all when absent).
        #[serde(default)]
        max_scenes: Option<u64>,
        /// Use only the first this many frames of each scene (all when absent).
        #[serde(default)]
        max_frames: Option<u64>,
    },
    /// A dataset in the GMU Kitchens layout on disk (a download, or `countertop synth` output).
    GmuKitchens {
        /// The folder holding `GMU_Kitchens/` (or that folder itself); relative paths are
        /// taken from the working directory.
        path: std::path::PathBuf,
        /// Scene folder names to use (all `gmu_scene_*` when absent).
        #[serde(default)]
        scenes: Option<Vec<String>>,
        /// Use only the first this many scenes (all when absent).
        #[serde(default)]
        max_scenes: Option<u64>,
        /// Use only the first this many frames of each scene (all when absent).
        #[serde(default)]
        max_frames: Option<u64>,
    },
    /// TUM RGB-D sequences on disk: colour, depth and ground truth associated by timestamp.
    TumRgbd {
        /// A sequence folder (holding `rgb.txt`) or a folder of them.
        path: std::path::PathBuf,
        /// Sequence folder names to use (all when absent).
        #[serde(default)]
        scenes: Option<Vec<String>>,
        /// Use only the first this many sequences (all when absent).
        #[serde(default)]
        max_scenes: Option<u64>,
        /// Use only the first this many frames of each sequence (all when absent).
        #[serde(default)]
        max_frames: Option<u64>,
        /// Largest colour–depth and colour–pose timestamp difference, seconds (> 0).
        #[serde(default = "d_max_time_difference")]
        max_time_difference_s: f64,
        /// The colour camera; absent: TUM's Freiburg 1/2/3 defaults, from the folder name.
        #[serde(default)]
        intrinsics: Option<IntrinsicsSection>,
    },
    /// Redwood / Open3D RGB-D folders (`image/` or `color/`, and `depth/`, in name order).
    Redwood {
        /// A sequence folder or a folder of them.
        path: std::path::PathBuf,
        /// The `.log` trajectory (camera to world, frames by index), relative to each
        /// sequence folder (or absolute); absent: the sequence's `trajectory.log` when there
        /// is one, else no poses.
        #[serde(default)]
        trajectory: Option<std::path::PathBuf>,
        /// Sequence folder names to use (all when absent).
        #[serde(default)]
        scenes: Option<Vec<String>>,
        /// Use only the first this many sequences (all when absent).
        #[serde(default)]
        max_scenes: Option<u64>,
        /// Use only the first this many frames of each sequence (all when absent).
        #[serde(default)]
        max_frames: Option<u64>,
        /// The colour camera; absent: PrimeSense's 525 525 319.5 239.5 at 640x480.
        #[serde(default)]
        intrinsics: Option<IntrinsicsSection>,
    },
    /// BigBird turntable objects: one scene per object, its views as frames, ground-truth
    /// boxes from the masks.
    Bigbird {
        /// The folder holding `BigBird/` (or that folder itself).
        path: std::path::PathBuf,
        /// Object folder names to use (all when absent).
        #[serde(default)]
        objects: Option<Vec<String>>,
        /// Use only the first this many objects (all when absent).
        #[serde(default)]
        max_scenes: Option<u64>,
        /// Use only the first this many views of each object (all when absent).
        #[serde(default)]
        max_frames: Option<u64>,
    },
}

fn d_max_time_difference() -> f64 {
    0.02
}

/// A pinhole colour camera given in the configuration.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsSection {
    /// Width the values are for, pixels (scaled when the images differ).
    pub width: u32,
    /// Height the values are for, pixels.
    pub height: u32,
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (OpenCV convention).
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
}

impl IntrinsicsSection {
    /// As core intrinsics (no distortion).
    pub fn to_intrinsics(&self) -> countertop_core::Intrinsics {
        countertop_core::Intrinsics::pinhole(self.width, self.height, self.fx, self.fy, self.cx, self.cy)
    }

    fn validate(&self) -> Result<(), ConfigError> {
        check::at_least("dataset.intrinsics.width", self.width as u64, 1)?;
        check::at_least("dataset.intrinsics.height", self.height as u64, 1)?;
        check::positive("dataset.intrinsics.fx", self.fx)?;
        check::positive("dataset.intrinsics.fy", self.fy)?;
        for (f, v) in [("dataset.intrinsics.cx", self.cx), ("dataset.intrinsics.cy", self.cy)] {
            if !v.is_finite() {
                return Err(ConfigError::Invalid {
                    field: f.into(),
                    value: v.to_string(),
                    expected: "a finite number".into(),
                });
            }
        }
        Ok(())
    }
}

/// Which built-in scenes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BuiltinSet {
    /// The kitchens.
    #[default]
    Kitchens,
    /// The easy table-top scenes.
    Easy,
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
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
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

/// Set `parts[i..]` below `table` to `value`. A numeric part indexes an array of tables
/// (`detection.baseline.0.folds`), `*` stands for every element.
fn set_path(table: &mut toml::Table, parts: &[&str], i: usize, value: &toml::Value) -> Result<(), String> {
    let p = parts[i];
    if i + 1 == parts.len() {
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
    let text = std::fs::read_to_string(path).map_err(|source| LoadError::Io { path: p.clone(), source })?;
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
    let text = std::fs::read_to_string(path).map_err(|source| LoadError::Io { path: p.clone(), source })?;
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
        for dataset in &self.dataset.0 {
            match dataset {
                DatasetSection::Builtin { max_scenes, max_frames, .. }
                | DatasetSection::GmuKitchens { max_scenes, max_frames, .. }
                | DatasetSection::WashingtonV2 { max_scenes, max_frames, .. }
                | DatasetSection::TumRgbd { max_scenes, max_frames, .. }
                | DatasetSection::Redwood { max_scenes, max_frames, .. }
                | DatasetSection::Bigbird { max_scenes, max_frames, .. } => {
                    if let Some(n) = max_scenes {
                        check::at_least("dataset.max_scenes", *n, 1)?;
                    }
                    if let Some(n) = max_frames {
                        check::at_least("dataset.max_frames", *n, 1)?;
                    }
                }
            }
            match dataset {
                DatasetSection::TumRgbd { max_time_difference_s, intrinsics, .. } => {
                    check::positive("dataset.max_time_difference_s", *max_time_difference_s)?;
                    intrinsics.as_ref().map_or(Ok(()), |k| k.validate())?;
                }
                DatasetSection::Redwood { intrinsics: Some(k), .. } => k.validate()?,
                _ => {}
            }
        }
        check::positive("fusion.voxel_size_m", self.fusion.voxel_size_m)?;
        check::positive("fusion.max_depth_m", self.fusion.max_depth_m)?;
        check::at_least("fusion.pixel_stride", self.fusion.pixel_stride, 1)?;
        check::in_range("evaluation.min_visible_fraction", self.evaluation.min_visible_fraction, 0.0, 1.0)?;
        check::at_least("recording.max_points", self.recording.max_points, 1)?;
        Ok(())
    }
}

#[cfg(test)]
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
