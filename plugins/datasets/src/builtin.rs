//! `kind = "builtin"`: the built-in benchmark, generated in memory from the experiment's seed
//! (the same scenes `countertop synth --seed` writes).

use countertop_synth::Preset;
use countertop_traits::{Context, DatasetSource, LoadedScene, PluginError, TurntableSource};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which built-in scenes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BuiltinSet {
    /// The kitchens (the GMU-like scenes).
    #[default]
    Kitchens,
    /// The easy table-top scenes (Washington-like: one table, 3 to 6 objects of five
    /// categories, 640x480).
    Easy,
}

/// Parameters of `kind = "builtin"`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BuiltinParams {
    /// `tiny` (tests), `small` (the demo) or `paper` (Table 1's frame counts at 1920x1080).
    pub preset: Preset,
    /// `kitchens` (the GMU-like scenes) or `easy` (Washington-like).
    #[serde(default)]
    pub set: BuiltinSet,
}

/// The built-in dataset.
#[derive(Debug, Clone)]
pub struct Builtin(pub BuiltinParams);

/// Seeds of the easy scenes, as `countertop synth` writes them.
const EASY_SEED_OFFSET: u64 = 500;

fn preset_named(name: &str) -> Result<Preset, PluginError> {
    Preset::ALL
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, p)| *p)
        .ok_or_else(|| PluginError::bad_input("builtin", format!("{name:?} is not a preset (tiny, small, paper)")))
}

impl Builtin {
    fn synth(
        &self,
        name: &str,
        seed: u64,
        max_frames: Option<usize>,
    ) -> Result<countertop_synth::SynthScene, PluginError> {
        let mut s = match self.0.set {
            BuiltinSet::Kitchens => {
                countertop_synth::generate(self.0.preset, seed).into_iter().find(|s| s.name == name)
            }
            BuiltinSet::Easy => {
                let (n, frames) = countertop_synth::washington::easy_dimensions(self.0.preset);
                (0..n)
                    .map(|k| {
                        countertop_synth::washington::generate_easy(
                            k,
                            seed.wrapping_add(EASY_SEED_OFFSET + k as u64),
                            frames,
                        )
                    })
                    .find(|s| s.name == name)
            }
        }
        .ok_or_else(|| PluginError::bad_input("builtin", format!("{name:?} is not a scene of this preset")))?;
        if let Some(n) = max_frames {
            s.poses.truncate(n);
        }
        Ok(s)
    }
}

impl DatasetSource for Builtin {
    fn name(&self) -> &str {
        "builtin"
    }

    fn label(&self) -> String {
        match self.0.set {
            BuiltinSet::Kitchens => "kitchens".into(),
            BuiltinSet::Easy => "easy".into(),
        }
    }

    fn scenes(&self) -> Result<Vec<String>, PluginError> {
        // Names do not depend on the seed.
        Ok(match self.0.set {
            BuiltinSet::Kitchens => countertop_synth::generate(self.0.preset, 0).into_iter().map(|s| s.name).collect(),
            BuiltinSet::Easy => {
                let (n, frames) = countertop_synth::washington::easy_dimensions(self.0.preset);
                (0..n).map(|k| countertop_synth::washington::generate_easy(k, 0, frames.min(1)).name).collect()
            }
        })
    }

    fn load(&self, name: &str, max_frames: Option<usize>, ctx: &Context) -> Result<LoadedScene, PluginError> {
        let s = self.synth(name, ctx.seed, max_frames)?;
        let classes = match self.0.set {
            BuiltinSet::Kitchens => countertop_synth::scene::class_set(&s.library),
            BuiltinSet::Easy => countertop_synth::washington::washington_classes(),
        };
        // With a work folder (the dataset stage gives one), each frame is written there as it
        // is rendered, so a scene of any length takes one frame's memory; without one (tests,
        // benches), in memory.
        let Some(work) = ctx.work_dir else {
            let scene = countertop_synth::scene::to_scene_with_classes(&s, classes);
            return Ok(LoadedScene { scene, notes: Vec::new(), warnings: Vec::new(), made_dir: None });
        };
        let dir = work.join("rendered");
        let scene = countertop_synth::scene::to_scene_in(&s, classes, &dir).map_err(|e| PluginError::External {
            plugin: "builtin".into(),
            message: format!("{}: writing the rendered frames: {e}", dir.display()),
        })?;
        Ok(LoadedScene { scene, notes: Vec::new(), warnings: Vec::new(), made_dir: Some(dir) })
    }

    fn turntables(
        &self,
        preset: Option<&str>,
        dir: &Path,
        ctx: &Context,
    ) -> Result<Option<TurntableSource>, PluginError> {
        let preset = preset.map(preset_named).transpose()?.unwrap_or(self.0.preset);
        let io = |what: &str, e: std::io::Error| PluginError::External {
            plugin: "builtin".into(),
            message: format!("{}: writing the built-in {what}: {e}", dir.display()),
        };
        std::fs::create_dir_all(dir).map_err(|e| io("turntables", e))?;
        Ok(Some(match self.0.set {
            BuiltinSet::Kitchens => {
                let objects = dir.join("BigBird");
                if !objects.is_dir() {
                    countertop_synth::turntable::write_turntables(preset, dir, || ())
                        .map_err(|e| io("turntables", e))?;
                    countertop_synth::turntable::write_backgrounds(preset, ctx.seed, dir, || ())
                        .map_err(|e| io("backgrounds", e))?;
                }
                TurntableSource { objects, layout: "bigbird".into(), backgrounds: dir.join("backgrounds") }
            }
            BuiltinSet::Easy => {
                use countertop_synth::washington_objects::{write_table_backgrounds, write_washington_objects};
                let objects = dir.join("rgbd-dataset");
                if !objects.is_dir() {
                    write_washington_objects(preset, dir, || ()).map_err(|e| io("Washington-layout objects", e))?;
                    write_table_backgrounds(preset, ctx.seed, dir, || ())
                        .map_err(|e| io("table-top backgrounds", e))?;
                }
                TurntableSource {
                    objects,
                    layout: "washington_objects".into(),
                    backgrounds: dir.join("table_backgrounds"),
                }
            }
        }))
    }

    fn turntables_key(&self, preset: Option<&str>, ctx: &Context) -> Option<String> {
        let preset = preset.map(str::to_string).unwrap_or_else(|| format!("{:?}", self.0.preset).to_lowercase());
        Some(format!("builtin {:?} preset {preset} seed {}", self.0.set, ctx.seed))
    }
}
