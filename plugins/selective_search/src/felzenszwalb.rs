//! Felzenszwalb-Huttenlocher graph-based segmentation (IJCV 2004), as OpenCV's
//! `cv::ximgproc::segmentation::GraphSegmentation` runs it for selective search.
//!
//! Written here rather than taken from crates.io: the one crate that implements it
//! (`graph-based-image-segmentation`) works on `opencv` crate matrices (a system OpenCV build
//! as a dependency), describes itself as slow, and uses its own threshold variants; none
//! reproduces OpenCV's exact steps (float Gaussian pre-filter, 4-neighbour edges, `k / |C|`
//! threshold, min-size pass over the sorted edges, labels in raster order), which the
//! comparison with OpenCV's selective search needs.
//!
//! Steps, each as OpenCV does it:
//! 1. the 8-bit image is converted to float and smoothed by a Gaussian of `sigma` (kernel
//!    `round(8 sigma + 1) | 1` taps, reflect-101 border);
//! 2. edges join each pixel to its right and lower neighbours (OpenCV: 4-connected; the
//!    original paper's code and [`Connectivity::Eight`] add the two diagonals), weighted by
//!    the Euclidean colour distance of the smoothed pixels;
//! 3. edges in ascending weight order join two components when the weight is at most both
//!    components' thresholds; a joined component's threshold becomes `w + k / |C|`;
//! 4. a second pass over the same order joins any two components joined by an edge where
//!    either has fewer than `min_size` pixels;
//! 5. components are numbered in raster order of their first pixel.

use serde::{Deserialize, Serialize};

/// Which neighbours a pixel is joined to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Connectivity {
    /// Left, right, up, down: OpenCV's `GraphSegmentation`.
    Four,
    /// Also the four diagonals: Felzenszwalb's original code.
    Eight,
}

/// Parameters of one segmentation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FhParams {
    /// Scale of the threshold function `k / |C|` (larger: larger components).
    pub k: f32,
    /// Gaussian pre-filter standard deviation in pixels (`<= 0` is taken as 0.001, as OpenCV).
    pub sigma: f32,
    /// Components smaller than this are merged into a neighbour.
    pub min_size: u32,
    /// Edge neighbourhood.
    pub connectivity: Connectivity,
}

/// A segmentation: a label per pixel (raster order), labels `0..count`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Segmentation {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Label of each pixel, row by row.
    pub labels: Vec<u32>,
    /// Number of segments.
    pub count: u32,
}

/// OpenCV's `borderInterpolate` for `BORDER_REFLECT_101` (`gfedcb|abcdefgh|gfedcba`).
pub(crate) fn reflect101(p: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    let mut p = p;
    loop {
        if p < 0 {
            p = -p;
        } else if p >= n {
            p = 2 * (n - 1) - p;
        } else {
            return p as usize;
        }
    }
}

/// OpenCV's `getGaussianKernel(ksize, sigma)` in float, with the size `GaussianBlur` picks
/// for a float image and `Size(0, 0)`.
fn gaussian_kernel(sigma: f32) -> Vec<f32> {
    let sigma = f64::from(sigma);
    let ksize = (((sigma * 8.0 + 1.0).round() as i64) | 1).max(1) as usize;
    let c = (ksize as f64 - 1.0) * 0.5;
    let mut k: Vec<f64> = (0..ksize).map(|i| (-(i as f64 - c).powi(2) / (2.0 * sigma * sigma)).exp()).collect();
    let s: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    k.into_iter().map(|v| v as f32).collect()
}

/// Separable Gaussian blur of an interleaved float image with `channels` channels.
fn blur(src: &[f32], width: usize, height: usize, channels: usize, sigma: f32) -> Vec<f32> {
    let kernel = gaussian_kernel(sigma);
    let r = (kernel.len() / 2) as isize;
    let mut tmp = vec![0f32; src.len()];
    for y in 0..height {
        for x in 0..width {
            for c in 0..channels {
                let mut acc = 0f32;
                for (t, &kv) in kernel.iter().enumerate() {
                    let xx = reflect101(x as isize + t as isize - r, width);
                    acc += kv * src[(y * width + xx) * channels + c];
                }
                tmp[(y * width + x) * channels + c] = acc;
            }
        }
    }
    let mut out = vec![0f32; src.len()];
    for y in 0..height {
        for (t, &kv) in kernel.iter().enumerate() {
            let yy = reflect101(y as isize + t as isize - r, height);
            let row_in = &tmp[yy * width * channels..(yy + 1) * width * channels];
            let row_out = &mut out[y * width * channels..(y + 1) * width * channels];
            for (o, &i) in row_out.iter_mut().zip(row_in) {
                *o += kv * i;
            }
        }
    }
    out
}

/// Union-find with union by size and path compression.
pub(crate) struct DisjointSets {
    parent: Vec<u32>,
    size: Vec<u32>,
}

impl DisjointSets {
    pub(crate) fn new(n: usize) -> Self {
        Self { parent: (0..n as u32).collect(), size: vec![1; n] }
    }

    pub(crate) fn find(&mut self, p: u32) -> u32 {
        let mut root = p;
        while self.parent[root as usize] != root {
            root = self.parent[root as usize];
        }
        let mut q = p;
        while self.parent[q as usize] != root {
            let next = self.parent[q as usize];
            self.parent[q as usize] = root;
            q = next;
        }
        root
    }

    /// Join two roots; returns the new root.
    pub(crate) fn join(&mut self, a: u32, b: u32) -> u32 {
        let (big, small) = if self.size[a as usize] < self.size[b as usize] { (b, a) } else { (a, b) };
        self.parent[small as usize] = big;
        self.size[big as usize] += self.size[small as usize];
        big
    }

    pub(crate) fn size(&self, root: u32) -> u32 {
        self.size[root as usize]
    }
}

/// Segment an interleaved 8-bit image of `channels` channels (`data.len()` must be
/// `width * height * channels`; an empty image gives zero segments).
pub fn segment(data: &[u8], width: u32, height: u32, channels: usize, params: &FhParams) -> Segmentation {
    let (w, h) = (width as usize, height as usize);
    let n = w * h;
    if n == 0 || channels == 0 || data.len() != n * channels {
        return Segmentation { width, height, labels: Vec::new(), count: 0 };
    }
    let sigma = if params.sigma <= 0.0 { 0.001 } else { params.sigma };
    let float: Vec<f32> = data.iter().map(|&v| f32::from(v)).collect();
    let img = blur(&float, w, h, channels, sigma);

    let dist = |a: usize, b: usize| -> f32 {
        let mut s = 0f32;
        for c in 0..channels {
            let d = img[a * channels + c] - img[b * channels + c];
            s += d * d;
        }
        s.sqrt()
    };
    let mut edges: Vec<(f32, u32, u32)> =
        Vec::with_capacity(n * if params.connectivity == Connectivity::Four { 2 } else { 4 });
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            if x + 1 < w {
                edges.push((dist(p, p + 1), p as u32, (p + 1) as u32));
            }
            if y + 1 < h {
                edges.push((dist(p, p + w), p as u32, (p + w) as u32));
            }
            if params.connectivity == Connectivity::Eight && y + 1 < h {
                if x + 1 < w {
                    edges.push((dist(p, p + w + 1), p as u32, (p + w + 1) as u32));
                }
                if x > 0 {
                    edges.push((dist(p, p + w - 1), p as u32, (p + w - 1) as u32));
                }
            }
        }
    }
    // Stable: equal weights keep raster order, so the result does not depend on the sort.
    edges.sort_by(|a, b| a.0.total_cmp(&b.0));

    let mut sets = DisjointSets::new(n);
    let mut threshold = vec![params.k; n];
    let mut joined = vec![false; edges.len()];
    for (e, &(wgt, a, b)) in edges.iter().enumerate() {
        let (ra, rb) = (sets.find(a), sets.find(b));
        if ra != rb && wgt <= threshold[ra as usize] && wgt <= threshold[rb as usize] {
            let r = sets.join(ra, rb);
            threshold[r as usize] = wgt + params.k / sets.size(r) as f32;
            joined[e] = true;
        }
    }
    for (e, &(_, a, b)) in edges.iter().enumerate() {
        if joined[e] {
            continue;
        }
        let (ra, rb) = (sets.find(a), sets.find(b));
        if ra != rb && (sets.size(ra) < params.min_size || sets.size(rb) < params.min_size) {
            sets.join(ra, rb);
        }
    }
    let mut mapped = vec![u32::MAX; n];
    let mut count = 0u32;
    let mut labels = Vec::with_capacity(n);
    for p in 0..n {
        let r = sets.find(p as u32) as usize;
        if mapped[r] == u32::MAX {
            mapped[r] = count;
            count += 1;
        }
        labels.push(mapped[r]);
    }
    Segmentation { width, height, labels, count }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflect101_matches_opencv() {
        // OpenCV: gfedcb|abcdefgh|gfedcba.
        assert_eq!(reflect101(-1, 8), 1);
        assert_eq!(reflect101(-3, 8), 3);
        assert_eq!(reflect101(8, 8), 6);
        assert_eq!(reflect101(9, 8), 5);
        assert_eq!(reflect101(5, 1), 0);
        assert_eq!(reflect101(-1, 2), 1);
        assert_eq!(reflect101(2, 2), 0);
    }

    #[test]
    fn kernel_is_opencvs_size_and_normalised() {
        let k = gaussian_kernel(0.8);
        assert_eq!(k.len(), 7); // round(0.8 * 8 + 1) | 1
        assert!((k.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        // exp(-1 / (2 * 0.64)) relative to the centre tap.
        assert!((k[2] / k[3] - (-1.0f32 / 1.28).exp()).abs() < 1e-6);
        assert_eq!(gaussian_kernel(0.5).len(), 5);
    }
}
