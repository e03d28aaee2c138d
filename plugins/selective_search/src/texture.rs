//! The texture features of OpenCV's selective search: per channel, Scharr derivatives in x
//! and y of the image and of the image rotated by 45 degrees (rotated back), each split into
//! its positive and negative part: 8 oriented derivative maps per channel. Each map is
//! stretched to `0..=255` by its own minimum and maximum over the image, as OpenCV does
//! before binning (10 bins per map). (The paper uses Gaussian derivatives with sigma 1;
//! OpenCV uses Scharr kernels, and this follows OpenCV.)

use crate::felzenszwalb::reflect101;

/// Number of derivative maps per channel.
pub const ORIENTATIONS: usize = 8;

/// A single-channel float image.
struct Plane {
    w: usize,
    h: usize,
    v: Vec<f32>,
}

/// Scharr derivative (`dx`: true for d/dx) of a plane, reflect-101 border, float output.
fn scharr(p: &Plane, dx: bool) -> Plane {
    let (w, h) = (p.w, p.h);
    let at = |x: isize, y: isize| p.v[reflect101(y, h) * w + reflect101(x, w)];
    let mut v = vec![0f32; w * h];
    for y in 0..h as isize {
        for x in 0..w as isize {
            let g = if dx {
                3.0 * (at(x + 1, y - 1) - at(x - 1, y - 1))
                    + 10.0 * (at(x + 1, y) - at(x - 1, y))
                    + 3.0 * (at(x + 1, y + 1) - at(x - 1, y + 1))
            } else {
                3.0 * (at(x - 1, y + 1) - at(x - 1, y - 1))
                    + 10.0 * (at(x, y + 1) - at(x, y - 1))
                    + 3.0 * (at(x + 1, y + 1) - at(x + 1, y - 1))
            };
            v[y as usize * w + x as usize] = g;
        }
    }
    Plane { w, h, v }
}

/// `cv::getRotationMatrix2D(center, angle_deg, 1)`.
fn rotation(cx: f64, cy: f64, angle_deg: f64) -> [f64; 6] {
    let a = angle_deg.to_radians();
    let (alpha, beta) = (a.cos(), a.sin());
    [alpha, beta, (1.0 - alpha) * cx - beta * cy, -beta, alpha, beta * cx + (1.0 - alpha) * cy]
}

/// `cv::warpAffine(src, dst, m, (out_w, out_h))` with bilinear interpolation and a constant
/// 0 border; `round` rounds the output as an 8-bit destination does. Source positions are
/// not quantised: OpenCV 5's `warpAffine` interpolates at the exact position (checked against
/// `cv2.warpAffine` 5.1: identical 8-bit output, float output within 2e-4), where 4.x used
/// 1/32-pixel fixed point.
fn warp_affine(src: &Plane, m: &[f64; 6], out_w: usize, out_h: usize, round: bool) -> Plane {
    // Invert the forward map (OpenCV maps each destination pixel back into the source).
    let det = m[0] * m[4] - m[1] * m[3];
    let d = if det != 0.0 { 1.0 / det } else { 0.0 };
    let (a11, a22) = (m[4] * d, m[0] * d);
    let (a12, a21) = (-m[1] * d, -m[3] * d);
    let b1 = -a11 * m[2] - a12 * m[5];
    let b2 = -a21 * m[2] - a22 * m[5];
    let (w, h) = (src.w as i64, src.h as i64);
    let tap = |x: i64, y: i64| {
        if x >= 0 && y >= 0 && x < w && y < h { f64::from(src.v[(y * w + x) as usize]) } else { 0.0 }
    };
    let mut v = vec![0f32; out_w * out_h];
    for y in 0..out_h {
        for x in 0..out_w {
            let sx = a11 * x as f64 + a12 * y as f64 + b1;
            let sy = a21 * x as f64 + a22 * y as f64 + b2;
            let (fx0, fy0) = (sx.floor(), sy.floor());
            let (ix, iy) = (fx0 as i64, fy0 as i64);
            let (fx, fy) = (sx - fx0, sy - fy0);
            let val = tap(ix, iy) * (1.0 - fx) * (1.0 - fy)
                + tap(ix + 1, iy) * fx * (1.0 - fy)
                + tap(ix, iy + 1) * (1.0 - fx) * fy
                + tap(ix + 1, iy + 1) * fx * fy;
            v[y * out_w + x] = if round { val.round_ties_even().clamp(0.0, 255.0) as f32 } else { val as f32 };
        }
    }
    Plane { w: out_w, h: out_h, v }
}

/// `cv::RotatedRect(center, (w, h), angle).boundingRect()` as `(width, height)`.
fn rotated_bounding_size(cx: f32, cy: f32, w: f32, h: f32, angle_deg: f32) -> (usize, usize) {
    let a = angle_deg.to_radians();
    let (b, a) = (a.cos() * 0.5, a.sin() * 0.5);
    let p0 = (cx - a * h - b * w, cy + b * h - a * w);
    let p1 = (cx + a * h - b * w, cy - b * h - a * w);
    let p2 = (2.0 * cx - p0.0, 2.0 * cy - p0.1);
    let p3 = (2.0 * cx - p1.0, 2.0 * cy - p1.1);
    let xs = [p0.0, p1.0, p2.0, p3.0];
    let ys = [p0.1, p1.1, p2.1, p3.1];
    let min = |v: &[f32; 4]| v.iter().copied().fold(f32::INFINITY, f32::min).floor();
    let max = |v: &[f32; 4]| v.iter().copied().fold(f32::NEG_INFINITY, f32::max).ceil();
    ((max(&xs) - min(&xs) + 1.0) as usize, (max(&ys) - min(&ys) + 1.0) as usize)
}

/// Split into positive and negative parts, stretch each by its min/max to bytes
/// (OpenCV's `convertTo(CV_8U, 255 / (max - min), -255 min / (max - min))`, rounding half
/// to even), and bin into `0..10`.
fn push_binned(g: &Plane, out: &mut Vec<Vec<u8>>) {
    for positive in [true, false] {
        let part: Vec<f32> = g.v.iter().map(|&x| if positive { x.max(0.0) } else { x.min(0.0) }).collect();
        let (mn, mx) = part.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
        let range = mx - mn;
        let bins = part
            .iter()
            .map(|&x| {
                // A constant map (range 0) has no contrast: OpenCV's 0/0 saturates to 0.
                let byte =
                    if range > 0.0 { (255.0 * (x - mn) / range).round_ties_even().clamp(0.0, 255.0) } else { 0.0 };
                (byte / 25.6) as u8
            })
            .collect();
        out.push(bins);
    }
}

/// For one 8-bit channel (`w * h` bytes), the bin (`0..10`) of each pixel in each of the
/// [`ORIENTATIONS`] derivative maps.
pub fn oriented_bins(channel: &[u8], w: usize, h: usize) -> Vec<Vec<u8>> {
    let plane = Plane { w, h, v: channel.iter().map(|&x| f32::from(x)).collect() };
    let mut out = Vec::with_capacity(ORIENTATIONS);
    push_binned(&scharr(&plane, true), &mut out);
    push_binned(&scharr(&plane, false), &mut out);

    let (cx, cy) = (w as f32 / 2.0, h as f32 / 2.0);
    let (bw, bh) = rotated_bounding_size(cx, cy, w as f32, h as f32, 45.0);
    let mut m = rotation(f64::from(cx), f64::from(cy), 45.0);
    m[2] += bw as f64 / 2.0 - f64::from(cx);
    m[5] += bh as f64 / 2.0 - f64::from(cy);
    let rotated = warp_affine(&plane, &m, bw, bh, true);
    let back = rotation((bw as f64 / 2.0).trunc(), (bh as f64 / 2.0).trunc(), -45.0);
    let (ox, oy) = ((bw.saturating_sub(w)) / 2, (bh.saturating_sub(h)) / 2);
    for dx in [true, false] {
        let g = warp_affine(&scharr(&rotated, dx), &back, bw, bh, false);
        let mut crop = Plane { w, h, v: vec![0f32; w * h] };
        for y in 0..h {
            for x in 0..w {
                let (sx, sy) = (x + ox, y + oy);
                if sx < bw && sy < bh {
                    crop.v[y * w + x] = g.v[sy * bw + sx];
                }
            }
        }
        push_binned(&crop, &mut out);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scharr_of_a_ramp() {
        // f(x, y) = 2x: d/dx = 2 * 2 * (3 + 10 + 3) = 64 inside, 0 in y.
        let p = Plane { w: 5, h: 4, v: (0..20).map(|i| 2.0 * (i % 5) as f32).collect() };
        let gx = scharr(&p, true);
        let gy = scharr(&p, false);
        assert_eq!(gx.v[5 + 2], 64.0);
        assert_eq!(gy.v[5 + 2], 0.0);
        // Reflect-101 at the left border: f(-1) = f(1), so d/dx = 0 there.
        assert_eq!(gx.v[5], 0.0);
    }

    #[test]
    fn rotated_bounds_match_opencv() {
        // cv2.RotatedRect((320, 180), (640, 360), 45).boundingRect() -> (-34, -174, 709, 709)
        assert_eq!(rotated_bounding_size(320.0, 180.0, 640.0, 360.0, 45.0), (709, 709));
    }

    #[test]
    fn identity_warp_keeps_pixels() {
        let p = Plane { w: 3, h: 2, v: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0] };
        let q = warp_affine(&p, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0], 3, 2, false);
        assert_eq!(q.v, p.v);
        // A shift by one pixel brings in the constant 0 border.
        let q = warp_affine(&p, &[1.0, 0.0, 1.0, 0.0, 1.0, 0.0], 3, 2, false);
        assert_eq!(q.v, vec![0.0, 1.0, 2.0, 0.0, 4.0, 5.0]);
    }
}
