//! `countertop bench proposals --real DIR`: the proposals on a real annotated folder (an
//! `rgbd_folder` dataset with `boxes.toml`, e.g. tests/real/pcl), frame by frame, beside
//! OpenCV's Selective Search on the same frames; and the plane detector's coverage of each
//! frame's cloud beside Open3D's `segment_plane` at the same distance threshold.
//!
//! 1. Every `[proposals]` method of the experiment file (experiments/real/pcl.toml: single-view
//!    3D proposals and our Selective Search) on every frame: recall at IoU 0.5 and 0.7 on the
//!    frame's solid objects (evaluated, and not transparent or without depth), and boxes per
//!    frame. OpenCV's fast-mode Selective Search on the same frames: all its boxes, and its
//!    first N (N = the largest budget among our methods; OpenCV's own order), so the
//!    comparison is at equal boxes per frame too. Below it, each method's missed solid
//!    objects by name, with the best IoU any of its boxes reached.
//! 2. Planes: the `[planes]` detector on the frame's own cloud (as single view makes it:
//!    `frame_voxel_size_m`, `max_depth_m`) against Open3D's `segment_plane` applied as many
//!    times as ours found planes (once where ours found none), at the same distance
//!    threshold, with its iterations swept upwards until its coverage (the share of the
//!    cloud's points that some plane took) reaches ours; the best it reached is reported.

use crate::peers::{Peer, open3d_planes, python, timed};
use anyhow::{Context as _, Result, bail};
use countertop_core::{Box2, GtBox, Proposal2d, Scene};
use countertop_plugin_selective_search::opencv::{PeerError, recall, run_opencv};
use countertop_traits::{Context, Plane, Registry};
use std::path::{Path, PathBuf};

/// Open3D's iterations per plane, tried in this order until its coverage reaches ours.
const OPEN3D_SWEEP: [u32; 6] = [100, 400, 1000, 2000, 5000, 10000];

/// Options of `countertop bench proposals --real DIR`.
#[derive(Debug, Clone)]
pub struct RealBenchArgs {
    /// The annotated folder (an `rgbd_folder` dataset).
    pub dir: PathBuf,
    /// The experiment file whose `[planes]`, `[clusterer]` and `[proposals]` are used.
    pub experiment: PathBuf,
    /// Ours only (no Python peers).
    pub skip_peers: bool,
    /// `KEY=VALUE` overrides of the experiment file, applied after the dataset's.
    pub set: Vec<String>,
}

/// `(found, of)` at IoU `t` over the solid boxes (`(0, 0)` without any).
fn hits(props: &[Box2], gt: &[Box2], t: f32) -> (usize, usize) {
    recall(props, gt, t).unwrap_or((0, 0))
}

fn pct((a, b): (usize, usize)) -> String {
    if b == 0 { "-".into() } else { format!("{:.0}% ({a}/{b})", 100.0 * a as f64 / b as f64) }
}

/// Whether `g` is a solid object: of an evaluated class the sensor sees (not transparent,
/// not without depth).
fn is_solid(scene: &Scene, g: &GtBox) -> bool {
    scene.classes.get(g.class).is_some_and(|c| c.evaluated && !c.transparent)
}

/// The frame's solid ground truth.
fn solid(scene: &Scene, gt: &[GtBox]) -> Vec<Box2> {
    gt.iter().filter(|g| is_solid(scene, g)).map(|g| g.bbox).collect()
}

/// The frame's solid objects that no box of `props` matches at IoU `t`: each name with the
/// best IoU any box reached, so a researcher sees which objects were missed and by how far.
fn misses(scene: &Scene, gt: &[GtBox], props: &[Box2], t: f32) -> Vec<String> {
    gt.iter()
        .filter(|g| is_solid(scene, g))
        .filter_map(|g| {
            let best = props.iter().map(|b| b.iou(&g.bbox)).fold(0.0f32, f32::max);
            let name = scene.classes.get(g.class).map(|c| c.name.clone()).unwrap_or_default();
            (best < t).then(|| format!("{name} ({best:.2})"))
        })
        .collect()
}

/// Share of `n` points taken by some plane.
fn coverage(n: usize, planes: &[Plane]) -> f64 {
    let mut taken = vec![false; n];
    for p in planes {
        for &i in &p.inliers {
            if let Some(t) = taken.get_mut(i as usize) {
                *t = true;
            }
        }
    }
    taken.iter().filter(|t| **t).count() as f64 / n.max(1) as f64
}

/// Run the benchmark and print its tables.
pub fn bench_real(registry: &Registry, args: &RealBenchArgs) -> Result<()> {
    use countertop_runner::stages::{dataset, evaluation, poses, proposals};
    if !args.dir.is_dir() {
        bail!("--real {}: no such folder (an rgbd_folder dataset: frames and boxes.toml)", args.dir.display());
    }
    let over = format!("dataset={{ kind = \"rgbd_folder\", path = {:?} }}", args.dir.display().to_string());
    let overrides: Vec<String> = std::iter::once(over).chain(args.set.iter().cloned()).collect();
    let plan = countertop_runner::plan::Plan::build(registry, &args.experiment, overrides)?;
    let seed = plan.file.experiment.seed;
    let ctx = Context::new(seed);
    let budget = plan
        .methods
        .iter()
        .filter_map(|m| {
            let kind = m.resolved.get("kind")?.as_str()?;
            let t = m.resolved.get(kind)?;
            t.get("max_per_frame").or_else(|| t.get("budget_per_frame"))?.as_integer()
        })
        .max()
        .unwrap_or(1000) as usize;
    let planes = &plan.planes;
    let (kind, threshold) = crate::peers::plane_kind_and_threshold(&planes.resolved);
    // The frame cloud as single view makes it.
    let sv = plan.methods.iter().find(|m| m.resolved.get("kind").and_then(|k| k.as_str()) == Some("single_view"));
    let sv_param =
        |k: &str, d: f64| sv.and_then(|m| m.resolved.get("single_view")?.get(k)?.as_float()).unwrap_or(d) as f32;
    let fp = countertop_pipeline::fusion::FusionParams {
        voxel_size_m: sv_param("frame_voxel_size_m", 0.01),
        max_depth_m: sv_param("max_depth_m", 4.0),
        pixel_stride: 1,
    };
    let tmp = tempfile::tempdir().context("creating a temporary folder for the peers' data")?;
    let mut recall_rows = Vec::new();
    let mut plane_rows = Vec::new();
    let mut miss_rows = Vec::new();
    let mut pooled: Vec<((usize, usize), (usize, usize))> = vec![((0, 0), (0, 0)); plan.methods.len() + 2];
    for planned in &plan.scenes {
        let loaded = dataset::compute(&plan, planned, &ctx)?;
        let scene = poses::compute(&plan, &loaded.scene, &ctx)?.apply(&loaded.scene);
        eprintln!("{}: {} frame(s) ...", scene.name, scene.frames.len());
        let gt = evaluation::gt_per_frame(&scene, plan.file.evaluation.min_visible_fraction);
        // Seeded as `countertop run` seeds the scene's proposals stage, so the table is the
        // run's figures (the Hough detector's and the clusterers' draws depend on it).
        let stage_ctx = Context::new(countertop_runner::stages::stage_seed(plan.seed(), proposals::STAGE, planned));
        let mut sets: Vec<Vec<Vec<Proposal2d>>> = Vec::new();
        for m in &plan.methods {
            let fused = if m.resolved.get("kind").and_then(|k| k.as_str()) == Some("multi_view") {
                Some(countertop_runner::stages::fusion::compute(
                    &scene,
                    &countertop_runner::stages::fusion::params(&plan.file.fusion),
                    true,
                )?)
            } else {
                None
            };
            let set = proposals::compute(
                m,
                planes.plugin.as_ref(),
                plan.clusterer.plugin.as_ref(),
                &scene,
                fused.as_ref(),
                &stage_ctx,
            )?;
            sets.push(set.per_frame);
        }
        let images = scene.frames.iter().map(|f| f.load()).collect::<Result<Vec<_>, _>>()?;
        let cv = if args.skip_peers {
            Peer::Skipped
        } else {
            eprintln!("  OpenCV's selective search ...");
            let refs: Vec<&countertop_core::Rgb8Image> = images.iter().map(|i| &i.color).collect();
            match run_opencv(&python(), &refs) {
                Ok(r) => Peer::Ran(r),
                Err(PeerError::NotInstalled(m)) => Peer::NotInstalled(m),
                Err(PeerError::Failed(m)) => Peer::Failed(m),
            }
        };
        for (fi, frame) in scene.frames.iter().enumerate() {
            let truth = solid(&scene, &gt[fi]);
            let mut cells = Vec::new();
            let mut add = |k: usize, boxes: &[Box2]| {
                let (a, b) = (hits(boxes, &truth, 0.5), hits(boxes, &truth, 0.7));
                let p = &mut pooled[k];
                p.0 = (p.0.0 + a.0, p.0.1 + a.1);
                p.1 = (p.1.0 + b.0, p.1.1 + b.1);
                cells.push(format!("{} | {} | {}", pct(a), pct(b), boxes.len()));
            };
            for (k, set) in sets.iter().enumerate() {
                let boxes: Vec<Box2> = set[fi].iter().map(|p| p.bbox).collect();
                add(k, &boxes);
                let missed = misses(&scene, &gt[fi], &boxes, 0.5);
                if !missed.is_empty() {
                    let method = &plan.methods[k].name;
                    miss_rows.push(format!("| {} | {} | {method} | {} |", scene.name, frame.name, missed.join(", ")));
                }
            }
            match &cv {
                Peer::Ran(r) => {
                    let all = &r.per_image[fi].1;
                    add(plan.methods.len(), &all[..all.len().min(budget)]);
                    add(plan.methods.len() + 1, all);
                }
                other => {
                    cells.push(format!("{} | | ", other.describe()));
                    cells.push("- | - | -".into());
                }
            }
            recall_rows.push(format!("| {} | {} | {} | {} |", scene.name, frame.name, truth.len(), cells.join(" | ")));

            // Planes on this frame's own cloud.
            let cloud = countertop_pipeline::fusion::images_cloud(&images[fi], &frame.intrinsics, &fp);
            let (found, ours_s) = timed(|| planes.plugin.detect(&cloud, &stage_ctx));
            let found = found?;
            let ours = coverage(cloud.len(), &found);
            // Open3D's coverage, iterations, seconds and version (or why it did not run).
            let mut theirs = "- | - | - | -".to_string();
            if !args.skip_peers {
                // As many planes as ours found; one when ours found none, so a frame where our
                // detector finds nothing shows what one plane would have taken.
                let n_planes = found.len().max(1);
                let mut best: Option<(f64, u32, f64, String)> = None;
                for it in OPEN3D_SWEEP {
                    eprintln!("  Open3D planes, {it} iterations ...");
                    match open3d_planes(&cloud.positions_m, n_planes, threshold, it, seed, Some(1), tmp.path())? {
                        Peer::Ran(r) => {
                            let c = r.inliers().iter().filter(|t| **t).count() as f64 / cloud.len().max(1) as f64;
                            if best.as_ref().is_none_or(|b| c > b.0) {
                                best = Some((c, it, r.seconds, r.version.clone()));
                            }
                            if c >= ours {
                                break;
                            }
                        }
                        other => {
                            theirs = format!("Open3D: {} | - | - | -", other.describe());
                            break;
                        }
                    }
                }
                if let Some((c, it, s, v)) = best {
                    theirs = format!("{:.1}% | {it} | {s:.3} | {v}", 100.0 * c);
                }
            }
            plane_rows.push(format!(
                "| {} | {} | {} | {} | {:.1}% | {ours_s:.3} | {theirs} |",
                scene.name,
                frame.name,
                cloud.len(),
                found.len(),
                100.0 * ours
            ));
        }
    }
    let names: Vec<String> = plan
        .methods
        .iter()
        .map(|m| m.name.clone())
        .chain([format!("OpenCV SS, first {budget}"), "OpenCV SS, all boxes".into()])
        .collect();
    println!(
        "Proposals on the real annotated frames of {} ({}; solid objects: evaluated, not transparent, with depth; {})",
        args.dir.display(),
        std::iter::once(args.experiment.display().to_string())
            .chain(args.set.iter().map(|s| format!("--set {s}")))
            .collect::<Vec<_>>()
            .join(" "),
        crate::peers::build_profile()
    );
    let mut head = "| scene | frame | solid objects |".to_string();
    let mut rule = "|---|---|---|".to_string();
    for n in &names {
        head += &format!(" {n} @0.5 | @0.7 | boxes |");
        rule += "---|---|---|";
    }
    println!("{head}\n{rule}");
    for r in &recall_rows {
        println!("{r}");
    }
    let mut all = "| all | | |".to_string();
    for (a, b) in &pooled {
        all += &format!(" {} | {} | |", pct(*a), pct(*b));
    }
    println!("{all}");
    println!();
    if !miss_rows.is_empty() {
        println!("Solid objects missed at IoU 0.5 (in brackets: the best IoU any box of the method reached)");
        println!("| scene | frame | method | missed |");
        println!("|---|---|---|---|");
        for r in &miss_rows {
            println!("{r}");
        }
        println!();
    }
    println!(
        "Planes on each frame's own cloud ({:.0} mm voxels, depth to {} m): coverage = share of its points some plane took; Open3D segment_plane as many times as ours found planes (once where ours found none) at the same {:.1} cm, iterations swept until it reaches ours (the best it reached), one thread",
        1000.0 * fp.voxel_size_m,
        fp.max_depth_m,
        100.0 * threshold
    );
    println!(
        "| scene | frame | points | planes (`{kind}`) | ours coverage | ours s | Open3D coverage | iterations | Open3D s | Open3D |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for r in &plane_rows {
        println!("{r}");
    }
    Ok(())
}

/// The default experiment of `--real`: experiments/real/pcl.toml under the working directory.
pub fn default_experiment() -> PathBuf {
    Path::new("experiments/real/pcl.toml").to_path_buf()
}
