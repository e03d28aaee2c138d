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

/// Intersect a ray (world frame, unit `dir`) with a placed primitive.
fn intersect(p: &Placed, origin: [f32; 3], dir: [f32; 3]) -> Option<Hit> {
    // Into the primitive's local frame: translate to its base centre, rotate by -yaw.
    let (s, c) = p.yaw.sin_cos();
    let o = sub(origin, p.base_m);
    let o = [c * o[0] + s * o[1], -s * o[0] + c * o[1], o[2]];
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
    let mut best: Option<(usize, Hit)> = None;
    for (k, p) in scene.all_primitives().enumerate() {
        if skip_transparent && p.transparent {
            continue;
        }
        if let Some(h) = intersect(p, origin, dir) {
            if best.is_none_or(|(_, b)| h.t < b.t) {
                best = Some((k, h));
            }
        }
    }
    best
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
        let checker = (((h.u * 12.0) as u32) + ((h.v * 10.0) as u32)) % 2 == 0;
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

    struct Px {
        rgb: [u8; 3],
        depth: f32,
        exact: f32,
        inst: u32,
        cos: f32,
    }
    let rows: Vec<(Vec<Px>, Vec<u32>)> = (0..h)
        .into_par_iter()
        .map(|j| {
            let mut cover = vec![0u32; n_obj];
            let row = (0..w)
                .map(|i| {
                    let cam = intrinsics.backproject_pixel(i, j, 1.0);
                    let dw = [
                        (rot[(0, 0)] * cam[0] + rot[(0, 1)] * cam[1] + rot[(0, 2)] * cam[2]) as f32,
                        (rot[(1, 0)] * cam[0] + rot[(1, 1)] * cam[1] + rot[(1, 2)] * cam[2]) as f32,
                        (rot[(2, 0)] * cam[0] + rot[(2, 1)] * cam[1] + rot[(2, 2)] * cam[2]) as f32,
                    ];
                    let len = dot(dw, dw).sqrt();
                    let dir = [dw[0] / len, dw[1] / len, dw[2] / len];
                    // Coverage of every object on its own, for the visible fraction.
                    for (k, o) in scene.objects.iter().enumerate() {
                        if intersect(o, eye, dir).is_some() {
                            cover[k] += 1;
                        }
                    }
                    let Some((k, hit)) = first_hit(scene, eye, dir, false) else {
                        return Px { rgb: [0, 0, 0], depth: 0.0, exact: 0.0, inst: 0, cos: 0.0 };
                    };
                    let prim = scene.primitive(k);
                    let z = hit.t / len; // ray length per unit camera z is `len`.
                    let at = |t: f32| [eye[0] + t * dir[0], eye[1] + t * dir[1], eye[2] + t * dir[2]];
                    let mut rgb = shade(prim, &hit, dir, at(hit.t));
                    let mut depth = z;
                    if prim.transparent {
                        // Glass: the colour is a tint over what is behind; no valid depth.
                        if let Some((kb, hb)) = first_hit(scene, eye, dir, true) {
                            let behind = shade(scene.primitive(kb), &hb, dir, at(hb.t));
                            rgb = [
                                0.45 * rgb[0] + 0.55 * behind[0],
                                0.45 * rgb[1] + 0.55 * behind[1],
                                0.45 * rgb[2] + 0.55 * behind[2],
                            ];
                        }
                        depth = 0.0;
                    }
                    let inst = if k >= n_room { (k - n_room + 1) as u32 } else { 0 };
                    let cos = (-dot(hit.normal, dir)).max(0.0);
                    let px_key = key_base ^ ((j as u64) << 32 | i as u64);
                    let tex = 1.0 + 0.06 * (uniform(px_key ^ 0xABCD) - 0.5);
                    let rgb = rgb.map(|v| (v * tex).clamp(0.0, 255.0) as u8);
                    Px { rgb, depth, exact: z, inst, cos }
                })
                .collect();
            (row, cover)
        })
        .collect();

    let mut color = Rgb8Image::new(w, h);
    let mut exact = vec![0.0f32; (w * h) as usize];
    let mut instance = vec![0u32; (w * h) as usize];
    let mut raw = vec![0.0f32; (w * h) as usize];
    let mut cosines = vec![0.0f32; (w * h) as usize];
    let mut unoccluded_pixels = vec![0u32; n_obj];
    for (j, (row, cover)) in rows.into_iter().enumerate() {
        for (k, c) in cover.into_iter().enumerate() {
            unoccluded_pixels[k] += c;
        }
        for (i, px) in row.into_iter().enumerate() {
            let idx = j * w as usize + i;
            color.put(i as u32, j as u32, px.rgb);
            exact[idx] = px.exact;
            instance[idx] = px.inst;
            raw[idx] = px.depth;
            cosines[idx] = px.cos;
        }
    }

    // Sensor model: grazing-angle dropouts, flying pixels at depth edges, axial noise.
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
    Render { color, depth, depth_exact_m: exact, instance, unoccluded_pixels }
}
