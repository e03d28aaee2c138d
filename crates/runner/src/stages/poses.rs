//! Stage `poses` (per scene): the pose source's `world_from_camera` for every frame, made
//! metric by the paper's scale estimation when the source works at an unknown scale (SfM).
//!
//! Artifact: `poses.json` (a pose or `null` per frame, the scale estimate, warnings) and, for
//! sources with a sparse model, `sparse.ply` (its points in metres).

use super::{Artifact, Done, RunCtx, stage_seed};
use crate::cache::{Key, toml_json};
use crate::plan::Plan;
use anyhow::{Context as _, Result};
use countertop_core::{PointCloud, Pose, Scene};
use countertop_pipeline::scale::ScaleEstimate;
use countertop_record::{Recorder, Scope, paths};
use countertop_traits::Context;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The stage's name.
pub const STAGE: &str = "poses";
/// Bump when what the stage makes from the same inputs changes.
pub const VERSION: u32 = 1;

/// A scene's poses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Poses {
    /// `world_from_camera` per frame, in metres; `None` for a frame without a pose.
    pub world_from_camera: Vec<Option<Pose>>,
    /// The SfM scale estimate, for sources at an unknown scale.
    pub scale: Option<ScaleEstimate>,
    /// The sparse model's points in metres (for the recording).
    #[serde(skip)]
    pub sparse_m: Option<Vec<[f32; 3]>>,
    /// Frames without a pose, and other things worked around.
    pub warnings: Vec<String>,
}

impl Poses {
    /// `scene` with these poses on its frames.
    pub fn apply(&self, scene: &Scene) -> Scene {
        let mut s = scene.clone();
        for (f, p) in s.frames.iter_mut().zip(&self.world_from_camera) {
            f.world_from_camera = *p;
        }
        s
    }
}

/// The key of a scene's poses: the pose source's resolved table, the stage's seed, the
/// scene's key.
pub fn key(plan: &Plan, scene_index: usize, dataset: &Key) -> Key {
    Key::of(
        STAGE,
        VERSION,
        &serde_json::json!({
            "poses": toml_json(&toml::Value::Table(plan.poses.resolved.clone())),
            "seed": stage_seed(plan.seed(), STAGE, &plan.scenes[scene_index]),
            "dataset": dataset,
        }),
    )
}

/// Estimate a scene's poses (and make them metric).
pub fn compute(plan: &Plan, scene: &Scene, ctx: &Context) -> Result<Poses> {
    let source = plan.poses.plugin.as_ref();
    let est = source
        .estimate(scene, ctx)
        .with_context(|| format!("scene {}: pose source `{}`", scene.name, source.name()))?;
    if est.world_from_camera.len() != scene.frames.len() {
        anyhow::bail!(
            "scene {}: pose source `{}` gave {} poses for {} frames",
            scene.name,
            source.name(),
            est.world_from_camera.len(),
            scene.frames.len()
        );
    }
    let mut warnings = Vec::new();
    for (f, p) in scene.frames.iter().zip(&est.world_from_camera) {
        if p.is_none() {
            warnings.push(format!("frame {} has no pose and is skipped", f.name));
        }
    }
    let mut poses = est.world_from_camera.clone();
    let (mut scale, mut sparse_m) = (None, None);
    // Poses at an unknown scale (structure from motion) are made metric first.
    if !est.metric {
        let sparse = est.sparse.as_ref().ok_or_else(|| {
            anyhow::anyhow!(
                "scene {}: pose source `{}` gives poses in SfM units (not metres) and no sparse model to scale them by; \
                 give the scene its scale (GMU: a scales.txt line) or use poses.kind = \"colmap_model\" or \"colmap_run\", \
                 whose sparse points the scale is estimated from",
                scene.name,
                source.name()
            )
        })?;
        let with_poses = Poses { world_from_camera: poses.clone(), scale: None, sparse_m: None, warnings: Vec::new() };
        let s =
            countertop_pipeline::scale::estimate_scale(&with_poses.apply(scene).frames, sparse)?.ok_or_else(|| {
                anyhow::anyhow!(
                    "scene {}: no sparse point of `{}` falls on valid depth; the scale cannot be estimated",
                    scene.name,
                    source.name()
                )
            })?;
        for p in poses.iter_mut().flatten() {
            p.0.translation.vector /= s.alpha;
        }
        sparse_m = Some(sparse.points.iter().map(|p| p.map(|v| (v / s.alpha) as f32)).collect());
        scale = Some(s);
    }
    Ok(Poses { world_from_camera: poses, scale, sparse_m, warnings })
}

/// Run (or load) the stage, and log its outputs: the sparse cloud, the camera path and a
/// frustum per frame.
pub fn run(rc: &mut RunCtx, plan: &Plan, scene_index: usize, scene: &Scene, dataset: &Key) -> Result<Done<Poses>> {
    let key = key(plan, scene_index, dataset);
    let seed = stage_seed(plan.seed(), STAGE, &plan.scenes[scene_index]);
    let done = rc.stage(STAGE, &scene.name, &key, Scope::scene(&scene.name), true, |io| {
        compute(plan, scene, &Context::new(seed).with_sink(io.sink))
    })?;
    if let Some(rec) = rc.rec() {
        log(rec, scene, &done.value)?;
    }
    Ok(done)
}

/// The sparse cloud, the camera path and the frustums.
pub fn log(rec: &Recorder, scene: &Scene, poses: &Poses) -> Result<()> {
    if let Some(pts) = &poses.sparse_m {
        rec.cloud(&paths::sparse(&scene.name), &PointCloud::from_positions(pts.clone()), 0.01)?;
    }
    let registered: Vec<Pose> = poses.world_from_camera.iter().flatten().copied().collect();
    rec.camera_path(&paths::path(&scene.name), &registered)?;
    for (f, p) in scene.frames.iter().zip(&poses.world_from_camera) {
        if let Some(p) = p {
            rec.frustum(&paths::frustum(&scene.name, &f.name), &f.intrinsics, p, 0.08)?;
        }
    }
    Ok(())
}

impl Artifact for Poses {
    fn save(&self, dir: &Path) -> Result<()> {
        crate::artifact::write_json(&dir.join("poses.json"), self)?;
        if let Some(pts) = &self.sparse_m {
            crate::artifact::write_ply(&dir.join("sparse.ply"), &PointCloud::from_positions(pts.clone()))?;
        }
        Ok(())
    }

    fn load(dir: &Path) -> Result<Self> {
        let mut p: Poses = crate::artifact::read_json(&dir.join("poses.json"))?;
        let sparse = dir.join("sparse.ply");
        if sparse.is_file() {
            p.sparse_m = Some(crate::artifact::read_ply(&sparse)?.positions_m);
        }
        Ok(p)
    }
}
