//! COLMAP sparse models, text format (COLMAP 3.8): `cameras.txt`, `images.txt`,
//! `points3D.txt`. Poses are `cam_from_world` with Hamilton quaternions; ids are neither
//! ordered nor contiguous; `#` starts a comment.

use crate::{DatasetError, read_text};
use countertop_core::{Distortion, Intrinsics, Pose};
use std::collections::BTreeMap;
use std::path::Path;

/// A camera of `cameras.txt`.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// The model's name (`PINHOLE`, `OPENCV`, ...).
    pub model: String,
    /// Intrinsics in countertop's convention (COLMAP's principal point is half a pixel off).
    pub intrinsics: Intrinsics,
}

/// An image of `images.txt`.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// `cam_from_world`, in the model's (unknown) scale.
    pub cam_from_world: Pose,
    /// The camera's id.
    pub camera_id: i64,
    /// The image file name.
    pub name: String,
    /// 2D points: pixel (COLMAP's convention, which is countertop's) and 3D point id (-1 none).
    pub points2d: Vec<([f64; 2], i64)>,
}

/// A point of `points3D.txt`.
#[derive(Debug, Clone, PartialEq)]
pub struct Point3d {
    /// Position in the model's frame.
    pub xyz: [f64; 3],
    /// Colour.
    pub rgb: [u8; 3],
}

/// A sparse model.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Model {
    /// Cameras by id.
    pub cameras: BTreeMap<i64, Camera>,
    /// Images by id.
    pub images: BTreeMap<i64, Image>,
    /// Points by id.
    pub points: BTreeMap<i64, Point3d>,
}

fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines().enumerate().map(|(i, l)| (i + 1, l.trim())).filter(|(_, l)| !l.starts_with('#'))
}

fn parse<T: std::str::FromStr>(path: &Path, line: usize, field: &str, s: Option<&str>) -> Result<T, DatasetError> {
    let s = s.ok_or_else(|| DatasetError::format(path, Some(line), format!("missing field {field}")))?;
    s.parse().map_err(|_| DatasetError::format(path, Some(line), format!("field {field}: {s:?} is not a valid number")))
}

/// The number of parameters of each COLMAP camera model, and the model's name.
pub fn model_params(model: &str) -> Option<usize> {
    Some(match model {
        "SIMPLE_PINHOLE" => 3,
        "PINHOLE" => 4,
        "SIMPLE_RADIAL" => 4,
        "RADIAL" => 5,
        "OPENCV" => 8,
        "OPENCV_FISHEYE" => 8,
        "FULL_OPENCV" => 12,
        "FOV" => 5,
        "SIMPLE_RADIAL_FISHEYE" => 4,
        "RADIAL_FISHEYE" => 5,
        "THIN_PRISM_FISHEYE" => 12,
        _ => return None,
    })
}

/// The camera models whose distortion countertop applies (projection distorts, back-projection
/// undistorts); a model file with any other is refused.
pub const APPLIED_MODELS: [&str; 5] = ["SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV"];

/// An error for camera `id` of a model countertop does not apply, naming it: taking a fisheye
/// or FULL_OPENCV camera as a pinhole would put every projected box and back-projected point
/// in the wrong place, silently.
fn unapplied(path: &Path, line: Option<usize>, id: i64, model: &str) -> DatasetError {
    DatasetError::format(
        path,
        line,
        format!(
            "camera {id}: model {model} is not applied by countertop (it applies {}); undistort the images first \
             (`colmap image_undistorter` writes them with a PINHOLE model) and use that model",
            APPLIED_MODELS.join(", ")
        ),
    )
}

fn intrinsics(model: &str, w: u32, h: u32, p: &[f64]) -> Intrinsics {
    // COLMAP puts pixel centres at +0.5; countertop's intrinsics keep OpenCV's convention.
    let k = |fx: f64, fy: f64, cx: f64, cy: f64, d: Distortion| Intrinsics {
        width: w,
        height: h,
        fx,
        fy,
        cx: cx - 0.5,
        cy: cy - 0.5,
        distortion: d,
    };
    match model {
        "SIMPLE_PINHOLE" => k(p[0], p[0], p[1], p[2], Distortion::None),
        "PINHOLE" => k(p[0], p[1], p[2], p[3], Distortion::None),
        "SIMPLE_RADIAL" => k(p[0], p[0], p[1], p[2], Distortion::Radial { k1: p[3], k2: 0.0 }),
        "RADIAL" => k(p[0], p[0], p[1], p[2], Distortion::Radial { k1: p[3], k2: p[4] }),
        "OPENCV" => {
            k(p[0], p[1], p[2], p[3], Distortion::BrownConrady { k1: p[4], k2: p[5], p1: p[6], p2: p[7], k3: 0.0 })
        }
        "SIMPLE_RADIAL_FISHEYE" | "RADIAL_FISHEYE" | "FOV" => {
            k(p[0], p[0], p[1], p[2], Distortion::Other { name: model.into(), params: p[3..].to_vec() })
        }
        _ => k(p[0], p[1], p[2], p[3], Distortion::Other { name: model.into(), params: p[4..].to_vec() }),
    }
}

/// Read `cameras.txt`.
pub fn read_cameras(path: &Path) -> Result<BTreeMap<i64, Camera>, DatasetError> {
    let text = read_text(path)?;
    let mut out = BTreeMap::new();
    for (n, line) in data_lines(&text).filter(|(_, l)| !l.is_empty()) {
        let mut f = line.split_whitespace();
        let id: i64 = parse(path, n, "CAMERA_ID", f.next())?;
        let model = f.next().ok_or_else(|| DatasetError::format(path, Some(n), "missing field MODEL"))?.to_string();
        let w: u32 = parse(path, n, "WIDTH", f.next())?;
        let h: u32 = parse(path, n, "HEIGHT", f.next())?;
        let params: Vec<f64> = f.map(|s| parse(path, n, "PARAMS", Some(s))).collect::<Result<_, _>>()?;
        let Some(np) = model_params(&model) else {
            return Err(DatasetError::format(path, Some(n), format!("unknown camera model {model:?}")));
        };
        if params.len() != np {
            return Err(DatasetError::format(
                path,
                Some(n),
                format!("camera model {model} takes {np} parameters, found {}", params.len()),
            ));
        }
        if !APPLIED_MODELS.contains(&model.as_str()) {
            return Err(unapplied(path, Some(n), id, &model));
        }
        let k = intrinsics(&model, w, h, &params);
        k.validate().map_err(|e| DatasetError::format(path, Some(n), format!("camera {id}: {e}")))?;
        if out.insert(id, Camera { intrinsics: k, model }).is_some() {
            return Err(DatasetError::format(path, Some(n), format!("camera {id} is listed twice")));
        }
    }
    Ok(out)
}

/// Read `images.txt` (two lines per image; the second may be empty).
pub fn read_images(path: &Path) -> Result<BTreeMap<i64, Image>, DatasetError> {
    let text = read_text(path)?;
    let mut out = BTreeMap::new();
    let mut lines = data_lines(&text);
    while let Some((n, line)) = lines.next() {
        if line.is_empty() {
            continue;
        }
        let mut f = line.split_whitespace();
        let id: i64 = parse(path, n, "IMAGE_ID", f.next())?;
        let mut v = [0.0f64; 7];
        for (k, name) in ["QW", "QX", "QY", "QZ", "TX", "TY", "TZ"].iter().enumerate() {
            v[k] = parse(path, n, name, f.next())?;
        }
        let camera_id: i64 = parse(path, n, "CAMERA_ID", f.next())?;
        let name = f.next().ok_or_else(|| DatasetError::format(path, Some(n), "missing field NAME"))?.to_string();
        let cam_from_world = Pose::try_from_quaternion_translation([v[0], v[1], v[2], v[3]], [v[4], v[5], v[6]])
            .map_err(|e| DatasetError::format(path, Some(n), format!("image {id} ({name}): {e}")))?;
        let (n2, pts_line) = lines.next().unwrap_or((n + 1, ""));
        let vals: Vec<&str> = pts_line.split_whitespace().collect();
        if !vals.len().is_multiple_of(3) {
            return Err(DatasetError::format(path, Some(n2), "POINTS2D must come in triples X Y POINT3D_ID"));
        }
        let mut points2d = Vec::with_capacity(vals.len() / 3);
        for t in vals.chunks(3) {
            let x: f64 = parse(path, n2, "X", Some(t[0]))?;
            let y: f64 = parse(path, n2, "Y", Some(t[1]))?;
            let pid: i64 = parse(path, n2, "POINT3D_ID", Some(t[2]))?;
            check_point2d(id, points2d.len(), [x, y]).map_err(|m| DatasetError::format(path, Some(n2), m))?;
            points2d.push(([x, y], pid));
        }
        if out.insert(id, Image { cam_from_world, camera_id, name, points2d }).is_some() {
            return Err(DatasetError::format(path, Some(n), format!("image id {id} is listed twice")));
        }
    }
    Ok(out)
}

/// Read `points3D.txt`.
pub fn read_points(path: &Path) -> Result<BTreeMap<i64, Point3d>, DatasetError> {
    let text = read_text(path)?;
    let mut out = BTreeMap::new();
    for (n, line) in data_lines(&text).filter(|(_, l)| !l.is_empty()) {
        let mut f = line.split_whitespace();
        let id: i64 = parse(path, n, "POINT3D_ID", f.next())?;
        let x: f64 = parse(path, n, "X", f.next())?;
        let y: f64 = parse(path, n, "Y", f.next())?;
        let z: f64 = parse(path, n, "Z", f.next())?;
        let r: u8 = parse(path, n, "R", f.next())?;
        let g: u8 = parse(path, n, "G", f.next())?;
        let b: u8 = parse(path, n, "B", f.next())?;
        let _error: f64 = parse(path, n, "ERROR", f.next())?;
        // TRACK[] as (IMAGE_ID, POINT2D_IDX) pairs.
        let track: Vec<&str> = f.collect();
        if track.len() % 2 != 0 {
            return Err(DatasetError::format(
                path,
                Some(n),
                format!("point {id}: TRACK[] has {} values, expected IMAGE_ID POINT2D_IDX pairs", track.len()),
            ));
        }
        for (k, v) in track.iter().enumerate() {
            let _: i64 = parse(path, n, if k % 2 == 0 { "TRACK IMAGE_ID" } else { "TRACK POINT2D_IDX" }, Some(*v))?;
        }
        let xyz = [x, y, z];
        check_point(id, xyz).map_err(|m| DatasetError::format(path, Some(n), m))?;
        if out.insert(id, Point3d { xyz, rgb: [r, g, b] }).is_some() {
            return Err(DatasetError::format(path, Some(n), format!("point id {id} is listed twice")));
        }
    }
    Ok(out)
}

/// A keypoint's pixel position: finite (found by the fuzz target of `images.txt`: a NaN was
/// read into the model without a word).
fn check_point2d(image: i64, k: usize, xy: [f64; 2]) -> Result<(), String> {
    if xy.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(format!("image {image}: 2D point {k} at ({:?}, {:?}) is not a finite pixel position", xy[0], xy[1]))
    }
}

/// A sparse point's position: finite, and within 1e6 of the origin like a camera's
/// translation (a NaN point used to pass and make the depth-scale estimate say no sparse
/// point falls on valid depth).
fn check_point(id: i64, xyz: [f64; 3]) -> Result<(), String> {
    if xyz.iter().all(|v| v.is_finite() && v.abs() <= 1e6) {
        Ok(())
    } else {
        Err(format!(
            "point {id}: position ({:?} {:?} {:?}): expected finite coordinates of at most 1e6 in magnitude",
            xyz[0], xyz[1], xyz[2]
        ))
    }
}

/// Read a text model from its folder (e.g. `sparse/0`).
pub fn read_text_model(dir: &Path) -> Result<Model, DatasetError> {
    for f in ["cameras.txt", "images.txt", "points3D.txt"] {
        if !dir.join(f).is_file() {
            return Err(DatasetError::Missing { path: dir.join(f), what: "a COLMAP text model file".into() });
        }
    }
    let model = Model {
        cameras: read_cameras(&dir.join("cameras.txt"))?,
        images: read_images(&dir.join("images.txt"))?,
        points: read_points(&dir.join("points3D.txt"))?,
    };
    check_model(&model, &dir.join("images.txt"), "cameras.txt")?;
    Ok(model)
}

/// What both formats must hold across files: every image's camera exists, and no image name
/// is listed twice (a second entry would silently replace the first frame's pose).
fn check_model(model: &Model, images_path: &Path, cameras_file: &str) -> Result<(), DatasetError> {
    let mut by_name: BTreeMap<&str, i64> = BTreeMap::new();
    for (id, im) in &model.images {
        if !model.cameras.contains_key(&im.camera_id) {
            return Err(DatasetError::format(
                images_path,
                None,
                format!(
                    "image {id} ({}) refers to camera {}, which {cameras_file} does not have",
                    im.name, im.camera_id
                ),
            ));
        }
        if let Some(first) = by_name.insert(&im.name, *id) {
            return Err(DatasetError::format(
                images_path,
                None,
                format!(
                    "images {first} and {id} have the same name {:?}: each image file may be registered once",
                    im.name
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, cams: &str, imgs: &str, pts: &str) {
        std::fs::write(dir.join("cameras.txt"), cams).unwrap();
        std::fs::write(dir.join("images.txt"), imgs).unwrap();
        std::fs::write(dir.join("points3D.txt"), pts).unwrap();
    }

    #[test]
    fn reads_a_small_model_with_unordered_ids() {
        let d = tempfile::tempdir().unwrap();
        write(
            d.path(),
            "# c\n7 PINHOLE 640 480 500 510 320 240\n3 SIMPLE_RADIAL 100 50 80 50 25 0.01\n",
            "# i\n12 1 0 0 0 0.1 0.2 0.3 7 a.png\n10.5 20.5 4 1 2 -1\n5 1 0 0 0 0 0 0 3 b.png\n\n",
            "4 1.0 2.0 3.0 255 0 10 0.5 12 0\n",
        );
        let m = read_text_model(d.path()).unwrap();
        assert_eq!(m.cameras[&7].intrinsics.cx, 319.5);
        assert_eq!(m.cameras[&3].intrinsics.distortion, Distortion::Radial { k1: 0.01, k2: 0.0 });
        assert_eq!(m.images[&12].points2d, vec![([10.5, 20.5], 4), ([1.0, 2.0], -1)]);
        assert!(m.images[&5].points2d.is_empty());
        assert_eq!(m.points[&4].rgb, [255, 0, 10]);
    }

    #[test]
    fn malformed_models_name_file_line_and_problem() {
        let d = tempfile::tempdir().unwrap();
        let ok_c = "1 PINHOLE 640 480 500 500 320 240\n";
        let ok_i = "1 1 0 0 0 0 0 0 1 a.png\n\n";
        let ok_p = "1 0 0 0 1 2 3 0.1\n";
        let cases = [
            ("1 PINHOLE 640 480 500 500 320\n", ok_i, ok_p, "cameras.txt", "takes 4 parameters"),
            ("1 WEIRD 640 480 1\n", ok_i, ok_p, "cameras.txt", "unknown camera model"),
            (ok_c, "1 1 0 0 0 0 0 0 2 a.png\n\n", ok_p, "images.txt", "camera 2"),
            (ok_c, "1 1 0 0 0 0 0 x 1 a.png\n\n", ok_p, "line 1", "TZ"),
            (ok_c, "1 1 0 0 0 0 0 0 1 a.png\n1.0 2.0\n", ok_p, "line 2", "triples"),
            (ok_c, "1 0 0 0 0 0 0 0 1 a.png\n\n", ok_p, "images.txt", "has norm 0.0"),
            (ok_c, ok_i, "1 0 0\n", "points3D.txt", "missing field Z"),
            (ok_c, ok_i, "1 0 0 0 300 2 3 0.1\n", "points3D.txt", "field R"),
            // Models countertop does not apply are refused, named, never taken as pinholes.
            ("1 FULL_OPENCV 640 480 500 500 320 240 0.1 0.01 0 0 0 0 0 0\n", ok_i, ok_p, "line 1", "FULL_OPENCV"),
            ("1 OPENCV_FISHEYE 640 480 500 500 320 240 0.1 0.01 0 0\n", ok_i, ok_p, "image_undistorter", "FISHEYE"),
            ("1 FOV 640 480 500 500 320 240 0.9\n", ok_i, ok_p, "cameras.txt", "model FOV is not applied"),
            ("1 THIN_PRISM_FISHEYE 640 480 500 500 320 240 0 0 0 0 0 0 0 0\n", ok_i, ok_p, "camera 1", "THIN_PRISM"),
        ];
        for (c, i, p, file, msg) in cases {
            write(d.path(), c, i, p);
            let e = read_text_model(d.path()).unwrap_err().to_string();
            assert!(e.contains(file) && e.contains(msg), "{e}");
        }
        std::fs::remove_file(d.path().join("points3D.txt")).unwrap();
        assert!(read_text_model(d.path()).unwrap_err().to_string().contains("missing"));
    }
}

/// Little-endian reader over a whole file that names the file and the field on failure and
/// never sizes an allocation by a count it has not yet verified against the bytes left.
struct Bin<'a> {
    path: &'a Path,
    data: &'a [u8],
    pos: usize,
}

impl<'a> Bin<'a> {
    fn take(&mut self, n: usize, field: &str) -> Result<&'a [u8], DatasetError> {
        if self.data.len() - self.pos < n {
            return Err(DatasetError::format(
                self.path,
                None,
                format!(
                    "truncated at byte {} reading {field}: {n} bytes needed, {} left",
                    self.pos,
                    self.data.len() - self.pos
                ),
            ));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    fn u64(&mut self, f: &str) -> Result<u64, DatasetError> {
        Ok(u64::from_le_bytes(self.take(8, f)?.try_into().unwrap_or([0; 8])))
    }
    fn i64(&mut self, f: &str) -> Result<i64, DatasetError> {
        Ok(i64::from_le_bytes(self.take(8, f)?.try_into().unwrap_or([0; 8])))
    }
    fn i32(&mut self, f: &str) -> Result<i32, DatasetError> {
        Ok(i32::from_le_bytes(self.take(4, f)?.try_into().unwrap_or([0; 4])))
    }
    fn f64(&mut self, f: &str) -> Result<f64, DatasetError> {
        Ok(f64::from_le_bytes(self.take(8, f)?.try_into().unwrap_or([0; 8])))
    }
    fn u8(&mut self, f: &str) -> Result<u8, DatasetError> {
        Ok(self.take(1, f)?[0])
    }
    /// A count of records of at least `min_record` bytes each, checked against what is left.
    fn count(&mut self, f: &str, min_record: usize) -> Result<usize, DatasetError> {
        let n = self.u64(f)?;
        let left = (self.data.len() - self.pos) as u64;
        if n.saturating_mul(min_record as u64) > left {
            return Err(DatasetError::format(
                self.path,
                None,
                format!("{f} = {n}, but only {left} bytes follow (at least {min_record} per record)"),
            ));
        }
        Ok(n as usize)
    }
    fn done(&self) -> Result<(), DatasetError> {
        if self.pos != self.data.len() {
            return Err(DatasetError::format(
                self.path,
                None,
                format!("{} bytes left over after the last record", self.data.len() - self.pos),
            ));
        }
        Ok(())
    }
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, DatasetError> {
    countertop_core::deps::note(path);
    std::fs::read(path).map_err(|e| DatasetError::Io { path: path.to_owned(), message: e.to_string() })
}

/// COLMAP's camera model ids.
pub const MODEL_NAMES: [&str; 11] = [
    "SIMPLE_PINHOLE",
    "PINHOLE",
    "SIMPLE_RADIAL",
    "RADIAL",
    "OPENCV",
    "OPENCV_FISHEYE",
    "FULL_OPENCV",
    "FOV",
    "SIMPLE_RADIAL_FISHEYE",
    "RADIAL_FISHEYE",
    "THIN_PRISM_FISHEYE",
];

/// Read `cameras.bin`.
pub fn read_cameras_bin(path: &Path) -> Result<BTreeMap<i64, Camera>, DatasetError> {
    let data = read_bytes(path)?;
    let mut b = Bin { path, data: &data, pos: 0 };
    let n = b.count("number of cameras", 24)?;
    let mut out = BTreeMap::new();
    for _ in 0..n {
        let id = b.i32("camera_id")? as i64;
        let model_id = b.i32("model_id")?;
        let model = MODEL_NAMES
            .get(model_id as usize)
            .ok_or_else(|| DatasetError::format(path, None, format!("camera {id}: unknown model id {model_id}")))?;
        let w = b.u64("width")?;
        let h = b.u64("height")?;
        let np = model_params(model).unwrap_or(0);
        let params: Vec<f64> = (0..np).map(|_| b.f64("params")).collect::<Result<_, _>>()?;
        if w == 0 || h == 0 || w > u32::MAX as u64 || h > u32::MAX as u64 {
            return Err(DatasetError::format(path, None, format!("camera {id}: size {w}x{h} is not plausible")));
        }
        if !APPLIED_MODELS.contains(model) {
            return Err(unapplied(path, None, id, model));
        }
        let k = intrinsics(model, w as u32, h as u32, &params);
        k.validate().map_err(|e| DatasetError::format(path, None, format!("camera {id}: {e}")))?;
        if out.insert(id, Camera { intrinsics: k, model: model.to_string() }).is_some() {
            return Err(DatasetError::format(path, None, format!("camera {id} is listed twice")));
        }
    }
    b.done()?;
    Ok(out)
}

/// Read `images.bin`.
pub fn read_images_bin(path: &Path) -> Result<BTreeMap<i64, Image>, DatasetError> {
    let data = read_bytes(path)?;
    let mut b = Bin { path, data: &data, pos: 0 };
    let n = b.count("number of images", 73)?;
    let mut out = BTreeMap::new();
    for _ in 0..n {
        let id = b.i32("image_id")? as i64;
        let mut v = [0f64; 7];
        for (k, f) in ["qw", "qx", "qy", "qz", "tx", "ty", "tz"].iter().enumerate() {
            v[k] = b.f64(f)?;
        }
        let camera_id = b.i32("camera_id")? as i64;
        let mut name = Vec::new();
        loop {
            let c = b.u8("name")?;
            if c == 0 {
                break;
            }
            name.push(c);
        }
        let name = String::from_utf8(name)
            .map_err(|_| DatasetError::format(path, None, format!("image {id}: name is not UTF-8")))?;
        let n2d = b.count(&format!("image {id} ({name}): number of 2D points"), 24)?;
        let mut points2d = Vec::with_capacity(n2d);
        for _ in 0..n2d {
            let x = b.f64("x")?;
            let y = b.f64("y")?;
            let pid = b.i64("point3d_id")?;
            check_point2d(id, points2d.len(), [x, y]).map_err(|m| DatasetError::format(path, None, m))?;
            points2d.push(([x, y], pid));
        }
        let cam_from_world = Pose::try_from_quaternion_translation([v[0], v[1], v[2], v[3]], [v[4], v[5], v[6]])
            .map_err(|e| DatasetError::format(path, None, format!("image {id} ({name}): {e}")))?;
        if out.insert(id, Image { cam_from_world, camera_id, name, points2d }).is_some() {
            return Err(DatasetError::format(path, None, format!("image id {id} is listed twice")));
        }
    }
    b.done()?;
    Ok(out)
}

/// Read `points3D.bin`.
pub fn read_points_bin(path: &Path) -> Result<BTreeMap<i64, Point3d>, DatasetError> {
    let data = read_bytes(path)?;
    let mut b = Bin { path, data: &data, pos: 0 };
    let n = b.count("number of points", 43)?;
    let mut out = BTreeMap::new();
    for _ in 0..n {
        let id = b.u64("point3d_id")? as i64;
        let xyz = [b.f64("x")?, b.f64("y")?, b.f64("z")?];
        let rgb = [b.u8("r")?, b.u8("g")?, b.u8("b")?];
        let _error = b.f64("error")?;
        let track = b.count(&format!("point {id}: track length"), 8)?;
        b.take(track * 8, "track")?;
        check_point(id, xyz).map_err(|m| DatasetError::format(path, None, m))?;
        if out.insert(id, Point3d { xyz, rgb }).is_some() {
            return Err(DatasetError::format(path, None, format!("point id {id} is listed twice")));
        }
    }
    b.done()?;
    Ok(out)
}

/// Read a model from its folder in whichever format is there (binary preferred, as COLMAP
/// writes it by default), and say which.
pub fn read_model(dir: &Path) -> Result<(Model, &'static str), DatasetError> {
    if dir.join("cameras.bin").is_file() {
        let model = Model {
            cameras: read_cameras_bin(&dir.join("cameras.bin"))?,
            images: read_images_bin(&dir.join("images.bin"))?,
            points: read_points_bin(&dir.join("points3D.bin"))?,
        };
        check_model(&model, &dir.join("images.bin"), "cameras.bin")?;
        return Ok((model, "binary"));
    }
    Ok((read_text_model(dir)?, "text"))
}

#[cfg(test)]
mod bin_tests {
    use super::*;

    fn cameras_bin(n_claimed: u64) -> Vec<u8> {
        let mut v = n_claimed.to_le_bytes().to_vec();
        v.extend(1i32.to_le_bytes());
        v.extend(1i32.to_le_bytes()); // PINHOLE
        v.extend(640u64.to_le_bytes());
        v.extend(480u64.to_le_bytes());
        for p in [500.0f64, 510.0, 320.0, 240.0] {
            v.extend(p.to_le_bytes());
        }
        v
    }

    fn images_bin() -> Vec<u8> {
        let mut v = 1u64.to_le_bytes().to_vec();
        v.extend(3i32.to_le_bytes());
        for x in [1.0f64, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0] {
            v.extend(x.to_le_bytes());
        }
        v.extend(1i32.to_le_bytes());
        v.extend(b"rgb_1.png\0");
        v.extend(1u64.to_le_bytes());
        v.extend(10.5f64.to_le_bytes());
        v.extend(20.5f64.to_le_bytes());
        v.extend(7i64.to_le_bytes());
        v
    }

    fn points_bin() -> Vec<u8> {
        let mut v = 1u64.to_le_bytes().to_vec();
        v.extend(7u64.to_le_bytes());
        for x in [1.0f64, 2.0, 3.0] {
            v.extend(x.to_le_bytes());
        }
        v.extend([10u8, 20, 30]);
        v.extend(0.5f64.to_le_bytes());
        v.extend(1u64.to_le_bytes());
        v.extend(3i32.to_le_bytes());
        v.extend(0i32.to_le_bytes());
        v
    }

    #[test]
    fn reads_binary_models_and_refuses_broken_ones() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("cameras.bin"), cameras_bin(1)).unwrap();
        std::fs::write(d.path().join("images.bin"), images_bin()).unwrap();
        std::fs::write(d.path().join("points3D.bin"), points_bin()).unwrap();
        let (m, format) = read_model(d.path()).unwrap();
        assert_eq!(format, "binary");
        assert_eq!(m.cameras[&1].intrinsics.fy, 510.0);
        assert_eq!(m.images[&3].name, "rgb_1.png");
        assert_eq!(m.images[&3].points2d, vec![([10.5, 20.5], 7)]);
        assert_eq!(m.points[&7].rgb, [10, 20, 30]);

        // A header claiming billions of cameras is refused before any allocation.
        std::fs::write(d.path().join("cameras.bin"), cameras_bin(4_000_000_000)).unwrap();
        let e = read_model(d.path()).unwrap_err().to_string();
        assert!(e.contains("cameras.bin") && e.contains("4000000000"), "{e}");
        // Truncated files name the field.
        let mut c = cameras_bin(1);
        c.truncate(c.len() - 4);
        std::fs::write(d.path().join("cameras.bin"), c).unwrap();
        let e = read_model(d.path()).unwrap_err().to_string();
        assert!(e.contains("number of cameras") || e.contains("params"), "{e}");
        std::fs::write(d.path().join("cameras.bin"), cameras_bin(1)).unwrap();
        let mut i = images_bin();
        i.truncate(60);
        std::fs::write(d.path().join("images.bin"), i).unwrap();
        let e = read_model(d.path()).unwrap_err().to_string();
        assert!(e.contains("images.bin"), "{e}");
        let mut p = points_bin();
        p.push(0);
        std::fs::write(d.path().join("images.bin"), images_bin()).unwrap();
        std::fs::write(d.path().join("points3D.bin"), p).unwrap();
        let e = read_model(d.path()).unwrap_err().to_string();
        assert!(e.contains("left over"), "{e}");
    }
}
