//! Pose sources. `dataset`: the poses the dataset ships (the built-in benchmark's true
//! poses, GMU Kitchens' pose files, Washington's `.pose` files), metric. `colmap_model`: a
//! COLMAP sparse model on disk, at an unknown scale (the runner estimates it). `colmap_run`:
//! runs the real COLMAP binary on the frames.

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
    register_colmap_run(registry);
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
        let stem = |name: &str| name.rsplit_once('.').map_or(name, |x| x.0).to_string();
        let keys: Vec<String> = scene.frames.iter().map(|f| f.name.clone()).collect();
        let (poses, sparse) = poses_from_model(&model, &keys, |im| stem(&im.name));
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
        Ok(PoseEstimate { world_from_camera: poses, sparse: Some(sparse), metric: false })
    }
}

/// `world_from_camera` per frame (frames keyed by `keys`, images by `key_of`) and the sparse
/// model with each frame's observations of it.
fn poses_from_model(
    model: &countertop_datasets::colmap::Model,
    keys: &[String],
    key_of: impl Fn(&countertop_datasets::colmap::Image) -> String,
) -> (Vec<Option<countertop_core::Pose>>, SparseModel) {
    let by_key: std::collections::HashMap<String, &countertop_datasets::colmap::Image> =
        model.images.values().map(|im| (key_of(im), im)).collect();
    let mut index = std::collections::HashMap::new();
    let mut points = Vec::with_capacity(model.points.len());
    for (id, p) in &model.points {
        index.insert(*id, points.len() as u32);
        points.push(p.xyz);
    }
    let mut poses = Vec::with_capacity(keys.len());
    let mut observations = Vec::with_capacity(keys.len());
    for k in keys {
        match by_key.get(k) {
            Some(im) => {
                poses.push(Some(im.cam_from_world.inverse()));
                observations.push(
                    im.points2d
                        .iter()
                        .filter_map(|(uv, pid)| index.get(pid).map(|&i| (i, [uv[0] as f32, uv[1] as f32])))
                        .collect(),
                );
            }
            None => {
                poses.push(None);
                observations.push(Vec::new());
            }
        }
    }
    (poses, SparseModel { points, observations })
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

/// Parameters of `kind = "colmap_run"`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ColmapRunParams {
    /// The `colmap` executable (Debian's `colmap` package, CPU build).
    #[serde(default = "default_colmap")]
    pub colmap: String,
    /// `sequential` (video: neighbours by name order) or `exhaustive` (every pair).
    #[serde(default = "default_matcher")]
    pub matcher: String,
    /// Fail when COLMAP registers fewer than this fraction of the frames (`[0, 1]`).
    #[serde(default = "default_min_registered_colmap")]
    pub min_registered_fraction: f64,
    /// Where COLMAP's database, images and models go; a fresh folder under the system's
    /// temporary directory when empty. Kept after the run for inspection.
    #[serde(default)]
    pub work_dir: String,
}

fn default_colmap() -> String {
    "colmap".into()
}
fn default_matcher() -> String {
    "sequential".into()
}
fn default_min_registered_colmap() -> f64 {
    0.9
}

/// Runs the real COLMAP (feature extraction with the known intrinsics, matching, mapping) and
/// keeps its largest model. Poses are at COLMAP's unknown scale; the runner estimates it.
#[derive(Debug, Clone)]
pub struct ColmapRun {
    params: ColmapRunParams,
}

impl ColmapRun {
    fn run(&self, args: &[&str], step: &str) -> Result<(), PluginError> {
        let out = std::process::Command::new(&self.params.colmap)
            .args(args)
            .env("QT_QPA_PLATFORM", "offscreen")
            .output()
            .map_err(|e| PluginError::External {
                plugin: "colmap_run".into(),
                message: format!(
                    "cannot run `{}` ({e}); install COLMAP (Debian package `colmap`) or set poses.colmap_run.colmap",
                    self.params.colmap
                ),
            })?;
        if !out.status.success() {
            let err = String::from_utf8_lossy(&out.stderr);
            let tail: Vec<&str> = err.lines().rev().take(8).collect::<Vec<_>>().into_iter().rev().collect();
            return Err(PluginError::External {
                plugin: "colmap_run".into(),
                message: format!("colmap {step} failed ({}):\n{}", out.status, tail.join("\n")),
            });
        }
        Ok(())
    }
}

impl PoseSource for ColmapRun {
    fn name(&self) -> &str {
        "colmap_run"
    }

    fn estimate(&self, scene: &Scene, ctx: &Context) -> Result<PoseEstimate, PluginError> {
        let err = |m: String| PluginError::External { plugin: "colmap_run".into(), message: m };
        let first = scene
            .frames
            .first()
            .ok_or_else(|| PluginError::bad_input(self.name(), format!("scene {} has no frames", scene.name)))?;
        let work = if self.params.work_dir.is_empty() {
            std::env::temp_dir().join(format!("countertop-colmap-{}-{}-{}", scene.name, ctx.seed, std::process::id()))
        } else {
            std::path::PathBuf::from(&self.params.work_dir).join(&scene.name)
        };
        let images = work.join("images");
        let sparse = work.join("sparse");
        let _ = std::fs::remove_dir_all(&work);
        for d in [&images, &sparse] {
            std::fs::create_dir_all(d).map_err(|e| err(format!("{}: {e}", d.display())))?;
        }
        // Zero-padded names: the sequential matcher orders images by name as strings.
        let width = scene.frames.len().to_string().len().max(4);
        let mut names = Vec::with_capacity(scene.frames.len());
        for (i, f) in scene.frames.iter().enumerate() {
            let name = format!("{:0width$}.png", i + 1);
            let px = f.load()?;
            px.color.write(&images.join(&name))?;
            names.push(name);
        }
        let k = &first.intrinsics;
        // COLMAP's principal point puts pixel centres at +0.5.
        let cam = format!("{},{},{},{}", k.fx, k.fy, k.cx + 0.5, k.cy + 0.5);
        let db = work.join("database.db");
        let (db_s, img_s, sp_s) = (db.to_string_lossy(), images.to_string_lossy(), sparse.to_string_lossy());
        self.run(
            &[
                "feature_extractor",
                "--database_path",
                &db_s,
                "--image_path",
                &img_s,
                "--ImageReader.camera_model",
                "PINHOLE",
                "--ImageReader.single_camera",
                "1",
                "--ImageReader.camera_params",
                &cam,
                "--SiftExtraction.use_gpu",
                "0",
            ],
            "feature_extractor",
        )?;
        let matcher = format!("{}_matcher", self.params.matcher);
        self.run(&[&matcher, "--database_path", &db_s, "--SiftMatching.use_gpu", "0"], &matcher)?;
        // The intrinsics are known (calibrated): bundle adjustment keeps them.
        self.run(
            &[
                "mapper",
                "--database_path",
                &db_s,
                "--image_path",
                &img_s,
                "--output_path",
                &sp_s,
                "--Mapper.ba_refine_focal_length",
                "0",
                "--Mapper.ba_refine_principal_point",
                "0",
                "--Mapper.ba_refine_extra_params",
                "0",
            ],
            "mapper",
        )?;
        // The largest model.
        let mut best: Option<countertop_datasets::colmap::Model> = None;
        for e in std::fs::read_dir(&sparse).map_err(|e| err(format!("{}: {e}", sparse.display())))?.flatten() {
            if let Ok((m, _)) = countertop_datasets::colmap::read_model(&e.path()) {
                if best.as_ref().is_none_or(|b| m.images.len() > b.images.len()) {
                    best = Some(m);
                }
            }
        }
        let model = best.ok_or_else(|| {
            err(format!(
                "COLMAP made no model of scene {} (too little texture or overlap?); its files are in {}",
                scene.name,
                work.display()
            ))
        })?;
        let (poses, sparse) = poses_from_model(&model, &names, |im| im.name.clone());
        let registered = poses.iter().flatten().count();
        if (registered as f64) < self.params.min_registered_fraction * scene.frames.len() as f64 {
            return Err(PluginError::bad_input(
                self.name(),
                format!(
                    "COLMAP registered {registered} of {} frames of scene {} (min_registered_fraction = {}); its files are in {}",
                    scene.frames.len(),
                    scene.name,
                    self.params.min_registered_fraction,
                    work.display()
                ),
            ));
        }
        Ok(PoseEstimate { world_from_camera: poses, sparse: Some(sparse), metric: false })
    }
}

fn register_colmap_run(registry: &mut Registry) {
    registry.pose_sources.register(
        "colmap_run",
        factory(|section, p: ColmapRunParams| {
            countertop_traits::check::in_range(
                &format!("{section}.min_registered_fraction"),
                p.min_registered_fraction,
                0.0,
                1.0,
            )?;
            if p.matcher != "sequential" && p.matcher != "exhaustive" {
                return Err(ConfigError::Invalid {
                    field: format!("{section}.matcher"),
                    value: format!("{:?}", p.matcher),
                    expected: "\"sequential\" or \"exhaustive\"".into(),
                });
            }
            Ok(Box::new(ColmapRun { params: p }) as Box<dyn PoseSource>)
        }),
    );
}
