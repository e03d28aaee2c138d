//! From a cloud to 3D proposals: plane removal levels, clustering at several radii, cuboids.

use countertop_core::{Cuboid, PointCloud, Proposal3d, ProposalOrigin};
use countertop_traits::{Clusterer, Context, LogItem, Plane, PluginError};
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
    /// Hierarchical grouping of adjacent clusters (beyond the paper; `None` = off).
    pub grouping: Option<GroupingParams>,
    /// Linking distances (metres) at which each removal level's connected components are
    /// proposals too (beyond the paper; empty = off): an object that plane removal leaves
    /// standing apart is found whole, whatever the clusterer's bandwidth does to it.
    pub component_links_m: Vec<f32>,
    /// Depth-edge components (beyond the paper; `None` = off; single view only, where the
    /// frame's pixels are known): see [`depth_edge_components`].
    pub depth_edges: Option<DepthEdgeParams>,
}

/// Depth-edge components of one frame (beyond the paper): at each removal level, the pixels
/// whose points are left form regions of the image where neighbouring pixels differ in depth
/// by less than `jump_m + jump_per_m2 * z²` (`z` the nearer of the two): a depth sensor's
/// noise and quantisation grow with the square of the depth (a Kinect's disparity step is
/// about 2.85 mm at 1 m and 7 cm at 5 m), so one fixed distance in metres either cuts far
/// objects into the stripes of their quantised depth or joins near ones to what touches them
/// in 3D. Regions follow the occlusion boundaries a single view has: a monitor stands out of
/// the wall behind it, a box out of the box it leans on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthEdgeParams {
    /// The jump allowed at any depth (metres).
    pub jump_m: f32,
    /// The jump's growth with depth (metres per square metre of depth).
    pub jump_per_m2: f32,
}

/// A frame's pixels as a single-view method sees them: each pixel's depth (0: none) and the
/// index of the frame cloud's point it went into ([`crate::fusion::NO_VOXEL`]: none).
#[derive(Debug, Clone, Copy)]
pub struct PixelView<'a> {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Row-major depths, metres.
    pub depth_m: &'a [f32],
    /// Row-major cloud indices ([`crate::fusion::frame_cloud_indexed`]).
    pub point: &'a [u32],
}

/// The depth-edge regions of `view` among the cloud points marked in `kept` (indexed by
/// cloud point): 4-connected pixels with a valid point kept, linked when their depths differ
/// by less than the jump of [`DepthEdgeParams`]; each region as the sorted, distinct cloud
/// points of its pixels, largest region first.
pub fn depth_edge_components(view: &PixelView<'_>, kept: &[bool], p: &DepthEdgeParams) -> Vec<Vec<u32>> {
    let (w, h) = (view.width as usize, view.height as usize);
    let n = w * h;
    if view.depth_m.len() != n || view.point.len() != n {
        return Vec::new();
    }
    let ok = |k: usize| {
        let q = view.point[k];
        q != crate::fusion::NO_VOXEL && kept.get(q as usize).copied().unwrap_or(false)
    };
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            let next = parent[parent[i as usize] as usize];
            parent[i as usize] = next;
            i = next;
        }
        i
    }
    let linked = |a: usize, b: usize| {
        let (za, zb) = (view.depth_m[a], view.depth_m[b]);
        let z = za.min(zb);
        (za - zb).abs() < p.jump_m + p.jump_per_m2 * z * z
    };
    for j in 0..h {
        for i in 0..w {
            let a = j * w + i;
            if !ok(a) {
                continue;
            }
            for b in [(i + 1 < w).then(|| a + 1), (j + 1 < h).then(|| a + w)].into_iter().flatten() {
                if ok(b) && linked(a, b) {
                    let (ra, rb) = (find(&mut parent, a as u32), find(&mut parent, b as u32));
                    if ra != rb {
                        parent[ra.max(rb) as usize] = ra.min(rb);
                    }
                }
            }
        }
    }
    let mut by_root: rustc_hash::FxHashMap<u32, Vec<u32>> = Default::default();
    for k in 0..n {
        if ok(k) {
            let r = find(&mut parent, k as u32);
            by_root.entry(r).or_default().push(view.point[k]);
        }
    }
    let mut regions: Vec<(u32, Vec<u32>)> = by_root
        .into_iter()
        .map(|(r, mut m)| {
            m.sort_unstable();
            m.dedup();
            (r, m)
        })
        .collect();
    // Largest first; ties by the region's first pixel, so the order is the same every run.
    regions.sort_by(|a, b| b.1.len().cmp(&a.1.len()).then(a.0.cmp(&b.0)));
    regions.into_iter().map(|(_, m)| m).collect()
}

/// Hierarchical grouping of the clusters of one clustering, in the manner of Selective
/// Search but in 3D: clusters closer than `adjacency_m` are neighbours; the most similar
/// neighbouring pair (size + fill + colour, each in `[0, 1]`) is joined, again and again,
/// and every group made on the way is a proposal. It mends what one bandwidth cannot: a tall
/// bottle that mean shift at 5 cm cuts into pieces, and at 8 cm joins to its neighbour, is
/// one of the groups of its 5 cm pieces.
#[derive(Debug, Clone, Copy)]
pub struct GroupingParams {
    /// Clusters with points closer than this are neighbours (metres).
    pub adjacency_m: f32,
    /// Groups whose bounding box would exceed this edge are not formed (metres).
    pub max_extent_m: f32,
    /// Weight of colour similarity (histogram intersection; 0 ignores colour).
    pub colour_weight: f32,
}

/// The point indices left after removing the largest `fraction` of `planes` (which are
/// sorted largest first). The number removed is `round(fraction * planes.len())`, at least
/// one when there are planes.
pub fn removal_level(n_points: usize, planes: &[Plane], fraction: f32) -> Vec<u32> {
    let n_remove = planes_removed(planes.len(), fraction);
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

/// How many of `n_planes` planes the removal level at `fraction` removes:
/// `round(fraction * n_planes)`, at least one when there are planes.
pub fn planes_removed(n_planes: usize, fraction: f32) -> usize {
    if n_planes == 0 { 0 } else { ((fraction * n_planes as f32).round() as usize).clamp(1, n_planes) }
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
/// first. A level that removes as many planes as an earlier one has the same points and is
/// skipped (its clusters would all be duplicates); the recording says so.
pub fn cluster_proposals(
    cloud: &PointCloud,
    planes: &[Plane],
    clusterer: &dyn Clusterer,
    params: &ClusterProposalParams,
    ctx: &Context,
) -> Result<Vec<Proposal3d>, PluginError> {
    cluster_proposals_in_view(cloud, planes, clusterer, params, None, ctx)
}

/// [`cluster_proposals`] on one frame's cloud whose pixels are known (`view`), so that
/// `params.depth_edges` adds each level's depth-edge regions ([`depth_edge_components`]).
pub fn cluster_proposals_in_view(
    cloud: &PointCloud,
    planes: &[Plane],
    clusterer: &dyn Clusterer,
    params: &ClusterProposalParams,
    view: Option<&PixelView<'_>>,
    ctx: &Context,
) -> Result<Vec<Proposal3d>, PluginError> {
    let mut out: Vec<Proposal3d> = Vec::new();
    // What became proposals at one setting, for the recording (a colour per proposal).
    let log_setting = |out: &[Proposal3d], from: usize, setting: String| -> Result<(), PluginError> {
        if !ctx.recording() || out.len() == from {
            return Ok(());
        }
        let groups: Vec<&[u32]> = out[from..].iter().map(|p| p.point_indices.as_slice()).collect();
        ctx.log(LogItem::Clusters { setting: &setting, cloud, groups: &groups })
    };
    // Planes removed -> the first level's name.
    let mut done: Vec<(usize, String)> = Vec::new();
    for &fraction in &params.removal_fractions {
        let pct = fraction * 100.0;
        let name = format!("removed_{pct:.0}");
        let n_removed = planes_removed(planes.len(), fraction);
        if let Some((_, same_as)) = done.iter().find(|(n, _)| *n == n_removed) {
            if ctx.recording() {
                ctx.log(LogItem::LevelSkipped {
                    name: &name,
                    same_as,
                    planes_removed: n_removed,
                    planes: planes.len(),
                })?;
            }
            continue;
        }
        done.push((n_removed, name.clone()));
        let kept = removal_level(cloud.len(), planes, fraction);
        if ctx.recording() {
            ctx.log(LogItem::Level { name: &name, cloud, kept: &kept })?;
        }
        let level = cloud.select(&kept)?;
        if let (Some(view), Some(edges)) = (view, &params.depth_edges) {
            let from = out.len();
            let mut mask = vec![false; cloud.len()];
            for &k in &kept {
                mask[k as usize] = true;
            }
            let groups = depth_edge_components(view, &mask, edges).into_iter().map(|m| (m, 0));
            add_proposals(&mut out, cloud, groups.collect(), params, fraction, edges.jump_m);
            log_setting(&out, from, format!("removed_{pct:.0}_depth_edges"))?;
        }
        for &link_m in &params.component_links_m {
            let from = out.len();
            let groups = members_of(&connected_components(&level, link_m), &kept).into_iter().map(|m| (m, 0));
            add_proposals(&mut out, cloud, groups.collect(), params, fraction, link_m);
            log_setting(&out, from, format!("removed_{pct:.0}_links_{link_m:.3}"))?;
        }
        for &radius_m in &params.radii_m {
            let from = out.len();
            let labels = clusterer.cluster(&level, radius_m, ctx)?;
            if labels.len() != level.len() {
                return Err(PluginError::bad_input(
                    clusterer.name(),
                    format!("returned {} labels for {} points", labels.len(), level.len()),
                ));
            }
            let mut members = members_of(&labels, &kept);
            members.sort_by_key(|m| std::cmp::Reverse(m.len()));
            add_proposals(&mut out, cloud, members.into_iter().map(|m| (m, 1)).collect(), params, fraction, radius_m);
            if let Some(g) = &params.grouping {
                let groups = group_clusters(cloud, &kept, &labels, params.max_cluster_points, g);
                add_proposals(&mut out, cloud, groups, params, fraction, radius_m);
            }
            log_setting(&out, from, format!("removed_{pct:.0}_r{radius_m:.3}"))?;
        }
    }
    Ok(out)
}

/// The members of each label (indices into the cloud, through `kept`), label by label.
fn members_of(labels: &[Option<u32>], kept: &[u32]) -> Vec<Vec<u32>> {
    let n = labels.iter().flatten().map(|&l| l as usize + 1).max().unwrap_or(0);
    let mut members: Vec<Vec<u32>> = vec![Vec::new(); n];
    for (i, l) in labels.iter().enumerate() {
        if let Some(l) = l {
            members[*l as usize].push(kept[i]);
        }
    }
    members
}

/// Turn point groups `(indices into cloud, clusters joined)` into proposals, in the given
/// order: groups of a size outside the limits are skipped; each kept group's 90% cuboid is a
/// proposal unless it is too large or a near-duplicate of one already in `out`.
fn add_proposals(
    out: &mut Vec<Proposal3d>,
    cloud: &PointCloud,
    groups: Vec<(Vec<u32>, u32)>,
    params: &ClusterProposalParams,
    fraction: f32,
    radius_m: f32,
) {
    let fitted: Vec<Option<(Cuboid, Vec<u32>, u32)>> = groups
        .par_iter()
        .filter(|(m, _)| m.len() >= params.min_cluster_points && m.len() <= params.max_cluster_points)
        .map(|(m, k)| {
            let pts: Vec<[f32; 3]> = m.iter().map(|&i| cloud.positions_m[i as usize]).collect();
            let (cuboid, inside) = fit_cuboid(&pts, params.cuboid_min_fraction)?;
            Some((cuboid, inside.iter().map(|&q| m[q as usize]).collect(), *k))
        })
        .collect();
    for (cuboid, point_indices, clusters) in fitted.into_iter().flatten() {
        if cuboid.size_m().iter().any(|&e| e > params.max_extent_m)
            || out.iter().any(|p| p.cuboid.iou(&cuboid) > params.duplicate_iou)
        {
            continue;
        }
        out.push(Proposal3d {
            cuboid,
            point_indices,
            origin: ProposalOrigin { planes_removed_fraction: fraction, radius_m, clusters },
        });
    }
}

/// Objectness of a 3D proposal's points for ranking under a budget: the point count,
/// discounted when the points are nearly flat (their smallest principal standard deviation
/// below `thickness_m`), because flat fragments are the pieces of walls, counter fronts and
/// shelf edges that plane removal leaves, while objects seen from any side have depth.
pub fn objectness(points: impl Iterator<Item = [f32; 3]>, thickness_m: f32) -> f32 {
    let pts: Vec<nalgebra::Vector3<f64>> =
        points.map(|p| nalgebra::Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect();
    if pts.len() < 4 {
        return 0.0;
    }
    let n = pts.len() as f64;
    let mean = pts.iter().sum::<nalgebra::Vector3<f64>>() / n;
    let cov = pts.iter().map(|p| (p - mean) * (p - mean).transpose()).sum::<nalgebra::Matrix3<f64>>() / n;
    let smallest = cov.symmetric_eigenvalues().min().max(0.0).sqrt() as f32;
    n as f32 * (smallest / thickness_m.max(1e-6)).min(1.0)
}

/// Connected components of `cloud` where points closer than `link_m` are linked: a label per
/// point (components numbered from 0 in order of their first point). Union-find over a hash
/// grid of cells of edge `link_m`, so only points in neighbouring cells are compared.
pub fn connected_components(cloud: &PointCloud, link_m: f32) -> Vec<Option<u32>> {
    use rustc_hash::FxHashMap;
    let n = cloud.len();
    if n == 0 || !(link_m > 0.0) {
        return vec![None; n];
    }
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            parent[i as usize] = parent[parent[i as usize] as usize];
            i = parent[i as usize];
        }
        i
    }
    let cell = |p: &[f32; 3]| -> [i32; 3] { p.map(|v| (v / link_m).floor() as i32) };
    let mut cells: FxHashMap<[i32; 3], Vec<u32>> = FxHashMap::default();
    for (i, p) in cloud.positions_m.iter().enumerate() {
        cells.entry(cell(p)).or_default().push(i as u32);
    }
    let d2 = link_m * link_m;
    for (c, ps) in &cells {
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    // Each unordered pair of cells once.
                    if (dx, dy, dz) < (0, 0, 0) {
                        continue;
                    }
                    let Some(other) = cells.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) else { continue };
                    for &a in ps {
                        let pa = cloud.positions_m[a as usize];
                        for &b in other {
                            if (dx, dy, dz) == (0, 0, 0) && b <= a {
                                continue;
                            }
                            let pb = cloud.positions_m[b as usize];
                            if (0..3).map(|k| (pa[k] - pb[k]).powi(2)).sum::<f32>() < d2 {
                                let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
                                if ra != rb {
                                    parent[ra.max(rb) as usize] = ra.min(rb);
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    let mut ids: FxHashMap<u32, u32> = FxHashMap::default();
    (0..n as u32)
        .map(|i| {
            let r = find(&mut parent, i);
            let next = ids.len() as u32;
            Some(*ids.entry(r).or_insert(next))
        })
        .collect()
}

/// A region of the grouping: its points (indices into the cloud), bounding box and colour
/// histogram (8 bins per RGB channel, counts).
struct Region {
    points: Vec<u32>,
    min: [f32; 3],
    max: [f32; 3],
    hist: [f32; 24],
    clusters: u32,
    alive: bool,
}

impl Region {
    fn volume(min: &[f32; 3], max: &[f32; 3]) -> f32 {
        (0..3).map(|k| (max[k] - min[k]).max(0.01)).product()
    }
}

/// The groups made by hierarchical grouping of the clusters in `labels` (one label per
/// index of `kept`, which indexes `cloud`): `(points, number of clusters joined)` for every
/// group of two or more clusters, in the order they were formed.
///
/// Written here rather than taken from a crate: the region-adjacency grouping of Selective
/// Search exists only for 2D images.
pub fn group_clusters(
    cloud: &PointCloud,
    kept: &[u32],
    labels: &[Option<u32>],
    max_points: usize,
    params: &GroupingParams,
) -> Vec<(Vec<u32>, u32)> {
    use rustc_hash::{FxHashMap, FxHashSet};
    use std::cmp::Ordering;
    use std::collections::BinaryHeap;

    let n_clusters = labels.iter().flatten().map(|&l| l as usize + 1).max().unwrap_or(0);
    if n_clusters < 2 || params.adjacency_m <= 0.0 {
        return Vec::new();
    }
    let mut regions: Vec<Region> = (0..n_clusters)
        .map(|_| Region {
            points: Vec::new(),
            min: [f32::INFINITY; 3],
            max: [f32::NEG_INFINITY; 3],
            hist: [0.0; 24],
            clusters: 1,
            alive: true,
        })
        .collect();
    let cell = |p: &[f32; 3]| -> [i32; 3] { p.map(|v| (v / params.adjacency_m).floor() as i32) };
    // Points by cell of edge `adjacency_m`: two points closer than that are in the same or
    // adjacent cells.
    let mut cells: FxHashMap<[i32; 3], Vec<(u32, [f32; 3])>> = FxHashMap::default();
    for (i, l) in labels.iter().enumerate() {
        let Some(l) = *l else { continue };
        let idx = kept[i];
        let p = cloud.positions_m[idx as usize];
        let r = &mut regions[l as usize];
        r.points.push(idx);
        for k in 0..3 {
            r.min[k] = r.min[k].min(p[k]);
            r.max[k] = r.max[k].max(p[k]);
        }
        if let Some(c) = cloud.colors.as_ref().and_then(|c| c.get(idx as usize)) {
            for k in 0..3 {
                r.hist[k * 8 + (c[k] / 32) as usize] += 1.0;
            }
        }
        cells.entry(cell(&p)).or_default().push((l, p));
    }
    for r in regions.iter_mut() {
        if r.points.len() > max_points {
            r.alive = false;
        }
    }
    // Neighbouring clusters: a point of one closer than `adjacency_m` to a point of the other.
    let d2 = params.adjacency_m * params.adjacency_m;
    let mut neighbours: Vec<FxHashSet<u32>> = vec![FxHashSet::default(); n_clusters];
    for (c, ps) in &cells {
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(other) = cells.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) else { continue };
                    for &(a, pa) in ps {
                        for &(b, pb) in other {
                            if a != b
                                && regions[a as usize].alive
                                && regions[b as usize].alive
                                && (0..3).map(|k| (pa[k] - pb[k]).powi(2)).sum::<f32>() < d2
                            {
                                neighbours[a as usize].insert(b);
                            }
                        }
                    }
                }
            }
        }
    }
    let total = labels.iter().flatten().count().max(1) as f32;
    let similarity = |a: &Region, b: &Region| -> Option<f32> {
        let min: [f32; 3] = std::array::from_fn(|k| a.min[k].min(b.min[k]));
        let max: [f32; 3] = std::array::from_fn(|k| a.max[k].max(b.max[k]));
        if (0..3).any(|k| max[k] - min[k] > params.max_extent_m) {
            return None;
        }
        let size = 1.0 - (a.points.len() + b.points.len()) as f32 / total;
        let fill =
            ((Region::volume(&a.min, &a.max) + Region::volume(&b.min, &b.max)) / Region::volume(&min, &max)).min(1.0);
        let (na, nb) = (a.points.len().max(1) as f32, b.points.len().max(1) as f32);
        let has_colour = a.hist.iter().any(|&v| v > 0.0) && b.hist.iter().any(|&v| v > 0.0);
        let colour =
            if has_colour { (0..24).map(|k| (a.hist[k] / na).min(b.hist[k] / nb)).sum::<f32>() / 3.0 } else { 0.0 };
        Some(size + fill + params.colour_weight * colour)
    };
    #[derive(PartialEq)]
    struct Pair(f32, u32, u32);
    impl Eq for Pair {}
    impl PartialOrd for Pair {
        fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
            Some(self.cmp(other))
        }
    }
    impl Ord for Pair {
        // Most similar first; ties by the smaller ids, so the order is deterministic.
        fn cmp(&self, other: &Self) -> Ordering {
            self.0.total_cmp(&other.0).then_with(|| (other.1, other.2).cmp(&(self.1, self.2)))
        }
    }
    let mut heap = BinaryHeap::new();
    for (a, ns) in neighbours.iter().enumerate() {
        for &b in ns {
            if (a as u32) < b
                && let Some(s) = similarity(&regions[a], &regions[b as usize])
            {
                heap.push(Pair(s, a as u32, b));
            }
        }
    }
    let mut out = Vec::new();
    while let Some(Pair(_, a, b)) = heap.pop() {
        if !regions[a as usize].alive || !regions[b as usize].alive {
            continue;
        }
        let (ra, rb) = (&regions[a as usize], &regions[b as usize]);
        if ra.points.len() + rb.points.len() > max_points {
            continue;
        }
        let mut points = Vec::with_capacity(ra.points.len() + rb.points.len());
        points.extend_from_slice(&ra.points);
        points.extend_from_slice(&rb.points);
        let joined = Region {
            min: std::array::from_fn(|k| ra.min[k].min(rb.min[k])),
            max: std::array::from_fn(|k| ra.max[k].max(rb.max[k])),
            hist: std::array::from_fn(|k| ra.hist[k] + rb.hist[k]),
            clusters: ra.clusters + rb.clusters,
            points,
            alive: true,
        };
        regions[a as usize].alive = false;
        regions[b as usize].alive = false;
        regions[a as usize].points = Vec::new();
        regions[b as usize].points = Vec::new();
        let id = regions.len() as u32;
        let mut ns: Vec<u32> = neighbours[a as usize]
            .union(&neighbours[b as usize])
            .copied()
            .filter(|&c| c != a && c != b && regions[c as usize].alive)
            .collect();
        ns.sort_unstable();
        out.push((joined.points.clone(), joined.clusters));
        regions.push(joined);
        neighbours.push(ns.iter().copied().collect());
        for &c in &ns {
            neighbours[c as usize].insert(id);
            if let Some(s) = similarity(&regions[c as usize], &regions[id as usize]) {
                heap.push(Pair(s, c, id));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Connected components at the radius, counting its calls.
    struct Counting(std::sync::atomic::AtomicUsize);

    impl Clusterer for Counting {
        fn name(&self) -> &str {
            "counting"
        }
        fn cluster(&self, cloud: &PointCloud, radius_m: f32, _: &Context) -> Result<Vec<Option<u32>>, PluginError> {
            self.0.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            Ok(connected_components(cloud, radius_m))
        }
    }

    #[test]
    fn levels_that_remove_the_same_planes_are_clustered_once() {
        // A 1 x 1 m floor and a wall (1 cm lattices), a 5 cm cube on the floor and a 5 cm cube
        // against the wall. Two planes: fractions 0.5, 0.33 and 0.25 all remove one plane
        // (round(0.66) = round(0.5) = 1), 1.0 removes both.
        let mut pts = Vec::new();
        for i in 0..100 {
            for j in 0..100 {
                pts.push([i as f32 * 0.01, j as f32 * 0.01, 0.0]);
            }
        }
        let floor: Vec<u32> = (0..pts.len() as u32).collect();
        let wall_from = pts.len() as u32;
        for j in 0..100 {
            for k in 1..100 {
                pts.push([-0.01, j as f32 * 0.01, k as f32 * 0.01]);
            }
        }
        let wall: Vec<u32> = (wall_from..pts.len() as u32).collect();
        for (x0, z0) in [(0.5f32, 0.01f32), (0.01, 0.5)] {
            for i in 0..5 {
                for j in 0..5 {
                    for k in 0..5 {
                        pts.push([x0 + i as f32 * 0.01, 0.5 + j as f32 * 0.01, z0 + k as f32 * 0.01]);
                    }
                }
            }
        }
        let cloud = PointCloud::from_positions(pts);
        let planes = vec![
            Plane { normal: [0.0, 0.0, 1.0], distance_m: 0.0, inliers: floor },
            Plane { normal: [1.0, 0.0, 0.0], distance_m: -0.01, inliers: wall },
        ];
        let params = |fractions: Vec<f32>| ClusterProposalParams {
            depth_edges: None,
            removal_fractions: fractions,
            radii_m: vec![0.012, 0.02],
            min_cluster_points: 20,
            max_cluster_points: 1_000_000,
            max_extent_m: 0.5,
            cuboid_min_fraction: 0.9,
            duplicate_iou: 0.9,
            grouping: None,
            component_links_m: Vec::new(),
        };
        let sink = countertop_traits::MemorySink::default();
        let ctx = Context::new(0).with_sink(&sink);
        let counting = Counting(Default::default());
        let all = cluster_proposals(&cloud, &planes, &counting, &params(vec![0.5, 0.33, 0.25, 1.0]), &ctx).unwrap();
        // Two distinct levels x two radii.
        assert_eq!(counting.0.load(std::sync::atomic::Ordering::Relaxed), 4);
        let distinct =
            cluster_proposals(&cloud, &planes, &counting, &params(vec![0.5, 1.0]), &Context::new(0)).unwrap();
        let cuboids = |v: &[Proposal3d]| v.iter().map(|p| p.cuboid).collect::<Vec<_>>();
        assert_eq!(cuboids(&all), cuboids(&distinct));
        // The first level (floor removed) gives both cubes at 1.2 cm; every later one only
        // duplicates.
        assert_eq!(all.len(), 2, "{:?}", cuboids(&all));
        let lines = sink.lines();
        assert!(lines.contains(&"level removed_33 same as removed_50".to_string()), "{lines:?}");
        assert!(lines.contains(&"level removed_25 same as removed_50".to_string()), "{lines:?}");
        assert_eq!(lines.iter().filter(|l| l.starts_with("level ") && !l.contains("same as")).count(), 2, "{lines:?}");
    }

    #[test]
    fn grouping_joins_the_pieces_of_one_object_first() {
        // A 6 x 6 x 20 cm column on a 1 cm lattice cut into a lower and an upper piece
        // (labels 0 and 1), a cube 5 cm to its side (label 2, touching nothing), and a cube
        // touching the column's top from the side with other colours (label 3).
        let mut pts = Vec::new();
        let mut labels = Vec::new();
        let mut colors = Vec::new();
        for i in 0..6 {
            for j in 0..6 {
                for k in 0..20 {
                    pts.push([i as f32 * 0.01, j as f32 * 0.01, k as f32 * 0.01]);
                    labels.push(Some(if k < 10 { 0 } else { 1 }));
                    colors.push([200, 40, 40]);
                }
            }
        }
        for i in 0..4 {
            for j in 0..4 {
                for k in 0..4 {
                    pts.push([0.10 + i as f32 * 0.01, j as f32 * 0.01, k as f32 * 0.01]);
                    labels.push(Some(2));
                    colors.push([40, 200, 40]);
                    pts.push([0.06 + i as f32 * 0.01, j as f32 * 0.01, 0.16 + k as f32 * 0.01]);
                    labels.push(Some(3));
                    colors.push([40, 40, 200]);
                }
            }
        }
        let n = pts.len();
        let mut cloud = PointCloud::from_positions(pts);
        cloud.colors = Some(colors);
        let kept: Vec<u32> = (0..n as u32).collect();
        let params = GroupingParams { adjacency_m: 0.012, max_extent_m: 0.6, colour_weight: 1.0 };
        let groups = group_clusters(&cloud, &kept, &labels, usize::MAX, &params);
        // First the column's two pieces; then the column with the touching cube; never the
        // lone cube.
        assert_eq!(groups.len(), 2, "{:?}", groups.iter().map(|g| g.0.len()).collect::<Vec<_>>());
        assert_eq!(groups[0].0.len(), 720);
        assert_eq!(groups[0].1, 2);
        assert_eq!(groups[1].0.len(), 784);
        assert!(groups.iter().all(|(g, _)| g.iter().all(|&i| labels[i as usize] != Some(2))));
        // Deterministic, and off without neighbours.
        assert_eq!(groups, group_clusters(&cloud, &kept, &labels, usize::MAX, &params));
        let far = GroupingParams { adjacency_m: 0.005, ..params };
        assert!(group_clusters(&cloud, &kept, &labels, usize::MAX, &far).is_empty());
    }

    #[test]
    fn objectness_discounts_flat_fragments() {
        // 216 points in a 6 cm cube against 216 in a flat 15 x 15 cm patch.
        let cube: Vec<[f32; 3]> =
            (0..216).map(|q| [(q % 6) as f32 * 0.01, (q / 6 % 6) as f32 * 0.01, (q / 36) as f32 * 0.01]).collect();
        let flat: Vec<[f32; 3]> = (0..216).map(|q| [(q % 15) as f32 * 0.01, (q / 15) as f32 * 0.01, 0.0]).collect();
        // The cube's smallest standard deviation is 1.7 cm: not discounted.
        assert!((objectness(cube.iter().copied(), 0.01) - 216.0).abs() < 1e-3);
        assert!(objectness(flat.iter().copied(), 0.01) < 1.0);
        assert_eq!(objectness([[0.0; 3]; 3].into_iter(), 0.01), 0.0);
    }

    #[test]
    fn depth_edges_split_at_the_depth_jump_that_grows_with_depth() {
        // 6x2 pixels, each its own cloud point: a ramp of 1 cm steps (one region), a 5 cm
        // jump at 1 m (an edge: 5 > 2 + 0.6 cm), then the same 5 cm at 3 m (2 + 5.4 cm: no
        // edge), and a pixel without depth.
        let depth = [1.00, 1.01, 1.02, 1.07, 3.0, 3.05, 1.00, 1.01, 1.02, 1.07, 3.0, 0.0];
        let point: Vec<u32> =
            (0..12).map(|k| if depth[k] > 0.0 { k as u32 } else { crate::fusion::NO_VOXEL }).collect();
        let view = PixelView { width: 6, height: 2, depth_m: &depth, point: &point };
        let p = DepthEdgeParams { jump_m: 0.02, jump_per_m2: 0.006 };
        let all = vec![true; 12];
        let r = depth_edge_components(&view, &all, &p);
        assert_eq!(r, vec![vec![0, 1, 2, 6, 7, 8], vec![4, 5, 10], vec![3, 9]], "largest first");
        // Without the growth, 5 cm at 3 m is an edge too.
        let flat = DepthEdgeParams { jump_m: 0.02, jump_per_m2: 0.0 };
        assert_eq!(depth_edge_components(&view, &all, &flat).len(), 4);
        // Points removed (a plane) cut the region.
        let mut kept = all.clone();
        kept[1] = false;
        kept[7] = false;
        let r = depth_edge_components(&view, &kept, &p);
        assert_eq!(r, vec![vec![4, 5, 10], vec![0, 6], vec![2, 8], vec![3, 9]], "ties in pixel order");
    }

    #[test]
    fn connected_components_split_at_the_link_distance() {
        // Two rows of points 1 cm apart, 3 cm between the rows' ends, and one lone point.
        let mut pts: Vec<[f32; 3]> = (0..10).map(|i| [i as f32 * 0.01, 0.0, 0.0]).collect();
        pts.extend((0..10).map(|i| [0.12 + i as f32 * 0.01, 0.0, 0.0]));
        pts.push([1.0, 1.0, 1.0]);
        let cloud = PointCloud::from_positions(pts);
        let l = connected_components(&cloud, 0.015);
        assert!(l[..10].iter().all(|&v| v == Some(0)), "{l:?}");
        assert!(l[10..20].iter().all(|&v| v == Some(1)), "{l:?}");
        assert_eq!(l[20], Some(2));
        // At 4 cm the rows join.
        let l = connected_components(&cloud, 0.04);
        assert!(l[..20].iter().all(|&v| v == Some(0)), "{l:?}");
        assert!(connected_components(&PointCloud::default(), 0.01).is_empty());
    }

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
