//! TUM RGB-D sequences:
//!
//! ```text
//! rgbd_dataset_freiburg<k>_<name>/rgb.txt          `timestamp filename` per line (`rgb/<t>.png`)
//! rgbd_dataset_freiburg<k>_<name>/depth.txt        `timestamp filename` (`depth/<t>.png`)
//! rgbd_dataset_freiburg<k>_<name>/groundtruth.txt  `timestamp tx ty tz qx qy qz qw`, camera to world
//! ```
//!
//! `#` starts a comment line. Depth PNGs are 16-bit, 5000 units per metre, registered to the
//! colour camera. Colour, depth and ground truth have their own clocks; they are associated
//! as TUM's `associate.py` does: every pair closer than a maximum difference (default
//! 0.02 s) is a candidate, candidates are taken closest first, and each timestamp is used at
//! most once.
//!
//! The camera is not in the files: TUM publishes default intrinsics per Freiburg sensor
//! ([`freiburg_intrinsics`]), chosen here from the folder name `rgbd_dataset_freiburg<k>_...`
//! (with a note), or given by the caller.

use crate::gmu::LoadNotes;
use crate::{DatasetError, read_text};
use countertop_core::{ClassSet, Distortion, Frame, FrameSource, Intrinsics, Pose, Scene};
use std::path::{Path, PathBuf};

/// TUM depth PNGs: units per metre.
pub const DEPTH_UNITS_PER_M: f32 = 5000.0;

/// associate.py's default maximum timestamp difference, seconds.
pub const DEFAULT_MAX_TIME_DIFFERENCE_S: f64 = 0.02;

/// One pose of a trajectory file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedPose {
    /// Seconds (the file's clock).
    pub timestamp: f64,
    /// Camera to world.
    pub world_from_camera: Pose,
}

/// One line of `rgb.txt` / `depth.txt`.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedFile {
    /// Seconds.
    pub timestamp: f64,
    /// The file as the list names it, joined to the list's folder.
    pub path: PathBuf,
}

/// The data lines of a TUM text file: `(1-based line number, fields)`; comments and blank
/// lines skipped.
fn data_lines(text: &str) -> impl Iterator<Item = (usize, Vec<&str>)> {
    text.lines().enumerate().filter_map(|(n, l)| {
        let l = l.trim();
        (!l.is_empty() && !l.starts_with('#')).then(|| (n + 1, l.split_whitespace().collect()))
    })
}

/// Parse one number of a line, naming the field when it is not one.
pub(crate) fn number(path: &Path, line: usize, field: &str, s: &str) -> Result<f64, DatasetError> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(DatasetError::format(path, Some(line), format!("{field}: {s:?} is not a finite number"))),
    }
}

/// Read a TUM trajectory (`groundtruth.txt`, or an estimate in the same format):
/// `timestamp tx ty tz qx qy qz qw` per line, camera to world. The quaternion is normalised
/// (files carry four to six digits); a zero quaternion is an error.
pub fn read_trajectory(path: &Path) -> Result<Vec<TimedPose>, DatasetError> {
    const FIELDS: [&str; 8] = ["timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"];
    let text = read_text(path)?;
    let mut out = Vec::new();
    for (line, f) in data_lines(&text) {
        if f.len() != 8 {
            return Err(DatasetError::format(
                path,
                Some(line),
                format!("{} fields, expected 8 (timestamp tx ty tz qx qy qz qw)", f.len()),
            ));
        }
        let mut v = [0.0; 8];
        for (k, s) in f.iter().enumerate() {
            v[k] = number(path, line, FIELDS[k], s)?;
        }
        if !v[0].is_finite() {
            return Err(DatasetError::format(path, Some(line), format!("timestamp {} is not finite", v[0])));
        }
        // The file's order is x y z w; Pose takes w x y z.
        let pose = Pose::try_from_quaternion_translation([v[7], v[4], v[5], v[6]], [v[1], v[2], v[3]])
            .map_err(|e| DatasetError::format(path, Some(line), e))?;
        out.push(TimedPose { timestamp: v[0], world_from_camera: pose });
    }
    if out.is_empty() {
        return Err(DatasetError::format(
            path,
            None,
            "no poses: the trajectory is empty (expected `timestamp tx ty tz qx qy qz qw` lines)",
        ));
    }
    Ok(out)
}

/// Write a TUM trajectory file (`timestamp tx ty tz qx qy qz qw`), with a header comment.
pub fn write_trajectory(path: &Path, poses: &[TimedPose]) -> Result<(), DatasetError> {
    let mut s = String::from("# timestamp tx ty tz qx qy qz qw (camera to world), written by countertop\n");
    for p in poses {
        let t = p.world_from_camera.center();
        let [w, x, y, z] = p.world_from_camera.quaternion_wxyz();
        s.push_str(&format!("{} {} {} {} {x} {y} {z} {w}\n", p.timestamp, t[0], t[1], t[2]));
    }
    std::fs::write(path, s).map_err(|e| DatasetError::Io { path: path.to_owned(), message: e.to_string() })
}

/// Read `rgb.txt` or `depth.txt`: `timestamp filename` per line, the file relative to the
/// list's folder.
pub fn read_file_list(path: &Path) -> Result<Vec<TimedFile>, DatasetError> {
    let text = read_text(path)?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut out = Vec::new();
    for (line, f) in data_lines(&text) {
        if f.len() != 2 {
            return Err(DatasetError::format(
                path,
                Some(line),
                format!("{} fields, expected 2 (timestamp filename)", f.len()),
            ));
        }
        let file = crate::confined(dir, f[1]).map_err(|m| DatasetError::format(path, Some(line), m))?;
        out.push(TimedFile { timestamp: number(path, line, "timestamp", f[0])?, path: file });
    }
    if out.is_empty() {
        return Err(DatasetError::format(
            path,
            None,
            "no files listed (empty, or comments only): expected `timestamp filename` lines",
        ));
    }
    Ok(out)
}

/// Associate two lists of timestamps as TUM's `associate.py` does (with `offset = 0`):
/// candidate pairs `(a, b)` with `|a - b| < max_difference`, taken in order of increasing
/// difference, each index used once. Returns `(index in first, index in second)` sorted by
/// the first index.
///
/// Unlike associate.py, candidates are found by binary search in the sorted second list,
/// not by trying all pairs (same result, without the quadratic memory).
pub fn associate(first: &[f64], second: &[f64], max_difference: f64) -> Vec<(usize, usize)> {
    let mut order: Vec<usize> = (0..second.len()).collect();
    order.sort_by(|&a, &b| second[a].total_cmp(&second[b]));
    let sorted: Vec<f64> = order.iter().map(|&i| second[i]).collect();
    let mut candidates = Vec::new();
    for (i, &a) in first.iter().enumerate() {
        let start = sorted.partition_point(|&b| b <= a - max_difference);
        for (k, &b) in sorted.iter().enumerate().skip(start) {
            if b >= a + max_difference {
                break;
            }
            let d = (a - b).abs();
            if d < max_difference {
                candidates.push((d, i, order[k]));
            }
        }
    }
    // Ties broken by the timestamps, as Python's tuple sort does.
    candidates.sort_by(|x, y| {
        x.0.total_cmp(&y.0).then(first[x.1].total_cmp(&first[y.1])).then(second[x.2].total_cmp(&second[y.2]))
    });
    let mut used_a = vec![false; first.len()];
    let mut used_b = vec![false; second.len()];
    let mut out = Vec::new();
    for (_, i, j) in candidates {
        if !used_a[i] && !used_b[j] {
            used_a[i] = true;
            used_b[j] = true;
            out.push((i, j));
        }
    }
    out.sort_unstable();
    out
}

/// TUM's published default intrinsics of the Freiburg `k` sensor (1, 2 or 3) at 640x480,
/// from the dataset's "file formats" page. fr1 and fr2 have Brown–Conrady distortion
/// (`d0..d4 = k1 k2 p1 p2 k3`); fr3's images are already undistorted.
pub fn freiburg_intrinsics(k: u8) -> Option<Intrinsics> {
    let (fx, fy, cx, cy, d) = match k {
        1 => (517.3, 516.5, 318.6, 255.3, [0.2624, -0.9531, -0.0054, 0.0026, 1.1633]),
        2 => (520.9, 521.0, 325.1, 249.7, [0.2312, -0.7849, -0.0033, -0.0001, 0.9172]),
        3 => (535.4, 539.2, 320.1, 247.6, [0.0; 5]),
        _ => return None,
    };
    let distortion = if d == [0.0; 5] {
        Distortion::None
    } else {
        Distortion::BrownConrady { k1: d[0], k2: d[1], p1: d[2], p2: d[3], k3: d[4] }
    };
    Some(Intrinsics { width: 640, height: 480, fx, fy, cx, cy, distortion })
}

/// The Freiburg sensor number in a folder name `rgbd_dataset_freiburg<k>_...`.
pub fn freiburg_of(name: &str) -> Option<u8> {
    let rest = name.split("freiburg").nth(1)?;
    let k = rest.chars().next()?.to_digit(10)?;
    (1..=3).contains(&k).then_some(k as u8)
}

/// How to load a sequence.
#[derive(Debug, Clone)]
pub struct TumOptions {
    /// Largest timestamp difference (seconds) for colour–depth and colour–pose pairs.
    pub max_time_difference_s: f64,
    /// The colour camera; `None` picks the Freiburg default from the folder name.
    pub intrinsics: Option<Intrinsics>,
    /// Keep only the first this many associated frames.
    pub max_frames: Option<usize>,
}

impl Default for TumOptions {
    fn default() -> Self {
        Self { max_time_difference_s: DEFAULT_MAX_TIME_DIFFERENCE_S, intrinsics: None, max_frames: None }
    }
}

/// The sequence folders under `path`: `path` itself when it holds `rgb.txt`, else its
/// sub-folders that do, sorted by name.
pub fn sequence_dirs(path: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    if path.join("rgb.txt").is_file() {
        return Ok(vec![path.to_path_buf()]);
    }
    let rd = std::fs::read_dir(path).map_err(|e| DatasetError::Io { path: path.to_owned(), message: e.to_string() })?;
    let mut dirs: Vec<PathBuf> =
        rd.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.join("rgb.txt").is_file()).collect();
    dirs.sort();
    if dirs.is_empty() {
        return Err(DatasetError::Missing {
            path: path.to_owned(),
            what: format!(
                "rgb.txt, or sequence folders holding rgb.txt (the TUM RGB-D layout){}",
                crate::unreachable_entries(path)
            ),
        });
    }
    Ok(dirs)
}

/// Load one sequence folder: colour and depth associated by timestamp, each frame named by
/// its colour timestamp as the list spells it, with the ground-truth pose nearest in time
/// (within the same maximum difference) where `groundtruth.txt` has one.
pub fn load_sequence(dir: &Path, opts: &TumOptions) -> Result<(Scene, LoadNotes), DatasetError> {
    let mut notes = LoadNotes::default();
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    if opts.max_time_difference_s.is_nan() || opts.max_time_difference_s <= 0.0 {
        return Err(DatasetError::Format {
            path: dir.to_owned(),
            line: None,
            message: format!("max_time_difference_s is {}, expected > 0", opts.max_time_difference_s),
        });
    }
    let rgb_list = dir.join("rgb.txt");
    let depth_list = dir.join("depth.txt");
    for p in [&rgb_list, &depth_list] {
        if !p.is_file() {
            return Err(DatasetError::Missing { path: p.clone(), what: "the TUM timestamp list".into() });
        }
    }
    let rgb = read_file_list(&rgb_list)?;
    let depth = read_file_list(&depth_list)?;
    // The frame name is the colour timestamp as written (the colour file's stem).
    let rgb_names: Vec<String> = rgb
        .iter()
        .map(|f| f.path.file_stem().map_or_else(|| f.timestamp.to_string(), |s| s.to_string_lossy().into_owned()))
        .collect();
    let ts = |v: &[TimedFile]| v.iter().map(|f| f.timestamp).collect::<Vec<_>>();
    let pairs = associate(&ts(&rgb), &ts(&depth), opts.max_time_difference_s);
    notes.found.push(format!(
        "{name}: {} colour, {} depth images; {} associated within {} s",
        rgb.len(),
        depth.len(),
        pairs.len(),
        opts.max_time_difference_s
    ));
    if pairs.len() < rgb.len() {
        notes.warnings.push(format!(
            "{} colour images have no depth within {} s; left out",
            rgb.len() - pairs.len(),
            opts.max_time_difference_s
        ));
    }
    let mut pairs = pairs;
    if let Some(m) = opts.max_frames {
        pairs.truncate(m);
    }
    if pairs.is_empty() {
        return Err(DatasetError::Missing {
            path: depth_list,
            what: format!("depth images within {} s of the colour images", opts.max_time_difference_s),
        });
    }
    // Poses.
    let gt_path = dir.join("groundtruth.txt");
    let mut poses: Vec<Option<Pose>> = vec![None; pairs.len()];
    if gt_path.is_file() {
        let gt = read_trajectory(&gt_path)?;
        let frame_ts: Vec<f64> = pairs.iter().map(|&(i, _)| rgb[i].timestamp).collect();
        let gt_ts: Vec<f64> = gt.iter().map(|p| p.timestamp).collect();
        let m = associate(&frame_ts, &gt_ts, opts.max_time_difference_s);
        for &(f, g) in &m {
            poses[f] = Some(gt[g].world_from_camera);
        }
        notes.found.push(format!("{}: {} of {} frames have a pose", gt_path.display(), m.len(), pairs.len()));
    } else {
        notes.found.push(format!("no {}: frames have no pose", gt_path.display()));
    }
    // The camera.
    let first = &rgb[pairs[0].0].path;
    let (w, h) = image::image_dimensions(first).map_err(|e| DatasetError::Format {
        path: first.clone(),
        line: None,
        message: format!("not a readable image: {e}"),
    })?;
    let k = match &opts.intrinsics {
        Some(k) => {
            notes.found.push("intrinsics given by the configuration".into());
            k.clone()
        }
        None => {
            let fr = freiburg_of(&name).ok_or_else(|| DatasetError::Format {
                path: dir.to_owned(),
                line: None,
                message:
                    "the folder name does not say the sensor (rgbd_dataset_freiburg<1|2|3>_...): give the intrinsics"
                        .into(),
            })?;
            notes.found.push(format!("intrinsics: TUM's Freiburg {fr} defaults (from the folder name)"));
            freiburg_intrinsics(fr).ok_or_else(|| DatasetError::format(dir, None, "no Freiburg intrinsics"))?
        }
    };
    let k = if (k.width, k.height) != (w, h) {
        notes.found.push(format!("intrinsics are for {}x{}, images are {w}x{h}: scaled", k.width, k.height));
        k.scaled_to(w, h)
    } else {
        k
    };
    let frames = pairs
        .iter()
        .zip(poses)
        .map(|(&(i, j), pose)| Frame {
            name: rgb_names[i].clone(),
            intrinsics: k.clone(),
            world_from_camera: pose,
            source: FrameSource::Files {
                color_path: rgb[i].path.clone(),
                depth_path: depth[j].path.clone(),
                depth_units_per_m: DEPTH_UNITS_PER_M,
                depth_encoding: Default::default(),
            },
        })
        .collect();
    let scene = Scene {
        name,
        frames,
        classes: ClassSet::default(),
        ground_truth: None,
        sparse: None,
        source_dir: Some(dir.to_path_buf()),
        poses_metric: true,
    };
    Ok((scene, notes))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png(path: &Path, w: u32, h: u32, depth: bool) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        if depth {
            image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(w, h, image::Luma([5000])).save(path).unwrap();
        } else {
            image::RgbImage::from_pixel(w, h, image::Rgb([10, 20, 30])).save(path).unwrap();
        }
    }

    /// A sequence at 32x24 with colour at 0.0, 0.1, 0.2, 0.3; depth at 0.005, 0.11, 0.29
    /// (0.2 has none within 0.02 s) and ground truth at 0.001, 0.1005, 0.315.
    fn sequence(root: &Path) -> PathBuf {
        let dir = root.join("rgbd_dataset_freiburg2_desk");
        let mut rgb = String::from("# color images\n# file: 'x.bag'\n# timestamp filename\n");
        for t in ["0.000000", "0.100000", "0.200000", "0.300000"] {
            rgb.push_str(&format!("{t} rgb/{t}.png\n"));
            png(&dir.join(format!("rgb/{t}.png")), 32, 24, false);
        }
        let mut depth = String::from("# depth maps\n");
        for t in ["0.005000", "0.110000", "0.290000"] {
            depth.push_str(&format!("{t} depth/{t}.png\n"));
            png(&dir.join(format!("depth/{t}.png")), 32, 24, true);
        }
        std::fs::write(dir.join("rgb.txt"), rgb).unwrap();
        std::fs::write(dir.join("depth.txt"), depth).unwrap();
        // 90 degrees about z: (qx qy qz qw) = (0 0 sin45 cos45).
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let gt = format!(
            "# ground truth trajectory\n# timestamp tx ty tz qx qy qz qw\n0.001 1 2 3 0 0 {s} {s}\n0.1005 4 5 6 0 0 0 1\n0.315 7 8 9 1 0 0 0\n"
        );
        std::fs::write(dir.join("groundtruth.txt"), gt).unwrap();
        dir
    }

    #[test]
    fn association_matches_associate_py() {
        // Candidates (< 0.02): (0.1, 0.09) 0.01 and (0.1, 0.105) 0.005; the closer wins and
        // 0.09 has no other partner.
        let a = [0.0, 0.1, 0.2];
        let b = [0.09, 0.105, 0.5];
        assert_eq!(associate(&a, &b, 0.02), vec![(1, 1)]);
        let a = [0.0, 0.1, 0.11];
        let b = [0.105, 0.12];
        // Candidates: (0.1,0.105) 0.005, (0.11,0.105) 0.005, (0.11,0.12) 0.01, (0.1,0.12) 0.02 (not < 0.02).
        // Tie at 0.005 broken by the first timestamp: 0.1 takes 0.105, then 0.11 takes 0.12.
        assert_eq!(associate(&a, &b, 0.02), vec![(1, 0), (2, 1)]);
        // Unsorted input is fine; indices refer to the input order.
        assert_eq!(associate(&[0.3, 0.0], &[0.001, 0.299], 0.02), vec![(0, 1), (1, 0)]);
    }

    #[test]
    fn loads_a_sequence_with_poses_and_freiburg_intrinsics() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = sequence(tmp.path());
        let (scene, notes) = load_sequence(&dir, &TumOptions::default()).unwrap();
        let names: Vec<&str> = scene.frames.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["0.000000", "0.100000", "0.300000"]);
        match &scene.frames[1].source {
            FrameSource::Files { color_path, depth_path, depth_units_per_m, .. } => {
                assert_eq!(color_path, &dir.join("rgb/0.100000.png"));
                assert_eq!(depth_path, &dir.join("depth/0.110000.png"));
                assert_eq!(*depth_units_per_m, 5000.0);
            }
            FrameSource::InMemory(_) => panic!("expected files"),
        }
        // fr2 defaults, scaled from 640x480 to 32x24.
        let k = &scene.frames[0].intrinsics;
        assert_eq!((k.width, k.height), (32, 24));
        assert!((k.fx - 520.9 / 20.0).abs() < 1e-9 && (k.fy - 521.0 / 20.0).abs() < 1e-9);
        assert!((k.cx - ((325.1 + 0.5) / 20.0 - 0.5)).abs() < 1e-9);
        assert!(matches!(k.distortion, Distortion::BrownConrady { k1, .. } if k1 == 0.2312));
        assert!(notes.found.iter().any(|n| n.contains("Freiburg 2")));
        // Frame 0: translation (1 2 3), 90 degrees about z: camera x axis maps to world y.
        let p = scene.frames[0].world_from_camera.unwrap();
        assert_eq!(p.center(), [1.0, 2.0, 3.0]);
        let x = p.transform_point([1.0, 0.0, 0.0]);
        assert!((x[0] - 1.0).abs() < 1e-9 && (x[1] - 3.0).abs() < 1e-9 && (x[2] - 3.0).abs() < 1e-9, "{x:?}");
        // Frame 1: identity rotation.
        assert_eq!(scene.frames[1].world_from_camera.unwrap().transform_point([1.0, 0.0, 0.0]), [5.0, 5.0, 6.0]);
        // Frame 2 (0.3): gt at 0.315 is 0.015 away: 180 degrees about x (qx = 1).
        let y = scene.frames[2].world_from_camera.unwrap().transform_point([0.0, 1.0, 0.0]);
        assert!((y[0] - 7.0).abs() < 1e-9 && (y[1] - 7.0).abs() < 1e-9 && (y[2] - 9.0).abs() < 1e-9, "{y:?}");
        assert!(notes.warnings.iter().any(|w| w.contains("1 colour images have no depth")));
        // At 0.012 s the depth pairs stay (0.005, 0.01, 0.01) but 0.3's pose (0.015) goes.
        let tight = TumOptions { max_time_difference_s: 0.012, ..TumOptions::default() };
        let (scene, notes) = load_sequence(&dir, &tight).unwrap();
        assert_eq!(scene.frames.len(), 3);
        let posed: Vec<bool> = scene.frames.iter().map(|f| f.world_from_camera.is_some()).collect();
        assert_eq!(posed, [true, true, false]);
        assert!(notes.found.iter().any(|n| n.contains("2 of 3 frames have a pose")), "{notes:?}");
        // At 0.004 s nothing pairs: an error naming depth.txt.
        let none = TumOptions { max_time_difference_s: 0.004, ..TumOptions::default() };
        let e = load_sequence(&dir, &none).unwrap_err().to_string();
        assert!(e.contains("depth.txt") && e.contains("0.004"), "{e}");
    }

    #[test]
    fn configured_intrinsics_override_the_default() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = sequence(tmp.path());
        let k = Intrinsics::pinhole(32, 24, 30.0, 31.0, 15.5, 11.5);
        let opts = TumOptions { intrinsics: Some(k.clone()), max_frames: Some(2), ..TumOptions::default() };
        let (scene, _) = load_sequence(&dir, &opts).unwrap();
        assert_eq!(scene.frames.len(), 2);
        assert_eq!(scene.frames[0].intrinsics, k);
        assert_eq!(freiburg_of("rgbd_dataset_freiburg1_xyz"), Some(1));
        assert_eq!(freiburg_of("rgbd_dataset_freiburg3_long_office"), Some(3));
        assert_eq!(freiburg_of("my_sequence"), None);
        assert_eq!(freiburg_intrinsics(3).unwrap().fx, 535.4);
        assert_eq!(freiburg_intrinsics(1).unwrap().cy, 255.3);
    }

    #[test]
    fn trajectory_round_trips_in_xyzw_order() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("t.txt");
        let pose = Pose::from_quaternion_translation([0.5, 0.5, -0.5, 0.5], [0.1, -0.2, 0.3]);
        write_trajectory(&p, &[TimedPose { timestamp: 1305031102.175304, world_from_camera: pose }]).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let line = text.lines().nth(1).unwrap();
        let v: Vec<f64> = line.split(' ').map(|x| x.parse().unwrap()).collect();
        assert_eq!(v[0], 1305031102.175304);
        // qx qy qz qw = 0.5 -0.5 0.5 0.5 (up to the quaternion's sign).
        let s = v[7].signum();
        for (a, b) in [(v[4], 0.5), (v[5], -0.5), (v[6], 0.5), (v[7], 0.5)] {
            assert!((a * s - b).abs() < 1e-12, "{line}");
        }
        let back = read_trajectory(&p).unwrap();
        let q = back[0].world_from_camera.transform_point([0.3, 0.2, 0.1]);
        let r = pose.transform_point([0.3, 0.2, 0.1]);
        assert!((0..3).all(|k| (q[k] - r[k]).abs() < 1e-12));
    }

    #[test]
    fn malformed_files_name_file_and_line() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("groundtruth.txt");
        let cases = [
            ("# c\n1 2 3 4 0 0 0 1\n0.5 1 2 3 0 0 0\n", "line 3", "7 fields, expected 8"),
            ("1 2 3 4 0 0 0 1 9\n", "line 1", "9 fields"),
            ("1 2 x 4 0 0 0 1\n", "line 1", "ty: \"x\" is not a finite number"),
            ("1 2 3 4 0 0 0 nan\n", "line 1", "qw"),
            ("1 2 3 4 0 0 0 0\n", "line 1", "quaternion"),
        ];
        for (text, line, what) in cases {
            std::fs::write(&p, text).unwrap();
            let e = read_trajectory(&p).unwrap_err().to_string();
            assert!(e.contains("groundtruth.txt") && e.contains(line) && e.contains(what), "{e}");
        }
        let l = tmp.path().join("rgb.txt");
        std::fs::write(&l, "0.1 rgb/a.png\n0.2\n").unwrap();
        let e = read_file_list(&l).unwrap_err().to_string();
        assert!(e.contains("rgb.txt line 2") && e.contains("1 fields, expected 2"), "{e}");
        std::fs::write(&l, "abc rgb/a.png\n").unwrap();
        let e = read_file_list(&l).unwrap_err().to_string();
        assert!(e.contains("rgb.txt line 1") && e.contains("timestamp"), "{e}");
        // Missing depth.txt, missing folder.
        let e = load_sequence(tmp.path(), &TumOptions::default()).unwrap_err().to_string();
        assert!(e.contains("depth.txt") && e.contains("missing"), "{e}");
        let e = sequence_dirs(&tmp.path().join("nowhere")).unwrap_err().to_string();
        assert!(e.contains("nowhere"), "{e}");
        // A folder name without the sensor needs intrinsics.
        let dir = sequence(tmp.path());
        let other = tmp.path().join("my_walk");
        std::fs::rename(&dir, &other).unwrap();
        let e = load_sequence(&other, &TumOptions::default()).unwrap_err().to_string();
        assert!(e.contains("my_walk") && e.contains("freiburg"), "{e}");
    }
}
