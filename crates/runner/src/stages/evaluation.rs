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
            let (boxes, labels) = closest_to_missed(scene, &gt[fi], &per_frame[fi]);
            rec.boxes2d(&paths::misses2d(&scene.name, name), &boxes, &labels, colors::FALSE)?;
        }
    }
    rec.reset_time();
    Ok(())
}

/// How many of the closest proposals the recording shows for each missed object.
pub const CLOSEST_SHOWN: usize = 3;

/// For each ground-truth box of `gt` that no proposal of `props` covers at IoU 0.5, the
/// [`CLOSEST_SHOWN`] proposals of highest IoU with it (those that overlap it at all), labelled
/// `"<object>: IoU <iou> (#<k>)"`: what a researcher looks at to see why it was missed (cut in
/// pieces, joined to its neighbour, or never there).
pub fn closest_to_missed(
    scene: &Scene,
    gt: &[GtBox],
    props: &[Proposal2d],
) -> (Vec<countertop_core::Box2>, Vec<String>) {
    let (mut boxes, mut labels) = (Vec::new(), Vec::new());
    for g in gt {
        let mut near: Vec<(f32, countertop_core::Box2)> =
            props.iter().map(|p| (g.bbox.iou(&p.bbox), p.bbox)).filter(|(iou, _)| *iou > 0.0).collect();
        near.sort_by(|a, b| b.0.total_cmp(&a.0));
        if near.first().is_some_and(|(iou, _)| *iou >= 0.5) {
            continue;
        }
        let object = scene.classes.short_name(g.class);
        if near.is_empty() {
            // Nothing overlaps it: its own box, so the miss is still listed where it is.
            boxes.push(g.bbox);
            labels.push(format!("{object}: no proposal overlaps it"));
        }
        for (k, (iou, b)) in near.into_iter().take(CLOSEST_SHOWN).enumerate() {
            boxes.push(b);
            labels.push(format!("{object}: IoU {iou:.2} (#{})", k + 1));
        }
    }
    (boxes, labels)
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
    // (class, instance) -> (highest IoU over the frames, its cuboid), matched or not.
    let mut closest: BTreeMap<(String, String), (f32, u32)> = BTreeMap::new();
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
            let id = (scene.classes.short_name(g.class), g.instance.to_string());
            let c = closest.entry(id.clone()).or_insert((iou, k));
            if iou > c.0 {
                *c = (iou, k);
            }
            let e = best.entry(id).or_insert((0.0, k));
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
    // The objects no frame matched: the cuboid that came closest, in red.
    let (mut boxes, mut labels) = (Vec::new(), Vec::new());
    for ((class, instance), (iou, k)) in &closest {
        if let (true, Some(c)) = (*iou < 0.5, cuboid(*k)) {
            boxes.push(c);
            labels.push(format!("{class}_{instance} missed: closest IoU {iou:.2}"));
        }
    }
    rec.cuboids(&format!("{root}/closest_to_missed"), &boxes, &labels, colors::FALSE)?;
    let mut ranked: Vec<(u32, f32)> = score.into_iter().collect();
    ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let top: Vec<_> = ranked.iter().take(TOP_CUBOIDS_SHOWN).filter_map(|(k, _)| cuboid(*k)).collect();
    let labels: Vec<String> = (1..=top.len()).map(|r| format!("#{r}")).collect();
    rec.cuboids(&format!("{root}/top"), &top, &labels, colors::PROPOSAL)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use countertop_core::{Box2, ClassId, ClassSet, Frame, FrameSource, Intrinsics, ObjectClass};
    use std::sync::Arc;

    #[test]
    fn the_closest_proposals_of_each_missed_object_are_listed_best_first() {
        let mut classes = ClassSet::default();
        let mug = classes.add(ObjectClass { name: "mug".into(), evaluated: true, transparent: false });
        let can = classes.add(ObjectClass { name: "can".into(), evaluated: true, transparent: false });
        let box_ = classes.add(ObjectClass { name: "box".into(), evaluated: true, transparent: false });
        let frame = Frame {
            name: "f".into(),
            intrinsics: Intrinsics::pinhole(100, 100, 50.0, 50.0, 50.0, 50.0),
            world_from_camera: None,
            source: FrameSource::InMemory(Arc::new(Default::default())),
        };
        let scene = Scene {
            name: "s".into(),
            frames: vec![frame],
            classes,
            ground_truth: None,
            sparse: None,
            source_dir: None,
            poses_metric: true,
        };
        let gt = |c: ClassId, b: Box2| GtBox { instance: c.0 as u32, class: c, bbox: b, visible_fraction: None };
        let prop = |b: Box2| Proposal2d { bbox: b, score: 1.0, proposal3d: None };
        // The mug is found (IoU 1); the can (12 px wide) is cut into pieces of 3 and 4 px
        // (IoU 3/12 and 4/12 by hand); nothing overlaps the box.
        let gts = [
            gt(mug, Box2::new(0.0, 0.0, 10.0, 10.0)),
            gt(can, Box2::new(20.0, 0.0, 32.0, 10.0)),
            gt(box_, Box2::new(60.0, 60.0, 70.0, 70.0)),
        ];
        let props = [
            prop(Box2::new(0.0, 0.0, 10.0, 10.0)),
            prop(Box2::new(20.0, 0.0, 23.0, 10.0)),
            prop(Box2::new(20.0, 0.0, 24.0, 10.0)),
            prop(Box2::new(40.0, 40.0, 50.0, 50.0)),
        ];
        let (boxes, labels) = closest_to_missed(&scene, &gts, &props);
        assert_eq!(labels, ["can: IoU 0.33 (#1)", "can: IoU 0.25 (#2)", "box: no proposal overlaps it"], "{boxes:?}");
        assert_eq!(boxes[0], Box2::new(20.0, 0.0, 24.0, 10.0));
        assert_eq!(boxes[2], gts[2].bbox);
    }
}
