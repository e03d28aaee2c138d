//! The `local` executor: each layer's shards as `countertop shard` processes on this machine,
//! `jobs` at a time, each with its share of the cores; a shard's output goes to
//! `logs/<stage>-<index>.log` in the run directory. A failed shard stops the run after its
//! layer, naming the shard and its log; the run stays resumable.

use crate::shards::Layer;
use anyhow::{Context as _, Result, bail};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The program that runs shards: `$COUNTERTOP_EXE`, else this very binary (a user's own
/// `main` with its own plugins runs its shards too).
pub fn shard_program() -> Result<PathBuf> {
    if let Some(p) = std::env::var_os("COUNTERTOP_EXE").filter(|p| !p.is_empty()) {
        return Ok(PathBuf::from(p));
    }
    std::env::current_exe().context("finding this program, to run its shards")
}

/// Run every layer's shards, `jobs` processes at a time.
pub fn run_layers(run_dir: &Path, layers: &[Layer], cache: &Path, jobs: usize, quiet: bool) -> Result<()> {
    let exe = shard_program()?;
    let logs = run_dir.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("{}: cannot create", logs.display()))?;
    // The run's own thread count (`--threads`, RAYON_NUM_THREADS, else every core), shared out.
    let cores = rayon::current_num_threads();
    let threads = (cores / jobs.max(1)).max(1);
    for layer in layers {
        let t = Instant::now();
        let mut todo: Vec<usize> = (0..layer.shards.len()).rev().collect();
        let mut running: Vec<(usize, Child)> = Vec::new();
        let mut failed: Vec<(usize, PathBuf)> = Vec::new();
        while (!todo.is_empty() && !crate::interrupt::requested()) || !running.is_empty() {
            // Asked to stop: no new shard starts; the running ones get the signal too and stop
            // after their stage.
            while running.len() < jobs.max(1)
                && !crate::interrupt::requested()
                && let Some(i) = todo.pop()
            {
                let log = crate::shards::log_path(run_dir, &layer.stage, i);
                let out = std::fs::File::create(&log).with_context(|| format!("{}: cannot create", log.display()))?;
                let err = out.try_clone()?;
                let child = Command::new(&exe)
                    .arg("shard")
                    .arg(run_dir)
                    .arg(&layer.stage)
                    .arg(i.to_string())
                    .arg("--cache")
                    .arg(cache)
                    .env("RAYON_NUM_THREADS", threads.to_string())
                    .stdin(Stdio::null())
                    .stdout(out)
                    .stderr(err)
                    .spawn()
                    .with_context(|| {
                        format!("starting {} shard {} {} {i}", exe.display(), run_dir.display(), layer.stage)
                    })?;
                running.push((i, child));
            }
            std::thread::sleep(Duration::from_millis(25));
            let mut k = 0;
            while k < running.len() {
                match running[k].1.try_wait()? {
                    Some(status) => {
                        let (i, _) = running.swap_remove(k);
                        let log = crate::shards::log_path(run_dir, &layer.stage, i);
                        if !status.success() {
                            failed.push((i, log));
                        }
                    }
                    None => k += 1,
                }
            }
        }
        if crate::interrupt::requested() {
            return Err(
                crate::interrupt::Interrupted { stage: layer.stage.clone(), shard: "(local executor)".into() }.into()
            );
        }
        if !failed.is_empty() {
            let list: Vec<String> = failed
                .iter()
                .map(|(i, log)| format!("{} {} (shard {i}): see {}", layer.stage, layer.shards[*i], log.display()))
                .collect();
            bail!(
                "{} of {} shards of stage {} failed:\n  {}\nthe run stays resumable: fix the cause and run the same command again",
                failed.len(),
                layer.shards.len(),
                layer.stage,
                list.join("\n  ")
            );
        }
        if !quiet {
            eprintln!(
                "layer {}: {} shards in {:.1} s ({jobs} at a time)",
                layer.stage,
                layer.shards.len(),
                t.elapsed().as_secs_f64()
            );
        }
    }
    Ok(())
}
