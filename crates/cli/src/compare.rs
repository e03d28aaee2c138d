//! `countertop compare A B`: what differs between two runs' configurations (as dotted keys, the
//! way `--set` names them), and how their results moved (recall per method, mAP per baseline,
//! in points, B minus A).

use anyhow::{Context as _, Result, bail};
use serde::Serialize;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One configuration key whose value differs; `None` where a run does not have the key. Keys
/// are those of the resolved configuration (config.toml): a kind's parameters sit in its
/// subtable (`--set proposals.radii_m=...` on a `multi_view` section is
/// `proposals.multi_view.radii_m` there).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConfigChange {
    /// The dotted key, as `--set` takes it (`proposals.radii_m`, `detection.baseline.3.seed`).
    pub key: String,
    /// Its value in run A (TOML), or `None`.
    pub a: Option<String>,
    /// Its value in run B (TOML), or `None`.
    pub b: Option<String>,
}

/// A figure of both runs and its change (`b - a`; `None` where a run lacks it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Delta {
    /// Run A's value.
    pub a: Option<f64>,
    /// Run B's value.
    pub b: Option<f64>,
    /// `b - a`, where both are there.
    pub delta: Option<f64>,
}

impl Delta {
    fn new(a: Option<f64>, b: Option<f64>) -> Self {
        let delta = a.zip(b).map(|(a, b)| b - a);
        Self { a, b, delta }
    }
}

/// A proposal method's figures in both runs (fractions in [0, 1]).
#[derive(Debug, Clone, Serialize)]
pub struct MethodDelta {
    /// The method (`multi_view`, `single_view_easy`, ...).
    pub method: String,
    /// Average recall at IoU 0.5.
    pub recall_at_05: Delta,
    /// The same without the transparent object.
    pub recall_at_05_without_transparent: Delta,
    /// Mean recall over classes at IoU 0.7 (from `recall_vs_iou`).
    pub recall_at_07: Delta,
    /// Proposals per frame.
    pub proposals_per_frame: Delta,
    /// Recall at IoU 0.5 per class, where it differs.
    pub classes: BTreeMap<String, Delta>,
}

/// A detection baseline's figures in both runs.
#[derive(Debug, Clone, Serialize)]
pub struct BaselineDelta {
    /// The baseline (`turntable`, `cnn_scene_folds`, ...).
    pub baseline: String,
    /// mAP (objects and background).
    pub map: Delta,
    /// AP per class, where it differs.
    pub classes: BTreeMap<String, Delta>,
}

/// Everything `compare` reports.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// Run A's directory.
    pub a: PathBuf,
    /// Run B's directory.
    pub b: PathBuf,
    /// The configuration keys that differ (in key order).
    pub config: Vec<ConfigChange>,
    /// Differences of the runs' builds (countertop version, git commit), from env.json.
    pub build: Vec<ConfigChange>,
    /// Each run's `--set` overrides as typed (env.json), when they differ.
    pub overrides: Option<(Vec<String>, Vec<String>)>,
    /// Whether either run was a `--reduced` one, per run.
    pub reduced: (bool, bool),
    /// Proposal methods (those of either run).
    pub proposals: Vec<MethodDelta>,
    /// Detection baselines (those of either run).
    pub detection: Vec<BaselineDelta>,
}

/// A finished run directory's config.toml, results.json and env.json.
struct Run {
    dir: PathBuf,
    config: toml::Value,
    results: Value,
    env: Option<Value>,
}

fn open(dir: &Path) -> Result<Run> {
    if !dir.is_dir() {
        bail!("{}: no such run directory", dir.display());
    }
    let results_path = dir.join("results.json");
    if !results_path.is_file() {
        if dir.join(countertop_runner::rundir::MARKER).is_file() || dir.extension().is_some_and(|e| e == "partial") {
            bail!(
                "{}: an unfinished run (no results.json yet); finish it with the same `countertop run` command, or see `countertop status {}`",
                dir.display(),
                dir.display()
            );
        }
        bail!("{}: not a run directory (no results.json)", dir.display());
    }
    let text = std::fs::read_to_string(&results_path).with_context(|| format!("reading {}", results_path.display()))?;
    let results: Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not valid JSON", results_path.display()))?;
    let config_path = dir.join("config.toml");
    let text = std::fs::read_to_string(&config_path).with_context(|| format!("reading {}", config_path.display()))?;
    let config: toml::Value = toml::from_str::<toml::Table>(&text)
        .map(toml::Value::Table)
        .with_context(|| format!("{}: not valid TOML", config_path.display()))?;
    let env = std::fs::read_to_string(dir.join("env.json")).ok().and_then(|t| serde_json::from_str(&t).ok());
    Ok(Run { dir: dir.to_owned(), config, results, env })
}

/// Every leaf of a TOML document under its dotted key, as `--set` names it: tables by key,
/// arrays of tables by index, other arrays whole.
pub fn flatten(v: &toml::Value) -> BTreeMap<String, String> {
    fn go(prefix: &str, v: &toml::Value, out: &mut BTreeMap<String, String>) {
        let join = |k: &str| if prefix.is_empty() { k.to_string() } else { format!("{prefix}.{k}") };
        match v {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    go(&join(k), v, out);
                }
            }
            toml::Value::Array(a) if !a.is_empty() && a.iter().all(toml::Value::is_table) => {
                for (i, v) in a.iter().enumerate() {
                    go(&join(&i.to_string()), v, out);
                }
            }
            leaf => {
                out.insert(prefix.to_string(), leaf.to_string());
            }
        }
    }
    let mut out = BTreeMap::new();
    go("", v, &mut out);
    out
}

fn changes(a: &BTreeMap<String, String>, b: &BTreeMap<String, String>) -> Vec<ConfigChange> {
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| ConfigChange { key: k.clone(), a: a.get(k).cloned(), b: b.get(k).cloned() })
        .collect()
}

fn num(v: Option<&Value>) -> Option<f64> {
    v.and_then(Value::as_f64)
}

/// Mean recall at `iou` from a `recall_vs_iou` list of `[threshold, recall]` pairs.
fn recall_at(rep: Option<&Value>, iou: f64) -> Option<f64> {
    rep?.get("recall_vs_iou")?.as_array()?.iter().find_map(|p| {
        let p = p.as_array()?;
        ((num(p.first())? - iou).abs() < 1e-6).then(|| num(p.get(1))).flatten()
    })
}

fn class_deltas(a: Option<&Value>, b: Option<&Value>, skip: &[&str]) -> BTreeMap<String, Delta> {
    let keys = |v: Option<&Value>| -> Vec<String> {
        v.and_then(Value::as_object).map(|o| o.keys().cloned().collect()).unwrap_or_default()
    };
    let mut names = keys(a);
    names.extend(keys(b));
    names.sort();
    names.dedup();
    names
        .into_iter()
        .filter(|n| !skip.contains(&n.as_str()))
        .map(|n| {
            let d = Delta::new(num(a.and_then(|v| v.get(&n))), num(b.and_then(|v| v.get(&n))));
            (n, d)
        })
        .filter(|(_, d)| d.a != d.b)
        .collect()
}

fn names(a: Option<&Value>, b: Option<&Value>) -> Vec<String> {
    let mut n: Vec<String> =
        [a, b].into_iter().flatten().filter_map(Value::as_object).flat_map(|o| o.keys().cloned()).collect();
    n.sort();
    n.dedup();
    n
}

/// Compare two finished run directories.
pub fn compare(a: &Path, b: &Path) -> Result<Comparison> {
    let (ra, rb) = (open(a)?, open(b)?);
    let config = changes(&flatten(&ra.config), &flatten(&rb.config));
    let build_of = |r: &Run| -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        for k in ["countertop_version", "git_commit"] {
            if let Some(v) = r.env.as_ref().and_then(|e| e.get(k)) {
                m.insert(k.to_string(), v.to_string());
            }
        }
        m
    };
    let build = changes(&build_of(&ra), &build_of(&rb));
    let reduced = |r: &Run| r.results.get("reduced").and_then(Value::as_bool).unwrap_or(false);
    let (pa, pb) = (ra.results.get("proposals"), rb.results.get("proposals"));
    let proposals = names(pa, pb)
        .into_iter()
        .map(|m| {
            let (x, y) = (pa.and_then(|p| p.get(&m)), pb.and_then(|p| p.get(&m)));
            let at = |v: Option<&Value>, k: &str| num(v.and_then(|v| v.get("recall_at_0.5")).and_then(|r| r.get(k)));
            MethodDelta {
                recall_at_05: Delta::new(at(x, "avg"), at(y, "avg")),
                recall_at_05_without_transparent: Delta::new(
                    at(x, "avg_without_transparent"),
                    at(y, "avg_without_transparent"),
                ),
                recall_at_07: Delta::new(recall_at(x, 0.7), recall_at(y, 0.7)),
                proposals_per_frame: Delta::new(
                    num(x.and_then(|v| v.get("proposals_per_frame"))),
                    num(y.and_then(|v| v.get("proposals_per_frame"))),
                ),
                classes: class_deltas(
                    x.and_then(|v| v.get("recall_at_0.5")),
                    y.and_then(|v| v.get("recall_at_0.5")),
                    &["avg", "avg_without_transparent"],
                ),
                method: m,
            }
        })
        .collect();
    let (da, db) = (ra.results.get("detection"), rb.results.get("detection"));
    let detection = names(da, db)
        .into_iter()
        .map(|n| {
            let (x, y) = (da.and_then(|d| d.get(&n)), db.and_then(|d| d.get(&n)));
            BaselineDelta {
                map: Delta::new(num(x.and_then(|v| v.get("map"))), num(y.and_then(|v| v.get("map")))),
                classes: class_deltas(x.and_then(|v| v.get("ap")), y.and_then(|v| v.get("ap")), &[]),
                baseline: n,
            }
        })
        .collect();
    let reduced = (reduced(&ra), reduced(&rb));
    let sets = |r: &Run| -> Vec<String> {
        let list = r.env.as_ref().and_then(|e| e.get("overrides")).and_then(Value::as_array);
        list.map(|l| l.iter().filter_map(|v| v.as_str().map(String::from)).collect()).unwrap_or_default()
    };
    let overrides = Some((sets(&ra), sets(&rb))).filter(|(a, b)| a != b);
    Ok(Comparison { a: ra.dir, b: rb.dir, config, build, overrides, reduced, proposals, detection })
}

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |v| format!("{:.1}", 100.0 * v))
}

fn points(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |v| format!("{:+.1}", 100.0 * v))
}

/// "\n{what} per class that changed: a 50.0 → 60.0 (+10.0); ..." (nothing when none did).
fn class_changes(what: &str, classes: &BTreeMap<String, Delta>) -> String {
    if classes.is_empty() {
        return String::new();
    }
    let each: Vec<String> = classes
        .iter()
        .map(|(class, d)| format!(" {class} {} → {} ({})", pct(d.a), pct(d.b), points(d.delta)))
        .collect();
    format!("\n{what} per class that changed:{}\n", each.join(";"))
}

/// The comparison as Markdown (percentages and points; B minus A).
pub fn markdown(c: &Comparison) -> String {
    let mut s = format!("# {} (A) against {} (B)\n\n", c.a.display(), c.b.display());
    if c.config.is_empty() {
        s += "The configurations are the same.\n";
    } else {
        s += &format!(
            "{} configuration key{} differ{}:\n\n| key | A | B |\n|---|---|---|\n",
            c.config.len(),
            if c.config.len() == 1 { "" } else { "s" },
            if c.config.len() == 1 { "s" } else { "" }
        );
        for ch in &c.config {
            let show = |v: &Option<String>| v.clone().unwrap_or_else(|| "(not set)".into());
            s += &format!("| `{}` | `{}` | `{}` |\n", ch.key, show(&ch.a), show(&ch.b));
        }
    }
    if let Some((a, b)) = &c.overrides {
        let show = |o: &[String]| {
            if o.is_empty() {
                "none".to_string()
            } else {
                o.iter().map(|s| format!("`--set {s}`")).collect::<Vec<_>>().join(" ")
            }
        };
        s += &format!("\nOverrides as typed: A {}; B {}.\n", show(a), show(b));
    }
    if !c.build.is_empty() {
        s += "\nBuilt differently (env.json):";
        for ch in &c.build {
            s += &format!(
                " {} {} against {};",
                ch.key,
                ch.a.as_deref().unwrap_or("(none)"),
                ch.b.as_deref().unwrap_or("(none)")
            );
        }
        s.pop();
        s += "\n";
    }
    match c.reduced {
        (false, false) => {}
        (true, true) => s += "\nBoth runs used the reduced schedule (--reduced).\n",
        (a, _) => s += &format!("\nOnly run {} used the reduced schedule (--reduced).\n", if a { "A" } else { "B" }),
    }
    if !c.proposals.is_empty() {
        s += "\n## Proposals (recall in %, change in points)\n\n| method | recall@0.5 A | B | change | without the transparent object: change | recall@0.7: change | proposals per frame A | B |\n|---|---|---|---|---|---|---|---|\n";
        for m in &c.proposals {
            s += &format!(
                "| {} | {} | {} | {} | {} | {} | {} | {} |\n",
                m.method,
                pct(m.recall_at_05.a),
                pct(m.recall_at_05.b),
                points(m.recall_at_05.delta),
                points(m.recall_at_05_without_transparent.delta),
                points(m.recall_at_07.delta),
                m.proposals_per_frame.a.map_or("–".into(), |v| format!("{v:.0}")),
                m.proposals_per_frame.b.map_or("–".into(), |v| format!("{v:.0}")),
            );
        }
        for m in &c.proposals {
            s += &class_changes(&format!("{}: recall@0.5", m.method), &m.classes);
        }
    }
    if !c.detection.is_empty() {
        s += "\n## Detection (AP in %, change in points)\n\n| baseline | mAP A | B | change |\n|---|---|---|---|\n";
        for d in &c.detection {
            s += &format!("| {} | {} | {} | {} |\n", d.baseline, pct(d.map.a), pct(d.map.b), points(d.map.delta));
        }
        for d in &c.detection {
            s += &class_changes(&format!("{}: AP", d.baseline), &d.classes);
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flatten_names_keys_as_set_does() {
        let v: toml::Value = toml::from_str::<toml::Table>(
            "[proposals]\nradii_m = [0.03, 0.05]\n[[detection.baseline]]\nname = \"a\"\n[detection.baseline.classifier]\nlr = 0.1\n",
        )
        .map(toml::Value::Table)
        .unwrap();
        let f = flatten(&v);
        assert_eq!(f.get("proposals.radii_m").map(String::as_str), Some("[0.03, 0.05]"));
        assert_eq!(f.get("detection.baseline.0.name").map(String::as_str), Some("\"a\""));
        assert_eq!(f.get("detection.baseline.0.classifier.lr").map(String::as_str), Some("0.1"));
        assert_eq!(f.len(), 3);
    }

    #[test]
    fn changes_list_differing_and_one_sided_keys_only() {
        let a: BTreeMap<String, String> = [("x".into(), "1".into()), ("y".into(), "2".into())].into();
        let b: BTreeMap<String, String> = [("x".into(), "1".into()), ("z".into(), "3".into())].into();
        let c = changes(&a, &b);
        assert_eq!(
            c,
            vec![
                ConfigChange { key: "y".into(), a: Some("2".into()), b: None },
                ConfigChange { key: "z".into(), a: None, b: Some("3".into()) },
            ]
        );
    }
}
