//! Ground-truth 2D boxes from 3D segments, as the paper annotates GMU Kitchens: each
//! object's points are projected into every frame, those that pass a depth test against the
//! frame's depth are kept (occlusion), and their extent is the box. Objects with fewer than
//! `min_visible_points` visible points get no box in that frame.

use crate::projection::visible_box;
use countertop_core::{CoreError, Frame, GtBox, GtObject};
use rayon::prelude::*;

/// Annotation parameters.
#[derive(Debug, Clone, Copy)]
pub struct AnnotateParams {
    /// A point farther than the measured depth by more than this is occluded (metres).
    pub depth_tolerance_m: f32,
    /// Fewer visible points than this: no box.
    pub min_visible_points: usize,
}

/// Boxes per frame (same order as `frames`) for `objects`; frames without a pose get none.
pub fn boxes_from_segments(
    frames: &[Frame],
    objects: &[GtObject],
    params: &AnnotateParams,
) -> Result<Vec<Vec<GtBox>>, CoreError> {
    frames
        .par_iter()
        .map(|frame| {
            let Some(pose) = &frame.world_from_camera else { return Ok(Vec::new()) };
            let images = frame.load()?;
            let camera_from_world = pose.inverse();
            Ok(objects
                .iter()
                .filter_map(|o| {
                    let bbox = visible_box(
                        o.segment_in_world_m.iter().copied(),
                        &camera_from_world,
                        &frame.intrinsics,
                        &images.depth,
                        params.depth_tolerance_m,
                        params.min_visible_points,
                    )?;
                    Some(GtBox { instance: o.instance, class: o.class, bbox, visible_fraction: None })
                })
                .collect())
        })
        .collect()
}
