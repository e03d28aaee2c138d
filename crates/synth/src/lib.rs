//! # countertop-synth: the built-in kitchen benchmark
//!
//! Generates kitchen scenes whose ground truth we control: product-like objects (the 11
//! evaluated BigBird products with their real sizes, plus clutter) on a counter and a shelf
//! against a wall, seen by a hand-held camera, rendered by exact ray casting into colour,
//! depth and instance ids. The kitchens' depth comes from a Kinect v2-like depth camera beside
//! the colour camera, registered to the colour image, with a time-of-flight noise model
//! ([`render::DepthSensor`]); each capture's colour camera has its own image formation
//! ([`camera_model::ColourCamera`]).
//!
//! Geometry is a handful of analytic primitives (axis-aligned boxes and upright cylinders),
//! so every depth and every box has a closed-form check.
//!
//! Determinism: everything derives from the seed; pixel noise is a hash of
//! `(seed, frame, pixel)`, so the output does not depend on how many threads render.

pub mod camera_model;
pub mod library;
pub mod render;
pub mod scene;
pub mod turntable;
pub mod washington;
pub mod washington_objects;
pub mod write;

pub use camera_model::ColourCamera;
pub use library::{ObjectKind, Shape};
pub use render::{DepthSensor, Render, render_frame};
pub use scene::{Preset, SynthScene, generate, to_scene};
