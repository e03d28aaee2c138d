//! Stage `detection_scoring` (per baseline and scene): every test frame's best-ranked
//! proposals scored by each replicate's classifier (the fold's that did not train on the
//! scene), per-class NMS; the background score of every scored proposal; the first
//! replicate's decisions, which the recording shows. Each batch of a frame's crops is cut once
//! and scored by every replicate; each replicate's `test_seconds` is an equal share.
//!
//! Artifact: `scoring.safetensors`: per replicate `r`, `r{r}.detections.{frame,class,score,bbox}`
//! and `r{r}.background.{frame,score,bbox}` (frame: the index in the scene), and
//! `decided.{frame,class,score,bbox}`; metadata `test_frames`, `test_seconds` (JSON list).

use super::detection_training::Trained;
use super::{Artifact, Done, RunCtx, logged_frames};
use crate::cache::Key;
use crate::detection::DetectionSection;
use anyhow::{Context as _, Result};
use countertop_core::tensors::{TensorFile, TensorWriter};
use countertop_core::{Box2, ClassId, ClassSet, Proposal2d, Scene};
use countertop_detect::{BackgroundScore, DetectParams, Detection, GtBox2};
use countertop_record::{Recorder, Scope, colors, paths};
use countertop_traits::Registry;
use std::path::Path;
use std::time::Instant;

/// The stage's name.
pub const STAGE: &str = "detection_scoring";
/// Bump when what the stage makes from the same inputs changes.
pub const VERSION: u32 = 1;

/// One scene's scores under one baseline.
#[derive(Debug, Clone, Default)]
pub struct Scored {
    /// Per replicate: its detections and background scores (frames: indices in the scene).
    pub replicates: Vec<(Vec<Detection>, Vec<BackgroundScore>)>,
    /// The first replicate's decisions, per frame scored.
    pub decided: Vec<Detection>,
    /// Frames scored.
    pub test_frames: usize,
    /// Seconds scoring, per replicate.
    pub test_seconds: Vec<f64>,
}

/// The frames of a scene that are scored: every `step`-th.
pub fn test_frames(scene: &Scene, step: u64) -> Vec<usize> {
    (0..scene.frames.len()).filter(|fi| (*fi as u64).is_multiple_of(step)).collect()
}

/// The key: the baseline, its fold's classifiers, the scene and its proposals, the scoring
/// settings.
pub fn key(section: &DetectionSection, bi: usize, trained: &[Key], scene: &(Key, Key), classes: &ClassSet) -> Key {
    let classes: Vec<&String> = classes.classes.iter().map(|c| &c.name).collect();
    Key::of(
        STAGE,
        VERSION,
        &serde_json::json!({
            "baseline": section.baseline[bi].name,
            "classifiers": trained,
            "dataset": scene.0,
            "proposals": scene.1,
            "nms_iou": section.nms_iou,
            "context_px": section.context_px,
            "test_frame_step": section.test_frame_step,
            "max_proposals_per_frame": section.max_proposals_per_frame,
            "classes": classes,
        }),
    )
}

/// The detection parameters of `[detection]`.
pub fn params(section: &DetectionSection) -> DetectParams {
    DetectParams { context_px: section.context_px as f32, nms_iou: section.nms_iou as f32, ..DetectParams::default() }
}

/// Score scene `scene` with the fold's classifiers `trained` (materialised here if needed).
#[allow(clippy::too_many_arguments)]
pub fn run(
    rc: &mut RunCtx,
    registry: &Registry,
    section: &DetectionSection,
    bi: usize,
    trained: &mut [Done<Trained>],
    scene: &Scene,
    proposals: &[Vec<Proposal2d>],
    keys: &(Key, Key),
    classes: &ClassSet,
) -> Result<Done<Scored>> {
    let b = &section.baseline[bi];
    let ids: Vec<Key> = trained.iter().map(|t| t.id.clone()).collect();
    let key = key(section, bi, &ids, keys, classes);
    let field = format!("detection.baseline[{bi}].classifier");
    let quiet = rc.quiet;
    let shard = format!("{}/{}", b.name, scene.name);
    rc.stage(STAGE, &shard, &key, Scope::scene(&scene.name), true, |_| {
        let params = params(section);
        let n = classes.len();
        let frames = test_frames(scene, section.test_frame_step);
        let mut out = Scored {
            replicates: vec![Default::default(); trained.len()],
            test_frames: frames.len(),
            test_seconds: vec![0.0; trained.len()],
            ..Default::default()
        };
        for t in trained.iter_mut() {
            t.value.classifier(registry, &field, &b.classifier, classes)?;
        }
        let pb = crate::stages::bar(frames.len() as u64, format!("{}: scoring {}", b.name, scene.name), quiet);
        for &fi in &frames {
            let frame = &scene.frames[fi];
            let images = frame.load()?;
            let props = &proposals[fi];
            let props = &props[..props.len().min(section.max_proposals_per_frame as usize)];
            // Every replicate scores the same crops, cut once per batch.
            let start = Instant::now();
            let classifiers = trained
                .iter()
                .map(|t| t.value.classifier.as_deref().ok_or_else(|| anyhow::anyhow!("{field}: no classifier")))
                .collect::<Result<Vec<_>>>()?;
            let scored = countertop_detect::detect_frame_with(fi, &images.color, props, &classifiers, n, &params)
                .with_context(|| format!("detection baseline `{}`: frame {}", b.name, frame.name))?;
            // The crops are shared: each replicate is charged an equal part of the frame's time.
            let seconds = start.elapsed().as_secs_f64() / trained.len().max(1) as f64;
            for (r, fd) in scored.into_iter().enumerate() {
                if r == 0 {
                    out.decided.extend(fd.decided);
                }
                out.replicates[r].0.extend(fd.detections);
                out.replicates[r].1.extend(fd.background);
                out.test_seconds[r] += seconds;
            }
            pb.inc(1);
        }
        pb.finish_and_clear();
        Ok(out)
    })
}

/// Mark each decision correct or false, VOC-style within one frame: best score first, a
/// decision is correct when it overlaps a ground-truth box of its class not yet claimed by a
/// better one at IoU >= 0.5.
pub fn judge(decided: &[Detection], frame_gt: &[GtBox2]) -> Vec<(Detection, bool)> {
    let mut claimed = vec![false; frame_gt.len()];
    let mut order: Vec<&Detection> = decided.iter().collect();
    order.sort_by(|a, b| b.score.total_cmp(&a.score));
    order
        .into_iter()
        .map(|d| {
            let best = frame_gt
                .iter()
                .enumerate()
                .filter(|(k, g)| g.class == d.class && !claimed[*k])
                .map(|(k, g)| (k, g.bbox.iou(&d.bbox)))
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .filter(|(_, iou)| *iou >= 0.5);
            if let Some((k, _)) = best {
                claimed[k] = true;
            }
            (*d, best.is_some())
        })
        .collect()
}

/// The ground truth of frame `fi` of `scene` in the classifier's classes.
pub fn frame_gt(scene: &Scene, fi: usize, classes: &ClassSet, min_visible_fraction: f64) -> Vec<GtBox2> {
    let Some(boxes) = scene.ground_truth.as_ref().and_then(|g| g.boxes_per_frame.get(fi)) else { return Vec::new() };
    boxes
        .iter()
        .filter_map(|b| {
            let class = scene.classes.get(b.class)?;
            let c = classes.id_of(&class.name)?;
            let difficult = (b.visible_fraction.unwrap_or(1.0) as f64) < min_visible_fraction;
            Some(GtBox2 { frame: fi, class: c.0 as usize, bbox: b.bbox, difficult })
        })
        .collect()
}

#[allow(clippy::too_many_arguments)]
/// A few test frames of the scene, as the paper's first figure: the image, the ground truth
/// in blue, the first replicate's decisions in green (correct) and red (false).
pub fn log(
    rec: &Recorder,
    baseline: &str,
    scene: &Scene,
    scored: &Scored,
    step: u64,
    classes: &ClassSet,
    min_visible_fraction: f64,
    max_frames_logged: usize,
) -> Result<()> {
    let tests = test_frames(scene, step);
    for k in logged_frames(tests.len(), max_frames_logged) {
        let fi = tests[k];
        let frame = &scene.frames[fi];
        rec.set_frame(fi);
        if let Some(pose) = &frame.world_from_camera {
            rec.camera(&paths::camera(&scene.name), &frame.intrinsics, pose)?;
        }
        rec.rgb(&paths::rgb(&scene.name), &frame.load()?.color)?;
        let gt = super::evaluation::evaluated_gt(scene, fi, min_visible_fraction);
        super::evaluation::log_gt_boxes(rec, scene, &gt)?;
        let decided: Vec<Detection> = scored.decided.iter().filter(|d| d.frame == fi).copied().collect();
        let (mut boxes, mut labels, mut cols) = (Vec::new(), Vec::new(), Vec::new());
        for (d, correct) in judge(&decided, &frame_gt(scene, fi, classes, min_visible_fraction)) {
            boxes.push(d.bbox);
            labels.push(format!("{} {:.2}", classes.name(ClassId(d.class as u16)), d.score));
            cols.push(if correct { colors::CORRECT } else { colors::FALSE });
        }
        rec.boxes2d_colored(&paths::detections(&scene.name, baseline), &boxes, &labels, &cols)?;
    }
    rec.reset_time();
    Ok(())
}

fn put_detections(w: &mut TensorWriter, prefix: &str, d: &[Detection]) {
    w.u32(&format!("{prefix}.frame"), &[d.len()], &d.iter().map(|d| d.frame as u32).collect::<Vec<_>>());
    w.u32(&format!("{prefix}.class"), &[d.len()], &d.iter().map(|d| d.class as u32).collect::<Vec<_>>());
    w.f32(&format!("{prefix}.score"), &[d.len()], &d.iter().map(|d| d.score).collect::<Vec<_>>());
    let b: Vec<f32> = d.iter().flat_map(|d| [d.bbox.min_x, d.bbox.min_y, d.bbox.max_x, d.bbox.max_y]).collect();
    w.f32(&format!("{prefix}.bbox"), &[d.len(), 4], &b);
}

fn box_of(b: [f32; 4]) -> Box2 {
    Box2 { min_x: b[0], min_y: b[1], max_x: b[2], max_y: b[3] }
}

fn get_detections(t: &TensorFile, prefix: &str) -> Result<Vec<Detection>> {
    let (_, frame) = t.u32(&format!("{prefix}.frame"))?;
    let (_, class) = t.u32(&format!("{prefix}.class"))?;
    let (_, score) = t.f32(&format!("{prefix}.score"))?;
    let bbox = t.f32_rows::<4>(&format!("{prefix}.bbox"))?;
    if class.len() != frame.len() || score.len() != frame.len() || bbox.len() != frame.len() {
        anyhow::bail!("{prefix}: arrays disagree in length");
    }
    Ok((0..frame.len())
        .map(|k| Detection {
            frame: frame[k] as usize,
            class: class[k] as usize,
            score: score[k],
            bbox: box_of(bbox[k]),
        })
        .collect())
}

impl Artifact for Scored {
    fn save(&self, dir: &Path) -> Result<()> {
        let mut w = TensorWriter::new();
        for (r, (dets, bg)) in self.replicates.iter().enumerate() {
            put_detections(&mut w, &format!("r{r}.detections"), dets);
            let p = format!("r{r}.background");
            w.u32(&format!("{p}.frame"), &[bg.len()], &bg.iter().map(|b| b.frame as u32).collect::<Vec<_>>());
            w.f32(&format!("{p}.score"), &[bg.len()], &bg.iter().map(|b| b.score).collect::<Vec<_>>());
            let b: Vec<f32> =
                bg.iter().flat_map(|b| [b.bbox.min_x, b.bbox.min_y, b.bbox.max_x, b.bbox.max_y]).collect();
            w.f32(&format!("{p}.bbox"), &[bg.len(), 4], &b);
        }
        put_detections(&mut w, "decided", &self.decided);
        w.meta("replicates", self.replicates.len().to_string());
        w.meta("test_frames", self.test_frames.to_string());
        w.meta("test_seconds", serde_json::to_string(&self.test_seconds)?);
        w.write(&dir.join("scoring.safetensors"))?;
        Ok(())
    }

    fn load(dir: &Path) -> Result<Self> {
        let t = TensorFile::read(&dir.join("scoring.safetensors"))?;
        let n: usize = t.meta("replicates")?.parse()?;
        let mut replicates = Vec::with_capacity(n);
        for r in 0..n {
            let dets = get_detections(&t, &format!("r{r}.detections"))?;
            let p = format!("r{r}.background");
            let (_, frame) = t.u32(&format!("{p}.frame"))?;
            let (_, score) = t.f32(&format!("{p}.score"))?;
            let bbox = t.f32_rows::<4>(&format!("{p}.bbox"))?;
            if score.len() != frame.len() || bbox.len() != frame.len() {
                anyhow::bail!("{p}: arrays disagree in length");
            }
            let bg = (0..frame.len())
                .map(|k| BackgroundScore { frame: frame[k] as usize, bbox: box_of(bbox[k]), score: score[k] })
                .collect();
            replicates.push((dets, bg));
        }
        Ok(Self {
            replicates,
            decided: get_detections(&t, "decided")?,
            test_frames: t.meta("test_frames")?.parse()?,
            test_seconds: serde_json::from_str(&t.meta("test_seconds")?)?,
        })
    }
}
