//! Hierarchical Matching Pursuit features (Bo, Ren, Fox: "Hierarchical Matching Pursuit for
//! image classification", NIPS 2011; "Unsupervised feature learning for RGB-D based object
//! recognition", ISER 2012), with the released MATLAB code's defaults:
//!
//! - layer 1: every `p1 x p1` patch (5 x 5) of the resized image, the patch mean removed,
//!   coded by Batch-OMP (sparsity 4) on a K-SVD dictionary (75 atoms); codes' absolute values
//!   max-pooled over non-overlapping `pool x pool` cells (4 x 4);
//! - layer 2: every `p2 x p2` neighbourhood (4 x 4) of pooled layer-1 codes, concatenated and
//!   divided by `max(norm, 0.1)` (the contrast normalisation), coded by Batch-OMP (sparsity 10)
//!   on a second K-SVD dictionary (150 atoms);
//! - features: spatial pyramid max pooling (1 x 1, 2 x 2, 3 x 3 cells) of the absolute layer-1
//!   codes and of the absolute layer-2 codes over the image, concatenated over both layers and
//!   over the grayscale and RGB channels, then L2-normalised.

use crate::ksvd::{KsvdOptions, ksvd};
use crate::omp::{Dictionary, SparseCode, batch_omp_all};
use crate::rng::{Rng, mix};
use countertop_core::Rgb8Image;
use faer::Par;
use rayon::prelude::*;

/// Which pixel values a pipeline codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// Luma (0.299 R + 0.587 G + 0.114 B), one value per pixel.
    Gray,
    /// Red, green, blue: three values per pixel.
    Rgb,
}

impl Channel {
    /// Values per pixel.
    pub fn planes(self) -> usize {
        match self {
            Self::Gray => 1,
            Self::Rgb => 3,
        }
    }
}

/// The architecture (all sizes in pixels or cells).
#[derive(Debug, Clone, PartialEq)]
pub struct HmpConfig {
    /// Patches are resized to `patch_size x patch_size`.
    pub patch_size: usize,
    /// Channels, each with its own two dictionaries.
    pub channels: Vec<Channel>,
    /// Layer-1 patch side.
    pub l1_patch: usize,
    /// Layer-1 dictionary size.
    pub l1_atoms: usize,
    /// Layer-1 non-zeros per code.
    pub l1_sparsity: usize,
    /// Layer-1 max-pooling cell side.
    pub l1_pool: usize,
    /// Layer-2 neighbourhood side (in pooled cells).
    pub l2_patch: usize,
    /// Layer-2 dictionary size.
    pub l2_atoms: usize,
    /// Layer-2 non-zeros per code.
    pub l2_sparsity: usize,
    /// Layer-2 inputs are divided by `max(norm, l2_norm_floor)`.
    pub l2_norm_floor: f64,
    /// Spatial pyramid levels (cells per side).
    pub pyramid: Vec<usize>,
    /// K-SVD iterations per dictionary.
    pub ksvd_iterations: usize,
    /// Training signals sampled per dictionary.
    pub ksvd_samples: usize,
    /// At most this many training images are used to learn the dictionaries.
    pub dictionary_images: usize,
}

impl HmpConfig {
    /// Side of the layer-1 code map.
    pub fn l1_map(&self) -> usize {
        self.patch_size + 1 - self.l1_patch
    }
    /// Side of the pooled layer-1 map.
    pub fn pooled_map(&self) -> usize {
        self.l1_map() / self.l1_pool
    }
    /// Side of the layer-2 code map (0 when the image is too small).
    pub fn l2_map(&self) -> usize {
        (self.pooled_map() + 1).saturating_sub(self.l2_patch)
    }
    /// Pyramid cells in all levels.
    pub fn cells(&self) -> usize {
        self.pyramid.iter().map(|l| l * l).sum()
    }
    /// Length of the feature vector.
    pub fn feature_dim(&self) -> usize {
        self.channels.len() * (self.l1_atoms + self.l2_atoms) * self.cells()
    }
    fn l1_dim(&self, ch: Channel) -> usize {
        self.l1_patch * self.l1_patch * ch.planes()
    }
    fn l2_dim(&self) -> usize {
        self.l2_patch * self.l2_patch * self.l1_atoms
    }
}

/// A resized patch as planes of values in [0, 1] (`planes * size * size`, plane-major).
#[derive(Debug, Clone)]
pub struct Planes {
    size: usize,
    gray: Vec<f64>,
    rgb: Vec<f64>,
}

/// Resize an image to `size x size` (bilinear, image's `Triangle` filter) and split it into
/// grayscale and RGB planes. Fails on an empty image.
pub fn prepare(image: &Rgb8Image, size: usize) -> Result<Planes, String> {
    if image.width == 0 || image.height == 0 {
        return Err(format!("an empty {}x{} patch", image.width, image.height));
    }
    if image.data.len() != image.width as usize * image.height as usize * 3 {
        return Err(format!(
            "a {}x{} patch with {} bytes (expected width * height * 3)",
            image.width,
            image.height,
            image.data.len()
        ));
    }
    let buf = image::RgbImage::from_raw(image.width, image.height, image.data.clone())
        .ok_or_else(|| "patch buffer has the wrong size".to_string())?;
    let s = size as u32;
    let resized = if image.width == s && image.height == s {
        buf
    } else {
        image::imageops::resize(&buf, s, s, image::imageops::FilterType::Triangle)
    };
    let n = size * size;
    let mut rgb = vec![0.0; 3 * n];
    let mut gray = vec![0.0; n];
    for (p, px) in resized.pixels().enumerate() {
        let [r, g, b] = px.0.map(|v| v as f64 / 255.0);
        rgb[p] = r;
        rgb[n + p] = g;
        rgb[2 * n + p] = b;
        gray[p] = 0.299 * r + 0.587 * g + 0.114 * b;
    }
    Ok(Planes { size, gray, rgb })
}

impl Planes {
    fn of(&self, ch: Channel) -> &[f64] {
        match ch {
            Channel::Gray => &self.gray,
            Channel::Rgb => &self.rgb,
        }
    }
}

/// Layer-1 input at map position `(y, x)`: the `p x p x planes` patch, mean removed.
fn l1_signal(planes: &Planes, ch: Channel, p: usize, y: usize, x: usize, out: &mut [f64]) {
    let (s, v) = (planes.size, planes.of(ch));
    let mut k = 0;
    for c in 0..ch.planes() {
        for dy in 0..p {
            let row = c * s * s + (y + dy) * s + x;
            out[k..k + p].copy_from_slice(&v[row..row + p]);
            k += p;
        }
    }
    let mean = out.iter().sum::<f64>() / out.len() as f64;
    out.iter_mut().for_each(|a| *a -= mean);
}

/// Layer-2 input at pooled position `(y, x)`: the `p x p` neighbourhood of pooled codes
/// (`map` is `side x side x atoms`), divided by `max(norm, floor)`.
#[allow(clippy::too_many_arguments)]
fn l2_signal(map: &[f64], side: usize, atoms: usize, p: usize, floor: f64, y: usize, x: usize, out: &mut [f64]) {
    let mut k = 0;
    for dy in 0..p {
        let start = ((y + dy) * side + x) * atoms;
        out[k..k + p * atoms].copy_from_slice(&map[start..start + p * atoms]);
        k += p * atoms;
    }
    let n = out.iter().map(|a| a * a).sum::<f64>().sqrt();
    let d = n.max(floor);
    out.iter_mut().for_each(|a| *a /= d);
}

/// Dense map of absolute code values (`positions x atoms`).
fn abs_map(codes: &[SparseCode], atoms: usize) -> Vec<f64> {
    let mut m = vec![0.0; codes.len() * atoms];
    for (j, c) in codes.iter().enumerate() {
        for (&k, &v) in c.support.iter().zip(&c.coefs) {
            m[j * atoms + k] = v.abs();
        }
    }
    m
}

/// Max pooling of a `side x side x atoms` map over non-overlapping `pool x pool` cells.
fn max_pool(map: &[f64], side: usize, atoms: usize, pool: usize) -> Vec<f64> {
    let out_side = side / pool;
    let mut out: Vec<f64> = vec![0.0; out_side * out_side * atoms];
    for a in 0..out_side {
        for b in 0..out_side {
            let o = &mut out[(a * out_side + b) * atoms..(a * out_side + b + 1) * atoms];
            for y in a * pool..(a + 1) * pool {
                for x in b * pool..(b + 1) * pool {
                    let m = &map[(y * side + x) * atoms..(y * side + x + 1) * atoms];
                    o.iter_mut().zip(m).for_each(|(p, &q)| *p = (*p).max(q));
                }
            }
        }
    }
    out
}

/// Spatial pyramid max pooling of a `side x side x atoms` map: for each level `l`, `l x l`
/// cells (rows `[a side / l, (a + 1) side / l)`), appended to `out`.
fn pyramid_pool(map: &[f64], side: usize, atoms: usize, levels: &[usize], out: &mut Vec<f32>) {
    for &l in levels {
        for a in 0..l {
            for b in 0..l {
                let mut cell: Vec<f64> = vec![0.0; atoms];
                for y in a * side / l..(a + 1) * side / l {
                    for x in b * side / l..(b + 1) * side / l {
                        let m = &map[(y * side + x) * atoms..(y * side + x + 1) * atoms];
                        cell.iter_mut().zip(m).for_each(|(p, &q)| *p = (*p).max(q));
                    }
                }
                out.extend(cell.iter().map(|&v| v as f32));
            }
        }
    }
}

/// The two dictionaries of one channel.
#[derive(Debug, Clone)]
pub struct ChannelDicts {
    /// The channel.
    pub channel: Channel,
    /// Layer-1 dictionary.
    pub l1: Dictionary,
    /// Layer-2 dictionary.
    pub l2: Dictionary,
}

/// A trained HMP feature extractor.
#[derive(Debug, Clone)]
pub struct Hmp {
    /// The architecture.
    pub config: HmpConfig,
    /// Dictionaries per channel.
    pub dicts: Vec<ChannelDicts>,
    /// K-SVD error histories (layer 1 then layer 2 per channel), for reports.
    pub ksvd_errors: Vec<Vec<f64>>,
}

fn layer1_all(cfg: &HmpConfig, planes: &Planes, ch: Channel, dict: &Dictionary) -> Vec<f64> {
    let (m1, dim) = (cfg.l1_map(), cfg.l1_dim(ch));
    let mut x = vec![0.0; dim * m1 * m1];
    for y in 0..m1 {
        for xx in 0..m1 {
            let j = y * m1 + xx;
            l1_signal(planes, ch, cfg.l1_patch, y, xx, &mut x[j * dim..(j + 1) * dim]);
        }
    }
    let alpha0 = dict.correlations(&x, m1 * m1, Par::Seq);
    abs_map(&batch_omp_all(dict, &alpha0, m1 * m1, cfg.l1_sparsity, false), dict.atoms)
}

fn layer2_inputs(cfg: &HmpConfig, pooled: &[f64]) -> Vec<f64> {
    let (mp, m2, dim) = (cfg.pooled_map(), cfg.l2_map(), cfg.l2_dim());
    let mut x = vec![0.0; dim * m2 * m2];
    for y in 0..m2 {
        for xx in 0..m2 {
            let j = y * m2 + xx;
            l2_signal(pooled, mp, cfg.l1_atoms, cfg.l2_patch, cfg.l2_norm_floor, y, xx, &mut x[j * dim..(j + 1) * dim]);
        }
    }
    x
}

impl Hmp {
    /// Learn the dictionaries from (a seeded subset of) `images`.
    pub fn learn(config: HmpConfig, images: &[Planes], seed: u64) -> Result<Self, String> {
        if images.is_empty() {
            return Err("no training images to learn HMP dictionaries from".into());
        }
        let mut rng = Rng::seeded(seed);
        let mut pick: Vec<usize> = (0..images.len()).collect();
        rng.shuffle(&mut pick);
        pick.truncate(config.dictionary_images.max(1));
        pick.sort_unstable();
        let imgs: Vec<&Planes> = pick.iter().map(|&i| &images[i]).collect();
        let mut dicts = Vec::new();
        let mut ksvd_errors = Vec::new();
        for (ci, &ch) in config.channels.iter().enumerate() {
            // Layer 1: random patches of random images.
            let (m1, dim1) = (config.l1_map(), config.l1_dim(ch));
            let n1 = config.ksvd_samples;
            let mut x1 = vec![0.0; dim1 * n1];
            for j in 0..n1 {
                let img = imgs[rng.below(imgs.len())];
                let (y, x) = (rng.below(m1), rng.below(m1));
                l1_signal(img, ch, config.l1_patch, y, x, &mut x1[j * dim1..(j + 1) * dim1]);
            }
            let opts1 = KsvdOptions {
                atoms: config.l1_atoms,
                sparsity: config.l1_sparsity,
                iterations: config.ksvd_iterations,
                seed: mix(seed, 2 * ci as u64 + 1),
            };
            let r1 = ksvd(&x1, dim1, n1, &opts1)?;
            drop(x1);
            // Layer 2: pooled layer-1 codes of the dictionary images, random neighbourhoods.
            let pooled: Vec<Vec<f64>> = imgs
                .par_iter()
                .map(|img| max_pool(&layer1_all(&config, img, ch, &r1.dict), m1, config.l1_atoms, config.l1_pool))
                .collect();
            let (m2, dim2) = (config.l2_map(), config.l2_dim());
            let n2 = config.ksvd_samples;
            let mut x2 = vec![0.0; dim2 * n2];
            for j in 0..n2 {
                let p = &pooled[rng.below(pooled.len())];
                let (y, x) = (rng.below(m2), rng.below(m2));
                l2_signal(
                    p,
                    config.pooled_map(),
                    config.l1_atoms,
                    config.l2_patch,
                    config.l2_norm_floor,
                    y,
                    x,
                    &mut x2[j * dim2..(j + 1) * dim2],
                );
            }
            let opts2 = KsvdOptions {
                atoms: config.l2_atoms,
                sparsity: config.l2_sparsity,
                iterations: config.ksvd_iterations,
                seed: mix(seed, 2 * ci as u64 + 2),
            };
            let r2 = ksvd(&x2, dim2, n2, &opts2)?;
            ksvd_errors.push(r1.errors);
            ksvd_errors.push(r2.errors);
            dicts.push(ChannelDicts { channel: ch, l1: r1.dict, l2: r2.dict });
        }
        Ok(Self { config, dicts, ksvd_errors })
    }

    /// The feature vector of one prepared patch (`config.feature_dim()` values).
    pub fn features(&self, planes: &Planes) -> Vec<f32> {
        let cfg = &self.config;
        let mut out = Vec::with_capacity(cfg.feature_dim());
        for d in &self.dicts {
            let codes1 = layer1_all(cfg, planes, d.channel, &d.l1);
            let pooled = max_pool(&codes1, cfg.l1_map(), cfg.l1_atoms, cfg.l1_pool);
            let x2 = layer2_inputs(cfg, &pooled);
            let m2 = cfg.l2_map();
            let alpha0 = d.l2.correlations(&x2, m2 * m2, Par::Seq);
            let codes2 = abs_map(&batch_omp_all(&d.l2, &alpha0, m2 * m2, cfg.l2_sparsity, false), cfg.l2_atoms);
            pyramid_pool(&codes1, cfg.l1_map(), cfg.l1_atoms, &cfg.pyramid, &mut out);
            pyramid_pool(&codes2, m2, cfg.l2_atoms, &cfg.pyramid, &mut out);
        }
        let n = out.iter().map(|&v| (v as f64) * (v as f64)).sum::<f64>().sqrt();
        if n > 0.0 {
            out.iter_mut().for_each(|v| *v = (*v as f64 / n) as f32);
        }
        out
    }

    /// Features of many prepared patches, in parallel: `n * feature_dim()` values, row-major.
    pub fn features_all(&self, planes: &[Planes]) -> Vec<f32> {
        let rows: Vec<Vec<f32>> = planes.par_iter().map(|p| self.features(p)).collect();
        rows.concat()
    }

    /// Features of many images, each resized and split only while its features are computed
    /// (so memory holds features, not planes), in parallel. Fails with the index of the first
    /// patch that cannot be prepared.
    pub fn features_of_images(&self, images: &[&Rgb8Image]) -> Result<Vec<f32>, (usize, String)> {
        let rows: Vec<Result<Vec<f32>, (usize, String)>> = images
            .par_iter()
            .enumerate()
            .map(|(i, im)| prepare(im, self.config.patch_size).map(|p| self.features(&p)).map_err(|e| (i, e)))
            .collect();
        let mut out = Vec::with_capacity(images.len() * self.config.feature_dim());
        for r in rows {
            out.extend(r?);
        }
        Ok(out)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn pooling_by_hand() {
        // A 4 x 4 map with one atom holding 0..16: 2 x 2 max pooling keeps each cell's max.
        let map: Vec<f64> = (0..16).map(|v| v as f64).collect();
        assert_eq!(max_pool(&map, 4, 1, 2), vec![5.0, 7.0, 13.0, 15.0]);
        let mut out = Vec::new();
        pyramid_pool(&map, 4, 1, &[1, 2], &mut out);
        assert_eq!(out, vec![15.0, 5.0, 7.0, 13.0, 15.0]);
        // 3 x 3 cells of a 4-side map: rows [0,1), [1,2), [2,4).
        let mut out = Vec::new();
        pyramid_pool(&map, 4, 1, &[3], &mut out);
        assert_eq!(out, vec![0.0, 1.0, 3.0, 4.0, 5.0, 7.0, 12.0, 13.0, 15.0]);
    }

    #[test]
    fn layer_inputs_are_normalised_as_hmp_does() {
        let mut img = Rgb8Image::new(8, 8);
        for j in 0..8 {
            for i in 0..8 {
                img.put(i, j, [(i * 30) as u8, (j * 30) as u8, 7]);
            }
        }
        let p = prepare(&img, 8).unwrap();
        let mut s = vec![0.0; 75];
        l1_signal(&p, Channel::Rgb, 5, 1, 2, &mut s);
        assert!(s.iter().sum::<f64>().abs() < 1e-12, "mean removed");
        let mut g = vec![0.0; 25];
        l1_signal(&p, Channel::Gray, 5, 0, 0, &mut g);
        assert!(g.iter().sum::<f64>().abs() < 1e-12);
        // Layer 2: a small vector is divided by 0.1, a large one by its norm.
        let map = vec![0.01; 2 * 2 * 3];
        let mut o = vec![0.0; 12];
        l2_signal(&map, 2, 3, 2, 0.1, 0, 0, &mut o);
        assert!((o[0] - 0.1).abs() < 1e-12);
        let map = vec![1.0; 12];
        l2_signal(&map, 2, 3, 2, 0.1, 0, 0, &mut o);
        assert!((o.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
    }
}
