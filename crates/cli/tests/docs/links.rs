//! Internal links of the README and the book: every relative link and image must name a file
//! that exists, and every `#anchor` a heading of the page it points into (mdBook checks
//! neither).

use pulldown_cmark::{Event, HeadingLevel, Options, Parser, Tag, TagEnd};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Component, Path, PathBuf};

/// The id mdBook gives a heading whose text (markup removed) is `text`: letters and digits
/// lower-cased, `_` and `-` kept, white space to `-`, the rest dropped.
pub fn slug(text: &str) -> String {
    let plain: String = text.chars().filter(|c| *c != '`' && *c != '*').collect();
    plain
        .chars()
        .filter_map(|c| {
            if c.is_alphanumeric() || c == '_' || c == '-' {
                Some(c.to_lowercase().next().unwrap_or(c))
            } else if c.is_whitespace() {
                Some('-')
            } else {
                None
            }
        })
        .collect()
}

/// A page's links (destination, line) and heading ids (duplicates numbered as mdBook does).
struct Page {
    links: Vec<(String, usize)>,
    ids: BTreeSet<String>,
    includes: Vec<(String, usize)>,
}

fn read_page(text: &str) -> Page {
    let line_of = |offset: usize| text[..offset.min(text.len())].matches('\n').count() + 1;
    let mut links = Vec::new();
    let mut ids = BTreeSet::new();
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    let mut heading: Option<String> = None;
    for (event, range) in
        Parser::new_ext(text, Options::ENABLE_TABLES | Options::ENABLE_HEADING_ATTRIBUTES).into_offset_iter()
    {
        match event {
            Event::Start(Tag::Heading { level, id, .. }) => {
                let _: HeadingLevel = level;
                if let Some(id) = id {
                    ids.insert(id.to_string());
                }
                heading = Some(String::new());
            }
            Event::End(TagEnd::Heading(_)) => {
                if let Some(h) = heading.take() {
                    let base = slug(&h);
                    let n = seen.entry(base.clone()).or_insert(0);
                    ids.insert(if *n == 0 { base.clone() } else { format!("{base}-{n}") });
                    *n += 1;
                }
            }
            Event::Text(t) | Event::Code(t) => {
                if let Some(h) = heading.as_mut() {
                    h.push_str(&t);
                }
            }
            Event::Start(Tag::Link { dest_url, .. }) | Event::Start(Tag::Image { dest_url, .. }) => {
                links.push((dest_url.to_string(), line_of(range.start)));
            }
            _ => {}
        }
    }
    let mut includes = Vec::new();
    for (n, line) in text.lines().enumerate() {
        if let Some(rest) = line.trim().strip_prefix("{{#include ") {
            includes.push((rest.trim_end_matches("}}").trim().to_string(), n + 1));
        }
    }
    Page { links, ids, includes }
}

fn normalise(p: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::ParentDir => {
                out.pop();
            }
            Component::CurDir => {}
            c => out.push(c),
        }
    }
    out
}

fn md_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries {
        let p = e.unwrap().path();
        if p.is_dir() {
            md_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "md") {
            out.push(p);
        }
    }
}

/// Every broken link of README.md, CONTRIBUTING.md, ARCHITECTURE.md and docs/src/**/*.md, as
/// `file:line: what`. A link from a book page must stay inside docs/src (the built book holds
/// nothing else); a file a book page includes (`{{#include ...}}`) may hold no relative link,
/// as it is read from two places.
pub fn broken(workspace: &Path) -> Vec<String> {
    let book = normalise(&workspace.join("docs/src"));
    let mut files =
        vec![workspace.join("README.md"), workspace.join("CONTRIBUTING.md"), workspace.join("ARCHITECTURE.md")];
    md_files(&book, &mut files);
    let files: Vec<PathBuf> = files.into_iter().map(|f| normalise(&f)).filter(|f| f.is_file()).collect();
    let pages: BTreeMap<PathBuf, Page> =
        files.iter().map(|f| (f.clone(), read_page(&std::fs::read_to_string(f).unwrap()))).collect();
    let mut included = BTreeSet::new();
    let mut problems = Vec::new();
    let show = |p: &Path| p.strip_prefix(normalise(workspace)).unwrap_or(p).display().to_string();
    for (file, page) in &pages {
        for (inc, line) in &page.includes {
            let target = normalise(&file.parent().unwrap().join(inc.split(':').next().unwrap_or(inc)));
            if !target.is_file() {
                problems.push(format!("{}:{line}: {{{{#include {inc}}}}}: no such file", show(file)));
            }
            included.insert(target);
        }
    }
    for (file, page) in &pages {
        let in_book = file.starts_with(&book);
        for (dest, line) in &page.links {
            if dest.contains("://") || dest.starts_with("mailto:") {
                continue;
            }
            if included.contains(file) {
                problems.push(format!(
                    "{}:{line}: `{dest}`: this file is included in a book page, so a relative link in it cannot resolve from both places; name the file in code instead",
                    show(file)
                ));
                continue;
            }
            let (path, anchor) = match dest.split_once('#') {
                Some((p, a)) => (p, Some(a)),
                None => (dest.as_str(), None),
            };
            let target = if path.is_empty() { file.clone() } else { normalise(&file.parent().unwrap().join(path)) };
            if !target.exists() {
                problems.push(format!("{}:{line}: `{dest}`: no such file ({})", show(file), show(&target)));
                continue;
            }
            if in_book && !target.starts_with(&book) {
                problems.push(format!(
                    "{}:{line}: `{dest}`: outside docs/src, so not in the built book; name the file in code instead",
                    show(file)
                ));
            }
            if let Some(a) = anchor {
                match pages.get(&target) {
                    Some(p) if p.ids.contains(a) => {}
                    Some(_) => problems.push(format!(
                        "{}:{line}: `{dest}`: {} has no heading `#{a}`",
                        show(file),
                        show(&target)
                    )),
                    None => problems
                        .push(format!("{}:{line}: `{dest}`: an anchor into a file that is not a page", show(file))),
                }
            }
        }
    }
    problems
}
