//! `kind = "ransac"`: sequential RANSAC plane detection, the baseline to the 3D Hough
//! transform. Each round samples `iterations` point triples, keeps the plane with the most
//! inliers within `distance_threshold_m`, refits it by least squares (PCA) to its inliers,
//! removes them, and repeats until `max_planes`, or the best plane has fewer than
//! `min_inliers` points.

use countertop_core::PointCloud;
use countertop_traits::{ConfigError, Context, LogItem, Plane, PlaneDetector, PluginError, Registry, check, factory};
use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Parameters of `kind = "ransac"`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RansacParams {
    /// A point within this distance of a plane is an inlier (metres, > 0).
    #[serde(default = "d_threshold")]
    pub distance_threshold_m: f64,
    /// Triples sampled per plane (>= 1).
    #[serde(default = "d_iterations")]
    pub iterations: u64,
    /// Planes with fewer inliers are not reported; detection stops there (>= 3).
    #[serde(default = "d_min_inliers")]
    pub min_inliers: u64,
    /// At most this many planes (>= 1).
    #[serde(default = "d_max_planes")]
    pub max_planes: u64,
}

fn d_threshold() -> f64 {
    0.01
}
fn d_iterations() -> u64 {
    300
}
fn d_min_inliers() -> u64 {
    500
}
fn d_max_planes() -> u64 {
    12
}

impl Default for RansacParams {
    fn default() -> Self {
        Self {
            distance_threshold_m: d_threshold(),
            iterations: d_iterations(),
            min_inliers: d_min_inliers(),
            max_planes: d_max_planes(),
        }
    }
}

/// Sequential RANSAC.
#[derive(Debug, Clone)]
pub struct Ransac {
    params: RansacParams,
}

impl Ransac {
    /// Check parameters and build.
    pub fn new(section: &str, params: RansacParams) -> Result<Self, ConfigError> {
        check::length_m(&format!("{section}.distance_threshold_m"), params.distance_threshold_m, 1e-5, 10.0)?;
        check::count(&format!("{section}.iterations"), params.iterations, 1, 1_000_000_000)?;
        check::count(&format!("{section}.min_inliers"), params.min_inliers, 3, 1_000_000_000)?;
        check::count(&format!("{section}.max_planes"), params.max_planes, 1, 100_000)?;
        Ok(Self { params })
    }
}

/// Least-squares plane through points: (unit normal, distance) with `n . p = d`.
pub fn fit_plane(points: impl Iterator<Item = [f32; 3]>) -> Option<([f32; 3], f32)> {
    let pts: Vec<Vector3<f64>> = points.map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect();
    if pts.len() < 3 {
        return None;
    }
    let mean = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
    let mut cov = Matrix3::zeros();
    for p in &pts {
        let d = p - mean;
        cov += d * d.transpose();
    }
    let eig = SymmetricEigen::new(cov);
    let (k, _) = eig.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    let n = eig.eigenvectors.column(k).normalize();
    let mut n = [n.x, n.y, n.z];
    let mut d = n[0] * mean.x + n[1] * mean.y + n[2] * mean.z;
    if d < 0.0 {
        n = n.map(|v| -v);
        d = -d;
    }
    Some((n.map(|v| v as f32), d as f32))
}

fn plane_through(a: [f32; 3], b: [f32; 3], c: [f32; 3]) -> Option<([f32; 3], f32)> {
    let u = Vector3::new(b[0] - a[0], b[1] - a[1], b[2] - a[2]);
    let v = Vector3::new(c[0] - a[0], c[1] - a[1], c[2] - a[2]);
    let n = u.cross(&v);
    let len = n.norm();
    if len < 1e-9 {
        return None;
    }
    let n = n / len;
    Some(([n.x, n.y, n.z], n.x * a[0] + n.y * a[1] + n.z * a[2]))
}

impl PlaneDetector for Ransac {
    fn name(&self) -> &str {
        "ransac"
    }

    fn detect(&self, cloud: &PointCloud, ctx: &Context) -> Result<Vec<Plane>, PluginError> {
        PluginError::check_finite_cloud(self.name(), cloud)?;
        let p = &self.params;
        let thr = p.distance_threshold_m as f32;
        let pts = &cloud.positions_m;
        let mut rng = ChaCha8Rng::seed_from_u64(ctx.seed);
        let mut remaining: Vec<u32> = (0..pts.len() as u32).collect();
        let mut planes = Vec::new();
        let dist = |n: [f32; 3], d: f32, q: [f32; 3]| (n[0] * q[0] + n[1] * q[1] + n[2] * q[2] - d).abs();
        while (planes.len() as u64) < p.max_planes && remaining.len() as u64 >= p.min_inliers {
            let mut best: Option<([f32; 3], f32, usize)> = None;
            for _ in 0..p.iterations {
                let pick = |rng: &mut ChaCha8Rng| pts[remaining[rng.random_range(0..remaining.len())] as usize];
                let Some((n, d)) = plane_through(pick(&mut rng), pick(&mut rng), pick(&mut rng)) else { continue };
                let count = remaining.iter().filter(|&&i| dist(n, d, pts[i as usize]) <= thr).count();
                if best.is_none_or(|b| count > b.2) {
                    best = Some((n, d, count));
                }
            }
            let Some((n, d, count)) = best else { break };
            if (count as u64) < p.min_inliers {
                break;
            }
            let inliers: Vec<u32> = remaining.iter().copied().filter(|&i| dist(n, d, pts[i as usize]) <= thr).collect();
            let (n, d) = fit_plane(inliers.iter().map(|&i| pts[i as usize])).unwrap_or((n, d));
            let inliers: Vec<u32> = remaining.iter().copied().filter(|&i| dist(n, d, pts[i as usize]) <= thr).collect();
            if (inliers.len() as u64) < p.min_inliers {
                break;
            }
            let mut is_in = vec![false; pts.len()];
            for &i in &inliers {
                is_in[i as usize] = true;
            }
            remaining.retain(|&i| !is_in[i as usize]);
            planes.push(Plane { normal: n, distance_m: d, inliers });
        }
        planes.sort_by_key(|pl| std::cmp::Reverse(pl.inliers.len()));
        if ctx.recording() {
            ctx.log(LogItem::Planes { cloud, planes: &planes })?;
        }
        Ok(planes)
    }
}

/// Register this crate's plane detectors.
pub fn register(registry: &mut Registry) {
    registry
        .plane_detectors
        .register("ransac", factory(|s, p: RansacParams| Ok(Box::new(Ransac::new(s, p)?) as Box<dyn PlaneDetector>)));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passes_the_plane_detector_conformance_suite() {
        let mut r = Registry::default();
        register(&mut r);
        countertop_traits::conformance::plane_detector(
            &r,
            "ransac",
            &[("distance_threshold_m = 0.0", "distance_threshold_m"), ("min_inliers = 2", "min_inliers")],
        );
    }

    fn noisy_planes() -> PointCloud {
        // A floor z = 0 (40x40) and a wall y = 1 (30x20), on a 2.5 cm grid, with +-2 mm noise.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut pts = Vec::new();
        for i in 0..40 {
            for j in 0..40 {
                pts.push([i as f32 * 0.025, j as f32 * 0.025, rng.random_range(-0.002..0.002)]);
            }
        }
        for i in 0..30 {
            for k in 1..21 {
                pts.push([i as f32 * 0.025, 1.0 + rng.random_range(-0.002..0.002), k as f32 * 0.025]);
            }
        }
        PointCloud::from_positions(pts)
    }

    #[test]
    fn finds_floor_and_wall_within_tolerance() {
        let det = Ransac::new("planes", RansacParams { min_inliers: 100, ..Default::default() }).unwrap();
        let planes = det.detect(&noisy_planes(), &Context::new(3)).unwrap();
        assert!(planes.len() >= 2);
        let floor = &planes[0];
        assert!(floor.normal[2].abs() > 0.999 && floor.distance_m.abs() < 0.002, "{floor:?}");
        assert!(floor.inliers.len() >= 1590, "{}", floor.inliers.len());
        let wall = &planes[1];
        assert!(wall.normal[1].abs() > 0.999 && (wall.distance_m - 1.0).abs() < 0.003);
    }

    #[test]
    fn conformance_empty_tiny_deterministic_and_invalid() {
        let det = Ransac::new("planes", RansacParams::default()).unwrap();
        assert!(det.detect(&PointCloud::default(), &Context::new(0)).unwrap().is_empty());
        assert!(det.detect(&PointCloud::from_positions(vec![[0.0; 3]]), &Context::new(0)).unwrap().is_empty());
        let c = noisy_planes();
        let p = RansacParams { min_inliers: 100, ..Default::default() };
        let det = Ransac::new("planes", p).unwrap();
        assert_eq!(det.detect(&c, &Context::new(9)).unwrap(), det.detect(&c, &Context::new(9)).unwrap());
        let bad = RansacParams { distance_threshold_m: -1.0, ..Default::default() };
        let e = Ransac::new("planes", bad).unwrap_err();
        assert_eq!(e.field(), "planes.distance_threshold_m");
    }
}
