//! Benchmark of the hmp_svm classifier: HMP feature extraction (patches/s) at the paper's
//! architecture, and one-against-the-rest linear SVM fit times on the same HMP features for
//! linfa-svm (dense N x N kernel), our dual coordinate descent, and scikit-learn's LinearSVC
//! (liblinear, dual=True), all in this run.
//!
//! `cargo run --release -p countertop-plugin-hmp-svm --example bench_hmp [MAX_N] [LINFA_MAX_N]`
//! (defaults 20000 and 4000). Needs python3 with scikit-learn for the LinearSVC column.

use countertop_core::Rgb8Image;
use countertop_plugin_hmp_svm::hmp::{Hmp, HmpConfig, prepare};
use countertop_plugin_hmp_svm::rng::{Rng, normal};
use countertop_plugin_hmp_svm::svm::{DcdOptions, LinearModel, Loss, one_vs_rest};
use countertop_plugin_hmp_svm::{HmpSvm, HmpSvmParams};
use std::io::Write;
use std::process::Command;
use std::time::Instant;

/// Four texture classes (horizontal, vertical stripes, checkerboard, smooth blobs), as in the
/// crate's tests, with random size, period, phase, colours and noise.
fn texture(label: usize, rng: &mut Rng) -> Rgb8Image {
    let w = 40 + rng.below(40) as u32;
    let h = 40 + rng.below(40) as u32;
    let period = 5.0 + 8.0 * rng.uniform();
    let (px, py) = (rng.uniform() * period, rng.uniform() * period);
    let c0: [f64; 3] = [0, 1, 2].map(|_| 40.0 + 80.0 * rng.uniform());
    let c1: [f64; 3] = [0, 1, 2].map(|_| 120.0 + 100.0 * rng.uniform());
    let blobs: Vec<(f64, f64, f64)> =
        (0..6).map(|_| (rng.uniform() * w as f64, rng.uniform() * h as f64, 40.0 * rng.uniform())).collect();
    let mut img = Rgb8Image::new(w, h);
    for j in 0..h {
        for i in 0..w {
            let (x, y) = (i as f64 + px, j as f64 + py);
            let on = |t: f64| (t / period).floor() as i64 % 2 == 0;
            let t = match label {
                0 => on(y) as u8 as f64,
                1 => on(x) as u8 as f64,
                2 => (on(x) ^ on(y)) as u8 as f64,
                _ => blobs
                    .iter()
                    .map(|&(bx, by, r)| {
                        (-((i as f64 - bx).powi(2) + (j as f64 - by).powi(2)) / (2.0 * (r + 4.0).powi(2))).exp()
                    })
                    .sum::<f64>()
                    .min(1.0),
            };
            // Heavy pixel noise so that the SVM problem is not trivially separable.
            let rgb = [0, 1, 2].map(|c| (c0[c] + t * (c1[c] - c0[c]) + 40.0 * normal(rng)).clamp(0.0, 255.0) as u8);
            img.put(i, j, rgb);
        }
    }
    img
}

fn config_of(patch_size: u32) -> HmpConfig {
    let c =
        HmpSvm::new("bench", HmpSvmParams { patch_size, ..HmpSvmParams::default() }).unwrap_or_else(|e| panic!("{e}"));
    let p = c.params();
    HmpConfig {
        patch_size: p.patch_size as usize,
        channels: vec![countertop_plugin_hmp_svm::Channel::Gray, countertop_plugin_hmp_svm::Channel::Rgb],
        l1_patch: p.layer1_patch as usize,
        l1_atoms: p.layer1_atoms as usize,
        l1_sparsity: p.layer1_sparsity as usize,
        l1_pool: p.layer1_pool as usize,
        l2_patch: p.layer2_patch as usize,
        l2_atoms: p.layer2_atoms as usize,
        l2_sparsity: p.layer2_sparsity as usize,
        l2_norm_floor: p.layer2_norm_floor,
        pyramid: p.pyramid.iter().map(|&l| l as usize).collect(),
        ksvd_iterations: p.ksvd_iterations as usize,
        ksvd_samples: p.ksvd_samples as usize,
        dictionary_images: p.dictionary_images as usize,
    }
}

fn accuracy(models: &[LinearModel], x: &[f32], dim: usize, labels: &[usize]) -> f64 {
    let ok = labels
        .iter()
        .enumerate()
        .filter(|&(i, &l)| {
            let row = &x[i * dim..(i + 1) * dim];
            let best =
                models.iter().enumerate().max_by(|a, b| a.1.decision(row).total_cmp(&b.1.decision(row))).map(|p| p.0);
            best == Some(l)
        })
        .count();
    ok as f64 / labels.len() as f64
}

/// scikit-learn's LinearSVC fit time (seconds) and training accuracy on the first `n` rows.
fn sklearn(path: &std::path::Path, n: usize, dim: usize, c: f64, tol: f64) -> Result<(f64, f64), String> {
    let script = r#"
import sys, time
import numpy as np
from sklearn.svm import LinearSVC
path, n, dim, c, tol = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])
a = np.fromfile(path, dtype=np.float32).reshape(-1, dim + 1)[:n]
y, x = a[:, 0].astype(np.int64), np.ascontiguousarray(a[:, 1:], dtype=np.float64)
m = LinearSVC(C=c, loss="hinge", dual=True, tol=tol, max_iter=1000)
t = time.perf_counter()
import warnings
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    m.fit(x, y)
dt = time.perf_counter() - t
print(dt, (m.predict(x) == y).mean())
"#;
    let out = Command::new("python3")
        .args([
            "-c",
            script,
            &path.display().to_string(),
            &n.to_string(),
            &dim.to_string(),
            &c.to_string(),
            &tol.to_string(),
        ])
        .output()
        .map_err(|e| format!("python3: {e}"))?;
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("failed").to_string());
    }
    let s = String::from_utf8_lossy(&out.stdout);
    let v: Vec<f64> = s.split_whitespace().filter_map(|t| t.parse().ok()).collect();
    if v.len() == 2 { Ok((v[0], v[1])) } else { Err(format!("unexpected output {s}")) }
}

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let max_n = args.first().copied().unwrap_or(20_000);
    let linfa_max = args.get(1).copied().unwrap_or(4000);
    let threads = rayon::current_num_threads();
    println!("hmp_svm benchmark, {threads} rayon threads");

    // 1. Feature extraction at the paper's architecture (patch 64, 75 / 150 atoms, gray + RGB).
    let mut rng = Rng::seeded(1);
    let n_dict = 200;
    let imgs: Vec<Rgb8Image> = (0..n_dict).map(|i| texture(i % 4, &mut rng)).collect();
    println!(
        "\n## HMP features (gray + RGB, layer 1: 5x5, 75 atoms, T=4, pool 4x4; layer 2: 4x4, 150 atoms, T=10; pyramid 1,2,3)"
    );
    println!(
        "| patch size | feature dim | dictionaries (s, {n_dict} patches) | extraction patches/s | per patch (ms) |"
    );
    println!("|---|---|---|---|---|");
    for size in [64u32, 32] {
        let cfg = config_of(size);
        let planes: Vec<_> =
            imgs.iter().map(|im| prepare(im, size as usize).unwrap_or_else(|e| panic!("{e}"))).collect();
        let t = Instant::now();
        let hmp = Hmp::learn(cfg.clone(), &planes, 3).unwrap_or_else(|e| panic!("{e}"));
        let t_dict = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let f = hmp.features_all(&planes);
        let dt = t.elapsed().as_secs_f64();
        assert_eq!(f.len(), n_dict * cfg.feature_dim());
        println!(
            "| {size} | {} | {t_dict:.1} | {:.1} | {:.1} |",
            cfg.feature_dim(),
            n_dict as f64 / dt,
            1000.0 * dt / n_dict as f64 * threads as f64
        );
    }
    println!("(per patch = wall time x threads: single-thread cost)");

    // 2. SVM fits on HMP features. The feature length (6300) does not depend on the patch
    //    size, so the SVM problems use patch 32 features to keep the extraction short.
    let size = 32u32;
    let cfg = config_of(size);
    let dim = cfg.feature_dim();
    let planes: Vec<_> = imgs.iter().map(|im| prepare(im, size as usize).unwrap_or_else(|e| panic!("{e}"))).collect();
    let hmp = Hmp::learn(cfg, &planes, 3).unwrap_or_else(|e| panic!("{e}"));
    let t = Instant::now();
    let mut rng = Rng::seeded(2);
    let labels: Vec<usize> = (0..max_n).map(|i| i % 4).collect();
    let mut x = Vec::with_capacity(max_n * dim);
    for chunk in labels.chunks(1000) {
        let images: Vec<Rgb8Image> = chunk.iter().map(|&l| texture(l, &mut rng)).collect();
        let refs: Vec<&Rgb8Image> = images.iter().collect();
        x.extend(hmp.features_of_images(&refs).unwrap_or_else(|e| panic!("{e:?}")));
    }
    println!(
        "\n{max_n} training patches of 4 classes, features (patch {size}, dim {dim}) in {:.1} s",
        t.elapsed().as_secs_f64()
    );
    let path = std::env::temp_dir().join(format!("bench_hmp_{}.f32", std::process::id()));
    {
        let mut f = std::io::BufWriter::new(std::fs::File::create(&path).unwrap_or_else(|e| panic!("{e}")));
        for (i, &l) in labels.iter().enumerate() {
            let mut row = vec![l as f32];
            row.extend_from_slice(&x[i * dim..(i + 1) * dim]);
            for v in row {
                f.write_all(&v.to_le_bytes()).unwrap_or_else(|e| panic!("{e}"));
            }
        }
    }
    let (c, tol) = (10.0, 1e-3);
    println!("\n## One-vs-rest linear SVM fit, 4 classes, C = {c}, hinge loss, tolerance {tol}");
    println!(
        "| N | linfa-svm (s) | DCD (s) | LinearSVC (s) | linfa / DCD | LinearSVC / DCD | train acc linfa / DCD / LinearSVC | DCD passes |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let mut ns: Vec<usize> = [1000, 2000, 4000, 8000, 20000].into_iter().filter(|&n| n <= max_n).collect();
    if ns.last() != Some(&max_n) {
        ns.push(max_n);
    }
    for n in ns {
        let xs = &x[..n * dim];
        let ls = &labels[..n];
        let opts = DcdOptions { c, loss: Loss::Hinge, tolerance: tol, max_iterations: 1000, seed: 4 };
        let (linfa_t, linfa_acc) = if n <= linfa_max {
            let t = Instant::now();
            let (m, _) = one_vs_rest(xs, dim, ls, 4, true, &opts).unwrap_or_else(|e| panic!("{e}"));
            let dt = t.elapsed().as_secs_f64();
            (Some(dt), Some(accuracy(&m, xs, dim, ls)))
        } else {
            (None, None)
        };
        let t = Instant::now();
        let (m, outs) = one_vs_rest(xs, dim, ls, 4, false, &opts).unwrap_or_else(|e| panic!("{e}"));
        let dcd_t = t.elapsed().as_secs_f64();
        let dcd_acc = accuracy(&m, xs, dim, ls);
        let passes: Vec<String> = outs.iter().flatten().map(|o| o.iterations.to_string()).collect();
        let sk = sklearn(&path, n, dim, c, tol);
        let f = |v: Option<f64>| v.map_or_else(|| "skipped".to_string(), |v| format!("{v:.2}"));
        let sk_t = sk.as_ref().ok().map(|p| p.0);
        let sk_acc = sk.as_ref().ok().map(|p| p.1);
        println!(
            "| {n} | {} | {dcd_t:.2} | {} | {} | {} | {} / {dcd_acc:.3} / {} | {} |",
            if linfa_t.is_some() { f(linfa_t) } else { format!("skipped (> {linfa_max}: N^2 kernel)") },
            match &sk {
                Ok(p) => format!("{:.2}", p.0),
                Err(e) => format!("n/a ({e})"),
            },
            linfa_t.map_or_else(|| "-".into(), |v| format!("{:.1}x", v / dcd_t)),
            sk_t.map_or_else(|| "-".into(), |v| format!("{:.2}x", v / dcd_t)),
            linfa_acc.map_or_else(|| "-".into(), |v| format!("{v:.3}")),
            sk_acc.map_or_else(|| "-".into(), |v| format!("{v:.3}")),
            passes.join(",")
        );
    }
    let _ = std::fs::remove_file(&path);
    println!(
        "\nDCD fits the 4 classes in parallel on {threads} threads; LinearSVC (liblinear) fits them one after another on one."
    );
}
