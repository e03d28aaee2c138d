//! results.json and results.md, built from the run's typed results (and nothing else).

use crate::detection::BaselineResult;
use crate::paper;
use crate::stages::StageRow;
use countertop_core::BIGBIRD_OBJECTS;
use countertop_pipeline::eval::RecallReport;
use serde::Serialize;
use std::collections::BTreeMap;

/// The version of `results.json`'s layout (bumped when a field changes meaning).
pub const RESULTS_SCHEMA_VERSION: u32 = 1;

/// One scene's row of results.json (the paper's Table 1, and what the stages noticed).
#[derive(Debug, Clone, Default, Serialize)]
pub struct SceneSummary {
    /// Its name in the run.
    pub name: String,
    /// Frames.
    pub frames: usize,
    /// Frames with a pose.
    pub registered_frames: usize,
    /// Annotated objects.
    pub objects: usize,
    /// Points of the fused cloud.
    pub fused_points: usize,
    /// Planes found (the most any multi-view method found; 0 without one: single-view methods
    /// find theirs frame by frame and keep none).
    pub planes: usize,
    /// 3D proposals per method that keeps a scene's (multi-view); single-view and 2D methods
    /// are not listed.
    pub proposals3d: BTreeMap<String, usize>,
    /// SfM scale estimate, for pose sources at an unknown scale.
    pub scale: Option<countertop_pipeline::scale::ScaleEstimate>,
    /// What the dataset loader found (file variants, calibration).
    pub loader_notes: Vec<String>,
    /// Frames without a pose, values worked around.
    pub warnings: Vec<String>,
}

/// results.json.
#[derive(Debug, Clone, Serialize)]
pub struct Results {
    /// [`RESULTS_SCHEMA_VERSION`].
    pub schema_version: u32,
    /// The experiment's name.
    pub experiment: String,
    /// Its description.
    pub description: String,
    /// Its seed.
    pub seed: u64,
    /// Whether it ran the file's reduced schedule (`--reduced`); absent when not.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub reduced: bool,
    /// The dataset (or datasets), as configured.
    pub dataset: serde_json::Value,
    /// The scenes.
    pub scenes: Vec<SceneSummary>,
    /// Recall per method (and dataset).
    pub proposals: BTreeMap<String, RecallReport>,
    /// AP per detection baseline.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub detection: Option<BTreeMap<String, BaselineResult>>,
    /// Seconds per stage kind, and in all.
    pub timings_secs: BTreeMap<String, f64>,
    /// Every stage and shard: its key, whether it came from the cache, its seconds.
    pub stages: Vec<StageRow>,
    /// Problems of the run itself (cache entries found corrupt or stale and recomputed).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |v| format!("{:.1}", 100.0 * v))
}

/// Whether a baseline's classes are the five categories of Washington RGB-D Scenes.
fn washington_baseline(b: &BaselineResult) -> bool {
    let Some(counts) = b.training_counts.first() else { return false };
    let mut names: Vec<&str> =
        counts.per_class.iter().map(|c| c.name.as_str()).filter(|n| *n != "background").collect();
    names.sort_unstable();
    let mut want: Vec<&str> = countertop_synth::washington::CATEGORIES.iter().map(|(n, _)| *n).collect();
    want.sort_unstable();
    names == want
}

/// The header of an AP table: `| baseline |`, a column per class, then `extra` columns.
fn ap_table_header(title: &str, classes: &[&str], extra: &[&str]) -> String {
    let mut s = format!("\n## {title}\n\n| baseline |");
    for n in classes.iter().chain(extra) {
        s += &format!(" {n} |");
    }
    s += "\n|---|";
    s += &"---|".repeat(classes.len() + extra.len());
    s + "\n"
}

/// Our row of an AP table: a baseline's AP per class (`classes` as named in its results), the
/// background's, the mAP, then `extra` cells.
fn ap_row(name: &str, b: &BaselineResult, classes: &[&str], extra: &[String]) -> String {
    let mut s = format!("| {name} (ours) |");
    for class in classes.iter().copied().chain(["background"]) {
        s += &format!(" {} |", pct(b.ap.get(class).copied()));
    }
    match (b.map, b.map_sd) {
        (Some(m), Some(sd)) => s += &format!(" {:.1} ± {:.1} |", 100.0 * m, 100.0 * sd),
        _ => s += &format!(" {} |", pct(b.map)),
    }
    for e in extra {
        s += &format!(" {e} |");
    }
    s + "\n"
}

/// The paper's row of a table: its values, then `tail` (the rest of the row's cells).
fn paper_row(name: &str, values: &[f64], tail: &str) -> String {
    let mut s = format!("| {name} (paper) |");
    for v in values {
        s += &format!(" {v:.1} |");
    }
    s + tail + "\n"
}

/// The paper's Table 4 (GMU Kitchens) beside ours.
fn table4_markdown(det: &BTreeMap<String, BaselineResult>) -> String {
    let mut s = ap_table_header(
        "Average precision, % (the paper's Table 4)",
        &paper::SHORT_NAMES,
        &["background", "mAP", "classifier", "frames scored"],
    );
    for (name, b) in det {
        s += &ap_row(name, b, &BIGBIRD_OBJECTS, &[b.classifier.clone(), b.test_frames.to_string()]);
        if let Some(row) = paper::table4_row(name) {
            s += &paper_row(name, row, " | |");
        }
    }
    s += "\nmAP is the mean over the objects and the background class, as the paper computes it.\n";
    s + &replicates_note(det)
}

/// For baselines run with several replicates: what the `±` means, and each replicate's mAP.
fn replicates_note(det: &BTreeMap<String, BaselineResult>) -> String {
    let mut s = String::new();
    for (name, b) in det.iter().filter(|(_, b)| !b.replicates.is_empty()) {
        if s.is_empty() {
            s += "\nWith replicates, the AP per class and the mAP are means over classifiers trained with \
                  different seeds on the same training sets, `±` the sample standard deviation of the mAP:\n\n";
        }
        let maps: Vec<String> = b.replicates.iter().map(|r| pct(r.map)).collect();
        s += &format!("- {name}: {} replicates, mAP {}\n", b.replicates.len(), maps.join(", "));
    }
    s
}

/// The paper's Table 5 (Washington RGB-D Scenes, Turntable) beside ours.
fn table5_markdown(det: &BTreeMap<String, BaselineResult>) -> String {
    let mut s = ap_table_header(
        "Average precision, % (the paper's Table 5: Washington RGB-D Scenes)",
        &paper::WASHINGTON_SHORT_NAMES,
        &["background", "mAP", "classifier", "training images", "frames scored"],
    );
    let categories: Vec<&str> = countertop_synth::washington::CATEGORIES.iter().map(|(c, _)| *c).collect();
    for (name, b) in det {
        let images: usize = b.training_counts.iter().map(|c| c.total).sum();
        s += &ap_row(name, b, &categories, &[b.classifier.clone(), images.to_string(), b.test_frames.to_string()]);
        if let Some(row) = paper::table5_row(name) {
            s += &paper_row(name, row, &format!(" AlexNet | {} | |", paper::TABLE5_TRAINING_IMAGES));
        }
    }
    s += "\nmAP is the mean over the five categories and the background class, as the paper computes it \
          (its 62.6 is the mean of its six values). The paper scores single-view proposals on WRGB-D Scenes.\n";
    for (name, b) in det {
        for c in &b.training_counts {
            if !c.views.is_empty() {
                let views: Vec<String> =
                    c.views.iter().map(|v| format!("{} {} of {}", v.name, v.used, v.found)).collect();
                s += &format!("\n- {name}: turntable views used: {}.", views.join(", "));
            }
            for note in &c.notes {
                s += &format!("\n- {name}: {note}.");
            }
        }
    }
    s + "\n" + &replicates_note(det)
}

/// results.md: the tables, with the paper's numbers beside ours.
pub fn results_markdown(r: &Results) -> String {
    let show = |d: &serde_json::Value| {
        d.as_object()
            .map(|o| {
                o.iter().filter(|(_, v)| !v.is_null()).map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(", ")
            })
            .unwrap_or_default()
    };
    let dataset = match r.dataset.as_array() {
        Some(many) => many.iter().map(|d| format!("({})", show(d))).collect::<Vec<_>>().join("; "),
        None => show(&r.dataset),
    };
    let mut s = format!("# {}\n\n{}\n\nSeed {}. Dataset: {dataset}.\n\n", r.experiment, r.description, r.seed);
    if r.reduced {
        s += "**The reduced schedule** (`--reduced`: the file's `experiment.reduced` overrides, a quick check \
              of the pipeline on fewer scenes, frames and iterations). Its figures are not comparable with \
              the paper's beside them, nor with a full run's.\n\n";
    }
    s += "## Scenes (the paper's Table 1)\n\n| scene | objects | frames | registered | 3D points | planes | 3D proposals |\n|---|---|---|---|---|---|---|\n";
    for sc in &r.scenes {
        // Without a multi-view method, planes and cuboids are made frame by frame and not kept.
        let (planes, cuboids) = if sc.proposals3d.is_empty() {
            ("– (per frame)".to_string(), "– (per frame, not kept)".to_string())
        } else {
            (
                sc.planes.to_string(),
                sc.proposals3d.iter().map(|(m, n)| format!("{m}: {n}")).collect::<Vec<_>>().join(", "),
            )
        };
        s += &format!(
            "| {} | {} | {} | {} | {} | {planes} | {cuboids} |\n",
            sc.name, sc.objects, sc.frames, sc.registered_frames, sc.fused_points,
        );
    }
    if r.proposals.values().any(RecallReport::has_ground_truth) && !r.proposals.values().any(paper_objects) {
        s += &own_objects_markdown(&r.proposals);
    } else {
        s += &table2_markdown(&r.proposals);
    }
    s += "## Recall / proposals per frame (the paper's Table 3)\n\n| method | recall at IoU 0.5, % | proposals per frame |\n|---|---|---|\n";
    for (method, rep) in &r.proposals {
        s += &format!("| {method} (ours) | {} | {:.0} |\n", pct(rep.recall("avg")), rep.proposals_per_frame);
    }
    s +=
        "| single_view on WRGB-D Scenes (paper) | 89.3 | 17 |\n| single_view on the kitchens (paper) | 62.4 | 2989 |\n";
    // Detection on the five Washington categories: the paper's Table 5, else its Table 4.
    if let Some(det) = r.detection.as_ref().filter(|d| !d.is_empty()) {
        s += &if det.values().all(washington_baseline) { table5_markdown(det) } else { table4_markdown(det) };
    }
    s += "\n## Timings (s)\n\n";
    for (k, v) in &r.timings_secs {
        s += &format!("- {k}: {v:.2}\n");
    }
    s
}

/// Seconds per kind of stage (`dataset`, `poses`, `fusion`, `proposals_{method}`,
/// `detection`), from the `stages` table.
fn timings(stages: &[StageRow]) -> BTreeMap<String, f64> {
    let mut t: BTreeMap<String, f64> = BTreeMap::new();
    for s in stages {
        let kind = match s.stage.as_str() {
            "proposals" => format!("proposals_{}", s.shard.split('/').next().unwrap_or("")),
            "detection_training" | "detection_scoring" => "detection".into(),
            "evaluation" => continue,
            other => other.to_string(),
        };
        *t.entry(kind).or_insert(0.0) += s.seconds;
    }
    t
}

/// The `stages` section of results.md: per stage, shards computed and loaded, seconds.
fn stages_markdown(stages: &[StageRow]) -> String {
    let mut per: BTreeMap<&str, (usize, usize, f64)> = BTreeMap::new();
    let mut order: Vec<&str> = Vec::new();
    for s in stages {
        if !per.contains_key(s.stage.as_str()) {
            order.push(&s.stage);
        }
        let e = per.entry(&s.stage).or_insert((0, 0, 0.0));
        if s.loaded {
            e.1 += 1;
        } else {
            e.0 += 1;
        }
        e.2 += s.seconds;
    }
    let mut md = "\n## Stages (results.json's `stages` has every shard and its key)\n\n| stage | computed | loaded from the cache | seconds |\n|---|---|---|---|\n".to_string();
    for k in order {
        let (c, l, sec) = per[k];
        md += &format!("| {k} | {c} | {l} | {sec:.1} |\n");
    }
    md
}

/// Write results.json, results.md, gt_matches.csv and the recall figure, and log the recall
/// curves, the figure and the summary into the run's recording. Returns results.json.
#[allow(clippy::too_many_arguments)]
pub fn write(
    rc: &crate::stages::RunCtx,
    plan: &crate::plan::Plan,
    dir: &crate::rundir::RunDir,
    runs: Vec<crate::stages::scene::SceneRun>,
    recall: Vec<countertop_pipeline::eval::RecallAccumulator>,
    matches_csv: &str,
    detection: Option<BTreeMap<String, BaselineResult>>,
    started: std::time::Instant,
) -> anyhow::Result<serde_json::Value> {
    use crate::experiment::RECALL_PLOT;
    use countertop_record::{paths, timeline};
    let rec = rc.rec().ok_or_else(|| anyhow::anyhow!("the report needs the run's recording"))?;
    let n_datasets = plan.datasets.len();
    let mut proposals = BTreeMap::new();
    for (k, acc) in recall.iter().enumerate() {
        let name = plan.result_name(k / n_datasets, k % n_datasets);
        let report = acc.report();
        for (iou, r) in &report.recall_vs_iou {
            rec.scalar(&paths::plot(RECALL_PLOT, &name), timeline::IOU_PERCENT, (iou * 100.0).round() as i64, *r)?;
        }
        rec.series_name(&paths::plot(RECALL_PLOT, &name), &name)?;
        proposals.insert(name, report);
    }
    let png = dir.file(&format!("{RECALL_PLOT}.png"));
    crate::plot::recall_vs_iou(
        &png,
        &proposals.iter().map(|(k, v)| (k.clone(), v.recall_vs_iou.clone())).collect::<Vec<_>>(),
    )?;
    rec.png(&paths::figure(RECALL_PLOT), &png)?;
    let mut timings_secs = timings(&rc.stages);
    timings_secs.insert("total".into(), started.elapsed().as_secs_f64());
    let dataset = match plan.datasets.as_slice() {
        [one] if !plan.file.dataset.is_array() => one.summary(),
        many => serde_json::Value::Array(many.iter().map(|d| d.summary()).collect()),
    };
    let results = Results {
        schema_version: RESULTS_SCHEMA_VERSION,
        experiment: plan.file.experiment.name.clone(),
        description: plan.file.experiment.description.clone(),
        seed: plan.seed(),
        reduced: plan.reduced,
        dataset,
        scenes: runs.into_iter().map(|r| r.summary).collect(),
        proposals,
        detection,
        timings_secs,
        stages: rc.stages.clone(),
        warnings: rc.warnings.clone(),
    };
    let json = serde_json::to_value(&results)?;
    crate::rundir::write_file(&dir.file("gt_matches.csv"), matches_csv.as_bytes())?;
    crate::rundir::write_file(&dir.file("results.json"), serde_json::to_string_pretty(&json)?.as_bytes())?;
    let md = results_markdown(&results) + &stages_markdown(&results.stages);
    crate::rundir::write_file(&dir.file("results.md"), md.as_bytes())?;
    rec.markdown(paths::SUMMARY, &md)?;
    Ok(json)
}

/// Whether a report's ground truth has any of the paper's eleven products (the built-in
/// benchmark, GMU Kitchens), so that the paper's Table 2 columns apply.
pub fn paper_objects(rep: &RecallReport) -> bool {
    rep.gt_boxes.keys().any(|k| BIGBIRD_OBJECTS.contains(&k.as_str()))
}

/// The paper's Table 2: recall per product, with the paper's row under each of ours.
fn table2_markdown(proposals: &BTreeMap<String, RecallReport>) -> String {
    let mut s = String::from("\n## Proposal recall at IoU 0.5, % (the paper's Table 2)\n\n| method |");
    for n in paper::SHORT_NAMES {
        s += &format!(" {n} |");
    }
    s += " avg | w/o coca cola | proposals/frame |\n|---|";
    s += &"---|".repeat(14);
    s += "\n";
    for (method, rep) in proposals {
        s += &format!("| {method} (ours) |");
        for name in BIGBIRD_OBJECTS {
            s += &format!(" {} |", pct(rep.recall(name)));
        }
        s += &format!(
            " {} | {} | {:.0} |\n",
            pct(rep.recall("avg")),
            pct(rep.recall("avg_without_transparent")),
            rep.proposals_per_frame
        );
        if let Some(row) = paper::table2_row(method) {
            s += &format!("| {method} (paper) |");
            for v in row {
                s += &format!(" {v:.1} |");
            }
            s += " ~3000 |\n";
        }
    }
    s += "\n– : no ground-truth box of that object in these scenes.\n";
    let without: Vec<&str> =
        proposals.iter().filter(|(_, rep)| !rep.has_ground_truth()).map(|(m, _)| m.as_str()).collect();
    if !without.is_empty() {
        s += &format!(
            "\n**No ground truth** for {}: the dataset has no boxes of evaluated objects, so there is no recall (n/a, `null` in results.json), not 0%.\n",
            without.join(", ")
        );
    }
    s += "\n";
    s
}

/// A dataset's own objects (a folder of one's frames, PCL's): the means, then recall per
/// object and method. "Solid" leaves out what the sensor sees no depth on (transparent, too
/// close, too thin); flat objects are not evaluated at all.
fn own_objects_markdown(proposals: &BTreeMap<String, RecallReport>) -> String {
    let mut s = String::from(
        "\n## Proposal recall, % (the dataset's own objects)\n\n| method | recall@0.5 | solid objects @0.5 | recall@0.7 | \
         ground-truth boxes | proposals/frame |\n|---|---|---|---|---|---|\n",
    );
    let at = |rep: &RecallReport, t: f64| rep.recall_vs_iou.iter().find(|(x, _)| (x - t).abs() < 1e-6).map(|(_, r)| *r);
    for (method, rep) in proposals {
        s += &format!(
            "| {method} | {} | {} | {} | {} | {:.0} |\n",
            pct(rep.recall("avg")),
            pct(rep.recall("avg_without_transparent")),
            pct(at(rep, 0.7)),
            rep.gt_boxes.values().sum::<usize>(),
            rep.proposals_per_frame
        );
    }
    let objects: std::collections::BTreeSet<&String> = proposals.values().flat_map(|r| r.gt_boxes.keys()).collect();
    s += "\nRecall at IoU 0.5 per object, %:\n\n| object | boxes |";
    for m in proposals.keys() {
        s += &format!(" {m} |");
    }
    s += "\n|---|---|";
    s += &"---|".repeat(proposals.len());
    s += "\n";
    for o in objects {
        let boxes = proposals.values().find_map(|r| r.gt_boxes.get(o)).copied().unwrap_or(0);
        s += &format!("| {o} | {boxes} |");
        for rep in proposals.values() {
            s += &format!(" {} |", pct(rep.recall(o)));
        }
        s += "\n";
    }
    s += "\n";
    s
}
