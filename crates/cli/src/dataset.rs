//! `countertop inspect DATASET`: what a run would read from a dataset folder of any kind
//! (scenes, frames, camera, depth units, boxes per object, the loader's notes), and the paper's
//! Table 1 for a dataset in the GMU Kitchens layout.

use anyhow::{Context as _, Result};
use countertop_core::{DepthImage, Intrinsics, Pose};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// One row of Table 1.
#[derive(Debug, Serialize)]
pub struct SceneRow {
    /// Scene folder name.
    pub scene: String,
    /// Annotated objects (3D segments under `objects3D/<scene>/`, or distinct VOC names).
    pub objects: usize,
    /// Colour frames under `Images/`.
    pub frames: usize,
    /// Points of the dense cloud, fused at 1 cm from the depth maps and the true poses
    /// (`truth/<scene>/poses.txt`); `None` where no metric poses are at hand.
    pub dense_points: Option<usize>,
    /// Points of the sparse COLMAP model (`sparse/0/points3D.txt`), if present.
    pub sparse_points: Option<usize>,
}

fn gmu_root(path: &Path) -> PathBuf {
    if path.join("GMU_Kitchens").is_dir() { path.join("GMU_Kitchens") } else { path.to_path_buf() }
}

/// Files `prefix*ext` in `dir` that hold something, and the empty ones (0 bytes: not frames).
fn count_files(dir: &Path, prefix: &str, ext: &str) -> (usize, Vec<PathBuf>) {
    let (mut n, mut empty) = (0, Vec::new());
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with(prefix) && name.ends_with(ext) {
            if e.metadata().is_ok_and(|m| m.len() > 0) {
                n += 1;
            } else {
                empty.push(e.path());
            }
        }
    }
    (n, empty)
}

/// Fuse a scene's depth maps with metric poses (`name qw qx qy qz tx ty tz` per line) at 1 cm.
fn dense_points(scene_dir: &Path, poses_file: &Path, intrinsics: &Intrinsics) -> Result<usize> {
    let text = std::fs::read_to_string(poses_file).with_context(|| format!("reading {}", poses_file.display()))?;
    let mut grid = countertop_pipeline::fusion::VoxelGrid::new(0.01);
    let params = countertop_pipeline::fusion::FusionParams { voxel_size_m: 0.01, max_depth_m: 4.0, pixel_stride: 2 };
    for (n, line) in text.lines().enumerate().filter(|(_, l)| !l.starts_with('#') && !l.trim().is_empty()) {
        let f: Vec<&str> = line.split_whitespace().collect();
        let bad = || anyhow::anyhow!("{} line {}: expected `name qw qx qy qz tx ty tz`", poses_file.display(), n + 1);
        if f.len() != 8 {
            return Err(bad());
        }
        let v: Vec<f64> = f[1..].iter().map(|x| x.parse::<f64>()).collect::<Result<_, _>>().map_err(|_| bad())?;
        let pose = Pose::try_from_quaternion_translation([v[0], v[1], v[2], v[3]], [v[4], v[5], v[6]])
            .map_err(|e| anyhow::anyhow!("{} line {}: {e}", poses_file.display(), n + 1))?;
        let number = f[0].trim_start_matches("rgb_");
        let depth_path = scene_dir.join("Depths").join(format!("depth_{number}.png"));
        let depth = DepthImage::read_png_u16(&depth_path, 1000.0)?;
        let color = countertop_core::Rgb8Image::new(depth.width, depth.height);
        countertop_pipeline::fusion::for_each_point(&color, &depth, intrinsics, &pose, &params, |p, c| grid.add(p, c));
    }
    Ok(grid.into_cloud().len())
}

/// Table 1 rows for every `gmu_scene_*` folder under `path` (or `path/GMU_Kitchens`).
pub fn table1(path: &Path) -> Result<Vec<SceneRow>> {
    let root = gmu_root(path);
    let mut scenes: Vec<PathBuf> = std::fs::read_dir(&root)
        .with_context(|| format!("reading {}", root.display()))?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.join("Images").is_dir() && p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("gmu_scene_"))
        })
        .collect();
    scenes.sort();
    let mut rows = Vec::new();
    for dir in scenes {
        let scene = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let seg_dir = root.join("gmu-kitchens_info/scene_annotation/objects3D").join(&scene);
        let mut objects = count_files(&seg_dir, "object", ".ply").0;
        if objects == 0 {
            // Fall back on distinct object names in the VOC annotations.
            let mut names = std::collections::BTreeSet::new();
            for e in std::fs::read_dir(dir.join("Annotations")).into_iter().flatten().filter_map(|e| e.ok()) {
                let text = std::fs::read_to_string(e.path()).unwrap_or_default();
                for part in text.split("<name>").skip(1) {
                    names.insert(part.split("</name>").next().unwrap_or("").to_string());
                }
            }
            objects = names.len();
        }
        let truth = path.join("truth").join(&scene);
        let gt_json = truth.join("ground_truth.json");
        let dense = if truth.join("poses.txt").is_file() && gt_json.is_file() {
            let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&gt_json)?)
                .with_context(|| format!("{}: not JSON", gt_json.display()))?;
            let k: Intrinsics = serde_json::from_value(v["intrinsics"].clone())
                .with_context(|| format!("{}: field `intrinsics`", gt_json.display()))?;
            Some(dense_points(&dir, &truth.join("poses.txt"), &k)?)
        } else {
            None
        };
        let (png, mut empty) = count_files(&dir.join("Images"), "rgb_", ".png");
        let (jpg, empty_jpg) = count_files(&dir.join("Images"), "rgb_", ".jpg");
        empty.extend(empty_jpg);
        if !empty.is_empty() {
            empty.sort();
            eprintln!(
                "warning: {}: {} empty image files (0 bytes) not counted as frames: {}",
                dir.join("Images").display(),
                empty.len(),
                empty.iter().take(5).map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
            );
        }
        // The sparse model's points are read (and checked), not its lines counted.
        let points = dir.join("sparse/0/points3D.txt");
        let sparse_points =
            if points.is_file() { Some(countertop_datasets::colmap::read_points(&points)?.len()) } else { None };
        rows.push(SceneRow { objects, frames: png + jpg, dense_points: dense, sparse_points, scene });
    }
    Ok(rows)
}

/// Table 1 as markdown.
pub fn table1_markdown(rows: &[SceneRow]) -> String {
    let mut s = String::from("| scene | objects | frames | 3D points | sparse points |\n|---|---|---|---|---|\n");
    for r in rows {
        let dense = r.dense_points.map_or_else(|| "–".into(), |n| format!("{:.2} x 10^6", n as f64 / 1e6));
        let sparse = r.sparse_points.map_or_else(|| "–".into(), |n| n.to_string());
        s += &format!("| {} | {} | {} | {dense} | {sparse} |\n", r.scene, r.objects, r.frames);
    }
    s
}

/// The dataset kinds read from a folder, in the order `inspect` tries them (the most specific
/// layouts first: a folder of one's own frames matches many a layout's images).
pub const FOLDER_KINDS: [&str; 8] =
    ["gmu_kitchens", "washington_v2", "washington_v1", "shelf_tote", "tum_rgbd", "redwood", "bigbird", "rgbd_folder"];

/// One object's ground truth in a scene, as `inspect` lists it.
#[derive(Debug, Serialize)]
pub struct ObjectRow {
    /// Its name (class).
    pub name: String,
    /// Its boxes in all.
    pub boxes: usize,
    /// Frames with a box of it.
    pub frames: usize,
    /// Whether recall and AP count it (flat objects and clutter do not).
    pub evaluated: bool,
    /// Whether the sensor sees no depth on it (reported apart).
    pub transparent: bool,
}

/// What `inspect` tells of one scene of a dataset folder.
#[derive(Debug, Serialize)]
pub struct SceneReport {
    /// The scene's name.
    pub name: String,
    /// Frames.
    pub frames: usize,
    /// Frames with a pose from the dataset.
    pub frames_with_pose: usize,
    /// The first frame's colour camera.
    pub intrinsics: Option<Intrinsics>,
    /// How depth is stored: units per metre and encoding (`None` for frames in memory).
    pub depth_units_per_m: Option<f32>,
    /// The depth images' encoding.
    pub depth_encoding: Option<countertop_core::DepthEncoding>,
    /// Share of the first frame's pixels with depth.
    pub depth_valid_fraction: f64,
    /// The first frame's depth percentiles 5, 50 and 95, metres (`None` without depth).
    pub depth_percentiles_m: Option<[f32; 3]>,
    /// Annotated objects (3D segments and boxes).
    pub objects: usize,
    /// Ground-truth boxes in all.
    pub boxes: usize,
    /// Per object.
    pub per_object: Vec<ObjectRow>,
    /// What the loader found (file variants, calibration, units).
    pub notes: Vec<String>,
    /// What the loader worked around.
    pub warnings: Vec<String>,
}

/// What `inspect` tells of a dataset folder.
#[derive(Debug, Serialize)]
pub struct DatasetReport {
    /// The folder.
    pub path: PathBuf,
    /// The dataset kind that reads it.
    pub kind: String,
    /// Its scenes.
    pub scenes: Vec<SceneReport>,
}

/// Read the dataset folder `path` as `kind` (or as the first of [`FOLDER_KINDS`] whose reader
/// finds scenes in it) and report on every scene: what a run would read, before the run.
pub fn inspect_dataset(
    registry: &countertop_traits::Registry,
    path: &Path,
    kind: Option<&str>,
) -> Result<DatasetReport> {
    let build = |k: &str| -> Result<Box<dyn countertop_traits::DatasetSource>> {
        let mut t = toml::Table::new();
        t.insert("kind".into(), toml::Value::String(k.into()));
        t.insert("path".into(), toml::Value::String(path.display().to_string()));
        Ok(registry.datasets.build("dataset", &toml::Value::Table(t))?.plugin)
    };
    let (kind, source, names) = match kind {
        Some(k) => {
            let s = build(k)?;
            let names = s.scenes().with_context(|| format!("{} as a {k} dataset", path.display()))?;
            (k.to_string(), s, names)
        }
        None => {
            let mut why = Vec::new();
            let mut found = None;
            for k in FOLDER_KINDS {
                let s = build(k)?;
                match s.scenes() {
                    Ok(n) if !n.is_empty() => {
                        found = Some((k.to_string(), s, n));
                        break;
                    }
                    Ok(_) => why.push(format!("{k}: no scenes")),
                    Err(e) => why.push(format!("{k}: {e}")),
                }
            }
            found.ok_or_else(|| {
                anyhow::anyhow!(
                    "{}: no dataset kind reads this folder (give one with --kind); each said:\n  {}",
                    path.display(),
                    why.join("\n  ")
                )
            })?
        }
    };
    let ctx = countertop_traits::Context::new(0);
    let mut scenes = Vec::new();
    for name in names {
        let loaded = source.load(&name, None, &ctx).with_context(|| format!("scene {name}"))?;
        let s = &loaded.scene;
        let first = s.frames.first();
        let (units, encoding) = match first.map(|f| &f.source) {
            Some(countertop_core::FrameSource::Files { depth_units_per_m, depth_encoding, .. }) => {
                (Some(*depth_units_per_m), Some(*depth_encoding))
            }
            _ => (None, None),
        };
        let (valid, percentiles) = match first {
            Some(f) => {
                let images = f.load().with_context(|| format!("scene {name}, frame {}", f.name))?;
                let mut z: Vec<f32> =
                    images.depth.depth_m.iter().copied().filter(|d| d.is_finite() && *d > 0.0).collect();
                let valid = z.len() as f64 / images.depth.depth_m.len().max(1) as f64;
                z.sort_by(f32::total_cmp);
                let at = |q: f64| z[((z.len() - 1) as f64 * q).round() as usize];
                (valid, (!z.is_empty()).then(|| [at(0.05), at(0.5), at(0.95)]))
            }
            None => (0.0, None),
        };
        let mut per_object: Vec<ObjectRow> = s
            .classes
            .classes
            .iter()
            .map(|c| ObjectRow {
                name: c.name.clone(),
                boxes: 0,
                frames: 0,
                evaluated: c.evaluated,
                transparent: c.transparent,
            })
            .collect();
        let (mut boxes, mut objects) = (0, 0);
        if let Some(gt) = &s.ground_truth {
            objects = gt.object_count();
            for frame in &gt.boxes_per_frame {
                boxes += frame.len();
                let mut seen = std::collections::BTreeSet::new();
                for b in frame {
                    if let Some(row) = per_object.get_mut(b.class.0 as usize) {
                        row.boxes += 1;
                        if seen.insert(b.class) {
                            row.frames += 1;
                        }
                    }
                }
            }
        }
        per_object.retain(|r| r.boxes > 0);
        scenes.push(SceneReport {
            name: s.name.clone(),
            frames: s.frames.len(),
            frames_with_pose: s.frames.iter().filter(|f| f.world_from_camera.is_some()).count(),
            intrinsics: first.map(|f| f.intrinsics.clone()),
            depth_units_per_m: units,
            depth_encoding: encoding,
            depth_valid_fraction: valid,
            depth_percentiles_m: percentiles,
            objects,
            boxes,
            per_object,
            notes: loaded.notes.clone(),
            warnings: loaded.warnings.clone(),
        });
    }
    Ok(DatasetReport { path: path.to_owned(), kind, scenes })
}

/// A dataset report as text.
pub fn dataset_markdown(r: &DatasetReport) -> String {
    let mut s = format!(
        "{}: a `{}` dataset, {} scene{}\n",
        r.path.display(),
        r.kind,
        r.scenes.len(),
        if r.scenes.len() == 1 { "" } else { "s" }
    );
    for sc in &r.scenes {
        s += &format!(
            "\n## {}\n\n- frames: {} ({} with a pose from the dataset)\n",
            sc.name, sc.frames, sc.frames_with_pose
        );
        if let Some(k) = &sc.intrinsics {
            s += &format!(
                "- camera: {}x{}, fx {:.2} fy {:.2} cx {:.2} cy {:.2}{}\n",
                k.width,
                k.height,
                k.fx,
                k.fy,
                k.cx,
                k.cy,
                if k.distortion == countertop_core::Distortion::None { "" } else { " (with distortion)" }
            );
        }
        match (sc.depth_units_per_m, sc.depth_encoding) {
            (Some(u), Some(e)) => {
                let unit = match u {
                    1.0 => "metres".to_string(),
                    1000.0 => "millimetres (1000 units per metre)".to_string(),
                    _ => format!("{u} units per metre ({:.3} mm each)", 1000.0 / u),
                };
                let stored = match e {
                    countertop_core::DepthEncoding::Plain => "",
                    countertop_core::DepthEncoding::RotatedLeft3 => ", the 16 bits rotated left by 3 (Shelf & Tote)",
                };
                s += &format!("- depth: {unit}{stored}\n")
            }
            _ => s += "- depth: in memory (metres)\n",
        }
        match sc.depth_percentiles_m {
            Some([a, b, c]) => {
                s += &format!(
                    "- first frame: {:.0}% of the pixels have depth; 5th, 50th and 95th percentiles {a:.2}, {b:.2}, {c:.2} m\n",
                    100.0 * sc.depth_valid_fraction
                )
            }
            None => s += "- first frame: no pixel has depth\n",
        }
        if sc.boxes == 0 {
            s += "- ground truth: none\n";
        } else {
            s += &format!(
                "- ground truth: {} boxes of {} objects\n\n| object | boxes | frames | evaluated |\n|---|---|---|---|\n",
                sc.boxes, sc.objects
            );
            for o in &sc.per_object {
                let how = match (o.evaluated, o.transparent) {
                    (false, _) => "no (flat or clutter)",
                    (true, true) => "apart (no depth on it)",
                    (true, false) => "yes",
                };
                s += &format!("| {} | {} | {} | {how} |\n", o.name, o.boxes, o.frames);
            }
        }
        if !sc.notes.is_empty() {
            s += "\nThe loader found:\n\n";
            for n in &sc.notes {
                s += &format!("- {n}\n");
            }
        }
        if !sc.warnings.is_empty() {
            s += "\nWarnings:\n\n";
            for w in &sc.warnings {
                s += &format!("- {w}\n");
            }
        }
    }
    s
}
