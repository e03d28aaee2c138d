//! Behaviour of the segmentation, the grouping and the generator on images whose answer is
//! known by construction, and agreement with OpenCV's on recorded reference output.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use countertop_core::{
    Box2, ClassSet, DepthImage, Frame, FrameImages, FrameSource, Intrinsics, PointCloud, Rgb8Image, Scene,
};
use countertop_plugin_selective_search::{
    Connectivity, FhParams, Mode, Regions, SelectiveSearchParams, Strategy, group, register, segment, selective_search,
};
use countertop_traits::{ClusterId, Clusterer, Context, Plane, PlaneDetector, PluginError, ProposalInput, Registry};
use std::sync::Arc;

/// An image of `bg` with filled rectangles `(x0, y0, x1, y1)` (exclusive ends) on top.
fn rectangles(w: u32, h: u32, bg: [u8; 3], rects: &[([u32; 4], [u8; 3])]) -> Rgb8Image {
    let mut img = Rgb8Image::new(w, h);
    for j in 0..h {
        for i in 0..w {
            let mut c = bg;
            for (r, col) in rects {
                if i >= r[0] && i < r[2] && j >= r[1] && j < r[3] {
                    c = *col;
                }
            }
            img.put(i, j, c);
        }
    }
    img
}

/// Mild deterministic noise on every pixel (so nothing is perfectly flat).
fn add_noise(img: &mut Rgb8Image, amplitude: i32) {
    let mut s: u64 = 0x1234_5678;
    for v in img.data.iter_mut() {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let n = ((s >> 33) % (2 * amplitude as u64 + 1)) as i32 - amplitude;
        *v = (i32::from(*v) + n).clamp(0, 255) as u8;
    }
}

const FH: FhParams = FhParams { k: 150.0, sigma: 0.8, min_size: 100, connectivity: Connectivity::Four };

/// Per segment, `[min_x, min_y, max_x + 1, max_y + 1, pixels]`.
fn segment_boxes(seg: &countertop_plugin_selective_search::Segmentation) -> Vec<[u32; 5]> {
    let mut b = vec![[u32::MAX, u32::MAX, 0, 0, 0]; seg.count as usize];
    for j in 0..seg.height {
        for i in 0..seg.width {
            let e = &mut b[seg.labels[(j * seg.width + i) as usize] as usize];
            *e = [e[0].min(i), e[1].min(j), e[2].max(i + 1), e[3].max(j + 1), e[4] + 1];
        }
    }
    b
}

const RECTS: [([u32; 4], [u8; 3]); 3] =
    [([5, 5, 25, 25], [220, 30, 30]), ([45, 8, 70, 30], [30, 200, 40]), ([10, 32, 30, 55], [40, 50, 210])];

#[test]
fn segmentation_of_flat_rectangles_is_those_rectangles() {
    let img = rectangles(80, 60, [128, 128, 128], &RECTS);
    // Without smoothing (OpenCV turns sigma <= 0 into 0.001), pixel-exact.
    for connectivity in [Connectivity::Four, Connectivity::Eight] {
        let seg = segment(&img.data, 80, 60, 3, &FhParams { connectivity, sigma: 0.0, ..FH });
        assert_eq!(seg.count, 4, "{connectivity:?}: background and three rectangles");
        let bg_label = seg.labels[0];
        let mut labels = vec![bg_label];
        for (r, _) in &RECTS {
            let l = seg.labels[(r[1] * 80 + r[0]) as usize];
            assert!(!labels.contains(&l), "{connectivity:?}: rectangle {r:?} shares a label");
            labels.push(l);
        }
        for j in 0..60u32 {
            for i in 0..80u32 {
                let expected = RECTS
                    .iter()
                    .position(|(r, _)| i >= r[0] && i < r[2] && j >= r[1] && j < r[3])
                    .map_or(bg_label, |k| labels[k + 1]);
                assert_eq!(seg.labels[(j * 80 + i) as usize], expected, "{connectivity:?}: pixel ({i}, {j})");
            }
        }
    }
}

#[test]
fn smoothed_segmentation_matches_opencv() {
    // OpenCV 5.1 (opencv-contrib-python-headless), on the same image:
    //   gs = cv2.ximgproc.segmentation.createGraphSegmentation(0.8, 150, 100)
    //   per label: x.min(), y.min(), x.max() + 1, y.max() + 1, pixel count
    // With sigma 0.8 the blurred one-pixel rim of each rectangle goes to the background.
    let img = rectangles(80, 60, [128, 128, 128], &RECTS);
    let seg = segment(&img.data, 80, 60, 3, &FH);
    assert_eq!(
        segment_boxes(&seg),
        vec![[0, 0, 80, 60, 3638], [6, 6, 24, 24, 324], [46, 9, 69, 29, 460], [11, 33, 29, 54, 378]]
    );
    let seg = segment(&img.data, 80, 60, 3, &FhParams { sigma: 0.001, ..FH });
    assert_eq!(
        segment_boxes(&seg),
        vec![[0, 0, 80, 60, 3390], [5, 5, 25, 25, 400], [45, 8, 70, 30, 550], [10, 32, 30, 55, 460]]
    );
}

#[test]
fn min_size_merges_small_segments_as_opencv() {
    // A 6x6 square (36 px): with min_size 20 it and its blurred 60-pixel rim are segments of
    // their own; with 100 everything is one. OpenCV 5.1 gives the same boxes and counts.
    let img = rectangles(40, 30, [128, 128, 128], &[([10, 10, 16, 16], [250, 250, 20])]);
    let seg = segment(&img.data, 40, 30, 3, &FhParams { min_size: 20, ..FH });
    assert_eq!(segment_boxes(&seg), vec![[0, 0, 40, 30, 1104], [8, 8, 18, 18, 60], [10, 10, 16, 16, 36]]);
    let seg = segment(&img.data, 40, 30, 3, &FhParams { min_size: 100, ..FH });
    assert_eq!(segment_boxes(&seg), vec![[0, 0, 40, 30, 1200]]);
}

#[test]
fn grouping_builds_a_full_binary_hierarchy_with_hand_checked_features() {
    let rects = [([0, 0, 20, 30], [200, 20, 20]), ([20, 0, 40, 30], [20, 200, 20])];
    let img = rectangles(60, 30, [20, 20, 200], &rects);
    let seg = segment(&img.data, 60, 30, 3, &FH);
    assert_eq!(seg.count, 3);
    let flat = vec![vec![0u8; 60 * 30]; 24];
    let regions = Regions::new(&seg, &img.data, &flat);
    assert_eq!(regions.sizes, vec![600, 600, 600]);
    assert_eq!(regions.rects, vec![[0, 0, 19, 29], [20, 0, 39, 29], [40, 0, 59, 29]]);
    assert_eq!(regions.pairs, vec![(0, 1), (1, 2)]);
    // Colour histogram of region 0 (RGB 200, 20, 20): bins floor(v * 25 / 256) = 19, 1, 1,
    // each a third of the mass.
    let c0 = &regions.color[0..75];
    assert!((c0[19] - 1.0 / 3.0).abs() < 1e-6 && (c0[25 + 1] - 1.0 / 3.0).abs() < 1e-6);
    assert!((c0.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    for strategy in [Strategy::ColorTextureSizeFill, Strategy::TextureSizeFill] {
        let h = group(&regions, strategy);
        // n initial regions, n - 1 merges.
        assert_eq!(h.rects.len(), 5);
        assert_eq!(h.levels, vec![1, 1, 1, 2, 3]);
        assert_eq!(h.rects[4], [0, 0, 59, 29]);
    }
}

fn three_objects() -> (Rgb8Image, Vec<Box2>) {
    let objects =
        [([20, 30, 60, 90], [200, 40, 40]), ([90, 20, 130, 60], [40, 180, 60]), ([100, 80, 150, 110], [240, 220, 40])];
    let mut img = rectangles(160, 120, [90, 100, 120], &objects);
    add_noise(&mut img, 6);
    let boxes = objects.iter().map(|(r, _)| Box2::new(r[0] as f32, r[1] as f32, r[2] as f32, r[3] as f32)).collect();
    (img, boxes)
}

#[test]
fn finds_each_object_with_iou_at_least_0_9() {
    let (img, objects) = three_objects();
    for mode in [Mode::Fast, Mode::Single] {
        let params = SelectiveSearchParams { mode, ..Default::default() };
        let props = selective_search(&img, &params, 7);
        assert!(!props.is_empty());
        // Single mode has only HSV at k = 200, whose segments lose the blurred one-pixel rim
        // (48x28 of 50x30: IoU 0.896); fast mode's other hierarchies recover the exact box.
        let need = if mode == Mode::Fast { 0.9 } else { 0.85 };
        for o in &objects {
            let best = props.iter().map(|p| p.bbox.iou(o)).fold(0.0f32, f32::max);
            assert!(best >= need, "{mode:?}: object {o:?} best IoU {best}");
        }
        for p in &props {
            assert!(p.bbox.min_x >= 0.0 && p.bbox.min_y >= 0.0 && p.bbox.max_x <= 160.0 && p.bbox.max_y <= 120.0);
            assert!(p.proposal3d.is_none());
        }
        // Best first: scores never increase; no duplicate boxes.
        assert!(props.windows(2).all(|w| w[0].score >= w[1].score));
        let mut seen: Vec<[u32; 4]> = props.iter().map(|p| p.bbox_bits()).collect();
        seen.sort_unstable();
        let n = seen.len();
        seen.dedup();
        assert_eq!(seen.len(), n);
    }
}

trait Bits {
    fn bbox_bits(&self) -> [u32; 4];
}
impl Bits for countertop_core::Proposal2d {
    fn bbox_bits(&self) -> [u32; 4] {
        [self.bbox.min_x.to_bits(), self.bbox.min_y.to_bits(), self.bbox.max_x.to_bits(), self.bbox.max_y.to_bits()]
    }
}

#[test]
fn resized_search_still_finds_the_objects_in_full_resolution_pixels() {
    let (img, objects) = three_objects();
    let params = SelectiveSearchParams { resize_to_height: Some(60), ..Default::default() };
    let props = selective_search(&img, &params, 7);
    for o in &objects {
        let best = props.iter().map(|p| p.bbox.iou(o)).fold(0.0f32, f32::max);
        assert!(best >= 0.85, "object {o:?} best IoU {best} at half resolution");
    }
    assert!(props.iter().all(|p| p.bbox.max_x <= 160.0 && p.bbox.max_y <= 120.0));
}

#[test]
fn deterministic_for_a_seed_and_the_seed_changes_the_ranking() {
    let (img, _) = three_objects();
    let params = SelectiveSearchParams::default();
    let a = selective_search(&img, &params, 11);
    let b = selective_search(&img, &params, 11);
    let c = selective_search(&img, &params, 12);
    let bits = |v: &[countertop_core::Proposal2d]| v.iter().map(|p| p.bbox_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a), bits(&b));
    assert_ne!(bits(&a), bits(&c));
    // The same set of boxes, only ranked differently (the budget is not reached here).
    let (mut sa, mut sc) = (bits(&a), bits(&c));
    sa.sort_unstable();
    sc.sort_unstable();
    assert_eq!(sa, sc);
}

#[test]
fn budget_caps_the_boxes_per_frame() {
    let (img, _) = three_objects();
    let all = selective_search(&img, &SelectiveSearchParams::default(), 3);
    assert!(all.len() > 10);
    let few = selective_search(&img, &SelectiveSearchParams { budget_per_frame: 10, ..Default::default() }, 3);
    assert_eq!(few.len(), 10);
    assert_eq!(few.iter().map(|p| p.bbox).collect::<Vec<_>>(), all[..10].iter().map(|p| p.bbox).collect::<Vec<_>>());
}

#[test]
fn empty_and_tiny_images_do_not_panic() {
    let p = SelectiveSearchParams::default();
    assert!(selective_search(&Rgb8Image::new(0, 0), &p, 1).is_empty());
    assert!(selective_search(&Rgb8Image::new(0, 5), &p, 1).is_empty());
    let one = selective_search(&Rgb8Image::new(1, 1), &p, 1);
    assert_eq!(one.len(), 1);
    assert_eq!(one[0].bbox, Box2::new(0.0, 0.0, 1.0, 1.0));
    for (w, h) in [(1, 7), (7, 1), (2, 2), (3, 1)] {
        let props = selective_search(&Rgb8Image::new(w, h), &p, 1);
        assert!(!props.is_empty() && props.len() <= (w * h) as usize * 12, "{w}x{h}");
    }
    // A mis-sized buffer is refused quietly, not indexed out of bounds.
    let bad = Rgb8Image { width: 4, height: 4, data: vec![0; 5] };
    assert!(selective_search(&bad, &p, 1).is_empty());
    assert_eq!(segment(&[0; 5], 4, 4, 3, &FH).count, 0);
}

fn build(toml_src: &str) -> Result<(countertop_traits::Built<dyn countertop_traits::ProposalGenerator>, ()), String> {
    let mut reg = Registry::default();
    register(&mut reg);
    let v = toml::Value::Table(toml::from_str(toml_src).map_err(|e| e.to_string())?);
    reg.proposal_generators.build("proposals", &v).map(|b| (b, ())).map_err(|e| format!("{} | {e}", e.field()))
}

#[test]
fn invalid_params_name_their_field() {
    for (src, field) in [
        ("kind = \"selective_search\"\nks = []", "proposals.ks"),
        ("kind = \"selective_search\"\nks = [150, -1]", "proposals.ks[1]"),
        ("kind = \"selective_search\"\nsigma = 0.0", "proposals.sigma"),
        ("kind = \"selective_search\"\nbudget_per_frame = 0", "proposals.budget_per_frame"),
        ("kind = \"selective_search\"\nresize_to_height = 2", "proposals.resize_to_height"),
        ("kind = \"selective_search\"\nmode = \"slow\"", "proposals.mode"),
        ("kind = \"selective_search\"\nbudget = 10", "proposals.budget"),
        ("kind = \"selective_search\"\nmin_size = -3", "proposals.min_size"),
        ("kind = \"selective_search\"\nconnectivity = \"six\"", "proposals.connectivity"),
    ] {
        let err = build(src).err().unwrap_or_else(|| panic!("{src} was accepted"));
        assert!(err.starts_with(&format!("{field} |")), "{src}: {err}");
    }
}

#[test]
fn resolved_params_carry_the_modes_default_ks() {
    let (fast, _) = build("kind = \"selective_search\"").unwrap();
    let t = &fast.resolved["selective_search"];
    assert_eq!(
        t["ks"].as_array().unwrap().iter().map(|v| v.as_float().unwrap()).collect::<Vec<_>>(),
        vec![150.0, 300.0, 450.0]
    );
    assert_eq!(t["mode"].as_str(), Some("fast"));
    assert_eq!(t["budget_per_frame"].as_integer(), Some(3000));
    assert_eq!(t["min_size"].as_integer(), Some(100));
    assert_eq!(t["sigma"].as_float(), Some(0.8));
    let (single, _) = build("kind = \"selective_search\"\nmode = \"single\"").unwrap();
    let ks = single.resolved["selective_search"]["ks"].as_array().unwrap().clone();
    assert_eq!(ks, vec![toml::Value::Float(200.0)]);
    // The paper's fast-mode k values, written as integers.
    let (paper, _) = build("kind = \"selective_search\"\nks = [50, 100]\nresize_to_height = 240").unwrap();
    let t = &paper.resolved["selective_search"];
    assert_eq!(t["ks"].as_array().unwrap(), &vec![toml::Value::Float(50.0), toml::Value::Float(100.0)]);
    assert_eq!(t["resize_to_height"].as_integer(), Some(240));
}

struct NoPlanes;
impl PlaneDetector for NoPlanes {
    fn name(&self) -> &str {
        "none"
    }
    fn detect(&self, _: &PointCloud, _: &Context) -> Result<Vec<Plane>, PluginError> {
        Ok(Vec::new())
    }
}
struct NoClusters;
impl Clusterer for NoClusters {
    fn name(&self) -> &str {
        "none"
    }
    fn cluster(&self, c: &PointCloud, _: f32, _: &Context) -> Result<Vec<Option<ClusterId>>, PluginError> {
        Ok(vec![None; c.positions_m.len()])
    }
}

#[test]
fn generator_gives_one_list_per_frame_deterministically() {
    let (img, objects) = three_objects();
    let frame = |name: &str, color: Rgb8Image| Frame {
        name: name.into(),
        intrinsics: Intrinsics::pinhole(color.width, color.height, 100.0, 100.0, 80.0, 60.0),
        world_from_camera: None,
        source: FrameSource::InMemory(Arc::new(FrameImages {
            depth: DepthImage::new(color.width, color.height),
            color,
        })),
    };
    let scene = Scene {
        name: "s".into(),
        frames: vec![frame("a", img.clone()), frame("b", Rgb8Image::new(160, 120)), frame("c", img)],
        classes: ClassSet::default(),
        ground_truth: None,
        sparse: None,
        source_dir: None,
        poses_metric: true,
    };
    let (built, _) = build("kind = \"selective_search\"\nbudget_per_frame = 500").unwrap();
    let input =
        ProposalInput { scene: &scene, fused_in_world: None, plane_detector: &NoPlanes, clusterer: &NoClusters };
    let ctx = Context::new(5);
    let set = built.plugin.propose(&input, &ctx).unwrap();
    assert_eq!(set.per_frame.len(), 3);
    assert!(set.proposals3d.is_empty() && set.planes.is_empty());
    assert!(set.per_frame.iter().all(|f| f.len() <= 500));
    // A flat frame has one region: the whole image.
    assert_eq!(set.per_frame[1].len(), 1);
    assert_eq!(set.per_frame[1][0].bbox, Box2::new(0.0, 0.0, 160.0, 120.0));
    for f in [0, 2] {
        for o in &objects {
            assert!(set.per_frame[f].iter().any(|p| p.bbox.iou(o) >= 0.9), "frame {f}, object {o:?}");
        }
    }
    let again = built.plugin.propose(&input, &ctx).unwrap();
    let boxes = |s: &countertop_traits::ProposalSet| {
        s.per_frame.iter().map(|f| f.iter().map(|p| p.bbox).collect::<Vec<_>>()).collect::<Vec<_>>()
    };
    assert_eq!(boxes(&set), boxes(&again));
}

#[test]
fn colour_conversions_match_opencv() {
    use countertop_plugin_selective_search::color::{rgb_to_hsv, rgb_to_lab};
    let text = include_str!("fixtures/opencv_colors.txt");
    let (mut n, mut lab_off) = (0, 0);
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let v: Vec<u8> = line.split_whitespace().map(|x| x.parse().unwrap()).collect();
        let rgb = [v[0], v[1], v[2]];
        assert_eq!(rgb_to_hsv(rgb), [v[3], v[4], v[5]], "HSV of {rgb:?}");
        let lab = rgb_to_lab(rgb);
        for c in 0..3 {
            let d = (i32::from(lab[c]) - i32::from(v[6 + c])).abs();
            assert!(d <= 1, "Lab of {rgb:?}: {lab:?} vs OpenCV {:?}", &v[6..9]);
            lab_off += usize::from(d > 0);
        }
        n += 1;
    }
    assert_eq!(n, 11 * 11 * 11);
    // OpenCV's tables are made in soft-float; ours in f64: off by one in a handful at most.
    assert!(lab_off <= 3 * n / 1000, "{lab_off} Lab values of {n} colours differ");
}

/// The OpenCV reference of `fixtures/opencv_selective_search.txt`, per image: segmentations
/// `(space, k, boxes)` and the selective-search boxes.
type Reference = Vec<(String, Vec<(String, f32, Vec<[u32; 5]>)>, Vec<[u32; 4]>)>;

fn opencv_reference() -> Reference {
    let text = include_str!("fixtures/opencv_selective_search.txt");
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let mut out: Reference = Vec::new();
    while let Some(head) = lines.next() {
        let f: Vec<&str> = head.split_whitespace().collect();
        let nums = |l: &str| l.split_whitespace().map(|x| x.parse::<u32>().unwrap()).collect::<Vec<_>>();
        if out.last().is_none_or(|(n, _, _)| n != f[1]) {
            out.push((f[1].to_string(), Vec::new(), Vec::new()));
        }
        let entry = out.last_mut().unwrap();
        if f[0] == "seg" {
            let n: usize = f[4].parse().unwrap();
            let boxes = (0..n).map(|_| nums(lines.next().unwrap()).try_into().unwrap()).collect();
            entry.1.push((f[2].to_string(), f[3].parse().unwrap(), boxes));
        } else {
            let n: usize = f[2].parse().unwrap();
            entry.2 = (0..n).map(|_| nums(lines.next().unwrap()).try_into().unwrap()).collect();
        }
    }
    out
}

fn fixture_image(name: &str) -> Rgb8Image {
    Rgb8Image::read(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)).unwrap()
}

#[test]
fn segmentations_of_hsv_and_lab_match_opencv_exactly() {
    use countertop_plugin_selective_search::color::{convert, rgb_to_hsv, rgb_to_lab};
    let reference = opencv_reference();
    assert_eq!(reference.len(), 2);
    for (name, segs, _) in &reference {
        let img = fixture_image(name);
        assert_eq!(segs.len(), 6);
        for (space, k, expected) in segs {
            let conv = convert(&img.data, if space == "HSV" { rgb_to_hsv } else { rgb_to_lab });
            let seg = segment(&conv, img.width, img.height, 3, &FhParams { k: *k, ..FH });
            assert_eq!(&segment_boxes(&seg), expected, "{name} {space} k={k}");
        }
    }
}

#[test]
fn selective_search_boxes_agree_with_opencv() {
    for (name, _, expected) in opencv_reference() {
        let img = fixture_image(&name);
        let ours = selective_search(&img, &SelectiveSearchParams::default(), 1);
        let key = |b: &Box2| [b.min_x as u32, b.min_y as u32, b.max_x as u32, b.max_y as u32];
        let ours: std::collections::HashSet<[u32; 4]> = ours.iter().map(|p| key(&p.bbox)).collect();
        let theirs: std::collections::HashSet<[u32; 4]> = expected.iter().copied().collect();
        let jaccard = ours.intersection(&theirs).count() as f64 / ours.union(&theirs).count() as f64;
        // The same set of boxes as OpenCV's (order differs: the ranking's random numbers are
        // ours). On larger frames a rare near-tie in the merge order can still differ (the
        // bench measures a box-set Jaccard of 0.97 to 1 per 640x360 kitchen frame, most 1).
        assert!(jaccard == 1.0, "{name}: ours {} OpenCV {} boxes, Jaccard {jaccard}", ours.len(), theirs.len());
    }
}

#[test]
fn passes_the_proposal_generator_conformance_suite() {
    let mut r = Registry::default();
    countertop_plugin_selective_search::register(&mut r);
    countertop_plugin_ransac::register(&mut r);
    countertop_plugin_euclidean::register(&mut r);
    countertop_traits::conformance::proposal_generator(
        &r,
        "selective_search",
        "budget_per_frame = 50",
        50,
        "ransac",
        "euclidean",
        &[("ks = []", "ks"), ("sigma = 0.0", "sigma"), ("budget_per_frame = 0", "budget_per_frame")],
    );
}
