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

#[cfg(test)]
mod tests {
    use super::*;

    fn registry() -> Registry {
        let mut r = Registry::default();
        register(&mut r);
        r
    }

    #[test]
    fn the_built_in_sets_pass_the_dataset_conformance_suite() {
        let r = registry();
        let invalid = [("preset = \"huge\"", "preset"), ("preset = \"tiny\"\nset = \"hard\"", "set"), ("", "preset")];
        countertop_traits::conformance::dataset(&r, "builtin", "preset = \"tiny\"", &invalid);
        countertop_traits::conformance::dataset(&r, "builtin", "preset = \"tiny\"\nset = \"easy\"", &[]);
    }

    #[test]
    fn the_layouts_on_disk_pass_the_dataset_conformance_suite() {
        let tmp = tempfile::tempdir().expect("a temporary folder");
        let dir = tmp.path();
        let tiny = countertop_synth::generate(countertop_synth::Preset::Tiny, 0);
        countertop_synth::write::write_kitchen(&tiny[0], dir, || ()).expect("the tiny kitchen is written");
        countertop_synth::washington::write_easy_scenes(countertop_synth::Preset::Tiny, 0, dir, || ())
            .expect("the tiny easy scene is written");
        let r = registry();
        let path = format!("path = {:?}", dir.display().to_string());
        countertop_traits::conformance::dataset(
            &r,
            "gmu_kitchens",
            &path,
            &[("path = 3", "path"), ("paths = \"x\"", "paths")],
        );
        countertop_traits::conformance::dataset(&r, "washington_v2", &path, &[("", "path")]);
        countertop_traits::conformance::refuses(
            "tum_rgbd",
            &[("path = \"x\"\nmax_time_difference_s = -1.0", "max_time_difference_s")],
            |t| r.datasets.build("dataset", t),
        );
        countertop_traits::conformance::refuses(
            "redwood",
            &[(
                "path = \"x\"\nintrinsics = { width = 0, height = 1, fx = 1.0, fy = 1.0, cx = 0.0, cy = 0.0 }",
                "intrinsics.width",
            )],
            |t| r.datasets.build("dataset", t),
        );
    }
}
