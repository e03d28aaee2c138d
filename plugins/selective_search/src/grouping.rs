//! Hierarchical grouping of an initial segmentation (selective search's core loop), with
//! OpenCV's similarity measures:
//!
//! * colour: intersection of the regions' colour histograms (25 bins per channel over
//!   `0..256`, L1-normalised over all channels together);
//! * texture: intersection of the texture histograms (10 bins for each of the 8 oriented
//!   derivative maps per channel, L1-normalised over all of them);
//! * size: `1 - (|a| + |b|) / |image|`;
//! * fill: `1 - (|bbox(a u b)| - |a| - |b|) / |image|`;
//!
//! a strategy's similarity being the mean of its measures. The most similar pair of
//! neighbouring regions is merged (histograms averaged weighted by size) until no pair is
//! left. Neighbours are OpenCV's: a pixel `(x, y)` with `x > 0` and `y > 0` links its region
//! to those of `(x - 1, y)`, `(x, y - 1)` and `(x - 1, y - 1)`.

use crate::felzenszwalb::Segmentation;
use crate::texture::ORIENTATIONS;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Colour histogram bins per channel.
pub const COLOR_BINS: usize = 25;
/// Texture histogram bins per derivative map.
pub const TEXTURE_BINS: usize = 10;

/// Which similarity measures a hierarchy combines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Strategy {
    /// Colour, fill, texture and size (equal weights).
    ColorTextureSizeFill,
    /// Fill, texture and size (equal weights).
    TextureSizeFill,
}

/// An inclusive pixel rectangle `[min_x, min_y, max_x, max_y]`.
pub type PixelRect = [u32; 4];

fn union(a: PixelRect, b: PixelRect) -> PixelRect {
    [a[0].min(b[0]), a[1].min(b[1]), a[2].max(b[2]), a[3].max(b[3])]
}

fn area(r: PixelRect) -> u64 {
    u64::from(r[2] - r[0] + 1) * u64::from(r[3] - r[1] + 1)
}

/// The initial regions of a segmentation and their features.
#[derive(Debug, Clone)]
pub struct Regions {
    /// Pixels in the image.
    pub image_size: u64,
    /// Pixels per region.
    pub sizes: Vec<u64>,
    /// Bounding rectangle per region.
    pub rects: Vec<PixelRect>,
    /// `COLOR_BINS * 3` per region, summing to 1.
    pub color: Vec<f32>,
    /// `TEXTURE_BINS * ORIENTATIONS * 3` per region, summing to 1.
    pub texture: Vec<f32>,
    /// Neighbouring pairs `(a, b)`, `a < b`, sorted, unique.
    pub pairs: Vec<(u32, u32)>,
}

/// Texture histogram length.
pub const TEXTURE_LEN: usize = TEXTURE_BINS * ORIENTATIONS * 3;
/// Colour histogram length.
pub const COLOR_LEN: usize = COLOR_BINS * 3;

impl Regions {
    /// Features of `seg`'s regions from the 3-channel 8-bit image it was made from and the
    /// texture bins of that image (`texture_bins[c * 8 + o][pixel]`, each in `0..10`).
    pub fn new(seg: &Segmentation, image: &[u8], texture_bins: &[Vec<u8>]) -> Self {
        let (w, h) = (seg.width as usize, seg.height as usize);
        let n = seg.count as usize;
        let mut sizes = vec![0u64; n];
        let mut rects = vec![[u32::MAX, u32::MAX, 0, 0]; n];
        let mut color_counts = vec![0u32; n * COLOR_LEN];
        let mut texture_counts = vec![0u32; n * TEXTURE_LEN];
        let mut pairs = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let p = y * w + x;
                let r = seg.labels[p] as usize;
                sizes[r] += 1;
                let rect = &mut rects[r];
                *rect = [rect[0].min(x as u32), rect[1].min(y as u32), rect[2].max(x as u32), rect[3].max(y as u32)];
                for c in 0..3 {
                    // calcHist's uniform bins over [0, 256): floor(v * 25 / 256).
                    let bin = usize::from(image[p * 3 + c]) * COLOR_BINS / 256;
                    color_counts[r * COLOR_LEN + c * COLOR_BINS + bin] += 1;
                }
                for (m, bins) in texture_bins.iter().enumerate() {
                    texture_counts[r * TEXTURE_LEN + m * TEXTURE_BINS + usize::from(bins[p])] += 1;
                }
                if x > 0 && y > 0 {
                    for q in [p - 1, p - w, p - w - 1] {
                        let s = seg.labels[q] as usize;
                        if s != r {
                            pairs.push((r.min(s) as u32, r.max(s) as u32));
                        }
                    }
                }
            }
        }
        pairs.sort_unstable();
        pairs.dedup();
        let normalise = |counts: Vec<u32>, len: usize| -> Vec<f32> {
            let mut out = vec![0f32; counts.len()];
            for (o, c) in out.chunks_exact_mut(len).zip(counts.chunks_exact(len)) {
                let total: u32 = c.iter().sum();
                if total > 0 {
                    for (ov, &cv) in o.iter_mut().zip(c) {
                        *ov = cv as f32 / total as f32;
                    }
                }
            }
            out
        };
        Self {
            image_size: (w * h) as u64,
            sizes,
            rects,
            color: normalise(color_counts, COLOR_LEN),
            texture: normalise(texture_counts, TEXTURE_LEN),
            pairs,
        }
    }

    /// Number of initial regions.
    pub fn len(&self) -> usize {
        self.sizes.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.sizes.is_empty()
    }
}

/// One hierarchy: every region it formed (the initial ones first, then each merge in
/// order), with its bounding rectangle and level (1 for initial regions, one more than the
/// higher of its two parts for merged ones).
#[derive(Debug, Clone, PartialEq)]
pub struct Hierarchy {
    /// Bounding rectangle of each region.
    pub rects: Vec<PixelRect>,
    /// Level of each region.
    pub levels: Vec<u32>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Candidate {
    similarity: f32,
    a: u32,
    b: u32,
}

impl Eq for Candidate {}

impl Ord for Candidate {
    fn cmp(&self, other: &Self) -> Ordering {
        // Most similar first; ties go to the older pair (smaller ids), deterministically.
        self.similarity
            .total_cmp(&other.similarity)
            .then_with(|| other.a.cmp(&self.a))
            .then_with(|| other.b.cmp(&self.b))
    }
}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// The working state: features per working slot (the smaller slot of the two merged regions
/// takes the union, as in OpenCV).
struct State<'a> {
    regions: &'a Regions,
    strategy: Strategy,
    sizes: Vec<u64>,
    rects: Vec<PixelRect>,
    color: Vec<f32>,
    texture: Vec<f32>,
}

fn intersection(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x.min(*y)).sum()
}

impl State<'_> {
    fn similarity(&self, a: usize, b: usize) -> f32 {
        let image = self.regions.image_size as f32;
        let (sa, sb) = (self.sizes[a] as f32, self.sizes[b] as f32);
        let size = (1.0 - (sa + sb) / image).clamp(0.0, 1.0);
        let fill = (1.0 - (area(union(self.rects[a], self.rects[b])) as f32 - sa - sb) / image).clamp(0.0, 1.0);
        let texture = intersection(
            &self.texture[a * TEXTURE_LEN..(a + 1) * TEXTURE_LEN],
            &self.texture[b * TEXTURE_LEN..(b + 1) * TEXTURE_LEN],
        );
        match self.strategy {
            Strategy::ColorTextureSizeFill => {
                let color = intersection(
                    &self.color[a * COLOR_LEN..(a + 1) * COLOR_LEN],
                    &self.color[b * COLOR_LEN..(b + 1) * COLOR_LEN],
                );
                (color + fill + texture + size) / 4.0
            }
            Strategy::TextureSizeFill => (fill + texture + size) / 3.0,
        }
    }

    fn merge(&mut self, a: usize, b: usize) -> usize {
        let (into, from) = (a.min(b), a.max(b));
        let (sa, sb) = (self.sizes[a] as f32, self.sizes[b] as f32);
        let mix = |h: &mut Vec<f32>, len: usize| {
            for i in 0..len {
                let v = (h[a * len + i] * sa + h[b * len + i] * sb) / (sa + sb);
                h[into * len + i] = v;
                h[from * len + i] = v;
            }
        };
        if self.strategy == Strategy::ColorTextureSizeFill {
            mix(&mut self.color, COLOR_LEN);
        }
        mix(&mut self.texture, TEXTURE_LEN);
        self.rects[into] = union(self.rects[a], self.rects[b]);
        self.sizes[into] = self.sizes[a] + self.sizes[b];
        into
    }
}

/// Group `regions` with `strategy` until no two neighbouring regions are left.
pub fn group(regions: &Regions, strategy: Strategy) -> Hierarchy {
    let n = regions.len();
    let mut state = State {
        regions,
        strategy,
        sizes: regions.sizes.clone(),
        rects: regions.rects.clone(),
        color: if strategy == Strategy::ColorTextureSizeFill { regions.color.clone() } else { Vec::new() },
        texture: regions.texture.clone(),
    };
    let mut rects = regions.rects.clone();
    let mut levels = vec![1u32; n];
    let mut slot: Vec<usize> = (0..n).collect();
    let mut alive = vec![true; n];
    let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); n];
    let mut heap = BinaryHeap::with_capacity(regions.pairs.len());
    for &(a, b) in &regions.pairs {
        neighbours[a as usize].push(b);
        neighbours[b as usize].push(a);
        heap.push(Candidate { similarity: state.similarity(a as usize, b as usize), a, b });
    }
    while let Some(Candidate { a, b, .. }) = heap.pop() {
        let (a, b) = (a as usize, b as usize);
        if !alive[a] || !alive[b] {
            continue;
        }
        let new = rects.len();
        let working = state.merge(slot[a], slot[b]);
        slot.push(working);
        rects.push(union(rects[a], rects[b]));
        levels.push(levels[a].max(levels[b]) + 1);
        alive[a] = false;
        alive[b] = false;
        alive.push(true);
        let mut around: Vec<u32> = Vec::with_capacity(neighbours[a].len() + neighbours[b].len());
        for &c in neighbours[a].iter().chain(&neighbours[b]) {
            if c as usize != a && c as usize != b && !around.contains(&c) {
                around.push(c);
            }
        }
        neighbours[a] = Vec::new();
        neighbours[b] = Vec::new();
        for &c in &around {
            let list = &mut neighbours[c as usize];
            list.retain(|&x| x as usize != a && x as usize != b);
            list.push(new as u32);
            heap.push(Candidate { similarity: state.similarity(working, slot[c as usize]), a: new as u32, b: c });
        }
        neighbours.push(around);
    }
    Hierarchy { rects, levels }
}
