//! The benches' Python peers: scikit-learn's `MeanShift`, a vectorised NumPy/SciPy mean shift
//! of the same algorithm, Open3D's `segment_plane`. Each runs as a subprocess (`PYTHON`,
//! default `python3`) reading points from a temp file of little-endian f32 and writing its
//! labels to another; a peer that is not installed says what to install.
//!
//! Every peer is given its best chance: it is timed inside Python around the call alone (no
//! interpreter start, no file reading), the best of `repeats` calls, with the thread count
//! the caller asks for (`OMP_NUM_THREADS` and the peer's own option).

use anyhow::{Context as _, Result};
use std::ffi::OsStr;
use std::path::Path;
use std::process::{Command, Stdio};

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
    /// Not asked for (`--skip-peers`, or beyond its size limit).
    Skipped,
}

impl<T> Peer<T> {
    /// The table cell for a peer that did not run.
    pub fn describe(&self) -> String {
        match self {
            Peer::Ran(_) => "ran".into(),
            Peer::NotInstalled(m) => format!("not installed ({m})"),
            Peer::Failed(m) => format!("failed: {}", m.lines().last().unwrap_or("")),
            Peer::Skipped => "skipped".into(),
        }
    }

    /// The value, if it ran.
    pub fn ran(&self) -> Option<&T> {
        match self {
            Peer::Ran(v) => Some(v),
            _ => None,
        }
    }

    /// The same outcome with `f` applied to the value, if it ran.
    pub fn map<U>(self, f: impl FnOnce(T) -> U) -> Peer<U> {
        match self {
            Peer::Ran(v) => Peer::Ran(f(v)),
            Peer::NotInstalled(m) => Peer::NotInstalled(m),
            Peer::Failed(m) => Peer::Failed(m),
            Peer::Skipped => Peer::Skipped,
        }
    }
}

impl Peer<PeerLabels> {
    /// Of a peer run on one thread and on every core, the faster that ran, with its setting.
    pub fn faster<'a>(one: &'a Self, all: &'a Self) -> Option<(PeerThreads, &'a PeerLabels)> {
        match (one.ran(), all.ran()) {
            (Some(a), Some(b)) if b.seconds < a.seconds => Some((PeerThreads::All, b)),
            (Some(a), _) => Some((PeerThreads::One, a)),
            (None, b) => b.map(|b| (PeerThreads::All, b)),
        }
    }
}

/// `f`'s value and the seconds it took.
pub fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let t = std::time::Instant::now();
    let v = f();
    (v, t.elapsed().as_secs_f64())
}

/// The experiment's `[clusterer]` built as `mean_shift`, and the parameters it resolved to
/// (`min_bin_freq`, `min_points`, `max_iterations`, `bin_size_factor`), so that the benches
/// run the pipeline's settings.
pub fn pipeline_mean_shift(
    registry: &countertop_traits::Registry,
    clusterer: &toml::Value,
    experiment: &Path,
) -> Result<(countertop_traits::Built<dyn countertop_traits::Clusterer>, PipelineMeanShift)> {
    let mut table = clusterer.as_table().cloned().unwrap_or_default();
    table.insert("kind".into(), "mean_shift".into());
    let ms = registry
        .clusterers
        .build("clusterer", &toml::Value::Table(table))
        .map_err(|e| anyhow::anyhow!("{}: {e}", experiment.display()))?;
    let msp = ms.resolved.get("mean_shift").and_then(|t| t.as_table()).cloned().unwrap_or_default();
    let int = |key: &str, d: i64| msp.get(key).and_then(|v| v.as_integer()).unwrap_or(d).max(1) as u64;
    let params = PipelineMeanShift {
        min_bin_freq: int("min_bin_freq", 5),
        min_points: int("min_points", 10),
        max_iter: int("max_iterations", 300),
        bin_size_factor: msp.get("bin_size_factor").and_then(|v| v.as_float()).unwrap_or(1.0),
    };
    Ok((ms, params))
}

/// The mean-shift parameters a pipeline resolved to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PipelineMeanShift {
    /// A bin needs this many points to seed.
    pub min_bin_freq: u64,
    /// Clusters with fewer points are noise.
    pub min_points: u64,
    /// Iterations per seed at most.
    pub max_iter: u64,
    /// Bin size as a multiple of the bandwidth (the peers use 1).
    pub bin_size_factor: f64,
}

impl PipelineMeanShift {
    /// The caption's note on a bin size the peers do not share (empty at 1).
    pub fn factor_note(&self) -> String {
        if self.bin_size_factor != 1.0 {
            format!(", bin_size_factor {} (peers: 1)", self.bin_size_factor)
        } else {
            String::new()
        }
    }
}

/// The Python interpreter the peers run in.
pub fn python() -> String {
    std::env::var("PYTHON").unwrap_or_else(|_| "python3".into())
}

/// Run `script` with `args`, with `threads` as the thread limit of OpenMP and BLAS (`None`:
/// theirs); exit status [`NOT_INSTALLED`] means a module is missing (`pip` names what to
/// install).
pub fn run_python(script: &str, args: &[&OsStr], pip: &str, threads: Option<usize>) -> Peer<Vec<u8>> {
    let py = python();
    let mut cmd = Command::new(&py);
    cmd.arg("-c").arg(script).args(args).stdin(Stdio::null());
    if let Some(t) = threads {
        for var in ["OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"] {
            cmd.env(var, t.to_string());
        }
    }
    let out = match cmd.output() {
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

fn read_i32_labels(path: &Path, n: usize) -> Result<Option<Vec<i32>>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    if bytes.len() != 4 * n {
        return Ok(None);
    }
    Ok(Some(bytes.chunks_exact(4).map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()))
}

/// Which mean shift a peer run is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeanShiftPeer {
    /// scikit-learn's `MeanShift(bin_seeding=True, cluster_all=True, n_jobs)`.
    Sklearn,
    /// [`NUMPY_MEAN_SHIFT`]: the same algorithm in NumPy and SciPy's `cKDTree` (`workers`).
    NumPy,
}

/// The argument of a mean-shift peer's thread option: scikit-learn's `n_jobs`, SciPy's
/// `workers` (`-1`: every core).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerThreads {
    /// One thread (`n_jobs=1`, `workers=1`, `OMP_NUM_THREADS=1`).
    One,
    /// Every core (`n_jobs=-1`, `workers=-1`).
    All,
}

impl PeerThreads {
    /// scikit-learn's `n_jobs` (and SciPy's `workers`) for it.
    pub fn jobs(self) -> &'static str {
        self.arg()
    }
    /// In words, for progress lines.
    pub fn describe(self) -> &'static str {
        match self {
            PeerThreads::One => "1 thread",
            PeerThreads::All => "every core",
        }
    }
    fn arg(self) -> &'static str {
        match self {
            PeerThreads::One => "1",
            PeerThreads::All => "-1",
        }
    }
    fn env(self) -> Option<usize> {
        match self {
            PeerThreads::One => Some(1),
            PeerThreads::All => None,
        }
    }
}

/// The mean-shift parameters both sides use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeanShiftSettings {
    /// Bandwidth (metres).
    pub bandwidth_m: f64,
    /// A bin needs this many points to seed.
    pub min_bin_freq: u64,
    /// Iterations per seed at most.
    pub max_iter: u64,
}

const SKLEARN_SCRIPT: &str = r#"
import json, sys, time
try:
    import numpy as np
    import sklearn
    from sklearn.cluster import MeanShift
except ImportError as e:
    print(e, file=sys.stderr)
    sys.exit(3)
X = np.fromfile(sys.argv[1], dtype='<f4').reshape(-1, 3).astype(np.float64)
bw, mbf, it, jobs, reps = float(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5]), int(sys.argv[6]), int(sys.argv[7])
best = float('inf')
for _ in range(reps):
    t = time.perf_counter()
    m = MeanShift(bandwidth=bw, bin_seeding=True, min_bin_freq=mbf, max_iter=it, cluster_all=True, n_jobs=jobs).fit(X)
    best = min(best, time.perf_counter() - t)
m.labels_.astype('<i4').tofile(sys.argv[2])
print(json.dumps({'seconds': best, 'version': 'scikit-learn ' + sklearn.__version__}))
"#;

/// The NumPy/SciPy peer: scikit-learn's algorithm (bin seeding, flat kernel, the same
/// stopping rule, centres de-duplicated strongest first, every point to its nearest centre)
/// written as a NumPy user would, vectorised over the seeds still moving, with SciPy's
/// `cKDTree` (`workers` threads) for the neighbour queries.
pub const NUMPY_MEAN_SHIFT: &str = r#"
import json, sys, time
try:
    import numpy as np
    import scipy
    from scipy.spatial import cKDTree
except ImportError as e:
    print(e, file=sys.stderr)
    sys.exit(3)

def mean_shift(X, bw, mbf, it, workers):
    tree = cKDTree(X)
    cells, counts = np.unique(np.round(X / bw).astype(np.int64), axis=0, return_counts=True)
    C = cells[counts >= mbf].astype(np.float64) * bw
    if len(C) == 0:
        C = X.copy()
    n = np.zeros(len(C), dtype=np.int64)
    active = np.arange(len(C))
    stop = 1e-3 * bw
    for _ in range(it):
        if len(active) == 0:
            break
        nb = tree.query_ball_point(C[active], bw, workers=workers, return_sorted=False)
        lens = np.fromiter((len(a) for a in nb), dtype=np.int64, count=len(nb))
        ok = lens > 0
        if not ok.all():
            nb = nb[ok]
            active, lens = active[ok], lens[ok]
        if len(active) == 0:
            break
        idx = np.concatenate(nb).astype(np.int64)
        starts = np.zeros(len(lens), dtype=np.int64)
        np.cumsum(lens[:-1], out=starts[1:])
        new = np.add.reduceat(X[idx], starts, axis=0) / lens[:, None]
        moved = np.linalg.norm(new - C[active], axis=1)
        C[active] = new
        n[active] = lens
        active = active[moved >= stop]
    keep = n > 0
    C, n = C[keep], n[keep]
    order = np.lexsort((C[:, 2], C[:, 1], C[:, 0], n))[::-1]
    C, n = C[order], n[order]
    near = cKDTree(C).query_ball_point(C, bw, workers=workers)
    unique = np.ones(len(C), dtype=bool)
    for i in range(len(C)):
        if unique[i]:
            unique[near[i]] = False
            unique[i] = True
    centres = C[unique]
    _, labels = cKDTree(centres).query(X, workers=workers)
    return labels

X = np.fromfile(sys.argv[1], dtype='<f4').reshape(-1, 3).astype(np.float64)
bw, mbf, it, workers, reps = float(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5]), int(sys.argv[6]), int(sys.argv[7])
best = float('inf')
for _ in range(reps):
    t = time.perf_counter()
    labels = mean_shift(X, bw, mbf, it, workers)
    best = min(best, time.perf_counter() - t)
labels.astype('<i4').tofile(sys.argv[2])
print(json.dumps({'seconds': best, 'version': 'NumPy ' + np.__version__ + ', SciPy ' + scipy.__version__}))
"#;

/// What a mean-shift peer returned.
#[derive(Debug, Clone, PartialEq)]
pub struct PeerLabels {
    /// Seconds of the call, the best of the repeats.
    pub seconds: f64,
    /// The peer and its version (`scikit-learn 1.9.1`).
    pub version: String,
    /// A label per point (every point is assigned, as `cluster_all=True`).
    pub labels: Vec<i64>,
}

/// A mean-shift peer on `points` with `settings`, `threads`, the best of `repeats` calls,
/// through temp files in `dir`.
pub fn mean_shift(
    peer: MeanShiftPeer,
    points: &[[f32; 3]],
    settings: &MeanShiftSettings,
    threads: PeerThreads,
    repeats: usize,
    dir: &Path,
) -> Result<Peer<PeerLabels>> {
    let path = dir.join("meanshift_points.f32");
    let labels_path = dir.join("meanshift_labels.i32");
    write_f32_points(&path, points)?;
    let _ = std::fs::remove_file(&labels_path);
    let (bw, mbf, it, reps) = (
        settings.bandwidth_m.to_string(),
        settings.min_bin_freq.to_string(),
        settings.max_iter.to_string(),
        repeats.max(1).to_string(),
    );
    let args = [
        path.as_os_str(),
        labels_path.as_os_str(),
        OsStr::new(&bw),
        OsStr::new(&mbf),
        OsStr::new(&it),
        OsStr::new(threads.arg()),
        OsStr::new(&reps),
    ];
    let (script, pip) = match peer {
        MeanShiftPeer::Sklearn => (SKLEARN_SCRIPT, "scikit-learn"),
        MeanShiftPeer::NumPy => (NUMPY_MEAN_SHIFT, "numpy scipy"),
    };
    let out = match run_python(script, &args, pip, threads.env()) {
        Peer::Ran(o) => o,
        Peer::NotInstalled(m) => return Ok(Peer::NotInstalled(m)),
        Peer::Failed(m) => return Ok(Peer::Failed(m)),
        Peer::Skipped => return Ok(Peer::Skipped),
    };
    let v: serde_json::Value = serde_json::from_slice(&out).with_context(|| format!("reading {pip}'s output"))?;
    let Some(labels) = read_i32_labels(&labels_path, points.len())? else {
        return Ok(Peer::Failed(format!("{pip} wrote the wrong number of labels for {} points", points.len())));
    };
    Ok(Peer::Ran(PeerLabels {
        seconds: v["seconds"].as_f64().unwrap_or(f64::NAN),
        version: v["version"].as_str().unwrap_or("?").to_string(),
        labels: labels.into_iter().map(i64::from).collect(),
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

/// Clusters in a labelling (-1 is noise).
pub fn cluster_count(labels: &[i64]) -> usize {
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

impl Open3dPlanes {
    /// Per point, whether some plane took it.
    pub fn inliers(&self) -> Vec<bool> {
        self.labels.iter().map(|&l| l >= 0).collect()
    }
}

/// A plane detector's kind and its inlier distance (`max_point_plane_dist_m` of `hough`,
/// `distance_threshold_m` of `ransac`; 1.2 cm when it has neither), from its resolved
/// parameters: what Open3D is given to compare at the same threshold.
pub fn plane_kind_and_threshold(resolved: &toml::Table) -> (String, f64) {
    let kind = resolved.get("kind").and_then(|k| k.as_str()).unwrap_or("?").to_string();
    let threshold = resolved
        .get(&kind)
        .and_then(|t| t.get("max_point_plane_dist_m").or_else(|| t.get("distance_threshold_m")))
        .and_then(|v| v.as_float())
        .unwrap_or(0.012);
    (kind, threshold)
}

/// Open3D's `segment_plane(threshold, ransac_n=3, iterations)` `n_planes` times, each time on
/// the points no earlier plane took, on `threads` (OpenMP; `None`: every core), through temp
/// files in `dir`.
pub fn open3d_planes(
    points: &[[f32; 3]],
    n_planes: usize,
    threshold_m: f64,
    iterations: u32,
    seed: u64,
    threads: Option<usize>,
    dir: &Path,
) -> Result<Peer<Open3dPlanes>> {
    let path = dir.join("planes_points.f32");
    let labels_path = dir.join("planes_labels.i32");
    write_f32_points(&path, points)?;
    let _ = std::fs::remove_file(&labels_path);
    let (n, t, i, s) =
        (n_planes.to_string(), threshold_m.to_string(), iterations.to_string(), (seed % (1 << 31)).to_string());
    let args =
        [path.as_os_str(), labels_path.as_os_str(), OsStr::new(&n), OsStr::new(&t), OsStr::new(&i), OsStr::new(&s)];
    let out = match run_python(OPEN3D_SCRIPT, &args, "open3d (it needs libusb-1.0-0 on Debian)", threads) {
        Peer::Ran(o) => o,
        Peer::NotInstalled(m) => return Ok(Peer::NotInstalled(m)),
        Peer::Failed(m) => return Ok(Peer::Failed(m)),
        Peer::Skipped => return Ok(Peer::Skipped),
    };
    let v: serde_json::Value = serde_json::from_slice(&out).context("reading Open3D's output")?;
    let Some(labels) = read_i32_labels(&labels_path, points.len())? else {
        return Ok(Peer::Failed(format!("Open3D wrote the wrong number of labels for {} points", points.len())));
    };
    Ok(Peer::Ran(Open3dPlanes {
        seconds: v["seconds"].as_f64().unwrap_or(f64::NAN),
        version: v["version"].as_str().unwrap_or("?").to_string(),
        labels,
    }))
}

/// The slope of `ln(seconds)` against `ln(size)` by least squares: the growth exponent `k`
/// of `seconds ~ size^k`. `None` with fewer than two sizes.
pub fn growth_exponent(points: &[(f64, f64)]) -> Option<f64> {
    let pts: Vec<(f64, f64)> =
        points.iter().filter(|(n, s)| *n > 0.0 && *s > 0.0).map(|(n, s)| (n.ln(), s.ln())).collect();
    if pts.len() < 2 {
        return None;
    }
    let m = pts.len() as f64;
    let (mx, my) = (pts.iter().map(|p| p.0).sum::<f64>() / m, pts.iter().map(|p| p.1).sum::<f64>() / m);
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// How the bench binary was built, for the tables' captions: the Cargo profile and
/// optimisation level of countertop's own crates.
pub fn build_profile() -> String {
    let profile = env!("COUNTERTOP_BUILD_PROFILE");
    let opt = env!("COUNTERTOP_OPT_LEVEL");
    if profile == "release" {
        format!("release build (opt-level {opt})")
    } else {
        format!(
            "dev build (opt-level {opt} for countertop's crates, 2 for dependencies; `cargo run --release -- bench ...` for figures to report)"
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn growth_exponent_by_hand() {
        let sq: Vec<(f64, f64)> = [1e3, 1e4, 1e5].iter().map(|&n| (n, 2e-6 * n * n)).collect();
        assert!((growth_exponent(&sq).unwrap() - 2.0).abs() < 1e-9);
        // 1 s, then 10 s at 10x the size and 100 s at 100x: linear.
        assert!((growth_exponent(&[(1.0, 1.0), (10.0, 10.0), (100.0, 100.0)]).unwrap() - 1.0).abs() < 1e-9);
        assert_eq!(growth_exponent(&[(5.0, 1.0)]), None);
    }

    #[test]
    fn a_missing_module_is_reported_not_installed() {
        let r = run_python(
            "import sys\ntry:\n    import countertop_no_such_module\nexcept ImportError as e:\n    print(e, file=sys.stderr)\n    sys.exit(3)\n",
            &[],
            "countertop-no-such-module",
            Some(1),
        );
        match r {
            Peer::NotInstalled(m) => assert!(m.contains("pip install countertop-no-such-module"), "{m}"),
            Peer::Ran(_) | Peer::Failed(_) | Peer::Skipped => panic!("expected NotInstalled, got {r:?}"),
        }
    }

    #[test]
    fn small_clusters_by_hand() {
        assert_eq!(drop_small_clusters(&[0, 0, 1, 2, 2, 2], 2), vec![0, 0, -1, 2, 2, 2]);
        assert_eq!(cluster_count(&[0, 0, -1, 2, 2, 2]), 2);
    }

    #[test]
    fn both_peers_agree_with_our_mean_shift_on_three_blobs() {
        // Three tight blobs 1 m apart, one of 5 points: all three implementations find the
        // same clusters (the small blob as noise once min_points = 10 is applied). Skipped
        // (with a message) where a peer is not installed.
        let mut pts = Vec::new();
        for i in 0..50 {
            let d = 0.001 * (i % 7) as f32;
            pts.push([d, 0.002 * (i % 5) as f32, 0.0]);
            pts.push([1.0 + d, 0.0, 0.001 * (i % 3) as f32]);
        }
        for i in 0..5 {
            pts.push([0.0, 1.0 + 0.001 * i as f32, 0.0]);
        }
        let reg = countertop_runner::builtin_registry();
        let t: toml::Table = toml::from_str("kind = \"mean_shift\"\nmin_bin_freq = 1\nmin_points = 10").unwrap();
        let ms = reg.clusterers.build("clusterer", &toml::Value::Table(t)).unwrap();
        let ours: Vec<i64> = ms
            .plugin
            .cluster(
                &countertop_core::PointCloud::from_positions(pts.clone()),
                0.05,
                &countertop_traits::Context::new(0),
            )
            .unwrap()
            .iter()
            .map(|l| l.map_or(-1, |v| v as i64))
            .collect();
        assert_eq!(cluster_count(&ours), 2);
        let dir = tempfile::tempdir().unwrap();
        let settings = MeanShiftSettings { bandwidth_m: 0.05, min_bin_freq: 1, max_iter: 300 };
        for peer in [MeanShiftPeer::Sklearn, MeanShiftPeer::NumPy] {
            match mean_shift(peer, &pts, &settings, PeerThreads::One, 1, dir.path()).unwrap() {
                Peer::Ran(r) => {
                    assert_eq!(cluster_count(&r.labels), 3, "{peer:?}");
                    let theirs = drop_small_clusters(&r.labels, 10);
                    assert_eq!(crate::adjusted_rand_index(&ours, &theirs), 1.0, "{peer:?}");
                }
                Peer::NotInstalled(m) => eprintln!("{peer:?} not installed, comparison skipped: {m}"),
                other => panic!("{peer:?}: {other:?}"),
            }
        }
    }
}
