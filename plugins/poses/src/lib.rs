//! Pose sources. `dataset`: the poses the dataset ships (the built-in benchmark's true
//! poses, GMU Kitchens' pose files, Washington's `.pose` files), metric.

use countertop_core::Scene;
use countertop_traits::{ConfigError, Context, PluginError, PoseEstimate, PoseSource, Registry, factory};
use serde::{Deserialize, Serialize};

/// Parameters of `kind = "dataset"`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetPosesParams {
    /// Fail when fewer than this fraction of frames have a pose (`[0, 1]`).
    #[serde(default = "default_min_registered")]
    pub min_registered_fraction: f64,
}

fn default_min_registered() -> f64 {
    0.5
}

/// The dataset's own poses.
#[derive(Debug, Clone)]
pub struct DatasetPoses {
    params: DatasetPosesParams,
}

impl DatasetPoses {
    /// Check parameters and build.
    pub fn new(section: &str, params: DatasetPosesParams) -> Result<Self, ConfigError> {
        countertop_traits::check::in_range(
            &format!("{section}.min_registered_fraction"),
            params.min_registered_fraction,
            0.0,
            1.0,
        )?;
        Ok(Self { params })
    }
}

impl PoseSource for DatasetPoses {
    fn name(&self) -> &str {
        "dataset"
    }

    fn estimate(&self, scene: &Scene, _ctx: &Context) -> Result<PoseEstimate, PluginError> {
        let poses: Vec<_> = scene.frames.iter().map(|f| f.world_from_camera).collect();
        let registered = poses.iter().flatten().count();
        if scene.frames.is_empty() {
            return Err(PluginError::bad_input(self.name(), format!("scene {} has no frames", scene.name)));
        }
        let fraction = registered as f64 / poses.len() as f64;
        if fraction < self.params.min_registered_fraction {
            return Err(PluginError::bad_input(
                self.name(),
                format!(
                    "scene {}: only {registered} of {} frames have a pose in the dataset (min_registered_fraction = {})",
                    scene.name,
                    poses.len(),
                    self.params.min_registered_fraction
                ),
            ));
        }
        Ok(PoseEstimate { world_from_camera: poses, sparse: scene.sparse.clone(), metric: true })
    }
}

/// Register this crate's pose sources.
pub fn register(registry: &mut Registry) {
    registry.pose_sources.register(
        "dataset",
        factory(|section, p: DatasetPosesParams| Ok(Box::new(DatasetPoses::new(section, p)?) as Box<dyn PoseSource>)),
    );
}
