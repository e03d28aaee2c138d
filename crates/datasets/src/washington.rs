//! Washington RGB-D Scenes v2:
//!
//! ```text
//! rgbd-scenes-v2/imgs/scene_XX/NNNNN-color.png, NNNNN-depth.png   640x480, from 00000, depth mm
//! rgbd-scenes-v2/pc/XX.ply     fused cloud: x y z diffuse_red diffuse_green diffuse_blue
//! rgbd-scenes-v2/pc/XX.label   the point count, then one label per point
//! rgbd-scenes-v2/pc/XX.pose    one line per frame: qw qx qy qz tx ty tz (camera to world)
//! ```
//!
//! v2 ships no 2D boxes: the labelled points are the 3D segments, each label's points split
//! into instances by connectivity (two bowls are two objects), and boxes are made by
//! projecting them (`countertop_pipeline::annotate`). Labels: bowl 1, cap 2, cereal_box 3,
//! coffee_mug 4, coffee_table 5, office_chair 6, soda_can 7, sofa 8, table 9, background 10.
//!
//! Washington RGB-D Scenes v1 ships 2D boxes: `rgbd-scenes/<scene>/<scene>_<seq>.mat`, variable
//! `bboxes`, a cell per frame of structs (`category`, `instance`, `top`, `bottom`, `left`,
//! `right`, 1-based pixels); [`read_v1_boxes`] reads them.

use crate::mat::{self, MatArray, MatScalar};
use crate::{DatasetError, ply, read_text};
use countertop_core::{
    Box2, ClassSet, Frame, FrameSource, GroundTruth, GtBox, GtObject, Intrinsics, ObjectClass, Pose, Scene,
};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// The evaluated categories and their labels.
pub const CATEGORIES: [(&str, u32); 5] =
    [("bowl", 1), ("cap", 2), ("cereal_box", 3), ("coffee_mug", 4), ("soda_can", 7)];

/// The `rgbd-scenes-v2` folder under `path` (or `path` itself).
pub fn root(path: &Path) -> PathBuf {
    if path.join("rgbd-scenes-v2").is_dir() { path.join("rgbd-scenes-v2") } else { path.to_path_buf() }
}

/// Scene folder names (`scene_01`, ...), sorted.
pub fn scene_names(path: &Path) -> Result<Vec<String>, DatasetError> {
    let imgs = root(path).join("imgs");
    countertop_core::deps::note(&imgs);
    let rd = std::fs::read_dir(&imgs).map_err(|e| DatasetError::Io { path: imgs.clone(), message: e.to_string() })?;
    let mut names: Vec<String> = rd
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("scene_"))
        .collect();
    names.sort();
    Ok(names)
}

/// Points of one label split into connected pieces (2 cm links, on a voxel grid).
fn instances(points: &[[f32; 3]]) -> Vec<Vec<[f32; 3]>> {
    let cell = 0.02f32;
    let key = |p: &[f32; 3]| p.map(|v| (v / cell).floor() as i32);
    let mut cells: HashMap<[i32; 3], Vec<usize>> = HashMap::new();
    for (i, p) in points.iter().enumerate() {
        cells.entry(key(p)).or_default().push(i);
    }
    let mut keys: Vec<[i32; 3]> = cells.keys().copied().collect();
    keys.sort_unstable();
    let mut seen: HashMap<[i32; 3], bool> = keys.iter().map(|k| (*k, false)).collect();
    let mut out = Vec::new();
    for start in keys {
        if seen[&start] {
            continue;
        }
        seen.insert(start, true);
        let mut stack = vec![start];
        let mut comp = Vec::new();
        while let Some(c) = stack.pop() {
            comp.extend(cells[&c].iter().map(|&i| points[i]));
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let nb = [c[0] + dx, c[1] + dy, c[2] + dz];
                        if let Some(s) = seen.get_mut(&nb)
                            && !*s
                        {
                            *s = true;
                            stack.push(nb);
                        }
                    }
                }
            }
        }
        out.push(comp);
    }
    out
}

/// Load one scene (`scene_01`), with the dataset's poses on the frames and the labelled
/// points as ground-truth objects (boxes are left to be projected).
pub fn load_scene(path: &Path, name: &str, max_frames: Option<usize>) -> Result<Scene, DatasetError> {
    let root = root(path);
    let dir = root.join("imgs").join(name);
    let number = name.trim_start_matches("scene_");
    let pose_path = root.join("pc").join(format!("{number}.pose"));
    let text = read_text(&pose_path)?;
    let mut poses = Vec::new();
    for (n, l) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let v: Vec<f64> =
            l.split_whitespace().map(|x| x.parse::<f64>()).collect::<Result<_, _>>().map_err(|_| {
                DatasetError::format(&pose_path, Some(n + 1), "expected `qw qx qy qz tx ty tz` numbers")
            })?;
        if v.len() != 7 {
            return Err(DatasetError::format(
                &pose_path,
                Some(n + 1),
                format!("{} values, expected 7 (qw qx qy qz tx ty tz)", v.len()),
            ));
        }
        poses.push(
            Pose::try_from_quaternion_translation([v[0], v[1], v[2], v[3]], [v[4], v[5], v[6]])
                .map_err(|e| DatasetError::format(&pose_path, Some(n + 1), e))?,
        );
    }
    let k = Intrinsics::pinhole(640, 480, 525.0, 525.0, 319.5, 239.5);
    let mut frames = Vec::new();
    for (i, pose) in poses.iter().enumerate() {
        if max_frames.is_some_and(|m| frames.len() >= m) {
            break;
        }
        let color_path = dir.join(format!("{i:05}-color.png"));
        let depth_path = dir.join(format!("{i:05}-depth.png"));
        if !color_path.is_file() || !depth_path.is_file() {
            return Err(DatasetError::Missing {
                path: color_path,
                what: format!("frame {i} of {} in {} (colour and depth)", poses.len(), pose_path.display()),
            });
        }
        frames.push(Frame {
            name: format!("{i:05}"),
            intrinsics: k.clone(),
            world_from_camera: Some(*pose),
            source: FrameSource::Files {
                color_path,
                depth_path,
                depth_units_per_m: 1000.0,
                depth_encoding: Default::default(),
            },
        });
    }
    // The labelled cloud: objects of the five categories, split into instances.
    let cloud = ply::read(&root.join("pc").join(format!("{number}.ply")))?;
    let label_path = root.join("pc").join(format!("{number}.label"));
    let text = read_text(&label_path)?;
    let mut it = text.split_whitespace();
    let n: usize = it
        .next()
        .and_then(|x| x.parse().ok())
        .ok_or_else(|| DatasetError::format(&label_path, Some(1), "expected the point count"))?;
    if n != cloud.positions.len() {
        return Err(DatasetError::format(
            &label_path,
            Some(1),
            format!("{n} labels for a cloud of {} points", cloud.positions.len()),
        ));
    }
    let labels: Vec<u32> = it
        .map(|x| x.parse::<u32>())
        .collect::<Result<_, _>>()
        .map_err(|_| DatasetError::format(&label_path, None, "a label is not an integer"))?;
    if labels.len() != n {
        return Err(DatasetError::format(&label_path, None, format!("{} labels after a count of {n}", labels.len())));
    }
    let mut classes = ClassSet::default();
    let mut by_label: BTreeMap<u32, Vec<[f32; 3]>> = BTreeMap::new();
    for (p, l) in cloud.positions.iter().zip(&labels) {
        by_label.entry(*l).or_default().push(*p);
    }
    let mut objects = Vec::new();
    for (cat, label) in CATEGORIES {
        let id = classes.add(ObjectClass { name: cat.to_string(), evaluated: true, transparent: false });
        for inst in instances(by_label.get(&label).map_or(&[][..], |v| v.as_slice())) {
            if inst.len() >= 30 {
                objects.push(GtObject { instance: objects.len() as u32, class: id, segment_in_world_m: inst });
            }
        }
    }
    let boxes_per_frame = vec![Vec::new(); frames.len()];
    Ok(Scene {
        name: name.to_string(),
        frames,
        classes,
        ground_truth: Some(GroundTruth { objects, boxes_per_frame }),
        sparse: None,
        source_dir: Some(dir),
        poses_metric: true,
    })
}

/// The `rgbd-scenes` folder (v1) under `path` (or `path` itself).
pub fn v1_root(path: &Path) -> PathBuf {
    if path.join("rgbd-scenes").is_dir() { path.join("rgbd-scenes") } else { path.to_path_buf() }
}

/// The v1 sequences under `path`: `<scene>/<scene>_<seq>/` folders holding `<scene>_<seq>_1.png`,
/// named `<scene>_<seq>` (`desk_1`, `kitchen_small_1`, ...), sorted.
pub fn v1_sequence_names(path: &Path) -> Result<Vec<String>, DatasetError> {
    let root = v1_root(path);
    let rd = std::fs::read_dir(&root).map_err(|e| DatasetError::Io { path: root.clone(), message: e.to_string() })?;
    let mut names = Vec::new();
    for scene in rd.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.is_dir()) {
        let Ok(seqs) = std::fs::read_dir(&scene) else { continue };
        for seq in seqs.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.is_dir()) {
            let Some(name) = seq.file_name().and_then(|n| n.to_str()).map(str::to_string) else { continue };
            if seq.join(format!("{name}_1.png")).is_file() {
                names.push(name);
            }
        }
    }
    names.sort();
    if names.is_empty() {
        return Err(DatasetError::Missing {
            path: root,
            what:
                "Washington RGB-D Scenes v1 sequences: <scene>/<scene>_<seq>/<scene>_<seq>_<i>.png with _<i>_depth.png"
                    .into(),
        });
    }
    Ok(names)
}

/// The v1 camera (FORMATS.md): focal length 570.3 px, centre (319.5, 239.5), 640x480.
pub fn v1_intrinsics() -> Intrinsics {
    Intrinsics::pinhole(640, 480, 570.3, 570.3, 319.5, 239.5)
}

/// Read v1 sequence `name` (`<scene>_<seq>`): frames `<name>_<i>.png` with `<name>_<i>_depth.png`
/// (millimetres) from 1 on, and the boxes of `<name>.mat` (beside the frames or one folder up)
/// when there is one. Classes are the categories, the five of [`CATEGORIES`] evaluated; a box's
/// instance is its category and `instance` number. v1 has no camera poses: a one-frame
/// sequence gets the identity, longer ones none (single-view methods need none).
pub fn load_v1_sequence(
    path: &Path,
    name: &str,
    max_frames: Option<usize>,
    warnings: &mut Vec<String>,
) -> Result<Scene, DatasetError> {
    let root = v1_root(path);
    let scene = name.rsplit_once('_').map_or(name, |(s, _)| s);
    let dir = root.join(scene).join(name);
    let k = v1_intrinsics();
    let mut frames = Vec::new();
    for i in 1.. {
        if max_frames.is_some_and(|m| frames.len() >= m) {
            break;
        }
        let color_path = dir.join(format!("{name}_{i}.png"));
        if !color_path.is_file() {
            break;
        }
        let depth_path = dir.join(format!("{name}_{i}_depth.png"));
        if !depth_path.is_file() {
            warnings.push(format!("{}: no depth image {}; left out", color_path.display(), depth_path.display()));
            continue;
        }
        frames.push(Frame {
            name: format!("{name}_{i}"),
            intrinsics: k.clone(),
            world_from_camera: None,
            source: FrameSource::Files {
                color_path,
                depth_path,
                depth_units_per_m: 1000.0,
                depth_encoding: Default::default(),
            },
        });
    }
    if frames.is_empty() {
        return Err(DatasetError::Missing { path: dir.join(format!("{name}_1.png")), what: "the first frame".into() });
    }
    if frames.len() == 1 {
        frames[0].world_from_camera = Some(Pose::identity());
    }
    let mut classes = ClassSet::default();
    for (cat, _) in CATEGORIES {
        classes.add(ObjectClass { name: cat.to_string(), evaluated: true, transparent: false });
    }
    let mat = [dir.join(format!("{name}.mat")), root.join(scene).join(format!("{name}.mat"))]
        .into_iter()
        .find(|p| p.is_file());
    let ground_truth = match mat {
        None => None,
        Some(mat) => {
            let boxes = read_v1_boxes(&mat)?;
            if boxes.len() < frames.len() {
                warnings.push(format!(
                    "{}: boxes for {} frames, the sequence has {}: the rest have none",
                    mat.display(),
                    boxes.len(),
                    frames.len()
                ));
            }
            let mut instances: HashMap<(String, u32), u32> = HashMap::new();
            let mut per_frame = vec![Vec::new(); frames.len()];
            for (fi, frame_boxes) in boxes.iter().enumerate().take(frames.len()) {
                for b in frame_boxes {
                    let class = match classes.id_of(&b.category) {
                        Some(c) => c,
                        None => {
                            classes.add(ObjectClass { name: b.category.clone(), evaluated: false, transparent: false })
                        }
                    };
                    let n = instances.len() as u32;
                    let instance = *instances.entry((b.category.clone(), b.instance)).or_insert(n);
                    let object = format!("{} {}", b.category, b.instance);
                    if let Some(bbox) = crate::gt_box_in_image(b.bbox, k.width, k.height, &mat, &object, warnings) {
                        per_frame[fi].push(GtBox { instance, class, bbox, visible_fraction: None });
                    }
                }
            }
            Some(GroundTruth { objects: Vec::new(), boxes_per_frame: per_frame })
        }
    };
    Ok(Scene {
        name: name.to_string(),
        frames,
        classes,
        ground_truth,
        sparse: None,
        source_dir: Some(dir),
        poses_metric: true,
    })
}

/// A box of Washington RGB-D Scenes v1.
#[derive(Debug, Clone, PartialEq)]
pub struct V1Box {
    /// `category` (`bowl`, `cap`, `cereal_box`, `coffee_mug`, `soda_can`, ...).
    pub category: String,
    /// `instance` (which object of the category).
    pub instance: u32,
    /// From the 1-based inclusive `left, top, right, bottom`.
    pub bbox: Box2,
}

/// Read a v1 box file (`<scene>_<seq>.mat`, variable `bboxes`): per frame (in file order,
/// frame `i` is image `<scene>_<seq>_<i+1>.png`), its boxes.
pub fn read_v1_boxes(path: &Path) -> Result<Vec<Vec<V1Box>>, DatasetError> {
    let file = mat::read(path)?;
    let v = file.require(path, "bboxes")?;
    let MatArray::Cell { items, .. } = v else {
        return Err(DatasetError::format(
            path,
            None,
            format!("`bboxes` is a {}, expected a cell per frame", v.describe()),
        ));
    };
    items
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
                    let category = r
                        .get("category")
                        .and_then(MatScalar::text)
                        .map(|s| s.trim().to_string())
                        .filter(|s| !s.is_empty())
                        .ok_or_else(|| at("field `category` missing or not text".into()))?;
                    let instance = num("instance")?;
                    if instance < 0.0 || instance.fract() != 0.0 || instance > f64::from(u32::MAX) {
                        return Err(at(format!("instance {instance} is not a non-negative integer")));
                    }
                    let (top, bottom, left, right) = (num("top")?, num("bottom")?, num("left")?, num("right")?);
                    // Found by the fuzz target: 1.3e308 is finite as f64 and infinite as f32.
                    if [top, bottom, left, right].iter().any(|v| v.abs() > 1e6) {
                        return Err(at(format!(
                            "box edges top {top:?} bottom {bottom:?} left {left:?} right {right:?}: beyond 1e6 pixels, not pixel positions"
                        )));
                    }
                    let bbox = Box2::from_one_based_inclusive(left as f32, top as f32, right as f32, bottom as f32);
                    Ok(V1Box { category, instance: instance as u32, bbox })
                })
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod v1_tests {
    use super::*;

    #[test]
    fn v1_sequences_read_their_frames_and_boxes() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("rgbd-scenes/desk/desk_1");
        std::fs::create_dir_all(&dir).unwrap();
        for i in 1..=4 {
            image::RgbImage::new(640, 480).save(dir.join(format!("desk_1_{i}.png"))).unwrap();
            if i != 4 {
                image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(640, 480, image::Luma([900]))
                    .save(dir.join(format!("desk_1_{i}_depth.png")))
                    .unwrap();
            }
        }
        // The corpus's good box file: a bowl in frame 1, nothing in 2, a cap in 3.
        let mat = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/corpus/washington/v1_good.mat");
        std::fs::copy(mat, tmp.path().join("rgbd-scenes/desk/desk_1.mat")).unwrap();
        assert_eq!(v1_sequence_names(tmp.path()).unwrap(), ["desk_1"]);
        let mut warnings = Vec::new();
        let scene = load_v1_sequence(tmp.path(), "desk_1", None, &mut warnings).unwrap();
        assert_eq!(scene.frames.len(), 3, "frame 4 has no depth");
        assert!(warnings.iter().any(|w| w.contains("desk_1_4.png") && w.contains("no depth")), "{warnings:?}");
        assert_eq!(scene.frames[0].intrinsics.fx, 570.3);
        assert_eq!(scene.frames[1].load().unwrap().depth.get(5, 5), Some(0.9));
        let gt = scene.ground_truth.unwrap();
        let b = &gt.boxes_per_frame;
        assert_eq!((b[0].len(), b[1].len(), b[2].len()), (1, 0, 1));
        // 1-based inclusive left 20, top 10, right 60, bottom 40.
        assert_eq!(b[0][0].bbox, Box2::from_one_based_inclusive(20.0, 10.0, 60.0, 40.0));
        assert_eq!(scene.classes.name(b[0][0].class), "bowl");
        assert_eq!(scene.classes.name(b[2][0].class), "cap");
        assert_ne!(b[0][0].instance, b[2][0].instance);
        let e = v1_sequence_names(&tmp.path().join("rgbd-scenes/desk/desk_1")).unwrap_err().to_string();
        assert!(e.contains("v1 sequences"), "{e}");
    }
}
