//! Linear SVMs, one against the rest: linfa-svm (SMO on a dense N x N kernel, for small
//! problems) or dual coordinate descent (Hsieh, Chang, Lin, Keerthi, Sundararajan 2008, the
//! solver of liblinear's `-s 1` / `-s 3` and of scikit-learn's `LinearSVC(dual=True)`).
//!
//! The DCD solver is written here rather than taken from the `liblinear` crate (which builds
//! here): that crate only takes sparse `(index, f64)` feature lists, which for dense HMP
//! features (6300 values per patch) costs 16 bytes a value, 2 GB at 20k patches, four times our
//! `f32` rows, and copies them twice more into its C structures; and it prints through a
//! global C callback. The solver itself is short (below), and the test against scikit-learn's
//! LinearSVC checks it.

use crate::rng::Rng;
use linfa::prelude::*;
use linfa_svm::Svm;
use ndarray::{Array1, Array2};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The SVM loss.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Loss {
    /// L1 loss `max(0, 1 - y w.x)` (the standard C-SVM; liblinear `-s 3`).
    Hinge,
    /// L2 loss `max(0, 1 - y w.x)^2` (liblinear `-s 1`, LinearSVC's default).
    SquaredHinge,
}

/// Which solver fits the SVMs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Solver {
    /// linfa-svm below `auto_threshold` training patches, DCD from there on.
    Auto,
    /// Always linfa-svm (hinge loss only; the bias is not regularised).
    Linfa,
    /// Always dual coordinate descent.
    Dcd,
}

/// A linear decision function `w.x + b`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearModel {
    /// Weights.
    pub w: Vec<f64>,
    /// Bias.
    pub b: f64,
}

impl LinearModel {
    /// The decision value of `x`.
    pub fn decision(&self, x: &[f32]) -> f64 {
        dot(&self.w, x) + self.b
    }
}

/// Settings of the DCD solver.
#[derive(Debug, Clone, Copy)]
pub struct DcdOptions {
    /// Cost `C`.
    pub c: f64,
    /// Loss.
    pub loss: Loss,
    /// Stop when the projected-gradient gap `max PG - min PG` is at most this.
    pub tolerance: f64,
    /// At most this many passes over the data.
    pub max_iterations: usize,
    /// Seed of the visiting order.
    pub seed: u64,
}

/// What a DCD fit did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DcdOutcome {
    /// Passes over the data.
    pub iterations: usize,
    /// Whether the gap reached the tolerance before `max_iterations`.
    pub converged: bool,
}

/// `w . x` in f64 with eight partial sums, so that the compiler can vectorise the reduction.
fn dot(w: &[f64], x: &[f32]) -> f64 {
    let mut acc = [0.0f64; 8];
    let (wc, xc) = (w.chunks_exact(8), x.chunks_exact(8));
    let tail: f64 = wc.remainder().iter().zip(xc.remainder()).map(|(a, &b)| a * b as f64).sum();
    for (a, b) in wc.zip(xc) {
        for k in 0..8 {
            acc[k] += a[k] * b[k] as f64;
        }
    }
    acc.iter().sum::<f64>() + tail
}

/// Dual coordinate descent for the L2-regularised L1- or L2-loss linear SVM with a bias
/// term appended as a constant feature 1 (regularised, as liblinear and LinearSVC with
/// `intercept_scaling = 1` do). `x` holds `n` rows of `dim` values; `y` is +1 / -1. Follows
/// liblinear's `solve_l2r_l1l2_svc`, shrinking included.
pub fn dcd(x: &[f32], dim: usize, y: &[f64], opts: &DcdOptions) -> (LinearModel, DcdOutcome) {
    let n = y.len();
    let row = |i: usize| &x[i * dim..(i + 1) * dim];
    let (diag, upper) = match opts.loss {
        Loss::Hinge => (0.0, opts.c),
        Loss::SquaredHinge => (0.5 / opts.c, f64::INFINITY),
    };
    // w[dim] is the bias weight.
    let mut w = vec![0.0; dim + 1];
    let mut alpha = vec![0.0; n];
    let qd: Vec<f64> =
        (0..n).map(|i| diag + row(i).iter().map(|&v| (v as f64) * (v as f64)).sum::<f64>() + 1.0).collect();
    let mut index: Vec<usize> = (0..n).collect();
    let mut active = n;
    let mut rng = Rng::seeded(opts.seed);
    let (mut pg_max_old, mut pg_min_old) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut iter = 0;
    let mut converged = false;
    while iter < opts.max_iterations {
        let (mut pg_max_new, mut pg_min_new) = (f64::NEG_INFINITY, f64::INFINITY);
        rng.shuffle(&mut index[..active]);
        let mut s = 0;
        while s < active {
            let i = index[s];
            let yi = y[i];
            let xi = row(i);
            let g = yi * (dot(&w[..dim], xi) + w[dim]) - 1.0 + alpha[i] * diag;
            let mut pg = 0.0;
            if alpha[i] == 0.0 {
                if g > pg_max_old {
                    active -= 1;
                    index.swap(s, active);
                    continue;
                } else if g < 0.0 {
                    pg = g;
                }
            } else if alpha[i] == upper {
                if g < pg_min_old {
                    active -= 1;
                    index.swap(s, active);
                    continue;
                } else if g > 0.0 {
                    pg = g;
                }
            } else {
                pg = g;
            }
            pg_max_new = pg_max_new.max(pg);
            pg_min_new = pg_min_new.min(pg);
            if pg.abs() > 1e-12 {
                let old = alpha[i];
                alpha[i] = (alpha[i] - g / qd[i]).max(0.0).min(upper);
                let d = (alpha[i] - old) * yi;
                for (wj, &v) in w[..dim].iter_mut().zip(xi) {
                    *wj += d * v as f64;
                }
                w[dim] += d;
            }
            s += 1;
        }
        iter += 1;
        if pg_max_new - pg_min_new <= opts.tolerance {
            if active == n {
                converged = true;
                break;
            }
            // Converged on the shrunk set: check all variables once more.
            active = n;
            pg_max_old = f64::INFINITY;
            pg_min_old = f64::NEG_INFINITY;
            continue;
        }
        pg_max_old = if pg_max_new <= 0.0 { f64::INFINITY } else { pg_max_new };
        pg_min_old = if pg_min_new >= 0.0 { f64::NEG_INFINITY } else { pg_min_new };
    }
    let b = w[dim];
    w.truncate(dim);
    (LinearModel { w, b }, DcdOutcome { iterations: iter, converged })
}

/// A binary linear SVM (hinge loss, unregularised bias) by linfa-svm's SMO. linfa builds the
/// dense N x N kernel matrix even for the linear kernel (linfa issue #308), so this is for small
/// N only. The hyperplane is read back through `weighted_sum` (linear in the sample).
pub fn linfa_fit(x: &[f32], dim: usize, y: &[f64], c: f64, tolerance: f64) -> Result<LinearModel, String> {
    let n = y.len();
    let records = Array2::from_shape_fn((n, dim), |(i, j)| x[i * dim + j] as f64);
    let targets: Array1<bool> = y.iter().map(|&v| v > 0.0).collect();
    let data = Dataset::new(records, targets);
    let model = Svm::<f64, bool>::params()
        .pos_neg_weights(c, c)
        .eps(tolerance)
        .linear_kernel()
        .fit(&data)
        .map_err(|e| format!("linfa-svm: {e}"))?;
    let mut e = Array1::<f64>::zeros(dim);
    let mut w = vec![0.0; dim];
    for (j, wj) in w.iter_mut().enumerate() {
        e[j] = 1.0;
        *wj = model.weighted_sum(&e);
        e[j] = 0.0;
    }
    Ok(LinearModel { w, b: -model.rho })
}

/// One linear SVM per class (`labels` in `0..classes`), that class against the rest; fitted
/// in parallel over classes. `use_linfa` picks linfa-svm, else DCD. Returns the models and, for
/// DCD, the outcome of each fit.
pub fn one_vs_rest(
    x: &[f32],
    dim: usize,
    labels: &[usize],
    classes: usize,
    use_linfa: bool,
    opts: &DcdOptions,
) -> Result<(Vec<LinearModel>, Vec<Option<DcdOutcome>>), String> {
    let fits: Vec<Result<(LinearModel, Option<DcdOutcome>), String>> = (0..classes)
        .into_par_iter()
        .map(|c| {
            let y: Vec<f64> = labels.iter().map(|&l| if l == c { 1.0 } else { -1.0 }).collect();
            // A class with no training patch (or only its own) has nothing to separate: a
            // constant decision of -1 (+1), as the hinge loss's optimum with w = 0 is. linfa's
            // SMO would return an infinite bias here.
            let positives = y.iter().filter(|&&v| v > 0.0).count();
            if positives == 0 || positives == y.len() {
                let b = if positives == 0 { -1.0 } else { 1.0 };
                return Ok((LinearModel { w: vec![0.0; dim], b }, None));
            }
            if use_linfa {
                linfa_fit(x, dim, &y, opts.c, opts.tolerance).map(|m| (m, None))
            } else {
                let o = DcdOptions { seed: crate::rng::mix(opts.seed, c as u64), ..*opts };
                let (m, out) = dcd(x, dim, &y, &o);
                Ok((m, Some(out)))
            }
        })
        .collect();
    let mut models = Vec::with_capacity(classes);
    let mut outcomes = Vec::with_capacity(classes);
    for f in fits {
        let (m, o) = f?;
        models.push(m);
        outcomes.push(o);
    }
    Ok((models, outcomes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_class_without_patches_gets_a_finite_constant_score() {
        // Two classes present (0 and 2), class 1 absent; both solvers.
        let x: Vec<f32> = vec![1.0, 0.0, 0.9, 0.1, 0.0, 1.0, 0.1, 0.9];
        let labels = [0, 0, 2, 2];
        let opts = DcdOptions { c: 1.0, loss: Loss::Hinge, tolerance: 1e-3, max_iterations: 100, seed: 1 };
        for linfa in [false, true] {
            let (models, _) = one_vs_rest(&x, 2, &labels, 3, linfa, &opts).unwrap();
            assert_eq!(models[1].decision(&[1.0, 0.0]), -1.0);
            for m in &models {
                assert!(m.decision(&[0.5, 0.5]).is_finite());
            }
            assert!(models[0].decision(&[1.0, 0.0]) > models[0].decision(&[0.0, 1.0]));
        }
    }
}
