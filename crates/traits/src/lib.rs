//! # countertop-traits: the swap points
//!
//! Six extension points, each a small trait with a written contract:
//!
//! | trait | input | output |
//! |---|---|---|
//! | [`DatasetSource`] | its configuration (a folder, a preset) | scenes: frames, classes, ground truth |
//! | [`PoseSource`] | a [`Scene`] | `world_from_camera` per frame, maybe a sparse model |
//! | [`PlaneDetector`] | a cloud (metres) | planes with inlier indices, largest first |
//! | [`Clusterer`] | a cloud and a radius (metres) | a cluster label per point |
//! | [`ProposalGenerator`] | a scene with poses, a fused cloud, a plane detector and a clusterer | 3D proposals and 2D boxes per frame |
//! | [`Classifier`] | labelled image patches | class scores per patch |
//!
//! Every call gets a [`Context`]: the seed its random choices derive from, the recording
//! [`Sink`] it logs its intermediates to (planes, levels, clusters, loss curves, where they are
//! computed), and a work folder for resumable state (checkpoints).
//!
//! An experiment file picks one implementation per point with `kind = "..."` plus that
//! implementation's own typed parameters. The [`Registry`] maps kinds to factories; built-in
//! plugins are registered by the runner (`countertop_runner::builtin_registry`), and a user's
//! own `main` can register more before running (`countertop_cli::main_with`). Every factory
//! turns its TOML table into checked parameters or a [`ConfigError`] that names the field.
//!
//! Each trait has a conformance suite in [`conformance`] (empty and one-point input, invalid
//! parameters, determinism under a seed, the output contract) that a plugin's tests run.
//!
//! # Example: a clusterer, registered and built from its TOML table
//!
//! ```
//! use countertop_core::PointCloud;
//! use countertop_traits::{ClusterId, Clusterer, ConfigError, Context, PluginError, Registry, check, factory};
//!
//! /// `kind = "one_cluster"`: every point in one cluster (a clusterer needs nothing more).
//! #[derive(serde::Serialize, serde::Deserialize)]
//! #[serde(deny_unknown_fields)]
//! struct OneClusterParams {
//!     /// Fewer points than this are noise (>= 1).
//!     #[serde(default = "one")]
//!     min_points: u64,
//! }
//! fn one() -> u64 {
//!     1
//! }
//!
//! struct OneCluster(OneClusterParams);
//!
//! impl Clusterer for OneCluster {
//!     fn name(&self) -> &str {
//!         "one_cluster"
//!     }
//!     fn cluster(&self, cloud: &PointCloud, radius_m: f32, _ctx: &Context) -> Result<Vec<Option<ClusterId>>, PluginError> {
//!         if !(radius_m > 0.0) {
//!             return Err(PluginError::bad_input("one_cluster", format!("radius {radius_m} m: expected > 0")));
//!         }
//!         let label = (cloud.len() as u64 >= self.0.min_points).then_some(0);
//!         Ok(vec![label; cloud.len()])
//!     }
//! }
//!
//! let mut registry = Registry::default();
//! registry.clusterers.register(
//!     "one_cluster",
//!     factory(|section, p: OneClusterParams| {
//!         check::at_least(&format!("{section}.min_points"), p.min_points, 1)?;
//!         Ok(Box::new(OneCluster(p)) as Box<dyn Clusterer>)
//!     }),
//! );
//!
//! // `[clusterer]` of an experiment file, as the runner hands it over.
//! let section: toml::Value = toml::from_str("kind = \"one_cluster\"\n[one_cluster]\nmin_points = 2").unwrap();
//! let built = registry.clusterers.build("clusterer", &section).unwrap();
//! let cloud = PointCloud::from_positions(vec![[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.0, 0.1, 1.0]]);
//! let labels = built.plugin.cluster(&cloud, 0.05, &Context::new(0)).unwrap();
//! assert_eq!(labels, vec![Some(0); 3]);
//! // The resolved parameters (defaults filled in) are what a run's config.toml records.
//! assert_eq!(built.resolved["one_cluster"]["min_points"].as_integer(), Some(2));
//!
//! // A bad value is an error naming the dotted key, never a panic.
//! let bad: toml::Value = toml::from_str("kind = \"one_cluster\"\nmin_points = 0").unwrap();
//! let Err(e) = registry.clusterers.build("clusterer", &bad) else { panic!("min_points = 0 was accepted") };
//! assert_eq!(e.field(), "clusterer.min_points");
//! assert!(matches!(e, ConfigError::Invalid { .. }));
//! ```

#![warn(missing_docs)]

mod config;
pub mod conformance;
mod dataset;
mod registry;
mod sink;

pub use config::{ConfigError, check, parse_params, show};
pub use dataset::{DatasetSource, LoadedScene, TurntableSource};
pub use registry::{Built, Factory, KindRegistry, Registry, factory};
pub use sink::{LogItem, MemorySink, NullSink, Sink, SinkError};

use countertop_core::{Box2, ClassSet, Frame, PointCloud, Pose, Proposal2d, Proposal3d, Rgb8Image, Scene, SparseModel};
use std::path::Path;

/// The error every plugin returns: what went wrong, in words a researcher can act on.
#[derive(Debug, thiserror::Error)]
pub enum PluginError {
    /// The input cannot be processed (too few points, no frames, missing poses...).
    #[error("{plugin}: {message}")]
    BadInput {
        /// The plugin's `name()`.
        plugin: String,
        /// What is wrong with the input and what was expected.
        message: String,
    },
    /// An external tool or file failed.
    #[error("{plugin}: {message}")]
    External {
        /// The plugin's `name()`.
        plugin: String,
        /// What failed, with the command or file.
        message: String,
    },
    /// The core model rejected a value.
    #[error(transparent)]
    Core(#[from] countertop_core::CoreError),
    /// Logging to the recording failed.
    #[error(transparent)]
    Recording(#[from] SinkError),
}

impl PluginError {
    /// A [`PluginError::BadInput`].
    pub fn bad_input(plugin: &str, message: impl Into<String>) -> Self {
        Self::BadInput { plugin: plugin.to_string(), message: message.into() }
    }

    /// A cloud with a NaN or infinite point, refused: plane detectors and clusterers answer
    /// from finite points only (fusion drops invalid depth, so such a point comes from a
    /// plugin's or a file's bug; answering from it gave planes and clusters without a word).
    pub fn check_finite_cloud(plugin: &str, cloud: &countertop_core::PointCloud) -> Result<(), Self> {
        match cloud.positions_m.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
            None => Ok(()),
            Some(i) => Err(Self::bad_input(
                plugin,
                format!(
                    "point {i} of {} is {:?}: not finite (the cloud must hold finite points)",
                    cloud.positions_m.len(),
                    cloud.positions_m[i]
                ),
            )),
        }
    }
}

/// Things every stage may use: the seed its random choices derive from, the recording sink
/// it logs its intermediates to, and a folder for state that survives an interrupted run.
#[derive(Clone, Copy)]
pub struct Context<'a> {
    /// Seed for this call; the runner derives it from the experiment's seed and the stage.
    pub seed: u64,
    /// Where intermediates go (see [`LogItem`]); [`NullSink`] when nothing is recorded.
    pub sink: &'a dyn Sink,
    /// A folder that belongs to this call's stage and survives an interruption of the run
    /// (the AlexNet plugin keeps its checkpoints there, so a killed training resumes); `None`
    /// when the stage has none (no cache).
    pub work_dir: Option<&'a Path>,
}

impl std::fmt::Debug for Context<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Context")
            .field("seed", &self.seed)
            .field("recording", &self.sink.enabled())
            .field("work_dir", &self.work_dir)
            .finish()
    }
}

static NULL_SINK: NullSink = NullSink;

impl Context<'static> {
    /// A context with `seed`, logging nowhere, without a work folder.
    pub fn new(seed: u64) -> Self {
        Self { seed, sink: &NULL_SINK, work_dir: None }
    }
}

impl<'a> Context<'a> {
    /// This context's seed mixed with `other` (a plugin's own `seed` option, a replicate's
    /// number): see [`mix_seeds`].
    pub fn mixed(&self, other: u64) -> u64 {
        mix_seeds(self.seed, other)
    }

    /// The same context with another seed.
    pub fn with_seed(self, seed: u64) -> Self {
        Self { seed, ..self }
    }

    /// The same context logging to `sink`.
    pub fn with_sink<'b>(self, sink: &'b dyn Sink) -> Context<'b>
    where
        'a: 'b,
    {
        Context { seed: self.seed, sink, work_dir: self.work_dir }
    }

    /// The same context with `dir` as its work folder.
    pub fn with_work_dir<'b>(self, dir: &'b Path) -> Context<'b>
    where
        'a: 'b,
    {
        Context { seed: self.seed, sink: self.sink, work_dir: Some(dir) }
    }

    /// The same context logging nowhere (work whose intermediates are not shown, such as a
    /// per-frame plane search).
    pub fn unrecorded(self) -> Self {
        Self { sink: &NULL_SINK, ..self }
    }

    /// Log `item` to the sink (see [`Sink::log`]).
    pub fn log(&self, item: LogItem<'_>) -> Result<(), PluginError> {
        Ok(self.sink.log(item)?)
    }

    /// Whether the sink records anything.
    pub fn recording(&self) -> bool {
        self.sink.enabled()
    }
}

/// Mix two seeds into one: SplitMix64's finaliser of their combination, so that nearby inputs
/// (seeds 0, 1, 2) give unrelated outputs.
pub fn mix_seeds(a: u64, b: u64) -> u64 {
    let mut z = a ^ b.wrapping_mul(0x9E37_79B9_7F4A_7C15).rotate_left(17);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Poses for a scene's frames.
#[derive(Debug, Clone, Default)]
pub struct PoseEstimate {
    /// `world_from_camera` per frame (same order as `scene.frames`); `None` for a frame the
    /// source could not register.
    pub world_from_camera: Vec<Option<Pose>>,
    /// The sparse model, for sources that make one (SfM).
    pub sparse: Option<SparseModel>,
    /// Whether translations are in metres. `false` for SfM, whose scale is unknown until
    /// scale estimation.
    pub metric: bool,
}

/// Gives each frame of a scene its camera pose.
///
/// Contract: returns one entry per frame of `scene`, in order. Poses are `world_from_camera`
/// with the camera frame x right, y down, z forward. A frame that cannot be registered is
/// `None` (and the caller records a warning), never dropped from the vector. Fails when the
/// whole scene cannot be registered (no frames, a missing tool, too few registered frames).
pub trait PoseSource: Send + Sync {
    /// Unique name (the `kind` it is registered under).
    fn name(&self) -> &str;
    /// Estimate poses for every frame of `scene`.
    fn estimate(&self, scene: &Scene, ctx: &Context) -> Result<PoseEstimate, PluginError>;
}

/// A plane, `normal . p = distance_m`, with the indices of its inlier points.
#[derive(Debug, Clone, PartialEq)]
pub struct Plane {
    /// Unit normal.
    pub normal: [f32; 3],
    /// Signed distance from the origin along the normal, metres (Hesse normal form).
    pub distance_m: f32,
    /// Indices of the inliers in the input cloud (ascending, unique).
    pub inliers: Vec<u32>,
}

impl Plane {
    /// Signed distance of `p` from the plane (metres).
    pub fn signed_distance_m(&self, p: [f32; 3]) -> f32 {
        self.normal[0] * p[0] + self.normal[1] * p[1] + self.normal[2] * p[2] - self.distance_m
    }
}

/// Finds large planes (walls, counters, shelves) in a cloud.
///
/// Contract: input positions in metres in any frame; output planes in the same frame, sorted
/// by inlier count, largest first; each point is an inlier of at most one plane. An empty or
/// too small cloud gives `Ok(vec![])`, not an error. Deterministic for a given `ctx.seed`.
pub trait PlaneDetector: Send + Sync {
    /// Unique name.
    fn name(&self) -> &str;
    /// Detect planes.
    fn detect(&self, cloud: &PointCloud, ctx: &Context) -> Result<Vec<Plane>, PluginError>;
}

/// A cluster label.
pub type ClusterId = u32;

/// Groups the points of a cloud into clusters.
///
/// Contract: returns exactly one label per input point; `None` for points left unclustered
/// (noise). `radius_m` is the clusterer's spatial scale in metres (mean shift's bandwidth,
/// DBSCAN's neighbourhood). Cluster ids are `0..k` with no gaps. Empty input gives an empty
/// vector. Deterministic for a given `ctx.seed`. A non-positive radius is an error.
pub trait Clusterer: Send + Sync {
    /// Unique name.
    fn name(&self) -> &str;
    /// Cluster `cloud` at scale `radius_m`.
    fn cluster(&self, cloud: &PointCloud, radius_m: f32, ctx: &Context) -> Result<Vec<Option<ClusterId>>, PluginError>;
}

/// What a proposal generator works from.
pub struct ProposalInput<'a> {
    /// The scene, with `world_from_camera` set on every registered frame.
    pub scene: &'a Scene,
    /// The fused dense cloud in the world frame (metres), where the pipeline made one.
    pub fused_in_world: Option<&'a PointCloud>,
    /// The plane detector of the experiment.
    pub plane_detector: &'a dyn PlaneDetector,
    /// The clusterer of the experiment.
    pub clusterer: &'a dyn Clusterer,
}

/// Proposals for a scene.
#[derive(Debug, Clone, Default)]
pub struct ProposalSet {
    /// 3D proposals (empty for image-only methods). Indices refer to the cloud the generator
    /// worked on: for multi-view methods the fused cloud, or the fused cloud thinned to a
    /// working voxel (`multi_view`'s `working_voxel_m`) where it was denser.
    pub proposals3d: Vec<Proposal3d>,
    /// Per frame (same order as `scene.frames`), its 2D proposals, best first.
    pub per_frame: Vec<Vec<Proposal2d>>,
    /// Planes found on the way (indices into the same cloud as the 3D proposals'), for the recording; empty for
    /// methods that find none or work per frame.
    pub planes: Vec<Plane>,
}

impl ProposalSet {
    /// An image-only generator's set: `propose` run on each frame's colour image in turn (a
    /// frame that cannot be loaded is the error), no 3D proposals, no planes.
    pub fn from_frames(
        scene: &Scene,
        mut propose: impl FnMut(&Rgb8Image) -> Result<Vec<Proposal2d>, PluginError>,
    ) -> Result<Self, PluginError> {
        let per_frame = scene.frames.iter().map(|f| propose(&f.load()?.color)).collect::<Result<Vec<_>, _>>()?;
        Ok(Self { proposals3d: Vec::new(), per_frame, planes: Vec::new() })
    }
}

/// Which parts of a [`ProposalInput`] a generator reads, so that a cached run recomputes its
/// proposals only when one of them changes (an image-only method does not depend on the fused
/// cloud, the plane detector or the clusterer).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProposalUses {
    /// It reads `fused_in_world`.
    pub fused_cloud: bool,
    /// It calls the plane detector.
    pub plane_detector: bool,
    /// It calls the clusterer.
    pub clusterer: bool,
}

impl ProposalUses {
    /// Everything (the default).
    pub const ALL: Self = Self { fused_cloud: true, plane_detector: true, clusterer: true };
    /// Only the scene's frames (and their poses).
    pub const FRAMES_ONLY: Self = Self { fused_cloud: false, plane_detector: false, clusterer: false };
}

/// Produces category-agnostic object proposals for every frame of a scene.
///
/// Contract: `per_frame` has one entry per frame of the scene. Boxes are in pixels (see
/// [`Box2`]) and clipped to the image. At most the generator's configured budget per frame.
/// Frames without a pose get no proposals from 3D multi-view methods (not an error). What it
/// computes on the way (planes, levels, clusters, cuboids) it logs to `ctx`.
pub trait ProposalGenerator: Send + Sync {
    /// Unique name.
    fn name(&self) -> &str;
    /// Which inputs it reads (default: all of them).
    fn uses(&self) -> ProposalUses {
        ProposalUses::ALL
    }
    /// Generate proposals.
    fn propose(&self, input: &ProposalInput<'_>, ctx: &Context) -> Result<ProposalSet, PluginError>;
    /// A generator that learns from boxed scenes before it proposes (BING, a region proposal
    /// network) gives its training side here; the runner then trains one per fold (the method's
    /// `folds`) and proposes on each test scene with the model that did not see it. `None`
    /// (the default): it proposes as built.
    fn learned(&self) -> Option<&dyn LearnedProposals> {
        None
    }
}

/// The training side of a learned proposal generator.
///
/// Contract: `train` learns from `scenes` (each with ground truth: its frames' boxes; a scene
/// without is an error naming it), deterministically for `ctx.seed`, and writes the model into
/// `dir` (an existing, empty folder); it returns counts for the run's records (images, boxes,
/// seconds...). `trained` reads such a folder back into a generator proposing with that model,
/// which gives the same proposals however often it is read.
pub trait LearnedProposals: Send + Sync {
    /// Train on `scenes` and write the model into `dir`.
    fn train(&self, scenes: &[&Scene], dir: &Path, ctx: &Context) -> Result<toml::Table, PluginError>;
    /// A generator proposing with the model [`LearnedProposals::train`] wrote into `dir`.
    fn trained(&self, dir: &Path) -> Result<Box<dyn ProposalGenerator>, PluginError>;
}

/// A labelled training patch.
#[derive(Debug, Clone)]
pub struct Patch {
    /// The pixels (any size; classifiers resize).
    pub image: Rgb8Image,
    /// Index into the classifier's classes; `classes.len()` is the background class.
    pub label: usize,
}

/// Scores image patches as one of a set of classes or background.
///
/// Contract: `fit` learns from patches labelled `0..classes.len()` (objects) or
/// `classes.len()` (background); it logs its training curve (if it has one) to `ctx` as
/// [`LogItem::TrainingStep`]s, and may keep resumable state in `ctx.work_dir`. `score`
/// returns, per patch, `classes.len() + 1` scores (the last is background); larger is more
/// confident. Calling `score` before `fit` (or `load`) is an error. `save` writes the trained
/// state into a folder and `load` reads it back into a classifier built with the same
/// parameters, which then scores exactly (to the bit) as the one saved; classifiers that
/// cannot be saved keep the defaults, and are retrained whenever they are needed.
pub trait Classifier: Send {
    /// Unique name.
    fn name(&self) -> &str;
    /// Train.
    fn fit(&mut self, classes: &ClassSet, patches: &[Patch], ctx: &Context) -> Result<(), PluginError>;
    /// Score patches.
    fn score(&self, patches: &[Rgb8Image]) -> Result<Vec<Vec<f32>>, PluginError>;
    /// Whether [`Classifier::save`] and [`Classifier::load`] work.
    fn can_save(&self) -> bool {
        false
    }
    /// Write the trained state into `dir` (an existing, empty folder).
    fn save(&self, dir: &Path) -> Result<(), PluginError> {
        Err(PluginError::bad_input(
            self.name(),
            format!("cannot save a trained classifier (asked to write {})", dir.display()),
        ))
    }
    /// Read the state [`Classifier::save`] wrote into `dir`, for `classes`.
    fn load(&mut self, classes: &ClassSet, dir: &Path) -> Result<(), PluginError> {
        let _ = classes;
        Err(PluginError::bad_input(self.name(), format!("cannot load a trained classifier (from {})", dir.display())))
    }
}

/// Crop `bbox` out of a frame's colour image (clipped to the image), for classifiers.
pub fn crop(image: &Rgb8Image, bbox: &Box2) -> Option<Rgb8Image> {
    let b = bbox.clip(image.width, image.height)?;
    let (x0, y0) = (b.min_x.floor() as u32, b.min_y.floor() as u32);
    let (x1, y1) = (b.max_x.ceil() as u32, b.max_y.ceil() as u32);
    let mut out = Rgb8Image::new(x1 - x0, y1 - y0);
    for j in y0..y1 {
        for i in x0..x1 {
            out.put(i - x0, j - y0, image.get(i, j));
        }
    }
    Some(out)
}

/// Whether a frame has a pose (helper for generators that need one).
pub fn has_pose(frame: &Frame) -> bool {
    frame.world_from_camera.is_some()
}
