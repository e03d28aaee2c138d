//! BigBird's HDF5 files (`--features hdf5`), read with the pure-Rust `rust-hdf5` crate (no
//! libhdf5): a view's `depth` dataset and the colour cameras of `calibration.h5`.

use crate::DatasetError;
use countertop_core::{DepthImage, Intrinsics};
use std::path::Path;

fn open(path: &Path) -> Result<rust_hdf5::H5File, DatasetError> {
    if !path.is_file() {
        return Err(DatasetError::Missing { path: path.to_owned(), what: "a BigBird HDF5 file".into() });
    }
    countertop_core::deps::note(path);
    rust_hdf5::H5File::open(path)
        .map_err(|e| DatasetError::format(path, None, format!("not a readable HDF5 file: {e}")))
}

/// Read a view's depth `.h5` (dataset `depth`, uint16 rows x columns, 100 um units, 0 = no
/// depth) in metres.
pub fn read_depth_h5(path: &Path) -> Result<DepthImage, DatasetError> {
    let f = open(path)?;
    let ds = f.dataset("depth").map_err(|e| DatasetError::format(path, None, format!("dataset `depth`: {e}")))?;
    let shape = ds.shape();
    if shape.len() != 2 || ds.element_size() != 2 {
        return Err(DatasetError::format(
            path,
            None,
            format!(
                "dataset `depth` is {shape:?} of {}-byte values, expected rows x columns of uint16",
                ds.element_size()
            ),
        ));
    }
    let raw: Vec<u16> = ds.read_raw().map_err(|e| DatasetError::format(path, None, format!("dataset `depth`: {e}")))?;
    let (height, width) = (shape[0], shape[1]);
    if raw.len() != width * height || u32::try_from(width).is_err() || u32::try_from(height).is_err() {
        return Err(DatasetError::format(
            path,
            None,
            format!("dataset `depth` holds {} values for a {height}x{width} shape", raw.len()),
        ));
    }
    Ok(DepthImage {
        width: width as u32,
        height: height as u32,
        depth_m: raw.into_iter().map(|v| v as f32 / crate::bigbird::DEPTH_UNITS_PER_M).collect(),
    })
}

/// The colour camera `NP{camera}` from `calibration.h5` (dataset `NP{c}_rgb_K`, a 3x3 matrix
/// `[fx 0 cx; 0 fy cy; 0 0 1]`, float64 or float32), for images of `width x height` (the
/// matrix is taken to be for the images as stored).
pub fn read_rgb_intrinsics(
    calibration: &Path,
    camera: u8,
    width: u32,
    height: u32,
) -> Result<Intrinsics, DatasetError> {
    let f = open(calibration)?;
    let name = format!("NP{camera}_rgb_K");
    let err = |m: String| DatasetError::format(calibration, None, format!("dataset `{name}`: {m}"));
    let ds = f.dataset(&name).map_err(|e| err(e.to_string()))?;
    let k: Vec<f64> = match ds.element_size() {
        8 => ds.read_raw::<f64>().map_err(|e| err(e.to_string()))?,
        4 => ds.read_raw::<f32>().map_err(|e| err(e.to_string()))?.into_iter().map(f64::from).collect(),
        n => return Err(err(format!("{n}-byte values, expected float64 or float32"))),
    };
    if k.len() != 9 || ds.shape().iter().product::<usize>() != 9 {
        return Err(err(format!("shape {:?}, expected 3x3", ds.shape())));
    }
    let bottom_ok = k[6].abs() < 1e-9 && k[7].abs() < 1e-9 && (k[8] - 1.0).abs() < 1e-9;
    if !bottom_ok || k[3].abs() > 1e-9 || !(k[0] > 0.0 && k[4] > 0.0) || !k.iter().all(|v| v.is_finite()) {
        return Err(err(format!("{k:?} is not a camera matrix [fx s cx; 0 fy cy; 0 0 1]")));
    }
    Ok(Intrinsics::pinhole(width, height, k[0], k[4], k[2], k[5]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bigbird::{BigBirdOptions, load_object, views};

    fn write_u16(path: &Path, name: &str, h: usize, w: usize, data: &[u16]) {
        let f = rust_hdf5::H5File::create(path).unwrap();
        f.new_dataset::<u16>().shape([h, w]).create(name).unwrap().write_raw(data).unwrap();
    }

    #[test]
    fn reads_depth_and_calibration_written_as_hdf5() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("red_bull");
        std::fs::create_dir_all(&dir).unwrap();
        image::RgbImage::new(32, 24).save(dir.join("NP3_6.jpg")).unwrap();
        let depth: Vec<u16> = (0..6).map(|v| v * 2500).collect();
        write_u16(&dir.join("NP3_6.h5"), "depth", 2, 3, &depth);
        let v = &views(&dir).unwrap()[0];
        let d = v.depth().unwrap();
        assert_eq!((d.width, d.height), (3, 2));
        assert_eq!(d.depth_m, [0.0, 0.25, 0.5, 0.75, 1.0, 1.25]);
        // Calibration: NP3's colour camera.
        {
            let f = rust_hdf5::H5File::create(dir.join("calibration.h5")).unwrap();
            let k = [30.0f64, 0.0, 15.0, 0.0, 31.0, 11.0, 0.0, 0.0, 1.0];
            f.new_dataset::<f64>().shape([3, 3]).create("NP3_rgb_K").unwrap().write_raw(&k).unwrap();
        }
        let (scene, notes) = load_object(tmp.path(), "red_bull", &BigBirdOptions::default()).unwrap();
        assert_eq!(scene.frames[0].intrinsics, Intrinsics::pinhole(32, 24, 30.0, 31.0, 15.0, 11.0));
        assert!(notes.found.iter().any(|n| n.contains("calibration.h5")), "{notes:?}");
        // Wrong type, wrong shape, missing dataset, not HDF5.
        write_u16(&dir.join("NP3_6.h5"), "depth", 6, 1, &depth);
        assert_eq!(v.depth().unwrap().height, 6);
        {
            let f = rust_hdf5::H5File::create(dir.join("NP3_6.h5")).unwrap();
            f.new_dataset::<f64>().shape([1, 2]).create("depth").unwrap().write_raw(&[1.0, 2.0]).unwrap();
        }
        let e = v.depth().unwrap_err().to_string();
        assert!(e.contains("NP3_6.h5") && e.contains("8-byte values"), "{e}");
        write_u16(&dir.join("NP3_6.h5"), "other", 1, 1, &[1]);
        let e = v.depth().unwrap_err().to_string();
        assert!(e.contains("NP3_6.h5") && e.contains("dataset `depth`"), "{e}");
        std::fs::write(dir.join("NP3_6.h5"), b"not hdf5").unwrap();
        let e = v.depth().unwrap_err().to_string();
        assert!(e.contains("not a readable HDF5 file"), "{e}");
        let e = read_rgb_intrinsics(&dir.join("calibration.h5"), 1, 32, 24).unwrap_err().to_string();
        assert!(e.contains("NP1_rgb_K"), "{e}");
    }

    /// Files written by h5py 3.16 (libhdf5 2.0): depth gzip-compressed in 6x8 chunks, as
    /// `crates/datasets/tests/fixtures/bigbird_h5py` was made (depth[r, c] = (16 r + c) * 100,
    /// depth[0, 0] = 0; NP2_rgb_K = [20.5 0 7.25; 0 21 5.5; 0 0 1]).
    #[test]
    fn reads_files_written_by_h5py() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bigbird_h5py");
        let (scene, _) = load_object(&root, "red_bull", &BigBirdOptions::default()).unwrap();
        assert_eq!(scene.frames[0].intrinsics, Intrinsics::pinhole(16, 12, 20.5, 21.0, 7.25, 5.5));
        let v = &views(&root.join("red_bull")).unwrap()[0];
        let d = v.depth().unwrap();
        assert_eq!((d.width, d.height), (16, 12));
        assert_eq!(d.depth_m[0], 0.0);
        assert!((d.depth_m[16 + 2] - 0.18).abs() < 1e-6);
        assert!((d.depth_m[11 * 16 + 15] - 1.91).abs() < 1e-6);
    }
}
