//! R-CNN's crop with context: dilate a box so that, once the crop is warped to the classifier's
//! `input_size x input_size` input, the original box fills `input_size - 2 * context_px` and
//! `context_px` of surrounding image lies on every side (R-CNN: 227 px input, 16 px context).

use countertop_core::{Box2, Rgb8Image};

/// The dilated box: same centre, each side scaled by `input_size / (input_size - 2 context_px)`.
/// With `2 context_px >= input_size` (no room for the object) or `context_px <= 0`, the box is
/// returned unchanged; [`crate::DetectParams`] refuses such settings.
pub fn context_box(bbox: &Box2, context_px: f32, input_size: u32) -> Box2 {
    let s = input_size as f32;
    if context_px.is_nan() || context_px <= 0.0 || 2.0 * context_px >= s {
        return *bbox;
    }
    let scale = s / (s - 2.0 * context_px);
    let (cx, cy) = (0.5 * (bbox.min_x + bbox.max_x), 0.5 * (bbox.min_y + bbox.max_y));
    let (hw, hh) = (0.5 * bbox.width() * scale, 0.5 * bbox.height() * scale);
    Box2::new(cx - hw, cy - hh, cx + hw, cy + hh)
}

/// Crop [`context_box`] out of `image`: the whole pixels `floor(min)..ceil(max)` of the
/// dilated box. Parts outside the image are filled
/// with the mean colour of the part inside (R-CNN fills with the mean image, zero after its mean
/// subtraction). `None` when the box does not overlap the image or is empty.
pub fn crop_with_context(image: &Rgb8Image, bbox: &Box2, context_px: f32, input_size: u32) -> Option<Rgb8Image> {
    let b = context_box(bbox, context_px, input_size);
    if !(b.width() > 0.0 && b.height() > 0.0) || b.clip(image.width, image.height).is_none() {
        return None;
    }
    let (x0, y0) = (b.min_x.floor() as i64, b.min_y.floor() as i64);
    let (x1, y1) = (b.max_x.ceil() as i64, b.max_y.ceil() as i64);
    let (w, h) = ((x1 - x0) as u32, (y1 - y0) as u32);
    let inside = |i: i64, j: i64| i >= 0 && j >= 0 && i < image.width as i64 && j < image.height as i64;
    let mut sum = [0u64; 3];
    let mut n = 0u64;
    for j in y0.max(0)..y1.min(image.height as i64) {
        for i in x0.max(0)..x1.min(image.width as i64) {
            let p = image.get(i as u32, j as u32);
            for c in 0..3 {
                sum[c] += p[c] as u64;
            }
            n += 1;
        }
    }
    let mean = sum.map(|s| s.checked_div(n).unwrap_or(0) as u8);
    let mut out = Rgb8Image::new(w, h);
    for j in 0..h {
        for i in 0..w {
            let (si, sj) = (x0 + i as i64, y0 + j as i64);
            let p = if inside(si, sj) { image.get(si as u32, sj as u32) } else { mean };
            out.put(i, j, p);
        }
    }
    Some(out)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    #[test]
    fn context_box_gives_16_px_after_warping_to_227() {
        // A 195 x 97.5 box: scale 227 / (227 - 32) = 227 / 195, so the dilated box is
        // 227 x 113.5 around the same centre; warped to 227 wide, the box spans 195 px and
        // 16 px of context lie on either side.
        let b = Box2::new(10.0, 20.0, 205.0, 117.5);
        let c = context_box(&b, 16.0, 227);
        assert!((c.width() - 227.0).abs() < 1e-3 && (c.height() - 113.5).abs() < 1e-3);
        assert!(((c.min_x + c.max_x) - (b.min_x + b.max_x)).abs() < 1e-3);
        let left_context_after_warp = (b.min_x - c.min_x) * 227.0 / c.width();
        assert!((left_context_after_warp - 16.0).abs() < 1e-3);
        assert_eq!(context_box(&b, 0.0, 227), b);
        assert_eq!(context_box(&b, 200.0, 227), b);
    }

    #[test]
    fn crop_fills_outside_with_the_inside_mean() {
        // 4x4 image, pixel (i, j) = (10 i, 10 j, 7). Box [0,2)x[0,2) with context making the
        // dilated box 4x4 around (1, 1): [-1,3)x[-1,3). Input 8, context 2: scale 8/4 = 2.
        let mut img = Rgb8Image::new(4, 4);
        for j in 0..4 {
            for i in 0..4 {
                img.put(i, j, [10 * i as u8, 10 * j as u8, 7]);
            }
        }
        let c = crop_with_context(&img, &Box2::new(0.0, 0.0, 2.0, 2.0), 2.0, 8).unwrap();
        assert_eq!((c.width, c.height), (4, 4));
        // Inside part: pixels 0..3 x 0..3, mean x colour (0+10+20)/3 = 10, same for y.
        assert_eq!(c.get(0, 0), [10, 10, 7]);
        assert_eq!(c.get(1, 1), img.get(0, 0));
        assert_eq!(c.get(3, 3), img.get(2, 2));
        assert!(crop_with_context(&img, &Box2::new(10.0, 10.0, 12.0, 12.0), 2.0, 8).is_none());
    }
}
