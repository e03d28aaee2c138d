//! Which shards of a run are done: their keys, computed from their inputs' entries in the
//! stage cache without loading what they hold, and looked up there. `countertop status` and
//! a resubmission to Slurm use it.

use crate::cache::{Cache, Key, Lookup};
use crate::plan::Plan;
use crate::shards::Layer;
use crate::stages::{dataset, detection_scoring, detection_training, fusion, poses, proposal_training, proposals};
use anyhow::Result;
use countertop_traits::{LoadedScene, Registry};

/// Every layer's shards, and whether each is in the cache.
pub struct Probe {
    /// The layers.
    pub layers: Vec<Layer>,
    /// Per layer, per shard: done.
    pub done: Vec<Vec<bool>>,
}

impl Probe {
    /// Per layer, the shards that are not done.
    pub fn missing(&self) -> Vec<Vec<usize>> {
        self.done.iter().map(|d| d.iter().enumerate().filter(|(_, x)| !**x).map(|(i, _)| i).collect()).collect()
    }
}

/// The id downstream stages see of `key`'s entry, if it is there and intact.
fn id(cache: &Cache, stage: &str, key: &Key) -> Option<Key> {
    match cache.lookup(stage, key) {
        Lookup::Hit(e) => Some(key.with_deps(&e.meta.deps)),
        _ => None,
    }
}

/// Probe every shard of `plan` in `cache`.
pub fn probe(registry: &Registry, plan: &Plan, cache: &Cache) -> Result<Probe> {
    let layers = crate::shards::layers(plan)?;
    let n = plan.scenes.len();
    let (mut ds, mut po, mut fu) = (vec![None; n], vec![None; n], vec![None; n]);
    let mut props: Vec<Vec<Option<Key>>> = vec![vec![None; plan.methods.len()]; n];
    let mut done = Vec::new();
    for (si, scene) in plan.scenes.iter().enumerate() {
        ds[si] = id(cache, dataset::STAGE, &dataset::key(plan, scene));
        po[si] = ds[si].as_ref().and_then(|d| id(cache, poses::STAGE, &poses::key(plan, si, d)));
        fu[si] = po[si].as_ref().and_then(|p| id(cache, fusion::STAGE, &fusion::key(plan, p)));
    }
    // Learned proposal methods' models, per (method, fold), once their training scenes are in.
    let mut trained: std::collections::BTreeMap<(usize, usize), Option<Key>> = Default::default();
    let mut training_done = Vec::new();
    for (mi, m) in plan.methods.iter().enumerate() {
        if m.folds.is_none() {
            continue;
        }
        for (fold, (train, _)) in proposal_training::folds(plan, m)?.iter().enumerate() {
            let ids: Option<Vec<Key>> = train.iter().map(|&i| ds[i].clone()).collect();
            let t =
                ids.and_then(|ids| id(cache, proposal_training::STAGE, &proposal_training::key(plan, m, fold, &ids)));
            training_done.push(t.is_some());
            trained.insert((mi, fold), t);
        }
    }
    for si in 0..n {
        for (mi, m) in plan.methods.iter().enumerate() {
            // The model's key for a learned method (unknown until it is in the cache), none else.
            let model: Option<Option<&Key>> = match &m.folds {
                Some(_) => {
                    trained.get(&(mi, proposal_training::fold_of(plan, m, si)?)).and_then(Option::as_ref).map(Some)
                }
                None => Some(None),
            };
            if let (Some(p), Some(f), Some(model)) = (&po[si], &fu[si], model) {
                props[si][mi] = id(cache, proposals::STAGE, &proposals::key(plan, m, si, p, f, model));
            }
        }
    }
    for v in [&ds, &po, &fu] {
        done.push(v.iter().map(Option::is_some).collect());
    }
    if !trained.is_empty() {
        done.push(training_done);
    }
    done.push(props.iter().flat_map(|p| p.iter().map(Option::is_some)).collect());
    if let (Some(section), Some(k)) = (&plan.file.detection, plan.detection_method) {
        let classes = match ds.first().cloned().flatten().and_then(|_| {
            match cache.lookup(dataset::STAGE, &dataset::key(plan, &plan.scenes[0])) {
                Lookup::Hit(e) => <LoadedScene as crate::stages::Artifact>::load(&e.dir).ok(),
                _ => None,
            }
        }) {
            Some(l) => Some(crate::detection::evaluated_classes(&l.scene)),
            None => None,
        };
        let names: Vec<String> = plan.scenes.iter().map(|s| s.name.clone()).collect();
        let plans = crate::detection::fold_plans(section, &names)?;
        let seed = crate::stages::named_seed(plan.seed(), &["detection"]);
        let keys: Option<Vec<(String, Key, Key)>> =
            (0..n).map(|si| Some((names[si].clone(), ds[si].clone()?, props[si][k].clone()?))).collect();
        let (mut train, mut score) = (Vec::new(), Vec::new());
        for (bi, b) in section.baseline.iter().enumerate() {
            for (fold, pf) in plans[bi].iter().enumerate() {
                let mut ids = Vec::new();
                for r in 0..b.replicates.max(1) as usize {
                    let i = match (&keys, &classes) {
                        (Some(keys), Some(classes)) => {
                            let key =
                                detection_training::key(plan, registry, section, bi, fold, pf, r, keys, classes, seed)?;
                            id(cache, detection_training::STAGE, &key)
                        }
                        _ => None,
                    };
                    train.push(i.is_some());
                    ids.push(i);
                }
                let trained: Option<Vec<Key>> = ids.into_iter().collect();
                for &si in &pf.1 {
                    let hit = match (&trained, &keys, &classes) {
                        (Some(t), Some(keys), Some(classes)) => {
                            let scene = (keys[si].1.clone(), keys[si].2.clone());
                            let key = detection_scoring::key(section, bi, t, &scene, classes);
                            id(cache, detection_scoring::STAGE, &key).is_some()
                        }
                        _ => false,
                    };
                    score.push(hit);
                }
            }
        }
        done.push(train);
        done.push(score);
    }
    Ok(Probe { layers, done })
}

/// `countertop status RUN_DIR`: per stage, its shards done (in the cache), and, for a run
/// submitted to Slurm, running, pending and failed ones (from `squeue` and `sacct`) with each
/// failed shard's log.
pub fn status_text(registry: &Registry, run_dir: &std::path::Path, choice: &crate::CacheChoice) -> Result<String> {
    use std::collections::BTreeMap;
    if run_dir.join("results.json").is_file() && !run_dir.join(crate::rundir::MARKER).is_file() {
        return Ok(format!("{}: finished (results.json is there)\n", run_dir.display()));
    }
    let (dir, plan) = crate::shards::open_unfinished(registry, run_dir)?;
    let cache = crate::shards::cache_of(&plan, choice)?
        .ok_or_else(|| anyhow::anyhow!("status reads the stage cache: give --cache DIR (or leave out --no-cache)"))?;
    let p = probe(registry, &plan, &cache)?;
    let sub: crate::slurm::Submission = crate::artifact::read_json(&dir.join("slurm/jobs.json")).unwrap_or_default();
    let cfg = &plan.file.executor.slurm;
    // Per (stage, shard index): the Slurm state of its array task, when there is one.
    let mut states: BTreeMap<(String, usize), String> = BTreeMap::new();
    let ids: Vec<String> = sub.layers.iter().map(|l| l.1.clone()).collect();
    let job_stage: BTreeMap<&str, &str> = sub.layers.iter().map(|l| (l.1.as_str(), l.0.as_str())).collect();
    let mut record = |id: &str, state: &str| {
        if let Some((job, task)) = id.split_once('_')
            && let (Some(stage), Ok(i)) = (job_stage.get(job), task.parse::<usize>())
        {
            states.entry((stage.to_string(), i)).or_insert_with(|| state.to_string());
        }
    };
    for (id, state, _) in crate::slurm::queued(cfg, &ids).unwrap_or_default() {
        record(&id, &state);
    }
    if !ids.is_empty()
        && let Ok(out) =
            std::process::Command::new(cfg.bin_dir.as_ref().map_or_else(|| "sacct".into(), |d| d.join("sacct")))
                .args(["-n", "-X", "-P", "-o", "JobID,State", "-j", &ids.join(",")])
                .output()
    {
        for l in String::from_utf8_lossy(&out.stdout).lines() {
            if let Some((id, state)) = l.split_once('|') {
                record(id, state.split_whitespace().next().unwrap_or(state));
            }
        }
    }
    let mut s = format!(
        "{} ({}), stage cache {}\n\n| stage | shards | done | running | pending | failed | longest shard | most memory |\n|---|---|---|---|---|---|---|---|\n",
        dir.display(),
        plan.file.experiment.name,
        cache.root().display()
    );
    let mut failed_lines = Vec::new();
    for (layer, done) in p.layers.iter().zip(&p.done) {
        let (mut running, mut pending, mut failed) = (0, 0, 0);
        // The largest time and memory a finished shard's log reports (for sizing resources).
        let (mut longest, mut most): (Option<f64>, Option<u64>) = (None, None);
        for (i, d) in done.iter().enumerate() {
            let log = crate::shards::log_path(&dir, &layer.stage, i);
            if *d {
                let text = std::fs::read_to_string(&log);
                if let Some((secs, mib)) = text.ok().and_then(|l| crate::shards::taken(&l, &layer.stage, i)) {
                    longest = Some(longest.map_or(secs, |x| x.max(secs)));
                    most = most.max(mib);
                }
                continue;
            }
            match states.get(&(layer.stage.clone(), i)).map(String::as_str) {
                Some("RUNNING") | Some("COMPLETING") | Some("CONFIGURING") => running += 1,
                Some("PENDING") | None if !log.is_file() => pending += 1,
                Some("PENDING") => pending += 1,
                other => {
                    failed += 1;
                    failed_lines.push(format!(
                        "- {} {} ({}): {}",
                        layer.stage,
                        layer.shards[i],
                        other.unwrap_or("not done"),
                        log.display()
                    ));
                }
            }
        }
        let n_done = done.iter().filter(|d| **d).count();
        let longest = longest.map_or("-".to_string(), |x| format!("{x:.1} s"));
        let most = most.map_or("-".to_string(), |x| format!("{x} MiB"));
        s += &format!(
            "| {} | {} | {n_done} | {running} | {pending} | {failed} | {longest} | {most} |\n",
            layer.stage,
            done.len()
        );
    }
    if !failed_lines.is_empty() {
        s += "\nFailed (their logs):\n";
        s += &failed_lines.join("\n");
        s += "\n\nThe same `countertop run` command submits (or runs) only the shards that are not done.\n";
    }
    Ok(s)
}
