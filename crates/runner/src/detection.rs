//! The detection stage (the paper's section 5): classifiers trained under one of the four
//! regimes score the 2D proposals of the test frames; per-class NMS; average precision.
//!
//! ```toml
//! [detection]
//! proposals = "multi_view"          # which [[proposals]] method's boxes are scored
//! ap_method = "voc11"               # voc11 | area | coco101
//! test_frame_step = 5               # score every 5th frame of a test scene
//! max_proposals_per_frame = 300     # the best-ranked proposals of a frame
//!
//! [[detection.baseline]]
//! name = "cnn_scene_folds"
//! training = "scene_folds"          # turntable | turntable_background | scene_folds
//! folds = "paper"                   # the authors' three folds, or a number of folds
//! [detection.baseline.classifier]
//! kind = "alexnet"
//! ```
//!
//! Turntable data (the Turntable regimes): a folder of objects and one of background images,
//!
//! ```toml
//! [detection]
//! objects_path = "data/rgbd-dataset"      # one folder per class, named as the class
//! objects_layout = "washington_objects"   # bigbird (default) | washington_objects
//! backgrounds_path = "data/backgrounds"   # images without the objects (.png, .jpg), or NYU Depth
//!                                         # V2's nyu_depth_v2_labeled.mat (its kitchens; --features
//!                                         # countertop-datasets/hdf5)
//! ```
//!
//! `bigbird` is BigBird's `<object>/NP{c}_{angle}.jpg` with `masks/`; `washington_objects` the
//! Washington RGB-D Object dataset's `<category>/<category>_<instance>/..._crop.png` with
//! `..._maskcrop.png` (see [`countertop_detect::training`]). `bigbird_path = "..."` is the
//! older spelling of `objects_path` with `objects_layout = "bigbird"` and still works (not
//! both). For the built-in dataset, leave them out: the objects and backgrounds of the same
//! preset are generated into the run directory and removed once the classifiers are trained:
//! for the kitchens, the BigBird-layout turntables of the 11 products and background kitchens;
//! for the easy scenes (`set = "easy"`, the paper's Table 5), the five categories' instances in
//! the Washington RGB-D Object layout and table tops without them.

use anyhow::{Result, bail};
use countertop_core::{ClassSet, ObjectClass, Scene};
use countertop_detect::training::{SceneFoldParams, TurntableBackgroundParams, TurntableParams};
use countertop_detect::{ApMethod, ApReport, BackgroundScore, Detection, GtBox2};
use countertop_traits::Registry;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// `[detection]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectionSection {
    /// Name of the proposal method whose boxes are scored (default: the first `multi_view`,
    /// else the first method).
    #[serde(default)]
    pub proposals: Option<String>,
    /// How AP is computed: `voc11` (VOC2007 11-point), `area` (VOC2010+), `coco101`.
    #[serde(default = "d_ap")]
    pub ap_method: ApMethod,
    /// Per-class non-maximum suppression at this IoU (the paper: 0.3).
    #[serde(default = "d_nms")]
    pub nms_iou: f64,
    /// Context around a proposal, in pixels of a 227-pixel input (R-CNN: 16).
    #[serde(default = "d_context")]
    pub context_px: f64,
    /// Score every this many frames of a test scene (>= 1).
    #[serde(default = "d_one")]
    pub test_frame_step: u64,
    /// Score at most this many proposals of a frame, best-ranked first (>= 1).
    #[serde(default = "d_max_props")]
    pub max_proposals_per_frame: u64,
    /// BigBird-layout folder with one folder per object (Turntable regimes); the same as
    /// `objects_path` with `objects_layout = "bigbird"`.
    #[serde(default)]
    pub bigbird_path: Option<PathBuf>,
    /// Folder with one folder per object class, in the layout `objects_layout` names
    /// (Turntable regimes).
    #[serde(default)]
    pub objects_path: Option<PathBuf>,
    /// The layout of `objects_path`: `bigbird` (default) or `washington_objects`.
    #[serde(default)]
    pub objects_layout: Option<countertop_detect::ObjectsLayout>,
    /// Folder of background images without the objects (Turntable regimes).
    #[serde(default)]
    pub backgrounds_path: Option<PathBuf>,
    /// Built-in dataset: the preset of the generated turntables and backgrounds (default: the
    /// dataset's own; `tiny` makes a quick check quicker).
    #[serde(default)]
    pub turntable_preset: Option<countertop_synth::Preset>,
    /// `[[detection.baseline]]`: one per classifier and training regime.
    pub baseline: Vec<BaselineSection>,
}

fn d_ap() -> ApMethod {
    ApMethod::Voc11
}
fn d_nms() -> f64 {
    0.3
}
fn d_context() -> f64 {
    16.0
}
fn d_one() -> u64 {
    1
}
fn d_max_props() -> u64 {
    300
}

/// The training regimes of the paper's Table 4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Training {
    /// Turntable images of each object plus background patches.
    Turntable,
    /// Turntable objects pasted on background patches, plus the Turntable set.
    TurntableBackground,
    /// Proposals of the training scenes, labelled as R-CNN does.
    SceneFolds,
}

/// `folds`: `"paper"` (the authors' three folds over the nine kitchens) or a number of folds
/// (scene `i` of the run is tested in fold `i mod n`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Folds {
    /// A number of folds.
    Count(u64),
    /// `"paper"`.
    Named(String),
}

impl Default for Folds {
    fn default() -> Self {
        Folds::Named("paper".into())
    }
}

/// `[[detection.baseline]]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaselineSection {
    /// Name in results (`turntable`, `turntable_background`, `hmp_scene_folds`,
    /// `cnn_scene_folds` for the paper's rows).
    pub name: String,
    /// The training regime.
    pub training: Training,
    /// Scene Folds only: which folds.
    #[serde(default)]
    pub folds: Folds,
    /// Turntable settings (views, crops, background patches).
    #[serde(default)]
    pub turntable: TurntableParams,
    /// Turntable Background settings.
    #[serde(default)]
    pub turntable_background: TurntableBackgroundParams,
    /// Scene Folds settings (frame step, IoU thresholds, context).
    #[serde(default)]
    pub scene_folds: SceneFoldParams,
    /// Train and score the classifier this many times (>= 1) on the same training sets,
    /// each time with its own seed; results give the mean and the spread. The first
    /// replicate is what the baseline gives without replicates.
    #[serde(default = "d_one")]
    pub replicates: u64,
    /// The classifier: `kind` plus its parameters.
    pub classifier: toml::Value,
}

impl DetectionSection {
    /// Check the values and that every classifier table builds.
    pub fn validate(&self, registry: &Registry) -> Result<(), countertop_traits::ConfigError> {
        use countertop_traits::check;
        check::in_range("detection.nms_iou", self.nms_iou, 0.0, 1.0)?;
        check::in_range("detection.context_px", self.context_px, 0.0, 100.0)?;
        check::count("detection.test_frame_step", self.test_frame_step, 1, 1_000_000)?;
        check::count("detection.max_proposals_per_frame", self.max_proposals_per_frame, 1, 1_000_000)?;
        check::non_empty("detection.baseline", &self.baseline)?;
        self.objects().map(|_| ())?;
        for (i, b) in self.baseline.iter().enumerate() {
            if let Folds::Named(n) = &b.folds
                && n != "paper"
            {
                return Err(countertop_traits::ConfigError::Invalid {
                    field: format!("detection.baseline[{i}].folds"),
                    value: format!("\"{n}\""),
                    expected: "\"paper\" or a number of folds (>= 2)".into(),
                });
            }
            if let Folds::Count(n) = b.folds {
                check::count(&format!("detection.baseline[{i}].folds"), n, 2, 1000)?;
            }
            check::in_range(&format!("detection.baseline[{i}].replicates"), b.replicates as f64, 1.0, 1000.0)?;
            registry.classifiers.build(&format!("detection.baseline[{i}].classifier"), &b.classifier)?;
        }
        Ok(())
    }
}

impl DetectionSection {
    /// The configured turntable objects and backgrounds: `Some` when given, `None` when left
    /// to the built-in dataset; an error names the field that does not fit the others.
    pub fn objects(
        &self,
    ) -> Result<Option<(countertop_detect::TurntableObjects, PathBuf)>, countertop_traits::ConfigError> {
        use countertop_detect::{ObjectsLayout, TurntableObjects};
        use countertop_traits::ConfigError;
        let shown = |p: &Path| format!("\"{}\"", p.display());
        let objects = match (&self.bigbird_path, &self.objects_path, self.objects_layout) {
            (Some(_), Some(p), _) => {
                return Err(ConfigError::Invalid {
                    field: "detection.objects_path".into(),
                    value: shown(p),
                    expected: "either detection.objects_path or detection.bigbird_path (its older spelling for a \
                               BigBird folder), not both"
                        .into(),
                });
            }
            (Some(_), None, Some(layout)) if layout != ObjectsLayout::Bigbird => {
                return Err(ConfigError::Invalid {
                    field: "detection.objects_layout".into(),
                    value: format!("\"{}\"", layout.name()),
                    expected: "\"bigbird\" with detection.bigbird_path; give another layout's folder as \
                               detection.objects_path"
                        .into(),
                });
            }
            (None, None, Some(layout)) => {
                return Err(ConfigError::Invalid {
                    field: "detection.objects_layout".into(),
                    value: format!("\"{}\"", layout.name()),
                    expected: "to be set with detection.objects_path (the built-in dataset generates its objects \
                               in its own layout)"
                        .into(),
                });
            }
            (Some(p), None, _) => Some(TurntableObjects::bigbird(p)),
            (None, Some(p), layout) => Some(TurntableObjects { path: p.clone(), layout: layout.unwrap_or_default() }),
            (None, None, None) => None,
        };
        match (objects, &self.backgrounds_path) {
            (Some(o), Some(b)) => Ok(Some((o, b.clone()))),
            (None, None) => Ok(None),
            (Some(o), None) => Err(ConfigError::Missing {
                field: "detection.backgrounds_path".into(),
                expected: format!(
                    "a folder of background images without the objects, needed with the objects in {}",
                    o.path.display()
                ),
            }),
            (None, Some(_)) => Err(ConfigError::Missing {
                field: "detection.objects_path".into(),
                expected: "a folder with one folder per object class, needed with detection.backgrounds_path".into(),
            }),
        }
    }
}

/// One baseline's results. With several replicates, `ap`, `map` and `map_objects` are the
/// means over them (a class that has no AP in some replicate is left out of `ap`), `*_sd` their
/// sample standard deviations, and `report` the first replicate's.
#[derive(Debug, Clone, Serialize)]
pub struct BaselineResult {
    /// AP per object class (by name) and `background`, fractions in `[0, 1]`.
    pub ap: BTreeMap<String, f64>,
    /// The paper's mAP: the mean over the objects and the background.
    pub map: Option<f64>,
    /// The mean over the objects only.
    pub map_objects: Option<f64>,
    /// Sample standard deviation of `ap` over the replicates (with two or more).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub ap_sd: BTreeMap<String, f64>,
    /// Sample standard deviation of the replicates' `map` (with two or more).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub map_sd: Option<f64>,
    /// The classifier kind.
    pub classifier: String,
    /// The training regime.
    pub training: Training,
    /// Patches per class of each training set (one per fold for Scene Folds).
    pub training_counts: Vec<countertop_detect::training::TrainingCounts>,
    /// Frames scored (by each replicate).
    pub test_frames: usize,
    /// Seconds building the training sets (once per fold) and training the classifiers (every
    /// fold and replicate).
    pub train_seconds: f64,
    /// Seconds scoring test frames (all folds and replicates).
    pub test_seconds: f64,
    /// The full AP report (counts per class) of the first replicate.
    pub report: ApReport,
    /// Each replicate's results, when there are two or more.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub replicates: Vec<ReplicateResult>,
}

/// One replicate of a baseline: the classifier trained with its own seed on the same
/// training sets, and scored on the same frames.
#[derive(Debug, Clone, Serialize)]
pub struct ReplicateResult {
    /// Its number (`0..replicates`; see [`replicate_seed`]).
    pub replicate: usize,
    /// AP per class and `background`.
    pub ap: BTreeMap<String, f64>,
    /// mAP over the objects and the background.
    pub map: Option<f64>,
    /// mAP over the objects.
    pub map_objects: Option<f64>,
    /// Seconds training its classifiers (all folds; the training sets are the baseline's).
    pub train_seconds: f64,
    /// Seconds scoring.
    pub test_seconds: f64,
}

/// Mean and sample standard deviation (`None` with fewer than two values).
fn mean_sd(values: &[f64]) -> (f64, Option<f64>) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let sd = (values.len() > 1).then(|| (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt());
    (mean, sd)
}

impl BaselineResult {
    /// Combine the replicates (at least one) of a baseline; `report` is the first one's.
    pub fn from_replicates(
        classifier: String,
        training: Training,
        training_counts: Vec<countertop_detect::training::TrainingCounts>,
        test_frames: usize,
        sets_seconds: f64,
        report: ApReport,
        mut runs: Vec<ReplicateResult>,
    ) -> Self {
        let several = runs.len() > 1;
        let (mut ap, mut ap_sd) = (BTreeMap::new(), BTreeMap::new());
        if let Some(first) = runs.first() {
            for class in first.ap.keys() {
                let values: Vec<f64> = runs.iter().filter_map(|r| r.ap.get(class).copied()).collect();
                if values.len() == runs.len() {
                    let (m, sd) = mean_sd(&values);
                    ap.insert(class.clone(), m);
                    if let Some(sd) = sd {
                        ap_sd.insert(class.clone(), sd);
                    }
                }
            }
        }
        let of = |pick: fn(&ReplicateResult) -> Option<f64>| -> (Option<f64>, Option<f64>) {
            let values: Option<Vec<f64>> = runs.iter().map(pick).collect();
            match values {
                Some(v) if !v.is_empty() => {
                    let (m, sd) = mean_sd(&v);
                    (Some(m), sd)
                }
                _ => (None, None),
            }
        };
        let (map, map_sd) = of(|r| r.map);
        let (map_objects, _) = of(|r| r.map_objects);
        let train_seconds = sets_seconds + runs.iter().map(|r| r.train_seconds).sum::<f64>();
        let test_seconds = runs.iter().map(|r| r.test_seconds).sum();
        if !several {
            runs.clear();
        }
        BaselineResult {
            ap,
            map,
            map_objects,
            ap_sd,
            map_sd,
            classifier,
            training,
            training_counts,
            test_frames,
            train_seconds,
            test_seconds,
            report,
            replicates: runs,
        }
    }
}

/// The objects evaluated, as the classifiers' classes (`0..n`; `n` is background).
pub fn evaluated_classes(scene: &Scene) -> ClassSet {
    let mut set = ClassSet::default();
    for id in scene.classes.evaluated() {
        if let Some(c) = scene.classes.get(id) {
            set.add(ObjectClass { ..c.clone() });
        }
    }
    set
}

/// Which scenes (indices into the run's scenes, named `names`) each fold trains and tests on.
pub fn folds(names: &[String], spec: &Folds) -> Result<Vec<(Vec<usize>, Vec<usize>)>> {
    match spec {
        Folds::Count(n) => {
            let n = *n as usize;
            if names.len() < n {
                bail!("detection: {n} folds need at least {n} scenes, the run has {}", names.len());
            }
            Ok((0..n)
                .map(|f| {
                    let test: Vec<usize> = (0..names.len()).filter(|i| i % n == f).collect();
                    let train: Vec<usize> = (0..names.len()).filter(|i| i % n != f).collect();
                    (train, test)
                })
                .collect())
        }
        Folds::Named(_) => {
            let by_number: BTreeMap<u32, usize> = names
                .iter()
                .enumerate()
                .filter_map(|(i, s)| countertop_datasets::gmu::scene_number(s).map(|k| (k, i)))
                .collect();
            let mut out = Vec::new();
            for f in countertop_detect::paper_folds() {
                let pick = |ks: &[usize]| -> Result<Vec<usize>> {
                    ks.iter()
                        .map(|&k| {
                            by_number.get(&(k as u32)).copied().ok_or_else(|| {
                                anyhow::anyhow!(
                                    "detection: folds = \"paper\" needs the nine kitchens gmu_scene_001..009; scene {k} \
                                     is not in this run (scenes: {}); use folds = <number> instead",
                                    names.join(", ")
                                )
                            })
                        })
                        .collect()
                };
                out.push((pick(&f.train)?, pick(&f.test)?));
            }
            Ok(out)
        }
    }
}

/// One detection shard a shard process computes (see [`crate::shards`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Focus {
    /// Replicate `r` of fold `fold` of baseline `bi`.
    Training {
        /// Baseline.
        bi: usize,
        /// Fold.
        fold: usize,
        /// Replicate.
        r: usize,
    },
    /// The `k`-th test scene of fold `fold` of baseline `bi`.
    Scoring {
        /// Baseline.
        bi: usize,
        /// Fold.
        fold: usize,
        /// Test scene, by its place in the fold.
        k: usize,
    },
}

impl Focus {
    fn baseline(&self) -> usize {
        match *self {
            Focus::Training { bi, .. } | Focus::Scoring { bi, .. } => bi,
        }
    }
    fn fold(&self) -> usize {
        match *self {
            Focus::Training { fold, .. } | Focus::Scoring { fold, .. } => fold,
        }
    }
}

/// Each baseline's folds: `(training scenes, test scenes)` (indices into the run's scenes).
pub fn fold_plans(section: &DetectionSection, names: &[String]) -> Result<Vec<Vec<(Vec<usize>, Vec<usize>)>>> {
    section
        .baseline
        .iter()
        .map(|b| match b.training {
            Training::SceneFolds => folds(names, &b.folds),
            _ => Ok(vec![(Vec::new(), (0..names.len()).collect())]),
        })
        .collect()
}

/// Train and score every baseline: for each baseline and fold, its replicates' classifiers
/// (stage `detection_training`), then each test scene's scores (stage `detection_scoring`),
/// then its AP. With `focus`, only that shard (and what it needs, from the cache) and no AP.
#[allow(clippy::too_many_arguments)]
pub fn run_all(
    rc: &mut crate::stages::RunCtx,
    registry: &Registry,
    plan: &crate::plan::Plan,
    section: &DetectionSection,
    runs: &[crate::stages::scene::SceneRun],
    scratch: &Path,
    focus: Option<Focus>,
) -> Result<BTreeMap<String, BaselineResult>> {
    use crate::stages::{detection_scoring as scoring, detection_training as training};
    let Some(first) = runs.first() else { bail!("detection: the run has no scenes") };
    let classes = evaluated_classes(&first.scene);
    let names: Vec<String> = runs.iter().map(|r| r.scene.name.clone()).collect();
    let scenes: Vec<&Scene> = runs.iter().map(|r| &r.scene).collect();
    let data =
        training::DetectionData { runs, classes: &classes, scratch: scratch.to_path_buf(), cache: rc.cache.clone() };
    let seed = crate::stages::named_seed(plan.seed(), &["detection"]);
    let min_visible = plan.file.evaluation.min_visible_fraction;
    let max_logged = plan.file.recording.max_frames_logged as usize;
    let plans = fold_plans(section, &names)?;
    let mut out = BTreeMap::new();
    for (bi, b) in section.baseline.iter().enumerate() {
        if focus.is_some_and(|f| f.baseline() != bi) {
            continue;
        }
        let fold_plan = &plans[bi];
        let (mut infos, mut scored_all) = (Vec::new(), Vec::new());
        for (fold, pf) in fold_plan.iter().enumerate() {
            if focus.is_some_and(|f| f.fold() != fold) {
                continue;
            }
            let only = match focus {
                Some(Focus::Training { r, .. }) => Some(r),
                _ => None,
            };
            let mut trained = training::run_fold(rc, plan, registry, section, bi, fold, pf, &data, seed, only)?;
            if only.is_some() {
                return Ok(out);
            }
            let mut scored = Vec::new();
            for (k, &si) in pf.1.iter().enumerate() {
                if matches!(focus, Some(Focus::Scoring { k: want, .. }) if want != k) {
                    continue;
                }
                let r = &runs[si];
                let s = scoring::run(
                    rc,
                    registry,
                    section,
                    bi,
                    &mut trained,
                    &r.scene,
                    &r.detection_proposals,
                    &r.keys,
                    &classes,
                )?;
                if let Some(rec) = rc.rec() {
                    let step = section.test_frame_step;
                    scoring::log(rec, &b.name, &r.scene, &s.value, step, &classes, min_visible, max_logged)?;
                }
                scored.push(s.value);
            }
            infos.push(trained.iter().map(|t| t.value.info.clone()).collect::<Vec<_>>());
            scored_all.push(scored);
        }
        if focus.is_some() {
            return Ok(out);
        }
        let refs: Vec<Vec<&scoring::Scored>> = scored_all.iter().map(|f| f.iter().collect()).collect();
        let result = baseline_result(section, bi, &scenes, &classes, min_visible, fold_plan, &infos, &refs)?;
        let spread = result
            .map_sd
            .map_or_else(String::new, |sd| format!(" ± {:.1} over {} replicates", 100.0 * sd, b.replicates));
        rc.say(&format!(
            "detection baseline `{}`: mAP {:.1}%{spread} (training {:.0} s, scoring {:.0} s)",
            b.name,
            100.0 * result.map.unwrap_or(f64::NAN),
            result.train_seconds,
            result.test_seconds
        ));
        out.insert(b.name.clone(), result);
    }
    Ok(out)
}

/// A baseline's results from its classifiers' descriptions (per fold, per replicate) and its
/// test scenes' scores (per fold, per test scene, in the folds' order), as the paper computes
/// them: VOC AP per class and for the background over every scored frame of the run, frames
/// numbered across scenes.
#[allow(clippy::too_many_arguments)]
pub fn baseline_result(
    section: &DetectionSection,
    bi: usize,
    scenes: &[&Scene],
    classes: &ClassSet,
    min_visible_fraction: f64,
    plan: &[(Vec<usize>, Vec<usize>)],
    trained: &[Vec<crate::stages::detection_training::TrainedInfo>],
    scored: &[Vec<&crate::stages::detection_scoring::Scored>],
) -> Result<BaselineResult> {
    let b = &section.baseline[bi];
    let n = classes.len();
    // Every test frame of the run, numbered across scenes.
    let mut next = 0;
    let frame_ids: Vec<Vec<Option<usize>>> = scenes
        .iter()
        .map(|s| {
            (0..s.frames.len())
                .map(|fi| {
                    (fi as u64).is_multiple_of(section.test_frame_step).then(|| {
                        next += 1;
                        next - 1
                    })
                })
                .collect()
        })
        .collect();
    let mut gts: Vec<GtBox2> = Vec::new();
    for (si, s) in scenes.iter().enumerate() {
        for (fi, id) in frame_ids[si].iter().enumerate() {
            let Some(id) = id else { continue };
            for g in crate::stages::detection_scoring::frame_gt(s, fi, classes, min_visible_fraction) {
                gts.push(GtBox2 { frame: *id, ..g });
            }
        }
    }
    let replicates = b.replicates.max(1) as usize;
    let mut per_rep: Vec<(Vec<Detection>, Vec<BackgroundScore>)> = vec![Default::default(); replicates];
    let (mut train_s, mut test_s) = (vec![0.0; replicates], vec![0.0; replicates]);
    let mut sets_s = 0.0;
    let mut test_frames = 0;
    for (fold, (_, test)) in plan.iter().enumerate() {
        for (r, info) in trained[fold].iter().enumerate() {
            train_s[r] += info.train_seconds;
            sets_s += info.set_seconds;
        }
        for (k, &si) in test.iter().enumerate() {
            let sc = scored[fold][k];
            test_frames += sc.test_frames;
            let id = |fi: usize| frame_ids[si].get(fi).copied().flatten().unwrap_or(usize::MAX);
            for (r, (dets, bg)) in sc.replicates.iter().enumerate() {
                per_rep[r].0.extend(dets.iter().map(|d| Detection { frame: id(d.frame), ..*d }));
                per_rep[r].1.extend(bg.iter().map(|g| BackgroundScore { frame: id(g.frame), ..*g }));
                test_s[r] += sc.test_seconds.get(r).copied().unwrap_or(0.0);
            }
        }
    }
    let reports: Vec<ApReport> = per_rep
        .iter()
        .map(|(dets, background)| countertop_detect::evaluate(dets, &gts, Some(background), n, section.ap_method, 0.5))
        .collect();
    let runs: Vec<ReplicateResult> = reports
        .iter()
        .enumerate()
        .map(|(r, report)| ReplicateResult {
            replicate: r,
            ap: ap_by_name(report, classes),
            map: report.map,
            map_objects: report.map_objects,
            train_seconds: train_s[r],
            test_seconds: test_s[r],
        })
        .collect();
    let Some(report) = reports.into_iter().next() else {
        bail!("detection baseline `{}`: no replicate was run", b.name)
    };
    let kind = trained.first().and_then(|f| f.first()).map(|t| t.kind.clone()).unwrap_or_default();
    let counts = trained.iter().filter_map(|f| f.first().map(|t| t.counts.clone())).collect();
    Ok(BaselineResult::from_replicates(kind, b.training, counts, test_frames, sets_s, report, runs))
}

/// A report's AP per class, by class name, and `background`'s.
fn ap_by_name(report: &ApReport, classes: &ClassSet) -> BTreeMap<String, f64> {
    let mut ap = BTreeMap::new();
    for c in &report.classes {
        if let Some(v) = c.ap {
            ap.insert(classes.name(countertop_core::ClassId(c.class as u16)), v);
        }
    }
    if let Some(v) = report.background.as_ref().and_then(|b| b.ap) {
        ap.insert("background".to_string(), v);
    }
    ap
}

/// The seed replicate `r` of a fold trains with: the fold's own for the first (so one
/// replicate gives what a baseline without replicates gives), a mix of it and `r` after.
pub fn replicate_seed(fold_seed: u64, r: usize) -> u64 {
    if r == 0 { fold_seed } else { countertop_traits::mix_seeds(fold_seed, r as u64) }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    fn section(extra: &str) -> DetectionSection {
        toml::from_str(&format!(
            "{extra}\n[[baseline]]\nname = \"turntable\"\ntraining = \"turntable\"\n[baseline.classifier]\nkind = \"alexnet\"\n"
        ))
        .unwrap()
    }

    fn error(extra: &str) -> String {
        section(extra).validate(&crate::builtin_registry()).unwrap_err().to_string()
    }

    #[test]
    fn turntable_objects_config_is_checked_field_by_field() {
        use countertop_detect::{ObjectsLayout, TurntableObjects};
        let ok = section("objects_path = \"o\"\nobjects_layout = \"washington_objects\"\nbackgrounds_path = \"b\"");
        ok.validate(&crate::builtin_registry()).unwrap();
        assert_eq!(ok.objects().unwrap(), Some((TurntableObjects::washington("o"), PathBuf::from("b"))));
        // bigbird_path keeps working, and objects_path defaults to the BigBird layout.
        let old = section("bigbird_path = \"bb\"\nbackgrounds_path = \"b\"");
        assert_eq!(old.objects().unwrap().unwrap().0, TurntableObjects::bigbird("bb"));
        let plain = section("objects_path = \"o\"\nbackgrounds_path = \"b\"");
        assert_eq!(plain.objects().unwrap().unwrap().0.layout, ObjectsLayout::Bigbird);
        assert_eq!(section("").objects().unwrap(), None);
        let e = error("bigbird_path = \"bb\"\nobjects_path = \"o\"\nbackgrounds_path = \"b\"");
        assert!(e.contains("`detection.objects_path` = \"o\"") && e.contains("not both"), "{e}");
        let e = error("bigbird_path = \"bb\"\nobjects_layout = \"washington_objects\"\nbackgrounds_path = \"b\"");
        assert!(e.contains("`detection.objects_layout` = \"washington_objects\""), "{e}");
        let e = error("objects_layout = \"washington_objects\"");
        assert!(e.contains("`detection.objects_layout`") && e.contains("objects_path"), "{e}");
        let e = error("objects_path = \"o\"");
        assert!(e.contains("`detection.backgrounds_path` is missing"), "{e}");
        let e = error("backgrounds_path = \"b\"");
        assert!(e.contains("`detection.objects_path` is missing"), "{e}");
        // An unknown layout is refused when the section is read, naming the known ones.
        let e = toml::from_str::<DetectionSection>(
            "objects_layout = \"nyud\"\n[[baseline]]\nname = \"t\"\ntraining = \"turntable\"\nclassifier = {}\n",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("objects_layout") && e.contains("washington_objects"), "{e}");
    }
}
