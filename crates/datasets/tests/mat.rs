//! The MAT-file reader against files written by scipy.io.savemat
//! (tests/fixtures/make_mat_fixtures.py writes them; the values asserted here are the script's).

use countertop_datasets::mat::{self, MatArray, MatNumbers, MatScalar};
use std::path::{Path, PathBuf};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/mat").join(name)
}

fn numbers(f: &mat::MatFile, name: &str) -> (Vec<usize>, MatNumbers) {
    match f.get(name) {
        Some(MatArray::Numeric { dims, real, .. }) => (dims.clone(), real.clone()),
        other => panic!("{name}: {other:?}"),
    }
}

fn check_basic(f: &mat::MatFile) {
    assert!(f.header_text.starts_with("MATLAB 5.0 MAT-file"), "{}", f.header_text);
    // 2x3 double, column-major.
    assert_eq!(numbers(f, "d"), (vec![2, 3], MatNumbers::F64(vec![1.0, 4.0, 2.0, 5.0, 3.0, 6.0])));
    assert_eq!(numbers(f, "s"), (vec![1, 2], MatNumbers::F32(vec![1.5, -2.25])));
    assert_eq!(numbers(f, "i8").1, MatNumbers::I8(vec![-128, 0, 127]));
    assert_eq!(numbers(f, "u8").1, MatNumbers::U8(vec![0, 255]));
    assert_eq!(numbers(f, "i16").1, MatNumbers::I16(vec![-32768, 32767]));
    assert_eq!(numbers(f, "u16").1, MatNumbers::U16(vec![65535]));
    assert_eq!(numbers(f, "i32").1, MatNumbers::I32(vec![i32::MIN, i32::MAX]));
    assert_eq!(numbers(f, "u32").1, MatNumbers::U32(vec![u32::MAX]));
    assert_eq!(numbers(f, "i64").1, MatNumbers::I64(vec![i64::MIN, i64::MAX]));
    assert_eq!(numbers(f, "u64").1, MatNumbers::U64(vec![u64::MAX]));
    match f.get("b") {
        Some(MatArray::Numeric { real, logical, .. }) => {
            assert!(*logical);
            assert_eq!(*real, MatNumbers::U8(vec![1, 0, 1]));
        }
        other => panic!("b: {other:?}"),
    }
    match f.get("cplx") {
        Some(MatArray::Numeric { real, imag, .. }) => {
            assert_eq!(*real, MatNumbers::F64(vec![1.0, -3.0]));
            assert_eq!(*imag, Some(MatNumbers::F64(vec![2.0, -0.5])));
        }
        other => panic!("cplx: {other:?}"),
    }
    assert_eq!(f.get("name").and_then(|v| v.as_string()).as_deref(), Some("rgb_12.png"));
    assert_eq!(f.get("uni").and_then(|v| v.as_string()).as_deref(), Some("caf\u{e9} \u{2615}"));
    let e = f.get("empty_str").expect("empty_str");
    assert_eq!(e.numel(), 0);
    assert_eq!(e.as_string().as_deref(), Some(""));
    assert_eq!(f.get("chm").and_then(|v| v.char_rows()), Some(vec!["abc".to_string(), "def".to_string()]));
    // Struct array 1x2 with fields a, b.
    let st = f.get("st").expect("st");
    assert_eq!(st.dims(), &[1, 2]);
    assert_eq!(st.field(0, "a").and_then(|v| v.as_scalar()), Some(1.0));
    assert_eq!(st.field(1, "a").and_then(|v| v.as_f64s()), Some(vec![2.0, 3.0]));
    assert_eq!(st.field(1, "b").and_then(|v| v.as_string()).as_deref(), Some("two"));
    assert!(st.field(0, "c").is_none());
    // Cell {7, 'x', struct(k=int32 5), []}.
    match f.get("cel") {
        Some(MatArray::Cell { dims, items }) => {
            assert_eq!(dims, &vec![1, 4]);
            assert_eq!(items[0].as_scalar(), Some(7.0));
            assert_eq!(items[1].as_string().as_deref(), Some("x"));
            match items[2].field(0, "k") {
                Some(MatArray::Numeric { real, .. }) => assert_eq!(*real, MatNumbers::I32(vec![5])),
                other => panic!("cel{{3}}.k: {other:?}"),
            }
            assert_eq!(items[3].numel(), 0);
        }
        other => panic!("cel: {other:?}"),
    }
    // {{{42}}}
    let mut v = f.get("nested").expect("nested");
    for _ in 0..3 {
        match v {
            MatArray::Cell { items, .. } => v = &items[0],
            other => panic!("nested: {other:?}"),
        }
    }
    assert_eq!(v.as_scalar(), Some(42.0));
}

#[test]
fn reads_scipy_uncompressed() {
    check_basic(&mat::read(&fixture("basic.mat")).expect("read"));
}

#[test]
fn reads_scipy_compressed() {
    let z = mat::read(&fixture("basic_z.mat")).expect("read");
    check_basic(&z);
    // Same content either way.
    let u = mat::read(&fixture("basic.mat")).expect("read");
    assert_eq!(u.variables, z.variables);
}

#[test]
fn records_of_a_cell_of_struct_arrays() {
    let f = mat::read(&fixture("table_1.mat")).expect("read");
    let b = f.get("bboxes").expect("bboxes");
    let MatArray::Cell { items, .. } = b else { panic!("{b:?}") };
    assert_eq!(items.len(), 3);
    let r0 = mat::records(&items[0]).expect("records");
    assert_eq!(r0.len(), 2);
    assert_eq!(r0[0]["category"], MatScalar::Text("bowl".into()));
    assert_eq!(r0[0]["instance"], MatScalar::Num(2.0));
    assert_eq!(r0[1]["right"], MatScalar::Num(25.0));
    assert!(mat::records(&items[1]).expect("empty").is_empty());
    assert_eq!(mat::records(b).expect("all").len(), 3);
}

// ---- Hand-built files: what scipy does not write. ----

fn header(endian: &[u8; 2], version: u16) -> Vec<u8> {
    let mut h = b"MATLAB 5.0 MAT-file, hand-made".to_vec();
    h.resize(116, b' ');
    h.extend_from_slice(&[0; 8]);
    h.extend_from_slice(&version.to_le_bytes());
    h.extend_from_slice(endian);
    h
}

fn element(ty: u32, data: &[u8]) -> Vec<u8> {
    let mut e = ty.to_le_bytes().to_vec();
    e.extend_from_slice(&(data.len() as u32).to_le_bytes());
    e.extend_from_slice(data);
    while !e.len().is_multiple_of(8) {
        e.push(0);
    }
    e
}

/// An miMATRIX of class `class` with `dims`, `name` and the given trailing sub-elements.
fn matrix(class: u32, dims: &[i32], name: &str, rest: &[u8]) -> Vec<u8> {
    let mut d = element(6, &[class as u8, 0, 0, 0, 0, 0, 0, 0]);
    d.extend(element(5, &dims.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>()));
    d.extend(element(1, name.as_bytes()));
    d.extend_from_slice(rest);
    element(14, &d)
}

#[test]
fn reads_utf16_char_data_as_matlab_writes_it() {
    let text = "r\u{e9}sum\u{e9} \u{1F600}";
    let units: Vec<u8> = text.encode_utf16().flat_map(|u| u.to_le_bytes()).collect();
    let n = text.encode_utf16().count() as i32;
    let mut f = header(b"IM", 0x0100);
    f.extend(matrix(4, &[1, n], "t", &element(4, &units)));
    let m = mat::parse(Path::new("t.mat"), &f).expect("parse");
    assert_eq!(m.get("t").and_then(|v| v.as_string()).as_deref(), Some(text));
}

#[test]
fn double_class_stored_as_small_integers() {
    // MATLAB stores a double array as miUINT8 when its values fit.
    let mut f = header(b"IM", 0x0100);
    f.extend(matrix(6, &[1, 3], "x", &element(2, &[1, 2, 250])));
    let m = mat::parse(Path::new("x.mat"), &f).expect("parse");
    assert_eq!(m.get("x").and_then(|v| v.as_f64s()), Some(vec![1.0, 2.0, 250.0]));
}

#[test]
fn refuses_big_endian_v73_and_v4_clearly() {
    let be = header(b"MI", 0x0001);
    let e = mat::parse(Path::new("be.mat"), &be).expect_err("big-endian").to_string();
    assert!(e.contains("be.mat") && e.contains("big-endian"), "{e}");
    let mut v73 = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, HDF5 schema 1.00".to_vec();
    v73.resize(512, b' ');
    v73.extend_from_slice(&[0x89, b'H', b'D', b'F', b'\r', b'\n', 0x1a, b'\n']);
    v73.resize(2048, 0);
    let e = mat::parse(Path::new("scene_1.mat"), &v73).expect_err("v7.3").to_string();
    assert!(e.contains("scene_1.mat") && e.contains("v7.3") && e.contains("-v7"), "{e}");
    let e = mat::parse(Path::new("old.mat"), &[0u8; 200]).expect_err("v4").to_string();
    assert!(e.contains("old.mat") && e.contains("v4"), "{e}");
}

#[test]
fn huge_size_fields_are_errors_not_allocations() {
    // A tag claiming 4 GB in a small file.
    let mut f = header(b"IM", 0x0100);
    f.extend_from_slice(&14u32.to_le_bytes());
    f.extend_from_slice(&u32::MAX.to_le_bytes());
    f.extend_from_slice(&[0; 64]);
    let e = mat::parse(Path::new("big.mat"), &f).expect_err("huge tag").to_string();
    assert!(e.contains("big.mat") && e.contains("claims"), "{e}");
    // A cell claiming 2^31 x 2^31 items, with no items present.
    let mut f = header(b"IM", 0x0100);
    f.extend(matrix(1, &[i32::MAX, i32::MAX], "c", &[]));
    let e = mat::parse(Path::new("cell.mat"), &f).expect_err("huge cell").to_string();
    assert!(e.contains("cell.mat") && e.contains("cell item 1"), "{e}");
    // A struct without fields claiming a billion elements.
    let mut f = header(b"IM", 0x0100);
    let mut rest = element(5, &1i32.to_le_bytes());
    rest.extend(element(1, &[]));
    f.extend(matrix(2, &[1, 1_000_000_000], "s", &rest));
    assert!(mat::parse(Path::new("s.mat"), &f).is_err());
    // A double array whose dimensions disagree with its data.
    let mut f = header(b"IM", 0x0100);
    f.extend(matrix(6, &[1000, 1000], "d", &element(9, &1.0f64.to_le_bytes())));
    let e = mat::parse(Path::new("d.mat"), &f).expect_err("count").to_string();
    assert!(e.contains("1 values") && e.contains("1000000"), "{e}");
    // Cells nested far deeper than any real file.
    let mut inner = matrix(6, &[1, 1], "", &element(9, &1.0f64.to_le_bytes()));
    for _ in 0..200 {
        inner = matrix(1, &[1, 1], "", &inner);
    }
    let mut f = header(b"IM", 0x0100);
    f.extend(inner);
    let e = mat::parse(Path::new("deep.mat"), &f).expect_err("deep").to_string();
    assert!(e.contains("nested"), "{e}");
}

#[test]
fn corrupt_compressed_data_is_an_error() {
    let mut f = std::fs::read(fixture("basic_z.mat")).expect("fixture");
    // Flip bytes in the middle of the first compressed variable's zlib stream.
    for b in &mut f[150..170] {
        *b ^= 0x5a;
    }
    let e = mat::parse(Path::new("z.mat"), &f).expect_err("corrupt").to_string();
    assert!(e.contains("z.mat"), "{e}");
}

#[test]
fn washington_v1_boxes() {
    use countertop_core::Box2;
    use countertop_datasets::washington;
    let b = washington::read_v1_boxes(&fixture("table_1.mat")).expect("read");
    assert_eq!(b.iter().map(Vec::len).collect::<Vec<_>>(), vec![2, 0, 1]);
    assert_eq!(b[0][0].category, "bowl");
    assert_eq!(b[0][0].instance, 2);
    // top 100, bottom 150, left 200, right 260 (1-based inclusive).
    assert_eq!(b[0][0].bbox, Box2::new(199.0, 99.0, 260.0, 150.0));
    assert_eq!(b[0][1].category, "soda_can");
    assert_eq!(b[2][0].category, "cap");
    assert_eq!(b[2][0].instance, 4);
    assert_eq!(b[2][0].bbox, Box2::from_one_based_inclusive(3.0, 1.0, 4.0, 2.0));
    // The GMU box file has no `instance`: a clear error naming the file and the field.
    let e = washington::read_v1_boxes(&fixture("gmu_boxes.mat")).expect_err("no instance").to_string();
    assert!(e.contains("gmu_boxes.mat") && e.contains("instance"), "{e}");
}

/// One line per array, as the fixture script prints what scipy's `loadmat` read:
/// `path \t class \t dims [\t payload]`.
fn flatten(path: &str, v: &MatArray, out: &mut Vec<String>) {
    let dims: Vec<String> = v.dims().iter().map(|d| d.to_string()).collect();
    let dims = dims.join("x");
    match v {
        MatArray::Struct { fields, elements, .. } => {
            out.push(format!("{path}\tstruct\t{dims}\t{}", fields.join(",")));
            for (i, e) in elements.iter().enumerate() {
                for (f, x) in fields.iter().zip(e) {
                    flatten(&format!("{path}({}).{f}", i + 1), x, out);
                }
            }
        }
        MatArray::Cell { items, .. } => {
            out.push(format!("{path}\tcell\t{dims}"));
            for (i, x) in items.iter().enumerate() {
                flatten(&format!("{path}{{{}}}", i + 1), x, out);
            }
        }
        MatArray::Char { chars, .. } => {
            let s: String = chars.iter().collect();
            let hex: String = s.as_bytes().iter().map(|b| format!("{b:02x}")).collect();
            out.push(format!("{path}\tchar\t{dims}\t{hex}"));
        }
        MatArray::Numeric { real, .. } => {
            let vals: Vec<String> = match real {
                MatNumbers::F64(v) => v.iter().map(|x| format!("{x:e}")).collect(),
                MatNumbers::F32(v) => v.iter().map(|x| format!("{:e}", f64::from(*x))).collect(),
                MatNumbers::I8(v) => v.iter().map(|x| x.to_string()).collect(),
                MatNumbers::U8(v) => v.iter().map(|x| x.to_string()).collect(),
                MatNumbers::I16(v) => v.iter().map(|x| x.to_string()).collect(),
                MatNumbers::U16(v) => v.iter().map(|x| x.to_string()).collect(),
                MatNumbers::I32(v) => v.iter().map(|x| x.to_string()).collect(),
                MatNumbers::U32(v) => v.iter().map(|x| x.to_string()).collect(),
                MatNumbers::I64(v) => v.iter().map(|x| x.to_string()).collect(),
                MatNumbers::U64(v) => v.iter().map(|x| x.to_string()).collect(),
            };
            out.push(format!("{path}\t{}\t{dims}\t{}", real.class_name(), vals.join(",")));
        }
        MatArray::Unsupported { class, .. } => out.push(format!("{path}\t{class}\t{dims}")),
    }
}

#[test]
fn agrees_with_scipy_loadmat_on_random_nested_values() {
    let f = mat::read(&fixture("random.mat")).expect("read");
    let want = std::fs::read_to_string(fixture("random.txt")).expect("expected");
    let mut got = Vec::new();
    for (name, v) in &f.variables {
        flatten(name, v, &mut got);
    }
    let want: Vec<&str> = want.lines().collect();
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(&want) {
        let (g, w): (Vec<&str>, Vec<&str>) = (g.split('\t').collect(), w.split('\t').collect());
        assert_eq!(g[..3], w[..3], "{g:?} vs {w:?}");
        let floats = |s: &str| -> Vec<f64> {
            s.split(',').filter(|x| !x.is_empty()).map(|x| x.parse().expect("float")).collect()
        };
        match g[1] {
            // Bit-exact: Python's repr and Rust's `{:e}` both round-trip.
            "double" | "single" => assert_eq!(floats(g[3]), floats(w[3]), "{}", g[0]),
            _ => assert_eq!(g.get(3), w.get(3), "{}", g[0]),
        }
    }
    // The fixture exercises every kind.
    let kinds: std::collections::BTreeSet<&str> = want.iter().filter_map(|l| l.split('\t').nth(1)).collect();
    for k in ["struct", "cell", "char", "double", "single", "uint8", "int64"] {
        assert!(kinds.contains(k), "random.txt has no {k}: {kinds:?}");
    }
}

/// Many small compressed variables that inflate to more than the per-file cap together:
/// the file is refused as a whole (an 8 MB file of such elements reached 7.5 GB before).
#[test]
fn compressed_variables_are_capped_per_file_not_only_per_variable() {
    use std::io::Write;
    let zeros = vec![0u8; 1 << 20]; // 1 MiB of doubles, each variable
    let mut f = header(b"IM", 0x0100);
    for k in 0..8 {
        let m = matrix(6, &[1, (zeros.len() / 8) as i32], &format!("v{k}"), &element(9, &zeros));
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::best());
        z.write_all(&m).expect("compress");
        // A compressed element is not padded to 8 bytes.
        let data = z.finish().expect("compress");
        f.extend(15u32.to_le_bytes());
        f.extend((data.len() as u32).to_le_bytes());
        f.extend(data);
    }
    assert!(f.len() < 64 << 10, "the file itself is small: {} bytes", f.len());
    let path = Path::new("bomb.mat");
    let e = mat::parse_with_limit(path, &f, 4 << 20).expect_err("8 MiB inflated against a 4 MiB cap").to_string();
    assert!(e.contains("bomb.mat") && e.contains("more than 4194304 bytes in all"), "{e}");
    assert!(e.contains(mat::MAX_FILE_INFLATED_ENV), "the error says how to allow more: {e}");
    let m = mat::parse_with_limit(path, &f, 16 << 20).expect("8 MiB inflated within a 16 MiB cap");
    assert_eq!(m.get("v7").map(|v| v.numel()), Some(zeros.len() / 8));
}
