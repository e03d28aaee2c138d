//! Stage `proposal_training` (per learned proposal method and fold): the generator trained on
//! the fold's training scenes (their frames and ground-truth boxes), for the proposals of its
//! test scenes. A method is learned when its plugin says so (`bing`); its `folds` (in the
//! method's table: `"paper"`, the authors' three folds over the nine kitchens, or a number)
//! say which scenes train which model, as for the Scene Folds detection baselines: each test
//! scene is proposed on by the model that did not see it.
//!
//! Artifact: `model/` (what the plugin's `train` writes, `bing.json` for `bing`) and
//! `trained.json` (the fold, its training scenes, the plugin's counts, seconds).

use super::{Artifact, Done, RunCtx, dataset, named_seed};
use crate::cache::{Key, toml_json};
use crate::plan::{Method, Plan};
use anyhow::{Context as _, Result};
use countertop_record::Scope;
use countertop_traits::{Context, ProposalGenerator};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

/// The stage's name.
pub const STAGE: &str = "proposal_training";
/// Bump when what the stage makes from the same inputs changes.
pub const VERSION: u32 = 1;

/// A trained model: its files and what `trained.json` says.
pub struct TrainedModel {
    /// The model folder's files (name, bytes).
    pub files: Vec<(String, Vec<u8>)>,
    /// `trained.json`.
    pub info: TrainedInfo,
}

/// What `trained.json` holds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainedInfo {
    /// The method.
    pub method: String,
    /// The fold (0-based).
    pub fold: usize,
    /// Its training scenes.
    pub training_scenes: Vec<String>,
    /// Its test scenes.
    pub test_scenes: Vec<String>,
    /// The plugin's counts (images, boxes...).
    pub counts: serde_json::Value,
    /// Seconds training.
    pub train_seconds: f64,
}

impl Artifact for TrainedModel {
    fn save(&self, dir: &Path) -> Result<()> {
        let m = dir.join("model");
        std::fs::create_dir_all(&m)?;
        for (name, bytes) in &self.files {
            std::fs::write(m.join(name), bytes)?;
        }
        std::fs::write(dir.join("trained.json"), serde_json::to_string_pretty(&self.info)?)?;
        Ok(())
    }

    fn load(dir: &Path) -> Result<Self> {
        let info_path = dir.join("trained.json");
        let info: TrainedInfo = serde_json::from_slice(&std::fs::read(&info_path)?)
            .with_context(|| format!("{}: not a trained proposal model's record", info_path.display()))?;
        Ok(Self { files: read_files(&dir.join("model"))?, info })
    }
}

fn read_files(dir: &Path) -> Result<Vec<(String, Vec<u8>)>> {
    let mut files = Vec::new();
    for e in std::fs::read_dir(dir).with_context(|| format!("{}: cannot list", dir.display()))? {
        let e = e?;
        if e.file_type()?.is_file() {
            files.push((e.file_name().to_string_lossy().into_owned(), std::fs::read(e.path())?));
        }
    }
    files.sort();
    Ok(files)
}

/// The folds of a learned method: per fold, (training scene indices, test scene indices).
pub fn folds(plan: &Plan, method: &Method) -> Result<Vec<(Vec<usize>, Vec<usize>)>> {
    let Some(spec) = &method.folds else { anyhow::bail!("proposal method `{}` is not learned", method.name) };
    let names: Vec<String> = plan.scenes.iter().map(|s| s.name.clone()).collect();
    crate::detection::folds(&names, spec).with_context(|| format!("proposal method `{}`: its folds", method.name))
}

/// The fold scene `si` is tested in.
pub fn fold_of(plan: &Plan, method: &Method, si: usize) -> Result<usize> {
    folds(plan, method)?.iter().position(|(_, test)| test.contains(&si)).ok_or_else(|| {
        anyhow::anyhow!(
            "proposal method `{}`: scene {} is in no fold's test scenes (its folds: {:?})",
            method.name,
            plan.scenes[si].name,
            method.folds
        )
    })
}

/// The key of method `mi`'s model for `fold`, from its training scenes' dataset keys.
pub fn key(plan: &Plan, method: &Method, fold: usize, training: &[Key]) -> Key {
    Key::of(
        STAGE,
        VERSION,
        &serde_json::json!({
            "method": method.name,
            "generator": toml_json(&toml::Value::Table(method.resolved.clone())),
            "fold": fold,
            "training": training.iter().map(|k| k.0.clone()).collect::<Vec<_>>(),
            "seed": seed(plan, method, fold),
        }),
    )
}

fn seed(plan: &Plan, method: &Method, fold: usize) -> u64 {
    named_seed(plan.seed(), &[STAGE, &method.name, &fold.to_string()])
}

/// Method `mi`'s generator for `fold`, trained (or loaded) once per run: its key (what the
/// test scenes' proposals are keyed by) and the generator.
pub fn trained(rc: &mut RunCtx, plan: &Plan, mi: usize, fold: usize) -> Result<(Key, Arc<dyn ProposalGenerator>)> {
    if let Some(t) = rc.trained_proposals.get(&(mi, fold)) {
        return Ok(t.clone());
    }
    let method = &plan.methods[mi];
    let learner =
        method.plugin.learned().ok_or_else(|| anyhow::anyhow!("proposal method `{}` is not learned", method.name))?;
    let all = folds(plan, method)?;
    let (train, test) =
        all.get(fold).cloned().ok_or_else(|| anyhow::anyhow!("fold {fold} is not one of {}", all.len()))?;
    // The training scenes (loaded from the cache where they are): not logged again, their
    // own turn logs them.
    let rec = rc.rec.take();
    let loaded: Result<Vec<_>> = train.iter().map(|&i| dataset::run(rc, plan, &plan.scenes[i])).collect();
    rc.rec = rec;
    let loaded = loaded?;
    let ids: Vec<Key> = loaded.iter().map(|d| d.id.clone()).collect();
    let key = key(plan, method, fold, &ids);
    let shard = format!("{}/fold{}", method.name, fold + 1);
    let seed = seed(plan, method, fold);
    let quiet = rc.quiet;
    let scratch = rc.scratch_dir().join("proposal_models").join(&key.0);
    let done: Done<TrainedModel> = rc.stage(STAGE, &shard, &key, Scope::series(&shard), true, |io| {
        // The stage's work folder survives an interruption: a learned generator's checkpoints
        // go there, so a killed training resumes.
        let ctx = Context::new(seed).with_sink(io.sink);
        let ctx = match io.work_dir {
            Some(w) => ctx.with_work_dir(w),
            None => ctx,
        };
        let _spin = crate::stages::Progress::spinner(format!("training {shard}"), quiet);
        let out = scratch.join("trained");
        let _ = std::fs::remove_dir_all(&out);
        std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create", out.display()))?;
        let scenes: Vec<&countertop_core::Scene> = loaded.iter().map(|d| &d.value.scene).collect();
        let t = Instant::now();
        let counts = learner
            .train(&scenes, &out, &ctx)
            .with_context(|| format!("proposal method `{}`: training fold {}", method.name, fold + 1))?;
        let info = TrainedInfo {
            method: method.name.clone(),
            fold,
            training_scenes: train.iter().map(|&i| plan.scenes[i].name.clone()).collect(),
            test_scenes: test.iter().map(|&i| plan.scenes[i].name.clone()).collect(),
            counts: toml_json(&toml::Value::Table(counts)),
            train_seconds: t.elapsed().as_secs_f64(),
        };
        let files = read_files(&out)?;
        let _ = std::fs::remove_dir_all(&out);
        Ok(TrainedModel { files, info })
    })?;
    // The plugin reads its model from a folder: the artifact's files, written out again.
    let dir = scratch.join("model");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    for (name, bytes) in &done.value.files {
        std::fs::write(dir.join(name), bytes).with_context(|| format!("{}: cannot write", dir.display()))?;
    }
    let generator: Arc<dyn ProposalGenerator> = Arc::from(
        learner
            .trained(&dir)
            .with_context(|| format!("proposal method `{}`: reading fold {}'s model", method.name, fold + 1))?,
    );
    let out = (done.id, generator);
    rc.trained_proposals.insert((mi, fold), out.clone());
    Ok(out)
}
