//! A folder of a researcher's own RGB-D frames: colour and depth pairs named
//! `<name>_rgb.<ext>` and `<name>_depth.<ext>` (also `_color`/`-color`, `-depth`; PNG, JPEG
//! or TIFF, depth 16-bit), and organized PCD clouds (`<name>.pcd`, colour and depth in one
//! file). A folder of such folders is a dataset of scenes.
//!
//! The colour camera comes from the scene folder's `camera.toml` ([`CAMERA_FILE`]: `fx`, `fy`,
//! `cx`, `cy`, optionally the `width` and `height` they are for and the depth images'
//! `depth_units_per_m`; for a folder of frames from a sensor other than the dataset's), else
//! from the configuration, else from a PCL grabber file beside the frame (`<name>.xml`, its
//! `<rgb>` focal lengths and principal point), else, for a PCD cloud, from the cloud's grid
//! ([`countertop_core::pcd::PcdCloud::recover_intrinsics`]); a pair with none of these is an
//! error that says so. A scene of one frame has that frame's
//! camera as its world (the identity pose); longer scenes have no poses (a pose source must
//! give them).
//!
//! Ground truth, optional, is `boxes.toml` in the scene's folder: one `[[object]]` per
//! object per frame, `frame` (the frame's name), `name` (the object; each name is its own
//! class, as instance detection needs), `box = [min_x, min_y, max_x, max_y]` in countertop's
//! pixel convention (`[min, max)`, pixels from the top-left corner), and `flat`,
//! `transparent` and `no_depth` flags. Flat objects (paper, a mat) are listed but not
//! evaluated: no depth proposal can stand out from the plane they lie on. Transparent ones,
//! and those the sensor gives no depth on (closer than its range, or too thin), are evaluated
//! and reported apart, as the paper's "without transparent" figures are.

use crate::{DatasetError, gmu::LoadNotes, read_text};
use countertop_core::{
    Box2, ClassSet, Frame, FrameSource, GroundTruth, GtBox, Intrinsics, ObjectClass, Pose, Scene, pcd,
};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The colour file suffixes a pair may use (before the extension).
pub const COLOR_SUFFIXES: [&str; 4] = ["_rgb", "_color", "-color", "_colour"];
/// The depth file suffixes.
pub const DEPTH_SUFFIXES: [&str; 2] = ["_depth", "-depth"];
const IMAGE_EXTENSIONS: [&str; 5] = ["png", "jpg", "jpeg", "tif", "tiff"];
/// The ground-truth file of a scene folder.
pub const BOXES_FILE: &str = "boxes.toml";
/// A scene folder's own camera: its frames' intrinsics and depth units.
pub const CAMERA_FILE: &str = "camera.toml";

/// A scene folder's `camera.toml`: the pinhole camera of its colour (and registered depth)
/// images, e.g. for a TUM RGB-D frame `fx = 525.0`, `fy = 525.0`, `cx = 319.5`, `cy = 239.5`,
/// `depth_units_per_m = 5000.0`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraFile {
    /// Focal lengths and principal point, pixels.
    pub fx: f64,
    /// See `fx`.
    pub fy: f64,
    /// See `fx`.
    pub cx: f64,
    /// See `fx`.
    pub cy: f64,
    /// The image size these are for (absent: the frames' own; scaled when they differ).
    pub width: Option<u32>,
    /// See `width`.
    pub height: Option<u32>,
    /// Depth units per metre of the folder's 16-bit depth images (absent: the dataset's).
    pub depth_units_per_m: Option<f32>,
}

/// A TOML parse error of `path` as a format error at its line.
fn toml_error(path: &Path, text: &str, e: &toml::de::Error, hint: &str) -> DatasetError {
    let line = e.span().map(|s| text[..s.start.min(text.len())].lines().count().max(1));
    DatasetError::format(path, line, format!("{}{hint}", e.message()))
}

/// Read and check `dir/camera.toml`, if there is one.
pub fn read_camera_file(dir: &Path) -> Result<Option<CameraFile>, DatasetError> {
    let path = dir.join(CAMERA_FILE);
    if !path.is_file() {
        return Ok(None);
    }
    let text = read_text(&path)?;
    let cam: CameraFile = toml::from_str(&text).map_err(|e| {
        toml_error(&path, &text, &e, " (expected fx, fy, cx, cy, and optionally width, height, depth_units_per_m)")
    })?;
    if cam.width.is_some() != cam.height.is_some() {
        return Err(DatasetError::format(&path, None, "width and height: give both, positive, or neither"));
    }
    // Focal lengths, principal point and size as every camera reader checks them (an absent
    // size is the frames' own, checked when they are read).
    Intrinsics::pinhole(cam.width.unwrap_or(1), cam.height.unwrap_or(1), cam.fx, cam.fy, cam.cx, cam.cy)
        .validate()
        .map_err(|m| DatasetError::format(&path, None, m))?;
    if let Some(u) = cam.depth_units_per_m
        && !(u.is_finite() && u > 0.0)
    {
        return Err(DatasetError::format(&path, None, format!("depth_units_per_m = {u}: must be positive")));
    }
    Ok(Some(cam))
}

/// How to read a folder.
#[derive(Debug, Clone)]
pub struct FolderOptions {
    /// The colour camera (scaled to the images' size when it differs); absent: a grabber
    /// XML beside each frame, or a PCD cloud's grid.
    pub intrinsics: Option<Intrinsics>,
    /// Depth units per metre of the 16-bit depth images (1000: millimetres). PCD clouds are
    /// in metres.
    pub depth_units_per_m: f32,
    /// At most this many frames per scene.
    pub max_frames: Option<usize>,
}

/// One frame's files.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameFiles {
    /// The frame's name: the file stem without its colour/depth suffix.
    pub name: String,
    /// Colour (an image, or the `.pcd` cloud).
    pub color: PathBuf,
    /// Depth (an image, or the same `.pcd` cloud).
    pub depth: PathBuf,
}

fn extension(p: &Path) -> String {
    p.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default()
}

fn split_suffix<'a>(stem: &'a str, suffixes: &[&str]) -> Option<&'a str> {
    suffixes.iter().find_map(|s| stem.strip_suffix(s)).filter(|b| !b.is_empty())
}

/// The frames in `dir` (sorted by name), and what was left unpaired.
pub fn frame_files(dir: &Path) -> Result<(Vec<FrameFiles>, Vec<String>), DatasetError> {
    let rd = std::fs::read_dir(dir).map_err(|e| DatasetError::Io { path: dir.to_owned(), message: e.to_string() })?;
    let mut files: Vec<PathBuf> = rd.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.is_file()).collect();
    files.sort();
    let mut color: BTreeMap<String, PathBuf> = BTreeMap::new();
    let mut depth: BTreeMap<String, PathBuf> = BTreeMap::new();
    let mut frames = Vec::new();
    for f in &files {
        let ext = extension(f);
        let stem = f.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        if ext == "pcd" {
            frames.push(FrameFiles { name: stem, color: f.clone(), depth: f.clone() });
        } else if IMAGE_EXTENSIONS.contains(&ext.as_str()) {
            if let Some(base) = split_suffix(&stem, &COLOR_SUFFIXES) {
                color.insert(base.to_string(), f.clone());
            } else if let Some(base) = split_suffix(&stem, &DEPTH_SUFFIXES) {
                depth.insert(base.to_string(), f.clone());
            }
        }
    }
    let mut unpaired = Vec::new();
    for (base, c) in &color {
        match depth.remove(base) {
            Some(d) => frames.push(FrameFiles { name: base.clone(), color: c.clone(), depth: d }),
            None => unpaired.push(format!("{}: no depth image {base}_depth.* beside it; left out", c.display())),
        }
    }
    for d in depth.values() {
        unpaired.push(format!("{}: no colour image beside it; left out", d.display()));
    }
    frames.sort_by(|a, b| a.name.cmp(&b.name));
    Ok((frames, unpaired))
}

/// The scene folders under `path`: `path` itself when it holds frames, else its subfolders
/// that do (sorted).
pub fn scene_dirs(path: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let holds = |d: &Path| frame_files(d).is_ok_and(|(f, _)| !f.is_empty());
    if holds(path) {
        return Ok(vec![path.to_owned()]);
    }
    let rd = std::fs::read_dir(path).map_err(|e| DatasetError::Io { path: path.to_owned(), message: e.to_string() })?;
    let mut dirs: Vec<PathBuf> =
        rd.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.is_dir() && holds(p)).collect();
    dirs.sort();
    if dirs.is_empty() {
        return Err(DatasetError::Missing {
            path: path.to_owned(),
            what: format!(
                "RGB-D frames: <name>_rgb.<png|jpg|tiff> with <name>_depth.<png|tiff>, or organized <name>.pcd clouds, \
                 in this folder or its subfolders{}",
                crate::unreachable_entries(path)
            ),
        });
    }
    Ok(dirs)
}

/// The `<rgb>` camera of a PCL grabber file (`focal_length_x`, `focal_length_y`,
/// `principal_point_x`, `principal_point_y`) for an image of `width x height`.
pub fn read_grabber_xml(path: &Path, width: u32, height: u32) -> Result<Intrinsics, DatasetError> {
    let text = read_text(path)?;
    // PCL writes a document with two roots (<rgb> and <depth>): wrap it.
    let body = text.trim_start();
    let body = match body.strip_prefix("<?") {
        Some(rest) => rest.split_once("?>").map_or("", |(_, after)| after),
        None => body,
    };
    let wrapped = format!("<grabber>{body}</grabber>");
    let doc = roxmltree::Document::parse(&wrapped)
        .map_err(|e| DatasetError::format(path, None, format!("not a PCL grabber XML file: {e}")))?;
    let rgb = doc
        .root_element()
        .children()
        .find(|n| n.has_tag_name("rgb"))
        .ok_or_else(|| DatasetError::format(path, None, "no <rgb> element (the colour camera)"))?;
    let value = |tag: &str| -> Result<f64, DatasetError> {
        let node = rgb
            .children()
            .find(|n| n.has_tag_name(tag))
            .ok_or_else(|| DatasetError::format(path, None, format!("<rgb> has no <{tag}>")))?;
        let t = node.text().unwrap_or("").trim();
        t.parse::<f64>().map_err(|_| DatasetError::format(path, None, format!("<rgb><{tag}> {t:?} is not a number")))
    };
    let k = Intrinsics::pinhole(
        width,
        height,
        value("focal_length_x")?,
        value("focal_length_y")?,
        value("principal_point_x")?,
        value("principal_point_y")?,
    );
    k.validate().map_err(|m| DatasetError::format(path, None, m))?;
    Ok(k)
}

fn image_size(path: &Path) -> Result<(u32, u32), DatasetError> {
    countertop_core::deps::note(path);
    image::image_dimensions(path).map_err(|e| DatasetError::Io { path: path.to_owned(), message: e.to_string() })
}

/// One frame's camera: the folder's `camera.toml`, the configured one, the grabber XML beside
/// it, or the PCD grid's.
fn intrinsics_of(
    dir: &Path,
    f: &FrameFiles,
    opts: &FolderOptions,
    camera: Option<&CameraFile>,
    notes: &mut LoadNotes,
) -> Result<Intrinsics, DatasetError> {
    let is_pcd = countertop_core::images::is_pcd(&f.color);
    let cloud = if is_pcd { Some(pcd::read(&f.color).map_err(|e| core_error(&f.color, e))?) } else { None };
    let (w, h) = match &cloud {
        Some(c) => {
            if !c.is_organized() {
                return Err(DatasetError::format(
                    &f.color,
                    None,
                    format!("WIDTH {} HEIGHT 1: an unorganized cloud is not an RGB-D frame", c.header.width),
                ));
            }
            (c.header.width as u32, c.header.height as u32)
        }
        None => {
            let (c, d) = (image_size(&f.color)?, image_size(&f.depth)?);
            if c != d {
                return Err(DatasetError::format(
                    &f.depth,
                    None,
                    format!("depth is {}x{}, its colour image {} is {}x{}", d.0, d.1, f.color.display(), c.0, c.1),
                ));
            }
            c
        }
    };
    if let Some(c) = camera {
        let (cw, ch) = (c.width.unwrap_or(w), c.height.unwrap_or(h));
        let k = Intrinsics::pinhole(cw, ch, c.fx, c.fy, c.cx, c.cy);
        return Ok(if (cw, ch) == (w, h) { k } else { k.scaled_to(w, h) });
    }
    if let Some(k) = &opts.intrinsics {
        return Ok(if (k.width, k.height) == (w, h) { k.clone() } else { k.scaled_to(w, h) });
    }
    let xml = dir.join(format!("{}.xml", f.name));
    if xml.is_file() {
        notes.found.push(format!("{}: intrinsics from {}", f.name, xml.display()));
        return read_grabber_xml(&xml, w, h);
    }
    match cloud {
        Some(c) => {
            let k = c.recover_intrinsics().map_err(|e| core_error(&f.color, e))?;
            notes.found.push(format!(
                "{}: intrinsics recovered from the organized grid: fx {:.2} fy {:.2} cx {:.2} cy {:.2}",
                f.name, k.fx, k.fy, k.cx, k.cy
            ));
            Ok(k)
        }
        None => Err(DatasetError::Missing {
            path: xml,
            what: format!(
                "the colour camera of {}: put a camera.toml (fx, fy, cx, cy) in its folder, give \
                 dataset.intrinsics (width, height, fx, fy, cx, cy) or put a PCL grabber XML beside the frame",
                f.color.display()
            ),
        }),
    }
}

/// A PCD reader's error as a dataset error about `file` (its format errors name it already).
fn core_error(file: &Path, e: countertop_core::CoreError) -> DatasetError {
    match e {
        countertop_core::CoreError::Format { path, message } => DatasetError::Format { path, line: None, message },
        other => DatasetError::format(file, None, other.to_string()),
    }
}

/// Read scene folder `dir`.
pub fn load_scene(dir: &Path, opts: &FolderOptions) -> Result<(Scene, LoadNotes), DatasetError> {
    let (mut files, unpaired) = frame_files(dir)?;
    let mut notes = LoadNotes { found: Vec::new(), warnings: unpaired };
    if files.is_empty() {
        return Err(DatasetError::Missing { path: dir.to_owned(), what: "RGB-D frames (see scene_dirs)".into() });
    }
    if let Some(m) = opts.max_frames {
        files.truncate(m.max(1));
    }
    let single = files.len() == 1;
    let camera = read_camera_file(dir)?;
    if let Some(c) = &camera {
        notes.found.push(format!(
            "{}: fx {} fy {} cx {} cy {}{}{}",
            dir.join(CAMERA_FILE).display(),
            c.fx,
            c.fy,
            c.cx,
            c.cy,
            c.depth_units_per_m.map(|u| format!(", {u} depth units per metre")).unwrap_or_default(),
            if opts.intrinsics.is_some() { " (used for this folder instead of dataset.intrinsics)" } else { "" }
        ));
    }
    let depth_units = camera.as_ref().and_then(|c| c.depth_units_per_m).unwrap_or(opts.depth_units_per_m);
    let mut frames = Vec::with_capacity(files.len());
    for f in &files {
        let intrinsics = intrinsics_of(dir, f, opts, camera.as_ref(), &mut notes)?;
        let units = if countertop_core::images::is_pcd(&f.depth) { 1.0 } else { depth_units };
        frames.push(Frame {
            name: f.name.clone(),
            intrinsics,
            world_from_camera: single.then(Pose::identity),
            source: FrameSource::Files {
                color_path: f.color.clone(),
                depth_path: f.depth.clone(),
                depth_units_per_m: units,
                depth_encoding: Default::default(),
            },
        });
    }
    if single {
        notes.found.push("one frame: its camera is the world (identity pose)".into());
    }
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into());
    let mut scene = Scene {
        name,
        frames,
        classes: ClassSet::default(),
        ground_truth: None,
        sparse: None,
        source_dir: Some(dir.to_owned()),
        poses_metric: true,
    };
    let boxes = dir.join(BOXES_FILE);
    if boxes.is_file() {
        let (classes, gt) = read_boxes(&boxes, &scene.frames, &mut notes.warnings)?;
        notes.found.push(format!(
            "{}: {} boxes of {} objects",
            boxes.display(),
            gt.boxes_per_frame.iter().map(Vec::len).sum::<usize>(),
            classes.len()
        ));
        scene.classes = classes;
        scene.ground_truth = Some(gt);
    }
    Ok((scene, notes))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BoxesFile {
    #[serde(default)]
    object: Vec<BoxEntry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BoxEntry {
    frame: String,
    name: String,
    #[serde(rename = "box")]
    bbox: [f32; 4],
    #[serde(default)]
    flat: bool,
    #[serde(default)]
    transparent: bool,
    #[serde(default)]
    no_depth: bool,
}

/// Read a `boxes.toml` (see the module's documentation) for `frames`: the classes (one per
/// object name, in order of first appearance) and the boxes per frame.
pub fn read_boxes(
    path: &Path,
    frames: &[Frame],
    warnings: &mut Vec<String>,
) -> Result<(ClassSet, GroundTruth), DatasetError> {
    let text = read_text(path)?;
    let file: BoxesFile = toml::from_str(&text).map_err(|e| toml_error(path, &text, &e, ""))?;
    let mut classes = ClassSet::default();
    let mut boxes_per_frame = vec![Vec::new(); frames.len()];
    for (k, o) in file.object.iter().enumerate() {
        let at = |what: String| DatasetError::format(path, None, format!("object {} ({:?}): {what}", k + 1, o.name));
        let Some(f) = frames.iter().position(|f| f.name == o.frame) else {
            return Err(at(format!(
                "frame {:?} is not a frame of the folder (its frames: {})",
                o.frame,
                frames.iter().map(|f| f.name.as_str()).collect::<Vec<_>>().join(", ")
            )));
        };
        if o.name.trim().is_empty() {
            return Err(at("an empty name".into()));
        }
        // Both are "the depth sensor fails on it" to the evaluation.
        let depth_fails = o.transparent || o.no_depth;
        let id = match classes.id_of(&o.name) {
            Some(id) => {
                if classes.get(id).is_some_and(|c| c.evaluated == o.flat || c.transparent != depth_fails) {
                    return Err(at(
                        "its flat/transparent/no_depth flags differ from the same object's earlier entry".into()
                    ));
                }
                id
            }
            None => classes.add(ObjectClass { name: o.name.clone(), evaluated: !o.flat, transparent: depth_fails }),
        };
        if boxes_per_frame[f].iter().any(|b: &GtBox| b.class == id) {
            return Err(at(format!("a second box in frame {:?}", o.frame)));
        }
        let k = &frames[f].intrinsics;
        let [x0, y0, x1, y1] = o.bbox;
        if x1 <= x0 || y1 <= y0 {
            return Err(at(format!("box {:?}: expected [min_x, min_y, max_x, max_y] with max > min", o.bbox)));
        }
        let Some(bbox) = crate::gt_box_in_image(Box2::new(x0, y0, x1, y1), k.width, k.height, path, &o.name, warnings)
        else {
            continue;
        };
        boxes_per_frame[f].push(GtBox { instance: id.0 as u32, class: id, bbox, visible_fraction: None });
    }
    Ok((classes, GroundTruth { objects: Vec::new(), boxes_per_frame }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair(dir: &Path, name: &str, w: u32, h: u32) {
        image::RgbImage::from_pixel(w, h, image::Rgb([10, 20, 30])).save(dir.join(format!("{name}_rgb.png"))).unwrap();
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(w, h, image::Luma([1500]))
            .save(dir.join(format!("{name}_depth.tiff")))
            .unwrap();
    }

    const XML: &str = "<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<rgb>\n\t<focal_length_x>52.5</focal_length_x>\n\t\
        <focal_length_y>52.5</focal_length_y>\n\t<principal_point_x>32</principal_point_x>\n\t\
        <principal_point_y>24</principal_point_y>\n</rgb>\n<depth>\n\t<focal_length_x>52.5</focal_length_x>\n</depth>\n";

    #[test]
    fn pairs_clouds_cameras_and_boxes_are_read() {
        let tmp = tempfile::tempdir().unwrap();
        let d = tmp.path().join("desk");
        std::fs::create_dir_all(&d).unwrap();
        pair(&d, "a", 64, 48);
        std::fs::write(d.join("a.xml"), XML).unwrap();
        image::RgbImage::new(64, 48).save(d.join("lonely_rgb.png")).unwrap();
        // An organized cloud seen by a 40x30 pinhole camera.
        let k = Intrinsics::pinhole(40, 30, 35.0, 35.0, 19.5, 14.5);
        let pos: Vec<[f32; 3]> = (0..1200)
            .map(|p| {
                let v = k.backproject_pixel(p % 40, p / 40, 2.0);
                [v[0] as f32, v[1] as f32, v[2] as f32]
            })
            .collect();
        pcd::write(&d.join("b.pcd"), &pos, &vec![[1, 2, 3]; 1200], 30, pcd::PcdData::BinaryCompressed).unwrap();
        std::fs::write(
            d.join(BOXES_FILE),
            "[[object]]\nframe = \"a\"\nname = \"mug\"\nbox = [10, 5, 30, 20]\n\n\
             [[object]]\nframe = \"b\"\nname = \"mug\"\nbox = [30, 20, 41, 31]\n\n\
             [[object]]\nframe = \"b\"\nname = \"paper\"\nbox = [0, 0, 5, 5]\nflat = true\n",
        )
        .unwrap();
        assert_eq!(scene_dirs(tmp.path()).unwrap(), vec![d.clone()]);
        let opts = FolderOptions { intrinsics: None, depth_units_per_m: 1000.0, max_frames: None };
        let (scene, notes) = load_scene(&d, &opts).unwrap();
        assert_eq!(scene.frames.iter().map(|f| f.name.as_str()).collect::<Vec<_>>(), ["a", "b"]);
        assert_eq!(scene.frames[0].intrinsics, Intrinsics::pinhole(64, 48, 52.5, 52.5, 32.0, 24.0));
        assert!((scene.frames[1].intrinsics.fx - 35.0).abs() < 1e-3, "{:?}", scene.frames[1].intrinsics);
        assert!(notes.warnings.iter().any(|w| w.contains("lonely_rgb.png") && w.contains("no depth")), "{notes:?}");
        assert!(notes.warnings.iter().any(|w| w.contains("overhangs")), "the box past the edge is clipped: {notes:?}");
        let a = scene.frames[0].load().unwrap();
        assert_eq!(a.depth.get(3, 3), Some(1.5));
        let b = scene.frames[1].load().unwrap();
        assert_eq!((b.color.get(0, 0), b.depth.get(5, 5)), ([1, 2, 3], Some(2.0)));
        let gt = scene.ground_truth.unwrap();
        assert_eq!(gt.boxes_per_frame[0].len(), 1);
        assert_eq!(gt.boxes_per_frame[1].len(), 2);
        assert_eq!(gt.boxes_per_frame[1][0].bbox, Box2::new(30.0, 20.0, 40.0, 30.0));
        assert_eq!(scene.classes.len(), 2);
        assert!(!scene.classes.classes[1].evaluated, "flat objects are not evaluated");
        assert!(scene.frames.iter().all(|f| f.world_from_camera.is_none()), "two frames: no poses");
    }

    #[test]
    fn a_folders_camera_file_gives_its_intrinsics_and_depth_units() {
        let tmp = tempfile::tempdir().unwrap();
        let d = tmp.path();
        pair(d, "a", 64, 48);
        // Given for 640x480, the images are 64x48: scaled; depth 1500 units at 5000 per metre.
        std::fs::write(
            d.join(CAMERA_FILE),
            "fx = 525.0\nfy = 520.0\ncx = 319.5\ncy = 239.5\nwidth = 640\nheight = 480\ndepth_units_per_m = 5000.0\n",
        )
        .unwrap();
        let configured = Intrinsics::pinhole(64, 48, 10.0, 10.0, 32.0, 24.0);
        let opts = FolderOptions { intrinsics: Some(configured), depth_units_per_m: 1000.0, max_frames: None };
        let (scene, notes) = load_scene(d, &opts).unwrap();
        let k = &scene.frames[0].intrinsics;
        assert!((k.fx - 52.5).abs() < 1e-9 && (k.fy - 52.0).abs() < 1e-9, "{k:?}");
        assert_eq!(scene.frames[0].load().unwrap().depth.get(3, 3), Some(0.3));
        assert!(notes.found.iter().any(|n| n.contains("camera.toml") && n.contains("instead of dataset.intrinsics")));
        for (text, says) in [
            ("fx = 525.0\nfy = 525.0\ncx = 1.0\n", "cy"),
            ("fx = -1.0\nfy = 525.0\ncx = 1.0\ncy = 1.0\n", "fx = -1"),
            ("fx = 1.0\nfy = 1.0\ncx = 1.0\ncy = 1.0\nwidth = 640\n", "width and height"),
            ("fx = 1.0\nfy = 1.0\ncx = 1.0\ncy = 1.0\ndepth_units_per_m = 0.0\n", "depth_units_per_m"),
            ("fx = 1.0\nfy = 1.0\ncx = 1.0\ncy = 1.0\nk1 = 0.1\n", "k1"),
        ] {
            std::fs::write(d.join(CAMERA_FILE), text).unwrap();
            let e = load_scene(d, &opts).unwrap_err().to_string();
            assert!(e.contains("camera.toml") && e.contains(says), "{text:?}: {e}");
        }
    }

    #[test]
    fn a_pair_without_a_camera_and_bad_boxes_are_errors_naming_the_file() {
        let tmp = tempfile::tempdir().unwrap();
        let d = tmp.path();
        pair(d, "a", 64, 48);
        let opts = FolderOptions { intrinsics: None, depth_units_per_m: 1000.0, max_frames: None };
        let e = load_scene(d, &opts).unwrap_err().to_string();
        assert!(e.contains("a.xml") && e.contains("dataset.intrinsics"), "{e}");
        let opts =
            FolderOptions { intrinsics: Some(Intrinsics::pinhole(640, 480, 525.0, 525.0, 319.5, 239.5)), ..opts };
        let (scene, _) = load_scene(d, &opts).unwrap();
        assert!((scene.frames[0].intrinsics.fx - 52.5).abs() < 1e-9, "scaled to the images");
        assert!(scene.frames[0].world_from_camera.is_some(), "one frame: the identity pose");
        for (boxes, says) in [
            ("[[object]]\nframe = \"z\"\nname = \"mug\"\nbox = [1, 1, 5, 5]\n", "frame \"z\""),
            ("[[object]]\nframe = \"a\"\nname = \"mug\"\nbox = [5, 1, 1, 5]\n", "max > min"),
            ("[[object]]\nframe = \"a\"\nname = \"mug\"\nbox = [1, 1, 5]\n", "line"),
            ("[[object]]\nframe = \"a\"\nname = \"mug\"\nbox = [1, 1, 5, 5]\ncolour = 3\n", "colour"),
        ] {
            std::fs::write(d.join(BOXES_FILE), boxes).unwrap();
            let e = load_scene(d, &opts).unwrap_err().to_string();
            assert!(e.contains(BOXES_FILE) && e.contains(says), "{boxes}: {e}");
        }
    }
}
