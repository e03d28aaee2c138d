//! Files that parse but hold values no camera has: NaN, infinite or 1e300 translations, zero
//! or non-unit quaternions, zero focal lengths, duplicate images. Each must be refused with an
//! error that names the file, the line where there is one, and the bad value; before these
//! checks every one of them loaded and ran to a degraded or empty result.

use countertop_datasets::{colmap, gmu, redwood, tum, washington};
use std::path::Path;

/// A good file and its variants: each variant replaces `from` by `to` in the good file and
/// must fail with an error containing every string of `expect`.
struct Case {
    file: &'static str,
    good: &'static str,
    variants: &'static [(&'static str, &'static str, &'static [&'static str])],
}

fn check(dir: &Path, case: &Case, read: impl Fn(&Path) -> Result<(), String>) -> usize {
    let path = dir.join(case.file);
    std::fs::write(&path, case.good).expect("write");
    if let Err(e) = read(&path) {
        panic!("{}: the good file must load: {e}", case.file);
    }
    let stem = Path::new(case.file).file_name().and_then(|f| f.to_str()).unwrap_or(case.file);
    for (from, to, expect) in case.variants {
        assert!(case.good.contains(from), "{}: {from:?} is not in the good file", case.file);
        std::fs::write(&path, case.good.replacen(from, to, 1)).expect("write");
        match read(&path) {
            Ok(()) => panic!("{}: {from:?} -> {to:?} was accepted", case.file),
            Err(e) => {
                assert!(e.contains(stem), "{}: {from:?} -> {to:?}: the error does not name the file: {e}", case.file);
                for s in *expect {
                    assert!(e.contains(s), "{}: {from:?} -> {to:?}: the error does not say {s:?}: {e}", case.file);
                }
            }
        }
    }
    case.variants.len()
}

const IMAGES_TXT: &str = "# IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME\n\
1 1 0 0 0 0.5 0.25 -1.5 1 rgb_1.png\n\
\n\
2 0.7071068 0 0.7071068 0 1.0 0.0 2.0 1 rgb_2.png\n\
\n";

const CAMERAS_TXT: &str = "# CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]\n1 PINHOLE 640 480 500 510 320 240\n";

#[test]
fn colmap_text_models_refuse_nonsense_poses_and_cameras() {
    let dir = tempfile::tempdir().expect("tempdir");
    let images = Case {
        file: "images.txt",
        good: IMAGES_TXT,
        variants: &[
            ("0.5 0.25 -1.5", "NaN 0.25 -1.5", &["line 2", "tx = NaN"]),
            ("0.5 0.25 -1.5", "0.5 inf -1.5", &["line 2", "ty = inf"]),
            ("1.0 0.0 2.0", "1.0 0.0 1e300", &["line 4", "tz = 1e300"]),
            ("1 1 0 0 0 0.5", "1 0 0 0 0 0.5", &["line 2", "norm 0"]),
            ("1 1 0 0 0 0.5", "1 2 0 0 0 0.5", &["line 2", "norm 2"]),
            ("1 1 0 0 0 0.5", "1 NaN 0 0 0 0.5", &["line 2", "not finite"]),
            ("2 0.7071068", "1 0.7071068", &["line 4", "image id 1 is listed twice"]),
        ],
    };
    let n = check(dir.path(), &images, |p| colmap::read_images(p).map(|_| ()).map_err(|e| e.to_string()));
    // Duplicate names are a property of the model (both formats): read it whole.
    let model_dir = dir.path().join("model");
    std::fs::create_dir_all(&model_dir).expect("mkdir");
    std::fs::write(model_dir.join("cameras.txt"), CAMERAS_TXT).expect("write");
    std::fs::write(model_dir.join("points3D.txt"), "").expect("write");
    std::fs::write(model_dir.join("images.txt"), IMAGES_TXT.replace("1 rgb_2.png", "1 rgb_1.png")).expect("write");
    let e = colmap::read_text_model(&model_dir).expect_err("duplicate names").to_string();
    assert!(e.contains("images.txt") && e.contains("images 1 and 2 have the same name \"rgb_1.png\""), "{e}");
    let cameras = Case {
        file: "cameras.txt",
        good: CAMERAS_TXT,
        variants: &[
            ("500 510", "0 510", &["line 2", "camera 1", "fx = 0"]),
            ("500 510", "500 -510", &["line 2", "fy = -510"]),
            ("500 510", "NaN 510", &["line 2", "fx = NaN"]),
            ("320 240", "inf 240", &["line 2", "cx = inf"]),
            ("640 480", "0 480", &["line 2", "0x480"]),
            (
                "1 PINHOLE 640 480 500 510 320 240\n",
                "1 PINHOLE 640 480 500 510 320 240\n1 PINHOLE 640 480 1 1 1 1\n",
                &["line 3", "camera 1 is listed twice"],
            ),
        ],
    };
    let m = check(dir.path(), &cameras, |p| colmap::read_cameras(p).map(|_| ()).map_err(|e| e.to_string()));
    assert_eq!(n + m, 13);
}

#[test]
fn trajectories_refuse_nonsense_poses() {
    let dir = tempfile::tempdir().expect("tempdir");
    let tum = Case {
        file: "groundtruth.txt",
        good: "# timestamp tx ty tz qx qy qz qw\n1305031102.175304 1.3405 0.6266 1.6575 0.6574 0.6126 -0.2949 -0.3248\n\
1305031102.215304 1.3303 0.6256 1.6464 0.6579 0.6161 -0.2932 -0.3189\n",
        variants: &[
            // Norm 2e-6 passed the old "is it zero" test.
            ("0.6574 0.6126 -0.2949 -0.3248", "0.000001 0.000001 0.000001 0.000001", &["line 2", "has norm 2"]),
            ("0.6579 0.6161 -0.2932 -0.3189", "1.3158 1.2322 -0.5864 -0.6378", &["line 3", "has norm 2"]),
            ("1.3405 0.6266", "NaN 0.6266", &["line 2", "tx", "NaN"]),
            ("1.6464", "1e300", &["line 3", "tz = 1e300"]),
            ("1305031102.175304", "inf", &["line 2", "timestamp", "inf"]),
        ],
    };
    let mut n = check(dir.path(), &tum, |p| tum::read_trajectory(p).map(|_| ()).map_err(|e| e.to_string()));
    let redwood = Case {
        file: "trajectory.log",
        good: "0 0 2\n1 0 0 0.5\n0 1 0 0.25\n0 0 1 -1.0\n0 0 0 1\n1 1 2\n0 -1 0 1.5\n1 0 0 2.0\n0 0 1 0.0\n0 0 0 1\n",
        variants: &[
            ("1 0 0 0.5", "1 0 0 NaN", &["line 2", "NaN"]),
            ("0 0 1 0.0", "0 0 1 1e300", &["line 7", "tz = 1e300"]),
            ("0 1 0 0.25", "0 1 0 -inf", &["line 3", "inf"]),
        ],
    };
    n += check(dir.path(), &redwood, |p| redwood::read_log(p).map(|_| ()).map_err(|e| e.to_string()));
    assert_eq!(n, 8);
}

#[test]
fn washington_pose_files_refuse_zero_and_nan_quaternions() {
    let dir = tempfile::tempdir().expect("tempdir");
    let root = dir.path();
    std::fs::create_dir_all(root.join("pc")).expect("mkdir");
    std::fs::create_dir_all(root.join("imgs/scene_01")).expect("mkdir");
    let ply = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n\
property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n0 0 1 10 20 30\n";
    std::fs::write(root.join("pc/01.ply"), ply).expect("write");
    std::fs::write(root.join("pc/01.label"), "1\n0\n").expect("write");
    let case = Case {
        file: "pc/01.pose",
        good: "1 0 0 0 0.5 0.25 1.0\n0.7071068 0 0.7071068 0 1.0 0.0 2.0\n",
        variants: &[
            ("1 0 0 0 0.5", "0 0 0 0 0.5", &["line 1", "norm 0"]),
            ("0.7071068 0 0.7071068", "NaN 0 0.7071068", &["line 2", "not finite"]),
            ("1.0 0.0 2.0", "1.0 0.0 1e300", &["line 2", "tz = 1e300"]),
        ],
    };
    // Frames are not read (max_frames 0): the poses are read whole first.
    let n = check(root, &case, |_| {
        washington::load_scene(root, "scene_01", Some(0)).map(|_| ()).map_err(|e| e.to_string())
    });
    assert_eq!(n, 3);
}

#[test]
fn gmu_scales_refuse_nonsense() {
    let dir = tempfile::tempdir().expect("tempdir");
    let case = Case {
        file: "scales.txt",
        good: "6.238\n2.6919\n",
        variants: &[
            ("2.6919", "1e300", &["line 2", "scale 1e300"]),
            ("2.6919", "NaN", &["line 2", "scale NaN"]),
            ("2.6919", "0", &["line 2", "scale 0.0"]),
            ("2.6919", "1e-12", &["line 2", "scale 1e-12"]),
        ],
    };
    let n = check(dir.path(), &case, |p| gmu::read_scale(p, 2).map(|_| ()).map_err(|e| e.to_string()));
    assert_eq!(n, 4);
}

#[test]
fn file_lists_cannot_name_files_outside_the_dataset() {
    let dir = tempfile::tempdir().expect("tempdir");
    let case = Case {
        file: "rgb.txt",
        good: "# timestamp filename\n1305031102.175304 rgb/1305031102.175304.png\n1305031102.211214 ./rgb/1305031102.211214.png\n",
        variants: &[
            (
                "rgb/1305031102.175304.png",
                "../../etc/passwd",
                &["line 2", "\"../../etc/passwd\"", "not a path inside the dataset folder"],
            ),
            ("rgb/1305031102.175304.png", "/etc/passwd", &["line 2", "\"/etc/passwd\""]),
            ("./rgb/1305031102.211214.png", "rgb/../../x.png", &["line 3", "rgb/../../x.png"]),
        ],
    };
    let n = check(dir.path(), &case, |p| tum::read_file_list(p).map(|_| ()).map_err(|e| e.to_string()));
    assert_eq!(n, 3);
    std::fs::write(dir.path().join("rgb.txt"), case.good).expect("write");
    let files = tum::read_file_list(&dir.path().join("rgb.txt")).expect("good list");
    assert_eq!(files[1].path, dir.path().join("./rgb/1305031102.211214.png"));
}

/// Boxes a little over the edge are clipped (a warning says by how much); boxes far out,
/// empty or not finite are left out with a warning naming the file and the object. Before,
/// all were kept and lowered recall silently.
#[test]
fn ground_truth_boxes_out_of_the_image_are_clipped_or_left_out_with_a_warning() {
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = dir.path().join("GMU_Kitchens/gmu_scene_001");
    for d in ["Images", "Depths", "Annotations"] {
        std::fs::create_dir_all(scene.join(d)).expect("mkdir");
    }
    image::RgbImage::new(100, 80).save(scene.join("Images/rgb_1.png")).expect("png");
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(100, 80).save(scene.join("Depths/depth_1.png")).expect("png");
    let obj = |name: &str, b: [&str; 4]| {
        format!(
            "<object><name>{name}</name><bndbox><xmin>{}</xmin><ymin>{}</ymin><xmax>{}</xmax><ymax>{}</ymax></bndbox></object>",
            b[0], b[1], b[2], b[3]
        )
    };
    let xml = format!(
        "<annotation><size><width>100</width><height>80</height></size>{}{}{}{}</annotation>",
        obj("pringles_bbq", ["11", "11", "30", "40"]), // inside
        obj("red_bull", ["-1", "11", "40", "82"]),     // 2 px over the left, 2 px over the bottom
        obj("nature_valley_granola_thins_dark_chocolate", ["61", "11", "400", "40"]), // 300 px over
        obj("coca_cola_glass_bottle", ["1", "1", "1e30", "10"]), // 1e30
    );
    std::fs::write(scene.join("Annotations/rgb_1.xml"), xml).expect("xml");
    let (s, notes) = countertop_datasets::gmu::load_scene(dir.path(), &scene, None).expect("loads");
    let boxes = &s.ground_truth.as_ref().expect("ground truth").boxes_per_frame[0];
    let names: Vec<String> = boxes.iter().map(|b| s.classes.name(b.class)).collect();
    assert_eq!(names, ["pringles_bbq", "red_bull"]);
    assert_eq!(boxes[1].bbox, countertop_core::Box2::new(0.0, 10.0, 40.0, 80.0), "clipped to the image");
    let w = notes.warnings.join("\n");
    assert!(w.contains("rgb_1.xml") && w.contains("red_bull") && w.contains("clipped"), "{w}");
    assert!(w.contains("nature_valley_granola_thins_dark_chocolate") && w.contains("left out"), "{w}");
    assert!(w.contains("coca_cola_glass_bottle") && w.contains("left out"), "{w}");
}

#[test]
fn empty_trajectories_are_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    let log = dir.path().join("trajectory.log");
    std::fs::write(&log, "").expect("write");
    let e = redwood::read_log(&log).expect_err("empty").to_string();
    assert!(e.contains("trajectory.log") && e.contains("empty"), "{e}");
    let gt = dir.path().join("groundtruth.txt");
    std::fs::write(&gt, "# timestamp tx ty tz qx qy qz qw\n").expect("write");
    let e = tum::read_trajectory(&gt).expect_err("empty").to_string();
    assert!(e.contains("groundtruth.txt") && e.contains("empty"), "{e}");
}

/// A symlink loop where the scenes should be used to say only "missing ... folders"; the
/// error now names the entries it could not look into and why.
#[cfg(unix)]
#[test]
fn a_symlink_loop_is_named_not_reported_as_missing_folders() {
    let dir = tempfile::tempdir().expect("tempdir");
    let root = dir.path().join("GMU_Kitchens");
    std::fs::create_dir_all(&root).expect("mkdir");
    std::os::unix::fs::symlink(root.join("gmu_scene_002"), root.join("gmu_scene_001")).expect("link");
    std::os::unix::fs::symlink(root.join("gmu_scene_001"), root.join("gmu_scene_002")).expect("link");
    for e in [
        gmu::scene_dirs(dir.path()).expect_err("no scenes").to_string(),
        tum::sequence_dirs(&root).expect_err("no sequences").to_string(),
        redwood::sequence_dirs(&root).expect_err("no sequences").to_string(),
    ] {
        assert!(e.contains("2 entries there cannot be looked into") && e.contains("gmu_scene_001"), "{e}");
        assert!(e.to_lowercase().contains("symbolic links"), "{e}");
    }
}
