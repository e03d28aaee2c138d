//! Where scenes come from: the `[dataset]` extension point.

use crate::{Context, PluginError};
use countertop_core::Scene;
use std::path::{Path, PathBuf};

/// A scene as a [`DatasetSource`] loads it, with what the loader found on the way.
#[derive(Debug, Clone)]
pub struct LoadedScene {
    /// The scene: frames (their pixels in memory or in files), classes, ground truth.
    pub scene: Scene,
    /// What the loader found (file variants, calibration), kept in results.json.
    pub notes: Vec<String>,
    /// What it worked around (frames dropped, values clipped), kept in results.json and shown.
    pub warnings: Vec<String>,
    /// Where the loader wrote frames it made (the built-in benchmark renders into the
    /// context's work folder, one frame at a time, so that no scene is held in memory): the
    /// dataset stage moves them into its artifact. `None`: the frames are in memory or are
    /// the dataset's own files.
    pub made_dir: Option<PathBuf>,
}

/// Turntable objects and background images that come with a dataset, for the detection
/// stage's Turntable regimes.
#[derive(Debug, Clone, PartialEq)]
pub struct TurntableSource {
    /// One folder per object class.
    pub objects: PathBuf,
    /// Its layout: `bigbird` or `washington_objects` (see `countertop_detect::ObjectsLayout`).
    pub layout: String,
    /// Background images without the objects.
    pub backgrounds: PathBuf,
}

/// A dataset: a list of scenes, and each scene's frames and ground truth.
///
/// Contract: [`DatasetSource::scenes`] is cheap (a folder listing, a preset's layout) and gives
/// the scene names in a fixed order; [`DatasetSource::load`] loads one of them, at most
/// `max_frames` frames (the first ones), and fails with an error naming the file and what was
/// expected. The same configuration and `ctx.seed` give the same scene. Files read while
/// loading are the scene's inputs: the runner fingerprints them (and each frame's image
/// files) so that a changed file makes the scene's stages run again.
pub trait DatasetSource: Send + Sync {
    /// Unique name (the `kind` it is registered under).
    fn name(&self) -> &str;
    /// The dataset's short name in results when a run has several (`kitchens`, `easy`, the
    /// kind).
    fn label(&self) -> String {
        self.name().to_string()
    }
    /// The scenes, in order.
    fn scenes(&self) -> Result<Vec<String>, PluginError>;
    /// Why this dataset's scenes cannot go through a run's stages (fusion and proposals need
    /// depth registered to the colour frames and camera poses), when they cannot: a run
    /// refuses the dataset at validation with this reason. `None` (the default) when they can.
    fn unrunnable(&self) -> Option<String> {
        None
    }
    /// Load scene `name` (one of [`DatasetSource::scenes`]).
    fn load(&self, name: &str, max_frames: Option<usize>, ctx: &Context) -> Result<LoadedScene, PluginError>;
    /// The turntable objects and backgrounds that go with this dataset, written into `dir` if
    /// the dataset makes them (the built-in benchmark, from `ctx.seed`; `preset` overrides its
    /// preset); `None` when it has none.
    fn turntables(
        &self,
        preset: Option<&str>,
        dir: &Path,
        ctx: &Context,
    ) -> Result<Option<TurntableSource>, PluginError> {
        let _ = (preset, dir, ctx);
        Ok(None)
    }
    /// What identifies the turntables of [`DatasetSource::turntables`] for the stage cache
    /// (a preset and a seed): equal strings mean equal turntables. `None` when it has none.
    fn turntables_key(&self, preset: Option<&str>, ctx: &Context) -> Option<String> {
        let _ = (preset, ctx);
        None
    }
}
