//! Scale of a structure-from-motion reconstruction, as the paper estimates it: for the sparse
//! points seen in a frame, keep those whose SfM depth `Z` lies between that frame's 10th and
//! 90th percentile, take the ratios `Z / z` to the sensor's depth `z` at the same pixel, and
//! keep the median of all ratios as `alpha` (SfM units per metre).

use countertop_core::{Frame, SparseModel};
use serde::Serialize;

/// The estimated scale and how well the frames agree on it.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ScaleEstimate {
    /// SfM units per metre: metric = SfM / alpha.
    pub alpha: f64,
    /// Ratios used.
    pub ratios: usize,
    /// Frames that contributed.
    pub frames: usize,
    /// Interquartile range of the ratios relative to alpha (spread).
    pub relative_iqr: f64,
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

/// Estimate alpha from frames with SfM poses (`world_from_camera` in SfM units) and depth,
/// and the sparse model's observations. `None` when no frame gives a ratio.
pub fn estimate_scale(
    frames: &[Frame],
    sparse: &SparseModel,
) -> Result<Option<ScaleEstimate>, countertop_core::CoreError> {
    let mut ratios = Vec::new();
    let mut used_frames = 0;
    for (f, frame) in frames.iter().enumerate() {
        let (Some(pose), Some(obs)) = (&frame.world_from_camera, sparse.observations.get(f)) else { continue };
        if obs.is_empty() {
            continue;
        }
        let images = frame.load()?;
        let camera_from_world = pose.inverse();
        let mut pairs = Vec::new();
        for &(pi, uv) in obs {
            let Some(p) = sparse.points.get(pi as usize) else { continue };
            let big_z = camera_from_world.transform_point(*p)[2];
            let (i, j) = (uv[0].floor(), uv[1].floor());
            if big_z <= 0.0 || i < 0.0 || j < 0.0 || i >= images.depth.width as f32 || j >= images.depth.height as f32 {
                continue;
            }
            if let Some(z) = images.depth.get(i as u32, j as u32) {
                pairs.push((big_z, z as f64));
            }
        }
        if pairs.len() < 3 {
            continue;
        }
        let mut zs: Vec<f64> = pairs.iter().map(|p| p.0).collect();
        zs.sort_by(f64::total_cmp);
        let (lo, hi) = (percentile(&zs, 0.1), percentile(&zs, 0.9));
        let before = ratios.len();
        ratios.extend(pairs.iter().filter(|(zz, _)| *zz >= lo && *zz <= hi).map(|(zz, z)| zz / z));
        if ratios.len() > before {
            used_frames += 1;
        }
    }
    if ratios.is_empty() {
        return Ok(None);
    }
    ratios.sort_by(f64::total_cmp);
    let alpha = percentile(&ratios, 0.5);
    let iqr = percentile(&ratios, 0.75) - percentile(&ratios, 0.25);
    Ok(Some(ScaleEstimate { alpha, ratios: ratios.len(), frames: used_frames, relative_iqr: iqr / alpha }))
}
