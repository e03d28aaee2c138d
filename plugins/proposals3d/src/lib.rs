//! 3D proposal generators, the paper's section 4.
//!
//! * `multi_view`: planes are found in the fused cloud; for each removal level and radius the
//!   rest is clustered; each cluster's cuboid is a 3D proposal; its points are projected into
//!   every frame with a depth test, and their extent is the frame's 2D proposal.
//! * `single_view`: the same on each frame's own cloud (camera frame), for every frame.

use countertop_core::{Frame, PointCloud, Pose, Proposal2d};
use countertop_pipeline::fusion::{FusionParams, frame_cloud};
use countertop_pipeline::projection::visible_box;
use countertop_pipeline::proposals::{ClusterProposalParams, GroupingParams, cluster_proposals, objectness};
use countertop_traits::{
    ConfigError, Context, LogItem, PluginError, ProposalGenerator, ProposalInput, ProposalSet, ProposalUses, Registry,
    check, factory,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Parameters shared by both generators.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Proposals3dParams {
    /// Fractions of the largest planes to remove, one cloud per entry (each in `(0, 1]`).
    #[serde(default = "d_fractions")]
    pub removal_fractions: Vec<f64>,
    /// Clusterer radii in metres (each > 0). The paper's 0.3 to 1.0 has no unit; see the
    /// README for how metres were chosen.
    #[serde(default = "d_radii")]
    pub radii_m: Vec<f64>,
    /// Clusters with fewer points are not proposals (>= 1).
    #[serde(default = "d_min_points")]
    pub min_cluster_points: u64,
    /// Clusters with more points are not proposals (walls, floor remnants).
    #[serde(default = "d_max_points")]
    pub max_cluster_points: u64,
    /// Cuboids with an edge longer than this are not proposals (metres, > 0).
    #[serde(default = "d_extent")]
    pub max_extent_m: f64,
    /// A cluster's cuboid holds at least this fraction of its points (`(0, 1]`; the paper's 0.9).
    #[serde(default = "d_cuboid_fraction")]
    pub cuboid_min_fraction: f64,
    /// Near-duplicates (3D IoU above this with an earlier proposal) are dropped (`[0, 1]`).
    #[serde(default = "d_dup")]
    pub duplicate_iou: f64,
    /// At most this many 2D proposals per frame (>= 1); larger clusters first.
    #[serde(default = "d_budget")]
    pub max_per_frame: u64,
    /// A point farther than the frame's measured depth by more than this is occluded (metres).
    #[serde(default = "d_tol")]
    pub depth_tolerance_m: f64,
    /// A proposal needs this many visible points to give a box in a frame (>= 1).
    #[serde(default = "d_min_visible")]
    pub min_visible_points: u64,
    /// Linking distances (metres) at which every removal level's connected components are
    /// proposals too (beyond the paper; empty = the paper's pipeline): objects that stand
    /// apart once the planes are gone are found whole, whatever mean shift's bandwidth.
    #[serde(default)]
    pub component_links_m: Vec<f64>,
    /// Hierarchical grouping of adjacent clusters (beyond the paper): every group of
    /// neighbouring clusters of one clustering, joined most-similar first, is a proposal too.
    #[serde(default)]
    pub grouping: bool,
    /// Grouping: clusters with points closer than this are neighbours (metres, > 0).
    #[serde(default = "d_adjacency")]
    pub grouping_adjacency_m: f64,
    /// Grouping: weight of colour similarity against size and fill (>= 0).
    #[serde(default = "d_colour_weight")]
    pub grouping_colour_weight: f64,
    /// How 2D proposals are ranked when the budget cuts: `points` (larger clusters first) or
    /// `objectness` (point count discounted for nearly flat clusters, see
    /// `ranking_thickness_m`).
    #[serde(default)]
    pub ranking: Ranking,
    /// `objectness` ranking: clusters thinner than this (smallest principal standard
    /// deviation, metres) are discounted in proportion.
    #[serde(default = "d_thickness")]
    pub ranking_thickness_m: f64,
    /// Single-view only: voxel size of each frame's own cloud (metres).
    #[serde(default = "d_voxel")]
    pub frame_voxel_size_m: f64,
    /// Single-view only: depths beyond this are ignored (metres).
    #[serde(default = "d_max_depth")]
    pub max_depth_m: f64,
}

fn d_fractions() -> Vec<f64> {
    vec![0.5, 0.33, 0.25, 0.15, 0.1]
}
fn d_radii() -> Vec<f64> {
    vec![0.02, 0.04]
}
fn d_min_points() -> u64 {
    30
}
fn d_max_points() -> u64 {
    200_000
}
fn d_extent() -> f64 {
    0.6
}
fn d_cuboid_fraction() -> f64 {
    0.9
}
fn d_dup() -> f64 {
    0.9
}
fn d_budget() -> u64 {
    3000
}
fn d_tol() -> f64 {
    0.03
}
fn d_min_visible() -> u64 {
    10
}
/// How 2D proposals are ranked under the budget.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Ranking {
    /// Larger clusters first.
    #[default]
    Points,
    /// Point count discounted for nearly flat clusters.
    Objectness,
}

fn d_thickness() -> f64 {
    0.01
}
fn d_adjacency() -> f64 {
    0.015
}
fn d_colour_weight() -> f64 {
    1.0
}
fn d_voxel() -> f64 {
    0.01
}
fn d_max_depth() -> f64 {
    4.0
}

impl Proposals3dParams {
    fn validate(&self, s: &str) -> Result<(), ConfigError> {
        check::non_empty(&format!("{s}.removal_fractions"), &self.removal_fractions)?;
        for (i, f) in self.removal_fractions.iter().enumerate() {
            check::in_range(&format!("{s}.removal_fractions[{i}]"), *f, 1e-6, 1.0)?;
        }
        check::non_empty(&format!("{s}.radii_m"), &self.radii_m)?;
        for (i, r) in self.radii_m.iter().enumerate() {
            check::length_m(&format!("{s}.radii_m[{i}]"), *r, 1e-3, 10.0)?;
        }
        check::count(&format!("{s}.min_cluster_points"), self.min_cluster_points, 1, 1_000_000_000)?;
        check::count(&format!("{s}.max_cluster_points"), self.max_cluster_points, self.min_cluster_points, u64::MAX)?;
        check::length_m(&format!("{s}.max_extent_m"), self.max_extent_m, 1e-3, 100.0)?;
        check::in_range(&format!("{s}.cuboid_min_fraction"), self.cuboid_min_fraction, 1e-6, 1.0)?;
        check::in_range(&format!("{s}.duplicate_iou"), self.duplicate_iou, 0.0, 1.0)?;
        check::count(&format!("{s}.max_per_frame"), self.max_per_frame, 1, 1_000_000)?;
        check::length_m(&format!("{s}.depth_tolerance_m"), self.depth_tolerance_m, 1e-4, 10.0)?;
        check::count(&format!("{s}.min_visible_points"), self.min_visible_points, 1, 1_000_000_000)?;
        for (i, r) in self.component_links_m.iter().enumerate() {
            check::length_m(&format!("{s}.component_links_m[{i}]"), *r, 1e-4, 10.0)?;
        }
        check::length_m(&format!("{s}.grouping_adjacency_m"), self.grouping_adjacency_m, 1e-4, 10.0)?;
        check::in_range(&format!("{s}.grouping_colour_weight"), self.grouping_colour_weight, 0.0, 100.0)?;
        check::length_m(&format!("{s}.ranking_thickness_m"), self.ranking_thickness_m, 1e-4, 10.0)?;
        check::length_m(&format!("{s}.frame_voxel_size_m"), self.frame_voxel_size_m, 1e-4, 1.0)?;
        check::length_m(&format!("{s}.max_depth_m"), self.max_depth_m, 0.01, 100.0)
    }

    fn cluster_params(&self) -> ClusterProposalParams {
        ClusterProposalParams {
            removal_fractions: self.removal_fractions.iter().map(|&f| f as f32).collect(),
            radii_m: self.radii_m.iter().map(|&r| r as f32).collect(),
            min_cluster_points: self.min_cluster_points as usize,
            max_cluster_points: self.max_cluster_points as usize,
            max_extent_m: self.max_extent_m as f32,
            cuboid_min_fraction: self.cuboid_min_fraction as f32,
            duplicate_iou: self.duplicate_iou as f32,
            component_links_m: self.component_links_m.iter().map(|&r| r as f32).collect(),
            grouping: self.grouping.then_some(GroupingParams {
                adjacency_m: self.grouping_adjacency_m as f32,
                max_extent_m: self.max_extent_m as f32,
                colour_weight: self.grouping_colour_weight as f32,
            }),
        }
    }
}

/// `kind = "multi_view"`.
#[derive(Debug, Clone)]
pub struct MultiView {
    params: Proposals3dParams,
}

/// `kind = "single_view"`.
#[derive(Debug, Clone)]
pub struct SingleView {
    params: Proposals3dParams,
}

/// Each proposal's ranking score (computed once per scene, not per frame).
fn ranking_scores(
    cloud: &PointCloud,
    proposals: &[countertop_core::Proposal3d],
    params: &Proposals3dParams,
) -> Vec<f32> {
    proposals
        .par_iter()
        .map(|p| match params.ranking {
            Ranking::Points => p.point_indices.len() as f32,
            Ranking::Objectness => objectness(
                p.point_indices.iter().map(|&i| cloud.positions_m[i as usize]),
                params.ranking_thickness_m as f32,
            ),
        })
        .collect()
}

fn project_into(
    frame: &Frame,
    cloud: &PointCloud,
    proposals: &[countertop_core::Proposal3d],
    scores: &[f32],
    world_from_camera: &Pose,
    params: &Proposals3dParams,
) -> Result<Vec<Proposal2d>, PluginError> {
    let images = frame.load()?;
    let camera_from_world = world_from_camera.inverse();
    let mut out: Vec<Proposal2d> = proposals
        .iter()
        .enumerate()
        .filter_map(|(k, p)| {
            let b = visible_box(
                p.point_indices.iter().map(|&i| cloud.positions_m[i as usize]),
                &camera_from_world,
                &frame.intrinsics,
                &images.depth,
                params.depth_tolerance_m as f32,
                params.min_visible_points as usize,
            )?;
            Some(Proposal2d { bbox: b, score: scores[k], proposal3d: Some(k as u32) })
        })
        .collect();
    out.sort_by(|a, b| b.score.total_cmp(&a.score));
    out.truncate(params.max_per_frame as usize);
    Ok(out)
}

impl ProposalGenerator for MultiView {
    fn name(&self) -> &str {
        "multi_view"
    }

    fn propose(&self, input: &ProposalInput<'_>, ctx: &Context) -> Result<ProposalSet, PluginError> {
        let cloud = input.fused_in_world.ok_or_else(|| {
            PluginError::bad_input(self.name(), "needs the fused cloud of the scene (the fusion stage did not run)")
        })?;
        let planes = input.plane_detector.detect(cloud, ctx)?;
        let proposals3d = cluster_proposals(cloud, &planes, input.clusterer, &self.params.cluster_params(), ctx)?;
        if ctx.recording() {
            let cuboids: Vec<_> = proposals3d.iter().map(|p| p.cuboid).collect();
            ctx.log(LogItem::Cuboids { cuboids: &cuboids })?;
        }
        let scores = ranking_scores(cloud, &proposals3d, &self.params);
        let per_frame = input
            .scene
            .frames
            .par_iter()
            .map(|f| match &f.world_from_camera {
                Some(pose) => project_into(f, cloud, &proposals3d, &scores, pose, &self.params),
                None => Ok(Vec::new()),
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(ProposalSet { proposals3d, per_frame, planes })
    }
}

impl SingleView {
    /// Proposals for one frame from its own cloud (the `propose` subcommand uses this).
    pub fn propose_frame(
        &self,
        frame: &Frame,
        input: &ProposalInput<'_>,
        ctx: &Context,
    ) -> Result<Vec<Proposal2d>, PluginError> {
        let fp = FusionParams {
            voxel_size_m: self.params.frame_voxel_size_m as f32,
            max_depth_m: self.params.max_depth_m as f32,
            pixel_stride: 1,
        };
        let cloud = frame_cloud(frame, &fp)?;
        let planes = input.plane_detector.detect(&cloud, ctx)?;
        let props = cluster_proposals(&cloud, &planes, input.clusterer, &self.params.cluster_params(), ctx)?;
        let scores = ranking_scores(&cloud, &props, &self.params);
        let mut boxes = project_into(frame, &cloud, &props, &scores, &Pose::identity(), &self.params)?;
        // A frame's own 3D proposals are not kept (the set's `proposals3d` is the scene's), so
        // its boxes point at none.
        boxes.iter_mut().for_each(|b| b.proposal3d = None);
        Ok(boxes)
    }
}

impl ProposalGenerator for SingleView {
    fn name(&self) -> &str {
        "single_view"
    }

    fn uses(&self) -> ProposalUses {
        ProposalUses { fused_cloud: false, ..ProposalUses::ALL }
    }

    fn propose(&self, input: &ProposalInput<'_>, ctx: &Context) -> Result<ProposalSet, PluginError> {
        // One frame's planes and clusters are not recorded (a scene has hundreds of frames).
        let ctx = ctx.unrecorded();
        let per_frame =
            input.scene.frames.par_iter().map(|f| self.propose_frame(f, input, &ctx)).collect::<Result<Vec<_>, _>>()?;
        Ok(ProposalSet { proposals3d: Vec::new(), per_frame, planes: Vec::new() })
    }
}

/// Register `multi_view` and `single_view`.
pub fn register(registry: &mut Registry) {
    registry.proposal_generators.register(
        "multi_view",
        factory(|s, p: Proposals3dParams| {
            p.validate(s)?;
            Ok(Box::new(MultiView { params: p }) as Box<dyn ProposalGenerator>)
        }),
    );
    registry.proposal_generators.register(
        "single_view",
        factory(|s, p: Proposals3dParams| {
            p.validate(s)?;
            Ok(Box::new(SingleView { params: p }) as Box<dyn ProposalGenerator>)
        }),
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    fn registry() -> Registry {
        let mut r = Registry::default();
        register(&mut r);
        countertop_plugin_ransac::register(&mut r);
        countertop_plugin_euclidean::register(&mut r);
        r
    }

    #[test]
    fn both_generators_pass_the_proposal_generator_conformance_suite() {
        let r = registry();
        let invalid = [
            ("removal_fractions = []", "removal_fractions"),
            ("radii_m = [0.0]", "radii_m[0]"),
            ("max_per_frame = 0", "max_per_frame"),
            ("cuboid_min_fraction = 1.5", "cuboid_min_fraction"),
        ];
        for kind in ["multi_view", "single_view"] {
            countertop_traits::conformance::proposal_generator(
                &r,
                kind,
                "radii_m = [0.05]\nmin_cluster_points = 5\nmax_per_frame = 40\nmin_visible_points = 3",
                40,
                "ransac",
                "euclidean",
                &invalid,
            );
        }
    }

    #[test]
    fn single_view_does_not_read_the_fused_cloud() {
        let r = registry();
        let table = |k: &str| toml::Value::Table(toml::from_str(&format!("kind = \"{k}\"")).unwrap_or_default());
        let mv = r.proposal_generators.build("proposals", &table("multi_view")).map(|b| b.plugin.uses());
        let sv = r.proposal_generators.build("proposals", &table("single_view")).map(|b| b.plugin.uses());
        assert_eq!(mv.ok(), Some(ProposalUses::ALL));
        assert!(sv.is_ok_and(|u| !u.fused_cloud && u.plane_detector && u.clusterer));
    }
}
