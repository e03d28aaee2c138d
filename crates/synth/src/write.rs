//! Writing generated kitchens in the real datasets' layouts, so that the loaders that read a
//! GMU Kitchens download read these too.
//!
//! ```text
//! <out>/GMU_Kitchens/gmu_scene_00k/Images/rgb_<N>.png        colour, N from 1, not padded
//! <out>/GMU_Kitchens/gmu_scene_00k/Depths/depth_<N>.png      uint16 millimetres
//! <out>/GMU_Kitchens/gmu_scene_00k/Annotations/rgb_<N>.xml   PASCAL VOC boxes of the 11 products
//! <out>/GMU_Kitchens/gmu_scene_00k/sparse/0/{cameras,images,points3D}.txt
//!                                      COLMAP text model at an unknown scale and frame
//! <out>/GMU_Kitchens/gmu-kitchens_info/scene_pose_info/calib_color.yaml  colour intrinsics
//! <out>/GMU_Kitchens/gmu-kitchens_info/scene_annotation/objects3D/gmu_scene_00k/object<ID>.ply
//!                                      3D segments, in the COLMAP model's frame
//! <out>/truth/gmu_scene_00k/poses.txt        metric world_from_camera: name qw qx qy qz tx ty tz
//! <out>/truth/gmu_scene_00k/similarity.json  colmap_point = scale * R * world_point + t
//! <out>/truth/gmu_scene_00k/ground_truth.json objects, boxes and visible fractions per frame
//! <out>/truth/gmu_scene_00k/masks/mask_<N>.png instance masks: uint16, object k is k + 1, 0 the room
//! ```

use crate::render::surface_at;
use crate::scene::{MeasuredObjects, SynthScene, class_set, frame_name, gt_objects, render_frames};
use countertop_core::{Box2, ClassSet, GtBox, Pose};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::fmt::Write as _;
use std::io;
use std::path::{Path, PathBuf};

fn io_err(path: &Path, e: impl std::fmt::Display) -> io::Error {
    io::Error::other(format!("{}: {e}", path.display()))
}

/// Create a directory and its parents, naming it on failure.
pub fn mkdir(path: &Path) -> io::Result<()> {
    std::fs::create_dir_all(path).map_err(|e| io_err(path, e))
}

/// Write a file, naming it on failure.
pub fn write(path: &Path, bytes: impl AsRef<[u8]>) -> io::Result<()> {
    std::fs::write(path, bytes).map_err(|e| io_err(path, e))
}

/// A similarity transform `x -> scale * R x + t` from the metric world to the SfM frame.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Similarity {
    /// SfM units per metre.
    pub scale: f64,
    /// Rotation, unit quaternion `(w, x, y, z)`.
    pub rotation_wxyz: [f64; 4],
    /// Translation, SfM units.
    pub translation: [f64; 3],
}

impl Similarity {
    /// A random similarity with a scale like GMU Kitchens' (2.5 to 8 units per metre).
    pub fn random(rng: &mut ChaCha8Rng) -> Self {
        let axis = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let axis = if axis.norm() < 1e-3 { Vector3::z() } else { axis.normalize() };
        let q = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), rng.random_range(0.0..3.0));
        Self {
            scale: rng.random_range(2.5..8.0),
            rotation_wxyz: [q.w, q.i, q.j, q.k],
            translation: [rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0)],
        }
    }

    fn rotation(&self) -> UnitQuaternion<f64> {
        let [w, x, y, z] = self.rotation_wxyz;
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z))
    }

    /// Map a metric world point into the SfM frame.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let q = self.rotation() * Vector3::from(p) * self.scale + Vector3::from(self.translation);
        [q.x, q.y, q.z]
    }

    /// COLMAP's `cam_from_world` (in SfM units) for a metric `world_from_camera`.
    pub fn colmap_cam_from_world(&self, world_from_camera: &Pose) -> Pose {
        // p_sfm = s R (R_wc p_cam + c) + t, and camera coordinates scale by s too, so
        // cam_from_sfm has rotation (R R_wc)^T and translation -(R R_wc)^T (s R c + t).
        let r = self.rotation() * world_from_camera.0.rotation;
        let centre = Vector3::from(self.apply(world_from_camera.center()));
        let r_cw = r.inverse();
        Pose(Isometry3::from_parts(Translation3::from(-(r_cw * centre)), r_cw))
    }
}

fn voc_xml(folder: &str, file: &str, w: u32, h: u32, boxes: &[(String, Box2)]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "<annotation>\n  <folder>{folder}</folder>\n  <filename>{file}</filename>");
    let _ = writeln!(s, "  <size>\n    <width>{w}</width>\n    <height>{h}</height>\n    <depth>3</depth>\n  </size>");
    for (name, b) in boxes {
        let [x0, y0, x1, y1] = b.to_one_based_inclusive();
        let _ = writeln!(
            s,
            "  <object>\n    <name>{name}</name>\n    <pose>Unspecified</pose>\n    <truncated>0</truncated>\n    <difficult>0</difficult>\n    <bndbox>\n      <xmin>{x0}</xmin>\n      <ymin>{y0}</ymin>\n      <xmax>{x1}</xmax>\n      <ymax>{y1}</ymax>\n    </bndbox>\n  </object>"
        );
    }
    s.push_str("</annotation>\n");
    s
}

/// An ASCII PLY of points with colours (`x y z red green blue`).
pub fn ply_ascii(points: &[[f64; 3]], colors: &[[u8; 3]]) -> String {
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
        points.len()
    );
    for (p, c) in points.iter().zip(colors.iter().chain(std::iter::repeat(&[128, 128, 128]))) {
        let _ = writeln!(s, "{:.6} {:.6} {:.6} {} {} {}", p[0], p[1], p[2], c[0], c[1], c[2]);
    }
    s
}

/// What was written for one kitchen.
#[derive(Debug, Clone, Serialize)]
pub struct KitchenStats {
    /// Scene name.
    pub scene: String,
    /// Frames.
    pub frames: usize,
    /// Objects (evaluated and clutter).
    pub objects: usize,
    /// Evaluated objects.
    pub evaluated_objects: usize,
    /// Sparse points in the COLMAP model.
    pub sparse_points: usize,
}

/// Where the sparse model's points come from: surface points seen in every `stride`-th frame.
const SPARSE_FRAME_STRIDE: usize = 4;
/// Sparse points sampled per sampling frame.
const SPARSE_PER_FRAME: usize = 120;

/// Write one kitchen in the GMU Kitchens layout under `out` (the folder holding
/// `GMU_Kitchens/` and `truth/`). `progress` is called once per frame.
pub fn write_kitchen(synth: &SynthScene, out: &Path, mut progress: impl FnMut()) -> io::Result<KitchenStats> {
    let classes = class_set(&synth.library);
    let name = synth.name.clone();
    let scene_dir = out.join("GMU_Kitchens").join(&name);
    let (img_dir, depth_dir, ann_dir) =
        (scene_dir.join("Images"), scene_dir.join("Depths"), scene_dir.join("Annotations"));
    let sparse_dir = scene_dir.join("sparse").join("0");
    let truth_dir = out.join("truth").join(&name);
    let mask_dir = truth_dir.join("masks");
    for d in [&img_dir, &depth_dir, &ann_dir, &sparse_dir, &truth_dir, &mask_dir] {
        mkdir(d)?;
    }
    // The colour calibration, in the iai_kinect2 spelling the Kinect v2 tools write.
    let info = out.join("GMU_Kitchens/gmu-kitchens_info/scene_pose_info");
    mkdir(&info)?;
    let k = &synth.intrinsics;
    countertop_datasets::calib::write_opencv(&info.join("calib_color.yaml"), k.fx, k.fy, k.cx, k.cy, k.width, k.height)
        .map_err(|e| io_err(&info, e))?;
    let mut rng = ChaCha8Rng::seed_from_u64(synth.seed ^ 0x5FA7_5EED);
    let sim = Similarity::random(&mut rng);

    // Sparse points: exact surface points seen through random pixels of every few frames
    // (not the glass: SIFT finds little on it), later observed in every frame that sees them.
    let mut points: Vec<[f32; 3]> = Vec::new();
    for pose in synth.poses.iter().step_by(SPARSE_FRAME_STRIDE) {
        for _ in 0..SPARSE_PER_FRAME {
            let (i, j) = (rng.random_range(0..k.width), rng.random_range(0..k.height));
            if let Some((p, false)) = surface_at(synth, k, pose, i, j) {
                points.push(p);
            }
        }
    }
    let mut colors = vec![[0u8; 3]; points.len()];
    let mut tracks: Vec<Vec<(u32, u32)>> = vec![Vec::new(); points.len()];
    let mut images_txt = String::from(
        "# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n",
    );
    let mut poses_txt = String::from("# metric world_from_camera per frame: name qw qx qy qz tx ty tz\n");
    let mut boxes_per_frame: Vec<Vec<GtBox>> = Vec::new();
    let mut observations: Vec<Vec<(f64, f64, usize)>> = Vec::new();
    let mut measured = MeasuredObjects::new(synth);
    render_frames(synth, |f, r, boxes| -> io::Result<()> {
        let frame = frame_name(f);
        r.color.write(&img_dir.join(format!("{frame}.png"))).map_err(io::Error::other)?;
        r.depth.write_png_u16(&depth_dir.join(format!("depth_{}.png", f + 1)), 1000.0).map_err(io::Error::other)?;
        let mask: Vec<u16> = r.instance.iter().map(|&v| v.min(u16::MAX as u32) as u16).collect();
        countertop_core::images::write_gray16(&mask_dir.join(format!("mask_{}.png", f + 1)), k.width, k.height, mask)
            .map_err(io::Error::other)?;
        measured.add(&r);
        // Observations of the sparse points: in the image and on the first surface.
        let pose = &synth.poses[f];
        let camera_from_world = pose.inverse();
        let mut obs: Vec<(f64, f64, usize)> = Vec::new();
        let mut n2d = 0u32;
        for (pi, p) in points.iter().enumerate() {
            let q = camera_from_world.transform_point(p.map(f64::from));
            let Some(uv) = k.project(q) else { continue };
            if !k.contains(uv) {
                continue;
            }
            let (i, j) = (uv[0] as u32, uv[1] as u32);
            let exact = r.depth_exact_m[(j * k.width + i) as usize];
            if (exact - q[2] as f32).abs() > 0.01 {
                continue;
            }
            // COLMAP's 2D points: pixel centres at integer + 0.5, as ours.
            let (u, v) = (uv[0] + rng.random_range(-0.3..0.3), uv[1] + rng.random_range(-0.3..0.3));
            obs.push((u, v, pi));
            colors[pi] = r.color.get(i, j);
            tracks[pi].push((f as u32 + 1, n2d));
            n2d += 1;
        }
        observations.push(obs);
        let q = pose.quaternion_wxyz();
        let t = pose.center();
        let _ = writeln!(poses_txt, "{frame} {} {} {} {} {} {} {}", q[0], q[1], q[2], q[3], t[0], t[1], t[2]);
        boxes_per_frame.push(boxes);
        progress();
        Ok(())
    })?;
    // The annotation: only objects the depth sensor measured somewhere (known after the last
    // frame), so the VOC files are written now.
    let mut objects = gt_objects(synth, &classes);
    measured.keep_annotated(&mut boxes_per_frame, &mut objects);
    for (f, boxes) in boxes_per_frame.iter().enumerate() {
        let frame = frame_name(f);
        let voc: Vec<(String, Box2)> = boxes
            .iter()
            .filter(|b| classes.get(b.class).is_some_and(|c| c.evaluated))
            .map(|b| (classes.name(b.class), b.bbox))
            .collect();
        write(&ann_dir.join(format!("{frame}.xml")), voc_xml(&name, &format!("{frame}.png"), k.width, k.height, &voc))?;
    }
    // Points seen in fewer than two frames are not in the model (COLMAP cannot triangulate
    // them); their observations keep POINT3D_ID -1, as COLMAP writes unmatched features.
    for (f, obs) in observations.iter().enumerate() {
        let c = sim.colmap_cam_from_world(&synth.poses[f]);
        let q = c.quaternion_wxyz();
        let t = c.0.translation.vector;
        let _ = writeln!(
            images_txt,
            "{} {:.12} {:.12} {:.12} {:.12} {:.12} {:.12} {:.12} 1 {}.png",
            f + 1,
            q[0],
            q[1],
            q[2],
            q[3],
            t.x,
            t.y,
            t.z,
            frame_name(f)
        );
        let line: Vec<String> = obs
            .iter()
            .map(|(u, v, pi)| {
                let id = if tracks[*pi].len() >= 2 { (*pi + 1) as i64 } else { -1 };
                format!("{u:.2} {v:.2} {id}")
            })
            .collect();
        let _ = writeln!(images_txt, "{}", line.join(" "));
    }
    let cameras_txt = format!(
        "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n# Number of cameras: 1\n1 PINHOLE {} {} {} {} {} {}\n",
        k.width,
        k.height,
        k.fx,
        k.fy,
        k.cx + 0.5,
        k.cy + 0.5
    );
    let mut points_txt = String::from(
        "# 3D point list with one line of data per point:\n#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n",
    );
    let mut n_sparse = 0;
    for (pi, p) in points.iter().enumerate() {
        if tracks[pi].len() < 2 {
            continue;
        }
        let q = sim.apply(p.map(f64::from));
        let c = colors[pi];
        let track: Vec<String> = tracks[pi].iter().map(|(im, k2)| format!("{im} {k2}")).collect();
        let _ = writeln!(
            points_txt,
            "{} {:.6} {:.6} {:.6} {} {} {} 0.5 {}",
            pi + 1,
            q[0],
            q[1],
            q[2],
            c[0],
            c[1],
            c[2],
            track.join(" ")
        );
        n_sparse += 1;
    }
    write(&sparse_dir.join("cameras.txt"), cameras_txt)?;
    write(&sparse_dir.join("images.txt"), images_txt)?;
    write(&sparse_dir.join("points3D.txt"), points_txt)?;
    write(&truth_dir.join("poses.txt"), poses_txt)?;
    write(&truth_dir.join("similarity.json"), serde_json_string(&sim))?;

    // 3D segments in the SfM frame, as the dataset's annotation is.
    let seg_dir = out.join("GMU_Kitchens/gmu-kitchens_info/scene_annotation/objects3D").join(&name);
    mkdir(&seg_dir)?;
    for o in &objects {
        let pts: Vec<[f64; 3]> = o.segment_in_world_m.iter().map(|p| sim.apply(p.map(f64::from))).collect();
        write(&seg_dir.join(format!("object{}.ply", o.instance + 1)), ply_ascii(&pts, &[]))?;
    }
    let gt = GroundTruthFile::new(synth, &classes, &objects, &boxes_per_frame);
    write(&truth_dir.join("ground_truth.json"), serde_json_string(&gt))?;
    Ok(KitchenStats {
        scene: name,
        frames: synth.poses.len(),
        objects: objects.len(),
        evaluated_objects: objects.iter().filter(|o| classes.get(o.class).is_some_and(|c| c.evaluated)).count(),
        sparse_points: n_sparse,
    })
}

/// `truth/<scene>/ground_truth.json`.
#[derive(Debug, Serialize)]
pub struct GroundTruthFile {
    /// Scene name.
    pub scene: String,
    /// Seed it was generated from.
    pub seed: u64,
    /// The camera.
    pub intrinsics: countertop_core::Intrinsics,
    /// Objects: instance (PLY `object<instance+1>.ply`), class, number of segment points.
    pub objects: Vec<GtObjectEntry>,
    /// Frame names, in order.
    pub frames: Vec<String>,
    /// Per frame, the ground-truth boxes (countertop's pixel convention) with visibility.
    pub boxes_per_frame: Vec<Vec<GtBoxEntry>>,
}

/// One object of [`GroundTruthFile`].
#[derive(Debug, Serialize)]
pub struct GtObjectEntry {
    /// Instance id.
    pub instance: u32,
    /// Class name.
    pub class: String,
    /// Evaluated (one of the 11 products) or clutter.
    pub evaluated: bool,
    /// Points in its 3D segment.
    pub segment_points: usize,
}

/// One box of [`GroundTruthFile`].
#[derive(Debug, Serialize)]
pub struct GtBoxEntry {
    /// Instance id.
    pub instance: u32,
    /// Class name.
    pub class: String,
    /// The box.
    pub bbox: Box2,
    /// Visible fraction.
    pub visible_fraction: Option<f32>,
}

impl GroundTruthFile {
    fn new(
        synth: &SynthScene,
        classes: &ClassSet,
        objects: &[countertop_core::GtObject],
        boxes: &[Vec<GtBox>],
    ) -> Self {
        Self {
            scene: synth.name.clone(),
            seed: synth.seed,
            intrinsics: synth.intrinsics.clone(),
            objects: objects
                .iter()
                .map(|o| GtObjectEntry {
                    instance: o.instance,
                    class: classes.name(o.class),
                    evaluated: classes.get(o.class).is_some_and(|c| c.evaluated),
                    segment_points: o.segment_in_world_m.len(),
                })
                .collect(),
            frames: (0..synth.poses.len()).map(frame_name).collect(),
            boxes_per_frame: boxes
                .iter()
                .map(|b| {
                    b.iter()
                        .map(|g| GtBoxEntry {
                            instance: g.instance,
                            class: classes.name(g.class),
                            bbox: g.bbox,
                            visible_fraction: g.visible_fraction,
                        })
                        .collect()
                })
                .collect(),
        }
    }
}

fn serde_json_string<T: Serialize>(v: &T) -> String {
    serde_json::to_string_pretty(v).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
}

/// The path of a written kitchen's scene folder.
pub fn kitchen_dir(out: &Path, scene: &str) -> PathBuf {
    out.join("GMU_Kitchens").join(scene)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Preset, generate};

    /// Parse the written COLMAP model back and check that every observation reprojects: the
    /// model's poses, points and camera agree with each other, as a real COLMAP model's do.
    #[test]
    fn colmap_model_reprojects_and_truth_recovers_the_similarity() {
        let synth = &generate(Preset::Tiny, 11)[0];
        let tmp = std::env::temp_dir().join(format!("countertop-write-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        let stats = write_kitchen(synth, &tmp, || {}).unwrap();
        assert!(stats.sparse_points > 100, "{stats:?}");
        let sparse = tmp.join("GMU_Kitchens/gmu_scene_001/sparse/0");
        let data = |f: &str| -> Vec<Vec<f64>> {
            std::fs::read_to_string(sparse.join(f))
                .unwrap()
                .lines()
                .filter(|l| !l.starts_with('#'))
                .map(|l| {
                    l.split_whitespace()
                        .map(|x| x.trim_end_matches(".png").trim_start_matches("rgb_").parse().unwrap())
                        .collect()
                })
                .collect()
        };
        let cam_line = std::fs::read_to_string(sparse.join("cameras.txt")).unwrap();
        let c: Vec<f64> =
            cam_line.lines().last().unwrap().split_whitespace().skip(4).map(|x| x.parse().unwrap()).collect();
        let (fx, fy, cx, cy) = (c[0], c[1], c[2], c[3]);
        let points: std::collections::HashMap<i64, [f64; 3]> =
            data("points3D.txt").iter().map(|r| (r[0] as i64, [r[1], r[2], r[3]])).collect();
        let images = data("images.txt");
        let mut checked = 0;
        for pair in images.chunks(2) {
            let h = &pair[0];
            let pose = Pose::from_quaternion_translation([h[1], h[2], h[3], h[4]], [h[5], h[6], h[7]]);
            for o in pair[1].chunks(3) {
                let Some(p) = points.get(&(o[2] as i64)) else { continue };
                let q = pose.transform_point(*p);
                let (u, v) = (fx * q[0] / q[2] + cx, fy * q[1] / q[2] + cy);
                assert!((u - o[0]).abs() < 0.5 && (v - o[1]).abs() < 0.5, "reprojection ({u}, {v}) vs {o:?}");
                checked += 1;
            }
        }
        assert!(checked > 500, "{checked} observations checked");
        // The true scale is the ratio of SfM to metric distances between camera centres.
        let sim: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(tmp.join("truth/gmu_scene_001/similarity.json")).unwrap())
                .unwrap();
        let s = sim["scale"].as_f64().unwrap();
        let centre = |h: &[f64]| {
            Pose::from_quaternion_translation([h[1], h[2], h[3], h[4]], [h[5], h[6], h[7]]).inverse().center()
        };
        let (a, b) = (centre(&images[0]), centre(&images[images.len() - 2]));
        let d_sfm = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
        let (ma, mb) = (synth.poses[0].center(), synth.poses[synth.poses.len() - 1].center());
        let d_m = ((ma[0] - mb[0]).powi(2) + (ma[1] - mb[1]).powi(2) + (ma[2] - mb[2]).powi(2)).sqrt();
        assert!((d_sfm / d_m - s).abs() < 1e-6 * s, "{} vs {s}", d_sfm / d_m);
        let _ = std::fs::remove_dir_all(&tmp);
    }
}
