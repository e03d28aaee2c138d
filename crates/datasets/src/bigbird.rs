//! BigBird turntable objects (and `countertop synth`'s copies in the same layout):
//!
//! ```text
//! [BigBird/]<object>/NP{1..5}_{0,3,...,357}.jpg     colour per camera and turntable angle
//! <object>/NP{c}_{a}.h5                             dataset `depth`: uint16 480x640, 100 um units
//! <object>/masks/NP{c}_{a}_mask.pbm                 object = 0 (black), PBM P1 or P4
//! <object>/calibration.h5                           NP{c}_rgb_K, NP{c}_depth_K, H_NP{c}_from_NP5, ...
//! ```
//!
//! PBM's own convention is 1 = black, so object pixels are the 1 bits. The masks give each
//! view's ground-truth box. Depth and calibration are HDF5 files: they are read only when the
//! crate is built with `--features hdf5`; without it, asking for them is an error that says
//! so, and the colour camera is assumed to have a 40 degree horizontal field of view (the
//! camera of `countertop synth`'s turntables), with a note.
//!
//! A view's frame points at its `.h5` depth file: BigBird's depth (640x480) is not registered
//! to the colour image, so [`countertop_core::Frame::load`] cannot read it; use
//! [`View::depth`].

use crate::DatasetError;
use crate::gmu::LoadNotes;
use countertop_core::{
    Box2, ClassSet, DepthImage, Frame, FrameSource, GroundTruth, GtBox, Intrinsics, ObjectClass, Scene,
};
use std::path::{Path, PathBuf};

/// BigBird depth `.h5` files: units per metre (100 micrometre units).
pub const DEPTH_UNITS_PER_M: f32 = 10_000.0;

/// The `BigBird` folder under `path` (or `path` itself).
pub fn root(path: &Path) -> PathBuf {
    if path.join("BigBird").is_dir() { path.join("BigBird") } else { path.to_path_buf() }
}

/// One turntable view of an object.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    /// Camera 1..=5 (`NP1`..`NP5`, lowest to highest).
    pub camera: u8,
    /// Turntable angle, degrees.
    pub angle_deg: u32,
    /// `NP{camera}_{angle}`.
    pub name: String,
    /// The colour image.
    pub color_path: PathBuf,
    /// The mask (`masks/NP{c}_{a}_mask.pbm`); it may not exist.
    pub mask_path: PathBuf,
    /// The depth file (`NP{c}_{a}.h5`); it may not exist.
    pub depth_path: PathBuf,
}

impl View {
    /// The view's object mask.
    pub fn mask(&self) -> Result<Mask, DatasetError> {
        read_pbm(&self.mask_path)
    }

    /// The view's depth map in metres (640x480, in the depth camera's frame).
    pub fn depth(&self) -> Result<DepthImage, DatasetError> {
        read_depth_h5(&self.depth_path)
    }
}

/// `NP{c}_{a}` from a file name `NP{c}_{a}.jpg`.
fn parse_view_name(file: &str) -> Option<(u8, u32)> {
    let stem = file.strip_suffix(".jpg")?;
    let rest = stem.strip_prefix("NP")?;
    let (c, a) = rest.split_once('_')?;
    let c: u8 = c.parse().ok()?;
    let a: u32 = a.parse().ok()?;
    (1..=5).contains(&c).then_some((c, a))
}

/// The views of one object folder, sorted by camera then angle.
pub fn views(object_dir: &Path) -> Result<Vec<View>, DatasetError> {
    countertop_core::deps::note(object_dir);
    let rd = std::fs::read_dir(object_dir)
        .map_err(|e| DatasetError::Io { path: object_dir.to_owned(), message: e.to_string() })?;
    let mut out: Vec<View> = rd
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let (camera, angle_deg) = parse_view_name(&e.file_name().to_string_lossy())?;
            let name = format!("NP{camera}_{angle_deg}");
            Some(View {
                camera,
                angle_deg,
                color_path: e.path(),
                mask_path: object_dir.join("masks").join(format!("{name}_mask.pbm")),
                depth_path: object_dir.join(format!("{name}.h5")),
                name,
            })
        })
        .collect();
    out.sort_by_key(|v| (v.camera, v.angle_deg));
    if out.is_empty() {
        return Err(DatasetError::Missing {
            path: object_dir.to_owned(),
            what: "colour views NP{1..5}_{angle}.jpg (the BigBird layout)".into(),
        });
    }
    Ok(out)
}

/// The object folders under `path` (or `path/BigBird`): folders holding at least one view,
/// sorted by name.
pub fn object_names(path: &Path) -> Result<Vec<String>, DatasetError> {
    let root = root(path);
    let rd = std::fs::read_dir(&root).map_err(|e| DatasetError::Io { path: root.clone(), message: e.to_string() })?;
    let mut names: Vec<String> = rd
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .filter(|e| {
            std::fs::read_dir(e.path()).is_ok_and(|mut r| {
                r.any(|f| f.is_ok_and(|f| parse_view_name(&f.file_name().to_string_lossy()).is_some()))
            })
        })
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    if names.is_empty() {
        return Err(DatasetError::Missing {
            path: root,
            what: "object folders with NP{1..5}_{angle}.jpg views (the BigBird layout)".into(),
        });
    }
    Ok(names)
}

/// A binary object mask.
#[derive(Debug, Clone, PartialEq)]
pub struct Mask {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major, `true` on the object.
    pub object: Vec<bool>,
}

impl Mask {
    /// Whether pixel `(i, j)` is on the object (`false` outside the image).
    pub fn get(&self, i: u32, j: u32) -> bool {
        i < self.width && j < self.height && self.object[j as usize * self.width as usize + i as usize]
    }

    /// Number of object pixels.
    pub fn count(&self) -> usize {
        self.object.iter().filter(|&&b| b).count()
    }

    /// The box around the object pixels (countertop's pixel convention), `None` when empty.
    pub fn bbox(&self) -> Option<Box2> {
        let (mut i0, mut j0, mut i1, mut j1) = (u32::MAX, u32::MAX, 0, 0);
        for j in 0..self.height {
            for i in 0..self.width {
                if self.object[j as usize * self.width as usize + i as usize] {
                    i0 = i0.min(i);
                    j0 = j0.min(j);
                    i1 = i1.max(i);
                    j1 = j1.max(j);
                }
            }
        }
        (i0 != u32::MAX).then(|| Box2::from_pixel_range(i0, j0, i1, j1))
    }
}

/// Read a PBM bitmap, plain (`P1`) or raw (`P4`); object = 1 (black).
///
/// Written here rather than with the `image` crate, whose PNM decoder reads PBM as 0/255
/// luma without saying which way round it was: the format is a few lines, and this way the
/// header is checked against the file's size before anything is allocated.
pub fn read_pbm(path: &Path) -> Result<Mask, DatasetError> {
    countertop_core::deps::note(path);
    let bytes = std::fs::read(path).map_err(|e| DatasetError::Io { path: path.to_owned(), message: e.to_string() })?;
    let err = |m: String| DatasetError::format(path, None, m);
    // The header: magic, width, height, separated by whitespace and `#` comments.
    let mut pos = 0;
    let mut token = |what: &str| -> Result<String, DatasetError> {
        loop {
            match bytes.get(pos) {
                Some(b'#') => {
                    while bytes.get(pos).is_some_and(|&b| b != b'\n') {
                        pos += 1;
                    }
                }
                Some(b) if b.is_ascii_whitespace() => pos += 1,
                Some(_) => break,
                None => return Err(err(format!("the header ends before the {what}"))),
            }
        }
        let start = pos;
        while bytes.get(pos).is_some_and(|b| !b.is_ascii_whitespace() && *b != b'#') {
            pos += 1;
        }
        Ok(String::from_utf8_lossy(&bytes[start..pos]).into_owned())
    };
    let magic = token("magic number")?;
    if magic != "P1" && magic != "P4" {
        return Err(err(format!("magic {magic:?}, expected P1 or P4 (a PBM bitmap)")));
    }
    let dim = |s: String, what: &str| -> Result<u32, DatasetError> {
        match s.parse::<u64>() {
            Ok(v) if v >= 1 && v <= u32::MAX as u64 => Ok(v as u32),
            _ => Err(err(format!("{what} {s:?} is not a positive integer"))),
        }
    };
    let width = dim(token("width")?, "width")?;
    let height = dim(token("height")?, "height")?;
    let pixels = width as u64 * height as u64;
    if magic == "P4" {
        // Exactly one whitespace byte separates the header from the bits.
        pos += 1;
        let row_bytes = (width as u64).div_ceil(8);
        let need = row_bytes * height as u64;
        let have = bytes.len().saturating_sub(pos) as u64;
        if have < need {
            return Err(err(format!(
                "P4 header says {width}x{height} ({need} bytes of pixels), the file has {have} after the header"
            )));
        }
        let data = &bytes[pos..];
        let mut object = Vec::with_capacity(pixels as usize);
        for j in 0..height as usize {
            let row = &data[j * row_bytes as usize..(j + 1) * row_bytes as usize];
            object.extend((0..width as usize).map(|i| row[i / 8] & (0x80 >> (i % 8)) != 0));
        }
        return Ok(Mask { width, height, object });
    }
    // P1: one character per pixel at least.
    let have = bytes.len().saturating_sub(pos) as u64;
    if have < pixels {
        return Err(err(format!(
            "P1 header says {width}x{height} ({pixels} pixels), the file has {have} bytes after it"
        )));
    }
    let mut object = Vec::with_capacity(pixels as usize);
    let mut comment = false;
    for &b in &bytes[pos..] {
        if object.len() as u64 == pixels {
            break;
        }
        match b {
            b'\n' => comment = false,
            _ if comment => {}
            b'#' => comment = true,
            b'0' => object.push(false),
            b'1' => object.push(true),
            b if b.is_ascii_whitespace() => {}
            other => return Err(err(format!("P1 pixel {:?}, expected 0 or 1", other as char))),
        }
    }
    if (object.len() as u64) < pixels {
        return Err(err(format!("P1 has {} of the {pixels} pixels its header says", object.len())));
    }
    Ok(Mask { width, height, object })
}

/// The error for HDF5 files in a build without HDF5 support.
#[cfg(not(feature = "hdf5"))]
fn needs_hdf5(path: &Path, what: &str) -> DatasetError {
    DatasetError::format(
        path,
        None,
        format!("reading BigBird {what} (HDF5) needs countertop-datasets built with `--features hdf5`"),
    )
}

/// Read a view's depth `.h5` (dataset `depth`, uint16, 100 um units, 0 = none) in metres.
#[cfg(not(feature = "hdf5"))]
pub fn read_depth_h5(path: &Path) -> Result<DepthImage, DatasetError> {
    Err(needs_hdf5(path, "depth"))
}

/// The colour camera `NP{camera}` from `calibration.h5` (`NP{c}_rgb_K`) at the given image size.
#[cfg(not(feature = "hdf5"))]
pub fn read_rgb_intrinsics(
    calibration: &Path,
    _camera: u8,
    _width: u32,
    _height: u32,
) -> Result<Intrinsics, DatasetError> {
    Err(needs_hdf5(calibration, "calibration"))
}

#[cfg(feature = "hdf5")]
pub use crate::bigbird_h5::{read_depth_h5, read_rgb_intrinsics};

/// How to load an object.
#[derive(Debug, Clone, Default)]
pub struct BigBirdOptions {
    /// Keep only the first this many views (camera-major order).
    pub max_frames: Option<usize>,
}

/// Load one object as a scene: its views as frames (camera-major), one ground-truth box per
/// view from its mask (views without a mask, or with an empty one, have none, with a
/// warning). The class is the object's BigBird id when it is one of the 11 products.
pub fn load_object(path: &Path, object: &str, opts: &BigBirdOptions) -> Result<(Scene, LoadNotes), DatasetError> {
    let dir = root(path).join(object);
    if !dir.is_dir() {
        return Err(DatasetError::Missing { path: dir, what: format!("the BigBird object folder of {object:?}") });
    }
    let mut notes = LoadNotes::default();
    let mut all = views(&dir)?;
    if let Some(m) = opts.max_frames {
        all.truncate(m);
    }
    let mut classes = ClassSet::bigbird();
    let class = classes.add(ObjectClass { name: object.to_string(), evaluated: true, transparent: false });
    let calibration = dir.join("calibration.h5");
    let mut cameras: Vec<(u8, Intrinsics)> = Vec::new();
    let mut frames = Vec::new();
    let mut boxes_per_frame = Vec::new();
    let (mut no_mask, mut empty, mut rescaled) = (0, 0, 0);
    for v in &all {
        let k = match cameras.iter().find(|(c, _)| *c == v.camera) {
            Some((_, k)) => k.clone(),
            None => {
                let (w, h) = image::image_dimensions(&v.color_path).map_err(|e| DatasetError::Format {
                    path: v.color_path.clone(),
                    line: None,
                    message: format!("not a readable image: {e}"),
                })?;
                let k = if calibration.is_file() && cfg!(feature = "hdf5") {
                    notes.found.push(format!("NP{}: intrinsics from {}", v.camera, calibration.display()));
                    read_rgb_intrinsics(&calibration, v.camera, w, h)?
                } else {
                    notes.found.push(format!(
                        "NP{}: intrinsics assume a 40 degree horizontal field of view at {w}x{h} ({})",
                        v.camera,
                        if calibration.is_file() {
                            "calibration.h5 needs --features hdf5"
                        } else {
                            "no calibration.h5"
                        }
                    ));
                    let f = 0.5 * w as f64 / 20f64.to_radians().tan();
                    Intrinsics::pinhole(w, h, f, f, (w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0)
                };
                cameras.push((v.camera, k.clone()));
                k
            }
        };
        let mut boxes = Vec::new();
        if v.mask_path.is_file() {
            let m = v.mask()?;
            match m.bbox() {
                Some(b) => {
                    let b = if (m.width, m.height) != (k.width, k.height) {
                        rescaled += 1;
                        let (sx, sy) = (k.width as f32 / m.width as f32, k.height as f32 / m.height as f32);
                        Box2::new(b.min_x * sx, b.min_y * sy, b.max_x * sx, b.max_y * sy)
                    } else {
                        b
                    };
                    boxes.push(GtBox { instance: 0, class, bbox: b, visible_fraction: None });
                }
                None => empty += 1,
            }
        } else {
            no_mask += 1;
        }
        boxes_per_frame.push(boxes);
        frames.push(Frame {
            name: v.name.clone(),
            intrinsics: k,
            world_from_camera: None,
            source: FrameSource::Files {
                color_path: v.color_path.clone(),
                depth_path: v.depth_path.clone(),
                depth_units_per_m: DEPTH_UNITS_PER_M,
                depth_encoding: Default::default(),
            },
        });
    }
    notes.found.push(format!("{object}: {} views; boxes from masks/*.pbm", frames.len()));
    if no_mask > 0 {
        notes.warnings.push(format!("{no_mask} views have no mask in {}: no box", dir.join("masks").display()));
    }
    if empty > 0 {
        notes.warnings.push(format!("{empty} views have an empty mask: no box"));
    }
    if rescaled > 0 {
        notes.warnings.push(format!("{rescaled} masks differ in size from their colour image: boxes scaled"));
    }
    let scene = Scene {
        name: object.to_string(),
        frames,
        classes,
        ground_truth: Some(GroundTruth { objects: Vec::new(), boxes_per_frame }),
        sparse: None,
        source_dir: Some(dir),
        poses_metric: true,
    };
    Ok((scene, notes))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A P4 mask of `w x h` with the object on pixels `i0..=i1` x `j0..=j1`.
    fn p4(w: u32, h: u32, (i0, j0, i1, j1): (u32, u32, u32, u32)) -> Vec<u8> {
        let mut v = format!("P4\n# made by a test\n{w} {h}\n").into_bytes();
        let rb = w.div_ceil(8) as usize;
        for j in 0..h {
            let mut row = vec![0u8; rb];
            for i in 0..w {
                if (i0..=i1).contains(&i) && (j0..=j1).contains(&j) {
                    row[(i / 8) as usize] |= 0x80 >> (i % 8);
                }
            }
            v.extend(row);
        }
        v
    }

    fn object(root: &Path, name: &str) -> PathBuf {
        let dir = root.join("BigBird").join(name);
        std::fs::create_dir_all(dir.join("masks")).unwrap();
        for c in [1, 2] {
            for a in [0, 3, 117] {
                image::RgbImage::from_pixel(32, 24, image::Rgb([200, 0, 0]))
                    .save(dir.join(format!("NP{c}_{a}.jpg")))
                    .unwrap();
                if (c, a) != (2, 117) {
                    let b = (a / 3 + c as u32, 2, a / 3 + c as u32 + 9, 20);
                    std::fs::write(dir.join(format!("masks/NP{c}_{a}_mask.pbm")), p4(32, 24, b)).unwrap();
                }
            }
        }
        dir
    }

    #[test]
    fn p1_and_p4_agree_and_give_the_box() {
        let tmp = tempfile::tempdir().unwrap();
        let a = tmp.path().join("a.pbm");
        std::fs::write(&a, p4(10, 3, (2, 1, 8, 2))).unwrap();
        let b = tmp.path().join("b.pbm");
        // The same bitmap, plain, with a comment and irregular spacing.
        std::fs::write(&b, "P1\n# c\n10 3\n0000000000\n0 0 1 1 1 1 1 1 1 0\n00111111\n10\n").unwrap();
        let (ma, mb) = (read_pbm(&a).unwrap(), read_pbm(&b).unwrap());
        assert_eq!(ma, mb);
        assert_eq!(ma.count(), 14);
        assert!(ma.get(2, 1) && ma.get(8, 2) && !ma.get(9, 2) && !ma.get(1, 1) && !ma.get(100, 0));
        assert_eq!(ma.bbox(), Some(Box2::new(2.0, 1.0, 9.0, 3.0)));
        std::fs::write(&a, p4(9, 2, (9, 9, 9, 9))).unwrap();
        assert_eq!(read_pbm(&a).unwrap().bbox(), None);
    }

    #[test]
    fn loads_an_object_with_boxes_from_masks() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = object(tmp.path(), "pringles_bbq");
        assert_eq!(object_names(tmp.path()).unwrap(), ["pringles_bbq"]);
        let v = views(&dir).unwrap();
        let names: Vec<&str> = v.iter().map(|v| v.name.as_str()).collect();
        assert_eq!(names, ["NP1_0", "NP1_3", "NP1_117", "NP2_0", "NP2_3", "NP2_117"]);
        assert_eq!(v[2].mask_path, dir.join("masks/NP1_117_mask.pbm"));
        assert_eq!(v[2].depth_path, dir.join("NP1_117.h5"));
        let (scene, notes) = load_object(tmp.path(), "pringles_bbq", &BigBirdOptions::default()).unwrap();
        assert_eq!(scene.frames.len(), 6);
        let gt = scene.ground_truth.as_ref().unwrap();
        // NP1_3: object on i = 2..=11, j = 2..=20.
        assert_eq!(gt.boxes_per_frame[1][0].bbox, Box2::new(2.0, 2.0, 12.0, 21.0));
        assert_eq!(gt.boxes_per_frame[4][0].bbox, Box2::new(3.0, 2.0, 13.0, 21.0));
        assert!(gt.boxes_per_frame[5].is_empty());
        assert_eq!(scene.classes.name(gt.boxes_per_frame[0][0].class), "pringles_bbq");
        assert_eq!(gt.boxes_per_frame[0][0].class, ClassSet::bigbird().id_of("pringles_bbq").unwrap());
        assert!(notes.warnings.iter().any(|w| w.contains("1 views have no mask")), "{notes:?}");
        assert!(notes.found.iter().any(|n| n.contains("40 degree")), "{notes:?}");
        let k = &scene.frames[0].intrinsics;
        assert!((k.fx - 16.0 / 20f64.to_radians().tan()).abs() < 1e-9 && k.cx == 15.5);
        let (scene, _) = load_object(tmp.path(), "pringles_bbq", &BigBirdOptions { max_frames: Some(2) }).unwrap();
        assert_eq!(scene.frames.len(), 2);
    }

    #[cfg(not(feature = "hdf5"))]
    #[test]
    fn depth_without_the_feature_says_how_to_get_it() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = object(tmp.path(), "red_bull");
        let v = &views(&dir).unwrap()[0];
        let e = v.depth().unwrap_err().to_string();
        assert!(e.contains("NP1_0.h5") && e.contains("--features hdf5"), "{e}");
    }

    #[test]
    fn malformed_masks_and_layouts_are_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("m.pbm");
        let cases: [(&[u8], &str); 7] = [
            (b"P4\n1000000000 1000000000\n\x00\x00", "P4 header says 1000000000x1000000000"),
            (b"P1\n1000000000 1000000000\n0 1", "P1 header says 1000000000x1000000000"),
            (b"P5\n2 2\n", "magic \"P5\""),
            (b"P4\n2\n", "header ends before the height"),
            (b"P4\n-2 2\n", "width \"-2\""),
            (b"P1\n2 2\n0 1 2 1", "P1 pixel '2'"),
            (b"P1\n3 2\n0 1 0 1   ", "4 of the 6 pixels"),
        ];
        for (bytes, what) in cases {
            std::fs::write(&p, bytes).unwrap();
            let e = read_pbm(&p).unwrap_err().to_string();
            assert!(e.contains("m.pbm") && e.contains(what), "{e}");
        }
        let e = load_object(tmp.path(), "nothing", &BigBirdOptions::default()).unwrap_err().to_string();
        assert!(e.contains("nothing") && e.contains("missing"), "{e}");
        std::fs::create_dir_all(tmp.path().join("empty_obj")).unwrap();
        let e = views(&tmp.path().join("empty_obj")).unwrap_err().to_string();
        assert!(e.contains("NP{1..5}"), "{e}");
        let e = object_names(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("object folders"), "{e}");
    }
}
