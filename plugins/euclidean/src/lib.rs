//! `kind = "euclidean"`: Euclidean clustering. Two points are in one cluster when a chain of
//! points links them with steps no longer than the radius (DBSCAN with `min_points = 1`);
//! clusters smaller than `min_points` are noise. Neighbour queries use a kiddo KD-tree.

use countertop_core::PointCloud;
use countertop_traits::{ClusterId, Clusterer, ConfigError, Context, PluginError, Registry, check, factory};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use serde::{Deserialize, Serialize};

/// Parameters of `kind = "euclidean"`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EuclideanParams {
    /// Clusters with fewer points are labelled noise (>= 1).
    #[serde(default = "d_min_points")]
    pub min_points: u64,
}

fn d_min_points() -> u64 {
    10
}

/// Euclidean clustering.
#[derive(Debug, Clone)]
pub struct Euclidean {
    params: EuclideanParams,
}

impl Euclidean {
    /// Check parameters and build.
    pub fn new(section: &str, params: EuclideanParams) -> Result<Self, ConfigError> {
        check::count(&format!("{section}.min_points"), params.min_points, 1, 1_000_000_000)?;
        Ok(Self { params })
    }
}

impl Clusterer for Euclidean {
    fn name(&self) -> &str {
        "euclidean"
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
        if pts.is_empty() {
            return Ok(Vec::new());
        }
        let tree = ImmutableKdTree::<f32, 3>::new_from_slice(pts)
            .map_err(|e| PluginError::bad_input(self.name(), format!("cannot index the cloud: {e:?}")))?;
        let r2 = radius_m * radius_m;
        let mut comp: Vec<u32> = vec![u32::MAX; pts.len()];
        let mut n_comp = 0u32;
        let mut stack = Vec::new();
        for start in 0..pts.len() {
            if comp[start] != u32::MAX {
                continue;
            }
            comp[start] = n_comp;
            stack.push(start);
            while let Some(i) = stack.pop() {
                for nb in tree.query(&pts[i]).within::<SquaredEuclidean<f32>>(r2).unsorted().execute() {
                    let j = nb.item as usize;
                    if comp[j] == u32::MAX {
                        comp[j] = n_comp;
                        stack.push(j);
                    }
                }
            }
            n_comp += 1;
        }
        // Sizes, then relabel big-enough components 0..k in order of first appearance.
        let mut size = vec![0u64; n_comp as usize];
        for &c in &comp {
            size[c as usize] += 1;
        }
        let mut relabel = vec![None; n_comp as usize];
        let mut next = 0;
        Ok(comp
            .iter()
            .map(|&c| {
                if size[c as usize] < self.params.min_points {
                    return None;
                }
                Some(*relabel[c as usize].get_or_insert_with(|| {
                    next += 1;
                    next - 1
                }))
            })
            .collect())
    }
}

/// Register this crate's clusterers.
pub fn register(registry: &mut Registry) {
    registry.clusterers.register(
        "euclidean",
        factory(|s, p: EuclideanParams| Ok(Box::new(Euclidean::new(s, p)?) as Box<dyn Clusterer>)),
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passes_the_clusterer_conformance_suite() {
        let mut r = Registry::default();
        register(&mut r);
        countertop_traits::conformance::clusterer(&r, "euclidean", &[("min_points = 0", "min_points")]);
    }

    #[test]
    fn two_blobs_and_noise() {
        let mut pts = Vec::new();
        for i in 0..20 {
            pts.push([i as f32 * 0.01, 0.0, 0.0]);
            pts.push([1.0 + i as f32 * 0.01, 0.0, 0.0]);
        }
        pts.push([5.0, 5.0, 5.0]);
        let c = Euclidean::new("clusterer", EuclideanParams { min_points: 5 }).unwrap();
        let labels = c.cluster(&PointCloud::from_positions(pts), 0.015, &Context::new(0)).unwrap();
        assert_eq!(labels.len(), 41);
        assert_eq!(labels[0], Some(0));
        assert_eq!(labels[1], Some(1));
        assert!(labels[..40].iter().all(Option::is_some));
        assert_eq!(labels[40], None);
        assert!(labels.iter().step_by(2).take(20).all(|l| *l == Some(0)));
    }

    #[test]
    fn conformance_empty_one_point_invalid() {
        let c = Euclidean::new("clusterer", EuclideanParams { min_points: 1 }).unwrap();
        let ctx = Context::new(0);
        assert!(c.cluster(&PointCloud::default(), 0.1, &ctx).unwrap().is_empty());
        assert_eq!(c.cluster(&PointCloud::from_positions(vec![[0.0; 3]]), 0.1, &ctx).unwrap(), vec![Some(0)]);
        assert!(c.cluster(&PointCloud::from_positions(vec![[0.0; 3]]), 0.0, &ctx).is_err());
        assert_eq!(
            Euclidean::new("clusterer", EuclideanParams { min_points: 0 }).unwrap_err().field(),
            "clusterer.min_points"
        );
    }
}
