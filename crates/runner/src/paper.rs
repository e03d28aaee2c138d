//! The paper's numbers, for the tables in `results.md` (GMU Kitchens, 3DV 2016).

/// Table 2: recall (%) at IoU 0.5 per object, in [`countertop_core::BIGBIRD_OBJECTS`] order,
/// then the average and the average without the transparent bottle.
pub const TABLE2: [(&str, [f64; 13]); 5] = [
    ("single_view", [15.2, 78.9, 67.5, 77.7, 71.1, 75.7, 63.3, 43.1, 70.6, 74.6, 48.4, 62.4, 67.1]),
    ("faster_rcnn_rpn", [43.6, 81.4, 84.1, 72.7, 83.4, 93.8, 80.9, 85.5, 95.3, 68.4, 53.6, 76.6, 79.9]),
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
