//! From an experiment file to a plan: every section checked and every `kind` built before
//! anything runs, the scenes listed, the resolved configuration assembled.

use crate::config::{ExperimentFile, LoadError, load_experiment};
use anyhow::{Context as _, Result};
use countertop_traits::{
    Built, Clusterer, ConfigError, DatasetSource, PlaneDetector, PoseSource, ProposalGenerator, Registry, check,
};
use std::path::{Path, PathBuf};

/// One `[dataset]` (or one element of `[[dataset]]`).
pub struct DatasetSpec {
    /// The source.
    pub source: Box<dyn DatasetSource>,
    /// `kind`, the kind's resolved parameters in its subtable, the selection keys.
    pub resolved: toml::Table,
    /// Scene names to use (all when `None`).
    pub scenes: Option<Vec<String>>,
    /// At most this many scenes.
    pub max_scenes: Option<u64>,
    /// At most this many frames per scene.
    pub max_frames: Option<u64>,
    /// Its name in results when the run has several datasets.
    pub label: String,
    /// The source's own label (`label` before labels alike are numbered by their place).
    pub source_label: String,
    /// Where it is in the file (`dataset` or `dataset[1]`), for messages.
    pub section: String,
}

impl DatasetSpec {
    /// The dataset as results.json shows it: `kind`, the kind's parameters, the selection.
    pub fn summary(&self) -> serde_json::Value {
        let kind = self.resolved.get("kind").and_then(|k| k.as_str()).unwrap_or("?").to_string();
        let mut m = serde_json::Map::new();
        m.insert("kind".into(), kind.clone().into());
        if let Some(toml::Value::Table(t)) = self.resolved.get(&kind) {
            for (k, v) in t {
                m.insert(k.clone(), crate::cache::toml_json(v));
            }
        }
        m.insert("scenes".into(), serde_json::to_value(&self.scenes).unwrap_or_default());
        m.insert("max_scenes".into(), serde_json::to_value(self.max_scenes).unwrap_or_default());
        m.insert("max_frames".into(), serde_json::to_value(self.max_frames).unwrap_or_default());
        serde_json::Value::Object(m)
    }

    /// What identifies this dataset's scenes for the stage cache: the kind's resolved table
    /// (the selection aside: a scene is the same scene whichever others are selected).
    pub fn identity(&self) -> serde_json::Value {
        let kind = self.resolved.get("kind").cloned().unwrap_or(toml::Value::String("?".into()));
        let params =
            kind.as_str().and_then(|k| self.resolved.get(k)).cloned().unwrap_or(toml::Value::Table(Default::default()));
        serde_json::json!({ "kind": crate::cache::toml_json(&kind), "params": crate::cache::toml_json(&params) })
    }
}

/// A scene of the run.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedScene {
    /// Its name in the run (the dataset's, prefixed with the dataset's label when two datasets
    /// share a scene name).
    pub name: String,
    /// Its name in its dataset.
    pub source_name: String,
    /// Which dataset (index into [`Plan::datasets`]).
    pub dataset: usize,
    /// What its seeds are made from: its dataset's label (before labels alike are numbered)
    /// and its name in the dataset, so that a scene's results do not change when other scenes
    /// or datasets are added to the run or left out of it.
    pub seed_name: String,
}

/// One proposal method of the experiment.
pub struct Method {
    /// Its name in results (`name`, or the kind).
    pub name: String,
    /// The generator.
    pub plugin: Box<dyn ProposalGenerator>,
    /// Its resolved parameters (`kind` included, and `folds` for a learned method).
    pub resolved: toml::Table,
    /// For a learned generator (one that trains before it proposes, as `bing`): which scenes
    /// train the model each scene is proposed on by (`folds` in the method's table; default
    /// `"paper"`). `None` for the others.
    pub folds: Option<crate::detection::Folds>,
}

/// Everything a run needs, checked.
pub struct Plan {
    /// The experiment file, as given (overrides applied).
    pub file: ExperimentFile,
    /// The file's path.
    pub experiment: PathBuf,
    /// The overrides applied (the reduced schedule's first).
    pub overrides: Vec<String>,
    /// Whether this is the file's reduced schedule (`--reduced`): results.md says so.
    pub reduced: bool,
    /// The datasets.
    pub datasets: Vec<DatasetSpec>,
    /// The scenes, in run order.
    pub scenes: Vec<PlannedScene>,
    /// `[poses]`.
    pub poses: Built<dyn PoseSource>,
    /// `[planes]`.
    pub planes: Built<dyn PlaneDetector>,
    /// `[clusterer]`.
    pub clusterer: Built<dyn Clusterer>,
    /// `[proposals]`.
    pub methods: Vec<Method>,
    /// Which method's proposals the detection stage scores.
    pub detection_method: Option<usize>,
    /// The resolved configuration (defaults filled in), as `config.toml` shows it.
    pub resolved: toml::Table,
}

impl Plan {
    /// Read, override, check and build: every configuration error is found here, before any
    /// output is made.
    pub fn build(registry: &Registry, experiment: &Path, overrides: Vec<String>) -> Result<Self> {
        let (file, _raw) = load_experiment(experiment, &overrides)?;
        let cfg_err = |error| LoadError::Config { path: experiment.display().to_string(), error };
        let datasets = build_datasets(registry, &file.dataset).map_err(cfg_err)?;
        let poses = registry.pose_sources.build("poses", &file.poses).map_err(cfg_err)?;
        let planes = registry.plane_detectors.build("planes", &file.planes).map_err(cfg_err)?;
        let clusterer = registry.clusterers.build("clusterer", &file.clusterer).map_err(cfg_err)?;
        let methods = build_methods(registry, &file.proposals).map_err(cfg_err)?;
        let detection_method = match &file.detection {
            None => None,
            Some(d) => {
                d.validate(registry).map_err(cfg_err)?;
                Some(match &d.proposals {
                    Some(name) => methods.iter().position(|m| &m.name == name).ok_or_else(|| {
                        cfg_err(ConfigError::Invalid {
                            field: "detection.proposals".into(),
                            value: format!("\"{name}\""),
                            expected: format!(
                                "the name of a proposal method of this experiment ({})",
                                methods.iter().map(|m| m.name.as_str()).collect::<Vec<_>>().join(", ")
                            ),
                        })
                    })?,
                    None => methods.iter().position(|m| m.name.starts_with("multi_view")).unwrap_or(0),
                })
            }
        };
        if file.detection.is_some() && datasets.len() > 1 {
            anyhow::bail!("[detection] works on one dataset; this experiment has {} ([[dataset]])", datasets.len());
        }
        let mut resolved = toml::Table::try_from(&file).context("serialising the resolved configuration")?;
        resolved.insert(
            "dataset".into(),
            if file.dataset.is_array() {
                toml::Value::Array(datasets.iter().map(|d| toml::Value::Table(d.resolved.clone())).collect())
            } else {
                toml::Value::Table(datasets[0].resolved.clone())
            },
        );
        resolved.insert("poses".into(), toml::Value::Table(poses.resolved.clone()));
        resolved.insert("planes".into(), toml::Value::Table(planes.resolved.clone()));
        resolved.insert("clusterer".into(), toml::Value::Table(clusterer.resolved.clone()));
        let resolved_methods: Vec<toml::Value> = methods
            .iter()
            .map(|m| {
                let mut t = m.resolved.clone();
                t.insert("name".into(), toml::Value::String(m.name.clone()));
                toml::Value::Table(t)
            })
            .collect();
        resolved.insert(
            "proposals".into(),
            if file.proposals.is_array() { toml::Value::Array(resolved_methods) } else { resolved_methods[0].clone() },
        );
        let scenes = list_scenes(&datasets).with_context(|| format!("{}: [dataset]", experiment.display()))?;
        Ok(Self {
            file,
            experiment: experiment.to_path_buf(),
            overrides,
            reduced: false,
            datasets,
            scenes,
            poses,
            planes,
            clusterer,
            methods,
            detection_method,
            resolved,
        })
    }

    /// The experiment's seed.
    pub fn seed(&self) -> u64 {
        self.file.experiment.seed
    }

    /// Results are per method and dataset: `{method}` alone with one dataset.
    pub fn result_name(&self, method: usize, dataset: usize) -> String {
        if self.datasets.len() == 1 {
            self.methods[method].name.clone()
        } else {
            format!("{}_{}", self.methods[method].name, self.datasets[dataset].label)
        }
    }
}

/// The selection keys every dataset kind shares.
const SELECTION: [&str; 3] = ["scenes", "max_scenes", "max_frames"];

fn build_datasets(registry: &Registry, value: &toml::Value) -> Result<Vec<DatasetSpec>, ConfigError> {
    let tables: Vec<(String, &toml::Value)> = match value {
        toml::Value::Array(a) if a.is_empty() => {
            return Err(ConfigError::Invalid {
                field: "dataset".into(),
                value: "[]".into(),
                expected: "a [dataset] table or at least one [[dataset]] table".into(),
            });
        }
        toml::Value::Array(a) => a.iter().enumerate().map(|(i, v)| (format!("dataset[{i}]"), v)).collect(),
        v => vec![("dataset".to_string(), v)],
    };
    let mut out: Vec<DatasetSpec> = Vec::new();
    for (section, v) in tables {
        let mut t = v.as_table().cloned().ok_or_else(|| ConfigError::Invalid {
            field: section.clone(),
            value: countertop_traits::show(v),
            expected: "a table with `kind = \"...\"`".into(),
        })?;
        // The selection may sit beside `kind` or in the kind's own table.
        let mut selection = toml::Table::new();
        let kind = t.get("kind").and_then(|k| k.as_str()).map(str::to_string);
        for key in SELECTION {
            if let Some(v) = t.remove(key) {
                selection.insert(key.into(), v);
            }
            if let Some(toml::Value::Table(sub)) = kind.as_ref().and_then(|k| t.get_mut(k))
                && let Some(v) = sub.remove(key)
            {
                if selection.contains_key(key) {
                    return Err(ConfigError::Invalid {
                        field: format!("{section}.{key}"),
                        value: countertop_traits::show(&v),
                        expected: format!("`{key}` either directly in [{section}] or in its kind's table, not both"),
                    });
                }
                selection.insert(key.into(), v);
            }
        }
        let built = registry.datasets.build(&section, &toml::Value::Table(t))?;
        if let Some(why) = built.plugin.unrunnable() {
            return Err(ConfigError::Invalid {
                field: format!("{section}.kind"),
                value: format!("\"{}\"", built.plugin.name()),
                expected: format!("a dataset a run can use: {why}"),
            });
        }
        #[derive(serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Selection {
            #[serde(default)]
            scenes: Option<Vec<String>>,
            #[serde(default)]
            max_scenes: Option<u64>,
            #[serde(default)]
            max_frames: Option<u64>,
        }
        let sel: Selection = countertop_traits::parse_params(&section, &toml::Value::Table(selection.clone()))?;
        if let Some(n) = sel.max_scenes {
            check::count(&format!("{section}.max_scenes"), n, 1, 1_000_000)?;
        }
        if let Some(n) = sel.max_frames {
            check::count(&format!("{section}.max_frames"), n, 1, 100_000_000)?;
        }
        let mut resolved = built.resolved;
        resolved.extend(selection);
        let label = built.plugin.label();
        out.push(DatasetSpec {
            source: built.plugin,
            resolved,
            scenes: sel.scenes,
            max_scenes: sel.max_scenes,
            max_frames: sel.max_frames,
            source_label: label.clone(),
            label,
            section,
        });
    }
    // Labels alike are numbered (`kitchens1`, `kitchens2`).
    let labels: Vec<String> = out.iter().map(|d| d.label.clone()).collect();
    for (i, d) in out.iter_mut().enumerate() {
        if labels.iter().filter(|l| **l == d.label).count() > 1 {
            d.label = format!("{}{}", d.label, i + 1);
        }
    }
    Ok(out)
}

/// The scenes of every dataset: `scenes` picks (each must exist), `max_scenes` cuts.
fn list_scenes(datasets: &[DatasetSpec]) -> Result<Vec<PlannedScene>> {
    let mut out: Vec<PlannedScene> = Vec::new();
    for (di, d) in datasets.iter().enumerate() {
        let mut names =
            d.source.scenes().with_context(|| format!("listing the scenes of the dataset `{}`", d.label))?;
        if let Some(want) = &d.scenes {
            for w in want {
                if !names.contains(w) {
                    anyhow::bail!(
                        "{}.scenes: {w:?} is not a scene of this `{}` dataset (its scenes: {})",
                        d.section,
                        d.source.name(),
                        names.join(", ")
                    );
                }
            }
            names.retain(|n| want.contains(n));
        }
        if let Some(n) = d.max_scenes {
            names.truncate(n as usize);
        }
        for n in names {
            let name = if out.iter().any(|o| o.name == n) { format!("{}_{n}", d.label) } else { n.clone() };
            let seed_name = format!("{}/{n}", d.source_label);
            out.push(PlannedScene { name, source_name: n, dataset: di, seed_name });
        }
    }
    Ok(out)
}

/// `[proposals]` is one method, or `[[proposals]]` several, each with an optional `name`.
fn build_methods(registry: &Registry, value: &toml::Value) -> Result<Vec<Method>, ConfigError> {
    let tables: Vec<(String, &toml::Value)> = match value {
        toml::Value::Array(a) if !a.is_empty() => {
            a.iter().enumerate().map(|(i, v)| (format!("proposals[{i}]"), v)).collect()
        }
        toml::Value::Array(_) => {
            return Err(ConfigError::Invalid {
                field: "proposals".into(),
                value: "[]".into(),
                expected: "a [proposals] table or at least one [[proposals]] table".into(),
            });
        }
        v => vec![("proposals".to_string(), v)],
    };
    let mut out: Vec<Method> = Vec::new();
    for (section, v) in tables {
        let mut t = v.as_table().cloned().unwrap_or_default();
        let name = match t.remove("name") {
            Some(toml::Value::String(n)) if !n.is_empty() => Some(n),
            None => None,
            Some(other) => {
                return Err(ConfigError::Invalid {
                    field: format!("{section}.name"),
                    value: other.to_string(),
                    expected: "a non-empty string naming the method in results".into(),
                });
            }
        };
        let folds_given = t.remove("folds");
        let built = registry.proposal_generators.build(&section, &toml::Value::Table(t))?;
        let mut resolved = built.resolved;
        let folds = match (folds_given, built.plugin.learned().is_some()) {
            (None, false) => None,
            (Some(v), false) => {
                return Err(ConfigError::Invalid {
                    field: format!("{section}.folds"),
                    value: v.to_string(),
                    expected: format!(
                        "no `folds`: `{}` is not learned (only generators that train, such as `bing` without a \
                         `model`, are trained per fold)",
                        built.plugin.name()
                    ),
                });
            }
            (v, true) => {
                let folds = parse_folds(&format!("{section}.folds"), v)?;
                resolved.insert("folds".into(), toml::Value::try_from(&folds).unwrap_or(toml::Value::Integer(0)));
                Some(folds)
            }
        };
        let name = name.unwrap_or_else(|| built.plugin.name().to_string());
        if out.iter().any(|m| m.name == name) {
            return Err(ConfigError::Invalid {
                field: format!("{section}.name"),
                value: format!("{name:?}"),
                expected: "a name no other method of this experiment has".into(),
            });
        }
        out.push(Method { name, plugin: built.plugin, resolved, folds });
    }
    Ok(out)
}

/// A learned method's `folds`: `"paper"` (the default) or a number of folds (>= 2).
fn parse_folds(field: &str, value: Option<toml::Value>) -> Result<crate::detection::Folds, ConfigError> {
    use crate::detection::Folds;
    let bad = |v: &toml::Value| ConfigError::Invalid {
        field: field.into(),
        value: v.to_string(),
        expected: "\"paper\" (the authors' three folds over the nine kitchens) or a number of folds (>= 2)".into(),
    };
    match value {
        None => Ok(Folds::default()),
        Some(toml::Value::String(s)) if s == "paper" => Ok(Folds::Named(s)),
        Some(toml::Value::Integer(n)) if (2..=1000).contains(&n) => Ok(Folds::Count(n as u64)),
        Some(v) => Err(bad(&v)),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;
    use countertop_core::{Pose, Scene};

    type LoadNotes = (Vec<String>, Vec<String>);

    fn load_scenes(plan: &Plan, _quiet: bool) -> Result<(Vec<Scene>, Vec<LoadNotes>)> {
        let mut out = (Vec::new(), Vec::new());
        for s in &plan.scenes {
            let l = crate::stages::dataset::compute(plan, s, &countertop_traits::Context::new(plan.seed()))?;
            out.0.push(l.scene);
            out.1.push((l.notes, l.warnings));
        }
        Ok(out)
    }

    fn experiment(dir: &Path, dataset: &str) -> Result<Plan> {
        let p = dir.join("e.toml");
        let text = format!(
            "[experiment]\nname = \"t\"\n[dataset]\n{dataset}\n[planes]\nkind = \"ransac\"\n[clusterer]\nkind = \"euclidean\"\n[proposals]\nkind = \"single_view\"\n"
        );
        std::fs::write(&p, text).unwrap();
        Plan::build(&crate::builtin_registry(), &p, Vec::new())
    }

    fn png(path: &Path, depth: bool) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        if depth {
            image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(32, 24, image::Luma([5000]))
                .save(path)
                .unwrap();
        } else {
            image::RgbImage::from_pixel(32, 24, image::Rgb([9, 9, 9])).save(path).unwrap();
        }
    }

    #[test]
    fn tum_and_redwood_load_their_scenes_and_bigbird_is_refused_for_runs() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path();
        // Two TUM sequences of three frames, with ground truth.
        for name in ["rgbd_dataset_freiburg1_xyz", "rgbd_dataset_freiburg3_office"] {
            let d = root.join("tum").join(name);
            let (mut rgb, mut depth, mut gt) = (String::new(), String::new(), String::from("# gt\n"));
            for k in 0..3 {
                let t = format!("{}.0{k}", 10 + k);
                png(&d.join(format!("rgb/{t}.png")), false);
                png(&d.join(format!("depth/{t}.png")), true);
                rgb.push_str(&format!("{t} rgb/{t}.png\n"));
                depth.push_str(&format!("{t} depth/{t}.png\n"));
                gt.push_str(&format!("{t} {k} 0 0 0 0 0 1\n"));
            }
            std::fs::write(d.join("rgb.txt"), rgb).unwrap();
            std::fs::write(d.join("depth.txt"), depth).unwrap();
            std::fs::write(d.join("groundtruth.txt"), gt).unwrap();
        }
        let tum = format!("kind = \"tum_rgbd\"\npath = {:?}", root.join("tum").display().to_string());
        let f =
            experiment(root, &format!("{tum}\nscenes = [\"rgbd_dataset_freiburg3_office\"]\nmax_frames = 2")).unwrap();
        let (scenes, notes) = load_scenes(&f, true).unwrap();
        assert_eq!(scenes.len(), 1);
        assert_eq!(scenes[0].name, "rgbd_dataset_freiburg3_office");
        assert_eq!(scenes[0].frames.len(), 2);
        assert_eq!(scenes[0].frames[1].world_from_camera.unwrap().center(), [1.0, 0.0, 0.0]);
        // fr3 defaults scaled to 32x24.
        assert!((scenes[0].frames[0].intrinsics.fx - 535.4 / 20.0).abs() < 1e-9);
        assert!(notes[0].0.iter().any(|n| n.contains("Freiburg 3")));
        let f = experiment(
            root,
            &format!("{tum}\nmax_scenes = 1\nintrinsics = {{ width = 32, height = 24, fx = 20.0, fy = 21.0, cx = 16.0, cy = 12.0 }}"),
        )
        .unwrap();
        let (scenes, _) = load_scenes(&f, true).unwrap();
        assert_eq!(scenes.len(), 1);
        assert_eq!(scenes[0].frames.len(), 3);
        assert_eq!(scenes[0].frames[0].intrinsics.fy, 21.0);

        // Redwood: the sequence's trajectory.log is found without being named.
        let rw = root.join("redwood/seq");
        for i in 0..2 {
            png(&rw.join(format!("color/{i:05}.jpg")), false);
            png(&rw.join(format!("depth/{i:05}.png")), true);
        }
        countertop_datasets::redwood::write_log(
            &rw.join("trajectory.log"),
            &[Pose::identity(), Pose::from_quaternion_translation([1.0, 0.0, 0.0, 0.0], [0.0, 0.5, 0.0])],
        )
        .unwrap();
        let f =
            experiment(root, &format!("kind = \"redwood\"\npath = {:?}", root.join("redwood").display().to_string()))
                .unwrap();
        let (scenes, _) = load_scenes(&f, true).unwrap();
        assert_eq!(scenes[0].frames.len(), 2);
        assert_eq!(scenes[0].frames[1].world_from_camera.unwrap().center(), [0.0, 0.5, 0.0]);
        let f = experiment(
            root,
            &format!("kind = \"redwood\"\npath = {:?}\ntrajectory = \"none.log\"", rw.display().to_string()),
        )
        .unwrap();
        let e = format!("{:#}", load_scenes(&f, true).unwrap_err());
        assert!(e.contains("none.log"), "{e}");
        // The kind's parameters may sit in its own table, and `--set` switches kinds as it
        // does for plugins.
        let f = experiment(
            root,
            &format!(
                "kind = \"redwood\"\nmax_frames = 1\n[dataset.redwood]\npath = {:?}",
                root.join("redwood").display().to_string()
            ),
        )
        .unwrap();
        assert_eq!(load_scenes(&f, true).unwrap().0[0].frames.len(), 1);

        // BigBird: turntable views without registered depth or poses, which a run cannot
        // fuse: refused at validation with the reason (its loader is tested in
        // countertop-datasets and by the dataset conformance suite).
        let bb = format!("kind = \"bigbird\"\npath = {:?}", root.display().to_string());
        let e = format!("{:#}", experiment(root, &format!("{bb}\nobjects = [\"red_bull\"]")).err().unwrap());
        assert!(e.contains("dataset.kind") && e.contains("not registered"), "{e}");
    }

    #[test]
    fn new_kinds_refuse_bad_keys_and_values() {
        let tmp = tempfile::tempdir().unwrap();
        let cases = [
            ("kind = \"tum_rgbd\"\npath = \"x\"\nmax_time_difference = 0.1", "max_time_difference"),
            ("kind = \"tum_rgbd\"\npath = \"x\"\nmax_time_difference_s = 0.0", "dataset.max_time_difference_s"),
            (
                "kind = \"tum_rgbd\"\npath = \"x\"\nintrinsics = { width = 0, height = 4, fx = 1.0, fy = 1.0, cx = 0.0, cy = 0.0 }",
                "dataset.intrinsics.width",
            ),
            (
                "kind = \"tum_rgbd\"\npath = \"x\"\nintrinsics = { width = 4, height = 4, fx = 1.0, fy = 1.0, cx = 0.0 }",
                "cy",
            ),
            ("kind = \"redwood\"\npath = \"x\"\ntrajectry = \"t.log\"", "trajectry"),
            ("kind = \"redwood\"\npath = \"x\"\nmax_frames = 0", "dataset.max_frames"),
            ("kind = \"bigbird\"\npath = \"x\"\nscenes = [\"a\"]", "scenes"),
            ("kind = \"builtin\"\npreset = \"tiny\"\nmax_scenes = 0", "dataset.max_scenes"),
            ("kind = \"builtin\"\npreset = \"tiny\"\nscenes = [\"gmu_scene_042\"]", "gmu_scene_042"),
            ("kind = \"builtin\"\npreset = \"huge\"", "dataset.preset"),
            ("kind = \"nyud\"\npath = \"x\"", "builtin, gmu_kitchens"),
            ("kind = \"bigbird\"\nobjects = [\"a\"]", "path"),
        ];
        for (dataset, what) in cases {
            let e = format!("{:#}", experiment(tmp.path(), dataset).err().unwrap());
            assert!(e.contains(what), "{dataset}: {e}");
        }
        let e =
            format!("{:#}", experiment(tmp.path(), "kind = \"tum_rgbd\"\npath = \"no/such/folder\"").err().unwrap());
        assert!(e.contains("no/such/folder"), "{e}");
    }

    #[test]
    fn the_dataset_kind_switches_with_one_set_as_the_plugins_do() {
        let tmp = tempfile::tempdir().unwrap();
        let tiny = countertop_synth::generate(countertop_synth::Preset::Tiny, 0);
        countertop_synth::write::write_kitchen(&tiny[0], tmp.path(), || ()).unwrap();
        let smoke = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments/smoke.toml");
        let overrides = vec![
            "dataset.kind=gmu_kitchens".to_string(),
            format!("dataset.gmu_kitchens.path={:?}", tmp.path().display().to_string()),
            "dataset.max_frames=2".to_string(),
        ];
        let plan = Plan::build(&crate::builtin_registry(), &smoke, overrides).unwrap();
        assert_eq!(plan.datasets[0].source.name(), "gmu_kitchens");
        assert_eq!(plan.scenes.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(), ["gmu_scene_001"]);
        // The built-in kind's keys are kept (and still checked) in its own table.
        let d = plan.resolved["dataset"].as_table().unwrap();
        assert_eq!(d["builtin"]["preset"].as_str(), Some("tiny"));
        let (scenes, _) = load_scenes(&plan, true).unwrap();
        assert_eq!(scenes[0].frames.len(), 2);
        let e = format!(
            "{:#}",
            Plan::build(&crate::builtin_registry(), &smoke, vec!["dataset.kind=gmu_kitchens".into()]).err().unwrap()
        );
        assert!(e.contains("dataset.gmu_kitchens.path") || e.contains("dataset.path"), "{e}");
    }
}
