//! GMU Kitchens' .mat files (poses, boxes, scales) against scipy-written fixtures
//! (tests/fixtures/make_mat_fixtures.py), and the pose convention conversion.

use countertop_core::camera::KINECT_V2_COLOR_1080P;
use countertop_core::{Box2, Pose};
use countertop_datasets::gmu::{self, AuthorsPose};
use std::path::{Path, PathBuf};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/mat").join(name)
}

fn rot(a: f64, b: f64, c: f64) -> [[f64; 3]; 3] {
    // Rz(c) Ry(b) Rx(a), as the fixture script builds Rw2c.
    let (ca, sa, cb, sb, cc, sc) = (a.cos(), a.sin(), b.cos(), b.sin(), c.cos(), c.sin());
    let rx = [[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]];
    let ry = [[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]];
    let rz = [[cc, -sc, 0.0], [sc, cc, 0.0], [0.0, 0.0, 1.0]];
    let mul = |p: [[f64; 3]; 3], q: [[f64; 3]; 3]| -> [[f64; 3]; 3] {
        std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| p[i][k] * q[k][j]).sum()))
    };
    mul(mul(rz, ry), rx)
}

/// The values make_mat_fixtures.py wrote.
fn expected_entries() -> Vec<AuthorsPose> {
    ["rgb_5.png", "rgb_1.png", "rgb_3.png", "rgb_9.png"]
        .iter()
        .enumerate()
        .map(|(i, n)| {
            let fi = i as f64;
            AuthorsPose {
                img_name: n.to_string(),
                frame_number: gmu::image_number(n),
                r_w2c: rot(0.1 * (fi + 1.0), -0.2 + 0.05 * fi, 0.3 * fi),
                t_w2c: [0.5 * fi, -1.0 + 0.25 * fi, 2.0],
            }
        })
        .collect()
}

fn assert_same_entries(got: &[AuthorsPose], want: &[AuthorsPose]) {
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(want) {
        assert_eq!(g.img_name, w.img_name);
        assert_eq!(g.frame_number, w.frame_number);
        for a in 0..3 {
            assert!((g.t_w2c[a] - w.t_w2c[a]).abs() < 1e-12);
            for b in 0..3 {
                assert!((g.r_w2c[a][b] - w.r_w2c[a][b]).abs() < 1e-12, "{g:?} vs {w:?}");
            }
        }
    }
}

#[test]
fn pose_file_layouts_give_the_same_cameras() {
    let want = expected_entries();
    let five = gmu::read_poses(&fixture("gmu_pose_5fields.mat")).expect("5 fields");
    assert_same_entries(&five.entries, &want);
    assert!(five.variant.contains("by name") && five.variant.contains("with the leading field"), "{}", five.variant);
    let four = gmu::read_poses(&fixture("gmu_pose_4fields.mat")).expect("4 fields");
    assert_same_entries(&four.entries, &want);
    assert!(four.variant.contains("without the leading field"), "{}", four.variant);
    let odd = gmu::read_poses(&fixture("gmu_pose_unnamed.mat")).expect("unnamed");
    assert_same_entries(&odd.entries, &want);
    assert!(odd.variant.contains("by shape"), "{}", odd.variant);
    assert_eq!(gmu::image_number("C:\\data\\rgb_17.png"), Some(17));
    assert_eq!(gmu::image_number("rgb_17"), Some(17));
}

fn check_projection(r: [[f64; 3]; 3], t: [f64; 3]) {
    let k = KINECT_V2_COLOR_1080P;
    let (pose, mirrored) = gmu::pose_from_authors(r, t, None);
    // Points given in the authors' camera frame, taken to their world: world = R'(c - T).
    for c in [[0.3, -0.2, 2.0], [-1.0, 0.4, 3.5], [0.0, 0.0, 1.0], [0.9, 0.5, 1.2]] {
        let w: [f64; 3] = std::array::from_fn(|j| (0..3).map(|i| r[i][j] * (c[i] - t[i])).sum());
        let theirs = gmu::authors_project(&r, &t, &k, w).expect("in front");
        let ours = k
            .project(pose.inverse().transform_point(gmu::world_point_from_authors(w, mirrored, None)))
            .expect("in front");
        // Intrinsics::project gives countertop's pixel convention: OpenCV's plus half a pixel.
        assert!(
            (ours[0] - (theirs[0] + 0.5)).abs() < 1e-6 && (ours[1] - (theirs[1] + 0.5)).abs() < 1e-6,
            "{ours:?} {theirs:?}"
        );
    }
}

#[test]
fn converted_pose_projects_like_the_authors_code() {
    for e in expected_entries() {
        let (_, mirrored) = gmu::pose_from_authors(e.r_w2c, e.t_w2c, None);
        assert!(mirrored, "a proper Rw2c needs the world mirrored");
        check_projection(e.r_w2c, e.t_w2c);
        // An improper Rw2c (x already flipped in the file): no world mirror needed.
        let mut r = e.r_w2c;
        r[0] = r[0].map(|v| -v);
        assert!(!gmu::pose_from_authors(r, e.t_w2c, None).1);
        check_projection(r, e.t_w2c);
    }
}

#[test]
fn scale_makes_poses_metric_consistently_with_the_authors_backprojection() {
    // A metric scene: camera (R, T_m) and a point in metres; SfM units are `s` times metres.
    let s = 6.238;
    let r = rot(0.2, -0.4, 0.7);
    let t_m = [0.3, -0.1, 1.5];
    let w_m = [0.25, 0.4, 1.1];
    let t_sfm = t_m.map(|v| v * s);
    let w_sfm = w_m.map(|v| v * s);
    let k = KINECT_V2_COLOR_1080P;
    // What the sensor gives: the pixel (authors' projection is scale-free) and depth in mm.
    let [u, v] = gmu::authors_project(&r, &t_sfm, &k, w_sfm).expect("in front");
    let cam_m: [f64; 3] = std::array::from_fn(|a| (0..3).map(|b| r[a][b] * w_m[b]).sum::<f64>() + t_m[a]);
    let depth_mm = cam_m[2] * 1000.0;
    // The authors' back-projection (FORMATS.md) recovers the SfM-unit world point.
    let z = depth_mm / 1000.0 * s;
    let p = [-(u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z];
    let back: [f64; 3] = std::array::from_fn(|j| (0..3).map(|i| r[i][j] * (p[i] - t_sfm[i])).sum());
    for a in 0..3 {
        assert!((back[a] - w_sfm[a]).abs() < 1e-9);
    }
    // Ours: the file's pose with the scale, our back-projection of the same pixel at depth_m.
    for sign in [1.0, -1.0] {
        let (pose, mirrored) = gmu::pose_from_authors(r, t_sfm, Some(sign * s));
        let d = depth_mm / 1000.0;
        let ours_cam = [(u - k.cx) * d / k.fx, (v - k.cy) * d / k.fy, d];
        let ours_world = pose.transform_point(ours_cam);
        let want = gmu::world_point_from_authors(w_sfm, mirrored, Some(s));
        for a in 0..3 {
            assert!((ours_world[a] - want[a]).abs() < 1e-9, "{ours_world:?} vs {want:?}");
            // Metric: the point is at its metric coordinates (mirrored in x).
            assert!((want[a] - w_m[a] * if mirrored && a == 0 { -1.0 } else { 1.0 }).abs() < 1e-12);
        }
        // The camera centre is metres away from the point, as in the metric scene.
        let dist = |p: [f64; 3], q: [f64; 3]| (0..3).map(|i| (p[i] - q[i]).powi(2)).sum::<f64>().sqrt();
        let dist_m = dist(cam_m, [0.0; 3]);
        assert!((dist(pose.center(), ours_world) - dist_m).abs() < 1e-9);
    }
}

#[test]
fn box_file_reads_entries_in_order() {
    let b = gmu::read_boxes(&fixture("gmu_boxes.mat")).expect("boxes");
    assert_eq!(b.iter().map(Vec::len).collect::<Vec<_>>(), vec![2, 0, 1, 1]);
    assert_eq!(b[0][0].category, "pringles_bbq");
    assert_eq!(b[0][0].label, Some(10));
    // top 11, left 21, bottom 40, right 60 (1-based inclusive).
    assert_eq!(b[0][0].bbox, Box2::from_one_based_inclusive(21.0, 11.0, 60.0, 40.0));
    assert_eq!(b[2][0].bbox, Box2::new(2.0, 1.0, 25.0, 20.0));
}

/// A GMU_Kitchens folder with scene `dir_name`, images rgb_1, rgb_3, rgb_5 (64x48: the boxes fit), depth.
fn scene_folder(tmp: &Path, dir_name: &str) -> PathBuf {
    let root = tmp.join("GMU_Kitchens");
    let scene = root.join(dir_name);
    std::fs::create_dir_all(scene.join("Images")).expect("mkdir");
    std::fs::create_dir_all(scene.join("Depths")).expect("mkdir");
    for n in [1, 3, 5] {
        image::RgbImage::from_pixel(64, 48, image::Rgb([n as u8, 2, 3]))
            .save(scene.join(format!("Images/rgb_{n}.png")))
            .expect("png");
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(64, 48, image::Luma([1000 + n]))
            .save(scene.join(format!("Depths/depth_{n}.png")))
            .expect("png");
    }
    scene
}

fn copy(from: &str, to: &Path) {
    std::fs::create_dir_all(to.parent().expect("parent")).expect("mkdir");
    std::fs::copy(fixture(from), to).expect("copy");
}

fn pose_of(scene: &countertop_core::Scene, name: &str) -> Option<Pose> {
    scene.frames.iter().find(|f| f.name == name).and_then(|f| f.world_from_camera)
}

#[test]
fn load_scene_uses_pose_box_and_scale_files() {
    let tmp = tempfile::tempdir().expect("tmp");
    let scene_dir = scene_folder(tmp.path(), "gmu_scene_001");
    let info = tmp.path().join("GMU_Kitchens/gmu-kitchens_info");
    copy("gmu_pose_5fields.mat", &info.join("scene_pose_info/scene_1_reconstruct_info_frame_sort.mat"));
    copy("gmu_boxes.mat", &info.join("scene_annotation/bboxes/gmu_scene_001_annotated_bboxes.mat"));
    std::fs::write(tmp.path().join("GMU_Kitchens/scales.txt"), "-6.238\n2.6919\n").expect("scales");
    let (scene, notes) = gmu::load_scene(tmp.path(), &scene_dir, None).expect("load");
    let all = format!("{notes:?}");
    assert!(all.contains("with the leading field"), "{all}");
    assert!(all.contains("scale 6.238") && all.contains("negative"), "{all}");
    assert!(all.contains("1 entries name no loaded image"), "{all}");
    assert!(all.contains("boxes from"), "{all}");
    // Joined on imgName: entry 1 is rgb_5, entry 2 rgb_1, entry 3 rgb_3.
    let e = expected_entries();
    for (i, name) in [(0, "rgb_5"), (1, "rgb_1"), (2, "rgb_3")] {
        let want = gmu::pose_from_authors(e[i].r_w2c, e[i].t_w2c, Some(6.238)).0;
        let got = pose_of(&scene, name).expect("posed");
        assert!((got.0.to_homogeneous() - want.0.to_homogeneous()).abs().max() < 1e-9, "{name}");
    }
    assert!(scene.poses_metric, "a scale from scales.txt makes the poses metric");
    let gt = scene.ground_truth.as_ref().expect("boxes");
    let names: Vec<&str> = scene.frames.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, vec!["rgb_1", "rgb_3", "rgb_5"]);
    assert_eq!(gt.boxes_per_frame[0].len(), 0);
    assert_eq!(gt.boxes_per_frame[1].len(), 1);
    assert_eq!(scene.classes.name(gt.boxes_per_frame[1][0].class), "hunts_sauce");
    assert_eq!(gt.boxes_per_frame[1][0].bbox, Box2::from_one_based_inclusive(3.0, 2.0, 25.0, 20.0));
    let five: Vec<String> = gt.boxes_per_frame[2].iter().map(|b| scene.classes.name(b.class)).collect();
    assert_eq!(five, vec!["pringles_bbq", "red_bull"]);
}

#[test]
fn load_scene_shifted_layout_without_scale_and_voc_preferred() {
    let tmp = tempfile::tempdir().expect("tmp");
    // Scene 12: no scales.txt and no published scale.
    let scene_dir = scene_folder(tmp.path(), "gmu_scene_012");
    let info = tmp.path().join("GMU_Kitchens/gmu-kitchens_info");
    copy("gmu_pose_4fields.mat", &info.join("scene_pose_info/gmu_scene_012_reconstruct_info_frame_sort.mat"));
    copy("gmu_boxes.mat", &info.join("scene_annotation/bboxes/scene_12_annotated_bboxes.mat"));
    std::fs::create_dir_all(scene_dir.join("Annotations")).expect("mkdir");
    std::fs::write(
        scene_dir.join("Annotations/rgb_3.xml"),
        "<annotation><object><name>red_bull</name><bndbox><xmin>1</xmin><ymin>1</ymin><xmax>4</xmax><ymax>4</ymax></bndbox></object></annotation>",
    )
    .expect("xml");
    let (scene, notes) = gmu::load_scene(tmp.path(), &scene_dir, None).expect("load");
    let all = format!("{notes:?}");
    assert!(all.contains("without the leading field"), "{all}");
    assert!(all.contains("SfM units"), "{all}");
    // ... and the scene says so, so that the `dataset` pose source does not call them metres.
    assert!(!scene.poses_metric);
    assert!(all.contains("VOC XML used"), "{all}");
    let e = expected_entries();
    let want = gmu::pose_from_authors(e[2].r_w2c, e[2].t_w2c, None).0;
    let got = pose_of(&scene, "rgb_3").expect("posed");
    assert!((got.0.to_homogeneous() - want.0.to_homogeneous()).abs().max() < 1e-9);
    let gt = scene.ground_truth.expect("voc");
    assert_eq!(gt.boxes_per_frame.iter().map(Vec::len).collect::<Vec<_>>(), vec![0, 1, 0]);
}

#[test]
fn load_scene_without_mat_files_keeps_frames_unposed() {
    let tmp = tempfile::tempdir().expect("tmp");
    let scene_dir = scene_folder(tmp.path(), "gmu_scene_003");
    let (scene, notes) = gmu::load_scene(tmp.path(), &scene_dir, None).expect("load");
    assert!(scene.frames.iter().all(|f| f.world_from_camera.is_none()));
    assert!(scene.ground_truth.is_none());
    assert!(format!("{notes:?}").contains("no pose file"));
}

#[test]
fn load_scene_without_scales_txt_uses_the_published_scale() {
    let tmp = tempfile::tempdir().expect("tmp");
    let scene_dir = scene_folder(tmp.path(), "gmu_scene_002");
    let info = tmp.path().join("GMU_Kitchens/gmu-kitchens_info");
    copy("gmu_pose_unnamed.mat", &info.join("scene_pose_info/scene_2_reconstruct_info_frame_sort.mat"));
    let (scene, notes) = gmu::load_scene(tmp.path(), &scene_dir, None).expect("load");
    let all = format!("{notes:?}");
    assert!(all.contains("used 2.6919") && all.contains("by shape"), "{all}");
    let e = expected_entries();
    let want = gmu::pose_from_authors(e[1].r_w2c, e[1].t_w2c, Some(2.6919)).0;
    let got = pose_of(&scene, "rgb_1").expect("posed");
    assert!((got.0.to_homogeneous() - want.0.to_homogeneous()).abs().max() < 1e-9);
}

#[test]
fn object_segments_are_read_into_the_poses_world() {
    let tmp = tempfile::tempdir().expect("tmp");
    let scene_dir = scene_folder(tmp.path(), "gmu_scene_001");
    let info = tmp.path().join("GMU_Kitchens/gmu-kitchens_info");
    copy("gmu_pose_5fields.mat", &info.join("scene_pose_info/scene_1_reconstruct_info_frame_sort.mat"));
    std::fs::write(tmp.path().join("GMU_Kitchens/scales.txt"), "6.238\n").expect("scales");
    let objects = info.join("scene_annotation/objects3D/gmu_scene_001");
    std::fs::create_dir_all(&objects).expect("mkdir");
    let ply = |pts: &[[f32; 3]]| {
        let mut s = format!(
            "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
            pts.len()
        );
        for p in pts {
            s += &format!("{} {} {}\n", p[0], p[1], p[2]);
        }
        s
    };
    let pts = [[0.5f32, -0.25, 2.0], [0.75, 0.0, 2.5]];
    std::fs::write(objects.join("object11.ply"), ply(&pts)).expect("ply");
    std::fs::write(objects.join("object42.ply"), ply(&pts)).expect("ply");
    let (scene, notes) = gmu::load_scene(tmp.path(), &scene_dir, None).expect("load");
    let gt = scene.ground_truth.as_ref().expect("segments are ground truth");
    assert_eq!(gt.objects.len(), 1, "{notes:?}");
    let o = &gt.objects[0];
    assert_eq!(scene.classes.name(o.class), countertop_core::classes::BIGBIRD_OBJECTS[10]);
    // The same world as the poses: mirrored as they are, in metres by the same scale.
    let e = expected_entries();
    let mirrored = gmu::pose_from_authors(e[0].r_w2c, e[0].t_w2c, Some(6.238)).1;
    for (got, p) in o.segment_in_world_m.iter().zip(pts) {
        let want = gmu::world_point_from_authors(p.map(|v| v as f64), mirrored, Some(6.238));
        for a in 0..3 {
            assert!((got[a] as f64 - want[a]).abs() < 1e-6, "{got:?} vs {want:?}");
        }
    }
    assert!(notes.warnings.iter().any(|w| w.contains("object42.ply") && w.contains("ID 42")), "{notes:?}");
    // Without a pose file the segments' frame is unknown: left out, said so.
    std::fs::remove_file(info.join("scene_pose_info/scene_1_reconstruct_info_frame_sort.mat")).expect("rm");
    let (scene, notes) = gmu::load_scene(tmp.path(), &scene_dir, None).expect("load");
    assert!(scene.ground_truth.is_none_or(|g| g.objects.is_empty()));
    assert!(notes.warnings.iter().any(|w| w.contains("no pose file")), "{notes:?}");
}
