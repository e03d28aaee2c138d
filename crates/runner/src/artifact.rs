//! Writing and reading stage artifacts exactly: JSON whose floats read back to the bit,
//! binary PLY clouds, and (through `countertop_core::tensors`) safetensors arrays.

use anyhow::{Context as _, Result};
use countertop_core::PointCloud;
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::io::Write as _;
use std::path::Path;

/// serde_json's compact output, but `f32` values written as the `f64` they widen to, so that
/// reading them back (as `f64`, then narrowed) gives the very bits written. (serde_json writes
/// an `f32` as its shortest `f32` decimal and reads it back through `f64`: two roundings that
/// can, rarely, differ from one.)
struct ExactFloats;

impl serde_json::ser::Formatter for ExactFloats {
    fn write_f32<W: ?Sized + std::io::Write>(&mut self, writer: &mut W, value: f32) -> std::io::Result<()> {
        self.write_f64(writer, value as f64)
    }
}

/// `value` as JSON text whose floats read back exactly.
pub fn to_json<T: Serialize>(value: &T) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    let mut ser = serde_json::Serializer::with_formatter(&mut out, ExactFloats);
    value.serialize(&mut ser).context("serialising to JSON")?;
    Ok(out)
}

/// Write `value` as JSON to `path`.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    std::fs::write(path, to_json(value)?).with_context(|| format!("{}: cannot write", path.display()))
}

/// Read JSON from `path`.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    serde_json::from_slice(&bytes).with_context(|| format!("{}: not the JSON expected", path.display()))
}

/// Write a cloud as binary little-endian PLY (`x y z` float, and `red green blue` uchar when
/// it has colours): what Open3D, MeshLab and CloudCompare read, and what
/// `countertop_datasets::ply::read` reads back exactly.
pub fn write_ply(path: &Path, cloud: &PointCloud) -> Result<()> {
    let n = cloud.len();
    let mut out = Vec::with_capacity(64 + n * 15);
    write!(out, "ply\nformat binary_little_endian 1.0\ncomment countertop fused cloud, metres\nelement vertex {n}\n")?;
    out.extend_from_slice(b"property float x\nproperty float y\nproperty float z\n");
    if cloud.colors.is_some() {
        out.extend_from_slice(b"property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    out.extend_from_slice(b"end_header\n");
    for (i, p) in cloud.positions_m.iter().enumerate() {
        for v in p {
            out.extend_from_slice(&v.to_le_bytes());
        }
        if let Some(c) = &cloud.colors {
            out.extend_from_slice(&c[i]);
        }
    }
    std::fs::write(path, out).with_context(|| format!("{}: cannot write", path.display()))
}

/// Read a cloud written by [`write_ply`].
pub fn read_ply(path: &Path) -> Result<PointCloud> {
    let p = countertop_datasets::ply::read(path)?;
    Ok(PointCloud { positions_m: p.positions, colors: p.colors, normals: None, labels: None })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    #[test]
    fn floats_and_clouds_read_back_to_the_bit() {
        // Values whose shortest f32 decimal is close to an f32 rounding boundary.
        let v: Vec<f32> = (0..20_000).map(|k| f32::from_bits(0x3f80_0000 + k * 7919)).collect();
        let back: Vec<f32> = serde_json::from_slice(&to_json(&v).unwrap()).unwrap();
        assert!(v.iter().zip(&back).all(|(a, b)| a.to_bits() == b.to_bits()));
        let d = vec![0.1f64, 1.0 / 3.0, 2.0f64.sqrt(), 1e-300];
        let back: Vec<f64> = serde_json::from_slice(&to_json(&d).unwrap()).unwrap();
        assert_eq!(d, back);

        let tmp = tempfile::tempdir().unwrap();
        let mut c = PointCloud::from_positions(vec![[0.1, -2.5e-7, 3.0], [1.0 / 3.0, 0.0, -0.0]]);
        c.colors = Some(vec![[1, 2, 3], [250, 0, 9]]);
        write_ply(&tmp.path().join("c.ply"), &c).unwrap();
        let r = read_ply(&tmp.path().join("c.ply")).unwrap();
        assert_eq!(r.colors, c.colors);
        let bits = |c: &PointCloud| c.positions_m.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&r), bits(&c));
    }
}
