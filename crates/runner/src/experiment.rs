//! Running an experiment: dataset, poses, fusion, proposals, evaluation, recording, results.

use crate::config::{DatasetSection, LoadError, load_experiment};
use crate::rundir::{RunDir, write_file};
use crate::{paper, plot};
use anyhow::{Context as _, Result};
use countertop_core::GtBox;
use countertop_core::{BIGBIRD_OBJECTS, PointCloud, Pose, Scene};
use countertop_pipeline::eval::{RecallAccumulator, RecallReport};
use countertop_pipeline::fusion::{FusionParams, fuse};
use countertop_record::{Recorder, colors, paths, timeline};
use countertop_traits::{Context, ProposalGenerator, ProposalInput, Registry};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How to run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// `--set KEY=VALUE` overrides, applied in order.
    pub overrides: Vec<String>,
    /// Output directory; default `recordings/<experiment>/<timestamp>/`.
    pub out: Option<PathBuf>,
    /// The command line, for `env.json`.
    pub command_line: Vec<String>,
    /// Hide progress bars.
    pub quiet: bool,
    /// Apply the file's `experiment.reduced` overrides first (the reduced schedule).
    pub reduced: bool,
}

/// What a finished run produced.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// The run directory.
    pub dir: PathBuf,
    /// `results.json`, parsed.
    pub results: serde_json::Value,
}

/// Name of the recall-against-IoU figure (file stem and recording entity).
const RECALL_PLOT: &str = "recall_vs_iou";

/// The version of `results.json`'s layout (bumped when a field changes meaning).
pub const RESULTS_SCHEMA_VERSION: u32 = 1;

#[derive(Serialize)]
struct SceneSummary {
    name: String,
    frames: usize,
    registered_frames: usize,
    objects: usize,
    fused_points: usize,
    planes: usize,
    /// 3D proposals per method.
    proposals3d: BTreeMap<String, usize>,
    /// SfM scale estimate, for pose sources at an unknown scale.
    scale: Option<countertop_pipeline::scale::ScaleEstimate>,
    /// What the dataset loader found (file variants, calibration).
    loader_notes: Vec<String>,
    warnings: Vec<String>,
}

#[derive(Serialize)]
struct Results {
    schema_version: u32,
    experiment: String,
    description: String,
    seed: u64,
    dataset: serde_json::Value,
    scenes: Vec<SceneSummary>,
    proposals: BTreeMap<String, RecallReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    detection: Option<BTreeMap<String, crate::detection::BaselineResult>>,
    timings_secs: BTreeMap<String, f64>,
}

fn stage_seed(seed: u64, stage: &str, scene: usize) -> u64 {
    // FNV-1a over the stage name, mixed with the experiment seed and scene index.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in stage.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
    }
    h ^ seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (scene as u64).wrapping_mul(0xBF58_476D_1CE4_E5B9)
}

pub(crate) fn bar(len: u64, msg: String, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len).with_message(msg);
    if let Ok(style) = ProgressStyle::with_template("{spinner} {msg:28} [{bar:30}] {pos}/{len} {elapsed}") {
        pb.set_style(style.progress_chars("=> "));
    }
    pb
}

/// Keep the scenes named in `dataset.scenes` (each must exist) and at most `max_scenes`.
fn select_scenes<T, N: AsRef<str>>(
    mut all: Vec<T>,
    wanted: &Option<Vec<String>>,
    max_scenes: Option<u64>,
    root: &Path,
    name: impl Fn(&T) -> N,
) -> Result<Vec<T>> {
    if let Some(want) = wanted {
        for w in want {
            if !all.iter().any(|t| name(t).as_ref() == w) {
                anyhow::bail!("dataset.scenes: {w:?} is not a scene under {}", root.display());
            }
        }
        all.retain(|t| want.iter().any(|w| name(t).as_ref() == w));
    }
    if let Some(n) = max_scenes {
        all.truncate(n as usize);
    }
    Ok(all)
}

/// A folder's name, for `dataset.scenes`.
fn dir_name(d: &PathBuf) -> String {
    d.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default()
}

/// Per scene: what the loader found, and its warnings.
type LoadNotes = (Vec<String>, Vec<String>);

/// Load one dataset of an experiment, with notes on what the loaders found per scene.
fn load_dataset(dataset: &DatasetSection, seed: u64, quiet: bool) -> Result<(Vec<Scene>, Vec<LoadNotes>)> {
    match dataset {
        DatasetSection::WashingtonV2 { path, scenes, max_scenes, max_frames } => {
            let names =
                select_scenes(countertop_datasets::washington::scene_names(path)?, scenes, *max_scenes, path, |n| {
                    n.clone()
                })?;
            let params =
                countertop_pipeline::annotate::AnnotateParams { depth_tolerance_m: 0.03, min_visible_points: 30 };
            let mut out = Vec::new();
            for n in &names {
                let mut scene = countertop_datasets::washington::load_scene(path, n, max_frames.map(|m| m as usize))?;
                if let Some(gt) = &mut scene.ground_truth {
                    gt.boxes_per_frame =
                        countertop_pipeline::annotate::boxes_from_segments(&scene.frames, &gt.objects, &params)?;
                }
                out.push(scene);
            }
            let notes =
                vec![
                    (vec!["boxes projected from the labelled 3D points (depth test 3 cm)".to_string()], Vec::new());
                    out.len()
                ];
            Ok((out, notes))
        }
        DatasetSection::GmuKitchens { path, scenes, max_scenes, max_frames } => {
            let dirs = select_scenes(countertop_datasets::gmu::scene_dirs(path)?, scenes, *max_scenes, path, |d| {
                d.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default()
            })?;
            let mut out = Vec::new();
            let mut notes = Vec::new();
            for d in dirs {
                let (scene, n) = countertop_datasets::gmu::load_scene(path, &d, max_frames.map(|m| m as usize))?;
                out.push(scene);
                notes.push((n.found, n.warnings));
            }
            Ok((out, notes))
        }
        DatasetSection::TumRgbd { path, scenes, max_scenes, max_frames, max_time_difference_s, intrinsics } => {
            let dirs =
                select_scenes(countertop_datasets::tum::sequence_dirs(path)?, scenes, *max_scenes, path, dir_name)?;
            let opts = countertop_datasets::tum::TumOptions {
                max_time_difference_s: *max_time_difference_s,
                intrinsics: intrinsics.as_ref().map(|k| k.to_intrinsics()),
                max_frames: max_frames.map(|m| m as usize),
            };
            let mut out = Vec::new();
            let mut notes = Vec::new();
            for d in dirs {
                let (scene, n) = countertop_datasets::tum::load_sequence(&d, &opts)?;
                out.push(scene);
                notes.push((n.found, n.warnings));
            }
            Ok((out, notes))
        }
        DatasetSection::Redwood { path, trajectory, scenes, max_scenes, max_frames, intrinsics } => {
            let dirs =
                select_scenes(countertop_datasets::redwood::sequence_dirs(path)?, scenes, *max_scenes, path, dir_name)?;
            let mut out = Vec::new();
            let mut notes = Vec::new();
            for d in dirs {
                let trajectory = match trajectory {
                    Some(t) => Some(d.join(t)),
                    None => Some(d.join("trajectory.log")).filter(|t| t.is_file()),
                };
                let opts = countertop_datasets::redwood::RedwoodOptions {
                    trajectory,
                    intrinsics: intrinsics.as_ref().map(|k| k.to_intrinsics()),
                    max_frames: max_frames.map(|m| m as usize),
                };
                let (scene, n) = countertop_datasets::redwood::load_sequence(&d, &opts)?;
                out.push(scene);
                notes.push((n.found, n.warnings));
            }
            Ok((out, notes))
        }
        DatasetSection::Bigbird { path, objects, max_scenes, max_frames } => {
            let mut names = countertop_datasets::bigbird::object_names(path)?;
            if let Some(want) = objects {
                for w in want {
                    if !names.contains(w) {
                        anyhow::bail!("dataset.objects: {w:?} is not an object folder under {}", path.display());
                    }
                }
                names.retain(|n| want.contains(n));
            }
            if let Some(n) = max_scenes {
                names.truncate(*n as usize);
            }
            let opts = countertop_datasets::bigbird::BigBirdOptions { max_frames: max_frames.map(|m| m as usize) };
            let mut out = Vec::new();
            let mut notes = Vec::new();
            for n in &names {
                let (scene, notes_n) = countertop_datasets::bigbird::load_object(path, n, &opts)?;
                out.push(scene);
                notes.push((notes_n.found, notes_n.warnings));
            }
            Ok((out, notes))
        }
        DatasetSection::Builtin { preset, set, max_scenes, max_frames } => {
            let easy = *set == crate::config::BuiltinSet::Easy;
            let mut synth = if easy {
                // The same seeds as `countertop synth` writes them with.
                let (n, frames) = countertop_synth::washington::easy_dimensions(*preset);
                (0..n)
                    .map(|k| countertop_synth::washington::generate_easy(k, seed.wrapping_add(500 + k as u64), frames))
                    .collect()
            } else {
                countertop_synth::generate(*preset, seed)
            };
            if let Some(n) = max_scenes {
                synth.truncate(*n as usize);
            }
            if let Some(n) = max_frames {
                for s in &mut synth {
                    s.poses.truncate(*n as usize);
                }
            }
            let total: usize = synth.iter().map(|s| s.poses.len()).sum();
            let pb = bar(total as u64, "rendering built-in scenes".into(), quiet);
            let scenes = synth
                .iter()
                .map(|s| {
                    let scene = if easy {
                        countertop_synth::scene::to_scene_with_classes(
                            s,
                            countertop_synth::washington::washington_classes(),
                        )
                    } else {
                        countertop_synth::to_scene(s)
                    };
                    pb.inc(s.poses.len() as u64);
                    scene
                })
                .collect();
            pb.finish_and_clear();
            let notes = vec![(Vec::new(), Vec::new()); synth.len()];
            Ok((scenes, notes))
        }
    }
}

/// Every plane-removal level (the points left) and, per pipeline setting (level and radius,
/// or level and link distance for connected components), the clusters that became 3D
/// proposals, a colour each. Each entity holds at most 60k points (evenly thinned).
fn log_levels_and_clusters(
    rec: &Recorder,
    scene: &str,
    fused: &PointCloud,
    set: &countertop_traits::ProposalSet,
) -> Result<()> {
    const MAX: usize = 60_000;
    let thin = |n: usize| (n / MAX).max(1);
    let mut fractions: Vec<f32> = set.proposals3d.iter().map(|p| p.origin.planes_removed_fraction).collect();
    fractions.sort_by(|a, b| b.total_cmp(a));
    fractions.dedup();
    for f in &fractions {
        let kept = countertop_pipeline::proposals::removal_level(fused.len(), &set.planes, *f);
        let step = thin(kept.len());
        let idx: Vec<u32> = kept.iter().step_by(step).copied().collect();
        let level = fused.select(&idx)?;
        rec.cloud(&paths::level(scene, &format!("removed_{:.0}", f * 100.0)), &level, 0.004)?;
    }
    let mut settings: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for (k, p) in set.proposals3d.iter().enumerate() {
        let o = &p.origin;
        let name = if o.clusters == 0 {
            format!("removed_{:.0}_links_{:.3}", o.planes_removed_fraction * 100.0, o.radius_m)
        } else {
            format!("removed_{:.0}_r{:.3}", o.planes_removed_fraction * 100.0, o.radius_m)
        };
        settings.entry(name).or_default().push(k);
    }
    for (name, ks) in settings {
        let total: usize = ks.iter().map(|&k| set.proposals3d[k].point_indices.len()).sum();
        let step = thin(total);
        let (mut pos, mut labels) = (Vec::new(), Vec::new());
        for (c, &k) in ks.iter().enumerate() {
            for &i in set.proposals3d[k].point_indices.iter().step_by(step) {
                if let Some(q) = fused.positions_m.get(i as usize) {
                    pos.push(*q);
                    labels.push(Some(c as u32));
                }
            }
        }
        rec.labelled_points(&paths::clusters(scene, &name), &pos, &labels, 0.004)?;
    }
    Ok(())
}

/// A few training patches per class into the recording, under `training/<baseline>/<class>`.
fn log_training_patches(rec: &Recorder, baseline: &str, set: &countertop_detect::TrainingSet) -> Result<()> {
    let mut shown: BTreeMap<usize, usize> = BTreeMap::new();
    for p in &set.patches {
        let n = shown.entry(p.label).or_insert(0);
        if *n >= 4 {
            continue;
        }
        let class = set.counts.per_class.get(p.label).map_or_else(|| p.label.to_string(), |c| c.name.clone());
        rec.set_step(*n as i64);
        rec.rgb(&paths::training_patch(baseline, &class), &p.image)?;
        *n += 1;
    }
    rec.reset_time();
    Ok(())
}

/// One proposal method of the experiment.
struct Method {
    /// Its name in results (`name`, or the kind).
    name: String,
    plugin: Box<dyn ProposalGenerator>,
    resolved: toml::Table,
}

/// `[proposals]` is one method, or `[[proposals]]` several, each with an optional `name`.
fn build_methods(registry: &Registry, value: &toml::Value) -> Result<Vec<Method>, countertop_traits::ConfigError> {
    use countertop_traits::ConfigError;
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
        let built = registry.proposal_generators.build(&section, &toml::Value::Table(t))?;
        let name = name.unwrap_or_else(|| built.plugin.name().to_string());
        if out.iter().any(|m| m.name == name) {
            return Err(ConfigError::Invalid {
                field: format!("{section}.name"),
                value: format!("{name:?}"),
                expected: "a name no other method of this experiment has".into(),
            });
        }
        out.push(Method { name, plugin: built.plugin, resolved: built.resolved });
    }
    Ok(out)
}

/// Frame `fi`'s ground truth that is evaluated: objects of evaluated classes, visible enough.
fn evaluated_gt(scene: &Scene, fi: usize, min_visible_fraction: f64) -> Vec<GtBox> {
    let Some(boxes) = scene.ground_truth.as_ref().and_then(|g| g.boxes_per_frame.get(fi)) else {
        return Vec::new();
    };
    boxes
        .iter()
        .filter(|g| g.visible_fraction.unwrap_or(1.0) as f64 >= min_visible_fraction)
        .filter(|g| scene.classes.get(g.class).is_some_and(|c| c.evaluated))
        .cloned()
        .collect()
}

/// Ground-truth boxes over the current frame, in blue, labelled with their class.
fn log_gt_boxes(rec: &Recorder, scene: &Scene, gt: &[GtBox]) -> Result<()> {
    let labels: Vec<String> = gt.iter().map(|g| scene.classes.short_name(g.class)).collect();
    rec.boxes2d(&paths::gt_boxes(&scene.name), &gt.iter().map(|g| g.bbox).collect::<Vec<_>>(), &labels, colors::GT)?;
    Ok(())
}

/// One test frame of a baseline over its image, as the paper's first figure: the image, the
/// ground truth in blue, the classifier's decisions in green (correct) and red (false).
fn log_detections(
    rec: &Recorder,
    scene: &Scene,
    shown: &crate::detection::FrameShown<'_>,
    min_visible_fraction: f64,
) -> Result<()> {
    rec.set_frame(shown.frame);
    let frame = &scene.frames[shown.frame];
    if let Some(pose) = &frame.world_from_camera {
        rec.camera(&paths::camera(&scene.name), &frame.intrinsics, pose)?;
    }
    rec.rgb(&paths::rgb(&scene.name), shown.image)?;
    log_gt_boxes(rec, scene, &evaluated_gt(scene, shown.frame, min_visible_fraction))?;
    let (mut boxes, mut labels, mut cols) = (Vec::new(), Vec::new(), Vec::new());
    for (d, correct) in shown.decided {
        boxes.push(d.bbox);
        labels.push(format!("{} {:.2}", shown.classes.name(countertop_core::ClassId(d.class as u16)), d.score));
        cols.push(if *correct { colors::CORRECT } else { colors::FALSE });
    }
    rec.boxes2d_colored(&paths::detections(&scene.name, shown.baseline), &boxes, &labels, &cols)?;
    rec.reset_time();
    Ok(())
}

/// Which frames to log images for: at most `max` spread evenly.
fn logged_frames(n: usize, max: usize) -> Vec<usize> {
    if max == 0 || n == 0 {
        return Vec::new();
    }
    if n <= max {
        return (0..n).collect();
    }
    (0..max).map(|k| k * (n - 1) / (max - 1).max(1)).collect()
}

/// Run an experiment file and write its run directory.
pub fn run(registry: &Registry, experiment: &Path, opts: &RunOptions) -> Result<RunOutput> {
    let started = Instant::now();
    // 1. Everything that can be wrong with the configuration is found before any output.
    let mut overrides = if opts.reduced { crate::config::reduced_overrides(experiment)? } else { Vec::new() };
    overrides.extend(opts.overrides.iter().cloned());
    let (file, _raw) = load_experiment(experiment, &overrides)?;
    let cfg_err = |error| LoadError::Config { path: experiment.display().to_string(), error };
    let poses = registry.pose_sources.build("poses", &file.poses).map_err(cfg_err)?;
    let planes = registry.plane_detectors.build("planes", &file.planes).map_err(cfg_err)?;
    let clusterer = registry.clusterers.build("clusterer", &file.clusterer).map_err(cfg_err)?;
    let methods = build_methods(registry, &file.proposals).map_err(cfg_err)?;
    // The detection stage scores one method's proposals.
    let detection_method = match &file.detection {
        None => None,
        Some(d) => {
            d.validate(registry).map_err(cfg_err)?;
            let pick = match &d.proposals {
                Some(name) => methods.iter().position(|m| &m.name == name).ok_or_else(|| {
                    cfg_err(countertop_traits::ConfigError::Invalid {
                        field: "detection.proposals".into(),
                        value: format!("\"{name}\""),
                        expected: format!(
                            "the name of a proposal method of this experiment ({})",
                            methods.iter().map(|m| m.name.as_str()).collect::<Vec<_>>().join(", ")
                        ),
                    })
                })?,
                None => methods.iter().position(|m| m.name.starts_with("multi_view")).unwrap_or(0),
            };
            Some(pick)
        }
    };
    let mut detection_proposals: Vec<Vec<Vec<countertop_core::Proposal2d>>> = Vec::new();

    let mut resolved = toml::Table::try_from(&file).context("serialising the resolved configuration")?;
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

    // 2. The run directory.
    let name = file.experiment.name.clone();
    let stamp = chrono::Utc::now().format("%Y-%m-%dT%H-%M-%SZ").to_string();
    let final_dir = opts.out.clone().unwrap_or_else(|| PathBuf::from("recordings").join(&name).join(&stamp));
    let dir = RunDir::create(final_dir)?;
    let header = format!(
        "# countertop resolved configuration\n# experiment file: {}\n# overrides: {:?}\n\n",
        experiment.display(),
        overrides
    );
    write_file(&dir.file("config.toml"), (header + &toml::to_string_pretty(&resolved)?).as_bytes())?;
    let env = serde_json::json!({
        "countertop_version": env!("CARGO_PKG_VERSION"),
        "rerun_sdk_version": "0.36.3",
        "seed": file.experiment.seed,
        "command_line": opts.command_line,
        "experiment_file": experiment.display().to_string(),
        "overrides": overrides,
        "started_utc": stamp,
        "os": std::env::consts::OS,
        "arch": std::env::consts::ARCH,
        "threads": rayon::current_num_threads(),
        "git_commit": option_env!("COUNTERTOP_GIT_COMMIT"),
    });
    write_file(&dir.file("env.json"), serde_json::to_string_pretty(&env)?.as_bytes())?;

    // 3. The data, then the recording (its layout has a tab per scene).
    let mut timings = BTreeMap::new();
    let t = Instant::now();
    let dataset_names = file.dataset.names();
    let (mut scenes, mut load_notes, mut scene_dataset) = (Vec::new(), Vec::new(), Vec::new());
    for (di, d) in file.dataset.0.iter().enumerate() {
        let (mut s, n) = load_dataset(d, file.experiment.seed, opts.quiet)
            .with_context(|| format!("loading the dataset `{}`", dataset_names[di]))?;
        for sc in s.iter_mut() {
            if scenes.iter().any(|o: &Scene| o.name == sc.name) {
                sc.name = format!("{}_{}", dataset_names[di], sc.name);
            }
        }
        scene_dataset.extend(std::iter::repeat_n(di, s.len()));
        scenes.extend(s);
        load_notes.extend(n);
    }
    let n_datasets = dataset_names.len();
    // Results are per method and dataset: `{method}` alone with one dataset.
    let result_name = |mi: usize, di: usize| -> String {
        if n_datasets == 1 { methods[mi].name.clone() } else { format!("{}_{}", methods[mi].name, dataset_names[di]) }
    };
    timings.insert("dataset".to_string(), t.elapsed().as_secs_f64());
    let recording_id = format!("{name}-seed{}", file.experiment.seed);
    let scene_names: Vec<String> = scenes.iter().map(|s| s.name.clone()).collect();
    let rec = Recorder::to_file(
        &dir.file("run.rrd"),
        &recording_id,
        file.recording.max_points as usize,
        Some(countertop_record::blueprint(&scene_names, &[RECALL_PLOT])),
    )?;

    let fusion = FusionParams {
        voxel_size_m: file.fusion.voxel_size_m as f32,
        max_depth_m: file.fusion.max_depth_m as f32,
        pixel_stride: file.fusion.pixel_stride as u32,
    };
    let mut accs: Vec<RecallAccumulator> = vec![RecallAccumulator::default(); methods.len() * n_datasets];
    // One row per evaluated ground-truth box and method: which boxes each method misses.
    let mut matches_csv = String::from(
        "scene,frame,method,class,instance,visible_fraction,gt_width_px,gt_height_px,best_iou,best_proposal3d\n",
    );
    let mut summaries = Vec::new();
    let (mut t_poses, mut t_fusion) = (0.0, 0.0);
    let mut t_props: BTreeMap<String, f64> = BTreeMap::new();
    for (si, scene) in scenes.iter_mut().enumerate() {
        let mut warnings = Vec::new();
        // Poses.
        let t = Instant::now();
        let est = poses
            .plugin
            .estimate(scene, &Context { seed: stage_seed(file.experiment.seed, "poses", si) })
            .with_context(|| format!("scene {}: pose source `{}`", scene.name, poses.plugin.name()))?;
        let (loader_notes, loader_warnings) = load_notes.get(si).cloned().unwrap_or_default();
        warnings.extend(loader_warnings);
        for (f, p) in scene.frames.iter_mut().zip(&est.world_from_camera) {
            f.world_from_camera = *p;
            if p.is_none() {
                warnings.push(format!("frame {} has no pose and is skipped", f.name));
            }
        }
        // Poses at an unknown scale (structure from motion) are made metric first.
        let mut scale = None;
        if !est.metric {
            let sparse = est.sparse.as_ref().ok_or_else(|| {
                anyhow::anyhow!(
                    "scene {}: pose source `{}` gives poses in SfM units (not metres) and no sparse model to scale them by; \
                     give the scene its scale (GMU: a scales.txt line) or use poses.kind = \"colmap_model\" or \"colmap_run\", \
                     whose sparse points the scale is estimated from",
                    scene.name,
                    poses.plugin.name()
                )
            })?;
            let s = countertop_pipeline::scale::estimate_scale(&scene.frames, sparse)?.ok_or_else(|| {
                anyhow::anyhow!(
                    "scene {}: no sparse point of `{}` falls on valid depth; the scale cannot be estimated",
                    scene.name,
                    poses.plugin.name()
                )
            })?;
            for f in scene.frames.iter_mut() {
                if let Some(p) = &mut f.world_from_camera {
                    p.0.translation.vector /= s.alpha;
                }
            }
            let pts: Vec<[f32; 3]> = sparse.points.iter().map(|p| p.map(|v| (v / s.alpha) as f32)).collect();
            rec.cloud(&paths::sparse(&scene.name), &PointCloud::from_positions(pts), 0.01)?;
            scale = Some(s);
        }
        t_poses += t.elapsed().as_secs_f64();
        rec.scene_root(&scene.name)?;
        let registered: Vec<Pose> = scene.frames.iter().filter_map(|f| f.world_from_camera).collect();
        rec.camera_path(&paths::path(&scene.name), &registered)?;
        for f in scene.frames.iter() {
            if let Some(p) = &f.world_from_camera {
                rec.frustum(&paths::frustum(&scene.name, &f.name), &f.intrinsics, p, 0.08)?;
            }
        }
        // Fusion.
        let t = Instant::now();
        let pb = bar(scene.frames.len() as u64, format!("fusing {}", scene.name), opts.quiet);
        let (fused, _) =
            fuse(&scene.frames, &fusion, |_| pb.inc(1)).with_context(|| format!("scene {}: fusion", scene.name))?;
        pb.finish_and_clear();
        t_fusion += t.elapsed().as_secs_f64();
        rec.cloud(&paths::fused(&scene.name), &fused, 0.004)?;
        if let Some(gt) = &scene.ground_truth {
            for o in &gt.objects {
                let name = format!("{}_{}", scene.classes.name(o.class), o.instance);
                let seg = PointCloud::from_positions(o.segment_in_world_m.clone());
                rec.labelled_points(
                    &paths::gt_segment(&scene.name, &name),
                    &seg.positions_m,
                    &vec![Some(o.class.0 as u32); seg.len()],
                    0.003,
                )?;
            }
        }
        let gt_per_frame: Vec<Vec<GtBox>> =
            (0..scene.frames.len()).map(|fi| evaluated_gt(scene, fi, file.evaluation.min_visible_fraction)).collect();
        // Proposals, method by method.
        let mut sets = Vec::with_capacity(methods.len());
        for (mi, m) in methods.iter().enumerate() {
            let t = Instant::now();
            let pb = bar(1, format!("{} on {}", m.name, scene.name), opts.quiet);
            let set = m
                .plugin
                .propose(
                    &ProposalInput {
                        scene,
                        fused_in_world: Some(&fused),
                        plane_detector: planes.plugin.as_ref(),
                        clusterer: clusterer.plugin.as_ref(),
                    },
                    &Context { seed: stage_seed(file.experiment.seed, "proposals", si) },
                )
                .with_context(|| format!("scene {}: proposal generator `{}`", scene.name, m.name))?;
            pb.finish_and_clear();
            *t_props.entry(m.name.clone()).or_insert(0.0) += t.elapsed().as_secs_f64();
            if set.per_frame.len() != scene.frames.len() {
                anyhow::bail!(
                    "proposal generator `{}` returned {} frames of proposals for {} frames",
                    m.name,
                    set.per_frame.len(),
                    scene.frames.len()
                );
            }
            for (fi, gt) in gt_per_frame.iter().enumerate() {
                accs[mi * n_datasets + scene_dataset[si]].add_frame(&scene.classes, gt, &set.per_frame[fi]);
                for g in gt {
                    let best =
                        set.per_frame[fi].iter().max_by(|a, b| g.bbox.iou(&a.bbox).total_cmp(&g.bbox.iou(&b.bbox)));
                    matches_csv += &format!(
                        "{},{},{},{},{},{},{:.1},{:.1},{:.4},{}\n",
                        scene.name,
                        scene.frames[fi].name,
                        result_name(mi, scene_dataset[si]),
                        scene.classes.short_name(g.class),
                        g.instance,
                        g.visible_fraction.map_or_else(String::new, |v| format!("{v:.3}")),
                        g.bbox.width(),
                        g.bbox.height(),
                        best.map_or(0.0, |b| g.bbox.iou(&b.bbox)),
                        best.and_then(|b| b.proposal3d).map_or_else(String::new, |k| k.to_string()),
                    );
                }
            }
            let cuboids: Vec<_> = set.proposals3d.iter().map(|p| p.cuboid).collect();
            if !cuboids.is_empty() {
                rec.cuboids(&paths::proposals3d(&scene.name, &m.name), &cuboids, &[], colors::PROPOSAL)?;
            }
            sets.push(set);
        }
        if let Some(set) = sets.iter().find(|s| !s.planes.is_empty()) {
            // Only the inliers, a colour per plane, so the rest of the cloud stays visible.
            let (mut pos, mut labels) = (Vec::new(), Vec::new());
            for (k, p) in set.planes.iter().enumerate() {
                for &i in &p.inliers {
                    if let Some(q) = fused.positions_m.get(i as usize) {
                        pos.push(*q);
                        labels.push(Some(k as u32));
                    }
                }
            }
            rec.labelled_points(&paths::planes(&scene.name), &pos, &labels, 0.004)?;
            log_levels_and_clusters(&rec, &scene.name, &fused, set)?;
        }
        // A few frames: images, ground truth, and per method the best proposal per object.
        for fi in logged_frames(scene.frames.len(), file.recording.max_frames_logged as usize) {
            let frame = &scene.frames[fi];
            let Some(pose) = &frame.world_from_camera else { continue };
            let gt = &gt_per_frame[fi];
            rec.set_frame(fi);
            let images = frame.load()?;
            rec.camera(&paths::camera(&scene.name), &frame.intrinsics, pose)?;
            rec.rgb(&paths::rgb(&scene.name), &images.color)?;
            rec.depth(&paths::depth(&scene.name), &images.depth)?;
            log_gt_boxes(&rec, scene, gt)?;
            for (m, set) in methods.iter().zip(&sets) {
                // For clarity, as in the paper's figures, only the best proposal per object.
                let best: Vec<_> = gt
                    .iter()
                    .filter_map(|g| {
                        set.per_frame[fi]
                            .iter()
                            .map(|p| (g.bbox.iou(&p.bbox), p.bbox))
                            .max_by(|a, b| a.0.total_cmp(&b.0))
                            .filter(|(iou, _)| *iou >= 0.5)
                    })
                    .collect();
                let blabels: Vec<String> = best.iter().map(|(iou, _)| format!("IoU {iou:.2}")).collect();
                rec.boxes2d(
                    &paths::proposals2d(&scene.name, &m.name),
                    &best.iter().map(|b| b.1).collect::<Vec<_>>(),
                    &blabels,
                    colors::CORRECT,
                )?;
            }
        }
        if let Some(k) = detection_method {
            detection_proposals.push(std::mem::take(&mut sets[k].per_frame));
        }
        rec.reset_time();
        for w in &warnings {
            rec.warning(&format!("{}: {w}", scene.name))?;
        }
        summaries.push(SceneSummary {
            name: scene.name.clone(),
            frames: scene.frames.len(),
            registered_frames: registered.len(),
            objects: scene.ground_truth.as_ref().map_or(0, |g| g.objects.len()),
            fused_points: fused.len(),
            planes: sets.iter().map(|s| s.planes.len()).max().unwrap_or(0),
            proposals3d: methods.iter().zip(&sets).map(|(m, s)| (m.name.clone(), s.proposals3d.len())).collect(),
            scale,
            loader_notes,
            warnings,
        });
    }
    timings.insert("poses".into(), t_poses);
    timings.insert("fusion".into(), t_fusion);
    for (m, t) in t_props {
        timings.insert(format!("proposals_{m}"), t);
    }

    // 4. Detection.
    let detection = match (&file.detection, detection_method) {
        (Some(section), Some(_)) => {
            let t = Instant::now();
            if n_datasets > 1 {
                anyhow::bail!("[detection] works on one dataset; this experiment has {n_datasets} ([[dataset]])");
            }
            let builtin = match file.dataset.0.first() {
                Some(DatasetSection::Builtin { preset, set, .. }) => Some((*preset, file.experiment.seed, *set)),
                _ => None,
            };
            let scratch = dir.file("scratch");
            let input = crate::detection::DetectionInput {
                scenes: &scenes,
                proposals: &detection_proposals,
                min_visible_fraction: file.evaluation.min_visible_fraction,
                builtin,
                scratch: scratch.clone(),
                quiet: opts.quiet,
                // A few test frames per scene, spread evenly, are shown in the recording.
                shown_frames: scenes
                    .iter()
                    .map(|sc| {
                        let tests: Vec<usize> =
                            (0..sc.frames.len()).step_by(section.test_frame_step as usize).collect();
                        logged_frames(tests.len(), file.recording.max_frames_logged as usize)
                            .into_iter()
                            .map(|k| tests[k])
                            .collect()
                    })
                    .collect(),
            };
            let result = crate::detection::run_detection(
                registry,
                section,
                &input,
                stage_seed(file.experiment.seed, "detection", 0),
                |name, set| {
                    let _ = log_training_patches(&rec, name, set);
                },
                |name, fold, replicate, log| {
                    // Loss and accuracy curves per baseline, fold and replicate (after the
                    // first), over the `step` timeline.
                    for (what, pick) in [("loss", 1), ("accuracy", 2)] {
                        let series = match replicate {
                            0 => format!("{name}_fold{}", fold + 1),
                            r => format!("{name}_fold{}_rep{r}", fold + 1),
                        };
                        let path = paths::plot(&format!("training_{what}"), &series);
                        for t in log {
                            let v = if pick == 1 { t.1 } else { t.2 };
                            let _ = rec.scalar(&path, timeline::STEP, t.0 as i64, v as f64);
                        }
                        if !log.is_empty() {
                            let _ = rec.series_name(&path, &series);
                        }
                    }
                },
                |shown| {
                    let _ = log_detections(&rec, &scenes[shown.scene], shown, file.evaluation.min_visible_fraction);
                },
            );
            crate::detection::clean_scratch(&scratch);
            let _ = std::fs::remove_dir(&scratch);
            timings.insert("detection".into(), t.elapsed().as_secs_f64());
            Some(result?)
        }
        _ => None,
    };

    // 5. Results.
    let mut proposals = BTreeMap::new();
    for (k, acc) in accs.iter().enumerate() {
        let name = result_name(k / n_datasets, k % n_datasets);
        let report = acc.report();
        for (iou, r) in &report.recall_vs_iou {
            rec.scalar(&paths::plot(RECALL_PLOT, &name), timeline::IOU_PERCENT, (iou * 100.0).round() as i64, *r)?;
        }
        rec.series_name(&paths::plot(RECALL_PLOT, &name), &name)?;
        proposals.insert(name, report);
    }
    let png = dir.file(&format!("{RECALL_PLOT}.png"));
    plot::recall_vs_iou(
        &png,
        &proposals.iter().map(|(k, v)| (k.clone(), v.recall_vs_iou.clone())).collect::<Vec<_>>(),
    )?;
    rec.png(&paths::figure(RECALL_PLOT), &png)?;
    timings.insert("total".into(), started.elapsed().as_secs_f64());
    let results = Results {
        schema_version: RESULTS_SCHEMA_VERSION,
        experiment: name.clone(),
        description: file.experiment.description.clone(),
        seed: file.experiment.seed,
        dataset: serde_json::to_value(&file.dataset)?,
        scenes: summaries,
        proposals,
        detection,
        timings_secs: timings,
    };
    let json = serde_json::to_value(&results)?;
    write_file(&dir.file("gt_matches.csv"), matches_csv.as_bytes())?;
    write_file(&dir.file("results.json"), serde_json::to_string_pretty(&json)?.as_bytes())?;
    let md = results_markdown(&results);
    write_file(&dir.file("results.md"), md.as_bytes())?;
    rec.markdown(paths::SUMMARY, &md)?;
    rec.flush()?;
    drop(rec);
    let dir = dir.finish()?;
    Ok(RunOutput { dir, results: json })
}

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |v| format!("{:.1}", 100.0 * v))
}

/// Whether a baseline's classes are the five categories of Washington RGB-D Scenes.
fn washington_baseline(b: &crate::detection::BaselineResult) -> bool {
    let Some(counts) = b.training_counts.first() else { return false };
    let mut names: Vec<&str> =
        counts.per_class.iter().map(|c| c.name.as_str()).filter(|n| *n != "background").collect();
    names.sort_unstable();
    let mut want: Vec<&str> = countertop_synth::washington::CATEGORIES.iter().map(|(n, _)| *n).collect();
    want.sort_unstable();
    names == want
}

/// The header of an AP table: `| baseline |`, a column per class, then `extra` columns.
fn ap_table_header(title: &str, classes: &[&str], extra: &[&str]) -> String {
    let mut s = format!("\n## {title}\n\n| baseline |");
    for n in classes.iter().chain(extra) {
        s += &format!(" {n} |");
    }
    s += "\n|---|";
    s += &"---|".repeat(classes.len() + extra.len());
    s + "\n"
}

/// Our row of an AP table: a baseline's AP per class (`classes` as named in its results), the
/// background's, the mAP, then `extra` cells.
fn ap_row(name: &str, b: &crate::detection::BaselineResult, classes: &[&str], extra: &[String]) -> String {
    let mut s = format!("| {name} (ours) |");
    for class in classes.iter().copied().chain(["background"]) {
        s += &format!(" {} |", pct(b.ap.get(class).copied()));
    }
    match (b.map, b.map_sd) {
        (Some(m), Some(sd)) => s += &format!(" {:.1} ± {:.1} |", 100.0 * m, 100.0 * sd),
        _ => s += &format!(" {} |", pct(b.map)),
    }
    for e in extra {
        s += &format!(" {e} |");
    }
    s + "\n"
}

/// The paper's row of a table: its values, then `tail` (the rest of the row's cells).
fn paper_row(name: &str, values: &[f64], tail: &str) -> String {
    let mut s = format!("| {name} (paper) |");
    for v in values {
        s += &format!(" {v:.1} |");
    }
    s + tail + "\n"
}

/// The paper's Table 4 (GMU Kitchens) beside ours.
fn table4_markdown(det: &BTreeMap<String, crate::detection::BaselineResult>) -> String {
    let mut s = ap_table_header(
        "Average precision, % (the paper's Table 4)",
        &paper::SHORT_NAMES,
        &["background", "mAP", "classifier", "frames scored"],
    );
    for (name, b) in det {
        s += &ap_row(name, b, &BIGBIRD_OBJECTS, &[b.classifier.clone(), b.test_frames.to_string()]);
        if let Some(row) = paper::table4_row(name) {
            s += &paper_row(name, row, " | |");
        }
    }
    s += "\nmAP is the mean over the objects and the background class, as the paper computes it.\n";
    s + &replicates_note(det)
}

/// For baselines run with several replicates: what the `±` means, and each replicate's mAP.
fn replicates_note(det: &BTreeMap<String, crate::detection::BaselineResult>) -> String {
    let mut s = String::new();
    for (name, b) in det.iter().filter(|(_, b)| !b.replicates.is_empty()) {
        if s.is_empty() {
            s += "\nWith replicates, the AP per class and the mAP are means over classifiers trained with \
                  different seeds on the same training sets, `±` the sample standard deviation of the mAP:\n\n";
        }
        let maps: Vec<String> = b.replicates.iter().map(|r| pct(r.map)).collect();
        s += &format!("- {name}: {} replicates, mAP {}\n", b.replicates.len(), maps.join(", "));
    }
    s
}

/// The paper's Table 5 (Washington RGB-D Scenes, Turntable) beside ours.
fn table5_markdown(det: &BTreeMap<String, crate::detection::BaselineResult>) -> String {
    let mut s = ap_table_header(
        "Average precision, % (the paper's Table 5: Washington RGB-D Scenes)",
        &paper::WASHINGTON_SHORT_NAMES,
        &["background", "mAP", "classifier", "training images", "frames scored"],
    );
    let categories: Vec<&str> = countertop_synth::washington::CATEGORIES.iter().map(|(c, _)| *c).collect();
    for (name, b) in det {
        let images: usize = b.training_counts.iter().map(|c| c.total).sum();
        s += &ap_row(name, b, &categories, &[b.classifier.clone(), images.to_string(), b.test_frames.to_string()]);
        if let Some(row) = paper::table5_row(name) {
            s += &paper_row(name, row, &format!(" AlexNet | {} | |", paper::TABLE5_TRAINING_IMAGES));
        }
    }
    s += "\nmAP is the mean over the five categories and the background class, as the paper computes it \
          (its 62.6 is the mean of its six values). The paper scores single-view proposals on WRGB-D Scenes.\n";
    for (name, b) in det {
        for c in &b.training_counts {
            if !c.views.is_empty() {
                let views: Vec<String> =
                    c.views.iter().map(|v| format!("{} {} of {}", v.name, v.used, v.found)).collect();
                s += &format!("\n- {name}: turntable views used: {}.", views.join(", "));
            }
            for note in &c.notes {
                s += &format!("\n- {name}: {note}.");
            }
        }
    }
    s + "\n" + &replicates_note(det)
}

fn results_markdown(r: &Results) -> String {
    let show = |d: &serde_json::Value| {
        d.as_object()
            .map(|o| {
                o.iter().filter(|(_, v)| !v.is_null()).map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(", ")
            })
            .unwrap_or_default()
    };
    let dataset = match r.dataset.as_array() {
        Some(many) => many.iter().map(|d| format!("({})", show(d))).collect::<Vec<_>>().join("; "),
        None => show(&r.dataset),
    };
    let mut s = format!("# {}\n\n{}\n\nSeed {}. Dataset: {dataset}.\n\n", r.experiment, r.description, r.seed);
    s += "## Scenes (the paper's Table 1)\n\n| scene | objects | frames | registered | 3D points | planes | 3D proposals |\n|---|---|---|---|---|---|---|\n";
    for sc in &r.scenes {
        s += &format!(
            "| {} | {} | {} | {} | {} | {} | {} |\n",
            sc.name,
            sc.objects,
            sc.frames,
            sc.registered_frames,
            sc.fused_points,
            sc.planes,
            sc.proposals3d.iter().map(|(m, n)| format!("{m}: {n}")).collect::<Vec<_>>().join(", ")
        );
    }
    s += "\n## Proposal recall at IoU 0.5, % (the paper's Table 2)\n\n| method |";
    for n in paper::SHORT_NAMES {
        s += &format!(" {n} |");
    }
    s += " avg | w/o coca cola | proposals/frame |\n|---|";
    s += &"---|".repeat(14);
    s += "\n";
    for (method, rep) in &r.proposals {
        s += &format!("| {method} (ours) |");
        for name in BIGBIRD_OBJECTS {
            s += &format!(" {} |", pct(rep.recall_at_05.get(name).copied()));
        }
        s += &format!(
            " {} | {} | {:.0} |\n",
            pct(rep.recall_at_05.get("avg").copied()),
            pct(rep.recall_at_05.get("avg_without_transparent").copied()),
            rep.proposals_per_frame
        );
        if let Some(row) = paper::table2_row(method) {
            s += &format!("| {method} (paper) |");
            for v in row {
                s += &format!(" {v:.1} |");
            }
            s += " ~3000 |\n";
        }
    }
    s += "\n– : no ground-truth box of that object in these scenes.\n\n";
    s += "## Recall / proposals per frame (the paper's Table 3)\n\n| method | recall at IoU 0.5, % | proposals per frame |\n|---|---|---|\n";
    for (method, rep) in &r.proposals {
        s += &format!(
            "| {method} (ours) | {} | {:.0} |\n",
            pct(rep.recall_at_05.get("avg").copied()),
            rep.proposals_per_frame
        );
    }
    s +=
        "| single_view on WRGB-D Scenes (paper) | 89.3 | 17 |\n| single_view on the kitchens (paper) | 62.4 | 2989 |\n";
    // Detection on the five Washington categories: the paper's Table 5, else its Table 4.
    if let Some(det) = r.detection.as_ref().filter(|d| !d.is_empty()) {
        s += &if det.values().all(washington_baseline) { table5_markdown(det) } else { table4_markdown(det) };
    }
    s += "\n## Timings (s)\n\n";
    for (k, v) in &r.timings_secs {
        s += &format!("- {k}: {v:.2}\n");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::config::ExperimentFile;

    fn load_scenes(f: &crate::config::ExperimentFile, quiet: bool) -> Result<(Vec<Scene>, Vec<LoadNotes>)> {
        load_dataset(&f.dataset.0[0], f.experiment.seed, quiet)
    }

    fn experiment(dir: &Path, dataset: &str) -> std::result::Result<ExperimentFile, LoadError> {
        let p = dir.join("e.toml");
        let text = format!(
            "[experiment]\nname = \"t\"\n[dataset]\n{dataset}\n[planes]\nkind = \"ransac\"\n[clusterer]\nkind = \"euclidean\"\n[proposals]\nkind = \"single_view\"\n"
        );
        std::fs::write(&p, text).unwrap();
        load_experiment(&p, &[]).map(|(f, _)| f)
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
    fn tum_redwood_and_bigbird_kinds_load_their_scenes() {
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

        // BigBird: one scene per object, boxes from the masks.
        for obj in ["red_bull", "pringles_bbq"] {
            let d = root.join("BigBird").join(obj);
            std::fs::create_dir_all(d.join("masks")).unwrap();
            for a in [0, 3] {
                image::RgbImage::new(32, 24).save(d.join(format!("NP1_{a}.jpg"))).unwrap();
                std::fs::write(d.join(format!("masks/NP1_{a}_mask.pbm")), "P1\n2 2\n0 1\n0 0\n").unwrap();
            }
        }
        let bb = format!("kind = \"bigbird\"\npath = {:?}", root.display().to_string());
        let f = experiment(root, &format!("{bb}\nobjects = [\"red_bull\"]")).unwrap();
        let (scenes, _) = load_scenes(&f, true).unwrap();
        assert_eq!(scenes.len(), 1);
        assert_eq!(scenes[0].frames.len(), 2);
        let gt = scenes[0].ground_truth.as_ref().unwrap();
        // The 2x2 mask's one object pixel is (1, 0); the mask is scaled to the 32x24 image.
        assert_eq!(gt.boxes_per_frame[0][0].bbox, countertop_core::Box2::new(16.0, 0.0, 32.0, 12.0));
        let f = experiment(root, &format!("{bb}\nobjects = [\"coke\"]")).unwrap();
        let e = format!("{:#}", load_scenes(&f, true).unwrap_err());
        assert!(e.contains("dataset.objects") && e.contains("coke"), "{e}");
        let f = experiment(root, &format!("{bb}\nmax_scenes = 5")).unwrap();
        assert_eq!(load_scenes(&f, true).unwrap().0.len(), 2);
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
            ("kind = \"bigbird\"\nobjects = [\"a\"]", "path"),
        ];
        for (dataset, what) in cases {
            let e = experiment(tmp.path(), dataset).unwrap_err().to_string();
            assert!(e.contains(what), "{dataset}: {e}");
        }
        let f = experiment(tmp.path(), "kind = \"tum_rgbd\"\npath = \"no/such/folder\"").unwrap();
        let e = format!("{:#}", load_scenes(&f, true).unwrap_err());
        assert!(e.contains("no/such/folder"), "{e}");
    }
}
