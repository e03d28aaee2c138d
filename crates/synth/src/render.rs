//! Exact ray casting of the analytic scene into colour, depth and instance ids, with a
//! time-of-flight depth noise model.

use crate::library::Shape;
use crate::scene::{Placed, SynthScene};
use countertop_core::{DepthImage, Intrinsics, Pose, Rgb8Image};
use rayon::prelude::*;

/// One rendered frame.
#[derive(Debug, Clone)]
pub struct Render {
    /// Colour.
    pub color: Rgb8Image,
    /// Depth as the sensor reports it (noise, dropouts, no depth through glass).
    pub depth: DepthImage,
    /// Exact depth of the first opaque-or-transparent surface (metres, 0 where nothing).
    pub depth_exact_m: Vec<f32>,
    /// Instance id per pixel of the first surface hit: `0` for the room, `k + 1` for object
    /// `k` of [`SynthScene::objects`].
    pub instance: Vec<u32>,
    /// Per object, how many pixels it would cover with nothing in front (for visibility).
    pub unoccluded_pixels: Vec<u32>,
    /// Per object, how many pixels of the depth sensor measured it (the depth camera's own
    /// pixels; the colour camera's when there is no separate depth camera). An object no frame
    /// measures is not in the fused cloud, so the annotation (3D points picked in the cloud,
    /// projected into frames) cannot have it.
    pub measured_pixels: Vec<u32>,
}

/// A hit: distance along the (unit) ray, unit normal, texture coordinate along the height.
#[derive(Debug, Clone, Copy)]
struct Hit {
    t: f32,
    normal: [f32; 3],
    /// Height fraction (0 at the bottom, 1 at the top) for label bands.
    v: f32,
    /// Around-the-object coordinate in [0, 1) for patterns.
    u: f32,
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// A ray origin in a primitive's local frame, with the primitive's yaw: what every ray of a
/// camera shares, computed once per frame and primitive instead of once per ray.
#[derive(Debug, Clone, Copy)]
struct Local {
    /// `sin(yaw)`, `cos(yaw)`.
    s: f32,
    c: f32,
    /// The origin, translated to the base centre and rotated by -yaw.
    o: [f32; 3],
}

impl Local {
    fn new(p: &Placed, origin: [f32; 3]) -> Self {
        // Into the primitive's local frame: translate to its base centre, rotate by -yaw.
        let (s, c) = p.yaw.sin_cos();
        let o = sub(origin, p.base_m);
        Self { s, c, o: [c * o[0] + s * o[1], -s * o[0] + c * o[1], o[2]] }
    }
}

/// Intersect a ray (world frame, unit `dir`) with a placed primitive.
fn intersect(p: &Placed, origin: [f32; 3], dir: [f32; 3]) -> Option<Hit> {
    intersect_local(p, &Local::new(p, origin), dir)
}

/// [`intersect`] from the ray origin's [`Local`] frame of `p`.
fn intersect_local(p: &Placed, local: &Local, dir: [f32; 3]) -> Option<Hit> {
    let Local { s, c, o } = *local;
    let d = [c * dir[0] + s * dir[1], -s * dir[0] + c * dir[1], dir[2]];
    let to_world = |n: [f32; 3]| [c * n[0] - s * n[1], s * n[0] + c * n[1], n[2]];
    match p.shape {
        Shape::Box { size_m } => {
            let lo = [-0.5 * size_m[0], -0.5 * size_m[1], 0.0];
            let hi = [0.5 * size_m[0], 0.5 * size_m[1], size_m[2]];
            let (mut t0, mut t1) = (1e-4f32, f32::INFINITY);
            let mut axis = 0;
            let mut sign = -1.0;
            for k in 0..3 {
                if d[k].abs() < 1e-12 {
                    if o[k] < lo[k] || o[k] > hi[k] {
                        return None;
                    }
                    continue;
                }
                let inv = 1.0 / d[k];
                let (mut ta, mut tb) = ((lo[k] - o[k]) * inv, (hi[k] - o[k]) * inv);
                let mut sg = -1.0;
                if ta > tb {
                    std::mem::swap(&mut ta, &mut tb);
                    sg = 1.0;
                }
                if ta > t0 {
                    t0 = ta;
                    axis = k;
                    sign = sg;
                }
                t1 = t1.min(tb);
                if t0 > t1 {
                    return None;
                }
            }
            if !t0.is_finite() || t0 <= 1e-4 {
                return None;
            }
            let mut n = [0.0; 3];
            n[axis] = sign;
            let hit = [o[0] + t0 * d[0], o[1] + t0 * d[1], o[2] + t0 * d[2]];
            let v = if size_m[2] > 0.0 { hit[2] / size_m[2] } else { 0.0 };
            let u = ((hit[0] - lo[0]) / size_m[0].max(1e-6) + (hit[1] - lo[1]) / size_m[1].max(1e-6)) * 0.5;
            Some(Hit { t: t0, normal: to_world(n), v, u: u.fract() })
        }
        Shape::Cylinder { radius_m, height_m } => {
            let mut best: Option<Hit> = None;
            // Side: (ox + t dx)^2 + (oy + t dy)^2 = r^2.
            let a = d[0] * d[0] + d[1] * d[1];
            if a > 1e-12 {
                let bq = 2.0 * (o[0] * d[0] + o[1] * d[1]);
                let cq = o[0] * o[0] + o[1] * o[1] - radius_m * radius_m;
                let disc = bq * bq - 4.0 * a * cq;
                if disc >= 0.0 {
                    let sq = disc.sqrt();
                    for t in [(-bq - sq) / (2.0 * a), (-bq + sq) / (2.0 * a)] {
                        let z = o[2] + t * d[2];
                        if t > 1e-4 && (0.0..=height_m).contains(&z) {
                            let (x, y) = (o[0] + t * d[0], o[1] + t * d[1]);
                            let u = (y.atan2(x) / std::f32::consts::TAU).rem_euclid(1.0);
                            best = Some(Hit {
                                t,
                                normal: to_world([x / radius_m, y / radius_m, 0.0]),
                                v: z / height_m,
                                u,
                            });
                            break;
                        }
                    }
                }
            }
            // Caps.
            if d[2].abs() > 1e-12 {
                for (z, nz) in [(height_m, 1.0), (0.0, -1.0)] {
                    let t = (z - o[2]) / d[2];
                    let (x, y) = (o[0] + t * d[0], o[1] + t * d[1]);
                    if t > 1e-4 && x * x + y * y <= radius_m * radius_m && best.is_none_or(|b| t < b.t) {
                        best = Some(Hit { t, normal: [0.0, 0.0, nz], v: if nz > 0.0 { 1.0 } else { 0.0 }, u: 0.0 });
                    }
                }
            }
            best
        }
    }
}

/// splitmix64: a stateless hash for per-pixel noise that does not depend on thread order.
fn hash(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

fn uniform(key: u64) -> f32 {
    ((hash(key) >> 40) as f32 + 0.5) / (1u64 << 24) as f32
}

fn gaussian(key: u64) -> f32 {
    let (u1, u2) = (uniform(key), uniform(key ^ 0x5555_5555_5555_5555));
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// Time-of-flight depth noise, standard deviation in metres at depth `z_m` (the axial model
/// of Nguyen et al. 2012 for Kinect, which Kinect v2 roughly halves).
pub fn depth_sigma_m(z_m: f32) -> f32 {
    0.5 * (0.0012 + 0.0019 * (z_m - 0.4) * (z_m - 0.4))
}

/// Cosine below which a surface is seen too obliquely for the sensor (dropout).
pub const GRAZING_COS: f32 = 0.12;

fn first_hit(scene: &SynthScene, origin: [f32; 3], dir: [f32; 3], skip_transparent: bool) -> Option<(usize, Hit)> {
    first_hit_among(scene, 0..scene.room.len() + scene.objects.len(), origin, dir, skip_transparent)
}

/// The nearest hit among primitives `among` (in order; a tie goes to the earlier one).
fn first_hit_among(
    scene: &SynthScene,
    among: impl Iterator<Item = usize>,
    origin: [f32; 3],
    dir: [f32; 3],
    skip_transparent: bool,
) -> Option<(usize, Hit)> {
    let mut best: Option<(usize, Hit)> = None;
    for k in among {
        let p = scene.primitive(k);
        if skip_transparent && p.transparent {
            continue;
        }
        if let Some(h) = intersect(p, origin, dir)
            && best.is_none_or(|(_, b)| h.t < b.t)
        {
            best = Some((k, h));
        }
    }
    best
}

/// Which primitives the rays of one camera can hit, pixel by pixel. Each primitive's world
/// bounding box is projected into the image: when its eight corners are all in front of the
/// camera, the convex hull of their projections holds the primitive's projection, so its
/// bounding rectangle (widened by [`CULL_MARGIN_PX`]) holds every pixel whose ray can hit it;
/// otherwise it may cover any pixel. Each row lists the primitives whose rectangle reaches it,
/// in the scene's order, so testing a pixel's candidates finds exactly the hit that testing
/// every primitive finds (ties go to the earlier primitive either way). A primitive wholly
/// behind the camera is no candidate anywhere.
///
/// Our own rather than a BVH (parry3d's, say): a scene is a few dozen analytic primitives and
/// each frame sees them from elsewhere, so projecting them once per frame is cheaper than
/// building or traversing a tree per ray, and it keeps the hits bit for bit.
struct Candidates {
    /// Per primitive, the columns `[u0, u1]` its rays can pass through.
    cols: Vec<[f32; 2]>,
    /// Per primitive, the camera's eye in its local frame.
    local: Vec<Local>,
    /// Per row, the primitives whose rows include it.
    rows: Vec<Vec<u32>>,
}

/// Pixels added on every side of a projected bounding rectangle.
const CULL_MARGIN_PX: f64 = 2.0;

impl Candidates {
    fn new(scene: &SynthScene, k: &Intrinsics, eye: [f32; 3], rot: &nalgebra::Matrix3<f64>) -> Self {
        let (w, h) = (k.width as f64, k.height as f64);
        let mut cols = Vec::new();
        let mut rows = vec![Vec::new(); k.height as usize];
        let local = scene.all_primitives().map(|p| Local::new(p, eye)).collect();
        for (idx, p) in scene.all_primitives().enumerate() {
            let (lo, hi) = match p.shape {
                Shape::Box { size_m } => {
                    ([-0.5 * size_m[0], -0.5 * size_m[1], 0.0], [0.5 * size_m[0], 0.5 * size_m[1], size_m[2]])
                }
                Shape::Cylinder { radius_m, height_m } => ([-radius_m, -radius_m, 0.0], [radius_m, radius_m, height_m]),
            };
            let (s, c) = (p.yaw as f64).sin_cos();
            let (mut u0, mut u1, mut v0, mut v1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
            let (mut everywhere, mut behind) = (false, 0);
            for corner in 0..8 {
                let l = [
                    if corner & 1 == 0 { lo[0] } else { hi[0] } as f64,
                    if corner & 2 == 0 { lo[1] } else { hi[1] } as f64,
                    if corner & 4 == 0 { lo[2] } else { hi[2] } as f64,
                ];
                let world = [
                    p.base_m[0] as f64 + c * l[0] - s * l[1] - eye[0] as f64,
                    p.base_m[1] as f64 + s * l[0] + c * l[1] - eye[1] as f64,
                    p.base_m[2] as f64 + l[2] - eye[2] as f64,
                ];
                // Camera frame: the transpose of world-from-camera's rotation.
                let cam: [f64; 3] =
                    std::array::from_fn(|r| rot[(0, r)] * world[0] + rot[(1, r)] * world[1] + rot[(2, r)] * world[2]);
                if cam[2] <= 1e-3 {
                    everywhere = true;
                    behind += (cam[2] <= 0.0) as usize;
                    continue;
                }
                let (u, v) = (k.fx * cam[0] / cam[2] + k.cx, k.fy * cam[1] / cam[2] + k.cy);
                (u0, u1, v0, v1) = (u0.min(u), u1.max(u), v0.min(v), v1.max(v));
            }
            if behind == 8 {
                // Wholly behind the camera: a ray's points all have positive depth.
                cols.push([f32::INFINITY, f32::NEG_INFINITY]);
                continue;
            }
            let (u0, u1, v0, v1) = if everywhere {
                (-1.0, w + 1.0, -1.0, h + 1.0)
            } else {
                (u0 - CULL_MARGIN_PX, u1 + CULL_MARGIN_PX, v0 - CULL_MARGIN_PX, v1 + CULL_MARGIN_PX)
            };
            cols.push([u0 as f32, u1 as f32]);
            if u1 < 0.0 || u0 > w || v1 < 0.0 || v0 > h {
                continue;
            }
            for row in rows.iter_mut().take((v1.floor().min(h - 1.0)) as usize + 1).skip(v0.ceil().max(0.0) as usize) {
                row.push(idx as u32);
            }
        }
        Self { cols, local, rows }
    }

    /// The primitives a ray through pixel `(i, j)` can hit, in the scene's order.
    fn at(&self, i: u32, j: u32) -> impl Iterator<Item = usize> + '_ {
        let u = i as f32;
        self.rows[j as usize].iter().map(|&p| p as usize).filter(move |&p| {
            let c = self.cols[p];
            u >= c[0] && u <= c[1]
        })
    }
}

/// [`first_hit`] from the camera's eye over the candidates of pixel `(i, j)` only (the same
/// hit).
#[cfg(test)]
fn first_hit_at(
    scene: &SynthScene,
    cands: &Candidates,
    (i, j): (u32, u32),
    dir: [f32; 3],
    skip_transparent: bool,
) -> Option<(usize, Hit)> {
    let hits = hits_at(scene, cands, (i, j), dir, |_| {});
    if skip_transparent { hits.opaque } else { hits.nearest }
}

/// What a ray from the camera's eye through pixel `(i, j)` hits.
struct PixelHits {
    /// The nearest hit ([`first_hit`]'s).
    nearest: Option<(usize, Hit)>,
    /// The nearest hit on a primitive that is not transparent (`first_hit` skipping them).
    opaque: Option<(usize, Hit)>,
}

/// One pass over the candidates of pixel `(i, j)`: the nearest hit and the nearest opaque hit
/// (ties go to the earlier primitive, as in [`first_hit_among`]), and `hit(k)` for every
/// primitive `k` the ray hits, in the scene's order.
fn hits_at(
    scene: &SynthScene,
    cands: &Candidates,
    (i, j): (u32, u32),
    dir: [f32; 3],
    mut hit: impl FnMut(usize),
) -> PixelHits {
    let mut nearest: Option<(usize, Hit)> = None;
    let mut opaque: Option<(usize, Hit)> = None;
    for k in cands.at(i, j) {
        let p = scene.primitive(k);
        let Some(h) = intersect_local(p, &cands.local[k], dir) else { continue };
        hit(k);
        if !p.transparent && opaque.is_none_or(|(_, b)| h.t < b.t) {
            opaque = Some((k, h));
        }
        if nearest.is_none_or(|(_, b)| h.t < b.t) {
            nearest = Some((k, h));
        }
    }
    PixelHits { nearest, opaque }
}

fn shade(p: &Placed, h: &Hit, dir: [f32; 3], pos: [f32; 3]) -> [f32; 3] {
    let light = [0.3f32, -0.5, 0.81];
    let lambert = dot(h.normal, light).max(0.0);
    let facing = (-dot(h.normal, dir)).max(0.0);
    let k = 0.35 + 0.45 * lambert + 0.2 * facing;
    let mut col = p.base;
    if p.bands > 0 {
        // Label bands up the object plus a printed checker pattern, so kinds differ.
        let band = ((h.v * (2 * p.bands + 1) as f32) as u32) % 2 == 1;
        let checker = (((h.u * 12.0) as u32) + ((h.v * 10.0) as u32)).is_multiple_of(2);
        if band {
            col = p.band;
        } else if checker && p.bands >= 3 {
            col = [col[0] / 2 + p.band[0] / 2, col[1] / 2 + p.band[1] / 2, col[2] / 2 + p.band[2] / 2];
        }
    } else if p.checker_m > 0.0 {
        // Tiles on room surfaces (texture for structure from motion).
        let cell = |v: f32| (v / p.checker_m).floor() as i64;
        if (cell(pos[0]) + cell(pos[1]) + cell(pos[2])).rem_euclid(2) == 0 {
            col = col.map(|v| (v as f32 * 0.8) as u8);
        }
    }
    [col[0] as f32 * k, col[1] as f32 * k, col[2] as f32 * k]
}

/// The first surface seen through the centre of pixel `(i, j)`: its world position (metres)
/// and whether it is transparent. `None` when the ray hits nothing.
pub fn surface_at(
    scene: &SynthScene,
    intrinsics: &Intrinsics,
    world_from_camera: &Pose,
    i: u32,
    j: u32,
) -> Option<([f32; 3], bool)> {
    let eye = world_from_camera.center().map(|v| v as f32);
    let far = world_from_camera.transform_point(intrinsics.backproject_pixel(i, j, 1.0)).map(|v| v as f32);
    let d = sub(far, eye);
    let len = dot(d, d).sqrt();
    let dir = [d[0] / len, d[1] / len, d[2] / len];
    let (k, hit) = first_hit(scene, eye, dir, false)?;
    Some(([eye[0] + hit.t * dir[0], eye[1] + hit.t * dir[1], eye[2] + hit.t * dir[2]], scene.primitive(k).transparent))
}

/// The world-frame unit ray through the centre of pixel `(i, j)` of a camera with rotation
/// `rot` (world from camera), and the length of the camera-frame ray at unit depth (so a hit
/// at distance `t` along the ray is at camera depth `t / len`).
fn pixel_ray(k: &Intrinsics, rot: &nalgebra::Matrix3<f64>, i: u32, j: u32) -> ([f32; 3], f32) {
    let cam = k.backproject_pixel(i, j, 1.0);
    let dw = [
        (rot[(0, 0)] * cam[0] + rot[(0, 1)] * cam[1] + rot[(0, 2)] * cam[2]) as f32,
        (rot[(1, 0)] * cam[0] + rot[(1, 1)] * cam[1] + rot[(1, 2)] * cam[2]) as f32,
        (rot[(2, 0)] * cam[0] + rot[(2, 1)] * cam[1] + rot[(2, 2)] * cam[2]) as f32,
    ];
    let len = dot(dw, dw).sqrt();
    ([dw[0] / len, dw[1] / len, dw[2] / len], len)
}

/// Per object, the pixels of `depth` with a measurement whose id in `ids` (1-based object,
/// 0 for the room) is that object.
fn measured_per_object(depth: &DepthImage, ids: &[u32], n_objects: usize) -> Vec<u32> {
    let mut per_object = vec![0u32; n_objects];
    for (d, &o) in depth.depth_m.iter().zip(ids) {
        if *d > 0.0 && o > 0 {
            per_object[(o - 1) as usize] += 1;
        }
    }
    per_object
}

/// The depth sensor's measurement model, applied to exact depths `raw` (camera z, metres, 0
/// for none) and the cosine of the viewing angle per pixel: grazing-angle dropouts, flying
/// pixels at depth edges, axial noise.
fn sensor_model(raw: &[f32], cosines: &[f32], w: u32, h: u32, key_base: u64) -> DepthImage {
    let mut depth = DepthImage::new(w, h);
    for j in 0..h as usize {
        for i in 0..w as usize {
            let idx = j * w as usize + i;
            let z = raw[idx];
            if z <= 0.0 || cosines[idx] < GRAZING_COS {
                continue;
            }
            let key = key_base ^ ((j as u64) << 32 | i as u64);
            let mut zz = z;
            // Flying pixels: at a depth discontinuity the sensor mixes both surfaces.
            let right = if i + 1 < w as usize { raw[idx + 1] } else { z };
            let below = if j + 1 < h as usize { raw[idx + w as usize] } else { z };
            for nb in [right, below] {
                if nb > 0.0 && (nb - z).abs() > 0.05 && uniform(key ^ 0x77) < 0.5 {
                    let a = uniform(key ^ 0x99);
                    zz = a * z + (1.0 - a) * nb;
                }
            }
            zz += depth_sigma_m(zz) * gaussian(key);
            depth.depth_m[idx] = zz.max(0.0);
        }
    }
    depth
}

/// A depth camera beside the colour camera, whose depth is registered to the colour image,
/// as a Kinect v2's is (GMU Kitchens' depth PNGs are registered to the 1920x1080 colour).
///
/// The physics this brings that a depth rendered from the colour camera lacks:
/// - **field of view**: the time-of-flight camera sees about 70 x 60 degrees, the colour camera
///   84 x 54, so a strip at the left and right of every colour image has no depth at all;
/// - **registration shadows**: the two cameras are `baseline_m` apart, so background the colour
///   camera sees beside a near object can be hidden from the depth camera; those colour pixels
///   get no depth;
/// - **resolution and range**: 512 x 424 depth pixels, splatted onto the colour image, and
///   nothing outside the sensor's operating range.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthSensor {
    /// The depth camera's intrinsics.
    pub intrinsics: Intrinsics,
    /// Position of the depth camera in the colour camera's frame (metres); the two are
    /// taken as parallel.
    pub offset_m: [f64; 3],
    /// Nearest and farthest depth the sensor reports (metres).
    pub range_m: [f32; 2],
}

impl DepthSensor {
    /// A Kinect v2: the time-of-flight camera's typical factory intrinsics (512 x 424, focal
    /// length 365.5 px, so 70 x 60 degrees), 52 mm beside the colour camera (the shift
    /// libfreenect2's registration uses), 0.5 to 4.5 m.
    pub fn kinect_v2() -> Self {
        Self {
            intrinsics: Intrinsics::pinhole(512, 424, 365.5, 365.5, 255.5, 211.5),
            offset_m: [0.052, 0.0, 0.0],
            range_m: [0.5, 4.5],
        }
    }

    /// [`DepthSensor::kinect_v2`] for colour images `colour_width` wide: the real sensor for
    /// colour 640 wide or more; below, its resolution scales down with the colour image's
    /// (same field of view) so that test-sized scenes stay cheap to render.
    pub fn kinect_v2_for(colour_width: u32) -> Self {
        let mut s = Self::kinect_v2();
        if colour_width < 640 {
            let f = colour_width as f64 / 640.0;
            let (w, h) = ((512.0 * f).round() as u32, (424.0 * f).round() as u32);
            s.intrinsics = s.intrinsics.scaled_to(w.max(8), h.max(8));
        }
        s
    }

    /// Depth as this sensor measures it from beside the colour camera at `world_from_colour`,
    /// registered to the colour image of `colour`: each depth pixel's footprint is splatted
    /// onto the colour pixels it covers, nearest surface winning; colour pixels no depth pixel
    /// reaches read 0 (no measurement). Also, per object of the scene, how many depth pixels
    /// measured it.
    pub fn registered_depth(
        &self,
        scene: &SynthScene,
        colour: &Intrinsics,
        world_from_colour: &Pose,
        key_base: u64,
    ) -> (DepthImage, Vec<u32>) {
        let k = &self.intrinsics;
        let (w, h) = (k.width, k.height);
        let eye = world_from_colour.transform_point(self.offset_m).map(|v| v as f32);
        let rot = world_from_colour.0.rotation.to_rotation_matrix();
        let rot = rot.matrix();
        // Exact depth, viewing-angle cosine and object (1-based, 0 for the room) per depth
        // pixel; glass gives none.
        let n_room = scene.room.len();
        let cands = Candidates::new(scene, k, eye, rot);
        let rows: Vec<Vec<(f32, f32, u32)>> = (0..h)
            .into_par_iter()
            .map(|j| {
                (0..w)
                    .map(|i| {
                        let (dir, len) = pixel_ray(k, rot, i, j);
                        match hits_at(scene, &cands, (i, j), dir, |_| {}).nearest {
                            Some((p, hit)) if !scene.primitive(p).transparent => {
                                let z = hit.t / len;
                                let object = if p >= n_room { (p - n_room + 1) as u32 } else { 0 };
                                if z < self.range_m[0] || z > self.range_m[1] {
                                    (0.0, 0.0, object)
                                } else {
                                    (z, (-dot(hit.normal, dir)).max(0.0), object)
                                }
                            }
                            _ => (0.0, 0.0, 0),
                        }
                    })
                    .collect()
            })
            .collect();
        let mut raw = Vec::with_capacity((w * h) as usize);
        let mut cosines = Vec::with_capacity((w * h) as usize);
        let mut objects = Vec::with_capacity((w * h) as usize);
        for (z, c, o) in rows.into_iter().flatten() {
            raw.push(z);
            cosines.push(c);
            objects.push(o);
        }
        // The depth sensor's own noise, in its own pixels (a different key from the colour's).
        let measured = sensor_model(&raw, &cosines, w, h, hash(key_base ^ 0xD3E7_0000));
        let per_object = measured_per_object(&measured, &objects, scene.objects.len());
        // Registration: splat every depth pixel's footprint (its corners at its depth) onto
        // the colour image, z-buffered.
        let (cw, ch) = (colour.width, colour.height);
        let mut out = DepthImage::new(cw, ch);
        let o = self.offset_m;
        for j in 0..h {
            for i in 0..w {
                let z = measured.depth_m[(j * w + i) as usize];
                if z <= 0.0 {
                    continue;
                }
                let zd = z as f64;
                let corner = |di: f64, dj: f64| {
                    let x = ((i as f64 + di) - k.cx) * zd / k.fx + o[0];
                    let y = ((j as f64 + dj) - k.cy) * zd / k.fy + o[1];
                    colour.project([x, y, zd + o[2]])
                };
                let (Some(a), Some(b)) = (corner(-0.5, -0.5), corner(0.5, 0.5)) else { continue };
                let zc = (zd + o[2]) as f32;
                // Colour pixels whose centres fall inside the footprint; at least the one
                // under the footprint's centre.
                let (u0, u1) = ((a[0] - 0.5).ceil().max(0.0), (b[0] - 0.5).floor().min(cw as f64 - 1.0));
                let (v0, v1) = ((a[1] - 0.5).ceil().max(0.0), (b[1] - 0.5).floor().min(ch as f64 - 1.0));
                let (u0, u1, v0, v1) = if u0 > u1 || v0 > v1 {
                    let (uc, vc) = ((0.5 * (a[0] + b[0])).floor(), (0.5 * (a[1] + b[1])).floor());
                    (uc, uc, vc, vc)
                } else {
                    (u0, u1, v0, v1)
                };
                if u1 < 0.0 || v1 < 0.0 || u0 >= cw as f64 || v0 >= ch as f64 {
                    continue;
                }
                for v in v0 as u32..=v1 as u32 {
                    for u in u0 as u32..=u1 as u32 {
                        let px = &mut out.depth_m[(v * cw + u) as usize];
                        if *px <= 0.0 || zc < *px {
                            *px = zc;
                        }
                    }
                }
            }
        }
        (out, per_object)
    }
}

/// Render frame `frame_index` of `scene` from `world_from_camera`.
pub fn render_frame(
    scene: &SynthScene,
    intrinsics: &Intrinsics,
    world_from_camera: &Pose,
    frame_index: usize,
) -> Render {
    let (w, h) = (intrinsics.width, intrinsics.height);
    let n_obj = scene.objects.len();
    let n_room = scene.room.len();
    let eye = world_from_camera.center().map(|v| v as f32);
    let rot = world_from_camera.0.rotation.to_rotation_matrix();
    let rot = rot.matrix();
    let key_base = hash(scene.seed ^ hash(frame_index as u64 + 1));

    let cands = Candidates::new(scene, intrinsics, eye, rot);
    let n_px = (w * h) as usize;
    let mut color = Rgb8Image::new(w, h);
    let mut exact = vec![0.0f32; n_px];
    let mut instance = vec![0u32; n_px];
    let mut raw = vec![0.0f32; n_px];
    let mut cosines = vec![0.0f32; n_px];
    // Rows in parallel, each written in place; per row, how many of its pixels see each object
    // on its own (summed in row order below, so the totals do not depend on the threads).
    let covers: Vec<Vec<u32>> = color
        .data
        .par_chunks_mut(3 * w as usize)
        .zip(exact.par_chunks_mut(w as usize))
        .zip(instance.par_chunks_mut(w as usize))
        .zip(raw.par_chunks_mut(w as usize))
        .zip(cosines.par_chunks_mut(w as usize))
        .enumerate()
        .map(|(j, ((((rgb_row, exact_row), inst_row), raw_row), cos_row))| {
            let j = j as u32;
            let mut cover = vec![0u32; n_obj];
            for i in 0..w {
                let (dir, len) = pixel_ray(intrinsics, rot, i, j);
                // Coverage of every object on its own, for the visible fraction.
                let hits = hits_at(scene, &cands, (i, j), dir, |k| {
                    if k >= n_room {
                        cover[k - n_room] += 1;
                    }
                });
                let Some((k, hit)) = hits.nearest else { continue };
                let prim = scene.primitive(k);
                let z = hit.t / len; // ray length per unit camera z is `len`.
                let at = |t: f32| [eye[0] + t * dir[0], eye[1] + t * dir[1], eye[2] + t * dir[2]];
                let mut rgb = shade(prim, &hit, dir, at(hit.t));
                let mut depth = z;
                if prim.transparent {
                    // Glass: the colour is a tint over what is behind; no valid depth.
                    if let Some((kb, hb)) = hits.opaque {
                        let behind = shade(scene.primitive(kb), &hb, dir, at(hb.t));
                        rgb = [
                            0.45 * rgb[0] + 0.55 * behind[0],
                            0.45 * rgb[1] + 0.55 * behind[1],
                            0.45 * rgb[2] + 0.55 * behind[2],
                        ];
                    }
                    depth = 0.0;
                }
                let px_key = key_base ^ ((j as u64) << 32 | i as u64);
                let tex = 1.0 + 0.06 * (uniform(px_key ^ 0xABCD) - 0.5);
                let i = i as usize;
                rgb_row[3 * i..3 * i + 3].copy_from_slice(&rgb.map(|v| (v * tex).clamp(0.0, 255.0) as u8));
                exact_row[i] = z;
                inst_row[i] = if k >= n_room { (k - n_room + 1) as u32 } else { 0 };
                raw_row[i] = depth;
                cos_row[i] = (-dot(hit.normal, dir)).max(0.0);
            }
            cover
        })
        .collect();
    let mut unoccluded_pixels = vec![0u32; n_obj];
    for cover in covers {
        for (k, c) in cover.into_iter().enumerate() {
            unoccluded_pixels[k] += c;
        }
    }

    // The colour camera (its JPEG round trip is sequential) and the depth sensor side by side.
    let (color, (depth, measured_pixels)) = rayon::join(
        || match &scene.colour_camera {
            Some(camera) => camera.apply(&color, key_base),
            None => color,
        },
        || match &scene.depth_sensor {
            None => {
                let depth = sensor_model(&raw, &cosines, w, h, key_base);
                let measured = measured_per_object(&depth, &instance, n_obj);
                (depth, measured)
            }
            Some(sensor) => sensor.registered_depth(scene, intrinsics, world_from_camera, key_base),
        },
    );
    Render { color, depth, depth_exact_m: exact, instance, unoccluded_pixels, measured_pixels }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::library::library;
    use crate::scene::room_box;
    use countertop_core::camera::KINECT_V2_COLOR_1080P;

    /// A wall 2 m in front of the camera and a box 1 m in front, seen by a Kinect v2.
    fn wall_and_box() -> (SynthScene, Intrinsics, Pose) {
        let mut the_box = room_box([-0.1, 0.95, 0.8], [0.1, 1.05, 1.2], [200, 50, 50], 0.0);
        the_box.kind = None;
        let scene = SynthScene {
            name: "wall".into(),
            seed: 7,
            room: vec![room_box([-5.0, 2.0, -2.0], [5.0, 2.1, 4.0], [180, 180, 180], 0.0), the_box],
            objects: Vec::new(),
            library: library(),
            intrinsics: KINECT_V2_COLOR_1080P.scaled_to(640, 360),
            poses: Vec::new(),
            depth_sensor: Some(DepthSensor::kinect_v2()),
            colour_camera: None,
        };
        let k = scene.intrinsics.clone();
        let pose = Pose::look_at([0.0, 0.0, 1.0], [0.0, 2.0, 1.0], [0.0, 0.0, 1.0]);
        (scene, k, pose)
    }

    #[test]
    fn culled_rays_hit_exactly_what_testing_every_primitive_hits() {
        // Every pixel of frames of a generated kitchen, from the colour camera and from the
        // depth camera beside it: the candidates' first hit is the brute-force first hit.
        let s = &crate::scene::generate(crate::scene::Preset::Tiny, 5)[0];
        let sensor = DepthSensor::kinect_v2_for(s.intrinsics.width);
        let mut hits = 0;
        for f in [0, s.poses.len() / 2, s.poses.len() - 1] {
            let pose = &s.poses[f];
            let rot = pose.0.rotation.to_rotation_matrix();
            let colour_eye = pose.center().map(|v| v as f32);
            let depth_eye = pose.transform_point(sensor.offset_m).map(|v| v as f32);
            for (k, eye) in [(&s.intrinsics, colour_eye), (&sensor.intrinsics, depth_eye)] {
                let cands = Candidates::new(s, k, eye, rot.matrix());
                for j in 0..k.height {
                    for i in 0..k.width {
                        let (dir, _) = pixel_ray(k, rot.matrix(), i, j);
                        for skip in [false, true] {
                            let brute = first_hit(s, eye, dir, skip).map(|(p, h)| (p, h.t));
                            let culled = first_hit_at(s, &cands, (i, j), dir, skip).map(|(p, h)| (p, h.t));
                            assert_eq!(
                                brute, culled,
                                "frame {f}, pixel ({i}, {j}) of a {}x{} camera",
                                k.width, k.height
                            );
                            hits += brute.is_some() as usize;
                        }
                    }
                }
            }
        }
        assert!(hits > 10_000, "{hits}");
    }

    #[test]
    fn registered_depth_has_the_kinect_v2_field_of_view_and_registration_shadow() {
        let (scene, k, pose) = wall_and_box();
        let r = render_frame(&scene, &k, &pose, 0);
        let s = DepthSensor::kinect_v2();
        let row = k.height / 2;
        let depth_at = |u: u32| r.depth.get(u, row);
        // Columns where the depth camera's field of view ends on the wall (z = 2 m), from the
        // colour camera: x = z * (edge slope) + baseline.
        let slope = (s.intrinsics.width as f64 / 2.0) / s.intrinsics.fx;
        let col = |x_over_z: f64| k.fx * x_over_z + k.cx + 0.5;
        let left_edge = col((-slope * 2.0 + s.offset_m[0]) / 2.0);
        let right_edge = col((slope * 2.0 + s.offset_m[0]) / 2.0);
        assert!(left_edge > 40.0 && right_edge < 600.0, "{left_edge} {right_edge}");
        for u in 0..k.width {
            let uc = u as f64 + 0.5;
            if uc < left_edge - 2.0 || uc > right_edge + 2.0 {
                assert_eq!(depth_at(u), None, "column {u} is outside the depth camera's view");
            }
        }
        // Inside the view, off the box, the wall at 2 m (within 5 sigma of the axial noise),
        // but for the shadow and a few mixed pixels at the box's edges.
        let wall: Vec<u32> = (0..k.width)
            .filter(|&u| (u as f64) > left_edge + 3.0 && (u as f64) < right_edge - 3.0)
            .filter(|&u| r.depth_exact_m[(row * k.width + u) as usize] > 1.5)
            .collect();
        let wall_ok =
            wall.iter().filter(|&&u| depth_at(u).is_some_and(|d| (d - 2.0).abs() < 5.0 * depth_sigma_m(2.0))).count();
        let shadow_px_max = (k.fx * 0.052 * (1.0 / 0.95 - 1.0 / 2.0)).ceil() as usize;
        assert!(
            wall_ok + shadow_px_max + 6 >= wall.len(),
            "{wall_ok} of {} wall pixels with the wall's depth",
            wall.len()
        );
        assert!(wall_ok > 350, "{wall_ok} wall pixels with the right depth");
        // The box spans x in [-0.1, 0.1] at z = 0.95. The depth camera, 52 mm to the right,
        // cannot see the wall just left of it: a shadow of b * (1/z_box - 1/z_wall) * fx.
        let box_left = col(-0.1 / 0.95);
        let box_right = col(0.1 / 0.95);
        let shadow_px = k.fx * s.offset_m[0] * (1.0 / 0.95 - 1.0 / 2.0);
        assert!(shadow_px > 8.0, "{shadow_px}");
        for u in (box_left - shadow_px + 2.0) as u32..(box_left - 2.0) as u32 {
            assert_eq!(depth_at(u), None, "column {u}: in the registration shadow");
        }
        // No shadow on the right: the wall there has depth.
        for u in (box_right + 2.0) as u32..(box_right + shadow_px) as u32 {
            let d = depth_at(u).unwrap_or(0.0);
            assert!((d - 2.0).abs() < 0.05, "column {u}: wall expected, found {d}");
        }
        // The box itself at its depth.
        let mid = col(0.0) as u32;
        assert!((depth_at(mid).unwrap() - 0.95).abs() < 0.02);
    }

    #[test]
    fn without_a_depth_sensor_depth_is_seen_from_the_colour_camera() {
        let (mut scene, k, pose) = wall_and_box();
        scene.depth_sensor = None;
        let r = render_frame(&scene, &k, &pose, 0);
        let n = r.depth.depth_m.iter().filter(|&&d| d > 0.0).count();
        assert!(n as f64 > 0.97 * (k.width * k.height) as f64, "{n}");
    }
}
