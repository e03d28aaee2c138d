//! A run's stages as shards: one stage for one scene, one (method, scene) proposal set, one
//! (baseline, fold, replicate) training, one (baseline, scene) scoring. An executor runs the
//! shards of one layer side by side (`countertop shard RUN_DIR STAGE INDEX`, the same command
//! wherever it runs), the layers one after the other; each shard writes its artifact into the
//! shared stage cache, and the run then joins them (every stage loads). `shards.json` in the
//! run directory lists them.

use crate::cache::Cache;
use crate::detection::Focus;
use crate::experiment::CacheChoice;
use crate::plan::Plan;
use crate::rundir::Marker;
use crate::stages::RunCtx;
use crate::stages::scene::{self, Until};
use anyhow::{Context as _, Result, bail};
use countertop_pipeline::eval::RecallAccumulator;
use countertop_traits::Registry;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The stages that are shards, in the order their layers run.
pub const LAYERS: [&str; 6] = ["dataset", "poses", "fusion", "proposals", "detection_training", "detection_scoring"];

/// One layer: a stage and its shards (by the names the `stages` table gives them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Layer {
    /// The stage.
    pub stage: String,
    /// Its shards, in order (`countertop shard RUN_DIR STAGE INDEX` runs the INDEX-th).
    pub shards: Vec<String>,
}

/// What one shard is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shard {
    /// `dataset`, `poses` or `fusion` of scene `si`.
    Scene {
        /// Which of the three.
        layer: usize,
        /// The scene.
        si: usize,
    },
    /// Proposals of method `mi` on scene `si`.
    Proposals {
        /// The method.
        mi: usize,
        /// The scene.
        si: usize,
    },
    /// A detection stage.
    Detection(Focus),
}

fn enumerate(plan: &Plan) -> Result<Vec<(String, Vec<(String, Shard)>)>> {
    let names: Vec<String> = plan.scenes.iter().map(|s| s.name.clone()).collect();
    let mut out = Vec::new();
    for (layer, stage) in LAYERS[..3].iter().enumerate() {
        out.push((
            stage.to_string(),
            names.iter().enumerate().map(|(si, n)| (n.clone(), Shard::Scene { layer, si })).collect(),
        ));
    }
    let mut props = Vec::new();
    for (si, n) in names.iter().enumerate() {
        for (mi, m) in plan.methods.iter().enumerate() {
            props.push((format!("{}/{n}", m.name), Shard::Proposals { mi, si }));
        }
    }
    out.push(("proposals".into(), props));
    if let Some(section) = &plan.file.detection {
        let plans = crate::detection::fold_plans(section, &names)?;
        let (mut train, mut score) = (Vec::new(), Vec::new());
        for (bi, b) in section.baseline.iter().enumerate() {
            for (fold, (_, test)) in plans[bi].iter().enumerate() {
                for r in 0..b.replicates.max(1) as usize {
                    train.push((
                        format!("{}/fold{}/rep{r}", b.name, fold + 1),
                        Shard::Detection(Focus::Training { bi, fold, r }),
                    ));
                }
                for (k, &si) in test.iter().enumerate() {
                    score.push((format!("{}/{}", b.name, names[si]), Shard::Detection(Focus::Scoring { bi, fold, k })));
                }
            }
        }
        out.push(("detection_training".into(), train));
        out.push(("detection_scoring".into(), score));
    }
    Ok(out)
}

/// The run's layers.
pub fn layers(plan: &Plan) -> Result<Vec<Layer>> {
    Ok(enumerate(plan)?
        .into_iter()
        .map(|(stage, shards)| Layer { stage, shards: shards.into_iter().map(|(n, _)| n).collect() })
        .collect())
}

/// Shard `index` of `stage`, and its name.
pub fn shard(plan: &Plan, stage: &str, index: usize) -> Result<(Shard, String)> {
    let all = enumerate(plan)?;
    let Some((_, shards)) = all.iter().find(|(s, _)| s == stage) else {
        bail!(
            "{stage:?} is not a stage of this run; its stages: {}",
            all.iter().map(|(s, _)| s.as_str()).collect::<Vec<_>>().join(", ")
        );
    };
    let Some((name, s)) = shards.get(index) else {
        bail!(
            "stage {stage} has {} shards (0 to {}); {index} is not one",
            shards.len(),
            shards.len().saturating_sub(1)
        );
    };
    Ok((*s, name.clone()))
}

/// An unfinished run directory (`<dir>.partial`, or the `<dir>` it will become) and the plan of
/// its resolved configuration, checked to be the configuration the run was started with.
pub fn open_unfinished(registry: &Registry, run_dir: &Path) -> Result<(PathBuf, Plan)> {
    let dir = if run_dir.join(crate::rundir::MARKER).is_file() {
        run_dir.to_path_buf()
    } else {
        let name = run_dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        run_dir.with_file_name(format!("{name}.partial"))
    };
    let marker: Marker =
        serde_json::from_slice(&std::fs::read(dir.join(crate::rundir::MARKER)).with_context(|| {
            format!(
                "{}: not an unfinished run directory (no {}); `countertop run` with an executor makes one",
                run_dir.display(),
                crate::rundir::MARKER
            )
        })?)
        .with_context(|| format!("{}: its {} is not readable", dir.display(), crate::rundir::MARKER))?;
    let plan = Plan::build(registry, &dir.join("config.toml"), Vec::new())?;
    if crate::experiment::config_key(&plan) != marker.config_key {
        anyhow::bail!("{}: config.toml is not the configuration this run was started with", dir.display());
    }
    Ok((dir, plan))
}

/// The stage cache a plan's run uses (`None` without one).
pub fn cache_of(plan: &Plan, choice: &CacheChoice) -> Result<Option<Cache>> {
    crate::experiment::open_cache(plan, choice)
}

/// `countertop shard RUN_DIR STAGE INDEX`: compute one shard of a run whose directory
/// (`<dir>.partial`, as `run` with an executor made it) holds its resolved configuration;
/// every stage it needs comes from the cache. The same command on any machine that sees the
/// run directory and the cache gives the same artifact.
pub fn run_shard(
    registry: &Registry,
    run_dir: &Path,
    stage: &str,
    index: usize,
    choice: &CacheChoice,
    quiet: bool,
) -> Result<()> {
    let (dir, plan) = open_unfinished(registry, run_dir)?;
    let cache = crate::experiment::open_cache(&plan, choice)?
        .ok_or_else(|| anyhow::anyhow!("a shard hands its result on through the stage cache: give --cache DIR"))?;
    let (shard, name) = crate::shards::shard(&plan, stage, index)?;
    let scratch = dir.join(format!("scratch-{stage}-{index}"));
    if scratch.exists() {
        std::fs::remove_dir_all(&scratch).with_context(|| format!("{}: cannot clear", scratch.display()))?;
    }
    let mut rc = RunCtx::new(Some(cache), None, &dir, scratch.clone(), quiet)?;
    rc.target = Some((stage.to_string(), name));
    let (mut recall, mut csv) =
        (vec![RecallAccumulator::default(); plan.methods.len() * plan.datasets.len()], String::new());
    match shard {
        crate::shards::Shard::Scene { layer, si } => {
            scene::run_scene(&mut rc, &plan, si, Until::Layer(layer), &mut recall, &mut csv)?;
        }
        crate::shards::Shard::Proposals { mi, si } => {
            scene::run_scene(&mut rc, &plan, si, Until::Method(mi), &mut recall, &mut csv)?;
        }
        crate::shards::Shard::Detection(focus) => {
            let (Some(section), Some(k)) = (&plan.file.detection, plan.detection_method) else {
                anyhow::bail!("stage {stage}: this run has no [detection]")
            };
            let mut runs = Vec::new();
            for si in 0..plan.scenes.len() {
                runs.extend(scene::run_scene(&mut rc, &plan, si, Until::Method(k), &mut recall, &mut csv)?);
            }
            crate::detection::run_all(&mut rc, registry, &plan, section, &runs, &scratch, Some(focus))?;
        }
    }
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(())
}
