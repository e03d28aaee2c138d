//! Training checkpoints of burn modules: `model.bpk` (burnpack), `optim.bpk` (the optimiser's
//! state, SGD's momentum buffers) and `state.json` (whatever the trainer needs to resume,
//! with a fingerprint). Shared by the AlexNet classifier and the RPN proposal plugin.

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::path::Path;

/// Write a checkpoint into `dir` (created when missing). `state.json` goes last, through a
/// rename, and is removed first: a checkpoint counts only when its state exists, so one cut
/// short by a kill is never resumed from.
pub fn save<M: Module + Clone, S: Serialize>(
    dir: &Path,
    model: &M,
    optim: &ModuleOptimizer,
    state: &S,
) -> Result<(), String> {
    let io = |what: &str, e: &dyn std::fmt::Display| format!("cannot write {}: {e}", dir.join(what).display());
    std::fs::create_dir_all(dir).map_err(|e| io("", &e))?;
    let _ = std::fs::remove_file(dir.join("state.json"));
    model.clone().save_file(dir.join("model.bpk")).map_err(|e| io("model.bpk", &e))?;
    optim.save(dir.join("optim.bpk")).map_err(|e| io("optim.bpk", &e))?;
    let json = serde_json::to_string_pretty(state).map_err(|e| io("state.json", &e))?;
    std::fs::write(dir.join("state.json.tmp"), json).map_err(|e| io("state.json.tmp", &e))?;
    std::fs::rename(dir.join("state.json.tmp"), dir.join("state.json")).map_err(|e| io("state.json", &e))
}

/// The checkpoint in `dir` when its state is there and `accept`s (its fingerprint matches):
/// the model and optimiser read from it, and the state. Otherwise `model` and `optim` as
/// given and `None`. A state file that cannot be parsed, or weights that cannot be read, are
/// errors naming the file.
pub fn load<M: Module, S: DeserializeOwned>(
    dir: &Path,
    model: M,
    optim: ModuleOptimizer,
    accept: impl Fn(&S) -> bool,
) -> Result<(M, ModuleOptimizer, Option<S>), String> {
    let state_path = dir.join("state.json");
    let Ok(text) = std::fs::read_to_string(&state_path) else { return Ok((model, optim, None)) };
    let state: S =
        serde_json::from_str(&text).map_err(|e| format!("{}: not a checkpoint state: {e}", state_path.display()))?;
    if !accept(&state) {
        return Ok((model, optim, None));
    }
    let model = model
        .try_load_file(dir.join("model.bpk"))
        .map_err(|e| format!("cannot read {}: {e}", dir.join("model.bpk").display()))?;
    let optim = optim
        .load(dir.join("optim.bpk"))
        .map_err(|e| format!("cannot read {}: {e}", dir.join("optim.bpk").display()))?;
    Ok((model, optim, Some(state)))
}
