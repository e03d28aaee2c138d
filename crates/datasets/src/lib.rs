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
//! * [`rgbd_folder`]: a folder of one's own RGB-D pairs or organized PCD clouds, with
//!   optional boxes.
//! * [`shelf_tote`]: the Amazon Picking Challenge 2016 "Shelf & Tote" benchmark (scene folders
//!   with `cam.info.txt`, rotated-bit depth, `segm/` labels), as its toolbox reads it.
//! * [`bigbird`]: BigBird turntable objects (views, PBM masks; HDF5 depth with `--features hdf5`).
//! * [`nyud`]: NYU Depth V2's labeled frames (`nyu_depth_v2_labeled.mat`, MATLAB v7.3, with
//!   `--features hdf5`), the paper's background kitchens.

pub mod bigbird;
#[cfg(feature = "hdf5")]
mod bigbird_h5;
pub mod calib;
pub mod colmap;
pub mod gmu;
pub mod mat;
pub mod nyud;
pub mod ply;
pub mod redwood;
pub mod rgbd_folder;
pub mod shelf_tote;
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

/// What a "missing" error adds when `dir` has entries that cannot be looked into (a symlink
/// loop, a dangling link, a folder without permission): without it a loop reads as an absent
/// folder. Empty when there are none; at most five are named.
pub(crate) fn unreachable_entries(dir: &Path) -> String {
    let Ok(rd) = std::fs::read_dir(dir) else { return String::new() };
    let mut bad: Vec<String> = rd
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let p = e.path();
            match std::fs::metadata(&p) {
                Err(err) => Some(format!("{}: {err}", p.display())),
                Ok(m) if m.is_dir() => std::fs::read_dir(&p).err().map(|err| format!("{}: {err}", p.display())),
                Ok(_) => None,
            }
        })
        .collect();
    if bad.is_empty() {
        return String::new();
    }
    bad.sort();
    let n = bad.len();
    bad.truncate(5);
    format!("; {n} entries there cannot be looked into: {}", bad.join("; "))
}

/// `dir/relative` for a file name read from a dataset's own list (TUM's `rgb.txt`, ...):
/// refused when it is absolute or climbs out with `..`, so a list cannot make countertop open
/// files outside the dataset's folder.
pub fn confined(dir: &Path, relative: &str) -> Result<PathBuf, String> {
    use std::path::Component;
    let p = Path::new(relative);
    if relative.is_empty() || p.components().any(|c| !matches!(c, Component::Normal(_) | Component::CurDir)) {
        return Err(format!(
            "file {relative:?} is not a path inside the dataset folder (absolute, empty or with `..`); \
             list files relative to {}",
            dir.display()
        ));
    }
    Ok(dir.join(p))
}

/// A pixel distance for a message: one decimal, or powers of ten for a far-out value.
fn px(v: f32) -> String {
    if v.abs() < 1e6 { format!("{v:.1}") } else { format!("{v:e}") }
}

/// How far a ground-truth box may reach beyond the image and still be clipped to it: 5% of
/// the image's width (height), at least 4 pixels. Annotation tools leave boxes a few pixels
/// over the edge; a box further out is a wrong box, not a loose one.
pub const GT_OVERHANG_FRACTION: f32 = 0.05;

/// A ground-truth box of an image of `width x height` as it is used: inside, as given;
/// overhanging by at most [`GT_OVERHANG_FRACTION`], clipped (a warning says by how much);
/// anything else (not finite, empty, or further out) refused with a warning naming `file` and
/// `object`. Both kinds of warning go to the dataset's notes and from there to results.json.
pub fn gt_box_in_image(
    bbox: countertop_core::Box2,
    width: u32,
    height: u32,
    file: &Path,
    object: &str,
    warnings: &mut Vec<String>,
) -> Option<countertop_core::Box2> {
    let (w, h) = (width as f32, height as f32);
    let c = [bbox.min_x, bbox.min_y, bbox.max_x, bbox.max_y];
    let refuse = |why: String, warnings: &mut Vec<String>| {
        warnings.push(format!("{}: ground-truth box of {object} {c:?} {why}; left out", file.display()));
        None
    };
    if c.iter().any(|v| !v.is_finite()) || bbox.max_x <= bbox.min_x || bbox.max_y <= bbox.min_y {
        return refuse("is not a box (not finite, or empty)".into(), warnings);
    }
    let over_x = (-bbox.min_x).max(bbox.max_x - w).max(0.0);
    let over_y = (-bbox.min_y).max(bbox.max_y - h).max(0.0);
    if over_x == 0.0 && over_y == 0.0 {
        return Some(bbox);
    }
    let (tol_x, tol_y) = ((GT_OVERHANG_FRACTION * w).max(4.0), (GT_OVERHANG_FRACTION * h).max(4.0));
    if over_x > tol_x || over_y > tol_y {
        return refuse(
            format!(
                "reaches {} px (x) and {} px (y) beyond the {width}x{height} image (more than {tol_x:.0} x {tol_y:.0} px)",
                px(over_x),
                px(over_y)
            ),
            warnings,
        );
    }
    let clipped = bbox.clip(width, height)?;
    warnings.push(format!(
        "{}: ground-truth box of {object} {c:?} overhangs the {width}x{height} image by {over_x:.1} px (x), {over_y:.1} px (y); clipped",
        file.display()
    ));
    Some(clipped)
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
