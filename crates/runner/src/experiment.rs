//! Running an experiment: the plan, the run directory, then the stages, then the report.

use crate::cache::Cache;
use crate::config::ExecutorKind;
use crate::plan::Plan;
use crate::rundir::{Marker, RunDir, write_file};
use crate::stages::scene::{self, Until};
use crate::stages::{RunCtx, evaluation};
use anyhow::{Context as _, Result};
use countertop_pipeline::eval::RecallAccumulator;
use countertop_record::Recorder;
use countertop_traits::Registry;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Which stage cache a run uses.
#[derive(Debug, Clone, Default, PartialEq)]
pub enum CacheChoice {
    /// None: every stage runs, nothing is kept (`--no-cache`; the library's default).
    #[default]
    Off,
    /// This folder (`--cache DIR`).
    Dir(PathBuf),
    /// The experiment's `[cache]` section, else `$COUNTERTOP_CACHE`, else the user's cache
    /// folder (`countertop run` without either flag).
    FromConfig,
}

/// How to run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// `--set KEY=VALUE` overrides, applied in order.
    pub overrides: Vec<String>,
    /// Output directory; default `recordings/<experiment>/<timestamp>/`.
    pub out: Option<PathBuf>,
    /// The command line, for `env.json`.
    pub command_line: Vec<String>,
    /// Hide progress bars and stage lines.
    pub quiet: bool,
    /// Apply the file's `experiment.reduced` overrides first (the reduced schedule).
    pub reduced: bool,
    /// The stage cache.
    pub cache: CacheChoice,
    /// With the `slurm` executor: follow the jobs until the run is finished (else `run`
    /// returns once they are submitted).
    pub wait: bool,
    /// Stream the recording to a viewer too (`--spawn`, `--connect ADDR`), besides run.rrd.
    pub viewer: Option<countertop_record::Viewer>,
}

/// What a finished run produced.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// The run directory.
    pub dir: PathBuf,
    /// `results.json`, parsed (`null` while Slurm jobs are computing it).
    pub results: serde_json::Value,
    /// The Slurm jobs submitted (the `slurm` executor without `wait`).
    pub submitted: Option<crate::slurm::Submission>,
}

/// Name of the recall-against-IoU figure (file stem and recording entity).
pub const RECALL_PLOT: &str = "recall_vs_iou";

pub(crate) fn open_cache(plan: &Plan, choice: &CacheChoice) -> Result<Option<Cache>> {
    let root = match choice {
        CacheChoice::Off => return Ok(None),
        CacheChoice::Dir(d) => d.clone(),
        CacheChoice::FromConfig if !plan.file.cache.enabled => return Ok(None),
        CacheChoice::FromConfig => match plan.file.cache.dir.clone().or_else(Cache::default_root) {
            Some(d) => d,
            None => anyhow::bail!("no user cache folder is known here (HOME unset): give --cache DIR or --no-cache"),
        },
    };
    Ok(Some(Cache::open(&root)?))
}

/// The hash of the resolved configuration: what makes two runs "the same run" (the cache and
/// executor settings aside, which change no result).
pub(crate) fn config_key(plan: &Plan) -> String {
    let mut t = plan.resolved.clone();
    t.remove("cache");
    t.remove("executor");
    crate::cache::Key::of("run", 1, &crate::cache::toml_json(&toml::Value::Table(t))).0
}

/// Run an experiment file and write its run directory.
pub fn run(registry: &Registry, experiment: &Path, opts: &RunOptions) -> Result<RunOutput> {
    let started = Instant::now();
    // 1. Everything that can be wrong with the configuration is found before any output.
    let mut overrides = if opts.reduced { crate::config::reduced_overrides(experiment)? } else { Vec::new() };
    overrides.extend(opts.overrides.iter().cloned());
    let mut plan = Plan::build(registry, experiment, overrides)?;
    let cache = open_cache(&plan, &opts.cache)?;

    // 2. The run directory: new, or the interrupted run of this configuration.
    let name = plan.file.experiment.name.clone();
    let stamp = chrono::Utc::now().format("%Y-%m-%dT%H-%M-%SZ").to_string();
    let marker = Marker {
        config_key: config_key(&plan),
        experiment: name.clone(),
        started_utc: stamp.clone(),
        reduced: opts.reduced,
    };
    let parent = PathBuf::from("recordings").join(&name);
    let final_dir = opts.out.clone().unwrap_or_else(|| {
        RunDir::find_interrupted(&parent, &marker.config_key).unwrap_or_else(|| parent.join(&stamp))
    });
    let dir = RunDir::create(final_dir, &marker)?;
    // This run's `--reduced`, or that of the run it continues (a Slurm join).
    plan.reduced = dir.reduced;
    if dir.resumed && !opts.quiet {
        eprintln!("continuing the interrupted run in {}", dir.partial.display());
    }
    let header = format!(
        "# countertop resolved configuration\n# experiment file: {}\n# overrides: {:?}\n\n",
        experiment.display(),
        plan.overrides
    );
    write_file(&dir.file("config.toml"), (header + &toml::to_string_pretty(&plan.resolved)?).as_bytes())?;
    let env = serde_json::json!({
        "countertop_version": env!("CARGO_PKG_VERSION"),
        "rerun_sdk_version": "0.36.3",
        "seed": plan.seed(),
        "command_line": opts.command_line,
        "experiment_file": experiment.display().to_string(),
        "overrides": plan.overrides,
        "started_utc": stamp,
        "resumed": dir.resumed,
        "cache": cache.as_ref().map(|c| c.root().display().to_string()),
        "os": std::env::consts::OS,
        "arch": std::env::consts::ARCH,
        "threads": rayon::current_num_threads(),
        "git_commit": option_env!("COUNTERTOP_GIT_COMMIT"),
    });
    write_file(&dir.file("env.json"), serde_json::to_string_pretty(&env)?.as_bytes())?;

    // Shards on a Slurm cluster: submitted (only those not in the cache yet), then joined there.
    if plan.file.executor.kind == ExecutorKind::Slurm {
        return crate::slurm::run_on_slurm(registry, &plan, dir, cache.as_ref(), opts);
    }

    // 3. The recording (its layout has a tab per scene), then the stages.
    let scene_names: Vec<String> = plan.scenes.iter().map(|s| s.name.clone()).collect();
    // Its id names the configuration (a changed `--set` is another recording, so two runs
    // opened together stay apart in the viewer; a resumed run keeps its id), and its name the
    // run directory (the viewer's Sources panel).
    let rec = Recorder::to_file_and_viewer(
        &dir.file("run.rrd"),
        &format!("{name}-seed{}-{}", plan.seed(), &marker.config_key[..12]),
        plan.file.recording.max_points as usize,
        Some(countertop_record::blueprint_with_methods(
            &scene_names,
            &plan.methods.iter().map(|m| m.name.clone()).collect::<Vec<_>>(),
            &[RECALL_PLOT],
        )),
        opts.viewer.as_ref(),
    )?;
    let run_name = dir.final_dir.file_name().map_or_else(|| name.clone(), |n| n.to_string_lossy().into_owned());
    rec.set_name(&format!("{name} {run_name}"))?;
    // Scratch space (generated turntables, parts without a cache) is the run's own: what an
    // interrupted run left there may be half written, so it starts empty.
    let scratch = dir.file("scratch");
    if scratch.exists() {
        std::fs::remove_dir_all(&scratch).with_context(|| format!("{}: cannot clear", scratch.display()))?;
    }
    // The shards first, when another executor runs them: then every stage here loads.
    if plan.file.executor.kind == ExecutorKind::Local {
        let Some(c) = &cache else {
            anyhow::bail!(
                "the `local` executor needs the stage cache (its shards hand their results on through it): drop --no-cache"
            )
        };
        let layers = crate::shards::layers(&plan)?;
        write_file(&dir.file("shards.json"), serde_json::to_string_pretty(&layers)?.as_bytes())?;
        if let Err(e) =
            crate::local::run_layers(&dir.partial, &layers, c.root(), plan.file.executor.jobs as usize, opts.quiet)
        {
            rec.finish()?;
            return Err(stopped(e, &dir));
        }
    }
    let mut rc = RunCtx::new(cache, Some(rec), &dir.partial, scratch.clone(), opts.quiet)?;
    // 4. The report. Stopped (Ctrl-C) or failed, what was recorded up to there is finished
    // all the same (a readable recording) and the run directory stays `.partial`, resumable.
    let outcome = run_stages(&mut rc, registry, &plan, &scratch).and_then(|(runs, recall, csv, detection)| {
        crate::report::write(&rc, &plan, &dir, runs, recall, &csv, detection, started)
    });
    if let Some(rec) = rc.rec.take() {
        rec.finish()?;
    }
    let json = outcome.map_err(|e| stopped(e, &dir))?;
    let dir = dir.finish()?;
    Ok(RunOutput { dir, results: json, submitted: None })
}

/// An interrupted run's error says where the run is and how to go on.
fn stopped(e: anyhow::Error, dir: &RunDir) -> anyhow::Error {
    if !crate::interrupt::is_interrupted(&e) {
        return e;
    }
    let done = "stages finished so far are in the cache";
    e.context(format!(
        "stopped; the run stays in {} ({done}): run the same command again to continue it",
        dir.partial.display()
    ))
}

type StagesOut = (
    Vec<scene::SceneRun>,
    Vec<RecallAccumulator>,
    String,
    Option<std::collections::BTreeMap<String, crate::detection::BaselineResult>>,
);

/// The stages of every scene, then detection.
fn run_stages(rc: &mut RunCtx, registry: &Registry, plan: &Plan, scratch: &Path) -> Result<StagesOut> {
    let mut recall = vec![RecallAccumulator::default(); plan.methods.len() * plan.datasets.len()];
    let mut matches_csv = String::from(evaluation::MATCHES_HEADER);
    let mut runs = Vec::with_capacity(plan.scenes.len());
    for si in 0..plan.scenes.len() {
        if let Some(r) = scene::run_scene(rc, plan, si, Until::All, &mut recall, &mut matches_csv)? {
            runs.push(r);
        }
    }
    let detection = match &plan.file.detection {
        Some(section) => Some(crate::detection::run_all(rc, registry, plan, section, &runs, scratch, None)?),
        None => None,
    };
    let _ = std::fs::remove_dir_all(scratch);
    Ok((runs, recall, matches_csv, detection))
}
