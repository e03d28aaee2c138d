//! NYU Depth V2's labeled .mat (MATLAB v7.3, HDF5): a fixture in the real file's layout
//! (tests/fixtures/make_nyud_fixture.py, h5py) read frame by frame, its kitchens picked by
//! scene type, and bad files refused naming what is wrong.

#![cfg(feature = "hdf5")]
#![allow(clippy::unwrap_used)] // tests may unwrap

use countertop_datasets::nyud::{Labeled, scene_type_images};
use std::path::{Path, PathBuf};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/nyud/labeled_tiny.mat")
}

/// The fixture's pixel: (n * 50 + x * 5 + y + c * 100) mod 256.
fn expected(n: u32, x: u32, y: u32) -> [u8; 3] {
    let v = |c: u32| ((n * 50 + x * 5 + y + c * 100) % 256) as u8;
    [v(0), v(1), v(2)]
}

#[test]
fn the_labeled_file_reads_frame_by_frame_with_its_scene_types() {
    let f = Labeled::open(&fixture()).unwrap();
    assert_eq!((f.frames, f.size), (4, (8, 6)));
    assert_eq!(f.scene_types().unwrap(), ["kitchen", "bedroom", "kitchen", "office"]);
    let img = f.image(2).unwrap();
    assert_eq!((img.width, img.height), (8, 6));
    for (x, y) in [(0, 0), (3, 4), (7, 5), (7, 0)] {
        assert_eq!(img.get(x, y), expected(2, x, y), "pixel ({x}, {y})");
    }
    let e = f.image(4).unwrap_err().to_string();
    assert!(e.contains("frame 4") && e.contains("has 4"), "{e}");
}

#[test]
fn the_kitchens_are_the_backgrounds() {
    let k = scene_type_images(&fixture(), "kitchen", 100).unwrap();
    assert_eq!(k.len(), 2);
    assert_eq!(k[0].get(1, 2), expected(0, 1, 2));
    assert_eq!(k[1].get(1, 2), expected(2, 1, 2));
    assert_eq!(scene_type_images(&fixture(), "kitchen", 1).unwrap().len(), 1);
    let e = scene_type_images(&fixture(), "garage", 100).unwrap_err().to_string();
    assert!(e.contains("\"garage\"") && e.contains("bedroom, kitchen, office"), "{e}");
}

#[test]
fn a_missing_or_foreign_file_is_an_error_naming_it() {
    let e = scene_type_images(Path::new("/no/such/nyu_depth_v2_labeled.mat"), "kitchen", 10).unwrap_err().to_string();
    assert!(e.contains("/no/such/nyu_depth_v2_labeled.mat") && e.contains("cs.nyu.edu"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("notes.mat");
    std::fs::write(&text, "MATLAB 5.0 MAT-file, not HDF5").unwrap();
    let e = scene_type_images(&text, "kitchen", 10).unwrap_err().to_string();
    assert!(e.contains("notes.mat") && e.contains("MATLAB v7.3"), "{e}");
}
