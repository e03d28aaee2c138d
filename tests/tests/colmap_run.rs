//! The COLMAP-run pose source on a built-in scene: the real `colmap` binary registers the
//! frames, the paper's scale estimation makes them metric, and after a similarity alignment
//! the camera centres lie close to the true ones.

use countertop_traits::Context;

#[test]
fn colmap_registers_the_frames_and_scale_estimation_makes_them_metric() {
    // The tiny built-in kitchen: 12 frames at 240x135 along a short stretch of the path.
    let mut synth = countertop_synth::generate(countertop_synth::Preset::Tiny, 0).remove(0);
    // The renderer's ideal colour, not the Kinect v2 camera model: at tiny's 240x135 the
    // model's noise and its JPEG stream (applied at the rendered size, where its blocks are 8
    // times coarser than on a real 1080p frame) cost COLMAP features, and its worst camera
    // centre went from 4.3-5.3 cm to 4.7-9.2 cm in three runs each. This test is
    // of the pose source and the scale estimation, so it keeps the geometry's own difficulty.
    synth.colour_camera = None;
    let mut scene = countertop_synth::to_scene(&synth);
    let truth: Vec<[f64; 3]> = synth.poses.iter().map(|p| p.center()).collect();
    for f in &mut scene.frames {
        f.world_from_camera = None;
    }
    let tmp = tempfile::tempdir().unwrap();
    let registry = countertop_runner::builtin_registry();
    let table: toml::Value = toml::Value::Table(
        toml::from_str(&format!("kind = \"colmap_run\"\nwork_dir = {:?}", tmp.path().display().to_string())).unwrap(),
    );
    let source = registry.pose_sources.build("poses", &table).unwrap();
    let est = source.plugin.estimate(&scene, &Context::new(0)).unwrap();
    let registered = est.world_from_camera.iter().flatten().count();
    assert!(
        registered as f64 >= 0.9 * scene.frames.len() as f64,
        "COLMAP registered {registered} of {}",
        scene.frames.len()
    );
    assert!(!est.metric);
    for (f, p) in scene.frames.iter_mut().zip(&est.world_from_camera) {
        f.world_from_camera = *p;
    }
    let s = countertop_pipeline::scale::estimate_scale(&scene.frames, est.sparse.as_ref().unwrap()).unwrap().unwrap();
    let (mut est_c, mut true_c) = (Vec::new(), Vec::new());
    for (f, t) in scene.frames.iter().zip(&truth) {
        if let Some(p) = &f.world_from_camera {
            est_c.push(p.center().map(|v| v / s.alpha));
            true_c.push(*t);
        }
    }
    let (scale, r, t) = countertop_pipeline::scale::umeyama(&est_c, &true_c).unwrap();
    // The scene's extent: the camera path and every object (annotated or not).
    let all: Vec<[f64; 3]> = true_c
        .iter()
        .copied()
        .chain(
            synth
                .objects
                .iter()
                .flat_map(|o| countertop_synth::scene::surface_points(o, 0.02))
                .map(|p| p.map(f64::from)),
        )
        .collect();
    let (mut lo, mut hi) = ([f64::MAX; 3], [f64::MIN; 3]);
    for p in &all {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let extent = ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2)).sqrt();
    let mut worst: f64 = 0.0;
    for (e, t_) in est_c.iter().zip(&true_c) {
        let q = [0, 1, 2].map(|i| scale * (r[i][0] * e[0] + r[i][1] * e[1] + r[i][2] * e[2]) + t[i]);
        worst = worst.max(((q[0] - t_[0]).powi(2) + (q[1] - t_[1]).powi(2) + (q[2] - t_[2]).powi(2)).sqrt());
    }
    eprintln!(
        "colmap_run: {registered}/{} registered, alpha {:.4}, residual scale {scale:.4}, worst centre error {worst:.4} m of extent {extent:.2} m",
        scene.frames.len(),
        s.alpha
    );
    assert!(worst < 0.02 * extent, "worst camera centre error {worst} m, scene extent {extent} m");
    // The residual scale (how far the paper's estimate is from the best one) is reported,
    // not asserted: on COLMAP's own reconstructions it varies from run to run (off by 2 to
    // 23% across runs; COLMAP is not deterministic across threads).
}
