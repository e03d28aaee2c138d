//! Dense fusion of registered depth maps.

use countertop_core::{CoreError, DepthImage, Frame, FrameImages, Intrinsics, PointCloud, Pose, Rgb8Image};
// FxHash: voxel keys are small integer triples; SipHash's DoS resistance buys nothing here and
// costs a third of fusion time.
use rustc_hash::FxHashMap as HashMap;

/// Fusion parameters.
#[derive(Debug, Clone, Copy)]
pub struct FusionParams {
    /// Voxel edge, metres: points in one voxel are averaged into one.
    pub voxel_size_m: f32,
    /// Depths beyond this are ignored (time-of-flight noise grows with depth), metres.
    pub max_depth_m: f32,
    /// Use every `pixel_stride`-th pixel in each direction.
    pub pixel_stride: u32,
}

/// Accumulates points into voxels; memory grows with the number of occupied voxels, not with
/// the number of frames.
#[derive(Debug, Default)]
pub struct VoxelGrid {
    voxel_size_m: f32,
    cells: HashMap<[i32; 3], Acc>,
}

#[derive(Debug, Default, Clone, Copy)]
struct Acc {
    sum: [f64; 3],
    rgb: [u64; 3],
    n: u32,
}

impl VoxelGrid {
    /// An empty grid.
    pub fn new(voxel_size_m: f32) -> Self {
        Self { voxel_size_m, cells: HashMap::default() }
    }

    /// Add one point with its colour.
    pub fn add(&mut self, p: [f32; 3], rgb: [u8; 3]) {
        let key = p.map(|v| (v / self.voxel_size_m).floor() as i32);
        let a = self.cells.entry(key).or_default();
        for k in 0..3 {
            a.sum[k] += p[k] as f64;
            a.rgb[k] += rgb[k] as u64;
        }
        a.n += 1;
    }

    /// The averaged cloud, in a deterministic order (sorted by voxel).
    pub fn into_cloud(self) -> PointCloud {
        let mut cells: Vec<_> = self.cells.into_iter().collect();
        cells.sort_unstable_by_key(|(k, _)| *k);
        let n = cells.len();
        let mut positions = Vec::with_capacity(n);
        let mut colors = Vec::with_capacity(n);
        for (_, a) in cells {
            let f = a.n as f64;
            positions.push([(a.sum[0] / f) as f32, (a.sum[1] / f) as f32, (a.sum[2] / f) as f32]);
            colors.push([(a.rgb[0] / a.n as u64) as u8, (a.rgb[1] / a.n as u64) as u8, (a.rgb[2] / a.n as u64) as u8]);
        }
        PointCloud { positions_m: positions, colors: Some(colors), normals: None, labels: None }
    }
}

impl VoxelGrid {
    /// The averaged cloud (as [`VoxelGrid::into_cloud`]) and each voxel's key, in the
    /// cloud's order.
    fn into_cloud_and_keys(self) -> (PointCloud, Vec<[i32; 3]>) {
        let mut keys: Vec<[i32; 3]> = self.cells.keys().copied().collect();
        keys.sort_unstable();
        (self.into_cloud(), keys)
    }
}

/// `cloud` thinned to one point per occupied voxel of edge `voxel_m` (the centroid and mean
/// colour of its points), in voxel order as fusion gives it; the cloud itself, borrowed, when
/// no two of its points share a voxel (so thinning a cloud fused at `voxel_m` or coarser
/// changes nothing), or when `voxel_m` is 0. Normals and labels are not carried.
pub fn thin(cloud: &PointCloud, voxel_m: f32) -> std::borrow::Cow<'_, PointCloud> {
    use std::borrow::Cow;
    if voxel_m <= 0.0 || cloud.len() < 2 {
        return Cow::Borrowed(cloud);
    }
    let mut grid = VoxelGrid::new(voxel_m);
    grid.cells.reserve(cloud.len() / 2);
    match &cloud.colors {
        Some(c) => cloud.positions_m.iter().zip(c).for_each(|(p, c)| grid.add(*p, *c)),
        None => cloud.positions_m.iter().for_each(|p| grid.add(*p, [0; 3])),
    }
    if grid.cells.len() == cloud.len() {
        return Cow::Borrowed(cloud);
    }
    let mut thinned = grid.into_cloud();
    if cloud.colors.is_none() {
        thinned.colors = None;
    }
    Cow::Owned(thinned)
}

/// No voxel: the pixel has no depth, or depth beyond the limit.
pub const NO_VOXEL: u32 = u32::MAX;

/// One frame's own cloud (as [`frame_cloud`]), from its already-loaded `images`, and, per
/// pixel (row-major), the index of the cloud point its depth went into, or [`NO_VOXEL`]: what
/// lets a single-view method work on the image grid (depth edges) and still make proposals
/// of cloud points.
pub fn frame_cloud_indexed(
    images: &FrameImages,
    intrinsics: &Intrinsics,
    params: &FusionParams,
) -> (PointCloud, Vec<u32>) {
    let v = params.voxel_size_m;
    let mut grid = VoxelGrid::new(v);
    let w = images.depth.width;
    let mut pixel_keys: Vec<Option<[i32; 3]>> = vec![None; w as usize * images.depth.height as usize];
    for_each_pixel_point(&images.color, &images.depth, intrinsics, &Pose::identity(), params, |(i, j), p, c| {
        grid.add(p, c);
        pixel_keys[(j * w + i) as usize] = Some(p.map(|x| (x / v).floor() as i32));
    });
    let (cloud, keys) = grid.into_cloud_and_keys();
    let index = pixel_keys
        .into_iter()
        .map(|k| k.and_then(|k| keys.binary_search(&k).ok()).map_or(NO_VOXEL, |i| i as u32))
        .collect();
    (cloud, index)
}

/// Back-project a frame's valid depth pixels into `world_from_camera`'s frame (or the camera
/// frame for the identity), calling `sink` with each point and its colour.
pub fn for_each_point(
    color: &Rgb8Image,
    depth: &DepthImage,
    intrinsics: &Intrinsics,
    world_from_camera: &Pose,
    params: &FusionParams,
    mut sink: impl FnMut([f32; 3], [u8; 3]),
) {
    for_each_pixel_point(color, depth, intrinsics, world_from_camera, params, |_, p, c| sink(p, c));
}

/// [`for_each_point`], with each point's pixel `(i, j)`.
fn for_each_pixel_point(
    color: &Rgb8Image,
    depth: &DepthImage,
    intrinsics: &Intrinsics,
    world_from_camera: &Pose,
    params: &FusionParams,
    mut sink: impl FnMut((u32, u32), [f32; 3], [u8; 3]),
) {
    let stride = params.pixel_stride.max(1);
    for j in (0..depth.height).step_by(stride as usize) {
        for i in (0..depth.width).step_by(stride as usize) {
            let Some(d) = depth.get(i, j) else { continue };
            if d > params.max_depth_m {
                continue;
            }
            let p = world_from_camera.transform_point(intrinsics.backproject_pixel(i, j, d as f64));
            sink((i, j), p.map(|v| v as f32), color.get(i, j));
        }
    }
}

/// Fuse every frame that has a pose into one cloud in the world frame. Frames without a
/// pose are skipped and their names returned, so the caller can record a warning.
pub fn fuse(
    frames: &[Frame],
    params: &FusionParams,
    mut progress: impl FnMut(usize),
) -> Result<(PointCloud, Vec<String>), CoreError> {
    let mut grid = VoxelGrid::new(params.voxel_size_m);
    let mut skipped = Vec::new();
    for (f, frame) in frames.iter().enumerate() {
        let Some(pose) = frame.world_from_camera else {
            skipped.push(frame.name.clone());
            continue;
        };
        let images = frame.load()?;
        for_each_point(&images.color, &images.depth, &frame.intrinsics, &pose, params, |p, c| grid.add(p, c));
        progress(f);
    }
    Ok((grid.into_cloud(), skipped))
}

/// One frame's own cloud, in the camera frame, voxel-averaged.
pub fn frame_cloud(frame: &Frame, params: &FusionParams) -> Result<PointCloud, CoreError> {
    Ok(images_cloud(&*frame.load()?, &frame.intrinsics, params))
}

/// [`frame_cloud`] of a frame whose images are loaded already.
pub fn images_cloud(images: &FrameImages, intrinsics: &Intrinsics, params: &FusionParams) -> PointCloud {
    let mut grid = VoxelGrid::new(params.voxel_size_m);
    for_each_point(&images.color, &images.depth, intrinsics, &Pose::identity(), params, |p, c| grid.add(p, c));
    grid.into_cloud()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(points: &[[f32; 3]]) -> PointCloud {
        PointCloud {
            positions_m: points.to_vec(),
            colors: Some((0..points.len()).map(|i| [10 * i as u8, 0, 0]).collect()),
            normals: None,
            labels: None,
        }
    }

    #[test]
    fn thinning_averages_each_voxel_and_leaves_a_cloud_of_one_point_per_voxel_alone() {
        // Two points share the voxel [0, 1 cm)^3; one is alone in [1, 2 cm) x [0, 1 cm)^2.
        let c = cloud(&[[0.002, 0.002, 0.002], [0.006, 0.004, 0.008], [0.015, 0.005, 0.005]]);
        let t = thin(&c, 0.01);
        assert_eq!(t.len(), 2);
        let p = t.positions_m[0];
        for (k, want) in [0.004f32, 0.003, 0.005].into_iter().enumerate() {
            assert!((p[k] - want).abs() < 1e-7, "{p:?}");
        }
        assert_eq!(t.positions_m[1], [0.015, 0.005, 0.005]);
        assert_eq!(t.colors.as_ref().unwrap(), &vec![[5, 0, 0], [20, 0, 0]]);
        // At 1 mm every point has its own voxel: the cloud itself.
        assert!(matches!(thin(&c, 0.001), std::borrow::Cow::Borrowed(_)));
        assert!(matches!(thin(&c, 0.0), std::borrow::Cow::Borrowed(_)));
        // A cloud fused at 1 cm, thinned at 1 cm: unchanged.
        let mut grid = VoxelGrid::new(0.01);
        for i in 0..2000 {
            let x = i as f32 * 0.0037;
            grid.add([x.sin(), x.cos() * 0.7, 0.3 * x], [1, 2, 3]);
        }
        let fused = grid.into_cloud();
        assert!(matches!(thin(&fused, 0.01), std::borrow::Cow::Borrowed(_)));
    }
}
