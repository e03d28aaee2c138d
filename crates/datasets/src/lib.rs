//! # countertop-datasets: reading the real datasets' files
//!
//! Every reader names the file, the line or field, and what was expected when the input is
//! wrong, and never trusts a count in a header to size an allocation.
//!
//! * [`colmap`]: COLMAP sparse models, binary and text (`cameras`, `images`, `points3D`).
//! * [`voc`]: PASCAL VOC XML boxes.
//! * [`calib`]: Kinect colour calibration (`calib_color.yaml`).
//! * [`gmu`]: GMU Kitchens scenes (`gmu_scene_00k/Images`, `Depths`, `Annotations`).
//! * [`ply`]: PLY point clouds, ASCII and binary little-endian.
//! * [`mat`]: MATLAB v5 MAT-files (numeric, char, cell and struct arrays, compressed or not).
//! * [`washington`]: Washington RGB-D Scenes (v2 scenes, v1 boxes).
//! * [`tum`]: TUM RGB-D sequences (`rgb.txt`, `depth.txt`, `groundtruth.txt`), associated by
//!   timestamp.
//! * [`redwood`]: Redwood / Open3D RGB-D folders and `trajectory.log` files.
//! * [`bigbird`]: BigBird turntable objects (views, PBM masks; HDF5 depth with `--features hdf5`).

pub mod bigbird;
#[cfg(feature = "hdf5")]
mod bigbird_h5;
pub mod calib;
pub mod colmap;
pub mod gmu;
pub mod mat;
pub mod ply;
pub mod redwood;
pub mod tum;
pub mod voc;
pub mod washington;

use std::path::{Path, PathBuf};

/// A dataset file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The file cannot be read.
    #[error("{path}: cannot read: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// The file's content is not what the format says.
    #[error("{path}{}: {message}", .line.map_or_else(String::new, |l| format!(" line {l}")))]
    Format {
        /// The file.
        path: PathBuf,
        /// The line (1-based), where there is one.
        line: Option<usize>,
        /// What is wrong and what was expected.
        message: String,
    },
    /// A required file or folder is missing.
    #[error("{path}: missing ({what})")]
    Missing {
        /// The path looked for.
        path: PathBuf,
        /// What it should hold.
        what: String,
    },
}

impl DatasetError {
    pub(crate) fn format(path: &Path, line: Option<usize>, message: impl Into<String>) -> Self {
        Self::Format { path: path.to_owned(), line, message: message.into() }
    }
}

pub(crate) fn read_text(path: &Path) -> Result<String, DatasetError> {
    countertop_core::deps::note(path);
    std::fs::read_to_string(path).map_err(|e| DatasetError::Io { path: path.to_owned(), message: e.to_string() })
}
