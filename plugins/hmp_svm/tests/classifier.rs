//! The whole classifier on synthetic textures, its contract, and DCD against scikit-learn.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use countertop_core::{ClassSet, ObjectClass, Rgb8Image};
use countertop_plugin_hmp_svm::rng::{Rng, normal};
use countertop_plugin_hmp_svm::svm::{DcdOptions, Loss, dcd};
use countertop_plugin_hmp_svm::{HmpSvm, HmpSvmParams, Solver};
use countertop_traits::{Classifier, Context, Patch, Registry};
use std::io::Write;
use std::process::{Command, Stdio};

/// A small, fast architecture (the paper's defaults are exercised by the benchmark).
fn small_params() -> HmpSvmParams {
    HmpSvmParams {
        patch_size: 32,
        layer1_atoms: 24,
        layer2_atoms: 48,
        ksvd_iterations: 4,
        ksvd_samples: 3000,
        dictionary_images: 60,
        ..HmpSvmParams::default()
    }
}

fn classes(n: usize) -> ClassSet {
    ClassSet {
        classes: (0..n)
            .map(|i| ObjectClass { name: format!("texture_{i}"), evaluated: true, transparent: false })
            .collect(),
    }
}

/// Class 0: horizontal stripes, 1: vertical stripes, 2: checkerboard, 3 (background): smooth
/// noise. Random size, period, phase, colours and pixel noise.
fn texture(label: usize, rng: &mut Rng) -> Rgb8Image {
    let w = 36 + rng.below(30) as u32;
    let h = 36 + rng.below(30) as u32;
    let period = 6.0 + 6.0 * rng.uniform();
    let (px, py) = (rng.uniform() * period, rng.uniform() * period);
    let c0: [f64; 3] = [0, 1, 2].map(|_| 40.0 + 80.0 * rng.uniform());
    let c1: [f64; 3] = [0, 1, 2].map(|_| 140.0 + 80.0 * rng.uniform());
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
                _ => {
                    let v: f64 = blobs
                        .iter()
                        .map(|&(bx, by, r)| {
                            (-((i as f64 - bx).powi(2) + (j as f64 - by).powi(2)) / (2.0 * (r + 4.0).powi(2))).exp()
                        })
                        .sum();
                    v.min(1.0)
                }
            };
            let rgb = [0, 1, 2].map(|c| (c0[c] + t * (c1[c] - c0[c]) + 8.0 * normal(rng)).clamp(0.0, 255.0) as u8);
            img.put(i, j, rgb);
        }
    }
    img
}

fn dataset(per_label: usize, labels: usize, seed: u64) -> Vec<Patch> {
    let mut rng = Rng::seeded(seed);
    (0..per_label * labels).map(|i| Patch { image: texture(i % labels, &mut rng), label: i % labels }).collect()
}

fn argmax(v: &[f32]) -> usize {
    v.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|p| p.0).unwrap()
}

fn accuracy(c: &HmpSvm, test: &[Patch]) -> f64 {
    let images: Vec<Rgb8Image> = test.iter().map(|p| p.image.clone()).collect();
    let scores = c.score(&images).unwrap();
    assert_eq!(scores.len(), test.len());
    assert!(scores.iter().all(|s| s.len() == 4));
    scores.iter().zip(test).filter(|(s, p)| argmax(s) == p.label).count() as f64 / test.len() as f64
}

#[test]
fn separates_three_textures_and_background_with_both_solvers() {
    let cs = classes(3);
    let train = dataset(25, 4, 1);
    let test = dataset(20, 4, 2);
    for solver in [Solver::Dcd, Solver::Linfa] {
        let mut c = HmpSvm::new("classifier", HmpSvmParams { solver, ..small_params() }).unwrap();
        c.fit(&cs, &train, &Context::new(9)).unwrap();
        let report = c.last_fit().unwrap().clone();
        assert_eq!(report.solver, if solver == Solver::Dcd { "dcd" } else { "linfa" });
        assert_eq!(report.feature_dim, 2 * (24 + 48) * 14);
        let acc = accuracy(&c, &test);
        assert!(acc >= 0.9, "{solver:?}: held-out accuracy {acc}");
    }
}

#[test]
fn same_seed_same_scores_other_seed_other_dictionaries() {
    let cs = classes(3);
    let train = dataset(6, 4, 3);
    let test: Vec<Rgb8Image> = dataset(2, 4, 4).into_iter().map(|p| p.image).collect();
    let params = HmpSvmParams { ksvd_samples: 800, ksvd_iterations: 2, ..small_params() };
    let run = |seed: u64| {
        let mut c = HmpSvm::new("classifier", params.clone()).unwrap();
        c.fit(&cs, &train, &Context::new(seed)).unwrap();
        (c.score(&test).unwrap(), c.hmp().unwrap().dicts[0].l1.data.clone())
    };
    let (a, da) = run(5);
    let (b, db) = run(5);
    assert_eq!(a, b);
    assert_eq!(da, db);
    let (_, dc) = run(6);
    assert_ne!(da, dc);
}

#[test]
fn auto_picks_the_solver_by_size() {
    let c = HmpSvm::new("classifier", HmpSvmParams { auto_threshold: 100, ..small_params() }).unwrap();
    assert!(c.uses_linfa(99));
    assert!(!c.uses_linfa(100));
}

#[test]
fn contract_errors() {
    let cs = classes(3);
    let c = HmpSvm::new("classifier", small_params()).unwrap();
    let err = c.score(&[Rgb8Image::new(8, 8)]).unwrap_err().to_string();
    assert!(err.contains("before fit"), "{err}");
    let mut c = HmpSvm::new("classifier", small_params()).unwrap();
    assert!(c.fit(&cs, &[], &Context::new(0)).is_err());
    let bad_label = vec![Patch { image: Rgb8Image::new(8, 8), label: 4 }];
    let err = c.fit(&cs, &bad_label, &Context::new(0)).unwrap_err().to_string();
    assert!(err.contains("label 4"), "{err}");
    let empty = vec![Patch { image: Rgb8Image::new(0, 5), label: 0 }];
    let err = c.fit(&cs, &empty, &Context::new(0)).unwrap_err().to_string();
    assert!(err.contains("patch 0") && err.contains("empty"), "{err}");
}

#[test]
fn invalid_params_name_the_field() {
    let field = |p: HmpSvmParams| HmpSvm::new("classifier", p).unwrap_err().field().to_string();
    let d = HmpSvmParams::default;
    assert_eq!(field(HmpSvmParams { c: 0.0, ..d() }), "classifier.c");
    assert_eq!(field(HmpSvmParams { tolerance: -1.0, ..d() }), "classifier.tolerance");
    assert_eq!(field(HmpSvmParams { patch_size: 20, ..d() }), "classifier.patch_size");
    assert_eq!(field(HmpSvmParams { layer1_sparsity: 80, ..d() }), "classifier.layer1_sparsity");
    assert_eq!(field(HmpSvmParams { layer2_atoms: 0, ..d() }), "classifier.layer2_atoms");
    assert_eq!(field(HmpSvmParams { pyramid: vec![], ..d() }), "classifier.pyramid");
    assert_eq!(field(HmpSvmParams { pyramid: vec![1, 0], ..d() }), "classifier.pyramid.1");
    assert_eq!(field(HmpSvmParams { gray: false, rgb: false, ..d() }), "classifier.rgb");
    assert_eq!(field(HmpSvmParams { ksvd_samples: 10, ..d() }), "classifier.ksvd_samples");
    assert_eq!(field(HmpSvmParams { max_iterations: 0, ..d() }), "classifier.max_iterations");
    // The smallest patch the defaults allow is 28 pixels.
    assert!(HmpSvm::new("classifier", HmpSvmParams { patch_size: 28, ..d() }).is_ok());
    assert!(HmpSvm::new("classifier", HmpSvmParams { patch_size: 27, ..d() }).is_err());
}

#[test]
fn registered_and_parsed_from_toml() {
    let mut r = Registry::default();
    countertop_plugin_hmp_svm::register(&mut r);
    let ok: toml::Value =
        toml::from_str("kind = \"hmp_svm\"\nsolver = \"dcd\"\nc = 2.5\nloss = \"squared_hinge\"").unwrap();
    let built = r.classifiers.build("classifier", &ok).unwrap();
    assert_eq!(built.plugin.name(), "hmp_svm");
    let typo: toml::Value = toml::from_str("kind = \"hmp_svm\"\nsolvr = \"dcd\"").unwrap();
    assert_eq!(r.classifiers.build("classifier", &typo).err().unwrap().field(), "classifier.solvr");
    let bad: toml::Value = toml::from_str("kind = \"hmp_svm\"\nsolver = \"smo\"").unwrap();
    assert_eq!(r.classifiers.build("classifier", &bad).err().unwrap().field(), "classifier.solver");
}

/// Decision values of scikit-learn's LinearSVC(dual=True) on the problem, via python3.
fn sklearn_decisions(x: &[f32], dim: usize, y: &[f64], c: f64, loss: &str) -> Vec<f64> {
    let script = r#"
import sys
try:
    import numpy as np
    from sklearn.svm import LinearSVC
except ImportError as e:
    sys.exit("scikit-learn is missing (%s): python3 -m pip install scikit-learn, as scripts/setup.sh does" % e)
c, loss = float(sys.argv[1]), sys.argv[2]
rows = [list(map(float, l.split())) for l in sys.stdin if l.strip()]
a = np.array(rows)
y, x = a[:, 0], a[:, 1:]
m = LinearSVC(C=c, loss=loss, dual=True, tol=1e-10, max_iter=10000000, fit_intercept=True, intercept_scaling=1.0)
m.fit(x, y)
for v in m.decision_function(x):
    print(repr(float(v)))
"#;
    let mut child = Command::new("python3")
        .args(["-c", script, &c.to_string(), loss])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 is needed for this test (scripts/setup.sh installs scikit-learn for it)");
    {
        let mut stdin = child.stdin.take().unwrap();
        for (i, &yi) in y.iter().enumerate() {
            let row: Vec<String> = x[i * dim..(i + 1) * dim].iter().map(|&v| format!("{:e}", v as f64)).collect();
            writeln!(stdin, "{} {}", yi, row.join(" ")).unwrap();
        }
    }
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "python3 / scikit-learn failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap().lines().map(|l| l.parse().unwrap()).collect()
}

#[test]
fn dcd_matches_sklearn_linear_svc() {
    let mut rng = Rng::seeded(42);
    let (n, dim) = (300, 12);
    let truth: Vec<f64> = (0..dim).map(|_| normal(&mut rng)).collect();
    let x: Vec<f32> = (0..n * dim).map(|_| normal(&mut rng) as f32).collect();
    let y: Vec<f64> = (0..n)
        .map(|i| {
            let s: f64 = truth.iter().zip(&x[i * dim..(i + 1) * dim]).map(|(a, &b)| a * b as f64).sum();
            if s + 0.8 * normal(&mut rng) + 0.3 > 0.0 { 1.0 } else { -1.0 }
        })
        .collect();
    for (loss, name) in [(Loss::Hinge, "hinge"), (Loss::SquaredHinge, "squared_hinge")] {
        for c in [0.1, 1.0] {
            let opts = DcdOptions { c, loss, tolerance: 1e-10, max_iterations: 200_000, seed: 7 };
            let (model, outcome) = dcd(&x, dim, &y, &opts);
            assert!(outcome.converged, "{name} C={c}: {outcome:?}");
            let want = sklearn_decisions(&x, dim, &y, c, name);
            assert_eq!(want.len(), n);
            for (i, w) in want.iter().enumerate() {
                let got = model.decision(&x[i * dim..(i + 1) * dim]);
                assert!((got - w).abs() <= 1e-5 * w.abs().max(1.0), "{name} C={c} point {i}: ours {got}, sklearn {w}");
            }
        }
    }
}

#[test]
fn passes_the_classifier_conformance_suite() {
    let mut r = Registry::default();
    countertop_plugin_hmp_svm::register(&mut r);
    countertop_traits::conformance::classifier(
        &r,
        "hmp_svm",
        "patch_size = 32\nlayer1_atoms = 12\nlayer2_atoms = 16\nksvd_iterations = 2\nksvd_samples = 500\ndictionary_images = 12",
        &[("layer1_atoms = 0", "layer1_atoms"), ("layer1_sparsity = 99", "layer1_sparsity")],
    );
}
