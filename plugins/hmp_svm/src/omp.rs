//! Batch orthogonal matching pursuit (Rubinstein, Zibulevsky, Elad 2008, "Efficient
//! implementation of the K-SVD algorithm using batch orthogonal matching pursuit", Algorithm 1).
//!
//! Written here because no maintained Rust crate offers Batch-OMP: it needs only the Gram matrix
//! `G = D^T D` (computed once per dictionary) and the correlations `D^T x` of each signal
//! (computed for a whole batch with one faer product), and keeps a progressive Cholesky factor of
//! `G_II` so that each step costs `O(K |I|)` instead of a least-squares solve.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

/// A dictionary of unit-norm atoms, stored column-major (`dim` rows, `atoms` columns), with
/// its Gram matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct Dictionary {
    /// Length of a signal.
    pub dim: usize,
    /// Number of atoms.
    pub atoms: usize,
    /// `dim * atoms` values, atom `k` at `data[k * dim..(k + 1) * dim]`.
    pub data: Vec<f64>,
    /// `atoms * atoms` Gram matrix `D^T D`, column-major.
    pub gram: Vec<f64>,
}

impl Dictionary {
    /// A dictionary from column-major atoms (normalised here; a zero atom stays zero).
    ///
    /// # Panics
    /// When `data.len() != dim * atoms` (a programming error, not an input error).
    pub fn new(dim: usize, atoms: usize, mut data: Vec<f64>) -> Self {
        assert_eq!(data.len(), dim * atoms, "dictionary data must hold dim * atoms values");
        for k in 0..atoms {
            let a = &mut data[k * dim..(k + 1) * dim];
            let n = a.iter().map(|v| v * v).sum::<f64>().sqrt();
            if n > 0.0 {
                a.iter_mut().for_each(|v| *v /= n);
            }
        }
        let mut d = Self { dim, atoms, data, gram: Vec::new() };
        d.refresh_gram(Par::Seq);
        d
    }

    /// Atom `k`.
    pub fn atom(&self, k: usize) -> &[f64] {
        &self.data[k * self.dim..(k + 1) * self.dim]
    }

    /// The atoms as a faer matrix view.
    pub fn as_mat(&self) -> MatRef<'_, f64> {
        MatRef::from_column_major_slice(&self.data, self.dim, self.atoms)
    }

    /// Recompute the Gram matrix after the atoms changed.
    pub fn refresh_gram(&mut self, par: Par) {
        let mut gram = vec![0.0; self.atoms * self.atoms];
        {
            let d = MatRef::from_column_major_slice(&self.data, self.dim, self.atoms);
            let g = MatMut::from_column_major_slice_mut(&mut gram, self.atoms, self.atoms);
            matmul(g, Accum::Replace, d.transpose(), d, 1.0, par);
        }
        self.gram = gram;
    }

    /// `D^T X` for `n` column-major signals of length `dim`: `atoms * n` values, column-major.
    pub fn correlations(&self, signals: &[f64], n: usize, par: Par) -> Vec<f64> {
        let mut out = vec![0.0; self.atoms * n];
        let x = MatRef::from_column_major_slice(signals, self.dim, n);
        let o = MatMut::from_column_major_slice_mut(&mut out, self.atoms, n);
        matmul(o, Accum::Replace, self.as_mat().transpose(), x, 1.0, par);
        out
    }
}

/// A sparse code: atom indices (in selection order) and their coefficients.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SparseCode {
    /// Selected atoms, in the order OMP picked them.
    pub support: Vec<usize>,
    /// Coefficient of each selected atom.
    pub coefs: Vec<f64>,
}

impl SparseCode {
    /// Squared reconstruction error `||x - D g||^2` given `||x||^2` and `alpha0 = D^T x`
    /// (valid for any code: `||x||^2 - 2 g.alpha0 + g^T G g`).
    pub fn squared_error(&self, x_norm2: f64, alpha0: &[f64], gram: &[f64], atoms: usize) -> f64 {
        let mut e = x_norm2;
        for (a, &i) in self.support.iter().enumerate() {
            e -= 2.0 * self.coefs[a] * alpha0[i];
            for (b, &j) in self.support.iter().enumerate() {
                e += self.coefs[a] * self.coefs[b] * gram[i * atoms + j];
            }
        }
        e.max(0.0)
    }
}

/// Batch-OMP for one signal: at most `sparsity` atoms, from `alpha0 = D^T x` and the Gram
/// matrix `gram` (`atoms * atoms`, column-major). Stops early when no atom correlates with the
/// residual (|alpha| <= 1e-12) or the next atom is linearly dependent on those chosen.
pub fn batch_omp(alpha0: &[f64], gram: &[f64], atoms: usize, sparsity: usize) -> SparseCode {
    let sparsity = sparsity.min(atoms);
    let mut support: Vec<usize> = Vec::with_capacity(sparsity);
    // Lower-triangular Cholesky factor of G_II, row-major in a sparsity x sparsity block.
    let mut l = vec![0.0; sparsity * sparsity];
    let mut alpha = alpha0.to_vec();
    let mut gamma: Vec<f64> = Vec::new();
    let mut chosen = vec![false; atoms];
    for n in 0..sparsity {
        // The atom most correlated with the residual.
        let mut best = usize::MAX;
        let mut best_v = 1e-12;
        for (k, &a) in alpha.iter().enumerate() {
            if !chosen[k] && a.abs() > best_v {
                best_v = a.abs();
                best = k;
            }
        }
        if best == usize::MAX {
            break;
        }
        let k = best;
        if n == 0 {
            l[0] = 1.0;
        } else {
            // Solve L w = G_{I,k}; the new row of L is [w^T, sqrt(1 - w^T w)].
            let mut w = vec![0.0; n];
            for r in 0..n {
                let mut s = gram[k * atoms + support[r]];
                for c in 0..r {
                    s -= l[r * sparsity + c] * w[c];
                }
                w[r] = s / l[r * sparsity + r];
            }
            let diag2 = 1.0 - w.iter().map(|v| v * v).sum::<f64>();
            if diag2 <= 1e-10 {
                break;
            }
            for (c, &wc) in w.iter().enumerate() {
                l[n * sparsity + c] = wc;
            }
            l[n * sparsity + n] = diag2.sqrt();
        }
        chosen[k] = true;
        support.push(k);
        let m = support.len();
        // gamma_I = (L L^T)^{-1} alpha0_I.
        let mut y = vec![0.0; m];
        for r in 0..m {
            let mut s = alpha0[support[r]];
            for c in 0..r {
                s -= l[r * sparsity + c] * y[c];
            }
            y[r] = s / l[r * sparsity + r];
        }
        let mut g = vec![0.0; m];
        for r in (0..m).rev() {
            let mut s = y[r];
            for c in r + 1..m {
                s -= l[c * sparsity + r] * g[c];
            }
            g[r] = s / l[r * sparsity + r];
        }
        // alpha = alpha0 - G_I gamma_I.
        alpha.copy_from_slice(alpha0);
        for (a, &i) in support.iter().enumerate() {
            let col = &gram[i * atoms..(i + 1) * atoms];
            for (v, &gv) in alpha.iter_mut().zip(col) {
                *v -= gv * g[a];
            }
        }
        gamma = g;
    }
    SparseCode { support, coefs: gamma }
}

/// Batch-OMP over `n` signals whose correlations `D^T X` are `alpha0s` (`atoms * n`,
/// column-major), in parallel over signals.
pub fn batch_omp_all(dict: &Dictionary, alpha0s: &[f64], n: usize, sparsity: usize, parallel: bool) -> Vec<SparseCode> {
    use rayon::prelude::*;
    let k = dict.atoms;
    if parallel {
        (0..n).into_par_iter().map(|j| batch_omp(&alpha0s[j * k..(j + 1) * k], &dict.gram, k, sparsity)).collect()
    } else {
        (0..n).map(|j| batch_omp(&alpha0s[j * k..(j + 1) * k], &dict.gram, k, sparsity)).collect()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::rng::{Rng, normal};
    use faer::linalg::solvers::SolveLstsq as _;

    #[test]
    fn recovers_a_planted_sparse_code_exactly() {
        let mut rng = Rng::seeded(7);
        let (dim, atoms, t) = (64, 128, 6);
        let data: Vec<f64> = (0..dim * atoms).map(|_| normal(&mut rng)).collect();
        let dict = Dictionary::new(dim, atoms, data);
        for trial in 0..20 {
            // A random support with coefficients bounded away from zero.
            let mut support: Vec<usize> = Vec::new();
            while support.len() < t {
                let k = rng.below(atoms);
                if !support.contains(&k) {
                    support.push(k);
                }
            }
            let coefs: Vec<f64> = (0..t)
                .map(|_| {
                    let m = 1.0 + rng.uniform();
                    if rng.uniform() < 0.5 { -m } else { m }
                })
                .collect();
            let mut x = vec![0.0; dim];
            for (&k, &c) in support.iter().zip(&coefs) {
                for (xi, ai) in x.iter_mut().zip(dict.atom(k)) {
                    *xi += c * ai;
                }
            }
            let alpha0 = dict.correlations(&x, 1, Par::Seq);
            let code = batch_omp(&alpha0, &dict.gram, atoms, t);
            let mut got: Vec<(usize, f64)> = code.support.iter().copied().zip(code.coefs.iter().copied()).collect();
            let mut want: Vec<(usize, f64)> = support.iter().copied().zip(coefs.iter().copied()).collect();
            got.sort_by_key(|p| p.0);
            want.sort_by_key(|p| p.0);
            assert_eq!(got.iter().map(|p| p.0).collect::<Vec<_>>(), want.iter().map(|p| p.0).collect::<Vec<_>>());
            for (g, w) in got.iter().zip(&want) {
                assert!((g.1 - w.1).abs() < 1e-6, "trial {trial}: coefficient {} vs {}", g.1, w.1);
            }
            let x2: f64 = x.iter().map(|v| v * v).sum();
            assert!(code.squared_error(x2, &alpha0, &dict.gram, atoms) < 1e-12 * x2.max(1.0));
        }
    }

    #[test]
    fn matches_plain_omp_with_least_squares() {
        // Batch-OMP must pick the same atoms and coefficients as textbook OMP (explicit residual,
        // least squares by normal equations) on a signal that is not exactly sparse.
        let mut rng = Rng::seeded(3);
        let (dim, atoms, t) = (16, 32, 5);
        let dict = Dictionary::new(dim, atoms, (0..dim * atoms).map(|_| normal(&mut rng)).collect());
        let x: Vec<f64> = (0..dim).map(|_| normal(&mut rng)).collect();
        let alpha0 = dict.correlations(&x, 1, Par::Seq);
        let code = batch_omp(&alpha0, &dict.gram, atoms, t);
        let mut sup: Vec<usize> = Vec::new();
        let mut r = x.clone();
        let mut coef = Vec::new();
        for _ in 0..t {
            let k = (0..atoms)
                .filter(|k| !sup.contains(k))
                .max_by(|&a, &b| {
                    let ca: f64 = dict.atom(a).iter().zip(&r).map(|(p, q)| p * q).sum();
                    let cb: f64 = dict.atom(b).iter().zip(&r).map(|(p, q)| p * q).sum();
                    ca.abs().total_cmp(&cb.abs())
                })
                .unwrap();
            sup.push(k);
            let a = faer::Mat::<f64>::from_fn(dim, sup.len(), |i, j| dict.atom(sup[j])[i]);
            let b = faer::Mat::<f64>::from_fn(dim, 1, |i, _| x[i]);
            let sol = a.qr().solve_lstsq(&b);
            coef = (0..sup.len()).map(|i| sol[(i, 0)]).collect();
            r = x.clone();
            for (j, &k) in sup.iter().enumerate() {
                for (ri, ai) in r.iter_mut().zip(dict.atom(k)) {
                    *ri -= coef[j] * ai;
                }
            }
        }
        assert_eq!(code.support, sup);
        for (a, b) in code.coefs.iter().zip(&coef) {
            assert!((a - b).abs() < 1e-9);
        }
    }
}
