//! `countertop cache ls | du | gc`.

use crate::CacheCommand;
use anyhow::{Result, bail};
use countertop_runner::cache::{Cache, Entry};
use std::collections::BTreeMap;
use std::path::PathBuf;

fn open(dir: Option<PathBuf>) -> Result<Cache> {
    let Some(root) = dir.or_else(Cache::default_root) else {
        bail!("no user cache folder is known here (HOME unset): give --cache DIR");
    };
    if !root.is_dir() {
        bail!("{}: no stage cache there (a run makes it; --cache DIR names another)", root.display());
    }
    Cache::open(&root)
}

fn age_days(e: &Entry) -> f64 {
    chrono::DateTime::parse_from_rfc3339(&e.meta.created_utc)
        .map(|t| (chrono::Utc::now() - t.with_timezone(&chrono::Utc)).num_seconds() as f64 / 86_400.0)
        .unwrap_or(f64::INFINITY)
}

fn human(bytes: u64) -> String {
    let b = bytes as f64;
    match b {
        b if b >= 1e9 => format!("{:.2} GB", b / 1e9),
        b if b >= 1e6 => format!("{:.1} MB", b / 1e6),
        b if b >= 1e3 => format!("{:.1} kB", b / 1e3),
        _ => format!("{bytes} B"),
    }
}

/// Run a `cache` subcommand.
pub fn cache_command(what: CacheCommand) -> Result<()> {
    match what {
        CacheCommand::Ls { cache, json } => {
            let c = open(cache)?;
            let entries = c.entries()?;
            if json {
                let rows: Vec<serde_json::Value> = entries
                    .iter()
                    .map(|(e, size)| {
                        serde_json::json!({
                            "stage": e.meta.stage, "shard": e.meta.shard, "key": e.meta.key, "bytes": size,
                            "created_utc": e.meta.created_utc, "seconds": e.meta.seconds, "path": e.dir,
                        })
                    })
                    .collect();
                println!("{}", serde_json::to_string_pretty(&rows)?);
                return Ok(());
            }
            println!("| stage | shard | size | age (days) | computed in (s) | key |");
            println!("|---|---|---|---|---|---|");
            for (e, size) in &entries {
                println!(
                    "| {} | {} | {} | {:.1} | {:.1} | {} |",
                    e.meta.stage,
                    e.meta.shard,
                    human(*size),
                    age_days(e),
                    e.meta.seconds,
                    e.meta.key.short()
                );
            }
            println!("\n{} entries in {}", entries.len(), c.root().display());
            Ok(())
        }
        CacheCommand::Du { cache } => {
            let c = open(cache)?;
            let mut per: BTreeMap<String, (usize, u64)> = BTreeMap::new();
            for (e, size) in c.entries()? {
                let s = per.entry(e.meta.stage.clone()).or_default();
                s.0 += 1;
                s.1 += size;
            }
            println!("| stage | entries | size |");
            println!("|---|---|---|");
            for (stage, (n, size)) in &per {
                println!("| {stage} | {n} | {} |", human(*size));
            }
            let total: u64 = per.values().map(|v| v.1).sum();
            println!("| all | {} | {} |", per.values().map(|v| v.0).sum::<usize>(), human(total));
            println!("\n{}", c.root().display());
            Ok(())
        }
        CacheCommand::Gc { cache, older_than, max_size, dry_run } => {
            let c = open(cache)?;
            if older_than.is_some_and(|d| d.is_nan() || d < 0.0) || max_size.is_some_and(|g| g.is_nan() || g < 0.0) {
                bail!("--older-than and --max-size take a number >= 0");
            }
            let mut entries = c.entries()?;
            // Oldest first.
            entries.sort_by(|a, b| a.0.meta.created_utc.cmp(&b.0.meta.created_utc));
            let mut total: u64 = entries.iter().map(|e| e.1).sum();
            let (mut removed, mut freed) = (0usize, 0u64);
            for (e, size) in &entries {
                let too_old = older_than.is_some_and(|d| age_days(e) > d);
                let too_big = max_size.is_some_and(|g| total as f64 > g * 1e9);
                if !(too_old || too_big) {
                    continue;
                }
                println!(
                    "{} {} {} ({})",
                    if dry_run { "would remove" } else { "removed" },
                    e.meta.stage,
                    e.meta.shard,
                    human(*size)
                );
                if !dry_run {
                    c.remove(e)?;
                }
                total -= size;
                removed += 1;
                freed += size;
            }
            let scratch = if dry_run { 0 } else { c.clean_scratch(std::time::Duration::from_secs(86_400))? };
            println!(
                "{} {removed} entries ({}), {} of leftovers of interrupted runs; {} left in {}",
                if dry_run { "would remove" } else { "removed" },
                human(freed),
                human(scratch),
                human(total),
                c.root().display()
            );
            Ok(())
        }
    }
}
