//! Stage `detection_training` (per baseline, fold and replicate): the fold's training set
//! (built once per fold, for the replicates that need training) and one classifier fitted on it
//! with the replicate's seed. The classifier logs its training curve; the first replicate's
//! part also shows a few training patches per class.
//!
//! Artifact: `classifier/` (what the classifier's `save` writes: `model.safetensors` and
//! `classifier.json` for `alexnet`, `hmp_svm.safetensors` for `hmp_svm`) and `trained.json`
//! (its kind, the training set's counts, seconds). A classifier that cannot be saved is
//! trained in every run. AlexNet's checkpoints go to the stage's work folder in the cache, so
//! a training killed half way resumes from its last checkpoint.

use super::{Artifact, Done, RunCtx};
use crate::cache::{Key, toml_json};
use crate::detection::{BaselineSection, DetectionSection, Training, replicate_seed};
use crate::plan::Plan;
use anyhow::{Context as _, Result, bail};
use countertop_core::{ClassSet, Proposal2d, Scene};
use countertop_detect::training::TrainingCounts;
use countertop_detect::{TrainingSet, TurntableObjects};
use countertop_record::{Recorder, Scope, paths};
use countertop_traits::{Classifier, Context, Registry};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The stage's name.
pub const STAGE: &str = "detection_training";
/// Bump when what the stage makes from the same inputs changes.
pub const VERSION: u32 = 1;

/// A trained classifier: in memory when trained in this run, else in its cache entry.
pub struct Trained {
    /// The classifier, when it was trained (or loaded) in this process.
    pub classifier: Option<Box<dyn Classifier>>,
    /// Where its saved state is (`<entry>/classifier`), when it came from the cache.
    pub saved_in: Option<PathBuf>,
    /// What `trained.json` holds.
    pub info: TrainedInfo,
}

/// A trained classifier's description.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainedInfo {
    /// The classifier's kind.
    pub kind: String,
    /// The training set's counts.
    pub counts: TrainingCounts,
    /// Seconds fitting the classifier.
    pub train_seconds: f64,
    /// Seconds building the training set (the fold's first replicate trained in a run pays it).
    pub set_seconds: f64,
}

impl Trained {
    /// The classifier, loading it from its saved state if it is not in memory.
    pub fn classifier(
        &mut self,
        registry: &Registry,
        field: &str,
        table: &toml::Value,
        classes: &ClassSet,
    ) -> Result<&dyn Classifier> {
        if self.classifier.is_none() {
            let dir =
                self.saved_in.clone().ok_or_else(|| anyhow::anyhow!("{field}: a trained classifier is missing"))?;
            let mut built = registry.classifiers.build(field, table)?;
            built
                .plugin
                .load(classes, &dir)
                .with_context(|| format!("{field}: loading the classifier from {}", dir.display()))?;
            self.classifier = Some(built.plugin);
        }
        self.classifier.as_deref().ok_or_else(|| anyhow::anyhow!("{field}: no classifier"))
    }
}

impl Artifact for Trained {
    fn save(&self, dir: &Path) -> Result<()> {
        let c = self.classifier.as_ref().ok_or_else(|| anyhow::anyhow!("no classifier to save"))?;
        let cdir = dir.join("classifier");
        std::fs::create_dir_all(&cdir)?;
        c.save(&cdir)?;
        crate::artifact::write_json(&dir.join("trained.json"), &self.info)
    }
    fn load(dir: &Path) -> Result<Self> {
        Ok(Self {
            classifier: None,
            saved_in: Some(dir.join("classifier")),
            info: crate::artifact::read_json(&dir.join("trained.json"))?,
        })
    }
}

/// Where a baseline's training data comes from.
pub struct DetectionData<'a> {
    /// The run's scenes (with poses), their detection method's proposals and their keys.
    pub runs: &'a [crate::stages::scene::SceneRun],
    /// The evaluated classes (the classifiers' classes).
    pub classes: &'a ClassSet,
    /// Scratch space of the run (generated turntables go there without a cache).
    pub scratch: PathBuf,
    /// The stage cache, where generated turntables are kept once for every run and shard.
    pub cache: Option<crate::cache::Cache>,
}

fn layout_named(s: &str) -> Result<countertop_detect::ObjectsLayout> {
    use countertop_detect::ObjectsLayout;
    Ok(match s {
        "bigbird" => ObjectsLayout::Bigbird,
        "washington_objects" => ObjectsLayout::WashingtonObjects,
        other => bail!("the dataset's turntables have an unknown layout {other:?}"),
    })
}

fn turntable_preset(section: &DetectionSection) -> Option<String> {
    section.turntable_preset.map(|p| format!("{p:?}").to_lowercase())
}

/// What identifies the Turntable regimes' data for the cache.
fn turntable_identity(plan: &Plan, section: &DetectionSection) -> Result<serde_json::Value> {
    if let Some((objects, backgrounds)) = section.objects()? {
        let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf()).display().to_string();
        return Ok(serde_json::json!({
            "objects": abs(&objects.path), "layout": objects.layout.name(), "backgrounds": abs(&backgrounds),
        }));
    }
    let ctx = Context::new(plan.seed());
    let key = plan.datasets[0].source.turntables_key(turntable_preset(section).as_deref(), &ctx);
    Ok(serde_json::json!({ "builtin": key }))
}

/// Turntable objects and background folder: the configured ones, or the dataset's own
/// (generated for the built-in data: once into the stage cache, shared by every run and shard
/// that needs the same ones; without a cache, into the run's scratch space).
fn turntable_data(
    plan: &Plan,
    section: &DetectionSection,
    data: &DetectionData<'_>,
) -> Result<(TurntableObjects, PathBuf)> {
    if let Some(configured) = section.objects()? {
        return Ok(configured);
    }
    let ctx = Context::new(plan.seed());
    let source = &plan.datasets[0].source;
    let preset = turntable_preset(section);
    let mut made = None;
    let dir = match (&data.cache, source.turntables_key(preset.as_deref(), &ctx)) {
        (Some(cache), Some(id)) => {
            // One process generates them (the key's lock), into the cache's work folder of
            // the key; `.complete` is written last, so a generation cut off is done again.
            let key = Key::of("turntables", 1, &serde_json::json!({ "turntables": id }));
            let _lock = cache.lock(&key)?;
            let shared = cache.work_dir(&key);
            let dir = shared.join("turntables");
            if !shared.join(".complete").is_file() {
                if shared.exists() {
                    std::fs::remove_dir_all(&shared)
                        .with_context(|| format!("{}: cannot clear a cut-off generation", shared.display()))?;
                }
                std::fs::create_dir_all(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
                made = Some(source.turntables(preset.as_deref(), &dir, &ctx)?);
                std::fs::write(shared.join(".complete"), id.as_bytes())
                    .with_context(|| format!("{}: cannot write", shared.join(".complete").display()))?;
            }
            dir
        }
        _ => data.scratch.join("turntables"),
    };
    // Generated just now, or there already (the source then only names its folders).
    let made = match made {
        Some(m) => m,
        None => source.turntables(preset.as_deref(), &dir, &ctx)?,
    };
    match made {
        Some(t) => Ok((TurntableObjects { path: t.objects, layout: layout_named(&t.layout)? }, t.backgrounds)),
        None => bail!(
            "detection: the Turntable regimes need detection.objects_path (one folder per class; \
             objects_layout = \"bigbird\" or \"washington_objects\") and detection.backgrounds_path \
             (background images), or the built-in dataset"
        ),
    }
}

/// A baseline's fold: the scenes it trains on (empty for the Turntable regimes) and tests on.
pub type Fold = (Vec<usize>, Vec<usize>);

/// The key of replicate `r` of fold `fold` of baseline `bi`; `scenes` gives each scene of the
/// run its name, its dataset key and its detection proposals' key.
#[allow(clippy::too_many_arguments)]
pub fn key(
    plan: &Plan,
    registry: &Registry,
    section: &DetectionSection,
    bi: usize,
    fold: usize,
    plan_fold: &Fold,
    r: usize,
    scenes: &[(String, Key, Key)],
    classes: &ClassSet,
    seed: u64,
) -> Result<Key> {
    let b = &section.baseline[bi];
    let field = format!("detection.baseline[{bi}].classifier");
    let classifier = registry.classifiers.build(&field, &b.classifier)?.resolved;
    let regime = match b.training {
        Training::Turntable => serde_json::to_value(&b.turntable)?,
        Training::TurntableBackground => serde_json::to_value(&b.turntable_background)?,
        Training::SceneFolds => serde_json::to_value(&b.scene_folds)?,
    };
    let source = match b.training {
        Training::SceneFolds => serde_json::json!(plan_fold.0.iter().map(|&i| &scenes[i]).collect::<Vec<_>>()),
        _ => turntable_identity(plan, section)?,
    };
    let classes: Vec<_> = classes.classes.iter().map(|c| (&c.name, c.evaluated, c.transparent)).collect();
    Ok(Key::of(
        STAGE,
        VERSION,
        &serde_json::json!({
            "baseline": b.name,
            "training": b.training,
            "regime": regime,
            "classifier": toml_json(&toml::Value::Table(classifier)),
            "fold": fold,
            "seed": replicate_seed(fold_seed(seed, &b.name, fold), r),
            "data": source,
            "classes": classes,
        }),
    ))
}

/// The seed of fold `fold` of the baseline named `baseline` (see [`replicate_seed`] for its
/// replicates): from the detection seed, the baseline's name and the fold's number, not the
/// baseline's place in the file, so that a baseline gives the same AP alone or beside others.
pub fn fold_seed(seed: u64, baseline: &str, fold: usize) -> u64 {
    super::named_seed(seed, &[baseline, &format!("fold{}", fold + 1)])
}

/// Build fold `fold`'s training set of baseline `b`.
fn build_set(
    plan: &Plan,
    section: &DetectionSection,
    b: &BaselineSection,
    train: &[usize],
    data: &DetectionData<'_>,
    fold_seed: u64,
) -> Result<TrainingSet> {
    Ok(match b.training {
        Training::Turntable => {
            let (objects, bg) = turntable_data(plan, section, data)?;
            countertop_detect::turntable_from(&objects, data.classes, &bg, &b.turntable, fold_seed)?
        }
        Training::TurntableBackground => {
            let (objects, bg) = turntable_data(plan, section, data)?;
            countertop_detect::turntable_background_from(
                &objects,
                data.classes,
                &bg,
                &b.turntable_background,
                fold_seed,
            )?
        }
        Training::SceneFolds => {
            let scenes: Vec<(&Scene, &[Vec<Proposal2d>])> =
                train.iter().map(|&i| (&data.runs[i].scene, data.runs[i].detection_proposals.as_slice())).collect();
            countertop_detect::scene_folds(&scenes, data.classes, &b.scene_folds, fold_seed)?
        }
    })
}

/// A few training patches per class into `rec`, under `training/<baseline>/<class>`.
fn log_training_patches(rec: &Recorder, baseline: &str, set: &TrainingSet) -> Result<()> {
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

/// The series name of a classifier's curves.
pub fn series(baseline: &str, fold: usize, r: usize) -> String {
    match r {
        0 => format!("{baseline}_fold{}", fold + 1),
        r => format!("{baseline}_fold{}_rep{r}", fold + 1),
    }
}

/// Train (or load) every replicate of fold `fold` of baseline `bi` (`only`: that replicate).
#[allow(clippy::too_many_arguments)]
pub fn run_fold(
    rc: &mut RunCtx,
    plan: &Plan,
    registry: &Registry,
    section: &DetectionSection,
    bi: usize,
    fold: usize,
    plan_fold: &Fold,
    data: &DetectionData<'_>,
    seed: u64,
    only: Option<usize>,
) -> Result<Vec<Done<Trained>>> {
    let b = &section.baseline[bi];
    let field = format!("detection.baseline[{bi}].classifier");
    let replicates = b.replicates.max(1) as usize;
    let fold_seed = fold_seed(seed, &b.name, fold);
    let cacheable = registry.classifiers.build(&field, &b.classifier)?.plugin.can_save();
    let mut set: Option<(TrainingSet, f64)> = None;
    let mut out = Vec::with_capacity(replicates);
    for r in 0..replicates {
        if only.is_some_and(|o| o != r) {
            continue;
        }
        let what = match replicates {
            1 => format!("detection baseline `{}` (fold {})", b.name, fold + 1),
            _ => format!("detection baseline `{}` (fold {}, replicate {r})", b.name, fold + 1),
        };
        let scenes: Vec<(String, Key, Key)> =
            data.runs.iter().map(|r| (r.scene.name.clone(), r.keys.0.clone(), r.keys.1.clone())).collect();
        let key = key(plan, registry, section, bi, fold, plan_fold, r, &scenes, data.classes, seed)?;
        let shard = format!("{}/fold{}/rep{r}", b.name, fold + 1);
        let done = rc.stage(STAGE, &shard, &key, Scope::series(&series(&b.name, fold, r)), cacheable, |io| {
            let mut set_seconds = 0.0;
            if set.is_none() {
                let t = Instant::now();
                let s = build_set(plan, section, b, &plan_fold.0, data, fold_seed)
                    .with_context(|| format!("{what}: building the training set"))?;
                set_seconds = t.elapsed().as_secs_f64();
                set = Some((s, set_seconds));
            }
            let Some((s, _)) = &set else { bail!("{what}: no training set") };
            if r == 0 {
                log_training_patches(io.rec, &b.name, s)?;
            }
            let t = Instant::now();
            let mut built = registry.classifiers.build(&field, &b.classifier)?;
            let mut ctx = Context::new(replicate_seed(fold_seed, r)).with_sink(io.sink);
            if let Some(w) = io.work_dir {
                ctx = ctx.with_work_dir(w);
            }
            let kind = built.plugin.name().to_string();
            built.plugin.fit(data.classes, &s.patches, &ctx).with_context(|| format!("{what}: training `{kind}`"))?;
            Ok(Trained {
                classifier: Some(built.plugin),
                saved_in: None,
                info: TrainedInfo {
                    kind,
                    counts: s.counts.clone(),
                    train_seconds: t.elapsed().as_secs_f64(),
                    set_seconds,
                },
            })
        })?;
        out.push(done);
    }
    Ok(out)
}
