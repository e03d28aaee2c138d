//! The `slurm` executor: countertop plans, Slurm schedules. Each layer of the run's shards is
//! one job array (`countertop shard RUN_DIR STAGE $SLURM_ARRAY_TASK_ID`), submitted to depend
//! on the previous layer (`--dependency=afterok:`), and a last job joins them into the run
//! directory (`countertop run RUN_DIR/config.toml --out FINAL --executor inline`: every stage
//! loads from the cache). The scripts are written into `RUN_DIR.partial/slurm/` and are plain
//! `sbatch` scripts: `sbatch` of one of them runs its shards again by hand. Submitting the same
//! run again submits only the shards that are not in the cache yet.

use crate::config::{SlurmResources, SlurmSection};
use crate::shards::Layer;
use anyhow::{Context as _, Result, bail};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::Command;

/// What a stage's shard asks for unless `[executor.slurm.resources.<stage>]` says otherwise:
/// sized from runs of the built-in `small` preset.
pub fn default_resources(stage: &str) -> SlurmResources {
    let (time, mem, cpus) = match stage {
        "dataset" => ("00:30:00", "4G", 2),
        "poses" => ("00:30:00", "2G", 1),
        "fusion" => ("00:30:00", "4G", 2),
        "proposals" => ("01:00:00", "6G", 2),
        "detection_training" => ("04:00:00", "8G", 2),
        "detection_scoring" => ("02:00:00", "6G", 2),
        _ => ("01:00:00", "8G", 2),
    };
    SlurmResources { time: Some(time.into()), mem: Some(mem.into()), cpus_per_task: Some(cpus) }
}

fn resources(cfg: &SlurmSection, stage: &str) -> SlurmResources {
    let d = default_resources(stage);
    let r = cfg.resources.get(stage).cloned().unwrap_or_default();
    SlurmResources { time: r.time.or(d.time), mem: r.mem.or(d.mem), cpus_per_task: r.cpus_per_task.or(d.cpus_per_task) }
}

/// The job ids of a submission, in `slurm/jobs.json`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Submission {
    /// Per layer submitted: the stage, the job id, the shard indices.
    pub layers: Vec<(String, String, Vec<usize>)>,
    /// The join job.
    pub join: Option<String>,
}

fn quote(p: &Path) -> String {
    format!("'{}'", p.display().to_string().replace('\'', "'\\''"))
}

fn command(cfg: &SlurmSection, name: &str) -> PathBuf {
    cfg.bin_dir.as_ref().map_or_else(|| PathBuf::from(name), |d| d.join(name))
}

fn header(cfg: &SlurmSection, name: &str, stage: &str, log: &str) -> String {
    let r = resources(cfg, stage);
    let mut s = format!("#!/bin/bash\n#SBATCH --job-name={name}\n#SBATCH --output={log}\n");
    if let Some(c) = r.cpus_per_task {
        s += &format!("#SBATCH --cpus-per-task={c}\n");
    }
    if let Some(m) = r.mem {
        s += &format!("#SBATCH --mem={m}\n");
    }
    if let Some(t) = r.time {
        s += &format!("#SBATCH --time={t}\n");
    }
    for (k, v) in [("partition", &cfg.partition), ("account", &cfg.account), ("qos", &cfg.qos)] {
        if let Some(v) = v {
            s += &format!("#SBATCH --{k}={v}\n");
        }
    }
    for a in &cfg.extra_args {
        s += &format!("#SBATCH {a}\n");
    }
    s
}

/// Run a Slurm command; its output, or an error with the command and Slurm's message.
fn slurm(cfg: &SlurmSection, name: &str, args: &[String]) -> Result<String> {
    let prog = command(cfg, name);
    let shown = format!("{} {}", prog.display(), args.join(" "));
    let out = Command::new(&prog).args(args).output().map_err(|e| {
        anyhow::anyhow!(
            "cannot run `{shown}`: {e} (the slurm executor needs Slurm's commands on PATH, or [executor.slurm] bin_dir; \
             scripts/slurm-local.sh starts a one-node cluster)"
        )
    })?;
    if !out.status.success() {
        bail!(
            "`{shown}` failed ({}): {}{}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim(),
            String::from_utf8_lossy(&out.stdout).trim()
        );
    }
    Ok(String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// Write `script` to `path` and submit it after job `after` (if any); its job id.
fn write_and_submit(cfg: &SlurmSection, path: &Path, script: &str, after: Option<&str>) -> Result<String> {
    std::fs::write(path, script).with_context(|| format!("{}: cannot write", path.display()))?;
    let mut args = vec!["--parsable".to_string()];
    if let Some(p) = after {
        args.push(format!("--dependency=afterok:{p}"));
    }
    args.push(path.display().to_string());
    let id = sbatch(cfg, &args, path)?;
    // `--parsable` prints `id` or `id;cluster`.
    Ok(id.split(';').next().unwrap_or(&id).to_string())
}

/// `sbatch` a script; a refusal names the script and the options it asked for.
fn sbatch(cfg: &SlurmSection, args: &[String], script: &Path) -> Result<String> {
    slurm(cfg, "sbatch", args).map_err(|e| {
        let text = std::fs::read_to_string(script).unwrap_or_default();
        let opts: Vec<&str> = text.lines().filter_map(|l| l.strip_prefix("#SBATCH ")).collect();
        e.context(format!(
            "Slurm refused {} (its options: {}; set them in [executor.slurm])",
            script.display(),
            opts.join(" ")
        ))
    })
}

/// Which of `ids` are still in Slurm's queue (pending or running), as `(job id, state, reason)`.
pub fn queued(cfg: &SlurmSection, ids: &[String]) -> Result<Vec<(String, String, String)>> {
    if ids.is_empty() {
        return Ok(Vec::new());
    }
    let out =
        slurm(cfg, "squeue", &["-h".into(), "-r".into(), "-o".into(), "%i|%T|%r".into(), "-j".into(), ids.join(",")])
            // A job Slurm has forgotten makes squeue fail ("Invalid job id"): then none is queued.
            .unwrap_or_default();
    Ok(out
        .lines()
        .filter_map(|l| {
            let mut p = l.split('|');
            Some((p.next()?.to_string(), p.next()?.to_string(), p.next().unwrap_or("").to_string()))
        })
        .collect())
}

/// Submit the layers' missing shards (`missing[k]`: indices of layer `k` not in the cache) and
/// the join. `exe` is the countertop program, `final_dir` where the run ends up.
#[allow(clippy::too_many_arguments)]
pub fn submit(
    cfg: &SlurmSection,
    run_dir: &Path,
    final_dir: &Path,
    experiment: &str,
    layers: &[Layer],
    missing: &[Vec<usize>],
    cache: &Path,
    exe: &Path,
) -> Result<Submission> {
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let (run_dir, final_dir, cache, exe) = (abs(run_dir), abs(final_dir), abs(cache), abs(exe));
    let sdir = run_dir.join("slurm");
    let logs = run_dir.join("logs");
    for d in [&sdir, &logs] {
        std::fs::create_dir_all(d).with_context(|| format!("{}: cannot create", d.display()))?;
    }
    // Jobs of an earlier submission that can never run (a shard they wait for failed or was
    // cancelled) are ours: cancelled before the new ones go in.
    let earlier: Submission = crate::artifact::read_json(&sdir.join("jobs.json")).unwrap_or_default();
    let ids: Vec<String> = earlier.layers.iter().map(|l| l.1.clone()).chain(earlier.join.clone()).collect();
    let active = queued(cfg, &ids)?;
    let dead: Vec<&String> = active
        .iter()
        .filter(|(_, state, reason)| state == "PENDING" && reason.contains("DependencyNeverSatisfied"))
        .map(|(id, _, _)| id)
        .collect();
    if active.len() > dead.len() {
        let alive: Vec<String> =
            active.iter().filter(|(id, _, _)| !dead.contains(&id)).map(|(id, s, _)| format!("{id} {s}")).collect();
        bail!(
            "{}: this run is still being computed by Slurm jobs {} (squeue); wait for them, or scancel them and submit again",
            run_dir.display(),
            alive.join(", ")
        );
    }
    if !dead.is_empty() {
        let mut jobs: Vec<String> = dead.iter().map(|d| d.split('_').next().unwrap_or(d).to_string()).collect();
        jobs.sort();
        jobs.dedup();
        slurm(cfg, "scancel", &jobs)?;
    }
    let mut sub = Submission::default();
    let mut previous: Option<String> = None;
    for (k, (layer, todo)) in layers.iter().zip(missing).enumerate() {
        if todo.is_empty() {
            continue;
        }
        let name = format!("ct-{experiment}-{}", layer.stage);
        let log = format!("{}/{}-%4a.log", logs.display(), layer.stage);
        let list: Vec<String> = todo.iter().map(usize::to_string).collect();
        let mut script = header(cfg, &name, &layer.stage, &log);
        script += &format!("#SBATCH --array={}%{}\n", list.join(","), cfg.max_parallel);
        script += &format!(
            "# countertop: {} shard(s) of stage {} (shards.json names them); `sbatch` this file to run them again.\n\
             set -euo pipefail\nexport RAYON_NUM_THREADS=\"${{SLURM_CPUS_PER_TASK:-1}}\"\n\
             exec {} shard {} {} \"$SLURM_ARRAY_TASK_ID\" --cache {}\n",
            todo.len(),
            layer.stage,
            quote(&exe),
            quote(&run_dir),
            layer.stage,
            quote(&cache)
        );
        let id =
            write_and_submit(cfg, &sdir.join(format!("{k}-{}.sbatch", layer.stage)), &script, previous.as_deref())?;
        sub.layers.push((layer.stage.clone(), id.clone(), todo.clone()));
        previous = Some(id);
    }
    let mut script = header(cfg, &format!("ct-{experiment}-join"), "join", &format!("{}/join.log", logs.display()));
    script += &format!(
        "# countertop: joins the shards into {} (every stage loads from the cache).\nset -euo pipefail\n\
         exec {} run {} --out {} --executor inline --cache {}\n",
        final_dir.display(),
        quote(&exe),
        quote(&run_dir.join("config.toml")),
        quote(&final_dir),
        quote(&cache)
    );
    let path = sdir.join(format!("{}-join.sbatch", layers.len()));
    sub.join = Some(write_and_submit(cfg, &path, &script, previous.as_deref())?);
    crate::artifact::write_json(&sdir.join("jobs.json"), &sub)?;
    Ok(sub)
}

/// Follow a submission until its join job has left the queue, with a progress bar over the
/// layers; then the run directory is there, or the join's log says why not.
pub fn wait(cfg: &SlurmSection, sub: &Submission, run_dir: &Path, final_dir: &Path, quiet: bool) -> Result<()> {
    let ids: Vec<String> = sub.layers.iter().map(|l| l.1.clone()).chain(sub.join.clone()).collect();
    let total: usize = sub.layers.iter().map(|l| l.2.len()).sum::<usize>() + 1;
    let pb = crate::stages::bar(total as u64, "Slurm jobs".into(), quiet);
    loop {
        let q = queued(cfg, &ids)?;
        let left: usize = q.len();
        pb.set_position(total.saturating_sub(left) as u64);
        if q.is_empty() {
            break;
        }
        if q.iter().all(|(_, s, r)| s == "PENDING" && r.contains("DependencyNeverSatisfied")) {
            let _ = slurm(cfg, "scancel", &ids);
            break;
        }
        if crate::interrupt::requested() {
            pb.finish_and_clear();
            anyhow::bail!(
                "stopped following the jobs (Ctrl-C); they go on on the cluster: `countertop status {}`, or `scancel {}` to stop them",
                run_dir.display(),
                ids.join(" ")
            );
        }
        std::thread::sleep(std::time::Duration::from_secs(2));
    }
    pb.finish_and_clear();
    if !final_dir.join("results.json").is_file() {
        bail!(
            "the Slurm jobs ended but {} is not complete: see {} (countertop status {}); the same command submits what is missing",
            final_dir.display(),
            run_dir.join("logs").display(),
            run_dir.display()
        );
    }
    Ok(())
}

/// `countertop run` with the `slurm` executor: the shards not in the cache yet are submitted,
/// and the join; with `opts.wait`, followed to the end.
pub fn run_on_slurm(
    registry: &countertop_traits::Registry,
    plan: &crate::plan::Plan,
    dir: crate::rundir::RunDir,
    cache: Option<&crate::cache::Cache>,
    opts: &crate::RunOptions,
) -> Result<crate::RunOutput> {
    let Some(c) = cache else {
        bail!(
            "the `slurm` executor needs the stage cache (its shards hand their results on through it): drop --no-cache"
        )
    };
    let probe = crate::status::probe(registry, plan, c)?;
    crate::rundir::write_file(&dir.file("shards.json"), serde_json::to_string_pretty(&probe.layers)?.as_bytes())?;
    let cfg = &plan.file.executor.slurm;
    let exe = crate::local::shard_program()?;
    let name = &plan.file.experiment.name;
    let sub = submit(cfg, &dir.partial, &dir.final_dir, name, &probe.layers, &probe.missing(), c.root(), &exe)?;
    if !opts.quiet {
        for (stage, id, todo) in &sub.layers {
            eprintln!("submitted stage {stage}: job {id} ({} shards)", todo.len());
        }
        eprintln!("submitted the join: job {}", sub.join.as_deref().unwrap_or("?"));
    }
    let (partial, final_dir) = (dir.partial.clone(), dir.final_dir.clone());
    drop(dir); // the join job takes the run directory's lock
    if !opts.wait {
        return Ok(crate::RunOutput { dir: final_dir, results: serde_json::Value::Null, submitted: Some(sub) });
    }
    wait(cfg, &sub, &partial, &final_dir, opts.quiet)?;
    let results = crate::artifact::read_json(&final_dir.join("results.json"))?;
    Ok(crate::RunOutput { dir: final_dir, results, submitted: None })
}
