//! The paper's training sets (section 5): Turntable, Turntable Background and Scene Folds.
//!
//! * [`turntable`]: per object, 60 viewpoints chosen evenly from the BigBird views (sorted by
//!   camera then angle), 5 random crops around the object's box in each; plus a background class
//!   of random patches from background images (the paper's NYUD-V2 kitchens). Paper: 3600.
//! * [`turntable_background`]: the Turntable set plus, per object with complete masks, each
//!   chosen view's mask pasted onto random background patches. Paper: 6525.
//! * [`scene_folds`]: R-CNN labelling of the training scenes' proposals every 10th frame (IoU
//!   `> 0.5` with a ground-truth box: that object; `< 0.3` with all: background; the rest
//!   ignored), plus the ground-truth boxes themselves; crops with R-CNN's 16 px context. Paper:
//!   about 70000 per fold. [`paper_folds`] are the authors' three folds.
//!
//! **Incomplete masks.** BigBird's masks come from the depth sensor, so a transparent object
//! has (almost) none. We measure it: the object's colour silhouette in a view is the set of
//! pixels whose colour differs by more than 40 (any channel) from the backdrop colour of their
//! row (the per-channel median of the two leftmost and two rightmost pixels of the row; the
//! turntable backdrop is uniform per row). A view's *mask coverage* is
//! `|mask ∩ silhouette| / |silhouette|`; an object's is the median over its chosen views. An
//! object is incomplete when its coverage is below `min_mask_coverage` (0.8); it is then not
//! pasted. The synthetic glass bottle has no valid depth, hence empty masks and coverage 0.
//!
//! **Object layouts** ([`ObjectsLayout`]). The Turntable regimes read the objects' views from
//! one folder per class, named as the class:
//!
//! * `bigbird`: BigBird's `<object>/NP{c}_{angle}.jpg` with `<object>/masks/NP{c}_{angle}_mask.pbm`
//!   (object black); views sorted by camera then angle. A view's box is the mask's, else the
//!   colour silhouette's, else the whole image.
//! * `washington_objects`: the Washington RGB-D Object dataset (Lai et al. 2011),
//!   `<category>/<category>_<instance>/<category>_<instance>_<video>_<frame>_crop.png` with
//!   `..._maskcrop.png` beside it (same size; object pixels above 127, i.e. white). Every instance's
//!   crops are the class's views, sorted by instance, video and frame (numerically). A view's
//!   box is its mask's; when the mask is missing or empty (fewer than `max(4, w h / 1000)`
//!   pixels) the whole crop is the box, and [`TrainingCounts::views`] and
//!   [`TrainingCounts::notes`] say how often. The folder given may also be the one holding
//!   `rgbd-dataset/`. `..._depthcrop.png` and `..._loc.txt` are not needed. A Washington view's
//!   mask coverage (Turntable Background) is 1 when its mask is usable and 0 otherwise.
//!
//! Malformed input is an error naming the file and the problem: a missing class folder, a
//! folder without views, an unreadable image, a mask of another size than its image.
//!
//! Every random choice draws from a ChaCha8 generator seeded with the given seed (and the
//! object's index), so the same seed gives the same patches.

use crate::crop::crop_with_context;
use crate::pbm::{Mask, read_pbm};
use crate::{DetectError, ap::iou};
use countertop_core::{Box2, ClassSet, Proposal2d, Rgb8Image, Scene};
use countertop_traits::Patch;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Patches of one class in a training set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassCount {
    /// Class index (`classes.len()` for background).
    pub class: usize,
    /// Class name (`background` for the background class).
    pub name: String,
    /// Number of patches.
    pub patches: usize,
}

/// An object's measured mask completeness (Turntable Background).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaskCompleteness {
    /// Object (class) name.
    pub name: String,
    /// Median over the chosen views of `|mask ∩ colour silhouette| / |colour silhouette|`.
    pub coverage: f64,
    /// Whether its masks were pasted (coverage `>= min_mask_coverage`).
    pub pasted: bool,
}

/// The turntable views of one object class (Turntable regimes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewCount {
    /// Class name.
    pub name: String,
    /// Views found on disk (every instance's, for the Washington layout).
    pub found: usize,
    /// Views used (`viewpoints` of them, spread evenly).
    pub used: usize,
    /// Used views whose box is not their mask's: the Washington layout's missing or empty masks
    /// (the whole crop is the box), BigBird's empty masks (the colour silhouette's box, or the
    /// whole image).
    pub box_fallbacks: usize,
}

/// What a training set holds.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TrainingCounts {
    /// Per class, objects then background (last).
    pub per_class: Vec<ClassCount>,
    /// All patches.
    pub total: usize,
    /// Mask completeness per object (Turntable Background only).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub masks: Vec<MaskCompleteness>,
    /// Proposals left out by R-CNN labelling, IoU in `[0.3, 0.5]` (Scene Folds only).
    #[serde(default)]
    pub ignored_proposals: usize,
    /// Turntable views per object (Turntable regimes only).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub views: Vec<ViewCount>,
    /// What the builder noticed in its input (e.g. masks it could not use), one line each.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
}

/// Patches and their counts.
#[derive(Debug, Clone)]
pub struct TrainingSet {
    /// Labelled patches (`label == classes.len()` is background).
    pub patches: Vec<Patch>,
    /// Counts per class.
    pub counts: TrainingCounts,
}

impl TrainingSet {
    fn new(classes: &ClassSet, patches: Vec<Patch>) -> Self {
        let n = classes.classes.len();
        let mut per_class: Vec<ClassCount> = classes
            .classes
            .iter()
            .enumerate()
            .map(|(class, c)| ClassCount { class, name: c.name.clone(), patches: 0 })
            .collect();
        per_class.push(ClassCount { class: n, name: "background".into(), patches: 0 });
        for p in &patches {
            per_class[p.label.min(n)].patches += 1;
        }
        let total = patches.len();
        Self {
            patches,
            counts: TrainingCounts {
                per_class,
                total,
                masks: Vec::new(),
                ignored_proposals: 0,
                views: Vec::new(),
                notes: Vec::new(),
            },
        }
    }
}

fn default_viewpoints() -> usize {
    60
}
fn default_crops_per_view() -> usize {
    5
}
fn default_background_patches() -> usize {
    300
}
fn default_crop_scale() -> [f32; 2] {
    [1.1, 1.5]
}
fn default_background_side() -> [f32; 2] {
    [0.15, 0.6]
}
fn default_patch_max_side() -> u32 {
    256
}
fn default_pastes_per_view() -> usize {
    5
}
fn default_min_mask_coverage() -> f64 {
    0.8
}

/// Settings of [`turntable`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TurntableParams {
    /// Views per object, chosen evenly among those on disk (paper: 60); all if fewer.
    #[serde(default = "default_viewpoints")]
    pub viewpoints: usize,
    /// Random crops per view (paper: 5).
    #[serde(default = "default_crops_per_view")]
    pub crops_per_view: usize,
    /// Background patches (paper: 3600 - 11 x 60 x 5 = 300).
    #[serde(default = "default_background_patches")]
    pub background_patches: usize,
    /// Crop side over the object box side, drawn uniformly from `[lo, hi]`, `1 <= lo <= hi`;
    /// the crop's centre moves at most so far that the box stays inside it.
    #[serde(default = "default_crop_scale")]
    pub crop_scale: [f32; 2],
    /// Background patch side over the background image's shorter side, `[lo, hi]` in `(0, 1]`.
    #[serde(default = "default_background_side")]
    pub background_side: [f32; 2],
    /// Patches with a longer side are scaled down to it (pixels, `>= 1`), to bound memory.
    #[serde(default = "default_patch_max_side")]
    pub patch_max_side: u32,
}

impl Default for TurntableParams {
    fn default() -> Self {
        Self {
            viewpoints: default_viewpoints(),
            crops_per_view: default_crops_per_view(),
            background_patches: default_background_patches(),
            crop_scale: default_crop_scale(),
            background_side: default_background_side(),
            patch_max_side: default_patch_max_side(),
        }
    }
}

impl TurntableParams {
    fn check(&self) -> Result<(), DetectError> {
        let bad = |f: &str, e: String| Err(DetectError::Input(format!("turntable.{f}: {e}")));
        let [lo, hi] = self.crop_scale;
        if !(lo >= 1.0 && hi >= lo && hi.is_finite()) {
            return bad("crop_scale", format!("expected [lo, hi] with 1 <= lo <= hi, found [{lo}, {hi}]"));
        }
        let [lo, hi] = self.background_side;
        if !(lo > 0.0 && hi >= lo && hi <= 1.0) {
            return bad("background_side", format!("expected [lo, hi] with 0 < lo <= hi <= 1, found [{lo}, {hi}]"));
        }
        if self.patch_max_side == 0 {
            return bad("patch_max_side", "expected at least 1, found 0".into());
        }
        if self.viewpoints == 0 {
            return bad("viewpoints", "expected at least 1, found 0".into());
        }
        Ok(())
    }
}

/// Settings of [`turntable_background`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TurntableBackgroundParams {
    /// The Turntable part.
    #[serde(default)]
    pub turntable: TurntableParams,
    /// Pasted patches per chosen view of each complete object.
    #[serde(default = "default_pastes_per_view")]
    pub pastes_per_view: usize,
    /// Objects whose median mask coverage is below this are not pasted, in `[0, 1]`.
    #[serde(default = "default_min_mask_coverage")]
    pub min_mask_coverage: f64,
}

impl Default for TurntableBackgroundParams {
    fn default() -> Self {
        Self {
            turntable: TurntableParams::default(),
            pastes_per_view: default_pastes_per_view(),
            min_mask_coverage: default_min_mask_coverage(),
        }
    }
}

/// How a folder of turntable objects is laid out (module docs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectsLayout {
    /// BigBird: `<object>/NP{c}_{angle}.jpg`, `<object>/masks/NP{c}_{angle}_mask.pbm`.
    #[default]
    Bigbird,
    /// Washington RGB-D Object: `<category>/<category>_<instance>/..._crop.png`, `..._maskcrop.png`.
    WashingtonObjects,
}

impl ObjectsLayout {
    /// The name in configuration files (`bigbird`, `washington_objects`).
    pub fn name(self) -> &'static str {
        match self {
            ObjectsLayout::Bigbird => "bigbird",
            ObjectsLayout::WashingtonObjects => "washington_objects",
        }
    }
}

/// A folder of turntable objects, one sub-folder per class, and its layout.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TurntableObjects {
    /// The folder (for `washington_objects`, it or the folder holding `rgbd-dataset/`).
    pub path: PathBuf,
    /// Its layout.
    pub layout: ObjectsLayout,
}

impl TurntableObjects {
    /// A BigBird-layout folder.
    pub fn bigbird(path: impl Into<PathBuf>) -> Self {
        Self { path: path.into(), layout: ObjectsLayout::Bigbird }
    }

    /// A Washington RGB-D Object-layout folder.
    pub fn washington(path: impl Into<PathBuf>) -> Self {
        Self { path: path.into(), layout: ObjectsLayout::WashingtonObjects }
    }
}

/// One turntable view on disk.
struct View {
    color: PathBuf,
    mask: PathBuf,
    layout: ObjectsLayout,
}

/// The views of one BigBird object folder, `NP{c}_{angle}.jpg` with `masks/NP{c}_{angle}_mask.pbm`,
/// sorted by camera then angle.
fn list_views(dir: &Path) -> Result<Vec<View>, DetectError> {
    let rd = std::fs::read_dir(dir).map_err(|source| DetectError::Io { path: dir.to_owned(), source })?;
    let mut views = Vec::new();
    for entry in rd {
        let entry = entry.map_err(|source| DetectError::Io { path: dir.to_owned(), source })?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(stem) = name.strip_suffix(".jpg") else { continue };
        let Some((cam, angle)) = stem.strip_prefix("NP").and_then(|s| s.split_once('_')) else { continue };
        let (Ok(cam), Ok(angle)) = (cam.parse::<u32>(), angle.parse::<u32>()) else { continue };
        views.push((
            (cam, angle),
            View {
                color: entry.path(),
                mask: dir.join("masks").join(format!("{stem}_mask.pbm")),
                layout: ObjectsLayout::Bigbird,
            },
        ));
    }
    views.sort_by_key(|(k, _)| *k);
    Ok(views.into_iter().map(|(_, v)| v).collect())
}

/// The views of one Washington RGB-D Object category folder: every instance folder
/// `<category>_<n>`, its `<category>_<n>_<video>_<frame>_crop.png` with `..._maskcrop.png`,
/// sorted by instance, video and frame.
fn list_washington_views(dir: &Path, category: &str) -> Result<Vec<View>, DetectError> {
    let read = |d: &Path| -> Result<Vec<(String, PathBuf)>, DetectError> {
        let rd = std::fs::read_dir(d).map_err(|source| DetectError::Io { path: d.to_owned(), source })?;
        let mut out = Vec::new();
        for entry in rd {
            let entry = entry.map_err(|source| DetectError::Io { path: d.to_owned(), source })?;
            out.push((entry.file_name().to_string_lossy().into_owned(), entry.path()));
        }
        Ok(out)
    };
    let mut instances: Vec<(u32, String, PathBuf)> = read(dir)?
        .into_iter()
        .filter(|(_, p)| p.is_dir())
        .filter_map(|(name, p)| {
            let n = name.strip_prefix(category)?.strip_prefix('_')?.parse::<u32>().ok()?;
            Some((n, name, p))
        })
        .collect();
    if instances.is_empty() {
        return Err(DetectError::Input(format!(
            "{}: no instance folders {category}_<n> (expected the Washington RGB-D Object layout \
             <category>/<category>_<instance>/<category>_<instance>_<video>_<frame>_crop.png)",
            dir.display()
        )));
    }
    instances.sort();
    let mut views = Vec::new();
    for (n, name, inst_dir) in instances {
        for (file, path) in read(&inst_dir)? {
            let Some(stem) = file.strip_suffix("_crop.png") else { continue };
            let Some((video, frame)) =
                stem.strip_prefix(name.as_str()).and_then(|s| s.strip_prefix('_')).and_then(|s| s.split_once('_'))
            else {
                continue;
            };
            let (Ok(video), Ok(frame)) = (video.parse::<u32>(), frame.parse::<u32>()) else { continue };
            views.push((
                (n, video, frame),
                View {
                    color: path,
                    mask: inst_dir.join(format!("{stem}_maskcrop.png")),
                    layout: ObjectsLayout::WashingtonObjects,
                },
            ));
        }
    }
    views.sort_by_key(|(k, _)| *k);
    Ok(views.into_iter().map(|(_, v)| v).collect())
}

/// A Washington mask crop: 8-bit (or any depth) grey, object above 127. `Ok(None)` when the
/// file does not exist.
fn read_mask_png(path: &Path) -> Result<Option<Mask>, DetectError> {
    if !path.exists() {
        return Ok(None);
    }
    let img = image::open(path)
        .map_err(|e| DetectError::Format { path: path.to_owned(), message: format!("unreadable mask image: {e}") })?
        .to_luma8();
    let (width, height) = img.dimensions();
    Ok(Some(Mask { width, height, bits: img.into_raw().into_iter().map(|v| v > 127).collect() }))
}

/// `k` of `n` indices spread evenly: `floor(i n / k)`.
fn evenly(n: usize, k: usize) -> Vec<usize> {
    if n <= k { (0..n).collect() } else { (0..k).map(|i| i * n / k).collect() }
}

/// The bounding box of the set pixels, `None` if there are none.
fn mask_box(width: u32, height: u32, on: impl Fn(u32, u32) -> bool) -> Option<Box2> {
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
    for j in 0..height {
        for i in 0..width {
            if on(i, j) {
                x0 = x0.min(i);
                y0 = y0.min(j);
                x1 = x1.max(i);
                y1 = y1.max(j);
            }
        }
    }
    (x0 != u32::MAX).then(|| Box2::from_pixel_range(x0, y0, x1, y1))
}

/// The colour silhouette (see the module docs): pixels differing by more than 40 from their
/// row's backdrop colour.
fn silhouette(img: &Rgb8Image) -> Vec<bool> {
    let (w, h) = (img.width, img.height);
    let mut out = vec![false; w as usize * h as usize];
    if w < 4 {
        return out;
    }
    for j in 0..h {
        let samples = [img.get(0, j), img.get(1, j), img.get(w - 2, j), img.get(w - 1, j)];
        let mut reference = [0u8; 3];
        for (c, r) in reference.iter_mut().enumerate() {
            let mut v: Vec<u8> = samples.iter().map(|s| s[c]).collect();
            v.sort_unstable();
            *r = ((v[1] as u16 + v[2] as u16) / 2) as u8;
        }
        for i in 0..w {
            let p = img.get(i, j);
            out[(j * w + i) as usize] = (0..3).any(|c| (p[c] as i16 - reference[c] as i16).abs() > 40);
        }
    }
    out
}

/// `|mask ∩ silhouette| / |silhouette|` (1 for an empty silhouette with a non-empty mask, 0 when
/// both are empty).
fn coverage(mask: &Mask, sil: &[bool]) -> f64 {
    let s = sil.iter().filter(|v| **v).count();
    let both = mask.bits.iter().zip(sil).filter(|(m, s)| **m && **s).count();
    if s > 0 {
        both as f64 / s as f64
    } else if mask.bits.iter().any(|v| *v) {
        1.0
    } else {
        0.0
    }
}

/// A loaded turntable view: colour, mask, and the object's box (mask box, else the colour
/// silhouette's box, else the whole image).
struct LoadedView {
    color: Rgb8Image,
    mask: Mask,
    bbox: Box2,
    coverage: f64,
    /// The box is not the mask's.
    box_fallback: bool,
}

/// Pixels a mask needs to give a view's box.
fn min_mask_pixels(w: u32, h: u32) -> usize {
    (w as usize * h as usize / 1000).max(4)
}

fn load_view(v: &View) -> Result<LoadedView, DetectError> {
    match v.layout {
        ObjectsLayout::Bigbird => load_bigbird_view(v),
        ObjectsLayout::WashingtonObjects => load_washington_view(v),
    }
}

fn check_mask_size(v: &View, mask: &Mask, color: &Rgb8Image) -> Result<(), DetectError> {
    if (mask.width, mask.height) != (color.width, color.height) {
        return Err(DetectError::Format {
            path: v.mask.clone(),
            message: format!(
                "mask is {}x{}, expected the colour image's {}x{} ({})",
                mask.width,
                mask.height,
                color.width,
                color.height,
                v.color.display()
            ),
        });
    }
    Ok(())
}

fn load_washington_view(v: &View) -> Result<LoadedView, DetectError> {
    let color = Rgb8Image::read(&v.color)?;
    let (w, h) = (color.width, color.height);
    let mask = match read_mask_png(&v.mask)? {
        Some(m) => {
            check_mask_size(v, &m, &color)?;
            m
        }
        None => Mask { width: w, height: h, bits: vec![false; w as usize * h as usize] },
    };
    let usable = mask.bits.iter().filter(|b| **b).count() >= min_mask_pixels(w, h);
    let bbox = if usable { mask_box(w, h, |i, j| mask.get(i, j)) } else { None };
    let box_fallback = bbox.is_none();
    let bbox = bbox.unwrap_or(Box2::new(0.0, 0.0, w as f32, h as f32));
    Ok(LoadedView { color, mask, bbox, coverage: if usable { 1.0 } else { 0.0 }, box_fallback })
}

fn load_bigbird_view(v: &View) -> Result<LoadedView, DetectError> {
    let color = Rgb8Image::read(&v.color)?;
    let mask = read_pbm(&v.mask)?;
    check_mask_size(v, &mask, &color)?;
    let sil = silhouette(&color);
    let (w, h) = (color.width, color.height);
    let from_mask = if mask.bits.iter().filter(|b| **b).count() >= min_mask_pixels(w, h) {
        mask_box(w, h, |i, j| mask.get(i, j))
    } else {
        None
    };
    let box_fallback = from_mask.is_none();
    let bbox = from_mask
        .or_else(|| mask_box(w, h, |i, j| sil[(j * w + i) as usize]))
        .unwrap_or(Box2::new(0.0, 0.0, w as f32, h as f32));
    let coverage = coverage(&mask, &sil);
    Ok(LoadedView { color, mask, bbox, coverage, box_fallback })
}

/// A random box around `bbox`: side `s` times the box's (`s` uniform in `scale`), centre moved
/// by at most `(s - 1) / 2` box sides so the box stays inside; clipped to the image.
fn crop_around(rng: &mut ChaCha8Rng, bbox: &Box2, scale: [f32; 2], width: u32, height: u32) -> Option<Box2> {
    let s = if scale[1] > scale[0] { rng.random_range(scale[0]..=scale[1]) } else { scale[0] };
    let (w, h) = (bbox.width() * s, bbox.height() * s);
    let slack = 0.5 * (s - 1.0);
    let dx = if slack > 0.0 { rng.random_range(-slack..=slack) * bbox.width() } else { 0.0 };
    let dy = if slack > 0.0 { rng.random_range(-slack..=slack) * bbox.height() } else { 0.0 };
    let (cx, cy) = (0.5 * (bbox.min_x + bbox.max_x) + dx, 0.5 * (bbox.min_y + bbox.max_y) + dy);
    Box2::new(cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h).clip(width, height)
}

/// Scale down so that the longer side is at most `max_side`.
pub(crate) fn limit_side(img: Rgb8Image, max_side: u32) -> Rgb8Image {
    let long = img.width.max(img.height);
    if long <= max_side {
        return img;
    }
    let s = max_side as f64 / long as f64;
    let (w, h) = (((img.width as f64 * s).round() as u32).max(1), ((img.height as f64 * s).round() as u32).max(1));
    resize(&img, w, h)
}

fn resize(img: &Rgb8Image, w: u32, h: u32) -> Rgb8Image {
    match image::RgbImage::from_raw(img.width, img.height, img.data.clone()) {
        Some(buf) => {
            let out = image::imageops::resize(&buf, w, h, image::imageops::FilterType::Triangle);
            Rgb8Image { width: w, height: h, data: out.into_raw() }
        }
        None => Rgb8Image::new(w, h),
    }
}

fn crop_box(img: &Rgb8Image, b: &Box2) -> Option<Rgb8Image> {
    countertop_traits::crop(img, b).filter(|c| c.width > 0 && c.height > 0)
}

/// The most background images read from NYU Depth V2's labeled file (it has 225 kitchens).
const MAX_NYUD_BACKGROUNDS: usize = 2000;

/// The background images of a folder (`.png`, `.jpg`, `.jpeg`), sorted by name, or the
/// kitchens of NYU Depth V2's labeled file (`nyu_depth_v2_labeled.mat`, the paper's
/// backgrounds; needs `--features countertop-datasets/hdf5`).
fn load_backgrounds(dir: &Path) -> Result<Vec<Rgb8Image>, DetectError> {
    if dir.is_file() && dir.extension().is_some_and(|e| e.eq_ignore_ascii_case("mat")) {
        return countertop_datasets::nyud::scene_type_images(dir, "kitchen", MAX_NYUD_BACKGROUNDS)
            .map_err(|e| DetectError::Input(format!("backgrounds: {e}")));
    }
    let rd = std::fs::read_dir(dir).map_err(|source| DetectError::Io { path: dir.to_owned(), source })?;
    let mut paths: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
        })
        .collect();
    paths.sort();
    if paths.is_empty() {
        return Err(DetectError::Input(format!("{}: no background images (.png, .jpg) found", dir.display())));
    }
    paths.iter().map(|p| Rgb8Image::read(p).map_err(DetectError::from)).collect()
}

/// A random background region of the given aspect (`w / h`), side fraction in `side`.
fn background_region(rng: &mut ChaCha8Rng, img: &Rgb8Image, side: [f32; 2], aspect: f32) -> Box2 {
    let short = img.width.min(img.height) as f32;
    let f = if side[1] > side[0] { rng.random_range(side[0]..=side[1]) } else { side[0] };
    let mut h = (f * short).max(1.0);
    let mut w = (h * aspect).max(1.0);
    if w > img.width as f32 {
        h *= img.width as f32 / w;
        w = img.width as f32;
    }
    if h > img.height as f32 {
        w *= img.height as f32 / h;
        h = img.height as f32;
    }
    let (w, h) = (w.round().max(1.0), h.round().max(1.0));
    let x = rng.random_range(0.0..=(img.width as f32 - w).max(0.0)).floor();
    let y = rng.random_range(0.0..=(img.height as f32 - h).max(0.0)).floor();
    Box2::new(x, y, x + w, y + h)
}

fn object_dir(objects: &TurntableObjects, name: &str) -> Result<PathBuf, DetectError> {
    let mut dir = objects.path.join(name);
    if objects.layout == ObjectsLayout::WashingtonObjects && !dir.is_dir() {
        let nested = objects.path.join("rgbd-dataset").join(name);
        if nested.is_dir() {
            dir = nested;
        }
    }
    if !dir.is_dir() {
        let expected = match objects.layout {
            ObjectsLayout::Bigbird => "BigBird's <object>/NP<c>_<angle>.jpg",
            ObjectsLayout::WashingtonObjects => {
                "Washington RGB-D Object's <category>/<category>_<instance>/<category>_<instance>_<video>_<frame>_crop.png"
            }
        };
        return Err(DetectError::Input(format!(
            "{}: no folder for class {name:?} (expected {expected})",
            dir.display()
        )));
    }
    Ok(dir)
}

/// The chosen views of every class, loaded; per class what was found; notes on the masks.
struct LoadedObjects {
    views: Vec<Vec<LoadedView>>,
    counts: Vec<ViewCount>,
    notes: Vec<String>,
}

/// The chosen views of every class, loaded, and per class what was found.
fn load_objects(
    objects: &TurntableObjects,
    classes: &ClassSet,
    viewpoints: usize,
) -> Result<LoadedObjects, DetectError> {
    let (mut loaded, mut counts, mut notes) = (Vec::new(), Vec::new(), Vec::new());
    for c in &classes.classes {
        let dir = object_dir(objects, &c.name)?;
        let views = match objects.layout {
            ObjectsLayout::Bigbird => list_views(&dir)?,
            ObjectsLayout::WashingtonObjects => list_washington_views(&dir, &c.name)?,
        };
        if views.is_empty() {
            let expected = match objects.layout {
                ObjectsLayout::Bigbird => "NP<c>_<angle>.jpg".to_string(),
                ObjectsLayout::WashingtonObjects => format!("{0}_<n>/{0}_<n>_<video>_<frame>_crop.png", c.name),
            };
            return Err(DetectError::Input(format!("{}: no {expected} views", dir.display())));
        }
        let chosen: Vec<LoadedView> =
            evenly(views.len(), viewpoints).into_iter().map(|k| load_view(&views[k])).collect::<Result<_, _>>()?;
        let fallbacks = chosen.iter().filter(|v| v.box_fallback).count();
        if fallbacks > 0 {
            let instead = match objects.layout {
                ObjectsLayout::Bigbird => "the colour silhouette's box (or the whole image)",
                ObjectsLayout::WashingtonObjects => "the whole crop",
            };
            notes.push(format!(
                "{}: {fallbacks} of {} views have a missing or empty mask; their box is {instead}",
                c.name,
                chosen.len()
            ));
        }
        counts.push(ViewCount {
            name: c.name.clone(),
            found: views.len(),
            used: chosen.len(),
            box_fallbacks: fallbacks,
        });
        loaded.push(chosen);
    }
    Ok(LoadedObjects { views: loaded, counts, notes })
}

fn rng_for(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

fn turntable_patches(
    objects: &[Vec<LoadedView>],
    backgrounds: &[Rgb8Image],
    params: &TurntableParams,
    seed: u64,
) -> Vec<Patch> {
    let mut patches = Vec::new();
    for (label, views) in objects.iter().enumerate() {
        let mut rng = rng_for(seed, label as u64);
        for v in views {
            for _ in 0..params.crops_per_view {
                let b = crop_around(&mut rng, &v.bbox, params.crop_scale, v.color.width, v.color.height);
                if let Some(image) = b.and_then(|b| crop_box(&v.color, &b)) {
                    patches.push(Patch { image: limit_side(image, params.patch_max_side), label });
                }
            }
        }
    }
    let bg_label = objects.len();
    let mut rng = rng_for(seed, 1 << 32);
    for _ in 0..params.background_patches {
        let img = &backgrounds[rng.random_range(0..backgrounds.len())];
        let aspect = rng.random_range(0.75f32..=1.333);
        let b = background_region(&mut rng, img, params.background_side, aspect);
        if let Some(image) = crop_box(img, &b) {
            patches.push(Patch { image: limit_side(image, params.patch_max_side), label: bg_label });
        }
    }
    patches
}

/// The Turntable training set: for each class of `classes` (label = its index), the folder
/// `bigbird_dir/<class name>` in BigBird's layout; background patches from the images in
/// `backgrounds_dir`. [`turntable_from`] reads other layouts.
pub fn turntable(
    bigbird_dir: &Path,
    classes: &ClassSet,
    backgrounds_dir: &Path,
    params: &TurntableParams,
    seed: u64,
) -> Result<TrainingSet, DetectError> {
    turntable_from(&TurntableObjects::bigbird(bigbird_dir), classes, backgrounds_dir, params, seed)
}

/// [`turntable`] for objects in any [`ObjectsLayout`]: for each class of `classes` (label = its
/// index), the folder `objects.path/<class name>`. The counts list the views per class
/// ([`TrainingCounts::views`]) and note masks that could not give a box.
pub fn turntable_from(
    objects: &TurntableObjects,
    classes: &ClassSet,
    backgrounds_dir: &Path,
    params: &TurntableParams,
    seed: u64,
) -> Result<TrainingSet, DetectError> {
    params.check()?;
    let loaded = load_objects(objects, classes, params.viewpoints)?;
    let backgrounds = load_backgrounds(backgrounds_dir)?;
    let mut set = TrainingSet::new(classes, turntable_patches(&loaded.views, &backgrounds, params, seed));
    set.counts.views = loaded.counts;
    set.counts.notes = loaded.notes;
    Ok(set)
}

/// The Turntable Background training set: [`turntable`]'s patches plus, for every object whose
/// masks are complete (module docs), `pastes_per_view` patches per chosen view: a random crop
/// around the object (as Turntable's) whose mask pixels are pasted onto a random background
/// patch of the same aspect, scaled to the crop's size. Counts include each object's measured
/// mask coverage. [`turntable_background_from`] reads other layouts.
pub fn turntable_background(
    bigbird_dir: &Path,
    classes: &ClassSet,
    backgrounds_dir: &Path,
    params: &TurntableBackgroundParams,
    seed: u64,
) -> Result<TrainingSet, DetectError> {
    turntable_background_from(&TurntableObjects::bigbird(bigbird_dir), classes, backgrounds_dir, params, seed)
}

/// [`turntable_background`] for objects in any [`ObjectsLayout`] (see [`turntable_from`]).
pub fn turntable_background_from(
    objects: &TurntableObjects,
    classes: &ClassSet,
    backgrounds_dir: &Path,
    params: &TurntableBackgroundParams,
    seed: u64,
) -> Result<TrainingSet, DetectError> {
    params.turntable.check()?;
    if !(0.0..=1.0).contains(&params.min_mask_coverage) {
        return Err(DetectError::Input(format!(
            "turntable_background.min_mask_coverage: expected a value in [0, 1], found {}",
            params.min_mask_coverage
        )));
    }
    let tp = &params.turntable;
    let LoadedObjects { views: objects, counts: views, notes } = load_objects(objects, classes, tp.viewpoints)?;
    let backgrounds = load_backgrounds(backgrounds_dir)?;
    let mut patches = turntable_patches(&objects, &backgrounds, tp, seed);
    let mut masks = Vec::new();
    for (label, views) in objects.iter().enumerate() {
        let mut cov: Vec<f64> = views.iter().map(|v| v.coverage).collect();
        cov.sort_by(f64::total_cmp);
        let median = if cov.is_empty() {
            0.0
        } else if cov.len() % 2 == 1 {
            cov[cov.len() / 2]
        } else {
            0.5 * (cov[cov.len() / 2 - 1] + cov[cov.len() / 2])
        };
        let pasted = median >= params.min_mask_coverage;
        masks.push(MaskCompleteness { name: classes.classes[label].name.clone(), coverage: median, pasted });
        if !pasted {
            continue;
        }
        let mut rng = rng_for(seed, (2 << 32) + label as u64);
        for v in views {
            for _ in 0..params.pastes_per_view {
                let Some(b) = crop_around(&mut rng, &v.bbox, tp.crop_scale, v.color.width, v.color.height) else {
                    continue;
                };
                let (x0, y0) = (b.min_x.floor() as u32, b.min_y.floor() as u32);
                let Some(obj) = crop_box(&v.color, &b) else { continue };
                let bg_img = &backgrounds[rng.random_range(0..backgrounds.len())];
                let region =
                    background_region(&mut rng, bg_img, tp.background_side, obj.width as f32 / obj.height as f32);
                let Some(bg) = crop_box(bg_img, &region) else { continue };
                let mut out = resize(&bg, obj.width, obj.height);
                for j in 0..obj.height {
                    for i in 0..obj.width {
                        if v.mask.get(x0 + i, y0 + j) {
                            out.put(i, j, obj.get(i, j));
                        }
                    }
                }
                patches.push(Patch { image: limit_side(out, tp.patch_max_side), label });
            }
        }
    }
    let mut set = TrainingSet::new(classes, patches);
    set.counts.masks = masks;
    set.counts.views = views;
    set.counts.notes = notes;
    Ok(set)
}

/// A cross-validation fold over the nine kitchens (scene numbers 1-based).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Fold {
    /// Scenes to train on.
    pub train: Vec<usize>,
    /// Scenes to test on.
    pub test: Vec<usize>,
}

/// The authors' three folds (FORMATS.md, "GMU Kitchens").
pub fn paper_folds() -> [Fold; 3] {
    [
        Fold { train: vec![1, 3, 6, 7, 8, 9], test: vec![2, 4, 5] },
        Fold { train: vec![1, 2, 4, 5, 7, 8], test: vec![3, 6, 9] },
        Fold { train: vec![2, 3, 4, 5, 6, 9], test: vec![1, 7, 8] },
    ]
}

fn default_frame_step() -> usize {
    10
}
fn default_object_min_iou() -> f32 {
    0.5
}
fn default_background_max_iou() -> f32 {
    0.3
}
fn default_true() -> bool {
    true
}
fn default_context_px() -> f32 {
    16.0
}
fn default_input_size() -> u32 {
    227
}

/// Settings of [`scene_folds`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFoldParams {
    /// Use frames `0, step, 2 step, ...` (paper: every 10th), `>= 1`.
    #[serde(default = "default_frame_step")]
    pub frame_step: usize,
    /// A proposal with IoU **above** this with a ground-truth box is that object (0.5).
    #[serde(default = "default_object_min_iou")]
    pub object_min_iou: f32,
    /// A proposal with IoU **below** this with every ground-truth box is background (0.3).
    #[serde(default = "default_background_max_iou")]
    pub background_max_iou: f32,
    /// Add the ground-truth boxes themselves as positives (R-CNN does).
    #[serde(default = "default_true")]
    pub include_ground_truth: bool,
    /// Context in pixels of the classifier input (R-CNN: 16).
    #[serde(default = "default_context_px")]
    pub context_px: f32,
    /// The classifier's input side (AlexNet: 227).
    #[serde(default = "default_input_size")]
    pub input_size: u32,
    /// Keep at most this many background patches, drawn at random (seeded); `None` keeps all.
    #[serde(default)]
    pub max_background: Option<usize>,
    /// Patches with a longer side are scaled down to it (pixels, `>= 1`).
    #[serde(default = "default_patch_max_side")]
    pub patch_max_side: u32,
}

impl Default for SceneFoldParams {
    fn default() -> Self {
        Self {
            frame_step: default_frame_step(),
            object_min_iou: default_object_min_iou(),
            background_max_iou: default_background_max_iou(),
            include_ground_truth: true,
            context_px: default_context_px(),
            input_size: default_input_size(),
            max_background: None,
            patch_max_side: default_patch_max_side(),
        }
    }
}

/// The Scene Folds training set from training scenes, each with its 2D proposals per frame
/// (same order as `scene.frames`). Ground-truth classes map to labels by name in `classes`;
/// boxes of other classes (clutter) are not objects of interest, so proposals on them may be
/// background.
pub fn scene_folds(
    scenes: &[(&Scene, &[Vec<Proposal2d>])],
    classes: &ClassSet,
    params: &SceneFoldParams,
    seed: u64,
) -> Result<TrainingSet, DetectError> {
    let bad = |f: &str, e: String| Err(DetectError::Input(format!("scene_folds.{f}: {e}")));
    if params.frame_step == 0 {
        return bad("frame_step", "expected at least 1, found 0".into());
    }
    if !(params.background_max_iou >= 0.0
        && params.background_max_iou <= params.object_min_iou
        && params.object_min_iou <= 1.0)
    {
        return bad(
            "background_max_iou",
            format!(
                "expected 0 <= background_max_iou <= object_min_iou <= 1, found {} and {}",
                params.background_max_iou, params.object_min_iou
            ),
        );
    }
    if params.input_size == 0
        || params.context_px.is_nan()
        || params.context_px < 0.0
        || 2.0 * params.context_px >= params.input_size as f32
    {
        return bad(
            "context_px",
            format!("expected 0 <= 2 context_px < input_size, found {} and {}", params.context_px, params.input_size),
        );
    }
    if params.patch_max_side == 0 {
        return bad("patch_max_side", "expected at least 1, found 0".into());
    }
    let bg_label = classes.classes.len();
    // First the labels (cheap), then the crops, so that background subsampling happens before
    // any pixels are copied.
    struct Item {
        scene: usize,
        frame: usize,
        bbox: Box2,
        label: usize,
    }
    let mut items = Vec::new();
    let mut ignored = 0;
    for (s, (scene, proposals)) in scenes.iter().enumerate() {
        let gt = scene.ground_truth.as_ref().ok_or_else(|| {
            DetectError::Input(format!("scene {}: no ground truth, needed to label its proposals", scene.name))
        })?;
        if proposals.len() != scene.frames.len() || gt.boxes_per_frame.len() != scene.frames.len() {
            return Err(DetectError::Input(format!(
                "scene {}: {} frames, but {} proposal lists and {} ground-truth box lists (expected one per frame)",
                scene.name,
                scene.frames.len(),
                proposals.len(),
                gt.boxes_per_frame.len()
            )));
        }
        for f in (0..scene.frames.len()).step_by(params.frame_step) {
            let objects: Vec<(Box2, usize)> = gt.boxes_per_frame[f]
                .iter()
                .filter_map(|b| {
                    let name = &scene.classes.classes.get(b.class.0 as usize)?.name;
                    classes.id_of(name).map(|id| (b.bbox, id.0 as usize))
                })
                .collect();
            if params.include_ground_truth {
                items.extend(objects.iter().map(|&(bbox, label)| Item { scene: s, frame: f, bbox, label }));
            }
            for p in &proposals[f] {
                let best = objects
                    .iter()
                    .map(|(b, l)| (iou(&p.bbox, b), *l))
                    .fold((0.0f64, bg_label), |m, x| if x.0 > m.0 { x } else { m });
                let label = if best.0 > params.object_min_iou as f64 {
                    best.1
                } else if best.0 < params.background_max_iou as f64 {
                    bg_label
                } else {
                    ignored += 1;
                    continue;
                };
                items.push(Item { scene: s, frame: f, bbox: p.bbox, label });
            }
        }
    }
    if let Some(max) = params.max_background {
        let bg: Vec<usize> = (0..items.len()).filter(|&k| items[k].label == bg_label).collect();
        if bg.len() > max {
            let mut rng = rng_for(seed, 3 << 32);
            let keep: std::collections::HashSet<usize> =
                rand::seq::index::sample(&mut rng, bg.len(), max).into_iter().map(|k| bg[k]).collect();
            let mut k = 0;
            items.retain(|it| {
                let r = it.label != bg_label || keep.contains(&k);
                k += 1;
                r
            });
        }
    }
    let mut patches = Vec::with_capacity(items.len());
    let mut current: Option<((usize, usize), std::sync::Arc<countertop_core::FrameImages>)> = None;
    for it in &items {
        let key = (it.scene, it.frame);
        let images = match &current {
            Some((k, im)) if *k == key => im.clone(),
            _ => {
                let im = scenes[it.scene].0.frames[it.frame].load()?;
                current = Some((key, im.clone()));
                im
            }
        };
        if let Some(c) = crop_with_context(&images.color, &it.bbox, params.context_px, params.input_size) {
            patches.push(Patch { image: limit_side(c, params.patch_max_side), label: it.label });
        }
    }
    let mut set = TrainingSet::new(classes, patches);
    set.counts.ignored_proposals = ignored;
    Ok(set)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    #[test]
    fn evenly_spread_views_and_crops_contain_the_box() {
        assert_eq!(evenly(600, 60).iter().step_by(12).copied().collect::<Vec<_>>(), vec![0, 120, 240, 360, 480]);
        assert_eq!(evenly(600, 60)[1], 10);
        assert_eq!(evenly(5, 60), vec![0, 1, 2, 3, 4]);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let b = Box2::new(40.0, 30.0, 60.0, 70.0);
        for _ in 0..200 {
            let c = crop_around(&mut rng, &b, [1.1, 1.5], 1000, 1000).unwrap();
            assert!(c.min_x <= b.min_x + 1e-3 && c.max_x >= b.max_x - 1e-3);
            assert!(c.min_y <= b.min_y + 1e-3 && c.max_y >= b.max_y - 1e-3);
            let s = c.width() / b.width();
            assert!((1.1 - 1e-3..=1.5 + 1e-3).contains(&s), "{s}");
        }
    }

    #[test]
    fn folds_cover_every_scene_once_for_testing() {
        let folds = paper_folds();
        let mut tested: Vec<usize> = folds.iter().flat_map(|f| f.test.clone()).collect();
        tested.sort_unstable();
        assert_eq!(tested, (1..=9).collect::<Vec<_>>());
        for f in &folds {
            assert_eq!((f.train.len(), f.test.len()), (6, 3));
            assert!(f.train.iter().all(|s| !f.test.contains(s)));
        }
        assert_eq!(folds[0].test, vec![2, 4, 5]);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod nyud_backgrounds {
    use super::*;

    #[test]
    fn nyu_depth_v2s_labeled_file_gives_its_kitchens_or_says_how_to_read_it() {
        let mat = Path::new(env!("CARGO_MANIFEST_DIR")).join("../datasets/tests/fixtures/nyud/labeled_tiny.mat");
        match load_backgrounds(&mat) {
            // Built with countertop-datasets' `hdf5` feature: the fixture's two kitchen frames.
            Ok(images) => {
                assert_eq!(images.len(), 2);
                assert_eq!((images[0].width, images[0].height), (8, 6));
            }
            // Without it: the error names the file and the feature.
            Err(e) => {
                let e = e.to_string();
                assert!(e.contains("labeled_tiny.mat") && e.contains("--features countertop-datasets/hdf5"), "{e}");
            }
        }
        // Any other path is a folder of images, as before: one that is not there names itself.
        let e = load_backgrounds(Path::new("/no/such/backgrounds")).unwrap_err().to_string();
        assert!(e.contains("/no/such/backgrounds"), "{e}");
    }
}
