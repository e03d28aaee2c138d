//! `countertop bench scale`: how the multi-view proposals grow with the fused cloud's size.
//!
//! One `small` kitchen is rendered once and fused from every pixel (pixel stride 1) at a
//! series of voxel sizes, from 2 cm (about 100k points) down to 1 mm (about 10 M, the density
//! of the paper's real kitchens: 5.7 to 13.7 M points each). Every cloud is the same kitchen,
//! denser. On each, the experiment file's `[planes]`, `[clusterer]` and `[proposals]` run as a
//! run would (the generator's `propose`, projection into all of the kitchen's frames
//! included): seconds, the plane detector's share of them, peak resident memory, 3D proposals,
//! proposals per frame and recall at IoU 0.5. Beside it, up to `--unthinned-max-points`, the
//! same generator with `working_voxel_m = 0`, on the fused cloud as it is. The last row is
//! each column's growth exponent: the slope of a least-squares line through log(seconds)
//! against log(points).

use crate::bench_proposals::{FusedKitchen, fused_kitchen};
use crate::peers::growth_exponent;
use anyhow::{Result, bail};
use countertop_pipeline::fusion::{FusionParams, fuse, thin};
use countertop_traits::{Context, ProposalInput, Registry};
use std::path::PathBuf;
use std::time::Instant;

/// Options of `countertop bench scale`.
#[derive(Debug, Clone)]
pub struct ScaleBenchArgs {
    /// Fusion voxel sizes (millimetres), one cloud each.
    pub voxels_mm: Vec<f64>,
    /// Which `small` kitchen.
    pub scene: usize,
    /// The experiment file whose `[planes]`, `[clusterer]`, `[proposals]` and `[evaluation]`
    /// are used (its `[fusion]`'s depth limit too; the voxel and stride are the bench's).
    pub experiment: PathBuf,
    /// The generator is also run with `working_voxel_m = 0` (on the fused cloud as it is) on
    /// clouds up to this many points.
    pub unthinned_max_points: usize,
}

/// One size's measurements.
struct Row {
    voxel_mm: f64,
    points: usize,
    fusion_s: f64,
    working: usize,
    thin_s: f64,
    ours: Measured,
    unthinned: Option<Measured>,
}

/// One generator's run on one cloud.
struct Measured {
    seconds: f64,
    peak_mb: Option<f64>,
    planes: usize,
    proposals3d: usize,
    per_frame: f64,
    recall: f64,
}

/// Resets the process's peak resident memory (`VmHWM`) so the next reading is the peak
/// since now (Linux 4.0+: writing 5 to /proc/self/clear_refs). `false` where that is not
/// possible; the column then says so.
fn reset_peak_memory() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// The peak resident memory since the last reset, in MB (`VmHWM` of /proc/self/status).
fn peak_memory_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Run the benchmark and print its table.
pub fn bench_scale(registry: &Registry, args: &ScaleBenchArgs) -> Result<()> {
    use countertop_runner::stages::evaluation;
    if args.voxels_mm.is_empty() || args.voxels_mm.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
        bail!("--voxels-mm: give positive voxel sizes in millimetres, e.g. 20,10,5,2.5,1");
    }
    let FusedKitchen { plan, scene, fusion: (fp, _), seed, .. } =
        fused_kitchen(registry, &args.experiment, args.scene)?;
    let file = &plan.file;
    let ctx = Context::new(seed);
    let (planes, clusterer, method) = (&plan.planes, &plan.clusterer, &plan.methods[0]);
    let kind = method.resolved.get("kind").and_then(|k| k.as_str()).unwrap_or("?").to_string();
    // The resolved parameters are in the subtable named after the kind.
    let params = method.resolved.get(&kind).and_then(|t| t.as_table());
    let working_voxel_m = params.and_then(|t| t.get("working_voxel_m")).and_then(|v| v.as_float());
    // The same generator on the fused cloud as it is.
    let unthinned = match working_voxel_m {
        Some(w) if w > 0.0 => {
            let mut t = method.resolved.clone();
            if let Some(toml::Value::Table(p)) = t.get_mut(&kind) {
                p.insert("working_voxel_m".into(), toml::Value::Float(0.0));
            }
            Some(registry.proposal_generators.build("proposals", &toml::Value::Table(t))?.plugin)
        }
        _ => None,
    };
    let gt = evaluation::gt_per_frame(&scene, file.evaluation.min_visible_fraction);
    let can_reset = reset_peak_memory();
    let measure = |generator: &dyn countertop_traits::ProposalGenerator,
                   cloud: &countertop_core::PointCloud|
     -> Result<Measured> {
        reset_peak_memory();
        let t = Instant::now();
        let set = generator.propose(
            &ProposalInput {
                scene: &scene,
                fused_in_world: Some(cloud),
                plane_detector: planes.plugin.as_ref(),
                clusterer: clusterer.plugin.as_ref(),
            },
            &ctx,
        )?;
        let seconds = t.elapsed().as_secs_f64();
        let peak_mb = if can_reset { peak_memory_mb() } else { None };
        let report = evaluation::compute(&scene, &gt, &set.per_frame, &method.name).recall.report();
        Ok(Measured {
            seconds,
            peak_mb,
            planes: set.planes.len(),
            proposals3d: set.proposals3d.len(),
            per_frame: report.proposals_per_frame,
            recall: report.recall("avg").unwrap_or(f64::NAN),
        })
    };
    let mut rows = Vec::new();
    for &voxel_mm in &args.voxels_mm {
        let params = FusionParams { voxel_size_m: (voxel_mm / 1000.0) as f32, pixel_stride: 1, ..fp };
        let t = Instant::now();
        let (cloud, _) = fuse(&scene.frames, &params, |_| {})?;
        let fusion_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let working = working_voxel_m.map_or(cloud.len(), |w| thin(&cloud, w as f32).len());
        let thin_s = t.elapsed().as_secs_f64();
        eprintln!("{voxel_mm} mm voxels: {} points ({working} to work on); {kind} ...", cloud.len());
        let ours = measure(method.plugin.as_ref(), &cloud)?;
        eprintln!("  {} 3D proposals in {:.1} s", ours.proposals3d, ours.seconds);
        let unthinned = match &unthinned {
            Some(g) if cloud.len() <= args.unthinned_max_points && working < cloud.len() => {
                eprintln!("  the same on the cloud as it is ...");
                Some(measure(g.as_ref(), &cloud)?)
            }
            _ => None,
        };
        rows.push(Row { voxel_mm, points: cloud.len(), fusion_s, working, thin_s, ours, unthinned });
    }

    let threads = rayon::current_num_threads();
    println!(
        "`{kind}` on one kitchen fused ever denser ({}, small preset, seed {seed}, {} frames of 640x360, every pixel; {}: working_voxel_m = {}; {threads} threads; {})",
        scene.name,
        scene.frames.len(),
        args.experiment.display(),
        working_voxel_m.map_or("-".into(), |w| format!("{w}")),
        crate::peers::build_profile(),
    );
    println!();
    println!(
        "| fusion voxel | fused points | fusion s | working points | thinning s | proposals s (planes, clusters, cuboids, projection) | peak memory | planes | 3D proposals | per frame | recall@0.5 | the cloud as it is (working_voxel_m = 0): s, peak memory, per frame, recall@0.5 |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mb = |m: Option<f64>| m.map_or("-".into(), |m| format!("{m:.0} MB"));
    for r in &rows {
        let o = &r.ours;
        println!(
            "| {} mm | {} | {:.2} | {} | {:.2} | {:.2} | {} | {} | {} | {:.0} | {:.1}% | {} |",
            r.voxel_mm,
            r.points,
            r.fusion_s,
            r.working,
            r.thin_s,
            o.seconds,
            mb(o.peak_mb),
            o.planes,
            o.proposals3d,
            o.per_frame,
            100.0 * o.recall,
            match &r.unthinned {
                Some(u) =>
                    format!("{:.2} s, {}, {:.0}, {:.1}%", u.seconds, mb(u.peak_mb), u.per_frame, 100.0 * u.recall),
                None if r.working == r.points => "(the same cloud)".into(),
                None => "-".into(),
            },
        );
    }
    let slope = |f: &dyn Fn(&Row) -> Option<f64>| {
        let pts: Vec<(f64, f64)> = rows.iter().filter_map(|r| Some((r.points as f64, f(r)?))).collect();
        growth_exponent(&pts).map_or("-".into(), |e| format!("N^{e:.2}"))
    };
    println!(
        "| growth (log-log slope) | | {} | | | {} | {} | | | | | {} |",
        slope(&|r| Some(r.fusion_s)),
        slope(&|r| Some(r.ours.seconds)),
        slope(&|r| r.ours.peak_mb),
        slope(&|r| r.unthinned.as_ref().map(|u| u.seconds).or((r.working == r.points).then_some(r.ours.seconds))),
    );
    if !can_reset {
        println!();
        println!("(Peak memory needs Linux's /proc/self/clear_refs; it could not be reset here.)");
    }
    Ok(())
}
