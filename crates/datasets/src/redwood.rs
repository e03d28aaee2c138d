//! Redwood / Open3D RGB-D sequences and `trajectory.log` files:
//!
//! ```text
//! <sequence>/image/*.png  (or color/*.jpg|png)   colour, in name order
//! <sequence>/depth/*.png                         16-bit depth, millimetres (1000 per metre)
//! trajectory.log                                 per frame: a line `i j k`, then 4 lines of
//!                                                the 4x4 camera-to-world matrix, row by row
//! ```
//!
//! In a camera trajectory the metadata line is `frame frame frame+1` as Open3D writes it;
//! frames are matched by the first id, which is the frame's index in name order. The camera
//! is not in the files: PrimeSense's default (525, 525, 319.5, 239.5 at 640x480) unless the
//! caller gives one.

use crate::gmu::LoadNotes;
use crate::tum::number;
use crate::{DatasetError, read_text};
use countertop_core::{ClassSet, Frame, FrameSource, Intrinsics, Pose, Scene};
use std::path::{Path, PathBuf};

/// Redwood depth PNGs: units per metre.
pub const DEPTH_UNITS_PER_M: f32 = 1000.0;

/// The PrimeSense default camera Redwood and Open3D use at 640x480.
pub fn primesense_intrinsics() -> Intrinsics {
    Intrinsics::pinhole(640, 480, 525.0, 525.0, 319.5, 239.5)
}

/// One block of a `.log` file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogEntry {
    /// The metadata line `i j k` (for camera trajectories: frame, frame, frame + 1).
    pub metadata: [i64; 3],
    /// Camera to world.
    pub world_from_camera: Pose,
}

impl LogEntry {
    /// The frame index the entry is for (the first id).
    pub fn frame(&self) -> i64 {
        self.metadata[0]
    }
}

/// Read a `.log` trajectory. The bottom matrix row must be `0 0 0 1` and the rotation part
/// orthonormal (to 1e-3; it is then re-orthonormalised).
pub fn read_log(path: &Path) -> Result<Vec<LogEntry>, DatasetError> {
    let text = read_text(path)?;
    let lines: Vec<(usize, Vec<&str>)> = text
        .lines()
        .enumerate()
        .map(|(n, l)| (n + 1, l.split_whitespace().collect::<Vec<_>>()))
        .filter(|(_, f)| !f.is_empty())
        .collect();
    let mut out = Vec::new();
    let mut k = 0;
    while k < lines.len() {
        let (head_line, head) = &lines[k];
        if head.len() != 3 {
            return Err(DatasetError::format(
                path,
                Some(*head_line),
                format!("{} fields, expected the metadata line `i j k` (3 integers) of a block", head.len()),
            ));
        }
        let mut metadata = [0i64; 3];
        for (m, s) in head.iter().enumerate() {
            metadata[m] = s.parse().map_err(|_| {
                DatasetError::format(path, Some(*head_line), format!("metadata {s:?} is not an integer"))
            })?;
        }
        if k + 4 >= lines.len() {
            return Err(DatasetError::format(
                path,
                Some(*head_line),
                format!("the block starting here has {} of the 4 matrix rows (the file ends)", lines.len() - k - 1),
            ));
        }
        let mut m = [[0.0f64; 4]; 4];
        for r in 0..4 {
            let (line, f) = &lines[k + 1 + r];
            if f.len() != 4 {
                return Err(DatasetError::format(
                    path,
                    Some(*line),
                    format!("{} fields, expected row {} of the 4x4 matrix (4 numbers)", f.len(), r + 1),
                ));
            }
            for c in 0..4 {
                m[r][c] = number(path, *line, &format!("matrix row {} column {}", r + 1, c + 1), f[c])?;
            }
        }
        let bottom_ok =
            m[3][0].abs() < 1e-6 && m[3][1].abs() < 1e-6 && m[3][2].abs() < 1e-6 && (m[3][3] - 1.0).abs() < 1e-6;
        if !bottom_ok {
            return Err(DatasetError::format(
                path,
                Some(lines[k + 4].0),
                format!("the matrix's bottom row is {:?}, expected 0 0 0 1", m[3]),
            ));
        }
        let r = [[m[0][0], m[0][1], m[0][2]], [m[1][0], m[1][1], m[1][2]], [m[2][0], m[2][1], m[2][2]]];
        let mut worst = 0.0f64;
        for a in 0..3 {
            for b in 0..3 {
                let dot: f64 = (0..3).map(|i| r[i][a] * r[i][b]).sum();
                worst = worst.max((dot - if a == b { 1.0 } else { 0.0 }).abs());
            }
        }
        let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1]) - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
        if worst > 1e-3 || det < 0.0 {
            return Err(DatasetError::format(
                path,
                Some(lines[k + 1].0),
                format!("the block's 3x3 part is not a rotation (R^T R off identity by {worst:.2e}, det {det:.3})"),
            ));
        }
        out.push(LogEntry {
            metadata,
            world_from_camera: Pose::try_from_rotation_rows_translation(r, [m[0][3], m[1][3], m[2][3]])
                .map_err(|e| DatasetError::format(path, Some(lines[k + 1].0), e))?,
        });
        k += 5;
    }
    if out.is_empty() {
        return Err(DatasetError::format(
            path,
            None,
            "no pose blocks: the trajectory is empty (expected `i j k` and four matrix rows per frame)",
        ));
    }
    Ok(out)
}

/// Write a `.log` trajectory, one block per pose with metadata `i i i+1` as Open3D writes
/// camera trajectories. Numbers are written in Rust's shortest round-trip form.
pub fn write_log(path: &Path, world_from_camera: &[Pose]) -> Result<(), DatasetError> {
    let mut s = String::new();
    for (i, p) in world_from_camera.iter().enumerate() {
        s.push_str(&format!("{i} {i} {}\n", i + 1));
        let r = p.rotation_rows();
        let t = p.center();
        for k in 0..3 {
            s.push_str(&format!("{} {} {} {}\n", r[k][0], r[k][1], r[k][2], t[k]));
        }
        s.push_str("0 0 0 1\n");
    }
    std::fs::write(path, s).map_err(|e| DatasetError::Io { path: path.to_owned(), message: e.to_string() })
}

/// Per frame (`n_frames`, in order), the pose of the entry whose frame id is its index.
/// Returns the poses and the entries whose id is outside `0..n_frames`. Two entries for one
/// frame are an error.
pub fn poses_by_index(
    path: &Path,
    entries: &[LogEntry],
    n_frames: usize,
) -> Result<(Vec<Option<Pose>>, usize), DatasetError> {
    let mut poses = vec![None; n_frames];
    let mut outside = 0;
    for e in entries {
        match usize::try_from(e.frame()).ok().filter(|&i| i < n_frames) {
            Some(i) => {
                if poses[i].is_some() {
                    return Err(DatasetError::format(path, None, format!("two blocks for frame {i}")));
                }
                poses[i] = Some(e.world_from_camera);
            }
            None => outside += 1,
        }
    }
    Ok((poses, outside))
}

/// Image files of a folder (`.png`, `.jpg`, `.jpeg`), sorted by name.
fn images_in(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    countertop_core::deps::note(dir);
    let rd = std::fs::read_dir(dir).map_err(|e| DatasetError::Io { path: dir.to_owned(), message: e.to_string() })?;
    let mut v: Vec<PathBuf> = rd
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.extension()
                .map(|x| x.to_string_lossy().to_ascii_lowercase())
                .is_some_and(|x| x == "png" || x == "jpg" || x == "jpeg")
        })
        .collect();
    v.sort();
    Ok(v)
}

/// The colour folder of a sequence (`image/`, else `color/`).
fn color_dir(dir: &Path) -> Option<PathBuf> {
    ["image", "color"].iter().map(|n| dir.join(n)).find(|p| p.is_dir())
}

/// The sequence folders under `path`: `path` itself when it has `image/` or `color/` and
/// `depth/`, else its sub-folders that do, sorted by name.
pub fn sequence_dirs(path: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let is_seq = |p: &Path| color_dir(p).is_some() && p.join("depth").is_dir();
    if is_seq(path) {
        return Ok(vec![path.to_path_buf()]);
    }
    let rd = std::fs::read_dir(path).map_err(|e| DatasetError::Io { path: path.to_owned(), message: e.to_string() })?;
    let mut dirs: Vec<PathBuf> = rd.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| is_seq(p)).collect();
    dirs.sort();
    if dirs.is_empty() {
        return Err(DatasetError::Missing {
            path: path.to_owned(),
            what: format!(
                "image/ (or color/) and depth/ folders (the Redwood RGB-D layout){}",
                crate::unreachable_entries(path)
            ),
        });
    }
    Ok(dirs)
}

/// How to load a sequence.
#[derive(Debug, Clone, Default)]
pub struct RedwoodOptions {
    /// A `.log` trajectory (camera to world, frames by index); `None`: no poses.
    pub trajectory: Option<PathBuf>,
    /// The colour camera; `None`: [`primesense_intrinsics`] (scaled to the images' size).
    pub intrinsics: Option<Intrinsics>,
    /// Keep only the first this many frames.
    pub max_frames: Option<usize>,
}

/// Load one sequence folder: colour and depth paired in name order (the counts must agree),
/// frames named by the colour file's stem, poses from the trajectory by index.
pub fn load_sequence(dir: &Path, opts: &RedwoodOptions) -> Result<(Scene, LoadNotes), DatasetError> {
    let mut notes = LoadNotes::default();
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let cdir = color_dir(dir).ok_or_else(|| DatasetError::Missing {
        path: dir.join("image"),
        what: "colour images (image/ or color/)".into(),
    })?;
    let ddir = dir.join("depth");
    if !ddir.is_dir() {
        return Err(DatasetError::Missing { path: ddir, what: "16-bit depth PNGs".into() });
    }
    let colors = images_in(&cdir)?;
    let depths = images_in(&ddir)?;
    if colors.len() != depths.len() {
        return Err(DatasetError::Format {
            path: ddir,
            line: None,
            message: format!("{} depth images for {} colour images in {}", depths.len(), colors.len(), cdir.display()),
        });
    }
    if colors.is_empty() {
        return Err(DatasetError::Missing { path: cdir, what: "colour images (.png or .jpg)".into() });
    }
    notes.found.push(format!("{name}: {} frames ({})", colors.len(), cdir.display()));
    let poses = match &opts.trajectory {
        Some(t) => {
            let entries = read_log(t)?;
            let (poses, outside) = poses_by_index(t, &entries, colors.len())?;
            let n = poses.iter().flatten().count();
            notes.found.push(format!(
                "{}: {} blocks, {n} of {} frames have a pose",
                t.display(),
                entries.len(),
                colors.len()
            ));
            if outside > 0 {
                notes
                    .warnings
                    .push(format!("{}: {outside} blocks name frames this sequence does not have", t.display()));
            }
            poses
        }
        None => {
            notes.found.push("no trajectory: frames have no pose".into());
            vec![None; colors.len()]
        }
    };
    let (w, h) = image::image_dimensions(&colors[0]).map_err(|e| DatasetError::Format {
        path: colors[0].clone(),
        line: None,
        message: format!("not a readable image: {e}"),
    })?;
    let k = match &opts.intrinsics {
        Some(k) => {
            notes.found.push("intrinsics given by the configuration".into());
            k.clone()
        }
        None => {
            notes.found.push("intrinsics: PrimeSense defaults 525 525 319.5 239.5 (640x480)".into());
            primesense_intrinsics()
        }
    };
    let k = if (k.width, k.height) != (w, h) {
        notes.found.push(format!("intrinsics are for {}x{}, images are {w}x{h}: scaled", k.width, k.height));
        k.scaled_to(w, h)
    } else {
        k
    };
    let n = opts.max_frames.map_or(colors.len(), |m| m.min(colors.len()));
    let frames = (0..n)
        .map(|i| Frame {
            name: colors[i].file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| format!("{i}")),
            intrinsics: k.clone(),
            world_from_camera: poses[i],
            source: FrameSource::Files {
                color_path: colors[i].clone(),
                depth_path: depths[i].clone(),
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

    fn sequence(root: &Path, n: usize) -> PathBuf {
        let dir = root.join("living_room");
        std::fs::create_dir_all(dir.join("image")).unwrap();
        std::fs::create_dir_all(dir.join("depth")).unwrap();
        for i in 0..n {
            image::RgbImage::from_pixel(32, 24, image::Rgb([1, 2, 3]))
                .save(dir.join(format!("image/{i:06}.png")))
                .unwrap();
            image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(32, 24, image::Luma([1500]))
                .save(dir.join(format!("depth/{i:06}.png")))
                .unwrap();
        }
        dir
    }

    const LOG: &str = "0 0 1\n1 0 0 2\n0 1 0 3\n0 0 1 4\n0 0 0 1\n\
                       2 2 3\n0 -1 0 0.5\n1 0 0 0.25\n0 0 1 -1\n0 0 0 1\n";

    #[test]
    fn reads_blocks_as_camera_to_world() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("trajectory.log");
        std::fs::write(&p, LOG).unwrap();
        let e = read_log(&p).unwrap();
        assert_eq!(e.len(), 2);
        assert_eq!(e[0].metadata, [0, 0, 1]);
        assert_eq!(e[1].frame(), 2);
        assert_eq!(e[0].world_from_camera.transform_point([0.0, 0.0, 0.0]), [2.0, 3.0, 4.0]);
        // Second: rows (0 -1 0), (1 0 0), (0 0 1), so camera x -> world (0, 1, 0) and
        // camera y -> world (-1, 0, 0), plus t = (0.5, 0.25, -1).
        let x = e[1].world_from_camera.transform_point([1.0, 0.0, 0.0]);
        let y = e[1].world_from_camera.transform_point([0.0, 1.0, 0.0]);
        assert!((x[0] - 0.5).abs() < 1e-12 && (x[1] - 1.25).abs() < 1e-12 && (x[2] + 1.0).abs() < 1e-12, "{x:?}");
        assert!((y[0] + 0.5).abs() < 1e-12 && (y[1] - 0.25).abs() < 1e-12, "{y:?}");
    }

    #[test]
    fn write_then_read_round_trips() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("out.log");
        let poses = [
            Pose::from_quaternion_translation([0.9, 0.1, -0.3, 0.2], [0.5, -1.5, 2.25]),
            Pose::look_at([1.0, 2.0, 3.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
        ];
        write_log(&p, &poses).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.starts_with("0 0 1\n") && text.contains("\n1 1 2\n"), "{text}");
        let back = read_log(&p).unwrap();
        for (a, b) in back.iter().zip(&poses) {
            let (u, v) = (a.world_from_camera.transform_point([0.3, -0.2, 1.0]), b.transform_point([0.3, -0.2, 1.0]));
            assert!((0..3).all(|k| (u[k] - v[k]).abs() < 1e-12), "{u:?} {v:?}");
        }
    }

    #[test]
    fn loads_a_sequence_with_poses_by_index() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = sequence(tmp.path(), 3);
        let log = tmp.path().join("trajectory.log");
        std::fs::write(&log, LOG).unwrap();
        let opts = RedwoodOptions { trajectory: Some(log), ..RedwoodOptions::default() };
        let (scene, notes) = load_sequence(&dir, &opts).unwrap();
        assert_eq!(scene.frames.len(), 3);
        assert_eq!(scene.frames[2].name, "000002");
        let posed: Vec<bool> = scene.frames.iter().map(|f| f.world_from_camera.is_some()).collect();
        assert_eq!(posed, [true, false, true]);
        assert_eq!(scene.frames[0].world_from_camera.unwrap().center(), [2.0, 3.0, 4.0]);
        assert!(notes.found.iter().any(|n| n.contains("2 of 3 frames have a pose")), "{notes:?}");
        // PrimeSense defaults scaled 640x480 -> 32x24.
        let k = &scene.frames[0].intrinsics;
        assert!((k.fx - 525.0 / 20.0).abs() < 1e-9 && (k.cx - ((319.5 + 0.5) / 20.0 - 0.5)).abs() < 1e-9);
        match &scene.frames[1].source {
            FrameSource::Files { depth_path, depth_units_per_m, .. } => {
                assert_eq!(depth_path, &dir.join("depth/000001.png"));
                assert_eq!(*depth_units_per_m, 1000.0);
            }
            FrameSource::InMemory(_) => panic!("expected files"),
        }
        let images = scene.frames[0].load().unwrap();
        assert!((images.depth.depth_m[0] - 1.5).abs() < 1e-6);
        // Overridden intrinsics, max_frames.
        let k = Intrinsics::pinhole(32, 24, 20.0, 20.0, 16.0, 12.0);
        let opts = RedwoodOptions { intrinsics: Some(k.clone()), max_frames: Some(1), ..RedwoodOptions::default() };
        let (scene, _) = load_sequence(&dir, &opts).unwrap();
        assert_eq!(scene.frames.len(), 1);
        assert_eq!(scene.frames[0].intrinsics, k);
        assert!(scene.frames[0].world_from_camera.is_none());
        assert_eq!(sequence_dirs(tmp.path()).unwrap(), vec![dir.clone()]);
        assert_eq!(sequence_dirs(&dir).unwrap(), vec![dir]);
    }

    #[test]
    fn malformed_logs_name_file_and_line() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("bad.log");
        let cases = [
            ("0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n", "line 1", "3 of the 4 matrix rows"),
            ("0 0 1\n1 0 0 0\n0 1 0\n0 0 1 0\n0 0 0 1\n", "line 3", "3 fields, expected row 2"),
            ("0 0\n", "line 1", "2 fields, expected the metadata line"),
            ("0 x 1\n", "line 1", "metadata \"x\" is not an integer"),
            ("0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 zz\n0 0 0 1\n", "line 4", "row 3 column 4"),
            ("0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 1 1\n", "line 5", "bottom row"),
            ("0 0 1\n2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", "line 2", "not a rotation"),
            ("0 0 1\n1 0 0 0\n0 1 0 0\n0 0 -1 0\n0 0 0 1\n", "line 2", "not a rotation"),
        ];
        for (text, line, what) in cases {
            std::fs::write(&p, text).unwrap();
            let e = read_log(&p).unwrap_err().to_string();
            assert!(e.contains("bad.log") && e.contains(line) && e.contains(what), "{text:?}: {e}");
        }
        std::fs::write(&p, "0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
            .unwrap();
        let e = poses_by_index(&p, &read_log(&p).unwrap(), 3).unwrap_err().to_string();
        assert!(e.contains("two blocks for frame 0"), "{e}");
        // Layout problems.
        let e = read_log(&tmp.path().join("none.log")).unwrap_err().to_string();
        assert!(e.contains("none.log") && e.contains("cannot read"), "{e}");
        let e = sequence_dirs(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("image/ (or color/) and depth/"), "{e}");
        let dir = sequence(tmp.path(), 2);
        std::fs::remove_file(dir.join("depth/000001.png")).unwrap();
        let e = load_sequence(&dir, &RedwoodOptions::default()).unwrap_err().to_string();
        assert!(e.contains("1 depth images for 2 colour images"), "{e}");
    }
}
