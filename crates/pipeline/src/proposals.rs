//! From a cloud to 3D proposals: plane removal levels, clustering at several radii, cuboids.

use countertop_core::{Cuboid, PointCloud, Proposal3d, ProposalOrigin};
use countertop_traits::{Clusterer, Context, Plane, PluginError};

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
            for m in members {
                let Some(cuboid) = Cuboid::bounding(m.iter().map(|&i| cloud.positions_m[i as usize])) else { continue };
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
