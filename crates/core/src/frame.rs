//! Frames, scenes and their ground truth.

use crate::{Box2, ClassId, ClassSet, CoreError, DepthEncoding, DepthImage, Intrinsics, Pose, Rgb8Image};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::Arc;

/// The pixels of one RGB-D frame: colour and depth registered to it (same size).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrameImages {
    /// Colour.
    pub color: Rgb8Image,
    /// Depth in metres, registered to the colour image.
    pub depth: DepthImage,
}

/// Where a frame's pixels come from. Files are read only when asked for, so a scene of a
/// thousand full-HD frames costs little memory until a stage streams through it.
#[derive(Debug, Clone)]
pub enum FrameSource {
    /// Already in memory (generated scenes, tests).
    InMemory(Arc<FrameImages>),
    /// On disk.
    Files {
        /// Colour image (PNG or JPEG).
        color_path: PathBuf,
        /// Depth: a 16-bit PNG, or a `.safetensors` file of `float32` (see [`DepthImage::read`]).
        depth_path: PathBuf,
        /// Depth units per metre (1000 for millimetres).
        depth_units_per_m: f32,
        /// How the 16-bit depth image stores its values (plain for every dataset but the
        /// APC's Shelf & Tote).
        depth_encoding: DepthEncoding,
    },
}

/// One RGB-D frame of a scene.
#[derive(Debug, Clone)]
pub struct Frame {
    /// The dataset's name for the frame (the colour file's stem, e.g. `rgb_12`).
    pub name: String,
    /// Intrinsics of the colour camera (depth is registered to it).
    pub intrinsics: Intrinsics,
    /// The pose, where a pose source has given one.
    pub world_from_camera: Option<Pose>,
    /// Its pixels.
    pub source: FrameSource,
}

impl Frame {
    /// Load (or share) the frame's pixels, checking that colour and depth agree in size with
    /// each other and with the intrinsics.
    pub fn load(&self) -> Result<Arc<FrameImages>, CoreError> {
        let images = match &self.source {
            FrameSource::InMemory(images) => images.clone(),
            // An organized PCD cloud holds both: read and decompressed once.
            FrameSource::Files { color_path, depth_path, .. }
                if color_path == depth_path && crate::images::is_pcd(color_path) =>
            {
                let cloud = crate::pcd::read(color_path)?;
                Arc::new(FrameImages { color: cloud.color_image()?, depth: cloud.depth_image()? })
            }
            FrameSource::Files { color_path, depth_path, depth_units_per_m, depth_encoding } => Arc::new(FrameImages {
                color: Rgb8Image::read(color_path)?,
                depth: DepthImage::read_encoded(depth_path, *depth_units_per_m, *depth_encoding)?,
            }),
        };
        let (c, d, k) = (&images.color, &images.depth, &self.intrinsics);
        if (c.width, c.height) != (d.width, d.height) || (c.width, c.height) != (k.width, k.height) {
            return Err(CoreError::Invalid(format!(
                "frame {}: colour {}x{}, depth {}x{} and intrinsics {}x{} must agree",
                self.name, c.width, c.height, d.width, d.height, k.width, k.height
            )));
        }
        Ok(images)
    }
}

/// One annotated object instance of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GtObject {
    /// Instance id, unique within the scene.
    pub instance: u32,
    /// Its class.
    pub class: ClassId,
    /// Its 3D segment: surface points in the world frame (metres).
    pub segment_in_world_m: Vec<[f32; 3]>,
}

/// A ground-truth box of one object in one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GtBox {
    /// Which object ([`GtObject::instance`]).
    pub instance: u32,
    /// Its class.
    pub class: ClassId,
    /// The box (see [`Box2`] for the pixel convention).
    pub bbox: Box2,
    /// Fraction of the object's projected surface that is visible, where known (`[0, 1]`).
    pub visible_fraction: Option<f32>,
}

/// A scene's annotation.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct GroundTruth {
    /// The annotated objects.
    pub objects: Vec<GtObject>,
    /// Per frame (same order as [`Scene::frames`]), the boxes of the objects seen in it.
    pub boxes_per_frame: Vec<Vec<GtBox>>,
}

impl GroundTruth {
    /// How many objects are annotated: the distinct instances among the 3D segments and the
    /// boxes (a dataset with boxes only, such as a folder's `boxes.toml`, has no segments).
    pub fn object_count(&self) -> usize {
        let mut ids: std::collections::BTreeSet<u32> = self.objects.iter().map(|o| o.instance).collect();
        ids.extend(self.boxes_per_frame.iter().flatten().map(|b| b.instance));
        ids.len()
    }
}

/// A sparse structure-from-motion model: points and which frames saw them where.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct SparseModel {
    /// Points in the pose source's world frame (its units: SfM scale is unknown).
    pub points: Vec<[f64; 3]>,
    /// Per frame (same order as [`Scene::frames`]): `(point index, pixel)` observations.
    pub observations: Vec<Vec<(u32, [f32; 2])>>,
}

/// A scene: frames of one hand-held video, its classes and (optionally) ground truth.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The scene's name (e.g. `gmu_scene_001`).
    pub name: String,
    /// Frames in capture order.
    pub frames: Vec<Frame>,
    /// The classes that annotations refer to.
    pub classes: ClassSet,
    /// Annotation, where the dataset has it.
    pub ground_truth: Option<GroundTruth>,
    /// A sparse model, where the pose source made one.
    pub sparse: Option<SparseModel>,
    /// The scene's folder on disk, for datasets read from files (pose sources find their
    /// models relative to it).
    pub source_dir: Option<PathBuf>,
    /// Whether the frames' `world_from_camera` translations are in metres; `false` for poses
    /// in structure-from-motion units (e.g. a GMU scene without a scale), which the `dataset`
    /// pose source then reports as not metric.
    pub poses_metric: bool,
}
