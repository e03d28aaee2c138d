//! NYU Depth V2's labeled frames, `nyu_depth_v2_labeled.mat` (Silberman et al., ECCV 2012):
//! the paper's background images are its kitchens. The file is MATLAB v7.3, which is HDF5 after
//! a 512-byte user block, read with the pure-Rust `rust-hdf5` crate when countertop-datasets is
//! built with `--features hdf5` (without it, [`scene_type_images`] says so).
//!
//! Layout, as MATLAB writes its column-major arrays (dimensions reversed in HDF5):
//!
//! | dataset | MATLAB | HDF5 | what |
//! |---|---|---|---|
//! | `images` | 480 x 640 x 3 x N uint8 | `[N, 3, 640, 480]` | colour, `images[n][c][x][y]` |
//! | `sceneTypes` | N x 1 cell | `[1, N]` object references | each a `char` array (uint16 code units, `[len, 1]`): `kitchen`, `bedroom`, ... |
//!
//! Frames are read one at a time (0.9 MB each), never the whole 1.3 GB `images` dataset.

#[cfg(feature = "hdf5")]
use crate::DatasetError;
#[cfg(feature = "hdf5")]
use countertop_core::Rgb8Image;
#[cfg(feature = "hdf5")]
use std::path::Path;

#[cfg(feature = "hdf5")]
fn err(path: &Path, m: impl Into<String>) -> DatasetError {
    DatasetError::format(path, None, m)
}

/// An open labeled file: its frame count and size.
#[cfg(feature = "hdf5")]
pub struct Labeled {
    file: rust_hdf5::H5File,
    images: rust_hdf5::H5Dataset,
    path: std::path::PathBuf,
    /// Frames (N).
    pub frames: usize,
    /// Width (640) and height (480) of the colour images.
    pub size: (usize, usize),
}

#[cfg(feature = "hdf5")]
impl Labeled {
    /// Open `path` and check `images` (`[N, 3, W, H]` of bytes) and `sceneTypes` (N references).
    pub fn open(path: &Path) -> Result<Self, DatasetError> {
        if !path.is_file() {
            return Err(DatasetError::Missing {
                path: path.to_owned(),
                what: "NYU Depth V2's nyu_depth_v2_labeled.mat (from https://cs.nyu.edu/~fergus/datasets/nyu_depth_v2.html)"
                    .into(),
            });
        }
        countertop_core::deps::note(path);
        let file =
            rust_hdf5::H5File::open(path).map_err(|e| err(path, format!("not a MATLAB v7.3 (HDF5) file: {e}")))?;
        let images = file.dataset("images").map_err(|e| err(path, format!("dataset `images`: {e}")))?;
        let shape = images.shape();
        if shape.len() != 4 || shape[1] != 3 || images.element_size() != 1 || shape[2] == 0 || shape[3] == 0 {
            return Err(err(
                path,
                format!(
                    "dataset `images` is {shape:?} of {}-byte values, expected [frames, 3, width, height] of uint8 \
                     (MATLAB's height x width x 3 x frames)",
                    images.element_size()
                ),
            ));
        }
        Ok(Self { file, images, path: path.to_owned(), frames: shape[0], size: (shape[2], shape[3]) })
    }

    /// Every frame's scene type (`sceneTypes`), in frame order.
    pub fn scene_types(&self) -> Result<Vec<String>, DatasetError> {
        let p = &self.path;
        let ds = self.file.dataset("sceneTypes").map_err(|e| err(p, format!("dataset `sceneTypes`: {e}")))?;
        let refs = ds.read_references().map_err(|e| err(p, format!("dataset `sceneTypes`: not references ({e})")))?;
        if refs.len() != self.frames {
            return Err(err(p, format!("dataset `sceneTypes` has {} entries for {} frames", refs.len(), self.frames)));
        }
        refs.iter()
            .enumerate()
            .map(|(k, r)| {
                let at = r.path().ok_or_else(|| err(p, format!("sceneTypes[{k}] refers to nothing")))?;
                let s = self.file.dataset(at).map_err(|e| err(p, format!("sceneTypes[{k}] ({at}): {e}")))?;
                if s.element_size() != 2 || s.shape().iter().product::<usize>() > 256 {
                    return Err(err(
                        p,
                        format!(
                            "sceneTypes[{k}] ({at}) is {:?} of {}-byte values, expected a MATLAB char array",
                            s.shape(),
                            s.element_size()
                        ),
                    ));
                }
                let units: Vec<u16> = s.read_raw().map_err(|e| err(p, format!("sceneTypes[{k}] ({at}): {e}")))?;
                String::from_utf16(&units).map_err(|_| err(p, format!("sceneTypes[{k}] ({at}) is not UTF-16 text")))
            })
            .collect()
    }

    /// Frame `n`'s colour image.
    pub fn image(&self, n: usize) -> Result<Rgb8Image, DatasetError> {
        let p = &self.path;
        if n >= self.frames {
            return Err(err(p, format!("frame {n} asked for, the file has {}", self.frames)));
        }
        let (w, h) = self.size;
        let raw: Vec<u8> = self
            .images
            .read_slice(&[n, 0, 0, 0], &[1, 3, w, h])
            .map_err(|e| err(p, format!("images, frame {n}: {e}")))?;
        if raw.len() != 3 * w * h {
            return Err(err(p, format!("images, frame {n}: {} bytes read, expected {}", raw.len(), 3 * w * h)));
        }
        let mut img = Rgb8Image::new(w as u32, h as u32);
        for y in 0..h {
            for x in 0..w {
                let px = [raw[x * h + y], raw[(w + x) * h + y], raw[(2 * w + x) * h + y]];
                img.put(x as u32, y as u32, px);
            }
        }
        Ok(img)
    }
}

/// The colour images of the frames whose scene type is `scene_type` (`kitchen` for the
/// paper's backgrounds), in frame order, at most `max`. None of that type is an error naming
/// the types the file has.
#[cfg(feature = "hdf5")]
pub fn scene_type_images(path: &Path, scene_type: &str, max: usize) -> Result<Vec<Rgb8Image>, DatasetError> {
    let f = Labeled::open(path)?;
    let types = f.scene_types()?;
    let picked: Vec<usize> =
        types.iter().enumerate().filter(|(_, t)| *t == scene_type).map(|(k, _)| k).take(max).collect();
    if picked.is_empty() {
        let mut seen: Vec<&str> = types.iter().map(String::as_str).collect();
        seen.sort_unstable();
        seen.dedup();
        return Err(err(path, format!("no frame of scene type {scene_type:?}; its types: {}", seen.join(", "))));
    }
    picked.into_iter().map(|k| f.image(k)).collect()
}

/// Without `--features hdf5`: the error saying how to read the file.
#[cfg(not(feature = "hdf5"))]
pub fn scene_type_images(
    path: &std::path::Path,
    _scene_type: &str,
    _max: usize,
) -> Result<Vec<countertop_core::Rgb8Image>, crate::DatasetError> {
    Err(crate::DatasetError::Format {
        path: path.to_owned(),
        line: None,
        message: "NYU Depth V2's labeled .mat is MATLAB v7.3 (HDF5): reading it needs countertop built with \
                  `--features countertop-datasets/hdf5`"
            .into(),
    })
}
