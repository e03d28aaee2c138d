//! Point clouds.

use crate::CoreError;
use serde::{Deserialize, Serialize};

/// A point cloud with optional per-point attributes. Which frame the positions are in is
/// named by whoever owns the cloud (`fused_in_world`, `points_in_camera`, ...); units are
/// metres. Every present attribute has exactly one entry per point.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PointCloud {
    /// Positions, metres.
    pub positions_m: Vec<[f32; 3]>,
    /// Colours, sRGB 8-bit.
    pub colors: Option<Vec<[u8; 3]>>,
    /// Unit normals.
    pub normals: Option<Vec<[f32; 3]>>,
    /// Labels (instance or class ids, as the owner documents).
    pub labels: Option<Vec<u32>>,
}

impl PointCloud {
    /// A cloud of positions only.
    pub fn from_positions(positions_m: Vec<[f32; 3]>) -> Self {
        Self { positions_m, ..Default::default() }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.positions_m.len()
    }

    /// Whether the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.positions_m.is_empty()
    }

    /// Check that every attribute has one entry per point.
    pub fn validate(&self) -> Result<(), CoreError> {
        let n = self.len();
        let check = |what: &str, len: Option<usize>| match len {
            Some(found) if found != n => Err(CoreError::SizeMismatch { what: what.to_string(), expected: n, found }),
            _ => Ok(()),
        };
        check("colors", self.colors.as_ref().map(Vec::len))?;
        check("normals", self.normals.as_ref().map(Vec::len))?;
        check("labels", self.labels.as_ref().map(Vec::len))
    }

    /// The points at `indices`, in that order, with their attributes.
    pub fn select(&self, indices: &[u32]) -> Result<Self, CoreError> {
        let n = self.len();
        if let Some(&bad) = indices.iter().find(|&&i| i as usize >= n) {
            return Err(CoreError::IndexOutOfRange {
                what: "point cloud selection".into(),
                index: bad as usize,
                len: n,
            });
        }
        fn pick<T: Copy>(v: &[T], idx: &[u32]) -> Vec<T> {
            idx.iter().map(|&i| v[i as usize]).collect()
        }
        Ok(Self {
            positions_m: pick(&self.positions_m, indices),
            colors: self.colors.as_deref().map(|c| pick(c, indices)),
            normals: self.normals.as_deref().map(|c| pick(c, indices)),
            labels: self.labels.as_deref().map(|c| pick(c, indices)),
        })
    }

    /// Every point *not* in `indices` (indices may repeat or come in any order), in cloud
    /// order. Also returns the kept indices, so results on the smaller cloud can be mapped
    /// back to this one.
    pub fn select_inverse(&self, indices: &[u32]) -> Result<(Self, Vec<u32>), CoreError> {
        let mut drop = vec![false; self.len()];
        for &i in indices {
            let slot = drop.get_mut(i as usize).ok_or(CoreError::IndexOutOfRange {
                what: "point cloud inverse selection".into(),
                index: i as usize,
                len: self.len(),
            })?;
            *slot = true;
        }
        let keep: Vec<u32> = (0..self.len() as u32).filter(|&i| !drop[i as usize]).collect();
        Ok((self.select(&keep)?, keep))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn select_and_inverse_partition_the_cloud() {
        let mut c = PointCloud::from_positions((0..5).map(|i| [i as f32, 0.0, 0.0]).collect());
        c.labels = Some(vec![10, 11, 12, 13, 14]);
        let s = c.select(&[3, 1]).unwrap();
        assert_eq!(s.labels, Some(vec![13, 11]));
        let (rest, kept) = c.select_inverse(&[3, 1, 3]).unwrap();
        assert_eq!(kept, vec![0, 2, 4]);
        assert_eq!(rest.labels, Some(vec![10, 12, 14]));
        assert!(c.select(&[5]).is_err());
        assert!(c.select_inverse(&[9]).is_err());
    }

    #[test]
    fn validate_catches_attribute_length_mismatch() {
        let mut c = PointCloud::from_positions(vec![[0.0; 3]; 3]);
        c.colors = Some(vec![[0; 3]; 2]);
        assert!(c.validate().is_err());
    }
}
