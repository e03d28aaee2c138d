//! Stage `proposals` (per method and scene): the generator's 3D proposals and each frame's 2D
//! boxes. Its plugins log what they find on the way (planes, removal levels, clusters,
//! cuboids) into the stage's recording part.
//!
//! Artifact: `proposals.safetensors` with
//!
//! | tensor | shape | what |
//! |---|---|---|
//! | `boxes` | `[n, 4]` f32 | every frame's 2D proposals, frame by frame, best first: `min_x min_y max_x max_y` (pixels) |
//! | `scores` | `[n]` f32 | their scores (the generator's ranking) |
//! | `proposal3d` | `[n]` u32 | the 3D proposal each is the projection of (`4294967295`: none) |
//! | `frame_offsets` | `[frames + 1]` u64 | frame `f`'s boxes are `offsets[f]..offsets[f + 1]` |
//! | `cuboids` | `[m, 6]` f32 | 3D proposals: `min_xyz max_xyz` (metres, world frame) |
//! | `origin_fraction`, `origin_radius_m` | `[m]` f32 | the plane-removal fraction and clusterer radius each came from |
//! | `origin_clusters` | `[m]` u32 | clusters it joins (0: a connected component) |
//! | `points`, `points_offsets` | u32, u64 | each 3D proposal's point indices into the fused cloud |
//! | `plane_normals` | `[p, 3]` f32 | planes found (`normal . x = distance`) |
//! | `plane_distance_m` | `[p]` f32 | |
//! | `plane_inliers`, `plane_inliers_offsets` | u32, u64 | their inlier indices |

use super::{Artifact, Done, RunCtx, stage_seed};
use crate::cache::{Key, toml_json};
use crate::plan::{Method, Plan};
use anyhow::{Context as _, Result};
use countertop_core::tensors::{TensorFile, TensorWriter};
use countertop_core::{Box2, Cuboid, PointCloud, Proposal2d, Proposal3d, ProposalOrigin, Scene};
use countertop_record::Scope;
use countertop_traits::{Clusterer, Context, Plane, PlaneDetector, ProposalGenerator, ProposalInput, ProposalSet};
use std::path::Path;

/// The stage's name.
pub const STAGE: &str = "proposals";
/// Bump when what the stage makes from the same inputs changes.
pub const VERSION: u32 = 1;

/// A method's proposals for a scene.
pub struct Proposals(pub ProposalSet);

/// The key: the method (name and resolved table), the plane detector and clusterer when it
/// calls them, the stage's seed, the fused cloud's key when it reads the cloud (else the
/// poses' key), and for a learned method the key of the model that proposes (its fold's
/// `proposal_training`).
pub fn key(plan: &Plan, method: &Method, scene_index: usize, poses: &Key, fusion: &Key, trained: Option<&Key>) -> Key {
    let uses = method.plugin.uses();
    let t = |b: &toml::Table| toml_json(&toml::Value::Table(b.clone()));
    let mut inputs = serde_json::json!({
        "method": method.name,
        "generator": t(&method.resolved),
        "planes": uses.plane_detector.then(|| t(&plan.planes.resolved)),
        "clusterer": uses.clusterer.then(|| t(&plan.clusterer.resolved)),
        "seed": stage_seed(plan.seed(), STAGE, &plan.scenes[scene_index]),
        "input": if uses.fused_cloud { fusion } else { poses },
    });
    if let Some(k) = trained {
        inputs["trained"] = serde_json::Value::String(k.0.clone());
    }
    Key::of(STAGE, VERSION, &inputs)
}

/// Run the generator `method` on a scene (with the fused cloud, where there is one).
pub fn compute(
    method: &Method,
    planes: &dyn PlaneDetector,
    clusterer: &dyn Clusterer,
    scene: &Scene,
    fused: Option<&PointCloud>,
    ctx: &Context,
) -> Result<ProposalSet> {
    compute_with(method, method.plugin.as_ref(), planes, clusterer, scene, fused, ctx)
}

/// [`compute`] with `generator` proposing for `method` (a learned method's trained model).
pub fn compute_with(
    method: &Method,
    generator: &dyn ProposalGenerator,
    planes: &dyn PlaneDetector,
    clusterer: &dyn Clusterer,
    scene: &Scene,
    fused: Option<&PointCloud>,
    ctx: &Context,
) -> Result<ProposalSet> {
    let set = generator
        .propose(&ProposalInput { scene, fused_in_world: fused, plane_detector: planes, clusterer }, ctx)
        .with_context(|| format!("scene {}: proposal generator `{}`", scene.name, method.name))?;
    if set.per_frame.len() != scene.frames.len() {
        anyhow::bail!(
            "proposal generator `{}` returned {} frames of proposals for {} frames",
            method.name,
            set.per_frame.len(),
            scene.frames.len()
        );
    }
    Ok(set)
}

/// Run (or load) the stage.
#[allow(clippy::too_many_arguments)]
pub fn run(
    rc: &mut RunCtx,
    plan: &Plan,
    method: &Method,
    scene_index: usize,
    scene: &Scene,
    fused: &PointCloud,
    poses: &Key,
    fusion: &Key,
) -> Result<Done<Proposals>> {
    // A learned method proposes with the model of the fold this scene is tested in.
    let trained = match &method.folds {
        Some(_) => {
            let mi = plan
                .methods
                .iter()
                .position(|m| m.name == method.name)
                .ok_or_else(|| anyhow::anyhow!("proposal method `{}` is not in the plan", method.name))?;
            let fold = super::proposal_training::fold_of(plan, method, scene_index)?;
            Some(super::proposal_training::trained(rc, plan, mi, fold)?)
        }
        None => None,
    };
    let key = key(plan, method, scene_index, poses, fusion, trained.as_ref().map(|t| &t.0));
    let seed = stage_seed(plan.seed(), STAGE, &plan.scenes[scene_index]);
    let shard = format!("{}/{}", method.name, scene.name);
    let quiet = rc.quiet;
    rc.stage(STAGE, &shard, &key, Scope::method(&scene.name, &method.name), true, |io| {
        let ctx = Context::new(seed).with_sink(io.sink);
        // The generator reports no steps: a spinner shows it is working.
        let _spin = crate::stages::Progress::spinner(format!("proposals {shard}"), quiet);
        let generator: &dyn ProposalGenerator = match &trained {
            Some((_, g)) => g.as_ref(),
            None => method.plugin.as_ref(),
        };
        Ok(Proposals(compute_with(
            method,
            generator,
            plan.planes.plugin.as_ref(),
            plan.clusterer.plugin.as_ref(),
            scene,
            Some(fused),
            &ctx,
        )?))
    })
}

const NO_PROPOSAL: u32 = u32::MAX;

impl Artifact for Proposals {
    fn save(&self, dir: &Path) -> Result<()> {
        let s = &self.0;
        let mut w = TensorWriter::new();
        let all: Vec<&Proposal2d> = s.per_frame.iter().flatten().collect();
        let boxes: Vec<f32> =
            all.iter().flat_map(|p| [p.bbox.min_x, p.bbox.min_y, p.bbox.max_x, p.bbox.max_y]).collect();
        w.f32("boxes", &[all.len(), 4], &boxes);
        w.f32("scores", &[all.len()], &all.iter().map(|p| p.score).collect::<Vec<_>>());
        w.u32("proposal3d", &[all.len()], &all.iter().map(|p| p.proposal3d.unwrap_or(NO_PROPOSAL)).collect::<Vec<_>>());
        let mut offsets = vec![0u64];
        for f in &s.per_frame {
            offsets.push(offsets[offsets.len() - 1] + f.len() as u64);
        }
        w.u64("frame_offsets", &[offsets.len()], &offsets);
        let p3 = &s.proposals3d;
        let cuboids: Vec<f32> = p3.iter().flat_map(|p| p.cuboid.min_m.into_iter().chain(p.cuboid.max_m)).collect();
        w.f32("cuboids", &[p3.len(), 6], &cuboids);
        w.f32("origin_fraction", &[p3.len()], &p3.iter().map(|p| p.origin.planes_removed_fraction).collect::<Vec<_>>());
        w.f32("origin_radius_m", &[p3.len()], &p3.iter().map(|p| p.origin.radius_m).collect::<Vec<_>>());
        w.u32("origin_clusters", &[p3.len()], &p3.iter().map(|p| p.origin.clusters).collect::<Vec<_>>());
        w.lists_u32("points", p3.iter().map(|p| p.point_indices.as_slice()));
        let normals: Vec<f32> = s.planes.iter().flat_map(|p| p.normal).collect();
        w.f32("plane_normals", &[s.planes.len(), 3], &normals);
        w.f32("plane_distance_m", &[s.planes.len()], &s.planes.iter().map(|p| p.distance_m).collect::<Vec<_>>());
        w.lists_u32("plane_inliers", s.planes.iter().map(|p| p.inliers.as_slice()));
        w.meta("frames", s.per_frame.len().to_string());
        w.write(&dir.join("proposals.safetensors"))?;
        Ok(())
    }

    fn load(dir: &Path) -> Result<Self> {
        let path = dir.join("proposals.safetensors");
        let t = TensorFile::read(&path)?;
        let bad = |m: &str| anyhow::anyhow!("{}: {m}", path.display());
        let boxes = t.f32_rows::<4>("boxes")?;
        let (_, scores) = t.f32("scores")?;
        let (_, p3) = t.u32("proposal3d")?;
        let (_, offsets) = t.u64("frame_offsets")?;
        if scores.len() != boxes.len() || p3.len() != boxes.len() || offsets.last().copied() != Some(boxes.len() as u64)
        {
            return Err(bad("2D proposal arrays disagree in length"));
        }
        let per_frame = offsets
            .windows(2)
            .map(|w| {
                (w[0] as usize..w[1] as usize)
                    .map(|k| {
                        let [min_x, min_y, max_x, max_y] = boxes[k];
                        Proposal2d {
                            bbox: Box2 { min_x, min_y, max_x, max_y },
                            score: scores[k],
                            proposal3d: (p3[k] != NO_PROPOSAL).then_some(p3[k]),
                        }
                    })
                    .collect()
            })
            .collect();
        let cuboids = t.f32_rows::<6>("cuboids")?;
        let (_, fraction) = t.f32("origin_fraction")?;
        let (_, radius) = t.f32("origin_radius_m")?;
        let (_, clusters) = t.u32("origin_clusters")?;
        let points = t.lists_u32("points")?;
        let m = cuboids.len();
        if [fraction.len(), radius.len(), clusters.len(), points.len()].iter().any(|&l| l != m) {
            return Err(bad("3D proposal arrays disagree in length"));
        }
        let proposals3d = (0..m)
            .zip(points)
            .map(|(k, point_indices)| {
                let c = cuboids[k];
                Proposal3d {
                    cuboid: Cuboid { min_m: [c[0], c[1], c[2]], max_m: [c[3], c[4], c[5]] },
                    point_indices,
                    origin: ProposalOrigin {
                        planes_removed_fraction: fraction[k],
                        radius_m: radius[k],
                        clusters: clusters[k],
                    },
                }
            })
            .collect();
        let normals = t.f32_rows::<3>("plane_normals")?;
        let (_, distance) = t.f32("plane_distance_m")?;
        let inliers = t.lists_u32("plane_inliers")?;
        if distance.len() != normals.len() || inliers.len() != normals.len() {
            return Err(bad("plane arrays disagree in length"));
        }
        let planes = normals
            .into_iter()
            .zip(distance)
            .zip(inliers)
            .map(|((normal, distance_m), inliers)| Plane { normal, distance_m, inliers })
            .collect();
        Ok(Proposals(ProposalSet { proposals3d, per_frame, planes }))
    }
}
