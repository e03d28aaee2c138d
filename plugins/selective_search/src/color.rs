//! The two colour spaces of the fast mode, in OpenCV's 8-bit encodings (the histograms and
//! the segmentation's distances work on these byte values, as OpenCV's do).

/// OpenCV's `COLOR_RGB2HSV` for 8-bit images: `H = hue / 2` in `[0, 180)`,
/// `S = 255 (max - min) / max`, `V = max`, each rounded.
pub fn rgb_to_hsv(rgb: [u8; 3]) -> [u8; 3] {
    let (r, g, b) = (i32::from(rgb[0]), i32::from(rgb[1]), i32::from(rgb[2]));
    let v = r.max(g).max(b);
    let mn = r.min(g).min(b);
    let diff = v - mn;
    let s = if v == 0 { 0 } else { ((255.0 * diff as f64 / v as f64) + 0.5).floor() as i32 };
    let h = if diff == 0 {
        0
    } else {
        // OpenCV tests `v == r` first, then `v == g`.
        let x = if v == r {
            g - b
        } else if v == g {
            b - r + 2 * diff
        } else {
            r - g + 4 * diff
        };
        let h = (30.0 * x as f64 / diff as f64 + 0.5).floor() as i32;
        if h < 0 { h + 180 } else { h }
    };
    [h.clamp(0, 255) as u8, s.clamp(0, 255) as u8, v as u8]
}

fn srgb_to_linear(c: u8) -> f64 {
    let c = f64::from(c) / 255.0;
    if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) }
}

fn lab_f(t: f64) -> f64 {
    if t > 0.008856 { t.cbrt() } else { 7.787 * t + 16.0 / 116.0 }
}

/// OpenCV's `COLOR_RGB2Lab` for 8-bit images (sRGB, D65): `L * 255 / 100`, `a + 128`,
/// `b + 128`, each rounded and saturated.
pub fn rgb_to_lab(rgb: [u8; 3]) -> [u8; 3] {
    let (r, g, b) = (srgb_to_linear(rgb[0]), srgb_to_linear(rgb[1]), srgb_to_linear(rgb[2]));
    let x = (0.412453 * r + 0.357580 * g + 0.180423 * b) / 0.950456;
    let y = 0.212671 * r + 0.715160 * g + 0.072169 * b;
    let z = (0.019334 * r + 0.119193 * g + 0.950227 * b) / 1.088754;
    let (fx, fy, fz) = (lab_f(x), lab_f(y), lab_f(z));
    let l = if y > 0.008856 { 116.0 * fy - 16.0 } else { 903.3 * y };
    let a = 500.0 * (fx - fy);
    let bb = 200.0 * (fy - fz);
    let q = |v: f64| v.round().clamp(0.0, 255.0) as u8;
    [q(l * 255.0 / 100.0), q(a + 128.0), q(bb + 128.0)]
}

/// Convert an interleaved RGB buffer with `f`.
pub fn convert(rgb: &[u8], f: fn([u8; 3]) -> [u8; 3]) -> Vec<u8> {
    rgb.chunks_exact(3).flat_map(|p| f([p[0], p[1], p[2]])).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hsv_of_primaries_and_greys() {
        assert_eq!(rgb_to_hsv([255, 0, 0]), [0, 255, 255]);
        assert_eq!(rgb_to_hsv([0, 255, 0]), [60, 255, 255]);
        assert_eq!(rgb_to_hsv([0, 0, 255]), [120, 255, 255]);
        assert_eq!(rgb_to_hsv([255, 255, 0]), [30, 255, 255]);
        assert_eq!(rgb_to_hsv([128, 128, 128]), [0, 0, 128]);
        assert_eq!(rgb_to_hsv([0, 0, 0]), [0, 0, 0]);
        // Magenta-ish red wraps below 0: hue -> 180 + h.
        assert_eq!(rgb_to_hsv([255, 0, 128]), [165, 255, 255]);
    }

    #[test]
    fn lab_of_white_black_and_red() {
        assert_eq!(rgb_to_lab([255, 255, 255]), [255, 128, 128]);
        assert_eq!(rgb_to_lab([0, 0, 0]), [0, 128, 128]);
        // sRGB red: L 53.24, a 80.09, b 67.20 -> (136, 208, 195).
        assert_eq!(rgb_to_lab([255, 0, 0]), [136, 208, 195]);
    }
}
