//! Malformed input for every loader of countertop-datasets: truncated files (every offset, or
//! many), wrong counts, missing fields, headers claiming billions of records. Every failure
//! must be an `Err` naming the file; none may panic or allocate by an untrusted count.
//!
//! Binary formats (COLMAP .bin, binary PLY, MAT-files) must refuse every truncation. Text
//! formats cannot: a number cut short is still a number (`3.25` -> `3.2`) and a file cut at a
//! line end is a shorter valid file, so for them every truncation must either fail naming the
//! file or succeed, and the truncations that cut a record open must fail.

use countertop_datasets::{DatasetError, calib, colmap, gmu, mat, ply, voc, washington};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/mat").join(name)
}

/// Offsets to truncate at: every one for small files, else the first 96 and 160 spread over
/// the rest (writing files is the slow part of these tests; [`mat_files_truncated_everywhere`]
/// cuts MAT-files at every offset in memory).
fn offsets(len: usize) -> Vec<usize> {
    if len <= 256 {
        return (0..len).collect();
    }
    let mut v: Vec<usize> = (0..96).collect();
    v.extend((0..160).map(|k| 96 + k * (len - 96) / 160));
    v
}

/// Fewer offsets, for MAT-file readers whose parsing is cut at every offset in memory:
/// around the header's end and 48 spread over the file.
fn few_offsets(len: usize) -> Vec<usize> {
    let mut v: Vec<usize> = (0..48).map(|k| k * len / 48).chain(120..140.min(len)).collect();
    v.sort_unstable();
    v.dedup();
    v
}

fn names_file<T: std::fmt::Debug>(r: &Result<T, DatasetError>, file: &str) -> bool {
    matches!(r, Err(e) if e.to_string().contains(file))
}

/// Truncate `bytes` at every offset, write it to `dir/file` and read it with `read`.
/// `strict`: every truncation must fail, naming the file. Else each must fail naming the file
/// or succeed. Returns how many truncations failed.
fn truncations<T: std::fmt::Debug>(
    dir: &Path,
    file: &str,
    bytes: &[u8],
    strict: bool,
    read: impl Fn(&Path) -> Result<T, DatasetError>,
) -> usize {
    truncations_at(dir, file, bytes, strict, &offsets(bytes.len()), read)
}

fn truncations_at<T: std::fmt::Debug>(
    dir: &Path,
    file: &str,
    bytes: &[u8],
    strict: bool,
    cuts: &[usize],
    read: impl Fn(&Path) -> Result<T, DatasetError>,
) -> usize {
    let path = dir.join(file);
    let stem = Path::new(file).file_name().and_then(|f| f.to_str()).unwrap_or(file).to_string();
    let mut failed = 0;
    for &at in cuts {
        std::fs::write(&path, &bytes[..at]).expect("write");
        let r = read(&path);
        if r.is_err() {
            assert!(names_file(&r, &stem), "{file} cut at {at}: error does not name the file: {r:?}");
            failed += 1;
        } else {
            assert!(!strict, "{file} cut at {at} of {}: accepted: {r:?}", bytes.len());
        }
    }
    std::fs::write(&path, bytes).expect("restore");
    assert!(read(&path).is_ok(), "{file}: the untruncated fixture must load");
    failed
}

fn quick<T: std::fmt::Debug>(what: &str, file: &str, f: impl FnOnce() -> Result<T, DatasetError>) -> String {
    let t = Instant::now();
    let r = f();
    assert!(t.elapsed().as_secs_f64() < 2.0, "{what}: took {:?}", t.elapsed());
    assert!(names_file(&r, file), "{what}: expected an error naming {file}, got {r:?}");
    r.err().map(|e| e.to_string()).unwrap_or_default()
}

// ---------------------------------------------------------------- COLMAP binary

fn cameras_bin(n: u64) -> Vec<u8> {
    let mut v = n.to_le_bytes().to_vec();
    v.extend(1i32.to_le_bytes());
    v.extend(1i32.to_le_bytes());
    v.extend(640u64.to_le_bytes());
    v.extend(480u64.to_le_bytes());
    for p in [500.0f64, 510.0, 320.0, 240.0] {
        v.extend(p.to_le_bytes());
    }
    v
}

fn images_bin(n2d: u64) -> Vec<u8> {
    let mut v = 1u64.to_le_bytes().to_vec();
    v.extend(3i32.to_le_bytes());
    for x in [1.0f64, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0] {
        v.extend(x.to_le_bytes());
    }
    v.extend(1i32.to_le_bytes());
    v.extend(b"rgb_1.png\0");
    v.extend(n2d.to_le_bytes());
    for _ in 0..n2d.min(2) {
        v.extend(10.5f64.to_le_bytes());
        v.extend(20.5f64.to_le_bytes());
        v.extend(7i64.to_le_bytes());
    }
    v
}

fn points_bin(track: u64) -> Vec<u8> {
    let mut v = 1u64.to_le_bytes().to_vec();
    v.extend(7u64.to_le_bytes());
    for x in [1.0f64, 2.0, 3.0] {
        v.extend(x.to_le_bytes());
    }
    v.extend([10u8, 20, 30]);
    v.extend(0.5f64.to_le_bytes());
    v.extend(track.to_le_bytes());
    for _ in 0..track.min(2) {
        v.extend(3i32.to_le_bytes());
        v.extend(0i32.to_le_bytes());
    }
    v
}

#[test]
fn colmap_binary() {
    let d = tempfile::tempdir().expect("tmp");
    assert_eq!(
        truncations(d.path(), "cameras.bin", &cameras_bin(1), true, colmap::read_cameras_bin),
        cameras_bin(1).len()
    );
    truncations(d.path(), "images.bin", &images_bin(2), true, colmap::read_images_bin);
    truncations(d.path(), "points3D.bin", &points_bin(2), true, colmap::read_points_bin);
    let p = d.path().join("cameras.bin");
    std::fs::write(&p, cameras_bin(u64::MAX)).expect("w");
    quick("cameras.bin claiming 2^64 cameras", "cameras.bin", || colmap::read_cameras_bin(&p));
    std::fs::write(&p, cameras_bin(2)).expect("w");
    quick("cameras.bin claiming 2, holding 1", "cameras.bin", || colmap::read_cameras_bin(&p));
    let p = d.path().join("images.bin");
    std::fs::write(&p, images_bin(4_000_000_000)).expect("w");
    let e = quick("images.bin claiming 4e9 2D points", "images.bin", || colmap::read_images_bin(&p));
    assert!(e.contains("4000000000"), "{e}");
    let p = d.path().join("points3D.bin");
    std::fs::write(&p, points_bin(u64::MAX / 4)).expect("w");
    quick("points3D.bin claiming a huge track", "points3D.bin", || colmap::read_points_bin(&p));
    // Trailing garbage is a wrong count too.
    let mut b = cameras_bin(1);
    b.extend([0u8; 5]);
    std::fs::write(d.path().join("cameras.bin"), b).expect("w");
    quick("cameras.bin with trailing bytes", "cameras.bin", || colmap::read_cameras_bin(&d.path().join("cameras.bin")));
}

// ---------------------------------------------------------------- COLMAP text

const CAMERAS_TXT: &str = "# Camera list\n1 PINHOLE 640 480 500 510 320 240\n2 SIMPLE_PINHOLE 320 240 250 160 120\n";
const IMAGES_TXT: &str =
    "# Image list\n3 1 0 0 0 0.5 0 0 1 rgb_1.png\n10.5 20.5 7 11 12 -1\n4 1 0 0 0 0 0 0 2 rgb_2.png\n\n";
const POINTS_TXT: &str = "# 3D points\n7 1 2 3 10 20 30 0.5 3 0\n";

#[test]
fn colmap_text() {
    let d = tempfile::tempdir().expect("tmp");
    truncations(d.path(), "cameras.txt", CAMERAS_TXT.as_bytes(), false, colmap::read_cameras);
    truncations(d.path(), "images.txt", IMAGES_TXT.as_bytes(), false, colmap::read_images);
    truncations(d.path(), "points3D.txt", POINTS_TXT.as_bytes(), false, colmap::read_points);
    // Records cut open must fail: cut inside the parameters, inside the pose, inside a point.
    let w = |f: &str, s: &str| {
        let p = d.path().join(f);
        std::fs::write(&p, s).expect("w");
        p
    };
    let p = w("cameras.txt", "1 PINHOLE 640 480 500 510\n");
    let e = quick("camera with 2 of 4 parameters", "cameras.txt", || colmap::read_cameras(&p));
    assert!(e.contains("line 1") && e.contains("4 parameters"), "{e}");
    let p = w("cameras.txt", "1 PINHOLE 640\n");
    quick("camera without HEIGHT", "cameras.txt", || colmap::read_cameras(&p));
    let p = w("cameras.txt", "1 NOT_A_MODEL 640 480 1 2 3\n");
    quick("unknown model", "cameras.txt", || colmap::read_cameras(&p));
    let p = w("images.txt", "3 1 0 0 0 0.5 0 0\n");
    quick("image without CAMERA_ID and NAME", "images.txt", || colmap::read_images(&p));
    let p = w("images.txt", "3 1 0 0 0 0.5 0 0 1 a.png\n10.5 20.5 7 11\n");
    let e = quick("2D points not in triples", "images.txt", || colmap::read_images(&p));
    assert!(e.contains("line 2"), "{e}");
    let p = w("images.txt", "3 0 0 0 0 0.5 0 0 1 a.png\n\n");
    quick("zero quaternion", "images.txt", || colmap::read_images(&p));
    let p = w("points3D.txt", "7 1 2 3 10 20\n");
    quick("point without B", "points3D.txt", || colmap::read_points(&p));
    let p = w("points3D.txt", "7 1 2 3 10 20 300 0.5\n");
    quick("colour 300", "points3D.txt", || colmap::read_points(&p));
    // A model whose image names a camera that is not there.
    w("cameras.txt", CAMERAS_TXT);
    w("points3D.txt", POINTS_TXT);
    w("images.txt", "3 1 0 0 0 0.5 0 0 9 rgb_1.png\n\n");
    quick("image of a missing camera", "images.txt", || colmap::read_text_model(d.path()));
    std::fs::remove_file(d.path().join("points3D.txt")).expect("rm");
    quick("model without points3D.txt", "points3D.txt", || colmap::read_text_model(d.path()));
}

// ---------------------------------------------------------------- VOC

const VOC_XML: &str = "<annotation><size><width>64</width><height>48</height></size><object><name>red_bull</name><bndbox><xmin>1</xmin><ymin>2</ymin><xmax>30</xmax><ymax>40</ymax></bndbox></object></annotation>";

#[test]
fn voc() {
    let d = tempfile::tempdir().expect("tmp");
    // Every cut of an XML document leaves it unclosed.
    truncations(d.path(), "rgb_1.xml", VOC_XML.as_bytes(), true, voc::read);
    let p = d.path().join("rgb_1.xml");
    for (what, bad) in [
        ("no <name>", VOC_XML.replace("<name>red_bull</name>", "")),
        ("no <bndbox>", VOC_XML.replace("<bndbox>", "<box>").replace("</bndbox>", "</box>")),
        ("no <ymax>", VOC_XML.replace("<ymax>40</ymax>", "")),
        ("xmin not a number", VOC_XML.replace("<xmin>1</xmin>", "<xmin>one</xmin>")),
        ("xmin NaN", VOC_XML.replace("<xmin>1</xmin>", "<xmin>NaN</xmin>")),
        ("max < min", VOC_XML.replace("<xmax>30</xmax>", "<xmax>0</xmax>")),
        ("wrong root", VOC_XML.replace("annotation>", "notes>")),
    ] {
        std::fs::write(&p, bad).expect("w");
        quick(what, "rgb_1.xml", || voc::read(&p));
    }
}

// ---------------------------------------------------------------- calibration

const CALIB: &str = "%YAML:1.0\nwidth: 1920\nheight: 1080\ncameraMatrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1047.76, 0., 959.26, 0., 1051.17, 529.11, 0., 0., 1. ]\n";

#[test]
fn calibration() {
    let d = tempfile::tempdir().expect("tmp");
    truncations(d.path(), "calib_color.yaml", CALIB.as_bytes(), false, calib::read);
    let p = d.path().join("calib_color.yaml");
    for (what, bad) in [
        ("cut inside the matrix", CALIB[..CALIB.find("529").expect("529")].to_string()),
        ("8 values", CALIB.replace("0., 0., 1. ]", "0., 1. ]")),
        ("brackets the wrong way", CALIB.replace("[ ", "] ").replace(" ]", " [")),
        ("fx NaN", CALIB.replace("1047.76", "nan")),
        ("fx negative", CALIB.replace("1047.76", "-5")),
        ("width not a number", CALIB.replace("width: 1920", "width: wide")),
        ("width 0.5", CALIB.replace("width: 1920", "width: 0.5")),
        ("no matrix, no keys", "%YAML:1.0\nwidth: 1920\n".to_string()),
        ("plain keys missing cy", "fx: 1\nfy: 1\ncx: 1\n".to_string()),
    ] {
        std::fs::write(&p, bad).expect("w");
        quick(what, "calib_color.yaml", || calib::read(&p));
    }
}

// ---------------------------------------------------------------- PLY

fn ply_binary(count_claimed: &str) -> Vec<u8> {
    let mut b = format!("ply\nformat binary_little_endian 1.0\nelement vertex {count_claimed}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n").into_bytes();
    for v in [[1.5f32, -2.0, 3.25], [4.0, 5.0, 6.0]] {
        for x in v {
            b.extend(x.to_le_bytes());
        }
        b.extend([1u8, 2, 3]);
    }
    b
}

const PLY_ASCII: &str = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 5 6\n";

#[test]
fn ply_files() {
    let d = tempfile::tempdir().expect("tmp");
    truncations(d.path(), "cloud.ply", &ply_binary("2"), true, ply::read);
    // ASCII: a cut inside the last value keeps a number; a cut anywhere else fails.
    let failed = truncations(d.path(), "cloud.ply", PLY_ASCII.as_bytes(), false, ply::read);
    assert!(failed >= PLY_ASCII.len() - 2, "{failed} of {} cuts failed", PLY_ASCII.len());
    let p = d.path().join("cloud.ply");
    for (what, bytes) in [
        ("4e9 vertices claimed (binary)", ply_binary("4000000000")),
        ("2^64-1 vertices claimed (binary)", ply_binary("18446744073709551615")),
        ("3 vertices claimed, 2 there (binary)", ply_binary("3")),
        ("vertex count not a number", ply_binary("many")),
        ("4e9 vertices claimed (ascii)", PLY_ASCII.replace("vertex 2", "vertex 4000000000").into_bytes()),
        ("no z", PLY_ASCII.replace("property float z\n", "").into_bytes()),
        ("unknown type", PLY_ASCII.replace("float z", "quad z").into_bytes()),
        ("big-endian", PLY_ASCII.replace("ascii", "binary_big_endian").into_bytes()),
        ("too few values", PLY_ASCII.replace("4 5 6", "4 5").into_bytes()),
        ("inf coordinate", PLY_ASCII.replace("4 5 6", "4 inf 6").into_bytes()),
        ("not ply", b"plx\nend_header\n".to_vec()),
    ] {
        std::fs::write(&p, &bytes).expect("w");
        quick(what, "cloud.ply", || ply::read(&p));
    }
}

// ---------------------------------------------------------------- MAT-files

/// The offsets where top-level elements (variables) of a MAT-file begin or end.
fn variable_boundaries(b: &[u8]) -> Vec<usize> {
    let mut v = vec![128];
    let mut pos = 128;
    while pos + 8 <= b.len() {
        let ty = u32::from_le_bytes([b[pos], b[pos + 1], b[pos + 2], b[pos + 3]]);
        let n = u32::from_le_bytes([b[pos + 4], b[pos + 5], b[pos + 6], b[pos + 7]]) as usize;
        pos += 8 + n;
        if ty != 15 {
            pos = pos.div_ceil(8) * 8;
        }
        v.push(pos);
    }
    v
}

#[test]
fn mat_files_truncated_everywhere() {
    let d = tempfile::tempdir().expect("tmp");
    for name in ["basic.mat", "basic_z.mat", "random.mat"] {
        let bytes = std::fs::read(fixture(name)).expect("fixture");
        let full = mat::parse(Path::new(name), &bytes).expect("full").variables.len();
        let bounds = variable_boundaries(&bytes);
        assert_eq!(bounds.len(), full + 1);
        for at in 0..bytes.len() {
            let r = mat::parse(Path::new(name), &bytes[..at]);
            if let Some(k) = bounds.iter().position(|b| *b == at) {
                // Cut between variables: a valid file with the first k variables.
                assert_eq!(r.expect("boundary").variables.len(), k, "{name} cut at {at}");
            } else {
                assert!(names_file(&r, name), "{name} cut at {at}: {r:?}");
            }
        }
    }
    // Files with one variable: every cut fails for the readers that need it.
    let bytes = |f: &str| std::fs::read(fixture(f)).expect("fixture");
    let b = bytes("table_1.mat");
    truncations_at(d.path(), "table_1.mat", &b, true, &few_offsets(b.len()), washington::read_v1_boxes);
    let b = bytes("gmu_boxes.mat");
    truncations_at(d.path(), "gmu_boxes.mat", &b, true, &few_offsets(b.len()), gmu::read_boxes);
    for f in ["gmu_pose_5fields.mat", "gmu_pose_4fields.mat", "gmu_pose_unnamed.mat"] {
        let b = bytes(f);
        truncations_at(d.path(), f, &b, true, &few_offsets(b.len()), gmu::read_poses);
    }
    // In memory, at every offset: a single-variable file cut anywhere but at the header's end
    // fails, naming the file.
    for f in ["table_1.mat", "gmu_boxes.mat", "gmu_pose_5fields.mat", "gmu_pose_4fields.mat", "gmu_pose_unnamed.mat"] {
        let b = bytes(f);
        for at in 0..b.len() {
            match mat::parse(Path::new(f), &b[..at]) {
                Ok(m) => assert!(at == 128 && m.variables.is_empty(), "{f} cut at {at}"),
                Err(e) => assert!(e.to_string().contains(f), "{e}"),
            }
        }
    }
}

// A small MAT-file writer for the cases scipy will not write.
fn element(ty: u32, data: &[u8]) -> Vec<u8> {
    let mut e = ty.to_le_bytes().to_vec();
    e.extend_from_slice(&(data.len() as u32).to_le_bytes());
    e.extend_from_slice(data);
    while !e.len().is_multiple_of(8) {
        e.push(0);
    }
    e
}

fn matrix(class: u8, dims: &[i32], name: &str, rest: &[u8]) -> Vec<u8> {
    let mut d = element(6, &[class, 0, 0, 0, 0, 0, 0, 0]);
    d.extend(element(5, &dims.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>()));
    d.extend(element(1, name.as_bytes()));
    d.extend_from_slice(rest);
    element(14, &d)
}

fn doubles(dims: &[i32], v: &[f64]) -> Vec<u8> {
    matrix(6, dims, "", &element(9, &v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>()))
}

fn text(s: &str) -> Vec<u8> {
    matrix(4, &[1, s.len() as i32], "", &element(16, s.as_bytes()))
}

fn struct_1x1(name: &str, fields: &[(&str, Vec<u8>)]) -> Vec<u8> {
    let mut rest = element(5, &32i32.to_le_bytes());
    let names: Vec<u8> = fields
        .iter()
        .flat_map(|(f, _)| {
            let mut b = f.as_bytes().to_vec();
            b.resize(32, 0);
            b
        })
        .collect();
    rest.extend(element(1, &names));
    for (_, v) in fields {
        rest.extend_from_slice(v);
    }
    matrix(2, &[1, 1], name, &rest)
}

fn mat_file(vars: &[Vec<u8>]) -> Vec<u8> {
    let mut h = b"MATLAB 5.0 MAT-file, test".to_vec();
    h.resize(116, b' ');
    h.extend_from_slice(&[0; 8]);
    h.extend_from_slice(&0x0100u16.to_le_bytes());
    h.extend_from_slice(b"IM");
    for v in vars {
        h.extend_from_slice(v);
    }
    h
}

const EYE: [f64; 9] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

#[test]
fn gmu_pose_and_box_files_with_missing_or_wrong_fields() {
    let d = tempfile::tempdir().expect("tmp");
    let p = d.path().join("scene_1_reconstruct_info_frame_sort.mat");
    let good = || -> Vec<(&str, Vec<u8>)> {
        vec![
            ("Rw2c", doubles(&[3, 3], &EYE)),
            ("Tw2c", doubles(&[1, 3], &[0.0, 0.0, 1.0])),
            ("imgName", text("rgb_1.png")),
        ]
    };
    std::fs::write(&p, mat_file(&[struct_1x1("frames", &good())])).expect("w");
    assert_eq!(gmu::read_poses(&p).expect("good").entries.len(), 1);
    let file = "scene_1_reconstruct_info_frame_sort.mat";
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("no frames variable", mat_file(&[doubles(&[1, 1], &[1.0])])),
        ("frames is a number", mat_file(&[matrix(6, &[1, 1], "frames", &element(9, &1.0f64.to_le_bytes()))])),
        ("no rotation at all", {
            let f: Vec<_> = good().into_iter().filter(|(n, _)| *n != "Rw2c").collect();
            mat_file(&[struct_1x1("frames", &f)])
        }),
        ("Rw2c 2x2", {
            let mut f = good();
            f[0].1 = doubles(&[2, 2], &[1.0, 0.0, 0.0, 1.0]);
            mat_file(&[struct_1x1("frames", &f)])
        }),
        ("Rw2c not a rotation", {
            let mut f = good();
            f[0].1 = doubles(&[3, 3], &[2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
            mat_file(&[struct_1x1("frames", &f)])
        }),
        ("Tw2c with 2 values", {
            let mut f = good();
            f[1].1 = doubles(&[1, 2], &[0.0, 1.0]);
            mat_file(&[struct_1x1("frames", &f)])
        }),
        ("Tw2c NaN", {
            let mut f = good();
            f[1].1 = doubles(&[1, 3], &[0.0, f64::NAN, 1.0]);
            mat_file(&[struct_1x1("frames", &f)])
        }),
        ("imgName a number", {
            let mut f = good();
            f[2].1 = doubles(&[1, 1], &[1.0]);
            mat_file(&[struct_1x1("frames", &f)])
        }),
    ];
    for (what, bytes) in cases {
        std::fs::write(&p, bytes).expect("w");
        quick(what, file, || gmu::read_poses(&p));
    }
    let b = d.path().join("scene_1_annotated_bboxes.mat");
    let bfile = "scene_1_annotated_bboxes.mat";
    let one_box = |fields: &[(&str, Vec<u8>)]| {
        let cell = matrix(1, &[1, 1], "bboxes", &struct_1x1("", fields)[..]);
        mat_file(&[cell])
    };
    let full = || -> Vec<(&str, Vec<u8>)> {
        vec![
            ("category", text("red_bull")),
            ("label", doubles(&[1, 1], &[11.0])),
            ("top", doubles(&[1, 1], &[1.0])),
            ("left", doubles(&[1, 1], &[2.0])),
            ("bottom", doubles(&[1, 1], &[3.0])),
            ("right", doubles(&[1, 1], &[4.0])),
        ]
    };
    std::fs::write(&b, one_box(&full())).expect("w");
    assert_eq!(gmu::read_boxes(&b).expect("good")[0].len(), 1);
    // One struct per frame whose fields hold a value per box (category a cell of strings).
    let mut cats = text("red_bull");
    cats.extend(text("hunts_sauce"));
    let per_field = vec![
        ("category", matrix(1, &[1, 2], "", &cats)),
        ("top", doubles(&[1, 2], &[1.0, 5.0])),
        ("left", doubles(&[1, 2], &[2.0, 6.0])),
        ("bottom", doubles(&[1, 2], &[3.0, 7.0])),
        ("right", doubles(&[1, 2], &[4.0, 8.0])),
    ];
    std::fs::write(&b, one_box(&per_field)).expect("w");
    let got = gmu::read_boxes(&b).expect("vector fields");
    assert_eq!(got[0].len(), 2);
    assert_eq!(got[0][1].category, "hunts_sauce");
    assert_eq!(got[0][1].bbox, countertop_core::Box2::from_one_based_inclusive(6.0, 5.0, 8.0, 7.0));
    for (what, fields) in [
        ("no bottom", full().into_iter().filter(|(n, _)| *n != "bottom").collect::<Vec<_>>()),
        ("no category, no label", full().into_iter().filter(|(n, _)| *n != "category" && *n != "label").collect()),
        ("top is text", {
            let mut f = full();
            f[2].1 = text("one");
            f
        }),
        ("top has 2 values, right 3", {
            let mut f = full();
            f[2].1 = doubles(&[1, 2], &[1.0, 2.0]);
            f[5].1 = doubles(&[1, 3], &[1.0, 2.0, 3.0]);
            f
        }),
    ] {
        std::fs::write(&b, one_box(&fields)).expect("w");
        let e = quick(what, bfile, || gmu::read_boxes(&b));
        assert!(e.contains("bboxes{1}"), "{e}");
    }
    std::fs::write(&b, mat_file(&[doubles(&[1, 1], &[1.0])])).expect("w");
    quick("no bboxes variable", bfile, || gmu::read_boxes(&b));
    std::fs::write(&b, mat_file(&[matrix(6, &[1, 1], "bboxes", &element(9, &1.0f64.to_le_bytes()))])).expect("w");
    quick("bboxes is a number", bfile, || gmu::read_boxes(&b));
    std::fs::write(&b, mat_file(&[matrix(6, &[1, 1], "bboxes", &element(9, &1.0f64.to_le_bytes()))])).expect("w");
    quick("v1 bboxes is a number", bfile, || washington::read_v1_boxes(&b));
}

// ---------------------------------------------------------------- GMU scenes

fn gmu_scene(tmp: &Path) -> PathBuf {
    let scene = tmp.join("GMU_Kitchens/gmu_scene_001");
    std::fs::create_dir_all(scene.join("Images")).expect("mkdir");
    std::fs::create_dir_all(scene.join("Depths")).expect("mkdir");
    for n in [1, 3, 5] {
        image::RgbImage::new(8, 6).save(scene.join(format!("Images/rgb_{n}.png"))).expect("png");
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(8, 6)
            .save(scene.join(format!("Depths/depth_{n}.png")))
            .expect("png");
    }
    scene
}

#[test]
fn gmu_scene_with_broken_files() {
    let tmp = tempfile::tempdir().expect("tmp");
    let scene = gmu_scene(tmp.path());
    let info = tmp.path().join("GMU_Kitchens/gmu-kitchens_info");
    std::fs::create_dir_all(info.join("scene_pose_info")).expect("mkdir");
    std::fs::create_dir_all(info.join("scene_annotation/bboxes")).expect("mkdir");
    // max_frames 0 was a panic (indexing the first image of none).
    assert!(gmu::load_scene(tmp.path(), &scene, Some(0)).is_err());
    // A truncated pose file fails the scene, naming the file.
    let pose = std::fs::read(fixture("gmu_pose_5fields.mat")).expect("f");
    let pose_path = info.join("scene_pose_info/scene_1_reconstruct_info_frame_sort.mat");
    for at in [0, 64, 128, 200, pose.len() - 1] {
        std::fs::write(&pose_path, &pose[..at]).expect("w");
        let r = gmu::load_scene(tmp.path(), &scene, None);
        assert!(names_file(&r, "scene_1_reconstruct_info_frame_sort.mat"), "cut at {at}: {r:?}");
    }
    std::fs::write(&pose_path, &pose).expect("w");
    // Truncated box file.
    let boxes = std::fs::read(fixture("gmu_boxes.mat")).expect("f");
    let box_path = info.join("scene_annotation/bboxes/scene_1_annotated_bboxes.mat");
    for at in [10, 130, boxes.len() / 2, boxes.len() - 1] {
        std::fs::write(&box_path, &boxes[..at]).expect("w");
        let r = gmu::load_scene(tmp.path(), &scene, None);
        assert!(names_file(&r, "scene_1_annotated_bboxes.mat"), "cut at {at}: {r:?}");
    }
    std::fs::write(&box_path, &boxes).expect("w");
    // scales.txt that is not numbers, or zero.
    let scales = tmp.path().join("GMU_Kitchens/scales.txt");
    for bad in ["six\n", "0\n", "nan\n"] {
        std::fs::write(&scales, bad).expect("w");
        let r = gmu::load_scene(tmp.path(), &scene, None);
        assert!(names_file(&r, "scales.txt"), "{bad:?}: {r:?}");
    }
    std::fs::write(&scales, "6.2\n").expect("w");
    assert!(gmu::load_scene(tmp.path(), &scene, None).is_ok());
    // Broken calibration and VOC files.
    std::fs::write(info.join("scene_pose_info/calib_color.yaml"), "width: 8\n").expect("w");
    assert!(names_file(&gmu::load_scene(tmp.path(), &scene, None), "calib_color.yaml"));
    std::fs::remove_file(info.join("scene_pose_info/calib_color.yaml")).expect("rm");
    std::fs::create_dir_all(scene.join("Annotations")).expect("mkdir");
    std::fs::write(scene.join("Annotations/rgb_3.xml"), &VOC_XML[..40]).expect("w");
    assert!(names_file(&gmu::load_scene(tmp.path(), &scene, None), "rgb_3.xml"));
    std::fs::remove_file(scene.join("Annotations/rgb_3.xml")).expect("rm");
    // A colour image that is not an image.
    std::fs::write(scene.join("Images/rgb_1.png"), b"not a png").expect("w");
    assert!(names_file(&gmu::load_scene(tmp.path(), &scene, None), "rgb_1.png"));
    // No images at all.
    let empty = tmp.path().join("GMU_Kitchens/gmu_scene_002");
    std::fs::create_dir_all(empty.join("Images")).expect("mkdir");
    assert!(names_file(&gmu::load_scene(tmp.path(), &empty, None), "Images"));
}

// ---------------------------------------------------------------- Washington v2

fn washington_scene(tmp: &Path) -> PathBuf {
    let root = tmp.join("rgbd-scenes-v2");
    let imgs = root.join("imgs/scene_01");
    std::fs::create_dir_all(&imgs).expect("mkdir");
    std::fs::create_dir_all(root.join("pc")).expect("mkdir");
    for i in 0..2 {
        image::RgbImage::new(4, 3).save(imgs.join(format!("{i:05}-color.png"))).expect("png");
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(4, 3)
            .save(imgs.join(format!("{i:05}-depth.png")))
            .expect("png");
    }
    std::fs::write(root.join("pc/01.pose"), "1 0 0 0 0 0 0\n1 0 0 0 0.1 0 0\n").expect("w");
    std::fs::write(root.join("pc/01.ply"), ply_binary("2")).expect("w");
    std::fs::write(root.join("pc/01.label"), "2\n1\n10\n").expect("w");
    root
}

#[test]
fn washington_v2_with_broken_files() {
    let tmp = tempfile::tempdir().expect("tmp");
    let root = washington_scene(tmp.path());
    let load = |_: &Path| washington::load_scene(tmp.path(), "scene_01", None);
    assert!(load(&root).is_ok());
    let pc = root.join("pc");
    // The binary cloud: every cut fails, naming it.
    let ply = ply_binary("2");
    for at in offsets(ply.len()) {
        std::fs::write(pc.join("01.ply"), &ply[..at]).expect("w");
        assert!(names_file(&load(&root), "01.ply"), "01.ply cut at {at}");
    }
    std::fs::write(pc.join("01.ply"), &ply).expect("w");
    for (what, label) in [
        ("count 3 for 2 points", "3\n1\n10\n"),
        ("count of billions", "4000000000\n1\n10\n"),
        ("one label short", "2\n1\n"),
        ("label not a number", "2\n1\nbowl\n"),
        ("no count", ""),
    ] {
        std::fs::write(pc.join("01.label"), label).expect("w");
        let _ = quick(what, "01.label", || load(&root));
    }
    std::fs::write(pc.join("01.label"), "2\n1\n10\n").expect("w");
    for (what, pose) in [
        ("6 values", "1 0 0 0 0 0\n"),
        ("not numbers", "a b c d e f g\n"),
        ("more poses than images", "1 0 0 0 0 0 0\n1 0 0 0 0 0 0\n1 0 0 0 0 0 0\n"),
    ] {
        std::fs::write(pc.join("01.pose"), pose).expect("w");
        let r = load(&root);
        assert!(names_file(&r, "01.pose") || names_file(&r, "00002-color.png"), "{what}: {r:?}");
    }
    // The pose file truncated anywhere: an error naming it, or fewer frames (a cut at a line end).
    let pose = b"1 0 0 0 0 0 0\n1 0 0 0 0.1 0 0\n";
    for at in 0..pose.len() {
        std::fs::write(pc.join("01.pose"), &pose[..at]).expect("w");
        match load(&root) {
            Ok(s) => assert!(s.frames.len() <= 2),
            r => assert!(names_file(&r, "01.pose"), "cut at {at}: {r:?}"),
        }
    }
}
