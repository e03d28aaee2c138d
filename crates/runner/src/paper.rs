//! The paper's numbers, for the tables in `results.md` (GMU Kitchens, 3DV 2016).

/// Table 2: recall (%) at IoU 0.5 per object, in [`countertop_core::BIGBIRD_OBJECTS`] order,
/// then the average and the average without the transparent bottle. Rows are named by the
/// proposal kind that reproduces them (`rpn` is the paper's Faster R-CNN region proposal
/// network).
pub const TABLE2: [(&str, [f64; 13]); 5] = [
    ("single_view", [15.2, 78.9, 67.5, 77.7, 71.1, 75.7, 63.3, 43.1, 70.6, 74.6, 48.4, 62.4, 67.1]),
    ("rpn", [43.6, 81.4, 84.1, 72.7, 83.4, 93.8, 80.9, 85.5, 95.3, 68.4, 53.6, 76.6, 79.9]),
    ("selective_search", [59.1, 95.7, 94.9, 86.5, 90.8, 91.9, 93.0, 78.6, 96.3, 90.2, 75.4, 86.6, 89.3]),
    ("multi_view", [35.8, 97.2, 95.7, 74.3, 90.5, 97.3, 99.2, 79.2, 95.6, 89.9, 89.0, 85.8, 90.8]),
    ("bing", [84.9, 96.7, 97.9, 83.9, 86.3, 92.9, 92.1, 81.3, 96.3, 96.9, 92.7, 91.1, 91.7]),
];

/// Short column names of the 11 products, in the same order.
pub use countertop_core::BIGBIRD_SHORT_NAMES as SHORT_NAMES;

/// The paper's Table 2 row for a method, if it has one.
pub fn table2_row(method: &str) -> Option<&'static [f64; 13]> {
    TABLE2.iter().find(|(m, _)| *m == method).map(|(_, r)| r)
}

/// Table 4: average precision (%) per object in [`countertop_core::BIGBIRD_OBJECTS`] order,
/// then the background class and the mAP over those 12 values.
pub const TABLE4: [(&str, [f64; 13]); 4] = [
    ("turntable", [1.0, 25.7, 8.6, 2.8, 17.2, 21.2, 24.0, 7.6, 40.1, 1.2, 2.6, 89.5, 20.1]),
    ("turntable_background", [0.1, 33.0, 15.9, 17.9, 18.0, 19.9, 26.0, 10.8, 32.5, 3.2, 3.3, 89.5, 22.5]),
    ("hmp_scene_folds", [0.0, 26.8, 22.8, 13.2, 2.7, 33.7, 17.2, 4.1, 14.3, 11.5, 8.0, 86.5, 20.1]),
    ("cnn_scene_folds", [3.5, 48.8, 50.0, 27.6, 27.9, 52.4, 48.1, 18.8, 53.6, 46.9, 32.7, 90.6, 41.7]),
];

/// The paper's Table 4 row for a baseline, if it has one.
pub fn table4_row(baseline: &str) -> Option<&'static [f64; 13]> {
    TABLE4.iter().find(|(m, _)| *m == baseline).map(|(_, r)| r)
}

/// Table 3: single-view 3D proposals' recall (%) at IoU 0.5 on Washington RGB-D Scenes (its
/// recall on the kitchens is Table 2's `single_view` average).
pub const TABLE3_EASY_RECALL: f64 = 89.3;

/// Column names of the five categories of Washington RGB-D Scenes, in
/// [`countertop_synth::washington::CATEGORIES`] order.
pub const WASHINGTON_SHORT_NAMES: [&str; 5] = ["bowl", "cap", "cereal box", "coffee mug", "soda can"];

/// Training images of the paper's Table 5 (Turntable on the Washington RGB-D Object dataset).
pub const TABLE5_TRAINING_IMAGES: usize = 20500;

/// Table 5: average precision (%) of the Turntable baseline on Washington RGB-D Scenes with
/// single-view proposals, per category in [`WASHINGTON_SHORT_NAMES`] order, then the background
/// class and the mAP over those 6 values.
pub const TABLE5: [(&str, [f64; 7]); 1] = [("turntable", [42.2, 71.7, 72.3, 49.0, 57.7, 82.5, 62.6])];

/// The paper's Table 5 row for a baseline, if it has one.
pub fn table5_row(baseline: &str) -> Option<&'static [f64; 7]> {
    TABLE5.iter().find(|(m, _)| *m == baseline).map(|(_, r)| r)
}

/// Proposals per frame behind Table 2's recall: "about 3000 proposals per image".
pub const TABLE2_PROPOSALS_PER_FRAME: f64 = 3000.0;

/// Table 3: proposals per frame of single-view 3D proposals on Washington RGB-D Scenes and on
/// the kitchens.
pub const TABLE3_PROPOSALS_PER_FRAME: (f64, f64) = (17.0, 2989.0);
