//! Patches to network input: bilinear resampling (with optional crop and flip), mean
//! subtraction, class-balanced batch sampling.

use countertop_core::Rgb8Image;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// A source window `[x0, x0 + w) x [y0, y0 + h)` in pixels of the patch, and a horizontal flip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// Left edge (pixels).
    pub x0: f32,
    /// Top edge (pixels).
    pub y0: f32,
    /// Width (pixels).
    pub w: f32,
    /// Height (pixels).
    pub h: f32,
    /// Mirror left-right.
    pub flip: bool,
}

impl Window {
    /// The whole image, unflipped.
    pub fn full(img: &Rgb8Image) -> Self {
        Self { x0: 0.0, y0: 0.0, w: img.width as f32, h: img.height as f32, flip: false }
    }
}

/// Writes `img`'s `window` resampled bilinearly to `side x side`, as planar CHW floats
/// `(pixel - mean) * scale`, into `out` (length `3 * side * side`).
///
/// Hand-written rather than `image::imageops::resize` because crop, flip, resize and
/// normalisation are done in one pass straight into the tensor buffer, with pixel centres
/// mapped as `x_src = x0 + (x + 0.5) * w / side - 0.5` (OpenCV/PyTorch `align_corners=false`).
pub fn sample_into(img: &Rgb8Image, window: Window, side: usize, mean: [f32; 3], scale: f32, out: &mut [f32]) {
    let (iw, ih) = (img.width as usize, img.height as usize);
    let plane = side * side;
    let sx = window.w / side as f32;
    let sy = window.h / side as f32;
    // Each output column's two source columns (as offsets into a row of RGB bytes) and weight,
    // worked out once rather than once a row: with them the loop below is loads and
    // multiply-adds (the per-pixel version was a sixth of `alexnet_small`'s scoring time,
    // by `perf`). The arithmetic is the same, in the same order.
    let columns: Vec<(usize, usize, f32)> = (0..side)
        .map(|x| {
            let xo = if window.flip { side - 1 - x } else { x };
            let fx = (window.x0 + (xo as f32 + 0.5) * sx - 0.5).clamp(0.0, (iw - 1) as f32);
            let x0 = fx.floor() as usize;
            let x1 = (x0 + 1).min(iw - 1);
            (x0 * 3, x1 * 3, fx - x0 as f32)
        })
        .collect();
    for y in 0..side {
        let fy = (window.y0 + (y as f32 + 0.5) * sy - 0.5).clamp(0.0, (ih - 1) as f32);
        let y0 = fy.floor() as usize;
        let y1 = (y0 + 1).min(ih - 1);
        let ty = fy - y0 as f32;
        let (top_row, bot_row) = (&img.data[y0 * iw * 3..(y0 + 1) * iw * 3], &img.data[y1 * iw * 3..(y1 + 1) * iw * 3]);
        for (c, &m) in mean.iter().enumerate() {
            let dst = &mut out[c * plane + y * side..c * plane + (y + 1) * side];
            for (d, &(a, b, tx)) in dst.iter_mut().zip(&columns) {
                let top = top_row[a + c] as f32 * (1.0 - tx) + top_row[b + c] as f32 * tx;
                let bot = bot_row[a + c] as f32 * (1.0 - tx) + bot_row[b + c] as f32 * tx;
                *d = (top * (1.0 - ty) + bot * ty - m) * scale;
            }
        }
    }
}

/// A random augmentation window: a crop covering `7/8` of each side (AlexNet takes 224 of 256)
/// at a uniform offset, and a flip with probability 1/2.
pub fn random_window(img: &Rgb8Image, rng: &mut ChaCha8Rng) -> Window {
    let (w, h) = (img.width as f32, img.height as f32);
    let (cw, ch) = (w * 0.875, h * 0.875);
    Window {
        x0: rng.random_range(0.0..=(w - cw)),
        y0: rng.random_range(0.0..=(h - ch)),
        w: cw,
        h: ch,
        flip: rng.random_bool(0.5),
    }
}

/// Per-channel mean pixel value over all patches (each patch weighted by its pixel count).
pub fn channel_mean<'a>(images: impl Iterator<Item = &'a Rgb8Image>) -> [f32; 3] {
    let mut sum = [0f64; 3];
    let mut n = 0u64;
    for img in images {
        for px in img.data.chunks_exact(3) {
            for (s, &v) in sum.iter_mut().zip(px) {
                *s += v as f64;
            }
        }
        n += img.data.len() as u64 / 3;
    }
    if n == 0 {
        return [0.0; 3];
    }
    sum.map(|s| (s / n as f64) as f32)
}

/// Class-balanced sampling: each batch slot first draws a label uniformly among the labels
/// that have patches, then a patch uniformly within that label. Background patches are
/// usually the large majority (R-CNN labelling gives tens of background proposals per
/// object), and uniform sampling over patches would train a background detector.
#[derive(Debug, Clone)]
pub struct BalancedSampler {
    by_label: Vec<Vec<usize>>,
}

impl BalancedSampler {
    /// Index the patches by label (`labels[i]` is patch `i`'s label).
    pub fn new(labels: &[usize], n_labels: usize) -> Self {
        let mut by_label = vec![Vec::new(); n_labels];
        for (i, &l) in labels.iter().enumerate() {
            by_label[l].push(i);
        }
        by_label.retain(|v| !v.is_empty());
        Self { by_label }
    }

    /// `n` patch indices.
    pub fn batch(&self, n: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
        (0..n)
            .map(|_| {
                let group = &self.by_label[rng.random_range(0..self.by_label.len())];
                group[rng.random_range(0..group.len())]
            })
            .collect()
    }
}

/// FNV-1a, 64 bit: a stable fingerprint of the training data for checkpoint matching
/// (`std`'s hasher is not stable across Rust versions; a few lines do not justify a crate).
#[derive(Debug, Clone, Copy)]
pub struct Fnv(u64);

impl Default for Fnv {
    fn default() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv {
    /// Mix in bytes.
    pub fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }

    /// The hash.
    pub fn finish(self) -> u64 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn resampling_a_2x2_image_to_4x4_interpolates() {
        let mut img = Rgb8Image::new(2, 2);
        img.put(0, 0, [0, 0, 0]);
        img.put(1, 0, [100, 0, 0]);
        img.put(0, 1, [0, 0, 0]);
        img.put(1, 1, [100, 0, 0]);
        let mut out = vec![0.0; 3 * 16];
        sample_into(&img, Window::full(&img), 4, [0.0; 3], 1.0, &mut out);
        // Output centres map to source x = -0.25, 0.25, 0.75, 1.25 -> clamped 0, 0.25, 0.75, 1.
        assert_eq!(&out[0..4], &[0.0, 25.0, 75.0, 100.0]);
        // Flipped, with mean 50 and scale 0.5.
        let w = Window { flip: true, ..Window::full(&img) };
        sample_into(&img, w, 4, [50.0, 0.0, 0.0], 0.5, &mut out);
        assert_eq!(&out[4..8], &[25.0, 12.5, -12.5, -25.0]);
    }

    /// The resampling against the formula written out per output value (its form before the
    /// columns' table), bit for bit: three channels that differ, a crop that is not
    /// a whole number of pixels, both flips, an output larger and smaller than the source.
    #[test]
    fn resampling_equals_the_formula_per_value() {
        let mut rng = ChaCha8Rng::seed_from_u64(26);
        let mut img = Rgb8Image::new(13, 9);
        for v in img.data.iter_mut() {
            *v = rng.random_range(0..=255);
        }
        let (mean, scale) = ([101.5, 7.25, 200.0], 0.0173);
        for side in [5usize, 17] {
            for flip in [false, true] {
                let w = Window { x0: 1.3, y0: 0.7, w: 10.9, h: 7.6, flip };
                let mut out = vec![f32::NAN; 3 * side * side];
                sample_into(&img, w, side, mean, scale, &mut out);
                let (sx, sy) = (w.w / side as f32, w.h / side as f32);
                let px = |v: usize, u: usize, c: usize| img.data[(v * 13 + u) * 3 + c] as f32;
                for y in 0..side {
                    let fy = (w.y0 + (y as f32 + 0.5) * sy - 0.5).clamp(0.0, 8.0);
                    let (y0, ty) = (fy.floor() as usize, fy - fy.floor());
                    let y1 = (y0 + 1).min(8);
                    for x in 0..side {
                        let xo = if flip { side - 1 - x } else { x };
                        let fx = (w.x0 + (xo as f32 + 0.5) * sx - 0.5).clamp(0.0, 12.0);
                        let (x0, tx) = (fx.floor() as usize, fx - fx.floor());
                        let x1 = (x0 + 1).min(12);
                        for c in 0..3 {
                            let top = px(y0, x0, c) * (1.0 - tx) + px(y0, x1, c) * tx;
                            let bot = px(y1, x0, c) * (1.0 - tx) + px(y1, x1, c) * tx;
                            let want = (top * (1.0 - ty) + bot * ty - mean[c]) * scale;
                            let got = out[c * side * side + y * side + x];
                            assert_eq!(
                                got.to_bits(),
                                want.to_bits(),
                                "side {side} flip {flip} ({x}, {y}) c{c}: {got} vs {want}"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn balanced_sampler_gives_each_label_its_share() {
        // 990 background (label 2), 10 of label 0, none of label 1.
        let labels: Vec<usize> = (0..1000).map(|i| if i < 10 { 0 } else { 2 }).collect();
        let s = BalancedSampler::new(&labels, 3);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let b = s.batch(2000, &mut rng);
        let zeros = b.iter().filter(|&&i| labels[i] == 0).count();
        assert!((900..1100).contains(&zeros), "{zeros}");
    }

    #[test]
    fn channel_mean_weights_by_pixels() {
        let mut a = Rgb8Image::new(1, 1);
        a.put(0, 0, [30, 0, 0]);
        let mut b = Rgb8Image::new(3, 1);
        for i in 0..3 {
            b.put(i, 0, [10, 4, 0]);
        }
        assert_eq!(channel_mean([&a, &b].into_iter()), [15.0, 3.0, 0.0]);
    }
}
