//! Pose sources. `dataset`: the poses the dataset ships (the built-in benchmark's true
//! poses, GMU Kitchens' pose files, Washington's `.pose` files), metric. `colmap_model`: a
//! COLMAP sparse model on disk, at an unknown scale (the runner estimates it).

use countertop_core::{Scene, SparseModel};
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
    register_colmap(registry);
    registry.pose_sources.register(
        "dataset",
        factory(|section, p: DatasetPosesParams| Ok(Box::new(DatasetPoses::new(section, p)?) as Box<dyn PoseSource>)),
    );
}

/// Parameters of `kind = "colmap_model"`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ColmapModelParams {
    /// The model's folder (binary or text), relative to the scene's folder (or absolute).
    #[serde(default = "default_model_path")]
    pub path: String,
    /// Fail when fewer than this fraction of frames are in the model (`[0, 1]`).
    #[serde(default = "default_min_registered")]
    pub min_registered_fraction: f64,
}

fn default_model_path() -> String {
    "sparse/0".into()
}

/// Poses from a COLMAP sparse model on disk (binary or text format), at the model's unknown
/// scale.
/// Images are matched to frames by file stem (`rgb_12.png` to frame `rgb_12`).
#[derive(Debug, Clone)]
pub struct ColmapModel {
    params: ColmapModelParams,
}

impl PoseSource for ColmapModel {
    fn name(&self) -> &str {
        "colmap_model"
    }

    fn estimate(&self, scene: &Scene, _ctx: &Context) -> Result<PoseEstimate, PluginError> {
        let dir = std::path::Path::new(&self.params.path);
        let dir = match (&scene.source_dir, dir.is_absolute()) {
            (Some(s), false) => s.join(dir),
            _ => dir.to_path_buf(),
        };
        let (model, _format) = countertop_datasets::colmap::read_model(&dir)
            .map_err(|e| PluginError::External { plugin: self.name().into(), message: e.to_string() })?;
        let by_stem: std::collections::HashMap<String, &countertop_datasets::colmap::Image> = model
            .images
            .values()
            .map(|im| (im.name.rsplit_once('.').map_or(im.name.as_str(), |x| x.0).to_string(), im))
            .collect();
        let mut index = std::collections::HashMap::new();
        let mut points = Vec::new();
        for (id, p) in &model.points {
            index.insert(*id, points.len() as u32);
            points.push(p.xyz);
        }
        let mut poses = Vec::with_capacity(scene.frames.len());
        let mut observations = Vec::with_capacity(scene.frames.len());
        for f in &scene.frames {
            match by_stem.get(&f.name) {
                Some(im) => {
                    poses.push(Some(im.cam_from_world.inverse()));
                    observations.push(
                        im.points2d
                            .iter()
                            .filter_map(|(uv, pid)| index.get(pid).map(|&k| (k, [uv[0] as f32, uv[1] as f32])))
                            .collect(),
                    );
                }
                None => {
                    poses.push(None);
                    observations.push(Vec::new());
                }
            }
        }
        let registered = poses.iter().flatten().count();
        if (registered as f64) < self.params.min_registered_fraction * scene.frames.len() as f64 {
            return Err(PluginError::bad_input(
                self.name(),
                format!(
                    "{}: only {registered} of {} frames of scene {} are in the model (min_registered_fraction = {})",
                    dir.display(),
                    scene.frames.len(),
                    scene.name,
                    self.params.min_registered_fraction
                ),
            ));
        }
        Ok(PoseEstimate { world_from_camera: poses, sparse: Some(SparseModel { points, observations }), metric: false })
    }
}

/// Register `colmap_model` (called by [`register`]).
fn register_colmap(registry: &mut Registry) {
    registry.pose_sources.register(
        "colmap_model",
        factory(|section, p: ColmapModelParams| {
            countertop_traits::check::in_range(
                &format!("{section}.min_registered_fraction"),
                p.min_registered_fraction,
                0.0,
                1.0,
            )?;
            Ok(Box::new(ColmapModel { params: p }) as Box<dyn PoseSource>)
        }),
    );
}
