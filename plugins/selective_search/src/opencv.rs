//! OpenCV's selective search as a peer for benchmarks (`examples/bench_vs_opencv.rs`,
//! `countertop bench proposals`): the same images go to
//! `cv2.ximgproc.segmentation.createSelectiveSearchSegmentation()` in fast mode, one thread,
//! in a Python subprocess, and the boxes and times come back. Also the measures both
//! benchmarks report: recall of ground-truth boxes at an IoU, and the Jaccard index of two
//! exact box sets.

use countertop_core::{Box2, Rgb8Image};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};

/// Exit status of [`OPENCV_SCRIPT`] when `cv2.ximgproc` cannot be imported.
pub const NOT_INSTALLED_STATUS: i32 = 3;

/// The Python side: prints `{"version"}`, then per image path `{"path", "seconds", "rects"}`,
/// one JSON object a line. Its time covers `setBaseImage`, `switchToSelectiveSearchFast` (the
/// colour conversions) and `process`.
pub const OPENCV_SCRIPT: &str = r#"
import json, sys, time
try:
    import cv2
    seg = cv2.ximgproc.segmentation
except (ImportError, AttributeError) as e:
    print("needs opencv-contrib-python-headless (pip install opencv-contrib-python-headless): %s" % e, file=sys.stderr)
    sys.exit(3)
cv2.setNumThreads(1)
print(json.dumps({"version": cv2.__version__}), flush=True)
for path in sys.argv[1:]:
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        sys.exit("cannot read " + path)
    ss = seg.createSelectiveSearchSegmentation()
    t0 = time.perf_counter()
    ss.setBaseImage(img)
    ss.switchToSelectiveSearchFast()
    rects = ss.process()
    dt = time.perf_counter() - t0
    print(json.dumps({"path": path, "seconds": dt, "rects": [[int(v) for v in r] for r in rects]}), flush=True)
"#;

/// Why the peer gave no result.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PeerError {
    /// The interpreter or OpenCV's contrib modules are missing (the message says what to
    /// install).
    NotInstalled(String),
    /// It ran and failed, or its output could not be read.
    Failed(String),
}

impl std::fmt::Display for PeerError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PeerError::NotInstalled(m) => write!(f, "not installed: {m}"),
            PeerError::Failed(m) => write!(f, "failed: {m}"),
        }
    }
}

impl std::error::Error for PeerError {}

/// What OpenCV returned.
#[derive(Debug, Clone)]
pub struct OpencvRun {
    /// `cv2.__version__`.
    pub version: String,
    /// Per image, in the order given: seconds and boxes (all of them, OpenCV's order).
    pub per_image: Vec<(f64, Vec<Box2>)>,
}

/// Run OpenCV's fast-mode selective search on `images` with the interpreter `python`
/// (`python3` usually). The images go as PNG files (lossless, so both sides see the same
/// pixels) to a temporary folder that is removed afterwards.
pub fn run_opencv(python: &str, images: &[&Rgb8Image]) -> Result<OpencvRun, PeerError> {
    static RUNS: AtomicU64 = AtomicU64::new(0);
    let dir = std::env::temp_dir().join(format!(
        "countertop_ss_opencv_{}_{}",
        std::process::id(),
        RUNS.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&dir).map_err(|e| PeerError::Failed(format!("{}: {e}", dir.display())))?;
    let result = run_in(python, images, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn run_in(python: &str, images: &[&Rgb8Image], dir: &std::path::Path) -> Result<OpencvRun, PeerError> {
    let mut paths: Vec<PathBuf> = Vec::with_capacity(images.len());
    for (k, img) in images.iter().enumerate() {
        let p = dir.join(format!("{k:04}.png"));
        img.write(&p).map_err(|e| PeerError::Failed(format!("{}: {e}", p.display())))?;
        paths.push(p);
    }
    let out = Command::new(python)
        .arg("-c")
        .arg(OPENCV_SCRIPT)
        .args(&paths)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| PeerError::NotInstalled(format!("cannot run {python}: {e}")))?;
    let stderr = String::from_utf8_lossy(&out.stderr).trim().to_string();
    if out.status.code() == Some(NOT_INSTALLED_STATUS) {
        return Err(PeerError::NotInstalled(stderr));
    }
    if !out.status.success() {
        return Err(PeerError::Failed(format!("the OpenCV script exited with {}: {stderr}", out.status)));
    }
    parse_output(&String::from_utf8_lossy(&out.stdout), images.len())
}

/// Read [`OPENCV_SCRIPT`]'s output for `n` images.
pub fn parse_output(text: &str, n: usize) -> Result<OpencvRun, PeerError> {
    let bad = |m: String| PeerError::Failed(m);
    let mut lines =
        text.lines().map(|l| serde_json::from_str::<serde_json::Value>(l).map_err(|e| bad(format!("{e}: {l}"))));
    let version = lines.next().ok_or_else(|| bad("no output from the OpenCV script".into()))??;
    let mut per_image = Vec::new();
    for line in lines {
        let v = line?;
        let secs = v["seconds"].as_f64().ok_or_else(|| bad("an OpenCV line has no `seconds`".into()))?;
        let rects = v["rects"].as_array().ok_or_else(|| bad("an OpenCV line has no `rects`".into()))?;
        let boxes = rects
            .iter()
            .filter_map(|r| {
                let r: Vec<f32> = r.as_array()?.iter().filter_map(|x| x.as_f64().map(|x| x as f32)).collect();
                // cv::Rect (x, y, w, h) from boundingRect: columns x..x+w-1, so [x, x + w).
                (r.len() == 4).then(|| Box2::new(r[0], r[1], r[0] + r[2], r[1] + r[3]))
            })
            .collect();
        per_image.push((secs, boxes));
    }
    if per_image.len() != n {
        return Err(bad(format!("OpenCV answered for {} of {n} images", per_image.len())));
    }
    Ok(OpencvRun { version: version["version"].as_str().unwrap_or("?").to_string(), per_image })
}

/// Jaccard index of the two sets of exact boxes (1: the same boxes, in any order).
pub fn same_boxes(a: &[Box2], b: &[Box2]) -> f64 {
    let key = |x: &Box2| [x.min_x.to_bits(), x.min_y.to_bits(), x.max_x.to_bits(), x.max_y.to_bits()];
    let sa: std::collections::HashSet<_> = a.iter().map(key).collect();
    let sb: std::collections::HashSet<_> = b.iter().map(key).collect();
    let union = sa.union(&sb).count();
    if union == 0 { 1.0 } else { sa.intersection(&sb).count() as f64 / union as f64 }
}

/// `(found, total)`: how many of the `gt` boxes have a proposal of IoU at least `t`; `None`
/// without ground truth.
pub fn recall(props: &[Box2], gt: &[Box2], t: f32) -> Option<(usize, usize)> {
    if gt.is_empty() {
        return None;
    }
    Some((gt.iter().filter(|g| props.iter().any(|p| p.iou(g) >= t)).count(), gt.len()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_is_read_as_half_open_boxes() {
        let text = "{\"version\": \"5.1.0\"}\n{\"path\": \"a\", \"seconds\": 0.5, \"rects\": [[1, 2, 3, 4]]}\n";
        let run = parse_output(text, 1).unwrap();
        assert_eq!(run.version, "5.1.0");
        assert_eq!(run.per_image[0].0, 0.5);
        assert_eq!(run.per_image[0].1, vec![Box2::new(1.0, 2.0, 4.0, 6.0)]);
        assert!(matches!(parse_output(text, 2), Err(PeerError::Failed(_))));
    }

    #[test]
    fn recall_and_same_boxes_by_hand() {
        let a = Box2::new(0.0, 0.0, 10.0, 10.0);
        let b = Box2::new(0.0, 0.0, 10.0, 5.0); // IoU 0.5 with a
        let c = Box2::new(20.0, 20.0, 30.0, 30.0);
        assert_eq!(recall(&[b], &[a, c], 0.5), Some((1, 2)));
        assert_eq!(recall(&[b], &[a, c], 0.51), Some((0, 2)));
        assert_eq!(recall(&[b], &[], 0.5), None);
        assert_eq!(same_boxes(&[a, b], &[b, c]), 1.0 / 3.0);
        assert_eq!(same_boxes(&[], &[]), 1.0);
    }

    #[test]
    fn a_missing_interpreter_is_not_installed() {
        let img = Rgb8Image::new(4, 4);
        let r = run_opencv("/nonexistent/python-for-countertop", &[&img]);
        assert!(matches!(r, Err(PeerError::NotInstalled(_))), "{r:?}");
    }
}
