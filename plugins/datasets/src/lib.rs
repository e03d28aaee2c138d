//! The `[dataset]` kinds, as [`countertop_traits::DatasetSource`] plugins:
//!
//! | kind | what | its keys |
//! |---|---|---|
//! | `builtin` | the built-in benchmark, generated from the experiment's seed | `preset`, `set` |
//! | `gmu_kitchens` | GMU Kitchens on disk | `path` |
//! | `washington_v2` | Washington RGB-D Scenes v2 | `path` |
//! | `tum_rgbd` | TUM RGB-D sequences | `path`, `max_time_difference_s`, `intrinsics` |
//! | `redwood` | Redwood / Open3D RGB-D folders | `path`, `trajectory`, `intrinsics` |
//! | `bigbird` | BigBird turntable objects | `path`, `objects` |
//!
//! `scenes`, `max_scenes` and `max_frames` are the runner's, the same for every kind. The
//! readers themselves are `countertop-datasets`' (and `countertop-synth` for the built-in
//! data); each kind here is a small [`countertop_traits::DatasetSource`] over one of them.
//! Adding a dataset is a reader, a source like these, and one line in [`register`].

pub mod builtin;
pub mod disk;

pub use builtin::{Builtin, BuiltinParams, BuiltinSet};
pub use disk::IntrinsicsParams;

use countertop_traits::{DatasetSource, Registry, factory};

/// Register every dataset kind.
pub fn register(registry: &mut Registry) {
    registry
        .datasets
        .register("builtin", factory(|_, p: BuiltinParams| Ok(Box::new(Builtin(p)) as Box<dyn DatasetSource>)));
    disk::register(registry);
}
