//! Named arrays in one `.safetensors` file: how countertop keeps numeric results on disk
//! (proposals, detections, trained classifiers) exactly, to the bit, in a format the field's
//! tools read (`safetensors.numpy.load_file(path)` in Python gives a dict of numpy arrays;
//! the header is JSON, so `head -c 4096 file` shows names, types, shapes and metadata).
//!
//! Arrays are little-endian and row-major. A list of variable-length lists (the point indices
//! of each proposal) is stored flat with an `offsets` array of `n + 1` entries, list `k` being
//! `flat[offsets[k]..offsets[k + 1]]`: see [`TensorWriter::lists_u32`].

use crate::CoreError;
use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// Collects named arrays, then writes them as one safetensors file.
#[derive(Debug, Default)]
pub struct TensorWriter {
    tensors: BTreeMap<String, (Dtype, Vec<usize>, Vec<u8>)>,
    metadata: HashMap<String, String>,
}

fn bytes<T: Copy, const N: usize>(values: &[T], to_le: impl Fn(T) -> [u8; N]) -> Vec<u8> {
    let mut out = Vec::with_capacity(values.len() * N);
    for &v in values {
        out.extend_from_slice(&to_le(v));
    }
    out
}

impl TensorWriter {
    /// An empty file.
    pub fn new() -> Self {
        Self::default()
    }

    fn put(&mut self, name: &str, dtype: Dtype, shape: &[usize], data: Vec<u8>) -> &mut Self {
        self.tensors.insert(name.to_string(), (dtype, shape.to_vec(), data));
        self
    }

    /// `f32` values of shape `shape` (their product must be `values.len()`).
    pub fn f32(&mut self, name: &str, shape: &[usize], values: &[f32]) -> &mut Self {
        self.put(name, Dtype::F32, shape, bytes(values, f32::to_le_bytes))
    }

    /// `f64` values.
    pub fn f64(&mut self, name: &str, shape: &[usize], values: &[f64]) -> &mut Self {
        self.put(name, Dtype::F64, shape, bytes(values, f64::to_le_bytes))
    }

    /// `u32` values.
    pub fn u32(&mut self, name: &str, shape: &[usize], values: &[u32]) -> &mut Self {
        self.put(name, Dtype::U32, shape, bytes(values, u32::to_le_bytes))
    }

    /// `u64` values.
    pub fn u64(&mut self, name: &str, shape: &[usize], values: &[u64]) -> &mut Self {
        self.put(name, Dtype::U64, shape, bytes(values, u64::to_le_bytes))
    }

    /// `u8` values.
    pub fn u8(&mut self, name: &str, shape: &[usize], values: &[u8]) -> &mut Self {
        self.put(name, Dtype::U8, shape, values.to_vec())
    }

    /// Lists of `u32` as `{name}` (flat) and `{name}_offsets` (`lists.len() + 1` entries).
    pub fn lists_u32<'a>(&mut self, name: &str, lists: impl IntoIterator<Item = &'a [u32]>) -> &mut Self {
        let (mut flat, mut offsets) = (Vec::new(), vec![0u64]);
        for l in lists {
            flat.extend_from_slice(l);
            offsets.push(flat.len() as u64);
        }
        self.u32(name, &[flat.len()], &flat);
        self.u64(&format!("{name}_offsets"), &[offsets.len()], &offsets)
    }

    /// A metadata entry (a string; the header keeps it as JSON).
    pub fn meta(&mut self, key: &str, value: impl Into<String>) -> &mut Self {
        self.metadata.insert(key.to_string(), value.into());
        self
    }

    /// Write the file.
    pub fn write(&self, path: &Path) -> Result<(), CoreError> {
        let err = |m: String| CoreError::Invalid(format!("{}: cannot write: {m}", path.display()));
        let views: Vec<(String, TensorView<'_>)> = self
            .tensors
            .iter()
            .map(|(name, (dtype, shape, data))| {
                TensorView::new(*dtype, shape.clone(), data)
                    .map(|v| (name.clone(), v))
                    .map_err(|e| err(format!("{name}: {e}")))
            })
            .collect::<Result<_, _>>()?;
        let metadata = (!self.metadata.is_empty()).then(|| self.metadata.clone());
        safetensors::serialize_to_file(views, metadata, path).map_err(|e| err(e.to_string()))
    }
}

/// A safetensors file read back.
#[derive(Debug)]
pub struct TensorFile {
    path: PathBuf,
    bytes: Vec<u8>,
}

impl TensorFile {
    /// Read and check the header of `path`.
    pub fn read(path: &Path) -> Result<Self, CoreError> {
        let bytes =
            std::fs::read(path).map_err(|e| CoreError::Invalid(format!("{}: cannot read: {e}", path.display())))?;
        let file = Self { path: path.to_owned(), bytes };
        file.tensors()?;
        Ok(file)
    }

    fn tensors(&self) -> Result<SafeTensors<'_>, CoreError> {
        SafeTensors::deserialize(&self.bytes)
            .map_err(|e| CoreError::Invalid(format!("{}: not a safetensors file: {e}", self.path.display())))
    }

    fn bad(&self, name: &str, m: impl std::fmt::Display) -> CoreError {
        CoreError::Invalid(format!("{}: tensor `{name}`: {m}", self.path.display()))
    }

    fn raw(&self, name: &str, dtype: Dtype) -> Result<(Vec<usize>, Vec<u8>), CoreError> {
        let st = self.tensors()?;
        let t = st.tensor(name).map_err(|_| self.bad(name, "missing"))?;
        if t.dtype() != dtype {
            return Err(self.bad(name, format!("is {:?}, expected {dtype:?}", t.dtype())));
        }
        Ok((t.shape().to_vec(), t.data().to_vec()))
    }

    /// The metadata entry `key`.
    pub fn meta(&self, key: &str) -> Result<String, CoreError> {
        let (_, m) = SafeTensors::read_metadata(&self.bytes)
            .map_err(|e| CoreError::Invalid(format!("{}: not a safetensors file: {e}", self.path.display())))?;
        m.metadata()
            .as_ref()
            .and_then(|m| m.get(key).cloned())
            .ok_or_else(|| CoreError::Invalid(format!("{}: no metadata entry `{key}`", self.path.display())))
    }

    /// `f32` values and their shape.
    pub fn f32(&self, name: &str) -> Result<(Vec<usize>, Vec<f32>), CoreError> {
        let (shape, b) = self.raw(name, Dtype::F32)?;
        Ok((shape, b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()))
    }

    /// `f64` values and their shape.
    pub fn f64(&self, name: &str) -> Result<(Vec<usize>, Vec<f64>), CoreError> {
        let (shape, b) = self.raw(name, Dtype::F64)?;
        Ok((shape, b.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8]))).collect()))
    }

    /// `u32` values and their shape.
    pub fn u32(&self, name: &str) -> Result<(Vec<usize>, Vec<u32>), CoreError> {
        let (shape, b) = self.raw(name, Dtype::U32)?;
        Ok((shape, b.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()))
    }

    /// `u64` values and their shape.
    pub fn u64(&self, name: &str) -> Result<(Vec<usize>, Vec<u64>), CoreError> {
        let (shape, b) = self.raw(name, Dtype::U64)?;
        Ok((shape, b.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().unwrap_or([0; 8]))).collect()))
    }

    /// `u8` values and their shape.
    pub fn u8(&self, name: &str) -> Result<(Vec<usize>, Vec<u8>), CoreError> {
        self.raw(name, Dtype::U8)
    }

    /// Values of `name` that must have `width` columns (any number of rows).
    pub fn f32_rows<const W: usize>(&self, name: &str) -> Result<Vec<[f32; W]>, CoreError> {
        let (shape, v) = self.f32(name)?;
        if shape.len() != 2 || shape[1] != W {
            return Err(self.bad(name, format!("has shape {shape:?}, expected [n, {W}]")));
        }
        Ok(v.chunks_exact(W).map(|c| std::array::from_fn(|k| c[k])).collect())
    }

    /// Lists written by [`TensorWriter::lists_u32`].
    pub fn lists_u32(&self, name: &str) -> Result<Vec<Vec<u32>>, CoreError> {
        let (_, flat) = self.u32(name)?;
        let (_, offsets) = self.u64(&format!("{name}_offsets"))?;
        let mut out = Vec::with_capacity(offsets.len().saturating_sub(1));
        for w in offsets.windows(2) {
            let (a, b) = (w[0] as usize, w[1] as usize);
            if a > b || b > flat.len() {
                return Err(self.bad(name, format!("offsets {a}..{b} outside its {} values", flat.len())));
            }
            out.push(flat[a..b].to_vec());
        }
        Ok(out)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    #[test]
    fn arrays_come_back_to_the_bit() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.safetensors");
        let f = [0.1f32, f32::MIN_POSITIVE, -3.5e-30, 1.0 / 3.0];
        let mut w = TensorWriter::new();
        w.f32("f", &[2, 2], &f).f64("d", &[1], &[std::f64::consts::PI]).meta("what", "test");
        w.lists_u32("lists", [&[1u32, 2][..], &[][..], &[7][..]]);
        w.write(&p).unwrap();
        let r = TensorFile::read(&p).unwrap();
        let (shape, back) = r.f32("f").unwrap();
        assert_eq!(shape, vec![2, 2]);
        assert_eq!(
            back.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            f.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        assert_eq!(r.f64("d").unwrap().1, vec![std::f64::consts::PI]);
        assert_eq!(r.lists_u32("lists").unwrap(), vec![vec![1, 2], vec![], vec![7]]);
        assert_eq!(r.meta("what").unwrap(), "test");
        assert_eq!(r.f32_rows::<2>("f").unwrap(), vec![[0.1, f32::MIN_POSITIVE], [-3.5e-30, 1.0 / 3.0]]);
        let e = r.u32("f").unwrap_err().to_string();
        assert!(e.contains("t.safetensors") && e.contains("`f`"), "{e}");
        assert!(r.f32("nope").unwrap_err().to_string().contains("missing"));
        std::fs::write(&p, b"garbage").unwrap();
        assert!(TensorFile::read(&p).unwrap_err().to_string().contains("not a safetensors file"));
    }
}
