//! Running an experiment: the plan, the run directory, then the stages, then the report.

use crate::cache::Cache;
use crate::config::ExecutorKind;
use crate::plan::Plan;
use crate::report::SceneSummary;
use crate::rundir::{Marker, RunDir, write_file};
use crate::stages::{self, RunCtx, dataset, evaluation, fusion, poses, proposals};
use anyhow::{Context as _, Result};
use countertop_core::{Proposal2d, Scene};
use countertop_pipeline::eval::RecallAccumulator;
use countertop_record::Recorder;
use countertop_traits::Registry;
use indicatif::{ProgressBar, ProgressStyle};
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

pub(crate) fn bar(len: u64, msg: String, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len).with_message(msg);
    if let Ok(style) = ProgressStyle::with_template("{spinner} {msg:28} [{bar:30}] {pos}/{len} {elapsed}") {
        pb.set_style(style.progress_chars("=> "));
    }
    pb
}

/// A scene after the proposal stages: what the detection stages and the report need of it.
pub struct SceneRun {
    /// The scene, its frames carrying their poses.
    pub scene: Scene,
    /// The dataset stage's key and the detection method's proposals' key.
    pub keys: (crate::cache::Key, crate::cache::Key),
    /// The detection method's proposals per frame.
    pub detection_proposals: Vec<Vec<Proposal2d>>,
    /// Its row of results.json.
    pub summary: SceneSummary,
}

fn open_cache(plan: &Plan, choice: &CacheChoice) -> Result<Option<Cache>> {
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
fn config_key(plan: &Plan) -> String {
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
    let plan = Plan::build(registry, experiment, overrides)?;
    let cache = open_cache(&plan, &opts.cache)?;

    // 2. The run directory: new, or the interrupted run of this configuration.
    let name = plan.file.experiment.name.clone();
    let stamp = chrono::Utc::now().format("%Y-%m-%dT%H-%M-%SZ").to_string();
    let marker = Marker { config_key: config_key(&plan), experiment: name.clone(), started_utc: stamp.clone() };
    let parent = PathBuf::from("recordings").join(&name);
    let final_dir = opts.out.clone().unwrap_or_else(|| {
        RunDir::find_interrupted(&parent, &marker.config_key).unwrap_or_else(|| parent.join(&stamp))
    });
    let dir = RunDir::create(final_dir, &marker)?;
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
        let Some(c) = &cache else {
            anyhow::bail!(
                "the `slurm` executor needs the stage cache (its shards hand their results on through it): drop --no-cache"
            )
        };
        let probe = crate::status::probe(registry, &plan, c)?;
        write_file(&dir.file("shards.json"), serde_json::to_string_pretty(&probe.layers)?.as_bytes())?;
        let cfg = &plan.file.executor.slurm;
        let exe = crate::local::shard_program()?;
        let sub = crate::slurm::submit(
            cfg,
            &dir.partial,
            &dir.final_dir,
            &name,
            &probe.layers,
            &probe.missing(),
            c.root(),
            &exe,
        )?;
        if !opts.quiet {
            for (stage, id, todo) in &sub.layers {
                eprintln!("submitted stage {stage}: job {id} ({} shards)", todo.len());
            }
            eprintln!("submitted the join: job {}", sub.join.as_deref().unwrap_or("?"));
        }
        let (partial, final_dir) = (dir.partial.clone(), dir.final_dir.clone());
        drop(dir); // the join job takes the run directory's lock
        if !opts.wait {
            return Ok(RunOutput { dir: final_dir, results: serde_json::Value::Null, submitted: Some(sub) });
        }
        crate::slurm::wait(cfg, &sub, &partial, &final_dir, opts.quiet)?;
        let results = crate::artifact::read_json(&final_dir.join("results.json"))?;
        return Ok(RunOutput { dir: final_dir, results, submitted: None });
    }

    // 3. The recording (its layout has a tab per scene), then the stages.
    let scene_names: Vec<String> = plan.scenes.iter().map(|s| s.name.clone()).collect();
    let rec = Recorder::to_file(
        &dir.file("run.rrd"),
        &format!("{name}-seed{}", plan.seed()),
        plan.file.recording.max_points as usize,
        Some(countertop_record::blueprint(&scene_names, &[RECALL_PLOT])),
    )?;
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
        crate::local::run_layers(&dir.partial, &layers, c.root(), plan.file.executor.jobs as usize, opts.quiet)?;
    }
    let mut rc = RunCtx::new(cache, Some(rec), &dir.partial, scratch.clone(), opts.quiet)?;
    let mut recall = vec![RecallAccumulator::default(); plan.methods.len() * plan.datasets.len()];
    let mut matches_csv = String::from(evaluation::MATCHES_HEADER);
    let mut runs = Vec::with_capacity(plan.scenes.len());
    for si in 0..plan.scenes.len() {
        if let Some(r) = run_scene(&mut rc, &plan, si, Until::All, &mut recall, &mut matches_csv)? {
            runs.push(r);
        }
    }
    let detection = match &plan.file.detection {
        Some(section) => Some(crate::detection::run_all(&mut rc, registry, &plan, section, &runs, &scratch, None)?),
        None => None,
    };
    let _ = std::fs::remove_dir_all(&scratch);

    // 4. The report.
    let json = crate::report::write(&rc, &plan, &dir, runs, recall, &matches_csv, detection, started)?;
    if let Some(rec) = rc.rec.take() {
        rec.finish()?;
    }
    let dir = dir.finish()?;
    Ok(RunOutput { dir, results: json, submitted: None })
}

/// How far a scene goes through the stages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Until {
    /// Every stage and the evaluation (a run).
    All,
    /// Up to its dataset, poses or fusion stage (0, 1, 2): a shard of that stage.
    Layer(usize),
    /// Up to one method's proposals: a proposals shard, or the input of a detection shard.
    Method(usize),
}

/// One scene through the stages up to the evaluation of its proposals (`until` stops earlier,
/// for a shard: `None` before the proposals, a run without a summary after them).
fn run_scene(
    rc: &mut RunCtx,
    plan: &Plan,
    si: usize,
    until: Until,
    recall: &mut [RecallAccumulator],
    matches_csv: &mut String,
) -> Result<Option<SceneRun>> {
    let planned = &plan.scenes[si];
    let ds = dataset::run(rc, plan, planned)?;
    if until == Until::Layer(0) {
        return Ok(None);
    }
    let p = poses::run(rc, plan, si, &ds.value.scene, &ds.id)?;
    let scene = p.value.apply(&ds.value.scene);
    if until == Until::Layer(1) {
        return Ok(None);
    }
    let f = fusion::run(rc, plan, &scene, &p.id)?;
    if until == Until::Layer(2) {
        return Ok(None);
    }
    if let Until::Method(k) = until {
        let set = proposals::run(rc, plan, &plan.methods[k], si, &scene, &f.value.0, &p.id, &f.id)?;
        let summary = SceneSummary { name: scene.name.clone(), ..SceneSummary::default() };
        return Ok(Some(SceneRun {
            scene,
            keys: (ds.id, set.id),
            detection_proposals: set.value.0.per_frame,
            summary,
        }));
    }
    let min_visible = plan.file.evaluation.min_visible_fraction;
    let gt = evaluation::gt_per_frame(&scene, min_visible);
    let mut sets = Vec::with_capacity(plan.methods.len());
    for (mi, m) in plan.methods.iter().enumerate() {
        let set = proposals::run(rc, plan, m, si, &scene, &f.value.0, &p.id, &f.id)?;
        let name = plan.result_name(mi, planned.dataset);
        let key = evaluation::key(plan, &set.id, &ds.id);
        let shard = format!("{}/{}", m.name, scene.name);
        let e = evaluation::run(rc, &key, &shard, &scene, &gt, &set.value.0.per_frame, &name)?;
        recall[mi * plan.datasets.len() + planned.dataset].merge(&e.value.recall);
        matches_csv.push_str(&e.value.matches_csv);
        sets.push(set);
    }
    let mut warnings = ds.value.warnings.clone();
    warnings.extend(p.value.warnings.iter().cloned());
    if let Some(rec) = rc.rec() {
        let shown: Vec<(&str, &[Vec<Proposal2d>])> =
            plan.methods.iter().zip(&sets).map(|(m, s)| (m.name.as_str(), s.value.0.per_frame.as_slice())).collect();
        evaluation::log_frames(rec, &scene, &gt, &shown, plan.file.recording.max_frames_logged as usize)?;
        for w in &warnings {
            rec.warning(&format!("{}: {w}", scene.name))?;
        }
    }
    let summary = SceneSummary {
        name: scene.name.clone(),
        frames: scene.frames.len(),
        registered_frames: scene.frames.iter().filter(|f| f.world_from_camera.is_some()).count(),
        objects: scene.ground_truth.as_ref().map_or(0, |g| g.objects.len()),
        fused_points: f.value.0.len(),
        planes: sets.iter().map(|s| s.value.0.planes.len()).max().unwrap_or(0),
        proposals3d: plan
            .methods
            .iter()
            .zip(&sets)
            .map(|(m, s)| (m.name.clone(), s.value.0.proposals3d.len()))
            .collect(),
        scale: p.value.scale.clone(),
        loader_notes: ds.value.notes.clone(),
        warnings,
    };
    let (detection_proposals, proposals_key) = match plan.detection_method {
        Some(k) => {
            let s = sets.swap_remove(k);
            (s.value.0.per_frame, s.id)
        }
        None => (Vec::new(), ds.id.clone()),
    };
    Ok(Some(SceneRun { scene, keys: (ds.id, proposals_key), detection_proposals, summary }))
}

/// An unfinished run directory (`<dir>.partial`, or the `<dir>` it will become) and the plan of
/// its resolved configuration, checked to be the configuration the run was started with.
pub fn open_unfinished(registry: &Registry, run_dir: &Path) -> Result<(PathBuf, Plan)> {
    let dir = if run_dir.join(crate::rundir::MARKER).is_file() {
        run_dir.to_path_buf()
    } else {
        let name = run_dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        run_dir.with_file_name(format!("{name}.partial"))
    };
    let marker: Marker =
        serde_json::from_slice(&std::fs::read(dir.join(crate::rundir::MARKER)).with_context(|| {
            format!(
                "{}: not an unfinished run directory (no {}); `countertop run` with an executor makes one",
                run_dir.display(),
                crate::rundir::MARKER
            )
        })?)
        .with_context(|| format!("{}: its {} is not readable", dir.display(), crate::rundir::MARKER))?;
    let plan = Plan::build(registry, &dir.join("config.toml"), Vec::new())?;
    if config_key(&plan) != marker.config_key {
        anyhow::bail!("{}: config.toml is not the configuration this run was started with", dir.display());
    }
    Ok((dir, plan))
}

/// The stage cache a plan's run uses (`None` without one).
pub fn cache_of(plan: &Plan, choice: &CacheChoice) -> Result<Option<Cache>> {
    open_cache(plan, choice)
}

/// `countertop shard RUN_DIR STAGE INDEX`: compute one shard of a run whose directory
/// (`<dir>.partial`, as `run` with an executor made it) holds its resolved configuration;
/// every stage it needs comes from the cache. The same command on any machine that sees the
/// run directory and the cache gives the same artifact.
pub fn run_shard(
    registry: &Registry,
    run_dir: &Path,
    stage: &str,
    index: usize,
    choice: &CacheChoice,
    quiet: bool,
) -> Result<()> {
    let (dir, plan) = open_unfinished(registry, run_dir)?;
    let cache = open_cache(&plan, choice)?
        .ok_or_else(|| anyhow::anyhow!("a shard hands its result on through the stage cache: give --cache DIR"))?;
    let (shard, name) = crate::shards::shard(&plan, stage, index)?;
    let scratch = dir.join(format!("scratch-{stage}-{index}"));
    if scratch.exists() {
        std::fs::remove_dir_all(&scratch).with_context(|| format!("{}: cannot clear", scratch.display()))?;
    }
    let mut rc = RunCtx::new(Some(cache), None, &dir, scratch.clone(), quiet)?;
    rc.target = Some((stage.to_string(), name));
    let (mut recall, mut csv) =
        (vec![RecallAccumulator::default(); plan.methods.len() * plan.datasets.len()], String::new());
    match shard {
        crate::shards::Shard::Scene { layer, si } => {
            run_scene(&mut rc, &plan, si, Until::Layer(layer), &mut recall, &mut csv)?;
        }
        crate::shards::Shard::Proposals { mi, si } => {
            run_scene(&mut rc, &plan, si, Until::Method(mi), &mut recall, &mut csv)?;
        }
        crate::shards::Shard::Detection(focus) => {
            let (Some(section), Some(k)) = (&plan.file.detection, plan.detection_method) else {
                anyhow::bail!("stage {stage}: this run has no [detection]")
            };
            let mut runs = Vec::new();
            for si in 0..plan.scenes.len() {
                runs.extend(run_scene(&mut rc, &plan, si, Until::Method(k), &mut recall, &mut csv)?);
            }
            crate::detection::run_all(&mut rc, registry, &plan, section, &runs, &scratch, Some(focus))?;
        }
    }
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(())
}

pub use stages::logged_frames;
