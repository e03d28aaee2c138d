//! How each capture's colour camera turns rendered radiance into the 8-bit image it records.
//!
//! The renderer gives every capture the same ideal camera. Real captures differ: the paper's
//! kitchens are hand-held Kinect v2 video (a small fixed-focus sensor in indoor light, auto
//! white balance and exposure, a JPEG-compressed stream), BigBird's turntable images come
//! from a DSLR in a lit capture rig, and its background images (NYUD-V2 kitchens) from a
//! Kinect v1. The paper attributes the Turntable baselines' weakness on the kitchens to
//! exactly this gap. A [`ColourCamera`] applies one camera's image formation after rendering:
//! residual white balance, exposure, optical blur, sensor noise and compression.
//!
//! Noise and blur are specified at the camera's native resolution and scaled to the rendered
//! one: a `small` kitchen at 640x360 stands for a 1920x1080 frame downsampled by 3, which
//! averages 9 pixels (noise / 3) and shrinks blur by 3. JPEG is applied at the rendered
//! resolution with the camera's quality (an approximation: its blocks then cover more of the
//! scene than they would at native size).
//!
//! A camera whose native images are narrower than the capture's full-size images (NYUD-V2's
//! 640-wide Kinect v1 frames, which the `paper` preset stores at the kitchens' 1920 width) was
//! upsampled, which keeps its per-pixel noise; a smaller preset is that full-size image
//! downsampled, like the kitchens. So every preset keeps the `paper` preset's per-pixel noise
//! ratio between captures: noise scales with `rendered / max(native, full)` width
//! ([`ColourCamera::upsampled_to`]).

use countertop_core::Rgb8Image;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// One camera's image formation. See the module documentation.
#[derive(Debug, Clone, PartialEq)]
pub struct ColourCamera {
    /// What it stands for (`kinect_v2`, `dslr_light_box`, `kinect_v1`).
    pub name: &'static str,
    /// Per-channel gain left over by the white balance under the scene's light (R, G, B).
    pub white_balance: [f32; 3],
    /// Exposure: a gain on the rendered intensity.
    pub exposure: f32,
    /// Auto exposure's frame-to-frame variation: the gain varies by up to this fraction.
    pub exposure_jitter: f32,
    /// Width of the camera's native images (pixels); noise and blur are given at this width.
    pub native_width: u32,
    /// Width of the capture's full-size images (the `paper` preset), where that exceeds
    /// `native_width`: the native images were upsampled to it; `0` where they were not.
    /// Rendering narrower then stands for downsampling the full-size image.
    pub full_width: u32,
    /// Standard deviation of the Gaussian optical blur (lens, demosaicing), native pixels.
    pub blur_px: f32,
    /// Read noise, standard deviation in 8-bit levels, at native resolution.
    pub read_noise: f32,
    /// Shot noise: variance per level of intensity (levels), at native resolution.
    pub shot_noise: f32,
    /// Quality of the JPEG compression the camera or its stream applies; `None`: lossless.
    pub jpeg_quality: Option<u8>,
}

impl ColourCamera {
    /// A Kinect v2's colour camera in a home kitchen, white balance and exposure drawn per
    /// scene from `seed`. Indoor light (warm tungsten and LED) leaves auto white balance a
    /// warm residual: red up 2-12%, blue down 6-18%; kitchens are dimmer than a capture rig,
    /// and auto exposure moves by a few percent between frames. The 1080p sensor is small,
    /// so it is soft (1 px) and noisy in indoor light; the device sends its colour stream as
    /// JPEG (libfreenect2 decodes it), quality assumed 90.
    pub fn kinect_v2(seed: u64) -> Self {
        Self {
            native_width: 1920,
            blur_px: 1.0,
            jpeg_quality: Some(90),
            ..Self::kinect_at_home("kinect_v2", seed ^ 0xC0_1011_CA4E)
        }
    }

    /// What the Kinects in homes share: a warm residual white balance and a dimmer exposure
    /// drawn from `seed`, auto-exposure drift, and indoor-light noise. Resolution, blur and
    /// compression are the caller's.
    fn kinect_at_home(name: &'static str, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Self {
            name,
            white_balance: [rng.random_range(1.02..1.12), 1.0, rng.random_range(0.82..0.94)],
            exposure: rng.random_range(0.82..0.95),
            exposure_jitter: 0.05,
            native_width: 0,
            full_width: 0,
            blur_px: 0.0,
            read_noise: 3.0,
            shot_noise: 0.6,
            jpeg_quality: None,
        }
    }

    /// A DSLR in a light box, as BigBird's Canon cameras: calibrated white balance, bright
    /// even exposure, a sharp lens, low noise at base ISO. The files are JPEG; the writer
    /// sets their quality, so none is applied here.
    pub fn dslr_light_box() -> Self {
        Self {
            name: "dslr_light_box",
            white_balance: [1.0, 1.0, 1.0],
            exposure: 1.05,
            exposure_jitter: 0.0,
            native_width: 4272,
            full_width: 0,
            blur_px: 0.5,
            read_noise: 1.0,
            shot_noise: 0.05,
            jpeg_quality: None,
        }
    }

    /// A Kinect v1's colour camera (640x480) in a home, as NYUD-V2's kitchens: warm residual
    /// white balance, soft and noisy; frames stored losslessly.
    pub fn kinect_v1(seed: u64) -> Self {
        Self {
            native_width: 640,
            blur_px: 0.8,
            jpeg_quality: None,
            ..Self::kinect_at_home("kinect_v1", seed ^ 0xC0_1011_CA41)
        }
    }

    /// This camera with its native images upsampled to `full_width` at full size (see
    /// [`ColourCamera::full_width`]).
    pub fn upsampled_to(self, full_width: u32) -> Self {
        Self { full_width, ..self }
    }

    /// The image this camera records of `ideal` (the renderer's output), frame `key` of the
    /// capture (noise and auto exposure depend on it, deterministically).
    pub fn apply(&self, ideal: &Rgb8Image, key: u64) -> Rgb8Image {
        let (w, h) = (ideal.width as usize, ideal.height as usize);
        if w == 0 || h == 0 {
            return ideal.clone();
        }
        let scale = (ideal.width as f32 / self.native_width.max(self.full_width) as f32).min(1.0);
        let mut rng = ChaCha8Rng::seed_from_u64(key ^ 0xCA_3E2A);
        let gain = self.exposure * (1.0 + self.exposure_jitter * rng.random_range(-1.0..1.0f32));
        let mut img: Vec<f32> = ideal.data.iter().map(|&v| v as f32).collect();
        // Optical blur, separable Gaussian, at the rendered scale.
        let sigma = self.blur_px * scale;
        if sigma >= 0.25 {
            img = gaussian_blur(&img, w, h, sigma);
        }
        // Exposure and white balance, then noise (its deviation shrinks as downsampling
        // averages (1/scale)^2 native pixels).
        let mut out = Rgb8Image::new(ideal.width, ideal.height);
        let level = |idx: usize, v: f32, rng: &mut ChaCha8Rng| {
            let s = (v * gain * self.white_balance[idx % 3]).clamp(0.0, 255.0);
            let sd = (self.read_noise * self.read_noise + self.shot_noise * s).sqrt() * scale;
            let n = if sd > 0.0 { sd * standard_normal(rng) } else { 0.0 };
            (s + n).round().clamp(0.0, 255.0) as u8
        };
        if self.read_noise > 0.0 && scale > 0.0 {
            // Every value draws one normal, two words of the stream: ChaCha is a counter-based
            // generator, so each chunk seeks to where the one sequential stream would be at
            // its first value, and the image is the same to the bit on any number of threads.
            let start = rng.get_word_pos();
            const CHUNK: usize = 3 * 4096;
            out.data.par_chunks_mut(CHUNK).zip(img.par_chunks(CHUNK)).enumerate().for_each(|(k, (dst, src))| {
                let mut rng = rng.clone();
                rng.set_word_pos(start + (k * CHUNK * WORDS_PER_NORMAL) as u128);
                for (i, (d, v)) in dst.iter_mut().zip(src).enumerate() {
                    *d = level(k * CHUNK + i, *v, &mut rng);
                }
            });
        } else {
            for (idx, v) in img.iter().enumerate() {
                out.data[idx] = level(idx, *v, &mut rng);
            }
        }
        match self.jpeg_quality {
            // `out` is made by `Rgb8Image::new` at a non-zero size: the encoder takes it.
            Some(q) => jpeg_roundtrip_in_strips(&out, q, JPEG_STRIP_ROWS)
                .expect("JPEG round trip of an image of consistent size"),
            None => out,
        }
    }
}

/// Rows per strip of [`jpeg_roundtrip_in_strips`] (a multiple of 16).
const JPEG_STRIP_ROWS: u32 = 144;

/// [`Rgb8Image::jpeg_roundtrip`], the same to the bit, in horizontal strips in parallel (the
/// encoder and decoder are sequential). JPEG's lossy steps are local to a 16x16 macroblock
/// (colour conversion, 2x2 chroma averaging, each 8x8 block's transform and quantisation);
/// only the decoder's chroma upsampling reads one chroma row (two image rows) beyond a block.
/// So each strip of `rows` rows (a multiple of 16) is coded with 16 rows more on each side
/// where the image has them, starting on the whole image's macroblock grid, and keeps its own
/// rows. A test checks the equality on a noisy image; the image crate's coder is what it
/// holds for.
fn jpeg_roundtrip_in_strips(img: &Rgb8Image, quality: u8, rows: u32) -> Result<Rgb8Image, String> {
    const MARGIN: u32 = 16;
    debug_assert!(rows.is_multiple_of(16));
    let (w, h) = (img.width, img.height);
    if h <= rows + 2 * MARGIN {
        return img.jpeg_roundtrip(quality).map_err(|e| e.to_string());
    }
    let row_bytes = 3 * w as usize;
    let mut out = Rgb8Image::new(w, h);
    out.data.par_chunks_mut(rows as usize * row_bytes).enumerate().try_for_each(|(k, dst)| {
        let y0 = k as u32 * rows;
        let (a, b) = (y0.saturating_sub(MARGIN), (y0 + rows + MARGIN).min(h));
        let strip = Rgb8Image {
            width: w,
            height: b - a,
            data: img.data[a as usize * row_bytes..b as usize * row_bytes].to_vec(),
        };
        let coded = strip.jpeg_roundtrip(quality).map_err(|e| e.to_string())?;
        let from = (y0 - a) as usize * row_bytes;
        dst.copy_from_slice(&coded.data[from..from + dst.len()]);
        Ok::<(), String>(())
    })?;
    Ok(out)
}

/// Words of the generator's stream one [`standard_normal`] draws (two `f32`, a word each).
const WORDS_PER_NORMAL: usize = 2;

fn standard_normal(rng: &mut ChaCha8Rng) -> f32 {
    // Box-Muller; u1 in (0, 1] so the log is finite.
    let u1: f32 = 1.0 - rng.random::<f32>();
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// Separable Gaussian blur of an interleaved RGB image, edges clamped.
fn gaussian_blur(img: &[f32], w: usize, h: usize, sigma: f32) -> Vec<f32> {
    let r = (3.0 * sigma).ceil() as isize;
    let mut k: Vec<f32> = (-r..=r).map(|x| (-(x * x) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    // Rows in parallel: each output value is the same sum in the same order, so the result
    // does not depend on the threads.
    let pass = |src: &[f32], horizontal: bool| {
        let mut dst = vec![0.0f32; src.len()];
        dst.par_chunks_mut(w * 3).enumerate().for_each(|(j, row)| {
            let ru = r as usize;
            // Away from the edges no tap is clamped: the same sums, in the same order, with
            // the taps at a fixed stride.
            let interior = if horizontal { j < h && w > 2 * ru } else { j >= ru && j + ru < h };
            if interior {
                // Output values `lo..hi` of the row; tap `t` of value `o` reads
                // `src[first + o + t * stride]`. Tap by tap over the whole span (which
                // vectorises), each value still sums its taps from zero in tap order.
                let (stride, first, lo, hi) =
                    if horizontal { (3, j * w * 3, 3 * ru, 3 * (w - ru)) } else { (w * 3, (j - ru) * w * 3, 0, 3 * w) };
                let out = &mut row[lo..hi];
                out.fill(0.0);
                for (t, kv) in k.iter().enumerate() {
                    let from = if horizontal { first + t * stride } else { first + t * stride + lo };
                    for (o, x) in out.iter_mut().zip(&src[from..from + (hi - lo)]) {
                        *o += kv * x;
                    }
                }
            }
            for i in 0..w {
                if interior && (!horizontal || (i >= ru && i < w - ru)) {
                    continue;
                }
                for c in 0..3 {
                    let mut acc = 0.0;
                    for (t, kv) in k.iter().enumerate() {
                        let d = t as isize - r;
                        let (ii, jj) = if horizontal {
                            ((i as isize + d).clamp(0, w as isize - 1) as usize, j)
                        } else {
                            (i, (j as isize + d).clamp(0, h as isize - 1) as usize)
                        };
                        acc += kv * src[(jj * w + ii) * 3 + c];
                    }
                    row[i * 3 + c] = acc;
                }
            }
        });
        dst
    };
    pass(&pass(img, true), false)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grey(level: u8) -> Rgb8Image {
        let mut img = Rgb8Image::new(64, 48);
        img.data.iter_mut().for_each(|v| *v = level);
        img
    }

    fn channel_means(img: &Rgb8Image) -> [f64; 3] {
        let mut m = [0.0; 3];
        for (i, &v) in img.data.iter().enumerate() {
            m[i % 3] += v as f64;
        }
        m.map(|s| s / (img.data.len() / 3) as f64)
    }

    #[test]
    fn white_balance_and_exposure_shift_the_channel_means() {
        let cam = ColourCamera { jpeg_quality: None, exposure_jitter: 0.0, ..ColourCamera::kinect_v2(3) };
        let out = cam.apply(&grey(100), 1);
        let m = channel_means(&out);
        for c in 0..3 {
            let want = 100.0 * cam.exposure as f64 * cam.white_balance[c] as f64;
            assert!((m[c] - want).abs() < 0.5, "channel {c}: mean {} want {want}", m[c]);
        }
        assert!(m[0] > m[1] && m[1] > m[2], "a warm cast: {m:?}");
    }

    #[test]
    fn noise_follows_the_model_and_shrinks_with_the_rendered_resolution() {
        let mut cam =
            ColourCamera { jpeg_quality: None, blur_px: 0.0, exposure_jitter: 0.0, ..ColourCamera::kinect_v2(1) };
        cam.white_balance = [1.0; 3];
        cam.exposure = 1.0;
        let sd = |native: u32| {
            let c = ColourCamera { native_width: native, ..cam.clone() };
            let out = c.apply(&grey(100), 9);
            let n = out.data.len() as f64;
            let mean = out.data.iter().map(|&v| v as f64).sum::<f64>() / n;
            (out.data.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n).sqrt()
        };
        let want = (3.0f64 * 3.0 + 0.6 * 100.0).sqrt();
        let full = sd(64);
        assert!((full - want).abs() < 0.1 * want, "{full} vs {want}");
        // At a quarter of the native width the deviation is a quarter.
        let quarter = sd(256);
        assert!((quarter - want / 4.0).abs() < 0.15 * want / 4.0 + 0.3, "{quarter} vs {}", want / 4.0);
    }

    /// Per-pixel noise deviation of `cam` on a flat grey image `w` wide, without compression.
    fn noise_sd(cam: &ColourCamera, w: u32) -> f64 {
        let cam = ColourCamera { jpeg_quality: None, blur_px: 0.0, exposure_jitter: 0.0, ..cam.clone() };
        let mut img = Rgb8Image::new(w, 64);
        img.data.iter_mut().for_each(|v| *v = 100);
        let out = cam.apply(&img, 3);
        // The green channel: white balance leaves it at gain 1.
        let g: Vec<f64> = out.data.iter().skip(1).step_by(3).map(|&v| v as f64).collect();
        let mean = g.iter().sum::<f64>() / g.len() as f64;
        (g.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / g.len() as f64).sqrt()
    }

    #[test]
    fn a_smaller_preset_keeps_the_noise_ratio_between_kitchens_and_upsampled_backgrounds() {
        // The paper preset renders kitchens (Kinect v2, native 1920) and backgrounds (Kinect v1,
        // native 640, stored at 1920) at 1920; `small` renders both at 640.
        let kitchen = ColourCamera::kinect_v2(4);
        let background = ColourCamera { exposure: kitchen.exposure, ..ColourCamera::kinect_v1(4).upsampled_to(1920) };
        let ratio = |w| noise_sd(&background, w) / noise_sd(&kitchen, w);
        let (full, small) = (ratio(1920), ratio(640));
        assert!((small / full - 1.0).abs() < 0.1, "ratio at 1920 {full}, at 640 {small}");
        // Without the upsampling the 640-wide background keeps its native noise: 3x the kitchen's.
        let native = noise_sd(&ColourCamera { exposure: kitchen.exposure, ..ColourCamera::kinect_v1(4) }, 640);
        assert!(native / noise_sd(&kitchen, 640) > 2.5, "{native}");
    }

    #[test]
    fn same_key_same_image_other_key_differs() {
        let cam = ColourCamera::kinect_v2(5);
        let img = grey(120);
        assert_eq!(cam.apply(&img, 4), cam.apply(&img, 4));
        assert_ne!(cam.apply(&img, 4), cam.apply(&img, 5));
    }

    #[test]
    fn noise_drawn_in_parallel_chunks_is_the_one_sequential_stream() {
        // An image of several chunks, not a multiple of the chunk; a gradient so that the
        // shot noise differs per value.
        let mut img = Rgb8Image::new(211, 67);
        img.data.iter_mut().enumerate().for_each(|(i, v)| *v = (i % 251) as u8);
        let cam = ColourCamera { jpeg_quality: None, blur_px: 0.0, native_width: 211, ..ColourCamera::kinect_v2(8) };
        let out = cam.apply(&img, 6);
        // The sequential definition.
        let mut rng = ChaCha8Rng::seed_from_u64(6 ^ 0xCA_3E2A);
        let gain = cam.exposure * (1.0 + cam.exposure_jitter * rng.random_range(-1.0..1.0f32));
        let want: Vec<u8> = img
            .data
            .iter()
            .enumerate()
            .map(|(idx, &v)| {
                let s = (v as f32 * gain * cam.white_balance[idx % 3]).clamp(0.0, 255.0);
                let sd = (cam.read_noise * cam.read_noise + cam.shot_noise * s).sqrt();
                (s + sd * standard_normal(&mut rng)).round().clamp(0.0, 255.0) as u8
            })
            .collect();
        assert_eq!(out.data, want);
    }

    #[test]
    fn the_blur_is_the_clamped_convolution_everywhere() {
        let (w, h) = (23, 17);
        let img: Vec<f32> = (0..w * h * 3).map(|i| ((i * 37) % 255) as f32).collect();
        for sigma in [0.4f32, 1.0, 2.5, 6.0] {
            let r = (3.0 * sigma).ceil() as isize;
            let mut k: Vec<f32> = (-r..=r).map(|x| (-(x * x) as f32 / (2.0 * sigma * sigma)).exp()).collect();
            let sum: f32 = k.iter().sum();
            k.iter_mut().for_each(|v| *v /= sum);
            let pass = |src: &[f32], horizontal: bool| {
                let mut dst = vec![0.0f32; src.len()];
                for j in 0..h {
                    for i in 0..w {
                        for c in 0..3 {
                            let mut acc = 0.0;
                            for (t, kv) in k.iter().enumerate() {
                                let d = t as isize - r;
                                let (ii, jj) = if horizontal {
                                    ((i as isize + d).clamp(0, w as isize - 1) as usize, j)
                                } else {
                                    (i, (j as isize + d).clamp(0, h as isize - 1) as usize)
                                };
                                acc += kv * src[(jj * w + ii) * 3 + c];
                            }
                            dst[(j * w + i) * 3 + c] = acc;
                        }
                    }
                }
                dst
            };
            assert_eq!(gaussian_blur(&img, w, h, sigma), pass(&pass(&img, true), false), "sigma {sigma}");
        }
    }

    #[test]
    fn jpeg_in_strips_is_the_whole_image_round_trip() {
        // A textured, noisy image, of a height that leaves a short last strip.
        let (w, h) = (320u32, 203u32);
        let mut img = Rgb8Image::new(w, h);
        let mut x: u64 = 7;
        for j in 0..h {
            for i in 0..w {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let n = ((x >> 33) % 40) as i32 - 20;
                let base = [(i / 3 + j / 2) % 200, (i * j / 90) % 220, (i.abs_diff(150) + j) % 255];
                img.put(i, j, base.map(|v| (v as i32 + n).clamp(0, 255) as u8));
            }
        }
        for q in [90, 60] {
            for rows in [32, 48, 64] {
                let strips = jpeg_roundtrip_in_strips(&img, q, rows).unwrap();
                assert!(strips == img.jpeg_roundtrip(q).unwrap(), "quality {q}, {rows} rows per strip");
            }
        }
    }

    #[test]
    fn the_dslr_keeps_a_grey_card_grey() {
        let out = ColourCamera::dslr_light_box().apply(&grey(100), 2);
        let m = channel_means(&out);
        assert!((m[0] - m[2]).abs() < 0.5 && (m[1] - 105.0).abs() < 0.5, "{m:?}");
    }
}
