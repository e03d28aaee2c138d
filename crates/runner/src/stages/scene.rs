//! A scene through its stages: dataset, poses, fusion, each proposal method and its
//! evaluation, as far as a run (or a shard) needs.

use super::{RunCtx, dataset, evaluation, fusion, poses, proposals};
use crate::cache::Key;
use crate::plan::Plan;
use crate::report::SceneSummary;
use anyhow::Result;
use countertop_core::{Proposal2d, Scene};
use countertop_pipeline::eval::RecallAccumulator;

/// A scene after the proposal stages: what the detection stages and the report need of it.
pub struct SceneRun {
    /// The scene, its frames carrying their poses.
    pub scene: Scene,
    /// The dataset stage's key and the detection method's proposals' key.
    pub keys: (Key, Key),
    /// The detection method's proposals per frame.
    pub detection_proposals: Vec<Vec<Proposal2d>>,
    /// Its row of results.json.
    pub summary: SceneSummary,
}

/// How far a scene goes through the stages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Until {
    /// Every stage and the evaluation (a run).
    All,
    /// Up to its dataset, poses or fusion stage (0, 1, 2): a shard of that stage.
    Layer(usize),
    /// Up to one method's proposals: a proposals shard, or the input of a detection shard.
    Method(usize),
}

/// One scene through the stages up to the evaluation of its proposals (`until` stops earlier,
/// for a shard: `None` before the proposals, a run without a summary after them).
pub fn run_scene(
    rc: &mut RunCtx,
    plan: &Plan,
    si: usize,
    until: Until,
    recall: &mut [RecallAccumulator],
    matches_csv: &mut String,
) -> Result<Option<SceneRun>> {
    let planned = &plan.scenes[si];
    let ds = dataset::run(rc, plan, planned)?;
    if until == Until::Layer(0) {
        return Ok(None);
    }
    let p = poses::run(rc, plan, si, &ds.value.scene, &ds.id)?;
    let scene = p.value.apply(&ds.value.scene);
    if until == Until::Layer(1) {
        return Ok(None);
    }
    let f = fusion::run(rc, plan, &scene, &p.id)?;
    if until == Until::Layer(2) {
        return Ok(None);
    }
    if let Until::Method(k) = until {
        let set = proposals::run(rc, plan, &plan.methods[k], si, &scene, &f.value.0, &p.id, &f.id)?;
        let summary = SceneSummary { name: scene.name.clone(), ..SceneSummary::default() };
        return Ok(Some(SceneRun {
            scene,
            keys: (ds.id, set.id),
            detection_proposals: set.value.0.per_frame,
            summary,
        }));
    }
    let min_visible = plan.file.evaluation.min_visible_fraction;
    let gt = evaluation::gt_per_frame(&scene, min_visible);
    let mut sets = Vec::with_capacity(plan.methods.len());
    for (mi, m) in plan.methods.iter().enumerate() {
        let set = proposals::run(rc, plan, m, si, &scene, &f.value.0, &p.id, &f.id)?;
        let name = plan.result_name(mi, planned.dataset);
        let key = evaluation::key(plan, &set.id, &ds.id);
        let shard = format!("{}/{}", m.name, scene.name);
        let e = evaluation::run(rc, &key, &shard, &scene, &gt, &set.value.0.per_frame, &name)?;
        recall[mi * plan.datasets.len() + planned.dataset].merge(&e.value.recall);
        matches_csv.push_str(&e.value.matches_csv);
        sets.push(set);
    }
    let mut warnings = ds.value.warnings.clone();
    warnings.extend(p.value.warnings.iter().cloned());
    if let Some(rec) = rc.rec() {
        let shown: Vec<(&str, &[Vec<Proposal2d>])> =
            plan.methods.iter().zip(&sets).map(|(m, s)| (m.name.as_str(), s.value.0.per_frame.as_slice())).collect();
        evaluation::log_frames(rec, &scene, &gt, &shown, plan.file.recording.max_frames_logged as usize)?;
        for (m, s) in plan.methods.iter().zip(&sets) {
            evaluation::log_curated(rec, &scene, &gt, &m.name, &s.value.0)?;
        }
        for w in &warnings {
            rec.warning(&format!("{}: {w}", scene.name))?;
        }
    }
    let summary = SceneSummary {
        name: scene.name.clone(),
        frames: scene.frames.len(),
        registered_frames: scene.frames.iter().filter(|f| f.world_from_camera.is_some()).count(),
        objects: scene.ground_truth.as_ref().map_or(0, countertop_core::GroundTruth::object_count),
        fused_points: f.value.0.len(),
        planes: sets.iter().map(|s| s.value.0.planes.len()).max().unwrap_or(0),
        // Only methods that keep a scene's 3D proposals (multi-view): single-view ones make
        // theirs frame by frame and keep none, 2D ones have none; a 0 for them read as a failure.
        proposals3d: plan
            .methods
            .iter()
            .zip(&sets)
            .filter(|(m, _)| m.plugin.uses().fused_cloud)
            .map(|(m, s)| (m.name.clone(), s.value.0.proposals3d.len()))
            .collect(),
        scale: p.value.scale.clone(),
        loader_notes: ds.value.notes.clone(),
        warnings,
    };
    let (detection_proposals, proposals_key) = match plan.detection_method {
        Some(k) => {
            let s = sets.swap_remove(k);
            (s.value.0.per_frame, s.id)
        }
        None => (Vec::new(), ds.id.clone()),
    };
    Ok(Some(SceneRun { scene, keys: (ds.id, proposals_key), detection_proposals, summary }))
}
