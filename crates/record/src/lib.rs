//! # countertop-record: everything goes into one Rerun recording
//!
//! This crate owns the **entity-path scheme** and the **timelines**; no other crate spells an
//! entity path. A researcher opening `run.rrd` in the Rerun viewer finds:
//!
//! | entity path | what | archetype |
//! |---|---|---|
//! | `world` | the world frame, z up | `ViewCoordinates` |
//! | `world/{scene}/fused` | the fused dense cloud in colour (downsampled) | `Points3D` |
//! | `world/{scene}/fused_by_class` | the same cloud coloured by ground-truth class | `Points3D` |
//! | `world/{scene}/gt/{object}` | ground-truth 3D segments | `Points3D` |
//! | `world/{scene}/sparse` | the sparse SfM points, scaled to metres | `Points3D` |
//! | `world/{scene}/planes` | plane inliers, one colour per plane | `Points3D` |
//! | `world/{scene}/clusters/{setting}` | clusters per removal level and radius | `Points3D` |
//! | `world/{scene}/working_cloud` | how far the fused cloud was thinned before the proposals (dense clouds only) | `TextDocument` |
//! | `world/{scene}/levels/{level}` | the points left at each plane-removal level | `Points3D` |
//! | `world/{scene}/proposals3d/{method}` | 3D proposal cuboids (all of them) | `Boxes3D` |
//! | `world/{scene}/curated/{method}/best` | the cuboid that best gave each ground-truth object | `Boxes3D` |
//! | `world/{scene}/curated/{method}/top` | the best-ranked cuboids | `Boxes3D` |
//! | `world/{scene}/path` | the camera path | `LineStrips3D` |
//! | `world/{scene}/cameras/{frame}` | a frustum per frame (static) | `Transform3D` + `Pinhole` |
//! | `world/{scene}/camera` | the current camera (on timeline `frame`) | `Transform3D` + `Pinhole` |
//! | `world/{scene}/camera/rgb` | its colour image (JPEG, quality 90) | `EncodedImage` |
//! | `world/{scene}/camera/depth` | its depth image (metres) | `DepthImage` |
//! | `world/{scene}/camera/gt_boxes` | ground-truth boxes | `Boxes2D` |
//! | `world/{scene}/camera/proposals/{method}` | 2D proposals (best per object) | `Boxes2D` |
//! | `plots/{plot}/{series}` | curves (recall vs IoU, losses) | `Scalars` + `SeriesLines` |
//! | `figures/{name}` | the run's PNG plots | `EncodedImage` |
//! | `summary` | the run's `results.md` | `TextDocument` |
//! | `log` | warnings (unusable frames, ...) | `TextLog` |
//!
//! Timelines: `frame` (the frame index within its scene), `iou_percent` (IoU threshold x 100
//! for recall curves), `step` (training iterations).
//!
//! A default layout (blueprint) comes with each recording: one tab per scene (the 3D world
//! beside the camera with its boxes), then a `results` tab (figures, curves, summary, log).
//! A scene's 3D view shows the fused cloud, the ground truth, the camera and the curated
//! cuboids; its planes, levels, clusters and every proposal are in the `everything` tab beside
//! it (one click away).
//!
//! Scene, frame and object names are used as single path parts; [`part`] makes any string
//! safe for that.
//!
//! The book's reference page on the recording (`docs/src/reference/recording.md`) is generated
//! from [`paths`] and a real run's recording.
//!
//! # Example
//!
//! ```
//! use countertop_core::PointCloud;
//! use countertop_record::{Recorder, paths};
//!
//! assert_eq!(paths::fused("gmu_scene_001"), "world/gmu_scene_001/fused");
//! assert_eq!(paths::level("my scene", "removed_50"), "world/my_scene/levels/removed_50");
//!
//! // A recording in memory (a run writes `run.rrd` with `Recorder::to_file`).
//! let (rec, storage) = Recorder::memory("doc-example", 1000).unwrap();
//! let cloud = PointCloud::from_positions(vec![[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]);
//! rec.cloud(&paths::fused("kitchen"), &cloud, 0.01).unwrap();
//! rec.flush().unwrap();
//! assert!(!storage.take().is_empty());
//! ```

#![warn(missing_docs)]

use countertop_core::{Box2, Cuboid, DepthImage, Intrinsics, PointCloud, Pose, Rgb8Image};
use std::path::Path;

pub mod inspect;
mod rrd_file;
pub mod sink;

pub use sink::{Scope, ScopedSink};

/// Recording errors.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The recording could not be created or written.
    #[error("recording {path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// What failed.
        message: String,
    },
    /// Logging failed.
    #[error("recording: {0}")]
    Stream(String),
}

/// The timelines, one name each.
pub mod timeline {
    /// Frame index within a scene.
    pub const FRAME: &str = "frame";
    /// IoU threshold in percent (recall curves).
    pub const IOU_PERCENT: &str = "iou_percent";
    /// Training step.
    pub const STEP: &str = "step";
}

/// The entity-path scheme (see the crate docs for the table).
pub mod paths {
    use super::part;

    /// World root.
    pub const WORLD: &str = "world";
    /// The run summary.
    pub const SUMMARY: &str = "summary";
    /// Warnings.
    pub const LOG: &str = "log";

    /// `world/{scene}`.
    pub fn scene(scene: &str) -> String {
        format!("world/{}", part(scene))
    }
    /// Fused cloud in colour.
    pub fn fused(scene: &str) -> String {
        format!("{}/fused", self::scene(scene))
    }
    /// Fused cloud by class.
    pub fn fused_by_class(scene: &str) -> String {
        format!("{}/fused_by_class", self::scene(scene))
    }
    /// A ground-truth segment.
    pub fn gt_segment(scene: &str, object: &str) -> String {
        format!("{}/gt/{}", self::scene(scene), part(object))
    }
    /// The sparse (SfM) cloud, made metric.
    pub fn sparse(scene: &str) -> String {
        format!("{}/sparse", self::scene(scene))
    }
    /// Plane inliers.
    pub fn planes(scene: &str) -> String {
        format!("{}/planes", self::scene(scene))
    }
    /// What the proposals worked on, where the fused cloud was thinned first.
    pub fn working_cloud(scene: &str) -> String {
        format!("{}/working_cloud", self::scene(scene))
    }
    /// The points left at one plane-removal level (e.g. `removed_33`).
    pub fn level(scene: &str, level: &str) -> String {
        format!("{}/levels/{}", self::scene(scene), part(level))
    }
    /// Clusters of one pipeline setting (e.g. `removed_33_r0.04`).
    pub fn clusters(scene: &str, setting: &str) -> String {
        format!("{}/clusters/{}", self::scene(scene), part(setting))
    }
    /// 3D proposals of one method.
    pub fn proposals3d(scene: &str, method: &str) -> String {
        format!("{}/proposals3d/{}", self::scene(scene), part(method))
    }
    /// The curated 3D proposals of one method (`best`: per ground-truth object; `top`: the
    /// best-ranked), shown by default where the rest are not.
    pub fn curated(scene: &str, method: &str) -> String {
        format!("{}/curated/{}", self::scene(scene), part(method))
    }
    /// Camera path.
    pub fn path(scene: &str) -> String {
        format!("{}/path", self::scene(scene))
    }
    /// Static frustum of one frame.
    pub fn frustum(scene: &str, frame: &str) -> String {
        format!("{}/cameras/{}", self::scene(scene), part(frame))
    }
    /// The moving camera.
    pub fn camera(scene: &str) -> String {
        format!("{}/camera", self::scene(scene))
    }
    /// The moving camera's colour image.
    pub fn rgb(scene: &str) -> String {
        format!("{}/rgb", camera(scene))
    }
    /// The moving camera's depth image.
    pub fn depth(scene: &str) -> String {
        format!("{}/depth", camera(scene))
    }
    /// Ground-truth boxes over the image.
    pub fn gt_boxes(scene: &str) -> String {
        format!("{}/gt_boxes", camera(scene))
    }
    /// 2D proposals of one method over the image.
    pub fn proposals2d(scene: &str, method: &str) -> String {
        format!("{}/proposals/{}", camera(scene), part(method))
    }
    /// For every object a method missed (best IoU under 0.5), the proposals that came
    /// closest, over the image (red, labelled with the object and their IoU).
    pub fn misses2d(scene: &str, method: &str) -> String {
        format!("{}/misses/{}", camera(scene), part(method))
    }
    /// Detections of one baseline over the image (correct in green, false in red).
    pub fn detections(scene: &str, baseline: &str) -> String {
        format!("{}/detections/{}", camera(scene), part(baseline))
    }
    /// Training patches of one baseline and class (over the `step` timeline).
    pub fn training_patch(baseline: &str, class: &str) -> String {
        format!("training/{}/{}", part(baseline), part(class))
    }
    /// One series of a plot.
    pub fn plot(plot: &str, series: &str) -> String {
        format!("plots/{}/{}", part(plot), part(series))
    }
    /// All series of a plot.
    pub fn plot_root(plot: &str) -> String {
        format!("plots/{}", part(plot))
    }
    /// A figure (PNG) of the run.
    pub fn figure(name: &str) -> String {
        format!("figures/{}", part(name))
    }
}

/// Make `s` safe as one entity-path part: letters, digits, `_`, `-` and `.` are kept,
/// anything else becomes `_`.
pub fn part(s: &str) -> String {
    let p: String =
        s.chars().map(|c| if c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.') { c } else { '_' }).collect();
    if p.is_empty() { "_".into() } else { p }
}

/// A palette of distinct colours (for classes, planes, clusters).
pub fn palette(i: usize) -> [u8; 3] {
    const P: [[u8; 3]; 12] = [
        [230, 25, 75],
        [60, 180, 75],
        [255, 225, 25],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
        [210, 245, 60],
        [250, 190, 212],
        [0, 128, 128],
        [170, 110, 40],
    ];
    P[i % P.len()]
}

/// Colours of the paper's first figure.
pub mod colors {
    /// Ground truth.
    pub const GT: [u8; 3] = [40, 90, 255];
    /// Correct detections / good proposals.
    pub const CORRECT: [u8; 3] = [40, 220, 60];
    /// False detections.
    pub const FALSE: [u8; 3] = [240, 40, 40];
    /// Proposals without a verdict.
    pub const PROPOSAL: [u8; 3] = [255, 200, 0];
}

/// A Rerun recording, written as the run goes.
pub struct Recorder {
    rec: rerun::RecordingStream,
    max_points: usize,
}

fn stream_err(e: impl std::fmt::Display) -> RecordError {
    RecordError::Stream(e.to_string())
}

/// The default viewer layout: a tab per scene (3D world beside its camera) and a results tab.
pub fn blueprint(scenes: &[String], plots: &[&str]) -> rerun::blueprint::Blueprint {
    blueprint_with_methods(scenes, &[], plots)
}

/// As [`blueprint`], and with two or more proposal methods, a tab beside each scene's camera
/// comparing them on the same frame: one image per method, its best boxes over the ground truth.
pub fn blueprint_with_methods(scenes: &[String], methods: &[String], plots: &[&str]) -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{
        Blueprint, ContainerLike, Horizontal, Spatial2DView, Spatial3DView, Tabs, TextDocumentView, TextLogView,
        TimePanel, TimeSeriesView, Vertical,
    };
    let mut tabs: Vec<ContainerLike> = Vec::new();
    let mut results: Vec<ContainerLike> = Vec::new();
    for p in plots {
        results.push(Spatial2DView::new(*p).with_origin(paths::figure(p)).into());
    }
    results.push(
        Vertical::new([
            TextDocumentView::new("summary").with_origin(paths::SUMMARY).into(),
            TimeSeriesView::new("curves (pick the iou_percent timeline)").with_origin("plots").into(),
            TextLogView::new("warnings").with_origin(paths::LOG).into(),
        ])
        .into(),
    );
    for s in scenes {
        tabs.push(
            Horizontal::new([
                // What reads at a glance, and beside it everything (planes, levels, clusters,
                // all the cuboids), one click away.
                Tabs::new([
                    ContainerLike::from(Spatial3DView::new(s.as_str()).with_origin(paths::scene(s)).with_contents([
                        "$origin/**",
                        "- $origin/fused_by_class",
                        "- $origin/planes",
                        "- $origin/levels/**",
                        "- $origin/clusters/**",
                        "- $origin/proposals3d/**",
                    ])),
                    Spatial3DView::new(format!("{s}: everything")).with_origin(paths::scene(s)).into(),
                ])
                .into(),
                camera_views(s, methods),
            ])
            .with_name(s.as_str())
            .into(),
        );
    }
    tabs.push(Horizontal::new(results).with_name("results").into());
    Blueprint::new(Tabs::new(tabs)).with_time_panel(TimePanel::new().with_timeline(timeline::FRAME))
}

/// A viewer to stream a recording to while it is written to its file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Viewer {
    /// Start a Rerun viewer (the `rerun` executable on PATH, as Rerun's own examples' `--spawn`)
    /// and stream to it; an already running one on Rerun's default port is reused.
    Spawn,
    /// Stream to a running viewer or server at this address: `HOST:PORT` (e.g.
    /// `127.0.0.1:9876`) or a full `rerun+http://HOST:PORT/proxy` URL.
    Connect(String),
}

impl Viewer {
    /// The gRPC proxy URL of `Connect`'s address.
    fn url(addr: &str) -> String {
        if addr.contains("://") { addr.to_string() } else { format!("rerun+http://{addr}/proxy") }
    }
}

/// Rerun's gRPC sink, for a viewer that may go away: a viewer closed in the middle of a run
/// (or one that does not keep up) is a warning, once, and the run goes on writing its file;
/// Rerun's own sink fails every later flush of the recording ("gRPC connection severed").
struct LiveSink {
    inner: rerun::sink::GrpcSink,
    url: String,
    gone: std::sync::atomic::AtomicBool,
}

impl rerun::sink::LogSink for LiveSink {
    fn send(&self, msg: re_log_types::LogMsg) {
        if !self.gone.load(std::sync::atomic::Ordering::Relaxed) {
            self.inner.send(msg);
        }
    }

    fn flush_blocking(&self, timeout: std::time::Duration) -> Result<(), rerun::sink::SinkFlushError> {
        use std::sync::atomic::Ordering;
        if self.gone.load(Ordering::Relaxed) {
            return Ok(());
        }
        // A viewer gets a few seconds per flush; the file does not wait for it.
        match self.inner.flush_blocking(timeout.min(std::time::Duration::from_secs(10))) {
            Ok(()) => Ok(()),
            Err(rerun::sink::SinkFlushError::Timeout) => {
                eprintln!("warning: the viewer at {} is not keeping up; the run goes on", self.url);
                Ok(())
            }
            Err(e) => {
                if !self.gone.swap(true, Ordering::Relaxed) {
                    eprintln!(
                        "warning: the viewer at {} went away ({e}); the run goes on, its recording is in run.rrd",
                        self.url
                    );
                }
                Ok(())
            }
        }
    }

    fn default_batcher_config(&self) -> rerun::log::ChunkBatcherConfig {
        self.inner.default_batcher_config()
    }
}

/// A scene's camera view and, for two or more methods, a tab comparing them on the frame.
fn camera_views(scene: &str, methods: &[String]) -> rerun::blueprint::ContainerLike {
    use rerun::blueprint::{ContainerLike, Horizontal, Spatial2DView, Tabs};
    // Depth is there but hidden at first, so the boxes read over the colour image.
    let camera = Spatial2DView::new(format!("{scene} camera"))
        .with_origin(paths::camera(scene))
        .with_contents(["$origin/**".to_string(), format!("- {}", paths::depth(scene))]);
    if methods.len() < 2 {
        return camera.into();
    }
    let per_method: Vec<ContainerLike> = methods
        .iter()
        .map(|m| {
            Spatial2DView::new(m.as_str())
                .with_origin(paths::camera(scene))
                .with_contents([paths::rgb(scene), paths::gt_boxes(scene), paths::proposals2d(scene, m)])
                .into()
        })
        .collect();
    Tabs::new([ContainerLike::from(camera), Horizontal::new(per_method).with_name("methods on this frame").into()])
        .into()
}

impl Recorder {
    /// A recording written to `path` (an `.rrd` file). `recording_id` should be derived from
    /// the experiment (name and seed) so the same run gives the same id. Clouds are logged
    /// with at most `max_points` points (uniformly subsampled). `layout` is the default
    /// viewer layout (see [`blueprint`]).
    pub fn to_file(
        path: &Path,
        recording_id: &str,
        max_points: usize,
        layout: Option<rerun::blueprint::Blueprint>,
    ) -> Result<Self, RecordError> {
        Self::to_file_and_viewer(path, recording_id, max_points, layout, None)
    }

    /// As [`Recorder::to_file`], and streamed live to `viewer` as well (the file is written
    /// all the same, complete after every flush).
    pub fn to_file_and_viewer(
        path: &Path,
        recording_id: &str,
        max_points: usize,
        layout: Option<rerun::blueprint::Blueprint>,
        viewer: Option<&Viewer>,
    ) -> Result<Self, RecordError> {
        let mut builder =
            rerun::RecordingStreamBuilder::new("countertop").recording_id(recording_id).default_enabled(true);
        if let Some(b) = layout {
            builder = builder.with_blueprint(b);
        }
        // Complete (footer included) after every flush, not only when it closes: see rrd_file.
        let sink = rrd_file::CheckpointedFileSink::create(path)
            .map_err(|message| RecordError::Io { path: path.display().to_string(), message })?;
        let mut sinks: Vec<Box<dyn rerun::sink::LogSink>> = vec![Box::new(sink)];
        if let Some(v) = viewer {
            let url = match v {
                Viewer::Connect(addr) => Viewer::url(addr),
                Viewer::Spawn => {
                    let info = rerun::spawn(&rerun::SpawnOptions::default()).map_err(|e| {
                        RecordError::Stream(format!(
                            "--spawn: cannot start a Rerun viewer ({e}); install it with pip install rerun-sdk==0.36.3, or write the file only"
                        ))
                    })?;
                    format!("rerun+http://127.0.0.1:{}/proxy", info.port)
                }
            };
            let uri: rerun::external::re_uri::ProxyUri = url.parse().map_err(|e| {
                RecordError::Stream(format!(
                    "--connect {url}: not a viewer address ({e}); expected HOST:PORT or rerun+http://HOST:PORT/proxy"
                ))
            })?;
            sinks.push(Box::new(LiveSink {
                inner: rerun::sink::GrpcSink::new(uri),
                url,
                gone: std::sync::atomic::AtomicBool::new(false),
            }));
        }
        let rec = builder.set_sinks(sinks).map_err(stream_err)?;
        let r = Self { rec, max_points };
        r.init()?;
        Ok(r)
    }

    /// A recording kept in memory (tests, or runs with recording off).
    pub fn memory(
        recording_id: &str,
        max_points: usize,
    ) -> Result<(Self, rerun::sink::MemorySinkStorage), RecordError> {
        let (rec, storage) = rerun::RecordingStreamBuilder::new("countertop")
            .recording_id(recording_id)
            .default_enabled(true)
            .memory()
            .map_err(stream_err)?;
        let r = Self { rec, max_points };
        r.init()?;
        Ok((r, storage))
    }

    fn init(&self) -> Result<(), RecordError> {
        self.rec.log_static(paths::WORLD, &rerun::ViewCoordinates::RIGHT_HAND_Z_UP()).map_err(stream_err)
    }

    /// Declare a scene's root (z up, like the world), so a view rooted there is upright.
    pub fn scene_root(&self, scene: &str) -> Result<(), RecordError> {
        self.rec.log_static(paths::scene(scene), &rerun::ViewCoordinates::RIGHT_HAND_Z_UP()).map_err(stream_err)
    }

    /// The underlying stream, for logging something this module has no helper for yet
    /// (add a helper and a path here rather than spelling paths elsewhere).
    pub fn stream(&self) -> &rerun::RecordingStream {
        &self.rec
    }

    /// Set the current frame index (timeline `frame`) for what follows on this thread.
    pub fn set_frame(&self, index: usize) {
        self.rec.set_time_sequence(timeline::FRAME, index as i64);
    }

    /// Set the `step` timeline (training iterations, patch numbers) for what follows.
    pub fn set_step(&self, step: i64) {
        self.rec.set_time_sequence(timeline::STEP, step);
    }

    /// Clear the timelines: what follows is logged at no particular time.
    pub fn reset_time(&self) {
        self.rec.reset_time();
    }

    fn subsample(&self, n: usize) -> Vec<usize> {
        if n <= self.max_points || self.max_points == 0 {
            return (0..n).collect();
        }
        let step = n as f64 / self.max_points as f64;
        (0..self.max_points).map(|k| (k as f64 * step) as usize).collect()
    }

    /// A cloud in its own colours (grey where it has none), static.
    pub fn cloud(&self, path: &str, cloud: &PointCloud, radius_m: f32) -> Result<(), RecordError> {
        let keep = self.subsample(cloud.len());
        let pos: Vec<[f32; 3]> = keep.iter().map(|&i| cloud.positions_m[i]).collect();
        let mut pts = rerun::Points3D::new(pos).with_radii([radius_m]);
        if let Some(c) = &cloud.colors {
            pts = pts.with_colors(keep.iter().map(|&i| rerun::Color::from_rgb(c[i][0], c[i][1], c[i][2])));
        }
        self.rec.log_static(path, &pts).map_err(stream_err)
    }

    /// Points coloured by a label each (class, plane, cluster); `None` labels are grey.
    pub fn labelled_points(
        &self,
        path: &str,
        positions_m: &[[f32; 3]],
        labels: &[Option<u32>],
        radius_m: f32,
    ) -> Result<(), RecordError> {
        let keep = self.subsample(positions_m.len());
        let pos: Vec<[f32; 3]> = keep.iter().map(|&i| positions_m[i]).collect();
        let colors = keep.iter().map(|&i| {
            let c = labels.get(i).copied().flatten().map_or([128, 128, 128], |l| palette(l as usize));
            rerun::Color::from_rgb(c[0], c[1], c[2])
        });
        let class_ids = keep.iter().map(|&i| labels.get(i).copied().flatten().unwrap_or(u32::MAX) as u16);
        let pts = rerun::Points3D::new(pos).with_radii([radius_m]).with_colors(colors).with_class_ids(class_ids);
        self.rec.log_static(path, &pts).map_err(stream_err)
    }

    /// Cuboids with labels, one colour for all, static.
    pub fn cuboids(
        &self,
        path: &str,
        cuboids: &[Cuboid],
        labels: &[String],
        color: [u8; 3],
    ) -> Result<(), RecordError> {
        let boxes =
            rerun::Boxes3D::from_mins_and_sizes(cuboids.iter().map(|c| c.min_m), cuboids.iter().map(|c| c.size_m()))
                .with_colors([rerun::Color::from_rgb(color[0], color[1], color[2])]);
        let boxes = if labels.is_empty() { boxes } else { boxes.with_labels(labels.iter().cloned()) };
        self.rec.log_static(path, &boxes).map_err(stream_err)
    }

    /// The camera path as a line through the camera centres, static.
    pub fn camera_path(&self, path: &str, poses: &[Pose]) -> Result<(), RecordError> {
        let strip: Vec<[f32; 3]> = poses.iter().map(|p| p.center().map(|v| v as f32)).collect();
        self.rec.log_static(path, &rerun::LineStrips3D::new([strip])).map_err(stream_err)
    }

    fn pinhole(intrinsics: &Intrinsics) -> rerun::Pinhole {
        // Rerun's image coordinates put (0, 0) at the top-left pixel's corner, as countertop's
        // do; the OpenCV principal point is half a pixel off that.
        rerun::Pinhole::from_focal_length_and_resolution(
            [intrinsics.fx as f32, intrinsics.fy as f32],
            [intrinsics.width as f32, intrinsics.height as f32],
        )
        .with_principal_point([intrinsics.cx as f32 + 0.5, intrinsics.cy as f32 + 0.5])
        .with_camera_xyz(rerun::components::ViewCoordinates::RDF)
    }

    fn transform(pose: &Pose) -> rerun::Transform3D {
        let q = pose.quaternion_wxyz();
        rerun::Transform3D::from_translation_rotation(
            pose.center().map(|v| v as f32),
            rerun::Quaternion::from_xyzw([q[1] as f32, q[2] as f32, q[3] as f32, q[0] as f32]),
        )
    }

    /// A static camera frustum with its pose (`image_plane_m` sets the drawn frustum depth).
    pub fn frustum(
        &self,
        path: &str,
        intrinsics: &Intrinsics,
        world_from_camera: &Pose,
        image_plane_m: f32,
    ) -> Result<(), RecordError> {
        self.rec.log_static(path, &Self::transform(world_from_camera)).map_err(stream_err)?;
        self.rec
            .log_static(path, &Self::pinhole(intrinsics).with_image_plane_distance(image_plane_m))
            .map_err(stream_err)
    }

    /// The moving camera at the current time.
    pub fn camera(&self, path: &str, intrinsics: &Intrinsics, world_from_camera: &Pose) -> Result<(), RecordError> {
        self.rec.log(path, &Self::transform(world_from_camera)).map_err(stream_err)?;
        self.rec.log(path, &Self::pinhole(intrinsics).with_image_plane_distance(0.3)).map_err(stream_err)
    }

    /// A colour image at the current time.
    pub fn rgb(&self, path: &str, image: &Rgb8Image) -> Result<(), RecordError> {
        // JPEG at quality 90: the frames were more than half of a run's recording raw (the
        // main job's 108 frames: 266 MiB in all), and the viewer decodes JPEG itself.
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 90)
            .encode(&image.data, image.width, image.height, image::ExtendedColorType::Rgb8)
            .map_err(|e| RecordError::Stream(format!("{path}: encoding the frame as JPEG: {e}")))?;
        self.rec
            .log(path, &rerun::EncodedImage::from_file_contents(jpeg).with_media_type("image/jpeg"))
            .map_err(stream_err)
    }

    /// A depth image at the current time, logged as 16-bit millimetres.
    pub fn depth(&self, path: &str, depth: &DepthImage) -> Result<(), RecordError> {
        let mm = depth.to_u16(1000.0);
        let bytes: Vec<u8> = mm.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.rec
            .log(path, &rerun::DepthImage::from_gray16(bytes, [depth.width, depth.height]).with_meter(1000.0))
            .map_err(stream_err)
    }

    /// 2D boxes at the current time, one colour, optional labels.
    pub fn boxes2d(&self, path: &str, boxes: &[Box2], labels: &[String], color: [u8; 3]) -> Result<(), RecordError> {
        let (mins, sizes): (Vec<_>, Vec<_>) = boxes.iter().map(|b| b.min_and_size()).unzip();
        let b = rerun::Boxes2D::from_mins_and_sizes(mins, sizes)
            .with_colors([rerun::Color::from_rgb(color[0], color[1], color[2])]);
        let b = if labels.is_empty() { b } else { b.with_labels(labels.iter().cloned()) };
        self.rec.log(path, &b).map_err(stream_err)
    }

    /// 2D boxes at the current time, a colour and a label each (`colors` and `labels` as long
    /// as `boxes`).
    pub fn boxes2d_colored(
        &self,
        path: &str,
        boxes: &[Box2],
        labels: &[String],
        colors: &[[u8; 3]],
    ) -> Result<(), RecordError> {
        let (mins, sizes): (Vec<_>, Vec<_>) = boxes.iter().map(|b| b.min_and_size()).unzip();
        let b = rerun::Boxes2D::from_mins_and_sizes(mins, sizes)
            .with_colors(colors.iter().map(|c| rerun::Color::from_rgb(c[0], c[1], c[2])))
            .with_labels(labels.iter().cloned());
        self.rec.log(path, &b).map_err(stream_err)
    }

    /// One point of a curve: `value` at `step` on `timeline`.
    pub fn scalar(&self, path: &str, timeline_name: &'static str, step: i64, value: f64) -> Result<(), RecordError> {
        self.rec.set_time_sequence(timeline_name, step);
        let r = self.rec.log(path, &rerun::Scalars::single(value)).map_err(stream_err);
        self.rec.disable_timeline(timeline_name);
        r
    }

    /// Name a curve (shown in the plot's legend).
    pub fn series_name(&self, path: &str, name: &str) -> Result<(), RecordError> {
        self.rec.log_static(path, &rerun::SeriesLines::new().with_names([name])).map_err(stream_err)
    }

    /// A PNG file as a static image (plots made by the run).
    pub fn png(&self, path: &str, file: &Path) -> Result<(), RecordError> {
        let bytes = std::fs::read(file)
            .map_err(|e| RecordError::Io { path: file.display().to_string(), message: e.to_string() })?;
        self.rec.log_static(path, &rerun::EncodedImage::from_file_contents(bytes)).map_err(stream_err)
    }

    /// A markdown document, static.
    pub fn markdown(&self, path: &str, markdown: &str) -> Result<(), RecordError> {
        self.rec.log_static(path, &rerun::TextDocument::from_markdown(markdown)).map_err(stream_err)
    }

    /// The recording's name, as the viewer lists it (else `<unknown>`).
    pub fn set_name(&self, name: &str) -> Result<(), RecordError> {
        self.rec.send_recording_name(name).map_err(stream_err)
    }

    /// A warning at the current time, under `log`.
    pub fn warning(&self, text: &str) -> Result<(), RecordError> {
        self.rec.log(paths::LOG, &rerun::TextLog::new(text).with_level(rerun::TextLogLevel::WARN)).map_err(stream_err)
    }

    /// Write everything out (call before reading the file). A file recording is then complete,
    /// its footer included, and stays so until the next flush: a run flushes after each stage,
    /// so a run killed later leaves a recording `rerun rrd verify` accepts.
    pub fn flush(&self) -> Result<(), RecordError> {
        self.rec.flush_blocking().map_err(stream_err)
    }

    /// Flush and close: when this returns, the file is complete (footer included) and can be
    /// read, moved or verified.
    pub fn finish(self) -> Result<(), RecordError> {
        self.flush()?;
        drop(self.rec);
        Ok(())
    }

    /// Copy every recording chunk of the `.rrd` file `part` into this recording (its own
    /// recording id and blueprint are dropped: the chunks join this one's). A run's stages
    /// each record into a part of their own, kept with their cached results, and the run's
    /// `run.rrd` is the parts joined in the stages' order. Returns the chunks copied.
    pub fn append_part(&self, part: &Path) -> Result<usize, RecordError> {
        let io =
            |e: &dyn std::fmt::Display| RecordError::Io { path: part.display().to_string(), message: e.to_string() };
        let file = std::fs::File::open(part).map_err(|e| io(&e))?;
        let decoder = re_log_encoding::DecoderApp::decode_eager(std::io::BufReader::new(file)).map_err(|e| io(&e))?;
        let mut n = 0;
        for msg in decoder {
            let msg = msg.map_err(|e| io(&e))?;
            if let re_log_types::LogMsg::ArrowMsg(store, arrow) = &msg
                && store.kind() == re_log_types::StoreKind::Recording
            {
                let chunk = re_chunk::Chunk::from_arrow_msg(arrow).map_err(|e| io(&e))?;
                self.rec.send_chunk(chunk);
                n += 1;
            }
        }
        Ok(n)
    }
}
