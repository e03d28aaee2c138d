//! `countertop inspect DATASET`: the paper's Table 1 for a dataset in the GMU Kitchens layout.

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
