//! `countertop bench proposals`: each stage of the multi-view 3D proposals against a
//! reference implementation on the same data in the same run, and the whole pipeline's time.
//!
//! One `small` kitchen is generated in memory and fused with the experiment file's `[fusion]`
//! (experiments/benchmark.toml: 1 cm voxels). Then, on that one cloud:
//!
//! 1. mean shift (`[clusterer]` built as `mean_shift`, with the pipeline's `min_bin_freq` and
//!    `min_points`) at 5 cm on the level with the largest half of the planes removed, against
//!    a vectorised NumPy/SciPy mean shift of the same algorithm on one thread and on all, and
//!    against scikit-learn's `MeanShift(bin_seeding=True)` with the faster of `n_jobs=1` and
//!    `n_jobs=-1`: times and the adjusted Rand index of the labels;
//! 2. the `[planes]` detector against Open3D's `segment_plane` applied repeatedly (inliers
//!    removed after each plane) for as many planes as ours found, at the same distance
//!    threshold, at equal quality: Open3D's iterations per plane are swept upwards until its
//!    share of the true plane points (fused points within 1.2 cm of a large face of the room's
//!    boxes, [`true_plane_faces`]) reaches ours, and that setting is timed on one thread and
//!    on all, beside ours on one and on all;
//! 3. Selective Search (`selective_search`, fast mode) against OpenCV's on N frames, one
//!    thread each: time per image and recall at IoU 0.5;
//! 4. the `[proposals]` generator (`multi_view`) on the whole scene: seconds and proposals
//!    per frame (the target: under 30 s per small scene on 2 cores).
//!
//! Peers run as Python subprocesses ([`crate::peers`]); a peer that is missing gives a row
//! that says what to install. The caption names the build profile: figures to report come
//! from `cargo run --release`.

use crate::adjusted_rand_index;
use crate::peers::{
    MeanShiftPeer, MeanShiftSettings, Open3dPlanes, Peer, PeerLabels, PeerThreads, cluster_count, drop_small_clusters,
    mean_shift, open3d_planes, pipeline_mean_shift, python, timed,
};
use anyhow::{Context as _, Result, bail};
use countertop_core::{Box2, Scene};
use countertop_plugin_selective_search::opencv::{PeerError, recall, run_opencv};
use countertop_synth::scene::Placed;
use countertop_traits::{Context, Plane, ProposalInput, Registry};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Options of `countertop bench proposals`.
#[derive(Debug, Clone)]
pub struct ProposalsBenchArgs {
    /// Which `small` kitchen (0 to 8).
    pub scene: usize,
    /// Frames for the selective-search comparison (spread over the scene).
    pub frames: usize,
    /// Run only ours (no Python).
    pub skip_peers: bool,
    /// The experiment file whose `[fusion]`, `[planes]`, `[clusterer]`, `[proposals]` and
    /// `[evaluation]` are used.
    pub experiment: PathBuf,
}

/// Mean-shift bandwidth of row 1 (metres) and the plane-removal fraction of its level.
const MEAN_SHIFT_BANDWIDTH_M: f64 = 0.05;
const MEAN_SHIFT_LEVEL: f32 = 0.5;
/// Fused points this close to a true plane are true plane points (metres).
pub const TRUE_PLANE_TOLERANCE_M: f32 = 0.012;
/// Faces of the room's boxes with at least this area are the true large planes (m²): the
/// floor, walls, counter top and front, shelf top and bottom, the microwave's faces, the
/// table's; not the 2.5 cm shelf edge (detectors keep planes of 400 points of 1 cm² and more).
pub const TRUE_PLANE_MIN_AREA_M2: f32 = 0.1;
/// RANSAC iterations per plane of Open3D's `segment_plane`, tried in this order until its
/// share of the true plane points reaches ours (1000 is its documentation's example).
const OPEN3D_SWEEP: [u32; 8] = [25, 50, 100, 200, 400, 1000, 2000, 5000];

/// A face of a box of the room, in the box's own frame (origin at its base centre, its yaw
/// undone): the points with coordinate `coord_m` along `axis` inside the box's extent.
#[derive(Debug, Clone, PartialEq)]
pub struct Face {
    /// Index of the box in the room list.
    pub primitive: usize,
    /// The box's base centre and yaw (world frame).
    pub base_m: [f32; 3],
    /// Rotation about z (radians).
    pub yaw: f32,
    /// The box's extent in its own frame: `[-sx/2, -sy/2, 0]` to `[sx/2, sy/2, sz]`.
    pub lo_m: [f32; 3],
    /// Upper corner of the extent.
    pub hi_m: [f32; 3],
    /// The face's normal axis (0, 1, 2) and its coordinate on it.
    pub axis: usize,
    /// `lo_m[axis]` or `hi_m[axis]`.
    pub coord_m: f32,
    /// Area (m²).
    pub area_m2: f32,
}

impl Face {
    /// Whether the world point `p` lies within `tol` of the face's plane, over the face
    /// rectangle grown by `tol` on every side.
    pub fn near(&self, p: [f32; 3], tol: f32) -> bool {
        let (s, c) = self.yaw.sin_cos();
        let d = [p[0] - self.base_m[0], p[1] - self.base_m[1], p[2] - self.base_m[2]];
        let q = [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]];
        (q[self.axis] - self.coord_m).abs() <= tol
            && (0..3).filter(|&k| k != self.axis).all(|k| q[k] >= self.lo_m[k] - tol && q[k] <= self.hi_m[k] + tol)
    }
}

/// The true large planes of a generated kitchen: every face of its room boxes (floor, walls,
/// counter, shelf, microwave, table; objects excluded) with at least `min_area_m2` of area.
pub fn true_plane_faces(room: &[Placed], min_area_m2: f32) -> Vec<Face> {
    let mut out = Vec::new();
    for (i, p) in room.iter().enumerate() {
        let countertop_synth::library::Shape::Box { size_m } = p.shape else { continue };
        let lo = [-0.5 * size_m[0], -0.5 * size_m[1], 0.0];
        let hi = [0.5 * size_m[0], 0.5 * size_m[1], size_m[2]];
        for axis in 0..3 {
            let area = (0..3).filter(|&k| k != axis).map(|k| size_m[k]).product::<f32>();
            if area < min_area_m2 {
                continue;
            }
            for coord_m in [lo[axis], hi[axis]] {
                out.push(Face {
                    primitive: i,
                    base_m: p.base_m,
                    yaw: p.yaw,
                    lo_m: lo,
                    hi_m: hi,
                    axis,
                    coord_m,
                    area_m2: area,
                });
            }
        }
    }
    out
}

/// `(found, true, inliers)`: how many true plane points are inliers, how many true plane
/// points there are, and how many inliers there are.
pub fn plane_point_share(on_true_plane: &[bool], inlier: &[bool]) -> (usize, usize, usize) {
    let found = on_true_plane.iter().zip(inlier).filter(|(t, i)| **t && **i).count();
    (found, on_true_plane.iter().filter(|t| **t).count(), inlier.iter().filter(|i| **i).count())
}

fn inlier_mask(n: usize, planes: &[Plane]) -> Vec<bool> {
    let mut m = vec![false; n];
    for p in planes {
        for &i in &p.inliers {
            if let Some(v) = m.get_mut(i as usize) {
                *v = true;
            }
        }
    }
    m
}

/// `k` frames spread evenly over `n` (all when `k >= n`).
fn spread(n: usize, k: usize) -> Vec<usize> {
    if k >= n {
        return (0..n).collect();
    }
    if k <= 1 {
        return vec![n / 2];
    }
    (0..k).map(|i| i * (n - 1) / (k - 1)).collect()
}

fn pct(a: usize, b: usize) -> String {
    if b == 0 { "-".into() } else { format!("{:.1}%", 100.0 * a as f64 / b as f64) }
}

/// A row of the table.
struct Row {
    stage: String,
    peer: String,
    ours_s: f64,
    peer_s: Option<f64>,
    measure: String,
    ours: String,
    theirs: String,
}

/// One `small` kitchen through the run's own stages (dataset, poses, fusion) with an
/// experiment file whose dataset is replaced by that kitchen.
pub struct FusedKitchen {
    /// The plan of the experiment file on the one kitchen.
    pub plan: countertop_runner::plan::Plan,
    /// The generated kitchen (its room boxes are the true planes).
    pub synth: countertop_synth::scene::SynthScene,
    /// The scene with its poses.
    pub scene: Scene,
    /// The fused cloud.
    pub cloud: countertop_core::PointCloud,
    /// Fusion's parameters and seconds.
    pub fusion: (countertop_pipeline::fusion::FusionParams, f64),
    /// The experiment's seed.
    pub seed: u64,
}

/// The `small` kitchens `which` (indices 0 to 8) generated with `experiment`'s seed, and the
/// experiment's plan with its dataset cut to them: `(plan, kitchens, seed)`.
pub fn small_kitchens(
    registry: &Registry,
    experiment: &Path,
    which: &[usize],
) -> Result<(countertop_runner::plan::Plan, Vec<countertop_synth::scene::SynthScene>, u64)> {
    let seed = countertop_runner::load_experiment(experiment, &[])
        .with_context(|| format!("reading the experiment file {}", experiment.display()))?
        .0
        .experiment
        .seed;
    let all = countertop_synth::generate(countertop_synth::Preset::Small, seed);
    let mut kitchens = Vec::new();
    for &i in which {
        let Some(k) = all.get(i) else {
            bail!("kitchen {i}: the small preset has kitchens 0 to {}", all.len() - 1);
        };
        kitchens.push(k.clone());
    }
    let names: Vec<String> = kitchens.iter().map(|k| format!("\"{}\"", k.name)).collect();
    let only = format!("dataset={{ kind = \"builtin\", preset = \"small\", scenes = [{}] }}", names.join(", "));
    let plan = countertop_runner::plan::Plan::build(registry, experiment, vec![only])?;
    Ok((plan, kitchens, seed))
}

/// Generate, load and fuse kitchen `scene` of the `small` preset as `experiment` would.
pub fn fused_kitchen(registry: &Registry, experiment: &Path, scene: usize) -> Result<FusedKitchen> {
    use countertop_runner::stages::{dataset, fusion, poses};
    let (plan, mut kitchens, seed) =
        small_kitchens(registry, experiment, &[scene]).with_context(|| format!("--scene {scene}"))?;
    let synth = kitchens.swap_remove(0);
    let ctx = Context::new(seed);
    eprintln!("rendering {} frames of {} ...", synth.poses.len(), synth.name);
    let loaded = dataset::compute(&plan, &plan.scenes[0], &ctx)?;
    let scene = poses::compute(&plan, &loaded.scene, &ctx)?.apply(&loaded.scene);
    let t = Instant::now();
    let fp = fusion::params(&plan.file.fusion);
    let cloud = fusion::compute(&scene, &fp, true)?;
    let fusion_s = t.elapsed().as_secs_f64();
    Ok(FusedKitchen { plan, synth, scene, cloud, fusion: (fp, fusion_s), seed })
}

/// Run the benchmark and print its table.
pub fn bench_proposals(registry: &Registry, args: &ProposalsBenchArgs) -> Result<()> {
    use countertop_runner::stages::{evaluation, proposals};
    let cfg = |e| anyhow::anyhow!("{}: {e}", args.experiment.display());
    // The run's own stages, on the experiment file with the dataset replaced by one `small`
    // kitchen (the same scene the run would load).
    let FusedKitchen { plan, synth, scene, cloud, fusion: (fp, fusion_s), seed } =
        fused_kitchen(registry, &args.experiment, args.scene)?;
    let file = &plan.file;
    let ctx = Context::new(seed);
    let dir = tempfile::tempdir().context("creating a temporary folder for the peers' data")?;
    let mut rows = Vec::new();
    let threads = rayon::current_num_threads();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let mut sweep_lines = Vec::new();

    // 2 first (row 1 needs its planes): planes, ours on one thread and on all.
    eprintln!("planes ...");
    let planes = &plan.planes;
    let (found, planes_1_s) = one.install(|| timed(|| planes.plugin.detect(&cloud, &ctx)));
    let found = found?;
    let planes_all_s = timed(|| planes.plugin.detect(&cloud, &ctx)).1;
    let (kind, threshold) = crate::peers::plane_kind_and_threshold(&planes.resolved);
    let faces = true_plane_faces(&synth.room, TRUE_PLANE_MIN_AREA_M2);
    let on_plane: Vec<bool> =
        cloud.positions_m.iter().map(|p| faces.iter().any(|f| f.near(*p, TRUE_PLANE_TOLERANCE_M))).collect();
    let show_share = |(found, truth, inliers): (usize, usize, usize)| {
        format!("{} ({} of inliers)", pct(found, truth), pct(found, inliers))
    };
    let ours_share = plane_point_share(&on_plane, &inlier_mask(cloud.len(), &found));
    let truth = on_plane.iter().filter(|t| **t).count();
    // Open3D at its best: iterations swept upwards (one thread) until its share of the true
    // plane points reaches ours; that setting is then timed on one thread and on all.
    let mut o3d: Peer<(u32, Open3dPlanes)> = Peer::Skipped;
    if !args.skip_peers {
        for iterations in OPEN3D_SWEEP {
            eprintln!("Open3D, {iterations} iterations ...");
            match open3d_planes(&cloud.positions_m, found.len(), threshold, iterations, seed, Some(1), dir.path())? {
                Peer::Ran(r) => {
                    let share = plane_point_share(&on_plane, &r.inliers());
                    sweep_lines.push(format!("| {iterations} | {} | {:.3} |", show_share(share), r.seconds));
                    let reached = share.0 >= ours_share.0;
                    o3d = Peer::Ran((iterations, r));
                    if reached {
                        break;
                    }
                }
                other => {
                    o3d = other.map(|r| (iterations, r));
                    break;
                }
            }
        }
    }
    let o3d_all = match &o3d {
        Peer::Ran((it, _)) => {
            open3d_planes(&cloud.positions_m, found.len(), threshold, *it, seed, None, dir.path())?.ran().cloned()
        }
        _ => None,
    };
    let plane_stage = |threads: usize| {
        format!(
            "planes: `{kind}`, {} planes, {:.1} cm, {} points ({truth} on {} true faces), {threads} thread(s)",
            found.len(),
            100.0 * threshold,
            cloud.len(),
            faces.len()
        )
    };
    let o3d_theirs = |r: &Open3dPlanes| show_share(plane_point_share(&on_plane, &r.inliers()));
    let measure = "true plane points found (share of inliers on them)".to_string();
    rows.push(Row {
        stage: plane_stage(1),
        peer: match &o3d {
            Peer::Ran((it, r)) => format!(
                "Open3D {} segment_plane x{}, {it} it. (the fewest of the sweep below that reach our share), OMP_NUM_THREADS=1",
                r.version,
                found.len()
            ),
            other => format!("Open3D: {}", other.describe()),
        },
        ours_s: planes_1_s,
        peer_s: o3d.ran().map(|(_, r)| r.seconds),
        measure: measure.clone(),
        ours: show_share(ours_share),
        theirs: o3d.ran().map_or("-".into(), |(_, r)| o3d_theirs(r)),
    });
    if let (Peer::Ran((it, _)), Some(r)) = (&o3d, &o3d_all) {
        rows.push(Row {
            stage: plane_stage(threads),
            peer: format!("Open3D {} segment_plane x{}, {it} it., every core", r.version, found.len()),
            ours_s: planes_all_s,
            peer_s: Some(r.seconds),
            measure,
            ours: show_share(ours_share),
            theirs: o3d_theirs(r),
        });
    }

    // 1. Mean shift on the level with the largest half of the planes removed, with the
    // pipeline's parameters; peers on one thread and on all.
    eprintln!("mean shift ...");
    let (ms, pms) = pipeline_mean_shift(registry, &file.clusterer, &args.experiment)?;
    let (min_bin_freq, min_points, max_iter) = (pms.min_bin_freq, pms.min_points, pms.max_iter);
    let level = cloud.select(&countertop_pipeline::proposals::removal_level(cloud.len(), &found, MEAN_SHIFT_LEVEL))?;
    let run_ours = || -> Result<(Vec<i64>, f64)> {
        let (l, t) = timed(|| ms.plugin.cluster(&level, MEAN_SHIFT_BANDWIDTH_M as f32, &ctx));
        Ok((l?.iter().map(|l| l.map_or(-1, |v| v as i64)).collect(), t))
    };
    let (ours, ms_1_s) = one.install(run_ours)?;
    let (_, ms_all_s) = run_ours()?;
    let settings = MeanShiftSettings { bandwidth_m: MEAN_SHIFT_BANDWIDTH_M, min_bin_freq, max_iter };
    let peer = |which: MeanShiftPeer, t: PeerThreads| -> Result<Peer<PeerLabels>> {
        if args.skip_peers {
            return Ok(Peer::Skipped);
        }
        eprintln!("{which:?}, {} ...", t.describe());
        mean_shift(which, &level.positions_m, &settings, t, 1, dir.path())
    };
    let ms_stage = |threads: usize| {
        format!(
            "mean shift {:.0} cm, min_bin_freq {min_bin_freq}, min_points {min_points}{}, {} points (largest half of the planes removed), {threads} thread(s)",
            100.0 * MEAN_SHIFT_BANDWIDTH_M,
            pms.factor_note(),
            level.len()
        )
    };
    let ms_measure = "clusters; adjusted Rand index vs the peer (its clusters under min_points as noise)".to_string();
    let agreement = |r: &PeerLabels| {
        let theirs = drop_small_clusters(&r.labels, min_points);
        format!("{}; ARI {:.4}", cluster_count(&theirs), adjusted_rand_index(&ours, &theirs))
    };
    let mut ms_row = |stage: String, name: &str, p: &Peer<PeerLabels>, ours_s: f64, note: &str| {
        rows.push(Row {
            stage,
            peer: match p {
                Peer::Ran(r) => format!("{} {name}{note}", r.version),
                other => format!("{name}: {}", other.describe()),
            },
            ours_s,
            peer_s: p.ran().map(|r| r.seconds),
            measure: ms_measure.clone(),
            ours: format!("{}", cluster_count(&ours)),
            theirs: p.ran().map_or("-".into(), &agreement),
        })
    };
    let np_1 = peer(MeanShiftPeer::NumPy, PeerThreads::One)?;
    let np_all = peer(MeanShiftPeer::NumPy, PeerThreads::All)?;
    ms_row(ms_stage(1), "vectorised mean shift (cKDTree, workers=1)", &np_1, ms_1_s, "");
    ms_row(ms_stage(threads), "vectorised mean shift (cKDTree, workers=-1)", &np_all, ms_all_s, "");
    // scikit-learn at its best: the faster of n_jobs=1 and n_jobs=-1 (its process pool costs
    // more than it gives on few cores), against ours on every core.
    let sk_1 = peer(MeanShiftPeer::Sklearn, PeerThreads::One)?;
    let sk_all = peer(MeanShiftPeer::Sklearn, PeerThreads::All)?;
    let (sk, jobs) = match Peer::faster(&sk_1, &sk_all) {
        Some((PeerThreads::All, _)) => (&sk_all, "-1"),
        _ => (&sk_1, "1"),
    };
    let note = format!(
        ", n_jobs={jobs} (the faster of 1: {} s and -1: {} s)",
        sk_1.ran().map_or("-".into(), |r| format!("{:.2}", r.seconds)),
        sk_all.ran().map_or("-".into(), |r| format!("{:.2}", r.seconds))
    );
    ms_row(ms_stage(threads), "MeanShift(bin_seeding=True)", sk, ms_all_s, &note);
    // The table lists mean shift first (row 1), then the planes.
    let n_plane_rows = rows.len() - 3;
    rows.rotate_left(n_plane_rows);

    // 3. Selective search on N frames, one thread each.
    let picked = spread(scene.frames.len(), args.frames.max(1));
    let gt_boxes = |f: usize| -> Vec<Box2> {
        let Some(gt) = scene.ground_truth.as_ref().and_then(|g| g.boxes_per_frame.get(f)) else { return Vec::new() };
        gt.iter()
            .filter(|g| g.visible_fraction.unwrap_or(1.0) as f64 >= file.evaluation.min_visible_fraction)
            .filter(|g| scene.classes.get(g.class).is_some_and(|c| c.evaluated))
            .map(|g| g.bbox)
            .collect()
    };
    let sub = Scene {
        name: scene.name.clone(),
        frames: picked.iter().map(|&f| scene.frames[f].clone()).collect(),
        classes: scene.classes.clone(),
        ground_truth: None,
        sparse: None,
        source_dir: None,
        poses_metric: true,
    };
    eprintln!("selective search on {} frames ...", picked.len());
    let ss_table: toml::Table = toml::from_str("kind = \"selective_search\"\nmode = \"fast\"")?;
    let ss = registry.proposal_generators.build("proposals", &toml::Value::Table(ss_table)).map_err(cfg)?;
    let t = Instant::now();
    let ss_set = one.install(|| {
        ss.plugin.propose(
            &ProposalInput {
                scene: &sub,
                fused_in_world: None,
                plane_detector: planes.plugin.as_ref(),
                clusterer: ms.plugin.as_ref(),
            },
            &ctx,
        )
    })?;
    let ss_s = t.elapsed().as_secs_f64() / picked.len() as f64;
    let pooled = |per_frame: &[Vec<Box2>]| -> (usize, usize) {
        picked
            .iter()
            .zip(per_frame)
            .filter_map(|(&f, p)| recall(p, &gt_boxes(f), 0.5))
            .fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
    };
    let boxes_of = |set: &[Vec<countertop_core::Proposal2d>]| -> Vec<Vec<Box2>> {
        set.iter().map(|v| v.iter().map(|p| p.bbox).collect()).collect()
    };
    let ours_ss = boxes_of(&ss_set.per_frame);
    let per_img = |b: &[Vec<Box2>]| b.iter().map(|v| v.len()).sum::<usize>() as f64 / b.len().max(1) as f64;
    let cv = if args.skip_peers {
        Peer::Skipped
    } else {
        eprintln!("OpenCV ...");
        let images = sub.frames.iter().map(|f| f.load()).collect::<Result<Vec<_>, _>>()?;
        let refs: Vec<&countertop_core::Rgb8Image> = images.iter().map(|i| &i.color).collect();
        match run_opencv(&python(), &refs) {
            Ok(r) => Peer::Ran(r),
            Err(PeerError::NotInstalled(m)) => Peer::NotInstalled(m),
            Err(PeerError::Failed(m)) => Peer::Failed(m),
        }
    };
    let (w, h) = (scene.frames[0].intrinsics.width, scene.frames[0].intrinsics.height);
    let (oh, on) = pooled(&ours_ss);
    rows.push(Row {
        stage: format!(
            "selective search, fast mode, budget {}, {} frames at {w}x{h}, 1 thread, s per image",
            ss.resolved
                .get("selective_search")
                .and_then(|t| t.get("budget_per_frame"))
                .map_or("?".into(), |v| v.to_string()),
            picked.len()
        ),
        peer: match &cv {
            Peer::Ran(r) => format!("OpenCV {} ximgproc (all boxes)", r.version),
            other => format!("OpenCV: {}", other.describe()),
        },
        ours_s: ss_s,
        peer_s: match &cv {
            Peer::Ran(r) => Some(r.per_image.iter().map(|x| x.0).sum::<f64>() / r.per_image.len().max(1) as f64),
            _ => None,
        },
        measure: format!("recall at IoU 0.5 ({on} GT boxes); boxes per image"),
        ours: format!("{}; {:.0}", pct(oh, on), per_img(&ours_ss)),
        theirs: match &cv {
            Peer::Ran(r) => {
                let b: Vec<Vec<Box2>> = r.per_image.iter().map(|x| x.1.clone()).collect();
                let (ch, cn) = pooled(&b);
                format!("{}; {:.0}", pct(ch, cn), per_img(&b))
            }
            _ => "-".into(),
        },
    });

    // 4. The whole multi-view pipeline.
    eprintln!("the multi-view pipeline ...");
    let (clusterer, method) = (&plan.clusterer, &plan.methods[0]);
    let t = Instant::now();
    let set =
        proposals::compute(method, planes.plugin.as_ref(), clusterer.plugin.as_ref(), &scene, Some(&cloud), &ctx)?;
    let pipeline_s = t.elapsed().as_secs_f64();
    let gt = evaluation::gt_per_frame(&scene, file.evaluation.min_visible_fraction);
    let report = evaluation::compute(&scene, &gt, &set.per_frame, &method.name).recall.report();
    let mv_picked: Vec<Vec<Box2>> = boxes_of(&picked.iter().map(|&f| set.per_frame[f].clone()).collect::<Vec<_>>());
    let (mh, mn) = pooled(&mv_picked);
    let generator_kind = method.resolved.get("kind").and_then(|k| k.as_str()).unwrap_or("?");
    rows.push(Row {
        stage: format!(
            "whole pipeline: `{generator_kind}` with `{kind}` and `{}` ({} 3D proposals, projected into {} frames), {threads} threads",
            clusterer.resolved.get("kind").and_then(|k| k.as_str()).unwrap_or("?"),
            set.proposals3d.len(),
            scene.frames.len()
        ),
        peer: format!("target: under 30 s per small scene on 2 cores ({})", if pipeline_s < 30.0 { "met" } else { "not met" }),
        ours_s: pipeline_s,
        peer_s: None,
        measure: format!(
            "proposals per frame; recall at IoU 0.5, mean over classes, {} frames; pooled on the {} frames above",
            scene.frames.len(),
            picked.len()
        ),
        ours: format!(
            "{:.0}; {:.1}%; {}",
            report.proposals_per_frame,
            100.0 * report.recall("avg").unwrap_or(f64::NAN),
            pct(mh, mn)
        ),
        theirs: "-".into(),
    });

    println!(
        "Multi-view proposal stages against reference implementations on {} (small preset, seed {seed}, {} frames fused in {fusion_s:.1} s with {} cm voxels, every {} pixel(s); {}; {}; {threads} threads)",
        scene.name,
        scene.frames.len(),
        100.0 * fp.voxel_size_m,
        fp.pixel_stride,
        args.experiment.display(),
        crate::peers::build_profile()
    );
    println!("| stage | peer | ours s | peer s | speed-up (peer s / ours s) | measure | ours | peer |");
    println!("|---|---|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {} | {:.3} | {} | {} | {} | {} | {} |",
            r.stage,
            r.peer,
            r.ours_s,
            r.peer_s.map_or("-".into(), |s| format!("{s:.3}")),
            r.peer_s.map_or("-".into(), |s| format!("{:.1}x", s / r.ours_s)),
            r.measure,
            r.ours,
            r.theirs
        );
    }
    if !sweep_lines.is_empty() {
        println!();
        println!(
            "Open3D's iterations per plane, swept on one thread until its share of the true plane points reached ours"
        );
        println!("| iterations | true plane points found (share of inliers on them) | seconds |");
        println!("|---|---|---|");
        for l in &sweep_lines {
            println!("{l}");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use countertop_synth::scene::room_box;

    #[test]
    fn true_plane_faces_of_a_box_by_hand() {
        // A 1 x 2 x 0.05 m slab: top and bottom are 2 m², the 2 x 0.05 sides 0.1 m², the
        // 1 x 0.05 ends 0.05 m²; faces of 0.09 m² and more are kept.
        let slab = room_box([0.0, 0.0, 1.0], [1.0, 2.0, 1.05], [0, 0, 0], 0.0);
        let faces = true_plane_faces(std::slice::from_ref(&slab), 0.09);
        let mut areas: Vec<f32> = faces.iter().map(|f| f.area_m2).collect();
        areas.sort_by(f32::total_cmp);
        assert_eq!(faces.len(), 4);
        assert!((areas[0] - 0.1).abs() < 1e-5 && (areas[3] - 2.0).abs() < 1e-5, "{areas:?}");
        let near = |p: [f32; 3]| faces.iter().any(|f| f.near(p, 0.012));
        assert!(near([0.5, 1.0, 1.06])); // 1 cm over the top
        assert!(!near([0.5, 1.0, 1.07])); // 2 cm over it
        assert!(near([0.5, 1.0, 0.995])); // under the bottom
        assert!(near([-0.01, 1.0, 1.02])); // on the x = 0 side (0.1 m²)
        assert!(!near([0.5, -0.01, 1.02])); // on the y = 0 end (0.05 m²): too small
        assert!(!near([1.5, 1.0, 1.05])); // in the top's plane but off the rectangle
    }

    #[test]
    fn faces_follow_the_yaw() {
        let mut b = room_box([-0.5, -0.5, 0.0], [0.5, 0.5, 1.0], [0, 0, 0], 0.0);
        b.yaw = std::f32::consts::FRAC_PI_4;
        let faces = true_plane_faces(std::slice::from_ref(&b), 0.5);
        // The +x face of the rotated box passes through (0.5 cos 45°, 0.5 sin 45°).
        let h = 0.5 * std::f32::consts::FRAC_1_SQRT_2;
        assert!(faces.iter().any(|f| f.near([h, h, 0.5], 0.001)));
        assert!(!faces.iter().any(|f| f.near([0.5, 0.0, 0.5], 0.01)));
    }

    #[test]
    fn plane_share_and_small_clusters_by_hand() {
        let truth = [true, true, true, false];
        let inl = [true, false, true, true];
        assert_eq!(plane_point_share(&truth, &inl), (2, 3, 3));
        assert_eq!(drop_small_clusters(&[0, 0, 1, 2, 2, 2], 2), vec![0, 0, -1, 2, 2, 2]);
        assert_eq!(spread(60, 6), vec![0, 11, 23, 35, 47, 59]);
        assert_eq!(spread(3, 6), vec![0, 1, 2]);
    }
}
