//! `kind = "mean_shift"`: mean shift with a flat kernel, as scikit-learn's `MeanShift` with
//! `bin_seeding=True` (the paper's clusterer).
//!
//! 1. Seeds: points are binned as scikit-learn does (`round(point / bin_size)`, with
//!    `bin_size = bin_size_factor x radius`); each bin with at least `min_bin_freq` points
//!    seeds at `bin x bin_size`.
//! 2. Each seed moves to the mean of the points within `radius` of it, until it moves less
//!    than `1e-3 x radius` or after `max_iterations` (in parallel over seeds).
//! 3. Converged centres are sorted by how many points they hold; a centre within `radius` of a
//!    stronger one is dropped.
//! 4. Every point takes its nearest centre; clusters with fewer than `min_points` points are
//!    noise (`None`). Ids are `0..k` in order of strength.
//!
//! Neighbour queries run on a kiddo KD-tree. No crate offers mean shift on 3D point clouds at
//! this size (linfa-clustering has none), hence this implementation.

use countertop_core::PointCloud;
use countertop_traits::{ClusterId, Clusterer, ConfigError, Context, PluginError, Registry, check, factory};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Parameters of `kind = "mean_shift"`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeanShiftParams {
    /// A bin needs this many points to seed (>= 1; scikit-learn's `min_bin_freq`).
    #[serde(default = "d_min_bin_freq")]
    pub min_bin_freq: u64,
    /// Bin size as a multiple of the radius (> 0; scikit-learn uses 1).
    #[serde(default = "d_bin_factor")]
    pub bin_size_factor: f64,
    /// Iterations per seed at most (>= 1).
    #[serde(default = "d_iters")]
    pub max_iterations: u64,
    /// Clusters with fewer points are noise (>= 1).
    #[serde(default = "d_min_points")]
    pub min_points: u64,
}

fn d_min_bin_freq() -> u64 {
    5
}
fn d_bin_factor() -> f64 {
    1.0
}
fn d_iters() -> u64 {
    300
}
fn d_min_points() -> u64 {
    10
}

impl Default for MeanShiftParams {
    fn default() -> Self {
        Self {
            min_bin_freq: d_min_bin_freq(),
            bin_size_factor: d_bin_factor(),
            max_iterations: d_iters(),
            min_points: d_min_points(),
        }
    }
}

/// Mean shift.
#[derive(Debug, Clone)]
pub struct MeanShift {
    params: MeanShiftParams,
}

impl MeanShift {
    /// Check parameters and build.
    pub fn new(section: &str, params: MeanShiftParams) -> Result<Self, ConfigError> {
        check::count(&format!("{section}.min_bin_freq"), params.min_bin_freq, 1, 1_000_000_000)?;
        check::in_range(&format!("{section}.bin_size_factor"), params.bin_size_factor, 1e-3, 100.0)?;
        check::count(&format!("{section}.max_iterations"), params.max_iterations, 1, 1_000_000)?;
        check::count(&format!("{section}.min_points"), params.min_points, 1, 1_000_000_000)?;
        Ok(Self { params })
    }

    /// The converged, de-duplicated centres with their strengths (points within the radius),
    /// strongest first.
    pub fn centres(&self, points: &[[f32; 3]], radius_m: f32) -> Vec<([f32; 3], usize)> {
        if points.is_empty() {
            return Vec::new();
        }
        let Ok(tree) = ImmutableKdTree::<f32, 3>::new_from_slice(points) else { return Vec::new() };
        let r2 = radius_m * radius_m;
        // Bin seeding, in a deterministic order (BTreeMap over cells).
        let bin = radius_m * self.params.bin_size_factor as f32;
        let mut bins: BTreeMap<[i64; 3], u64> = BTreeMap::new();
        for p in points {
            *bins.entry(p.map(|v| (v / bin).round() as i64)).or_insert(0) += 1;
        }
        let mut seeds: Vec<[f32; 3]> = bins
            .iter()
            .filter(|(_, n)| **n >= self.params.min_bin_freq)
            .map(|(c, _)| c.map(|v| v as f32 * bin))
            .collect();
        if seeds.is_empty() {
            // As scikit-learn: with no bin frequent enough, every point seeds.
            seeds = points.to_vec();
        }
        let stop = 1e-3 * radius_m;
        let max_iter = self.params.max_iterations;
        let mut converged: Vec<([f32; 3], usize)> = seeds
            .par_iter()
            .filter_map(|&seed| {
                let mut c = seed;
                let mut n = 0usize;
                for _ in 0..max_iter {
                    let nb = tree.query(&c).within::<SquaredEuclidean<f32>>(r2).unsorted().execute();
                    if nb.is_empty() {
                        break;
                    }
                    let mut sum = [0f64; 3];
                    for q in &nb {
                        let p = points[q.item as usize];
                        for k in 0..3 {
                            sum[k] += p[k] as f64;
                        }
                    }
                    n = nb.len();
                    let next = sum.map(|v| (v / n as f64) as f32);
                    let moved = ((next[0] - c[0]).powi(2) + (next[1] - c[1]).powi(2) + (next[2] - c[2]).powi(2)).sqrt();
                    c = next;
                    if moved < stop {
                        break;
                    }
                }
                (n > 0).then_some((c, n))
            })
            .collect();
        // Strongest first; ties broken by position, descending, as scikit-learn sorts its
        // (intensity, centre) pairs: the order never depends on threads, and the result matches.
        converged.sort_by(|a, b| b.1.cmp(&a.1).then(b.0.partial_cmp(&a.0).unwrap_or(std::cmp::Ordering::Equal)));
        let mut kept: Vec<([f32; 3], usize)> = Vec::new();
        for (c, n) in converged {
            let near = kept.iter().any(|(k, _)| (0..3).map(|i| (k[i] - c[i]).powi(2)).sum::<f32>() < r2);
            if !near {
                kept.push((c, n));
            }
        }
        kept
    }
}

impl Clusterer for MeanShift {
    fn name(&self) -> &str {
        "mean_shift"
    }

    fn cluster(
        &self,
        cloud: &PointCloud,
        radius_m: f32,
        _ctx: &Context,
    ) -> Result<Vec<Option<ClusterId>>, PluginError> {
        if !(radius_m > 0.0 && radius_m.is_finite()) {
            return Err(PluginError::bad_input(self.name(), format!("radius must be > 0 metres, got {radius_m}")));
        }
        PluginError::check_finite_cloud(self.name(), cloud)?;
        let pts = &cloud.positions_m;
        let centres = self.centres(pts, radius_m);
        if centres.is_empty() {
            return Ok(vec![None; pts.len()]);
        }
        let cpos: Vec<[f32; 3]> = centres.iter().map(|c| c.0).collect();
        let ctree = ImmutableKdTree::<f32, 3>::new_from_slice(&cpos)
            .map_err(|e| PluginError::bad_input(self.name(), format!("cannot index the centres: {e:?}")))?;
        let nearest: Vec<usize> = pts
            .par_iter()
            .map(|p| ctree.query(p).nearest_one::<SquaredEuclidean<f32>>().execute().item as usize)
            .collect();
        let mut size = vec![0u64; cpos.len()];
        for &c in &nearest {
            size[c] += 1;
        }
        // Ids 0..k in order of strength, skipping clusters that are too small.
        let mut id = vec![None; cpos.len()];
        let mut next = 0u32;
        for (c, s) in size.iter().enumerate() {
            if *s >= self.params.min_points {
                id[c] = Some(next);
                next += 1;
            }
        }
        Ok(nearest.into_iter().map(|c| id[c]).collect())
    }
}

/// Register `mean_shift`.
pub fn register(registry: &mut Registry) {
    registry.clusterers.register(
        "mean_shift",
        factory(|s, p: MeanShiftParams| Ok(Box::new(MeanShift::new(s, p)?) as Box<dyn Clusterer>)),
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passes_the_clusterer_conformance_suite() {
        let mut r = Registry::default();
        register(&mut r);
        countertop_traits::conformance::clusterer(
            &r,
            "mean_shift",
            &[
                ("min_bin_freq = 0", "min_bin_freq"),
                ("bin_size_factor = -1.0", "bin_size_factor"),
                ("radius = 1", "radius"),
            ],
        );
    }

    /// Three blobs (5 cm spheres of 400 points on a 4 mm lattice jittered) 30 cm apart.
    fn blobs() -> (PointCloud, Vec<usize>) {
        let mut pts = Vec::new();
        let mut truth = Vec::new();
        let centres = [[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, 0.35, 0.1]];
        let mut h: u64 = 7;
        let mut rnd = || {
            h = h.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((h >> 33) as f32 / (1u64 << 31) as f32) - 0.5
        };
        for (b, c) in centres.iter().enumerate() {
            while truth.iter().filter(|&&t| t == b).count() < 400 {
                let p = [rnd() * 0.1, rnd() * 0.1, rnd() * 0.1];
                if p.iter().map(|v| v * v).sum::<f32>() <= 0.05 * 0.05 {
                    pts.push([c[0] + p[0], c[1] + p[1], c[2] + p[2]]);
                    truth.push(b);
                }
            }
        }
        (PointCloud::from_positions(pts), truth)
    }

    #[test]
    fn every_blob_is_its_own_cluster() {
        let (cloud, truth) = blobs();
        let ms = MeanShift::new("clusterer", MeanShiftParams::default()).unwrap();
        let labels = ms.cluster(&cloud, 0.08, &Context::new(0)).unwrap();
        assert_eq!(labels.len(), cloud.len());
        let mut map = std::collections::BTreeMap::new();
        for (l, t) in labels.iter().zip(&truth) {
            let l = l.expect("every blob point is clustered");
            let prev = map.entry(*t).or_insert(l);
            assert_eq!(*prev, l, "blob {t} split");
        }
        let distinct: std::collections::BTreeSet<_> = map.values().collect();
        assert_eq!(distinct.len(), 3, "blobs merged: {map:?}");
    }

    #[test]
    fn conformance_empty_one_point_invalid_deterministic() {
        let ms = MeanShift::new("clusterer", MeanShiftParams { min_points: 1, ..Default::default() }).unwrap();
        let ctx = Context::new(0);
        assert!(ms.cluster(&PointCloud::default(), 0.1, &ctx).unwrap().is_empty());
        assert_eq!(ms.cluster(&PointCloud::from_positions(vec![[1.0, 2.0, 3.0]]), 0.1, &ctx).unwrap(), vec![Some(0)]);
        assert!(ms.cluster(&PointCloud::from_positions(vec![[0.0; 3]]), -1.0, &ctx).is_err());
        let e =
            MeanShift::new("clusterer", MeanShiftParams { bin_size_factor: 0.0, ..Default::default() }).unwrap_err();
        assert_eq!(e.field(), "clusterer.bin_size_factor");
        let (cloud, _) = blobs();
        let a = ms.cluster(&cloud, 0.08, &ctx).unwrap();
        let b = ms.cluster(&cloud, 0.08, &ctx).unwrap();
        assert_eq!(a, b);
    }
}
