//! Scene layout, placement of objects on support surfaces, and the hand-held camera path.

use crate::library::{ObjectKind, Shape, library};
use crate::render::render_frame;
use countertop_core::camera::KINECT_V2_COLOR_1080P;
use countertop_core::{
    ClassSet, CoreError, Frame, FrameImages, FrameSource, GroundTruth, GtBox, GtObject, Intrinsics, ObjectClass, Pose,
    Scene,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// A primitive placed in the world: standing on `base_m`, rotated by `yaw` about z.
#[derive(Debug, Clone, PartialEq)]
pub struct Placed {
    /// Shape in its local frame.
    pub shape: Shape,
    /// Centre of its base, world frame (metres).
    pub base_m: [f32; 3],
    /// Rotation about the world z axis (radians).
    pub yaw: f32,
    /// Base colour.
    pub base: [u8; 3],
    /// Label-band colour.
    pub band: [u8; 3],
    /// Number of label bands (0 for plain surfaces).
    pub bands: u32,
    /// Tile size of a checker texture on room surfaces (0 for none), metres.
    pub checker_m: f32,
    /// Whether the depth sensor sees through it.
    pub transparent: bool,
    /// Index into the library for objects (`None` for room surfaces).
    pub kind: Option<usize>,
}

/// A generated scene: geometry, camera and path.
#[derive(Debug, Clone)]
pub struct SynthScene {
    /// Name (`gmu_scene_001`, ...).
    pub name: String,
    /// The seed it was made from.
    pub seed: u64,
    /// Room surfaces: floor, wall, counter, shelf, appliance.
    pub room: Vec<Placed>,
    /// Objects, evaluated and clutter.
    pub objects: Vec<Placed>,
    /// The library the objects' `kind` indexes.
    pub library: Vec<ObjectKind>,
    /// Camera intrinsics.
    pub intrinsics: Intrinsics,
    /// `world_from_camera` per frame.
    pub poses: Vec<Pose>,
    /// The depth camera whose depth is registered to the colour images; `None` renders
    /// depth from the colour camera itself (one ideal RGB-D camera).
    pub depth_sensor: Option<crate::render::DepthSensor>,
    /// The colour camera's image formation applied to the rendered colour; `None` keeps the
    /// renderer's ideal image.
    pub colour_camera: Option<crate::camera_model::ColourCamera>,
}

impl SynthScene {
    /// Room surfaces then objects.
    pub fn all_primitives(&self) -> impl Iterator<Item = &Placed> {
        self.room.iter().chain(self.objects.iter())
    }

    /// Primitive `k` of [`SynthScene::all_primitives`].
    pub fn primitive(&self, k: usize) -> &Placed {
        if k < self.room.len() { &self.room[k] } else { &self.objects[k - self.room.len()] }
    }
}

/// Sizes of generated datasets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// For tests: one kitchen, 12 frames at 240x135, a short stretch of the hand-held path
    /// (the middle 40%: consecutive frames overlap as a video's do, so that SfM can chain them).
    Tiny,
    /// The demo: nine kitchens of 60 frames at 640x360.
    Small,
    /// The paper's Table 1: nine kitchens with its frame counts at 1920x1080.
    Paper,
}

/// Frames per kitchen in the paper's Table 1.
pub const PAPER_FRAMES: [usize; 9] = [880, 728, 763, 714, 1316, 451, 740, 398, 745];

impl Preset {
    /// Frames of each kitchen.
    pub fn frames_per_scene(self) -> Vec<usize> {
        match self {
            Preset::Tiny => vec![12],
            Preset::Small => vec![60; 9],
            Preset::Paper => PAPER_FRAMES.to_vec(),
        }
    }

    /// Image size `(width, height)` of the kitchens.
    pub fn resolution(self) -> (u32, u32) {
        match self {
            Preset::Tiny => (240, 135),
            Preset::Small => (640, 360),
            Preset::Paper => (1920, 1080),
        }
    }

    /// The stretch of the kitchen's hand-held sweep the frames cover, `[start, end]` as
    /// fractions of the whole sweep (left table to the counter's right end).
    pub fn path_span(self) -> [f32; 2] {
        match self {
            Preset::Tiny => [0.3, 0.7],
            Preset::Small | Preset::Paper => [0.0, 1.0],
        }
    }

    /// All presets with their names.
    pub const ALL: [(&'static str, Preset); 3] =
        [("tiny", Preset::Tiny), ("small", Preset::Small), ("paper", Preset::Paper)];
}

/// A plain axis-aligned box from two corners (room surfaces, backdrops, tables).
pub fn room_box(min: [f32; 3], max: [f32; 3], color: [u8; 3], checker_m: f32) -> Placed {
    Placed {
        shape: Shape::Box { size_m: [max[0] - min[0], max[1] - min[1], max[2] - min[2]] },
        base_m: [0.5 * (min[0] + max[0]), 0.5 * (min[1] + max[1]), min[2]],
        yaw: 0.0,
        base: color,
        band: color,
        bands: 0,
        checker_m,
        transparent: false,
        kind: None,
    }
}

/// A support surface: a rectangle `[x0, x1] x [y0, y1]` at height `z` with a height limit.
struct Surface {
    x: [f32; 2],
    y: [f32; 2],
    z: f32,
    max_height: f32,
}

/// Generate the scenes of a preset. Scene `k` is made from its own seed, `seed + k`.
pub fn generate(preset: Preset, seed: u64) -> Vec<SynthScene> {
    let (w, h) = preset.resolution();
    preset
        .frames_per_scene()
        .into_iter()
        .enumerate()
        .map(|(k, frames)| generate_scene_along(k, seed.wrapping_add(k as u64), frames, w, h, true, preset.path_span()))
        .collect()
}

/// One kitchen: scene `index` (it names the scene) from `seed`, with `frames` frames at
/// `width x height`. Without products, only clutter is placed (background images).
pub fn generate_scene_with(
    index: usize,
    seed: u64,
    frames: usize,
    width: u32,
    height: u32,
    with_products: bool,
) -> SynthScene {
    generate_scene_along(index, seed, frames, width, height, with_products, [0.0, 1.0])
}

/// [`generate_scene_with`], the frames spread over the stretch `span` of the sweep (see
/// [`Preset::path_span`]).
pub fn generate_scene_along(
    index: usize,
    seed: u64,
    frames: usize,
    width: u32,
    height: u32,
    with_products: bool,
    span: [f32; 2],
) -> SynthScene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let lib = library();
    // The room: a counter along x against a wall at y = 0.62, an upper shelf, a microwave.
    let counter_top = 0.9;
    let counter_len = rng.random_range(1.8..2.4f32);
    let micro_x = rng.random_range(0.25..0.6f32) * counter_len * 0.5;
    let micro = ([micro_x, 0.2, counter_top], [micro_x + 0.48, 0.58, counter_top + 0.3]);
    let shelf_z = rng.random_range(1.32..1.45f32);
    let shelf = ([-0.5 * counter_len + 0.1, 0.32, shelf_z - 0.025], [micro_x - 0.05, 0.62, shelf_z]);
    // A table beside the counter's left end.
    let table_top = rng.random_range(0.72..0.78f32);
    let table = ([-0.5 * counter_len - 1.0, -0.2, 0.0], [-0.5 * counter_len - 0.25, 0.5, table_top]);
    let wall_color = [200 + rng.random_range(0..40u8), 195, 180];
    let counter_color = [rng.random_range(90..160u8), 100, rng.random_range(80..130u8)];
    let room = vec![
        room_box([-3.0, -3.0, -0.05], [3.0, 3.0, 0.0], [120, 110, 100], 0.3),
        room_box([-3.0, 0.62, 0.0], [3.0, 0.7, 2.6], wall_color, 0.15),
        room_box([-3.05, -3.0, 0.0], [-3.0, 0.7, 2.6], wall_color, 0.15),
        room_box([3.0, -3.0, 0.0], [3.05, 0.7, 2.6], wall_color, 0.15),
        room_box([-0.5 * counter_len, 0.0, 0.0], [0.5 * counter_len, 0.62, counter_top], counter_color, 0.1),
        room_box(shelf.0, shelf.1, [150, 120, 90], 0.0),
        room_box(micro.0, micro.1, [60, 60, 65], 0.07),
        room_box(table.0, table.1, [120, 80, 50], 0.0),
    ];
    let surfaces = [
        Surface {
            x: [-0.5 * counter_len + 0.05, micro_x - 0.05],
            y: [0.05, 0.55],
            z: counter_top,
            max_height: shelf_z - counter_top - 0.06,
        },
        Surface { x: [micro_x + 0.53, 0.5 * counter_len - 0.05], y: [0.05, 0.55], z: counter_top, max_height: 1.0 },
        Surface { x: [shelf.0[0] + 0.03, shelf.1[0] - 0.03], y: [0.36, 0.58], z: shelf_z, max_height: 1.0 },
        Surface { x: [table.0[0] + 0.05, table.1[0] - 0.05], y: [-0.15, 0.45], z: table_top, max_height: 1.0 },
        Surface { x: [micro.0[0] + 0.04, micro.1[0] - 0.04], y: [0.24, 0.54], z: micro.1[2], max_height: 1.0 },
    ];
    // Objects: 10 to 16, drawn from the products (each at most once) and some clutter.
    let n_products = 11usize;
    let total = rng.random_range(10..=16usize).min(n_products + 4);
    let mut kinds: Vec<usize> = (0..n_products).collect();
    for i in (1..kinds.len()).rev() {
        let j = rng.random_range(0..=i);
        kinds.swap(i, j);
    }
    let (n_prod, total) = if with_products {
        ((total - rng.random_range(2..=4usize)).min(n_products), total)
    } else {
        (0, rng.random_range(3..=6))
    };
    let mut chosen: Vec<usize> = kinds[..n_prod].to_vec();
    while chosen.len() < total {
        chosen.push(rng.random_range(n_products..lib.len()));
    }
    // Should a big object find no room, small clutter (mugs, jars) fills in, so that every
    // scene has at least 10 objects.
    let small_clutter: Vec<usize> =
        (n_products..lib.len()).filter(|&k| lib[k].shape.footprint_radius_m() <= 0.05).collect();
    for _ in 0..8 {
        chosen.push(small_clutter[rng.random_range(0..small_clutter.len())]);
    }
    let mut objects: Vec<Placed> = Vec::new();
    let mut placed_on = [0usize; 5];
    for (n, &kind) in chosen.iter().enumerate() {
        let wanted = if with_products { total.max(10) } else { total };
        if objects.len() >= wanted {
            break;
        }
        let k = &lib[kind];
        // Spread over the surfaces: the first five objects go one per surface.
        for attempt in 0..200 {
            let s = if n < surfaces.len() && attempt < 50 { n } else { rng.random_range(0..surfaces.len()) };
            let surf = &surfaces[s];
            let r = k.shape.footprint_radius_m();
            if k.shape.height_m() > surf.max_height
                || surf.x[1] - surf.x[0] < 2.0 * r
                || surf.y[1] - surf.y[0] < 2.0 * r
            {
                continue;
            }
            let x = rng.random_range(surf.x[0] + r..=surf.x[1] - r);
            let y = rng.random_range(surf.y[0] + r..=surf.y[1] - r);
            let yaw = if matches!(k.shape, Shape::Box { .. }) { rng.random_range(-0.6..0.6f32) } else { 0.0 };
            let clear = objects.iter().all(|o| {
                let d = ((o.base_m[0] - x).powi(2) + (o.base_m[1] - y).powi(2)).sqrt();
                (o.base_m[2] - surf.z).abs() > 0.01 || d > r + o.shape.footprint_radius_m() + 0.01
            });
            if !clear {
                continue;
            }
            objects.push(Placed {
                shape: k.shape,
                base_m: [x, y, surf.z],
                yaw,
                base: k.base,
                band: k.band,
                bands: k.bands,
                checker_m: 0.0,
                transparent: k.transparent,
                kind: Some(kind),
            });
            placed_on[s] += 1;
            break;
        }
    }
    // The hand-held path: a smooth sweep in front of the counter with jitter.
    let intrinsics = KINECT_V2_COLOR_1080P.scaled_to(width, height);
    let phase = rng.random_range(0.0..std::f32::consts::TAU);
    let poses = (0..frames)
        .map(|f| {
            let t = if frames > 1 { f as f32 / (frames - 1) as f32 } else { 0.5 };
            let s = span[0] + t * (span[1] - span[0]);
            let jitter = |rng: &mut ChaCha8Rng, a: f32| rng.random_range(-a..a);
            // From the table at the left to the counter's right end.
            let eye = [
                -0.5 * counter_len - 0.4 + s * (0.95 * counter_len + 0.4) + jitter(&mut rng, 0.01),
                -0.55 - 0.55 * (0.5 + 0.5 * (std::f32::consts::TAU * s * 1.3 + phase).sin()) + jitter(&mut rng, 0.01),
                1.3 + 0.2 * (std::f32::consts::TAU * s * 0.8 + phase).cos() + jitter(&mut rng, 0.01),
            ];
            let target = [
                -0.5 * counter_len - 0.55 + s * (0.8 * counter_len + 0.55) + jitter(&mut rng, 0.03),
                0.35,
                counter_top + 0.15 + 0.1 * (std::f32::consts::TAU * s).sin() + jitter(&mut rng, 0.03),
            ];
            Pose::look_at(eye.map(f64::from), target.map(f64::from), [0.0, 0.0, 1.0])
        })
        .collect();
    // A Kinect v2: depth from the time-of-flight camera beside the colour camera, registered.
    let depth_sensor = Some(crate::render::DepthSensor::kinect_v2_for(width));
    SynthScene {
        name: format!("gmu_scene_{:03}", index + 1),
        seed,
        room,
        objects,
        library: lib,
        intrinsics,
        poses,
        depth_sensor,
        // Hand-held Kinect v2 video in a home kitchen.
        colour_camera: Some(crate::camera_model::ColourCamera::kinect_v2(seed)),
    }
}

/// Objects with fewer visible pixels than this in a frame get no ground-truth box there.
pub const MIN_VISIBLE_PIXELS: u32 = 12;

/// Objects the depth sensor measured in fewer pixels than this over all of a scene's frames are
/// not annotated at all. GMU Kitchens' annotation picks each object's 3D points in the fused
/// cloud and projects them into the frames; an object no depth frame measured (one seen only
/// in the colour image's strip outside the depth camera's view, say) is not in that cloud.
pub const MIN_MEASURED_PIXELS: u32 = 12;

/// Per-object totals of [`crate::Render::measured_pixels`] over a scene's frames, and which
/// objects that makes annotated.
#[derive(Debug, Clone)]
pub struct MeasuredObjects {
    totals: Vec<u32>,
    transparent: Vec<bool>,
}

impl MeasuredObjects {
    /// Nothing measured yet, for the objects of `synth`.
    pub fn new(synth: &SynthScene) -> Self {
        Self {
            totals: vec![0; synth.objects.len()],
            transparent: synth.objects.iter().map(|o| o.transparent).collect(),
        }
    }

    /// Add one frame's render.
    pub fn add(&mut self, r: &crate::Render) {
        for (t, &m) in self.totals.iter_mut().zip(&r.measured_pixels) {
            *t += m;
        }
    }

    /// Whether object `instance` is annotated: measured in at least [`MIN_MEASURED_PIXELS`].
    /// The glass bottle is annotated regardless: ours is glass all over and never measured,
    /// while the real bottle's cap and label put some of it in the cloud (the paper evaluates
    /// it).
    pub fn annotated(&self, instance: u32) -> bool {
        let k = instance as usize;
        self.transparent.get(k).copied().unwrap_or(false)
            || self.totals.get(k).is_some_and(|&n| n >= MIN_MEASURED_PIXELS)
    }

    /// Drop the boxes and 3D segments of objects that are not annotated.
    pub fn keep_annotated(&self, boxes_per_frame: &mut [Vec<GtBox>], objects: &mut Vec<GtObject>) {
        for boxes in boxes_per_frame.iter_mut() {
            boxes.retain(|b| self.annotated(b.instance));
        }
        objects.retain(|o| self.annotated(o.instance));
    }
}

/// Surface points of a placed object in the world frame, on a grid of `spacing_m`.
pub fn surface_points(p: &Placed, spacing_m: f32) -> Vec<[f32; 3]> {
    let (s, c) = p.yaw.sin_cos();
    let to_world =
        |l: [f32; 3]| [p.base_m[0] + c * l[0] - s * l[1], p.base_m[1] + s * l[0] + c * l[1], p.base_m[2] + l[2]];
    let steps = |len: f32| ((len / spacing_m).ceil() as usize).max(1);
    let mut out = Vec::new();
    match p.shape {
        Shape::Box { size_m: [sx, sy, sz] } => {
            let (hx, hy) = (0.5 * sx, 0.5 * sy);
            let (nx, ny, nz) = (steps(sx), steps(sy), steps(sz));
            let lerp = |a: f32, b: f32, i: usize, n: usize| a + (b - a) * i as f32 / n as f32;
            for i in 0..=nx {
                for k in 0..=nz {
                    let (x, z) = (lerp(-hx, hx, i, nx), lerp(0.0, sz, k, nz));
                    out.push(to_world([x, -hy, z]));
                    out.push(to_world([x, hy, z]));
                }
                for j in 0..=ny {
                    out.push(to_world([lerp(-hx, hx, i, nx), lerp(-hy, hy, j, ny), sz]));
                }
            }
            for j in 1..ny {
                for k in 0..=nz {
                    let (y, z) = (lerp(-hy, hy, j, ny), lerp(0.0, sz, k, nz));
                    out.push(to_world([-hx, y, z]));
                    out.push(to_world([hx, y, z]));
                }
            }
        }
        Shape::Cylinder { radius_m, height_m } => {
            let na = steps(std::f32::consts::TAU * radius_m);
            let nz = steps(height_m);
            for a in 0..na {
                let th = std::f32::consts::TAU * a as f32 / na as f32;
                for k in 0..=nz {
                    out.push(to_world([radius_m * th.cos(), radius_m * th.sin(), height_m * k as f32 / nz as f32]));
                }
            }
            let nr = steps(radius_m);
            for r in 1..nr {
                let rr = radius_m * r as f32 / nr as f32;
                let na = steps(std::f32::consts::TAU * rr);
                for a in 0..na {
                    let th = std::f32::consts::TAU * a as f32 / na as f32;
                    out.push(to_world([rr * th.cos(), rr * th.sin(), height_m]));
                }
            }
            out.push(to_world([0.0, 0.0, height_m]));
        }
    }
    out
}

/// The class set of generated scenes: the 11 products, then the clutter classes.
pub fn class_set(lib: &[ObjectKind]) -> ClassSet {
    let mut classes = ClassSet::bigbird();
    for k in lib.iter().filter(|k| !k.evaluated) {
        classes.add(ObjectClass { name: k.name.to_string(), evaluated: false, transparent: false });
    }
    classes
}

/// The ground-truth boxes of one rendered frame: the box of each object's visible pixels
/// (objects with at least [`MIN_VISIBLE_PIXELS`]) and its visible fraction.
pub fn frame_boxes(synth: &SynthScene, classes: &ClassSet, r: &crate::Render) -> Vec<GtBox> {
    let (w, h) = (synth.intrinsics.width, synth.intrinsics.height);
    let mut ext: Vec<Option<[u32; 4]>> = vec![None; synth.objects.len()];
    let mut count = vec![0u32; synth.objects.len()];
    for j in 0..h {
        for i in 0..w {
            let inst = r.instance[(j * w + i) as usize];
            if inst == 0 {
                continue;
            }
            let k = (inst - 1) as usize;
            count[k] += 1;
            let e = ext[k].get_or_insert([i, j, i, j]);
            *e = [e[0].min(i), e[1].min(j), e[2].max(i), e[3].max(j)];
        }
    }
    synth
        .objects
        .iter()
        .enumerate()
        .filter_map(|(k, o)| {
            let e = ext[k]?;
            if count[k] < MIN_VISIBLE_PIXELS {
                return None;
            }
            Some(GtBox {
                instance: k as u32,
                class: classes.id_of(synth.library[o.kind?].name)?,
                bbox: countertop_core::Box2::from_pixel_range(e[0], e[1], e[2], e[3]),
                visible_fraction: Some(count[k] as f32 / r.unoccluded_pixels[k].max(1) as f32),
            })
        })
        .collect()
}

/// The scene's objects with their 3D segments (surface points every 5 mm).
pub fn gt_objects(synth: &SynthScene, classes: &ClassSet) -> Vec<GtObject> {
    synth
        .objects
        .iter()
        .enumerate()
        .filter_map(|(k, o)| {
            Some(GtObject {
                instance: k as u32,
                class: classes.id_of(synth.library[o.kind?].name)?,
                segment_in_world_m: surface_points(o, 0.005),
            })
        })
        .collect()
}

/// Render every frame in order, handing each render and its ground-truth boxes to `sink`.
pub fn render_frames<E>(
    synth: &SynthScene,
    sink: impl FnMut(usize, crate::Render, Vec<GtBox>) -> Result<(), E>,
) -> Result<(), E> {
    render_frames_with_classes(synth, &class_set(&synth.library), sink)
}

/// [`render_frames`] with the class set given.
pub fn render_frames_with_classes<E>(
    synth: &SynthScene,
    classes: &ClassSet,
    mut sink: impl FnMut(usize, crate::Render, Vec<GtBox>) -> Result<(), E>,
) -> Result<(), E> {
    let frames: Vec<usize> = (0..synth.poses.len()).collect();
    for batch in frames.chunks(FRAMES_IN_FLIGHT) {
        for (&f, r) in batch.iter().zip(render_batch(synth, batch)) {
            let boxes = frame_boxes(synth, classes, &r);
            sink(f, r, boxes)?;
        }
    }
    Ok(())
}

/// Frames rendered at once by [`render_frames`]: with two in flight, one frame's sequential
/// parts (the setup of its rays, the depth sensor's splatting, the per-object counts) run
/// beside the other's parallel ones, so both cores stay busy.
pub const FRAMES_IN_FLIGHT: usize = 2;

/// Frames `frames` of `synth` rendered side by side, in their order (each is the same as
/// rendered alone: nothing in a render depends on the threads).
pub fn render_batch(synth: &SynthScene, frames: &[usize]) -> Vec<crate::Render> {
    use rayon::prelude::*;
    frames.par_iter().map(|&f| render_frame(synth, &synth.intrinsics, &synth.poses[f], f)).collect()
}

/// The frame name of frame `f` (GMU Kitchens' colour file stem, 1-based, not padded).
pub fn frame_name(f: usize) -> String {
    format!("rgb_{}", f + 1)
}

/// Render every frame and build the scene model with its ground truth: 3D segments, and per
/// frame the box of each object's visible pixels and its visible fraction.
pub fn to_scene(synth: &SynthScene) -> Scene {
    to_scene_with_classes(synth, class_set(&synth.library))
}

/// [`to_scene`] with the class set given (the easy scenes have their own five categories).
pub fn to_scene_with_classes(synth: &SynthScene, classes: ClassSet) -> Scene {
    // The frames stay in memory, so nothing can fail.
    let Ok(scene) = to_scene_via::<std::convert::Infallible>(synth, classes, |_, r| {
        Ok(FrameSource::InMemory(Arc::new(FrameImages { color: r.color, depth: r.depth })))
    });
    scene
}

/// The files [`to_scene_in`] writes frame `k` to, in its folder: the colour as PNG and the
/// depth as safetensors of float32 metres, exactly as rendered.
pub fn frame_files(k: usize) -> (String, String) {
    (format!("{k:05}_color.png"), format!("{k:05}_depth.safetensors"))
}

/// [`to_scene_with_classes`] with each frame written to `dir` as it is rendered
/// ([`frame_files`]) and dropped from memory: the scene's frames are those files, and a scene
/// of any length holds one frame at a time.
pub fn to_scene_in(synth: &SynthScene, classes: ClassSet, dir: &std::path::Path) -> Result<Scene, CoreError> {
    std::fs::create_dir_all(dir).map_err(|e| CoreError::Invalid(format!("{}: cannot create: {e}", dir.display())))?;
    to_scene_via(synth, classes, |k, r| {
        let (c, d) = frame_files(k);
        let (color_path, depth_path) = (dir.join(c), dir.join(d));
        r.color.write(&color_path)?;
        r.depth.write_safetensors(&depth_path)?;
        Ok(FrameSource::Files { color_path, depth_path, depth_units_per_m: 1.0, depth_encoding: Default::default() })
    })
}

/// The frames rendered in batches of [`FRAMES_IN_FLIGHT`], each batch kept (`keep`: written
/// out, or held in memory) while the next one renders, the frames of a batch side by side.
fn to_scene_via<E: Send>(
    synth: &SynthScene,
    classes: ClassSet,
    keep: impl Fn(usize, crate::Render) -> Result<FrameSource, E> + Sync,
) -> Result<Scene, E> {
    use rayon::prelude::*;
    let mut frames = Vec::with_capacity(synth.poses.len());
    let mut boxes_per_frame = Vec::with_capacity(synth.poses.len());
    let mut measured = MeasuredObjects::new(synth);
    let keep_all = |batch: Vec<(usize, crate::Render)>| -> Result<Vec<(usize, FrameSource)>, E> {
        batch.into_par_iter().map(|(f, r)| Ok((f, keep(f, r)?))).collect()
    };
    let mut push = |kept: Vec<(usize, FrameSource)>| {
        for (f, source) in kept {
            frames.push(Frame {
                name: frame_name(f),
                intrinsics: synth.intrinsics.clone(),
                world_from_camera: Some(synth.poses[f]),
                source,
            });
        }
    };
    let all: Vec<usize> = (0..synth.poses.len()).collect();
    let mut pending: Vec<(usize, crate::Render)> = Vec::new();
    for batch in all.chunks(FRAMES_IN_FLIGHT) {
        let (kept, renders) = rayon::join(|| keep_all(std::mem::take(&mut pending)), || render_batch(synth, batch));
        push(kept?);
        for (&f, r) in batch.iter().zip(renders) {
            boxes_per_frame.push(frame_boxes(synth, &classes, &r));
            measured.add(&r);
            pending.push((f, r));
        }
    }
    push(keep_all(pending)?);
    let mut objects = gt_objects(synth, &classes);
    measured.keep_annotated(&mut boxes_per_frame, &mut objects);
    Ok(Scene {
        name: synth.name.clone(),
        frames,
        classes: classes.clone(),
        ground_truth: Some(GroundTruth { objects, boxes_per_frame }),
        sparse: None,
        source_dir: None,
        poses_metric: true,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::depth_sigma_m;

    #[test]
    fn a_scene_written_frame_by_frame_equals_the_one_in_memory() {
        let mut s = generate(Preset::Tiny, 1).remove(0);
        s.poses.truncate(4);
        let classes = class_set(&s.library);
        let in_memory = to_scene_with_classes(&s, classes.clone());
        let dir = tempfile::tempdir().unwrap();
        let on_disk = to_scene_in(&s, classes, dir.path()).unwrap();
        assert_eq!(on_disk.frames.len(), 4);
        for (a, b) in in_memory.frames.iter().zip(&on_disk.frames) {
            assert!(matches!(b.source, FrameSource::Files { .. }), "{:?}", b.source);
            let (a, b) = (a.load().unwrap(), b.load().unwrap());
            assert_eq!(a.color, b.color);
            assert_eq!(a.depth, b.depth);
        }
        let (ga, gb) = (in_memory.ground_truth.unwrap(), on_disk.ground_truth.unwrap());
        assert_eq!(ga.boxes_per_frame, gb.boxes_per_frame);
        assert_eq!(ga.objects.len(), gb.objects.len());
        assert!(dir.path().join(frame_files(3).0).is_file() && dir.path().join(frame_files(3).1).is_file());
    }

    #[test]
    fn same_seed_same_scene_and_other_seed_differs() {
        let a = generate(Preset::Tiny, 3);
        let b = generate(Preset::Tiny, 3);
        let c = generate(Preset::Tiny, 4);
        assert_eq!(a[0].objects, b[0].objects);
        assert_ne!(a[0].objects, c[0].objects);
        let ra = render_frame(&a[0], &a[0].intrinsics, &a[0].poses[2], 2);
        let rb = render_frame(&b[0], &b[0].intrinsics, &b[0].poses[2], 2);
        assert_eq!(ra.color, rb.color);
        assert_eq!(ra.depth, rb.depth);
    }

    #[test]
    fn an_object_the_depth_camera_never_sees_is_not_annotated() {
        // A wall 2 m ahead and two products on a shelf: one in the middle of the view, one at
        // the left edge of the colour image, outside the depth camera's narrower view.
        let lib = library();
        let kind = lib.iter().position(|k| k.evaluated && !k.transparent).unwrap();
        let product = |x: f32| Placed {
            shape: lib[kind].shape,
            base_m: [x, 1.5, 0.8],
            yaw: 0.0,
            base: lib[kind].base,
            band: lib[kind].band,
            bands: lib[kind].bands,
            checker_m: 0.0,
            transparent: false,
            kind: Some(kind),
        };
        let intrinsics = KINECT_V2_COLOR_1080P.scaled_to(320, 180);
        // At 1.5 m the colour view reaches x = -1.35 m at the left, the depth view -1.0 m.
        let synth = SynthScene {
            name: "edge".into(),
            seed: 1,
            room: vec![room_box([-5.0, 2.0, -2.0], [5.0, 2.1, 4.0], [180, 180, 180], 0.0)],
            objects: vec![product(0.0), product(-1.2)],
            library: lib.clone(),
            intrinsics,
            poses: vec![Pose::look_at([0.0, 0.0, 0.9], [0.0, 2.0, 0.9], [0.0, 0.0, 1.0]); 2],
            depth_sensor: Some(crate::render::DepthSensor::kinect_v2()),
            colour_camera: None,
        };
        let r = render_frame(&synth, &synth.intrinsics, &synth.poses[0], 0);
        assert!(r.measured_pixels[0] > 50 && r.measured_pixels[1] == 0, "{:?}", r.measured_pixels);
        let classes = class_set(&synth.library);
        assert_eq!(frame_boxes(&synth, &classes, &r).len(), 2, "both are in the colour image");
        let scene = to_scene(&synth);
        let gt = scene.ground_truth.unwrap();
        for boxes in &gt.boxes_per_frame {
            assert_eq!(boxes.iter().map(|b| b.instance).collect::<Vec<_>>(), vec![0]);
        }
        assert_eq!(gt.objects.iter().map(|o| o.instance).collect::<Vec<_>>(), vec![0]);
    }

    #[test]
    fn objects_count_and_surfaces() {
        for seed in 0..30 {
            let s = &generate(Preset::Tiny, seed)[0];
            assert!((10..=16).contains(&s.objects.len()), "seed {seed}: {} objects", s.objects.len());
            let heights: std::collections::BTreeSet<i32> =
                s.objects.iter().map(|o| (o.base_m[2] * 100.0).round() as i32).collect();
            assert!(heights.len() >= 3, "seed {seed}: objects on {heights:?}");
        }
    }

    #[test]
    fn depth_of_the_floor_matches_the_plane_within_noise() {
        // A camera 1.5 m above the floor looking straight down: every valid pixel is the
        // floor (z = 0 plane) unless something is in the way.
        let mut s = generate(Preset::Tiny, 1).remove(0);
        s.objects.clear();
        s.room.truncate(1);
        let k = Intrinsics::pinhole(64, 48, 50.0, 50.0, 31.5, 23.5);
        let pose = Pose::look_at([0.0, 0.0, 1.5], [0.0, 0.001, 0.0], [0.0, 1.0, 0.0]);
        let r = render_frame(&s, &k, &pose, 0);
        let mut n = 0;
        for j in 0..48 {
            for i in 0..64 {
                let Some(d) = r.depth.get(i, j) else { continue };
                let p = pose.transform_point(k.backproject_pixel(i, j, d as f64));
                let ray_z = pose.transform_point(k.backproject_pixel(i, j, 1.0))[2] - 1.5;
                // Height error tolerance: 5 sigma of the axial noise, scaled along the ray.
                let tol = 5.0 * depth_sigma_m(d) as f64 * ray_z.abs() + 1e-4;
                assert!(p[2].abs() < tol, "pixel ({i},{j}): z = {} tol {tol}", p[2]);
                n += 1;
            }
        }
        assert!(n > 64 * 48 * 9 / 10);
    }

    #[test]
    fn transparent_bottle_has_no_depth_and_boxes_match_projected_geometry() {
        let synth = &generate(Preset::Tiny, 5)[0];
        let scene = to_scene(synth);
        let gt = scene.ground_truth.as_ref().unwrap();
        let mut checked = 0;
        for (f, frame) in scene.frames.iter().enumerate() {
            let r = render_frame(synth, &synth.intrinsics, &synth.poses[f], f);
            // The sensor never measures the glass: seen from the colour camera itself, glass
            // has no depth. Registered from the depth camera 52 mm aside, a colour pixel near
            // the bottle's edge may get the depth of what that camera sees there instead.
            let mut ideal_scene = synth.clone();
            ideal_scene.depth_sensor = None;
            let ideal = render_frame(&ideal_scene, &synth.intrinsics, &synth.poses[f], f);
            let (mut glass, mut behind) = (0, 0);
            for (idx, &inst) in r.instance.iter().enumerate() {
                if inst > 0 && synth.objects[(inst - 1) as usize].transparent {
                    glass += 1;
                    assert_eq!(ideal.depth.depth_m[idx], 0.0, "glass pixel {idx} has depth");
                    if r.depth.depth_m[idx] > 0.0 {
                        behind += 1;
                    }
                }
            }
            assert!(behind * 4 <= glass, "frame {f}: {behind} of {glass} glass pixels have depth");
            // A fully visible object's box equals the box of its projected surface points.
            for b in &gt.boxes_per_frame[f] {
                // Boxes cut by the image border are left out: a sliver a few pixels wide at
                // the border has rows that no pixel centre covers.
                let (w, h) = (frame.intrinsics.width as f32, frame.intrinsics.height as f32);
                let bb = b.bbox;
                if b.visible_fraction.unwrap() < 0.999
                    || bb.min_x <= 0.0
                    || bb.min_y <= 0.0
                    || bb.max_x >= w
                    || bb.max_y >= h
                {
                    continue;
                }
                let o = &synth.objects[b.instance as usize];
                let camera_from_world = frame.world_from_camera.unwrap().inverse();
                let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
                for p in surface_points(o, 0.002) {
                    let q = camera_from_world.transform_point(p.map(f64::from));
                    let uv = frame.intrinsics.project(q).unwrap();
                    // The box is of the pixels inside the image: so is the extent.
                    if !frame.intrinsics.contains(uv) {
                        continue;
                    }
                    for k in 0..2 {
                        lo[k] = lo[k].min(uv[k]);
                        hi[k] = hi[k].max(uv[k]);
                    }
                }
                // Pixel boxes are quantised: within 1.5 px of the continuous extent.
                let bb = b.bbox;
                for (a, e) in [(bb.min_x, lo[0]), (bb.min_y, lo[1]), (bb.max_x, hi[0]), (bb.max_y, hi[1])] {
                    assert!((a as f64 - e).abs() <= 1.5, "frame {f} object {}: {bb:?} vs {lo:?} {hi:?}", b.instance);
                }
                checked += 1;
            }
        }
        assert!(checked > 5, "only {checked} fully visible boxes checked");
    }
}
