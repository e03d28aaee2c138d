//! # countertop-core: the scene model every stage shares
//!
//! countertop turns hand-held RGB-D video into object proposals and detections. Every stage
//! (pose source, fusion, plane detector, clusterer, proposal generator, classifier) reads and
//! writes the types of this crate, so a component can be swapped without touching the others.
//!
//! Conventions, fixed once here and used everywhere:
//!
//! * **Units.** Lengths are metres (`_m` suffix where a name could be ambiguous), angles radians.
//! * **Camera frame.** x right, y down, z forward (OpenCV / COLMAP, "RDF").
//! * **World frame.** Whatever the pose source defines; the built-in benchmark uses z up.
//! * **Poses.** [`Pose`] is `world_from_camera`: it maps a point in the camera frame to the
//!   world frame, `point_in_world = world_from_camera * point_in_camera`.
//! * **Pixels.** See [`Box2`]: continuous image coordinates with `(0, 0)` at the top-left corner
//!   of the top-left pixel; pixel `(i, j)` covers `[i, i+1) x [j, j+1)`.
//! * **Depth.** Metres along the camera z axis; `0.0` (or any non-finite or negative value)
//!   means "no measurement".
//!
//! # Example
//!
//! ```
//! use countertop_core::{Box2, Cuboid, PointCloud};
//!
//! // A cloud in metres; `select` returns the chosen points (indices, not copies, go in).
//! let cloud = PointCloud::from_positions(vec![[0.0, 0.0, 1.0], [0.2, 0.0, 1.0], [0.0, 0.3, 1.5]]);
//! let near = cloud.select(&[0, 1]).unwrap();
//! assert_eq!(near.len(), 2);
//!
//! // Boxes are half-open pixel rectangles; IoU as the evaluation computes it.
//! let truth = Box2::new(10.0, 10.0, 50.0, 50.0);
//! let proposal = Box2::new(20.0, 10.0, 60.0, 50.0);
//! assert!((truth.iou(&proposal) - 0.6).abs() < 1e-6);
//!
//! // Cuboids from two opposite corners, in any order.
//! let a = Cuboid::new([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]);
//! let b = Cuboid::new([1.0, 1.0, 2.0], [0.0, 0.0, 1.0]);
//! assert_eq!(a.iou(&b), 0.0);
//! ```

#![warn(missing_docs)]

pub mod boxes;
pub mod camera;
pub mod classes;
pub mod cloud;
pub mod deps;
pub mod error;
pub mod frame;
pub mod images;
pub mod pcd;
pub mod proposals;
pub mod tensors;

pub use boxes::{Box2, Cuboid, nms_indices};
pub use camera::{Distortion, Intrinsics, Pose};
pub use classes::{BIGBIRD_OBJECTS, BIGBIRD_SHORT_NAMES, ClassId, ClassSet, ObjectClass};
pub use cloud::PointCloud;
pub use error::CoreError;
pub use frame::{Frame, FrameImages, FrameSource, GroundTruth, GtBox, GtObject, Scene, SparseModel};
pub use images::{DepthEncoding, DepthImage, Rgb8Image};
pub use proposals::{Proposal2d, Proposal3d, ProposalOrigin};
