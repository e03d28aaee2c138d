//! 3D proposal generators, the paper's section 4.
//!
//! * `multi_view`: planes are found in the fused cloud; for each removal level and radius the
//!   rest is clustered; each cluster's cuboid is a 3D proposal; its points are projected into
//!   every frame with a depth test, and their extent is the frame's 2D proposal.
//! * `single_view`: the same on each frame's own cloud (camera frame), for every frame.

use countertop_core::{Frame, FrameImages, PointCloud, Pose, Proposal2d};
use countertop_pipeline::fusion::{FusionParams, frame_cloud_indexed, images_cloud, thin};
use countertop_pipeline::projection::visible_box;
use countertop_pipeline::proposals::{
    ClusterProposalParams, DepthEdgeParams, GroupingParams, PixelView, cluster_proposals, cluster_proposals_in_view,
    objectness,
};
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
    /// Clusterer radii in metres (each > 0). The paper's 0.3 to 1.0 has no unit; the
    /// book's clusterer page (docs/src/guide/components/clusterers.md) says how metres were
    /// chosen.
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
    /// How 2D proposals are ranked when the budget cuts: `points` (larger clusters first; a
    /// group of clusters by its points per cluster) or
    /// `objectness` (point count discounted for nearly flat clusters, see
    /// `ranking_thickness_m`).
    #[serde(default)]
    pub ranking: Ranking,
    /// `objectness` ranking: clusters thinner than this (smallest principal standard
    /// deviation, metres) are discounted in proportion.
    #[serde(default = "d_thickness")]
    pub ranking_thickness_m: f64,
    /// Single-view only (beyond the paper): each removal level's depth-edge regions are
    /// proposals too: pixels left by plane removal, joined where neighbours differ in depth by
    /// less than `depth_edge_jump_m + depth_edge_jump_per_m2 * z²` (a depth sensor's noise
    /// grows with z²), so objects stand apart from what is behind or beside them in the image.
    #[serde(default)]
    pub depth_edges: bool,
    /// Depth edges: the jump allowed at any depth (metres, > 0).
    #[serde(default = "d_edge_jump")]
    pub depth_edge_jump_m: f64,
    /// Depth edges: the jump's growth with depth, metres per m² (>= 0; 0.006 is about two of a
    /// Kinect's disparity steps).
    #[serde(default = "d_edge_quadratic")]
    pub depth_edge_jump_per_m2: f64,
    /// Beyond the paper: a box that reaches the edge of the frame's depth (a depth camera's
    /// field of view is narrower than the colour camera's, so a band along the colour image's
    /// edges has no depth) is also proposed extended to the image's edge on that side: the
    /// object it is part of goes on where the sensor measured nothing.
    #[serde(default)]
    pub extend_to_depth_border: bool,
    /// Multi-view only: the proposals work on the fused cloud thinned to one point per voxel of
    /// this edge (metres; the centroid of its points), so that point counts (the cluster
    /// limits here, the clusterer's and the plane detector's minimum sizes) mean the same at
    /// any fusion density and the cost stops growing with it. A cloud fused at this voxel or
    /// coarser is used as it is. 0: the fused cloud as it is, however dense.
    #[serde(default = "d_working_voxel")]
    pub working_voxel_m: f64,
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
    /// Larger clusters first (a group of clusters by its points per cluster).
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
fn d_edge_jump() -> f64 {
    0.02
}
fn d_edge_quadratic() -> f64 {
    0.006
}
fn d_voxel() -> f64 {
    0.01
}
fn d_working_voxel() -> f64 {
    0.005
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
        check::length_m(&format!("{s}.depth_edge_jump_m"), self.depth_edge_jump_m, 1e-4, 10.0)?;
        check::in_range(&format!("{s}.depth_edge_jump_per_m2"), self.depth_edge_jump_per_m2, 0.0, 10.0)?;
        if self.working_voxel_m != 0.0 {
            check::length_m(&format!("{s}.working_voxel_m"), self.working_voxel_m, 1e-4, 1.0)?;
        }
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
            depth_edges: self.depth_edges.then_some(DepthEdgeParams {
                jump_m: self.depth_edge_jump_m as f32,
                jump_per_m2: self.depth_edge_jump_per_m2 as f32,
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
            // A group ranks as the mean of the clusters it joins: ranked by its own point
            // count, every group would come before its members and a budget would go to the
            // largest unions first.
            Ranking::Points => p.point_indices.len() as f32 / p.origin.clusters.max(1) as f32,
            Ranking::Objectness => objectness(
                p.point_indices.iter().map(|&i| cloud.positions_m[i as usize]),
                params.ranking_thickness_m as f32,
            ),
        })
        .collect()
}

/// Project `proposals` into `frame` (its loaded `images`), best scores first, at most the
/// budget.
fn project_into(
    frame: &Frame,
    images: &FrameImages,
    cloud: &PointCloud,
    proposals: &[countertop_core::Proposal3d],
    scores: &[f32],
    world_from_camera: &Pose,
    params: &Proposals3dParams,
) -> Vec<Proposal2d> {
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
    if let (true, Some(extent)) = (params.extend_to_depth_border, depth_extent(&images.depth)) {
        let size = (images.depth.width, images.depth.height);
        let extended: Vec<Proposal2d> =
            out.iter().filter_map(|p| extended_to_depth_border(p, extent, size, DEPTH_BORDER_PX)).collect();
        out.extend(extended);
    }
    // Stable: an extended box comes right after its own box of equal score.
    out.sort_by(|a, b| b.score.total_cmp(&a.score));
    out.truncate(params.max_per_frame as usize);
    out
}

/// A box within this many pixels of the depth's edge reaches it.
const DEPTH_BORDER_PX: f32 = 3.0;

/// The extent of a depth image's measured pixels: the first and one past the last column,
/// and row, that hold any valid depth. `None` without any.
pub fn depth_extent(depth: &countertop_core::DepthImage) -> Option<[u32; 4]> {
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
    for j in 0..depth.height {
        for i in 0..depth.width {
            if depth.get(i, j).is_some() {
                x0 = x0.min(i);
                y0 = y0.min(j);
                x1 = x1.max(i + 1);
                y1 = y1.max(j + 1);
            }
        }
    }
    (x1 > 0).then_some([x0, y0, x1, y1])
}

/// `p` extended to the edge of an image of `(width, height)` on every side where it reaches
/// the edge of the measured depth `extent` ([`depth_extent`]) within `tol` pixels and the
/// depth stops short of the image's edge; `None` when no side does.
pub fn extended_to_depth_border(
    p: &Proposal2d,
    extent: [u32; 4],
    (width, height): (u32, u32),
    tol: f32,
) -> Option<Proposal2d> {
    let [x0, y0, x1, y1] = extent.map(|v| v as f32);
    let (w, h) = (width as f32, height as f32);
    let mut b = p.bbox;
    let mut changed = false;
    if x0 > 0.0 && b.min_x <= x0 + tol {
        b.min_x = 0.0;
        changed = true;
    }
    if y0 > 0.0 && b.min_y <= y0 + tol {
        b.min_y = 0.0;
        changed = true;
    }
    if x1 < w && b.max_x >= x1 - tol {
        b.max_x = w;
        changed = true;
    }
    if y1 < h && b.max_y >= y1 - tol {
        b.max_y = h;
        changed = true;
    }
    changed.then_some(Proposal2d { bbox: b, ..*p })
}

impl ProposalGenerator for MultiView {
    fn name(&self) -> &str {
        "multi_view"
    }

    fn propose(&self, input: &ProposalInput<'_>, ctx: &Context) -> Result<ProposalSet, PluginError> {
        let fused = input.fused_in_world.ok_or_else(|| {
            PluginError::bad_input(self.name(), "needs the fused cloud of the scene (the fusion stage did not run)")
        })?;
        let voxel_m = self.params.working_voxel_m as f32;
        let cloud = &*thin(fused, voxel_m);
        if ctx.recording() && cloud.len() < fused.len() {
            ctx.log(LogItem::WorkingCloud { voxel_m, points: cloud.len(), of: fused.len() })?;
        }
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
                Some(pose) => Ok(project_into(f, &*f.load()?, cloud, &proposals3d, &scores, pose, &self.params)),
                None => Ok(Vec::new()),
            })
            .collect::<Result<Vec<_>, PluginError>>()?;
        Ok(ProposalSet { proposals3d, per_frame, planes })
    }
}

/// One frame's single-view proposals and what they came from, in the camera's frame.
#[derive(Debug, Clone)]
pub struct FrameProposals {
    /// The boxes, best first; each names its cuboid in `proposals3d`.
    pub boxes: Vec<Proposal2d>,
    /// The frame's 3D proposals (point indices into `cloud`).
    pub proposals3d: Vec<countertop_core::Proposal3d>,
    /// The frame's planes (inliers into `cloud`).
    pub planes: Vec<countertop_traits::Plane>,
    /// The frame's own cloud (camera frame, voxel-averaged).
    pub cloud: PointCloud,
}

impl SingleView {
    /// The generator with `params`, checked (`section` names them in errors).
    pub fn new(section: &str, params: Proposals3dParams) -> Result<Self, ConfigError> {
        params.validate(section)?;
        Ok(Self { params })
    }

    /// Proposals for one frame from its own cloud (the `propose` subcommand uses this): its
    /// boxes with their cuboids, planes and cloud. Planes, levels and clusters are logged to
    /// `ctx`'s recording, if it has one.
    pub fn propose_frame_3d(
        &self,
        frame: &Frame,
        input: &ProposalInput<'_>,
        ctx: &Context,
    ) -> Result<FrameProposals, PluginError> {
        let fp = FusionParams {
            voxel_size_m: self.params.frame_voxel_size_m as f32,
            max_depth_m: self.params.max_depth_m as f32,
            pixel_stride: 1,
        };
        let params = self.params.cluster_params();
        // The frame is read once: its cloud, its pixels (depth edges) and the projection.
        let images = frame.load()?;
        let (cloud, pixel_points) = if params.depth_edges.is_some() {
            let (c, p) = frame_cloud_indexed(&images, &frame.intrinsics, &fp);
            (c, Some(p))
        } else {
            (images_cloud(&images, &frame.intrinsics, &fp), None)
        };
        let planes = input.plane_detector.detect(&cloud, ctx)?;
        let view = pixel_points.as_ref().map(|point| PixelView {
            width: images.depth.width,
            height: images.depth.height,
            depth_m: &images.depth.depth_m,
            point,
        });
        let props = cluster_proposals_in_view(&cloud, &planes, input.clusterer, &params, view.as_ref(), ctx)?;
        let scores = ranking_scores(&cloud, &props, &self.params);
        let boxes = project_into(frame, &images, &cloud, &props, &scores, &Pose::identity(), &self.params);
        Ok(FrameProposals { boxes, proposals3d: props, planes, cloud })
    }

    /// The boxes of [`SingleView::propose_frame_3d`], pointing at no cuboid: a frame's own 3D
    /// proposals are not kept (the set's `proposals3d` is the scene's).
    pub fn propose_frame(
        &self,
        frame: &Frame,
        input: &ProposalInput<'_>,
        ctx: &Context,
    ) -> Result<Vec<Proposal2d>, PluginError> {
        let mut boxes = self.propose_frame_3d(frame, input, ctx)?.boxes;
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
        factory(|s, p: Proposals3dParams| Ok(Box::new(SingleView::new(s, p)?) as Box<dyn ProposalGenerator>)),
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_at_the_edge_of_the_depth_are_extended_to_the_image_edge() {
        // A 20x10 image whose depth covers columns 2..17 and rows 1..10 (no depth in the top
        // row and along the left and right bands).
        let mut depth = countertop_core::DepthImage::new(20, 10);
        for j in 1..10 {
            for i in 2..17 {
                depth.depth_m[(j * 20 + i) as usize] = 1.0;
            }
        }
        let extent = depth_extent(&depth).unwrap();
        assert_eq!(extent, [2, 1, 17, 10]);
        let p = |x0, y0, x1, y1| Proposal2d {
            bbox: countertop_core::Box2::new(x0, y0, x1, y1),
            score: 1.0,
            proposal3d: None,
        };
        let ext = |q: Proposal2d| extended_to_depth_border(&q, extent, (20, 10), 0.5).map(|e| e.bbox);
        use countertop_core::Box2;
        // Reaching the right edge of the depth (17) and its top (1): out to 20 and 0.
        assert_eq!(ext(p(10.0, 1.0, 17.0, 6.0)), Some(Box2::new(10.0, 0.0, 20.0, 6.0)));
        // The left edge within the tolerance: out to 0; the bottom is the image's own edge.
        assert_eq!(ext(p(2.4, 3.0, 8.0, 10.0)), Some(Box2::new(0.0, 3.0, 8.0, 10.0)));
        // Inside: nothing.
        assert_eq!(ext(p(5.0, 3.0, 8.0, 6.0)), None);
        // Depth everywhere: no border to extend to.
        let full = countertop_core::DepthImage { width: 20, height: 10, depth_m: vec![1.0; 200] };
        assert_eq!(extended_to_depth_border(&p(0.0, 0.0, 5.0, 5.0), depth_extent(&full).unwrap(), (20, 10), 0.5), None);
    }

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
    fn a_denser_cloud_of_the_same_surfaces_is_proposed_as_the_working_cloud() {
        let r = registry();
        let (scene, fused) = countertop_traits::conformance::test_scene(3);
        // The scene's cloud fused at 1 cm, every point taken four times: four times as dense,
        // each 1 cm voxel's centroid the point itself.
        let fused = {
            let mut grid = countertop_pipeline::fusion::VoxelGrid::new(0.01);
            fused.positions_m.iter().for_each(|p| grid.add(*p, [128; 3]));
            grid.into_cloud()
        };
        let dense = PointCloud {
            positions_m: fused.positions_m.iter().flat_map(|p| [*p; 4]).collect(),
            colors: fused.colors.as_ref().map(|c| c.iter().flat_map(|c| [*c; 4]).collect()),
            normals: None,
            labels: None,
        };
        let params = "radii_m = [0.05]\nmin_cluster_points = 5\nmax_cluster_points = 300\nmin_visible_points = 3";
        let p = r.plane_detectors.build("planes", &table("ransac", "")).unwrap().plugin;
        let c = r.clusterers.build("clusterer", &table("euclidean", "")).unwrap().plugin;
        let propose = |working: f64, cloud: &PointCloud| {
            let g = r
                .proposal_generators
                .build("proposals", &table("multi_view", &format!("{params}\nworking_voxel_m = {working}")))
                .unwrap()
                .plugin;
            let input =
                ProposalInput { scene: &scene, fused_in_world: Some(cloud), plane_detector: &*p, clusterer: &*c };
            g.propose(&input, &Context::new(3)).unwrap()
        };
        let base = propose(0.01, &fused);
        assert!(base.per_frame.iter().any(|f| !f.is_empty()), "the scene has proposals");
        // Thinned at 1 cm, the dense cloud is the 1 cm cloud: the same boxes and cuboids.
        let thinned = propose(0.01, &dense);
        assert_eq!(thinned.per_frame, base.per_frame);
        let cuboids = |s: &ProposalSet| s.proposals3d.iter().map(|p| p.cuboid).collect::<Vec<_>>();
        assert_eq!(cuboids(&thinned), cuboids(&base));
        // The recording says what was worked on.
        let sink = countertop_traits::MemorySink::default();
        let g = r
            .proposal_generators
            .build("proposals", &table("multi_view", &format!("{params}\nworking_voxel_m = 0.01")))
            .unwrap()
            .plugin;
        let input = ProposalInput { scene: &scene, fused_in_world: Some(&dense), plane_detector: &*p, clusterer: &*c };
        g.propose(&input, &Context::new(3).with_sink(&sink)).unwrap();
        let want = format!("working cloud {} of {} at 0.01", fused.len(), dense.len());
        assert!(sink.lines().contains(&want), "{:?}", sink.lines());
        // As it is, its point counts are four times larger (max_cluster_points cuts others).
        let as_is = propose(0.0, &dense);
        assert_ne!(as_is.per_frame, base.per_frame);
    }

    fn table(kind: &str, params: &str) -> toml::Value {
        toml::Value::Table(toml::from_str(&format!("kind = \"{kind}\"\n{params}")).unwrap())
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
