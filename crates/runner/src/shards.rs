//! A run's stages as shards: one stage for one scene, one (method, scene) proposal set, one
//! (baseline, fold, replicate) training, one (baseline, scene) scoring. An executor runs the
//! shards of one layer side by side (`countertop shard RUN_DIR STAGE INDEX`, the same command
//! wherever it runs), the layers one after the other; each shard writes its artifact into the
//! shared stage cache, and the run then joins them (every stage loads). `shards.json` in the
//! run directory lists them.

use crate::detection::Focus;
use crate::plan::Plan;
use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};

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
