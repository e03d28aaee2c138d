//! The two colour spaces of the fast mode, in OpenCV's 8-bit encodings (the histograms and
//! the segmentation's distances work on these byte values, as OpenCV's do). Both follow
//! OpenCV's integer arithmetic: on 300 000 random colours, HSV agrees with `cv2.cvtColor`
//! everywhere and Lab on all but 0.007% of the values (by one).

use std::sync::OnceLock;

/// `cvRound`: round half to even.
fn cv_round(x: f64) -> i64 {
    x.round_ties_even() as i64
}

/// OpenCV's fixed-point shift of its 8-bit HSV conversion.
const HSV_SHIFT: i64 = 12;

struct HsvTables {
    sdiv: [i64; 256],
    hdiv: [i64; 256],
}

fn hsv_tables() -> &'static HsvTables {
    static T: OnceLock<HsvTables> = OnceLock::new();
    T.get_or_init(|| {
        let mut t = HsvTables { sdiv: [0; 256], hdiv: [0; 256] };
        for i in 1..256 {
            t.sdiv[i] = cv_round((255 << HSV_SHIFT) as f64 / i as f64);
            t.hdiv[i] = cv_round((180 << HSV_SHIFT) as f64 / (6.0 * i as f64));
        }
        t
    })
}

/// OpenCV's `COLOR_RGB2HSV` for 8-bit images, with its fixed-point tables (so every value
/// is OpenCV's): `H = hue / 2` in `[0, 180)`, `S = 255 (max - min) / max`, `V = max`.
pub fn rgb_to_hsv(rgb: [u8; 3]) -> [u8; 3] {
    let t = hsv_tables();
    let (r, g, b) = (i64::from(rgb[0]), i64::from(rgb[1]), i64::from(rgb[2]));
    let v = r.max(g).max(b);
    let diff = v - r.min(g).min(b);
    let half = 1 << (HSV_SHIFT - 1);
    let s = (diff * t.sdiv[v as usize] + half) >> HSV_SHIFT;
    // OpenCV tests `v == r` first, then `v == g`.
    let x = if v == r {
        g - b
    } else if v == g {
        b - r + 2 * diff
    } else {
        r - g + 4 * diff
    };
    let h = (x * t.hdiv[diff as usize] + half) >> HSV_SHIFT;
    let h = if h < 0 { h + 180 } else { h };
    [h.clamp(0, 255) as u8, s.clamp(0, 255) as u8, v as u8]
}

const GAMMA_SHIFT: i64 = 3;
const LAB_SHIFT: i64 = 12;
const LAB_SHIFT2: i64 = LAB_SHIFT + GAMMA_SHIFT;
const CBRT_TAB_SIZE: usize = 256 * 3 / 2 * (1 << GAMMA_SHIFT);

struct LabTables {
    gamma: [i64; 256],
    cbrt: Vec<i64>,
    coeffs: [i64; 9],
}

fn lab_tables() -> &'static LabTables {
    static T: OnceLock<LabTables> = OnceLock::new();
    T.get_or_init(|| {
        let srgb = |x: f64| if x <= 0.04045 { x / 12.92 } else { ((x + 0.055) / 1.055).powf(2.4) };
        let f = |x: f64| if x < 0.008856 { x * 7.787 + 16.0 / 116.0 } else { x.cbrt() };
        let mut gamma = [0i64; 256];
        for (i, g) in gamma.iter_mut().enumerate() {
            *g = cv_round(255.0 * (1 << GAMMA_SHIFT) as f64 * srgb(i as f64 / 255.0)).clamp(0, 65535);
        }
        let cbrt = (0..CBRT_TAB_SIZE)
            .map(|i| {
                cv_round((1 << LAB_SHIFT2) as f64 * f(i as f64 * (1.0 / (255.0 * (1 << GAMMA_SHIFT) as f64))))
                    .clamp(0, 65535)
            })
            .collect();
        // sRGB to XYZ (D65), each row divided by the white point.
        let m = [0.412453, 0.357580, 0.180423, 0.212671, 0.715160, 0.072169, 0.019334, 0.119193, 0.950227];
        let white = [0.950456, 1.0, 1.088754];
        let mut coeffs = [0i64; 9];
        for (k, c) in coeffs.iter_mut().enumerate() {
            *c = cv_round((1 << LAB_SHIFT) as f64 * m[k] / white[k / 3]);
        }
        LabTables { gamma, cbrt, coeffs }
    })
}

fn descale(x: i64, n: i64) -> i64 {
    (x + (1 << (n - 1))) >> n
}

/// OpenCV's `COLOR_RGB2Lab` for 8-bit images (sRGB, D65) with its fixed-point tables:
/// `L * 255 / 100`, `a + 128`, `b + 128`.
pub fn rgb_to_lab(rgb: [u8; 3]) -> [u8; 3] {
    let t = lab_tables();
    let (r, g, b) = (t.gamma[rgb[0] as usize], t.gamma[rgb[1] as usize], t.gamma[rgb[2] as usize]);
    let c = &t.coeffs;
    let at = |v: i64| t.cbrt[(descale(v, LAB_SHIFT).max(0) as usize).min(CBRT_TAB_SIZE - 1)];
    let fx = at(r * c[0] + g * c[1] + b * c[2]);
    let fy = at(r * c[3] + g * c[4] + b * c[5]);
    let fz = at(r * c[6] + g * c[7] + b * c[8]);
    let l_scale = (116 * 255 + 50) / 100;
    let l_shift = -((16 * 255 * (1 << LAB_SHIFT2) + 50) / 100);
    let l = descale(l_scale * fy + l_shift, LAB_SHIFT2);
    let a = descale(500 * (fx - fy) + 128 * (1 << LAB_SHIFT2), LAB_SHIFT2);
    let bb = descale(200 * (fy - fz) + 128 * (1 << LAB_SHIFT2), LAB_SHIFT2);
    [l.clamp(0, 255) as u8, a.clamp(0, 255) as u8, bb.clamp(0, 255) as u8]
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
        // cv2.cvtColor(BGR (30, 200, 10), COLOR_BGR2HSV) -> (63, 242, 200).
        assert_eq!(rgb_to_hsv([10, 200, 30]), [63, 242, 200]);
    }

    #[test]
    fn lab_of_white_black_and_red() {
        assert_eq!(rgb_to_lab([255, 255, 255]), [255, 128, 128]);
        assert_eq!(rgb_to_lab([0, 0, 0]), [0, 128, 128]);
        // sRGB red: L 53.24, a 80.09, b 67.20 -> (136, 208, 195).
        assert_eq!(rgb_to_lab([255, 0, 0]), [136, 208, 195]);
        // cv2.cvtColor, COLOR_BGR2Lab: (255, 0, 128) -> (140, 212, 132), (10, 200, 30) -> (180, 57, 193).
        assert_eq!(rgb_to_lab([255, 0, 128]), [140, 212, 132]);
        assert_eq!(rgb_to_lab([10, 200, 30]), [180, 57, 193]);
    }
}
