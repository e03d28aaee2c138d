//! The convolutions' arithmetic on f32 slices, shared by training (`conv.rs`'s backend
//! extension) and scoring (`infer.rs`): per group an im2col matrix and a faer GEMM, one tile of
//! images at a time.
//!
//! Why tiles: one im2col matrix for the whole batch (conv2 of `alexnet_small` at a batch of 32
//! is 600 rows by 7200 columns, 17 MB a group) is written out to memory and read back from
//! there by the GEMM, and on this machine's Zen 2 cores faer then ran at 41-43 GFLOP/s; the
//! same product over tiles of one or two images whose columns are still in cache ran at 75-85
//! (a probe of the layer shapes). So each tile's columns are built into a buffer of
//! about [`TILE_BYTES`] and multiplied at once, and the backward pass builds them again tile by
//! tile rather than keeping the whole batch's (256 MB for the full AlexNet's conv1 at a batch
//! of 128). The ReLU's mask, the bias and the layout changes ride on the copies in and out of
//! the tiles instead of passes of their own.
//!
//! Parallel work: the batch is cut into at most [`CHUNKS`] runs of images, whatever the number
//! of threads; the forward pass's tiles and the backward pass's runs go to rayon, each GEMM on
//! the thread that runs it (or on all of them where there are fewer pieces than threads). The
//! weight and bias gradients are summed within a run tile by tile and then over the runs in
//! order, so the same inputs give the same bits at any number of threads (a test holds it).
//!
//! Maps are channel-major, `[c, n, h, w]`: a GEMM's output rows are the next layer's channel
//! planes. One thing to know about faer 0.24.4: a product into a row-major destination with a
//! row stride larger than its width crashed (a segmentation fault inside its AVX2 kernel, on
//! this machine), so every product here writes a contiguous buffer.

use crate::scratch::Scratch;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;
use std::ops::Range;

/// Bytes of one group's im2col columns a tile holds, at least one image's: faer's GEMM keeps
/// its speed on the columns up to 1-2 MB on this machine (512 KB of L2 a core) and loses about
/// half of it by 4-8 MB (the probe above).
const TILE_BYTES: usize = 1 << 20;

/// The most runs of images a batch is cut into: enough to share between the threads of a
/// small machine, few enough that the runs' weight gradients cost nothing to add up.
const CHUNKS: usize = 16;

/// The sizes of one convolution: a grouped 2D convolution with square kernels, one stride and
/// one padding on every side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Geometry {
    pub(crate) n: usize,
    pub(crate) c_in: usize,
    pub(crate) h: usize,
    pub(crate) w: usize,
    pub(crate) c_out: usize,
    pub(crate) k: usize,
    pub(crate) stride: usize,
    pub(crate) pad: usize,
    pub(crate) groups: usize,
    pub(crate) oh: usize,
    pub(crate) ow: usize,
}

impl Geometry {
    /// From the input's channel-major shape `[c_in, n, h, w]` and the weight's
    /// `[c_out, c_in / groups, k, k]`. Panics where they do not fit each other (the callers'
    /// tensors come from a network built with these sizes).
    pub(crate) fn new(x: [usize; 4], weight: [usize; 4], stride: usize, pad: usize, groups: usize) -> Self {
        let [c_in, n, h, w] = x;
        let (c_out, k) = (weight[0], weight[2]);
        assert!(
            groups > 0 && c_in % groups == 0 && c_out % groups == 0 && weight[1] * groups == c_in && weight[3] == k,
            "convolution: input {x:?} and weight {weight:?} do not fit {groups} groups of square kernels"
        );
        assert!(
            stride > 0 && k > 0 && h + 2 * pad >= k && w + 2 * pad >= k,
            "convolution: a {k}x{k} kernel does not fit the {h}x{w} input padded by {pad}"
        );
        let oh = (h + 2 * pad - k) / stride + 1;
        let ow = (w + 2 * pad - k) / stride + 1;
        Self { n, c_in, h, w, c_out, k, stride, pad, groups, oh, ow }
    }

    /// Rows of one group's im2col matrix (`c_in / groups * k * k`).
    pub(crate) fn rows(&self) -> usize {
        self.c_in / self.groups * self.k * self.k
    }

    /// Output values of one channel (`n * oh * ow`).
    pub(crate) fn cols(&self) -> usize {
        self.n * self.oh * self.ow
    }

    /// Columns of a padded plane's column phase (see [`pad_planes`]).
    fn phase_width(&self) -> usize {
        (self.w + 2 * self.pad).div_ceil(self.stride)
    }

    /// Values of one group's phase planes of `count` images, and the slack after them.
    fn padded_planes(&self, count: usize) -> usize {
        self.c_in / self.groups * self.stride * count * (self.h + 2 * self.pad) * self.phase_width() + SLACK
    }

    /// The runs of images the work is cut into.
    fn chunks(&self) -> Vec<Range<usize>> {
        let per = self.n.div_ceil(CHUNKS).max(1);
        (0..self.n).step_by(per).map(|s| s..(s + per).min(self.n)).collect()
    }

    /// Images in a tile: as many as keep one group's columns within [`TILE_BYTES`], at least one.
    fn tile_images(&self) -> usize {
        let per_image = self.rows() * self.oh * self.ow * size_of::<f32>();
        (TILE_BYTES / per_image.max(1)).max(1)
    }

    /// The convolution whose output is this one's input gradient, where one exists: at stride 1
    /// with `pad < k`, the gradient of the input `[c_in, count, h, w]` is the output's gradient
    /// `[c_out, count, oh, ow]` framed by `k - 1 - pad` zeros and convolved (groups kept) with
    /// the kernels flipped in both axes and their in and out channels swapped
    /// ([`flipped_kernels`]). `None` at other strides and paddings.
    fn transposed(&self, count: usize) -> Option<Geometry> {
        (self.stride == 1 && self.pad < self.k).then(|| {
            let og = self.c_out / self.groups;
            Geometry::new(
                [self.c_out, count, self.oh, self.ow],
                [self.c_in, og, self.k, self.k],
                1,
                self.k - 1 - self.pad,
                self.groups,
            )
        })
    }

    /// The output positions `lo..hi` along one side whose input position `o * stride + offset -
    /// pad` falls inside the `size` input values (the rest read the padding).
    fn inside(&self, offset: usize, size: usize, outputs: usize) -> Range<usize> {
        let (s, p) = (self.stride, self.pad);
        let hi = (size + p).saturating_sub(offset).div_ceil(s).min(outputs);
        let lo = if offset >= p { 0 } else { (p - offset).div_ceil(s) };
        lo.min(hi)..hi
    }
}

/// `run` cut into tiles of `per` images.
fn tiles(run: Range<usize>, per: usize) -> impl Iterator<Item = Range<usize>> {
    let end = run.end;
    run.step_by(per).map(move |s| s..(s + per).min(end))
}

/// How each GEMM runs when `pieces` run at once: on its own thread, unless there are fewer
/// pieces than threads.
fn inner_par(pieces: usize) -> Par {
    if pieces < rayon::current_num_threads() { Par::rayon(0) } else { Par::Seq }
}

/// Values kept free after a tile's padded planes and its columns: [`im2col`] copies each output
/// row of a stride-1 layer in whole blocks of 8 values, reading and writing up to 7 past its end.
const SLACK: usize = 8;

/// Group `gi`'s channels of images `images` of the channel-major input `x`, each plane framed by
/// `pad` zeros and split into its `stride` column phases, into `padded` `[c_in / groups, stride,
/// images.len(), h + 2 pad, ceil((w + 2 pad) / stride)]`: phase `f` holds the padded columns
/// `f, f + stride, ...`, so that [`im2col`] reads every output row of any stride as one run.
fn pad_planes(x: &[f32], g: &Geometry, gi: usize, images: Range<usize>, padded: &mut [f32]) {
    let (p, s, hw, hp, wq) = (g.pad, g.stride, g.h * g.w, g.h + 2 * g.pad, g.phase_width());
    let (cg, count) = (g.c_in / g.groups, images.len());
    for (j, planes) in padded[..cg * s * count * hp * wq].chunks_exact_mut(s * count * hp * wq).enumerate() {
        let c = gi * cg + j;
        if p > 0 || s > 1 {
            planes.fill(0.0);
        }
        for (ii, i) in images.clone().enumerate() {
            let src = &x[(c * g.n + i) * hw..(c * g.n + i + 1) * hw];
            for (y, line) in src.chunks_exact(g.w).enumerate() {
                if s == 1 {
                    let at = (ii * hp + y + p) * wq + p;
                    planes[at..at + g.w].copy_from_slice(line);
                } else {
                    // Phase `f` takes the padded columns `f, f + s, ...`: input column `xq s + f - p`.
                    for f in 0..s {
                        let at = ((f * count + ii) * hp + y + p) * wq;
                        let first = p.saturating_sub(f).div_ceil(s);
                        for (xq, d) in planes[at..at + wq].iter_mut().enumerate().skip(first) {
                            match line.get(xq * s + f - p) {
                                Some(&v) => *d = v,
                                None => break,
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The im2col matrix of one group's phase planes (from [`pad_planes`], `count` images): row
/// (c, kh, kw), column (image, y, x), row-major into `cols` `[rows, count oh ow]`, which has
/// [`SLACK`] values more, as `padded` has.
///
/// Our own loop rather than `copy_from_slice` per output row: the rows are 7 to 32 values
/// long, and a call to `memcpy` for each (about 9000 per image of `alexnet_small`'s conv2) and
/// the padding's fills took more of a training step than the GEMMs they feed. A row is copied
/// in whole blocks of 8; what a block writes past the row lands on the next row's start,
/// written after it (rows go in increasing order), or in the slack.
fn im2col(padded: &[f32], g: &Geometry, count: usize, cols: &mut [f32]) {
    let (k, s, ohw, ow) = (g.k, g.stride, g.oh * g.ow, g.ow);
    let (hp, wq) = (g.h + 2 * g.pad, g.phase_width());
    let t = count * ohw;
    let blocks = ow.div_ceil(8);
    for r in 0..g.rows() {
        let (c, kh, kw) = (r / (k * k), (r / k) % k, r % k);
        for i in 0..count {
            let src = &padded[((c * s + kw % s) * count + i) * hp * wq..];
            let base = r * t + i * ohw;
            for yo in 0..g.oh {
                let (from, at) = ((yo * s + kh) * wq + kw / s, base + yo * ow);
                let (dst, src) = (&mut cols[at..at + 8 * blocks], &src[from..from + 8 * blocks]);
                // As fixed-size arrays, so that each block is one vector load and store rather
                // than a `memmove` call of a length the compiler does not know.
                for (d, v) in dst.as_chunks_mut::<8>().0.iter_mut().zip(src.as_chunks::<8>().0) {
                    *d = *v;
                }
            }
        }
    }
}

/// The adjoint of [`im2col`] for one group: each value of the columns' gradient `dcols`
/// `[rows, count oh ow]` (images `first..first + count` of a run of `imgs`) added to the input
/// position it was read from, in `dx` `[c_in / groups, imgs, h, w]`; padding positions drop.
fn col2im(dcols: &[f32], g: &Geometry, first: usize, count: usize, imgs: usize, dx: &mut [f32]) {
    let (k, s, p, hw, ohw, ow) = (g.k, g.stride, g.pad, g.h * g.w, g.oh * g.ow, g.ow);
    for (r, row) in dcols[..g.rows() * count * ohw].chunks_exact(count * ohw).enumerate() {
        let (c, kh, kw) = (r / (k * k), (r / k) % k, r % k);
        let (ys, xs) = (g.inside(kh, g.h, g.oh), g.inside(kw, g.w, ow));
        for (i, src) in row.chunks_exact(ohw).enumerate() {
            let plane = &mut dx[(c * imgs + first + i) * hw..(c * imgs + first + i + 1) * hw];
            for yo in ys.clone() {
                let sy = yo * s + kh - p;
                let (line, src) = (&mut plane[sy * g.w..(sy + 1) * g.w], &src[yo * ow..(yo + 1) * ow]);
                if s == 1 {
                    for (d, v) in line[xs.start + kw - p..xs.end + kw - p].iter_mut().zip(&src[xs.clone()]) {
                        *d += v;
                    }
                } else {
                    for xo in xs.clone() {
                        line[xo * s + kw - p] += src[xo];
                    }
                }
            }
        }
    }
}

/// Adds `bias[c]` to each plane `c` (`plane` values each) of `out`, and with `relu` rectifies
/// the sums as burn's `relu` does (zero where `v <= 0`, a NaN stays).
fn add_bias(out: &mut [f32], plane: usize, bias: &[f32], relu: bool) {
    for (row, b) in out.chunks_exact_mut(plane).zip(bias) {
        for v in row {
            let s = *v + b;
            *v = if relu && s <= 0.0 { 0.0 } else { s };
        }
    }
}

/// `d = v` where `y <= 0` is false, else 0 (burn's `relu_backward`), as a bit mask: the compiler
/// made the `if` it replaces a branch per value, which mispredicts about half the time (which
/// values pass is data); the mask is a compare and an and.
fn relu_mask(d: &mut [f32], v: &[f32], y: &[f32]) {
    for ((d, v), y) in d.iter_mut().zip(v).zip(y) {
        *d = f32::from_bits(v.to_bits() & ((*y <= 0.0) as u32).wrapping_sub(1));
    }
}

/// The kernels of [`Geometry::transposed`]: `[c_in, c_out / groups, k, k]`, kernel `(j, o)` of
/// group `gi` being kernel `(o, j)` of `weight` `[c_out, c_in / groups, k, k]` turned half a
/// turn (`(a, b)` from `(k - 1 - a, k - 1 - b)`).
fn flipped_kernels(weight: &[f32], g: &Geometry) -> Vec<f32> {
    let (og, cg, kk) = (g.c_out / g.groups, g.c_in / g.groups, g.k * g.k);
    let mut out = vec![0f32; weight.len()];
    for gi in 0..g.groups {
        for j in 0..cg {
            for o in 0..og {
                let from = &weight[((gi * og + o) * cg + j) * kk..][..kk];
                let to = &mut out[((gi * cg + j) * og + o) * kk..][..kk];
                for (t, f) in to.iter_mut().zip(from.iter().rev()) {
                    *t = *f;
                }
            }
        }
    }
    out
}

/// The sum of `v` in eight lanes (the compiler keeps a plain `iter().sum()` in order, one
/// addition's latency a value).
fn sum(v: &[f32]) -> f32 {
    let mut lanes = [0f32; 8];
    let mut it = v.chunks_exact(8);
    for c in &mut it {
        for (a, x) in lanes.iter_mut().zip(c) {
            *a += x;
        }
    }
    lanes.iter().sum::<f32>() + it.remainder().iter().sum::<f32>()
}

fn product(par: Par, accum: Accum, dst: MatMut<'_, f32>, lhs: MatRef<'_, f32>, rhs: MatRef<'_, f32>) {
    faer::linalg::matmul::matmul(dst, accum, lhs, rhs, 1.0, par);
}

/// Group `gi`'s kernels `[c_out / groups, rows]` of `weight`.
fn group_weight<'a>(weight: &'a [f32], g: &Geometry, gi: usize) -> MatRef<'a, f32> {
    let (og, rows) = (g.c_out / g.groups, g.rows());
    MatRef::from_row_major_slice(&weight[gi * og * rows..(gi + 1) * og * rows], og, rows)
}

/// Channel-major maps `[channels, n, ...]` from pieces that each hold `channels` planes of
/// their own consecutive images: `(values a channel, values)` in image order.
fn join_channels(pieces: &[(usize, &[f32])], channels: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(pieces.iter().map(|(per, _)| per * channels).sum());
    for c in 0..channels {
        for &(per, values) in pieces {
            out.extend_from_slice(&values[c * per..(c + 1) * per]);
        }
    }
    out
}

/// Group `gi`'s output `[c_out / groups, count oh ow]` (before the bias) for images `images` of
/// `x`, into `out`, through its phase planes in `padded` and its columns in `cols`: what the
/// forward pass does for each tile, and the backward pass for the input's gradient as a
/// convolution ([`Geometry::transposed`]).
#[allow(clippy::too_many_arguments)] // the convolution's operands and its three buffers
fn convolve_group(
    par: Par,
    x: &[f32],
    weight: &[f32],
    g: &Geometry,
    gi: usize,
    images: Range<usize>,
    padded: &mut [f32],
    cols: &mut [f32],
    out: &mut [f32],
) {
    let (rows, og, t) = (g.rows(), g.c_out / g.groups, images.len() * g.oh * g.ow);
    let count = images.len();
    pad_planes(x, g, gi, images, padded);
    im2col(padded, g, count, cols);
    product(
        par,
        Accum::Replace,
        MatMut::from_row_major_slice_mut(&mut out[..og * t], og, t),
        group_weight(weight, g, gi),
        MatRef::from_row_major_slice(&cols[..rows * t], rows, t),
    );
}

/// The convolution `[c_out, n, oh, ow]` of the channel-major input `x` `[c_in, n, h, w]` with
/// `weight` `[c_out, c_in / groups, k, k]` and `bias` `[c_out]`, rectified when `relu`.
pub(crate) fn forward(x: &[f32], weight: &[f32], bias: &[f32], g: &Geometry, relu: bool) -> Vec<f32> {
    forward_tiled(x, weight, bias, g, relu, g.tile_images())
}

fn forward_tiled(x: &[f32], weight: &[f32], bias: &[f32], g: &Geometry, relu: bool, per: usize) -> Vec<f32> {
    let (rows, og, ohw) = (g.rows(), g.c_out / g.groups, g.oh * g.ow);
    let tiles: Vec<Range<usize>> = g.chunks().into_iter().flat_map(|run| tiles(run, per)).collect();
    let par = inner_par(tiles.len());
    let parts: Vec<Scratch> = tiles
        .par_iter()
        .map(|images| {
            let t = images.len() * ohw;
            // All three written in full before they are read.
            let mut padded = Scratch::dirty(g.padded_planes(images.len()));
            let mut cols = Scratch::dirty(rows * t + SLACK);
            let mut out = Scratch::dirty(g.c_out * t);
            for gi in 0..g.groups {
                let out = &mut out[gi * og * t..(gi + 1) * og * t];
                convolve_group(par, x, weight, g, gi, images.clone(), &mut padded, &mut cols, out);
            }
            add_bias(&mut out, t, bias, relu);
            out
        })
        .collect();
    let pieces: Vec<(usize, &[f32])> =
        tiles.iter().zip(&parts).map(|(images, part)| (images.len() * ohw, &part[..])).collect();
    join_channels(&pieces, g.c_out)
}

/// The gradients of one convolution: the bias's always, the weight's and the input's where
/// they were asked for.
#[derive(Debug)]
pub(crate) struct Gradients {
    /// `[c_out]`.
    pub(crate) bias: Vec<f32>,
    /// `[c_out, c_in / groups, k, k]`.
    pub(crate) weight: Option<Vec<f32>>,
    /// `[c_in, n, h, w]`, channel-major as the input.
    pub(crate) input: Option<Vec<f32>>,
}

/// One run's share of the gradients.
struct Part {
    bias: Vec<f32>,
    weight: Option<Scratch>,
    /// `[c_in, imgs, h, w]` for the run's `imgs` images.
    input: Option<Scratch>,
}

/// The gradients of [`forward`] at input `x` given the output's gradient `dy` `[c_out, n, oh,
/// ow]`; `relu_output` is the forward pass's (rectified) output where the ReLU was fused in,
/// and the gradient passes only where it is positive (burn's `relu_backward`).
pub(crate) fn backward(
    x: &[f32],
    weight: &[f32],
    dy: &[f32],
    relu_output: Option<&[f32]>,
    g: &Geometry,
    want_weight: bool,
    want_input: bool,
) -> Gradients {
    backward_tiled(x, weight, dy, relu_output, g, want_weight, want_input, g.tile_images())
}

#[allow(clippy::too_many_arguments)] // `backward`'s, and the tile size the tests vary
fn backward_tiled(
    x: &[f32],
    weight: &[f32],
    dy: &[f32],
    relu_output: Option<&[f32]>,
    g: &Geometry,
    want_weight: bool,
    want_input: bool,
    per: usize,
) -> Gradients {
    let (rows, og, cg, ohw, hw, n_cols) =
        (g.rows(), g.c_out / g.groups, g.c_in / g.groups, g.oh * g.ow, g.h * g.w, g.cols());
    let chunks = g.chunks();
    let par = inner_par(chunks.len());
    // The input's gradient as a convolution where there is one ([`Geometry::transposed`]): a
    // GEMM as deep as the kernels and the columns built by [`im2col`]'s block copies, instead
    // of one only as deep as a group's output channels and [`col2im`]'s scattered additions,
    // which at 7 to 15 values a row took a fifth of `alexnet_small`'s training step (`perf`,
    // at b80f043; a copy of the same additions in blocks of 8 was slower still).
    let flipped = (want_input && g.transposed(1).is_some()).then(|| flipped_kernels(weight, g));
    let parts: Vec<Part> = chunks
        .par_iter()
        .map(|run| {
            let imgs = run.len();
            let mut part = Part {
                bias: vec![0f32; g.c_out],
                // Replaced by the first tile's product, then added to.
                weight: want_weight.then(|| Scratch::dirty(g.c_out * rows)),
                // Written in full by the transposed convolution's tiles; added to by `col2im`.
                input: want_input.then(|| {
                    if flipped.is_some() {
                        Scratch::dirty(g.c_in * imgs * hw)
                    } else {
                        Scratch::zeroed(g.c_in * imgs * hw)
                    }
                }),
            };
            // One set of tile buffers for the run, sized for its largest tile: the output's
            // gradient, the columns (then their gradient) and the phase planes, each written in
            // full for a tile before it is read.
            let most = per.min(imgs);
            let mut d = Scratch::dirty(g.c_out * most * ohw);
            let mut cols = Scratch::dirty(rows * most * ohw + SLACK);
            let mut padded = Scratch::dirty(if want_weight { g.padded_planes(most) } else { 0 });
            // The transposed convolution's phase planes, columns and output `[c_in / groups, most h w]`.
            let mut t_bufs = flipped.as_ref().and(g.transposed(most)).map(|gt| {
                let dirty = Scratch::dirty;
                (dirty(gt.padded_planes(most)), dirty(gt.rows() * most * hw + SLACK), dirty(cg * most * hw))
            });
            for (ti, images) in tiles(run.clone(), per).enumerate() {
                let t = images.len() * ohw;
                // The tile's output gradient `[c_out, t]`, through the ReLU's mask.
                let d = &mut d[..g.c_out * t];
                for (c, (dst, db)) in d.chunks_exact_mut(t).zip(part.bias.iter_mut()).enumerate() {
                    let at = c * n_cols + images.start * ohw;
                    let src = &dy[at..at + t];
                    match relu_output {
                        Some(y) => relu_mask(dst, src, &y[at..at + t]),
                        None => dst.copy_from_slice(src),
                    }
                    *db += sum(dst);
                }
                // The tile's columns for the weight's gradient, then the columns' gradient in
                // the same buffer.
                for gi in 0..g.groups {
                    let dyg = MatRef::from_row_major_slice(&d[gi * og * t..(gi + 1) * og * t], og, t);
                    if let Some(dw) = part.weight.as_mut() {
                        pad_planes(x, g, gi, images.clone(), &mut padded);
                        im2col(&padded, g, images.len(), &mut cols);
                        product(
                            par,
                            if ti == 0 { Accum::Replace } else { Accum::Add },
                            MatMut::from_row_major_slice_mut(&mut dw[gi * og * rows..(gi + 1) * og * rows], og, rows),
                            dyg,
                            MatRef::from_row_major_slice(&cols[..rows * t], rows, t).transpose(),
                        );
                    }
                    let first = images.start - run.start;
                    if let (Some(dx), Some(flipped), Some((t_padded, t_cols, t_out)), Some(gt)) =
                        (part.input.as_mut(), &flipped, t_bufs.as_mut(), g.transposed(images.len()))
                    {
                        let th = images.len() * hw;
                        convolve_group(par, d, flipped, &gt, gi, 0..images.len(), t_padded, t_cols, t_out);
                        for (j, plane) in t_out[..cg * th].chunks_exact(th).enumerate() {
                            let at = ((gi * cg + j) * imgs + first) * hw;
                            dx[at..at + th].copy_from_slice(plane);
                        }
                    } else if let Some(dx) = part.input.as_mut() {
                        product(
                            par,
                            Accum::Replace,
                            MatMut::from_row_major_slice_mut(&mut cols[..rows * t], rows, t),
                            group_weight(weight, g, gi).transpose(),
                            dyg,
                        );
                        let group = &mut dx[gi * cg * imgs * hw..(gi + 1) * cg * imgs * hw];
                        col2im(&cols, g, first, images.len(), imgs, group);
                    }
                }
            }
            part
        })
        .collect();
    let mut bias = vec![0f32; g.c_out];
    for p in &parts {
        for (b, v) in bias.iter_mut().zip(&p.bias) {
            *b += v;
        }
    }
    let weight = want_weight.then(|| {
        let mut dw = vec![0f32; g.c_out * rows];
        dw.par_chunks_mut(4096).enumerate().for_each(|(i, dst)| {
            for p in &parts {
                if let Some(w) = &p.weight {
                    for (d, v) in dst.iter_mut().zip(&w[i * 4096..]) {
                        *d += v;
                    }
                }
            }
        });
        dw
    });
    let input = want_input.then(|| {
        let pieces: Vec<(usize, &[f32])> =
            chunks.iter().zip(&parts).filter_map(|(run, p)| p.input.as_deref().map(|v| (run.len() * hw, v))).collect();
        join_channels(&pieces, g.c_in)
    });
    Gradients { bias, weight, input }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The convolution and its gradients written out as sums over every index, in f64.
    struct Reference {
        y: Vec<f64>,
        dx: Vec<f64>,
        dw: Vec<f64>,
        db: Vec<f64>,
    }

    fn reference(x: &[f32], w: &[f32], b: &[f32], dy: &[f32], g: &Geometry, relu: bool) -> Reference {
        let (cg, og, k) = (g.c_in / g.groups, g.c_out / g.groups, g.k);
        let at = |c: usize, i: usize, y: usize, xx: usize| ((c * g.n + i) * g.h + y) * g.w + xx;
        let out_at = |c: usize, i: usize, y: usize, xx: usize| ((c * g.n + i) * g.oh + y) * g.ow + xx;
        let mut y = vec![0f64; g.c_out * g.cols()];
        let (mut dx, mut dw, mut db) = (vec![0f64; x.len()], vec![0f64; w.len()], vec![0f64; g.c_out]);
        for co in 0..g.c_out {
            let gi = co / og;
            for i in 0..g.n {
                for yo in 0..g.oh {
                    for xo in 0..g.ow {
                        let mut s = b[co] as f64;
                        let mut taps = Vec::new();
                        for ci in 0..cg {
                            for kh in 0..k {
                                for kw in 0..k {
                                    let (sy, sx) = (
                                        (yo * g.stride + kh) as isize - g.pad as isize,
                                        (xo * g.stride + kw) as isize - g.pad as isize,
                                    );
                                    if sy < 0 || sx < 0 || sy >= g.h as isize || sx >= g.w as isize {
                                        continue;
                                    }
                                    let xi = at(gi * cg + ci, i, sy as usize, sx as usize);
                                    let wi = ((co * cg + ci) * k + kh) * k + kw;
                                    s += x[xi] as f64 * w[wi] as f64;
                                    taps.push((xi, wi));
                                }
                            }
                        }
                        let o = out_at(co, i, yo, xo);
                        let pass = !relu || s > 0.0;
                        y[o] = if pass { s } else { 0.0 };
                        let d = if pass { dy[o] as f64 } else { 0.0 };
                        db[co] += d;
                        for (xi, wi) in taps {
                            dx[xi] += d * w[wi] as f64;
                            dw[wi] += d * x[xi] as f64;
                        }
                    }
                }
            }
        }
        Reference { y, dx, dw, db }
    }

    fn close(what: &str, got: &[f32], want: &[f64]) {
        assert_eq!(got.len(), want.len(), "{what}: length");
        let scale = want.iter().fold(0f64, |a, v| a.max(v.abs())).max(1.0);
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert!((*g as f64 - w).abs() <= 1e-5 * scale, "{what}[{i}]: {g} vs {w}");
        }
    }

    /// Forward and backward against the written-out sums, over strides 1 to 4, paddings 0 to
    /// 2, one and two groups, batches that leave a short last run, tiles of one image to the
    /// whole run (so the weight's gradient is added over several tiles), with and without the
    /// ReLU; and the same bits on one thread and on four.
    #[test]
    fn tiled_convolution_equals_the_written_out_sums() {
        let mut rng = ChaCha8Rng::seed_from_u64(24);
        // (n, c_in, side, c_out, k, stride, pad, groups)
        for &(n, c_in, side, c_out, k, stride, pad, groups) in &[
            (3, 3, 9, 4, 3, 1, 1, 1),
            (35, 2, 7, 4, 5, 2, 2, 2),
            (5, 4, 11, 6, 3, 4, 0, 2),
            (2, 3, 6, 2, 6, 1, 2, 1),
            (34, 4, 5, 4, 3, 1, 1, 2),
        ] {
            let g = Geometry::new([c_in, n, side, side], [c_out, c_in / groups, k, k], stride, pad, groups);
            let x: Vec<f32> = (0..c_in * n * side * side).map(|_| rng.random_range(-1.0f32..1.0)).collect();
            let w: Vec<f32> = (0..c_out * g.rows()).map(|_| rng.random_range(-1.0f32..1.0)).collect();
            let b: Vec<f32> = (0..c_out).map(|_| rng.random_range(-0.5f32..0.5)).collect();
            let dy: Vec<f32> = (0..c_out * g.cols()).map(|_| rng.random_range(-1.0f32..1.0)).collect();
            for relu in [false, true] {
                let want = reference(&x, &w, &b, &dy, &g, relu);
                // y, dx, dw, db of the first run with tiles of two images.
                let mut first: Option<[Vec<f32>; 4]> = None;
                for per in [1, 2, 3, n] {
                    for threads in [1, 4] {
                        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                        let (y, grads) = pool.install(|| {
                            let y = forward_tiled(&x, &w, &b, &g, relu, per);
                            let grads = backward_tiled(&x, &w, &dy, relu.then_some(&y[..]), &g, true, true, per);
                            (y, grads)
                        });
                        let what =
                            format!("n{n} k{k} s{stride} p{pad} g{groups} relu {relu} tile {per} threads {threads}");
                        close(&format!("{what}: y"), &y, &want.y);
                        let (dw, dx) = (grads.weight.unwrap(), grads.input.unwrap());
                        close(&format!("{what}: dx"), &dx, &want.dx);
                        close(&format!("{what}: dw"), &dw, &want.dw);
                        close(&format!("{what}: db"), &grads.bias, &want.db);
                        // The same tiles give the same bits on any number of threads.
                        if per == 2 {
                            match &first {
                                None => first = Some([y, dx, dw, grads.bias]),
                                Some(f) => {
                                    assert!(*f == [y, dx, dw, grads.bias], "{what}: bits differ from one thread's")
                                }
                            }
                        }
                    }
                }
            }
        }
        // Only what was asked for.
        let g = Geometry::new([2, 1, 4, 4], [2, 2, 3, 3], 1, 1, 1);
        let grads = backward(&[0.5; 32], &[0.1; 36], &[1.0; 32], None, &g, false, false);
        assert!(grads.weight.is_none() && grads.input.is_none());
        assert_eq!(grads.bias, vec![16.0, 16.0]);
    }

    #[test]
    fn tiles_and_runs_cover_the_batch_once() {
        let g = Geometry::new([48, 32, 15, 15], [64, 24, 5, 5], 1, 2, 2);
        let runs = g.chunks();
        assert_eq!(runs.len(), 16);
        assert_eq!((runs[0].clone(), runs[15].clone()), (0..2, 30..32));
        // 600 rows x 225 pixels x 4 bytes = 540 KB an image: one image a tile.
        assert_eq!(g.tile_images(), 1);
        let g = Geometry::new([3, 35, 64, 64], [48, 3, 5, 5], 2, 2, 1);
        let runs = g.chunks();
        assert_eq!(
            runs.iter().map(|r| r.len()).collect::<Vec<_>>(),
            [3; 11].iter().copied().chain([2]).collect::<Vec<_>>()
        );
        // 75 rows x 1024 pixels x 4 bytes = 300 KB: three images.
        assert_eq!(g.tile_images(), 3);
        let cut: Vec<_> = tiles(0..7, 3).collect();
        assert_eq!(cut, vec![0..3, 3..6, 6..7]);
    }
}
