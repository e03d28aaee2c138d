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
/// (`proposal_training` only in runs with a learned proposal method, `detection_*` only in runs
/// with `[detection]`.)
pub const LAYERS: [&str; 7] =
    ["dataset", "poses", "fusion", "proposal_training", "proposals", "detection_training", "detection_scoring"];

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
    /// Learned proposal method `mi`'s model for `fold`.
    ProposalTraining {
        /// The method.
        mi: usize,
        /// The fold.
        fold: usize,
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
    let mut training = Vec::new();
    for (mi, m) in plan.methods.iter().enumerate() {
        if m.folds.is_some() {
            for fold in 0..crate::stages::proposal_training::folds(plan, m)?.len() {
                training.push((format!("{}/fold{}", m.name, fold + 1), Shard::ProposalTraining { mi, fold }));
            }
        }
    }
    if !training.is_empty() {
        out.push(("proposal_training".into(), training));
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
    let started = std::time::Instant::now();
    let scratch = dir.join(format!("scratch-{stage}-{index}"));
    if scratch.exists() {
        std::fs::remove_dir_all(&scratch).with_context(|| format!("{}: cannot clear", scratch.display()))?;
    }
    let mut rc = RunCtx::new(Some(cache), None, &dir, scratch.clone(), quiet)?;
    rc.target = Some((stage.to_string(), name.clone()));
    let (mut recall, mut csv) =
        (vec![RecallAccumulator::default(); plan.methods.len() * plan.datasets.len()], String::new());
    match shard {
        crate::shards::Shard::Scene { layer, si } => {
            scene::run_scene(&mut rc, &plan, si, Until::Layer(layer), &mut recall, &mut csv)?;
        }
        crate::shards::Shard::ProposalTraining { mi, fold } => {
            crate::stages::proposal_training::trained(&mut rc, &plan, mi, fold)?;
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
    if !quiet {
        // What the shard took, for sizing `[executor.slurm.resources]` (its log keeps it).
        let memory = peak_memory_kib().map_or(String::new(), |k| format!(", peak memory {} MiB", k / 1024));
        eprintln!("shard {stage} {index} ({name}): {:.1} s{memory}", started.elapsed().as_secs_f64());
    }
    Ok(())
}

/// A shard's log in the run directory, `logs/<stage>-<index in 4 digits>.log`, whichever
/// executor ran it (the Slurm scripts name it with `%4a`).
pub fn log_path(run_dir: &Path, stage: &str, index: usize) -> PathBuf {
    run_dir.join("logs").join(format!("{stage}-{index:04}.log"))
}

/// What a shard's log says it took: `(seconds, peak memory in MiB)` from the line
/// [`run_shard`] ends it with, when it got there.
pub fn taken(log: &str, stage: &str, index: usize) -> Option<(f64, Option<u64>)> {
    let head = format!("shard {stage} {index} (");
    let line = log.lines().rev().find(|l| l.starts_with(&head))?;
    let (_, rest) = line.rsplit_once("): ")?;
    let seconds = rest.split(" s").next()?.parse().ok()?;
    let memory = rest.split("peak memory ").nth(1).and_then(|m| m.trim_end_matches(" MiB").parse().ok());
    Some((seconds, memory))
}

/// This process's peak resident memory in KiB (`VmHWM` in `/proc/self/status`); `None` where
/// there is no procfs.
fn peak_memory_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_shards_log_gives_back_what_it_took() {
        let log = "stage dataset gmu_scene_001: done (16.2 s)\nshard dataset 3 (gmu_scene_004): 16.9 s, peak memory 412 MiB\n";
        assert_eq!(super::taken(log, "dataset", 3), Some((16.9, Some(412))));
        assert_eq!(super::taken(log, "dataset", 4), None, "another shard's line");
        assert_eq!(super::taken("shard poses 0 (a): 0.1 s\n", "poses", 0), Some((0.1, None)));
        assert_eq!(super::taken("stage poses a: done\n", "poses", 0), None, "a shard that did not finish");
    }
}
