//! From a cloud to 3D proposals: plane removal levels, clustering at several radii, cuboids.

use countertop_core::{Cuboid, PointCloud, Proposal3d, ProposalOrigin};
use countertop_traits::{Clusterer, Context, Plane, PluginError};
use rayon::prelude::*;

/// Parameters of the cluster-based 3D proposal stage.
#[derive(Debug, Clone)]
pub struct ClusterProposalParams {
    /// Fractions of the planes (sorted by size) to remove, one cloud per fraction.
    pub removal_fractions: Vec<f32>,
    /// Clusterer radii, metres.
    pub radii_m: Vec<f32>,
    /// Clusters with fewer points are dropped.
    pub min_cluster_points: usize,
    /// Clusters with more points are dropped (walls, floor remnants).
    pub max_cluster_points: usize,
    /// Cuboids with an edge longer than this are not proposals (metres): the paper's objects
    /// are hand-held, and counter fronts or shelf edges left by plane removal are not.
    pub max_extent_m: f32,
    /// The cuboid of a cluster holds at least this fraction of its points (the paper: 0.9).
    pub cuboid_min_fraction: f32,
    /// Proposals whose cuboids overlap an earlier one by more than this 3D IoU are dropped.
    pub duplicate_iou: f32,
}

/// The point indices left after removing the largest `fraction` of `planes` (which are
/// sorted largest first). The number removed is `round(fraction * planes.len())`, at least
/// one when there are planes.
pub fn removal_level(n_points: usize, planes: &[Plane], fraction: f32) -> Vec<u32> {
    let n_remove =
        if planes.is_empty() { 0 } else { ((fraction * planes.len() as f32).round() as usize).clamp(1, planes.len()) };
    let mut removed = vec![false; n_points];
    for plane in &planes[..n_remove] {
        for &i in &plane.inliers {
            if let Some(r) = removed.get_mut(i as usize) {
                *r = true;
            }
        }
    }
    (0..n_points as u32).filter(|&i| !removed[i as usize]).collect()
}

/// The tightest axis-aligned cuboid holding at least `min_fraction` of `points`: the one
/// that minimises volume per included point (the paper's section 4). Direct search over the
/// six face positions by coordinate descent: starting from the bounding box, each face in turn
/// may move inward to any of the coordinate quantiles that keep `min_fraction` inside (steps
/// of half a percent), the move that lowers volume per point most is taken, until none does.
/// Returns the cuboid and the indices (into `points`) of the points inside it.
pub fn fit_cuboid(points: &[[f32; 3]], min_fraction: f32) -> Option<(Cuboid, Vec<u32>)> {
    let n = points.len();
    let bounding = Cuboid::bounding(points.iter().copied())?;
    if n < 4 {
        return Some((bounding, (0..n as u32).collect()));
    }
    let need = ((min_fraction.clamp(0.0, 1.0) * n as f32).ceil() as usize).max(1);
    let step = (n / 200).max(1);
    // Volume per point; a flat cuboid still has a small volume (1 mm floor per edge).
    let cost = |c: &Cuboid, inside: usize| {
        let s = c.size_m();
        (s[0].max(1e-3) * s[1].max(1e-3) * s[2].max(1e-3)) / inside.max(1) as f32
    };
    let mut best = bounding;
    let mut inside: Vec<[f32; 3]> = points.to_vec();
    let mut best_cost = cost(&best, n);
    for _ in 0..60 {
        // Moving a face inward to the t-th coordinate (among the points inside) leaves exactly
        // the points at or beyond it: counts come from the sorted coordinates, no rescans.
        let mut improved: Option<(Cuboid, f32)> = None;
        for k in 0..3 {
            let mut xs: Vec<f32> = inside.iter().map(|p| p[k]).collect();
            xs.sort_by(f32::total_cmp);
            let m = xs.len();
            let mut t = step;
            while t < m && m - t >= need {
                // Lower face to xs[t]: points with coordinate < xs[t] leave.
                let left = xs.partition_point(|&v| v < xs[t]);
                let mut c = best;
                c.min_m[k] = xs[t];
                let v = cost(&c, m - left);
                if m - left >= need && v < improved.map_or(best_cost, |b| b.1) - 1e-12 {
                    improved = Some((c, v));
                }
                // Upper face to xs[m - 1 - t]: points with coordinate > it leave.
                let hi = xs[m - 1 - t];
                let right = m - xs.partition_point(|&v| v <= hi);
                let mut c = best;
                c.max_m[k] = hi;
                let v = cost(&c, m - right);
                if m - right >= need && v < improved.map_or(best_cost, |b| b.1) - 1e-12 {
                    improved = Some((c, v));
                }
                t += step;
            }
        }
        match improved {
            Some((c, v)) => {
                best = c;
                best_cost = v;
                inside.retain(|p| best.contains(*p));
            }
            None => break,
        }
    }
    let inside = (0..n as u32).filter(|&i| best.contains(points[i as usize])).collect();
    Some((best, inside))
}

/// Cluster every removal level at every radius and turn clusters into 3D proposals, whose
/// `point_indices` refer to `cloud`. Duplicates (3D IoU above `duplicate_iou` with an earlier
/// proposal) are removed; the order is level by level, radius by radius, larger clusters
/// first.
pub fn cluster_proposals(
    cloud: &PointCloud,
    planes: &[Plane],
    clusterer: &dyn Clusterer,
    params: &ClusterProposalParams,
    ctx: &Context,
) -> Result<Vec<Proposal3d>, PluginError> {
    let mut out: Vec<Proposal3d> = Vec::new();
    for &fraction in &params.removal_fractions {
        let kept = removal_level(cloud.len(), planes, fraction);
        let level = cloud.select(&kept)?;
        for &radius_m in &params.radii_m {
            let labels = clusterer.cluster(&level, radius_m, ctx)?;
            if labels.len() != level.len() {
                return Err(PluginError::bad_input(
                    clusterer.name(),
                    format!("returned {} labels for {} points", labels.len(), level.len()),
                ));
            }
            let n_clusters = labels.iter().flatten().map(|&l| l as usize + 1).max().unwrap_or(0);
            let mut members: Vec<Vec<u32>> = vec![Vec::new(); n_clusters];
            for (i, l) in labels.iter().enumerate() {
                if let Some(l) = l {
                    members[*l as usize].push(kept[i]);
                }
            }
            members.retain(|m| m.len() >= params.min_cluster_points && m.len() <= params.max_cluster_points);
            members.sort_by_key(|m| std::cmp::Reverse(m.len()));
            let fitted: Vec<Option<(Cuboid, Vec<u32>)>> = members
                .par_iter()
                .map(|m| {
                    let pts: Vec<[f32; 3]> = m.iter().map(|&i| cloud.positions_m[i as usize]).collect();
                    let (cuboid, inside) = fit_cuboid(&pts, params.cuboid_min_fraction)?;
                    Some((cuboid, inside.iter().map(|&k| m[k as usize]).collect()))
                })
                .collect();
            for (cuboid, m) in fitted.into_iter().flatten() {
                if cuboid.size_m().iter().any(|&e| e > params.max_extent_m) {
                    continue;
                }
                if out.iter().any(|p| p.cuboid.iou(&cuboid) > params.duplicate_iou) {
                    continue;
                }
                out.push(Proposal3d {
                    cuboid,
                    point_indices: m,
                    origin: ProposalOrigin { planes_removed_fraction: fraction, radius_m },
                });
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cuboid_fit_ignores_sparse_outliers() {
        // A 10 x 6 x 4 cm box sampled on a 5 mm lattice, plus 4% of points strewn far away.
        let mut pts = Vec::new();
        for i in 0..=20 {
            for j in 0..=12 {
                for k in 0..=8 {
                    pts.push([i as f32 * 0.005, j as f32 * 0.005, k as f32 * 0.005]);
                }
            }
        }
        let n = pts.len();
        for q in 0..(n / 25) {
            let t = q as f32;
            pts.push([0.3 + 0.01 * (t * 0.7).sin(), -0.2 + 0.001 * t, 0.5 * (t * 0.3).cos()]);
        }
        let (c, inside) = fit_cuboid(&pts, 0.9).unwrap();
        for k in 0..3 {
            assert!(c.min_m[k].abs() < 0.011, "{c:?}");
        }
        assert!(
            (c.max_m[0] - 0.10).abs() < 0.011 && (c.max_m[1] - 0.06).abs() < 0.011 && (c.max_m[2] - 0.04).abs() < 0.011,
            "{c:?}"
        );
        assert!(inside.len() as f32 >= 0.9 * pts.len() as f32);
        // Everything inside is reported, nothing outside.
        assert!(inside.iter().all(|&i| c.contains(pts[i as usize])));
    }

    #[test]
    fn cuboid_fit_small_inputs() {
        assert!(fit_cuboid(&[], 0.9).is_none());
        let (c, inside) = fit_cuboid(&[[1.0, 2.0, 3.0]], 0.9).unwrap();
        assert_eq!(c.min_m, [1.0, 2.0, 3.0]);
        assert_eq!(inside, vec![0]);
    }
}
