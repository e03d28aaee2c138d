//! GMU Kitchens scenes:
//!
//! ```text
//! GMU_Kitchens/gmu_scene_00k/Images/rgb_<N>.png        colour; N is not zero-padded
//! GMU_Kitchens/gmu_scene_00k/Depths/depth_<N>.png      uint16 millimetres (also seen: rgb_<N>.png)
//! GMU_Kitchens/gmu_scene_00k/Annotations/rgb_<N>.xml   PASCAL VOC (present in some copies)
//! GMU_Kitchens/gmu-kitchens_info/scene_pose_info/calib_color.yaml
//! GMU_Kitchens/gmu-kitchens_info/scene_pose_info/scene_<k>_reconstruct_info_frame_sort.mat
//!                                  (or gmu_scene_00k_reconstruct_info_frame_sort.mat)
//! GMU_Kitchens/gmu-kitchens_info/scene_annotation/bboxes/scene_<k>_annotated_bboxes.mat
//!                                  (or gmu_scene_00k_annotated_bboxes.mat)
//! GMU_Kitchens/gmu-kitchens_info/scene_annotation/objects3D/<scene>/object<ID>.ply
//!                                  3D segments (ID: the product's label, 1 to 11; <scene> the
//!                                  folder's name or scene_<k>); in the poses' world
//! GMU_Kitchens/scales.txt          one float per line, line k-1 is scene k
//! ```
//!
//! Poses: the authors' camera has x pointing left (their projection is
//! `x = -X fx / Z + cx, y = Y fy / Z + cy` with `cam = Rw2c world + Tw2c'`). Ours has x right,
//! so the camera's x axis is flipped; when `Rw2c` is a proper rotation the flip makes the
//! transform improper, and the world's x axis is flipped too (the loaded world is the authors'
//! mirrored in x, see [`world_point_from_authors`]). The poses are in SfM units; with a scale
//! from `scales.txt` (depth_m * scale = SfM units) they are made metric by dividing the
//! translations by the scale.
//!
//! Frames are ordered by `N` as a number. A frame whose depth is missing is left out with a
//! note, never silently. What the loader found (which depth spelling, which calibration) is
//! reported in [`LoadNotes`].

use crate::mat::{self, MatArray, MatScalar};
use crate::{DatasetError, calib, voc};
use countertop_core::camera::KINECT_V2_COLOR_1080P;
use countertop_core::classes::BIGBIRD_OBJECTS;
use countertop_core::{
    Box2, ClassSet, Frame, FrameSource, GroundTruth, GtBox, GtObject, Intrinsics, ObjectClass, Pose, Scene,
};
use std::collections::HashMap;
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
            what: format!("gmu_scene_*/Images folders (the GMU Kitchens layout){}", crate::unreachable_entries(&root)),
            path: root,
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
    k.validate().map_err(|e| DatasetError::format(&path, None, e))?;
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
    countertop_core::deps::note(&images_dir);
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
        if m == 0 {
            return Err(DatasetError::Missing {
                path: images_dir,
                what: "at least one frame (max_frames is 0)".into(),
            });
        }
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
    let mut numbers = Vec::new();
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
                if let Some(bbox) = crate::gt_box_in_image(o.bbox, w, h, &xml, &o.name, &mut notes.warnings) {
                    boxes.push(GtBox { instance: id.0 as u32, class: id, bbox, visible_fraction: None });
                }
            }
        }
        boxes_per_frame.push(boxes);
        numbers.push(*n);
        frames.push(Frame {
            name: format!("rgb_{n}"),
            intrinsics: k.clone(),
            world_from_camera: None,
            source: FrameSource::Files {
                color_path: color_path.clone(),
                depth_path,
                depth_units_per_m: 1000.0,
                depth_encoding: Default::default(),
            },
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
    // Poses (and, without VOC XML, boxes) from the authors' .mat files.
    let AuthorsFiles { boxes: mat_boxes, metric: poses_metric, world } =
        apply_authors_files(&root, &name, &mut frames, &numbers, with_xml == 0, with_xml, &mut notes)?;
    let objects = read_objects3d(&root, &name, world, &classes, &mut notes)?;
    if let Some(by_number) = &mat_boxes {
        for (fi, n) in numbers.iter().enumerate() {
            for b in by_number.get(n).map_or(&[][..], |v| v.as_slice()) {
                let id = class_of(&mut classes, b, &format!("{name} rgb_{n}"), &mut notes);
                let file = root.join("gmu-kitchens_info/scene_annotation/bboxes");
                let object = format!("{} in frame rgb_{n} of {name}", b.category);
                let Some(bbox) = crate::gt_box_in_image(b.bbox, w, h, &file, &object, &mut notes.warnings) else {
                    continue;
                };
                boxes_per_frame[fi].push(GtBox { instance: id.0 as u32, class: id, bbox, visible_fraction: None });
            }
        }
    }
    let ground_truth = (with_xml > 0 || mat_boxes.is_some() || !objects.is_empty())
        .then_some(GroundTruth { objects, boxes_per_frame });
    let source_dir = Some(scene_dir.to_path_buf());
    Ok((Scene { name, frames, classes, ground_truth, sparse: None, source_dir, poses_metric }, notes))
}

/// One camera of the authors' pose file (`frames(i)`), in their convention.
#[derive(Debug, Clone, PartialEq)]
pub struct AuthorsPose {
    /// `imgName` as in the file.
    pub img_name: String,
    /// The `N` of `rgb_<N>` in `imgName`, when it has one.
    pub frame_number: Option<u64>,
    /// `Rw2c`, row-major.
    pub r_w2c: [[f64; 3]; 3],
    /// `Tw2c`.
    pub t_w2c: [f64; 3],
}

/// The pose file's cameras, in file order, and the layout found.
#[derive(Debug, Clone, PartialEq)]
pub struct AuthorsPoses {
    /// `frames(1..N)`.
    pub entries: Vec<AuthorsPose>,
    /// Which layout: field names, how they were identified, whether the leading field is there.
    pub variant: String,
}

fn det3(r: &[[f64; 3]; 3]) -> f64 {
    r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1]) - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0])
}

/// The `N` of `rgb_<N>.png` in an image name (a path, with or without extension).
pub fn image_number(img_name: &str) -> Option<u64> {
    let base = img_name.trim().rsplit(['/', '\\']).next()?;
    let stem = base.rsplit_once('.').map_or(base, |(s, _)| s);
    stem.strip_prefix("rgb_").unwrap_or(stem).parse().ok()
}

/// The entries of `frames`: a struct array, or a cell of 1x1 structs.
fn struct_entries(v: &MatArray) -> Option<Vec<(&[String], &[MatArray])>> {
    match v {
        MatArray::Struct { fields, elements, .. } => {
            Some(elements.iter().map(|e| (fields.as_slice(), e.as_slice())).collect())
        }
        MatArray::Cell { items, .. } => items
            .iter()
            .map(|i| match i {
                MatArray::Struct { fields, elements, .. } if elements.len() == 1 => {
                    Some((fields.as_slice(), elements[0].as_slice()))
                }
                _ => None,
            })
            .collect(),
        _ => None,
    }
}

/// Read the authors' pose file (`frames`, a 1xN struct array). Fields are found by name
/// (`Rw2c`, `Tw2c`, `imgName`); when those names are absent, by shape and order (the 3x3
/// numeric field is `Rw2c`, the next 3-vector `Tw2c`, the char field `imgName`).
pub fn read_poses(path: &Path) -> Result<AuthorsPoses, DatasetError> {
    let file = mat::read(path)?;
    let frames = file.require(path, "frames")?;
    let entries = struct_entries(frames).ok_or_else(|| {
        DatasetError::format(path, None, format!("`frames` is a {}, expected a 1xN struct array", frames.describe()))
    })?;
    let mut out = Vec::new();
    let mut variant = String::new();
    for (i, (fields, values)) in entries.iter().enumerate() {
        let at = |m: String| DatasetError::format(path, None, format!("frames({}): {m}", i + 1));
        let by_name = |n: &str| fields.iter().position(|f| f.eq_ignore_ascii_case(n));
        let numeric_len = |j: usize| match &values[j] {
            MatArray::Numeric { .. } => values[j].numel(),
            _ => 0,
        };
        let (ri, ti, ni, how) = match (by_name("Rw2c"), by_name("Tw2c"), by_name("imgName")) {
            (Some(r), Some(t), Some(n)) => (r, t, n, "by name"),
            _ => {
                let r = (0..values.len()).find(|&j| values[j].dims() == [3, 3] && numeric_len(j) == 9).ok_or_else(
                    || at(format!("no Rw2c field by name, and no 3x3 numeric field (fields {fields:?})")),
                )?;
                let t = (r + 1..values.len()).find(|&j| numeric_len(j) == 3).ok_or_else(|| {
                    at(format!("no Tw2c field by name, and no 3-vector after the 3x3 field {}", fields[r]))
                })?;
                let n = (0..values.len())
                    .find(|&j| matches!(values[j], MatArray::Char { .. }))
                    .ok_or_else(|| at(format!("no imgName field by name, and no char field (fields {fields:?})")))?;
                (r, t, n, "by shape and order (names not recognised)")
            }
        };
        if i == 0 {
            let leading = if ri >= 2 { "with the leading field" } else { "without the leading field (shifted layout)" };
            variant = format!("fields {fields:?}, identified {how}, {leading}");
        }
        let r = values[ri].as_f64s().filter(|v| v.len() == 9).ok_or_else(|| {
            at(format!("field {} is a {}, expected a 3x3 numeric Rw2c", fields[ri], values[ri].describe()))
        })?;
        let t = values[ti].as_f64s().filter(|v| v.len() == 3).ok_or_else(|| {
            at(format!("field {} is a {}, expected a 1x3 numeric Tw2c", fields[ti], values[ti].describe()))
        })?;
        let img_name = values[ni].as_string().ok_or_else(|| {
            at(format!("field {} is a {}, expected the image name (char)", fields[ni], values[ni].describe()))
        })?;
        // MATLAB is column-major.
        let r_w2c: [[f64; 3]; 3] = std::array::from_fn(|a| std::array::from_fn(|b| r[b * 3 + a]));
        if r.iter().chain(&t).any(|v| !v.is_finite()) {
            return Err(at("Rw2c or Tw2c is not finite".into()));
        }
        // R R^T = I.
        for a in 0..3 {
            for b in 0..3 {
                let dot: f64 = (0..3).map(|c| r_w2c[a][c] * r_w2c[b][c]).sum();
                if (dot - f64::from(u8::from(a == b))).abs() > 1e-3 {
                    return Err(at(format!("Rw2c is not orthonormal (row {a} . row {b} = {dot})")));
                }
            }
        }
        countertop_core::camera::check_translation([t[0], t[1], t[2]]).map_err(|e| at(format!("Tw2c: {e}")))?;
        out.push(AuthorsPose { frame_number: image_number(&img_name), img_name, r_w2c, t_w2c: [t[0], t[1], t[2]] });
    }
    Ok(AuthorsPoses { entries: out, variant })
}

const FLIP_X: [f64; 3] = [-1.0, 1.0, 1.0];

/// Our `world_from_camera` from the authors' `Rw2c`, `Tw2c` (cam = Rw2c world + Tw2c'), and
/// whether the world is mirrored in x (true when `Rw2c` is a proper rotation: flipping the
/// camera's x alone would make the transform improper). With `scale` (SfM units per metre,
/// its magnitude is used) the translation is made metric: world and camera points in SfM
/// units are `scale` times their metric values, so `Tw2c / scale` is the metric translation.
pub fn pose_from_authors(r_w2c: [[f64; 3]; 3], t_w2c: [f64; 3], scale: Option<f64>) -> (Pose, bool) {
    let mirrored = det3(&r_w2c) > 0.0;
    let s = scale.map_or(1.0, f64::abs);
    // camera_ours = F cam_authors, world_ours = G world_authors (G = F when mirrored, else I):
    // R_ours = F R G, t_ours = F T.
    let r: [[f64; 3]; 3] = std::array::from_fn(|a| {
        std::array::from_fn(|b| FLIP_X[a] * r_w2c[a][b] * if mirrored { FLIP_X[b] } else { 1.0 })
    });
    let t: [f64; 3] = std::array::from_fn(|a| FLIP_X[a] * t_w2c[a] / s);
    (Pose::from_rotation_rows_translation(r, t).inverse(), mirrored)
}

/// A point of the authors' world (SfM units) in the loaded scene's world: mirrored in x when
/// [`pose_from_authors`] said so, and divided by the scale's magnitude when there is one.
pub fn world_point_from_authors(p: [f64; 3], mirrored: bool, scale: Option<f64>) -> [f64; 3] {
    let s = scale.map_or(1.0, f64::abs);
    std::array::from_fn(|a| p[a] * if mirrored { FLIP_X[a] } else { 1.0 } / s)
}

/// Project a world point as the authors' code does: `x = -X fx / Z + cx`, `y = Y fy / Z + cy`
/// (OpenCV pixel convention, like `cx`, `cy`). `None` behind the camera.
pub fn authors_project(r_w2c: &[[f64; 3]; 3], t_w2c: &[f64; 3], k: &Intrinsics, world: [f64; 3]) -> Option<[f64; 2]> {
    let c: [f64; 3] = std::array::from_fn(|a| (0..3).map(|b| r_w2c[a][b] * world[b]).sum::<f64>() + t_w2c[a]);
    (c[2] > 1e-9).then(|| [-c[0] * k.fx / c[2] + k.cx, c[1] * k.fy / c[2] + k.cy])
}

/// Scale magnitudes of scenes 1-9 seen in third-party code (FORMATS.md), used when there is no
/// `scales.txt` (the notes say so).
pub const THIRD_PARTY_SCALES: [f64; 9] = [6.238, 2.6919, 6.9887, 6.1620, 6.1817, 7.7468, 5.8562, 6.1502, 5.9528];

/// The scene number `k` of a `gmu_scene_00k` folder name.
pub fn scene_number(name: &str) -> Option<u32> {
    name.strip_prefix("gmu_scene_")?.parse().ok()
}

/// Scene `k`'s scale from `scales.txt` (line `k-1`): `Some(value as written)`, `None` when the
/// file has fewer lines.
pub fn read_scale(path: &Path, scene: u32) -> Result<Option<f64>, DatasetError> {
    let text = crate::read_text(path)?;
    let Some(line) = text.lines().nth(scene.saturating_sub(1) as usize) else { return Ok(None) };
    let v: f64 = line.trim().parse().map_err(|_| {
        DatasetError::format(
            path,
            Some(scene as usize),
            format!("{:?} is not a number (scene {scene}'s scale)", line.trim()),
        )
    })?;
    // The published scales are 2.7 to 7.7 SfM units per metre.
    if !(v.is_finite() && (1e-6..=1e6).contains(&v.abs())) {
        return Err(DatasetError::format(
            path,
            Some(scene as usize),
            format!(
                "scene {scene}'s scale {v:?}: expected a finite magnitude between 1e-6 and 1e6 (SfM units per metre)"
            ),
        ));
    }
    Ok(Some(v))
}

/// A box of the authors' box file.
#[derive(Debug, Clone, PartialEq)]
pub struct AuthorsBox {
    /// `category`.
    pub category: String,
    /// `label`, when present.
    pub label: Option<i64>,
    /// From the 1-based inclusive `left, top, right, bottom`.
    pub bbox: Box2,
}

/// Read the authors' box file (`bboxes`, ordered like the pose file's `frames`): per entry,
/// its boxes (none for an empty entry).
pub fn read_boxes(path: &Path) -> Result<Vec<Vec<AuthorsBox>>, DatasetError> {
    let file = mat::read(path)?;
    let v = file.require(path, "bboxes")?;
    let entries: Vec<MatArray> = match v {
        MatArray::Cell { items, .. } => items.clone(),
        MatArray::Struct { fields, elements, .. } => elements
            .iter()
            .map(|e| MatArray::Struct { dims: vec![1, 1], fields: fields.clone(), elements: vec![e.clone()] })
            .collect(),
        other => {
            return Err(DatasetError::format(
                path,
                None,
                format!("`bboxes` is a {}, expected a 1xN cell or struct array", other.describe()),
            ));
        }
    };
    entries
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let recs =
                mat::records(e).map_err(|m| DatasetError::format(path, None, format!("bboxes{{{}}}: {m}", i + 1)))?;
            recs.iter()
                .enumerate()
                .map(|(j, r)| {
                    let at =
                        |m: String| DatasetError::format(path, None, format!("bboxes{{{}}}({}): {m}", i + 1, j + 1));
                    let num = |f: &str| {
                        r.get(f).and_then(MatScalar::num).filter(|v| v.is_finite()).ok_or_else(|| {
                            at(format!(
                                "field `{f}` missing or not a number (fields: {:?})",
                                r.keys().collect::<Vec<_>>()
                            ))
                        })
                    };
                    let (top, left, bottom, right) = (num("top")?, num("left")?, num("bottom")?, num("right")?);
                    // Found by the fuzz target: 1.3e308 is finite as f64 and infinite as f32.
                    if [top, bottom, left, right].iter().any(|v| v.abs() > 1e6) {
                        return Err(at(format!(
                            "box edges top {top:?} bottom {bottom:?} left {left:?} right {right:?}: beyond 1e6 pixels, not pixel positions"
                        )));
                    }
                    let category = r.get("category").and_then(MatScalar::text).unwrap_or("").trim().to_string();
                    let label = r.get("label").and_then(MatScalar::num).map(|l| l as i64);
                    if category.is_empty() && label.is_none() {
                        return Err(at("neither `category` nor `label`".into()));
                    }
                    let bbox = Box2::from_one_based_inclusive(left as f32, top as f32, right as f32, bottom as f32);
                    Ok(AuthorsBox { category, label, bbox })
                })
                .collect()
        })
        .collect()
}

fn first_file(candidates: &[PathBuf]) -> Option<PathBuf> {
    candidates.iter().find(|p| p.is_file()).cloned()
}

/// Poses from the pose file onto `frames` (matched by image number); boxes from the box file
/// when `use_boxes`. Returns the box file's boxes per frame number, when used, and whether the
/// poses are in metres (a scale was found; `true` when there are no poses).
#[allow(clippy::too_many_arguments)]
/// What the authors' files gave a scene: the boxes (when used), whether the poses are in
/// metres, and the world's convention (`(mirrored in x, scale)`, when there were poses).
struct AuthorsFiles {
    boxes: Option<HashMap<u64, Vec<AuthorsBox>>>,
    metric: bool,
    world: Option<(bool, Option<f64>)>,
}

/// The authors' 3D object segments of scene `scene_name` (`objects3D/<scene>/object<ID>.ply`,
/// `<scene>` the folder's name or `scene_<k>`; ID the product's label, 1 to 11 in the paper's
/// order), in countertop's world: the same mirroring and scale as the poses, so they sit where
/// the fused cloud has the objects. Without poses (`world` absent) their frame is unknown and
/// they are left out, with a note.
fn read_objects3d(
    root: &Path,
    scene_name: &str,
    world: Option<(bool, Option<f64>)>,
    classes: &ClassSet,
    notes: &mut LoadNotes,
) -> Result<Vec<GtObject>, DatasetError> {
    let base = root.join("gmu-kitchens_info/scene_annotation/objects3D");
    let mut dirs = vec![base.join(scene_name)];
    if let Some(k) = scene_number(scene_name) {
        dirs.push(base.join(format!("scene_{k}")));
    }
    let Some(dir) = dirs.into_iter().find(|d| d.is_dir()) else { return Ok(Vec::new()) };
    let mut files: Vec<(u64, PathBuf)> = std::fs::read_dir(&dir)
        .map_err(|e| DatasetError::Io { path: dir.clone(), message: e.to_string() })?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter_map(|p| {
            let stem = p.file_stem()?.to_str()?.to_string();
            let id = stem.strip_prefix("object")?.parse::<u64>().ok()?;
            p.extension().is_some_and(|x| x.eq_ignore_ascii_case("ply")).then_some((id, p))
        })
        .collect();
    files.sort();
    let Some((mirrored, scale)) = world else {
        if !files.is_empty() {
            notes.warnings.push(format!(
                "{}: {} object segments, but the scene has no pose file, so their frame is unknown; not used",
                dir.display(),
                files.len()
            ));
        }
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    for (id, path) in files {
        let Some(class) = BIGBIRD_OBJECTS.get((id as usize).wrapping_sub(1)).and_then(|n| classes.id_of(n)) else {
            notes
                .warnings
                .push(format!("{}: object ID {id} is not one of the 11 products (1 to 11); left out", path.display()));
            continue;
        };
        let ply = crate::ply::read(&path)?;
        let segment_in_world_m = ply
            .positions
            .iter()
            .map(|p| world_point_from_authors(p.map(|v| v as f64), mirrored, scale).map(|v| v as f32))
            .collect::<Vec<_>>();
        if segment_in_world_m.is_empty() {
            notes.warnings.push(format!("{}: no vertices; left out", path.display()));
            continue;
        }
        out.push(GtObject { instance: class.0 as u32, class, segment_in_world_m });
    }
    notes.found.push(format!("{}: {} object segments", dir.display(), out.len()));
    Ok(out)
}

fn apply_authors_files(
    root: &Path,
    scene_name: &str,
    frames: &mut [Frame],
    numbers: &[u64],
    use_boxes: bool,
    with_xml: usize,
    notes: &mut LoadNotes,
) -> Result<AuthorsFiles, DatasetError> {
    let info = root.join("gmu-kitchens_info");
    let Some(k) = scene_number(scene_name) else {
        notes.found.push(format!("{scene_name}: no scene number in the name; pose and box .mat files not looked for"));
        return Ok(AuthorsFiles { boxes: None, metric: true, world: None });
    };
    let pose_dir = info.join("scene_pose_info");
    let pose_path = first_file(&[
        pose_dir.join(format!("scene_{k}_reconstruct_info_frame_sort.mat")),
        pose_dir.join(format!("gmu_scene_{k:03}_reconstruct_info_frame_sort.mat")),
    ]);
    let box_dir = info.join("scene_annotation/bboxes");
    let box_path = first_file(&[
        box_dir.join(format!("scene_{k}_annotated_bboxes.mat")),
        box_dir.join(format!("gmu_scene_{k:03}_annotated_bboxes.mat")),
    ]);
    let Some(pose_path) = pose_path else {
        notes.found.push(format!("no pose file for scene {k} in {}: frames have no poses", pose_dir.display()));
        if box_path.is_some() && use_boxes {
            notes
                .warnings
                .push("box .mat present but no pose file: its entries follow the pose file's order; not used".into());
        }
        return Ok(AuthorsFiles { boxes: None, metric: true, world: None });
    };
    let poses = read_poses(&pose_path)?;
    let scale_path = first_file(&[root.join("scales.txt"), info.join("scales.txt")]);
    let mut scale = match &scale_path {
        Some(p) => read_scale(p, k)?,
        None => None,
    };
    match (scale, &scale_path) {
        (Some(s), Some(p)) => notes.found.push(format!(
            "scale {} from {} line {k} (sign {}; magnitude used): poses in metres",
            s.abs(),
            p.display(),
            if s < 0.0 { "negative" } else { "positive" }
        )),
        _ => match THIRD_PARTY_SCALES.get((k as usize).wrapping_sub(1)) {
            Some(&s) => {
                notes.found.push(format!(
                    "no scale for scene {k} in scales.txt (file {}): used {s}, the magnitude seen in third-party code; poses in metres",
                    scale_path.as_ref().map_or("absent".to_string(), |p| p.display().to_string())
                ));
                scale = Some(s);
            }
            None => notes.found.push(format!(
                "no scale for scene {k} (no scales.txt line, no published value): poses are in SfM units, not metres"
            )),
        },
    }
    // Without a scale the poses stay in SfM units: the `dataset` pose source says so.
    let metric = scale.is_some();
    let index: HashMap<u64, usize> = numbers.iter().enumerate().map(|(i, n)| (*n, i)).collect();
    let (mut posed, mut unmatched, mut other_handed) = (0, 0, 0);
    let mut mirrored_scene = None;
    for e in &poses.entries {
        let Some(&fi) = e.frame_number.and_then(|n| index.get(&n)) else {
            unmatched += 1;
            continue;
        };
        let (pose, mirrored) = pose_from_authors(e.r_w2c, e.t_w2c, scale);
        if *mirrored_scene.get_or_insert(mirrored) != mirrored {
            other_handed += 1;
            continue;
        }
        frames[fi].world_from_camera = Some(pose);
        posed += 1;
    }
    notes.found.push(format!(
        "poses {}: {} entries, {}; {posed} of {} frames posed{}",
        pose_path.display(),
        poses.entries.len(),
        poses.variant,
        frames.len(),
        match mirrored_scene {
            Some(true) => "; Rw2c proper: world mirrored in x (authors' camera x points left)",
            Some(false) => "; Rw2c improper: camera x flipped, world kept",
            None => "",
        }
    ));
    if unmatched > 0 {
        notes
            .warnings
            .push(format!("{}: {unmatched} entries name no loaded image (joined on imgName)", pose_path.display()));
    }
    if other_handed > 0 {
        notes.warnings.push(format!(
            "{}: {other_handed} entries have det(Rw2c) of the other sign than the first; left unposed",
            pose_path.display()
        ));
    }
    if posed < frames.len() {
        notes.warnings.push(format!("{} frames have no pose in {}", frames.len() - posed, pose_path.display()));
    }
    let world = mirrored_scene.map(|m| (m, scale));
    let Some(box_path) = box_path else { return Ok(AuthorsFiles { boxes: None, metric, world }) };
    if !use_boxes {
        notes.found.push(format!("both VOC XML ({with_xml} frames) and {}: VOC XML used", box_path.display()));
        return Ok(AuthorsFiles { boxes: None, metric, world });
    }
    let boxes = read_boxes(&box_path)?;
    if boxes.len() != poses.entries.len() {
        notes.warnings.push(format!(
            "{}: {} entries, the pose file has {}: joined by position for the first {}",
            box_path.display(),
            boxes.len(),
            poses.entries.len(),
            boxes.len().min(poses.entries.len())
        ));
    }
    let mut by_number = HashMap::new();
    for (e, b) in poses.entries.iter().zip(boxes) {
        if let Some(n) = e.frame_number {
            by_number.insert(n, b);
        }
    }
    notes.found.push(format!("boxes from {} (no VOC XML)", box_path.display()));
    Ok(AuthorsFiles { boxes: Some(by_number), metric, world })
}

fn class_of(
    classes: &mut ClassSet,
    b: &AuthorsBox,
    path_hint: &str,
    notes: &mut LoadNotes,
) -> countertop_core::ClassId {
    if let Some(id) = classes.id_of(&b.category) {
        return id;
    }
    let by_label = b.label.and_then(|l| usize::try_from(l).ok()).and_then(|l| BIGBIRD_OBJECTS.get(l.wrapping_sub(1)));
    if let Some(id) = by_label.and_then(|name| classes.id_of(name)) {
        return id;
    }
    notes
        .warnings
        .push(format!("{path_hint}: class {:?} is not one of the 11 products; kept, not evaluated", b.category));
    classes.add(ObjectClass { name: b.category.clone(), evaluated: false, transparent: false })
}
