//! The `[dataset]` kinds, as [`countertop_traits::DatasetSource`] plugins:
//!
//! | kind | what | its keys |
//! |---|---|---|
//! | `builtin` | the built-in benchmark, generated from the experiment's seed | `preset`, `set` |
//! | `gmu_kitchens` | GMU Kitchens on disk | `path` |
//! | `washington_v2` | Washington RGB-D Scenes v2 | `path` |
//! | `tum_rgbd` | TUM RGB-D sequences | `path`, `max_time_difference_s`, `intrinsics` |
//! | `redwood` | Redwood / Open3D RGB-D folders | `path`, `trajectory`, `intrinsics` |
//! | `rgbd_folder` | a folder of one's own RGB-D frames or PCD clouds | `path`, `intrinsics`, `depth_units_per_m` |
//! | `shelf_tote` | the APC 2016 Shelf & Tote benchmark | `path`, `poses`, `calibration` |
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
        // TUM, Redwood and BigBird folders of two 32x24 frames each, written here.
        let png = |path: &std::path::Path, depth: bool| {
            std::fs::create_dir_all(path.parent().expect("a parent")).expect("a folder");
            if depth {
                image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(32, 24, image::Luma([1500])).save(path)
            } else {
                image::RgbImage::from_pixel(32, 24, image::Rgb([90, 60, 30])).save(path)
            }
            .expect("an image is written");
        };
        let tum = dir.join("tum/rgbd_dataset_freiburg1_x");
        let (mut rgb, mut depth) = (String::new(), String::new());
        for k in 0..2 {
            png(&tum.join(format!("rgb/{k}.0.png")), false);
            png(&tum.join(format!("depth/{k}.0.png")), true);
            rgb += &format!("{k}.0 rgb/{k}.0.png\n");
            depth += &format!("{k}.0 depth/{k}.0.png\n");
        }
        std::fs::write(tum.join("rgb.txt"), rgb).expect("rgb.txt");
        std::fs::write(tum.join("depth.txt"), depth).expect("depth.txt");
        let redwood = dir.join("redwood/seq");
        for k in 0..2 {
            png(&redwood.join(format!("color/{k:05}.png")), false);
            png(&redwood.join(format!("depth/{k:05}.png")), true);
        }
        let bigbird = dir.join("bb/BigBird/red_bull");
        std::fs::create_dir_all(bigbird.join("masks")).expect("masks/");
        for a in [0, 3] {
            image::RgbImage::new(32, 24).save(bigbird.join(format!("NP1_{a}.jpg"))).expect("a view");
            std::fs::write(bigbird.join(format!("masks/NP1_{a}_mask.pbm")), "P1\n2 2\n0 1\n0 0\n").expect("a mask");
        }
        let at = |d: &str| format!("path = {:?}", dir.join(d).display().to_string());
        let bad_k = "path = \"x\"\nintrinsics = { width = 0, height = 1, fx = 1.0, fy = 1.0, cx = 0.0, cy = 0.0 }";
        countertop_traits::conformance::dataset(
            &r,
            "tum_rgbd",
            &at("tum"),
            &[("path = \"x\"\nmax_time_difference_s = -1.0", "max_time_difference_s"), (bad_k, "intrinsics.width")],
        );
        countertop_traits::conformance::dataset(&r, "redwood", &at("redwood"), &[(bad_k, "intrinsics.width")]);
        countertop_traits::conformance::dataset(&r, "bigbird", &at("bb"), &[("path = \"x\"\nobjects = 3", "objects")]);
        // The Shelf & Tote views in the repository (tests/real/shelf_tote, BSD-2).
        let shelf = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/real/shelf_tote");
        countertop_traits::conformance::dataset(
            &r,
            "shelf_tote",
            &format!("path = {shelf:?}"),
            &[("path = \"x\"\nposes = \"guessed\"", "poses"), ("path = \"x\"\ncalibration = 3", "calibration")],
        );
    }
}
