//! Pinhole intrinsics (with optional lens distortion) and rigid poses.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Lens distortion, as the dataset's calibration gives it. Coefficients act on normalised
/// camera coordinates `(x / z, y / z)`, in the Brown–Conrady form OpenCV and COLMAP use.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case")]
pub enum Distortion {
    /// An ideal pinhole.
    #[default]
    None,
    /// Radial terms only (COLMAP `SIMPLE_RADIAL` has `k2 = 0`, `RADIAL` both).
    Radial {
        /// First radial coefficient.
        k1: f64,
        /// Second radial coefficient.
        k2: f64,
    },
    /// Radial and tangential terms (OpenCV's 5-parameter model, COLMAP `OPENCV` has `k3 = 0`).
    BrownConrady {
        /// First radial coefficient.
        k1: f64,
        /// Second radial coefficient.
        k2: f64,
        /// First tangential coefficient.
        p1: f64,
        /// Second tangential coefficient.
        p2: f64,
        /// Third radial coefficient.
        k3: f64,
    },
    /// A model countertop stores but does not apply (fisheye, FOV, FULL_OPENCV...): the
    /// name and raw parameters are kept so nothing from the file is lost.
    Other {
        /// The model's name as the file spells it.
        name: String,
        /// Its parameters, in file order.
        params: Vec<f64>,
    },
}

impl Distortion {
    /// Apply the distortion to normalised coordinates. [`Distortion::Other`] is applied as
    /// the identity.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        match *self {
            Distortion::None | Distortion::Other { .. } => (x, y),
            Distortion::Radial { k1, k2 } => {
                let f = 1.0 + k1 * r2 + k2 * r2 * r2;
                (x * f, y * f)
            }
            Distortion::BrownConrady { k1, k2, p1, p2, k3 } => {
                let f = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
                (x * f + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x), y * f + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y)
            }
        }
    }
}

impl Distortion {
    /// The normalised coordinates that [`Distortion::distort`] maps to `(xd, yd)`: by fixed-point
    /// iteration, as OpenCV's `undistortPoints` does (`x = (xd - tangential(x)) / radial(x)`),
    /// until the step is below 1e-12 or after 50 rounds; within the image of a real lens it
    /// converges in a handful. [`Distortion::Other`] is the identity, as in `distort`: readers
    /// refuse models countertop does not apply, so it only holds what was carried through.
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        let (k1, k2, p1, p2, k3) = match *self {
            Distortion::None | Distortion::Other { .. } => return (xd, yd),
            Distortion::Radial { k1, k2 } => (k1, k2, 0.0, 0.0, 0.0),
            Distortion::BrownConrady { k1, k2, p1, p2, k3 } => (k1, k2, p1, p2, k3),
        };
        let (mut x, mut y) = (xd, yd);
        for _ in 0..50 {
            let r2 = x * x + y * y;
            let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            let (nx, ny) = ((xd - dx) / radial, (yd - dy) / radial);
            let step = (nx - x).abs().max((ny - y).abs());
            (x, y) = (nx, ny);
            if step < 1e-12 {
                break;
            }
        }
        (x, y)
    }
}

/// Pinhole intrinsics of one camera.
///
/// `fx, fy, cx, cy` follow the OpenCV / COLMAP convention, in which the centre of the top-left
/// pixel is `(0, 0)`. [`Intrinsics::project`] converts to countertop's pixel convention (the
/// top-left pixel's *corner* is `(0, 0)`, see [`crate::Box2`]) by adding half a pixel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, in pixels.
    pub fx: f64,
    /// Focal length along y, in pixels.
    pub fy: f64,
    /// Principal point x, in pixels (OpenCV convention).
    pub cx: f64,
    /// Principal point y, in pixels (OpenCV convention).
    pub cy: f64,
    /// Lens distortion.
    #[serde(default)]
    pub distortion: Distortion,
}

/// Kinect v2 colour camera at 1920x1080 (GMU Kitchens' `calib_color.yaml`, digits as given).
#[allow(clippy::excessive_precision)]
pub const KINECT_V2_COLOR_1080P: Intrinsics = Intrinsics {
    width: 1920,
    height: 1080,
    fx: 1047.7637710998533,
    fy: 1051.1749325842486,
    cx: 959.26120509632392,
    cy: 529.11546499433564,
    distortion: Distortion::None,
};

impl Intrinsics {
    /// Check intrinsics read from a file: positive image size, finite positive focal
    /// lengths, a finite principal point. The message names the bad value; readers add the
    /// file and line.
    pub fn validate(&self) -> Result<(), String> {
        if self.width == 0 || self.height == 0 {
            return Err(format!("image size {}x{}: width and height must be positive", self.width, self.height));
        }
        for (name, f) in [("fx", self.fx), ("fy", self.fy)] {
            if !(f.is_finite() && f > 0.0 && f <= MAX_FOCAL_PX) {
                return Err(format!(
                    "focal length {name} = {f:?}: expected a positive finite number of pixels (at most {MAX_FOCAL_PX})"
                ));
            }
        }
        for (name, c) in [("cx", self.cx), ("cy", self.cy)] {
            if !(c.is_finite() && c.abs() <= MAX_FOCAL_PX) {
                return Err(format!("principal point {name} = {c:?}: expected a finite number of pixels"));
            }
        }
        Ok(())
    }

    /// An undistorted pinhole camera.
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self { width, height, fx, fy, cx, cy, distortion: Distortion::None }
    }

    /// The same camera at another resolution (focal lengths and principal point scaled).
    pub fn scaled_to(&self, width: u32, height: u32) -> Self {
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        Self {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            distortion: self.distortion.clone(),
        }
    }

    /// Project a point in the camera frame (metres) to pixel coordinates in countertop's
    /// convention. `None` for points at or behind the camera (z <= 1 mm).
    pub fn project(&self, point_in_camera: [f64; 3]) -> Option<[f64; 2]> {
        let [x, y, z] = point_in_camera;
        if z <= 1e-3 {
            return None;
        }
        let (xn, yn) = self.distortion.distort(x / z, y / z);
        Some([self.fx * xn + self.cx + 0.5, self.fy * yn + self.cy + 0.5])
    }

    /// Back-project pixel `(i, j)` (its centre) at depth `depth_m` to the camera frame: the
    /// inverse of [`Intrinsics::project`], distortion undone ([`Distortion::undistort`]).
    pub fn backproject_pixel(&self, i: u32, j: u32, depth_m: f64) -> [f64; 3] {
        if matches!(self.distortion, Distortion::None) {
            // The undistorted camera keeps its arithmetic, so fused clouds stay the same to the bit.
            return [(i as f64 - self.cx) * depth_m / self.fx, (j as f64 - self.cy) * depth_m / self.fy, depth_m];
        }
        let (xd, yd) = ((i as f64 - self.cx) / self.fx, (j as f64 - self.cy) / self.fy);
        let (x, y) = self.distortion.undistort(xd, yd);
        [x * depth_m, y * depth_m, depth_m]
    }

    /// Whether a pixel coordinate (countertop convention) lies inside the image.
    pub fn contains(&self, uv: [f64; 2]) -> bool {
        uv[0] >= 0.0 && uv[1] >= 0.0 && uv[0] < self.width as f64 && uv[1] < self.height as f64
    }
}

/// Largest focal length (and principal point offset) accepted from a file, in pixels: a
/// 1e6-pixel focal length is a field of view of 0.2 degrees on a 4K image.
pub const MAX_FOCAL_PX: f64 = 1e6;

/// How far from 1 the norm of a quaternion read from a file may be. Files round their
/// quaternions (TUM's to 4 decimals, a norm error of about 1e-4); a norm further from 1 is a
/// corrupt or mis-ordered field, not a rotation.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-2;

/// How far from orthonormal (largest entry of `R^T R - I`) a rotation matrix read from a file
/// may be before it is refused; within it, the nearest rotation is used.
pub const ROTATION_TOLERANCE: f64 = 1e-2;

/// Largest translation component accepted from a file, in the file's units (metres, or an
/// SfM model's arbitrary scale): 1000 km. Larger values are corrupt fields.
pub const MAX_TRANSLATION: f64 = 1e6;

/// Refuse a translation read from a file that is not finite or beyond [`MAX_TRANSLATION`].
pub fn check_translation(t: [f64; 3]) -> Result<(), String> {
    for (name, v) in ["tx", "ty", "tz"].iter().zip(t) {
        if !(v.is_finite() && v.abs() <= MAX_TRANSLATION) {
            return Err(format!(
                "translation {name} = {v:?}: expected a finite value of at most {MAX_TRANSLATION:e} in magnitude"
            ));
        }
    }
    Ok(())
}

/// A rigid transform, used as `world_from_camera` (camera frame to world frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose(pub Isometry3<f64>);

impl Pose {
    /// The identity.
    pub fn identity() -> Self {
        Self(Isometry3::identity())
    }

    /// From a unit quaternion `(w, x, y, z)` (Hamilton) and a translation.
    pub fn from_quaternion_translation(q_wxyz: [f64; 4], t: [f64; 3]) -> Self {
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3]));
        Self(Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), q))
    }

    /// [`Pose::from_quaternion_translation`] for values read from a file: refuses a
    /// non-finite quaternion or translation, a quaternion whose norm is not 1 within
    /// [`QUATERNION_NORM_TOLERANCE`], and translations beyond [`MAX_TRANSLATION`]. The message
    /// names the bad value; readers add the file and line.
    pub fn try_from_quaternion_translation(q_wxyz: [f64; 4], t: [f64; 3]) -> Result<Self, String> {
        let [w, x, y, z] = q_wxyz;
        let norm = (w * w + x * x + y * y + z * z).sqrt();
        if !norm.is_finite() || q_wxyz.iter().any(|v| !v.is_finite()) {
            return Err(format!("quaternion (w x y z) = ({w:?} {x:?} {y:?} {z:?}) is not finite"));
        }
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(format!(
                "quaternion (w x y z) = ({w:?} {x:?} {y:?} {z:?}) has norm {norm:?}: a rotation's quaternion has norm 1 (within {QUATERNION_NORM_TOLERANCE})"
            ));
        }
        check_translation(t)?;
        Ok(Self::from_quaternion_translation(q_wxyz, t))
    }

    /// [`Pose::from_rotation_rows_translation`] for values read from a file: refuses
    /// non-finite entries, a matrix further than [`ROTATION_TOLERANCE`] from orthonormal or
    /// with a negative determinant (a reflection), and translations beyond
    /// [`MAX_TRANSLATION`].
    pub fn try_from_rotation_rows_translation(r: [[f64; 3]; 3], t: [f64; 3]) -> Result<Self, String> {
        if r.iter().flatten().any(|v| !v.is_finite()) {
            return Err(format!("rotation {r:?} has a non-finite entry"));
        }
        let m = nalgebra::Matrix3::from_fn(|i, j| r[i][j]);
        let off = (m.transpose() * m - nalgebra::Matrix3::identity()).abs().max();
        if off > ROTATION_TOLERANCE {
            return Err(format!(
                "rotation {r:?} is not orthonormal: R^T R differs from the identity by {off:.3e} (at most {ROTATION_TOLERANCE})"
            ));
        }
        if m.determinant() <= 0.0 {
            return Err(format!("rotation {r:?} has determinant {:.4}: a reflection, not a rotation", m.determinant()));
        }
        check_translation(t)?;
        Ok(Self::from_rotation_rows_translation(r, t))
    }

    /// From a row-major 3x3 rotation matrix and a translation. The rotation is
    /// re-orthonormalised (nearest rotation), so slightly noisy file values are accepted.
    pub fn from_rotation_rows_translation(r: [[f64; 3]; 3], t: [f64; 3]) -> Self {
        let m = nalgebra::Matrix3::from_fn(|i, j| r[i][j]);
        let rot = nalgebra::Rotation3::from_matrix(&m);
        Self(Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), UnitQuaternion::from_rotation_matrix(&rot)))
    }

    /// A camera at `eye` looking at `target`, with image "up" as close to `up` as possible
    /// (camera frame: x right, y down, z forward). Returns `world_from_camera`.
    pub fn look_at(eye: [f64; 3], target: [f64; 3], up: [f64; 3]) -> Self {
        let eye = Vector3::from(eye);
        let z = (Vector3::from(target) - eye).normalize();
        let mut x = z.cross(&Vector3::from(up));
        if x.norm() < 1e-9 {
            x = z.cross(&Vector3::new(1.0, 0.0, 0.0));
        }
        let x = x.normalize();
        let y = z.cross(&x);
        let m = nalgebra::Matrix3::from_columns(&[x, y, z]);
        let rot = nalgebra::Rotation3::from_matrix_unchecked(m);
        Self(Isometry3::from_parts(Translation3::from(eye), UnitQuaternion::from_rotation_matrix(&rot)))
    }

    /// Apply the transform to a point.
    pub fn transform_point(&self, p: [f64; 3]) -> [f64; 3] {
        let q = self.0 * Point3::from(p);
        [q.x, q.y, q.z]
    }

    /// `self * other`: for `self = a_from_b` and `other = b_from_c`, `a_from_c`.
    pub fn compose(&self, other: &Pose) -> Self {
        Self(self.0 * other.0)
    }

    /// The inverse transform (`camera_from_world` for a `world_from_camera` pose).
    pub fn inverse(&self) -> Self {
        Self(self.0.inverse())
    }

    /// The camera centre in the world frame (the translation of `world_from_camera`).
    pub fn center(&self) -> [f64; 3] {
        let t = self.0.translation.vector;
        [t.x, t.y, t.z]
    }

    /// Rotation as a unit quaternion `(w, x, y, z)`.
    pub fn quaternion_wxyz(&self) -> [f64; 4] {
        let q = self.0.rotation.quaternion();
        [q.w, q.i, q.j, q.k]
    }

    /// Rotation as a row-major 3x3 matrix.
    pub fn rotation_rows(&self) -> [[f64; 3]; 3] {
        let m = self.0.rotation.to_rotation_matrix();
        let m = m.matrix();
        [[m[(0, 0)], m[(0, 1)], m[(0, 2)]], [m[(1, 0)], m[(1, 1)], m[(1, 2)]], [m[(2, 0)], m[(2, 1)], m[(2, 2)]]]
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn back_projection_undoes_the_distortion_projection_applies() {
        let d = Distortion::BrownConrady { k1: 0.09, k2: -0.2, p1: 0.0015, p2: -0.001, k3: 0.08 };
        let k = Intrinsics { distortion: d, ..Intrinsics::pinhole(1920, 1080, 1050.0, 1052.0, 959.3, 529.1) };
        for (i, j) in [(0, 0), (1919, 1079), (960, 540), (100, 900), (1700, 50)] {
            let p = k.backproject_pixel(i, j, 1.7);
            assert!((p[2] - 1.7).abs() < 1e-12);
            let uv = k.project(p).unwrap();
            assert!(
                (uv[0] - (i as f64 + 0.5)).abs() < 1e-6 && (uv[1] - (j as f64 + 0.5)).abs() < 1e-6,
                "{i},{j}: {uv:?}"
            );
        }
        // Radial only, and the corner moves: undistorting is not the identity there.
        let r = Intrinsics { distortion: Distortion::Radial { k1: -0.25, k2: 0.07 }, ..k.clone() };
        let (p, q) = (
            r.backproject_pixel(0, 0, 1.0),
            Intrinsics::pinhole(1920, 1080, 1050.0, 1052.0, 959.3, 529.1).backproject_pixel(0, 0, 1.0),
        );
        assert!((p[0] - q[0]).abs() > 0.05, "{p:?} vs {q:?}");
        let uv = r.project(p).unwrap();
        assert!((uv[0] - 0.5).abs() < 1e-6 && (uv[1] - 0.5).abs() < 1e-6, "{uv:?}");
    }

    use super::*;

    #[test]
    fn project_backproject_round_trip() {
        let k = Intrinsics::pinhole(640, 480, 525.0, 525.0, 319.5, 239.5);
        let p = k.backproject_pixel(100, 200, 2.0);
        let uv = k.project(p).unwrap();
        assert!((uv[0] - 100.5).abs() < 1e-9 && (uv[1] - 200.5).abs() < 1e-9);
        assert!(k.project([0.0, 0.0, -1.0]).is_none());
    }

    #[test]
    fn scaling_keeps_the_optical_axis() {
        let k = KINECT_V2_COLOR_1080P.scaled_to(480, 270);
        let k0 = &KINECT_V2_COLOR_1080P;
        let uv0 = k0.project([0.1, 0.05, 1.0]).unwrap();
        let uv = k.project([0.1, 0.05, 1.0]).unwrap();
        assert!((uv[0] * 4.0 - uv0[0]).abs() < 1e-6, "{uv:?} {uv0:?}");
        assert!((uv[1] * 4.0 - uv0[1]).abs() < 1e-6);
    }

    #[test]
    fn look_at_points_the_optical_axis_at_the_target() {
        let pose = Pose::look_at([1.0, 2.0, 3.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]);
        let camera_from_world = pose.inverse();
        let t = camera_from_world.transform_point([0.0, 0.0, 0.0]);
        assert!(t[0].abs() < 1e-9 && t[1].abs() < 1e-9);
        assert!((t[2] - 14f64.sqrt()).abs() < 1e-9);
        // World up appears as image up (negative y).
        let up = camera_from_world.transform_point([0.0, 0.0, 1.0]);
        assert!(up[1] < t[1]);
        let q = pose.quaternion_wxyz();
        let back = Pose::from_quaternion_translation(q, pose.center());
        assert!((back.transform_point([0.3, 0.2, 0.1])[0] - pose.transform_point([0.3, 0.2, 0.1])[0]).abs() < 1e-9);
    }
}
