//! Minimal owned images: 8-bit RGB colour and depth in metres.

use crate::CoreError;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// An 8-bit sRGB image, row-major, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Rgb8Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height * 3` bytes.
    pub data: Vec<u8>,
}

impl Rgb8Image {
    /// A black image.
    pub fn new(width: u32, height: u32) -> Self {
        Self { width, height, data: vec![0; width as usize * height as usize * 3] }
    }

    /// The colour at pixel `(i, j)`.
    pub fn get(&self, i: u32, j: u32) -> [u8; 3] {
        let k = (j as usize * self.width as usize + i as usize) * 3;
        [self.data[k], self.data[k + 1], self.data[k + 2]]
    }

    /// Set the colour at pixel `(i, j)`.
    pub fn put(&mut self, i: u32, j: u32, rgb: [u8; 3]) {
        let k = (j as usize * self.width as usize + i as usize) * 3;
        self.data[k..k + 3].copy_from_slice(&rgb);
    }

    /// Bilinear resize to `w x h` with pixel centres aligned, as OpenCV's `INTER_LINEAR`
    /// (no area averaging when shrinking); each channel rounded to the nearest 8-bit value.
    /// An empty image, or an empty target size, gives a black image of the target size.
    pub fn resize_bilinear(&self, w: u32, h: u32) -> Self {
        let mut out = Self::new(w, h);
        if self.width == 0 || self.height == 0 {
            return out;
        }
        let sx = self.width as f32 / w as f32;
        let sy = self.height as f32 / h as f32;
        for j in 0..h {
            let fy = ((j as f32 + 0.5) * sy - 0.5).clamp(0.0, (self.height - 1) as f32);
            let (y0, ty) = (fy.floor() as u32, fy - fy.floor());
            let y1 = (y0 + 1).min(self.height - 1);
            for i in 0..w {
                let fx = ((i as f32 + 0.5) * sx - 0.5).clamp(0.0, (self.width - 1) as f32);
                let (x0, tx) = (fx.floor() as u32, fx - fx.floor());
                let x1 = (x0 + 1).min(self.width - 1);
                let (a, b, c, d) = (self.get(x0, y0), self.get(x1, y0), self.get(x0, y1), self.get(x1, y1));
                let mut px = [0u8; 3];
                for k in 0..3 {
                    let top = f32::from(a[k]) * (1.0 - tx) + f32::from(b[k]) * tx;
                    let bottom = f32::from(c[k]) * (1.0 - tx) + f32::from(d[k]) * tx;
                    px[k] = (top * (1.0 - ty) + bottom * ty).round().clamp(0.0, 255.0) as u8;
                }
                out.put(i, j, px);
            }
        }
        out
    }

    /// Read a PNG, JPEG or TIFF file, or the colours of an organized PCD cloud (`.pcd`, see
    /// [`crate::pcd`]). A JPEG cut short is an error: the decoder would fill the missing rows
    /// with grey and say nothing.
    pub fn read(path: &Path) -> Result<Self, CoreError> {
        if is_pcd(path) {
            return crate::pcd::read(path)?.color_image();
        }
        crate::deps::note(path);
        let err = |message: String| CoreError::Image { path: path.to_owned(), message };
        let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
        if bytes.starts_with(&[0xFF, 0xD8]) && !jpeg_is_complete(&bytes) {
            return Err(err(format!(
                "JPEG cut short: no end-of-image marker (FF D9) after its last scan ({} bytes); the file is truncated",
                bytes.len()
            )));
        }
        let img = image::ImageReader::new(std::io::Cursor::new(&bytes))
            .with_guessed_format()
            .map_err(|e| err(e.to_string()))?
            .decode()
            .map_err(|e| err(e.to_string()))?
            .to_rgb8();
        Ok(Self { width: img.width(), height: img.height(), data: img.into_raw() })
    }

    /// Write as PNG (or any format the extension names).
    pub fn write(&self, path: &Path) -> Result<(), CoreError> {
        self.check_len()
            .and_then(|()| {
                image::save_buffer(path, &self.data, self.width, self.height, image::ExtendedColorType::Rgb8)
            })
            .map_err(|e| CoreError::Image { path: path.to_owned(), message: e.to_string() })
    }

    /// The `image` encoders assert (panic) on a buffer of the wrong length: an error instead.
    fn check_len(&self) -> Result<(), image::ImageError> {
        if self.data.len() == self.width as usize * self.height as usize * 3 {
            Ok(())
        } else {
            Err(image::ImageError::Parameter(image::error::ParameterError::from_kind(
                image::error::ParameterErrorKind::DimensionMismatch,
            )))
        }
    }

    /// The image JPEG-encoded at `quality` (1 to 100). Fails when `data` does not hold
    /// `width * height` RGB pixels, or the encoder refuses the size.
    pub fn to_jpeg(&self, quality: u8) -> Result<Vec<u8>, image::ImageError> {
        self.check_len()?;
        let mut out = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality.clamp(1, 100)).encode(
            &self.data,
            self.width,
            self.height,
            image::ExtendedColorType::Rgb8,
        )?;
        Ok(out)
    }

    /// The image after a JPEG round trip at `quality`: what a camera that compresses its
    /// stream delivers. An empty image comes back as it is.
    pub fn jpeg_roundtrip(&self, quality: u8) -> Result<Self, image::ImageError> {
        if self.width == 0 || self.height == 0 {
            return Ok(self.clone());
        }
        let img = image::load_from_memory_with_format(&self.to_jpeg(quality)?, image::ImageFormat::Jpeg)?.to_rgb8();
        Ok(Self { width: img.width(), height: img.height(), data: img.into_raw() })
    }

    /// Write as JPEG at `quality` (1 to 100).
    pub fn write_jpeg(&self, path: &Path, quality: u8) -> Result<(), CoreError> {
        let err = |message: String| CoreError::Image { path: path.to_owned(), message };
        let bytes = self.to_jpeg(quality).map_err(|e| err(e.to_string()))?;
        std::fs::write(path, bytes).map_err(|e| err(e.to_string()))
    }
}

/// How a 16-bit depth image stores its values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthEncoding {
    /// The value is the depth in units (millimetres, TUM's fifths of a millimetre, ...).
    #[default]
    Plain,
    /// The depth's 16 bits rotated left by 3, as the Amazon Picking Challenge "Shelf & Tote"
    /// benchmark writes it (`rgbd-utils/matlab/readDepth.m` of the APC vision toolbox reads
    /// the depth as `((v << 13) | (v >> 3)) & 0xFFFF`, in tenths of a millimetre).
    RotatedLeft3,
}

impl DepthEncoding {
    /// The depth, in units, of a stored value.
    pub fn decode(self, v: u16) -> u16 {
        match self {
            Self::Plain => v,
            Self::RotatedLeft3 => v.rotate_right(3),
        }
    }

    /// The stored value of a depth in units (the inverse of [`DepthEncoding::decode`]).
    pub fn encode(self, units: u16) -> u16 {
        match self {
            Self::Plain => units,
            Self::RotatedLeft3 => units.rotate_left(3),
        }
    }
}

/// A depth image in metres along the camera z axis; `0.0` means no measurement.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct DepthImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height` depths in metres, row-major.
    pub depth_m: Vec<f32>,
}

impl DepthImage {
    /// An image with no valid depth anywhere.
    pub fn new(width: u32, height: u32) -> Self {
        Self { width, height, depth_m: vec![0.0; width as usize * height as usize] }
    }

    /// Depth at pixel `(i, j)`, `None` where there is no valid measurement.
    pub fn get(&self, i: u32, j: u32) -> Option<f32> {
        let d = self.depth_m[j as usize * self.width as usize + i as usize];
        (d.is_finite() && d > 0.0).then_some(d)
    }

    /// Read a 16-bit PNG or TIFF whose values are `units_per_m` per metre (1000 for
    /// millimetres, 5000 for TUM). A zero value is "no measurement".
    pub fn read_png_u16(path: &Path, units_per_m: f32) -> Result<Self, CoreError> {
        Self::read_png_u16_encoded(path, units_per_m, DepthEncoding::Plain)
    }

    /// [`DepthImage::read_png_u16`] for values stored as `encoding` says.
    pub fn read_png_u16_encoded(path: &Path, units_per_m: f32, encoding: DepthEncoding) -> Result<Self, CoreError> {
        crate::deps::note(path);
        let img = image::open(path).map_err(|e| CoreError::Image { path: path.to_owned(), message: e.to_string() })?;
        let img = match img {
            image::DynamicImage::ImageLuma16(g) => g,
            other => {
                return Err(CoreError::Image {
                    path: path.to_owned(),
                    message: format!(
                        "expected a 16-bit single-channel depth image (PNG or TIFF), found {:?}",
                        other.color()
                    ),
                });
            }
        };
        let (width, height) = img.dimensions();
        let depth_m = img.into_raw().into_iter().map(|v| encoding.decode(v) as f32 / units_per_m).collect();
        Ok(Self { width, height, depth_m })
    }

    /// Read a depth file: a 16-bit PNG or TIFF ([`DepthImage::read_png_u16`]), an organized
    /// PCD cloud (its points' z, metres), or a `.safetensors`
    /// file holding a `float32` tensor `depth` of shape `[height, width]` (what the stage cache
    /// keeps generated depth in, losslessly); both in `units_per_m` per metre (`1` for metres).
    pub fn read(path: &Path, units_per_m: f32) -> Result<Self, CoreError> {
        Self::read_encoded(path, units_per_m, DepthEncoding::Plain)
    }

    /// [`DepthImage::read`] with the 16-bit images' values stored as `encoding` says (PCD and
    /// safetensors files are always plain numbers).
    pub fn read_encoded(path: &Path, units_per_m: f32, encoding: DepthEncoding) -> Result<Self, CoreError> {
        if is_pcd(path) {
            // An organized cloud's z is in metres whatever `units_per_m` says.
            return crate::pcd::read(path)?.depth_image();
        }
        if path.extension().is_some_and(|e| e == "safetensors") {
            crate::deps::note(path);
            let file = crate::tensors::TensorFile::read(path)?;
            let (shape, values) = file.f32("depth")?;
            let [height, width] = shape[..] else {
                return Err(CoreError::Image {
                    path: path.to_owned(),
                    message: format!("tensor `depth` has shape {shape:?}, expected [height, width]"),
                });
            };
            let depth_m =
                if units_per_m == 1.0 { values } else { values.into_iter().map(|v| v / units_per_m).collect() };
            return Ok(Self { width: width as u32, height: height as u32, depth_m });
        }
        Self::read_png_u16_encoded(path, units_per_m, encoding)
    }

    /// Write as a `.safetensors` file of metres, exactly (see [`DepthImage::read`]).
    pub fn write_safetensors(&self, path: &Path) -> Result<(), CoreError> {
        crate::tensors::TensorWriter::new()
            .f32("depth", &[self.height as usize, self.width as usize], &self.depth_m)
            .meta("units", "metres; 0 = no measurement")
            .write(path)
    }

    /// Write as a 16-bit PNG with `units_per_m` per metre (values clamped to `0..=65535`).
    pub fn write_png_u16(&self, path: &Path, units_per_m: f32) -> Result<(), CoreError> {
        let raw: Vec<u16> = self.to_u16(units_per_m);
        let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(self.width, self.height, raw)
            .ok_or_else(|| CoreError::Invalid("depth buffer size does not match its dimensions".into()))?;
        img.save(path).map_err(|e| CoreError::Image { path: path.to_owned(), message: e.to_string() })
    }

    /// Quantise to 16-bit units (`units_per_m` per metre), invalid depth as `0`.
    pub fn to_u16(&self, units_per_m: f32) -> Vec<u16> {
        self.depth_m
            .iter()
            .map(|&d| if d.is_finite() && d > 0.0 { (d * units_per_m).round().clamp(0.0, 65535.0) as u16 } else { 0 })
            .collect()
    }
}

/// Whether `path` names a PCD file (by its extension).
pub fn is_pcd(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("pcd"))
}

/// Write 16-bit single-channel pixels (instance masks, raw depth) as a PNG.
pub fn write_gray16(path: &Path, width: u32, height: u32, data: Vec<u16>) -> Result<(), CoreError> {
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(width, height, data).ok_or_else(|| {
        CoreError::Invalid(format!("{}: buffer size does not match {width}x{height}", path.display()))
    })?;
    img.save(path).map_err(|e| CoreError::Image { path: path.to_owned(), message: e.to_string() })
}

/// Write 8-bit single-channel pixels (masks: 255 object, 0 background) as a PNG.
pub fn write_gray8(path: &Path, width: u32, height: u32, data: Vec<u8>) -> Result<(), CoreError> {
    let img = image::GrayImage::from_raw(width, height, data).ok_or_else(|| {
        CoreError::Invalid(format!("{}: buffer size does not match {width}x{height}", path.display()))
    })?;
    img.save(path).map_err(|e| CoreError::Image { path: path.to_owned(), message: e.to_string() })
}

/// Whether a JPEG's last scan is followed by its end-of-image marker. Inside entropy-coded
/// data an `FF` byte is always followed by `00` or a restart marker (`D0`..`D7`), so `FF D9`
/// after the last start-of-scan (`FF DA`) is the image's end; an embedded EXIF thumbnail's
/// markers all come before the main image's scan.
fn jpeg_is_complete(bytes: &[u8]) -> bool {
    let last_sos = bytes.windows(2).rposition(|w| w == [0xFF, 0xDA]);
    let last_eoi = bytes.windows(2).rposition(|w| w == [0xFF, 0xD9]);
    matches!((last_sos, last_eoi), (Some(s), Some(e)) if e > s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jpeg_round_trip_keeps_the_size_and_a_malformed_image_is_an_error_naming_the_file() {
        let mut img = Rgb8Image::new(16, 8);
        img.data.iter_mut().enumerate().for_each(|(i, v)| *v = (i * 7 % 256) as u8);
        let back = img.jpeg_roundtrip(90).unwrap();
        assert_eq!((back.width, back.height, back.data.len()), (16, 8, img.data.len()));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.jpg");
        let bad = Rgb8Image { width: 16, height: 8, data: vec![0; 10] };
        let err = bad.write_jpeg(&path, 90).unwrap_err().to_string();
        assert!(err.contains("bad.jpg"), "{err}");
        assert!(!path.exists(), "nothing written for a malformed image");
        let err = bad.write(&dir.path().join("bad.png")).unwrap_err().to_string();
        assert!(err.contains("bad.png"), "{err}");
    }

    /// The JPEG decoder fills a cut-off image with grey: a truncated file must be an error.
    #[test]
    fn a_truncated_jpeg_is_an_error_naming_the_file() {
        let mut img = Rgb8Image::new(64, 48);
        img.data.iter_mut().enumerate().for_each(|(i, v)| *v = (i * 13 % 251) as u8);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("frame.jpg");
        let bytes = img.to_jpeg(90).unwrap();
        std::fs::write(&path, &bytes).unwrap();
        assert_eq!(Rgb8Image::read(&path).unwrap().width, 64);
        for cut in [bytes.len() / 2, bytes.len() - 2, bytes.len() - 1] {
            std::fs::write(&path, &bytes[..cut]).unwrap();
            let err = Rgb8Image::read(&path).unwrap_err().to_string();
            assert!(err.contains("frame.jpg") && err.contains("JPEG cut short"), "cut at {cut}: {err}");
        }
    }
}
