//! The dataset kinds read from disk: `gmu_kitchens`, `washington_v2`, `washington_v1`, `tum_rgbd`, `redwood`,
//! `rgbd_folder`, `shelf_tote` and `bigbird`, each a thin [`DatasetSource`] over its reader in
//! `countertop-datasets`.

use countertop_core::Intrinsics;
use countertop_datasets::{DatasetError, bigbird, gmu, redwood, rgbd_folder, shelf_tote, tum, washington};
use countertop_traits::{ConfigError, Context, DatasetSource, LoadedScene, PluginError, Registry, check, factory};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

fn external(kind: &str, e: DatasetError) -> PluginError {
    PluginError::External { plugin: kind.to_string(), message: e.to_string() }
}

/// Where each real dataset comes from and the layout its reader expects, for the error when
/// its folder is not there.
fn origin(kind: &str) -> &'static str {
    match kind {
        "gmu_kitchens" => {
            "GMU Kitchens comes from https://cs.gmu.edu/~robot/gmu-kitchens.html; the reader expects \
             GMU_Kitchens/gmu_scene_00k/{Images/rgb_N.png, Depths/depth_N.png} and \
             GMU_Kitchens/gmu-kitchens_info/ (poses, calibration, boxes); `countertop synth --out DIR` \
             writes the built-in benchmark in that layout"
        }
        "washington_v2" => {
            "Washington RGB-D Scenes v2 comes from https://rgbd-dataset.cs.washington.edu/dataset/rgbd-scenes-v2/; \
             the reader expects rgbd-scenes-v2/imgs/scene_NN/NNNNN-{color,depth}.png and \
             rgbd-scenes-v2/pc/NN.{ply,pose,label}; `countertop synth --out DIR` writes easy scenes in that layout"
        }
        "washington_v1" => {
            "Washington RGB-D Scenes v1 comes from https://rgbd-dataset.cs.washington.edu/dataset/rgbd-scenes/; the \
             reader expects rgbd-scenes/<scene>/<scene>_<seq>/<scene>_<seq>_<i>.png with <scene>_<seq>_<i>_depth.png \
             and the boxes in <scene>_<seq>.mat"
        }
        "tum_rgbd" => {
            "TUM RGB-D comes from https://cvg.cit.tum.de/data/datasets/rgbd-dataset/download; the reader expects a \
             sequence folder (or a folder of them) with rgb.txt, depth.txt, rgb/, depth/ and groundtruth.txt"
        }
        "redwood" => {
            "Redwood RGB-D sequences come from http://redwood-data.org/indoor_lidar_rgbd/ (or Open3D's samples); \
             the reader expects a sequence folder (or a folder of them) with image/ or color/, depth/ and \
             optionally trajectory.log"
        }
        "rgbd_folder" => {
            "an RGB-D folder is one's own capture: the reader expects <name>_rgb.<png|jpg|tiff> beside \
             <name>_depth.<png|tiff> (16-bit) or organized <name>.pcd clouds, in the folder or its subfolders (one \
             scene each), optionally boxes.toml; tests/real/pcl/ is an example"
        }
        "shelf_tote" => {
            "the Shelf & Tote benchmark (Amazon Picking Challenge 2016) comes from https://vision.princeton.edu/projects/2016/apc/ \
             (a sample scene in github.com/andyzeng/apc-vision-toolbox, data/sample/); the reader expects scene folders \
             holding cam.info.txt, frame-XXXXXX.color.png, frame-XXXXXX.depth.png and segm/frame-XXXXXX.segm.png, with \
             the calibration/ folder beside them"
        }
        "bigbird" => {
            "BigBird comes from https://rll.berkeley.edu/bigbird/; the reader expects <object>/NP{1..5}_{angle}.jpg \
             with masks/ and calibration.h5 per object"
        }
        _ => "see the book's data pages (docs/src/data/) for the layout",
    }
}

/// The dataset's folder, or an error naming it, where the dataset comes from and its layout.
fn existing_root(kind: &str, path: &Path) -> Result<(), PluginError> {
    if path.exists() {
        return Ok(());
    }
    Err(PluginError::bad_input(kind, format!("{}: no such folder. {}", path.display(), origin(kind))))
}

/// The scene names of a reader's scene folders (their folder names).
fn dir_names(kind: &str, dirs: Result<Vec<PathBuf>, DatasetError>) -> Result<Vec<String>, PluginError> {
    Ok(dirs.map_err(|e| external(kind, e))?.iter().map(|d| dir_name(d)).collect())
}

fn dir_name(d: &Path) -> String {
    d.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default()
}

/// The folder of scene `name` among `dirs` (named as [`DatasetSource::scenes`] names them).
fn find_dir(kind: &str, dirs: Vec<PathBuf>, name: &str, root: &Path) -> Result<PathBuf, PluginError> {
    dirs.into_iter()
        .find(|d| dir_name(d) == name)
        .ok_or_else(|| PluginError::bad_input(kind, format!("{name:?} is not a scene under {}", root.display())))
}

fn notes(scene: countertop_core::Scene, n: gmu::LoadNotes) -> LoadedScene {
    LoadedScene { scene, notes: n.found, warnings: n.warnings, made_dir: None }
}

/// A pinhole colour camera given in the configuration.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsParams {
    /// Width the values are for, pixels (scaled when the images differ).
    pub width: u32,
    /// Height the values are for, pixels.
    pub height: u32,
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (OpenCV convention).
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
}

impl IntrinsicsParams {
    /// As core intrinsics (no distortion).
    pub fn to_intrinsics(&self) -> Intrinsics {
        Intrinsics::pinhole(self.width, self.height, self.fx, self.fy, self.cx, self.cy)
    }

    fn validate(&self, section: &str) -> Result<(), ConfigError> {
        let f = |k: &str| format!("{section}.intrinsics.{k}");
        check::count(&f("width"), self.width as u64, 1, 100_000)?;
        check::count(&f("height"), self.height as u64, 1, 100_000)?;
        check::positive(&f("fx"), self.fx)?;
        check::positive(&f("fy"), self.fy)?;
        for (k, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return Err(ConfigError::Invalid {
                    field: f(k),
                    value: v.to_string(),
                    expected: "a finite number".into(),
                });
            }
        }
        Ok(())
    }
}

/// `kind = "gmu_kitchens"`: GMU Kitchens on disk (a download, or `countertop synth` output).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GmuParams {
    /// The folder holding `GMU_Kitchens/` (or that folder itself); relative paths are taken
    /// from the working directory.
    pub path: PathBuf,
}

struct Gmu(GmuParams);

impl DatasetSource for Gmu {
    fn name(&self) -> &str {
        "gmu_kitchens"
    }
    fn scenes(&self) -> Result<Vec<String>, PluginError> {
        existing_root(self.name(), &self.0.path)?;
        dir_names(self.name(), gmu::scene_dirs(&self.0.path))
    }
    fn load(&self, name: &str, max_frames: Option<usize>, _: &Context) -> Result<LoadedScene, PluginError> {
        let dirs = gmu::scene_dirs(&self.0.path).map_err(|e| external(self.name(), e))?;
        let dir = find_dir(self.name(), dirs, name, &self.0.path)?;
        let (scene, n) = gmu::load_scene(&self.0.path, &dir, max_frames).map_err(|e| external(self.name(), e))?;
        Ok(notes(scene, n))
    }
}

/// `kind = "washington_v2"`: Washington RGB-D Scenes v2 on disk; boxes are made from the
/// labelled 3D points with a depth test, as v2 ships none.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WashingtonParams {
    /// The folder holding `rgbd-scenes-v2/` (or that folder itself).
    pub path: PathBuf,
}

struct Washington(WashingtonParams);

impl DatasetSource for Washington {
    fn name(&self) -> &str {
        "washington_v2"
    }
    fn scenes(&self) -> Result<Vec<String>, PluginError> {
        existing_root(self.name(), &self.0.path)?;
        washington::scene_names(&self.0.path).map_err(|e| external(self.name(), e))
    }
    fn load(&self, name: &str, max_frames: Option<usize>, _: &Context) -> Result<LoadedScene, PluginError> {
        let mut scene = washington::load_scene(&self.0.path, name, max_frames).map_err(|e| external(self.name(), e))?;
        if let Some(gt) = &mut scene.ground_truth {
            let params =
                countertop_pipeline::annotate::AnnotateParams { depth_tolerance_m: 0.03, min_visible_points: 30 };
            gt.boxes_per_frame =
                countertop_pipeline::annotate::boxes_from_segments(&scene.frames, &gt.objects, &params)
                    .map_err(|e| PluginError::External { plugin: self.name().into(), message: e.to_string() })?;
        }
        Ok(LoadedScene {
            scene,
            notes: vec!["boxes projected from the labelled 3D points (depth test 3 cm)".to_string()],
            warnings: Vec::new(),
            made_dir: None,
        })
    }
}

/// `kind = "washington_v1"`: Washington RGB-D Scenes v1 sequences (no camera poses: single-view
/// methods), boxes from each sequence's `.mat`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WashingtonV1Params {
    /// The folder holding `rgbd-scenes/` (or that folder itself).
    pub path: PathBuf,
}

struct WashingtonV1(WashingtonV1Params);

impl DatasetSource for WashingtonV1 {
    fn name(&self) -> &str {
        "washington_v1"
    }
    fn scenes(&self) -> Result<Vec<String>, PluginError> {
        existing_root(self.name(), &self.0.path)?;
        washington::v1_sequence_names(&self.0.path).map_err(|e| external(self.name(), e))
    }
    fn load(&self, name: &str, max_frames: Option<usize>, _: &Context) -> Result<LoadedScene, PluginError> {
        let mut warnings = Vec::new();
        let scene = washington::load_v1_sequence(&self.0.path, name, max_frames, &mut warnings)
            .map_err(|e| external(self.name(), e))?;
        Ok(LoadedScene {
            scene,
            notes: vec!["Washington RGB-D Scenes v1: no camera poses (single view); camera 570.3 px".into()],
            warnings,
            made_dir: None,
        })
    }
}

/// `kind = "tum_rgbd"`: TUM RGB-D sequences, colour, depth and ground truth associated by
/// timestamp.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TumParams {
    /// A sequence folder (holding `rgb.txt`) or a folder of them.
    pub path: PathBuf,
    /// Largest colour–depth and colour–pose timestamp difference, seconds (> 0).
    #[serde(default = "d_max_time_difference")]
    pub max_time_difference_s: f64,
    /// The colour camera; absent: TUM's Freiburg 1/2/3 defaults, from the folder name.
    #[serde(default)]
    pub intrinsics: Option<IntrinsicsParams>,
}

fn d_max_time_difference() -> f64 {
    tum::DEFAULT_MAX_TIME_DIFFERENCE_S
}

struct Tum(TumParams);

impl DatasetSource for Tum {
    fn name(&self) -> &str {
        "tum_rgbd"
    }
    fn scenes(&self) -> Result<Vec<String>, PluginError> {
        existing_root(self.name(), &self.0.path)?;
        dir_names(self.name(), tum::sequence_dirs(&self.0.path))
    }
    fn load(&self, name: &str, max_frames: Option<usize>, _: &Context) -> Result<LoadedScene, PluginError> {
        let dirs = tum::sequence_dirs(&self.0.path).map_err(|e| external(self.name(), e))?;
        let dir = find_dir(self.name(), dirs, name, &self.0.path)?;
        let opts = tum::TumOptions {
            max_time_difference_s: self.0.max_time_difference_s,
            intrinsics: self.0.intrinsics.as_ref().map(IntrinsicsParams::to_intrinsics),
            max_frames,
        };
        let (scene, n) = tum::load_sequence(&dir, &opts).map_err(|e| external(self.name(), e))?;
        Ok(notes(scene, n))
    }
}

/// `kind = "redwood"`: Redwood / Open3D RGB-D folders (`image/` or `color/`, and `depth/`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RedwoodParams {
    /// A sequence folder or a folder of them.
    pub path: PathBuf,
    /// The `.log` trajectory (camera to world, frames by index), relative to each sequence
    /// folder (or absolute); absent: the sequence's `trajectory.log` when there is one, else
    /// no poses.
    #[serde(default)]
    pub trajectory: Option<PathBuf>,
    /// The colour camera; absent: PrimeSense's 525 525 319.5 239.5 at 640x480.
    #[serde(default)]
    pub intrinsics: Option<IntrinsicsParams>,
}

struct Redwood(RedwoodParams);

impl DatasetSource for Redwood {
    fn name(&self) -> &str {
        "redwood"
    }
    fn scenes(&self) -> Result<Vec<String>, PluginError> {
        existing_root(self.name(), &self.0.path)?;
        dir_names(self.name(), redwood::sequence_dirs(&self.0.path))
    }
    fn load(&self, name: &str, max_frames: Option<usize>, _: &Context) -> Result<LoadedScene, PluginError> {
        let dirs = redwood::sequence_dirs(&self.0.path).map_err(|e| external(self.name(), e))?;
        let d = find_dir(self.name(), dirs, name, &self.0.path)?;
        let trajectory = match &self.0.trajectory {
            Some(t) => Some(d.join(t)),
            None => Some(d.join("trajectory.log")).filter(|t| t.is_file()),
        };
        let opts = redwood::RedwoodOptions {
            trajectory,
            intrinsics: self.0.intrinsics.as_ref().map(IntrinsicsParams::to_intrinsics),
            max_frames,
        };
        let (scene, n) = redwood::load_sequence(&d, &opts).map_err(|e| external(self.name(), e))?;
        Ok(notes(scene, n))
    }
}

/// `kind = "rgbd_folder"`: a folder of one's own RGB-D pairs or organized PCD clouds (or a
/// folder of such folders, one scene each), with optional `boxes.toml` ground truth; see
/// [`rgbd_folder`].
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RgbdFolderParams {
    /// A folder of frames or a folder of them.
    pub path: PathBuf,
    /// The colour camera; absent: a PCL grabber XML beside each frame, or a PCD cloud's grid.
    #[serde(default)]
    pub intrinsics: Option<IntrinsicsParams>,
    /// Depth units per metre of the 16-bit depth images (1000: millimetres).
    #[serde(default = "d_depth_units")]
    pub depth_units_per_m: f64,
}

fn d_depth_units() -> f64 {
    1000.0
}

struct RgbdFolder(RgbdFolderParams);

impl DatasetSource for RgbdFolder {
    fn name(&self) -> &str {
        "rgbd_folder"
    }
    fn scenes(&self) -> Result<Vec<String>, PluginError> {
        existing_root(self.name(), &self.0.path)?;
        dir_names(self.name(), rgbd_folder::scene_dirs(&self.0.path))
    }
    fn load(&self, name: &str, max_frames: Option<usize>, _: &Context) -> Result<LoadedScene, PluginError> {
        let dirs = rgbd_folder::scene_dirs(&self.0.path).map_err(|e| external(self.name(), e))?;
        let d = find_dir(self.name(), dirs, name, &self.0.path)?;
        let opts = rgbd_folder::FolderOptions {
            intrinsics: self.0.intrinsics.as_ref().map(IntrinsicsParams::to_intrinsics),
            depth_units_per_m: self.0.depth_units_per_m as f32,
            max_frames,
        };
        let (scene, n) = rgbd_folder::load_scene(&d, &opts).map_err(|e| external(self.name(), e))?;
        Ok(notes(scene, n))
    }
}

/// `kind = "shelf_tote"`: the Amazon Picking Challenge 2016 "Shelf & Tote" benchmark, scene
/// folders as the benchmark ships them (see [`shelf_tote`]).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShelfToteParams {
    /// A scene folder (holding `cam.info.txt`) or a folder of them (up to four levels down).
    pub path: PathBuf,
    /// `calibrated`: each frame's pose from the `calibration/` folder's camera-to-pivot poses,
    /// as the benchmark's evaluation does (the recorded ones where no such folder is found);
    /// `recorded`: the poses in `cam.info.txt`.
    #[serde(default = "d_shelf_poses")]
    pub poses: String,
    /// The `calibration/` folder; absent: looked for in the scene's parent, grandparent and
    /// great-grandparent folders.
    #[serde(default)]
    pub calibration: Option<PathBuf>,
}

fn d_shelf_poses() -> String {
    "calibrated".into()
}

struct ShelfTote(ShelfToteParams, shelf_tote::PoseChoice);

impl DatasetSource for ShelfTote {
    fn name(&self) -> &str {
        "shelf_tote"
    }
    fn scenes(&self) -> Result<Vec<String>, PluginError> {
        existing_root(self.name(), &self.0.path)?;
        let dirs = shelf_tote::scene_dirs(&self.0.path).map_err(|e| external(self.name(), e))?;
        Ok(dirs.iter().map(|d| shelf_tote::scene_name(&self.0.path, d)).collect())
    }
    fn load(&self, name: &str, max_frames: Option<usize>, _: &Context) -> Result<LoadedScene, PluginError> {
        let dirs = shelf_tote::scene_dirs(&self.0.path).map_err(|e| external(self.name(), e))?;
        let dir = dirs.into_iter().find(|d| shelf_tote::scene_name(&self.0.path, d) == name).ok_or_else(|| {
            PluginError::bad_input(self.name(), format!("{name:?} is not a scene under {}", self.0.path.display()))
        })?;
        let opts = shelf_tote::ShelfToteOptions { calibration: self.0.calibration.clone(), poses: self.1, max_frames };
        let (scene, n) = shelf_tote::load_scene(&self.0.path, &dir, &opts).map_err(|e| external(self.name(), e))?;
        Ok(notes(scene, n))
    }
}

/// `kind = "bigbird"`: BigBird turntable objects, one scene per object, its views as frames,
/// ground-truth boxes from the masks.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BigBirdParams {
    /// The folder holding `BigBird/` (or that folder itself).
    pub path: PathBuf,
    /// Object folder names to use (all when absent); the same as `scenes`.
    #[serde(default)]
    pub objects: Option<Vec<String>>,
}

struct BigBird(BigBirdParams);

impl DatasetSource for BigBird {
    fn name(&self) -> &str {
        "bigbird"
    }
    fn unrunnable(&self) -> Option<String> {
        Some(
            "BigBird objects are turntable views, not scenes: their depth (`.h5`, 640x480) is not registered to the \
             colour views and the views have no world poses, so there is nothing to fuse or to propose from; \
             a run needs a scene dataset (builtin, gmu_kitchens, washington_v2, washington_v1, tum_rgbd, redwood, rgbd_folder, shelf_tote)"
                .into(),
        )
    }
    fn scenes(&self) -> Result<Vec<String>, PluginError> {
        existing_root(self.name(), &self.0.path)?;
        let mut names = bigbird::object_names(&self.0.path).map_err(|e| external(self.name(), e))?;
        if let Some(want) = &self.0.objects {
            for w in want {
                if !names.contains(w) {
                    return Err(PluginError::bad_input(
                        self.name(),
                        format!("dataset.objects: {w:?} is not an object folder under {}", self.0.path.display()),
                    ));
                }
            }
            names.retain(|n| want.contains(n));
        }
        Ok(names)
    }
    fn load(&self, name: &str, max_frames: Option<usize>, _: &Context) -> Result<LoadedScene, PluginError> {
        let opts = bigbird::BigBirdOptions { max_frames };
        let (scene, n) = bigbird::load_object(&self.0.path, name, &opts).map_err(|e| external(self.name(), e))?;
        Ok(notes(scene, n))
    }
}

/// Register the kinds read from disk.
pub fn register(registry: &mut Registry) {
    let d = &mut registry.datasets;
    d.register("gmu_kitchens", factory(|_, p: GmuParams| Ok(Box::new(Gmu(p)) as Box<dyn DatasetSource>)));
    d.register(
        "washington_v2",
        factory(|_, p: WashingtonParams| Ok(Box::new(Washington(p)) as Box<dyn DatasetSource>)),
    );
    d.register(
        "washington_v1",
        factory(|_, p: WashingtonV1Params| Ok(Box::new(WashingtonV1(p)) as Box<dyn DatasetSource>)),
    );
    d.register(
        "tum_rgbd",
        factory(|s, p: TumParams| {
            check::positive(&format!("{s}.max_time_difference_s"), p.max_time_difference_s)?;
            if let Some(k) = &p.intrinsics {
                k.validate(s)?;
            }
            Ok(Box::new(Tum(p)) as Box<dyn DatasetSource>)
        }),
    );
    d.register(
        "redwood",
        factory(|s, p: RedwoodParams| {
            if let Some(k) = &p.intrinsics {
                k.validate(s)?;
            }
            Ok(Box::new(Redwood(p)) as Box<dyn DatasetSource>)
        }),
    );
    d.register(
        "rgbd_folder",
        factory(|s, p: RgbdFolderParams| {
            check::positive(&format!("{s}.depth_units_per_m"), p.depth_units_per_m)?;
            if let Some(k) = &p.intrinsics {
                k.validate(s)?;
            }
            Ok(Box::new(RgbdFolder(p)) as Box<dyn DatasetSource>)
        }),
    );
    d.register(
        "shelf_tote",
        factory(|s, p: ShelfToteParams| {
            let choice = match p.poses.as_str() {
                "calibrated" => shelf_tote::PoseChoice::Calibrated,
                "recorded" => shelf_tote::PoseChoice::Recorded,
                other => {
                    return Err(ConfigError::Invalid {
                        field: format!("{s}.poses"),
                        value: format!("{other:?}"),
                        expected: "\"calibrated\" or \"recorded\"".into(),
                    });
                }
            };
            Ok(Box::new(ShelfTote(p, choice)) as Box<dyn DatasetSource>)
        }),
    );
    d.register("bigbird", factory(|_, p: BigBirdParams| Ok(Box::new(BigBird(p)) as Box<dyn DatasetSource>)));
}
