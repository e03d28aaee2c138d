//! `countertop bench meanshift`: our mean shift against two peers over a range of input
//! sizes, with the growth exponent of each side.
//!
//! The points are a `small` kitchen fused as the experiment file fuses it, with the largest
//! half of its planes removed (the level the pipeline clusters first). Below that level's
//! size a contiguous piece of it is taken (its points in order of x), above it copies of it
//! are laid side by side 1 m apart: every size has the same density, so a linear
//! implementation takes time in proportion to the size.
//!
//! Both sides use the pipeline's parameters (the experiment file's `[clusterer]` built as
//! `mean_shift`: `min_bin_freq`, `min_points`, `max_iterations`). The peers are a vectorised
//! NumPy/SciPy mean shift of the same algorithm and scikit-learn's `MeanShift`, each on one
//! thread and on every core, like ours; scikit-learn only up to `--sklearn-max-points` (its
//! time grows past minutes). Each side's time is the best of 3 calls up to 20 000 points,
//! of one call above.

use crate::adjusted_rand_index;
use crate::peers::{
    MeanShiftPeer, MeanShiftSettings, Peer, PeerLabels, PeerThreads, build_profile, cluster_count, drop_small_clusters,
    growth_exponent, mean_shift, pipeline_mean_shift, timed,
};
use anyhow::{Context as _, Result, bail};
use countertop_core::PointCloud;
use countertop_traits::{Context, Registry};
use std::path::PathBuf;

/// Options of `countertop bench meanshift`.
#[derive(Debug, Clone)]
pub struct MeanshiftBenchArgs {
    /// Input sizes (points).
    pub sizes: Vec<usize>,
    /// Bandwidth (metres).
    pub bandwidth_m: f64,
    /// The experiment file whose `[fusion]`, `[planes]` and `[clusterer]` are used.
    pub experiment: PathBuf,
    /// scikit-learn runs up to this size.
    pub sklearn_max_points: usize,
    /// Ours only.
    pub skip_peers: bool,
}

/// Gap between the copies of the level (metres): beyond any bandwidth the pipeline uses (at
/// most 16 cm), and small enough that coordinates keep f32's precision.
const TILE_GAP_M: f32 = 1.0;
/// Sizes up to this are timed as the best of [`REPEATS_SMALL`] calls.
const SMALL: usize = 20_000;
const REPEATS_SMALL: usize = 3;

/// `n` points of `level` at its density: the first `n` in order of x when it has that many;
/// otherwise whole copies side by side, [`TILE_GAP_M`] apart in rows of ten along x, the last
/// one partial.
pub fn sized_cloud(level: &[[f32; 3]], n: usize) -> Vec<[f32; 3]> {
    if level.is_empty() {
        return Vec::new();
    }
    let mut sorted = level.to_vec();
    sorted.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])).then(a[2].total_cmp(&b[2])));
    let width = sorted[sorted.len() - 1][0] - sorted[0][0];
    let (lo_y, hi_y) = sorted.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), p| (a.min(p[1]), b.max(p[1])));
    let depth = hi_y - lo_y;
    let mut out = Vec::with_capacity(n);
    let mut copy = 0;
    while out.len() < n {
        // Rows of ten copies, so that coordinates stay small (f32).
        let dx = (copy % 10) as f32 * (width + TILE_GAP_M);
        let dy = (copy / 10) as f32 * (depth + TILE_GAP_M);
        let take = (n - out.len()).min(sorted.len());
        out.extend(sorted[..take].iter().map(|p| [p[0] + dx, p[1] + dy, p[2]]));
        copy += 1;
    }
    out
}

/// One side's time at one size.
#[derive(Debug, Clone, Default)]
struct Times {
    one: Option<f64>,
    all: Option<f64>,
}

/// Run the benchmark and print its table.
pub fn bench_meanshift(registry: &Registry, args: &MeanshiftBenchArgs) -> Result<()> {
    if args.sizes.is_empty() {
        bail!("--sizes: expected at least one size");
    }
    if !(args.bandwidth_m > 0.0 && args.bandwidth_m.is_finite()) {
        bail!("--bandwidth-m {}: expected a positive number of metres", args.bandwidth_m);
    }
    let k = crate::bench_proposals::fused_kitchen(registry, &args.experiment, 0)?;
    let ctx = Context::new(k.seed);
    let found = k.plan.planes.plugin.detect(&k.cloud, &ctx)?;
    let kept = countertop_pipeline::proposals::removal_level(k.cloud.len(), &found, 0.5);
    let level = k.cloud.select(&kept)?;
    let (ms, pms) = pipeline_mean_shift(registry, &k.plan.file.clusterer, &args.experiment)?;
    let (min_bin_freq, min_points, max_iter) = (pms.min_bin_freq, pms.min_points, pms.max_iter);
    let settings = MeanShiftSettings { bandwidth_m: args.bandwidth_m, min_bin_freq, max_iter };
    let threads = rayon::current_num_threads();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let dir = tempfile::tempdir().context("creating a temporary folder for the peers' data")?;

    let mut rows = Vec::new();
    let (mut ours_t, mut np_t, mut sk_t) = (Vec::new(), Vec::new(), Vec::new());
    let mut versions: Vec<String> = Vec::new();
    let mut sk_jobs: Vec<String> = Vec::new();
    for &n in &args.sizes {
        let pts = sized_cloud(&level.positions_m, n);
        let cloud = PointCloud::from_positions(pts);
        let reps = if n <= SMALL { REPEATS_SMALL } else { 1 };
        eprintln!("{n} points: ours ...");
        let run = || -> Result<(Vec<i64>, f64)> {
            let mut best = f64::INFINITY;
            let mut labels = Vec::new();
            for _ in 0..reps {
                let (l, t) = timed(|| ms.plugin.cluster(&cloud, args.bandwidth_m as f32, &ctx));
                best = best.min(t);
                labels = l?.iter().map(|l| l.map_or(-1, |v| v as i64)).collect();
            }
            Ok((labels, best))
        };
        let (labels, ours_1) = one.install(run)?;
        let (_, ours_all) = run()?;
        let ours = Times { one: Some(ours_1), all: Some(ours_all) };
        let peer = |which: MeanShiftPeer, t: PeerThreads| -> Result<Peer<PeerLabels>> {
            if args.skip_peers || (which == MeanShiftPeer::Sklearn && n > args.sklearn_max_points) {
                return Ok(Peer::Skipped);
            }
            eprintln!("{n} points: {which:?}, {} ...", t.describe());
            mean_shift(which, &cloud.positions_m, &settings, t, reps, dir.path())
        };
        let (np1, np_all) =
            (peer(MeanShiftPeer::NumPy, PeerThreads::One)?, peer(MeanShiftPeer::NumPy, PeerThreads::All)?);
        let (sk1, sk_all) =
            (peer(MeanShiftPeer::Sklearn, PeerThreads::One)?, peer(MeanShiftPeer::Sklearn, PeerThreads::All)?);
        for p in [&np1, &np_all, &sk1, &sk_all] {
            match p {
                Peer::Ran(r) if !versions.contains(&r.version) => versions.push(r.version.clone()),
                Peer::NotInstalled(m) | Peer::Failed(m) if !versions.contains(m) => versions.push(m.clone()),
                _ => {}
            }
        }
        let np = Times { one: np1.ran().map(|r| r.seconds), all: np_all.ran().map(|r| r.seconds) };
        let sk = Times { one: sk1.ran().map(|r| r.seconds), all: sk_all.ran().map(|r| r.seconds) };
        let ari = |p: Option<&PeerLabels>| {
            p.map_or("-".to_string(), |r| {
                format!("{:.4}", adjusted_rand_index(&labels, &drop_small_clusters(&r.labels, min_points)))
            })
        };
        // scikit-learn at its best: the faster of n_jobs=1 and n_jobs=-1.
        let sk_best = Peer::faster(&sk1, &sk_all);
        if let Some((jobs, _)) = sk_best {
            sk_jobs.push(format!("{n}: n_jobs={}", jobs.jobs()));
        }
        let s = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
        let x = |peer: Option<f64>, ours: Option<f64>| match (peer, ours) {
            (Some(p), Some(o)) => format!("{:.1}x", p / o),
            _ => "-".to_string(),
        };
        let best = |t: &Times| match (t.one, t.all) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        rows.push(format!(
            "| {n} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            cluster_count(&labels),
            s(ours.one),
            s(ours.all),
            s(np.one),
            s(np.all),
            s(sk.one),
            s(sk.all),
            x(np.one, ours.one),
            x(best(&np), best(&ours)),
            x(sk_best.map(|b| b.1.seconds), best(&ours)),
            ari(np_all.ran()),
            ari(sk_best.map(|b| b.1)),
        ));
        ours_t.push((n, ours));
        np_t.push((n, np));
        sk_t.push((n, Times { one: sk_best.map(|b| b.1.seconds), all: None }));
    }
    let exp = |t: &[(usize, Times)], f: fn(&Times) -> Option<f64>| {
        let pts: Vec<(f64, f64)> = t.iter().filter_map(|(n, t)| f(t).map(|s| (*n as f64, s))).collect();
        growth_exponent(&pts).map_or("-".to_string(), |e| format!("N^{e:.2}"))
    };
    println!(
        "Mean shift, flat kernel, bin seeding, bandwidth {} cm, min_bin_freq {min_bin_freq}, min_points {min_points}, max_iterations {max_iter}{} ({}'s [clusterer]); points: {} with the largest half of its {} planes removed ({} points), a piece of it below that size and copies side by side above; {}; {threads} threads; seconds, best of {REPEATS_SMALL} up to {SMALL} points",
        100.0 * args.bandwidth_m,
        pms.factor_note(),
        args.experiment.display(),
        k.scene.name,
        found.len(),
        level.len(),
        build_profile(),
    );
    println!(
        "| points | clusters | ours, 1 thread | ours, {threads} threads | NumPy/SciPy, 1 thread | NumPy/SciPy, {threads} threads | scikit-learn, n_jobs=1 | scikit-learn, n_jobs=-1 | NumPy / ours, 1 thread | NumPy / ours, each at its best | scikit-learn / ours, each at its best | ARI vs NumPy | ARI vs scikit-learn |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in &rows {
        println!("{r}");
    }
    println!(
        "| growth | | {} | {} | {} | {} | {} | | | | | | |",
        exp(&ours_t, |t| t.one),
        exp(&ours_t, |t| t.all),
        exp(&np_t, |t| t.one),
        exp(&np_t, |t| t.all),
        exp(&sk_t, |t| t.one),
    );
    println!();
    println!(
        "Peers: {}. scikit-learn's faster setting: {}. At its best: each side's faster of 1 thread and all. Growth: the least-squares slope of log time on log points (scikit-learn's at its best).",
        if versions.is_empty() { "skipped".to_string() } else { versions.join("; ") },
        if sk_jobs.is_empty() { "-".to_string() } else { sk_jobs.join(", ") }
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sized_clouds_keep_the_density() {
        let level: Vec<[f32; 3]> = (0..10).map(|i| [i as f32 * 0.01, 0.0, 0.0]).rev().collect();
        // A piece: the first points in order of x.
        let piece = sized_cloud(&level, 4);
        assert_eq!(piece, vec![[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.02, 0.0, 0.0], [0.03, 0.0, 0.0]]);
        // Copies: 25 points are two whole copies and half of a third, each 1 m past the last.
        let big = sized_cloud(&level, 25);
        assert_eq!(big.len(), 25);
        assert!((big[10][0] - (0.09 + TILE_GAP_M)).abs() < 1e-5, "{:?}", big[10]);
        assert!((big[20][0] - 2.0 * (0.09 + TILE_GAP_M)).abs() < 1e-5, "{:?}", big[20]);
        assert!(sized_cloud(&[], 5).is_empty());
    }
}
