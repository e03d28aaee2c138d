//! The recording side of [`countertop_traits::Sink`]: what a plugin logs, put at the entity
//! path of the stage's scope.

use crate::{Recorder, paths, timeline};
use countertop_traits::{LogItem, Sink, SinkError};
use std::sync::atomic::{AtomicBool, Ordering};

/// Clouds logged through a sink hold at most this many points each (evenly thinned), so that
/// the dozens of levels and cluster clouds of a scene stay light in the viewer.
pub const MAX_SINK_POINTS: usize = 60_000;

/// What a stage's sink is about: which parts of the entity paths it fills in.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Scope {
    /// The scene (`world/{scene}/...`): planes, levels, clusters, cuboids, warnings.
    pub scene: Option<String>,
    /// The proposal method (`proposals3d/{method}`).
    pub method: Option<String>,
    /// The series of a classifier's curves (`plots/training_loss/{series}`), e.g.
    /// `cnn_scene_folds_fold1`.
    pub series: Option<String>,
}

impl Scope {
    /// A scene's scope.
    pub fn scene(scene: &str) -> Self {
        Self { scene: Some(scene.to_string()), ..Self::default() }
    }

    /// A proposal method's scope on a scene.
    pub fn method(scene: &str, method: &str) -> Self {
        Self { scene: Some(scene.to_string()), method: Some(method.to_string()), series: None }
    }

    /// A classifier's training curves.
    pub fn series(series: &str) -> Self {
        Self { series: Some(series.to_string()), ..Self::default() }
    }
}

/// A [`Sink`] writing to a [`Recorder`] under a [`Scope`].
pub struct ScopedSink<'a> {
    rec: &'a Recorder,
    scope: Scope,
    named: AtomicBool,
}

impl<'a> ScopedSink<'a> {
    /// A sink for `scope` on `rec`.
    pub fn new(rec: &'a Recorder, scope: Scope) -> Self {
        Self { rec, scope, named: AtomicBool::new(false) }
    }

    fn need<'s>(&self, what: &'s Option<String>, name: &str, item: &str) -> Result<&'s str, SinkError> {
        what.as_deref()
            .ok_or_else(|| SinkError(format!("{item} logged outside a {name} (the stage's sink has no {name})")))
    }
}

fn err(e: crate::RecordError) -> SinkError {
    SinkError(e.to_string())
}

/// Every `n / max`-th index, so at most about `max` remain.
fn thinned(indices: impl ExactSizeIterator<Item = u32> + Clone, max: usize) -> impl Iterator<Item = u32> {
    let step = (indices.len() / max).max(1);
    indices.step_by(step)
}

impl Sink for ScopedSink<'_> {
    fn log(&self, item: LogItem<'_>) -> Result<(), SinkError> {
        match item {
            LogItem::Planes { cloud, planes } => {
                let scene = self.need(&self.scope.scene, "scene", "planes")?;
                // Only the inliers, a colour per plane, so the rest of the cloud stays visible.
                let (mut pos, mut labels) = (Vec::new(), Vec::new());
                for (k, p) in planes.iter().enumerate() {
                    for &i in &p.inliers {
                        if let Some(q) = cloud.positions_m.get(i as usize) {
                            pos.push(*q);
                            labels.push(Some(k as u32));
                        }
                    }
                }
                self.rec.labelled_points(&paths::planes(scene), &pos, &labels, 0.004).map_err(err)
            }
            LogItem::Level { name, cloud, kept } => {
                let scene = self.need(&self.scope.scene, "scene", "a level")?;
                let idx: Vec<u32> = thinned(kept.iter().copied(), MAX_SINK_POINTS).collect();
                let level = cloud.select(&idx).map_err(|e| SinkError(e.to_string()))?;
                self.rec.cloud(&paths::level(scene, name), &level, 0.004).map_err(err)
            }
            LogItem::LevelSkipped { name, same_as, planes_removed, planes } => {
                let scene = self.need(&self.scope.scene, "scene", "a level")?;
                let text = format!(
                    "Level `{name}` removes the same {planes_removed} of {planes} planes as `{same_as}`: \
                     it has the same points, so it was not clustered again (see `{same_as}`)."
                );
                self.rec.markdown(&paths::level(scene, name), &text).map_err(err)
            }
            LogItem::WorkingCloud { voxel_m, points, of } => {
                let scene = self.need(&self.scope.scene, "scene", "the working cloud")?;
                let text = format!(
                    "The fused cloud's {of} points were thinned to {points}, one per {:.1} mm voxel \
                     (`working_voxel_m`), before planes and clusters: the planes, levels and clusters \
                     here are of the thinned cloud.",
                    1000.0 * voxel_m
                );
                self.rec.markdown(&paths::working_cloud(scene), &text).map_err(err)
            }
            LogItem::Clusters { setting, cloud, groups } => {
                let scene = self.need(&self.scope.scene, "scene", "clusters")?;
                let total: usize = groups.iter().map(|g| g.len()).sum();
                let step = (total / MAX_SINK_POINTS).max(1);
                let (mut pos, mut labels) = (Vec::new(), Vec::new());
                for (c, g) in groups.iter().enumerate() {
                    for &i in g.iter().step_by(step) {
                        if let Some(q) = cloud.positions_m.get(i as usize) {
                            pos.push(*q);
                            labels.push(Some(c as u32));
                        }
                    }
                }
                self.rec.labelled_points(&paths::clusters(scene, setting), &pos, &labels, 0.004).map_err(err)
            }
            LogItem::Cuboids { cuboids } => {
                let scene = self.need(&self.scope.scene, "scene", "cuboids")?;
                let method = self.need(&self.scope.method, "proposal method", "cuboids")?;
                if cuboids.is_empty() {
                    return Ok(());
                }
                self.rec.cuboids(&paths::proposals3d(scene, method), cuboids, &[], crate::colors::PROPOSAL).map_err(err)
            }
            LogItem::TrainingStep { step, loss, accuracy } => {
                let series = self.need(&self.scope.series, "classifier series", "a training step")?;
                for (what, v) in [("loss", loss), ("accuracy", accuracy)] {
                    let path = paths::plot(&format!("training_{what}"), series);
                    self.rec.scalar(&path, timeline::STEP, step as i64, v as f64).map_err(err)?;
                    if !self.named.load(Ordering::Relaxed) {
                        self.rec.series_name(&path, series).map_err(err)?;
                    }
                }
                self.named.store(true, Ordering::Relaxed);
                Ok(())
            }
            LogItem::Warning(text) => {
                let text = match &self.scope.scene {
                    Some(s) => format!("{s}: {text}"),
                    None => text.to_string(),
                };
                self.rec.warning(&text).map_err(err)
            }
        }
    }
}
