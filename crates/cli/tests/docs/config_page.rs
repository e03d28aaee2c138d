//! `reference/config.md`: every key of an experiment file, with its type and doc comment (from
//! the parameter structs' sources), its default (the parameters resolved from an empty table,
//! as a run's `config.toml` writes them) and its check (what the code answers when the key is
//! given out-of-range values: each scalar is probed with values such as -1, 0 and 1e12).

use super::sources::{Sources, Struct};
use countertop_traits::{ConfigError, KindRegistry, Registry};
use std::fmt::Write as _;

/// What a probe gave: the `expected` part of the error naming the probed key.
fn expected_of(e: &ConfigError) -> Option<String> {
    match e {
        ConfigError::Invalid { expected, .. } => Some(expected.clone()),
        ConfigError::UnknownKind { known, .. } => Some(format!("one of {known}")),
        _ => None,
    }
}

/// A dotted path without array indices (`detection.baseline.0.folds` -> `detection.baseline.folds`).
fn plain(path: &str) -> String {
    path.split('.').filter(|p| p.parse::<usize>().is_err()).collect::<Vec<_>>().join(".").replace("[0]", "")
}

/// Values that break a key of this default's type: out of range, empty, unknown.
fn probes(default: Option<&toml::Value>, ty: &str) -> Vec<toml::Value> {
    use toml::Value as V;
    let int = |v: i64| V::Integer(v);
    let float = |v: f64| V::Float(v);
    let is_int_type = |t: &str| ["u8", "u16", "u32", "u64", "usize", "i32", "i64"].iter().any(|n| t.contains(n));
    let is_float_type = |t: &str| t.contains("f32") || t.contains("f64");
    match default {
        Some(V::Integer(_)) => vec![int(0), int(1_000_000_000_000_000), int(-1)],
        Some(V::Float(_)) => vec![float(-1.0), float(0.0), float(1e12)],
        Some(V::String(_)) => vec![V::String("?".into())],
        Some(V::Array(a)) => match a.first() {
            Some(V::Integer(_)) => {
                vec![V::Array(vec![int(0)]), V::Array(vec![]), V::Array(vec![int(1_000_000_000_000)])]
            }
            Some(V::Float(_)) => {
                vec![V::Array(vec![float(-1.0)]), V::Array(vec![]), V::Array(vec![float(1e12)])]
            }
            Some(V::String(_)) => vec![V::Array(vec![V::String("?".into())])],
            _ => vec![V::Array(vec![])],
        },
        None if ty.starts_with("Option<Vec<") && is_float_type(ty) => {
            vec![V::Array(vec![float(-1.0)]), V::Array(vec![]), V::Array(vec![float(1e12)])]
        }
        None if ty.starts_with("Option<") && is_float_type(ty) => vec![float(-1.0), float(0.0), float(1e12)],
        None if ty.starts_with("Option<") && is_int_type(ty) => {
            vec![int(0), int(1_000_000_000_000_000), int(-1)]
        }
        _ => vec![],
    }
}

/// Serde's own type messages ("u64", "a string") say nothing a type column does not.
fn is_type_message(m: &str) -> bool {
    let m = m.trim();
    ["u8", "u16", "u32", "u64", "usize", "i32", "i64", "f32", "f64", "a string", "a boolean", "a sequence"].contains(&m)
        || m == "a non-negative integer"
        || m.starts_with("a value")
}

fn cell(s: &str) -> String {
    super::sources::md_cell(s)
}

/// Text inside a code span of a table cell: only `|` needs escaping.
#[allow(dead_code)]
fn code(s: &str) -> String {
    s.replace('|', "\\|")
}

fn inline(v: &toml::Value) -> String {
    match v {
        toml::Value::Table(t) if t.is_empty() => "`{}`".into(),
        toml::Value::Table(_) => "(table)".into(),
        v => format!("`{}`", cell(&v.to_string())),
    }
}

/// Set `path` (dotted; a number indexes an array) in `root` to `value`, making tables as needed.
pub fn set(root: &mut toml::Value, path: &str, value: toml::Value) {
    let parts: Vec<&str> = path.split('.').collect();
    let mut cur = root;
    for (i, p) in parts.iter().enumerate() {
        let last = i + 1 == parts.len();
        if let (Ok(k), true) = (p.parse::<usize>(), cur.is_array()) {
            cur = &mut cur.as_array_mut().expect("an array")[k];
            continue;
        }
        let t = cur.as_table_mut().expect("a table on the way");
        if last {
            t.insert(p.to_string(), value);
            return;
        }
        cur = t.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
    }
}

/// One table of keys: a row per field of `st` (flattened fields inline), and the nested
/// tables after it. `path` is where the table is in a file (`planes.hough`); `probe(key, value)`
/// builds with `key` (dotted, from the file's root) set to `value` and returns the error.
struct Table<'a> {
    sources: &'a Sources,
    probe: &'a dyn Fn(&str, toml::Value) -> Option<ConfigError>,
    /// Keys that need a value (no default), from the build of an empty table.
    required: Vec<String>,
}

impl<'a> Table<'a> {
    fn write(
        &self,
        out: &mut String,
        st: &'a Struct,
        path: &str,
        heading: &str,
        defaults: &toml::Table,
        skip: &[&str],
    ) {
        let mut rows = String::new();
        let mut nested: Vec<(String, &'a Struct, toml::Table)> = Vec::new();
        self.rows(&mut rows, &mut nested, st, path, defaults, skip);
        writeln!(out, "{heading}\n").unwrap();
        if !st.doc.is_empty() {
            writeln!(out, "{}\n", cell(&st.doc)).unwrap();
        }
        if !rows.is_empty() {
            writeln!(out, "| key | type | default | check | what it is |\n|---|---|---|---|---|\n{rows}").unwrap();
        }
        for (p, inner, d) in nested {
            let depth = heading.chars().take_while(|c| *c == '#').count() + 1;
            self.write(out, inner, &p, &format!("{} `[{}]`", "#".repeat(depth.min(6)), plain(&p)), &d, &[]);
        }
    }

    fn rows(
        &self,
        rows: &mut String,
        nested: &mut Vec<(String, &'a Struct, toml::Table)>,
        st: &'a Struct,
        path: &str,
        defaults: &toml::Table,
        skip: &[&str],
    ) {
        for f in &st.fields {
            if f.skipped || skip.contains(&f.key.as_str()) {
                continue;
            }
            if f.flatten {
                if let Some(inner) = self.sources.inner_struct(&f.ty, &st.krate) {
                    self.rows(rows, nested, inner, path, defaults, skip);
                }
                continue;
            }
            let default = defaults.get(&f.key);
            let key_path = format!("{path}.{}", f.key);
            if let Some(toml::Value::Table(t)) = default
                && let Some(inner) = self.sources.inner_struct(&f.ty, &st.krate)
                && !inner.fields.is_empty()
            {
                nested.push((key_path.clone(), inner, t.clone()));
                let shown = plain(&key_path);
                writeln!(
                    rows,
                    "| `{}` | `{}` | table | see [`[{shown}]`](#{}) | {} |",
                    f.key,
                    code(&f.ty),
                    anchor(&shown),
                    cell(&f.doc)
                )
                .unwrap();
                continue;
            }
            let mut checks: Vec<String> = Vec::new();
            for v in probes(default, &f.ty) {
                if let Some(e) = (self.probe)(&key_path, v)
                    && plain(e.field()) == plain(&key_path)
                    && let Some(m) = expected_of(&e)
                    && !is_type_message(&m)
                    && !checks.contains(&m)
                {
                    checks.push(m);
                }
            }
            let default_cell = match default {
                _ if self.required.contains(&f.key) => "required".into(),
                _ if !f.has_default && !f.ty.starts_with("Option<") && !f.ty.starts_with("Vec<") => "required".into(),
                Some(v) => inline(v),
                None => "none".into(),
            };
            writeln!(
                rows,
                "| `{}` | `{}` | {default_cell} | {} | {} |",
                f.key,
                code(&f.ty),
                if checks.is_empty() { "–".to_string() } else { cell(&checks.join("; ")) },
                cell(&f.doc)
            )
            .unwrap();
        }
    }
}

/// The anchor mdBook gives a heading `` `[a.b]` `` (and our link checker expects).
pub fn anchor(path: &str) -> String {
    super::links::slug(&format!("`[{path}]`"))
}

/// A section whose `kind` picks a plugin: a subsection per kind.
#[allow(clippy::too_many_arguments)]
fn kinds<T: ?Sized>(
    out: &mut String,
    sources: &Sources,
    registry: &KindRegistry<T>,
    section: &str,
    title: &str,
    intro: &str,
) {
    writeln!(out, "## `[{section}]`: {title}\n\n{intro}\n").unwrap();
    writeln!(
        out,
        "`kind` picks one of: {}. A kind's parameters go in its own subtable, `[{section}.KIND]` (or directly in `[{section}]` for the active kind only); the subtables of the other kinds are checked too and kept, so `--set {section}.kind=...` switches.\n",
        registry.kinds().iter().map(|k| format!("`{k}`")).collect::<Vec<_>>().join(", ")
    )
    .unwrap();
    for kind in registry.kinds() {
        // The defaults: an empty table, and a placeholder for each key the kind requires.
        let mut params = toml::Table::new();
        let mut required = Vec::new();
        let built = loop {
            let mut t = toml::Table::new();
            t.insert("kind".into(), kind.into());
            t.insert(kind.into(), toml::Value::Table(params.clone()));
            match registry.build(section, &toml::Value::Table(t)) {
                Ok(b) => break Some(b),
                Err(ConfigError::Missing { field, .. }) if required.len() < 4 => {
                    let key = field.rsplit('.').next().unwrap_or(&field).to_string();
                    params.insert(key.clone(), toml::Value::String(".".into()));
                    required.push(key);
                }
                // A required key whose placeholder is not one of its values: take its first.
                Err(e @ (ConfigError::UnknownKind { .. } | ConfigError::Invalid { .. }))
                    if required.iter().any(|k| e.field().ends_with(&format!(".{k}")))
                        && params.values().any(|v| v.as_str() == Some(".")) =>
                {
                    let key = e.field().rsplit('.').next().unwrap_or("").to_string();
                    let first = expected_of(&e)
                        .unwrap_or_default()
                        .trim_start_matches("one of ")
                        .split([',', ' '])
                        .map(|w| w.trim_matches(|c| c == '`' || c == '"'))
                        .find(|w| !w.is_empty())
                        .unwrap_or("")
                        .to_string();
                    if first.is_empty() || params.get(&key).and_then(|v| v.as_str()) != Some(".") {
                        break None;
                    }
                    params.insert(key, toml::Value::String(first));
                }
                Err(_) => break None,
            }
        };
        let heading = format!("### `kind = \"{kind}\"`: `[{section}.{kind}]`");
        let Some(built) = built else {
            writeln!(out, "{heading}\n\n(Its parameters could not be built from an empty table.)\n").unwrap();
            continue;
        };
        let defaults = built.resolved.get(kind).and_then(|v| v.as_table()).cloned().unwrap_or_default();
        let Some(st) = built.params_type.and_then(|t| sources.find(t, None)) else {
            writeln!(out, "{heading}\n\nParameters: {}.\n", inline(&toml::Value::Table(defaults))).unwrap();
            continue;
        };
        let probe = |key: &str, value: toml::Value| {
            let mut t = toml::Value::Table(toml::Table::new());
            set(&mut t, "kind", kind.into());
            set(&mut t, kind, toml::Value::Table(params.clone()));
            let rel = key.strip_prefix(&format!("{section}.")).unwrap_or(key);
            set(&mut t, rel, value);
            registry.build(section, &t).err()
        };
        let table = Table { sources, probe: &probe, required: required.clone() };
        table.write(out, st, &format!("{section}.{kind}"), &heading, &defaults, &[]);
    }
}

/// The whole page.
pub fn page(sources: &Sources, registry: &Registry) -> String {
    use countertop_runner::config::ExperimentFile;
    let base: toml::Value = toml::from_str(
        "[experiment]\nname = \"x\"\n[dataset]\nkind = \"builtin\"\n[planes]\nkind = \"hough\"\n[clusterer]\nkind = \"mean_shift\"\n\
         [proposals]\nkind = \"multi_view\"\n[detection]\n[[detection.baseline]]\nname = \"b\"\ntraining = \"turntable\"\n\
         [detection.baseline.classifier]\nkind = \"alexnet\"\n",
    )
    .unwrap();
    let parse = |root: &toml::Value| -> Result<ExperimentFile, ConfigError> {
        let file: ExperimentFile = countertop_traits::parse_params("", root)?;
        file.validate()?;
        if let Some(d) = &file.detection {
            d.validate(registry)?;
        }
        Ok(file)
    };
    let file = parse(&base).expect("the base experiment parses");
    let resolved = toml::Table::try_from(&file).unwrap();
    let probe = |key: &str, value: toml::Value| {
        let mut root = base.clone();
        set(&mut root, key, value);
        parse(&root).err()
    };
    let table = Table { sources, probe: &probe, required: Vec::new() };
    let runner =
        |name: &str| sources.find(&format!("countertop_runner::{name}"), None).unwrap_or_else(|| panic!("{name}"));
    let section = |k: &str| resolved.get(k).and_then(|v| v.as_table()).cloned().unwrap_or_default();
    let file_struct = runner("ExperimentFile");
    let doc_of_section =
        |k: &str| file_struct.fields.iter().find(|f| f.key == k).map(|f| f.doc.clone()).unwrap_or_default();

    let mut out = String::new();
    out += "# Experiment file keys\n\n";
    out += "<!-- Generated by crates/cli/tests/docs.rs from the parameter structs; do not edit. \
            UPDATE_DOCS=1 cargo test --workspace --test docs rewrites it. -->\n\n";
    out += "Every key an experiment file can hold. The type and the text are the parameter struct's (its field and doc \
            comment); the default is what a run's `config.toml` writes when the key is left out; the check is what the \
            code answers when the key is given an out-of-range value (found by giving each key values such as -1, 0 \
            and 10^12 and reading the error). Unknown keys are refused everywhere. `--set KEY=VALUE` takes the dotted \
            paths of this page (`--set planes.hough.min_plane_size=800`; an index or `*` into arrays of tables: \
            `detection.baseline.*.folds=3`).\n\n";

    table.write(&mut out, runner("ExperimentSection"), "experiment", "## `[experiment]`", &section("experiment"), &[]);

    let spec = runner("DatasetSpec");
    let selection: Vec<String> = ["scenes", "max_scenes", "max_frames"]
        .iter()
        .filter_map(|k| spec.fields.iter().find(|f| f.key == *k))
        .map(|f| format!("| `{}` | `{}` | none | – | {} |", f.key, f.ty, f.doc))
        .collect();
    kinds(
        &mut out,
        sources,
        &registry.datasets,
        "dataset",
        "where the scenes come from",
        &format!(
            "{}\n\nBeside `kind`, every kind takes the selection keys, in `[dataset]` itself:\n\n\
             | key | type | default | check | what it is |\n|---|---|---|---|---|\n{}",
            doc_of_section("dataset"),
            selection.join("\n")
        ),
    );
    kinds(&mut out, sources, &registry.pose_sources, "poses", "the pose source", &doc_of_section("poses"));
    table.write(&mut out, runner("FusionSection"), "fusion", "## `[fusion]`", &section("fusion"), &[]);
    kinds(&mut out, sources, &registry.plane_detectors, "planes", "the plane detector", &doc_of_section("planes"));
    kinds(&mut out, sources, &registry.clusterers, "clusterer", "the clusterer", &doc_of_section("clusterer"));
    kinds(
        &mut out,
        sources,
        &registry.proposal_generators,
        "proposals",
        "the proposal generators",
        &format!(
            "{} `[[proposals]]` runs several methods side by side, each with an optional `name` (default: its kind).",
            doc_of_section("proposals")
        ),
    );
    table.write(&mut out, runner("EvaluationSection"), "evaluation", "## `[evaluation]`", &section("evaluation"), &[]);
    let detection = section("detection");
    table.write(
        &mut out,
        runner("DetectionSection"),
        "detection",
        "## `[detection]` (optional)",
        &detection,
        &["baseline"],
    );
    let baseline = detection
        .get("baseline")
        .and_then(|b| b.as_array())
        .and_then(|a| a.first())
        .and_then(|b| b.as_table())
        .cloned()
        .unwrap_or_default();
    table.write(
        &mut out,
        runner("BaselineSection"),
        "detection.baseline.0",
        "### `[[detection.baseline]]`",
        &baseline,
        &["classifier"],
    );
    kinds(
        &mut out,
        sources,
        &registry.classifiers,
        "detection.baseline.classifier",
        "a baseline's classifier",
        "Each `[[detection.baseline]]` has a `[detection.baseline.classifier]` table with its `kind`.",
    );
    table.write(&mut out, runner("RecordingSection"), "recording", "## `[recording]`", &section("recording"), &[]);
    table.write(&mut out, runner("CacheSection"), "cache", "## `[cache]`", &section("cache"), &[]);
    table.write(&mut out, runner("ExecutorSection"), "executor", "## `[executor]`", &section("executor"), &["slurm"]);
    let slurm = section("executor").get("slurm").and_then(|v| v.as_table()).cloned().unwrap_or_default();
    table.write(&mut out, runner("SlurmSection"), "executor.slurm", "### `[executor.slurm]`", &slurm, &["resources"]);
    table.write(
        &mut out,
        runner("SlurmResources"),
        // Probed as the `proposals` stage's; every stage's table takes the same keys.
        "executor.slurm.resources.proposals",
        "### `[executor.slurm.resources.STAGE]`",
        &toml::Table::new(),
        &[],
    );
    out += "What a shard asks for where `[executor.slurm.resources.STAGE]` does not say \
            (`countertop_runner::slurm::default_resources`):\n\n| stage | `time` | `mem` | `cpus_per_task` |\n|---|---|---|---|\n";
    for stage in countertop_runner::shards::LAYERS.iter().copied().chain(["join"]) {
        let r = countertop_runner::slurm::default_resources(stage);
        writeln!(
            out,
            "| `{stage}` | {} | {} | {} |",
            r.time.unwrap_or_default(),
            r.mem.unwrap_or_default(),
            r.cpus_per_task.map_or(String::new(), |c| c.to_string())
        )
        .unwrap();
    }
    out
}
