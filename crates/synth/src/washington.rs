//! Easy scenes in the Washington RGB-D Scenes v2 layout: one table, 3 to 6 objects of its five
//! categories, low clutter, 640x480 at focal length 525.
//!
//! ```text
//! <out>/rgbd-scenes-v2/imgs/scene_XX/NNNNN-color.png   from 00000
//! <out>/rgbd-scenes-v2/imgs/scene_XX/NNNNN-depth.png   uint16 millimetres
//! <out>/rgbd-scenes-v2/pc/XX.ply      fused cloud: x y z diffuse_red diffuse_green diffuse_blue
//! <out>/rgbd-scenes-v2/pc/XX.label    point count, then one label per point
//! <out>/rgbd-scenes-v2/pc/XX.pose     one line per frame: qw qx qy qz tx ty tz (camera to world)
//! <out>/truth/rgbd-scenes-v2/scene_XX/ground_truth.json   boxes per frame, for checking
//! ```
//!
//! Labels: bowl 1, cap 2, cereal_box 3, coffee_mug 4, coffee_table 5, office_chair 6,
//! soda_can 7, sofa 8, table 9, background 10.

use crate::library::{ObjectKind, Shape};
use crate::render::render_frame;
use crate::scene::{Placed, Preset, SynthScene, frame_boxes, room_box};
use crate::write::{mkdir, write};
use countertop_core::{ClassSet, Intrinsics, ObjectClass, Pose};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::io;
use std::path::Path;

/// The five object categories of Washington RGB-D Scenes with their dataset labels.
pub const CATEGORIES: [(&str, u32); 5] =
    [("bowl", 1), ("cap", 2), ("cereal_box", 3), ("coffee_mug", 4), ("soda_can", 7)];
/// Label of the table.
pub const TABLE_LABEL: u32 = 9;
/// Label of everything else.
pub const BACKGROUND_LABEL: u32 = 10;

/// The library of easy-scene objects (several looks per category, as the dataset's instances).
pub fn washington_library() -> Vec<ObjectKind> {
    let k = |name: &'static str, shape: Shape, base: [u8; 3], band: [u8; 3], bands: u32| ObjectKind {
        name,
        shape,
        base,
        band,
        bands,
        evaluated: true,
        transparent: false,
    };
    vec![
        k("bowl", Shape::Cylinder { radius_m: 0.08, height_m: 0.06 }, [200, 200, 190], [200, 200, 190], 0),
        k("bowl", Shape::Cylinder { radius_m: 0.07, height_m: 0.05 }, [90, 110, 170], [90, 110, 170], 0),
        k("cap", Shape::Cylinder { radius_m: 0.09, height_m: 0.08 }, [200, 40, 40], [240, 240, 240], 1),
        k("cap", Shape::Cylinder { radius_m: 0.09, height_m: 0.08 }, [40, 40, 40], [230, 200, 40], 1),
        k("cereal_box", Shape::Box { size_m: [0.19, 0.07, 0.28] }, [230, 180, 40], [40, 90, 180], 3),
        k("cereal_box", Shape::Box { size_m: [0.2, 0.06, 0.3] }, [200, 60, 40], [250, 250, 250], 2),
        k("coffee_mug", Shape::Cylinder { radius_m: 0.04, height_m: 0.1 }, [240, 240, 240], [30, 120, 60], 1),
        k("coffee_mug", Shape::Cylinder { radius_m: 0.042, height_m: 0.095 }, [60, 60, 140], [60, 60, 140], 0),
        k("soda_can", Shape::Cylinder { radius_m: 0.033, height_m: 0.122 }, [200, 20, 30], [240, 240, 240], 2),
        k("soda_can", Shape::Cylinder { radius_m: 0.033, height_m: 0.122 }, [30, 140, 60], [240, 240, 80], 2),
    ]
}

/// The class set of the easy scenes (the five categories, all evaluated).
pub fn washington_classes() -> ClassSet {
    let mut c = ClassSet::default();
    for (name, _) in CATEGORIES {
        c.add(ObjectClass { name: name.to_string(), evaluated: true, transparent: false });
    }
    c
}

/// Easy scenes of a preset: `(scenes, frames per scene)`.
pub fn easy_dimensions(preset: Preset) -> (usize, usize) {
    match preset {
        Preset::Tiny => (1, 8),
        Preset::Small => (4, 40),
        Preset::Paper => (14, 200),
    }
}

/// The camera of Washington RGB-D Scenes v2.
pub fn washington_intrinsics() -> Intrinsics {
    Intrinsics::pinhole(640, 480, 525.0, 525.0, 319.5, 239.5)
}

/// One easy scene: a table with 3 to 6 objects, the camera circling part of it.
pub fn generate_easy(index: usize, seed: u64, frames: usize) -> SynthScene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x3A5B_0000);
    let lib = washington_library();
    let top = rng.random_range(0.7..0.78f32);
    let (tx, ty) = (rng.random_range(0.5..0.7f32), rng.random_range(0.35..0.5f32));
    let room = vec![
        room_box([-4.0, -4.0, -0.05], [4.0, 4.0, 0.0], [150, 140, 120], 0.4),
        room_box([-4.0, 2.5, 0.0], [4.0, 2.6, 2.5], [210, 210, 200], 0.25),
        room_box([-tx, -ty, 0.0], [tx, ty, top], [140, 100, 60], 0.0),
    ];
    let n = rng.random_range(3..=6usize);
    let mut objects: Vec<Placed> = Vec::new();
    for _ in 0..200 {
        if objects.len() >= n {
            break;
        }
        let kind = rng.random_range(0..lib.len());
        let shape = lib[kind].shape;
        let r = shape.footprint_radius_m();
        let (x, y) = (rng.random_range(-tx + r + 0.03..tx - r - 0.03), rng.random_range(-ty + r + 0.03..ty - r - 0.03));
        // Low clutter: objects stand apart.
        if objects.iter().any(|o| {
            ((o.base_m[0] - x).powi(2) + (o.base_m[1] - y).powi(2)).sqrt() < r + o.shape.footprint_radius_m() + 0.06
        }) {
            continue;
        }
        let k = &lib[kind];
        objects.push(Placed {
            shape,
            base_m: [x, y, top],
            yaw: if matches!(shape, Shape::Box { .. }) { rng.random_range(-1.0..1.0) } else { 0.0 },
            base: k.base,
            band: k.band,
            bands: k.bands,
            checker_m: 0.0,
            transparent: false,
            kind: Some(kind),
        });
    }
    let start = rng.random_range(-2.6..-1.8f64);
    let sweep = rng.random_range(1.2..2.0f64);
    let dist = rng.random_range(1.0..1.4f64);
    let poses = (0..frames)
        .map(|f| {
            let a = start + sweep * f as f64 / frames.max(2) as f64 - 0.5;
            let eye = [dist * a.cos(), dist * a.sin(), top as f64 + rng.random_range(0.45..0.6)];
            let target = [rng.random_range(-0.03..0.03), rng.random_range(-0.03..0.03), top as f64];
            Pose::look_at(eye, target, [0.0, 0.0, 1.0])
        })
        .collect();
    SynthScene {
        name: format!("scene_{:02}", index + 1),
        seed,
        room,
        objects,
        library: lib,
        intrinsics: washington_intrinsics(),
        poses,
        depth_sensor: None,
        // The easy scenes and their turntable objects share one camera (a Kinect v1 in both
        // of the real datasets): no gap to model between them.
        colour_camera: None,
    }
}

fn label_of(scene: &SynthScene, instance: u32) -> u32 {
    // instance 0 is the room: the table is room primitive 2, but the render does not tell
    // which room primitive was hit, so the caller resolves the table by height.
    if instance == 0 {
        return BACKGROUND_LABEL;
    }
    let Some(kind) = scene.objects.get((instance - 1) as usize).and_then(|o| o.kind) else { return BACKGROUND_LABEL };
    let name = scene.library[kind].name;
    CATEGORIES.iter().find(|(n, _)| *n == name).map_or(BACKGROUND_LABEL, |(_, l)| *l)
}

/// A voxel's position sum, colour sum, count and votes per label.
type VoxelVotes = ([f64; 3], [u64; 3], u32, [u32; 11]);

/// Write the easy scenes of a preset. Returns the number of scenes.
pub fn write_easy_scenes(preset: Preset, seed: u64, out: &Path, mut progress: impl FnMut()) -> io::Result<usize> {
    let (count, frames) = easy_dimensions(preset);
    let root = out.join("rgbd-scenes-v2");
    mkdir(&root.join("pc"))?;
    let classes = washington_classes();
    for s in 0..count {
        let scene = generate_easy(s, seed.wrapping_add(500 + s as u64), frames);
        let img_dir = root.join("imgs").join(&scene.name);
        mkdir(&img_dir)?;
        let k = &scene.intrinsics;
        let table_top = scene.room[2].shape.height_m();
        let table_half = match scene.room[2].shape {
            Shape::Box { size_m } => [0.5 * size_m[0], 0.5 * size_m[1]],
            Shape::Cylinder { .. } => [0.0, 0.0],
        };
        // Voxel grid (1 cm) with colour and label votes.
        let mut grid: HashMap<[i32; 3], VoxelVotes> = HashMap::new();
        let mut poses = String::new();
        let mut boxes_json = Vec::new();
        for (f, pose) in scene.poses.iter().enumerate() {
            let r = render_frame(&scene, k, pose, f);
            r.color.write(&img_dir.join(format!("{f:05}-color.png"))).map_err(io::Error::other)?;
            r.depth.write_png_u16(&img_dir.join(format!("{f:05}-depth.png")), 1000.0).map_err(io::Error::other)?;
            let q = pose.quaternion_wxyz();
            let t = pose.center();
            let _ = writeln!(poses, "{} {} {} {} {} {} {}", q[0], q[1], q[2], q[3], t[0], t[1], t[2]);
            for j in (0..k.height).step_by(2) {
                for i in (0..k.width).step_by(2) {
                    let Some(d) = r.depth.get(i, j) else { continue };
                    let p = pose.transform_point(k.backproject_pixel(i, j, d as f64));
                    let inst = r.instance[(j * k.width + i) as usize];
                    let mut label = label_of(&scene, inst);
                    if inst == 0
                        && (p[2] - table_top as f64).abs() < 0.02
                        && p[0].abs() < table_half[0] as f64 + 0.01
                        && p[1].abs() < table_half[1] as f64 + 0.01
                    {
                        label = TABLE_LABEL;
                    }
                    let key = p.map(|v| (v / 0.01).floor() as i32);
                    let e = grid.entry(key).or_insert(([0.0; 3], [0; 3], 0, [0; 11]));
                    let c = r.color.get(i, j);
                    for a in 0..3 {
                        e.0[a] += p[a];
                        e.1[a] += c[a] as u64;
                    }
                    e.2 += 1;
                    e.3[label as usize] += 1;
                }
            }
            let boxes: Vec<_> = frame_boxes(&scene, &classes, &r)
                .into_iter()
                .map(|b| serde_json::json!({"instance": b.instance, "class": classes.name(b.class), "bbox": b.bbox, "visible_fraction": b.visible_fraction}))
                .collect();
            boxes_json.push(boxes);
            progress();
        }
        let mut cells: Vec<_> = grid.into_iter().collect();
        cells.sort_unstable_by_key(|(k, _)| *k);
        let number = format!("{:02}", s + 1);
        let mut ply = format!(
            "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar diffuse_red\nproperty uchar diffuse_green\nproperty uchar diffuse_blue\nend_header\n",
            cells.len()
        );
        let mut labels = format!("{}\n", cells.len());
        for (_, (sum, rgb, n, votes)) in &cells {
            let nf = *n as f64;
            let _ = writeln!(
                ply,
                "{:.5} {:.5} {:.5} {} {} {}",
                sum[0] / nf,
                sum[1] / nf,
                sum[2] / nf,
                rgb[0] / *n as u64,
                rgb[1] / *n as u64,
                rgb[2] / *n as u64
            );
            let best = (1..11).max_by_key(|&l| (votes[l], std::cmp::Reverse(l))).unwrap_or(BACKGROUND_LABEL as usize);
            let _ = writeln!(labels, "{best}");
        }
        write(&root.join("pc").join(format!("{number}.ply")), ply)?;
        write(&root.join("pc").join(format!("{number}.label")), labels)?;
        write(&root.join("pc").join(format!("{number}.pose")), poses)?;
        let truth = out.join("truth/rgbd-scenes-v2").join(&scene.name);
        mkdir(&truth)?;
        let gt = serde_json::json!({"scene": scene.name, "seed": scene.seed, "intrinsics": k, "boxes_per_frame": boxes_json});
        write(&truth.join("ground_truth.json"), serde_json::to_string_pretty(&gt).map_err(io::Error::other)?)?;
    }
    Ok(count)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn easy_scene_files_agree_with_each_other() {
        let tmp = std::env::temp_dir().join(format!("countertop-wrgbd-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        assert_eq!(write_easy_scenes(Preset::Tiny, 3, &tmp, || {}).unwrap(), 1);
        let pc = tmp.join("rgbd-scenes-v2/pc");
        let ply = std::fs::read_to_string(pc.join("01.ply")).unwrap();
        let n: usize = ply.lines().find_map(|l| l.strip_prefix("element vertex ")).unwrap().parse().unwrap();
        let labels = std::fs::read_to_string(pc.join("01.label")).unwrap();
        let mut lines = labels.lines();
        assert_eq!(lines.next().unwrap().parse::<usize>().unwrap(), n);
        let labels: Vec<u32> = lines.map(|l| l.parse().unwrap()).collect();
        assert_eq!(labels.len(), n);
        assert!(labels.contains(&TABLE_LABEL) && labels.contains(&BACKGROUND_LABEL));
        let scene = generate_easy(0, 3 + 500, 8);
        assert!((3..=6).contains(&scene.objects.len()));
        for o in &scene.objects {
            let name = scene.library[o.kind.unwrap()].name;
            let l = CATEGORIES.iter().find(|(c, _)| *c == name).unwrap().1;
            assert!(labels.contains(&l), "no point labelled {name}");
        }
        let poses = std::fs::read_to_string(pc.join("01.pose")).unwrap();
        assert_eq!(poses.lines().count(), 8);
        assert!(tmp.join("rgbd-scenes-v2/imgs/scene_01/00007-depth.png").is_file());
        let _ = std::fs::remove_dir_all(&tmp);
    }
}
