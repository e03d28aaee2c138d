//! Our COLMAP readers against files written by the real `colmap` binary (Debian's `colmap`,
//! installed by scripts/setup.sh): a text model converted to binary by `colmap
//! model_converter` reads back to the same model.

use std::path::{Path, PathBuf};
use std::process::Command;

fn colmap() -> PathBuf {
    std::env::var_os("PATH")
        .and_then(|paths| std::env::split_paths(&paths).map(|p| p.join("colmap")).find(|p| p.is_file()))
        .unwrap_or_else(|| panic!("the `colmap` binary is not on PATH: run scripts/setup.sh (apt-get install colmap)"))
}

fn convert(input: &Path, output: &Path, kind: &str) {
    std::fs::create_dir_all(output).unwrap();
    let o = Command::new(colmap())
        .env("QT_QPA_PLATFORM", "offscreen")
        .args(["model_converter", "--input_path"])
        .arg(input)
        .arg("--output_path")
        .arg(output)
        .args(["--output_type", kind])
        .output()
        .unwrap();
    assert!(o.status.success(), "colmap model_converter failed: {}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn models_written_by_colmap_read_back_the_same() {
    use countertop_datasets::colmap::{read_model, read_text_model};
    let tmp = tempfile::tempdir().unwrap();
    let synth = countertop_synth::generate(countertop_synth::Preset::Tiny, 9);
    countertop_synth::write::write_kitchen(&synth[0], tmp.path(), || {}).unwrap();
    let text = tmp.path().join("GMU_Kitchens/gmu_scene_001/sparse/0");
    let bin = tmp.path().join("bin");
    convert(&text, &bin, "BIN");
    let txt2 = tmp.path().join("txt2");
    convert(&bin, &txt2, "TXT");

    let ours = read_text_model(&text).unwrap();
    let (from_bin, format) = read_model(&bin).unwrap();
    assert_eq!(format, "binary");
    let from_txt2 = read_text_model(&txt2).unwrap();
    for other in [&from_bin, &from_txt2] {
        assert_eq!(ours.cameras, other.cameras);
        assert_eq!(ours.images.len(), other.images.len());
        assert_eq!(ours.points.len(), other.points.len());
        for (id, im) in &ours.images {
            let o = &other.images[id];
            assert_eq!(im.name, o.name);
            assert_eq!(im.points2d.len(), o.points2d.len());
            let (a, b) = (
                im.cam_from_world.transform_point([0.3, -0.2, 1.0]),
                o.cam_from_world.transform_point([0.3, -0.2, 1.0]),
            );
            assert!((0..3).all(|k| (a[k] - b[k]).abs() < 1e-6), "image {id}: {a:?} vs {b:?}");
            for (p, q) in im.points2d.iter().zip(&o.points2d) {
                assert!((p.0[0] - q.0[0]).abs() < 1e-6 && p.1 == q.1);
            }
        }
        for (id, p) in &ours.points {
            let q = &other.points[id];
            assert!((0..3).all(|k| (p.xyz[k] - q.xyz[k]).abs() < 1e-5) && p.rgb == q.rgb, "point {id}");
        }
    }
}
