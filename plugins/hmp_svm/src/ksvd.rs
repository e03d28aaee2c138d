//! K-SVD dictionary learning (Aharon, Elad, Bruckstein 2006) in the approximate form of
//! Rubinstein et al. 2008 (one power step per atom instead of a full rank-1 SVD), with codes
//! by Batch-OMP.
//!
//! Written here because no maintained Rust crate implements K-SVD. The residual matrix
//! `R = X - D Gamma` is kept explicitly, so an atom update touches only the signals that use
//! the atom. Each atom update is exact block coordinate descent (the best unit atom for the
//! current coefficients, then the best coefficients for that atom), so it never increases the
//! error; a new OMP code replaces a signal's old code only when it reconstructs the signal
//! better, so the coding step never increases it either: the error is monotone.

use crate::omp::{Dictionary, SparseCode, batch_omp_all};
use crate::rng::{Rng, normal};
use faer::Par;

/// Settings of one K-SVD run.
#[derive(Debug, Clone, Copy)]
pub struct KsvdOptions {
    /// Number of atoms.
    pub atoms: usize,
    /// Non-zeros per code.
    pub sparsity: usize,
    /// Dictionary-update / sparse-coding rounds.
    pub iterations: usize,
    /// Seed of the initial dictionary.
    pub seed: u64,
}

/// A learnt dictionary and the error history.
#[derive(Debug, Clone)]
pub struct KsvdResult {
    /// The dictionary.
    pub dict: Dictionary,
    /// Total squared reconstruction error `||X - D Gamma||_F^2`: first with the initial
    /// dictionary, then after each iteration.
    pub errors: Vec<f64>,
}

fn residual_of(x: &[f64], dict: &Dictionary, code: &SparseCode, out: &mut [f64]) {
    out.copy_from_slice(x);
    for (&k, &c) in code.support.iter().zip(&code.coefs) {
        for (o, a) in out.iter_mut().zip(dict.atom(k)) {
            *o -= c * a;
        }
    }
}

fn norm2(v: &[f64]) -> f64 {
    v.iter().map(|a| a * a).sum()
}

/// Learn a dictionary for `n` column-major signals of length `dim`.
pub fn ksvd(signals: &[f64], dim: usize, n: usize, opts: &KsvdOptions) -> Result<KsvdResult, String> {
    if dim == 0 || n == 0 || signals.len() != dim * n {
        return Err(format!("K-SVD needs dim * n signal values (dim {dim}, n {n}), got {}", signals.len()));
    }
    if opts.atoms == 0 || opts.sparsity == 0 {
        return Err("K-SVD needs at least one atom and a sparsity of at least 1".into());
    }
    let k_atoms = opts.atoms;
    let col = |j: usize| &signals[j * dim..(j + 1) * dim];
    // Initial dictionary: distinct random non-zero signals; random Gaussian atoms where the
    // signals run out.
    let mut rng = Rng::seeded(opts.seed);
    let mut order: Vec<usize> = (0..n).filter(|&j| norm2(col(j)) > 1e-12).collect();
    rng.shuffle(&mut order);
    let mut init = Vec::with_capacity(dim * k_atoms);
    for k in 0..k_atoms {
        match order.get(k) {
            Some(&j) => init.extend_from_slice(col(j)),
            None => init.extend((0..dim).map(|_| normal(&mut rng))),
        }
    }
    let mut dict = Dictionary::new(dim, k_atoms, init);

    let code_all = |dict: &Dictionary| {
        let alpha0 = dict.correlations(signals, n, Par::rayon(0));
        let codes = batch_omp_all(dict, &alpha0, n, opts.sparsity, true);
        (alpha0, codes)
    };
    let (_, mut codes) = code_all(&dict);
    let mut resid = vec![0.0; dim * n];
    for j in 0..n {
        residual_of(col(j), &dict, &codes[j], &mut resid[j * dim..(j + 1) * dim]);
    }
    let mut errors = vec![norm2(&resid)];

    for it in 0..opts.iterations {
        // Users of each atom: (signal, position in its code).
        let mut users: Vec<Vec<(usize, usize)>> = vec![Vec::new(); k_atoms];
        for (j, c) in codes.iter().enumerate() {
            for (p, &k) in c.support.iter().enumerate() {
                users[k].push((j, p));
            }
        }
        let mut replaced = vec![false; n];
        let mut v = vec![0.0; dim];
        for (k, us) in users.iter().enumerate() {
            if us.is_empty() {
                // An unused atom: replace it by the worst-represented signal (changes no code,
                // so no error).
                let worst = (0..n).filter(|&j| !replaced[j]).max_by(|&a, &b| {
                    norm2(&resid[a * dim..(a + 1) * dim]).total_cmp(&norm2(&resid[b * dim..(b + 1) * dim]))
                });
                if let Some(j) = worst {
                    let r = &resid[j * dim..(j + 1) * dim];
                    let nr = norm2(r).sqrt();
                    if nr > 1e-12 {
                        replaced[j] = true;
                        let atom = &mut dict.data[k * dim..(k + 1) * dim];
                        atom.iter_mut().zip(r).for_each(|(a, &b)| *a = b / nr);
                    }
                }
                continue;
            }
            // Add the atom's contribution back: R_w = X_w - sum_{a != k} d_a g_a.
            let atom: Vec<f64> = dict.atom(k).to_vec();
            v.iter_mut().for_each(|x| *x = 0.0);
            for &(j, p) in us {
                let g = codes[j].coefs[p];
                let r = &mut resid[j * dim..(j + 1) * dim];
                for ((ri, &ai), vi) in r.iter_mut().zip(&atom).zip(v.iter_mut()) {
                    *ri += g * ai;
                    *vi += g * *ri;
                }
            }
            // Best unit atom for the current coefficients: R_w g / ||R_w g||.
            let nv = norm2(&v).sqrt();
            let new_atom: Vec<f64> = if nv > 1e-300 { v.iter().map(|x| x / nv).collect() } else { atom };
            // Best coefficients for that atom, then remove its contribution again.
            for &(j, p) in us {
                let r = &mut resid[j * dim..(j + 1) * dim];
                let g: f64 = r.iter().zip(&new_atom).map(|(a, b)| a * b).sum();
                codes[j].coefs[p] = g;
                r.iter_mut().zip(&new_atom).for_each(|(ri, &ai)| *ri -= g * ai);
            }
            dict.data[k * dim..(k + 1) * dim].copy_from_slice(&new_atom);
        }
        dict.refresh_gram(Par::rayon(0));
        errors.push(norm2(&resid));
        if it + 1 == opts.iterations {
            break;
        }
        // Sparse coding with the new dictionary; keep a signal's old code where OMP does worse.
        let (alpha0, new_codes) = code_all(&dict);
        for (j, nc) in new_codes.into_iter().enumerate() {
            let x = col(j);
            let e_new = nc.squared_error(norm2(x), &alpha0[j * k_atoms..(j + 1) * k_atoms], &dict.gram, k_atoms);
            let r = &mut resid[j * dim..(j + 1) * dim];
            if e_new < norm2(r) {
                residual_of(x, &dict, &nc, r);
                codes[j] = nc;
            }
        }
    }
    Ok(KsvdResult { dict, errors })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn error_decreases_monotonically_on_random_data() {
        let mut rng = Rng::seeded(11);
        let (dim, n) = (25, 2000);
        let x: Vec<f64> = (0..dim * n).map(|_| normal(&mut rng)).collect();
        let r = ksvd(&x, dim, n, &KsvdOptions { atoms: 50, sparsity: 4, iterations: 12, seed: 5 }).unwrap();
        assert_eq!(r.errors.len(), 13);
        for w in r.errors.windows(2) {
            assert!(w[1] <= w[0] * (1.0 + 1e-12), "error went up: {:?}", r.errors);
        }
        // And it learns something: clearly below the initial error.
        assert!(r.errors[12] < 0.9 * r.errors[0], "{:?}", r.errors);
    }

    #[test]
    fn recovers_a_planted_dictionary() {
        // The K-SVD paper's synthetic experiment, smaller: 20-dim signals, 40 random atoms,
        // 3 atoms per signal, a little noise.
        let mut rng = Rng::seeded(21);
        let (dim, k, t, n) = (20, 40, 3, 4000);
        let truth = Dictionary::new(dim, k, (0..dim * k).map(|_| normal(&mut rng)).collect());
        let mut x = vec![0.0; dim * n];
        for j in 0..n {
            let mut used = Vec::new();
            while used.len() < t {
                let a = rng.below(k);
                if !used.contains(&a) {
                    used.push(a);
                }
            }
            for &a in &used {
                let c = normal(&mut rng);
                for (xi, ai) in x[j * dim..(j + 1) * dim].iter_mut().zip(truth.atom(a)) {
                    *xi += c * ai;
                }
            }
            for xi in &mut x[j * dim..(j + 1) * dim] {
                *xi += 0.01 * normal(&mut rng);
            }
        }
        let r = ksvd(&x, dim, n, &KsvdOptions { atoms: k, sparsity: t, iterations: 80, seed: 1 }).unwrap();
        let recovered = (0..k)
            .filter(|&a| {
                (0..k).any(|b| {
                    let c: f64 = truth.atom(a).iter().zip(r.dict.atom(b)).map(|(p, q)| p * q).sum();
                    c.abs() > 0.99
                })
            })
            .count();
        assert!(recovered as f64 >= 0.9 * k as f64, "recovered {recovered} of {k} atoms");
    }
}
