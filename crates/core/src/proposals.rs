//! Object proposals: 3D cuboids from clustering, and the 2D boxes they project to.

use crate::{Box2, Cuboid};
use serde::{Deserialize, Serialize};

/// The pipeline setting a 3D proposal came from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProposalOrigin {
    /// Fraction of the largest planes removed before clustering (`0.5` = the largest half).
    pub planes_removed_fraction: f32,
    /// The clusterer's radius (bandwidth), metres.
    pub radius_m: f32,
    /// How many clusters of that clustering it joins: 1 for a cluster as the clusterer made
    /// it, more for a group made by hierarchical grouping of adjacent clusters.
    #[serde(default = "one")]
    pub clusters: u32,
}

fn one() -> u32 {
    1
}

/// A 3D object proposal: a cuboid and the cloud points inside it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Proposal3d {
    /// The cuboid (world frame, metres).
    pub cuboid: Cuboid,
    /// Indices of the points of the cloud it was made from that lie inside the cuboid.
    pub point_indices: Vec<u32>,
    /// Where it came from.
    pub origin: ProposalOrigin,
}

/// A 2D proposal in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Proposal2d {
    /// The box (see [`Box2`] for the pixel convention).
    pub bbox: Box2,
    /// Objectness or classifier score; larger is more confident.
    pub score: f32,
    /// Index of the 3D proposal it is the projection of, if any.
    pub proposal3d: Option<u32>,
}
