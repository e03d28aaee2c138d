//! Projecting 3D proposals into frames.

use countertop_core::{Box2, DepthImage, Intrinsics, Pose};

/// Project points (world frame) into a frame and return the box around those that are
/// visible: inside the image, in front of the camera, and not behind the frame's measured
/// surface by more than `depth_tolerance_m`. Pixels without a depth measurement let the
/// point through (the sensor gives no evidence of occlusion there). `None` when fewer than
/// `min_visible` points are visible.
pub fn visible_box(
    points_in_world: impl Iterator<Item = [f32; 3]>,
    camera_from_world: &Pose,
    intrinsics: &Intrinsics,
    depth: &DepthImage,
    depth_tolerance_m: f32,
    min_visible: usize,
) -> Option<Box2> {
    let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
    let mut n = 0usize;
    for p in points_in_world {
        let q = camera_from_world.transform_point(p.map(f64::from));
        let Some(uv) = intrinsics.project(q) else { continue };
        if !intrinsics.contains(uv) {
            continue;
        }
        let (i, j) = (uv[0] as u32, uv[1] as u32);
        if let Some(d) = depth.get(i, j)
            && (q[2] as f32) > d + depth_tolerance_m
        {
            continue;
        }
        let (u, v) = (uv[0] as f32, uv[1] as f32);
        lo = [lo[0].min(u), lo[1].min(v)];
        hi = [hi[0].max(u), hi[1].max(v)];
        n += 1;
    }
    if n < min_visible.max(1) {
        return None;
    }
    // Extend to whole pixels: the box covers every pixel a visible point fell in.
    Box2::new(lo[0].floor(), lo[1].floor(), hi[0].floor() + 1.0, hi[1].floor() + 1.0)
        .clip(intrinsics.width, intrinsics.height)
}
