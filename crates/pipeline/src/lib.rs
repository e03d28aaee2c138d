//! # countertop-pipeline: the stages every method shares
//!
//! * [`fusion`]: depth maps into one voxel-averaged cloud in the world frame (and per-frame
//!   clouds for single-view methods), streamed frame by frame.
//! * [`proposals`]: plane removal levels, clustering at several radii, cuboids, duplicates.
//! * [`projection`]: a 3D proposal into a frame's 2D box, with a depth test against the frame
//!   so occluded points do not widen the box.
//! * [`eval`]: recall of ground-truth boxes by proposals, per class and against IoU.

pub mod annotate;
pub mod eval;
pub mod fusion;
pub mod projection;
pub mod proposals;
pub mod scale;
