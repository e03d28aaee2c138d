//! The `countertop` command line, as a library so that a user's own `main` can register
//! plugins and then offer the very same commands:
//!
//! ```no_run
//! fn main() -> std::process::ExitCode {
//!     let mut registry = countertop_runner::builtin_registry();
//!     // registry.clusterers.register("my_clusterer", countertop_traits::factory(...));
//!     countertop_cli::main_with(registry)
//! }
//! ```

use anyhow::{Context as _, Result, bail};
use clap::{Parser, Subcommand};
use countertop_runner::{RunOptions, run};
use countertop_synth::Preset;
use countertop_traits::Registry;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// countertop: a workbench for multi-view RGB-D object instance detection (GMU Kitchens).
#[derive(Debug, Parser)]
#[command(name = "countertop", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run an experiment file and write a run directory (run.rrd, config.toml, results.json,
    /// results.md, plots, env.json).
    #[command(
        after_help = "Examples:\n  countertop run experiments/smoke.toml\n  countertop run experiments/smoke.toml --set clusterer.kind=euclidean --set experiment.seed=3\n  countertop run experiments/smoke.toml --out /tmp/run1\n\nThen: rerun <run dir>/run.rrd"
    )]
    Run {
        /// The experiment file (TOML; see experiments/ and the README).
        experiment: PathBuf,
        /// Override a value: KEY=VALUE with a dotted key, e.g. `proposals.radii_m=[0.02]`.
        /// The value is TOML; a bare word is a string. Repeatable.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Write the run here instead of recordings/<experiment>/<timestamp>/ (must not exist
        /// or be empty).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// No progress bars.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Generate the built-in benchmark and write it to disk (colour and depth PNGs in the GMU
    /// Kitchens layout, poses and ground truth as JSON).
    #[command(after_help = "Example:\n  countertop synth --preset tiny --seed 0 --out data/tiny")]
    Synth {
        /// `tiny` (one kitchen, 12 frames at 240x135) or `small` (nine kitchens, 60 frames at 640x360).
        #[arg(long, default_value = "tiny")]
        preset: String,
        /// Seed; scene k uses seed + k.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output directory (must not exist or be empty).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
    /// Describe a run directory, a recording (.rrd) or a generated dataset.
    #[command(
        after_help = "Examples:\n  countertop inspect recordings/smoke/<timestamp>\n  countertop inspect run.rrd --json\n  countertop inspect data/tiny"
    )]
    Inspect {
        /// A run directory, an .rrd file, or a dataset written by `countertop synth`.
        path: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

/// Parse the process arguments and run, with `registry` providing the plugin kinds. Errors go
/// to stderr with their context chain, and the exit code is 1.
pub fn main_with(registry: Registry) -> ExitCode {
    let cli = Cli::parse();
    match execute(&registry, cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::FAILURE
        }
    }
}

/// Run a parsed command.
pub fn execute(registry: &Registry, cli: Cli) -> Result<()> {
    match cli.command {
        Command::Run { experiment, set, out, quiet } => {
            let opts = RunOptions { overrides: set, out, command_line: std::env::args().collect(), quiet };
            let out = run(registry, &experiment, &opts)?;
            println!("run written to {}", out.dir.display());
            if let Some(p) = out.results.get("proposals").and_then(|p| p.as_object()) {
                for (method, rep) in p {
                    let avg = rep.pointer("/recall_at_0.5/avg").and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
                    let ppf = rep.get("proposals_per_frame").and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
                    println!("  {method}: recall@0.5 {:.1}% with {ppf:.0} proposals per frame", 100.0 * avg);
                }
            }
            println!("look at it with: rerun {}", out.dir.join("run.rrd").display());
            Ok(())
        }
        Command::Synth { preset, seed, out } => synth(&preset, seed, &out),
        Command::Inspect { path, json } => inspect(&path, json),
    }
}

fn parse_preset(name: &str) -> Result<Preset> {
    Preset::ALL.iter().find(|(n, _)| *n == name).map(|(_, p)| *p).ok_or_else(|| {
        anyhow::anyhow!(
            "--preset {name:?} is not a preset; known presets: {}",
            Preset::ALL.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
        )
    })
}

fn synth(preset: &str, seed: u64, out: &Path) -> Result<()> {
    let preset = parse_preset(preset)?;
    if out.exists() && std::fs::read_dir(out)?.next().is_some() {
        bail!("{}: already exists and is not empty", out.display());
    }
    let partial = out.with_extension("partial");
    if partial.exists() {
        std::fs::remove_dir_all(&partial)?;
    }
    let scenes = countertop_synth::generate(preset, seed);
    let total: u64 = scenes.iter().map(|s| s.poses.len() as u64).sum();
    let pb = indicatif::ProgressBar::new(total).with_message("rendering");
    for s in &scenes {
        let scene = countertop_synth::to_scene(s);
        let dir = partial.join(&scene.name);
        std::fs::create_dir_all(dir.join("Images"))?;
        std::fs::create_dir_all(dir.join("Depths"))?;
        let mut frames = Vec::new();
        for (f, frame) in scene.frames.iter().enumerate() {
            let images = frame.load()?;
            images.color.write(&dir.join("Images").join(format!("{}.png", frame.name)))?;
            images.depth.write_png_u16(&dir.join("Depths").join(format!("depth_{}.png", f + 1)), 1000.0)?;
            let pose = frame
                .world_from_camera
                .as_ref()
                .map(|p| serde_json::json!({"q_wxyz": p.quaternion_wxyz(), "t": p.center()}));
            frames.push(serde_json::json!({"name": frame.name, "world_from_camera": pose}));
            pb.inc(1);
        }
        let gt = scene.ground_truth.as_ref();
        let info = serde_json::json!({
            "scene": scene.name,
            "seed": s.seed,
            "intrinsics": s.intrinsics,
            "classes": scene.classes,
            "frames": frames,
            "objects": gt.map(|g| g.objects.iter().map(|o| serde_json::json!({
                "instance": o.instance, "class": scene.classes.name(o.class), "segment_points": o.segment_in_world_m.len()
            })).collect::<Vec<_>>()),
            "boxes_per_frame": gt.map(|g| &g.boxes_per_frame),
        });
        std::fs::write(dir.join("ground_truth.json"), serde_json::to_string_pretty(&info)?)
            .with_context(|| format!("writing {}", dir.display()))?;
    }
    pb.finish_and_clear();
    if out.exists() {
        std::fs::remove_dir(out)?;
    }
    std::fs::rename(&partial, out)?;
    println!("{} scenes written to {}", scenes.len(), out.display());
    Ok(())
}

fn inspect(path: &Path, json: bool) -> Result<()> {
    if path.is_file() && path.extension().is_some_and(|e| e == "rrd") {
        let tree = countertop_record::inspect::entity_tree(path)?;
        if json {
            println!("{}", serde_json::to_string_pretty(&tree)?);
        } else {
            for (entity, comps) in &tree {
                println!("{entity}  [{}]", comps.iter().cloned().collect::<Vec<_>>().join(", "));
            }
        }
        return Ok(());
    }
    if path.join("results.json").is_file() {
        let text = std::fs::read_to_string(path.join("results.json"))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("{}: not JSON", path.join("results.json").display()))?;
        if json {
            println!("{}", serde_json::to_string_pretty(&v)?);
        } else {
            let md = std::fs::read_to_string(path.join("results.md")).unwrap_or_default();
            println!("{md}");
        }
        return Ok(());
    }
    if path.is_dir() {
        // A generated dataset: one folder per scene with ground_truth.json.
        let mut rows = Vec::new();
        let mut entries: Vec<_> = std::fs::read_dir(path)?.filter_map(|e| e.ok()).map(|e| e.path()).collect();
        entries.sort();
        for scene in entries.iter().filter(|p| p.join("ground_truth.json").is_file()) {
            let gt_path = scene.join("ground_truth.json");
            let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&gt_path)?)
                .with_context(|| format!("{}: not JSON", gt_path.display()))?;
            let objects = v["objects"].as_array().map_or(0, |a| a.len());
            let frames = v["frames"].as_array().map_or(0, |a| a.len());
            let points: u64 =
                v["objects"].as_array().map_or(0, |a| a.iter().filter_map(|o| o["segment_points"].as_u64()).sum());
            rows.push(
                serde_json::json!({"scene": v["scene"], "objects": objects, "frames": frames, "object_points": points}),
            );
        }
        if rows.is_empty() {
            bail!(
                "{}: not a run directory (no results.json), a recording (.rrd), or a dataset written by `countertop synth` (no */ground_truth.json)",
                path.display()
            );
        }
        if json {
            println!("{}", serde_json::to_string_pretty(&rows)?);
        } else {
            println!("| scene | objects | frames | object surface points |\n|---|---|---|---|");
            for r in rows {
                println!(
                    "| {} | {} | {} | {} |",
                    r["scene"].as_str().unwrap_or("?"),
                    r["objects"],
                    r["frames"],
                    r["object_points"]
                );
            }
        }
        return Ok(());
    }
    bail!("{}: no such file or directory", path.display())
}
