//! The Turntable regimes reading objects in the Washington RGB-D Object dataset's layout, on
//! the files `countertop-synth` writes for the easy scenes' instances (Preset::Tiny: 2
//! instances x 3 videos x 4 frames = 24 views per category), and on malformed copies of them.

#![allow(clippy::unwrap_used)] // tests may unwrap

use countertop_core::{ClassSet, Rgb8Image};
use countertop_detect::{
    TrainingSet, TurntableBackgroundParams, TurntableObjects, TurntableParams, turntable_background_from,
    turntable_from,
};
use countertop_synth::Preset;
use countertop_synth::washington::{CATEGORIES, washington_classes};
use countertop_synth::washington_objects::{view_stem, write_table_backgrounds, write_washington_objects};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The Tiny Washington-layout objects and table backgrounds, written once for all tests.
fn synth_dir() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(write_washington_objects(Preset::Tiny, dir.path(), || {}).unwrap(), 10 * 12);
        write_table_backgrounds(Preset::Tiny, 5, dir.path(), || {}).unwrap();
        dir
    })
    .path()
}

fn objects() -> TurntableObjects {
    TurntableObjects::washington(synth_dir().join("rgbd-dataset"))
}

fn backgrounds() -> PathBuf {
    synth_dir().join("table_backgrounds")
}

/// Exact crops of the object box: one per view, the box not grown, nothing scaled down.
fn exact() -> TurntableParams {
    TurntableParams {
        viewpoints: 1000,
        crops_per_view: 1,
        background_patches: 3,
        crop_scale: [1.0, 1.0],
        patch_max_side: 10_000,
        ..TurntableParams::default()
    }
}

/// The views of a category in the reader's order (instance, video, frame).
fn stems(category: &str) -> Vec<(PathBuf, String)> {
    let mut out = Vec::new();
    for instance in 1..=2 {
        let dir = synth_dir().join("rgbd-dataset").join(category).join(format!("{category}_{instance}"));
        for video in [1, 2, 4] {
            for frame in 1..=4 {
                out.push((dir.clone(), view_stem(category, instance, video, frame)));
            }
        }
    }
    out
}

/// The box of a mask crop's white pixels: `(width, height)` in whole pixels.
fn mask_box_size(path: &Path) -> (u32, u32) {
    let m = image::open(path).unwrap().to_luma8();
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
    for (i, j, p) in m.enumerate_pixels() {
        if p.0[0] > 127 {
            (x0, y0, x1, y1) = (x0.min(i), y0.min(j), x1.max(i), y1.max(j));
        }
    }
    assert!(x0 != u32::MAX, "{}: empty mask", path.display());
    (x1 - x0 + 1, y1 - y0 + 1)
}

fn sizes(set: &TrainingSet, label: usize) -> Vec<(u32, u32)> {
    set.patches.iter().filter(|p| p.label == label).map(|p| (p.image.width, p.image.height)).collect()
}

#[test]
fn every_instance_is_a_view_of_its_category_and_boxes_come_from_the_masks() {
    let classes = washington_classes();
    let set = turntable_from(&objects(), &classes, &backgrounds(), &exact(), 3).unwrap();
    assert_eq!(set.counts.views.len(), 5);
    for (label, (category, _)) in CATEGORIES.iter().enumerate() {
        let v = &set.counts.views[label];
        assert_eq!((v.name.as_str(), v.found, v.used, v.box_fallbacks), (*category, 24, 24, 0), "{v:?}");
        // Each patch is exactly its view's mask box: the crops are not the boxes (they have a
        // margin), so this checks that the box comes from the mask.
        let expect: Vec<(u32, u32)> =
            stems(category).iter().map(|(d, s)| mask_box_size(&d.join(format!("{s}_maskcrop.png")))).collect();
        assert_eq!(sizes(&set, label), expect, "{category}");
        let (d, s) = &stems(category)[0];
        let crop = Rgb8Image::read(&d.join(format!("{s}_crop.png"))).unwrap();
        assert!(crop.width > expect[0].0 && crop.height > expect[0].1, "{category}: crop has no margin");
    }
    assert_eq!(set.counts.per_class[5].patches, 3);
    assert!(set.counts.notes.is_empty(), "{:?}", set.counts.notes);
    // Viewpoints are spread over both instances; the folder holding rgbd-dataset/ works too.
    let few = TurntableParams { viewpoints: 6, crops_per_view: 2, ..TurntableParams::default() };
    let parent = TurntableObjects::washington(synth_dir());
    let a = turntable_from(&parent, &classes, &backgrounds(), &few, 3).unwrap();
    assert_eq!(a.counts.per_class.iter().map(|c| c.patches).collect::<Vec<_>>(), [12, 12, 12, 12, 12, 300]);
    assert!(a.counts.views.iter().all(|v| v.used == 6 && v.found == 24));
    let b = turntable_from(&objects(), &classes, &backgrounds(), &few, 3).unwrap();
    assert!(a.patches.iter().zip(&b.patches).all(|(x, y)| x.image == y.image && x.label == y.label));
    // Turntable Background pastes every category (all masks usable).
    let tb = TurntableBackgroundParams { turntable: few, pastes_per_view: 1, ..TurntableBackgroundParams::default() };
    let set = turntable_background_from(&objects(), &classes, &backgrounds(), &tb, 3).unwrap();
    assert!(set.counts.masks.iter().all(|m| m.pasted && m.coverage == 1.0), "{:?}", set.counts.masks);
    assert_eq!(set.counts.per_class[0].patches, 12 + 6);
}

/// A copy of one category of the fixture, for breaking.
fn copy_category(category: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for (src_dir, stem) in stems(category) {
        let dst = dir.path().join(category).join(src_dir.file_name().unwrap());
        std::fs::create_dir_all(&dst).unwrap();
        for suffix in ["crop.png", "maskcrop.png", "depthcrop.png", "loc.txt"] {
            let name = format!("{stem}_{suffix}");
            std::fs::copy(src_dir.join(&name), dst.join(&name)).unwrap();
        }
    }
    dir
}

fn one_class(name: &str) -> ClassSet {
    let mut c = ClassSet::default();
    c.add(countertop_core::ObjectClass { name: name.into(), evaluated: true, transparent: false });
    c
}

#[test]
fn missing_or_empty_masks_fall_back_to_the_whole_crop_and_say_so() {
    let dir = copy_category("coffee_mug");
    let inst = dir.path().join("coffee_mug/coffee_mug_1");
    // View 0 loses its mask, view 1 gets an all-black one.
    std::fs::remove_file(inst.join("coffee_mug_1_1_1_maskcrop.png")).unwrap();
    let crop1 = Rgb8Image::read(&inst.join("coffee_mug_1_1_2_crop.png")).unwrap();
    image::GrayImage::new(crop1.width, crop1.height).save(inst.join("coffee_mug_1_1_2_maskcrop.png")).unwrap();
    let crop0 = Rgb8Image::read(&inst.join("coffee_mug_1_1_1_crop.png")).unwrap();
    let set = turntable_from(
        &TurntableObjects::washington(dir.path()),
        &one_class("coffee_mug"),
        &backgrounds(),
        &exact(),
        1,
    )
    .unwrap();
    assert_eq!(set.counts.views[0].box_fallbacks, 2);
    assert_eq!(set.counts.notes.len(), 1);
    assert!(set.counts.notes[0].contains("coffee_mug: 2 of 24 views") && set.counts.notes[0].contains("whole crop"));
    let s = sizes(&set, 0);
    assert_eq!(s[0], (crop0.width, crop0.height));
    assert_eq!(s[1], (crop1.width, crop1.height));
    assert!(s[2].0 < Rgb8Image::read(&inst.join("coffee_mug_1_1_3_crop.png")).unwrap().width);
    // The counts travel in results.json.
    let json = serde_json::to_value(&set.counts).unwrap();
    assert_eq!(json["views"][0]["box_fallbacks"], 2);
}

fn err(root: &Path, class: &str) -> String {
    turntable_from(&TurntableObjects::washington(root), &one_class(class), &backgrounds(), &exact(), 1)
        .unwrap_err()
        .to_string()
}

#[test]
fn malformed_inputs_are_errors_naming_the_file() {
    // No folder for the class.
    let e = err(&synth_dir().join("rgbd-dataset"), "apple");
    assert!(e.contains("apple") && e.contains("no folder for class") && e.contains("_crop.png"), "{e}");
    // A category folder without instance folders, and instance folders without crops.
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("bowl/not_an_instance")).unwrap();
    let e = err(dir.path(), "bowl");
    assert!(e.contains("no instance folders bowl_<n>"), "{e}");
    std::fs::create_dir_all(dir.path().join("bowl/bowl_1")).unwrap();
    std::fs::write(dir.path().join("bowl/bowl_1/readme.txt"), "x").unwrap();
    let e = err(dir.path(), "bowl");
    assert!(e.contains("no bowl_<n>/bowl_<n>_<video>_<frame>_crop.png views"), "{e}");
    // An unreadable colour crop.
    let dir = copy_category("cap");
    let bad = dir.path().join("cap/cap_2/cap_2_4_3_crop.png");
    std::fs::write(&bad, b"not a png").unwrap();
    let e = err(dir.path(), "cap");
    assert!(e.contains(&bad.display().to_string()), "{e}");
    // An unreadable mask.
    let dir = copy_category("cap");
    let bad = dir.path().join("cap/cap_1/cap_1_2_2_maskcrop.png");
    std::fs::write(&bad, b"\x89PNG garbage").unwrap();
    let e = err(dir.path(), "cap");
    assert!(e.contains(&bad.display().to_string()) && e.contains("unreadable mask image"), "{e}");
    // A mask of another size than its crop.
    let dir = copy_category("soda_can");
    let bad = dir.path().join("soda_can/soda_can_1/soda_can_1_1_4_maskcrop.png");
    image::GrayImage::new(7, 5).save(&bad).unwrap();
    let e = err(dir.path(), "soda_can");
    assert!(e.contains(&bad.display().to_string()) && e.contains("mask is 7x5, expected the colour image's"), "{e}");
}
