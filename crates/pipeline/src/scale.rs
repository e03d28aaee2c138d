//! Scale of a structure-from-motion reconstruction, as the paper estimates it: for the sparse
//! points seen in a frame, keep those whose SfM depth `Z` lies between that frame's 10th and
//! 90th percentile, take the ratios `Z / z` to the sensor's depth `z` at the same pixel, and
//! keep the median of all ratios as `alpha` (SfM units per metre).

use countertop_core::{Frame, SparseModel};
use serde::Serialize;

/// The estimated scale and how well the frames agree on it.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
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

/// The similarity `dst ~ s R src + t` that best fits point pairs in the least-squares sense
/// (Umeyama 1991). Returns `(s, R as row-major 3x3, t)`; `None` for fewer than 3 pairs or
/// degenerate geometry.
pub fn umeyama(src: &[[f64; 3]], dst: &[[f64; 3]]) -> Option<(f64, [[f64; 3]; 3], [f64; 3])> {
    use nalgebra::{Matrix3, Vector3};
    let n = src.len().min(dst.len());
    if n < 3 {
        return None;
    }
    let v = |p: &[f64; 3]| Vector3::new(p[0], p[1], p[2]);
    let mu_s = src[..n].iter().map(v).sum::<Vector3<f64>>() / n as f64;
    let mu_d = dst[..n].iter().map(v).sum::<Vector3<f64>>() / n as f64;
    let mut cov = Matrix3::zeros();
    let mut var_s = 0.0;
    for (a, b) in src[..n].iter().zip(&dst[..n]) {
        let (da, db) = (v(a) - mu_s, v(b) - mu_d);
        cov += db * da.transpose();
        var_s += da.norm_squared();
    }
    cov /= n as f64;
    var_s /= n as f64;
    if var_s < 1e-18 {
        return None;
    }
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * vt;
    let s = (svd.singular_values.component_mul(&d.diagonal())).sum() / var_s;
    let t = mu_d - s * r * mu_s;
    let rows =
        [[r[(0, 0)], r[(0, 1)], r[(0, 2)]], [r[(1, 0)], r[(1, 1)], r[(1, 2)]], [r[(2, 0)], r[(2, 1)], r[(2, 2)]]];
    Some((s, rows, [t.x, t.y, t.z]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn umeyama_recovers_a_known_similarity() {
        let src: Vec<[f64; 3]> = (0..10).map(|i| [i as f64, (i * i) as f64 * 0.1, (i as f64).sin()]).collect();
        let (s, c, sn) = (2.5f64, 0.6f64.cos(), 0.6f64.sin());
        let dst: Vec<[f64; 3]> = src
            .iter()
            .map(|p| [s * (c * p[0] - sn * p[1]) + 1.0, s * (sn * p[0] + c * p[1]) - 2.0, s * p[2] + 0.5])
            .collect();
        let (s2, r, t) = umeyama(&src, &dst).unwrap();
        assert!((s2 - s).abs() < 1e-9, "{s2}");
        assert!((r[0][0] - c).abs() < 1e-9 && (r[1][0] - sn).abs() < 1e-9);
        assert!((t[0] - 1.0).abs() < 1e-9 && (t[1] + 2.0).abs() < 1e-9 && (t[2] - 0.5).abs() < 1e-9);
        assert!(umeyama(&src[..2], &dst[..2]).is_none());
    }
}
