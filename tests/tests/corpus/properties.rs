//! Property tests of the invariants bad data must not break: projection of any finite pose
//! gives a finite box inside the image or none; the plane detectors and clusterers take any
//! finite cloud (empty, one point, all equal, random) to a valid answer, and refuse a cloud
//! with a NaN or an infinite point with an error instead of answering from it.

use countertop_core::{DepthImage, Intrinsics, PointCloud, Pose};
use countertop_traits::{Clusterer, Context, PlaneDetector};
use proptest::prelude::*;

fn cloud(points: Vec<[f32; 3]>) -> PointCloud {
    PointCloud { positions_m: points, ..Default::default() }
}

/// The built-in plugins of `kinds` with their default parameters.
fn built<T: ?Sized>(registry: &countertop_traits::KindRegistry<T>, section: &str, kinds: &[&str]) -> Vec<Box<T>> {
    kinds
        .iter()
        .map(|k| {
            let t: toml::Table = toml::from_str(&format!("kind = \"{k}\"")).unwrap();
            registry.build(section, &toml::Value::Table(t)).expect("builds").plugin
        })
        .collect()
}

fn detectors() -> Vec<Box<dyn PlaneDetector>> {
    built(&countertop_runner::builtin_registry().plane_detectors, "planes", &["hough", "ransac"])
}

fn clusterers() -> Vec<Box<dyn Clusterer>> {
    built(&countertop_runner::builtin_registry().clusterers, "clusterer", &["mean_shift", "euclidean"])
}

/// What a valid answer of a detector is: unit normals, finite distances, inliers ascending,
/// unique and inside the cloud.
fn check_planes(name: &str, n: usize, planes: &[countertop_traits::Plane]) -> Result<(), String> {
    for (k, p) in planes.iter().enumerate() {
        let norm = p.normal.iter().map(|v| v * v).sum::<f32>().sqrt();
        if (norm - 1.0).abs() > 1e-3 || !p.distance_m.is_finite() {
            return Err(format!(
                "{name}: plane {k} has normal {:?} (norm {norm}), distance {}",
                p.normal, p.distance_m
            ));
        }
        if p.inliers.windows(2).any(|w| w[0] >= w[1]) || p.inliers.iter().any(|&i| i as usize >= n) {
            return Err(format!("{name}: plane {k}'s inliers are not ascending, unique indices below {n}"));
        }
    }
    Ok(())
}

fn run_all(points: &[[f32; 3]], radius: f32) -> Result<(), String> {
    let c = cloud(points.to_vec());
    let ctx = Context::new(7);
    for d in detectors() {
        let planes = d.detect(&c, &ctx).map_err(|e| format!("{}: refused a finite cloud: {e}", d.name()))?;
        check_planes(d.name(), points.len(), &planes)?;
    }
    for k in clusterers() {
        let labels = k.cluster(&c, radius, &ctx).map_err(|e| format!("{}: refused a finite cloud: {e}", k.name()))?;
        if labels.len() != points.len() {
            return Err(format!("{}: {} labels for {} points", k.name(), labels.len(), points.len()));
        }
    }
    Ok(())
}

#[test]
fn degenerate_clouds_get_valid_answers() {
    for (what, points) in [
        ("empty", vec![]),
        ("one point", vec![[0.1, 0.2, 0.3]]),
        ("500 equal points", vec![[1.0, -2.0, 0.5]; 500]),
        ("a line", (0..300).map(|i| [i as f32 * 0.01, 0.0, 0.0]).collect()),
        ("a plane", (0..900).map(|i| [(i % 30) as f32 * 0.01, (i / 30) as f32 * 0.01, 0.0]).collect()),
        ("far away", vec![[1e5, 1e5, 1e5], [1e5, 1e5, 1e5 + 0.01]]),
    ] {
        if let Err(e) = run_all(&points, 0.1) {
            panic!("{what}: {e}");
        }
    }
}

#[test]
fn clouds_with_a_non_finite_point_are_refused() {
    let mut points: Vec<[f32; 3]> = (0..400).map(|i| [(i % 20) as f32 * 0.02, (i / 20) as f32 * 0.02, 0.0]).collect();
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        points[123] = [0.1, bad, 0.2];
        let c = cloud(points.clone());
        let ctx = Context::new(7);
        for d in detectors() {
            let e =
                d.detect(&c, &ctx).err().unwrap_or_else(|| panic!("{}: answered from a cloud with {bad}", d.name()));
            assert!(e.to_string().contains("point 123"), "{}: {e}", d.name());
        }
        for k in clusterers() {
            let e = k
                .cluster(&c, 0.1, &ctx)
                .err()
                .unwrap_or_else(|| panic!("{}: answered from a cloud with {bad}", k.name()));
            assert!(e.to_string().contains("point 123"), "{}: {e}", k.name());
        }
    }
}

fn point() -> impl Strategy<Value = [f32; 3]> {
    // Coordinates on a 5 cm grid within 1 m: planes, lines and duplicates occur by themselves.
    prop::array::uniform3((-20i32..20).prop_map(|v| v as f32 * 0.05))
}

fn unit_quaternion() -> impl Strategy<Value = [f64; 4]> {
    prop::array::uniform4(-1.0f64..1.0).prop_filter_map("a non-zero quaternion", |q| {
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        (n > 1e-3).then(|| q.map(|v| v / n))
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn any_finite_cloud_gets_a_valid_answer(points in prop::collection::vec(point(), 0..300), radius in 0.02f32..0.5) {
        run_all(&points, radius).map_err(TestCaseError::fail)?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn projection_of_any_finite_pose_is_a_finite_box_inside_the_image_or_none(
        q in unit_quaternion(),
        t in prop::array::uniform3(-10.0f64..10.0),
        width in 8u32..640, height in 8u32..480,
        f in 10.0f64..2000.0, c in prop::array::uniform2(0.0f64..1.0),
        points in prop::collection::vec(prop::array::uniform3(-5.0f32..5.0), 1..200),
        with_depth in any::<bool>(),
    ) {
        let k = Intrinsics::pinhole(width, height, f, f, c[0] * f64::from(width), c[1] * f64::from(height));
        let pose = Pose::from_quaternion_translation(q, t);
        let mut depth = DepthImage::new(width, height);
        if with_depth {
            depth.depth_m.iter_mut().enumerate().for_each(|(i, d)| *d = 0.5 + (i % 7) as f32);
        }
        if let Some(b) = countertop_pipeline::projection::visible_box(points.into_iter(), &pose, &k, &depth, 0.05, 1) {
            let v = [b.min_x, b.min_y, b.max_x, b.max_y];
            prop_assert!(v.iter().all(|x| x.is_finite()), "box {:?}", v);
            prop_assert!(b.min_x >= 0.0 && b.min_y >= 0.0, "box {:?}", v);
            prop_assert!(b.max_x <= width as f32 && b.max_y <= height as f32, "box {:?} in {}x{}", v, width, height);
            prop_assert!(b.min_x < b.max_x && b.min_y < b.max_y, "empty box {:?}", v);
        }
    }
}
