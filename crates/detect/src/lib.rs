//! # countertop-detect: the detection baselines' machinery
//!
//! * [`ap`]: average precision as PASCAL VOC (2007 11-point, 2010+ area) and COCO (101-point at
//!   one IoU) compute it, the paper's background AP and its mAP over objects and background;
//!   checked against pycocotools and a port of py-faster-rcnn's `voc_eval` in `tests/`.
//! * [`mod@nms`]: greedy per-class non-maximum suppression (R-CNN uses IoU 0.3).
//! * [`detect`]: score a frame's 2D proposals with a [`countertop_traits::Classifier`], crops
//!   with R-CNN's context, per-class NMS.
//! * [`training`]: the paper's training sets (Turntable, Turntable Background, Scene Folds), with
//!   turntable objects read in BigBird's or the Washington RGB-D Object dataset's layout.
//!
//! Class indices are the classifier's: `0..classes.len()` are objects, `classes.len()` is the
//! background.

pub mod ap;
pub mod crop;
pub mod detect;
pub mod nms;
mod pbm;
pub mod training;

pub use ap::{ApMethod, ApReport, BackgroundScore, ClassAp, GtBox2, background_ap, class_ap, evaluate};
pub use crop::{context_box, crop_with_context};
pub use detect::{DetectParams, FrameDetections, detect_frame, detect_frame_with};
pub use nms::{nms, nms_indices};
pub use training::{
    Fold, ObjectsLayout, SceneFoldParams, TrainingCounts, TrainingSet, TurntableBackgroundParams, TurntableObjects,
    TurntableParams, ViewCount, paper_folds, scene_folds, turntable, turntable_background, turntable_background_from,
    turntable_from,
};

use countertop_core::Box2;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// One detection: a box in a frame with a class and its score.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Which frame (index into the scene's frames, or any numbering shared with the ground truth).
    pub frame: usize,
    /// Object class index (`0..classes.len()` of the classifier).
    pub class: usize,
    /// The classifier's score for the class (larger is more confident).
    pub score: f32,
    /// The box (countertop's pixel convention, see [`Box2`]).
    pub bbox: Box2,
}

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    /// A file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A file's content is not what was expected.
    #[error("{}: {message}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong and what was expected.
        message: String,
    },
    /// An input or parameter is unusable.
    #[error("{0}")]
    Input(String),
    /// The classifier failed.
    #[error(transparent)]
    Classifier(#[from] countertop_traits::PluginError),
    /// Loading an image or frame failed.
    #[error(transparent)]
    Core(#[from] countertop_core::CoreError),
}
