//! GMU Kitchens scenes:
//!
//! ```text
//! GMU_Kitchens/gmu_scene_00k/Images/rgb_<N>.png        colour; N is not zero-padded
//! GMU_Kitchens/gmu_scene_00k/Depths/depth_<N>.png      uint16 millimetres (also seen: rgb_<N>.png)
//! GMU_Kitchens/gmu_scene_00k/Annotations/rgb_<N>.xml   PASCAL VOC (present in some copies)
//! GMU_Kitchens/gmu-kitchens_info/scene_pose_info/calib_color.yaml
//! ```
//!
//! Frames are ordered by `N` as a number. A frame whose depth is missing is left out with a
//! note, never silently. What the loader found (which depth spelling, which calibration) is
//! reported in [`LoadNotes`].

use crate::{DatasetError, calib, voc};
use countertop_core::camera::KINECT_V2_COLOR_1080P;
use countertop_core::{ClassSet, Frame, FrameSource, GroundTruth, GtBox, Intrinsics, ObjectClass, Scene};
use std::path::{Path, PathBuf};

/// What loading a scene found and decided.
#[derive(Debug, Clone, Default)]
pub struct LoadNotes {
    /// Facts about the files (variants found), one line each.
    pub found: Vec<String>,
    /// Frames left out and other problems that did not stop loading.
    pub warnings: Vec<String>,
}

/// The `GMU_Kitchens` folder under `path` (either `path` itself or `path/GMU_Kitchens`).
pub fn root(path: &Path) -> PathBuf {
    if path.join("GMU_Kitchens").is_dir() { path.join("GMU_Kitchens") } else { path.to_path_buf() }
}

/// The scene folders (`gmu_scene_*` with an `Images` folder), sorted.
pub fn scene_dirs(path: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let root = root(path);
    let rd = std::fs::read_dir(&root).map_err(|e| DatasetError::Io { path: root.clone(), message: e.to_string() })?;
    let mut dirs: Vec<PathBuf> = rd
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.join("Images").is_dir() && p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("gmu_scene_"))
        })
        .collect();
    dirs.sort();
    if dirs.is_empty() {
        return Err(DatasetError::Missing {
            path: root,
            what: "gmu_scene_*/Images folders (the GMU Kitchens layout)".into(),
        });
    }
    Ok(dirs)
}

fn frame_number(name: &str) -> Option<u64> {
    let stem = name.rsplit_once('.')?.0;
    stem.strip_prefix("rgb_")?.parse().ok()
}

/// The colour camera: the calibration file when there is one (scaled to the images' size when
/// it was made for another), else Kinect v2's published values at the images' size.
fn intrinsics(root: &Path, width: u32, height: u32, notes: &mut LoadNotes) -> Result<Intrinsics, DatasetError> {
    let path = root.join("gmu-kitchens_info/scene_pose_info/calib_color.yaml");
    if !path.is_file() {
        notes.found.push(format!("no {}: Kinect v2 colour intrinsics scaled to {width}x{height}", path.display()));
        return Ok(KINECT_V2_COLOR_1080P.scaled_to(width, height));
    }
    let c = calib::read(&path)?;
    notes.found.push(format!("calibration {} ({:?})", path.display(), c.variant));
    let (cw, ch) = c.size.unwrap_or((KINECT_V2_COLOR_1080P.width, KINECT_V2_COLOR_1080P.height));
    let k = Intrinsics::pinhole(cw, ch, c.fx, c.fy, c.cx, c.cy);
    if (cw, ch) != (width, height) {
        notes.found.push(format!("calibration is for {cw}x{ch}, images are {width}x{height}: scaled"));
        return Ok(k.scaled_to(width, height));
    }
    Ok(k)
}

/// Load one scene folder. `max_frames` keeps the first frames only.
pub fn load_scene(
    path: &Path,
    scene_dir: &Path,
    max_frames: Option<usize>,
) -> Result<(Scene, LoadNotes), DatasetError> {
    let root = root(path);
    let mut notes = LoadNotes::default();
    let name = scene_dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let images_dir = scene_dir.join("Images");
    let rd = std::fs::read_dir(&images_dir)
        .map_err(|e| DatasetError::Io { path: images_dir.clone(), message: e.to_string() })?;
    let mut images: Vec<(u64, PathBuf)> = rd
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let n = e.file_name().to_string_lossy().into_owned();
            let ext_ok = n.ends_with(".png") || n.ends_with(".jpg");
            frame_number(&n).filter(|_| ext_ok).map(|k| (k, e.path()))
        })
        .collect();
    images.sort();
    if images.is_empty() {
        return Err(DatasetError::Missing { path: images_dir, what: "colour images rgb_<N>.png".into() });
    }
    if let Some(m) = max_frames {
        images.truncate(m);
    }
    let (w, h) = image::image_dimensions(&images[0].1).map_err(|e| DatasetError::Format {
        path: images[0].1.clone(),
        line: None,
        message: format!("not a readable image: {e}"),
    })?;
    let k = intrinsics(&root, w, h, &mut notes)?;
    let mut classes = ClassSet::bigbird();
    let mut frames = Vec::new();
    let mut boxes_per_frame = Vec::new();
    let (mut depth_named_depth, mut depth_named_rgb, mut with_xml) = (0, 0, 0);
    for (n, color_path) in &images {
        let a = scene_dir.join("Depths").join(format!("depth_{n}.png"));
        let b = scene_dir.join("Depths").join(format!("rgb_{n}.png"));
        let depth_path = if a.is_file() {
            depth_named_depth += 1;
            a
        } else if b.is_file() {
            depth_named_rgb += 1;
            b
        } else {
            notes.warnings.push(format!("frame rgb_{n}: no depth ({} or {}); left out", a.display(), b.display()));
            continue;
        };
        let xml = scene_dir.join("Annotations").join(format!("rgb_{n}.xml"));
        let mut boxes = Vec::new();
        if xml.is_file() {
            with_xml += 1;
            for o in voc::read(&xml)? {
                let id = match classes.id_of(&o.name) {
                    Some(id) => id,
                    None => {
                        notes.warnings.push(format!(
                            "{}: class {:?} is not one of the 11 products; kept, not evaluated",
                            xml.display(),
                            o.name
                        ));
                        classes.add(ObjectClass { name: o.name.clone(), evaluated: false, transparent: false })
                    }
                };
                // GMU Kitchens has each product once per scene: its class is its instance.
                boxes.push(GtBox { instance: id.0 as u32, class: id, bbox: o.bbox, visible_fraction: None });
            }
        }
        boxes_per_frame.push(boxes);
        frames.push(Frame {
            name: format!("rgb_{n}"),
            intrinsics: k.clone(),
            world_from_camera: None,
            source: FrameSource::Files { color_path: color_path.clone(), depth_path, depth_units_per_m: 1000.0 },
        });
    }
    if frames.is_empty() {
        return Err(DatasetError::Missing {
            path: scene_dir.join("Depths"),
            what: "depth images for the colour frames".into(),
        });
    }
    notes.found.push(format!(
        "{}: {} frames; depth named depth_N.png: {depth_named_depth}, rgb_N.png: {depth_named_rgb}; VOC annotations for {with_xml}",
        name,
        frames.len()
    ));
    let ground_truth = (with_xml > 0).then(|| GroundTruth { objects: Vec::new(), boxes_per_frame });
    Ok((Scene { name, frames, classes, ground_truth, sparse: None, source_dir: Some(scene_dir.to_path_buf()) }, notes))
}
