//! The Amazon Picking Challenge 2016 "Shelf & Tote" benchmark (Zeng et al., *Multi-view
//! Self-supervised Deep Learning for 6D Pose Estimation in the Amazon Picking Challenge*,
//! ICRA 2017), read as its own toolbox reads it (github.com/andyzeng/apc-vision-toolbox,
//! `rgbd-utils/matlab/loadScene.m`, `readDepth.m`, `loadCalib.m`):
//!
//! ```text
//! <scene>/cam.info.txt                   environment, bin, objects, intrinsics, poses
//! <scene>/frame-XXXXXX.color.png         640x480 colour
//! <scene>/frame-XXXXXX.depth.png         16-bit depth registered to colour, 0.1 mm units,
//!                                        its bits rotated left by 3 (DepthEncoding::RotatedLeft3)
//! <scene>/segm/frame-XXXXXX.segm.png     ground truth: 8-bit labels, value / 6 = 1-based index
//!                                        into the 39 APC 2016 objects, 0 = background
//! <scene>/masks/, <scene>/raw/           network predictions and raw depth: not read
//! <calibration>/shelf/cam.poses.<bin>.txt, <calibration>/tote/cam.poses.txt
//!                                        camera-to-pivot poses (optional)
//! ```
//!
//! `cam.info.txt` holds `# Environment: shelf|tote`, `# Bin ID: X` (shelf only), `# Objects:
//! ["name", ...]`, then matrices each under a `#` heading: the colour and depth intrinsics (3x3),
//! the depth-to-colour extrinsics and the bin-to-world transform (4x4), and a camera-to-world
//! pose (4x4) for every frame (`... for frame-XXXXXX`).
//!
//! **Poses.** The toolbox's evaluation replaces each frame's recorded pose by the pivot
//! frame's pose times the calibrated camera-to-pivot pose of `calibration/` (the pivot is
//! frame 7 of a shelf scene, frame 0 of a tote scene). The reader does the same when it finds
//! a `calibration/` folder beside the scene (in its parent, grandparent or great-grandparent
//! folder, or where the configuration says), and says which poses it used.
//!
//! **Ground-truth boxes** come from `segm/`: for each object seen in a frame, its pixels'
//! 8-connected components; components smaller than [`SPECK_FRACTION`] of the object's pixels
//! in that frame, or than [`SPECK_MIN_PIXELS`], are specks (annotation noise along the
//! object's outline, a few pixels of a neighbouring surface) and left out; the box spans the
//! rest. An object whose remaining pixels are fewer than [`MIN_BOX_PIXELS`] in a frame (a
//! sliver at the image's edge, a corner behind another object) has no box in that frame: too
//! small a fragment to evaluate a proposal on. The loader's notes count both. An object
//! listed `k > 1` times in `cam.info.txt` has `k` instances sharing one label: its `k`
//! largest components seed `k` boxes and every other component joins the nearest seed.
//!
//! **3D segments**: each object's labelled pixels with depth, back-projected with the frame's
//! pose, thinned to one point per [`SEGMENT_VOXEL_M`] voxel: the recording shows them and the
//! scene's object count comes from them.

use crate::{DatasetError, gmu::LoadNotes, read_text};
use countertop_core::{
    Box2, ClassId, ClassSet, DepthEncoding, DepthImage, Frame, FrameSource, GroundTruth, GtBox, GtObject, Intrinsics,
    ObjectClass, Pose, Scene,
};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The 39 objects of the APC 2016, in the order the benchmark's labels index them (1-based;
/// `marvin_convnet/src/detect.cu` of the toolbox, after its "background").
pub const APC_2016_OBJECTS: [&str; 39] = [
    "barkely_hide_bones",
    "cherokee_easy_tee_shirt",
    "clorox_utility_brush",
    "cloud_b_plush_bear",
    "command_hooks",
    "cool_shot_glue_sticks",
    "crayola_24_ct",
    "creativity_chenille_stems",
    "dasani_water_bottle",
    "dove_beauty_bar",
    "dr_browns_bottle_brush",
    "easter_turtle_sippy_cup",
    "elmers_washable_no_run_school_glue",
    "expo_dry_erase_board_eraser",
    "fiskars_scissors_red",
    "fitness_gear_3lb_dumbbell",
    "folgers_classic_roast_coffee",
    "hanes_tube_socks",
    "i_am_a_bunny_book",
    "jane_eyre_dvd",
    "kleenex_paper_towels",
    "kleenex_tissue_box",
    "kyjen_squeakin_eggs_plush_puppies",
    "laugh_out_loud_joke_book",
    "oral_b_toothbrush_green",
    "oral_b_toothbrush_red",
    "peva_shower_curtain_liner",
    "platinum_pets_dog_bowl",
    "rawlings_baseball",
    "rolodex_jumbo_pencil_cup",
    "safety_first_outlet_plugs",
    "scotch_bubble_mailer",
    "scotch_duct_tape",
    "soft_white_lightbulb",
    "staples_index_cards",
    "ticonderoga_12_pencils",
    "up_glucose_bottle",
    "womens_knit_gloves",
    "woods_extension_cord",
];

/// Objects of the 39 that a depth camera sees through (reported apart, as transparent).
pub const TRANSPARENT_OBJECTS: [&str; 1] = ["dasani_water_bottle"];

/// The label step of `segm/` images: label `6 k` is object `k` (1-based).
pub const LABEL_STEP: u8 = 6;
/// A component with less than this fraction of its object's pixels in a frame is a speck.
pub const SPECK_FRACTION: f64 = 0.01;
/// A component with fewer pixels than this is a speck, whatever its share.
pub const SPECK_MIN_PIXELS: usize = 20;
/// An object with fewer (non-speck) pixels than this in a frame has no box in it.
pub const MIN_BOX_PIXELS: usize = 100;
/// Voxel edge of the 3D segments (metres).
pub const SEGMENT_VOXEL_M: f32 = 0.005;
/// Depth units per metre (tenths of a millimetre).
pub const DEPTH_UNITS_PER_M: f32 = 10_000.0;
/// The scene description file.
pub const INFO_FILE: &str = "cam.info.txt";

/// Which poses to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PoseChoice {
    /// The calibrated camera-to-pivot poses where a `calibration/` folder is found, else the
    /// recorded ones (as the toolbox's evaluation does).
    #[default]
    Calibrated,
    /// The poses recorded in `cam.info.txt`.
    Recorded,
}

/// How to read a scene.
#[derive(Debug, Clone, Default)]
pub struct ShelfToteOptions {
    /// The `calibration/` folder (absent: looked for beside the scene).
    pub calibration: Option<PathBuf>,
    /// Which poses.
    pub poses: PoseChoice,
    /// At most this many frames.
    pub max_frames: Option<usize>,
}

/// What `cam.info.txt` says.
#[derive(Debug, Clone, PartialEq)]
pub struct CamInfo {
    /// `shelf` or `tote`.
    pub environment: String,
    /// The shelf's bin (`A` to `L`); `None` for a tote.
    pub bin: Option<String>,
    /// The objects in the scene as listed (an object may be listed more than once).
    pub objects: Vec<String>,
    /// The colour camera (depth is registered to it).
    pub color_k: [[f64; 3]; 3],
    /// Camera-to-world poses by frame name (`frame-000000`).
    pub poses: BTreeMap<String, [[f64; 4]; 4]>,
}

/// One `#`-headed block of numbers: the heading, its line, and its rows.
struct Block {
    heading: String,
    line: usize,
    rows: Vec<Vec<f64>>,
}

/// The `#`-headed blocks of a toolbox text file (a header line such as `# Environment: shelf`
/// is a block without rows).
fn blocks(path: &Path, text: &str) -> Result<Vec<Block>, DatasetError> {
    let mut out: Vec<Block> = Vec::new();
    for (k, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() {
            continue;
        }
        if let Some(h) = line.strip_prefix('#') {
            out.push(Block { heading: h.trim().to_string(), line: k + 1, rows: Vec::new() });
            continue;
        }
        let row: Result<Vec<f64>, _> = line.split_whitespace().map(str::parse::<f64>).collect();
        let row =
            row.map_err(|_| DatasetError::format(path, Some(k + 1), format!("expected numbers, found {line:?}")))?;
        if row.iter().any(|v| !v.is_finite()) {
            return Err(DatasetError::format(path, Some(k + 1), "a value is not finite"));
        }
        match out.last_mut() {
            Some(b) => b.rows.push(row),
            None => return Err(DatasetError::format(path, Some(k + 1), "numbers before any `#` heading")),
        }
    }
    Ok(out)
}

fn matrix<const R: usize, const C: usize>(path: &Path, b: &Block) -> Result<[[f64; C]; R], DatasetError> {
    if b.rows.len() != R || b.rows.iter().any(|r| r.len() != C) {
        return Err(DatasetError::format(
            path,
            Some(b.line),
            format!(
                "{:?}: expected a {R}x{C} matrix, found {} rows of {:?} values",
                b.heading,
                b.rows.len(),
                b.rows.iter().map(Vec::len).collect::<Vec<_>>()
            ),
        ));
    }
    Ok(std::array::from_fn(|i| std::array::from_fn(|j| b.rows[i][j])))
}

/// The frame name a heading ends with (`... frame-000007` -> `frame-000007`).
fn frame_in(heading: &str, after: &str) -> Option<String> {
    let rest = heading.split(after).nth(1)?.trim();
    let name = rest.split_whitespace().next()?;
    name.starts_with("frame-").then(|| name.to_string())
}

/// Read and check `cam.info.txt`.
pub fn read_cam_info(path: &Path) -> Result<CamInfo, DatasetError> {
    let text = read_text(path)?;
    let blocks = blocks(path, &text)?;
    let field =
        |key: &str| blocks.iter().find_map(|b| b.heading.strip_prefix(key).map(|v| (b.line, v.trim().to_string())));
    let (_, environment) =
        field("Environment:").ok_or_else(|| DatasetError::format(path, None, "no `# Environment: shelf|tote` line"))?;
    if environment != "shelf" && environment != "tote" {
        return Err(DatasetError::format(path, None, format!("environment {environment:?}: expected shelf or tote")));
    }
    let bin = field("Bin ID:").map(|(_, b)| b).filter(|b| !b.is_empty());
    if environment == "shelf" && bin.is_none() {
        return Err(DatasetError::format(path, None, "a shelf scene without a `# Bin ID: A..L` line"));
    }
    let (line, list) =
        field("Objects:").ok_or_else(|| DatasetError::format(path, None, "no `# Objects: [...]` line"))?;
    // As loadScene.m: the names are the quoted strings of the list.
    let objects: Vec<String> = list.split('"').skip(1).step_by(2).map(str::to_string).collect();
    if objects.is_empty() || objects.iter().any(|o| o.trim().is_empty()) {
        return Err(DatasetError::format(path, Some(line), format!("objects {list:?}: expected [\"name\", ...]")));
    }
    let find = |what: &str| blocks.iter().find(|b| b.heading.to_ascii_lowercase().starts_with(what));
    let color = find("color camera intrinsic")
        .ok_or_else(|| DatasetError::format(path, None, "no `# Color camera intrinsic matrix` block"))?;
    let color_k = matrix::<3, 3>(path, color)?;
    let mut poses = BTreeMap::new();
    for b in blocks.iter().filter(|b| b.heading.starts_with("Camera-to-world")) {
        let name = frame_in(&b.heading, " for ").ok_or_else(|| {
            DatasetError::format(path, Some(b.line), format!("{:?}: expected `... for frame-XXXXXX`", b.heading))
        })?;
        let m = matrix::<4, 4>(path, b)?;
        if poses.insert(name.clone(), m).is_some() {
            return Err(DatasetError::format(path, Some(b.line), format!("a second pose for {name}")));
        }
    }
    Ok(CamInfo { environment, bin, objects, color_k, poses })
}

/// A 4x4 rigid transform as a pose, or an error naming the file and what is wrong.
fn pose_of(path: &Path, what: &str, m: &[[f64; 4]; 4]) -> Result<Pose, DatasetError> {
    if m[3] != [0.0, 0.0, 0.0, 1.0] {
        return Err(DatasetError::format(path, None, format!("{what}: last row {:?}, expected [0, 0, 0, 1]", m[3])));
    }
    let r = std::array::from_fn(|i| [m[i][0], m[i][1], m[i][2]]);
    Pose::try_from_rotation_rows_translation(r, [m[0][3], m[1][3], m[2][3]])
        .map_err(|e| DatasetError::format(path, None, format!("{what}: {e}")))
}

/// A `cam.poses*.txt` of `calibration/`: camera-to-pivot poses by frame name.
pub fn read_calibration_poses(path: &Path) -> Result<BTreeMap<String, [[f64; 4]; 4]>, DatasetError> {
    let text = read_text(path)?;
    let blocks = blocks(path, &text)?;
    let mut out = BTreeMap::new();
    for b in &blocks {
        let name = frame_in(&b.heading, " from ").ok_or_else(|| {
            DatasetError::format(
                path,
                Some(b.line),
                format!("{:?}: expected `... from frame-XXXXXX to ...`", b.heading),
            )
        })?;
        out.insert(name, matrix::<4, 4>(path, b)?);
    }
    if out.is_empty() {
        return Err(DatasetError::format(path, None, "no camera-to-camera poses"));
    }
    Ok(out)
}

/// The scene folders under `path`: `path` itself when it holds `cam.info.txt`, else the
/// folders below it (to four levels, as the benchmark nests them) that do, sorted.
pub fn scene_dirs(path: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    fn walk(d: &Path, depth: usize, out: &mut Vec<PathBuf>) {
        if d.join(INFO_FILE).is_file() {
            out.push(d.to_owned());
            return;
        }
        if depth == 0 {
            return;
        }
        let Ok(rd) = std::fs::read_dir(d) else { return };
        let mut subs: Vec<PathBuf> = rd.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.is_dir()).collect();
        subs.sort();
        for s in subs {
            walk(&s, depth - 1, out);
        }
    }
    let mut out = Vec::new();
    walk(path, 4, &mut out);
    if out.is_empty() {
        return Err(DatasetError::Missing {
            path: path.to_owned(),
            what: format!(
                "Shelf & Tote scenes: folders holding {INFO_FILE}, frame-XXXXXX.color.png, frame-XXXXXX.depth.png and \
                 segm/ (this folder or up to four levels below it){}",
                crate::unreachable_entries(path)
            ),
        });
    }
    Ok(out)
}

/// A scene's name: its folder's path below `root` with `/` as `_` (`scene-0000` when `root`
/// is the scene).
pub fn scene_name(root: &Path, dir: &Path) -> String {
    let rel = dir.strip_prefix(root).ok().filter(|r| !r.as_os_str().is_empty());
    match rel {
        Some(r) => r.components().map(|c| c.as_os_str().to_string_lossy().into_owned()).collect::<Vec<_>>().join("_"),
        None => dir.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into()),
    }
}

/// The `calibration/` folder for scene `dir`: the configured one, else the first found in the
/// scene's parent, grandparent or great-grandparent.
fn calibration_dir(dir: &Path, configured: Option<&Path>) -> Option<PathBuf> {
    if let Some(c) = configured {
        return Some(c.to_owned());
    }
    let abs = std::path::absolute(dir).unwrap_or_else(|_| dir.to_owned());
    abs.ancestors().skip(1).take(3).map(|a| a.join("calibration")).find(|c| c.is_dir())
}

/// Read scene folder `dir`.
pub fn load_scene(root: &Path, dir: &Path, opts: &ShelfToteOptions) -> Result<(Scene, LoadNotes), DatasetError> {
    let info_path = dir.join(INFO_FILE);
    let info = read_cam_info(&info_path)?;
    let mut notes = LoadNotes::default();
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map_err(|e| DatasetError::Io { path: dir.to_owned(), message: e.to_string() })?
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().to_str().and_then(|n| n.strip_suffix(".color.png")).map(str::to_string))
        .filter(|n| n.starts_with("frame-"))
        .collect();
    names.sort();
    names.retain(|n| {
        let ok = dir.join(format!("{n}.depth.png")).is_file();
        if !ok {
            notes.warnings.push(format!(
                "{}: no {n}.depth.png beside it; left out",
                dir.join(format!("{n}.color.png")).display()
            ));
        }
        ok
    });
    if names.is_empty() {
        return Err(DatasetError::Missing {
            path: dir.to_owned(),
            what: "frames: frame-XXXXXX.color.png with frame-XXXXXX.depth.png".into(),
        });
    }
    if let Some(m) = opts.max_frames {
        names.truncate(m.max(1));
    }
    // Poses: recorded, then calibrated where asked for and found.
    let mut poses = BTreeMap::new();
    for n in &names {
        let m = info.poses.get(n).ok_or_else(|| {
            DatasetError::format(&info_path, None, format!("no `Camera-to-world ... for {n}` pose for {n}.color.png"))
        })?;
        poses.insert(n.clone(), pose_of(&info_path, n, m)?);
    }
    let calibration = match opts.poses {
        PoseChoice::Recorded => None,
        PoseChoice::Calibrated => calibration_dir(dir, opts.calibration.as_deref()),
    };
    match &calibration {
        Some(c) => {
            let (file, pivot) = match &info.bin {
                Some(bin) if info.environment == "shelf" => {
                    (c.join(format!("shelf/cam.poses.{bin}.txt")), "frame-000007")
                }
                _ => (c.join("tote/cam.poses.txt"), "frame-000000"),
            };
            let rel = read_calibration_poses(&file)?;
            let pivot_pose = match info.poses.get(pivot) {
                Some(m) => pose_of(&info_path, pivot, m)?,
                None => {
                    return Err(DatasetError::format(&info_path, None, format!("no pose of the pivot frame {pivot}")));
                }
            };
            for n in &names {
                let m = rel.get(n).ok_or_else(|| {
                    DatasetError::format(&file, None, format!("no camera-to-camera pose from {n} (the scene has it)"))
                })?;
                poses.insert(n.clone(), pivot_pose.compose(&pose_of(&file, n, m)?));
            }
            notes.found.push(format!(
                "poses: {pivot}'s recorded pose times the calibrated camera-to-pivot poses of {}",
                file.display()
            ));
        }
        None => notes.found.push(format!(
            "poses: as recorded in {}{}",
            info_path.display(),
            if opts.poses == PoseChoice::Calibrated { " (no calibration/ folder found beside the scene)" } else { "" }
        )),
    }
    let (w, h) = image::image_dimensions(dir.join(format!("{}.color.png", names[0])))
        .map_err(|e| DatasetError::Io { path: dir.join(format!("{}.color.png", names[0])), message: e.to_string() })?;
    let k = info.color_k;
    if k[0][1] != 0.0 || k[1][0] != 0.0 || k[2] != [0.0, 0.0, 1.0] {
        return Err(DatasetError::format(&info_path, None, format!("colour intrinsics {k:?}: expected a pinhole K")));
    }
    let intrinsics = Intrinsics::pinhole(w, h, k[0][0], k[1][1], k[0][2], k[1][2]);
    intrinsics.validate().map_err(|m| DatasetError::format(&info_path, None, m))?;
    notes.found.push(format!(
        "{} scene{}, {} frames {w}x{h}, fx {:.2} fy {:.2} cx {:.2} cy {:.2}; depth in 0.1 mm with its bits rotated (readDepth.m)",
        info.environment,
        info.bin.as_ref().map(|b| format!(" of bin {b}")).unwrap_or_default(),
        names.len(),
        k[0][0],
        k[1][1],
        k[0][2],
        k[1][2]
    ));
    let frames: Vec<Frame> = names
        .iter()
        .map(|n| Frame {
            name: n.clone(),
            intrinsics: intrinsics.clone(),
            world_from_camera: poses.get(n).copied(),
            source: FrameSource::Files {
                color_path: dir.join(format!("{n}.color.png")),
                depth_path: dir.join(format!("{n}.depth.png")),
                depth_units_per_m: DEPTH_UNITS_PER_M,
                depth_encoding: DepthEncoding::RotatedLeft3,
            },
        })
        .collect();
    // Classes: the listed objects (once each), in list order.
    let mut classes = ClassSet::default();
    let mut copies: BTreeMap<ClassId, usize> = BTreeMap::new();
    for o in &info.objects {
        if !APC_2016_OBJECTS.contains(&o.as_str()) {
            notes.warnings.push(format!("{}: {o:?} is not one of the 39 APC 2016 objects", info_path.display()));
        }
        let id = classes.id_of(o).unwrap_or_else(|| {
            classes.add(ObjectClass {
                name: o.clone(),
                evaluated: true,
                transparent: TRANSPARENT_OBJECTS.contains(&o.as_str()),
            })
        });
        *copies.entry(id).or_default() += 1;
    }
    let ground_truth = if dir.join("segm").is_dir() {
        Some(ground_truth(dir, &frames, &mut classes, &copies, &mut notes)?)
    } else {
        notes.warnings.push(format!("{}: no segm/ folder, so no ground truth", dir.display()));
        None
    };
    let scene = Scene {
        name: scene_name(root, dir),
        frames,
        classes,
        ground_truth,
        sparse: None,
        source_dir: Some(dir.to_owned()),
        poses_metric: true,
    };
    Ok((scene, notes))
}

/// Read one `segm/` label image: `(width, height, labels)`.
fn read_labels(path: &Path) -> Result<(u32, u32, Vec<u8>), DatasetError> {
    countertop_core::deps::note(path);
    let img = image::open(path).map_err(|e| DatasetError::Io { path: path.to_owned(), message: e.to_string() })?;
    match img {
        image::DynamicImage::ImageLuma8(g) => Ok((g.width(), g.height(), g.into_raw())),
        other => Err(DatasetError::format(
            path,
            None,
            format!("expected an 8-bit single-channel label image, found {:?}", other.color()),
        )),
    }
}

/// The 8-connected components of the pixels `mask` marks in a `w`-wide image, each as its
/// pixel indices, largest first (ties by first pixel). A flood fill: no image-processing crate
/// in the tree does connected components without pulling in far more than this.
fn components(mask: &[bool], w: usize) -> Vec<Vec<usize>> {
    let h = mask.len() / w.max(1);
    let mut seen = vec![false; mask.len()];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for start in 0..mask.len() {
        if !mask[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let mut comp = Vec::new();
        while let Some(p) = stack.pop() {
            comp.push(p);
            let (x, y) = ((p % w) as i64, (p / w) as i64);
            for dy in -1..=1i64 {
                for dx in -1..=1i64 {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                        continue;
                    }
                    let q = ny as usize * w + nx as usize;
                    if mask[q] && !seen[q] {
                        seen[q] = true;
                        stack.push(q);
                    }
                }
            }
        }
        comp.sort_unstable();
        out.push(comp);
    }
    out.sort_by(|a, b| b.len().cmp(&a.len()).then(a[0].cmp(&b[0])));
    out
}

/// The box of pixel indices of a `w`-wide image.
fn box_of(pixels: &[usize], w: usize) -> Box2 {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for &p in pixels {
        let (x, y) = (p % w, p / w);
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    Box2::from_pixel_range(x0 as u32, y0 as u32, x1 as u32, y1 as u32)
}

/// One object's instances in one frame: the boxes of its `copies` instances' pixels, specks
/// and tiny fragments left out (see the module's documentation), and how many specks went.
fn instances_in_frame(pixels: Vec<usize>, w: usize, copies: usize) -> (Vec<Vec<usize>>, usize) {
    let total = pixels.len();
    let mut mask = vec![false; 0];
    let (lo, hi) = (*pixels.iter().min().unwrap_or(&0), *pixels.iter().max().unwrap_or(&0));
    // Work on the rows the object spans only.
    let row0 = lo / w;
    let rows = hi / w - row0 + 1;
    mask.resize(rows * w, false);
    for &p in &pixels {
        mask[p - row0 * w] = true;
    }
    let min_size = SPECK_MIN_PIXELS.max((SPECK_FRACTION * total as f64).ceil() as usize);
    let comps: Vec<Vec<usize>> =
        components(&mask, w).into_iter().map(|c| c.into_iter().map(|p| p + row0 * w).collect()).collect();
    let specks = comps.iter().filter(|c| c.len() < min_size).count();
    let kept: Vec<Vec<usize>> = comps.into_iter().filter(|c| c.len() >= min_size).collect();
    if copies <= 1 || kept.len() <= 1 {
        let all: Vec<usize> = kept.into_iter().flatten().collect();
        return (if all.len() >= MIN_BOX_PIXELS { vec![all] } else { Vec::new() }, specks);
    }
    // Several instances under one label: the largest components seed them, the rest join the
    // nearest seed (by centroid).
    let centroid = |c: &[usize]| {
        let n = c.len() as f64;
        let (sx, sy) = c.iter().fold((0.0, 0.0), |(a, b), &p| (a + (p % w) as f64, b + (p / w) as f64));
        (sx / n, sy / n)
    };
    let n_seeds = copies.min(kept.len());
    let seeds: Vec<(f64, f64)> = kept[..n_seeds].iter().map(|c| centroid(c)).collect();
    let mut groups: Vec<Vec<usize>> = kept[..n_seeds].to_vec();
    for c in &kept[n_seeds..] {
        let (cx, cy) = centroid(c);
        let nearest = (0..n_seeds)
            .min_by(|&a, &b| {
                let d = |s: (f64, f64)| (s.0 - cx).powi(2) + (s.1 - cy).powi(2);
                d(seeds[a]).total_cmp(&d(seeds[b]))
            })
            .unwrap_or(0);
        groups[nearest].extend_from_slice(c);
    }
    groups.retain(|g| g.len() >= MIN_BOX_PIXELS);
    (groups, specks)
}

/// Ground truth from `segm/`: boxes per frame and 3D segments (see the module's
/// documentation).
fn ground_truth(
    dir: &Path,
    frames: &[Frame],
    classes: &mut ClassSet,
    copies: &BTreeMap<ClassId, usize>,
    notes: &mut LoadNotes,
) -> Result<GroundTruth, DatasetError> {
    let mut boxes_per_frame = Vec::with_capacity(frames.len());
    let mut segments: BTreeMap<u32, (ClassId, Vec<Vec<[f32; 3]>>)> = BTreeMap::new();
    let (mut specks, mut fragments, mut missing) = (0usize, 0usize, 0usize);
    for f in frames {
        let path = dir.join("segm").join(format!("{}.segm.png", f.name));
        if !path.is_file() {
            missing += 1;
            boxes_per_frame.push(Vec::new());
            continue;
        }
        let (w, h, labels) = read_labels(&path)?;
        if (w, h) != (f.intrinsics.width, f.intrinsics.height) {
            return Err(DatasetError::format(
                &path,
                None,
                format!("{w}x{h}, its colour image is {}x{}", f.intrinsics.width, f.intrinsics.height),
            ));
        }
        let mut by_label: BTreeMap<u8, Vec<usize>> = BTreeMap::new();
        for (p, &v) in labels.iter().enumerate() {
            if v != 0 {
                by_label.entry(v).or_default().push(p);
            }
        }
        let depth = match &f.source {
            FrameSource::Files { depth_path, depth_units_per_m, depth_encoding, .. } => {
                DepthImage::read_encoded(depth_path, *depth_units_per_m, *depth_encoding).map_err(|e| {
                    DatasetError::Format { path: depth_path.clone(), line: None, message: e.to_string() }
                })?
            }
            FrameSource::InMemory(images) => images.depth.clone(),
        };
        if (depth.width, depth.height) != (w, h) {
            return Err(DatasetError::format(
                &path,
                None,
                format!("{w}x{h}, the frame's depth is {}x{}", depth.width, depth.height),
            ));
        }
        let mut boxes = Vec::new();
        for (v, pixels) in by_label {
            let k = v / LABEL_STEP;
            if v % LABEL_STEP != 0 || k == 0 || k as usize > APC_2016_OBJECTS.len() {
                return Err(DatasetError::format(
                    &path,
                    None,
                    format!(
                        "label {v} at pixel ({}, {}): expected 6 k for object k in 1..=39 (0 = background)",
                        pixels[0] % w as usize,
                        pixels[0] / w as usize
                    ),
                ));
            }
            let name = APC_2016_OBJECTS[k as usize - 1];
            let class = match classes.id_of(name) {
                Some(id) => id,
                None => {
                    notes.warnings.push(format!(
                        "{}: {name} is labelled but not listed in cam.info.txt; evaluated as the scene's object too",
                        path.display()
                    ));
                    classes.add(ObjectClass {
                        name: name.into(),
                        evaluated: true,
                        transparent: TRANSPARENT_OBJECTS.contains(&name),
                    })
                }
            };
            let n_copies = copies.get(&class).copied().unwrap_or(1);
            let (instances, s) = instances_in_frame(pixels, w as usize, n_copies);
            specks += s;
            if instances.is_empty() {
                fragments += 1;
                continue;
            }
            for (q, inst) in instances.iter().enumerate() {
                let instance = class.0 as u32 * 16 + q as u32;
                boxes.push(GtBox { instance, class, bbox: box_of(inst, w as usize), visible_fraction: None });
                if let Some(pose) = &f.world_from_camera {
                    let seg = &mut segments.entry(instance).or_insert((class, Vec::new())).1;
                    seg.push(segment_points(inst, &labels, v, w as usize, &depth, &f.intrinsics, pose));
                }
            }
        }
        boxes_per_frame.push(boxes);
    }
    let objects = segments
        .into_iter()
        .map(|(instance, (class, views))| GtObject { instance, class, segment_in_world_m: fuse_views(views) })
        .collect::<Vec<_>>();
    let n_boxes: usize = boxes_per_frame.iter().map(Vec::len).sum();
    notes.found.push(format!(
        "ground truth from segm/: {n_boxes} boxes of {} objects; {specks} specks left out (components under {:.0}% of \
         the object's pixels in the frame or {SPECK_MIN_PIXELS} px), {fragments} fragments under {MIN_BOX_PIXELS} px not boxed",
        objects.len(),
        SPECK_FRACTION * 100.0
    ));
    if missing > 0 {
        notes.warnings.push(format!("{missing} frames have no segm/ label image: no boxes in them"));
    }
    Ok(GroundTruth { objects, boxes_per_frame })
}

/// One frame's view of an object instance in the world: its interior pixels (all eight
/// neighbours share its label: the outline's pixels take depth from what is behind the
/// object) whose depth lies within four robust standard deviations (at least 2 cm) of their
/// median depth, back-projected.
fn segment_points(
    pixels: &[usize],
    labels: &[u8],
    label: u8,
    w: usize,
    depth: &DepthImage,
    k: &Intrinsics,
    world_from_camera: &Pose,
) -> Vec<[f32; 3]> {
    let h = labels.len() / w.max(1);
    let interior = |p: usize| {
        let (x, y) = (p % w, p / w);
        x > 0
            && y > 0
            && x + 1 < w
            && y + 1 < h
            && [p - w - 1, p - w, p - w + 1, p - 1, p + 1, p + w - 1, p + w, p + w + 1]
                .iter()
                .all(|&q| labels[q] == label)
    };
    let measured: Vec<(usize, f32)> = pixels
        .iter()
        .filter(|&&p| interior(p))
        .filter_map(|&p| depth.get((p % w) as u32, (p / w) as u32).map(|z| (p, z)))
        .collect();
    if measured.is_empty() {
        return Vec::new();
    }
    let median = |mut v: Vec<f32>| {
        v.sort_by(f32::total_cmp);
        v[v.len() / 2]
    };
    let m = median(measured.iter().map(|&(_, z)| z).collect());
    let mad = median(measured.iter().map(|&(_, z)| (z - m).abs()).collect());
    let tol = (4.0 * 1.4826 * mad).max(0.02);
    measured
        .into_iter()
        .filter(|&(_, z)| (z - m).abs() <= tol)
        .map(|(p, z)| {
            let c = k.backproject_pixel((p % w) as u32, (p / w) as u32, z as f64);
            let q = world_from_camera.transform_point(c);
            [q[0] as f32, q[1] as f32, q[2] as f32]
        })
        .collect()
}

/// An object's views as one segment: one point per voxel of [`SEGMENT_VOXEL_M`] (the first
/// seen), and, for an object seen in three frames or more, only the voxels two frames or
/// more agree on (a voxel one view alone puts there is a registration or depth error).
fn fuse_views(views: Vec<Vec<[f32; 3]>>) -> Vec<[f32; 3]> {
    let seen_in = views.iter().filter(|v| !v.is_empty()).count();
    let need = if seen_in >= 3 { 2 } else { 1 };
    let mut voxels: BTreeMap<[i64; 3], ([f32; 3], usize, usize)> = BTreeMap::new();
    for (k, view) in views.iter().enumerate() {
        for p in view {
            let e = voxels.entry(p.map(|v| (v / SEGMENT_VOXEL_M).floor() as i64)).or_insert((*p, 0, usize::MAX));
            if e.2 != k {
                e.1 += 1;
                e.2 = k;
            }
        }
    }
    voxels.into_values().filter(|&(_, n, _)| n >= need).map(|(p, _, _)| p).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_bits_rotate_back_as_read_depth_m_reads_them() {
        // readDepth.m: bitor(bitshift(d, 13), bitshift(d, -3)) on uint16.
        for d in [0u16, 1, 7, 8, 5185, 9999, 0xFFFF] {
            let stored = DepthEncoding::RotatedLeft3.encode(d);
            let matlab = ((stored as u32) << 13 | (stored as u32) >> 3) & 0xFFFF;
            assert_eq!(matlab as u16, d);
            assert_eq!(DepthEncoding::RotatedLeft3.decode(stored), d);
        }
    }

    #[test]
    fn specks_are_left_out_and_fragments_get_no_box() {
        // A 20x10 block, a 3-pixel speck far away, and a 30-pixel piece (1.5%: kept).
        let w = 100;
        let mut px: Vec<usize> = (0..10).flat_map(|y| (0..20).map(move |x| y * w + x)).collect();
        px.extend([50 * w + 90, 50 * w + 91, 51 * w + 90]);
        px.extend((0..30).map(|x| 20 * w + 40 + x));
        px.sort_unstable();
        let (inst, specks) = instances_in_frame(px, w, 1);
        assert_eq!(specks, 1);
        assert_eq!(inst.len(), 1);
        assert_eq!(box_of(&inst[0], w), Box2::new(0.0, 0.0, 70.0, 21.0));
        // Under 100 pixels in all: no box.
        let small: Vec<usize> = (0..9).flat_map(|y| (0..10).map(move |x| y * w + x)).collect();
        assert!(instances_in_frame(small, w, 1).0.is_empty());
        // Two copies: two boxes.
        let mut two: Vec<usize> = (0..10).flat_map(|y| (0..20).map(move |x| y * w + x)).collect();
        two.extend((30..40).flat_map(|y| (50..70).map(move |x| y * w + x)));
        two.sort_unstable();
        let (inst, _) = instances_in_frame(two, w, 2);
        assert_eq!(inst.len(), 2);
    }

    #[test]
    fn cam_info_is_read_and_bad_files_name_the_line() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join(INFO_FILE);
        let good = "# Environment: shelf\n# Bin ID: B\n# Objects: [\"kleenex_tissue_box\",\"i_am_a_bunny_book\"]\n\n\
            # Color camera intrinsic matrix\n 6.1e+02\t 0\t 3.0e+02\t\n 0\t 6.1e+02\t 2.4e+02\t\n 0\t 0\t 1\t\n\n\
            # Camera-to-world extrinsic matrix (camera pose) for frame-000000\n 1 0 0 1\n 0 1 0 2\n 0 0 1 3\n 0 0 0 1\n";
        std::fs::write(&p, good).unwrap();
        let info = read_cam_info(&p).unwrap();
        assert_eq!(info.environment, "shelf");
        assert_eq!(info.bin.as_deref(), Some("B"));
        assert_eq!(info.objects, ["kleenex_tissue_box", "i_am_a_bunny_book"]);
        assert_eq!(info.color_k[0][2], 300.0);
        assert_eq!(info.poses["frame-000000"][1][3], 2.0);
        for (text, says) in [
            (good.replace("shelf", "bench"), "environment"),
            (good.replace("# Bin ID: B\n", ""), "Bin ID"),
            (good.replace(" 0 1 0 2\n", " 0 1 0\n"), "4x4"),
            (good.replace(" 0 0 1 3", " 0 0 x 3"), "line 13"),
            (good.replace("# Objects: [\"kleenex_tissue_box\",\"i_am_a_bunny_book\"]", "# Objects: []"), "objects"),
        ] {
            std::fs::write(&p, text).unwrap();
            let e = read_cam_info(&p).unwrap_err().to_string();
            assert!(e.contains(INFO_FILE) && e.contains(says), "{says}: {e}");
        }
    }
}
