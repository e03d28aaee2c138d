//! Kinect colour calibration, `calib_color.yaml`. Two spellings are accepted, and the reader
//! says which it found:
//!
//! * iai_kinect2 / OpenCV `FileStorage`: `cameraMatrix: !!opencv-matrix` with
//!   `data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]` (also `camera_matrix`), and optional `width`/`height`;
//! * plain keys `fx:`, `fy:`, `cx:`, `cy:` (and optional `width:`, `height:`).
//!
//! Hand-parsed: the files are OpenCV's YAML 1.0 dialect (`%YAML:1.0`, `!!opencv-matrix` tags),
//! which YAML 1.2 crates reject.

use crate::{DatasetError, read_text};
use std::path::Path;

/// Which spelling a calibration file used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CalibVariant {
    /// `cameraMatrix` / `camera_matrix` with `data: [...]`.
    OpenCvMatrix,
    /// `fx`, `fy`, `cx`, `cy` keys.
    PlainKeys,
}

/// What a calibration file gave.
#[derive(Debug, Clone, PartialEq)]
pub struct ColorCalib {
    /// Focal lengths and principal point (OpenCV convention).
    pub fx: f64,
    /// See `fx`.
    pub fy: f64,
    /// See `fx`.
    pub cx: f64,
    /// See `fx`.
    pub cy: f64,
    /// Image size the calibration is for, where the file says.
    pub size: Option<(u32, u32)>,
    /// The spelling found.
    pub variant: CalibVariant,
}

fn key_value<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    text.lines().find_map(|l| {
        let l = l.trim();
        let rest = l.strip_prefix(key)?.trim_start();
        rest.strip_prefix(':').map(str::trim)
    })
}

/// Read a colour calibration file.
pub fn read(path: &Path) -> Result<ColorCalib, DatasetError> {
    let text = read_text(path)?;
    let num = |key: &str| -> Result<Option<f64>, DatasetError> {
        key_value(&text, key)
            .map(|v| {
                v.parse::<f64>()
                    .map_err(|_| DatasetError::format(path, None, format!("`{key}` is {v:?}, expected a number")))
            })
            .transpose()
    };
    let size = match (num("width")?, num("height")?) {
        (Some(w), Some(h)) => {
            let ok = |v: f64| (1.0..=1e6).contains(&v) && v.fract() == 0.0;
            if !ok(w) || !ok(h) {
                return Err(DatasetError::format(
                    path,
                    None,
                    format!("image size {w}x{h} is not a plausible pixel size"),
                ));
            }
            Some((w as u32, h as u32))
        }
        _ => None,
    };
    let check = |c: ColorCalib| -> Result<ColorCalib, DatasetError> {
        if !(c.fx.is_finite() && c.fy.is_finite() && c.fx > 0.0 && c.fy > 0.0 && c.cx.is_finite() && c.cy.is_finite()) {
            return Err(DatasetError::format(
                path,
                None,
                format!(
                    "fx {} fy {} cx {} cy {}: expected positive finite focal lengths and a finite centre",
                    c.fx, c.fy, c.cx, c.cy
                ),
            ));
        }
        Ok(c)
    };
    for key in ["cameraMatrix", "camera_matrix"] {
        let Some(start) = text.find(&format!("{key}:")) else { continue };
        let block = &text[start..];
        let data = block
            .find("data:")
            .map(|i| &block[i + 5..])
            .and_then(|d| {
                let a = d.find('[')?;
                d[a + 1..].find(']').map(|b| &d[a + 1..a + 1 + b])
            })
            .ok_or_else(|| DatasetError::format(path, None, format!("`{key}` has no `data: [...]`")))?;
        let v: Vec<f64> = data.split(',').map(|x| x.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|_| {
            DatasetError::format(path, None, format!("`{key}.data` holds something that is not a number"))
        })?;
        if v.len() != 9 {
            return Err(DatasetError::format(
                path,
                None,
                format!("`{key}.data` has {} values, expected 9 (a 3x3 matrix)", v.len()),
            ));
        }
        return check(ColorCalib { fx: v[0], fy: v[4], cx: v[2], cy: v[5], size, variant: CalibVariant::OpenCvMatrix });
    }
    match (num("fx")?, num("fy")?, num("cx")?, num("cy")?) {
        (Some(fx), Some(fy), Some(cx), Some(cy)) => {
            check(ColorCalib { fx, fy, cx, cy, size, variant: CalibVariant::PlainKeys })
        }
        _ => Err(DatasetError::format(
            path,
            None,
            "expected `cameraMatrix: !!opencv-matrix` with `data`, or keys fx, fy, cx, cy",
        )),
    }
}

/// Write a calibration in the iai_kinect2 spelling (what `countertop synth` writes).
pub fn write_opencv(path: &Path, fx: f64, fy: f64, cx: f64, cy: f64, width: u32, height: u32) -> std::io::Result<()> {
    let text = format!(
        "%YAML:1.0\nwidth: {width}\nheight: {height}\ncameraMatrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ {fx}, 0., {cx}, 0., {fy}, {cy}, 0., 0., 1. ]\ndistortionCoefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]\n"
    );
    std::fs::write(path, text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_spellings_and_errors() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("calib_color.yaml");
        write_opencv(&p, 1047.76, 1051.17, 959.26, 529.11, 1920, 1080).unwrap();
        let c = read(&p).unwrap();
        assert_eq!(
            (c.fx, c.fy, c.cx, c.cy, c.size, c.variant),
            (1047.76, 1051.17, 959.26, 529.11, Some((1920, 1080)), CalibVariant::OpenCvMatrix)
        );
        std::fs::write(&p, "fx: 1\nfy: 2\ncx: 3\ncy: 4\n").unwrap();
        assert_eq!(read(&p).unwrap().variant, CalibVariant::PlainKeys);
        std::fs::write(&p, "cameraMatrix: !!opencv-matrix\n  data: [1, 2]\n").unwrap();
        assert!(read(&p).unwrap_err().to_string().contains("expected 9"));
        std::fs::write(&p, "fx: a\n").unwrap();
        assert!(read(&p).unwrap_err().to_string().contains("`fx`"));
        std::fs::write(&p, "nothing: 1\n").unwrap();
        assert!(read(&p).unwrap_err().to_string().contains("fx, fy, cx, cy"));
    }
}
