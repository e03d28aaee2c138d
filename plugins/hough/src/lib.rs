//! `kind = "hough"`: the randomized 3D Hough transform with the ball accumulator, after
//! Borrmann et al. (2011) and 3DTK's `planes` tool, which the paper used.
//!
//! Planes are in Hesse normal form `n . p = rho`, `rho >= 0`,
//! `n = (cos(theta) sin(phi), sin(theta) sin(phi), cos(phi))`. The accumulator is a ball:
//! `phi` is binned uniformly over `[0, pi]` and each `phi` ring gets a number of `theta` cells
//! proportional to its circumference, so cells have similar area; `rho` is binned by
//! `rho_step_m`.
//!
//! Loop: draw three points whose pairwise distances lie in `[min_dist_m, max_dist_m]` (the
//! second and third from the first's cell of a grid of `max_dist_m`) and vote once for their
//! plane. When a cell reaches `accumulator_max` votes, its plane is refitted by PCA to the
//! points within `max_point_plane_dist_m`, the largest connected component of those inliers on
//! a grid of `component_cell_m` in the plane is kept, and if it has at least `min_plane_size`
//! points it is a plane: its points are removed and the accumulator reset. Otherwise the
//! candidate is trash. Stop when fewer than `stop_fraction` of the points remain, after
//! `max_planes` planes, after `trash_max` consecutive trash candidates, or after
//! `max_samples` draws.
//!
//! Two departures from 3DTK for real, fused clouds: the votes are cast about an origin near the
//! cloud (a world origin far from the cloud turns small normal errors into large distance
//! errors; see `voting_origin`), and when no cell fills within a plane's share of the draws
//! (`max_samples / max_planes` votes) the best-voted cell is the candidate.
//!
//! 3DTK's defaults are in centimetres (rho step 5, MaxPointPlaneDist 10, MinDist 50, MaxDist
//! 500 for building-scale scans); ours are scaled to kitchen clouds fused at 1 cm.

use countertop_core::PointCloud;
use countertop_plugin_ransac::fit_plane;
use countertop_traits::{ConfigError, Context, LogItem, Plane, PlaneDetector, PluginError, Registry, check, factory};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::f64::consts::PI;

/// Parameters of `kind = "hough"`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoughParams {
    /// Accumulator bin of the plane's distance from the origin, metres (> 0).
    #[serde(default = "d_rho_step")]
    pub rho_step_m: f64,
    /// Largest distance from the origin a plane may have, metres (> 0).
    #[serde(default = "d_rho_max")]
    pub rho_max_m: f64,
    /// Rings of the ball accumulator over phi in [0, pi] (>= 4).
    #[serde(default = "d_phi")]
    pub phi_num: u64,
    /// Theta cells of the equator ring (>= 4); other rings get fewer, by circumference.
    #[serde(default = "d_theta")]
    pub theta_num: u64,
    /// Votes that make a cell a candidate plane (>= 1).
    #[serde(default = "d_acc")]
    pub accumulator_max: u64,
    /// A point this close to a plane is its inlier, metres (> 0).
    #[serde(default = "d_dist")]
    pub max_point_plane_dist_m: f64,
    /// Grid cell for the connected component of the inliers, metres (> 0).
    #[serde(default = "d_cell")]
    pub component_cell_m: f64,
    /// A plane needs at least this many points (>= 3).
    #[serde(default = "d_min_size")]
    pub min_plane_size: u64,
    /// Sampled points must be at least this far apart, metres (>= 0).
    #[serde(default = "d_min_dist")]
    pub min_dist_m: f64,
    /// ... and at most this far, metres (> min_dist_m).
    #[serde(default = "d_max_dist")]
    pub max_dist_m: f64,
    /// At most this many planes (>= 1).
    #[serde(default = "d_max_planes")]
    pub max_planes: u64,
    /// Stop after this many rejected candidates in a row (>= 1).
    #[serde(default = "d_trash")]
    pub trash_max: u64,
    /// Stop when this fraction of the points is left (`[0, 1]`; 3DTK uses 0.2).
    #[serde(default = "d_stop")]
    pub stop_fraction: f64,
    /// Stop after this many triples in all (>= 1).
    #[serde(default = "d_samples")]
    pub max_samples: u64,
    /// Beyond 3DTK: after a candidate's least-squares refit, this many planes through three
    /// of the points near it are tried, and the one with the most points within
    /// `max_point_plane_dist_m` is kept when it has more than the refit (0 = off). On noisy
    /// depth (a Kinect's steps are centimetres at 3 m and more) the least-squares plane of a
    /// wall's points is not the one that most of them are close to.
    #[serde(default)]
    pub consensus_iterations: u64,
    /// Beyond 3DTK: a plane keeps all its inliers, not only their largest connected
    /// component on the `component_cell_m` grid (as Open3D's `segment_plane` does). On a far,
    /// noisy wall the inliers within a centimetre are stripes that the grid does not connect.
    #[serde(default)]
    pub every_component: bool,
    /// Beyond 3DTK: after the last plane is found, the planes are polished for coverage
    /// (0 = off; otherwise the planes through three points tried per search). First they are
    /// taken again largest first, as Open3D's `segment_plane` takes them, among the
    /// detector's own planes and the best of this many planes through three of the points
    /// left (with least-squares refits and one step of look-ahead; three times over); then
    /// each plane in turn is moved to the best such plane of the points no other plane holds
    /// (up to three rounds). A change is kept only when the planes hold more points in all
    /// and a plane never takes another's, so the number of planes stays and the share of the
    /// cloud they cover can only grow. A polished plane keeps all its inliers, whatever
    /// `every_component` says. Why: the accumulator's planes come in the order their
    /// cells fill, not by size, and on real depth an early plane fitted across two noisy
    /// surfaces keeps later ones from points they would hold. The polished planes are slabs
    /// wherever most points lie, objects' faces included (the book's real-data page).
    #[serde(default)]
    pub polish_iterations: u64,
}

fn d_rho_step() -> f64 {
    0.02
}
fn d_rho_max() -> f64 {
    15.0
}
fn d_phi() -> u64 {
    176
}
fn d_theta() -> u64 {
    360
}
fn d_acc() -> u64 {
    50
}
fn d_dist() -> f64 {
    0.012
}
fn d_cell() -> f64 {
    0.03
}
fn d_min_size() -> u64 {
    500
}
fn d_min_dist() -> f64 {
    0.03
}
fn d_max_dist() -> f64 {
    0.3
}
fn d_max_planes() -> u64 {
    20
}
fn d_trash() -> u64 {
    20
}
fn d_stop() -> f64 {
    // 3DTK stops at 0.2; in a kitchen the objects are a few percent of the cloud, and the
    // shelves and appliance tops that hold them are small planes found late.
    0.05
}
fn d_samples() -> u64 {
    400_000
}

impl Default for HoughParams {
    fn default() -> Self {
        Self {
            rho_step_m: d_rho_step(),
            rho_max_m: d_rho_max(),
            phi_num: d_phi(),
            theta_num: d_theta(),
            accumulator_max: d_acc(),
            max_point_plane_dist_m: d_dist(),
            component_cell_m: d_cell(),
            min_plane_size: d_min_size(),
            min_dist_m: d_min_dist(),
            max_dist_m: d_max_dist(),
            max_planes: d_max_planes(),
            trash_max: d_trash(),
            stop_fraction: d_stop(),
            max_samples: d_samples(),
            consensus_iterations: 0,
            every_component: false,
            polish_iterations: 0,
        }
    }
}

/// The randomized Hough transform.
#[derive(Debug, Clone)]
pub struct Hough {
    params: HoughParams,
    /// Theta cells per phi ring.
    ring_cells: Vec<u32>,
}

impl Hough {
    /// Check parameters and build.
    pub fn new(section: &str, p: HoughParams) -> Result<Self, ConfigError> {
        let f = |k: &str| format!("{section}.{k}");
        check::length_m(&f("rho_step_m"), p.rho_step_m, 1e-4, 10.0)?;
        check::length_m(&f("rho_max_m"), p.rho_max_m, 0.01, 10_000.0)?;
        // The accumulator's cells are indexed by u32 (rho) and held per ring (phi).
        check::count(&f("phi_num"), p.phi_num, 4, 100_000)?;
        check::count(&f("theta_num"), p.theta_num, 4, 100_000)?;
        if p.rho_max_m / p.rho_step_m > 1e8 {
            return Err(ConfigError::Invalid {
                field: f("rho_step_m"),
                value: p.rho_step_m.to_string(),
                expected: format!(
                    "at most 1e8 distance bins up to rho_max_m = {} (a step of at least {} m)",
                    p.rho_max_m,
                    p.rho_max_m / 1e8
                ),
            });
        }
        check::count(&f("accumulator_max"), p.accumulator_max, 1, u64::from(u32::MAX))?;
        check::length_m(&f("max_point_plane_dist_m"), p.max_point_plane_dist_m, 1e-5, 10.0)?;
        check::length_m(&f("component_cell_m"), p.component_cell_m, 1e-4, 10.0)?;
        check::count(&f("min_plane_size"), p.min_plane_size, 3, 1_000_000_000)?;
        check::in_range(&f("min_dist_m"), p.min_dist_m, 0.0, 1000.0)?;
        if p.max_dist_m <= p.min_dist_m {
            return Err(ConfigError::Invalid {
                field: f("max_dist_m"),
                value: p.max_dist_m.to_string(),
                expected: format!("a distance greater than min_dist_m = {}", p.min_dist_m),
            });
        }
        check::count(&f("max_planes"), p.max_planes, 1, 100_000)?;
        check::count(&f("trash_max"), p.trash_max, 1, 1_000_000_000)?;
        check::in_range(&f("stop_fraction"), p.stop_fraction, 0.0, 1.0)?;
        check::count(&f("max_samples"), p.max_samples, 1, 100_000_000_000)?;
        check::in_range(&f("consensus_iterations"), p.consensus_iterations as f64, 0.0, 1e6)?;
        check::in_range(&f("polish_iterations"), p.polish_iterations as f64, 0.0, 1e6)?;
        let ring_cells = (0..p.phi_num)
            .map(|i| {
                let phi = (i as f64 + 0.5) * PI / p.phi_num as f64;
                ((p.theta_num as f64 * phi.sin()).round() as u32).max(1)
            })
            .collect();
        Ok(Self { params: p, ring_cells })
    }

    /// The accumulator cell of a plane `(n, rho)`, `rho >= 0`.
    fn cell(&self, n: [f64; 3], rho: f64) -> Option<(u32, u32, u32)> {
        let p = &self.params;
        if rho > p.rho_max_m {
            return None;
        }
        let phi = n[2].clamp(-1.0, 1.0).acos();
        let theta = n[1].atan2(n[0]).rem_euclid(2.0 * PI);
        let pi_ = ((phi / PI * p.phi_num as f64) as u32).min(p.phi_num as u32 - 1);
        let cells = self.ring_cells[pi_ as usize];
        let ti = ((theta / (2.0 * PI) * cells as f64) as u32).min(cells - 1);
        Some(((rho / p.rho_step_m) as u32, pi_, ti))
    }
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f64; 3] {
    [(a[0] - b[0]) as f64, (a[1] - b[1]) as f64, (a[2] - b[2]) as f64]
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// The largest 8-connected component of the inliers on a grid of `cell` in the plane.
fn largest_component(points: &[[f32; 3]], inliers: &[u32], normal: [f32; 3], cell: f64) -> Vec<u32> {
    // An orthonormal basis (u, v) of the plane.
    let n = [normal[0] as f64, normal[1] as f64, normal[2] as f64];
    let a = if n[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
    let u = [n[1] * a[2] - n[2] * a[1], n[2] * a[0] - n[0] * a[2], n[0] * a[1] - n[1] * a[0]];
    let un = norm(u);
    let u = u.map(|x| x / un);
    let v = [n[1] * u[2] - n[2] * u[1], n[2] * u[0] - n[0] * u[2], n[0] * u[1] - n[1] * u[0]];
    let key = |p: [f32; 3]| {
        let (x, y) = (p[0] as f64, p[1] as f64);
        let z = p[2] as f64;
        (
            ((x * u[0] + y * u[1] + z * u[2]) / cell).floor() as i64,
            ((x * v[0] + y * v[1] + z * v[2]) / cell).floor() as i64,
        )
    };
    let mut cells: HashMap<(i64, i64), Vec<u32>> = HashMap::new();
    for &i in inliers {
        cells.entry(key(points[i as usize])).or_default().push(i);
    }
    let mut seen: HashMap<(i64, i64), bool> = cells.keys().map(|k| (*k, false)).collect();
    let mut best: Vec<u32> = Vec::new();
    let mut keys: Vec<(i64, i64)> = cells.keys().copied().collect();
    keys.sort_unstable();
    for start in keys {
        if seen[&start] {
            continue;
        }
        let mut comp = Vec::new();
        let mut stack = vec![start];
        seen.insert(start, true);
        while let Some(c) = stack.pop() {
            comp.extend_from_slice(&cells[&c]);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    let nb = (c.0 + dx, c.1 + dy);
                    if let Some(s) = seen.get_mut(&nb)
                        && !*s
                    {
                        *s = true;
                        stack.push(nb);
                    }
                }
            }
        }
        if comp.len() > best.len() {
            best = comp;
        }
    }
    best.sort_unstable();
    best
}

impl PlaneDetector for Hough {
    fn name(&self) -> &str {
        "hough"
    }

    fn detect(&self, cloud: &PointCloud, ctx: &Context) -> Result<Vec<Plane>, PluginError> {
        PluginError::check_finite_cloud(self.name(), cloud)?;
        let p = &self.params;
        if (cloud.positions_m.len() as u64) < p.min_plane_size.max(3) {
            return Ok(Vec::new());
        }
        // The votes are cast about an origin near the cloud. A plane's distance from the origin
        // moves by |p| sin(e) for a normal off by e, so in a world frame whose origin is far
        // from the cloud (a robot's base 1.5 m from the shelf it looks into, a dataset's
        // arbitrary origin) a fused surface's votes spread over many distance cells and no
        // cell fills. The origin must not sit on the cloud's planes either (a plane through it
        // splits its votes between n and -n): 3DTK's scans are centred on their scanner, a
        // single frame on its camera. See `voting_origin`.
        let centre = voting_origin(&cloud.positions_m);
        let centred: Vec<[f32; 3]> =
            cloud.positions_m.iter().map(|q| [q[0] - centre[0], q[1] - centre[1], q[2] - centre[2]]).collect();
        let pts = &centred;
        // Neighbours for the second and third point come from a grid of cell `max_dist_m`: the
        // first point's cell. (A KD-tree radius query returns thousands of points per draw on
        // a dense cloud; a cell lookup is constant time, and the distance test follows.)
        let cell_m = p.max_dist_m as f32;
        let key = |q: [f32; 3]| q.map(|v| (v / cell_m).floor() as i32);
        let mut grid: HashMap<[i32; 3], Vec<u32>> = HashMap::new();
        for (i, q) in pts.iter().enumerate() {
            grid.entry(key(*q)).or_default().push(i as u32);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(ctx.seed);
        let mut alive = vec![true; pts.len()];
        let mut remaining: Vec<u32> = (0..pts.len() as u32).collect();
        let stop_at = (p.stop_fraction * pts.len() as f64) as usize;
        let mut acc: HashMap<(u32, u32, u32), u32> = HashMap::new();
        let mut planes = Vec::new();
        let (mut trash, mut samples) = (0u64, 0u64);
        let (dmin, dmax) = (p.min_dist_m, p.max_dist_m);
        // Each plane's share of the votes, after which the best-voted cell is taken.
        let patience = (p.max_samples / p.max_planes.max(1)).max(1);
        let min_votes = (p.accumulator_max / 5).max(3);
        let mut since_reset = 0u64;
        let thr = p.max_point_plane_dist_m;
        while remaining.len() > stop_at.max(2)
            && (planes.len() as u64) < p.max_planes
            && trash < p.trash_max
            && samples < p.max_samples
        {
            samples += 1;
            let i1 = remaining[rng.random_range(0..remaining.len())] as usize;
            let nb = &grid[&key(pts[i1])];
            if nb.len() < 3 {
                continue;
            }
            let i2 = nb[rng.random_range(0..nb.len())] as usize;
            let i3 = nb[rng.random_range(0..nb.len())] as usize;
            if !alive[i2] || !alive[i3] || i2 == i1 || i3 == i1 || i2 == i3 {
                continue;
            }
            let (a, b, c) = (pts[i1], pts[i2], pts[i3]);
            let (ab, ac, bc) = (sub(b, a), sub(c, a), sub(c, b));
            if [norm(ab), norm(ac), norm(bc)].iter().any(|&d| d < dmin || d > dmax) {
                continue;
            }
            let n = [ab[1] * ac[2] - ab[2] * ac[1], ab[2] * ac[0] - ab[0] * ac[2], ab[0] * ac[1] - ab[1] * ac[0]];
            let len = norm(n);
            if len < 1e-12 {
                continue;
            }
            let mut n = n.map(|x| x / len);
            let mut rho = n[0] * a[0] as f64 + n[1] * a[1] as f64 + n[2] * a[2] as f64;
            if rho < 0.0 {
                n = n.map(|x| -x);
                rho = -rho;
            }
            let Some(cell) = self.cell(n, rho) else { continue };
            let votes = acc.entry(cell).or_insert(0);
            *votes += 1;
            since_reset += 1;
            let cell = if (*votes as u64) >= p.accumulator_max {
                cell
            } else if since_reset >= patience {
                // No cell filled within this plane's share of the votes: on a noisy cloud (a
                // fused real scan, a surface a centimetre thick) one plane's votes spread over
                // many cells and none may reach the threshold before the draws run out. The
                // best-voted cell is the candidate then, checked like any other.
                match acc.iter().max_by_key(|(c, v)| (**v, std::cmp::Reverse(**c))) {
                    Some((c, v)) if (*v as u64) >= min_votes => *c,
                    _ => {
                        since_reset = 0;
                        acc.clear();
                        trash += 1;
                        continue;
                    }
                }
            } else {
                continue;
            };
            since_reset = 0;
            // A candidate: the cell's plane (its centre), refitted to its inliers.
            acc.clear();
            let phi = (cell.1 as f64 + 0.5) * PI / p.phi_num as f64;
            let theta = (cell.2 as f64 + 0.5) * 2.0 * PI / self.ring_cells[cell.1 as usize] as f64;
            let nc = [theta.cos() * phi.sin(), theta.sin() * phi.sin(), phi.cos()];
            let rc = (cell.0 as f64 + 0.5) * p.rho_step_m;
            // The cell is coarse: gather with a margin of half a rho cell plus the offset a half
            // cell of angle (about 0.01 rad) makes at this distance from the origin, then refit.
            let margin = thr + 0.5 * p.rho_step_m + 0.02 * norm(sub(pts[i1], [0.0; 3]));
            let gathered: Vec<u32> =
                remaining.iter().copied().filter(|&i| near(pts[i as usize], nc, rc, margin)).collect();
            let refit = fit_plane(gathered.iter().map(|&i| pts[i as usize]));
            let Some((nf, df)) = refit else {
                trash += 1;
                continue;
            };
            let within = |n: [f64; 3], r: f64| -> Vec<u32> {
                remaining.iter().copied().filter(|&i| near(pts[i as usize], n, r, thr)).collect()
            };
            // A refit with too few inliers is tried at the cell's own plane before the candidate
            // is thrown away: on a Kinect's far depth, whose values are quantised into layers
            // centimetres apart, the points near a fronto-parallel cell span two layers and
            // their least-squares plane lies between them, within the threshold of none (seen
            // on PCL's five_people.pcd, where that cell won every vote and no plane was found).
            let mut inliers = within(nf.map(|x| x as f64), df as f64);
            if (inliers.len() as u64) < p.min_plane_size {
                let at_cell = within(nc, rc);
                if at_cell.len() > inliers.len() {
                    inliers = at_cell;
                }
            }
            // A second refit on the true inliers sharpens the plane (on one quantisation layer
            // it is that layer).
            if let Some((n2, d2)) = fit_plane(inliers.iter().map(|&i| pts[i as usize])) {
                let n2_64 = n2.map(|x| x as f64);
                inliers = within(n2_64, d2 as f64);
                let (n2, d2) = if p.consensus_iterations > 0 {
                    let band: Vec<u32> = remaining
                        .iter()
                        .copied()
                        .filter(|&i| near(pts[i as usize], n2_64, d2 as f64, 3.0 * thr))
                        .collect();
                    match best_consensus(pts, &band, thr, p.consensus_iterations, inliers.len(), &mut rng) {
                        Some((nb, db, members)) => {
                            inliers = members;
                            (nb.map(|x| x as f32), db as f32)
                        }
                        None => (n2, d2),
                    }
                } else {
                    (n2, d2)
                };
                let comp =
                    if p.every_component { inliers } else { largest_component(pts, &inliers, n2, p.component_cell_m) };
                if (comp.len() as u64) < p.min_plane_size {
                    trash += 1;
                    continue;
                }
                for &i in &comp {
                    alive[i as usize] = false;
                }
                remaining.retain(|&i| alive[i as usize]);
                let (n3, d3) = fit_plane(comp.iter().map(|&i| pts[i as usize])).unwrap_or((n2, d2));
                planes.push(Plane { normal: n3, distance_m: d3, inliers: comp });
                trash = 0;
            } else {
                trash += 1;
            }
        }
        if p.polish_iterations > 0 {
            polish(pts, &mut planes, thr, p.polish_iterations, &mut rng);
        }
        for pl in &mut planes {
            uncentre(pl, centre);
        }
        planes.sort_by_key(|pl| std::cmp::Reverse(pl.inliers.len()));
        if ctx.recording() {
            ctx.log(LogItem::Planes { cloud, planes: &planes })?;
        }
        Ok(planes)
    }
}

/// The origin the votes are cast about: the cloud's own origin (a camera, a scanner: off
/// every surface) where it lies within twice the radius of the cloud's bounding sphere
/// (centroid, largest distance from it; a camera sits at its frustum's apex, outside the
/// sphere), else the point at that distance from the centroid nearest to it; a point at that
/// distance in a fixed oblique direction where the origin is the centroid itself.
fn voting_origin(pts: &[[f32; 3]]) -> [f32; 3] {
    let mut sum = [0.0f64; 3];
    for q in pts {
        for k in 0..3 {
            sum[k] += q[k] as f64;
        }
    }
    let n = pts.len().max(1) as f64;
    let c = sum.map(|v| v / n);
    let radius =
        pts.iter().map(|q| norm([q[0] as f64 - c[0], q[1] as f64 - c[1], q[2] as f64 - c[2]])).fold(0.0f64, f64::max);
    let reach = 2.0 * radius;
    let away = norm(c);
    let at_centroid = away <= 1e-6 * radius.max(1e-9);
    if away <= reach && !at_centroid {
        return [0.0; 3];
    }
    // The unit direction from the centroid towards the origin (an oblique one, off the axes
    // that floors and walls are aligned with, where the two coincide).
    let dir = if at_centroid { [0.48, 0.6, 0.64] } else { c.map(|v| -v / away) };
    [0, 1, 2].map(|k| (c[k] + dir[k] * reach) as f32)
}

/// A plane found in coordinates about `centre` as a plane of the cloud's own frame
/// (Hesse normal form, distance `>= 0`).
fn uncentre(pl: &mut Plane, centre: [f32; 3]) {
    let n = pl.normal.map(|v| v as f64);
    let d = pl.distance_m as f64 + n[0] * centre[0] as f64 + n[1] * centre[1] as f64 + n[2] * centre[2] as f64;
    if d < 0.0 {
        pl.normal = pl.normal.map(|v| -v);
        pl.distance_m = -d as f32;
    } else {
        pl.distance_m = d as f32;
    }
}

/// See `HoughParams::polish_iterations`. Two passes, each of which only keeps a change that
/// makes the planes hold more points in all:
///
/// 1. The planes again, largest first, `RESTARTS` times: each step takes, of the three
///    largest (refitted) among the detector's planes and the best candidates through three of
///    the points left ([`screened_candidates`]), the one whose inliers and the next step's
///    largest plane hold the most together.
/// 2. Block coordinate ascent: each plane in turn against the points no other plane holds
///    (its own and the free ones), replaced by the best refitted candidate if that holds more
///    of them; up to `ROUNDS` rounds, until none gains. A plane never takes another's points.
fn polish(pts: &[[f32; 3]], planes: &mut Vec<Plane>, thr: f64, iterations: u64, rng: &mut ChaCha8Rng) {
    const FREE: u32 = u32::MAX;
    const ROUNDS: usize = 3;
    const RESTARTS: usize = 3;
    let as64 = |p: &Plane| (p.normal.map(|x| x as f64), p.distance_m as f64);
    // The pool's points within `thr` of a plane.
    let within = |pool: &[u32], (n, d): ([f64; 3], f64)| -> Vec<u32> {
        pool.iter().copied().filter(|&i| near(pts[i as usize], n, d, thr)).collect()
    };
    // The largest inlier set among the candidate planes: the three that hold the most are
    // refitted by least squares while the refit holds more (planes through three points are
    // as noisy as the points); with the least-squares plane of that set.
    let refined = |pool: &[u32], candidates: &[([f64; 3], f64)]| -> Vec<Vec<u32>> {
        let mut counted: Vec<Vec<u32>> = candidates.iter().map(|&c| within(pool, c)).collect();
        counted.sort_by_key(|m| std::cmp::Reverse(m.len()));
        let mut out: Vec<Vec<u32>> = counted
            .into_iter()
            .take(3)
            .map(|mut members| {
                for _ in 0..5 {
                    let Some((nf, df)) = fit_plane(members.iter().map(|&i| pts[i as usize])) else { break };
                    let again = within(pool, (nf.map(|x| x as f64), df as f64));
                    if again.len() <= members.len() {
                        break;
                    }
                    members = again;
                }
                members
            })
            .collect();
        out.sort_by_key(|m| std::cmp::Reverse(m.len()));
        out.dedup();
        out
    };
    let as_plane = |members: Vec<u32>| -> Option<Plane> {
        let (normal, distance_m) = fit_plane(members.iter().map(|&i| pts[i as usize]))?;
        Some(Plane { normal, distance_m, inliers: members })
    };
    let best_of = |pool: &[u32], candidates: &[([f64; 3], f64)]| -> Option<Plane> {
        as_plane(refined(pool, candidates).into_iter().next()?)
    };
    let total = |ps: &[Plane]| ps.iter().map(|p| p.inliers.len()).sum::<usize>();

    // 1. Largest first, RESTARTS times (each with its own candidates; greedy choices are
    // not the best set, and another draw of candidates makes other choices).
    let seeds: Vec<([f64; 3], f64)> = planes.iter().map(as64).collect();
    for _ in 0..RESTARTS {
        let mut taken = vec![false; pts.len()];
        let mut greedy = Vec::with_capacity(planes.len());
        for _ in 0..planes.len() {
            let pool: Vec<u32> = (0..pts.len() as u32).filter(|&i| !taken[i as usize]).collect();
            let mut candidates = seeds.clone();
            candidates.extend(screened_candidates(pts, &pool, thr, iterations, rng));
            // One step of look-ahead: of the best three, the one that leaves the largest
            // next plane, by the two together (the largest alone can tilt into its
            // neighbour's points and cost that one more than it gains).
            let options = refined(&pool, &candidates);
            let mut pick: Option<(usize, Vec<u32>)> = None;
            let last = greedy.len() + 1 == planes.len();
            for members in options {
                let score = if last {
                    members.len()
                } else {
                    let mut mine = vec![false; pts.len()];
                    for &i in &members {
                        mine[i as usize] = true;
                    }
                    let rest: Vec<u32> = pool.iter().copied().filter(|&i| !mine[i as usize]).collect();
                    let mut next = seeds.clone();
                    next.extend(screened_candidates(pts, &rest, thr, iterations, rng));
                    members.len() + refined(&rest, &next).first().map_or(0, Vec::len)
                };
                if pick.as_ref().is_none_or(|(s, _)| score > *s) {
                    pick = Some((score, members));
                }
            }
            let Some(plane) = pick.and_then(|(_, m)| as_plane(m)) else { break };
            for &i in &plane.inliers {
                taken[i as usize] = true;
            }
            greedy.push(plane);
        }
        if greedy.len() == planes.len() && total(&greedy) > total(planes) {
            *planes = greedy;
        }
    }

    // 2. Each plane against the points no other holds.
    let mut owner = vec![FREE; pts.len()];
    for (j, pl) in planes.iter().enumerate() {
        for &i in &pl.inliers {
            owner[i as usize] = j as u32;
        }
    }
    for _round in 0..ROUNDS {
        let mut gained = false;
        for (j, current) in planes.iter_mut().enumerate() {
            let mine = j as u32;
            let pool: Vec<u32> =
                (0..pts.len() as u32).filter(|&i| owner[i as usize] == FREE || owner[i as usize] == mine).collect();
            let candidates = screened_candidates(pts, &pool, thr, iterations, rng);
            let Some(plane) = best_of(&pool, &candidates) else { continue };
            if plane.inliers.len() <= current.inliers.len() {
                continue;
            }
            for &i in &current.inliers {
                owner[i as usize] = FREE;
            }
            for &i in &plane.inliers {
                owner[i as usize] = mine;
            }
            *current = plane;
            gained = true;
        }
        if !gained {
            break;
        }
    }
}

/// The 8 best of `iterations` planes through three random points of `pool`, by the number
/// of points within `thr` among a random sample of 4096 of `pool` (all of it when smaller):
/// so that each candidate costs a sample's count, not the pool's.
fn screened_candidates(
    pts: &[[f32; 3]],
    pool: &[u32],
    thr: f64,
    iterations: u64,
    rng: &mut ChaCha8Rng,
) -> Vec<([f64; 3], f64)> {
    const SAMPLE: usize = 4096;
    const KEEP: usize = 8;
    if pool.len() < 3 {
        return Vec::new();
    }
    let sample: Vec<u32> = if pool.len() <= SAMPLE {
        pool.to_vec()
    } else {
        (0..SAMPLE).map(|_| pool[rng.random_range(0..pool.len())]).collect()
    };
    let mut screened: Vec<(usize, [f64; 3], f64)> = Vec::new();
    for _ in 0..iterations {
        let Some((n, d)) = random_plane(pts, pool, rng) else { continue };
        let count = sample.iter().filter(|&&i| near(pts[i as usize], n, d, thr)).count();
        screened.push((count, n, d));
    }
    // Stable: ties keep their draw order.
    screened.sort_by_key(|s| std::cmp::Reverse(s.0));
    screened.into_iter().take(KEEP).map(|(_, n, d)| (n, d)).collect()
}

/// The plane through three random points of `of` (three draws from `rng`), unless they are
/// collinear: unit normal and distance from the origin.
fn random_plane(pts: &[[f32; 3]], of: &[u32], rng: &mut ChaCha8Rng) -> Option<([f64; 3], f64)> {
    let pick = |rng: &mut ChaCha8Rng| pts[of[rng.random_range(0..of.len())] as usize];
    let (a, b, c) = (pick(rng), pick(rng), pick(rng));
    let (ab, ac) = (sub(b, a), sub(c, a));
    let n = [ab[1] * ac[2] - ab[2] * ac[1], ab[2] * ac[0] - ab[0] * ac[2], ab[0] * ac[1] - ab[1] * ac[0]];
    let len = norm(n);
    if len < 1e-12 {
        return None;
    }
    let n = n.map(|x| x / len);
    Some((n, n[0] * a[0] as f64 + n[1] * a[1] as f64 + n[2] * a[2] as f64))
}

/// Whether `q` lies within `thr` of the plane `n . p = d`.
fn near(q: [f32; 3], n: [f64; 3], d: f64, thr: f64) -> bool {
    (n[0] * q[0] as f64 + n[1] * q[1] as f64 + n[2] * q[2] as f64 - d).abs() <= thr
}

/// Among `iterations` planes through three random points of `band`, the one with the most
/// points of `band` within `thr`, if it has more than `to_beat`: its normal, distance and
/// those points (sorted).
fn best_consensus(
    pts: &[[f32; 3]],
    band: &[u32],
    thr: f64,
    iterations: u64,
    to_beat: usize,
    rng: &mut ChaCha8Rng,
) -> Option<([f64; 3], f64, Vec<u32>)> {
    if band.len() < 3 {
        return None;
    }
    let mut best: Option<([f64; 3], f64, usize)> = None;
    let mut best_count = to_beat;
    for _ in 0..iterations {
        let Some((n, d)) = random_plane(pts, band, rng) else { continue };
        let count = band.iter().filter(|&&i| near(pts[i as usize], n, d, thr)).count();
        if count > best_count {
            best_count = count;
            best = Some((n, d, count));
        }
    }
    let (n, d, _) = best?;
    let members: Vec<u32> = band.iter().copied().filter(|&i| near(pts[i as usize], n, d, thr)).collect();
    Some((n, d, members))
}

/// Register `hough`.
pub fn register(registry: &mut Registry) {
    registry
        .plane_detectors
        .register("hough", factory(|s, p: HoughParams| Ok(Box::new(Hough::new(s, p)?) as Box<dyn PlaneDetector>)));
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    #[test]
    fn passes_the_plane_detector_conformance_suite() {
        let mut r = Registry::default();
        register(&mut r);
        countertop_traits::conformance::plane_detector(
            &r,
            "hough",
            &[
                ("rho_step_m = 0.0", "rho_step_m"),
                ("phi_num = 2", "phi_num"),
                ("stop_fraction = 2.0", "stop_fraction"),
                ("polish_iterations = 2000000", "polish_iterations"),
            ],
        );
    }

    /// A floor z = 0.1, a wall y = 1.2 and a shelf z = 0.9 (small), on 1 cm grids with noise,
    /// plus a blob that is no plane.
    fn scene() -> (PointCloud, Vec<([f64; 3], f64, usize)>) {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut pts = Vec::new();
        let mut noise = || rng.random_range(-0.003..0.003f32);
        for i in 0..120 {
            for j in 0..100 {
                pts.push([i as f32 * 0.01, j as f32 * 0.01 + 0.15, 0.1 + noise()]);
            }
        }
        for i in 0..120 {
            for k in 0..80 {
                pts.push([i as f32 * 0.01, 1.2 + noise(), 0.15 + k as f32 * 0.01]);
            }
        }
        for i in 0..50 {
            for j in 0..30 {
                pts.push([0.3 + i as f32 * 0.01, 0.5 + j as f32 * 0.01, 0.9 + noise()]);
            }
        }
        for k in 0..400 {
            let t = k as f32 * 0.1;
            pts.push([0.6 + 0.05 * t.sin(), 0.6 + 0.05 * (1.3 * t).cos(), 0.4 + 0.05 * (0.7 * t).sin()]);
        }
        (
            PointCloud::from_positions(pts),
            vec![([0.0, 0.0, 1.0], 0.1, 12000), ([0.0, 1.0, 0.0], 1.2, 9600), ([0.0, 0.0, 1.0], 0.9, 1500)],
        )
    }

    #[test]
    fn finds_the_planes_of_a_noisy_cloud_far_from_the_origin() {
        // A floor and a wall, 1 cm thick (a fused real scan), 6 m from the origin (a dataset's
        // world frame, a robot's base): voted in the world's coordinates, a normal off by one
        // degree moves a plane's distance by 10 cm, and no cell fills.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut pts = Vec::new();
        let mut noise = || rng.random_range(-0.005..0.005f32);
        for i in 0..80 {
            for j in 0..80 {
                pts.push([6.0 + i as f32 * 0.01, j as f32 * 0.01, 1.0 + noise()]);
                pts.push([6.0 + i as f32 * 0.01, 0.8 + noise(), 1.02 + j as f32 * 0.01]);
            }
        }
        let h = Hough::new("planes", HoughParams::default()).unwrap();
        let planes = h.detect(&PointCloud::from_positions(pts), &Context::new(3)).unwrap();
        for (n, d) in [([0.0, 0.0, 1.0], 1.0), ([0.0, 1.0, 0.0], 0.8)] {
            let found = planes.iter().any(|p| {
                let dot: f64 = (0..3).map(|k| p.normal[k] as f64 * n[k]).sum();
                dot > 0.999 && (p.distance_m as f64 - d).abs() < 0.01 && p.inliers.len() > 5000
            });
            let got: Vec<_> = planes.iter().map(|p| (p.normal, p.distance_m, p.inliers.len())).collect();
            assert!(found, "{n:?} {d}: {got:?}");
        }
    }

    #[test]
    fn recovers_known_planes_within_two_degrees_and_a_centimetre() {
        let (cloud, truth) = scene();
        let h = Hough::new("planes", HoughParams::default()).unwrap();
        let planes = h.detect(&cloud, &Context::new(1)).unwrap();
        assert!(planes.len() >= 3, "{} planes", planes.len());
        for (n, d, size) in truth {
            let found = planes.iter().find(|p| {
                let dot = (p.normal[0] as f64 * n[0] + p.normal[1] as f64 * n[1] + p.normal[2] as f64 * n[2]).abs();
                dot.acos().to_degrees() < 2.0 && (p.distance_m as f64 - d).abs() < 0.01
            });
            let found = found.unwrap_or_else(|| {
                panic!(
                    "plane {n:?} {d} not found in {:?}",
                    planes.iter().map(|p| (p.normal, p.distance_m, p.inliers.len())).collect::<Vec<_>>()
                )
            });
            assert!(found.inliers.len() as f64 >= 0.95 * size as f64, "{} of {size} points", found.inliers.len());
        }
        // Sorted by size; disjoint inliers.
        assert!(planes.windows(2).all(|w| w[0].inliers.len() >= w[1].inliers.len()));
        let mut all: Vec<u32> = planes.iter().flat_map(|p| p.inliers.clone()).collect();
        let n = all.len();
        all.sort_unstable();
        all.dedup();
        assert_eq!(all.len(), n);
    }

    /// A floor at z = 0 in two patches 40 cm apart (a box stands between them), with
    /// Kinect-like depth noise: a third of the points 2 cm above or below, in stripes.
    fn split_noisy_floor() -> PointCloud {
        let mut pts = Vec::new();
        for i in 0..140 {
            if (60..100).contains(&i) {
                continue;
            }
            for j in 0..100 {
                let z = match (i + 2 * j) % 6 {
                    0 => 0.02,
                    3 => -0.02,
                    _ => 0.0,
                };
                pts.push([i as f32 * 0.01, j as f32 * 0.01, z]);
            }
        }
        PointCloud::from_positions(pts)
    }

    #[test]
    fn every_component_keeps_both_patches_of_a_split_plane() {
        let cloud = split_noisy_floor();
        let detect = |every_component: bool, consensus_iterations: u64| {
            let p = HoughParams { every_component, consensus_iterations, max_planes: 1, ..HoughParams::default() };
            Hough::new("planes", p).unwrap().detect(&cloud, &Context::new(2)).unwrap()
        };
        // Two thirds of the points lie on z = 0, 60% of them in the left patch.
        let flat = |p: &[f32; 3]| p[2] == 0.0;
        let total = cloud.positions_m.iter().filter(|p| flat(p)).count();
        let left = cloud.positions_m.iter().filter(|p| flat(p) && p[0] < 0.6).count();
        let largest = detect(false, 0);
        assert_eq!(largest.len(), 1);
        let all = detect(true, 200);
        let on_plane = |pl: &Plane| pl.inliers.iter().filter(|&&i| flat(&cloud.positions_m[i as usize])).count();
        assert_eq!(on_plane(&largest[0]), left, "the largest component only");
        assert_eq!(on_plane(&all[0]), total, "both patches");
        assert!(all[0].distance_m.abs() < 0.005 && all[0].normal[2].abs() > 0.999, "{:?}", all[0]);
    }

    /// The polish takes the plane through both patches of the split floor, which the
    /// largest-component detector had cut to its left patch: every point of z = 0 and no
    /// other (the stripes 2 cm off lie beyond the 1.2 cm threshold).
    #[test]
    fn polish_grows_a_plane_to_the_points_it_could_hold() {
        let cloud = split_noisy_floor();
        let detect = |polish_iterations: u64| {
            let p = HoughParams { polish_iterations, max_planes: 1, ..HoughParams::default() };
            Hough::new("planes", p).unwrap().detect(&cloud, &Context::new(2)).unwrap()
        };
        let flat: Vec<u32> = (0..cloud.len() as u32).filter(|&i| cloud.positions_m[i as usize][2] == 0.0).collect();
        let left = flat.iter().filter(|&&i| cloud.positions_m[i as usize][0] < 0.6).count();
        let before = detect(0);
        assert_eq!(before[0].inliers.len(), left, "without the polish, the left patch");
        let after = detect(500);
        assert_eq!(after.len(), 1);
        assert_eq!(after[0].inliers, flat, "with it, every point of z = 0 and nothing else");
        assert!(after[0].distance_m.abs() < 0.001 && after[0].normal[2].abs() > 0.9999, "{:?}", after[0].normal);
    }

    /// On the room scene at a 2 mm threshold (its noise is 3 mm), where the detector's planes
    /// leave points a plane could take: the polish keeps the number of planes and their
    /// disjointness, and the planes hold more points than before.
    #[test]
    fn polish_never_lowers_the_coverage_nor_shares_a_point() {
        let (cloud, _) = scene();
        let detect = |polish_iterations: u64| {
            let p = HoughParams { polish_iterations, max_point_plane_dist_m: 0.002, ..HoughParams::default() };
            Hough::new("planes", p).unwrap().detect(&cloud, &Context::new(4)).unwrap()
        };
        let held = |ps: &[Plane]| ps.iter().map(|p| p.inliers.len()).sum::<usize>();
        let (before, after) = (detect(0), detect(300));
        assert_eq!(before.len(), after.len());
        assert!(held(&after) > held(&before), "{} <= {}", held(&after), held(&before));
        let mut all: Vec<u32> = after.iter().flat_map(|p| p.inliers.clone()).collect();
        let n = all.len();
        all.sort_unstable();
        all.dedup();
        assert_eq!(all.len(), n, "a point in two planes");
        assert_eq!(after, detect(300), "deterministic");
    }

    /// A distant wall as a Kinect gives it: its depth quantised into two layers 10 cm apart
    /// (the sensor's step at about 6 m), 1.5 m by 1 m each, on a 1 cm grid.
    fn two_depth_layers() -> PointCloud {
        let mut pts = Vec::new();
        for i in 0..150 {
            for j in 0..100 {
                let z = if (i / 10 + j / 10) % 2 == 0 { 5.9 } else { 5.8 };
                pts.push([-0.75 + i as f32 * 0.01, -0.5 + j as f32 * 0.01, z]);
            }
        }
        PointCloud::from_positions(pts)
    }

    #[test]
    fn a_quantised_wall_is_found_layer_by_layer() {
        // Triples inside one layer agree exactly, so its cell fills first; the points near
        // that cell span both layers and their least-squares plane lies between them (z =
        // 5.85), 5 cm from every point: the cell's own plane is kept instead. (Before, the
        // candidate had no inliers, the same cell won again and again, and no plane was
        // found at all.)
        let cloud = two_depth_layers();
        let p = HoughParams { min_plane_size: 1000, max_planes: 2, ..HoughParams::default() };
        let planes = Hough::new("planes", p).unwrap().detect(&cloud, &Context::new(5)).unwrap();
        assert_eq!(planes.len(), 2, "{:?}", planes.iter().map(|p| (p.normal, p.distance_m)).collect::<Vec<_>>());
        let mut at: Vec<f32> = planes.iter().map(|p| p.distance_m).collect();
        at.sort_by(f32::total_cmp);
        for (got, want) in at.iter().zip([5.8, 5.9]) {
            assert!((got - want).abs() < 0.002, "{at:?}");
        }
        for pl in &planes {
            assert!(pl.normal[2].abs() > 0.9999, "{:?}", pl.normal);
            assert_eq!(pl.inliers.len(), 7500, "every point of its layer");
        }
    }

    #[test]
    fn conformance_empty_one_point_invalid_deterministic() {
        let h = Hough::new("planes", HoughParams::default()).unwrap();
        let ctx = Context::new(3);
        assert!(h.detect(&PointCloud::default(), &ctx).unwrap().is_empty());
        assert!(h.detect(&PointCloud::from_positions(vec![[0.0; 3]]), &ctx).unwrap().is_empty());
        let (cloud, _) = scene();
        assert_eq!(h.detect(&cloud, &ctx).unwrap(), h.detect(&cloud, &ctx).unwrap());
        let e = Hough::new("planes", HoughParams { max_dist_m: 0.01, ..Default::default() }).unwrap_err();
        assert_eq!(e.field(), "planes.max_dist_m");
        let e = Hough::new("planes", HoughParams { rho_step_m: 0.0, ..Default::default() }).unwrap_err();
        assert_eq!(e.field(), "planes.rho_step_m");
    }
}
