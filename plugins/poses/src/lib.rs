//! Pose sources. `dataset`: the poses the dataset ships (the built-in benchmark's true
//! poses, GMU Kitchens' pose files, Washington's `.pose` files), metric. `colmap_model`: a
//! COLMAP sparse model on disk, at an unknown scale (the runner estimates it). `colmap_run`:
//! runs the real COLMAP binary on the frames. `trajectory`: a trajectory file on disk (TUM
//! `timestamp tx ty tz qx qy qz qw`, or a Redwood / Open3D `.log`), metric.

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
        Ok(PoseEstimate { world_from_camera: poses, sparse: scene.sparse.clone(), metric: scene.poses_metric })
    }
}

/// Register this crate's pose sources.
pub fn register(registry: &mut Registry) {
    register_colmap(registry);
    register_colmap_run(registry);
    register_trajectory(registry);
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

/// The marker file `colmap_run` leaves in each scene's work folder: only a folder holding it
/// is ever emptied and reused.
pub const WORK_FOLDER_MARKER: &str = ".countertop-colmap-run";

/// A scene's work folder name: its name with anything but ASCII letters, digits, `-`, `_` and
/// `.` replaced by `_`, and `scene` when that leaves nothing or only dots (a dataset at
/// `path = "."` has an empty scene name; joined as is, the work folder would be `work_dir`
/// itself).
pub fn work_folder_name(scene: &str) -> String {
    let s: String =
        scene.chars().map(|c| if c.is_ascii_alphanumeric() || "-_.".contains(c) { c } else { '_' }).collect();
    if s.chars().all(|c| c == '.') { "scene".into() } else { s }
}

/// Make `work` ready for a fresh COLMAP run: a folder this plugin made before (it holds
/// [`WORK_FOLDER_MARKER`]) is emptied; an empty or missing one is used; any other folder is
/// left as it is and refused (it may hold a user's files).
fn prepare_work_folder(work: &std::path::Path) -> Result<(), String> {
    if work.join(WORK_FOLDER_MARKER).is_file() {
        std::fs::remove_dir_all(work).map_err(|e| format!("cannot empty {}: {e}", work.display()))?;
    } else if work.exists() {
        let mut entries = std::fs::read_dir(work).map_err(|e| format!("{}: {e}", work.display()))?;
        if entries.next().is_some() {
            return Err(format!(
                "{} exists and was not made by colmap_run (no {WORK_FOLDER_MARKER} in it): it is left as it is; \
                 set poses.colmap_run.work_dir to another folder, or remove this one",
                work.display()
            ));
        }
    }
    std::fs::create_dir_all(work).map_err(|e| format!("{}: {e}", work.display()))?;
    std::fs::write(
        work.join(WORK_FOLDER_MARKER),
        "COLMAP work folder of countertop's colmap_run; emptied by the next run\n",
    )
    .map_err(|e| format!("{}: {e}", work.join(WORK_FOLDER_MARKER).display()))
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
        let folder = work_folder_name(&scene.name);
        let work = if self.params.work_dir.is_empty() {
            std::env::temp_dir().join(format!("countertop-colmap-{folder}-{}-{}", ctx.seed, std::process::id()))
        } else {
            std::path::PathBuf::from(&self.params.work_dir).join(&folder)
        };
        let images = work.join("images");
        let sparse = work.join("sparse");
        prepare_work_folder(&work).map_err(err)?;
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
            if let Ok((m, _)) = countertop_datasets::colmap::read_model(&e.path())
                && best.as_ref().is_none_or(|b| m.images.len() > b.images.len())
            {
                best = Some(m);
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

/// The format of a `trajectory` file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrajectoryFormat {
    /// `redwood_log` for a `.log` file, else `tum`.
    #[default]
    Auto,
    /// TUM: `timestamp tx ty tz qx qy qz qw` per line, camera to world.
    Tum,
    /// Redwood / Open3D `.log`: blocks of `i j k` and a 4x4 camera-to-world matrix.
    RedwoodLog,
}

/// How `trajectory` poses are matched to frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrajectoryMatch {
    /// `timestamp` for TUM files, `index` for `.log` files.
    #[default]
    Auto,
    /// The pose nearest in time to the frame's timestamp (its name, or its colour file's
    /// stem, as a number of seconds), within `max_time_difference_s`, each pose used once
    /// (TUM's `associate.py`). TUM files only.
    Timestamp,
    /// Pose `i` to frame `i`: by the block's first id for `.log`, by line order for TUM.
    Index,
}

/// Parameters of `kind = "trajectory"`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryParams {
    /// The trajectory file, relative to the scene's folder (or absolute).
    pub path: String,
    /// `auto`, `tum` or `redwood_log`.
    #[serde(default)]
    pub format: TrajectoryFormat,
    /// `auto`, `timestamp` or `index`.
    #[serde(default, rename = "match")]
    pub match_frames: TrajectoryMatch,
    /// Largest frame–pose timestamp difference, seconds (> 0; TUM's default 0.02).
    #[serde(default = "default_max_time_difference")]
    pub max_time_difference_s: f64,
    /// Fail when fewer than this fraction of frames get a pose (`[0, 1]`).
    #[serde(default = "default_min_registered")]
    pub min_registered_fraction: f64,
}

fn default_max_time_difference() -> f64 {
    countertop_datasets::tum::DEFAULT_MAX_TIME_DIFFERENCE_S
}

/// Poses from a trajectory file: TUM or Redwood `.log`, camera to world, metric.
#[derive(Debug, Clone)]
pub struct Trajectory {
    params: TrajectoryParams,
}

impl Trajectory {
    /// Check parameters and build.
    pub fn new(section: &str, params: TrajectoryParams) -> Result<Self, ConfigError> {
        if params.path.is_empty() {
            return Err(ConfigError::Invalid {
                field: format!("{section}.path"),
                value: "\"\"".into(),
                expected: "a TUM trajectory or a .log file".into(),
            });
        }
        countertop_traits::check::positive(&format!("{section}.max_time_difference_s"), params.max_time_difference_s)?;
        countertop_traits::check::in_range(
            &format!("{section}.min_registered_fraction"),
            params.min_registered_fraction,
            0.0,
            1.0,
        )?;
        if params.match_frames == TrajectoryMatch::Timestamp && params.resolved_format() == TrajectoryFormat::RedwoodLog
        {
            return Err(ConfigError::Invalid {
                field: format!("{section}.match"),
                value: "\"timestamp\"".into(),
                expected: "\"index\" or \"auto\": a .log trajectory has no timestamps".into(),
            });
        }
        Ok(Self { params })
    }
}

impl TrajectoryParams {
    /// The format, `auto` resolved by the file's extension.
    pub fn resolved_format(&self) -> TrajectoryFormat {
        match self.format {
            TrajectoryFormat::Auto if self.path.to_ascii_lowercase().ends_with(".log") => TrajectoryFormat::RedwoodLog,
            TrajectoryFormat::Auto => TrajectoryFormat::Tum,
            f => f,
        }
    }
}

/// A frame's timestamp: its name as a number, else its colour file's stem.
fn frame_timestamp(frame: &countertop_core::Frame) -> Option<f64> {
    let parse = |s: &str| s.parse::<f64>().ok().filter(|v| v.is_finite());
    parse(&frame.name).or_else(|| match &frame.source {
        countertop_core::FrameSource::Files { color_path, .. } => {
            color_path.file_stem().and_then(|s| parse(&s.to_string_lossy()))
        }
        countertop_core::FrameSource::InMemory(_) => None,
    })
}

impl PoseSource for Trajectory {
    fn name(&self) -> &str {
        "trajectory"
    }

    fn estimate(&self, scene: &Scene, _ctx: &Context) -> Result<PoseEstimate, PluginError> {
        if scene.frames.is_empty() {
            return Err(PluginError::bad_input(self.name(), format!("scene {} has no frames", scene.name)));
        }
        let path = std::path::Path::new(&self.params.path);
        let path = match (&scene.source_dir, path.is_absolute()) {
            (Some(s), false) => s.join(path),
            _ => path.to_path_buf(),
        };
        let external = |e: countertop_datasets::DatasetError| PluginError::External {
            plugin: "trajectory".into(),
            message: e.to_string(),
        };
        let n = scene.frames.len();
        let (poses, how) = match self.params.resolved_format() {
            TrajectoryFormat::RedwoodLog | TrajectoryFormat::Auto => {
                let entries = countertop_datasets::redwood::read_log(&path).map_err(external)?;
                let (poses, _) = countertop_datasets::redwood::poses_by_index(&path, &entries, n).map_err(external)?;
                (poses, "by the blocks' frame ids".to_string())
            }
            TrajectoryFormat::Tum => {
                let traj = countertop_datasets::tum::read_trajectory(&path).map_err(external)?;
                if self.params.match_frames == TrajectoryMatch::Index {
                    let poses = (0..n).map(|i| traj.get(i).map(|p| p.world_from_camera)).collect();
                    (poses, "by line order".to_string())
                } else {
                    let mut times = Vec::with_capacity(n);
                    for f in &scene.frames {
                        times.push(frame_timestamp(f).ok_or_else(|| {
                            PluginError::bad_input(
                                self.name(),
                                format!(
                                    "scene {}: frame {:?} has no timestamp (its name or colour file's stem is not a number); use match = \"index\"",
                                    scene.name, f.name
                                ),
                            )
                        })?);
                    }
                    let pose_times: Vec<f64> = traj.iter().map(|p| p.timestamp).collect();
                    let mut poses = vec![None; n];
                    for (f, p) in
                        countertop_datasets::tum::associate(&times, &pose_times, self.params.max_time_difference_s)
                    {
                        poses[f] = Some(traj[p].world_from_camera);
                    }
                    (poses, format!("by timestamp within {} s", self.params.max_time_difference_s))
                }
            }
        };
        let registered = poses.iter().flatten().count();
        if (registered as f64) < self.params.min_registered_fraction * n as f64 || registered == 0 {
            return Err(PluginError::bad_input(
                self.name(),
                format!(
                    "{}: {registered} of {n} frames of scene {} matched a pose ({how}; {} unmatched; min_registered_fraction = {})",
                    path.display(),
                    scene.name,
                    n - registered,
                    self.params.min_registered_fraction
                ),
            ));
        }
        Ok(PoseEstimate { world_from_camera: poses, sparse: None, metric: true })
    }
}

/// Register `trajectory` (called by [`register`]).
fn register_trajectory(registry: &mut Registry) {
    registry.pose_sources.register(
        "trajectory",
        factory(|section, p: TrajectoryParams| Ok(Box::new(Trajectory::new(section, p)?) as Box<dyn PoseSource>)),
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use countertop_core::{ClassSet, Frame, FrameSource, Intrinsics, Pose};
    use std::path::Path;

    #[test]
    fn the_pose_sources_pass_the_conformance_suite() {
        let mut r = Registry::default();
        register(&mut r);
        countertop_traits::conformance::pose_source(&r, "dataset", "", &[("frames = 3", "frames")]);
        // The others read files (a model, a trajectory) or run COLMAP (tests/tests/colmap_*):
        // here their parameters.
        let refuses = |kind: &str, params: &str, field: &str| {
            countertop_traits::conformance::refuses(kind, &[(params, field)], |t| r.pose_sources.build("poses", t));
        };
        refuses("colmap_model", "min_registered_fraction = 2.0", "min_registered_fraction");
        refuses("colmap_run", "matcher = \"vocabulary\"", "matcher");
        refuses("trajectory", "path = \"t.txt\"\nmax_time_difference_s = 0.0", "max_time_difference_s");
    }

    fn scene(dir: &Path, names: &[&str]) -> Scene {
        let frames = names
            .iter()
            .map(|n| Frame {
                name: n.to_string(),
                intrinsics: Intrinsics::pinhole(32, 24, 30.0, 30.0, 15.5, 11.5),
                world_from_camera: None,
                source: FrameSource::Files {
                    color_path: dir.join(format!("rgb/{n}.png")),
                    depth_path: dir.join(format!("depth/{n}.png")),
                    depth_units_per_m: 5000.0,
                    depth_encoding: Default::default(),
                },
            })
            .collect();
        Scene {
            name: "s".into(),
            frames,
            classes: ClassSet::default(),
            ground_truth: None,
            sparse: None,
            source_dir: Some(dir.to_path_buf()),
            poses_metric: true,
        }
    }

    fn build(params: toml::Value) -> Result<Box<dyn PoseSource>, ConfigError> {
        let mut r = Registry::default();
        register(&mut r);
        r.pose_sources.build("poses", &params).map(|b| b.plugin)
    }

    fn table(s: &str) -> toml::Value {
        toml::Value::Table(toml::from_str(s).unwrap())
    }

    /// A dataset at `path = "."` has an empty scene name: the work folder must not be
    /// `work_dir` itself, and a folder colmap_run did not make is never emptied.
    #[test]
    fn colmap_run_never_empties_a_folder_it_did_not_make() {
        let tmp = tempfile::tempdir().unwrap();
        let work_dir = tmp.path().join("work");
        std::fs::create_dir_all(&work_dir).unwrap();
        std::fs::write(work_dir.join("notes.txt"), "a user's file").unwrap();
        // The frames are missing, so the run stops after preparing its folder.
        let mut s = scene(tmp.path(), &["a"]);
        s.name = String::new();
        let toml =
            format!("kind = \"colmap_run\"\nwork_dir = {:?}\ncolmap = \"/nonexistent/colmap\"", work_dir.display());
        let p = build(table(&toml)).unwrap();
        assert!(p.estimate(&s, &Context::new(0)).is_err());
        assert_eq!(std::fs::read_to_string(work_dir.join("notes.txt")).unwrap(), "a user's file");
        assert!(work_dir.join("scene").join(WORK_FOLDER_MARKER).is_file(), "the scene's own folder is work/scene");
        // A scene folder with a user's files in it is refused, not emptied.
        s.name = "kitchen 1/../x".into();
        let own = work_dir.join(work_folder_name(&s.name));
        assert_eq!(own, work_dir.join("kitchen_1_.._x"));
        std::fs::create_dir_all(&own).unwrap();
        std::fs::write(own.join("keep.txt"), "mine").unwrap();
        let e = p.estimate(&s, &Context::new(0)).err().expect("refused").to_string();
        assert!(e.contains("was not made by colmap_run") && e.contains("kitchen_1_.._x"), "{e}");
        assert_eq!(std::fs::read_to_string(own.join("keep.txt")).unwrap(), "mine");
        // Its own folder is emptied and reused.
        std::fs::write(work_dir.join("scene/old.db"), "stale").unwrap();
        s.name = String::new();
        assert!(p.estimate(&s, &Context::new(0)).is_err());
        assert!(!work_dir.join("scene/old.db").exists());
        assert_eq!(work_folder_name(".."), "scene");
        assert_eq!(work_folder_name("gmu_scene_001"), "gmu_scene_001");
    }

    #[test]
    fn dataset_poses_in_sfm_units_are_not_called_metric() {
        let tmp = tempfile::tempdir().unwrap();
        let mut s = scene(tmp.path(), &["a", "b"]);
        for f in &mut s.frames {
            f.world_from_camera = Some(countertop_core::Pose::identity());
        }
        let p = build(table("kind = \"dataset\"")).unwrap();
        assert!(p.estimate(&s, &Context::new(0)).unwrap().metric);
        s.poses_metric = false;
        assert!(!p.estimate(&s, &Context::new(0)).unwrap().metric);
    }

    #[test]
    fn tum_poses_match_frames_by_timestamp() {
        let tmp = tempfile::tempdir().unwrap();
        std::fs::write(
            tmp.path().join("traj.txt"),
            "# t tx ty tz qx qy qz qw\n1.000 1 0 0 0 0 0 1\n1.033 2 0 0 0 0 1 0\n5.0 9 9 9 0 0 0 1\n",
        )
        .unwrap();
        let s = scene(tmp.path(), &["1.001", "1.04", "2.00"]);
        let p = build(table("kind = \"trajectory\"\npath = \"traj.txt\"\nmin_registered_fraction = 0.6")).unwrap();
        let e = p.estimate(&s, &Context::new(0)).unwrap();
        assert!(e.metric && e.sparse.is_none());
        assert_eq!(e.world_from_camera[0].unwrap().center(), [1.0, 0.0, 0.0]);
        // qz = 1 (xyzw order): 180 degrees about z.
        let p1 = e.world_from_camera[1].unwrap();
        assert_eq!(p1.center(), [2.0, 0.0, 0.0]);
        let x = p1.transform_point([1.0, 0.0, 0.0]);
        assert!((x[0] - 1.0).abs() < 1e-12 && x[1].abs() < 1e-12, "{x:?}");
        assert!(e.world_from_camera[2].is_none());
        // Requiring every frame: an error counting the unmatched one.
        let p = build(table("kind = \"trajectory\"\npath = \"traj.txt\"\nmin_registered_fraction = 1.0")).unwrap();
        let err = p.estimate(&s, &Context::new(0)).unwrap_err().to_string();
        assert!(err.contains("2 of 3 frames") && err.contains("1 unmatched") && err.contains("traj.txt"), "{err}");
        // A tighter window keeps 1.001 (0.001 s from 1.000) and loses 1.04 (0.007 s from 1.033).
        let p = build(table(
            "kind = \"trajectory\"\npath = \"traj.txt\"\nmax_time_difference_s = 0.005\nmin_registered_fraction = 0.3",
        ))
        .unwrap();
        let e = p.estimate(&s, &Context::new(0)).unwrap();
        let matched: Vec<bool> = e.world_from_camera.iter().map(|p| p.is_some()).collect();
        assert_eq!(matched, [true, false, false]);
    }

    #[test]
    fn log_poses_match_frames_by_index() {
        let tmp = tempfile::tempdir().unwrap();
        let poses = [Pose::identity(), Pose::look_at([1.0, 2.0, 3.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0])];
        countertop_datasets::redwood::write_log(&tmp.path().join("trajectory.log"), &poses).unwrap();
        let s = scene(tmp.path(), &["000000", "000001", "000002"]);
        let p = build(table("kind = \"trajectory\"\npath = \"trajectory.log\"")).unwrap();
        let e = p.estimate(&s, &Context::new(0)).unwrap();
        assert_eq!(e.world_from_camera[0], Some(Pose::identity()));
        let c = e.world_from_camera[1].unwrap().center();
        assert!((c[0] - 1.0).abs() < 1e-12 && (c[2] - 3.0).abs() < 1e-12);
        assert!(e.world_from_camera[2].is_none());
        // TUM by index: line order.
        std::fs::write(tmp.path().join("t.txt"), "0 1 1 1 0 0 0 1\n").unwrap();
        let p =
            build(table("kind = \"trajectory\"\npath = \"t.txt\"\nmatch = \"index\"\nmin_registered_fraction = 0.2"))
                .unwrap();
        let e = p.estimate(&scene(tmp.path(), &["a", "b"]), &Context::new(0)).unwrap();
        assert_eq!(e.world_from_camera[0].unwrap().center(), [1.0, 1.0, 1.0]);
        assert!(e.world_from_camera[1].is_none());
    }

    #[test]
    fn bad_parameters_and_files_are_refused() {
        let e =
            build(table("kind = \"trajectory\"\npath = \"a.log\"\nmatch = \"timestamp\"")).err().unwrap().to_string();
        assert!(e.contains("poses.match") && e.contains("no timestamps"), "{e}");
        let e = build(table("kind = \"trajectory\"\npath = \"a.txt\"\nmax_time_difference_s = 0"))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("poses.max_time_difference_s"), "{e}");
        let e = build(table("kind = \"trajectory\"\npath = \"a.txt\"\nformat = \"kitti\"")).err().unwrap().to_string();
        assert!(e.contains("format") && e.contains("kitti"), "{e}");
        let e = build(table("kind = \"trajectory\"\npath = \"a.txt\"\nfoo = 1")).err().unwrap().to_string();
        assert!(e.contains("foo"), "{e}");
        let tmp = tempfile::tempdir().unwrap();
        std::fs::write(tmp.path().join("t.txt"), "0 1 1 1 0 0 0\n").unwrap();
        let p = build(table("kind = \"trajectory\"\npath = \"t.txt\"")).unwrap();
        let e = p.estimate(&scene(tmp.path(), &["0"]), &Context::new(0)).unwrap_err().to_string();
        assert!(e.contains("t.txt line 1") && e.contains("7 fields"), "{e}");
        // Frames without timestamps.
        std::fs::write(tmp.path().join("t.txt"), "0 1 1 1 0 0 0 1\n").unwrap();
        let e = p.estimate(&scene(tmp.path(), &["rgb_1"]), &Context::new(0)).unwrap_err().to_string();
        assert!(e.contains("rgb_1") && e.contains("no timestamp"), "{e}");
    }
}
