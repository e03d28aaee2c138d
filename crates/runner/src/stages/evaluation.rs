//! Stage `evaluation` (per method and scene): each evaluated ground-truth box's best IoU with
//! the frame's proposals (recall, `gt_matches.csv`). Cheap, so computed in every run, and the
//! place where a scene's frames are shown: a few frames with their images, ground truth in
//! blue and each method's best proposal per object in green.

use super::{Done, RunCtx, logged_frames};
use crate::cache::Key;
use crate::plan::Plan;
use anyhow::Result;
use countertop_core::{GtBox, Proposal2d, Scene};
use countertop_pipeline::eval::RecallAccumulator;
use countertop_record::{Recorder, colors, paths};

/// The stage's name.
pub const STAGE: &str = "evaluation";
/// Bump when what the stage makes from the same inputs changes.
pub const VERSION: u32 = 1;

/// One method's evaluation on one scene.
#[derive(Debug, Clone, Default)]
pub struct SceneEval {
    /// Recall figures' inputs.
    pub recall: RecallAccumulator,
    /// `gt_matches.csv` rows.
    pub matches_csv: String,
}

/// The header of `gt_matches.csv`.
pub const MATCHES_HEADER: &str =
    "scene,frame,method,class,instance,visible_fraction,gt_width_px,gt_height_px,best_iou,best_proposal3d\n";

/// Frame `fi`'s ground truth that is evaluated: objects of evaluated classes, visible enough.
pub fn evaluated_gt(scene: &Scene, fi: usize, min_visible_fraction: f64) -> Vec<GtBox> {
    let Some(boxes) = scene.ground_truth.as_ref().and_then(|g| g.boxes_per_frame.get(fi)) else {
        return Vec::new();
    };
    boxes
        .iter()
        .filter(|g| g.visible_fraction.unwrap_or(1.0) as f64 >= min_visible_fraction)
        .filter(|g| scene.classes.get(g.class).is_some_and(|c| c.evaluated))
        .cloned()
        .collect()
}

/// Every frame's evaluated ground truth.
pub fn gt_per_frame(scene: &Scene, min_visible_fraction: f64) -> Vec<Vec<GtBox>> {
    (0..scene.frames.len()).map(|fi| evaluated_gt(scene, fi, min_visible_fraction)).collect()
}

/// Evaluate one method's proposals (`per_frame`) on a scene, the method named `name` in results.
pub fn compute(scene: &Scene, gt: &[Vec<GtBox>], per_frame: &[Vec<Proposal2d>], name: &str) -> SceneEval {
    let mut e = SceneEval::default();
    for (fi, gt) in gt.iter().enumerate() {
        e.recall.add_frame(&scene.classes, gt, &per_frame[fi]);
        for g in gt {
            let best = per_frame[fi].iter().max_by(|a, b| g.bbox.iou(&a.bbox).total_cmp(&g.bbox.iou(&b.bbox)));
            e.matches_csv += &format!(
                "{},{},{},{},{},{},{:.1},{:.1},{:.4},{}\n",
                scene.name,
                scene.frames[fi].name,
                name,
                scene.classes.short_name(g.class),
                g.instance,
                g.visible_fraction.map_or_else(String::new, |v| format!("{v:.3}")),
                g.bbox.width(),
                g.bbox.height(),
                best.map_or(0.0, |b| g.bbox.iou(&b.bbox)),
                best.and_then(|b| b.proposal3d).map_or_else(String::new, |k| k.to_string()),
            );
        }
    }
    e
}

/// The stage's key (for the `stages` table): `[evaluation]`, the proposals' and the scene's keys.
pub fn key(plan: &Plan, proposals: &Key, dataset: &Key) -> Key {
    Key::of(
        STAGE,
        VERSION,
        &serde_json::json!({ "evaluation": plan.file.evaluation, "proposals": proposals, "dataset": dataset }),
    )
}

/// Evaluate one method on one scene.
pub fn run(
    rc: &mut RunCtx,
    key: &Key,
    shard: &str,
    scene: &Scene,
    gt: &[Vec<GtBox>],
    per_frame: &[Vec<Proposal2d>],
    name: &str,
) -> Result<Done<SceneEval>> {
    rc.uncached(STAGE, shard, key, || Ok(compute(scene, gt, per_frame, name)))
}

/// Ground-truth boxes over the current frame, in blue, labelled with their class.
pub fn log_gt_boxes(rec: &Recorder, scene: &Scene, gt: &[GtBox]) -> Result<()> {
    let labels: Vec<String> = gt.iter().map(|g| scene.classes.short_name(g.class)).collect();
    rec.boxes2d(&paths::gt_boxes(&scene.name), &gt.iter().map(|g| g.bbox).collect::<Vec<_>>(), &labels, colors::GT)?;
    Ok(())
}

/// A few frames of a scene (with a pose): the camera, its images, the ground truth and, per
/// method (name, its proposals), the best proposal per object (IoU >= 0.5, as the paper's
/// figures show).
pub fn log_frames(
    rec: &Recorder,
    scene: &Scene,
    gt: &[Vec<GtBox>],
    methods: &[(&str, &[Vec<Proposal2d>])],
    max_frames_logged: usize,
) -> Result<()> {
    for fi in logged_frames(scene.frames.len(), max_frames_logged) {
        let frame = &scene.frames[fi];
        let Some(pose) = &frame.world_from_camera else { continue };
        rec.set_frame(fi);
        let images = frame.load()?;
        rec.camera(&paths::camera(&scene.name), &frame.intrinsics, pose)?;
        rec.rgb(&paths::rgb(&scene.name), &images.color)?;
        rec.depth(&paths::depth(&scene.name), &images.depth)?;
        log_gt_boxes(rec, scene, &gt[fi])?;
        for (name, per_frame) in methods {
            let best: Vec<_> = gt[fi]
                .iter()
                .filter_map(|g| {
                    per_frame[fi]
                        .iter()
                        .map(|p| (g.bbox.iou(&p.bbox), p.bbox))
                        .max_by(|a, b| a.0.total_cmp(&b.0))
                        .filter(|(iou, _)| *iou >= 0.5)
                })
                .collect();
            let labels: Vec<String> = best.iter().map(|(iou, _)| format!("IoU {iou:.2}")).collect();
            rec.boxes2d(
                &paths::proposals2d(&scene.name, name),
                &best.iter().map(|b| b.1).collect::<Vec<_>>(),
                &labels,
                colors::CORRECT,
            )?;
        }
    }
    rec.reset_time();
    Ok(())
}

/// How many best-ranked cuboids a scene's default view shows per method.
pub const TOP_CUBOIDS_SHOWN: usize = 20;

/// The curated cuboids of one method on a scene, which the default 3D view shows (the rest are
/// one tab away): per ground-truth object, the cuboid whose box matched it best over the
/// frames (IoU >= 0.5, labelled with the object and the IoU), and the [`TOP_CUBOIDS_SHOWN`]
/// best-ranked cuboids.
pub fn log_curated(
    rec: &Recorder,
    scene: &Scene,
    gt: &[Vec<GtBox>],
    method: &str,
    set: &countertop_traits::ProposalSet,
) -> Result<()> {
    use std::collections::BTreeMap;
    if set.proposals3d.is_empty() {
        return Ok(());
    }
    // (class, instance) -> (best IoU, cuboid).
    let mut best: BTreeMap<(String, String), (f32, u32)> = BTreeMap::new();
    // cuboid -> its ranking score (the same in every frame).
    let mut score: BTreeMap<u32, f32> = BTreeMap::new();
    for (fi, props) in set.per_frame.iter().enumerate() {
        for p in props {
            if let Some(k) = p.proposal3d {
                score.entry(k).or_insert(p.score);
            }
        }
        for g in gt.get(fi).into_iter().flatten() {
            let Some((iou, k)) = props
                .iter()
                .filter_map(|p| Some((g.bbox.iou(&p.bbox), p.proposal3d?)))
                .max_by(|a, b| a.0.total_cmp(&b.0))
            else {
                continue;
            };
            let e = best.entry((scene.classes.short_name(g.class), g.instance.to_string())).or_insert((0.0, k));
            if iou >= 0.5 && iou > e.0 {
                *e = (iou, k);
            }
        }
    }
    let cuboid = |k: u32| set.proposals3d.get(k as usize).map(|p| p.cuboid);
    let (mut boxes, mut labels) = (Vec::new(), Vec::new());
    for ((class, instance), (iou, k)) in &best {
        if let (true, Some(c)) = (*iou >= 0.5, cuboid(*k)) {
            boxes.push(c);
            labels.push(format!("{class}_{instance} IoU {iou:.2}"));
        }
    }
    let root = paths::curated(&scene.name, method);
    rec.cuboids(&format!("{root}/best"), &boxes, &labels, colors::CORRECT)?;
    let mut ranked: Vec<(u32, f32)> = score.into_iter().collect();
    ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let top: Vec<_> = ranked.iter().take(TOP_CUBOIDS_SHOWN).filter_map(|(k, _)| cuboid(*k)).collect();
    let labels: Vec<String> = (1..=top.len()).map(|r| format!("#{r}")).collect();
    rec.cuboids(&format!("{root}/top"), &top, &labels, colors::PROPOSAL)?;
    Ok(())
}
