//! `countertop reproduce`: the paper's tables in one command. Each table's experiment file is
//! run (through the stage cache, so a second call loads what the first computed), and one
//! report is written beside the runs: every table with the paper's figures beside ours, each of
//! the paper's findings with whether it holds here and by how much, the recall-vs-IoU figures,
//! AP per class, the settings and versions. As Markdown (`report.md`) and as a self-contained
//! HTML page (`report.html`: figures embedded, no network).

use anyhow::{Context as _, Result, bail};
use base64::Engine as _;
use countertop_runner::{CacheChoice, RunOptions};
use countertop_traits::Registry;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// What `reproduce` is given.
#[derive(Debug, Clone)]
pub struct ReproduceArgs {
    /// The paper's tables to reproduce (1 to 5).
    pub tables: Vec<u32>,
    /// The built-in benchmark's preset for every table (`tiny`, `small`, `paper`); `None`: each
    /// file's own.
    pub preset: Option<String>,
    /// Each file's reduced schedule.
    pub reduced: bool,
    /// The report's folder.
    pub out: Option<PathBuf>,
    /// Where the paper's experiment files are.
    pub experiments: PathBuf,
    /// The stage cache.
    pub cache: CacheChoice,
    /// No progress.
    pub quiet: bool,
}

/// The marker of a folder `reproduce` made (its arguments, so that a second call with the same
/// ones continues it and another command does not mix into it).
const MARKER: &str = ".countertop-reproduce.json";

/// The experiment files, and which tables each gives (Table 1 is the Table 2 run's scenes).
const FILES: [(&str, &[u32]); 4] = [
    ("table2_proposals", &[1, 2]),
    ("table3_easy_vs_kitchen", &[3]),
    ("table4_detection", &[4]),
    ("table5_easy_turntable", &[5]),
];

/// The paper's Table 1: scene, objects, frames, 3D points (millions).
const PAPER_TABLE1: [(u32, u32, u32, f64); 9] = [
    (1, 16, 880, 13.5),
    (2, 14, 728, 13.7),
    (3, 12, 763, 9.7),
    (4, 12, 714, 5.7),
    (5, 15, 1316, 11.6),
    (6, 15, 451, 7.7),
    (7, 11, 740, 13.2),
    (8, 10, 398, 13.5),
    (9, 13, 745, 8.3),
];

/// One finished run of an experiment file.
#[derive(Debug)]
struct TableRun {
    file: &'static str,
    dir: PathBuf,
    results: Value,
    markdown: String,
    seconds: f64,
}

/// Parse `--tables 1,2,5`.
pub fn parse_tables(arg: &str) -> Result<Vec<u32>> {
    let mut t = Vec::new();
    for part in arg.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        match part.parse::<u32>() {
            Ok(n @ 1..=5) => t.push(n),
            _ => bail!(
                "--tables {arg:?}: {part:?} is not a table of the paper; expected numbers from 1 to 5, e.g. 1,2,4"
            ),
        }
    }
    if t.is_empty() {
        bail!("--tables {arg:?}: expected numbers from 1 to 5, e.g. 1,2,4");
    }
    t.sort_unstable();
    t.dedup();
    Ok(t)
}

fn marker_text(a: &ReproduceArgs) -> String {
    serde_json::json!({
        "tables": a.tables,
        "preset": a.preset,
        "reduced": a.reduced,
        "experiments": a.experiments.display().to_string(),
    })
    .to_string()
}

/// Run `countertop reproduce`; returns the report's folder.
pub fn reproduce(registry: &Registry, a: &ReproduceArgs) -> Result<PathBuf> {
    if let Some(p) = &a.preset {
        crate::parse_preset(p)?;
    }
    let files: Vec<(&'static str, PathBuf)> = FILES
        .iter()
        .filter(|(_, tables)| tables.iter().any(|t| a.tables.contains(t)))
        .map(|(f, _)| (*f, a.experiments.join(format!("{f}.toml"))))
        .collect();
    for (_, p) in &files {
        if !p.is_file() {
            bail!(
                "{}: no such experiment file; run from the countertop checkout, or give --experiments DIR (the folder of the paper's experiment files)",
                p.display()
            );
        }
    }
    let out = a.out.clone().unwrap_or_else(|| {
        PathBuf::from("recordings/reproduce").join(chrono::Local::now().format("%Y%m%d-%H%M%S").to_string())
    });
    // A folder this command made with the same arguments is continued; anything else there is
    // never touched.
    let marker = out.join(MARKER);
    if out.exists() && std::fs::read_dir(&out).with_context(|| format!("reading {}", out.display()))?.next().is_some() {
        match std::fs::read_to_string(&marker) {
            Ok(m) if m == marker_text(a) => {}
            Ok(m) => bail!("{}: made by another reproduce command ({m}); choose another --out", out.display()),
            Err(_) => bail!("{}: already exists and is not empty; choose another --out", out.display()),
        }
    }
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    std::fs::write(&marker, marker_text(a)).with_context(|| format!("writing {}", marker.display()))?;

    let started = std::time::Instant::now();
    let mut runs = Vec::new();
    for (file, path) in &files {
        let dir = out.join(file);
        let t = std::time::Instant::now();
        if !dir.join("results.json").is_file() {
            let mut overrides = Vec::new();
            if let Some(p) = &a.preset {
                // Table 3 has two datasets ([[dataset]]).
                let key = if *file == "table3_easy_vs_kitchen" { "dataset.*.preset" } else { "dataset.preset" };
                overrides.push(format!("{key}={p}"));
            }
            if !a.quiet {
                eprintln!("reproduce: {} ...", path.display());
            }
            let opts = RunOptions {
                overrides,
                out: Some(dir.clone()),
                command_line: std::env::args().collect(),
                quiet: a.quiet,
                reduced: a.reduced,
                cache: a.cache.clone(),
                wait: false,
                viewer: None,
            };
            countertop_runner::run(registry, path, &opts).with_context(|| format!("reproduce: {}", path.display()))?;
        }
        let text = std::fs::read_to_string(dir.join("results.json"))
            .with_context(|| format!("reading {}", dir.join("results.json").display()))?;
        let results: Value = serde_json::from_str(&text)?;
        let markdown = std::fs::read_to_string(dir.join("results.md")).unwrap_or_default();
        runs.push(TableRun { file, dir, results, markdown, seconds: t.elapsed().as_secs_f64() });
    }
    figures(&out, &runs)?;
    let md = report_markdown(a, &out, &runs, started.elapsed().as_secs_f64());
    write_atomically(&out.join("report.md"), md.as_bytes())?;
    let html = report_html(&md, &out)?;
    write_atomically(&out.join("report.html"), html.as_bytes())?;
    Ok(out)
}

/// Written beside, then renamed: an interrupted write never leaves half a report.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("moving {} to {}", tmp.display(), path.display()))
}

fn f(v: Option<&Value>) -> Option<f64> {
    v.and_then(Value::as_f64)
}

fn recall(r: &TableRun, method: &str) -> Option<f64> {
    f(r.results.pointer(&format!("/proposals/{method}/recall_at_0.5/avg")))
}

fn map(r: &TableRun, baseline: &str) -> Option<f64> {
    f(r.results.pointer(&format!("/detection/{baseline}/map")))
}

/// One of the paper's findings: `ours` and `paper` are the margins (points) by which it holds.
struct Finding {
    claim: String,
    ours: Option<f64>,
    paper: f64,
    figures: String,
}

impl Finding {
    fn line(&self) -> String {
        match self.ours {
            Some(m) if m > 0.0 => format!(
                "- **Holds**: {} — here by {m:.1} points (the paper: {:.1}). {}\n",
                self.claim, self.paper, self.figures
            ),
            Some(m) => format!(
                "- **Does not hold here**: {} — here {:.1} points the other way (the paper: {:.1} in its favour). {}\n",
                self.claim, -m, self.paper, self.figures
            ),
            None => format!("- **Not measured**: {} (its table was not run).\n", self.claim),
        }
    }
}

fn findings(runs: &[TableRun]) -> Vec<Finding> {
    use countertop_runner::paper;
    let run = |file: &str| runs.iter().find(|r| r.file == file);
    let pct = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{:.1}%", 100.0 * v));
    // The paper's figures, from the tables results.md uses (average recall; mAP).
    let recall_paper = |m: &str| paper::table2_row(m).map_or(f64::NAN, |r| r[11]);
    let map_paper = |b: &str| paper::table4_row(b).map_or(f64::NAN, |r| r[12]);
    let (p_mv, p_sv, p_easy) = (recall_paper("multi_view"), recall_paper("single_view"), paper::TABLE3_EASY_RECALL);
    let (p_cnn, p_tb, p_t) = (map_paper("cnn_scene_folds"), map_paper("turntable_background"), map_paper("turntable"));
    let p_t5 = paper::table5_row("turntable").map_or(f64::NAN, |r| r[6]);
    let mut out = Vec::new();
    if let Some(t2) = run("table2_proposals") {
        let (mv, sv) = (recall(t2, "multi_view"), recall(t2, "single_view"));
        out.push(Finding {
            claim: "multi-view 3D proposals recall more than single-view ones (Table 2)".into(),
            ours: mv.zip(sv).map(|(m, s)| 100.0 * (m - s)),
            paper: p_mv - p_sv,
            figures: format!(
                "Recall at IoU 0.5: multi-view {}, single-view {} (the paper: {p_mv:.1}%, {p_sv:.1}%).",
                pct(mv),
                pct(sv)
            ),
        });
    }
    if let Some(t3) = run("table3_easy_vs_kitchen") {
        let (easy, kitchens) = (recall(t3, "single_view_easy"), recall(t3, "single_view_kitchens"));
        out.push(Finding {
            claim: "single-view proposals do better on the easy table-top scenes than on the kitchens (Table 3)".into(),
            ours: easy.zip(kitchens).map(|(e, k)| 100.0 * (e - k)),
            paper: p_easy - p_sv,
            figures: format!(
                "Recall at IoU 0.5: easy scenes {}, kitchens {} (the paper: {p_easy:.1}%, {p_sv:.1}%).",
                pct(easy),
                pct(kitchens)
            ),
        });
    }
    if let Some(t4) = run("table4_detection") {
        let (t, tb, cnn) = (map(t4, "turntable"), map(t4, "turntable_background"), map(t4, "cnn_scene_folds"));
        let figures = format!(
            "mAP: CNN Scene Folds {}, Turntable Background {}, Turntable {} (the paper: {p_cnn:.1}, {p_tb:.1}, {p_t:.1}).",
            pct(cnn),
            pct(tb),
            pct(t)
        );
        out.push(Finding {
            claim: "CNN Scene Folds detects better than Turntable Background (Table 4)".into(),
            ours: cnn.zip(tb).map(|(c, b)| 100.0 * (c - b)),
            paper: p_cnn - p_tb,
            figures: figures.clone(),
        });
        out.push(Finding {
            claim: "Turntable Background detects better than Turntable (Table 4)".into(),
            ours: tb.zip(t).map(|(b, t)| 100.0 * (b - t)),
            paper: p_tb - p_t,
            figures,
        });
        if let Some(t5) = run("table5_easy_turntable") {
            let easy = map(t5, "turntable");
            out.push(Finding {
                claim: "the Turntable baseline detects better on the easy scenes than on the kitchens (Tables 5 and 4)"
                    .into(),
                ours: easy.zip(t).map(|(e, k)| 100.0 * (e - k)),
                paper: p_t5 - p_t,
                figures: format!(
                    "mAP: easy scenes {}, kitchens {} (the paper: {p_t5:.1}, {p_t:.1}).",
                    pct(easy),
                    pct(t)
                ),
            });
        }
    }
    out
}

/// A run's results.md without its title, run line and timing and stage tables, headings one
/// level down.
fn tables_of(markdown: &str) -> String {
    let mut out = String::new();
    let mut keep = false;
    for line in markdown.lines() {
        if let Some(h) = line.strip_prefix("## ") {
            keep = !(h.starts_with("Timings") || h.starts_with("Stages"));
            if keep {
                out += &format!("### {h}\n");
            }
            continue;
        }
        if keep {
            out += line;
            out.push('\n');
        }
    }
    out
}

/// The report's own figures (under `figures/`): recall against proposals per frame across
/// the methods of Tables 2 and 3 with the paper's, and AP per class for Tables 4 and 5.
fn figures(out: &Path, runs: &[TableRun]) -> Result<()> {
    use countertop_runner::{paper, plot};
    let dir = out.join("figures");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut points = Vec::new();
    for r in runs.iter().filter(|r| matches!(r.file, "table2_proposals" | "table3_easy_vs_kitchen")) {
        let table = if r.file == "table2_proposals" { "Table 2" } else { "Table 3" };
        for (method, m) in r.results.get("proposals").and_then(Value::as_object).into_iter().flatten() {
            let (Some(recall), Some(ppf)) = (f(m.pointer("/recall_at_0.5/avg")), f(m.get("proposals_per_frame")))
            else {
                continue;
            };
            points.push(plot::MethodPoint {
                label: format!("{method} ({table})"),
                proposals_per_frame: ppf,
                recall,
                paper: false,
            });
        }
    }
    if !points.is_empty() {
        for (method, row) in paper::TABLE2 {
            points.push(plot::MethodPoint {
                label: format!("{method} (the paper, Table 2)"),
                proposals_per_frame: paper::TABLE2_PROPOSALS_PER_FRAME,
                recall: row[11] / 100.0,
                paper: true,
            });
        }
        points.push(plot::MethodPoint {
            label: "single_view, easy scenes (the paper, Table 3)".into(),
            proposals_per_frame: paper::TABLE3_PROPOSALS_PER_FRAME.0,
            recall: paper::TABLE3_EASY_RECALL / 100.0,
            paper: true,
        });
        plot::recall_vs_proposals(&dir.join("recall_vs_proposals.png"), &points)?;
    }
    for (file, name) in [("table4_detection", "table4"), ("table5_easy_turntable", "table5")] {
        let Some(r) = runs.iter().find(|r| r.file == file) else { continue };
        let Some(det) = r.results.get("detection").and_then(Value::as_object) else { continue };
        // Classes in the order of the first baseline's AP table, the background last.
        let mut classes: Vec<String> = det
            .values()
            .next()
            .and_then(|b| b.get("ap"))
            .and_then(Value::as_object)
            .map(|ap| ap.keys().filter(|k| *k != "background").cloned().collect())
            .unwrap_or_default();
        let order = |c: &String| countertop_core::BIGBIRD_OBJECTS.iter().position(|o| o == c).unwrap_or(usize::MAX);
        classes.sort_by_key(order);
        classes.push("background".into());
        let shown: Vec<String> = classes
            .iter()
            .map(|c| match countertop_core::BIGBIRD_OBJECTS.iter().position(|o| o == c) {
                Some(k) => paper::SHORT_NAMES[k].to_string(),
                None => c.replace('_', " "),
            })
            .collect();
        let series: Vec<(String, Vec<Option<f64>>)> = det
            .iter()
            .map(|(b, v)| (b.clone(), classes.iter().map(|c| f(v.pointer(&format!("/ap/{c}")))).collect()))
            .collect();
        let title = if name == "table4" { "AP per class, Table 4" } else { "AP per class, Table 5" };
        plot::ap_per_class(&dir.join(format!("ap_per_class_{name}.png")), title, &shown, &series)?;
    }
    Ok(())
}

/// The machine: its CPU model (Linux's /proc/cpuinfo), cores and OS.
fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, m)| m.trim().to_string())
        })
        .unwrap_or_else(|| "an unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{cpu}, {cores} cores, {} {}", std::env::consts::OS, std::env::consts::ARCH)
}

/// The command line as typed (the program named `countertop`).
fn command_line() -> String {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    args.insert(0, "countertop".into());
    args.join(" ")
}

fn report_markdown(a: &ReproduceArgs, out: &Path, runs: &[TableRun], seconds: f64) -> String {
    let first = runs.first();
    let env: Option<Value> = first
        .and_then(|r| std::fs::read_to_string(r.dir.join("env.json")).ok())
        .and_then(|t| serde_json::from_str(&t).ok());
    let env_str = |k: &str| {
        env.as_ref().and_then(|e| e.get(k)).and_then(Value::as_str).map_or("unknown".to_string(), String::from)
    };
    let mut s = String::from("# countertop: the GMU Kitchens paper's tables, reproduced\n\n");
    s += &format!(
        "Tables {}; preset {}; {}schedule; countertop {} (git commit {}), Rerun SDK {}; {} threads; {:.0} s in all \
         (stages loaded from the cache take little).\n\n",
        a.tables.iter().map(u32::to_string).collect::<Vec<_>>().join(", "),
        a.preset.as_deref().unwrap_or("as in each experiment file"),
        if a.reduced { "the reduced " } else { "the full " },
        env_str("countertop_version"),
        env_str("git_commit"),
        env_str("rerun_sdk_version"),
        env.as_ref().and_then(|e| e.get("threads")).and_then(Value::as_u64).unwrap_or(0),
        seconds,
    );
    s += &format!("Made by `{}` at git commit {} on {}.\n\n", command_line(), env_str("git_commit"), machine());
    if a.reduced {
        s += "**The reduced schedule**: a quick check that every table runs. Its figures are not comparable with a \
              full run or with the paper.\n\n";
    }
    s += "Our figures come from the built-in kitchens (generated boxes and cylinders on counters), not from the \
          real GMU Kitchens; the paper's are its real kitchens'.\n\n";
    s += "| experiment | run directory | seconds |\n|---|---|---|\n";
    for r in runs {
        let rel = r.dir.strip_prefix(out).unwrap_or(&r.dir);
        s += &format!("| `{}` | `{}` | {:.0} |\n", r.file, rel.display(), r.seconds);
    }
    s += "\n## The paper's findings\n\n";
    for finding in findings(runs) {
        s += &finding.line();
    }
    let run = |file: &str| runs.iter().find(|r| r.file == file);
    if a.tables.contains(&1)
        && let Some(t2) = run("table2_proposals")
    {
        s += "\n## Table 1: the data\n\n| scene | objects | frames | 3D points | the paper: objects | frames | 3D points |\n|---|---|---|---|---|---|---|\n";
        let scenes = t2.results.get("scenes").and_then(Value::as_array).cloned().unwrap_or_default();
        for (k, sc) in scenes.iter().enumerate() {
            let paper = PAPER_TABLE1
                .get(k)
                .map_or("| – | – | – |".to_string(), |p| format!("| {} | {} | {:.1} M |", p.1, p.2, p.3));
            s += &format!(
                "| {} | {} | {} | {:.2} M {paper}\n",
                sc.get("name").and_then(Value::as_str).unwrap_or("?"),
                sc.get("objects").and_then(Value::as_u64).unwrap_or(0),
                sc.get("frames").and_then(Value::as_u64).unwrap_or(0),
                sc.get("fused_points").and_then(Value::as_f64).unwrap_or(0.0) / 1e6,
            );
        }
    }
    for (title, file, table) in [
        ("Table 2: proposals on the kitchens", "table2_proposals", 2),
        ("Table 3: easy scenes against the kitchens", "table3_easy_vs_kitchen", 3),
        ("Table 4: detection on the kitchens", "table4_detection", 4),
        ("Table 5: detection on the easy scenes", "table5_easy_turntable", 5),
    ] {
        let Some(r) = run(file).filter(|_| a.tables.contains(&table)) else { continue };
        s += &format!("\n## {title}\n\nFrom `{}` (its results.md; the paper's rows are marked).\n\n", file);
        s += &tables_of(&r.markdown);
        let png = r.dir.join("recall_vs_iou.png");
        if png.is_file() {
            let rel = png.strip_prefix(out).unwrap_or(&png);
            s += &format!("\n![Recall against IoU, {title}]({})\n", rel.display());
        }
        let extra = match table {
            2 => Some((
                "recall_vs_proposals.png",
                "Recall against proposals per frame, every method of Tables 2 and 3 (filled) and the paper's (hollow)",
            )),
            4 => Some(("ap_per_class_table4.png", "AP per class, Table 4")),
            5 => Some(("ap_per_class_table5.png", "AP per class, Table 5")),
            _ => None,
        };
        if let Some((file, alt)) = extra
            && out.join("figures").join(file).is_file()
        {
            s += &format!("\n![{alt}](figures/{file})\n");
        }
    }
    s
}

/// The report as one HTML page: the Markdown rendered, figures embedded as data URIs.
fn report_html(md: &str, out: &Path) -> Result<String> {
    use pulldown_cmark::{Event, Options, Parser, Tag};
    let parser = Parser::new_ext(md, Options::ENABLE_TABLES).map(|e| match e {
        Event::Start(Tag::Image { link_type, dest_url, title, id }) => {
            let path = out.join(dest_url.as_ref());
            let dest = match std::fs::read(&path) {
                Ok(bytes) => {
                    format!("data:image/png;base64,{}", base64::engine::general_purpose::STANDARD.encode(bytes)).into()
                }
                Err(_) => dest_url,
            };
            Event::Start(Tag::Image { link_type, dest_url: dest, title, id })
        }
        e => e,
    });
    let mut body = String::new();
    pulldown_cmark::html::push_html(&mut body, parser);
    Ok(format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>countertop: the paper's tables, reproduced</title>\n<style>\n\
         body {{ font-family: sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em; color: #222; }}\n\
         table {{ border-collapse: collapse; margin: 1em 0; font-size: 0.85em; }}\n\
         th, td {{ border: 1px solid #bbb; padding: 0.25em 0.5em; text-align: right; }}\n\
         th:first-child, td:first-child {{ text-align: left; }}\n\
         tr:nth-child(even) {{ background: #f4f4f4; }}\n\
         img {{ max-width: 100%; }}\n\
         code {{ background: #eee; padding: 0 0.2em; }}\n\
         </style>\n</head>\n<body>\n{body}</body>\n</html>\n"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_are_parsed_and_checked() {
        assert_eq!(parse_tables("4,1, 2,4").unwrap(), vec![1, 2, 4]);
        assert!(parse_tables("6").unwrap_err().to_string().contains("1 to 5"));
        assert!(parse_tables("").is_err());
    }

    #[test]
    fn a_finding_says_whether_it_holds_and_by_how_much() {
        let f = Finding { claim: "a beats b".into(), ours: Some(3.0), paper: 5.0, figures: String::new() };
        assert!(f.line().starts_with("- **Holds**") && f.line().contains("by 3.0 points"));
        let f = Finding { ours: Some(-2.0), ..f };
        assert!(f.line().contains("Does not hold") && f.line().contains("2.0 points the other way"));
    }

    #[test]
    fn results_md_sections_are_kept_without_timings_and_stages() {
        let md = "# run\n\nline\n## Scenes\n| a |\n## Timings (s)\nx\n## Stages (y)\nz\n## AP\n| b |\n";
        assert_eq!(tables_of(md), "### Scenes\n| a |\n### AP\n| b |\n");
    }
}
