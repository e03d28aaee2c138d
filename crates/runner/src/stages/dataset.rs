//! Stage `dataset` (per scene): the scene's frames, classes and ground truth from its
//! [`countertop_traits::DatasetSource`].
//!
//! Artifact: `scene.json` (names, classes, per frame its intrinsics, pose and image files,
//! the loader's notes), `ground_truth.safetensors` (objects' 3D segments, boxes per frame) and,
//! for scenes the loader made (the built-in benchmark), `frames/NNNNN_color.png` and
//! `frames/NNNNN_depth.safetensors` (float32 metres, exactly as rendered). The built-in
//! benchmark renders each frame into the stage's work folder as it goes and the artifact takes
//! the files in, so no scene is ever held in memory whole; the stage's value is then read back
//! from the artifact, as a later run would load it. Frames read from a
//! dataset on disk stay there: their files are the stage's inputs (fingerprinted), as is every
//! file the loader read.

use super::{Artifact, Done, RunCtx};
use crate::cache::Key;
use crate::plan::{Plan, PlannedScene};
use anyhow::{Context as _, Result};
use countertop_core::tensors::{TensorFile, TensorWriter};
use countertop_core::{
    Box2, ClassId, ClassSet, DepthEncoding, Frame, FrameImages, FrameSource, GroundTruth, GtBox, GtObject, Intrinsics,
    Pose, Scene, SparseModel,
};
use countertop_record::{Recorder, Scope, paths};
use countertop_traits::{Context, LoadedScene};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The stage's name.
pub const STAGE: &str = "dataset";
/// Bump when what the stage makes from the same inputs changes.
pub const VERSION: u32 = 1;

/// The key of scene `scene`.
pub fn key(plan: &Plan, scene: &PlannedScene) -> Key {
    let d = &plan.datasets[scene.dataset];
    Key::of(
        STAGE,
        VERSION,
        &serde_json::json!({
            "dataset": d.identity(),
            "scene": scene.source_name,
            "max_frames": d.max_frames,
            "seed": plan.seed(),
        }),
    )
}

/// Load scene `scene` (named as in the run).
pub fn compute(plan: &Plan, scene: &PlannedScene, ctx: &Context) -> Result<LoadedScene> {
    let d = &plan.datasets[scene.dataset];
    let mut loaded = d
        .source
        .load(&scene.source_name, d.max_frames.map(|m| m as usize), ctx)
        .with_context(|| format!("loading the dataset `{}`", d.label))?;
    loaded.scene.name = scene.name.clone();
    Ok(loaded)
}

/// Run (or load) the stage for `scene`, and log its outputs: the scene's root and its
/// ground-truth 3D segments.
pub fn run(rc: &mut RunCtx, plan: &Plan, scene: &PlannedScene) -> Result<Done<LoadedScene>> {
    let key = key(plan, scene);
    let done = rc.stage(STAGE, &scene.name, &key, Scope::scene(&scene.name), true, |io| {
        let ctx = Context::new(plan.seed()).with_sink(io.sink);
        match io.work_dir {
            Some(w) => compute(plan, scene, &ctx.with_work_dir(w)),
            None => compute(plan, scene, &ctx),
        }
    })?;
    if let Some(rec) = rc.rec() {
        log(rec, &done.value.scene)?;
    }
    Ok(done)
}

/// The scene's root and ground-truth segments, into the run's recording.
pub fn log(rec: &Recorder, scene: &Scene) -> Result<()> {
    rec.scene_root(&scene.name)?;
    if let Some(gt) = &scene.ground_truth {
        for o in &gt.objects {
            let name = format!("{}_{}", scene.classes.name(o.class), o.instance);
            rec.labelled_points(
                &paths::gt_segment(&scene.name, &name),
                &o.segment_in_world_m,
                &vec![Some(o.class.0 as u32); o.segment_in_world_m.len()],
                0.003,
            )?;
        }
    }
    Ok(())
}

#[derive(Serialize, Deserialize)]
struct SceneDoc {
    name: String,
    classes: ClassSet,
    frames: Vec<FrameDoc>,
    ground_truth: bool,
    sparse: Option<SparseModel>,
    source_dir: Option<PathBuf>,
    poses_metric: bool,
    notes: Vec<String>,
    warnings: Vec<String>,
}

#[derive(Serialize, Deserialize)]
struct FrameDoc {
    name: String,
    intrinsics: Intrinsics,
    world_from_camera: Option<Pose>,
    /// Relative to the entry for frames kept in it, else as the dataset names them.
    color: PathBuf,
    depth: PathBuf,
    depth_units_per_m: f32,
    /// How its 16-bit depth stores values (absent: plain).
    #[serde(default, skip_serializing_if = "is_plain")]
    depth_encoding: DepthEncoding,
    in_entry: bool,
}

fn is_plain(e: &DepthEncoding) -> bool {
    *e == DepthEncoding::Plain
}

fn frame_files(k: usize) -> (String, String) {
    (format!("frames/{k:05}_color.png"), format!("frames/{k:05}_depth.safetensors"))
}

/// Whether frame `f` is one the loader made in `made_dir` (moved into the entry, not an input).
fn made_here(f: &Frame, made_dir: Option<&Path>) -> bool {
    match (&f.source, made_dir) {
        (FrameSource::Files { color_path, depth_path, .. }, Some(m)) => {
            color_path.starts_with(m) && depth_path.starts_with(m)
        }
        _ => false,
    }
}

/// Move `from` to `to` (a copy where a rename cannot: another file system).
fn move_file(from: &Path, to: &Path) -> Result<()> {
    if std::fs::rename(from, to).is_ok() {
        return Ok(());
    }
    std::fs::copy(from, to).with_context(|| format!("copying {} to {}", from.display(), to.display()))?;
    let _ = std::fs::remove_file(from);
    Ok(())
}

impl Artifact for LoadedScene {
    /// Frames the loader wrote to its work folder are moved here, so the value is read back.
    const RELOAD_AFTER_SAVE: bool = true;

    fn save(&self, dir: &Path) -> Result<()> {
        let s = &self.scene;
        let made = self.made_dir.as_deref();
        let made_frames: Vec<(usize, &Frame)> =
            s.frames.iter().enumerate().filter(|(_, f)| made_here(f, made)).collect();
        let in_memory: Vec<(usize, &Arc<FrameImages>)> = s
            .frames
            .iter()
            .enumerate()
            .filter_map(|(k, f)| match &f.source {
                FrameSource::InMemory(images) => Some((k, images)),
                FrameSource::Files { .. } => None,
            })
            .collect();
        if !in_memory.is_empty() || !made_frames.is_empty() {
            std::fs::create_dir_all(dir.join("frames"))?;
        }
        for (k, f) in &made_frames {
            if let FrameSource::Files { color_path, depth_path, .. } = &f.source {
                let (c, d) = frame_files(*k);
                move_file(color_path, &dir.join(c))?;
                move_file(depth_path, &dir.join(d))?;
            }
        }
        in_memory.par_iter().try_for_each(|(k, images)| -> Result<()> {
            let (c, d) = frame_files(*k);
            images.color.write(&dir.join(&c))?;
            images.depth.write_safetensors(&dir.join(&d))?;
            Ok(())
        })?;
        let frames = s
            .frames
            .iter()
            .enumerate()
            .map(|(k, f)| match &f.source {
                FrameSource::Files { color_path, depth_path, depth_units_per_m, depth_encoding }
                    if !made_here(f, made) =>
                {
                    FrameDoc {
                        name: f.name.clone(),
                        intrinsics: f.intrinsics.clone(),
                        world_from_camera: f.world_from_camera,
                        color: absolute(color_path),
                        depth: absolute(depth_path),
                        depth_units_per_m: *depth_units_per_m,
                        depth_encoding: *depth_encoding,
                        in_entry: false,
                    }
                }
                // In memory, or made by the loader: in the entry.
                source => {
                    let (c, d) = frame_files(k);
                    FrameDoc {
                        name: f.name.clone(),
                        intrinsics: f.intrinsics.clone(),
                        world_from_camera: f.world_from_camera,
                        color: c.into(),
                        depth: d.into(),
                        depth_units_per_m: match source {
                            FrameSource::Files { depth_units_per_m, .. } => *depth_units_per_m,
                            FrameSource::InMemory(_) => 1.0,
                        },
                        depth_encoding: match source {
                            FrameSource::Files { depth_encoding, .. } => *depth_encoding,
                            FrameSource::InMemory(_) => DepthEncoding::Plain,
                        },
                        in_entry: true,
                    }
                }
            })
            .collect();
        let doc = SceneDoc {
            name: s.name.clone(),
            classes: s.classes.clone(),
            frames,
            ground_truth: s.ground_truth.is_some(),
            sparse: s.sparse.clone(),
            source_dir: s.source_dir.as_deref().map(absolute),
            poses_metric: s.poses_metric,
            notes: self.notes.clone(),
            warnings: self.warnings.clone(),
        };
        crate::artifact::write_json(&dir.join("scene.json"), &doc)?;
        if let Some(gt) = &s.ground_truth {
            save_ground_truth(&dir.join("ground_truth.safetensors"), gt)?;
        }
        Ok(())
    }

    fn load(dir: &Path) -> Result<Self> {
        let doc: SceneDoc = crate::artifact::read_json(&dir.join("scene.json"))?;
        let frames = doc
            .frames
            .into_iter()
            .map(|f| {
                let (color_path, depth_path) =
                    if f.in_entry { (dir.join(&f.color), dir.join(&f.depth)) } else { (f.color, f.depth) };
                Frame {
                    name: f.name,
                    intrinsics: f.intrinsics,
                    world_from_camera: f.world_from_camera,
                    source: FrameSource::Files {
                        color_path,
                        depth_path,
                        depth_units_per_m: f.depth_units_per_m,
                        depth_encoding: f.depth_encoding,
                    },
                }
            })
            .collect();
        let ground_truth =
            if doc.ground_truth { Some(load_ground_truth(&dir.join("ground_truth.safetensors"))?) } else { None };
        Ok(LoadedScene {
            scene: Scene {
                name: doc.name,
                frames,
                classes: doc.classes,
                ground_truth,
                sparse: doc.sparse,
                source_dir: doc.source_dir,
                poses_metric: doc.poses_metric,
            },
            notes: doc.notes,
            warnings: doc.warnings,
            made_dir: None,
        })
    }

    fn inputs(&self) -> Vec<PathBuf> {
        let made = self.made_dir.as_deref();
        self.scene
            .frames
            .iter()
            .filter(|f| !made_here(f, made))
            .flat_map(|f| match &f.source {
                FrameSource::Files { color_path, depth_path, .. } => vec![color_path.clone(), depth_path.clone()],
                FrameSource::InMemory(_) => Vec::new(),
            })
            .collect()
    }
}

fn absolute(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
}

fn save_ground_truth(path: &Path, gt: &GroundTruth) -> Result<()> {
    let mut w = TensorWriter::new();
    let o = &gt.objects;
    w.u32("objects.instance", &[o.len()], &o.iter().map(|o| o.instance).collect::<Vec<_>>());
    w.u32("objects.class", &[o.len()], &o.iter().map(|o| o.class.0 as u32).collect::<Vec<_>>());
    let points: Vec<f32> = o.iter().flat_map(|o| o.segment_in_world_m.iter().flatten().copied()).collect();
    w.f32("objects.segment", &[points.len() / 3, 3], &points);
    let mut offsets = vec![0u64];
    for ob in o {
        offsets.push(offsets[offsets.len() - 1] + ob.segment_in_world_m.len() as u64);
    }
    w.u64("objects.segment_offsets", &[offsets.len()], &offsets);
    let boxes: Vec<(usize, &GtBox)> =
        gt.boxes_per_frame.iter().enumerate().flat_map(|(f, b)| b.iter().map(move |g| (f, g))).collect();
    let n = boxes.len();
    w.u32("boxes.frame", &[n], &boxes.iter().map(|(f, _)| *f as u32).collect::<Vec<_>>());
    w.u32("boxes.instance", &[n], &boxes.iter().map(|(_, g)| g.instance).collect::<Vec<_>>());
    w.u32("boxes.class", &[n], &boxes.iter().map(|(_, g)| g.class.0 as u32).collect::<Vec<_>>());
    let b: Vec<f32> =
        boxes.iter().flat_map(|(_, g)| [g.bbox.min_x, g.bbox.min_y, g.bbox.max_x, g.bbox.max_y]).collect();
    w.f32("boxes.bbox", &[n, 4], &b);
    w.f32(
        "boxes.visible_fraction",
        &[n],
        &boxes.iter().map(|(_, g)| g.visible_fraction.unwrap_or(0.0)).collect::<Vec<_>>(),
    );
    w.u8(
        "boxes.has_visible_fraction",
        &[n],
        &boxes.iter().map(|(_, g)| g.visible_fraction.is_some() as u8).collect::<Vec<_>>(),
    );
    w.meta("frames", gt.boxes_per_frame.len().to_string());
    w.write(path)?;
    Ok(())
}

fn load_ground_truth(path: &Path) -> Result<GroundTruth> {
    let t = TensorFile::read(path)?;
    let bad = |m: &str| anyhow::anyhow!("{}: {m}", path.display());
    let (_, instance) = t.u32("objects.instance")?;
    let (_, class) = t.u32("objects.class")?;
    let points = t.f32_rows::<3>("objects.segment")?;
    let (_, offsets) = t.u64("objects.segment_offsets")?;
    if offsets.len() != instance.len() + 1 || class.len() != instance.len() {
        return Err(bad("objects' arrays disagree in length"));
    }
    let mut objects = Vec::with_capacity(instance.len());
    for k in 0..instance.len() {
        let (a, b) = (offsets[k] as usize, offsets[k + 1] as usize);
        let seg = points.get(a..b).ok_or_else(|| bad("segment offsets out of range"))?;
        objects.push(GtObject {
            instance: instance[k],
            class: ClassId(class[k] as u16),
            segment_in_world_m: seg.to_vec(),
        });
    }
    let frames: usize = t.meta("frames")?.parse().map_err(|_| bad("metadata `frames` is not a number"))?;
    let (_, frame) = t.u32("boxes.frame")?;
    let (_, binst) = t.u32("boxes.instance")?;
    let (_, bclass) = t.u32("boxes.class")?;
    let bbox = t.f32_rows::<4>("boxes.bbox")?;
    let (_, vis) = t.f32("boxes.visible_fraction")?;
    let (_, has) = t.u8("boxes.has_visible_fraction")?;
    let n = frame.len();
    if [binst.len(), bclass.len(), bbox.len(), vis.len(), has.len()].iter().any(|&l| l != n) {
        return Err(bad("boxes' arrays disagree in length"));
    }
    let mut boxes_per_frame = vec![Vec::new(); frames];
    for k in 0..n {
        let f = frame[k] as usize;
        let slot = boxes_per_frame.get_mut(f).ok_or_else(|| bad("a box of a frame out of range"))?;
        let [x0, y0, x1, y1] = bbox[k];
        slot.push(GtBox {
            instance: binst[k],
            class: ClassId(bclass[k] as u16),
            bbox: Box2 { min_x: x0, min_y: y0, max_x: x1, max_y: y1 },
            visible_fraction: (has[k] != 0).then_some(vis[k]),
        });
    }
    Ok(GroundTruth { objects, boxes_per_frame })
}
