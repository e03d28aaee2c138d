//! What plugins log where they compute: the recording sink of a [`crate::Context`].
//!
//! A plugin does not know the run's entity paths, its scene or its method: it says *what* it
//! logs ([`LogItem`]: planes of a cloud, a plane-removal level, clusters, a training step) and
//! the sink, scoped by the runner to the stage at hand (a scene, a proposal method, a
//! classifier's fold), puts it where the recording's entity-path scheme says
//! (`countertop_record::paths`). A failed log is an error the plugin returns, never dropped.

use crate::Plane;
use countertop_core::{Cuboid, PointCloud};

/// A recording failure, in words.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("recording: {0}")]
pub struct SinkError(pub String);

/// One thing a plugin logs. Clouds are the plugin's input or output in metres; the sink thins
/// them for the viewer.
#[derive(Debug, Clone, Copy)]
pub enum LogItem<'a> {
    /// Planes found in `cloud` (inlier indices into it), largest first: their inliers, a
    /// colour per plane.
    Planes {
        /// The cloud the planes were found in.
        cloud: &'a PointCloud,
        /// The planes.
        planes: &'a [Plane],
    },
    /// The points of `cloud` left at one plane-removal level (`name`, e.g. `removed_33`).
    Level {
        /// The level's name.
        name: &'a str,
        /// The whole cloud.
        cloud: &'a PointCloud,
        /// Indices of the points left.
        kept: &'a [u32],
    },
    /// A plane-removal level (`name`) that removes the same planes as an earlier one
    /// (`same_as`): with few planes, several fractions round to the same count. It is not
    /// clustered again (the same points would give the same clusters, each a duplicate).
    LevelSkipped {
        /// The level's name.
        name: &'a str,
        /// The earlier level with the same points.
        same_as: &'a str,
        /// Planes removed by both.
        planes_removed: usize,
        /// Planes there are.
        planes: usize,
    },
    /// The fused cloud was thinned to one point per `voxel_m` voxel before planes and
    /// clusters (`points` of its `of` points): what the generator worked on.
    WorkingCloud {
        /// The voxel edge (metres).
        voxel_m: f32,
        /// Points worked on.
        points: usize,
        /// Points of the fused cloud.
        of: usize,
    },
    /// The point groups of one clustering setting (e.g. `removed_33_r0.050`) that became
    /// proposals, a colour each (indices into `cloud`).
    Clusters {
        /// The setting's name.
        setting: &'a str,
        /// The whole cloud.
        cloud: &'a PointCloud,
        /// Each group's point indices.
        groups: &'a [&'a [u32]],
    },
    /// 3D proposals as cuboids (world frame, metres).
    Cuboids {
        /// The cuboids.
        cuboids: &'a [Cuboid],
    },
    /// One training step of a classifier: its loss and batch accuracy.
    TrainingStep {
        /// The step (1-based iteration).
        step: u64,
        /// Training loss.
        loss: f32,
        /// Accuracy on the step's batch, `[0, 1]`.
        accuracy: f32,
    },
    /// A warning a researcher should see (also kept in results.json by the runner).
    Warning(&'a str),
}

/// Where a [`crate::Context`] sends what plugins log. Implemented by `countertop-record`.
pub trait Sink: Send + Sync {
    /// Log one item.
    fn log(&self, item: LogItem<'_>) -> Result<(), SinkError>;
    /// Whether logged items go anywhere (a plugin may skip preparing an item when not).
    fn enabled(&self) -> bool {
        true
    }
}

/// A sink that drops everything (tests, benches, work whose intermediates are not shown).
#[derive(Debug, Clone, Copy, Default)]
pub struct NullSink;

impl Sink for NullSink {
    fn log(&self, _: LogItem<'_>) -> Result<(), SinkError> {
        Ok(())
    }
    fn enabled(&self) -> bool {
        false
    }
}

/// A sink that keeps what it is given, in words (tests of what plugins log).
#[derive(Debug, Default)]
pub struct MemorySink {
    items: std::sync::Mutex<Vec<String>>,
}

impl MemorySink {
    /// What was logged, one line per item (`planes 3`, `level removed_50 120`, ...).
    pub fn lines(&self) -> Vec<String> {
        self.items.lock().map(|v| v.clone()).unwrap_or_default()
    }
}

impl Sink for MemorySink {
    fn log(&self, item: LogItem<'_>) -> Result<(), SinkError> {
        let line = match item {
            LogItem::Planes { planes, .. } => format!("planes {}", planes.len()),
            LogItem::Level { name, kept, .. } => format!("level {name} {}", kept.len()),
            LogItem::LevelSkipped { name, same_as, .. } => format!("level {name} same as {same_as}"),
            LogItem::WorkingCloud { voxel_m, points, of } => format!("working cloud {points} of {of} at {voxel_m}"),
            LogItem::Clusters { setting, groups, .. } => format!("clusters {setting} {}", groups.len()),
            LogItem::Cuboids { cuboids } => format!("cuboids {}", cuboids.len()),
            LogItem::TrainingStep { step, loss, accuracy } => format!("step {step} {loss} {accuracy}"),
            LogItem::Warning(w) => format!("warning {w}"),
        };
        self.items.lock().map_err(|_| SinkError("memory sink poisoned".into()))?.push(line);
        Ok(())
    }
}
