//! Turntable captures of the easy scenes' objects in the layout of the Washington RGB-D
//! Object dataset (Lai et al. 2011), and table-top background images without them.
//!
//! ```text
//! <out>/rgbd-dataset/<category>/<category>_<instance>/
//!     <category>_<instance>_<video>_<frame>_crop.png       colour crop around the object
//!     <category>_<instance>_<video>_<frame>_maskcrop.png   same size, 8-bit: object 255, else 0
//!     <category>_<instance>_<video>_<frame>_depthcrop.png  same size, uint16 millimetres
//!     <category>_<instance>_<video>_<frame>_loc.txt        `x,y`: the crop's top-left pixel in
//!                                                          the 640x480 frame
//! <out>/table_backgrounds/table_<NNN>.png                  640x480 tables without the objects
//! ```
//!
//! The instances are [`washington_library`]'s entries, numbered from 1 within their category
//! in library order (`bowl_1`, `bowl_2`, `cap_1`, ...): the objects the easy scenes place. As in
//! the real dataset, each object turns a full turn on a turntable in front of a Kinect-like
//! camera (640x480, focal length 525) for three videos, 1, 2 and 4, at about 30, 45 and 60
//! degrees elevation; frames are numbered from 1. The crop is the object's mask box (from the
//! renderer's instance ids) grown by a fifth of its longer side (at least 8 pixels) on every
//! side, clipped to the frame.

use crate::library::Shape;
use crate::render::render_frame;
use crate::scene::{Placed, Preset, SynthScene, room_box};
use crate::washington::{generate_easy, washington_intrinsics, washington_library};
use crate::write::{mkdir, write};
use countertop_core::images::write_gray8;
use countertop_core::{DepthImage, Intrinsics, Pose, Rgb8Image};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::io;
use std::path::Path;

/// The videos of the real dataset and their camera elevations above the turntable (degrees).
pub const VIDEOS: [(u32, f64); 3] = [(1, 30.0), (2, 45.0), (4, 60.0)];

/// Frames per video of a preset: a full turn in this many steps (tiny: 4, small: 20, so 60
/// views per instance; paper: 120).
pub fn frames_per_video(preset: Preset) -> u32 {
    match preset {
        Preset::Tiny => 4,
        Preset::Small => 20,
        Preset::Paper => 120,
    }
}

/// Table-top background images of a preset: `(count, width, height)`.
pub fn table_background_dimensions(preset: Preset) -> (usize, u32, u32) {
    match preset {
        Preset::Tiny => (4, 640, 480),
        Preset::Small => (40, 640, 480),
        Preset::Paper => (200, 640, 480),
    }
}

/// The instances: `(category, instance number from 1, index into washington_library())`.
pub fn washington_instances() -> Vec<(&'static str, u32, usize)> {
    let lib = washington_library();
    let mut out: Vec<(&'static str, u32, usize)> = Vec::new();
    for (k, kind) in lib.iter().enumerate() {
        let n = out.iter().filter(|(c, _, _)| *c == kind.name).count() as u32 + 1;
        out.push((kind.name, n, k));
    }
    out
}

/// The file stem of a view, `<category>_<instance>_<video>_<frame>`.
pub fn view_stem(category: &str, instance: u32, video: u32, frame: u32) -> String {
    format!("{category}_{instance}_{video}_{frame}")
}

fn turntable_room() -> Vec<Placed> {
    // A lab floor and wall, and the turntable: a dark disc 2 cm high.
    let mut disc = room_box([-0.2, -0.2, 0.0], [0.2, 0.2, 0.02], [70, 70, 75], 0.0);
    disc.shape = Shape::Cylinder { radius_m: 0.22, height_m: 0.02 };
    vec![
        room_box([-5.0, -5.0, -0.02], [5.0, 5.0, 0.0], [160, 150, 135], 0.3),
        room_box([-5.0, 1.6, 0.0], [5.0, 1.7, 4.0], [205, 205, 198], 0.0),
        disc,
    ]
}

/// Grow a pixel range `[x0, x1] x [y0, y1]` by a fifth of its longer side (>= 8 px), clipped.
fn crop_rect(x0: u32, y0: u32, x1: u32, y1: u32, w: u32, h: u32) -> (u32, u32, u32, u32) {
    let side = (x1 - x0 + 1).max(y1 - y0 + 1);
    let m = (side / 5).max(8);
    let (cx0, cy0) = (x0.saturating_sub(m), y0.saturating_sub(m));
    let (cx1, cy1) = ((x1 + m).min(w - 1), (y1 + m).min(h - 1));
    (cx0, cy0, cx1 - cx0 + 1, cy1 - cy0 + 1)
}

/// The part of the frame to render for an object: the projection of its bounding box (the
/// footprint circle's square, any yaw) grown by a fifth of its longer side plus 12 pixels,
/// clipped to the frame: `(x, y, width, height)`. `None` when it is not in front of the camera
/// or outside the frame.
fn window(k: &Intrinsics, world_from_camera: &Pose, object: &Placed) -> Option<(u32, u32, u32, u32)> {
    let camera_from_world = world_from_camera.inverse();
    let r = object.shape.footprint_radius_m() as f64;
    let [bx, by, bz] = object.base_m.map(|v| v as f64);
    let hgt = object.shape.height_m() as f64;
    let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for (dx, dy) in [(-r, -r), (r, -r), (-r, r), (r, r)] {
        for dz in [0.0, hgt] {
            let [u, v] = k.project(camera_from_world.transform_point([bx + dx, by + dy, bz + dz]))?;
            (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
        }
    }
    let pad = 0.2 * (u1 - u0).max(v1 - v0) + 12.0;
    let (x0, y0) = ((u0 - pad).floor().max(0.0), (v0 - pad).floor().max(0.0));
    let (x1, y1) = ((u1 + pad).ceil().min(k.width as f64), (v1 + pad).ceil().min(k.height as f64));
    (x1 > x0 && y1 > y0).then_some((x0 as u32, y0 as u32, (x1 - x0) as u32, (y1 - y0) as u32))
}

/// Write the objects of the easy scenes in the Washington RGB-D Object layout (module docs).
/// Returns the number of views written (each is four files). `progress` is called per view.
pub fn write_washington_objects(preset: Preset, out: &Path, mut progress: impl FnMut()) -> io::Result<usize> {
    let lib = washington_library();
    let k = washington_intrinsics();
    let (w, h) = (k.width, k.height);
    let frames = frames_per_video(preset);
    let root = out.join("rgbd-dataset");
    let mut n = 0;
    for (category, instance, kind_index) in washington_instances() {
        let kind = &lib[kind_index];
        let dir = root.join(category).join(format!("{category}_{instance}"));
        mkdir(&dir)?;
        let height = kind.shape.height_m() as f64;
        let top = 0.02;
        // One turntable scene per instance; each frame turns the object.
        let mut scene = SynthScene {
            name: format!("{category}_{instance}"),
            seed: 0x0B1E_C700 + kind_index as u64,
            room: turntable_room(),
            objects: vec![Placed {
                shape: kind.shape,
                base_m: [0.0, 0.0, top as f32],
                yaw: 0.0,
                base: kind.base,
                band: kind.band,
                bands: kind.bands,
                checker_m: 0.0,
                transparent: false,
                kind: Some(kind_index),
            }],
            library: lib.clone(),
            intrinsics: k.clone(),
            poses: Vec::new(),
            depth_sensor: None,
            colour_camera: None,
        };
        for (video, elevation) in VIDEOS {
            let e = elevation.to_radians();
            // About a metre away, as in the real captures.
            let distance = 1.0;
            let target = [0.0, 0.0, top + 0.5 * height];
            let eye = [0.0, -distance * e.cos(), target[2] + distance * e.sin()];
            let pose = Pose::look_at(eye, target, [0.0, 0.0, 1.0]);
            for frame in 1..=frames {
                scene.objects[0].yaw = std::f32::consts::TAU * (frame - 1) as f32 / frames as f32;
                // Only a window of the 640x480 frame around the object is rendered: the
                // projection of its bounding box, grown by more than the crop's margin.
                let (wx, wy, ww, wh) = window(&k, &pose, &scene.objects[0]).ok_or_else(|| {
                    io::Error::other(format!(
                        "{category}_{instance}, video {video}, frame {frame}: the object is not in view"
                    ))
                })?;
                let kw = Intrinsics::pinhole(ww, wh, k.fx, k.fy, k.cx - wx as f64, k.cy - wy as f64);
                let r = render_frame(&scene, &kw, &pose, (video * 1000 + frame) as usize);
                let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
                for j in 0..wh {
                    for i in 0..ww {
                        if r.instance[(j * ww + i) as usize] == 1 {
                            (x0, y0, x1, y1) = (x0.min(i), y0.min(j), x1.max(i), y1.max(j));
                        }
                    }
                }
                if x0 == u32::MAX {
                    return Err(io::Error::other(format!(
                        "{category}_{instance}, video {video}, frame {frame}: the object is not in view"
                    )));
                }
                let (cx, cy, cw, ch) = crop_rect(wx + x0, wy + y0, wx + x1, wy + y1, w, h);
                if cx < wx || cy < wy || cx + cw > wx + ww || cy + ch > wy + wh {
                    return Err(io::Error::other(format!(
                        "{category}_{instance}, video {video}, frame {frame}: the crop leaves the rendered window"
                    )));
                }
                let (ox, oy) = (cx - wx, cy - wy);
                let mut color = Rgb8Image::new(cw, ch);
                let mut depth = DepthImage::new(cw, ch);
                let mut mask = vec![0u8; (cw * ch) as usize];
                for j in 0..ch {
                    for i in 0..cw {
                        let src = ((oy + j) * ww + ox + i) as usize;
                        let dst = (j * cw + i) as usize;
                        color.put(i, j, r.color.get(ox + i, oy + j));
                        depth.depth_m[dst] = r.depth.depth_m[src];
                        if r.instance[src] == 1 {
                            mask[dst] = 255;
                        }
                    }
                }
                let stem = view_stem(category, instance, video, frame);
                let file = |suffix: &str| dir.join(format!("{stem}_{suffix}"));
                color.write(&file("crop.png")).map_err(io::Error::other)?;
                write_gray8(&file("maskcrop.png"), cw, ch, mask).map_err(io::Error::other)?;
                depth.write_png_u16(&file("depthcrop.png"), 1000.0).map_err(io::Error::other)?;
                write(&file("loc.txt"), format!("{cx},{cy}\n"))?;
                n += 1;
                progress();
            }
        }
    }
    Ok(n)
}

/// Write table-top background images without the five categories: the easy scenes' rooms
/// (made from other seeds than the test scenes') with their objects removed, seen from
/// random viewpoints on the side of the table the easy scenes' cameras are on. Returns the number of images.
pub fn write_table_backgrounds(preset: Preset, seed: u64, out: &Path, mut progress: impl FnMut()) -> io::Result<usize> {
    let (count, _, _) = table_background_dimensions(preset);
    let dir = out.join("table_backgrounds");
    mkdir(&dir)?;
    let per_room = 10;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7AB1_E000);
    let mut n = 0;
    for room in 0..count.div_ceil(per_room) {
        let mut s = generate_easy(room, seed.wrapping_add(3000 + room as u64), 1);
        s.objects.clear();
        let top = s.room[2].shape.height_m() as f64;
        let k = s.intrinsics.clone();
        for f in 0..per_room {
            if n >= count {
                break;
            }
            // From the side of the room the easy scenes' cameras are on, facing its wall.
            let a = rng.random_range(-2.9..-0.25f64);
            let dist = rng.random_range(0.8..1.6);
            let eye = [dist * a.cos(), dist * a.sin(), top + rng.random_range(0.3..0.8)];
            let target = [rng.random_range(-0.4..0.4), rng.random_range(-0.3..0.3), top + rng.random_range(-0.3..0.1)];
            let pose = Pose::look_at(eye, target, [0.0, 0.0, 1.0]);
            let r = render_frame(&s, &k, &pose, f);
            r.color.write(&dir.join(format!("table_{n:03}.png"))).map_err(io::Error::other)?;
            n += 1;
            progress();
        }
    }
    Ok(n)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    #[test]
    fn instances_are_numbered_within_their_category() {
        let inst = washington_instances();
        assert_eq!(inst.len(), 10);
        assert_eq!(&inst[..3], &[("bowl", 1, 0), ("bowl", 2, 1), ("cap", 1, 2)]);
        for (c, _) in crate::washington::CATEGORIES {
            assert_eq!(inst.iter().filter(|(n, _, _)| *n == c).count(), 2, "{c}");
        }
    }

    #[test]
    fn crops_hold_the_object_with_a_margin() {
        assert_eq!(crop_rect(100, 100, 149, 119, 640, 480), (90, 90, 70, 40));
        assert_eq!(crop_rect(0, 2, 20, 30, 640, 480), (0, 0, 29, 39));
        assert_eq!(crop_rect(630, 470, 639, 479, 640, 480), (622, 462, 18, 18));
    }

    #[test]
    fn tiny_objects_and_backgrounds_are_written_in_the_real_layout() {
        let dir = tempfile::tempdir().unwrap();
        let n = write_washington_objects(Preset::Tiny, dir.path(), || {}).unwrap();
        assert_eq!(n, 10 * 3 * 4);
        let inst = dir.path().join("rgbd-dataset/cereal_box/cereal_box_2");
        for video in [1, 2, 4] {
            for frame in 1..=4 {
                let stem = view_stem("cereal_box", 2, video, frame);
                let crop = Rgb8Image::read(&inst.join(format!("{stem}_crop.png"))).unwrap();
                let depth = DepthImage::read_png_u16(&inst.join(format!("{stem}_depthcrop.png")), 1000.0).unwrap();
                assert_eq!((depth.width, depth.height), (crop.width, crop.height));
                let loc = std::fs::read_to_string(inst.join(format!("{stem}_loc.txt"))).unwrap();
                let (x, y) = loc.trim().split_once(',').unwrap();
                let (x, y): (u32, u32) = (x.parse().unwrap(), y.parse().unwrap());
                assert!(x + crop.width <= 640 && y + crop.height <= 480, "{loc} {}x{}", crop.width, crop.height);
                // The object stands about a metre from the camera.
                let valid: Vec<f32> = depth.depth_m.iter().copied().filter(|d| *d > 0.0).collect();
                assert!(valid.iter().any(|d| (0.7..1.3).contains(d)), "{stem}");
            }
        }
        assert!(!dir.path().join("rgbd-dataset/cereal_box/cereal_box_3").exists());
        assert_eq!(write_table_backgrounds(Preset::Tiny, 1, dir.path(), || {}).unwrap(), 4);
        let bg = Rgb8Image::read(&dir.path().join("table_backgrounds/table_003.png")).unwrap();
        assert_eq!((bg.width, bg.height), (640, 480));
    }
}
