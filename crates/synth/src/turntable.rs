//! Turntable captures of every product in the BigBird layout, and background images of
//! kitchens without the products (the paper's NYUD-V2 kitchens).
//!
//! ```text
//! <out>/BigBird/<object>/NP{1..5}_{angle}.jpg        colour, angle in degrees
//! <out>/BigBird/<object>/masks/NP{c}_{angle}_mask.pbm object = 0 (black), from valid depth:
//!                                                    the glass bottle's masks are incomplete,
//!                                                    as BigBird's are
//! <out>/backgrounds/kitchen_<NNN>.png                kitchens without the 11 products
//! ```

use crate::library::library;
use crate::render::render_frame;
use crate::scene::{Placed, Preset, SynthScene, generate_scene_with, room_box};
use crate::write::{mkdir, write};
use countertop_core::camera::KINECT_V2_COLOR_1080P;
use countertop_core::{Intrinsics, Pose};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::io;
use std::path::Path;

/// Turntable capture settings of a preset: `(width, height, angle step in degrees)`.
pub fn turntable_dimensions(preset: Preset) -> (u32, u32, u32) {
    match preset {
        Preset::Tiny => (64, 52, 30),
        Preset::Small => (160, 128, 3),
        Preset::Paper => (1280, 1024, 3),
    }
}

/// Background images of a preset: `(count, width, height)`.
pub fn background_dimensions(preset: Preset) -> (usize, u32, u32) {
    match preset {
        Preset::Tiny => (4, 240, 135),
        Preset::Small => (40, 640, 360),
        Preset::Paper => (200, 1920, 1080),
    }
}

/// Elevations of BigBird's five cameras NP1..NP5 (degrees above the turntable plane).
pub const ELEVATIONS_DEG: [f64; 5] = [5.0, 22.0, 40.0, 58.0, 75.0];

fn backdrop() -> Vec<Placed> {
    // A uniform floor and a backdrop behind the turntable, as in BigBird's capture rig.
    vec![
        room_box([-5.0, -5.0, -0.02], [5.0, 5.0, 0.0], [235, 235, 235], 0.0),
        room_box([-5.0, 1.2, 0.0], [5.0, 1.3, 5.0], [215, 215, 220], 0.0),
    ]
}

/// Write the turntable set: every product, five cameras, a full turn.
pub fn write_turntables(preset: Preset, out: &Path, mut progress: impl FnMut()) -> io::Result<usize> {
    let (w, h, step) = turntable_dimensions(preset);
    let lib = library();
    // BigBird's colour cameras have a narrower field of view than Kinect v2: about 40 degrees.
    let f = 0.5 * w as f64 / (20f64.to_radians()).tan();
    let k = Intrinsics::pinhole(w, h, f, f, (w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let mut n = 0;
    for (kind_index, kind) in lib.iter().enumerate().filter(|(_, k)| k.evaluated) {
        let dir = out.join("BigBird").join(kind.name);
        mkdir(&dir.join("masks"))?;
        let height = kind.shape.height_m() as f64;
        // Far enough that the object fills about two thirds of the image height.
        let distance = 0.15 + 2.6 * height.max(kind.shape.footprint_radius_m() as f64 * 2.0);
        for angle in (0..360).step_by(step as usize) {
            let object = Placed {
                shape: kind.shape,
                base_m: [0.0, 0.0, 0.0],
                yaw: (angle as f32).to_radians(),
                base: kind.base,
                band: kind.band,
                bands: kind.bands,
                checker_m: 0.0,
                transparent: kind.transparent,
                kind: Some(kind_index),
            };
            let scene = SynthScene {
                name: kind.name.to_string(),
                seed: kind_index as u64,
                room: backdrop(),
                objects: vec![object],
                library: lib.clone(),
                intrinsics: k.clone(),
                poses: Vec::new(),
                depth_sensor: None,
                // BigBird's DSLRs in their capture rig.
                colour_camera: Some(crate::camera_model::ColourCamera::dslr_light_box()),
            };
            for (c, elev) in ELEVATIONS_DEG.iter().enumerate() {
                let e = elev.to_radians();
                let target = [0.0, 0.0, 0.5 * height];
                let eye = [0.0, -distance * e.cos(), 0.5 * height + distance * e.sin()];
                let pose = Pose::look_at(eye, target, [0.0, 0.0, 1.0]);
                let r = render_frame(&scene, &k, &pose, angle as usize * 8 + c);
                let name = format!("NP{}_{angle}", c + 1);
                // BigBird's files are high-quality JPEG.
                r.color.write_jpeg(&dir.join(format!("{name}.jpg")), 95).map_err(io::Error::other)?;
                // The mask comes from the depth sensor as in BigBird: object pixels with valid
                // depth are black (bit 1 in PBM).
                let mut pbm = format!("P4\n{w} {h}\n").into_bytes();
                let row_bytes = w.div_ceil(8) as usize;
                for j in 0..h {
                    let mut row = vec![0u8; row_bytes];
                    for i in 0..w {
                        let idx = (j * w + i) as usize;
                        if r.instance[idx] == 1 && r.depth.depth_m[idx] > 0.0 {
                            row[(i / 8) as usize] |= 0x80 >> (i % 8);
                        }
                    }
                    pbm.extend_from_slice(&row);
                }
                write(&dir.join("masks").join(format!("{name}_mask.pbm")), pbm)?;
                n += 1;
                progress();
            }
        }
    }
    Ok(n)
}

/// Write background images: kitchens made from other seeds, with clutter but none of the 11
/// products, seen from random hand-held viewpoints.
pub fn write_backgrounds(preset: Preset, seed: u64, out: &Path, mut progress: impl FnMut()) -> io::Result<usize> {
    let (count, w, h) = background_dimensions(preset);
    let dir = out.join("backgrounds");
    mkdir(&dir)?;
    let k = KINECT_V2_COLOR_1080P.scaled_to(w, h);
    let per_kitchen = 10;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xBAC6_0000);
    let mut n = 0;
    for kitchen in 0..count.div_ceil(per_kitchen) {
        let mut s = generate_scene_with(kitchen, seed.wrapping_add(1000 + kitchen as u64), per_kitchen, w, h, false);
        s.intrinsics = k.clone();
        // NYUD-V2's kitchens: Kinect v1 colour, stored at the paper preset's width (so a
        // smaller preset downsamples them as it does the kitchens); their depth is not used.
        let full_width = background_dimensions(Preset::Paper).1;
        s.colour_camera = Some(crate::camera_model::ColourCamera::kinect_v1(s.seed).upsampled_to(full_width));
        s.depth_sensor = None;
        for (f, pose) in s.poses.iter().enumerate() {
            if n >= count {
                break;
            }
            // Perturb the path so backgrounds are not the test scenes' viewpoints.
            let c = pose.center();
            let eye = [c[0] + rng.random_range(-0.3..0.3), c[1] + rng.random_range(-0.3..0.2), c[2]];
            let target = [rng.random_range(-0.8..0.8), 0.4, rng.random_range(0.9..1.4)];
            let p = Pose::look_at(eye, target, [0.0, 0.0, 1.0]);
            let r = render_frame(&s, &k, &p, f);
            r.color.write(&dir.join(format!("kitchen_{n:03}.png"))).map_err(io::Error::other)?;
            n += 1;
            progress();
        }
    }
    Ok(n)
}
