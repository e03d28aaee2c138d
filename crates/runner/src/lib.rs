//! # countertop-runner: experiment files in, run directories out
//!
//! `countertop run EXPERIMENT.toml` is [`run`]: the file is read, `--set` overrides applied,
//! every section checked (unknown keys refused, wrong types and out-of-range values named),
//! every `kind` built from the [`Registry`] ([`plan::Plan`]), and only then is a run directory
//! made:
//!
//! ```text
//! recordings/<experiment>/<timestamp>/
//!   run.rrd          the Rerun recording of every stage
//!   config.toml      the resolved configuration (defaults filled in)
//!   results.json     machine-readable results (docs/src/reference/run-directory.md), with every stage's key
//!   results.md       the tables, with the paper's numbers beside ours
//!   recall_vs_iou.png
//!   gt_matches.csv   every ground-truth box's best proposal
//!   env.json         versions, seed, command line
//! ```
//!
//! The run is a sequence of [`stages`], each a function from its inputs and its part of the
//! configuration to a typed artifact kept in the stage [`cache`]: a second run loads what did
//! not change, and a run killed half way continues where it stopped. The directory is written
//! as `<dir>.partial` (with a marker naming its configuration) and renamed when complete, so an
//! interrupted run never looks finished, and the same command continues it.

#![warn(missing_docs)]

pub mod artifact;
pub mod cache;
pub mod config;
pub mod detection;
pub mod experiment;
pub mod interrupt;
pub mod local;
pub mod paper;
pub mod plan;
pub mod plot;
pub mod report;
pub mod rundir;
pub mod shards;
pub mod slurm;
pub mod stages;
pub mod status;

pub use config::{ExperimentFile, load_experiment};
pub use experiment::{CacheChoice, RunOptions, RunOutput, run};
pub use shards::run_shard;

use countertop_traits::Registry;

/// A registry with every built-in plugin. A user's own `main` can register more kinds on it
/// (or replace built-ins) and pass it to [`run`] (or to `countertop_cli::main_with`, which
/// offers the whole command line):
///
/// ```
/// let registry = countertop_runner::builtin_registry();
/// assert!(registry.clusterers.kinds().contains(&"mean_shift"));
///
/// // Any section of an experiment file builds its plugin from here, checked.
/// let planes: toml::Value = toml::from_str("kind = \"hough\"\n[hough]\nmin_plane_size = 800").unwrap();
/// let built = registry.plane_detectors.build("planes", &planes).unwrap();
/// assert_eq!(built.plugin.name(), "hough");
/// // Every default filled in, as the run's config.toml writes it.
/// assert_eq!(built.resolved["hough"]["min_plane_size"].as_integer(), Some(800));
///
/// let typo: toml::Value = toml::from_str("kind = \"hough\"\nmin_plane_sise = 800").unwrap();
/// let Err(e) = registry.plane_detectors.build("planes", &typo) else { panic!("a typo was accepted") };
/// assert!(e.to_string().contains("did you mean `min_plane_size`"), "{e}");
/// ```
pub fn builtin_registry() -> Registry {
    let mut r = Registry::default();
    countertop_plugin_datasets::register(&mut r);
    countertop_plugin_poses::register(&mut r);
    countertop_plugin_ransac::register(&mut r);
    countertop_plugin_euclidean::register(&mut r);
    countertop_plugin_meanshift::register(&mut r);
    countertop_plugin_hough::register(&mut r);
    countertop_plugin_proposals3d::register(&mut r);
    countertop_plugin_selective_search::register(&mut r);
    countertop_plugin_bing::register(&mut r);
    countertop_plugin_rpn::register(&mut r);
    countertop_plugin_hmp_svm::register(&mut r);
    countertop_plugin_alexnet::register(&mut r);
    r
}
