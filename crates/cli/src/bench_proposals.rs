//! `countertop bench proposals`: each stage of the multi-view 3D proposals against a
//! reference implementation on the same data in the same run, and the whole pipeline's time.
//!
//! One `small` kitchen is generated in memory and fused with the experiment file's `[fusion]`
//! (experiments/benchmark.toml: 1 cm voxels). Then, on that one cloud:
//!
//! 1. mean shift (`[clusterer]` built as `mean_shift`) against scikit-learn's
//!    `MeanShift(bin_seeding=True)` at 5 cm on the level with the largest half of the planes
//!    removed: times and the adjusted Rand index of the labels;
//! 2. the `[planes]` detector against Open3D's `segment_plane` applied repeatedly (inliers
//!    removed after each plane) for as many planes as ours found, at the same distance
//!    threshold: times and the share of the true plane points (fused points within 1.2 cm of a
//!    large face of the room's boxes, [`true_plane_faces`]) each finds;
//! 3. Selective Search (`selective_search`, fast mode) against OpenCV's on N frames, one
//!    thread each: time per image and recall at IoU 0.5;
//! 4. the `[proposals]` generator (`multi_view`) on the whole scene: seconds and proposals
//!    per frame (the issue's target: under 30 s per small scene on 2 cores).
//!
//! Peers run as Python subprocesses (`PYTHON`, default `python3`) reading the points from temp
//! files of little-endian f32; a peer that is missing gives a row that says what to install.

use crate::adjusted_rand_index;
use anyhow::{Context as _, Result, bail};
use countertop_core::{Box2, Scene};
use countertop_plugin_selective_search::opencv::{PeerError, recall, run_opencv};
use countertop_synth::scene::Placed;
use countertop_traits::{Context, Plane, ProposalInput, Registry};
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

/// Options of `countertop bench proposals`.
#[derive(Debug, Clone)]
pub struct ProposalsBenchArgs {
    /// Which `small` kitchen (0 to 8).
    pub scene: usize,
    /// Frames for the selective-search comparison (spread over the scene).
    pub frames: usize,
    /// Run only ours (no Python).
    pub skip_peers: bool,
    /// The experiment file whose `[fusion]`, `[planes]`, `[clusterer]`, `[proposals]` and
    /// `[evaluation]` are used.
    pub experiment: PathBuf,
}

/// Mean-shift bandwidth of row 1 (metres) and the plane-removal fraction of its level.
const MEAN_SHIFT_BANDWIDTH_M: f64 = 0.05;
const MEAN_SHIFT_LEVEL: f32 = 0.5;
/// Fused points this close to a true plane are true plane points (metres).
pub const TRUE_PLANE_TOLERANCE_M: f32 = 0.012;
/// Faces of the room's boxes with at least this area are the true large planes (m²): the
/// floor, walls, counter top and front, shelf top and bottom, the microwave's faces, the
/// table's; not the 2.5 cm shelf edge (detectors keep planes of 400 points of 1 cm² and more).
pub const TRUE_PLANE_MIN_AREA_M2: f32 = 0.1;
/// RANSAC iterations per plane of Open3D's `segment_plane` (its documentation's example).
const OPEN3D_ITERATIONS: u32 = 1000;

/// Exit status of the embedded scripts when their module cannot be imported.
const NOT_INSTALLED: i32 = 3;

/// A Python peer's outcome.
#[derive(Debug, Clone, PartialEq)]
pub enum Peer<T> {
    /// It ran.
    Ran(T),
    /// It is not installed; what to install.
    NotInstalled(String),
    /// It ran and failed.
    Failed(String),
    /// `--skip-peers`.
    Skipped,
}

impl<T> Peer<T> {
    /// The table cell for a peer that did not run.
    pub fn describe(&self) -> String {
        match self {
            Peer::Ran(_) => "ran".into(),
            Peer::NotInstalled(m) => format!("not installed ({m})"),
            Peer::Failed(m) => format!("failed: {}", m.lines().last().unwrap_or("")),
            Peer::Skipped => "skipped (--skip-peers)".into(),
        }
    }
}

fn python() -> String {
    std::env::var("PYTHON").unwrap_or_else(|_| "python3".into())
}

/// Run `script` with `args`; exit status [`NOT_INSTALLED`] means a module is missing (`pip`
/// names what to install).
pub fn run_python(script: &str, args: &[&OsStr], pip: &str) -> Peer<Vec<u8>> {
    let py = python();
    let out = match Command::new(&py).arg("-c").arg(script).args(args).stdin(Stdio::null()).output() {
        Ok(o) => o,
        Err(e) => return Peer::NotInstalled(format!("cannot run {py}: {e}; then pip install {pip}")),
    };
    let stderr = String::from_utf8_lossy(&out.stderr).trim().to_string();
    if out.status.code() == Some(NOT_INSTALLED) {
        let why = stderr.lines().last().unwrap_or("").to_string();
        return Peer::NotInstalled(format!("pip install {pip}: {why}"));
    }
    if !out.status.success() {
        return Peer::Failed(format!("{py} exited with {}: {stderr}", out.status));
    }
    Peer::Ran(out.stdout)
}

/// Write points as little-endian f32 triples (numpy: `np.fromfile(path, '<f4').reshape(-1, 3)`).
pub fn write_f32_points(path: &Path, points: &[[f32; 3]]) -> Result<()> {
    let bytes: Vec<u8> = points.iter().flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes())).collect();
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

const SKLEARN_SCRIPT: &str = r#"
import json, sys, time
try:
    import numpy as np
    from sklearn.cluster import MeanShift
except ImportError as e:
    print(e, file=sys.stderr)
    sys.exit(3)
X = np.fromfile(sys.argv[1], dtype='<f4').reshape(-1, 3).astype(np.float64)
bw, mbf, it = float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
t = time.perf_counter()
m = MeanShift(bandwidth=bw, bin_seeding=True, min_bin_freq=mbf, max_iter=it, cluster_all=True, n_jobs=-1).fit(X)
import sklearn
print(json.dumps({'seconds': time.perf_counter() - t, 'version': sklearn.__version__, 'labels': m.labels_.tolist()}))
"#;

/// What scikit-learn's `MeanShift` returned.
#[derive(Debug, Clone, PartialEq)]
pub struct SklearnMeanShift {
    /// Seconds of `fit`.
    pub seconds: f64,
    /// `sklearn.__version__`.
    pub version: String,
    /// A label per point (every point is assigned: `cluster_all=True`).
    pub labels: Vec<i64>,
}

/// scikit-learn's `MeanShift(bandwidth, bin_seeding=True, min_bin_freq, max_iter,
/// cluster_all=True, n_jobs=-1)` on `points`, through a temp file in `dir`.
pub fn sklearn_mean_shift(
    points: &[[f32; 3]],
    bandwidth_m: f64,
    min_bin_freq: u64,
    max_iter: u64,
    dir: &Path,
) -> Result<Peer<SklearnMeanShift>> {
    let path = dir.join("meanshift_points.f32");
    write_f32_points(&path, points)?;
    let (bw, mbf, it) = (bandwidth_m.to_string(), min_bin_freq.to_string(), max_iter.to_string());
    let args = [path.as_os_str(), OsStr::new(&bw), OsStr::new(&mbf), OsStr::new(&it)];
    let out = match run_python(SKLEARN_SCRIPT, &args, "scikit-learn") {
        Peer::Ran(o) => o,
        Peer::NotInstalled(m) => return Ok(Peer::NotInstalled(m)),
        Peer::Failed(m) => return Ok(Peer::Failed(m)),
        Peer::Skipped => return Ok(Peer::Skipped),
    };
    let v: serde_json::Value = serde_json::from_slice(&out).context("reading scikit-learn's output")?;
    let labels: Vec<i64> =
        v["labels"].as_array().map(|a| a.iter().filter_map(|x| x.as_i64()).collect()).unwrap_or_default();
    if labels.len() != points.len() {
        return Ok(Peer::Failed(format!("scikit-learn gave {} labels for {} points", labels.len(), points.len())));
    }
    Ok(Peer::Ran(SklearnMeanShift {
        seconds: v["seconds"].as_f64().unwrap_or(f64::NAN),
        version: v["version"].as_str().unwrap_or("?").to_string(),
        labels,
    }))
}

/// Labels of clusters with fewer than `min_points` points become -1 (noise), as our
/// `mean_shift` does with its `min_points`.
pub fn drop_small_clusters(labels: &[i64], min_points: u64) -> Vec<i64> {
    let mut size: std::collections::HashMap<i64, u64> = std::collections::HashMap::new();
    for &l in labels {
        *size.entry(l).or_default() += 1;
    }
    labels.iter().map(|l| if size[l] >= min_points { *l } else { -1 }).collect()
}

fn cluster_count(labels: &[i64]) -> usize {
    labels.iter().filter(|&&l| l >= 0).collect::<std::collections::BTreeSet<_>>().len()
}

const OPEN3D_SCRIPT: &str = r#"
import json, sys, time
try:
    import numpy as np
    import open3d as o3d
except ImportError as e:
    print(e, file=sys.stderr)
    sys.exit(3)
X = np.fromfile(sys.argv[1], dtype='<f4').reshape(-1, 3).astype(np.float64)
n_planes, thr, iters, seed = int(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5]), int(sys.argv[6])
o3d.utility.random.seed(seed)
pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(X))
idx = np.arange(len(X))
labels = np.full(len(X), -1, dtype='<i4')
t = time.perf_counter()
for k in range(n_planes):
    if len(idx) < 3:
        break
    model, inl = pcd.segment_plane(distance_threshold=thr, ransac_n=3, num_iterations=iters)
    inl = np.asarray(inl, dtype=np.int64)
    if len(inl) == 0:
        break
    labels[idx[inl]] = k
    keep = np.ones(len(idx), dtype=bool)
    keep[inl] = False
    idx = idx[keep]
    pcd = pcd.select_by_index(inl.tolist(), invert=True)
dt = time.perf_counter() - t
labels.tofile(sys.argv[2])
print(json.dumps({'seconds': dt, 'version': o3d.__version__}))
"#;

/// What Open3D's repeated `segment_plane` returned.
#[derive(Debug, Clone, PartialEq)]
pub struct Open3dPlanes {
    /// Seconds of the `segment_plane` loop.
    pub seconds: f64,
    /// `open3d.__version__`.
    pub version: String,
    /// Per point, the plane it is an inlier of (0 for the first found), or -1.
    pub labels: Vec<i32>,
}

/// Open3D's `segment_plane(threshold, ransac_n=3, iterations)` `n_planes` times, each time on
/// the points no earlier plane took, through temp files in `dir`.
pub fn open3d_planes(
    points: &[[f32; 3]],
    n_planes: usize,
    threshold_m: f64,
    iterations: u32,
    seed: u64,
    dir: &Path,
) -> Result<Peer<Open3dPlanes>> {
    let path = dir.join("planes_points.f32");
    let labels_path = dir.join("planes_labels.i32");
    write_f32_points(&path, points)?;
    let (n, t, i, s) =
        (n_planes.to_string(), threshold_m.to_string(), iterations.to_string(), (seed % (1 << 31)).to_string());
    let args =
        [path.as_os_str(), labels_path.as_os_str(), OsStr::new(&n), OsStr::new(&t), OsStr::new(&i), OsStr::new(&s)];
    let out = match run_python(OPEN3D_SCRIPT, &args, "open3d (it needs libusb-1.0-0 on Debian)") {
        Peer::Ran(o) => o,
        Peer::NotInstalled(m) => return Ok(Peer::NotInstalled(m)),
        Peer::Failed(m) => return Ok(Peer::Failed(m)),
        Peer::Skipped => return Ok(Peer::Skipped),
    };
    let v: serde_json::Value = serde_json::from_slice(&out).context("reading Open3D's output")?;
    let bytes = std::fs::read(&labels_path).with_context(|| format!("reading {}", labels_path.display()))?;
    if bytes.len() != 4 * points.len() {
        return Ok(Peer::Failed(format!("Open3D wrote {} bytes of labels for {} points", bytes.len(), points.len())));
    }
    let labels = bytes.chunks_exact(4).map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    Ok(Peer::Ran(Open3dPlanes {
        seconds: v["seconds"].as_f64().unwrap_or(f64::NAN),
        version: v["version"].as_str().unwrap_or("?").to_string(),
        labels,
    }))
}

/// A face of a box of the room, in the box's own frame (origin at its base centre, its yaw
/// undone): the points with coordinate `coord_m` along `axis` inside the box's extent.
#[derive(Debug, Clone, PartialEq)]
pub struct Face {
    /// Index of the box in the room list.
    pub primitive: usize,
    /// The box's base centre and yaw (world frame).
    pub base_m: [f32; 3],
    /// Rotation about z (radians).
    pub yaw: f32,
    /// The box's extent in its own frame: `[-sx/2, -sy/2, 0]` to `[sx/2, sy/2, sz]`.
    pub lo_m: [f32; 3],
    /// Upper corner of the extent.
    pub hi_m: [f32; 3],
    /// The face's normal axis (0, 1, 2) and its coordinate on it.
    pub axis: usize,
    /// `lo_m[axis]` or `hi_m[axis]`.
    pub coord_m: f32,
    /// Area (m²).
    pub area_m2: f32,
}

impl Face {
    /// Whether the world point `p` lies within `tol` of the face's plane, over the face
    /// rectangle grown by `tol` on every side.
    pub fn near(&self, p: [f32; 3], tol: f32) -> bool {
        let (s, c) = self.yaw.sin_cos();
        let d = [p[0] - self.base_m[0], p[1] - self.base_m[1], p[2] - self.base_m[2]];
        let q = [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]];
        (q[self.axis] - self.coord_m).abs() <= tol
            && (0..3).filter(|&k| k != self.axis).all(|k| q[k] >= self.lo_m[k] - tol && q[k] <= self.hi_m[k] + tol)
    }
}

/// The true large planes of a generated kitchen: every face of its room boxes (floor, walls,
/// counter, shelf, microwave, table; objects excluded) with at least `min_area_m2` of area.
pub fn true_plane_faces(room: &[Placed], min_area_m2: f32) -> Vec<Face> {
    let mut out = Vec::new();
    for (i, p) in room.iter().enumerate() {
        let countertop_synth::library::Shape::Box { size_m } = p.shape else { continue };
        let lo = [-0.5 * size_m[0], -0.5 * size_m[1], 0.0];
        let hi = [0.5 * size_m[0], 0.5 * size_m[1], size_m[2]];
        for axis in 0..3 {
            let area = (0..3).filter(|&k| k != axis).map(|k| size_m[k]).product::<f32>();
            if area < min_area_m2 {
                continue;
            }
            for coord_m in [lo[axis], hi[axis]] {
                out.push(Face {
                    primitive: i,
                    base_m: p.base_m,
                    yaw: p.yaw,
                    lo_m: lo,
                    hi_m: hi,
                    axis,
                    coord_m,
                    area_m2: area,
                });
            }
        }
    }
    out
}

/// `(found, true, inliers)`: how many true plane points are inliers, how many true plane
/// points there are, and how many inliers there are.
pub fn plane_point_share(on_true_plane: &[bool], inlier: &[bool]) -> (usize, usize, usize) {
    let found = on_true_plane.iter().zip(inlier).filter(|(t, i)| **t && **i).count();
    (found, on_true_plane.iter().filter(|t| **t).count(), inlier.iter().filter(|i| **i).count())
}

fn inlier_mask(n: usize, planes: &[Plane]) -> Vec<bool> {
    let mut m = vec![false; n];
    for p in planes {
        for &i in &p.inliers {
            if let Some(v) = m.get_mut(i as usize) {
                *v = true;
            }
        }
    }
    m
}

/// `k` frames spread evenly over `n` (all when `k >= n`).
fn spread(n: usize, k: usize) -> Vec<usize> {
    if k >= n {
        return (0..n).collect();
    }
    if k <= 1 {
        return vec![n / 2];
    }
    (0..k).map(|i| i * (n - 1) / (k - 1)).collect()
}

fn pct(a: usize, b: usize) -> String {
    if b == 0 { "-".into() } else { format!("{:.1}%", 100.0 * a as f64 / b as f64) }
}

/// A row of the table.
struct Row {
    stage: String,
    peer: String,
    ours_s: f64,
    peer_s: Option<f64>,
    measure: String,
    ours: String,
    theirs: String,
}

/// Run the benchmark and print its table.
pub fn bench_proposals(registry: &Registry, args: &ProposalsBenchArgs) -> Result<()> {
    use countertop_runner::stages::{dataset, evaluation, fusion, poses, proposals};
    let cfg = |e| anyhow::anyhow!("{}: {e}", args.experiment.display());
    // The run's own stages, on the experiment file with the dataset replaced by one `small`
    // kitchen (the same scene the run would load).
    let seed = countertop_runner::load_experiment(&args.experiment, &[])
        .with_context(|| format!("reading the experiment file {}", args.experiment.display()))?
        .0
        .experiment
        .seed;
    let mut kitchens = countertop_synth::generate(countertop_synth::Preset::Small, seed);
    if args.scene >= kitchens.len() {
        bail!("--scene {}: the small preset has kitchens 0 to {}", args.scene, kitchens.len() - 1);
    }
    let synth = kitchens.swap_remove(args.scene);
    let only = format!("dataset={{ kind = \"builtin\", preset = \"small\", scenes = [\"{}\"] }}", synth.name);
    let plan = countertop_runner::plan::Plan::build(registry, &args.experiment, vec![only])?;
    let file = &plan.file;
    let ctx = Context::new(seed);
    eprintln!("rendering {} frames of {} ...", synth.poses.len(), synth.name);
    let loaded = dataset::compute(&plan, &plan.scenes[0], &ctx)?;
    let scene = poses::compute(&plan, &loaded.scene, &ctx)?.apply(&loaded.scene);
    let t = Instant::now();
    let fp = fusion::params(&file.fusion);
    let cloud = fusion::compute(&scene, &fp, true)?;
    let fusion_s = t.elapsed().as_secs_f64();
    let dir = tempfile::tempdir().context("creating a temporary folder for the peers' data")?;
    let mut rows = Vec::new();

    // 2 first (row 1 needs its planes): planes.
    eprintln!("planes ...");
    let planes = &plan.planes;
    let t = Instant::now();
    let found = planes.plugin.detect(&cloud, &ctx)?;
    let hough_s = t.elapsed().as_secs_f64();
    let kind = planes.resolved.get("kind").and_then(|k| k.as_str()).unwrap_or("?").to_string();
    let threshold = planes
        .resolved
        .get(&kind)
        .and_then(|t| t.get("max_point_plane_dist_m").or_else(|| t.get("distance_threshold_m")))
        .and_then(|v| v.as_float())
        .unwrap_or(0.012);
    let faces = true_plane_faces(&synth.room, TRUE_PLANE_MIN_AREA_M2);
    let on_plane: Vec<bool> =
        cloud.positions_m.iter().map(|p| faces.iter().any(|f| f.near(*p, TRUE_PLANE_TOLERANCE_M))).collect();
    let show_share = |(found, truth, inliers): (usize, usize, usize)| {
        format!("{} ({} of inliers)", pct(found, truth), pct(found, inliers))
    };
    let ours_share = plane_point_share(&on_plane, &inlier_mask(cloud.len(), &found));
    eprintln!("Open3D ...");
    let o3d = if args.skip_peers {
        Peer::Skipped
    } else {
        open3d_planes(&cloud.positions_m, found.len(), threshold, OPEN3D_ITERATIONS, seed, dir.path())?
    };
    let truth = on_plane.iter().filter(|t| **t).count();
    rows.push(Row {
        stage: format!(
            "planes: `{kind}`, {} planes, {:.1} cm, {} points ({truth} on {} true faces)",
            found.len(),
            100.0 * threshold,
            cloud.len(),
            faces.len()
        ),
        peer: match &o3d {
            Peer::Ran(r) => format!("Open3D {} segment_plane x{} ({OPEN3D_ITERATIONS} it.)", r.version, found.len()),
            other => format!("Open3D: {}", other.describe()),
        },
        ours_s: hough_s,
        peer_s: match &o3d {
            Peer::Ran(r) => Some(r.seconds),
            _ => None,
        },
        measure: "true plane points found (share of inliers on them)".into(),
        ours: show_share(ours_share),
        theirs: match &o3d {
            Peer::Ran(r) => {
                let m: Vec<bool> = r.labels.iter().map(|&l| l >= 0).collect();
                show_share(plane_point_share(&on_plane, &m))
            }
            _ => "-".into(),
        },
    });

    // 1. Mean shift on the level with the largest half of the planes removed.
    eprintln!("mean shift ...");
    let mut ms_table = file.clusterer.as_table().cloned().unwrap_or_default();
    ms_table.insert("kind".into(), "mean_shift".into());
    let ms = registry.clusterers.build("clusterer", &toml::Value::Table(ms_table)).map_err(cfg)?;
    let msp = ms.resolved.get("mean_shift").and_then(|t| t.as_table()).cloned().unwrap_or_default();
    let int = |k: &str, d: i64| msp.get(k).and_then(|v| v.as_integer()).unwrap_or(d).max(1) as u64;
    let (min_bin_freq, min_points, max_iter) =
        (int("min_bin_freq", 5), int("min_points", 10), int("max_iterations", 300));
    let factor = msp.get("bin_size_factor").and_then(|v| v.as_float()).unwrap_or(1.0);
    let level = cloud.select(&countertop_pipeline::proposals::removal_level(cloud.len(), &found, MEAN_SHIFT_LEVEL))?;
    let t = Instant::now();
    let ours = ms.plugin.cluster(&level, MEAN_SHIFT_BANDWIDTH_M as f32, &ctx)?;
    let ms_s = t.elapsed().as_secs_f64();
    let ours: Vec<i64> = ours.iter().map(|l| l.map_or(-1, |v| v as i64)).collect();
    eprintln!("scikit-learn ...");
    let sk = if args.skip_peers {
        Peer::Skipped
    } else {
        sklearn_mean_shift(&level.positions_m, MEAN_SHIFT_BANDWIDTH_M, min_bin_freq, max_iter, dir.path())?
    };
    rows.push(Row {
        stage: format!(
            "mean shift {:.0} cm, min_bin_freq {min_bin_freq}, min_points {min_points}{}, {} points (largest half of the planes removed)",
            100.0 * MEAN_SHIFT_BANDWIDTH_M,
            if factor != 1.0 { format!(", bin_size_factor {factor} (scikit-learn: 1)") } else { String::new() },
            level.len()
        ),
        peer: match &sk {
            Peer::Ran(r) => format!("scikit-learn {} MeanShift(bin_seeding=True, n_jobs=-1)", r.version),
            other => format!("scikit-learn: {}", other.describe()),
        },
        ours_s: ms_s,
        peer_s: match &sk {
            Peer::Ran(r) => Some(r.seconds),
            _ => None,
        },
        measure: "clusters; adjusted Rand index vs the peer (its clusters under min_points as noise)".into(),
        ours: format!("{}", cluster_count(&ours)),
        theirs: match &sk {
            Peer::Ran(r) => {
                let theirs = drop_small_clusters(&r.labels, min_points);
                format!("{}; ARI {:.4}", cluster_count(&theirs), adjusted_rand_index(&ours, &theirs))
            }
            _ => "-".into(),
        },
    });
    rows.swap(0, 1);

    // 3. Selective search on N frames, one thread each.
    let picked = spread(scene.frames.len(), args.frames.max(1));
    let gt_boxes = |f: usize| -> Vec<Box2> {
        let Some(gt) = scene.ground_truth.as_ref().and_then(|g| g.boxes_per_frame.get(f)) else { return Vec::new() };
        gt.iter()
            .filter(|g| g.visible_fraction.unwrap_or(1.0) as f64 >= file.evaluation.min_visible_fraction)
            .filter(|g| scene.classes.get(g.class).is_some_and(|c| c.evaluated))
            .map(|g| g.bbox)
            .collect()
    };
    let sub = Scene {
        name: scene.name.clone(),
        frames: picked.iter().map(|&f| scene.frames[f].clone()).collect(),
        classes: scene.classes.clone(),
        ground_truth: None,
        sparse: None,
        source_dir: None,
        poses_metric: true,
    };
    eprintln!("selective search on {} frames ...", picked.len());
    let ss_table: toml::Table = toml::from_str("kind = \"selective_search\"\nmode = \"fast\"")?;
    let ss = registry.proposal_generators.build("proposals", &toml::Value::Table(ss_table)).map_err(cfg)?;
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let t = Instant::now();
    let ss_set = one.install(|| {
        ss.plugin.propose(
            &ProposalInput {
                scene: &sub,
                fused_in_world: None,
                plane_detector: planes.plugin.as_ref(),
                clusterer: ms.plugin.as_ref(),
            },
            &ctx,
        )
    })?;
    let ss_s = t.elapsed().as_secs_f64() / picked.len() as f64;
    let pooled = |per_frame: &[Vec<Box2>]| -> (usize, usize) {
        picked
            .iter()
            .zip(per_frame)
            .filter_map(|(&f, p)| recall(p, &gt_boxes(f), 0.5))
            .fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
    };
    let boxes_of = |set: &[Vec<countertop_core::Proposal2d>]| -> Vec<Vec<Box2>> {
        set.iter().map(|v| v.iter().map(|p| p.bbox).collect()).collect()
    };
    let ours_ss = boxes_of(&ss_set.per_frame);
    let per_img = |b: &[Vec<Box2>]| b.iter().map(|v| v.len()).sum::<usize>() as f64 / b.len().max(1) as f64;
    let cv = if args.skip_peers {
        Peer::Skipped
    } else {
        eprintln!("OpenCV ...");
        let images = sub.frames.iter().map(|f| f.load()).collect::<Result<Vec<_>, _>>()?;
        let refs: Vec<&countertop_core::Rgb8Image> = images.iter().map(|i| &i.color).collect();
        match run_opencv(&python(), &refs) {
            Ok(r) => Peer::Ran(r),
            Err(PeerError::NotInstalled(m)) => Peer::NotInstalled(m),
            Err(PeerError::Failed(m)) => Peer::Failed(m),
        }
    };
    let (w, h) = (scene.frames[0].intrinsics.width, scene.frames[0].intrinsics.height);
    let (oh, on) = pooled(&ours_ss);
    rows.push(Row {
        stage: format!(
            "selective search, fast mode, budget {}, {} frames at {w}x{h}, 1 thread, s per image",
            ss.resolved
                .get("selective_search")
                .and_then(|t| t.get("budget_per_frame"))
                .map_or("?".into(), |v| v.to_string()),
            picked.len()
        ),
        peer: match &cv {
            Peer::Ran(r) => format!("OpenCV {} ximgproc (all boxes)", r.version),
            other => format!("OpenCV: {}", other.describe()),
        },
        ours_s: ss_s,
        peer_s: match &cv {
            Peer::Ran(r) => Some(r.per_image.iter().map(|x| x.0).sum::<f64>() / r.per_image.len().max(1) as f64),
            _ => None,
        },
        measure: format!("recall at IoU 0.5 ({on} GT boxes); boxes per image"),
        ours: format!("{}; {:.0}", pct(oh, on), per_img(&ours_ss)),
        theirs: match &cv {
            Peer::Ran(r) => {
                let b: Vec<Vec<Box2>> = r.per_image.iter().map(|x| x.1.clone()).collect();
                let (ch, cn) = pooled(&b);
                format!("{}; {:.0}", pct(ch, cn), per_img(&b))
            }
            _ => "-".into(),
        },
    });

    // 4. The whole multi-view pipeline.
    eprintln!("the multi-view pipeline ...");
    let (clusterer, method) = (&plan.clusterer, &plan.methods[0]);
    let t = Instant::now();
    let set =
        proposals::compute(method, planes.plugin.as_ref(), clusterer.plugin.as_ref(), &scene, Some(&cloud), &ctx)?;
    let pipeline_s = t.elapsed().as_secs_f64();
    let gt = evaluation::gt_per_frame(&scene, file.evaluation.min_visible_fraction);
    let report = evaluation::compute(&scene, &gt, &set.per_frame, &method.name).recall.report();
    let mv_picked: Vec<Vec<Box2>> = boxes_of(&picked.iter().map(|&f| set.per_frame[f].clone()).collect::<Vec<_>>());
    let (mh, mn) = pooled(&mv_picked);
    let generator_kind = method.resolved.get("kind").and_then(|k| k.as_str()).unwrap_or("?");
    let threads = rayon::current_num_threads();
    rows.push(Row {
        stage: format!(
            "whole pipeline: `{generator_kind}` with `{kind}` and `{}` ({} 3D proposals, projected into {} frames), {threads} threads",
            clusterer.resolved.get("kind").and_then(|k| k.as_str()).unwrap_or("?"),
            set.proposals3d.len(),
            scene.frames.len()
        ),
        peer: format!("target: under 30 s per small scene on 2 cores ({})", if pipeline_s < 30.0 { "met" } else { "not met" }),
        ours_s: pipeline_s,
        peer_s: None,
        measure: format!(
            "proposals per frame; recall at IoU 0.5, mean over classes, {} frames; pooled on the {} frames above",
            scene.frames.len(),
            picked.len()
        ),
        ours: format!(
            "{:.0}; {:.1}%; {}",
            report.proposals_per_frame,
            100.0 * report.recall("avg").unwrap_or(f64::NAN),
            pct(mh, mn)
        ),
        theirs: "-".into(),
    });

    println!(
        "Multi-view proposal stages against reference implementations on {} (small preset, seed {seed}, {} frames fused in {fusion_s:.1} s with {} cm voxels, every {} pixel(s); {})",
        scene.name,
        scene.frames.len(),
        100.0 * fp.voxel_size_m,
        fp.pixel_stride,
        args.experiment.display()
    );
    println!("| stage | peer | ours s | peer s | speed-up (peer s / ours s) | measure | ours | peer |");
    println!("|---|---|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {} | {:.3} | {} | {} | {} | {} | {} |",
            r.stage,
            r.peer,
            r.ours_s,
            r.peer_s.map_or("-".into(), |s| format!("{s:.3}")),
            r.peer_s.map_or("-".into(), |s| format!("{:.1}x", s / r.ours_s)),
            r.measure,
            r.ours,
            r.theirs
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use countertop_core::PointCloud;
    use countertop_synth::scene::room_box;

    #[test]
    fn true_plane_faces_of_a_box_by_hand() {
        // A 1 x 2 x 0.05 m slab: top and bottom are 2 m², the 2 x 0.05 sides 0.1 m², the
        // 1 x 0.05 ends 0.05 m²; faces of 0.09 m² and more are kept.
        let slab = room_box([0.0, 0.0, 1.0], [1.0, 2.0, 1.05], [0, 0, 0], 0.0);
        let faces = true_plane_faces(std::slice::from_ref(&slab), 0.09);
        let mut areas: Vec<f32> = faces.iter().map(|f| f.area_m2).collect();
        areas.sort_by(f32::total_cmp);
        assert_eq!(faces.len(), 4);
        assert!((areas[0] - 0.1).abs() < 1e-5 && (areas[3] - 2.0).abs() < 1e-5, "{areas:?}");
        let near = |p: [f32; 3]| faces.iter().any(|f| f.near(p, 0.012));
        assert!(near([0.5, 1.0, 1.06])); // 1 cm over the top
        assert!(!near([0.5, 1.0, 1.07])); // 2 cm over it
        assert!(near([0.5, 1.0, 0.995])); // under the bottom
        assert!(near([-0.01, 1.0, 1.02])); // on the x = 0 side (0.1 m²)
        assert!(!near([0.5, -0.01, 1.02])); // on the y = 0 end (0.05 m²): too small
        assert!(!near([1.5, 1.0, 1.05])); // in the top's plane but off the rectangle
    }

    #[test]
    fn faces_follow_the_yaw() {
        let mut b = room_box([-0.5, -0.5, 0.0], [0.5, 0.5, 1.0], [0, 0, 0], 0.0);
        b.yaw = std::f32::consts::FRAC_PI_4;
        let faces = true_plane_faces(std::slice::from_ref(&b), 0.5);
        // The +x face of the rotated box passes through (0.5 cos 45°, 0.5 sin 45°).
        let h = 0.5 * std::f32::consts::FRAC_1_SQRT_2;
        assert!(faces.iter().any(|f| f.near([h, h, 0.5], 0.001)));
        assert!(!faces.iter().any(|f| f.near([0.5, 0.0, 0.5], 0.01)));
    }

    #[test]
    fn plane_share_and_small_clusters_by_hand() {
        let truth = [true, true, true, false];
        let inl = [true, false, true, true];
        assert_eq!(plane_point_share(&truth, &inl), (2, 3, 3));
        assert_eq!(drop_small_clusters(&[0, 0, 1, 2, 2, 2], 2), vec![0, 0, -1, 2, 2, 2]);
        assert_eq!(spread(60, 6), vec![0, 11, 23, 35, 47, 59]);
        assert_eq!(spread(3, 6), vec![0, 1, 2]);
    }

    #[test]
    fn a_missing_module_is_reported_not_installed() {
        let r = run_python(
            "import sys\ntry:\n    import countertop_no_such_module\nexcept ImportError as e:\n    print(e, file=sys.stderr)\n    sys.exit(3)\n",
            &[],
            "countertop-no-such-module",
        );
        match r {
            Peer::NotInstalled(m) => assert!(m.contains("pip install countertop-no-such-module"), "{m}"),
            Peer::Ran(_) | Peer::Failed(_) | Peer::Skipped => panic!("expected NotInstalled, got {r:?}"),
        }
    }

    #[test]
    fn sklearn_agrees_with_our_mean_shift_on_two_blobs() {
        // Two tight blobs 1 m apart: both implementations find the same two clusters. Skipped
        // (with a message) where scikit-learn is not installed, as CI does not install it.
        let mut pts = Vec::new();
        for i in 0..50 {
            let d = 0.001 * (i % 7) as f32;
            pts.push([d, 0.002 * (i % 5) as f32, 0.0]);
            pts.push([1.0 + d, 0.0, 0.001 * (i % 3) as f32]);
        }
        let dir = tempfile::tempdir().unwrap();
        match sklearn_mean_shift(&pts, 0.05, 1, 300, dir.path()).unwrap() {
            Peer::Ran(r) => {
                let reg = countertop_runner::builtin_registry();
                let t: toml::Table = toml::from_str("kind = \"mean_shift\"\nmin_bin_freq = 1\nmin_points = 1").unwrap();
                let ms = reg.clusterers.build("clusterer", &toml::Value::Table(t)).unwrap();
                let ours: Vec<i64> = ms
                    .plugin
                    .cluster(&PointCloud::from_positions(pts.clone()), 0.05, &Context::new(0))
                    .unwrap()
                    .iter()
                    .map(|l| l.map_or(-1, |v| v as i64))
                    .collect();
                assert_eq!(cluster_count(&r.labels), 2);
                assert_eq!(adjusted_rand_index(&ours, &r.labels), 1.0);
            }
            Peer::NotInstalled(m) => eprintln!("scikit-learn not installed, comparison skipped: {m}"),
            other => panic!("{other:?}"),
        }
    }
}
