//! The book (docs/): its generated reference pages are current, its links resolve, and the
//! README's tour runs.
//!
//! The pages under docs/src/reference/ are made here, from the code: the command line from
//! its clap definition, every experiment key from the parameter structs (type, doc comment,
//! default, the check the code runs), the run directory and results.json from a run of
//! experiments/smoke.toml and the types that write it, the recording's entity paths from
//! `countertop_record::paths` and that run's recording, the errors from running the binary.
//! The test fails when a committed page differs from what the code gives now;
//!
//! ```text
//! UPDATE_DOCS=1 cargo test --workspace --test docs
//! ```
//!
//! writes them anew.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may unwrap

#[path = "docs/cli_page.rs"]
mod cli_page;
mod common;
#[path = "docs/config_page.rs"]
mod config_page;
#[path = "docs/links.rs"]
mod links;
#[path = "docs/run_pages.rs"]
mod run_pages;
#[path = "docs/sources.rs"]
mod sources;

use common::{countertop, workspace};
use std::path::{Path, PathBuf};

/// A run of experiments/smoke.toml (no stage cache: nothing of another build's).
fn smoke_run(dir: &Path) -> PathBuf {
    let out = dir.join("smoke");
    let o = countertop()
        .args(["run", "experiments/smoke.toml", "--quiet", "--no-cache", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "smoke run failed: {}", String::from_utf8_lossy(&o.stderr));
    out
}

#[test]
fn reference_pages_are_current() {
    let ws = workspace();
    let tmp = tempfile::tempdir().unwrap();
    let run = smoke_run(tmp.path());
    let sources = sources::Sources::read(&ws);
    let registry = countertop_runner::builtin_registry();
    let pages = [
        ("cli.md", cli_page::page()),
        ("config.md", config_page::page(&sources, &registry)),
        ("run-directory.md", run_pages::run_directory(&sources, &run)),
        ("recording.md", run_pages::recording(&sources, &run)),
        ("errors.md", run_pages::errors(&sources)),
    ];
    let dir = ws.join("docs/src/reference");
    let update = std::env::var_os("UPDATE_DOCS").is_some_and(|v| v == "1");
    let mut stale = Vec::new();
    for (name, text) in &pages {
        let path = dir.join(name);
        if update {
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(&path, text).unwrap();
            continue;
        }
        let committed = std::fs::read_to_string(&path).unwrap_or_default();
        if &committed != text {
            let line = committed.lines().zip(text.lines()).position(|(a, b)| a != b).map_or_else(
                || format!("their lengths differ ({} and {} lines)", committed.lines().count(), text.lines().count()),
                |n| {
                    format!(
                        "line {}:\n  committed: {}\n  now:       {}",
                        n + 1,
                        committed.lines().nth(n).unwrap_or(""),
                        text.lines().nth(n).unwrap_or("")
                    )
                },
            );
            stale.push(format!("docs/src/reference/{name}: {line}"));
        }
    }
    assert!(
        stale.is_empty(),
        "generated reference pages differ from the code; run `UPDATE_DOCS=1 cargo test --workspace --test docs` and commit them:\n{}",
        stale.join("\n")
    );
}

#[test]
fn book_and_readme_links_resolve() {
    let broken = links::broken(&workspace());
    assert!(broken.is_empty(), "{} broken internal links:\n{}", broken.len(), broken.join("\n"));
}

#[test]
fn links_checker_finds_missing_files_and_anchors() {
    // The checker itself: a missing page, a missing anchor and a link out of the book fail it.
    let tmp = tempfile::tempdir().unwrap();
    let ws = tmp.path();
    std::fs::create_dir_all(ws.join("docs/src/a")).unwrap();
    std::fs::write(ws.join("README.md"), "[ok](docs/src/a/p.md#the-page) [bad](docs/src/a/q.md)\n").unwrap();
    std::fs::write(
        ws.join("docs/src/a/p.md"),
        "# The page\n\n## `[planes.hough]`\n\n[x](#nope) [y](#planeshough) [z](../../../README.md)\n",
    )
    .unwrap();
    let broken = links::broken(ws);
    assert_eq!(broken.len(), 3, "{broken:#?}");
    assert!(broken.iter().any(|b| b.contains("q.md") && b.contains("no such file")), "{broken:#?}");
    assert!(broken.iter().any(|b| b.contains("#nope")), "{broken:#?}");
    assert!(broken.iter().any(|b| b.contains("outside docs/src")), "{broken:#?}");
}

/// The README's text between `<!-- tour -->` and `<!-- /tour -->`: its command lines.
fn tour_commands(readme: &str) -> Vec<String> {
    let start = readme.find("<!-- tour -->").expect("README has a <!-- tour --> block");
    let end = readme.find("<!-- /tour -->").expect("README has a <!-- /tour --> block");
    let block = &readme[start..end];
    let mut lines = Vec::new();
    let mut in_code = false;
    for line in block.lines() {
        if line.trim_start().starts_with("```") {
            in_code = !in_code;
            continue;
        }
        let cmd = line.split(" #").next().unwrap_or("").trim();
        if in_code && !cmd.is_empty() {
            lines.push(cmd.to_string());
        }
    }
    lines
}

#[test]
fn readme_tour_runs_on_the_smoke_preset() {
    // Each command of the tour as written, with the nine kitchens of experiments/benchmark.toml
    // swapped for the tiny kitchen of experiments/smoke.toml, its folders under a temporary
    // one, and the viewer swapped for `rerun rrd verify`.
    let readme = std::fs::read_to_string(workspace().join("README.md")).unwrap();
    let commands = tour_commands(&readme);
    assert!(commands.len() >= 5, "the tour has {} commands: {commands:?}", commands.len());
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path().display().to_string();
    let mut ran = Vec::new();
    for cmd in &commands {
        let cmd =
            cmd.replace("experiments/benchmark.toml", "experiments/smoke.toml").replace("runs/", &format!("{t}/runs/"));
        let words: Vec<String> = cmd.split_whitespace().map(String::from).collect();
        let (program, args) = (words[0].as_str(), &words[1..]);
        let mut c = match program {
            "export" => continue,
            "bash" if args.first().is_some_and(|a| a == "scripts/main.sh") => {
                let mut c = countertop();
                c.args(["run", "experiments/smoke.toml"]).args(&args[1..]);
                c
            }
            "rerun" => {
                common::rrd_verify(Path::new(&args[0]));
                ran.push(cmd.clone());
                continue;
            }
            "countertop" => {
                let mut c = countertop();
                c.args(args);
                if args.first().is_some_and(|a| a == "reproduce") && !args.iter().any(|a| a == "--out") {
                    c.args(["--out", &format!("{t}/reproduce")]);
                }
                c
            }
            other => panic!("the tour runs `{other}`, which this test does not know: {cmd}"),
        };
        if matches!(args.first().map(String::as_str), Some("run" | "reproduce")) || program == "bash" {
            c.arg("--quiet");
        }
        let o = c.output().unwrap();
        assert!(
            o.status.success(),
            "tour command failed: {cmd}\nstdout: {}\nstderr: {}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        ran.push(cmd.clone());
    }
    assert!(ran.iter().any(|c| c.contains(" compare ")), "the tour compares two runs: {ran:?}");
    assert!(ran.iter().any(|c| c.contains("--set")), "the tour swaps a component: {ran:?}");
    assert!(Path::new(&format!("{t}/reproduce/report.md")).is_file(), "the tour's reproduce wrote no report");
}

#[test]
fn readme_is_short_and_history_stays_in_the_changelog() {
    let ws = workspace();
    let readme = std::fs::read_to_string(ws.join("README.md")).unwrap();
    let n = readme.lines().count();
    assert!(n <= 200, "README.md has {n} lines; it keeps at most 200 (the rest belongs in the book, docs/src)");
    // How and when it was developed is the changelog's to say.
    let mut files = vec![ws.join("README.md"), ws.join("CONTRIBUTING.md"), ws.join("ARCHITECTURE.md")];
    fn walk(d: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "md") {
                out.push(p);
            }
        }
    }
    walk(&ws.join("docs/src"), &mut files);
    let mut found = Vec::new();
    for f in &files {
        for (k, line) in std::fs::read_to_string(f).unwrap().lines().enumerate() {
            let lower = line.to_lowercase();
            let words: Vec<&str> = lower.split(|c: char| !c.is_alphanumeric()).collect();
            let history = words.iter().any(|w| w.starts_with("session"))
                || words.windows(2).any(|w| w[0] == "turn" && w[1].parse::<u32>().is_ok());
            if history {
                found.push(format!("{}:{}: {line}", f.strip_prefix(&ws).unwrap_or(f).display(), k + 1));
            }
        }
    }
    assert!(found.is_empty(), "history outside CHANGELOG.md:\n{}", found.join("\n"));
}

/// The numbers of a Markdown table cell (`46.2 ± 1.9` gives 46.2 and 1.9).
fn numbers(cell: &str) -> Vec<String> {
    cell.split(|c: char| !(c.is_ascii_digit() || c == '.'))
        .filter(|w| !w.is_empty() && w.chars().any(|c| c.is_ascii_digit()))
        .map(|w| w.trim_matches('.').to_string())
        .collect()
}

fn cells(row: &str) -> Vec<String> {
    row.trim().trim_matches('|').split('|').map(|c| c.trim().to_string()).collect()
}

#[test]
fn readme_results_are_the_generated_pages() {
    // Each row of the README's results tables names a method or baseline in backticks; its
    // "ours" figures must be in that method's `(ours)` row of the generated page the README
    // cites for the table, its paper figures in the `(paper)` row.
    let ws = workspace();
    let readme = std::fs::read_to_string(ws.join("README.md")).unwrap();
    let start = readme.find("<!-- results -->").expect("README has a <!-- results --> block");
    let end = readme.find("<!-- /results -->").expect("README has a <!-- /results --> block");
    let block = &readme[start..end];
    let pages = [
        ("Table 2", "docs/src/results/table2-small/results.md"),
        ("Table 4", "docs/src/results/table4-small/results.md"),
    ];
    let mut checked = 0;
    for line in block.lines().filter(|l| l.starts_with("| Table")) {
        let c = cells(line);
        let (_, file) =
            pages.iter().find(|(t, _)| c[0].starts_with(t)).unwrap_or_else(|| panic!("no page for row {line}"));
        assert!(readme[..start].contains(file), "README does not cite {file} for its table");
        let page = std::fs::read_to_string(ws.join(file)).unwrap();
        let name = c[1].split('`').nth(1).unwrap_or_else(|| panic!("no `method` in README row {line}"));
        let row = |who: &str| {
            page.lines()
                .find(|l| l.starts_with(&format!("| {name} ({who}) |")))
                .map(cells)
                .unwrap_or_else(|| panic!("no `{name} ({who})` row in {file}"))
        };
        let (ours, paper) = (row("ours"), row("paper"));
        for (k, want) in c.iter().enumerate().skip(2) {
            let source = if k == 3 { &paper } else { &ours };
            for n in numbers(want) {
                assert!(
                    source.iter().any(|cell| numbers(cell).contains(&n)),
                    "README's {n} for `{name}` is not in {file}'s row {source:?}"
                );
                checked += 1;
            }
        }
    }
    assert!(checked >= 20, "only {checked} figures checked");
}
