//! Stage `fusion` (per scene): one voxel-averaged cloud of every registered frame, in the
//! world frame, metres. Artifact: `fused.ply` (binary PLY, `x y z` float and `red green blue`
//! uchar: Open3D's `read_point_cloud`, MeshLab and CloudCompare open it).

use super::{Artifact, Done, RunCtx};
use crate::cache::Key;
use crate::config::FusionSection;
use crate::plan::Plan;
use anyhow::{Context as _, Result};
use countertop_core::{PointCloud, Scene};
use countertop_pipeline::fusion::{FusionParams, fuse};
use countertop_record::{Recorder, Scope, paths};
use std::path::Path;

/// The stage's name.
pub const STAGE: &str = "fusion";
/// Bump when what the stage makes from the same inputs changes.
pub const VERSION: u32 = 1;

/// The fused cloud of a scene.
pub struct Fused(pub PointCloud);

/// The pipeline's parameters from `[fusion]`.
pub fn params(f: &FusionSection) -> FusionParams {
    FusionParams {
        voxel_size_m: f.voxel_size_m as f32,
        max_depth_m: f.max_depth_m as f32,
        pixel_stride: f.pixel_stride as u32,
    }
}

/// The key: `[fusion]` and the scene's poses' key.
pub fn key(plan: &Plan, poses: &Key) -> Key {
    Key::of(STAGE, VERSION, &serde_json::json!({ "fusion": plan.file.fusion, "poses": poses }))
}

/// Fuse a scene (its frames carrying their poses).
pub fn compute(scene: &Scene, params: &FusionParams, quiet: bool) -> Result<PointCloud> {
    let pb = crate::stages::bar(scene.frames.len() as u64, format!("fusing {}", scene.name), quiet);
    let (fused, _) =
        fuse(&scene.frames, params, |_| pb.inc(1)).with_context(|| format!("scene {}: fusion", scene.name))?;
    pb.finish_and_clear();
    Ok(fused)
}

/// Run (or load) the stage, and log the cloud.
pub fn run(rc: &mut RunCtx, plan: &Plan, scene: &Scene, poses: &Key) -> Result<Done<Fused>> {
    let key = key(plan, poses);
    let params = params(&plan.file.fusion);
    let quiet = rc.quiet;
    let done = rc.stage(STAGE, &scene.name, &key, Scope::scene(&scene.name), true, |_| {
        Ok(Fused(compute(scene, &params, quiet)?))
    })?;
    if let Some(rec) = rc.rec() {
        log(rec, scene, &done.value.0)?;
    }
    Ok(done)
}

/// The fused cloud in colour.
pub fn log(rec: &Recorder, scene: &Scene, fused: &PointCloud) -> Result<()> {
    rec.cloud(&paths::fused(&scene.name), fused, 0.004)?;
    Ok(())
}

impl Artifact for Fused {
    fn save(&self, dir: &Path) -> Result<()> {
        crate::artifact::write_ply(&dir.join("fused.ply"), &self.0)
    }
    fn load(dir: &Path) -> Result<Self> {
        Ok(Fused(crate::artifact::read_ply(&dir.join("fused.ply"))?))
    }
}
